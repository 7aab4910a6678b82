//! Roll-outs of a controller on any task, and what every evaluation reports of them: the
//! engine behind `evaluate`, `generalize` and the assessment of learned policies.

use crate::dynamics::Controller;
use crate::output::mean_std;
use crate::rng::{purpose, stream};
use crate::tasks::{Rollout, Task};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `n` roll-outs of `controller` on `task`; roll-out `i` draws its noise from the
/// evaluation stream `(seed, EVAL_NOISE, path.., i)`, so two policies evaluated with the
/// same seed meet the same noise.
pub fn rollouts<T, const NX: usize, const NU: usize>(
    task: &T,
    controller: &dyn Controller<NX, NU>,
    n: usize,
    seed: u64,
    path: &[u64],
) -> Vec<Rollout<NX, NU>>
where
    T: Task<NX, NU> + ?Sized,
{
    task.rollouts(controller, n, &|i| {
        let p: Vec<u64> = std::iter::once(purpose::EVAL_NOISE)
            .chain(path.iter().copied())
            .chain([i as u64])
            .collect();
        stream(seed, &p)
    })
}

/// The cost of a set of roll-outs: its mean and spread, its labelled components, falls.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CostSummary {
    /// Mean extrinsic cost.
    pub cost_mean: f64,
    /// Its standard deviation over roll-outs.
    pub cost_std: f64,
    /// The standard error of the mean.
    pub cost_sem: f64,
    /// Roll-outs.
    pub rollouts: usize,
    /// Roll-outs that failed (the robot fell).
    pub fallen: usize,
    /// The mean of every labelled component of the cost.
    pub components_mean: BTreeMap<String, f64>,
}

impl CostSummary {
    /// The summary of `rollouts` (at least one).
    pub fn of<const NX: usize, const NU: usize>(rollouts: &[Rollout<NX, NU>]) -> Self {
        let costs: Vec<f64> = rollouts.iter().map(|r| r.cost.total()).collect();
        let (cost_mean, cost_std) = mean_std(&costs);
        let labels = rollouts.first().map_or(&[][..], |r| r.cost.labels);
        let components_mean = labels
            .iter()
            .enumerate()
            .map(|(j, l)| {
                let col: Vec<f64> = rollouts.iter().map(|r| r.cost.values[j]).collect();
                (l.to_string(), mean_std(&col).0)
            })
            .collect();
        Self {
            cost_mean,
            cost_std,
            cost_sem: cost_std / (costs.len() as f64).sqrt(),
            rollouts: rollouts.len(),
            fallen: rollouts.iter().filter(|r| r.fallen).count(),
            components_mean,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::BalanceTask;

    /// The same seed gives the same noise to any controller (the applied torque minus the
    /// command is the same draw), roll-outs differ from one another; the summary's
    /// components add up to its mean cost.
    #[test]
    fn rollouts_share_their_noise_and_the_summary_adds_up() {
        let task = BalanceTask::default();
        let zero = |_: usize, _: &nalgebra::SVector<f64, 8>| nalgebra::Vector4::zeros();
        let push =
            |_: usize, _: &nalgebra::SVector<f64, 8>| nalgebra::Vector4::new(5.0, -5.0, 5.0, -5.0);
        let a = rollouts(&task, &zero, 3, 7, &[]);
        let b = rollouts(&task, &push, 3, 7, &[]);
        let noise_b = b[2].controls[0] - nalgebra::Vector4::new(5.0, -5.0, 5.0, -5.0);
        assert!((a[2].controls[0] - noise_b).amax() < 1e-12);
        assert_ne!(a[0].controls[0], a[1].controls[0]);
        let s = CostSummary::of(&a);
        let parts: f64 = s.components_mean.values().sum();
        assert!((parts - s.cost_mean).abs() < 1e-9 * s.cost_mean);
        assert_eq!((s.rollouts, s.fallen), (3, 3));
    }
}
