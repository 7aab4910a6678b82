//! The balancing task's experiments (paper section 4.2): `evaluate`, `plan` and
//! `generalize` for a learned PMP, with the pictures of Figures 7, 8, 10, 11 and 14.

use super::policy::PolicyFile;
use super::simulate::write_trajectory;
use super::{MethodKind, Provenance, TaskKind};
use crate::dynamics::Controller;
use crate::output::{OutDir, mean_std, num, plot};
use crate::planner::{AicoSettings, Plan};
use crate::planner::{CostSum, ViaPointCost};
use crate::primitives::balance_pmp::{
    MAX_PHASES, Replanning, Weighted, extrinsic_stage_cost, plan_sum_on,
};
use crate::primitives::{BalanceDmp, BalancePmp, BalancePmpPrimitive, Primitive};
use crate::rng::{self, purpose};
use crate::tasks::Task;
use crate::tasks::balance::{BalanceRollout, BalanceTask, COST_LABELS, JOINTS};
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Where `train --task balance` leaves its best PMP, the default policy elsewhere.
pub const DEFAULT_POLICY: &str = "results/train-balance-pmp-cma/best_policy.json";
/// Where `train --task balance --method dmp` leaves its best DMP.
pub const DEFAULT_DMP_POLICY: &str = "results/train-balance-dmp-cma/best_policy.json";

/// The default policy file of a method.
pub fn default_policy(method: MethodKind) -> &'static str {
    match method {
        MethodKind::Pmp => DEFAULT_POLICY,
        MethodKind::Dmp => DEFAULT_DMP_POLICY,
    }
}

/// A learned balancing policy of either primitive.
#[derive(Clone, Debug, PartialEq)]
pub enum BalancePolicy {
    /// A PMP and its within-phase weight κ.
    Pmp {
        /// The parameters.
        pmp: BalancePmp,
        /// κ.
        kappa: f64,
        /// The learned model it plans on (`None`: the analytic one).
        model: Option<SharedModel>,
        /// Other PMPs whose intrinsic costs are added to its own, weighted (`--with`).
        with: Vec<Weighted>,
        /// Re-plan from the measured state every this many steps (`None`: plan once).
        replan_every: Option<usize>,
    },
    /// A DMP's 48 parameters.
    Dmp {
        /// The parameters.
        theta: Vec<f64>,
    },
}

impl BalancePolicy {
    /// Reads a policy file of `method`, checked against its parameter box on `task`.
    pub fn load(method: MethodKind, path: &str, task: &BalanceTask) -> Result<Self> {
        let p = Path::new(path);
        if path == default_policy(method) && !p.exists() {
            bail!(
                "no policy at {path}: run `pmp train --task balance --method {method}` first, or name another policy file"
            );
        }
        Ok(match method {
            MethodKind::Pmp => {
                let (pmp, kappa) = load_policy(path, task)?;
                Self::Pmp {
                    pmp,
                    kappa,
                    model: None,
                    with: vec![],
                    replan_every: None,
                }
            }
            MethodKind::Dmp => {
                let space = BalanceDmp::new(task).space(task);
                let (_, theta) = PolicyFile::load(p, TaskKind::Balance, MethodKind::Dmp, &space)?;
                Self::Dmp { theta }
            }
        })
    }

    /// Parameters to controller on `task` (a new start or target re-plans the PMP and
    /// moves the DMP's start or goal); the PMP's plan beside it.
    pub fn controller(
        &self,
        task: &BalanceTask,
    ) -> Result<(Box<dyn Controller<8, 4>>, Option<Plan<8, 4>>)> {
        Ok(match self {
            Self::Pmp {
                pmp,
                kappa,
                model,
                with,
                replan_every,
            } => {
                let p = plan_with(pmp, *kappa, with, task, model.as_ref())?;
                match replan_every {
                    Some(every) => {
                        let c = replanning(pmp, *kappa, with, task, *every, p.clone());
                        match model {
                            Some(m) => (Box::new(c.on_model(m.0.clone())), Some(p)),
                            None => (Box::new(c), Some(p)),
                        }
                    }
                    None => (Box::new(p.controller.clone()), Some(p)),
                }
            }
            Self::Dmp { theta } => (BalanceDmp::new(task).controller(theta, task)?, None),
        })
    }

    /// The policy planning on the model `s.model` names, if it names one (PMPs only).
    pub fn with_model(self, s: &BalanceSettings, task: &BalanceTask) -> Result<Self> {
        let Some(shared) = SharedModel::of(s, task)? else {
            return Ok(self);
        };
        match self {
            Self::Pmp {
                pmp,
                kappa,
                with,
                replan_every,
                ..
            } => Ok(Self::Pmp {
                pmp,
                kappa,
                model: Some(shared),
                with,
                replan_every,
            }),
            Self::Dmp { .. } => bail!("--model applies to a PMP, not a DMP"),
        }
    }

    /// The policy with the PMPs `s.with` names added to its cost (PMPs only).
    pub fn with_parts(self, s: &BalanceSettings, task: &BalanceTask) -> Result<Self> {
        if s.with.is_empty() {
            return Ok(self);
        }
        let parts = load_parts(&s.with, task)?;
        match self {
            Self::Pmp {
                pmp,
                kappa,
                model,
                replan_every,
                ..
            } => Ok(Self::Pmp {
                pmp,
                kappa,
                model,
                with: parts,
                replan_every,
            }),
            Self::Dmp { .. } => bail!("--with adds PMPs' costs; a DMP has none"),
        }
    }

