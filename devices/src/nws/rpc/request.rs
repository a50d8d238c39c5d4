//! What the control board's RPC handlers share: a request's items read leniently, the
//! replies' shapes, and the one path every reference takes (finite, saturated, noted for the
//! safety layer).

use yarp_lite::{Bottle, Value, Vocab};

use crate::device::Device;
use crate::error::{DeviceError, Result};
use crate::interfaces::check_finite;
use crate::nws::limits::apply_values;
use crate::nws::part::Part;
use crate::proto::controlboard::CommandKind;

/// What a request did that the server's safety layer acts on.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RpcEffects {
    /// The part axes given a reference, with its kind.
    pub references: Vec<(usize, CommandKind)>,
    /// The part axes whose control mode was set.
    pub modes_set: Vec<usize>,
    /// References saturated to a limit.
    pub saturated: u64,
}

/// A request's items, read leniently as YARP's `asInt32`/`asFloat64` do, but with errors.
pub(super) struct Req<'a>(pub(super) &'a Bottle);

impl<'a> Req<'a> {
    pub(super) fn vocab(&self, i: usize) -> Vocab {
        vocab_of(self.0.get(i))
    }
    pub(super) fn int(&self, i: usize) -> Result<i64> {
        self.0.get(i).and_then(Value::as_i64).ok_or_else(|| bad(format!("item {i} must be an integer")))
    }
    pub(super) fn float(&self, i: usize) -> Result<f64> {
        self.0.get(i).and_then(Value::as_f64).ok_or_else(|| bad(format!("item {i} must be a number")))
    }
    pub(super) fn list(&self, i: usize) -> Result<&'a Bottle> {
        self.0.get(i).and_then(Value::as_list).ok_or_else(|| bad(format!("item {i} must be a list")))
    }
    pub(super) fn axis(&self, part: &Part, i: usize) -> Result<usize> {
        part.axis_from_wire(self.int(i)?)
    }
}

/// An item read as a vocab as YARP's `asVocab32` reads it: a vocab, or a string's first four
/// characters (a bare word typed at `yarp rpc`); anything else is no vocab (0).
pub fn vocab_of(x: Option<&Value>) -> Vocab {
    match x {
        Some(Value::Vocab(v)) => *v,
        Some(Value::String(s)) => Vocab::new(s),
        _ => Vocab::default(),
    }
}

pub(super) fn bad(reason: String) -> DeviceError {
    DeviceError::InvalidValue { what: "request", reason }
}

pub(super) fn floats(b: &Bottle, n: usize, what: &str) -> Result<Vec<f64>> {
    if b.len() != n {
        return Err(bad(format!("{what} has {} entries, the part has {n} axes", b.len())));
    }
    b.iter().map(|x| x.as_f64().ok_or_else(|| bad(format!("{what} must hold numbers")))).collect()
}

pub(super) fn group(part: &Part, req: &Req, count_at: usize) -> Result<Vec<usize>> {
    let n = req.int(count_at)?;
    let js = req.list(count_at + 1)?;
    if n < 0 || js.len() != n as usize {
        return Err(bad(format!("the group says {n} joints and lists {}", js.len())));
    }
    js.iter()
        .map(|x| x.as_i64().ok_or_else(|| bad("joints must be integers".into())).and_then(|j| part.axis_from_wire(j)))
        .collect()
}

pub(super) fn float_list(xs: impl IntoIterator<Item = f64>) -> Value {
    Value::List(xs.into_iter().map(Value::Float64).collect())
}

pub(super) fn vocab_list(xs: impl IntoIterator<Item = Vocab>) -> Value {
    Value::List(xs.into_iter().map(Value::Vocab).collect())
}

pub(super) fn need<'a, T: ?Sized>(x: Option<&'a mut T>, what: &'static str) -> Result<&'a mut T> {
    x.ok_or(DeviceError::NotImplemented(what))
}

/// What a handler produces: the values of a getter's reply, or a setter's success.
pub(super) enum Answer {
    /// `[is] <echo> values... [tsta] c t [ok]`.
    Get(Vec<Value>),
    /// `values... [tsta] c t [ok]` (the interaction-mode getters).
    GetBare(Vec<Value>),
    /// `[ok]`.
    Set,
}

/// Applies references (wire units) to part axes `js`, saturated to the limits; notes them.
pub(super) fn reference(
    part: &Part,
    dev: &mut dyn Device,
    fx: &mut RpcEffects,
    kind: CommandKind,
    js: &[usize],
    wire: &[f64],
) -> Result<()> {
    check_finite("reference", wire)?;
    fx.saturated += apply_values(dev, part, kind, js, wire)?;
    fx.references.extend(js.iter().map(|&j| (j, kind)));
    Ok(())
}
