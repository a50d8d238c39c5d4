//! What the view draws over the robot, computed on the server with the WBI's model (the
//! same kinematics and F/T conventions the controllers use, tested against Pinocchio and
//! iDynTree), so that the page only draws numbers it is given:
//!
//! - each foot's contact wrench from its F/T sensor: what the floor exerts on the foot,
//!   quasi-static (the foot's weight below the sensor included, its acceleration neglected:
//!   [`wbi::estimation::static_contact_wrench`]), drawn as the force at the foot's CoP;
//! - each foot's CoP on its sole's contact plane, for a foot in contact (a vertical force
//!   above [`CONTACT_ON`], left below [`CONTACT_OFF`]);
//! - the CoM, and under it its ground projection;
//! - the support polygon: the convex hull of the sole patches of the feet in contact;
//! - an external push while it acts, at the origin of the link it acts on;
//! - the base pose, when the robot publishes no ground truth: the WBI's own estimate from
//!   leg kinematics ([`wbi::estimation::BaseEstimator`]), flagged as estimated.

use controllers::contact::{centre_of_pressure, ContactPatch};
use devices::proto::status::AppliedWrench;
use nalgebra::Vector6;
use wbi::dynamics::{self, Data, State};
use wbi::estimation::{static_contact_wrench, wrench_at, BaseEstimator, BaseEstimatorConfig};
use wbi::spatial::{Force, Se3, V3};
use wbi::Model;

/// A foot enters contact above this vertical force (N), as the WBI's base estimator decides.
pub const CONTACT_ON: f64 = 30.0;
/// ...and leaves it below this one (N).
pub const CONTACT_OFF: f64 = 15.0;

/// What a log records of one foot's measured contact: its normal force (N) and its CoP in
/// the foot's contact frame (m; `None`: none).
pub type LoggedFoot = (f64, Option<(f64, f64)>);

/// One foot's overlay, world frame (m, N).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FootOverlay {
    /// Whether its F/T sensor was read.
    pub measured: bool,
    /// In contact (hysteresis on the vertical force).
    pub contact: bool,
    /// The sole frame's origin.
    pub sole: [f64; 3],
    /// The contact force (what the floor exerts on the foot).
    pub force: [f64; 3],
    /// The CoP on the contact plane, when in contact.
    pub cop: Option<[f64; 3]>,
}

/// Everything drawn over the robot at one instant.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overlays {
    /// The CoM.
    pub com: [f64; 3],
    /// Left foot, then right foot.
    pub feet: Vec<FootOverlay>,
    /// The support polygon's corners, counter-clockwise seen from above.
    pub support: Vec<[f64; 3]>,
    /// A push acting now: the point it acts at, and its force.
    pub push: Option<([f64; 3], [f64; 3])>,
    /// The base pose drawn (position, quaternion x y z w), and whether it is the WBI's
    /// estimate rather than the robot's ground truth.
    pub base: Option<([f64; 7], bool)>,
}

struct Foot {
    /// Its index in [`FEET`] (and in the measurements given to `update`).
    k: usize,
    sole: usize,
    sensor: usize,
    patch: ContactPatch,
}

/// The overlays' computation for one model (see the module).
pub struct OverlayModel {
    model: Model,
    data: Data,
    st: State,
    /// Per model joint: its index among the view's joints.
    from_view: Vec<Option<usize>>,
    feet: Vec<Foot>,
    ft: Vec<Force>,
    contact: Vec<bool>,
    estimator: Option<BaseEstimator>,
    qd: Vec<f64>,
    q: Vec<f64>,
    corners: Vec<[f64; 3]>,
    out: Overlays,
}

/// The iCub's feet: sole frames and their F/T sensors (the model's names).
pub const FEET: [(&str, &str); 2] = [("l_sole", "l_foot_ft"), ("r_sole", "r_foot_ft")];