    /// The policy re-planning every `s.replan_every` steps, if set (PMPs only).
    pub fn with_replanning(self, s: &BalanceSettings) -> Result<Self> {
        let Some(every) = s.replan_every else {
            return Ok(self);
        };
        match self {
            Self::Pmp {
                pmp,
                kappa,
                model,
                with,
                ..
            } => Ok(Self::Pmp {
                pmp,
                kappa,
                model,
                with,
                replan_every: Some(every),
            }),
            Self::Dmp { .. } => bail!("--replan-every re-plans a PMP; a DMP has no planner"),
        }
    }

    /// The PMP, if this is one.
    pub fn pmp(&self) -> Option<&BalancePmp> {
        match self {
            Self::Pmp { pmp, .. } => Some(pmp),
            Self::Dmp { .. } => None,
        }
    }
}

/// Settings shared by the balancing experiments.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BalanceSettings {
    /// The task (always balance).
    pub task: TaskKind,
    /// The primitive (PMP).
    pub method: MethodKind,
    /// A policy file.
    pub policy: String,
    /// Number of roll-outs.
    pub rollouts: usize,
    /// Torque noise σ (N m).
    pub noise: f64,
    /// The push (N s).
    pub force: f64,
    /// The arm's angle before the push.
    pub arm_start: f64,
    /// The ankle's valid range is `[-ankle_range, ankle_range]` (rad).
    pub ankle_range: f64,
    /// The planner's joint-limit stiffness (0: off; see `BalanceTask`).
    pub joint_limit_stiffness: f64,
    /// The seed of the roll-out noise.
    pub seed: u64,
    /// Generalisation: final arm angles (Figure 10).
    pub arm_target: Vec<f64>,
    /// Generalisation: initial arm angles (Figure 11).
    pub arm_starts: Vec<f64>,
    /// PMP: a model a PMP-M training learned (`models/run_XX_model.csv`) to plan with
    /// instead of the analytic one.
    pub model: Option<PathBuf>,
    /// PMP: other PMPs' policy files, `FILE[:WEIGHT]`, whose intrinsic costs are added to
    /// the policy's own (composition, paper section 5).
    pub with: Vec<String>,
    /// PMP: re-plan from the measured state every this many control steps (`None`: plan
    /// once, at the push).
    pub replan_every: Option<usize>,
    /// A second push during the movement, `[time (s), F (N s)]`.
    pub second_push: Option<[f64; 2]>,
    /// The robot's sines and cosines (`libm`, the default, or `portable`; see
    /// [`crate::dynamics::Sine`]).
    #[serde(skip_serializing_if = "crate::dynamics::Sine::is_libm")]
    pub sine: crate::dynamics::Sine,
    /// How the planner's linearisations differentiate the robot (`duals`, the default, or
    /// `closed-form`; see [`crate::dynamics::Jacobians`]).
    #[serde(skip_serializing_if = "crate::dynamics::Jacobians::is_duals")]
    pub jacobians: crate::dynamics::Jacobians,
    /// Output folder.
    pub out: Option<PathBuf>,
}

impl Default for BalanceSettings {
    fn default() -> Self {
        Self {
            task: TaskKind::Balance,
            method: MethodKind::Pmp,
            policy: DEFAULT_POLICY.into(),
            rollouts: 100,
            noise: 10.0,
            force: 25.0,
            arm_start: 0.0,
            ankle_range: BalanceTask::default().valid[3][1],
            joint_limit_stiffness: 0.0,
            seed: 1,
            arm_target: vec![],
            arm_starts: vec![],
            model: None,
            with: vec![],
            replan_every: None,
            second_push: None,
            sine: crate::dynamics::Sine::Libm,
            jacobians: crate::dynamics::Jacobians::Duals,
            out: None,
        }
    }
}

impl BalanceSettings {
    /// Checks the settings, naming the first that is off.
    pub fn validate(&self) -> Result<()> {
        use super::limits;
        limits::count("--rollouts", self.rollouts, 1, limits::MAX_BALANCE_ROLLOUTS)?;
        if let Some(k) = self.replan_every {
            limits::count("--replan-every", k, 1, 100_000)?;
        }
        if self.method == MethodKind::Dmp {
            if self.replan_every.is_some() {
                bail!("--replan-every re-plans a PMP; a DMP has no planner");
            }
            if !self.with.is_empty() {
                bail!("--with adds PMPs' costs; a DMP has none");
            }
        }
        if self.arm_target.len() + self.arm_starts.len() > 1000 {
            bail!(
                "at most 1000 arm targets and starts, not {}",
                self.arm_target.len() + self.arm_starts.len()
            );
        }
        self.task()?;
        Ok(())
    }

    /// The task these settings describe.
    pub fn task(&self) -> Result<BalanceTask> {
        let t = BalanceTask {
            robot: crate::dynamics::FourLink {
                sine: self.sine,
                jacobians: self.jacobians,
                ..Default::default()
            },
            noise: self.noise,
            force: self.force,
            arm_start: self.arm_start,
            joint_limit_stiffness: self.joint_limit_stiffness,
            second_push: self.second_push,
            ..BalanceTask::default()
        }
        .with_ankle_range(self.ankle_range);
        t.validate().map_err(anyhow::Error::msg)?;
        Ok(t)
    }
}

