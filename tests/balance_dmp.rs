//! The DMP on the balancing robot (paper appendix A, Table A4): torque-limited inverse
//! dynamics and the DMP's generalisation to new arm starts and targets.

use nalgebra::Vector4;
use pmp::primitives::inverse_dynamics::{Method, acceleration_error, limited_torques};
use pmp::primitives::{BalanceDmp, Primitive};
use pmp::rng;
use pmp::tasks::BalanceTask;

/// On random robot states and desired accelerations, the box-constrained solve never
/// exceeds a limit, is never worse than clipping the unconstrained inverse dynamics, nor
/// than the paper's 25 gradient steps; and it is exact where no limit binds.
#[test]
fn limited_inverse_dynamics_respects_the_limits_and_beats_clipping() {
    let task = BalanceTask::default();
    let lim = Vector4::from(task.torque_limits);
    let mut r = rng::stream(11, &[]);
    let (mut worse_than_clip, mut strictly_better, mut binding) = (0, 0, 0);
    let (mut sum_exact, mut sum_clip, mut sum_grad) = (0.0, 0.0, 0.0);
    for _ in 0..2000 {
        let q = [
            r.normal(),
            0.8 * r.normal(),
            0.8 * r.normal(),
            0.3 * r.normal(),
        ];
        let qd = [
            3.0 * r.normal(),
            2.0 * r.normal(),
            2.0 * r.normal(),
            r.normal(),
        ];
        let a = Vector4::from_fn(|_, _| 200.0 * r.normal());
        let m = task.robot.mass(&q);
        let bias = Vector4::from(task.robot.bias_torques(&q, &qd));
        let m_inv = m.try_inverse().unwrap();
        let err = |u: &Vector4<f64>| acceleration_error(&m_inv, &bias, &a, u);
        let exact = limited_torques(&m, &bias, &a, &lim, Method::BoxLeastSquares);
        let clip = limited_torques(&m, &bias, &a, &lim, Method::Clip);
        let grad = limited_torques(&m, &bias, &a, &lim, Method::Gradient);
        for u in [&exact, &clip, &grad] {
            assert!((0..4).all(|j| u[j].abs() <= lim[j]), "{u} beyond {lim}");
        }
        let (e, c, g) = (err(&exact), err(&clip), err(&grad));
        if e > c * (1.0 + 1e-9) + 1e-9 || e > g * (1.0 + 1e-9) + 1e-9 {
            worse_than_clip += 1;
        }
        let unconstrained = m * a + bias;
        if (0..4).any(|j| unconstrained[j].abs() > lim[j]) {
            binding += 1;
            if e < 0.99 * c {
                strictly_better += 1;
            }
        } else {
            assert!(e < 1e-6, "no limit binds, yet the error is {e}");
        }
        sum_exact += e;
        sum_clip += c;
        sum_grad += g;
    }
    assert_eq!(worse_than_clip, 0);
    // The limits bind in most of these samples, and there the exact solve does better.
    assert!(binding > 1000, "{binding}");
    assert!(
        strictly_better > binding / 2,
        "{strictly_better} of {binding}"
    );
    println!(
        "mean acceleration error: exact {:.2}, 25 gradient steps {:.2}, clipping {:.2} rad/s² ({binding} of 2000 binding)",
        sum_exact / 2000.0,
        sum_grad / 2000.0,
        sum_clip / 2000.0
    );
}

/// The DMP's desired trajectory runs from the arm's start to its goal (Pastor's
/// formulation moves both): a new arm target moves the arm's end, a new arm start its
/// beginning, and the other joints' trajectories do not change with the arm's.
#[test]
fn the_dmp_generalises_by_moving_its_start_and_goal() {
    let task = BalanceTask::default();
    let dmp = BalanceDmp::new(&task);
    let mut theta = dmp.initial(&task);
    let mut r = rng::stream(4, &[]);
    for w in theta.iter_mut().take(40) {
        *w = 30.0 * r.normal();
    }
    let desired = |t: &BalanceTask| dmp.desired(t, &|_| &theta[..40]);
    let (base, _) = desired(&task);
    for target in [2.0, -0.6] {
        let t = BalanceTask {
            arm_target: target,
            ..task.clone()
        };
        let (y, _) = desired(&t);
        let end = y[task.horizon - 1][0];
        assert!(
            (end - target).abs() < 0.05,
            "arm ends at {end}, not {target}"
        );
        assert_eq!(y[0][0], 0.0);
        for k in 0..task.horizon {
            for j in 1..4 {
                assert_eq!(y[k][j], base[k][j]);
            }
        }
    }
    let t = BalanceTask {
        arm_start: 0.5,
        ..task.clone()
    };
    let (y, _) = desired(&t);
    assert_eq!(y[0][0], 0.5);
    assert!(y[task.horizon - 1][0].abs() < 0.05);
    // Without forcing, the tracked DMP holds upright: the controller's torques there are
    // the gravity torques (zero for the upright robot) and within the limits.
    let still = dmp.initial(&task);
    let c = dmp.controller(&still, &task).unwrap();
    let u = c.control(0, &nalgebra::SVector::<f64, 8>::zeros());
    assert!(u.norm() < 1e-9, "{u}");
}
