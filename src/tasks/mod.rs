//! Tasks: a plant, its start state, its noise and its extrinsic cost `C(τ)` (paper
//! section 2.2): one scalar per roll-out, whose labelled components become CSV columns.
//!
//! A task knows nothing of primitives or planners (as dmpbbo's `Task` knows nothing of
//! its `TaskSolver`): it rolls out whatever [`Controller`] it is given and scores the
//! roll-out. What a primitive needs of a task beyond [`Task`] it reads from the task's
//! own public settings.

pub mod balance;
pub mod via_point;

pub use balance::BalanceTask;
pub use via_point::ViaPointTask;

pub use crate::dynamics::Controller;
use crate::rng::Rng;
use nalgebra::SVector;

/// The extrinsic cost of one roll-out, split into labelled components.
#[derive(Clone, Debug, PartialEq)]
pub struct CostBreakdown {
    /// The component names, in CSV column order.
    pub labels: &'static [&'static str],
    /// The component values; their sum is the cost.
    pub values: Vec<f64>,
}

impl CostBreakdown {
    /// The total cost `C(τ)`.
    pub fn total(&self) -> f64 {
        self.values.iter().sum()
    }
}

/// One executed roll-out on the true plant.
#[derive(Clone, Debug)]
pub struct Rollout<const NX: usize, const NU: usize> {
    /// States `x_1 .. x_{t_s}` (all T of them unless the plant failed).
    pub states: Vec<SVector<f64, NX>>,
    /// The applied controls (command plus noise, after the plant's limits).
    pub controls: Vec<SVector<f64, NU>>,
    /// The commanded controls, what the controller asked for (what a robot knows of the
    /// torques it applied: the noise is not observed).
    pub commands: Vec<SVector<f64, NU>>,
    /// Whether the roll-out ended early in failure (the robot fell).
    pub fallen: bool,
    /// The last time index (1-based) at which it had not failed: T for a whole roll-out.
    pub t_s: usize,
    /// The extrinsic cost.
    pub cost: CostBreakdown,
}

/// A task: the plant, its start, its noise and its extrinsic cost (paper eq. 1 and the
/// tasks' `C(τ)`), over `NX` states and `NU` controls.
pub trait Task<const NX: usize, const NU: usize>: Sync {
    /// The number of states T.
    fn horizon(&self) -> usize;
    /// The control step Δt (s).
    fn dt(&self) -> f64;
    /// The first state `x_1` for the task's settings.
    fn start_state(&self) -> SVector<f64, NX>;
    /// The labels of the extrinsic cost's components.
    fn cost_labels(&self) -> &'static [&'static str];
    /// Checks the settings, naming the first that is off.
    fn validate(&self) -> Result<(), String>;
    /// One roll-out of `controller` on the noisy plant, its noise drawn from `rng`.
    fn rollout(&self, controller: &dyn Controller<NX, NU>, rng: &mut Rng) -> Rollout<NX, NU>;
    /// `n` roll-outs of `controller`, roll-out `i` with its noise from `noise(i)`: the same
    /// roll-outs as [`Self::rollout`] one at a time, which a task may run side by side (the
    /// balancing task does, for a [`Controller::memoryless`] controller).
    fn rollouts(
        &self,
        controller: &dyn Controller<NX, NU>,
        n: usize,
        noise: &dyn Fn(usize) -> Rng,
    ) -> Vec<Rollout<NX, NU>> {
        one_at_a_time(self, controller, n, noise)
    }
    /// The cost of an episode whose controller could not be made (a failed plan).
    fn failure_cost(&self) -> f64;
    /// The extrinsic cost of a roll-out spread over time, for step-based search (PI²):
    /// adds to `out[t]` the cost incurred at state index `t` (`out` has length T; the
    /// additions sum to the roll-out's cost).
    fn add_cost_per_step(&self, rollout: &Rollout<NX, NU>, out: &mut [f64]);
}

/// [`Task::rollouts`] one roll-out after another: the default, and what a task that runs
/// them side by side falls back to.
pub fn one_at_a_time<T, const NX: usize, const NU: usize>(
    task: &T,
    controller: &dyn Controller<NX, NU>,
    n: usize,
    noise: &dyn Fn(usize) -> Rng,
) -> Vec<Rollout<NX, NU>>
where
    T: Task<NX, NU> + ?Sized,
{
    (0..n)
        .map(|i| task.rollout(controller, &mut noise(i)))
        .collect()
}
