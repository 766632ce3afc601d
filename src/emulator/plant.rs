//! The emulated arm: one coupled rigid-body model with six elastic joints, six motors and
//! their current loops. Pure and deterministic: it only moves when told to [`ArmPlant::step`].
//!
//! Per joint i (link side, θ is the motor angle divided by the gear ratio N):
//!
//! ```text
//! links:  M(q) q̈ + C(q,q̇) q̇ + g(q) = τ + τext          (coupled, from model::Dynamics)
//! spring: τ = K (θ − q) + D (θ̇ − q̇)
//! motor:  B θ̈ + τ = N·τm − F(θ̇),  B = N²·Jm
//! friction (stick-slip, the default):
//!         slipping: F = sgn(θ̇)·(fc + (fs − fc)·e^(−(θ̇/vs)²)) + bv θ̇
//!         stuck:    θ̇ = 0 while |N·τm − τ| ≤ fs (static friction holds the rotor)
//! current: T_i · i̇sq = sat(i_cmd, ±i_max) − isq,      τm = 1.5·np·Ψf·isq (MotorLaw)
//! ```
//!
//! The current loop of a real FOC drive has a bandwidth of a few kHz; it is modelled as a
//! first-order lag with [`CURRENT_LOOP_TIME_CONSTANT`] = 0.3 ms (a 530 Hz corner: slow enough
//! to be felt by a 4 kHz torque loop, as it is on real drives, fast against the 15–60 Hz
//! joint modes).
//!
//! ## Friction
//! [`FrictionModel::StickSlip`] (default) is Stribeck friction with a true stick phase, handled
//! per step outside the RK4 stages, so nothing smooths it: at the start of each step a stuck
//! rotor stays stuck (θ̇ = 0, held like a brake) unless the torque driving it,
//! |N·τm − K(θ − q) + D·q̇|, exceeds the static friction fs, and then slips in that direction; a
//! slipping rotor's friction keeps the sign of its velocity for the whole step; a rotor whose
//! velocity crosses zero within a step is stopped there and is stuck at the next. fs and the
//! Stribeck velocity vs come from the joint's `static_friction` (default 1.3·fc) and
//! `stribeck_velocity` (default 0.01 rad/s, link side). [`FrictionModel::Smooth`] is a smooth
//! model, fc·tanh(θ̇/0.01 rad/s): near standstill it is a ~fc/0.01 ≈ 100 N·m·s/rad damper,
//! kept only to reproduce figures measured on it.
//!
//! A braked joint holds its motor angle: θ is frozen and θ̇ = 0 while the link swings on the
//! spring. A clamped link (tests only: a link bolted to the bench) has q̇ = q̈ = 0; the other
//! links then move under the reduced mass matrix, which is exactly what a rigid clamp does.
//!
//! Two integrators, both classic RK4 with a fixed step ([`Solver`]):
//! - [`Solver::Reference`]: every stage evaluates the full coupled model (mass matrix, RNEA
//!   bias, Cholesky solve), so it is a true 4th-order method and conserves the energy of the
//!   undamped arm to better than 1e-6 over 10 s (see tests). The emulator uses it with 50 µs
//!   steps.
//! - [`Solver::Multirate`]: splits the model by time scale. The stiff part — springs, rotors,
//!   friction, current loops, the link accelerations they cause — is integrated every step;
//!   the rigid-body terms, which change only as fast as the arm moves (M(q) and its Cholesky
//!   factor, the bias C(q,q̇)q̇ + g(q)), are refreshed every `refresh_us` and the bias is
//!   extrapolated linearly in between. The current lag, linear with a command held over the
//!   step, is integrated exactly. Over one 1 ms refresh the arm moves ≤ 3 mrad at the
//!   velocity limit, so the frozen inertia is off by ~1e-3 relative and the extrapolated bias
//!   by second order; tests bound the difference from the reference on the closed loop.
//!   It costs ~1/15 of the reference per simulated second, which is what lets the emulator
//!   run in real time under instruction-set emulation (the vcan guest).
//!
//! The fastest modes of the shipped UR5 (linearised at the comfortable pose) are the flange
//! spinning on joint 6's spring, −2631 ± 8486i 1/s, and the current lags, −3333 1/s: RK4 at
//! h = 125 µs puts them at |λh| ≤ 1.1, well inside its stability region.

use crate::config::Config;
use crate::model::dynamics::Dynamics;
use crate::model::motor::MotorLaw;
use nalgebra::{Matrix6, Vector6};

/// Current-loop time constant (first-order lag from current command to isq), s.
pub const CURRENT_LOOP_TIME_CONSTANT: f64 = 0.3e-3;

/// Velocity below which Coulomb friction is smoothed (tanh(v/v_eps)), rad/s link side. Small
/// against any motion that matters, large enough that the smoothed friction is not stiff for
/// a 50 µs RK4 step (fc / (v_eps·B) ≈ 300 1/s ≪ 1/h).
pub const COULOMB_V_EPS: f64 = 0.01;

