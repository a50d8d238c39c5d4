//! Text form of Bottles, following YARP 3.5's `BottleImpl::fromString/toString` rules.

use super::{Bottle, Value, Vocab};

/// Why a text line is not a Bottle.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TextError {
    /// Brackets or quotes are not balanced.
    #[error("unbalanced brackets or quotes in {0:?}")]
    Unbalanced(String),
    /// Lists nested too deeply.
    #[error("text lists nested deeper than {0}")]
    TooDeep(usize),
}

const MAX_TEXT_DEPTH: usize = 64;

/// `%.21g` as glibc prints it, plus YARP's `.0` rule.
pub(crate) fn format_float(x: f64) -> String {
    if x.is_nan() {
        return "nan".into();
    }
    if x.is_infinite() {
        return if x > 0.0 { "inf".into() } else { "-inf".into() };
    }
    const P: i32 = 21;
    let sci = format!("{:.*e}", (P - 1) as usize, x);
    // `{:e}` of a finite float always prints `<mantissa>e<exponent>`: neither can fail.
    let epos = sci.find('e').unwrap_or(sci.len());
    let exp: i32 = sci.get(epos + 1..).and_then(|e| e.parse().ok()).unwrap_or(0);
    let mut s = if !(-4..P).contains(&exp) {
        let mut m = sci[..epos].to_string();
        strip_zeros(&mut m);
        let sign = if exp < 0 { '-' } else { '+' };
        format!("{m}e{sign}{:02}", exp.abs())
    } else {
        let mut f = format!("{:.*}", (P - 1 - exp) as usize, x);
        strip_zeros(&mut f);
        f
    };
    if !s.contains('.') && !s.contains('e') {
        s.push_str(".0");
    }
    s
}

fn strip_zeros(s: &mut String) {
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
}

fn quote_if_needed(x: &str, out: &mut String) {
    let mut need = x.is_empty() || x == "true" || x == "false";
    if !need {
        for (i, ch) in x.bytes().enumerate() {
            if !(ch.is_ascii_alphabetic() || ch == b'_') {
                if ch.is_ascii_digit() || ch == b'.' || ch == b'-' {
                    if i == 0 {
                        need = true;
                        break;
                    }
                } else {
                    need = true;
                    break;
                }
            }
        }
    }
    if !need {
        out.push_str(x);
        return;
    }
    out.push('"');
    for ch in x.chars() {
        match ch {
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\0' => out.push_str("\\0"),
            '\\' => out.push_str("\\\\"),
            '"' => out.push_str("\\\""),
            c => out.push(c),
        }
    }
    out.push('"');
}

pub(crate) fn write_value(v: &Value, out: &mut String) {
    use std::fmt::Write;
    match v {
        Value::Int8(x) => {
            let _ = write!(out, "{x}");
        }
        Value::Int16(x) => {
            let _ = write!(out, "{x}");
        }
        Value::Int32(x) => {
            let _ = write!(out, "{x}");
        }
        Value::Int64(x) => {
            let _ = write!(out, "{x}");
        }
        Value::Float32(x) => out.push_str(&format_float(*x as f64)),
        Value::Float64(x) => out.push_str(&format_float(*x)),
        Value::Vocab(v) => {
            if *v == Vocab::FALSE {
                out.push_str("false");
            } else if *v == Vocab::TRUE {
                out.push_str("true");
            } else {
                out.push('[');
                out.push_str(&v.as_string());
                out.push(']');
            }
        }
        Value::String(s) => quote_if_needed(s, out),
        Value::Blob(b) => {
            out.push('{');
            for (i, x) in b.iter().enumerate() {
                if i > 0 {
                    out.push(' ');
                }
                let _ = write!(out, "{x}");
            }
            out.push('}');
        }
        Value::List(b) => {
            out.push('(');
            write_items(b, out);
            out.push(')');
        }
        Value::Dict(d) => {
            out.push('(');
            for (i, (k, v)) in d.iter().enumerate() {
                if i > 0 {
                    out.push(' ');
                }
                out.push('(');
                quote_if_needed(k, out);
                out.push(' ');
                write_value(v, out);
                out.push(')');
            }
            out.push(')');
        }
    }
}

