//! The control board's streams, byte for byte as YARP 3.5's `controlBoard_nws_yarp` and
//! `remote_controlboard` send them:
//!
//! - `stateExt:o`: YARP's `jointData`, a 22-item list: nine float64 vectors (joint
//!   position, velocity, acceleration; motor position, velocity, acceleration; torque, PWM,
//!   current), then the control and interaction modes as int32 vectors, each vector
//!   followed by its validity (`[ok]` / `[fail]`). Every vector has exactly one entry per
//!   axis: `remote_controlboard` copies `size()` entries unchecked.
//! - `state:o`: a `yarp::sig::Vector` of joint positions (`0a 01 00 00 <n>` + float64s).
//! - `command:i`: a `PortablePair<Bottle, Vector>`: the head (`([dtqs])`, `([dtq] j)`,
//!   `([dtqg] n (j...))` and the same for `vmo`, `dpo`, `pos`) and the body, a float64 vector.
//!
//! Encoders write into a caller's buffer and decoders fill a caller's structure: neither
//! allocates once the buffers have grown to the message's size (the 1 kHz path).

use yarp_lite::bottle::tag;
use yarp_lite::Vocab;

use super::vocab as v;
use super::ProtoError;

/// The most axes a decoder accepts in one message (iCub's largest part has 16; a whole
/// remapped robot has a few dozen).
pub const MAX_AXES: usize = 1024;

/// The nine float64 vectors of `jointData`, in wire order.
pub const FLOAT_FIELDS: [&str; 9] = [
    "jointPosition",
    "jointVelocity",
    "jointAcceleration",
    "motorPosition",
    "motorVelocity",
    "motorAcceleration",
    "torque",
    "pwmDutycycle",
    "current",
];

/// Index of each float field in [`JointData::floats`].
pub mod field {
    /// Joint positions.
    pub const POSITION: usize = 0;
    /// Joint velocities.
    pub const VELOCITY: usize = 1;
    /// Joint accelerations.
    pub const ACCELERATION: usize = 2;
    /// Motor positions.
    pub const MOTOR_POSITION: usize = 3;
    /// Motor velocities.
    pub const MOTOR_VELOCITY: usize = 4;
    /// Motor accelerations.
    pub const MOTOR_ACCELERATION: usize = 5;
    /// Joint torques.
    pub const TORQUE: usize = 6;
    /// PWM duty cycles.
    pub const PWM: usize = 7;
    /// Motor currents.
    pub const CURRENT: usize = 8;
}

/// YARP's `jointData`, in wire units (degrees for revolute joints).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointData {
    /// The nine float64 vectors ([`field`] indexes them) and their validity.
    pub floats: [(Vec<f64>, bool); 9],
    /// Control modes as int32 vocabs, and their validity.
    pub control_modes: (Vec<i32>, bool),
    /// Interaction modes as int32 vocabs, and their validity.
    pub interaction_modes: (Vec<i32>, bool),
}

impl JointData {
    /// All vectors `n` long, zero, invalid.
    pub fn with_axes(n: usize) -> JointData {
        let mut d = JointData::default();
        d.resize(n);
        d
    }

    /// Makes every vector `n` long (new entries zero), keeping the validity flags.
    pub fn resize(&mut self, n: usize) {
        for (f, _) in &mut self.floats {
            f.resize(n, 0.0);
        }
        self.control_modes.0.resize(n, 0);
        self.interaction_modes.0.resize(n, 0);
    }

    /// Number of axes (the length of the joint positions).
    pub fn axes(&self) -> usize {
        self.floats[field::POSITION].0.len()
    }

