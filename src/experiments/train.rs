//! `pmp train`: independent learning runs of a primitive on a task, in parallel.
//!
//! Run `r` draws its search noise from stream `(seed, SEARCH, r)` and the task noise of
//! roll-out `i` of episode `e` from `(seed, TRAIN_NOISE, r, e, i)`, so the results do not
//! depend on the number of threads. An episode is one evaluated parameter vector (the
//! mean cost of `rollouts_per_eval` roll-outs); `learning_curve.csv` holds every one.
//!
//! The task noise is common to a generation: every candidate of CMA-ES generation `g`
//! meets the same noise (stream `(seed, TRAIN_NOISE, r, g, i)`), so that candidates are
//! ranked on their merit rather than on their luck (common random numbers). Without it,
//! at σ = 20 and 20 roll-outs per evaluation, CMA-ES stalls at d ≈ 0.26 with policies
//! about 6 % above the optimum.
//!
//! A run's learned policy is the final mean of its search distribution (balance: the
//! cheapest of its candidates over roll-outs of their own, [`Selection`]); the best
//! evaluated point is reported too, but with noise its cost is an optimistic estimate.

use super::checkpoint::{RunStore, Shard};
use super::objective::{Assessment, Objective};
use super::policy::PolicyFile;
use super::registry::{self, Learner};
pub use super::train_settings::{Algorithm, Selection, TrainSettings};
use super::{MethodKind, Provenance, TaskKind};
use crate::output::{OutDir, mean_std, median, num, plot};
use crate::primitives::ViaPointPmp;
use crate::rng::{self, purpose};
use crate::search::{
    CmaEs, CurveRecorder, Evaluation, Observer, Optimizer, Surrogate, SurrogateSettings, learn,
    learn_pi2,
};
use anyhow::{Result, bail};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// One learning run's outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// The cost of every episode.
    pub costs: Vec<f64>,
    /// The best evaluated parameters (natural units): biased towards lucky noise when
    /// the task is noisy.
    pub best_theta: Vec<f64>,
    /// The best cost.
    pub best_cost: f64,
    /// The run's learned policy (natural units): the search distribution's final mean
    /// (balance: the candidate [`Selection`] chooses: that mean, the best evaluated point or
    /// a search mean of the run's second half).
    pub final_mean: Vec<f64>,
    /// Episodes until the best cost came within 1 % of the optimum.
    pub episodes_to_1pct: Option<usize>,
    /// Balance: the learned policy judged (CMA-ES: with what the run learned; see
    /// [`TrainResult::assessed`]); `None` in runs kept by a version before PI²'s runs
    /// judged their own.
    pub assessment: Option<Assessment>,
    /// What the run learned besides its parameters (PMP-M: its model's data, and the
    /// reference of its trust region if it has one).
    #[serde(default)]
    pub learned: Vec<crate::primitives::Table>,
}

/// All runs of one `train`.
#[derive(Clone, Debug)]
pub struct TrainResult {
    /// The settings used.
    pub settings: TrainSettings,
    /// The runs, in run order.
    pub runs: Vec<RunResult>,
    /// The task's optimal expected cost at this noise level, if known.
    pub optimum: Option<f64>,
    /// Parameter names.
    pub names: Vec<String>,
    /// The parameter box.
    pub space: crate::search::ParamSpace,
    /// Balance: each run's learned policy over [`ASSESS_ROLLOUTS`] roll-outs (the best
    /// cost so far of a noisy task is an optimistic measure).
    pub assessed: Option<Vec<Assessment>>,
}

/// Roll-outs per learned policy in a balancing training's assessment.
pub const ASSESS_ROLLOUTS: usize = 100;

struct Progress<'a>(&'a indicatif::ProgressBar);

impl Observer for Progress<'_> {
    fn observe(&mut self, _e: &Evaluation<'_>) {
        self.0.inc(1);
    }
}

/// One learning run of PI² on a DMP's weights; the gains stay at their initial values
/// (the centre of their range, where DMP-CMA starts too).
fn run_pi2(
    learner: &Learner,
    settings: &TrainSettings,
    run: usize,
    progress: &indicatif::ProgressBar,
) -> RunResult {
    let obj = learner.objective.as_ref();
    let steps = learner
        .steps
        .as_deref()
        .expect("validate(): PI² only with a step-based objective");
    let init = obj.initial();
    let k = steps.dim();
    let mut rec = CurveRecorder::default();
    let mut bar = Progress(progress);
    let seed = settings.seed;
    let weights = learn_pi2(
        steps,
        init[..k].to_vec(),
        &settings.pi2,
        &mut rng::stream(seed, &[purpose::SEARCH, run as u64]),
        settings.episodes,
        &|episode, i| {
            rng::stream(
                seed,
                &[purpose::TRAIN_NOISE, run as u64, episode as u64, i as u64],
            )
        },
        &mut [&mut rec, &mut bar],
    );
    let mut final_mean = weights;
    final_mean.extend_from_slice(&init[k..]);
    let mut result = finish_run(obj, rec, final_mean, |z| z.iter().copied().collect());
    if registry::assesses_learned_policies(settings.task) {
        let a = choose_learned_policy(&mut result, |theta| {
            obj.assess(theta, ASSESS_ROLLOUTS, seed, &[])
        });
        result.assessment = Some(a);
    }
    result
}

