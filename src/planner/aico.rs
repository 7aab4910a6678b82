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

use super::{LinearFeedback, Plan, PlanError, StageCost, rollout_model_into, total_cost};
use crate::dynamics::Dynamics;
use crate::linalg::{Cholesky, Lu, mul, tr_mul};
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
    /// Roll-out mode's stopping rule: converged when the decrease of the cost that the
    /// backward pass expects of a full step is below `stop` times the cost (a stationary
    /// point of the planner's own cost: with the controls' box, of the projected gradient).
    pub stop: f64,
    /// Whether to compute the belief covariances of the plan (roll-out mode computes them
    /// once, after the last sweep; learning, which needs only the controller, skips them).
    pub covariance: bool,
    /// Coarse to fine ([`crate::planner::coarse`]): a plan from a start the model cannot
    /// follow first solves the problem on a grid this many times coarser (1, the default:
    /// not). Read by the pipelines that plan from such a start (the balancing PMP's);
    /// README, "Speed", has what it saves and where it does not pay.
    pub coarse: usize,
    /// Roll-out mode: a step whose point `(x̂_t, û_t)` has moved by at most this much
    /// since the model was linearised there (in the max norm, relative to 1 + the
    /// point's) keeps that linearisation's Jacobians, with its offset and gap taken at
    /// the new point; the cost is quadratised anew. 0, the default: only a point that has
    /// not moved keeps its linearisation (the same numbers as linearising it again).
    /// README, "Speed", has what it saves and what it changes.
    #[serde(skip_serializing_if = "is_zero")]
    pub reuse_linearisation: f64,
    /// Short first ([`crate::planner::prefix`]): a plan from a start the model cannot
    /// follow first solves the problem over its first this many states, the last of them
    /// paying the final cost (0, the default: not). Read by the pipelines that plan from
    /// such a start (the balancing PMP's); README, "Speed", has what it saves.
    #[serde(skip_serializing_if = "is_zero")]
    pub short_first: usize,
}

fn is_zero<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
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
    /// from being linearised far from anything reachable. With zero transition noise the
    /// backward message is then the Riccati cost-to-go of the local LQ problem, computed
    /// in that form (`Aico::riccati`: 4×4 solves for 4 controls, box-constrained
    /// controls as in Box-DDP); forward messages are needed only for the covariances.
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
            stop: 1e-9,
            covariance: true,
            coarse: 1,
            reuse_linearisation: 0.0,
            short_first: 0,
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

/// The AICO solver over a fixed horizon: it owns its working memory (made in
/// [`Aico::new`], from a dropped solver's on the same thread where there is one, and
/// reused by every sweep and every [`Aico::solve`]), and each stage of
/// a sweep is a method: [`Self::linearise`], [`Self::forward`], [`Self::backward`],
/// [`Self::beliefs`], then one of the two updates of the linearisation point
/// (the roll-out mode's line search, `Aico::line_search`, or [`Self::belief_step`]).
pub struct Aico<const NX: usize, const NU: usize> {
    settings: AicoSettings,
    horizon: usize,
    /// The controls' box (roll-out mode).
    bounds: Option<(SVector<f64, NU>, SVector<f64, NU>)>,
    /// The step size of the belief update.
    alpha: f64,
    m: Memory<NX, NU>,
}

/// A solver's working memory for one horizon. A dropped solver leaves it to the next
/// solver of the same shape on its thread ([`pool`]), cleared to zeros as if new, so that
/// no solve can read an earlier one's numbers. (A plan of the robot needs about 3 MB;
/// fresh allocations of it cost page faults on every plan.) Its default holds nothing.
#[derive(Default)]
struct Memory<const NX: usize, const NU: usize> {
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
    /// Roll-out mode: the gaps `f(x̂_t, û_t) − x̂_{t+1}` of a first linearisation point
    /// the model cannot follow, and the feed-forward steps `k_t`.
    gaps: Vec<SVector<f64, NX>>,
    kff: Vec<SVector<f64, NU>>,
    /// True when `a_mats`, `b_mats`, `a_off` and `gaps` are the model's linearisation at
    /// the current point `(x̂, û)` (roll-out mode), which [`Aico::resolve`] keeps.
    linearised: bool,
    /// Roll-out mode, per step: the point `(x, u)` where the model's linearisation in
    /// `a_mats` and `b_mats` was made and the step it predicted, while `made` (cleared by
    /// every [`Aico::solve`], since its model may be another).
    made_x: Vec<SVector<f64, NX>>,
    made_u: Vec<SVector<f64, NU>>,
    made_next: Vec<SVector<f64, NX>>,
    made: Vec<bool>,
    best: Best<NX, NU>,
}

impl<const NX: usize, const NU: usize> Memory<NX, NU> {
    /// Zeros for `horizon` states, in a kept memory of the thread's where there is one
    /// (one large enough first: re-planning shortens the horizon plan by plan).
    fn for_horizon(horizon: usize) -> Self {
        let mut m = pool::take(|m: &Self| m.xhat.capacity() >= horizon)
            .or_else(|| pool::take(|_: &Self| true))
            .unwrap_or_default();
        m.resize(horizon);
        m
    }

