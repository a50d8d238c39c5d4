//! The `push-recovery` scenario: the largest chest push each controller survives, found by
//! bisection, the balancer against baselines run beside it (the thesis reports no pushes:
//! these claims are ours).

use anyhow::Result;
use controllers::balancing::BalancingConfig;

use super::balance::{Push, RunController};
use super::runs::{one_foot_config, run_driving, write, Ctx, Outcome, ONE_FOOT_HANDOVER};
use crate::report::Report;

/// What one push did: whether the robot stood with its feet in place, and the run.
struct PushTrial {
    survived: bool,
    outcome: Outcome,
}

/// What a push search found: the largest push survived (0 when even the smallest tried is
/// not) and the smallest not survived (None when the cap is survived), with their runs.
struct PushSearch {
    largest: (f64, Option<Outcome>),
    smallest_failed: (Option<f64>, Option<Outcome>),
}

/// The largest push survived, by bisection: doubling from 20 N to the first push not
/// survived (at most `cap`), then halving the bracket down to `resolution`.
fn largest_push(resolution: f64, cap: f64, mut trial: impl FnMut(f64) -> Result<PushTrial>) -> Result<PushSearch> {
    let first = trial(resolution)?;
    if !first.survived {
        return Ok(PushSearch { largest: (0.0, None), smallest_failed: (Some(resolution), Some(first.outcome)) });
    }
    let (mut lo, mut lo_run) = (resolution, Some(first.outcome));
    let (mut hi, mut hi_run) = (None::<f64>, None);
    let mut f = 20.0f64.max(2.0 * resolution);
    while hi.is_none() && lo < cap {
        let t = trial(f.min(cap))?;
        if t.survived {
            (lo, lo_run) = (f.min(cap), Some(t.outcome));
            f *= 2.0;
        } else {
            (hi, hi_run) = (Some(f.min(cap)), Some(t.outcome));
        }
    }
    while let Some(h) = hi {
        if h - lo <= resolution {
            break;
        }
        let mid = ((lo + h) / 2.0 / resolution).round() * resolution;
        let mid = if mid <= lo || mid >= h { (lo + h) / 2.0 } else { mid };
        let t = trial(mid)?;
        if t.survived {
            (lo, lo_run) = (mid, Some(t.outcome));
        } else {
            (hi, hi_run) = (Some(mid), Some(t.outcome));
        }
    }
    Ok(PushSearch { largest: (lo, lo_run), smallest_failed: (hi, hi_run) })
}

