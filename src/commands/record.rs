//! `--record FILE.mcap` for `urcan run`, `sim` and `demo`: starting a [`Recorder`], wiring it
//! to a simulation's hooks or to a live bus, and the line that reports it.

use super::CommandError;
use crate::config::Config;
use crate::harness::sim::SimRecording;
use crate::record::{RecordOptions, RecordSummary, Recorder};
use std::io::Write;
use std::path::Path;
use std::sync::Arc;

/// Starts a recording of a run on the wall clock into `path`: times are dates (the wall time
/// at the start plus the bus time), and a recorder that falls behind drops and counts.
pub fn start_wall(cfg: &Config, path: &Path) -> Result<Recorder, CommandError> {
    let opts = RecordOptions {
        epoch_ns: crate::record::wall_epoch_ns(),
        ..RecordOptions::default()
    };
    Recorder::start(path, cfg, opts).map_err(CommandError)
}

/// Starts a recording of a run on the virtual clock into `path`: times from 0, and lossless
/// (the simulation waits for the writer; it has no deadline to miss).
pub fn start_virtual(cfg: &Config, path: &Path) -> Result<Recorder, CommandError> {
    let opts = RecordOptions {
        lossless: true,
        ..RecordOptions::default()
    };
    Recorder::start(path, cfg, opts).map_err(CommandError)
}

/// The hooks a simulation calls: the master's telemetry and the link's frames.
pub fn sim_hooks(rec: &Recorder) -> SimRecording {
    let frames = rec.frames();
    SimRecording {
        telemetry: rec.telemetry_tap(),
        frames: Arc::new(move |t, f| frames.offer(t.as_micros(), f)),
    }
}

/// Reports a finished recording: on `out`, or on stderr where `out` is JSON.
pub fn report(s: &RecordSummary, json: bool, out: &mut dyn Write) -> Result<(), CommandError> {
    if json {
        eprintln!("{s}");
    } else {
        writeln!(out, "{s}")?;
    }
    Ok(())
}
