//! Objectives: a task plus a primitive's parameterisation, seen by policy search as
//! "parameters in, one scalar cost out" (the dmpbbo split of task, task solver, updater),
//! and, for PI², as per-step features and costs.

use super::MethodKind;
use crate::primitives::{Dmp, ViaPointDmp, ViaPointPmp, ViaPointPolicy};
use crate::rng::Rng;
use crate::search::{ParamSpace, StepObjective};
use crate::tasks::ViaPointTask;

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
}

/// A policy's cost over many roll-outs, and how often the robot fell.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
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
    pub source: &'static str,
}

/// The via-point task learned with a PMP or a DMP.
#[derive(Clone, Debug)]
pub struct ViaPointObjective {
    /// The task (its noise included).
    pub task: ViaPointTask,
    /// The primitive.
    pub method: MethodKind,
    /// The PMP's within-phase state weight κ.
    pub kappa: f64,
    /// Roll-outs averaged per evaluation.
    pub rollouts: usize,
    /// The CMA-ES exploration rate (paper: 0.1 for PMPs, 0.05 for DMPs).
    pub exploration: f64,
    space: ParamSpace,
    optimum: Option<f64>,
    dmp: Dmp,
}

impl ViaPointObjective {
    /// The cost of a roll-out whose plan failed.
    pub const FAILURE_COST: f64 = 1e9;

    /// A new objective.
    pub fn new(
        task: ViaPointTask,
        method: MethodKind,
        kappa: f64,
        rollouts: usize,
        exploration: f64,
    ) -> Self {
        let optimum = task.optimum().ok().map(|(_, c)| c);
        let dmp = ViaPointDmp::dmp(&task);
        let space = match method {
            MethodKind::Pmp => ViaPointPmp::space(),
            MethodKind::Dmp => ViaPointDmp::space(dmp.constants.basis),
        };
        Self {
            task,
            method,
            kappa,
            rollouts,
            exploration,
            space,
            optimum,
            dmp,
        }
    }

    /// The policy a parameter vector stands for.
    pub fn policy(&self, theta: &[f64]) -> ViaPointPolicy {
        match self.method {
            MethodKind::Pmp => ViaPointPolicy::Pmp {
                params: ViaPointPmp::from_slice(theta),
                kappa: self.kappa,
            },
            MethodKind::Dmp => ViaPointPolicy::Dmp(ViaPointDmp {
                theta: theta.to_vec(),
            }),
        }
    }

    /// The DMP behind a DMP objective.
    pub fn dmp(&self) -> &Dmp {
        &self.dmp
    }
}

impl Objective for ViaPointObjective {
    fn space(&self) -> &ParamSpace {
        &self.space
    }

    fn initial(&self) -> Vec<f64> {
        match self.method {
            MethodKind::Pmp => ViaPointPmp::initial(&self.task).theta.to_vec(),
            MethodKind::Dmp => ViaPointDmp::initial(self.dmp.constants.basis).theta,
        }
    }

    fn exploration(&self) -> f64 {
        self.exploration
    }

    fn optimum(&self) -> Option<f64> {
        self.optimum
    }

    fn evaluate(&self, theta: &[f64], noise: &dyn Fn(usize) -> Rng) -> f64 {
        let controller = match self.method {
            MethodKind::Dmp => ViaPointDmp {
                theta: theta.to_vec(),
            }
            .controller(&self.task, &self.dmp, false),
            MethodKind::Pmp => match self.policy(theta).controller(&self.task) {
                Ok(c) => c,
                Err(_) => return Self::FAILURE_COST,
            },
        };
        let total: f64 = (0..self.rollouts)
            .map(|i| self.task.rollout(&controller, &mut noise(i)).cost.total())
            .sum();
        total / self.rollouts as f64
    }
}

/// PI² on the via-point DMP: it learns the weights; the gains stay at the values the
/// objective's parameter vector gives them ([`ViaPointDmpSteps::gains`]).
pub struct ViaPointDmpSteps<'a> {
    /// The DMP objective (method DMP).
    pub objective: &'a ViaPointObjective,
    /// The fixed PD gains `(k_pos, k_vel)`.
    pub gains: (f64, f64),
}

impl StepObjective for ViaPointDmpSteps<'_> {
    fn dim(&self) -> usize {
        self.objective.dmp.constants.basis
    }

    fn steps(&self) -> usize {
        self.objective.task.horizon - 1
    }

    fn features(&self, t: usize) -> &[f64] {
        self.objective.dmp.features(t)
    }

    fn activations(&self, t: usize) -> &[f64] {
        self.objective.dmp.normalised_activations(t)
    }

    fn clamp(&self, theta: &mut [f64]) {
        let sp = &self.objective.space;
        for (j, v) in theta.iter_mut().enumerate() {
            *v = v.clamp(sp.lower[j], sp.upper[j]);
        }
    }

    fn step_costs(
        &self,
        theta: &[f64],
        eps: &[Vec<f64>],
        noise: &dyn Fn(usize) -> Rng,
    ) -> Vec<f64> {
        let o = self.objective;
        let task = &o.task;
        let perturbed: Vec<Vec<f64>> = eps
            .iter()
            .map(|e| theta.iter().zip(e).map(|(a, b)| a + b).collect())
            .collect();
        let desired = o.dmp.rollout_with(task.start, task.target, |t| {
            perturbed[t.min(perturbed.len() - 1)].as_slice()
        });
        let mut full = theta.to_vec();
        full.extend([self.gains.0, self.gains.1]);
        let controller = ViaPointDmp { theta: full }.tracking(&desired, false, task.dt);
        let mut out = vec![0.0; task.horizon];
        for i in 0..o.rollouts {
            let r = task.rollout(&controller, &mut noise(i));
            for (t, u) in r.controls.iter().enumerate() {
                out[t] += task.w_control * u[0] * u[0];
            }
            let [target, via, _] = r.cost.values;
            out[task.via_index - 1] += via;
            out[task.horizon - 1] += target;
        }
        out.iter_mut().for_each(|c| *c /= o.rollouts as f64);
        out
    }
}

