//! Momentum-based balancing on the simulated iCub, in-process, in lockstep: the two-feet CoM
//! sinusoid (y, 0.05 m, 0.3 Hz by default). Prints the CoM tracking error and how the robot
//! stood.   `cargo run --release -p sim-device --example balance -- [--seconds S] [--amplitude A] [--idealized] [--plain]`
use controllers::balancing::{BalancingConfig, MomentumBalancing};
use controllers::Controller;
use sim_device::whole_body::{sim_of, whole_body};
use sim_device::{SimConfig, SimRobot};
use wbi::WholeBodyRobot;

fn arg(name: &str) -> Option<f64> {
    std::env::args().skip_while(|a| a != name).nth(1).and_then(|s| s.parse().ok())
}

fn main() {
    let seconds = arg("--seconds").unwrap_or(10.0);
    let amp = arg("--amplitude").unwrap_or(0.05);
    let mut sim = SimConfig::default();
    if std::env::args().any(|a| a == "--idealized") {
        sim.profile = sim_device::Profile::Idealized;
    }
    if std::env::args().any(|a| a == "--exact") {
        sim.estimator.source = sim_device::EstimatorSource::Exact;
        sim.estimator.model_error = sim_device::ModelErrorConfig::NONE;
    }
    let mut wb = if std::env::args().any(|a| a == "--truth") {
        // The base from the simulator (fed before each update below).
        let cfg = devices::wholebody::WholeBodyConfig {
            base: devices::wholebody::BaseSource::GroundTruth,
            ..Default::default()
        };
        sim_device::whole_body::whole_body_with(SimRobot::new(sim).unwrap(), cfg).unwrap()
    } else {
        whole_body(SimRobot::new(sim).unwrap()).unwrap()
    };
    let mut cfg = BalancingConfig { com_amplitude: [0.0, amp, 0.0], com_frequency: 0.3, ..Default::default() };
    if std::env::args().any(|a| a == "--plain") {
        cfg.postural = controllers::balancing::Postural::Plain;
    }
    let mut c = MomentumBalancing::new(cfg);
    let truth = std::env::args().any(|a| a == "--truth");
    let feed = |wb: &mut devices::wholebody::WholeBody| {
        if truth {
            let st = sim_of(wb).unwrap().state().clone();
            wb.set_ground_truth(st.base, nalgebra::Vector6::from_column_slice(&st.nu.as_slice()[..6]));
        }
    };
    feed(&mut wb);
    WholeBodyRobot::update(&mut wb).unwrap();
    c.configure(&mut wb).unwrap();
    c.start(&mut wb).unwrap();
    let (mut sum2, mut worst, mut n, mut relaxed) = (0.0, 0.0f64, 0usize, 0usize);
    let steps = (seconds * 1000.0) as usize;
    for k in 0..steps {
        feed(&mut wb);
        let t = WholeBodyRobot::update(&mut wb).unwrap().unwrap_or_default();
        if let Err(e) = c.step(t, &mut wb) {
            println!("step {k}: {e}");
            break;
        }
        wb.commit().unwrap();
        sim_of(&mut wb).unwrap().step().unwrap();
        let s = c.status();
        let e = (s.com - s.com_ref).norm();
        sum2 += e * e;
        worst = worst.max(e);
        n += 1;
        relaxed += s.relaxed.is_some() as usize;
        let r = sim_of(&mut wb).unwrap();
        if k % 1000 == 0 {
            println!(
                "t={:.1} com err {:.4} m, |q - q_r| {:.4} rad, |H| {:.3}, base z {:.4}",
                r.time(),
                e,
                s.posture_error,
                s.momentum.norm(),
                r.state().base.pos.z
            );
        }
        if r.state().base.pos.z < 0.5 {
            println!("fell at {:.3} s", r.time());
            break;
        }
    }
    println!(
        "CoM tracking: rms {:.4} m, worst {:.4} m over {n} ticks; QP relaxed on {relaxed} ticks",
        (sum2 / n as f64).sqrt(),
        worst
    );
}
