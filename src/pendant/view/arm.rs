//! The arm panel: per joint q, q̇, τ, τm, isq, position and torque against their limits, the
//! drive's CiA 402 state; the TCP pose (mm, rotation vector, RPY); jog frame, mode and speed;
//! warnings; the fault with its text; the latest events. Angles in degrees (as UR's pendant
//! shows them), the rotation vector in rad (as UR writes poses).

use super::JOINT_COLORS;
use crate::pendant::snapshot::{Joint, Snapshot};
use crate::pendant::state::Model;
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Paragraph, Widget};

/// Rows the panel needs for everything but the events (borders included).
pub const HEIGHT: u16 = 22;
/// Its width in the wide layout.
pub const WIDE_WIDTH: u16 = 104;

/// Width of the fixed columns of a joint row (J, q, qd, τ, τm, isq and the gaps).
const FIXED: usize = 44;
/// Width kept for the state column.
const STATE: usize = 11;

/// A short CiA 402 state name.
fn state_label(s: Option<&str>) -> (&'static str, Color) {
    match s {
        Some("operation_enabled") => ("enabled", Color::Green),
        Some("switch_on_disabled") => ("sw-on disab", Color::Yellow),
        Some("ready_to_switch_on") => ("ready", Color::Yellow),
        Some("switched_on") => ("switched on", Color::Yellow),
        Some("quick_stop_active") => ("quick stop", Color::Red),
        Some("fault_reaction_active") => ("fault react", Color::Red),
        Some("fault") => ("FAULT", Color::Red),
        Some("not_ready_to_switch_on") => ("not ready", Color::Yellow),
        Some(_) => ("?", Color::Gray),
        None => ("-", Color::DarkGray),
    }
}

/// `[──●───]`: where `q` is between `lo` and `hi`; yellow within 10 % of either end.
fn position_bar(q: f64, lo: f64, hi: f64, width: usize) -> Span<'static> {
    let inner = width.saturating_sub(2).max(1);
    let f = ((q - lo) / (hi - lo)).clamp(0.0, 1.0);
    let f = if f.is_finite() { f } else { 0.5 };
    let at = (f * (inner - 1) as f64).round() as usize;
    let track: String = (0..inner)
        .map(|i| if i == at { '●' } else { '─' })
        .collect();
    let near = !(0.1..=0.9).contains(&f);
    Span::styled(
        format!("[{track}]"),
        Style::default().fg(if near { Color::Yellow } else { Color::Gray }),
    )
}

/// `|███···|`: |τ| as a fraction of the torque limit; red at 80 % or when clamped.
fn torque_bar(tau: f64, limit: f64, saturated: bool, width: usize) -> Span<'static> {
    let inner = width.saturating_sub(2).max(1);
    let f = (tau.abs() / limit).clamp(0.0, 1.0);
    let f = if f.is_finite() { f } else { 0.0 };
    let n = (f * inner as f64).round() as usize;
    let fill: String = (0..inner).map(|i| if i < n { '█' } else { '·' }).collect();
    let c = if saturated || f >= 0.8 {
        Color::Red
    } else if f >= 0.5 {
        Color::Yellow
    } else {
        Color::Green
    };
    Span::styled(format!("|{fill}|"), Style::default().fg(c))
}

/// Widths of the two bars in a row `inner` cells wide.
fn bar_widths(inner: usize) -> (usize, usize) {
    let free = inner.saturating_sub(FIXED + STATE + 2).max(12);
    let pos = (free * 11 / 20).max(6);
    (pos, free.saturating_sub(pos).max(6))
}

fn header_row(pos: usize, tau: usize) -> Line<'static> {
    Line::from(Span::styled(
        format!(
            "{:<2} {:>8} {:>7} {:>7} {:>7} {:>6}  {:<pos$} {:<tau$} {}",
            "J", "q °", "qd °/s", "τ N·m", "τm N·m", "isq A", "position", "torque", "CiA 402"
        ),
        Style::default().add_modifier(Modifier::BOLD),
    ))
}

fn joint_row(
    i: usize,
    j: &Joint,
    cfg: &crate::config::Joint,
    pos: usize,
    tau: usize,
) -> Line<'static> {
    let (state, sc) = state_label(j.state.as_deref());
    Line::from(vec![
        Span::styled(format!("J{}", i + 1), Style::default().fg(JOINT_COLORS[i])),
        Span::raw(format!(
            " {:>8.2} {:>7.2} {:>7.2} {:>7.3} {:>6.2}  ",
            j.q.to_degrees(),
            j.qd.to_degrees(),
            j.tau,
            j.tau_m,
            j.isq
        )),
        position_bar(j.q, cfg.position_limits[0], cfg.position_limits[1], pos),
        Span::raw(" "),
        torque_bar(j.tau, cfg.torque_limit, j.saturated, tau),
        Span::raw(" "),
        Span::styled(state, Style::default().fg(sc)),
    ])
}

