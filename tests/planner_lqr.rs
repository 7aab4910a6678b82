//! The planner is exact on linear-quadratic problems: AICO's controller equals the
//! finite-horizon LQR controller of the same cost, computed here independently by a
//! Riccati recursion on dynamically sized matrices.

use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use pmp::dynamics::{Dynamics, Linearisation};
use pmp::planner::{self, AicoSettings, LinearFeedback, StageCost};
use pmp::primitives::ViaPointPmp;
use pmp::tasks::ViaPointTask;

/// Riccati recursion for `Σ_k x'R_k x - 2 r_k'x + u'H_k u - 2 h_k'u` under
/// `x' = A x + B u + a`; returns `(O_k, o_k)` for every control step.
fn riccati<const NX: usize, const NU: usize>(
    model: &impl Dynamics<NX, NU>,
    cost: &impl StageCost<NX, NU>,
    horizon: usize,
) -> Vec<(DMatrix<f64>, DVector<f64>)> {
    let z = SVector::<f64, NX>::zeros();
    let zu = SVector::<f64, NU>::zeros();
    let lin = model.linearise(&z, &zu);
    let a = DMatrix::from_column_slice(NX, NX, lin.a_mat.as_slice());
    let b = DMatrix::from_column_slice(NX, NU, lin.b_mat.as_slice());
    let off = DVector::from_column_slice(lin.offset(&z, &zu).as_slice());
    let q = cost.quadratise(horizon - 1, &z, None);
    let mut s = DMatrix::from_column_slice(NX, NX, q.r_mat.as_slice());
    let mut sv = DVector::from_column_slice(q.r_vec.as_slice());
    let mut out = vec![];
    for k in (0..horizon - 1).rev() {
        let q = cost.quadratise(k, &z, Some(&zu));
        let (r, rv) = (
            DMatrix::from_column_slice(NX, NX, q.r_mat.as_slice()),
            DVector::from_column_slice(q.r_vec.as_slice()),
        );
        let (h, hv) = (
            DMatrix::from_column_slice(NU, NU, q.h_mat.as_slice()),
            DVector::from_column_slice(q.h_vec.as_slice()),
        );
        let quu = &h + b.transpose() * &s * &b;
        let qux = b.transpose() * &s * &a;
        let qu = &hv + b.transpose() * (&sv - &s * &off);
        let inv = quu.clone().try_inverse().unwrap();
        out.push((-&inv * &qux, &inv * &qu));
        let s_new = &r + a.transpose() * &s * &a - qux.transpose() * &inv * &qux;
        let sv_new = &rv + a.transpose() * (&sv - &s * &off) - qux.transpose() * &inv * &qu;
        s = s_new;
        sv = sv_new;
    }
    out.reverse();
    out
}

fn assert_same<const NX: usize, const NU: usize>(
    got: &LinearFeedback<NX, NU>,
    want: &[(DMatrix<f64>, DVector<f64>)],
) -> f64 {
    assert_eq!(got.len(), want.len());
    let mut worst: f64 = 0.0;
    for (k, (o, ov)) in want.iter().enumerate() {
        let scale_o = o.amax().max(1e-300);
        let scale_v = ov.amax().max(1e-300);
        for i in 0..NU {
            for j in 0..NX {
                worst = worst.max((got.gains[k][(i, j)] - o[(i, j)]).abs() / scale_o);
            }
            worst = worst.max((got.offsets[k][i] - ov[i]).abs() / scale_v);
        }
    }
    assert!(worst < 1e-8, "largest relative difference {worst:e}");
    worst
}

#[test]
fn handset_pmp_controller_is_the_lqr_controller() {
    let task = ViaPointTask::default();
    let pmp = ViaPointPmp::handset_optimal();
    let plan = pmp.plan(&task, 0.0, &AicoSettings::default()).unwrap();
    let want = riccati(&task.plant(), &pmp.cost(&task, 0.0), task.horizon);
    let worst = assert_same(&plan.controller, &want);
    eprintln!("hand-set PMP: largest relative difference to LQR {worst:e}");
    // With a running state weight the cost has a term at every step.
    let plan = pmp.plan(&task, 1e-4, &AicoSettings::default()).unwrap();
    assert_same(
        &plan.controller,
        &riccati(&task.plant(), &pmp.cost(&task, 1e-4), task.horizon),
    );
}

