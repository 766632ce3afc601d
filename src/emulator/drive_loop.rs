//! What runs inside one drive at its loop rate: the joint-torque loop (the fast half of the
//! singular-perturbation controller), the CSP position loop, the CSV velocity loop and the
//! stop ramp. Pure: one [`DriveLoop::tick`] per drive tick, sensors in, current command out.
//!
//! Joint-torque loop (CST with 0x2010:1 = 1), link side, τd the target joint torque (the fast
//! part of eq. 17, [`crate::control::eq17::fast`]; in CSP with 0x2050:1 = 1 the drive runs all
//! of eq. 17, see [`CompositeLoopParams`]):
//!
//! ```text
//! τm_link = τd − Kτ (τ − τd) − Dτ τ̇
//! ```
//!
//! with τ from the drive's own joint-torque sensor (quantised) and τ̇ from its filtered
//! difference, or (0x2010:6, [`TauDotSource`]) from a small observer of the motor and spring
//! driven by the drive's own torque command, with or without a one-tick prediction, or from
//! the motor side K(θ̇ − q̇_t). Like every digital drive the closed loops (torque loop, CSP, CSV) have one
//! tick of computation delay: the torque computed from the samples of tick k reaches the
//! current command at tick k+1. Open-loop CST (loop disabled) is a pure set-point: the target
//! torque becomes the motor torque command at once, as CiA 402 has it.

use crate::control::eq17;
use crate::emulator::plant::PlantJoint;

/// Parameters of the joint-torque loop (object 0x2010).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueLoopParams {
    /// Sub 1: loop on (CST target = desired joint torque) or off (target = motor torque).
    pub enabled: bool,
    /// Sub 2: Kτ, dimensionless, ≥ 0.
    pub k_tau: f64,
    /// Sub 3: Dτ, s, ≥ 0.
    pub d_tau: f64,
    /// Sub 4: loop rate, Hz.
    pub rate_hz: u32,
    /// Sub 5: cutoff of the first-order filter on the differenced torque, Hz (infinite: the
    /// raw difference, no filter); with the observer of sub 6, the observer's bandwidth.
    pub filter_hz: f64,
    /// Sub 6: where τ̇ of the fast term comes from.
    pub tau_dot_source: TauDotSource,
}

/// Where the torque loop's τ̇ comes from (object 0x2010:6).
///
/// The filtered difference of the quantised sensor lags τ̇ by the filter (0.3 ms at 500 Hz)
/// on top of the tick of computation delay and the current loop's lag; the observer uses what
/// the drive knows besides the sensor — its own torque command and the motor's reflected
/// inertia B and the nominal stiffness K — so its τ̇ follows the command without that lag
/// (the motor-side estimation of joint torque of flexible-joint robots: Albu-Schäffer, Ott,
/// Hirzinger, "A unified passivity-based control framework for position, torque and impedance
/// control of flexible joint robots", IJRR 26(1), 2007, which take τ̇ = K(θ̇ − q̇) where the
/// link is measured; and De Luca, Schröder, Thümmel, "An acceleration-based state observer
/// for robot manipulators with elastic joints", ICRA 2007, for an observer of that state).
/// The prediction compensates the one tick of computation delay as a Smith predictor does:
/// the command computed from the samples of tick k acts from tick k+1, so the loop is closed
/// on the observer's τ and τ̇ predicted to k+1 (the one-sample delay compensation of digital
/// current regulators, Bae and Sul, IEEE Trans. Ind. Appl. 39(3), 2003).
pub use crate::config::control::TauDotSource;

/// The torque observer of [`TauDotSource::Observer`]: τ, τ̇ and a disturbance d (link
/// acceleration and motor friction, K/B·f + K·q̈) from τ̈ = K/B·(τm − τ) − d, with τm the
/// drive's own command through its current loop's lag. Discrete, at the loop's tick T, in
/// predictor form (x̂(k+1|k) = A·x̂(k|k−1) + B·τm(k) + L·(τ(k) − τ̂(k|k−1)), A the forward-Euler
/// step of the model): L places the error dynamics' three poles at z = e^(−ω_o·T), exactly
/// for this A, so the observer is stable at any rate and bandwidth.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct TorqueObserver {
    /// x̂(k|k−1): τ, τ̇, d.
    tau: f64,
    tau_dot: f64,
    dist: f64,
    /// The motor torque after the current loop's lag, as the observer models it.
    tau_m: f64,
    /// (τ, τ̇) at this tick (τ the sensor's).
    now: (f64, f64),
    /// (τ, τ̇) predicted to the next tick, where this tick's command acts.
    ahead: (f64, f64),
    started: bool,
}

