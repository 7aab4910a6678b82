//! PI² (Theodorou, Buchli, Schaal 2010), the original step-based algorithm, for policies
//! that are linear in their parameters at every time step (a DMP's forcing term
//! `f_t = g_t'(θ + ε_t)`).
//!
//! One update: K roll-outs, each with its own exploration noise `ε_{k,t} ~ N(0, σ² I)` on
//! the parameters at every control step; the cost-to-go `S_{k,i} = Σ_{j ≥ i} c_{k,j}` of
//! every roll-out at every step; probabilities
//! `P_{k,i} ∝ exp(-λ (S_{k,i} - min_k S_i) / (max_k S_i - min_k S_i))`; the per-step update
//! `δθ_i = Σ_k P_{k,i} M_i ε_{k,i}` with `M_i = g_i g_i' / (g_i' g_i)` (the projection onto
//! the basis active at step i, control-cost matrix R = I); and the time average
//! `δθ_j = Σ_i (N - i) a_{j,i} δθ_{i,j} / Σ_i (N - i) a_{j,i}`, with `a_{j,i}` the normalised
//! activation of basis j at step i, which favours early steps. The parameter control
//! cost `θ'Rθ` of the original is left out (the task's own cost has a control term).
//! The exploration noise decays geometrically per update.

use super::{Evaluation, Observer};
use crate::rng::Rng;
use nalgebra::DVector;
use serde::{Deserialize, Serialize};

/// PI²'s meta-parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Pi2Settings {
    /// Roll-outs per update K.
    pub rollouts: usize,
    /// Initial standard deviation of the exploration noise on each parameter.
    pub noise: f64,
    /// Factor applied to the exploration noise after every update.
    pub decay: f64,
    /// The temperature λ of the probabilities.
    pub lambda: f64,
}

impl Default for Pi2Settings {
    fn default() -> Self {
        Self {
            rollouts: 10,
            noise: 20.0,
            decay: 0.995,
            lambda: 10.0,
        }
    }
}

/// What PI² needs of a task and policy: per-step features and per-step costs.
pub trait StepObjective: Sync {
    /// Number of learned parameters.
    fn dim(&self) -> usize;
    /// Number of control steps N.
    fn steps(&self) -> usize;
    /// The features `g_t` of step t, of a length K that divides [`Self::dim`]: the
    /// parameters are consecutive blocks of K, one per degree of freedom, each with its
    /// own forcing term `g_t'θ_b`; the update projects each block's noise on its own.
    fn features(&self, t: usize) -> &[f64];
    /// The normalised basis activations at step t, for the time average.
    fn activations(&self, t: usize) -> &[f64];
    /// Clamps parameters into their valid box.
    fn clamp(&self, theta: &mut [f64]);
    /// The cost incurred at every step (length N + 1: the last entry is the terminal
    /// cost) of one episode whose parameters at step t are `theta + eps[t]`; roll-out `i`
    /// of the episode draws its task noise from `noise(i)`.
    fn step_costs(&self, theta: &[f64], eps: &[Vec<f64>], noise: &dyn Fn(usize) -> Rng)
    -> Vec<f64>;
}

