//! Rigid contacts of the balancing controllers (thesis §2.4): where a foot's contact patch is,
//! and the linear inequalities that keep its wrench physical: the friction pyramid (2.22),
//! torsional friction (2.23), the centre of pressure inside the foot (2.20) and a unilateral
//! normal force (2.24).
//!
//! A contact wrench `f = (F, τ)` is the one the ground exerts on the robot, expressed in the
//! *contact frame*. That frame's origin lies on the contact plane, its z axis is the plane's
//! normal into the robot, and the torque is taken about the origin. The constraints are then
//! constant, whatever the robot's pose: the controllers keep them in the QP and update only
//! the equations that relate the wrenches to the robot's momentum.
//!
//! Each constraint is derived below from its geometric meaning, because three of the printed
//! ones carry slips:
//! - **(2.22)'s matrix** writes `+μ` where its own inequalities, `±F_x ± F_y − μ F_z ≤ 0`,
//!   have `−μ`.
//! - **(2.23)** bounds the torsional torque by `μ_s F_z`, which compares N m with N. The
//!   coefficient must be a length: the torsional friction coefficient `μ_τ` (m) here.
//! - **(2.20)'s derivation** swaps the y bounds. With `CoP_y = τ_x / F_z`, the bounds
//!   `−a^l_y ≤ CoP_y ≤ a^u_y` give `τ_x − a^u_y F_z ≤ 0` and `−τ_x − a^l_y F_z ≤ 0`; the text
//!   has `a^u_y` with `−τ_x`. This shows only on a foot that is not symmetric about its
//!   frame, which iCub's is not.

use nalgebra::Vector6;
use wbi::spatial::{Se3, V3};
use wbi::Model;

/// Number of inequality rows per contact: 4 friction, 2 torsional, 4 CoP, 1 normal force.
pub const ROWS_PER_CONTACT: usize = 11;

/// Errors building a contact.
#[derive(Debug, thiserror::Error)]
pub enum ContactError {
    /// No frame of that name.
    #[error("no frame {0:?} in the model")]
    UnknownFrame(String),
    /// The frame's link has no box collision element.
    #[error("{0:?} has no box collision element to take the contact patch from")]
    NoBox(String),
    /// A parameter out of range.
    #[error("{what} = {value} is invalid: {why}")]
    Invalid {
        /// Which parameter.
        what: &'static str,
        /// Its value.
        value: f64,
        /// Why.
        why: &'static str,
    },
}

/// A rectangular contact patch fixed to a frame of the robot.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactPatch {
    /// The model frame the patch is fixed to (e.g. `l_sole`).
    pub frame: usize,
    /// The contact frame in that frame. Its origin is on the contact plane and its z axis is
    /// the normal into the robot.
    pub placement: Se3,
    /// How far the patch extends from the contact frame's origin along its x axis: backwards
    /// (`a^l_x`, ≥ 0) and forwards (`a^u_x`, ≥ 0), in metres.
    pub x: (f64, f64),
    /// The same along y: to the right (`a^l_y`) and to the left (`a^u_y`).
    pub y: (f64, f64),
}

impl ContactPatch {
    /// The patch of a sole frame: the bottom face of the box collision element of the sole's
    /// link (iCub's feet are boxes). The contact frame keeps the sole frame's axes, with its
    /// origin moved along the normal onto that face. The bounds are the face's edges, not
    /// symmetric about the origin in general: on iCub the box's centre is 26.5 mm ahead of the
    /// sole frame and 10.5 mm below it (the face). The sole's z axis must be the box's normal
    /// (it is on iCub, up to sign).
    pub fn from_sole_box(model: &Model, sole: &str) -> Result<ContactPatch, ContactError> {
        let f = model.frame(sole).ok_or_else(|| ContactError::UnknownFrame(sole.into()))?;
        let fr = &model.frames[f];
        // The boxes of the links merged into the sole's body, seen from the sole frame.
        let sole_in_body = fr.placement;
        let best = model
            .collision_boxes
            .iter()
            .filter(|b| model.frames[b.frame].body == fr.body)
            .map(|b| {
                let box_in_body = model.frames[b.frame].placement.compose(&b.placement);
                (sole_in_body.inverse().compose(&box_in_body), b.size)
            })
            // The box nearest the sole frame.
            .min_by(|a, b| a.0.pos.norm().total_cmp(&b.0.pos.norm()))
            .ok_or_else(|| ContactError::NoBox(sole.into()))?;
        let (pose, size) = best;
        // The box's half-extents along the sole's axes (the box is axis-aligned with the sole
        // up to a rotation by multiples of 90°).
        let half = pose.rot.map(f64::abs) * (size / 2.0);
        let (c, z_normal) = (pose.pos, pose.rot.column(2).into_owned());
        let aligned = (0..3).any(|k| (pose.rot.column(k).z.abs() - 1.0).abs() < 1e-9);
        if !aligned || z_normal.norm() < 0.5 {
            return Err(ContactError::NoBox(format!("{sole} (its box is not aligned with the sole's z axis)")));
        }
        // The face on the side the sole's z points away from (the floor side).
        let bottom = c.z - half.z;
        let placement = Se3::new(nalgebra::Matrix3::identity(), V3::new(0.0, 0.0, bottom));
        Ok(ContactPatch { frame: f, placement, x: (half.x - c.x, half.x + c.x), y: (half.y - c.y, half.y + c.y) })
    }

