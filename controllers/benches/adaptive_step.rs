//! One step of the collocated adaptive controller (Theorem 4.1) on the 2R arm of thesis §4.3:
//! the plain adaptation (4.11), and the desingularized one (4.17) with its switch active
//! (δ and the next step's det(M̂_n) computed every call). `cargo bench -p controllers
//! --bench adaptive_step`.

use controllers::adaptive::{AdaptiveGains, CollocatedAdaptive, TwoLink};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::DMatrix;

fn bench(c: &mut Criterion) {
    let pi0 = [1.8, -1.0, 0.8, 2.6, -2.0, 1.7, 0.9, 1.1];
    for (name, eps) in [("adaptive_step_plain", None), ("adaptive_step_desingularized", Some(1e6))] {
        let gains = AdaptiveGains {
            lambda1: vec![1.0],
            lambda2: vec![1.0],
            k: vec![1.0],
            k_n: vec![1.0],
            gamma: DMatrix::identity(8, 8),
            epsilon: eps,
        };
        let mut ctrl = CollocatedAdaptive::new(TwoLink::thesis(), 1, gains, &pi0, &[0.0, 0.0]).unwrap();
        let mut k = 0u32;
        c.bench_function(name, |b| {
            b.iter(|| {
                // A state that moves from call to call; a tiny dt keeps π̂ near its start.
                k = k.wrapping_add(1);
                let t = (k % 1000) as f64 * 1e-3;
                let q = [0.3 * t.sin(), 1.0 + 0.5 * t.cos()];
                let qd = [0.3 * t.cos(), -0.5 * t.sin()];
                let r = [1.0 + 0.4 * t.sin()];
                ctrl.step(black_box(&q), &qd, &r, &[0.4 * t.cos()], &[-0.4 * t.sin()], 1e-9).unwrap()[0]
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
