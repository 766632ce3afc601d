//! `urcan fk`, `urcan ik`, `urcan dyn`.

use super::{fmt_arr, CommandError};
use crate::config::Config;
use crate::model::ik::{self, classify, DlsOptions, IkSolution};
use crate::model::{Arm, Dynamics, Joints, Pose};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Read, Write};

/// JSON shape of a pose, as `urcan fk --json` prints it.
#[derive(Debug, Serialize)]
pub struct PoseJson {
    /// Position, m.
    pub position: [f64; 3],
    /// Rotation vector, rad.
    pub rotvec: [f64; 3],
    /// Homogeneous matrix by rows.
    pub matrix: [[f64; 4]; 4],
}

impl From<&Pose> for PoseJson {
    fn from(p: &Pose) -> Self {
        Self {
            position: p.position(),
            rotvec: p.rotvec(),
            matrix: p.matrix_rows(),
        }
    }
}

/// A pose read by `urcan ik --stdin`: position + rotvec, or a 4×4 matrix.
#[derive(Debug, Deserialize)]
struct PoseIn {
    position: Option<[f64; 3]>,
    rotvec: Option<[f64; 3]>,
    matrix: Option<[[f64; 4]; 4]>,
}

/// A number for an error message: plain when moderate, in exponent form when huge or tiny (a
/// `1e308` is not written out in 309 digits).
pub(crate) fn num(x: f64) -> String {
    let a = x.abs();
    if x.is_finite() && x != 0.0 && !(1e-4..1e6).contains(&a) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// The largest rotation-vector angle accepted, rad: beyond it an f64 angle has lost the
/// precision to name a rotation (at 1e6 rad one ulp is ~1e-10 rad).
const MAX_ROTVEC_RAD: f64 = 1e6;

/// The longest line `ik --stdin` reads, bytes.
const MAX_LINE_BYTES: u64 = 64 * 1024;

/// Euclidean norm without overflow for finite inputs (a [1e200, 1e200, 0] is 1.4e200, not inf).
fn norm3(v: &[f64; 3]) -> f64 {
    let m = v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    if m == 0.0 || !m.is_finite() {
        return m;
    }
    m * v.iter().map(|x| (x / m).powi(2)).sum::<f64>().sqrt()
}

/// An upper bound on how far from the base origin the tool can be: every DH offset and length
/// laid end to end, plus the tool offset.
fn max_reach(cfg: &Config) -> f64 {
    let k = &cfg.kinematics;
    let links: f64 = k.d.iter().chain(k.a.iter()).map(|v| v.abs()).sum();
    let tool = k
        .tool
        .map_or(0.0, |t| (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt());
    links + tool
}

/// Refuses a target position farther than the arm can possibly reach, naming the distance and
/// the reach, before any solver blames the wrist or overflows on it.
fn check_reach(cfg: &Config, position: &[f64; 3]) -> Result<(), CommandError> {
    let dist = norm3(position);
    let reach = max_reach(cfg);
    if dist.is_nan() || dist > reach {
        return Err(CommandError(format!(
            "out of reach: the target position [{}, {}, {}] is {} m from the base origin; {} reaches at most {:.6} m (sum of |d|, |a| and the tool offset)",
            num(position[0]),
            num(position[1]),
            num(position[2]),
            num(dist),
            cfg.name,
            reach
        )));
    }
    Ok(())
}

fn check_rotvec(rv: &[f64; 3]) -> Result<(), CommandError> {
    let angle = norm3(rv);
    if angle.is_nan() || angle > MAX_ROTVEC_RAD {
        return Err(CommandError(format!(
            "rotvec [{}, {}, {}]: its angle {} rad is over {} rad, too large to name a rotation in floating point (reduce it modulo 2*pi)",
            num(rv[0]),
            num(rv[1]),
            num(rv[2]),
            num(angle),
            num(MAX_ROTVEC_RAD)
        )));
    }
    Ok(())
}

/// A 4x4 pose matrix must be homogeneous: a rotation (orthonormal, det +1) and a last row
/// [0, 0, 0, 1].
fn check_matrix(m: &[[f64; 4]; 4]) -> Result<(), CommandError> {
    if m[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(CommandError(format!(
            "matrix: last row {:?} must be [0, 0, 0, 1]",
            m[3]
        )));
    }
    let r = nalgebra::Matrix3::from_fn(|i, j| m[i][j]);
    let dev = (r.transpose() * r - nalgebra::Matrix3::identity())
        .abs()
        .max();
    if !(dev <= 1e-6 && r.determinant() > 0.0) {
        return Err(CommandError(format!(
            "matrix: the upper-left 3x3 is not a rotation (|R^T R - I| = {}, det = {})",
            num(dev),
            num(r.determinant())
        )));
    }
    Ok(())
}

/// Joint angles beyond [`MAX_ROTVEC_RAD`] name no angle either: sin(1e308) is a number, but
/// not the sine of anything anyone meant, and "nearest the seed modulo 2*pi" breaks down.
fn check_angles(what: &str, v: &[f64]) -> Result<(), CommandError> {
    check_finite(what, v)?;
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| x.abs() > MAX_ROTVEC_RAD) {
        return Err(CommandError(format!(
            "{what}[{i}] = {} rad is over {} rad in magnitude, too large to name an angle in floating point (reduce it modulo 2*pi)",
            num(*x),
            num(MAX_ROTVEC_RAD)
        )));
    }
    Ok(())
}

fn check_finite(what: &str, v: &[f64]) -> Result<(), CommandError> {
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(CommandError(format!(
            "{what}[{i}] = {x} is not a finite number"
        )));
    }
    Ok(())
}

