//! Dynamics models: continuous plants, the integrators that make them discrete, and the
//! one trait the planner and the simulators use, [`Dynamics`], which steps and linearises.
//!
//! As in Crocoddyl, continuous dynamics ([`ContinuousDynamics`], `xdot = F(x, u)`) are kept
//! apart from the integrator that turns them into the discrete map `x_{t+1} = f(x_t, u_t)`
//! of paper eq. 1. A learned model (LWR, paper section 3.3) implements the same traits,
//! so the planner never knows which model it plans with.

pub mod dual;
mod four_link;
pub mod lanes;
pub mod lwr;
mod point_mass;
pub mod sine;

pub use four_link::{FourLink, Jacobians, Link};
pub use lanes::{LANES, Lanes};
pub use point_mass::PointMass;
pub use sine::Sine;

use nalgebra::{SMatrix, SVector};

/// The local linear model `x_{t+1} ≈ A x_t + B u_t + a` around a point `(x̂, û)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Linearisation<const NX: usize, const NU: usize> {
    /// `∂f/∂x` at the point.
    pub a_mat: SMatrix<f64, NX, NX>,
    /// `∂f/∂u` at the point.
    pub b_mat: SMatrix<f64, NX, NU>,
    /// `f(x̂, û)`, the next state at the point itself.
    pub next: SVector<f64, NX>,
}

impl<const NX: usize, const NU: usize> Linearisation<NX, NU> {
    /// The affine offset `a = f(x̂, û) - A x̂ - B û`.
    pub fn offset(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        self.next - crate::linalg::mul(&self.a_mat, x) - crate::linalg::mul(&self.b_mat, u)
    }
}

/// A discrete-time plant model `x_{t+1} = f(x_t, u_t)` (paper eq. 1 without its noise).
pub trait Dynamics<const NX: usize, const NU: usize>: Sync {
    /// The control step Δt in seconds.
    fn dt(&self) -> f64;
    /// One control step.
    fn step(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX>;
    /// The Jacobians of [`Dynamics::step`] at `(x, u)`.
    fn linearise(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> Linearisation<NX, NU>;
    /// [`Dynamics::step`] from [`LANES`] points at once, each the same state as a step of
    /// its own (a simulator running several roll-outs side by side calls this).
    fn step_lanes(
        &self,
        x: &[SVector<f64, NX>; LANES],
        u: &[SVector<f64, NU>; LANES],
    ) -> [SVector<f64, NX>; LANES] {
        std::array::from_fn(|l| self.step(&x[l], &u[l]))
    }
    /// [`Dynamics::step`] at control step `k` of a trajectory. The planner calls this form,
    /// so that a model may keep working memory per time step (as Crocoddyl keeps action
    /// data per node): the learned model starts its neighbour search from the one it made
    /// at the same step before. The result must not depend on `k`.
    fn step_at(&self, k: usize, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        let _ = k;
        self.step(x, u)
    }
    /// [`Dynamics::linearise`] at control step `k` (see [`Dynamics::step_at`]). A planner
    /// may take step `k − 1`'s linearisation for a step at the same point.
    fn linearise_at(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
    ) -> Linearisation<NX, NU> {
        let _ = k;
        self.linearise(x, u)
    }
    /// True when `f` is affine, so that one planner sweep is exact.
    fn is_linear(&self) -> bool {
        false
    }
    /// The same plant stepped `factor` times as far (Δt × factor), for a coarse first plan
    /// ([`crate::planner::coarse`]); `None` where the model has no coarser form.
    fn coarsened(&self, factor: usize) -> Option<Box<dyn Dynamics<NX, NU> + '_>> {
        let _ = factor;
        None
    }
}

/// A policy on a plant: the command `u = π(k, x)` at control step `k` (0-based) in state
/// `x`. The planner's time-varying feedback (paper eq. 5) is one; a DMP tracked by
/// inverse dynamics is another; any closure `Fn(usize, &x) -> u` is one too.
/// A learned model's data density at a state: `L(x) = log Σ_i exp(−½ d_i(x)²)` over the
/// data near `x` (the kernel's scaled distances), and its gradient. Where `L` is low the
/// model extrapolates; a planner may pay to stay where it is not (issue 10).
pub trait DataSupport<const NX: usize>: Sync {
    /// `L(x)` and `∂L/∂x`.
    fn log_support(&self, x: &SVector<f64, NX>) -> (f64, SVector<f64, NX>);
}

pub trait Controller<const NX: usize, const NU: usize>: Sync {
    /// The command at step `k` in state `x`.
    fn control(&self, k: usize, x: &SVector<f64, NX>) -> SVector<f64, NU>;
    /// True when [`Self::control`] depends on its arguments alone, carrying nothing from
    /// one call to the next, so that several roll-outs may call it interleaved (a
    /// simulator running them side by side does). False unless a controller says so.
    fn memoryless(&self) -> bool {
        false
    }
}

impl<F, const NX: usize, const NU: usize> Controller<NX, NU> for F
where
    F: Fn(usize, &SVector<f64, NX>) -> SVector<f64, NU> + Sync,
{
    #[inline]
    fn control(&self, k: usize, x: &SVector<f64, NX>) -> SVector<f64, NU> {
        self(k, x)
    }
}

/// A time-varying linear feedback controller `u_t = O_t x_t + o_t` (paper eq. 5); its
/// default has no steps.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LinearFeedback<const NX: usize, const NU: usize> {
    /// `O_t` for t = 1 .. T-1.
    pub gains: Vec<SMatrix<f64, NU, NX>>,
    /// `o_t` for t = 1 .. T-1.
    pub offsets: Vec<SVector<f64, NU>>,
}

