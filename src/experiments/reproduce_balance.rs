//! `pmp reproduce --task balance`: the balancing robot's study (paper section 4.2, PMP
//! side) from the `balance_*` configs in `experiments/`, with the paper's figures beside
//! ours in `REPORT-balance.md`.
//!
//! Each step writes the folder its config names (with `results/` replaced by `--out`),
//! exactly as the single command would, so `make figures-balance` and the commands in the
//! configs' headers give the same files. `--reuse` keeps a training whose `summary.json`
//! is already there (the trainings take most of the time); `--quick` cuts every step
//! down to check the pipeline, not the figures.

use super::balance::{self, BalanceSettings};
use super::checkpoint::Split;
use super::paper::value as paper;
use super::read_config;
use super::reproduce::{ReproduceSettings, learning_panel, log_thinned, write_report};
use super::train::{TrainSettings, TrainSummary};
use crate::output::{OutDir, plot};
use anyhow::{Context, Result};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// A p-value as the report prints it (`= 3.1e-4`, `< 1e-300`).
fn pv(p: f64) -> String {
    let s = super::stats::p_value(p);
    if s.starts_with('<') {
        s
    } else {
        format!("= {s}")
    }
}

/// The trainings of the study, by config name, with their labels in the figures.
const TRAININGS: [(&str, &str); 19] = [
    ("balance_train", "PMP-CMA"),
    ("balance_train_negative_push", "PMP-CMA"),
    (
        "balance_train_fixed_via_velocities",
        "PMP, via-point velocities fixed at 0",
    ),
    ("balance_train_kappa", "PMP, kappa = 0.01"),
    ("balance_train_dmp", "DMP-CMA"),
    ("balance_train_dmp_negative_push", "DMP-CMA"),
    ("balance_train_dmp_pi2", "DMP-PI2"),
    ("balance_train_dmp_pi2_negative_push", "DMP-PI2"),
    ("balance_train_pmp_m", "PMP-M-CMA (learned model)"),
    (
        "balance_train_pmp_m_empty_start",
        "PMP-M-CMA, empty buffer at the start",
    ),
    ("balance_train_phases_1", "PMP, N = 1"),
    ("balance_train_phases_2", "PMP, N = 2"),
    ("balance_train_phases_3", "PMP, N = 3"),
    ("balance_train_phases_4", "PMP, N = 4"),
    ("balance_train_phases_5", "PMP, N = 5"),
    (
        "balance_train_rollouts_20",
        "PMP-CMA, 20 roll-outs per evaluation, 2000 episodes",
    ),
    (
        "balance_train_negative_push_rollouts_20",
        "PMP-CMA, F = -25, 20 roll-outs per evaluation, 2000 episodes",
    ),
    (
        "balance_train_pmp_m_imitation",
        "PMP-M-CMA, demonstrations, trust region on torques",
    ),
    (
        "balance_train_pmp_m_tracking",
        "PMP-M-CMA, demonstrations, trust region on states (default)",
    ),
];

/// The index in [`TRAININGS`] of PMP-M with demonstrations and a trust region on the
/// reference roll-out's torques.
const PMP_M_TORQUES: usize = 17;

/// The index in [`TRAININGS`] of PMP-M as `--model lwr` runs it by default: demonstrations
/// and a trust region on the reference roll-out's states.
const PMP_M_STATES: usize = 18;

/// The indices in [`TRAININGS`] of Figure 9's and Figure 13's PMP training with 20
/// roll-outs per evaluation.
const ROLLOUTS_20: [usize; 2] = [15, 16];

/// The indices in [`TRAININGS`] of the phase study, N = 1 .. 5.
const PHASES: [usize; 5] = [10, 11, 12, 13, 14];

/// The composition experiments (`pmp compose`), by config name.
const COMPOSITIONS: [&str; 2] = ["balance_compose", "balance_compose_late"];

/// A config's output folder moved into the chosen results folder, else `default` there.
fn out_of(out: &Option<PathBuf>, s: &ReproduceSettings, default: &str) -> PathBuf {
    match out {
        Some(o) => retarget(o, s),
        None => s.out.join(default),
    }
}

/// A config's path moved into the chosen results folder.
fn retarget(path: &Path, s: &ReproduceSettings) -> PathBuf {
    super::reproduce::retarget(path, &s.experiments, &s.out)
}

fn read_json(path: &Path) -> Result<Value> {
    let text = super::read_text(path, 1 << 28, "summary")?;
    serde_json::from_str(&text).with_context(|| format!("malformed {}", path.display()))
}

/// A training's settings: its config, in the results folder, shortened if quick.
fn training_settings(s: &ReproduceSettings, name: &str) -> Result<TrainSettings> {
    let file = s.experiments.join(format!("{name}.toml"));
    let mut t = TrainSettings::from_config(&file, None)?;
    t.out = Some(retarget(&t.out_dir(), s));
    t.threads = s.threads.or(t.threads);
    if s.quick {
        t.runs = t.runs.min(2);
        t.episodes = t.episodes.min(30);
        t.selection.rollouts = t.selection.rollouts.min(20);
    }
    t.validate()
        .map_err(|e| e.context(format!("config file {}", file.display())))?;
    Ok(t)
}

