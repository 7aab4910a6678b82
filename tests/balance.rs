//! The balancing task and the torque-limited planner on the 4-link robot.

use pmp::dynamics::{FourLink, Sine};
use pmp::planner::AicoSettings;
use pmp::primitives::BalancePmp;
use pmp::primitives::balance_pmp::TorqueLimits;
use pmp::rng;
use pmp::tasks::{BalanceTask, Task};
use std::process::Command;

fn settings() -> AicoSettings {
    pmp::primitives::BalancePmpPrimitive::planner_settings()
}

/// Problem b of the planner's benchmark: the hand-set upright PMP with κ = 0.1 after the
/// push F = 25. Its optimum is 2.0805 (pmp with exact Jacobians and soft limits to a
/// relative expected decrease of 1e-9; Crocoddyl's FDDP reaches 2.082 on the same model).
const OPTIMUM_B: f64 = 2.0805;

#[test]
fn the_plan_reaches_the_optimum_inside_the_hard_torque_limits_and_the_model_follows_it() {
    let task = BalanceTask::default();
    let pmp = BalancePmp::upright_example(&task);
    let tight = AicoSettings {
        stop: 1e-6,
        ..settings()
    };
    let plan = pmp.plan(&task, 0.1, TorqueLimits::Hard, &tight).unwrap();
    assert!(plan.converged, "not converged after {} sweeps", plan.sweeps);
    assert!(plan.expected_decrease <= 1e-6);
    assert!(
        (plan.cost - OPTIMUM_B).abs() <= 1e-3 * OPTIMUM_B,
        "cost {} against the optimum {OPTIMUM_B}",
        plan.cost
    );
    // Hard limits: no planned torque beyond its limit, not even by rounding.
    for u in &plan.controls {
        for j in 0..4 {
            assert!(u[j].abs() <= task.torque_limits[j], "torque {j}: {}", u[j]);
        }
    }
    // The controller's noise-free, clipped roll-out on the planning model is the plan.
    let model = task.planning_model();
    let mut x = task.start_state();
    let mut worst: f64 = 0.0;
    for k in 0..task.horizon - 1 {
        worst = worst.max((x - plan.mean[k]).amax());
        let u = task.clip(&plan.controller.control(k, &x));
        x = pmp::dynamics::Dynamics::step(&model, &x, &u);
    }
    assert!(worst < 1e-9, "roll-out leaves the plan by {worst}");
    // The soft penalty alone lets the same plan ride past the limits less exactly, and
    // reaches the same optimum.
    let soft = pmp
        .plan(&task, 0.1, TorqueLimits::Soft(10.0), &tight)
        .unwrap();
    assert!((soft.cost - plan.cost).abs() <= 1e-3 * plan.cost);
}

/// The portable sine changes the last bits of every number, not the physics: plan b
/// converges in as many sweeps to the same optimum, within the hard limits, and the two
/// robots' noise-free roll-outs of that plan stay within 1e-9 of each other.
#[test]
fn the_portable_sine_plans_the_same_optimum() {
    let libm = BalanceTask::default();
    let portable = BalanceTask {
        robot: FourLink {
            sine: Sine::Portable,
            ..FourLink::default()
        },
        ..BalanceTask::default()
    };
    let pmp = BalancePmp::upright_example(&libm);
    let a = pmp
        .plan(&libm, 0.1, TorqueLimits::Hard, &settings())
        .unwrap();
    let b = pmp
        .plan(&portable, 0.1, TorqueLimits::Hard, &settings())
        .unwrap();
    assert!(a.converged && b.converged);
    assert_eq!(a.sweeps, b.sweeps);
    assert!(
        (a.cost - b.cost).abs() <= 1e-9 * a.cost,
        "{} against {}",
        b.cost,
        a.cost
    );
    assert!(portable.torque_ratio(&b.controls) <= 1.0);
    let noise_free =
        |task: &BalanceTask| task.rollout(&a.controller, &mut rng::stream(3, &[])).states;
    let quiet = |t: &BalanceTask| BalanceTask {
        noise: 0.0,
        ..t.clone()
    };
    let (xa, xb) = (noise_free(&quiet(&libm)), noise_free(&quiet(&portable)));
    assert_eq!(xa.len(), xb.len());
    let apart = xa
        .iter()
        .zip(&xb)
        .map(|(p, q)| (p - q).amax())
        .fold(0.0, f64::max);
    assert!(apart > 0.0 && apart < 1e-9, "the roll-outs {apart} apart");
}