/// Default static (breakaway) friction as a multiple of the Coulomb friction.
pub const STATIC_FRICTION_RATIO: f64 = 1.3;
/// Default Stribeck velocity, rad/s link side.
pub const STRIBECK_VELOCITY: f64 = 0.01;

/// The friction model of the motor side (module docs, "Friction").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum FrictionModel {
    /// Stribeck friction with a stick phase (static friction holds a stopped rotor).
    #[default]
    StickSlip,
    /// Tanh-smoothed Coulomb friction (acts as a damper near standstill), kept to reproduce
    /// figures measured on it.
    Smooth,
}

/// How [`ArmPlant::step`] integrates (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Solver {
    /// The full coupled model at every RK4 stage.
    #[default]
    Reference,
    /// The stiff joint subsystem every step, the rigid-body terms every `refresh_us`.
    Multirate {
        /// Rigid-body refresh interval, µs.
        refresh_us: u32,
    },
}

impl Solver {
    /// The multirate solver the emulator uses for real-time runs: 1 ms refresh.
    pub const FAST: Solver = Solver::Multirate { refresh_us: 1000 };

    /// The RK4 step this solver is run with, µs (the emulator's sub-step).
    pub fn substep_us(self) -> u64 {
        match self {
            Solver::Reference => 50,
            Solver::Multirate { .. } => 125,
        }
    }
}

impl std::str::FromStr for Solver {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "reference" => Ok(Solver::Reference),
            "fast" => Ok(Solver::FAST),
            _ => Err(format!(
                "unknown plant solver {s:?} (expected \"reference\" or \"fast\")"
            )),
        }
    }
}

/// The rigid-body terms the multirate solver holds between refreshes.
#[derive(Debug, Clone)]
struct Frozen {
    /// M(q)⁻¹ at the refresh (clamped rows and columns replaced by identity): one 6×6
    /// product per stage instead of two triangular solves.
    minv: Matrix6<f64>,
    /// Bias C(q,q̇)q̇ + g(q) at the refresh.
    bias: Vector6<f64>,
    /// Its rate of change, from the previous refresh (zero after a discontinuity).
    rate: Vector6<f64>,
    /// Plant time of the refresh, s.
    t0: f64,
}

/// Constant parameters of one joint (link-side units, SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantJoint {
    /// Motor law (kt, N).
    pub motor: MotorLaw,
    /// Stiffness K, N·m/rad.
    pub stiffness: f64,
    /// Spring damping D, N·m·s/rad.
    pub spring_damping: f64,
    /// Reflected rotor inertia B = N²·Jm, kg·m².
    pub rotor_inertia: f64,
    /// Viscous friction, N·m·s/rad.
    pub viscous: f64,
    /// Coulomb friction, N·m.
    pub coulomb: f64,
    /// Static (breakaway) friction, N·m.
    pub static_friction: f64,
    /// Stribeck velocity, rad/s.
    pub stribeck_velocity: f64,
    /// Peak current, A.
    pub max_current: f64,
}

impl PlantJoint {
    /// From one joint of the configuration.
    pub fn of_joint(j: &crate::config::Joint) -> Self {
        Self {
            motor: MotorLaw::of_joint(j),
            stiffness: j.stiffness,
            spring_damping: j.spring_damping,
            rotor_inertia: j.reflected_inertia(),
            viscous: j.viscous_friction,
            coulomb: j.coulomb_friction,
            static_friction: j
                .static_friction
                .unwrap_or(STATIC_FRICTION_RATIO * j.coulomb_friction),
            stribeck_velocity: j.stribeck_velocity.unwrap_or(STRIBECK_VELOCITY),
            max_current: j.max_current,
        }
    }
}

/// The integrated state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantState {
    /// Link angles q, rad.
    pub q: [f64; 6],
    /// Link velocities q̇, rad/s.
    pub qd: [f64; 6],
    /// Motor angles divided by N, θ, rad.
    pub theta: [f64; 6],
    /// Motor velocities divided by N, θ̇, rad/s.
    pub thetad: [f64; 6],
    /// q-axis currents, A.
    pub isq: [f64; 6],
}

/// The coupled arm with its drives' power stages.
#[derive(Debug, Clone)]
pub struct ArmPlant {
    dynamics: Dynamics,
    joints: [PlantJoint; 6],
    state: PlantState,
    i_cmd: [f64; 6],
    brake: [bool; 6],
    clamp: [bool; 6],
    tau_ext: [f64; 6],
    current_tc: f64,
    time: f64,
    solver: Solver,
    frozen: Option<Frozen>,
    /// (h, T, e^(−h/2T), e^(−h/T)) of the last multirate step: exp is costly where the
    /// emulator runs under instruction-set emulation.
    decay: (f64, f64, f64, f64),
    /// Reference solver: factorise M(q) at every RK4 stage instead of once per step at the
    /// midpoint (tests compare the two).
    exact_stages: bool,
    friction: FrictionModel,
    /// Stick-slip: rotors held by static friction this step.
    stuck: [bool; 6],
    /// Stick-slip: the sign the friction of a slipping rotor has this step.
    slip_dir: [f64; 6],
}

