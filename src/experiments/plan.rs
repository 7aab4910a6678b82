//! `pmp plan`: run the planner once and write its controller and planned trajectory.

use super::{Provenance, TaskKind, load_via_point_pmp};
use crate::output::{OutDir, num, plot};
use crate::planner::{AicoSettings, Plan};
use crate::primitives::BalancePmpPrimitive;
use crate::tasks::{BalanceTask, ViaPointTask};
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::path::PathBuf;

/// Settings of `pmp plan` (flags or a TOML config). Each task takes only its own keys.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanSettings {
    /// The task.
    pub task: TaskKind,
    /// `optimal` (via-point: the hand-set row of Table 1; balance: the trained PMP) or a
    /// policy file.
    pub policy: String,
    /// Via-point: the noise σ for the expected cost in the summary (default 20).
    pub noise: Option<f64>,
    /// Override the policy's within-phase state weight κ.
    pub kappa: Option<f64>,
    /// Balance: the push (N s, default 25).
    pub force: Option<f64>,
    /// Balance: the arm's angle before the push (default 0).
    pub arm_start: Option<f64>,
    /// Balance: the arm's angle in the rest via-point (default 0).
    pub arm_target: Option<f64>,
    /// Balance: the ankle's valid range `[-A, A]` (default 0.6).
    pub ankle_range: Option<f64>,
    /// Balance: coarse to fine, a first plan on a grid this many times coarser
    /// ([`AicoSettings::coarse`]; default 1, not).
    pub coarse: Option<usize>,
    /// Balance: a step keeps its linearisation where its point has moved by at most this
    /// (relative; [`AicoSettings::reuse_linearisation`]; default 0, only where it has not
    /// moved).
    pub keep_linearisations: Option<f64>,
    /// Balance: short first, a first plan over the first this many seconds of the
    /// horizon, its last state paying the final cost ([`AicoSettings::short_first`];
    /// default: not).
    pub short_first: Option<f64>,
    /// Balance: how the planner's linearisations differentiate the robot
    /// ([`crate::dynamics::Jacobians`]; default: dual numbers).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jacobians: Option<crate::dynamics::Jacobians>,
    /// Output folder; `None`: `results/plan-<task>`.
    pub out: Option<PathBuf>,
}

impl Default for PlanSettings {
    fn default() -> Self {
        Self {
            task: TaskKind::ViaPoint,
            policy: "optimal".into(),
            noise: None,
            kappa: None,
            force: None,
            arm_start: None,
            arm_target: None,
            ankle_range: None,
            coarse: None,
            keep_linearisations: None,
            short_first: None,
            jacobians: None,
            out: None,
        }
    }
}

impl PlanSettings {
    /// Refuses the settings that do not apply to the task, naming them.
    pub fn check(&self) -> Result<()> {
        if let Some(k) = self.kappa
            && !(0.0..=1e6).contains(&k)
        {
            bail!(
                "--kappa must be a number in [0, 1e6], not {}",
                crate::text::show(k)
            );
        }
        let balance_only = [
            ("--force", self.force.is_some()),
            ("--arm-start", self.arm_start.is_some()),
            ("--arm-target", self.arm_target.is_some()),
            ("--ankle-range", self.ankle_range.is_some()),
            ("--coarse", self.coarse.is_some()),
            ("--keep-linearisations", self.keep_linearisations.is_some()),
            ("--short-first", self.short_first.is_some()),
            ("--jacobians", self.jacobians.is_some()),
        ];
        if let Some(f) = self.coarse
            && !(1..=Self::COARSE_MAX).contains(&f)
        {
            bail!(
                "--coarse must be between 1 and {}, not {f}",
                Self::COARSE_MAX
            );
        }
        if let Some(t) = self.keep_linearisations
            && !(0.0..=1.0).contains(&t)
        {
            bail!(
                "--keep-linearisations must be a number in [0, 1], not {}",
                crate::text::show(t)
            );
        }
        match self.task {
            TaskKind::ViaPoint => {
                if let Some((flag, _)) = balance_only.iter().find(|f| f.1) {
                    bail!("{flag} is a balance setting; the via-point task has none");
                }
            }
            TaskKind::Balance => {
                if self.noise.is_some() {
                    bail!(
                        "--noise does not apply to a balance plan (the planner plans without noise; evaluate rolls out with it)"
                    );
                }
            }
        }
        Ok(())
    }

    /// The coarsest grid `--coarse` takes: 50 times coarser leaves the robot's 500 steps
    /// 11 coarse ones.
    pub const COARSE_MAX: usize = 50;

