//! Fault injection: what can go wrong with a drive or its link, scheduled deterministically
//! (times on the emulator's clock, a seeded RNG for the random ones), so that a failing run
//! can be replayed frame for frame.
//!
//! CLI syntax (one flag per fault, repeatable; times in seconds):
//! `--drop NODE:FRACTION`, `--delay NODE:FRACTION:MICROS`, `--silent NODE@T[..T2]`,
//! `--reboot NODE@T`, `--drive-fault NODE@T[:CODE]` (default 0x2310 over-current),
//! `--corrupt-pdo NODE:TPDO:LEN@T`, `--sensor-fault NODE@T:KIND` (KIND `frozen`, `flipped`,
//! `offset=NM`, `noisy=NM`: the joint-torque sensor 0x2000 from T on).

use crate::canopen::{Micros, Monotonic};
use std::str::FromStr;

/// Drop a fraction of a node's transmitted frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DropFrames {
    /// Node id.
    pub node: u8,
    /// 0..=1.
    pub fraction: f64,
}

/// Delay a fraction of a node's transmitted frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayFrames {
    /// Node id.
    pub node: u8,
    /// 0..=1.
    pub fraction: f64,
    /// Extra latency, µs.
    pub delay_us: Micros,
}

/// The node stops sending and receiving (a cut cable) from `at` until `until`, if given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Silence {
    /// Node id.
    pub node: u8,
    /// Start, on the emulator's clock (µs since it powered on).
    pub at: Monotonic,
    /// End (`None`: for good).
    pub until: Option<Monotonic>,
}

/// Something that happens to a node at a time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AtTime {
    /// Node id.
    pub node: u8,
    /// When, on the emulator's clock (µs since it powered on).
    pub at: Monotonic,
}

/// A drive fault with its EMCY code.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveFault {
    /// Node id.
    pub node: u8,
    /// When, on the emulator's clock (µs since it powered on).
    pub at: Monotonic,
    /// EMCY error code (0x2310 over-current, 0x7300..=0x73FF sensor).
    pub code: u16,
}

/// From `at` on, a node's TPDO `tpdo` is sent with `len` data bytes instead of its mapping's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorruptPdo {
    /// Node id.
    pub node: u8,
    /// TPDO number 1..=4.
    pub tpdo: u8,
    /// DLC to send, 0..=8.
    pub len: u8,
    /// From, on the emulator's clock (µs since it powered on).
    pub at: Monotonic,
}

/// What goes wrong with a joint-torque sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SensorFaultKind {
    /// It keeps reading what it read when the fault began.
    Frozen,
    /// It reads the true torque plus this, N·m.
    Offset(f64),
    /// It reads the true torque with its sign reversed.
    Flipped,
    /// It reads the true torque plus Gaussian noise of this standard deviation, N·m (seeded
    /// by the plan's seed).
    Noisy(f64),
}

/// From `at` on, a node's joint-torque sensor (0x2000, and the drive's own loops that read it)
/// is wrong in the way `kind` says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorFault {
    /// Node id.
    pub node: u8,
    /// From, on the emulator's clock (µs since it powered on).
    pub at: Monotonic,
    /// How it is wrong.
    pub kind: SensorFaultKind,
}

/// An external torque on one joint's link from `at` until `until` (a collision, a person
/// pushing the arm): what the bridge's supervision must notice from the motion alone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Push {
    /// Node id.
    pub node: u8,
    /// Start, on the emulator's clock (µs since it powered on).
    pub at: Monotonic,
    /// End.
    pub until: Monotonic,
    /// The torque, N·m (link side).
    pub torque_nm: f64,
}

/// Everything to inject in one run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FaultPlan {
    /// RNG seed for drops and delays.
    pub seed: u64,
    /// Frame drops.
    pub drop: Vec<DropFrames>,
    /// Frame delays.
    pub delay: Vec<DelayFrames>,
    /// Silences.
    pub silent: Vec<Silence>,
    /// Reboots (boot-up mid-run).
    pub reboot: Vec<AtTime>,
    /// Drive faults.
    pub drive_fault: Vec<DriveFault>,
    /// PDO length corruption.
    pub corrupt_pdo: Vec<CorruptPdo>,
    /// Joint-torque sensor faults.
    pub sensor_fault: Vec<SensorFault>,
    /// External torques on single joints.
    pub push: Vec<Push>,
}

