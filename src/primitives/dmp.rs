//! The Dynamic Movement Primitive of Pastor et al. (2009), the paper's baseline
//! (appendix A), one transformation system per degree of freedom:
//!
//! `τ ż = α_z β_z (g - y) - α_z z - α_z β_z (g - y_1) s + f(s)`, `τ ẏ = z`, `τ ṡ = -α_s s`,
//! `f(s) = Σ_i Ψ_i(s) w_i s / Σ_i Ψ_i(s)`, `Ψ_i(s) = exp(-(s - c_i)² / (2 σ_i²))`.
//!
//! The `-α_z β_z (g - y_1) s` term is Pastor's: it lets the goal and the start move
//! without the forcing term having to change. The desired trajectory `(y, ẏ = z / τ)` is
//! what a PD law (paper eq. 7) then tracks.

use serde::{Deserialize, Serialize};

/// The DMP's constants (Table A1 for the via-point task, Table A4 for balancing).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DmpConstants {
    /// Number of Gaussian basis functions K.
    pub basis: usize,
    /// Phase decay α_s.
    pub alpha_s: f64,
    /// Spring-damper gain α_z.
    pub alpha_z: f64,
    /// Spring-damper ratio β_z.
    pub beta_z: f64,
    /// Temporal scaling τ.
    pub tau: f64,
    /// Euler sub-steps per control step when integrating the DMP.
    pub substeps: usize,
    /// Where the basis centres lie.
    pub spacing: CentreSpacing,
    /// Each basis width σ_i as a multiple of the distance between neighbouring centres.
    /// 0.4 is the best of {0.2, 0.3, 0.4, 0.5, 1, 2, 4} for DMP-CMA on the noise-free
    /// via-point task (675 against 728 at 1 and 1761 at 4; paper 657.5).
    pub width: f64,
}

/// Where a DMP's basis centres lie.
///
/// The paper and the spec say "equally spaced in s". With the via-point task's τ = 0.1
/// the phase falls from 1 to 0.0067 over the movement, so centres equally spaced in s
/// put 8 of 10 basis functions in the first 0.2 s and none near the via-point at 0.3 s.
/// Measured (widths 0.4 of the spacing): the best DMP CMA-ES finds on the noisy task
/// from an imitation of the optimal PMP costs about 3760 with phase spacing and 1303
/// with time spacing (paper: 1286); without noise DMP-CMA reaches 674 and 675. So pmp
/// spaces the centres equally in time by default and keeps the paper's wording as an
/// option.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CentreSpacing {
    /// Equally spaced in the phase s (the paper's wording): most centres fall early.
    Phase,
    /// Equally spaced in time, `c_i = s(t_i)` (Ijspeert and Schaal's usual choice).
    Time,
}

impl DmpConstants {
    /// Table A1: the via-point task. Integrated by explicit Euler at the control step
    /// (one sub-step), the plant's own integrator, so that imitation and a DMP's tracking
    /// are consistent with the roll-outs; basis centres equally spaced in time (see
    /// [`CentreSpacing`]).
    pub fn via_point() -> Self {
        Self {
            basis: 10,
            alpha_s: 1.0,
            alpha_z: 2.0,
            beta_z: 0.9,
            tau: 0.1,
            substeps: 1,
            spacing: CentreSpacing::Time,
            width: 0.4,
        }
    }

    /// Table A4: the balancing task.
    pub fn balance() -> Self {
        Self {
            basis: 10,
            alpha_s: 1.0,
            alpha_z: 5.0,
            beta_z: 5.0,
            tau: 1.0,
            substeps: 1,
            spacing: CentreSpacing::Time,
            width: 0.4,
        }
    }
}

/// A DMP over a fixed horizon of `steps` states spaced `dt` apart.
///
/// Basis centres lie as [`DmpConstants::spacing`] says; every width `σ_i` is
/// [`DmpConstants::width`] times the distance to the neighbouring centre, a choice the
/// paper leaves open.
#[derive(Clone, Debug, PartialEq)]
pub struct Dmp {
    /// The constants.
    pub constants: DmpConstants,
    /// Control step.
    pub dt: f64,
    /// Number of states.
    pub steps: usize,
    centres: Vec<f64>,
    widths: Vec<f64>,
    /// The phase at every state (integrated as the transformation system is).
    phase: Vec<f64>,
    /// The normalised features `Ψ_i(s) s / Σ Ψ(s)` at every state, row-major.
    features: Vec<f64>,
    /// The normalised activations `Ψ_i(s) / Σ Ψ(s)` at every state, row-major.
    activations: Vec<f64>,
}