    /// Encodes the message body (no envelope) into `out`, replacing its contents.
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.clear();
        list_header(out, 0, 22);
        for (values, valid) in &self.floats {
            float_vector(out, values);
            validity(out, *valid);
        }
        for (values, valid) in [&self.control_modes, &self.interaction_modes] {
            list_header(out, tag::INT32, values.len());
            for x in values {
                out.extend_from_slice(&x.to_le_bytes());
            }
            validity(out, *valid);
        }
    }

    /// Decodes a message body into `self`, reusing its vectors. Fails, leaving `self` in
    /// an unspecified but valid state, on anything but the exact layout; vectors of unequal
    /// lengths are refused too (a sender that does so would crash a real client).
    pub fn decode_from(&mut self, bytes: &[u8]) -> Result<(), ProtoError> {
        let mut r = Reader::new(bytes);
        let (spec, n) = r.list("jointData")?;
        if spec != 0 || n != 22 {
            return Err(layout("jointData", "a plain list of 22 items", format!("tag {spec}, {n} items")));
        }
        let mut axes = None;
        for (i, (values, valid)) in self.floats.iter_mut().enumerate() {
            r.float_vector(FLOAT_FIELDS[i], values)?;
            check_len(FLOAT_FIELDS[i], values.len(), &mut axes)?;
            *valid = r.validity(FLOAT_FIELDS[i])?;
        }
        for (what, (values, valid)) in
            [("controlMode", &mut self.control_modes), ("interactionMode", &mut self.interaction_modes)]
        {
            r.int_vector(what, values)?;
            check_len(what, values.len(), &mut axes)?;
            *valid = r.validity(what)?;
        }
        r.end("jointData")
    }
}

fn check_len(what: &'static str, n: usize, axes: &mut Option<usize>) -> Result<(), ProtoError> {
    match *axes {
        None => {
            *axes = Some(n);
            Ok(())
        }
        Some(a) if a == n => Ok(()),
        Some(a) => Err(layout(what, "as many entries as jointPosition", format!("{n} against {a}"))),
    }
}

/// Encodes `state:o`'s Vector of joint positions into `out`, replacing its contents.
pub fn encode_state_vector(positions: &[f64], out: &mut Vec<u8>) {
    out.clear();
    float_vector(out, positions);
}

/// Decodes a `yarp::sig::Vector` of float64 into `out` (reused).
pub fn decode_state_vector(bytes: &[u8], out: &mut Vec<f64>) -> Result<(), ProtoError> {
    let mut r = Reader::new(bytes);
    r.float_vector("Vector", out)?;
    r.end("Vector")
}

/// What a streamed command sets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CommandKind {
    /// Torque references (`dtq`).
    Torque,
    /// Velocity references (`vmo`).
    Velocity,
    /// Position-direct references (`dpo`).
    PositionDirect,
    /// Position moves with trajectory generation (`poss`, all joints only).
    PositionMove,
}

impl CommandKind {
    /// The (single, all, group) head vocabs.
    pub fn vocabs(self) -> (Option<Vocab>, Vocab, Option<Vocab>) {
        match self {
            CommandKind::Torque => (Some(v::TORQUES_DIRECT), v::TORQUES_DIRECTS, Some(v::TORQUES_DIRECT_GROUP)),
            CommandKind::Velocity => (Some(v::VELOCITY_MOVE), v::VELOCITY_MOVES, Some(v::VELOCITY_MOVE_GROUP)),
            CommandKind::PositionDirect => {
                (Some(v::POSITION_DIRECT), v::POSITION_DIRECTS, Some(v::POSITION_DIRECT_GROUP))
            }
            CommandKind::PositionMove => (None, v::POSITION_MOVES, None),
        }
    }

