//! Helpers for the integration tests: frames written out byte by byte, an emulator booted,
//! and the tokio driver run against the emulator over the in-process bus.
#![allow(dead_code)]

use std::time::Duration;
use urcan::bridge::master::Master;
use urcan::bridge::service::{self, RunOptions, RunReport};
use urcan::bus::{Bus, BusEvent, InProcessBus};
use urcan::canopen::CobKind;
use urcan::canopen::Monotonic;
use urcan::driver::clock::Pacing;

use urcan::canopen::CanFrame;
use urcan::config::Config;
use urcan::emulator::{Emulator, EmulatorOptions};

pub fn f(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new(id, data).unwrap()
}

pub fn sync() -> CanFrame {
    f(0x080, &[])
}

pub fn ur5() -> Config {
    Config::preset("ur5").unwrap()
}

/// An emulator powered on at t = 0.
pub fn booted(opts: EmulatorOptions) -> Emulator {
    let mut e = Emulator::new(&ur5(), opts);
    e.power_on(Monotonic::from_micros(0));
    e
}

/// Expedited SDO download of 1, 2 or 4 bytes to `node`; returns the server's answer.
pub fn sdo_write(
    e: &mut Emulator,
    node: u8,
    index: u16,
    sub: u8,
    data: &[u8],
    now: Monotonic,
) -> Vec<u8> {
    let cs = match data.len() {
        1 => 0x2F,
        2 => 0x2B,
        3 => 0x27,
        4 => 0x23,
        n => panic!("expedited download of {n} bytes"),
    };
    let i = index.to_le_bytes();
    let mut d = vec![cs, i[0], i[1], sub];
    d.extend_from_slice(data);
    d.resize(8, 0);
    let out = e.handle(&f(0x600 + u16::from(node), &d), now);
    out.iter()
        .find(|fr| fr.id() == 0x580 + u16::from(node))
        .map(|fr| fr.data().to_vec())
        .expect("SDO answer")
}

/// Expedited SDO upload; returns the answer's data bytes 4..8 (or panics on abort).
pub fn sdo_read(e: &mut Emulator, node: u8, index: u16, sub: u8, now: Monotonic) -> Vec<u8> {
    let i = index.to_le_bytes();
    let out = e.handle(
        &f(
            0x600 + u16::from(node),
            &[0x40, i[0], i[1], sub, 0, 0, 0, 0],
        ),
        now,
    );
    let a = out
        .iter()
        .find(|fr| fr.id() == 0x580 + u16::from(node))
        .expect("SDO answer")
        .data()
        .to_vec();
    assert_ne!(a[0], 0x80, "abort {:02X?}", a);
    let n = if a[0] & 0x01 != 0 {
        4 - usize::from((a[0] >> 2) & 3)
    } else {
        4
    };
    a[4..4 + n].to_vec()
}

/// Runs `n` SYNC periods from `*t`, returning every frame sent.
pub fn run_syncs(e: &mut Emulator, t: &mut Monotonic, n: usize) -> Vec<CanFrame> {
    let p = e.cycle_period_us();
    let mut all = Vec::new();
    for _ in 0..n {
        all.extend(e.handle(&sync(), *t));
        *t += p;
        all.extend(e.poll(*t));
    }
    all
}

/// NMT start for all, then controlwords 6, 7, 15 with target torque `permille` to every node
/// via RPDO1, one SYNC after each.
pub fn enable_all(e: &mut Emulator, t: &mut Monotonic, permille: i16) {
    e.handle(&f(0x000, &[0x01, 0x00]), *t);
    for cw in [0x0006u16, 0x0007, 0x000F] {
        for n in 1..=6u16 {
            let c = cw.to_le_bytes();
            let p = permille.to_le_bytes();
            e.handle(&f(0x200 + n, &[c[0], c[1], p[0], p[1]]), *t);
        }
        run_syncs(e, t, 1);
    }
}

