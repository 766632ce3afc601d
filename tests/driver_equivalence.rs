//! One scenario, two drivers: boot, 2 s of the circle with `sp`, a stop, the drives
//! pre-operational — on the virtual clock (`Lockstep`) and on the tokio driver
//! (`service::run` + `urcan emulate`'s serve loop over the in-process bus, bus-paced). The
//! frames each side sends must be the same, id for id and byte for byte (docs/architecture.md,
//! "Clocks"). Timing may differ, and so may the emulator's heartbeats: on the tokio driver the
//! emulator produces them on the wall clock, so they are left out of the comparison (boot-ups
//! are kept).

mod common;

use common::{first_diff, split};
use std::time::Duration;
use urcan::canopen::Monotonic;

use urcan::bridge::master::{Command, Master, Phase};
use urcan::bridge::motion::Motion;
use urcan::canopen::{CanFrame, Micros};
use urcan::config::Config;
use urcan::control::{ControllerKind, Program};
use urcan::emulator::{Emulator, EmulatorOptions};
use urcan::harness::lockstep::{Lockstep, Peer};
use urcan::harness::sim::{build_path, PathKind};

const RUN_US: Micros = 2_000_000;

fn setup(cfg: &Config) -> (Master, EmulatorOptions) {
    let path = build_path(cfg, PathKind::Circle).unwrap();
    let start = path.sample(0.0).q;
    let motion = Motion::new(
        cfg,
        ControllerKind::Sp,
        Program::Path {
            path,
            settle_s: 0.5,
        },
    );
    let mut master = Master::new(cfg, Box::new(motion));
    // `service::run` with a duration is unattended; so is this run.
    master.set_unattended(true);
    let emu = EmulatorOptions {
        start_pose: Some(start),
        ..EmulatorOptions::default()
    };
    (master, emu)
}

/// Records every frame a peer sends.
struct Rec<'a, P: Peer> {
    inner: &'a mut P,
    sent: &'a std::cell::RefCell<Vec<CanFrame>>,
}

impl<P: Peer> Peer for Rec<'_, P> {
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        let from = out.len();
        self.inner.handle_into(frame, now, out);
        self.sent.borrow_mut().extend_from_slice(&out[from..]);
    }
    fn deferred_into(&mut self, out: &mut Vec<CanFrame>) {
        let from = out.len();
        self.inner.deferred_into(out);
        self.sent.borrow_mut().extend_from_slice(&out[from..]);
    }
    fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        let from = out.len();
        self.inner.poll_into(now, out);
        self.sent.borrow_mut().extend_from_slice(&out[from..]);
    }
    fn next_deadline(&self) -> Option<Monotonic> {
        self.inner.next_deadline()
    }
}

fn on_the_virtual_clock(cfg: &Config) -> Vec<CanFrame> {
    let (mut master, emu_opts) = setup(cfg);
    let mut emu = Emulator::new(cfg, emu_opts);
    let sent = std::cell::RefCell::new(Vec::new());
    let mut ls = Lockstep::new(2, false);
    // The drives power on before the master is on the bus: it never sees these boot-ups.
    let boot = emu.power_on(Monotonic::from_micros(0));
    sent.borrow_mut().extend_from_slice(&boot);
    let start = master.start(Monotonic::from_micros(0));
    sent.borrow_mut().extend_from_slice(&start);
    ls.inject(0, &start);
    let mut running_since = None;
    let mut stopped = false;
    let limit = Monotonic::from_micros(30_000_000);
    loop {
        let (phase, due) = (master.phase(), master.tpdos_due_by());
        if phase == Phase::Stopped {
            break;
        }
        let now = ls.now();
        let cycles = master.stats().cycles;
        if phase == Phase::Running && running_since.is_none() {
            running_since = Some(cycles);
        }
        if let Some(s) = running_since {
            let run = RUN_US / cfg.bus.sync_period_us as u64;
            if !stopped && due.is_none() && cycles >= s + run {
                stopped = true;
                let f = master.command(Command::Stop, now).unwrap();
                sent.borrow_mut().extend_from_slice(&f);
                ls.inject(0, &f);
            }
        }
        let mut m = Rec {
            inner: &mut master,
            sent: &sent,
        };
        let mut e = Rec {
            inner: &mut emu,
            sent: &sent,
        };
        let mut peers: [&mut dyn Peer; 2] = [&mut m, &mut e];
        assert!(ls.step(&mut peers, limit), "virtual clock: not stopped");
    }
    assert!(master.fault().is_none(), "{:?}", master.fault());
    sent.into_inner()
}

async fn on_the_tokio_driver(cfg: &Config) -> Vec<CanFrame> {
    let (master, emu_opts) = setup(cfg);
    let (r, frames) =
        common::tokio_in_process(cfg, master, emu_opts, Duration::from_micros(RUN_US)).await;
    assert_eq!(r.phase, Some(Phase::Stopped), "{r:?}");
    assert_eq!(r.holds_expired, 0, "{r:?}");
    frames
}

#[tokio::test(flavor = "current_thread")]
async fn virtual_clock_and_bus_paced_tokio_driver_send_the_same_frames() {
    let cfg = Config::preset("ur5").unwrap();
    let virt = on_the_virtual_clock(&cfg);
    let tokio_run = on_the_tokio_driver(&cfg).await;
    let (vm, vd) = split(&virt);
    let (tm, td) = split(&tokio_run);
    // The scenario did what it says: SYNCs for > 2 s of cycles, RPDOs, a stop to pre-operational.
    let syncs = vm.iter().filter(|f| f.starts_with("080")).count();
    assert!(
        syncs as u64 > RUN_US / cfg.bus.sync_period_us as u64,
        "{syncs} SYNCs"
    );
    let preop = vm.iter().rposition(|f| f.starts_with("000#80"));
    let last_sync = vm.iter().rposition(|f| f.starts_with("080"));
    assert!(
        preop > last_sync,
        "no NMT pre-operational after the last SYNC"
    );
    assert_eq!(
        first_diff(&vm, &tm),
        None,
        "master frames differ (virtual vs tokio): {} vs {} frames",
        vm.len(),
        tm.len()
    );
    assert_eq!(vm.len(), tm.len(), "master frame counts");
    assert_eq!(first_diff(&vd, &td), None, "drive frames differ");
    assert_eq!(vd.len(), td.len(), "drive frame counts");
    let tpdos = vd.iter().filter(|f| f.starts_with('1')).count();
    println!(
        "{} master frames, {} drive frames ({tpdos} TPDO1) identical on both drivers",
        vm.len(),
        vd.len()
    );
    assert!(
        tpdos >= 6 * syncs * 9 / 10,
        "{tpdos} TPDO1s for {syncs} SYNCs"
    );
}
