//! Speed of the engine's hot paths (`make bench`): the median of repeated timings.
//!
//! - one via-point PMP episode: plan (AICO) plus one noisy roll-out;
//! - one CMA-ES generation's own overhead (ask + tell, no objective), n = 8 and n = 48.

use nalgebra::DVector;
use pmp::planner::AicoSettings;
use pmp::primitives::ViaPointPmp;
use pmp::primitives::balance_pmp::TorqueLimits;
use pmp::rng;
use pmp::search::{CmaEs, CmaSettings, Optimizer};
use pmp::tasks::{Task, ViaPointTask};
use std::hint::black_box;
use std::time::Instant;

fn median_time(label: &str, reps: usize, mut f: impl FnMut()) {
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
    println!(
        "balance plan: {} sweeps, converged {}",
        bplan.sweeps, bplan.converged
    );
    median_time("balance AICO plan (T = 500, torque limits)", 20, || {
        black_box(bpmp.plan(&btask, 0.1, TorqueLimits::Hard, &bset).unwrap());
    });
    let mut br = rng::stream(2, &[]);
    median_time("balance roll-out (500 steps, RK4 x 4)", 200, || {
        black_box(btask.rollout(&bplan.controller, &mut br).cost.total());
    });
    median_time(
        "balance learning episode (plan + 10 roll-outs, as experiments/balance_train.toml)",
        20,
        || {
            let p = bpmp.plan(&btask, 0.1, TorqueLimits::Hard, &bset).unwrap();
            for _ in 0..10 {
                black_box(btask.rollout(&p.controller, &mut br).cost.total());
            }
        },
    );
    // The balancing DMP: a learning episode is 10 roll-outs of the tracked trajectory
    // (torque-limited inverse dynamics at every step), no plan.
    {
        use pmp::primitives::{BalanceDmp, Primitive};
        let dmp = BalanceDmp::new(&btask);
        let theta = dmp.initial(&btask);
        median_time("balance DMP learning episode (10 roll-outs)", 20, || {
            let c = dmp.controller(&theta, &btask).unwrap();
            for _ in 0..10 {
                black_box(btask.rollout(&*c, &mut br).cost.total());
            }
        });
    }
    for n in [8usize, 48] {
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
                let xs = es.ask();
                es.tell(&xs, &costs);
            },
        );
    }
}