/// Reads a balancing PMP policy file, checked against the parameter box of `task`.
pub fn load_policy(path: &str, task: &BalanceTask) -> Result<(BalancePmp, f64)> {
    let p = Path::new(path);
    if path == DEFAULT_POLICY && !p.exists() {
        bail!(
            "no policy at {DEFAULT_POLICY}: run `pmp train --task balance` first, or name another policy file"
        );
    }
    // The number of phases is the file's: one more than its via-point durations.
    let names = PolicyFile::peek(p)?;
    let space = BalancePmp::space_n(task, BalancePmp::phases_of(names.iter()).min(MAX_PHASES));
    let (file, theta) = PolicyFile::load(p, TaskKind::Balance, MethodKind::Pmp, &space)?;
    Ok((BalancePmp { theta }, file.kappa))
}

/// The PMPs of `--with FILE[:WEIGHT]` (weight 1 where none is given).
pub fn load_parts(with: &[String], task: &BalanceTask) -> Result<Vec<Weighted>> {
    with.iter()
        .map(|spec| {
            let (file, weight) = match spec.rsplit_once(':') {
                Some((f, w)) if w.parse::<f64>().is_ok() => (f, w.parse::<f64>().unwrap_or(1.0)),
                _ => (spec.as_str(), 1.0),
            };
            if !(0.0..=1e6).contains(&weight) {
                bail!(
                    "--with {spec}: the weight must be a number in [0, 1e6], not {}",
                    crate::text::show(weight)
                );
            }
            let (pmp, kappa) = load_policy(file, task)?;
            Ok(Weighted { weight, pmp, kappa })
        })
        .collect()
}

/// Plans a policy whose cost is its own plus the weighted costs of `with` (see
/// [`plan`]).
pub fn plan_with(
    pmp: &BalancePmp,
    kappa: f64,
    with: &[Weighted],
    task: &BalanceTask,
    model: Option<&SharedModel>,
) -> Result<Plan<8, 4>> {
    let settings = BalancePmpPrimitive::planner_settings();
    plan_with_planner(pmp, kappa, with, task, model, &settings)
}

/// [`plan_with`] with the planner's `settings` (`pmp plan`'s options) instead of the
/// balancing PMP's.
pub fn plan_with_planner(
    pmp: &BalancePmp,
    kappa: f64,
    with: &[Weighted],
    task: &BalanceTask,
    model: Option<&SharedModel>,
    settings: &AicoSettings,
) -> Result<Plan<8, 4>> {
    if with.is_empty() {
        let prim = BalancePmpPrimitive {
            aico: settings.clone(),
            model: model.map(|m| m.0.clone()),
            trust: model.and_then(|m| m.1.clone()),
            ..BalancePmpPrimitive::new(kappa)
        };
        return Ok(prim.plan(&pmp.theta, task)?);
    }
    let mut parts = vec![Weighted {
        weight: 1.0,
        pmp: pmp.clone(),
        kappa,
    }];
    parts.extend(with.iter().cloned());
    let limits = BalancePmpPrimitive::new(kappa).torque_limits;
    Ok(match model {
        Some(m) => plan_sum_on(&*m.0, &parts, task, limits, settings)?,
        None => plan_sum_on(&task.planning_model(), &parts, task, limits, settings)?,
    })
}

/// The re-planning controller of a policy (its own cost plus `with`'s) from its first plan.
pub fn replanning(
    pmp: &BalancePmp,
    kappa: f64,
    with: &[Weighted],
    task: &BalanceTask,
    every: usize,
    first: Plan<8, 4>,
) -> Replanning<CostSum<ViaPointCost<8, 4>>> {
    let mut terms = vec![(1.0, pmp.cost(task, kappa))];
    terms.extend(with.iter().map(|w| (w.weight, w.pmp.cost(task, w.kappa))));
    let prim = BalancePmpPrimitive::new(kappa);
    Replanning::new(
        task,
        CostSum { terms },
        prim.torque_limits,
        &prim.aico,
        every,
        first,
    )
}

/// Plans a policy for a task with the training's planner settings, on `model` (a learned
/// one) or the analytic model.
pub fn plan(
    pmp: &BalancePmp,
    kappa: f64,
    task: &BalanceTask,
    model: Option<&SharedModel>,
) -> Result<Plan<8, 4>> {
    plan_with(pmp, kappa, &[], task, model)
}

/// A learned model shared by the plans of one command (equal when it is the same one).
#[derive(Clone, Debug)]
pub struct SharedModel(
    pub std::sync::Arc<crate::dynamics::lwr::LearnedRobot>,
    /// The trust region of the run that learned it, if it had one.
    pub Option<std::sync::Arc<crate::primitives::balance_pmp::TrustRegion>>,
);

impl PartialEq for SharedModel {
    fn eq(&self, other: &Self) -> bool {
        std::sync::Arc::ptr_eq(&self.0, &other.0)
    }
}

