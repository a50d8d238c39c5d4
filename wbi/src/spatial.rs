//! Spatial algebra, fixed-size and allocation-free: rigid transforms, motion and force
//! vectors (linear part first, as in the thesis), and rigid-body inertias.

use nalgebra::{Matrix3, Vector3};

/// 3-vector of `f64`.
pub type V3 = Vector3<f64>;
/// 3×3 matrix of `f64`.
pub type M3 = Matrix3<f64>;

/// The skew-symmetric matrix of `v`: `skew(v) * w == v × w`.
#[inline]
pub fn skew(v: &V3) -> M3 {
    M3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// A rigid transform `aXb`: maps coordinates in frame `b` to frame `a`, `x_a = rot * x_b + pos`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se3 {
    /// Orientation of `b` in `a`.
    pub rot: M3,
    /// Origin of `b` in `a`.
    pub pos: V3,
}

impl Default for Se3 {
    fn default() -> Self {
        Se3::IDENTITY
    }
}

impl Se3 {
    /// The identity.
    pub const IDENTITY: Se3 =
        Se3 { rot: M3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), pos: V3::new(0.0, 0.0, 0.0) };

    /// From rotation and translation.
    pub fn new(rot: M3, pos: V3) -> Se3 {
        Se3 { rot, pos }
    }

    /// From URDF `xyz` and `rpy` (fixed-axis roll, pitch, yaw: R = Rz(y) Ry(p) Rx(r)).
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Se3 {
        Se3 { rot: rpy_to_rot(rpy), pos: V3::new(xyz[0], xyz[1], xyz[2]) }
    }

    /// `self * other` (compose: aXb * bXc = aXc).
    #[inline]
    pub fn compose(&self, o: &Se3) -> Se3 {
        Se3 { rot: self.rot * o.rot, pos: self.rot * o.pos + self.pos }
    }

    /// The inverse transform `bXa`.
    #[inline]
    pub fn inverse(&self) -> Se3 {
        let rt = self.rot.transpose();
        Se3 { rot: rt, pos: -(rt * self.pos) }
    }

    /// Maps a point.
    #[inline]
    pub fn apply(&self, x: &V3) -> V3 {
        self.rot * x + self.pos
    }

    /// A motion vector given in `b`, expressed in `a`.
    #[inline]
    pub fn act_motion(&self, m: &Motion) -> Motion {
        let w = self.rot * m.ang;
        Motion { lin: self.rot * m.lin + self.pos.cross(&w), ang: w }
    }

    /// A motion vector given in `a`, expressed in `b`.
    #[inline]
    pub fn inv_act_motion(&self, m: &Motion) -> Motion {
        let rt = self.rot.transpose();
        Motion { lin: rt * (m.lin - self.pos.cross(&m.ang)), ang: rt * m.ang }
    }

    /// A force given in `b`, expressed in `a`.
    #[inline]
    pub fn act_force(&self, f: &Force) -> Force {
        let lin = self.rot * f.lin;
        Force { lin, ang: self.rot * f.ang + self.pos.cross(&lin) }
    }

    /// The 6×6 matrix of [`Se3::inv_act_motion`] (`bXa` on motions, linear first).
    pub fn inv_motion_matrix(&self) -> nalgebra::Matrix6<f64> {
        let rt = self.rot.transpose();
        let mut m = nalgebra::Matrix6::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
        m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-rt * skew(&self.pos)));
        m.fixed_view_mut::<3, 3>(3, 3).copy_from(&rt);
        m
    }

    /// A force given in `a`, expressed in `b`.
    #[inline]
    pub fn inv_act_force(&self, f: &Force) -> Force {
        let rt = self.rot.transpose();
        Force { lin: rt * f.lin, ang: rt * (f.ang - self.pos.cross(&f.lin)) }
    }
}

