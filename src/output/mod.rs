//! Output: CSV, JSON and PNG files, written atomically (a temporary name, then a rename),
//! so that a failed run never leaves a half-written result behind.

pub mod plot;

use anyhow::{Context, Result};
use serde::Serialize;
use std::fs;
use std::path::{Path, PathBuf};

/// A results folder. Nothing is created until the first file is written.
#[derive(Clone, Debug)]
pub struct OutDir {
    root: PathBuf,
}

impl OutDir {
    /// A results folder at `root`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The folder's path.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The path of a file in the folder.
    pub fn path(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    fn temp_for(&self, name: &str) -> Result<(PathBuf, PathBuf)> {
        let dest = self.path(name);
        let parent = dest.parent().unwrap_or(&self.root).to_path_buf();
        fs::create_dir_all(&parent)
            .with_context(|| format!("cannot create the output folder {}", parent.display()))?;
        let file = dest
            .file_name()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        // Keep the extension last: the PNG encoder picks its format from it.
        let temp = parent.join(format!(".tmp-{}-{}", std::process::id(), file));
        Ok((temp, dest))
    }

    /// Writes bytes to `name` atomically.
    pub fn write_bytes(&self, name: &str, bytes: &[u8]) -> Result<PathBuf> {
        let (temp, dest) = self.temp_for(name)?;
        fs::write(&temp, bytes).with_context(|| format!("cannot write {}", temp.display()))?;
        fs::rename(&temp, &dest).with_context(|| format!("cannot write {}", dest.display()))?;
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

    /// Draws a PNG through `draw`, which receives the temporary path to draw to.
    pub fn write_png(&self, name: &str, draw: impl FnOnce(&Path) -> Result<()>) -> Result<PathBuf> {
        let (temp, dest) = self.temp_for(name)?;
        if let Err(e) = draw(&temp) {
            let _ = fs::remove_file(&temp);
            return Err(e.context(format!("cannot draw {}", dest.display())));
        }
        fs::rename(&temp, &dest).with_context(|| format!("cannot write {}", dest.display()))?;
        Ok(dest)
    }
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