/// Pushes of 0.1 s at the chest, forward and sideways, on two feet and on the left foot: the
/// largest survived (upright, the feet in contact unmoved by 5 mm) by the balancer and, in
/// the same run, by the baselines: on two feet gravity compensation alone (6.11) and the
/// balancer with the plain gains (6.6), on one foot the plain gains, taking over from the
/// balancer once it has the robot on the foot. The claim is the ratio to each baseline.
/// `ctx.quick`: two feet, forward, to 20 N.
pub fn push_recovery(r: &mut Report, ctx: &Ctx, cfg: &BalancingConfig) -> Result<()> {
    use controllers::gravity_comp::GravityCompConfig;
    let out = ctx.out;
    let resolution = if ctx.quick { 20.0 } else { 5.0 };
    // On two feet, pushed at 1 s of 3; on the left foot (the one-foot scenario's shift and
    // lift, arms still), pushed at 8 s of 10, when the right foot has been up for 1.8 s.
    let onto_one_foot = |c: BalancingConfig| {
        let mut c = one_foot_config(c);
        c.posture_moves.retain(|m| !m.joint.contains("shoulder") && !m.joint.contains("elbow"));
        c
    };
    let plain = BalancingConfig { feet: cfg.feet.clone(), ..BalancingConfig::plain() };
    type Entry<'a> = (&'a str, BalancingConfig, RunController, Option<(f64, BalancingConfig)>);
    let two_feet: Vec<Entry> = vec![
        ("balancer", cfg.clone(), RunController::Balancer, None),
        ("gravity_compensation", cfg.clone(), RunController::GravityCompensation(GravityCompConfig::default()), None),
        ("plain_gains", plain.clone(), RunController::Balancer, None),
    ];
    // On one foot the plain gains cannot make the switch themselves (they fall at 5.4 s
    // unpushed): the balancer takes the robot onto the foot, and at 7 s, the right leg up,
    // the plain gains take over there, their references where the robot is.
    let plain_on_one = BalancingConfig {
        foot_lift: Some(controllers::balancing::FootLift {
            foot: "r_sole".into(),
            start: 0.0,
            transfer: 0.0,
            load_transfer: Default::default(),
        }),
        ..plain
    };
    let one_foot: Vec<Entry> = vec![
        ("balancer", onto_one_foot(cfg.clone()), RunController::Balancer, None),
        ("plain_gains", onto_one_foot(cfg.clone()), RunController::Balancer, Some((ONE_FOOT_HANDOVER, plain_on_one))),
    ];
    let mut supports = vec![("two feet", "", two_feet, 1.0, 3.0), ("one foot", "one_foot_", one_foot, 8.0, 10.0)];
    let mut dirs = vec![("forward", 0usize), ("sideways", 1usize)];
    if ctx.quick {
        supports.truncate(1);
        dirs.truncate(1);
    }
    r.info(
        "how pushes are found",
        format!(
            "0.1 s at the chest; bisection to {resolution:.0} N from doubling steps of 20 N (cap 640 N); survived: upright to the run's end (the base above 0.45 m) and the feet in contact slid and rose < 5 mm; the same simulator and seed for every controller"
        ),
    );
    for (support, prefix, controllers, at, duration) in supports {
        for &(dir, axis) in &dirs {
            let mut found = Vec::new();
            for (who, c, driver, handover) in &controllers {
                let trial = |f: f64| -> Result<PushTrial> {
                    let mut force = [0.0; 3];
                    // iCub's root frame has x backwards: forward is −x.
                    force[axis] = if axis == 0 { -f } else { f };
                    let push = [Push { at, force, duration: 0.1 }];
                    let name = format!("push-recovery {support} {dir} {who} {f:.0} N");
                    let o = run_driving(
                        ctx,
                        &name,
                        (c.clone(), driver.clone()),
                        handover.clone(),
                        ctx.sim(false),
                        duration,
                        &push,
                    )?;
                    let unmoved = ctx.remote.is_some()
                        || o.log.samples.iter().all(|x| {
                            let judged = if prefix.is_empty() { &x.feet[..] } else { &x.feet[..1.min(x.feet.len())] };
                            judged.iter().all(|f| f.slip.unwrap_or(1.0) < 0.005 && f.lift.unwrap_or(1.0) < 0.005)
                        });
                    Ok(PushTrial { survived: o.metrics.upright && unmoved, outcome: o })
                };
                let PushSearch { largest: (best, best_run), smallest_failed: (worst, worst_run) } =
                    largest_push(resolution, 640.0, trial)?;
                let key = format!("{prefix}{dir}_{who}_largest_push_n");
                r.num(&key, best);
                if *who == "balancer" {
                    // The CoM and CoPs through the largest push survived and the smallest not.
                    for o in [best_run, worst_run].into_iter().flatten() {
                        write(r, out, &o)?;
                    }
                }
                found.push((*who, best, worst));
            }
            let (_, ours, ours_fail) = found[0];
            let fail = |w: Option<f64>| w.map_or("none up to 640 N".to_string(), |w| format!("{w:.0} N"));
            r.info(
                format!("{dir} pushes, {support}: the largest survived by each controller"),
                found
                    .iter()
                    .map(|(who, b, w)| format!("{who} {b:.0} N ({:.1} N s; first not survived {})", b * 0.1, fail(*w)))
                    .collect::<Vec<_>>()
                    .join("; "),
            );
            for &(who, base, _) in &found[1..] {
                let ours_text = format!(
                    "the balancer {ours:.0} N ({:.1} N s; not {}), {who} {base:.0} N",
                    ours * 0.1,
                    fail(ours_fail)
                );
                let what = format!("{dir} pushes, {support}: the balancer survives larger pushes than {who}");
                if base > 0.0 {
                    r.claim_against(
                        crate::report::CheckedAgainst::Baseline,
                        format!("(ours: the thesis reports no pushes) {what}"),
                        format!(
                            "{ours_text}: ratio {:.2} (more: > 1, beyond the {resolution:.0} N resolution)",
                            ours / base
                        ),
                        ours > base + resolution / 2.0,
                    );
                } else {
                    // No ratio to a baseline that survives no push: the figures, no verdict.
                    r.info(format!("{what} (no ratio)"), format!("{ours_text}: {who} survives no push"));
                }
            }
        }
    }
    Ok(())
}
