//! What a balancing run records: every control tick's CoM, momentum, posture and torque
//! figures and each foot's wrench (the controller's, the sensors', the simulator's truth).

/// One foot at one control tick.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct FootSample {
    /// The controller's wrench: normal force (N) and CoP (m, in the foot's contact frame).
    pub fz: f64,
    /// Its CoP.
    pub cop: Option<(f64, f64)>,
    /// What the robot's sensors say (the WBI's F/T-based contact wrench): normal force.
    pub fz_measured: f64,
    /// Its CoP.
    pub cop_measured: Option<(f64, f64)>,
    /// The simulator's truth (in-process runs only): normal force, CoP.
    pub fz_true: Option<f64>,
    /// The true CoP.
    pub cop_true: Option<(f64, f64)>,
    /// How far the sole has slid horizontally from where it started (m; truth).
    pub slip: Option<f64>,
    /// How far the sole frame's origin has risen from where it started (m; truth).
    pub lift: Option<f64>,
}

/// One control tick.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Sample {
    /// Robot time (s).
    pub t: f64,
    /// CoM and its reference (m, world).
    pub com: [f64; 3],
    /// The reference.
    pub com_ref: [f64; 3],
    /// `‖H − H_r‖`, `H_r = (m ẋ_r, 0)`: the momentum error (kg m/s and kg m²/s together).
    pub momentum_error: f64,
    /// `‖q − q_r‖` (rad).
    pub posture_error: f64,
    /// `‖τ‖` and `max |τ_i|` (N m).
    pub torque_norm: f64,
    /// The largest.
    pub torque_max: f64,
    /// Whether the QP was relaxed (the demand not met).
    pub relaxed: bool,
    /// The feet, in the controller's order.
    pub feet: Vec<FootSample>,
    /// The true base height (in-process runs only, m).
    pub base_z: Option<f64>,
}

/// What a run records, and what it was.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Log {
    /// The run's name (scenario and variant).
    pub name: String,
    /// The commit, the seed, the configurations.
    pub meta: serde_json::Value,
    /// The feet's names.
    pub feet: Vec<String>,
    /// The ticks.
    pub samples: Vec<Sample>,
    /// The balancer's estimated configuration at each sample (base pose and joints; the
    /// velocities left zero), for static analyses of the path (not written out).
    #[serde(skip)]
    pub configurations: Vec<(f64, wbi::dynamics::State)>,
}
