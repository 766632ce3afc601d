//! The pendant's model: what the bridge last said (telemetry, events, frames) and what the
//! operator has set (armed or not, frame, joint mode, speed, view). Pure: every input is a
//! method call with the time passed in, every output is the requests to send, so the safety
//! rules below are unit-tested without a terminal or a socket.
//!
//! Safety rules, as a three-position enabling device would have them:
//! - The pendant starts **disarmed** and sends no motion request by itself: moving takes two
//!   deliberate steps, `e` (arm, enabling the drives if they are disabled) and then a held jog
//!   key.
//! - Stop (space) ends the jog and disarms; so do disable, a fault, the bridge leaving Running
//!   for any reason, and focus loss (a release could be missed).
//! - A refused jog ends the hold, so a refusal is shown once, not renewed 40 times a second.

use super::bus::BusMonitor;
use super::history::History;
use super::hold::{Hold, HoldMode, Tick};
use super::keys::{Action, Axis, JogKey};
use super::rates::predicted_rates;
use super::snapshot::{BridgeInfo, Snapshot};
use crate::api::protocol::{Frame, Request};
use crate::bridge::budget::Budget;
use std::collections::{BTreeMap, VecDeque};
use std::time::Instant;

/// Which panel a narrow terminal shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// Joints, TCP, jog settings, warnings, fault.
    Arm,
    /// Tracking error and TCP speed.
    Plots,
    /// Decoded frames, rates, load.
    Bus,
}

impl View {
    fn next(self) -> Self {
        match self {
            View::Arm => View::Plots,
            View::Plots => View::Bus,
            View::Bus => View::Arm,
        }
    }
}

/// How loud a message is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Confirmation.
    Info,
    /// Refused by the pendant itself.
    Warn,
    /// Refused by the bridge, or a fault.
    Error,
}

/// The line above the key reminder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    /// What happened.
    pub text: String,
    /// How loud.
    pub level: Level,
}

/// The operator's jog settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Frame of Cartesian jogs.
    pub frame: Frame,
    /// Jog one joint instead of the TCP.
    pub joint_mode: bool,
    /// The joint of joint mode, 0..6.
    pub joint: usize,
    /// Speed, % of the jog limit (10..=100 in steps of 10).
    pub speed_pct: u32,
}

/// Where the frames come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusSource {
    /// The bridge relays them over the socket.
    Relay,
    /// Read from a CAN interface by the pendant.
    Iface(String),
    /// None, and why.
    None(String),
}

/// Events kept for the view.
const EVENTS: usize = 100;

/// Everything the view draws.
#[derive(Debug, Clone)]
pub struct Model {
    /// The control socket's path.
    pub socket: String,
    /// The bridge's configuration.
    pub info: BridgeInfo,
    /// Its bus budget (`urcan busload` for its mode).
    pub budget: Budget,
    /// Frames per second per COB-ID the budget implies.
    pub predicted: BTreeMap<u16, f64>,
    /// The latest telemetry.
    pub snap: Option<Snapshot>,
    /// Plot data.
    pub history: History,
    /// Bus view data.
    pub bus: BusMonitor,
    /// Where the frames come from.
    pub bus_source: BusSource,
    /// Master events, newest last: text and whether it is an error.
    pub events: VecDeque<(String, bool)>,
    /// Jog settings.
    pub settings: Settings,
    /// Step 1 of 2 taken: jog keys move the arm.
    pub armed: bool,
    /// Hold-to-jog.
    pub hold: Hold,
    /// The panel shown when they do not all fit.
    pub view: View,
    /// The key map is shown.
    pub help: bool,
    /// The last message.
    pub message: Option<Message>,
    /// Leave.
    pub quit: bool,
}

/// Master event kinds shown as errors.
fn is_error_kind(kind: &str) -> bool {
    ["fault", "emcy", "lost", "timeout", "error", "missing"]
        .iter()
        .any(|k| kind.contains(k))
        && kind != "fault_reset"
}

