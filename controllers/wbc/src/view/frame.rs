//! The frames `wbc view` sends its pages, little-endian:
//!
//! | bytes | field |
//! |---|---|
//! | 4 | magic `WBV1` |
//! | 1 | kind: 1 = robot state |
//! | 1 | flags: bit 0 = the robot is lost (a board's state is stale or missing); bit 1 = the base pose is valid; bit 2 = the base pose is the WBI's estimate (the robot publishes no ground truth) |
//! | 2 | joint count `n` (u16) |
//! | 8 | robot time (f64, s; NaN when no state carries one) |
//! | 8 | wall-clock send time (f64, ms since the Unix epoch: the page's latency) |
//! | 28 | base pose (7 f32): position (m), then the orientation's quaternion x, y, z, w; world frame |
//! | 4 n | joint positions (f32, rad or m), in the order the hello listed them |
//! | … | sections, each `tag` (u8), `length` (u16), then `length` bytes |
//!
//! The sections (a page skips a tag it does not know; each is present only when its source
//! is):
//!
//! | tag | section | payload |
//! |---|---|---|
//! | 1 | joint torques | n f32 (N m), the joints' order |
//! | 2 | feet | per foot: flags u8 (bit 0 F/T read, bit 1 in contact, bit 2 CoP valid), then 9 f32: sole origin, contact force, CoP (world, m and N) |
//! | 3 | CoM | 3 f32 (world, m) |
//! | 4 | support polygon | k × 3 f32: its corners, counter-clockwise from above |
//! | 5 | push | 6 f32: the point it acts at, its force (world) |
//! | 6 | robot status | f64 robot time, f32 ticks/s, u32 late ticks, u32 watchdog trips, u32 refused commands, u8 running, then the clients' names (UTF-8, space-separated) |
//! | 7 | safety events | u32 events so far, then the newest one's text (UTF-8) |
//! | 8 | telemetry | 8 f32: CoM reference (3), CoM (3), momentum error norm, joint-error norm |
//!
//! f32 positions are exact to 0.1 µrad over ±π, far below what a drawing shows; the
//! page decodes in `web/view.js` and checks every length.

use devices::proto::status::HostStatusMessage;

use super::overlay::Overlays;

/// The 4 bytes every frame starts with.
pub const MAGIC: [u8; 4] = *b"WBV1";
/// Kind: the robot's state.
pub const KIND_STATE: u8 = 1;
/// Bytes before the joints.
pub const HEADER: usize = 52;

/// The most frames a second a page is sent (live), or a replay keeps of a run.
pub const MAX_RATE_HZ: f64 = 60.0;

/// Section tags (see the module).
pub mod tag {
    /// Joint torques.
    pub const TORQUES: u8 = 1;
    /// The feet's contact overlays.
    pub const FEET: u8 = 2;
    /// The CoM.
    pub const COM: u8 = 3;
    /// The support polygon.
    pub const SUPPORT: u8 = 4;
    /// A push acting.
    pub const PUSH: u8 = 5;
    /// The robot's status.
    pub const STATUS: u8 = 6;
    /// Safety events.
    pub const EVENTS: u8 = 7;
    /// A run's telemetry.
    pub const TELEMETRY: u8 = 8;
}

/// The longest text a section carries (bytes; longer is cut at a character boundary).
pub const MAX_TEXT: usize = 1024;

/// What a frame carries beyond the joints (each part optional).
#[derive(Clone, Copy, Debug, Default)]
pub struct Extras<'a> {
    /// Joint torques, the joints' order.
    pub torques: Option<&'a [f64]>,
    /// Feet, CoM, support polygon and push.
    pub overlays: Option<&'a Overlays>,
    /// The robot's status.
    pub status: Option<&'a HostStatusMessage>,
    /// Safety events so far and the newest one's text.
    pub events: Option<(u64, &'a str)>,
    /// A run's telemetry: CoM reference, CoM, momentum error norm, joint-error norm.
    pub telemetry: Option<&'a [f64; 8]>,
    /// The base pose is the WBI's estimate.
    pub base_estimated: bool,
}

