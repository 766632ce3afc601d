//! `urcan sim`: the whole closed loop — the same master and emulator code exchanging the same
//! frames over the in-process bus, PDO quantisation and the one-cycle CST delay included — on a
//! virtual clock, as fast as the CPU allows.
//!
//! Metrics use the plant's true link angles (what a laser tracker would see), compared with the
//! reference of the cycle whose SYNC sampled that state. The controllers know nominal parameters
//! only: the plant has friction they do not model.

use super::lockstep::{Link, Lockstep, Peer};
use crate::bridge::budget::Verdict;
use crate::bridge::master::{Command, MasterOptions};
use crate::bridge::master::{Master, Phase};
use crate::bridge::motion::Motion;
use crate::canopen::Monotonic;
use crate::config::Config;
use crate::control::trajectory::{CircleParams, SineParams, COMFORTABLE_POSE};
use crate::control::Program;
use crate::control::{
    ControllerKind, JointMeasurements, JointParams, Metrics, TrackingResult, Trajectory,
};
use crate::emulator::{Emulator, EmulatorOptions};
use crate::model::Arm;
use serde::Serialize;
use std::time::Instant;

/// Which path to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum PathKind {
    /// urcan's circle (the training path of `urcan tune`): 0.10 m radius in the vertical yz
    /// plane, 2 s per revolution (0.31 m/s), two revolutions. Radius, period and duration are
    /// urcan's choice: the paper the controllers follow gives none.
    Circle,
    /// urcan's sine (training): 0.15 m excursion along z over a 0.3 m sweep along y, 3 s period.
    Sine,
    /// Held out from tuning: 0.15 m radius in the horizontal xy plane, 2.5 s per revolution
    /// (0.38 m/s), two revolutions.
    #[cfg_attr(feature = "cli", value(name = "circle-b"))]
    #[serde(rename = "circle-b")]
    CircleB,
    /// Held out from tuning: 0.10 m excursion along y over a 0.25 m sweep along z, 2 s period.
    #[cfg_attr(feature = "cli", value(name = "sine-b"))]
    #[serde(rename = "sine-b")]
    SineB,
    /// The held-out circle (`circle-b`) with a fast stop: one revolution, 0.2 s ramps
    /// instead of 1 s; its residual error and ripple are the vibration left after a fast stop.
    #[cfg_attr(feature = "cli", value(name = "circle-stop"))]
    #[serde(rename = "circle-stop")]
    CircleStop,
    /// Stand still at the start pose.
    Hold,
}

/// Options of one simulation.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// Controller.
    pub controller: ControllerKind,
    /// Path.
    pub path: PathKind,
    /// Extra time after the path's residual window, s.
    pub tail_s: f64,
    /// Record a candump log of every frame.
    pub record_log: bool,
    /// Keep per-cycle series for plots.
    pub series: bool,
    /// Override the total simulated time, s.
    pub duration_s: Option<f64>,
    /// Gains to use instead of the configuration's `[control]`.
    pub gains: Option<crate::control::ControlConfig>,
    /// Faults the emulated drives inject (times on the bus clock, µs).
    pub faults: crate::emulator::fault::FaultPlan,
    /// Keep running after a fault (to watch what follows) instead of ending the run.
    pub continue_after_fault: bool,
    /// The emulator's plant integrator.
    pub solver: crate::emulator::Solver,
    /// Noise, friction model, payload and impulse of the emulated plant (`super::disturb`).
    pub plant: super::disturb::PlantSettings,
    /// The master logs its supervisor's first trip instead of faulting (`urcan tune`: its
    /// candidates are judged by the tuner's own bounds, so the gains it finds and the figures
    /// they give do not depend on the supervision).
    pub observe_supervision: bool,
    /// Where the master's telemetry and the link's frames go besides the run (`--record`).
    pub record: Option<SimRecording>,
}

/// The hooks a recording of a simulation sets: the master's telemetry slot and the link's
/// frames.
#[derive(Clone)]
pub struct SimRecording {
    /// Every snapshot the master publishes.
    pub telemetry: crate::bridge::master::TelemetryTap,
    /// Every frame the link carries.
    pub frames: super::lockstep::FrameTap,
}

impl std::fmt::Debug for SimRecording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SimRecording")
    }
}