    fn from_head(h: Vocab) -> Option<(CommandKind, Shape)> {
        for k in [CommandKind::Torque, CommandKind::Velocity, CommandKind::PositionDirect, CommandKind::PositionMove] {
            let (one, all, group) = k.vocabs();
            if one == Some(h) {
                return Some((k, Shape::One));
            }
            if all == h {
                return Some((k, Shape::All));
            }
            if group == Some(h) {
                return Some((k, Shape::Group));
            }
        }
        None
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Shape {
    One,
    All,
    Group,
}

/// A decoded streaming command: `joints[i]` gets `values[i]`, or, when `all`, every axis
/// of the part gets its entry of `values` (in wire units).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StreamCommand {
    /// What it sets (`None` until decoded).
    pub kind: Option<CommandKind>,
    /// True for the all-joint form.
    pub all: bool,
    /// The joints of the single and group forms (part indices; unchecked against the part).
    pub joints: Vec<usize>,
    /// The values.
    pub values: Vec<f64>,
}

impl StreamCommand {
    /// Decodes a `command:i` message into `self` (reused). A head YARP streams that we refuse
    /// (`ipwm`, `icur`, the legacy mode heads `posd`, `veld`) is [`ProtoError::Unsupported`]
    /// with the reason; one YARP does not know is [`ProtoError::Unknown`].
    pub fn decode_from(&mut self, bytes: &[u8]) -> Result<(), ProtoError> {
        let mut r = Reader::new(bytes);
        let (spec, n) = r.list("command")?;
        if spec != 0 || n != 2 {
            return Err(layout("command", "a pair (head body)", format!("tag {spec}, {n} items")));
        }
        let (hspec, hn) = r.list("command head")?;
        if hn == 0 {
            return Err(layout("command head", "a vocab", "an empty list".into()));
        }
        let head = r.vocab(hspec, "command head")?;
        let refused = |why| ProtoError::Unsupported { what: format!("the streamed [{head}] command"), why };
        if head == Vocab::new("ipwm") {
            return Err(refused(super::refusals::NO_PWM));
        }
        if head == Vocab::new("icur") {
            return Err(refused(super::refusals::NO_CURRENT));
        }
        if head == Vocab::new("posd") || head == Vocab::new("veld") {
            return Err(refused("YARP's legacy mode heads are not streamed here: set the mode with [set] [icmd]"));
        }
        let (kind, shape) = CommandKind::from_head(head).ok_or_else(|| ProtoError::Unknown(format!("[{head}]")))?;
        self.kind = Some(kind);
        self.joints.clear();
        self.all = shape == Shape::All;
        match shape {
            Shape::All => {
                if hn != 1 {
                    return Err(layout("command head", "one vocab", format!("{hn} items")));
                }
            }
            Shape::One => {
                if hn != 2 {
                    return Err(layout("command head", "a vocab and a joint", format!("{hn} items")));
                }
                self.joints.push(r.index(hspec, "joint")?);
            }
            Shape::Group => {
                if hn != 3 {
                    return Err(layout("command head", "a vocab, a count and a joint list", format!("{hn} items")));
                }
                let count = r.index(hspec, "joint count")?;
                let (lspec, ln) = r.list("joint list")?;
                if ln != count {
                    return Err(layout("joint list", "as many joints as its count", format!("{ln} against {count}")));
                }
                if ln > MAX_AXES {
                    return Err(ProtoError::TooLong { what: "joint list", got: ln, limit: MAX_AXES });
                }
                for _ in 0..ln {
                    let j = r.index(lspec, "joint")?;
                    self.joints.push(j);
                }
            }
        }
        r.float_vector("command body", &mut self.values)?;
        r.end("command")?;
        if !self.all && self.values.len() != self.joints.len() {
            return Err(layout(
                "command body",
                "one value per joint",
                format!("{} values for {} joints", self.values.len(), self.joints.len()),
            ));
        }
        Ok(())
    }

    /// Encodes the command into `out`, replacing its contents.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), ProtoError> {
        let kind = self.kind.ok_or_else(|| layout("command", "a kind", "none".into()))?;
        let (one, all, group) = kind.vocabs();
        out.clear();
        list_header(out, 0, 2);
        if self.all {
            list_header(out, tag::VOCAB32, 1);
            out.extend_from_slice(&all.0.to_le_bytes());
        } else if let (1, Some(one)) = (self.joints.len(), one) {
            list_header(out, 0, 2);
            tagged_vocab(out, one);
            tagged_i32(out, self.joints[0] as i32);
        } else {
            let group = group.ok_or_else(|| layout("command", "the all-joint form", "a group".into()))?;
            list_header(out, 0, 3);
            tagged_vocab(out, group);
            tagged_i32(out, self.joints.len() as i32);
            list_header(out, tag::INT32, self.joints.len());
            for &j in &self.joints {
                out.extend_from_slice(&(j as i32).to_le_bytes());
            }
        }
        float_vector(out, &self.values);
        Ok(())
    }
}

fn layout(what: &'static str, expected: &'static str, found: String) -> ProtoError {
    ProtoError::Layout { what, expected, found }
}

fn list_header(out: &mut Vec<u8>, item_tag: i32, n: usize) {
    out.extend_from_slice(&(tag::LIST | item_tag).to_le_bytes());
    out.extend_from_slice(&(n as i32).to_le_bytes());
}