/// The plant's current loop as the drive knows its own: a first-order lag, s.
const CURRENT_LAG_S: f64 = crate::emulator::plant::CURRENT_LOOP_TIME_CONSTANT;

impl Default for TorqueLoopParams {
    fn default() -> Self {
        Self {
            enabled: false,
            k_tau: 0.0,
            d_tau: 0.0,
            rate_hz: 4000,
            filter_hz: 500.0,
            tau_dot_source: TauDotSource::FilteredDifference,
        }
    }
}

/// Loop rates a drive accepts: each tick is a whole number of 50 µs plant sub-steps.
pub const SUPPORTED_RATES_HZ: [u32; 6] = [1000, 2000, 4000, 5000, 10000, 20000];

/// Gains of the drive's own position loop (object 0x2040), link side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionLoopParams {
    /// Kp, N·m/rad.
    pub kp: f64,
    /// Kd, N·m·s/rad (also the CSV velocity gain).
    pub kd: f64,
}

impl PositionLoopParams {
    /// Defaults for a joint: a collocated PD on the motor angle with a 20 Hz natural frequency
    /// and damping 0.7 against the reflected rotor inertia B alone (the spring makes the link
    /// follow; the slow mode is left to the master).
    pub fn default_for(b: f64) -> Self {
        let w = 2.0 * std::f64::consts::PI * 20.0;
        Self {
            kp: b * w * w,
            kd: 2.0 * 0.7 * b * w,
        }
    }
}

/// The composite loop (object 0x2050): eq. 17 entirely in the drive (`sp-drive`), in CSP.
///
/// From the encoder θ and the joint-torque sensor τ the drive estimates the link angle
/// q = θ − τ/K (K the nominal stiffness of sub 4) and its rate q̇ = θ̇ − τ̇/K (the drive's
/// filtered differences); the CSP target θ_t and the torque offset τ_ff (0x60B2) give the link
/// target q_t = θ_t − τ_ff/K (the bridge streams θ_t = q_d + τ_ff/K, as for `pd-drive`) and
/// its rate from the interpolation. Then, by [`crate::control::eq17`]:
/// τd = Kp(q_t − q) + Kd(q̇_t − q̇) + τ_ff (clamped to the torque limit) and
/// τm = τd − Kτ(τ − τd) − Dτ·τ̇ with Kτ, Dτ of 0x2010.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CompositeLoopParams {
    /// Sub 1: on (CSP runs eq. 17) or off (CSP runs the position loop of 0x2040).
    pub enabled: bool,
    /// Sub 2: slow-part stiffness on the link angle, N·m/rad.
    pub kp: f64,
    /// Sub 3: slow-part damping, N·m·s/rad.
    pub kd: f64,
    /// Sub 4: nominal joint stiffness K, N·m/rad.
    pub stiffness: f64,
}

/// The command a drive follows this tick (already converted to SI, link side).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopCommand {
    /// No torque (drive disabled, faulted, braked).
    Off,
    /// CST: target joint torque τd, N·m link side.
    Torque(f64),
    /// CSP: target motor angle (θ, link side, rad), its rate and torque offset, N·m.
    Position {
        /// θ target, rad.
        theta: f64,
        /// θ̇ target (velocity feed-forward), rad/s.
        theta_dot: f64,
        /// Feed-forward torque, N·m.
        offset: f64,
    },
    /// CSV: target motor velocity (θ̇, rad/s) and torque offset.
    Velocity {
        /// θ̇ target, rad/s.
        theta_dot: f64,
        /// Feed-forward torque, N·m.
        offset: f64,
    },
    /// Stop ramp: bring the motor to standstill.
    Stop,
    /// Quick-stop ramp (0x6085): the velocity reference falls linearly to zero at `decel`
    /// rad/s² (link side) from the velocity at the start of the stop, and the motor follows it.
    Ramp {
        /// Deceleration, rad/s² (link side), > 0.
        decel: f64,
    },
}

/// What the drive measures at a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensors {
    /// Joint torque, N·m (quantised by the sensor).
    pub tau: f64,
    /// Motor angle θ (link side), rad (quantised by the encoder).
    pub theta: f64,
}

