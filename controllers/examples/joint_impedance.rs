//! A new controller against the `Controller` trait, in under 50 lines (the `impl` below):
//! joint impedance about the posture the robot starts in, plus gravity compensation,
//! `τ = g_j(q) − K (q − q₀) − D q̇` (thesis Fig. 3.3). It sees the robot through the WBI
//! traits only, so it runs on anything that implements them; here, a robot served over the
//! network and stepped in lockstep, as in the README's "The simulated iCub on the network":
//!
//! ```sh
//! yarp-lite server &  robot-interface --config icub-sim.toml &
//! cargo run --release -p controllers --example joint_impedance -- 5    # simulated seconds
//! ```
use controllers::{run, ControlError, Controller, Timing};
use nalgebra::DVector;
use wbi::{ControlMode, JointSelector, RobotModel, Time, WholeBodyModel, WholeBodyRobot};

struct JointImpedance {
    stiffness: f64,
    damping: f64,
    model: Option<RobotModel>,
    q0: DVector<f64>,
    qd: DVector<f64>,
    st: wbi::dynamics::State,
    g: DVector<f64>,
    tau: Vec<f64>,
}

impl Controller for JointImpedance {
    fn configure(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        let model = robot.model().clone();
        (self.q0, self.qd) = (DVector::zeros(model.n_joints()), DVector::zeros(model.n_joints()));
        robot.joint_positions(&mut self.q0)?;
        (self.st, self.g, self.tau) =
            (wbi::dynamics::State::zeros(&model), DVector::zeros(model.nv()), vec![0.0; model.n_joints()]);
        self.model = Some(RobotModel::new(model));
        Ok(())
    }
    fn start(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        Ok(robot.set_control_mode(JointSelector::All, ControlMode::Torque)?)
    }
    fn step(&mut self, _t: Time, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        let m = self.model.as_mut().ok_or_else(|| ControlError::Config("step before configure".into()))?;
        let n = self.q0.len();
        robot.joint_positions(&mut self.st.joint_pos)?;
        robot.joint_velocities(&mut self.qd)?;
        self.st.base = robot.base_pose()?.value;
        m.set_state(&self.st)?;
        m.gravity_forces(&mut self.g)?;
        let nb = self.g.len() - n;
        for k in 0..n {
            self.tau[k] =
                self.g[nb + k] - self.stiffness * (self.st.joint_pos[k] - self.q0[k]) - self.damping * self.qd[k];
        }
        Ok(robot.set_references(JointSelector::All, &self.tau)?)
    }
    fn stop(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        Ok(robot.set_control_mode(JointSelector::All, ControlMode::Position)?)
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seconds: f64 = std::env::args().nth(1).map(|s| s.parse()).transpose()?.unwrap_or(5.0);
    let net = yarp_lite::Network::default_network()?;
    let model = wbi::icub::load_model(None, None, false)?;
    let mut robot = devices::wholebody::remote_icub(&net, model, "/icubSim", "/impedance", None, Default::default())?;
    robot.use_remote_clock(&net, "/clock/rpc", "/impedance/clock:o")?;
    let mut c = JointImpedance {
        stiffness: 30.0,
        damping: 1.0,
        model: None,
        q0: DVector::zeros(0),
        qd: DVector::zeros(0),
        st: wbi::dynamics::State::zeros(robot.model()),
        g: DVector::zeros(0),
        tau: Vec::new(),
    };
    let stats = run(&mut c, &mut robot, Timing::LockstepEvery { ticks: 10, delay: 0 }, seconds, |_, _, _| Ok(()))?;
    println!("{} ticks at 100 Hz; loop p50 {:.0} µs", stats.ticks, stats.loop_p50_us);
    Ok(())
}