impl<const NX: usize, const NU: usize> Controller<NX, NU> for LinearFeedback<NX, NU> {
    #[inline]
    fn control(&self, k: usize, x: &SVector<f64, NX>) -> SVector<f64, NU> {
        LinearFeedback::control(self, k, x)
    }
    fn memoryless(&self) -> bool {
        true
    }
}

impl<const NX: usize, const NU: usize> LinearFeedback<NX, NU> {
    /// The control at step `k` (0-based) for state `x`.
    #[inline]
    pub fn control(&self, k: usize, x: &SVector<f64, NX>) -> SVector<f64, NU> {
        self.gains[k] * x + self.offsets[k]
    }

    /// The number of control steps, T - 1.
    pub fn len(&self) -> usize {
        self.gains.len()
    }

    /// True when there is no control step.
    pub fn is_empty(&self) -> bool {
        self.gains.is_empty()
    }
}

/// Continuous dynamics `xdot = F(x, u)` with analytic Jacobians.
pub trait ContinuousDynamics<const NX: usize, const NU: usize>: Sync {
    /// The state derivative.
    fn xdot(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX>;
    /// The state derivatives at [`LANES`] points, each the same number as [`Self::xdot`]'s
    /// there (a plant may compute them side by side, as the robot does).
    fn xdot_lanes(
        &self,
        x: &[SVector<f64, NX>; LANES],
        u: &[SVector<f64, NU>; LANES],
    ) -> [SVector<f64, NX>; LANES] {
        std::array::from_fn(|l| self.xdot(&x[l], &u[l]))
    }
    /// `(∂F/∂x, ∂F/∂u)` at `(x, u)`.
    fn jacobians(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
    ) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>);
    /// `F(x, u)` and its Jacobians together (plants that share work between them
    /// override this).
    #[allow(clippy::type_complexity)]
    fn xdot_and_jacobians(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
    ) -> (SVector<f64, NX>, SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>) {
        let (fx, fu) = self.jacobians(x, u);
        (self.xdot(x, u), fx, fu)
    }
    /// True when `F` is affine in `(x, u)`.
    fn is_linear(&self) -> bool {
        false
    }
    /// True for a mechanical plant `x = [q, q̇]` whose `F` begins with `q̇` itself:
    /// `∂F/∂x = [[0, I], [·, ·]]` and `∂F/∂u = [[0], [·]]`, which [`Rk4`]'s step
    /// Jacobian uses to skip the products with the known half.
    fn is_second_order(&self) -> bool {
        false
    }
}

