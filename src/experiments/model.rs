//! The learned robot model checked against the analytic one (issue "PMP-M"): one-step
//! predictions of q̈ and the planner's Jacobians on held-out roll-outs as the buffer
//! grows, and the plan of one PMP on either model.

use crate::dynamics::Dynamics;
use crate::dynamics::lwr::{LearnedRobot, LwrSettings, RobotLwr, SearchKind};
use crate::primitives::BalancePmp;
use crate::primitives::balance_pmp::{BalancePmpPrimitive, TorqueLimits, TorqueSignal};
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

/// A model of `points` transitions (the newest of `data`'s, in order), its torques the
/// roll-outs' `torques` ones.
pub fn model_from(
    data: &[BalanceRollout],
    torques: TorqueSignal,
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
        lwr.push_trajectory(&r.states, torques.of(r), dt);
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
    /// [`AccuracyRow::accel_rel_rmse`] over the first second after the push only (the
    /// recovery; the rest of a roll-out is spent near rest, where the data are dense).
    #[serde(default)]
    pub accel_rel_rmse_recovery: f64,
    /// [`AccuracyRow::d_state_rel_err`] over the first second after the push only.
    #[serde(default)]
    pub d_state_rel_err_recovery: f64,
    /// How far a fit's data lie, in the kernel's bandwidths: the medians over the test
    /// transitions of the nearest and the farthest of its neighbours, over whole roll-outs
    /// and over their first second.
    #[serde(default)]
    pub neighbour_distance: [f64; 4],
    /// Median over test transitions of `‖∂q̈/∂x − true‖_F / ‖true‖_F`.
    pub d_state_rel_err: f64,
    /// The same for `∂q̈/∂u`.
    pub d_control_rel_err: f64,
    /// Test transitions whose fit widened the kernel.
    pub widened_fraction: f64,
    /// Mean time of one fit (µs).
    pub fit_us: f64,
}

/// The model's one-step predictions against the true robot on `test`'s transitions, at
/// each state and its applied torque. What the model learns is the mean acceleration over
/// a control step, so the truth is the simulator's: `(q̇_{t+1} − q̇_t) / Δt` of one exact
/// step, and its derivatives from the step's exact Jacobian (the planner's Jacobians are
/// these, scaled by Δt). The instantaneous `∂q̈/∂q̇` differs from the step's by about
/// `½Δt ∂q̈/∂q`, a large part of its small entries.
pub fn accuracy(model: &LearnedRobot, task: &BalanceTask, test: &[BalanceRollout]) -> AccuracyRow {
    let plant = task.plant();
    let dt = task.dt;
    let (mut err2, mut truth2, mut widened, mut n) = (0.0, 0.0, 0, 0usize);
    let (mut ds, mut du) = (Vec::new(), Vec::new());
    let recovery = (1.0 / dt).round() as usize;
    let (mut err2_r, mut truth2_r, mut ds_r) = (0.0, 0.0, Vec::new());
    let mut reach: [Vec<f64>; 4] = Default::default();
    let mut scratch = Vec::new();
    let mut elapsed = 0.0;
    for r in test {
        for (k, (x, u)) in r.states.iter().zip(&r.controls).enumerate() {
            let started = std::time::Instant::now();
            let fit = model.lwr.fit_with(x, u, &mut scratch);
            elapsed += started.elapsed().as_secs_f64();
            let d2 = scratch.iter().map(|p| p.1);
            let near = d2.clone().fold(f64::INFINITY, f64::min).sqrt();
            let far = d2.fold(0.0, f64::max).sqrt();
            reach[0].push(near);
            reach[1].push(far);
            let lin = plant.linearise(x, u);
            let a_true = (lin.next.fixed_rows::<4>(4) - x.fixed_rows::<4>(4)) / dt;
            let e2 = (fit.accel - a_true).norm_squared();
            err2 += e2;
            truth2 += a_true.norm_squared();
            let mut ax = lin.a_mat.fixed_rows::<4>(4).into_owned();
            for j in 0..4 {
                ax[(j, 4 + j)] -= 1.0;
            }
            let ax = ax / dt;
            let au = lin.b_mat.fixed_rows::<4>(4) / dt;
            let d_state_err = (fit.d_state - ax).norm() / ax.norm();
            ds.push(d_state_err);
            if k < recovery {
                err2_r += e2;
                truth2_r += a_true.norm_squared();
                ds_r.push(d_state_err);
                reach[2].push(near);
                reach[3].push(far);
            }
            du.push((fit.d_control - au).norm() / au.norm());
            widened += usize::from(fit.widening > 1.0);
            n += 1;
        }
    }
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
        accel_rel_rmse_recovery: (err2_r / truth2_r).sqrt(),
        d_state_rel_err_recovery: median(&mut ds_r),
        neighbour_distance: reach.map(|mut v| median(&mut v)),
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
    /// On a learned model: the lowest log data density `L` along the planned mean.
    #[serde(default)]
    pub lowest_log_support: Option<f64>,
    /// Why the planner failed on this model, if it did (then nothing was rolled out).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failed: Option<String>,
}

