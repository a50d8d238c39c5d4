//! Momentum-based balancing (thesis ch. 6), against the WBI traits only.
//!
//! Each step:
//! 1. **The desired momentum rate** (6.5), with the classical gains (6.6). The linear part
//!    drives the CoM to its reference with an integral (position) and a proportional
//!    (velocity) term; the angular part drives the angular momentum to zero:
//!    `Ḣ^d = [m ẍ_r − K_i m (x_G − x_r) − K_p m (ẋ_G − ẋ_r); −K_ω L_G]`.
//! 2. **The contact wrenches** of the feet that produce it with the least weighted norm, inside
//!    their friction pyramids and feet (`wrench_qp`, the persistent clarabel QP).
//! 3. **The torques** (6.17), which produce those wrenches under the rigid-contact constraint
//!    `J ν̇ + J̇ν = 0`, with the postural task (6.12) in the null space:
//!    `τ = Λ† [J M⁻¹ (h − Jᵀ f) − J̇ν] + N_Λ (ĝ_j − Ĵ_jᵀ f − K_d q̇ − K_p (q − q_r))`, where
//!    `Λ = J M⁻¹ B` and `N_Λ = 1 − Λ†Λ`.
//!
//!    (6.15) as printed leaves `J̇ν` outside the pseudo-inverse's bracket; (6.13) and (6.17)
//!    put it inside, which is what the constraint requires.
//!
//! The wrenches are computed in each contact patch's frame and applied at the sole frames
//! (world-aligned, about their origins), whose Jacobians the WBI gives. Nothing is allocated
//! per step by this code (the QP solver makes one allocation of its own).

//!
//! Where things are: the configuration ([`config`]), the state between steps and the
//! helpers the equations share (`work`), the equations one function each, in the order a
//! step runs them (`steps`), and here the controller itself.

pub mod config;
mod steps;
mod work;

pub use config::{
    AngularIntegral, BalancingConfig, ComShift, FootLift, ForceChoice, HandTask, JointMove, LoadTransfer, Postural,
    Projector,
};

use nalgebra::{DVector, Vector6};
use wbi::{ControlMode, JointSelector, Time, WholeBodyModel, WholeBodyRobot};

use crate::contact::ContactPatch;
use crate::runner::{ControlError, Controller};
use crate::wrench_qp::ContactPose;
pub use work::BalancingStatus;
use work::{read_state, reduced_momentum_map, Work};

/// The controller.
pub struct MomentumBalancing {
    cfg: BalancingConfig,
    work: Option<Box<Work>>,
    status: BalancingStatus,
}

impl MomentumBalancing {
    /// A controller with this configuration (checked at [`Controller::configure`]).
    pub fn new(cfg: BalancingConfig) -> MomentumBalancing {
        MomentumBalancing { cfg, work: None, status: BalancingStatus::default() }
    }

    /// Its configuration.
    pub fn config(&self) -> &BalancingConfig {
        &self.cfg
    }

    /// What the last step computed.
    pub fn status(&self) -> &BalancingStatus {
        &self.status
    }

    /// The contact wrenches of the last step (each in its patch's contact frame, force
    /// first), for the feet in contact ([`MomentumBalancing::contact_feet`]).
    pub fn wrenches(&self) -> &[Vector6<f64>] {
        self.work.as_ref().map(|w| &w.wrenches[..w.sets[w.active].patches.len()]).unwrap_or(&[])
    }

    /// The contact patches (after the CoP margin), in the order of [`MomentumBalancing::wrenches`].
    pub fn patches(&self) -> &[ContactPatch] {
        self.work.as_ref().map(|w| w.sets[w.active].patches.as_slice()).unwrap_or(&[])
    }

    /// The feet in contact now, as indices into the configured `feet`.
    pub fn contact_feet(&self) -> &[usize] {
        self.work.as_ref().map(|w| w.sets[w.active].members.as_slice()).unwrap_or(&[])
    }

    /// The contact frames' world poses at the last step, in the order of the patches.
    pub fn contact_poses(&self) -> &[ContactPose] {
        self.work.as_ref().map(|w| w.sets[w.active].poses.as_slice()).unwrap_or(&[])
    }

    /// The torques of the last step.
    pub fn torques(&self) -> &[f64] {
        self.work.as_ref().map(|w| w.tau_out.as_slice()).unwrap_or(&[])
    }