/// `a s` for the state Jacobian `a = [[0, I], [·, ·]]` of a second-order plant: the upper
/// half is the lower half of `s`; the lower half sums `a_ik s_kj` over `k` in order, as
/// nalgebra's product does, so that every entry is the same number as the full product's.
#[inline(always)]
fn second_order_mul<const NX: usize, const C: usize>(
    a: &SMatrix<f64, NX, NX>,
    s: &SMatrix<f64, NX, C>,
) -> SMatrix<f64, NX, C> {
    let half = NX / 2;
    let mut out = SMatrix::<f64, NX, C>::zeros();
    for j in 0..C {
        for i in 0..half {
            out[(i, j)] = s[(half + i, j)];
        }
    }
    crate::linalg::mul_rows_into(a, s, half, &mut out);
    out
}

/// `a s` of an RK4 stage: [`second_order_mul`] where the plant is second order.
#[inline]
fn stage_mul<const NX: usize, const C: usize>(
    second_order: bool,
    a: &SMatrix<f64, NX, NX>,
    s: &SMatrix<f64, NX, C>,
) -> SMatrix<f64, NX, C> {
    if second_order {
        second_order_mul(a, s)
    } else {
        a * s
    }
}

/// Explicit Euler with the control held over the step: `x_{t+1} = x_t + Δt F(x_t, u_t)`.
///
/// This is the integrator that reproduces the paper's via-point figures (see
/// `shared/spec/via-point.md`: semi-implicit Euler and exact zero-order hold do not).
#[derive(Clone, Debug)]
pub struct Euler<C> {
    /// The continuous plant.
    pub plant: C,
    /// The step Δt in seconds.
    pub dt: f64,
}

impl<C, const NX: usize, const NU: usize> Dynamics<NX, NU> for Euler<C>
where
    C: ContinuousDynamics<NX, NU>,
{
    fn dt(&self) -> f64 {
        self.dt
    }

    fn step(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        x + self.plant.xdot(x, u) * self.dt
    }

    fn linearise(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> Linearisation<NX, NU> {
        let (fx, fu) = self.plant.jacobians(x, u);
        Linearisation {
            a_mat: SMatrix::<f64, NX, NX>::identity() + fx * self.dt,
            b_mat: fu * self.dt,
            next: self.step(x, u),
        }
    }

    fn is_linear(&self) -> bool {
        self.plant.is_linear()
    }
}

/// Central-difference Jacobians of any discrete model, for checking analytic ones.
pub fn numerical_linearisation<D, const NX: usize, const NU: usize>(
    model: &D,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    eps: f64,
) -> Linearisation<NX, NU>
where
    D: Dynamics<NX, NU> + ?Sized,
{
    let mut a_mat = SMatrix::<f64, NX, NX>::zeros();
    let mut b_mat = SMatrix::<f64, NX, NU>::zeros();
    for j in 0..NX {
        let h = eps * x[j].abs().max(1.0);
        let (mut xp, mut xm) = (*x, *x);
        xp[j] += h;
        xm[j] -= h;
        a_mat.set_column(j, &((model.step(&xp, u) - model.step(&xm, u)) / (2.0 * h)));
    }
    for j in 0..NU {
        let h = eps * u[j].abs().max(1.0);
        let (mut up, mut um) = (*u, *u);
        up[j] += h;
        um[j] -= h;
        b_mat.set_column(j, &((model.step(x, &up) - model.step(x, &um)) / (2.0 * h)));
    }
    Linearisation {
        a_mat,
        b_mat,
        next: model.step(x, u),
    }
}

/// A model that steps with one model and linearises with another: `f` from `step`, `A`
/// and `B` from `jacobians` (a diagnostic of a learned model: which of its predictions or
/// its Jacobians make a plan on it fail, README "PMP-M").
#[derive(Clone, Copy, Debug)]
pub struct Mixed<'a, S: ?Sized, J: ?Sized> {
    /// The model of `f(x, u)`.
    pub step: &'a S,
    /// The model of `∂f/∂x` and `∂f/∂u`.
    pub jacobians: &'a J,
}

