//! Log lines of the `urcan` binary: on stderr, filtered by `URCAN_LOG` (default [`DEFAULT_FILTER`]), each
//! with a UTC timestamp, in colour only when stderr is a terminal and `NO_COLOR` is unset or
//! empty (<https://no-color.org>). A log written to a file or a pipe (`urcan run … 2> run.log`,
//! CI) therefore holds no escape codes. Machine-readable output (`--json`) goes to stdout and
//! carries no log text or timestamps at all.

use std::io::{IsTerminal, Write};

/// Whether log lines get ANSI colours: only on a terminal, and never when `NO_COLOR` is set to
/// a non-empty value.
pub fn use_colour(stderr_is_terminal: bool, no_colour: Option<&std::ffi::OsStr>) -> bool {
    stderr_is_terminal && no_colour.is_none_or(|v| v.is_empty())
}

/// stderr, with any progress bar hidden while a line is written (see `crate::progress`).
struct StderrAroundBar;

impl Write for StderrAroundBar {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        #[cfg(feature = "cli")]
        crate::progress::suspend_bar(|| std::io::stderr().lock().write_all(buf))?;
        // Without the CLI there are no progress bars to step around.
        #[cfg(not(feature = "cli"))]
        std::io::stderr().lock().write_all(buf)?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

/// urcan's lines from `info` up; the Zenoh crates' (`zenoh`, `zenoh_transport`, …) from
/// `warn` up, since at `info` they narrate every link and scouting step of a session.
/// `URCAN_LOG` replaces it (e.g. `URCAN_LOG=info,zenoh=debug`).
pub const DEFAULT_FILTER: &str = "info,zenoh=warn,zenoh_transport=warn,zenoh_link_tcp=warn,\
zenoh_config=warn,zenoh_runtime=warn";

/// Installs the global subscriber. Called once, by `main`.
pub fn init() {
    let colour = use_colour(
        std::io::stderr().is_terminal(),
        std::env::var_os("NO_COLOR").as_deref(),
    );
    tracing_subscriber::fmt()
        .with_writer(|| StderrAroundBar)
        .with_ansi(colour)
        .with_timer(tracing_subscriber::fmt::time::SystemTime)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("URCAN_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_FILTER)),
        )
        .init();
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::ffi::OsStr;

    #[test]
    fn colour_only_on_a_terminal_without_no_color() {
        assert!(use_colour(true, None));
        assert!(!use_colour(false, None));
        assert!(!use_colour(true, Some(OsStr::new("1"))));
        assert!(
            use_colour(true, Some(OsStr::new(""))),
            "NO_COLOR= (empty) does not count"
        );
        assert!(!use_colour(false, Some(OsStr::new("1"))));
    }
}
