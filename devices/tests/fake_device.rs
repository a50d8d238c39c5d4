//! The interfaces through `fake_motion_control`, created by the registry from a config:
//! modes gate references, NaN and out-of-range references are refused (not integrated), and
//! bad configurations are clear errors.

use devices::fake::FakeMotionControl;
use devices::interfaces::*;
use devices::{ControlMode, ControlModeVocab, DeviceError, Registry};

const CONFIG: &str = r#"[
  {"name": "left_leg", "driver": "fake_motion_control",
   "params": {"axes": ["hip_pitch", "knee", "ankle"], "limits": [[-1.5, 1.5], [-2.0, 0.1], [-0.5, 0.5]], "max_torque": 20}}
]"#;

fn leg() -> Box<dyn devices::Device> {
    Registry::new().create_all(CONFIG).unwrap().pop().unwrap().1
}

#[test]
fn references_are_tracked_in_their_mode() {
    let mut d = leg();
    assert_eq!(d.driver(), "fake_motion_control");
    assert_eq!(d.axis_info().unwrap().axes(), 3);
    assert_eq!(d.axis_info().unwrap().axis_index("knee").unwrap(), 1);
    d.position_control().unwrap().set_ref_speed(1, 2.0).unwrap();
    d.position_control().unwrap().position_move(1, -1.0).unwrap();
    d.control_modes().unwrap().set_control_mode(2, ControlMode::Velocity).unwrap();
    d.velocity_control().unwrap().velocity_move(2, 0.1).unwrap();
    let fake: &mut FakeMotionControl = d.as_any_mut().downcast_mut().expect("the registry built a FakeMotionControl");
    for _ in 0..1000 {
        fake.advance(0.001);
    }
    let mut q = [0.0; 3];
    let stamp = fake.encoders(&mut q).unwrap();
    assert_eq!(stamp.count, 1000);
    assert!((stamp.time - 1.0).abs() < 1e-9);
    assert!((q[1] + 1.0).abs() < 1e-9, "position mode reached its target at 2 rad/s: {q:?}");
    assert!((q[2] - 0.1).abs() < 1e-9, "velocity mode integrated 0.1 rad/s for 1 s: {q:?}");
    assert!(fake.motion_done(1).unwrap());
}

#[test]
fn bad_references_are_refused_not_integrated() {
    let mut d = leg();
    let tc = d.torque_control().unwrap();
    assert!(matches!(tc.set_ref_torque(0, 1.0), Err(DeviceError::WrongMode { needed: "torq", .. })));
    d.control_modes().unwrap().set_control_modes(&[ControlMode::Torque; 3]).unwrap();
    let tc = d.torque_control().unwrap();
    assert_eq!(tc.set_ref_torque(0, f64::NAN), Err(DeviceError::NotFinite { what: "torque reference", axis: 0 }));
    assert!(matches!(tc.set_ref_torque(1, 25.0), Err(DeviceError::OutOfBounds { .. })));
    assert!(matches!(tc.set_ref_torques(&[1.0, f64::INFINITY, 0.0]), Err(DeviceError::NotFinite { .. })));
    let mut r = [9.0; 3];
    tc.ref_torques(&mut r).unwrap();
    assert_eq!(r, [0.0; 3], "nothing was taken from the refused calls");
    assert!(matches!(tc.set_ref_torques(&[1.0]), Err(DeviceError::Size { expected: 3, .. })));
    assert!(matches!(tc.set_ref_torque(7, 1.0), Err(DeviceError::OutOfRange { .. })));
    let pid = Pid { kp: -1.0, ..Default::default() };
    assert!(matches!(d.pid_control().unwrap().set_pid(PidKind::Torque, 0, pid), Err(DeviceError::InvalidValue { .. })));
    d.control_modes().unwrap().set_control_mode(0, ControlMode::Position).unwrap();
    assert!(matches!(d.position_control().unwrap().position_move(0, 3.0), Err(DeviceError::OutOfBounds { .. })));
}

#[test]
fn bad_configurations_are_clear_errors() {
    let r = Registry::new();
    let e = r.create_all(r#"[{"name": "x", "driver": "nope"}]"#).err().unwrap();
    assert!(
        e.to_string().contains("no device driver named \"nope\"") && e.to_string().contains("fake_motion_control"),
        "{e}"
    );
    let e = r.create_all(r#"[{"name": "x", "driver": "fake_motion_control", "params": {"axes": []}}]"#).err().unwrap();
    assert!(e.to_string().contains("device x") && e.to_string().contains("axes is empty"), "{e}");
    let e = r
        .create_all(
            r#"[{"name": "x", "driver": "fake_motion_control", "params": {"axes": ["a"], "limits": [[1, 0]]}}]"#,
        )
        .err()
        .unwrap();
    assert!(e.to_string().contains("not an interval"), "{e}");
    let e = r
        .create_all(r#"[{"name": "x", "driver": "fake_motion_control", "params": {"axes": ["a"], "bogus": 1}}]"#)
        .err()
        .unwrap();
    assert!(e.to_string().contains("unknown field"), "{e}");
    assert!(r.create_all("not json").is_err());
    assert_eq!(ControlMode::from_vocab("torq"), Some(ControlMode::Torque));
    assert_eq!(ControlMode::PositionDirect.vocab(), "posd");
}