impl SharedModel {
    /// The model of `s.model`, if any.
    pub fn of(s: &BalanceSettings, task: &BalanceTask) -> Result<Option<Self>> {
        s.model
            .as_ref()
            .map(|p| {
                Ok(Self(
                    std::sync::Arc::new(super::model::load_model(p, task.dt)?),
                    super::model::load_trust_region(p, task)?.map(std::sync::Arc::new),
                ))
            })
            .transpose()
    }
}

/// The baselines of `shared/spec/balance.md`, which the paper says fail on this task.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Baseline {
    /// `linear`: a linear balance controller about the upright posture, the (finite
    /// horizon) LQR of the robot linearised there, with eq. 6's weights on every step
    /// (`R_E`) and control (`H_E`). It knows nothing of the torque limits.
    Linear,
    /// `extrinsic`: AICO with torque limits planning directly on the extrinsic cost
    /// (eq. 6 without the falling term), from the same first guess and with the same
    /// settings as a PMP.
    Extrinsic,
}

impl Baseline {
    /// The baseline a `--policy` name stands for, if any.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "linear" => Some(Self::Linear),
            "extrinsic" => Some(Self::Extrinsic),
            _ => None,
        }
    }

    /// Its controller on `task`.
    pub fn plan(self, task: &BalanceTask) -> Result<Plan<8, 4>> {
        let model = task.planning_model();
        Ok(match self {
            Self::Linear => {
                // One sweep about the upright rest state is the LQR there; the first
                // state must be the start state, which the first step is linearised at.
                let mut init = vec![task.rest_state(); task.horizon];
                init[0] = task.start_state();
                let settings = crate::planner::AicoSettings {
                    max_sweeps: 1,
                    ..crate::planner::AicoSettings::default()
                };
                crate::planner::plan(&model, &extrinsic_stage_cost(task, 1.0), &init, &settings)?
            }
            Self::Extrinsic => {
                let (init, controls) = crate::primitives::held_start(task);
                crate::primitives::balance_pmp::plan_constrained(
                    task,
                    extrinsic_stage_cost(task, 0.0),
                    crate::primitives::balance_pmp::TorqueLimits::Hard,
                    &BalancePmpPrimitive::planner_settings(),
                    &init,
                    &controls,
                    false,
                )?
            }
        })
    }
}

/// The torque-limited inverse dynamics of a DMP policy (paper appendix A) measured along
/// its own noisy roll-outs: the acceleration error of the exact box-constrained solve,
/// the paper's 25 gradient steps and plain clipping at the states it visits.
pub fn inverse_dynamics_check(
    s: &BalanceSettings,
    rollouts: usize,
) -> Result<crate::primitives::balance_dmp::InverseDynamicsErrors> {
    let task = s.task()?;
    let BalancePolicy::Dmp { theta } = BalancePolicy::load(MethodKind::Dmp, &s.policy, &task)?
    else {
        bail!("not a DMP policy");
    };
    let tracking = BalanceDmp::new(&task).tracking_of(&theta, &task);
    let runs = super::rollouts::rollouts(&task, &tracking, rollouts, s.seed, &[]);
    Ok(tracking.inverse_dynamics_errors(runs.iter().map(|r| r.states.as_slice())))
}

/// A planner's outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannerOutcome {
    /// Sweeps made.
    pub sweeps: usize,
    /// Whether it converged.
    pub converged: bool,
}

/// What `evaluate --task balance` hands on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvaluationSummary {
    /// The task.
    pub task: TaskKind,
    /// `pmp`, `dmp` or `baseline`.
    pub method: String,
    /// The policy: a file or a baseline's name.
    pub policy: String,
    /// The roll-outs' costs.
    #[serde(flatten)]
    pub cost: super::rollouts::CostSummary,
    /// The plan's outcome (a PMP or a baseline).
    pub planner: Option<PlannerOutcome>,
    /// A PMP's learned via-point time (s).
    pub via_point_time: Option<f64>,
    /// Figure 7D: per joint, the variance at the via-point over its peak before it.
    pub variance_at_via_point_over_peak_before: std::collections::BTreeMap<String, f64>,
    /// What the paper reports.
    pub paper: Option<super::paper::Reported>,
    /// The settings used.
    pub settings: BalanceSettings,
    /// How it was made.
    pub provenance: Provenance,
}

/// The roll-outs of one evaluation.
pub struct BalanceEvaluation {
    /// The task.
    pub task: BalanceTask,
    /// The policy (none for a baseline).
    pub policy: Option<BalancePolicy>,
    /// The plan (a PMP's or a baseline's; none for a DMP).
    pub plan: Option<Plan<8, 4>>,
    /// The roll-outs.
    pub rollouts: Vec<BalanceRollout>,
}

/// Plans the policy once and rolls it out `rollouts` times.
pub fn evaluate(s: &BalanceSettings) -> Result<BalanceEvaluation> {
    s.validate()?;
    let task = s.task()?;
    let (policy, controller, plan): (_, Box<dyn Controller<8, 4>>, _) =
        match Baseline::from_name(&s.policy) {
            Some(b) => {
                let p = b.plan(&task)?;
                (None, Box::new(p.controller.clone()), Some(p))
            }
            None => {
                let policy = BalancePolicy::load(s.method, &s.policy, &task)?
                    .with_model(s, &task)?
                    .with_parts(s, &task)?
                    .with_replanning(s)?;
                let (c, p) = policy.controller(&task)?;
                (Some(policy), c, p)
            }
        };
    let rollouts = super::rollouts::rollouts(&task, &*controller, s.rollouts, s.seed, &[]);
    Ok(BalanceEvaluation {
        task,
        policy,
        plan,
        rollouts,
    })
}

