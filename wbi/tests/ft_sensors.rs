//! F/T sensor metadata from the URDF's `<sensor type="force_torque">` elements: the six iCub
//! sensors of `shared/design/icub-model.md`, with their frames and the links on each side.

use wbi::sensors::MeasureDirection;
use wbi::{Model, ModelOptions};

#[test]
#[ignore = "needs icub-models"]
fn icub_has_its_six_ft_sensors_with_frames_and_sides() {
    let path = test_support::refs::require_icub_model();
    let m =
        Model::from_urdf_file(&path, &ModelOptions { joints: Some(&wbi::icub::THESIS_JOINTS), ..Default::default() })
            .unwrap();
    let expect = [
        ("l_leg_ft", "l_leg_ft_sensor", "l_hip_2", "l_hip_3"),
        ("r_leg_ft", "r_leg_ft_sensor", "r_hip_2", "r_hip_3"),
        ("l_foot_ft", "l_foot_ft_sensor", "l_ankle_2", "l_foot"),
        ("r_foot_ft", "r_foot_ft_sensor", "r_ankle_2", "r_foot"),
        ("l_arm_ft", "l_arm_ft_sensor", "l_shoulder_3", "l_upper_arm"),
        ("r_arm_ft", "r_arm_ft_sensor", "r_shoulder_3", "r_upper_arm"),
    ];
    assert_eq!(m.ft_sensors.len(), 6, "{:?}", m.ft_sensors.iter().map(|s| &s.name).collect::<Vec<_>>());
    for (name, joint, parent, child) in expect {
        let s = m.ft_sensors.iter().find(|s| s.name == name).unwrap_or_else(|| panic!("sensor {name}"));
        assert_eq!((s.joint.as_str(), s.parent_link.as_str(), s.child_link.as_str()), (joint, parent, child));
        assert_eq!(s.direction, MeasureDirection::ChildToParent);
        assert!(s.child_side.iter().any(|l| l == child));
        assert!(!s.child_side.iter().any(|l| l == parent), "{name}: the parent link is not on the child side");
        assert_eq!(m.frames[s.frame].name, name, "the sensor is an addressable frame");
        assert!(m.frame(joint).is_some(), "the sensor joint is an addressable frame");
    }
    assert!(
        m.frame("imu_frame").is_some() && m.frame("l_sole").is_some() && m.frame("r_sole").is_some(),
        "IMU and sole frames"
    );
    let foot = m.ft_sensors.iter().find(|s| s.name == "l_foot_ft").unwrap();
    assert!(foot.child_side.iter().any(|l| l == "l_sole"), "the sole lies beyond the foot sensor");
    // the arm sensors are expressed in the child frame
    let arm = m.ft_sensors.iter().find(|s| s.name == "l_arm_ft").unwrap();
    let f = &m.frames[arm.frame];
    let child = &m.frames[m.frame("l_upper_arm").unwrap()];
    assert_eq!((f.body, f.placement), (child.body, child.placement));
}

#[test]
fn sensor_elements_inside_gazebo_tags_are_not_sensors_and_bad_ones_are_errors() {
    let urdf = r#"<robot name="r">
      <link name="a"/><link name="b"/>
      <joint name="ft_joint" type="fixed"><parent link="a"/><child link="b"/><origin xyz="0 0 0.1"/></joint>
      <gazebo reference="ft_joint"><sensor name="plugin" type="force_torque"><force_torque><frame>child</frame></force_torque></sensor></gazebo>
      <sensor name="ft" type="force_torque"><parent joint="ft_joint"/>
        <force_torque><frame>sensor</frame><measure_direction>parent_to_child</measure_direction></force_torque>
        <origin xyz="0 0 0.01" rpy="0 0 0"/></sensor>
    </robot>"#;
    let m = Model::from_urdf_str(urdf, &ModelOptions::default()).unwrap();
    assert_eq!(m.ft_sensors.len(), 1);
    assert_eq!(m.ft_sensors[0].direction, MeasureDirection::ParentToChild);
    let f = &m.frames[m.ft_sensors[0].frame];
    assert!((f.placement.pos.z - 0.11).abs() < 1e-15, "joint origin then sensor origin");
    let bad = urdf.replace("<parent joint=\"ft_joint\"/>", "<parent joint=\"nope\"/>");
    assert!(Model::from_urdf_str(&bad, &ModelOptions::default()).is_err());
}