/// Rotation from URDF roll-pitch-yaw.
pub fn rpy_to_rot(rpy: [f64; 3]) -> M3 {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let (sy, cy) = rpy[2].sin_cos();
    M3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

/// Rotation of `angle` about the unit `axis` (Rodrigues).
#[inline]
pub fn axis_angle(axis: &V3, angle: f64) -> M3 {
    let (s, c) = angle.sin_cos();
    let k = skew(axis);
    M3::identity() + k * s + k * k * (1.0 - c)
}

/// A spatial motion (twist, spatial acceleration): linear part, then angular.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Motion {
    /// Linear part (velocity of the frame origin, for a twist).
    pub lin: V3,
    /// Angular part.
    pub ang: V3,
}

impl Motion {
    /// Zero.
    pub const ZERO: Motion = Motion { lin: V3::new(0.0, 0.0, 0.0), ang: V3::new(0.0, 0.0, 0.0) };

    /// From parts.
    pub fn new(lin: V3, ang: V3) -> Motion {
        Motion { lin, ang }
    }

    /// `self × m` (motion cross product).
    #[inline]
    pub fn cross(&self, m: &Motion) -> Motion {
        Motion { lin: self.ang.cross(&m.lin) + self.lin.cross(&m.ang), ang: self.ang.cross(&m.ang) }
    }

    /// `self ×* f` (force cross product).
    #[inline]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force { lin: self.ang.cross(&f.lin), ang: self.ang.cross(&f.ang) + self.lin.cross(&f.lin) }
    }

    /// Scaled by `k`.
    #[inline]
    pub fn scale(&self, k: f64) -> Motion {
        Motion { lin: self.lin * k, ang: self.ang * k }
    }

    /// Sum.
    #[inline]
    pub fn add(&self, o: &Motion) -> Motion {
        Motion { lin: self.lin + o.lin, ang: self.ang + o.ang }
    }

    /// Power pairing `fᵀ m`.
    #[inline]
    pub fn dot(&self, f: &Force) -> f64 {
        self.lin.dot(&f.lin) + self.ang.dot(&f.ang)
    }
}

/// A spatial force (wrench): force, then torque.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Force {
    /// Force.
    pub lin: V3,
    /// Torque about the frame origin.
    pub ang: V3,
}

impl Force {
    /// Zero.
    pub const ZERO: Force = Force { lin: V3::new(0.0, 0.0, 0.0), ang: V3::new(0.0, 0.0, 0.0) };

    /// From parts.
    pub fn new(lin: V3, ang: V3) -> Force {
        Force { lin, ang }
    }

    /// Sum.
    #[inline]
    pub fn add(&self, o: &Force) -> Force {
        Force { lin: self.lin + o.lin, ang: self.ang + o.ang }
    }

    /// Difference.
    #[inline]
    pub fn sub(&self, o: &Force) -> Force {
        Force { lin: self.lin - o.lin, ang: self.ang - o.ang }
    }
}

/// A rigid-body inertia: mass, centre of mass and rotational inertia about the centre of
/// mass, all in the body's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the body frame (m).
    pub com: V3,
    /// Rotational inertia about the centre of mass, body-frame axes (kg m²).
    pub rot: M3,
}

impl Default for Inertia {
    fn default() -> Self {
        Inertia::ZERO
    }
}

