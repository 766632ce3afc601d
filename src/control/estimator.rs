//! Joint state from the cyclic TPDO measurements.
//!
//! Per joint the drive reports the motor angle θ (here already in link units, rotor angle / N),
//! the q-axis current isq and, with a joint-torque sensor, the spring torque τ. From them:
//! - link angle q = θ − τ/K (the spring deflection removed; docs/architecture.md, "CANopen
//!   map"). Without a torque sensor but with a link-side encoder, q is measured and
//!   τ = K(θ − q) instead;
//! - motor torque at the link τm = N·kt·isq ([`MotorLaw`](crate::model::motor::MotorLaw));
//! - q̇, θ̇, τ̇ by [`DiffFilter`]: a backward difference through a first-order low-pass.
//!
//! ## Why a low-passed backward difference
//! It is the simplest filter with a closed-form, plant-independent phase lag (which the tuner
//! and the stability analysis need), it has no overshoot on a step and it converges to the exact
//! slope of a ramp. An alpha-beta tracker has zero lag on ramps but peaks (it is second order)
//! and couples its two gains to one noise model; an observer over the plant model is the better
//! lever and belongs to later work (observers and prediction over the known delay are the
//! open levers).
//!
//! Phase lag relative to an ideal differentiator at 500 Hz sampling, computed with
//! [`DiffFilter::phase_lag_deg`] (the half-sample delay of the difference included):
//!
//! | cut-off | 5 Hz | 15 Hz | 30 Hz | 60 Hz |
//! |---|---|---|---|---|
//! | 150 Hz (q̇, θ̇ default) | 2.4° | 7.3° | 14.5° | 28.3° |
//! | 100 Hz (τ̇ default) | 3.2° | 9.6° | 18.9° | 35.4° |
//!
//! This comes on top of the 40–80° the bus period of delay already costs at the joint modes.
//!
//! ## First sample
//! The first sample only initialises the filters: every derivative is 0 there (not (x − 0)/dt),
//! so switching the estimator on does not produce a velocity spike.

use crate::control::{EstimatorConfig, JointMeasurements, JointParams};
use crate::model::Joints;
use std::f64::consts::TAU;

/// A backward difference through a first-order low-pass:
/// y_k = y_{k−1} + α·((x_k − x_{k−1})/dt − y_{k−1}), α = 1 − exp(−2π·fc·dt).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiffFilter {
    cutoff_hz: f64,
    prev: Option<f64>,
    y: f64,
}

impl DiffFilter {
    /// A filter with cut-off `cutoff_hz` (> 0), not yet initialised.
    pub fn new(cutoff_hz: f64) -> Self {
        Self {
            cutoff_hz,
            prev: None,
            y: 0.0,
        }
    }

    /// Feeds one sample taken `dt` s after the previous one; returns the filtered derivative.
    /// The first sample returns 0.
    pub fn update(&mut self, x: f64, dt: f64) -> f64 {
        match self.prev {
            None => {
                self.y = 0.0;
            }
            Some(p) => {
                let alpha = 1.0 - (-TAU * self.cutoff_hz * dt).exp();
                self.y += alpha * ((x - p) / dt - self.y);
            }
        }
        self.prev = Some(x);
        self.y
    }

    /// The current output.
    pub fn value(&self) -> f64 {
        self.y
    }

    /// Forgets the history (the next sample initialises again).
    pub fn reset(&mut self) {
        self.prev = None;
        self.y = 0.0;
    }