impl OverlayModel {
    /// The overlays of `model` for a view whose joints are `joints` (by name; the model's
    /// joints not among them stay at 0). Feet whose sole, sensor or box the model lacks are
    /// left out.
    pub fn new(model: Model, joints: &[String]) -> OverlayModel {
        let from_view = model.joints.iter().map(|j| joints.iter().position(|n| *n == j.name)).collect();
        let feet: Vec<Foot> = FEET
            .iter()
            .enumerate()
            .filter_map(|(k, (sole, sensor))| {
                Some(Foot {
                    k,
                    sole: model.frame(sole)?,
                    sensor: model.ft_sensors.iter().position(|s| s.name == *sensor)?,
                    patch: ContactPatch::from_sole_box(&model, sole).ok()?,
                })
            })
            .collect();
        let estimator = (feet.len() == FEET.len() && model.base_dofs() == 6)
            .then(|| {
                let cfg =
                    BaseEstimatorConfig { contact_on: CONTACT_ON, contact_off: CONTACT_OFF, ..Default::default() };
                BaseEstimator::new(&model, cfg, Se3::IDENTITY).ok()
            })
            .flatten();
        OverlayModel {
            data: Data::new(&model),
            st: State::zeros(&model),
            ft: vec![Force::ZERO; model.ft_sensors.len()],
            contact: vec![false; feet.len()],
            qd: vec![0.0; model.n_joints()],
            q: vec![0.0; model.n_joints()],
            corners: Vec::with_capacity(4 * FEET.len()),
            out: Overlays { feet: vec![FootOverlay::default(); feet.len()], ..Default::default() },
            from_view,
            feet,
            estimator,
            model,
        }
    }

    /// Feet the overlays have (sole frame names).
    pub fn feet(&self) -> Vec<&str> {
        self.feet.iter().map(|f| self.model.frames[f.sole].name.as_str()).collect()
    }

    /// Whether the base can be estimated when the robot publishes no ground truth.
    pub fn can_estimate_base(&self) -> bool {
        self.estimator.is_some()
    }

    /// The overlays for the view's joint positions `q`, the robot's ground-truth base pose if
    /// it has one (position, quaternion x y z w), each foot's F/T measurement in [`FEET`]'s
    /// order (the sensor's frame, force first; `None`: not read), and a push (drawn if it acts at `time`).
    pub fn update(
        &mut self,
        q: &[f64],
        truth: Option<&[f64; 7]>,
        ft: &[Option<[f64; 6]>],
        push: Option<&AppliedWrench>,
        time: f64,
    ) -> &Overlays {
        for (k, v) in self.from_view.iter().enumerate() {
            self.st.joint_pos[k] = v.and_then(|i| q.get(i).copied()).filter(|x| x.is_finite()).unwrap_or(0.0);
        }
        for f in &self.feet {
            self.ft[f.sensor] = match ft.get(f.k).copied().flatten() {
                Some(w) => Force::new(V3::new(w[0], w[1], w[2]), V3::new(w[3], w[4], w[5])),
                None => Force::ZERO,
            };
        }
        let all_feet_read = self.feet.iter().all(|f| ft.get(f.k).is_some_and(Option::is_some));
        self.out.base = match (truth, &mut self.estimator) {
            (Some(p), _) => {
                self.st.base = pose_of(p);
                Some((*p, false))
            }
            (None, Some(e)) if all_feet_read => {
                self.q.copy_from_slice(self.st.joint_pos.as_slice());
                match e.update(&self.model, &self.q, &self.qd, &self.ft, &mut self.st) {
                    Ok(()) => Some((pose_array(&self.st.base), true)),
                    Err(_) => None,
                }
            }
            _ => None,
        };
        if self.out.base.is_none() {
            self.st.base = Se3::IDENTITY;
        }
        if dynamics::com_and_jacobian(&self.model, &mut self.data, &self.st).is_err()
            || dynamics::forward_kinematics(&self.model, &mut self.data, &self.st).is_err()
        {
            return &self.out;
        }
        self.out.com = self.data.com.into();
        self.out.support.clear();
        self.corners.clear();
        for (k, f) in self.feet.iter().enumerate() {
            let o = &mut self.out.feet[k];
            let Ok(sole) = dynamics::frame_pose(&self.model, &self.data, f.sole) else { continue };
            o.sole = sole.pos.into();
            o.measured = ft.get(f.k).is_some_and(Option::is_some);
            if !o.measured {
                (o.contact, o.force, o.cop) = (false, [0.0; 3], None);
                self.contact[k] = false;
                continue;
            }
            let Ok(w) = static_contact_wrench(&self.model, &self.data, f.sensor, &self.ft[f.sensor]) else { continue };
            let w = wrench_at(&w, &sole.pos);
            let fz = w[2];
            self.contact[k] = if self.contact[k] { fz > CONTACT_OFF } else { fz > CONTACT_ON };
            o.contact = self.contact[k];
            o.force = [w[0], w[1], w[2]];
            let c = sole.compose(&f.patch.placement);
            o.cop = if o.contact { cop_world(&c, &sole.pos, &w) } else { None };
            if o.contact {
                let p = &f.patch;
                for (x, y) in [(-p.x.0, -p.y.0), (p.x.1, -p.y.0), (p.x.1, p.y.1), (-p.x.0, p.y.1)] {
                    self.corners.push(c.apply(&V3::new(x, y, 0.0)).into());
                }
            }
        }
        convex_hull_xy(&mut self.corners, &mut self.out.support);
        self.out.push = push.filter(|p| p.acts_at(time)).and_then(|p| {
            let frame = self.model.frame(&p.link)?;
            let at = dynamics::frame_pose(&self.model, &self.data, frame).ok()?;
            Some((at.pos.into(), [p.wrench[0], p.wrench[1], p.wrench[2]]))
        });
        &self.out
    }
}