impl Inertia {
    /// No mass.
    pub const ZERO: Inertia =
        Inertia { mass: 0.0, com: V3::new(0.0, 0.0, 0.0), rot: M3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) };

    /// Momentum `I v` of the body moving with twist `v` (about the frame origin).
    #[inline]
    pub fn mul(&self, v: &Motion) -> Force {
        let lin = (v.lin - self.com.cross(&v.ang)) * self.mass;
        Force { lin, ang: self.rot * v.ang + self.com.cross(&lin) }
    }

    /// The same inertia seen from frame `a`, given `aXb` (the body frame is `b`).
    #[inline]
    pub fn transformed(&self, x: &Se3) -> Inertia {
        Inertia { mass: self.mass, com: x.apply(&self.com), rot: x.rot * self.rot * x.rot.transpose() }
    }

    /// Sum of two inertias in the same frame.
    pub fn add(&self, o: &Inertia) -> Inertia {
        let m = self.mass + o.mass;
        if m <= 0.0 {
            return Inertia::ZERO;
        }
        let c = (self.com * self.mass + o.com * o.mass) / m;
        let d1 = self.com - c;
        let d2 = o.com - c;
        // parallel-axis terms: m (|d|² I - d dᵀ)
        let pa = |d: &V3, mm: f64| (M3::identity() * d.norm_squared() - d * d.transpose()) * mm;
        Inertia { mass: m, com: c, rot: self.rot + o.rot + pa(&d1, self.mass) + pa(&d2, o.mass) }
    }

    /// The 6×6 matrix (linear first) of this inertia about the frame origin.
    pub fn matrix(&self) -> nalgebra::Matrix6<f64> {
        let mut m = nalgebra::Matrix6::zeros();
        let c = skew(&self.com);
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&(M3::identity() * self.mass));
        m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-c * self.mass));
        m.fixed_view_mut::<3, 3>(3, 0).copy_from(&(c * self.mass));
        m.fixed_view_mut::<3, 3>(3, 3).copy_from(&(self.rot - c * c * self.mass));
        m
    }
}

/// A rigid-body inertia in additive form about a frame's origin, in that frame's axes: mass
/// `m`, first moment `h = m c` and rotational inertia `I_O` about the origin. Sums of bodies
/// are sums of the parts (no parallel-axis terms), which makes composite inertias cheap; the
/// algorithms use it in the base-centred, world-aligned frame, where lengths stay the robot's
/// size (a world-origin frame would lose digits to |c|² far from the origin).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OriginInertia {
    /// Mass (kg).
    pub mass: f64,
    /// First moment of mass `m c` about the origin (kg m).
    pub h: V3,
    /// Rotational inertia about the origin (kg m²).
    pub rot: M3,
}