impl FaultPlan {
    /// True when nothing is injected.
    pub fn is_empty(&self) -> bool {
        self.drop.is_empty()
            && self.delay.is_empty()
            && self.silent.is_empty()
            && self.reboot.is_empty()
            && self.drive_fault.is_empty()
            && self.corrupt_pdo.is_empty()
            && self.sensor_fault.is_empty()
            && self.push.is_empty()
    }
}

/// The longest `--delay` accepted, µs.
pub const MAX_DELAY_US: Micros = 10_000_000;

fn node(s: &str) -> Result<u8, String> {
    let n: u8 = s
        .trim()
        .parse()
        .map_err(|e| format!("node id '{s}': {e}"))?;
    if !(1..=127).contains(&n) {
        return Err(format!("node id {n} is outside 1..=127"));
    }
    Ok(n)
}

fn fraction(s: &str) -> Result<f64, String> {
    let f: f64 = s
        .trim()
        .parse()
        .map_err(|e| format!("fraction '{s}': {e}"))?;
    if !(0.0..=1.0).contains(&f) {
        return Err(format!("fraction {f} is outside 0..=1"));
    }
    Ok(f)
}

/// A time on the command line, seconds after the emulator powered on.
fn seconds(s: &str) -> Result<Monotonic, String> {
    let t: f64 = s
        .trim()
        .parse()
        .map_err(|e| format!("time '{s}' (seconds): {e}"))?;
    if !(t >= 0.0 && t.is_finite()) {
        return Err(format!("time {t} s must be ≥ 0"));
    }
    Ok(Monotonic::from_micros((t * 1e6).round() as u64))
}

fn split2<'a>(s: &'a str, sep: char, what: &str) -> Result<(&'a str, &'a str), String> {
    s.split_once(sep)
        .ok_or_else(|| format!("'{s}': expected {what}"))
}

impl FromStr for DropFrames {
    type Err = String;
    /// `NODE:FRACTION`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (n, f) = split2(s, ':', "NODE:FRACTION")?;
        Ok(Self {
            node: node(n)?,
            fraction: fraction(f)?,
        })
    }
}

impl FromStr for DelayFrames {
    type Err = String;
    /// `NODE:FRACTION:MICROS`.
    fn from_str(s: &str) -> Result<Self, String> {
        let parts: Vec<&str> = s.split(':').collect();
        let [n, f, d] = parts[..] else {
            return Err(format!("'{s}': expected NODE:FRACTION:MICROS"));
        };
        let delay_us: Micros = d
            .trim()
            .parse()
            .map_err(|e| format!("delay '{d}' (µs): {e}"))?;
        if delay_us > MAX_DELAY_US {
            return Err(format!(
                "delay {delay_us} µs is over {MAX_DELAY_US} µs (10 s)"
            ));
        }
        Ok(Self {
            node: node(n)?,
            fraction: fraction(f)?,
            delay_us,
        })
    }
}

impl FromStr for Silence {
    type Err = String;
    /// `NODE@T` or `NODE@T..T2`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (n, t) = split2(s, '@', "NODE@SECONDS[..SECONDS]")?;
        let (at, until) = match t.split_once("..") {
            Some((a, b)) => (seconds(a)?, Some(seconds(b)?)),
            None => (seconds(t)?, None),
        };
        Ok(Self {
            node: node(n)?,
            at,
            until,
        })
    }
}

impl FromStr for AtTime {
    type Err = String;
    /// `NODE@T`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (n, t) = split2(s, '@', "NODE@SECONDS")?;
        Ok(Self {
            node: node(n)?,
            at: seconds(t)?,
        })
    }
}

impl FromStr for DriveFault {
    type Err = String;
    /// `NODE@T` or `NODE@T:CODE` (code hex with 0x, or decimal).
    fn from_str(s: &str) -> Result<Self, String> {
        let (n, rest) = split2(s, '@', "NODE@SECONDS[:CODE]")?;
        let (t, code) = match rest.split_once(':') {
            Some((t, c)) => {
                let c = c.trim();
                let v = if let Some(h) = c.strip_prefix("0x").or_else(|| c.strip_prefix("0X")) {
                    u16::from_str_radix(h, 16)
                } else {
                    c.parse()
                }
                .map_err(|e| format!("EMCY code '{c}': {e}"))?;
                (t, v)
            }
            None => (rest, crate::canopen::emcy::codes::CONTINUOUS_OVER_CURRENT),
        };
        if code == 0 {
            return Err("EMCY code 0x0000 means 'no error'".into());
        }
        Ok(Self {
            node: node(n)?,
            at: seconds(t)?,
            code,
        })
    }
}

