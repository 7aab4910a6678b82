//! The settings of `pmp train` (flags or an `experiments/*.toml` config), with the
//! defaults of the task and primitive they name.

use super::{MethodKind, TaskKind};
use crate::dynamics::{Jacobians, Sine};
use crate::primitives::balance_pmp::ModelLearning;
use crate::search::{CmaSettings, Pi2Settings};
use crate::tasks::BalanceTask;
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The policy-search algorithm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// CMA-ES on the whole parameter vector (episode-based).
    Cma,
    /// PI² on a DMP's weights (step-based); the gains stay at the initial values.
    Pi2,
}

impl std::fmt::Display for Algorithm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Algorithm::Cma => "cma",
            Algorithm::Pi2 => "pi2",
        })
    }
}

/// How a balancing CMA-ES run chooses its learned policy.
///
/// With `checkpoints = 0` (the default) the candidates are the search distribution's
/// final mean and the best evaluated point, judged on the evaluation roll-outs that the
/// chosen one is then reported on. With `checkpoints = K > 0` the search means at K
/// evenly spaced episodes of the run's second half join them (at E/2, E/2 + E/2K, …),
/// every candidate is judged on `rollouts` roll-outs of the run's own selection streams
/// (`purpose::SELECTION`, common to its candidates), and the chosen one is reported on
/// the evaluation roll-outs, which chose nothing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Selection {
    /// Search means recorded in the run's second half as extra candidates.
    pub checkpoints: usize,
    /// Selection roll-outs per candidate (with `checkpoints > 0`).
    pub rollouts: usize,
}

impl Default for Selection {
    fn default() -> Self {
        Self {
            checkpoints: 0,
            rollouts: 200,
        }
    }
}

impl Selection {
    /// The episodes (1-based) after which the search mean is a candidate, for a run of
    /// `episodes`.
    pub fn checkpoint_episodes(&self, episodes: usize) -> Vec<usize> {
        let k = self.checkpoints;
        let mut at: Vec<usize> = (0..k)
            .map(|i| episodes / 2 + i * episodes / (2 * k))
            .filter(|&e| e >= 1 && e < episodes)
            .collect();
        at.dedup();
        at
    }
}

/// The largest task noise σ a training accepts (beyond it costs overflow).
pub const MAX_NOISE: f64 = 1e6;

