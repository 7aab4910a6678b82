//! A learned model of a second-order plant: locally weighted regression of its
//! accelerations (paper section 3.3; Atkeson, Moore and Schaal 1997, chapter 4;
//! `shared/spec/algorithms.md`).
//!
//! - The data are one point per executed control step, `([x_t, u_t], q̈_t)`, in a
//!   first-in-first-out buffer (`LwrSettings::capacity`, 10^5 in the paper). Of `ẋ_t = [q̇_t;
//!   q̈_t]` the velocities are the measured state's own; the accelerations are what a
//!   robot measures with its encoders: `(q̇_{t+1} − q̇_t) / Δt`, the mean acceleration over
//!   the step during which the command `u_t` was held. `u_t` is the commanded torque (the
//!   torque noise is not observable).
//! - A query at `x` weighs the data by a Gaussian kernel on the state alone,
//!   `w_i = exp(−½ Σ_j ((x_ij − x_j) / h_j)²)` (bandwidths 0.25 for angles, 0.5 for
//!   velocities; controls out of the distance, the paper's `h_u = 0`), and fits
//!   `q̈ ≈ c + A (x' − x) + B (u' − u)` by weighted least squares with a small ridge on the
//!   slopes: `c` is the prediction, `A` and `B` the Jacobians the planner linearises with.
//! - Our choices where the paper is silent (README, "PMP-M", has the measurements): only
//!   the `neighbours` nearest points (in the kernel's metric) enter a fit, found by a
//!   [`NeighbourSearch`] (measured: tapering their weights to zero at the next nearest
//!   point, which makes the model continuous, planned worse); and a guard when a query is far from the data: where the kernel weight of those points is
//!   below `min_support` the bandwidths widen just enough to reach it (at most
//!   [`MAX_WIDENING`] times), so that a fit always rests on data; with no data at all the
//!   model predicts no acceleration and no response.

mod search;

pub use search::{ANCHOR_CANDIDATES, ANCHOR_WAYS, Anchored, Exhaustive, KdTree, NeighbourSearch};

use super::{Dynamics, Linearisation};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// The most the guard may widen the bandwidths by.
pub const MAX_WIDENING: f64 = 16.0;

thread_local! {
    /// The neighbours of a two-scale prior's wide fit: one buffer per thread.
    static WIDE_NEIGHBOURS: std::cell::RefCell<Vec<(usize, f64)>> =
        const { std::cell::RefCell::new(Vec::new()) };
}

/// The settings of the regression.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LwrSettings {
    /// The kernel's bandwidth on joint angles (rad).
    pub bandwidth_angle: f64,
    /// The kernel's bandwidth on joint velocities (rad/s).
    pub bandwidth_velocity: f64,
    /// The ridge on the slopes, in units of one point's kernel weight; the slopes are
    /// scaled by the bandwidths and by `control_scale` before it is applied.
    pub ridge: f64,
    /// The scale of a control (N m) for the ridge.
    pub control_scale: f64,
    /// The points a fit uses at most: the nearest in the kernel's metric.
    pub neighbours: usize,
    /// The kernel weight below which the bandwidths widen.
    pub min_support: f64,
    /// The buffer's size (the oldest point leaves first).
    pub capacity: usize,
    /// How the nearest points are found.
    pub search: SearchKind,
    /// The ridge pulls the slopes towards those of one affine fit of the whole buffer
    /// with this weight (in units of one point's kernel weight) instead of towards zero:
    /// across a tube of trajectories, where the local data barely vary, the slopes are
    /// then the global model's (our choice; 0, the default, is the plain ridge).
    pub global_prior: f64,
    /// Where the prior's slopes come from: 0, one affine fit of the whole buffer; above 1,
    /// a local fit at the query with bandwidths this many times wider over the
    /// `prior_neighbours` nearest points (a two-scale regression).
    pub prior_widening: f64,
    /// The points of that wider fit.
    pub prior_neighbours: usize,
}

impl Default for LwrSettings {
    fn default() -> Self {
        Self {
            bandwidth_angle: 0.25,
            bandwidth_velocity: 0.5,
            ridge: 1e-3,
            control_scale: 100.0,
            neighbours: 256,
            min_support: 26.0,
            capacity: 100_000,
            search: SearchKind::KdTree,
            global_prior: 0.0,
            prior_widening: 0.0,
            prior_neighbours: 512,
        }
    }
}