pub(crate) fn write_items(b: &Bottle, out: &mut String) {
    for (i, v) in b.iter().enumerate() {
        if i > 0 {
            out.push(' ');
        }
        write_value(v, out);
    }
}

/// The bracket and quote state of a text Bottle read so far: YARP's `isComplete` as a left
/// fold, so that text arriving in pieces is scanned once.
#[derive(Clone, Copy, Debug, Default)]
pub struct TextBalance {
    quoted: bool,
    back: bool,
    nested: i64,
    alt: i64,
}

impl TextBalance {
    /// Takes in more text.
    pub fn feed(&mut self, txt: &str) {
        for ch in txt.chars() {
            if self.back {
                self.back = false;
                continue;
            }
            match ch {
                '"' => self.quoted = !self.quoted,
                '\\' => self.back = true,
                '(' if !self.quoted => self.nested += 1,
                ')' if !self.quoted => self.nested -= 1,
                '{' if !self.quoted => self.alt += 1,
                '}' if !self.quoted => self.alt -= 1,
                _ => {}
            }
        }
    }

    /// Balanced brackets and closed quotes.
    pub fn is_complete(&self) -> bool {
        self.nested == 0 && self.alt == 0 && !self.quoted
    }
}

/// Balanced brackets and quotes (YARP's `isComplete`).
pub(crate) fn is_complete(txt: &str) -> bool {
    let mut b = TextBalance::default();
    b.feed(txt);
    b.is_complete()
}

pub(crate) fn parse(s: &str) -> Result<Bottle, TextError> {
    if !is_complete(s) {
        return Err(TextError::Unbalanced(s.chars().take(80).collect()));
    }
    parse_depth(s, 0)
}

fn parse_depth(line: &str, depth: usize) -> Result<Bottle, TextError> {
    if depth > MAX_TEXT_DEPTH {
        return Err(TextError::TooDeep(MAX_TEXT_DEPTH));
    }
    let mut out = Bottle::new();
    let mut arg = String::new();
    let (mut quoted, mut back, mut begun, mut nested, mut alt) = (false, false, false, 0i32, 0i32);
    for ch in line.chars().chain(std::iter::once(' ')) {
        if back {
            arg.push(ch);
            back = false;
            continue;
        }
        if !begun && !matches!(ch, ' ' | '\t' | '\n' | '\r') {
            begun = true;
        }
        if !begun {
            continue;
        }
        if ch == '"' {
            quoted = !quoted;
        }
        if !quoted {
            match ch {
                '(' => nested += 1,
                ')' => nested -= 1,
                '{' => alt += 1,
                '}' => alt -= 1,
                _ => {}
            }
        }
        if ch == '\\' {
            back = true;
            arg.push(ch);
        } else if !quoted && matches!(ch, ',' | ' ' | '\t' | '\n' | '\r') && nested == 0 && alt == 0 {
            if !arg.is_empty() {
                if arg == "null" {
                    out.push(Value::Vocab(Vocab::new("null")));
                } else {
                    out.push(smart_value(&arg, depth)?);
                }
            }
            arg.clear();
            begun = false;
        } else {
            arg.push(ch);
        }
    }
    Ok(out)
}

