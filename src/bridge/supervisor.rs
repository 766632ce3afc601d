//! The bridge's supervision of the arm (`[safety]`), beside the master and pure: fed each
//! computed cycle's measurement, the controller's estimate and reference, the commanded targets,
//! what the master is doing and the SYNC time, it returns a [`Verdict`]. The master turns a
//! [`Trip`] into `Fault::Supervision` (a quick stop with the drives' ramp); nothing here sends.
//!
//! The checks (IEC 61800-5-2's names in brackets):
//! - **following error** while commanding motion: |q_ref − q| beyond
//!   `following_error_window_rad` for `following_error_time_ms` (UR's "position deviates from
//!   path");
//! - **position limits** \[SLP\]: every commanded target (the reference in CST, the position
//!   target in CSP, a motor angle allowed the spring's deflection at the torque limit beyond)
//!   and the measured link angle within the joint's `position_limits`;
//! - **speed limits** \[SLS\]: the estimated |q̇|, low-passed at `speed_filter_hz`, over
//!   `velocity_limit + speed_tolerance_rad_s` for `speed_time_ms`;
//! - **torque-sensor plausibility** (as DLR's and Franka's joint-torque arms check theirs): a
//!   momentum observer on the rotor, B·θ̈ = N·τm − f(θ̇) − τ, gives the torque the sensor should
//!   read from the motor side alone; its residual beyond `torque_sensor_bound_fraction` of the
//!   torque limit for `torque_sensor_time_ms` faults. Only for joints with a sensor and
//!   controllers that feed it back, and only while the drives are enabled (a braked rotor
//!   takes a torque the model does not know). A sensor that read the end of its range before
//!   the residual passed the bound is reported as saturated too: the joint's torque was beyond
//!   what it measures (an arm oscillating harder than the sensor's range, or a lying sensor
//!   that turned a torque loop unstable), which the residual then shows;
//! - **standstill** \[SOS\] while holding: the link within `standstill_window_rad` of where the
//!   hold began.
//!
//! The link angle for the position-limit and standstill checks is the supervisor's own,
//! q = θ − τ/K from the measurement: the controller's estimate is not updated while the drives
//! are disabled.

use crate::bridge::master::Measured;
use crate::config::Config;
use serde::Serialize;
use std::fmt;

/// Which check tripped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Check {
    /// |q_ref − q| beyond the window too long.
    FollowingError,
    /// The measured link angle outside the joint's position limits.
    PositionLimit,
    /// A commanded target outside the joint's position limits.
    TargetLimit,
    /// The filtered joint speed over its limit too long.
    SpeedLimit,
    /// The torque sensor disagrees with the motor side too long.
    TorqueSensor,
    /// The same, with the sensor at the end of its range: the joint's torque exceeds what the
    /// sensor measures.
    TorqueSensorSaturated,
    /// The held link moved beyond the standstill window too long.
    Standstill,
}

impl Check {
    /// What the check is, for messages.
    pub fn what(self) -> &'static str {
        match self {
            Check::FollowingError => "following error",
            Check::PositionLimit => "link angle outside the position limits",
            Check::TargetLimit => "commanded target outside the position limits",
            Check::SpeedLimit => "joint speed over the limit",
            Check::TorqueSensor => "torque sensor implausible (sensor minus motor side)",
            Check::TorqueSensorSaturated => {
                "torque sensor implausible and saturated, it read the end of its range before \
                 (the joint's torque beyond what it measures) (sensor minus motor side)"
            }
            Check::Standstill => "standstill lost (link moved while held)",
        }
    }

    /// The value's unit.
    pub fn unit(self) -> &'static str {
        match self {
            Check::SpeedLimit => "rad/s",
            Check::TorqueSensor | Check::TorqueSensorSaturated => "N·m",
            _ => "rad",
        }
    }

    /// The configuration keys that set the check's limit and time.
    pub fn keys(self) -> &'static str {
        match self {
            Check::FollowingError => "safety.following_error_window_rad / following_error_time_ms",
            Check::PositionLimit | Check::TargetLimit => "joints[].position_limits",
            Check::SpeedLimit => {
                "joints[].velocity_limit + safety.speed_tolerance_rad_s / speed_time_ms"
            }
            Check::TorqueSensor | Check::TorqueSensorSaturated => {
                "safety.torque_sensor_bound_fraction × joints[].torque_limit / torque_sensor_time_ms"
            }
            Check::Standstill => "safety.standstill_window_rad / standstill_time_ms",
        }
    }
}