impl Dmp {
    /// A DMP for `steps` states spaced `dt` apart.
    pub fn new(constants: DmpConstants, dt: f64, steps: usize) -> Self {
        let h = dt / constants.substeps as f64;
        let mut phase = Vec::with_capacity(steps);
        let mut s = 1.0;
        for _ in 0..steps {
            phase.push(s);
            for _ in 0..constants.substeps {
                s += h * (-constants.alpha_s * s / constants.tau);
            }
        }
        let k = constants.basis;
        let s_end = *phase.last().unwrap_or(&1.0);
        let spacing = if k > 1 {
            (1.0 - s_end) / (k - 1) as f64
        } else {
            1.0
        };
        let (centres, widths): (Vec<f64>, Vec<f64>) = match constants.spacing {
            CentreSpacing::Phase => (0..k)
                .map(|i| (s_end + spacing * i as f64, spacing * constants.width))
                .unzip(),
            CentreSpacing::Time => {
                let t_end = (steps.max(2) - 1) as f64 * dt;
                let c: Vec<f64> = (0..k)
                    .map(|i| {
                        (-constants.alpha_s * t_end * i as f64
                            / (k.max(2) - 1) as f64
                            / constants.tau)
                            .exp()
                    })
                    .collect();
                // Each width is the distance to the next centre (the last takes its neighbour's).
                let w: Vec<f64> = (0..k)
                    .map(|i| {
                        let d = if i + 1 < k {
                            (c[i] - c[i + 1]).abs()
                        } else {
                            (c[i - 1] - c[i]).abs()
                        };
                        d * constants.width
                    })
                    .collect();
                (c, w)
            }
        };
        let mut dmp = Self {
            constants,
            dt,
            steps,
            centres,
            widths,
            phase,
            features: vec![],
            activations: vec![],
        };
        let mut feats = vec![0.0; steps * k];
        let mut acts = vec![0.0; steps * k];
        for (t, (row, act)) in feats.chunks_mut(k).zip(acts.chunks_mut(k)).enumerate() {
            dmp.basis_at(dmp.phase[t], row);
            dmp.activations(dmp.phase[t], act);
            let sum: f64 = act.iter().sum::<f64>().max(1e-300);
            act.iter_mut().for_each(|a| *a /= sum);
        }
        dmp.features = feats;
        dmp.activations = acts;
        dmp
    }

    /// The basis activations `Ψ_i(s)`, unnormalised.
    pub fn activations(&self, s: f64, out: &mut [f64]) {
        for ((o, c), w) in out.iter_mut().zip(&self.centres).zip(&self.widths) {
            *o = (-(s - c).powi(2) / (2.0 * w * w)).exp();
        }
    }

    /// The features `Ψ_i(s) s / Σ_j Ψ_j(s)`, so that `f(s) = features · w`.
    pub fn basis_at(&self, s: f64, out: &mut [f64]) {
        self.activations(s, out);
        let sum: f64 = out.iter().sum::<f64>().max(1e-300);
        for o in out.iter_mut() {
            *o *= s / sum;
        }
    }

    /// The features at state index `t`.
    pub fn features(&self, t: usize) -> &[f64] {
        let k = self.constants.basis;
        &self.features[t * k..(t + 1) * k]
    }

    /// The normalised activations `Ψ_i / Σ Ψ` at state index `t`.
    pub fn normalised_activations(&self, t: usize) -> &[f64] {
        let k = self.constants.basis;
        &self.activations[t * k..(t + 1) * k]
    }

    /// The phase at state index `t`.
    pub fn phase(&self, t: usize) -> f64 {
        self.phase[t]
    }

