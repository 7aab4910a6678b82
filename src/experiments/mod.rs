//! Experiments: what the `pmp` subcommands run. Each experiment has a settings struct
//! (from flags or an `experiments/*.toml` config), a `run` that computes, and a `write`
//! that puts the results in a folder; nothing is written until everything is computed.

pub mod balance;
pub mod evaluate;
pub mod generalize;
pub mod objective;
pub mod optimal;
pub mod paper;
pub mod plan;
pub mod policy;
pub mod reproduce;
pub mod reproduce_balance;
pub mod rollouts;
pub mod simulate;
pub mod train;

use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// The tasks of the paper.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum TaskKind {
    /// The 1-D via-point task (section 4.1).
    ViaPoint,
    /// The 4-link balancing robot (section 4.2).
    Balance,
}

/// The movement primitives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum MethodKind {
    /// Planning Movement Primitive (AICO on a learned intrinsic cost).
    Pmp,
    /// Dynamic Movement Primitive baseline (Pastor et al. 2009).
    Dmp,
}

impl fmt::Display for TaskKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            TaskKind::ViaPoint => "via-point",
            TaskKind::Balance => "balance",
        })
    }
}

impl fmt::Display for MethodKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            MethodKind::Pmp => "pmp",
            MethodKind::Dmp => "dmp",
        })
    }
}

/// Fails with a clear message for the combinations this version cannot run yet (none:
/// every task has both primitives).
pub fn require_available(_task: TaskKind, _method: MethodKind) -> Result<()> {
    Ok(())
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
pub fn learner(s: &train::TrainSettings) -> Result<Learner> {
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
                noise: s.noise(),
                force: s.force,
                joint_limit_stiffness: s.joint_limit_stiffness,
                ..BalanceTask::default()
            }
            .with_ankle_range(s.ankle_range);
            task.validate().map_err(anyhow::Error::msg)?;
            match s.method {
                MethodKind::Pmp => {
                    let p = BalancePmpPrimitive {
                        fixed_via_velocities: !s.via_velocities,
                        ..BalancePmpPrimitive::new(s.kappa)
                    };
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

/// How a result was made: written into every summary and policy file.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Provenance {
    /// The `pmp` version.
    pub pmp_version: String,
    /// The subcommand.
    pub command: String,
    /// The seed.
    pub seed: u64,
}

impl Provenance {
    /// This build's provenance for `command` and `seed`.
    pub fn new(command: &str, seed: u64) -> Self {
        Self {
            pmp_version: env!("CARGO_PKG_VERSION").to_string(),
            command: command.to_string(),
            seed,
        }
    }
}

/// Reads a TOML config file into a settings struct, naming the file in every error.
pub fn read_config<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("cannot read config file {}: {e}", path.display()))?;
    toml::from_str(&text).map_err(|e| {
        let msg = e.message().to_string();
        anyhow::anyhow!("malformed config file {}: {msg}", path.display())
    })
}

/// Reads a TOML config file over `defaults`: the keys it gives replace theirs, the rest
/// stay (unknown keys are still errors, named with the file).
pub fn read_config_over<T>(defaults: &T, path: &Path) -> Result<T>
where
    T: Serialize + for<'de> Deserialize<'de>,
{
    let mut table = toml::Table::try_from(defaults)
        .map_err(|e| anyhow::anyhow!("cannot represent the defaults: {e}"))?;
    let given: toml::Table = read_config(path)?;
    table.extend(given);
    table.try_into().map_err(|e: toml::de::Error| {
        anyhow::anyhow!("malformed config file {}: {}", path.display(), e.message())
    })
}

/// The task a config file names in its `task` key, if it names one (so that
/// `--config experiments/balance_evaluate.toml` needs no `--task balance`).
pub fn config_task(path: &Path) -> Result<Option<TaskKind>> {
    let table: toml::Table = read_config(path)?;
    match table.get("task") {
        None => Ok(None),
        Some(v) => v.clone().try_into().map(Some).map_err(|e| {
            anyhow::anyhow!(
                "malformed config file {}: task: {}",
                path.display(),
                e.message()
            )
        }),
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

/// A via-point PMP from `--policy`: `optimal` (the hand-set row of Table 1) or a policy
/// file; returns the PMP, its κ and a description of where it came from.
pub fn load_via_point_pmp(
    policy: &str,
    kappa: Option<f64>,
) -> Result<(crate::primitives::ViaPointPmp, f64, String)> {
    use crate::primitives::ViaPointPmp;
    if let Some(k) = kappa
        && !(k >= 0.0 && k.is_finite())
    {
        bail!("--kappa must be a finite number >= 0, not {k}");
    }
    if policy == "optimal" {
        return Ok((
            ViaPointPmp::handset_optimal(),
            kappa.unwrap_or(0.0),
            "optimal (hand-set, Table 1)".into(),
        ));
    }
    let (file, theta) = policy::PolicyFile::load(
        Path::new(policy),
        TaskKind::ViaPoint,
        MethodKind::Pmp,
        &ViaPointPmp::space(),
    )?;
    Ok((
        ViaPointPmp::from_slice(&theta),
        kappa.unwrap_or(file.kappa),
        policy.to_string(),
    ))
}

/// A via-point policy of `method` from `--policy`: a name (`optimal` for both methods,
/// `imitation` for the DMP; see [`optimal`]) or a policy file. Returns the policy and a
/// description of where it came from.
pub fn load_via_point_policy(
    method: MethodKind,
    policy: &str,
    kappa: Option<f64>,
) -> Result<(crate::primitives::ViaPointPolicy, String)> {
    use crate::primitives::{ViaPointDmp, ViaPointPolicy};
    use crate::tasks::ViaPointTask;
    match method {
        MethodKind::Pmp => {
            let (params, kappa, source) = load_via_point_pmp(policy, kappa)?;
            Ok((ViaPointPolicy::Pmp { params, kappa }, source))
        }
        MethodKind::Dmp => {
            if kappa.is_some() {
                bail!("--kappa is a PMP setting; a DMP has none");
            }
            let task = ViaPointTask::default();
            match policy {
                "optimal" => Ok((
                    ViaPointPolicy::Dmp(optimal::optimal_dmp(&task)),
                    "optimal DMP (imitation of the optimal PMP, then CMA-ES on all parameters)"
                        .into(),
                )),
                "imitation" => Ok((
                    ViaPointPolicy::Dmp(optimal::imitation_dmp(&task)),
                    "imitation DMP (imitation of the optimal PMP, gains by CMA-ES)".into(),
                )),
                file => {
                    let (_, theta) = policy::PolicyFile::load(
                        Path::new(file),
                        TaskKind::ViaPoint,
                        MethodKind::Dmp,
                        &policy_space(TaskKind::ViaPoint, MethodKind::Dmp),
                    )?;
                    Ok((ViaPointPolicy::Dmp(ViaPointDmp { theta }), file.to_string()))
                }
            }
        }
    }
}
