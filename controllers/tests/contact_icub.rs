//! iCub's contact patches come from its URDF's sole boxes: the bottom face of each foot's box,
//! its edges as the CoP bounds (not symmetric about the sole frame).

use controllers::contact::ContactPatch;
use wbi::dynamics::{self, Data, State};

#[test]
#[ignore = "needs icub-models"]
fn the_soles_patches_are_the_bottom_faces_of_their_boxes() {
    test_support::refs::require_icub_model();
    let model = wbi::icub::load_model(None, None, false).unwrap();
    // l_foot's box: centre (0.03, -0.005, 0.014), 0.16 x 0.072 x 0.001 m, in a frame the sole
    // frame sees at (0.0035, 0, 0.004) turned by π about x.
    for (sole, y) in [("l_sole", (0.031, 0.041)), ("r_sole", (0.041, 0.031))] {
        let p = ContactPatch::from_sole_box(&model, sole).unwrap();
        assert!(
            (p.placement.pos - nalgebra::Vector3::new(0.0, 0.0, -0.0105)).norm() < 1e-12,
            "{sole}: {:?}",
            p.placement
        );
        assert!((p.x.0 - 0.0535).abs() < 1e-12 && (p.x.1 - 0.1065).abs() < 1e-12, "{sole}: x {:?}", p.x);
        assert!((p.y.0 - y.0).abs() < 1e-12 && (p.y.1 - y.1).abs() < 1e-12, "{sole}: y {:?}", p.y);
    }
    // Standing at the zero posture, both patches lie on one plane, the soles' lowest points:
    // the plane the simulator puts on the floor.
    let mut d = Data::new(&model);
    let st = State::zeros(&model);
    dynamics::forward_kinematics(&model, &mut d, &st).unwrap();
    let z: Vec<f64> = ["l_sole", "r_sole"]
        .iter()
        .map(|s| {
            let p = ContactPatch::from_sole_box(&model, s).unwrap();
            p.world_pose(&dynamics::frame_pose(&model, &d, p.frame).unwrap()).pos.z
        })
        .collect();
    assert!((z[0] - z[1]).abs() < 1e-9, "{z:?}");
    assert!(matches!(
        ContactPatch::from_sole_box(&model, "no_frame"),
        Err(controllers::contact::ContactError::UnknownFrame(_))
    ));
    assert!(matches!(ContactPatch::from_sole_box(&model, "chest"), Err(controllers::contact::ContactError::NoBox(_))));
}