/// A run's result from its recorded curve and its final parameters.
fn finish_run(
    obj: &dyn Objective,
    rec: CurveRecorder,
    final_mean: Vec<f64>,
    to_theta: impl Fn(&DVector<f64>) -> Vec<f64>,
) -> RunResult {
    let (best_z, best_cost) = rec.best.clone().expect("at least one episode");
    let episodes_to_1pct = obj.optimum().and_then(|opt| {
        let mut best = f64::INFINITY;
        rec.costs.iter().position(|&c| {
            best = best.min(c);
            best <= 1.01 * opt
        })
    });
    let mut best_theta = to_theta(&best_z);
    if best_theta.len() < final_mean.len() {
        best_theta.extend_from_slice(&final_mean[best_theta.len()..]);
    }
    RunResult {
        costs: rec.costs,
        best_theta,
        best_cost,
        final_mean,
        episodes_to_1pct: episodes_to_1pct.map(|p| p + 1),
        assessment: None,
        learned: Vec::new(),
    }
}

/// A balance run's learned policy: the better, over fresh roll-outs, of CMA-ES's final
/// mean and its best evaluated point. Measured (10 runs of 1000 episodes, one roll-out per
/// evaluation): the final mean fell in most roll-outs in 6 runs and the best point in 2 of
/// those (and 5-43 % in the other 4), so neither alone is the run's result.
fn choose_learned_policy(r: &mut RunResult, assess: impl Fn(&[f64]) -> Assessment) -> Assessment {
    select_learned_policy(r, final_candidates(r), &assess, &assess)
}

/// A run's final search mean and its best evaluated point, named.
fn final_candidates(r: &RunResult) -> Vec<(String, Vec<f64>)> {
    vec![
        ("search mean".to_string(), r.final_mean.clone()),
        ("best evaluated point".to_string(), r.best_theta.clone()),
    ]
}

/// The learned policy among `candidates` (a name and parameters each): each judged by
/// `select`, the cheapest (the first of equals) taken and judged by `report` (with
/// [`super::train_settings::Selection`] checkpoints, on other roll-outs than `select`'s).
fn select_learned_policy(
    r: &mut RunResult,
    candidates: Vec<(String, Vec<f64>)>,
    select: impl Fn(&[f64]) -> Assessment,
    report: impl Fn(&[f64]) -> Assessment,
) -> Assessment {
    let mut chosen: Option<(f64, String, Vec<f64>)> = None;
    for (name, theta) in candidates {
        let c = select(&theta).cost_mean;
        if chosen.as_ref().is_none_or(|(best, _, _)| c < *best) {
            chosen = Some((c, name, theta));
        }
    }
    let (_, source, theta) = chosen.expect("at least the final mean");
    let a = report(&theta);
    r.final_mean = theta;
    Assessment { source, ..a }
}

/// Records the search mean after given episodes: candidates for the learned policy.
struct MeanCheckpoints {
    at: Vec<usize>,
    means: Vec<(usize, DVector<f64>)>,
}

impl Observer for MeanCheckpoints {
    fn observe(&mut self, e: &Evaluation<'_>) {
        if self.at.binary_search(&e.episode).is_ok() {
            self.means.push((e.episode, e.mean.clone()));
        }
    }
}

/// One learning run of CMA-ES on `obj`.
pub fn run_one(
    obj: &dyn Objective,
    settings: &TrainSettings,
    run: usize,
    progress: &indicatif::ProgressBar,
) -> RunResult {
    let space = obj.space().clone();
    let n = space.search_dim();
    let bounds = (DVector::zeros(n), DVector::from_element(n, 1.0));
    let es = CmaEs::new(
        space.to_unit(&obj.initial()),
        obj.exploration(),
        Some(bounds),
        &settings.cma,
        rng::stream(settings.seed, &[purpose::SEARCH, run as u64]),
    );
    let (mut plain, mut lq);
    let es: &mut dyn Optimizer = if settings.cma.surrogate {
        lq = Surrogate::new(es, &SurrogateSettings::default());
        &mut lq
    } else {
        plain = es;
        &mut plain
    };
    let mut rec = CurveRecorder::default();
    let mut bar = Progress(progress);
    let seed = settings.seed;
    let mut learning = obj.learning_run();
    let mut checkpoints = MeanCheckpoints {
        at: settings.selection.checkpoint_episodes(settings.episodes),
        means: Vec::new(),
    };
    learn(
        es,
        |_, generation, z| {
            let theta = space.from_unit(z);
            learning.episode(&theta, &|i| {
                rng::stream(
                    seed,
                    &[
                        purpose::TRAIN_NOISE,
                        run as u64,
                        generation as u64,
                        i as u64,
                    ],
                )
            })
        },
        settings.episodes,
        &mut [&mut rec, &mut bar, &mut checkpoints],
    );
    let final_mean = space.from_unit(&es.mean());
    let mut result = finish_run(obj, rec, final_mean, |z| space.from_unit(z));
    if registry::assesses_learned_policies(settings.task) {
        let report = |theta: &[f64]| learning.assess(theta, ASSESS_ROLLOUTS, seed, &[]);
        let a = if checkpoints.at.is_empty() {
            choose_learned_policy(&mut result, report)
        } else {
            let mut candidates = final_candidates(&result);
            candidates.extend(
                checkpoints
                    .means
                    .iter()
                    .map(|(e, z)| (format!("search mean after episode {e}"), space.from_unit(z))),
            );
            let path = [purpose::SELECTION, run as u64];
            let select =
                |theta: &[f64]| learning.assess(theta, settings.selection.rollouts, seed, &path);
            select_learned_policy(&mut result, candidates, select, report)
        };
        result.assessment = Some(a);
    }
    result.learned = learning.learned();
    result
}