type X = [f64; 30];

/// Motor-side friction at θ̇, N·m (link side), of a joint that is not stuck. Smooth: viscous
/// plus tanh-smoothed Coulomb (tanh is 1 to within 4e-9 beyond |x| = 10 and is skipped there:
/// it is the costliest call of a step under instruction-set emulation). Stick-slip: viscous
/// plus the Stribeck curve with the sign `dir` fixed for the step.
#[inline]
fn friction(j: &PlantJoint, model: FrictionModel, dir: f64, thetad: f64) -> f64 {
    match model {
        FrictionModel::Smooth => {
            let x = thetad / COULOMB_V_EPS;
            let s = if x.abs() > 10.0 { x.signum() } else { x.tanh() };
            j.viscous * thetad + j.coulomb * s
        }
        FrictionModel::StickSlip => {
            let v = thetad / j.stribeck_velocity.max(1e-9);
            let stribeck = if v.abs() > 6.0 {
                0.0
            } else {
                (j.static_friction - j.coulomb) * (-v * v).exp()
            };
            j.viscous * thetad + dir * (j.coulomb + stribeck)
        }
    }
}

/// LDLᵀ factorisation of a symmetric positive definite 6×6 matrix (its lower triangle is
/// read), unrolled: no square roots, six divisions.
#[derive(Debug, Clone, Copy)]
pub struct Ldlt {
    l: [[f64; 6]; 6],
    dinv: [f64; 6],
}

impl Ldlt {
    /// `None` if M is not positive definite (what nalgebra's Cholesky reports).
    #[inline]
    pub fn new(m: &Matrix6<f64>) -> Option<Self> {
        let mut l = [[0.0f64; 6]; 6];
        let mut dd = [0.0f64; 6];
        let mut dinv = [0.0f64; 6];
        for j in 0..6 {
            // w_k = L_jk d_k for k < j.
            let mut w = [0.0f64; 6];
            let mut d = m[(j, j)];
            for k in 0..j {
                w[k] = l[j][k] * dd[k];
                d -= l[j][k] * w[k];
            }
            if d.is_nan() || d <= 0.0 {
                return None;
            }
            dd[j] = d;
            dinv[j] = 1.0 / d;
            for i in j + 1..6 {
                let mut v = m[(i, j)];
                for k in 0..j {
                    v -= l[i][k] * w[k];
                }
                l[i][j] = v * dinv[j];
            }
        }
        Some(Self { l, dinv })
    }

    /// x with M x = b.
    #[inline]
    pub fn solve(&self, b: &[f64; 6]) -> [f64; 6] {
        let l = &self.l;
        let mut y = *b;
        for i in 1..6 {
            for k in 0..i {
                y[i] -= l[i][k] * y[k];
            }
        }
        for i in 0..6 {
            y[i] *= self.dinv[i];
        }
        for i in (0..5).rev() {
            for k in i + 1..6 {
                y[i] -= l[k][i] * y[k];
            }
        }
        y
    }
}

/// Solves M x = b for a symmetric positive definite 6×6 M; `None` if it is not.
#[inline]
pub fn solve_spd(m: &Matrix6<f64>, b: &[f64; 6]) -> Option<[f64; 6]> {
    Ldlt::new(m).map(|f| f.solve(b))
}

fn pack(s: &PlantState) -> X {
    let mut x = [0.0; 30];
    x[0..6].copy_from_slice(&s.q);
    x[6..12].copy_from_slice(&s.qd);
    x[12..18].copy_from_slice(&s.theta);
    x[18..24].copy_from_slice(&s.thetad);
    x[24..30].copy_from_slice(&s.isq);
    x
}

fn unpack(x: &X) -> PlantState {
    let a = |o: usize| -> [f64; 6] { std::array::from_fn(|i| x[o + i]) };
    PlantState {
        q: a(0),
        qd: a(6),
        theta: a(12),
        thetad: a(18),
        isq: a(24),
    }
}

impl ArmPlant {
    /// The arm of `cfg`, at rest at q = 0 in static equilibrium (springs pre-loaded by
    /// gravity), brakes engaged, no current.
    pub fn new(cfg: &Config) -> Self {
        let joints = std::array::from_fn(|i| PlantJoint::of_joint(&cfg.joints[i]));
        let mut p = Self {
            dynamics: Dynamics::from_config(cfg),
            joints,
            state: PlantState::default(),
            i_cmd: [0.0; 6],
            brake: [true; 6],
            clamp: [false; 6],
            tau_ext: [0.0; 6],
            current_tc: CURRENT_LOOP_TIME_CONSTANT,
            time: 0.0,
            solver: Solver::Reference,
            frozen: None,
            decay: (0.0, 0.0, 1.0, 1.0),
            exact_stages: false,
            friction: FrictionModel::default(),
            stuck: [false; 6],
            slip_dir: [0.0; 6],
        };
        p.settle_at(&[0.0; 6]);
        p
    }