impl Model {
    /// Disarmed, Cartesian base-frame jogging at 10 %, arm view.
    pub fn new(socket: String, info: BridgeInfo, hold: HoldMode, bus_source: BusSource) -> Self {
        let budget = crate::bridge::budget::compute(&info.config, info.csp);
        let predicted = predicted_rates(&info.config, info.csp);
        let mut nodes: Vec<u8> = info.config.joints.iter().map(|j| j.node_id).collect();
        nodes.push(info.config.bus.master_node_id);
        Self {
            socket,
            budget,
            predicted,
            info,
            snap: None,
            history: History::default(),
            bus: BusMonitor::new(nodes),
            bus_source,
            events: VecDeque::new(),
            settings: Settings {
                frame: Frame::Base,
                joint_mode: false,
                joint: 0,
                speed_pct: 10,
            },
            armed: false,
            hold: Hold::new(hold),
            view: View::Arm,
            help: false,
            message: None,
            quit: false,
        }
    }

    fn say(&mut self, level: Level, text: impl Into<String>) {
        self.message = Some(Message {
            text: text.into(),
            level,
        });
    }

    /// The master phase, `?` before the first telemetry.
    pub fn phase(&self) -> &str {
        self.snap.as_ref().map_or("?", |s| s.phase.as_str())
    }

    /// Speed of a Cartesian jog now: (m/s, rad/s).
    pub fn cartesian_speed(&self) -> (f64, f64) {
        let f = f64::from(self.settings.speed_pct) / 100.0;
        let l = &self.info.jog_limits;
        (f * l.tcp_speed, f * l.angular_speed)
    }

    /// Speed of a joint jog of joint `j` now, rad/s.
    pub fn joint_speed(&self, j: usize) -> f64 {
        let f = f64::from(self.settings.speed_pct) / 100.0;
        let limit = self
            .info
            .config
            .joints
            .get(j)
            .map_or(0.0, |x| x.velocity_limit);
        f * limit * self.info.jog_limits.joint_velocity_fraction
    }

    /// The request a held jog key sends with the current settings.
    pub fn jog_request(&self, key: JogKey) -> Request {
        if self.settings.joint_mode {
            let j = self.settings.joint;
            return Request::JogJoint {
                joint: j + 1,
                speed: key.sign() * self.joint_speed(j),
            };
        }
        let (lin, ang) = self.cartesian_speed();
        let (mut linear, mut angular) = ([0.0; 3], [0.0; 3]);
        let i = key.axis.index();
        if i < 3 {
            linear[i] = key.sign() * lin;
        } else {
            angular[i - 3] = key.sign() * ang;
        }
        Request::Jog {
            linear,
            angular,
            frame: self.settings.frame,
        }
    }

    /// Ends the hold and disarms; the stop to send if a jog was under way.
    fn disarm(&mut self) -> Vec<Request> {
        self.armed = false;
        if self.hold.cancel() {
            vec![Request::JogStop]
        } else {
            Vec::new()
        }
    }

