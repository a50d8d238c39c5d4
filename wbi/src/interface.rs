//! The Whole-Body Interface: what a controller needs from a robot, whatever the robot is
//! (simulated, real, local or over the network).
//!
//! - [`WholeBodyModel`]: model quantities of (2.14) in an explicit [`VelocityRepresentation`]
//!   (MIXED by default). [`RobotModel`] implements it on [`Model`].
//! - [`WholeBodyStates`]: estimates (joint, base, F/T, IMU, external wrenches), each
//!   timestamped.
//! - [`WholeBodyActuators`]: control modes and references.
//! - [`WholeBodySensors`]: raw sensor readings.
//!
//! Unlike the C++ wholeBodyInterface: sizes are checked and errors typed (no `bool`), "all
//! joints" is [`JointSelector::All`] (not −1), a missing timestamp is `None`, and every
//! quantity says which velocity representation it is in.

use nalgebra::{DMatrix, DVector, Matrix6, Vector6};

use crate::dynamics::{self, Data, DynamicsError, State};
use crate::model::{Model, ModelError};
use crate::spatial::{skew, Force, Se3, V3};
use crate::time::Time;

/// A value with the time it refers to (`None` when the source gives none).
#[derive(Clone, Debug, PartialEq)]
pub struct Stamped<T> {
    /// The value.
    pub value: T,
    /// When it was measured or estimated.
    pub time: Option<Time>,
}

/// How the base velocity is expressed (joint velocities are the same in all three).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum VelocityRepresentation {
    /// Base origin velocity and angular velocity, both in world coordinates (the thesis's).
    #[default]
    Mixed,
    /// Base twist in base coordinates (Pinocchio's LOCAL).
    BodyFixed,
    /// Base twist in world coordinates (spatial velocity at the world origin).
    Inertial,
}

/// Which joints a call is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointSelector {
    /// Every joint.
    All,
    /// One joint, by index.
    One(usize),
}

/// Joint control modes (as the iCub firmware offers them).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ControlMode {
    /// No control: the motor is off.
    Idle,
    /// Position control with trajectory generation.
    Position,
    /// Position references tracked directly (streamed).
    PositionDirect,
    /// Velocity control.
    Velocity,
    /// Joint torque control.
    Torque,
}

/// What a [`WholeBodyStates`] implementation can estimate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Estimate {
    /// Joint positions (rad or m).
    JointPosition,
    /// Joint velocities.
    JointVelocity,
    /// Joint accelerations.
    JointAcceleration,
    /// Joint torques (N m or N).
    JointTorque,
    /// World pose of the base.
    BasePose,
    /// Base velocity (6, in the interface's representation).
    BaseVelocity,
    /// Base acceleration (6).
    BaseAcceleration,
    /// A six-axis force/torque sensor's wrench.
    ForceTorque,
    /// An IMU's orientation, angular velocity and linear acceleration.
    Imu,
    /// An external wrench on a frame.
    ExternalWrench,
}

/// Raw sensors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SensorKind {
    /// Joint encoders.
    Encoder,
    /// Six-axis force/torque sensors.
    ForceTorque,
    /// Inertial measurement units.
    Imu,
    /// Accelerometers.
    Accelerometer,
    /// Gyroscopes.
    Gyroscope,
}

/// One IMU reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuReading {
    /// Orientation (sensor frame in the IMU's world frame).
    pub orientation: nalgebra::Matrix3<f64>,
    /// Angular velocity, sensor frame (rad/s).
    pub angular_velocity: V3,
    /// Proper linear acceleration, sensor frame (m/s²).
    pub linear_acceleration: V3,
}

