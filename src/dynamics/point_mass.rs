//! The 1-D point mass of the via-point task (paper section 4.1).

use super::ContinuousDynamics;
use nalgebra::{SMatrix, SVector, Vector1, Vector2};

/// A point mass whose control is its acceleration: `x = [φ, φ̇]`, `ẋ = [φ̇, u / m]`.
#[derive(Clone, Copy, Debug)]
pub struct PointMass {
    /// Mass in kg (1 in the paper; the control is then the acceleration).
    pub mass: f64,
}

impl Default for PointMass {
    fn default() -> Self {
        Self { mass: 1.0 }
    }
}

impl ContinuousDynamics<2, 1> for PointMass {
    fn xdot(&self, x: &Vector2<f64>, u: &Vector1<f64>) -> Vector2<f64> {
        Vector2::new(x[1], u[0] / self.mass)
    }

    fn jacobians(
        &self,
        _x: &Vector2<f64>,
        _u: &Vector1<f64>,
    ) -> (SMatrix<f64, 2, 2>, SVector<f64, 2>) {
        (
            SMatrix::<f64, 2, 2>::new(0.0, 1.0, 0.0, 0.0),
            Vector2::new(0.0, 1.0 / self.mass),
        )
    }

    fn is_linear(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{Dynamics, Euler, numerical_linearisation};

    #[test]
    fn euler_step_is_the_spec_integration() {
        let m = Euler {
            plant: PointMass::default(),
            dt: 0.01,
        };
        let x = Vector2::new(0.3, -2.0);
        let next = m.step(&x, &Vector1::new(5.0));
        // phi' = phi + dt phidot; phidot' = phidot + dt u
        assert!((next[0] - (0.3 - 0.02)).abs() < 1e-15);
        assert!((next[1] - (-2.0 + 0.05)).abs() < 1e-15);
    }

    #[test]
    fn analytic_jacobians_match_numerical_differences() {
        let m = Euler {
            plant: PointMass { mass: 2.0 },
            dt: 0.01,
        };
        let (x, u) = (Vector2::new(0.1, 0.7), Vector1::new(-3.0));
        let an = m.linearise(&x, &u);
        let nu = numerical_linearisation(&m, &x, &u, 1e-6);
        assert!((an.a_mat - nu.a_mat).abs().max() < 1e-9);
        assert!((an.b_mat - nu.b_mat).abs().max() < 1e-9);
    }
}
