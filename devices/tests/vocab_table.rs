//! Walks `docs/controlboard-vocabs.md` against a served board: every request YARP 3.5's
//! `controlBoard_nws_yarp` RPC parser answers is listed there, answered here (the reply is
//! not `[fail]`) or refused with the reason the table gives (`[fail] "<reason>"`). A request
//! whose reply contradicts its row fails the test, naming both. With `VOCAB_TABLE_PRINT=1`
//! the test prints each request and reply instead of judging (to maintain the table).

use devices::fake::{FakeMotionControl, FakeParams};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig};
use yarp_lite::name::NameServer;
use yarp_lite::{Bottle, Network, RpcClient, Value, Vocab};

const TABLE: &str = include_str!("../../docs/controlboard-vocabs.md");

/// One row: the request as typed at `yarp rpc`, the control mode its joints are put in first
/// (if any), whether it is answered, and the refusal's reason (a part of it).
struct Row {
    request: String,
    mode: Option<String>,
    answered: bool,
    reason: String,
}

fn rows() -> Vec<Row> {
    let cell = |c: &str| c.trim().trim_matches('`').to_string();
    TABLE
        .lines()
        .filter(|l| l.starts_with("| `"))
        .map(|l| {
            let c: Vec<&str> = l.trim().trim_matches('|').split('|').collect();
            assert!(c.len() >= 4, "a row has request, mode, ours and why: {l}");
            let status = cell(c[2]);
            assert!(status == "answered" || status == "refused", "ours is answered or refused: {l}");
            Row {
                request: cell(c[0]),
                mode: Some(cell(c[1])).filter(|m| !m.is_empty() && m != "-"),
                answered: status == "answered",
                reason: cell(c[3]),
            }
        })
        .collect()
}

#[test]
fn every_control_board_request_is_answered_or_refused_as_the_table_says() {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    let dev = FakeMotionControl::new(FakeParams {
        axes: ["a", "b", "c"].iter().map(|s| s.to_string()).collect(),
        max_torque: Some(10.0),
        ..Default::default()
    })
    .unwrap();
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "robot".into(),
        parts: vec![PartSpec { name: "arm".into(), axes: vec!["a".into(), "b".into(), "c".into()] }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.01,
        safety: SafetyConfig::default(),
        sensors: vec![],
    };
    let _host = Host::start(&net, Box::new(dev), cfg).unwrap();
    let mut c = RpcClient::connect(&net, "/robot/arm/rpc:i").unwrap();
    let print = std::env::var("VOCAB_TABLE_PRINT").is_ok();
    let rows = rows();
    assert!(rows.len() >= 170, "the table lists YARP 3.5's requests: {} rows", rows.len());
    let mut wrong = Vec::new();
    let (mut answered, mut refused) = (0, 0);
    for row in &rows {
        if let Some(m) = &row.mode {
            let setup = format!("[set] [icmd] [cmds] ([{m}] [{m}] [{m}])");
            let r = c.call(&Bottle::from_text(&setup).unwrap()).unwrap();
            assert_eq!(r.to_text(), "[ok]", "{setup}");
        }
        let req = Bottle::from_text(&row.request).unwrap_or_else(|e| panic!("{}: {e}", row.request));
        let reply = c.call(&req).unwrap();
        let failed = reply.get(0).and_then(Value::as_vocab) == Some(Vocab::new("fail"));
        let why = reply.get(1).and_then(Value::as_str).unwrap_or("").to_string();
        if print {
            println!("{}\t{}\t{}", row.request, row.mode.as_deref().unwrap_or("-"), reply.to_text());
            continue;
        }
        match (row.answered, failed) {
            (true, false) => answered += 1,
            (false, true) if !row.reason.is_empty() && why.contains(&row.reason) => refused += 1,
            _ => wrong.push(format!(
                "{} (table: {}): {}",
                row.request,
                if row.answered { "answered" } else { "refused" },
                reply.to_text()
            )),
        }
    }
    assert!(wrong.is_empty(), "{} rows disagree with the server:\n{}", wrong.len(), wrong.join("\n"));
    eprintln!("{answered} answered, {refused} refused with their reasons");
}