    /// Puts the arm at rest at link angles `q` with each spring carrying its gravity torque
    /// (θ = q + g(q)/K), so that nothing moves until a torque changes.
    pub fn settle_at(&mut self, q: &[f64; 6]) {
        let g = self.dynamics.gravity_torque(q);
        let mut s = PlantState {
            q: *q,
            ..PlantState::default()
        };
        for i in 0..6 {
            s.theta[i] = q[i] + g[i] / self.joints[i].stiffness;
        }
        self.state = s;
        self.frozen = None;
    }

    /// Replaces the whole state (tests, scenario set-up).
    pub fn set_state(&mut self, s: PlantState) {
        self.state = s;
        self.frozen = None;
        for i in 0..6 {
            if self.brake[i] {
                self.state.thetad[i] = 0.0;
            }
            if self.clamp[i] {
                self.state.qd[i] = 0.0;
            }
        }
    }

    /// The state.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// The rigid-body model in use.
    pub fn dynamics(&self) -> &Dynamics {
        &self.dynamics
    }

    /// Replaces the rigid-body model (e.g. with a payload, or without gravity).
    pub fn set_dynamics(&mut self, d: Dynamics) {
        self.dynamics = d;
        self.frozen = None;
    }

    /// Joint parameters.
    pub fn joint(&self, i: usize) -> &PlantJoint {
        &self.joints[i]
    }

    /// Changes one joint's parameters (tests: friction off, damping off…).
    pub fn set_joint(&mut self, i: usize, p: PlantJoint) {
        self.joints[i] = p;
    }

    /// The integrator in use.
    pub fn solver(&self) -> Solver {
        self.solver
    }

    /// Chooses the integrator (takes effect at the next step).
    pub fn set_solver(&mut self, solver: Solver) {
        self.solver = solver;
        self.frozen = None;
    }

    /// Simulated time, s (sum of all steps).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Sets the current command of joint i (A); the power stage saturates it at ±max_current.
    pub fn set_current_command(&mut self, i: usize, amps: f64) {
        self.i_cmd[i] = amps;
    }

    /// The current command of joint i as given (before saturation).
    pub fn current_command(&self, i: usize) -> f64 {
        self.i_cmd[i]
    }

    /// Engages (true) or releases the holding brake of joint i. Engaging stops the motor at
    /// once (an ideal brake).
    pub fn set_brake(&mut self, i: usize, engaged: bool) {
        self.brake[i] = engaged;
        if engaged {
            self.state.thetad[i] = 0.0;
        }
    }

    /// Whether joint i's brake is engaged.
    pub fn brake(&self, i: usize) -> bool {
        self.brake[i]
    }

    /// Clamps link i to the bench (q̇ = 0 from now on) or frees it.
    pub fn set_clamp(&mut self, i: usize, clamped: bool) {
        self.clamp[i] = clamped;
        self.frozen = None;
        if clamped {
            self.state.qd[i] = 0.0;
        }
    }

    /// External link torques τext, N·m (held until changed).
    pub fn set_external_torque(&mut self, tau: [f64; 6]) {
        self.tau_ext = tau;
    }

    /// Overrides the current-loop time constant, s (0 = ideal current source).
    pub fn set_current_time_constant(&mut self, tc: f64) {
        self.current_tc = tc.max(0.0);
    }

    /// Joint (spring) torques τ = K(θ − q) + D(θ̇ − q̇), N·m: what a joint-torque sensor
    /// measures.
    pub fn joint_torque(&self) -> [f64; 6] {
        let s = &self.state;
        std::array::from_fn(|i| {
            let j = &self.joints[i];
            j.stiffness * (s.theta[i] - s.q[i]) + j.spring_damping * (s.thetad[i] - s.qd[i])
        })
    }

    /// Motor torques τm = kt·isq, N·m (motor side).
    pub fn motor_torque(&self) -> [f64; 6] {
        std::array::from_fn(|i| self.joints[i].motor.motor_torque(self.state.isq[i]))
    }

    /// Total energy: link kinetic + gravity potential + rotor kinetic + spring potential, J.
    /// Constant for the unforced arm without friction and damping.
    pub fn energy(&self) -> f64 {
        let s = &self.state;
        let mut e =
            self.dynamics.kinetic_energy(&s.q, &s.qd) + self.dynamics.potential_energy(&s.q);
        for i in 0..6 {
            let j = &self.joints[i];
            let d = s.theta[i] - s.q[i];
            e += 0.5 * j.rotor_inertia * s.thetad[i] * s.thetad[i] + 0.5 * j.stiffness * d * d;
        }
        e
    }

