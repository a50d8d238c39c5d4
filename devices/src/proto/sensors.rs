//! YARP 3.5's sensor servers on the wire (capture `imu`):
//!
//! - `multipleanalogsensorsserver`: `<name>/measures:o` streams a 10-item list, one item per
//!   category in [`Category`] order; each category is a list of measurements, each measurement
//!   `(vector timestamp)` (a float64 vector and a float64); an empty category is `()`.
//!   `<name>/rpc:o` (an RPC *server*, despite its name) answers `getMetadata` with 10 lists of
//!   `(name frame "")` triples, one per measurement, in the same order.
//! - `analogServer` (the legacy F/T ports iCub tools still read, `/icubSim/left_leg/analog:o`):
//!   a `yarp::sig::Vector` of the six wrench components, stamped.
//! - `inertial` (`ServerInertial`, `/icubSim/inertial`): 12 float64, roll-pitch-yaw (deg),
//!   proper acceleration (m/s²), angular velocity (deg/s), magnetic field (zeros here).
//!
//! Units at the wire: gyroscopes in deg/s, orientation in degrees; forces N, torques N m.

use yarp_lite::bottle::tag;
use yarp_lite::{Bottle, Value};

use super::ProtoError;

/// The ten categories of `multipleanalogsensorsserver`, in wire order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Category {
    /// Three-axis gyroscopes (deg/s).
    Gyroscopes = 0,
    /// Three-axis linear accelerometers (m/s²).
    Accelerometers = 1,
    /// Three-axis magnetometers.
    Magnetometers = 2,
    /// Orientation sensors (roll, pitch, yaw in degrees).
    Orientation = 3,
    /// Temperature sensors.
    Temperature = 4,
    /// Six-axis force/torque sensors (force then torque).
    ForceTorque = 5,
    /// Contact load-cell arrays.
    ContactLoadCells = 6,
    /// Encoder arrays.
    EncoderArrays = 7,
    /// Skin patches.
    Skin = 8,
    /// Position sensors.
    Position = 9,
}

/// Number of categories.
pub const CATEGORIES: usize = 10;

/// Most measurements a decoder accepts per category, and entries per measurement.
pub const MAX_MEASUREMENTS: usize = 256;
/// Most values in one measurement.
pub const MAX_VALUES: usize = 4096;

/// One measurement: values and the time they were taken.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Measurement {
    /// The values.
    pub values: Vec<f64>,
    /// Their timestamp (s).
    pub time: f64,
}

/// A whole `measures:o` message: per category, its measurements.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SensorData {
    /// Indexed by [`Category`] as usize.
    pub categories: [Vec<Measurement>; CATEGORIES],
}

impl SensorData {
    /// Encodes into `out` (replacing it), without allocating once `out` has grown.
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.clear();
        header(out, 0, CATEGORIES);
        for c in &self.categories {
            header(out, 0, c.len());
            for m in c {
                header(out, 0, 2);
                header(out, tag::FLOAT64, m.values.len());
                for x in &m.values {
                    out.extend_from_slice(&x.to_le_bytes());
                }
                out.extend_from_slice(&tag::FLOAT64.to_le_bytes());
                out.extend_from_slice(&m.time.to_le_bytes());
            }
        }
    }

    /// Decodes a message into `self`, reusing its vectors.
    pub fn decode_from(&mut self, bytes: &[u8]) -> Result<(), ProtoError> {
        let mut r = Cursor { b: bytes, pos: 0 };
        let (spec, n) = r.list()?;
        if spec != 0 || n != CATEGORIES {
            return Err(layout("measures", "a plain list of 10 categories", format!("tag {spec}, {n} items")));
        }
        for c in &mut self.categories {
            let (spec, n) = r.list()?;
            if spec != 0 && n != 0 {
                return Err(layout("category", "a plain list", format!("item tag {spec}")));
            }
            if n > MAX_MEASUREMENTS {
                return Err(ProtoError::TooLong { what: "category", got: n, limit: MAX_MEASUREMENTS });
            }
            c.resize_with(n, Measurement::default);
            for m in c.iter_mut() {
                let (spec, k) = r.list()?;
                if spec != 0 || k != 2 {
                    return Err(layout("measurement", "(vector timestamp)", format!("tag {spec}, {k} items")));
                }
                let (vspec, len) = r.list()?;
                if vspec != tag::FLOAT64 && len != 0 {
                    return Err(layout("measurement vector", "a float64 vector", format!("item tag {vspec}")));
                }
                if len > MAX_VALUES || len * 8 > bytes.len() - r.pos {
                    return Err(ProtoError::TooLong { what: "measurement vector", got: len, limit: MAX_VALUES });
                }
                m.values.clear();
                for _ in 0..len {
                    m.values.push(r.f64()?);
                }
                let t = r.i32()?;
                m.time = match t {
                    tag::FLOAT64 => r.f64()?,
                    tag::INT32 => r.i32()? as f64,
                    t => return Err(layout("timestamp", "a float64", format!("tag {t}"))),
                };
            }
        }
        if r.pos != bytes.len() {
            return Err(layout("measures", "nothing after it", format!("{} more bytes", bytes.len() - r.pos)));
        }
        Ok(())
    }
}