/// The variance at step `k` over its largest value before `k` (Figure 7D's dip), where
/// the roll-outs reach `k`.
fn dip(var: &[f64], k: usize) -> Option<f64> {
    (k > 0 && k < var.len()).then(|| var[k] / var[..k].iter().copied().fold(0.0, f64::max))
}

/// Per joint, the variance over `rollouts` of the angle at step `k` over its largest
/// value before `k`: below 1 where the movement's variance dips there.
pub fn variance_dips(
    rollouts: &[BalanceRollout],
    k: usize,
) -> std::collections::BTreeMap<String, f64> {
    JOINTS
        .iter()
        .enumerate()
        .filter_map(|(j, name)| {
            let (_, var) = moments(rollouts, |r, t| r.states.get(t).map(|x| x[j]));
            dip(&var, k).map(|d| (name.to_string(), d))
        })
        .collect()
}

fn time_axis(n: usize, dt: f64) -> Vec<f64> {
    (0..n).map(|k| k as f64 * dt).collect()
}

/// Per-step mean and variance over roll-outs of a quantity, over the steps every roll-out reached.
fn moments(
    rollouts: &[BalanceRollout],
    f: impl Fn(&BalanceRollout, usize) -> Option<f64>,
) -> (Vec<f64>, Vec<f64>) {
    let mut means = vec![];
    let mut vars = vec![];
    for k in 0.. {
        let col: Vec<f64> = rollouts.iter().filter_map(|r| f(r, k)).collect();
        if col.len() < 2 {
            break;
        }
        let (m, sd) = mean_std(&col);
        means.push(m);
        vars.push(sd * sd);
    }
    (means, vars)
}

fn via_marker(pmp: &BalancePmp, task: &BalanceTask, joint: usize) -> plot::Marker {
    plot::Marker {
        label: "via-point".into(),
        x: pmp.theta[0].round_to(task.dt),
        y: pmp.theta[1 + joint],
    }
}

trait RoundTo {
    fn round_to(self, dt: f64) -> f64;
}

impl RoundTo for f64 {
    fn round_to(self, dt: f64) -> f64 {
        (self / dt).round() * dt
    }
}

/// The stick figure of a state.
pub fn stick(task: &BalanceTask, x: &crate::tasks::balance::State) -> plot::Stick {
    task.robot.joint_positions(&[x[0], x[1], x[2], x[3]])
}