fn tcp_lines(s: &Snapshot) -> Vec<Line<'static>> {
    let p = s.tcp.position.map(|x| x * 1e3);
    let r = s.tcp.rotvec;
    let rpy = s.tcp.rpy().map(f64::to_degrees);
    vec![
        Line::from(vec![
            Span::styled("TCP mm  ", Style::default().add_modifier(Modifier::BOLD)),
            Span::raw(format!(
                "x {:>8.2}  y {:>8.2}  z {:>8.2}   speed {:>6.1} mm/s",
                p[0],
                p[1],
                p[2],
                s.motion.tcp_speed * 1e3
            )),
        ]),
        Line::from(format!(
            "rotvec  rx {:>7.4}  ry {:>7.4}  rz {:>7.4} rad",
            r[0], r[1], r[2]
        )),
        Line::from(format!(
            "RPY     r {:>8.2}  p {:>8.2}  y {:>8.2} °",
            rpy[0], rpy[1], rpy[2]
        )),
    ]
}

fn jog_line(m: &Model) -> Line<'static> {
    let st = &m.settings;
    let what = if st.joint_mode {
        format!(
            "joint J{} · {} % = {:.3} rad/s",
            st.joint + 1,
            st.speed_pct,
            m.joint_speed(st.joint)
        )
    } else {
        let (l, a) = m.cartesian_speed();
        format!(
            "{} · {} % = {:.0} mm/s, {:.2} rad/s",
            match st.frame {
                crate::api::protocol::Frame::Base => "base",
                crate::api::protocol::Frame::Tool => "tool",
            },
            st.speed_pct,
            l * 1e3,
            a
        )
    };
    let source = m
        .snap
        .as_ref()
        .map_or("-".to_string(), |s| s.motion.source.clone());
    Line::from(vec![
        Span::styled("jog  ", Style::default().add_modifier(Modifier::BOLD)),
        Span::styled(what, Style::default().fg(Color::Cyan)),
        Span::raw(format!(" · {} · source {source}", m.hold.mode().label())),
    ])
}

fn warnings_line(s: &Snapshot) -> Line<'static> {
    let mut spans = vec![Span::styled(
        "warnings ",
        Style::default().add_modifier(Modifier::BOLD),
    )];
    let ws = s
        .motion
        .jog
        .as_ref()
        .map(|j| j.warnings.as_slice())
        .unwrap_or(&[]);
    if ws.is_empty() {
        spans.push(Span::styled("none", Style::default().fg(Color::DarkGray)));
    }
    for (k, w) in ws.iter().enumerate() {
        if k > 0 {
            spans.push(Span::raw("; "));
        }
        let c = if w.is_stop() {
            Color::Red
        } else {
            Color::Yellow
        };
        spans.push(Span::styled(w.text(), Style::default().fg(c)));
    }
    Line::from(spans)
}

fn fault_line(s: &Snapshot) -> Line<'static> {
    let text = s
        .fault_text
        .clone()
        .or_else(|| s.motion.controller_fault.clone());
    match text {
        Some(t) => Line::from(vec![
            Span::styled(
                format!("FAULT: {t}"),
                Style::default().fg(Color::Red).add_modifier(Modifier::BOLD),
            ),
            Span::raw("  (r: reset)"),
        ]),
        None => Line::from(vec![
            Span::styled("fault ", Style::default().add_modifier(Modifier::BOLD)),
            Span::styled("none", Style::default().fg(Color::DarkGray)),
            Span::raw(format!(
                "   cycles {}  TPDO missing {}  EMCY {}",
                s.stats.cycles, s.stats.tpdo_missing, s.stats.emcy
            )),
        ]),
    }
}

/// Draws the panel.
pub fn render(m: &Model, area: Rect, buf: &mut Buffer) {
    let block = Block::bordered().title(Line::from(vec![
        Span::raw(" Arm "),
        Span::styled(
            format!("{} ", m.info.config.name),
            Style::default().fg(Color::DarkGray),
        ),
    ]));
    let inner = block.inner(area);
    block.render(area, buf);
    let Some(s) = &m.snap else {
        Paragraph::new(format!(
            "waiting for telemetry from {} (the bridge is booting)",
            m.socket
        ))
        .render(inner, buf);
        return;
    };
    let (pos, tau) = bar_widths(inner.width as usize);
    let mut lines = vec![header_row(pos, tau)];
    for (i, (j, c)) in s
        .joints
        .iter()
        .zip(&m.info.config.joints)
        .enumerate()
        .take(6)
    {
        lines.push(joint_row(i, j, c, pos, tau));
    }
    lines.push(Line::from(""));
    lines.extend(tcp_lines(s));
    lines.push(jog_line(m));
    lines.push(warnings_line(s));
    lines.push(fault_line(s));
    let room = (inner.height as usize).saturating_sub(lines.len() + 1);
    if room > 0 {
        lines.push(Line::from(Span::styled(
            "events",
            Style::default().add_modifier(Modifier::BOLD),
        )));
        let skip = m.events.len().saturating_sub(room);
        for (text, err) in m.events.iter().skip(skip) {
            let st = if *err {
                Style::default().fg(Color::Red)
            } else {
                Style::default().fg(Color::DarkGray)
            };
            lines.push(Line::from(Span::styled(text.clone(), st)));
        }
    }
    Paragraph::new(lines).render(inner, buf);
}
