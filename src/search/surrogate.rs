//! A global linear-quadratic surrogate of the cost in front of any ask/tell optimizer,
//! after lq-CMA-ES (Hansen 2019, "A global surrogate assisted CMA-ES", GECCO).
//!
//! Each generation of the inner optimizer is evaluated in rounds: the surrogate, fitted
//! to the most recent evaluations, ranks the population; the best-ranked points not yet
//! evaluated are evaluated (asked) until the model ranks the recent evaluations with a
//! Kendall τ of at least [`SurrogateSettings::tau`], or the whole population is
//! evaluated. The inner optimizer is then told the model's values for the whole
//! population, shifted so that their minimum is the smallest true cost of the generation
//! (or the true costs, when every point was evaluated). Only the evaluated points are
//! episodes: what the executor sees is one `ask` per round.
//!
//! The model is affine, then with a diagonal quadratic term, then fully quadratic as the
//! archive grows (each once the best 3/4 of the archive hold 1.1 times its coefficients);
//! it is fitted by least squares to the best 3/4 of the archive, weighted linearly from
//! 20 (best) to 1, and the archive keeps the `2 (n (n + 3) / 2 + 1)` most recent points
//! (Hansen's settings). A change of the inner population size (an IPOP restart) empties
//! it; after a restart with the same population the rounds it then needs refresh it.
//!
//! Meant for noise-free costs: with noise the rounds of one generation see different
//! noise (each `ask` is a generation of the executor).

use super::Optimizer;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Settings of the surrogate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurrogateSettings {
    /// Stop evaluating a generation once the model ranks the recent evaluations with a
    /// Kendall τ at least this (Hansen: 0.85).
    pub tau: f64,
}

impl Default for SurrogateSettings {
    fn default() -> Self {
        Self { tau: 0.85 }
    }
}

/// The model's form, by the number of its coefficients.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Form {
    /// `c + b'x`: `n + 1`.
    Affine,
    /// `c + b'x + Σ h_i x_i²`: `2n + 1`.
    Diagonal,
    /// `c + b'x + x'Hx`: `n (n + 3) / 2 + 1`.
    Full,
}

impl Form {
    fn coefficients(self, n: usize) -> usize {
        match self {
            Form::Affine => n + 1,
            Form::Diagonal => 2 * n + 1,
            Form::Full => n * (n + 3) / 2 + 1,
        }
    }
}

/// The fraction of the archive (its best) the model is fitted to.
const TRUNCATION: f64 = 0.75;
/// A form is used once the fitted points are this many times its coefficients.
const MIN_RELATIVE: f64 = 1.1;
/// The best point's regression weight (the worst fitted point's is 1).
const MAX_WEIGHT: f64 = 20.0;

/// [`Optimizer`] adapter: the inner optimizer's populations, evaluated where a
/// linear-quadratic model of the cost cannot yet rank them (module docs).
pub struct Surrogate<O: Optimizer> {
    inner: O,
    settings: SurrogateSettings,
    /// Evaluated points and costs, most recent first.
    archive: VecDeque<(DVector<f64>, f64)>,
    form: Form,
    coef: DVector<f64>,
    /// The model's centre (the features are in `x − centre`).
    centre: DVector<f64>,
    /// The current generation: its points, their true costs where evaluated, how many
    /// are to be evaluated by the end of this round, and the round's points (indices
    /// into `population`, and the points as asked).
    population: Vec<DVector<f64>>,
    costs: Vec<Option<f64>>,
    target: usize,
    round: Vec<usize>,
    asked: Vec<DVector<f64>>,
    in_generation: bool,
}

impl<O: Optimizer> Surrogate<O> {
    /// The adapter around `inner`.
    pub fn new(inner: O, settings: &SurrogateSettings) -> Self {
        Self {
            inner,
            settings: settings.clone(),
            archive: VecDeque::new(),
            form: Form::Affine,
            coef: DVector::zeros(0),
            centre: DVector::zeros(0),
            population: Vec::new(),
            costs: Vec::new(),
            target: 0,
            round: Vec::new(),
            asked: Vec::new(),
            in_generation: false,
        }
    }

    /// The inner optimizer.
    pub fn inner(&self) -> &O {
        &self.inner
    }

    fn dim(&self) -> usize {
        self.population.first().map_or(0, |x| x.len())
    }

    /// The most recent points the archive keeps.
    fn capacity(&self) -> usize {
        (2 * Form::Full.coefficients(self.dim())).max(self.population.len())
    }

    fn features(&self, x: &DVector<f64>, out: &mut [f64]) {
        let n = x.len();
        out[0] = 1.0;
        for i in 0..n {
            out[1 + i] = x[i] - self.centre[i];
        }
        if self.form >= Form::Diagonal {
            for i in 0..n {
                out[1 + n + i] = out[1 + i] * out[1 + i];
            }
        }
        if self.form == Form::Full {
            let mut k = 1 + 2 * n;
            for i in 0..n {
                for j in (i + 1)..n {
                    out[k] = out[1 + i] * out[1 + j];
                    k += 1;
                }
            }
        }
    }

