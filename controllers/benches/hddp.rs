//! HDDP (thesis Alg. 4) on §5.5's Test 1, the iCub's upper body (11 DoF, fixed base, the
//! official URDF), N = 50, explicit Euler at 20 ms, the thesis's tolerances (1e-8 m², 1e-4):
//! one whole solve from the gravity-compensation guess per sample. Prints the solve's
//! iterations and time per iteration once, then how the time per iteration grows from
//! N = 25 to N = 50 (§5.4: linearly in N), from solves capped at 40 iterations, the two
//! horizons interleaved over 5 rounds, the median ratio. `cargo bench -p controllers --bench
//! hddp`; needs `pip install icub-models` (or ICUB_URDF).

use controllers::optimal::{hddp, HddpOptions, StopCriteria, UpperBodyProblem, UpperBodyTest, UPPER_BODY};
use criterion::{criterion_group, criterion_main, Criterion};
use test_support::rates::median;

fn bench(c: &mut Criterion) {
    let model = match wbi::icub::load_model(None, Some(&UPPER_BODY.join(",")), true) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("hddp bench skipped: {e}");
            return;
        }
    };
    let prob = UpperBodyProblem::new(model).expect("the upper-body problem");
    let mut d = prob.dynamics(0.02).unwrap();
    let (x0, u0) = prob.initial_guess(&mut d, 50).unwrap();
    let opts = HddpOptions::default();
    let mut tasks = prob.tasks(UpperBodyTest::Test1, &[], UpperBodyProblem::EFFORT).unwrap();
    let once = hddp(&mut d, &x0, &u0, &mut tasks, &opts).unwrap();
    let r = &once.report;
    eprintln!(
        "hddp Test 1: {} iterations, {:.3} s, {:.2} ms per iteration (derivatives {:.2}, backward {:.2}), costs {:?}, converged {}",
        r.iterations,
        r.seconds,
        r.seconds / r.iterations as f64 * 1e3,
        r.time_derivatives / r.iterations as f64 * 1e3,
        r.time_backward / r.iterations as f64 * 1e3,
        r.costs,
        r.converged
    );
    per_iteration_against_n(&prob);
    let mut group = c.benchmark_group("hddp");
    group.sample_size(10);
    group.bench_function("test1_n50_solve", |b| {
        b.iter(|| {
            let mut tasks = prob.tasks(UpperBodyTest::Test1, &[], UpperBodyProblem::EFFORT).unwrap();
            hddp(&mut d, &x0, &u0, &mut tasks, &opts).unwrap().report.iterations
        })
    });
    group.finish();
}

/// HDDP's time per iteration at N = 25 and N = 50 (dt = 20 ms, Test 1), interleaved.
fn per_iteration_against_n(prob: &UpperBodyProblem) {
    let opts = HddpOptions { stop: StopCriteria { max_iterations: 40, ..StopCriteria::fine() }, ..Default::default() };
    let ms_per_iteration = |n: usize| {
        let mut d = prob.dynamics(0.02).unwrap();
        let (x0, u0) = prob.initial_guess(&mut d, n).unwrap();
        let mut tasks = prob.tasks(UpperBodyTest::Test1, &[], UpperBodyProblem::EFFORT).unwrap();
        let r = hddp(&mut d, &x0, &u0, &mut tasks, &opts).unwrap().report;
        r.seconds / r.iterations as f64 * 1e3
    };
    let (mut ratios, mut at25, mut at50) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..5 {
        let (a, b) = (ms_per_iteration(25), ms_per_iteration(50));
        ratios.push(b / a);
        at25.push(a);
        at50.push(b);
    }
    eprintln!(
        "hddp per iteration: N = 25 {:.2} ms, N = 50 {:.2} ms (medians of 5 interleaved rounds); N = 50 / N = 25: median {:.2} (rounds {:?})",
        median(at25),
        median(at50),
        median(ratios.clone()),
        ratios.iter().map(|r| (r * 100.0).round() / 100.0).collect::<Vec<_>>()
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