/// The evaluations and generalisations of the study, by config name.
const BALANCE_CONFIGS: [&str; 8] = [
    "balance_baseline_linear",
    "balance_baseline_extrinsic",
    "balance_evaluate",
    "balance_evaluate_dmp",
    "balance_generalize_targets",
    "balance_generalize_starts",
    "balance_generalize_targets_dmp",
    "balance_generalize_starts_dmp",
];

/// Every config of the study read and checked before anything runs, so that a bad key
/// in the last one does not leave the first ones' folders behind a failed study.
pub fn check_configs(s: &ReproduceSettings) -> Result<()> {
    for (name, _) in TRAININGS {
        training_settings(s, name)?;
    }
    for name in BALANCE_CONFIGS {
        let file = s.experiments.join(format!("{name}.toml"));
        settings(s, name)?
            .0
            .validate()
            .map_err(|e| e.context(format!("config file {}", file.display())))?;
    }
    let _: super::model::ModelCheckSettings =
        read_config(&s.experiments.join("balance_model_check.toml"))?;
    for name in COMPOSITIONS {
        composition_settings(s, name)?;
    }
    for (name, _) in REPLANNING {
        replanning_settings(s, name)?;
    }
    Ok(())
}

/// The re-planning studies (`pmp replan`): every k of 5 to 50 steps against planning once
/// and the DMP, and every step (k = 1, fewer roll-outs); config names and default folders.
const REPLANNING: [(&str, &str); 2] = [
    ("balance_replan", "replan-balance"),
    ("balance_replan_every_step", "replan-balance-every-step"),
];

/// A re-planning study's settings, in the results folder.
fn replanning_settings(
    s: &ReproduceSettings,
    name: &str,
) -> Result<(super::replan::ReplanSettings, PathBuf)> {
    let mut r: super::replan::ReplanSettings =
        read_config(&s.experiments.join(format!("{name}.toml")))?;
    let default = REPLANNING
        .iter()
        .find(|(n, _)| *n == name)
        .map_or("replan-balance", |(_, d)| d);
    for p in [&mut r.policy, &mut r.dmp_policy] {
        if !p.is_empty() {
            *p = retarget(Path::new(p.as_str()), s)
                .to_string_lossy()
                .to_string();
        }
    }
    let out = out_of(&r.out, s, default);
    if s.quick {
        r.rollouts = r.rollouts.min(2);
        r.every.truncate(1);
        r.every_step_rollouts = 0;
        r.arm_starts.truncate(2);
        r.forces.truncate(1);
        r.second_pushes.truncate(1);
    }
    r.out = Some(out.clone());
    Ok((r, out))
}

/// Runs the re-planning study (or, with `reuse`, reads the one already in the results
/// folder if it was made with the same settings); returns its summary.
fn replanning(
    s: &ReproduceSettings,
    name: &str,
    reuse: bool,
) -> Result<super::replan::ReplanSummary> {
    let (r, out) = replanning_settings(s, name)?;
    let file = out.join("summary.json");
    if reuse && file.exists() {
        let made: super::replan::ReplanSummary = serde_json::from_value(read_json(&file)?)
            .with_context(|| format!("{} is not a re-planning summary", file.display()))?;
        let same = super::replan::ReplanSettings {
            out: r.out.clone(),
            ..made.settings.clone()
        } == r;
        if same {
            return Ok(made);
        }
        anyhow::bail!(
            "{} was made with other settings than {name}.toml asks for: remove it or run without --reuse",
            file.display()
        );
    }
    let dir = OutDir::staged(out)?;
    let result = super::replan::run(&r)?;
    let summary = super::replan::write(&result, &dir)?;
    dir.commit()?;
    Ok(summary)
}

