//! Learning the via-point PMP with CMA-ES reproduces the paper's section 4.1.2.

use pmp::experiments::train::{self, TrainSettings};
use pmp::output::median;
use pmp::planner::AicoSettings;
use pmp::primitives::ViaPointPmp;
use pmp::rng::{self, purpose};
use pmp::tasks::{Task, ViaPointTask};

#[test]
fn noise_free_learning_reaches_the_optimum() {
    let s = TrainSettings {
        noise: Some(0.0),
        runs: 15,
        episodes: 2000,
        ..TrainSettings::default()
    };
    let r = train::run(&s, false).unwrap();
    let opt = r.optimum.unwrap();
    let finals: Vec<f64> = r.runs.iter().map(|run| run.best_cost).collect();
    let within = finals.iter().filter(|&&c| c <= 1.003 * opt).count();
    eprintln!("finals {finals:?}; {within} of 15 within 0.3 % of {opt}");
    // The median run reaches the optimum; the others end in local optima a few % above
    // it (657.2 is one that recurs), never far off.
    assert!(median(&finals).unwrap() <= 1.003 * opt);
    assert!(within >= 10, "{within} of 15 runs within 0.3 %");
    assert!(finals.iter().all(|&c| c < 1.05 * opt && c >= opt - 1e-6));
}

/// Over the runs of `s`: how many end within 0.3 % of the optimum, and the median of the
/// episodes to within 1 % (a run that never gets there counts as never).
fn within_and_median(s: &TrainSettings) -> (usize, f64) {
    let r = train::run(s, false).unwrap();
    let opt = r.optimum.unwrap();
    let within = r.runs.iter().filter(|x| x.best_cost <= 1.003 * opt).count();
    let episodes: Vec<f64> = r
        .runs
        .iter()
        .map(|x| x.episodes_to_1pct.map_or(f64::INFINITY, |e| e as f64))
        .collect();
    (within, median(&episodes).unwrap())
}

#[test]
fn a_surrogate_with_restarts_brings_noise_free_runs_to_the_optimum_sooner() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("experiments/fig4a_pmp_no_noise_surrogate.toml");
    let lq = TrainSettings::from_config(&path, None).unwrap();
    assert!(lq.cma.surrogate && lq.seed == 1);
    let plain = TrainSettings {
        noise: Some(0.0),
        runs: 15,
        episodes: 2000,
        ..TrainSettings::default()
    };
    // The config's own figure (seed 1): every run within 0.3 %, at a median of at most
    // 447 episodes to within 1 % (issue 9's goal).
    let (within, m) = within_and_median(&lq);
    eprintln!("seed 1: {within} of 15 within 0.3 %, median {m} episodes to 1 %");
    assert_eq!(within, 15);
    assert!(m <= 447.0, "median {m}");
    // Over seeds 1-10 (a median of 15 runs varies by about 100 episodes from seed to
    // seed): nearly every run at the optimum, and the medians a tenth below plain CMA-ES's.
    let (mut all_within, mut lq_sum, mut plain_sum) = (0, 0.0, 0.0);
    let mut goal_met = Vec::new();
    for seed in 1..=10 {
        let (w, m) = within_and_median(&TrainSettings { seed, ..lq.clone() });
        let (_, p) = within_and_median(&TrainSettings {
            seed,
            ..plain.clone()
        });
        eprintln!("seed {seed}: {w} of 15 within 0.3 %, median {m} (plain {p})");
        if w == 15 && m <= 447.0 {
            goal_met.push(seed);
        }
        all_within += w;
        lq_sum += m;
        plain_sum += p;
    }
    // Issue 9's goal on two different seeds (measured: seeds 1, 4 and 10 of the ten).
    assert!(goal_met.len() >= 2, "goal met on seeds {goal_met:?}");
    assert!(all_within >= 140, "{all_within} of 150 within 0.3 %");
    assert!(
        lq_sum <= 0.9 * plain_sum,
        "mean medians {} against {}",
        lq_sum / 10.0,
        plain_sum / 10.0
    );
}