    /// The state derivative, with the mass matrix factorised at this state's q (`inertia`
    /// `None`) or the given factorisation.
    fn derivative(&self, x: &X, inertia: Option<Option<&Ldlt>>) -> X {
        let mut dx = [0.0; 30];
        let q: [f64; 6] = std::array::from_fn(|i| x[i]);
        let qd: [f64; 6] = std::array::from_fn(|i| x[6 + i]);
        let bias = self.dynamics.rnea(&q, &qd, &[0.0; 6]);
        let mut rhs = [0.0; 6];
        for i in 0..6 {
            let j = &self.joints[i];
            let (th, thd, isq) = (x[12 + i], x[18 + i], x[24 + i]);
            let tau = j.stiffness * (th - q[i]) + j.spring_damping * (thd - qd[i]);
            // Motor side.
            dx[12 + i] = thd;
            dx[18 + i] = if self.brake[i] || self.stuck[i] {
                0.0
            } else {
                let fric = friction(j, self.friction, self.slip_dir[i], thd);
                (j.motor.link_torque_from_current(isq) - tau - fric) / j.rotor_inertia
            };
            // Current loop.
            let cmd = self.i_cmd[i].clamp(-j.max_current, j.max_current);
            dx[24 + i] = if self.current_tc > 0.0 {
                (cmd - isq) / self.current_tc
            } else {
                0.0
            };
            rhs[i] = tau + self.tau_ext[i] - bias[i];
            dx[i] = qd[i];
        }
        for i in 0..6 {
            if self.clamp[i] {
                rhs[i] = 0.0;
                dx[i] = 0.0;
            }
        }
        let qdd = match inertia {
            Some(f) => f.map_or([0.0; 6], |f| f.solve(&rhs)),
            None => solve_spd(&self.clamped_mass_matrix(&q), &rhs).unwrap_or([0.0; 6]),
        };
        dx[6..12].copy_from_slice(&qdd);
        dx
    }

    /// Advances by one RK4 step of `h` seconds with the current commands, brakes, clamps and
    /// external torques held.
    pub fn step(&mut self, h: f64) {
        self.stick_or_slip();
        match self.solver {
            Solver::Reference => self.step_reference(h),
            Solver::Multirate { refresh_us } => {
                self.step_multirate(h, f64::from(refresh_us) * 1e-6)
            }
        }
        self.stop_crossings();
        self.time += h;
    }

    /// The friction model in use.
    pub fn friction_model(&self) -> FrictionModel {
        self.friction
    }

    /// Chooses the friction model (module docs, "Friction").
    pub fn set_friction_model(&mut self, m: FrictionModel) {
        self.friction = m;
        self.stuck = [false; 6];
    }

    /// Which rotors static friction holds (stick-slip model).
    pub fn stuck(&self) -> [bool; 6] {
        self.stuck
    }

    fn sticks(&self, i: usize) -> bool {
        self.friction == FrictionModel::StickSlip
            && self.joints[i].static_friction > 0.0
            && !self.brake[i]
    }

    /// Start of a step: which rotors stay stuck, which break away, and the friction sign of
    /// each slipping rotor for this step.
    fn stick_or_slip(&mut self) {
        for i in 0..6 {
            if !self.sticks(i) {
                self.stuck[i] = false;
                continue;
            }
            let j = &self.joints[i];
            let s = &self.state;
            if !self.stuck[i] && s.thetad[i] != 0.0 {
                self.slip_dir[i] = s.thetad[i].signum();
                continue;
            }
            // At rest: the torque that would accelerate the rotor with θ̇ = 0.
            let spring = j.stiffness * (s.theta[i] - s.q[i]) - j.spring_damping * s.qd[i];
            let drive = j.motor.link_torque_from_current(s.isq[i]) - spring;
            if drive.abs() > j.static_friction {
                self.stuck[i] = false;
                self.slip_dir[i] = drive.signum();
            } else {
                self.stuck[i] = true;
                self.state.thetad[i] = 0.0;
            }
        }
    }

    /// End of a step: a slipping rotor whose velocity changed sign stops (and sticks).
    fn stop_crossings(&mut self) {
        for i in 0..6 {
            if self.sticks(i) && !self.stuck[i] && self.state.thetad[i] * self.slip_dir[i] <= 0.0 {
                self.state.thetad[i] = 0.0;
                self.stuck[i] = true;
            }
        }
    }

