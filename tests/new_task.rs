//! The engine reused for a task it was not written for (`examples/pendulum.rs`, through the
//! crate's public API only): the new plant's dual-number Jacobians are its derivatives, its
//! simulation keeps the energy, the planner keeps the new motor's limit, and CMA-ES learns
//! the new PMP from one scalar cost per episode.

#[allow(dead_code)]
#[path = "../examples/pendulum.rs"]
mod pendulum;

use nalgebra::{Vector1, Vector2};
use pendulum::{Pendulum, SwingPmp, SwingTask};
use pmp::dynamics::{Dynamics, numerical_linearisation};

#[test]
fn the_new_plants_dual_jacobians_are_its_step_derivatives() {
    let plant = SwingTask::default().plant();
    for (phi, phi_dot, u) in [(0.3, -1.2, 4.0), (2.5, 3.0, -9.0), (-1.0, 0.0, 0.0)] {
        let (x, u) = (Vector2::new(phi, phi_dot), Vector1::new(u));
        let exact = plant.linearise(&x, &u);
        let numeric = numerical_linearisation(&plant, &x, &u, 1e-6);
        assert!((exact.a_mat - numeric.a_mat).abs().max() < 1e-8);
        assert!((exact.b_mat - numeric.b_mat).abs().max() < 1e-8);
    }
}

#[test]
fn the_undamped_pendulum_keeps_its_energy() {
    let mut task = SwingTask::default();
    task.pendulum = Pendulum {
        damping: 0.0,
        ..task.pendulum
    };
    let plant = task.plant();
    let p = task.pendulum;
    let energy = |x: &Vector2<f64>| {
        0.5 * p.mass * (p.length * x[1]).powi(2) + p.mass * 9.81 * p.length * (1.0 - x[0].cos())
    };
    let mut x = Vector2::new(2.0, 0.0);
    let e0 = energy(&x);
    for _ in 0..1000 {
        x = plant.step(&x, &Vector1::zeros());
    }
    // 10 s of free swinging at the task's step: RK4's drift is about 3e-12.
    let drift = (energy(&x) - e0).abs() / e0;
    assert!(drift < 1e-9, "{drift}");
}

#[test]
fn the_hand_set_pmp_keeps_the_limit_and_passes_the_via_point() {
    let task = SwingTask::default();
    let plan = SwingPmp::plan(&SwingPmp::handset(&task), &task).unwrap();
    assert!(plan.converged);
    assert!(plan.controls.iter().all(|u| u[0].abs() <= task.limit));
    let via = plan.mean[task.via_index()][0];
    let last = plan.mean[task.horizon - 1];
    assert!((via - task.via_angle).abs() < 0.01, "{via}");
    assert!(
        (last[0] - task.target).abs() < 0.01 && last[1].abs() < 0.05,
        "{last}"
    );
}

#[test]
fn cma_es_learns_the_new_pmp_from_one_cost_per_episode() {
    let runs: Vec<_> = (1..=4)
        .map(|seed| pendulum::run(seed, 2000, 0).unwrap())
        .collect();
    for o in &runs {
        // From a PMP whose via-point is the start state, a hundredth of the cost; every
        // planned torque within the motor's limit.
        assert!(o.learned < o.initial / 100.0, "{} {}", o.learned, o.initial);
        assert!(o.torque_ratio <= 1.0, "{}", o.torque_ratio);
        assert!(o.via_error < 0.02, "{}", o.via_error);
    }
    // The hand-set PMP (the task's own via-point) is reached: some runs stop in a local
    // optimum (README, "A new task on the engine"), the best of four matches it to 1 %.
    let best = runs
        .iter()
        .map(|o| o.learned / o.handset)
        .fold(f64::INFINITY, f64::min);
    assert!(best < 1.01, "{best}");
}