/// The model a plan of the model check is made on.
#[derive(Clone, Copy)]
pub enum PlanModel<'a> {
    /// The analytic robot.
    Analytic,
    /// The learned model.
    Learned(&'a LearnedRobot),
    /// The analytic robot's steps with the learned model's Jacobians (a diagnostic).
    LearnedJacobians(&'a LearnedRobot),
    /// The learned model's steps with the analytic robot's Jacobians (a diagnostic).
    LearnedSteps(&'a LearnedRobot),
}

/// Where a plan of the model check starts.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum PlanStart {
    /// The held start, as every plan of the task does.
    Held,
    /// The analytic model's plan (its mean and controls).
    AnalyticPlan,
}

/// The upright PMP planned on `model` from `start`, on a learned one with `support = (λ,
/// L_0)` paying for leaving the model's data ([`crate::planner::Supported`]), and judged
/// over `rollouts` evaluation roll-outs of seed `seed` on the true robot.
pub fn compare_plan(
    task: &BalanceTask,
    model: PlanModel,
    start: PlanStart,
    support: Option<(f64, f64)>,
    rollouts: usize,
    seed: u64,
) -> Result<PlanComparison> {
    use crate::dynamics::{Dynamics, Mixed};
    use crate::primitives::balance_pmp::plan_constrained_on;
    let pmp = BalancePmp::upright_example(task);
    let prim = BalancePmpPrimitive::new(0.1);
    let analytic = task.planning_model();
    let n = |m: &LearnedRobot| m.lwr.len();
    let (learned, label) = match model {
        PlanModel::Analytic => (None, "analytic".to_string()),
        PlanModel::Learned(m) => (Some(m), format!("LWR, {} points", n(m))),
        PlanModel::LearnedJacobians(m) => (
            Some(m),
            format!("analytic steps, Jacobians of LWR with {} points", n(m)),
        ),
        PlanModel::LearnedSteps(m) => (
            Some(m),
            format!("steps of LWR with {} points, analytic Jacobians", n(m)),
        ),
    };
    let (init, controls) = match start {
        PlanStart::Held => crate::primitives::held_start(task),
        PlanStart::AnalyticPlan => {
            let a = pmp.plan(task, 0.1, TorqueLimits::Hard, &prim.aico)?;
            (a.mean, a.controls)
        }
    };
    let (steps_of, jacobians_of): (&dyn Dynamics<8, 4>, &dyn Dynamics<8, 4>) = match model {
        PlanModel::Analytic => (&analytic, &analytic),
        PlanModel::Learned(m) => (m, m),
        PlanModel::LearnedJacobians(m) => (&analytic, m),
        PlanModel::LearnedSteps(m) => (m, &analytic),
    };
    let on = Mixed {
        step: steps_of,
        jacobians: jacobians_of,
    };
    let (limits, aico) = (TorqueLimits::Hard, &prim.aico);
    let plan = match (model, support) {
        (PlanModel::Analytic, _) if start == PlanStart::Held => pmp.plan(task, 0.1, limits, aico),
        (PlanModel::Learned(m), Some((weight, log_min))) => {
            let cost = crate::planner::Supported {
                inner: pmp.cost(task, 0.1),
                support: m,
                weight,
                log_min,
            };
            plan_constrained_on(&on, task, cost, limits, aico, &init, &controls, false)
        }
        _ => {
            let cost = pmp.cost(task, 0.1);
            plan_constrained_on(&on, task, cost, limits, aico, &init, &controls, false)
        }
    };
    let label = match start {
        PlanStart::Held => label,
        PlanStart::AnalyticPlan => format!("{label}, started from the analytic plan"),
    };
    let label = match support {
        Some((w, l)) if learned.is_some() => {
            format!("{label}, paying {w} (L0 - L)^2 below L0 = {l} to stay in its data")
        }
        _ => label,
    };
    // The analytic plan must succeed; on a learned model a failure is a finding.
    let plan = match (plan, learned) {
        (Ok(plan), _) => plan,
        (Err(e), None) => return Err(e.into()),
        (Err(e), Some(_)) => {
            return Ok(PlanComparison {
                model: label,
                plan_cost: f64::NAN,
                sweeps: 0,
                converged: false,
                cost_mean: f64::NAN,
                falls: 0,
                rollouts: 0,
                lowest_log_support: None,
                failed: Some(e.to_string()),
            });
        }
    };
    let runs = super::rollouts::rollouts(task, &plan.controller, rollouts, seed, &[]);
    let summary = super::rollouts::CostSummary::of(&runs);
    // The plan's lowest data density along its mean (how far it left the data).
    let lowest = learned.map(|m| {
        use crate::dynamics::DataSupport;
        plan.mean
            .iter()
            .map(|x| m.log_support(x).0)
            .fold(f64::INFINITY, f64::min)
    });
    Ok(PlanComparison {
        model: label,
        plan_cost: plan.cost,
        sweeps: plan.sweeps,
        converged: plan.converged,
        cost_mean: summary.cost_mean,
        falls: summary.fallen,
        rollouts,
        lowest_log_support: lowest,
        failed: None,
    })
}

/// Settings of the model check (`pmp model`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelCheckSettings {
    /// Buffer sizes to check.
    pub points: Vec<usize>,
    /// Roll-outs of training data (each at most T − 1 points).
    pub train_rollouts: usize,
    /// Held-out roll-outs.
    pub test_rollouts: usize,
    /// Roll-outs judging each plan on the true robot.
    pub plan_rollouts: usize,
    /// The regression (its `capacity` is set by `points`).
    pub lwr: LwrSettings,
    /// The seed.
    pub seed: u64,
    /// The plan on the densest model once more, paying `λ (L_0 − L)²` for leaving its
    /// data: `[λ, L_0]` (`None`: not made).
    pub support: Option<(f64, f64)>,
}

