//! The key map: which key does what. Pure — a key event in, an [`Action`] out — so the map is
//! tested without a terminal and the help screen and docs/pendant.md are printed from the same
//! table ([`KEYMAP`]).
//!
//! Jog keys come in pairs on neighbouring keys (arrows for X and Y, PgUp/PgDn for Z, u/j, i/k,
//! o/l for the rotations), so + and − never need Shift: with key-release reporting a Shift
//! pressed or let go mid-jog would otherwise change which key is released.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

/// A Cartesian axis (translation or rotation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// Along X.
    X,
    /// Along Y.
    Y,
    /// Along Z.
    Z,
    /// About X.
    Rx,
    /// About Y.
    Ry,
    /// About Z.
    Rz,
}

impl Axis {
    /// Index 0..6: X, Y, Z, RX, RY, RZ.
    pub fn index(self) -> usize {
        self as usize
    }

    /// For the view.
    pub fn label(self) -> &'static str {
        ["X", "Y", "Z", "RX", "RY", "RZ"][self.index()]
    }
}

/// A jog key: an axis and a direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JogKey {
    /// Which axis.
    pub axis: Axis,
    /// + (true) or −.
    pub positive: bool,
}

impl JogKey {
    /// +1 or −1.
    pub fn sign(self) -> f64 {
        if self.positive {
            1.0
        } else {
            -1.0
        }
    }
}

/// What a key asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// A jog key went down (or repeated).
    Jog(JogKey),
    /// Stop: end the jog and disarm.
    Stop,
    /// Arm jogging (and enable the drives when they are disabled).
    Enable,
    /// Disarm and disable the drives.
    Disable,
    /// Clear a latched fault.
    ResetFault,
    /// Leave the pendant.
    Quit,
    /// Show or hide the full key map.
    Help,
    /// Base ↔ tool frame.
    ToggleFrame,
    /// Cartesian ↔ joint jogging.
    ToggleJointMode,
    /// Jog this joint (0..6) in joint mode.
    SelectJoint(usize),
    /// Speed up one step.
    SpeedUp,
    /// Slow down one step.
    SpeedDown,
    /// Next view (arm, plots, bus) when they do not all fit.
    NextView,
    /// Bus log: next node filter.
    BusNode,
    /// Bus log: next kind filter.
    BusKind,
    /// Bus log: pause or resume.
    BusPause,
}

/// The jog key of a key code, if it is one.
pub fn jog_key(code: KeyCode) -> Option<JogKey> {
    let k = |axis, positive| Some(JogKey { axis, positive });
    match code {
        KeyCode::Right => k(Axis::X, true),
        KeyCode::Left => k(Axis::X, false),
        KeyCode::Up => k(Axis::Y, true),
        KeyCode::Down => k(Axis::Y, false),
        KeyCode::PageUp => k(Axis::Z, true),
        KeyCode::PageDown => k(Axis::Z, false),
        KeyCode::Char('u') => k(Axis::Rx, true),
        KeyCode::Char('j') => k(Axis::Rx, false),
        KeyCode::Char('i') => k(Axis::Ry, true),
        KeyCode::Char('k') => k(Axis::Ry, false),
        KeyCode::Char('o') => k(Axis::Rz, true),
        KeyCode::Char('l') => k(Axis::Rz, false),
        _ => None,
    }
}

/// What a key press (or auto-repeat) does; `None` for keys that do nothing.
pub fn action(key: &KeyEvent) -> Option<Action> {
    if key.modifiers.contains(KeyModifiers::CONTROL) {
        return matches!(key.code, KeyCode::Char('c') | KeyCode::Char('C')).then_some(Action::Quit);
    }
    if let Some(j) = jog_key(key.code) {
        return Some(Action::Jog(j));
    }
    Some(match key.code {
        KeyCode::Char(' ') => Action::Stop,
        KeyCode::Char('e') => Action::Enable,
        KeyCode::Char('d') => Action::Disable,
        KeyCode::Char('r') => Action::ResetFault,
        KeyCode::Char('q') => Action::Quit,
        KeyCode::Char('?') | KeyCode::F(1) => Action::Help,
        KeyCode::Char('f') => Action::ToggleFrame,
        KeyCode::Char('m') => Action::ToggleJointMode,
        KeyCode::Char(c @ '1'..='6') => Action::SelectJoint(c as usize - '1' as usize),
        KeyCode::Char('+') | KeyCode::Char('=') => Action::SpeedUp,
        KeyCode::Char('-') | KeyCode::Char('_') => Action::SpeedDown,
        KeyCode::Tab => Action::NextView,
        KeyCode::Char('n') => Action::BusNode,
        KeyCode::Char('t') => Action::BusKind,
        KeyCode::Char('p') => Action::BusPause,
        _ => return None,
    })
}