    /// Every buffer `horizon` (states) or `horizon − 1` (steps) long and all zeros, as a
    /// new solver's: nothing of an earlier solve can be read.
    fn resize(&mut self, horizon: usize) {
        let steps = horizon - 1;
        zeros(&mut self.xhat, horizon);
        zeros(&mut self.uhat, steps);
        zeros(&mut self.a_mats, steps);
        zeros(&mut self.b_mats, steps);
        zeros(&mut self.a_off, steps);
        zeros(&mut self.a_bar, steps);
        zeros(&mut self.q_mats, steps);
        zeros(&mut self.h_hat, steps);
        zeros(&mut self.h_lin, steps);
        zeros(&mut self.r_hat, horizon);
        zeros(&mut self.r_lin, horizon);
        zeros(&mut self.s_mean, horizon);
        zeros(&mut self.s_cov, horizon);
        zeros(&mut self.v_prec, horizon);
        zeros(&mut self.v_info, horizon);
        zeros(&mut self.b_mean, horizon);
        zeros(&mut self.b_cov, horizon);
        zeros(&mut self.b_u, steps);
        zeros(&mut self.roll_x, horizon);
        zeros(&mut self.roll_u, steps);
        zeros(&mut self.controller.gains, steps);
        zeros(&mut self.controller.offsets, steps);
        zeros(&mut self.gaps, steps);
        zeros(&mut self.kff, steps);
        self.linearised = false;
        zeros(&mut self.made_x, steps);
        zeros(&mut self.made_u, steps);
        zeros(&mut self.made_next, steps);
        self.made.clear();
        self.made.resize(steps, false);
        self.best.resize(horizon);
    }
}

/// `v` as `n` zero matrices, reusing its allocation.
fn zeros<const R: usize, const C: usize>(v: &mut Vec<SMatrix<f64, R, C>>, n: usize) {
    v.clear();
    v.resize(n, SMatrix::zeros());
}

impl<const NX: usize, const NU: usize> Drop for Aico<NX, NU> {
    fn drop(&mut self) {
        pool::give(std::mem::take(&mut self.m));
    }
}

/// Each thread's working memory of dropped solvers, for the next solver of its shape.
mod pool {
    use std::any::Any;
    use std::cell::RefCell;

    /// At most this many memories are kept per thread (a plan of the robot holds two
    /// solvers at once: the soft and the hard stage).
    const KEEP: usize = 4;

    thread_local! {
        static FREE: RefCell<Vec<Box<dyn Any>>> = const { RefCell::new(Vec::new()) };
    }

    /// A kept memory of type `T` for which `fits` holds, if any.
    pub(super) fn take<T: 'static>(fits: impl Fn(&T) -> bool) -> Option<T> {
        FREE.try_with(|free| {
            let mut free = free.borrow_mut();
            let i = free
                .iter()
                .position(|b| b.downcast_ref::<T>().is_some_and(&fits))?;
            free.swap_remove(i).downcast::<T>().ok().map(|b| *b)
        })
        .ok()
        .flatten()
    }

    /// Keeps `memory` for a later [`take`] on this thread (the oldest goes when full).
    pub(super) fn give<T: 'static>(memory: T) {
        let _ = FREE.try_with(|free| {
            let mut free = free.borrow_mut();
            if free.len() == KEEP {
                free.remove(0);
            }
            free.push(Box::new(memory));
        });
    }
}

/// An error unless `settings` can plan: transition noise `>= 0`, at least one sweep.
fn check_settings(settings: &AicoSettings) -> Result<(), PlanError> {
    if settings.transition_noise.is_nan()
        || settings.transition_noise < 0.0
        || settings.max_sweeps == 0
    {
        return Err(PlanError::BadProblem(
            "transition noise must be >= 0 and max_sweeps >= 1".into(),
        ));
    }
    if !(0.0..=1.0).contains(&settings.reuse_linearisation) {
        return Err(PlanError::BadProblem(format!(
            "reuse_linearisation must be in [0, 1], not {}",
            settings.reuse_linearisation
        )));
    }
    Ok(())
}

/// An error unless `lo <= hi` and `settings` plan in roll-out mode, as hard bounds need.
fn check_bounds<const NU: usize>(
    settings: &AicoSettings,
    lo: &SVector<f64, NU>,
    hi: &SVector<f64, NU>,
) -> Result<(), PlanError> {
    if (0..NU).any(|i| lo[i].is_nan() || hi[i].is_nan() || lo[i] > hi[i]) {
        return Err(PlanError::BadProblem(format!(
            "control bounds must satisfy lo <= hi, not {lo:?} and {hi:?}"
        )));
    }
    if settings.linearise_on != LinearisationPoint::Rollout {
        return Err(PlanError::BadProblem(
            "hard control bounds need the roll-out linearisation".into(),
        ));
    }
    Ok(())
}

/// What one Riccati pass returns: the decrease of the cost a full step is expected to
/// give, `−(Σ k'Q_u + ½ Σ k'Q_uu k)`.
struct Expected(f64);

