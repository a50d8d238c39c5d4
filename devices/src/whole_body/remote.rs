//! The WBI over a remote iCub, found by its robot-interface's port names.

use wbi::interface::WbiError;
use wbi::Model;

use super::{WholeBody, WholeBodyConfig};
use crate::device::Device;
use crate::error::DeviceError;
use crate::nwc::{Network, RemoteControlBoard, RemoteSensors};

/// The iCub's control-board parts, as its robot-interface serves them (`/ROBOT/PART/...`).
pub const ICUB_PARTS: [&str; 5] = ["torso", "left_arm", "right_arm", "left_leg", "right_leg"];
/// The F/T servers the base estimator needs: the feet's.
pub const ICUB_FOOT_FT: [&str; 2] = ["left_foot", "right_foot"];

/// The Whole-Body Interface over a remote iCub, as any remote controller builds it: the
/// robot's control boards and its feet's F/T servers, under the robot's port prefix `robot`
/// (e.g. `/icubSim`) with ours under `local` (e.g. `/wbc`), found through `net`'s name server.
/// `parts` names the boards; by default (`None`) the `all_joints` board when the robot serves
/// it (one state stream for the whole body), else [`ICUB_PARTS`]. The state streams use the
/// `fast_tcp` carrier.
pub fn remote_icub(
    net: &Network,
    model: Model,
    robot: &str,
    local: &str,
    parts: Option<&[&str]>,
    cfg: WholeBodyConfig,
) -> Result<WholeBody, WbiError> {
    let comm = |what: String| move |e: DeviceError| WbiError::Communication(format!("{what}: {e}"));
    let parts: &[&str] = match parts {
        Some(p) => p,
        None if net.client().and_then(|c| c.query(&format!("{robot}/all_joints/rpc:i")).ok().flatten()).is_some() => {
            &["all_joints"]
        }
        None => &ICUB_PARTS,
    };
    let mut boards: Vec<Box<dyn Device>> = Vec::new();
    for &p in parts {
        let mut params = crate::nwc::RemoteParams::new(&format!("{robot}/{p}"), &format!("{local}/{p}"));
        params.state_carrier = Some("fast_tcp".into());
        let b = RemoteControlBoard::connect(net, params).map_err(comm(format!("connecting to {robot}/{p}")))?;
        // A whole-body controller streams: watched from its first reference where the server
        // offers it (ours); a YARP server refuses the request, and its own rules apply.
        if let Err(e) = b.request_watchdog(true) {
            tracing::debug!("{robot}/{p}: no watchdog on request ({e})");
        }
        boards.push(Box::new(b));
    }
    let mut sensors: Vec<Box<dyn Device>> = Vec::new();
    for s in ICUB_FOOT_FT {
        // In lockstep the server republishes a paused state every 5 ms: allow 50 ms.
        let p = crate::nwc::RemoteSensorParams {
            remote: format!("{robot}/{s}"),
            local: format!("{local}/{s}"),
            timeout: 0.05,
        };
        sensors.push(Box::new(RemoteSensors::connect(net, p).map_err(comm(format!("connecting to {robot}/{s}")))?));
    }
    WholeBody::new(model, boards, sensors, cfg)
}

/// The measured positions (rad) of the joints a served iCub has beyond `kept` (the model's
/// joints): e.g. the neck and wrists of a robot that serves its `head` and arms to the
/// wrist, read once from the parts' RPC (`[get] [encs]`, `[get] [name] j`). A reduced model
/// locks them there ([`wbi::icub::load_model_locked`]), where their firmware holds them,
/// instead of at 0. Parts the robot does not serve are skipped; joints that are not revolute
/// or prismatic are left out.
pub fn measured_other_joints(
    net: &Network,
    robot: &str,
    local: &str,
    kept: &[&str],
) -> Result<Vec<(String, f64)>, WbiError> {
    use crate::proto::vocab as v;
    use yarp_lite::{Bottle, RpcClient, Value};
    let comm = |what: String| move |e: yarp_lite::PortError| WbiError::Communication(format!("{what}: {e}"));
    let mut out: Vec<(String, f64)> = Vec::new();
    for part in ["head", "torso", "left_arm", "right_arm", "left_leg", "right_leg"] {
        let rpc = format!("{robot}/{part}/rpc:i");
        if net.client().and_then(|c| c.query(&rpc).ok().flatten()).is_none() {
            continue;
        }
        let mut c = RpcClient::connect_as(net, &rpc, &format!("{local}/probe/{part}")).map_err(comm(rpc.clone()))?;
        let mut ask = |items: Vec<Value>| -> Result<Bottle, WbiError> {
            let r = c.call(&Bottle::from_values(items)).map_err(comm(rpc.clone()))?;
            match r.get(0).and_then(Value::as_vocab) {
                Some(x) if x == v::IS => Ok(r),
                _ => Err(WbiError::Communication(format!("{rpc}: {r}"))),
            }
        };
        let encs = ask(vec![Value::Vocab(v::GET), Value::Vocab(v::ENCODERS)])?;
        let encs: Vec<f64> = encs
            .get(2)
            .and_then(Value::as_list)
            .map(|l| l.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default();
        for (j, &wire) in encs.iter().enumerate() {
            let name = ask(vec![Value::Vocab(v::GET), Value::Vocab(v::INFO_NAME), Value::Int32(j as i32)])?;
            let Some(name) = name.get(2).and_then(Value::as_str).map(str::to_string) else { continue };
            if kept.contains(&name.as_str()) || out.iter().any(|(n, _)| *n == name) {
                continue;
            }
            let ty = ask(vec![Value::Vocab(v::GET), Value::Vocab(v::INFO_TYPE), Value::Int32(j as i32)])?;
            let ty = ty.get(2).and_then(Value::as_i64).map(|t| yarp_lite::Vocab(t as u32));
            let types = [crate::proto::JointType::Revolute, crate::proto::JointType::Prismatic];
            if let Some(t) = types.into_iter().find(|t| Some(t.vocab()) == ty) {
                out.push((name, wire / t.wire_scale()));
            }
        }
    }
    Ok(out)
}
