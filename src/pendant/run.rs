//! The thin shell: connect, take over the terminal, loop (drain the socket, read keys, send
//! what the model asks, redraw at 25 Hz), and give the terminal back — on `q`, Ctrl-C,
//! SIGTERM/SIGHUP, a socket error and a panic alike.

use super::hold::HoldMode;
use super::keys;
use super::link::{spawn_iface, Connected, Incoming, Link};
use super::state::{BusSource, Model};
use super::view;
use crate::api::protocol::Request;
use crossterm::event::{
    self, Event, KeyEventKind, KeyboardEnhancementFlags, PopKeyboardEnhancementFlags,
    PushKeyboardEnhancementFlags,
};
use crossterm::{cursor, execute, terminal};
use ratatui::backend::CrosstermBackend;
use ratatui::Terminal;
use std::io::{IsTerminal, Stdout};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, TryRecvError};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Redraw period (25 Hz: at least the 20 Hz the pendant promises, with room on a busy host).
const DRAW: Duration = Duration::from_millis(40);
/// Longest wait for a key before the loop looks at the socket and the jog window again.
const POLL: Duration = Duration::from_millis(10);

/// What `urcan pendant` was asked for.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// The bridge's control socket (None: the one `urcan status` would find).
    pub socket: Option<PathBuf>,
    /// Read the frames from this CAN interface instead of having the bridge relay them.
    pub iface: Option<String>,
}

/// The terminal is ours (raw, alternate screen): set while it must be given back.
static ACTIVE: AtomicBool = AtomicBool::new(false);
/// Keyboard enhancement flags were pushed and must be popped.
static ENHANCED: AtomicBool = AtomicBool::new(false);

/// Gives the terminal back; safe to call twice (the panic hook and the guard both do).
fn restore() {
    if !ACTIVE.swap(false, Ordering::SeqCst) {
        return;
    }
    let mut out = std::io::stdout();
    if ENHANCED.swap(false, Ordering::SeqCst) {
        let _ = execute!(out, PopKeyboardEnhancementFlags);
    }
    let _ = execute!(
        out,
        event::DisableFocusChange,
        cursor::Show,
        terminal::LeaveAlternateScreen
    );
    let _ = terminal::disable_raw_mode();
}

/// Owns the terminal while it lives.
struct TerminalGuard {
    term: Terminal<CrosstermBackend<Stdout>>,
    hold: HoldMode,
}

impl TerminalGuard {
    fn enter() -> Result<Self, String> {
        if !std::io::stdin().is_terminal() || !std::io::stdout().is_terminal() {
            return Err("urcan pendant needs a terminal (stdin and stdout)".into());
        }
        terminal::enable_raw_mode().map_err(|e| format!("terminal raw mode: {e}"))?;
        ACTIVE.store(true, Ordering::SeqCst);
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            restore();
            previous(info);
        }));
        let mut out = std::io::stdout();
        execute!(
            out,
            terminal::EnterAlternateScreen,
            cursor::Hide,
            event::EnableFocusChange
        )
        .map_err(|e| {
            restore();
            format!("terminal setup: {e}")
        })?;
        // Key releases where the terminal can report them (kitty protocol); the 150 ms
        // window elsewhere.
        let hold = if terminal::supports_keyboard_enhancement().unwrap_or(false)
            && execute!(
                out,
                PushKeyboardEnhancementFlags(
                    KeyboardEnhancementFlags::DISAMBIGUATE_ESCAPE_CODES
                        | KeyboardEnhancementFlags::REPORT_EVENT_TYPES
                )
            )
            .is_ok()
        {
            ENHANCED.store(true, Ordering::SeqCst);
            HoldMode::Release
        } else {
            HoldMode::Window
        };
        let term = Terminal::new(CrosstermBackend::new(out)).map_err(|e| {
            restore();
            format!("terminal: {e}")
        })?;
        Ok(Self { term, hold })
    }
}

impl Drop for TerminalGuard {
    fn drop(&mut self) {
        restore();
    }
}