/// Writes an evaluation: roll-outs, costs, Figures 7 and 8, snapshots (Figure 14) and a GIF.
pub fn write_evaluation(
    s: &BalanceSettings,
    e: &BalanceEvaluation,
    dir: &OutDir,
) -> Result<EvaluationSummary> {
    let task = &e.task;
    let mut header = vec!["rollout".to_string(), "t".to_string()];
    header.extend(JOINTS.iter().map(|j| j.to_string()));
    header.extend(JOINTS.iter().map(|j| format!("{j}_vel")));
    header.extend(JOINTS.iter().map(|j| format!("{j}_torque")));
    let refs: Vec<&str> = header.iter().map(|h| h.as_str()).collect();
    dir.write_csv(
        "rollouts.csv",
        &refs,
        e.rollouts.iter().enumerate().flat_map(|(i, r)| {
            r.states.iter().enumerate().map(move |(k, x)| {
                let mut row = vec![i.to_string(), (k + 1).to_string()];
                row.extend(x.iter().map(|v| num(*v)));
                match r.controls.get(k) {
                    Some(u) => row.extend(u.iter().map(|v| num(*v))),
                    None => row.extend(std::iter::repeat_n(String::new(), 4)),
                }
                row
            })
        }),
    )?;
    let mut ch = vec!["rollout", "cost", "fallen", "t_s"];
    ch.extend(COST_LABELS);
    dir.write_csv(
        "costs.csv",
        &ch,
        e.rollouts.iter().enumerate().map(|(i, r)| {
            let mut row = vec![
                i.to_string(),
                num(r.cost.total()),
                r.fallen.to_string(),
                r.t_s.to_string(),
            ];
            row.extend(r.cost.values.iter().map(|v| num(*v)));
            row
        }),
    )?;

    // Figure 7: joint angles (100 roll-outs) and their variance; Figure 8: torques.
    let mut angle_panels = vec![];
    let mut var_panels = vec![];
    let mut torque_panels = vec![];
    let mut dips = std::collections::BTreeMap::new();
    for (j, name) in JOINTS.iter().enumerate() {
        let (mean, var) = moments(&e.rollouts, |r, k| r.states.get(k).map(|x| x[j]));
        // Figure 7D: the variance at the via-point's step over its largest value before it.
        if let Some(p) = e.policy.as_ref().and_then(|p| p.pmp()) {
            let k = (p.theta[0] / task.dt).round() as usize;
            if let Some(d) = dip(&var, k) {
                dips.insert(name.to_string(), d);
            }
        }
        let t = time_axis(mean.len(), task.dt);
        let background = e
            .rollouts
            .iter()
            .take(100)
            .map(|r| {
                (
                    time_axis(r.states.len(), task.dt),
                    r.states.iter().map(|x| x[j]).collect(),
                )
            })
            .collect();
        let axes = |title: String, y: &str| plot::Axes {
            title,
            x_label: "time (s)".into(),
            y_label: y.into(),
            log_y: false,
            log_x: false,
            y_range: None,
        };
        angle_panels.push(plot::Panel {
            axes: axes(format!("{name} angle"), "rad"),
            bands: vec![plot::Band {
                label: "mean".into(),
                x: t.clone(),
                y: mean,
                spread: None,
                reference: false,
            }],
            background,
            markers: e
                .policy
                .iter()
                .filter_map(|p| p.pmp())
                .map(|p| via_marker(p, task, j))
                .collect(),
        });
        let vmax = var.iter().copied().fold(0.0, f64::max);
        var_panels.push(plot::Panel {
            axes: axes(format!("{name}: variance of the angle"), "rad²"),
            bands: vec![plot::Band {
                label: "roll-outs".into(),
                x: t.clone(),
                y: var,
                spread: None,
                reference: false,
            }],
            background: vec![],
            markers: e
                .policy
                .iter()
                .filter_map(|p| p.pmp())
                .map(|p| plot::Marker {
                    label: "via-point time".into(),
                    x: p.theta[0].round_to(task.dt),
                    y: 0.5 * vmax,
                })
                .collect(),
        });
        let (um, uv) = moments(&e.rollouts, |r, k| r.controls.get(k).map(|u| u[j]));
        let tu = time_axis(um.len(), task.dt);
        let lim = task.torque_limits[j];
        torque_panels.push(plot::Panel {
            axes: axes(format!("{name} torque"), "N m"),
            bands: vec![
                plot::Band {
                    label: "mean ± std".into(),
                    x: tu.clone(),
                    y: um,
                    spread: Some(uv.iter().map(|v| v.sqrt()).collect()),
                    reference: false,
                },
                plot::Band {
                    label: format!("limits ±{lim}"),
                    x: vec![0.0, task.dt * task.horizon as f64],
                    y: vec![lim, lim],
                    spread: None,
                    reference: false,
                },
                plot::Band {
                    label: format!("-{lim}"),
                    x: vec![0.0, task.dt * task.horizon as f64],
                    y: vec![-lim, -lim],
                    spread: None,
                    reference: false,
                },
            ],
            background: vec![],
            markers: vec![],
        });
    }
    dir.write_png("joint_angles.png", |p| plot::grid(p, 2, &angle_panels))?;
    dir.write_png("variance.png", |p| plot::grid(p, 2, &var_panels))?;
    dir.write_png("torques.png", |p| plot::grid(p, 2, &torque_panels))?;

    // Figure 14: snapshots of the first roll-out, and the same movement as a GIF.
    let first = &e.rollouts[0];
    let snaps: Vec<(String, plot::Stick)> = [0usize, 10, 25, 50, 75, 100, 150, 200, 300, 499]
        .iter()
        .filter(|&&k| k < first.states.len())
        .map(|&k| {
            (
                format!("t = {:.2} s", k as f64 * task.dt),
                stick(task, &first.states[k]),
            )
        })
        .collect();
    dir.write_png("snapshots.png", |p| plot::stick_figures(p, 5, &snaps))?;
    let frames: Vec<(String, plot::Stick)> = first
        .states
        .iter()
        .enumerate()
        .step_by(4)
        .map(|(k, x)| (format!("t = {:.2} s", k as f64 * task.dt), stick(task, x)))
        .collect();
    dir.write_png("movement.gif", |p| plot::animation(p, &frames, 40))?;
    write_trajectory(dir, "trajectory_first_rollout.csv", first)?;

    let c = super::rollouts::CostSummary::of(&e.rollouts);
    let (method, key) = match &e.policy {
        Some(BalancePolicy::Pmp { .. }) => ("pmp", "balance/fig7/pmp".to_string()),
        Some(BalancePolicy::Dmp { .. }) => ("dmp", "balance/fig7/dmp".to_string()),
        None => ("baseline", format!("balance/baseline/{}", s.policy)),
    };
    let paper = super::paper::reported(&key);
    let summary = EvaluationSummary {
        task: TaskKind::Balance,
        method: method.into(),
        policy: s.policy.clone(),
        cost: c,
        planner: e.plan.as_ref().map(|p| PlannerOutcome {
            sweeps: p.sweeps,
            converged: p.converged,
        }),
        via_point_time: e.policy.as_ref().and_then(|p| p.pmp()).map(|p| p.theta[0]),
        variance_at_via_point_over_peak_before: dips,
        paper,
        settings: s.clone(),
        provenance: Provenance::new("evaluate", s.seed),
    };
    dir.write_json("summary.json", &summary)?;
    Ok(summary)
}