/// One sensor's metadata, as `getMetadata` lists it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Metadata {
    /// The sensor's name.
    pub name: String,
    /// The frame its measurement is expressed in.
    pub frame: String,
    /// Free text (empty here).
    pub extra: String,
}

/// The reply to `getMetadata`: per category, its sensors (strings tagged one by one, as the
/// real server sends them).
pub fn metadata_reply(categories: &[Vec<Metadata>; CATEGORIES]) -> Bottle {
    Bottle::from_values(
        categories
            .iter()
            .map(|c| {
                Value::List(Bottle::from_values(
                    c.iter()
                        .map(|m| {
                            Value::List(Bottle::plain_from_values(vec![
                                Value::String(m.name.clone()),
                                Value::String(m.frame.clone()),
                                Value::String(m.extra.clone()),
                            ]))
                        })
                        .collect(),
                ))
            })
            .collect(),
    )
}

/// Reads a `getMetadata` reply.
pub fn parse_metadata(b: &Bottle) -> Result<[Vec<Metadata>; CATEGORIES], ProtoError> {
    if b.len() != CATEGORIES {
        return Err(layout("getMetadata reply", "10 lists", b.to_text()));
    }
    let mut out: [Vec<Metadata>; CATEGORIES] = Default::default();
    for (c, v) in out.iter_mut().zip(b.iter()) {
        let l = v.as_list().ok_or_else(|| layout("getMetadata category", "a list", v.to_text()))?;
        for m in l.iter() {
            let t = m
                .as_list()
                .filter(|t| t.len() == 3)
                .ok_or_else(|| layout("metadata", "(name frame extra)", m.to_text()))?;
            let s = |i: usize| t.get(i).and_then(Value::as_str).unwrap_or("").to_string();
            c.push(Metadata { name: s(0), frame: s(1), extra: s(2) });
        }
    }
    Ok(out)
}

/// Whether a request is `getMetadata` (a string from a generated client, a word from `yarp rpc`).
pub fn is_get_metadata(b: &Bottle) -> bool {
    b.get(0).and_then(Value::as_word).as_deref() == Some("getMetadata")
}

fn layout(what: &'static str, expected: &'static str, found: String) -> ProtoError {
    ProtoError::Layout { what, expected, found }
}

fn header(out: &mut Vec<u8>, item: i32, n: usize) {
    out.extend_from_slice(&(tag::LIST | item).to_le_bytes());
    out.extend_from_slice(&(n as i32).to_le_bytes());
}

struct Cursor<'a> {
    b: &'a [u8],
    pos: usize,
}

impl Cursor<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], ProtoError> {
        let end = self.pos.checked_add(N).filter(|&e| e <= self.b.len()).ok_or(ProtoError::Truncated(self.pos))?;
        let a = self.b[self.pos..end].try_into().expect("N bytes");
        self.pos = end;
        Ok(a)
    }
    fn i32(&mut self) -> Result<i32, ProtoError> {
        Ok(i32::from_le_bytes(self.take()?))
    }
    fn f64(&mut self) -> Result<f64, ProtoError> {
        Ok(f64::from_le_bytes(self.take()?))
    }
    fn list(&mut self) -> Result<(i32, usize), ProtoError> {
        let t = self.i32()?;
        if t & tag::LIST == 0 || t & tag::DICT != 0 {
            return Err(layout("item", "a list", format!("tag {t}")));
        }
        let n = self.i32()?;
        let n = usize::try_from(n).map_err(|_| layout("list", "a length >= 0", n.to_string()))?;
        Ok((t & !tag::LIST, n))
    }
}
