//! Policy files: a learned (or hand-set) parameter vector with its task, method and
//! provenance, as JSON. `train` writes them; `evaluate`, `plan` and `generalize` read them.

use super::{MethodKind, Provenance, TaskKind};
use crate::search::ParamSpace;
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The format tag of policy files.
pub const FORMAT: &str = "pmp-policy/1";

/// A policy file.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PolicyFile {
    /// Always [`FORMAT`].
    pub format: String,
    /// The task the policy was made for.
    pub task: TaskKind,
    /// The movement primitive.
    pub method: MethodKind,
    /// The parameters by name, in natural units (seconds, positions, log10 precisions).
    pub params: BTreeMap<String, f64>,
    /// The PMP's within-phase state weight κ.
    #[serde(default)]
    pub kappa: f64,
    /// The cost the learning run measured for it, if any.
    #[serde(default)]
    pub cost: Option<f64>,
    /// How it was made.
    pub provenance: Provenance,
}

impl PolicyFile {
    /// A policy file from a parameter vector in `space`'s order.
    pub fn new(
        task: TaskKind,
        method: MethodKind,
        space: &ParamSpace,
        theta: &[f64],
        kappa: f64,
        cost: Option<f64>,
        provenance: Provenance,
    ) -> Self {
        Self {
            format: FORMAT.into(),
            task,
            method,
            params: space
                .names
                .iter()
                .cloned()
                .zip(theta.iter().copied())
                .collect(),
            kappa,
            cost,
            provenance,
        }
    }

    /// The hand-set optimal via-point PMP (Table 1) as a policy file.
    pub fn handset_via_point_pmp() -> Self {
        let pmp = crate::primitives::ViaPointPmp::handset_optimal();
        Self::new(
            TaskKind::ViaPoint,
            MethodKind::Pmp,
            &crate::primitives::ViaPointPmp::space(),
            &pmp.theta,
            0.0,
            None,
            Provenance::new("handset", 0),
        )
    }

    /// The parameter names of a policy file (unchecked; [`PolicyFile::load`] checks).
    pub fn peek(path: &Path) -> Result<Vec<String>> {
        let text = super::read_text(path, super::MAX_SETTINGS_FILE, "policy file")?;
        let file: PolicyFile = serde_json::from_str(&text)
            .map_err(|e| anyhow::anyhow!("malformed policy file {}: {e}", path.display()))?;
        Ok(file.params.into_keys().collect())
    }

    /// Reads and checks a policy file for `task` and `method` in `space`; returns it and
    /// its parameter vector in `space`'s order.
    pub fn load(
        path: &Path,
        task: TaskKind,
        method: MethodKind,
        space: &ParamSpace,
    ) -> Result<(Self, Vec<f64>)> {
        let text = super::read_text(path, super::MAX_SETTINGS_FILE, "policy file")?;
        let file: PolicyFile = serde_json::from_str(&text)
            .map_err(|e| anyhow::anyhow!("malformed policy file {}: {e}", path.display()))?;
        if file.format != FORMAT {
            bail!(
                "policy file {} has format '{}', expected '{FORMAT}'",
                path.display(),
                file.format
            );
        }
        if file.task != task {
            bail!(
                "policy file {} is for task '{}', not '{task}'",
                path.display(),
                file.task
            );
        }
        if file.method != method {
            bail!(
                "policy file {} is a '{}' policy, not '{method}'",
                path.display(),
                file.method
            );
        }
        if !(file.kappa >= 0.0 && file.kappa.is_finite()) {
            bail!(
                "policy file {}: kappa must be a finite number >= 0",
                path.display()
            );
        }
        let mut theta = Vec::with_capacity(space.dim());
        for name in &space.names {
            match file.params.get(name) {
                Some(v) => theta.push(*v),
                None => bail!("policy file {} lacks parameter {name}", path.display()),
            }
        }
        if let Some(extra) = file.params.keys().find(|k| !space.names.contains(k)) {
            bail!(
                "policy file {} has unknown parameter {extra}",
                path.display()
            );
        }
        space
            .check(&theta)
            .map_err(|e| anyhow::anyhow!("policy file {}: {e}", path.display()))?;
        Ok((file, theta))
    }
}
