//! A new controller in a page: joint impedance about the posture the robot starts in, plus
//! gravity compensation, `τ = g_j(q) − K (q − q₀) − D q̇` (thesis Fig. 3.3). It sees the
//! robot through the WBI traits only, so the same controller runs on the simulated iCub in
//! this process (the default) and on a robot served over the network (`--remote`: a
//! `robot-interface` found through yarp.conf's name server, stepped in lockstep):
//!
//! ```sh
//! cargo run --release -p wbc --example joint_impedance -- 5              # simulated seconds
//! yarp-lite server &  robot-interface --config icub-sim.toml &
//! cargo run --release -p wbc --example joint_impedance -- 5 --remote
//! ```
use controllers::{run, ControlError, Controller, Timing};
use nalgebra::DVector;
use wbi::dynamics::State;
use wbi::{ControlMode, JointSelector, Model, RobotModel, Time, WholeBodyModel, WholeBodyRobot};

/// The controller: its gains, and every buffer a step needs, sized for the robot's model.
struct JointImpedance {
    stiffness: f64,
    damping: f64,
    model: RobotModel,
    state: State,
    gravity: DVector<f64>,
    q0: DVector<f64>,
    qd: DVector<f64>,
    tau: Vec<f64>,
}

impl JointImpedance {
    /// Stiffness (N m/rad) and damping (N m s/rad) on every joint of `model`.
    fn new(model: &Model, stiffness: f64, damping: f64) -> JointImpedance {
        let n = model.n_joints();
        JointImpedance {
            stiffness,
            damping,
            model: RobotModel::new(model.clone()),
            state: State::zeros(model),
            gravity: DVector::zeros(model.nv()),
            q0: DVector::zeros(n),
            qd: DVector::zeros(n),
            tau: vec![0.0; n],
        }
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
        self.model.set_state(&self.state)?;
        self.model.gravity_forces(&mut self.gravity)?;
        // The gravity vector's joint rows follow its base rows.
        let base = self.gravity.len() - self.tau.len();
        for k in 0..self.tau.len() {
            let spring = self.stiffness * (self.state.joint_pos[k] - self.q0[k]);
            self.tau[k] = self.gravity[base + k] - spring - self.damping * self.qd[k];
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
    let mut c = JointImpedance::new(robot.model(), 30.0, 1.0);
    // 100 Hz over the robot's 1 kHz firmware, in lockstep: the robot's time moves only when
    // the loop steps it.
    let stats = run(&mut c, &mut robot, Timing::LockstepEvery { ticks: 10, delay: 0 }, seconds)?;
    println!("{} ticks at 100 Hz; loop p50 {:.0} µs", stats.ticks, stats.loop_p50_us);
    Ok(())
}