    /// Phase lag in degrees behind an ideal differentiator at frequency `f_hz`, sampling period
    /// `dt`: arg(jω) − arg(H(e^{jωdt})) for H(z) = α/(1 − (1−α)z⁻¹) · (1 − z⁻¹)/dt.
    pub fn phase_lag_deg(cutoff_hz: f64, dt: f64, f_hz: f64) -> f64 {
        let alpha = 1.0 - (-TAU * cutoff_hz * dt).exp();
        let w = TAU * f_hz * dt;
        // z⁻¹ = cos w − j sin w.
        let (zr, zi) = (w.cos(), -w.sin());
        // Numerator α(1 − z⁻¹), denominator 1 − (1−α)z⁻¹.
        let (nr, ni) = (alpha * (1.0 - zr), -alpha * zi);
        let (dr, di) = (1.0 - (1.0 - alpha) * zr, -(1.0 - alpha) * zi);
        let phase = ni.atan2(nr) - di.atan2(dr);
        (std::f64::consts::FRAC_PI_2 - phase).to_degrees()
    }
}

/// One cycle's raw measurements of the six joints, SI units, link side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawSample {
    /// Motor angle θ = rotor angle / N, rad.
    pub theta: Joints,
    /// q-axis current, A.
    pub current: Joints,
    /// Joint-torque sensor reading, N·m (None without a sensor).
    pub tau: Option<Joints>,
    /// Link-side encoder reading, rad (None without one).
    pub q_link: Option<Joints>,
}

/// Why a sample could not be used. The estimator's state is left as it was.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    /// A measurement is NaN or infinite.
    #[error("joint {joint}: {quantity} is not a finite number ({value})")]
    NonFinite {
        /// Joint number 1..=6.
        joint: usize,
        /// Which measurement.
        quantity: &'static str,
        /// The value.
        value: f64,
    },
    /// Neither a joint-torque sensor nor a link encoder: q and τ cannot be separated.
    #[error("no joint torque and no link angle measured: q = theta - tau/K needs one of them")]
    NoTorqueSource,
    /// The time step is not a positive finite number.
    #[error("time step {0} s is not a positive finite number")]
    BadTimeStep(f64),
}

/// Per-joint state estimator.
#[derive(Debug, Clone)]
pub struct Estimator {
    stiffness: Joints,
    motor: [crate::model::motor::MotorLaw; 6],
    q_f: [DiffFilter; 6],
    theta_f: [DiffFilter; 6],
    tau_f: [DiffFilter; 6],
    last: Option<JointMeasurements>,
}

impl Estimator {
    /// From the plant constants and the filter settings.
    pub fn new(params: &JointParams, cfg: &EstimatorConfig) -> Self {
        Self {
            stiffness: params.stiffness,
            motor: params.motor,
            q_f: [DiffFilter::new(cfg.velocity_cutoff_hz); 6],
            theta_f: [DiffFilter::new(cfg.velocity_cutoff_hz); 6],
            tau_f: [DiffFilter::new(cfg.torque_rate_cutoff_hz); 6],
            last: None,
        }
    }

    /// The last good estimate.
    pub fn last(&self) -> Option<&JointMeasurements> {
        self.last.as_ref()
    }

    /// Forgets the filter history (the next sample initialises without a spike).
    pub fn reset(&mut self) {
        for f in self
            .q_f
            .iter_mut()
            .chain(self.theta_f.iter_mut())
            .chain(self.tau_f.iter_mut())
        {
            f.reset();
        }
        self.last = None;
    }