impl SimOptions {
    /// Defaults for a controller and path.
    pub fn new(controller: ControllerKind, path: PathKind) -> Self {
        Self {
            controller,
            path,
            tail_s: 0.1,
            record_log: false,
            series: false,
            duration_s: None,
            gains: None,
            faults: Default::default(),
            continue_after_fault: false,
            solver: crate::emulator::Solver::Reference,
            plant: Default::default(),
            observe_supervision: false,
            record: None,
        }
    }
}

/// How the arm moved around a fault, from the plant's true link angles (what a laser tracker
/// would see): the largest tracking error before the fault, and after it the largest distance
/// from the reference in force at the fault and from where the arm was then.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FaultMotion {
    /// When the master latched the fault, s of bus time.
    pub fault_at_s: f64,
    /// The largest |q_ref − q| of any joint while running, before the fault, rad.
    pub max_error_before_rad: f64,
    /// The largest |q_ref(fault) − q| of any joint from the fault to the end of the run, rad.
    pub max_error_after_rad: f64,
    /// The largest |q − q(fault)| of any joint from the fault to the end of the run, rad: how
    /// far the arm went once the fault had been called.
    pub excursion_after_rad: f64,
    /// The joint (1-based) of that excursion.
    pub excursion_joint: usize,
}

/// One cycle of the series.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SeriesPoint {
    /// Time since the path started, s.
    pub t: f64,
    /// Reference link angles.
    pub q_ref: [f64; 6],
    /// True link angles.
    pub q: [f64; 6],
    /// Tool (TCP) position of the reference angles in the base frame, m (`Arm::fk`).
    pub p_ref: [f64; 3],
    /// Tool position of the true link angles, m.
    pub p: [f64; 3],
}

/// What a simulation measured.
#[derive(Debug, Clone, Serialize)]
pub struct SimReport {
    /// Controller name.
    pub controller: String,
    /// Path.
    pub trajectory: PathKind,
    /// Tracking metrics (true link angles).
    #[serde(flatten)]
    pub metrics: TrackingResult,
    /// SYNC cycles run.
    pub cycles: u64,
    /// Frames on the bus.
    pub frames: u64,
    /// TPDOs missing at their deadline.
    pub tpdo_missing: u64,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Wall-clock time, s.
    pub wall_time_s: f64,
    /// Median wall-clock cost of one SYNC cycle (master + emulator + physics), µs.
    pub cycle_wall_us: f64,
    /// Fault, if the run ended in one.
    pub fault: Option<String>,
    /// The same fault, typed.
    pub fault_detail: Option<crate::bridge::master::Fault>,
    /// How the arm moved before and after the fault, if one.
    pub fault_motion: Option<FaultMotion>,
    /// Planning/estimation errors.
    pub errors: Vec<String>,
    /// True if the run never reached the path (boot or enable failed).
    pub incomplete: bool,
    /// Cycles in which the controller clamped a joint to its torque limit.
    pub saturated_cycles: u64,
    /// Drive ticks, summed over the drives, in which a drive clamped the torque of its own
    /// loop (torque loop, CSP/CSV loop) or its current
    /// ([`crate::emulator::drive_loop::DriveLoop::saturated_ticks`]).
    pub drive_saturated_ticks: u64,
    /// Drive ticks spent following a target, of the drive that spent most.
    pub drive_ticks: u64,
    /// Cycles in which a joint's torque sensor read the end of its range (the joint's torque
    /// beyond what it measures: an arm oscillating harder than the sensor's range).
    pub torque_sensor_saturated_cycles: u64,
    /// The response to `plant.impulse`, if any.
    pub impulse: Option<super::disturb::ImpulseReport>,
    /// RMS link tracking error per joint over the same samples, rad.
    pub rms_per_joint_rad: [f64; 6],
    /// Phase the master ended in.
    pub phase: Phase,
    /// The master's log (boot steps, faults, recoveries).
    pub events: Vec<String>,
    /// Per-cycle series (only with `series`).
    #[serde(skip)]
    pub series: Vec<SeriesPoint>,
    /// candump -L lines (only with `record_log`).
    #[serde(skip)]
    pub log: Vec<String>,
}

