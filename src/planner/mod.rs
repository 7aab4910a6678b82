//! Planning: a planner is a function of a dynamics model `f(x, u)` and a per-step cost
//! `l(x, u, t)` that returns states, controls and feedback gains (as in trajax).
//!
//! Time indices: the paper's states are `x_1 .. x_T` and controls `u_1 .. u_{T-1}`. Arrays
//! here are 0-based, so `xs[k]` is `x_{k+1}` and the controller's `gains[k]` acts on `xs[k]`.

pub mod aico;
pub mod box_qp;
pub mod coarse;
pub mod limits;
pub mod phase_cost;
pub mod prefix;
pub mod sum;
pub mod support;

pub use crate::dynamics::LinearFeedback;
pub use aico::{AicoSettings, plan, plan_around};
pub use coarse::{Coarsened, refine};
pub use limits::{ControlLimited, StateLimited};
pub use phase_cost::{Phase, PhaseBoundary, ViaPointCost};
pub use prefix::Truncated;
pub use sum::{CostSum, Shifted};
pub use support::{Imitating, Supported, Tracking};

use nalgebra::{SMatrix, SVector};
use std::fmt;

/// The local quadratic model of one time step's cost,
/// `l(x, u) ≈ x'R x - 2 r'x + u'H u - 2 h'u + const`.
///
/// For a via-point cost `(x - g)' R (x - g)` this is `r = R g`; for a control cost
/// `(u - ū)' H (u - ū)` it is `h = H ū`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageQuad<const NX: usize, const NU: usize> {
    /// State precision `R` (positive semi-definite).
    pub r_mat: SMatrix<f64, NX, NX>,
    /// State linear term `r`.
    pub r_vec: SVector<f64, NX>,
    /// Control precision `H` (positive definite on steps with a control).
    pub h_mat: SMatrix<f64, NU, NU>,
    /// Control linear term `h`.
    pub h_vec: SVector<f64, NU>,
}

impl<const NX: usize, const NU: usize> StageQuad<NX, NU> {
    /// The zero cost.
    pub fn zero() -> Self {
        Self {
            r_mat: SMatrix::zeros(),
            r_vec: SVector::zeros(),
            h_mat: SMatrix::zeros(),
            h_vec: SVector::zeros(),
        }
    }

    /// Adds `w` times `other` (costs compose by adding their quadratic models).
    pub fn add_scaled(&mut self, w: f64, other: &Self) {
        self.r_mat += w * other.r_mat;
        self.r_vec += w * other.r_vec;
        self.h_mat += w * other.h_mat;
        self.h_vec += w * other.h_vec;
    }
}

/// A cost that is a sum over time steps, as the planner needs it (paper eq. 2-3).
pub trait StageCost<const NX: usize, const NU: usize> {
    /// The cost of step `k` (state `x_{k+1}`); `u` is `None` on the last step, which has no control.
    fn cost(&self, k: usize, x: &SVector<f64, NX>, u: Option<&SVector<f64, NU>>) -> f64;
    /// The quadratic model of step `k`'s cost around `(x, u)`, where `u` is the nominal
    /// control there (`None` on the last step). Costs that are quadratic return
    /// themselves; constraint costs (torque limits) depend on the point.
    fn quadratise(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: Option<&SVector<f64, NU>>,
    ) -> StageQuad<NX, NU>;
    /// A number no step's cost is below (−∞, the default: none known). A line search
    /// stops a trial roll-out as soon as the rest of it cannot bring its cost under the
    /// one it must beat, which changes no accepted step.
    fn lower_bound(&self) -> f64 {
        f64::NEG_INFINITY
    }
}

/// [`StageCost::lower_bound`] of a cost plus a penalty term that is never negative times
/// its weights: the cost's own bound when no weight is negative, else none.
pub(crate) fn penalised_bound(inner: f64, weights_non_negative: bool) -> f64 {
    if weights_non_negative {
        inner
    } else {
        f64::NEG_INFINITY
    }
}

