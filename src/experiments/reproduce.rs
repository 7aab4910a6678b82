//! `pmp reproduce`: every figure and table of the paper's section 4.1 in one run, from
//! the configs in `experiments/`, with the paper's figures beside ours in `REPORT.md`.
//!
//! Each experiment writes its own folder `<out>/<config name>/` exactly as the single
//! command would; the combined figures (Figures 3, 4A, 4B, 5), `table1.csv`,
//! `report.json` and `REPORT.md` go to `<out>/`. `--quick` cuts every experiment down
//! (3 runs, a tenth of the episodes, 200 roll-outs) to check the pipeline, not the
//! figures.
//!
//! A study splits into shards ([`Split`]): `--shard K/N` computes shard K's share of the
//! runs of every training and nothing else; `--merge-shards N` checks and gathers every
//! training's shards, then runs the study, computing no learning run, into the same bytes
//! as an unsplit study.

use super::checkpoint::{Shard, Split};
use super::evaluate::{self, EvaluateResult, EvaluateSettings};
use super::generalize::{self, GeneralizeSettings, SettingResult};
use super::paper::value as paper;
use super::stats::{paired, welch};
use super::train::{self, TrainResult, TrainSettings, TrainSummary};
use super::{Provenance, read_config};
use crate::output::{OutDir, mean_std, num, plot};
use crate::primitives::ViaPointPmp;
use anyhow::Result;
use serde::de::DeserializeOwned;
use serde_json::{Value, json};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Settings of `pmp reproduce`.
#[derive(Clone, Debug)]
pub struct ReproduceSettings {
    /// The folder of experiment configs.
    pub experiments: PathBuf,
    /// The results folder.
    pub out: PathBuf,
    /// Shortened experiments (a pipeline check).
    pub quick: bool,
    /// Worker threads for training.
    pub threads: Option<usize>,
    /// Show progress bars.
    pub progress: bool,
    /// All here, one shard of the trainings' runs, or a merge of shards.
    pub split: Split,
}

/// The place of each training's first run in its study's list of runs.
pub(super) fn offsets(trainings: &[TrainSettings]) -> Vec<usize> {
    trainings
        .iter()
        .scan(0, |next, t| {
            let first = *next;
            *next += t.runs;
            Some(first)
        })
        .collect()
}

/// Shard `shard`'s share of every training of a study (`None`: one kept as it is, which
/// the merge keeps too); nothing else of the study runs. Returns what it did, as JSON.
pub(super) fn study_shard(
    trainings: &[Option<TrainSettings>],
    all: &[TrainSettings],
    shard: Shard,
    progress: bool,
) -> Result<Value> {
    let offsets = offsets(all);
    let mut runs = 0;
    let mut mine = vec![];
    for (t, offset) in trainings.iter().zip(offsets) {
        if let Some(t) = t {
            let here = shard.runs(offset, t.runs).len();
            if progress && here > 0 {
                crate::note!(
                    "{}: {here} of its {} runs, in shard {shard}",
                    t.out_dir().display(),
                    t.runs
                );
            }
            mine.push((t, offset));
            runs += here;
        }
    }
    train::train_shards(&mine, shard, progress)?;
    Ok(json!({ "shard": shard.to_string(), "runs": runs }))
}

/// Before a merged study computes anything: every training's shards (`None`: a training
/// kept as it is) checked and gathered, so that a missing shard stops it at once.
pub(super) fn gather_study(
    trainings: &[Option<TrainSettings>],
    all: &[TrainSettings],
    count: usize,
) -> Result<()> {
    for (t, offset) in trainings.iter().zip(offsets(all)) {
        if let Some(t) = t {
            train::gather_shards(t, count, offset)?;
        }
    }
    Ok(())
}

/// One training of a study: whole, or merged from its shards.
pub(super) fn study_training(
    t: &TrainSettings,
    split: Split,
    offset: usize,
    progress: bool,
) -> Result<(TrainResult, TrainSummary)> {
    match split {
        Split::Merge(count) => train::train_merged(t, count, offset, progress),
        _ => train::train_into(t, progress),
    }
}

