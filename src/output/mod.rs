//! Output: CSV, JSON and PNG files in results folders that appear whole or not at all.
//!
//! A command's folder ([`OutDir::staged`]) is written under a hidden, unpredictable
//! name beside its target and renamed into place by [`OutDir::commit`] once every file
//! is in it, replacing the folder a previous run left there (so no file of an earlier
//! run survives beside the new ones). A run that fails, is interrupted (Ctrl-C, SIGTERM)
//! or is killed leaves the target as it was; its staging folder is removed on the way
//! out, or by the next run into the same parent if the process was killed outright.
//! Files written straight into a shared folder ([`OutDir::new`], e.g. `results/`'s
//! combined figures) are each written under a fresh name and renamed.

pub mod plot;
mod staging;

pub use staging::{forget_interrupt_note, on_interrupt, sweep_stale, watch_interrupts};

use anyhow::{Context, Result, bail};
use serde::Serialize;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A results folder.
#[derive(Debug)]
pub struct OutDir {
    /// Where files are written: the target itself, or its staging folder.
    root: PathBuf,
    /// The folder the results are for.
    target: PathBuf,
    /// Staged: the staging folder is renamed to `target` on commit.
    staged: bool,
}

impl OutDir {
    /// Files written straight into the folder at `root`, each atomically; nothing is
    /// created until the first file is written.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        let root = root.into();
        Self {
            target: root.clone(),
            root,
            staged: false,
        }
    }

    /// A folder that appears at `target` whole or not at all, checked before any
    /// computation: `target` must not name a file, and if it is a folder it must be
    /// empty or a results folder of pmp's (it has a `summary.json`), which the commit
    /// replaces.
    pub fn staged(target: impl Into<PathBuf>) -> Result<Self> {
        let target = target.into();
        check_target(&target)?;
        let root = staging::create(&target, "staging")?;
        Ok(Self {
            root,
            target,
            staged: true,
        })
    }

    /// Where the files go until the commit.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The folder the results are for.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// The path of a file in the folder (under the staging folder until the commit).
    pub fn path(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    /// Puts a staged folder in place of its target (replacing what a previous run left
    /// there); a folder of [`OutDir::new`] is already in place.
    pub fn commit(mut self) -> Result<PathBuf> {
        if self.staged {
            fs::create_dir_all(&self.root)?;
            staging::publish(&self.root, &self.target)?;
            self.staged = false;
        }
        Ok(self.target.clone())
    }

    fn prepare(&self, name: &str) -> Result<(PathBuf, PathBuf)> {
        if name.is_empty() || Path::new(name).is_absolute() || name.split('/').any(|c| c == "..") {
            bail!("internal: bad output file name '{name}'");
        }
        let dest = self.path(name);
        let parent = dest.parent().unwrap_or(&self.root).to_path_buf();
        fs::create_dir_all(&parent)
            .with_context(|| format!("cannot create the output folder {}", self.shown(&parent)))?;
        let file = dest
            .file_name()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        // Keep the extension last: the PNG encoder picks its format from it.
        let temp = parent.join(format!(".pmp-tmp-{}-{}", staging::token(), file));
        Ok((temp, dest))
    }

    /// The path a user knows: under the target, not the staging folder.
    fn shown(&self, p: &Path) -> String {
        match p.strip_prefix(&self.root) {
            Ok(rel) => self.target.join(rel).display().to_string(),
            Err(_) => p.display().to_string(),
        }
    }

    /// Writes bytes to `name` atomically (a fresh temporary file, never through a link).
    pub fn write_bytes(&self, name: &str, bytes: &[u8]) -> Result<PathBuf> {
        let (temp, dest) = self.prepare(name)?;
        let written = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&temp)
            .and_then(|mut f| f.write_all(bytes).and_then(|_| f.sync_data()));
        if let Err(e) = written {
            let _ = fs::remove_file(&temp);
            return Err(e).with_context(|| format!("cannot write {}", self.shown(&dest)));
        }
        fs::rename(&temp, &dest).with_context(|| format!("cannot write {}", self.shown(&dest)))?;
        Ok(dest)
    }

    /// Writes a value as pretty JSON (with a final newline).
    pub fn write_json<T: Serialize>(&self, name: &str, value: &T) -> Result<PathBuf> {
        let mut s = serde_json::to_string_pretty(value)?;
        s.push('\n');
        self.write_bytes(name, s.as_bytes())
    }

    /// Writes a CSV file from a header and rows of already formatted fields.
    pub fn write_csv<R, I, S>(&self, name: &str, header: &[&str], rows: R) -> Result<PathBuf>
    where
        R: IntoIterator<Item = I>,
        I: IntoIterator<Item = S>,
        S: AsRef<str>,
    {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record(header)?;
        for r in rows {
            w.write_record(r.into_iter().map(|s| s.as_ref().to_string()))?;
        }
        let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
        self.write_bytes(name, &bytes)
    }

    /// Draws a PNG through `draw`, which receives the temporary path to draw to (a file
    /// this process has just created).
    pub fn write_png(&self, name: &str, draw: impl FnOnce(&Path) -> Result<()>) -> Result<PathBuf> {
        let (temp, dest) = self.prepare(name)?;
        fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&temp)
            .with_context(|| format!("cannot write {}", self.shown(&dest)))?;
        if let Err(e) = draw(&temp) {
            let _ = fs::remove_file(&temp);
            return Err(e.context(format!("cannot draw {}", self.shown(&dest))));
        }
        fs::rename(&temp, &dest).with_context(|| format!("cannot write {}", self.shown(&dest)))?;
        Ok(dest)
    }
}

