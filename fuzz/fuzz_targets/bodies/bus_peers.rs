// The body of the `bus_peers` fuzz target, shared with tests/fuzz_seeds.rs (which runs it over
// fuzz/seeds/bus_peers on the stable toolchain and checks what the seeds and the snapshots
// reach).
//
// The master and the six emulated drives are on one bus: what one sends the other receives, so
// the master boots the drives and runs the cycle. The input is a third device on that bus — its
// frames, any COB-ID, any length — plus what else reaches a running master: commands (enable,
// stop, a jog with any numbers), SocketCAN error frames, a frame the transmit queue had no room
// for.
//
// Where an input starts. Booting a pair costs about 600 ms of simulated bus and arm, and the
// states worth attacking (mid-configuration, enabling, a jog, a quick stop, a heartbeat about
// to time out, a fault) lie seconds apart. So the process plays a set of fault-free and
// scripted timelines once (a quiet boot and hold; a jog; disable and enable; a stop; a drive
// fault; a silent node; a reboot; a short TPDO; a lossy boot), keeps a snapshot of the pair
// (`Master` and `Emulator` are `Clone`) every few milliseconds, and each input forks one
// snapshot and runs it for `HORIZON_US` of bus time with the input's events in it. Each input
// starts from a copy, so no input's result depends on the one before. (The first version
// booted the pair from power-on for every input: 58 inputs/s.)
//
// Input: byte 0 picks the master's phase (modulo the ten of `PHASES`; the next phase that has
// snapshots if that one has none), byte 1 the snapshot among that phase's (modulo their
// number) — by phase, so that a seed keeps its meaning when a change to the boot shifts the
// timelines; then 11-byte
// chunks, each one event: [time step in µs][b1][b2][8 data bytes]. b2 >> 3 is the event:
// 0..=8 a frame of that length with COB-ID b1 | (b2 & 7) << 8, sent by the third device;
// 9 enable, 10 disable, 11 stop, 12 reset fault; 13 a joint jog (joint data[0] % 7, speed
// f32 data[1..5]); 14 a twist jog (linear x, angular z as f32 data[0..4], data[4..8]);
// 15 a jog stop; 16 a SocketCAN error frame (class bits from b1, b2 & 7 and data, decoded
// by bus::decode_error_frame); 17 the master's next pending frame lost to a full transmit
// queue; 18..=31 an 8-byte frame.
//
// The invariants: nothing panics, and no target torque the master sends (RPDO1 bytes 2–3)
// exceeds the drive's limit.

use urcan::bridge::master::{Command, Master, Phase};
use urcan::bridge::motion::Motion;
use urcan::bus::decode_error_frame;
use urcan::canopen::{CanFrame, Monotonic};
use urcan::config::Config;
use urcan::control::jog::{JogFrame, JogInput};
use urcan::control::{ControllerKind, MotionCommand, Program};
use urcan::emulator::fault::{AtTime, CorruptPdo, DriveFault, DropFrames, FaultPlan, Silence};
use urcan::emulator::plant::Solver;
use urcan::emulator::{Emulator, EmulatorOptions};
use urcan::units::DriveScaling;

/// Bus time each input runs for, µs (five SYNC periods of the preset's 2 ms).
pub const HORIZON_US: u64 = 10_000;
/// The pair is polled at least this often, µs (an eighth of the SYNC period).
const STEP_US: u64 = 250;
/// Snapshot spacing along a timeline, µs (more where the phase changes).
const SNAPSHOT_US: u64 = 8_000;

/// The master, the drives and the frames each has sent that the other has not seen yet.
#[derive(Clone)]
pub struct Pair {
    pub master: Master,
    pub emu: Emulator,
    to_master: Vec<CanFrame>,
    to_drives: Vec<CanFrame>,
    pub now: Monotonic,
}