impl<const NX: usize, const NU: usize> Aico<NX, NU> {
    /// A solver for `horizon` states with `settings`.
    pub fn new(horizon: usize, settings: AicoSettings) -> Result<Self, PlanError> {
        if horizon < 2 {
            return Err(PlanError::BadProblem(format!(
                "the horizon must hold at least 2 states, not {horizon}"
            )));
        }
        check_settings(&settings)?;
        Ok(Self {
            alpha: settings.step,
            settings,
            horizon,
            bounds: None,
            m: Memory::for_horizon(horizon),
        })
    }

    /// Hard bounds `lo ≤ u_t ≤ hi` on every control (roll-out mode only): the backward
    /// pass solves a box QP for each step's control and feeds back only the free
    /// components (Box-DDP, Tassa, Mansard and Todorov 2014); the forward pass clamps.
    pub fn with_control_bounds(
        mut self,
        lo: SVector<f64, NU>,
        hi: SVector<f64, NU>,
    ) -> Result<Self, PlanError> {
        check_bounds(&self.settings, &lo, &hi)?;
        self.bounds = Some((lo, hi));
        Ok(self)
    }

    /// Plans again from the point `(x̂, û)` the last [`Self::solve`] ended at (in roll-out
    /// mode its plan's `mean` and `controls`), with new `settings`, control `bounds` and
    /// `cost` (a staged plan: soft torque limits first, then hard ones): the same plan as a
    /// new solver's `solve` from there, without linearising the model again where the
    /// point is the same (a change of cost or bounds leaves the model's linearisation).
    /// `model` must be the one the last solve planned on.
    pub fn resolve<D, C>(
        &mut self,
        settings: AicoSettings,
        bounds: Option<(SVector<f64, NU>, SVector<f64, NU>)>,
        model: &D,
        cost: &C,
    ) -> Result<Plan<NX, NU>, PlanError>
    where
        D: Dynamics<NX, NU> + ?Sized,
        C: StageCost<NX, NU> + ?Sized,
    {
        check_settings(&settings)?;
        if let Some((lo, hi)) = &bounds {
            check_bounds(&settings, lo, hi)?;
        }
        self.settings = settings;
        self.bounds = bounds;
        if self.settings.linearise_on != LinearisationPoint::Rollout
            || model.is_linear()
            || !self.m.linearised
        {
            let (init, controls) = (self.m.xhat.clone(), self.m.uhat.clone());
            return self.solve(model, cost, &init, &controls);
        }
        // As a new solver: no step yet, no feed-forward steps to start the box QPs from.
        self.alpha = self.settings.step;
        self.m.best.cost = f64::INFINITY;
        self.m.kff.fill(SVector::zeros());
        let x1 = self.m.xhat[0];
        self.solve_rollout(model, cost, &x1, true)
    }

    fn clamp(&self, u: SVector<f64, NU>) -> SVector<f64, NU> {
        match &self.bounds {
            Some((lo, hi)) => SVector::from_fn(|i, _| u[i].clamp(lo[i], hi[i])),
            None => u,
        }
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
        self.m.xhat.copy_from_slice(init);
        self.m.uhat.copy_from_slice(init_controls);
        self.m.linearised = false;
        self.m.made.fill(false);
        self.alpha = self.settings.step;
        self.m.best.cost = f64::INFINITY;
        let x1 = init[0];
        if self.settings.linearise_on == LinearisationPoint::Rollout && !model.is_linear() {
            return self.solve_rollout(model, cost, &x1, false);
        }
        let mut converged = false;
        let mut sweeps = 0;
        while sweeps < self.settings.max_sweeps {
            sweeps += 1;
            self.linearise(model, cost, true)?;
            let forward_ok = self.forward(&x1);
            self.backward(sweeps)?;
            if !self.beliefs(forward_ok) || !self.controller_is_finite() {
                return Err(PlanError::Diverged { sweep: sweeps });
            }
            if let Step::Stop(c) = self.belief_step(model, cost, &x1) {
                converged = c;
                break;
            }
        }
        // The belief update moved the point after its last linearisation.
        self.m.linearised = false;
        if !self.m.best.cost.is_finite() {
            return Err(PlanError::Diverged { sweep: sweeps });
        }
        let b = &self.m.best;
        Ok(Plan {
            controller: b.controller.clone(),
            mean: b.mean.clone(),
            covariance: b.covariance.clone(),
            controls: b.controls.clone(),
            cost: b.cost,
            sweeps,
            converged,
            expected_decrease: f64::NAN,
        })
    }

