//! `pmp compose`: two primitives at once by adding their intrinsic costs (paper section 5),
//! against combining their movements.
//!
//! The learned push-recovery PMP is combined with a hand-set primitive that asks for
//! something it never saw: the arm at an angle at a time ([`BalancePmp::arm_via_point`]).
//! For each arm target, over the same noisy roll-outs:
//! - `push alone`: the push-recovery PMP (the arm task ignored);
//! - `cost sum`: one plan of the sum of the two intrinsic costs;
//! - `controller average`: the two primitives planned apart and their controllers
//!   averaged, `u = ½ (O¹ + O²) x + ½ (o¹ + o²)` (the linear combination of movements the
//!   paper says usually fails).

use super::balance::{self, BalanceSettings};
use super::{MethodKind, Provenance, TaskKind};
use crate::dynamics::LinearFeedback;
use crate::output::{OutDir, mean_std, num, plot};
use crate::primitives::BalancePmp;
use crate::primitives::balance_pmp::Weighted;
use crate::tasks::balance::{BalanceRollout, BalanceTask};
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

/// Settings of `pmp compose`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ComposeSettings {
    /// The push-recovery PMP's policy file.
    pub policy: String,
    /// When the arm is to be at its target (s).
    pub arm_time: f64,
    /// The arm's targets (rad), one setting each.
    pub arm_targets: Vec<f64>,
    /// The log10 precision of the arm's via-point.
    pub arm_precision: f64,
    /// The arm primitive's weight in the sum.
    pub weight: f64,
    /// Noisy roll-outs per setting and method.
    pub rollouts: usize,
    /// Torque noise σ (N m).
    pub noise: f64,
    /// The push (N s).
    pub force: f64,
    /// The seed of the roll-out noise.
    pub seed: u64,
    /// Output folder; `None`: `results/compose-balance`.
    pub out: Option<std::path::PathBuf>,
}

impl Default for ComposeSettings {
    fn default() -> Self {
        Self {
            policy: balance::DEFAULT_POLICY.into(),
            arm_time: 2.0,
            arm_targets: vec![-1.0, -0.5, 0.5, 1.0, 1.5, 2.0],
            arm_precision: 4.0,
            weight: 1.0,
            rollouts: 100,
            noise: 10.0,
            force: 25.0,
            seed: 1,
            out: None,
        }
    }
}

/// The methods compared, in table order.
pub const METHODS: [&str; 3] = ["push alone", "cost sum", "controller average"];

/// One method at one arm target, over the noisy roll-outs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ComposeRow {
    /// The arm's target (rad).
    pub arm_target: f64,
    /// The method.
    pub method: String,
    /// Roll-outs in which the robot fell.
    pub falls: usize,
    /// Roll-outs.
    pub rollouts: usize,
    /// Mean |arm angle − target| at the arm's time over the roll-outs standing then (NaN
    /// if none is).
    pub arm_error_mean: f64,
    /// The noise-free roll-out's arm error.
    pub arm_error_noise_free: f64,
    /// Mean extrinsic cost (eq. 6) over the roll-outs.
    pub cost_mean: f64,
    /// Its standard deviation.
    pub cost_std: f64,
}

/// What `pmp compose` writes in `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ComposeSummary {
    /// Every method at every target.
    pub rows: Vec<ComposeRow>,
    /// The settings used.
    pub settings: ComposeSettings,
    /// How it was made.
    pub provenance: Provenance,
}

/// The mean arm trajectory of each method at each target, for the figure.
pub struct ComposeResult {
    /// The summary.
    pub summary: ComposeSummary,
    /// (target, method, mean arm angle per step over the standing roll-outs).
    pub arm_means: Vec<(f64, String, Vec<f64>)>,
    /// The task (for its time step).
    pub task: BalanceTask,
}

/// `u = ½ (O¹ + O²) x + ½ (o¹ + o²)`.
fn average(a: &LinearFeedback<8, 4>, b: &LinearFeedback<8, 4>) -> LinearFeedback<8, 4> {
    LinearFeedback {
        gains: a
            .gains
            .iter()
            .zip(&b.gains)
            .map(|(x, y)| 0.5 * (x + y))
            .collect(),
        offsets: a
            .offsets
            .iter()
            .zip(&b.offsets)
            .map(|(x, y)| 0.5 * (x + y))
            .collect(),
    }
}

