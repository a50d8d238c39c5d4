//! The plants of §4.3's simulations: planar two-joint rigid-body models built from URDF by
//! `wbi`, integrated by RK4 over the articulated-body algorithm with the URDF's viscous
//! damping. They share no code with the analytic regressor the controllers use, so a wrong
//! regressor shows as a fit residual.

use std::path::Path;

use anyhow::{bail, Context, Result};
use controllers::adaptive::{Regressor, TwoLink};
use nalgebra::{DMatrix, DVector};
use wbi::{Data, Model, ModelOptions, State};

/// Table 4.1: masses, centres of mass (from each joint), inertias, link lengths, viscous
/// friction.
pub const TABLE_4_1: ArmParams =
    ArmParams { m: [2.0, 2.0], l: [0.75, 0.75], i: [0.2528, 0.2528], a: [1.5, 1.5], fv: [1.0, 1.0] };

/// The physical parameters of a planar 2R arm.
#[derive(Clone, Copy, Debug)]
pub struct ArmParams {
    /// Masses (kg).
    pub m: [f64; 2],
    /// Centres of mass along each link from its joint (m).
    pub l: [f64; 2],
    /// Inertias about the centres of mass, about the joints' axis (kg m²).
    pub i: [f64; 2],
    /// Link lengths (m).
    pub a: [f64; 2],
    /// Viscous friction (N m s/rad).
    pub fv: [f64; 2],
}

/// A URDF of the arm: the links along x, both joints about −y so that a positive angle
/// lifts the link towards +z (gravity −z): the regressor's convention, potential
/// `∝ sin q₁`, zero angles horizontal.
pub fn arm_urdf(p: &ArmParams) -> String {
    let link = |name: &str, m: f64, l: f64, i: f64| {
        format!(
            r#"<link name="{name}"><inertial><origin xyz="{l} 0 0"/><mass value="{m}"/><inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial></link>"#
        )
    };
    let joint = |name: &str, parent: &str, child: &str, x: f64, d: f64| {
        format!(
            r#"<joint name="{name}" type="continuous"><parent link="{parent}"/><child link="{child}"/><origin xyz="{x} 0 0"/><axis xyz="0 -1 0"/><dynamics damping="{d}"/></joint>"#
        )
    };
    format!(
        r#"<robot name="two_link"><link name="base"/>{}{}{}{}</robot>"#,
        link("link1", p.m[0], p.l[0], p.i[0]),
        link("link2", p.m[1], p.l[1], p.i[1]),
        joint("hip", "base", "link1", 0.0, p.fv[0]),
        joint("knee", "link1", "link2", p.a[0], p.fv[1]),
    )
}

/// A two-joint plant: a fixed-base `wbi` model, its joints' viscous damping, and the map to
/// the regressor's coordinates, `q_reg = σ q + φ` (torques `τ_joint = σ τ_reg`).
pub struct Plant {
    model: Model,
    data: Data,
    st: State,
    tau: DVector<f64>,
    damping: [f64; 2],
    /// σ: each joint's sign in the regressor's convention.
    pub sigma: [f64; 2],
    /// φ: each joint's offset in the regressor's convention (rad).
    pub phi: [f64; 2],
    /// The regressor for this plant (its link lengths).
    pub regressor: TwoLink,
    /// The knee's effort limit in the URDF (N m).
    pub effort_limit: f64,
}

/// A value per joint.
pub type Pair = [f64; 2];

impl Plant {
    /// The arm of `p` (the regressor's convention: σ = 1, φ = 0).
    pub fn arm(p: &ArmParams) -> Result<Plant> {
        let model = Model::from_urdf_str(&arm_urdf(p), &ModelOptions { fixed_base: true, ..Default::default() })?;
        let g = -model.gravity.z;
        Plant::new(model, [1.0, 1.0], [0.0, 0.0], TwoLink { a: p.a, g })
    }

