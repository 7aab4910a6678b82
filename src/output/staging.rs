//! Staging folders and their clean-up: the hidden names `.pmp-<kind>-<pid>-<random>-…`
//! beside a target, the rename that publishes one, and what an interrupt removes.

use anyhow::{Context, Result, bail};
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Staging folders of this process not yet published: removed on an interrupt.
static ACTIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
/// What to tell the user on an interrupt (e.g. where finished runs were kept).
static NOTES: Mutex<Vec<String>> = Mutex::new(Vec::new());

/// `<pid>-<random>`: a name part no other process (and no earlier call) uses.
pub fn token() -> String {
    format!("{}-{:08x}", std::process::id(), rand::random::<u32>())
}

/// The folder a target lives in (`.` for a bare name).
fn parent_of(target: &Path) -> PathBuf {
    match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

fn file_name(target: &Path) -> String {
    target
        .file_name()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default()
}

/// Creates a fresh staging folder beside `target` (never an existing one, never through
/// a link) and registers it for removal on an interrupt.
pub fn create(target: &Path, kind: &str) -> Result<PathBuf> {
    let parent = parent_of(target);
    fs::create_dir_all(&parent)
        .with_context(|| format!("cannot create the output folder {}", parent.display()))?;
    sweep_stale(&parent);
    let dir = parent.join(format!(".pmp-{kind}-{}-{}", token(), file_name(target)));
    fs::create_dir(&dir)
        .with_context(|| format!("cannot create a folder in {}", parent.display()))?;
    ACTIVE
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push(dir.clone());
    Ok(dir)
}

/// Renames `staging` to `target`, moving a folder already there aside first and removing
/// it after: the target is at every moment either the old folder or the new one.
pub fn publish(staging: &Path, target: &Path) -> Result<()> {
    let parent = parent_of(target);
    let mut aside = Vec::new();
    let mut result = Ok(());
    for _ in 0..16 {
        match fs::rename(staging, target) {
            Ok(()) => {
                result = Ok(());
                break;
            }
            Err(e) if fs::symlink_metadata(target).is_ok() => {
                let old = parent.join(format!(".pmp-old-{}-{}", token(), file_name(target)));
                match fs::rename(target, &old) {
                    Ok(()) => aside.push(old),
                    Err(e2) if e2.kind() == std::io::ErrorKind::NotFound => {}
                    Err(e2) => {
                        result = Err(anyhow::anyhow!(
                            "cannot replace {} ({e}; moving it aside: {e2})",
                            target.display()
                        ));
                        break;
                    }
                }
                result = Err(anyhow::anyhow!("cannot replace {}: {e}", target.display()));
            }
            Err(e) => {
                result = Err(anyhow::anyhow!("cannot write {}: {e}", target.display()));
                break;
            }
        }
    }
    for old in aside {
        if let Err(e) = fs::remove_dir_all(&old) {
            crate::note!(
                "warning: the previous {} was moved to {} but not removed ({e})",
                target.display(),
                old.display()
            );
        }
    }
    if result.is_ok() {
        forget(staging);
    }
    result
}

/// Removes an unpublished staging folder.
pub fn discard(staging: &Path) {
    let _ = fs::remove_dir_all(staging);
    forget(staging);
}

fn forget(staging: &Path) {
    ACTIVE
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .retain(|p| p != staging);
}

/// Whether a process is alive (Linux's /proc; elsewhere every process counts as alive).
fn alive(pid: u32) -> bool {
    if !Path::new("/proc/self").exists() {
        return true;
    }
    pid == std::process::id() || Path::new("/proc").join(pid.to_string()).exists()
}

/// Removes the staging folders, set-aside folders and temporary files that processes
/// killed outright left in `dir`.
pub fn sweep_stale(dir: &Path) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let Some(rest) = name.strip_prefix(".pmp-") else {
            continue;
        };
        let mut parts = rest.splitn(3, '-');
        let (Some(kind), Some(pid)) = (parts.next(), parts.next()) else {
            continue;
        };
        if !matches!(kind, "staging" | "old" | "tmp") {
            continue;
        }
        let Ok(pid) = pid.parse::<u32>() else {
            continue;
        };
        if !alive(pid) {
            let p = e.path();
            let _ = if p.is_dir() && !p.is_symlink() {
                fs::remove_dir_all(&p)
            } else {
                fs::remove_file(&p)
            };
        }
    }
}

/// Installs the handler of Ctrl-C and SIGTERM: it removes this process's staging
/// folders, prints what was registered with [`on_interrupt`] and exits with 130.
pub fn watch_interrupts() -> Result<()> {
    let installed = ctrlc::set_handler(|| {
        let dirs: Vec<PathBuf> = ACTIVE.lock().unwrap_or_else(|e| e.into_inner()).clone();
        for d in dirs {
            let _ = fs::remove_dir_all(d);
        }
        use std::io::Write;
        let mut err = std::io::stderr().lock();
        let _ = writeln!(err);
        for n in NOTES.lock().unwrap_or_else(|e| e.into_inner()).iter() {
            let _ = writeln!(err, "{n}");
        }
        let _ = writeln!(err, "interrupted: no results folder was written or changed");
        std::process::exit(130);
    });
    match installed {
        Ok(()) | Err(ctrlc::Error::MultipleHandlers) => Ok(()),
        Err(e) => bail!("cannot install the interrupt handler: {e}"),
    }
}

/// A line the interrupt handler prints (e.g. where finished runs were kept).
pub fn on_interrupt(note: String) {
    NOTES.lock().unwrap_or_else(|e| e.into_inner()).push(note);
}

/// Takes back a line of [`on_interrupt`] (what it said no longer holds).
pub fn forget_interrupt_note(note: &str) {
    NOTES
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .retain(|n| n != note);
}
