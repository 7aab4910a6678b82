//! A study split into shards, submitted to a SLURM cluster: a job array with one task per
//! shard (`pmp … --shard K/N`) and a merge job that starts once every task of the array
//! has succeeded (`pmp … --merge-shards N`). The scheduling is SLURM's own; pmp only
//! writes the two batch scripts and calls `sbatch`.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::Command;

/// What goes into the batch scripts.
#[derive(Clone, Debug, PartialEq)]
pub struct SlurmSettings {
    /// Shards, one array task each.
    pub shards: usize,
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time` of each shard.
    pub time: Option<String>,
    /// `--time` of the merge job.
    pub merge_time: Option<String>,
    /// `--cpus-per-task` (pmp uses as many threads, `SLURM_CPUS_PER_TASK`, unless the
    /// command sets `--threads`).
    pub cpus_per_task: usize,
    /// `--mem` of each job.
    pub mem: Option<String>,
    /// `--account`.
    pub account: Option<String>,
    /// Further `#SBATCH` options, each as `sbatch` takes it (`--qos=normal`).
    pub sbatch_options: Vec<String>,
    /// `--job-name` (the merge job's gets `-merge`).
    pub job_name: String,
    /// Submit only these shards (a re-submission), with a merge job of its own.
    pub only: Option<Vec<usize>>,
    /// Where the scripts and the jobs' logs go.
    pub scripts: PathBuf,
    /// The pmp every node runs.
    pub pmp: PathBuf,
    /// The folder the jobs run in (relative paths of the command are relative to it).
    pub workdir: PathBuf,
    /// The pmp command, without `pmp` and without a split (`train --task balance …`).
    pub command: Vec<String>,
}

/// Most CPUs per task.
pub const MAX_CPUS_PER_TASK: usize = 1024;

/// A word quoted for the shell.
fn quote(word: &str) -> String {
    if !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c))
    {
        return word.to_string();
    }
    format!("'{}'", word.replace('\'', r"'\''"))
}

/// Refuses a value that cannot go on one `#SBATCH` line.
fn one_line(what: &str, v: &str) -> Result<()> {
    if v.is_empty() || v.chars().any(|c| c.is_control()) {
        bail!("{what} must be a non-empty value on one line, not {v:?}");
    }
    Ok(())
}

impl SlurmSettings {
    /// Checks the settings before anything is written or submitted.
    pub fn validate(&self) -> Result<()> {
        if self.shards == 0 || self.shards > crate::experiments::checkpoint::MAX_SHARDS {
            bail!(
                "--shards must be from 1 to {}, not {}",
                crate::experiments::checkpoint::MAX_SHARDS,
                self.shards
            );
        }
        if self.cpus_per_task == 0 || self.cpus_per_task > MAX_CPUS_PER_TASK {
            bail!(
                "--cpus-per-task must be from 1 to {MAX_CPUS_PER_TASK}, not {}",
                self.cpus_per_task
            );
        }
        for (what, v) in [
            ("--partition", &self.partition),
            ("--time", &self.time),
            ("--merge-time", &self.merge_time),
            ("--mem", &self.mem),
            ("--account", &self.account),
        ] {
            if let Some(v) = v {
                one_line(what, v)?;
            }
        }
        one_line("--job-name", &self.job_name)?;
        for o in &self.sbatch_options {
            one_line("--sbatch-option", o)?;
            if !o.starts_with('-') {
                bail!("--sbatch-option takes an option as sbatch does (--qos=normal), not {o:?}");
            }
        }
        if let Some(only) = &self.only {
            if only.is_empty() {
                bail!(
                    "--only names the shards to re-submit, from 1 to {}",
                    self.shards
                );
            }
            if let Some(k) = only.iter().find(|&&k| k == 0 || k > self.shards) {
                bail!("--only {k}: shards are numbered from 1 to {}", self.shards);
            }
        }
        Ok(())
    }

    /// The `--array` of the submission: every shard, or the ones re-submitted.
    pub fn array(&self) -> String {
        match &self.only {
            Some(only) => {
                let mut k = only.clone();
                k.sort_unstable();
                k.dedup();
                k.iter()
                    .map(|k| k.to_string())
                    .collect::<Vec<_>>()
                    .join(",")
            }
            None => format!("1-{}", self.shards),
        }
    }

