//! Live interop with a real YARP 3.5 build (`$YARP_BIN`, then `/opt/yarp-3.5/bin`, then
//! `PATH`; `.ci/build-real-yarp.sh` builds one). Every test is ignored unless run with
//! `--include-ignored`, and then fails if there is none. The name server is ours (`yarp-lite server` in-process, loopback
//! only), so no multicast is involved; the real `yarpserver` test runs in a network namespace.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use test_support::process::ChildGuard;
use test_support::yarp_tools::YarpTools;
use yarp_lite::name::NameServer;
use yarp_lite::{Bottle, Carrier, Network, Port, RpcClient};

/// Our name server plus real YARP's tools pointed at it.
struct Env {
    _ns: NameServer,
    net: Network,
    tools: YarpTools,
}

impl Env {
    /// `yarp args...` on this environment's name server.
    fn yarp(&self, args: &[&str]) -> Command {
        self.tools.command("yarp", args)
    }

    /// Waits until real YARP's name server client sees `name` registered and listening.
    fn wait_registered(&self, name: &str) {
        self.tools.wait_registered(name, Duration::from_secs(10));
    }
}

/// A real YARP build's tools (the test fails saying how to build one when there is none).
fn yarp_bin() -> PathBuf {
    test_support::refs::require_real_yarp(&["yarp", "yarpserver"])
}

fn env(tag: &str) -> Env {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    let tools = YarpTools::new(yarp_bin(), ns.addr(), &format!("yarp-lite-live-{tag}"));
    Env { _ns: ns, net, tools }
}