/// What one input did, for the seed test.
#[derive(Debug, Default)]
pub struct BusPeersRun {
    /// Target torques (RPDO1) the master sent, each checked against its limit.
    pub torque_commands: usize,
    /// Whether the master was in Running at some point.
    pub reached_running: bool,
    /// The phase the snapshot was in.
    pub start_phase: Option<Phase>,
    /// The phase the master ended in.
    pub end_phase: Option<Phase>,
    /// The master's fault at the end, if any.
    pub fault: Option<String>,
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

impl Pair {
    fn power_on(cfg: &Config, faults: FaultPlan) -> Self {
        let motion = Motion::new(cfg, ControllerKind::Sp, Program::Hold);
        let mut master = Master::new(cfg, Box::new(motion));
        let opts = EmulatorOptions {
            solver: Solver::FAST,
            faults,
            ..EmulatorOptions::default()
        };
        let mut emu = Emulator::new(cfg, opts);
        let now = Monotonic::ZERO;
        let to_master = emu.power_on(now);
        let to_drives = master.start(now);
        Self {
            master,
            emu,
            to_master,
            to_drives,
            now,
        }
    }

    /// Delivers until both fall quiet (a SYNC's TPDOs, the RPDOs they cause, an SDO exchange);
    /// anything left after 8 rounds waits for the next step.
    fn settle(&mut self, limits: &[i16], run: &mut BusPeersRun) {
        for _ in 0..8 {
            if self.to_drives.is_empty() && self.to_master.is_empty() {
                break;
            }
            check_commands(&self.to_drives, limits, run);
            let drives_in = std::mem::take(&mut self.to_drives);
            let master_in = std::mem::take(&mut self.to_master);
            for f in &drives_in {
                self.emu.handle_into(f, self.now, &mut self.to_master);
            }
            for f in &master_in {
                self.master.handle_into(f, self.now, &mut self.to_drives);
            }
        }
        run.reached_running |= self.master.phase() == Phase::Running;
    }

    /// Runs both up to `t`, polling at least every `STEP_US`.
    fn advance_to(&mut self, t: Monotonic, limits: &[i16], run: &mut BusPeersRun) {
        while self.now < t {
            self.now = (self.now + STEP_US).min(t);
            self.master.poll_into(self.now, &mut self.to_drives);
            self.emu.poll_into(self.now, &mut self.to_master);
            self.settle(limits, run);
        }
    }

    fn command(&mut self, cmd: Command) {
        // A refusal (not running, a jog with bad numbers) is an answer, not a failure.
        if let Ok(frames) = self.master.command(cmd, self.now) {
            self.to_drives.extend(frames);
        }
    }

    /// One event of the input.
    fn inject(&mut self, b1: u8, b2: u8, data: &[u8]) {
        let f32_at =
            |i: usize| f32::from_le_bytes([data[i], data[i + 1], data[i + 2], data[i + 3]]) as f64;
        let kind = b2 >> 3;
        let id = u16::from(b1) | u16::from(b2 & 7) << 8;
        match kind {
            9 => self.command(Command::Enable),
            10 => self.command(Command::Disable),
            11 => self.command(Command::Stop),
            12 => self.command(Command::ResetFault),
            13 => self.command(Command::Motion(MotionCommand::Jog(JogInput::Joint {
                joint: usize::from(data[0] % 7),
                speed: f32_at(1),
            }))),
            14 => self.command(Command::Motion(MotionCommand::Jog(JogInput::Twist {
                linear: [f32_at(0), 0.0, 0.0],
                angular: [0.0, 0.0, f32_at(4)],
                frame: JogFrame::default(),
            }))),
            15 => self.command(Command::Motion(MotionCommand::Jog(JogInput::Stop))),
            16 => {
                let id_word = u32::from(b1) | u32::from(b2 & 7) << 8;
                for kind in decode_error_frame(id_word, data) {
                    self.master.bus_condition(&kind, self.now);
                }
            }
            17 => {
                if !self.to_drives.is_empty() {
                    let lost = self.to_drives.remove(0);
                    self.master.send_failed(&lost, self.now);
                }
            }
            _ => {
                let len = if kind <= 8 { usize::from(kind) } else { 8 };
                let f = CanFrame::new(id, &data[..len]).expect("11-bit id, at most 8 bytes");
                self.master.handle_into(&f, self.now, &mut self.to_drives);
                self.emu.handle_into(&f, self.now, &mut self.to_master);
            }
        }
    }
}

/// What is scripted on a timeline, relative to the moment the quiet boot reached Running.
#[derive(Clone, Copy)]
enum Script {
    Quiet,
    Jog,
    DisableEnable,
    Stop,
    DriveFault,
    Silent,
    Reboot,
    ShortPdo,
    LossyBoot,
}

impl Script {
    const ALL: [Script; 9] = [
        Script::Quiet,
        Script::Jog,
        Script::DisableEnable,
        Script::Stop,
        Script::DriveFault,
        Script::Silent,
        Script::Reboot,
        Script::ShortPdo,
        Script::LossyBoot,
    ];