    /// The `#SBATCH` lines both jobs share.
    fn common(&self, time: &Option<String>) -> String {
        let mut h = String::new();
        let mut line = |o: String| {
            h.push_str("#SBATCH ");
            h.push_str(&o);
            h.push('\n');
        };
        line(format!(
            "--chdir={}",
            quote(&self.workdir.to_string_lossy())
        ));
        line(format!("--cpus-per-task={}", self.cpus_per_task));
        line("--ntasks=1".into());
        for (name, v) in [
            ("partition", &self.partition),
            ("time", time),
            ("mem", &self.mem),
            ("account", &self.account),
        ] {
            if let Some(v) = v {
                line(format!("--{name}={}", quote(v)));
            }
        }
        for o in &self.sbatch_options {
            line(o.clone());
        }
        h
    }

    /// The pmp command line with its split.
    fn command_line(&self, split: &str) -> String {
        let mut words = vec![quote(&self.pmp.to_string_lossy())];
        words.extend(self.command.iter().map(|w| quote(w)));
        words.push(split.to_string());
        words.join(" ")
    }

    /// The job array's script: shard `$SLURM_ARRAY_TASK_ID` of N.
    pub fn array_script(&self) -> String {
        let log = self.scripts.join("shard-%a.log");
        format!(
            "#!/bin/bash\n\
             # pmp: one shard of a study per array task (written by `pmp slurm`).\n\
             #SBATCH --job-name={name}\n\
             #SBATCH --array=1-{n}\n\
             #SBATCH --output={log}\n\
             {common}\
             set -euo pipefail\n\
             export PMP_PROGRESS_SECONDS=${{PMP_PROGRESS_SECONDS:-60}}\n\
             exec {cmd}\n",
            name = quote(&self.job_name),
            n = self.shards,
            log = quote(&log.to_string_lossy()),
            common = self.common(&self.time),
            cmd = self.command_line(&format!(
                "--shard \"${{SLURM_ARRAY_TASK_ID}}/{}\"",
                self.shards
            )),
        )
    }

    /// The merge job's script.
    pub fn merge_script(&self) -> String {
        let log = self.scripts.join("merge.log");
        format!(
            "#!/bin/bash\n\
             # pmp: the merge of a study's shards (written by `pmp slurm`).\n\
             #SBATCH --job-name={name}-merge\n\
             #SBATCH --output={log}\n\
             {common}\
             set -euo pipefail\n\
             exec {cmd}\n",
            name = quote(&self.job_name),
            log = quote(&log.to_string_lossy()),
            common = self.common(&self.merge_time),
            cmd = self.command_line(&format!("--merge-shards {}", self.shards)),
        )
    }

    /// The two `sbatch` calls, as a user would type them (the merge's dependency is on
    /// the array's job id, known once it is submitted).
    pub fn sbatch_lines(&self) -> [String; 2] {
        let (a, m) = self.script_paths();
        [
            format!(
                "sbatch --parsable --array={} {}",
                self.array(),
                quote(&a.to_string_lossy())
            ),
            format!(
                "sbatch --parsable --dependency=afterok:<array job> --kill-on-invalid-dep=yes {}",
                quote(&m.to_string_lossy())
            ),
        ]
    }

    fn script_paths(&self) -> (PathBuf, PathBuf) {
        (
            self.scripts.join("shards.sbatch"),
            self.scripts.join("merge.sbatch"),
        )
    }

    /// Writes both scripts into [`Self::scripts`].
    pub fn write_scripts(&self) -> Result<(PathBuf, PathBuf)> {
        std::fs::create_dir_all(&self.scripts)
            .with_context(|| format!("cannot create {}", self.scripts.display()))?;
        let dir = crate::output::OutDir::new(&self.scripts);
        let (a, m) = self.script_paths();
        dir.write_bytes("shards.sbatch", self.array_script().as_bytes())?;
        dir.write_bytes("merge.sbatch", self.merge_script().as_bytes())?;
        Ok((a, m))
    }
}

