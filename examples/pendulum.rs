//! A new task on pmp's engine, built from outside the crate: a torque-limited pendulum
//! that must swing back through a via-point and come to rest at a target angle (the
//! via-point task of section 4.1 on a nonlinear plant whose motor is too weak to hold
//! every posture on the way). Only what a new task needs is written here:
//! - the plant as [`ContinuousDynamics`], its acceleration written once over
//!   [`Scalar`] so that [`Dual`] numbers give its exact Jacobians, integrated by [`Rk4`];
//! - the task as [`Task`]: start, torque noise and limit, a roll-out of any controller and
//!   its extrinsic cost in labelled parts;
//! - a PMP as [`Primitive`]: 8 parameters (the via-point's time and angle, each phase's
//!   precisions and control cost, eq. 3-4) become a [`ViaPointCost`] that AICO plans with
//!   hard torque bounds into `u_t = O_t x_t + o_t`;
//! - learning by CMA-ES through [`Episodic`] and the ask/tell executor [`learn`].
//!
//! `cargo run --release --example pendulum -- [SEED] [EPISODES] [RESTARTS]` prints the
//! costs before learning, of the hand-set and of the learned PMP over 100 fresh roll-outs, the learned via-point beside the
//! task's, and the planned torques against the limit; `tests/new_task.rs` runs the same
//! functions and checks them.

use nalgebra::{SMatrix, Vector1, Vector2};
use pmp::dynamics::dual::{Dual, Scalar};
use pmp::dynamics::{ContinuousDynamics, Controller, Dynamics, Rk4, StepJacobian};
use pmp::experiments::objective::{Episodic, Objective};
use pmp::planner::aico::{Aico, AicoSettings, LinearisationPoint};
use pmp::planner::{Phase, PhaseBoundary, Plan, PlanError, ViaPointCost};
use pmp::primitives::Primitive;
use pmp::rng::{self, Rng, purpose};
use pmp::search::{CmaEs, CmaSettings, CurveRecorder, Optimizer, ParamSpace, learn};
use pmp::tasks::{CostBreakdown, Rollout, Task};

/// A rigid pendulum driven at its hinge: `x = [φ, φ̇]`, `φ = 0` hanging down,
/// `m l² φ̈ = u − m g l sin φ − b φ̇`.
#[derive(Clone, Copy, Debug)]
pub struct Pendulum {
    /// Mass (kg) at the end of a massless rod.
    pub mass: f64,
    /// Rod length (m).
    pub length: f64,
    /// Viscous damping at the hinge (N m s).
    pub damping: f64,
}

impl Pendulum {
    /// `φ̈`, on any [`Scalar`]: on `f64` it simulates, on [`Dual`] it differentiates.
    fn acceleration<S: Scalar>(&self, phi: S, phi_dot: S, u: S) -> S {
        let inertia = self.mass * self.length * self.length;
        (u - phi.sin() * (self.mass * 9.81 * self.length) - phi_dot * self.damping)
            * (1.0 / inertia)
    }
}

impl ContinuousDynamics<2, 1> for Pendulum {
    fn xdot(&self, x: &Vector2<f64>, u: &Vector1<f64>) -> Vector2<f64> {
        Vector2::new(x[1], self.acceleration(x[0], x[1], u[0]))
    }

    fn jacobians(&self, x: &Vector2<f64>, u: &Vector1<f64>) -> (SMatrix<f64, 2, 2>, Vector2<f64>) {
        // One dual pass: derivatives with respect to φ, φ̇ and u.
        let a = self.acceleration(
            Dual::<3>::var(x[0], 0),
            Dual::var(x[1], 1),
            Dual::var(u[0], 2),
        );
        (
            SMatrix::<f64, 2, 2>::new(0.0, 1.0, a.d[0], a.d[1]),
            Vector2::new(0.0, a.d[2]),
        )
    }

    fn is_second_order(&self) -> bool {
        true
    }
}

/// The task: from rest hanging down, pass `via_angle` at `via_time` and be at rest at
/// `target` at T, with torques clipped to `±limit` and torque noise `σ`.
#[derive(Clone, Debug)]
pub struct SwingTask {
    /// The plant.
    pub pendulum: Pendulum,
    /// Control step (s).
    pub dt: f64,
    /// States T.
    pub horizon: usize,
    /// The via-point's time (s) and angle (rad).
    pub via_time: f64,
    pub via_angle: f64,
    /// The final angle (rad).
    pub target: f64,
    /// The motor's limit (N m), enforced by clipping.
    pub limit: f64,
    /// Torque noise σ (N m), added before clipping.
    pub noise: f64,
}

impl Default for SwingTask {
    fn default() -> Self {
        Self {
            pendulum: Pendulum {
                mass: 1.0,
                length: 1.0,
                damping: 0.1,
            },
            dt: 0.01,
            horizon: 150,
            via_time: 0.6,
            via_angle: -0.6,
            target: 1.0,
            limit: 10.0,
            noise: 0.5,
        }
    }
}

