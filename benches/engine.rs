//! Speed of the engine's hot paths (`make bench`): the median of repeated timings.
//!
//! - one via-point PMP episode: plan (AICO) plus one noisy roll-out;
//! - one CMA-ES generation's own overhead (ask + tell, no objective), n = 8 and n = 48;
//! - a whole lq-CMA-ES run (the surrogate's overhead) on an ellipsoid, n = 8 and 12.

use nalgebra::DVector;
use pmp::planner::AicoSettings;
use pmp::primitives::ViaPointPmp;
use pmp::primitives::balance_pmp::TorqueLimits;
use pmp::rng;
use pmp::search::{CmaEs, CmaSettings, Optimizer, Surrogate, SurrogateSettings};
use pmp::tasks::{Task, ViaPointTask};
use std::hint::black_box;
use std::time::Instant;

/// One of the planner's benchmark problems, solved with the given settings.
type Solve<'a> = dyn Fn(&pmp::planner::AicoSettings) -> Result<pmp::planner::Plan<8, 4>, pmp::planner::PlanError>
    + 'a;

/// Times `f` `reps` times after a warm-up, prints the median and returns it (s).
fn median_time(label: &str, reps: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..reps / 10 + 1 {
        f();
    }
    let mut ts: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    ts.sort_by(f64::total_cmp);
    let m = ts[reps / 2];
    let (v, unit) = if m < 1e-3 {
        (m * 1e6, "µs")
    } else {
        (m * 1e3, "ms")
    };
    println!("{label:<48} {v:>10.2} {unit}  (median of {reps})");
    m
}

/// The balancing robot's learning episodes on `task`, as learning runs them: 10 roll-outs
/// side by side (of plan b's controller), the PMP's episode (plan b + 10 roll-outs) and
/// the DMP's (10 roll-outs of the tracked trajectory, torque-limited inverse dynamics at
/// every step, no plan). Returns a roll-out's time (s).
fn balance_episodes(
    prefix: &str,
    task: &pmp::tasks::BalanceTask,
    pmp: &pmp::primitives::BalancePmp,
    settings: &AicoSettings,
) -> f64 {
    use pmp::primitives::{BalanceDmp, Primitive};
    let noise = |i: usize| rng::stream(2, &[i as u64]);
    let plan = pmp.plan(task, 0.1, TorqueLimits::Hard, settings).unwrap();
    let rollout = median_time(
        &format!(
            "{prefix}balance: 10 roll-outs side by side (Task::rollouts, as learning runs them)"
        ),
        50,
        || {
            black_box(task.rollouts(&plan.controller, 10, &noise).len());
        },
    ) / 10.0;
    println!("{prefix}  = {:.3} ms a roll-out", rollout * 1e3);
    median_time(
        &format!(
            "{prefix}balance learning episode (plan + 10 roll-outs, as experiments/balance_train.toml)"
        ),
        20,
        || {
            let p = pmp.plan(task, 0.1, TorqueLimits::Hard, settings).unwrap();
            black_box(task.rollouts(&p.controller, 10, &noise).len());
        },
    );
    let dmp = BalanceDmp::new(task);
    let theta = dmp.initial(task);
    median_time(
        &format!("{prefix}balance DMP learning episode (10 roll-outs)"),
        20,
        || {
            let c = dmp.controller(&theta, task).unwrap();
            black_box(task.rollouts(&*c, 10, &noise).len());
        },
    );
    rollout
}