/// The two jobs submitted.
#[derive(Clone, Debug, PartialEq)]
pub struct Submitted {
    /// The job array's id.
    pub array_job: String,
    /// The merge job's id.
    pub merge_job: String,
}

/// `program` run with `args`, its failure to start named.
fn run(program: &Path, args: &[String]) -> Result<std::process::Output> {
    Command::new(program).args(args).output().map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            anyhow::anyhow!(
                "{} was not found: run `pmp slurm` where SLURM's commands are (a login node), \
                 or add --dry-run to see the scripts",
                program.display()
            )
        } else {
            anyhow::anyhow!("cannot run {}: {e}", program.display())
        }
    })
}

/// Runs `sbatch` with `args`; its job id (`--parsable`: `id` or `id;cluster`).
fn sbatch(program: &Path, args: &[String], what: &str) -> Result<String> {
    let out = run(program, args)?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        bail!(
            "sbatch refused the {what} ({}): {}",
            out.status,
            err.trim().lines().last().unwrap_or("no message")
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let id = text
        .trim()
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit() || c == '_') {
        bail!(
            "sbatch gave no job id for the {what} (it printed {:?})",
            text.trim()
        );
    }
    Ok(id)
}

/// Writes the scripts and submits the array, then the merge job depending on it;
/// `program` is the `sbatch` to run.
pub fn submit(s: &SlurmSettings, program: &Path) -> Result<Submitted> {
    s.validate()?;
    // Found before any script is written.
    run(program, &["--version".into()])?;
    let (a, m) = s.write_scripts()?;
    let array_job = sbatch(
        program,
        &[
            "--parsable".into(),
            format!("--array={}", s.array()),
            a.to_string_lossy().to_string(),
        ],
        "job array of shards",
    )?;
    let merge_job = sbatch(
        program,
        &[
            "--parsable".into(),
            format!("--dependency=afterok:{array_job}"),
            "--kill-on-invalid-dep=yes".into(),
            m.to_string_lossy().to_string(),
        ],
        "merge job",
    )
    .with_context(|| {
        format!(
            "the shards were submitted as job {array_job}; cancel them with `scancel {array_job}`"
        )
    })?;
    Ok(Submitted {
        array_job,
        merge_job,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> SlurmSettings {
        SlurmSettings {
            shards: 3,
            partition: Some("short".into()),
            time: Some("01:00:00".into()),
            merge_time: None,
            cpus_per_task: 4,
            mem: None,
            account: Some("lab".into()),
            sbatch_options: vec!["--qos=normal".into()],
            job_name: "pmp-train".into(),
            only: None,
            scripts: "/shared/r.slurm".into(),
            pmp: "/opt/pmp bin/pmp".into(),
            workdir: "/shared".into(),
            command: vec!["train".into(), "--out".into(), "it's here".into()],
        }
    }

    #[test]
    fn the_array_script_runs_each_shard_with_its_cpus() {
        let s = settings().array_script();
        assert!(s.contains("#SBATCH --array=1-3\n"));
        assert!(s.contains("#SBATCH --partition=short\n"));
        assert!(s.contains("#SBATCH --account=lab\n"));
        assert!(s.contains("#SBATCH --qos=normal\n"));
        assert!(s.contains("#SBATCH --time=01:00:00\n"));
        assert!(s.contains(
            "exec '/opt/pmp bin/pmp' train --out 'it'\\''s here' --shard \"${SLURM_ARRAY_TASK_ID}/3\"\n"
        ));
        let m = settings().merge_script();
        assert!(m.contains("--merge-shards 3\n"));
        assert!(!m.contains("--time"));
        assert!(!m.contains("--array"));
    }

    #[test]
    fn a_resubmission_names_only_its_shards_and_bad_values_are_refused() {
        let mut s = settings();
        s.only = Some(vec![3, 2, 3]);
        assert_eq!(s.array(), "2,3");
        s.validate().unwrap();
        s.only = Some(vec![4]);
        assert!(s.validate().unwrap_err().to_string().contains("--only 4"));
        s.only = None;
        s.partition = Some("a\nb".into());
        assert!(s.validate().is_err());
        s.partition = None;
        s.sbatch_options = vec!["qos=normal".into()];
        assert!(s.validate().is_err());
    }
}
