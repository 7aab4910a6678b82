//! The learned robot model checked against the analytic one (issue "PMP-M"): one-step
//! predictions of q̈ and the planner's Jacobians on held-out roll-outs as the buffer
//! grows, and the plan of one PMP on either model.

use crate::dynamics::lwr::{LearnedRobot, LwrSettings, RobotLwr, SearchKind};
use crate::dynamics::{ContinuousDynamics, Dynamics};
use crate::primitives::BalancePmp;
use crate::primitives::balance_pmp::{BalancePmpPrimitive, TorqueLimits};
use crate::rng::stream;
use crate::tasks::Task;
use crate::tasks::balance::{BalanceRollout, BalanceTask};
use anyhow::{Result, anyhow};
use serde::{Deserialize, Serialize};

/// The stream family of the model check's roll-outs.
const MODEL_DATA: u64 = 11;

/// Roll-outs of the kind a learning run executes: roll-out `i` is pushed with a force
/// drawn uniformly from `[-|F|, |F|]` and balanced by the hand-set upright PMP planned
/// (analytic model) for that push, under the task's torque noise.
pub fn robot_data(task: &BalanceTask, n: usize, seed: u64, family: u64) -> Vec<BalanceRollout> {
    let pmp = BalancePmp::upright_example(task);
    let prim = BalancePmpPrimitive::new(0.1);
    (0..n)
        .map(|i| {
            let mut rng = stream(seed, &[MODEL_DATA, family, i as u64]);
            let pushed = BalanceTask {
                force: task.force.abs() * (2.0 * rng.uniform() - 1.0),
                ..task.clone()
            };
            match prim.plan(&pmp.theta, &pushed) {
                Ok(plan) => pushed.rollout(&plan.controller, &mut rng),
                Err(_) => pushed.rollout(&|_: usize, _: &_| Default::default(), &mut rng),
            }
        })
        .collect()
}

/// A model of `points` transitions (the newest of `data`'s, in order).
pub fn model_from(
    data: &[BalanceRollout],
    points: usize,
    settings: &LwrSettings,
    dt: f64,
) -> Result<LearnedRobot> {
    let mut lwr = RobotLwr::new(LwrSettings {
        capacity: points.max(1),
        ..settings.clone()
    })
    .map_err(|e| anyhow!(e))?;
    for r in data {
        lwr.push_trajectory(&r.states, &r.controls, dt);
    }
    lwr.reindex();
    Ok(LearnedRobot::new(lwr, dt))
}

/// One line of the accuracy table.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AccuracyRow {
    /// Points in the buffer.
    pub points: usize,
    /// The neighbour search.
    pub search: SearchKind,
    /// Points per fit.
    pub neighbours: usize,
    /// RMS error of q̈ over the test transitions, relative to the RMS of the true q̈.
    pub accel_rel_rmse: f64,
    /// Median over test transitions of `‖∂q̈/∂x − true‖_F / ‖true‖_F`.
    pub d_state_rel_err: f64,
    /// The same for `∂q̈/∂u`.
    pub d_control_rel_err: f64,
    /// Test transitions whose fit widened the kernel.
    pub widened_fraction: f64,
    /// Mean time of one fit (µs).
    pub fit_us: f64,
}

/// The model's one-step predictions against the analytic robot on `test`'s transitions
/// (the true q̈ at the state and the commanded torque).
pub fn accuracy(model: &LearnedRobot, task: &BalanceTask, test: &[BalanceRollout]) -> AccuracyRow {
    let robot = &task.robot;
    let (mut err2, mut truth2, mut widened, mut n) = (0.0, 0.0, 0, 0usize);
    let (mut ds, mut du) = (Vec::new(), Vec::new());
    let mut scratch = Vec::new();
    let started = std::time::Instant::now();
    for r in test {
        for (x, u) in r.states.iter().zip(&r.commands) {
            let fit = model.lwr.fit_with(x, u, &mut scratch);
            let xdot = robot.xdot(x, u);
            let (fx, fu) = robot.jacobians(x, u);
            let a_true = xdot.fixed_rows::<4>(4);
            err2 += (fit.accel - a_true).norm_squared();
            truth2 += a_true.norm_squared();
            let ax = fx.fixed_rows::<4>(4);
            let au = fu.fixed_rows::<4>(4);
            ds.push((fit.d_state - ax).norm() / ax.norm());
            du.push((fit.d_control - au).norm() / au.norm());
            widened += usize::from(fit.widenings > 0);
            n += 1;
        }
    }
    let elapsed = started.elapsed().as_secs_f64();
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let s = model.lwr.settings();
    AccuracyRow {
        points: model.lwr.len(),
        search: s.search,
        neighbours: s.neighbours,
        accel_rel_rmse: (err2 / truth2).sqrt(),
        d_state_rel_err: median(&mut ds),
        d_control_rel_err: median(&mut du),
        widened_fraction: widened as f64 / n.max(1) as f64,
        fit_us: 1e6 * elapsed / n.max(1) as f64,
    }
}

/// One PMP planned on the analytic and on a learned model, then run on the true robot.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PlanComparison {
    /// Which model.
    pub model: String,
    /// The plan's intrinsic cost on its own model.
    pub plan_cost: f64,
    /// Sweeps.
    pub sweeps: usize,
    /// Whether it converged.
    pub converged: bool,
    /// Mean extrinsic cost of its controller over noisy roll-outs on the true robot.
    pub cost_mean: f64,
    /// Those roll-outs that fell.
    pub falls: usize,
    /// Roll-outs.
    pub rollouts: usize,
}

/// The upright PMP planned on `model` (or the analytic one with `None`) and judged over
/// `rollouts` evaluation roll-outs of seed `seed`.
pub fn compare_plan(
    task: &BalanceTask,
    model: Option<&LearnedRobot>,
    rollouts: usize,
    seed: u64,
) -> Result<PlanComparison> {
    let pmp = BalancePmp::upright_example(task);
    let prim = BalancePmpPrimitive::new(0.1);
    let plan = match model {
        Some(m) => pmp.plan_on(m, task, 0.1, TorqueLimits::Hard, &prim.aico),
        None => pmp.plan(task, 0.1, TorqueLimits::Hard, &prim.aico),
    }?;
    let runs = super::rollouts::rollouts(task, &plan.controller, rollouts, seed, &[]);
    let summary = super::rollouts::CostSummary::of(&runs);
    Ok(PlanComparison {
        model: model.map_or("analytic".into(), |m| {
            format!("LWR, {} points", m.lwr.len())
        }),
        plan_cost: plan.cost,
        sweeps: plan.sweeps,
        converged: plan.converged,
        cost_mean: summary.cost_mean,
        falls: summary.fallen,
        rollouts,
    })
}

/// A model's discrete step against the true robot's over one control step (for tests).
pub fn step_error(model: &LearnedRobot, task: &BalanceTask, r: &BalanceRollout) -> f64 {
    let plant = task.plant();
    r.states
        .iter()
        .zip(&r.commands)
        .map(|(x, u)| (model.step(x, u) - plant.step(x, u)).norm())
        .fold(0.0, f64::max)
}
