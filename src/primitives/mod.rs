//! Movement primitives: a parameter vector becomes a controller ([`Primitive`]).
//!
//! A PMP's parameters define an intrinsic cost (paper eq. 2-4) that the planner turns
//! into a feedback controller; a DMP's define a desired trajectory that a tracking law
//! follows (paper appendix A). One file per primitive and task says which numbers are
//! learned, their bounds, and how they become a controller; the experiments are written
//! once over [`crate::tasks::Task`] and [`Primitive`].

pub mod via_point_pmp;

pub use via_point_pmp::ViaPointPmp;
pub mod balance_pmp;
pub mod dmp;

pub use dmp::{CentreSpacing, Dmp, DmpConstants};
pub mod via_point_dmp;

pub use via_point_dmp::ViaPointDmp;

pub mod balance_dmp;
pub mod inverse_dynamics;

pub use balance_dmp::BalanceDmp;

use crate::dynamics::Controller;
use crate::planner::{AicoSettings, LinearFeedback, PlanError};
use crate::rng::Rng;
use crate::search::{ParamSpace, StepObjective};
use crate::tasks::{Rollout, Task, ViaPointTask};

/// A movement primitive on task `T` (states `NX`, controls `NU`): its parameter box, its
/// parameters before learning, and parameters to controller for one task instance (the
/// instance carries the start and goal, so the same parameters generalise).
pub trait Primitive<T: Task<NX, NU>, const NX: usize, const NU: usize>: Sync {
    /// The parameter box on `task`.
    fn space(&self, task: &T) -> ParamSpace;
    /// The parameters before learning.
    fn initial(&self, task: &T) -> Vec<f64>;
    /// Parameters to controller; a failed plan is an error (scored by the task's
    /// failure cost when learning).
    fn controller(&self, theta: &[f64], task: &T)
    -> Result<Box<dyn Controller<NX, NU>>, PlanError>;
    /// [`Primitive::controller`] inside a learning run, which keeps `memory` from one
    /// episode to the next (a planner's warm start from the last plan); the default keeps
    /// nothing. A run is sequential, so its results do not depend on the thread count.
    fn controller_in_run(
        &self,
        theta: &[f64],
        task: &T,
        memory: &mut RunMemory,
    ) -> Result<Box<dyn Controller<NX, NU>>, PlanError> {
        let _ = memory;
        self.controller(theta, task)
    }
    /// True when the primitive learns from its run's roll-outs ([`Primitive::observe_in_run`]).
    fn learns_from_rollouts(&self) -> bool {
        false
    }
    /// Takes in one episode's executed roll-outs (PMP-M: the model's data); the default
    /// ignores them.
    fn observe_in_run(&self, task: &T, rollouts: &[Rollout<NX, NU>], memory: &mut RunMemory) {
        let _ = (task, rollouts, memory);
    }
    /// The controller of `theta` with what the run learned (PMP-M: planned on its model),
    /// for judging a run's result; the default is [`Primitive::controller`].
    fn controller_after_run(
        &self,
        theta: &[f64],
        task: &T,
        memory: &RunMemory,
    ) -> Result<Box<dyn Controller<NX, NU>>, PlanError> {
        let _ = memory;
        self.controller(theta, task)
    }
    /// What the run learned besides its parameters, as tables to save beside its policy.
    fn learned_in_run(&self, memory: &RunMemory) -> Vec<Table> {
        let _ = memory;
        Vec::new()
    }
}

/// A table to write as CSV: its header and rows.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Table {
    /// The file's name, without folder.
    pub name: String,
    /// The column names.
    pub header: Vec<String>,
    /// The rows.
    pub rows: Vec<Vec<f64>>,
}

/// What a learning run carries from one episode to the next, the primitive's own.
pub type RunMemory = Option<Box<dyn std::any::Any + Send>>;

/// A primitive whose forcing terms are linear in its weights (a DMP), as step-based
/// search (PI²) needs: the weights are `dofs` blocks of [`Dmp::constants`]`.basis`,
/// followed by parameters PI² leaves fixed (the gains).
pub trait LinearForcing<T: Task<NX, NU>, const NX: usize, const NU: usize>:
    Primitive<T, NX, NU>
{
    /// The DMP behind the forcing terms (its features and activations per step).
    fn dmp(&self) -> &Dmp;
    /// The number of weights (K times the degrees of freedom).
    fn weights(&self) -> usize;
    /// The controller of parameters `theta` whose forcing term at control step `t` has
    /// the weights `weights(t)` instead of `theta`'s.
    fn controller_with<'a>(
        &self,
        theta: &[f64],
        weights: &dyn Fn(usize) -> &'a [f64],
        task: &T,
    ) -> Box<dyn Controller<NX, NU>>;
}

/// PI² on a [`LinearForcing`] primitive: it learns the weights; the parameters after them
/// (the gains) stay at `fixed`. Every episode averages `rollouts` roll-outs.
pub struct ForcingSteps<T, P, const NX: usize, const NU: usize> {
    /// The task.
    pub task: T,
    /// The primitive.
    pub primitive: P,
    /// The parameters PI² does not learn (the gains).
    pub fixed: Vec<f64>,
    /// Roll-outs averaged per episode.
    pub rollouts: usize,
    /// The parameter box (its first [`LinearForcing::weights`] entries bound the weights).
    pub space: ParamSpace,
}