fn float_vector(out: &mut Vec<u8>, values: &[f64]) {
    list_header(out, tag::FLOAT64, values.len());
    for x in values {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

fn tagged_vocab(out: &mut Vec<u8>, x: Vocab) {
    out.extend_from_slice(&tag::VOCAB32.to_le_bytes());
    out.extend_from_slice(&x.0.to_le_bytes());
}

fn tagged_i32(out: &mut Vec<u8>, x: i32) {
    out.extend_from_slice(&tag::INT32.to_le_bytes());
    out.extend_from_slice(&x.to_le_bytes());
}

fn validity(out: &mut Vec<u8>, ok: bool) {
    tagged_vocab(out, if ok { v::OK } else { v::FAIL });
}

/// A bounded cursor over YARP binary Bottle bytes, for the fixed layouts above.
struct Reader<'a> {
    b: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn new(b: &'a [u8]) -> Self {
        Reader { b, pos: 0 }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], ProtoError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.b.len()).ok_or(ProtoError::Truncated(self.pos))?;
        let s = &self.b[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn i32(&mut self) -> Result<i32, ProtoError> {
        Ok(i32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }

    /// A list header: (item tag of a specialised list or 0, length).
    fn list(&mut self, what: &'static str) -> Result<(i32, usize), ProtoError> {
        let t = self.i32()?;
        if t & tag::LIST == 0 || t & tag::DICT != 0 {
            return Err(layout(what, "a list", format!("tag {t}")));
        }
        let n = self.i32()?;
        let n = usize::try_from(n).map_err(|_| layout(what, "a length >= 0", n.to_string()))?;
        Ok((t & !tag::LIST, n))
    }

    /// The tag of the next item: the list's specialisation, or its own.
    fn item_tag(&mut self, spec: i32) -> Result<i32, ProtoError> {
        if spec != 0 {
            Ok(spec)
        } else {
            self.i32()
        }
    }

    fn vocab(&mut self, spec: i32, what: &'static str) -> Result<Vocab, ProtoError> {
        match self.item_tag(spec)? {
            tag::VOCAB32 => Ok(Vocab(self.i32()? as u32)),
            t => Err(layout(what, "a vocab", format!("tag {t}"))),
        }
    }

    /// A non-negative integer (int8/16/32/64 accepted, as YARP's `asInt32` reads them).
    fn index(&mut self, spec: i32, what: &'static str) -> Result<usize, ProtoError> {
        let x: i64 = match self.item_tag(spec)? {
            tag::INT32 => self.i32()? as i64,
            tag::INT8 => self.take(1)?[0] as i8 as i64,
            tag::INT16 => i16::from_le_bytes(self.take(2)?.try_into().expect("2 bytes")) as i64,
            tag::INT64 => i64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")),
            t => return Err(layout(what, "an integer", format!("tag {t}"))),
        };
        usize::try_from(x).map_err(|_| layout(what, "an index >= 0", x.to_string()))
    }

    fn validity(&mut self, what: &'static str) -> Result<bool, ProtoError> {
        match self.vocab(0, what)? {
            v::OK => Ok(true),
            v::FAIL => Ok(false),
            x => Err(layout(what, "[ok] or [fail]", format!("[{x}]"))),
        }
    }

    fn count(&mut self, what: &'static str, n: usize, item: usize) -> Result<(), ProtoError> {
        if n > MAX_AXES {
            return Err(ProtoError::TooLong { what, got: n, limit: MAX_AXES });
        }
        if n * item > self.b.len() - self.pos {
            return Err(ProtoError::Truncated(self.b.len()));
        }
        Ok(())
    }

    fn float_vector(&mut self, what: &'static str, out: &mut Vec<f64>) -> Result<(), ProtoError> {
        let (spec, n) = self.list(what)?;
        if spec != tag::FLOAT64 {
            return Err(layout(what, "a float64 vector (tag 0x10a)", format!("item tag {spec}")));
        }
        self.count(what, n, 8)?;
        out.clear();
        for c in self.take(n * 8)?.chunks_exact(8) {
            out.push(f64::from_le_bytes(c.try_into().expect("8 bytes")));
        }
        Ok(())
    }

    fn int_vector(&mut self, what: &'static str, out: &mut Vec<i32>) -> Result<(), ProtoError> {
        let (spec, n) = self.list(what)?;
        if spec != tag::INT32 {
            return Err(layout(what, "an int32 vector (tag 0x101)", format!("item tag {spec}")));
        }
        self.count(what, n, 4)?;
        out.clear();
        for c in self.take(n * 4)?.chunks_exact(4) {
            out.push(i32::from_le_bytes(c.try_into().expect("4 bytes")));
        }
        Ok(())
    }

    fn end(&self, what: &'static str) -> Result<(), ProtoError> {
        if self.pos != self.b.len() {
            return Err(layout(what, "nothing after it", format!("{} more bytes", self.b.len() - self.pos)));
        }
        Ok(())
    }
}