/// Moves a path of a config that lies in the study's own results folder (`results/`
/// beside the configs' folder, where their paths point) into the chosen results folder.
pub(super) fn retarget(path: &Path, experiments: &Path, out: &Path) -> PathBuf {
    let base = super::normalize(&experiments.join("..").join("results"));
    match super::normalize(path).strip_prefix(&base) {
        Ok(rest) => out.join(rest),
        Err(_) => path.to_path_buf(),
    }
}

/// [`retarget`] for a policy, which may be a name rather than a file.
fn retarget_policy(policy: &str, experiments: &Path, out: &Path) -> String {
    retarget(Path::new(policy), experiments, out)
        .to_string_lossy()
        .to_string()
}

impl ReproduceSettings {
    fn config<T: DeserializeOwned>(&self, name: &str) -> Result<T> {
        read_config(&self.experiments.join(format!("{name}.toml")))
    }

    fn dir(&self, name: &str) -> Result<OutDir> {
        OutDir::staged(self.out.join(name))
    }

    /// A training's settings: its config, in the results folder, shortened if quick.
    fn train_settings(&self, name: &str) -> Result<TrainSettings> {
        let file = self.experiments.join(format!("{name}.toml"));
        let mut s = TrainSettings::from_config(&file, None)?;
        s.out = Some(self.out.join(name));
        s.threads = self.threads.or(s.threads);
        if self.quick {
            s.runs = s.runs.min(3);
            s.episodes = (s.episodes / 10).max(50);
        }
        s.validate()
            .map_err(|e| e.context(format!("config file {}", file.display())))?;
        Ok(s)
    }

    /// Every config of the study read and checked before anything runs, so that a bad
    /// key in the last one does not leave the first ones' folders behind a failed study
    /// (and before `pmp slurm` submits it).
    pub fn check_configs(&self) -> Result<()> {
        for name in VIA_POINT_TRAININGS {
            self.train_settings(name)?;
        }
        for name in VIA_POINT_EVALUATIONS {
            let e: EvaluateSettings = self.config(name)?;
            super::limits::count("rollouts", e.rollouts, 1, super::limits::MAX_ROLLOUTS)?;
        }
        for name in VIA_POINT_GENERALIZATIONS {
            let _: GeneralizeSettings = self.config(name)?;
        }
        Ok(())
    }

    fn train(&self, name: &str) -> Result<(TrainResult, TrainSummary)> {
        let s = self.train_settings(name)?;
        if self.progress {
            crate::note!("{name}: {} runs x {} episodes", s.runs, s.episodes);
        }
        let all = self.trainings()?;
        let i = VIA_POINT_TRAININGS
            .iter()
            .position(|n| *n == name)
            .expect("a training of the study");
        study_training(&s, self.split, offsets(&all)[i], self.progress)
    }

    /// Every training of the study, in order.
    fn trainings(&self) -> Result<Vec<TrainSettings>> {
        VIA_POINT_TRAININGS
            .iter()
            .map(|n| self.train_settings(n))
            .collect()
    }

    fn evaluate(&self, name: &str) -> Result<(EvaluateResult, evaluate::EvaluateSummary)> {
        let mut s: EvaluateSettings = self.config(name)?;
        s.out = Some(self.out.join(name));
        s.policy = retarget_policy(&s.policy, &self.experiments, &self.out);
        if self.quick {
            s.rollouts = s.rollouts.min(200);
        }
        let dir = self.dir(name)?;
        let r = evaluate::run(&s)?;
        let summary = evaluate::write(&r, &dir)?;
        dir.commit()?;
        Ok((r, summary))
    }