/// `urcan fk`: pose of the tool flange (or configured tool) for joint angles in rad.
pub fn fk(cfg: &Config, q: &Joints, json: bool, out: &mut dyn Write) -> Result<(), CommandError> {
    check_angles("q", q)?;
    let arm = Arm::from_config(cfg);
    let p = arm.fk(q);
    if json {
        writeln!(
            out,
            "{}",
            serde_json::to_string(&PoseJson::from(&p)).expect("serialisable")
        )?;
    } else {
        writeln!(
            out,
            "{} flange pose for q = {} rad",
            cfg.name,
            fmt_arr(q, 4)
        )?;
        writeln!(out, "  position (m):     {}", fmt_arr(&p.position(), 6))?;
        writeln!(out, "  rotvec (rad):     {}", fmt_arr(&p.rotvec(), 6))?;
        writeln!(out, "  matrix:")?;
        for row in p.matrix_rows() {
            writeln!(out, "    {}", fmt_arr(&row, 6))?;
        }
    }
    Ok(())
}

#[derive(Serialize)]
struct IkJson<'a> {
    solutions: &'a [IkSolution],
    wrist_singular: bool,
    method: &'static str,
}

/// Solves IK for a pose: closed form on UR geometry, otherwise damped least squares from the seed
/// (one solution, labelled by its branch).
pub fn solve(
    arm: &Arm,
    pose: &Pose,
    seed: &Joints,
) -> Result<(Vec<IkSolution>, bool, &'static str), CommandError> {
    if arm.is_ur_structure() {
        let s = ik::solve_all_unchecked(arm, pose, seed).map_err(CommandError::msg)?;
        Ok((s.as_slice().to_vec(), s.wrist_singular, "analytic"))
    } else {
        let (q, _) =
            ik::solve_dls(arm, pose, seed, &DlsOptions::default()).map_err(CommandError::msg)?;
        let (shoulder, elbow, wrist) = classify(arm, &q);
        Ok((
            vec![IkSolution {
                q,
                shoulder,
                elbow,
                wrist,
            }],
            false,
            "dls",
        ))
    }
}

fn write_ik(
    cfg_name: &str,
    sols: &[IkSolution],
    singular: bool,
    method: &'static str,
    json: bool,
    out: &mut dyn Write,
) -> Result<(), CommandError> {
    if json {
        let j = IkJson {
            solutions: sols,
            wrist_singular: singular,
            method,
        };
        writeln!(out, "{}", serde_json::to_string(&j).expect("serialisable"))?;
    } else {
        writeln!(
            out,
            "{cfg_name}: {} solution(s) ({method}), nearest the seed first{}",
            sols.len(),
            if singular {
                "; wrist singular: q6 kept from the seed"
            } else {
                ""
            }
        )?;
        for (k, s) in sols.iter().enumerate() {
            let lab = serde_json::to_value(s).expect("serialisable");
            writeln!(
                out,
                "  {k}: q = {}  shoulder {:<5} elbow {:<4} wrist {}",
                fmt_arr(&s.q, 6),
                lab["shoulder"].as_str().unwrap_or(""),
                lab["elbow"].as_str().unwrap_or(""),
                lab["wrist"].as_str().unwrap_or("")
            )?;
        }
    }
    Ok(())
}

