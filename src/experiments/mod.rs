//! Experiments: what the `pmp` subcommands run. Each experiment has a settings struct
//! (from flags or an `experiments/*.toml` config), a `run` that computes, and a `write`
//! that puts the results in a folder; nothing is written until everything is computed.

pub mod balance;
pub mod checkpoint;
pub mod compare;
pub mod compose;
pub mod evaluate;
pub mod generalize;
pub mod limits;
pub mod model;
pub mod objective;
pub use registry::{Learner, learner, policy_space};
pub mod optimal;
pub mod paper;
pub mod plan;
pub mod policy;
pub mod registry;
pub mod replan;
pub mod reproduce;
pub mod reproduce_balance;
pub mod rollouts;
pub mod simulate;
pub mod stats;
pub mod train;
pub mod train_settings;

use crate::text;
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

/// How a result was made: written into every summary and policy file.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Provenance {
    /// The `pmp` version.
    pub pmp_version: String,
    /// The build's source: a hash of `src/`, `Cargo.toml` and `Cargo.lock` (the same
    /// hash, the same numbers for the same settings and seed).
    #[serde(default)]
    pub source: String,
    /// The git commit the build was made at (`git describe --always --dirty`; empty when
    /// built outside a git checkout).
    #[serde(default)]
    pub git_commit: String,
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
            source: env!("PMP_SOURCE_HASH").to_string(),
            git_commit: env!("PMP_GIT_COMMIT").to_string(),
            command: command.to_string(),
            seed,
        }
    }
}

/// The largest config or policy file pmp reads (1 MiB).
pub const MAX_SETTINGS_FILE: u64 = 1 << 20;

/// Reads a text file of at most `limit` bytes, naming it as `what` in every error (a
/// device such as `/dev/zero` or a huge file is refused, not read until memory runs out).
pub fn read_text(path: &Path, limit: u64, what: &str) -> Result<String> {
    use std::io::Read;
    let f = std::fs::File::open(path)
        .map_err(|e| anyhow::anyhow!("cannot read {what} {}: {e}", path.display()))?;
    if f.metadata().is_ok_and(|m| m.is_dir()) {
        bail!("cannot read {what} {}: it is a folder", path.display());
    }
    let mut bytes = Vec::new();
    f.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| anyhow::anyhow!("cannot read {what} {}: {e}", path.display()))?;
    if bytes.len() as u64 > limit {
        bail!(
            "{what} {} is larger than {} bytes; it cannot be one of pmp's files",
            path.display(),
            limit
        );
    }
    String::from_utf8(bytes)
        .map_err(|_| anyhow::anyhow!("{what} {} is not UTF-8 text", path.display()))
}

/// The keys of a config that name files or folders: a relative path in them is relative
/// to the config's own folder (so a config works from any working directory).
const PATH_KEYS: [&str; 5] = ["out", "policy", "dmp_policy", "model", "controls"];

/// Values of those keys that are names, not paths.
const PATH_NAMES: [&str; 5] = ["optimal", "imitation", "linear", "extrinsic", "zero"];

/// A path with `.` and `name/..` removed, without touching the file system.
pub fn normalize(p: &Path) -> std::path::PathBuf {
    use std::path::Component;
    let mut out: Vec<Component> = vec![];
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir if matches!(out.last(), Some(Component::Normal(_))) => {
                out.pop();
            }
            c => out.push(c),
        }
    }
    if out.is_empty() {
        return std::path::PathBuf::from(".");
    }
    out.iter().collect()
}

/// A config file as a TOML table, its paths resolved against its folder.
fn read_table(path: &Path) -> Result<toml::Table> {
    let text = read_text(path, MAX_SETTINGS_FILE, "config file")?;
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| {
        let msg = e.message().to_string();
        anyhow::anyhow!("malformed config file {}: {msg}", path.display())
    })?;
    let folder = path.parent().unwrap_or(Path::new(""));
    for key in PATH_KEYS {
        if let Some(toml::Value::String(v)) = table.get_mut(key) {
            // `dmp_policy = ""` is documented as "no DMP to compare with".
            if v.is_empty() && key == "dmp_policy" {
                continue;
            }
            if v.is_empty() {
                bail!(
                    "malformed config file {}: `{key}` must name a file or folder, not \"\"",
                    path.display()
                );
            }
            if !PATH_NAMES.contains(&v.as_str()) && Path::new(v.as_str()).is_relative() {
                *v = normalize(&folder.join(v.as_str()))
                    .to_string_lossy()
                    .to_string();
            }
        }
    }
    Ok(table)
}

/// Reads a TOML config file into a settings struct, naming the file in every error.
/// Relative paths in it (`out`, `policy`, `model`, `controls`) are relative to its folder.
pub fn read_config<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    read_table(path)?.try_into().map_err(|e: toml::de::Error| {
        anyhow::anyhow!("malformed config file {}: {}", path.display(), e.message())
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
    let given = read_table(path)?;
    table.extend(given);
    table.try_into().map_err(|e: toml::de::Error| {
        anyhow::anyhow!("malformed config file {}: {}", path.display(), e.message())
    })
}

/// The task a config file names in its `task` key, if it names one (so that
/// `--config experiments/balance_evaluate.toml` needs no `--task balance`).
pub fn config_task(path: &Path) -> Result<Option<TaskKind>> {
    let table = read_table(path)?;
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

/// A via-point PMP from `--policy`: `optimal` (the hand-set row of Table 1) or a policy
/// file; returns the PMP, its κ and a description of where it came from.
pub fn load_via_point_pmp(
    policy: &str,
    kappa: Option<f64>,
) -> Result<(crate::primitives::ViaPointPmp, f64, String)> {
    use crate::primitives::ViaPointPmp;
    if let Some(k) = kappa
        && !(0.0..=1e6).contains(&k)
    {
        bail!(
            "--kappa must be a number in [0, 1e6], not {}",
            text::show(k)
        );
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
