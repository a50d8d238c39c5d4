//! The frames `wbc view` sends its pages, little-endian:
//!
//! | bytes | field |
//! |---|---|
//! | 4 | magic `WBV1` |
//! | 1 | kind: 1 = robot state |
//! | 1 | flags: bit 0 = the robot is lost (a board's state is stale or missing); bit 1 = the base pose is valid |
//! | 2 | joint count `n` (u16) |
//! | 8 | robot time (f64, s; NaN when no state carries one) |
//! | 8 | wall-clock send time (f64, ms since the Unix epoch: the page's latency) |
//! | 28 | base pose (7 f32): position (m), then the orientation's quaternion x, y, z, w; world frame |
//! | 4 n | joint positions (f32, rad or m), in the order the hello listed them |
//!
//! f32 positions are exact to 0.1 µrad over ±π, far below what a drawing shows; the
//! page decodes in `web/view.js` and checks the length against `n`.

/// The 4 bytes every frame starts with.
pub const MAGIC: [u8; 4] = *b"WBV1";
/// Kind: the robot's state.
pub const KIND_STATE: u8 = 1;
/// Bytes before the joints.
pub const HEADER: usize = 52;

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
    let n = f.joints.len().min(u16::MAX as usize);
    let mut b = Vec::with_capacity(HEADER + 4 * n);
    b.extend_from_slice(&MAGIC);
    b.push(KIND_STATE);
    b.push(f.lost as u8 | (f.base.is_some() as u8) << 1);
    b.extend_from_slice(&(n as u16).to_le_bytes());
    b.extend_from_slice(&f.time.to_le_bytes());
    b.extend_from_slice(&f.sent_ms.to_le_bytes());
    for x in f.base.unwrap_or([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]) {
        b.extend_from_slice(&(x as f32).to_le_bytes());
    }
    for &q in &f.joints[..n] {
        b.extend_from_slice(&(q as f32).to_le_bytes());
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
    if b.len() != HEADER + 4 * n {
        return Err(FrameError::Length { n, got: b.len() });
    }
    let f64_at = |i: usize| f64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
    let f32s =
        |r: &[u8]| r.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect::<Vec<f32>>();
    let base: [f32; 7] = f32s(&b[24..HEADER]).try_into().expect("7 floats");
    Ok(DecodedState {
        lost: b[5] & 1 != 0,
        time: f64_at(8),
        sent_ms: f64_at(16),
        base: (b[5] & 2 != 0).then_some(base),
        joints: f32s(&b[HEADER..]),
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