/// A coupled, drifting 3-state, 2-control linear plant with a full quadratic cost.
struct Coupled;

impl Dynamics<3, 2> for Coupled {
    fn dt(&self) -> f64 {
        0.05
    }
    fn step(&self, x: &SVector<f64, 3>, u: &SVector<f64, 2>) -> SVector<f64, 3> {
        let l = self.linearise(x, u);
        l.a_mat * x + l.b_mat * u + SVector::<f64, 3>::new(0.01, -0.02, 0.03)
    }
    fn linearise(&self, x: &SVector<f64, 3>, u: &SVector<f64, 2>) -> Linearisation<3, 2> {
        let a_mat = SMatrix::<f64, 3, 3>::new(1.0, 0.05, 0.0, -0.1, 0.98, 0.05, 0.02, 0.0, 1.01);
        let b_mat = SMatrix::<f64, 3, 2>::new(0.0, 0.01, 0.05, 0.0, 0.02, 0.04);
        let next = a_mat * x + b_mat * u + SVector::<f64, 3>::new(0.01, -0.02, 0.03);
        Linearisation { a_mat, b_mat, next }
    }
    fn is_linear(&self) -> bool {
        true
    }
}

struct FullCost;

impl StageCost<3, 2> for FullCost {
    fn cost(&self, k: usize, x: &SVector<f64, 3>, u: Option<&SVector<f64, 2>>) -> f64 {
        let q = self.quadratise(k, x, u);
        x.dot(&(q.r_mat * x)) - 2.0 * q.r_vec.dot(x)
            + u.map_or(0.0, |u| u.dot(&(q.h_mat * u)) - 2.0 * q.h_vec.dot(u))
    }
    fn quadratise(
        &self,
        k: usize,
        _x: &SVector<f64, 3>,
        _u: Option<&SVector<f64, 2>>,
    ) -> planner::StageQuad<3, 2> {
        let s = 1.0 + (k % 7) as f64;
        planner::StageQuad {
            r_mat: SMatrix::<f64, 3, 3>::new(2.0, 0.5, 0.0, 0.5, 1.0, 0.1, 0.0, 0.1, 3.0) * s,
            r_vec: SVector::<f64, 3>::new(1.0, -0.5, 0.2 * s),
            h_mat: SMatrix::<f64, 2, 2>::new(0.3, 0.05, 0.05, 0.2),
            h_vec: SVector::<f64, 2>::new(0.1, -0.02),
        }
    }
}

#[test]
fn coupled_lq_problem_controller_is_the_lqr_controller() {
    let horizon = 40;
    let init = vec![SVector::<f64, 3>::new(0.5, -1.0, 0.2); horizon];
    let plan = planner::plan(&Coupled, &FullCost, &init, &AicoSettings::default()).unwrap();
    assert_same(&plan.controller, &riccati(&Coupled, &FullCost, horizon));
    // The belief means are the optimal trajectory: the controller's roll-out.
    let (xs, _) = planner::rollout_model(&Coupled, &plan.controller, &init[0]);
    for (a, b) in xs.iter().zip(&plan.mean) {
        assert!((a - b).amax() < 1e-8);
    }
}

#[test]
fn refining_a_plan_on_its_own_grid_rolls_out_its_own_mean() {
    // Factor 1: the refined roll-out is the plan's controller on the plan's model,
    // which follows the planned mean.
    let task = ViaPointTask::default();
    let plan = ViaPointPmp::handset_optimal()
        .plan(&task, 0.0, &AicoSettings::default())
        .unwrap();
    let mut xs = plan.mean.clone();
    let mut us = plan.controls.clone();
    xs.iter_mut().for_each(|x| *x *= 0.0);
    planner::refine(
        &task.plant(),
        &plan.mean[0],
        1,
        &plan.mean,
        &plan.controls,
        &plan.controller,
        |u| u,
        &mut xs,
        &mut us,
    );
    let off = xs
        .iter()
        .zip(&plan.mean)
        .map(|(a, b)| (a - b).amax())
        .fold(0.0, f64::max);
    assert!(off < 1e-9, "{off}");
}