    /// A key press or auto-repeat.
    pub fn on_action(&mut self, a: Action, now: Instant) -> Vec<Request> {
        match a {
            Action::Jog(k) => {
                if !self.armed {
                    self.say(
                        Level::Warn,
                        "not enabled: press e first (two steps: e, then hold a jog key)",
                    );
                    return Vec::new();
                }
                if self.phase() != "running" {
                    let p = self.phase().to_string();
                    self.say(Level::Warn, format!("cannot jog: the bridge is {p}"));
                    return Vec::new();
                }
                if !self.settings.joint_mode {
                    self.hold.press(k, now);
                    return Vec::new();
                }
                match k.axis {
                    Axis::X => self.hold.press(k, now),
                    Axis::Y => {
                        let j = self.settings.joint;
                        let j = if k.positive {
                            j.saturating_sub(1)
                        } else {
                            (j + 1).min(5)
                        };
                        return self.on_action(Action::SelectJoint(j), now);
                    }
                    _ => self.say(
                        Level::Warn,
                        format!(
                            "joint mode: ←/→ jog J{}, ↑/↓ or 1-6 select, m for Cartesian",
                            self.settings.joint + 1
                        ),
                    ),
                }
                Vec::new()
            }
            Action::Stop => {
                self.disarm();
                self.say(
                    Level::Info,
                    "STOP: jog stopped, disarmed (e to enable again)",
                );
                // Always sent: a stop key must act even if this pendant did not start the jog.
                vec![Request::JogStop]
            }
            Action::Enable => match self.phase() {
                "running" => {
                    self.armed = true;
                    self.say(Level::Info, "ENABLED: hold a jog key to move");
                    Vec::new()
                }
                "disabled" => {
                    self.armed = true;
                    self.say(Level::Info, "enabling the drives; then hold a jog key");
                    vec![Request::Enable]
                }
                "fault" => {
                    self.say(Level::Warn, "reset the fault first (r)");
                    Vec::new()
                }
                p => {
                    let p = p.to_string();
                    self.say(
                        Level::Warn,
                        format!("cannot enable while the bridge is {p}"),
                    );
                    Vec::new()
                }
            },
            Action::Disable => {
                let mut out = self.disarm();
                out.push(Request::Disable);
                self.say(Level::Info, "disabling the drives (brakes)");
                out
            }
            Action::ResetFault => {
                self.say(Level::Info, "resetting the fault");
                vec![Request::ResetFault]
            }
            Action::Quit => {
                self.quit = true;
                self.disarm()
            }
            Action::Help => {
                self.help = !self.help;
                Vec::new()
            }
            Action::ToggleFrame => {
                self.settings.frame = match self.settings.frame {
                    Frame::Base => Frame::Tool,
                    Frame::Tool => Frame::Base,
                };
                Vec::new()
            }
            Action::ToggleJointMode => {
                self.settings.joint_mode = !self.settings.joint_mode;
                self.end_hold()
            }
            Action::SelectJoint(j) => {
                self.settings.joint = j.min(5);
                self.settings.joint_mode = true;
                self.end_hold()
            }
            Action::SpeedUp => {
                self.settings.speed_pct = (self.settings.speed_pct + 10).min(100);
                Vec::new()
            }
            Action::SpeedDown => {
                self.settings.speed_pct = self.settings.speed_pct.saturating_sub(10).max(10);
                Vec::new()
            }
            Action::NextView => {
                self.view = self.view.next();
                Vec::new()
            }
            Action::BusNode => {
                self.bus.next_node();
                Vec::new()
            }
            Action::BusKind => {
                self.bus.next_kind();
                Vec::new()
            }
            Action::BusPause => {
                self.bus.toggle_pause();
                Vec::new()
            }
        }
    }

    /// Changing what a held key means ends the hold (the key must be pressed again).
    fn end_hold(&mut self) -> Vec<Request> {
        if self.hold.cancel() {
            vec![Request::JogStop]
        } else {
            Vec::new()
        }
    }

    /// A jog key was released (terminals with release events).
    pub fn on_release(&mut self, key: JogKey) {
        self.hold.release(key);
    }

    /// The terminal lost focus: a release may never arrive, so the hold ends.
    pub fn on_focus_lost(&mut self) -> Vec<Request> {
        self.end_hold()
    }

    /// Renewals and stops due at `now`.
    pub fn tick(&mut self, now: Instant) -> Vec<Request> {
        match self.hold.tick(now) {
            Tick::Idle => Vec::new(),
            Tick::Send(k) => vec![self.jog_request(k)],
            Tick::Stop => vec![Request::JogStop],
        }
    }

    /// A telemetry snapshot. The bridge leaving Running disarms.
    pub fn on_telemetry(&mut self, s: Snapshot) -> Vec<Request> {
        self.history.push(&s);
        let before = self.phase().to_string();
        let now = s.phase.clone();
        let fault = s.fault_text.clone();
        self.snap = Some(s);
        if now != before && ["fault", "stopping", "stopped", "disabled"].contains(&now.as_str()) {
            let out = if self.armed || self.hold.active().is_some() {
                self.disarm()
            } else {
                Vec::new()
            };
            match (now.as_str(), fault) {
                ("fault", Some(f)) => self.say(Level::Error, format!("FAULT: {f} (r to reset)")),
                (p, _) => self.say(Level::Warn, format!("the bridge is {p}: disarmed")),
            }
            return out;
        }
        Vec::new()
    }

