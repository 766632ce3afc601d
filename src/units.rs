//! Drive units ↔ SI: the one place where encoder counts, per-mille of rated torque/current and
//! the torque sensor's 0.01 N·m steps are converted. Everything inside urcan is SI (rad, N·m,
//! A); these conversions happen only at the PDO/SDO boundary, on both sides of the bus (bridge
//! and emulator), so the two cannot disagree.

use crate::config::Joint;
use crate::model::motor::MotorLaw;
use std::f64::consts::TAU;

/// Resolution of the joint-torque sensor object 0x2000 (INTEGER16), N·m (link side).
pub const TORQUE_SENSOR_LSB: f64 = 0.01;

/// Scaling of one drive's objects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveScaling {
    /// Motor encoder counts per motor revolution.
    pub counts_per_rev: f64,
    /// Gear ratio N.
    pub gear_ratio: f64,
    /// Rated current, A (0x6075 in mA).
    pub rated_current: f64,
    /// Rated motor torque, N·m (0x6076 in mN·m).
    pub rated_torque: f64,
    /// Motor law (kt, N).
    pub motor: MotorLaw,
}

fn sat_i16(x: f64) -> i16 {
    if x.is_nan() {
        0
    } else {
        x.round().clamp(i16::MIN as f64, i16::MAX as f64) as i16
    }
}

fn sat_i32(x: f64) -> i32 {
    if x.is_nan() {
        0
    } else {
        x.round().clamp(i32::MIN as f64, i32::MAX as f64) as i32
    }
}

impl DriveScaling {
    /// From one joint of the configuration.
    pub fn of_joint(j: &Joint) -> Self {
        Self {
            counts_per_rev: j.encoder_counts as f64,
            gear_ratio: j.gear_ratio,
            rated_current: j.rated_current,
            rated_torque: j.rated_torque,
            motor: MotorLaw::of_joint(j),
        }
    }

    /// Motor encoder counts (0x6064) → motor angle in link units θ = motor angle / N, rad.
    pub fn counts_to_theta(&self, counts: i32) -> f64 {
        counts as f64 / self.counts_per_rev * TAU / self.gear_ratio
    }

    /// θ (link units) → motor encoder counts, rounded, saturated to i32.
    pub fn theta_to_counts(&self, theta: f64) -> i32 {
        sat_i32(theta * self.gear_ratio / TAU * self.counts_per_rev)
    }

    /// Link-side acceleration rad/s² → motor counts/s² (0x6085 quick-stop deceleration),
    /// rounded, saturated to u32.
    pub fn alpha_to_counts_per_s2(&self, alpha: f64) -> u32 {
        (alpha.abs() * self.gear_ratio / TAU * self.counts_per_rev)
            .round()
            .min(u32::MAX as f64) as u32
    }

    /// θ (link units) → motor encoder counts as a real number, before sampling (the emulator
    /// adds its encoder noise here, then samples with [`encoder_sample`]).
    pub fn theta_to_counts_exact(&self, theta: f64) -> f64 {
        theta * self.gear_ratio / TAU * self.counts_per_rev
    }

    /// Motor encoder counts of any width (the emulator's sampled position) → θ, rad.
    pub fn wide_counts_to_theta(&self, counts: i64) -> f64 {
        counts as f64 / self.counts_per_rev * TAU / self.gear_ratio
    }

    /// Motor counts/s² (0x6085) → link-side acceleration, rad/s².
    pub fn counts_per_s2_to_alpha(&self, c: u32) -> f64 {
        f64::from(c) / self.counts_per_rev * TAU / self.gear_ratio
    }

    /// Link-side velocity rad/s → motor counts/s (0x606C).
    pub fn omega_to_counts_per_s(&self, omega: f64) -> i32 {
        sat_i32(omega * self.gear_ratio / TAU * self.counts_per_rev)
    }