/// Classifies one token as YARP's `smartAdd` does.
fn smart_value(s: &str, depth: usize) -> Result<Value, TextError> {
    let b = s.as_bytes();
    let Some(&ch) = b.first() else {
        return Ok(Value::String(String::new()));
    };
    let mut number_like = true;
    let mut preamble = true;
    let mut hex_active = false;
    let mut hex_start = 0usize;
    let mut periods = 0;
    let mut signs = 0;
    let mut has_period_or_e = false;
    if s == "inf" || s == "-inf" || s == "nan" {
        has_period_or_e = true;
    } else {
        for (i, &c) in b.iter().enumerate() {
            if c == b'.' {
                has_period_or_e = true;
                periods += 1;
                if periods > 1 {
                    number_like = false;
                }
            }
            if !hex_active && (c == b'e' || c == b'E') {
                has_period_or_e = true;
            }
            if preamble && (c == b'x' || c == b'X') {
                hex_active = true;
                hex_start = i;
                continue;
            }
            if preamble && (c == b'0' || c == b'+' || c == b'-') {
                if c == b'+' || c == b'-' {
                    signs += 1;
                    if signs > 1 {
                        number_like = false;
                    }
                }
                continue;
            }
            preamble = false;
            let ok = c.is_ascii_digit()
                || matches!(c, b'.' | b'e' | b'E' | b'+' | b'-')
                || (hex_active && c.is_ascii_hexdigit());
            if !ok {
                number_like = false;
                break;
            }
        }
        if hex_active && s.len() as isize - (hex_start as isize + 1) > 8 {
            number_like = false;
        }
    }
    let starts_numeric = ch.is_ascii_digit() || matches!(ch, b'+' | b'-' | b'.' | b'i' | b'n');
    if number_like && starts_numeric && (ch != b'.' || s.len() > 1) {
        if !has_period_or_e {
            let x = strtoll(s);
            return Ok(match i32::try_from(x) {
                Ok(v) => Value::Int32(v),
                Err(_) => Value::Int64(x),
            });
        }
        return Ok(Value::Float64(strtod(s)));
    }
    match ch {
        b'(' => Ok(Value::List(parse_depth(between_ends(s), depth + 1)?)),
        // Bytes, as YARP's `substr(1, len - 2)`: `[é` is the vocab of é's first byte.
        b'[' => Ok(Value::Vocab(Vocab::from_bytes(b.get(1..b.len().saturating_sub(1)).unwrap_or(&[])))),
        b'{' => {
            let inner = parse_depth(between_ends(s), depth + 1)?;
            Ok(Value::Blob(inner.iter().map(|v| v.as_i64().unwrap_or(0) as u8).collect()))
        }
        _ => {
            let quoted = ch == b'"';
            let text = unquote(s);
            if !quoted && text == "true" {
                Ok(Value::Vocab(Vocab::TRUE))
            } else if !quoted && text == "false" {
                Ok(Value::Vocab(Vocab::FALSE))
            } else {
                Ok(Value::String(text))
            }
        }
    }
}

/// YARP's `StoreString::fromStringNested`: drops surrounding quotes and resolves escapes.
fn unquote(src: &str) -> String {
    let chars: Vec<char> = src.chars().collect();
    let len = chars.len();
    let skip = chars.first() == Some(&'"');
    let mut x = String::with_capacity(len);
    let mut back = false;
    for (i, &ch) in chars.iter().enumerate() {
        if skip && (i == 0 || i == len - 1) {
            continue;
        }
        if ch == '\\' {
            if !back {
                back = true;
            } else {
                x.push('\\');
                back = false;
            }
        } else {
            if back {
                x.push(match ch {
                    'n' => '\n',
                    'r' => '\r',
                    '0' => '\0',
                    c => c,
                });
            } else {
                x.push(ch);
            }
            back = false;
        }
    }
    x
}

