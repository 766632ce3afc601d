//! One function per CLI subcommand. `main.rs` only parses arguments and calls these, so every
//! command is usable (and testable) as a library call that writes to any `Write`.
//!
//! - [`run`]: `urcan run` (the bridge on a CAN interface, control socket) and `urcan demo`.
//! - [`emulate`]: `urcan emulate`, the six emulated drives on a CAN bus.
//! - [`sim`]: `urcan sim`, one closed-loop run on the virtual clock.
//! - [`sdo`]: `urcan sdo`, read or write one object over SDO.
//! - [`scan`]: `urcan scan`, which nodes answer, their identity, against a config.
//! - [`dcf`]: `urcan dcf`, each drive's DCF as urcan configures it.
//! - [`torque_loop`]: `urcan torque-loop`, the torque loop's stable Kτ range on a bench.
//! - [`decode`]: `urcan decode`, candump output → CANopen meaning.
//! - [`kinematics`]: `urcan fk`, `ik`, `dyn`.
//! - [`plot`]: SVG plots of simulation runs.
//! - `control` (Unix): the control-socket clients (`urcan status`, `enable`, `jog`, `move`, …).

#[cfg(unix)]
pub mod commission;
pub mod control;
pub mod dcf;
pub mod decode;
pub mod emulate;
pub mod kinematics;
pub mod plot;
pub mod record;
pub mod run;
pub mod scan;
pub mod sdo;
pub mod sim;
pub mod torque_loop;
pub mod tune;

/// An error a command reports to the person running it: printed without a backtrace, exit 1.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct CommandError(pub String);

impl CommandError {
    /// From anything displayable.
    pub fn msg(m: impl std::fmt::Display) -> Self {
        Self(m.to_string())
    }
}

impl From<std::io::Error> for CommandError {
    fn from(e: std::io::Error) -> Self {
        Self(format!("I/O error: {e}"))
    }
}

impl From<crate::config::ConfigError> for CommandError {
    fn from(e: crate::config::ConfigError) -> Self {
        Self(e.to_string())
    }
}

/// Formats a float array for people: fixed decimals, aligned.
pub(crate) fn fmt_arr(v: &[f64], decimals: usize) -> String {
    let parts: Vec<String> = v
        .iter()
        .map(|x| format!("{x:>w$.decimals$}", w = decimals + 4))
        .collect();
    format!("[{}]", parts.join(", "))
}
