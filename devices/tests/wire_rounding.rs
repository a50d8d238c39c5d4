//! What `WholeBodyConfig::wire_rounding` rests on: a revolute reading sent in degrees and
//! read back in radians, `g(x) = (x·k)/k`, is a rounding that a second round trip leaves
//! where it is, so an in-process reader that applies it once reads the very bits a network
//! reader gets. Checked on 10⁶ positions and velocities; and the rounding is real (it moves
//! some 9 % of them).

use devices::interfaces::JointType;

#[test]
fn the_degree_round_trip_is_idempotent_and_not_the_identity() {
    let k = JointType::Revolute.wire_scale();
    assert!((k - 180.0 / std::f64::consts::PI).abs() < 1e-12);
    let g = |x: f64| (x * k) / k;
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut uniform = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let (mut moved, n) = (0usize, 1_000_000usize);
    for i in 0..n {
        // Positions within ±π, velocities within ±20 rad/s.
        let span = if i % 2 == 0 { std::f64::consts::PI } else { 20.0 };
        let x = (2.0 * uniform() - 1.0) * span;
        let y = g(x);
        assert_eq!(g(y).to_bits(), y.to_bits(), "{x:e}: a second round trip moved {y:e}");
        moved += usize::from(y.to_bits() != x.to_bits());
    }
    let share = moved as f64 / n as f64;
    eprintln!("the round trip moved {:.1} % of the values", 100.0 * share);
    assert!(share > 0.045 && share < 0.18, "measured 8.8 %: {share}");
}