impl LwrSettings {
    /// Checks the settings, naming the first that is off.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("bandwidth_angle", self.bandwidth_angle),
            ("bandwidth_velocity", self.bandwidth_velocity),
            ("control_scale", self.control_scale),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("lwr {name} must be positive and finite, got {v}"));
            }
        }
        for (name, v) in [
            ("ridge", self.ridge),
            ("global_prior", self.global_prior),
            ("min_support", self.min_support),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(format!("lwr {name} must be >= 0, got {v}"));
            }
        }
        if !(self.prior_widening == 0.0
            || (self.prior_widening > 1.0 && self.prior_widening.is_finite()))
        {
            return Err(format!(
                "lwr prior_widening must be 0 or above 1, got {}",
                self.prior_widening
            ));
        }
        for (name, k) in [
            ("neighbours", self.neighbours),
            ("prior_neighbours", self.prior_neighbours),
        ] {
            if !(1..=1_000_000).contains(&k) {
                return Err(format!("lwr {name} must be in 1..=1000000, got {k}"));
            }
        }
        if !(1..=10_000_000).contains(&self.capacity) {
            return Err(format!(
                "lwr capacity must be in 1..=10000000, got {}",
                self.capacity
            ));
        }
        Ok(())
    }
}

/// Which [`NeighbourSearch`] a model uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SearchKind {
    /// Every point's distance ([`Exhaustive`]).
    Exhaustive,
    /// A k-d tree ([`KdTree`], the `kiddo` crate).
    KdTree,
}

/// One fit: the predicted acceleration at `(x, u)` and its slopes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalFit<const NQ: usize, const NX: usize, const NU: usize> {
    /// `q̈` predicted at the query.
    pub accel: SVector<f64, NQ>,
    /// `∂q̈/∂x`.
    pub d_state: SMatrix<f64, NQ, NX>,
    /// `∂q̈/∂u`.
    pub d_control: SMatrix<f64, NQ, NU>,
    /// The kernel weight of the points used (after any widening).
    pub support: f64,
    /// The factor by which the guard widened the bandwidths (1: not at all).
    pub widening: f64,
}

/// One stored transition: the state, the commanded control and the measured
/// acceleration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample<const NQ: usize, const NX: usize, const NU: usize> {
    /// `x_t`.
    pub x: SVector<f64, NX>,
    /// `u_t` as commanded.
    pub u: SVector<f64, NU>,
    /// `(q̇_{t+1} − q̇_t) / Δt`.
    pub accel: SVector<f64, NQ>,
}

/// LWR of the accelerations of a plant with `NQ` joints, state `NX = 2 NQ` (angles, then
/// velocities), `NU` controls and `P = NX + NU + 1` regressors.
pub struct Lwr<const NQ: usize, const NX: usize, const NU: usize, const P: usize> {
    settings: LwrSettings,
    samples: Vec<Sample<NQ, NX, NU>>,
    points: Vec<[f64; NX]>,
    /// Where the next sample goes once the buffer is full.
    next: usize,
    inv_h: SVector<f64, NX>,
    search: Box<dyn NeighbourSearch<NX>>,
    /// The points written since the last [`Lwr::reindex`].
    changed: Vec<usize>,
    /// The slopes of the affine fit of the whole buffer, on the scaled regressors
    /// (`global_prior`; refreshed by [`Lwr::reindex`]).
    prior: SMatrix<f64, P, NQ>,
}

impl<const NQ: usize, const NX: usize, const NU: usize, const P: usize> Clone
    for Lwr<NQ, NX, NU, P>
{
    fn clone(&self) -> Self {
        let mut out = Self::new(self.settings.clone()).expect("valid when first made");
        out.samples = self.samples.clone();
        out.points = self.points.clone();
        out.next = self.next;
        out.reindex();
        out
    }
}

impl<const NQ: usize, const NX: usize, const NU: usize, const P: usize> std::fmt::Debug
    for Lwr<NQ, NX, NU, P>
{
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Lwr")
            .field("settings", &self.settings)
            .field("points", &self.samples.len())
            .finish()
    }
}

impl<const NQ: usize, const NX: usize, const NU: usize, const P: usize> Lwr<NQ, NX, NU, P> {
    /// An empty model; the dimensions must fit together (`NX = 2 NQ`, `P = NX + NU + 1`).
    pub fn new(settings: LwrSettings) -> Result<Self, String> {
        if NX != 2 * NQ || P != NX + NU + 1 {
            return Err(format!(
                "LWR dimensions: need NX = 2 NQ and P = NX + NU + 1, got NQ {NQ}, NX {NX}, NU {NU}, P {P}"
            ));
        }
        settings.validate()?;
        let inv_h = SVector::<f64, NX>::from_fn(|i, _| {
            1.0 / if i < NQ {
                settings.bandwidth_angle
            } else {
                settings.bandwidth_velocity
            }
        });
        let search: Box<dyn NeighbourSearch<NX>> = match settings.search {
            SearchKind::Exhaustive => Box::new(Exhaustive),
            SearchKind::KdTree => Box::new(Anchored::new(
                KdTree::<NX>::default(),
                ANCHOR_CANDIDATES * settings.neighbours,
            )),
        };
        Ok(Self {
            settings,
            samples: Vec::new(),
            points: Vec::new(),
            next: 0,
            inv_h,
            search,
            changed: Vec::new(),
            prior: SMatrix::zeros(),
        })
    }