    fn generalize(
        &self,
        name: &str,
    ) -> Result<(Vec<SettingResult>, super::generalize::GeneralizeSummary)> {
        let mut s: GeneralizeSettings = self.config(name)?;
        s.out = Some(self.out.join(name));
        s.policy = retarget_policy(&s.policy, &self.experiments, &self.out);
        let dir = self.dir(name)?;
        let (r, source, task) = generalize::run(&s)?;
        let summary = generalize::write(&s, &r, &source, &task, &dir)?;
        dir.commit()?;
        Ok((r, summary))
    }
}

fn costs(r: &EvaluateResult) -> Vec<f64> {
    r.rollouts.iter().map(|x| x.cost.total()).collect()
}

fn evaluate_panels(r: &EvaluateResult, label: &str) -> (plot::Panel, plot::Panel) {
    let task = &r.task;
    let t: Vec<f64> = (1..=task.horizon).map(|k| k as f64).collect();
    let (mean, var) = evaluate::position_moments(&r.rollouts);
    let markers = evaluate::task_markers(task);
    let traj = plot::Panel {
        axes: plot::Axes {
            title: format!("{label}: 100 roll-outs"),
            x_label: "time index t".into(),
            y_label: "position φ".into(),
            log_y: false,
            log_x: false,
            y_range: None,
        },
        bands: vec![plot::Band {
            label: "mean".into(),
            x: t.clone(),
            y: mean,
            spread: None,
            reference: false,
        }],
        background: r
            .rollouts
            .iter()
            .take(100)
            .map(|x| (t.clone(), x.states.iter().map(|s| s[0]).collect()))
            .collect(),
        markers,
    };
    let var = plot::Panel {
        axes: plot::Axes {
            title: format!("{label}: variance of the position"),
            x_label: "time index t".into(),
            y_label: "variance of φ".into(),
            log_y: false,
            log_x: false,
            y_range: None,
        },
        bands: vec![plot::Band {
            label: "roll-outs".into(),
            x: t,
            y: var,
            spread: None,
            reference: false,
        }],
        background: vec![],
        markers: vec![],
    };
    (traj, var)
}

fn curve_panel(title: &str, runs: &[(&str, &TrainResult)], optimum: Option<f64>) -> plot::Panel {
    let noisy = runs.iter().any(|(_, r)| r.settings.noise() > 0.0);
    let mut bands = vec![];
    let mut max_ep = 1.0f64;
    for (label, r) in runs {
        let bests: Vec<Vec<f64>> = r
            .runs
            .iter()
            .map(|x| train::best_so_far(&x.costs))
            .collect();
        let n = r.settings.episodes;
        max_ep = max_ep.max(n as f64);
        let idx = log_thinned(n);
        let (ys, sds): (Vec<f64>, Vec<f64>) = idx
            .iter()
            .map(|&e| mean_std(&bests.iter().map(|b| b[e]).collect::<Vec<_>>()))
            .unzip();
        bands.push(plot::Band {
            label: format!("{label} ({} runs)", r.runs.len()),
            x: idx.iter().map(|&e| (e + 1) as f64).collect(),
            y: ys,
            spread: Some(sds),
            reference: false,
        });
    }
    if let Some(o) = optimum {
        bands.push(plot::Band::optimum(o, noisy, 1.0, max_ep));
    }
    learning_panel(title, bands)
}

/// A learning-curve panel: best cost so far against episodes, both on log scales.
pub fn learning_panel(title: &str, bands: Vec<plot::Band>) -> plot::Panel {
    plot::Panel {
        axes: plot::Axes {
            title: title.into(),
            x_label: "episode (log scale)".into(),
            y_label: "best cost so far (log scale)".into(),
            log_y: true,
            log_x: true,
            y_range: None,
        },
        bands,
        background: vec![],
        markers: vec![],
    }
}

/// About 400 of the indices `0..n`, evenly in log(index + 1): a learning curve thinned.
pub fn log_thinned(n: usize) -> Vec<usize> {
    let n = n.max(1);
    let mut idx: Vec<usize> = (0..400)
        .map(|i| ((n as f64).powf(i as f64 / 399.0) as usize).clamp(1, n) - 1)
        .collect();
    idx.dedup();
    idx
}

