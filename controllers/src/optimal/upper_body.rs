//! The thesis's problem of §5.5 on the iCub's upper body: its joints, its reaching frames,
//! Tests 1-3's hierarchies and the weighted task of (5.21).

use nalgebra::DVector;

use super::problem::*;
use super::robot::{FrameReach, RobotDynamics};

/// The iCub's upper body of §5.5 (torso 3 + arms 4 + 4, fixed base), in this joint order:
/// the first eleven of the thesis's joints.
pub const UPPER_BODY: &[&str] = wbi::icub::THESIS_JOINTS.split_at(11).0;

/// The frames of §5.5.2's tasks, in priority order: the left hand, the right hand, the top
/// of the torso (the neck's base).
pub const UPPER_BODY_FRAMES: [&str; 3] = ["l_hand", "r_hand", "neck_1"];

/// §5.5.5's tests.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum UpperBodyTest {
    /// Two conflicting reaching tasks (left hand, right hand), then the effort.
    Test1,
    /// Three conflicting reaching tasks (left hand, right hand, top of the torso), then the
    /// effort.
    Test2,
    /// Two compatible reaching tasks (left hand, right hand), then the effort.
    Test3,
}

/// §5.5's problem on the iCub: the start, and targets that make the tasks conflict as
/// §5.5.2 describes (each reached by a configuration of its own, none by one configuration)
/// or, for Test 3, agree (both hands' positions in one configuration). The thesis did not
/// publish its CoMan targets.
#[derive(Clone, Debug)]
pub struct UpperBodyProblem {
    /// The fixed-base model of [`UPPER_BODY`].
    pub model: wbi::Model,
    /// The start (at rest): arms forward and bent.
    pub q0: Vec<f64>,
    /// The conflicting targets of [`UPPER_BODY_FRAMES`] (m, world).
    pub targets: [[f64; 3]; 3],
    /// Test 3's compatible hand targets.
    pub compatible: [[f64; 3]; 2],
    /// The configurations the targets were taken from.
    pub target_configurations: Vec<Vec<f64>>,
}

impl UpperBodyProblem {
    /// The configuration the run starts from.
    pub const START: [f64; 11] = [0.0, 0.0, 0.0, -0.5, 0.4, 0.0, 0.8, -0.5, 0.4, 0.0, 0.8];
    /// The left hand's target configuration: the torso rolled to the left hand's side to its
    /// limit, the left arm stretched out sideways (the elbow near its straightest): the left
    /// hand as far out to its side as it goes.
    pub const LEFT: [f64; 11] = [0.0, 0.5, 0.0, 0.0, 2.07, 0.0, 0.27, -0.5, 0.4, 0.0, 0.8];
    /// The right hand's: the mirror image. The two targets are farther apart than the hands
    /// can be in any one configuration.
    pub const RIGHT: [f64; 11] = [0.0, -0.5, 0.0, -0.5, 0.4, 0.0, 0.8, 0.0, 2.07, 0.0, 0.27];
    /// The top of the torso's: pitched far forward.
    pub const TOP: [f64; 11] = [0.9, 0.0, 0.0, -0.5, 0.4, 0.0, 0.8, -0.5, 0.4, 0.0, 0.8];
    /// The effort task's weight, `½ w Σ ‖τ_i‖²` (the thesis gives none).
    pub const EFFORT: f64 = 1e-4;
    /// Test 3's: one configuration for both hands.
    pub const BOTH: [f64; 11] = [0.2, 0.1, 0.1, -0.9, 0.5, 0.2, 0.6, -0.9, 0.5, 0.2, 0.6];