    /// Roll-out mode: sweeps of linearisation, a Riccati pass and a line search on
    /// roll-outs of the new controller, until the expected decrease of a full step is
    /// below [`AicoSettings::stop`] (relative to the cost), or no step lowers the cost
    /// under the largest regularisation. With `reuse` (from [`Self::resolve`]), the point
    /// is the last solve's final one, a roll-out of the model linearised there.
    fn solve_rollout<D, C>(
        &mut self,
        model: &D,
        cost: &C,
        x1: &SVector<f64, NX>,
        reuse: bool,
    ) -> Result<Plan<NX, NU>, PlanError>
    where
        D: Dynamics<NX, NU> + ?Sized,
        C: StageCost<NX, NU> + ?Sized,
    {
        const MU_MAX: f64 = 1e8;
        let steps = self.steps();
        let mut unchanged = true;
        for k in 0..steps {
            let u = self.clamp(self.m.uhat[k]);
            unchanged &= u == self.m.uhat[k];
            self.m.uhat[k] = u;
        }
        // A first point the model follows is a roll-out already: its cost is comparable.
        // (The last solve's final point, unclamped, is one: it passed this test there.)
        let mut feasible = (reuse && unchanged)
            || (0..steps).all(|k| {
                (model.step_at(k, &self.m.xhat[k], &self.m.uhat[k]) - self.m.xhat[k + 1]).amax()
                    <= 1e-12 * (1.0 + self.m.xhat[k + 1].amax())
            });
        let mut j_now = if feasible {
            total_cost(cost, &self.m.xhat, &self.m.uhat)
        } else {
            f64::INFINITY
        };
        let mut mu = 0.0;
        let mut sweeps = 0;
        let mut converged = false;
        let mut expected = f64::NAN;
        // A sweep after a failed line search or backward pass is at the same point: its
        // linearisation is the one already made (only `mu` changed).
        let mut moved = true;
        while sweeps < self.settings.max_sweeps {
            sweeps += 1;
            if moved {
                self.linearise_keeping(model, cost, false)?;
                moved = false;
            }
            let Some(Expected(e)) = self.riccati(mu) else {
                mu = (mu * 10.0).max(1e-6);
                if mu > MU_MAX {
                    return Err(PlanError::NotPositiveDefinite {
                        what: "the control Hessian Q_uu",
                        step: 0,
                    });
                }
                continue;
            };
            expected = e / j_now.abs().max(f64::MIN_POSITIVE);
            if !self.controller_is_finite() {
                return Err(diverged(sweeps));
            }
            if feasible && expected <= self.settings.stop {
                converged = true;
                break;
            }
            if sweeps == self.settings.max_sweeps {
                break;
            }
            match self.line_search(model, cost, x1, j_now) {
                Some(j) => {
                    j_now = j;
                    feasible = true;
                    moved = true;
                    mu = if mu <= 1e-6 { 0.0 } else { mu / 10.0 };
                }
                None if !feasible => return Err(diverged(sweeps)),
                None => {
                    mu = (mu * 10.0).max(1e-6);
                    if mu > MU_MAX {
                        break;
                    }
                }
            }
        }
        if !feasible || !j_now.is_finite() {
            return Err(diverged(sweeps));
        }
        // The feedback of the least regularised backward pass at the final point (where
        // the last sweep linearised): a line search that kept failing leaves `mu` large,
        // and its gains near zero, an open-loop controller.
        if mu > 0.0 {
            let mut m = 0.0;
            while self.riccati(m).is_none() {
                m = (m * 10.0).max(1e-6);
                if m > mu {
                    break;
                }
            }
            if !self.controller_is_finite() {
                return Err(diverged(sweeps));
            }
        }
        // The controller around the final point: u_t = û_t + K_t (x_t − x̂_t).
        for k in 0..steps {
            let gain = self.m.controller.gains[k];
            self.m.controller.offsets[k] = self.m.uhat[k] - gain * self.m.xhat[k];
        }
        let covariance = if self.settings.covariance {
            self.covariances()
        } else {
            vec![SMatrix::from_element(f64::NAN); self.horizon]
        };
        Ok(Plan {
            controller: self.m.controller.clone(),
            mean: self.m.xhat.clone(),
            covariance,
            controls: self.m.uhat.clone(),
            cost: j_now,
            sweeps,
            converged,
            expected_decrease: expected,
        })
    }