    /// The iCub's left leg from `urdf`: `l_hip_pitch` (passive) and `l_knee`, every other
    /// joint locked at zero and the root link fixed. The regressor's plane is the one
    /// normal to the hip's axis `n`, its horizontal `h = z × n`; link 1 is the hip-knee line
    /// (a₁ its length), link 2 the knee-to-centre-of-mass line (a₂ the knee-ankle length).
    pub fn icub_leg(urdf: &Path) -> Result<Plant> {
        let joints = ["l_hip_pitch", "l_knee"];
        let model = Model::from_urdf_file(
            urdf,
            &ModelOptions { joints: Some(&joints), fixed_base: true, ..Default::default() },
        )?;
        let mut data = Data::new(&model);
        let st = State::zeros(&model);
        wbi::dynamics::forward_kinematics(&model, &mut data, &st)?;
        let (hb, kb) = (model.joints[0].body, model.joints[1].body);
        let n = (data.omi[hb].rot * model.joints[0].axis).normalize();
        let nk = (data.omi[kb].rot * model.joints[1].axis).normalize();
        let z = nalgebra::Vector3::z();
        if n.dot(&z).abs() > 0.05 || n.cross(&nk).norm() > 0.05 {
            bail!("the hip and knee axes are not parallel and horizontal: not a planar 2R leg");
        }
        let h = z.cross(&n).normalize();
        let proj = |v: nalgebra::Vector3<f64>| v - n * n.dot(&v);
        let angle = |v: nalgebra::Vector3<f64>| v.dot(&z).atan2(v.dot(&h));
        let (hip, knee) = (data.omi[hb].pos, data.omi[kb].pos);
        let ankle = wbi::dynamics::frame_pose(
            &model,
            &data,
            model.frame("l_ankle_1").context("the leg has no l_ankle_1 frame")?,
        )?
        .pos;
        let com2 = data.omi[kb].apply(&model.bodies[kb].inertia.com);
        let phi1 = angle(proj(knee - hip));
        let phi2 = angle(proj(com2 - knee)) - phi1;
        let sigma2 = nk.dot(&n).signum();
        let a = [proj(knee - hip).norm(), proj(ankle - knee).norm()];
        let g = -model.gravity.z;
        let mut p = Plant::new(model, [1.0, sigma2], [phi1, phi2], TwoLink { a, g })?;
        p.effort_limit = p.model.joints[1].effort_limit;
        Ok(p)
    }

    fn new(model: Model, sigma: Pair, phi: Pair, regressor: TwoLink) -> Result<Plant> {
        if model.n_joints() != 2 || model.base_dofs() != 0 {
            bail!("a two-joint fixed-base model is needed");
        }
        let damping = [model.joints[0].damping, model.joints[1].damping];
        let effort_limit = model.joints[1].effort_limit;
        Ok(Plant {
            data: Data::new(&model),
            st: State::zeros(&model),
            tau: DVector::zeros(2),
            damping,
            sigma,
            phi,
            regressor,
            effort_limit,
            model,
        })
    }

    /// The joints' viscous damping (URDF).
    pub fn damping(&self) -> Pair {
        self.damping
    }

    /// q̈ under the joint torques `tau` (and the damping).
    fn accel(&mut self, q: &Pair, v: &Pair, tau: &Pair) -> Result<Pair> {
        for i in 0..2 {
            self.st.joint_pos[i] = q[i];
            self.st.nu[i] = v[i];
            self.tau[i] = tau[i] - self.damping[i] * v[i];
        }
        wbi::dynamics::aba(&self.model, &mut self.data, &self.st, &self.tau)?;
        Ok([self.data.nu_dot[0], self.data.nu_dot[1]])
    }

    /// One RK4 step of `dt` with the torques held.
    pub fn rk4(&mut self, q: &mut Pair, v: &mut Pair, tau: &Pair, dt: f64) -> Result<()> {
        let add = |x: &Pair, d: &Pair, h: f64| [x[0] + h * d[0], x[1] + h * d[1]];
        let k1v = self.accel(q, v, tau)?;
        let k1q = *v;
        let (q2, v2) = (add(q, &k1q, dt / 2.0), add(v, &k1v, dt / 2.0));
        let k2v = self.accel(&q2, &v2, tau)?;
        let (q3, v3) = (add(q, &v2, dt / 2.0), add(v, &k2v, dt / 2.0));
        let k3v = self.accel(&q3, &v3, tau)?;
        let (q4, v4) = (add(q, &v3, dt), add(v, &k3v, dt));
        let k4v = self.accel(&q4, &v4, tau)?;
        for i in 0..2 {
            q[i] += dt / 6.0 * (k1q[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]);
            v[i] += dt / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
        }
        Ok(())
    }

