//! Progress of long work (`urcan tune`, long `urcan sim` runs), rendered for whoever watches
//! stderr: a bar with done/total, elapsed time and ETA on a terminal, plain periodic log lines
//! when stderr is a file or a pipe (a CI log, `2>&1 | tee`), and never anything on stdout, which
//! belongs to the command's result (`--json` output stays machine-readable).
//!
//! The work itself does not print: the tuner and the simulation call a callback with how far
//! they are ([`crate::harness::tune::TuneProgress`], [`crate::harness::sim::simulate_on_with`]),
//! and the command turns that into a [`Progress`]. That keeps the library usable from tests and
//! other programs, which want the numbers, not a terminal.
//!
//! `URCAN_PROGRESS=bar|lines|off` overrides the choice (the controller report sets `off` for the
//! commands it runs in parallel and draws its own).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// How progress is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// A redrawn bar on stderr (a terminal).
    Bar,
    /// A log line now and then (stderr is not a terminal).
    Lines,
    /// Nothing.
    Off,
}

impl Mode {
    /// `URCAN_PROGRESS` if set to bar, lines or off; otherwise a bar when stderr is a terminal
    /// and lines when it is not.
    pub fn detect() -> Self {
        Self::choose(
            std::env::var("URCAN_PROGRESS").ok().as_deref(),
            std::io::stderr().is_terminal(),
        )
    }

    /// The choice of [`Mode::detect`] from its two inputs. An unknown `URCAN_PROGRESS` value is
    /// ignored rather than refused: progress is a courtesy, never a reason for a run to fail.
    pub fn choose(env: Option<&str>, stderr_is_terminal: bool) -> Self {
        match env.map(str::trim) {
            Some("bar") => Self::Bar,
            Some("lines") => Self::Lines,
            Some("off") | Some("0") | Some("none") => Self::Off,
            _ if stderr_is_terminal => Self::Bar,
            _ => Self::Lines,
        }
    }
}

/// The bar being drawn, if any: the log writer ([`crate::logging`]) hides it while it writes a
/// log line, so that log lines scroll above the bar instead of tearing it.
static ACTIVE: Mutex<Option<ProgressBar>> = Mutex::new(None);

/// Runs `write` with the active bar (if any) cleared from the terminal, then redraws it.
pub fn suspend_bar<R>(write: impl FnOnce() -> R) -> R {
    let bar = ACTIVE.lock().ok().and_then(|g| g.clone());
    match bar {
        Some(b) => b.suspend(write),
        None => write(),
    }
}

/// When plain progress lines are due: not before `show_after` (short work prints nothing), then
/// at most one every `every`. Time is passed in, so the pacing is testable without a clock.
#[derive(Debug, Clone)]
pub struct Pacer {
    started: Instant,
    show_after: Duration,
    every: Duration,
    last: Option<Instant>,
}

impl Pacer {
    /// A pacer for work that started at `started`.
    pub fn new(started: Instant, show_after: Duration, every: Duration) -> Self {
        Self {
            started,
            show_after,
            every,
            last: None,
        }
    }

    /// True if a line is due at `now`; records it as printed.
    pub fn due(&mut self, now: Instant) -> bool {
        let elapsed = now.saturating_duration_since(self.started);
        let due = elapsed >= self.show_after
            && self
                .last
                .is_none_or(|l| now.saturating_duration_since(l) >= self.every);
        if due {
            self.last = Some(now);
        }
        due
    }

    /// True once any line was printed (then the end is reported too).
    pub fn printed(&self) -> bool {
        self.last.is_some()
    }
}

/// Estimated time left after `done` of `total` steps took `elapsed`, assuming the remaining
/// steps cost what the finished ones did on average; `None` before the first step.
pub fn eta(done: u64, total: u64, elapsed: Duration) -> Option<Duration> {
    (done > 0).then(|| elapsed.mul_f64(total.saturating_sub(done) as f64 / done as f64))
}

