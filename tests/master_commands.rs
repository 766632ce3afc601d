//! A running master driven only through `Master::command`, read only through `Telemetry` and
//! typed events (no log text): a joint move mid-hold, disable/enable, a drive fault, the
//! fault reset, running again, and a stop — on the virtual clock against the emulated drives.

use urcan::bridge::master::{Command, EventKind, Fault, Master, Phase, Refusal};
use urcan::bridge::motion::Motion;
use urcan::canopen::Monotonic;
use urcan::config::Config;
use urcan::control::trajectory::{MoveTiming, COMFORTABLE_POSE};
use urcan::control::{ControllerKind, MotionCommand, Program};
use urcan::emulator::fault::DriveFault;
use urcan::emulator::{Emulator, EmulatorOptions, FaultPlan};
use urcan::harness::lockstep::{Lockstep, Peer};

struct Rig {
    master: Master,
    emu: Emulator,
    ls: Lockstep,
    events: Vec<urcan::bridge::master::Event>,
}

impl Rig {
    fn run_until(&mut self, t: Monotonic) {
        let mut peers: [&mut dyn Peer; 2] = [&mut self.master, &mut self.emu];
        while self.ls.step(&mut peers, t) {}
        self.events.extend(self.master.drain_events());
    }
    fn wait(&mut self, what: &str, mut f: impl FnMut(&Master) -> bool) {
        let limit = self.ls.now() + 10_000_000;
        while !f(&self.master) {
            let t = self.ls.now() + 2000;
            assert!(t < limit, "{what}: phase {:?}", self.master.phase());
            self.run_until(t);
        }
    }
    fn command(&mut self, c: Command) -> Result<(), Refusal> {
        let now = self.ls.now();
        let f = self.master.command(c, now)?;
        self.ls.inject(0, &f);
        self.events.extend(self.master.drain_events());
        Ok(())
    }
}

#[test]
fn commands_drive_a_running_master_through_a_fault_and_back() {
    let cfg = Config::preset("ur5").unwrap();
    let motion = Motion::new(&cfg, ControllerKind::Sp, Program::Hold);
    let master = Master::new(&cfg, Box::new(motion));
    let mut emu = Emulator::new(
        &cfg,
        EmulatorOptions {
            start_pose: Some(COMFORTABLE_POSE),
            faults: FaultPlan {
                drive_fault: vec![DriveFault {
                    node: 4,
                    at: Monotonic::from_micros(6_000_000),
                    code: 0x2310,
                }],
                ..FaultPlan::default()
            },
            ..EmulatorOptions::default()
        },
    );
    let mut ls = Lockstep::new(2, false);
    let b = emu.power_on(Monotonic::from_micros(0));
    ls.inject(1, &b);
    let mut rig = Rig {
        master,
        emu,
        ls,
        events: Vec::new(),
    };
    let s = rig.master.start(Monotonic::from_micros(1000));
    rig.ls.inject(0, &s);
    // Motion before Running is refused with a typed reason.
    let early = rig.master.command(
        Command::Motion(MotionCommand::Program(Program::Hold)),
        Monotonic::from_micros(1000),
    );
    assert!(matches!(early, Err(Refusal::Phase { .. })), "{early:?}");
    rig.wait("running", |m| m.phase() == Phase::Running);
    let slot = rig.master.telemetry_slot();
    let t0 = slot.latest().expect("telemetry published");
    assert_eq!(t0.phase, Phase::Running);
    assert_eq!(t0.motion.source, "hold");

    // A joint move mid-hold: joint 1 by +0.2 rad in 1 s.
    let mut target = t0.motion.reference.q;
    target[0] += 0.2;
    rig.command(Command::Motion(MotionCommand::Program(
        Program::MoveJoints {
            target,
            timing: MoveTiming::Duration(1.0),
        },
    )))
    .expect("move accepted");
    rig.run_until(rig.ls.now() + 100_000);
    assert_eq!(slot.latest().unwrap().motion.source, "move");
    rig.run_until(rig.ls.now() + 1_500_000);
    let t1 = slot.latest().unwrap();
    assert!(!t1.motion.busy);
    assert!(
        (t1.joints[0].q - target[0]).abs() < 2e-3,
        "joint 1 at {} for {}",
        t1.joints[0].q,
        target[0]
    );
    // An unreachable target is refused and changes nothing.
    let mut bad = target;
    bad[1] = 100.0;
    let r = rig.command(Command::Motion(MotionCommand::Program(
        Program::MoveJoints {
            target: bad,
            timing: MoveTiming::LimitFraction(0.25),
        },
    )));
    assert!(
        matches!(&r, Err(Refusal::Motion { reason, .. }) if reason.contains("joint 2")),
        "{r:?}"
    );

    // Disable, then enable again: the controller re-anchors where the arm is.
    rig.command(Command::Disable).unwrap();
    rig.wait("disabled", |m| m.phase() == Phase::Disabled);
    assert!(slot
        .latest()
        .unwrap()
        .joints
        .iter()
        .all(|j| j.state != Some(urcan::canopen::cia402::DriveState::OperationEnabled)));
    rig.command(Command::Enable).unwrap();
    rig.wait("running again", |m| m.phase() == Phase::Running);

    // The drive fault at 6 s: a typed fault naming node 4 and the code.
    rig.wait("fault", |m| m.phase() == Phase::Fault);
    let f = slot
        .latest()
        .unwrap()
        .fault
        .clone()
        .or(rig.master.fault().cloned());
    assert!(
        matches!(
            f,
            Some(Fault::Emcy {
                node: 4,
                code: 0x2310,
                ..
            })
        ),
        "{f:?}"
    );
    assert!(rig
        .events
        .iter()
        .any(|e| matches!(e.kind, EventKind::Fault { .. }) && e.node == Some(4)));
    // Enable makes no sense now; ResetFault does.
    assert!(matches!(
        rig.command(Command::Enable),
        Err(Refusal::Phase { .. })
    ));
    rig.run_until(rig.ls.now() + 500_000);
    rig.command(Command::ResetFault).expect("reset accepted");
    assert!(rig
        .events
        .iter()
        .any(|e| matches!(e.kind, EventKind::FaultReset { .. })));
    rig.wait("running after the reset", |m| m.phase() == Phase::Running);
    assert!(rig.master.fault().is_none());
    let t2 = slot.latest().unwrap();
    assert!(t2.fault.is_none());

    // And a stop to Stopped.
    rig.command(Command::Stop).unwrap();
    rig.wait("stopped", |m| m.phase() == Phase::Stopped);
    assert!(rig.events.iter().any(|e| e.kind == EventKind::Stopped));
    assert!(matches!(
        rig.command(Command::Motion(MotionCommand::Program(Program::Hold))),
        Err(Refusal::Phase { .. })
    ));
}