    /// A patch with the given contact frame and bounds (each ≥ 0, and the patch not empty).
    pub fn new(frame: usize, placement: Se3, x: (f64, f64), y: (f64, f64)) -> Result<ContactPatch, ContactError> {
        for (what, v) in
            [("x lower bound", x.0), ("x upper bound", x.1), ("y lower bound", y.0), ("y upper bound", y.1)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ContactError::Invalid {
                    what,
                    value: v,
                    why: "a distance from the origin, finite and ≥ 0",
                });
            }
        }
        if x.0 + x.1 <= 0.0 || y.0 + y.1 <= 0.0 {
            return Err(ContactError::Invalid { what: "patch size", value: 0.0, why: "the rectangle is empty" });
        }
        Ok(ContactPatch { frame, placement, x, y })
    }

    /// The same patch with every edge moved `margin` metres inwards: a CoP bound that keeps
    /// the centre of pressure that far from the real edges, against model and torque errors
    /// (a CoP planned on the edge leaves nothing before the foot rolls).
    pub fn shrunk(&self, margin: f64) -> Result<ContactPatch, ContactError> {
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(ContactError::Invalid { what: "CoP margin", value: margin, why: "finite and ≥ 0" });
        }
        let (x, y) = ((self.x.0 - margin, self.x.1 - margin), (self.y.0 - margin, self.y.1 - margin));
        if x.0 < 0.0 || x.1 < 0.0 || y.0 < 0.0 || y.1 < 0.0 {
            return Err(ContactError::Invalid {
                what: "CoP margin",
                value: margin,
                why: "larger than the distance from the contact origin to an edge of the patch",
            });
        }
        ContactPatch::new(self.frame, self.placement, x, y)
    }

    /// The contact frame's world pose, given the world pose of the frame it is fixed to.
    pub fn world_pose(&self, frame_pose: &Se3) -> Se3 {
        frame_pose.compose(&self.placement)
    }
}

/// Friction parameters of a contact.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Friction {
    /// Static friction coefficient μ_s of the tangential force.
    pub mu: f64,
    /// Torsional friction coefficient μ_τ (m): `|τ_z| ≤ μ_τ F_z`.
    pub torsional: f64,
    /// Smallest normal force the contact must keep (N), `≥ 0`: a margin against lifting off.
    pub min_normal: f64,
}

impl Friction {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), ContactError> {
        for (what, v) in [("mu", self.mu), ("torsional", self.torsional), ("min_normal", self.min_normal)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ContactError::Invalid { what, value: v, why: "finite and ≥ 0" });
            }
        }
        Ok(())
    }
}