impl OverlayModel {
    /// The overlays of a logged instant ([`super::replay`]): joint positions `q` (the view's
    /// order), the base pose (position, quaternion x y z w), and per foot of [`FEET`] what the
    /// log recorded of its measured contact wrench: the normal force and the CoP in the
    /// foot's contact frame (`None`: not logged). The force is drawn along the contact
    /// normal (the log keeps no tangential force).
    pub fn update_logged(&mut self, q: &[f64], base: &[f64; 7], feet: &[Option<LoggedFoot>]) -> &Overlays {
        for (k, v) in self.from_view.iter().enumerate() {
            self.st.joint_pos[k] = v.and_then(|i| q.get(i).copied()).filter(|x| x.is_finite()).unwrap_or(0.0);
        }
        self.st.base = pose_of(base);
        self.out.base = Some((*base, false));
        self.out.push = None;
        if dynamics::com_and_jacobian(&self.model, &mut self.data, &self.st).is_err()
            || dynamics::forward_kinematics(&self.model, &mut self.data, &self.st).is_err()
        {
            return &self.out;
        }
        self.out.com = self.data.com.into();
        self.corners.clear();
        for (k, f) in self.feet.iter().enumerate() {
            let o = &mut self.out.feet[k];
            let Ok(sole) = dynamics::frame_pose(&self.model, &self.data, f.sole) else { continue };
            o.sole = sole.pos.into();
            let logged = feet.get(f.k).copied().flatten();
            o.measured = logged.is_some();
            let (fz, cop) = logged.unwrap_or((0.0, None));
            self.contact[k] = if self.contact[k] { fz > CONTACT_OFF } else { fz > CONTACT_ON };
            o.contact = self.contact[k];
            let c = sole.compose(&f.patch.placement);
            o.force = (c.rot.column(2) * fz).into();
            o.cop = cop.filter(|_| o.contact).map(|(x, y)| c.apply(&V3::new(x, y, 0.0)).into());
            if o.contact {
                let p = &f.patch;
                for (x, y) in [(-p.x.0, -p.y.0), (p.x.1, -p.y.0), (p.x.1, p.y.1), (-p.x.0, p.y.1)] {
                    self.corners.push(c.apply(&V3::new(x, y, 0.0)).into());
                }
            }
        }
        convex_hull_xy(&mut self.corners, &mut self.out.support);
        &self.out
    }

    /// The model's frames of the feet ([`FEET`]'s sole names) it has, by their index there.
    pub fn foot_names(&self) -> Vec<(usize, &str)> {
        self.feet.iter().map(|f| (f.k, self.model.frames[f.sole].name.as_str())).collect()
    }
}

