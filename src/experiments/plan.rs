//! `pmp plan`: run the planner once and write its controller and planned trajectory.

use super::{Provenance, load_via_point_pmp};
use crate::output::{OutDir, num, plot};
use crate::planner::{AicoSettings, Plan};
use crate::tasks::ViaPointTask;
use anyhow::Result;
use serde_json::{Value, json};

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
