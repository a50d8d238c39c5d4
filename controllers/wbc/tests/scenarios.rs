//! The thesis's scenarios against their stored metrics (a regression check: the stored
//! numbers are our own earlier runs, not the thesis's): lockstep runs are deterministic, so a
//! change in control (or in the simulator) shows as a metric off its stored value, and a
//! claim that changes whether it holds fails too. After a deliberate change, regenerate
//! `scenario_metrics.json` from the new runs and say why in the commit.
//!
//! Each entry: `value`, and the tolerance `max(rel × |value|, abs)`. And the demo, over TCP
//! and in-process.

use std::path::Path;

use wbc::experiments::scenarios::{run_scenario, sinusoid, Ctx, Variant};

const STORED: &str = include_str!("scenario_metrics.json");

fn variant(name: &str) -> Variant {
    match name {
        "model-error" => Variant::ModelError,
        "noise" => Variant::Noise,
        "delay" => Variant::Delay,
        other => panic!("no variant {other}"),
    }
}

#[test]
#[ignore = "needs icub-models"]
fn the_scenarios_reproduce_their_stored_metrics() {
    test_support::refs::require_icub_model();
    let stored: serde_json::Value = serde_json::from_str(STORED).expect("the stored metrics parse");
    let out = test_support::process::TempDir::new("wbc-scenarios");
    let mut failures = Vec::new();
    let mut reports = std::collections::BTreeMap::new();
    for (run, entry) in stored.as_object().expect("an object") {
        let (name, v) = run.split_once('/').expect("NAME/VARIANT");
        let ctx = Ctx { variant: variant(v), out: out.path(), base: None, seed: None, remote: None, quick: true };
        let report = run_scenario(name, &ctx).unwrap_or_else(|e| panic!("{run}: {e:#}"));
        for (key, want) in entry["metrics"].as_object().expect("metrics") {
            let v = want["value"].as_f64().expect("value");
            let tol = (want["rel"].as_f64().unwrap() * v.abs()).max(want["abs"].as_f64().unwrap());
            match report.numbers.get(key).and_then(serde_json::Value::as_f64) {
                Some(got) if (got - v).abs() <= tol => {}
                got => failures.push(format!("{run} {key}: {got:?}, stored {v} ± {tol:.3e}")),
            }
        }
        let holds: Vec<bool> = report.claims.iter().map(|c| c.holds).collect();
        let want: Vec<bool> = entry["claims_holding"].as_array().unwrap().iter().map(|b| b == true).collect();
        if holds != want {
            failures.push(format!("{run}: claims holding {holds:?}, stored {want:?}"));
        }
        eprintln!("{run}: {:?}", report.numbers);
        reports.insert(run.clone(), report);
    }
    // The growth criterion of the zero-dynamics claims decides both ways on one foot: the
    // plain gains grow past it, Lemma 8.1's do not (the same criterion, the runs differing
    // in K_i^h and the postural gains only).
    let growth = |run: &str, key: &str| reports.get(run).map(|r| r.number(key));
    let plain = growth("zero-dynamics-unstable/model-error", "one_foot_plain_posture_growth_last_half");
    let lemma = growth("zero-dynamics-stable/model-error", "one_foot_integral_projected_posture_growth_last_half");
    let limit = wbc::experiments::bolted::GROWTH;
    assert!(
        plain.is_some_and(|g| g > limit) && lemma.is_some_and(|g| g.abs() <= limit),
        "plain {plain:?}, lemma {lemma:?}"
    );
    // The push claim (the ratio to a baseline above 1) decides both ways in the same run: the
    // balancer survives more than gravity compensation, and no more than the plain gains.
    let push = reports.get("push-recovery/model-error").expect("the push run");
    let verdicts: Vec<bool> = push.claims.iter().map(|c| c.holds).collect();
    assert_eq!(verdicts, [true, false], "{:?}", push.claims);
    let n = |k: &str| push.number(k);
    assert!(n("forward_balancer_largest_push_n") > n("forward_gravity_compensation_largest_push_n"));
    assert_eq!(n("forward_balancer_largest_push_n"), n("forward_plain_gains_largest_push_n"));
    // The hand-reach criterion decides both ways in the same scenario: (8.5)'s integral
    // reaches within 1 cm, the summed integral (the reach's own momentum held in ∫L_G) does not.
    let hand = reports.get("hand-reach/model-error").expect("the hand-reach run");
    let worst = |p: &str| hand.number(&format!("{p}_r_hand_error")).max(hand.number(&format!("{p}_l_hand_error")));
    let reach = |p: &str| {
        wbc::experiments::scenarios::hand_reach_verdict(
            hand.number(&format!("{p}_upright")) == 1.0,
            worst(p),
            Some(hand.number(&format!("{p}_foot_slip"))),
        )
    };
    assert!(reach("approximated") && !reach("integrated"), "{:?}", hand.numbers);
    // The one-foot criteria decide both ways in the same scenario: ours stands and switches
    // smoothly; the thesis's method (literal reading, and command-only) plans load steps over
    // the smoothness bound; the command-only reading stands. The literal reading stands or
    // falls with round-off (it stands on model-error, falls with delay and noise: a 1-ulp
    // change in the in-process readings flipped model-error), so its standing is asserted
    // only where it fails, to show that criterion failing.
    let one = reports.get("one-foot/model-error").expect("the one-foot run");
    let verdicts: Vec<bool> = one.claims.iter().map(|c| c.holds).collect();
    assert_eq!(
        [verdicts[0], verdicts[1], verdicts[2], verdicts[4], verdicts[5]],
        [true, true, false, false, true],
        "{:?}",
        one.claims
    );
    let delayed = reports.get("one-foot/delay").expect("the one-foot run with a delay");
    assert!(delayed.claims[1].holds && !delayed.claims[3].holds, "{:?}", delayed.claims);
    // The outputs of every run: a CSV, an SVG and a JSON, each with its commit and seed.
    let svgs = std::fs::read_dir(out.path())
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "svg"))
        .count();
    assert!(svgs >= 10, "{svgs} plots written");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Measured 2026-12-15 (`wbc demo --duration 5 --json`, Lemma 8.1's gains): the CoM tracking
/// RMS over TCP and in-process (m), 1.27 and 1.35 mm.
const DEMO_COM_RMS: f64 = 1.4e-3;

#[test]
#[ignore = "needs icub-models"]
fn the_demo_balances_over_tcp_and_writes_its_outputs() {
    use controllers::balancing::BalancingConfig;
    use wbc::demo::{run_demo, DemoSpec};
    test_support::refs::require_icub_model();
    let out = test_support::process::TempDir::new("wbc-demo-test");
    let spec = DemoSpec {
        config: sinusoid(BalancingConfig::integral_projected()),
        duration: 5.0,
        barrier: devices::whole_body::Barrier::Exchange,
        baseline: true,
        out: out.path().to_path_buf(),
        progress: false,
        view: None,
    };
    let (r, _) = run_demo(Path::new(env!("CARGO_BIN_EXE_wbc")), &spec).unwrap();
    let baseline = r.in_process.as_ref().expect("the baseline ran");
    for run in [&r.over_tcp, baseline] {
        let m = &run.metrics;
        eprintln!("{}: {m:?}", run.run);
        assert!(m.upright, "{run:?}");
        assert_eq!(run.stats.ticks, 500, "{run:?}");
        assert!(m.com_rms < 2.0 * DEMO_COM_RMS, "{run:?}");
        assert!(m.cop_margin_desired > 0.0, "{run:?}");
    }
    // One tick, one state: over TCP every reading of a tick comes from that tick, so the two
    // runs agree to the bit in all the controller read and computed.
    assert_eq!(r.identical, Some(true), "the runs over TCP and in-process differ");
    // The comparison can fail: one sample off by an ulp is a difference.
    let mut a = wbc::report::Log::default();
    a.samples.push(wbc::report::Sample { t: 0.01, ..Default::default() });
    let mut b = a.clone();
    assert!(wbc::demo::same_controller_bits(&a, &b));
    b.samples[0].t = f64::from_bits(0.01f64.to_bits() + 1);
    assert!(!wbc::demo::same_controller_bits(&a, &b));
    // In-process, the simulator's truth: the soles stayed put (measured 0.27 mm over 5 s).
    assert!(baseline.metrics.foot_slip.unwrap() < 5.4e-4, "{baseline:?}");
    for f in ["demo-over-tcp.csv", "demo-over-tcp.svg", "demo-over-tcp.json", "demo-in-process.svg"] {
        let p = out.path().join(f);
        let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(text.contains("commit") || text.contains("seed"), "{f} records its commit or seed");
    }
}