/// The inequalities `G f ≤ h` of one contact's wrench (contact frame, force first), written
/// into `g` (11 rows of 6) and `h` (11). Rows, in order:
/// - 0-3, the friction pyramid: `±F_x ± F_y − μ F_z ≤ 0`. It is inscribed in the cone: its
///   edges are the chords between the cone's points on the x and y axes.
/// - 4-5, torsional friction: `±τ_z − μ_τ F_z ≤ 0`.
/// - 6-9, the centre of pressure inside the patch. For a force at `p` on the contact plane,
///   `τ = p × F` gives `CoP_x = −τ_y / F_z` and `CoP_y = τ_x / F_z`. The bounds
///   `−a^l ≤ CoP ≤ a^u` then read `−τ_y − a^u_x F_z ≤ 0`, `τ_y − a^l_x F_z ≤ 0`,
///   `τ_x − a^u_y F_z ≤ 0` and `−τ_x − a^l_y F_z ≤ 0`.
/// - 10, the normal force: `−F_z ≤ −F_min`.
pub fn constraint_rows(
    patch: &ContactPatch,
    friction: &Friction,
    g: &mut [[f64; 6]; ROWS_PER_CONTACT],
    h: &mut [f64; ROWS_PER_CONTACT],
) {
    let mu = friction.mu;
    let (xl, xu) = patch.x;
    let (yl, yu) = patch.y;
    *g = [
        [1.0, 1.0, -mu, 0.0, 0.0, 0.0],
        [1.0, -1.0, -mu, 0.0, 0.0, 0.0],
        [-1.0, 1.0, -mu, 0.0, 0.0, 0.0],
        [-1.0, -1.0, -mu, 0.0, 0.0, 0.0],
        [0.0, 0.0, -friction.torsional, 0.0, 0.0, 1.0],
        [0.0, 0.0, -friction.torsional, 0.0, 0.0, -1.0],
        [0.0, 0.0, -xu, 0.0, -1.0, 0.0],
        [0.0, 0.0, -xl, 0.0, 1.0, 0.0],
        [0.0, 0.0, -yu, 1.0, 0.0, 0.0],
        [0.0, 0.0, -yl, -1.0, 0.0, 0.0],
        [0.0, 0.0, -1.0, 0.0, 0.0, 0.0],
    ];
    *h = [0.0; ROWS_PER_CONTACT];
    h[10] = -friction.min_normal;
}

