//! How far the joint torques the firmware closes its loop on are from the truth: standing
//! under gravity compensation, then under a push on the chest, then under a push on the left
//! thigh. Each estimator configuration runs the same 3.5 s: standing 0.5-1.5 s, 10 N forward
//! on the chest 1.5-1.8 s, 10 N forward on the left thigh 2.5-2.8 s (each push measured from
//! 50 ms after its start to its end, once the robot has begun to react). Prints one JSON
//! object per configuration: per phase, the worst error (N m) over all joints, the RMS, and
//! the RMS over the joints a push acts beyond (the torso's for the chest, the left hip's for
//! the thigh: what an estimator blind to the push gets wrong).
//!
//! `cargo run --release -p wbc --example estimator_report`
use controllers::{run_with, ControlError, Timing};
use devices::interfaces::Simulation;
use sim_device::whole_body::{sim_of, whole_body};
use sim_device::{EstimatorConfig, ModelErrorConfig, SimConfig, SimRobot};

struct Phase {
    name: &'static str,
    from: f64,
    to: f64,
    /// The joints the push acts beyond (their estimate is what a push corrupts).
    joints: &'static str,
    worst: f64,
    sum2: f64,
    /// RMS of the error over `joints`.
    near2: f64,
    n: usize,
}

fn main() {
    let mut cases: Vec<(&str, SimConfig)> = Vec::new();
    cases.push(("exact (the oracle)", SimConfig { estimator: EstimatorConfig::exact(), ..Default::default() }));
    let mut c = SimConfig::default();
    c.estimator.model_error = ModelErrorConfig::NONE;
    cases.push(("sensed, exact model", c));
    cases.push(("sensed, 5 % model error (the default)", SimConfig::default()));
    let mut c = SimConfig::default();
    c.estimator.contact_frames = vec!["l_sole".into(), "r_sole".into()];
    cases.push(("sensed, 5 % model error, no contact assumed off the feet", c));
    let mut c = SimConfig::default();
    c.estimator.known_external = true;
    c.estimator.contact_frames = vec!["l_sole".into(), "r_sole".into()];
    cases.push(("sensed, 5 % model error, pushes known", c));
    for (name, cfg) in cases {
        let mut wb = whole_body(SimRobot::new(cfg).unwrap()).unwrap();
        let mut c = controllers::gravity_comp::GravityCompensation::new(Default::default());
        let mut phases = [
            Phase { name: "standing", from: 0.5, to: 1.5, joints: "torso", worst: 0.0, sum2: 0.0, near2: 0.0, n: 0 },
            Phase { name: "chest push", from: 1.55, to: 1.8, joints: "torso", worst: 0.0, sum2: 0.0, near2: 0.0, n: 0 },
            Phase { name: "thigh push", from: 2.55, to: 2.8, joints: "l_hip", worst: 0.0, sum2: 0.0, near2: 0.0, n: 0 },
        ];
        let mut fell = None;
        let sim = |e: sim_device::SimError| ControlError::Computation(e.to_string());
        let dev = |e: devices::DeviceError| ControlError::Computation(e.to_string());
        // 3.5 s in lockstep at 1 kHz; the pushes start after ticks 1500 and 2500.
        let result = run_with(&mut c, &mut wb, Timing::Lockstep, 3.5, |k, _, wb| {
            let r = sim_of(wb).map_err(sim)?;
            if r.state().base.pos.z < 0.5 {
                fell = Some(r.time());
                return Err(ControlError::Computation("fell".into()));
            }
            let e = r.estimated_joint_torques() - r.true_joint_torques();
            let t = r.time();
            for p in phases.iter_mut().filter(|p| t >= p.from && t < p.to) {
                p.worst = p.worst.max(e.amax());
                p.sum2 += e.norm_squared() / e.len() as f64;
                let near: Vec<f64> = r
                    .model()
                    .joints
                    .iter()
                    .zip(e.iter())
                    .filter(|(j, _)| j.name.contains(p.joints))
                    .map(|(_, x)| *x)
                    .collect();
                p.near2 += near.iter().map(|x| x * x).sum::<f64>() / near.len() as f64;
                p.n += 1;
            }
            if k + 1 == 1500 {
                r.apply_external_wrench("chest", [10.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.3).map_err(dev)?;
            }
            if k + 1 == 2500 {
                r.apply_external_wrench("l_upper_leg", [10.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.3).map_err(dev)?;
            }
            Ok(())
        });
        if let (Err(e), None) = (&result, fell) {
            panic!("{name}: {e}");
        }
        let parts: Vec<String> = phases
            .iter()
            .map(|p| {
                format!(
                    "\"{}\": {{\"worst_n_m\": {:.3}, \"rms_n_m\": {:.3}, \"rms_{}_n_m\": {:.3}}}",
                    p.name,
                    p.worst,
                    (p.sum2 / p.n.max(1) as f64).sqrt(),
                    p.joints,
                    (p.near2 / p.n.max(1) as f64).sqrt()
                )
            })
            .collect();
        let fell = fell.map(|t| format!(", \"fell_at_s\": {t:.3}")).unwrap_or_default();
        println!("{{\"case\": \"{name}\", {}{fell}}}", parts.join(", "));
    }
}