    /// A link-side angle magnitude, rad → motor counts, rounded, saturated to u32 (0x6065
    /// following error window).
    pub fn window_to_counts(&self, rad: f64) -> u32 {
        (rad.abs() * self.gear_ratio / TAU * self.counts_per_rev)
            .round()
            .min(u32::MAX as f64) as u32
    }

    /// Motor counts (0x6065) → link-side angle, rad.
    pub fn counts_to_window(&self, counts: u32) -> f64 {
        f64::from(counts) / self.counts_per_rev * TAU / self.gear_ratio
    }

    /// A link-side speed magnitude, rad/s → motor counts/s, rounded down, saturated to u32
    /// (0x607F max profile velocity): the drive's limit never above the bridge's.
    pub fn speed_to_counts_per_s(&self, omega: f64) -> u32 {
        (omega.abs() * self.gear_ratio / TAU * self.counts_per_rev)
            .floor()
            .min(u32::MAX as f64) as u32
    }

    /// Motor counts/s (0x607F) → link-side speed, rad/s.
    pub fn counts_per_s_to_speed(&self, c: u32) -> f64 {
        f64::from(c) / self.counts_per_rev * TAU / self.gear_ratio
    }

    /// A link-side speed magnitude, rad/s → motor rpm, rounded down (0x6080 max motor speed).
    pub fn speed_to_motor_rpm(&self, omega: f64) -> u32 {
        (omega.abs() * self.gear_ratio * 60.0 / TAU)
            .floor()
            .min(u32::MAX as f64) as u32
    }

    /// Motor rpm (0x6080) → link-side speed, rad/s.
    pub fn motor_rpm_to_speed(&self, rpm: u32) -> f64 {
        f64::from(rpm) * TAU / 60.0 / self.gear_ratio
    }

    /// Current actual 0x6078 (‰ of rated current) → A.
    pub fn permille_to_current(&self, pm: i16) -> f64 {
        pm as f64 * self.rated_current / 1000.0
    }

    /// A → ‰ of rated current, saturated to i16.
    pub fn current_to_permille(&self, amps: f64) -> i16 {
        sat_i16(amps / self.rated_current * 1000.0)
    }

    /// Torque objects 0x6071/0x6077/0x60B2 (‰ of rated motor torque) → link-side N·m (N·τm).
    pub fn permille_to_link_torque(&self, pm: i16) -> f64 {
        self.motor
            .link_torque(pm as f64 * self.rated_torque / 1000.0)
    }

    /// Torque actual 0x6077 (‰ of rated motor torque) → motor-side N·m.
    pub fn permille_to_motor_torque(&self, pm: i16) -> f64 {
        f64::from(pm) * self.rated_torque / 1000.0
    }

    /// Velocity actual 0x606C (motor counts/s) → link-unit velocity (motor velocity / N), rad/s.
    pub fn counts_per_s_to_omega(&self, c: i32) -> f64 {
        f64::from(c) / self.counts_per_rev * TAU / self.gear_ratio
    }

    /// Link-side N·m → ‰ of rated motor torque, saturated to i16.
    pub fn link_torque_to_permille(&self, tau: f64) -> i16 {
        sat_i16(self.motor.motor_torque_for_link(tau) / self.rated_torque * 1000.0)
    }

    /// Link-side torque limit (N·m) → 0x6072 max torque (‰ of rated motor torque), rounded
    /// down so the drive's limit never exceeds the configured one.
    pub fn max_torque_permille(&self, torque_limit: f64) -> u16 {
        let pm =
            (self.motor.motor_torque_for_link(torque_limit) / self.rated_torque * 1000.0).floor();
        pm.clamp(0.0, u16::MAX as f64) as u16
    }

    /// 0x6072 max torque (‰ of rated motor torque) → the link-side torque limit it allows, N·m.
    pub fn max_torque_permille_to_link(&self, pm: u16) -> f64 {
        self.motor
            .link_torque(f64::from(pm) * self.rated_torque / 1000.0)
    }

