use pmp::planner::AicoSettings;
use pmp::primitives::ViaPointPmp;
use pmp::tasks::ViaPointTask;
fn main() {
    let task = ViaPointTask::default();
    let plan = ViaPointPmp::handset_optimal().plan(&task, 0.0, &AicoSettings::default()).unwrap();
    println!("handset expected {}", task.expected_cost(&plan.controller));
    let (c, e) = task.optimum().unwrap();
    println!("optimum expected {}", e);
    for k in [0, 10, 28, 29, 30, 48] { println!("{k} hs {:?} {:?} | opt {:?} {:?}", plan.controller.gains[k].as_slice(), plan.controller.offsets[k][0], c.gains[k].as_slice(), c.offsets[k][0]); }
}