#[test]
fn noisy_learning_finds_table_1_and_a_near_optimal_policy() {
    let s = TrainSettings {
        noise: Some(20.0),
        runs: 15,
        episodes: 2000,
        ..TrainSettings::default()
    };
    let r = train::run(&s, false).unwrap();
    let d: Vec<f64> = r.runs.iter().map(|run| run.final_mean[0]).collect();
    let g: Vec<f64> = r.runs.iter().map(|run| run.final_mean[1]).collect();
    let (dm, gm) = (pmp::output::mean_std(&d).0, pmp::output::mean_std(&g).0);
    eprintln!("d1 {dm}, g1 {gm}");
    // Table 1 (sigma = 20): d 0.29 +- 0.01, g -0.23 +- 0.05.
    assert!((dm - 0.29).abs() <= 0.01, "d1 {dm}");
    assert!((gm + 0.23).abs() <= 0.05, "g1 {gm}");

    // The best run's policy over 1000 roll-outs, against the hand-set optimum on the same noise.
    let best = r
        .runs
        .iter()
        .min_by(|a, b| a.best_cost.total_cmp(&b.best_cost))
        .unwrap();
    let task = ViaPointTask::default();
    let mean_cost = |pmp: ViaPointPmp| {
        let plan = pmp.plan(&task, 0.0, &AicoSettings::default()).unwrap();
        (0..1000)
            .map(|i| {
                task.rollout(
                    &plan.controller,
                    &mut rng::stream(1, &[purpose::EVAL_NOISE, i]),
                )
                .cost
                .total()
            })
            .sum::<f64>()
            / 1000.0
    };
    let learned = mean_cost(ViaPointPmp::from_slice(&best.final_mean));
    let handset = mean_cost(ViaPointPmp::handset_optimal());
    eprintln!("learned {learned}, hand-set {handset}");
    assert!(learned <= 1.03 * handset);
}

/// A balancing run's learned policy chosen with `[selection]` checkpoints: learning is
/// unchanged (the same learning curve), the policy is no dearer on the run's selection
/// roll-outs than the best evaluated point (a candidate), and the figure reported is that
/// policy over the evaluation roll-outs, which are not the ones that chose it.
#[test]
fn a_selected_policy_is_chosen_on_its_own_rollouts_and_reported_on_fresh_ones() {
    use pmp::experiments::{MethodKind, TaskKind};
    let plain = TrainSettings {
        method: MethodKind::Dmp,
        runs: 1,
        episodes: 60,
        rollouts_per_eval: Some(2),
        threads: Some(1),
        ..TrainSettings::for_task(TaskKind::Balance)
    };
    let selecting = TrainSettings {
        selection: train::Selection {
            checkpoints: 3,
            rollouts: 20,
        },
        ..plain.clone()
    };
    let (a, b) = (
        train::run(&plain, false).unwrap(),
        train::run(&selecting, false).unwrap(),
    );
    assert_eq!(a.runs[0].costs, b.runs[0].costs);
    let learner = pmp::experiments::learner(&selecting).unwrap();
    let obj = learner.objective.as_ref();
    let run = &b.runs[0];
    let chosen = run.assessment.clone().unwrap();
    let reported = obj.assess(&run.final_mean, train::ASSESS_ROLLOUTS, 1, &[]);
    assert_eq!(reported.cost_mean, chosen.cost_mean);
    let path = [purpose::SELECTION, 0];
    let on = |theta: &[f64], path: &[u64]| obj.assess(theta, 20, 1, path).cost_mean;
    assert!(on(&run.final_mean, &path) <= on(&run.best_theta, &path));
    assert_ne!(on(&run.best_theta, &path), on(&run.best_theta, &[]));
}

/// The selection's checkpoints lie evenly in a run's second half, before its last
/// episode (whose mean is the final candidate anyway), and never repeat.
#[test]
fn selection_checkpoints_split_the_second_half() {
    let s = |checkpoints| train::Selection {
        checkpoints,
        rollouts: 1,
    };
    assert_eq!(
        s(10).checkpoint_episodes(2000),
        (0..10).map(|i| 1000 + 100 * i).collect::<Vec<_>>()
    );
    assert_eq!(s(0).checkpoint_episodes(2000), Vec::<usize>::new());
    assert_eq!(
        s(10).checkpoint_episodes(30),
        vec![15, 16, 18, 19, 21, 22, 24, 25, 27, 28]
    );
    assert_eq!(s(10).checkpoint_episodes(4), vec![2, 3]);
    assert_eq!(s(3).checkpoint_episodes(1), Vec::<usize>::new());
}