/// `urcan ik X Y Z RX RY RZ`: every solution for one pose.
pub fn ik_one(
    cfg: &Config,
    xyz_rv: &[f64; 6],
    seed: &Joints,
    json: bool,
    out: &mut dyn Write,
) -> Result<(), CommandError> {
    check_finite("pose", xyz_rv)?;
    check_angles("seed", seed)?;
    check_reach(cfg, &[xyz_rv[0], xyz_rv[1], xyz_rv[2]])?;
    check_rotvec(&[xyz_rv[3], xyz_rv[4], xyz_rv[5]])?;
    let arm = Arm::from_config(cfg);
    let pose = Pose::from_position_rotvec(
        [xyz_rv[0], xyz_rv[1], xyz_rv[2]],
        [xyz_rv[3], xyz_rv[4], xyz_rv[5]],
    );
    let (sols, singular, method) = solve(&arm, &pose, seed)?;
    write_ik(&cfg.name, &sols, singular, method, json, out)
}

/// `urcan ik --stdin`: one JSON pose per line in, one JSON line out per input. A line that fails
/// gives `{"error": "..."}` and the command exits non-zero at the end.
pub fn ik_stream(
    cfg: &Config,
    seed: &Joints,
    input: &mut dyn BufRead,
    out: &mut dyn Write,
) -> Result<(), CommandError> {
    check_angles("seed", seed)?;
    let arm = Arm::from_config(cfg);
    let mut failures = 0usize;
    let mut buf = Vec::new();
    let mut n = 0usize;
    loop {
        buf.clear();
        let got = (&mut *input)
            .take(MAX_LINE_BYTES + 1)
            .read_until(b'\n', &mut buf)?;
        if got == 0 {
            break;
        }
        n += 1;
        if buf.len() as u64 > MAX_LINE_BYTES {
            return Err(CommandError(format!(
                "line {n}: longer than {MAX_LINE_BYTES} bytes; not a pose"
            )));
        }
        let result = match std::str::from_utf8(&buf) {
            Ok(line) if line.trim().is_empty() => continue,
            Ok(line) => parse_pose_line(cfg, line).and_then(|p| solve(&arm, &p, seed)),
            Err(e) => Err(CommandError(format!(
                "not valid UTF-8 (at byte {} of the line)",
                e.valid_up_to() + 1
            ))),
        };
        match result {
            Ok((sols, singular, method)) => {
                write_ik(&cfg.name, &sols, singular, method, true, out)?
            }
            Err(e) => {
                failures += 1;
                let msg = format!("line {n}: {}", e.0);
                writeln!(out, "{}", serde_json::json!({ "error": msg }))?;
            }
        }
    }
    if failures > 0 {
        return Err(CommandError(format!(
            "{failures} input line(s) had no solution or were malformed"
        )));
    }
    Ok(())
}

fn parse_pose_line(cfg: &Config, line: &str) -> Result<Pose, CommandError> {
    let p: PoseIn =
        serde_json::from_str(line).map_err(|e| CommandError(format!("not a pose object: {e}")))?;
    match (p.position, p.rotvec, p.matrix) {
        (Some(pos), Some(rv), _) => {
            check_finite("position", &pos)?;
            check_finite("rotvec", &rv)?;
            check_reach(cfg, &pos)?;
            check_rotvec(&rv)?;
            Ok(Pose::from_position_rotvec(pos, rv))
        }
        (_, _, Some(m)) => {
            check_finite("matrix", m.as_flattened())?;
            check_matrix(&m)?;
            check_reach(cfg, &[m[0][3], m[1][3], m[2][3]])?;
            Ok(Pose::from_matrix_rows(&m))
        }
        _ => Err(CommandError::msg(
            "expected {\"position\":[x,y,z],\"rotvec\":[rx,ry,rz]} or {\"matrix\":[[4x4]]}",
        )),
    }
}

#[derive(Serialize)]
struct DynJson {
    tau: Joints,
    gravity: Joints,
    mass_matrix: [[f64; 6]; 6],
}