/// One state frame.
#[derive(Clone, Debug, PartialEq)]
pub struct StateFrame<'a> {
    /// A board's state is stale or missing.
    pub lost: bool,
    /// Robot time (s).
    pub time: f64,
    /// Wall-clock send time (ms since the epoch).
    pub sent_ms: f64,
    /// Base pose: position, then quaternion x y z w (`None`: not known).
    pub base: Option<[f64; 7]>,
    /// Joint positions.
    pub joints: &'a [f64],
}

/// The frame's bytes (at most 65535 joints: more are not sent).
pub fn encode_state(f: &StateFrame<'_>) -> Vec<u8> {
    encode_state_with(f, &Extras::default())
}

fn push_f32s(b: &mut Vec<u8>, xs: impl IntoIterator<Item = f64>) {
    for x in xs {
        b.extend_from_slice(&(x as f32).to_le_bytes());
    }
}

/// A section: its tag, then its length, then what `fill` writes (cut at 65535 bytes).
fn section(b: &mut Vec<u8>, tag: u8, fill: impl FnOnce(&mut Vec<u8>)) {
    b.push(tag);
    let at = b.len();
    b.extend_from_slice(&[0, 0]);
    fill(b);
    let len = (b.len() - at - 2).min(u16::MAX as usize);
    b.truncate(at + 2 + len);
    b[at..at + 2].copy_from_slice(&(len as u16).to_le_bytes());
}

/// `s` cut to at most [`MAX_TEXT`] bytes at a character boundary.
fn bounded(s: &str) -> &str {
    let mut end = s.len().min(MAX_TEXT);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

/// The frame with its sections.
pub fn encode_state_with(f: &StateFrame<'_>, x: &Extras<'_>) -> Vec<u8> {
    let n = f.joints.len().min(u16::MAX as usize);
    let mut b = Vec::with_capacity(HEADER + 8 * n + 256);
    b.extend_from_slice(&MAGIC);
    b.push(KIND_STATE);
    b.push(f.lost as u8 | (f.base.is_some() as u8) << 1 | ((x.base_estimated && f.base.is_some()) as u8) << 2);
    b.extend_from_slice(&(n as u16).to_le_bytes());
    b.extend_from_slice(&f.time.to_le_bytes());
    b.extend_from_slice(&f.sent_ms.to_le_bytes());
    for x in f.base.unwrap_or([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]) {
        b.extend_from_slice(&(x as f32).to_le_bytes());
    }
    push_f32s(&mut b, f.joints[..n].iter().copied());
    if let Some(t) = x.torques {
        section(&mut b, tag::TORQUES, |b| push_f32s(b, (0..n).map(|k| t.get(k).copied().unwrap_or(f64::NAN))));
    }
    if let Some(o) = x.overlays {
        section(&mut b, tag::FEET, |b| {
            for foot in &o.feet {
                b.push(foot.measured as u8 | (foot.contact as u8) << 1 | (foot.cop.is_some() as u8) << 2);
                let cop = foot.cop.unwrap_or([f64::NAN; 3]);
                push_f32s(b, foot.sole.into_iter().chain(foot.force).chain(cop));
            }
        });
        section(&mut b, tag::COM, |b| push_f32s(b, o.com));
        section(&mut b, tag::SUPPORT, |b| push_f32s(b, o.support.iter().flatten().copied()));
        if let Some((at, force)) = o.push {
            section(&mut b, tag::PUSH, |b| push_f32s(b, at.into_iter().chain(force)));
        }
    }
    if let Some(s) = x.status {
        section(&mut b, tag::STATUS, |b| {
            b.extend_from_slice(&s.time.to_le_bytes());
            b.extend_from_slice(&(s.ticks_per_s as f32).to_le_bytes());
            for c in [s.late_ticks, s.trips, s.refused] {
                b.extend_from_slice(&(c.min(u32::MAX as u64) as u32).to_le_bytes());
            }
            b.push(s.running as u8);
            b.extend_from_slice(bounded(&s.clients.join(" ")).as_bytes());
        });
    }
    if let Some((count, text)) = x.events {
        section(&mut b, tag::EVENTS, |b| {
            b.extend_from_slice(&(count.min(u32::MAX as u64) as u32).to_le_bytes());
            b.extend_from_slice(bounded(text).as_bytes());
        });
    }
    if let Some(t) = x.telemetry {
        section(&mut b, tag::TELEMETRY, |b| push_f32s(b, t.iter().copied()));
    }
    b
}

/// Why bytes are not a state frame.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Shorter than the header.
    #[error("a frame has at least {HEADER} bytes, got {0}")]
    Short(usize),
    /// Not `WBV1`, or not a state.
    #[error("not a state frame (magic or kind)")]
    NotState,
    /// A section runs past the frame's end.
    #[error("a section (tag {tag}) of {len} bytes runs past the frame's end")]
    Section {
        /// Its tag.
        tag: u8,
        /// Its stated length.
        len: usize,
    },
    /// The length does not match the joint count.
    #[error("{n} joints need {} bytes, got {got}", HEADER + 4 * n)]
    Length {
        /// The count.
        n: usize,
        /// The bytes.
        got: usize,
    },
}

