//! Costs on leaving a learned model's data (issue 10). [`Supported`]: where the data
//! density `L(x)` ([`DataSupport`]) falls below `L_0`, the stage pays `λ (L_0 − L(x))²`,
//! linearised in `L` (Gauss-Newton), so that a plan on the model stays where the model has
//! seen data. [`Imitating`]: each control pays `λ_u ‖u_k − ū_k‖²` for leaving a reference
//! sequence of torques, one the robot executed, so that the plan's torques stay where the
//! model has seen their effect: a trust region around an executed roll-out. [`Tracking`]:
//! each state pays `Σ_i w_i (x_{k,i} − x̄_{k,i})²` for leaving a reference trajectory, a
//! trust region on where the model has data rather than on the torques.

use super::{StageCost, StageQuad, penalised_bound};
use crate::dynamics::DataSupport;
use nalgebra::{SMatrix, SVector};

/// `inner` plus `λ_u ‖u_k − ū_k‖²` on every step with a control.
#[derive(Clone, Debug)]
pub struct Imitating<'a, C, const NU: usize> {
    /// The cost without it.
    pub inner: C,
    /// `ū_k`, one per step with a control.
    pub reference: &'a [SVector<f64, NU>],
    /// `λ_u` (per squared control unit and step).
    pub weight: f64,
}

impl<C, const NX: usize, const NU: usize> StageCost<NX, NU> for Imitating<'_, C, NU>
where
    C: StageCost<NX, NU>,
{
    fn cost(&self, k: usize, x: &SVector<f64, NX>, u: Option<&SVector<f64, NU>>) -> f64 {
        let c = self.inner.cost(k, x, u);
        match (u, self.reference.get(k)) {
            (Some(u), Some(r)) => c + self.weight * (u - r).norm_squared(),
            _ => c,
        }
    }

    fn lower_bound(&self) -> f64 {
        penalised_bound(self.inner.lower_bound(), self.weight >= 0.0)
    }

    fn quadratise(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: Option<&SVector<f64, NU>>,
    ) -> StageQuad<NX, NU> {
        let mut q = self.inner.quadratise(k, x, u);
        if let (Some(_), Some(r)) = (u, self.reference.get(k)) {
            // λ_u ‖u − ū‖² = uᵀ(λ_u I)u − 2 λ_u ūᵀu + c.
            q.h_mat += self.weight * SMatrix::<f64, NU, NU>::identity();
            q.h_vec += self.weight * r;
        }
        q
    }
}

/// `inner` plus `Σ_i w_i (x_{k,i} − x̄_{k,i})²` on every step with a reference state.
#[derive(Clone, Debug)]
pub struct Tracking<'a, C, const NX: usize> {
    /// The cost without it.
    pub inner: C,
    /// `x̄_k`, one per step.
    pub reference: &'a [SVector<f64, NX>],
    /// `w_i`, per squared state unit and step (all 0: `inner` alone, to the bit).
    pub weights: SVector<f64, NX>,
}

impl<C, const NX: usize, const NU: usize> StageCost<NX, NU> for Tracking<'_, C, NX>
where
    C: StageCost<NX, NU>,
{
    fn cost(&self, k: usize, x: &SVector<f64, NX>, u: Option<&SVector<f64, NU>>) -> f64 {
        let c = self.inner.cost(k, x, u);
        match self.reference.get(k) {
            Some(r) if self.weights.iter().any(|w| *w != 0.0) => {
                let d = x - r;
                c + d.component_mul(&d).dot(&self.weights)
            }
            _ => c,
        }
    }

    fn lower_bound(&self) -> f64 {
        penalised_bound(
            self.inner.lower_bound(),
            self.weights.iter().all(|w| *w >= 0.0),
        )
    }

    fn quadratise(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: Option<&SVector<f64, NU>>,
    ) -> StageQuad<NX, NU> {
        let mut q = self.inner.quadratise(k, x, u);
        if let Some(r) = self.reference.get(k)
            && self.weights.iter().any(|w| *w != 0.0)
        {
            // Σ w_i (x_i − x̄_i)² = xᵀ diag(w) x − 2 (w ∘ x̄)ᵀx + c.
            for i in 0..NX {
                q.r_mat[(i, i)] += self.weights[i];
            }
            q.r_vec += self.weights.component_mul(r);
        }
        q
    }
}

