//! AICO, approximate inference control (Toussaint 2009; paper section 3.5).
//!
//! The cost is turned into a graphical model: a task factor `exp(-l_x(x_t))` per time
//! step, a control prior `exp(-u'H u + 2h'u)` and the (linearised) transition model
//! `x_{t+1} = A_t x_t + a_t + B_t u_t + w`, `w ~ N(0, W)`. The factor 2 between a
//! quadratic cost and a Gaussian log-density is kept honestly: a cost `x'R x` is a
//! Gaussian factor of precision `2R`.
//!
//! With the controls integrated out, forward messages `α_t = N(s_t, S_t)` (moment form),
//! backward messages `β_t = N[v̂_t, V_t^{-1}]` (canonical form) and task messages
//! `ρ_t = N[2r_t, 2R_t]` give the belief `b_t ∝ α_t β_t ρ_t`. Every update is written
//! with `(I + P Q)^{-1}`-type solves, so that neither `A_t` nor a singular `S_t`
//! (the start state is known exactly) nor a singular `Q_t = W + B Ĥ^{-1} B'` (W may be
//! zero) is ever inverted.
//!
//! A sweep is one forward and one backward pass over the whole horizon around the current
//! linearisation point; after it the dynamics and the cost are re-linearised at the new
//! belief means (damped when the sweep raised the cost) until the largest change of a
//! belief mean is below the tolerance. On a linear model with quadratic cost one sweep is
//! exact and the controller is the finite-horizon LQR controller.

use super::linalg::Lu;
use super::{LinearFeedback, Plan, PlanError, StageCost, rollout_model, total_cost};
use crate::dynamics::Dynamics;
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// Settings of the AICO planner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AicoSettings {
    /// The largest number of sweeps (forward plus backward pass).
    pub max_sweeps: usize,
    /// Convergence: the largest change of a belief mean (any state dimension) per sweep.
    pub tolerance: f64,
    /// The planner's own transition noise `W = w I`. Zero makes it exact on LQ problems
    /// (certainty equivalence); the task's noise belongs to the roll-outs, not here
    /// (`shared/spec/algorithms.md`).
    pub transition_noise: f64,
    /// The initial step size of the update of the linearisation point; halved whenever a
    /// sweep raises the intrinsic cost of the controller's roll-out.
    pub step: f64,
    /// The smallest step size damping may reach.
    pub min_step: f64,
}

impl Default for AicoSettings {
    fn default() -> Self {
        Self {
            max_sweeps: 100,
            tolerance: 1e-6,
            transition_noise: 0.0,
            step: 1.0,
            min_step: 1.0 / 64.0,
        }
    }
}

fn diverged(sweep: usize) -> PlanError {
    PlanError::Diverged { sweep }
}

#[inline]
fn sym<const N: usize>(m: SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    (m + m.transpose()) * 0.5
}