/// The CoP (world) of a wrench given world-aligned at `sole_pos`, on the contact plane of
/// the contact frame `c` (world pose).
fn cop_world(c: &Se3, sole_pos: &V3, w: &Vector6<f64>) -> Option<[f64; 3]> {
    let f = V3::new(w[0], w[1], w[2]);
    let m = V3::new(w[3], w[4], w[5]) - (c.pos - sole_pos).cross(&f);
    let (fc, mc) = (c.rot.transpose() * f, c.rot.transpose() * m);
    let (x, y) = centre_of_pressure(&Vector6::new(fc.x, fc.y, fc.z, mc.x, mc.y, mc.z))?;
    Some(c.apply(&V3::new(x, y, 0.0)).into())
}

fn pose_of(p: &[f64; 7]) -> Se3 {
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(p[6], p[3], p[4], p[5]));
    Se3::new(q.to_rotation_matrix().into_inner(), V3::new(p[0], p[1], p[2]))
}

fn pose_array(x: &Se3) -> [f64; 7] {
    let q = nalgebra::UnitQuaternion::from_matrix(&x.rot);
    [x.pos.x, x.pos.y, x.pos.z, q.i, q.j, q.k, q.w]
}

/// The convex hull of `points` in the horizontal plane (Andrew's monotone chain),
/// counter-clockwise from above, into `out`; each corner keeps its height.
pub fn convex_hull_xy(points: &mut [[f64; 3]], out: &mut Vec<[f64; 3]>) {
    out.clear();
    points.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    if points.len() < 3 {
        out.extend_from_slice(points);
        return;
    }
    let cross =
        |o: &[f64; 3], a: &[f64; 3], b: &[f64; 3]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let n = points.len();
    for pass in 0..2 {
        let start = out.len();
        for i in 0..n {
            let p = if pass == 0 { points[i] } else { points[n - 1 - i] };
            while out.len() >= start + 2 && cross(&out[out.len() - 2], &out[out.len() - 1], &p) <= 0.0 {
                out.pop();
            }
            out.push(p);
        }
        out.pop(); // each chain's last point starts the other
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hull_of_two_feet_is_their_outline_and_interior_points_are_dropped() {
        // Two 0.1 × 0.05 rectangles side by side, 0.1 apart, and a point inside.
        let mut pts = vec![
            [0.0, 0.0, 0.0],
            [0.1, 0.0, 0.0],
            [0.1, 0.05, 0.0],
            [0.0, 0.05, 0.0],
            [0.0, 0.15, 0.0],
            [0.1, 0.15, 0.0],
            [0.1, 0.2, 0.0],
            [0.0, 0.2, 0.0],
            [0.05, 0.1, 0.0],
        ];
        let mut hull = Vec::new();
        convex_hull_xy(&mut pts, &mut hull);
        assert_eq!(hull, vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.2, 0.0], [0.0, 0.2, 0.0]]);
        // Counter-clockwise: positive area.
        let area: f64 = (0..hull.len())
            .map(|i| {
                let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum::<f64>()
            / 2.0;
        assert!((area - 0.02).abs() < 1e-12, "{area}");
        let mut two = vec![[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]];
        convex_hull_xy(&mut two, &mut hull);
        assert_eq!(hull.len(), 2);
    }

    #[test]
    fn a_cop_on_a_tilted_contact_plane_is_where_the_force_acts() {
        // A contact frame turned 90° about z and lifted; a 100 N normal force at (0.02, -0.01)
        // of the contact plane, given about a sole origin 1 cm above the contact origin.
        let rot = nalgebra::Rotation3::from_axis_angle(&V3::z_axis(), std::f64::consts::FRAC_PI_2).into_inner();
        let c = Se3::new(rot, V3::new(1.0, 2.0, 0.0));
        let sole = V3::new(1.0, 2.0, 0.01);
        let at = c.apply(&V3::new(0.02, -0.01, 0.0));
        let f = V3::new(3.0, -2.0, 100.0);
        let m = (at - sole).cross(&f);
        let w = Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z);
        let cop = cop_world(&c, &sole, &w).unwrap();
        for k in 0..3 {
            assert!((cop[k] - at[k]).abs() < 1e-12, "{cop:?} vs {at:?}");
        }
        // Pulling, not pushing: no CoP.
        assert_eq!(cop_world(&c, &sole, &(-w)), None);
    }
}
