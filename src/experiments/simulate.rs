//! `pmp simulate --task balance`: replays an open-loop torque sequence on the robot
//! after the push (a check of the simulator against the paper's Table A6, and a way to
//! drive the robot with torques from elsewhere).

use super::{Provenance, TaskKind};
use crate::output::{OutDir, num, plot};
use crate::rng;
use crate::tasks::Task;
use crate::tasks::balance::{BalanceRollout, BalanceTask, COST_LABELS, JOINTS, Torques};
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Settings of `pmp simulate` (flags or a TOML config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulateSettings {
    /// The task (only balance has a simulator to replay).
    pub task: TaskKind,
    /// The push (N s).
    pub force: f64,
    /// The arm's angle before the push.
    pub arm_start: f64,
    /// `zero` or a CSV of torques, one row per control step.
    pub controls: String,
    /// Output folder; `None`: `results/simulate-balance`.
    pub out: Option<PathBuf>,
}

impl Default for SimulateSettings {
    fn default() -> Self {
        Self {
            task: TaskKind::Balance,
            force: 25.0,
            arm_start: 0.0,
            controls: "zero".into(),
            out: None,
        }
    }
}

/// The picture of one balancing trajectory: the four joint angles over time (a fall
/// marked), and the applied torques with their limits.
pub fn trajectory_picture(
    dir: &OutDir,
    name: &str,
    task: &BalanceTask,
    states: &[crate::tasks::balance::State],
    controls: &[Torques],
    title: &str,
) -> Result<()> {
    let t = |n: usize| (0..n).map(|k| k as f64 * task.dt).collect::<Vec<_>>();
    let end = task.dt * task.horizon as f64;
    let mut panels = vec![];
    for (j, joint) in JOINTS.iter().enumerate() {
        let [lo, hi] = task.valid[j];
        panels.push(plot::Panel {
            axes: plot::Axes {
                title: format!("{title}: {joint} angle"),
                x_label: "time (s)".into(),
                y_label: "rad".into(),
                log_y: false,
                log_x: false,
                y_range: None,
            },
            bands: vec![plot::Band {
                label: format!("{joint} (grey: valid range [{lo}, {hi}])"),
                x: t(states.len()),
                y: states.iter().map(|x| x[j]).collect(),
                spread: None,
                reference: false,
            }],
            background: vec![
                (vec![0.0, end], vec![lo, lo]),
                (vec![0.0, end], vec![hi, hi]),
            ],
            markers: vec![],
        });
    }
    for (j, joint) in JOINTS.iter().enumerate() {
        let lim = task.torque_limits[j];
        panels.push(plot::Panel {
            axes: plot::Axes {
                title: format!("{joint} torque"),
                x_label: "time (s)".into(),
                y_label: "N m".into(),
                log_y: false,
                log_x: false,
                y_range: None,
            },
            bands: vec![plot::Band {
                label: format!("{joint} torque (grey: limits ±{lim})"),
                x: t(controls.len()),
                y: controls.iter().map(|u| u[j]).collect(),
                spread: None,
                reference: false,
            }],
            background: vec![
                (vec![0.0, end], vec![lim, lim]),
                (vec![0.0, end], vec![-lim, -lim]),
            ],
            markers: vec![],
        });
    }
    dir.write_png(name, |p| plot::grid(p, 4, &panels))?;
    Ok(())
}

/// Reads a torque file: one row per control step (T - 1 of them), one column per joint
/// in state order, optionally preceded by a `t` column; a header row is allowed.
pub fn read_torques(path: &Path, steps: usize) -> Result<Vec<Torques>> {
    let text = super::read_text(path, super::MAX_SETTINGS_FILE, "torque file")?;
    let mut rows = vec![];
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(|f| f.trim()).collect();
        let parsed: Result<Vec<f64>, _> = fields.iter().map(|f| f.parse::<f64>()).collect();
        let Ok(values) = parsed else {
            if i == 0 {
                continue; // a header
            }
            bail!(
                "torque file {}: line {} is not a row of numbers",
                path.display(),
                i + 1
            );
        };
        let v = match values.len() {
            4 => values,
            5 => values[1..].to_vec(),
            n => bail!(
                "torque file {}: line {} has {n} columns, expected 4 torques (or t and 4 torques)",
                path.display(),
                i + 1
            ),
        };
        if !v.iter().all(|x| x.is_finite()) {
            bail!(
                "torque file {}: line {} has a non-finite torque",
                path.display(),
                i + 1
            );
        }
        rows.push(Torques::new(v[0], v[1], v[2], v[3]));
    }
    if rows.len() != steps {
        bail!(
            "torque file {} has {} rows, expected {steps} (one per control step)",
            path.display(),
            rows.len()
        );
    }
    Ok(rows)
}

/// Replays `torques` (zero when `None`) without noise.
pub fn run(task: &BalanceTask, torques: Option<&[Torques]>) -> Result<BalanceRollout> {
    task.validate().map_err(anyhow::Error::msg)?;
    let quiet = BalanceTask {
        noise: 0.0,
        ..task.clone()
    };
    Ok(quiet.rollout(
        &|k: usize, _: &crate::tasks::balance::State| torques.map_or(Torques::zeros(), |t| t[k]),
        &mut rng::stream(0, &[]),
    ))
}

/// Writes a balancing trajectory as CSV (first row: the state right after the push).
pub fn write_trajectory(dir: &OutDir, name: &str, r: &BalanceRollout) -> Result<()> {
    let mut header = vec!["t".to_string()];
    header.extend(JOINTS.iter().map(|j| j.to_string()));
    header.extend(JOINTS.iter().map(|j| format!("{j}_vel")));
    let refs: Vec<&str> = header.iter().map(|s| s.as_str()).collect();
    dir.write_csv(
        name,
        &refs,
        r.states.iter().enumerate().map(|(k, x)| {
            let mut row = vec![(k + 1).to_string()];
            row.extend(x.iter().map(|v| num(*v)));
            row
        }),
    )?;
    Ok(())
}

/// Writes `trajectory.csv` and `summary.json`.
pub fn write(task: &BalanceTask, r: &BalanceRollout, source: &str, dir: &OutDir) -> Result<Value> {
    write_trajectory(dir, "trajectory.csv", r)?;
    trajectory_picture(
        dir,
        "trajectory.png",
        task,
        &r.states,
        &r.controls,
        &format!("torques {source}{}", if r.fallen { " (fell)" } else { "" }),
    )?;
    let components: serde_json::Map<String, Value> = COST_LABELS
        .iter()
        .zip(&r.cost.values)
        .map(|(l, v)| (l.to_string(), json!(v)))
        .collect();
    let summary = json!({
        "task": "balance",
        "controls": source,
        "fallen": r.fallen,
        "t_s": r.t_s,
        "cost": r.cost.total(),
        "components": components,
        "initial_velocities": &r.states[0].as_slice()[4..],
        "initial_velocities_x100_over_F": r.states[0].as_slice()[4..].iter().map(|v| v * 100.0 / task.force).collect::<Vec<_>>(),
        "settings": {"arm_start": task.arm_start, "force": task.force},
        "provenance": Provenance::new("simulate", 0),
    });
    dir.write_json("summary.json", &summary)?;
    Ok(summary)
}