/// Writes the plan: `controller.csv` (`O_i_j`, `o_i`), `trajectory.csv`, `summary.json`.
pub fn write_plan(
    task: &BalanceTask,
    plan: &Plan<8, 4>,
    settings: &AicoSettings,
    dir: &OutDir,
) -> Result<Value> {
    let mut header = vec!["t".to_string()];
    for i in 0..4 {
        for j in 0..8 {
            header.push(format!("O_{i}_{j}"));
        }
    }
    header.extend((0..4).map(|i| format!("o_{i}")));
    let refs: Vec<&str> = header.iter().map(|h| h.as_str()).collect();
    dir.write_csv(
        "controller.csv",
        &refs,
        (0..plan.controller.len()).map(|k| {
            let mut row = vec![(k + 1).to_string()];
            let g = &plan.controller.gains[k];
            for i in 0..4 {
                for j in 0..8 {
                    row.push(num(g[(i, j)]));
                }
            }
            row.extend(plan.controller.offsets[k].iter().map(|v| num(*v)));
            row
        }),
    )?;
    let r = BalanceRollout {
        states: plan.mean.clone(),
        controls: plan.controls.clone(),
        commands: plan.controls.clone(),
        fallen: false,
        t_s: plan.mean.len(),
        cost: task.cost(&plan.mean, &plan.controls, plan.mean.len()),
    };
    write_trajectory(dir, "trajectory.csv", &r)?;
    let torque_ratio = task.torque_ratio(&plan.controls);
    let within = torque_ratio <= 1.0;
    // The controller on the plant itself (clipped, noise-free) against the planned mean.
    let quiet = BalanceTask {
        noise: 0.0,
        ..task.clone()
    };
    let check = quiet.rollout(
        &plan.controller,
        &mut rng::stream(0, &[purpose::EVAL_NOISE]),
    );
    let deviation = check
        .states
        .iter()
        .zip(&plan.mean)
        .map(|(x, m)| (0..4).map(|j| (x[j] - m[j]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    super::simulate::trajectory_picture(
        dir,
        "trajectory.png",
        task,
        &plan.mean,
        &plan.controls,
        "planned",
    )?;
    super::simulate::trajectory_picture(
        dir,
        "noise_free_rollout.png",
        task,
        &check.states,
        &check.controls,
        if check.fallen {
            "noise-free roll-out (fell)"
        } else {
            "noise-free roll-out"
        },
    )?;
    let summary = json!({
        "task": "balance",
        "arm_start": task.arm_start,
        "arm_target": task.arm_target,
        "force": task.force,
        "sweeps": plan.sweeps,
        "converged": plan.converged,
        "expected_decrease_relative": plan.expected_decrease,
        "intrinsic_cost": plan.cost,
        "planner": {
            "max_sweeps_per_stage": settings.max_sweeps,
            "coarse": settings.coarse,
            "keep_linearisations": settings.reuse_linearisation,
            "short_first_states": settings.short_first,
            "jacobians": task.robot.jacobians,
        },
        "planned_torques_within_limits": within,
        "largest_planned_torque_over_limit": torque_ratio,
        "planned_mean_fallen": plan.mean.iter().any(|x| task.fallen(x)),
        "noise_free_rollout": {
            "fallen": check.fallen,
            "t_s": check.t_s,
            "cost": check.cost.total(),
            "max_angle_deviation_from_plan": deviation,
        },
        "provenance": Provenance::new("plan", 0),
    });
    dir.write_json("summary.json", &summary)?;
    Ok(summary)
}

/// One generalisation setting's outcome.
struct GeneralizeRow {
    falls: usize,
    cost_mean: f64,
    cost_std: f64,
    noise_free_fallen: bool,
    noise_free_t_s: usize,
    noise_free_cost: f64,
    planned: bool,
}

/// One setting of a generalisation, as `summary.json` holds it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeneralizeSetting {
    /// What was changed: `arm_target` or `arm_start`.
    pub setting: String,
    /// Its value (rad).
    pub value: f64,
    /// Whether the robot fell in more than half the noisy roll-outs.
    pub fallen: bool,
    /// The fraction of noisy roll-outs that fell.
    pub fall_rate: f64,
    /// The mean cost of the noisy roll-outs.
    pub cost: f64,
    /// Its standard deviation.
    pub cost_std: f64,
    /// The noise-free roll-out.
    pub noise_free: NoiseFree,
    /// Whether the policy could be made (a PMP's plan converged to something finite).
    pub planned: bool,
}

/// A noise-free roll-out's outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseFree {
    /// Whether it fell.
    pub fallen: bool,
    /// The last time index at which it had not.
    pub t_s: usize,
    /// Its cost.
    pub cost: f64,
}

/// What `generalize --task balance` hands on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeneralizeSummary {
    /// The task.
    pub task: TaskKind,
    /// The primitive.
    pub method: MethodKind,
    /// The policy file.
    pub policy: String,
    /// Every setting.
    pub settings: Vec<GeneralizeSetting>,
    /// What the paper reports for new arm targets (Figure 10) and starts (Figure 11).
    pub paper: Vec<super::paper::Reported>,
    /// The settings used.
    pub run_settings: BalanceSettings,
    /// How it was made.
    pub provenance: Provenance,
}

impl GeneralizeSummary {
    /// The values of `setting` at which the robot kept balance in most noisy roll-outs,
    /// those at which the noise-free roll-out kept it, and every value's fall rate under
    /// the noise.
    pub fn kept(&self, setting: &str) -> (Vec<f64>, Vec<f64>, Vec<(f64, f64)>) {
        let of = || self.settings.iter().filter(|x| x.setting == setting);
        (
            of().filter(|x| !x.fallen).map(|x| x.value).collect(),
            of().filter(|x| !x.noise_free.fallen)
                .map(|x| x.value)
                .collect(),
            of().map(|x| (x.value, x.fall_rate)).collect(),
        )
    }
}

