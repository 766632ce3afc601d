//! `urcan bench`: the criterion measurements, run in-process on random inputs so that anyone can
//! check a target machine in seconds. Each figure is the median over batches of the mean time per
//! call within a batch, in nanoseconds.

use crate::config::Config;
use crate::model::{ik, Arm, Dynamics, Joints, Pose};
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::hint::black_box;
use std::time::Instant;

/// Median nanoseconds per call of each measured operation.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Closed-form IK returning all solutions, UR5.
    pub ik_all_ns: f64,
    /// Forward kinematics to the flange.
    pub fk_ns: f64,
    /// Geometric Jacobian.
    pub jacobian_ns: f64,
    /// Recursive Newton–Euler inverse dynamics.
    pub rnea_ns: f64,
    /// Mass matrix by composite rigid bodies.
    pub mass_matrix_ns: f64,
}

/// Times `f` over `batches` batches of `per_batch` calls and returns the median ns per call.
pub fn median_ns(batches: usize, per_batch: usize, mut f: impl FnMut(usize)) -> f64 {
    // Warm-up.
    for k in 0..per_batch {
        f(k);
    }
    let mut samples: Vec<f64> = (0..batches)
        .map(|b| {
            let t = Instant::now();
            for k in 0..per_batch {
                f(b * per_batch + k);
            }
            t.elapsed().as_nanos() as f64 / per_batch as f64
        })
        .collect();
    samples.sort_by(|a, b| a.total_cmp(b));
    samples[samples.len() / 2]
}

/// Runs the model benchmarks on the UR5 preset.
pub fn run_model() -> BenchReport {
    let cfg = Config::preset("ur5").expect("shipped preset loads");
    let arm = Arm::from_config(&cfg);
    let dynm = Dynamics::from_config(&cfg);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    const N: usize = 1024;
    let q: Vec<Joints> = (0..N)
        .map(|_| std::array::from_fn(|_| rng.gen_range(-3.0..3.0)))
        .collect();
    let qd: Vec<Joints> = (0..N)
        .map(|_| std::array::from_fn(|_| rng.gen_range(-2.0..2.0)))
        .collect();
    let poses: Vec<Pose> = q.iter().map(|x| arm.fk(x)).collect();
    let (b, n) = (31, 20_000);
    BenchReport {
        ik_all_ns: median_ns(b, n / 4, |k| {
            black_box(ik::solve_all(&arm, black_box(&poses[k % N]), &qd[k % N]).ok());
        }),
        fk_ns: median_ns(b, n, |k| {
            black_box(arm.fk(black_box(&q[k % N])));
        }),
        jacobian_ns: median_ns(b, n, |k| {
            black_box(arm.jacobian(black_box(&q[k % N])));
        }),
        rnea_ns: median_ns(b, n, |k| {
            black_box(dynm.rnea(black_box(&q[k % N]), &qd[k % N], &qd[(k + 7) % N]));
        }),
        mass_matrix_ns: median_ns(b, n, |k| {
            black_box(dynm.mass_matrix(black_box(&q[k % N])));
        }),
    }
}

/// A master in Running state with the emulator that got it there, for the cycle benchmarks.
pub struct CycleRig {
    /// The master, Running, holding the pose.
    pub master: crate::bridge::master::Master,
    /// The emulated drives.
    pub emu: crate::emulator::Emulator,
    /// Bus time of the next SYNC, µs.
    pub now: crate::canopen::Monotonic,
    period: u64,
    tpdos: Vec<crate::canopen::CanFrame>,
    /// The master's output, reused every cycle.
    out: Vec<crate::canopen::CanFrame>,
}