    /// The settings.
    pub fn settings(&self) -> &LwrSettings {
        &self.settings
    }

    /// The number of stored points.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True when there is no data.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The stored samples, oldest first.
    pub fn samples(&self) -> impl Iterator<Item = &Sample<NQ, NX, NU>> {
        let (new, old) = self.samples.split_at(self.next.min(self.samples.len()));
        old.iter().chain(new)
    }

    fn scaled(&self, x: &SVector<f64, NX>) -> [f64; NX] {
        std::array::from_fn(|i| x[i] * self.inv_h[i])
    }

    /// Adds one sample (the oldest leaves a full buffer); call [`Lwr::reindex`] after a
    /// batch of additions.
    pub fn push(&mut self, s: Sample<NQ, NX, NU>) {
        let p = self.scaled(&s.x);
        if self.samples.len() < self.settings.capacity {
            self.changed.push(self.samples.len());
            self.samples.push(s);
            self.points.push(p);
        } else {
            self.changed.push(self.next);
            self.samples[self.next] = s;
            self.points[self.next] = p;
            self.next = (self.next + 1) % self.settings.capacity;
        }
    }

    /// The transitions of one executed trajectory: `states[t]` and `commands[t]` for
    /// `t < states.len() − 1`, the acceleration from the velocities of `states[t]` and
    /// `states[t + 1]` over `dt`.
    pub fn push_trajectory(
        &mut self,
        states: &[SVector<f64, NX>],
        commands: &[SVector<f64, NU>],
        dt: f64,
    ) {
        for (w, u) in states.windows(2).zip(commands) {
            let accel = SVector::<f64, NQ>::from_fn(|j, _| (w[1][NQ + j] - w[0][NQ + j]) / dt);
            if accel.iter().all(|a| a.is_finite()) {
                self.push(Sample {
                    x: w[0],
                    u: *u,
                    accel,
                });
            }
        }
    }

    /// Rebuilds the neighbour index (and the global fit `global_prior` needs) after
    /// [`Lwr::push`].
    pub fn reindex(&mut self) {
        self.search.update(&self.points, &self.changed);
        self.changed.clear();
        if self.settings.global_prior > 0.0 {
            self.prior = self.global_fit();
        }
    }

    /// The affine least-squares fit of every point, `q̈ ≈ β' [x ⊘ h; u / s_u; 1]` (all
    /// weights 1), with the plain ridge on its slopes (zero slopes without data).
    fn global_fit(&self) -> SMatrix<f64, P, NQ> {
        let all: Vec<(usize, f64)> = (0..self.samples.len()).map(|i| (i, 0.0)).collect();
        self.weighted_fit(&SVector::zeros(), &self.mean_control(&all), &all, 0.0, None)
            .unwrap_or_else(SMatrix::zeros)
    }

    /// The fit at `(x, u)`, using `scratch` for the neighbour list.
    pub fn fit_with(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        scratch: &mut Vec<(usize, f64)>,
    ) -> LocalFit<NQ, NX, NU> {
        self.fit_at(None, x, u, scratch)
    }

