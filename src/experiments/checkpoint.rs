//! Finished learning runs kept on disk while a training runs, so that an interrupted
//! training resumes where it stopped: `<out>.partial/` beside the results folder holds
//! the settings and one file per finished run. Every run draws from its own seeded
//! streams, so a resumed training writes the same bytes as an uninterrupted one.
//!
//! The folder is locked while a training uses it: a second training into the same
//! results folder is refused instead of mixing its runs into the first one's.
//!
//! A study too big for one machine is split into shards ([`Shard`], `--shard K/N`): shard
//! K computes the runs whose place in the study's list of runs is K − 1 modulo N, into
//! `<out>.shards/K-of-N/` (a store of the same form, marked complete at the end), and
//! [`gather`] checks the N shards and moves their runs into `<out>.partial`, from which the
//! training is written as if it had run here: the same bytes as an unsplit run.

use anyhow::{Context, Result, bail};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::fs::{self, File};
use std::path::{Path, PathBuf};

/// The finished runs of one training in progress.
#[derive(Debug)]
pub struct RunStore {
    dir: PathBuf,
    /// Held for the store's life: the lock on `dir`.
    _lock: File,
}

/// What decides a run's results, as the store records it: `settings` (the caller leaves
/// out what does not decide them, such as threads and the output folder), this pmp's
/// version and the source it was built from (`build.rs`).
fn fingerprint(settings: &impl Serialize) -> Result<serde_json::Value> {
    Ok(serde_json::json!({
        "settings": settings,
        "pmp_version": env!("CARGO_PKG_VERSION"),
        "pmp_source": env!("PMP_SOURCE_HASH"),
    }))
}

/// The keys in which two fingerprints differ (the settings' own keys where both have
/// them).
fn differences(a: &serde_json::Value, b: &serde_json::Value) -> Vec<String> {
    if a.get("pmp_version") != b.get("pmp_version") {
        return vec!["pmp_version".into()];
    }
    if a.get("pmp_source") != b.get("pmp_source") {
        return vec!["the source pmp was built from (pmp_source)".into()];
    }
    let (a, b) = (&a["settings"], &b["settings"]);
    match (a.as_object(), b.as_object()) {
        (Some(a), Some(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter()
                .filter(|k| a.get(*k) != b.get(*k))
                .cloned()
                .collect()
        }
        _ => vec!["everything".into()],
    }
}

/// `<target><suffix>`: a folder beside the results folder.
fn beside(target: &Path, suffix: &str) -> PathBuf {
    let name = target
        .file_name()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    target.with_file_name(format!("{name}{suffix}"))
}

/// Most shards a study is split into.
pub const MAX_SHARDS: usize = 10_000;

/// One of `count` parts of a study (`--shard K/N`, K from 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// K, from 1 to `count`.
    pub index: usize,
    /// N.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<Self> {
        let bad = || anyhow::anyhow!("a shard is K/N with 1 <= K <= N <= {MAX_SHARDS}, not {s:?}");
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if index == 0 || index > count || count > MAX_SHARDS {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// This shard's runs of a training with `runs` runs whose first run is run `offset`
    /// of the study (round robin over the study, so that every shard gets a share of
    /// every training).
    pub fn runs(&self, offset: usize, runs: usize) -> Vec<usize> {
        (0..runs)
            .filter(|r| (offset + r) % self.count == self.index - 1)
            .collect()
    }

    /// Its store: `<target>.shards/K-of-N`.
    pub fn dir(&self, target: &Path) -> PathBuf {
        beside(target, ".shards").join(format!("{}-of-{}", self.index, self.count))
    }
}

/// How a training's runs are made: all here, one shard of them, or gathered from shards.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Split {
    /// Every run here.
    #[default]
    Whole,
    /// Only this shard's runs, kept in its store; nothing is written.
    Shard(Shard),
    /// Every run taken from this many shards' stores, then written as usual.
    Merge(usize),
}

/// The file that marks a shard's store complete.
const COMPLETE: &str = "complete.json";