/// The re-planning study's row for one kind of setting: per method, the values at which
/// most roll-outs kept balance.
fn replanned(r: &super::replan::ReplanSummary, setting: &str) -> String {
    let mut methods: Vec<&str> = vec![];
    for row in r.rows.iter().filter(|x| x.setting == setting) {
        if !methods.contains(&row.method.as_str()) {
            methods.push(&row.method);
        }
    }
    methods
        .iter()
        .map(|m| {
            let rows: Vec<_> = r
                .rows
                .iter()
                .filter(|x| x.setting == setting && x.method == *m)
                .collect();
            let kept: Vec<String> = rows
                .iter()
                .filter(|x| 2 * x.falls < x.rollouts)
                .map(|x| format!("{}", x.value))
                .collect();
            let falls: usize = rows.iter().map(|x| x.falls).sum();
            let total: usize = rows.iter().map(|x| x.rollouts).sum();
            format!("{m}: kept [{}] ({falls} of {total} fell)", kept.join(", "))
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// A composition's settings: its config with its paths in the results folder.
fn composition_settings(
    s: &ReproduceSettings,
    name: &str,
) -> Result<(super::compose::ComposeSettings, PathBuf)> {
    let mut c: super::compose::ComposeSettings =
        read_config(&s.experiments.join(format!("{name}.toml")))?;
    c.policy = retarget(Path::new(&c.policy), s)
        .to_string_lossy()
        .to_string();
    let out = out_of(&c.out, s, name);
    if s.quick {
        c.rollouts = c.rollouts.min(5);
        c.arm_targets.truncate(2);
    }
    c.out = Some(out.clone());
    Ok((c, out))
}

/// Runs one composition; returns its summary.
fn composition(s: &ReproduceSettings, name: &str) -> Result<super::compose::ComposeSummary> {
    let (c, out) = composition_settings(s, name)?;
    let dir = OutDir::staged(out)?;
    let r = super::compose::run(&c)?;
    let summary = super::compose::write(&r, &dir)?;
    dir.commit()?;
    Ok(summary)
}

/// A composition's row: per method, the targets kept (no fall in most roll-outs), the
/// falls and the arm's error over all targets.
fn composed(c: &super::compose::ComposeSummary) -> String {
    super::compose::METHODS
        .iter()
        .map(|m| {
            let rows: Vec<_> = c.rows.iter().filter(|r| r.method == *m).collect();
            let kept: Vec<String> = rows
                .iter()
                .filter(|r| 2 * r.falls < r.rollouts)
                .map(|r| format!("{}", r.arm_target))
                .collect();
            let falls: usize = rows.iter().map(|r| r.falls).sum();
            let total: usize = rows.iter().map(|r| r.rollouts).sum();
            let errs: Vec<f64> = rows
                .iter()
                .map(|r| r.arm_error_mean)
                .filter(|e| e.is_finite())
                .collect();
            let worst = errs.iter().copied().fold(f64::NAN, f64::max);
            format!(
                "{m}: targets kept [{}], {falls} of {total} roll-outs fell, largest mean arm error {}",
                kept.join(", "),
                if worst.is_finite() {
                    format!("{worst:.4} rad")
                } else {
                    "- (every roll-out fell)".into()
                }
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// With `reuse`, the summary of a training already in the results folder (made with the
/// same settings; else an error), which the study keeps.
fn reused(name: &str, t: &TrainSettings, reuse: bool) -> Result<Option<TrainSummary>> {
    let file = t.out_dir().join("summary.json");
    if !(reuse && file.exists()) {
        return Ok(None);
    }
    let summary: TrainSummary = serde_json::from_value(read_json(&file)?)
        .with_context(|| format!("{} is not a training summary", file.display()))?;
    // The thread count and the folder do not change the results; every other
    // setting must match.
    let made = TrainSettings {
        threads: t.threads,
        out: t.out.clone(),
        ..summary.settings.clone()
    };
    if made != *t {
        anyhow::bail!(
            "{} was made with other settings than {name}.toml asks for ({} runs x {} episodes against {} x {}, seed {} against {}): remove it or run without --reuse",
            file.display(),
            made.runs,
            made.episodes,
            t.runs,
            t.episodes,
            made.seed,
            t.seed
        );
    }
    Ok(Some(summary))
}

/// Every training of the study, in order.
fn trainings(s: &ReproduceSettings) -> Result<Vec<TrainSettings>> {
    TRAININGS
        .iter()
        .map(|(n, _)| training_settings(s, n))
        .collect()
}

/// Runs (or, with `reuse`, reads) training `i` of [`TRAININGS`]; returns its summary.
fn training(
    s: &ReproduceSettings,
    all: &[TrainSettings],
    i: usize,
    reuse: bool,
) -> Result<TrainSummary> {
    let name = TRAININGS[i].0;
    let t = &all[i];
    if let Some(kept) = reused(name, t, reuse)? {
        return Ok(kept);
    }
    if s.progress {
        crate::note!("{name}: {} runs x {} episodes", t.runs, t.episodes);
    }
    let offset = super::reproduce::offsets(all)[i];
    Ok(super::reproduce::study_training(t, s.split, offset, s.progress)?.1)
}

/// The runs of the trainings `only` that `reuse` does not keep, computed on one pool of
/// threads ([`super::train::compute_trainings`]) before [`training`] publishes each; a
/// merge takes its runs from the shards instead.
fn pool(s: &ReproduceSettings, all: &[TrainSettings], only: &[usize], reuse: bool) -> Result<()> {
    if s.split != Split::Whole {
        return Ok(());
    }
    let mut pending = vec![];
    for &i in only {
        if reused(TRAININGS[i].0, &all[i], reuse)?.is_none() {
            pending.push(&all[i]);
        }
    }
    if s.progress && !pending.is_empty() {
        let runs: usize = pending.iter().map(|t| t.runs).sum();
        crate::note!(
            "the runs of {} trainings ({runs} runs) on one pool of threads",
            pending.len()
        );
    }
    super::train::compute_trainings(&pending, s.progress)
}

/// Reads a balance config with its paths moved into the results folder.
fn settings(s: &ReproduceSettings, name: &str) -> Result<(BalanceSettings, PathBuf)> {
    let mut b: BalanceSettings = read_config(&s.experiments.join(format!("{name}.toml")))?;
    if balance::Baseline::from_name(&b.policy).is_none() {
        b.policy = retarget(Path::new(&b.policy), s)
            .to_string_lossy()
            .to_string();
    }
    let out = out_of(&b.out, s, name);
    if s.quick {
        b.rollouts = b.rollouts.min(5);
    }
    b.out = Some(out.clone());
    Ok((b, out))
}

/// Runs one evaluation; returns its summary and its roll-outs.
fn evaluation(
    s: &ReproduceSettings,
    name: &str,
) -> Result<(balance::EvaluationSummary, balance::BalanceEvaluation)> {
    let (b, out) = settings(s, name)?;
    let dir = OutDir::staged(out)?;
    let e = balance::evaluate(&b)?;
    let summary = balance::write_evaluation(&b, &e, &dir)?;
    dir.commit()?;
    Ok((summary, e))
}

fn generalization(s: &ReproduceSettings, name: &str) -> Result<balance::GeneralizeSummary> {
    let (b, out) = settings(s, name)?;
    let dir = OutDir::staged(out)?;
    let summary = balance::generalize(&b, &dir)?;
    dir.commit()?;
    Ok(summary)
}

/// One training's row: its learned policies over 100 roll-outs each, and the episodes.
fn learned(v: &TrainSummary) -> String {
    let costs = v.assessed_costs();
    let sound = v
        .runs
        .iter()
        .filter(|r| r.assessed.as_ref().is_some_and(|a| a.falls == 0))
        .count();
    let Some(lp) = &v.learned_policies else {
        return "no assessment".into();
    };
    format!(
        "learned policies (100 roll-outs each): mean {:.3e} ± {:.3e}, median {:.1} over {} runs of {} episodes, {sound} never fell, {} fell in most roll-outs; best run {:.1}. Best so far {:.1} ± {:.1}; median {} episodes to within 5 %",
        lp.cost_mean_over_runs,
        lp.cost_std_over_runs,
        crate::output::median(&costs).unwrap_or(f64::NAN),
        v.runs.len(),
        v.settings.episodes,
        lp.runs_falling_in_most_rollouts,
        lp.best_run_cost_mean,
        v.final_cost_mean,
        v.final_cost_std,
        v.episodes_to_5pct_of_final_median.unwrap_or(f64::NAN),
    )
}

/// Two trainings' learned policies compared over runs (each run's policy over 100 fresh
/// roll-outs): medians, the Mann-Whitney U test (ranks: robust to the falls' huge costs)
/// and Welch's t-test, with the median episodes each took to within 5 % of its final
/// best cost.
fn compared(pmp: &TrainSummary, dmp: &TrainSummary) -> String {
    let (a, b) = (pmp.assessed_costs(), dmp.assessed_costs());
    let (t, p) = super::stats::welch(&a, &b);
    let (z, pu) = super::stats::mann_whitney(&a, &b);
    let med = |x: &[f64]| crate::output::median(x).unwrap_or(f64::NAN);
    let e5 = |v: &TrainSummary| v.episodes_to_5pct_of_final_median.unwrap_or(f64::NAN);
    format!(
        "median {:.1} against {:.1}; Mann-Whitney z = {z:.2}, p {}; Welch t = {t:.2}, p {}; episodes to 5 % of the final best: {} against {}",
        med(&a),
        med(&b),
        pv(pu),
        pv(p),
        e5(pmp),
        e5(dmp),
    )
}

fn evaluated(v: &balance::EvaluationSummary) -> String {
    format!(
        "{:.1} ± {:.1}, {} of {} fell",
        v.cost.cost_mean, v.cost.cost_std, v.cost.fallen, v.cost.rollouts
    )
}

/// The settings of a generalisation at which the robot kept balance in most noisy
/// roll-outs and without noise, and the noisy fall rates.
fn kept(v: &balance::GeneralizeSummary, key: &str) -> String {
    let (noisy, clean, rates) = v.kept(key);
    let set = |x: &[f64]| {
        x.iter()
            .map(|a| format!("{a}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    format!(
        "kept balance in most of the noisy roll-outs at {{{}}} (noise-free: {{{}}}); falls under σ = 10: {}",
        set(&noisy),
        set(&clean),
        rates
            .iter()
            .map(|(a, r)| format!("{a}: {:.0} %", 100.0 * r))
            .collect::<Vec<_>>()
            .join(", ")
    )
}

/// A training's learning curve (mean and std over runs of the best cost so far) from its
/// `learning_curve_summary.csv`, thinned to about 400 points evenly in log(episode).
fn curve(dir: &Path, label: &str) -> Result<plot::Band> {
    let path = dir.join("learning_curve_summary.csv");
    let mut rows =
        csv::Reader::from_path(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut all = vec![];
    for r in rows.records() {
        let r = r.with_context(|| format!("malformed {}", path.display()))?;
        let v = |i: usize| {
            r.get(i)
                .and_then(|x| x.parse::<f64>().ok())
                .unwrap_or(f64::NAN)
        };
        all.push((v(0), v(1), v(2)));
    }
    let pick: Vec<&(f64, f64, f64)> = log_thinned(all.len())
        .iter()
        .filter_map(|&i| all.get(i))
        .collect();
    Ok(plot::Band {
        label: label.into(),
        x: pick.iter().map(|p| p.0).collect(),
        y: pick.iter().map(|p| p.1).collect(),
        spread: Some(pick.iter().map(|p| p.2).collect()),
        reference: false,
    })
}

/// A learning-curve figure of the study: its file, its panels and the trainings they draw.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LearningFigure {
    /// Figures 9 and 13 side by side: PMP-CMA, DMP-CMA and DMP-PI² at F = 25 N s (with the
    /// spec's two PMP variants) and at F = −25 N s.
    Figure9,
    /// Figure 12: the PMP on the analytic and on its learned model against the DMP.
    Figure12,
    /// The phase study, N = 1 .. 5 (beyond the paper).
    Phases,
}

impl LearningFigure {
    /// Every learning-curve figure, in the order the whole study draws them.
    pub const ALL: [Self; 3] = [Self::Figure9, Self::Figure12, Self::Phases];

    /// Its name on the command line and in its report's file name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Figure9 => "figure9",
            Self::Figure12 => "figure12",
            Self::Phases => "phases",
        }
    }

    /// Its PNG in the results folder.
    pub fn file(self) -> &'static str {
        match self {
            Self::Figure9 => "figure9.png",
            Self::Figure12 => "figure12.png",
            Self::Phases => "figure_phases.png",
        }
    }

    /// Its panels, side by side: each a title and indices into [`TRAININGS`].
    fn panels(self) -> Vec<(&'static str, Vec<usize>)> {
        match self {
            Self::Figure9 => vec![
                (
                    "Figure 9: F = 25 N s (mean ± std over runs)",
                    vec![0, 4, 6, 2, 3],
                ),
                (
                    "Figure 13: F = -25 N s (mean ± std over runs)",
                    vec![1, 5, 7],
                ),
            ],
            Self::Figure12 => vec![(
                "Figure 12: PMP, PMP-M, DMP; F = 25 N s (mean ± std over runs)",
                vec![0, 8, 9, PMP_M_TORQUES, PMP_M_STATES, 4],
            )],
            Self::Phases => vec![(
                "PMP-CMA with N = 1 .. 5 phases, F = 25 N s (mean ± std)",
                PHASES.to_vec(),
            )],
        }
    }

    /// The indices into `TRAININGS` its panels draw, in order, each once.
    pub fn trainings(self) -> Vec<usize> {
        let mut is: Vec<usize> = self.panels().into_iter().flat_map(|(_, p)| p).collect();
        is.sort_unstable();
        is.dedup();
        is
    }

    /// Its rows of the report, the paper's figures beside ours.
    fn rows(self, trained: &Trained) -> Vec<[String; 3]> {
        match self {
            Self::Figure9 => figure9_rows(trained),
            Self::Figure12 => figure12_rows(trained),
            Self::Phases => phase_rows(trained),
        }
    }
}

/// The study's training summaries by index into [`TRAININGS`], for the trainings made
/// (all of them in the whole study, a figure's own with `--figure`).
struct Trained(Vec<Option<TrainSummary>>);

impl Trained {
    /// Training `i`'s summary. Every caller asks only for trainings its figure or the
    /// whole study made, so a missing one is a bug here, not bad input.
    fn get(&self, i: usize) -> &TrainSummary {
        self.0[i]
            .as_ref()
            .unwrap_or_else(|| panic!("training {} was not made", TRAININGS[i].0))
    }
}

/// Draws one learning-curve figure into the results folder from its trainings' curves.
fn draw(
    s: &ReproduceSettings,
    all: &[TrainSettings],
    figure: LearningFigure,
    trained: &Trained,
) -> Result<()> {
    let mut panels = vec![];
    for (title, is) in figure.panels() {
        let mut bands = vec![];
        for i in is {
            let label = format!("{} ({} runs)", TRAININGS[i].1, trained.get(i).runs.len());
            bands.push(curve(&all[i].out_dir(), &label)?);
        }
        panels.push(learning_panel(title, bands));
    }
    OutDir::new(&s.out).write_png(figure.file(), |p| plot::grid(p, panels.len(), &panels))?;
    Ok(())
}

/// The check of PMP-M's model (`balance_model_check`), written to `model-balance`.
fn model_check(s: &ReproduceSettings) -> Result<super::model::ModelCheck> {
    let mut m: super::model::ModelCheckSettings =
        read_config(&s.experiments.join("balance_model_check.toml"))?;
    if s.quick {
        m.points = vec![1000, 3000];
        m.train_rollouts = m.train_rollouts.min(10);
        m.test_rollouts = m.test_rollouts.min(2);
        m.plan_rollouts = m.plan_rollouts.min(5);
    }
    let task = crate::tasks::BalanceTask::default();
    let dir = OutDir::staged(s.out.join("model-balance"))?;
    let check = super::model::check(&task, &m)?;
    super::model::write_check(&check, &dir, &super::Provenance::new("model", m.seed))?;
    dir.commit()?;
    Ok(check)
}

/// Figures 9 and 13's rows: each method's learned policies at both pushes, the PMP
/// against DMP-CMA, and the spec's two variants.
fn figure9_rows(trained: &Trained) -> Vec<[String; 3]> {
    vec![
        [
            "PMP-CMA, F = 25 N s, σ = 10 N m (Fig. 9)".into(),
            paper("balance/fig9/pmp-cma"),
            learned(trained.get(0)),
        ],
        [
            "DMP-CMA, F = 25 N s (Fig. 9)".into(),
            paper("balance/fig9/dmp-cma"),
            learned(trained.get(4)),
        ],
        [
            "DMP-PI², F = 25 N s (Fig. 9)".into(),
            paper("balance/fig9/dmp-pi2"),
            learned(trained.get(6)),
        ],
        [
            "PMP against DMP-CMA, F = 25: learned policies' costs over runs".into(),
            paper("balance/fig9/speed"),
            compared(trained.get(0), trained.get(4)),
        ],
        [
            "PMP-CMA, F = −25 N s (Fig. 13)".into(),
            paper("balance/fig13/pmp-cma"),
            learned(trained.get(1)),
        ],
        [
            "DMP-CMA, F = −25 N s (Fig. 13)".into(),
            paper("balance/fig13/dmp-cma"),
            learned(trained.get(5)),
        ],
        [
            "DMP-PI², F = −25 N s (Fig. 13)".into(),
            paper("balance/fig13/dmp-pi2"),
            learned(trained.get(7)),
        ],
        [
            "PMP against DMP-CMA, F = −25".into(),
            "PMP better".into(),
            compared(trained.get(1), trained.get(5)),
        ],
        [
            "variant: first via-point's velocities fixed at 0".into(),
            "(the spec asks which is better)".into(),
            learned(trained.get(2)),
        ],
        [
            "variant: within-phase weight κ = 0.01".into(),
            "(the spec asks)".into(),
            learned(trained.get(3)),
        ],
    ]
}

/// Figure 12's rows: PMP-M in its four settings against the PMP and the DMP.
fn figure12_rows(trained: &Trained) -> Vec<[String; 3]> {
    vec![
        [
            "PMP-M-CMA: the PMP on a model its run learns, F = 25 (Fig. 12)".into(),
            paper("balance/fig12/pmp-m"),
            learned(trained.get(8)),
        ],
        [
            "PMP-M from an empty buffer (no babbling)".into(),
            "(the paper does not say how learning starts)".into(),
            learned(trained.get(9)),
        ],
        [
            "PMP-M with 10 demonstrations, each plan from the run's best roll-out paying to keep its torques (λ_u = 0.01), ridge 1e-6".into(),
            "(beyond the paper)".into(),
            learned(trained.get(PMP_M_TORQUES)),
        ],
        [
            "PMP-M as `--model lwr` runs it: 10 demonstrations, each plan paying to keep the run's best roll-out's states (1e3 per rad², 10 per (rad/s)²), ridge 1e-6".into(),
            "(beyond the paper)".into(),
            learned(trained.get(PMP_M_STATES)),
        ],
        [
            "PMP-M, trust region on states, against PMP (analytic model), F = 25".into(),
            "the same final cost".into(),
            compared(trained.get(PMP_M_STATES), trained.get(0)),
        ],
        [
            "PMP-M, trust region on states, against DMP-CMA, F = 25".into(),
            paper("balance/fig12/pmp-m-vs-dmp"),
            compared(trained.get(PMP_M_STATES), trained.get(4)),
        ],
        [
            "PMP-M, trust region on states, against the trust region on torques, F = 25".into(),
            "(beyond the paper)".into(),
            compared(trained.get(PMP_M_STATES), trained.get(PMP_M_TORQUES)),
        ],
        [
            "PMP-M against PMP (analytic model), F = 25".into(),
            "the same final cost".into(),
            compared(trained.get(8), trained.get(0)),
        ],
        [
            "PMP-M against DMP-CMA, F = 25".into(),
            paper("balance/fig12/pmp-m-vs-dmp"),
            compared(trained.get(8), trained.get(4)),
        ],
    ]
}

/// The phase study's rows: each N, and each against the paper's N = 2.
fn phase_rows(trained: &Trained) -> Vec<[String; 3]> {
    let mut rows = vec![];
    for (n, &i) in PHASES.iter().enumerate() {
        rows.push([
            format!("phases: N = {} ({} parameters)", n + 1, 21 * (n + 1) - 9),
            if n == 1 {
                "the paper's N".into()
            } else if n == 0 {
                "not sufficient".into()
            } else {
                "no better than N = 2".into()
            },
            learned(trained.get(i)),
        ]);
        if n != 1 {
            rows.push([
                format!("phases: N = {} against N = 2", n + 1),
                "-".into(),
                compared(trained.get(i), trained.get(PHASES[1])),
            ]);
        }
    }
    rows
}

/// A split study's trainings `only` (those not kept by `reuse`): with `--shard`, computes
/// this shard's runs and returns what it did (the study stops there); with
/// `--merge-shards`, checks and gathers every shard's runs first.
fn split(s: &ReproduceSettings, only: &[usize], reuse: bool) -> Result<Option<Value>> {
    // The trainings this split computes: those asked for and not kept.
    let pending = || -> Result<(Vec<Option<TrainSettings>>, Vec<TrainSettings>)> {
        let all = trainings(s)?;
        let mut some = vec![];
        for (i, ((name, _), t)) in TRAININGS.iter().zip(&all).enumerate() {
            let needed = only.contains(&i) && reused(name, t, reuse)?.is_none();
            some.push(needed.then(|| t.clone()));
        }
        Ok((some, all))
    };
    match s.split {
        Split::Whole => Ok(None),
        Split::Shard(shard) => {
            let (some, all) = pending()?;
            super::reproduce::study_shard(&some, &all, shard, s.progress).map(Some)
        }
        Split::Merge(count) => {
            let (some, all) = pending()?;
            super::reproduce::gather_study(&some, &all, count)?;
            Ok(None)
        }
    }
}

/// One learning-curve figure with its rows of the report (`--figure`): only the trainings
/// its panels draw are run (or, with `reuse`, read), into the folders the whole study
/// uses, so that the whole study run later with `--reuse` keeps them. Writes the figure
/// and `REPORT-<figure>.md`.
pub fn balance_figure(s: &ReproduceSettings, figure: LearningFigure, reuse: bool) -> Result<Value> {
    check_configs(s)?;
    let only = figure.trainings();
    if let Some(shard) = split(s, &only, reuse)? {
        return Ok(shard);
    }
    let all = trainings(s)?;
    pool(s, &all, &only, reuse)?;
    let mut trained = Trained(vec![None; TRAININGS.len()]);
    for &i in &only {
        trained.0[i] = Some(training(s, &all, i, reuse)?);
    }
    draw(s, &all, figure, &trained)?;
    write_report(
        &OutDir::new(&s.out),
        &format!("REPORT-{}.md", figure.name()),
        &format!(
            "# pmp: the balancing robot (paper section 4.2), `{}` alone",
            figure.file()
        ),
        s.quick.then_some("2 runs of 30 episodes, 5 roll-outs"),
        &format!("pmp reproduce --task balance --figure {}", figure.name()),
        &figure.rows(&trained),
        "These rows are the whole study's (`pmp reproduce --task balance`, `REPORT-balance.md`) for the trainings this figure draws.",
        json!({}),
    )
}

/// The whole study; `reuse` keeps trainings already done.
pub fn balance_study(s: &ReproduceSettings, reuse: bool) -> Result<Value> {
    check_configs(s)?;
    let every: Vec<usize> = (0..TRAININGS.len()).collect();
    if let Some(shard) = split(s, &every, reuse)? {
        return Ok(shard);
    }
    let (linear, _) = evaluation(s, "balance_baseline_linear")?;
    let (extrinsic, _) = evaluation(s, "balance_baseline_extrinsic")?;
    let all = trainings(s)?;
    pool(s, &all, &every, reuse)?;
    let mut trained = vec![];
    for i in 0..TRAININGS.len() {
        trained.push(Some(training(s, &all, i, reuse)?));
    }
    let trained = Trained(trained);
    for figure in LearningFigure::ALL {
        draw(s, &all, figure, &trained)?;
    }
    let model = model_check(s)?;
    let (best, best_e) = evaluation(s, "balance_evaluate")?;
    let replans = replanning(s, REPLANNING[0].0, reuse)?;
    let every_step = replanning(s, REPLANNING[1].0, reuse)?;
    let compositions: Vec<_> = COMPOSITIONS
        .iter()
        .map(|n| composition(s, n))
        .collect::<Result<_>>()?;
    let targets = generalization(s, "balance_generalize_targets")?;
    let starts = generalization(s, "balance_generalize_starts")?;
    let (best_dmp, best_dmp_e) = evaluation(s, "balance_evaluate_dmp")?;
    let cost = |e: &balance::BalanceEvaluation| -> Vec<f64> {
        e.rollouts.iter().map(|r| r.cost.total()).collect()
    };
    let (best_costs, best_dmp_costs) = (cost(&best_e), cost(&best_dmp_e));
    // Figure 7C: the DMP's variance at the PMP's via-point time.
    let via_k = (best.via_point_time.unwrap_or(f64::NAN) / best_e.task.dt).round() as usize;
    let dmp_dips = balance::variance_dips(&best_dmp_e.rollouts, via_k)
        .iter()
        .map(|(k, v)| format!("{k} {v:.3}"))
        .collect::<Vec<_>>()
        .join(", ");
    // The same evaluation noise for both: a paired comparison.
    let (tp, pp) = super::stats::paired(&best_costs, &best_dmp_costs);
    let (zb, pzb) = super::stats::mann_whitney(&best_costs, &best_dmp_costs);
    let id = balance::inverse_dynamics_check(&settings(s, "balance_evaluate_dmp")?.0, 10)?;
    let targets_dmp = generalization(s, "balance_generalize_targets_dmp")?;
    let starts_dmp = generalization(s, "balance_generalize_starts_dmp")?;

    let dips = best
        .variance_at_via_point_over_peak_before
        .iter()
        .map(|(k, v)| format!("{k} {v:.3}"))
        .collect::<Vec<_>>()
        .join(", ");
    let mut rows: Vec<[String; 3]> = vec![
        [
            "linear balance controller (LQR about upright)".into(),
            paper("balance/baseline/linear"),
            evaluated(&linear),
        ],
        [
            "AICO on the extrinsic cost (torque limits known)".into(),
            paper("balance/baseline/extrinsic"),
            evaluated(&extrinsic),
        ],
    ];
    rows.extend(LearningFigure::Figure9.rows(&trained));
    rows.extend([
        [
            "PMP-CMA, F = 25 N s, 20 runs × 2000, 20 roll-outs per evaluation (10 above), each run's policy chosen on selection roll-outs of its own".into(),
            "451 ± 212 (20 runs), all balance".into(),
            learned(trained.get(ROLLOUTS_20[0])),
        ],
        [
            "PMP-CMA, F = −25 N s, 20 runs × 2000, the same".into(),
            paper("balance/fig13/pmp-cma"),
            learned(trained.get(ROLLOUTS_20[1])),
        ],
    ]);
    rows.extend(LearningFigure::Figure12.rows(&trained));
    rows.extend([
        [
            "PMP-M's model: one-step error against the simulator on held-out roll-outs (q̈, ∂q̈/∂x, ∂q̈/∂u, relative)".into(),
            "converges to the analytic model's as data grow (spec)".into(),
            model
                .accuracy
                .iter()
                .filter(|r| r.row.search == crate::dynamics::lwr::SearchKind::KdTree)
                .map(|r| {
                    format!(
                        "{} torques, {} points: {:.3}, {:.3}, {:.4} (first second after the push: {:.3}, {:.3})",
                        r.torques,
                        r.row.points,
                        r.row.accel_rel_rmse,
                        r.row.d_state_rel_err,
                        r.row.d_control_rel_err,
                        r.row.accel_rel_rmse_recovery,
                        r.row.d_state_rel_err_recovery,
                    )
                })
                .collect::<Vec<_>>()
                .join("; "),
        ],
        [
            "the upright PMP planned on the analytic and on the densest learned model, on the analytic steps with the model's Jacobians and the model's steps with analytic Jacobians, and on the model paying to stay in its data".into(),
            "(not in the paper)".into(),
            model
                .plans
                .iter()
                .map(|p| match &p.failed {
                    Some(why) => format!("{}: the plan failed ({why})", p.model),
                    None => format!(
                        "{}: plan cost {:.4}, {} of {} roll-outs fell, cost {:.1}{}",
                        p.model,
                        p.plan_cost,
                        p.falls,
                        p.rollouts,
                        p.cost_mean,
                        p.lowest_log_support
                            .map_or(String::new(), |l| format!(", lowest log data density {l:.1}"))
                    ),
                })
                .collect::<Vec<_>>()
                .join("; "),
        ],
        [
            "best learned PMP (Fig. 7, 8)".into(),
            paper("balance/fig7/pmp"),
            evaluated(&best),
        ],
        [
            "torque-limited inverse dynamics along the best DMP's roll-outs: mean ‖q̈ − q̈_des‖"
                .into(),
            "at most 25 gradient steps (appendix A)".into(),
            format!(
                "exact box-constrained solve {:.2} rad/s², 25 gradient steps {:.2}, clipping {:.2}; a limit binds at {:.0} % of {} steps",
                id.box_least_squares,
                id.gradient,
                id.clip,
                100.0 * id.binding,
                id.steps
            ),
        ],
        [
            "best learned DMP (Fig. 7, 8)".into(),
            paper("balance/fig7/dmp"),
            evaluated(&best_dmp),
        ],
        [
            "best PMP against best DMP, the same 100 noisy roll-outs".into(),
            format!(
                "{} / {}",
                paper("balance/fig7/pmp"),
                paper("balance/fig7/dmp")
            ),
            format!(
                "paired t = {tp:.2}, p {}; Mann-Whitney z = {zb:.2}, p {}",
                pv(pp),
                pv(pzb)
            ),
        ],
        [
            format!(
                "variance at the via-point (t = {:.2} s) over its peak before (Fig. 7D)",
                best.via_point_time.unwrap_or(f64::NAN)
            ),
            "dips".into(),
            dips,
        ],
        [
            "DMP: its variance at the same time over its peak before (Fig. 7C)".into(),
            "no dip".into(),
            if dmp_dips.is_empty() {
                "the DMP's roll-outs fall before that time".into()
            } else {
                dmp_dips
            },
        ],
        [
            "arm targets (Fig. 10)".into(),
            paper("balance/fig10/pmp"),
            kept(&targets, "arm_target"),
        ],
        [
            "arm starts (Fig. 11)".into(),
            paper("balance/fig11/pmp"),
            kept(&starts, "arm_start"),
        ],
        [
            "DMP: arm targets (Fig. 10)".into(),
            paper("balance/fig10/dmp"),
            kept(&targets_dmp, "arm_target"),
        ],
        [
            "DMP: arm starts (Fig. 11)".into(),
            paper("balance/fig11/dmp"),
            kept(&starts_dmp, "arm_start"),
        ],
        [
            format!(
                "composition: the learned PMP plus the arm at a target at {} s (100 roll-outs per target)",
                compositions[0].settings.arm_time
            ),
            "cost sum works; a linear combination of movements usually fails (section 5)".into(),
            composed(&compositions[0]),
        ],
        [
            format!(
                "composition, the arm at {} s",
                compositions[1].settings.arm_time
            ),
            "-".into(),
            composed(&compositions[1]),
        ],
    ]);
    for (setting, what, paper_says) in [
        (
            "arm_start",
            "new arm starts (Fig. 11)",
            paper("balance/fig11/pmp"),
        ),
        ("force", "pushes from -50 to 50 N s", "-".to_string()),
        (
            "second_push",
            "a second push during the movement",
            "-".to_string(),
        ),
    ] {
        rows.push([
            format!(
                "re-planning every k steps against planning once and the DMP: {what} ({} roll-outs each)",
                replans.settings.rollouts
            ),
            paper_says,
            replanned(&replans, setting),
        ]);
    }
    for (setting, what) in [
        ("arm_start", "new arm starts"),
        ("force", "pushes from -50 to 50 N s"),
        ("second_push", "a second push during the movement"),
    ] {
        rows.push([
            format!(
                "re-planning at every step (k = 1) against planning once: {what} ({} roll-outs each)",
                every_step.settings.rollouts
            ),
            "-".to_string(),
            replanned(&every_step, setting),
        ]);
    }
    rows.extend(LearningFigure::Phases.rows(&trained));
    write_report(
        &OutDir::new(&s.out),
        "REPORT-balance.md",
        "# pmp: the balancing robot (paper section 4.2)",
        s.quick.then_some("2 runs of 30 episodes, 5 roll-outs"),
        "pmp reproduce --task balance",
        &rows,
        "Learning curves: `figure9.png` (Figures 9 and 13), `figure12.png` (PMP-M). Pictures: each experiment's folder (joint_angles.png, variance.png, torques.png, snapshots.png, movement.gif, learning_curve.png, generalize.png).",
        json!({}),
    )
}
