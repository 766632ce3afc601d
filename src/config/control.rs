//! `[control]` in `config/*.toml`: every controller's gains as plain data.
//!
//! Gains are data, not code, because the shipped values are picked by a closed-loop tuning search
//! (each controller at its own best, required to stay stable with every loop's bandwidth raised
//! 20 %, see docs/architecture.md, "Control"). The tuner writes these structs;
//! [`ControlConfig::bandwidth_scaled`] produces the +20 % variant for the margin check.
//!
//! ## Units (all link side)
//! - `kp`: N·m/rad, `kd`: N·m·s/rad, on the link angle q (`pd`, `sp`, `sp_central`) or on the
//!   motor angle θ in link units (`pd_motor`, `pd_drive`).
//! - `k_tau`: dimensionless torque-feedback gain Kτ of eq. 17.
//! - `d_tau`: s, the joint-torque-rate damping. In the paper it is written ε·Dτ with K = Kε/ε²;
//!   ε is a device of the analysis (it orders the time scales), not something a loop can see, so
//!   urcan takes Kε = K (ε = 1) and stores the product ε·Dτ as one number.
//!
//! ## Why these defaults
//! Hand-picked, conservative, stable on the default UR5 plant with one bus period of delay
//! (checked on single-joint models in the tests of `controllers.rs`), not optimal:
//! - bus-rate PD loops (`pd`, `pd_motor`, outer loop of `sp`/`sp_central`): kp = 3000 / 300
//!   N·m/rad, kd = 40 / 20 N·m·s/rad (joints 1–3 / 4–6), about 5–6 Hz on the inertia each joint
//!   sees near the comfortable pose (link + reflected rotor inertia B ≈ 1.33 kg·m² for joints
//!   1–3, ≈ 0.31 kg·m² for 4–6). Damping is capped by the non-collocated elastic joint (see
//!   `Default for ControlConfig`), bandwidth by the 2 ms bus with a period of delay against the
//!   15–60 Hz joint modes.
//! - `sp` drive loop (4 kHz): Kτ = 1 (motor inertia seen by the slow model halved), Dτ
//!   = 0.010 / 0.009 s for ζ ≈ 0.7 of the torque mode ω² = K(1+Kτ)/B. Kτ = 3 settled at the
//!   nominal gains but lost the +20 % margin in a first check (made with the stricter
//!   (1+Kτ)f² − 1 scaling, not re-checked since): with less rotor inertia in the slow model the
//!   same outer gains mean a faster outer loop.
//! - `sp_central` (bus rate): Kτ = 0.05, Dτ = 0.001 s. On the decoupled delayed plant of the
//!   controller tests Kτ = 0.25 was unstable at any Dτ and 0.1 lost the +20 % margin
//!   (earlier six-joint checks found the usable Kτ over the bus falling to ~0.25 at
//!   K = 5e4 N·m/rad at tuned gains): torque feedback behind a period of delay buys little.
//! - `pd_drive` (drive position loop at 4 kHz, collocated on θ): ~20 Hz on B, ζ ≈ 0.7.

use serde::{Deserialize, Serialize};

/// Which controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// PD + g(q) on the link angle at the bus rate (the paper's baseline), CST.
    Pd,
    /// PD + g(q) on the motor angle (collocated) at the bus rate, CST.
    PdMotor,
    /// Slow part of eq. 17 in the bridge, fast torque loop in the drives, CST.
    #[default]
    Sp,
    /// All of eq. 17 in the bridge at the bus rate, CST.
    SpCentral,
    /// CSP: the drive's own position loop, targets streamed one period ahead.
    PdDrive,
    /// CSP: all of eq. 17 in each drive (link angle from encoder and torque sensor, PD on it
    /// toward the streamed target, torque feedback), targets streamed as for `pd-drive`.
    SpDrive,
}

impl ControllerKind {
    /// All kinds, in the order of docs/architecture.md, "Control".
    pub const ALL: [ControllerKind; 6] = [
        ControllerKind::Pd,
        ControllerKind::PdMotor,
        ControllerKind::Sp,
        ControllerKind::SpCentral,
        ControllerKind::PdDrive,
        ControllerKind::SpDrive,
    ];

