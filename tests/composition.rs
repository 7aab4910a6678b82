//! Beyond the paper: primitives combined by adding their intrinsic costs, and PMPs with N
//! phases (issue 12).

use pmp::planner::{CostSum, StageCost};
use pmp::primitives::BalancePmp;
use pmp::primitives::balance_pmp::{TorqueLimits, Weighted, plan_sum_on};
use pmp::tasks::{BalanceTask, Task};
use pmp::{rng, search::ParamSpace};

fn settings() -> pmp::planner::AicoSettings {
    pmp::primitives::BalancePmpPrimitive::planner_settings()
}

/// A summed cost is the weighted sum of its parts, in value and in its quadratic model.
#[test]
fn a_summed_cost_equals_the_sum_of_its_parts() {
    let task = BalanceTask::default();
    let a = BalancePmp::upright_example(&task).cost(&task, 0.1);
    let b = BalancePmp::arm_via_point(&task, 1.0, 0.7, 4.0).cost(&task, 0.0);
    let (wa, wb) = (1.0, 2.5);
    let sum = CostSum {
        terms: vec![(wa, a.clone()), (wb, b.clone())],
    };
    let mut r = rng::stream(3, &[0]);
    for k in [0, 57, 99, 100, 101, 250, 498, 499] {
        let x = pmp::tasks::balance::State::from_fn(|_, _| 2.0 * r.uniform() - 1.0);
        let u = pmp::tasks::balance::Torques::from_fn(|_, _| 100.0 * r.uniform() - 50.0);
        let uo = (k < task.horizon - 1).then_some(&u);
        let whole = sum.cost(k, &x, uo);
        let parts = wa * a.cost(k, &x, uo) + wb * b.cost(k, &x, uo);
        assert!(
            (whole - parts).abs() <= 1e-12 * parts.abs().max(1.0),
            "step {k}"
        );
        let (q, qa, qb) = (
            sum.quadratise(k, &x, uo),
            a.quadratise(k, &x, uo),
            b.quadratise(k, &x, uo),
        );
        assert!((q.r_mat - (wa * qa.r_mat + wb * qb.r_mat)).abs().max() < 1e-9);
        assert!((q.r_vec - (wa * qa.r_vec + wb * qb.r_vec)).abs().max() < 1e-9);
        assert!((q.h_mat - (wa * qa.h_mat + wb * qb.h_mat)).abs().max() < 1e-12);
        assert!((q.h_vec - (wa * qa.h_vec + wb * qb.h_vec)).abs().max() < 1e-12);
    }
}

/// Adding the arm primitive's cost moves the arm towards its target at its time without
/// a fall; a part of weight 0 changes nothing; averaging the two primitives' controllers
/// (a linear combination of movements) makes the robot fall.
#[test]
fn composing_costs_does_both_tasks_and_averaging_controllers_falls() {
    let task = BalanceTask {
        noise: 0.0,
        ..BalanceTask::default()
    };
    let model = task.planning_model();
    let push = BalancePmp::upright_example(&task);
    let (time, target) = (2.0, 1.0);
    let arm = BalancePmp::arm_via_point(&task, time, target, 4.0);
    let part = |pmp: &BalancePmp, weight: f64, kappa: f64| Weighted {
        weight,
        pmp: pmp.clone(),
        kappa,
    };
    let s = settings();
    let alone = push.plan(&task, 0.1, TorqueLimits::Hard, &s).unwrap();
    let zero = plan_sum_on(
        &model,
        &[part(&push, 1.0, 0.1), part(&arm, 0.0, 0.0)],
        &task,
        TorqueLimits::Hard,
        &s,
    )
    .unwrap();
    assert_eq!(zero.controller, alone.controller);
    let sum = plan_sum_on(
        &model,
        &[part(&push, 1.0, 0.1), part(&arm, 1.0, 0.0)],
        &task,
        TorqueLimits::Hard,
        &s,
    )
    .unwrap();
    let arm_alone = BalancePmp::arm_via_point(&task, time, target, 4.0)
        .plan(&task, 0.0, TorqueLimits::Hard, &s)
        .unwrap();
    let k = (time / task.dt).round() as usize;
    let run = |c: &dyn pmp::dynamics::Controller<8, 4>| task.rollout(c, &mut rng::stream(1, &[9]));
    let (ra, rs) = (run(&alone.controller), run(&sum.controller));
    assert!(!ra.fallen && !rs.fallen);
    let (ea, es) = (
        (ra.states[k][0] - target).abs(),
        (rs.states[k][0] - target).abs(),
    );
    assert!(es < 0.75 * ea, "arm error {es} composed against {ea} alone");
    let averaged = pmp::dynamics::LinearFeedback {
        gains: alone
            .controller
            .gains
            .iter()
            .zip(&arm_alone.controller.gains)
            .map(|(a, b)| 0.5 * (a + b))
            .collect(),
        offsets: alone
            .controller
            .offsets
            .iter()
            .zip(&arm_alone.controller.offsets)
            .map(|(a, b)| 0.5 * (a + b))
            .collect(),
    };
    assert!(
        run(&averaged).fallen,
        "the averaged controller kept balance"
    );
}