    /// The problem on `model` (the fixed-base upper body, [`UPPER_BODY`] in order).
    pub fn new(model: wbi::Model) -> Result<UpperBodyProblem, OcError> {
        if model.n_joints() != 11 || model.base_dofs() != 0 {
            return Err(OcError::Config("the upper body needs a fixed-base model of UPPER_BODY".into()));
        }
        for (k, name) in UPPER_BODY.iter().enumerate() {
            if model.joints[k].name != *name {
                return Err(OcError::Config(format!("joint {k} is {}, not {name}", model.joints[k].name)));
            }
        }
        let pos = |frame: &str, q: &[f64]| -> Result<[f64; 3], OcError> {
            FrameReach::new(&model, frame, [0.0; 3])?.position(q)
        };
        let targets = [
            pos(UPPER_BODY_FRAMES[0], &Self::LEFT)?,
            pos(UPPER_BODY_FRAMES[1], &Self::RIGHT)?,
            pos(UPPER_BODY_FRAMES[2], &Self::TOP)?,
        ];
        let compatible = [pos(UPPER_BODY_FRAMES[0], &Self::BOTH)?, pos(UPPER_BODY_FRAMES[1], &Self::BOTH)?];
        Ok(UpperBodyProblem {
            q0: Self::START.to_vec(),
            targets,
            compatible,
            target_configurations: vec![
                Self::LEFT.to_vec(),
                Self::RIGHT.to_vec(),
                Self::TOP.to_vec(),
                Self::BOTH.to_vec(),
            ],
            model,
        })
    }

    /// The explicit-Euler dynamics of §5.5.2 with step `dt`.
    pub fn dynamics(&self, dt: f64) -> Result<RobotDynamics, OcError> {
        RobotDynamics::new(self.model.clone(), dt)
    }

    /// The start `x0 = (q0, 0)` and §5.5.2's initial guess: the gravity torques at q0 on
    /// each of the `n` steps (the robot holds still over the horizon).
    pub fn initial_guess(&self, d: &mut RobotDynamics, n: usize) -> Result<(DVector<f64>, Vec<DVector<f64>>), OcError> {
        let g = d.gravity(&self.q0)?;
        let mut x0 = DVector::zeros(22);
        x0.rows_mut(0, 11).copy_from_slice(&self.q0);
        Ok((x0, vec![g; n]))
    }

    /// The targets of a test, each moved by `offsets[k]` (m; missing offsets are zero).
    pub fn test_targets(&self, test: UpperBodyTest, offsets: &[[f64; 3]]) -> Vec<[f64; 3]> {
        let base: Vec<[f64; 3]> = match test {
            UpperBodyTest::Test1 => self.targets[..2].to_vec(),
            UpperBodyTest::Test2 => self.targets.to_vec(),
            UpperBodyTest::Test3 => self.compatible.to_vec(),
        };
        base.iter()
            .enumerate()
            .map(|(k, t)| {
                let o = offsets.get(k).copied().unwrap_or([0.0; 3]);
                [t[0] + o[0], t[1] + o[1], t[2] + o[2]]
            })
            .collect()
    }

    /// A test's hierarchy: its reaching tasks in priority order, then the effort (weight
    /// `effort`), with the targets moved by `offsets`.
    pub fn tasks(&self, test: UpperBodyTest, offsets: &[[f64; 3]], effort: f64) -> Result<Vec<Task>, OcError> {
        let mut tasks = Vec::new();
        for (k, t) in self.test_targets(test, offsets).into_iter().enumerate() {
            let frame = UPPER_BODY_FRAMES[k];
            tasks.push(Task::reach(frame, Box::new(FrameReach::new(&self.model, frame, t)?)));
        }
        tasks.push(Task::effort("effort", effort));
        Ok(tasks)
    }

    /// (5.21)'s classical weighted problem on Test 2's targets: one task,
    /// `w² g₁ + w g₂ + g₃ + ½ effort Σ ‖u‖²`.
    pub fn weighted_task(&self, w: f64, effort: f64) -> Result<Task, OcError> {
        let mut parts: Vec<(f64, Box<dyn Residual>)> = Vec::new();
        for (k, weight) in [w * w, w, 1.0].into_iter().enumerate() {
            let frame = UPPER_BODY_FRAMES[k];
            parts.push((weight, Box::new(FrameReach::new(&self.model, frame, self.targets[k])?)));
        }
        Ok(Task {
            name: format!("weighted w = {w:e}"),
            residual: Some(Box::new(Weighted::new(parts, 22))),
            effort,
            is_effort_only: false,
        })
    }
}