    /// Processes one sample taken `dt` s after the previous one (ignored on the first).
    pub fn update(
        &mut self,
        raw: &RawSample,
        dt: f64,
    ) -> Result<JointMeasurements, EstimatorError> {
        if self.last.is_some() && !(dt.is_finite() && dt > 0.0) {
            return Err(EstimatorError::BadTimeStep(dt));
        }
        let finite = |q: &'static str, v: &Joints| -> Result<(), EstimatorError> {
            match v.iter().position(|x| !x.is_finite()) {
                Some(i) => Err(EstimatorError::NonFinite {
                    joint: i + 1,
                    quantity: q,
                    value: v[i],
                }),
                None => Ok(()),
            }
        };
        finite("motor angle", &raw.theta)?;
        finite("current", &raw.current)?;
        let (q, tau) = match (&raw.tau, &raw.q_link) {
            (Some(tau), q_link) => {
                finite("joint torque", tau)?;
                let q = match q_link {
                    // A link encoder, when present, measures q directly and better than the
                    // deflection estimate; the torque sensor still gives τ.
                    Some(q) => {
                        finite("link angle", q)?;
                        *q
                    }
                    None => std::array::from_fn(|i| raw.theta[i] - tau[i] / self.stiffness[i]),
                };
                (q, *tau)
            }
            (None, Some(q)) => {
                finite("link angle", q)?;
                let tau = std::array::from_fn(|i| self.stiffness[i] * (raw.theta[i] - q[i]));
                (*q, tau)
            }
            (None, None) => return Err(EstimatorError::NoTorqueSource),
        };
        let mut m = JointMeasurements {
            q,
            theta: raw.theta,
            tau,
            current: raw.current,
            ..Default::default()
        };
        for i in 0..6 {
            m.qd[i] = self.q_f[i].update(q[i], dt);
            m.theta_d[i] = self.theta_f[i].update(raw.theta[i], dt);
            m.tau_d[i] = self.tau_f[i].update(tau[i], dt);
            m.tau_m[i] = self.motor[i].link_torque_from_current(raw.current[i]);
        }
        self.last = Some(m);
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use proptest::prelude::*;

    fn est() -> (Estimator, JointParams) {
        let cfg = Config::preset("ur5").unwrap();
        let p = JointParams::from_config(&cfg);
        (Estimator::new(&p, &EstimatorConfig::default()), p)
    }

    fn sample(theta: Joints, tau: Joints) -> RawSample {
        RawSample {
            theta,
            current: [1.0; 6],
            tau: Some(tau),
            q_link: None,
        }
    }

    #[test]
    fn static_link_angle_is_exact() {
        let (mut e, p) = est();
        let theta = [0.1, -1.2, 1.3, -0.4, 0.5, 2.0];
        let tau = [10.0, -80.0, 40.0, 3.0, -2.0, 0.5];
        for _ in 0..10 {
            let m = e.update(&sample(theta, tau), 0.002).unwrap();
            for i in 0..6 {
                assert_eq!(m.q[i], theta[i] - tau[i] / p.stiffness[i]);
                assert_eq!(m.qd[i], 0.0);
                assert_eq!(m.tau_d[i], 0.0);
                assert_eq!(m.tau_m[i], p.motor[i].link_torque_from_current(1.0));
            }
        }
    }

    #[test]
    fn link_encoder_gives_torque() {
        let (mut e, p) = est();
        let q = [0.0; 6];
        let theta = [1e-3; 6];
        let m = e
            .update(
                &RawSample {
                    theta,
                    current: [0.0; 6],
                    tau: None,
                    q_link: Some(q),
                },
                0.002,
            )
            .unwrap();
        for i in 0..6 {
            assert!((m.tau[i] - p.stiffness[i] * 1e-3).abs() < 1e-9);
        }
        let mut e2 = e.clone();
        assert_eq!(
            e2.update(
                &RawSample {
                    theta,
                    current: [0.0; 6],
                    tau: None,
                    q_link: None
                },
                0.002
            ),
            Err(EstimatorError::NoTorqueSource)
        );
    }

    #[test]
    fn ramp_derivative_converges_without_first_sample_spike() {
        let (mut e, _) = est();
        let dt = 0.002;
        let slope = 0.7;
        let tau_slope = 50.0;
        // Start far from zero: a naive (x − 0)/dt would give a huge first derivative.
        for k in 0..200 {
            let t = k as f64 * dt;
            let th = 1.5 + slope * t;
            let tau = 20.0 + tau_slope * t;
            let m = e.update(&sample([th; 6], [tau; 6]), dt).unwrap();
            if k == 0 {
                assert_eq!(m.qd, [0.0; 6]);
                assert_eq!(m.theta_d, [0.0; 6]);
                assert_eq!(m.tau_d, [0.0; 6]);
            }
            // Never overshoots the slope (first-order, monotone).
            for i in 0..6 {
                assert!(m.theta_d[i] <= slope * (1.0 + 1e-12));
            }
            if k == 199 {
                for i in 0..6 {
                    assert!((m.theta_d[i] - slope).abs() < 1e-9, "{}", m.theta_d[i]);
                    assert!((m.tau_d[i] - tau_slope).abs() < 1e-6, "{}", m.tau_d[i]);
                    // q = θ − τ/K has slope 0.7 − 50/K.
                    let k_i = if i < 3 { 5e4 } else { 1.5e4 };
                    assert!((m.qd[i] - (slope - tau_slope / k_i)).abs() < 1e-9);
                }
            }
        }
    }

