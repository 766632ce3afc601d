//! Tracking metrics, evaluated like the paper (Fig. 4–7) and DLR: RMS and max link tracking
//! error, RMS Cartesian error, residual error and torque ripple after the path stops, peak
//! current; and an instability detector for the gain tuner.
//!
//! Definitions (all samples are the per-cycle measurements against the reference of that cycle):
//! - `rms_tracking_error_rad`: √(mean over samples and the six joints of (q_d − q)²).
//! - `max_tracking_error_rad`: max over samples and joints of |q_d − q|.
//! - `rms_cartesian_error_m`: √(mean over samples of |p(q_d) − p(q)|²), p the tool position by FK.
//! - `residual_error_rad`: as the RMS tracking error, over the samples in
//!   [t_stop, t_stop + 0.5 s], t_stop the time the path comes to rest.
//! - `residual_torque_ripple_nm`: √(mean over the same window and the six joints of
//!   (τ − trailing 50 ms moving mean of τ)²); the moving mean's history starts 50 ms before
//!   t_stop, so every window sample has a full average.
//! - `peak_current_a`: max over samples and joints of |isq|.
//!
//! Windows with no samples report 0.

use crate::control::{JointMeasurements, Reference};
use crate::model::{Arm, Joints};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Length of the residual window after the stop, s.
pub const RESIDUAL_WINDOW_S: f64 = 0.5;
/// Length of the moving mean the torque ripple is measured against, s.
pub const RIPPLE_MEAN_WINDOW_S: f64 = 0.05;

/// The result of one run, with exactly the JSON keys the tuner and the reports use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingResult {
    /// RMS link tracking error over all joints, rad.
    pub rms_tracking_error_rad: f64,
    /// Max link tracking error over all joints, rad.
    pub max_tracking_error_rad: f64,
    /// RMS tool position error, m.
    pub rms_cartesian_error_m: f64,
    /// RMS link error in the 0.5 s after the path stops, rad.
    pub residual_error_rad: f64,
    /// RMS of joint torque minus its 50 ms moving mean in the same window, N·m.
    pub residual_torque_ripple_nm: f64,
    /// Peak q-axis current, A.
    pub peak_current_a: f64,
}

/// Accumulates [`TrackingResult`] cycle by cycle.
#[derive(Debug, Clone)]
pub struct Metrics {
    arm: Arm,
    stop_time: f64,
    n: usize,
    sum_e2: f64,
    max_e: f64,
    sum_c2: f64,
    res_n: usize,
    res_sum_e2: f64,
    history: VecDeque<(f64, Joints)>,
    hist_sum: Joints,
    rip_n: usize,
    rip_sum2: f64,
    peak_current: f64,
}

impl Metrics {
    /// Metrics for a path that comes to rest at `stop_time` (s, same clock as `record`'s `t`).
    pub fn new(arm: &Arm, stop_time: f64) -> Self {
        Self {
            arm: arm.clone(),
            stop_time,
            n: 0,
            sum_e2: 0.0,
            max_e: 0.0,
            sum_c2: 0.0,
            res_n: 0,
            res_sum_e2: 0.0,
            history: VecDeque::new(),
            hist_sum: [0.0; 6],
            rip_n: 0,
            rip_sum2: 0.0,
            peak_current: 0.0,
        }
    }