/// `1:05`, `12:00`, `1:02:03`: minutes and seconds, hours when needed.
pub fn clock(d: Duration) -> String {
    let s = d.as_secs();
    if s >= 3600 {
        format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
    } else {
        format!("{}:{:02}", s / 60, s % 60)
    }
}

/// What a step is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Whole things (candidates, runs): shown as `12/120`.
    Count,
    /// Milliseconds of simulated time: shown as `3.2/7.6 s`.
    SimMillis,
}

impl Unit {
    fn show(self, done: u64, total: u64) -> String {
        match self {
            Unit::Count => format!("{done}/{total}"),
            Unit::SimMillis => format!(
                "{:.1}/{:.1} s simulated",
                done as f64 * 1e-3,
                total as f64 * 1e-3
            ),
        }
    }
}

/// One plain progress line: `tune sp: 12/120 (10 %), 0:35 elapsed, ETA 5:15; best 3.2e-4 rad`.
pub fn line(label: &str, done: u64, total: u64, elapsed: Duration, message: &str) -> String {
    line_in(Unit::Count, label, done, total, elapsed, message)
}

/// [`line`](fn@line) for steps of `unit`.
pub fn line_in(
    unit: Unit,
    label: &str,
    done: u64,
    total: u64,
    elapsed: Duration,
    message: &str,
) -> String {
    let pct = (100 * done.min(total)).checked_div(total).unwrap_or(100);
    let eta = eta(done, total, elapsed).map_or_else(|| "?".to_string(), clock);
    let mut s = format!(
        "{label}: {} ({pct} %), {} elapsed, ETA {eta}",
        unit.show(done, total),
        clock(elapsed)
    );
    if !message.is_empty() {
        s.push_str("; ");
        s.push_str(message);
    }
    s
}

/// Progress of one piece of work with a known number of steps.
pub struct Progress {
    mode: Mode,
    unit: Unit,
    label: String,
    total: u64,
    done: u64,
    message: String,
    started: Instant,
    pacer: Pacer,
    bar: Option<ProgressBar>,
    show_after: Duration,
}

impl Progress {
    /// Progress of `total` steps of `label`, shown in `mode`: the bar appears once the work has
    /// run for `show_after` (so quick runs leave no trace), plain lines every `every` after that.
    pub fn new(
        mode: Mode,
        label: impl Into<String>,
        total: u64,
        show_after: Duration,
        every: Duration,
    ) -> Self {
        let started = Instant::now();
        Self {
            mode,
            unit: Unit::Count,
            label: label.into(),
            total,
            done: 0,
            message: String::new(),
            started,
            pacer: Pacer::new(started, show_after, every),
            bar: None,
            show_after,
        }
    }

    /// Counts steps in `unit` instead of whole things.
    pub fn in_unit(mut self, unit: Unit) -> Self {
        self.unit = unit;
        self
    }

    /// Changes the number of steps (when the work learns how long it will be).
    pub fn set_total(&mut self, total: u64) {
        if total != self.total {
            self.total = total;
            if let Some(b) = &self.bar {
                b.set_length(total);
            }
        }
    }

    /// Records that `done` steps are finished; `message` says what was found so far.
    pub fn update(&mut self, done: u64, message: impl Into<String>) {
        self.done = done.min(self.total);
        self.message = message.into();
        let now = Instant::now();
        match self.mode {
            Mode::Off => {}
            Mode::Lines => {
                if self.pacer.due(now) {
                    self.log_line(now);
                }
            }
            Mode::Bar => {
                if self.bar.is_none() && now.duration_since(self.started) >= self.show_after {
                    self.bar = Some(self.start_bar());
                }
                if let Some(b) = &self.bar {
                    b.set_position(self.done);
                    b.set_message(match self.unit {
                        Unit::Count => self.message.clone(),
                        Unit::SimMillis => {
                            let shown = self.unit.show(self.done, self.total);
                            if self.message.is_empty() {
                                shown
                            } else {
                                format!("{shown}; {}", self.message)
                            }
                        }
                    });
                }
            }
        }
    }