    /// The name used in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Pd => "pd",
            ControllerKind::PdMotor => "pd-motor",
            ControllerKind::Sp => "sp",
            ControllerKind::SpCentral => "sp-central",
            ControllerKind::PdDrive => "pd-drive",
            ControllerKind::SpDrive => "sp-drive",
        }
    }

    /// Parses a name as written by [`ControllerKind::name`].
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == s)
    }

    /// True for controllers that command position (CSP) rather than torque (CST).
    pub fn is_position_mode(self) -> bool {
        matches!(self, ControllerKind::PdDrive | ControllerKind::SpDrive)
    }

    /// True for controllers that feed the joint-torque sensor back (Kτ, Dτ): for them a
    /// sensor that lies moves the arm, so its plausibility is supervised.
    pub fn feeds_back_joint_torque(self) -> bool {
        matches!(
            self,
            ControllerKind::Sp | ControllerKind::SpCentral | ControllerKind::SpDrive
        )
    }
}

impl std::fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// PD gains per joint (link side).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdGains {
    /// Stiffness, N·m/rad.
    #[serde(deserialize_with = "crate::config::fixed::array")]
    pub kp: [f64; 6],
    /// Damping, N·m·s/rad.
    #[serde(deserialize_with = "crate::config::fixed::array")]
    pub kd: [f64; 6],
    /// Integral gain, N·m/(rad·s), on the error the proportional term acts on, in the bridge
    /// at the bus rate (see [`ControlConfig`], "Integral action"); 0: none.
    #[serde(default, deserialize_with = "crate::config::fixed::array")]
    pub ki: [f64; 6],
}

impl PdGains {
    /// Raises the loop bandwidth by `f`: the closed loop of I·s² + kd·s + kp has ωn = √(kp/I)
    /// and ζ = kd/(2√(kp·I)), so kp·f², kd·f scales ωn by f and keeps ζ.
    pub fn bandwidth_scaled(&self, f: f64) -> Self {
        Self {
            kp: self.kp.map(|k| k * f * f),
            kd: self.kd.map(|k| k * f),
            ki: self.ki.map(|k| k * f * f * f),
        }
    }
}

/// Gains of the singular-perturbation composite controller (eq. 17).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpGains {
    /// Outer (slow) loop stiffness on the link angle, N·m/rad.
    #[serde(deserialize_with = "crate::config::fixed::array")]
    pub kp: [f64; 6],
    /// Outer loop damping, N·m·s/rad.
    #[serde(deserialize_with = "crate::config::fixed::array")]
    pub kd: [f64; 6],
    /// Torque feedback gain Kτ (dimensionless).
    #[serde(deserialize_with = "crate::config::fixed::array")]
    pub k_tau: [f64; 6],
    /// Torque-rate damping ε·Dτ, s.
    #[serde(deserialize_with = "crate::config::fixed::array")]
    pub d_tau: [f64; 6],
    /// Integral gain on the link error, N·m/(rad·s), added to τd (see [`ControlConfig`]).
    #[serde(default, deserialize_with = "crate::config::fixed::array")]
    pub ki: [f64; 6],
    /// Add the rigid feed-forward M(q)q̈d + C(q,q̇d)q̇d to τd. Off by default (with
    /// perfect rigid feed-forward every controller comes close, which hides the feedback).
    #[serde(default)]
    pub feed_forward: bool,
}

impl SpGains {
    /// Raises every loop's bandwidth by `f`. Outer loop as [`PdGains::bandwidth_scaled`]. The
    /// torque loop τm = τd − Kτ(τ − τd) − Dτ·τ̇ is a PD on the torque error, so by the same rule
    /// its proportional gain Kτ goes to Kτ·f² and its derivative gain Dτ to Dτ·f.
    ///
    /// (The alternative, raising the torque mode's frequency √(K(1+Kτ)/B) by f, needs
    /// (1+Kτ)·f² − 1: it would switch a torque loop that is off (Kτ = 0) on at Kτ = 0.44 and is
    /// discontinuous at 0 for a tuner; for the large Kτ of a drive loop the two rules agree to
    /// within (f² − 1).)
    pub fn bandwidth_scaled(&self, f: f64) -> Self {
        Self {
            kp: self.kp.map(|k| k * f * f),
            kd: self.kd.map(|k| k * f),
            k_tau: self.k_tau.map(|k| k * f * f),
            d_tau: self.d_tau.map(|d| d * f),
            ki: self.ki.map(|k| k * f * f * f),
            feed_forward: self.feed_forward,
        }
    }
}

/// Estimator filter settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Cut-off of the low-pass on the differenced link angle q and motor angle θ, Hz.
    pub velocity_cutoff_hz: f64,
    /// Cut-off of the low-pass on the differenced joint torque τ, Hz.
    pub torque_rate_cutoff_hz: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        // 150 Hz at 500 Hz sampling: α = 0.85, lag 18° at 60 Hz from the low-pass (plus the
        // backward difference's half sample). τ comes from a strain gauge and is noisier than
        // the 17-bit encoder, so its derivative is filtered harder.
        Self {
            velocity_cutoff_hz: 150.0,
            torque_rate_cutoff_hz: 100.0,
        }
    }
}

