//! The planner's known constraints (paper eq. 2, `c_p`): the quadratic model each cost
//! hands the planner is checked against numerical differences of the cost itself.

use nalgebra::{SVector, Vector4};
use pmp::planner::StageCost;
use pmp::primitives::BalancePmp;
use pmp::tasks::BalanceTask;
use pmp::tasks::balance::State;

/// Checks at `(x, u)` that the gradient and Hessian of `cost` are those of the quadratic
/// model `x'R x - 2 r'x + u'H u - 2 h'u` (the costs are piecewise quadratic, so central
/// differences away from a kink are exact up to rounding).
fn check_model<C: StageCost<8, 4>>(cost: &C, k: usize, x: &State, u: &Vector4<f64>) {
    let q = cost.quadratise(k, x, Some(u));
    let eps = 1e-4;
    let f = |x: &State, u: &Vector4<f64>| cost.cost(k, x, Some(u));
    let grad_x = q.r_mat * x * 2.0 - q.r_vec * 2.0;
    let grad_u = q.h_mat * u * 2.0 - q.h_vec * 2.0;
    for i in 0..8 {
        let e = State::from_fn(|j, _| if i == j { eps } else { 0.0 });
        let g = (f(&(x + e), u) - f(&(x - e), u)) / (2.0 * eps);
        let scale = grad_x[i].abs().max(1.0);
        assert!(
            (g - grad_x[i]).abs() <= 1e-6 * scale,
            "d/dx{i}: numerical {g}, model {}",
            grad_x[i]
        );
        // A wider step for the second difference: exact on a quadratic, less rounding.
        let e2 = e * 10.0;
        let h = (f(&(x + e2), u) - 2.0 * f(x, u) + f(&(x - e2), u)) / (100.0 * eps * eps);
        let want = 2.0 * q.r_mat[(i, i)];
        assert!(
            (h - want).abs() <= 1e-4 * want.abs().max(1.0),
            "d²/dx{i}²: numerical {h}, model {want}"
        );
    }
    for i in 0..4 {
        let e = Vector4::from_fn(|j, _| if i == j { eps } else { 0.0 });
        let g = (f(x, &(u + e)) - f(x, &(u - e))) / (2.0 * eps);
        let scale = grad_u[i].abs().max(1.0);
        assert!(
            (g - grad_u[i]).abs() <= 1e-6 * scale,
            "d/du{i}: numerical {g}, model {}",
            grad_u[i]
        );
    }
}

#[test]
fn the_constrained_cost_hands_the_planner_its_own_derivatives() {
    let task = BalanceTask {
        joint_limit_stiffness: pmp::primitives::balance_pmp::JOINT_LIMIT_STIFFNESS,
        ..BalanceTask::default()
    };
    let pmp = BalancePmp::upright_example(&task);
    let cost = pmp::primitives::balance_pmp::constrained(
        &task,
        pmp.cost(&task, 0.0),
        pmp::primitives::balance_pmp::TorqueLimits::Soft(10.0),
    );
    // Inside every limit, on a via-point step and on an ordinary one.
    let inside = State::from([0.3, -0.4, 0.5, 0.1, 1.0, -2.0, 0.5, 0.2]);
    let u_in = Vector4::new(30.0, -100.0, 80.0, 20.0);
    let via = (pmp.theta[0] / task.dt).round() as usize;
    for k in [3, via, task.horizon - 2] {
        check_model(&cost, k, &inside, &u_in);
    }
    // Beyond the hip's and the ankle's ranges, and beyond two torque limits.
    let outside = State::from([0.3, 2.5, -0.5, -0.9, 1.0, -2.0, 0.5, 0.2]);
    let u_out = Vector4::new(300.0, -100.0, 80.0, -95.0);
    for k in [3, via, task.horizon - 2] {
        check_model(&cost, k, &outside, &u_out);
    }
    // Inside the bounds the constraints add nothing.
    let inner = pmp.cost(&task, 0.0);
    let (a, b) = (
        cost.cost(3, &inside, Some(&u_in)),
        inner.cost(3, &inside, Some(&u_in)),
    );
    assert_eq!(a, b);
    // Outside they add exactly k (x - bound)² and k (|u| - L)².
    let (lo, hi) = pmp::primitives::balance_pmp::planner_joint_limits(&task);
    let want = inner.cost(3, &outside, Some(&u_out))
        + pmp::primitives::balance_pmp::JOINT_LIMIT_STIFFNESS
            * ((2.5 - hi[1]).powi(2) + (-0.9 - lo[3]).powi(2))
        + 10.0 * ((300.0f64 - 250.0).powi(2) + (95.0f64 - 70.0).powi(2));
    let got = cost.cost(3, &outside, Some(&u_out));
    assert!((got - want).abs() <= 1e-9 * want, "{got} vs {want}");
}

#[test]
fn gravity_torques_hold_any_posture_still() {
    let task = BalanceTask::default();
    for q in [
        [0.0, 0.0, 0.0, 0.0],
        [1.0, 0.5, -0.3, 0.2],
        [-2.0, -1.0, 1.5, -0.5],
    ] {
        let tau = task.robot.gravity_torques(&q);
        let qdd = task.robot.accelerations(q, [0.0; 4], tau);
        let worst = qdd.iter().fold(0.0f64, |m, a| m.max(a.abs()));
        assert!(worst < 1e-9, "posture {q:?}: accelerations {qdd:?}");
        // Without them the same posture (but upright) falls.
        if q != [0.0; 4] {
            let free = task.robot.accelerations(q, [0.0; 4], [0.0; 4]);
            assert!(free.iter().any(|a| a.abs() > 1e-2));
        }
    }
    let upright = task.robot.gravity_torques(&[0.0; 4]);
    assert!(SVector::<f64, 4>::from(upright).amax() < 1e-12);
}
