//! `pmp replan`: the learned PMP re-planned from the measured state every k steps,
//! against planning once and against the learned DMP, on new arm starts (Figure 11),
//! other pushes, and a second, unexpected push during the movement (issue 12).
//!
//! Every method meets the same noise in each setting (roll-out `i` of setting `s` draws
//! from the evaluation stream `(seed, EVAL_NOISE, s, i)`). The re-planning times are wall
//! times and go to `timing.csv` only, so that the other files are the same on every run.

use super::balance::{self, BalancePolicy, BalanceSettings};
use super::{MethodKind, Provenance};
use crate::output::{OutDir, mean_std, num, plot};
use crate::tasks::balance::BalanceTask;
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

/// Settings of `pmp replan`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplanSettings {
    /// The learned PMP.
    pub policy: String,
    /// The learned DMP to compare with (`""`: none).
    pub dmp_policy: String,
    /// Re-planning intervals k (control steps).
    pub every: Vec<usize>,
    /// Arm starts (rad), with the default push.
    pub arm_starts: Vec<f64>,
    /// Pushes F (N s), from the upright start.
    pub forces: Vec<f64>,
    /// Second pushes (N s) at `second_push_time`, after the default push.
    pub second_pushes: Vec<f64>,
    /// When the second push comes (s).
    pub second_push_time: f64,
    /// Noisy roll-outs per setting and method.
    pub rollouts: usize,
    /// Roll-outs of the timing of re-planning at every step (k = 1; 0: none).
    pub every_step_rollouts: usize,
    /// Torque noise σ (N m).
    pub noise: f64,
    /// The seed of the roll-out noise.
    pub seed: u64,
    /// Output folder; `None`: `results/replan-balance`.
    pub out: Option<std::path::PathBuf>,
}

impl Default for ReplanSettings {
    fn default() -> Self {
        Self {
            policy: balance::DEFAULT_POLICY.into(),
            dmp_policy: balance::default_policy(MethodKind::Dmp).into(),
            every: vec![5, 10, 25, 50],
            arm_starts: vec![1.0, 0.5, 0.2, 0.0, -0.2, -0.4, -0.6],
            forces: vec![-50.0, -25.0, 0.0, 25.0, 50.0],
            second_pushes: vec![-10.0, -5.0, 5.0, 10.0],
            second_push_time: 2.5,
            rollouts: 20,
            every_step_rollouts: 3,
            noise: 10.0,
            seed: 1,
            out: None,
        }
    }
}

/// One method in one setting.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplanRow {
    /// `arm_start`, `force` or `second_push`.
    pub setting: String,
    /// Its value.
    pub value: f64,
    /// `plan once`, `re-plan every k` or `DMP`.
    pub method: String,
    /// Roll-outs that fell.
    pub falls: usize,
    /// Roll-outs.
    pub rollouts: usize,
    /// Mean extrinsic cost (eq. 6).
    pub cost_mean: f64,
    /// Re-plans made (over all roll-outs).
    pub replans: usize,
}

/// What `pmp replan` writes in `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplanSummary {
    /// Every method in every setting.
    pub rows: Vec<ReplanRow>,
    /// The settings used.
    pub settings: ReplanSettings,
    /// How it was made.
    pub provenance: Provenance,
}

/// How fast re-planning was at one interval.
#[derive(Clone, Debug, PartialEq)]
pub struct Timing {
    /// The interval k.
    pub every: usize,
    /// Warm-started from the rest of the last plan (else cold, from the held posture).
    pub warm: bool,
    /// Re-plans made.
    pub replans: usize,
    /// Planner sweeps, in all.
    pub sweeps: usize,
    /// Mean wall time per re-plan (s).
    pub seconds: f64,
}

/// The summary and the wall times of re-planning.
pub struct ReplanResult {
    /// The summary.
    pub summary: ReplanSummary,
    /// Wall time per re-plan for each k (and cold against warm at one k).
    pub timing: Vec<Timing>,
}

/// What one setting gives: its rows, and per interval k the re-plans made, their sweeps
/// and their wall time in all.
#[derive(Default)]
struct Part {
    rows: Vec<ReplanRow>,
    timing: Vec<(usize, usize, f64)>,
}

/// The methods' names, in order.
fn methods(s: &ReplanSettings) -> Vec<String> {
    let mut m = vec!["plan once".to_string()];
    m.extend(s.every.iter().map(|k| format!("re-plan every {k}")));
    if !s.dmp_policy.is_empty() {
        m.push("DMP".into());
    }
    m
}

