//! HDDP (thesis Alg. 4) on §5.5's Test 1, the iCub's upper body (11 DoF, fixed base, the
//! official URDF), N = 50, explicit Euler at 20 ms, the thesis's tolerances (1e-8 m², 1e-4):
//! one whole solve from the gravity-compensation guess per sample. Prints the solve's
//! iterations and time per iteration once. `cargo bench -p controllers --bench hddp`; needs
//! `pip install icub-models` (or ICUB_URDF).

use controllers::optimal::{hddp, HddpOptions, UpperBodyProblem, UpperBodyTest, UPPER_BODY};
use criterion::{criterion_group, criterion_main, Criterion};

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

criterion_group!(benches, bench);
criterion_main!(benches);