impl Drop for OutDir {
    /// An uncommitted staging folder is removed: a failed run leaves nothing.
    fn drop(&mut self) {
        if self.staged {
            staging::discard(&self.root);
        }
    }
}

/// Whether `target` may receive a results folder: not a file, not a folder of someone
/// else's.
pub fn check_target(target: &Path) -> Result<()> {
    if target.as_os_str().is_empty() {
        bail!("the output folder must not be empty");
    }
    if target.file_name().is_none() {
        bail!(
            "the output folder {} must name a folder of its own (not '.', '..' or '/')",
            target.display()
        );
    }
    match fs::symlink_metadata(target) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => bail!("cannot use the output folder {}: {e}", target.display()),
        Ok(m) if m.file_type().is_symlink() => bail!(
            "the output folder {} is a symbolic link; give the folder it points to",
            target.display()
        ),
        Ok(m) if !m.is_dir() => bail!(
            "the output folder {} exists and is not a folder",
            target.display()
        ),
        Ok(_) => {
            let mut entries = fs::read_dir(target)
                .with_context(|| format!("cannot read the output folder {}", target.display()))?;
            let empty = entries.next().is_none();
            // `model_check.json`: what `pmp model` wrote before its summary was named so.
            if empty
                || target.join("summary.json").is_file()
                || target.join("model_check.json").is_file()
            {
                Ok(())
            } else {
                bail!(
                    "the output folder {} holds files that are not a pmp result (no summary.json); \
                     a run replaces its whole folder, so give a new or empty one",
                    target.display()
                )
            }
        }
    }
}

/// A line on standard error for the user (progress, notes); a closed or full standard
/// error loses the line instead of stopping the work.
#[macro_export]
macro_rules! note {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr().lock(), $($arg)*);
    }};
}

/// A float as CSV text: the shortest representation that reads back to the same number.
pub fn num(x: f64) -> String {
    format!("{x}")
}

/// Mean and sample standard deviation.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = xs.iter().sum::<f64>() / n;
    let v = if xs.len() > 1 {
        xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, v.sqrt())
}

/// The median of a list (None when empty).
pub fn median(xs: &[f64]) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pmp-out-{}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    /// A link planted where a file is to be written is replaced, never written through.
    #[cfg(unix)]
    #[test]
    fn writes_never_follow_a_planted_link() {
        let d = scratch("link");
        let victim = d.join("victim");
        fs::write(&victim, "precious").unwrap();
        fs::create_dir_all(d.join("shared")).unwrap();
        std::os::unix::fs::symlink(&victim, d.join("shared/figure.csv")).unwrap();
        OutDir::new(d.join("shared"))
            .write_bytes("figure.csv", b"new")
            .unwrap();
        assert_eq!(fs::read_to_string(&victim).unwrap(), "precious");
        assert_eq!(
            fs::read_to_string(d.join("shared/figure.csv")).unwrap(),
            "new"
        );
        // A staged folder whose target is a link is refused.
        std::os::unix::fs::symlink(d.join("shared"), d.join("linked")).unwrap();
        assert!(OutDir::staged(d.join("linked")).is_err());
    }

    /// A staged folder is invisible until its commit, replaces the old folder whole, and
    /// vanishes when dropped uncommitted.
    #[test]
    fn a_staged_folder_appears_whole_or_not_at_all() {
        let d = scratch("staged");
        let target = d.join("r");
        let a = OutDir::staged(&target).unwrap();
        a.write_bytes("old.csv", b"1").unwrap();
        a.write_json("summary.json", &1).unwrap();
        assert!(!target.exists());
        a.commit().unwrap();
        let b = OutDir::staged(&target).unwrap();
        b.write_json("summary.json", &2).unwrap();
        b.commit().unwrap();
        assert!(!target.join("old.csv").exists());
        assert_eq!(
            fs::read_to_string(target.join("summary.json")).unwrap(),
            "2\n"
        );
        let c = OutDir::staged(&target).unwrap();
        c.write_bytes("half.csv", b"x").unwrap();
        drop(c);
        assert!(!target.join("half.csv").exists());
        let names: Vec<_> = fs::read_dir(&d)
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }

    /// What a process killed outright left is removed by the next run into the folder;
    /// a live process's work is not touched.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_killed_runs_staging_is_swept() {
        let d = scratch("sweep");
        // Pid 2^31 - 1 is never alive (pid_max is at most 2^22).
        let dead = d.join(".pmp-staging-2147483647-0000abcd-r");
        fs::create_dir_all(dead.join("policies")).unwrap();
        fs::write(d.join(".pmp-tmp-2147483647-0000abcd-figure.png"), "cut").unwrap();
        let live = d.join(format!(".pmp-staging-{}-0000abcd-r", std::process::id()));
        fs::create_dir_all(&live).unwrap();
        let o = OutDir::staged(d.join("r")).unwrap();
        assert!(!dead.exists());
        assert!(!d.join(".pmp-tmp-2147483647-0000abcd-figure.png").exists());
        assert!(live.exists());
        drop(o);
    }
}