    /// The Riccati form of the backward message at zero transition noise: the local LQ
    /// problem's cost-to-go `V_t` (gradient and Hessian, kept in `v_info`, `v_prec`), the
    /// feed-forward steps `k_t` and the gains `O_t = K_t` (only the free components of a
    /// box-bound control are fed back). `Q_uu` is regularised by `mu` times its diagonal
    /// (Levenberg-Marquardt). `None` when a `Q_uu` is not positive definite.
    fn riccati(&mut self, mu: f64) -> Option<Expected> {
        let steps = self.steps();
        let t = steps;
        self.m.v_prec[t] = self.m.r_hat[t];
        self.m.v_info[t] = self.m.r_hat[t] * self.m.xhat[t] - self.m.r_lin[t];
        let (mut d1, mut d2) = (0.0, 0.0);
        for k in (0..steps).rev() {
            let (a, b) = (&self.m.a_mats[k], &self.m.b_mats[k]);
            let (at, bt) = (a.transpose(), b.transpose());
            let vxx = &self.m.v_prec[k + 1];
            // The cost-to-go's gradient where the model lands, across a gap.
            let vx = self.m.v_info[k + 1] + mul(vxx, &self.m.gaps[k]);
            let qx = mul(&self.m.r_hat[k], &self.m.xhat[k]) - self.m.r_lin[k] + mul(&at, &vx);
            let qu = mul(&self.m.h_hat[k], &self.m.uhat[k]) - self.m.h_lin[k] + mul(&bt, &vx);
            let vb = mul(vxx, b);
            let va = mul(vxx, a);
            let mut quu = sym(self.m.h_hat[k] + mul(&bt, &vb));
            for i in 0..NU {
                quu[(i, i)] *= 1.0 + mu;
            }
            let qux = tr_mul(&vb, a);
            let qxx = self.m.r_hat[k] + mul(&at, &va);
            let (kff, gain) = match &self.bounds {
                None => {
                    let chol = Cholesky::new(&quu)?;
                    (-chol.solve(&qu), -chol.solve(&qux))
                }
                Some((lo, hi)) => {
                    let qp = super::box_qp::box_qp(
                        &quu,
                        &(-qu),
                        &(lo - self.m.uhat[k]),
                        &(hi - self.m.uhat[k]),
                        &self.m.kff[k],
                    )?;
                    let mut rhs = qux;
                    for i in 0..NU {
                        if qp.is_bound(i) {
                            rhs.row_mut(i).fill(0.0);
                        }
                    }
                    (qp.x, -qp.free_block(&quu)?.solve(&rhs))
                }
            };
            d1 += kff.dot(&qu);
            d2 += 0.5 * kff.dot(&mul(&quu, &kff));
            let gt = gain.transpose();
            let kt_quu = mul(&gt, &quu);
            self.m.v_info[k] = qx + mul(&kt_quu, &kff) + mul(&gt, &qu) + tr_mul(&qux, &kff);
            // `qux' K` is `K' qux` transposed, term for term in the same order: the same
            // numbers as the product.
            let kt_qux = mul(&gt, &qux);
            self.m.v_prec[k] = sym(qxx + mul(&kt_quu, &gain) + kt_qux + kt_qux.transpose());
            self.m.kff[k] = kff;
            self.m.controller.gains[k] = gain;
        }
        Some(Expected(-(d1 + d2)))
    }