impl fmt::Display for Check {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.what())
    }
}

/// One tripped check: the joint, its value, the limit it passed and for how long.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Trip {
    /// The check.
    pub check: Check,
    /// Joint index, 0-based.
    pub joint: usize,
    /// The value (signed where it has a sign: error, angle, speed, torque residual).
    pub value: f64,
    /// The limit it passed (for a position, the bound on the side it passed).
    pub limit: f64,
    /// How long it had been beyond, ms (0: the first cycle).
    pub for_ms: u64,
}

/// A cycle's verdict.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Every check passed (or is waiting out its time).
    Ok,
    /// A check tripped.
    Trip(Trip),
}

/// What the master is doing this cycle, as far as supervision cares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activity {
    /// Commanding motion: running (paths, jogging, moves) and the stop's hold.
    Commanding,
    /// Holding the arm still: the stop's quick stop and its end, disabled drives on brakes.
    Holding,
    /// Neither (booting, enabling, recovering, a latched fault): nothing is checked and every
    /// timer restarts.
    Idle,
}

/// One cycle's inputs.
#[derive(Debug, Clone, Copy)]
pub struct Inputs<'a> {
    /// SYNC time of the cycle, µs.
    pub at_us: u64,
    /// What the master is doing.
    pub activity: Activity,
    /// The cycle's measurement.
    pub meas: &'a Measured,
    /// The controller's link-angle estimate, rad.
    pub q: &'a [f64; 6],
    /// The controller's link-velocity estimate, rad/s.
    pub qd: &'a [f64; 6],
    /// The controller's reference, rad.
    pub q_ref: &'a [f64; 6],
    /// The angles commanded this cycle, rad: the reference in CST, the position target in CSP.
    pub targets: &'a [f64; 6],
    /// The targets are motor angles (CSP's θ = q + τ/K): a link held at its limit against
    /// gravity has its motor up to the torque limit's deflection beyond it, which is no fault.
    pub motor_targets: bool,
    /// Joints whose torque sensor is supervised (it exists and the controller feeds it back).
    pub torque_sensor: [bool; 6],
}

/// Per-joint constants of the checks.
#[derive(Debug, Clone, Copy, PartialEq)]
struct JointLimits {
    position: [f64; 2],
    /// The spring's deflection at the torque limit, rad.
    deflection: f64,
    speed: f64,
    torque_bound: f64,
    gear: f64,
    rotor_inertia: f64,
    viscous: f64,
    coulomb: f64,
    stribeck: f64,
    stiffness: f64,
}

/// A timer that starts at the first cycle a condition holds and restarts when it does not.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Since(Option<u64>);

impl Since {
    /// Feeds one cycle; returns how long the condition has held, µs, when it holds.
    fn feed(&mut self, holds: bool, at_us: u64) -> Option<u64> {
        if !holds {
            self.0 = None;
            return None;
        }
        let s = *self.0.get_or_insert(at_us);
        Some(at_us.saturating_sub(s))
    }
}

/// The momentum observer of one rotor (De Luca's residual): r → the torque on the rotor the
/// motor side does not explain, here the sensor's error.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Observer {
    /// θ and the motor-side input u = N·τm − f(θ̇) − τ of the previous cycle.
    prev: Option<(f64, f64)>,
    /// B·θ̇ when the observer started.
    p0: f64,
    /// ∫(u + r) dt since it started.
    integral: f64,
    /// The residual, N·m.
    r: f64,
    started: bool,
}

/// The supervisor: its limits and its timers.
#[derive(Debug, Clone, PartialEq)]
pub struct Supervisor {
    joints: Vec<JointLimits>,
    fe_window: f64,
    fe_time_us: u64,
    speed_alpha_hz: f64,
    speed_time_us: u64,
    ts_gain: f64,
    ts_time_us: u64,
    ss_window: f64,
    ss_time_us: u64,
    period_s: f64,
    last_at: Option<u64>,
    last_activity: Option<Activity>,
    fe: [Since; 6],
    speed: [Since; 6],
    speed_f: [f64; 6],
    ts: [Since; 6],
    /// When each joint's torque sensor last read the end of its range, µs.
    ts_saturated_at: [Option<u64>; 6],
    /// Whether it had when the residual last passed the bound.
    ts_saturated_first: [bool; 6],
    obs: [Observer; 6],
    hold_at: Option<[f64; 6]>,
    ss: [Since; 6],
}