    /// The emulator's fault plan, `t` µs after the quiet boot reached Running.
    fn faults(self, t: u64) -> FaultPlan {
        let at = Monotonic::from_micros(t);
        let mut plan = FaultPlan::default();
        match self {
            Script::DriveFault => plan.drive_fault.push(DriveFault {
                node: 2,
                at,
                code: 0x2310,
            }),
            Script::Silent => plan.silent.push(Silence {
                node: 4,
                at,
                until: None,
            }),
            Script::Reboot => plan.reboot.push(AtTime { node: 3, at }),
            Script::ShortPdo => plan.corrupt_pdo.push(CorruptPdo {
                node: 5,
                tpdo: 1,
                len: 3,
                at,
            }),
            Script::LossyBoot => {
                plan.seed = 7;
                plan.drop.push(DropFrames {
                    node: 6,
                    fraction: 0.1,
                });
            }
            _ => {}
        }
        plan
    }

    /// How long the timeline runs on after the quiet boot reached Running, µs: through what
    /// the script sets off (the heartbeat time-out is 300 ms, the fault quick stop 300 ms, a
    /// stop's hold 300 ms, all from the preset's `[bus]`).
    fn after_event(self) -> u64 {
        match self {
            Script::Quiet | Script::LossyBoot => 100_000,
            Script::Jog => 400_000,
            Script::DisableEnable => 700_000,
            Script::Stop => 600_000,
            Script::DriveFault => 400_000,
            Script::Silent => 700_000,
            Script::Reboot | Script::ShortPdo => 300_000,
        }
    }