/// Settings of `pmp train`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSettings {
    /// The task.
    pub task: TaskKind,
    /// The primitive.
    pub method: MethodKind,
    /// The policy-search algorithm.
    pub algorithm: Algorithm,
    /// The task's noise σ (via-point: on the commanded acceleration, default 20;
    /// balance: on the torques, default 10).
    pub noise: Option<f64>,
    /// Balance: the push (N s).
    pub force: f64,
    /// Balance: the ankle's valid range is `[-ankle_range, ankle_range]` (rad).
    pub ankle_range: f64,
    /// Balance: learn the via-points' velocities (else they are fixed at 0).
    pub via_velocities: bool,
    /// Balance PMP: the number of phases N (the paper's 2; N - 1 free via-points).
    pub phases: usize,
    /// Balance PMP: re-plan from the measured state every this many steps in every
    /// roll-out, learning included (`None`: plan once).
    pub replan_every: Option<usize>,
    /// Balance: the planner's joint-limit stiffness (0: off; see `BalanceTask`).
    pub joint_limit_stiffness: f64,
    /// Balance: the robot's sines and cosines, `libm` (glibc's, the default, with which
    /// every published result was made) or `portable` (pmp's own: the same numbers on
    /// every platform; [`crate::dynamics::Sine`]).
    #[serde(skip_serializing_if = "Sine::is_libm")]
    pub sine: Sine,
    /// Balance: how the planner's linearisations differentiate the robot, `duals` (the
    /// Newton-Euler pass on dual numbers, the default, with which every published result
    /// was made) or `closed-form` (the Lagrangian's derivatives by hand: the same
    /// Jacobians up to rounding, in less time; [`crate::dynamics::Jacobians`]).
    #[serde(skip_serializing_if = "Jacobians::is_duals")]
    pub jacobians: Jacobians,
    /// Independent learning runs.
    pub runs: usize,
    /// Episodes (evaluated parameter vectors) per run.
    pub episodes: usize,
    /// Roll-outs averaged per evaluation; `None`: via-point 20 with noise, 1 without (the
    /// paper's); balance 10 (with 1, CMA-ES learns policies on the edge of falling).
    pub rollouts_per_eval: Option<usize>,
    /// The seed of every random stream.
    pub seed: u64,
    /// Worker threads (does not change the results); `None`: all cores.
    pub threads: Option<usize>,
    /// The PMP's within-phase state weight κ.
    pub kappa: f64,
    /// CMA-ES exploration rate, relative to the width of the parameter box; `None`: the
    /// paper's (0.1 for PMPs, 0.05 for DMPs).
    pub exploration: Option<f64>,
    /// Balance PMP: the planner's cap on sweeps per stage (soft, then hard limits);
    /// `None`: 10 ([`crate::primitives::BalancePmpPrimitive::TRAINING_SWEEPS`]). A plan
    /// that hits it is used as it stands. The training's own assessment plans with it;
    /// `pmp evaluate` and `generalize` plan with the default.
    pub planner_sweeps: Option<usize>,
    /// Balance PMP: start each plan of a learning run from the nearest of its 16 latest
    /// plans within 0.12 in the unit box of the parameters, falling back to a cold plan
    /// when that does not converge in 15 sweeps
    /// ([`crate::primitives::BalancePmpPrimitive::warm_start`]); off by default.
    pub warm_start: bool,
    /// Balance PMP: PMP-M, each run learns its own model of the robot by LWR and plans
    /// on it (paper section 3.3); `None`: the analytic model. `--model lwr` or a
    /// `[model_learning]` table.
    pub model_learning: Option<ModelLearning>,
    /// Balance, CMA-ES: how each run's learned policy is chosen (`[selection]`).
    pub selection: Selection,
    /// CMA-ES settings.
    pub cma: CmaSettings,
    /// PI² settings.
    pub pi2: Pi2Settings,
    /// Output folder; `None`: `results/train-<task>-<method>`.
    pub out: Option<PathBuf>,
}

impl Default for TrainSettings {
    fn default() -> Self {
        Self {
            task: TaskKind::ViaPoint,
            method: MethodKind::Pmp,
            algorithm: Algorithm::Cma,
            noise: None,
            force: 25.0,
            ankle_range: BalanceTask::default().valid[3][1],
            via_velocities: true,
            phases: 2,
            replan_every: None,
            joint_limit_stiffness: 0.0,
            sine: Sine::Libm,
            jacobians: Jacobians::Duals,
            runs: 15,
            episodes: 2000,
            rollouts_per_eval: None,
            seed: 1,
            threads: None,
            kappa: 0.0,
            exploration: None,
            planner_sweeps: None,
            warm_start: false,
            model_learning: None,
            selection: Selection::default(),
            cma: CmaSettings::default(),
            pi2: Pi2Settings::default(),
            out: None,
        }
    }
}

impl TrainSettings {
    /// The defaults of `task` ([`train_defaults`]).
    pub fn for_task(task: TaskKind) -> Self {
        let d = train_defaults(task, MethodKind::Pmp);
        Self {
            task,
            runs: d.runs,
            episodes: d.episodes,
            ..Self::default()
        }
    }

    /// Settings from a TOML config: its keys over the defaults of the task the config
    /// names in its `task` key, else of `task`, else of the via-point task.
    pub fn from_config(path: &std::path::Path, task: Option<TaskKind>) -> Result<Self> {
        let task = super::config_task(path)?
            .or(task)
            .unwrap_or(TaskKind::ViaPoint);
        super::read_config_over(&Self::for_task(task), path)
    }