/// Runs every method in every setting.
pub fn run(s: &ReplanSettings) -> Result<ReplanResult> {
    super::limits::count(
        "--rollouts",
        s.rollouts,
        1,
        super::limits::MAX_BALANCE_ROLLOUTS,
    )?;
    if s.every.contains(&0) {
        bail!("re-planning intervals must be at least 1 step");
    }
    let n = s.arm_starts.len() + s.forces.len() + s.second_pushes.len();
    if n == 0 || n > 1000 {
        bail!("give 1 to 1000 settings (arm starts, pushes, second pushes), not {n}");
    }
    let base = BalanceSettings {
        noise: s.noise,
        ..BalanceSettings::default()
    };
    let mut settings: Vec<(&str, f64, BalanceTask)> = vec![];
    for &a in &s.arm_starts {
        let t = BalanceSettings {
            arm_start: a,
            ..base.clone()
        }
        .task()?;
        settings.push(("arm_start", a, t));
    }
    for &f in &s.forces {
        let t = BalanceSettings {
            force: f,
            ..base.clone()
        }
        .task()?;
        settings.push(("force", f, t));
    }
    for &f in &s.second_pushes {
        let t = BalanceSettings {
            second_push: Some([s.second_push_time, f]),
            ..base.clone()
        }
        .task()?;
        settings.push(("second_push", f, t));
    }
    let first_task = &settings[0].2;
    let (pmp, kappa) = balance::load_policy(&s.policy, first_task)?;
    let dmp = (!s.dmp_policy.is_empty())
        .then(|| BalancePolicy::load(MethodKind::Dmp, &s.dmp_policy, first_task))
        .transpose()?;
    // Each setting on its own (every roll-out draws its own stream, so the rows do not
    // depend on the order or the threads); in parallel, the rows then put in order.
    let one = |kind: &str, value: f64, task: &BalanceTask, i: usize| -> Result<Part> {
        let path = [i as u64];
        let summarise = |method: String, rs: &[crate::tasks::balance::BalanceRollout], replans| {
            let costs: Vec<f64> = rs.iter().map(|r| r.cost.total()).collect();
            ReplanRow {
                setting: kind.to_string(),
                value,
                method,
                falls: rs.iter().filter(|r| r.fallen).count(),
                rollouts: rs.len(),
                cost_mean: mean_std(&costs).0,
                replans,
            }
        };
        let mut part = Part::default();
        match balance::plan(&pmp, kappa, task, None) {
            Ok(first) => {
                let rs =
                    super::rollouts::rollouts(task, &first.controller, s.rollouts, s.seed, &path);
                part.rows.push(summarise("plan once".into(), &rs, 0));
                for &k in &s.every {
                    let c = balance::replanning(&pmp, kappa, &[], task, k, first.clone());
                    let rs = super::rollouts::rollouts(task, &c, s.rollouts, s.seed, &path);
                    let st = c.stats();
                    let made = st.replans + st.failed;
                    part.timing
                        .push((made, st.sweeps, st.mean_seconds * made as f64));
                    part.rows
                        .push(summarise(format!("re-plan every {k}"), &rs, st.replans));
                }
            }
            // A plan that fails is a fall in every roll-out, for each PMP method.
            Err(_) => {
                for m in methods(s).iter().filter(|m| *m != "DMP") {
                    part.rows.push(ReplanRow {
                        setting: kind.to_string(),
                        value,
                        method: m.clone(),
                        falls: s.rollouts,
                        rollouts: s.rollouts,
                        cost_mean: task.w_fall * ((task.horizon - 1) as f64).powi(2),
                        replans: 0,
                    });
                }
                part.timing = vec![(0, 0, 0.0); s.every.len()];
            }
        }
        if let Some(d) = &dmp {
            let (c, _) = d.controller(task)?;
            let rs = super::rollouts::rollouts(task, &*c, s.rollouts, s.seed, &path);
            part.rows.push(summarise("DMP".into(), &rs, 0));
        }
        Ok(part)
    };
    let threads = super::limits::default_threads().min(settings.len());
    let next = std::sync::atomic::AtomicUsize::new(0);
    let parts: std::sync::Mutex<Vec<Option<Result<Part>>>> =
        std::sync::Mutex::new(settings.iter().map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    let Some((kind, value, task)) = settings.get(i) else {
                        break;
                    };
                    let part = one(kind, *value, task, i);
                    parts.lock().expect("no worker panics")[i] = Some(part);
                }
            });
        }
    });
    let mut rows = vec![];
    let mut timing: Vec<Timing> = s
        .every
        .iter()
        .map(|&k| Timing {
            every: k,
            warm: true,
            replans: 0,
            sweeps: 0,
            seconds: 0.0,
        })
        .collect();
    for part in parts.into_inner().expect("no worker panics") {
        let part = part.expect("every setting ran")?;
        rows.extend(part.rows);
        for (t, (made, sweeps, seconds)) in timing.iter_mut().zip(part.timing) {
            t.replans += made;
            t.sweeps += sweeps;
            t.seconds += seconds;
        }
    }
    for t in &mut timing {
        if t.replans > 0 {
            t.seconds /= t.replans as f64;
        }
    }
    if s.every_step_rollouts > 0 {
        let task = &settings
            .iter()
            .find(|(k, v, _)| *k == "force" && *v == 25.0)
            .unwrap_or(&settings[0])
            .2;
        let first = balance::plan(&pmp, kappa, task, None)?;
        // Every step; and what the warm start saves, at k = 25.
        for (every, warm) in [(1, true), (25, true), (25, false)] {
            let mut c = balance::replanning(&pmp, kappa, &[], task, every, first.clone());
            c.warm = warm;
            super::rollouts::rollouts(task, &c, s.every_step_rollouts, s.seed, &[u64::MAX]);
            let st = c.stats();
            timing.push(Timing {
                every,
                warm,
                replans: st.replans + st.failed,
                sweeps: st.sweeps,
                seconds: st.mean_seconds,
            });
        }
    }
    Ok(ReplanResult {
        summary: ReplanSummary {
            rows,
            settings: s.clone(),
            provenance: Provenance::new("replan", s.seed),
        },
        timing,
    })
}

