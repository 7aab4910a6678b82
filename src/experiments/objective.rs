//! Objectives: a task plus a primitive's parameterisation, seen by policy search as
//! "parameters in, one scalar cost out" (the dmpbbo split of task, task solver, updater).

use crate::planner::AicoSettings;
use crate::primitives::ViaPointPmp;
use crate::rng::Rng;
use crate::search::ParamSpace;
use crate::tasks::ViaPointTask;

/// What policy search optimises.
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
}

/// The via-point task learned with a PMP.
#[derive(Clone, Debug)]
pub struct ViaPointPmpObjective {
    /// The task (its noise included).
    pub task: ViaPointTask,
    /// The PMP's within-phase state weight κ.
    pub kappa: f64,
    /// Roll-outs averaged per evaluation.
    pub rollouts: usize,
    /// Planner settings.
    pub aico: AicoSettings,
    /// The CMA-ES exploration rate (0.1 in the paper).
    pub exploration: f64,
    space: ParamSpace,
    optimum: Option<f64>,
}

impl ViaPointPmpObjective {
    /// The cost of a roll-out whose plan failed.
    pub const FAILURE_COST: f64 = 1e9;

    /// A new objective.
    pub fn new(task: ViaPointTask, kappa: f64, rollouts: usize, exploration: f64) -> Self {
        let optimum = task.optimum().ok().map(|(_, c)| c);
        Self {
            task,
            kappa,
            rollouts,
            aico: AicoSettings::default(),
            exploration,
            space: ViaPointPmp::space(),
            optimum,
        }
    }
}

impl Objective for ViaPointPmpObjective {
    fn space(&self) -> &ParamSpace {
        &self.space
    }

    fn initial(&self) -> Vec<f64> {
        ViaPointPmp::initial(&self.task).theta.to_vec()
    }

    fn exploration(&self) -> f64 {
        self.exploration
    }

    fn optimum(&self) -> Option<f64> {
        self.optimum
    }

    fn evaluate(&self, theta: &[f64], noise: &dyn Fn(usize) -> Rng) -> f64 {
        let pmp = ViaPointPmp::from_slice(theta);
        let Ok(plan) = pmp.plan(&self.task, self.kappa, &self.aico) else {
            return Self::FAILURE_COST;
        };
        let total: f64 = (0..self.rollouts)
            .map(|i| {
                self.task
                    .rollout(&plan.controller, &mut noise(i))
                    .cost
                    .total()
            })
            .sum();
        total / self.rollouts as f64
    }
}