    /// 0x6075 motor rated current, mA (rounded).
    pub fn rated_current_milliamps(&self) -> u32 {
        (self.rated_current * 1000.0)
            .round()
            .clamp(0.0, u32::MAX as f64) as u32
    }

    /// 0x6076 motor rated torque, mN·m (rounded).
    pub fn rated_torque_millinewton_metres(&self) -> u32 {
        (self.rated_torque * 1000.0)
            .round()
            .clamp(0.0, u32::MAX as f64) as u32
    }

    /// Joint-torque sensor 0x2000 (0.01 N·m) → N·m.
    pub fn sensor_to_joint_torque(raw: i16) -> f64 {
        raw as f64 * TORQUE_SENSOR_LSB
    }

    /// A configured joint-torque source's raw value × its scale (N·m per unit) → N·m.
    pub fn raw_to_joint_torque(raw: i32, scale: f64) -> f64 {
        f64::from(raw) * scale
    }

    /// N·m → joint-torque sensor value, rounded, saturated.
    pub fn joint_torque_to_sensor(tau: f64) -> i16 {
        sat_i16(tau / TORQUE_SENSOR_LSB)
    }
}

/// An incremental encoder's reading of a position given in counts: the number of edges
/// passed, i.e. the floor (a position of 10.7 counts reads 10, −0.2 reads −1). Saturates at the
/// i64 range; NaN reads 0.
pub fn encoder_sample(counts: f64) -> i64 {
    if counts.is_nan() {
        0
    } else {
        counts.floor().clamp(i64::MIN as f64, i64::MAX as f64) as i64
    }
}

/// Link angle (rad) → the counts of a link-side encoder with `counts_per_rev` per revolution,
/// sampled as [`encoder_sample`] does.
pub fn link_encoder_counts(q: f64, counts_per_rev: u32) -> i64 {
    encoder_sample(q * f64::from(counts_per_rev) / TAU)
}

