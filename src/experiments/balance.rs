//! The balancing task's experiments (paper section 4.2): `evaluate`, `plan` and
//! `generalize` for a learned PMP, with the pictures of Figures 7, 8, 10, 11 and 14.

use super::objective::BalanceObjective;
use super::policy::PolicyFile;
use super::simulate::write_trajectory;
use super::{MethodKind, Provenance, TaskKind};
use crate::output::{OutDir, mean_std, num, plot};
use crate::planner::Plan;
use crate::primitives::BalancePmp;
use crate::rng::{self, purpose};
use crate::tasks::balance::{BalanceRollout, BalanceTask, COST_LABELS, JOINTS};
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Where `train --task balance` leaves its best policy, the default policy elsewhere.
pub const DEFAULT_POLICY: &str = "results/train-balance-pmp-cma/best_policy.json";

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
    /// The seed of the roll-out noise.
    pub seed: u64,
    /// Generalisation: final arm angles (Figure 10).
    pub arm_target: Vec<f64>,
    /// Generalisation: initial arm angles (Figure 11).
    pub arm_starts: Vec<f64>,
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
            seed: 1,
            arm_target: vec![],
            arm_starts: vec![],
            out: None,
        }
    }
}

impl BalanceSettings {
    /// The task these settings describe.
    pub fn task(&self) -> Result<BalanceTask> {
        let t = BalanceTask {
            noise: self.noise,
            force: self.force,
            arm_start: self.arm_start,
            ..BalanceTask::default()
        };
        t.validate().map_err(anyhow::Error::msg)?;
        Ok(t)
    }
}

/// Reads a balancing PMP policy file.
pub fn load_policy(path: &str) -> Result<(BalancePmp, f64)> {
    let p = Path::new(path);
    if path == DEFAULT_POLICY && !p.exists() {
        bail!(
            "no policy at {DEFAULT_POLICY}: run `pmp train --task balance` first, or give --policy FILE"
        );
    }
    let space = BalancePmp::space(&BalanceTask::default());
    let (file, theta) = PolicyFile::load(p, TaskKind::Balance, MethodKind::Pmp, &space)?;
    Ok((BalancePmp { theta }, file.kappa))
}

/// Plans a policy for a task with the training's planner settings.
pub fn plan(pmp: &BalancePmp, kappa: f64, task: &BalanceTask) -> Result<Plan<8, 4>> {
    Ok(pmp.plan(
        task,
        kappa,
        BalanceObjective::STIFFNESS,
        &BalanceObjective::planner_settings(),
    )?)
}

/// The roll-outs of one evaluation.
pub struct BalanceEvaluation {
    /// The task.
    pub task: BalanceTask,
    /// The policy.
    pub pmp: BalancePmp,
    /// The plan.
    pub plan: Plan<8, 4>,
    /// The roll-outs.
    pub rollouts: Vec<BalanceRollout>,
}

