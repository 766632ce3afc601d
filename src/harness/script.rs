//! `urcan sim --script`: timed control-socket requests replayed against the simulated arm on
//! the virtual clock — the same parser as the socket ([`crate::api::protocol::parse`]), the
//! same mapping to master commands, the same master, motion layer and emulator as
//! `urcan run`; deterministic, whatever the machine's speed.
//!
//! A script is one JSON object per line (`#` starts a comment line):
//! ```text
//! {"at": 0.5, "cmd": "jog", "linear": [0.05, 0, 0], "frame": "base", "for": 1.0}
//! {"at": 2.0, "cmd": "status", "label": "after +X"}
//! {"at": 2.5, "cmd": "move_joints", "target": [0, -1.9, 1.9, -1.57, -1.57, 0], "duration": 2}
//! ```
//! `at` is seconds after the drives are enabled. A `jog` or `jog_joint` with `for` is renewed
//! every cycle for that long and then ended with `jog_stop`, as `urcan jog --for` streams it;
//! without `for` it is sent once (and the jog engine's deadman ends it). `status` records a
//! snapshot: the true TCP pose (the plant) and the bridge's estimate.

use super::lockstep::{Lockstep, Peer};
use crate::api::protocol::{parse, Request};
use crate::bridge::master::{Master, MasterOptions, Phase};
use crate::bridge::motion::Motion;
use crate::canopen::Monotonic;
use crate::config::Config;
use crate::control::{ControllerKind, Program};
use crate::emulator::{Emulator, EmulatorOptions, Solver};
use crate::model::{pose::rotation_angle, Arm, Joints, Pose};
use serde::Serialize;

/// One line of a script.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Seconds after enable.
    pub at: f64,
    /// Stream it for this long (jogs), s.
    pub hold_for: Option<f64>,
    /// A label for `status` snapshots.
    pub label: Option<String>,
    /// The request.
    pub request: Request,
    /// Line number in the script (1-based), for messages.
    pub line: usize,
}

/// Parses a script; errors name the line.
pub fn parse_script(text: &str) -> Result<Vec<Step>, String> {
    let mut steps: Vec<Step> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let t = raw.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let mut v: serde_json::Value =
            serde_json::from_str(t).map_err(|e| format!("script line {line}: not JSON: {e}"))?;
        let obj = v
            .as_object_mut()
            .ok_or_else(|| format!("script line {line}: expected a JSON object"))?;
        let num = |o: &mut serde_json::Map<String, serde_json::Value>,
                   k: &str|
         -> Result<Option<f64>, String> {
            match o.remove(k) {
                None => Ok(None),
                Some(x) => match x.as_f64() {
                    // An hour of simulated time, as `urcan sim --duration`: a later step
                    // would keep the simulation running for hours before it got there.
                    Some(f) if (0.0..=3600.0).contains(&f) => Ok(Some(f)),
                    _ => Err(format!("script line {line}: field '{k}' must be a number of seconds in 0..=3600, got {x}")),
                },
            }
        };
        let at = num(obj, "at")?
            .ok_or_else(|| format!("script line {line}: field 'at' (s) is missing"))?;
        let hold_for = num(obj, "for")?;
        let label = match obj.remove("label") {
            None => None,
            Some(serde_json::Value::String(s)) => Some(s),
            Some(x) => {
                return Err(format!(
                    "script line {line}: field 'label' must be a string, got {x}"
                ))
            }
        };
        let env = parse(&v.to_string()).map_err(|e| format!("script line {line}: {e}"))?;
        if hold_for.is_some()
            && !matches!(env.request, Request::Jog { .. } | Request::JogJoint { .. })
        {
            return Err(format!(
                "script line {line}: 'for' applies to jog and jog_joint only"
            ));
        }
        if let Some(prev) = steps.last() {
            if at < prev.at {
                return Err(format!(
                    "script line {line}: at = {at} s is before the previous step ({} s); steps must be in time order",
                    prev.at
                ));
            }
        }
        steps.push(Step {
            at,
            hold_for,
            label,
            request: env.request,
            line,
        });
    }
    Ok(steps)
}

/// A TCP pose, as UR writes it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseReport {
    /// m.
    pub position: [f64; 3],
    /// rad.
    pub rotvec: [f64; 3],
}

impl PoseReport {
    fn of(p: &Pose) -> Self {
        Self {
            position: p.position(),
            rotvec: p.rotvec(),
        }
    }
}

/// A `status` step's snapshot.
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    /// Seconds after enable.
    pub t: f64,
    /// The step's label.
    pub label: Option<String>,
    /// True TCP (the plant's link angles).
    pub tcp_true: PoseReport,
    /// The bridge's estimate.
    pub tcp: PoseReport,
    /// True link angles, rad.
    pub q_true: Joints,
    /// The bridge's phase.
    pub phase: Phase,
    /// The jog engine's report (warnings, singularity measures, speed scale) as `urcan status`
    /// shows it, when jogging is the motion source.
    pub jog: Option<serde_json::Value>,
}

