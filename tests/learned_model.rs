//! PMP-M's learned model (paper section 3.3): LWR of the robot's accelerations against
//! the simulator, and the learning loop that grows it.

use pmp::dynamics::lwr::{LwrSettings, SearchKind};
use pmp::experiments::model::{accuracy, model_from, robot_data};
use pmp::primitives::balance_pmp::TorqueSignal;
use pmp::tasks::BalanceTask;

/// With measured torques the one-step predictions converge as the buffer grows and the
/// torques' effect (`∂q̈/∂u = M⁻¹`) is learned to within 2 %; with commanded torques it
/// is not identifiable (the commands are a function of the state along the controller's
/// trajectories), and its error stays of the order of the Jacobian itself.
#[test]
fn predictions_converge_with_data_and_need_measured_torques() {
    let task = BalanceTask::default();
    let train = robot_data(&task, 30, 7, 0);
    let test = robot_data(&task, 5, 7, 1);
    let lwr = LwrSettings {
        neighbours: 64,
        search: SearchKind::KdTree,
        ..Default::default()
    };
    let small = accuracy(
        &model_from(&train, TorqueSignal::Measured, 1_000, &lwr, task.dt).unwrap(),
        &task,
        &test,
    );
    let large = accuracy(
        &model_from(&train, TorqueSignal::Measured, 14_000, &lwr, task.dt).unwrap(),
        &task,
        &test,
    );
    assert!(large.points > 10_000, "{}", large.points);
    assert!(
        large.accel_rel_rmse < 0.9 * small.accel_rel_rmse,
        "{small:?} {large:?}"
    );
    assert!(large.accel_rel_rmse < 0.2, "{large:?}");
    assert!(large.d_control_rel_err < 0.02, "{large:?}");
    let blind = accuracy(
        &model_from(&train, TorqueSignal::Commanded, 14_000, &lwr, task.dt).unwrap(),
        &task,
        &test,
    );
    assert!(blind.d_control_rel_err > 0.5, "{blind:?}");
}

/// The exhaustive search and the k-d tree pick the same neighbours on the robot's data, so
/// the two models are the same model.
#[test]
fn both_neighbour_searches_give_the_same_model_on_robot_data() {
    let task = BalanceTask::default();
    let train = robot_data(&task, 6, 3, 0);
    let test = robot_data(&task, 1, 3, 1);
    let rows: Vec<_> = [SearchKind::Exhaustive, SearchKind::KdTree]
        .into_iter()
        .map(|search| {
            let lwr = LwrSettings {
                search,
                neighbours: 64,
                ..Default::default()
            };
            accuracy(
                &model_from(&train, TorqueSignal::Measured, 100_000, &lwr, task.dt).unwrap(),
                &task,
                &test,
            )
        })
        .collect();
    assert_eq!(rows[0].accel_rel_rmse, rows[1].accel_rel_rmse);
    assert_eq!(rows[0].d_state_rel_err, rows[1].d_state_rel_err);
}

fn pmp_bin(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_pmp"))
        .args(args)
        .output()
        .expect("runs")
}