fn generalize_panel(r: &[SettingResult], title: &str) -> plot::Panel {
    let t: Vec<f64> = (1..=r[0].mean.len()).map(|k| k as f64).collect();
    plot::Panel {
        axes: plot::Axes {
            title: title.into(),
            x_label: "time index t".into(),
            y_label: "mean position φ".into(),
            log_y: false,
            log_x: false,
            y_range: None,
        },
        bands: r
            .iter()
            .map(|x| plot::Band {
                label: format!("φ_1 = {}, φ_T = {}", x.start, x.target),
                x: t.clone(),
                y: x.mean.clone(),
                spread: None,
                reference: false,
            })
            .collect(),
        background: vec![],
        markers: vec![plot::Marker {
            label: "via-point".into(),
            x: 30.0,
            y: -0.2,
        }],
    }
}

fn max_err(r: &[SettingResult]) -> f64 {
    r.iter().map(|x| x.via_point_error).fold(0.0, f64::max)
}

/// The configs of the via-point study, by kind.
const VIA_POINT_TRAININGS: [&str; 8] = [
    "fig4a_pmp_no_noise",
    "fig4a_pmp_no_noise_restarts",
    "fig4a_pmp_no_noise_surrogate",
    "fig4a_dmp_cma_no_noise",
    "fig4a_dmp_pi2_no_noise",
    "fig4b_pmp_noise",
    "fig4b_dmp_cma_noise",
    "fig4b_dmp_pi2_noise",
];
const VIA_POINT_EVALUATIONS: [&str; 4] = [
    "fig3_pmp_optimal",
    "fig3_dmp_optimal",
    "best_pmp_1000",
    "best_dmp_1000",
];
const VIA_POINT_GENERALIZATIONS: [&str; 4] = [
    "fig5_pmp_start",
    "fig5_pmp_target",
    "fig5_dmp_start",
    "fig5_dmp_target",
];