/// What happened to a step.
#[derive(Debug, Clone, Serialize)]
pub struct Outcome {
    /// Script line.
    pub line: usize,
    /// Seconds after enable.
    pub t: f64,
    /// The command.
    pub cmd: &'static str,
    /// Accepted?
    pub ok: bool,
    /// The refusal.
    pub error: Option<String>,
}

/// One cycle of the run (true plant and commanded reference).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Sample {
    /// Seconds after enable.
    pub t: f64,
    /// True link angles.
    pub q_true: Joints,
    /// True link velocities.
    pub qd_true: Joints,
    /// Commanded link angles.
    pub q_ref: Joints,
    /// True TCP speed, m/s.
    pub tcp_speed_true: f64,
    /// Commanded TCP speed (from successive references), m/s.
    pub tcp_speed_ref: f64,
}

/// What a script run measured.
#[derive(Debug, Clone, Serialize)]
pub struct ScriptReport {
    /// Each step's outcome.
    pub outcomes: Vec<Outcome>,
    /// `status` snapshots.
    pub snapshots: Vec<Snapshot>,
    /// True TCP at the start (enable) and at the end.
    pub start: PoseReport,
    /// At the end.
    pub end: PoseReport,
    /// Peak true TCP speed, m/s.
    pub peak_tcp_speed_true: f64,
    /// Peak commanded TCP speed, m/s.
    pub peak_tcp_speed_ref: f64,
    /// Peak |q̇| per joint (true), rad/s.
    pub peak_joint_speed: Joints,
    /// The master's fault, if any.
    pub fault: Option<String>,
    /// Events (the master's log).
    pub events: Vec<String>,
    /// Per-cycle series.
    #[serde(skip)]
    pub series: Vec<Sample>,
}

/// Options of a script run.
#[derive(Debug, Clone)]
pub struct ScriptOptions {
    /// Controller.
    pub controller: ControllerKind,
    /// Plant solver.
    pub solver: Solver,
    /// Start pose.
    pub start: Joints,
    /// Extra simulated time after the last step, s.
    pub tail_s: f64,
}

impl Default for ScriptOptions {
    fn default() -> Self {
        Self {
            controller: ControllerKind::Sp,
            solver: Solver::Reference,
            start: crate::control::trajectory::COMFORTABLE_POSE,
            tail_s: 1.0,
        }
    }
}