/// A run whose costs are not all finite numbers is an error (the settings make the
/// task or the planner diverge), named with its first such episode.
fn check_run(r: &RunResult, run: usize) -> Result<()> {
    if let Some(e) = r.costs.iter().position(|c| !c.is_finite()) {
        anyhow::bail!(
            "run {run}, episode {}: the cost is {} (the task or the planner diverged under these settings)",
            e + 1,
            r.costs[e]
        );
    }
    Ok(())
}

/// The interval of progress lines for logs: `PMP_PROGRESS_SECONDS` (unset: none).
fn progress_log_interval() -> Option<std::time::Duration> {
    let v: f64 = std::env::var("PMP_PROGRESS_SECONDS").ok()?.parse().ok()?;
    (v > 0.0 && v.is_finite()).then(|| std::time::Duration::from_secs_f64(v.min(1e6)))
}

/// Runs every learning run (in parallel over `threads`), with a progress bar.
pub fn run(settings: &TrainSettings, show_progress: bool) -> Result<TrainResult> {
    run_stored(settings, show_progress, None)
}

/// A whole training into its results folder: the folder checked before anything is
/// computed, each finished run kept in `<out>.partial` (so that an interrupted training
/// resumes, [`RunStore`]), the folder published whole at the end; returns the summary.
pub fn train_into(
    settings: &TrainSettings,
    show_progress: bool,
) -> Result<(TrainResult, TrainSummary)> {
    publish(settings, show_progress, None)
}

/// One shard's share of a training split across machines
/// ([`super::checkpoint::Split`]): [`train_shards`] of this training alone.
/// `offset` is the place of the training's first run in its study (0 alone).
pub fn train_shard(
    settings: &TrainSettings,
    shard: Shard,
    offset: usize,
    show_progress: bool,
) -> Result<()> {
    train_shards(&[(settings, offset)], shard, show_progress)
}

/// The merge of a training split into `count` shards: their runs checked and gathered
/// ([`super::checkpoint::gather`]), then written as [`train_into`] writes them, without
/// computing a run; the same bytes as the unsplit training. The shards go once it is
/// published.
pub fn train_merged(
    settings: &TrainSettings,
    count: usize,
    offset: usize,
    show_progress: bool,
) -> Result<(TrainResult, TrainSummary)> {
    publish(settings, show_progress, Some((count, offset)))
}

/// The shards of a training checked and their runs gathered into its `<out>.partial`
/// ([`super::checkpoint::gather`]), without writing its folder.
pub fn gather_shards(settings: &TrainSettings, count: usize, offset: usize) -> Result<()> {
    settings.validate()?;
    let target = settings.out_dir();
    crate::output::check_target(&target)?;
    let store = RunStore::open(&target, &deciding(settings))?;
    gather_into(&store, &target, settings, count, offset)
}

/// [`super::checkpoint::gather`] into `store`, which then holds every run.
fn gather_into(
    store: &RunStore,
    target: &std::path::Path,
    settings: &TrainSettings,
    count: usize,
    offset: usize,
) -> Result<()> {
    let deciding = deciding(settings);
    super::checkpoint::gather(target, &deciding, offset, settings.runs, count, store)?;
    let done = store.finished(settings.runs);
    if done < settings.runs {
        bail!(
            "the shards of {} hold {done} of its {} runs",
            target.display(),
            settings.runs
        );
    }
    Ok(())
}