/// Every number a plan hands out, bit for bit (NaN compared by its bits too).
fn plan_bits<const NX: usize, const NU: usize>(p: &pmp::planner::Plan<NX, NU>) -> Vec<u64> {
    let c = &p.controller;
    let numbers = (c.gains.iter().map(|m| m.as_slice()))
        .chain(c.offsets.iter().map(|o| o.as_slice()))
        .chain(p.mean.iter().map(|x| x.as_slice()))
        .chain(p.controls.iter().map(|u| u.as_slice()))
        .chain(p.covariance.iter().map(|s| s.as_slice()))
        .flatten()
        .chain([&p.cost, &p.expected_decrease]);
    let mut v: Vec<u64> = numbers.map(|x| x.to_bits()).collect();
    v.extend([p.sweeps as u64, u64::from(p.converged)]);
    v
}

#[test]
fn a_plan_does_not_depend_on_what_its_thread_planned_before() {
    // Solvers on a thread reuse the working memory of those dropped before them: a plan
    // on a fresh thread and the same plan after others (other costs, horizons, modes)
    // must be the same to the bit, or results would depend on the order of the work.
    let task = BalanceTask::default();
    let pmp = BalancePmp::upright_example(&task);
    let via_task = pmp::tasks::ViaPointTask::default();
    let via = pmp::primitives::ViaPointPmp::handset_optimal();
    let s = settings();
    let (init, controls) = pmp::primitives::held_start(&task);
    // The first 120 states of the horizon alone (as a re-plan's shorter horizon).
    let short = || {
        pmp::primitives::balance_pmp::plan_constrained(
            &task,
            pmp.cost(&task, 0.1),
            TorqueLimits::Hard,
            &s,
            &init[..120],
            &controls[..119],
            false,
        )
        .unwrap()
    };
    let all = || {
        [
            plan_bits(&pmp.plan(&task, 0.1, TorqueLimits::Hard, &s).unwrap()),
            plan_bits(&via.plan(&via_task, 0.0, &AicoSettings::default()).unwrap()),
            plan_bits(&short()),
        ]
    };
    let fresh = std::thread::scope(|sc| sc.spawn(all).join().unwrap());
    let after = std::thread::scope(|sc| {
        sc.spawn(|| {
            // Other plans first, of both kinds and two horizons, left in the pool.
            let mut other = pmp.clone();
            other.theta[0] += 0.2;
            other
                .plan(&task, 1.0, TorqueLimits::Soft(10.0), &s)
                .unwrap();
            short();
            via.plan(&via_task, 0.5, &AicoSettings::default()).unwrap();
            all()
        })
        .join()
        .unwrap()
    });
    for (what, (a, b)) in ["the robot's plan", "the via-point plan", "the short plan"]
        .iter()
        .zip(fresh.iter().zip(&after))
    {
        assert!(a == b, "{what} changed");
    }
}