/// Natural frequency of the stop ramp's velocity damping, rad/s: stops in ~3/50 s.
const STOP_RATE: f64 = 50.0;

/// One drive's loop state.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveLoop {
    joint: PlantJoint,
    /// Torque-loop parameters.
    pub torque: TorqueLoopParams,
    /// Position-loop gains.
    pub position: PositionLoopParams,
    /// Composite-loop (eq. 17) parameters.
    pub composite: CompositeLoopParams,
    /// Link-side torque limit (0x6072 converted), N·m.
    pub torque_limit: f64,
    prev_tau: Option<f64>,
    tau_dot: f64,
    prev_theta: Option<f64>,
    theta_dot: f64,
    delayed: f64,
    last_torque: f64,
    /// The quick-stop ramp's velocity reference while a [`LoopCommand::Ramp`] runs.
    ramp_v: Option<f64>,
    /// Ticks following a target (torque, position or velocity command), since power-on.
    active_ticks: u64,
    /// Of those, ticks in which the loop's torque was clamped to the torque limit or its
    /// current to the peak current.
    saturated_ticks: u64,
    observer: TorqueObserver,
    /// The one tick of computation delay of the closed loops (true in every drive). Off only
    /// in [`crate::harness::torque_rig`], which puts a delay of its own choosing (0, half a
    /// tick…) between the loop and the plant to measure what that tick costs.
    pub computation_delay: bool,
}

impl DriveLoop {
    /// A loop for a joint with default parameters.
    pub fn new(joint: PlantJoint, torque_limit: f64) -> Self {
        Self {
            joint,
            torque: TorqueLoopParams::default(),
            position: PositionLoopParams::default_for(joint.rotor_inertia),
            composite: CompositeLoopParams {
                stiffness: joint.stiffness,
                ..CompositeLoopParams::default()
            },
            torque_limit,
            prev_tau: None,
            tau_dot: 0.0,
            prev_theta: None,
            theta_dot: 0.0,
            delayed: 0.0,
            last_torque: 0.0,
            ramp_v: None,
            active_ticks: 0,
            saturated_ticks: 0,
            observer: TorqueObserver::default(),
            computation_delay: true,
        }
    }

    /// Ticks spent following a target (CST, CSP or CSV command; not off, not a stop ramp).
    pub fn active_ticks(&self) -> u64 {
        self.active_ticks
    }

    /// Of [`DriveLoop::active_ticks`], those in which this drive clamped the torque its loop
    /// asked for to the torque limit (0x6072) or the current to the peak current: the
    /// saturation the bridge cannot see (the torque loop of `sp`, the position loop of
    /// `pd-drive`). The tuner rejects a candidate that saturates here as it does one the
    /// bridge clamps.
    pub fn saturated_ticks(&self) -> u64 {
        self.saturated_ticks
    }

    /// Tick period, s.
    pub fn tick_s(&self) -> f64 {
        1.0 / f64::from(self.torque.rate_hz)
    }

    /// Filtered τ̇ estimate, N·m/s.
    pub fn tau_dot(&self) -> f64 {
        self.tau_dot
    }

    /// Filtered θ̇ estimate, rad/s.
    pub fn theta_dot(&self) -> f64 {
        self.theta_dot
    }

    /// The link-side torque commanded at the last tick, N·m.
    pub fn last_torque(&self) -> f64 {
        self.last_torque
    }

    /// Forgets the filter and delay state (drive re-enabled, parameters changed).
    pub fn reset(&mut self) {
        self.prev_tau = None;
        self.prev_theta = None;
        self.tau_dot = 0.0;
        self.theta_dot = 0.0;
        self.delayed = 0.0;
        self.last_torque = 0.0;
        self.ramp_v = None;
        self.observer = TorqueObserver::default();
    }

    /// Nominal stiffness K the drive's estimates use (0x2050:4, else the joint's).
    fn nominal_stiffness(&self) -> f64 {
        if self.composite.stiffness > 0.0 {
            self.composite.stiffness
        } else {
            self.joint.stiffness
        }
    }