/// `inner` plus the cost of leaving `support`'s data.
#[derive(Clone, Debug)]
pub struct Supported<'a, C, S> {
    /// The cost without it.
    pub inner: C,
    /// The model whose data count.
    pub support: &'a S,
    /// λ.
    pub weight: f64,
    /// `L_0`: the log data density below which a state pays.
    pub log_min: f64,
}

impl<C, S, const NX: usize, const NU: usize> StageCost<NX, NU> for Supported<'_, C, S>
where
    C: StageCost<NX, NU>,
    S: DataSupport<NX>,
{
    fn cost(&self, k: usize, x: &SVector<f64, NX>, u: Option<&SVector<f64, NU>>) -> f64 {
        let (l, _) = self.support.log_support(x);
        let short = (self.log_min - l).max(0.0);
        self.inner.cost(k, x, u) + self.weight * short * short
    }

    fn lower_bound(&self) -> f64 {
        penalised_bound(self.inner.lower_bound(), self.weight >= 0.0)
    }

    fn quadratise(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: Option<&SVector<f64, NU>>,
    ) -> StageQuad<NX, NU> {
        let mut q = self.inner.quadratise(k, x, u);
        let (l, g) = self.support.log_support(x);
        let short = self.log_min - l;
        if short > 0.0 && short.is_finite() {
            // λ (L_0 − L(x0) − gᵀ(x − x0))² = xᵀ(λ g gᵀ)x − 2 λ (gᵀx0 + L_0 − L) gᵀx + c.
            q.r_mat += self.weight * g * g.transpose();
            q.r_vec += self.weight * (g.dot(x) + short) * g;
        }
        q
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    /// Data in a Gaussian blob at the origin: `L(x) = −½ |x|²`.
    struct Blob;
    impl DataSupport<2> for Blob {
        fn log_support(&self, x: &Vector2<f64>) -> (f64, Vector2<f64>) {
            (-0.5 * x.norm_squared(), -x)
        }
    }

    /// A cost that is zero everywhere.
    struct Zero;
    impl StageCost<2, 1> for Zero {
        fn cost(&self, _: usize, _: &Vector2<f64>, _: Option<&nalgebra::Vector1<f64>>) -> f64 {
            0.0
        }
        fn quadratise(
            &self,
            _: usize,
            _: &Vector2<f64>,
            _: Option<&nalgebra::Vector1<f64>>,
        ) -> StageQuad<2, 1> {
            StageQuad::zero()
        }
    }

    /// Inside the data nothing is paid; outside, the cost is `λ (L_0 − L)²` and its
    /// quadratic model `xᵀRx − 2rᵀx` has the cost's gradient at the point (by finite
    /// differences) and a Gauss-Newton curvature that pulls towards the data.
    #[test]
    fn leaving_the_data_costs_and_the_quadratic_model_has_its_gradient() {
        let c = Supported {
            inner: Zero,
            support: &Blob,
            weight: 3.0,
            log_min: -0.5,
        };
        let inside = Vector2::new(0.3, -0.4);
        assert_eq!(c.cost(0, &inside, None), 0.0);
        assert_eq!(
            c.quadratise(0, &inside, None).r_mat,
            nalgebra::Matrix2::zeros()
        );
        let x = Vector2::new(1.5, -0.8);
        let short: f64 = -0.5 + 0.5 * x.norm_squared();
        assert!((c.cost(0, &x, None) - 3.0 * short * short).abs() < 1e-12);
        let q = c.quadratise(0, &x, None);
        let model_grad = 2.0 * q.r_mat * x - 2.0 * q.r_vec;
        for i in 0..2 {
            let mut e = Vector2::zeros();
            e[i] = 1e-6;
            let fd = (c.cost(0, &(x + e), None) - c.cost(0, &(x - e), None)) / 2e-6;
            assert!(
                (model_grad[i] - fd).abs() < 1e-5 * fd.abs().max(1.0),
                "{i}: {model_grad} {fd}"
            );
        }
        // Positive semi-definite, and a step along −∇ of the model lowers the cost.
        assert!(q.r_mat.symmetric_eigenvalues().min() >= -1e-12);
        let step = x - 1e-3 * model_grad;
        assert!(c.cost(0, &step, None) < c.cost(0, &x, None));
    }

    /// The imitation term is quadratic, so its model is exact: `uᵀHu − 2hᵀu` differs from
    /// the cost by a constant at every `u`; the last step (no control) and steps past
    /// the reference pay nothing.
    #[test]
    fn imitating_a_reference_is_an_exact_quadratic_in_the_control() {
        let reference = [nalgebra::Vector1::new(2.0), nalgebra::Vector1::new(-1.0)];
        let c = Imitating {
            inner: Zero,
            reference: &reference,
            weight: 0.5,
        };
        let x = Vector2::new(0.1, 0.2);
        for (k, r) in reference.iter().enumerate() {
            let q = c.quadratise(k, &x, Some(&nalgebra::Vector1::new(0.0)));
            let model = |u: f64| q.h_mat[(0, 0)] * u * u - 2.0 * q.h_vec[0] * u;
            let offset = c.cost(k, &x, Some(&nalgebra::Vector1::new(0.0))) - model(0.0);
            for u in [-3.0, 0.7, 5.0] {
                let exact = 0.5 * (u - r[0]).powi(2);
                assert!((c.cost(k, &x, Some(&nalgebra::Vector1::new(u))) - exact).abs() < 1e-12);
                assert!((model(u) + offset - exact).abs() < 1e-12, "{k} {u}");
            }
        }
        assert_eq!(c.cost(1, &x, None), 0.0);
        assert_eq!(c.cost(2, &x, Some(&nalgebra::Vector1::new(4.0))), 0.0);
    }

    /// The tracking term is an exact quadratic in the state, as the imitation term is in the
    /// control; with zero weights the cost and its model are the inner ones.
    #[test]
    fn tracking_a_reference_is_an_exact_quadratic_in_the_state() {
        let reference = [Vector2::new(1.0, -2.0), Vector2::new(0.5, 0.0)];
        let c = Tracking {
            inner: Zero,
            reference: &reference,
            weights: Vector2::new(3.0, 0.25),
        };
        let u = nalgebra::Vector1::new(0.0);
        for (k, r) in reference.iter().enumerate() {
            let q = StageCost::<2, 1>::quadratise(&c, k, &Vector2::zeros(), Some(&u));
            let model = |x: &Vector2<f64>| (x.transpose() * q.r_mat * x)[0] - 2.0 * q.r_vec.dot(x);
            let offset = c.cost(k, &Vector2::zeros(), Some(&u)) - model(&Vector2::zeros());
            for x in [Vector2::new(-3.0, 0.7), Vector2::new(5.0, 1.5)] {
                let exact = 3.0 * (x[0] - r[0]).powi(2) + 0.25 * (x[1] - r[1]).powi(2);
                assert!((c.cost(k, &x, Some(&u)) - exact).abs() < 1e-12);
                assert!((model(&x) + offset - exact).abs() < 1e-12, "{k} {x}");
            }
        }
        assert_eq!(c.cost(2, &Vector2::new(4.0, 4.0), Some(&u)), 0.0);
        let off = Tracking {
            weights: Vector2::zeros(),
            ..c
        };
        assert_eq!(off.cost(0, &Vector2::new(4.0, 4.0), Some(&u)), 0.0);
        assert_eq!(
            StageCost::<2, 1>::quadratise(&off, 0, &Vector2::new(4.0, 4.0), Some(&u)).r_vec,
            Vector2::zeros()
        );
    }
}