/// Where the drive's joint-torque loop takes τ̇ from (object 0x2010:6). See
/// `emulator::drive_loop` for each estimate and the literature behind it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TauDotSource {
    /// 0: the first-order filtered difference of the torque sensor.
    #[default]
    FilteredDifference,
    /// 1: an observer of motor and spring driven by the drive's own torque command.
    Observer,
    /// 2: the observer's τ and τ̇ predicted one tick ahead (the tick of computation delay).
    ObserverPredicted,
    /// 3: K(θ̇ − q̇_t): the motor velocity against the link-rate target of the CSP stream.
    MotorSide,
}

impl TauDotSource {
    /// The 0x2010:6 value.
    pub fn code(self) -> u8 {
        match self {
            Self::FilteredDifference => 0,
            Self::Observer => 1,
            Self::ObserverPredicted => 2,
            Self::MotorSide => 3,
        }
    }

    /// From the 0x2010:6 value (`None`: not a source urcan's drive has).
    pub fn from_code(c: u64) -> Option<Self> {
        match c {
            0 => Some(Self::FilteredDifference),
            1 => Some(Self::Observer),
            2 => Some(Self::ObserverPredicted),
            3 => Some(Self::MotorSide),
            _ => None,
        }
    }
}

/// The drives' joint-torque loop (`[control.torque_loop]`, object 0x2010:4–6), written at
/// boot when a controller runs that loop in the drive (`sp`, `sp-drive`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TorqueLoopOptions {
    /// Loop rate, Hz (0x2010:4; the drive refuses a rate it cannot run).
    pub rate_hz: u32,
    /// τ̇ source (0x2010:6).
    pub tau_dot: TauDotSource,
    /// τ̇ filter cutoff, or the observer's bandwidth, Hz (0x2010:5).
    pub tau_dot_hz: f64,
}

impl Default for TorqueLoopOptions {
    fn default() -> Self {
        Self {
            rate_hz: 4000,
            tau_dot: TauDotSource::FilteredDifference,
            tau_dot_hz: 500.0,
        }
    }
}

/// The `[control]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Controller the bridge starts with.
    pub controller: ControllerKind,
    /// After a controller switch the difference between the old and the new controller's command
    /// decays with this time constant, s (bumpless transfer).
    pub bumpless_time_constant_s: f64,
    /// Velocity and torque-rate filters.
    pub estimator: EstimatorConfig,
    /// `pd`: link-angle PD at the bus rate.
    pub pd: PdGains,
    /// `pd-motor`: motor-angle PD at the bus rate.
    pub pd_motor: PdGains,
    /// `sp`: outer loop in the bridge, torque loop (k_tau, d_tau) in each drive.
    pub sp: SpGains,
    /// `sp-central`: all of eq. 17 in the bridge.
    pub sp_central: SpGains,
    /// `pd-drive`: the drives' own position-loop gains (CSP), on the motor angle.
    pub pd_drive: PdGains,
    /// `sp-drive`: all of eq. 17 in each drive (CSP): kp, kd on the link angle the drive
    /// estimates, Kτ, Dτ of its torque loop.
    pub sp_drive: SpGains,
    /// Friction feed-forward for every controller: fc·tanh(q̇_d / 5 mrad/s) per joint, fc the
    /// configured (identified) Coulomb friction, on the reference velocity (not the measured
    /// one, so it adds no damping); added where the integral term goes. The plant's static
    /// friction and Stribeck part stay unknown to the controller.
    #[serde(default)]
    pub friction_feed_forward: bool,
    /// Integral action limit: |ki·∫e| is held within this fraction of the joint's torque
    /// limit (anti-windup; the integral also stops while the command is clamped).
    #[serde(default = "default_integral_limit")]
    pub integral_limit_fraction: f64,
    /// Rigid feed-forward M(q)q̈d + C(q,q̇d)q̇d for every controller (in place of g(q) alone).
    /// Off by default: with it every controller comes close (checked on one joint), which hides
    /// what the feedback does. `sp.feed_forward` switches it for `sp`/`sp-central` alone.
    #[serde(default)]
    pub feed_forward: bool,
    /// The drives' joint-torque loop: rate and τ̇ estimate.
    #[serde(default, skip_serializing_if = "is_default_torque_loop")]
    pub torque_loop: TorqueLoopOptions,
}

