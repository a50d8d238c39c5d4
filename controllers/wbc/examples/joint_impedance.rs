//! A new controller in a page: joint impedance about the posture the robot starts in, with
//! gravity and contact-force compensation, `τ = g_j(q) − J_jᵀ f − K (q − q₀) − D q̇` (thesis
//! (6.11)), where `f` are the least-norm wrenches at the soles that carry the robot's weight.
//! It sees the robot through the WBI traits only, so the same controller runs on the
//! simulated iCub in this process (the default) and on a robot served over the network
//! (`--remote`: a `robot-interface` found through yarp.conf's name server, stepped in
//! lockstep):
//!
//! ```sh
//! cargo run --release -p wbc --example joint_impedance -- 5              # simulated seconds
//! yarp-lite server &  robot-interface --config icub-sim.toml &
//! cargo run --release -p wbc --example joint_impedance -- 5 --remote
//! ```
use controllers::{run, ControlError, Controller, Timing};
use nalgebra::{DMatrix, DVector};
use wbi::dynamics::{contact_gravity_torques, Data, State};
use wbi::{ControlMode, JointSelector, Model, Time, WholeBodyRobot};

/// The controller: its gains, and every buffer a step needs, sized for the robot's model.
struct JointImpedance {
    stiffness: f64,
    damping: f64,
    model: Model,
    data: Data,
    state: State,
    /// The contact frames that carry the weight.
    feet: [usize; 2],
    /// Scratch: the feet's stacked Jacobians.
    jacobians: DMatrix<f64>,
    q0: DVector<f64>,
    qd: DVector<f64>,
    tau: Vec<f64>,
    /// The largest |q − q₀| seen (rad): how well the posture was held.
    worst: f64,
}

impl JointImpedance {
    /// Stiffness (N m/rad) and damping (N m s/rad) on every joint of `model`, standing on
    /// its soles.
    fn new(model: &Model, stiffness: f64, damping: f64) -> anyhow::Result<JointImpedance> {
        let foot = |name| model.frame(name).ok_or_else(|| anyhow::anyhow!("the model has no frame {name}"));
        let n = model.n_joints();
        Ok(JointImpedance {
            stiffness,
            damping,
            model: model.clone(),
            data: Data::new(model),
            state: State::zeros(model),
            feet: [foot("l_sole")?, foot("r_sole")?],
            jacobians: DMatrix::zeros(12, model.nv()),
            q0: DVector::zeros(n),
            qd: DVector::zeros(n),
            tau: vec![0.0; n],
            worst: 0.0,
        })
    }
}

impl Controller for JointImpedance {
    /// Holds the posture the robot is in.
    fn configure(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        robot.joint_positions(&mut self.q0)?;
        Ok(())
    }
    fn start(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        Ok(robot.set_control_mode(JointSelector::All, ControlMode::Torque)?)
    }
    fn step(&mut self, _t: Time, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        robot.joint_positions(&mut self.state.joint_pos)?;
        robot.joint_velocities(&mut self.qd)?;
        self.state.base = robot.base_pose()?.value;
        // τ = g_j − J_jᵀ f, the torques that hold this posture still on the two feet.
        contact_gravity_torques(
            &self.model,
            &mut self.data,
            &self.state,
            &self.feet,
            &mut self.jacobians,
            &mut self.tau,
        )
        .map_err(|e| ControlError::Computation(e.to_string()))?;
        for k in 0..self.tau.len() {
            let error = self.state.joint_pos[k] - self.q0[k];
            self.worst = self.worst.max(error.abs());
            self.tau[k] -= self.stiffness * error + self.damping * self.qd[k];
        }
        Ok(robot.set_references(JointSelector::All, &self.tau)?)
    }
    fn stop(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        Ok(robot.set_control_mode(JointSelector::All, ControlMode::Position)?)
    }
}

fn main() -> anyhow::Result<()> {
    let seconds: f64 =
        std::env::args().nth(1).filter(|a| a != "--remote").map(|s| s.parse()).transpose()?.unwrap_or(5.0);
    let remote = std::env::args().any(|a| a == "--remote");
    wbc::robots::ensure_model()?;
    // The one line of difference: the robot in this process, or over the network.
    let mut robot = if remote {
        let net = devices::Network::default_network()?;
        let mut robot = wbc::robots::remote_icub(&net, "/icubSim", "/impedance")?;
        robot.use_remote_clock(&net, "/clock/rpc", "/impedance/clock:o")?;
        robot
    } else {
        wbc::robots::local_icub(sim_device::SimConfig::default())?
    };
    let mut c = JointImpedance::new(robot.model(), 30.0, 1.0)?;
    // 100 Hz over the robot's 1 kHz firmware, in lockstep: the robot's time moves only when
    // the loop steps it.
    let stats = run(&mut c, &mut robot, Timing::LockstepEvery { ticks: 10, delay: 0 }, seconds)?;
    println!(
        "{} ticks at 100 Hz, {:.1} s of robot time; the joints stayed within {:.4} rad of the start posture; loop p50 {:.0} µs",
        stats.ticks, stats.robot_time, c.worst, stats.loop_p50_us
    );
    Ok(())
}