    /// The forward pass: roll-outs of `u_t = û_t + a k_t + K_t (x_t − x̂_t)` (clamped to the
    /// box) for `a = 1, 1/2, …` down to [`AicoSettings::min_step`]; the first whose cost is
    /// below `j_now` becomes the new point. Returns its cost.
    fn line_search<D, C>(
        &mut self,
        model: &D,
        cost: &C,
        x1: &SVector<f64, NX>,
        j_now: f64,
    ) -> Option<f64>
    where
        D: Dynamics<NX, NU> + ?Sized,
        C: StageCost<NX, NU> + ?Sized,
    {
        let steps = self.steps();
        let floor = cost.lower_bound();
        let mut a = self.settings.step;
        'trials: while a >= self.settings.min_step {
            let mut x = *x1;
            let mut c = 0.0;
            for k in 0..steps {
                let du =
                    self.m.kff[k] * a + mul(&self.m.controller.gains[k], &(x - self.m.xhat[k]));
                let u = self.clamp(self.m.uhat[k] + du);
                c += cost.cost(k, &x, Some(&u));
                // Steps k + 1 ..= T − 1 cost at least `floor` each: stop a trial that
                // can no longer be accepted.
                let hopeful = c + (steps - k) as f64 * floor < j_now;
                if !hopeful {
                    a *= 0.5;
                    continue 'trials;
                }
                self.m.roll_u[k] = u;
                self.m.roll_x[k] = x;
                x = model.step_at(k, &x, &u);
            }
            self.m.roll_x[steps] = x;
            c += cost.cost(steps, &x, None);
            if c.is_finite() && c < j_now {
                self.m.xhat.copy_from_slice(&self.m.roll_x);
                self.m.uhat.copy_from_slice(&self.m.roll_u);
                self.m.linearised = false;
                return Some(c);
            }
            a *= 0.5;
        }
        None
    }

    /// The belief covariances at the final point of roll-out mode: forward messages
    /// `α_t` with the control prior `Ĥ⁻¹`, combined with the cost-to-go's Hessian (the
    /// backward message times the task message at zero transition noise).
    fn covariances(&self) -> Vec<SMatrix<f64, NX, NX>> {
        let id_x = SMatrix::<f64, NX, NX>::identity();
        let w = self.w();
        let mut out = vec![SMatrix::from_element(f64::NAN); self.horizon];
        let mut s_cov = SMatrix::<f64, NX, NX>::zeros();
        for (k, out_k) in out.iter_mut().enumerate() {
            let Some(lu) = Lu::new(&(id_x + mul(&s_cov, &self.m.v_prec[k]))) else {
                break;
            };
            *out_k = sym(lu.solve(&s_cov));
            if k + 1 == self.horizon {
                break;
            }
            let Some(lu) = Lu::new(&(id_x + mul(&s_cov, &self.m.r_hat[k]))) else {
                break;
            };
            let c = sym(lu.solve(&s_cov));
            let Some(chol) = Cholesky::new(&self.m.h_hat[k]) else {
                break;
            };
            let b = &self.m.b_mats[k];
            let q = sym(w + mul(b, &chol.solve(&b.transpose())));
            let a = &self.m.a_mats[k];
            s_cov = sym(mul(&mul(a, &c), &a.transpose()) + q);
        }
        out
    }

    /// Re-linearises the dynamics and quadratises the cost around `(x̂, û)`; with
    /// `messages`, also the transition model with the controls integrated out, which the
    /// message passes ([`Self::forward`], [`Self::backward`]) need.
    pub fn linearise<D, C>(&mut self, model: &D, cost: &C, messages: bool) -> Result<(), PlanError>
    where
        D: Dynamics<NX, NU> + ?Sized,
        C: StageCost<NX, NU> + ?Sized,
    {
        self.m.made.fill(false);
        self.linearise_keeping(model, cost, messages)
    }

    /// [`Self::linearise`]; in roll-out mode (no `messages`) a step whose point has moved
    /// by at most [`AicoSettings::reuse_linearisation`] since the model was linearised
    /// there keeps that linearisation's Jacobians (at 0: a point that has not moved, as
    /// [`Self::resolve`]'s steps whose controls need no clamping).
    fn linearise_keeping<D, C>(
        &mut self,
        model: &D,
        cost: &C,
        messages: bool,
    ) -> Result<(), PlanError>
    where
        D: Dynamics<NX, NU> + ?Sized,
        C: StageCost<NX, NU> + ?Sized,
    {
        let steps = self.steps();
        let w = self.w();
        // Whether the model's linearisation kept at the step before was made at exactly
        // that step's point (in this pass or, kept, in an earlier one).
        let mut before_exact = false;
        for k in 0..self.horizon {
            let u = if k < steps {
                Some(&self.m.uhat[k])
            } else {
                None
            };
            let quad = cost.quadratise(k, &self.m.xhat[k], u);
            self.m.r_hat[k] = sym(quad.r_mat) * 2.0;
            self.m.r_lin[k] = quad.r_vec * 2.0;
            if k < steps {
                let (x, u) = (&self.m.xhat[k], &self.m.uhat[k]);
                let tol = self.settings.reuse_linearisation;
                // (A NaN or an infinite point is never near.)
                let near = |p: &[f64], q: &[f64]| {
                    let size = p.iter().fold(0.0f64, |s, a| s.max(a.abs()));
                    size.is_finite()
                        && p.iter()
                            .zip(q)
                            .all(|(a, b)| (a - b).abs() <= tol * (1.0 + size))
                };
                let keep = !messages
                    && self.m.made[k]
                    && if tol == 0.0 {
                        *x == self.m.made_x[k] && *u == self.m.made_u[k]
                    } else {
                        near(x.as_slice(), self.m.made_x[k].as_slice())
                            && near(u.as_slice(), self.m.made_u[k].as_slice())
                    };
                if !keep && before_exact && repeats(&self.m.xhat, &self.m.uhat, k) {
                    // The step before's point again (a held guess): a model's linearisation
                    // depends on the point only ([`Dynamics::linearise_at`]), so it is that
                    // step's, bit for bit.
                    self.m.a_off[k] = self.m.a_off[k - 1];
                    self.m.a_mats[k] = self.m.a_mats[k - 1];
                    self.m.b_mats[k] = self.m.b_mats[k - 1];
                    self.m.made_next[k] = self.m.made_next[k - 1];
                    self.m.gaps[k] = self.m.made_next[k] - self.m.xhat[k + 1];
                    self.m.made[k] = !messages;
                    (self.m.made_x[k], self.m.made_u[k]) = (*x, *u);
                } else if !keep {
                    let lin = model.linearise_at(k, x, u);
                    self.m.a_off[k] = lin.offset(x, u);
                    self.m.gaps[k] = lin.next - self.m.xhat[k + 1];
                    self.m.a_mats[k] = lin.a_mat;
                    self.m.b_mats[k] = lin.b_mat;
                    self.m.made[k] = !messages;
                    (self.m.made_x[k], self.m.made_u[k]) = (*x, *u);
                    self.m.made_next[k] = lin.next;
                    before_exact = true;
                } else if *x == self.m.made_x[k] && *u == self.m.made_u[k] {
                    self.m.gaps[k] = self.m.made_next[k] - self.m.xhat[k + 1];
                    before_exact = same_bits(x.as_slice(), self.m.made_x[k].as_slice())
                        && same_bits(u.as_slice(), self.m.made_u[k].as_slice());
                } else {
                    before_exact = false;
                    // Moved within the tolerance: the step from the new point, exact.
                    let next = model.step_at(k, x, u);
                    self.m.gaps[k] = next - self.m.xhat[k + 1];
                    self.m.a_off[k] = next - mul(&self.m.a_mats[k], x) - mul(&self.m.b_mats[k], u);
                }
                let hh = sym(quad.h_mat) * 2.0;
                if messages {
                    // The control prior integrated out: a_t + B ū and W + B Ĥ⁻¹ B'.
                    let chol = Cholesky::new(&hh).ok_or(PlanError::NotPositiveDefinite {
                        what: "the control cost H",
                        step: k + 1,
                    })?;
                    let u_bar = chol.solve(&(quad.h_vec * 2.0));
                    let b = &self.m.b_mats[k];
                    let hinv_bt = chol.solve(&b.transpose());
                    self.m.a_bar[k] = self.m.a_off[k] + b * u_bar;
                    self.m.q_mats[k] = sym(w + b * hinv_bt);
                }
                self.m.h_hat[k] = hh;
                self.m.h_lin[k] = quad.h_vec * 2.0;
            }
        }
        self.m.linearised = true;
        Ok(())
    }

    /// Forward messages `α_t = N(s_t, S_t)` from the known start state (`S_1 = 0`).
    /// Returns false where they overflow (an unstable plant with cheap controls over a
    /// long horizon); only the belief-linearised variant needs them.
    pub fn forward(&mut self, x1: &SVector<f64, NX>) -> bool {
        let id_x = SMatrix::<f64, NX, NX>::identity();
        self.m.s_mean[0] = *x1;
        self.m.s_cov[0] = SMatrix::zeros();
        for k in 0..self.steps() {
            let Some(lu) = Lu::new(&(id_x + self.m.s_cov[k] * self.m.r_hat[k])) else {
                return false;
            };
            let m = lu.solve(&(self.m.s_mean[k] + self.m.s_cov[k] * self.m.r_lin[k]));
            let c = sym(lu.solve(&self.m.s_cov[k]));
            self.m.s_mean[k + 1] = self.m.a_mats[k] * m + self.m.a_bar[k];
            self.m.s_cov[k + 1] =
                sym(self.m.a_mats[k] * c * self.m.a_mats[k].transpose() + self.m.q_mats[k]);
        }
        true
    }

    /// Backward messages `β_t = N[v̂_t, V_t⁻¹]`, and the controller `u_t = O_t x_t + o_t`
    /// from `β_{t+1} ρ_{t+1}` (the Riccati controller of the local LQG).
    pub fn backward(&mut self, sweep: usize) -> Result<(), PlanError> {
        let id_x = SMatrix::<f64, NX, NX>::identity();
        let w = self.w();
        let steps = self.steps();
        self.m.v_prec[steps] = SMatrix::zeros();
        self.m.v_info[steps] = SVector::zeros();
        for k in (0..steps).rev() {
            let p = self.m.v_prec[k + 1] + self.m.r_hat[k + 1];
            let pv = self.m.v_info[k + 1] + self.m.r_lin[k + 1];
            let lu = Lu::new(&(id_x + p * self.m.q_mats[k])).ok_or(diverged(sweep))?;
            let m_mat = sym(lu.solve(&p));
            let m_vec = lu.solve(&pv);
            let (a, b) = (&self.m.a_mats[k], &self.m.b_mats[k]);
            self.m.v_prec[k] = sym(a.transpose() * m_mat * a);
            self.m.v_info[k] = a.transpose() * (m_vec - m_mat * self.m.a_bar[k]);

            // u_t = argmax of N(u | ū, Ĥ^-1) N(A x + a + B u | P^-1 p, W + P^-1).
            let (mw, mwv) = if self.settings.transition_noise == 0.0 {
                (p, pv)
            } else {
                let luw = Lu::new(&(id_x + p * w)).ok_or(diverged(sweep))?;
                (sym(luw.solve(&p)), luw.solve(&pv))
            };
            let bt_mw = b.transpose() * mw;
            let l = sym(self.m.h_hat[k] + bt_mw * b);
            let chol = Cholesky::new(&l).ok_or(PlanError::NotPositiveDefinite {
                what: "the control posterior precision",
                step: k + 1,
            })?;
            self.m.controller.gains[k] = -chol.solve(&(bt_mw * a));
            self.m.controller.offsets[k] =
                chol.solve(&(self.m.h_lin[k] + b.transpose() * mwv - bt_mw * self.m.a_off[k]));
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
                self.m.b_mean[k] = SVector::from_element(f64::NAN);
                self.m.b_cov[k] = SMatrix::from_element(f64::NAN);
                continue;
            }
            let lam = self.m.v_prec[k] + self.m.r_hat[k];
            let info = self.m.v_info[k] + self.m.r_lin[k];
            let Some(lu) = Lu::new(&(id_x + self.m.s_cov[k] * lam)) else {
                ok = false;
                continue;
            };
            self.m.b_mean[k] = lu.solve(&(self.m.s_mean[k] + self.m.s_cov[k] * info));
            self.m.b_cov[k] = sym(lu.solve(&self.m.s_cov[k]));
            if k < steps {
                self.m.b_u[k] = self.m.controller.control(k, &self.m.b_mean[k]);
            }
        }
        ok && self
            .m
            .b_mean
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite()))
    }

    fn controller_is_finite(&self) -> bool {
        let c = &self.m.controller;
        c.gains.iter().all(|g| g.iter().all(|x| x.is_finite()))
            && c.offsets.iter().all(|o| o.iter().all(|x| x.is_finite()))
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
            &self.m.controller,
            x1,
            &mut self.m.roll_x,
            &mut self.m.roll_u,
        );
        let mut cost_now = total_cost(cost, &self.m.roll_x, &self.m.roll_u);
        if !cost_now.is_finite() {
            // The controller's roll-out on the model blew up: a bad sweep, not a failed
            // plan; damping takes a smaller step from here.
            cost_now = f64::INFINITY;
        }
        let delta = self
            .m
            .b_mean
            .iter()
            .zip(&self.m.xhat)
            .map(|(b, x)| (b - x).amax())
            .fold(0.0, f64::max);
        let improved = cost_now < self.m.best.cost;
        if improved {
            self.m.best.keep(
                &self.m.controller,
                &self.m.b_mean,
                &self.m.b_cov,
                &self.m.b_u,
                &self.m.xhat,
                &self.m.uhat,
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
            self.m.xhat.copy_from_slice(&self.m.best.xhat);
            self.m.uhat.copy_from_slice(&self.m.best.uhat);
        }
        let alpha = self.alpha;
        for k in 0..horizon {
            let (tx, tu) = if improved {
                (self.m.b_mean[k], self.m.b_u.get(k).copied())
            } else {
                (self.m.best.mean[k], self.m.best.controls.get(k).copied())
            };
            let dx = (tx - self.m.xhat[k]) * alpha;
            self.m.xhat[k] += dx;
            if let Some(tu) = tu {
                let du = (tu - self.m.uhat[k]) * alpha;
                self.m.uhat[k] += du;
            }
        }
        Step::Again
    }
}

