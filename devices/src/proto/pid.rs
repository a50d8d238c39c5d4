//! YARP's `Pid` on the wire: 10 floats in `RPCMessagesParser`'s order, `kp kd ki max_int
//! max_output offset scale stiction_up stiction_down kff`. Gains and the error limit are per
//! wire unit of error (degrees for a revolute joint's position and velocity loops); the
//! integral, output, offset and stiction are in the loop's output unit (N m here).

use yarp_lite::{Bottle, Value};

use crate::interfaces::Pid;

/// The 10 fields of `p`, for a loop whose error is `s` wire units per SI unit.
pub fn to_wire(p: &Pid, s: f64) -> [f64; 10] {
    [p.kp / s, p.kd / s, p.ki / s, p.max_int, p.max_output, p.offset, p.scale, p.stiction_up, p.stiction_down, p.kff]
}

/// The 10 fields as a Bottle list.
pub fn to_value(p: &Pid, s: f64) -> Value {
    Value::List(to_wire(p, s).into_iter().map(Value::Float64).collect())
}

/// A PID from its 10 fields, for a loop whose error is `s` wire units per SI unit. The wire
/// does not carry the error limit: it is `error_limit` (SI), the loop's current one.
pub fn from_wire(x: &[f64; 10], s: f64, error_limit: f64) -> Pid {
    Pid {
        kp: x[0] * s,
        kd: x[1] * s,
        ki: x[2] * s,
        max_int: x[3],
        max_output: x[4],
        offset: x[5],
        scale: x[6],
        stiction_up: x[7],
        stiction_down: x[8],
        kff: x[9],
        error_limit,
    }
}

/// The 10 fields of a list, or why not.
pub fn fields(b: &Bottle) -> Result<[f64; 10], String> {
    if b.len() != 10 {
        return Err(format!(
            "a PID has 10 fields (kp kd ki max_int max_output offset scale stiction_up stiction_down kff), got {}",
            b.len()
        ));
    }
    let mut x = [0.0; 10];
    for (xi, v) in x.iter_mut().zip(b.iter()) {
        *xi = v.as_f64().ok_or_else(|| format!("a PID's fields are numbers, got {}", v.to_text()))?;
    }
    Ok(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pid_goes_through_the_wire_unchanged_in_yarps_order() {
        let p = Pid {
            kp: 1.0,
            kd: 2.0,
            ki: 3.0,
            max_int: 4.0,
            max_output: 5.0,
            offset: 6.0,
            scale: 7.0,
            stiction_up: 8.0,
            stiction_down: 9.0,
            kff: 10.0,
            error_limit: 0.5,
        };
        let s = 180.0 / std::f64::consts::PI;
        let w = to_wire(&p, s);
        assert_eq!(&w[3..], &[4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]);
        assert!((w[0] - 1.0 / s).abs() < 1e-15 && (w[1] - 2.0 / s).abs() < 1e-15);
        let back = from_wire(&fields(to_value(&p, s).as_list().unwrap()).unwrap(), s, 0.5);
        for (a, b) in to_wire(&back, 1.0).iter().zip(to_wire(&p, 1.0)) {
            assert!((a - b).abs() <= 1e-14 * b.abs(), "{a} {b}");
        }
        assert!(fields(&Bottle::from_text("1 2 3").unwrap()).unwrap_err().contains("10 fields"));
        assert!(fields(&Bottle::from_text("1 2 3 4 5 6 7 8 9 x").unwrap()).unwrap_err().contains("numbers"));
    }
}