    /// A master event.
    pub fn on_event(&mut self, kind: &str, text: String) {
        if self.events.len() == EVENTS {
            self.events.pop_front();
        }
        self.events.push_back((text, is_error_kind(kind)));
    }

    /// Relayed or read frames, and how many were lost before them.
    pub fn on_frames(&mut self, frames: &[crate::api::tap::TappedFrame], lost: u64) {
        self.bus.push(frames, lost);
    }

    /// The CAN interface cannot be read.
    pub fn on_bus_error(&mut self, why: String) {
        self.say(Level::Error, format!("bus: {why}"));
        self.bus_source = BusSource::None(why);
    }

    /// The bridge refused a request: say so; a refused jog ends the hold.
    pub fn on_refused(&mut self, what: &str, code: &str, message: &str) {
        if what.starts_with("jog") {
            self.hold.cancel();
        }
        self.say(Level::Error, format!("{what} refused ({code}): {message}"));
    }
}

/// Models and snapshots for the tests of this module and of the view.
#[cfg(test)]
pub(crate) mod testing {
    use super::*;
    use crate::config::Config;
    use crate::control::JogLimits;
    use crate::pendant::snapshot::Joint;

    /// A disarmed pendant on the UR5 preset (CST), 150 ms jog window, frames relayed.
    pub(crate) fn model() -> Model {
        let info = BridgeInfo {
            config: Config::preset("ur5").unwrap(),
            csp: false,
            jog_limits: JogLimits::default(),
        };
        Model::new(
            "/tmp/t.sock".into(),
            info,
            HoldMode::Window,
            BusSource::Relay,
        )
    }

