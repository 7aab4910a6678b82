//! The "optimal" policies of the via-point task (paper section 4.1.1, Figure 3).
//!
//! - The optimal PMP is the hand-set row of Table 1 ([`ViaPointPmp::handset_optimal`]).
//! - The imitation DMP imitates the optimal PMP's planned mean trajectory (weights by
//!   regression, clipped to the box of Table A2) and has its two gains optimised by
//!   CMA-ES on the noisy task (σ = 20), as the paper describes.
//! - The optimal DMP starts from the imitation DMP and optimises all 12 parameters by
//!   CMA-ES on the noisy task. Imitation alone cannot make a good DMP here: the PD law
//!   of eq. 7 has no feed-forward term, so a tracked trajectory lags its desired one by
//!   about `ÿ / k_pos`, and the optimal trajectory's accelerations (≈ 150) are far beyond
//!   what gains up to 100 can follow (measured: ≈ 5e4 after the gains are optimised).
//!
//! Both DMP objectives are the exact expected cost under the task noise (the via-point
//! closed loop is linear, so it is computed, not sampled); CMA-ES runs from a fixed seed.

use super::MethodKind;
use crate::planner::{
    self, AicoSettings, LinearFeedback, Phase, PhaseBoundary, PlanError, ViaPointCost,
};
use crate::primitives::{ViaPointDmp, ViaPointPmp};
use crate::rng;
use crate::search::{CmaEs, CmaSettings, CurveRecorder, Optimizer, learn};
use crate::tasks::ViaPointTask;
use nalgebra::DVector;
use nalgebra::{Vector1, Vector2};

/// The noise level the optimal policies are made for (the paper's σ).
pub const DESIGN_NOISE: f64 = 20.0;

fn design_task(task: &ViaPointTask) -> ViaPointTask {
    ViaPointTask {
        noise: DESIGN_NOISE,
        ..task.clone()
    }
}

/// Minimises `f` over the unit box of dimension `n` from `x0` with CMA-ES.
fn minimise(
    n: usize,
    x0: DVector<f64>,
    sigma: f64,
    evaluations: usize,
    f: impl Fn(&DVector<f64>) -> f64,
) -> DVector<f64> {
    let mut es = CmaEs::new(
        x0,
        sigma,
        Some((DVector::zeros(n), DVector::from_element(n, 1.0))),
        &CmaSettings::default(),
        rng::stream(0x0097_13A1, &[n as u64]),
    );
    let mut rec = CurveRecorder::default();
    learn(&mut es, |_, _, z| f(z), evaluations, &mut [&mut rec]);
    rec.best.map(|(z, _)| z).unwrap_or_else(|| es.mean())
}

/// The imitation DMP: weights imitating the optimal PMP's mean, gains optimised.
pub fn imitation_dmp(task: &ViaPointTask) -> ViaPointDmp {
    let noisy = design_task(task);
    let plan = ViaPointPmp::handset_optimal()
        .plan(&noisy, 0.0, &AicoSettings::default())
        .expect("the hand-set PMP plans on the linear task");
    let dmp = ViaPointDmp::dmp(task);
    let pos: Vec<f64> = plan.mean.iter().map(|x| x[0]).collect();
    let vel: Vec<f64> = plan.mean.iter().map(|x| x[1]).collect();
    let space = ViaPointDmp::space(dmp.constants.basis);
    let weights: Vec<f64> = dmp
        .imitate(&pos, &vel, task.target)
        .iter()
        .enumerate()
        .map(|(j, w)| w.clamp(space.lower[j], space.upper[j]))
        .collect();
    let with_gains = |kp: f64, kv: f64| {
        let mut t = weights.clone();
        t.extend([kp, kv]);
        ViaPointDmp { theta: t }
    };
    let z = minimise(2, DVector::from_element(2, 0.5), 0.05, 600, |z| {
        noisy.expected_cost(&with_gains(100.0 * z[0], 100.0 * z[1]).controller(&noisy, &dmp, false))
    });
    with_gains(100.0 * z[0], 100.0 * z[1])
}

/// The optimal DMP: the imitation DMP with all parameters optimised on the noisy task.
pub fn optimal_dmp(task: &ViaPointTask) -> ViaPointDmp {
    let noisy = design_task(task);
    let start = imitation_dmp(task);
    let dmp = ViaPointDmp::dmp(task);
    let space = ViaPointDmp::space(dmp.constants.basis);
    let n = space.search_dim();
    let z = minimise(n, space.to_unit(&start.theta), 0.05, 30_000, |z| {
        noisy.expected_cost(
            &ViaPointDmp {
                theta: space.from_unit(z),
            }
            .controller(&noisy, &dmp, false),
        )
    });
    ViaPointDmp {
        theta: space.from_unit(&z),
    }
}

/// The names `--policy` accepts besides a file, per method.
pub fn named_policies(method: MethodKind) -> &'static [&'static str] {
    match method {
        MethodKind::Pmp => &["optimal"],
        MethodKind::Dmp => &["optimal", "imitation"],
    }
}

/// The extrinsic cost written as a per-step quadratic cost (possible on this task): the
/// via-point term on position only, the target terms, the control term.
pub fn extrinsic_stage_cost(task: &ViaPointTask) -> ViaPointCost<2, 1> {
    let control = Vector1::new(task.w_control);
    ViaPointCost {
        phases: vec![
            Phase {
                end: (task.via_index - 1) as f64,
                target: Vector2::new(task.via_point, 0.0),
                precision: Vector2::new(task.w_via_point, 0.0),
                control,
            },
            Phase {
                end: (task.horizon - 1) as f64,
                target: Vector2::new(task.target, 0.0),
                precision: Vector2::new(task.w_target_position, task.w_target_velocity),
                control,
            },
        ],
        kappa: 0.0,
        boundary: PhaseBoundary::Rounded,
    }
}

/// The exact optimum of the task: the LQG-optimal controller (planned on the extrinsic
/// cost itself) and its expected cost under the task's noise (`shared/spec`: 639.6
/// without noise, about 1164 with σ = 20).
pub fn optimum(task: &ViaPointTask) -> Result<(LinearFeedback<2, 1>, f64), PlanError> {
    let cost = extrinsic_stage_cost(task);
    let plan = planner::plan(
        &task.plant(),
        &cost,
        &cost.straight_line(&task.start_state()),
        &AicoSettings::default(),
    )?;
    let c = task.expected_cost(&plan.controller);
    Ok((plan.controller, c))
}
