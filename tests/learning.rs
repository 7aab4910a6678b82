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
