//! Policy search: algorithms that learn parameters from one scalar cost per episode,
//! behind one ask/tell interface ([`Optimizer`]), and the executor that owns the loop
//! ([`learn`]) with observers that watch it (as in argmin).

pub mod cmaes;
pub mod pi2;
pub mod surrogate;

pub use cmaes::{CmaEs, CmaSettings};
pub use pi2::{Pi2Settings, StepObjective, learn_pi2};
pub use surrogate::{Surrogate, SurrogateSettings};

use nalgebra::DVector;

/// A named box of parameters in natural units (seconds, positions, log10 precisions).
/// Search algorithms work in the box normalised to `[0, 1]^n`, over the free parameters
/// only: a parameter whose bounds are equal is fixed at that value.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamSpace {
    /// Parameter names.
    pub names: Vec<String>,
    /// Lower bounds.
    pub lower: Vec<f64>,
    /// Upper bounds.
    pub upper: Vec<f64>,
}

impl ParamSpace {
    /// A box from names and bounds of equal lengths.
    pub fn new(names: &[&str], lower: &[f64], upper: &[f64]) -> Self {
        assert!(names.len() == lower.len() && names.len() == upper.len());
        Self {
            names: names.iter().map(|s| s.to_string()).collect(),
            lower: lower.to_vec(),
            upper: upper.to_vec(),
        }
    }

    /// The number of parameters.
    pub fn dim(&self) -> usize {
        self.names.len()
    }

    /// The space with parameter `name` fixed at `value` (inside its box).
    pub fn fix(mut self, name: &str, value: f64) -> Self {
        if let Some(i) = self.names.iter().position(|n| n == name) {
            self.lower[i] = value;
            self.upper[i] = value;
        }
        self
    }

    /// The indices of the free parameters, the ones a search moves.
    fn free(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.dim()).filter(|&i| self.upper[i] > self.lower[i])
    }

    /// The number of free parameters: the search space's dimension.
    pub fn search_dim(&self) -> usize {
        self.free().count()
    }

    /// The centre of the box.
    pub fn centre(&self) -> Vec<f64> {
        self.lower
            .iter()
            .zip(&self.upper)
            .map(|(l, u)| 0.5 * (l + u))
            .collect()
    }

    /// Checks a parameter vector: its length, finiteness and bounds, naming the first
    /// parameter that is off.
    pub fn check(&self, theta: &[f64]) -> Result<(), String> {
        if theta.len() != self.dim() {
            return Err(format!(
                "expected {} parameters, got {}",
                self.dim(),
                theta.len()
            ));
        }
        for (i, &v) in theta.iter().enumerate() {
            let (l, u) = (self.lower[i], self.upper[i]);
            // A tiny tolerance for values written to text and read back.
            let tol = 1e-9 * (u - l).max(l.abs().max(1.0));
            if !(v.is_finite() && v >= l - tol && v <= u + tol) {
                return Err(format!(
                    "parameter {} = {} is outside its range [{}, {}]",
                    self.names[i], v, l, u
                ));
            }
        }
        Ok(())
    }

    /// Natural units to the unit box of the free parameters.
    pub fn to_unit(&self, theta: &[f64]) -> DVector<f64> {
        DVector::from_iterator(
            self.search_dim(),
            self.free()
                .map(|i| (theta[i] - self.lower[i]) / (self.upper[i] - self.lower[i])),
        )
    }

    /// The unit box of the free parameters to natural units (fixed ones at their value).
    pub fn from_unit(&self, z: &DVector<f64>) -> Vec<f64> {
        let mut theta = self.lower.clone();
        for (k, i) in self.free().enumerate() {
            theta[i] = self.lower[i] + z[k] * (self.upper[i] - self.lower[i]);
        }
        theta
    }
}

/// An episode-based policy-search algorithm: it proposes points, is told their costs.
///
/// The points an algorithm returns from `ask` are the points to evaluate, and the
/// points told are exactly those (bound handling happens before `ask` returns).
pub trait Optimizer {
    /// The next population to evaluate, in the optimizer's own memory (reused: nothing
    /// is allocated per sample).
    fn ask(&mut self) -> &[DVector<f64>];
    /// The costs of the points returned by the last `ask`, in the same order.
    fn tell(&mut self, costs: &[f64]);
    /// The current estimate of the optimum (the search distribution's mean).
    fn mean(&self) -> DVector<f64>;
}

/// One evaluated point, as observers see it.
#[derive(Clone, Copy, Debug)]
pub struct Evaluation<'a> {
    /// The 1-based episode (evaluation) count.
    pub episode: usize,
    /// The point, in the optimizer's coordinates.
    pub point: &'a DVector<f64>,
    /// Its cost.
    pub cost: f64,
    /// The optimizer's estimate of the optimum when the point was proposed
    /// ([`Optimizer::mean`]).
    pub mean: &'a DVector<f64>,
}

/// Watches a learning loop.
pub trait Observer {
    /// Called after every evaluation.
    fn observe(&mut self, evaluation: &Evaluation<'_>);
}

/// Records every cost and the best point so far: the learning curve.
#[derive(Clone, Debug, Default)]
pub struct CurveRecorder {
    /// The cost of every evaluation, in order.
    pub costs: Vec<f64>,
    /// The best point so far and its cost.
    pub best: Option<(DVector<f64>, f64)>,
}

impl Observer for CurveRecorder {
    fn observe(&mut self, e: &Evaluation<'_>) {
        self.costs.push(e.cost);
        if self.best.as_ref().is_none_or(|(_, c)| e.cost < *c) {
            self.best = Some((e.point.clone(), e.cost));
        }
    }
}

/// The executor: asks, evaluates, tells, until `episodes` evaluations are made. The last
/// population is cut to the budget (its partial generation is not told). `evaluate` gets
/// the 1-based episode and the 0-based generation (the `ask` it came from) with the point.
pub fn learn<O, F>(
    optimizer: &mut O,
    mut evaluate: F,
    episodes: usize,
    observers: &mut [&mut dyn Observer],
) where
    O: Optimizer + ?Sized,
    F: FnMut(usize, usize, &DVector<f64>) -> f64,
{
    let mut episode = 0;
    let mut generation = 0;
    let mut costs = Vec::new();
    while episode < episodes {
        let mean = optimizer.mean();
        let points = optimizer.ask();
        let full = points.len();
        costs.clear();
        for p in points {
            if episode == episodes {
                break;
            }
            episode += 1;
            let c = evaluate(episode, generation, p);
            for o in observers.iter_mut() {
                o.observe(&Evaluation {
                    episode,
                    point: p,
                    cost: c,
                    mean: &mean,
                });
            }
            costs.push(c);
        }
        if costs.len() == full {
            optimizer.tell(&costs);
        }
        generation += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_parameters_leave_the_search_space_and_keep_their_value() {
        let space =
            ParamSpace::new(&["a", "b", "c"], &[0.0, -1.0, 2.0], &[1.0, 1.0, 4.0]).fix("b", 0.25);
        assert_eq!((space.dim(), space.search_dim()), (3, 2));
        let theta = [0.5, 0.25, 3.5];
        let z = space.to_unit(&theta);
        assert_eq!(z.as_slice(), &[0.5, 0.75]);
        assert_eq!(space.from_unit(&z), theta.to_vec());
        assert_eq!(space.from_unit(&DVector::from_element(2, 1.0))[1], 0.25);
        assert!(space.check(&theta).is_ok());
        assert!(space.check(&[0.5, 0.3, 3.5]).is_err());
    }
}
