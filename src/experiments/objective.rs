//! The objective policy search sees: a task and a primitive, "parameters in, one scalar
//! cost out" (the dmpbbo split of task, task solver and updater), written once for every
//! task and primitive.

use crate::dynamics::Controller;
use crate::planner::PlanError;
use crate::primitives::{Primitive, RunMemory};
use crate::rng::Rng;
use crate::search::ParamSpace;
use crate::tasks::Task;

/// One learning run's evaluator: parameters and noise streams in, the episode's cost out.
pub type RunEvaluator<'a> = Box<dyn FnMut(&[f64], &dyn Fn(usize) -> Rng) -> f64 + 'a>;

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
    /// The evaluator of one learning run: [`Objective::evaluate`] with what the primitive
    /// keeps between the run's episodes (see [`Primitive::controller_in_run`]).
    fn run_evaluator(&self) -> RunEvaluator<'_> {
        Box::new(move |theta, noise| self.evaluate(theta, noise))
    }
    /// A policy judged apart from learning: `rollouts` roll-outs on the evaluation noise
    /// streams of `seed` (the streams `pmp evaluate` uses).
    fn assess(&self, theta: &[f64], rollouts: usize, seed: u64) -> Assessment;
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
    /// there is none).
    fn episode(
        &self,
        controller: Result<Box<dyn Controller<NX, NU>>, PlanError>,
        noise: &dyn Fn(usize) -> Rng,
    ) -> f64 {
        let Ok(controller) = controller else {
            return self.task.failure_cost();
        };
        let total: f64 = (0..self.rollouts)
            .map(|i| self.task.rollout(&*controller, &mut noise(i)).cost.total())
            .sum();
        total / self.rollouts as f64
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
        self.episode(self.primitive.controller(theta, &self.task), noise)
    }

    fn run_evaluator(&self) -> RunEvaluator<'_> {
        let mut memory: RunMemory = None;
        Box::new(move |theta, noise| {
            let controller = self
                .primitive
                .controller_in_run(theta, &self.task, &mut memory);
            self.episode(controller, noise)
        })
    }

    fn assess(&self, theta: &[f64], rollouts: usize, seed: u64) -> Assessment {
        let Ok(controller) = self.primitive.controller(theta, &self.task) else {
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
            &[],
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