/// Writes `replan.csv`, `timing.csv`, `replan.png` and `summary.json`.
pub fn write(r: &ReplanResult, dir: &OutDir) -> Result<ReplanSummary> {
    let s = &r.summary;
    dir.write_csv(
        "replan.csv",
        &[
            "setting",
            "value",
            "method",
            "falls",
            "rollouts",
            "cost_mean",
            "replans",
        ],
        s.rows.iter().map(|x| {
            [
                x.setting.clone(),
                num(x.value),
                x.method.clone(),
                x.falls.to_string(),
                x.rollouts.to_string(),
                num(x.cost_mean),
                x.replans.to_string(),
            ]
        }),
    )?;
    dir.write_csv(
        "timing.csv",
        &[
            "every",
            "start",
            "replans",
            "sweeps_per_replan",
            "mean_ms_per_replan",
        ],
        r.timing.iter().map(|t| {
            [
                t.every.to_string(),
                if t.warm { "warm" } else { "cold" }.to_string(),
                t.replans.to_string(),
                format!("{:.1}", t.sweeps as f64 / t.replans.max(1) as f64),
                format!("{:.2}", 1e3 * t.seconds),
            ]
        }),
    )?;
    let panel = |setting: &str, title: &str, x_label: &str| {
        let values: Vec<f64> = {
            let mut v: Vec<f64> = s
                .rows
                .iter()
                .filter(|x| x.setting == setting)
                .map(|x| x.value)
                .collect();
            v.dedup();
            v
        };
        plot::Panel {
            axes: plot::Axes {
                title: title.into(),
                x_label: x_label.into(),
                y_label: "roll-outs that fell (%)".into(),
                log_y: false,
                log_x: false,
                y_range: Some((-3.0, 103.0)),
            },
            bands: methods(&s.settings)
                .iter()
                .map(|m| plot::Band {
                    label: m.clone(),
                    x: values.clone(),
                    y: values
                        .iter()
                        .map(|v| {
                            s.rows
                                .iter()
                                .find(|x| x.setting == setting && x.value == *v && x.method == *m)
                                .map_or(f64::NAN, |x| 100.0 * x.falls as f64 / x.rollouts as f64)
                        })
                        .collect(),
                    spread: None,
                    reference: false,
                })
                .collect(),
            background: vec![],
            markers: vec![],
        }
    };
    let panels = vec![
        panel(
            "arm_start",
            "new arm starts (Figure 11), F = 25 N s",
            "arm start (rad)",
        ),
        panel("force", "other pushes, from upright", "push F (N s)"),
        panel(
            "second_push",
            &format!("a second push at {} s", s.settings.second_push_time),
            "second push (N s)",
        ),
    ];
    dir.write_png("replan.png", |p| plot::grid(p, 3, &panels))?;
    dir.write_json("summary.json", s)?;
    Ok(s.clone())
}
