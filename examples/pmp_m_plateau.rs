//! Why PMP-M levels off above the PMP (README, "PMP-M"): one run's learned policy and a
//! PMP's learned policy, each planned on {the run's learned model, the analytic robot} ×
//! {the run's trust region (on the reference roll-out's torques: as trained, 10 times
//! weaker, the torques averaged over 11 or 31 steps; on its states: as trained, 10 to
//! 1e5 times weaker, 10 and 100 times stronger), the other kind of trust region, none},
//! {the cost of leaving the model's data instead (`planner::Supported`, flat inside the
//! data), alone and beside a states' trust region 100 and 1000 times weaker}, each plan's
//! controller over 100 fresh roll-outs of the pushed robot (F = 25, σ = 10), with the
//! planner's settings in training (10 sweeps a stage). Each plan's lowest log data density
//! `L` along its mean is printed beside it.
//!
//! `PMP_PLATEAU_ONLY=TEXT` plans only the trust regions whose label contains `TEXT`.
//!
//! `cargo run --release --example pmp_m_plateau -- PMP_M_RUN.json OTHER_RUN.json ...`
//!
//! Each argument is one run of a training's store (`<out>.shards/K-of-N/run_XXXX.json` of
//! `pmp train --shard K/N`, with the store's `settings.json` beside it); the first must be a
//! PMP-M run with a trust region, whose model, reference and settings the plans use. Each
//! run's learned policy (`final_mean`) is planned in every trust region.

use pmp::dynamics::{Controller, DataSupport, Dynamics};
use pmp::experiments::model::{load_model, load_trust_region};
use pmp::experiments::rollouts::{CostSummary, rollouts};
use pmp::planner;
use pmp::primitives::balance_pmp::{
    BalancePmp, BalancePmpPrimitive, TorqueLimits, plan_constrained_on,
};
use pmp::tasks::balance::BalanceTask;

type Torques = nalgebra::SVector<f64, 4>;

/// A trust region to plan in: its label, the reference torques and `λ_u`, the weights
/// `[w_q, w_q̇]` on leaving the reference states, and `(λ, L_0)` of the cost on leaving
/// the model's data ([`planner::Supported`], flat where the data are dense).
type Variant<'a> = (
    String,
    Option<(&'a [Torques], f64)>,
    Option<(f64, f64)>,
    Option<(f64, f64)>,
);

