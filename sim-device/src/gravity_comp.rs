//! PD plus gravity and contact-force compensation (thesis (6.11), §6.1.2.2), written against
//! the `devices` traits and the `wbi` model only, so it drives any torque-controlled robot:
//!
//! `τ = g_j − J_jᵀ f − K_d q̇ − K_p (q − q_r)`,
//!
//! where `f` are the foot wrenches that carry the robot's weight with the least norm
//! (`J_bᵀ f = g_b`; with this `f`, `ĝ_j − Ĵ_jᵀ f` of (6.10) reduces to `g_j − J_jᵀ f`). The base
//! pose comes from leg kinematics, assuming the left sole stays where it started (what the
//! Whole-Body Interface's estimator does with the foot in contact). Nothing is allocated per
//! step.

use devices::interfaces::{Encoders, TorqueControl};
use devices::{ControlMode, DeviceError};
use nalgebra::{DMatrix, DVector};
use wbi::dynamics::{self, Data, State};
use wbi::spatial::Se3;
use wbi::Model;

/// The controller.
pub struct GravityCompensation {
    model: Model,
    data: Data,
    st: State,
    q_ref: DVector<f64>,
    kp: DVector<f64>,
    kd: DVector<f64>,
    feet: Vec<usize>,
    world_sole: Se3,
    q: Vec<f64>,
    qd: Vec<f64>,
    tau: Vec<f64>,
    jc: DMatrix<f64>,
}

impl GravityCompensation {
    /// A controller holding the posture `q_ref` with gains `kp`, `kd` (one per joint), for a
    /// robot standing on the frames `feet` (model frame names; none for a fixed base).
    /// `world_sole` is the world pose of the first foot frame, which anchors the base estimate.
    pub fn new(
        model: Model,
        q_ref: DVector<f64>,
        kp: DVector<f64>,
        kd: DVector<f64>,
        feet: &[&str],
        world_sole: Se3,
    ) -> Result<GravityCompensation, DeviceError> {
        let n = model.n_joints();
        for (what, v) in [("posture", &q_ref), ("kp", &kp), ("kd", &kd)] {
            if v.len() != n {
                return Err(DeviceError::Size { what, got: v.len(), expected: n });
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(DeviceError::InvalidValue { what, reason: "not finite".into() });
            }
        }
        if kp.iter().chain(kd.iter()).any(|&x| x < 0.0) {
            return Err(DeviceError::InvalidValue { what: "gains", reason: "negative gain".into() });
        }
        let feet = feet
            .iter()
            .map(|f| model.frame(f).ok_or_else(|| DeviceError::UnknownAxis(format!("frame {f}"))))
            .collect::<Result<Vec<_>, _>>()?;
        let nv = model.nv();
        Ok(GravityCompensation {
            data: Data::new(&model),
            st: State::zeros(&model),
            q: vec![0.0; n],
            qd: vec![0.0; n],
            tau: vec![0.0; n],
            jc: DMatrix::zeros(6 * feet.len(), nv),
            feet,
            world_sole,
            q_ref,
            kp,
            kd,
            model,
        })
    }

    /// The controller `icub-sim` runs: hold `robot`'s current posture standing on `l_sole` and
    /// `r_sole`, with stiff legs and torso (K_p = 60 N m/rad) and compliant arms (10 N m/rad),
    /// K_d = K_p / 40 s.
    pub fn standing(robot: &crate::SimRobot) -> Result<GravityCompensation, DeviceError> {
        let model = robot.model().clone();
        let kp = DVector::from_fn(model.n_joints(), |k, _| {
            let name = &model.joints[k].name;
            if name.contains("shoulder") || name.contains("elbow") {
                10.0
            } else {
                60.0
            }
        });
        let kd = &kp / 40.0;
        let sole = robot.frame_pose("l_sole").ok_or_else(|| DeviceError::UnknownAxis("frame l_sole".into()))?;
        let q0 = robot.state().joint_pos.clone();
        GravityCompensation::new(model, q0, kp, kd, &["l_sole", "r_sole"], sole)
    }

    /// Puts every joint of `robot` in torque mode.
    pub fn start<R: devices::interfaces::ControlModes + ?Sized>(&self, robot: &mut R) -> Result<(), DeviceError> {
        robot.set_control_modes(&vec![ControlMode::Torque; self.model.n_joints()])
    }

    /// The torques of the last step.
    pub fn torques(&self) -> &[f64] {
        &self.tau
    }

    /// One control step: reads encoders, writes torque references.
    pub fn step<R: Encoders + TorqueControl + ?Sized>(&mut self, robot: &mut R) -> Result<(), DeviceError> {
        robot.encoders(&mut self.q)?;
        robot.encoder_speeds(&mut self.qd)?;
        let n = self.model.n_joints();
        self.st.joint_pos.copy_from_slice(&self.q);
        self.st.nu.fill(0.0);
        let model_err = |e: wbi::DynamicsError| DeviceError::NotReady(e.to_string());
        if let Some(&anchor) = self.feet.first() {
            // Base from the anchored sole: world_H_base = world_H_sole · (base_H_sole)⁻¹.
            self.st.base = Se3::IDENTITY;
            dynamics::forward_kinematics(&self.model, &mut self.data, &self.st).map_err(model_err)?;
            let base_sole = dynamics::frame_pose(&self.model, &self.data, anchor).map_err(model_err)?;
            self.st.base = self.world_sole.compose(&base_sole.inverse());
        }
        dynamics::contact_gravity_torques(
            &self.model,
            &mut self.data,
            &self.st,
            &self.feet,
            &mut self.jc,
            &mut self.tau,
        )
        .map_err(model_err)?;
        for k in 0..n {
            self.tau[k] -= self.kd[k] * self.qd[k] + self.kp[k] * (self.q[k] - self.q_ref[k]);
        }
        robot.set_ref_torques(&self.tau)
    }
}