/// Every key and what it does, for the help screen and docs/pendant.md.
pub const KEYMAP: &[(&str, &str)] = &[
    (
        "e",
        "enable: arm jogging (and enable the drives if disabled) - step 1 of 2",
    ),
    (
        "→ / ←",
        "jog +X / -X (joint mode: + / - the selected joint) - step 2, hold",
    ),
    (
        "↑ / ↓",
        "jog +Y / -Y (joint mode: select the previous / next joint)",
    ),
    ("PgUp / PgDn", "jog +Z / -Z"),
    ("u / j", "jog +RX / -RX (about X)"),
    ("i / k", "jog +RY / -RY"),
    ("o / l", "jog +RZ / -RZ"),
    ("space", "STOP: end the jog (decelerate) and disarm"),
    ("d", "disable: disarm and disable the drives (brakes)"),
    ("r", "reset a latched fault"),
    ("f", "jog frame: base / tool"),
    ("m", "joint mode on / off"),
    ("1 … 6", "select the joint (and joint mode)"),
    ("+ / -", "speed up / down in steps of 10 % of the limit"),
    (
        "Tab",
        "next view: arm, plots, bus (when they do not all fit)",
    ),
    ("n / t / p", "bus log: node filter / kind filter / pause"),
    ("?", "this help"),
    ("q, Ctrl-C", "quit (stops a jog first)"),
];

/// The one-line reminder at the bottom, most important first (it is cut at the right edge).
pub const HELP_LINE: &str = "␣ STOP  e enable  ? help  q quit  ←→↑↓ PgUp/PgDn XYZ  u/j i/k o/l rot  f frame  m joint  +/- speed  r reset  Tab view";

#[cfg(test)]
mod tests {
    use super::*;
    use crossterm::event::{KeyEventKind, KeyEventState};

    fn key(code: KeyCode) -> KeyEvent {
        KeyEvent::new(code, KeyModifiers::NONE)
    }

    #[test]
    fn every_jog_key_is_a_distinct_axis_and_sign() {
        let codes = [
            KeyCode::Right,
            KeyCode::Left,
            KeyCode::Up,
            KeyCode::Down,
            KeyCode::PageUp,
            KeyCode::PageDown,
            KeyCode::Char('u'),
            KeyCode::Char('j'),
            KeyCode::Char('i'),
            KeyCode::Char('k'),
            KeyCode::Char('o'),
            KeyCode::Char('l'),
        ];
        let keys: Vec<JogKey> = codes.iter().map(|&c| jog_key(c).unwrap()).collect();
        for (i, a) in keys.iter().enumerate() {
            assert_eq!(a.axis.index(), i / 2);
            assert_eq!(a.positive, i % 2 == 0, "{:?}", codes[i]);
            assert_eq!(action(&key(codes[i])), Some(Action::Jog(*a)));
        }
        assert_eq!(keys[9].sign(), -1.0);
        assert_eq!(keys[4].axis.label(), "Z");
    }

    #[test]
    fn commands_and_quit() {
        assert_eq!(action(&key(KeyCode::Char(' '))), Some(Action::Stop));
        assert_eq!(action(&key(KeyCode::Char('e'))), Some(Action::Enable));
        assert_eq!(action(&key(KeyCode::Char('r'))), Some(Action::ResetFault));
        assert_eq!(
            action(&key(KeyCode::Char('4'))),
            Some(Action::SelectJoint(3))
        );
        assert_eq!(action(&key(KeyCode::Char('7'))), None);
        assert_eq!(action(&key(KeyCode::Char('q'))), Some(Action::Quit));
        let ctrl_c = KeyEvent {
            code: KeyCode::Char('c'),
            modifiers: KeyModifiers::CONTROL,
            kind: KeyEventKind::Press,
            state: KeyEventState::NONE,
        };
        assert_eq!(action(&ctrl_c), Some(Action::Quit));
        // Ctrl with a jog key does nothing (no accidental motion from a shortcut).
        let ctrl_right = KeyEvent::new(KeyCode::Right, KeyModifiers::CONTROL);
        assert_eq!(action(&ctrl_right), None);
    }

    #[test]
    fn the_keymap_names_every_action_key() {
        let text: String = KEYMAP.iter().map(|(k, w)| format!("{k} {w}\n")).collect();
        for needle in [
            "space", "PgUp", "u / j", "Ctrl-C", "Tab", "1 … 6", "+ / -", "?",
        ] {
            assert!(text.contains(needle), "{needle}");
        }
        assert!(HELP_LINE.starts_with("␣ STOP"));
    }

    /// The key map of docs/pendant.md is this table, row for row.
    #[test]
    fn the_readme_shows_this_keymap() {
        let readme = include_str!("../../docs/pendant.md");
        for (k, what) in KEYMAP {
            let row = format!("| `{k}` | {what} |");
            assert!(readme.contains(&row), "docs/pendant.md lacks the row {row}");
        }
    }
}