    /// The contact wrenches this controller's force choice gives the robot at rest at
    /// `state` (its velocities taken as zero) with every task met, the CoM and posture
    /// references where the robot is: the static wrenches `f^e` of (7.5) under this choice,
    /// whose CoPs are (7.6)'s static CoPs. For every configured foot (the first contact set),
    /// each in its patch's contact frame, force first. Uses the step's buffers: until the
    /// next [`Controller::step`], [`MomentumBalancing::wrenches`] returns these; that step
    /// carries on as before but for the CoP weighting's filter, which this moves as a step
    /// would.
    pub fn static_wrenches(&mut self, state: &wbi::dynamics::State) -> Result<&[Vector6<f64>], ControlError> {
        let c = &self.cfg;
        let Some(w) = self.work.as_deref_mut() else {
            return Err(ControlError::Config("static_wrenches before configure".into()));
        };
        if state.joint_pos.len() != w.q.len() {
            return Err(ControlError::Config(format!(
                "static_wrenches: {} joint positions for {} joints",
                state.joint_pos.len(),
                w.q.len()
            )));
        }
        let (active, smoothing) = (w.active, w.smoothing.take());
        w.active = 0;
        w.st.base = state.base;
        w.st.joint_pos.copy_from(&state.joint_pos);
        w.st.nu.fill(0.0);
        w.q.copy_from(&state.joint_pos);
        w.qd.fill(0.0);
        w.q_ref.copy_from(&state.joint_pos);
        w.qd_ref.fill(0.0);
        let result = (|| {
            w.rm.set_state(&w.st)?;
            steps::model_quantities(w)?;
            let com = w.rm.com()?;
            // Ḣ^d = 0: the contacts carry the weight alone.
            let g = w.rm.model().gravity * w.mass;
            let rate = Vector6::new(-g.x, -g.y, -g.z, 0.0, 0.0, 0.0);
            steps::torque_map(w, c)?;
            steps::wrench_weights(w, c)?;
            steps::contact_wrenches(w, c, &com, &rate)
        })();
        (w.active, w.smoothing) = (active, smoothing);
        result?;
        Ok(&w.wrenches[..w.sets[0].patches.len()])
    }

    /// The reference posture `q_r`.
    pub fn posture(&self) -> Option<&DVector<f64>> {
        self.work.as_ref().map(|w| &w.q_ref)
    }
}

impl Controller for MomentumBalancing {
    /// Checks the gains, builds the contact sets and every buffer, centres the CoM reference
    /// where the robot is, and solves the postures of the CoM shift and the hand tasks.
    fn configure(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        let c = &self.cfg;
        steps::check_gains(c)?;
        let model = robot.model().clone();
        let (sets, lift) = steps::contact_sets(c, &model)?;
        let moves = steps::posture_moves(c, &model)?;
        let mut q = DVector::zeros(model.n_joints());
        robot.joint_positions(&mut q)?;
        if let Some(j) = c.kp_joints.keys().find(|j| model.joint(j).is_none()) {
            return Err(ControlError::Config(format!("kp_joints: the model has no joint {j}")));
        }
        let gains = steps::diagonal_gains(c, &model);
        let mut w = steps::work(model, q, gains, sets, lift, moves);
        // The CoM reference is centred where the robot is now.
        read_state(&mut w, robot)?;
        w.com0 = w.rm.com()?;
        steps::com_shift(&mut w, c)?;
        steps::hand_task_postures(&mut w, c)?;
        if c.angular_integral == AngularIntegral::Approximated {
            reduced_momentum_map(&mut w)?;
        }
        self.work = Some(Box::new(w));
        Ok(())
    }

    fn start(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        robot.set_control_mode(JointSelector::All, ControlMode::Torque)?;
        Ok(())
    }

    /// The contact schedule and the references at this time; the momentum rate (6.5); the
    /// torques as an affine map of the wrenches (6.17); the wrenches (the QP); the torques.
    fn step(&mut self, t: Time, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        let c = &self.cfg;
        let Some(w) = self.work.as_deref_mut() else {
            return Err(ControlError::Config("step before configure".into()));
        };
        read_state(w, robot)?;
        let t0 = *w.t0.get_or_insert(t.0);
        let s = t.0 - t0;
        steps::contact_schedule(w, c, s)?;
        steps::postural_reference(w, s);
        steps::model_quantities(w)?;
        let (com, hmom) = (w.rm.com()?, w.rm.centroidal_momentum()?);
        let refs = steps::com_reference(w, c, s);
        let rate = steps::momentum_rate(w, c, t, (&com, &hmom), refs);
        steps::torque_map(w, c)?;
        steps::wrench_weights(w, c)?;
        let wrenches = steps::contact_wrenches(w, c, &com, &rate)?;
        self.status = steps::status(w, (com, hmom), (refs.0, refs.1), wrenches);
        steps::torques(w)?;
        robot.set_references(JointSelector::All, &w.tau_out)?;
        Ok(())
    }

    fn stop(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        robot.set_control_mode(JointSelector::All, ControlMode::Position)?;
        Ok(())
    }
}