impl CycleRig {
    /// Boots the closed loop (controller `kind`, hold) on the lock-step bus until Running.
    pub fn new(kind: crate::control::ControllerKind) -> Self {
        use crate::bridge::master::{Master, Phase};
        use crate::bridge::motion::Motion;
        use crate::control::Program;
        use crate::harness::lockstep::{Lockstep, Peer};
        let cfg = Config::preset("ur5").expect("shipped preset loads");
        let motion = Motion::new(&cfg, kind, Program::Hold);
        let mut master = Master::new(&cfg, Box::new(motion));
        let mut emu =
            crate::emulator::Emulator::new(&cfg, crate::emulator::EmulatorOptions::default());
        emu.plant_mut()
            .settle_at(&crate::control::trajectory::COMFORTABLE_POSE);
        let mut ls = Lockstep::new(2, false);
        let b = emu.power_on(crate::canopen::Monotonic::ZERO);
        ls.inject(1, &b);
        let s = master.start(crate::canopen::Monotonic::ZERO);
        ls.inject(0, &s);
        let mut t_end = crate::canopen::Monotonic::ZERO;
        while master.phase() != Phase::Running {
            t_end += 2000;
            assert!(
                t_end < crate::canopen::Monotonic::from_micros(5_000_000),
                "the rig did not reach Running: {:?}",
                master.fault()
            );
            let mut peers: [&mut dyn Peer; 2] = [&mut master, &mut emu];
            while ls.step(&mut peers, t_end) {}
        }
        let period = cfg.bus.sync_period_us as u64;
        // One cycle's TPDO1s, as the drives sent them.
        let mut tpdos = Vec::new();
        let sync = crate::canopen::CanFrame::new_unchecked(0x080, &[]);
        for f in emu.handle(&sync, ls.now()) {
            if (0x181..=0x1FF).contains(&f.id()) {
                tpdos.push(f);
            }
        }
        let now = master.next_deadline().unwrap_or(ls.now()).max(ls.now());
        Self {
            master,
            emu,
            now,
            period,
            tpdos,
            out: Vec::new(),
        }
    }

    /// One cycle of the master alone: SYNC out, six TPDO1 in, six RPDO1 out. Returns the RPDOs.
    pub fn cycle(&mut self) -> usize {
        // Poll until the SYNC of the next cycle goes out (heartbeats may be due first).
        let mut out = std::mem::take(&mut self.out);
        loop {
            out.clear();
            self.master.poll_into(self.now, &mut out);
            if out.iter().any(|f| f.id() == 0x080) {
                break;
            }
            self.now = self
                .master
                .next_deadline()
                .unwrap_or(self.now + self.period)
                .max(self.now);
        }
        out.clear();
        for f in &self.tpdos {
            self.master.handle_into(f, self.now + 300, &mut out);
        }
        let rpdos = out
            .iter()
            .filter(|f| (0x201..=0x27F).contains(&f.id()))
            .count();
        self.out = out;
        self.now += self.period;
        rpdos
    }
}

/// Controller step, master cycle and emulator SYNC costs (median ns).
#[derive(Debug, Clone, Serialize)]
pub struct CycleReport {
    /// One `sp` controller step for six joints (estimate → reference → command).
    pub controller_step_ns: f64,
    /// The master's whole cycle: SYNC, decode six TPDO1, estimator, controller, encode six RPDO1.
    pub cycle_compute_ns: f64,
    /// The emulator's SYNC handling: six drives' TPDOs, drive loops at 4 kHz, 2 ms of physics
    /// with the reference plant solver.
    pub emulator_sync_ns: f64,
    /// The same with the multirate plant solver (`--plant fast`).
    pub emulator_sync_fast_ns: f64,
    /// One cycle of the jog engine cruising on a Cartesian twist (`ReferenceSource::next`: IK,
    /// singularity measures with the Jacobian's condition number, every limit).
    pub jog_step_ns: f64,
}

/// A jog engine at the comfortable pose cruising at full speed on a base-frame twist (0.1 m/s
/// along x and y, 0.3 rad/s about z), for the `jog_step` benchmarks; `t_input` is the controller
/// time of its last input (pass it as `t` and the dead-man never fires).
pub fn cruising_jog() -> (crate::control::JogEngine, f64) {
    use crate::control::{
        JogEngine, JogFrame, JogInput, JogLimits, JointMeasurements, JointParams, Reference,
        ReferenceSource,
    };
    let cfg = Config::preset("ur5").expect("shipped preset loads");
    let params = JointParams::from_config(&cfg);
    let q0 = crate::control::trajectory::COMFORTABLE_POSE;
    let mut e = JogEngine::new(
        Arm::from_config(&cfg),
        &params,
        JogLimits::default(),
        &Reference::hold(q0),
    )
    .expect("comfortable pose is a valid start");
    let input = JogInput::Twist {
        linear: [0.1, 0.1, 0.0],
        angular: [0.0, 0.0, 0.3],
        frame: JogFrame::Base,
    };
    let dt = 0.002;
    let mut last = Reference::hold(q0);
    let mut t = 0.0;
    // 0.3 s: past the ramp, at full speed.
    for k in 0..150 {
        if k % 10 == 0 {
            e.input(input, t).expect("within the limits");
        }
        let m = JointMeasurements::at_rest(&last.q, &[0.0; 6], &params);
        last = e.next(t, dt, &last, &m);
        t += dt;
    }
    e.input(input, t).expect("within the limits");
    (e, t)
}