    /// The roll-outs per evaluation in force.
    pub fn rollouts(&self) -> usize {
        let (noisy, quiet) = train_defaults(self.task, self.method).rollouts;
        self.rollouts_per_eval
            .unwrap_or(if self.noise() > 0.0 { noisy } else { quiet })
    }

    /// The output folder in force.
    pub fn out_dir(&self) -> PathBuf {
        self.out.clone().unwrap_or_else(|| {
            PathBuf::from(format!("results/train-{}-{}", self.task, self.label()))
        })
    }

    /// The task noise in force.
    pub fn noise(&self) -> f64 {
        self.noise
            .unwrap_or(train_defaults(self.task, self.method).noise)
    }

    /// The exploration rate in force.
    pub fn exploration(&self) -> f64 {
        self.exploration
            .unwrap_or(train_defaults(self.task, self.method).exploration)
    }

    /// A short name: `pmp-cma`, `dmp-pi2`.
    pub fn label(&self) -> String {
        format!("{}-{}", self.method, self.algorithm)
    }

    /// Checks the settings, naming the first that is off.
    pub fn validate(&self) -> Result<()> {
        use super::limits;
        use crate::text::show;
        limits::count("--runs", self.runs, 1, limits::MAX_RUNS)?;
        limits::count("--episodes", self.episodes, 1, limits::MAX_EPISODES)?;
        if self.runs * self.episodes > limits::MAX_TOTAL_EPISODES {
            bail!(
                "--runs x --episodes must be at most {} (every episode's cost is kept), not {} x {}",
                limits::MAX_TOTAL_EPISODES,
                self.runs,
                self.episodes
            );
        }
        limits::count(
            "--rollouts-per-eval",
            self.rollouts(),
            1,
            limits::MAX_ROLLOUTS_PER_EVAL,
        )?;
        if let Some(t) = self.threads {
            limits::count("--threads", t, 1, limits::MAX_THREADS)?;
        }
        let noise = self.noise();
        if !(0.0..=MAX_NOISE).contains(&noise) {
            bail!(
                "--noise must be a number in [0, {}], not {}",
                show(MAX_NOISE),
                show(noise)
            );
        }
        if !(0.0..=1e6).contains(&self.joint_limit_stiffness) {
            bail!(
                "joint_limit_stiffness must be a number in [0, 1e6], not {}",
                show(self.joint_limit_stiffness)
            );
        }
        for (flag, given) in task_only_settings(self) {
            if given {
                bail!(
                    "{flag} is a balance setting; the {} task has none",
                    self.task
                );
            }
        }
        for (flag, given) in method_only_settings(self) {
            if given {
                bail!(
                    "{flag} does not apply to a {}",
                    self.method.to_string().to_uppercase()
                );
            }
        }
        limits::count(
            "--phases",
            self.phases,
            1,
            crate::primitives::balance_pmp::MAX_PHASES,
        )?;
        if let Some(k) = self.replan_every {
            limits::count("--replan-every", k, 1, 100_000)?;
            if self.model_learning.is_some() {
                bail!(
                    "--replan-every plans on the analytic model; it does not go with --model lwr"
                );
            }
        }
        if self.warm_start && self.model_learning.is_some() {
            bail!(
                "warm_start warm-starts plans on the analytic model; it does not go with --model lwr"
            );
        }
        if let Some(n) = self.planner_sweeps
            && !(1..=10_000).contains(&n)
        {
            bail!("--planner-sweeps (planner_sweeps) must be in 1..=10000, not {n}");
        }
        if let Some(m) = &self.model_learning {
            m.lwr.validate().map_err(anyhow::Error::msg)?;
            if m.babbling_rollouts > 10_000 || m.demonstrations > 10_000 {
                bail!(
                    "model_learning babbling_rollouts and demonstrations must be at most 10000, not {} and {}",
                    m.babbling_rollouts,
                    m.demonstrations
                );
            }
            if m.imitation > 0.0 && !m.has_trust_region() {
                bail!(
                    "model_learning imitation needs plan_from = \"best-rollout\" (its reference)"
                );
            }
            if !m.tracking.iter().all(|w| (0.0..=1e9).contains(w)) {
                bail!(
                    "model_learning tracking must be two weights in [0, 1e9], not [{}, {}]",
                    show(m.tracking[0]),
                    show(m.tracking[1])
                );
            }
            if m.tracking.iter().any(|w| *w > 0.0) && !m.has_trust_region() {
                bail!(
                    "model_learning tracking (default [1e3, 1e1]) needs plan_from = \"best-rollout\" (its reference); tracking = [0, 0] plans without it"
                );
            }
            if m.reference_window > 1_000_000 {
                bail!(
                    "model_learning reference_window must be at most 1000000 episodes (0: the whole run), not {}",
                    m.reference_window
                );
            }
            if m.reference_window > 0 && !m.has_trust_region() {
                bail!(
                    "model_learning reference_window needs plan_from = \"best-rollout\" (its reference)"
                );
            }
            if !(m.imitation >= 0.0 && m.imitation <= 1e6) {
                bail!(
                    "model_learning imitation must be in [0, 1e6], not {}",
                    show(m.imitation)
                );
            }
        }
        if !(0.0..=1e6).contains(&self.kappa) {
            bail!(
                "--kappa must be a number in [0, 1e6], not {}",
                show(self.kappa)
            );
        }
        let e = self.exploration();
        if !(e > 0.0 && e <= 1.0) {
            bail!("--exploration must be in (0, 1], not {}", show(e));
        }
        if !(self.force.is_finite() && self.force.abs() <= 1e3) {
            bail!(
                "--force must be a number in [-1000, 1000] N s, not {}",
                show(self.force)
            );
        }
        if !(self.ankle_range > 0.0 && self.ankle_range <= 3.0) {
            bail!(
                "--ankle-range must be in (0, 3] rad, not {}",
                show(self.ankle_range)
            );
        }
        let p = &self.pi2;
        if self.algorithm == Algorithm::Pi2
            && !((2..=limits::MAX_ROLLOUTS_PER_EVAL).contains(&p.rollouts)
                && p.noise > 0.0
                && p.noise <= 1e6
                && p.decay > 0.0
                && p.decay <= 1.0
                && p.lambda > 0.0
                && p.lambda.is_finite())
        {
            bail!(
                "PI² settings must have rollouts in 2..={}, noise in (0, 1e6], decay in (0, 1], lambda > 0",
                limits::MAX_ROLLOUTS_PER_EVAL
            );
        }
        limits::count("selection checkpoints", self.selection.checkpoints, 0, 100)?;
        if self.algorithm == Algorithm::Pi2 && self.cma != crate::search::CmaSettings::default() {
            bail!("a PI² training does not use CMA-ES's [cma] settings (PI²'s are [pi2])");
        }
        if self.algorithm == Algorithm::Pi2 && self.selection.checkpoints > 0 {
            bail!("[selection] checkpoints are CMA-ES search means; PI² runs have none");
        }
        limits::count(
            "selection rollouts",
            self.selection.rollouts,
            1,
            limits::MAX_ROLLOUTS_PER_EVAL,
        )?;
        if let Some(p) = self.cma.population {
            limits::count("the CMA-ES population", p, 2, 100_000)?;
        }
        if self.cma.restarts > 1000 {
            bail!(
                "CMA-ES restarts must be at most 1000, not {}",
                self.cma.restarts
            );
        }
        let g = self.cma.population_growth;
        if !((1.0..=100.0).contains(&g)) {
            bail!(
                "CMA-ES population_growth must be in [1, 100], not {}",
                crate::text::show(g)
            );
        }
        if !(self.cma.tol_x >= 0.0
            && self.cma.tol_x.is_finite()
            && self.cma.stagnation >= 0.0
            && self.cma.stagnation.is_finite())
        {
            bail!("CMA-ES tol_x and stagnation must be finite numbers >= 0");
        }
        Ok(())
    }
}