/// A PMP with N phases has 21 N - 9 parameters (N - 1 durations and via-points, N
/// precisions and control costs); N = 2 is the paper's 33 under their old names; the
/// via-points follow each other in time and the last phase ends at T.
#[test]
fn n_phases_have_21n_minus_9_parameters_in_time_order() {
    let task = BalanceTask::default();
    assert_eq!(BalancePmp::names_n(2), BalancePmp::names());
    assert_eq!(BalancePmp::DIM, 33);
    for n in 1..=5 {
        let space: ParamSpace = BalancePmp::space_n(&task, n);
        assert_eq!(space.dim(), 21 * n - 9);
        assert_eq!(BalancePmp::dim(n), 21 * n - 9);
        assert_eq!(BalancePmp::phases_of(space.names.iter()), n);
        // The longest durations still end before T.
        let mut theta = BalancePmp::initial_n(&task, n).theta;
        for i in 0..n - 1 {
            theta[9 * i] = space.upper[9 * i];
        }
        let pmp = BalancePmp { theta };
        assert_eq!(pmp.phases(), n);
        let cost = pmp.cost(&task, 0.0);
        assert_eq!(cost.phases.len(), n);
        let ends: Vec<f64> = cost.phases.iter().map(|p| p.end).collect();
        assert!(ends.windows(2).all(|w| w[0] < w[1]), "{ends:?}");
        assert_eq!(*ends.last().unwrap(), (task.horizon - 1) as f64);
        assert_eq!(cost.phases.last().unwrap().target, task.rest_state());
    }
}

/// Re-planning every T steps is plan-once, bit for bit; re-planning every 25 steps from
/// the measured state, without noise, keeps balance and costs no more than planning once
/// (the simulator's finer integration is the only disturbance); a second push mid-movement
/// is a real disturbance that re-planning answers from the measured state.
#[test]
fn replanning_every_t_steps_is_plan_once_and_replanning_keeps_balance() {
    use pmp::experiments::balance;
    let task = BalanceTask {
        noise: 0.0,
        ..BalanceTask::default()
    };
    let pmp = BalancePmp::upright_example(&task);
    let first = balance::plan(&pmp, 0.1, &task, None).unwrap();
    let run = |c: &dyn pmp::dynamics::Controller<8, 4>, t: &BalanceTask| {
        t.rollout(c, &mut rng::stream(1, &[4]))
    };
    let once = run(&first.controller, &task);
    let never = balance::replanning(&pmp, 0.1, &[], &task, task.horizon, first.clone());
    let r = run(&never, &task);
    assert_eq!(r.states, once.states);
    assert_eq!(r.commands, once.commands);
    assert_eq!(never.stats().replans, 0);

    let every = balance::replanning(&pmp, 0.1, &[], &task, 25, first.clone());
    let r = run(&every, &task);
    assert!(!r.fallen);
    // Re-planning on a model given to it (here the analytic one itself, as a learned
    // model would be given) plans on that model: the same roll-out bit for bit.
    let given = balance::replanning(&pmp, 0.1, &[], &task, 25, first.clone())
        .on_model(std::sync::Arc::new(task.planning_model()));
    let g = run(&given, &task);
    assert_eq!(
        (g.states, g.commands),
        (r.states.clone(), r.commands.clone())
    );
    assert!(every.stats().replans >= 19, "{:?}", every.stats());
    assert!(
        r.cost.total() <= once.cost.total() * 1.01,
        "re-planned {} against once {}",
        r.cost.total(),
        once.cost.total()
    );
    // A second push of 15 N s at 1.5 s: the roll-outs see it, the plans did not.
    let pushed = BalanceTask {
        second_push: Some([1.5, 15.0]),
        ..task.clone()
    };
    let once = run(&first.controller, &pushed);
    let k = (1.5 / task.dt).round() as usize;
    let jump = (once.states[k].fixed_rows::<4>(4) - first.mean[k].fixed_rows::<4>(4)).amax();
    assert!(
        jump > 0.05,
        "the second push moved the velocities by {jump}"
    );
    let every = balance::replanning(&pmp, 0.1, &[], &pushed, 10, first.clone());
    let r = run(&every, &pushed);
    assert!(
        !r.fallen,
        "re-planning fell after the second push at {}",
        r.t_s
    );
    assert!(every.stats().replans > 0);
}