/// A decoded state frame (the tests' and tools' reader; the page has its own in JS).
#[derive(Clone, Debug, PartialEq)]
pub struct DecodedState {
    /// Lost flag.
    pub lost: bool,
    /// Robot time.
    pub time: f64,
    /// Send time (ms since the epoch).
    pub sent_ms: f64,
    /// Base pose (position, quaternion x y z w), if valid.
    pub base: Option<[f32; 7]>,
    /// Joint positions.
    pub joints: Vec<f32>,
    /// The base pose is the WBI's estimate.
    pub base_estimated: bool,
    /// The sections, in order: tag and payload.
    pub sections: Vec<(u8, Vec<u8>)>,
}

impl DecodedState {
    /// The payload of the first section with `tag`.
    pub fn section(&self, tag: u8) -> Option<&[u8]> {
        self.sections.iter().find(|(t, _)| *t == tag).map(|(_, p)| p.as_slice())
    }

    /// A section's payload as f32s (all of it).
    pub fn section_f32s(&self, tag: u8) -> Option<Vec<f32>> {
        self.section(tag).map(f32s)
    }
}

fn f32s(r: &[u8]) -> Vec<f32> {
    r.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect()
}

/// Reads a state frame, bounded by its own length.
pub fn decode_state(b: &[u8]) -> Result<DecodedState, FrameError> {
    if b.len() < HEADER {
        return Err(FrameError::Short(b.len()));
    }
    if b[..4] != MAGIC || b[4] != KIND_STATE {
        return Err(FrameError::NotState);
    }
    let n = u16::from_le_bytes([b[6], b[7]]) as usize;
    let joints_end = HEADER + 4 * n;
    if b.len() < joints_end {
        return Err(FrameError::Length { n, got: b.len() });
    }
    let mut sections = Vec::new();
    let mut at = joints_end;
    while at < b.len() {
        if b.len() - at < 3 {
            return Err(FrameError::Section { tag: b[at], len: b.len() - at });
        }
        let (t, len) = (b[at], u16::from_le_bytes([b[at + 1], b[at + 2]]) as usize);
        if b.len() - at - 3 < len {
            return Err(FrameError::Section { tag: t, len });
        }
        sections.push((t, b[at + 3..at + 3 + len].to_vec()));
        at += 3 + len;
    }
    let f64_at = |i: usize| f64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
    let base: [f32; 7] = f32s(&b[24..HEADER]).try_into().expect("7 floats");
    Ok(DecodedState {
        lost: b[5] & 1 != 0,
        time: f64_at(8),
        sent_ms: f64_at(16),
        base: (b[5] & 2 != 0).then_some(base),
        joints: f32s(&b[HEADER..joints_end]),
        base_estimated: b[5] & 4 != 0,
        sections,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_round_trips_and_bad_bytes_are_typed_errors() {
        let q = [0.1, -2.5, 3.0];
        let pose = [0.1, 0.2, 0.6, 0.0, 0.0, 0.5f64.sin(), 0.5f64.cos()];
        let b = encode_state(&StateFrame { lost: true, time: 1.25, sent_ms: 1.7e12, base: Some(pose), joints: &q });
        assert_eq!(b.len(), HEADER + 12);
        let d = decode_state(&b).unwrap();
        assert!(d.lost && d.time == 1.25 && d.sent_ms == 1.7e12);
        assert_eq!(d.joints, [0.1f32, -2.5, 3.0]);
        assert_eq!(d.base, Some(pose.map(|x| x as f32)));
        let none = encode_state(&StateFrame { lost: false, time: 0.0, sent_ms: 0.0, base: None, joints: &q });
        assert_eq!(decode_state(&none).unwrap().base, None);
        assert_eq!(decode_state(&b[..10]), Err(FrameError::Short(10)));
        assert_eq!(decode_state(&b[..b.len() - 1]), Err(FrameError::Length { n: 3, got: b.len() - 1 }));
        // Sections: each read back, and one cut short is a typed error.
        let o = Overlays {
            com: [0.0, 0.1, 0.5],
            feet: vec![super::super::overlay::FootOverlay {
                measured: true,
                contact: true,
                sole: [0.0, 0.07, 0.0],
                force: [1.0, 2.0, 150.0],
                cop: Some([0.01, 0.07, 0.0]),
            }],
            support: vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.1, 0.0]],
            push: Some(([0.0, 0.0, 0.9], [50.0, 0.0, 0.0])),
            base: None,
        };
        let status =
            HostStatusMessage { time: 2.0, ticks_per_s: 990.0, clients: vec!["/wbc".into()], ..Default::default() };
        let x = Extras {
            torques: Some(&[1.0, 2.0]),
            overlays: Some(&o),
            status: Some(&status),
            events: Some((3, "watchdog torso /wbc")),
            telemetry: Some(&[0.0; 8]),
            base_estimated: true,
        };
        let full =
            encode_state_with(&StateFrame { lost: false, time: 2.0, sent_ms: 0.0, base: Some(pose), joints: &q }, &x);
        let d = decode_state(&full).unwrap();
        assert!(d.base_estimated);
        let tags: Vec<u8> = d.sections.iter().map(|s| s.0).collect();
        assert_eq!(tags, [1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(d.section_f32s(tag::TORQUES).unwrap()[..2], [1.0, 2.0]);
        assert!(d.section_f32s(tag::TORQUES).unwrap()[2].is_nan(), "a joint without a torque is NaN");
        let feet = d.section(tag::FEET).unwrap();
        assert_eq!((feet.len(), feet[0]), (37, 0b111));
        assert_eq!(d.section_f32s(tag::SUPPORT).unwrap().len(), 9);
        assert_eq!(d.section_f32s(tag::PUSH).unwrap(), [0.0, 0.0, 0.9, 50.0, 0.0, 0.0]);
        assert_eq!(&d.section(tag::STATUS).unwrap()[25..], b"/wbc");
        assert_eq!(&d.section(tag::EVENTS).unwrap()[4..], b"watchdog torso /wbc");
        assert!(matches!(decode_state(&full[..full.len() - 1]), Err(FrameError::Section { tag: 8, .. })));
        // Text is bounded, at a character boundary.
        let long = "é".repeat(MAX_TEXT);
        assert_eq!(bounded(&long).len(), MAX_TEXT);
        let mut wrong = b.clone();
        wrong[0] = b'X';
        assert_eq!(decode_state(&wrong), Err(FrameError::NotState));
        // Any bytes: an error or a frame, never a panic.
        let mut x = 7u64;
        for len in 0..200 {
            let bytes: Vec<u8> = (0..len)
                .map(|_| {
                    x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    (x >> 56) as u8
                })
                .collect();
            let _ = decode_state(&bytes);
            let mut framed = b[..8].to_vec();
            framed.extend_from_slice(&bytes);
            let _ = decode_state(&framed);
        }
    }
}
