//! Position limits in CSP, closed loop on the virtual clock (`pd-drive`: the bridge streams
//! position targets, the drive closes the loop): the bridge's lines of defence come before the
//! drive's. A move to a target beyond joint 1's limit is refused naming the joint, and a jog
//! toward the limit stops short of it, so no target beyond the drive's software limits
//! (0x607D, the joint limits plus `safety.drive_position_margin_rad`) ever leaves the bridge
//! and the drive never clamps. Then a commissioning tool on the bus narrows the drive's 0x607D
//! below where the arm stands (a drive commissioned tighter than the bridge's configuration):
//! the drive clamps the bridge's target — the second line — and reports it (statusword bit 11,
//! internal limit active), and the bridge faults naming the node and quick-stops the arm.

use urcan::api::protocol::Request;
use urcan::bridge::master::{Fault, Master, MasterOptions, Phase};
use urcan::bridge::motion::Motion;
use urcan::canopen::{CanFrame, Monotonic};
use urcan::config::Config;
use urcan::control::{ControllerKind, Program};
use urcan::emulator::{Emulator, EmulatorOptions};
use urcan::harness::lockstep::{Lockstep, Peer};
use urcan::units::DriveScaling;

const INTERNAL_LIMIT: u16 = 1 << 11;

/// A third node on the bus that only listens (and, once, writes an SDO): what a commissioning
/// tool or a bus analyser sees.
#[derive(Default)]
struct Tool {
    frames: Vec<(Monotonic, CanFrame)>,
}

impl Peer for Tool {
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, _out: &mut Vec<CanFrame>) {
        self.frames.push((now, *frame));
    }
    fn poll_into(&mut self, _now: Monotonic, _out: &mut Vec<CanFrame>) {}
    fn next_deadline(&self) -> Option<Monotonic> {
        None
    }
}

impl Tool {
    /// Node 1's statuswords (TPDO2, 0x281) seen since frame `from`.
    fn statuswords(&self, from: usize) -> impl Iterator<Item = u16> + '_ {
        self.frames[from..]
            .iter()
            .filter(|(_, f)| f.id() == 0x281 && f.data().len() >= 2)
            .map(|(_, f)| u16::from_le_bytes([f.data()[0], f.data()[1]]))
    }

    /// The largest CSP target position node 1 was sent (RPDO2, 0x301: controlword, 0x607A).
    fn max_target(&self, from: usize) -> Option<i32> {
        self.frames[from..]
            .iter()
            .filter(|(_, f)| f.id() == 0x301 && f.data().len() >= 6)
            .map(|(_, f)| i32::from_le_bytes(f.data()[2..6].try_into().unwrap()))
            .max()
    }
}

struct Bench {
    master: Master,
    emu: Emulator,
    tool: Tool,
    ls: Lockstep,
    period: u64,
}

impl Bench {
    fn cycles(&mut self, n: usize, mut each: impl FnMut(&mut Master, &mut Lockstep)) {
        for _ in 0..n {
            let until = self.ls.now() + self.period;
            let mut peers: [&mut dyn Peer; 3] = [&mut self.master, &mut self.emu, &mut self.tool];
            while self.ls.step(&mut peers, until) {}
            each(&mut self.master, &mut self.ls);
        }
    }

    fn request(&mut self, req: &Request) -> Result<(), String> {
        let cmd = urcan::api::to_command(req).expect("a command");
        let now = self.ls.now();
        let f = self.master.command(cmd, now).map_err(|e| e.to_string())?;
        self.ls.inject(0, &f);
        Ok(())
    }

    fn q_true(&self) -> [f64; 6] {
        self.emu.sync_truth().expect("a plant sample").state.q
    }
}