impl Default for ModelCheckSettings {
    fn default() -> Self {
        Self {
            points: vec![1_000, 10_000, 100_000],
            train_rollouts: 210,
            test_rollouts: 10,
            plan_rollouts: 100,
            lwr: LwrSettings {
                neighbours: 64,
                ..Default::default()
            },
            seed: 1,
            support: Some((1.0, 2.0)),
        }
    }
}

/// One line of the accuracy table with the torque signal its data recorded.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SignalRow {
    /// `measured` or `commanded`.
    pub torques: String,
    /// The accuracy.
    #[serde(flatten)]
    pub row: AccuracyRow,
}

/// What `pmp model` finds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ModelCheck {
    /// Accuracy per buffer size, neighbour search and torque signal.
    pub accuracy: Vec<SignalRow>,
    /// The upright PMP planned on the analytic model and on the densest learned one.
    pub plans: Vec<PlanComparison>,
}

/// The model check: data from [`robot_data`], accuracy on held-out roll-outs for every
/// size, search and torque signal, and the upright PMP planned on the densest model.
pub fn check(task: &BalanceTask, s: &ModelCheckSettings) -> Result<ModelCheck> {
    s.lwr.validate().map_err(anyhow::Error::msg)?;
    if s.points.is_empty() || s.points.iter().any(|&p| p == 0 || p > 10_000_000) {
        anyhow::bail!("model check points must be in 1..=10000000");
    }
    if s.train_rollouts == 0 || s.test_rollouts == 0 || s.train_rollouts > 100_000 {
        anyhow::bail!("model check needs 1..=100000 training and at least 1 test roll-out");
    }
    let train = robot_data(task, s.train_rollouts, s.seed, 0);
    let test = robot_data(task, s.test_rollouts, s.seed, 1);
    let mut rows = Vec::new();
    for &points in &s.points {
        for (name, torques) in [
            ("measured", TorqueSignal::Measured),
            ("commanded", TorqueSignal::Commanded),
        ] {
            for search in [SearchKind::Exhaustive, SearchKind::KdTree] {
                if torques == TorqueSignal::Commanded && search == SearchKind::Exhaustive {
                    continue;
                }
                let lwr = LwrSettings {
                    search,
                    ..s.lwr.clone()
                };
                let model = model_from(&train, torques, points, &lwr, task.dt)?;
                rows.push(SignalRow {
                    torques: name.into(),
                    row: accuracy(&model, task, &test),
                });
            }
        }
    }
    let densest = *s.points.iter().max().expect("non-empty");
    let model = model_from(&train, TorqueSignal::Measured, densest, &s.lwr, task.dt)?;
    // On the analytic model, on the learned one, and, to tell which half of the learned
    // model makes its plans fail, on its Jacobians with the analytic steps and on its
    // steps with the analytic Jacobians, from the held start and from the analytic plan.
    let (held, warm) = (PlanStart::Held, PlanStart::AnalyticPlan);
    let mut plans = Vec::new();
    for (on, start) in [
        (PlanModel::Analytic, held),
        (PlanModel::Learned(&model), held),
        (PlanModel::Learned(&model), warm),
        (PlanModel::LearnedJacobians(&model), held),
        (PlanModel::LearnedJacobians(&model), warm),
        (PlanModel::LearnedSteps(&model), held),
        (PlanModel::LearnedSteps(&model), warm),
    ] {
        plans.push(compare_plan(
            task,
            on,
            start,
            None,
            s.plan_rollouts,
            s.seed,
        )?);
    }
    if let Some(support) = s.support {
        let on = PlanModel::Learned(&model);
        let rows = s.plan_rollouts;
        plans.push(compare_plan(task, on, held, Some(support), rows, s.seed)?);
    }
    Ok(ModelCheck {
        accuracy: rows,
        plans,
    })
}

