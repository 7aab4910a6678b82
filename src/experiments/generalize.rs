//! `pmp generalize`: a learned policy, unchanged, applied to new starts or targets
//! (paper section 4.1.3, Figure 5). The PMP re-plans with its learned via-point and the
//! new start state or final via-point; the DMP moves its start `y_1` or its goal `g`, as
//! Pastor's formulation does.
//!
//! The via-point closed loop is linear with zero-mean noise, so a setting's mean
//! trajectory is its noise-free roll-out and its expected cost is computed exactly.

use super::{MethodKind, Provenance, TaskKind, load_via_point_policy};
use crate::output::{OutDir, num, plot};
use crate::rng;
use crate::tasks::{Task, ViaPointTask};
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

use std::path::PathBuf;

/// Settings of `pmp generalize` on the via-point task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeneralizeSettings {
    /// The task.
    pub task: TaskKind,
    /// The primitive.
    pub method: MethodKind,
    /// `optimal` or a policy file.
    pub policy: String,
    /// New start positions φ_1 (the target stays at the task's).
    pub start: Vec<f64>,
    /// New target positions φ_T (the start stays at the task's).
    pub target: Vec<f64>,
    /// The task noise σ for the expected cost.
    pub noise: f64,
    /// Output folder; `None`: `results/generalize-<task>-<method>`.
    pub out: Option<PathBuf>,
}

impl Default for GeneralizeSettings {
    fn default() -> Self {
        Self {
            task: TaskKind::ViaPoint,
            method: MethodKind::Pmp,
            policy: "optimal".into(),
            start: vec![],
            target: vec![],
            noise: 20.0,
            out: None,
        }
    }
}

impl GeneralizeSettings {
    /// The output folder in force.
    pub fn out_dir(&self) -> PathBuf {
        self.out.clone().unwrap_or_else(|| {
            PathBuf::from(format!("results/generalize-{}-{}", self.task, self.method))
        })
    }
}

/// One new setting and how the policy did there.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SettingResult {
    /// Start position φ_1.
    pub start: f64,
    /// Target position φ_T.
    pub target: f64,
    /// |mean φ_30 - g_v|.
    pub via_point_error: f64,
    /// The exact expected extrinsic cost at the settings' noise.
    pub cost: f64,
    /// The mean positions φ_1 .. φ_T (in `mean_trajectories.csv`, not the summary).
    #[serde(skip)]
    pub mean: Vec<f64>,
}

/// Applies the policy to every setting.
pub fn run(s: &GeneralizeSettings) -> Result<(Vec<SettingResult>, String, ViaPointTask)> {
    if s.start.is_empty() && s.target.is_empty() {
        bail!("give new starts (--start PHI ...) or new targets (--target PHI ...)");
    }
    let base = ViaPointTask {
        noise: s.noise,
        ..ViaPointTask::default()
    };
    base.validate().map_err(anyhow::Error::msg)?;
    let mut tasks = vec![];
    for &p in &s.start {
        tasks.push(ViaPointTask {
            start: p,
            ..base.clone()
        });
    }
    for &p in &s.target {
        tasks.push(ViaPointTask {
            target: p,
            ..base.clone()
        });
    }
    for t in &tasks {
        t.validate().map_err(anyhow::Error::msg)?;
    }
    let (policy, source) = load_via_point_policy(s.method, &s.policy, None)?;
    let mut out = vec![];
    for t in tasks {
        let controller = policy.controller(&t)?;
        let quiet = ViaPointTask {
            noise: 0.0,
            ..t.clone()
        };
        let r = quiet.rollout(&controller, &mut rng::stream(0, &[]));
        let mean: Vec<f64> = r.states.iter().map(|x| x[0]).collect();
        out.push(SettingResult {
            start: t.start,
            target: t.target,
            via_point_error: (mean[t.via_index - 1] - t.via_point).abs(),
            cost: t.expected_cost(&controller),
            mean,
        });
    }
    Ok((out, source, base))
}

/// Writes `generalize.csv`, `mean_trajectories.csv`, `generalize.png` and `summary.json`.
pub fn write(
    s: &GeneralizeSettings,
    results: &[SettingResult],
    source: &str,
    task: &ViaPointTask,
    dir: &OutDir,
) -> Result<GeneralizeSummary> {
    dir.write_csv(
        "generalize.csv",
        &["setting", "start", "target", "via_point_error", "cost"],
        results.iter().enumerate().map(|(i, r)| {
            [
                i.to_string(),
                num(r.start),
                num(r.target),
                num(r.via_point_error),
                num(r.cost),
            ]
        }),
    )?;
    dir.write_csv(
        "mean_trajectories.csv",
        &["setting", "start", "target", "t", "phi"],
        results.iter().enumerate().flat_map(|(i, r)| {
            r.mean.iter().enumerate().map(move |(k, p)| {
                [
                    i.to_string(),
                    num(r.start),
                    num(r.target),
                    (k + 1).to_string(),
                    num(*p),
                ]
            })
        }),
    )?;
    let t: Vec<f64> = (1..=task.horizon).map(|k| k as f64).collect();
    let bands: Vec<plot::Band> = results
        .iter()
        .map(|r| plot::Band {
            label: format!("φ_1 = {}, φ_T = {}", r.start, r.target),
            x: t.clone(),
            y: r.mean.clone(),
            spread: None,
            reference: false,
        })
        .collect();
    dir.write_png("generalize.png", |p| {
        plot::lines(
            p,
            &plot::Axes {
                title: format!(
                    "{}: mean trajectories for new starts and targets",
                    s.method.to_string().to_uppercase()
                ),
                x_label: "time index t".into(),
                y_label: "position φ".into(),
                log_y: false,
                log_x: false,
                y_range: None,
            },
            &bands,
            &[],
            &[plot::Marker {
                label: format!("via-point ({}, {})", task.via_index, task.via_point),
                x: task.via_index as f64,
                y: task.via_point,
            }],
        )
    })?;
    let summary = GeneralizeSummary {
        task: s.task,
        method: s.method,
        policy: source.to_string(),
        settings: results.to_vec(),
        via_point_error_max: results
            .iter()
            .map(|r| r.via_point_error)
            .fold(0.0, f64::max),
        paper: super::paper::reported(&format!("via-point/fig5/{}", s.method)),
        run_settings: s.clone(),
        provenance: Provenance::new("generalize", 0),
    };
    dir.write_json("summary.json", &summary)?;
    Ok(summary)
}

/// What `generalize` on the via-point task hands on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeneralizeSummary {
    /// The task.
    pub task: TaskKind,
    /// The primitive.
    pub method: MethodKind,
    /// Where the policy came from.
    pub policy: String,
    /// Every start and target.
    pub settings: Vec<SettingResult>,
    /// The largest via-point error over the settings.
    pub via_point_error_max: f64,
    /// What the paper reports (Figure 5).
    pub paper: Option<super::paper::Reported>,
    /// The settings used.
    pub run_settings: GeneralizeSettings,
    /// How it was made.
    pub provenance: Provenance,
}