impl OriginInertia {
    /// No mass.
    pub const ZERO: OriginInertia = OriginInertia {
        mass: 0.0,
        h: V3::new(0.0, 0.0, 0.0),
        rot: M3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// The inertia `i` (given in frame `b`) seen from frame `a`, given `aXb`.
    #[inline]
    pub fn from_inertia(i: &Inertia, x: &Se3) -> OriginInertia {
        let c = x.apply(&i.com);
        let r = &x.rot;
        let ic = r * i.rot * r.transpose();
        // I_O = I_C + m (|c|² 1 − c cᵀ)
        let mut rot = ic - c * c.transpose() * i.mass;
        let cc = c.norm_squared() * i.mass;
        rot[(0, 0)] += cc;
        rot[(1, 1)] += cc;
        rot[(2, 2)] += cc;
        OriginInertia { mass: i.mass, h: c * i.mass, rot }
    }

    /// Adds `o` (given in the same frame) in place.
    #[inline]
    pub fn add_assign(&mut self, o: &OriginInertia) {
        self.mass += o.mass;
        self.h += o.h;
        self.rot += o.rot;
    }

    /// Momentum `I v` about the origin of a body moving with twist `v` (at the origin).
    #[inline]
    pub fn mul(&self, v: &Motion) -> Force {
        Force { lin: v.lin * self.mass - self.h.cross(&v.ang), ang: self.rot * v.ang + self.h.cross(&v.lin) }
    }

    /// The centre of mass (origin-relative); the origin for no mass.
    #[inline]
    pub fn com(&self) -> V3 {
        if self.mass > 0.0 {
            self.h / self.mass
        } else {
            V3::zeros()
        }
    }

    /// The 6×6 matrix (linear first).
    pub fn matrix(&self) -> nalgebra::Matrix6<f64> {
        let mut m = nalgebra::Matrix6::zeros();
        let s = skew(&self.h);
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&(M3::identity() * self.mass));
        m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-s));
        m.fixed_view_mut::<3, 3>(3, 0).copy_from(&s);
        m.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.rot);
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transforms_compose_and_invert() {
        let a = Se3::from_xyz_rpy([0.1, -0.2, 0.3], [0.4, -0.5, 0.6]);
        let b = Se3::from_xyz_rpy([-0.7, 0.8, 0.9], [1.0, 0.2, -0.3]);
        let x = V3::new(0.3, 0.2, 0.1);
        assert!((a.compose(&b).apply(&x) - a.apply(&b.apply(&x))).norm() < 1e-14);
        assert!((a.compose(&a.inverse()).rot - M3::identity()).norm() < 1e-14);
        let m = Motion::new(V3::new(1.0, 2.0, 3.0), V3::new(-1.0, 0.5, 0.2));
        let f = Force::new(V3::new(0.3, -2.0, 1.0), V3::new(0.1, 0.2, -0.4));
        // power is frame-invariant
        assert!((a.act_motion(&m).dot(&a.act_force(&f)) - m.dot(&f)).abs() < 1e-13);
        assert!((a.inv_act_motion(&a.act_motion(&m)).lin - m.lin).norm() < 1e-14);
    }

    #[test]
    fn inertia_matrix_matches_the_momentum_formula() {
        let i = Inertia {
            mass: 2.0,
            com: V3::new(0.1, -0.2, 0.05),
            rot: M3::new(0.3, 0.01, 0.0, 0.01, 0.2, 0.02, 0.0, 0.02, 0.1),
        };
        let v = Motion::new(V3::new(0.5, -1.0, 2.0), V3::new(0.3, 0.1, -0.7));
        let h = i.mul(&v);
        let vv = nalgebra::Vector6::new(v.lin.x, v.lin.y, v.lin.z, v.ang.x, v.ang.y, v.ang.z);
        let hh = i.matrix() * vv;
        assert!((hh.fixed_rows::<3>(0) - h.lin).norm() < 1e-14 && (hh.fixed_rows::<3>(3) - h.ang).norm() < 1e-14);
        let x = Se3::from_xyz_rpy([0.1, 0.2, 0.3], [0.3, 0.2, 0.1]);
        // I_a (aXb v) == aXb* (I_b v)
        let lhs = i.transformed(&x).mul(&x.act_motion(&v));
        let rhs = x.act_force(&i.mul(&v));
        assert!((lhs.lin - rhs.lin).norm() < 1e-13 && (lhs.ang - rhs.ang).norm() < 1e-13);
    }

    #[test]
    fn origin_inertia_agrees_with_the_centroidal_form_and_adds() {
        let a = Inertia {
            mass: 2.0,
            com: V3::new(0.1, -0.2, 0.05),
            rot: M3::new(0.3, 0.01, 0.0, 0.01, 0.2, 0.02, 0.0, 0.02, 0.1),
        };
        let b = Inertia { mass: 0.5, com: V3::new(-0.3, 0.1, 0.2), rot: M3::from_diagonal(&V3::new(0.01, 0.02, 0.03)) };
        let x = Se3::from_xyz_rpy([0.1, 0.2, 0.3], [0.3, 0.2, 0.1]);
        let v = Motion::new(V3::new(0.5, -1.0, 2.0), V3::new(0.3, 0.1, -0.7));
        let oa = OriginInertia::from_inertia(&a, &x);
        // the same momentum as the centroidal form moved to frame a
        let want = a.transformed(&x).mul(&v);
        let got = oa.mul(&v);
        assert!((got.lin - want.lin).norm() < 1e-14 && (got.ang - want.ang).norm() < 1e-14);
        assert!((oa.matrix() - a.transformed(&x).matrix()).norm() < 1e-14);
        // sums are sums of the parts, as the parallel-axis sum of the centroidal form
        let mut sum = oa;
        sum.add_assign(&OriginInertia::from_inertia(&b, &x));
        let both = a.add(&b).transformed(&x);
        assert!((sum.matrix() - both.matrix()).norm() < 1e-14);
        assert!((sum.com() - both.com).norm() < 1e-15);
    }
}