/// Builds the path of a kind from the comfortable pose.
pub fn build_path(cfg: &Config, kind: PathKind) -> Result<Trajectory, String> {
    let arm = Arm::from_config(cfg);
    let params = JointParams::from_config(cfg);
    match kind {
        PathKind::Circle => {
            Trajectory::circle(&arm, &params, &COMFORTABLE_POSE, &CircleParams::default())
        }
        PathKind::Sine => {
            Trajectory::sine(&arm, &params, &COMFORTABLE_POSE, &SineParams::default())
        }
        PathKind::CircleB => Trajectory::circle(
            &arm,
            &params,
            &COMFORTABLE_POSE,
            &CircleParams {
                radius: 0.15,
                plane: crate::control::trajectory::PathPlane::Xy,
                period_s: 2.5,
                ..CircleParams::default()
            },
        ),
        PathKind::CircleStop => Trajectory::circle(
            &arm,
            &params,
            &COMFORTABLE_POSE,
            &CircleParams {
                radius: 0.15,
                plane: crate::control::trajectory::PathPlane::Xy,
                period_s: 2.5,
                revolutions: 1,
                ramp_s: 0.2,
                ..CircleParams::default()
            },
        ),
        PathKind::SineB => Trajectory::sine(
            &arm,
            &params,
            &COMFORTABLE_POSE,
            &SineParams {
                amplitude: 0.10,
                sweep: 0.25,
                sweep_axis: crate::control::trajectory::Axis::Z,
                excursion_axis: crate::control::trajectory::Axis::Y,
                period_s: 2.0,
                ..SineParams::default()
            },
        ),
        PathKind::Hold => Ok(Trajectory::Hold(COMFORTABLE_POSE)),
    }
    .map_err(|e| format!("{kind:?} path: {e}"))
}

/// Runs one closed-loop simulation on the virtual clock (in-process bus, lock-step).
pub fn simulate(cfg: &Config, opts: &SimOptions) -> Result<SimReport, String> {
    let mut ls = Lockstep::new(2, opts.record_log);
    simulate_on(cfg, opts, &mut ls)
}

/// Runs the closed loop over `link`: the virtual clock ([`Lockstep`]) or a real interface on
/// the wall clock (`super::wall::WallLink`). The metrics come from the emulator's true plant
/// as its drives sampled it at each SYNC, whatever the clock.
///
/// The run is what `urcan run` does, unattended: the bus budget is checked the same way, the
/// master boots, configures, enables and runs the path; a fault is stopped by the master's own
/// unattended policy; the end is a [`Command::Stop`] and the stop sequence to Stopped.
pub fn simulate_on(
    cfg: &Config,
    opts: &SimOptions,
    ls: &mut dyn Link,
) -> Result<SimReport, String> {
    simulate_on_with(cfg, opts, ls, &mut |_| {})
}

/// How far a simulation is, in seconds of bus (controller) time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimProgress {
    /// Bus time reached, s.
    pub done_s: f64,
    /// Bus time at which the run will end, s: `--duration` if given, otherwise the end of the
    /// path's residual window once the path is planned (an upper bound before that).
    pub total_s: f64,
}