    /// Integrates the transformation system from `y1` towards `g`; the forcing term at
    /// control step `t` has the weights `weights(t)` (constant for a plain DMP, perturbed
    /// per step for PI²). Returns the desired positions and velocities at every state.
    pub fn rollout_with<'a>(
        &self,
        y1: f64,
        g: f64,
        weights: impl Fn(usize) -> &'a [f64],
    ) -> (Vec<f64>, Vec<f64>) {
        let c = &self.constants;
        let h = self.dt / c.substeps as f64;
        let (mut y, mut z) = (y1, 0.0);
        let mut ys = Vec::with_capacity(self.steps);
        let mut vs = Vec::with_capacity(self.steps);
        for t in 0..self.steps {
            ys.push(y);
            vs.push(z / c.tau);
            if t + 1 == self.steps {
                break;
            }
            let w = weights(t);
            let mut s = self.phase[t];
            let mut buf = [0.0; 64];
            let feats = &mut buf[..c.basis];
            for _ in 0..c.substeps {
                self.basis_at(s, feats);
                let f: f64 = feats.iter().zip(w).map(|(a, b)| a * b).sum();
                let zdot = (c.alpha_z * c.beta_z * (g - y)
                    - c.alpha_z * z
                    - c.alpha_z * c.beta_z * (g - y1) * s
                    + f)
                    / c.tau;
                let ydot = z / c.tau;
                z += h * zdot;
                y += h * ydot;
                s += h * (-c.alpha_s * s / c.tau);
            }
        }
        (ys, vs)
    }

    /// [`Dmp::rollout_with`] with constant weights.
    pub fn rollout(&self, y1: f64, g: f64, weights: &[f64]) -> (Vec<f64>, Vec<f64>) {
        self.rollout_with(y1, g, |_| weights)
    }

    /// Imitation: the weights whose forcing term best reproduces a trajectory given by
    /// its positions and velocities at every state, by least squares on the forcing
    /// term the trajectory needs (`f = τ ż - α_z β_z (g - y) + α_z z + α_z β_z (g - y_1) s`,
    /// `z = τ ẏ`), with a tiny ridge term.
    pub fn imitate(&self, positions: &[f64], velocities: &[f64], g: f64) -> Vec<f64> {
        use nalgebra::{DMatrix, DVector};
        let c = &self.constants;
        let k = c.basis;
        let y1 = positions[0];
        let n = self.steps - 1;
        let mut a = DMatrix::<f64>::zeros(n, k);
        let mut b = DVector::<f64>::zeros(n);
        for t in 0..n {
            let z = c.tau * velocities[t];
            let zdot = c.tau * (velocities[t + 1] - velocities[t]) / self.dt;
            let s = self.phase[t];
            b[t] = c.tau * zdot - c.alpha_z * c.beta_z * (g - positions[t])
                + c.alpha_z * z
                + c.alpha_z * c.beta_z * (g - y1) * s;
            for (j, v) in self.features(t).iter().enumerate() {
                a[(t, j)] = *v;
            }
        }
        let ata = a.transpose() * &a + DMatrix::identity(k, k) * 1e-10;
        let atb = a.transpose() * b;
        ata.cholesky()
            .map(|ch| ch.solve(&atb).iter().copied().collect())
            .unwrap_or_else(|| vec![0.0; k])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_forcing_it_converges_to_the_goal() {
        let dmp = Dmp::new(
            DmpConstants {
                tau: 0.1,
                ..DmpConstants::balance()
            },
            0.01,
            300,
        );
        let (y, v) = dmp.rollout(0.2, 1.0, &[0.0; 10]);
        assert!(
            (y[299] - 1.0).abs() < 1e-3 && v[299].abs() < 1e-2,
            "{} {}",
            y[299],
            v[299]
        );
        assert_eq!(y[0], 0.2);
    }

    #[test]
    fn imitation_reproduces_a_smooth_movement() {
        // A minimum-jerk movement from 0 to 1 over the via-point task's 0.5 s.
        let dmp = Dmp::new(DmpConstants::via_point(), 0.01, 50);
        let big_t = 0.49;
        let (pos, vel): (Vec<f64>, Vec<f64>) = (0..50)
            .map(|t| {
                let r = (t as f64 * 0.01) / big_t;
                (
                    10.0 * r.powi(3) - 15.0 * r.powi(4) + 6.0 * r.powi(5),
                    (30.0 * r.powi(2) - 60.0 * r.powi(3) + 30.0 * r.powi(4)) / big_t,
                )
            })
            .unzip();
        let w = dmp.imitate(&pos, &vel, 1.0);
        let (y, _) = dmp.rollout(0.0, 1.0, &w);
        let err = y
            .iter()
            .zip(&pos)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 0.02, "largest position error {err}");
    }
}