/// [`train_into`], or with `merge = (count, offset)` [`train_merged`].
fn publish(
    settings: &TrainSettings,
    show_progress: bool,
    merge: Option<(usize, usize)>,
) -> Result<(TrainResult, TrainSummary)> {
    settings.validate()?;
    let dir = OutDir::staged(settings.out_dir())?;
    let store = RunStore::open(dir.target(), &deciding(settings))?;
    if let Some((count, offset)) = merge {
        gather_into(&store, dir.target(), settings, count, offset)?;
    }
    if merge.is_none() {
        note_resuming(&store, &(0..settings.runs).collect::<Vec<_>>());
    }
    let note = format!(
        "finished runs are kept in {}; the same command resumes from them",
        store.dir().display()
    );
    crate::output::on_interrupt(note.clone());
    let result = run_stored(settings, show_progress, Some(&store));
    let target = dir.target().to_path_buf();
    let written = result.and_then(|result| {
        let summary = write(&result, &dir)?;
        dir.commit()?;
        store.finish()?;
        if merge.is_some() {
            super::checkpoint::remove_shards(&target)?;
        }
        Ok((result, summary))
    });
    crate::output::forget_interrupt_note(&note);
    let (result, summary) = written?;
    Ok((result, summary))
}

/// The settings as they decide a training's runs (the thread count and the output folder
/// do not).
fn deciding(s: &TrainSettings) -> TrainSettings {
    TrainSettings {
        threads: None,
        out: None,
        ..s.clone()
    }
}

/// The learning runs `which` (in parallel over `threads`, with a progress bar), each
/// taken from `store` when it is there and kept there when it is new.
fn compute_runs(
    settings: &TrainSettings,
    learner: &Learner,
    show_progress: bool,
    store: Option<&RunStore>,
    which: &[usize],
) -> Result<Vec<RunResult>> {
    let threads = settings
        .threads
        .unwrap_or_else(super::limits::default_threads);
    let job = Job {
        settings,
        learner,
        store,
        which,
    };
    let mut runs = compute_pool(&[job], threads, true, show_progress)?;
    Ok(runs.pop().unwrap_or_default())
}

/// One training's share of a pool of learning runs ([`compute_pool`]).
struct Job<'a> {
    settings: &'a TrainSettings,
    learner: &'a Learner,
    store: Option<&'a RunStore>,
    which: &'a [usize],
}

/// A run's expected time in roll-outs, for the order of a pool only (the longest first,
/// so that a pool ends on short runs while every thread is busy); no result depends on
/// it. A rough estimate: a PMP's plan counts as 60 of its task's roll-outs, a plan on a
/// learned model (PMP-M) as 3,000, and a re-planning roll-out as 20 for every re-plan.
fn run_weight(s: &TrainSettings) -> f64 {
    let rollouts = s.rollouts() as f64;
    let replans = s
        .replan_every
        .map_or(0.0, |k| 500.0 / k.max(1) as f64 * 20.0);
    let plan = match (s.method, &s.model_learning) {
        (MethodKind::Dmp, _) => 0.0,
        (MethodKind::Pmp, None) => 60.0,
        (MethodKind::Pmp, Some(_)) => 3000.0,
    };
    s.episodes as f64 * (plan + rollouts * (1.0 + replans))
}

/// The runs of `jobs` on one pool of `threads` threads (at most one per run), with one
/// progress bar: each run taken from its job's store when it is there, else computed and
/// kept there; the longest runs first ([`run_weight`]). Returns each job's runs in its
/// order (with `keep`; else none are held); at the first failing run the pool stops and
/// the first failure in that order is returned. The threads and the order change no
/// result.
fn compute_pool(
    jobs: &[Job<'_>],
    threads: usize,
    keep: bool,
    show_progress: bool,
) -> Result<Vec<Vec<RunResult>>> {
    let mut items: Vec<(usize, usize)> = jobs
        .iter()
        .enumerate()
        .flat_map(|(j, job)| (0..job.which.len()).map(move |k| (j, k)))
        .collect();
    let weights: Vec<f64> = jobs.iter().map(|j| run_weight(j.settings)).collect();
    items.sort_by(|a, b| weights[b.0].total_cmp(&weights[a.0]));
    let threads = threads.min(items.len()).max(1);
    let total: usize = jobs
        .iter()
        .map(|j| j.which.len() * j.settings.episodes)
        .sum();
    let bar = if show_progress {
        let b = indicatif::ProgressBar::new(total as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "train {bar:40} {pos}/{len} episodes [{elapsed} < {eta}]",
            )
            .expect("valid template"),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let next = AtomicUsize::new(0);
    // Per job and run: not started, or its outcome (the run itself only with `keep`).
    type Outcome = Option<Result<Option<RunResult>>>;
    let results: Mutex<Vec<Vec<Outcome>>> = Mutex::new(
        jobs.iter()
            .map(|j| j.which.iter().map(|_| None).collect())
            .collect(),
    );
    let done = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|s| {
        // Without a terminal (a batch job's log), a line every PMP_PROGRESS_SECONDS.
        if let Some(every) = progress_log_interval().filter(|_| !show_progress) {
            let (bar, done) = (&bar, &done);
            let started = std::time::Instant::now();
            s.spawn(move || {
                let mut last = std::time::Instant::now();
                while !done.load(Ordering::Relaxed) {
                    std::thread::sleep(std::time::Duration::from_millis(200));
                    if last.elapsed() >= every {
                        last = std::time::Instant::now();
                        crate::note!(
                            "train: {}/{total} episodes, {:.0} s",
                            bar.position(),
                            started.elapsed().as_secs_f64()
                        );
                    }
                }
            });
        }
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    loop {
                        let i = next.fetch_add(1, Ordering::SeqCst);
                        let Some(&(j, k)) = items.get(i) else {
                            break;
                        };
                        let res = one_run(&jobs[j], jobs[j].which[k], &bar)
                            .map(|run| keep.then_some(run));
                        let failed = res.is_err();
                        results.lock().expect("no worker panics")[j][k] = Some(res);
                        if failed {
                            next.store(items.len(), Ordering::SeqCst);
                        }
                    }
                })
            })
            .collect();
        let joined: Vec<_> = workers.into_iter().map(|w| w.join()).collect();
        done.store(true, Ordering::Relaxed);
        for j in joined {
            if let Err(e) = j {
                std::panic::resume_unwind(e);
            }
        }
    });
    bar.finish_and_clear();
    let mut all = Vec::with_capacity(jobs.len());
    for job in results.into_inner().expect("no worker panics") {
        let mut runs = Vec::with_capacity(job.len());
        for r in job {
            match r {
                Some(Ok(Some(run))) => runs.push(run),
                Some(Err(e)) => return Err(e),
                // Not held (`keep` off), or not started: an earlier run failed.
                Some(Ok(None)) | None => {}
            }
        }
        all.push(runs);
    }
    Ok(all)
}