/// [`simulate_on`], calling `progress` once per SYNC cycle (the simulation prints nothing
/// itself; `urcan sim` renders this as a bar or as log lines).
pub fn simulate_on_with(
    cfg: &Config,
    opts: &SimOptions,
    ls: &mut dyn Link,
    progress: &mut dyn FnMut(SimProgress),
) -> Result<SimReport, String> {
    let path = build_path(cfg, opts.path)?;
    let start_q = path.sample(0.0).q;
    let path_len = path.duration();
    let gains = opts.gains.clone().unwrap_or_else(|| cfg.control.clone());
    let motion = Motion::with_gains(
        cfg,
        &gains,
        opts.controller,
        Program::Path {
            path,
            settle_s: 0.1,
        },
    );
    let mut master = Master::with_options(
        cfg,
        Box::new(motion),
        MasterOptions {
            unattended: true,
            observe_supervision: opts.observe_supervision,
            ..MasterOptions::from_config(cfg)
        },
    );
    if let Some(r) = master.refusal() {
        return Err(r.to_string());
    }
    if let Some(rec) = &opts.record {
        master.telemetry_slot().set_tap(rec.telemetry.clone())?;
        ls.tap_frames(rec.frames.clone())?;
    }
    match master.budget().verdict() {
        Verdict::Refuse(m) => return Err(m),
        Verdict::Warn(m) => tracing::warn!("{m}"),
        Verdict::Ok => {}
    }
    let mut emu = Emulator::new(
        cfg,
        EmulatorOptions {
            faults: opts.faults.clone(),
            solver: opts.solver,
            noise: opts.plant.noise,
            ..EmulatorOptions::default()
        },
    );
    let mut disturb = super::disturb::Disturbances::new(cfg, &opts.plant, &mut emu);
    let mut events = Vec::new();
    let mut per_joint = ([0.0f64; 6], 0usize);
    emu.plant_mut().settle_at(&start_q);
    let period_us = cfg.bus.sync_period_us as u64;
    let boot = emu.power_on(ls.now());
    ls.inject(1, &boot)?;
    // The drives power on first; the master starts 1 ms later, as a master process would.
    {
        let mut peers: [&mut dyn Peer; 2] = [&mut master, &mut emu];
        ls.settle(&mut peers)?;
    }
    let mut started = false;
    let arm = Arm::from_config(cfg);
    let mut metrics: Option<Metrics> = None;
    let mut series = Vec::new();
    let mut seen = 0u64;
    let mut cycle_walls = Vec::new();
    let wall = Instant::now();
    let mut last_wall = Instant::now();
    // Boot takes ~0.1–0.3 s of bus time; the budget covers boot + settle + path + residual.
    let limit = Monotonic::from_micros(
        opts.duration_s
            .map_or(((2.0 + path_len + 0.5 + opts.tail_s) * 1e6) as u64, |d| {
                (d * 1e6) as u64
            }),
    );
    // The stop sequence (hold, quick stop, disable, release) gets this long past the end.
    let mo = master.options();
    let stop_budget_us = mo.stop_hold_us
        + mo.quick_stop_us
        + mo.fault_quick_stop_us
        + mo.release_timeout_us
        + 1_000_000;
    let mut stop_at: Option<Monotonic> = None;
    let mut saw_fault = false;
    // Around a fault: the largest error while running, and (reference, pose, time) at the
    // fault with the largest error and excursion after it.
    let mut max_before = 0.0f64;
    let mut at_fault: Option<([f64; 6], [f64; 6], f64)> = None;
    let mut after = (0.0f64, 0.0f64, 0usize);
    loop {
        let mut peers: [&mut dyn Peer; 2] = [&mut master, &mut emu];
        if !started {
            // Run the bus alone until t = 1 ms, then start the master.
            let t_start = ls.now() + 1000;
            while ls.step(&mut peers, t_start)? {}
            let f = master.start(ls.now());
            ls.inject(0, &f)?;
            started = true;
            continue;
        }
        let until = stop_at.map_or(limit, |s| s + stop_budget_us);
        if !ls.step(&mut peers, until)? {
            if stop_at.is_none() {
                // The time budget is over: stop the arm as an operator would.
                stop_at = Some(ls.now());
                let now = ls.now();
                if let Ok(f) = master.command(Command::Stop, now) {
                    ls.inject(0, &f)?;
                }
                continue;
            }
            break;
        }
        let now = ls.now();
        let tel = master.telemetry().clone();
        saw_fault |= tel.fault.is_some();
        if tel.seq != seen {
            if let Some(truth) = emu.sync_truth() {
                let q = truth.state.q;
                let r = tel.motion.reference.q;
                match (&at_fault, tel.fault.is_some()) {
                    (None, false) if tel.phase == Phase::Running => {
                        for j in 0..6 {
                            max_before = max_before.max((r[j] - q[j]).abs());
                        }
                    }
                    (None, true) => at_fault = Some((r, q, tel.at_us.as_secs_f64())),
                    (Some((r0, q0, _)), _) => {
                        for j in 0..6 {
                            after.0 = after.0.max((r0[j] - q[j]).abs());
                            let d = (q[j] - q0[j]).abs();
                            if d > after.1 {
                                after.1 = d;
                                after.2 = j + 1;
                            }
                        }
                    }
                    _ => {}
                }
            }
            seen = tel.seq;
            cycle_walls.push(last_wall.elapsed().as_secs_f64() * 1e6);
            last_wall = Instant::now();
            let sample = &tel.motion;
            if let (Some((t0, t1)), false) = (sample.path_window, saw_fault) {
                let m = metrics.get_or_insert_with(|| Metrics::new(&arm, t1 - t0));
                // The sample's reference is for SYNC time t; the truth is the plant as the
                // drives sampled it at that SYNC, before it advanced past it.
                if let Some(jm) = emu.sync_truth().map(|t| JointMeasurements {
                    q: t.state.q,
                    qd: t.state.qd,
                    theta: t.state.theta,
                    tau: t.tau,
                    current: t.state.isq,
                    ..Default::default()
                }) {
                    let jm = &jm;
                    let tp = sample.t - t0;
                    disturb.cycle(tp, &jm.q, &sample.reference.q, &mut emu);
                    if tp > period_us as f64 * 1e-6 && tp <= t1 - t0 + 0.5 {
                        m.record(tp, &sample.reference, jm);
                        for j in 0..6 {
                            per_joint.0[j] += (sample.reference.q[j] - jm.q[j]).powi(2);
                        }
                        per_joint.1 += 1;
                        if opts.series {
                            series.push(SeriesPoint {
                                t: tp,
                                q_ref: sample.reference.q,
                                q: jm.q,
                                p_ref: arm.fk(&sample.reference.q).position(),
                                p: arm.fk(&jm.q).position(),
                            });
                        }
                    }
                }
                if sample.t > t1 + 0.5 + opts.tail_s
                    && stop_at.is_none()
                    && opts.duration_s.is_none()
                {
                    stop_at = Some(now);
                    if let Ok(f) = master.command(Command::Stop, now) {
                        ls.inject(0, &f)?;
                    }
                }
            }
            progress(match (opts.duration_s, sample.path_window) {
                (None, Some((_, t1))) => SimProgress {
                    done_s: sample.t,
                    total_s: t1 + 0.5 + opts.tail_s,
                },
                _ => SimProgress {
                    done_s: now.as_secs_f64(),
                    total_s: limit.as_secs_f64(),
                },
            });
        }
        for e in master.drain_events() {
            events.push(format!(
                "{:>9.4} s {}{}",
                e.at.as_secs_f64(),
                if e.is_error() { "ERROR " } else { "" },
                e
            ));
        }
        if master.phase() == Phase::Stopped && (saw_fault || stop_at.is_some()) {
            break;
        }
        if saw_fault && !opts.continue_after_fault && stop_at.is_none() {
            // The master's unattended policy stops the arm; the run ends when it has.
            stop_at = Some(now);
        }
    }
    for e in master.drain_events() {
        events.push(format!(
            "{:>9.4} s {}{}",
            e.at.as_secs_f64(),
            if e.is_error() { "ERROR " } else { "" },
            e
        ));
    }
    let tel = master.telemetry().clone();
    let st = master.stats();
    cycle_walls.sort_by(|a, b| a.total_cmp(b));
    let result = metrics.as_ref().map(|m| m.result());
    let incomplete = result.is_none() || metrics.as_ref().is_some_and(|m| m.samples() == 0);
    let errors = events
        .iter()
        .filter(|e| e.contains("motion: "))
        .cloned()
        .collect();
    Ok(SimReport {
        controller: opts.controller.name().to_string(),
        trajectory: opts.path,
        metrics: result.unwrap_or(TrackingResult {
            rms_tracking_error_rad: f64::NAN,
            max_tracking_error_rad: f64::NAN,
            rms_cartesian_error_m: f64::NAN,
            residual_error_rad: f64::NAN,
            residual_torque_ripple_nm: f64::NAN,
            peak_current_a: f64::NAN,
        }),
        cycles: st.cycles,
        frames: ls.frames(),
        tpdo_missing: st.tpdo_missing,
        sim_time_s: ls.now().as_secs_f64(),
        wall_time_s: wall.elapsed().as_secs_f64(),
        cycle_wall_us: cycle_walls
            .get(cycle_walls.len() / 2)
            .copied()
            .unwrap_or(0.0),
        fault: master.fault().map(|f| f.to_string()),
        fault_detail: master.fault().cloned(),
        fault_motion: at_fault.map(|(_, _, t)| FaultMotion {
            fault_at_s: t,
            max_error_before_rad: max_before,
            max_error_after_rad: after.0,
            excursion_after_rad: after.1,
            excursion_joint: after.2,
        }),
        errors,
        incomplete,
        saturated_cycles: tel.motion.saturated_cycles,
        torque_sensor_saturated_cycles: st.torque_sensor_saturated,
        drive_saturated_ticks: emu
            .nodes()
            .iter()
            .map(|n| n.control().saturated_ticks())
            .sum(),
        impulse: disturb.report(),
        drive_ticks: emu
            .nodes()
            .iter()
            .map(|n| n.control().active_ticks())
            .max()
            .unwrap_or(0),
        rms_per_joint_rad: std::array::from_fn(|j| {
            (per_joint.0[j] / per_joint.1.max(1) as f64).sqrt()
        }),
        phase: if saw_fault {
            Phase::Fault
        } else {
            master.phase()
        },
        events,
        series,
        log: ls.take_log(),
    })
}
