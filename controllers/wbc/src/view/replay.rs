//! `wbc view --replay FILE`: a stored run's CSV log ([`crate::report::write_csv`]) played in
//! the page. Each row's configuration (the base pose and the joints, the columns of
//! [`crate::report::BASE_POSE_COLUMNS`] and `q_<joint>`) poses the robot; the feet's measured
//! normal forces and CoPs, the CoM and the support polygon are drawn as live (the forces
//! along the contact normals: the log keeps no tangential force), and the CoM, its reference
//! and the errors are plotted. Rows are taken at most [`super::frame::MAX_RATE_HZ`] times a second of
//! robot time (and the last row always), encoded as live frames once, and the page fetches
//! them all (`/replay.bin`) and plays them with its own controls.

use std::path::Path;

use super::frame::{self, Extras, StateFrame};
use super::overlay::{LoggedFoot, OverlayModel, FEET};
use crate::report::BASE_POSE_COLUMNS;

/// The largest log a replay reads (bytes).
pub const MAX_FILE: u64 = 1 << 30;

/// Why a file is not a replayable log.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// It cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Larger than [`MAX_FILE`].
    #[error("{0} bytes, more than the {MAX_FILE} a replay reads")]
    TooLarge(u64),
    /// No header line.
    #[error("no header line: not a run's CSV log")]
    NoHeader,
    /// A column the replay needs is missing.
    #[error(
        "no column {0}: the log of a run that recorded no configuration (a baseline, or an older wbc); run it again"
    )]
    MissingColumn(String),
    /// A row that does not parse.
    #[error("line {line}: {why}")]
    Row {
        /// Its line number (from 1).
        line: usize,
        /// What is wrong.
        why: String,
    },
    /// No rows.
    #[error("the log has no rows")]
    Empty,
}

/// A run ready to replay.
#[derive(Clone, Debug)]
pub struct ReplayRun {
    /// The run's name (the log's first comment line).
    pub name: String,
    /// The joints, in the frames' order.
    pub joints: Vec<String>,
    /// The frames, each prefixed by its length (u32, little-endian): `/replay.bin`.
    pub bytes: Vec<u8>,
    /// Frames.
    pub frames: usize,
    /// Rows read.
    pub rows: usize,
    /// Robot time from the first frame to the last (s).
    pub duration: f64,
}

struct Columns {
    t: usize,
    base: [usize; 7],
    q: Vec<usize>,
    com: Option<[usize; 3]>,
    com_ref: Option<[usize; 3]>,
    errors: Option<[usize; 2]>,
    /// Per foot of [`FEET`]: fz, cop x, cop y (measured).
    feet: Vec<Option<[usize; 3]>>,
}

impl Columns {
    fn find(header: &[&str]) -> Result<(Columns, Vec<String>), ReplayError> {
        let at = |name: &str| header.iter().position(|h| *h == name);
        let need = |name: &str| at(name).ok_or_else(|| ReplayError::MissingColumn(name.into()));
        let all = |names: [String; 3]| Some([at(&names[0])?, at(&names[1])?, at(&names[2])?]);
        let mut base = [0; 7];
        for (b, c) in base.iter_mut().zip(BASE_POSE_COLUMNS) {
            *b = need(c)?;
        }
        let (mut q, mut joints) = (Vec::new(), Vec::new());
        for (k, h) in header.iter().enumerate() {
            if let Some(j) = h.strip_prefix("q_") {
                q.push(k);
                joints.push(j.to_string());
            }
        }
        if q.is_empty() {
            return Err(ReplayError::MissingColumn("q_<joint>".into()));
        }
        let xyz = |p: &str| [format!("{p}_x"), format!("{p}_y"), format!("{p}_z")];
        let feet = FEET
            .iter()
            .map(|(sole, _)| {
                all([format!("{sole}_fz_measured"), format!("{sole}_cop_x_measured"), format!("{sole}_cop_y_measured")])
            })
            .collect();
        let errors = at("momentum_error").zip(at("posture_error")).map(|(a, b)| [a, b]);
        Ok((
            Columns { t: need("t")?, base, q, com: all(xyz("com")), com_ref: all(xyz("com_ref")), errors, feet },
            joints,
        ))
    }
}