fn is_default_torque_loop(t: &TorqueLoopOptions) -> bool {
    *t == TorqueLoopOptions::default()
}

fn default_integral_limit() -> f64 {
    0.1
}

const BIG: f64 = 1.0; // joints 1–3 scale
const SMALL: f64 = 0.25; // joints 4–6 scale (B = 0.31 vs 1.33 kg·m², and lighter links)

fn per_joint(big: f64, small: f64) -> [f64; 6] {
    [big, big, big, small, small, small]
}

impl Default for ControlConfig {
    fn default() -> Self {
        // Joints 1–3 see I ≈ M_ii + B ≈ 1.9–2.9 kg·m² at the comfortable pose, joints 4–6
        // I ≈ B ≈ 0.31 kg·m². kd is capped by the elastic joint itself: with link-side PD the
        // characteristic polynomial B·M·s⁴ + a3·s³ + K(B+M)·s² + K·kd·s + K·kp has an s³
        // coefficient from the spring and motor damping alone, and Routh's a3·a2 > a4·a1 bounds
        // kd to a few tens of N·m·s/rad (80 went unstable in the decoupled-plant check). Within
        // that, kp = 3000 / 300 (≈ 6 / 5 Hz) settles and keeps the +20 % margin.
        let pd = PdGains {
            kp: per_joint(3000.0 * BIG, 1200.0 * SMALL),
            kd: per_joint(40.0 * BIG, 80.0 * SMALL),
            ki: [0.0; 6],
        };
        Self {
            controller: ControllerKind::default(),
            bumpless_time_constant_s: 0.1,
            estimator: EstimatorConfig::default(),
            pd,
            pd_motor: pd,
            sp: SpGains {
                kp: pd.kp,
                kd: pd.kd,
                k_tau: [1.0; 6],
                d_tau: per_joint(0.010, 0.009),
                ki: [0.0; 6],
                feed_forward: false,
            },
            sp_central: SpGains {
                kp: pd.kp,
                kd: pd.kd,
                k_tau: [0.05; 6],
                d_tau: [0.001; 6],
                ki: [0.0; 6],
                feed_forward: false,
            },
            pd_drive: PdGains {
                kp: per_joint(20000.0, 5000.0),
                kd: per_joint(250.0, 55.0),
                ki: [0.0; 6],
            },
            sp_drive: SpGains {
                kp: pd.kp,
                kd: pd.kd,
                k_tau: [1.0; 6],
                d_tau: per_joint(0.010, 0.009),
                ki: [0.0; 6],
                feed_forward: false,
            },
            feed_forward: false,
            friction_feed_forward: false,
            integral_limit_fraction: default_integral_limit(),
            torque_loop: TorqueLoopOptions::default(),
        }
    }
}

impl ControlConfig {
    /// Every loop's bandwidth raised by `factor` (1.2 for the stability-margin check); the
    /// estimator cut-offs and the controller choice are kept.
    pub fn bandwidth_scaled(&self, factor: f64) -> Self {
        Self {
            pd: self.pd.bandwidth_scaled(factor),
            pd_motor: self.pd_motor.bandwidth_scaled(factor),
            sp: self.sp.bandwidth_scaled(factor),
            sp_central: self.sp_central.bandwidth_scaled(factor),
            pd_drive: self.pd_drive.bandwidth_scaled(factor),
            sp_drive: self.sp_drive.bandwidth_scaled(factor),
            ..self.clone()
        }
    }

