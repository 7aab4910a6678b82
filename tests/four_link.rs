//! The 4-link robot's physics (`shared/spec/balance.md`).

use nalgebra::{SVector, Vector4};
use pmp::dynamics::{
    ContinuousDynamics, Dynamics, FourLink, Rk4, Sine, StepJacobian, numerical_linearisation,
};

/// Table A6: joint velocities x 100 / F after the push, for each arm start angle.
const TABLE_A6: [(f64, [f64; 4]); 7] = [
    (1.0, [-2.39, 7.56, -8.54, 1.42]),
    (0.5, [-3.61, 6.12, -7.90, 1.32]),
    (0.2, [-4.15, 5.29, -7.52, 1.25]),
    (0.0, [-4.27, 5.09, -7.43, 1.24]),
    (-0.2, [-4.15, 5.29, -7.52, 1.25]),
    (-0.4, [-3.82, 5.80, -7.75, 1.29]),
    (-0.6, [-3.43, 6.38, -8.00, 1.34]),
];

#[test]
fn the_push_gives_table_a6() {
    for robot in robots() {
        the_push_gives_table_a6_on(robot);
    }
}

fn the_push_gives_table_a6_on(robot: FourLink) {
    let f = 25.0;
    let mut worst: f64 = 0.0;
    for (arm, row) in TABLE_A6 {
        let qd = robot.impulse_response(&[arm, 0.0, 0.0, 0.0], 2, 0.332, f);
        let tol = if arm == -0.6 { 0.1 } else { 0.05 };
        for j in 0..4 {
            let got = qd[j] * 100.0 / f;
            worst = worst.max((got - row[j]).abs());
            assert!(
                (got - row[j]).abs() <= tol,
                "arm {arm}, joint {j}: {got:.3} vs {}",
                row[j]
            );
        }
    }
    eprintln!("largest deviation from Table A6: {worst:.3}");
}

/// The robot with each of its sines: the laws below hold for both.
fn robots() -> [FourLink; 2] {
    [Sine::Libm, Sine::Portable].map(|sine| FourLink {
        sine,
        ..FourLink::default()
    })
}

#[test]
fn upright_is_an_equilibrium() {
    for robot in robots() {
        let xdot = robot.xdot(&SVector::<f64, 8>::zeros(), &Vector4::zeros());
        assert!(xdot.amax() < 1e-12, "{:?}: {xdot}", robot.sine);
    }
}

#[test]
fn energy_is_kept_without_torques() {
    for robot in robots() {
        energy_is_kept_by(robot);
    }
}

fn energy_is_kept_by(robot: FourLink) {
    // The simulator's integrator: RK4 with 4 sub-steps of 2.5 ms (2 sub-steps drift 0.5 %).
    let model = Rk4 {
        plant: robot.clone(),
        dt: 0.01,
        substeps: 4,
        jacobian: StepJacobian::Exact,
    };
    let mut x = SVector::<f64, 8>::from([0.4, -0.3, 0.2, 0.05, 1.0, -0.5, 0.3, 0.2]);
    let e0 = robot.energy(&x);
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        x = model.step(&x, &Vector4::zeros());
        worst = worst.max((robot.energy(&x) - e0).abs());
    }
    eprintln!("largest energy change over 2 s: {worst:.2e} J (of {e0:.1} J)");
    assert!(worst < 1e-3 * e0.abs());
}

#[test]
fn jacobians_match_numerical_differences() {
    for robot in robots() {
        jacobians_match_for(robot);
    }
}

fn jacobians_match_for(robot: FourLink) {
    let x = SVector::<f64, 8>::from([0.6, -0.4, 0.3, 0.1, 0.8, -1.2, 0.5, -0.3]);
    let u = Vector4::new(20.0, -50.0, 30.0, 10.0);
    // Continuous dynamics, through an Euler step of unit length.
    let (fx, fu) = robot.jacobians(&x, &u);
    let h = 1e-6;
    for j in 0..8 {
        let (mut xp, mut xm) = (x, x);
        xp[j] += h;
        xm[j] -= h;
        let col = (robot.xdot(&xp, &u) - robot.xdot(&xm, &u)) / (2.0 * h);
        let rel = (fx.column(j) - col).amax() / fx.amax();
        assert!(rel < 1e-6, "dF/dx column {j}: {rel:e}");
    }
    for j in 0..4 {
        let (mut up, mut um) = (u, u);
        up[j] += h;
        um[j] -= h;
        let col = (robot.xdot(&x, &up) - robot.xdot(&x, &um)) / (2.0 * h);
        let rel = (fu.column(j) - col).amax() / fu.amax();
        assert!(rel < 1e-6, "dF/du column {j}: {rel:e}");
    }
    // The integrator's discrete Jacobians.
    let model = Rk4 {
        plant: robot,
        dt: 0.01,
        substeps: 2,
        jacobian: StepJacobian::Exact,
    };
    let an = model.linearise(&x, &u);
    let nu = numerical_linearisation(&model, &x, &u, 1e-6);
    let ra = (an.a_mat - nu.a_mat).amax() / an.a_mat.amax();
    let rb = (an.b_mat - nu.b_mat).amax() / an.b_mat.amax();
    eprintln!("discrete Jacobians: relative {ra:.1e} (A), {rb:.1e} (B)");
    assert!(ra < 1e-6 && rb < 1e-6);
}

/// A mixed model takes its next state from one model and its Jacobians from the other:
/// planned with, it is exactly the model of `f` with the other's linearisation.
#[test]
fn a_mixed_model_steps_with_one_model_and_linearises_with_the_other() {
    // The simulator, and the planner's model with frozen step Jacobians.
    let fine = pmp::tasks::BalanceTask::default().plant();
    let coarse = Rk4 {
        substeps: 1,
        jacobian: StepJacobian::Frozen,
        ..fine.clone()
    };
    let mixed = pmp::dynamics::Mixed {
        step: &fine,
        jacobians: &coarse,
    };
    let x = SVector::<f64, 8>::from([0.3, -0.2, 0.1, 0.05, 1.0, -2.0, 0.5, 0.2]);
    let u = SVector::<f64, 4>::from([20.0, -40.0, 10.0, 5.0]);
    let (lin, f, j) = (
        mixed.linearise(&x, &u),
        fine.linearise(&x, &u),
        coarse.linearise(&x, &u),
    );
    assert_eq!(mixed.step(&x, &u), fine.step(&x, &u));
    assert_eq!(lin.next, fine.step(&x, &u));
    assert!((lin.next - f.next).amax() < 1e-12);
    assert_eq!((lin.a_mat, lin.b_mat), (j.a_mat, j.b_mat));
    assert_ne!(lin.a_mat, f.a_mat);
    assert_eq!(mixed.dt(), 0.01);
}