/// `urcan dyn`: inverse dynamics, gravity and mass matrix.
pub fn dynamics(
    cfg: &Config,
    q: &Joints,
    qd: &Joints,
    qdd: &Joints,
    payload: Option<f64>,
    json: bool,
    out: &mut dyn Write,
) -> Result<(), CommandError> {
    check_angles("q", q)?;
    check_finite("qd", qd)?;
    check_finite("qdd", qdd)?;
    let mut dynm = Dynamics::from_config(cfg);
    if let Some(m) = payload {
        if !(m.is_finite() && m >= 0.0) {
            return Err(CommandError(format!(
                "--payload {}: must be a finite mass >= 0 kg",
                num(m)
            )));
        }
        dynm = dynm.with_payload(m, cfg.payload.com);
    }
    let tau = dynm.rnea(q, qd, qdd);
    let g = dynm.gravity_torque(q);
    let m = dynm.mass_matrix(q);
    let rows: [[f64; 6]; 6] = std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]));
    // Finite inputs can still overflow (q̇² of 1e200, a 1e308 kg payload): no NaN or inf torque
    // is ever printed as a result.
    let overflow = |what: &str, v: &[f64]| -> Result<(), CommandError> {
        match v.iter().position(|x| !x.is_finite()) {
            Some(i) => Err(CommandError(format!(
                "{what}[{i}] = {} overflows: the inputs are too large for floating point (largest |q| {}, |qd| {}, |qdd| {}, payload {} kg)",
                v[i],
                num(q.iter().fold(0.0, |a: f64, x| a.max(x.abs()))),
                num(qd.iter().fold(0.0, |a: f64, x| a.max(x.abs()))),
                num(qdd.iter().fold(0.0, |a: f64, x| a.max(x.abs()))),
                num(payload.unwrap_or(cfg.payload.mass))
            ))),
            None => Ok(()),
        }
    };
    overflow("tau", &tau)?;
    overflow("gravity", &g)?;
    overflow("mass_matrix", rows.as_flattened())?;
    if json {
        let j = DynJson {
            tau,
            gravity: g,
            mass_matrix: rows,
        };
        writeln!(out, "{}", serde_json::to_string(&j).expect("serialisable"))?;
    } else {
        writeln!(
            out,
            "{} inverse dynamics (payload {:.3} kg)",
            cfg.name,
            dynm.links()[5].mass - cfg.links[5].mass
        )?;
        writeln!(out, "  tau (N*m):     {}", fmt_arr(&tau, 4))?;
        writeln!(out, "  gravity (N*m): {}", fmt_arr(&g, 4))?;
        writeln!(out, "  mass matrix (kg*m^2):")?;
        for r in rows {
            writeln!(out, "    {}", fmt_arr(&r, 5))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fk_json_feeds_ik_stdin() {
        let cfg = Config::preset("ur5").unwrap();
        let q = [0.1, -1.2, 1.1, -0.4, 0.7, 0.2];
        let mut buf = Vec::new();
        fk(&cfg, &q, true, &mut buf).unwrap();
        let mut out = Vec::new();
        ik_stream(&cfg, &q, &mut std::io::Cursor::new(buf), &mut out).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        let first = &v["solutions"][0]["q"];
        for i in 0..6 {
            assert!((first[i].as_f64().unwrap() - q[i]).abs() < 1e-9);
        }
    }

    #[test]
    fn bad_stdin_lines_are_reported_and_fail() {
        let cfg = Config::preset("ur5").unwrap();
        let input = "{\"position\":[5,0,0],\"rotvec\":[0,0,0]}\nnot json\n";
        let mut out = Vec::new();
        let e = ik_stream(&cfg, &[0.0; 6], &mut std::io::Cursor::new(input), &mut out).unwrap_err();
        assert!(e.0.contains("2 input line"));
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains("line 1") && text.contains("reach"), "{text}");
        assert!(
            text.contains("line 2") && text.contains("not a pose"),
            "{text}"
        );
    }

    #[test]
    fn nan_is_rejected_with_a_name() {
        let cfg = Config::preset("ur5").unwrap();
        let e = fk(
            &cfg,
            &[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0],
            true,
            &mut Vec::new(),
        )
        .unwrap_err();
        assert!(e.0.contains("q[1]"));
    }
}