/// Errors of the interface.
#[derive(Debug, thiserror::Error)]
pub enum WbiError {
    /// No joint with that name or index.
    #[error("unknown joint {0}")]
    UnknownJoint(String),
    /// No frame with that name.
    #[error("unknown frame {0}")]
    UnknownFrame(String),
    /// No sensor with that name or index.
    #[error("unknown sensor {0}")]
    UnknownSensor(String),
    /// The implementation does not provide this.
    #[error("not implemented by this robot: {0}")]
    NotImplemented(&'static str),
    /// Not available yet (no data received, device starting).
    #[error("not ready: {0}")]
    NotReady(String),
    /// A reference or argument outside its range.
    #[error("{what} = {value} is outside [{min}, {max}]")]
    OutOfBounds {
        /// What.
        what: String,
        /// The value.
        value: f64,
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// A wrong-sized buffer.
    #[error("{what} has {got} entries, expected {expected}")]
    Size {
        /// Which argument.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The expected length.
        expected: usize,
    },
    /// The robot could not be reached.
    #[error("communication: {0}")]
    Communication(String),
    /// A model error.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// An algorithm error (sizes, NaN).
    #[error(transparent)]
    Dynamics(#[from] DynamicsError),
}

/// The model quantities of (2.14), in an explicit velocity representation. Results are
/// written into caller buffers (no allocation per call).
///
/// A control tick sets the state once ([`WholeBodyModel::set_state`]); every query then
/// answers for that state, and an implementation computes each quantity at most once per
/// state (the forward kinematics once, the mass matrix at its first query, and so on).
pub trait WholeBodyModel {
    /// Joint names, in generalized-coordinate order.
    fn joint_names(&self) -> Vec<&str>;
    /// Joint index by name.
    fn joint_index(&self, name: &str) -> Result<usize, WbiError>;
    /// Frame index by name.
    fn frame_index(&self, name: &str) -> Result<usize, WbiError>;
    /// Position limits of a joint (lower, upper).
    fn joint_limits(&self, joint: usize) -> Result<(f64, f64), WbiError>;
    /// Velocity DoFs (6 + joints for a floating base).
    fn nv(&self) -> usize;
    /// Total mass.
    fn total_mass(&self) -> f64;
    /// The representation of the state's base velocity and of every quantity below.
    fn velocity_representation(&self) -> VelocityRepresentation;
    /// Changes the representation. The state set before is forgotten (its base velocity was
    /// in the old one): set it again before the next query.
    fn set_velocity_representation(&mut self, rep: VelocityRepresentation);
    /// Sets the state the queries below are about (base velocity in the current
    /// representation). Sizes are checked and non-finite values refused here.
    fn set_state(&mut self, st: &State) -> Result<(), WbiError>;
    /// World pose of a frame.
    fn frame_pose(&mut self, frame: usize) -> Result<Se3, WbiError>;
    /// Frame Jacobian (6 × nv): frame velocity (origin velocity, angular velocity, world) = J ν.
    fn frame_jacobian(&mut self, frame: usize, out: &mut DMatrix<f64>) -> Result<(), WbiError>;
    /// `J̇ ν` of a frame (6).
    fn frame_bias_acceleration(&mut self, frame: usize) -> Result<Vector6<f64>, WbiError>;
    /// Mass matrix (nv × nv).
    fn mass_matrix(&mut self, out: &mut DMatrix<f64>) -> Result<(), WbiError>;
    /// Bias forces h(q, ν) (nv).
    fn bias_forces(&mut self, out: &mut DVector<f64>) -> Result<(), WbiError>;
    /// Gravity forces g(q) (nv).
    fn gravity_forces(&mut self, out: &mut DVector<f64>) -> Result<(), WbiError>;
    /// Inverse dynamics: generalized forces for acceleration `nu_dot`, with external wrenches
    /// on frames (each world-aligned at the frame origin, force first).
    fn inverse_dynamics(
        &mut self,
        nu_dot: &DVector<f64>,
        wrenches: &[(usize, Vector6<f64>)],
        out: &mut DVector<f64>,
    ) -> Result<(), WbiError>;
    /// Centre of mass (world).
    fn com(&mut self) -> Result<V3, WbiError>;
    /// CoM Jacobian (3 × nv).
    fn com_jacobian(&mut self, out: &mut DMatrix<f64>) -> Result<(), WbiError>;
    /// Centroidal momentum matrix (6 × nv): momentum about the CoM, world axes, linear first.
    fn centroidal_momentum_matrix(&mut self, out: &mut DMatrix<f64>) -> Result<(), WbiError>;
    /// Centroidal momentum `A_G ν` (6): linear momentum, then angular momentum about the CoM.
    fn centroidal_momentum(&mut self) -> Result<Vector6<f64>, WbiError>;
    /// Names of the six-axis F/T sensors the model declares, in index order.
    fn ft_sensor_names(&self) -> Vec<&str>;
    /// The frame index in which an F/T sensor's wrench is expressed.
    fn ft_sensor_frame(&self, sensor: usize) -> Result<usize, WbiError>;
}

/// Estimates of the robot's state.
pub trait WholeBodyStates {
    /// What this implementation can estimate.
    fn available(&self) -> Vec<Estimate>;
    /// Joint positions (all joints) into `out`; the time of the newest data.
    fn joint_positions(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError>;
    /// Joint velocities.
    fn joint_velocities(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError>;
    /// Joint accelerations.
    fn joint_accelerations(&mut self, _out: &mut DVector<f64>) -> Result<Option<Time>, WbiError> {
        Err(WbiError::NotImplemented("joint accelerations"))
    }
    /// Joint torques.
    fn joint_torques(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError>;
    /// World pose of the base.
    fn base_pose(&mut self) -> Result<Stamped<Se3>, WbiError>;
    /// Base velocity (6, MIXED).
    fn base_velocity(&mut self) -> Result<Stamped<Vector6<f64>>, WbiError>;
    /// Base acceleration (6, MIXED: origin acceleration, angular acceleration, world).
    fn base_acceleration(&mut self) -> Result<Stamped<Vector6<f64>>, WbiError> {
        Err(WbiError::NotImplemented("base acceleration estimates"))
    }
    /// Wrench of a six-axis F/T sensor, in its frame (force first).
    fn force_torque(&mut self, sensor: usize) -> Result<Stamped<Vector6<f64>>, WbiError>;
    /// An IMU reading.
    fn imu(&mut self, _sensor: usize) -> Result<Stamped<ImuReading>, WbiError> {
        Err(WbiError::NotImplemented("IMU estimates"))
    }
    /// Estimated external wrench on a frame (world-aligned at the frame origin).
    fn external_wrench(&mut self, _frame: usize) -> Result<Stamped<Vector6<f64>>, WbiError> {
        Err(WbiError::NotImplemented("external wrench estimates"))
    }
}

/// Control modes and references.
pub trait WholeBodyActuators {
    /// Sets the control mode of some joints.
    fn set_control_mode(&mut self, joints: JointSelector, mode: ControlMode) -> Result<(), WbiError>;
    /// The current control mode of one joint.
    fn control_mode(&mut self, joint: usize) -> Result<ControlMode, WbiError>;
    /// Sends references for the joints in `joints` (all: one value per joint), interpreted
    /// in each joint's current mode (rad, rad/s or N m). Non-finite values are refused.
    fn set_references(&mut self, joints: JointSelector, refs: &[f64]) -> Result<(), WbiError>;
}

/// Raw sensors.
pub trait WholeBodySensors {
    /// Sensor names of a kind, in index order.
    fn sensors(&self, kind: SensorKind) -> Vec<String>;
    /// Encoder positions of all joints into `out`.
    fn read_encoders(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError>;
    /// One F/T sensor (its frame, force first).
    fn read_force_torque(&mut self, sensor: usize) -> Result<Stamped<Vector6<f64>>, WbiError>;
    /// One IMU.
    fn read_imu(&mut self, _sensor: usize) -> Result<Stamped<ImuReading>, WbiError> {
        Err(WbiError::NotImplemented("IMU"))
    }
    /// One accelerometer: proper acceleration in its frame (m/s²).
    fn read_accelerometer(&mut self, _sensor: usize) -> Result<Stamped<V3>, WbiError> {
        Err(WbiError::NotImplemented("accelerometers"))
    }
    /// One gyroscope: angular velocity in its frame (rad/s).
    fn read_gyroscope(&mut self, _sensor: usize) -> Result<Stamped<V3>, WbiError> {
        Err(WbiError::NotImplemented("gyroscopes"))
    }
}

/// A robot a controller runs on: its states and actuators, plus the three things a control
/// loop does each tick besides computing: read one consistent snapshot, commit the references
/// (so that they reach every part in the same tick), and, in lockstep, advance the robot's
/// time. Implemented over devices, local or remote (`devices::whole_body`).
pub trait WholeBodyRobot: WholeBodyStates + WholeBodyActuators {
    /// The model the robot is described by (the controllers' model).
    fn model(&self) -> &Model;
    /// Reads the whole robot once; the state getters answer from this reading. Returns its time.
    fn update(&mut self) -> Result<Option<Time>, WbiError>;
    /// Makes the references sent since the last tick take effect together (e.g. waits until
    /// remote servers have queued them).
    fn commit(&mut self) -> Result<(), WbiError>;
    /// Lockstep: advances the robot's time by `ticks` steps and returns when the state of the
    /// last one can be read. Robots whose time runs by itself refuse.
    fn step_clock(&mut self, _ticks: u32) -> Result<(), WbiError> {
        Err(WbiError::NotImplemented("stepping this robot's clock"))
    }
    /// Lockstep: [`WholeBodyRobot::commit`] then [`WholeBodyRobot::step_clock`], as one
    /// operation when the robot can do both at once (a remote robot in one round trip).
    fn commit_and_step(&mut self, ticks: u32) -> Result<(), WbiError> {
        self.commit()?;
        self.step_clock(ticks)
    }
    /// The robot's step (s), if its time can be stepped.
    fn step_size(&self) -> Option<f64> {
        None
    }
    /// Makes the next [`WholeBodyRobot::update`] wait for the robot's next state (a robot
    /// whose time runs by itself, followed tick by tick).
    fn wait_next(&mut self) -> Result<(), WbiError> {
        Err(WbiError::NotImplemented("following this robot's ticks"))
    }
}

/// What [`RobotModel`] has computed for its current state.
#[derive(Clone, Copy, Debug, Default)]
struct Computed {
    /// A state is set (its kinematics are in `data`).
    state: bool,
    /// Composite inertias and motion subspaces (`data.yc`, `data.js`).
    composites: bool,
    /// `data.mass_matrix` (MIXED).
    mass_matrix: bool,
    /// `data.com`, `data.com_jacobian`.
    com: bool,
    /// `data.cmm`.
    cmm: bool,
    /// `bias` (MIXED).
    bias: bool,
    /// `gravity` (MIXED).
    gravity: bool,
    /// `data.v`, `data.a` hold the sweep with ν̇ = 0 and no gravity (for J̇ν).
    sweep: bool,
}

/// [`Model`] with its [`Data`], as a [`WholeBodyModel`]: each quantity is computed at most
/// once per [`WholeBodyModel::set_state`], in MIXED, and converted to the representation
/// asked for.
#[derive(Clone, Debug)]
pub struct RobotModel {
    model: Model,
    data: Data,
    rep: VelocityRepresentation,
    mixed: State,
    /// ν_mixed = B ν_rep on the base block, and Ḃ ν_rep, for the current state.
    b: Matrix6<f64>,
    bdot: Vector6<f64>,
    done: Computed,
    bias: DVector<f64>,
    gravity: DVector<f64>,
    forces: Vec<Force>,
    acc: DVector<f64>,
}

impl RobotModel {
    /// Wraps a model; MIXED representation, no state yet.
    pub fn new(model: Model) -> RobotModel {
        let data = Data::new(&model);
        let mixed = State::zeros(&model);
        let forces = vec![Force::ZERO; model.bodies.len()];
        let nv = model.nv();
        RobotModel {
            data,
            rep: VelocityRepresentation::Mixed,
            mixed,
            b: Matrix6::identity(),
            bdot: Vector6::zeros(),
            done: Computed::default(),
            bias: DVector::zeros(nv),
            gravity: DVector::zeros(nv),
            forces,
            acc: DVector::zeros(nv),
            model,
        }
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The current state, MIXED (its base velocity converted from the representation it was
    /// set in).
    pub fn state_mixed(&self) -> Result<&State, WbiError> {
        self.need_state()?;
        Ok(&self.mixed)
    }

    fn need_state(&self) -> Result<(), WbiError> {
        if self.done.state {
            Ok(())
        } else {
            Err(WbiError::NotReady("no state: call set_state first".into()))
        }
    }

    /// The base block B of ν_mixed = B ν_rep, and Ḃ ν_rep (for the bias terms).
    fn base_map(&self, st: &State) -> (Matrix6<f64>, Vector6<f64>) {
        let mut b = Matrix6::identity();
        let mut bdot = Vector6::zeros();
        if !self.model.floating || st.nu.len() < 6 {
            return (b, bdot);
        }
        let r = st.base.rot;
        let lin = V3::new(st.nu[0], st.nu[1], st.nu[2]);
        let ang = V3::new(st.nu[3], st.nu[4], st.nu[5]);
        match self.rep {
            VelocityRepresentation::Mixed => {}
            VelocityRepresentation::BodyFixed => {
                b.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
                b.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
                // d/dt (R v_B) = R (ω_B × v_B)
                let x = r * ang.cross(&lin);
                bdot.fixed_rows_mut::<3>(0).copy_from(&x);
            }
            VelocityRepresentation::Inertial => {
                // ṗ = v_O + ω × p  ⇒  B = [I, −S(p); 0, I], Ḃν = ω × ṗ with ṗ = v_O + ω × p
                b.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-skew(&st.base.pos)));
                let pdot = lin + ang.cross(&st.base.pos);
                bdot.fixed_rows_mut::<3>(0).copy_from(&ang.cross(&pdot));
            }
        }
        (b, bdot)
    }

    fn converts(&self) -> bool {
        self.model.floating && self.rep != VelocityRepresentation::Mixed
    }

    /// out ← Bᵀ out on the base rows (generalized forces).
    fn forces_to_rep(&self, out: &mut DVector<f64>) {
        if self.converts() {
            let t = self.b.transpose() * out.fixed_rows::<6>(0);
            out.fixed_rows_mut::<6>(0).copy_from(&t);
        }
    }

    /// out ← out · B on the base columns (Jacobians, the mass matrix), row by row through a
    /// stack buffer (a 6 × 6 product: no allocation, no scratch).
    fn columns_to_rep(&self, out: &mut DMatrix<f64>) {
        if self.converts() {
            let b = &self.b;
            for r in 0..out.nrows() {
                let mut row = [0.0; 6];
                for (c, x) in row.iter_mut().enumerate() {
                    *x = (0..6).map(|k| out[(r, k)] * b[(k, c)]).sum();
                }
                for (c, x) in row.into_iter().enumerate() {
                    out[(r, c)] = x;
                }
            }
        }
    }

    /// out ← Bᵀ out on the base rows (the mass matrix), column by column.
    fn rows_to_rep(&self, out: &mut DMatrix<f64>) {
        if self.converts() {
            let b = &self.b;
            for c in 0..out.ncols() {
                let mut col = [0.0; 6];
                for (r, x) in col.iter_mut().enumerate() {
                    *x = (0..6).map(|k| b[(k, r)] * out[(k, c)]).sum();
                }
                for (r, x) in col.into_iter().enumerate() {
                    out[(r, c)] = x;
                }
            }
        }
    }

    fn check_frame(&self, frame: usize) -> Result<(), WbiError> {
        if frame >= self.model.frames.len() {
            return Err(WbiError::UnknownFrame(format!("#{frame}")));
        }
        Ok(())
    }

    fn composites(&mut self) {
        if !self.done.composites {
            dynamics::centred_composites(&self.model, &mut self.data, &self.mixed, true);
            self.done.composites = true;
        }
    }

    /// The MIXED mass matrix of the current state in `data.mass_matrix`.
    fn mixed_mass_matrix(&mut self) {
        if !self.done.mass_matrix {
            self.composites();
            dynamics::crba_from_composites(&self.model, &mut self.data);
            self.done.mass_matrix = true;
        }
    }

    fn mixed_com(&mut self) {
        if !self.done.com {
            self.composites();
            dynamics::com_from_composites(&self.model, &mut self.data, &self.mixed);
            self.done.com = true;
        }
    }

    fn mixed_cmm(&mut self) {
        if !self.done.cmm {
            self.composites();
            dynamics::cmm_from_composites(&self.model, &mut self.data, &self.mixed);
            self.done.cmm = true;
        }
    }
}

fn check_out(what: &'static str, m: &DMatrix<f64>, rows: usize, cols: usize) -> Result<(), WbiError> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(WbiError::Size { what, got: m.nrows() * m.ncols(), expected: rows * cols });
    }
    Ok(())
}

fn check_vec(what: &'static str, v: &DVector<f64>, len: usize) -> Result<(), WbiError> {
    if v.len() != len {
        return Err(WbiError::Size { what, got: v.len(), expected: len });
    }
    Ok(())
}

impl WholeBodyModel for RobotModel {
    fn joint_names(&self) -> Vec<&str> {
        self.model.joints.iter().map(|j| j.name.as_str()).collect()
    }
    fn joint_index(&self, name: &str) -> Result<usize, WbiError> {
        self.model.joint(name).ok_or_else(|| WbiError::UnknownJoint(name.to_string()))
    }
    fn frame_index(&self, name: &str) -> Result<usize, WbiError> {
        self.model.frame(name).ok_or_else(|| WbiError::UnknownFrame(name.to_string()))
    }
    fn joint_limits(&self, joint: usize) -> Result<(f64, f64), WbiError> {
        self.model.joints.get(joint).map(|j| j.limits).ok_or_else(|| WbiError::UnknownJoint(format!("#{joint}")))
    }
    fn nv(&self) -> usize {
        self.model.nv()
    }
    fn total_mass(&self) -> f64 {
        self.model.total_mass()
    }
    fn velocity_representation(&self) -> VelocityRepresentation {
        self.rep
    }
    fn set_velocity_representation(&mut self, rep: VelocityRepresentation) {
        if rep != self.rep {
            self.rep = rep;
            self.done = Computed::default();
        }
    }
    fn set_state(&mut self, st: &State) -> Result<(), WbiError> {
        self.done = Computed::default();
        check_vec("nu", &st.nu, self.model.nv())?;
        check_vec("joint_pos", &st.joint_pos, self.model.n_joints())?;
        let (b, bdot) = self.base_map(st);
        self.b = b;
        self.bdot = bdot;
        self.mixed.base = st.base;
        self.mixed.joint_pos.copy_from(&st.joint_pos);
        self.mixed.nu.copy_from(&st.nu);
        if self.converts() {
            let nb = b * st.nu.fixed_rows::<6>(0);
            self.mixed.nu.fixed_rows_mut::<6>(0).copy_from(&nb);
        }
        // Checks finiteness, then the one forward kinematics of this state.
        dynamics::forward_kinematics(&self.model, &mut self.data, &self.mixed)?;
        self.done.state = true;
        Ok(())
    }
    fn frame_pose(&mut self, frame: usize) -> Result<Se3, WbiError> {
        self.need_state()?;
        self.check_frame(frame)?;
        Ok(dynamics::frame_pose(&self.model, &self.data, frame)?)
    }
    fn frame_jacobian(&mut self, frame: usize, out: &mut DMatrix<f64>) -> Result<(), WbiError> {
        self.need_state()?;
        self.check_frame(frame)?;
        check_out("jacobian", out, 6, self.model.nv())?;
        dynamics::frame_jacobian(&self.model, &mut self.data, &self.mixed, frame)?;
        out.copy_from(&self.data.jacobian);
        self.columns_to_rep(out);
        Ok(())
    }
    fn frame_bias_acceleration(&mut self, frame: usize) -> Result<Vector6<f64>, WbiError> {
        self.need_state()?;
        self.check_frame(frame)?;
        if !self.done.sweep {
            // Twists and accelerations only: the wrenches and torques of `data` stay.
            dynamics::motion_sweep(&self.model, &mut self.data, &self.mixed, None, None, false, false);
            self.done.sweep = true;
        }
        let fr = &self.model.frames[frame];
        let a = dynamics::frame_bias_from_sweep(&self.data, fr.body, &fr.placement);
        let mut r = Vector6::new(a.lin.x, a.lin.y, a.lin.z, a.ang.x, a.ang.y, a.ang.z);
        if self.converts() {
            // J̇_rep ν_rep = J̇ν (MIXED) + J_mixed Ḃ ν_rep on the base columns
            dynamics::frame_jacobian(&self.model, &mut self.data, &self.mixed, frame)?;
            r += self.data.jacobian.fixed_columns::<6>(0).fixed_rows::<6>(0) * self.bdot;
        }
        Ok(r)
    }
    fn mass_matrix(&mut self, out: &mut DMatrix<f64>) -> Result<(), WbiError> {
        self.need_state()?;
        check_out("mass matrix", out, self.model.nv(), self.model.nv())?;
        self.mixed_mass_matrix();
        out.copy_from(&self.data.mass_matrix);
        // M_rep = Bᵀ M B on the base rows and columns
        self.columns_to_rep(out);
        self.rows_to_rep(out);
        Ok(())
    }
    fn bias_forces(&mut self, out: &mut DVector<f64>) -> Result<(), WbiError> {
        self.need_state()?;
        check_vec("bias forces", out, self.model.nv())?;
        if !self.done.bias {
            dynamics::rnea_on_kinematics(&self.model, &mut self.data, &self.mixed, None, None, true);
            self.done.sweep = false;
            self.bias.copy_from(&self.data.tau);
            self.done.bias = true;
        }
        out.copy_from(&self.bias);
        if self.converts() {
            // h_rep = Bᵀ (h + M Ḃν)
            self.mixed_mass_matrix();
            let m = &self.data.mass_matrix;
            for (i, o) in out.iter_mut().enumerate() {
                *o += (0..6).map(|k| m[(i, k)] * self.bdot[k]).sum::<f64>();
            }
            self.forces_to_rep(out);
        }
        Ok(())
    }
    fn gravity_forces(&mut self, out: &mut DVector<f64>) -> Result<(), WbiError> {
        self.need_state()?;
        check_vec("gravity forces", out, self.model.nv())?;
        if !self.done.gravity {
            dynamics::gravity_on_kinematics(&self.model, &mut self.data, &self.mixed);
            self.done.sweep = false;
            self.gravity.copy_from(&self.data.tau);
            self.done.gravity = true;
        }
        out.copy_from(&self.gravity);
        self.forces_to_rep(out);
        Ok(())
    }
    fn inverse_dynamics(
        &mut self,
        nu_dot: &DVector<f64>,
        wrenches: &[(usize, Vector6<f64>)],
        out: &mut DVector<f64>,
    ) -> Result<(), WbiError> {
        self.need_state()?;
        check_vec("nu_dot", nu_dot, self.model.nv())?;
        check_vec("inverse dynamics", out, self.model.nv())?;
        dynamics::check_finite("nu_dot", nu_dot.as_slice())?;
        // ν̇_mixed = B ν̇_rep + Ḃ ν_rep
        self.acc.copy_from(nu_dot);
        if self.converts() {
            let ab = self.b * nu_dot.fixed_rows::<6>(0) + self.bdot;
            self.acc.fixed_rows_mut::<6>(0).copy_from(&ab);
        }
        self.forces.iter_mut().for_each(|f| *f = Force::ZERO);
        for (frame, w) in wrenches {
            self.check_frame(*frame)?;
            dynamics::check_finite("external wrench", w.as_slice())?;
            let fr = &self.model.frames[*frame];
            let of = self.data.omi[fr.body].compose(&fr.placement);
            // world-aligned at the frame origin → body coordinates
            let world = Se3::new(nalgebra::Matrix3::identity(), of.pos);
            let f_world_origin = world.act_force(&Force::new(V3::new(w[0], w[1], w[2]), V3::new(w[3], w[4], w[5])));
            let f_body = self.data.omi[fr.body].inv_act_force(&f_world_origin);
            self.forces[fr.body] = self.forces[fr.body].add(&f_body);
        }
        dynamics::rnea_on_kinematics(
            &self.model,
            &mut self.data,
            &self.mixed,
            Some(&self.acc),
            Some(&self.forces),
            true,
        );
        self.done.sweep = false;
        out.copy_from(&self.data.tau);
        self.forces_to_rep(out);
        Ok(())
    }
    fn com(&mut self) -> Result<V3, WbiError> {
        self.need_state()?;
        self.mixed_com();
        Ok(self.data.com)
    }
    fn com_jacobian(&mut self, out: &mut DMatrix<f64>) -> Result<(), WbiError> {
        self.need_state()?;
        check_out("CoM Jacobian", out, 3, self.model.nv())?;
        self.mixed_com();
        out.copy_from(&self.data.com_jacobian);
        self.columns_to_rep(out);
        Ok(())
    }
    fn centroidal_momentum(&mut self) -> Result<Vector6<f64>, WbiError> {
        // Momentum is a physical quantity: the same in every representation.
        self.need_state()?;
        self.mixed_cmm();
        let mut h = Vector6::zeros();
        for (c, x) in self.mixed.nu.iter().enumerate() {
            h += self.data.cmm.fixed_rows::<6>(0).column(c) * *x;
        }
        Ok(h)
    }
    fn ft_sensor_names(&self) -> Vec<&str> {
        self.model.ft_sensors.iter().map(|s| s.name.as_str()).collect()
    }
    fn ft_sensor_frame(&self, sensor: usize) -> Result<usize, WbiError> {
        self.model.ft_sensors.get(sensor).map(|s| s.frame).ok_or_else(|| WbiError::UnknownSensor(format!("#{sensor}")))
    }
    fn centroidal_momentum_matrix(&mut self, out: &mut DMatrix<f64>) -> Result<(), WbiError> {
        self.need_state()?;
        check_out("centroidal momentum matrix", out, 6, self.model.nv())?;
        self.mixed_cmm();
        out.copy_from(&self.data.cmm);
        self.columns_to_rep(out);
        Ok(())
    }
}