    fn log_line(&self, now: Instant) {
        tracing::info!(
            target: "urcan::progress",
            "{}",
            line_in(
                self.unit,
                &self.label,
                self.done,
                self.total,
                now.duration_since(self.started),
                &self.message
            )
        );
    }

    fn start_bar(&self) -> ProgressBar {
        let b = ProgressBar::with_draw_target(Some(self.total), ProgressDrawTarget::stderr());
        // No colours in the template: the bar is readable without them and NO_COLOR has
        // nothing to switch off.
        let counts = match self.unit {
            Unit::Count => "{pos}/{len} ",
            Unit::SimMillis => "",
        };
        let style = ProgressStyle::with_template(&format!(
            "{{prefix}} [{{bar:30}}] {counts}({{percent}} %) {{elapsed_precise}} elapsed, ETA {{eta_precise}}  {{wide_msg}}"
        ))
        .expect("valid template")
        .progress_chars("=> ");
        b.set_style(style);
        b.set_prefix(self.label.clone());
        // Elapsed time and ETA keep moving while one long step runs.
        b.enable_steady_tick(Duration::from_millis(250));
        if let Ok(mut g) = ACTIVE.lock() {
            *g = Some(b.clone());
        }
        b
    }

    /// The work is over: removes the bar, or logs a last line if lines were being printed.
    pub fn finish(&mut self, message: impl Into<String>) {
        self.message = message.into();
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
            if let Ok(mut g) = ACTIVE.lock() {
                *g = None;
            }
        }
        if self.mode == Mode::Lines && self.pacer.printed() {
            self.log_line(Instant::now());
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
            if let Ok(mut g) = ACTIVE.lock() {
                *g = None;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mode_follows_the_terminal_unless_overridden() {
        assert_eq!(Mode::choose(None, true), Mode::Bar);
        assert_eq!(Mode::choose(None, false), Mode::Lines);
        assert_eq!(Mode::choose(Some("off"), true), Mode::Off);
        assert_eq!(Mode::choose(Some("lines"), true), Mode::Lines);
        assert_eq!(Mode::choose(Some("bar"), false), Mode::Bar);
        assert_eq!(Mode::choose(Some("banana"), false), Mode::Lines);
    }

    #[test]
    fn pacer_waits_then_limits_the_rate() {
        let t0 = Instant::now();
        let s = Duration::from_secs;
        let mut p = Pacer::new(t0, s(3), s(10));
        assert!(!p.due(t0));
        assert!(!p.due(t0 + s(2)));
        assert!(!p.printed());
        assert!(p.due(t0 + s(3)));
        assert!(!p.due(t0 + s(4)));
        assert!(!p.due(t0 + s(12)));
        assert!(p.due(t0 + s(13)));
        assert!(p.printed());
        let mut q = Pacer::new(t0, Duration::ZERO, s(10));
        assert!(q.due(t0), "show_after 0: the first update prints");
    }

    #[test]
    fn eta_and_line_text() {
        let s = Duration::from_secs;
        assert_eq!(eta(0, 10, s(5)), None);
        assert_eq!(eta(5, 10, s(30)), Some(s(30)));
        assert_eq!(eta(10, 10, s(30)), Some(Duration::ZERO));
        assert_eq!(clock(s(65)), "1:05");
        assert_eq!(clock(s(3723)), "1:02:03");
        assert_eq!(
            line("tune sp", 12, 120, s(35), "best 3.2e-4 rad"),
            "tune sp: 12/120 (10 %), 0:35 elapsed, ETA 5:15; best 3.2e-4 rad"
        );
        assert_eq!(
            line("x", 0, 4, s(1), ""),
            "x: 0/4 (0 %), 0:01 elapsed, ETA ?"
        );
        assert_eq!(
            line_in(Unit::SimMillis, "sim", 3200, 6400, s(2), ""),
            "sim: 3.2/6.4 s simulated (50 %), 0:02 elapsed, ETA 0:02"
        );
    }
}