    /// One observer step at tick k with the sensor's τ(k); the torque applied over the coming
    /// tick is the one computed at the last tick (the tick of computation delay).
    fn observe(&mut self, tau_meas: f64) {
        let ts = self.tick_s();
        let kb = self.nominal_stiffness() / self.joint.rotor_inertia;
        let wo = 2.0 * std::f64::consts::PI * self.torque.filter_hz.max(1.0);
        let u = self.delayed;
        let o = &mut self.observer;
        if !o.started {
            *o = TorqueObserver {
                tau: tau_meas,
                tau_m: u,
                now: (tau_meas, 0.0),
                ahead: (tau_meas, 0.0),
                started: true,
                ..TorqueObserver::default()
            };
            return;
        }
        // (w + r)³ with w = z − 1, r = 1 − e^(−ω_o·T): the characteristic polynomial of
        // A − L·C is w³ + a·w² + T(K/B·T + b)·w − T²·c.
        let r = 1.0 - (-wo * ts).exp();
        let (a, b, c) = (3.0 * r, 3.0 * r * r / ts - kb * ts, -r * r * r / (ts * ts));
        let e = tau_meas - o.tau;
        let acc = kb * (o.tau_m - o.tau) - o.dist;
        let tau = o.tau + ts * o.tau_dot + a * e;
        let tau_dot = o.tau_dot + ts * acc + b * e;
        o.dist += c * e;
        o.tau_m += (1.0 - (-ts / CURRENT_LAG_S).exp()) * (u - o.tau_m);
        o.tau = tau;
        o.tau_dot = tau_dot;
        o.ahead = (tau, tau_dot);
        // τ̇ now: the prediction taken one model step back.
        o.now = (tau_meas, tau_dot - ts * (kb * (o.tau_m - tau) - o.dist));
    }

    /// τ and τ̇ the fast term is closed on this tick (the sensor's τ, and τ̇ by
    /// [`TauDotSource`]); `link_rate` is the link-rate target (0 in CST).
    fn fast_feedback(&self, s: Sensors, link_rate: f64) -> (f64, f64) {
        match self.torque.tau_dot_source {
            TauDotSource::FilteredDifference => (s.tau, self.tau_dot),
            TauDotSource::Observer => self.observer.now,
            TauDotSource::ObserverPredicted => self.observer.ahead,
            TauDotSource::MotorSide => (
                s.tau,
                self.nominal_stiffness() * (self.theta_dot - link_rate),
            ),
        }
    }

    fn filter(&self, prev: Option<f64>, now: f64, state: f64) -> f64 {
        let ts = self.tick_s();
        let Some(p) = prev else { return 0.0 };
        let raw = (now - p) / ts;
        if !self.torque.filter_hz.is_finite() {
            return raw;
        }
        let wc = 2.0 * std::f64::consts::PI * self.torque.filter_hz.max(1.0);
        let a = ts * wc / (1.0 + ts * wc);
        state + a * (raw - state)
    }

