//! `pmp evaluate`: roll a policy out many times on the noisy task (paper Figure 3).
//!
//! Roll-out `i` draws its noise from stream `(seed, EVAL_NOISE, i)`, so two policies
//! evaluated with the same seed meet the same noise.

use super::{MethodKind, Provenance, TaskKind, load_via_point_policy};
use crate::output::{OutDir, mean_std, num, plot};
use crate::tasks::{Rollout, ViaPointTask, via_point::COST_LABELS};
use anyhow::Result;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Settings of `pmp evaluate`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvaluateSettings {
    /// The task.
    pub task: TaskKind,
    /// The primitive.
    pub method: MethodKind,
    /// `optimal` or a policy file.
    pub policy: String,
    /// Number of roll-outs.
    pub rollouts: usize,
    /// The task's noise σ.
    pub noise: f64,
    /// The seed of the roll-out noise.
    pub seed: u64,
    /// Overrides the policy's κ.
    pub kappa: Option<f64>,
    /// Output folder; `None`: `results/evaluate-<task>-<method>`.
    pub out: Option<PathBuf>,
}

impl Default for EvaluateSettings {
    fn default() -> Self {
        Self {
            task: TaskKind::ViaPoint,
            method: MethodKind::Pmp,
            policy: "optimal".into(),
            rollouts: 1000,
            noise: 20.0,
            seed: 1,
            kappa: None,
            out: None,
        }
    }
}

impl EvaluateSettings {
    /// The output folder in force.
    pub fn out_dir(&self) -> PathBuf {
        self.out.clone().unwrap_or_else(|| {
            PathBuf::from(format!("results/evaluate-{}-{}", self.task, self.method))
        })
    }
}

/// The roll-outs of one evaluation.
pub struct EvaluateResult {
    /// The settings used.
    pub settings: EvaluateSettings,
    /// Where the policy came from.
    pub source: String,
    /// The roll-outs.
    pub rollouts: Vec<Rollout<2, 1>>,
    /// The exact expected cost of the controller.
    pub expected_cost: f64,
    /// The exact position variance of the closed loop at every step.
    pub exact_variance: Vec<f64>,
    /// The task.
    pub task: ViaPointTask,
}

/// Plans the policy once and rolls it out.
pub fn run(settings: &EvaluateSettings) -> Result<EvaluateResult> {
    super::limits::count(
        "--rollouts",
        settings.rollouts,
        1,
        super::limits::MAX_ROLLOUTS,
    )?;
    let task = ViaPointTask {
        noise: settings.noise,
        ..ViaPointTask::default()
    };
    task.validate().map_err(anyhow::Error::msg)?;
    let (policy, source) =
        load_via_point_policy(settings.method, &settings.policy, settings.kappa)?;
    let controller = policy.controller(&task)?;
    let rollouts =
        super::rollouts::rollouts(&task, &controller, settings.rollouts, settings.seed, &[]);
    Ok(EvaluateResult {
        settings: settings.clone(),
        source,
        rollouts,
        expected_cost: task.expected_cost(&controller),
        exact_variance: task.closed_loop_variance(&controller),
        task,
    })
}

/// The paper's figure for an evaluation: the optimal policies of Figure 3 at σ = 20, the
/// best learned ones otherwise, the spec's optimum without noise.
fn paper_reference(method: MethodKind, noise: f64, policy: &str) -> Option<super::paper::Reported> {
    let key = match (noise, policy == "optimal") {
        (20.0, true) => format!("via-point/fig3/{method}-optimal"),
        (20.0, false) => format!("via-point/best/{method}"),
        (0.0, _) => "via-point/spec/noise-free".into(),
        _ => return None,
    };
    super::paper::reported(&key)
}

/// The via-point and the target of the task, as plot markers (time index, position).
pub fn task_markers(task: &ViaPointTask) -> Vec<plot::Marker> {
    vec![
        plot::Marker {
            label: format!("via-point ({}, {})", task.via_index, task.via_point),
            x: task.via_index as f64,
            y: task.via_point,
        },
        plot::Marker {
            label: format!("target ({}, {})", task.horizon, task.target),
            x: task.horizon as f64,
            y: task.target,
        },
    ]
}

/// Per-step mean and variance of the position over roll-outs.
pub fn position_moments(rollouts: &[Rollout<2, 1>]) -> (Vec<f64>, Vec<f64>) {
    let steps = rollouts[0].states.len();
    (0..steps)
        .map(|k| {
            let col: Vec<f64> = rollouts.iter().map(|r| r.states[k][0]).collect();
            let (m, sd) = mean_std(&col);
            (m, sd * sd)
        })
        .unzip()
}