/// The centre of pressure of a contact wrench (contact frame, force first): where on the
/// contact plane the normal force acts, `(−τ_y / F_z, τ_x / F_z)`; `None` without a normal
/// force.
pub fn centre_of_pressure(f: &Vector6<f64>) -> Option<(f64, f64)> {
    (f[2] > 0.0).then(|| (-f[4] / f[2], f[3] / f[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn patch() -> ContactPatch {
        // Asymmetric on both axes, as iCub's soles are about their frames.
        ContactPatch::new(0, Se3::IDENTITY, (0.0535, 0.1065), (0.031, 0.041)).unwrap()
    }

    const FRICTION: Friction = Friction { mu: 0.5, torsional: 0.01, min_normal: 0.0 };

    fn rows(f: &Vector6<f64>) -> [f64; ROWS_PER_CONTACT] {
        let (mut g, mut h) = ([[0.0; 6]; ROWS_PER_CONTACT], [0.0; ROWS_PER_CONTACT]);
        constraint_rows(&patch(), &FRICTION, &mut g, &mut h);
        let mut r = [0.0; ROWS_PER_CONTACT];
        for k in 0..ROWS_PER_CONTACT {
            r[k] = (0..6).map(|c| g[k][c] * f[c]).sum::<f64>() - h[k];
        }
        r
    }

    /// The wrench of a normal force `fz` at point (px, py) of the contact plane, with a
    /// tangential force (fx, fy) and a torsional torque tz.
    fn wrench(fx: f64, fy: f64, fz: f64, px: f64, py: f64, tz: f64) -> Vector6<f64> {
        let t = V3::new(px, py, 0.0).cross(&V3::new(fx, fy, fz));
        Vector6::new(fx, fy, fz, t.x, t.y, t.z + tz)
    }

    #[test]
    fn a_centre_of_pressure_on_each_edge_is_on_the_boundary_and_just_outside_is_refused() {
        let p = patch();
        // The four edges (and their rows): front, back, left, right.
        for (px, py, row) in [(p.x.1, 0.0, 6), (-p.x.0, 0.0, 7), (0.0, p.y.1, 8), (0.0, -p.y.0, 9)] {
            let on = rows(&wrench(0.0, 0.0, 100.0, px, py, 0.0));
            assert!(on[row].abs() < 1e-12, "edge ({px}, {py}): row {row} = {}", on[row]);
            assert!(on.iter().all(|v| *v <= 1e-12), "edge ({px}, {py}) satisfies all: {on:?}");
            let out = rows(&wrench(0.0, 0.0, 100.0, px * 1.01, py * 1.01, 0.0));
            let violated: Vec<usize> = (0..ROWS_PER_CONTACT).filter(|&k| out[k] > 1e-9).collect();
            assert_eq!(violated, vec![row], "just outside ({px}, {py})");
            let cop = centre_of_pressure(&wrench(0.0, 0.0, 100.0, px, py, 0.0)).unwrap();
            assert!((cop.0 - px).abs() < 1e-15 && (cop.1 - py).abs() < 1e-15);
        }
        // Every corner is inside (on two edges), the centre strictly inside.
        for (px, py) in [(p.x.1, p.y.1), (p.x.1, -p.y.0), (-p.x.0, p.y.1), (-p.x.0, -p.y.0)] {
            assert!(rows(&wrench(0.0, 0.0, 50.0, px, py, 0.0)).iter().all(|v| *v <= 1e-12));
        }
        assert!(rows(&wrench(0.0, 0.0, 50.0, 0.0, 0.0, 0.0)).iter().all(|v| *v < 0.0));
    }

    #[test]
    fn the_friction_pyramid_is_inscribed_in_the_cone_and_torsion_is_bounded() {
        let fz = 100.0;
        let mu = FRICTION.mu;
        // On the pyramid's vertices (the cone's points on the axes): on the boundary.
        for (fx, fy) in [(mu * fz, 0.0), (-mu * fz, 0.0), (0.0, mu * fz), (0.0, -mu * fz)] {
            let r = rows(&wrench(fx, fy, fz, 0.0, 0.0, 0.0));
            assert!(r[..4].iter().any(|v| v.abs() < 1e-12) && r.iter().all(|v| *v <= 1e-12), "{fx} {fy}: {r:?}");
            let r = rows(&wrench(fx * 1.01, fy * 1.01, fz, 0.0, 0.0, 0.0));
            assert!(r[..4].iter().any(|v| *v > 1e-9));
        }
        // Every admitted force is inside the true cone (a sweep of directions on the boundary).
        for k in 0..360 {
            let a = (k as f64).to_radians();
            // The largest tangential force the pyramid admits in this direction.
            let t = mu * fz / (a.cos().abs() + a.sin().abs());
            assert!(t <= mu * fz + 1e-12);
            let r = rows(&wrench(t * a.cos(), t * a.sin(), fz, 0.0, 0.0, 0.0));
            assert!(r[..4].iter().all(|v| *v <= 1e-9));
        }
        // Torsion up to μ_τ F_z, both ways.
        for tz in [FRICTION.torsional * fz, -FRICTION.torsional * fz] {
            let r = rows(&wrench(0.0, 0.0, fz, 0.0, 0.0, tz));
            assert!(r[4].max(r[5]).abs() < 1e-12 && r.iter().all(|v| *v <= 1e-12));
            let r = rows(&wrench(0.0, 0.0, fz, 0.0, 0.0, tz * 1.01));
            assert!(r[4].max(r[5]) > 1e-9);
        }
        // A pulling contact is refused; with a margin, so is a light one.
        assert!(rows(&wrench(0.0, 0.0, -1.0, 0.0, 0.0, 0.0))[10] > 0.0);
        let (mut g, mut h) = ([[0.0; 6]; ROWS_PER_CONTACT], [0.0; ROWS_PER_CONTACT]);
        constraint_rows(&patch(), &Friction { min_normal: 10.0, ..FRICTION }, &mut g, &mut h);
        assert!(-5.0 - h[10] > 0.0 && -20.0 - h[10] < 0.0);
    }

    #[test]
    fn bad_patches_and_frictions_are_errors() {
        assert!(ContactPatch::new(0, Se3::IDENTITY, (-0.01, 0.1), (0.03, 0.04)).is_err());
        assert!(ContactPatch::new(0, Se3::IDENTITY, (0.0, 0.0), (0.03, 0.04)).is_err());
        assert!(ContactPatch::new(0, Se3::IDENTITY, (f64::NAN, 0.1), (0.03, 0.04)).is_err());
        assert!(Friction { mu: -0.1, ..FRICTION }.validate().is_err());
        assert!(Friction { torsional: f64::INFINITY, ..FRICTION }.validate().is_err());
    }
}
