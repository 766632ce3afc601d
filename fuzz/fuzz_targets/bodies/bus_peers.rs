// The body of the `bus_peers` fuzz target, shared with tests/fuzz_seeds.rs (which runs it over
// fuzz/seeds/bus_peers on the stable toolchain and checks that the seeds reach the cycle).
//
// The master and the six emulated drives are on one bus: what one sends the other receives, so
// the master boots the drives and runs the cycle, while the input's frames — a third device's,
// any COB-ID, any length — arrive at both in between. Each 11-byte chunk of the input is one
// frame: [time step in 10 µs][COB-ID, little-endian, 11 bits][up to 8 data bytes].
//
// Cost per input is what limits this target: a first version, with the reference solver's
// 50 µs RK4 step and up to 25.5 ms of bus time between frames (about 5 s of physics per input),
// ran 15 inputs/s. The drives here use the multirate solver (125 µs) and at most 2.55 ms pass
// between two frames — still more than the 1 ms SYNC period, and a few hundred frames reach
// the heartbeat time-outs. The config is parsed once per process; the master and the drives
// are built fresh for every input, so no input's result depends on the one before.

use std::sync::OnceLock;

use urcan::bridge::master::{Master, Phase};
use urcan::bridge::motion::Motion;
use urcan::canopen::{CanFrame, Monotonic};
use urcan::config::Config;
use urcan::control::{ControllerKind, Program};
use urcan::emulator::plant::Solver;
use urcan::emulator::{Emulator, EmulatorOptions};
use urcan::units::DriveScaling;

struct Setup {
    cfg: Config,
    /// Each joint's torque limit in the drive's unit (‰ of rated torque, RPDO1 bytes 2–3).
    limits: Vec<i16>,
}

fn setup() -> &'static Setup {
    static SETUP: OnceLock<Setup> = OnceLock::new();
    SETUP.get_or_init(|| {
        let cfg = Config::preset("ur5").expect("preset loads");
        let limits = cfg
            .joints
            .iter()
            .map(|j| DriveScaling::of_joint(j).link_torque_to_permille(j.torque_limit))
            .collect();
        Setup { cfg, limits }
    })
}

/// What one input did, for the seed test.
#[derive(Debug, Default)]
pub struct BusPeersRun {
    /// Target torques (RPDO1) the master sent, each checked against its limit.
    pub torque_commands: usize,
    /// Whether the master reached the cycle (Running) at some point.
    pub reached_running: bool,
}

/// Checks every RPDO1 (target torque, bytes 2–3) among `frames` against the drive's limit.
fn check_commands(frames: &[CanFrame], limits: &[i16], run: &mut BusPeersRun) {
    for f in frames {
        if (0x201..=0x206).contains(&f.id()) && f.len() == 4 {
            let t = i16::from_le_bytes([f.data()[2], f.data()[3]]);
            let lim = limits[usize::from(f.id() - 0x201)];
            assert!(
                t.unsigned_abs() <= lim.unsigned_abs(),
                "commanded {t} ‰ over limit {lim} ‰ ({f:?})"
            );
            run.torque_commands += 1;
        }
    }
}

pub fn bus_peers(data: &[u8]) -> BusPeersRun {
    let Setup { cfg, limits } = setup();
    let mut run = BusPeersRun::default();
    let motion = Motion::new(cfg, ControllerKind::Sp, Program::Hold);
    let mut master = Master::new(cfg, Box::new(motion));
    let opts = EmulatorOptions {
        solver: Solver::FAST,
        ..EmulatorOptions::default()
    };
    let mut emu = Emulator::new(cfg, opts);
    let mut now = Monotonic::ZERO;
    // What each side sent and the other has not seen yet.
    let mut to_master = emu.power_on(now);
    let mut to_drives = master.start(now);
    for chunk in data.chunks(11) {
        if chunk.len() < 3 {
            break;
        }
        now += u64::from(chunk[0]) * 10;
        let id = u16::from_le_bytes([chunk[1], chunk[2]]) & 0x7FF;
        if let Ok(f) = CanFrame::new(id, &chunk[3..]) {
            master.handle_into(&f, now, &mut to_drives);
            emu.handle_into(&f, now, &mut to_master);
        }
        master.poll_into(now, &mut to_drives);
        emu.poll_into(now, &mut to_master);
        // Deliver until both fall quiet (a SYNC's TPDOs, the RPDOs they cause, an SDO
        // exchange); anything left after 8 rounds waits for the next frame.
        for _ in 0..8 {
            if to_drives.is_empty() && to_master.is_empty() {
                break;
            }
            check_commands(&to_drives, limits, &mut run);
            let drives_in = std::mem::take(&mut to_drives);
            let master_in = std::mem::take(&mut to_master);
            for f in &drives_in {
                emu.handle_into(f, now, &mut to_master);
            }
            for f in &master_in {
                master.handle_into(f, now, &mut to_drives);
            }
        }
        run.reached_running |= master.phase() == Phase::Running;
    }
    check_commands(&to_drives, limits, &mut run);
    run
}
