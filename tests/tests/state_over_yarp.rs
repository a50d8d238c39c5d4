//! Across crates: a device's joint state streamed over yarp-lite the way YARP's
//! `controlBoard_nws_yarp` streams `state:o` (a `yarp::sig::Vector` of positions with a Stamp
//! envelope), read by a controller-side port and fed to the wbi model.

use std::time::Duration;

use devices::fake::{FakeMotionControl, FakeParams};
use devices::interfaces::ControlModes;
use devices::interfaces::{Encoders, PositionDirect};
use devices::ControlMode;
use nalgebra::DVector;
use wbi::dynamics::{self, Data, State};
use yarp_lite::name::NameServer;
use yarp_lite::{BufferedPort, Carrier, InputPolicy, Network, Port, Stamp};

#[test]
fn device_state_streams_as_a_stamped_yarp_vector_into_the_model() {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    let urdf = include_str!("../../wbi/tests/data/small.urdf");
    let model = wbi::Model::from_urdf_str(urdf, &wbi::ModelOptions::default()).unwrap();
    let names: Vec<String> = model.joints.iter().map(|j| j.name.clone()).collect();
    let mut dev = FakeMotionControl::new(FakeParams { axes: names, ..Default::default() }).unwrap();
    for a in 0..3 {
        dev.set_control_mode(a, ControlMode::PositionDirect).unwrap();
    }
    dev.set_positions(&[0.3, -0.1, 1.0]).unwrap();

    let state_o: BufferedPort<Vec<f64>> =
        Port::builder("/robot/part/state:o").network(&net).input(InputPolicy::Latest).buffered_blocking().unwrap();
    let state_i: BufferedPort<Vec<f64>> =
        Port::builder("/ctrl/state:i").network(&net).input(InputPolicy::Latest).buffered_blocking().unwrap();
    state_o.connect_to_blocking("/ctrl/state:i", Carrier::Tcp).unwrap();

    let mut q = vec![0.0; 3];
    let mut data = Data::new(&model);
    for _ in 0..10 {
        dev.advance(0.001);
        let stamp = dev.encoders(&mut q).unwrap();
        state_o.write_stamped(&q, stamp).unwrap();
    }
    // The newest sample, with its own stamp.
    let mut got = Vec::with_capacity(3);
    let mut last = Stamp::NONE;
    while let Some(s) = state_i.read_into(&mut got, Some(Duration::from_millis(500))).unwrap() {
        last = s;
        if last.count == 10 {
            break;
        }
    }
    assert!(last.is_valid(), "a stamped state");
    assert_eq!(last.count, 10);
    assert!((last.time - 0.010).abs() < 1e-9);
    assert_eq!(got, vec![0.3, -0.1, 1.0]);
    // The controller side turns it into model quantities.
    let st = State { joint_pos: DVector::from_vec(got), ..State::zeros(&model) };
    dynamics::gravity_forces(&model, &mut data, &st).unwrap();
    assert!((data.tau[2] - model.total_mass() * 9.81).abs() < 1e-9, "the base carries the weight");
}