impl RunStore {
    /// The store of a training into `target`: `<target>.partial`, created or (with the
    /// same settings) resumed. Refused when another training holds it, or when it holds
    /// runs of other settings.
    pub fn open(target: &Path, settings: &impl Serialize) -> Result<Self> {
        Self::open_dir(beside(target, ".partial"), target, settings)
    }

    /// The store of one shard of a training into `target` ([`Shard::dir`]).
    pub fn open_shard(target: &Path, shard: Shard, settings: &impl Serialize) -> Result<Self> {
        Self::open_dir(shard.dir(target), target, settings)
    }

    fn open_dir(dir: PathBuf, target: &Path, settings: &impl Serialize) -> Result<Self> {
        let lock = loop {
            fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
            let f = File::open(&dir).with_context(|| format!("cannot open {}", dir.display()))?;
            match f.try_lock() {
                Ok(()) => {}
                Err(fs::TryLockError::WouldBlock) => bail!(
                    "another pmp training is writing {} right now (its finished runs are in {}); \
                     wait for it or give another --out",
                    target.display(),
                    dir.display()
                ),
                Err(fs::TryLockError::Error(e)) => {
                    bail!("cannot lock {}: {e}", dir.display())
                }
            }
            // The folder may have been published (renamed) between open and lock.
            if same_file(&f, &dir) {
                break f;
            }
        };
        crate::output::sweep_stale(&dir);
        let store = Self { dir, _lock: lock };
        let want = fingerprint(settings)?;
        let file = store.dir.join("settings.json");
        if file.exists() {
            let have: serde_json::Value = serde_json::from_str(&read_small(&file)?)
                .with_context(|| format!("malformed {}", file.display()))?;
            let diff = differences(&have, &want);
            if !diff.is_empty() {
                bail!(
                    "{} holds finished runs of a training with other settings (they differ in: {}); \
                     run with those settings to resume it, or delete the folder to start over",
                    store.dir.display(),
                    diff.join(", ")
                );
            }
        } else {
            store.write("settings.json", &serde_json::to_string_pretty(&want)?)?;
        }
        Ok(store)
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn run_file(&self, run: usize) -> PathBuf {
        run_file_in(&self.dir, run)
    }

    /// How many runs are finished.
    pub fn finished(&self, runs: usize) -> usize {
        self.finished_of(&(0..runs).collect::<Vec<_>>())
    }

    /// How many of the runs `which` are finished.
    pub fn finished_of(&self, which: &[usize]) -> usize {
        which
            .iter()
            .filter(|&&r| self.run_file(r).is_file())
            .count()
    }

    /// Run `run`, if it is finished.
    pub fn load<T: DeserializeOwned>(&self, run: usize) -> Result<Option<T>> {
        let file = self.run_file(run);
        if !file.is_file() {
            return Ok(None);
        }
        let text =
            fs::read_to_string(&file).with_context(|| format!("cannot read {}", file.display()))?;
        let r = serde_json::from_str(&text).with_context(|| {
            format!(
                "malformed {} (delete it and that run is run again)",
                file.display()
            )
        })?;
        Ok(Some(r))
    }

    /// Keeps a finished run.
    pub fn save<T: Serialize>(&self, run: usize, result: &T) -> Result<()> {
        let text = serde_json::to_string(result)?;
        self.write(&format!("run_{run:04}.json"), &text)
    }

    fn write(&self, name: &str, text: &str) -> Result<()> {
        crate::output::OutDir::new(&self.dir).write_bytes(name, text.as_bytes())?;
        Ok(())
    }

    /// Marks a shard's store complete: `runs` (its share) are all in it.
    pub fn complete(&self, runs: &[usize]) -> Result<()> {
        if let Some(r) = runs.iter().find(|&&r| !self.run_file(r).is_file()) {
            bail!("run {r} is missing from {}", self.dir.display());
        }
        self.write(
            COMPLETE,
            &serde_json::to_string(&serde_json::json!({ "runs": runs }))?,
        )
    }

    /// The training is written: the store goes.
    pub fn finish(self) -> Result<()> {
        fs::remove_dir_all(&self.dir)
            .with_context(|| format!("cannot remove {}", self.dir.display()))
    }
}

/// Moves the runs of `count` shards of a training into `store` (its `<target>.partial`),
/// after checking that each shard is there, complete, and made with the same settings
/// and pmp version; refused, naming the shard, otherwise. `offset` and `runs` place the
/// training in its study, as [`Shard::runs`] does.
pub fn gather(
    target: &Path,
    settings: &impl Serialize,
    offset: usize,
    runs: usize,
    count: usize,
    store: &RunStore,
) -> Result<()> {
    let root = beside(target, ".shards");
    if !root.is_dir() {
        bail!(
            "no shards of {} to merge: {} is not there (run the shards first, `--shard K/{count}`)",
            target.display(),
            root.display()
        );
    }
    let want = fingerprint(settings)?;
    let mut others = vec![];
    for e in fs::read_dir(&root).with_context(|| format!("cannot read {}", root.display()))? {
        let name = e?.file_name().to_string_lossy().to_string();
        let of = name.split_once("-of-").map(|(_, n)| n.to_string());
        if of.is_some_and(|n| n != count.to_string()) {
            others.push(name);
        }
    }
    if !others.is_empty() {
        others.sort();
        bail!(
            "{} holds shards of another split ({}) beside the {count} to merge: remove them",
            root.display(),
            others.join(", ")
        );
    }
    let mut missing = vec![];
    let mut ready = vec![];
    for index in 1..=count {
        let shard = Shard { index, count };
        let dir = shard.dir(target);
        let mine = shard.runs(offset, runs);
        if !dir.is_dir() {
            missing.push(format!("{shard}"));
            continue;
        }
        let file = dir.join("settings.json");
        let have: serde_json::Value = serde_json::from_str(&read_small(&file)?)
            .with_context(|| format!("malformed {}", file.display()))?;
        let diff = differences(&have, &want);
        if !diff.is_empty() {
            bail!(
                "shard {shard} of {} was made with other settings than the merge's (they differ in: {}): \
                 run the shards and the merge with one command",
                target.display(),
                diff.join(", ")
            );
        }
        if !dir.join(COMPLETE).is_file() {
            let have = mine
                .iter()
                .filter(|&&r| run_file_in(&dir, r).is_file())
                .count();
            bail!(
                "shard {shard} of {} has not finished ({have} of its {} runs are in {}): \
                 run it again (it resumes) or re-submit it",
                target.display(),
                mine.len(),
                dir.display()
            );
        }
        ready.push((shard, dir, mine));
    }
    if !missing.is_empty() {
        let (s, are, them) = if missing.len() > 1 {
            ("s", "are", "them")
        } else {
            ("", "is", "it")
        };
        bail!(
            "shard{s} {} of {} {are} missing from {}: run {them} (`--shard K/{count}`) or re-submit {them}",
            missing.join(", "),
            target.display(),
            root.display(),
        );
    }
    for (shard, dir, mine) in ready {
        for r in mine {
            let file = run_file_in(&dir, r);
            let text = fs::read_to_string(&file)
                .with_context(|| format!("shard {shard} of {} lacks run {r}", target.display()))?;
            store.write(&format!("run_{r:04}.json"), &text)?;
        }
    }
    Ok(())
}

/// The shards of a training are merged and written: they go.
pub fn remove_shards(target: &Path) -> Result<()> {
    let root = beside(target, ".shards");
    if root.exists() {
        fs::remove_dir_all(&root).with_context(|| format!("cannot remove {}", root.display()))?;
    }
    Ok(())
}

fn run_file_in(dir: &Path, run: usize) -> PathBuf {
    dir.join(format!("run_{run:04}.json"))
}

/// Reads a small text file (settings), refusing one larger than 1 MiB.
fn read_small(path: &Path) -> Result<String> {
    crate::experiments::read_text(path, 1 << 20, "file")
}

#[cfg(unix)]
fn same_file(f: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (f.metadata(), fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn same_file(_f: &File, path: &Path) -> bool {
    path.is_dir()
}
