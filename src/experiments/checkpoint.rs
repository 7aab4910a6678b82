//! Finished learning runs kept on disk while a training runs, so that an interrupted
//! training resumes where it stopped: `<out>.partial/` beside the results folder holds
//! the settings and one file per finished run. Every run draws from its own seeded
//! streams, so a resumed training writes the same bytes as an uninterrupted one.
//!
//! The folder is locked while a training uses it: a second training into the same
//! results folder is refused instead of mixing its runs into the first one's.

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
/// out what does not decide them, such as threads and the output folder) and this pmp's
/// version.
fn fingerprint(settings: &impl Serialize) -> Result<serde_json::Value> {
    Ok(serde_json::json!({
        "settings": settings,
        "pmp_version": env!("CARGO_PKG_VERSION"),
    }))
}

/// The keys in which two fingerprints differ (the settings' own keys where both have
/// them).
fn differences(a: &serde_json::Value, b: &serde_json::Value) -> Vec<String> {
    if a.get("pmp_version") != b.get("pmp_version") {
        return vec!["pmp_version".into()];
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

impl RunStore {
    /// The store of a training into `target`: `<target>.partial`, created or (with the
    /// same settings) resumed. Refused when another training holds it, or when it holds
    /// runs of other settings.
    pub fn open(target: &Path, settings: &impl Serialize) -> Result<Self> {
        let name = target
            .file_name()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        let dir = target.with_file_name(format!("{name}.partial"));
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
        self.dir.join(format!("run_{run:04}.json"))
    }

    /// How many runs are finished.
    pub fn finished(&self, runs: usize) -> usize {
        (0..runs).filter(|&r| self.run_file(r).is_file()).count()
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

    /// The training is written: the store goes.
    pub fn finish(self) -> Result<()> {
        fs::remove_dir_all(&self.dir)
            .with_context(|| format!("cannot remove {}", self.dir.display()))
    }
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