/// The terminal on stdin has hung up (its window closed, the tmux server killed). crossterm 0.28
/// would then spin in its read loop (a hung-up tty reads 0 bytes forever, at full CPU), so the
/// loop checks before each wait for a key, and [`spawn_hangup_watchdog`] ends the process if a
/// hang-up catches the loop inside crossterm anyway.
fn hung_up() -> bool {
    let mut p = libc::pollfd {
        fd: 0,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd, a zero timeout.
    #[allow(unsafe_code)]
    let n = unsafe { libc::poll(&mut p, 1, 0) };
    n > 0 && p.revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0
}

/// Exits the process a second after the terminal hung up, should the UI loop not have quit by
/// itself by then (nobody can see or press anything; the bridge stops a jog of a client that
/// disconnects).
fn spawn_hangup_watchdog() {
    let _ = std::thread::Builder::new()
        .name("urcan-pendant-tty".into())
        .spawn(|| loop {
            std::thread::sleep(Duration::from_millis(250));
            if hung_up() {
                std::thread::sleep(Duration::from_secs(1));
                std::process::exit(1);
            }
        });
}

/// What the operator reads after the pendant lost its bridge.
fn lost(path: &Path, why: &str, jogging: bool) -> String {
    format!(
        "connection to the bridge at {} lost ({why}). DEADMAN: the pendant can no longer renew {}; the bridge stops a jog within its 100 ms deadman and a client's disconnect stops it at once",
        path.display(),
        if jogging { "the jog that was in progress" } else { "any jog" }
    )
}

/// `urcan pendant`.
pub fn run(opts: &Options) -> Result<(), String> {
    let path = match &opts.socket {
        Some(p) => p.clone(),
        None => crate::api::client::find_socket()?,
    };
    // Connect before taking the terminal, so that "no bridge" is a plain error message.
    let (conn, relay_error) = Connected::open(&path, opts.iface.is_none())?;
    let source = match (&opts.iface, relay_error) {
        (Some(i), _) => BusSource::Iface(i.clone()),
        (None, None) => BusSource::Relay,
        (None, Some(e)) => BusSource::None(e),
    };
    let signalled = Arc::new(AtomicBool::new(false));
    for sig in [
        signal_hook::consts::SIGTERM,
        signal_hook::consts::SIGHUP,
        signal_hook::consts::SIGINT,
    ] {
        signal_hook::flag::register(sig, signalled.clone())
            .map_err(|e| format!("signal handler: {e}"))?;
    }
    let mut guard = TerminalGuard::enter()?;
    spawn_hangup_watchdog();
    let (tx, rx) = std::sync::mpsc::channel();
    let info = conn.info.clone();
    let status = conn.status.clone();
    let mut link = conn.start(tx.clone());
    if let Some(i) = &opts.iface {
        spawn_iface(i.clone(), tx);
    }
    let mut model = Model::new(path.display().to_string(), info, guard.hold, source);
    if let Some(s) = status {
        model.on_telemetry(s);
    }
    let r = event_loop(
        &mut guard.term,
        &mut model,
        &mut link,
        &rx,
        &signalled,
        &path,
    );
    drop(guard);
    r
}

/// Sends requests; a failure is the socket lost.
fn send(link: &mut Link, reqs: Vec<Request>, path: &Path, jogging: bool) -> Result<(), String> {
    for r in reqs {
        link.send(&r).map_err(|e| lost(path, &e, jogging))?;
    }
    Ok(())
}

fn event_loop(
    term: &mut Terminal<CrosstermBackend<Stdout>>,
    model: &mut Model,
    link: &mut Link,
    rx: &Receiver<Incoming>,
    signalled: &AtomicBool,
    path: &Path,
) -> Result<(), String> {
    let mut last_draw: Option<Instant> = None;
    loop {
        loop {
            let m = match rx.try_recv() {
                Ok(m) => m,
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    return Err(lost(path, "reader stopped", model.hold.active().is_some()))
                }
            };
            match m {
                Incoming::Telemetry(s) => {
                    let r = model.on_telemetry(*s);
                    send(link, r, path, false)?;
                }
                Incoming::Event { kind, text } => model.on_event(&kind, text),
                Incoming::Frames(f, lost) => model.on_frames(&f, lost),
                Incoming::Reply {
                    id,
                    ok,
                    code,
                    message,
                } => {
                    if let Some(what) = link.answered(id) {
                        if !ok {
                            model.on_refused(what, &code, &message);
                        }
                    }
                }
                Incoming::Closed(why) => {
                    return Err(lost(path, &why, model.hold.active().is_some()))
                }
                Incoming::BusError(e) => model.on_bus_error(e),
            }
        }
        if signalled.load(Ordering::Relaxed) {
            let r = model.on_action(keys::Action::Quit, Instant::now());
            let _ = send(link, r, path, false);
            return Ok(());
        }
        let mut wait = POLL;
        loop {
            if hung_up() {
                let _ = send(
                    link,
                    model.on_action(keys::Action::Quit, Instant::now()),
                    path,
                    false,
                );
                return Err("the terminal hung up".into());
            }
            if !event::poll(wait).map_err(|e| format!("terminal: {e}"))? {
                break;
            }
            wait = Duration::ZERO;
            let now = Instant::now();
            let jogging = model.hold.active().is_some();
            let reqs = match event::read().map_err(|e| format!("terminal: {e}"))? {
                Event::Key(k) if k.kind == KeyEventKind::Release => {
                    if let Some(j) = keys::jog_key(k.code) {
                        model.on_release(j);
                    }
                    Vec::new()
                }
                Event::Key(k) => match keys::action(&k) {
                    Some(a) => model.on_action(a, now),
                    None => Vec::new(),
                },
                Event::FocusLost => model.on_focus_lost(),
                Event::Resize(..) => {
                    last_draw = None;
                    Vec::new()
                }
                _ => Vec::new(),
            };
            send(link, reqs, path, jogging)?;
        }
        let jogging = model.hold.active().is_some();
        let due = model.tick(Instant::now());
        send(link, due, path, jogging)?;
        if model.quit {
            return Ok(());
        }
        if last_draw.is_none_or(|t| t.elapsed() >= DRAW) {
            term.draw(|f| view::render(model, f.area(), f.buffer_mut()))
                .map_err(|e| format!("terminal: {e}"))?;
            last_draw = Some(Instant::now());
        }
    }
}
