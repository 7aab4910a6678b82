use pmp::primitives::balance_pmp::TorqueLimits;
fn main() {
    let btask = pmp::tasks::BalanceTask::default();
    let bpmp = pmp::primitives::BalancePmp::upright_example(&btask);
    let bset = pmp::primitives::BalancePmpPrimitive::planner_settings();
    let quiet = pmp::planner::AicoSettings {
        covariance: false,
        max_sweeps: 1000,
        stop: 1e-4,
        ..bset.clone()
    };
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(300);
    let t = std::time::Instant::now();
    let mut c = 0.0;
    for _ in 0..n {
        c += bpmp
            .plan(&btask, 0.1, TorqueLimits::Hard, &quiet)
            .unwrap()
            .cost;
    }
    println!(
        "{} {:.3} ms",
        c / n as f64,
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
}