/// The balancing task learned with a PMP (paper section 4.2).
#[derive(Clone, Debug)]
pub struct BalanceObjective {
    /// The task (its noise and push included).
    pub task: crate::tasks::BalanceTask,
    /// The PMP's within-phase state weight κ.
    pub kappa: f64,
    /// Roll-outs averaged per evaluation.
    pub rollouts: usize,
    /// The CMA-ES exploration rate (0.1 in the paper).
    pub exploration: f64,
    /// The planner's settings.
    pub aico: crate::planner::AicoSettings,
    /// The stiffness of the planner's torque-limit penalty.
    pub stiffness: f64,
    space: ParamSpace,
}

impl BalanceObjective {
    /// The planner settings for the balancing robot: roll-out line search, at most 50
    /// sweeps, converged when the planned trajectory moves less than 1e-3.
    pub fn planner_settings() -> crate::planner::AicoSettings {
        crate::planner::AicoSettings {
            max_sweeps: 50,
            tolerance: 1e-3,
            linearise_on: crate::planner::aico::LinearisationPoint::Rollout,
            ..Default::default()
        }
    }

    /// The torque-limit stiffness used by default.
    pub const STIFFNESS: f64 = 10.0;

    /// A new objective.
    pub fn new(
        task: crate::tasks::BalanceTask,
        kappa: f64,
        rollouts: usize,
        exploration: f64,
    ) -> Self {
        let space = crate::primitives::BalancePmp::space(&task);
        Self {
            task,
            kappa,
            rollouts,
            exploration,
            aico: Self::planner_settings(),
            stiffness: Self::STIFFNESS,
            space,
        }
    }

    /// The objective with the first via-point's velocities fixed at 0 (not learned: 29
    /// parameters instead of 33; `shared/spec/balance.md` asks which works better).
    pub fn with_via_velocities_fixed(mut self) -> Self {
        for j in crate::tasks::balance::JOINTS {
            self.space = self.space.fix(&format!("g1_{j}_vel"), 0.0);
        }
        self
    }

    /// A learned policy judged apart from learning: one plan, `rollouts` roll-outs on the
    /// evaluation noise streams of `seed` (the streams `pmp evaluate` uses).
    pub fn assess(&self, theta: &[f64], rollouts: usize, seed: u64) -> Assessment {
        use crate::rng::{purpose, stream};
        let pmp = crate::primitives::BalancePmp {
            theta: theta.to_vec(),
        };
        let Ok(plan) = pmp.plan(&self.task, self.kappa, self.stiffness, &self.aico) else {
            return Assessment {
                cost_mean: self.failure_cost(),
                cost_std: 0.0,
                falls: rollouts,
                rollouts,
                source: "search mean",
            };
        };
        let runs: Vec<(f64, bool)> = (0..rollouts)
            .map(|i| {
                let r = self.task.rollout(
                    |k, x| plan.controller.control(k, x),
                    &mut stream(seed, &[purpose::EVAL_NOISE, i as u64]),
                );
                (r.cost.total(), r.fallen)
            })
            .collect();
        let costs: Vec<f64> = runs.iter().map(|r| r.0).collect();
        let (cost_mean, cost_std) = crate::output::mean_std(&costs);
        Assessment {
            cost_mean,
            cost_std,
            falls: runs.iter().filter(|r| r.1).count(),
            rollouts,
            source: "search mean",
        }
    }

    /// The cost of an episode whose plan failed: a fall at the first step.
    pub fn failure_cost(&self) -> f64 {
        self.task.w_fall * ((self.task.horizon - 1) as f64).powi(2)
    }
}

impl Objective for BalanceObjective {
    fn space(&self) -> &ParamSpace {
        &self.space
    }

    fn initial(&self) -> Vec<f64> {
        let mut theta = crate::primitives::BalancePmp::initial(&self.task).theta;
        // Fixed parameters keep their value.
        for (i, v) in theta.iter_mut().enumerate() {
            if self.space.lower[i] == self.space.upper[i] {
                *v = self.space.lower[i];
            }
        }
        theta
    }

    fn exploration(&self) -> f64 {
        self.exploration
    }

    fn optimum(&self) -> Option<f64> {
        None
    }

    fn evaluate(&self, theta: &[f64], noise: &dyn Fn(usize) -> Rng) -> f64 {
        let pmp = crate::primitives::BalancePmp {
            theta: theta.to_vec(),
        };
        let Ok(plan) = pmp.plan(&self.task, self.kappa, self.stiffness, &self.aico) else {
            return self.failure_cost();
        };
        let total: f64 = (0..self.rollouts)
            .map(|i| {
                self.task
                    .rollout(|k, x| plan.controller.control(k, x), &mut noise(i))
                    .cost
                    .total()
            })
            .sum();
        total / self.rollouts as f64
    }
}
