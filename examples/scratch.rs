use pmp::experiments::balance;
use pmp::primitives::BalancePmp;
use pmp::rng::{self, purpose};
use pmp::tasks::BalanceTask;
fn main() {
    let task = BalanceTask::default();
    let h = (5e-6f64).log10();
    for (name, kappa, r1a, r1v, d1) in [
        (
            "AICO on the extrinsic cost (final state + controls)",
            0.0,
            -2.0,
            -4.0,
            2.5,
        ),
        ("LQR-like: R_E at every step", 1.0, 3.0, 1.0, 4.6),
    ] {
        let mut th = BalancePmp::initial(&task).theta;
        th[0] = d1;
        for j in 0..4 {
            th[1 + j] = 0.0;
            th[5 + j] = 0.0;
            th[9 + j] = r1a;
            th[13 + j] = r1v;
            th[17 + j] = h;
            th[21 + j] = 3.0;
            th[25 + j] = 1.0;
            th[29 + j] = h;
        }
        let pmp = BalancePmp { theta: th };
        match balance::plan(&pmp, kappa, &task) {
            Ok(p) => {
                let costs: Vec<_> = (0..20)
                    .map(|i| {
                        task.rollout(
                            |k, x| p.controller.control(k, x),
                            &mut rng::stream(1, &[purpose::EVAL_NOISE, i]),
                        )
                    })
                    .collect();
                let fell = costs.iter().filter(|r| r.fallen).count();
                let m = costs.iter().map(|r| r.cost.total()).sum::<f64>() / 20.0;
                println!(
                    "{name}: sweeps {} conv {} fallen {fell}/20 mean cost {m:.0}",
                    p.sweeps, p.converged
                );
            }
            Err(e) => println!("{name}: {e}"),
        }
    }
}