/// Reads a run's CSV log and encodes its frames, the overlays computed with `overlay_of`'s
/// model for the log's joints (`None`: no overlays).
pub fn load(path: &Path, overlay_of: impl FnOnce(&[String]) -> Option<OverlayModel>) -> Result<ReplayRun, ReplayError> {
    let io = |source| ReplayError::Io { path: path.display().to_string(), source };
    let len = std::fs::metadata(path).map_err(io)?.len();
    if len > MAX_FILE {
        return Err(ReplayError::TooLarge(len));
    }
    let text = std::fs::read_to_string(path).map_err(io)?;
    parse(&text, overlay_of)
}

/// [`load`] of a log's text.
pub fn parse(text: &str, overlay_of: impl FnOnce(&[String]) -> Option<OverlayModel>) -> Result<ReplayRun, ReplayError> {
    let mut lines = text.lines().enumerate();
    let mut name = String::new();
    let header = loop {
        let Some((_, l)) = lines.next() else { return Err(ReplayError::NoHeader) };
        match l.strip_prefix('#') {
            Some(c) if name.is_empty() => name = c.trim().to_string(),
            Some(_) => {}
            None => break l,
        }
    };
    let header: Vec<&str> = header.split(',').map(str::trim).collect();
    let (cols, joints) = Columns::find(&header)?;
    let mut overlay = overlay_of(&joints);
    let period = 1.0 / super::frame::MAX_RATE_HZ;
    let (mut bytes, mut frames, mut rows) = (Vec::new(), 0usize, 0usize);
    let (mut first, mut last_t, mut last_kept) = (f64::NAN, f64::NEG_INFINITY, f64::NEG_INFINITY);
    let mut q = vec![0.0; joints.len()];
    let mut fields: Vec<f64> = Vec::with_capacity(header.len());
    let mut rows_iter = lines.filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#')).peekable();
    while let Some((k, l)) = rows_iter.next() {
        let line = k + 1;
        fields.clear();
        for (c, v) in l.split(',').enumerate() {
            let v = v.trim();
            let x = if v.is_empty() {
                f64::NAN
            } else {
                v.parse::<f64>().map_err(|_| ReplayError::Row {
                    line,
                    why: format!("{}: {v:?} is not a number", header.get(c).unwrap_or(&"?")),
                })?
            };
            fields.push(x);
        }
        if fields.len() != header.len() {
            return Err(ReplayError::Row {
                line,
                why: format!("{} fields, the header has {}", fields.len(), header.len()),
            });
        }
        rows += 1;
        let t = fields[cols.t];
        if !t.is_finite() || t < last_t {
            return Err(ReplayError::Row { line, why: format!("t = {t}: times must be finite and never decrease") });
        }
        last_t = t;
        let is_last = rows_iter.peek().is_none();
        if t < last_kept + period - 1e-9 && !is_last {
            continue;
        }
        last_kept = t;
        if first.is_nan() {
            first = t;
        }
        let base: [f64; 7] = cols.base.map(|c| fields[c]);
        if !base.iter().all(|x| x.is_finite()) {
            return Err(ReplayError::Row { line, why: "the base pose is not finite".into() });
        }
        for (x, &c) in q.iter_mut().zip(&cols.q) {
            *x = fields[c];
        }
        let feet: Vec<Option<LoggedFoot>> = cols
            .feet
            .iter()
            .map(|f| {
                f.map(|[fz, x, y]| {
                    let cop = (fields[x].is_finite() && fields[y].is_finite()).then_some((fields[x], fields[y]));
                    (fields[fz], cop)
                })
            })
            .collect();
        let overlays = overlay.as_mut().map(|o| o.update_logged(&q, &base, &feet).clone());
        let telemetry = match (cols.com_ref, cols.com, cols.errors) {
            (Some(r), Some(c), Some(e)) => Some([
                fields[r[0]],
                fields[r[1]],
                fields[r[2]],
                fields[c[0]],
                fields[c[1]],
                fields[c[2]],
                fields[e[0]],
                fields[e[1]],
            ]),
            _ => None,
        };
        let extras = Extras { overlays: overlays.as_ref(), telemetry: telemetry.as_ref(), ..Default::default() };
        let f = frame::encode_state_with(
            &StateFrame { lost: false, time: t, sent_ms: 0.0, base: Some(base), joints: &q },
            &extras,
        );
        bytes.extend_from_slice(&(f.len() as u32).to_le_bytes());
        bytes.extend_from_slice(&f);
        frames += 1;
    }
    if frames == 0 {
        return Err(ReplayError::Empty);
    }
    Ok(ReplayRun { name, joints, bytes, frames, rows, duration: last_kept - first })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log(rows: &[&str]) -> String {
        let mut s = String::from("# a run\n# {}\nt,com_x,com_y,com_z,momentum_error,posture_error");
        for c in BASE_POSE_COLUMNS {
            s += &format!(",{c}");
        }
        s += ",q_a,q_b\n";
        for r in rows {
            s += r;
            s += "\n";
        }
        s
    }

    #[test]
    fn rows_are_decimated_to_the_frame_rate_and_bad_ones_are_named() {
        // 1 kHz for 0.1 s: a frame every 1/60 s of robot time, and the last row.
        let rows: Vec<String> = (0..=100)
            .map(|k| format!("{},0,0,0.5,0,0,0,0,0.6,0,0,0,1,{},0", k as f64 * 1e-3, k as f64 * 1e-3))
            .collect();
        let refs: Vec<&str> = rows.iter().map(String::as_str).collect();
        let r = parse(&log(&refs), |_| None).unwrap();
        assert_eq!((r.name.as_str(), r.rows, r.joints.clone()), ("a run", 101, vec!["a".to_string(), "b".to_string()]));
        // Each kept row is the first 1/60 s after the last kept: 0, 17, 34, 51, 68, 85 ms, and
        // the last row's 100 ms.
        assert_eq!(r.frames, 7);
        assert!((r.duration - 0.1).abs() < 1e-12);
        // The frames decode, in order, the last at the last row's time.
        let mut at = 0;
        let mut times = Vec::new();
        while at < r.bytes.len() {
            let n = u32::from_le_bytes(r.bytes[at..at + 4].try_into().unwrap()) as usize;
            let d = frame::decode_state(&r.bytes[at + 4..at + 4 + n]).unwrap();
            assert_eq!(d.base.unwrap()[2], 0.6);
            times.push(d.time);
            at += 4 + n;
        }
        let want = [0.0, 0.017, 0.034, 0.051, 0.068, 0.085, 0.1];
        assert!(times.len() == 7 && times.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12), "{times:?}");
        assert_eq!(*times.last().unwrap(), 0.1);

        let bad = |rows: &[&str]| parse(&log(rows), |_| None).unwrap_err().to_string();
        assert!(bad(&["0,0,0,0.5,0,0,0,0,0.6,0,0,0,1,x,0"]).contains("line 4: q_a: \"x\" is not a number"));
        assert!(bad(&["0,0,0,0.5,0,0,0,0,0.6,0,0,0,1,0"]).contains("14 fields, the header has 15"));
        assert!(bad(&["0.1,0,0,0.5,0,0,0,0,0.6,0,0,0,1,0,0", "0.05,0,0,0.5,0,0,0,0,0.6,0,0,0,1,0,0"])
            .contains("never decrease"));
        assert!(bad(&["0,0,0,0.5,0,0,,0,0.6,0,0,0,1,0,0"]).contains("base pose"));
        assert!(bad(&[]).contains("no rows"));
        let old = "# old\nt,com_x\n0,0\n";
        assert!(parse(old, |_| None).unwrap_err().to_string().contains("no column base_px"));
        assert!(matches!(parse("# only comments\n", |_| None), Err(ReplayError::NoHeader)));
    }
}