    /// The model's value at `x` (0 before any fit).
    fn predict(&self, x: &DVector<f64>) -> f64 {
        if self.coef.is_empty() {
            return 0.0;
        }
        let mut z = vec![0.0; self.coef.len()];
        self.features(x, &mut z);
        z.iter().zip(self.coef.iter()).map(|(a, b)| a * b).sum()
    }

    /// Refits the model to the best [`TRUNCATION`] of the archive.
    fn fit(&mut self) {
        let n = self.dim();
        let size = self.archive.len();
        if size == 0 {
            self.coef = DVector::zeros(0);
            return;
        }
        let usable = TRUNCATION * size as f64;
        for form in [Form::Diagonal, Form::Full] {
            if form > self.form && usable >= MIN_RELATIVE * form.coefficients(n) as f64 {
                self.form = form;
            }
        }
        let m = self.form.coefficients(n);
        let count = ((m + 2) as f64)
            .max(TRUNCATION * (size + 1) as f64)
            .min(size as f64) as usize;
        let mut order: Vec<usize> = (0..size).collect();
        order.sort_by(|&a, &b| self.archive[a].1.total_cmp(&self.archive[b].1));
        order.truncate(count);
        self.centre = self.archive[order[0]].0.clone();
        let mut a = DMatrix::zeros(count, m);
        let mut y = DVector::zeros(count);
        let mut z = vec![0.0; m];
        for (r, &i) in order.iter().enumerate() {
            let w = if count > 1 {
                MAX_WEIGHT - (MAX_WEIGHT - 1.0) * r as f64 / (count - 1) as f64
            } else {
                1.0
            };
            self.features(&self.archive[i].0, &mut z);
            for (c, v) in z.iter().enumerate() {
                a[(r, c)] = w * v;
            }
            y[r] = w * self.archive[i].1;
        }
        // Least squares of the column-scaled features (each column of unit norm) with a
        // ridge of 1e-10, which also settles an underdetermined fit: the normal
        // equations, solved by Cholesky.
        let scale = DVector::from_fn(m, |c, _| {
            let norm = a.column(c).norm();
            if norm > 0.0 { 1.0 / norm } else { 1.0 }
        });
        for (c, k) in scale.iter().enumerate() {
            a.column_mut(c).scale_mut(*k);
        }
        let mut gram = a.tr_mul(&a);
        for c in 0..m {
            gram[(c, c)] += 1e-10;
        }
        let rhs = a.tr_mul(&y);
        self.coef = match gram.cholesky() {
            Some(ch) => ch.solve(&rhs).component_mul(&scale),
            None => DVector::zeros(m),
        };
    }

    /// Kendall's τ between the model and the true costs of the `k` most recent points.
    fn kendall(&self, k: usize) -> f64 {
        let k = k.min(self.archive.len());
        if k < 3 {
            return 0.0;
        }
        let pred: Vec<f64> = self
            .archive
            .iter()
            .take(k)
            .map(|(x, _)| self.predict(x))
            .collect();
        let mut s = 0.0;
        for i in 0..k {
            for j in 0..i {
                let a = (self.archive[i].1 - self.archive[j].1).signum();
                let b = (pred[i] - pred[j]).signum();
                s += a * b;
            }
        }
        s * 2.0 / (k * (k - 1)) as f64
    }

    /// This round's points: the best-ranked by the model not yet evaluated, until
    /// `target` are evaluated.
    fn plan_round(&mut self) {
        let mut order: Vec<usize> = (0..self.population.len()).collect();
        if self.archive.len() > 1 {
            let pred: Vec<f64> = self.population.iter().map(|x| self.predict(x)).collect();
            order.sort_by(|&a, &b| pred[a].total_cmp(&pred[b]).then(a.cmp(&b)));
        }
        let done = self.costs.iter().filter(|c| c.is_some()).count();
        self.round = order
            .into_iter()
            .filter(|&i| self.costs[i].is_none())
            .take(self.target.saturating_sub(done))
            .collect();
        self.asked = self
            .round
            .iter()
            .map(|&i| self.population[i].clone())
            .collect();
    }

    /// Ends the generation: tells the inner optimizer the whole population's values.
    fn finish(&mut self) {
        let all = self.costs.iter().all(|c| c.is_some());
        let values: Vec<f64> = if all {
            self.costs
                .iter()
                .map(|c| c.unwrap_or(f64::INFINITY))
                .collect()
        } else {
            let pred: Vec<f64> = self.population.iter().map(|x| self.predict(x)).collect();
            let low = pred.iter().copied().fold(f64::INFINITY, f64::min);
            let best = self
                .costs
                .iter()
                .flatten()
                .copied()
                .fold(f64::INFINITY, f64::min);
            pred.iter()
                .zip(&self.costs)
                .map(|(p, c)| match c {
                    Some(c) if !c.is_finite() => *c,
                    _ => p - low + best,
                })
                .collect()
        };
        self.inner.tell(&values);
        self.in_generation = false;
    }
}