/// `urcan run`'s driver (bus-paced, for `duration` of running, then the stop) against
/// `urcan emulate`'s serve loop over the in-process bus, the emulator started first: the report
/// and every frame, in order.
pub async fn tokio_in_process(
    cfg: &Config,
    master: Master,
    emu: EmulatorOptions,
    duration: Duration,
) -> (RunReport, Vec<CanFrame>) {
    // The drives' timers on the SYNCs, as `urcan emulate --clock sync` for a bus-paced master.
    let emu = EmulatorOptions {
        sync_clock: true,
        ..emu
    };
    let bus = InProcessBus::with_capacity(1 << 21);
    let probe = bus.endpoint("probe");
    let emu_end: Bus = bus.endpoint("emulator").into();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    // The emulator powers on first (it is polled first below); the master joins the bus after
    // its boot-ups, as `urcan run` started after `urcan emulate` does.
    let bridge = async {
        let master_end: Bus = bus.endpoint("master").into();
        let r = service::run(
            cfg,
            master,
            master_end,
            RunOptions {
                duration: Some(duration),
                pacing: Pacing::Bus,
                ..RunOptions::default()
            },
        )
        .await;
        let _ = stop_tx.send(());
        r
    };
    let mut sink = Vec::new();
    let emulator = urcan::emulator::serve(&emu_end, cfg, emu, &mut sink, async {
        let _ = stop_rx.await;
    });
    let (e, r) = tokio::time::timeout(Duration::from_secs(600), async {
        tokio::join!(emulator, bridge)
    })
    .await
    .expect("the in-process run finished");
    e.expect("emulator");
    let mut frames = Vec::new();
    while let Some(ev) = probe.try_recv() {
        if let BusEvent::Frame { frame, .. } = ev {
            frames.push(frame);
        }
    }
    (r.expect("run"), frames)
}

/// Who sent a frame: the master (NMT, SYNC, RPDOs, SDO requests) or a drive.
pub fn from_master(f: &CanFrame) -> bool {
    matches!(
        CobKind::classify(f.id()),
        CobKind::Nmt | CobKind::Sync | CobKind::Rpdo(..) | CobKind::SdoRx(_)
    )
}

/// A drive's heartbeat (not its boot-up): timed by the emulator's own clock, which is the wall
/// clock in `urcan emulate`.
pub fn drive_heartbeat(f: &CanFrame) -> bool {
    matches!(CobKind::classify(f.id()), CobKind::Heartbeat(_)) && f.data() != [0]
}

/// The master's frames and the drives' (heartbeats left out), as `ID#DATA` strings.
pub fn split(frames: &[CanFrame]) -> (Vec<String>, Vec<String>) {
    let show = |f: &CanFrame| f.to_string();
    let master = frames.iter().filter(|f| from_master(f)).map(show).collect();
    let drives = frames
        .iter()
        .filter(|f| !from_master(f) && !drive_heartbeat(f))
        .map(show)
        .collect();
    (master, drives)
}

/// `frames` without the TPDO2s sent after the last SYNC. The stop's last SYNC makes the drives
/// act on the final disable RPDOs, and the master sends NMT pre-operational right after it:
/// whether a drive's TPDO2 reporting Switch on disabled leaves before the NMT reaches it is a
/// race on the wire (on the in-process bus the NMT arrives in the same instant and it never
/// does). The drives' state after the stop is checked on its own, by SDO.
pub fn without_tpdo2_after_last_sync(frames: &[CanFrame]) -> Vec<CanFrame> {
    let last_sync = frames
        .iter()
        .rposition(|f| CobKind::classify(f.id()) == CobKind::Sync);
    frames
        .iter()
        .enumerate()
        .filter(|(i, f)| {
            last_sync.is_none_or(|s| *i < s)
                || !matches!(CobKind::classify(f.id()), CobKind::Tpdo(2, _))
        })
        .map(|(_, f)| *f)
        .collect()
}

/// The first index at which two sequences differ, with both entries.
pub fn first_diff(a: &[String], b: &[String]) -> Option<(usize, String, String)> {
    a.iter()
        .zip(b)
        .position(|(x, y)| x != y)
        .map(|i| (i, a[i].clone(), b[i].clone()))
}