/// Writes every output of an evaluation into `dir`; returns the summary.
pub fn write(result: &EvaluateResult, dir: &OutDir) -> Result<EvaluateSummary> {
    let s = &result.settings;
    let task = &result.task;
    dir.write_csv(
        "rollouts.csv",
        &["rollout", "t", "phi", "phidot", "u"],
        result.rollouts.iter().enumerate().flat_map(|(i, r)| {
            r.states.iter().enumerate().map(move |(k, x)| {
                let u = r.controls.get(k).map_or(String::new(), |u| num(u[0]));
                [i.to_string(), (k + 1).to_string(), num(x[0]), num(x[1]), u]
            })
        }),
    )?;
    let mut header = vec!["rollout", "cost"];
    header.extend(COST_LABELS);
    dir.write_csv(
        "costs.csv",
        &header,
        result.rollouts.iter().enumerate().map(|(i, r)| {
            let mut row = vec![i.to_string(), num(r.cost.total())];
            row.extend(r.cost.values.iter().map(|v| num(*v)));
            row
        }),
    )?;

    let t: Vec<f64> = (0..task.horizon).map(|k| (k + 1) as f64).collect();
    let markers = task_markers(task);
    let (mean, var) = position_moments(&result.rollouts);
    let shown: Vec<(Vec<f64>, Vec<f64>)> = result
        .rollouts
        .iter()
        .take(100)
        .map(|r| (t.clone(), r.states.iter().map(|x| x[0]).collect()))
        .collect();
    dir.write_png("trajectories.png", |p| {
        plot::lines(
            p,
            &plot::Axes {
                title: format!(
                    "{}, {} of {} roll-outs (σ = {})",
                    s.method.to_string().to_uppercase(),
                    shown.len(),
                    result.rollouts.len(),
                    s.noise
                ),
                x_label: "time index t".into(),
                y_label: "position φ".into(),
                log_y: false,
                log_x: false,
                y_range: None,
            },
            &[plot::Band {
                label: "mean".into(),
                x: t.clone(),
                y: mean.clone(),
                spread: None,
                reference: false,
            }],
            &shown,
            &markers,
        )
    })?;
    dir.write_png("variance.png", |p| {
        plot::lines(
            p,
            &plot::Axes {
                title: format!(
                    "{}, position variance over {} roll-outs (σ = {})",
                    s.method.to_string().to_uppercase(),
                    result.rollouts.len(),
                    s.noise
                ),
                x_label: "time index t".into(),
                y_label: "variance of φ".into(),
                log_y: false,
                log_x: false,
                y_range: None,
            },
            &[
                plot::Band {
                    label: "roll-outs".into(),
                    x: t.clone(),
                    y: var.clone(),
                    spread: None,
                    reference: false,
                },
                plot::Band {
                    label: "exact (closed loop)".into(),
                    x: t.clone(),
                    y: result.exact_variance.clone(),
                    spread: None,
                    reference: false,
                },
            ],
            &[],
            &[],
        )
    })?;
    dir.write_csv(
        "variance.csv",
        &["t", "mean_phi", "var_phi", "exact_var_phi"],
        (0..task.horizon).map(|k| {
            [
                (k + 1).to_string(),
                num(mean[k]),
                num(var[k]),
                num(result.exact_variance[k]),
            ]
        }),
    )?;

    let summary = EvaluateSummary {
        task: s.task,
        method: s.method,
        policy: result.source.clone(),
        cost: super::rollouts::CostSummary::of(&result.rollouts),
        expected_cost_exact: result.expected_cost,
        paper: paper_reference(s.method, s.noise, &s.policy),
        settings: s.clone(),
        provenance: Provenance::new("evaluate", s.seed),
    };
    dir.write_json("summary.json", &summary)?;
    Ok(summary)
}

/// What `evaluate` on the via-point task hands on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvaluateSummary {
    /// The task.
    pub task: TaskKind,
    /// The primitive.
    pub method: MethodKind,
    /// Where the policy came from.
    pub policy: String,
    /// The roll-outs' costs.
    #[serde(flatten)]
    pub cost: super::rollouts::CostSummary,
    /// The exact expected cost of the controller (the closed loop is linear).
    pub expected_cost_exact: f64,
    /// What the paper reports.
    pub paper: Option<super::paper::Reported>,
    /// The settings used.
    pub settings: EvaluateSettings,
    /// How it was made.
    pub provenance: Provenance,
}