/// The defaults of training a primitive on a task.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainDefaults {
    /// Independent runs.
    pub runs: usize,
    /// Episodes per run.
    pub episodes: usize,
    /// The task's noise σ.
    pub noise: f64,
    /// Roll-outs averaged per evaluation, with the task's noise and without.
    pub rollouts: (usize, usize),
    /// The CMA-ES exploration rate.
    pub exploration: f64,
}

/// The training defaults of `method` on `task`.
///
/// - Via-point (section 4.1): 15 runs of 2000 episodes, σ = 20 with 20 roll-outs per
///   evaluation (1 without noise), exploration 0.1 for PMPs and 0.05 for DMPs
///   (appendix B.1).
/// - Balance (section 4.2): 10 runs of 1000 episodes (`experiments/balance_train.toml`
///   runs the paper's 20 × 2000; the README's "Speed" says how long each takes), σ = 10 N m
///   with 10 roll-outs per evaluation (with 1, CMA-ES learns policies on the edge of
///   falling), exploration 0.1 for both primitives (appendix B.2).
pub fn train_defaults(task: TaskKind, method: MethodKind) -> TrainDefaults {
    match task {
        TaskKind::ViaPoint => TrainDefaults {
            runs: 15,
            episodes: 2000,
            noise: 20.0,
            rollouts: (20, 1),
            exploration: match method {
                MethodKind::Pmp => 0.1,
                MethodKind::Dmp => 0.05,
            },
        },
        TaskKind::Balance => TrainDefaults {
            runs: 10,
            episodes: 1000,
            noise: 10.0,
            rollouts: (10, 10),
            exploration: 0.1,
        },
    }
}