impl SwingTask {
    /// The plant as the simulator and the planner step it: RK4, 2 sub-steps, exact step
    /// Jacobians.
    pub fn plant(&self) -> Rk4<Pendulum> {
        Rk4 {
            plant: self.pendulum,
            dt: self.dt,
            substeps: 2,
            jacobian: StepJacobian::Exact,
        }
    }

    /// The via-point's state index (0-based).
    pub fn via_index(&self) -> usize {
        (self.via_time / self.dt).round() as usize
    }
}

impl Task<2, 1> for SwingTask {
    fn horizon(&self) -> usize {
        self.horizon
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn start_state(&self) -> Vector2<f64> {
        Vector2::zeros()
    }
    fn cost_labels(&self) -> &'static [&'static str] {
        &["target", "via_point", "control"]
    }
    fn validate(&self) -> Result<(), String> {
        if self.horizon < 3 || self.via_index() == 0 || self.via_index() >= self.horizon - 1 {
            return Err(format!(
                "the via-point at {} s is not inside the movement",
                self.via_time
            ));
        }
        Ok(())
    }

    fn rollout(&self, controller: &dyn Controller<2, 1>, rng: &mut Rng) -> Rollout<2, 1> {
        let plant = self.plant();
        let mut x = self.start_state();
        let (mut states, mut controls, mut commands) = (vec![x], vec![], vec![]);
        for k in 0..self.horizon - 1 {
            let command = controller.control(k, &x);
            let u = (command + Vector1::new(self.noise * rng.normal()))
                .map(|v| v.clamp(-self.limit, self.limit));
            x = plant.step(&x, &u);
            states.push(x);
            controls.push(u);
            commands.push(command);
        }
        let last = states[self.horizon - 1];
        let via = states[self.via_index()][0] - self.via_angle;
        let values = vec![
            1e4 * (last[0] - self.target).powi(2) + 1e3 * last[1].powi(2),
            1e4 * via * via,
            1e-3 * controls.iter().map(|u| u[0] * u[0]).sum::<f64>(),
        ];
        Rollout {
            states,
            controls,
            commands,
            fallen: false,
            t_s: self.horizon,
            cost: CostBreakdown {
                labels: self.cost_labels(),
                values,
            },
        }
    }

    fn failure_cost(&self) -> f64 {
        1e9
    }

    fn add_cost_per_step(&self, r: &Rollout<2, 1>, out: &mut [f64]) {
        for (t, u) in r.controls.iter().enumerate() {
            out[t] += 1e-3 * u[0] * u[0];
        }
        out[self.via_index()] += r.cost.values[1];
        out[self.horizon - 1] += r.cost.values[0];
    }
}

/// The pendulum's PMP: `θ = [d, g, log10 r_φ, log10 r_φ̇, log10 h]` of the via-point's
/// phase and `[log10 r_φ, log10 r_φ̇, log10 h]` of the phase that ends at the target.
pub struct SwingPmp;

impl SwingPmp {
    /// The hand-set parameters: the task's own via-point, stiff precisions.
    pub fn handset(task: &SwingTask) -> Vec<f64> {
        vec![
            task.via_time,
            task.via_angle,
            4.0,
            -2.0,
            -3.0,
            4.0,
            3.0,
            -3.0,
        ]
    }

    /// The intrinsic cost of `theta` (eq. 3-4, two phases).
    pub fn cost(theta: &[f64], task: &SwingTask) -> ViaPointCost<2, 1> {
        let via = (theta[0] / task.dt).clamp(2.0, (task.horizon - 2) as f64);
        ViaPointCost {
            phases: vec![
                Phase::from_log10(via, Vector2::new(theta[1], 0.0), &theta[2..4], &theta[4..5]),
                Phase::from_log10(
                    (task.horizon - 1) as f64,
                    Vector2::new(task.target, 0.0),
                    &theta[5..7],
                    &theta[7..8],
                ),
            ],
            kappa: 0.0,
            boundary: PhaseBoundary::Blended,
        }
    }

    /// AICO on the cost, in roll-out mode with the motor's limit as hard bounds.
    pub fn plan(theta: &[f64], task: &SwingTask) -> Result<Plan<2, 1>, PlanError> {
        let cost = Self::cost(theta, task);
        let settings = AicoSettings {
            linearise_on: LinearisationPoint::Rollout,
            covariance: false,
            ..AicoSettings::default()
        };
        let limit = Vector1::new(task.limit);
        let init = vec![task.start_state(); task.horizon];
        let controls = vec![Vector1::zeros(); task.horizon - 1];
        Aico::new(task.horizon, settings)?
            .with_control_bounds(-limit, limit)?
            .solve(&task.plant(), &cost, &init, &controls)
    }
}