fn ms(us: u64) -> u64 {
    us / 1000
}

impl Supervisor {
    /// The supervisor of a configuration (`[safety]` and the joints' limits).
    pub fn new(cfg: &Config) -> Self {
        let s = &cfg.safety;
        let joints = cfg
            .joints
            .iter()
            .map(|j| JointLimits {
                position: j.position_limits,
                deflection: j.torque_limit / j.stiffness,
                speed: j.velocity_limit + s.speed_tolerance_rad_s,
                torque_bound: s.torque_sensor_bound_fraction * j.torque_limit,
                gear: j.gear_ratio,
                rotor_inertia: j.reflected_inertia(),
                viscous: j.viscous_friction,
                coulomb: j.coulomb_friction,
                stribeck: j.stribeck_velocity.unwrap_or(0.01),
                stiffness: j.stiffness,
            })
            .collect();
        Self {
            joints,
            fe_window: s.following_error_window_rad,
            fe_time_us: u64::from(s.following_error_time_ms) * 1000,
            speed_alpha_hz: s.speed_filter_hz,
            speed_time_us: u64::from(s.speed_time_ms) * 1000,
            ts_gain: std::f64::consts::TAU * s.torque_sensor_observer_hz,
            ts_time_us: u64::from(s.torque_sensor_time_ms) * 1000,
            ss_window: s.standstill_window_rad,
            ss_time_us: u64::from(s.standstill_time_ms) * 1000,
            period_s: f64::from(cfg.bus.sync_period_us) * 1e-6,
            last_at: None,
            last_activity: None,
            fe: Default::default(),
            speed: Default::default(),
            speed_f: [0.0; 6],
            ts: Default::default(),
            ts_saturated_at: [None; 6],
            ts_saturated_first: [false; 6],
            obs: Default::default(),
            hold_at: None,
            ss: Default::default(),
        }
    }

    /// The torque-sensor residual of each joint (sensor minus motor side), N·m: 0 where it is
    /// not observed.
    pub fn torque_residual(&self) -> [f64; 6] {
        std::array::from_fn(|j| self.obs[j].r)
    }

    /// Every timer and filter back to its start (a new run after a fault reset).
    pub fn reset(&mut self) {
        self.last_at = None;
        self.last_activity = None;
        self.fe = Default::default();
        self.speed = Default::default();
        self.speed_f = [0.0; 6];
        self.ts = Default::default();
        self.ts_saturated_at = [None; 6];
        self.ts_saturated_first = [false; 6];
        self.obs = Default::default();
        self.hold_at = None;
        self.ss = Default::default();
    }