/// Run `r` of `job`: from its store when it is there, else computed, checked and kept.
fn one_run(job: &Job<'_>, r: usize, bar: &indicatif::ProgressBar) -> Result<RunResult> {
    let settings = job.settings;
    if let Some(done) = job.store.map(|st| st.load(r)).transpose()?.flatten() {
        bar.inc(settings.episodes as u64);
        return Ok(done);
    }
    let res = match settings.algorithm {
        Algorithm::Pi2 => run_pi2(job.learner, settings, r, bar),
        Algorithm::Cma => run_one(job.learner.objective.as_ref(), settings, r, bar),
    };
    check_run(&res, r)?;
    if let Some(st) = job.store {
        st.save(r, &res)?;
    }
    Ok(res)
}

/// What a pool computes for one training.
struct Part<'a> {
    settings: &'a TrainSettings,
    learner: Learner,
    /// Where its runs go.
    store: RunStore,
    /// Which of its runs.
    runs: Vec<usize>,
}

/// Training `t`'s part of a pool with `runs`: its settings and folder checked, its store
/// opened by `open` (from its folder and the settings that decide its runs).
fn part<'a>(
    t: &'a TrainSettings,
    runs: Vec<usize>,
    open: impl FnOnce(&std::path::Path, &TrainSettings) -> Result<RunStore>,
) -> Result<Part<'a>> {
    t.validate()?;
    let target = t.out_dir();
    crate::output::check_target(&target)?;
    let store = open(&target, &deciding(t))?;
    note_resuming(&store, &runs);
    Ok(Part {
        settings: t,
        learner: super::learner(t)?,
        store,
        runs,
    })
}

/// Says that a training resumes: some of its runs `which` are already finished in
/// `store`, and some are left (so a study's trainings, published from the runs its pool
/// has just finished, say nothing).
fn note_resuming(store: &RunStore, which: &[usize]) {
    let done = store.finished_of(which);
    if done > 0 && done < which.len() {
        crate::note!(
            "resuming: {done} of {} runs already finished in {}",
            which.len(),
            store.dir().display()
        );
    }
}