impl FromStr for CorruptPdo {
    type Err = String;
    /// `NODE:TPDO:LEN@T`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (lhs, t) = split2(s, '@', "NODE:TPDO:LEN@SECONDS")?;
        let parts: Vec<&str> = lhs.split(':').collect();
        let [n, p, l] = parts[..] else {
            return Err(format!("'{s}': expected NODE:TPDO:LEN@SECONDS"));
        };
        let tpdo: u8 = p.trim().parse().map_err(|e| format!("TPDO '{p}': {e}"))?;
        if !(1..=4).contains(&tpdo) {
            return Err(format!("TPDO {tpdo} is outside 1..=4"));
        }
        let len: u8 = l.trim().parse().map_err(|e| format!("length '{l}': {e}"))?;
        if len > 8 {
            return Err(format!("length {len} is over 8"));
        }
        Ok(Self {
            node: node(n)?,
            tpdo,
            len,
            at: seconds(t)?,
        })
    }
}

/// The largest `--push` torque accepted, N·m (above the largest joint's torque limit).
pub const MAX_PUSH_NM: f64 = 1000.0;

impl FromStr for Push {
    type Err = String;
    /// `NODE@T..T2:NM`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (n, rest) = split2(s, '@', "NODE@SECONDS..SECONDS:NM")?;
        let (t, nm) = split2(rest, ':', "NODE@SECONDS..SECONDS:NM")?;
        let Some((a, b)) = t.split_once("..") else {
            return Err(format!("'{s}': expected NODE@SECONDS..SECONDS:NM"));
        };
        let (at, until) = (seconds(a)?, seconds(b)?);
        if until <= at {
            return Err(format!("'{s}': the push must end after it starts"));
        }
        let torque_nm: f64 = nm
            .trim()
            .parse()
            .map_err(|e| format!("push torque '{nm}' (N·m): {e}"))?;
        if !(torque_nm.is_finite() && torque_nm.abs() <= MAX_PUSH_NM) {
            return Err(format!(
                "push torque {torque_nm} N·m is outside ±{MAX_PUSH_NM}"
            ));
        }
        Ok(Self {
            node: node(n)?,
            at,
            until,
            torque_nm,
        })
    }
}

/// The largest sensor offset or noise accepted, N·m (the sensor reads ±327.67 N·m).
pub const MAX_SENSOR_FAULT_NM: f64 = 1000.0;

impl FromStr for SensorFault {
    type Err = String;
    /// `NODE@T:KIND`, KIND one of `frozen`, `flipped`, `offset=NM`, `noisy=NM`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (n, rest) = split2(s, '@', "NODE@SECONDS:frozen|flipped|offset=NM|noisy=NM")?;
        let (t, k) = split2(rest, ':', "NODE@SECONDS:frozen|flipped|offset=NM|noisy=NM")?;
        let amount = |v: &str, what: &str| -> Result<f64, String> {
            let x: f64 = v
                .trim()
                .parse()
                .map_err(|e| format!("sensor {what} '{v}' (N·m): {e}"))?;
            if !(x.is_finite() && x.abs() <= MAX_SENSOR_FAULT_NM) {
                return Err(format!(
                    "sensor {what} {x} N·m is outside ±{MAX_SENSOR_FAULT_NM}"
                ));
            }
            Ok(x)
        };
        let kind = match k.trim().split_once('=') {
            None if k.trim() == "frozen" => SensorFaultKind::Frozen,
            None if k.trim() == "flipped" => SensorFaultKind::Flipped,
            Some(("offset", v)) => SensorFaultKind::Offset(amount(v, "offset")?),
            Some(("noisy", v)) => {
                let x = amount(v, "noise")?;
                if x <= 0.0 {
                    return Err(format!("sensor noise {x} N·m must be > 0"));
                }
                SensorFaultKind::Noisy(x)
            }
            _ => {
                return Err(format!(
                    "sensor fault '{k}': expected frozen, flipped, offset=NM or noisy=NM"
                ))
            }
        };
        Ok(Self {
            node: node(n)?,
            at: seconds(t)?,
            kind,
        })
    }
}