/// Writes the model check: `model_accuracy.csv`, `plan_on_model.csv`, the figure
/// `model_accuracy.png` and `summary.json`.
pub fn write_check(
    check: &ModelCheck,
    dir: &crate::output::OutDir,
    provenance: &super::Provenance,
) -> Result<()> {
    use crate::output::num;
    use crate::output::plot::{Axes, Band, lines};
    dir.write_csv(
        "model_accuracy.csv",
        &[
            "torques",
            "points",
            "search",
            "neighbours",
            "accel_rel_rmse",
            "accel_rel_rmse_first_second",
            "d_state_rel_err_first_second",
            "nearest_distance",
            "farthest_neighbour_distance",
            "nearest_distance_first_second",
            "farthest_neighbour_distance_first_second",
            "d_state_rel_err",
            "d_control_rel_err",
            "widened_fraction",
            "fit_us",
        ],
        check.accuracy.iter().map(|r| {
            vec![
                r.torques.clone(),
                r.row.points.to_string(),
                format!("{:?}", r.row.search),
                r.row.neighbours.to_string(),
                num(r.row.accel_rel_rmse),
                num(r.row.accel_rel_rmse_recovery),
                num(r.row.d_state_rel_err_recovery),
                num(r.row.neighbour_distance[0]),
                num(r.row.neighbour_distance[1]),
                num(r.row.neighbour_distance[2]),
                num(r.row.neighbour_distance[3]),
                num(r.row.d_state_rel_err),
                num(r.row.d_control_rel_err),
                num(r.row.widened_fraction),
                num(r.row.fit_us),
            ]
        }),
    )?;
    dir.write_csv(
        "plan_on_model.csv",
        &[
            "model",
            "plan_cost",
            "sweeps",
            "converged",
            "cost_mean",
            "falls",
            "rollouts",
            "lowest_log_support",
            "failed",
        ],
        check.plans.iter().map(|p| {
            vec![
                p.model.clone(),
                num(p.plan_cost),
                p.sweeps.to_string(),
                p.converged.to_string(),
                num(p.cost_mean),
                p.falls.to_string(),
                p.rollouts.to_string(),
                p.lowest_log_support.map_or(String::new(), num),
                p.failed.clone().unwrap_or_default(),
            ]
        }),
    )?;
    let mut bands = Vec::new();
    for torques in ["measured", "commanded"] {
        let rows: Vec<&AccuracyRow> = check
            .accuracy
            .iter()
            .filter(|r| r.torques == torques && r.row.search == SearchKind::KdTree)
            .map(|r| &r.row)
            .collect();
        let x: Vec<f64> = rows.iter().map(|r| r.points as f64).collect();
        for (what, get) in [
            (
                "q̈",
                (|r: &AccuracyRow| r.accel_rel_rmse) as fn(&AccuracyRow) -> f64,
            ),
            ("∂q̈/∂x", |r: &AccuracyRow| r.d_state_rel_err),
            ("∂q̈/∂u", |r: &AccuracyRow| r.d_control_rel_err),
        ] {
            bands.push(Band {
                label: format!("{what}, {torques} torques"),
                x: x.clone(),
                y: rows.iter().map(|r| get(r)).collect(),
                spread: None,
                reference: false,
            });
        }
    }
    dir.write_png("model_accuracy.png", |p| {
        lines(
            p,
            &Axes {
                title: "LWR model against the analytic robot (held-out roll-outs)".into(),
                x_label: "points in the buffer".into(),
                y_label: "relative error".into(),
                log_y: true,
                log_x: true,
                y_range: None,
            },
            &bands,
            &[],
            &[],
        )
    })?;
    #[derive(Serialize)]
    struct Out<'a> {
        provenance: &'a super::Provenance,
        #[serde(flatten)]
        check: &'a ModelCheck,
    }
    dir.write_json("summary.json", &Out { provenance, check })?;
    Ok(())
}