impl<O: Optimizer> Optimizer for Surrogate<O> {
    fn ask(&mut self) -> &[DVector<f64>] {
        if !self.in_generation {
            let pop = self.inner.ask();
            if pop.len() != self.population.len() {
                self.archive.clear();
                self.form = Form::Affine;
                self.coef = DVector::zeros(0);
            }
            self.population.clear();
            self.population.extend(pop.iter().cloned());
            self.costs = vec![None; self.population.len()];
            let lambda = self.population.len() as f64;
            let first = (lambda * 0.02).max(3.0 / TRUNCATION - self.archive.len() as f64);
            self.target = (1.0 + first) as usize;
            self.in_generation = true;
        }
        self.plan_round();
        &self.asked
    }

    fn tell(&mut self, costs: &[f64]) {
        assert_eq!(costs.len(), self.round.len());
        let round = std::mem::take(&mut self.round);
        for (&i, &c) in round.iter().zip(costs) {
            self.costs[i] = Some(c);
            if c.is_finite() {
                self.archive.push_front((self.population[i].clone(), c));
            }
        }
        let capacity = self.capacity();
        self.archive.truncate(capacity);
        self.fit();
        let evaluated = self.costs.iter().filter(|c| c.is_some()).count();
        let lambda = self.population.len();
        let k = (1.2 * evaluated as f64).min(0.75 * lambda as f64).max(15.0) as usize;
        if evaluated == lambda || self.kendall(k) >= self.settings.tau {
            self.finish();
        } else {
            self.target += self.target.div_ceil(2);
        }
    }

    fn mean(&self) -> DVector<f64> {
        self.inner.mean()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng;
    use crate::search::{CmaEs, CmaSettings, CurveRecorder, learn};

    fn ellipsoid(x: &DVector<f64>) -> f64 {
        let n = x.len();
        (0..n)
            .map(|i| 1e3f64.powf(i as f64 / (n - 1) as f64) * (x[i] - 0.3).powi(2))
            .sum()
    }

    fn evaluations_to(target: f64, surrogate: bool, seed: u64) -> usize {
        let n = 8;
        let es = CmaEs::new(
            DVector::from_element(n, 0.8),
            0.2,
            None,
            &CmaSettings::default(),
            rng::stream(seed, &[0]),
        );
        let mut rec = CurveRecorder::default();
        if surrogate {
            let mut s = Surrogate::new(es, &SurrogateSettings::default());
            learn(&mut s, |_, _, x| ellipsoid(x), 20_000, &mut [&mut rec]);
        } else {
            let mut es = es;
            learn(&mut es, |_, _, x| ellipsoid(x), 20_000, &mut [&mut rec]);
        }
        let mut best = f64::INFINITY;
        for (i, c) in rec.costs.iter().enumerate() {
            best = best.min(*c);
            if best <= target {
                return i + 1;
            }
        }
        usize::MAX
    }

    #[test]
    fn a_quadratic_model_fits_a_quadratic_exactly() {
        let f = |x: &DVector<f64>| {
            3.0 + x[0] - 2.0 * x[1] + x[0] * x[0] + 0.5 * x[0] * x[1] + 4.0 * x[1] * x[1]
        };
        let es = CmaEs::new(
            DVector::zeros(2),
            1.0,
            None,
            &CmaSettings::default(),
            rng::stream(1, &[0]),
        );
        let mut s = Surrogate::new(es, &SurrogateSettings::default());
        let mut r = rng::stream(2, &[0]);
        for _ in 0..3 {
            let _ = s.ask();
            let pts: Vec<DVector<f64>> = s.asked.clone();
            let costs: Vec<f64> = pts.iter().map(f).collect();
            s.tell(&costs);
        }
        // Fill the archive with enough points for the full form.
        s.population = vec![DVector::zeros(2); 6];
        for _ in 0..20 {
            let x = DVector::from_fn(2, |_, _| r.normal());
            let c = f(&x);
            s.archive.push_front((x, c));
        }
        s.fit();
        assert_eq!(s.form, Form::Full);
        for _ in 0..10 {
            let x = DVector::from_fn(2, |_, _| 3.0 * r.normal());
            assert!((s.predict(&x) - f(&x)).abs() < 1e-8 * f(&x).abs().max(1.0));
        }
    }

    #[test]
    fn the_surrogate_saves_most_evaluations_on_an_ellipsoid() {
        // Hansen (2019) reports savings of a factor of about 5 or more on the
        // ellipsoid in low dimension.
        for seed in 1..=3 {
            let plain = evaluations_to(1e-8, false, seed);
            let lq = evaluations_to(1e-8, true, seed);
            assert!(
                lq * 3 < plain,
                "seed {seed}: {lq} with the surrogate, {plain} without"
            );
        }
    }
}