/// Plans with AICO: `model` the dynamics, `cost` the per-step cost, `init` the initial
/// linearisation trajectory `x_1 .. x_T` (its first element is the start state).
pub fn plan<D, C, const NX: usize, const NU: usize>(
    model: &D,
    cost: &C,
    init: &[SVector<f64, NX>],
    settings: &AicoSettings,
) -> Result<Plan<NX, NU>, PlanError>
where
    D: Dynamics<NX, NU> + ?Sized,
    C: StageCost<NX, NU> + ?Sized,
{
    let horizon = init.len();
    if horizon < 2 {
        return Err(PlanError::BadProblem(format!(
            "the horizon must hold at least 2 states, not {horizon}"
        )));
    }
    if settings.transition_noise.is_nan()
        || settings.transition_noise < 0.0
        || settings.max_sweeps == 0
    {
        return Err(PlanError::BadProblem(
            "transition noise must be >= 0 and max_sweeps >= 1".into(),
        ));
    }
    let steps = horizon - 1;
    let id_x = SMatrix::<f64, NX, NX>::identity();
    let w = id_x * settings.transition_noise;
    let x1 = init[0];

    // Workspace, allocated once per plan.
    let zx = SVector::<f64, NX>::zeros();
    let zu = SVector::<f64, NU>::zeros();
    let zxx = SMatrix::<f64, NX, NX>::zeros();
    let mut xhat: Vec<SVector<f64, NX>> = init.to_vec();
    let mut uhat: Vec<SVector<f64, NU>> = vec![zu; steps];
    let mut a_mats = vec![zxx; steps];
    let mut b_mats = vec![SMatrix::<f64, NX, NU>::zeros(); steps];
    let mut a_off = vec![zx; steps]; // a_t
    let mut a_bar = vec![zx; steps]; // a_t + B_t ū_t
    let mut q_mats = vec![zxx; steps]; // W + B Ĥ^-1 B'
    let mut h_hat = vec![SMatrix::<f64, NU, NU>::zeros(); steps]; // 2H
    let mut h_lin = vec![zu; steps]; // 2h
    let mut r_hat = vec![zxx; horizon]; // 2R
    let mut r_lin = vec![zx; horizon]; // 2r
    let mut s_mean = vec![zx; horizon];
    let mut s_cov = vec![zxx; horizon];
    let mut v_prec = vec![zxx; horizon];
    let mut v_info = vec![zx; horizon];
    let mut b_mean = vec![zx; horizon];
    let mut b_cov = vec![zxx; horizon];
    let mut b_u = vec![zu; steps];
    let mut controller = LinearFeedback {
        gains: vec![SMatrix::<f64, NU, NX>::zeros(); steps],
        offsets: vec![zu; steps],
    };

    let mut alpha = settings.step;
    let mut best = f64::INFINITY;
    let mut cost_now = f64::INFINITY;
    let mut converged = false;
    let mut sweeps = 0;

    while sweeps < settings.max_sweeps {
        sweeps += 1;

        // Re-linearise the dynamics and the cost around the current point.
        for k in 0..horizon {
            let u = if k < steps { Some(&uhat[k]) } else { None };
            let quad = cost.quadratise(k, &xhat[k], u);
            r_hat[k] = sym(quad.r_mat) * 2.0;
            r_lin[k] = quad.r_vec * 2.0;
            if k < steps {
                let lin = model.linearise(&xhat[k], &uhat[k]);
                let hh = sym(quad.h_mat) * 2.0;
                let chol = hh.cholesky().ok_or(PlanError::NotPositiveDefinite {
                    what: "the control cost H",
                    step: k + 1,
                })?;
                let u_bar = chol.solve(&(quad.h_vec * 2.0));
                let hinv_bt = chol.solve(&lin.b_mat.transpose());
                a_off[k] = lin.offset(&xhat[k], &uhat[k]);
                a_bar[k] = a_off[k] + lin.b_mat * u_bar;
                q_mats[k] = sym(w + lin.b_mat * hinv_bt);
                a_mats[k] = lin.a_mat;
                b_mats[k] = lin.b_mat;
                h_hat[k] = hh;
                h_lin[k] = quad.h_vec * 2.0;
            }
        }

        // Forward messages α_t = N(s_t, S_t); the start state is known: S_1 = 0.
        s_mean[0] = x1;
        s_cov[0] = zxx;
        for k in 0..steps {
            let lu = Lu::new(&(id_x + s_cov[k] * r_hat[k])).ok_or(diverged(sweeps))?;
            let m = lu.solve(&(s_mean[k] + s_cov[k] * r_lin[k]));
            let c = sym(lu.solve(&s_cov[k]));
            s_mean[k + 1] = a_mats[k] * m + a_bar[k];
            s_cov[k + 1] = sym(a_mats[k] * c * a_mats[k].transpose() + q_mats[k]);
        }

        // Backward messages β_t = N[v̂_t, V_t^-1], and the controller from β_{t+1} ρ_{t+1}.
        v_prec[steps] = zxx;
        v_info[steps] = zx;
        for k in (0..steps).rev() {
            let p = v_prec[k + 1] + r_hat[k + 1];
            let pv = v_info[k + 1] + r_lin[k + 1];
            let lu = Lu::new(&(id_x + p * q_mats[k])).ok_or(diverged(sweeps))?;
            let m_mat = sym(lu.solve(&p));
            let m_vec = lu.solve(&pv);
            let (a, b) = (&a_mats[k], &b_mats[k]);
            v_prec[k] = sym(a.transpose() * m_mat * a);
            v_info[k] = a.transpose() * (m_vec - m_mat * a_bar[k]);

            // u_t = argmax of N(u | ū, Ĥ^-1) N(A x + a + B u | P^-1 p, W + P^-1).
            let (mw, mwv) = if settings.transition_noise == 0.0 {
                (p, pv)
            } else {
                let luw = Lu::new(&(id_x + p * w)).ok_or(diverged(sweeps))?;
                (sym(luw.solve(&p)), luw.solve(&pv))
            };
            let bt_mw = b.transpose() * mw;
            let l = sym(h_hat[k] + bt_mw * b);
            let chol = l.cholesky().ok_or(PlanError::NotPositiveDefinite {
                what: "the control posterior precision",
                step: k + 1,
            })?;
            controller.gains[k] = -chol.solve(&(bt_mw * a));
            controller.offsets[k] =
                chol.solve(&(h_lin[k] + b.transpose() * mwv - bt_mw * a_off[k]));
        }

        // Beliefs b_t ∝ α_t β_t ρ_t.
        for k in 0..horizon {
            let lam = v_prec[k] + r_hat[k];
            let info = v_info[k] + r_lin[k];
            let lu = Lu::new(&(id_x + s_cov[k] * lam)).ok_or(diverged(sweeps))?;
            b_mean[k] = lu.solve(&(s_mean[k] + s_cov[k] * info));
            b_cov[k] = sym(lu.solve(&s_cov[k]));
            if k < steps {
                b_u[k] = controller.control(k, &b_mean[k]);
            }
        }

        let finite = b_mean.iter().all(|v| v.iter().all(|x| x.is_finite()))
            && controller
                .gains
                .iter()
                .all(|g| g.iter().all(|x| x.is_finite()))
            && controller
                .offsets
                .iter()
                .all(|o| o.iter().all(|x| x.is_finite()));
        if !finite {
            return Err(PlanError::Diverged { sweep: sweeps });
        }

        let (rx, ru) = rollout_model(model, &controller, &x1);
        cost_now = total_cost(cost, &rx, &ru);
        if !cost_now.is_finite() {
            return Err(PlanError::Diverged { sweep: sweeps });
        }

        let delta = b_mean
            .iter()
            .zip(&xhat)
            .map(|(b, x)| (b - x).amax())
            .fold(0.0, f64::max);
        if model.is_linear() || delta < settings.tolerance {
            converged = true;
            break;
        }
        if cost_now > best {
            alpha = (alpha * 0.5).max(settings.min_step);
        } else {
            best = cost_now;
        }
        for k in 0..horizon {
            let dx = (b_mean[k] - xhat[k]) * alpha;
            xhat[k] += dx;
            if k < steps {
                let du = (b_u[k] - uhat[k]) * alpha;
                uhat[k] += du;
            }
        }
    }

    Ok(Plan {
        controller,
        mean: b_mean,
        covariance: b_cov,
        controls: b_u,
        cost: cost_now,
        sweeps,
        converged,
    })
}
