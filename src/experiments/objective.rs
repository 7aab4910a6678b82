//! The objective policy search sees: a task and a primitive, "parameters in, one scalar
//! cost out" (the dmpbbo split of task, task solver and updater), written once for every
//! task and primitive.

use crate::dynamics::Controller;
use crate::planner::PlanError;
use crate::primitives::{Primitive, RunMemory};
use crate::rng::Rng;
use crate::search::ParamSpace;
use crate::tasks::{Rollout, Task};

/// One learning run: what the primitive carries from episode to episode (a warm start,
/// a learned model), its episodes, and the judgement of its result with what it learned.
pub trait LearningRun {
    /// The episode of `theta`: its cost; roll-out `i` draws its noise from `noise(i)`.
    fn episode(&mut self, theta: &[f64], noise: &dyn Fn(usize) -> Rng) -> f64;
    /// [`Objective::assess`] with what the run has learned (PMP-M: its model).
    fn assess(&self, theta: &[f64], rollouts: usize, seed: u64, path: &[u64]) -> Assessment;
    /// What the run learned besides its parameters, as CSV tables (PMP-M: the model's
    /// data and its trust region's reference), to be saved beside its policy.
    fn learned(&self) -> Vec<crate::primitives::Table>;
}

/// What episode-based policy search optimises.
pub trait Objective: Sync {
    /// The parameter box.
    fn space(&self) -> &ParamSpace;
    /// The parameters before learning.
    fn initial(&self) -> Vec<f64>;
    /// The CMA-ES exploration rate: the initial step size relative to the box's width.
    fn exploration(&self) -> f64;
    /// The task's known optimal expected cost, if known.
    fn optimum(&self) -> Option<f64>;
    /// The mean extrinsic cost of `theta` over the roll-outs of one episode; roll-out `i`
    /// draws its noise from `noise(i)`. A failed plan gets the task's failure cost.
    fn evaluate(&self, theta: &[f64], noise: &dyn Fn(usize) -> Rng) -> f64;
    /// One learning run: [`Objective::evaluate`] with what the primitive keeps between
    /// the run's episodes (see [`Primitive::controller_in_run`]).
    fn learning_run(&self) -> Box<dyn LearningRun + '_>;
    /// A policy judged apart from learning: `rollouts` roll-outs, roll-out `i` on the
    /// evaluation noise stream `(seed, EVAL_NOISE, path.., i)` (an empty `path`: the
    /// streams `pmp evaluate` uses).
    fn assess(&self, theta: &[f64], rollouts: usize, seed: u64, path: &[u64]) -> Assessment;
}

/// A policy's cost over many roll-outs, and how often the robot fell.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Assessment {
    /// Mean extrinsic cost.
    pub cost_mean: f64,
    /// Its standard deviation over roll-outs.
    pub cost_std: f64,
    /// Roll-outs that fell.
    pub falls: usize,
    /// Roll-outs.
    pub rollouts: usize,
    /// Which candidate of a run this is.
    pub source: String,
}

/// Task `T` learned with primitive `P`.
#[derive(Clone, Debug)]
pub struct Episodic<T, P, const NX: usize, const NU: usize> {
    /// The task (its noise included).
    pub task: T,
    /// The primitive.
    pub primitive: P,
    /// Roll-outs averaged per evaluation.
    pub rollouts: usize,
    /// The CMA-ES exploration rate.
    pub exploration: f64,
    /// The task's optimal expected cost, where it is known.
    pub optimum: Option<f64>,
    space: ParamSpace,
}

impl<T, P, const NX: usize, const NU: usize> Episodic<T, P, NX, NU>
where
    T: Task<NX, NU>,
    P: Primitive<T, NX, NU>,
{
    /// The objective of `primitive` on `task`.
    pub fn new(task: T, primitive: P, rollouts: usize, exploration: f64) -> Self {
        let space = primitive.space(&task);
        Self {
            task,
            primitive,
            rollouts,
            exploration,
            optimum: None,
            space,
        }
    }
}

