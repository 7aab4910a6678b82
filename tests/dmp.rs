//! The DMP baseline on the via-point task (paper section 4.1, appendix A).

use pmp::experiments::MethodKind;
use pmp::experiments::optimal;
use pmp::experiments::stats::paired;
use pmp::experiments::train::{self, Algorithm, TrainSettings, best_so_far, episodes_to_within};
use pmp::output::mean_std;
use pmp::primitives::{ViaPointPmp, ViaPointPolicy};
use pmp::rng::{self, purpose};
use pmp::tasks::{Task, ViaPointTask};

fn costs(policy: &ViaPointPolicy, task: &ViaPointTask) -> Vec<f64> {
    let c = policy.controller(task).unwrap();
    (0..1000)
        .map(|i| {
            task.rollout(&c, &mut rng::stream(1, &[purpose::EVAL_NOISE, i]))
                .cost
                .total()
        })
        .collect()
}

#[test]
fn optimal_dmp_is_worse_than_the_optimal_pmp_and_its_variance_grows() {
    let task = ViaPointTask::default();
    let dmp = ViaPointPolicy::Dmp(optimal::optimal_dmp(&task));
    let pmp = ViaPointPolicy::Pmp {
        params: ViaPointPmp::handset_optimal(),
        kappa: 0.0,
    };
    let (cd, cp) = (costs(&dmp, &task), costs(&pmp, &task));
    let (md, mp) = (mean_std(&cd).0, mean_std(&cp).0);
    eprintln!("optimal DMP {md:.1}, optimal PMP {mp:.1}");
    let (t, p) = paired(&cp, &cd);
    assert!(
        md > mp && t > 0.0 && p < 1e-3,
        "DMP {md}, PMP {mp}, t {t}, p {p}"
    );
    // Paper: 1286 +- 556; the DMP found here is within 10 % of it.
    assert!((md - 1286.0).abs() < 0.1 * 1286.0, "optimal DMP {md}");
    // Figure 3: the DMP's position variance only grows; the PMP's dips at the via-point.
    let vd = task.closed_loop_variance(&dmp.controller(&task).unwrap());
    assert!(vd.windows(2).all(|w| w[1] >= w[0] - 1e-12));
    let vp = task.closed_loop_variance(&pmp.controller(&task).unwrap());
    assert!(vp[29] < 0.1 * vp[17] && vp[29] < 0.2 * vp[39]);
}

#[test]
fn noise_free_learning_pmp_beats_dmp_cma_which_beats_pi2() {
    let base = TrainSettings {
        noise: Some(0.0),
        runs: 15,
        ..TrainSettings::default()
    };
    let pmp = train::run(
        &TrainSettings {
            episodes: 2000,
            ..base.clone()
        },
        false,
    )
    .unwrap();
    let dmp = train::run(
        &TrainSettings {
            method: MethodKind::Dmp,
            episodes: 20_000,
            ..base.clone()
        },
        false,
    )
    .unwrap();
    let pi2 = train::run(
        &TrainSettings {
            method: MethodKind::Dmp,
            algorithm: Algorithm::Pi2,
            episodes: 20_000,
            ..base
        },
        false,
    )
    .unwrap();
    let finals = |r: &train::TrainResult| {
        mean_std(&r.runs.iter().map(|x| x.best_cost).collect::<Vec<_>>()).0
    };
    let (fp, fd, fi) = (finals(&pmp), finals(&dmp), finals(&pi2));
    eprintln!("final PMP {fp:.2}, DMP-CMA {fd:.2}, DMP-PI2 {fi:.2}");
    let opt = pmp.optimum.unwrap();
    // DMP-CMA ends above the PMP's optimum, near the paper's 657.5 (within 5 %).
    assert!(dmp.runs.iter().all(|r| r.best_cost > 1.01 * opt));
    assert!((fd - 657.5).abs() < 0.05 * 657.5, "DMP-CMA {fd}");
    assert!(fi > fd, "PI2 {fi} not worse than CMA {fd}");
    // PMP-CMA learns what it learns many times faster (paper: about an order of magnitude).
    let speed = |r: &train::TrainResult| {
        let mut e: Vec<usize> = r
            .runs
            .iter()
            .map(|x| episodes_to_within(&best_so_far(&x.costs), 0.05))
            .collect();
        e.sort();
        e[e.len() / 2] as f64
    };
    let (sp, sd) = (speed(&pmp), speed(&dmp));
    eprintln!("episodes to 5 % of the final cost: PMP {sp}, DMP {sd}");
    assert!(sd > 5.0 * sp);
}
