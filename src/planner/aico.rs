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
use super::{LinearFeedback, Plan, PlanError, StageCost, rollout_model_into, total_cost};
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
    Aico::new(init.len(), settings.clone())?.solve(model, cost, init, init_controls)
}

/// What one sweep's update of the linearisation point decided.
pub enum Step {
    /// Sweep again from the new point.
    Again,
    /// Stop: `true` when converged (a stationary point by the tolerance, or no step of
    /// the line search lowers the cost any more).
    Stop(bool),
}

/// The AICO solver over a fixed horizon: it owns its working memory (allocated once, in
/// [`Aico::new`], and reused by every sweep and every [`Aico::solve`]), and each stage of
/// a sweep is a method: [`Self::linearise`], [`Self::forward`], [`Self::backward`],
/// [`Self::beliefs`], then one of the two updates of the linearisation point
/// ([`Self::rollout_step`], [`Self::belief_step`]).
pub struct Aico<const NX: usize, const NU: usize> {
    settings: AicoSettings,
    horizon: usize,
    /// The linearisation point `x̂_t`, `û_t`.
    xhat: Vec<SVector<f64, NX>>,
    uhat: Vec<SVector<f64, NU>>,
    /// The local model: `A_t`, `B_t`, `a_t`, `a_t + B_t ū_t`, `W + B Ĥ⁻¹ B'`.
    a_mats: Vec<SMatrix<f64, NX, NX>>,
    b_mats: Vec<SMatrix<f64, NX, NU>>,
    a_off: Vec<SVector<f64, NX>>,
    a_bar: Vec<SVector<f64, NX>>,
    q_mats: Vec<SMatrix<f64, NX, NX>>,
    /// The local cost as Gaussian factors: `2H`, `2h`, `2R`, `2r`.
    h_hat: Vec<SMatrix<f64, NU, NU>>,
    h_lin: Vec<SVector<f64, NU>>,
    r_hat: Vec<SMatrix<f64, NX, NX>>,
    r_lin: Vec<SVector<f64, NX>>,
    /// Forward messages `α_t = N(s_t, S_t)` and backward messages `β_t = N[v̂_t, V_t⁻¹]`.
    s_mean: Vec<SVector<f64, NX>>,
    s_cov: Vec<SMatrix<f64, NX, NX>>,
    v_prec: Vec<SMatrix<f64, NX, NX>>,
    v_info: Vec<SVector<f64, NX>>,
    /// Beliefs `b_t ∝ α_t β_t ρ_t` and the controls on their means.
    b_mean: Vec<SVector<f64, NX>>,
    b_cov: Vec<SMatrix<f64, NX, NX>>,
    b_u: Vec<SVector<f64, NU>>,
    /// The controller's roll-out on the model.
    roll_x: Vec<SVector<f64, NX>>,
    roll_u: Vec<SVector<f64, NU>>,
    controller: LinearFeedback<NX, NU>,
    /// The step size of the belief update.
    alpha: f64,
    best: Best<NX, NU>,
}

impl<const NX: usize, const NU: usize> Aico<NX, NU> {
    /// A solver for `horizon` states with `settings`.
    pub fn new(horizon: usize, settings: AicoSettings) -> Result<Self, PlanError> {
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
        let (zx, zu, zxx) = (
            SVector::<f64, NX>::zeros(),
            SVector::<f64, NU>::zeros(),
            SMatrix::<f64, NX, NX>::zeros(),
        );
        Ok(Self {
            alpha: settings.step,
            settings,
            horizon,
            xhat: vec![zx; horizon],
            uhat: vec![zu; steps],
            a_mats: vec![zxx; steps],
            b_mats: vec![SMatrix::zeros(); steps],
            a_off: vec![zx; steps],
            a_bar: vec![zx; steps],
            q_mats: vec![zxx; steps],
            h_hat: vec![SMatrix::zeros(); steps],
            h_lin: vec![zu; steps],
            r_hat: vec![zxx; horizon],
            r_lin: vec![zx; horizon],
            s_mean: vec![zx; horizon],
            s_cov: vec![zxx; horizon],
            v_prec: vec![zxx; horizon],
            v_info: vec![zx; horizon],
            b_mean: vec![zx; horizon],
            b_cov: vec![zxx; horizon],
            b_u: vec![zu; steps],
            roll_x: vec![zx; horizon],
            roll_u: vec![zu; steps],
            controller: LinearFeedback {
                gains: vec![SMatrix::zeros(); steps],
                offsets: vec![zu; steps],
            },
            best: Best::new(horizon),
        })
    }

