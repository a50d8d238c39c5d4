//! Prioritized optimal control (thesis ch. 5): a cascade of optimal control problems (5.3)
//! over a discrete dynamics `x_{i+1} = f(x_i, u_i)`, each task minimized without changing
//! the optimum of the tasks above it. Two solvers:
//! - [`poc()`]: constraint elimination (§5.2, Alg. 1-2), the whole control trajectory at once
//!   through the map `ΔX = Γ ΔU`, with the penalty-weight tuning of §5.2.3;
//! - [`hddp()`]: hierarchical differential dynamic programming (§5.3, Alg. 3-4), a backward
//!   pass over the horizon per iteration, with the regularization of §5.3.4 and the
//!   lexicographic line search of §5.3.5.
//!
//! Both stop by §5.2.4's criteria (every task below an absolute cost or improving by less
//! than a relative amount). A task is a final residual `r(x_N)` with cost `‖r(x_N)‖²`
//! (a reaching task: `r = h(x_N) − h̄`) plus an effort `½ w Σ_i ‖u_i‖²`; (5.2)'s running
//! state costs are not needed by §5.5 and not built. The cost Hessians are Gauss-Newton's
//! (`2 Jᵀ J`): (5.7)'s `c_kᵀ c_k''` term and (5.15)'s second derivatives of `f` are left
//! out, as iLQR does.
//!
//! The dynamics come in through [`Dynamics`]; [`RobotDynamics`] is a fixed-base `wbi` model
//! integrated by explicit Euler, with its derivatives from the model (∂q̈/∂τ = M⁻¹ by CRBA,
//! the RNEA's partials by one-sided differences). [`finite_differences`] gives
//! any dynamics' derivatives.

//!
//! Where things are: the problem and what both solvers share ([`problem`]), the solvers
//! ([`hddp`], [`poc`]), a `wbi` model as the dynamics ([`robot`]), and the thesis's
//! upper-body problem ([`upper_body`]).

pub mod hddp;
pub mod poc;
pub mod problem;
pub mod robot;
pub mod upper_body;

pub use hddp::{hddp, HddpOptions};
pub use poc::{poc, PocOptions};
pub use problem::{
    finite_differences, rollout, task_costs, Dynamics, OcError, Residual, Solution, SolveReport, StopCriteria, Task,
    Weighted,
};
pub use robot::{FrameReach, RobotDynamics};
pub use upper_body::{UpperBodyProblem, UpperBodyTest, UPPER_BODY, UPPER_BODY_FRAMES};