/// Runs PI² from `theta` for `episodes` exploratory episodes; `noise(e)` makes the task
/// noise for episode `e`. Observers see every episode's cost. Returns the final
/// parameters.
pub fn learn_pi2<O: StepObjective + ?Sized>(
    obj: &O,
    mut theta: Vec<f64>,
    settings: &Pi2Settings,
    rng: &mut Rng,
    episodes: usize,
    noise: &dyn Fn(usize, usize) -> Rng,
    observers: &mut [&mut dyn Observer],
) -> Vec<f64> {
    let (n, d, k) = (obj.steps(), obj.dim(), settings.rollouts.max(2));
    let mut sigma = settings.noise;
    let mut episode = 0;
    let mut eps_all: Vec<Vec<Vec<f64>>> = vec![vec![vec![0.0; d]; n]; k];
    let mut costs: Vec<Vec<f64>> = vec![vec![]; k];
    let point = |t: &[f64]| DVector::from_column_slice(t);
    while episode < episodes {
        let batch = k.min(episodes - episode);
        for r in 0..batch {
            episode += 1;
            for step in eps_all[r].iter_mut() {
                for e in step.iter_mut() {
                    *e = sigma * rng.normal();
                }
            }
            let e_now = episode;
            costs[r] = obj.step_costs(&theta, &eps_all[r], &|i| noise(e_now, i));
            let total: f64 = costs[r].iter().sum();
            let p = point(&theta);
            for o in observers.iter_mut() {
                o.observe(&Evaluation {
                    episode,
                    point: &p,
                    cost: total,
                    mean: &p,
                });
            }
        }
        if batch < k {
            break;
        }
        // Cost-to-go of every roll-out at every step.
        let to_go: Vec<Vec<f64>> = costs
            .iter()
            .map(|c| {
                let mut acc = 0.0;
                let mut s: Vec<f64> = c
                    .iter()
                    .rev()
                    .map(|v| {
                        acc += v;
                        acc
                    })
                    .collect();
                s.reverse();
                s
            })
            .collect();
        let mut num = vec![0.0; d];
        let mut den = vec![0.0; d];
        for i in 0..n {
            let (lo, hi) = to_go
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| {
                    (a.min(s[i]), b.max(s[i]))
                });
            let range = (hi - lo).max(1e-12);
            let w: Vec<f64> = to_go
                .iter()
                .map(|s| (-settings.lambda * (s[i] - lo) / range).exp())
                .collect();
            let wsum: f64 = w.iter().sum();
            let g = obj.features(i);
            let gg: f64 = g.iter().map(|x| x * x).sum::<f64>().max(1e-300);
            let act = obj.activations(i);
            let time_weight = (n - i) as f64;
            let per = g.len();
            for b in 0..d / per {
                // δθ_{b,i} = Σ_k P_k g (g'ε_{k,b}) / (g'g)
                let mut proj = 0.0;
                for r in 0..k {
                    let e = &eps_all[r][i][b * per..(b + 1) * per];
                    let ge: f64 = g.iter().zip(e).map(|(a, b)| a * b).sum();
                    proj += w[r] / wsum * ge / gg;
                }
                for j in 0..per {
                    num[b * per + j] += time_weight * act[j] * g[j] * proj;
                    den[b * per + j] += time_weight * act[j];
                }
            }
        }
        for j in 0..d {
            if den[j] > 0.0 {
                theta[j] += num[j] / den[j];
            }
        }
        obj.clamp(&mut theta);
        sigma *= settings.decay;
    }
    theta
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng;

    /// A problem whose answer is known: the "forcing term" of every step must equal a
    /// target, `c_t = (g_t'θ_t - y_t)²`, with `y_t = g_t'θ*`.
    struct Track {
        g: Vec<Vec<f64>>,
        a: Vec<Vec<f64>>,
        target: Vec<f64>,
    }

    impl StepObjective for Track {
        fn dim(&self) -> usize {
            3
        }
        fn steps(&self) -> usize {
            self.g.len()
        }
        fn features(&self, t: usize) -> &[f64] {
            &self.g[t]
        }
        fn activations(&self, t: usize) -> &[f64] {
            &self.a[t]
        }
        fn clamp(&self, _theta: &mut [f64]) {}
        fn step_costs(
            &self,
            theta: &[f64],
            eps: &[Vec<f64>],
            _noise: &dyn Fn(usize) -> Rng,
        ) -> Vec<f64> {
            let mut c: Vec<f64> = (0..self.g.len())
                .map(|t| {
                    let f: f64 = self.g[t]
                        .iter()
                        .zip(theta.iter().zip(&eps[t]))
                        .map(|(g, (th, e))| g * (th + e))
                        .sum();
                    let y: f64 = self.g[t].iter().zip(&self.target).map(|(g, w)| g * w).sum();
                    (f - y).powi(2)
                })
                .collect();
            c.push(0.0);
            c
        }
    }

    #[test]
    fn pi2_finds_the_weights_of_a_known_forcing_term() {
        let n = 60;
        let centres = [0.0, 0.5, 1.0];
        let (g, a): (Vec<Vec<f64>>, Vec<Vec<f64>>) = (0..n)
            .map(|t| {
                let x = t as f64 / (n - 1) as f64;
                let psi: Vec<f64> = centres
                    .iter()
                    .map(|c| (-(x - c).powi(2) / 0.08).exp())
                    .collect();
                let s: f64 = psi.iter().sum();
                let a: Vec<f64> = psi.iter().map(|p| p / s).collect();
                (a.clone(), a)
            })
            .unzip();
        let obj = Track {
            g,
            a,
            target: vec![1.0, -2.0, 3.0],
        };
        let settings = Pi2Settings {
            rollouts: 10,
            noise: 1.0,
            decay: 0.99,
            lambda: 10.0,
        };
        let theta = learn_pi2(
            &obj,
            vec![0.0; 3],
            &settings,
            &mut rng::stream(5, &[]),
            4000,
            &|_, _| rng::stream(0, &[]),
            &mut [],
        );
        for (t, w) in theta.iter().zip(&obj.target) {
            assert!((t - w).abs() < 0.1, "{theta:?}");
        }
    }
}