    fn steps(&self) -> usize {
        self.horizon - 1
    }

    fn w(&self) -> SMatrix<f64, NX, NX> {
        SMatrix::<f64, NX, NX>::identity() * self.settings.transition_noise
    }

    /// Plans from the linearisation point `init` (states) and `init_controls`; sweeps
    /// until converged, [`AicoSettings::max_sweeps`] or a stall, and returns the best
    /// sweep's controller, beliefs and cost.
    pub fn solve<D, C>(
        &mut self,
        model: &D,
        cost: &C,
        init: &[SVector<f64, NX>],
        init_controls: &[SVector<f64, NU>],
    ) -> Result<Plan<NX, NU>, PlanError>
    where
        D: Dynamics<NX, NU> + ?Sized,
        C: StageCost<NX, NU> + ?Sized,
    {
        let horizon = self.horizon;
        if init.len() != horizon {
            return Err(PlanError::BadProblem(format!(
                "{} initial states for a solver of {horizon}",
                init.len()
            )));
        }
        if init_controls.len() != horizon - 1 {
            return Err(PlanError::BadProblem(format!(
                "{} initial controls for {horizon} states (need one fewer)",
                init_controls.len()
            )));
        }
        self.xhat.copy_from_slice(init);
        self.uhat.copy_from_slice(init_controls);
        self.alpha = self.settings.step;
        self.best.cost = f64::INFINITY;
        let x1 = init[0];
        let roll_out =
            self.settings.linearise_on == LinearisationPoint::Rollout && !model.is_linear();
        let mut converged = false;
        let mut sweeps = 0;
        while sweeps < self.settings.max_sweeps {
            sweeps += 1;
            self.linearise(model, cost)?;
            let forward_ok = self.forward(&x1);
            self.backward(sweeps)?;
            let beliefs_ok = self.beliefs(forward_ok);
            if !roll_out && !beliefs_ok {
                return Err(PlanError::Diverged { sweep: sweeps });
            }
            if !self.controller_is_finite() {
                return Err(PlanError::Diverged { sweep: sweeps });
            }
            let step = if roll_out {
                self.rollout_step(model, cost, &x1)
            } else {
                self.belief_step(model, cost, &x1)
            };
            if let Step::Stop(c) = step {
                converged = c;
                break;
            }
        }
        if !self.best.cost.is_finite() {
            return Err(PlanError::Diverged { sweep: sweeps });
        }
        let b = &self.best;
        Ok(Plan {
            controller: b.controller.clone(),
            mean: b.mean.clone(),
            covariance: b.covariance.clone(),
            controls: b.controls.clone(),
            cost: b.cost,
            sweeps,
            converged,
        })
    }

    /// Re-linearises the dynamics and quadratises the cost around `(x̂, û)`.
    pub fn linearise<D, C>(&mut self, model: &D, cost: &C) -> Result<(), PlanError>
    where
        D: Dynamics<NX, NU> + ?Sized,
        C: StageCost<NX, NU> + ?Sized,
    {
        let steps = self.steps();
        let w = self.w();
        for k in 0..self.horizon {
            let u = if k < steps { Some(&self.uhat[k]) } else { None };
            let quad = cost.quadratise(k, &self.xhat[k], u);
            self.r_hat[k] = sym(quad.r_mat) * 2.0;
            self.r_lin[k] = quad.r_vec * 2.0;
            if k < steps {
                let lin = model.linearise(&self.xhat[k], &self.uhat[k]);
                let hh = sym(quad.h_mat) * 2.0;
                let chol = hh.cholesky().ok_or(PlanError::NotPositiveDefinite {
                    what: "the control cost H",
                    step: k + 1,
                })?;
                let u_bar = chol.solve(&(quad.h_vec * 2.0));
                let hinv_bt = chol.solve(&lin.b_mat.transpose());
                self.a_off[k] = lin.offset(&self.xhat[k], &self.uhat[k]);
                self.a_bar[k] = self.a_off[k] + lin.b_mat * u_bar;
                self.q_mats[k] = sym(w + lin.b_mat * hinv_bt);
                self.a_mats[k] = lin.a_mat;
                self.b_mats[k] = lin.b_mat;
                self.h_hat[k] = hh;
                self.h_lin[k] = quad.h_vec * 2.0;
            }
        }
        Ok(())
    }