/// [`compute_pool`] over `parts` into their stores, on as many threads as the most any
/// of them asks for; an interruption says where the finished runs are (after `what`).
fn pool_into(parts: &[Part<'_>], what: &str, show_progress: bool) -> Result<()> {
    let threads = parts
        .iter()
        .map(|p| {
            p.settings
                .threads
                .unwrap_or_else(super::limits::default_threads)
        })
        .max()
        .unwrap_or(1);
    let jobs: Vec<Job<'_>> = parts
        .iter()
        .map(|p| Job {
            settings: p.settings,
            learner: &p.learner,
            store: Some(&p.store),
            which: &p.runs,
        })
        .collect();
    let dirs: Vec<String> = parts
        .iter()
        .map(|p| p.store.dir().display().to_string())
        .collect();
    let note = format!(
        "{what}finished runs are kept in {}; the same command resumes from them",
        dirs.join(", ")
    );
    crate::output::on_interrupt(note.clone());
    let done = compute_pool(&jobs, threads, false, show_progress).map(|_| ());
    crate::output::forget_interrupt_note(&note);
    done
}

/// The runs of several trainings on one pool of threads, each kept in its
/// `<out>.partial` ([`RunStore`]) and none published: a study's trainings then publish
/// in turn from their finished runs ([`train_into`]), and no thread waits at the end of
/// one training while another has runs to do.
pub fn compute_trainings(trainings: &[&TrainSettings], show_progress: bool) -> Result<()> {
    let parts = trainings
        .iter()
        .map(|&t| part(t, (0..t.runs).collect(), RunStore::open))
        .collect::<Result<Vec<_>>>()?;
    pool_into(&parts, "", show_progress)
}

/// Shard `shard`'s runs of several trainings (each with the place of its first run in
/// its study; 0 alone) on one pool of threads, each training's into its store
/// `<out>.shards/K-of-N`, which a re-run resumes; nothing else is written.
pub fn train_shards(
    trainings: &[(&TrainSettings, usize)],
    shard: Shard,
    show_progress: bool,
) -> Result<()> {
    let parts = trainings
        .iter()
        .map(|&(t, offset)| {
            part(t, shard.runs(offset, t.runs), |target, deciding| {
                RunStore::open_shard(target, shard, deciding)
            })
        })
        .collect::<Result<Vec<_>>>()?;
    pool_into(&parts, &format!("shard {shard}: "), show_progress)?;
    for p in &parts {
        p.store.complete(&p.runs)?;
    }
    Ok(())
}

/// [`run`], taking finished runs from `store` and keeping each new one there.
pub fn run_stored(
    settings: &TrainSettings,
    show_progress: bool,
    store: Option<&RunStore>,
) -> Result<TrainResult> {
    settings.validate()?;
    let learner = super::learner(settings)?;
    let obj = learner.objective.as_ref();
    let all: Vec<usize> = (0..settings.runs).collect();
    let mut runs = compute_runs(settings, &learner, show_progress, store, &all)?;
    // Balance: each run's learned policy (CMA-ES runs choose theirs with what they
    // learned, inside the run).
    let assessed = registry::assesses_learned_policies(settings.task).then(|| {
        runs.iter_mut()
            .map(|r| match r.assessment.clone() {
                Some(a) => a,
                None => choose_learned_policy(r, |theta| {
                    obj.assess(theta, ASSESS_ROLLOUTS, settings.seed, &[])
                }),
            })
            .collect()
    });
    Ok(TrainResult {
        settings: settings.clone(),
        runs,
        optimum: obj.optimum(),
        names: obj.space().names.clone(),
        space: obj.space().clone(),
        assessed,
    })
}

/// Table 1 of the paper at this noise level.
fn paper_table1(noise: f64) -> Option<[(&'static str, &'static str); 5]> {
    if noise == 0.0 {
        Some(super::paper::TABLE1_NO_NOISE)
    } else if noise == 20.0 {
        Some(super::paper::TABLE1_NOISE)
    } else {
        None
    }
}

/// The first episode (1-based) at which a best-so-far curve is within `fraction` of its
/// final value: how fast a run learned what it learned.
pub fn episodes_to_within(best_so_far: &[f64], fraction: f64) -> usize {
    let last = *best_so_far.last().unwrap_or(&0.0);
    best_so_far
        .iter()
        .position(|&c| c <= last * (1.0 + fraction))
        .map_or(best_so_far.len(), |p| p + 1)
}

/// The best-so-far cost of every run at every episode.
pub fn best_so_far(costs: &[f64]) -> Vec<f64> {
    let mut best = f64::INFINITY;
    costs
        .iter()
        .map(|&c| {
            best = best.min(c);
            best
        })
        .collect()
}

/// One run in a training's summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// The run's index.
    pub run: usize,
    /// Balance: its learned policy over [`ASSESS_ROLLOUTS`] fresh roll-outs.
    pub assessed: Option<Assessment>,
    /// The best cost it evaluated.
    pub best_cost: f64,
    /// Episodes until the best cost came within 1 % of the optimum, where one is known.
    pub episodes_to_1pct: Option<usize>,
    /// Its policy file.
    pub params_file: String,
    /// Its learned policy, by parameter name.
    pub params: BTreeMap<String, f64>,
    /// Its best evaluated point, by parameter name.
    pub best_evaluated_params: BTreeMap<String, f64>,
}

/// The learned policies of a training judged over fresh roll-outs (balance).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LearnedPolicies {
    /// Roll-outs per policy.
    pub rollouts_each: usize,
    /// Mean over runs of each policy's mean cost.
    pub cost_mean_over_runs: f64,
    /// Its standard deviation over runs.
    pub cost_std_over_runs: f64,
    /// Median over runs.
    pub cost_median_over_runs: f64,
    /// Runs whose policy fell at least once.
    pub runs_with_a_fall: usize,
    /// Runs whose policy fell in more than half the roll-outs.
    pub runs_falling_in_most_rollouts: usize,
    /// The best run's policy's mean cost.
    pub best_run_cost_mean: f64,
}