impl Primitive<SwingTask, 2, 1> for SwingPmp {
    fn space(&self, _task: &SwingTask) -> ParamSpace {
        ParamSpace::new(
            &[
                "d1",
                "g1",
                "log10_r1_pos",
                "log10_r1_vel",
                "log10_h1",
                "log10_r2_pos",
                "log10_r2_vel",
                "log10_h2",
            ],
            &[0.1, -2.0, 0.0, -6.0, -6.0, 0.0, -6.0, -6.0],
            &[1.4, 2.0, 6.0, 4.0, 0.0, 6.0, 4.0, 0.0],
        )
    }

    /// Before learning, the via-point is the start state (paper section 3.5) and every
    /// other parameter is at the centre of its range.
    fn initial(&self, task: &SwingTask) -> Vec<f64> {
        let mut theta = self.space(task).centre();
        theta[1] = task.start_state()[0];
        theta
    }

    fn controller(
        &self,
        theta: &[f64],
        task: &SwingTask,
    ) -> Result<Box<dyn Controller<2, 1>>, PlanError> {
        Ok(Box::new(Self::plan(theta, task)?.controller))
    }
}

/// What [`run`] found.
pub struct Outcome {
    /// The PMP's mean cost before learning, over 100 fresh roll-outs.
    pub initial: f64,
    /// The hand-set PMP's, on the same roll-outs' noise.
    pub handset: f64,
    /// The learned PMP's (the final CMA-ES mean), on the same roll-outs' noise.
    pub learned: f64,
    /// The learned parameters.
    pub theta: Vec<f64>,
    /// The largest planned torque of the learned PMP over the limit.
    pub torque_ratio: f64,
    /// The learned PMP's mean distance to the via-point at the via-point's time (rad).
    pub via_error: f64,
}

/// Learns the PMP on the default task with CMA-ES (at most `restarts` IPOP restarts) for
/// `episodes` episodes of 10 roll-outs from `seed`, and judges the PMP before learning,
/// the hand-set and the learned PMP on 100 fresh roll-outs.
pub fn run(seed: u64, episodes: usize, restarts: usize) -> Result<Outcome, PlanError> {
    let task = SwingTask::default();
    let objective = Episodic::new(task.clone(), SwingPmp, 10, 0.1);
    let space = objective.space().clone();
    let n = space.search_dim();
    let mut es = CmaEs::new(
        space.to_unit(&objective.initial()),
        objective.exploration(),
        Some((
            nalgebra::DVector::zeros(n),
            nalgebra::DVector::from_element(n, 1.0),
        )),
        &CmaSettings {
            restarts,
            population_growth: 2.0,
            ..CmaSettings::default()
        },
        rng::stream(seed, &[purpose::SEARCH]),
    );
    let mut curve = CurveRecorder::default();
    learn(
        &mut es,
        |_, generation, z| {
            let theta = space.from_unit(z);
            objective.evaluate(&theta, &|i| {
                rng::stream(seed, &[purpose::TRAIN_NOISE, generation as u64, i as u64])
            })
        },
        episodes,
        &mut [&mut curve],
    );
    let theta = space.from_unit(&es.mean());
    let judged = |theta: &[f64]| objective.assess(theta, 100, seed, &[]).cost_mean;
    let plan = SwingPmp::plan(&theta, &task)?;
    let torque_ratio = plan.controls.iter().map(|u| u[0].abs()).fold(0.0, f64::max) / task.limit;
    let controller = plan.controller;
    let via_error = (0..100)
        .map(|i| {
            let r = task.rollout(
                &controller,
                &mut rng::stream(seed, &[purpose::EVAL_NOISE, i]),
            );
            (r.states[task.via_index()][0] - task.via_angle).abs()
        })
        .sum::<f64>()
        / 100.0;
    Ok(Outcome {
        initial: judged(&objective.initial()),
        handset: judged(&SwingPmp::handset(&task)),
        learned: judged(&theta),
        theta,
        torque_ratio,
        via_error,
    })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let seed = args.next().map_or(Ok(1), |s| s.parse())?;
    let episodes = args.next().map_or(Ok(400), |s| s.parse())?;
    let task = SwingTask::default();
    let restarts = args.next().map_or(Ok(0), |s| s.parse())?;
    let o = run(seed, episodes, restarts)?;
    println!(
        "before learning: cost {:.1} over 100 roll-outs; hand-set PMP: {:.2}",
        o.initial, o.handset
    );
    println!(
        "learned PMP ({episodes} episodes, seed {seed}): cost {:.2}",
        o.learned
    );
    println!(
        "learned via-point: {:.3} s at {:.3} rad (the task's: {} s at {} rad); the roll-outs pass it within {:.4} rad",
        o.theta[0], o.theta[1], task.via_time, task.via_angle, o.via_error
    );
    println!("largest planned torque: {:.4} of the limit", o.torque_ratio);
    Ok(())
}