/// Runs `steps` against the simulated arm.
pub fn run_script(
    cfg: &Config,
    steps: &[Step],
    opts: &ScriptOptions,
) -> Result<ScriptReport, String> {
    let motion = Motion::new(cfg, opts.controller, Program::Hold);
    let mut master = Master::with_options(
        cfg,
        Box::new(motion),
        MasterOptions {
            unattended: true,
            ..MasterOptions::from_config(cfg)
        },
    );
    let mut emu = Emulator::new(
        cfg,
        EmulatorOptions {
            solver: opts.solver,
            start_pose: Some(opts.start),
            ..EmulatorOptions::default()
        },
    );
    let arm = Arm::from_config(cfg);
    let mut ls = Lockstep::new(2, false);
    let boot = emu.power_on(Monotonic::ZERO);
    ls.inject(1, &boot);
    let f = master.start(Monotonic::from_micros(1000));
    ls.inject(0, &f);
    let period = cfg.bus.sync_period_us as u64;
    // Boot and enable.
    let mut t = Monotonic::ZERO;
    while master.phase() != Phase::Running {
        t += period;
        if t > Monotonic::from_micros(10_000_000) || master.fault().is_some() {
            return Err(format!(
                "the bridge did not reach Running: {}",
                master
                    .fault()
                    .map_or("boot timeout".into(), |f| f.to_string())
            ));
        }
        let mut peers: [&mut dyn Peer; 2] = [&mut master, &mut emu];
        while ls.step(&mut peers, t) {}
    }
    let t_run = ls.now();
    let secs = |now: Monotonic| now.saturating_since(t_run) as f64 * 1e-6;
    let end_s = steps
        .iter()
        .map(|s| s.at + s.hold_for.unwrap_or(0.0))
        .fold(0.0, f64::max)
        + opts.tail_s;
    let truth_pose = |emu: &Emulator| emu.sync_truth().map(|t| arm.fk(&t.state.q));
    let start = truth_pose(&emu).ok_or("no plant sample")?;
    let mut outcomes = Vec::new();
    let mut snapshots = Vec::new();
    let mut series = Vec::new();
    let mut events = Vec::new();
    let mut next = 0usize;
    // Jogs being streamed: (until, request, line).
    let mut streaming: Option<(f64, Request, usize)> = None;
    let mut last_ref: Option<Pose> = None;
    let mut peak = (0.0f64, 0.0f64, [0.0f64; 6]);
    let mut seen = 0u64;
    loop {
        let now = ls.now();
        let t = secs(now);
        if t > end_s {
            break;
        }
        // Steps due.
        while next < steps.len() && steps[next].at <= t {
            let s = &steps[next];
            next += 1;
            if let Request::Status = s.request {
                let tr = emu.sync_truth().ok_or("no plant sample")?;
                let tel = master.telemetry().clone().with_tcp(&arm);
                snapshots.push(Snapshot {
                    t,
                    label: s.label.clone(),
                    tcp_true: PoseReport::of(&arm.fk(&tr.state.q)),
                    tcp: PoseReport {
                        position: tel.motion.tcp.position,
                        rotvec: tel.motion.tcp.rotvec,
                    },
                    q_true: tr.state.q,
                    phase: tel.phase,
                    jog: tel
                        .motion
                        .jog
                        .as_ref()
                        .and_then(|j| serde_json::to_value(j).ok()),
                });
                outcomes.push(Outcome {
                    line: s.line,
                    t,
                    cmd: "status",
                    ok: true,
                    error: None,
                });
                continue;
            }
            let r = apply(&mut master, &mut ls, &s.request, now);
            outcomes.push(Outcome {
                line: s.line,
                t,
                cmd: s.request.name(),
                ok: r.is_ok(),
                error: r.err(),
            });
            if let (Some(d), true) = (s.hold_for, outcomes.last().is_some_and(|o| o.ok)) {
                streaming = Some((t + d, s.request.clone(), s.line));
            }
        }
        // Renew a streamed jog once per cycle; end it when its time is over.
        let renew = match &streaming {
            Some((until, req, _)) if t < *until => Some(req.clone()),
            Some((_, _, line)) => {
                let line = *line;
                streaming = None;
                let r = apply(&mut master, &mut ls, &Request::JogStop, now);
                if let Err(e) = r {
                    outcomes.push(Outcome {
                        line,
                        t,
                        cmd: "jog_stop",
                        ok: false,
                        error: Some(e),
                    });
                }
                None
            }
            None => None,
        };
        // One cycle.
        let until = now + period;
        {
            let mut peers: [&mut dyn Peer; 2] = [&mut master, &mut emu];
            while ls.step(&mut peers, until) {}
        }
        if let Some(req) = renew {
            let at = ls.now();
            let _ = apply(&mut master, &mut ls, &req, at);
        }
        for e in master.drain_events() {
            events.push(format!(
                "{:>9.4} s {}{e}",
                e.at.as_secs_f64(),
                if e.is_error() { "ERROR " } else { "" }
            ));
        }
        let tel = master.telemetry();
        if tel.seq != seen {
            seen = tel.seq;
            if let Some(tr) = emu.sync_truth() {
                let jac = arm.jacobian(&tr.state.q);
                let v = jac.fixed_view::<3, 6>(0, 0) * nalgebra::Vector6::from(tr.state.qd);
                let p_ref = arm.fk(&tel.motion.reference.q);
                let v_ref = last_ref.map_or(0.0, |l: Pose| {
                    (p_ref.translation - l.translation).norm() / (period as f64 * 1e-6)
                });
                last_ref = Some(p_ref);
                peak.0 = peak.0.max(v.norm());
                peak.1 = peak.1.max(v_ref);
                for j in 0..6 {
                    peak.2[j] = peak.2[j].max(tr.state.qd[j].abs());
                }
                series.push(Sample {
                    t: secs(tel.at_us),
                    q_true: tr.state.q,
                    qd_true: tr.state.qd,
                    q_ref: tel.motion.reference.q,
                    tcp_speed_true: v.norm(),
                    tcp_speed_ref: v_ref,
                });
            }
        }
        if master.phase() == Phase::Stopped {
            break;
        }
    }
    let end = truth_pose(&emu).ok_or("no plant sample")?;
    let _ = rotation_angle;
    Ok(ScriptReport {
        outcomes,
        snapshots,
        start: PoseReport::of(&start),
        end: PoseReport::of(&end),
        peak_tcp_speed_true: peak.0,
        peak_tcp_speed_ref: peak.1,
        peak_joint_speed: peak.2,
        fault: master.fault().map(|f| f.to_string()),
        events,
        series,
    })
}

/// Maps a request to a master command and applies it now; `Err` is the refusal.
fn apply(
    master: &mut Master,
    ls: &mut Lockstep,
    req: &Request,
    now: Monotonic,
) -> Result<(), String> {
    let Some(cmd) = crate::api::to_command(req) else {
        return Ok(());
    };
    let f = master.command(cmd, now).map_err(|e| e.to_string())?;
    ls.inject(0, &f);
    Ok(())
}

/// The angle between two orientations given as rotation vectors, rad.
pub fn orientation_change(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let ra = crate::model::pose::rotvec_to_matrix(&nalgebra::Vector3::from(*a));
    let rb = crate::model::pose::rotvec_to_matrix(&nalgebra::Vector3::from(*b));
    rotation_angle(&(ra.transpose() * rb))
}