#[test]
#[ignore = "needs real YARP 3.5"]
fn real_yarp_write_reaches_our_reader() {
    let e = env("w2r");
    let r = Port::builder("/lite/r").network(&e.net).open_blocking().unwrap();
    let mut w = ChildGuard(
        e.yarp(&["write", "/real/w", "/lite/r"])
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let t0 = Instant::now();
    while r.inputs().is_empty() {
        assert!(t0.elapsed() < Duration::from_secs(10), "yarp write never connected");
        std::thread::sleep(Duration::from_millis(20));
    }
    writeln!(w.0.stdin.as_mut().unwrap(), "1 2.5 \"hello world\" (3 4) [vocab]").unwrap();
    let m = r.read_blocking(Some(Duration::from_secs(10))).unwrap().expect("message from yarp write");
    assert_eq!(m.bottle().unwrap().to_text(), "1 2.5 \"hello world\" (3 4) [voca]");
    assert_eq!(&*m.from, "/real/w");
}

#[test]
#[ignore = "needs real YARP 3.5"]
fn our_writer_reaches_real_yarp_read() {
    let e = env("r2w");
    let rd = ChildGuard(e.yarp(&["read", "/real/r"]).stdout(Stdio::piped()).stderr(Stdio::null()).spawn().unwrap());
    e.wait_registered("/real/r");
    let w = Port::builder("/lite/w").network(&e.net).open_blocking().unwrap();
    // Our own same-host carrier is refused by a real YARP port, with an error that says so.
    let refused = w.connect_to_blocking("/real/r", Carrier::Shm).unwrap_err();
    assert!(refused.to_string().contains("does not speak shm"), "{refused}");
    w.connect_to_blocking("/real/r", Carrier::Tcp).unwrap();
    let sent = Bottle::from_text("1 2.5 hello (3 4) [ok] -7 1e-300 0.1 \"a b\"").unwrap();
    w.write(&sent).unwrap();
    w.write(&Bottle::from_text("done").unwrap()).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    drop(w);
    let mut rd = rd;
    let _ = rd.0.kill();
    let out = rd.0.wait_with_output_text();
    // Real YARP prints the Bottle exactly as our text encoder does (floats with %.21g).
    assert!(out.lines().any(|l| l == sent.to_text()), "yarp read printed {out:?}, we print {:?}", sent.to_text());
    assert!(out.contains("1.00000000000000002506e-300 0.100000000000000005551"), "{out}");
    assert!(out.contains("done"));
}

trait WaitText {
    fn wait_with_output_text(&mut self) -> String;
}
impl WaitText for Child {
    fn wait_with_output_text(&mut self) -> String {
        use std::io::Read;
        let mut s = String::new();
        if let Some(o) = self.stdout.as_mut() {
            let _ = o.read_to_string(&mut s);
        }
        let _ = self.wait();
        s
    }
}

#[test]
#[ignore = "needs real YARP 3.5"]
fn real_yarp_connect_and_disconnect_our_ports() {
    let e = env("conn");
    let w = Port::builder("/lite/cw").network(&e.net).open_blocking().unwrap();
    let r = Port::builder("/lite/cr").network(&e.net).open_blocking().unwrap();
    for car in ["tcp", "text", "fast_tcp"] {
        let st = e.yarp(&["connect", "/lite/cw", "/lite/cr", car]).output().unwrap();
        assert!(st.status.success(), "yarp connect {car}: {}", String::from_utf8_lossy(&st.stderr));
        w.write(&Bottle::new().with(car)).unwrap();
        let m = r.read_blocking(Some(Duration::from_secs(5))).unwrap().expect("message");
        assert_eq!(m.bottle().unwrap().to_text(), car);
        let st = e.yarp(&["disconnect", "/lite/cw", "/lite/cr"]).output().unwrap();
        assert!(st.status.success(), "yarp disconnect: {}", String::from_utf8_lossy(&st.stderr));
        assert!(w.outputs().is_empty());
    }
}

#[test]
#[ignore = "needs real YARP 3.5"]
fn real_yarp_rpc_calls_our_server_and_we_call_real_name_listing() {
    let e = env("rpc");
    let s = Port::builder("/lite/rpc").network(&e.net).rpc_server_blocking().unwrap();
    s.serve(|req| Bottle::new().with(yarp_lite::vocab("ok")).with(req.len() as i32));
    let mut c = e
        .yarp(&["rpc", "/lite/rpc"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    writeln!(c.stdin.as_mut().unwrap(), "a b c").unwrap();
    drop(c.stdin.take());
    let out = c.wait_with_output_text();
    assert!(out.contains("Response: [ok] 3"), "yarp rpc printed {out:?}");

    let list = e.yarp(&["name", "list"]).output().unwrap();
    let text = String::from_utf8_lossy(&list.stdout);
    assert!(text.contains("registration name /lite/rpc ip 127.0.0.1"), "yarp name list printed {text:?}");
    // and our RPC client reads a real YARP port's admin answers
    let _rd =
        ChildGuard(e.yarp(&["read", "/real/target"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap());
    e.wait_registered("/real/target");
    let ver = yarp_lite::runtime::handle()
        .block_on(yarp_lite::port::admin_request(&e.net, "/real/target", &Bottle::from_text("[ver]").unwrap()))
        .unwrap();
    assert_eq!(ver.to_text(), "[ver] 1 2 3");
    let mut rc = RpcClient::connect(&e.net, "/real/target").unwrap();
    rc.set_timeout(Duration::from_secs(2));
    assert!(rc.call(&Bottle::new().with(1)).is_err(), "a plain yarp reader does not reply");
}

#[test]
#[ignore = "needs real YARP 3.5 and network namespaces (root, iproute2)"]
fn our_ports_on_a_real_yarpserver_in_a_namespace() {
    // The real yarpserver finds itself through multicast: in a namespace of its own, with a
    // multicast route on its loopback.
    let bin = yarp_bin();
    test_support::refs::require_netns();
    let ns = test_support::netns::Namespace::create(&format!("ylt{}", std::process::id()))
        .and_then(|ns| ns.run(&format!("ip -n {} route add 224.0.0.0/4 dev lo", ns.0)).map(|_| ns))
        .unwrap_or_else(|e| panic!("making the namespace: {e}"));
    let conf = test_support::process::TempDir::new("yarp-lite-netns");
    let dir = conf.path();
    std::fs::write(dir.join("yarp.conf"), "127.0.0.1 10000 yarp\n").unwrap();
    let lite = PathBuf::from(env!("CARGO_BIN_EXE_yarp-lite"));
    let run_in = |prog: &std::path::Path, args: &[&str]| {
        let mut c = ns.command(prog);
        c.args(args).env("YARP_CONFIG_HOME", dir);
        c
    };
    let _server = ChildGuard(
        run_in(&bin.join("yarpserver"), &["--read"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap(),
    );
    std::thread::sleep(Duration::from_millis(1500));
    // our reader registers on the real yarpserver; a real writer finds it and sends
    let mut rd = run_in(&lite, &["read", "/lite/r", "--count", "1"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(700));
    let mut w = ChildGuard(
        run_in(&bin.join("yarp"), &["write", "/real/w", "/lite/r"])
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(700));
    writeln!(w.0.stdin.as_mut().unwrap(), "from real yarp 42").unwrap();
    let t0 = Instant::now();
    while rd.try_wait().unwrap().is_none() {
        assert!(t0.elapsed() < Duration::from_secs(10), "our reader never got the message");
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = rd.wait_with_output_text();
    assert_eq!(out.trim(), "from real yarp 42");
    let list = run_in(&lite, &["name", "list"]).output().unwrap();
    let text = String::from_utf8_lossy(&list.stdout);
    assert!(text.contains("registration name /real/w"), "our `name list` against yarpserver: {text:?}");
}

#[test]
#[ignore = "needs real YARP 3.5"]
fn udp_both_ways_with_real_yarp() {
    let e = env("udp");
    // real yarp write -> (udp, connected by real yarp connect) -> our reader
    let r = Port::builder("/lite/ur").network(&e.net).open_blocking().unwrap();
    let mut w = ChildGuard(
        e.yarp(&["write", "/real/uw"])
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    e.wait_registered("/real/uw");
    let st = e.yarp(&["connect", "/real/uw", "/lite/ur", "udp"]).output().unwrap();
    assert!(st.status.success(), "yarp connect udp: {}", String::from_utf8_lossy(&st.stderr));
    writeln!(w.0.stdin.as_mut().unwrap(), "over udp 1 2.5").unwrap();
    let m = r.read_blocking(Some(Duration::from_secs(10))).unwrap().expect("udp message from yarp write");
    assert_eq!(m.bottle().unwrap().to_text(), "over udp 1 2.5");
    // real disconnect tells our input out of band
    let st = e.yarp(&["disconnect", "/real/uw", "/lite/ur"]).output().unwrap();
    assert!(st.status.success(), "yarp disconnect udp: {}", String::from_utf8_lossy(&st.stderr));
    let t0 = Instant::now();
    while !r.inputs().is_empty() {
        assert!(t0.elapsed() < Duration::from_secs(10), "udp input not removed after yarp disconnect");
        std::thread::sleep(Duration::from_millis(20));
    }
    // our writer -> udp -> real yarp read
    let rd = ChildGuard(e.yarp(&["read", "/real/ur"]).stdout(Stdio::piped()).stderr(Stdio::null()).spawn().unwrap());
    e.wait_registered("/real/ur");
    let ow = Port::builder("/lite/uw").network(&e.net).open_blocking().unwrap();
    ow.connect_to_blocking("/real/ur", Carrier::Udp).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    ow.write(&Bottle::from_text("from lite over udp").unwrap()).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    drop(ow);
    let mut rd = rd;
    let _ = rd.0.kill();
    let out = rd.0.wait_with_output_text();
    assert!(
        out.lines().any(|l| l == "\"from lite over udp\"" || l == "from lite over udp"),
        "yarp read printed {out:?}"
    );
}