/// The arm's error at step `k` (0-based) of each roll-out standing then.
fn arm_errors(rs: &[BalanceRollout], k: usize, target: f64) -> Vec<f64> {
    rs.iter()
        .filter(|r| r.states.len() > k && !(r.fallen && r.t_s <= k + 1))
        .map(|r| (r.states[k][0] - target).abs())
        .collect()
}

/// Runs every method at every arm target.
pub fn run(s: &ComposeSettings) -> Result<ComposeResult> {
    super::limits::count(
        "--rollouts",
        s.rollouts,
        1,
        super::limits::MAX_BALANCE_ROLLOUTS,
    )?;
    if s.arm_targets.is_empty() || s.arm_targets.len() > 100 {
        bail!("give 1 to 100 arm targets, not {}", s.arm_targets.len());
    }
    if !(0.0..=1e6).contains(&s.weight) {
        bail!(
            "--weight must be in [0, 1e6], not {}",
            crate::text::show(s.weight)
        );
    }
    if !(-2.0..=4.0).contains(&s.arm_precision) {
        bail!("--arm-precision (log10) must be in [-2, 4], the box of Table A5");
    }
    let base = BalanceSettings {
        policy: s.policy.clone(),
        noise: s.noise,
        force: s.force,
        seed: s.seed,
        rollouts: s.rollouts,
        ..BalanceSettings::default()
    };
    let task = base.task()?;
    let horizon_s = (task.horizon - 1) as f64 * task.dt;
    if !(s.arm_time >= 0.1 && s.arm_time <= horizon_s - 0.1) {
        bail!(
            "--arm-time must lie in [0.1, {}] s, not {}",
            horizon_s - 0.1,
            crate::text::show(s.arm_time)
        );
    }
    let (pmp, kappa) = balance::load_policy(&s.policy, &task)?;
    let k = (s.arm_time / task.dt).round() as usize;
    let alone = balance::plan(&pmp, kappa, &task, None)?;
    let mut rows = vec![];
    let mut arm_means = vec![];
    for &target in &s.arm_targets {
        if !(task.valid[0][0] < target && target < task.valid[0][1]) {
            bail!("arm target {target} is outside the arm's valid range");
        }
        let arm = BalancePmp::arm_via_point(&task, s.arm_time, target, s.arm_precision);
        let arm_part = Weighted {
            weight: s.weight,
            pmp: arm.clone(),
            kappa: 0.0,
        };
        let sum = balance::plan_with(&pmp, kappa, &[arm_part], &task, None)?;
        let arm_alone = balance::plan(&arm, 0.0, &task, None)?;
        let averaged = average(&alone.controller, &arm_alone.controller);
        let controllers: [&LinearFeedback<8, 4>; 3] =
            [&alone.controller, &sum.controller, &averaged];
        for (method, c) in METHODS.iter().zip(controllers) {
            let rs = super::rollouts::rollouts(&task, c, s.rollouts, s.seed, &[]);
            let quiet_task = BalanceTask {
                noise: 0.0,
                ..task.clone()
            };
            let quiet = super::rollouts::rollouts(&quiet_task, c, 1, s.seed, &[]);
            let errs = arm_errors(&rs, k, target);
            let costs: Vec<f64> = rs.iter().map(|r| r.cost.total()).collect();
            let (cm, cs) = mean_std(&costs);
            rows.push(ComposeRow {
                arm_target: target,
                method: method.to_string(),
                falls: rs.iter().filter(|r| r.fallen).count(),
                rollouts: rs.len(),
                arm_error_mean: mean_std(&errs).0,
                arm_error_noise_free: arm_errors(&quiet, k, target)
                    .first()
                    .copied()
                    .unwrap_or(f64::NAN),
                cost_mean: cm,
                cost_std: cs,
            });
            let standing: Vec<&BalanceRollout> = rs.iter().filter(|r| !r.fallen).collect();
            let mean: Vec<f64> = (0..task.horizon)
                .map(|t| {
                    let v: Vec<f64> = standing.iter().map(|r| r.states[t][0]).collect();
                    mean_std(&v).0
                })
                .collect();
            arm_means.push((target, method.to_string(), mean));
        }
    }
    Ok(ComposeResult {
        summary: ComposeSummary {
            rows,
            settings: s.clone(),
            provenance: Provenance::new("compose", s.seed),
        },
        arm_means,
        task,
    })
}