    /// Commands to give, µs after the event time.
    fn commands(self) -> Vec<(u64, Command)> {
        let jog = |i| Command::Motion(MotionCommand::Jog(i));
        match self {
            Script::Jog => vec![
                (
                    0,
                    jog(JogInput::Joint {
                        joint: 0,
                        speed: 0.3,
                    }),
                ),
                (
                    150_000,
                    jog(JogInput::Twist {
                        linear: [0.05, 0.0, 0.0],
                        angular: [0.0, 0.0, 0.1],
                        frame: JogFrame::default(),
                    }),
                ),
                (300_000, jog(JogInput::Stop)),
            ],
            Script::DisableEnable => vec![(0, Command::Disable), (500_000, Command::Enable)],
            Script::Stop => vec![(0, Command::Stop)],
            _ => vec![],
        }
    }
}

/// The phases byte 0 chooses from, in the order of [`Phase`].
pub const PHASES: [Phase; 10] = [
    Phase::Idle,
    Phase::Booting,
    Phase::Configuring,
    Phase::Enabling,
    Phase::Running,
    Phase::Recovering,
    Phase::Stopping,
    Phase::Disabled,
    Phase::Stopped,
    Phase::Fault,
];

struct Setup {
    /// Each joint's torque limit in the drive's unit (‰ of rated torque, RPDO1 bytes 2–3).
    limits: Vec<i16>,
    snapshots: Vec<Pair>,
    /// Per entry of `PHASES`, the indices of its snapshots in `snapshots`.
    by_phase: Vec<Vec<usize>>,
}

/// Plays `script` from power-on to `until` (µs), keeping a snapshot every `SNAPSHOT_US` from
/// `from` on and one wherever the master's phase changes.
fn play(cfg: &Config, script: Script, running_at: u64, from: u64, until: u64, out: &mut Setup) {
    let event_at = running_at + 10_000;
    let mut pair = Pair::power_on(cfg, script.faults(event_at));
    let mut commands = script.commands().into_iter().peekable();
    let mut run = BusPeersRun::default();
    let mut last: Option<(u64, Phase)> = None;
    let mut t = 0;
    while t < until {
        if t >= from {
            let phase = pair.master.phase();
            let due = match last {
                None => true,
                Some((at, p)) => p != phase || t >= at + SNAPSHOT_US,
            };
            if due {
                out.snapshots.push(pair.clone());
                last = Some((t, phase));
            }
        }
        t += STEP_US;
        pair.advance_to(Monotonic::from_micros(t), &out.limits, &mut run);
        while let Some((dt, _)) = commands.peek() {
            if event_at + dt > t {
                break;
            }
            let (_, cmd) = commands.next().expect("peeked");
            pair.command(cmd);
        }
    }
}

thread_local! {
    // Per thread, not a static: a master's controller is `Send`, not `Sync`. libFuzzer runs
    // the target on one thread; each seed test builds its own.
    static SETUP: Setup = build_setup();
}

fn build_setup() -> Setup {
    let cfg = Config::preset("ur5").expect("preset loads");
    let limits = cfg
        .joints
        .iter()
        .map(|j| DriveScaling::of_joint(j).link_torque_to_permille(j.torque_limit))
        .collect();
    let mut setup = Setup {
        limits,
        snapshots: Vec::new(),
        by_phase: vec![Vec::new(); PHASES.len()],
    };
    // When a quiet boot reaches Running: the scripts are timed from there.
    let mut pair = Pair::power_on(&cfg, FaultPlan::default());
    let mut run = BusPeersRun::default();
    while pair.master.phase() != Phase::Running {
        assert!(
            pair.now < Monotonic::from_micros(5_000_000),
            "the quiet boot never ran"
        );
        let next = pair.now + STEP_US;
        pair.advance_to(next, &setup.limits, &mut run);
    }
    let running_at = pair.now.as_micros();
    for script in Script::ALL {
        let (from, until) = match script {
            // The boot itself is worth attacking on the quiet and the lossy timelines; the
            // others repeat it until their event.
            Script::Quiet | Script::LossyBoot => (0, running_at + script.after_event()),
            _ => (running_at, running_at + script.after_event()),
        };
        play(&cfg, script, running_at, from, until, &mut setup);
    }
    for (i, pair) in setup.snapshots.iter().enumerate() {
        let p = PHASES
            .iter()
            .position(|p| *p == pair.master.phase())
            .expect("PHASES lists every phase");
        setup.by_phase[p].push(i);
    }
    setup
}

/// The phase of every snapshot an input can start from.
pub fn snapshot_phases() -> Vec<Phase> {
    SETUP.with(|s| s.snapshots.iter().map(|p| p.master.phase()).collect())
}

pub fn bus_peers(data: &[u8]) -> BusPeersRun {
    SETUP.with(|setup| run_input(setup, data))
}

fn run_input(setup: &Setup, data: &[u8]) -> BusPeersRun {
    let Setup {
        limits,
        snapshots,
        by_phase,
    } = setup;
    let mut run = BusPeersRun::default();
    if data.len() < 2 {
        return run;
    }
    let phase = (0..PHASES.len())
        .map(|k| (usize::from(data[0]) + k) % PHASES.len())
        .find(|&p| !by_phase[p].is_empty())
        .expect("the timelines have snapshots");
    let pick = by_phase[phase][usize::from(data[1]) % by_phase[phase].len()];
    let mut pair = snapshots[pick].clone();
    run.start_phase = Some(pair.master.phase());
    let end = pair.now + HORIZON_US;
    for chunk in data[2..].chunks_exact(11) {
        let at = pair.now + u64::from(chunk[0]);
        if at > end {
            break;
        }
        pair.advance_to(at, limits, &mut run);
        pair.inject(chunk[1], chunk[2], &chunk[3..]);
        pair.settle(limits, &mut run);
    }
    pair.advance_to(end, limits, &mut run);
    check_commands(&pair.to_drives, limits, &mut run);
    run.end_phase = Some(pair.master.phase());
    run.fault = pair.master.fault().map(|f| f.to_string());
    run
}