impl std::fmt::Display for SensorFaultKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SensorFaultKind::Frozen => write!(f, "frozen"),
            SensorFaultKind::Flipped => write!(f, "sign-flipped"),
            SensorFaultKind::Offset(x) => write!(f, "offset by {x} N·m"),
            SensorFaultKind::Noisy(x) => write!(f, "noisy ({x} N·m standard deviation)"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_flag() {
        assert_eq!(
            "3:0.25".parse::<DropFrames>(),
            Ok(DropFrames {
                node: 3,
                fraction: 0.25
            })
        );
        assert_eq!(
            "2:1:500".parse::<DelayFrames>(),
            Ok(DelayFrames {
                node: 2,
                fraction: 1.0,
                delay_us: 500
            })
        );
        assert_eq!(
            "4@1.5..2".parse::<Silence>(),
            Ok(Silence {
                node: 4,
                at: Monotonic::from_micros(1_500_000),
                until: Some(Monotonic::from_micros(2_000_000))
            })
        );
        assert_eq!(
            "6@0.01".parse::<AtTime>(),
            Ok(AtTime {
                node: 6,
                at: Monotonic::from_micros(10_000)
            })
        );
        assert_eq!("1@2".parse::<DriveFault>().unwrap().code, 0x2310);
        assert_eq!("1@2:0x7305".parse::<DriveFault>().unwrap().code, 0x7305);
        assert_eq!(
            "5:1:7@0.5".parse::<CorruptPdo>(),
            Ok(CorruptPdo {
                node: 5,
                tpdo: 1,
                len: 7,
                at: Monotonic::from_micros(500_000)
            })
        );
    }

    #[test]
    fn parses_pushes() {
        assert_eq!(
            "6@6..6.1:-30".parse::<Push>(),
            Ok(Push {
                node: 6,
                at: Monotonic::from_micros(6_000_000),
                until: Monotonic::from_micros(6_100_000),
                torque_nm: -30.0
            })
        );
        assert!("6@6:30".parse::<Push>().unwrap_err().contains("expected"));
        assert!("6@6..5:30"
            .parse::<Push>()
            .unwrap_err()
            .contains("end after"));
        assert!("6@6..7:1e4"
            .parse::<Push>()
            .unwrap_err()
            .contains("outside"));
        assert!("6@6..7:x"
            .parse::<Push>()
            .unwrap_err()
            .contains("push torque"));
    }

    #[test]
    fn parses_sensor_faults() {
        let f = |s: &str| s.parse::<SensorFault>().map(|f| f.kind);
        assert_eq!(f("2@1.5:frozen"), Ok(SensorFaultKind::Frozen));
        assert_eq!(f("2@1.5:flipped"), Ok(SensorFaultKind::Flipped));
        assert_eq!(f("2@1:offset=-20"), Ok(SensorFaultKind::Offset(-20.0)));
        assert_eq!(f("2@1:noisy=5"), Ok(SensorFaultKind::Noisy(5.0)));
        assert_eq!(
            "3@0.25:frozen".parse::<SensorFault>().unwrap().at,
            Monotonic::from_micros(250_000)
        );
        assert!(f("2@1:stuck").unwrap_err().contains("stuck"));
        assert!(f("2@1:noisy=0").unwrap_err().contains("> 0"));
        assert!(f("2@1:offset=nan").unwrap_err().contains("offset"));
        assert!(f("2@1").unwrap_err().contains("expected"));
        assert!(f("0@1:frozen").unwrap_err().contains("node id 0"));
    }

    #[test]
    fn errors_name_the_bad_part() {
        assert!("0:0.5"
            .parse::<DropFrames>()
            .unwrap_err()
            .contains("node id 0"));
        assert!("1:1.5".parse::<DropFrames>().unwrap_err().contains("1.5"));
        assert!("1@-1".parse::<AtTime>().unwrap_err().contains("-1"));
        assert!("1:5:3@0"
            .parse::<CorruptPdo>()
            .unwrap_err()
            .contains("TPDO 5"));
        assert!("1@0:0"
            .parse::<DriveFault>()
            .unwrap_err()
            .contains("no error"));
    }
}