impl<S, J, const NX: usize, const NU: usize> Dynamics<NX, NU> for Mixed<'_, S, J>
where
    S: Dynamics<NX, NU> + ?Sized,
    J: Dynamics<NX, NU> + ?Sized,
{
    fn dt(&self) -> f64 {
        self.step.dt()
    }

    fn step(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        self.step.step(x, u)
    }

    fn linearise(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> Linearisation<NX, NU> {
        Linearisation {
            next: self.step.step(x, u),
            ..self.jacobians.linearise(x, u)
        }
    }

    fn step_at(&self, k: usize, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        self.step.step_at(k, x, u)
    }

    fn linearise_at(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
    ) -> Linearisation<NX, NU> {
        Linearisation {
            next: self.step.step_at(k, x, u),
            ..self.jacobians.linearise_at(k, x, u)
        }
    }
}

/// Classic fourth-order Runge-Kutta with `substeps` sub-steps per control step, the
/// control held over the step (zero-order hold).
#[derive(Clone, Debug)]
pub struct Rk4<C> {
    /// The continuous plant.
    pub plant: C,
    /// The control step Δt in seconds.
    pub dt: f64,
    /// Sub-steps per control step.
    pub substeps: usize,
    /// How [`Dynamics::linearise`] differentiates the step.
    pub jacobian: StepJacobian,
}

/// How an integrator's step is differentiated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StepJacobian {
    /// The exact derivative of the discrete map, chained through every stage (four
    /// Jacobian evaluations per sub-step).
    Exact,
    /// The step of the dynamics linearised at its start, `x' = x + F_x (x - x̂) + ...`
    /// integrated exactly by RK4: `A = Σ_{k=0}^{4} (h F_x)^k / k!` per sub-step, one
    /// Jacobian evaluation per control step. An approximation for planning, several
    /// times cheaper.
    Frozen,
}

