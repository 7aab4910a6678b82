//! `pmp`: Planning Movement Primitives (Rückert, Neumann, Toussaint, Maass 2013).
//!
//! The engine behind the `pmp` command. Each idea lives in one module:
//!
//! - [`dynamics`]: plant models that step and linearise (continuous dynamics, integrators);
//! - [`planner`]: AICO, which turns a dynamics model and a per-step cost into a
//!   time-varying feedback controller `u_t = O_t x_t + o_t`;
//! - [`primitives`]: PMPs (parameters → intrinsic cost → controller);
//! - [`tasks`]: plants with their start states, noise and extrinsic costs;
//! - [`search`]: policy search (CMA-ES) behind an ask/tell interface, and the learning loop;
//! - [`experiments`]: train, evaluate, plan, as the command runs them;
//! - [`output`]: CSV, JSON and PNG writers into results folders that appear whole or not
//!   at all;
//! - [`rng`]: seeded random streams that make every result reproducible;
//! - [`text`]: numbers as messages show them.

pub mod dynamics;
pub mod experiments;
pub mod linalg;
pub mod output;
pub mod planner;
pub mod primitives;
pub mod rng;
pub mod search;
pub mod slurm;
pub mod tasks;
pub mod text;
