//! The control socket's command-line clients: `urcan status`, `enable`, `disable`, `stop`,
//! `reset`, `jog`, `move`. Each connects, asks, and reports what the bridge said — a refusal
//! is an error (exit 1) with the bridge's own message.

use super::CommandError;
use crate::api::client::{find_socket, Client};
use serde_json::{json, Value};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn connect(socket: Option<&Path>) -> Result<Client, CommandError> {
    let path: PathBuf = match socket {
        Some(p) => p.to_path_buf(),
        None => find_socket().map_err(CommandError)?,
    };
    Client::connect(&path).map_err(CommandError::msg)
}

fn arr(v: &Value) -> Vec<f64> {
    v.as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default()
}

fn tcp(status: &Value) -> ([f64; 3], [f64; 3]) {
    let p = arr(&status["tcp"]["position"]);
    let r = arr(&status["tcp"]["rotvec"]);
    let g = |v: &Vec<f64>, i: usize| v.get(i).copied().unwrap_or(f64::NAN);
    (
        [g(&p, 0), g(&p, 1), g(&p, 2)],
        [g(&r, 0), g(&r, 1), g(&r, 2)],
    )
}

fn fmt_pose(status: &Value) -> String {
    let (p, r) = tcp(status);
    format!(
        "TCP [{:.2}, {:.2}, {:.2}] mm, rotvec [{:.4}, {:.4}, {:.4}] rad",
        p[0] * 1e3,
        p[1] * 1e3,
        p[2] * 1e3,
        r[0],
        r[1],
        r[2]
    )
}

/// `urcan status [--json]`.
pub fn status(
    socket: Option<&Path>,
    as_json: bool,
    out: &mut dyn Write,
) -> Result<(), CommandError> {
    let mut c = connect(socket)?;
    let s = c.status().map_err(CommandError::msg)?;
    print_status(&s, as_json, out)
}

/// `urcan status --zenoh ARM`: the same status, read from the bridge's `urcan/<arm>/status`
/// over Zenoh (the first sample within `timeout`).
pub fn status_zenoh(
    opts: &crate::net::NetOptions,
    timeout: std::time::Duration,
    as_json: bool,
    out: &mut dyn Write,
) -> Result<(), CommandError> {
    #[cfg(feature = "zenoh")]
    {
        let s = crate::net::session::read_status(opts, timeout).map_err(CommandError)?;
        print_status(&s, as_json, out)
    }
    #[cfg(not(feature = "zenoh"))]
    {
        let _ = (opts, timeout, as_json, out);
        Err(CommandError(crate::commands::run::NO_ZENOH.into()))
    }
}

/// The status as a person reads it, or the JSON.
fn print_status(
    s: &serde_json::Value,
    as_json: bool,
    out: &mut dyn Write,
) -> Result<(), CommandError> {
    if as_json {
        writeln!(out, "{s}")?;
        return Ok(());
    }
    writeln!(
        out,
        "phase {}; source {}{}",
        s["phase"].as_str().unwrap_or("?"),
        s["motion"]["source"].as_str().unwrap_or("?"),
        if s["motion"]["busy"] == true {
            " (moving)"
        } else {
            ""
        }
    )?;
    writeln!(out, "{}", fmt_pose(s))?;
    if let Some(f) = s["fault_text"].as_str() {
        writeln!(out, "FAULT: {f}")?;
    }
    writeln!(
        out,
        "joint        q (rad)   qd (rad/s)   tau (N*m)   isq (A)   state"
    )?;
    if let Some(js) = s["joints"].as_array() {
        for (i, j) in js.iter().enumerate() {
            writeln!(
                out,
                "{:>5} {:>14.5} {:>12.4} {:>11.3} {:>9.3}   {}",
                i + 1,
                j["q"].as_f64().unwrap_or(f64::NAN),
                j["qd"].as_f64().unwrap_or(f64::NAN),
                j["tau"].as_f64().unwrap_or(f64::NAN),
                j["isq"].as_f64().unwrap_or(f64::NAN),
                j["state"].as_str().unwrap_or("-")
            )?;
        }
    }
    if let Some(w) = s["motion"]["jog"]["warnings"].as_array() {
        for w in w {
            writeln!(out, "jog warning: {w}")?;
        }
    }
    Ok(())
}

/// `urcan enable | disable | stop | reset`.
pub fn simple(socket: Option<&Path>, cmd: &str, out: &mut dyn Write) -> Result<(), CommandError> {
    let mut c = connect(socket)?;
    c.request(cmd, json!({})).map_err(CommandError::msg)?;
    writeln!(out, "{cmd}: accepted")?;
    Ok(())
}

/// What to jog.
#[derive(Debug, Clone)]
pub enum JogSpec {
    /// A twist (m/s, rad/s) in a frame ("base" or "tool").
    Twist {
        /// m/s.
        linear: [f64; 3],
        /// rad/s.
        angular: [f64; 3],
        /// "base" | "tool".
        frame: String,
    },
    /// One joint (1..=6) at a speed, rad/s.
    Joint {
        /// Joint number.
        joint: usize,
        /// rad/s.
        speed: f64,
    },
}

