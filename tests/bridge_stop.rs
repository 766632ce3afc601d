//! A requested stop, on the lock-step bus: the arm holds, quick-stops and is disabled, the
//! drives go pre-operational, and the master switches their heartbeat consumers of itself off
//! before it leaves, so that a clean stop does not turn into a heartbeat-loss fault in every
//! drive a moment later.

use urcan::bridge::master::{Command, EventKind as MasterEvent, Master, Phase};
use urcan::bridge::motion::Motion;
use urcan::canopen::cia402::DriveState;
use urcan::canopen::nmt::NmtState;
use urcan::canopen::Monotonic;
use urcan::config::Config;
use urcan::control::ControllerKind;
use urcan::control::Program;
use urcan::emulator::{Emulator, EmulatorOptions, EventKind};
use urcan::harness::lockstep::{Lockstep, Peer};

#[test]
fn a_clean_stop_releases_the_drives_heartbeat_consumers() {
    let cfg = Config::preset("ur5").unwrap();
    let motion = Motion::new(&cfg, ControllerKind::Pd, Program::Hold);
    let mut master = Master::new(&cfg, Box::new(motion));
    let mut emu = Emulator::new(&cfg, EmulatorOptions::default());
    emu.plant_mut()
        .settle_at(&urcan::control::trajectory::COMFORTABLE_POSE);
    let mut ls = Lockstep::new(2, false);
    let b = emu.power_on(Monotonic::from_micros(0));
    ls.inject(1, &b);
    let s = master.start(Monotonic::from_micros(0));
    ls.inject(0, &s);
    let mut t = Monotonic::ZERO;
    while master.phase() != Phase::Running {
        t += 2000;
        assert!(
            t < Monotonic::from_micros(5_000_000),
            "not Running: {:?}",
            master.fault()
        );
        let mut peers: [&mut dyn Peer; 2] = [&mut master, &mut emu];
        while ls.step(&mut peers, t) {}
    }
    // Half a second of holding, then the operator stops.
    t += 500_000;
    {
        let mut peers: [&mut dyn Peer; 2] = [&mut master, &mut emu];
        while ls.step(&mut peers, t) {}
    }
    let stop_at = ls.now();
    let f = master
        .command(Command::Stop, stop_at)
        .expect("stop accepted");
    ls.inject(0, &f);
    while master.phase() != Phase::Stopped {
        t += 2000;
        assert!(t < stop_at + 2_000_000, "no Stopped: {:?}", master.phase());
        let mut peers: [&mut dyn Peer; 2] = [&mut master, &mut emu];
        while ls.step(&mut peers, t) {}
    }
    let events = master.drain_events();
    assert!(
        events.iter().any(|e| e.kind == MasterEvent::Releasing),
        "{events:#?}"
    );
    assert!(
        !events.iter().any(|e| matches!(
            e.kind,
            MasterEvent::ReleaseFailed { .. } | MasterEvent::ReleaseTimeout { .. }
        )),
        "{events:#?}"
    );
    // The master has left the bus: it sends nothing more. Two seconds later (far beyond the
    // drives' heartbeat timeout of the master) no drive has faulted.
    let _ = emu.take_events();
    let quiet_until = ls.now() + 2_000_000;
    {
        let mut gone = Gone;
        let mut peers: [&mut dyn Peer; 2] = [&mut gone, &mut emu];
        while ls.step(&mut peers, quiet_until) {}
    }
    for n in emu.nodes() {
        assert_eq!(
            n.drive_state(),
            DriveState::SwitchOnDisabled,
            "node {}",
            n.id().get()
        );
        assert_eq!(
            n.nmt_state(),
            NmtState::PreOperational,
            "node {}",
            n.id().get()
        );
        assert_eq!(
            n.od().get_u64(0x1016, 1).unwrap(),
            0,
            "node {}: heartbeat consumer still set",
            n.id().get()
        );
    }
    let faults: Vec<String> = emu
        .take_events()
        .iter()
        .filter(|e| matches!(e.kind, EventKind::Emcy { .. }))
        .map(|e| e.to_string())
        .collect();
    assert!(faults.is_empty(), "{faults:#?}");
}

/// The master after its process has exited: on the bus no more.
struct Gone;

impl Peer for Gone {
    fn handle_into(
        &mut self,
        _: &urcan::canopen::CanFrame,
        _: Monotonic,
        _: &mut Vec<urcan::canopen::CanFrame>,
    ) {
    }
    fn poll_into(&mut self, _: Monotonic, _: &mut Vec<urcan::canopen::CanFrame>) {}
    fn next_deadline(&self) -> Option<Monotonic> {
        None
    }
}