/// The `summary.json` of the training that saved the model file `path` (two folders up),
/// if there is one.
fn training_of(path: &std::path::Path) -> Result<Option<(std::path::PathBuf, serde_json::Value)>> {
    use anyhow::Context;
    let Some(p) = path
        .parent()
        .and_then(|p| p.parent())
        .map(|p| p.join("summary.json"))
        .filter(|p| p.exists())
    else {
        return Ok(None);
    };
    let text = super::read_text(&p, 1 << 28, "summary")?;
    let v = serde_json::from_str(&text).with_context(|| format!("malformed {}", p.display()))?;
    Ok(Some((p, v)))
}

/// The trust region of the run that saved the model file `path` (`run_XX_model.csv`): its
/// reference `run_XX_reference.csv` beside it and `λ_u` from the training's summary;
/// `None` for a run without one.
pub fn load_trust_region(
    path: &std::path::Path,
    task: &BalanceTask,
) -> Result<Option<crate::primitives::balance_pmp::TrustRegion>> {
    use anyhow::Context;
    let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
        return Ok(None);
    };
    let Some(stem) = name.strip_suffix("_model.csv") else {
        return Ok(None);
    };
    let reference = path.with_file_name(format!("{stem}_reference.csv"));
    if !reference.exists() {
        return Ok(None);
    }
    let training = training_of(path)?;
    let weight = match &training {
        Some((p, v)) => match v.pointer("/settings/model_learning/imitation") {
            Some(w) => w
                .as_f64()
                .filter(|w| w.is_finite() && *w >= 0.0)
                .ok_or_else(|| anyhow!("bad model_learning imitation in {}", p.display()))?,
            None => 0.0,
        },
        None => 0.0,
    };
    let tracking = match &training {
        Some((p, v)) => match v.pointer("/settings/model_learning/tracking") {
            Some(w) => serde_json::from_value::<[f64; 2]>(w.clone())
                .ok()
                .filter(|w| w.iter().all(|w| w.is_finite() && *w >= 0.0))
                .ok_or_else(|| anyhow!("bad model_learning tracking in {}", p.display()))?,
            None => [0.0, 0.0],
        },
        None => [0.0, 0.0],
    };
    let bad = || {
        anyhow!(
            "{} is not a reference file: expected {} rows of 12 finite numbers (state, torque)",
            reference.display(),
            task.horizon
        )
    };
    let mut reader = csv::Reader::from_path(&reference)
        .with_context(|| format!("cannot read {}", reference.display()))?;
    let (mut states, mut controls) = (Vec::new(), Vec::new());
    for rec in reader.records() {
        let rec = rec.map_err(|_| bad())?;
        let v: Vec<f64> = rec
            .iter()
            .map(|s| s.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| bad())?;
        if v.len() != 12 || !v.iter().all(|x| x.is_finite()) || states.len() >= task.horizon {
            return Err(bad());
        }
        states.push(nalgebra::SVector::<f64, 8>::from_column_slice(&v[0..8]));
        controls.push(nalgebra::SVector::<f64, 4>::from_column_slice(&v[8..12]));
    }
    if states.len() != task.horizon {
        return Err(bad());
    }
    controls.pop();
    Ok(Some(crate::primitives::balance_pmp::TrustRegion {
        states,
        controls,
        weight,
        tracking,
    }))
}