fn main() {
    let task = ViaPointTask::default();
    let pmp = ViaPointPmp::handset_optimal();
    let settings = AicoSettings::default();
    let mut r = rng::stream(0, &[]);
    median_time("via-point PMP episode (plan + 1 roll-out)", 20_000, || {
        let plan = pmp.plan(&task, 0.0, &settings).unwrap();
        black_box(task.rollout(&plan.controller, &mut r).cost.total());
    });
    median_time("via-point AICO plan (T = 50)", 20_000, || {
        black_box(pmp.plan(&task, 0.0, &settings).unwrap());
    });
    // The balancing robot: one 500-step plan, one roll-out, one learning episode.
    let btask = pmp::tasks::BalanceTask::default();
    let bpmp = pmp::primitives::BalancePmp::upright_example(&btask);
    let bset = pmp::primitives::BalancePmpPrimitive::planner_settings();
    let bplan = bpmp.plan(&btask, 0.1, TorqueLimits::Hard, &bset).unwrap();
    // The planner's three problems (issue 9): b, the hand-set upright PMP (κ = 0.1);
    // a1, the extrinsic cost alone; a2, a1 with a running state cost (κ = 1). Each with
    // its cost, sweeps, stopping rule and the largest |u| / limit, so that speed is never
    // bought with quality.
    {
        use pmp::primitives::balance_pmp::{extrinsic_stage_cost, plan_constrained};
        let (init, controls) = pmp::primitives::held_start(&btask);
        let quiet = pmp::planner::AicoSettings {
            covariance: false,
            ..bset.clone()
        };
        // Converged by the stopping rule, not by a cap: the cap is only a safety net.
        let uncapped = pmp::planner::AicoSettings {
            max_sweeps: 1000,
            ..quiet.clone()
        };
        // a1 and a2: the extrinsic cost with within-phase weight κ, from the held start.
        let extrinsic = |kappa: f64| -> Box<Solve> {
            let (init, controls) = (&init, &controls);
            let btask = &btask;
            Box::new(move |s: &pmp::planner::AicoSettings| {
                plan_constrained(
                    btask,
                    extrinsic_stage_cost(btask, kappa),
                    TorqueLimits::Hard,
                    s,
                    init,
                    controls,
                    false,
                )
            })
        };
        let problems: [(&str, Box<Solve>); 3] = [
            (
                "b ",
                Box::new(|s: &pmp::planner::AicoSettings| {
                    bpmp.plan(&btask, 0.1, TorqueLimits::Hard, s)
                }),
            ),
            ("a1", extrinsic(0.0)),
            ("a2", extrinsic(1.0)),
        ];
        for (name, solve) in &problems {
            for stop in [1e-4, 1e-6] {
                let s = pmp::planner::AicoSettings {
                    stop,
                    ..uncapped.clone()
                };
                match solve(&s) {
                    Ok(p) => {
                        let ratio = btask.torque_ratio(&p.controls);
                        println!(
                            "plan {name} (stop {stop:.0e}): cost {:.6}, {} sweeps, converged {}, max |u|/limit {ratio:.4}",
                            p.cost, p.sweeps, p.converged
                        );
                        median_time(&format!("  plan {name}, stop {stop:.0e}"), 5, || {
                            black_box(solve(&s).unwrap());
                        });
                    }
                    Err(e) => println!("plan {name} (stop {stop:.0e}): {e}"),
                }
            }
        }
        // What plan b cannot go below with exact step Jacobians (issue 9's 10 ms): each
        // sweep linearises the 10 ms RK4 step at all T states, and each linearisation
        // needs the robot's Jacobians at the step's four stages. Timed along plan b's
        // own trajectory, the count its sweeps make; with the dual pass (the default) and
        // with the Lagrangian's closed form (`--jacobians closed-form`).
        for (form, jacobians) in [
            ("dual pass", pmp::dynamics::Jacobians::Duals),
            ("closed form", pmp::dynamics::Jacobians::ClosedForm),
        ] {
            use pmp::dynamics::{ContinuousDynamics, Dynamics};
            let mut model = btask.planning_model();
            model.plant.jacobians = jacobians;
            let p = bpmp.plan(&btask, 0.1, TorqueLimits::Hard, &quiet).unwrap();
            let steps = p.controls.len();
            let mut k = 0;
            let reps = 2_000;
            let mut per_call = Vec::new();
            let mut per_step = Vec::new();
            for _ in 0..5 {
                let t = Instant::now();
                for _ in 0..reps {
                    k = (k + 1) % steps;
                    black_box(model.plant.xdot_and_jacobians(&p.mean[k], &p.controls[k]));
                }
                per_call.push(t.elapsed().as_secs_f64() / reps as f64);
                let t = Instant::now();
                for _ in 0..reps {
                    k = (k + 1) % steps;
                    black_box(model.linearise(&p.mean[k], &p.controls[k]));
                }
                per_step.push(t.elapsed().as_secs_f64() / reps as f64);
            }
            per_call.sort_by(f64::total_cmp);
            per_step.sort_by(f64::total_cmp);
            let linearisations = (p.sweeps * steps) as f64;
            println!(
                "plan b's floor, {form}: {} sweeps x {steps} step Jacobians = {:.1} ms of the robot's Jacobians \
                 alone ({:.2} µs x 4 stages), {:.1} ms with RK4's chain ({:.2} µs a step); goal 10 ms",
                p.sweeps,
                linearisations * 4.0 * per_call[2] * 1e3,
                per_call[2] * 1e6,
                linearisations * per_step[2] * 1e3,
                per_step[2] * 1e6,
            );
        }
        // A warm start from the plan of a nearby parameter vector (every parameter moved
        // by 0.02 of its range), as inside a learning run.
        let prim = pmp::primitives::BalancePmpPrimitive::new(0.1);
        let space = pmp::primitives::Primitive::space(&prim, &btask);
        let mut near = space.to_unit(&bpmp.theta);
        let mut r = rng::stream(4, &[]);
        for v in near.iter_mut() {
            *v = (*v + 0.02 * r.normal()).clamp(0.0, 1.0);
        }
        let near = pmp::primitives::BalancePmp {
            theta: space.from_unit(&near),
        };
        let from = near.plan(&btask, 0.1, TorqueLimits::Hard, &quiet).unwrap();
        let cold = bpmp.plan(&btask, 0.1, TorqueLimits::Hard, &quiet).unwrap();
        let warm = plan_constrained(
            &btask,
            bpmp.cost(&btask, 0.1),
            TorqueLimits::Hard,
            &quiet,
            &from.mean,
            &from.controls,
            true,
        )
        .unwrap();
        println!(
            "plan b warm-started from a nearby plan: {} sweeps (cold {}), cost {:.6} (cold {:.6})",
            warm.sweeps, cold.sweeps, warm.cost, cold.cost
        );
        // Plan b's variants that are off by default (`pmp plan`'s options): coarse to fine
        // (the first plan on a grid twice as coarse, `AicoSettings::coarse`),
        // linearisations kept where a step's point moved by at most 1e-9
        // (`AicoSettings::reuse_linearisation`), short first (a first plan over 1.2 s,
        // `AicoSettings::short_first`), and pairs of them.
        let variants = [
            (
                "coarse to fine (2x; sweeps of both grids)",
                pmp::planner::AicoSettings {
                    coarse: 2,
                    ..quiet.clone()
                },
            ),
            (
                "keeping linearisations within 1e-9",
                pmp::planner::AicoSettings {
                    reuse_linearisation: 1e-9,
                    ..quiet.clone()
                },
            ),
            (
                "coarse to fine and linearisations kept within 1e-6",
                pmp::planner::AicoSettings {
                    coarse: 2,
                    reuse_linearisation: 1e-6,
                    ..quiet.clone()
                },
            ),
            (
                "short first (1.2 s)",
                pmp::planner::AicoSettings {
                    short_first: 121,
                    ..quiet.clone()
                },
            ),
            (
                "short first (1.2 s) and linearisations kept within 1e-6",
                pmp::planner::AicoSettings {
                    short_first: 121,
                    reuse_linearisation: 1e-6,
                    ..quiet.clone()
                },
            ),
        ];
        for (what, settings) in &variants {
            let p = bpmp
                .plan(&btask, 0.1, TorqueLimits::Hard, settings)
                .unwrap();
            println!(
                "plan b {what}: cost {:.6}, {} sweeps, converged {}, max |u|/limit {:.4}",
                p.cost,
                p.sweeps,
                p.converged,
                btask.torque_ratio(&p.controls)
            );
            median_time(&format!("  plan b, {what}"), 10, || {
                black_box(
                    bpmp.plan(&btask, 0.1, TorqueLimits::Hard, settings)
                        .unwrap(),
                );
            });
        }
        median_time("  plan b, warm start", 10, || {
            black_box(
                plan_constrained(
                    &btask,
                    bpmp.cost(&btask, 0.1),
                    TorqueLimits::Hard,
                    &quiet,
                    &from.mean,
                    &from.controls,
                    true,
                )
                .unwrap(),
            );
        });
    }
    // The robot's sines and cosines (four link angles a state): glibc's sincos as pmp
    // computes it (dynamics::sine::glibc, four at once where the build has AVX2 and FMA),
    // and the platform's libm call it gives the same numbers as.
    {
        use pmp::dynamics::sine::{libm_sin_cos, libm_sin_cos4};
        let mut r = rng::stream(5, &[]);
        let angles: Vec<[f64; 4]> = (0..4096)
            .map(|_| std::array::from_fn(|_| 0.3 * r.normal()))
            .collect();
        let per = |t: f64| t / 4096.0 * 1e9;
        let four = median_time(
            "sin and cos of 4096 x 4 angles: pmp's glibc, four at once",
            50,
            || {
                for x in &angles {
                    black_box(libm_sin_cos4(black_box(*x)));
                }
            },
        );
        let one = median_time("  the same one at a time", 50, || {
            for x in &angles {
                for &v in x {
                    black_box(libm_sin_cos(black_box(v)));
                }
            }
        });
        let call = median_time("  the platform's libm (a call each)", 50, || {
            for x in &angles {
                for &v in x {
                    black_box(black_box(v).sin_cos());
                }
            }
        });
        println!(
            "  = {:.1} / {:.1} / {:.1} ns for the 4 angles of a state",
            per(four),
            per(one),
            per(call)
        );
    }
    let mut br = rng::stream(2, &[]);
    median_time("balance roll-out (500 steps, RK4 x 4)", 200, || {
        black_box(btask.rollout(&bplan.controller, &mut br).cost.total());
    });
    let rollout = balance_episodes("", &btask, &bpmp, &bset);
    // The balancing study's floor (issue 9's 30 minutes): Figures 9 and 13 at the paper's
    // 20 runs x 2000 episodes are six trainings (PMP, DMP-CMA, DMP-PI2 at F = +-25), eight
    // with the two PMP variants their panels draw, each episode 10 roll-outs of the
    // simulator, on 2 cores.
    for n in [6.0, 8.0] {
        println!(
            "the study's floor: {n} x 20 x 2000 episodes x 10 roll-outs = {:.1} min on 2 \
             cores for the roll-outs alone; goal 30 min with the plans",
            n * 20.0 * 2000.0 * 10.0 * rollout / 2.0 / 60.0
        );
    }
    // The same with the robot's portable sine (`robot.sine = "portable"`, off by default):
    // every number's last bits change, so the plan's cost and sweeps are printed beside.
    {
        let ptask = pmp::tasks::BalanceTask {
            robot: pmp::dynamics::FourLink {
                sine: pmp::dynamics::Sine::Portable,
                ..Default::default()
            },
            ..btask.clone()
        };
        let pplan = bpmp.plan(&ptask, 0.1, TorqueLimits::Hard, &bset).unwrap();
        println!(
            "portable sine: plan b cost {:.6} (libm {:.6}), {} sweeps (libm {}), max |u|/limit {:.4}",
            pplan.cost,
            bplan.cost,
            pplan.sweeps,
            bplan.sweeps,
            ptask.torque_ratio(&pplan.controls)
        );
        median_time("  portable sine: plan b", 10, || {
            black_box(bpmp.plan(&ptask, 0.1, TorqueLimits::Hard, &bset).unwrap());
        });
        balance_episodes("  portable sine: ", &ptask, &bpmp, &bset);
    }
    // PMP-M's model: one LWR fit (64 nearest points) on the robot's data, by search and
    // buffer size, and one plan of the upright PMP on the densest model.
    {
        use pmp::dynamics::lwr::{LwrSettings, SearchKind};
        use pmp::experiments::model::{model_from, robot_data};
        use pmp::primitives::balance_pmp::TorqueSignal;
        let data = robot_data(&btask, 210, 1, 0);
        let test = robot_data(&btask, 1, 1, 1);
        let queries: Vec<_> = test[0].states.iter().zip(&test[0].controls).collect();
        for points in [1_000usize, 10_000, 100_000] {
            for search in [SearchKind::Exhaustive, SearchKind::KdTree] {
                let lwr = LwrSettings {
                    search,
                    neighbours: 64,
                    ..Default::default()
                };
                let m = model_from(&data, TorqueSignal::Measured, points, &lwr, btask.dt).unwrap();
                let mut scratch = Vec::new();
                let mut i = 0;
                median_time(
                    &format!("LWR fit, {points} points, {search:?}"),
                    2_000,
                    || {
                        let (x, u) = queries[i % queries.len()];
                        i += 1;
                        black_box(m.lwr.fit_with(x, u, &mut scratch));
                    },
                );
            }
        }
        let lwr = LwrSettings {
            neighbours: 64,
            ..Default::default()
        };
        let m = model_from(&data, TorqueSignal::Measured, 100_000, &lwr, btask.dt).unwrap();
        let t = Instant::now();
        let plan = bpmp.plan_on(&m, &btask, 0.1, TorqueLimits::Hard, &bset);
        println!(
            "{:<48} {:>10.2} s  ({} sweeps)",
            "balance plan on the LWR model (1e5 points)",
            t.elapsed().as_secs_f64(),
            plan.map_or(0, |p| p.sweeps)
        );
        // The default PMP-M plan: the densest model with PMP-M's default regression (ridge
        // 1e-6), from a roll-out of the task's own push and inside the trust region around
        // its torques, the training's cap of 10 sweeps a stage.
        let lwr = pmp::primitives::balance_pmp::ModelLearning::default().lwr;
        let m = model_from(&data, TorqueSignal::Measured, 100_000, &lwr, btask.dt).unwrap();
        let best = btask.rollout(&bplan.controller, &mut rng::stream(1, &[2]));
        let capped = pmp::planner::AicoSettings {
            max_sweeps: 10,
            covariance: false,
            ..bset.clone()
        };
        // A plan on `m` from the roll-out, paying `λ_u` for leaving its torques and
        // `[w_q, w_q̇]` for leaving its states, as `BalancePmpPrimitive` plans in a run.
        let trust_plan = |m: &pmp::dynamics::lwr::LearnedRobot,
                          weight: f64,
                          [w_q, w_v]: [f64; 2]| {
            let cost = pmp::planner::Tracking {
                inner: pmp::planner::Imitating {
                    inner: bpmp.cost(&btask, 0.1),
                    reference: &best.commands,
                    weight,
                },
                reference: &best.states,
                weights: nalgebra::SVector::<f64, 8>::from_fn(|i, _| if i < 4 { w_q } else { w_v }),
            };
            pmp::primitives::balance_pmp::plan_constrained_on(
                m,
                &btask,
                cost,
                TorqueLimits::Hard,
                &capped,
                &best.states,
                &best.commands,
                false,
            )
        };
        let t = Instant::now();
        let plan = trust_plan(&m, 0.01, [0.0, 0.0]);
        println!(
            "{:<48} {:>10.2} s  ({} sweeps, cost {:.2})",
            "the same, ridge 1e-6, inside the trust region",
            t.elapsed().as_secs_f64(),
            plan.as_ref().map_or(0, |p| p.sweeps),
            plan.as_ref().map_or(f64::NAN, |p| p.cost)
        );
        // Plans inside a learning run: after each plan its controller's 10 roll-outs enter
        // the model (as an episode's do), and the next plan is made on the updated model,
        // inside the trust region on the reference's states
        // (`balance_train_pmp_m_tracking.toml`).
        let mut m = m;
        let mut last = plan.expect("the trust-region plan").controller;
        let mut times = Vec::new();
        let mut sweeps = Vec::new();
        for episode in 0..8u64 {
            let data: Vec<_> = (0..10)
                .map(|i| btask.rollout(&last, &mut rng::stream(3, &[episode, i])))
                .collect();
            m.learn(
                data.iter()
                    .map(|r| (r.states.as_slice(), TorqueSignal::Measured.of(r))),
            );
            let t = Instant::now();
            let plan = trust_plan(&m, 0.0, [1e3, 1e1]).expect("a plan on the updated model");
            times.push(t.elapsed().as_secs_f64());
            sweeps.push(plan.sweeps);
            last = plan.controller;
        }
        times.sort_by(f64::total_cmp);
        println!(
            "{:<48} {:>10.1} ms  (median of 8; sweeps {:?})",
            "PMP-M plan in a learning run (states' region)",
            times[4] * 1e3,
            sweeps
        );
    }
    for n in [8usize, 33, 48] {
        let mut es = CmaEs::new(
            DVector::from_element(n, 0.5),
            0.1,
            Some((DVector::zeros(n), DVector::from_element(n, 1.0))),
            &CmaSettings::default(),
            rng::stream(1, &[]),
        );
        let costs: Vec<f64> = (0..es.population()).map(|i| i as f64).collect();
        median_time(
            &format!(
                "CMA-ES generation overhead, n = {n} (λ = {})",
                es.population()
            ),
            2_000,
            || {
                black_box(es.ask());
                es.tell(&costs);
            },
        );
    }
    // The surrogate's own overhead: a whole lq-CMA-ES run on an ellipsoid (the objective
    // costs nothing), with the evaluations it took.
    for n in [8usize, 12] {
        let ellipsoid = |x: &DVector<f64>| -> f64 {
            (0..n)
                .map(|i| 1e3f64.powf(i as f64 / (n - 1) as f64) * (x[i] - 0.3).powi(2))
                .sum()
        };
        let mut evaluations = 0;
        median_time(
            &format!("lq-CMA-ES (surrogate), {n}-D ellipsoid to 1e-8, whole run"),
            5,
            || {
                let es = CmaEs::new(
                    DVector::from_element(n, 0.8),
                    0.2,
                    None,
                    &CmaSettings::default(),
                    rng::stream(1, &[]),
                );
                let mut s = Surrogate::new(es, &SurrogateSettings::default());
                let mut best = f64::INFINITY;
                evaluations = 0;
                while best > 1e-8 && evaluations < 20_000 {
                    let costs: Vec<f64> = s.ask().iter().map(ellipsoid).collect();
                    evaluations += costs.len();
                    best = costs.iter().copied().fold(best, f64::min);
                    s.tell(&costs);
                }
            },
        );
        println!("  ({evaluations} evaluations)");
    }
}
