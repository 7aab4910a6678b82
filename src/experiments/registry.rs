//! The registry: the one place in the experiment layer that builds the learning problem
//! of a training's settings for each task and primitive; everything else in
//! `experiments` is written once over [`crate::tasks::Task`] and
//! [`crate::primitives::Primitive`] or belongs to one task's figures. A new task or
//! primitive is its own files plus its lines here and its training defaults in
//! [`super::train_settings`].

use super::train_settings::TrainSettings;
use super::{MethodKind, TaskKind, objective, optimal};
use anyhow::Result;

/// The key of a training in the paper's table ([`super::paper`]), if the paper has one.
pub fn paper_key(s: &TrainSettings) -> Option<String> {
    // The spec's variants (a running pull, fixed via-point velocities, joint limits in the
    // planner) are not the paper's experiments.
    let d = TrainSettings::default();
    if s.kappa != d.kappa
        || s.via_velocities != d.via_velocities
        || s.phases != d.phases
        || s.replan_every.is_some()
        || s.joint_limit_stiffness != d.joint_limit_stiffness
        || s.ankle_range != d.ankle_range
        || s.model_learning.is_some()
    {
        return None;
    }
    let figure = match s.task {
        TaskKind::ViaPoint if s.noise() == 0.0 => "fig4a",
        TaskKind::ViaPoint if s.noise() == 20.0 => "fig4b",
        TaskKind::Balance if s.force == 25.0 && s.noise() == 10.0 => "fig9",
        TaskKind::Balance if s.force == -25.0 && s.noise() == 10.0 => "fig13",
        _ => return None,
    };
    Some(format!("{}/{figure}/{}", s.task, s.label()))
}

/// Whether a training judges every run's learned policy over fresh roll-outs (where a
/// noisy best-so-far is no measure: the robot, whose falls are rare and costly).
pub fn assesses_learned_policies(task: TaskKind) -> bool {
    task == TaskKind::Balance
}

/// What a training learns: the episodic objective of (task, primitive), and for PI² its
/// step-based form over the DMP's weights.
pub struct Learner {
    /// The objective CMA-ES sees.
    pub objective: Box<dyn objective::Objective>,
    /// The objective PI² sees (DMPs only).
    pub steps: Option<Box<dyn crate::search::StepObjective>>,
}

/// The registry: the one place that lists the tasks and primitives and builds the
/// learning problem a training's settings describe.
pub fn learner(s: &TrainSettings) -> Result<Learner> {
    use crate::primitives::{
        BalanceDmp, BalancePmpPrimitive, ViaPointDmpPrimitive, ViaPointPmpPrimitive,
    };
    use crate::tasks::{BalanceTask, ViaPointTask};
    use objective::Episodic;
    let (rollouts, exploration) = (s.rollouts(), s.exploration());
    Ok(match s.task {
        TaskKind::ViaPoint => {
            let task = ViaPointTask {
                noise: s.noise(),
                ..ViaPointTask::default()
            };
            task.validate().map_err(anyhow::Error::msg)?;
            let opt = optimal::optimum(&task).ok().map(|(_, c)| c);
            match s.method {
                MethodKind::Pmp => {
                    let p = ViaPointPmpPrimitive { kappa: s.kappa };
                    let mut o = Episodic::new(task, p, rollouts, exploration);
                    o.optimum = opt;
                    Learner {
                        objective: Box::new(o),
                        steps: None,
                    }
                }
                MethodKind::Dmp => {
                    let p = ViaPointDmpPrimitive::new(&task);
                    let steps = pi2_steps(&task, &p, rollouts);
                    let mut o = Episodic::new(task, p, rollouts, exploration);
                    o.optimum = opt;
                    Learner {
                        objective: Box::new(o),
                        steps: Some(Box::new(steps)),
                    }
                }
            }
        }
        TaskKind::Balance => {
            let task = BalanceTask {
                robot: crate::dynamics::FourLink {
                    sine: s.sine,
                    jacobians: s.jacobians,
                    ..Default::default()
                },
                noise: s.noise(),
                force: s.force,
                joint_limit_stiffness: s.joint_limit_stiffness,
                ..BalanceTask::default()
            }
            .with_ankle_range(s.ankle_range);
            task.validate().map_err(anyhow::Error::msg)?;
            match s.method {
                MethodKind::Pmp => {
                    let mut p = BalancePmpPrimitive {
                        fixed_via_velocities: !s.via_velocities,
                        phases: s.phases,
                        replan_every: s.replan_every,
                        ..BalancePmpPrimitive::new(s.kappa)
                    };
                    p.aico.max_sweeps = s
                        .planner_sweeps
                        .unwrap_or(BalancePmpPrimitive::TRAINING_SWEEPS);
                    p.model_learning = s.model_learning.clone();
                    p.warm_start = s.warm_start;
                    Learner {
                        objective: Box::new(Episodic::new(task, p, rollouts, exploration)),
                        steps: None,
                    }
                }
                MethodKind::Dmp => {
                    let p = BalanceDmp::new(&task);
                    let steps = pi2_steps(&task, &p, rollouts);
                    Learner {
                        objective: Box::new(Episodic::new(task, p, rollouts, exploration)),
                        steps: Some(Box::new(steps)),
                    }
                }
            }
        }
    })
}

/// PI²'s view of a DMP on a task: the weights learned, the gains fixed at their initial
/// values.
fn pi2_steps<T, P, const NX: usize, const NU: usize>(
    task: &T,
    primitive: &P,
    rollouts: usize,
) -> crate::primitives::ForcingSteps<T, P, NX, NU>
where
    T: crate::tasks::Task<NX, NU> + Clone + 'static,
    P: crate::primitives::LinearForcing<T, NX, NU> + Clone + 'static,
{
    let init = primitive.initial(task);
    crate::primitives::ForcingSteps {
        task: task.clone(),
        primitive: primitive.clone(),
        fixed: init[primitive.weights()..].to_vec(),
        rollouts,
        space: primitive.space(task),
    }
}

/// The parameter box of a primitive on a task (with the task's default settings).
pub fn policy_space(task: TaskKind, method: MethodKind) -> crate::search::ParamSpace {
    use crate::primitives::{
        BalanceDmp, BalancePmpPrimitive, Primitive, ViaPointDmpPrimitive, ViaPointPmpPrimitive,
    };
    use crate::tasks::{BalanceTask, ViaPointTask};
    match (task, method) {
        (TaskKind::ViaPoint, MethodKind::Pmp) => {
            ViaPointPmpPrimitive { kappa: 0.0 }.space(&ViaPointTask::default())
        }
        (TaskKind::ViaPoint, MethodKind::Dmp) => {
            let t = ViaPointTask::default();
            ViaPointDmpPrimitive::new(&t).space(&t)
        }
        (TaskKind::Balance, MethodKind::Pmp) => {
            BalancePmpPrimitive::new(0.0).space(&BalanceTask::default())
        }
        (TaskKind::Balance, MethodKind::Dmp) => {
            let t = BalanceTask::default();
            BalanceDmp::new(&t).space(&t)
        }
    }
}