    /// Adds one cycle.
    pub fn record(&mut self, t: f64, reference: &Reference, meas: &JointMeasurements) {
        let mut e2 = 0.0;
        for i in 0..6 {
            let e = reference.q[i] - meas.q[i];
            e2 += e * e;
            // NaN must win the max (f64::max would drop it).
            if e.is_nan() || e.abs() > self.max_e {
                self.max_e = e.abs();
            }
            let c = meas.current[i].abs();
            if c.is_nan() || c > self.peak_current {
                self.peak_current = c;
            }
        }
        self.n += 1;
        self.sum_e2 += e2;
        let dp = self.arm.fk(&reference.q).translation - self.arm.fk(&meas.q).translation;
        self.sum_c2 += dp.norm_squared();

        let in_window = t >= self.stop_time && t <= self.stop_time + RESIDUAL_WINDOW_S;
        if in_window {
            self.res_n += 1;
            self.res_sum_e2 += e2;
        }
        if t >= self.stop_time - RIPPLE_MEAN_WINDOW_S && t <= self.stop_time + RESIDUAL_WINDOW_S {
            self.history.push_back((t, meas.tau));
            for i in 0..6 {
                self.hist_sum[i] += meas.tau[i];
            }
            while let Some(&(t0, tau0)) = self.history.front() {
                if t0 > t - RIPPLE_MEAN_WINDOW_S {
                    break;
                }
                for i in 0..6 {
                    self.hist_sum[i] -= tau0[i];
                }
                self.history.pop_front();
            }
            if in_window {
                let len = self.history.len() as f64;
                for i in 0..6 {
                    let d = meas.tau[i] - self.hist_sum[i] / len;
                    self.rip_sum2 += d * d;
                }
                self.rip_n += 1;
            }
        }
    }

    /// Number of cycles recorded.
    pub fn samples(&self) -> usize {
        self.n
    }

    /// The metrics so far.
    pub fn result(&self) -> TrackingResult {
        let rms = |s: f64, n: usize| if n == 0 { 0.0 } else { (s / n as f64).sqrt() };
        TrackingResult {
            rms_tracking_error_rad: rms(self.sum_e2, 6 * self.n),
            max_tracking_error_rad: self.max_e,
            rms_cartesian_error_m: rms(self.sum_c2, self.n),
            residual_error_rad: rms(self.res_sum_e2, 6 * self.res_n),
            residual_torque_ripple_nm: rms(self.rip_sum2, 6 * self.rip_n),
            peak_current_a: self.peak_current,
        }
    }
}

/// Why a run was declared unstable.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, thiserror::Error)]
pub enum Instability {
    /// A measurement or reference turned NaN/infinite.
    #[error("non-finite state at t = {t:.4} s")]
    NonFinite {
        /// Time, s.
        t: f64,
    },
    /// The link error exceeded the bound.
    #[error("link error {error:.4} rad exceeds the bound {bound} rad at t = {t:.4} s")]
    ErrorBound {
        /// Time, s.
        t: f64,
        /// |q_d − q| max over joints, rad.
        error: f64,
        /// The bound, rad.
        bound: f64,
    },
    /// The envelope of the link error or of the torque oscillation kept growing.
    #[error("{signal} envelope grew {ratio:.2}x per {window} s window for {count} windows, at t = {t:.4} s")]
    Growing {
        /// Time, s.
        t: f64,
        /// "link error" or "torque oscillation".
        signal: &'static str,
        /// Last window-to-window ratio.
        ratio: f64,
        /// Window length, s.
        window: f64,
        /// Consecutive growing windows.
        count: usize,
    },
}

#[derive(Debug, Clone)]
struct Envelope {
    floor: f64,
    cur_max: f64,
    prev_max: Option<f64>,
    growing: usize,
    last_ratio: f64,
}

impl Envelope {
    fn new(floor: f64) -> Self {
        Self {
            floor,
            cur_max: 0.0,
            prev_max: None,
            growing: 0,
            last_ratio: 0.0,
        }
    }

    fn close_window(&mut self, growth: f64) {
        if let Some(p) = self.prev_max {
            let ratio = self.cur_max / p.max(1e-300);
            self.last_ratio = ratio;
            if ratio >= growth && self.cur_max > self.floor {
                self.growing += 1;
            } else {
                self.growing = 0;
            }
        }
        self.prev_max = Some(self.cur_max);
        self.cur_max = 0.0;
    }
}

/// Declares a closed-loop run unstable: NaN, link error above a bound, or the envelope of the
/// link error or of the joint-torque oscillation (τ minus a 10 Hz low-pass of itself, which
/// catches a diverging torque mode while the link still looks quiet) growing by `growth` in each
/// of `windows` consecutive windows. Latches the first reason.
#[derive(Debug, Clone)]
pub struct InstabilityDetector {
    /// Link-error bound, rad.
    pub bound_rad: f64,
    /// Envelope window, s.
    pub window_s: f64,
    /// Window-to-window growth factor that counts as growing.
    pub growth: f64,
    /// Consecutive growing windows that trip the detector.
    pub windows: usize,
    window_start: Option<f64>,
    err: Envelope,
    osc: Envelope,
    tau_lp: Option<Joints>,
    last_t: f64,
    tripped: Option<Instability>,
}

