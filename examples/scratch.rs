use nalgebra::DVector;
use pmp::planner::AicoSettings;
use pmp::primitives::{CentreSpacing, Dmp, DmpConstants, ViaPointDmp, ViaPointPmp};
use pmp::rng;
use pmp::search::{CmaEs, CmaSettings, CurveRecorder, Optimizer, learn};
use pmp::tasks::ViaPointTask;
fn main() {
    let task = ViaPointTask::default();
    let t0 = ViaPointTask {
        noise: 0.0,
        ..task.clone()
    };
    let plan = ViaPointPmp::handset_optimal()
        .plan(&task, 0.0, &AicoSettings::default())
        .unwrap();
    let pos: Vec<f64> = plan.mean.iter().map(|x| x[0]).collect();
    let vel: Vec<f64> = plan.mean.iter().map(|x| x[1]).collect();
    for spacing in [CentreSpacing::Phase, CentreSpacing::Time] {
        for ff in [false, true] {
            let dmp = Dmp::new(
                DmpConstants {
                    spacing,
                    substeps: 1,
                    ..DmpConstants::via_point()
                },
                0.01,
                50,
            );
            let w = dmp.imitate(&pos, &vel, 1.0);
            let (y, _) = dmp.rollout(0.0, 1.0, &w);
            let err = y
                .iter()
                .zip(&pos)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let wmax = w.iter().map(|v| v.abs()).fold(0.0, f64::max);
            // optimise gains on expected cost (imitation weights clipped)
            let wc: Vec<f64> = w.iter().map(|v| v.clamp(-100.0, 100.0)).collect();
            let space = ViaPointDmp::space(10);
            let f = |th: &[f64], t: &ViaPointTask| {
                t.expected_cost(&ViaPointDmp { theta: th.to_vec() }.controller(t, &dmp, ff))
            };
            let mut es = CmaEs::new(
                DVector::from_vec(vec![0.5, 0.5]),
                0.05,
                Some((DVector::zeros(2), DVector::from_element(2, 1.0))),
                &CmaSettings::default(),
                rng::stream(1, &[]),
            );
            let mut rec = CurveRecorder::default();
            learn(
                &mut es,
                |_, z| {
                    let mut th = wc.clone();
                    th.extend([z[0] * 100.0, z[1] * 100.0]);
                    f(&th, &task)
                },
                600,
                &mut [&mut rec],
            );
            let (bz, bc) = rec.best.unwrap();
            // full DMP-CMA noise-free 12-D
            let sp = space.clone();
            let mut init = wc.clone();
            init.extend([bz[0] * 100.0, bz[1] * 100.0]);
            let mut es = CmaEs::new(
                sp.to_unit(&init),
                0.05,
                Some((DVector::zeros(12), DVector::from_element(12, 1.0))),
                &CmaSettings::default(),
                rng::stream(2, &[]),
            );
            let mut rec2 = CurveRecorder::default();
            learn(
                &mut es,
                |_, z| f(&sp.from_unit(z), &task),
                30000,
                &mut [&mut rec2],
            );
            println!(
                "{spacing:?} ff {ff}: imitation err {err:.4} |w|max {wmax:.1}; optimal DMP expected {bc:.1} (kp {:.1} kv {:.1}); refined all-12 expected (sigma 20) {:.1}",
                bz[0] * 100.0,
                bz[1] * 100.0,
                rec2.best.unwrap().1
            );
        }
    }
}