/// What `train` hands on (`summary.json`): the outcome of every run, the learning speed,
/// the paper's figure beside it, and how it was made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    /// The task.
    pub task: TaskKind,
    /// The primitive.
    pub method: MethodKind,
    /// Mean over runs of the final best cost so far.
    pub final_cost_mean: f64,
    /// Its standard deviation over runs.
    pub final_cost_std: f64,
    /// The task's optimal expected cost, where known.
    pub optimum: Option<f64>,
    /// Median over the runs that got there of the episodes to within 1 % of the optimum.
    pub episodes_to_1pct_median: Option<f64>,
    /// Median over runs of the episodes to within 5 % of the run's final best cost.
    pub episodes_to_5pct_of_final_median: Option<f64>,
    /// Runs that came within 1 % of the optimum.
    pub runs_within_1pct: usize,
    /// Balance: the learned policies over fresh roll-outs.
    pub learned_policies: Option<LearnedPolicies>,
    /// The best run (by its assessment where there is one, else by its best cost).
    pub best_run: usize,
    /// The best run's policy file.
    pub best_policy_file: String,
    /// Every run.
    pub runs: Vec<RunSummary>,
    /// What the paper reports for this training, if it reports anything.
    pub paper: Option<super::paper::Reported>,
    /// The settings used.
    pub settings: TrainSettings,
    /// Roll-outs averaged per evaluation.
    pub rollouts_per_eval: usize,
    /// How it was made.
    pub provenance: Provenance,
}

impl TrainSummary {
    /// Each run's learned-policy cost over fresh roll-outs (balance), in run order.
    pub fn assessed_costs(&self) -> Vec<f64> {
        self.runs
            .iter()
            .filter_map(|r| r.assessed.as_ref().map(|a| a.cost_mean))
            .collect()
    }
}

/// The summary of a training: computed, not written.
pub fn summarise(result: &TrainResult) -> TrainSummary {
    let s = &result.settings;
    let named = |theta: &[f64]| -> BTreeMap<String, f64> {
        result
            .names
            .iter()
            .cloned()
            .zip(theta.iter().copied())
            .collect()
    };
    let runs: Vec<RunSummary> = result
        .runs
        .iter()
        .enumerate()
        .map(|(r, run)| RunSummary {
            run: r,
            assessed: result.assessed.as_ref().map(|a| a[r].clone()),
            best_cost: run.best_cost,
            episodes_to_1pct: run.episodes_to_1pct,
            params_file: format!("policies/run_{r:02}.json"),
            params: named(&run.final_mean),
            best_evaluated_params: named(&run.best_theta),
        })
        .collect();
    let best_run = best_run(result);
    let bests: Vec<Vec<f64>> = result.runs.iter().map(|r| best_so_far(&r.costs)).collect();
    let finals: Vec<f64> = bests.iter().map(|b| b[s.episodes - 1]).collect();
    let (final_cost_mean, final_cost_std) = mean_std(&finals);
    let e1: Vec<f64> = result
        .runs
        .iter()
        .filter_map(|r| r.episodes_to_1pct.map(|e| e as f64))
        .collect();
    let e5: Vec<f64> = bests
        .iter()
        .map(|b| episodes_to_within(b, 0.05) as f64)
        .collect();
    let learned_policies = result.assessed.as_ref().map(|a| {
        let m: Vec<f64> = a.iter().map(|x| x.cost_mean).collect();
        let (mm, msd) = mean_std(&m);
        LearnedPolicies {
            rollouts_each: ASSESS_ROLLOUTS,
            cost_mean_over_runs: mm,
            cost_std_over_runs: msd,
            cost_median_over_runs: median(&m).unwrap_or(f64::NAN),
            runs_with_a_fall: a.iter().filter(|x| x.falls > 0).count(),
            runs_falling_in_most_rollouts: a.iter().filter(|x| 2 * x.falls > x.rollouts).count(),
            best_run_cost_mean: a[best_run].cost_mean,
        }
    });
    TrainSummary {
        task: s.task,
        method: s.method,
        final_cost_mean,
        final_cost_std,
        optimum: result.optimum,
        episodes_to_1pct_median: median(&e1),
        episodes_to_5pct_of_final_median: median(&e5),
        runs_within_1pct: e1.len(),
        learned_policies,
        best_run,
        best_policy_file: "best_policy.json".into(),
        runs,
        paper: registry::paper_key(s).and_then(|k| super::paper::reported(&k)),
        settings: s.clone(),
        rollouts_per_eval: s.rollouts(),
        provenance: Provenance::new("train", s.seed),
    }
}

/// The best run: by its assessment where there is one, else by its best cost.
fn best_run(result: &TrainResult) -> usize {
    let score = |r: usize| match &result.assessed {
        Some(a) => a[r].cost_mean,
        None => result.runs[r].best_cost,
    };
    (0..result.runs.len())
        .min_by(|&a, &b| score(a).total_cmp(&score(b)))
        .expect("at least one run")
}