#[test]
fn the_hard_stage_on_the_soft_stages_solver_is_a_new_solvers_plan() {
    // A torque-limited plan runs its soft stage and then its hard stage on one solver,
    // which keeps the model's linearisation where the soft stage ended (`Aico::resolve`):
    // the plan must be, to the bit, what a new solver gives from the soft stage's plan.
    use pmp::planner::aico::Aico;
    use pmp::primitives::BalancePmpPrimitive;
    use pmp::primitives::balance_pmp::{constrained, plan_constrained};
    let task = BalanceTask::default();
    let gentle = BalanceTask {
        force: 5.0,
        ..BalanceTask::default()
    };
    let s = settings();
    let upright = BalancePmp::upright_example(&task);
    let mut moved = upright.clone();
    moved.theta[0] += 0.2;
    moved.theta[3] -= 0.1;
    let cases = [
        ("plan b", &task, &upright, 0.1),
        ("another", &task, &moved, 1.0),
        ("a gentle push", &gentle, &upright, 0.1),
    ];
    let mut clamped_counts: Vec<usize> = vec![];
    for (what, task, pmp, kappa) in cases {
        let model = task.planning_model();
        let (init, controls) = pmp::primitives::held_start(task);
        let l = nalgebra::SVector::<f64, 4>::from(task.torque_limits);
        let staged = plan_constrained(
            task,
            pmp.cost(task, kappa),
            TorqueLimits::Hard,
            &s,
            &init,
            &controls,
            false,
        )
        .unwrap();
        let soft_settings = AicoSettings {
            stop: 1e-4,
            covariance: false,
            ..s.clone()
        };
        let soft_cost = constrained(
            task,
            pmp.cost(task, kappa),
            TorqueLimits::Soft(BalancePmpPrimitive::STIFFNESS),
        );
        let soft = Aico::new(init.len(), soft_settings)
            .unwrap()
            .solve(&model, &soft_cost, &init, &controls)
            .unwrap();
        let hard_cost = constrained(task, pmp.cost(task, kappa), TorqueLimits::Hard);
        let mut apart = Aico::new(init.len(), s.clone())
            .unwrap()
            .with_control_bounds(-l, l)
            .unwrap()
            .solve(&model, &hard_cost, &soft.mean, &soft.controls)
            .unwrap();
        apart.sweeps += soft.sweeps;
        let clamped = soft
            .controls
            .iter()
            .filter(|u| (0..4).any(|j| u[j].abs() > l[j]))
            .count();
        clamped_counts.push(clamped);
        assert!(
            plan_bits(&staged) == plan_bits(&apart),
            "{what}: the staged plan differs ({clamped} soft steps beyond the limits)"
        );
    }
    // Both ways into the hard stage: with soft torques beyond the limits (clamped, those
    // steps linearised again) and with none (the whole linearisation kept).
    assert!(
        clamped_counts[0] > 0 && clamped_counts[2] == 0,
        "{clamped_counts:?}"
    );
}

#[test]
fn linearisations_kept_within_a_tolerance_reach_the_same_optimum() {
    // `reuse_linearisation`: a step whose point moved by at most 1e-9 (relative) keeps
    // its linearisation's Jacobians. Plan b then takes the same sweeps to the same cost
    // (to 1e-12), its controller the same to 1e-6, inside the hard limits; the plan is
    // not the exact one's (linearisations were kept); tolerances outside [0, 1] refused.
    let task = BalanceTask::default();
    let pmp = BalancePmp::upright_example(&task);
    let exact = pmp
        .plan(&task, 0.1, TorqueLimits::Hard, &settings())
        .unwrap();
    let with = |tol: f64| AicoSettings {
        reuse_linearisation: tol,
        ..settings()
    };
    let plan = pmp
        .plan(&task, 0.1, TorqueLimits::Hard, &with(1e-9))
        .unwrap();
    assert!(
        plan.converged && plan.sweeps == exact.sweeps,
        "{}",
        plan.sweeps
    );
    assert!(
        (plan.cost / exact.cost - 1.0).abs() < 1e-12,
        "{}",
        plan.cost
    );
    assert!(task.torque_ratio(&plan.controls) <= 1.0 + 1e-12);
    assert!(plan.controls != exact.controls);
    let largest =
        |m: &[nalgebra::SMatrix<f64, 4, 8>]| m.iter().map(|g| g.amax()).fold(0.0, f64::max);
    let gap: Vec<_> = (0..plan.controller.gains.len())
        .map(|k| plan.controller.gains[k] - exact.controller.gains[k])
        .collect();
    assert!(largest(&gap) < 1e-6 * largest(&exact.controller.gains));
    for bad in [-1e-9, 2.0, f64::NAN] {
        assert!(
            pmp.plan(&task, 0.1, TorqueLimits::Hard, &with(bad))
                .is_err()
        );
    }
}

