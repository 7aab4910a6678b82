//! The via-point task's reference figures (`shared/spec/via-point.md`).

use pmp::planner::AicoSettings;
use pmp::primitives::ViaPointPmp;
use pmp::rng;
use pmp::tasks::{Task, ViaPointTask};

fn noise_free() -> ViaPointTask {
    ViaPointTask {
        noise: 0.0,
        ..ViaPointTask::default()
    }
}

#[test]
fn exact_optimum_is_the_papers() {
    let (_, c0) = pmp::experiments::optimal::optimum(&noise_free()).unwrap();
    assert!((c0 - 639.6).abs() < 0.05, "noise-free optimum {c0}");
    // With noise the spec's 1164 +- 571 is a mean over 1000 roll-outs (standard error
    // about 18); the exact expectation computed here must lie within two of them, and no
    // other controller (the hand-set PMP among them) may beat it.
    let task = ViaPointTask::default();
    let (_, c20) = pmp::experiments::optimal::optimum(&task).unwrap();
    assert!(
        (c20 - 1164.0).abs() < 2.0 * 571.0 / 1000f64.sqrt(),
        "sigma = 20 optimum {c20}"
    );
    let hs = ViaPointPmp::handset_optimal()
        .plan(&task, 0.0, &AicoSettings::default())
        .unwrap();
    assert!(c20 <= task.expected_cost(&hs.controller));
}

#[test]
fn handset_policy_costs_640_9_without_noise() {
    let task = noise_free();
    let plan = ViaPointPmp::handset_optimal()
        .plan(&task, 0.0, &AicoSettings::default())
        .unwrap();
    let c = task
        .rollout(&plan.controller, &mut rng::stream(0, &[]))
        .cost
        .total();
    assert!((c - 640.9).abs() < 0.5, "cost {c}");
    assert!((task.expected_cost(&plan.controller) - c).abs() < 1e-6);
}

#[test]
fn handset_policy_with_noise_matches_the_paper_over_1000_rollouts() {
    let task = ViaPointTask::default();
    let plan = ViaPointPmp::handset_optimal()
        .plan(&task, 0.0, &AicoSettings::default())
        .unwrap();
    let costs: Vec<f64> = (0..1000)
        .map(|i| {
            task.rollout(&plan.controller, &mut rng::stream(1, &[i]))
                .cost
                .total()
        })
        .collect();
    let mean = costs.iter().sum::<f64>() / 1000.0;
    assert!((1120.0..=1210.0).contains(&mean), "mean {mean}");
    // The sample mean agrees with the exact expectation within 4 standard errors.
    let sd = (costs.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / 999.0).sqrt();
    let exact = task.expected_cost(&plan.controller);
    assert!(
        (mean - exact).abs() < 4.0 * sd / 1000f64.sqrt(),
        "mean {mean}, exact {exact}"
    );
}