#[test]
fn csp_targets_beyond_the_limits_are_refused_by_the_bridge_and_clamped_by_the_drive() {
    let mut cfg = Config::preset("ur5").unwrap();
    let q0 = urcan::control::trajectory::COMFORTABLE_POSE;
    let hi = q0[0] + 0.2;
    cfg.joints[0].position_limits = [q0[0] - 0.5, hi];
    let sc = DriveScaling::of_joint(&cfg.joints[0]);
    let drive_hi = sc.theta_to_counts(hi + cfg.safety.drive_position_margin_rad);
    let motion = Motion::new(&cfg, ControllerKind::PdDrive, Program::Hold);
    let master = Master::with_options(
        &cfg,
        Box::new(motion),
        MasterOptions {
            unattended: true,
            ..MasterOptions::from_config(&cfg)
        },
    );
    let emu = Emulator::new(
        &cfg,
        EmulatorOptions {
            start_pose: Some(q0),
            ..EmulatorOptions::default()
        },
    );
    let mut b = Bench {
        master,
        emu,
        tool: Tool::default(),
        ls: Lockstep::new(3, false),
        period: u64::from(cfg.bus.sync_period_us),
    };
    let boot = b.emu.power_on(Monotonic::ZERO);
    b.ls.inject(1, &boot);
    let f = b.master.start(Monotonic::from_micros(1000));
    b.ls.inject(0, &f);
    for _ in 0..5000 {
        if b.master.phase() == Phase::Running || b.master.fault().is_some() {
            break;
        }
        b.cycles(1, |_, _| {});
    }
    assert_eq!(b.master.phase(), Phase::Running, "{:?}", b.master.fault());
    let running = b.tool.frames.len();

    // 1. A move beyond the limit is refused, naming the joint; nothing moves.
    let mut target = q0;
    target[0] = hi + 0.1;
    let e = b
        .request(&Request::MoveJoints {
            target,
            duration: None,
            speed: None,
        })
        .expect_err("a move beyond the limit");
    assert!(e.contains("joint 1"), "{e}");
    b.cycles(100, |_, _| {});
    assert!(b.master.fault().is_none(), "{:?}", b.master.fault());

    // 2. A jog toward the limit for 2 s at 0.3 rad/s (0.6 rad asked, 0.2 rad there): the jog
    // stops short of the limit, no target beyond 0x607D is sent, the drive never clamps.
    let jog = Request::JogJoint {
        joint: 1,
        speed: 0.3,
    };
    b.request(&jog).unwrap();
    let steps = (2e6 / b.period as f64) as usize;
    b.cycles(steps, |m, ls| {
        if m.phase() == Phase::Running {
            let cmd = urcan::api::to_command(&jog).unwrap();
            let now = ls.now();
            if let Ok(f) = m.command(cmd, now) {
                ls.inject(0, &f);
            }
        }
    });
    b.request(&Request::JogStop).unwrap();
    b.cycles(250, |_, _| {});
    assert!(b.master.fault().is_none(), "{:?}", b.master.fault());
    let q = b.q_true()[0];
    eprintln!(
        "jog toward the limit stopped at {q:.4} rad (limit {hi:.4}); largest target {} counts, \
         0x607D:02 {drive_hi} counts",
        b.tool.max_target(running).unwrap()
    );
    assert!(q > hi - 0.1 && q < hi, "joint 1 at {q} rad");
    assert!(b.tool.max_target(running).unwrap() < drive_hi);
    let sw: Vec<u16> = b.tool.statuswords(running).collect();
    assert!(
        sw.iter().all(|s| s & INTERNAL_LIMIT == 0),
        "the drive clamped while the bridge kept to its limits: {sw:04X?}"
    );

    // 3. A tool narrows node 1's 0x607D:02 to 0.05 rad below where the joint stands (expedited
    // SDO download): the bridge's next target is beyond it.
    let narrow = sc.theta_to_counts(q - 0.05);
    let mut d = [0x23, 0x7D, 0x60, 0x02, 0, 0, 0, 0];
    d[4..].copy_from_slice(&narrow.to_le_bytes());
    let from = b.tool.frames.len();
    b.ls.inject(2, &[CanFrame::new(0x601, &d).unwrap()]);
    b.cycles(500, |_, _| {});
    let answered = b.tool.frames[from..]
        .iter()
        .any(|(_, f)| f.id() == 0x581 && f.data()[0] == 0x60);
    assert!(answered, "the drive did not accept the 0x607D write");
    let clamped = b
        .tool
        .statuswords(from)
        .find(|s| s & INTERNAL_LIMIT != 0)
        .expect("no statusword with bit 11 from node 1");
    let fault = b.master.fault().cloned();
    eprintln!(
        "drive 0x607D:02 narrowed to {narrow} counts: statusword 0x{clamped:04X}; fault: {}",
        fault.as_ref().map_or("none".into(), |f| f.to_string())
    );
    match fault {
        Some(Fault::DriveLimited {
            node: 1,
            statusword,
        }) => {
            assert_ne!(statusword & INTERNAL_LIMIT, 0)
        }
        other => panic!("expected the drive-limited fault of node 1, got {other:?}"),
    }
    assert!(b
        .master
        .fault()
        .unwrap()
        .to_string()
        .starts_with("node 1: the drive limited"));
    // The arm stopped within the bridge's limit, and not beyond where it stood.
    let q_end = b.q_true()[0];
    assert!(
        q_end < hi && q_end <= q + 0.01,
        "joint 1 ended at {q_end} rad"
    );
}