    /// One computed cycle. The first tripped check is returned (joint order, then the order of
    /// the module's list); a non-finite value counts as beyond its limit.
    pub fn check(&mut self, inp: &Inputs) -> Verdict {
        let changed = self.last_activity != Some(inp.activity);
        let dt = match self.last_at {
            Some(t) if inp.at_us > t && !changed => (inp.at_us - t) as f64 * 1e-6,
            _ => 0.0,
        };
        if changed {
            self.fe = Default::default();
            self.speed = Default::default();
            self.speed_f = [0.0; 6];
            self.ts = Default::default();
            self.ts_saturated_at = [None; 6];
            self.ts_saturated_first = [false; 6];
            self.obs = Default::default();
            self.ss = Default::default();
            self.hold_at = None;
        }
        self.last_at = Some(inp.at_us);
        self.last_activity = Some(inp.activity);
        let n = self.joints.len().min(6);
        let m = inp.meas;
        let link_q: [f64; 6] = std::array::from_fn(|j| {
            self.joints
                .get(j)
                .map_or(0.0, |l| m.theta[j] - m.tau[j] / l.stiffness)
        });
        let regular = (dt == 0.0 || (dt - self.period_s).abs() <= 0.1 * self.period_s)
            && m.fresh[..n].iter().all(|f| *f);
        let mut verdict = Verdict::Ok;
        let mut trip = |t: Trip| {
            if verdict == Verdict::Ok {
                verdict = Verdict::Trip(t);
            }
        };
        match inp.activity {
            Activity::Idle => {}
            Activity::Commanding => {
                for j in 0..n {
                    let l = self.joints[j];
                    // Position limits: the measured link angle and the commanded target.
                    let d = if inp.motor_targets { l.deflection } else { 0.0 };
                    let [lo, hi] = l.position;
                    for (check, v, range) in [
                        (Check::PositionLimit, link_q[j], l.position),
                        (Check::TargetLimit, inp.targets[j], [lo - d, hi + d]),
                    ] {
                        if let Some(limit) = outside(v, range) {
                            trip(Trip {
                                check,
                                joint: j,
                                value: v,
                                limit,
                                for_ms: 0,
                            });
                        }
                    }
                    // Following error.
                    let e = inp.q_ref[j] - inp.q[j];
                    if let Some(us) = self.fe[j].feed(beyond(e, self.fe_window), inp.at_us) {
                        if us >= self.fe_time_us {
                            trip(Trip {
                                check: Check::FollowingError,
                                joint: j,
                                value: e,
                                limit: self.fe_window,
                                for_ms: ms(us),
                            });
                        }
                    }
                    // Speed, low-passed.
                    let a = if dt > 0.0 {
                        1.0 - (-std::f64::consts::TAU * self.speed_alpha_hz * dt).exp()
                    } else {
                        1.0
                    };
                    let v = inp.qd[j];
                    self.speed_f[j] += a * (v - self.speed_f[j]);
                    if !self.speed_f[j].is_finite() {
                        self.speed_f[j] = v;
                    }
                    let sf = self.speed_f[j];
                    if let Some(us) = self.speed[j].feed(beyond(sf, l.speed), inp.at_us) {
                        if us >= self.speed_time_us {
                            trip(Trip {
                                check: Check::SpeedLimit,
                                joint: j,
                                value: sf,
                                limit: l.speed,
                                for_ms: ms(us),
                            });
                        }
                    }
                    // Torque sensor: only over regular cycles with every joint fresh. A late
                    // or missing TPDO, or a SYNC off its period (a loaded host on the wall
                    // clock), makes θ's difference quotient a poor B·θ̇: the observer starts
                    // again rather than call that a sensor fault.
                    if inp.torque_sensor[j] && regular {
                        let r = self.observe(j, m, dt);
                        if m.torque_saturated[j] {
                            self.ts_saturated_at[j] = Some(inp.at_us);
                        }
                        if let Some(us) = self.ts[j].feed(beyond(r, l.torque_bound), inp.at_us) {
                            if us == 0 {
                                // The residual passes the bound now: if the sensor read its
                                // range's end within the check's time before (the residual lags
                                // the sensor by the observer's time constant), the clipped
                                // reading is what the residual shows. A sensor that lies first
                                // and saturates later (a flipped sensor turning a torque loop
                                // unstable) is a lying sensor.
                                self.ts_saturated_first[j] = self.ts_saturated_at[j]
                                    .is_some_and(|t| t + self.ts_time_us >= inp.at_us);
                            }
                            if us >= self.ts_time_us {
                                trip(Trip {
                                    check: if self.ts_saturated_first[j] {
                                        Check::TorqueSensorSaturated
                                    } else {
                                        Check::TorqueSensor
                                    },
                                    joint: j,
                                    value: r,
                                    limit: l.torque_bound,
                                    for_ms: ms(us),
                                });
                            }
                        }
                    } else {
                        // Stale data or no sensor: the observer starts again from the next
                        // fresh sample.
                        self.obs[j] = Observer::default();
                        self.ts[j] = Since::default();
                        self.ts_saturated_at[j] = None;
                        self.ts_saturated_first[j] = false;
                    }
                }
            }
            Activity::Holding => {
                let at = *self.hold_at.get_or_insert(link_q);
                for j in 0..n {
                    let d = link_q[j] - at[j];
                    if let Some(us) = self.ss[j].feed(beyond(d, self.ss_window), inp.at_us) {
                        if us >= self.ss_time_us {
                            trip(Trip {
                                check: Check::Standstill,
                                joint: j,
                                value: d,
                                limit: self.ss_window,
                                for_ms: ms(us),
                            });
                        }
                    }
                    if let Some(limit) = outside(link_q[j], self.joints[j].position) {
                        trip(Trip {
                            check: Check::PositionLimit,
                            joint: j,
                            value: link_q[j],
                            limit,
                            for_ms: 0,
                        });
                    }
                }
            }
        }
        verdict
    }