    /// Forward messages `α_t = N(s_t, S_t)` from the known start state (`S_1 = 0`).
    /// Returns false where they overflow (an unstable plant with cheap controls over a
    /// long horizon); only the belief-linearised variant needs them.
    pub fn forward(&mut self, x1: &SVector<f64, NX>) -> bool {
        let id_x = SMatrix::<f64, NX, NX>::identity();
        self.s_mean[0] = *x1;
        self.s_cov[0] = SMatrix::zeros();
        for k in 0..self.steps() {
            let Some(lu) = Lu::new(&(id_x + self.s_cov[k] * self.r_hat[k])) else {
                return false;
            };
            let m = lu.solve(&(self.s_mean[k] + self.s_cov[k] * self.r_lin[k]));
            let c = sym(lu.solve(&self.s_cov[k]));
            self.s_mean[k + 1] = self.a_mats[k] * m + self.a_bar[k];
            self.s_cov[k + 1] =
                sym(self.a_mats[k] * c * self.a_mats[k].transpose() + self.q_mats[k]);
        }
        true
    }

    /// Backward messages `β_t = N[v̂_t, V_t⁻¹]`, and the controller `u_t = O_t x_t + o_t`
    /// from `β_{t+1} ρ_{t+1}` (the Riccati controller of the local LQG).
    pub fn backward(&mut self, sweep: usize) -> Result<(), PlanError> {
        let id_x = SMatrix::<f64, NX, NX>::identity();
        let w = self.w();
        let steps = self.steps();
        self.v_prec[steps] = SMatrix::zeros();
        self.v_info[steps] = SVector::zeros();
        for k in (0..steps).rev() {
            let p = self.v_prec[k + 1] + self.r_hat[k + 1];
            let pv = self.v_info[k + 1] + self.r_lin[k + 1];
            let lu = Lu::new(&(id_x + p * self.q_mats[k])).ok_or(diverged(sweep))?;
            let m_mat = sym(lu.solve(&p));
            let m_vec = lu.solve(&pv);
            let (a, b) = (&self.a_mats[k], &self.b_mats[k]);
            self.v_prec[k] = sym(a.transpose() * m_mat * a);
            self.v_info[k] = a.transpose() * (m_vec - m_mat * self.a_bar[k]);

            // u_t = argmax of N(u | ū, Ĥ^-1) N(A x + a + B u | P^-1 p, W + P^-1).
            let (mw, mwv) = if self.settings.transition_noise == 0.0 {
                (p, pv)
            } else {
                let luw = Lu::new(&(id_x + p * w)).ok_or(diverged(sweep))?;
                (sym(luw.solve(&p)), luw.solve(&pv))
            };
            let bt_mw = b.transpose() * mw;
            let l = sym(self.h_hat[k] + bt_mw * b);
            let chol = l.cholesky().ok_or(PlanError::NotPositiveDefinite {
                what: "the control posterior precision",
                step: k + 1,
            })?;
            self.controller.gains[k] = -chol.solve(&(bt_mw * a));
            self.controller.offsets[k] =
                chol.solve(&(self.h_lin[k] + b.transpose() * mwv - bt_mw * self.a_off[k]));
        }
        Ok(())
    }

    /// Beliefs `b_t ∝ α_t β_t ρ_t` (NaN from where the forward messages failed); true
    /// when every belief mean is finite.
    pub fn beliefs(&mut self, forward_ok: bool) -> bool {
        let id_x = SMatrix::<f64, NX, NX>::identity();
        let steps = self.steps();
        let mut ok = forward_ok;
        for k in 0..self.horizon {
            if !ok {
                self.b_mean[k] = SVector::from_element(f64::NAN);
                self.b_cov[k] = SMatrix::from_element(f64::NAN);
                continue;
            }
            let lam = self.v_prec[k] + self.r_hat[k];
            let info = self.v_info[k] + self.r_lin[k];
            let Some(lu) = Lu::new(&(id_x + self.s_cov[k] * lam)) else {
                ok = false;
                continue;
            };
            self.b_mean[k] = lu.solve(&(self.s_mean[k] + self.s_cov[k] * info));
            self.b_cov[k] = sym(lu.solve(&self.s_cov[k]));
            if k < steps {
                self.b_u[k] = self.controller.control(k, &self.b_mean[k]);
            }
        }
        ok && self.b_mean.iter().all(|v| v.iter().all(|x| x.is_finite()))
    }

    fn controller_is_finite(&self) -> bool {
        let c = &self.controller;
        c.gains.iter().all(|g| g.iter().all(|x| x.is_finite()))
            && c.offsets.iter().all(|o| o.iter().all(|x| x.is_finite()))
    }