/// Waits until the motion layer is at rest (not busy), up to `timeout`; returns the status.
fn wait_rest(c: &mut Client, timeout: Duration) -> Result<Value, CommandError> {
    let t0 = Instant::now();
    loop {
        let s = c.status().map_err(CommandError::msg)?;
        if s["motion"]["busy"] != true || t0.elapsed() > timeout {
            return Ok(s);
        }
        if s["phase"] == "fault" {
            return Err(CommandError(format!(
                "the bridge faulted: {}",
                s["fault_text"].as_str().unwrap_or("?")
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `urcan jog …`: streams the jog request every `period` for `duration` (each request renews
/// the engine's deadman), then stops and waits for standstill; prints progress on stderr and
/// the travel at the end.
pub fn jog(
    socket: Option<&Path>,
    spec: &JogSpec,
    duration: f64,
    out: &mut dyn Write,
) -> Result<(), CommandError> {
    let mut c = connect(socket)?;
    let before = c.status().map_err(CommandError::msg)?;
    let (cmd, fields) = match spec {
        JogSpec::Twist {
            linear,
            angular,
            frame,
        } => (
            "jog",
            json!({"linear": linear, "angular": angular, "frame": frame}),
        ),
        JogSpec::Joint { joint, speed } => ("jog_joint", json!({"joint": joint, "speed": speed})),
    };
    let period = Duration::from_millis(4);
    let t0 = Instant::now();
    let mut last_print = Instant::now();
    let mut first = true;
    while t0.elapsed().as_secs_f64() < duration {
        // The first request is answered before streaming on, so a refusal stops at once.
        let id = c.send(cmd, fields.clone()).map_err(CommandError::msg)?;
        if first {
            c.reply(id).map_err(CommandError::msg)?;
            first = false;
        } else {
            c.reply(id).map_err(CommandError::msg)?;
        }
        if last_print.elapsed() > Duration::from_millis(250) {
            last_print = Instant::now();
            if let Ok(s) = c.status() {
                eprintln!("  {:.2} s  {}", t0.elapsed().as_secs_f64(), fmt_pose(&s));
            }
        }
        std::thread::sleep(period);
    }
    c.request("jog_stop", json!({}))
        .map_err(CommandError::msg)?;
    let after = wait_rest(&mut c, Duration::from_secs(5))?;
    let (p0, r0) = tcp(&before);
    let (p1, r1) = tcp(&after);
    let d: Vec<f64> = (0..3).map(|i| (p1[i] - p0[i]) * 1e3).collect();
    let rot0 = crate::model::pose::rotvec_to_matrix(&nalgebra::Vector3::from(r0));
    let rot1 = crate::model::pose::rotvec_to_matrix(&nalgebra::Vector3::from(r1));
    let dr = crate::model::pose::rotation_angle(&(rot0.transpose() * rot1));
    writeln!(out, "before: {}", fmt_pose(&before))?;
    writeln!(out, "after:  {}", fmt_pose(&after))?;
    writeln!(
        out,
        "travel [{:.2}, {:.2}, {:.2}] mm ({:.2} mm), orientation change {:.3} mrad",
        d[0],
        d[1],
        d[2],
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(),
        dr * 1e3
    )?;
    Ok(())
}

/// What to move to.
#[derive(Debug, Clone)]
pub enum MoveSpec {
    /// Joint target, rad; duration (s) or speed fraction.
    Joints {
        /// Target.
        target: [f64; 6],
        /// s.
        duration: Option<f64>,
        /// Fraction of the joint limits.
        speed: Option<f64>,
    },
    /// TCP pose [x, y, z, rx, ry, rz] (m, rad), speed m/s.
    Pose {
        /// Pose.
        pose: [f64; 6],
        /// m/s.
        speed: Option<f64>,
    },
}

/// `urcan move …`: sends the move, waits until it is done, prints the final pose.
pub fn move_to(
    socket: Option<&Path>,
    spec: &MoveSpec,
    out: &mut dyn Write,
) -> Result<(), CommandError> {
    let mut c = connect(socket)?;
    match spec {
        MoveSpec::Joints {
            target,
            duration,
            speed,
        } => c.request(
            "move_joints",
            json!({"target": target, "duration": duration, "speed": speed}),
        ),
        MoveSpec::Pose { pose, speed } => c.request(
            "move_pose",
            json!({"position": &pose[..3], "rotvec": &pose[3..], "speed": speed}),
        ),
    }
    .map_err(CommandError::msg)?;
    // Let the cycle pick the move up before asking whether it is done.
    std::thread::sleep(Duration::from_millis(50));
    let s = wait_rest(&mut c, Duration::from_secs(3600))?;
    writeln!(out, "done: {}", fmt_pose(&s))?;
    Ok(())
}