/// A gear ratio (motor revolutions per shaft revolution, ≥ 1) as the two UNSIGNED32 of CiA
/// 402's 0x6091: the continued-fraction convergent closest to it with both numbers within
/// u32 (exact for every ratio of whole numbers that fits: 101 → 101/1, 50.5 → 101/2, 50.123
/// → 50123/1000, 100/3 → 100/3). NaN or below 1 gives 1/1 (the config refuses those).
pub fn gear_ratio_fraction(ratio: f64) -> (u32, u32) {
    if ratio.is_nan() || ratio < 1.0 {
        return (1, 1);
    }
    let max = u64::from(u32::MAX);
    // Convergents h/k: (h₋₂, h₋₁) = (0, 1), (k₋₂, k₋₁) = (1, 0).
    let (mut h0, mut h1, mut k0, mut k1) = (0u64, 1u64, 1u64, 0u64);
    let mut y = ratio;
    for _ in 0..64 {
        let a = y.floor();
        if a > max as f64 {
            break;
        }
        let a = a as u64;
        let (h2, k2) = (a * h1 + h0, a * k1 + k0);
        if h2 > max || k2 > max {
            break;
        }
        (h0, h1, k0, k1) = (h1, h2, k1, k2);
        let f = y - a as f64;
        if f <= 0.0 || (h1 as f64 / k1 as f64 - ratio).abs() <= ratio * 1e-15 {
            break;
        }
        y = 1.0 / f;
    }
    if k1 == 0 {
        return (u32::MAX, 1);
    }
    (h1 as u32, k1 as u32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn gear_ratios_become_the_whole_numbers_of_0x6091() {
        for (r, n, d) in [
            (101.0, 101, 1),
            (50.5, 101, 2),
            (50.123, 50123, 1000),
            (100.0 / 3.0, 100, 3),
            (1.0, 1, 1),
            (4e9, 4_000_000_000, 1),
        ] {
            assert_eq!(gear_ratio_fraction(r), (n, d), "{r}");
        }
        // An irrational ratio: close to 1e-15 relative, both numbers within u32.
        let r = 100.0 * std::f64::consts::SQRT_2;
        let (n, d) = gear_ratio_fraction(r);
        assert!(
            ((f64::from(n) / f64::from(d) - r) / r).abs() < 1e-12,
            "{n}/{d}"
        );
        assert_eq!(gear_ratio_fraction(f64::NAN), (1, 1));
        assert_eq!(gear_ratio_fraction(1e12), (u32::MAX, 1));
    }

    #[test]
    fn ur5_joint1_scaling() {
        let cfg = Config::preset("ur5").unwrap();
        let s = DriveScaling::of_joint(&cfg.joints[0]);
        // One link revolution = 101 motor revolutions = 101·131072 counts.
        assert_eq!(s.theta_to_counts(TAU), 101 * 131072);
        assert!((s.counts_to_theta(101 * 131072) - TAU).abs() < 1e-12);
        // Rated torque 0.72 N·m ×101 = 72.72 N·m at 1000 ‰.
        assert!((s.permille_to_link_torque(1000) - 72.72).abs() < 1e-9);
        assert_eq!(s.link_torque_to_permille(72.72), 1000);
        // 150 N·m limit → 150/101/0.72·1000 = 2062.7 → 2062 ‰ (rounded down).
        assert_eq!(s.max_torque_permille(150.0), 2062);
        assert!(s.permille_to_link_torque(2062) <= 150.0);
        assert_eq!(s.current_to_permille(4.0), 500);
        assert_eq!(DriveScaling::joint_torque_to_sensor(-12.34), -1234);
        assert_eq!(s.link_torque_to_permille(f64::NAN), 0);
        assert_eq!(s.link_torque_to_permille(1e9), i16::MAX);
    }

    #[test]
    fn encoders_read_the_edges_passed_and_the_limit_never_grows() {
        assert_eq!(encoder_sample(10.7), 10);
        assert_eq!(encoder_sample(-0.2), -1);
        assert_eq!(encoder_sample(f64::NAN), 0);
        assert_eq!(encoder_sample(1e300), i64::MAX);
        assert_eq!(link_encoder_counts(1.0, 1000), 159);
        let cfg = Config::preset("ur5").unwrap();
        let s = DriveScaling::of_joint(&cfg.joints[0]);
        let c = s.theta_to_counts_exact(1.0);
        assert!((s.wide_counts_to_theta(encoder_sample(c)) - 1.0).abs() < 1e-6);
        assert!(s.wide_counts_to_theta(encoder_sample(c)) <= 1.0);
        assert_eq!(s.rated_current_milliamps(), 8000);
        assert_eq!(s.rated_torque_millinewton_metres(), 720);
        // 1000 ‰ of torque actual is the rated motor torque; one motor revolution per second
        // is 2π/N rad/s in link units.
        assert!((s.permille_to_motor_torque(1000) - 0.72).abs() < 1e-12);
        assert!((s.counts_per_s_to_omega(131072) - TAU / 101.0).abs() < 1e-12);
        // The built-in sensor's scale gives what sensor_to_joint_torque gives.
        assert_eq!(
            DriveScaling::raw_to_joint_torque(-1234, TORQUE_SENSOR_LSB),
            DriveScaling::sensor_to_joint_torque(-1234)
        );
    }

    proptest::proptest! {
        /// The drive's limit as the master writes it (0x6072, rounded down) and as the drive
        /// reads it back never exceeds the configured link torque limit, and is within one ‰.
        #[test]
        fn the_drive_limit_never_exceeds_the_configured_one(limit in 0.0f64..5000.0) {
            let cfg = Config::preset("ur5").unwrap();
            for j in &cfg.joints {
                let s = DriveScaling::of_joint(j);
                let pm = s.max_torque_permille(limit);
                let back = s.max_torque_permille_to_link(pm);
                proptest::prop_assert!(back <= limit + 1e-9, "{back} > {limit}");
                if pm < u16::MAX {
                    proptest::prop_assert!(limit - back <= s.max_torque_permille_to_link(1) + 1e-9);
                }
            }
        }
    }
}