/// Generalisation (Figures 10 and 11): the policy unchanged, with the final via-point's
/// arm angle set to each target, or the robot started with its arm at each angle. Per
/// setting: one plan, its noise-free roll-out (the trajectory written and drawn) and
/// `rollouts` noisy ones; `fallen` means it fell in more than half of them.
pub fn generalize(s: &BalanceSettings, dir: &OutDir) -> Result<GeneralizeSummary> {
    if s.arm_target.is_empty() && s.arm_starts.is_empty() {
        bail!("give new arm targets (--arm-target A ...) or new arm starts (--arm-start A ...)");
    }
    s.validate()?;
    let base = s.task()?;
    let mut settings = vec![];
    for &a in &s.arm_target {
        settings.push((
            "arm_target",
            a,
            BalanceTask {
                arm_target: a,
                ..base.clone()
            },
        ));
    }
    for &a in &s.arm_starts {
        settings.push((
            "arm_start",
            a,
            BalanceTask {
                arm_start: a,
                ..base.clone()
            },
        ));
    }
    for (_, _, t) in &settings {
        t.validate().map_err(anyhow::Error::msg)?;
    }
    let policy = BalancePolicy::load(s.method, &s.policy, &base)?
        .with_model(s, &base)?
        .with_parts(s, &base)?
        .with_replanning(s)?;
    let mut out = vec![];
    let mut rows = vec![];
    let mut panels = vec![vec![]; 4];
    for (i, (key, value, t)) in settings.iter().enumerate() {
        let row = match policy.controller(t) {
            Ok((command, _)) => {
                let command = &*command;
                let quiet = BalanceTask {
                    noise: 0.0,
                    ..t.clone()
                };
                let clean =
                    quiet.rollout(command, &mut rng::stream(s.seed, &[purpose::EVAL_NOISE]));
                let noisy = super::rollouts::rollouts(t, command, s.rollouts, s.seed, &[i as u64]);
                write_trajectory(dir, &format!("trajectory_{key}_{value}.csv"), &clean)?;
                for (j, panel) in panels.iter_mut().enumerate() {
                    panel.push(plot::Band {
                        label: format!(
                            "{key} {value}{}",
                            if clean.fallen { " (fell)" } else { "" }
                        ),
                        x: time_axis(clean.states.len(), t.dt),
                        y: clean.states.iter().map(|x| x[j]).collect(),
                        spread: None,
                        reference: false,
                    });
                }
                let c = super::rollouts::CostSummary::of(&noisy);
                GeneralizeRow {
                    falls: c.fallen,
                    cost_mean: c.cost_mean,
                    cost_std: c.cost_std,
                    noise_free_fallen: clean.fallen,
                    noise_free_t_s: clean.t_s,
                    noise_free_cost: clean.cost.total(),
                    planned: true,
                }
            }
            Err(_) => {
                let c = t.failure_cost();
                GeneralizeRow {
                    falls: s.rollouts,
                    cost_mean: c,
                    cost_std: 0.0,
                    noise_free_fallen: true,
                    noise_free_t_s: 1,
                    noise_free_cost: c,
                    planned: false,
                }
            }
        };
        let fall_rate = row.falls as f64 / s.rollouts as f64;
        out.push(GeneralizeSetting {
            setting: key.to_string(),
            value: *value,
            fallen: fall_rate > 0.5,
            fall_rate,
            cost: row.cost_mean,
            cost_std: row.cost_std,
            noise_free: NoiseFree {
                fallen: row.noise_free_fallen,
                t_s: row.noise_free_t_s,
                cost: row.noise_free_cost,
            },
            planned: row.planned,
        });
        rows.push([
            key.to_string(),
            num(*value),
            (fall_rate > 0.5).to_string(),
            num(fall_rate),
            num(row.cost_mean),
            num(row.cost_std),
            row.noise_free_fallen.to_string(),
            row.noise_free_t_s.to_string(),
            num(row.noise_free_cost),
        ]);
    }
    let grid: Vec<plot::Panel> = panels
        .into_iter()
        .zip(JOINTS)
        .map(|(bands, name)| plot::Panel {
            axes: plot::Axes {
                title: format!("{name} angle (noise-free)"),
                x_label: "time (s)".into(),
                y_label: "rad".into(),
                log_y: false,
                log_x: false,
                y_range: None,
            },
            bands,
            background: vec![],
            markers: vec![],
        })
        .collect();
    dir.write_png("generalize.png", |p| plot::grid(p, 2, &grid))?;
    dir.write_csv(
        "generalize.csv",
        &[
            "setting",
            "value",
            "fallen",
            "fall_rate",
            "cost_mean",
            "cost_std",
            "noise_free_fallen",
            "noise_free_t_s",
            "noise_free_cost",
        ],
        rows,
    )?;
    let summary = GeneralizeSummary {
        task: TaskKind::Balance,
        method: s.method,
        policy: s.policy.clone(),
        settings: out,
        paper: ["fig10", "fig11"]
            .iter()
            .filter_map(|f| super::paper::reported(&format!("balance/{f}/{}", s.method)))
            .collect(),
        run_settings: s.clone(),
        provenance: Provenance::new("generalize", s.seed),
    };
    dir.write_json("summary.json", &summary)?;
    Ok(summary)
}