/// A store's run written as a training folder that `load_model` and `load_trust_region`
/// read (in a temporary folder): the run's learned tables as `models/run_00_*.csv`, the
/// store's settings as `summary.json`. Returns the folder and the settings.
fn as_training_folder(
    run_file: &std::path::Path,
) -> anyhow::Result<(std::path::PathBuf, serde_json::Value)> {
    let settings_file = run_file.with_file_name("settings.json");
    let settings: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&settings_file)?)?;
    let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run_file)?)?;
    let dir = std::env::temp_dir().join(format!("pmp-m-plateau-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("models"))?;
    std::fs::copy(&settings_file, dir.join("summary.json"))?;
    let tables: Vec<pmp::primitives::Table> = serde_json::from_value(run["learned"].clone())?;
    for t in &tables {
        let mut text = t.header.join(",") + "\n";
        for row in &t.rows {
            let cells: Vec<String> = row.iter().map(|v| v.to_string()).collect();
            text += &(cells.join(",") + "\n");
        }
        std::fs::write(dir.join(format!("models/run_00_{}", t.name)), text)?;
    }
    Ok((dir, settings))
}

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    anyhow::ensure!(
        a.len() >= 2,
        "usage: pmp_m_plateau PMP_M_RUN.json [OTHER_RUN.json ...]"
    );
    let task = BalanceTask::default();
    let (dir, summary) = as_training_folder(std::path::Path::new(&a[1]))?;
    let model_file = dir.join("models/run_00_model.csv");
    let model = load_model(&model_file, task.dt)?;
    let trust = load_trust_region(&model_file, &task)?
        .ok_or_else(|| anyhow::anyhow!("{} has no trust region's reference", a[1]))?;
    std::fs::remove_dir_all(&dir)?;
    let mut thetas = Vec::new();
    for f in &a[1..] {
        let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(f)?)?;
        let theta = serde_json::from_value::<Vec<f64>>(run["final_mean"].clone())
            .map_err(|e| anyhow::anyhow!("{f}: no final_mean ({e})"))?;
        thetas.push((f.clone(), theta));
    }
    let analytic = task.planning_model();
    let mut settings = BalancePmpPrimitive::planner_settings();
    settings.covariance = false;
    settings.max_sweeps = 10; // as in the training (`planner_sweeps = 10`)
    let kappa = summary
        .pointer("/settings/kappa")
        .and_then(|k| k.as_f64())
        .ok_or_else(|| anyhow::anyhow!("no settings.kappa in the store's settings.json"))?;
    println!(
        "| θ | model | trust region | sweeps | converged | lowest L | RMS ‖u − ū‖ (N m) | mean over 100 roll-outs | median | falls |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let smooth = |w: usize| -> Vec<Torques> {
        let n = trust.controls.len();
        (0..n)
            .map(|k| {
                let (a, b) = (k.saturating_sub(w / 2), (k + w / 2 + 1).min(n));
                trust.controls[a..b].iter().sum::<Torques>() / (b - a) as f64
            })
            .collect()
    };
    let raw = trust.controls.clone();
    let (s11, s31) = (smooth(11), smooth(31));
    let rms = |a: &[Torques], b: &[Torques]| {
        (a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).norm_squared())
            .sum::<f64>()
            / a.len() as f64)
            .sqrt()
    };
    println!(
        "reference torques: RMS {:.1} N m; RMS change by smoothing over 11 / 31 steps: {:.1} / {:.1}\n",
        rms(&raw, &vec![Torques::zeros(); raw.len()]),
        rms(&raw, &s11),
        rms(&raw, &s31)
    );
    // (label, reference torques and λ_u, state weights on angles and velocities): the
    // run's own trust region as trained, weaker and stronger, its smoothed torques, the
    // other kind of trust region, and none.
    let w = trust.weight;
    let [w_q, w_v] = trust.tracking;
    let on_states = w_q > 0.0 || w_v > 0.0;
    let mut variants: Vec<Variant> = vec![];
    if w > 0.0 {
        variants.extend([
            (format!("ū raw, λ_u {w}"), Some((&raw[..], w)), None, None),
            (
                format!("ū raw, λ_u {}", w / 10.0),
                Some((&raw[..], w / 10.0)),
                None,
                None,
            ),
            (
                format!("ū over 11 steps, λ_u {w}"),
                Some((&s11[..], w)),
                None,
                None,
            ),
            (
                format!("ū over 31 steps, λ_u {w}"),
                Some((&s31[..], w)),
                None,
                None,
            ),
        ]);
    }
    let (factors, w_q, w_v) = if on_states {
        (
            vec![1e-5, 1e-4, 0.001, 0.01, 0.1, 1.0, 10.0, 100.0],
            w_q,
            w_v,
        )
    } else {
        (vec![1.0, 10.0, 100.0], 1e3, 1e1)
    };
    for f in factors {
        variants.push((
            format!("x̄, {:e} / {:e}", f * w_q, f * w_v),
            None,
            Some((f * w_q, f * w_v)),
            None,
        ));
    }
    if on_states {
        variants.push((
            "ū raw, λ_u 0.01, no x̄".into(),
            Some((&raw[..], 0.01)),
            None,
            None,
        ));
    }
    for (lambda, l0) in [(1.0, 2.0), (10.0, 2.0), (10.0, 3.0)] {
        variants.push((
            format!("data λ {lambda}, L_0 {l0}"),
            Some((&raw[..], 0.0)),
            None,
            Some((lambda, l0)),
        ));
        for f in [0.001, 0.01] {
            variants.push((
                format!("data λ {lambda}, L_0 {l0}, x̄ {:e} / {:e}", f * w_q, f * w_v),
                None,
                Some((f * w_q, f * w_v)),
                Some((lambda, l0)),
            ));
        }
    }
    variants.extend([
        (
            "none, from the reference".into(),
            Some((&raw[..], 0.0)),
            None,
            None,
        ),
        ("none, from the held start".into(), None, None, None),
    ]);
    if let Ok(only) = std::env::var("PMP_PLATEAU_ONLY") {
        variants.retain(|v| v.0.contains(&only));
    }
    for (name, theta) in &thetas {
        let name = std::path::Path::new(name)
            .file_stem()
            .map_or(name.clone(), |n| n.to_string_lossy().to_string());
        let pmp = BalancePmp {
            theta: theta.clone(),
        };
        for learned in [true, false] {
            for (label, imitate, track, data) in &variants {
                let inner = pmp.cost(&task, kappa);
                let plan = match (imitate, track) {
                    (None, None) if learned => {
                        pmp.plan_on(&model, &task, kappa, TorqueLimits::Hard, &settings)
                    }
                    (None, None) => pmp.plan(&task, kappa, TorqueLimits::Hard, &settings),
                    _ => {
                        let (reference, weight) = imitate.unwrap_or((&raw, 0.0));
                        let (w_q, w_v) = track.unwrap_or((0.0, 0.0));
                        let cost = planner::Tracking {
                            inner: planner::Imitating {
                                inner,
                                reference,
                                weight,
                            },
                            reference: &trust.states,
                            weights: nalgebra::SVector::<f64, 8>::from_fn(|i, _| {
                                if i < 4 { w_q } else { w_v }
                            }),
                        };
                        let on: &dyn Dynamics<8, 4> = if learned { &model } else { &analytic };
                        let (weight, log_min) = data.unwrap_or((0.0, f64::NEG_INFINITY));
                        let cost = planner::Supported {
                            inner: cost,
                            support: &model,
                            weight,
                            log_min,
                        };
                        plan_constrained_on(
                            on,
                            &task,
                            cost,
                            TorqueLimits::Hard,
                            &settings,
                            &trust.states,
                            &trust.controls,
                            false,
                        )
                    }
                };
                let head = format!(
                    "| {name} | {} | {label} |",
                    if learned { "learned" } else { "analytic" },
                );
                let plan = match plan {
                    Ok(p) => p,
                    Err(e) => {
                        println!("{head} plan failed: {e} ||||||");
                        continue;
                    }
                };
                let c: &dyn Controller<8, 4> = &plan.controller;
                let rs = rollouts(&task, c, 100, 7, &[]);
                let s = CostSummary::of(&rs);
                let mut costs: Vec<f64> = rs.iter().map(|r| r.cost.total()).collect();
                costs.sort_by(f64::total_cmp);
                let lowest = plan
                    .mean
                    .iter()
                    .map(|x| model.log_support(x).0)
                    .fold(f64::INFINITY, f64::min);
                println!(
                    "{head} {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {} |",
                    plan.sweeps,
                    plan.converged,
                    lowest,
                    rms(&plan.controls, &raw),
                    s.cost_mean,
                    0.5 * (costs[49] + costs[50]),
                    s.fallen
                );
            }
        }
    }
    Ok(())
}
