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
    /// Where the dynamics and the cost are re-linearised after a sweep.
    pub linearise_on: LinearisationPoint,
}

/// Where AICO re-linearises after a sweep.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LinearisationPoint {
    /// The belief means (Toussaint's AICO), damped by a step towards them.
    Beliefs,
    /// The roll-out of the new controller on the model, with a line search on the
    /// controller's change (as iLQG does): every linearisation point is a trajectory
    /// the model can follow, which keeps strongly unstable plants (the balancing robot)
    /// from being linearised far from anything reachable.
    Rollout,
}

impl Default for AicoSettings {
    fn default() -> Self {
        Self {
            max_sweeps: 100,
            tolerance: 1e-6,
            transition_noise: 0.0,
            step: 1.0,
            min_step: 1.0 / 64.0,
            linearise_on: LinearisationPoint::Beliefs,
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
/// linearisation trajectory `x_1 .. x_T` (its first element is the start state), with
/// zero nominal controls.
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
    let controls = vec![SVector::<f64, NU>::zeros(); init.len().saturating_sub(1)];
    plan_around(model, cost, init, &controls, settings)
}

/// [`plan`] from a full first linearisation point: states `x_1 .. x_T` and nominal
/// controls `u_1 .. u_{T-1}` (e.g. the torques that hold a posture against gravity).
pub fn plan_around<D, C, const NX: usize, const NU: usize>(
    model: &D,
    cost: &C,
    init: &[SVector<f64, NX>],
    init_controls: &[SVector<f64, NU>],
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
    if init_controls.len() != horizon - 1 {
        return Err(PlanError::BadProblem(format!(
            "{} initial controls for {horizon} states (need one fewer)",
            init_controls.len()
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
    let mut uhat: Vec<SVector<f64, NU>> = init_controls.to_vec();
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
    let mut roll_x = vec![zx; horizon];
    let mut roll_u = vec![zu; steps];
    let mut controller = LinearFeedback {
        gains: vec![SMatrix::<f64, NU, NX>::zeros(); steps],
        offsets: vec![zu; steps],
    };

    let mut alpha = settings.step;
    let mut best = Best::new(horizon);
    let mut cost_now;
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
        // On an unstable plant with cheap controls the forward covariances can overflow
        // over a long horizon; only the belief-linearised variant needs them.
        let mut forward_ok = true;
        for k in 0..steps {
            let Some(lu) = Lu::new(&(id_x + s_cov[k] * r_hat[k])) else {
                forward_ok = false;
                break;
            };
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
        let mut beliefs_ok = forward_ok;
        for k in 0..horizon {
            if !beliefs_ok {
                b_mean[k] = SVector::from_element(f64::NAN);
                b_cov[k] = SMatrix::from_element(f64::NAN);
                continue;
            }
            let lam = v_prec[k] + r_hat[k];
            let info = v_info[k] + r_lin[k];
            let Some(lu) = Lu::new(&(id_x + s_cov[k] * lam)) else {
                beliefs_ok = false;
                continue;
            };
            b_mean[k] = lu.solve(&(s_mean[k] + s_cov[k] * info));
            b_cov[k] = sym(lu.solve(&s_cov[k]));
            if k < steps {
                b_u[k] = controller.control(k, &b_mean[k]);
            }
        }
        beliefs_ok = beliefs_ok && b_mean.iter().all(|v| v.iter().all(|x| x.is_finite()));
        let needs_beliefs =
            settings.linearise_on == LinearisationPoint::Beliefs || model.is_linear();
        if needs_beliefs && !beliefs_ok {
            return Err(PlanError::Diverged { sweep: sweeps });
        }

        let finite = controller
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

        if settings.linearise_on == LinearisationPoint::Rollout && !model.is_linear() {
            // Line search: u_t = O_t x_t + o_t + (1 - a) (û_t - O_t x̂_t - o_t), a = 1, 1/2, ...
            let mut a = 1.0;
            let mut accepted = None;
            while a >= settings.min_step {
                let mut x = x1;
                let mut c = 0.0;
                for k in 0..steps {
                    let nominal = controller.control(k, &xhat[k]);
                    let u = controller.control(k, &x) + (uhat[k] - nominal) * (1.0 - a);
                    c += cost.cost(k, &x, Some(&u));
                    roll_u[k] = u;
                    roll_x[k] = x;
                    x = model.step(&x, &u);
                }
                roll_x[steps] = x;
                c += cost.cost(steps, &x, None);
                if c.is_finite() && c < best.cost {
                    accepted = Some(c);
                    break;
                }
                a *= 0.5;
            }
            let Some(c) = accepted else {
                // No step lowers the cost: the best controller is a local optimum.
                converged = best.cost.is_finite();
                break;
            };
            let change = roll_x
                .iter()
                .zip(&xhat)
                .map(|(r, x)| (r - x).amax())
                .fold(0.0, f64::max);
            // The offsets of a partial step are folded into the stored controller.
            if a < 1.0 {
                for k in 0..steps {
                    let nominal = controller.control(k, &xhat[k]);
                    let shift = (uhat[k] - nominal) * (1.0 - a);
                    controller.offsets[k] += shift;
                }
            }
            best.keep(&controller, &roll_x, &b_cov, &roll_u, &roll_x, &roll_u, c);
            xhat.copy_from_slice(&roll_x);
            uhat.copy_from_slice(&roll_u);
            if change < settings.tolerance {
                converged = true;
                break;
            }
            continue;
        }

        let (rx, ru) = rollout_model(model, &controller, &x1);
        cost_now = total_cost(cost, &rx, &ru);
        if !cost_now.is_finite() {
            // The controller's roll-out on the model blew up: a bad sweep, not a failed
            // plan; damping takes a smaller step from here.
            cost_now = f64::INFINITY;
        }

        let delta = b_mean
            .iter()
            .zip(&xhat)
            .map(|(b, x)| (b - x).amax())
            .fold(0.0, f64::max);
        let improved = cost_now < best.cost;
        if improved {
            best.keep(&controller, &b_mean, &b_cov, &b_u, &xhat, &uhat, cost_now);
        }
        if model.is_linear() || (improved && delta < settings.tolerance) {
            converged = true;
            break;
        }
        // Damping (a line search on the linearisation point): after a sweep that lowered
        // the cost, step from the current point towards its beliefs; after one that did
        // not, go back to the best sweep's point and take a shorter step towards its
        // beliefs.
        if improved {
            alpha = (alpha * 2.0).min(settings.step);
        } else {
            alpha *= 0.5;
            if alpha < settings.min_step {
                break;
            }
            xhat.copy_from_slice(&best.xhat);
            uhat.copy_from_slice(&best.uhat);
        }
        let (target_x, target_u) = if improved {
            (&b_mean, &b_u)
        } else {
            (&best.mean, &best.controls)
        };
        for k in 0..horizon {
            let dx = (target_x[k] - xhat[k]) * alpha;
            xhat[k] += dx;
            if k < steps {
                let du = (target_u[k] - uhat[k]) * alpha;
                uhat[k] += du;
            }
        }
    }

    if !best.cost.is_finite() {
        return Err(PlanError::Diverged { sweep: sweeps });
    }
    Ok(Plan {
        controller: best.controller,
        mean: best.mean,
        covariance: best.covariance,
        controls: best.controls,
        cost: best.cost,
        sweeps,
        converged,
    })
}

/// The best sweep so far: its outputs and the linearisation point that produced them.
struct Best<const NX: usize, const NU: usize> {
    controller: LinearFeedback<NX, NU>,
    mean: Vec<SVector<f64, NX>>,
    covariance: Vec<SMatrix<f64, NX, NX>>,
    controls: Vec<SVector<f64, NU>>,
    xhat: Vec<SVector<f64, NX>>,
    uhat: Vec<SVector<f64, NU>>,
    cost: f64,
}

impl<const NX: usize, const NU: usize> Best<NX, NU> {
    fn new(horizon: usize) -> Self {
        let steps = horizon - 1;
        Self {
            controller: LinearFeedback {
                gains: vec![SMatrix::zeros(); steps],
                offsets: vec![SVector::zeros(); steps],
            },
            mean: vec![SVector::zeros(); horizon],
            covariance: vec![SMatrix::zeros(); horizon],
            controls: vec![SVector::zeros(); steps],
            xhat: vec![SVector::zeros(); horizon],
            uhat: vec![SVector::zeros(); steps],
            cost: f64::INFINITY,
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn keep(
        &mut self,
        controller: &LinearFeedback<NX, NU>,
        mean: &[SVector<f64, NX>],
        covariance: &[SMatrix<f64, NX, NX>],
        controls: &[SVector<f64, NU>],
        xhat: &[SVector<f64, NX>],
        uhat: &[SVector<f64, NU>],
        cost: f64,
    ) {
        self.controller.gains.copy_from_slice(&controller.gains);
        self.controller.offsets.copy_from_slice(&controller.offsets);
        self.mean.copy_from_slice(mean);
        self.covariance.copy_from_slice(covariance);
        self.controls.copy_from_slice(controls);
        self.xhat.copy_from_slice(xhat);
        self.uhat.copy_from_slice(uhat);
        self.cost = cost;
    }
}