/// Runs the whole via-point study.
pub fn via_point(s: &ReproduceSettings) -> Result<Value> {
    s.check_configs()?;
    let all = s.trainings()?;
    let some: Vec<Option<TrainSettings>> = all.iter().cloned().map(Some).collect();
    match s.split {
        Split::Shard(shard) => return study_shard(&some, &all, shard, s.progress),
        Split::Merge(count) => gather_study(&some, &all, count)?,
        Split::Whole => train::compute_trainings(&all.iter().collect::<Vec<_>>(), s.progress)?,
    }
    let root = OutDir::new(&s.out);

    // Figure 3: the optimal policies.
    let (pmp3, pmp3s) = s.evaluate("fig3_pmp_optimal")?;
    let (dmp3, dmp3s) = s.evaluate("fig3_dmp_optimal")?;
    let (cp, cd) = (costs(&pmp3), costs(&dmp3));
    let (tw, pw) = welch(&cp, &cd);
    let (tp, pp) = paired(&cp, &cd);
    let (mut dt, mut dv) = evaluate_panels(&dmp3, "optimal DMP");
    let (mut pt, mut pv) = evaluate_panels(&pmp3, "optimal PMP");
    // One scale per row, so that the figure compares what it exists to compare.
    let (traj, var) = (
        plot::shared_y_range(&[&dt, &pt]),
        plot::shared_y_range(&[&dv, &pv]),
    );
    (dt.axes.y_range, pt.axes.y_range) = (Some(traj), Some(traj));
    (dv.axes.y_range, pv.axes.y_range) = (Some(var), Some(var));
    root.write_png("figure3.png", |p| plot::grid(p, 2, &[dt, pt, dv, pv]))?;

    // Figure 4: learning.
    let (p4a, p4as) = s.train("fig4a_pmp_no_noise")?;
    let (r4a, r4as) = s.train("fig4a_pmp_no_noise_restarts")?;
    let (q4a, q4as) = s.train("fig4a_pmp_no_noise_surrogate")?;
    let (d4a, d4as) = s.train("fig4a_dmp_cma_no_noise")?;
    let (i4a, i4as) = s.train("fig4a_dmp_pi2_no_noise")?;
    let (p4b, p4bs) = s.train("fig4b_pmp_noise")?;
    let (d4b, d4bs) = s.train("fig4b_dmp_cma_noise")?;
    let (i4b, i4bs) = s.train("fig4b_dmp_pi2_noise")?;
    root.write_png("figure4a.png", |p| {
        plot::grid(
            p,
            1,
            &[curve_panel(
                "Figure 4A: no noise",
                &[
                    ("PMP-CMA", &p4a),
                    ("DMP-CMA", &d4a),
                    ("DMP-PI²", &i4a),
                    ("PMP, CMA-ES with surrogate and restarts", &q4a),
                ],
                p4a.optimum,
            )],
        )
    })?;
    root.write_png("figure4b.png", |p| {
        plot::grid(
            p,
            1,
            &[curve_panel(
                "Figure 4B: σ = 20, 20 roll-outs per evaluation",
                &[("PMP-CMA", &p4b), ("DMP-CMA", &d4b), ("DMP-PI²", &i4b)],
                p4b.optimum,
            )],
        )
    })?;

    // Table 1: the learned first via-point.
    let handset = ViaPointPmp::handset_optimal().theta;
    let stats = |r: &TrainResult, i: usize| {
        mean_std(&r.runs.iter().map(|x| x.final_mean[i]).collect::<Vec<_>>())
    };
    let printed = |t: [(&str, &str); 5], i: usize| format!("{} ± {}", t[i].0, t[i].1);
    root.write_csv(
        "table1.csv",
        &[
            "parameter",
            "optimal",
            "no_noise_mean",
            "no_noise_std",
            "paper_no_noise",
            "noise_mean",
            "noise_std",
            "paper_noise",
        ],
        (0..5).map(|i| {
            let (m0, s0) = stats(&p4a, i);
            let (m1, s1) = stats(&p4b, i);
            [
                ViaPointPmp::NAMES[i].to_string(),
                num(handset[i]),
                num(m0),
                num(s0),
                printed(super::paper::TABLE1_NO_NOISE, i),
                num(m1),
                num(s1),
                printed(super::paper::TABLE1_NOISE, i),
            ]
        }),
    )?;

    // The best learned policies over the Figure 3 roll-outs.
    let (bp, bps) = s.evaluate("best_pmp_1000")?;
    let (bd, bds) = s.evaluate("best_dmp_1000")?;
    let (tb, pb) = paired(&costs(&bp), &costs(&bd));

    // Figure 5: generalisation.
    let (gps, _) = s.generalize("fig5_pmp_start")?;
    let (gpt, _) = s.generalize("fig5_pmp_target")?;
    let (gds, _) = s.generalize("fig5_dmp_start")?;
    let (gdt, _) = s.generalize("fig5_dmp_target")?;
    root.write_png("figure5.png", |p| {
        plot::grid(
            p,
            2,
            &[
                generalize_panel(&gds, "A: DMP, new starts"),
                generalize_panel(&gps, "B: PMP, new starts"),
                generalize_panel(&gdt, "C: DMP, new targets"),
                generalize_panel(&gpt, "D: PMP, new targets"),
            ],
        )
    })?;

    // The report.
    let pm =
        |v: &evaluate::EvaluateSummary| format!("{:.1} ± {:.1}", v.cost.cost_mean, v.cost.cost_std);
    let fin = |t: &TrainSummary| format!("{:.1} ± {:.1}", t.final_cost_mean, t.final_cost_std);
    let e5 = |t: &TrainSummary| t.episodes_to_5pct_of_final_median.unwrap_or(f64::NAN);
    let within = |r: &TrainResult| {
        let o = r.optimum.unwrap_or(f64::NAN);
        r.runs.iter().filter(|x| x.best_cost <= 1.003 * o).count()
    };
    let (d1, d1s) = stats(&p4b, 0);
    let (g1, g1s) = stats(&p4b, 1);
    // A no-noise PMP training beyond the paper: its cost, runs at the optimum and speed.
    let with_speed = |r: &TrainResult, rs: &TrainSummary| {
        format!(
            "{} ({} of {} runs within 0.3 % of {:.2}; episodes to 1 %, median {})",
            fin(rs),
            within(r),
            r.runs.len(),
            r.optimum.unwrap_or(f64::NAN),
            rs.episodes_to_1pct_median.unwrap_or(f64::NAN)
        )
    };
    let rows: Vec<[String; 3]> = vec![
        [
            "Fig. 3: optimal PMP, 1000 roll-outs".into(),
            paper("via-point/fig3/pmp-optimal"),
            pm(&pmp3s),
        ],
        [
            "Fig. 3: optimal DMP, 1000 roll-outs".into(),
            paper("via-point/fig3/dmp-optimal"),
            pm(&dmp3s),
        ],
        [
            "Fig. 3: DMP worse than PMP (t-test)".into(),
            paper("via-point/fig3/test"),
            format!("Welch t = {tw:.1}, p = {pw:.1e}; paired t = {tp:.1}, p = {pp:.1e}"),
        ],
        [
            "Fig. 4A: PMP-CMA, no noise".into(),
            paper("via-point/fig4a/pmp-cma"),
            format!(
                "{} ({} of {} runs within 0.3 % of {:.2})",
                fin(&p4as),
                within(&p4a),
                p4a.runs.len(),
                p4a.optimum.unwrap_or(f64::NAN)
            ),
        ],
        [
            "Fig. 4A: PMP-CMA, no noise, with IPOP restarts (beyond the paper)".into(),
            paper("via-point/fig4a/pmp-cma"),
            with_speed(&r4a, &r4as),
        ],
        [
            "Fig. 4A: PMP-CMA, no noise, with a surrogate and restarts (beyond the paper)".into(),
            paper("via-point/fig4a/pmp-cma"),
            with_speed(&q4a, &q4as),
        ],
        [
            "Fig. 4A: DMP-CMA, no noise".into(),
            paper("via-point/fig4a/dmp-cma"),
            fin(&d4as),
        ],
        [
            "Fig. 4A: DMP-PI², no noise".into(),
            paper("via-point/fig4a/dmp-pi2"),
            fin(&i4as),
        ],
        [
            "Fig. 4A: episodes to 5 % of the final cost (median), PMP / DMP-CMA".into(),
            paper("via-point/speed"),
            format!("{} / {}", e5(&p4as), e5(&d4as)),
        ],
        [
            "Fig. 4B: PMP-CMA, σ = 20 (best so far)".into(),
            paper("via-point/fig4b/pmp-cma"),
            fin(&p4bs),
        ],
        [
            "Fig. 4B: DMP-CMA, σ = 20 (best so far)".into(),
            paper("via-point/fig4b/dmp-cma"),
            fin(&d4bs),
        ],
        [
            "Fig. 4B: DMP-PI², σ = 20 (best so far)".into(),
            paper("via-point/fig4b/dmp-pi2"),
            fin(&i4bs),
        ],
        [
            "Fig. 4B: episodes to 5 % of the final cost (median), PMP / DMP-CMA".into(),
            paper("via-point/speed"),
            format!("{} / {}", e5(&p4bs), e5(&d4bs)),
        ],
        {
            let n = p4b.settings.episodes.min(d4b.settings.episodes);
            let at = |r: &TrainResult| {
                mean_std(
                    &r.runs
                        .iter()
                        .map(|x| train::best_so_far(&x.costs)[n - 1])
                        .collect::<Vec<_>>(),
                )
            };
            let ((a, sa), (b, sb)) = (at(&p4b), at(&d4b));
            [
                format!("Fig. 4B at equal budget ({n} episodes): PMP-CMA / DMP-CMA best so far"),
                format!(
                    "{} / {}",
                    paper("via-point/fig4b/pmp-cma"),
                    paper("via-point/fig4b/dmp-cma")
                ),
                format!("{a:.1} ± {sa:.1} / {b:.1} ± {sb:.1}"),
            ]
        },
        [
            "best learned PMP, 1000 roll-outs".into(),
            paper("via-point/best/pmp"),
            pm(&bps),
        ],
        [
            "best learned DMP, 1000 roll-outs".into(),
            paper("via-point/best/dmp"),
            format!(
                "{} (paired t against the PMP = {tb:.1}, p = {pb:.1e})",
                pm(&bds)
            ),
        ],
        [
            "Table 1: learned d¹, σ = 20".into(),
            format!(
                "{} ± {}",
                super::paper::TABLE1_NOISE[0].0,
                super::paper::TABLE1_NOISE[0].1
            ),
            format!("{d1:.3} ± {d1s:.3}"),
        ],
        [
            "Table 1: learned g¹, σ = 20".into(),
            format!(
                "{} ± {}",
                super::paper::TABLE1_NOISE[1].0,
                super::paper::TABLE1_NOISE[1].1
            ),
            format!("{g1:.3} ± {g1s:.3}"),
        ],
        [
            "Fig. 5: largest via-point error, PMP (starts / targets)".into(),
            paper("via-point/fig5/pmp"),
            format!("{:.3} / {:.3}", max_err(&gps), max_err(&gpt)),
        ],
        [
            "Fig. 5: largest via-point error, DMP (starts / targets)".into(),
            paper("via-point/fig5/dmp"),
            format!("{:.3} / {:.3}", max_err(&gds), max_err(&gdt)),
        ],
    ];
    write_report(
        &root,
        "REPORT.md",
        "# pmp: the via-point study (paper section 4.1)",
        s.quick
            .then_some("3 runs, a tenth of the episodes, 200 roll-outs"),
        "pmp reproduce",
        &rows,
        "Figures: `figure3.png`, `figure4a.png`, `figure4b.png`, `figure5.png`; Table 1: `table1.csv`.",
        json!({"t_test": {"welch_t": tw, "welch_p": pw, "paired_t": tp, "paired_p": pp}}),
    )
}