/// C `strtoll(s, nullptr, 0)`: optional sign, `0x` hex, leading-`0` octal, stops at the first
/// invalid digit, saturates on overflow.
fn strtoll(s: &str) -> i64 {
    let b = s.trim_start().as_bytes();
    let mut i = 0;
    let neg = match b.first() {
        Some(b'-') => {
            i += 1;
            true
        }
        Some(b'+') => {
            i += 1;
            false
        }
        _ => false,
    };
    let mut base = 10u32;
    if b.len() > i + 1 && b[i] == b'0' && (b[i + 1] == b'x' || b[i + 1] == b'X') {
        if b.len() > i + 2 && (b[i + 2] as char).is_ascii_hexdigit() {
            base = 16;
            i += 2;
        }
    } else if b.get(i) == Some(&b'0') {
        base = 8;
    }
    let mut acc: i128 = 0;
    let mut overflow = false;
    while let Some(&c) = b.get(i) {
        let Some(d) = (c as char).to_digit(base) else {
            break;
        };
        // Past i64's range the value is decided (it saturates): stop accumulating, or a long
        // run of digits overflows even an i128 (found by the fuzzer).
        if !overflow {
            acc = acc * base as i128 + d as i128;
            overflow = acc > i64::MAX as i128 + 1;
        }
        i += 1;
    }
    if overflow {
        return if neg { i64::MIN } else { i64::MAX };
    }
    let v = if neg { -acc } else { acc };
    v.clamp(i64::MIN as i128, i64::MAX as i128) as i64
}

/// `s` without its first character (an ASCII bracket, so byte 1 is a character boundary)
/// and its last character, as YARP's `substr(1, len - 2)`; empty when nothing is between.
/// Works on characters, not bytes: a token such as `[é` must not be cut inside `é`.
fn between_ends(s: &str) -> &str {
    let body = s.get(1..).unwrap_or("");
    match body.char_indices().next_back() {
        Some((last, _)) => &body[..last],
        None => "",
    }
}