impl<T, P, const NX: usize, const NU: usize> Episodic<T, P, NX, NU>
where
    T: Task<NX, NU>,
    P: Primitive<T, NX, NU>,
{
    /// The mean cost of one episode's roll-outs of `controller` (the failure cost when
    /// there is none), each roll-out handed to `seen` afterwards.
    fn episode(
        &self,
        controller: Result<Box<dyn Controller<NX, NU>>, PlanError>,
        noise: &dyn Fn(usize) -> Rng,
        mut seen: impl FnMut(Rollout<NX, NU>),
    ) -> f64 {
        let Ok(controller) = controller else {
            return self.task.failure_cost();
        };
        let total: f64 = self
            .task
            .rollouts(&*controller, self.rollouts, noise)
            .into_iter()
            .map(|r| {
                let cost = r.cost.total();
                seen(r);
                cost
            })
            .sum();
        total / self.rollouts as f64
    }

    /// The assessment of `controller` (see [`Objective::assess`]).
    fn assess_controller(
        &self,
        controller: Result<Box<dyn Controller<NX, NU>>, PlanError>,
        rollouts: usize,
        seed: u64,
        path: &[u64],
    ) -> Assessment {
        let Ok(controller) = controller else {
            return Assessment {
                cost_mean: self.task.failure_cost(),
                cost_std: 0.0,
                falls: rollouts,
                rollouts,
                source: "search mean".into(),
            };
        };
        let r = super::rollouts::CostSummary::of(&super::rollouts::rollouts(
            &self.task,
            &*controller,
            rollouts,
            seed,
            path,
        ));
        Assessment {
            cost_mean: r.cost_mean,
            cost_std: r.cost_std,
            falls: r.fallen,
            rollouts,
            source: "search mean".into(),
        }
    }
}

/// A learning run of an [`Episodic`] objective.
struct EpisodicRun<'a, T, P, const NX: usize, const NU: usize> {
    objective: &'a Episodic<T, P, NX, NU>,
    memory: RunMemory,
}

impl<T, P, const NX: usize, const NU: usize> LearningRun for EpisodicRun<'_, T, P, NX, NU>
where
    T: Task<NX, NU>,
    P: Primitive<T, NX, NU>,
{
    fn episode(&mut self, theta: &[f64], noise: &dyn Fn(usize) -> Rng) -> f64 {
        let o = self.objective;
        let controller = o
            .primitive
            .controller_in_run(theta, &o.task, &mut self.memory);
        let learns = o.primitive.learns_from_rollouts();
        let mut seen = Vec::new();
        let cost = o.episode(controller, noise, |r| {
            if learns {
                seen.push(r);
            }
        });
        if !seen.is_empty() {
            o.primitive.observe_in_run(&o.task, &seen, &mut self.memory);
        }
        cost
    }

    fn assess(&self, theta: &[f64], rollouts: usize, seed: u64, path: &[u64]) -> Assessment {
        let o = self.objective;
        let controller = o
            .primitive
            .controller_after_run(theta, &o.task, &self.memory);
        o.assess_controller(controller, rollouts, seed, path)
    }

    fn learned(&self) -> Vec<crate::primitives::Table> {
        self.objective.primitive.learned_in_run(&self.memory)
    }
}

impl<T, P, const NX: usize, const NU: usize> Objective for Episodic<T, P, NX, NU>
where
    T: Task<NX, NU>,
    P: Primitive<T, NX, NU>,
{
    fn space(&self) -> &ParamSpace {
        &self.space
    }

    fn initial(&self) -> Vec<f64> {
        self.primitive.initial(&self.task)
    }

    fn exploration(&self) -> f64 {
        self.exploration
    }

    fn optimum(&self) -> Option<f64> {
        self.optimum
    }

    fn evaluate(&self, theta: &[f64], noise: &dyn Fn(usize) -> Rng) -> f64 {
        self.episode(self.primitive.controller(theta, &self.task), noise, |_| {})
    }

    fn learning_run(&self) -> Box<dyn LearningRun + '_> {
        Box::new(EpisodicRun {
            objective: self,
            memory: None,
        })
    }

    fn assess(&self, theta: &[f64], rollouts: usize, seed: u64, path: &[u64]) -> Assessment {
        self.assess_controller(
            self.primitive.controller(theta, &self.task),
            rollouts,
            seed,
            path,
        )
    }
}
