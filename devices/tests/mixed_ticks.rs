//! A snapshot whose readings come from different ticks is detected from the stamps, counted
//! and reported, never passed off as one tick's: the boards of one server and the F/T sensor
//! of another, stepped apart.

use devices::fake::{FakeMotionControl, FakeParams};
use devices::nwc::{RemoteControlBoard, RemoteParams, RemoteSensorParams, RemoteSensors};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig, SensorServerKind, SensorServerSpec};
use devices::whole_body::{BaseSource, WholeBody, WholeBodyConfig};
use yarp_lite::name::NameServer;
use yarp_lite::Network;

fn host(net: &Network, robot: &str, axes: &[&str], ft: Option<&str>, clock: &str) -> Host {
    let dev = FakeMotionControl::new(FakeParams {
        axes: axes.iter().map(|s| s.to_string()).collect(),
        ft_sensors: ft.iter().map(|s| s.to_string()).collect(),
        ..Default::default()
    })
    .unwrap();
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: robot.into(),
        parts: vec![PartSpec { name: "part".into(), axes: axes.iter().map(|s| s.to_string()).collect() }],
        clock: ClockMode::Lockstep,
        clock_port: clock.into(),
        period: 0.001,
        republish: 0.01,
        safety: SafetyConfig::default(),
        sensors: ft
            .iter()
            .map(|f| SensorServerSpec {
                kind: SensorServerKind::MultipleAnalog,
                name: format!("/{robot}/ft"),
                ft: vec![f.to_string()],
                imu: vec![],
                base_link: None,
            })
            .collect(),
    };
    Host::start(net, Box::new(dev), cfg).unwrap()
}

#[test]
fn readings_from_different_ticks_are_detected_and_counted() {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    let a = host(&net, "a", &["j1", "j2", "j3"], None, "/clock");
    let b = host(&net, "b", &["x"], Some("ft"), "/clockb");
    // The small model, with an F/T sensor on its fixed joint.
    let urdf = include_str!("../../wbi/tests/data/small.urdf").replace(
        "</robot>",
        r#"<sensor name="ft" type="force_torque"><parent joint="tip"/><force_torque><frame>child</frame>
           <measure_direction>child_to_parent</measure_direction></force_torque></sensor></robot>"#,
    );
    let model =
        wbi::Model::from_urdf_str(&urdf, &wbi::ModelOptions { fixed_base: true, ..Default::default() }).unwrap();
    assert_eq!(model.ft_sensors.len(), 1);
    let board = RemoteControlBoard::connect(&net, RemoteParams::new("/a/part", "/wbi/part")).unwrap();
    let ft = RemoteSensors::connect(
        &net,
        RemoteSensorParams { remote: "/b/ft".into(), local: "/wbi/ft".into(), timeout: 0.05 },
    )
    .unwrap();
    let cfg = WholeBodyConfig { base: BaseSource::GroundTruth, ..Default::default() };
    let mut wb = WholeBody::new(model, vec![Box::new(board)], vec![Box::new(ft)], cfg).unwrap();
    wb.use_remote_clock(&net, "/clock/rpc", "/wbi/clock:o").unwrap();
    // Both servers at tick 10: one tick's readings.
    a.step_and_wait(10);
    b.step_and_wait(10);
    wb.wait_for_tick(10, std::time::Duration::from_secs(2)).unwrap();
    assert!(wb.update().unwrap().consistent);
    assert_eq!(wb.mixed_updates(), 0);
    // The boards at tick 20, the F/T sensor still at 10: detected, counted.
    a.step_and_wait(10);
    let board = wb.boards_mut()[0].as_any_mut().downcast_mut::<RemoteControlBoard>().unwrap();
    board.wait_for_stamp(20, std::time::Duration::from_secs(2)).unwrap();
    assert!(!wb.update().unwrap().consistent);
    assert_eq!(wb.mixed_updates(), 1);
    // Together again.
    b.step_and_wait(10);
    wb.wait_for_tick(20, std::time::Duration::from_secs(2)).unwrap();
    assert!(wb.update().unwrap().consistent);
    assert_eq!(wb.mixed_updates(), 1);
}