    /// The joint torques (with the damping) for `q, q̇, q̈`.
    fn inverse(&mut self, q: &Pair, v: &Pair, a: &Pair) -> Result<Pair> {
        for i in 0..2 {
            self.st.joint_pos[i] = q[i];
            self.st.nu[i] = v[i];
        }
        let acc = DVector::from_column_slice(a);
        wbi::dynamics::rnea(&self.model, &mut self.data, &self.st, &acc, None)?;
        Ok([self.data.tau[0] + self.damping[0] * v[0], self.data.tau[1] + self.damping[1] * v[1]])
    }

    /// Joint angles in the regressor's convention.
    pub fn to_reg(&self, q: &Pair) -> Pair {
        [self.sigma[0] * q[0] + self.phi[0], self.sigma[1] * q[1] + self.phi[1]]
    }

    /// The least-squares base parameters of this plant in the regressor's model set, from
    /// 400 deterministic states, and the fit's RMS residual (N m): zero to round-off when
    /// the regressor describes the plant exactly. (π of (4.20) is not a minimal set, so the
    /// fit is the least-norm one, not the printed values.)
    pub fn fit(&mut self) -> Result<(Vec<f64>, f64)> {
        let (a, b) = self.samples()?;
        let svd = a.clone().svd(true, true);
        let pi = svd.solve(&b, 1e-10).map_err(|e| anyhow::anyhow!("least squares: {e}"))?;
        let res = (&a * &pi - &b).norm() / (b.len() as f64).sqrt();
        Ok((pi.iter().copied().collect(), res))
    }

    /// The RMS residual (N m) of `Y π − τ` over the states of [`Plant::fit`]: how far `π`
    /// is from describing this plant.
    pub fn residual(&mut self, pi: &[f64; 8]) -> Result<f64> {
        let (a, b) = self.samples()?;
        Ok((&a * DVector::from_column_slice(pi) - &b).norm() / (b.len() as f64).sqrt())
    }

    /// The stacked regressors and the plant's torques (regressor convention) at 400
    /// deterministic states.
    fn samples(&mut self) -> Result<(DMatrix<f64>, DVector<f64>)> {
        let states = 400;
        let mut a = DMatrix::zeros(2 * states, 8);
        let mut b = DVector::zeros(2 * states);
        let mut y = DMatrix::zeros(2, 8);
        for s in 0..states {
            let w = |k: usize| ((((s * 6 + k) as f64) * 12.9898).sin() * 43758.5453).fract() * 2.0;
            let (q, v, acc) = ([w(0), w(1)], [w(2), w(3)], [w(4), w(5)]);
            let tau = self.inverse(&q, &v, &acc)?;
            let qr = self.to_reg(&q);
            let vr = [self.sigma[0] * v[0], self.sigma[1] * v[1]];
            let ar = [self.sigma[0] * acc[0], self.sigma[1] * acc[1]];
            self.regressor.regressor(&qr, &vr, &vr, &ar, &mut y);
            for r in 0..2 {
                for c in 0..8 {
                    a[(2 * s + r, c)] = y[(r, c)];
                }
                b[2 * s + r] = self.sigma[r] * tau[r];
            }
        }
        Ok((a, b))
    }

    /// The hip angle (joint convention) at which gravity holds the passive hip still, the
    /// knee at `knee`: Newton's method from the hanging pose.
    pub fn hip_equilibrium(&mut self, knee: f64) -> Result<f64> {
        let mut hip = 0.0;
        for _ in 0..50 {
            let g0 = self.inverse(&[hip, knee], &[0.0; 2], &[0.0; 2])?[0];
            let h = 1e-6;
            let g1 = self.inverse(&[hip + h, knee], &[0.0; 2], &[0.0; 2])?[0];
            let step = g0 / ((g1 - g0) / h);
            hip -= step;
            if step.abs() < 1e-12 {
                return Ok(hip);
            }
        }
        bail!("no hip equilibrium found with the knee at {knee} rad")
    }
}
