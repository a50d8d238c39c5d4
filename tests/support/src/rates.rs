//! The plain harness of the step benchmarks (`sim-device`'s `device_step`, `wbc`'s
//! `closed_loop_step`): a loop's rate measured in rounds, the median round kept (this VM's
//! speed wanders by ±20 % over seconds, and one long run would average a slow patch into
//! the figure), printed beside a baseline measured in the same run.

use std::time::Instant;

/// The median of `v` (the upper one for an even count); NaN for none.
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Calls per second of `step`: `rounds` rounds of `calls` calls each, the median round.
pub fn calls_per_second(rounds: usize, calls: usize, mut step: impl FnMut()) -> f64 {
    let rates = (0..rounds)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..calls {
                step();
            }
            calls as f64 / t.elapsed().as_secs_f64()
        })
        .collect();
    median(rates)
}

/// One case of a table of rates: the loop's and its baseline's, per second.
#[derive(Clone, Debug, PartialEq)]
pub struct RateRow {
    /// What the case is.
    pub case: String,
    /// The measured loop's steps per second.
    pub rate: f64,
    /// The same run's baseline, steps per second.
    pub baseline: f64,
}

/// Prints `rows` as a markdown table of `what` (e.g. "the device alone") against `baseline`
/// (e.g. "plain rapier step") with the real-time factor at 1 kHz and the ratio, or, with
/// `json`, as one JSON array whose objects' keys start with `key` (e.g. `device`).
pub fn print_rates(what: &str, baseline: &str, key: &str, rows: &[RateRow], json: bool) {
    if json {
        let objects: Vec<String> = rows
            .iter()
            .map(|r| {
                format!(
                    "{{\"case\":{:?},\"{key}_steps_per_s\":{},\"rapier_steps_per_s\":{},\"{key}_real_time_factor\":{}}}",
                    r.case,
                    r.rate,
                    r.baseline,
                    r.rate / 1000.0
                )
            })
            .collect();
        println!("[{}]", objects.join(","));
    } else {
        println!("| case | {what} (steps/s, RTF at 1 kHz) | {baseline} (steps/s) | ratio |");
        println!("|---|---|---|---|");
        for r in rows {
            println!(
                "| {} | {:.0} ({:.2}×) | {:.0} | {:.2} |",
                r.case,
                r.rate,
                r.rate / 1000.0,
                r.baseline,
                r.rate / r.baseline
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_is_the_middle_value_whatever_the_order() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 3.0);
        assert!(median(vec![]).is_nan());
    }

    #[test]
    fn a_slower_step_has_a_lower_rate() {
        let fast = calls_per_second(3, 20, || {});
        let slow = calls_per_second(3, 20, || std::thread::sleep(std::time::Duration::from_millis(1)));
        assert!(slow < 1000.0 && fast > slow, "fast {fast}, slow {slow}");
    }
}