/// Whether two slices hold the same numbers to the bit (signed zeros told apart).
fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(p, q)| p.to_bits() == q.to_bits())
}

/// Whether step `k`'s point `(x̂_k, û_k)` is step `k − 1`'s to the bit.
fn repeats<const NX: usize, const NU: usize>(
    xhat: &[SVector<f64, NX>],
    uhat: &[SVector<f64, NU>],
    k: usize,
) -> bool {
    k > 0
        && same_bits(xhat[k].as_slice(), xhat[k - 1].as_slice())
        && same_bits(uhat[k].as_slice(), uhat[k - 1].as_slice())
}

/// The best sweep so far: its outputs and the linearisation point that produced them
/// (made by [`Best::resize`]).
#[derive(Default)]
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
    /// Zeros for `horizon` states and no cost yet, as [`Memory::resize`].
    fn resize(&mut self, horizon: usize) {
        let steps = horizon - 1;
        zeros(&mut self.controller.gains, steps);
        zeros(&mut self.controller.offsets, steps);
        zeros(&mut self.mean, horizon);
        zeros(&mut self.covariance, horizon);
        zeros(&mut self.controls, steps);
        zeros(&mut self.xhat, horizon);
        zeros(&mut self.uhat, steps);
        self.cost = f64::INFINITY;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::Linearisation;
    use crate::primitives::balance_pmp::{BalancePmp, held_start};
    use crate::tasks::BalanceTask;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A model that counts its linearisations.
    struct Counting<D> {
        inner: D,
        calls: AtomicUsize,
    }

    impl<D: Dynamics<8, 4>> Dynamics<8, 4> for Counting<D> {
        fn dt(&self) -> f64 {
            self.inner.dt()
        }
        fn step(&self, x: &SVector<f64, 8>, u: &SVector<f64, 4>) -> SVector<f64, 8> {
            self.inner.step(x, u)
        }
        fn linearise(&self, x: &SVector<f64, 8>, u: &SVector<f64, 4>) -> Linearisation<8, 4> {
            self.calls.fetch_add(1, Ordering::Relaxed);
            self.inner.linearise(x, u)
        }
    }

    /// A held guess repeats one point: the model is linearised there once, and every step
    /// holds what a linearisation of its own would give, to the bit. A point that differs
    /// from the one before only in the sign of a zero is linearised again.
    #[test]
    fn a_repeated_point_is_linearised_once_to_the_bit() {
        let task = BalanceTask::default();
        let model = Counting {
            inner: task.planning_model(),
            calls: AtomicUsize::new(0),
        };
        let cost = BalancePmp::upright_example(&task).cost(&task, 0.1);
        let (mut xs, us) = held_start(&task);
        assert_eq!(xs[5][7].to_bits(), 0.0f64.to_bits());
        xs[5][7] = -0.0;
        for messages in [false, true] {
            let mut solver = Aico::new(xs.len(), AicoSettings::default()).unwrap();
            solver.m.xhat.copy_from_slice(&xs);
            solver.m.uhat.copy_from_slice(&us);
            model.calls.store(0, Ordering::Relaxed);
            solver.linearise(&model, &cost, messages).unwrap();
            // Steps 0 and 1 (the start differs from the held posture), 5 and 6 (-0).
            assert_eq!(model.calls.load(Ordering::Relaxed), 4);
            let bits = |v: &[f64]| v.iter().map(|a| a.to_bits()).collect::<Vec<_>>();
            for k in 0..xs.len() - 1 {
                let lin = model.inner.linearise(&xs[k], &us[k]);
                let m = &solver.m;
                assert_eq!(bits(m.a_mats[k].as_slice()), bits(lin.a_mat.as_slice()));
                assert_eq!(bits(m.b_mats[k].as_slice()), bits(lin.b_mat.as_slice()));
                let offset = lin.offset(&xs[k], &us[k]);
                assert_eq!(bits(m.a_off[k].as_slice()), bits(offset.as_slice()));
                let gap = lin.next - xs[k + 1];
                assert_eq!(bits(m.gaps[k].as_slice()), bits(gap.as_slice()), "step {k}");
            }
        }
    }
}