    /// Checks every number is finite and ≥ 0 (time constant and cut-offs > 0); the error is the
    /// key path under `control`, the value, and the reason.
    pub fn check(&self) -> Result<(), (String, f64, &'static str)> {
        fn arr(key: &str, v: &[f64; 6]) -> Result<(), (String, f64, &'static str)> {
            for (i, x) in v.iter().enumerate() {
                if !x.is_finite() {
                    return Err((format!("{key}[{i}]"), *x, "must be a finite number"));
                }
                if *x < 0.0 {
                    return Err((format!("{key}[{i}]"), *x, "must be >= 0"));
                }
            }
            Ok(())
        }
        fn pos(key: &str, x: f64) -> Result<(), (String, f64, &'static str)> {
            if !x.is_finite() {
                return Err((key.to_string(), x, "must be a finite number"));
            }
            if x <= 0.0 {
                return Err((key.to_string(), x, "must be > 0"));
            }
            Ok(())
        }
        if !(self.integral_limit_fraction.is_finite() && self.integral_limit_fraction >= 0.0) {
            return Err((
                "control.integral_limit_fraction".into(),
                self.integral_limit_fraction,
                "must be a finite number >= 0",
            ));
        }
        pos(
            "control.bumpless_time_constant_s",
            self.bumpless_time_constant_s,
        )?;
        pos(
            "control.estimator.velocity_cutoff_hz",
            self.estimator.velocity_cutoff_hz,
        )?;
        pos(
            "control.estimator.torque_rate_cutoff_hz",
            self.estimator.torque_rate_cutoff_hz,
        )?;
        pos(
            "control.torque_loop.tau_dot_hz",
            self.torque_loop.tau_dot_hz,
        )?;
        let rate = self.torque_loop.rate_hz;
        if !(1000..=20000).contains(&rate) {
            return Err((
                "control.torque_loop.rate_hz".into(),
                f64::from(rate),
                "must be 1000..=20000 (0x2010:4)",
            ));
        }
        for (name, g) in [
            ("pd", &self.pd),
            ("pd_motor", &self.pd_motor),
            ("pd_drive", &self.pd_drive),
        ] {
            arr(&format!("control.{name}.kp"), &g.kp)?;
            arr(&format!("control.{name}.kd"), &g.kd)?;
            arr(&format!("control.{name}.ki"), &g.ki)?;
        }
        for (name, g) in [
            ("sp", &self.sp),
            ("sp_central", &self.sp_central),
            ("sp_drive", &self.sp_drive),
        ] {
            arr(&format!("control.{name}.kp"), &g.kp)?;
            arr(&format!("control.{name}.kd"), &g.kd)?;
            arr(&format!("control.{name}.k_tau"), &g.k_tau)?;
            arr(&format!("control.{name}.d_tau"), &g.d_tau)?;
            arr(&format!("control.{name}.ki"), &g.ki)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_check() {
        ControlConfig::default().check().unwrap();
    }

    #[test]
    fn bandwidth_scaled_pd_and_sp() {
        let c = ControlConfig::default();
        let s = c.bandwidth_scaled(1.2);
        for i in 0..6 {
            assert!((s.pd.kp[i] - c.pd.kp[i] * 1.44).abs() < 1e-9);
            assert!((s.pd.kd[i] - c.pd.kd[i] * 1.2).abs() < 1e-9);
            assert!((s.pd_drive.kp[i] - c.pd_drive.kp[i] * 1.44).abs() < 1e-9);
            // Torque loop: Kτ scales with f², Dτ with f.
            assert!((s.sp.k_tau[i] - c.sp.k_tau[i] * 1.44).abs() < 1e-12);
            assert!((s.sp.d_tau[i] - c.sp.d_tau[i] * 1.2).abs() < 1e-15);
            assert!((s.sp_central.kp[i] - c.sp_central.kp[i] * 1.44).abs() < 1e-9);
        }
        assert_eq!(s.estimator, c.estimator);
        assert_eq!(s.controller, c.controller);
        // f = 1 is the identity.
        assert_eq!(c.bandwidth_scaled(1.0), c);
    }

    #[test]
    fn bandwidth_scaled_keeps_damping_ratio() {
        // I·s² + kd·s + kp: ζ = kd / (2√(kp·I)) is independent of f; ωn = √(kp/I) scales by f.
        let g = PdGains {
            kp: [100.0; 6],
            kd: [10.0; 6],
            ki: [0.0; 6],
        };
        let s = g.bandwidth_scaled(1.7);
        let zeta = |kp: f64, kd: f64| kd / (2.0 * (kp * 2.0_f64).sqrt());
        assert!((zeta(g.kp[0], g.kd[0]) - zeta(s.kp[0], s.kd[0])).abs() < 1e-12);
        assert!(((s.kp[0] / 2.0).sqrt() / (g.kp[0] / 2.0).sqrt() - 1.7).abs() < 1e-12);
    }

    #[test]
    fn check_names_key_path() {
        let mut c = ControlConfig::default();
        c.sp.k_tau[3] = -1.0;
        let (k, v, _) = c.check().unwrap_err();
        assert_eq!(k, "control.sp.k_tau[3]");
        assert_eq!(v, -1.0);
        let mut c = ControlConfig::default();
        c.pd_motor.kd[0] = f64::NAN;
        assert_eq!(c.check().unwrap_err().0, "control.pd_motor.kd[0]");
    }

    #[test]
    fn kind_names_round_trip() {
        for k in ControllerKind::ALL {
            assert_eq!(ControllerKind::from_name(k.name()), Some(k));
            let j = serde_json::to_string(&k).unwrap();
            assert_eq!(j, format!("\"{}\"", k.name()));
        }
    }
}
