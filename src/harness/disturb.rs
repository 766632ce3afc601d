//! What the plant of a simulation does that the controller is not told about: sensor noise,
//! the friction model, a payload at the flange, a torque pulse at the flange during the run.
//! Self-contained so that `sim` only passes it through.
//!
//! - **Noise** (on by default, [`DATASHEET_NOISE`]): the joint-torque sensor gets Gaussian noise
//!   of 0.05 N·m (≈ 0.02–0.05 % of the full scale of a UR5 joint's strain-gauge sensor, before
//!   its 0.01 N·m quantisation), the motor encoder 0.5 counts (before its 17-bit quantisation).
//!   Currents are not fed back by any controller and carry no noise.
//! - **Payload**: a point mass at the flange (`com` in the flange frame) in the emulated plant
//!   only; the controllers keep the configuration's (empty) payload.
//! - **Impulse**: a torque about base-frame axes at the flange, `τ = Jᵀ(q)·[0; T]` on the joints,
//!   switched on at the first bus cycle at or after `at_s` (time since the path started) for
//!   `duration_s` (rounded to whole bus cycles). The report gives the peak deviation after its
//!   start (largest joint error) and the settling time to 0.1 mrad (last sample above it).

use crate::config::Config;
use crate::emulator::plant::FrictionModel;
use crate::emulator::{Emulator, Noise};
use crate::model::{Arm, Dynamics, Joints};
use serde::Serialize;

/// The default sensor noise (module docs).
pub const DATASHEET_NOISE: Noise = Noise {
    seed: 1,
    torque_std: 0.05,
    encoder_std: 0.5,
};

/// Settling band of the impulse response, rad.
pub const SETTLE_BAND_RAD: f64 = 1e-4;

/// A torque pulse at the flange.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Impulse {
    /// Torque about the base frame's x, y, z axes, N·m.
    pub torque_nm: [f64; 3],
    /// Start, s after the path started.
    pub at_s: f64,
    /// Length, s.
    pub duration_s: f64,
}

/// Plant-side settings of one simulation (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct PlantSettings {
    /// Sensor noise; `None`: quantisation only.
    pub noise: Option<Noise>,
    /// Friction model of the emulated motors.
    pub friction: FrictionModel,
    /// Payload mass at the flange, kg, and its centre of mass in the flange frame, m.
    pub payload: Option<(f64, [f64; 3])>,
    /// A torque pulse at the flange.
    pub impulse: Option<Impulse>,
}

impl Default for PlantSettings {
    fn default() -> Self {
        Self {
            noise: Some(DATASHEET_NOISE),
            friction: FrictionModel::default(),
            payload: None,
            impulse: None,
        }
    }
}

impl PlantSettings {
    /// Ideal sensors, otherwise the defaults (`--noise off`).
    pub fn without_noise(mut self) -> Self {
        self.noise = None;
        self
    }
}

/// The response to the impulse.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ImpulseReport {
    /// Largest joint error from the pulse's start on, rad.
    pub peak_deviation_rad: f64,
    /// Time from the pulse's start to the last sample with a joint error above 0.1 mrad, s;
    /// `None` when the run ended still outside the band (within 0.1 s of its end).
    pub settling_time_s: Option<f64>,
    /// Largest joint error over the last 0.1 s of the run, rad.
    pub final_error_rad: f64,
}

/// Applies the settings to an emulator built for `cfg` and follows the impulse.
#[derive(Debug)]
pub struct Disturbances {
    settings: PlantSettings,
    arm: Arm,
    on: bool,
    done: bool,
    peak: f64,
    last_above: Option<f64>,
    last_t: f64,
    tail: Vec<(f64, f64)>,
}

impl Disturbances {
    /// Sets up `emu` (friction model, payload) for `settings`.
    pub fn new(cfg: &Config, settings: &PlantSettings, emu: &mut Emulator) -> Self {
        emu.plant_mut().set_friction_model(settings.friction);
        if let Some((m, com)) = settings.payload {
            let d = Dynamics::from_config(cfg).with_payload(cfg.payload.mass + m, com);
            emu.plant_mut().set_dynamics(d);
        }
        Self {
            settings: settings.clone(),
            arm: Arm::from_config(cfg),
            on: false,
            done: false,
            peak: 0.0,
            last_above: None,
            last_t: 0.0,
            tail: Vec::new(),
        }
    }

    /// One bus cycle: `t` s since the path started, the true link angles and the reference.
    pub fn cycle(&mut self, t: f64, q: &Joints, q_ref: &Joints, emu: &mut Emulator) {
        let Some(imp) = self.settings.impulse else {
            return;
        };
        if !self.on && !self.done && t >= imp.at_s {
            let j = self.arm.jacobian(q);
            let w = [
                0.0,
                0.0,
                0.0,
                imp.torque_nm[0],
                imp.torque_nm[1],
                imp.torque_nm[2],
            ];
            let tau: Joints = std::array::from_fn(|i| (0..6).map(|r| j[(r, i)] * w[r]).sum());
            emu.plant_mut().set_external_torque(tau);
            self.on = true;
        } else if self.on && t >= imp.at_s + imp.duration_s {
            emu.plant_mut().set_external_torque([0.0; 6]);
            self.on = false;
            self.done = true;
        }
        if t >= imp.at_s {
            let e = (0..6).map(|i| (q_ref[i] - q[i]).abs()).fold(0.0, f64::max);
            self.peak = self.peak.max(e);
            if e > SETTLE_BAND_RAD {
                self.last_above = Some(t);
            }
            self.last_t = t;
            self.tail.push((t, e));
        }
    }

    /// The impulse response, if there was an impulse and the run saw it.
    pub fn report(&self) -> Option<ImpulseReport> {
        let imp = self.settings.impulse?;
        if self.tail.is_empty() {
            return None;
        }
        let final_error = self
            .tail
            .iter()
            .filter(|(t, _)| *t >= self.last_t - 0.1)
            .map(|x| x.1)
            .fold(0.0, f64::max);
        Some(ImpulseReport {
            peak_deviation_rad: self.peak,
            settling_time_s: match self.last_above {
                None => Some(0.0),
                Some(t) if t < self.last_t - 0.1 => Some(t - imp.at_s),
                Some(_) => None,
            },
            final_error_rad: final_error,
        })
    }
}