    /// One step of joint `j`'s momentum observer, `dt` since the last (0: it starts here).
    ///
    /// p = B·θ̇ (θ̇ the backward difference, the mean over the last period), u = N·τm − f(θ̇)
    /// − τ the torque on the rotor as the motor side and the sensor see it, and
    /// r = K_O·(p − p₀ − ∫(u + r) dt): with a true sensor r ≈ 0 (friction the model lacks, noise
    /// averaged over 1/K_O); a sensor reading δ too much gives r → δ within a few 1/K_O. The input of
    /// the last two cycles are averaged: the difference quotient of this cycle is centred
    /// half a period back.
    fn observe(&mut self, j: usize, m: &Measured, dt: f64) -> f64 {
        let l = self.joints[j];
        let o = &mut self.obs[j];
        let theta = m.theta[j];
        let Some((prev_theta, prev_u)) = o.prev.filter(|_| dt > 0.0) else {
            *o = Observer {
                prev: Some((theta, 0.0)),
                ..Observer::default()
            };
            return 0.0;
        };
        let thetad = (theta - prev_theta) / dt;
        let friction = l.viscous * thetad + l.coulomb * (thetad / l.stribeck).tanh();
        let u = l.gear * m.tau_m[j] - friction - m.tau[j];
        let p = l.rotor_inertia * thetad;
        if o.started {
            // The velocity difference spans half of each of the last two periods, and a drive
            // samples its current for the TPDO before it takes the SYNC's new target: the
            // trapezoid of the two inputs is what acted over that span.
            o.integral += (0.5 * (prev_u + u) + o.r) * dt;
            o.r = self.ts_gain * (p - o.p0 - o.integral);
        } else {
            o.started = true;
            o.p0 = p;
            o.integral = 0.0;
            o.r = 0.0;
        }
        o.prev = Some((theta, u));
        if !o.r.is_finite() {
            return f64::INFINITY;
        }
        // ṗ = u + δ for a sensor reading δ too much: r → δ, the sensor's error.
        o.r
    }
}

/// |v| beyond `limit` (a non-finite value is beyond).
fn beyond(v: f64, limit: f64) -> bool {
    !v.is_finite() || v.abs() > limit
}