#[test]
fn a_warm_start_from_a_nearby_plan_reaches_the_cold_plan() {
    let task = BalanceTask::default();
    let pmp = BalancePmp::upright_example(&task);
    let mut near = pmp.clone();
    // Move the via-point's time and the first phase's precisions a little.
    near.theta[0] += 0.05;
    for v in near.theta[9..17].iter_mut() {
        *v += 0.1;
    }
    let s = settings();
    let from = near.plan(&task, 0.1, TorqueLimits::Hard, &s).unwrap();
    let cold = pmp.plan(&task, 0.1, TorqueLimits::Hard, &s).unwrap();
    let warm = pmp::primitives::balance_pmp::plan_constrained(
        &task,
        pmp.cost(&task, 0.1),
        TorqueLimits::Hard,
        &s,
        &from.mean,
        &from.controls,
        true,
    )
    .unwrap();
    assert!(warm.converged);
    assert!(
        (warm.cost - cold.cost).abs() <= 1e-3 * cold.cost,
        "warm {} cold {}",
        warm.cost,
        cold.cost
    );
}

#[test]
fn a_fall_ends_the_roll_out_and_costs_the_falling_term() {
    let task = BalanceTask {
        noise: 0.0,
        ..BalanceTask::default()
    };
    let r = task.rollout(
        &|_: usize, _: &pmp::tasks::balance::State| nalgebra::Vector4::zeros(),
        &mut rng::stream(0, &[]),
    );
    assert!(r.fallen && r.t_s < task.horizon);
    let last = r.states.last().unwrap();
    assert!(!task.fallen(last));
    let expected = 20.0 * ((r.t_s as f64) - task.horizon as f64).powi(2);
    assert_eq!(r.cost.values[0], expected);
}