/// A PMP-M training: the same curves for one thread and two, each run's model saved with
/// one row per executed control step of its babbling and its episodes, and refused where
/// it does not apply.
#[test]
fn pmp_m_trains_reproducibly_and_saves_each_runs_model() {
    let dir = std::env::temp_dir().join(format!("pmp-m-test-{}", std::process::id()));
    let mut curves = vec![];
    for threads in ["1", "2"] {
        let out = dir.join(threads);
        let o = pmp_bin(&[
            "train",
            "--task",
            "balance",
            "--model",
            "lwr",
            "--runs",
            "2",
            "--episodes",
            "2",
            "--rollouts-per-eval",
            "2",
            "--threads",
            threads,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        curves.push(std::fs::read_to_string(out.join("learning_curve.csv")).unwrap());
        let model = std::fs::read_to_string(out.join("models/run_01_model.csv")).unwrap();
        let rows = model.lines().count() - 1;
        // 10 babbling roll-outs and 10 demonstrations (which keep balance: T - 1 steps
        // each), then 2 episodes of 2 roll-outs, each of at most T - 1 steps.
        assert!(rows > 10 * 499 + 10 && rows <= 24 * 499, "{rows}");
        assert!(model.starts_with("arm,hip,knee,ankle,arm_vel"));
    }
    assert_eq!(curves[0], curves[1]);
    let o = pmp_bin(&[
        "train",
        "--task",
        "via-point",
        "--model",
        "lwr",
        "--runs",
        "1",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--model lwr"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Demonstrations start the buffer with whole recoveries: the teacher's roll-outs keep
/// balance, so each adds T − 1 points before the first episode.
#[test]
fn demonstrations_start_the_buffer_with_whole_recoveries() {
    let dir = std::env::temp_dir().join(format!("pmp-m-demo-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("demo.toml");
    std::fs::write(
        &config,
        "task = \"balance\"\nmethod = \"pmp\"\nruns = 1\nepisodes = 1\nrollouts_per_eval = 1\n\
         [model_learning]\nbabbling_rollouts = 0\ndemonstrations = 3\n",
    )
    .unwrap();
    let out = dir.join("out");
    let o = pmp_bin(&[
        "train",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let model = std::fs::read_to_string(out.join("models/run_00_model.csv")).unwrap();
    let rows = model.lines().count() - 1;
    // Three demonstrations of 499 steps, then one episode of one roll-out (which may fall).
    assert!(rows > 3 * 499 && rows <= 4 * 499, "{rows}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// PMP-M's trust region (README, "PMP-M"): on a model of ten demonstrations and ten
/// falling babbling roll-outs, the teacher's PMP planned from the best demonstration and
/// paying to keep its torques keeps balance on the true robot in every noisy roll-out, at
/// the cost of the analytic model's plan (about 20); planned as the paper's loop plans,
/// from the held start without the term, it falls.
#[test]
fn a_plan_that_keeps_an_executed_rollouts_torques_balances_on_the_learned_model() {
    use pmp::experiments::rollouts::{CostSummary, rollouts};
    use pmp::planner::Imitating;
    use pmp::primitives::balance_pmp::{
        BalancePmpPrimitive, TorqueLimits, babbling_controller, plan_constrained_on,
    };
    use pmp::primitives::{BalancePmp, held_start};
    use pmp::tasks::Task;
    let task = BalanceTask::default();
    let teacher = BalancePmp::upright_example(&task);
    let prim = BalancePmpPrimitive::new(0.1);
    let demo_plan = prim.plan(&teacher.theta, &task).unwrap();
    let pd = babbling_controller(&task);
    let mut data: Vec<_> = (0..10)
        .map(|i| task.rollout(&pd, &mut pmp::rng::stream(3, &[0, i])))
        .collect();
    assert!(data.iter().all(|r| r.fallen), "the babbling falls");
    data.extend(
        (0..10).map(|i| task.rollout(&demo_plan.controller, &mut pmp::rng::stream(3, &[1, i]))),
    );
    let lwr = LwrSettings {
        neighbours: 64,
        ridge: 1e-6,
        ..Default::default()
    };
    let model = model_from(&data, TorqueSignal::Measured, 100_000, &lwr, task.dt).unwrap();
    let best = data
        .iter()
        .min_by(|a, b| a.cost.total().total_cmp(&b.cost.total()))
        .unwrap();
    assert!(!best.fallen);
    let settings = pmp::planner::AicoSettings {
        max_sweeps: 10,
        ..prim.aico.clone()
    };
    let cost = Imitating {
        inner: teacher.cost(&task, 0.1),
        reference: &best.commands,
        weight: 0.01,
    };
    let (states, commands) = (&best.states, &best.commands);
    let plan = plan_constrained_on(
        &model,
        &task,
        cost,
        TorqueLimits::Hard,
        &settings,
        states,
        commands,
        false,
    )
    .unwrap();
    let kept = CostSummary::of(&rollouts(&task, &plan.controller, 10, 5, &[]));
    assert_eq!(kept.fallen, 0, "{kept:?}");
    assert!(kept.cost_mean < 30.0, "{kept:?}");
    let (init, controls) = held_start(&task);
    let plain = plan_constrained_on(
        &model,
        &task,
        teacher.cost(&task, 0.1),
        TorqueLimits::Hard,
        &settings,
        &init,
        &controls,
        false,
    );
    if let Ok(plain) = plain {
        let fell = CostSummary::of(&rollouts(&task, &plain.controller, 10, 5, &[]));
        assert_eq!(fell.fallen, 10, "{fell:?}");
    }
}

/// A run with a trust region saves its reference beside its model: T rows that start at the
/// pushed start state (the best roll-out continued), the same for one thread and two, and
/// `--model FILE` plans with it; a truncated reference and an imitation weight without a
/// reference are refused with an error naming them.
#[test]
fn a_trust_region_run_saves_its_reference_and_bad_ones_are_refused() {
    let dir = std::env::temp_dir().join(format!("pmp-m-trust-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("trust.toml");
    let table = "[model_learning]\nbabbling_rollouts = 2\ndemonstrations = 1\nimitation = 0.01\n";
    std::fs::write(
        &config,
        format!(
            "task = \"balance\"\nmethod = \"pmp\"\nruns = 1\nepisodes = 1\nrollouts_per_eval = 1\n\
             {table}plan_from = \"best-rollout\"\n"
        ),
    )
    .unwrap();
    let mut references = vec![];
    for threads in ["1", "2"] {
        let out = dir.join(threads);
        let o = pmp_bin(&[
            "train",
            "--config",
            config.to_str().unwrap(),
            "--threads",
            threads,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        references.push(std::fs::read_to_string(out.join("models/run_00_reference.csv")).unwrap());
    }
    assert_eq!(references[0], references[1]);
    // Its history: the babbling and demonstration roll-outs first (episode 0), then each
    // roll-out cheaper than the one before it.
    let history = std::fs::read_to_string(dir.join("1/models/run_00_reference_history.csv"))
        .expect("a reference history");
    let rows: Vec<(f64, f64)> = history
        .lines()
        .skip(1)
        .map(|l| {
            let (e, c) = l.split_once(',').expect("episode,rollout_cost");
            (e.parse().unwrap(), c.parse().unwrap())
        })
        .collect();
    assert!(history.starts_with("episode,rollout_cost\n") && rows[0].0 == 0.0);
    assert!(rows.windows(2).all(|w| w[0].0 <= w[1].0 && w[1].1 < w[0].1));
    assert!(rows.iter().all(|&(e, _)| e <= 1.0));
    let lines: Vec<&str> = references[0].lines().collect();
    assert_eq!(lines.len(), 1 + 500);
    assert!(
        lines[0].starts_with("arm,hip,knee,ankle,arm_vel") && lines[0].ends_with("ankle_torque")
    );
    let task = BalanceTask::default();
    let first: Vec<f64> = lines[1].split(',').map(|v| v.parse().unwrap()).collect();
    for (j, v) in first.iter().take(8).enumerate() {
        assert!((v - task.start_state()[j]).abs() < 1e-12, "{j}: {v}");
    }
    let model = dir.join("1/models/run_00_model.csv");
    let trust = pmp::experiments::model::load_trust_region(&model, &task)
        .unwrap()
        .expect("a reference");
    assert_eq!((trust.states.len(), trust.controls.len()), (500, 499));
    assert_eq!(trust.weight, 0.01);
    let policy = dir.join("1/policies/run_00.json");
    let evaluate = |out: &str| {
        pmp_bin(&[
            "evaluate",
            "--task",
            "balance",
            "--policy",
            policy.to_str().unwrap(),
            "--model",
            model.to_str().unwrap(),
            "--rollouts",
            "1",
            "--out",
            dir.join(out).to_str().unwrap(),
        ])
    };
    let o = evaluate("eval");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let reference = dir.join("1/models/run_00_reference.csv");
    std::fs::write(&reference, lines[..100].join("\n")).unwrap();
    let o = evaluate("eval-truncated");
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("run_00_reference.csv") && err.contains("500 rows"),
        "{err}"
    );
    // An imitation weight, state tracking or a moving reference needs the reference
    // (plan_from = "best-rollout"), and their values must be in range.
    for (learning, needle) in [
        ("imitation = 0.01\nplan_from = \"held\"", "best-rollout"),
        (
            "imitation = 0.0\ntracking = [10.0, 1.0]\nplan_from = \"held\"",
            "best-rollout",
        ),
        (
            "imitation = 0.0\ntracking = [-1.0, 1.0]",
            "tracking must be two weights",
        ),
        (
            "imitation = 0.0\ntracking = [1.0, inf]",
            "tracking must be two weights",
        ),
        (
            "tracking = [0.0, 0.0]\nreference_window = 30\nplan_from = \"held\"",
            "reference_window needs plan_from",
        ),
        // The default trust region is on the states: the held start must turn it off.
        ("plan_from = \"held\"", "tracking = [0, 0] plans without it"),
        (
            "reference_window = 2000000",
            "reference_window must be at most",
        ),
    ] {
        std::fs::write(
            &config,
            format!(
                "task = \"balance\"\nmethod = \"pmp\"\nruns = 1\nepisodes = 1\n\
                 [model_learning]\n{learning}\n"
            ),
        )
        .unwrap();
        let o = pmp_bin(&[
            "train",
            "--config",
            config.to_str().unwrap(),
            "--out",
            dir.join("x").to_str().unwrap(),
        ]);
        assert!(!o.status.success(), "{learning}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle) && err.lines().count() == 1, "{err}");
        assert!(!dir.join("x").exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}