impl<T, P, const NX: usize, const NU: usize> StepObjective for ForcingSteps<T, P, NX, NU>
where
    T: Task<NX, NU>,
    P: LinearForcing<T, NX, NU>,
{
    fn dim(&self) -> usize {
        self.primitive.weights()
    }

    fn steps(&self) -> usize {
        self.task.horizon() - 1
    }

    fn features(&self, t: usize) -> &[f64] {
        self.primitive.dmp().features(t)
    }

    fn activations(&self, t: usize) -> &[f64] {
        self.primitive.dmp().normalised_activations(t)
    }

    fn clamp(&self, theta: &mut [f64]) {
        for (j, v) in theta.iter_mut().enumerate() {
            *v = v.clamp(self.space.lower[j], self.space.upper[j]);
        }
    }

    fn step_costs(
        &self,
        theta: &[f64],
        eps: &[Vec<f64>],
        noise: &dyn Fn(usize) -> Rng,
    ) -> Vec<f64> {
        let perturbed: Vec<Vec<f64>> = eps
            .iter()
            .map(|e| theta.iter().zip(e).map(|(a, b)| a + b).collect())
            .collect();
        let mut full = theta.to_vec();
        full.extend_from_slice(&self.fixed);
        let controller = self.primitive.controller_with(
            &full,
            &|t| perturbed[t.min(perturbed.len() - 1)].as_slice(),
            &self.task,
        );
        let mut out = vec![0.0; self.task.horizon()];
        for r in self.task.rollouts(&*controller, self.rollouts, noise) {
            self.task.add_cost_per_step(&r, &mut out);
        }
        out.iter_mut().for_each(|c| *c /= self.rollouts as f64);
        out
    }
}

/// The via-point PMP (paper section 4.1): 8 parameters planned by AICO with within-phase
/// state weight `kappa`.
#[derive(Clone, Debug, PartialEq)]
pub struct ViaPointPmpPrimitive {
    /// κ.
    pub kappa: f64,
}

impl Primitive<ViaPointTask, 2, 1> for ViaPointPmpPrimitive {
    fn space(&self, _task: &ViaPointTask) -> ParamSpace {
        ViaPointPmp::space()
    }

    fn initial(&self, task: &ViaPointTask) -> Vec<f64> {
        ViaPointPmp::initial(task).theta.to_vec()
    }

    fn controller(
        &self,
        theta: &[f64],
        task: &ViaPointTask,
    ) -> Result<Box<dyn Controller<2, 1>>, PlanError> {
        let plan =
            ViaPointPmp::from_slice(theta).plan(task, self.kappa, &AicoSettings::default())?;
        Ok(Box::new(plan.controller))
    }
}

/// The via-point DMP (Table A1): 10 weights and the PD gains of eq. 7.
#[derive(Clone, Debug, PartialEq)]
pub struct ViaPointDmpPrimitive {
    /// The DMP (its basis over the task's horizon).
    pub dmp: Dmp,
}

impl ViaPointDmpPrimitive {
    /// The DMP of Table A1 over `task`'s horizon.
    pub fn new(task: &ViaPointTask) -> Self {
        Self {
            dmp: ViaPointDmp::dmp(task),
        }
    }
}

impl Primitive<ViaPointTask, 2, 1> for ViaPointDmpPrimitive {
    fn space(&self, _task: &ViaPointTask) -> ParamSpace {
        ViaPointDmp::space(self.dmp.constants.basis)
    }

    fn initial(&self, _task: &ViaPointTask) -> Vec<f64> {
        ViaPointDmp::initial(self.dmp.constants.basis).theta
    }

    fn controller(
        &self,
        theta: &[f64],
        task: &ViaPointTask,
    ) -> Result<Box<dyn Controller<2, 1>>, PlanError> {
        let d = ViaPointDmp {
            theta: theta.to_vec(),
        };
        Ok(Box::new(d.controller(task, &self.dmp, false)))
    }
}

impl LinearForcing<ViaPointTask, 2, 1> for ViaPointDmpPrimitive {
    fn dmp(&self) -> &Dmp {
        &self.dmp
    }

    fn weights(&self) -> usize {
        self.dmp.constants.basis
    }

    fn controller_with<'a>(
        &self,
        theta: &[f64],
        weights: &dyn Fn(usize) -> &'a [f64],
        task: &ViaPointTask,
    ) -> Box<dyn Controller<2, 1>> {
        let desired = self.dmp.rollout_with(task.start, task.target, weights);
        let d = ViaPointDmp {
            theta: theta.to_vec(),
        };
        Box::new(d.tracking(&desired, false, task.dt))
    }
}

/// A via-point policy of either primitive: parameters that become a feedback controller.
#[derive(Clone, Debug, PartialEq)]
pub enum ViaPointPolicy {
    /// A PMP and its within-phase state weight κ: planned by AICO.
    Pmp {
        /// The parameters.
        params: ViaPointPmp,
        /// κ.
        kappa: f64,
    },
    /// A DMP tracked by its PD gains.
    Dmp(ViaPointDmp),
}

impl ViaPointPolicy {
    /// Parameters to controller for `task` (its start and target included, so that the
    /// same policy generalises: the PMP re-plans, the DMP moves its start and goal).
    pub fn controller(&self, task: &ViaPointTask) -> Result<LinearFeedback<2, 1>, PlanError> {
        match self {
            ViaPointPolicy::Pmp { params, kappa } => Ok(params
                .plan(task, *kappa, &AicoSettings::default())?
                .controller),
            ViaPointPolicy::Dmp(d) => Ok(d.controller(task, &ViaPointDmp::dmp(task), false)),
        }
    }

    /// The parameter vector.
    pub fn theta(&self) -> Vec<f64> {
        match self {
            ViaPointPolicy::Pmp { params, .. } => params.theta.to_vec(),
            ViaPointPolicy::Dmp(d) => d.theta.clone(),
        }
    }
}
pub use balance_pmp::{BalancePmp, BalancePmpPrimitive, InitialGuess, held_start};
