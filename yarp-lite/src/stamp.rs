//! [`Stamp`]: YARP's timestamp of a message, shared by ports and devices.

/// YARP's `Stamp`: a sequence count and a time (seconds) for the data it goes with.
///
/// The count is YARP's `int32`: it goes up by one per sample, wraps from `i32::MAX` to 0
/// ([`Stamp::next`]), and a negative count means "no stamp" ([`Stamp::NONE`],
/// [`Stamp::is_valid`]). On the wire it travels as an envelope, the text `"<count> <time>"`
/// with the time printed as C's `%.15g` ([`Stamp::to_envelope`], [`Stamp::from_envelope`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stamp {
    /// Sequence count; negative when there is no stamp.
    pub count: i32,
    /// Time of the data in seconds (wall or simulated clock).
    pub time: f64,
}

impl Default for Stamp {
    /// No stamp, as YARP's default `Stamp` (count -1, time 0).
    fn default() -> Stamp {
        Stamp::NONE
    }
}

impl Stamp {
    /// No stamp: count -1, time 0 (YARP's default-constructed `Stamp`).
    pub const NONE: Stamp = Stamp { count: -1, time: 0.0 };

    /// A stamp with this count and time.
    pub const fn new(count: i32, time: f64) -> Stamp {
        Stamp { count, time }
    }

    /// True for a real stamp (a count of zero or more), as YARP's `Stamp::isValid`.
    pub const fn is_valid(&self) -> bool {
        self.count >= 0
    }

    /// The stamp of the next sample, at `time`: the count goes up by one and wraps from
    /// `i32::MAX` to 0, as YARP's `Stamp::update`. From no stamp, the next is count 0.
    pub const fn next(self, time: f64) -> Stamp {
        let count = if self.count < 0 || self.count == i32::MAX { 0 } else { self.count + 1 };
        Stamp { count, time }
    }

    /// Parses an envelope's text, `"<count> <time>"`; `None` when it is not a stamp.
    pub fn from_envelope(text: &str) -> Option<Stamp> {
        let mut it = text.split_ascii_whitespace();
        let count = it.next()?.parse().ok()?;
        let time = it.next()?.parse().ok()?;
        it.next().is_none().then_some(Stamp { count, time })
    }

    /// The stamp as an envelope carries it: the time rounded to the 15 significant digits
    /// YARP writes (`%.15g`), the count unchanged. A reader of a local source that applies
    /// this reads the very stamps a reader over the network does. No allocation.
    pub fn as_carried(&self) -> Stamp {
        Stamp::from_envelope(self.to_envelope().as_str()).unwrap_or(*self)
    }

    /// The envelope's text, formatted on the stack (no allocation): the count, a space, and
    /// the time as C's `%.15g`, byte for byte what YARP sends.
    pub fn to_envelope(&self) -> StampText {
        StampText::new(self.count, self.time)
    }
}

/// A stamp's envelope text, `"<count> <time>"`, held on the stack: a stamped write does not
/// allocate. Read it with [`StampText::as_str`].
#[derive(Clone, Copy)]
pub struct StampText {
    buf: [u8; 96],
    len: usize,
}

impl std::fmt::Debug for StampText {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("StampText").field(&self.as_str()).finish()
    }
}

impl std::fmt::Write for StampText {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        let b = s.as_bytes();
        let end = self.len + b.len();
        if end > self.buf.len() {
            return Err(std::fmt::Error);
        }
        self.buf[self.len..end].copy_from_slice(b);
        self.len = end;
        Ok(())
    }
}

impl StampText {
    fn new(count: i32, time: f64) -> StampText {
        use std::fmt::Write;
        let mut t = StampText { buf: [0; 96], len: 0 };
        let _ = write!(t, "{count} ");
        t.push_g15(time);
        t
    }

    /// The text.
    pub fn as_str(&self) -> &str {
        // Only ASCII is ever written.
        std::str::from_utf8(&self.buf[..self.len]).unwrap_or("")
    }

    /// Drops trailing zeros (and a trailing point) of the digits written since `from`.
    fn strip_zeros(&mut self, from: usize) {
        if self.buf[from..self.len].contains(&b'.') {
            while self.len > from && self.buf[self.len - 1] == b'0' {
                self.len -= 1;
            }
            if self.len > from && self.buf[self.len - 1] == b'.' {
                self.len -= 1;
            }
        }
    }

    /// Appends `x` as C's `%.15g`.
    fn push_g15(&mut self, x: f64) {
        use std::fmt::Write;
        if !x.is_finite() {
            let text = if x.is_nan() {
                "nan"
            } else if x > 0.0 {
                "inf"
            } else {
                "-inf"
            };
            let _ = self.write_str(text);
            return;
        }
        let from = self.len;
        let _ = write!(self, "{:.14e}", x);
        let text = &self.buf[from..self.len];
        let epos = text.iter().position(|&c| c == b'e').unwrap_or(text.len());
        let exp: i32 =
            text.get(epos + 1..).and_then(|e| std::str::from_utf8(e).ok()).and_then(|e| e.parse().ok()).unwrap_or(0);
        if !(-4..15).contains(&exp) {
            self.len = from + epos;
            self.strip_zeros(from);
            let _ = write!(self, "e{}{:02}", if exp < 0 { '-' } else { '+' }, exp.abs());
        } else {
            self.len = from;
            let _ = write!(self, "{:.*}", (14 - exp) as usize, x);
            self.strip_zeros(from);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn envelope_times_print_with_15_digits() {
        let g = |x: f64| Stamp::new(7, x).to_envelope().as_str().to_string();
        assert_eq!(g(0.0), "7 0");
        assert_eq!(g(1e20), "7 1e+20");
        assert_eq!(g(-1.25e-7), "7 -1.25e-07");
        assert_eq!(g(1797243886.1325788), "7 1797243886.13258");
        assert_eq!(g(1.5), "7 1.5");
        assert_eq!(Stamp::new(i32::MIN, f64::NAN).to_envelope().as_str(), "-2147483648 nan");
    }

    #[test]
    fn counts_wrap_at_int_max_and_negative_is_no_stamp() {
        assert!(!Stamp::NONE.is_valid());
        assert!(!Stamp::default().is_valid());
        assert_eq!(Stamp::NONE.next(1.0), Stamp::new(0, 1.0));
        assert_eq!(Stamp::new(41, 0.0).next(2.0), Stamp::new(42, 2.0));
        assert_eq!(Stamp::new(i32::MAX, 0.0).next(3.0), Stamp::new(0, 3.0));
    }

    #[test]
    fn envelopes_round_trip_and_junk_is_no_stamp() {
        let s = Stamp::new(12, 1797243886.13258);
        assert_eq!(Stamp::from_envelope(s.to_envelope().as_str()), Some(s));
        assert_eq!(Stamp::from_envelope("-1 0"), Some(Stamp::NONE));
        assert_eq!(Stamp::from_envelope("12"), None);
        assert_eq!(Stamp::from_envelope("x 1.0"), None);
        assert_eq!(Stamp::from_envelope("1 2 3"), None);
        assert_eq!(Stamp::from_envelope("99999999999 1"), None);
    }
}