    /// One drive tick: updates the estimators and returns the q-axis current command, A.
    pub fn tick(&mut self, cmd: LoopCommand, s: Sensors) -> f64 {
        self.tau_dot = self.filter(self.prev_tau, s.tau, self.tau_dot);
        self.theta_dot = self.filter(self.prev_theta, s.theta, self.theta_dot);
        self.prev_tau = Some(s.tau);
        self.prev_theta = Some(s.theta);
        if self.torque.tau_dot_source != TauDotSource::FilteredDifference {
            self.observe(s.tau);
        }
        let lim = self.torque_limit;
        let sat = |t: f64| t.clamp(-lim, lim);
        let following = matches!(
            cmd,
            LoopCommand::Torque(_) | LoopCommand::Position { .. } | LoopCommand::Velocity { .. }
        );
        let (immediate, computed) = match cmd {
            LoopCommand::Off => {
                self.delayed = 0.0;
                self.last_torque = 0.0;
                self.ramp_v = None;
                return 0.0;
            }
            LoopCommand::Torque(td) if !self.torque.enabled => (Some(sat(td)), 0.0),
            LoopCommand::Torque(td) => {
                let (tau, tau_dot) = self.fast_feedback(s, 0.0);
                (
                    None,
                    eq17::fast(td, tau, tau_dot, self.torque.k_tau, self.torque.d_tau),
                )
            }
            LoopCommand::Position {
                theta,
                theta_dot,
                offset,
            } if self.composite.enabled && self.composite.stiffness > 0.0 => {
                let c = self.composite;
                let k = c.stiffness;
                let law = eq17::Eq17 {
                    kp: c.kp,
                    kd: c.kd,
                    k_tau: self.torque.k_tau,
                    d_tau: self.torque.d_tau,
                };
                let q = eq17::link_angle(s.theta, s.tau, k);
                let qd = self.theta_dot - self.tau_dot / k;
                let q_t = eq17::link_angle(theta, offset, k);
                // The slow part's q̇ keeps the filtered differences; only the fast term's τ, τ̇
                // follow 0x2010:6.
                let (tau, tau_dot) = self.fast_feedback(s, theta_dot);
                let (_, tm) = law.torque(q_t - q, theta_dot - qd, offset, tau, tau_dot, lim);
                (None, tm)
            }
            LoopCommand::Position {
                theta,
                theta_dot,
                offset,
            } => (
                None,
                self.position.kp * (theta - s.theta)
                    + self.position.kd * (theta_dot - self.theta_dot)
                    + offset,
            ),
            LoopCommand::Velocity { theta_dot, offset } => (
                None,
                self.position.kd * (theta_dot - self.theta_dot) + offset,
            ),
            LoopCommand::Stop => (None, -self.joint.rotor_inertia * STOP_RATE * self.theta_dot),
            LoopCommand::Ramp { decel } => {
                let ts = self.tick_s();
                let v0 = *self.ramp_v.get_or_insert(self.theta_dot);
                let v = v0.signum() * (v0.abs() - decel.abs() * ts).max(0.0);
                self.ramp_v = Some(v);
                (
                    None,
                    self.joint.rotor_inertia * STOP_RATE * (v - self.theta_dot),
                )
            }
        };
        if !matches!(cmd, LoopCommand::Ramp { .. }) {
            self.ramp_v = None;
        }
        let (out, clamped) = match (immediate, cmd) {
            (Some(t), LoopCommand::Torque(td)) => {
                self.delayed = t;
                (t, td.abs() > lim)
            }
            (Some(t), _) => {
                self.delayed = t;
                (t, false)
            }
            (None, _) if self.computation_delay => (
                std::mem::replace(&mut self.delayed, sat(computed)),
                computed.abs() > lim,
            ),
            (None, _) => {
                self.delayed = sat(computed);
                (self.delayed, computed.abs() > lim)
            }
        };
        self.last_torque = out;
        let amps = self.joint.motor.current_for_link_torque(out);
        let imax = self.joint.max_current;
        if following {
            self.active_ticks += 1;
            if clamped || amps.abs() > imax {
                self.saturated_ticks += 1;
            }
        }
        amps.clamp(-imax, imax)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn lp() -> DriveLoop {
        let cfg = Config::preset("ur5").unwrap();
        DriveLoop::new(PlantJoint::of_joint(&cfg.joints[0]), 150.0)
    }

    /// Torque the loop commands after `ticks` ticks of a quick-stop ramp at `decel` while the
    /// motor keeps turning at 1 rad/s (the ramp's reference falls, the motor does not follow).
    fn ramp_torque(decel: f64, ticks: usize) -> f64 {
        let mut l = lp();
        let ts = l.tick_s();
        let mut theta = 0.0;
        let mut out = 0.0;
        // Warm up the velocity filter at 1 rad/s.
        for _ in 0..200 {
            theta += ts;
            l.tick(
                LoopCommand::Velocity {
                    theta_dot: 1.0,
                    offset: 0.0,
                },
                Sensors { tau: 0.0, theta },
            );
        }
        for _ in 0..ticks {
            theta += ts;
            out = l.tick(LoopCommand::Ramp { decel }, Sensors { tau: 0.0, theta });
        }
        out
    }

    #[test]
    fn quick_stop_ramp_brakes_harder_the_steeper_and_the_longer_it_runs() {
        let (a, b) = (ramp_torque(20.0, 20), ramp_torque(20.0, 40));
        let c = ramp_torque(40.0, 20);
        assert!(a < 0.0 && b < a && c < a, "{a} {b} {c}");
        // The reference falls linearly: twice the time or twice the deceleration, about
        // twice the braking current.
        assert!(
            (b / a - 2.0).abs() < 0.2 && (c / a - 2.0).abs() < 0.2,
            "{a} {b} {c}"
        );
    }

    #[test]
    fn open_loop_torque_is_immediate_and_limited() {
        let mut l = lp();
        let s = Sensors {
            tau: 0.0,
            theta: 0.0,
        };
        let i = l.tick(LoopCommand::Torque(101.0 * 0.09), s);
        // 9.09 N·m link = 0.09 N·m motor = 1 A at kt = 0.09.
        assert!((i - 1.0).abs() < 1e-12, "{i}");
        let i = l.tick(LoopCommand::Torque(1e6), s);
        assert!((i - 150.0 / 101.0 / 0.09).abs() < 1e-9);
    }

    #[test]
    fn closed_loops_have_one_tick_of_delay() {
        let mut l = lp();
        l.torque.enabled = true;
        l.torque.k_tau = 1.0;
        let s = Sensors {
            tau: 0.0,
            theta: 0.0,
        };
        assert_eq!(l.tick(LoopCommand::Torque(10.0), s), 0.0);
        let i = l.tick(LoopCommand::Torque(10.0), s);
        // τd − Kτ(0 − τd) = 20 N·m link.
        assert!((l.last_torque() - 20.0).abs() < 1e-12);
        assert!(i > 0.0);
    }

    #[test]
    fn saturation_inside_the_drive_is_counted() {
        // The torque loop (sp) and the position loop (pd-drive) clamp what they compute; the
        // bridge never sees that, so the drive counts it.
        let mut l = lp();
        l.torque.enabled = true;
        l.torque.k_tau = 4.0;
        let s = Sensors {
            tau: 0.0,
            theta: 0.0,
        };
        // τd = 20 N·m within the 150 N·m limit, but τd − Kτ(τ − τd) = 100: no clamp.
        for _ in 0..10 {
            l.tick(LoopCommand::Torque(20.0), s);
        }
        assert_eq!((l.active_ticks(), l.saturated_ticks()), (10, 0));
        // τd = 40: the loop asks for 200 N·m and is clamped at 150, every tick.
        for _ in 0..10 {
            l.tick(LoopCommand::Torque(40.0), s);
        }
        assert_eq!((l.active_ticks(), l.saturated_ticks()), (20, 10));
        // The CSP loop: 1 rad of error at the default kp is far above the limit.
        l.tick(
            LoopCommand::Position {
                theta: 1.0,
                theta_dot: 0.0,
                offset: 0.0,
            },
            s,
        );
        assert_eq!(l.saturated_ticks(), 11);
        // Open-loop CST above the limit is clamped too; stop ramps and Off are not counted.
        l.torque.enabled = false;
        l.tick(LoopCommand::Torque(1e3), s);
        l.tick(LoopCommand::Stop, s);
        l.tick(LoopCommand::Off, s);
        assert_eq!((l.active_ticks(), l.saturated_ticks()), (22, 12));
    }

    #[test]
    fn composite_loop_is_eq17_on_the_estimated_link_angle() {
        let mut l = lp();
        l.torque.k_tau = 2.0;
        l.torque.d_tau = 0.0;
        l.composite = CompositeLoopParams {
            enabled: true,
            kp: 1000.0,
            kd: 0.0,
            stiffness: 1e4,
        };
        // τ = 10 N·m on the spring: q = θ − τ/K = 0.001 − 0.001 = 0. Target θ_t = 0.003 with
        // offset 20: q_t = 0.003 − 0.002 = 0.001, τd = 1000·0.001 + 20 = 21,
        // τm = 21 − 2·(10 − 21) = 43 (one tick of delay).
        let s = Sensors {
            tau: 10.0,
            theta: 0.001,
        };
        let cmd = LoopCommand::Position {
            theta: 0.003,
            theta_dot: 0.0,
            offset: 20.0,
        };
        l.tick(cmd, s);
        l.tick(cmd, s);
        assert!((l.last_torque() - 43.0).abs() < 1e-9, "{}", l.last_torque());
        let want = crate::control::eq17::Eq17 {
            kp: 1000.0,
            kd: 0.0,
            k_tau: 2.0,
            d_tau: 0.0,
        }
        .torque(0.001, 0.0, 20.0, 10.0, 0.0, 150.0)
        .1;
        assert_eq!(l.last_torque(), want);
        // Off: the same command runs the CSP position loop instead.
        l.composite.enabled = false;
        l.tick(cmd, s);
        l.tick(cmd, s);
        let pl = l.position;
        assert!((l.last_torque() - (pl.kp * 0.002 + 20.0).min(150.0)).abs() < 1e-9);
    }

    #[test]
    fn differentiator_tracks_a_ramp() {
        let mut l = lp();
        l.torque.enabled = true;
        let ts = l.tick_s();
        for k in 0..400 {
            let s = Sensors {
                tau: 100.0 * k as f64 * ts,
                theta: 0.0,
            };
            l.tick(LoopCommand::Torque(0.0), s);
        }
        assert!((l.tau_dot() - 100.0).abs() < 1e-6, "{}", l.tau_dot());
    }
}