    /// [`Lwr::fit_with`] for a query at `slot` (a planner's time step; see
    /// [`NeighbourSearch::nearest_at`]): the same fit.
    pub fn fit_at(
        &self,
        slot: Option<usize>,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        scratch: &mut Vec<(usize, f64)>,
    ) -> LocalFit<NQ, NX, NU> {
        let empty = LocalFit {
            accel: SVector::zeros(),
            d_state: SMatrix::zeros(),
            d_control: SMatrix::zeros(),
            support: 0.0,
            widening: 1.0,
        };
        if self.samples.is_empty() {
            return empty;
        }
        let q = self.scaled(x);
        let k = self.settings.neighbours;
        match slot {
            Some(slot) => self.search.nearest_at(slot, &self.points, &q, k, scratch),
            None => self.search.nearest(&self.points, &q, k, scratch),
        }
        let support_at =
            |scale: f64| -> f64 { scratch.iter().map(|p| (-0.5 * p.1 * scale).exp()).sum() };
        // The guard: where the data carry less than `min_support` of kernel weight the
        // bandwidths widen just enough (a continuous function of the query), at most
        // `MAX_WIDENING` times.
        let min_scale = 1.0 / (MAX_WIDENING * MAX_WIDENING);
        let mut scale = 1.0;
        let mut support = support_at(1.0);
        if support < self.settings.min_support {
            if support_at(min_scale) <= self.settings.min_support {
                scale = min_scale;
            } else {
                let (mut lo, mut hi) = (min_scale.ln(), 0.0);
                for _ in 0..30 {
                    let mid = 0.5 * (lo + hi);
                    if support_at(mid.exp()) < self.settings.min_support {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                scale = lo.exp();
            }
            support = support_at(scale);
        }
        let widening = 1.0 / scale.sqrt();
        if support.is_nan() || support <= 0.0 {
            return LocalFit { widening, ..empty };
        }
        let prior = self.settings.global_prior;
        let wide;
        let slopes = if prior > 0.0 && self.settings.prior_widening > 1.0 {
            wide = WIDE_NEIGHBOURS.with(|cell| {
                let mut near = cell.borrow_mut();
                let k = self.settings.prior_neighbours;
                self.search.nearest(&self.points, &q, k, &mut near);
                let wide_scale = 1.0 / self.settings.prior_widening.powi(2);
                self.weighted_fit(x, &self.mean_control(&near), &near, wide_scale, None)
            });
            wide.as_ref().map(|w| (w, prior))
        } else if prior > 0.0 {
            Some((&self.prior, prior))
        } else {
            None
        };
        // The kernel ignores the controls and the ridge spares the intercept, so the fit
        // is the same at any control: the prediction at `u` is `q̈(0) + B u`, the same bits
        // whichever control a query came with.
        let u_ref = self.mean_control(scratch);
        let Some(beta) = self.weighted_fit(x, &u_ref, scratch, scale, slopes) else {
            return LocalFit { support, ..empty };
        };
        let su = 1.0 / self.settings.control_scale;
        let d_control = SMatrix::from_fn(|r, c| beta[(NX + c, r)] * su);
        let at_zero = SVector::<f64, NQ>::from_fn(|r, _| beta[(P - 1, r)]) - d_control * u_ref;
        LocalFit {
            accel: at_zero + d_control * u,
            d_state: SMatrix::from_fn(|r, c| beta[(c, r)] * self.inv_h[c]),
            d_control,
            support,
            widening,
        }
    }

    /// Weighted least squares over `near` (`(index, scaled squared distance)`) with kernel
    /// weights `exp(−½ d² scale)`, the plain ridge on the slopes, pulled towards `prior`'s
    /// slopes with its weight if given: `β` of `q̈ ≈ β' [(x' − x) ⊘ h; (u' − ū) / s_u; 1]`
    /// around `ū`, the points' mean control (which keeps the solve well conditioned).
    fn weighted_fit(
        &self,
        x: &SVector<f64, NX>,
        u_ref: &SVector<f64, NU>,
        near: &[(usize, f64)],
        scale: f64,
        prior: Option<(&SMatrix<f64, P, NQ>, f64)>,
    ) -> Option<SMatrix<f64, P, NQ>> {
        let su = 1.0 / self.settings.control_scale;
        let mut g = SMatrix::<f64, P, P>::zeros();
        let mut b = SMatrix::<f64, P, NQ>::zeros();
        let mut phi = SVector::<f64, P>::zeros();
        let mut support = 0.0;
        for &(i, d2) in near {
            let w = (-0.5 * d2 * scale).exp();
            if w == 0.0 {
                continue;
            }
            support += w;
            let s = &self.samples[i];
            for j in 0..NX {
                phi[j] = (s.x[j] - x[j]) * self.inv_h[j];
            }
            for j in 0..NU {
                phi[NX + j] = (s.u[j] - u_ref[j]) * su;
            }
            phi[P - 1] = 1.0;
            // `g += w φ φ'` (lower triangle) and `b += w φ q̈'` with nalgebra's `syger` and
            // `ger`'s own operations (`g_rc + (w φ_c) φ_r`), the same bits, on slices of
            // fixed length instead of their dynamic views.
            let f: &[f64; P] = phi.as_slice().try_into().expect("P regressors");
            for (c, col) in g.as_mut_slice().chunks_exact_mut(P).enumerate() {
                let wc = w * f[c];
                for (gr, fr) in col[c..].iter_mut().zip(&f[c..]) {
                    *gr += wc * fr;
                }
            }
            for c in 0..NQ {
                let wc = w * s.accel[c];
                for r in 0..P {
                    b[(r, c)] += wc * phi[r];
                }
            }
        }
        let (slopes, weight) = prior.map_or((None, 0.0), |(p, w)| (Some(p), w));
        for j in 0..P - 1 {
            g[(j, j)] += self.settings.ridge.max(1e-12 * support) + weight;
            if let Some(p) = slopes {
                for r in 0..NQ {
                    b[(j, r)] += weight * p[(j, r)];
                }
            }
        }
        g.fill_upper_triangle_with_lower_triangle();
        nalgebra::Cholesky::new(g).map(|c| c.solve(&b))
    }

    /// The mean control of the points `near`.
    fn mean_control(&self, near: &[(usize, f64)]) -> SVector<f64, NU> {
        let sum = near
            .iter()
            .fold(SVector::<f64, NU>::zeros(), |acc, &(i, _)| {
                acc + self.samples[i].u
            });
        sum / near.len().max(1) as f64
    }

    /// The fit at `(x, u)`.
    pub fn fit(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> LocalFit<NQ, NX, NU> {
        self.fit_with(x, u, &mut Vec::with_capacity(self.settings.neighbours))
    }
}

impl<const NQ: usize, const NX: usize, const NU: usize, const P: usize> super::DataSupport<NX>
    for Lwr<NQ, NX, NU, P>
{
    /// Over the fit's neighbours at the kernel's own bandwidths (no widening), by
    /// log-sum-exp, so that far from every point the gradient still points to the data.
    fn log_support(&self, x: &SVector<f64, NX>) -> (f64, SVector<f64, NX>) {
        thread_local! {
            // A query's neighbours: one buffer per thread, nothing allocated per step.
            static NEAR: std::cell::RefCell<Vec<(usize, f64)>> =
                const { std::cell::RefCell::new(Vec::new()) };
        }
        if self.samples.is_empty() {
            return (f64::NEG_INFINITY, SVector::zeros());
        }
        NEAR.with_borrow_mut(|near| {
            let k = self.settings.neighbours;
            self.search.nearest(&self.points, &self.scaled(x), k, near);
            let top = near
                .iter()
                .map(|p| -0.5 * p.1)
                .fold(f64::NEG_INFINITY, f64::max);
            let mut sum = 0.0;
            let mut grad = SVector::<f64, NX>::zeros();
            for &(i, d2) in near.iter() {
                let w = (-0.5 * d2 - top).exp();
                sum += w;
                for j in 0..NX {
                    grad[j] += w * (self.samples[i].x[j] - x[j]) * self.inv_h[j] * self.inv_h[j];
                }
            }
            (top + sum.ln(), grad / sum)
        })
    }
}

impl<const NQ: usize, const NX: usize, const NU: usize, const P: usize> super::DataSupport<NX>
    for LearnedDynamics<NQ, NX, NU, P>
{
    fn log_support(&self, x: &SVector<f64, NX>) -> (f64, SVector<f64, NX>) {
        self.lwr.log_support(x)
    }
}

/// The learned plant as a discrete model: each step integrates the fitted acceleration
/// held over the step, `q' = q + Δt q̇ + ½Δt² q̈`, `q̇' = q̇ + Δt q̈` (exact for the data's
/// mean acceleration over a step), and linearises with the fit's slopes.
///
/// The kernel ignores the controls, so a fit at `x` serves every `u` (`q̈(u') = q̈(u) +
/// B (u' − u)`): fits are kept by state, and the planner's linearisation at the
/// trajectory its line search just rolled out costs no new fit.
#[derive(Clone, Debug)]
pub struct LearnedDynamics<const NQ: usize, const NX: usize, const NU: usize, const P: usize> {
    /// The regression.
    pub lwr: Lwr<NQ, NX, NU, P>,
    /// The control step Δt (s).
    pub dt: f64,
    cache: FitCache<NQ, NX, NU>,
}

/// Fits by the bits of their state, made at `u = 0`.
type FitMap<const NQ: usize, const NX: usize, const NU: usize> =
    std::collections::HashMap<[u64; NX], LocalFit<NQ, NX, NU>>;

/// The fits of one model; a copy starts empty.
#[derive(Default)]
struct FitCache<const NQ: usize, const NX: usize, const NU: usize>(
    std::sync::Mutex<FitMap<NQ, NX, NU>>,
);

impl<const NQ: usize, const NX: usize, const NU: usize> Clone for FitCache<NQ, NX, NU> {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl<const NQ: usize, const NX: usize, const NU: usize> std::fmt::Debug for FitCache<NQ, NX, NU> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("FitCache")
    }
}

/// The fits a model keeps at most (then it forgets them all).
const CACHE_LIMIT: usize = 1 << 15;

impl<const NQ: usize, const NX: usize, const NU: usize, const P: usize>
    LearnedDynamics<NQ, NX, NU, P>
{
    /// The model of `lwr` at control step `dt`.
    pub fn new(lwr: Lwr<NQ, NX, NU, P>, dt: f64) -> Self {
        Self {
            lwr,
            dt,
            cache: FitCache::default(),
        }
    }

    /// Adds executed trajectories (see [`Lwr::push_trajectory`]) and re-indexes.
    pub fn learn<'a>(
        &mut self,
        trajectories: impl IntoIterator<Item = (&'a [SVector<f64, NX>], &'a [SVector<f64, NU>])>,
    ) {
        for (states, controls) in trajectories {
            self.lwr.push_trajectory(states, controls, self.dt);
        }
        self.lwr.reindex();
        self.cache
            .0
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clear();
    }

    /// The fit at `(x, u)`, from the cache when `x` was fitted before.
    pub fn fit(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> LocalFit<NQ, NX, NU> {
        self.fit_at(None, x, u)
    }

    /// [`LearnedDynamics::fit`] at a planner's time step `slot` (see [`Lwr::fit_at`]).
    fn fit_at(
        &self,
        slot: Option<usize>,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
    ) -> LocalFit<NQ, NX, NU> {
        let key: [u64; NX] = std::array::from_fn(|i| x[i].to_bits());
        // Kept at u = 0: `q̈(0) + B u` is the bits `Lwr::fit_at` gives at `u`.
        let shift = |fit: &LocalFit<NQ, NX, NU>| LocalFit {
            accel: fit.accel + fit.d_control * u,
            ..*fit
        };
        if let Some(hit) = self
            .cache
            .0
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&key)
        {
            return shift(hit);
        }
        let fit = SCRATCH.with_borrow_mut(|s| self.lwr.fit_at(slot, x, &SVector::zeros(), s));
        let mut map = self.cache.0.lock().unwrap_or_else(|e| e.into_inner());
        if map.len() >= CACHE_LIMIT {
            map.clear();
        }
        map.insert(key, fit);
        shift(&fit)
    }

    fn advance(&self, x: &SVector<f64, NX>, a: &SVector<f64, NQ>) -> SVector<f64, NX> {
        let dt = self.dt;
        SVector::from_fn(|i, _| {
            if i < NQ {
                x[i] + dt * x[NQ + i] + 0.5 * dt * dt * a[i]
            } else {
                x[i] + dt * a[i - NQ]
            }
        })
    }
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Vec<(usize, f64)>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl<const NQ: usize, const NX: usize, const NU: usize, const P: usize> Dynamics<NX, NU>
    for LearnedDynamics<NQ, NX, NU, P>
{
    fn dt(&self) -> f64 {
        self.dt
    }

    fn step(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        self.advance(x, &self.fit(x, u).accel)
    }

    fn linearise(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> Linearisation<NX, NU> {
        self.linearise_from(&self.fit(x, u), x)
    }

    fn step_at(&self, k: usize, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        self.advance(x, &self.fit_at(Some(k), x, u).accel)
    }

    fn linearise_at(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
    ) -> Linearisation<NX, NU> {
        self.linearise_from(&self.fit_at(Some(k), x, u), x)
    }
}

impl<const NQ: usize, const NX: usize, const NU: usize, const P: usize>
    LearnedDynamics<NQ, NX, NU, P>
{
    /// The step's Jacobians from a fit at `x`.
    fn linearise_from(
        &self,
        fit: &LocalFit<NQ, NX, NU>,
        x: &SVector<f64, NX>,
    ) -> Linearisation<NX, NU> {
        let dt = self.dt;
        let mut a_mat = SMatrix::<f64, NX, NX>::identity();
        let mut b_mat = SMatrix::<f64, NX, NU>::zeros();
        for i in 0..NQ {
            a_mat[(i, NQ + i)] += dt;
            for c in 0..NX {
                a_mat[(i, c)] += 0.5 * dt * dt * fit.d_state[(i, c)];
                a_mat[(NQ + i, c)] += dt * fit.d_state[(i, c)];
            }
            for c in 0..NU {
                b_mat[(i, c)] = 0.5 * dt * dt * fit.d_control[(i, c)];
                b_mat[(NQ + i, c)] = dt * fit.d_control[(i, c)];
            }
        }
        Linearisation {
            a_mat,
            b_mat,
            next: self.advance(x, &fit.accel),
        }
    }
}

/// LWR for the four-link robot: 4 joints, 8 states, 4 torques.
pub type RobotLwr = Lwr<4, 8, 4, 13>;
/// The four-link robot's learned model.
pub type LearnedRobot = LearnedDynamics<4, 8, 4, 13>;

#[cfg(test)]
mod tests {
    use super::*;

    type Lwr1 = Lwr<1, 2, 1, 4>;

    fn settings(search: SearchKind) -> LwrSettings {
        LwrSettings {
            search,
            neighbours: 50,
            ..Default::default()
        }
    }

    /// On data from a linear plant `q̈ = k x + b u + c` the fit is exact everywhere.
    #[test]
    fn exact_on_a_linear_plant() {
        let (k, bu, c) = ([-3.0, 0.5], 0.02, 1.5);
        for search in [SearchKind::Exhaustive, SearchKind::KdTree] {
            let mut lwr = Lwr1::new(LwrSettings {
                ridge: 0.0,
                ..settings(search)
            })
            .unwrap();
            let mut rng = crate::rng::stream(1, &[]);
            for _ in 0..400 {
                let x = SVector::<f64, 2>::new(rng.normal(), rng.normal());
                let u = SVector::<f64, 1>::new(100.0 * rng.normal());
                let a = k[0] * x[0] + k[1] * x[1] + bu * u[0] + c;
                lwr.push(Sample {
                    x,
                    u,
                    accel: SVector::<f64, 1>::new(a),
                });
            }
            lwr.reindex();
            let x = SVector::<f64, 2>::new(0.3, -0.7);
            let u = SVector::<f64, 1>::new(20.0);
            let fit = lwr.fit(&x, &u);
            let want = k[0] * x[0] + k[1] * x[1] + bu * u[0] + c;
            assert!((fit.accel[0] - want).abs() < 1e-9, "{search:?}");
            assert!((fit.d_state[(0, 0)] - k[0]).abs() < 1e-9);
            assert!((fit.d_state[(0, 1)] - k[1]).abs() < 1e-9);
            assert!((fit.d_control[(0, 0)] - bu).abs() < 1e-9);
        }
    }

    /// Near data along which the velocity never varies, the plain ridge leaves the
    /// velocity's slope at zero; the global prior, or a wide local one, takes it from data
    /// elsewhere (where the velocity does vary), and the prediction stays exact on a
    /// linear plant.
    #[test]
    fn the_global_prior_fills_the_slopes_the_local_data_cannot_tell() {
        let (k, bu, c) = ([-3.0, 0.5], 0.02, 1.5);
        let plant =
            |x: &SVector<f64, 2>, u: &SVector<f64, 1>| k[0] * x[0] + k[1] * x[1] + bu * u[0] + c;
        let fit = |global_prior: f64, prior_widening: f64| {
            let mut lwr = Lwr1::new(LwrSettings {
                global_prior,
                prior_widening,
                prior_neighbours: 400,
                ..settings(SearchKind::Exhaustive)
            })
            .unwrap();
            let mut rng = crate::rng::stream(2, &[]);
            for i in 0..400 {
                // Half the data at rest near q = 0, half moving near q = 5 (20 bandwidths away).
                let x = if i % 2 == 0 {
                    SVector::<f64, 2>::new(0.2 * rng.normal(), 0.0)
                } else {
                    SVector::<f64, 2>::new(5.0 + 0.2 * rng.normal(), rng.normal())
                };
                let u = SVector::<f64, 1>::new(100.0 * rng.normal());
                lwr.push(Sample {
                    x,
                    u,
                    accel: SVector::<f64, 1>::new(plant(&x, &u)),
                });
            }
            lwr.reindex();
            let (x, u) = (
                SVector::<f64, 2>::new(0.1, 0.0),
                SVector::<f64, 1>::new(20.0),
            );
            let f = lwr.fit(&x, &u);
            (f.accel[0] - plant(&x, &u), f.d_state[(0, 1)])
        };
        let (plain_err, plain_slope) = fit(0.0, 0.0);
        let (prior_err, prior_slope) = fit(10.0, 0.0);
        // A two-scale prior whose wide fit (40 bandwidths) reaches the moving data does too.
        let (wide_err, wide_slope) = fit(10.0, 40.0);
        assert!(
            (wide_slope - k[1]).abs() < 1e-4 && wide_err.abs() < 1e-4,
            "{wide_slope}"
        );
        assert!(
            plain_slope.abs() < 1e-3,
            "the plain ridge's slope {plain_slope}"
        );
        // (the plain ridge, 1e-3 beside the prior's 10, still pulls by 1e-4 of it)
        assert!(
            (prior_slope - k[1]).abs() < 1e-4,
            "the prior's slope {prior_slope}"
        );
        // Both predict the plant to within the ridge's pull (1e-5 here).
        assert!(
            plain_err.abs() < 1e-4 && prior_err.abs() < 1e-4,
            "{plain_err} {prior_err}"
        );
    }

    /// The two searches choose the same points, so the fits agree to the last bit.
    #[test]
    fn exhaustive_and_kd_tree_agree() {
        let mut models: Vec<Lwr1> = [SearchKind::Exhaustive, SearchKind::KdTree]
            .into_iter()
            .map(|s| Lwr1::new(settings(s)).unwrap())
            .collect();
        let mut rng = crate::rng::stream(2, &[]);
        for _ in 0..2000 {
            let x = SVector::<f64, 2>::new(rng.normal(), 3.0 * rng.normal());
            let u = SVector::<f64, 1>::new(rng.normal());
            let accel = SVector::<f64, 1>::new((x[0]).sin() * 9.81 + u[0]);
            for m in &mut models {
                m.push(Sample { x, u, accel });
            }
        }
        for m in &mut models {
            m.reindex();
        }
        for i in 0..50 {
            let x = SVector::<f64, 2>::new(0.1 * i as f64 - 2.0, 0.5);
            let u = SVector::<f64, 1>::new(0.0);
            assert_eq!(models[0].fit(&x, &u), models[1].fit(&x, &u));
        }
    }

    /// A learned model's step is a function of `(x, u)` alone, to the last bit: whatever
    /// was asked before (its cache keeps fits made at `u = 0`), and at any time step.
    #[test]
    fn a_learned_step_does_not_depend_on_what_was_asked_before() {
        let mut lwr = Lwr1::new(settings(SearchKind::KdTree)).unwrap();
        let mut rng = crate::rng::stream(3, &[]);
        for _ in 0..3000 {
            let x = SVector::<f64, 2>::new(rng.normal(), 3.0 * rng.normal());
            let u = SVector::<f64, 1>::new(50.0 * rng.normal());
            let accel = SVector::<f64, 1>::new(x[0].sin() * 9.81 + 0.02 * u[0]);
            lwr.push(Sample { x, u, accel });
        }
        lwr.reindex();
        let model = LearnedDynamics::new(lwr, 0.01);
        let x = SVector::<f64, 2>::new(0.3, -0.2);
        let (u1, u2) = (SVector::from([40.0]), SVector::from([-7.0]));
        let fresh = model.clone();
        let first = fresh.step(&x, &u1);
        model.step(&x, &u2);
        assert_eq!(model.step(&x, &u1), first);
        assert_eq!(model.step_at(17, &x, &u1), first);
        assert_eq!(model.linearise_at(3, &x, &u1), fresh.linearise(&x, &u1));
        let direct = model.lwr.fit(&x, &u1);
        assert_eq!(model.fit(&x, &u1), direct);
    }

    /// The buffer keeps the newest `capacity` points, oldest first.
    #[test]
    fn the_buffer_is_first_in_first_out() {
        let mut lwr = Lwr1::new(LwrSettings {
            capacity: 3,
            ..Default::default()
        })
        .unwrap();
        for i in 0..5 {
            lwr.push(Sample {
                x: SVector::<f64, 2>::new(i as f64, 0.0),
                u: SVector::zeros(),
                accel: SVector::zeros(),
            });
        }
        let kept: Vec<f64> = lwr.samples().map(|s| s.x[0]).collect();
        assert_eq!(kept, [2.0, 3.0, 4.0]);
    }

    /// Far from the data the guard widens the kernel, and the fit still rests on data.
    #[test]
    fn the_guard_widens_far_from_the_data() {
        let mut lwr = Lwr1::new(settings(SearchKind::Exhaustive)).unwrap();
        let mut rng = crate::rng::stream(3, &[]);
        for _ in 0..100 {
            let x = SVector::<f64, 2>::new(0.1 * rng.normal(), 0.1 * rng.normal());
            lwr.push(Sample {
                x,
                u: SVector::zeros(),
                accel: SVector::<f64, 1>::new(2.0),
            });
        }
        lwr.reindex();
        let near = lwr.fit(&SVector::<f64, 2>::zeros(), &SVector::zeros());
        assert_eq!(near.widening, 1.0);
        let far = lwr.fit(&SVector::<f64, 2>::new(1.0, 0.0), &SVector::zeros());
        assert!(far.widening > 1.0);
        assert!((far.accel[0] - 2.0).abs() < 1e-6);
    }

    /// The data density is the log-sum of the kernel weights, with its exact gradient;
    /// far from the data it falls and its gradient points back to them.
    #[test]
    fn the_data_density_and_its_gradient() {
        use crate::dynamics::DataSupport;
        let mut lwr = Lwr1::new(settings(SearchKind::KdTree)).unwrap();
        let mut rng = crate::rng::stream(4, &[]);
        for _ in 0..40 {
            let x = SVector::<f64, 2>::new(0.2 * rng.normal(), 0.2 * rng.normal());
            lwr.push(Sample {
                x,
                u: SVector::zeros(),
                accel: SVector::zeros(),
            });
        }
        lwr.reindex();
        let x = SVector::<f64, 2>::new(0.3, -0.1);
        let (l, g) = lwr.log_support(&x);
        let h = lwr.inv_h;
        let direct: f64 = lwr
            .samples()
            .map(|s| (-0.5 * ((s.x - x).component_mul(&h)).norm_squared()).exp())
            .sum();
        assert!((l - direct.ln()).abs() < 1e-12);
        for i in 0..2 {
            let mut e = SVector::<f64, 2>::zeros();
            e[i] = 1e-6;
            let fd = (lwr.log_support(&(x + e)).0 - lwr.log_support(&(x - e)).0) / 2e-6;
            assert!((g[i] - fd).abs() < 1e-6, "{i}: {} {fd}", g[i]);
        }
        let far = SVector::<f64, 2>::new(5.0, 0.0);
        let (l_far, g_far) = lwr.log_support(&far);
        assert!(l_far < l - 10.0 && g_far[0] < 0.0);
    }
}