/// Reads a model a PMP-M training saved (`models/run_XX_model.csv`: the state, torque and
/// acceleration of every point, oldest first), with the regression settings of that
/// training (its `summary.json` two folders up) or, without one, the defaults.
pub fn load_model(path: &std::path::Path, dt: f64) -> Result<LearnedRobot> {
    use anyhow::Context;
    let settings = match training_of(path)? {
        Some((p, v)) => match v.pointer("/settings/model_learning/lwr") {
            Some(l) => serde_json::from_value(l.clone())
                .with_context(|| format!("bad model_learning settings in {}", p.display()))?,
            None => LwrSettings::default(),
        },
        None => LwrSettings::default(),
    };
    let meta =
        std::fs::metadata(path).with_context(|| format!("cannot read {}", path.display()))?;
    if !meta.is_file() || meta.len() > 1 << 30 {
        anyhow::bail!("{} is not a model file (at most 1 GiB)", path.display());
    }
    let mut reader =
        csv::Reader::from_path(path).with_context(|| format!("cannot read {}", path.display()))?;
    let header = reader
        .headers()
        .with_context(|| format!("malformed model {}", path.display()))?
        .clone();
    if header.len() != 16 || header.get(0) != Some("arm") {
        anyhow::bail!(
            "{} is not a model file: expected the 16 columns arm..ankle, velocities, torques, accelerations",
            path.display()
        );
    }
    let mut lwr = RobotLwr::new(settings).map_err(|e| anyhow!(e))?;
    for (line, rec) in reader.records().enumerate() {
        let rec = rec.with_context(|| format!("malformed model {}", path.display()))?;
        let v: Vec<f64> = rec
            .iter()
            .map(|s| s.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .ok()
            .filter(|v: &Vec<f64>| v.len() == 16 && v.iter().all(|x| x.is_finite()))
            .ok_or_else(|| {
                anyhow!(
                    "{} line {}: expected 16 finite numbers",
                    path.display(),
                    line + 2
                )
            })?;
        lwr.push(crate::dynamics::lwr::Sample {
            x: nalgebra::SVector::from_column_slice(&v[0..8]),
            u: nalgebra::SVector::from_column_slice(&v[8..12]),
            accel: nalgebra::SVector::from_column_slice(&v[12..16]),
        });
    }
    if lwr.is_empty() {
        anyhow::bail!("{} holds no data", path.display());
    }
    lwr.reindex();
    Ok(LearnedRobot::new(lwr, dt))
}