impl<C, const NX: usize, const NU: usize> Dynamics<NX, NU> for Rk4<C>
where
    C: ContinuousDynamics<NX, NU> + Clone,
{
    fn dt(&self) -> f64 {
        self.dt
    }

    fn step(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        let h = self.dt / self.substeps as f64;
        let mut x = *x;
        for _ in 0..self.substeps {
            let k1 = self.plant.xdot(&x, u);
            let k2 = self.plant.xdot(&(x + k1 * (0.5 * h)), u);
            let k3 = self.plant.xdot(&(x + k2 * (0.5 * h)), u);
            let k4 = self.plant.xdot(&(x + k3 * h), u);
            x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        x
    }

    /// [`Self::step`]'s operations at each lane, the plant's derivatives side by side.
    fn step_lanes(
        &self,
        x: &[SVector<f64, NX>; LANES],
        u: &[SVector<f64, NU>; LANES],
    ) -> [SVector<f64, NX>; LANES] {
        let h = self.dt / self.substeps as f64;
        let mut x = *x;
        let at = |x: &[SVector<f64, NX>; LANES], k: &[SVector<f64, NX>; LANES], c: f64| {
            std::array::from_fn(|l| x[l] + k[l] * c)
        };
        for _ in 0..self.substeps {
            let k1 = self.plant.xdot_lanes(&x, u);
            let k2 = self.plant.xdot_lanes(&at(&x, &k1, 0.5 * h), u);
            let k3 = self.plant.xdot_lanes(&at(&x, &k2, 0.5 * h), u);
            let k4 = self.plant.xdot_lanes(&at(&x, &k3, h), u);
            for l in 0..LANES {
                x[l] += (k1[l] + k2[l] * 2.0 + k3[l] * 2.0 + k4[l]) * (h / 6.0);
            }
        }
        x
    }

    fn linearise(&self, x0: &SVector<f64, NX>, u: &SVector<f64, NU>) -> Linearisation<NX, NU> {
        let h = self.dt / self.substeps as f64;
        let id = SMatrix::<f64, NX, NX>::identity();
        if self.jacobian == StepJacobian::Frozen {
            let (fx, fu) = self.plant.jacobians(x0, u);
            let m = fx * h;
            let m2 = m * m;
            let m3 = m2 * m;
            let a1 = id + m + m2 * 0.5 + m3 * (1.0 / 6.0) + m3 * m * (1.0 / 24.0);
            let b1 = (id + m * 0.5 + m2 * (1.0 / 6.0) + m3 * (1.0 / 24.0)) * fu * h;
            let (mut a, mut b) = (a1, b1);
            for _ in 1..self.substeps {
                b = a1 * b + b1;
                a = a1 * a;
            }
            return Linearisation {
                a_mat: a,
                b_mat: b,
                next: self.step(x0, u),
            };
        }
        let mut x = *x0;
        let second_order = self.plant.is_second_order() && NX.is_multiple_of(2);
        // d x / d x0 and d x / d u, carried through the sub-steps.
        let mut sx = id;
        let mut su = SMatrix::<f64, NX, NU>::zeros();
        let mut first = true;
        for _ in 0..self.substeps {
            let (k1, a1, b1) = self.plant.xdot_and_jacobians(&x, u);
            let x2 = x + k1 * (0.5 * h);
            let (k2, a2, b2) = self.plant.xdot_and_jacobians(&x2, u);
            let x3 = x + k2 * (0.5 * h);
            let (k3, a3, b3) = self.plant.xdot_and_jacobians(&x3, u);
            let x4 = x + k3 * h;
            let (k4, a4, b4) = self.plant.xdot_and_jacobians(&x4, u);
            // Stage derivatives with respect to the sub-step's start state and the control
            // (for a second-order plant, the products with its Jacobian's known half
            // skipped: the same numbers).
            let (d1x, d1u) = (&a1, &b1);
            let d2x = stage_mul(second_order, &a2, &(id + d1x * (0.5 * h)));
            let d2u = stage_mul(second_order, &a2, d1u) * (0.5 * h) + b2;
            let d3x = stage_mul(second_order, &a3, &(id + d2x * (0.5 * h)));
            let d3u = stage_mul(second_order, &a3, &d2u) * (0.5 * h) + b3;
            let d4x = stage_mul(second_order, &a4, &(id + d3x * h));
            let d4u = stage_mul(second_order, &a4, &d3u) * h + b4;
            let step_x = id + (d1x + d2x * 2.0 + d3x * 2.0 + d4x) * (h / 6.0);
            let step_u = (d1u + d2u * 2.0 + d3u * 2.0 + d4u) * (h / 6.0);
            x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
            // The first sub-step's derivatives are the step's (products with I and 0
            // skipped: the same numbers), returned as they are when it is the only one.
            if first && self.substeps == 1 {
                return Linearisation {
                    a_mat: step_x,
                    b_mat: step_u,
                    next: x,
                };
            }
            if first {
                (sx, su) = (step_x, step_u);
                first = false;
            } else {
                su = step_x * su + step_u;
                sx = step_x * sx;
            }
        }
        Linearisation {
            a_mat: sx,
            b_mat: su,
            next: x,
        }
    }

    fn is_linear(&self) -> bool {
        self.plant.is_linear()
    }

    fn coarsened(&self, factor: usize) -> Option<Box<dyn Dynamics<NX, NU> + '_>> {
        Some(Box::new(Self {
            plant: self.plant.clone(),
            dt: self.dt * factor as f64,
            ..*self
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The product with a second-order plant's state Jacobian is nalgebra's, bit for bit,
    /// at random matrices of that form (exact zeros and ones in the upper half, as the
    /// robot's `∂F/∂x` has them).
    #[test]
    fn second_order_product_is_nalgebras_to_the_bit() {
        let mut r = crate::rng::stream(9, &[]);
        for _ in 0..500 {
            let mut a = SMatrix::<f64, 8, 8>::from_fn(|_, _| 10.0 * r.normal());
            a.fixed_view_mut::<4, 8>(0, 0).fill(0.0);
            for i in 0..4 {
                a[(i, 4 + i)] = 1.0;
            }
            let s = SMatrix::<f64, 8, 8>::from_fn(|_, _| r.normal());
            let b = SMatrix::<f64, 8, 4>::from_fn(|_, _| r.normal());
            let (fast, slow) = (second_order_mul(&a, &s), a * s);
            assert!(
                fast.iter()
                    .zip(slow.iter())
                    .all(|(x, y)| x.to_bits() == y.to_bits())
            );
            let (fast, slow) = (second_order_mul(&a, &b), a * b);
            assert!(
                fast.iter()
                    .zip(slow.iter())
                    .all(|(x, y)| x.to_bits() == y.to_bits())
            );
        }
    }
}