/// C `strtod` on a token: the longest prefix that C's grammar accepts (so `1.5e` reads as
/// 1.5 and `0x1.8` as 1.5), found in one pass and parsed once: linear in the token.
fn strtod(s: &str) -> f64 {
    match s {
        "inf" => return f64::INFINITY,
        "-inf" => return f64::NEG_INFINITY,
        "nan" => return f64::NAN,
        _ => {}
    }
    let b = s.as_bytes();
    let mut i = 0;
    let neg = match b.first() {
        Some(b'-') => {
            i = 1;
            true
        }
        Some(b'+') => {
            i = 1;
            false
        }
        _ => false,
    };
    let digits = |from: usize, ok: fn(&u8) -> bool| from + b[from..].iter().take_while(|c| ok(c)).count();
    // Hexadecimal: 0x, hex digits with an optional point (the token grammar admits no `p`
    // exponent, so none is looked for).
    if b.len() > i + 1 && b[i] == b'0' && (b[i + 1] | 0x20) == b'x' {
        let int_end = digits(i + 2, u8::is_ascii_hexdigit);
        let (frac_start, frac_end) = if b.get(int_end) == Some(&b'.') {
            (int_end + 1, digits(int_end + 1, u8::is_ascii_hexdigit))
        } else {
            (int_end, int_end)
        };
        if int_end > i + 2 || frac_end > frac_start {
            let hex = |c: u8| (c as char).to_digit(16).unwrap_or(0) as f64;
            let mut x = b[i + 2..int_end].iter().fold(0.0, |acc, &c| acc * 16.0 + hex(c));
            let mut scale = 1.0 / 16.0;
            for &c in &b[frac_start..frac_end] {
                x += hex(c) * scale;
                scale /= 16.0;
            }
            return if neg { -x } else { x };
        }
        // "0x" with no hex digit after it: C reads the 0 alone.
        return if neg { -0.0 } else { 0.0 };
    }
    let int_end = digits(i, u8::is_ascii_digit);
    let mut end = int_end;
    let mut mantissa_digits = int_end - i;
    if b.get(end) == Some(&b'.') {
        let frac_end = digits(end + 1, u8::is_ascii_digit);
        mantissa_digits += frac_end - (end + 1);
        end = frac_end;
    }
    if mantissa_digits == 0 {
        return 0.0;
    }
    if matches!(b.get(end), Some(b'e' | b'E')) {
        let mut j = end + 1;
        if matches!(b.get(j), Some(b'+' | b'-')) {
            j += 1;
        }
        let exp_end = digits(j, u8::is_ascii_digit);
        if exp_end > j {
            end = exp_end;
        }
    }
    // The prefix is ASCII and matches Rust's float grammar, which is C's decimal one.
    s[..end].parse::<f64>().unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_print_like_glibc_percent_21g() {
        // Expected strings from C printf("%.21g") plus YARP's ".0" rule.
        assert_eq!(format_float(2.5), "2.5");
        assert_eq!(format_float(0.0), "0.0");
        assert_eq!(format_float(-0.0), "-0.0");
        assert_eq!(format_float(1.0), "1.0");
        assert_eq!(format_float(100000.0), "100000.0");
        assert_eq!(format_float(1797243886.1325788), "1797243886.13257884979");
        assert_eq!(format_float(0.1), "0.100000000000000005551");
        assert_eq!(format_float(1e21), "1e+21");
        assert_eq!(format_float(1e-5), "1.0000000000000000818e-05");
        assert_eq!(format_float(0.0001), "0.000100000000000000004792");
        assert_eq!(format_float(f32::MAX as f64), "3.40282346638528859812e+38");
        assert_eq!(format_float(1.2345678901234569e23), "1.23456789012345685803e+23");
        assert_eq!(format_float(1e20), "100000000000000000000.0");
        assert_eq!(format_float(-1.5e-300), "-1.50000000000000012048e-300");
        assert_eq!(format_float(5e-324), "4.94065645841246544177e-324");
        assert_eq!(format_float(f64::INFINITY), "inf");
        assert_eq!(format_float(f64::NEG_INFINITY), "-inf");
        assert_eq!(format_float(f64::NAN), "nan");
    }

    #[test]
    fn integers_follow_strtoll_base_zero() {
        assert_eq!(strtoll("42"), 42);
        assert_eq!(strtoll("-0x10"), -16);
        assert_eq!(strtoll("010"), 8);
        assert_eq!(strtoll("99999999999999999999"), i64::MAX);
        assert_eq!(strtoll(&"9".repeat(200)), i64::MAX);
        assert_eq!(strtoll(&format!("-{}", "7".repeat(200))), i64::MIN);
        assert_eq!(strtoll(&format!("0x{}", "f".repeat(100))), i64::MAX);
    }

    #[test]
    fn floats_follow_strtod_longest_prefix() {
        assert_eq!(strtod("1.5e"), 1.5);
        assert_eq!(strtod("1.5e+"), 1.5);
        assert_eq!(strtod("-2.5e-3x"), -2.5e-3);
        assert_eq!(strtod("1.2.3"), 1.2);
        assert_eq!(strtod(".5"), 0.5);
        assert_eq!(strtod("5."), 5.0);
        assert_eq!(strtod("."), 0.0);
        assert_eq!(strtod("+-1"), 0.0);
        assert_eq!(strtod("0x1.8"), 1.5);
        assert_eq!(strtod("-0x.4"), -0.25);
        assert_eq!(strtod("0x.e"), 0.875);
        assert_eq!(strtod("0x"), 0.0);
        assert_eq!(strtod("1e400"), f64::INFINITY);
    }

    #[test]
    fn list_and_vocab_ends_are_cut_on_character_boundaries() {
        assert_eq!(between_ends("[é"), "");
        assert_eq!(between_ends("[aé"), "a");
        assert_eq!(between_ends("(é)"), "é");
        assert_eq!(between_ends("("), "");
        // Tokens that end in a multi-byte character after a bracket used to panic.
        for t in ["[é", "(a)é", "{1}é", "query [é", "[\u{10FFFF}"] {
            let _ = parse(t);
        }
        assert_eq!(parse("query [é").unwrap().get(1), Some(&Value::Vocab(Vocab(0xc3))));
        assert_eq!(parse("[ok]").unwrap().get(0), Some(&Value::Vocab(Vocab::new("ok"))));
        assert_eq!(parse("[").unwrap().get(0), Some(&Value::Vocab(Vocab(0))));
    }
}
