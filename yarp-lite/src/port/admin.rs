//! The port administration protocol (`~a` messages): what `yarp connect`, `yarp disconnect`,
//! `yarp ping` and `yarp admin rpc` send to a port.

use std::sync::Arc;

use super::core::Core;
use crate::sync::Relock;
use crate::wire::Carrier;
use crate::{vocab, Bottle, Value};

/// Splits `car://name` into (carrier, `/name`); a plain `/name` keeps `default`.
pub(crate) fn parse_target(s: &str, default: Option<&str>) -> (Option<String>, String) {
    if let Some((car, rest)) = s.split_once(":/") {
        let name = rest.strip_prefix('/').unwrap_or(rest);
        return (Some(car.to_string()), format!("/{name}"));
    }
    (default.map(str::to_owned), s.to_string())
}

fn word(b: &Bottle, i: usize) -> String {
    b.get(i).and_then(Value::as_word).unwrap_or_default()
}

fn status(code: i32, msg: String) -> Bottle {
    Bottle::new().with(code).with(msg)
}

pub(crate) async fn handle(core: &Arc<Core>, cmd: Bottle) -> Bottle {
    let me = core.name.clone();
    match word(&cmd, 0).as_str() {
        "help" => crate::wire::admin_help(),
        "ver" => Bottle::new().with(vocab("ver")).with(1).with(2).with(3),
        "add" => {
            let (car, target) = parse_target(&word(&cmd, 1), cmd.get(2).and_then(Value::as_word).as_deref());
            let car_name = car.unwrap_or_else(|| "tcp".to_string());
            let Some(carrier) = Carrier::from_name(&car_name) else {
                return status(-1, format!("Unknown carrier {car_name}\r\n"));
            };
            match core.add_output(&target, carrier).await {
                Ok(()) => status(0, format!("Added connection from {me} to {}:/{target}\r\n", carrier.name())),
                Err(e) => status(-1, format!("Failure: cannot connect {me} to {target}: {e}\r\n")),
            }
        }
        "del" => {
            let (_, target) = parse_target(&word(&cmd, 1), None);
            let out = core.remove_output(&target);
            let inp = core.remove_input(&target);
            if out || inp {
                let (a, b) = if out { (me.clone(), target.clone()) } else { (target.clone(), me.clone()) };
                status(0, format!("Removed connection from {a} to {b}\r\n"))
            } else {
                status(-1, format!("Could not find an incoming or outgoing connection to {target}\r\n"))
            }
        }
        "list" => {
            let dir = word(&cmd, 1);
            let which = cmd.get(2).and_then(Value::as_word);
            match (dir.as_str(), which) {
                ("out", None) => core.outputs.locked().iter().map(|o| Value::String(o.target.clone())).collect(),
                ("in", None) => core
                    .inputs
                    .locked()
                    .iter()
                    .filter(|c| c.is_alive())
                    .map(|c| Value::String(c.info.from.clone()))
                    .collect(),
                ("out", Some(t)) => {
                    let (_, t) = parse_target(&t, None);
                    let outs = core.outputs.locked();
                    match outs.iter().find(|o| o.target == t) {
                        Some(o) => detail(&me, &o.target, o.carrier.name()),
                        None => Bottle::new(),
                    }
                }
                ("in", Some(t)) => {
                    let (_, t) = parse_target(&t, None);
                    let inputs = core.inputs.locked();
                    match inputs.iter().find(|c| c.info.from == t) {
                        Some(c) => detail(&c.info.from, &me, c.info.carrier.name()),
                        None => Bottle::new(),
                    }
                }
                _ => fail(),
            }
        }
        "prop" => match word(&cmd, 1).as_str() {
            "get" => {
                let key = word(&cmd, 2);
                if key == me {
                    let pid = std::process::id() as i32;
                    Bottle::new()
                        .with(Value::List(
                            Bottle::new().with("process").with(Value::Dict(vec![("pid".into(), Value::Int32(pid))])),
                        ))
                        .with(Value::List(Bottle::new().with("port").with(Value::Dict(vec![
                            ("is_input".into(), Value::from_bool(true, crate::BoolEncoding::Vocab)),
                            ("is_output".into(), Value::from_bool(true, crate::BoolEncoding::Vocab)),
                            ("is_rpc".into(), Value::from_bool(core.rpc_server, crate::BoolEncoding::Vocab)),
                            ("type".into(), Value::from("bottle")),
                        ]))))
                } else {
                    Bottle::new()
                }
            }
            "set" => Bottle::new().with(vocab("ok")),
            _ => fail(),
        },
        "desc" => {
            let c = core.contact.locked().clone();
            Bottle::new()
                .with(format!("This is {me} at tcp://{}:{}/", c.host, c.port))
                .with(format!("There are {} outgoing connections", core.outputs.locked().len()))
                .with(format!("There are {} incoming connections", core.inputs.locked().len()))
        }
        "atch" | "dtch" => Bottle::new().with(vocab("fail")).with("port monitors are not supported by yarp-lite"),
        _ => fail(),
    }
}

fn detail(from: &str, to: &str, carrier: &str) -> Bottle {
    let mut b = Bottle::new()
        .with(Value::List(Bottle::new().with("from").with(from)))
        .with(Value::List(Bottle::new().with("to").with(to)))
        .with(Value::List(Bottle::new().with("carrier").with(carrier)));
    if carrier == "udp" {
        // What YARP adds for connectionless carriers (its disconnect then also tells the input).
        b.push(Value::List(Bottle::new().with("connectionless").with(1)));
    }
    b
}

fn fail() -> Bottle {
    Bottle::new().with(vocab("fail")).with("send [help] for list of valid commands")
}
