//! What a [`super::WholeBody`] is built with: the base's source, the joint velocities, the
//! barrier of lockstep steps over the network.

use wbi::estimation::BaseEstimatorConfig;

/// Where the base state comes from.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BaseSource {
    /// Leg kinematics with the contact foot (the only source on a real robot).
    Estimated(BaseEstimatorConfig),
    /// The simulator's ground truth, read from a local simulation through
    /// [`WholeBody::set_ground_truth`]: for comparing estimators and controllers, never
    /// available on a real robot.
    GroundTruth,
}

/// How joint velocities are obtained.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum VelocityFilter {
    /// The boards' own velocity estimates.
    Device,
    /// Encoder differences over the stamps' times, low-passed at `cutoff_hz`.
    LowPass {
        /// Cutoff frequency (Hz).
        cutoff_hz: f64,
    },
}

/// What a [`WholeBody`] is built with.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
pub struct WholeBodyConfig {
    /// The base state's source.
    pub base: BaseSource,
    /// Joint velocities.
    pub velocity: VelocityFilter,
    /// World pose of the first foot's sole at start (default: the identity, the sole on the
    /// floor at the world origin).
    #[serde(default)]
    pub world_sole: Option<[f64; 7]>,
    /// Read boards in this process as a network reader reads served ones: the stamp's time
    /// to the 15 digits YARP's envelope carries, revolute positions and velocities through
    /// degrees and back. With it a run in-process gives the same bits as the same run over
    /// TCP (`wbc demo` compares the two so); without it (the default) they part at round-off
    /// from the first tick.
    #[serde(default)]
    pub wire_rounding: bool,
}

impl Default for WholeBodyConfig {
    fn default() -> Self {
        WholeBodyConfig {
            base: BaseSource::Estimated(BaseEstimatorConfig::default()),
            velocity: VelocityFilter::Device,
            world_sole: None,
            wire_rounding: false,
        }
    }
}

/// How a lockstep step over the network makes its barrier (see `crate::nws::host` and
/// [`crate::proto::lockstep`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Barrier {
    /// One `stepWithCommands` exchange per step, carrying the commands and returning the
    /// state, when the server has it (ours does); else [`Barrier::Streams`].
    #[default]
    Exchange,
    /// YARP's standard ports only: stream the commands, flush them, `stepSimulationAndWait`,
    /// then wait for the stepped tick's state on the state streams. What any ClockServer
    /// and control-board server (gazebo-yarp-plugins) supports.
    Streams,
}