impl Default for InstabilityDetector {
    /// Bound 0.5 rad; windows of 0.1 s; growth 1.5× in 3 consecutive windows, above 1e-4 rad of
    /// link error or 1 N·m of torque oscillation.
    fn default() -> Self {
        Self::new(0.5, 0.1, 1.5, 3)
    }
}

impl InstabilityDetector {
    /// A detector with explicit thresholds.
    pub fn new(bound_rad: f64, window_s: f64, growth: f64, windows: usize) -> Self {
        Self {
            bound_rad,
            window_s,
            growth,
            windows,
            window_start: None,
            err: Envelope::new(1e-4),
            osc: Envelope::new(1.0),
            tau_lp: None,
            last_t: 0.0,
            tripped: None,
        }
    }

    /// The latched reason, if tripped.
    pub fn tripped(&self) -> Option<Instability> {
        self.tripped
    }

    /// Feeds one cycle; returns the reason once the run is unstable (and every later call).
    pub fn update(
        &mut self,
        t: f64,
        reference: &Reference,
        meas: &JointMeasurements,
    ) -> Option<Instability> {
        if self.tripped.is_some() {
            return self.tripped;
        }
        if !meas.is_finite() || !reference.is_finite() || !t.is_finite() {
            self.tripped = Some(Instability::NonFinite { t });
            return self.tripped;
        }
        let dt = (t - self.last_t).max(0.0);
        self.last_t = t;
        let mut e_max: f64 = 0.0;
        for i in 0..6 {
            e_max = e_max.max((reference.q[i] - meas.q[i]).abs());
        }
        if e_max > self.bound_rad {
            self.tripped = Some(Instability::ErrorBound {
                t,
                error: e_max,
                bound: self.bound_rad,
            });
            return self.tripped;
        }
        let alpha = 1.0 - (-std::f64::consts::TAU * 10.0 * dt).exp();
        let lp = self.tau_lp.get_or_insert(meas.tau);
        let mut osc: f64 = 0.0;
        for i in 0..6 {
            lp[i] += alpha * (meas.tau[i] - lp[i]);
            osc = osc.max((meas.tau[i] - lp[i]).abs());
        }
        self.err.cur_max = self.err.cur_max.max(e_max);
        self.osc.cur_max = self.osc.cur_max.max(osc);
        let start = *self.window_start.get_or_insert(t);
        if t - start >= self.window_s {
            self.window_start = Some(t);
            for (env, signal) in [
                (&mut self.err, "link error"),
                (&mut self.osc, "torque oscillation"),
            ] {
                env.close_window(self.growth);
                if env.growing >= self.windows {
                    self.tripped = Some(Instability::Growing {
                        t,
                        signal,
                        ratio: env.last_ratio,
                        window: self.window_s,
                        count: env.growing,
                    });
                    return self.tripped;
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn arm() -> Arm {
        Arm::from_config(&Config::preset("ur5").unwrap())
    }

    const Q0: Joints = crate::control::trajectory::COMFORTABLE_POSE;

    fn meas(q: Joints, tau: Joints, current: f64) -> JointMeasurements {
        JointMeasurements {
            q,
            tau,
            current: [current; 6],
            ..Default::default()
        }
    }

    #[test]
    fn json_keys_are_exact() {
        let m = Metrics::new(&arm(), 1.0);
        let v = serde_json::to_value(m.result()).unwrap();
        let mut keys: Vec<_> = v.as_object().unwrap().keys().cloned().collect();
        keys.sort();
        assert_eq!(
            keys,
            [
                "max_tracking_error_rad",
                "peak_current_a",
                "residual_error_rad",
                "residual_torque_ripple_nm",
                "rms_cartesian_error_m",
                "rms_tracking_error_rad"
            ]
        );
    }

    #[test]
    fn constant_error_gives_known_values() {
        let a = arm();
        let mut m = Metrics::new(&a, 1.0);
        let r = Reference::hold(Q0);
        let mut q = Q0;
        q[1] += 0.006; // one joint off by 6 mrad
        for k in 0..1000 {
            let t = k as f64 * 0.002;
            let cur = if k == 10 { -7.5 } else { 1.0 };
            m.record(t, &r, &meas(q, [5.0; 6], cur));
        }
        let res = m.result();
        // RMS over six joints of (0.006, 0, 0, 0, 0, 0) = 0.006/√6.
        assert!((res.rms_tracking_error_rad - 0.006 / 6f64.sqrt()).abs() < 1e-12);
        assert!((res.max_tracking_error_rad - 0.006).abs() < 1e-12);
        assert!((res.residual_error_rad - 0.006 / 6f64.sqrt()).abs() < 1e-12);
        let want = (a.fk(&Q0).translation - a.fk(&q).translation).norm();
        assert!((res.rms_cartesian_error_m - want).abs() < 1e-12);
        // Constant torque: no ripple.
        assert!(res.residual_torque_ripple_nm.abs() < 1e-12);
        assert_eq!(res.peak_current_a, 7.5);
    }

    #[test]
    fn ripple_measures_oscillation_after_stop_only() {
        let mut m = Metrics::new(&arm(), 1.0);
        let r = Reference::hold(Q0);
        for k in 0..1500 {
            let t = k as f64 * 0.001;
            // A 100 Hz, 2 N·m oscillation on every joint: its 50 ms mean (5 periods) is ≈ 0, so
            // the ripple is its RMS, 2/√2. Before the stop a large slow torque does not count.
            let slow = if t < 0.9 { 100.0 * t } else { 0.0 };
            let tau = [slow + 2.0 * (std::f64::consts::TAU * 100.0 * t).sin(); 6];
            m.record(t, &r, &meas(Q0, tau, 0.0));
        }
        let rip = m.result().residual_torque_ripple_nm;
        assert!((rip - 2.0 / 2f64.sqrt()).abs() < 0.02, "{rip}");
        assert_eq!(m.result().residual_error_rad, 0.0);
    }

    #[test]
    fn detector_trips_on_nan_bound_and_growth_not_on_decay() {
        let r = Reference::hold(Q0);
        let mut d = InstabilityDetector::default();
        let mut bad = meas(Q0, [0.0; 6], 0.0);
        bad.qd[2] = f64::NAN;
        assert!(matches!(
            d.update(0.0, &r, &bad),
            Some(Instability::NonFinite { .. })
        ));

        let mut d = InstabilityDetector::default();
        let mut q = Q0;
        q[0] += 0.6;
        assert!(matches!(
            d.update(0.0, &r, &meas(q, [0.0; 6], 0.0)),
            Some(Instability::ErrorBound { .. })
        ));

        // A growing 20 Hz oscillation of the link error: e = 1e-3·exp(3t)·sin(2π·20t).
        let run = |rate: f64| {
            let mut d = InstabilityDetector::default();
            for k in 0..1000 {
                let t = k as f64 * 0.002;
                let mut q = Q0;
                q[1] += 1e-3 * (rate * t).exp() * (std::f64::consts::TAU * 20.0 * t).sin();
                if let Some(i) = d.update(t, &r, &meas(q, [0.0; 6], 0.0)) {
                    return Some(i);
                }
            }
            None
        };
        assert!(matches!(run(5.0), Some(Instability::Growing { .. })));
        assert_eq!(run(-3.0), None);
        assert_eq!(run(0.0), None);
    }

    #[test]
    fn detector_catches_torque_mode_growth() {
        let r = Reference::hold(Q0);
        let mut d = InstabilityDetector::default();
        let mut hit = None;
        for k in 0..1000 {
            let t = k as f64 * 0.002;
            let tau = [2.0 * (6.0 * t).exp() * (std::f64::consts::TAU * 50.0 * t).sin(); 6];
            hit = hit.or(d.update(t, &r, &meas(Q0, tau, 0.0)));
        }
        assert!(
            matches!(
                hit,
                Some(Instability::Growing {
                    signal: "torque oscillation",
                    ..
                })
            ),
            "{hit:?}"
        );
    }
}