    fn step_reference(&mut self, h: f64) {
        if self.current_tc == 0.0 {
            for i in 0..6 {
                let j = &self.joints[i];
                self.state.isq[i] = self.i_cmd[i].clamp(-j.max_current, j.max_current);
            }
        }
        let x0 = pack(&self.state);
        let add = |a: &X, k: &X, f: f64| -> X { std::array::from_fn(|i| a[i] + f * k[i]) };
        // The mass matrix once per step, at the midpoint q0 + h/2·q̇0 (stage 2's q exactly,
        // stage 3's to O(h²)); see the module docs for why that keeps the step accurate.
        let mid: [f64; 6] = std::array::from_fn(|i| x0[i] + 0.5 * h * x0[6 + i]);
        let fac = if self.exact_stages {
            None
        } else {
            Some(Ldlt::new(&self.clamped_mass_matrix(&mid)))
        };
        let inertia = fac.as_ref().map(Option::as_ref);
        let k1 = self.derivative(&x0, inertia);
        let k2 = self.derivative(&add(&x0, &k1, 0.5 * h), inertia);
        let k3 = self.derivative(&add(&x0, &k2, 0.5 * h), inertia);
        let k4 = self.derivative(&add(&x0, &k3, h), inertia);
        let x1: X =
            std::array::from_fn(|i| x0[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        self.state = unpack(&x1);
    }

    /// M(q) with every clamped link's row and column replaced by the identity's: a clamped
    /// link has q̈ = 0, so it drops out of the solve (with its right-hand side zeroed).
    fn clamped_mass_matrix(&self, q: &[f64; 6]) -> Matrix6<f64> {
        let mut m: Matrix6<f64> = self.dynamics.mass_matrix(q);
        for i in 0..6 {
            if self.clamp[i] {
                for k in 0..6 {
                    m[(i, k)] = 0.0;
                    m[(k, i)] = 0.0;
                }
                m[(i, i)] = 1.0;
            }
        }
        m
    }

    /// Re-evaluates the rigid-body terms at the present state.
    fn refresh(&mut self) {
        let s = &self.state;
        let m = self.clamped_mass_matrix(&s.q);
        let bias = Vector6::from(self.dynamics.rnea(&s.q, &s.qd, &[0.0; 6]));
        let rate = match &self.frozen {
            Some(f) if self.time > f.t0 => (bias - f.bias) / (self.time - f.t0),
            _ => Vector6::zeros(),
        };
        // M(q) is positive definite for every q of a serial arm; a failure means a broken
        // model, which the reference solver would also meet. Fall back to the identity so the
        // step stays finite, as the reference does with a zero acceleration.
        let minv = m.cholesky().map_or_else(Matrix6::identity, |c| c.inverse());
        self.frozen = Some(Frozen {
            minv,
            bias,
            rate,
            t0: self.time,
        });
    }

    fn step_multirate(&mut self, h: f64, refresh: f64) {
        let due = match &self.frozen {
            None => true,
            // Half a step of slack so float round-off in the time sum cannot skip a refresh.
            Some(f) => self.time - f.t0 >= refresh - 0.5 * h,
        };
        if due {
            self.refresh();
        }
        // Exact current lag with the command held: i(t) = c + (i0 − c)·e^(−t/T).
        let cmd: [f64; 6] = std::array::from_fn(|i| {
            let j = &self.joints[i];
            self.i_cmd[i].clamp(-j.max_current, j.max_current)
        });
        if self.decay.0 != h || self.decay.1 != self.current_tc {
            let e = |t: f64| {
                if self.current_tc == 0.0 {
                    0.0
                } else {
                    (-t / self.current_tc).exp()
                }
            };
            self.decay = (h, self.current_tc, e(0.5 * h), e(h));
        }
        let fr = self.frozen.as_ref().expect("refreshed above");
        let lag = |a: f64| -> [f64; 6] {
            std::array::from_fn(|i| cmd[i] + (self.state.isq[i] - cmd[i]) * a)
        };
        let i0 = if self.current_tc == 0.0 {
            cmd
        } else {
            self.state.isq
        };
        let (ih, i1) = (lag(self.decay.2), lag(self.decay.3));
        let t = self.time - fr.t0;
        type Y = [f64; 24];
        let x0 = pack(&self.state);
        let y0: Y = std::array::from_fn(|i| x0[i]);
        let f = |y: &Y, tt: f64, isq: &[f64; 6]| -> Y {
            let mut dy = [0.0; 24];
            let mut rhs = Vector6::zeros();
            for i in 0..6 {
                let j = &self.joints[i];
                let (q, qd, th, thd) = (y[i], y[6 + i], y[12 + i], y[18 + i]);
                let tau = j.stiffness * (th - q) + j.spring_damping * (thd - qd);
                dy[12 + i] = thd;
                dy[18 + i] = if self.brake[i] || self.stuck[i] {
                    0.0
                } else {
                    (j.motor.link_torque_from_current(isq[i])
                        - tau
                        - friction(j, self.friction, self.slip_dir[i], thd))
                        / j.rotor_inertia
                };
                if self.clamp[i] {
                    rhs[i] = 0.0;
                } else {
                    rhs[i] = tau + self.tau_ext[i] - (fr.bias[i] + fr.rate[i] * tt);
                    dy[i] = qd;
                }
            }
            let qdd = fr.minv * rhs;
            for i in 0..6 {
                dy[6 + i] = if self.clamp[i] { 0.0 } else { qdd[i] };
            }
            dy
        };
        let add = |a: &Y, k: &Y, s: f64| -> Y { std::array::from_fn(|i| a[i] + s * k[i]) };
        let k1 = f(&y0, t, &i0);
        let k2 = f(&add(&y0, &k1, 0.5 * h), t + 0.5 * h, &ih);
        let k3 = f(&add(&y0, &k2, 0.5 * h), t + 0.5 * h, &ih);
        let k4 = f(&add(&y0, &k3, h), t + h, &i1);
        let y1: Y =
            std::array::from_fn(|i| y0[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        let s = &mut self.state;
        s.q.copy_from_slice(&y1[0..6]);
        s.qd.copy_from_slice(&y1[6..12]);
        s.theta.copy_from_slice(&y1[12..18]);
        s.thetad.copy_from_slice(&y1[18..24]);
        s.isq = i1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ur5() -> ArmPlant {
        ArmPlant::new(&Config::preset("ur5").unwrap())
    }

    fn lossless(p: &mut ArmPlant) {
        for i in 0..6 {
            let mut j = *p.joint(i);
            j.viscous = 0.0;
            j.coulomb = 0.0;
            j.static_friction = 0.0;
            j.spring_damping = 0.0;
            p.set_joint(i, j);
        }
    }

    #[test]
    fn ldlt_solve_matches_cholesky() {
        let d = Dynamics::from_config(&Config::preset("ur5").unwrap());
        let m = d.mass_matrix(&[0.3, -1.0, 1.2, -0.5, 0.7, 0.1]);
        let b = [1.0, -2.0, 0.5, 0.25, -0.125, 3.0];
        let x = solve_spd(&m, &b).unwrap();
        let y = m.cholesky().unwrap().solve(&Vector6::from(b));
        for i in 0..6 {
            assert!((x[i] - y[i]).abs() < 1e-12 * (1.0 + y[i].abs()), "{i}");
        }
        let mut bad = m;
        bad[(3, 3)] = -1.0;
        assert!(solve_spd(&bad, &b).is_none());
    }

    #[test]
    fn settled_arm_stays_put_with_brakes() {
        let mut p = ur5();
        let q = [0.3, -1.0, 1.2, -0.5, 0.7, 0.1];
        p.settle_at(&q);
        for _ in 0..2000 {
            p.step(50e-6);
        }
        for i in 0..6 {
            assert!((p.state().q[i] - q[i]).abs() < 1e-9, "{i}");
        }
    }

    #[test]
    fn current_lag_is_first_order() {
        let mut p = ur5();
        p.set_brake(0, false);
        p.set_clamp(0, true);
        p.set_current_command(0, 2.0);
        let t = CURRENT_LOOP_TIME_CONSTANT;
        let n = (t / 50e-6).round() as usize;
        for _ in 0..n {
            p.step(50e-6);
        }
        let expect = 2.0 * (1.0 - (-1.0f64).exp());
        assert!(
            (p.state().isq[0] - expect).abs() < 1e-4,
            "{}",
            p.state().isq[0]
        );
        // Saturation at max_current.
        p.set_current_command(0, 1e3);
        for _ in 0..400 {
            p.step(50e-6);
        }
        assert!((p.state().isq[0] - p.joint(0).max_current).abs() < 1e-6);
    }

    /// An open-loop shake of every joint from the comfortable pose: sinusoidal currents with
    /// different frequencies, brakes released, friction on.
    fn shake(solver: Solver, h: f64, seconds: f64) -> Vec<PlantState> {
        let mut p = ur5();
        p.set_solver(solver);
        p.settle_at(&crate::control::trajectory::COMFORTABLE_POSE);
        let g = p
            .dynamics()
            .gravity_torque(&crate::control::trajectory::COMFORTABLE_POSE);
        for i in 0..6 {
            p.set_brake(i, false);
        }
        let n = (seconds / h).round() as usize;
        let mut out = Vec::new();
        for k in 0..n {
            let t = k as f64 * h;
            // Commands change every 250 µs, as a drive's torque loop changes them.
            let tick = (t / 250e-6).floor() * 250e-6;
            for i in 0..6 {
                let law = p.joint(i).motor;
                let amp = [5.0, 5.0, 2.0, 0.5, 0.5, 0.2][i];
                let f = 1.0 + i as f64 * 0.7;
                let tau = g[i] + amp * (std::f64::consts::TAU * f * tick).sin();
                p.set_current_command(i, law.current_for_link_torque(tau));
            }
            p.step(h);
            if (k + 1) % ((1e-3 / h).round() as usize) == 0 {
                out.push(*p.state());
            }
        }
        out
    }

    #[test]
    fn multirate_solver_follows_the_reference() {
        let r = shake(Solver::Reference, 50e-6, 1.0);
        let m = shake(Solver::FAST, Solver::FAST.substep_us() as f64 * 1e-6, 1.0);
        assert_eq!(r.len(), m.len());
        let (mut dq, mut dtau, mut span) = (0.0f64, 0.0f64, 0.0f64);
        let p = ur5();
        for (a, b) in r.iter().zip(&m) {
            for i in 0..6 {
                dq = dq.max((a.q[i] - b.q[i]).abs());
                let k = p.joint(i).stiffness;
                dtau = dtau.max((k * ((a.theta[i] - a.q[i]) - (b.theta[i] - b.q[i]))).abs());
                span = span.max((a.q[i] - r[0].q[i]).abs());
            }
        }
        // The shake moves the joints by ~0.4 rad open loop (where errors only accumulate).
        // Measured: 7.6 µrad and 0.001 N·m apart after 1 s (the reference at 25 µs is 0.5 µrad
        // from itself at 50 µs); the torque sensors resolve 0.01 N·m.
        assert!(span > 0.1, "the shake must move the arm: {span}");
        assert!(dq < 2e-5, "link angles differ by {dq} rad");
        assert!(dtau < 0.01, "spring torques differ by {dtau} N·m");
    }

    #[test]
    fn midpoint_inertia_follows_every_stage_factorisation() {
        // The reference solver with M factorised once per step against M at every stage: the
        // same open-loop shake, 1 s.
        let run = |exact: bool| {
            let mut p = ur5();
            p.exact_stages = exact;
            p.settle_at(&crate::control::trajectory::COMFORTABLE_POSE);
            for i in 0..6 {
                p.set_brake(i, false);
            }
            let mut s = *p.state();
            s.qd = [0.5, -0.3, 0.4, 1.0, -0.8, 1.5];
            s.thetad = s.qd;
            p.set_state(s);
            for k in 0..20_000 {
                let t = k as f64 * 50e-6;
                for i in 0..6 {
                    let amp = [5.0, 5.0, 2.0, 0.5, 0.5, 0.2][i];
                    p.set_current_command(i, amp * (6.0 * t + i as f64).sin());
                }
                p.step(50e-6);
            }
            *p.state()
        };
        let (a, b) = (run(false), run(true));
        let (mut span, mut dq, mut dqd) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..6 {
            span = span.max((a.q[i] - crate::control::trajectory::COMFORTABLE_POSE[i]).abs());
            dq = dq.max((a.q[i] - b.q[i]).abs());
            dqd = dqd.max((a.qd[i] - b.qd[i]).abs());
        }
        eprintln!("midpoint inertia: moved {span} rad, differs by {dq:e} rad, {dqd:e} rad/s");
        // Measured: 1e-8 rad after a 1 s, multi-radian open-loop swing, where differences only
        // accumulate; the reference at 50 µs is ~5e-7 rad from itself at 25 µs.
        assert!(span > 0.1, "the arm must move: {span}");
        assert!(dq < 1e-7, "link angles differ by {dq} rad");
        assert!(dqd < 1e-5, "link velocities differ by {dqd} rad/s");
    }

    #[test]
    fn multirate_current_lag_is_exact() {
        let mut p = ur5();
        p.set_solver(Solver::FAST);
        p.set_brake(0, false);
        p.set_clamp(0, true);
        p.set_current_command(0, 2.0);
        for _ in 0..4 {
            p.step(75e-6);
        }
        let expect = 2.0 * (1.0 - (-1.0f64).exp());
        assert!(
            (p.state().isq[0] - expect).abs() < 1e-12,
            "{}",
            p.state().isq[0]
        );
    }

    #[test]
    fn multirate_settled_arm_stays_put_with_brakes() {
        let mut p = ur5();
        p.set_solver(Solver::FAST);
        let q = [0.3, -1.0, 1.2, -0.5, 0.7, 0.1];
        p.settle_at(&q);
        for _ in 0..800 {
            p.step(125e-6);
        }
        for i in 0..6 {
            assert!((p.state().q[i] - q[i]).abs() < 1e-9, "{i}");
        }
    }

    #[test]
    fn energy_bookkeeping_includes_springs_and_rotors() {
        let mut p = ur5();
        lossless(&mut p);
        let e0 = p.energy();
        let mut s = *p.state();
        s.theta[1] += 0.001;
        p.set_state(s);
        let k = p.joint(1).stiffness;
        let d = s.theta[1] - s.q[1];
        let d0 = d - 0.001;
        assert!((p.energy() - e0 - 0.5 * k * (d * d - d0 * d0)).abs() < 1e-9);
    }
}