/// Runs the cycle benchmarks.
pub fn run_cycle() -> CycleReport {
    use crate::control::{Controller, ControllerKind, JointMeasurements, JointParams, Reference};
    let cfg = Config::preset("ur5").expect("shipped preset loads");
    let params = JointParams::from_config(&cfg);
    let mut ctl = Controller::new(
        ControllerKind::Sp,
        &cfg.control,
        &params,
        Dynamics::from_config(&cfg),
    );
    let q = crate::control::trajectory::COMFORTABLE_POSE;
    let g = Dynamics::from_config(&cfg).gravity_torque(&q);
    let m = JointMeasurements::at_rest(&q, &g, &params);
    let r = Reference::hold(q);
    let controller_step_ns = median_ns(31, 20_000, |_| {
        black_box(ctl.step(black_box(&m), &r, 0.002));
    });
    let mut rig = CycleRig::new(ControllerKind::Sp);
    let cycle_compute_ns = median_ns(31, 2_000, |_| {
        black_box(rig.cycle());
    });
    let sync = crate::canopen::CanFrame::new_unchecked(0x080, &[]);
    let mut t = rig.now;
    let mut out = Vec::with_capacity(64);
    let emulator_sync_ns = median_ns(11, 50, |_| {
        t += 2000;
        out.clear();
        rig.emu.handle_into(&sync, t, &mut out);
        black_box(out.len());
    });
    rig.emu
        .plant_mut()
        .set_solver(crate::emulator::Solver::FAST);
    let emulator_sync_fast_ns = median_ns(11, 200, |_| {
        t += 2000;
        out.clear();
        rig.emu.handle_into(&sync, t, &mut out);
        black_box(out.len());
    });
    let (template, t_jog) = cruising_jog();
    let mut jog = template.clone();
    let jog_step_ns = median_ns(31, 2_000, |k| {
        use crate::control::ReferenceSource;
        // Back to the cruising state every 500 cycles (1 s of jog), so that no limit is reached.
        if k % 500 == 0 {
            jog = template.clone();
        }
        let last = Reference::hold(jog.commanded_joints());
        let meas = JointMeasurements::at_rest(&last.q, &[0.0; 6], &params);
        black_box(jog.next(t_jog, 0.002, &last, black_box(&meas)));
    });
    CycleReport {
        controller_step_ns,
        cycle_compute_ns,
        emulator_sync_ns,
        emulator_sync_fast_ns,
        jog_step_ns,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cruising_jog_is_at_full_speed() {
        let (e, _) = cruising_jog();
        assert_eq!(e.status().speed_scale, 1.0);
        assert!(e.status().warnings.is_empty(), "{:?}", e.status().warnings);
    }

    #[test]
    fn rig_cycle_computes_six_rpdos() {
        let mut rig = CycleRig::new(crate::control::ControllerKind::Sp);
        for _ in 0..10 {
            assert_eq!(rig.cycle(), 6);
        }
        assert_eq!(rig.master.phase(), crate::bridge::master::Phase::Running);
    }
}

#[cfg(test)]
mod rig_health {
    #[test]
    fn rig_controller_is_not_faulted() {
        let mut rig = super::CycleRig::new(crate::control::ControllerKind::Sp);
        let _boot = rig.master.drain_events();
        for _ in 0..50 {
            rig.cycle();
        }
        for e in rig.master.drain_events() {
            assert!(!e.is_error(), "{e:?}");
        }
        assert!(rig.master.fault().is_none());
    }
}
