//! CMA-ES (Hansen and Ostermeier 2001), with the default strategy parameters of Hansen's
//! tutorial ("The CMA Evolution Strategy: A Tutorial", 2016), ask/tell, box bounds and a
//! local seeded random stream.
//!
//! Bounds are handled by resampling, then projection: a sampled point outside the box is
//! drawn again (up to [`CmaEs::RESAMPLES`] times), and if it is still outside, clipped onto
//! the box. The point returned is both evaluated and told (its step `y = (x - m) / σ` enters
//! the update), so the algorithm never learns from a point it did not evaluate.
//!
//! Numerical breakdown (a non-finite or non-positive-definite covariance, or a condition
//! number beyond 1e14) resets the covariance to the identity, the evolution paths to zero
//! and the step size to its initial value, keeping the mean; the count of such resets
//! is kept in [`CmaEs::breakdowns`].

use super::Optimizer;
use crate::rng::Rng;
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use serde::{Deserialize, Serialize};

/// User settings of CMA-ES; everything else is Hansen's default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CmaSettings {
    /// Population size λ; `None` is the default `4 + floor(3 ln n)`.
    pub population: Option<usize>,
    /// Restarts from the initial mean and step size when a run has stalled: at most this
    /// many (default none). The run's result is its best restart.
    pub restarts: usize,
    /// Each restart multiplies the population by this (IPOP-CMA-ES, Auger and Hansen
    /// 2005, use 2); the default 1 restarts with the same population.
    pub population_growth: f64,
    /// Stalled when `σ √λ_max(C)` falls below this (in the normalised box).
    pub tol_x: f64,
    /// Stalled when the best cost so far fell by less than this fraction over the last
    /// `10 + ⌈30 n / λ⌉` generations (pycma's `tolstagnation` window; a noise-free run
    /// settled or creeping in a local optimum).
    pub stagnation: f64,
    /// Evaluate each generation only where a linear-quadratic model of the cost cannot
    /// yet rank it ([`crate::search::Surrogate`], lq-CMA-ES, Hansen 2019; for noise-free
    /// costs). Default off.
    pub surrogate: bool,
}

impl Default for CmaSettings {
    fn default() -> Self {
        Self {
            population: None,
            restarts: 0,
            population_growth: 1.0,
            tol_x: 1e-8,
            stagnation: 1e-3,
            surrogate: false,
        }
    }
}

/// The state of one CMA-ES run.
#[derive(Clone, Debug)]
pub struct CmaEs {
    n: usize,
    lambda: usize,
    weights: Vec<f64>,
    mueff: f64,
    cs: f64,
    ds: f64,
    cc: f64,
    c1: f64,
    cmu: f64,
    chi_n: f64,
    sigma0: f64,
    mean: DVector<f64>,
    sigma: f64,
    cov: DMatrix<f64>,
    basis: DMatrix<f64>,
    scales: DVector<f64>,
    ps: DVector<f64>,
    pc: DVector<f64>,
    generation: usize,
    /// Evaluations told since `B` and `D` were last computed from `C`.
    since_decomposition: usize,
    bounds: Option<(DVector<f64>, DVector<f64>)>,
    rng: Rng,
    /// Working memory, allocated once: a standard normal sample, the rank-μ update, the
    /// population `ask` returns, its steps `y = (x − m) / σ` in rank order, the ranks and
    /// the mean before the update (nothing is allocated per sample).
    z: DVector<f64>,
    rank_mu: DMatrix<f64>,
    population: Vec<DVector<f64>>,
    steps: Vec<DVector<f64>>,
    order: Vec<usize>,
    old_mean: DVector<f64>,
    /// Restarts: the settings, the start, the restarts made, the best cost so far after
    /// each recent generation, and the best restart so far (its mean and best cost).
    settings: CmaSettings,
    x0: DVector<f64>,
    /// How many restarts were made.
    pub restarts: usize,
    recent_best: std::collections::VecDeque<f64>,
    this_best: f64,
    best_restart: Option<(DVector<f64>, f64)>,
    /// How many times the covariance had to be reset after a numerical breakdown.
    pub breakdowns: usize,
}

