use nalgebra::DVector;
use pmp::primitives::{CentreSpacing, Dmp, DmpConstants, ViaPointDmp};
use pmp::rng;
use pmp::search::{learn, CmaEs, CmaSettings, CurveRecorder};
use pmp::tasks::ViaPointTask;
fn main() {
    let t0 = ViaPointTask { noise: 0.0, ..Default::default() };
    for spacing in [CentreSpacing::Time, CentreSpacing::Phase] {
    for width in [0.2, 0.3, 0.4, 0.5] {
        let dmp = Dmp::new(DmpConstants { width, spacing, ..DmpConstants::via_point() }, 0.01, 50);
        let sp = ViaPointDmp::space(10);
        let mut res = vec![];
        for run in 0..2u64 {
            let mut es = CmaEs::new(sp.to_unit(&ViaPointDmp::initial(10).theta), 0.05, Some((DVector::zeros(12), DVector::from_element(12, 1.0))), &CmaSettings::default(), rng::stream(run, &[]));
            let mut rec = CurveRecorder::default();
            learn(&mut es, |_, z| t0.expected_cost(&ViaPointDmp { theta: sp.from_unit(z) }.controller(&t0, &dmp, false)), 30000, &mut [&mut rec]);
            res.push((rec.best.unwrap().1 * 10.0).round() / 10.0);
        }
        println!("{spacing:?} width {width}: {res:?}");
    }}
}