/// The settings a training accepts only on one task, as (flag, differs from its
/// default): the balance task's push, ranges and PMP variants; the via-point task has
/// none of its own.
pub fn task_only_settings(s: &TrainSettings) -> Vec<(&'static str, bool)> {
    let d = TrainSettings::default();
    match s.task {
        TaskKind::ViaPoint => vec![
            ("--force", s.force != d.force),
            ("--ankle-range", s.ankle_range != d.ankle_range),
            ("--fix-via-velocities", s.via_velocities != d.via_velocities),
            ("--phases", s.phases != d.phases),
            ("--replan-every", s.replan_every.is_some()),
            (
                "joint_limit_stiffness",
                s.joint_limit_stiffness != d.joint_limit_stiffness,
            ),
            ("--planner-sweeps", s.planner_sweeps.is_some()),
            ("--sine", s.sine != d.sine),
            ("--jacobians", s.jacobians != d.jacobians),
            ("warm_start", s.warm_start),
            ("--model lwr", s.model_learning.is_some()),
            ("[selection]", s.selection != d.selection),
        ],
        TaskKind::Balance => vec![],
    }
}

/// The settings a training accepts only for one primitive: the PMP's κ and via-point
/// velocities; PI² only for a DMP (step-based exploration needs a policy linear in its
/// parameters).
pub fn method_only_settings(s: &TrainSettings) -> Vec<(&'static str, bool)> {
    match s.method {
        MethodKind::Pmp => vec![(
            "--algorithm pi2 (DMP weights only; use --method dmp)",
            s.algorithm == Algorithm::Pi2,
        )],
        MethodKind::Dmp => vec![
            ("--kappa", s.kappa != 0.0),
            ("--fix-via-velocities", !s.via_velocities),
            ("--phases", s.phases != 2),
            ("--replan-every", s.replan_every.is_some()),
            ("--planner-sweeps", s.planner_sweeps.is_some()),
            ("--jacobians (the PMP's planner)", !s.jacobians.is_duals()),
            ("warm_start", s.warm_start),
            ("--model lwr", s.model_learning.is_some()),
        ],
    }
}