/// What a planner returns.
#[derive(Clone, Debug)]
pub struct Plan<const NX: usize, const NU: usize> {
    /// The feedback controller.
    pub controller: LinearFeedback<NX, NU>,
    /// The belief means `x_1 .. x_T`: the planned mean trajectory.
    pub mean: Vec<SVector<f64, NX>>,
    /// The belief covariances `x_1 .. x_T` (not finite where the forward messages
    /// overflowed, which only the roll-out-linearised planner tolerates).
    pub covariance: Vec<SMatrix<f64, NX, NX>>,
    /// The nominal controls `u_t = O_t b_t + o_t` on the planned mean.
    pub controls: Vec<SVector<f64, NU>>,
    /// The intrinsic cost of the noise-free roll-out of the controller on the model.
    pub cost: f64,
    /// The number of message-passing sweeps made.
    pub sweeps: usize,
    /// Whether the planner's stopping rule was met: the largest change of a belief mean
    /// below the tolerance (belief mode), or the expected decrease below
    /// [`AicoSettings::stop`] (roll-out mode).
    pub converged: bool,
    /// Roll-out mode: the last backward pass's expected decrease of the cost of a full
    /// step, relative to the cost (NaN in belief mode).
    pub expected_decrease: f64,
}

/// Why a plan failed.
#[derive(Clone, Debug, PartialEq)]
pub enum PlanError {
    /// Non-finite numbers appeared in the messages or the controller.
    Diverged { sweep: usize },
    /// A matrix that must be positive definite was not (named).
    NotPositiveDefinite { what: &'static str, step: usize },
    /// The inputs do not make a planning problem.
    BadProblem(String),
}

impl fmt::Display for PlanError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlanError::Diverged { sweep } => {
                write!(
                    f,
                    "the planner diverged (non-finite numbers in sweep {sweep})"
                )
            }
            PlanError::NotPositiveDefinite { what, step } => {
                write!(
                    f,
                    "the planner failed: {what} is not positive definite at step {step}"
                )
            }
            PlanError::BadProblem(s) => write!(f, "bad planning problem: {s}"),
        }
    }
}

impl std::error::Error for PlanError {}

/// Rolls a controller out on a model without noise; returns the states and controls.
pub fn rollout_model<D, const NX: usize, const NU: usize>(
    model: &D,
    controller: &LinearFeedback<NX, NU>,
    x1: &SVector<f64, NX>,
) -> (Vec<SVector<f64, NX>>, Vec<SVector<f64, NU>>)
where
    D: crate::dynamics::Dynamics<NX, NU> + ?Sized,
{
    let mut xs = vec![SVector::zeros(); controller.len() + 1];
    let mut us = vec![SVector::zeros(); controller.len()];
    rollout_model_into(model, controller, x1, &mut xs, &mut us);
    (xs, us)
}

/// [`rollout_model`] into buffers of `T` states and `T - 1` controls (no allocation).
pub fn rollout_model_into<D, const NX: usize, const NU: usize>(
    model: &D,
    controller: &LinearFeedback<NX, NU>,
    x1: &SVector<f64, NX>,
    xs: &mut [SVector<f64, NX>],
    us: &mut [SVector<f64, NU>],
) where
    D: crate::dynamics::Dynamics<NX, NU> + ?Sized,
{
    let mut x = *x1;
    xs[0] = x;
    for k in 0..controller.len() {
        let u = controller.control(k, &x);
        x = model.step_at(k, &x, &u);
        us[k] = u;
        xs[k + 1] = x;
    }
}

/// The total of a stage cost along a trajectory.
pub fn total_cost<C, const NX: usize, const NU: usize>(
    cost: &C,
    xs: &[SVector<f64, NX>],
    us: &[SVector<f64, NU>],
) -> f64
where
    C: StageCost<NX, NU> + ?Sized,
{
    xs.iter()
        .enumerate()
        .map(|(k, x)| cost.cost(k, x, us.get(k)))
        .sum()
}