    #[test]
    fn non_finite_sample_is_rejected_and_state_kept() {
        let (mut e, _) = est();
        let good = sample([0.0; 6], [0.0; 6]);
        e.update(&good, 0.002).unwrap();
        let before = *e.last().unwrap();
        let mut bad = good;
        bad.theta[4] = f64::NAN;
        assert!(matches!(
            e.update(&bad, 0.002),
            Err(EstimatorError::NonFinite { joint: 5, .. })
        ));
        let mut bad = good;
        bad.tau = Some([0.0, 0.0, f64::INFINITY, 0.0, 0.0, 0.0]);
        assert!(e.update(&bad, 0.002).is_err());
        assert!(matches!(
            e.update(&good, 0.0),
            Err(EstimatorError::BadTimeStep(_))
        ));
        assert_eq!(*e.last().unwrap(), before);
        let m = e.update(&good, 0.002).unwrap();
        assert_eq!(m.qd, [0.0; 6]);
    }

    #[test]
    fn phase_lag_matches_documented_table() {
        let lag = |fc, f| DiffFilter::phase_lag_deg(fc, 0.002, f);
        assert!((lag(150.0, 15.0) - 7.3).abs() < 0.05);
        assert!((lag(150.0, 60.0) - 28.3).abs() < 0.05);
        assert!((lag(100.0, 60.0) - 35.4).abs() < 0.05);
        // Lag grows with frequency and vanishes towards DC.
        assert!(lag(150.0, 0.01) < 0.01);
        assert!(lag(150.0, 30.0) > lag(150.0, 15.0));
    }

    #[test]
    fn phase_lag_agrees_with_simulation() {
        // Feed a sine and compare the filtered derivative's phase with the true cosine.
        let (fc, dt, f) = (150.0, 0.002, 30.0);
        let mut d = DiffFilter::new(fc);
        let w = TAU * f;
        let (mut c, mut s) = (0.0, 0.0);
        let n = 5000;
        for k in 0..n {
            let t = k as f64 * dt;
            let y = d.update((w * t).sin(), dt);
            if k >= 1000 {
                // Project onto cos and sin of the ideal derivative's phase.
                c += y * (w * t).cos();
                s += y * (w * t).sin();
            }
        }
        // y ≈ A cos(wt − φ) ⇒ c ∝ cos φ, s ∝ sin φ.
        let lag = s.atan2(c).to_degrees();
        assert!(
            (lag - DiffFilter::phase_lag_deg(fc, dt, f)).abs() < 0.5,
            "{lag}"
        );
    }

    proptest! {
        #[test]
        fn finite_in_finite_out(
            th in proptest::array::uniform6(-10.0f64..10.0),
            tau in proptest::array::uniform6(-200.0f64..200.0),
            cur in proptest::array::uniform6(-20.0f64..20.0),
            dt in 1e-5f64..0.01,
            n in 1usize..20,
        ) {
            let (mut e, _) = est();
            for k in 0..n {
                let s = RawSample {
                    theta: th.map(|x| x + k as f64 * 1e-3),
                    current: cur,
                    tau: Some(tau),
                    q_link: None,
                };
                let m = e.update(&s, dt).unwrap();
                prop_assert!(m.is_finite());
            }
        }
    }
}
