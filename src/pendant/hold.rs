//! Hold-to-jog: turns key downs, repeats and releases into "renew this jog now" and "stop".
//!
//! Terminals report key releases only with the keyboard enhancement protocol (crossterm's
//! `REPORT_EVENT_TYPES`; kitty, foot, WezTerm, recent Alacritty). There the jog runs from press
//! to release ([`HoldMode::Release`]). Elsewhere (xterm, tmux, the Linux console) a held key
//! is only a stream of presses from auto-repeat, so each press opens a short window
//! ([`JOG_WINDOW`]) and the jog ends when the presses stop ([`HoldMode::Window`]): letting go
//! stops the arm within the window plus the deceleration. Either way the request is renewed
//! every [`RENEW`], well inside the bridge's 100 ms deadman, and a pendant that stops renewing
//! (hung, killed, disconnected) is stopped by that deadman.

use super::keys::JogKey;
use std::time::{Duration, Instant};

/// How long one press jogs when releases are not reported (covers the gap between
/// auto-repeats, ~30–50 ms, with margin).
pub const JOG_WINDOW: Duration = Duration::from_millis(150);

/// How often a held jog is renewed (the bridge's deadman is 100 ms).
pub const RENEW: Duration = Duration::from_millis(25);

/// How the end of a hold is detected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HoldMode {
    /// The terminal reports releases: jog until the key is released.
    Release,
    /// No releases: each press or repeat renews a [`JOG_WINDOW`].
    Window,
}

impl HoldMode {
    /// For the view.
    pub fn label(self) -> &'static str {
        match self {
            HoldMode::Release => "held to release",
            HoldMode::Window => "150 ms window",
        }
    }
}

/// What the pendant should send now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tick {
    /// Nothing.
    Idle,
    /// (Re)send the jog of this key.
    Send(JogKey),
    /// Send one jog stop.
    Stop,
}

#[derive(Debug, Clone, Copy)]
struct Active {
    key: JogKey,
    until: Option<Instant>,
    last_sent: Option<Instant>,
}

/// The hold state.
#[derive(Debug, Clone)]
pub struct Hold {
    mode: HoldMode,
    active: Option<Active>,
    stop_due: bool,
}

impl Hold {
    /// Idle, in `mode`.
    pub fn new(mode: HoldMode) -> Self {
        Self {
            mode,
            active: None,
            stop_due: false,
        }
    }

    /// The mode.
    pub fn mode(&self) -> HoldMode {
        self.mode
    }

    /// The key being jogged.
    pub fn active(&self) -> Option<JogKey> {
        self.active.map(|a| a.key)
    }

    /// A jog key went down or repeated. Another key takes over at once.
    pub fn press(&mut self, key: JogKey, now: Instant) {
        let until = match self.mode {
            HoldMode::Release => None,
            HoldMode::Window => Some(now + JOG_WINDOW),
        };
        match &mut self.active {
            Some(a) if a.key == key => a.until = until,
            _ => {
                self.active = Some(Active {
                    key,
                    until,
                    last_sent: None,
                })
            }
        }
        self.stop_due = false;
    }

    /// A key was released (reported only in [`HoldMode::Release`]).
    pub fn release(&mut self, key: JogKey) {
        if self.active.is_some_and(|a| a.key == key) {
            self.active = None;
            self.stop_due = true;
        }
    }

    /// Ends any jog (stop key, disarm, fault); true when one was active.
    pub fn cancel(&mut self) -> bool {
        let was = self.active.take().is_some();
        self.stop_due = false;
        was
    }

    /// What to send at `now`.
    pub fn tick(&mut self, now: Instant) -> Tick {
        if let Some(a) = &mut self.active {
            if a.until.is_some_and(|u| now >= u) {
                self.active = None;
                return Tick::Stop;
            }
            if a.last_sent.is_none_or(|t| now.duration_since(t) >= RENEW) {
                a.last_sent = Some(now);
                return Tick::Send(a.key);
            }
            return Tick::Idle;
        }
        if std::mem::take(&mut self.stop_due) {
            Tick::Stop
        } else {
            Tick::Idle
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pendant::keys::Axis;

    const PX: JogKey = JogKey {
        axis: Axis::X,
        positive: true,
    };
    const MY: JogKey = JogKey {
        axis: Axis::Y,
        positive: false,
    };
    fn ms(t0: Instant, n: u64) -> Instant {
        t0 + Duration::from_millis(n)
    }

    #[test]
    fn window_mode_runs_while_repeats_come_and_stops_after_the_window() {
        let t0 = Instant::now();
        let mut h = Hold::new(HoldMode::Window);
        assert_eq!(h.tick(t0), Tick::Idle);
        h.press(PX, t0);
        assert_eq!(
            h.tick(t0),
            Tick::Send(PX),
            "the first request goes out at once"
        );
        assert_eq!(h.tick(ms(t0, 10)), Tick::Idle);
        assert_eq!(h.tick(ms(t0, 25)), Tick::Send(PX));
        // Auto-repeat every 40 ms keeps it going for a second.
        let mut sent = 2;
        for k in 1..=25u64 {
            h.press(PX, ms(t0, 40 * k));
            for d in [0, 20] {
                if h.tick(ms(t0, 40 * k + d)) == Tick::Send(PX) {
                    sent += 1;
                }
            }
        }
        assert!(sent >= 25, "renewed every 25 ms or so: {sent}");
        // The last repeat at 1000 ms: still jogging 149 ms later, stopped at 150.
        assert_ne!(h.tick(ms(t0, 1149)), Tick::Stop);
        assert_eq!(h.tick(ms(t0, 1150)), Tick::Stop);
        assert_eq!(h.tick(ms(t0, 1200)), Tick::Idle);
        assert_eq!(h.active(), None);
    }

    #[test]
    fn release_mode_runs_until_the_release_of_that_key() {
        let t0 = Instant::now();
        let mut h = Hold::new(HoldMode::Release);
        h.press(PX, t0);
        assert_eq!(h.tick(t0), Tick::Send(PX));
        // No window: held for 5 s without repeats, still renewed.
        assert_eq!(h.tick(ms(t0, 5000)), Tick::Send(PX));
        // Releasing another key changes nothing; a new key takes over at once.
        h.release(MY);
        assert_eq!(h.active(), Some(PX));
        h.press(MY, ms(t0, 5001));
        assert_eq!(h.tick(ms(t0, 5001)), Tick::Send(MY));
        h.release(MY);
        assert_eq!(h.tick(ms(t0, 5002)), Tick::Stop);
        assert_eq!(h.tick(ms(t0, 5003)), Tick::Idle);
        assert_eq!(h.mode().label(), "held to release");
    }

    #[test]
    fn cancel_ends_without_a_second_stop() {
        let t0 = Instant::now();
        let mut h = Hold::new(HoldMode::Window);
        assert!(!h.cancel());
        h.press(PX, t0);
        assert!(h.cancel());
        assert_eq!(
            h.tick(ms(t0, 1)),
            Tick::Idle,
            "the caller sends its own stop"
        );
    }
}
