//! Arbitrary frames at arbitrary times fed to both sides of the bus — the bridge's master and
//! the emulated drives — as any device on a shared bus could send them: no panic, whatever
//! arrives, and nothing the master commands exceeds a drive's torque limit.
#![no_main]

use libfuzzer_sys::fuzz_target;
use urcan::bridge::master::Master;
use urcan::bridge::motion::Motion;
use urcan::canopen::CanFrame;
use urcan::config::Config;
use urcan::control::{ControllerKind, Program};
use urcan::emulator::{Emulator, EmulatorOptions};
use urcan::units::DriveScaling;

fuzz_target!(|data: &[u8]| {
    let cfg = Config::preset("ur5").unwrap();
    let motion = Motion::new(&cfg, ControllerKind::Sp, Program::Hold);
    let mut master = Master::new(&cfg, Box::new(motion));
    let mut emu = Emulator::new(&cfg, EmulatorOptions::default());
    let mut now = urcan::canopen::Monotonic::ZERO;
    let _ = emu.power_on(now);
    let _ = master.start(now);
    let limits: Vec<i16> = cfg
        .joints
        .iter()
        .map(|j| DriveScaling::of_joint(j).link_torque_to_permille(j.torque_limit))
        .collect();
    let mut out = Vec::new();
    for chunk in data.chunks(11) {
        if chunk.len() < 3 {
            break;
        }
        now += chunk[0] as u64 * 100;
        let id = u16::from_le_bytes([chunk[1], chunk[2]]) & 0x7FF;
        let Ok(f) = CanFrame::new(id, &chunk[3..]) else { continue };
        out.clear();
        master.handle_into(&f, now, &mut out);
        master.poll_into(now, &mut out);
        for o in &out {
            if (0x201..=0x206).contains(&o.id()) && o.len() == 4 {
                let t = i16::from_le_bytes([o.data()[2], o.data()[3]]);
                let lim = limits[(o.id() - 0x201) as usize];
                assert!(t.abs() <= lim.abs() + 1, "commanded {t} over limit {lim}");
            }
        }
        let _ = emu.handle(&f, now);
        let _ = emu.poll(now);
    }
});