/// The bound `v` passed, if it lies outside `[lo, hi]` (a non-finite value passed `hi`).
fn outside(v: f64, [lo, hi]: [f64; 2]) -> Option<f64> {
    if v.is_nan() || v > hi {
        Some(hi)
    } else if v < lo {
        Some(lo)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> Config {
        Config::preset("ur5").unwrap()
    }

    struct Run {
        sup: Supervisor,
        cfg: Config,
        t: u64,
        meas: Measured,
        q: [f64; 6],
        qd: [f64; 6],
        q_ref: [f64; 6],
        targets: [f64; 6],
        sensor: [bool; 6],
    }

    impl Run {
        fn new() -> Self {
            let cfg = cfg();
            Self {
                sup: Supervisor::new(&cfg),
                cfg,
                t: 0,
                meas: Measured {
                    fresh: [true; 6],
                    ..Default::default()
                },
                q: [0.0; 6],
                qd: [0.0; 6],
                q_ref: [0.0; 6],
                targets: [0.0; 6],
                sensor: [true; 6],
            }
        }

        fn cycle(&mut self, activity: Activity) -> Verdict {
            self.t += 2000;
            self.sup.check(&Inputs {
                at_us: self.t,
                activity,
                meas: &self.meas,
                q: &self.q,
                qd: &self.qd,
                q_ref: &self.q_ref,
                targets: &self.targets,
                motor_targets: false,
                torque_sensor: self.sensor,
            })
        }

        /// Cycles until a trip (at most `n`).
        fn until_trip(&mut self, activity: Activity, n: usize) -> Option<(usize, Trip)> {
            (0..n).find_map(|i| match self.cycle(activity) {
                Verdict::Trip(t) => Some((i, t)),
                Verdict::Ok => None,
            })
        }

        /// A joint at rest holding a torque: sensor, spring and motor side agree.
        fn hold_torque(&mut self, j: usize, tau: f64) {
            let jc = &self.cfg.joints[j];
            self.meas.tau[j] = tau;
            self.meas.tau_m[j] = tau / jc.gear_ratio;
            self.meas.theta[j] = self.q[j] + tau / jc.stiffness;
        }
    }

    #[test]
    fn following_error_trips_after_its_time_not_before() {
        let mut r = Run::new();
        r.q_ref[2] = 0.6;
        // 20 ms at 2 ms per cycle: the 11th cycle beyond (10 periods) trips.
        let (i, t) = r.until_trip(Activity::Commanding, 100).unwrap();
        assert_eq!(i, 10);
        assert_eq!(t.check, Check::FollowingError);
        assert_eq!((t.joint, t.value, t.limit, t.for_ms), (2, 0.6, 0.5, 20));
        // A shorter excursion rides through.
        let mut r = Run::new();
        r.q_ref[1] = 0.6;
        for _ in 0..9 {
            assert_eq!(r.cycle(Activity::Commanding), Verdict::Ok);
        }
        r.q_ref[1] = 0.1;
        assert!(r.until_trip(Activity::Commanding, 200).is_none());
    }

    #[test]
    fn targets_and_link_angles_past_the_limits_trip_at_once() {
        let mut r = Run::new();
        r.targets[4] = 7.0;
        let (i, t) = r.until_trip(Activity::Commanding, 5).unwrap();
        assert_eq!(
            (i, t.check, t.joint, t.limit),
            (0, Check::TargetLimit, 4, std::f64::consts::TAU)
        );
        let mut r = Run::new();
        r.meas.theta[0] = -6.4;
        r.q[0] = -6.4;
        r.q_ref[0] = -6.4;
        r.targets[0] = -6.2;
        let (_, t) = r.until_trip(Activity::Commanding, 5).unwrap();
        assert_eq!((t.check, t.joint), (Check::PositionLimit, 0));
        assert!(t.limit < 0.0);
        let mut r = Run::new();
        r.targets[3] = f64::NAN;
        assert_eq!(
            r.until_trip(Activity::Commanding, 1).unwrap().1.check,
            Check::TargetLimit
        );
    }

    #[test]
    fn speed_over_the_limit_trips_once_filtered_and_timed() {
        let mut r = Run::new();
        let limit = r.cfg.joints[5].velocity_limit + r.cfg.safety.speed_tolerance_rad_s;
        // One spike is filtered away.
        r.qd[5] = 3.0 * limit;
        assert_eq!(r.cycle(Activity::Commanding), Verdict::Ok);
        r.qd[5] = 0.0;
        assert!(r.until_trip(Activity::Commanding, 100).is_none());
        // A sustained overspeed trips.
        r.qd[5] = -1.2 * limit;
        let (_, t) = r.until_trip(Activity::Commanding, 200).unwrap();
        assert_eq!((t.check, t.joint, t.limit), (Check::SpeedLimit, 5, limit));
        assert!(t.value < -limit && t.for_ms >= 10, "{t:?}");
        // Just under the limit never does.
        let mut r = Run::new();
        r.qd[5] = 0.99 * limit;
        assert!(r.until_trip(Activity::Commanding, 500).is_none());
    }

    #[test]
    fn a_true_sensor_passes_and_an_offset_or_flipped_one_trips() {
        let mut r = Run::new();
        r.hold_torque(1, 60.0);
        assert!(r.until_trip(Activity::Commanding, 500).is_none());
        assert!(r.sup.torque_residual()[1].abs() < 1e-6);
        // Offset by 20 N·m (bound 15 N·m on the 150 N·m joint).
        r.meas.tau[1] = 80.0;
        let (i, t) = r.until_trip(Activity::Commanding, 500).unwrap();
        assert_eq!((t.check, t.joint, t.limit), (Check::TorqueSensor, 1, 15.0));
        assert!(t.value > 15.0 && t.for_ms >= 20, "{t:?}");
        assert!(i < 100, "took {i} cycles");
        // Sign flipped.
        let mut r = Run::new();
        r.hold_torque(2, 30.0);
        assert!(r.until_trip(Activity::Commanding, 100).is_none());
        r.meas.tau[2] = -30.0;
        let (_, t) = r.until_trip(Activity::Commanding, 500).unwrap();
        assert_eq!((t.check, t.joint), (Check::TorqueSensor, 2));
        assert!(t.value < -15.0, "{t:?}");
        // Not supervised without the sensor flag.
        let mut r = Run::new();
        r.sensor = [false; 6];
        r.hold_torque(2, 30.0);
        r.meas.tau[2] = -30.0;
        assert!(r.until_trip(Activity::Commanding, 500).is_none());
    }

    /// A joint whose torque lies beyond the sensor's range: the sensor reads its full scale,
    /// the motor side the true torque; the fault names the sensor saturated, not lying.
    #[test]
    fn a_sensor_at_the_end_of_its_range_is_named_saturated() {
        let mut r = Run::new();
        r.hold_torque(1, 400.0);
        r.meas.tau[1] = 327.67;
        r.meas.torque_saturated[1] = true;
        let (_, t) = r.until_trip(Activity::Commanding, 500).unwrap();
        assert_eq!((t.check, t.joint), (Check::TorqueSensorSaturated, 1));
        assert!(t.value < -15.0, "{t:?}");
        // The same disagreement without the range's end is a sensor that lies.
        let mut r = Run::new();
        r.hold_torque(1, 100.0);
        r.meas.tau[1] = 27.67;
        let (_, t) = r.until_trip(Activity::Commanding, 500).unwrap();
        assert_eq!((t.check, t.joint), (Check::TorqueSensor, 1));
        // A sensor that lies first and reads its range's end only once the residual has
        // passed the bound (a lying sensor driving a loop unstable) is a lying sensor.
        let mut r = Run::new();
        r.hold_torque(1, 100.0);
        r.meas.tau[1] = 160.0;
        for _ in 0..8 {
            assert_eq!(r.cycle(Activity::Commanding), Verdict::Ok);
        }
        assert!(r.sup.torque_residual()[1] > 15.0);
        r.meas.torque_saturated[1] = true;
        let (_, t) = r.until_trip(Activity::Commanding, 500).unwrap();
        assert_eq!((t.check, t.joint), (Check::TorqueSensor, 1));
    }

    #[test]
    fn an_accelerating_rotor_is_explained_by_its_inertia() {
        // The rotor of joint 2 accelerates at 5 rad/s² from a motor torque that also holds
        // 40 N·m against the spring: the sensor reads the 40, the observer stays near zero.
        let mut r = Run::new();
        let jc = r.cfg.joints[1].clone();
        let b = jc.reflected_inertia();
        let alpha = 5.0;
        let dt = 0.002;
        let mut theta = 0.0;
        let mut w = 0.0f64;
        let mut worst = 0.0f64;
        for _ in 0..300 {
            let fr = jc.viscous_friction * w + jc.coulomb_friction * (w / 0.01).tanh();
            r.meas.tau[1] = 40.0;
            r.meas.tau_m[1] = (40.0 + b * alpha + fr) / jc.gear_ratio;
            r.meas.theta[1] = theta;
            r.q[1] = theta - 40.0 / jc.stiffness;
            r.q_ref[1] = r.q[1];
            r.targets[1] = r.q[1];
            r.qd[1] = 0.0;
            assert_eq!(r.cycle(Activity::Commanding), Verdict::Ok);
            worst = worst.max(r.sup.torque_residual()[1].abs());
            theta += w * dt + 0.5 * alpha * dt * dt;
            w += alpha * dt;
        }
        assert!(worst < 2.0, "residual up to {worst} N·m");
    }

    #[test]
    fn a_held_arm_that_drifts_trips_standstill() {
        let mut r = Run::new();
        r.hold_torque(1, 60.0);
        assert!(r.until_trip(Activity::Holding, 50).is_none());
        r.meas.theta[1] += 0.04;
        assert!(r.until_trip(Activity::Holding, 50).is_none());
        r.meas.theta[1] += 0.02;
        let (i, t) = r.until_trip(Activity::Holding, 50).unwrap();
        assert_eq!(
            (t.check, t.joint, t.limit, i),
            (Check::Standstill, 1, 0.05, 10)
        );
        // The anchor is where the hold began: a new hold starts from here.
        r.cycle(Activity::Idle);
        assert!(r.until_trip(Activity::Holding, 50).is_none());
    }
}
