//! PD plus gravity and contact-force compensation (thesis (6.11), §6.1.2.2), against the WBI
//! traits only:
//!
//! `τ = g_j − J_jᵀ f − K_d q̇ − K_p (q − q_r)`,
//!
//! where `f` are the contact wrenches at the feet that carry the robot's weight with the
//! least norm (`J_bᵀ f = g_b`; with this `f`, `ĝ_j − Ĵ_jᵀ f` of (6.10) reduces to
//! `g_j − J_jᵀ f`; `wbi::dynamics::contact_gravity_torques`). The base pose is the robot's estimate (`WholeBodyStates::base_pose`).
//! The posture `q_r` is where the robot is when the controller is configured. Nothing is
//! allocated per step.

use nalgebra::{DMatrix, DVector};
use wbi::dynamics::{self, Data, State};
use wbi::{ControlMode, JointSelector, Model, Time, WholeBodyRobot};

use crate::runner::{ControlError, Controller};

/// Gains and contacts.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct GravityCompConfig {
    /// Proportional gain of legs and torso (N m/rad).
    pub kp_legs: f64,
    /// Proportional gain of arms (joints named `*shoulder*`, `*elbow*`, `*wrist*`).
    pub kp_arms: f64,
    /// K_d = K_p × this (s).
    pub kd_over_kp: f64,
    /// Contact frames carrying the weight (empty, or a fixed base: gravity only).
    pub feet: Vec<String>,
}

impl Default for GravityCompConfig {
    fn default() -> Self {
        GravityCompConfig {
            kp_legs: 60.0,
            kp_arms: 10.0,
            kd_over_kp: 1.0 / 40.0,
            feet: vec!["l_sole".into(), "r_sole".into()],
        }
    }
}

/// The controller.
pub struct GravityCompensation {
    cfg: GravityCompConfig,
    model: Option<Model>,
    data: Option<Data>,
    st: Option<State>,
    feet: Vec<usize>,
    q_ref: DVector<f64>,
    kp: DVector<f64>,
    kd: DVector<f64>,
    q: DVector<f64>,
    qd: DVector<f64>,
    tau: Vec<f64>,
    jc: DMatrix<f64>,
}

impl GravityCompensation {
    /// A controller with these gains (validated at [`Controller::configure`]).
    pub fn new(cfg: GravityCompConfig) -> GravityCompensation {
        GravityCompensation {
            cfg,
            model: None,
            data: None,
            st: None,
            feet: Vec::new(),
            q_ref: DVector::zeros(0),
            kp: DVector::zeros(0),
            kd: DVector::zeros(0),
            q: DVector::zeros(0),
            qd: DVector::zeros(0),
            tau: Vec::new(),
            jc: DMatrix::zeros(0, 0),
        }
    }

    /// The torques of the last step.
    pub fn torques(&self) -> &[f64] {
        &self.tau
    }

    /// The posture it holds.
    pub fn posture(&self) -> &DVector<f64> {
        &self.q_ref
    }
}

fn comp(e: wbi::DynamicsError) -> ControlError {
    ControlError::Computation(e.to_string())
}

impl Controller for GravityCompensation {
    fn configure(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        let c = &self.cfg;
        for (what, v) in [("kp_legs", c.kp_legs), ("kp_arms", c.kp_arms), ("kd_over_kp", c.kd_over_kp)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ControlError::Config(format!("{what} = {v} must be finite and >= 0")));
            }
        }
        let model = robot.model().clone();
        let n = model.n_joints();
        self.feet = if model.base_dofs() == 6 {
            c.feet
                .iter()
                .map(|f| model.frame(f).ok_or_else(|| ControlError::Config(format!("no frame {f:?} in the model"))))
                .collect::<Result<_, _>>()?
        } else {
            Vec::new()
        };
        self.kp = DVector::from_fn(n, |k, _| {
            let name = &model.joints[k].name;
            if name.contains("shoulder") || name.contains("elbow") || name.contains("wrist") {
                c.kp_arms
            } else {
                c.kp_legs
            }
        });
        self.kd = &self.kp * c.kd_over_kp;
        self.q = DVector::zeros(n);
        self.qd = DVector::zeros(n);
        robot.joint_positions(&mut self.q)?;
        self.q_ref = self.q.clone();
        self.tau = vec![0.0; n];
        self.jc = DMatrix::zeros(6 * self.feet.len(), model.nv());
        self.data = Some(Data::new(&model));
        self.st = Some(State::zeros(&model));
        self.model = Some(model);
        Ok(())
    }

    fn start(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        robot.set_control_mode(JointSelector::All, ControlMode::Torque)?;
        Ok(())
    }

    fn step(&mut self, _t: Time, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        let (Some(model), Some(data), Some(st)) = (&self.model, &mut self.data, &mut self.st) else {
            return Err(ControlError::Config("step before configure".into()));
        };
        robot.joint_positions(&mut self.q)?;
        robot.joint_velocities(&mut self.qd)?;
        let n = model.n_joints();
        let nb = model.base_dofs();
        st.joint_pos.copy_from(&self.q);
        st.nu.fill(0.0);
        if nb == 6 {
            st.base = robot.base_pose()?.value;
        }
        dynamics::contact_gravity_torques(model, data, st, &self.feet, &mut self.jc, &mut self.tau).map_err(comp)?;
        for k in 0..n {
            self.tau[k] -= self.kd[k] * self.qd[k] + self.kp[k] * (self.q[k] - self.q_ref[k]);
        }
        robot.set_references(JointSelector::All, &self.tau)?;
        Ok(())
    }

    fn stop(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        // Position hold where the robot is: safe whatever runs next.
        robot.set_control_mode(JointSelector::All, ControlMode::Position)?;
        Ok(())
    }
}
