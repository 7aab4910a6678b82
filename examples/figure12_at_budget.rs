//! Figure 12 at an equal budget of episodes, from three training folders (README, "PMP-M"):
//! the median over runs of the best cost so far of the PMP on the analytic model, PMP-M
//! and DMP-CMA.
//!
//! `cargo run --release --example figure12_at_budget -- PMP_DIR PMP_M_DIR DMP_DIR OUT.png`
//!
//! Each of the three may instead be a CSV kept in `docs/data` with the columns `run,
//! episode, best_so_far`, one row where a run's best fell (`pmp_m_states_2000_best_so_far.csv`):
//! that step function is read out to 2000 episodes.

use pmp::output::plot::{Axes, Band, lines};

/// Each run's best cost so far, per episode, from a training's `learning_curve.csv`.
fn best_so_far(dir: &str) -> Vec<Vec<f64>> {
    if dir.ends_with(".csv") {
        return best_so_far_steps(dir, 2000);
    }
    let mut r = csv::Reader::from_path(format!("{dir}/learning_curve.csv")).unwrap();
    let mut runs: Vec<Vec<f64>> = vec![];
    for rec in r.records() {
        let rec = rec.unwrap();
        let run: usize = rec[0].parse().unwrap();
        let c: f64 = rec[2].parse().unwrap();
        if runs.len() <= run {
            runs.push(vec![]);
        }
        let b = runs[run].last().copied().unwrap_or(f64::INFINITY).min(c);
        runs[run].push(b);
    }
    runs
}

/// The best cost so far of each run over `episodes`, from rows `run, episode, best_so_far`
/// at the episodes where it fell (runs in the order they first appear).
fn best_so_far_steps(file: &str, episodes: usize) -> Vec<Vec<f64>> {
    let mut r = csv::Reader::from_path(file).unwrap();
    let mut steps: Vec<(usize, Vec<(usize, f64)>)> = vec![];
    for rec in r.records() {
        let rec = rec.unwrap();
        let run: usize = rec[0].parse().unwrap();
        let (e, b): (usize, f64) = (rec[1].parse().unwrap(), rec[2].parse().unwrap());
        match steps.last_mut() {
            Some((r, s)) if *r == run => s.push((e, b)),
            _ => steps.push((run, vec![(e, b)])),
        }
    }
    steps
        .iter()
        .map(|(_, s)| {
            let mut cur = f64::INFINITY;
            let mut next = s.iter().peekable();
            (1..=episodes)
                .map(|e| {
                    while let Some(&&(at, b)) = next.peek() {
                        if at > e {
                            break;
                        }
                        cur = b;
                        next.next();
                    }
                    cur
                })
                .collect()
        })
        .collect()
}
fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 5 {
        eprintln!("usage: figure12_at_budget PMP_DIR PMP_M_DIR DMP_DIR OUT.png");
        std::process::exit(2);
    }
    let mut bands = vec![];
    for (dir, label) in [
        (&a[1], "PMP (analytic model)"),
        (&a[2], "PMP-M (learned model, trust region on states)"),
        (&a[3], "DMP-CMA"),
    ] {
        let runs = best_so_far(dir);
        let n = runs[0].len();
        let x: Vec<f64> = (1..=n).map(|e| e as f64).collect();
        let med: Vec<f64> = (0..n)
            .map(|e| {
                let col: Vec<f64> = runs.iter().map(|r| r[e]).collect();
                pmp::output::median(&col).unwrap_or(f64::NAN)
            })
            .collect();
        bands.push(Band {
            label: format!("{label}: median of best so far, {} runs", runs.len()),
            x,
            y: med,
            spread: None,
            reference: false,
        });
    }
    lines(
        std::path::Path::new(&a[4]),
        &Axes {
            title: format!(
                "Figure 12 at {} episodes: F = 25 N s, σ = 10 N m",
                bands.iter().map(|b| b.x.len()).max().unwrap_or(0)
            ),
            x_label: "episode".into(),
            y_label: "cost (log scale)".into(),
            log_y: true,
            log_x: false,
            y_range: None,
        },
        &bands,
        &[],
        &[],
    )
    .unwrap();
}