/// Writes a study's `REPORT*.md` (a table of experiment, paper, pmp) and the same rows as
/// JSON beside it (`report*.json`, with `extra`'s keys), and returns that JSON.
#[allow(clippy::too_many_arguments)]
pub fn write_report(
    root: &OutDir,
    file: &str,
    title: &str,
    quick: Option<&str>,
    command: &str,
    rows: &[[String; 3]],
    footer: &str,
    extra: Value,
) -> Result<Value> {
    let mut md = String::new();
    let _ = writeln!(md, "{title}\n");
    if let Some(q) = quick {
        let _ = writeln!(
            md,
            "**Quick run** ({q}): a pipeline check, not the paper's figures.\n"
        );
    }
    let _ = writeln!(
        md,
        "Made by pmp {} with `{command}`; every experiment's settings and seed are in its folder's `summary.json`.\n",
        env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(md, "| experiment | paper | pmp |\n|---|---|---|");
    for r in rows {
        let _ = writeln!(md, "| {} | {} | {} |", r[0], r[1], r[2]);
    }
    if !footer.is_empty() {
        let _ = writeln!(md, "\n{footer}");
    }
    root.write_bytes(file, md.as_bytes())?;
    let mut report = json!({
        "rows": rows.iter().map(|r| json!({"experiment": r[0], "paper": r[1], "pmp": r[2]})).collect::<Vec<_>>(),
        "quick": quick.is_some(),
        "provenance": Provenance::new(command, 1),
    });
    if let (Some(m), Value::Object(e)) = (report.as_object_mut(), extra) {
        m.extend(e);
    }
    let json_file = file.replace("REPORT", "report").replace(".md", ".json");
    root.write_json(&json_file, &report)?;
    Ok(report)
}