fn pmp_bin(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pmp"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn simulate_with_zero_torques_gives_table_a6_and_refuses_bad_files() {
    let dir = std::env::temp_dir().join(format!("pmp-sim-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = dir.join("zero");
    let o = pmp_bin(&[
        "simulate",
        "--task",
        "balance",
        "--arm-start",
        "0",
        "--force",
        "25",
        "--controls",
        "zero",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let v: Vec<f64> = s["initial_velocities_x100_over_F"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    for (got, want) in v.iter().zip([-4.27, 5.09, -7.43, 1.24]) {
        assert!((got - want).abs() < 0.05, "{got} vs {want}");
    }
    assert_eq!(s["fallen"], serde_json::Value::Bool(true));
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(traj.starts_with("t,arm,hip,knee,ankle,arm_vel,hip_vel,knee_vel,ankle_vel"));

    std::fs::create_dir_all(&dir).unwrap();
    let short = dir.join("short.csv");
    std::fs::write(
        &short,
        "arm_torque,hip_torque,knee_torque,ankle_torque\n1,2,3,4\n",
    )
    .unwrap();
    let bad_out = dir.join("bad");
    for (args, needle) in [
        (
            vec!["simulate", "--controls", short.to_str().unwrap()],
            "rows",
        ),
        (vec!["simulate", "--arm-start", "4"], "arm start"),
    ] {
        let mut a = args.clone();
        a.extend(["--out", bad_out.to_str().unwrap()]);
        let o = pmp_bin(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(needle) && err.trim_end().lines().count() == 1,
            "{err}"
        );
        assert!(!bad_out.exists());
    }
}

#[test]
fn balance_train_evaluate_generalize_end_to_end() {
    let dir = std::env::temp_dir().join(format!("pmp-bal-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let train = dir.join("train");
    let o = pmp_bin(&[
        "train",
        "--task",
        "balance",
        "--runs",
        "2",
        "--episodes",
        "20",
        "--threads",
        "2",
        "--out",
        train.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let policy = train.join("best_policy.json");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(train.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(s["runs"].as_array().unwrap().len(), 2);

    let eval = dir.join("eval");
    let o = pmp_bin(&[
        "evaluate",
        "--task",
        "balance",
        "--policy",
        policy.to_str().unwrap(),
        "--rollouts",
        "3",
        "--out",
        eval.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["rollouts"].as_u64(), Some(3));
    assert!(s["cost_mean"].as_f64().unwrap() > 0.0);
    for f in [
        "rollouts.csv",
        "costs.csv",
        "joint_angles.png",
        "variance.png",
        "torques.png",
        "snapshots.png",
        "movement.gif",
    ] {
        assert!(eval.join(f).exists(), "{f} missing");
    }

    let generalized = dir.join("gen");
    let o = pmp_bin(&[
        "generalize",
        "--arm-target",
        "2.0",
        "0.5",
        "--policy",
        policy.to_str().unwrap(),
        "--rollouts",
        "4",
        "--out",
        generalized.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let settings = s["settings"].as_array().unwrap();
    assert_eq!(settings.len(), 2);
    assert_eq!(settings[0]["setting"], "arm_target");
    assert_eq!(settings[0]["value"].as_f64(), Some(2.0));
    assert!(settings[0]["fallen"].is_boolean() && settings[0]["cost"].as_f64().is_some());
    let rate = settings[0]["fall_rate"].as_f64().unwrap();
    assert!((rate * 4.0).fract() == 0.0 && (0.0..=1.0).contains(&rate));
    assert!(settings[0]["noise_free"]["fallen"].is_boolean());

    // A config file names its task: no --task needed (the baseline configs).
    let linear = dir.join("linear");
    let o = pmp_bin(&[
        "evaluate",
        "--config",
        "experiments/balance_baseline_linear.toml",
        "--rollouts",
        "2",
        "--out",
        linear.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (s["method"].as_str(), s["fallen"].as_u64()),
        (Some("baseline"), Some(2))
    );

    // Bad input: a via-point policy, an arm target no posture reaches.
    let via = dir.join("via.json");
    let f = pmp::experiments::policy::PolicyFile::handset_via_point_pmp();
    std::fs::write(&via, serde_json::to_string(&f).unwrap()).unwrap();
    let bad = dir.join("bad");
    for (args, needle) in [
        (
            vec![
                "evaluate",
                "--task",
                "balance",
                "--policy",
                via.to_str().unwrap(),
            ],
            "via-point",
        ),
        (
            vec![
                "generalize",
                "--arm-target",
                "4",
                "--policy",
                policy.to_str().unwrap(),
            ],
            "arm target",
        ),
        (
            vec![
                "evaluate",
                "--task",
                "balance",
                "--ankle-range",
                "0",
                "--policy",
                policy.to_str().unwrap(),
            ],
            "valid range",
        ),
    ] {
        let mut a = args.clone();
        a.extend(["--out", bad.to_str().unwrap()]);
        let o = pmp_bin(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(needle) && err.trim_end().lines().count() == 1,
            "{err}"
        );
        assert!(!bad.exists());
    }
}

/// The paper's first claim about the task (section 4.2; `shared/spec/balance.md`): a linear
/// balance controller about the upright posture fails. It fails because of the torque
/// limits: the same controller keeps the robot up when the limits are lifted.
#[test]
fn a_linear_balance_controller_needs_the_torques_the_limits_forbid() {
    use pmp::experiments::balance::Baseline;
    let falls = |task: &BalanceTask| {
        let plan = Baseline::Linear.plan(task).unwrap();
        (0..5u64)
            .filter(|&i| {
                task.rollout(&plan.controller, &mut rng::stream(7, &[i]))
                    .fallen
            })
            .count()
    };
    let unlimited = BalanceTask {
        torque_limits: [1e6; 4],
        ..BalanceTask::default()
    };
    assert_eq!(falls(&unlimited), 0);
    assert_eq!(falls(&BalanceTask::default()), 5);
}

/// The second: AICO planning directly on the extrinsic cost (eq. 6 without the falling
/// term), torque limits known, fails. Measured: without noise its plan keeps balance
/// (cost 3.6, below the learned PMP's); with the task's noise σ = 10 N m most roll-outs
/// fall (71 of 100), because the plan rides the torque limits and has nothing left to
/// correct with. The learned intrinsic cost is what makes the movement robust.
#[test]
fn aico_on_the_extrinsic_cost_falls_under_the_task_noise() {
    use pmp::experiments::balance::Baseline;
    let task = BalanceTask::default();
    let plan = Baseline::Extrinsic.plan(&task).unwrap();
    let falls = (0..20u64)
        .filter(|&i| {
            task.rollout(&plan.controller, &mut rng::stream(3, &[i]))
                .fallen
        })
        .count();
    assert!(falls > 10, "only {falls} of 20 roll-outs fell");
}

/// A new arm start is not an equilibrium: the planner's first guess holds the posture
/// with the gravity torques. With the joint ranges known to it as well (eq. 2's `c_p`),
/// the hand-set example keeps balance (noise-free) from arm starts across Figure 11's
/// range; without them it plans through a fall at 0.5.
#[test]
fn the_planner_keeps_balance_from_new_arm_starts() {
    for a in [0.5, -0.6] {
        let task = BalanceTask {
            arm_start: a,
            noise: 0.0,
            joint_limit_stiffness: pmp::primitives::balance_pmp::JOINT_LIMIT_STIFFNESS,
            ..BalanceTask::default()
        };
        let plan = BalancePmp::upright_example(&task)
            .plan(&task, 0.0, TorqueLimits::Hard, &settings())
            .unwrap();
        let r = task.rollout(&plan.controller, &mut rng::stream(0, &[]));
        assert!(!r.fallen, "arm start {a}: fell at t_s = {}", r.t_s);
    }
}

#[test]
fn pmp_plan_solves_problem_b_from_its_config() {
    // With the default planner and with `pmp plan`'s options (coarse to fine, kept
    // linearisations, short first, the closed-form Jacobians): each plan converges to the
    // optimum inside the limits, and its summary says which planner made it.
    for (extra, coarse, keep, short, jacobians) in [
        (&[][..], 1, 0.0, 0, "duals"),
        (
            &["--coarse", "2", "--keep-linearisations", "1e-6"][..],
            2,
            1e-6,
            0,
            "duals",
        ),
        (&["--short-first", "1.2"][..], 1, 0.0, 121, "duals"),
        (
            &["--jacobians", "closed-form"][..],
            1,
            0.0,
            0,
            "closed-form",
        ),
    ] {
        let out = std::env::temp_dir().join(format!(
            "pmp-plan-b-{}-{coarse}-{short}-{jacobians}",
            std::process::id()
        ));
        let mut args = vec![
            "plan",
            "--task",
            "balance",
            "--policy",
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/experiments/planner_b_upright.json"
            ),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = pmp_bin(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        let cost = s["intrinsic_cost"].as_f64().unwrap();
        assert!(
            (cost - OPTIMUM_B).abs() <= 1e-3 * OPTIMUM_B,
            "{extra:?}: cost {cost}"
        );
        assert_eq!(s["converged"], true);
        assert!(s["largest_planned_torque_over_limit"].as_f64().unwrap() <= 1.0);
        assert_eq!(s["noise_free_rollout"]["fallen"], false);
        assert_eq!(s["planner"]["coarse"], coarse);
        assert_eq!(s["planner"]["keep_linearisations"], keep);
        assert_eq!(s["planner"]["short_first_states"], short);
        assert_eq!(s["planner"]["jacobians"], jacobians);
        let _ = std::fs::remove_dir_all(&out);
    }
}

#[test]
fn a_running_state_cost_that_wants_more_torque_than_the_limits_give_is_planned_inside_them() {
    // Problem a2 of the planner benchmark: the extrinsic cost with κ = 1 on every step.
    // Its unconstrained plan needs torques far beyond the limits (the linear controller of
    // the same cost falls); with hard limits the plan converges by the stopping rule and
    // no torque leaves its box; the soft penalty's plan rides up to 5.5 % past them.
    let task = BalanceTask::default();
    let (init, controls) = pmp::primitives::held_start(&task);
    let uncapped = AicoSettings {
        max_sweeps: 1000,
        stop: 1e-6,
        covariance: false,
        ..settings()
    };
    let cost = pmp::primitives::balance_pmp::extrinsic_stage_cost(&task, 1.0);
    let plan = |limits| {
        pmp::primitives::balance_pmp::plan_constrained(
            &task,
            cost.clone(),
            limits,
            &uncapped,
            &init,
            &controls,
            false,
        )
        .unwrap()
    };
    let ratio = |p: &pmp::planner::Plan<8, 4>| task.torque_ratio(&p.controls);
    let hard = plan(TorqueLimits::Hard);
    assert!(hard.converged, "{} sweeps", hard.sweeps);
    assert!(ratio(&hard) <= 1.0);
    let soft = plan(TorqueLimits::Soft(10.0));
    assert!(soft.converged);
    assert!(
        ratio(&soft) > 1.01,
        "the soft plan keeps the limits: {}",
        ratio(&soft)
    );
    // Keeping the limits exactly costs more than bending them.
    assert!(hard.cost > soft.cost);
}

#[test]
fn coarse_to_fine_plans_reach_the_fine_plans_cost_inside_the_limits() {
    // Plan b and problem a2 with a first plan on a grid twice as coarse: b keeps the
    // coarse path (its hard stage converges) and lands within 0.01 % of the optimum; a2's
    // coarse path stalls, so it falls back to the fine plan and loses nothing.
    let task = BalanceTask::default();
    let fine = AicoSettings {
        covariance: false,
        ..settings()
    };
    let coarse = AicoSettings {
        coarse: 2,
        ..fine.clone()
    };
    let b = BalancePmp::upright_example(&task);
    let plan_b = |s: &AicoSettings| b.plan(&task, 0.1, TorqueLimits::Hard, s).unwrap();
    let (pf, pc) = (plan_b(&fine), plan_b(&coarse));
    assert!(pc.converged && task.torque_ratio(&pc.controls) <= 1.0);
    assert!((pc.cost / OPTIMUM_B - 1.0).abs() < 1e-4, "{}", pc.cost);
    assert_ne!(pc.sweeps, pf.sweeps, "the coarse path was not taken");
    let (init, controls) = pmp::primitives::held_start(&task);
    let a2 = |s: &AicoSettings| {
        pmp::primitives::balance_pmp::plan_constrained(
            &task,
            pmp::primitives::balance_pmp::extrinsic_stage_cost(&task, 1.0),
            TorqueLimits::Hard,
            &AicoSettings {
                max_sweeps: 1000,
                stop: 1e-6,
                ..s.clone()
            },
            &init,
            &controls,
            false,
        )
        .unwrap()
    };
    let (af, ac) = (a2(&fine), a2(&coarse));
    assert!(ac.converged && ac.cost <= af.cost && task.torque_ratio(&ac.controls) <= 1.0);
}

/// A cost that tells its lower bound or hides it (then the line search rolls every trial
/// out to the end).
#[derive(Clone)]
struct Bounded<C>(C, bool);

impl<C: pmp::planner::StageCost<8, 4>> pmp::planner::StageCost<8, 4> for Bounded<C> {
    fn cost(
        &self,
        k: usize,
        x: &pmp::tasks::balance::State,
        u: Option<&nalgebra::Vector4<f64>>,
    ) -> f64 {
        self.0.cost(k, x, u)
    }

    fn quadratise(
        &self,
        k: usize,
        x: &pmp::tasks::balance::State,
        u: Option<&nalgebra::Vector4<f64>>,
    ) -> pmp::planner::StageQuad<8, 4> {
        self.0.quadratise(k, x, u)
    }

    fn lower_bound(&self) -> f64 {
        if self.1 {
            self.0.lower_bound()
        } else {
            f64::NEG_INFINITY
        }
    }
}

#[test]
fn a_line_search_that_stops_hopeless_trials_accepts_the_same_steps() {
    // Problem a2 from the held start (many rejected trials) and plan b: stopping a trial
    // roll-out once its cost so far cannot be beaten changes no bit of the plan.
    use pmp::planner::StageCost;
    let task = BalanceTask::default();
    let (init, controls) = pmp::primitives::held_start(&task);
    let capped = AicoSettings {
        max_sweeps: 40,
        covariance: false,
        ..settings()
    };
    let a2 = pmp::primitives::balance_pmp::extrinsic_stage_cost(&task, 1.0);
    let b = BalancePmp::upright_example(&task).cost(&task, 0.1);
    assert_eq!(StageCost::<8, 4>::lower_bound(&a2), 0.0);
    assert_eq!(StageCost::<8, 4>::lower_bound(&b), 0.0);
    for cost in [a2, b] {
        let plan = |tell| {
            pmp::primitives::balance_pmp::plan_constrained(
                &task,
                Bounded(cost.clone(), tell),
                TorqueLimits::Hard,
                &capped,
                &init,
                &controls,
                false,
            )
            .unwrap()
        };
        let (fast, full) = (plan(true), plan(false));
        assert_eq!(fast.sweeps, full.sweeps);
        assert_eq!(fast.cost.to_bits(), full.cost.to_bits());
        assert_eq!(fast.controls, full.controls);
        assert_eq!(fast.controller, full.controller);
    }
}

/// Roll-outs run side by side on the simulator's lanes (`Task::rollouts`, as learning
/// runs them) are the roll-outs one at a time, bit for bit: a lane whose roll-out falls
/// takes the next one, so lanes run roll-outs of different lengths at once. Checked with
/// noise strong enough that some fall at different times and some do not, and with a
/// second push.
#[test]
fn roll_outs_side_by_side_are_the_roll_outs_one_at_a_time() {
    for sine in [Sine::Libm, Sine::Portable] {
        roll_outs_side_by_side_with(sine);
    }
}

fn roll_outs_side_by_side_with(sine: Sine) {
    let base = BalanceTask {
        robot: FourLink {
            sine,
            ..FourLink::default()
        },
        ..BalanceTask::default()
    };
    let plan = BalancePmp::upright_example(&base)
        .plan(&base, 0.1, TorqueLimits::Hard, &settings())
        .unwrap();
    let bits = |r: &pmp::tasks::Rollout<8, 4>| {
        let mut v: Vec<u64> = r
            .states
            .iter()
            .flat_map(|x| x.iter().map(|a| a.to_bits()))
            .collect();
        for u in r.controls.iter().chain(&r.commands) {
            v.extend(u.iter().map(|a| a.to_bits()));
        }
        v.extend(r.cost.values.iter().map(|a| a.to_bits()));
        v.extend([r.t_s as u64, r.fallen as u64]);
        v
    };
    for (noise, second_push) in [(40.0, None), (10.0, Some([1.0, -30.0]))] {
        let task = BalanceTask {
            noise,
            second_push,
            ..base.clone()
        };
        let stream = |i: usize| rng::stream(5, &[i as u64]);
        let side = task.rollouts(&plan.controller, 11, &stream);
        assert_eq!(side.len(), 11);
        let falls: Vec<usize> = side.iter().filter(|r| r.fallen).map(|r| r.t_s).collect();
        for (i, r) in side.iter().enumerate() {
            let one = task.rollout(&plan.controller, &mut stream(i));
            assert_eq!(
                bits(r),
                bits(&one),
                "roll-out {i} at noise {noise}, {sine:?}"
            );
        }
        if second_push.is_none() {
            assert!(falls.len() >= 2 && falls.len() < 11, "falls at {falls:?}");
            assert!(falls.iter().any(|&t| t != falls[0]), "falls at {falls:?}");
        }
    }
}