/// Plans the policy once and rolls it out `rollouts` times.
pub fn evaluate(s: &BalanceSettings) -> Result<BalanceEvaluation> {
    if s.rollouts == 0 {
        bail!("--rollouts must be at least 1");
    }
    let task = s.task()?;
    let (pmp, kappa) = load_policy(&s.policy)?;
    let plan = plan(&pmp, kappa, &task)?;
    let rollouts = (0..s.rollouts)
        .map(|i| {
            task.rollout(
                |k, x| plan.controller.control(k, x),
                &mut rng::stream(s.seed, &[purpose::EVAL_NOISE, i as u64]),
            )
        })
        .collect();
    Ok(BalanceEvaluation {
        task,
        pmp,
        plan,
        rollouts,
    })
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
pub fn write_evaluation(s: &BalanceSettings, e: &BalanceEvaluation, dir: &OutDir) -> Result<Value> {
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
    for (j, name) in JOINTS.iter().enumerate() {
        let (mean, var) = moments(&e.rollouts, |r, k| r.states.get(k).map(|x| x[j]));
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
        };
        angle_panels.push(plot::Panel {
            axes: axes(format!("{name} angle"), "rad"),
            bands: vec![plot::Band {
                label: "mean".into(),
                x: t.clone(),
                y: mean,
                spread: None,
            }],
            background,
            markers: vec![via_marker(&e.pmp, task, j)],
        });
        let vmax = var.iter().copied().fold(0.0, f64::max);
        var_panels.push(plot::Panel {
            axes: axes(format!("{name}: variance of the angle"), "rad²"),
            bands: vec![plot::Band {
                label: "roll-outs".into(),
                x: t.clone(),
                y: var,
                spread: None,
            }],
            background: vec![],
            markers: vec![plot::Marker {
                label: "via-point time".into(),
                x: e.pmp.theta[0].round_to(task.dt),
                y: 0.5 * vmax,
            }],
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
                },
                plot::Band {
                    label: format!("limits ±{lim}"),
                    x: vec![0.0, task.dt * task.horizon as f64],
                    y: vec![lim, lim],
                    spread: None,
                },
                plot::Band {
                    label: format!("-{lim}"),
                    x: vec![0.0, task.dt * task.horizon as f64],
                    y: vec![-lim, -lim],
                    spread: None,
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

    let costs: Vec<f64> = e.rollouts.iter().map(|r| r.cost.total()).collect();
    let (m, sd) = mean_std(&costs);
    let components: serde_json::Map<String, Value> = COST_LABELS
        .iter()
        .enumerate()
        .map(|(j, l)| {
            (
                l.to_string(),
                json!(
                    mean_std(
                        &e.rollouts
                            .iter()
                            .map(|r| r.cost.values[j])
                            .collect::<Vec<_>>()
                    )
                    .0
                ),
            )
        })
        .collect();
    let summary = json!({
        "task": "balance",
        "method": "pmp",
        "policy": s.policy,
        "cost_mean": m,
        "cost_std": sd,
        "rollouts": costs.len(),
        "fallen": e.rollouts.iter().filter(|r| r.fallen).count(),
        "components_mean": components,
        "planner": {"sweeps": e.plan.sweeps, "converged": e.plan.converged},
        "paper": {"best_pmp_100_rollouts": 307.0, "pmp_after_learning": "451 +- 212", "source": "section 4.2.1-4.2.2"},
        "settings": s,
        "provenance": Provenance::new("evaluate", s.seed),
    });
    dir.write_json("summary.json", &summary)?;
    Ok(summary)
}

/// Writes the plan: `controller.csv` (`O_i_j`, `o_i`), `trajectory.csv`, `summary.json`.
pub fn write_plan(task: &BalanceTask, plan: &Plan<8, 4>, dir: &OutDir) -> Result<Value> {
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
        fallen: false,
        t_s: plan.mean.len(),
        cost: task.cost(&plan.mean, &plan.controls, plan.mean.len()),
    };
    write_trajectory(dir, "trajectory.csv", &r)?;
    let within = plan
        .controls
        .iter()
        .all(|u| (0..4).all(|j| u[j].abs() <= 1.01 * task.torque_limits[j]));
    let summary = json!({
        "task": "balance",
        "sweeps": plan.sweeps,
        "converged": plan.converged,
        "intrinsic_cost": plan.cost,
        "planned_torques_within_limits": within,
        "provenance": Provenance::new("plan", 0),
    });
    dir.write_json("summary.json", &summary)?;
    Ok(summary)
}

/// Generalisation (Figures 10 and 11): the policy unchanged, with the final via-point's
/// arm angle set to each target, or the robot started with its arm at each angle.
pub fn generalize(s: &BalanceSettings, dir: &OutDir) -> Result<Value> {
    if s.arm_target.is_empty() && s.arm_starts.is_empty() {
        bail!("give new arm targets (--arm-target A ...) or new arm starts (--arm-start A ...)");
    }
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
    let (pmp, kappa) = load_policy(&s.policy)?;
    let mut out = vec![];
    let mut panels = vec![vec![]; 4];
    for (i, (key, value, t)) in settings.iter().enumerate() {
        let (fallen, t_s, cost, r) = match plan(&pmp, kappa, t) {
            Ok(p) => {
                let r = t.rollout(
                    |k, x| p.controller.control(k, x),
                    &mut rng::stream(s.seed, &[purpose::EVAL_NOISE, i as u64]),
                );
                (r.fallen, r.t_s, r.cost.total(), Some(r))
            }
            Err(_) => (
                true,
                1,
                BalanceObjective::new(t.clone(), kappa, 1, 0.1).failure_cost(),
                None,
            ),
        };
        if let Some(r) = &r {
            write_trajectory(dir, &format!("trajectory_{key}_{value}.csv"), r)?;
            for (j, panel) in panels.iter_mut().enumerate() {
                panel.push(plot::Band {
                    label: format!("{key} {value}{}", if fallen { " (fell)" } else { "" }),
                    x: time_axis(r.states.len(), t.dt),
                    y: r.states.iter().map(|x| x[j]).collect(),
                    spread: None,
                });
            }
        }
        out.push(json!({*key: value, "fallen": fallen, "t_s": t_s, "cost": cost}));
    }
    let grid: Vec<plot::Panel> = panels
        .into_iter()
        .zip(JOINTS)
        .map(|(bands, name)| plot::Panel {
            axes: plot::Axes {
                title: format!("{name} angle"),
                x_label: "time (s)".into(),
                y_label: "rad".into(),
                log_y: false,
                log_x: false,
            },
            bands,
            background: vec![],
            markers: vec![],
        })
        .collect();
    dir.write_png("generalize.png", |p| plot::grid(p, 2, &grid))?;
    dir.write_csv(
        "generalize.csv",
        &["setting", "value", "fallen", "t_s", "cost"],
        out.iter().map(|v| {
            let (k, val) = if v.get("arm_target").is_some() {
                ("arm_target", &v["arm_target"])
            } else {
                ("arm_start", &v["arm_start"])
            };
            [
                k.to_string(),
                val.to_string(),
                v["fallen"].to_string(),
                v["t_s"].to_string(),
                v["cost"].to_string(),
            ]
        }),
    )?;
    let summary = json!({
        "task": "balance",
        "method": "pmp",
        "policy": s.policy,
        "settings": out,
        "paper": {"arm_targets": "PMP kept balance for all of {3, 2.5, 2, 1.5, 1, 0.5, 0, -0.2, -0.4, -0.6}",
                  "arm_starts": "PMP kept balance in [-0.6, 0.5]", "source": "section 4.2.3, Figures 10 and 11"},
        "run_settings": s,
        "provenance": Provenance::new("generalize", s.seed),
    });
    dir.write_json("summary.json", &summary)?;
    Ok(summary)
}