impl CmaEs {
    /// How often a sample outside the bounds is drawn again before it is projected.
    pub const RESAMPLES: usize = 20;
    /// The largest population a restart grows to.
    pub const MAX_POPULATION: usize = 100_000;

    /// A new run from mean `x0` with step size `sigma0`, optionally bounded, drawing from `rng`.
    pub fn new(
        x0: DVector<f64>,
        sigma0: f64,
        bounds: Option<(DVector<f64>, DVector<f64>)>,
        settings: &CmaSettings,
        rng: Rng,
    ) -> Self {
        let n = x0.len();
        let nf = n as f64;
        let lambda = settings
            .population
            .unwrap_or(4 + (3.0 * nf.ln()).floor() as usize)
            .max(2);
        let mu = lambda / 2;
        // Hansen's tutorial (2016), eq. 49-53: log-rank weights for all λ points, the
        // worse half negative (active CMA, pycma's default), scaled as the tutorial says.
        let raw: Vec<f64> = (1..=lambda)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let pos_sum: f64 = raw[..mu].iter().sum();
        let neg_sum: f64 = -raw[mu..].iter().filter(|w| **w < 0.0).sum::<f64>();
        let mueff = pos_sum.powi(2) / raw[..mu].iter().map(|w| w * w).sum::<f64>();
        let neg_sq: f64 = raw[mu..].iter().map(|w| w * w).sum();
        let mueff_neg = if neg_sq > 0.0 {
            neg_sum.powi(2) / neg_sq
        } else {
            0.0
        };
        let cc = (4.0 + mueff / nf) / (nf + 4.0 + 2.0 * mueff / nf);
        let cs = (mueff + 2.0) / (nf + mueff + 5.0);
        let c1 = 2.0 / ((nf + 1.3).powi(2) + mueff);
        let cmu = (1.0 - c1).min(2.0 * (mueff - 2.0 + 1.0 / mueff) / ((nf + 2.0).powi(2) + mueff));
        let alpha_neg = (1.0 + c1 / cmu)
            .min(1.0 + 2.0 * mueff_neg / (mueff + 2.0))
            .min((1.0 - c1 - cmu) / (nf * cmu));
        let weights: Vec<f64> = raw
            .iter()
            .map(|&w| {
                if w >= 0.0 {
                    w / pos_sum
                } else {
                    w * alpha_neg / neg_sum
                }
            })
            .collect();
        let ds = 1.0 + 2.0 * (((mueff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + cs;
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        let mean = match &bounds {
            Some((lo, hi)) => x0.zip_zip_map(lo, hi, |x, l, h| x.clamp(l, h)),
            None => x0,
        };
        let x0_kept = mean.clone();
        Self {
            n,
            lambda,
            weights,
            mueff,
            cs,
            ds,
            cc,
            c1,
            cmu,
            chi_n,
            sigma0,
            mean,
            sigma: sigma0,
            cov: DMatrix::identity(n, n),
            basis: DMatrix::identity(n, n),
            scales: DVector::from_element(n, 1.0),
            ps: DVector::zeros(n),
            pc: DVector::zeros(n),
            generation: 0,
            since_decomposition: 0,
            bounds,
            rng,
            z: DVector::zeros(n),
            rank_mu: DMatrix::zeros(n, n),
            population: vec![DVector::zeros(n); lambda],
            steps: vec![DVector::zeros(n); lambda],
            order: (0..lambda).collect(),
            old_mean: DVector::zeros(n),
            settings: settings.clone(),
            x0: x0_kept,
            restarts: 0,
            recent_best: std::collections::VecDeque::new(),
            this_best: f64::INFINITY,
            best_restart: None,
            breakdowns: 0,
        }
    }

    /// The population size λ.
    pub fn population(&self) -> usize {
        self.lambda
    }

    /// The current step size σ.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// The number of completed generations.
    pub fn generation(&self) -> usize {
        self.generation
    }

    /// Whether this run has stalled (see [`CmaSettings::tol_x`], [`CmaSettings::stagnation`]).
    fn stalled(&self, history: usize) -> bool {
        if self.sigma * self.scales.max() < self.settings.tol_x {
            return true;
        }
        match (self.recent_best.front(), self.recent_best.back()) {
            (Some(&then), Some(&now)) if self.recent_best.len() > history => {
                now.is_finite() && then - now <= self.settings.stagnation * now.abs()
            }
            _ => false,
        }
    }

    /// Start again from the initial mean and step size; the best restart so far is kept
    /// for [`Optimizer::mean`].
    fn restart(&mut self) {
        if self
            .best_restart
            .as_ref()
            .is_none_or(|(_, c)| self.this_best < *c)
        {
            self.best_restart = Some((self.mean.clone(), self.this_best));
        }
        let mut settings = self.settings.clone();
        let grown = (self.lambda as f64 * settings.population_growth).round();
        settings.population = Some(grown.clamp(2.0, Self::MAX_POPULATION as f64) as usize);
        let mut next = Self::new(
            self.x0.clone(),
            self.sigma0,
            self.bounds.clone(),
            &settings,
            self.rng.clone(),
        );
        next.restarts = self.restarts + 1;
        next.best_restart = self.best_restart.take();
        next.breakdowns = self.breakdowns;
        *self = next;
    }

    fn reset_covariance(&mut self) {
        self.breakdowns += 1;
        self.since_decomposition = 0;
        self.cov = DMatrix::identity(self.n, self.n);
        self.basis = DMatrix::identity(self.n, self.n);
        self.scales = DVector::from_element(self.n, 1.0);
        self.ps.fill(0.0);
        self.pc.fill(0.0);
        self.sigma = self.sigma0;
    }

    /// One sample `m + σ B D z`; outside the box it is resampled up to
    /// [`CmaEs::RESAMPLES`] times, then projected onto the box.
    fn sample_into(&mut self, x: &mut DVector<f64>) {
        let mut tries = 0;
        loop {
            for i in 0..self.n {
                self.z[i] = self.scales[i] * self.rng.normal();
            }
            x.copy_from(&self.mean);
            x.gemv(self.sigma, &self.basis, &self.z, 1.0);
            let Some((lo, hi)) = &self.bounds else {
                return;
            };
            let inside = x
                .iter()
                .zip(lo.iter().zip(hi.iter()))
                .all(|(v, (l, h))| v >= l && v <= h);
            tries += 1;
            if inside || tries > Self::RESAMPLES {
                for (v, (l, h)) in x.iter_mut().zip(lo.iter().zip(hi.iter())) {
                    *v = v.clamp(*l, *h);
                }
                return;
            }
        }
    }

    /// Recomputes `B` and `D` from `C`; false when `C` has broken down.
    fn decompose(&mut self) -> bool {
        if !self.cov.iter().all(|c| c.is_finite()) {
            return false;
        }
        let eig = SymmetricEigen::new(self.cov.clone());
        let (min, max) = eig
            .eigenvalues
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &e| {
                (a.min(e), b.max(e))
            });
        if !(min > 0.0 && max.is_finite() && max / min < 1e14) {
            return false;
        }
        self.scales = eig.eigenvalues.map(f64::sqrt);
        self.basis = eig.eigenvectors;
        true
    }
}

impl Optimizer for CmaEs {
    fn ask(&mut self) -> &[DVector<f64>] {
        let mut population = std::mem::take(&mut self.population);
        for x in population.iter_mut() {
            self.sample_into(x);
        }
        self.population = population;
        &self.population
    }

    fn tell(&mut self, costs: &[f64]) {
        assert_eq!(self.population.len(), costs.len());
        let n = self.n as f64;
        let key = |c: f64| if c.is_nan() { f64::INFINITY } else { c };
        for (i, o) in self.order.iter_mut().enumerate() {
            *o = i;
        }
        // Ties in rank order of index (a stable order, without a stable sort's buffer).
        self.order
            .sort_unstable_by(|&a, &b| key(costs[a]).total_cmp(&key(costs[b])).then(a.cmp(&b)));
        self.old_mean.copy_from(&self.mean);
        for (y, &i) in self.steps.iter_mut().zip(&self.order) {
            y.copy_from(&self.population[i]);
            *y -= &self.old_mean;
            *y /= self.sigma;
        }
        let (old, ys) = (&self.old_mean, &self.steps);
        let mut yw = DVector::zeros(self.n);
        for (w, y) in self.weights.iter().zip(ys).filter(|(w, _)| **w > 0.0) {
            yw.axpy(*w, y, 1.0);
        }
        self.mean = old + &yw * self.sigma;

        // C^{-1/2} y_w = B D^{-1} B' y_w
        let bt_yw = self.basis.transpose() * &yw;
        let inv_sqrt_yw = &self.basis * bt_yw.component_div(&self.scales);
        self.ps = &self.ps * (1.0 - self.cs)
            + inv_sqrt_yw * (self.cs * (2.0 - self.cs) * self.mueff).sqrt();
        let g = (self.generation + 1) as f64;
        let ps_norm = self.ps.norm();
        let hsig = ps_norm / (1.0 - (1.0 - self.cs).powf(2.0 * g)).sqrt() / self.chi_n
            < 1.4 + 2.0 / (n + 1.0);
        let hs = if hsig { 1.0 } else { 0.0 };
        self.pc = &self.pc * (1.0 - self.cc)
            + &yw * (hs * (self.cc * (2.0 - self.cc) * self.mueff).sqrt());

        // Rank-μ update; negative weights are rescaled by n / |C^{-1/2} y|² (tutorial eq. 46).
        self.rank_mu.fill(0.0);
        for (&w, y) in self.weights.iter().zip(ys) {
            let w = if w >= 0.0 {
                w
            } else {
                self.z.gemv_tr(1.0, &self.basis, y, 0.0);
                self.z.component_div_assign(&self.scales);
                w * n / self.z.norm_squared().max(1e-300)
            };
            self.rank_mu.ger(w, y, y, 1.0);
        }
        let wsum: f64 = self.weights.iter().sum();
        let decay =
            1.0 - self.c1 - self.cmu * wsum + (1.0 - hs) * self.c1 * self.cc * (2.0 - self.cc);
        self.cov *= decay;
        self.cov.ger(self.c1, &self.pc, &self.pc, 1.0);
        self.cov += &self.rank_mu * self.cmu;
        self.sigma *= ((self.cs / self.ds) * (ps_norm / self.chi_n - 1.0)).exp();
        self.generation += 1;

        let mean_ok = self.mean.iter().all(|m| m.is_finite());
        if !mean_ok {
            self.mean.copy_from(&self.old_mean);
        }
        // B and D only as often as they pay (Hansen's purecma, pycma's lazy gap): after
        // 0.5 λ / ((c1 + cμ) n) evaluations; C itself is updated every generation.
        self.since_decomposition += costs.len();
        let due =
            self.since_decomposition as f64 > 0.5 * self.lambda as f64 / ((self.c1 + self.cmu) * n);
        let decomposed_ok = if due {
            self.since_decomposition = 0;
            self.cov = (&self.cov + self.cov.transpose()) * 0.5;
            self.decompose()
        } else {
            self.cov.iter().all(|c| c.is_finite())
        };
        if !(mean_ok && self.sigma.is_finite() && self.sigma > 0.0 && decomposed_ok) {
            self.reset_covariance();
        }
        let gen_best = costs.iter().copied().fold(f64::INFINITY, f64::min);
        self.this_best = self.this_best.min(gen_best);
        self.recent_best.push_back(self.this_best);
        let history = 10 + (30.0 * n / self.lambda as f64).ceil() as usize;
        if self.recent_best.len() > history + 1 {
            self.recent_best.pop_front();
        }
        if self.restarts < self.settings.restarts && self.stalled(history) {
            self.restart();
        }
    }

    fn mean(&self) -> DVector<f64> {
        match &self.best_restart {
            Some((m, c)) if *c < self.this_best => m.clone(),
            _ => self.mean.clone(),
        }
    }
}