/// Writes `compose.csv`, the arm's mean trajectories, `compose.png` and `summary.json`.
pub fn write(r: &ComposeResult, dir: &OutDir) -> Result<ComposeSummary> {
    let s = &r.summary;
    dir.write_csv(
        "compose.csv",
        &[
            "arm_target",
            "method",
            "falls",
            "rollouts",
            "arm_error_mean",
            "arm_error_noise_free",
            "cost_mean",
            "cost_std",
        ],
        s.rows.iter().map(|x| {
            [
                num(x.arm_target),
                x.method.clone(),
                x.falls.to_string(),
                x.rollouts.to_string(),
                num(x.arm_error_mean),
                num(x.arm_error_noise_free),
                num(x.cost_mean),
                num(x.cost_std),
            ]
        }),
    )?;
    dir.write_csv(
        "arm_means.csv",
        &["arm_target", "method", "t", "arm"],
        r.arm_means.iter().flat_map(|(target, m, v)| {
            v.iter()
                .enumerate()
                .map(move |(t, a)| [num(*target), m.clone(), (t + 1).to_string(), num(*a)])
        }),
    )?;
    // The arm primitives themselves, so that `--with` can add them to any PMP.
    let space = BalancePmp::space(&r.task);
    for &target in &s.settings.arm_targets {
        let arm = BalancePmp::arm_via_point(
            &r.task,
            s.settings.arm_time,
            target,
            s.settings.arm_precision,
        );
        dir.write_json(
            &format!("arm_via_point_{target}.json"),
            &super::policy::PolicyFile::new(
                TaskKind::Balance,
                MethodKind::Pmp,
                &space,
                &arm.theta,
                0.0,
                None,
                Provenance::new("compose (hand-set arm via-point)", 0),
            ),
        )?;
    }
    let targets = &s.settings.arm_targets;
    let series = |f: &dyn Fn(&ComposeRow) -> f64| -> Vec<plot::Band> {
        METHODS
            .iter()
            .map(|m| plot::Band {
                label: m.to_string(),
                x: targets.clone(),
                y: targets
                    .iter()
                    .map(|t| {
                        s.rows
                            .iter()
                            .find(|x| x.method == *m && x.arm_target == *t)
                            .map_or(f64::NAN, f)
                    })
                    .collect(),
                spread: None,
                reference: false,
            })
            .collect()
    };
    let axes = |title: &str, y: &str| plot::Axes {
        title: title.into(),
        x_label: "arm target (rad)".into(),
        y_label: y.into(),
        log_y: false,
        log_x: false,
        y_range: None,
    };
    let mut panels = vec![
        plot::Panel {
            axes: axes(
                &format!(
                    "arm error at t = {} s (standing roll-outs)",
                    s.settings.arm_time
                ),
                "|arm − target| (rad)",
            ),
            bands: series(&|x| x.arm_error_mean),
            background: vec![],
            markers: vec![],
        },
        plot::Panel {
            axes: axes("falls", "roll-outs that fell (%)"),
            bands: series(&|x| 100.0 * x.falls as f64 / x.rollouts as f64),
            background: vec![],
            markers: vec![],
        },
    ];
    // The arm's mean trajectory for the largest target.
    if let Some(&last) = targets.last() {
        let t: Vec<f64> = (0..r.task.horizon).map(|k| k as f64 * r.task.dt).collect();
        panels.push(plot::Panel {
            axes: plot::Axes {
                title: format!("mean arm angle, target {last} at {} s", s.settings.arm_time),
                x_label: "time (s)".into(),
                y_label: "arm (rad)".into(),
                log_y: false,
                log_x: false,
                y_range: None,
            },
            bands: r
                .arm_means
                .iter()
                .filter(|(tg, _, _)| *tg == last)
                .map(|(_, m, v)| plot::Band {
                    label: m.clone(),
                    x: t.clone(),
                    y: v.clone(),
                    spread: None,
                    reference: false,
                })
                .collect(),
            background: vec![],
            markers: vec![plot::Marker {
                label: "arm via-point".into(),
                x: s.settings.arm_time,
                y: last,
            }],
        });
    }
    dir.write_png("compose.png", |p| plot::grid(p, 3, &panels))?;
    dir.write_json("summary.json", s)?;
    Ok(s.clone())
}