    /// Six joints at the home pose, in `phase`.
    pub(crate) fn running(phase: &str) -> Snapshot {
        let home = crate::control::trajectory::COMFORTABLE_POSE;
        Snapshot {
            phase: phase.into(),
            joints: home
                .iter()
                .map(|&q| Joint {
                    q,
                    q_ref: q + 1e-5,
                    tau: 10.0,
                    state: Some("operation_enabled".into()),
                    ..Joint::default()
                })
                .collect(),
            at_us: 1,
            ..Snapshot::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::testing::{model, running};
    use super::*;
    use std::time::Duration;

    const RIGHT: Action = Action::Jog(JogKey {
        axis: Axis::X,
        positive: true,
    });

    #[test]
    fn two_deliberate_steps_and_nothing_at_start() {
        let t0 = Instant::now();
        let mut m = model();
        assert!(m.on_telemetry(running("running")).is_empty());
        // Nothing is sent by itself, however long it runs.
        for k in 0..100 {
            assert!(m.tick(t0 + Duration::from_millis(10 * k)).is_empty());
        }
        // A jog key alone does nothing and says why.
        assert!(m.on_action(RIGHT, t0).is_empty());
        assert!(m.tick(t0).is_empty());
        assert!(m.message.as_ref().unwrap().text.contains("press e first"));
        // Step 1: arm (the bridge is running: no request). Step 2: the jog.
        assert!(m.on_action(Action::Enable, t0).is_empty());
        assert!(m.armed);
        m.on_action(RIGHT, t0);
        assert_eq!(
            m.tick(t0),
            vec![Request::Jog {
                linear: [0.025, 0.0, 0.0],
                angular: [0.0; 3],
                frame: Frame::Base
            }]
        );
        // Let go (no more repeats): one stop after the window.
        let out: Vec<Request> = (1..=20)
            .flat_map(|k| m.tick(t0 + Duration::from_millis(10 * k)))
            .filter(|r| *r == Request::JogStop)
            .collect();
        assert_eq!(out, vec![Request::JogStop]);
    }

    #[test]
    fn stop_disarms_and_faults_disarm() {
        let t0 = Instant::now();
        let mut m = model();
        m.on_telemetry(running("running"));
        m.on_action(Action::Enable, t0);
        m.on_action(RIGHT, t0);
        m.tick(t0);
        assert_eq!(m.on_action(Action::Stop, t0), vec![Request::JogStop]);
        assert!(!m.armed && m.hold.active().is_none());
        assert!(m.tick(t0 + Duration::from_millis(30)).is_empty());
        // Jogging again needs e again.
        m.on_action(RIGHT, t0);
        assert!(m.tick(t0).is_empty());
        // A fault while armed disarms and shows the text.
        m.on_action(Action::Enable, t0);
        m.on_action(RIGHT, t0);
        m.tick(t0);
        let mut f = running("fault");
        f.fault_text = Some("node 4: EMCY 0x2310".into());
        assert_eq!(m.on_telemetry(f), vec![Request::JogStop]);
        assert!(!m.armed);
        let msg = m.message.clone().unwrap();
        assert_eq!(msg.level, Level::Error);
        assert!(msg.text.contains("0x2310") && msg.text.contains("r to reset"));
        // Enable is refused by the pendant in Fault; reset goes to the bridge.
        assert!(m.on_action(Action::Enable, t0).is_empty());
        assert!(!m.armed);
        assert_eq!(
            m.on_action(Action::ResetFault, t0),
            vec![Request::ResetFault]
        );
        // Disabled: enable sends the command and arms.
        m.on_telemetry(running("disabled"));
        assert_eq!(m.on_action(Action::Enable, t0), vec![Request::Enable]);
        assert!(m.armed);
        m.on_telemetry(running("enabling"));
        assert!(
            m.armed,
            "enabling is the way to running, not a reason to disarm"
        );
    }

    #[test]
    fn speed_frame_and_joint_mode_shape_the_request() {
        let t0 = Instant::now();
        let mut m = model();
        m.on_telemetry(running("running"));
        m.on_action(Action::Enable, t0);
        for _ in 0..15 {
            m.on_action(Action::SpeedUp, t0);
        }
        assert_eq!(m.settings.speed_pct, 100);
        m.on_action(Action::ToggleFrame, t0);
        let rz = JogKey {
            axis: Axis::Rz,
            positive: false,
        };
        assert_eq!(
            m.jog_request(rz),
            Request::Jog {
                linear: [0.0; 3],
                angular: [0.0, 0.0, -1.0],
                frame: Frame::Tool
            }
        );
        for _ in 0..15 {
            m.on_action(Action::SpeedDown, t0);
        }
        assert_eq!(m.settings.speed_pct, 10);
        // Joint mode: ←/→ jog the selected joint at 10 % of its jog limit; ↑/↓ select.
        m.on_action(Action::SelectJoint(2), t0);
        let down = Action::Jog(JogKey {
            axis: Axis::Y,
            positive: false,
        });
        m.on_action(down, t0);
        assert_eq!(m.settings.joint, 3);
        let limit = m.info.config.joints[3].velocity_limit * 0.5;
        let left = JogKey {
            axis: Axis::X,
            positive: false,
        };
        match m.jog_request(left) {
            Request::JogJoint { joint, speed } => {
                assert_eq!(joint, 4);
                assert!((speed + 0.1 * limit).abs() < 1e-12);
            }
            r => panic!("{r:?}"),
        }
        // A rotation key in joint mode does not move.
        m.on_action(Action::Jog(rz), t0);
        assert!(m.tick(t0).is_empty());
        // Switching mode mid-jog stops it.
        m.on_action(Action::Jog(left), t0);
        assert!(!m.tick(t0).is_empty());
        assert_eq!(
            m.on_action(Action::ToggleJointMode, t0),
            vec![Request::JogStop]
        );
    }

    #[test]
    fn refusals_end_the_hold_and_quit_stops() {
        let t0 = Instant::now();
        let mut m = model();
        m.on_telemetry(running("running"));
        m.on_action(Action::Enable, t0);
        m.on_action(RIGHT, t0);
        m.tick(t0);
        m.on_refused("jog", "busy", "another client is commanding motion");
        assert!(m.hold.active().is_none());
        assert!(m.message.as_ref().unwrap().text.contains("busy"));
        m.on_action(RIGHT, t0);
        m.tick(t0);
        assert_eq!(m.on_action(Action::Quit, t0), vec![Request::JogStop]);
        assert!(m.quit);
        m.on_event("fault", "node 4: fault".into());
        m.on_event("fault_reset", "fault reset".into());
        assert_eq!(
            m.events.iter().map(|e| e.1).collect::<Vec<_>>(),
            vec![true, false]
        );
    }
}
