use pmp::experiments::train::{self, TrainSettings};
use pmp::planner::AicoSettings;
use pmp::primitives::ViaPointPmp;
use pmp::tasks::ViaPointTask;
fn main() {
    let eps: usize = std::env::args().nth(1).unwrap().parse().unwrap();
    let s = TrainSettings {
        noise: 20.0,
        episodes: eps,
        ..Default::default()
    };
    let r = train::run(&s, false).unwrap();
    let task = ViaPointTask::default();
    let ex = |t: &[f64]| {
        task.expected_cost(
            &ViaPointPmp::from_slice(t)
                .plan(&task, 0.0, &AicoSettings::default())
                .unwrap()
                .controller,
        )
    };
    let mut a = vec![];
    let mut b = vec![];
    for run in &r.runs {
        let (eb, em) = (ex(&run.best_theta), ex(&run.final_mean));
        a.push(eb);
        b.push(em);
        println!(
            "best {:.1} mean {:.1}  d {:.3} g {:.3} | mean d {:.3} g {:.3}",
            eb, em, run.best_theta[0], run.best_theta[1], run.final_mean[0], run.final_mean[1]
        );
    }
    let m = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    println!("avg best {:.1} avg mean {:.1}", m(&a), m(&b));
    let d: Vec<f64> = r.runs.iter().map(|x| x.final_mean[0]).collect();
    let g: Vec<f64> = r.runs.iter().map(|x| x.final_mean[1]).collect();
    println!("mean d {:.3} g {:.3}", m(&d), m(&g));
}