/// Writes every output of a training into `dir`: learning curves, policies, Table 1 (the
/// via-point PMP), the learning-curve picture and `summary.json`; returns the summary.
pub fn write(result: &TrainResult, dir: &OutDir) -> Result<TrainSummary> {
    let summary = summarise(result);
    let s = &result.settings;
    let prov = &summary.provenance;
    let episodes = s.episodes;

    // Learning curves.
    dir.write_csv(
        "learning_curve.csv",
        &["run", "episode", "cost"],
        result.runs.iter().enumerate().flat_map(|(r, run)| {
            run.costs
                .iter()
                .enumerate()
                .map(move |(e, c)| [r.to_string(), (e + 1).to_string(), num(*c)])
        }),
    )?;
    let bests: Vec<Vec<f64>> = result.runs.iter().map(|r| best_so_far(&r.costs)).collect();
    let per_episode: Vec<(f64, f64, f64, f64, f64)> = (0..episodes)
        .map(|e| {
            let col: Vec<f64> = bests.iter().map(|b| b[e]).collect();
            let (m, sd) = mean_std(&col);
            let lo = col.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = col.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let median = crate::output::median(&col).unwrap_or(f64::NAN);
            (m, sd, lo, hi, median)
        })
        .collect();
    dir.write_csv(
        "learning_curve_summary.csv",
        &["episode", "best_mean", "best_std", "best_min", "best_max"],
        per_episode
            .iter()
            .enumerate()
            .map(|(e, (m, sd, lo, hi, _))| {
                [(e + 1).to_string(), num(*m), num(*sd), num(*lo), num(*hi)]
            }),
    )?;

    // Policies.
    for (r, run) in result.runs.iter().enumerate() {
        let mut p = prov.clone();
        p.command = format!("train run {r}");
        dir.write_json(
            &summary.runs[r].params_file,
            &PolicyFile::new(
                s.task,
                s.method,
                &result.space,
                &run.final_mean,
                s.kappa,
                Some(run.best_cost),
                p,
            ),
        )?;
    }
    // What the runs learned besides their policies (PMP-M: each run's model, its data).
    for (r, run) in result.runs.iter().enumerate() {
        for t in &run.learned {
            let header: Vec<&str> = t.header.iter().map(String::as_str).collect();
            dir.write_csv(
                &format!("models/run_{r:02}_{}", t.name),
                &header,
                t.rows.iter().map(|row| row.iter().map(|v| num(*v))),
            )?;
        }
    }
    let best = &result.runs[summary.best_run];
    dir.write_json(
        "best_policy.json",
        &PolicyFile::new(
            s.task,
            s.method,
            &result.space,
            &best.final_mean,
            s.kappa,
            Some(best.best_cost),
            prov.clone(),
        ),
    )?;

    // Table 1: the learned first via-point over runs (PMPs only).
    let handset = ViaPointPmp::handset_optimal().theta;
    let paper = paper_table1(s.noise());
    if s.method == MethodKind::Pmp && s.task == TaskKind::ViaPoint {
        dir.write_csv(
            "table1.csv",
            &[
                "parameter",
                "mean",
                "std",
                "handset_optimal",
                "paper_mean",
                "paper_std",
            ],
            (0..5).map(|i| {
                let col: Vec<f64> = result.runs.iter().map(|r| r.final_mean[i]).collect();
                let (m, sd) = mean_std(&col);
                let (pm, ps) = paper.map_or(("", ""), |p| p[i]);
                [
                    result.names[i].clone(),
                    num(m),
                    num(sd),
                    num(handset[i]),
                    pm.to_string(),
                    ps.to_string(),
                ]
            }),
        )?;
    }

    // The learning-curve picture.
    let x: Vec<f64> = (1..=episodes).map(|e| e as f64).collect();
    let mut bands = vec![plot::Band {
        label: format!(
            "{}{}, {} runs (mean ± std of best so far)",
            s.label().to_uppercase(),
            if s.model_learning.is_some() {
                " on its learned model (PMP-M)"
            } else {
                ""
            },
            result.runs.len()
        ),
        x: x.clone(),
        y: per_episode.iter().map(|p| p.0).collect(),
        spread: Some(per_episode.iter().map(|p| p.1).collect()),
        reference: false,
    }];
    // The median beside the mean: on the balancing task one run that never balances
    // (a fall costs up to 5e6) moves the mean by orders of magnitude.
    if result.runs.len() > 2 {
        bands.push(plot::Band {
            label: "median of best so far".into(),
            x: x.clone(),
            y: per_episode.iter().map(|p| p.4).collect(),
            spread: None,
            reference: false,
        });
    }
    if let Some(opt) = result.optimum {
        bands.push(plot::Band::optimum(
            opt,
            s.noise() > 0.0,
            1.0,
            episodes as f64,
        ));
    }
    dir.write_png("learning_curve.png", |p| {
        plot::lines(
            p,
            &plot::Axes::learning(format!(
                "{} {}: learning curve (σ = {}, {} roll-outs per evaluation)",
                s.task,
                s.method,
                s.noise(),
                s.rollouts()
            )),
            &bands,
            &[],
            &[],
        )
    })?;
    dir.write_json("summary.json", &summary)?;
    Ok(summary)
}