    /// The balancing PMP's planner on `task` with these settings' options (README,
    /// "Speed"); an error names a short-first horizon that is not inside the task's.
    pub fn planner(&self, task: &BalanceTask) -> Result<AicoSettings> {
        let d = BalancePmpPrimitive::planner_settings();
        let mut short_first = d.short_first;
        if let Some(s) = self.short_first {
            // At least one step, and short of the whole horizon.
            let whole = (task.horizon - 1) as f64 * task.dt;
            if !(s >= task.dt && s < whole) {
                bail!(
                    "--short-first must be a time in [{}, {whole}) s, inside the horizon, not {}",
                    task.dt,
                    crate::text::show(s)
                );
            }
            short_first = (s / task.dt).round() as usize + 1;
        }
        Ok(AicoSettings {
            coarse: self.coarse.unwrap_or(d.coarse),
            reuse_linearisation: self.keep_linearisations.unwrap_or(d.reuse_linearisation),
            short_first,
            ..d
        })
    }

    /// The balancing task these settings describe.
    pub fn balance_task(&self) -> Result<BalanceTask> {
        let d = BalanceTask::default();
        let task = BalanceTask {
            robot: crate::dynamics::FourLink {
                jacobians: self.jacobians.unwrap_or_default(),
                ..d.robot.clone()
            },
            force: self.force.unwrap_or(d.force),
            arm_start: self.arm_start.unwrap_or(d.arm_start),
            arm_target: self.arm_target.unwrap_or(d.arm_target),
            ..d
        }
        .with_ankle_range(
            self.ankle_range
                .unwrap_or(BalanceTask::default().valid[3][1]),
        );
        task.validate().map_err(anyhow::Error::msg)?;
        Ok(task)
    }

    /// The output folder in force.
    pub fn out_dir(&self) -> PathBuf {
        self.out
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("results/plan-{}", self.task)))
    }
}

/// Plans `policy` (`optimal` or a policy file) on the via-point task.
pub fn run(
    policy: &str,
    kappa: Option<f64>,
    noise: f64,
) -> Result<(Plan<2, 1>, ViaPointTask, String)> {
    let task = ViaPointTask {
        noise,
        ..ViaPointTask::default()
    };
    task.validate().map_err(anyhow::Error::msg)?;
    let (pmp, kappa, source) = load_via_point_pmp(policy, kappa)?;
    let plan = pmp.plan(&task, kappa, &AicoSettings::default())?;
    Ok((plan, task, source))
}

/// Writes `controller.csv`, `trajectory.csv` and `summary.json`.
pub fn write(plan: &Plan<2, 1>, task: &ViaPointTask, source: &str, dir: &OutDir) -> Result<Value> {
    dir.write_csv(
        "controller.csv",
        &["t", "O_0_0", "O_0_1", "o_0"],
        (0..plan.controller.len()).map(|k| {
            let (g, o) = (&plan.controller.gains[k], &plan.controller.offsets[k]);
            [
                (k + 1).to_string(),
                num(g[(0, 0)]),
                num(g[(0, 1)]),
                num(o[0]),
            ]
        }),
    )?;
    dir.write_csv(
        "trajectory.csv",
        &["t", "phi", "phidot", "u", "var_phi", "var_phidot"],
        plan.mean.iter().enumerate().map(|(k, x)| {
            let u = plan.controls.get(k).map_or(String::new(), |u| num(u[0]));
            let c = &plan.covariance[k];
            [
                (k + 1).to_string(),
                num(x[0]),
                num(x[1]),
                u,
                num(c[(0, 0)]),
                num(c[(1, 1)]),
            ]
        }),
    )?;
    let t: Vec<f64> = (1..=plan.mean.len()).map(|k| k as f64).collect();
    dir.write_png("trajectory.png", |p| {
        plot::lines(
            p,
            &plot::Axes {
                title: "AICO plan: belief mean ± std of the position".into(),
                x_label: "time index t".into(),
                y_label: "position φ".into(),
                log_y: false,
                log_x: false,
                y_range: None,
            },
            &[plot::Band {
                label: "planned mean (belief)".into(),
                x: t.clone(),
                y: plan.mean.iter().map(|x| x[0]).collect(),
                spread: Some(
                    plan.covariance
                        .iter()
                        .map(|c| c[(0, 0)].max(0.0).sqrt())
                        .collect(),
                ),
                reference: false,
            }],
            &[],
            &super::evaluate::task_markers(task),
        )
    })?;
    let summary = json!({
        "task": "via-point",
        "policy": source,
        "sweeps": plan.sweeps,
        "converged": plan.converged,
        "intrinsic_cost": plan.cost,
        "expected_extrinsic_cost": task.expected_cost(&plan.controller),
        "noise": task.noise,
        "provenance": Provenance::new("plan", 0),
    });
    dir.write_json("summary.json", &summary)?;
    Ok(summary)
}
