//! YARP 3.5's device protocols as pure encoders and decoders, with no ports or threads: the
//! control board's vocab RPC and its streams ([`controlboard`]), the sensor servers'
//! messages ([`sensors`]), the gazebo-yarp-plugins clock ([`clock`]) and our one-round-trip
//! lockstep exchange on it ([`lockstep`]), the safety layer's events ([`safety`]). Every decoder is bounded (no allocation sized by an unchecked length)
//! and returns a typed [`ProtoError`]. Facts: `shared/design/yarp-devices.md` and the
//! captures `cb_rpc`, `cb_stream`, `cb_client_udp`.

pub mod clock;
pub mod controlboard;
pub mod lockstep;
pub mod pid;
pub mod refusals;
pub mod safety;
pub mod sensors;
pub mod status;
pub mod vocab;

use yarp_lite::Vocab;

/// Why bytes or a Bottle are not a valid device message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtoError {
    /// The message ends early.
    #[error("message truncated at byte {0}")]
    Truncated(usize),
    /// A tag or item other than the layout requires.
    #[error("{what}: expected {expected}, found {found}")]
    Layout {
        /// Which field.
        what: &'static str,
        /// What the layout requires.
        expected: &'static str,
        /// What was there.
        found: String,
    },
    /// A vector longer than the limit.
    #[error("{what} has {got} entries, more than the limit {limit}")]
    TooLong {
        /// Which field.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The limit.
        limit: usize,
    },
    /// A request the server does not know.
    #[error("unknown request {0}")]
    Unknown(String),
    /// A request YARP knows that this server refuses, and why.
    #[error("{what}: {why}")]
    Unsupported {
        /// The request.
        what: String,
        /// Why it is refused.
        why: &'static str,
    },
}

/// A joint's kind, as `IAxisInfo::getJointType` reports it (an int32 vocab on the wire).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointType {
    /// Rotation: degrees at the wire, radians in our traits.
    #[default]
    Revolute,
    /// Translation: metres everywhere.
    Prismatic,
}

impl JointType {
    /// YARP's vocab (`atrv`, `atpr`).
    pub fn vocab(self) -> Vocab {
        match self {
            JointType::Revolute => vocab::JOINT_REVOLUTE,
            JointType::Prismatic => vocab::JOINT_PRISMATIC,
        }
    }

    /// The kind a vocab names (`None` for `unkn` and anything else).
    pub fn from_vocab(v: Vocab) -> Option<JointType> {
        match v {
            vocab::JOINT_REVOLUTE => Some(JointType::Revolute),
            vocab::JOINT_PRISMATIC => Some(JointType::Prismatic),
            _ => None,
        }
    }

    /// Wire units per SI unit: 180/π for revolute joints (degrees), 1 for prismatic.
    pub fn wire_scale(self) -> f64 {
        match self {
            JointType::Revolute => 180.0 / std::f64::consts::PI,
            JointType::Prismatic => 1.0,
        }
    }
}