    /// The roll-out update (iLQG-style): a line search on the controller's change,
    /// `u_t = O_t x_t + o_t + (1 - a) (û_t - O_t x̂_t - o_t)` with `a = 1, 1/2, ...`,
    /// rolled out on the model; the first roll-out that lowers the cost becomes the new
    /// linearisation point.
    pub fn rollout_step<D, C>(&mut self, model: &D, cost: &C, x1: &SVector<f64, NX>) -> Step
    where
        D: Dynamics<NX, NU> + ?Sized,
        C: StageCost<NX, NU> + ?Sized,
    {
        let steps = self.steps();
        let mut a = 1.0;
        let mut accepted = None;
        while a >= self.settings.min_step {
            let mut x = *x1;
            let mut c = 0.0;
            for k in 0..steps {
                let nominal = self.controller.control(k, &self.xhat[k]);
                let u = self.controller.control(k, &x) + (self.uhat[k] - nominal) * (1.0 - a);
                c += cost.cost(k, &x, Some(&u));
                self.roll_u[k] = u;
                self.roll_x[k] = x;
                x = model.step(&x, &u);
            }
            self.roll_x[steps] = x;
            c += cost.cost(steps, &x, None);
            if c.is_finite() && c < self.best.cost {
                accepted = Some(c);
                break;
            }
            a *= 0.5;
        }
        let Some(c) = accepted else {
            // No step lowers the cost: the best controller is a local optimum.
            return Step::Stop(self.best.cost.is_finite());
        };
        let change = self
            .roll_x
            .iter()
            .zip(&self.xhat)
            .map(|(r, x)| (r - x).amax())
            .fold(0.0, f64::max);
        // The offsets of a partial step are folded into the stored controller.
        if a < 1.0 {
            for k in 0..steps {
                let nominal = self.controller.control(k, &self.xhat[k]);
                let shift = (self.uhat[k] - nominal) * (1.0 - a);
                self.controller.offsets[k] += shift;
            }
        }
        self.best.keep(
            &self.controller,
            &self.roll_x,
            &self.b_cov,
            &self.roll_u,
            &self.roll_x,
            &self.roll_u,
            c,
        );
        self.xhat.copy_from_slice(&self.roll_x);
        self.uhat.copy_from_slice(&self.roll_u);
        if change < self.settings.tolerance {
            Step::Stop(true)
        } else {
            Step::Again
        }
    }

    /// Toussaint's update: re-linearise on the belief means, damped. After a sweep that
    /// lowered the cost of the controller's roll-out, step from the current point towards
    /// its beliefs (the step doubling, up to [`AicoSettings::step`]); after one that did
    /// not, go back to the best sweep's point and take half the step towards its beliefs.
    pub fn belief_step<D, C>(&mut self, model: &D, cost: &C, x1: &SVector<f64, NX>) -> Step
    where
        D: Dynamics<NX, NU> + ?Sized,
        C: StageCost<NX, NU> + ?Sized,
    {
        let horizon = self.horizon;
        rollout_model_into(
            model,
            &self.controller,
            x1,
            &mut self.roll_x,
            &mut self.roll_u,
        );
        let mut cost_now = total_cost(cost, &self.roll_x, &self.roll_u);
        if !cost_now.is_finite() {
            // The controller's roll-out on the model blew up: a bad sweep, not a failed
            // plan; damping takes a smaller step from here.
            cost_now = f64::INFINITY;
        }
        let delta = self
            .b_mean
            .iter()
            .zip(&self.xhat)
            .map(|(b, x)| (b - x).amax())
            .fold(0.0, f64::max);
        let improved = cost_now < self.best.cost;
        if improved {
            self.best.keep(
                &self.controller,
                &self.b_mean,
                &self.b_cov,
                &self.b_u,
                &self.xhat,
                &self.uhat,
                cost_now,
            );
        }
        if model.is_linear() || (improved && delta < self.settings.tolerance) {
            return Step::Stop(true);
        }
        if improved {
            self.alpha = (self.alpha * 2.0).min(self.settings.step);
        } else {
            self.alpha *= 0.5;
            if self.alpha < self.settings.min_step {
                return Step::Stop(false);
            }
            self.xhat.copy_from_slice(&self.best.xhat);
            self.uhat.copy_from_slice(&self.best.uhat);
        }
        let alpha = self.alpha;
        for k in 0..horizon {
            let (tx, tu) = if improved {
                (self.b_mean[k], self.b_u.get(k).copied())
            } else {
                (self.best.mean[k], self.best.controls.get(k).copied())
            };
            let dx = (tx - self.xhat[k]) * alpha;
            self.xhat[k] += dx;
            if let Some(tu) = tu {
                let du = (tu - self.uhat[k]) * alpha;
                self.uhat[k] += du;
            }
        }
        Step::Again
    }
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
