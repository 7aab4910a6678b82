//! The bounds of pmp's counts and magnitudes, checked before anything is computed and
//! named in their errors: what one machine can hold in memory and finish (every
//! episode's cost and every evaluated roll-out are kept), and what keeps costs finite.

use anyhow::{Result, bail};

/// Independent learning runs of one training.
pub const MAX_RUNS: usize = 10_000;
/// Episodes per run.
pub const MAX_EPISODES: usize = 10_000_000;
/// Runs × episodes: the learning curve keeps every episode's cost (8 bytes, 0.8 GB).
pub const MAX_TOTAL_EPISODES: usize = 100_000_000;
/// Roll-outs averaged per evaluation.
pub const MAX_ROLLOUTS_PER_EVAL: usize = 10_000;
/// Via-point roll-outs of one evaluation (each kept: 1.6 kB).
pub const MAX_ROLLOUTS: usize = 1_000_000;
/// Balancing roll-outs of one evaluation or generalisation setting (each kept with its
/// 500 states and torques: about 50 kB).
pub const MAX_BALANCE_ROLLOUTS: usize = 10_000;
/// Worker threads.
pub const MAX_THREADS: usize = 1024;

/// Checks that the count `flag` lies in `min..=max`.
pub fn count(flag: &str, value: usize, min: usize, max: usize) -> Result<()> {
    if value < min || value > max {
        bail!("{flag} must be between {min} and {max}, not {value}");
    }
    Ok(())
}

/// Threads when none are set: the CPUs SLURM gave the job (`SLURM_CPUS_PER_TASK`), else
/// the CPUs this process may use.
pub fn default_threads() -> usize {
    std::env::var("SLURM_CPUS_PER_TASK")
        .ok()
        .and_then(|v| v.trim().parse::<usize>().ok())
        .filter(|&n| (1..=MAX_THREADS).contains(&n))
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}
