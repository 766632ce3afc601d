//! Drawing the model with ratatui into a [`Buffer`]: no terminal here, so every layout is
//! tested on ratatui's `TestBackend` at the sizes people use (80×24, 200×60).
//!
//! One layout rule: when the terminal is large enough (≥ [`WIDE_W`]×[`WIDE_H`]) the arm, the
//! plots and the bus are all on screen; otherwise one at a time (Tab). The header (phase,
//! armed or not) and the two bottom lines (last message, key reminder) are always there, so
//! whatever is shown, the operator sees whether the keys can move the arm.

mod arm;
mod bus;
mod plots;

use super::keys::{HELP_LINE, KEYMAP};
use super::state::{Level, Model, View};
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Clear, Paragraph, Widget};

/// Width from which all three panels are shown.
pub const WIDE_W: u16 = 160;
/// Height from which all three panels are shown.
pub const WIDE_H: u16 = 45;
/// Smallest terminal drawn at all.
pub const MIN_W: u16 = 40;
/// See [`MIN_W`].
pub const MIN_H: u16 = 12;

/// Colours of joints 1..6 (plots, and the J column).
pub(crate) const JOINT_COLORS: [Color; 6] = [
    Color::Red,
    Color::Green,
    Color::Yellow,
    Color::Blue,
    Color::Magenta,
    Color::Cyan,
];

/// Colour of a master phase.
fn phase_style(phase: &str) -> Style {
    let c = match phase {
        "running" => Color::Green,
        "fault" => Color::Red,
        "stopped" | "stopping" | "disabled" => Color::Yellow,
        _ => Color::Cyan,
    };
    Style::default().fg(c).add_modifier(Modifier::BOLD)
}

/// Draws the whole pendant into `buf` over `area`.
pub fn render(m: &Model, area: Rect, buf: &mut Buffer) {
    if area.width < MIN_W || area.height < MIN_H {
        Paragraph::new(format!(
            "urcan pendant: terminal {}x{} is too small (need {MIN_W}x{MIN_H}); q quits",
            area.width, area.height
        ))
        .wrap(ratatui::widgets::Wrap { trim: true })
        .render(area, buf);
        return;
    }
    let [head, body, msg, keys] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Min(0),
        Constraint::Length(1),
        Constraint::Length(1),
    ])
    .areas(area);
    header(m, head, buf);
    if area.width >= WIDE_W && area.height >= WIDE_H {
        let [top, bottom] =
            Layout::vertical([Constraint::Length(arm::HEIGHT), Constraint::Min(0)]).areas(body);
        let [left, right] =
            Layout::horizontal([Constraint::Length(arm::WIDE_WIDTH), Constraint::Min(0)])
                .areas(top);
        arm::render(m, left, buf);
        plots::render(m, right, buf);
        bus::render(m, bottom, buf);
    } else {
        let [tabs, panel] =
            Layout::vertical([Constraint::Length(1), Constraint::Min(0)]).areas(body);
        tab_line(m.view, tabs, buf);
        match m.view {
            View::Arm => arm::render(m, panel, buf),
            View::Plots => plots::render(m, panel, buf),
            View::Bus => bus::render(m, panel, buf),
        }
    }
    message(m, msg, buf);
    Paragraph::new(HELP_LINE)
        .style(Style::default().fg(Color::DarkGray))
        .render(keys, buf);
    if m.help {
        help(body, buf);
    }
}

fn header(m: &Model, area: Rect, buf: &mut Buffer) {
    let armed = if m.armed {
        Span::styled(
            " ENABLED ",
            Style::default()
                .fg(Color::Black)
                .bg(Color::Green)
                .add_modifier(Modifier::BOLD),
        )
    } else {
        Span::styled(" disarmed (e) ", Style::default().fg(Color::Yellow))
    };
    let jogging = match m.hold.active() {
        Some(k) if m.settings.joint_mode => format!(
            " JOG J{}{} ",
            m.settings.joint + 1,
            if k.positive { "+" } else { "-" }
        ),
        Some(k) => format!(
            " JOG {}{} ",
            if k.positive { "+" } else { "-" },
            k.axis.label()
        ),
        None => String::new(),
    };
    let line = Line::from(vec![
        Span::styled(
            " urcan pendant ",
            Style::default().add_modifier(Modifier::REVERSED | Modifier::BOLD),
        ),
        Span::raw(" phase "),
        Span::styled(m.phase().to_uppercase(), phase_style(m.phase())),
        Span::raw("  "),
        armed,
        Span::styled(jogging, Style::default().fg(Color::Black).bg(Color::Cyan)),
        Span::raw(format!("  {}", m.socket)),
    ]);
    Paragraph::new(line).render(area, buf);
}

fn tab_line(view: View, area: Rect, buf: &mut Buffer) {
    let mut spans = Vec::new();
    for (v, name) in [
        (View::Arm, "Arm"),
        (View::Plots, "Plots"),
        (View::Bus, "Bus"),
    ] {
        if v == view {
            spans.push(Span::styled(
                format!("[{name}]"),
                Style::default().add_modifier(Modifier::BOLD | Modifier::REVERSED),
            ));
        } else {
            spans.push(Span::raw(format!(" {name} ")));
        }
        spans.push(Span::raw(" "));
    }
    spans.push(Span::styled(
        " Tab: next view",
        Style::default().fg(Color::DarkGray),
    ));
    Paragraph::new(Line::from(spans)).render(area, buf);
}

fn message(m: &Model, area: Rect, buf: &mut Buffer) {
    let Some(msg) = &m.message else { return };
    let style = match msg.level {
        Level::Info => Style::default().fg(Color::Green),
        Level::Warn => Style::default().fg(Color::Yellow),
        Level::Error => Style::default().fg(Color::Red).add_modifier(Modifier::BOLD),
    };
    Paragraph::new(Span::styled(format!("> {}", msg.text), style)).render(area, buf);
}

fn help(area: Rect, buf: &mut Buffer) {
    let w = area.width.saturating_sub(4).min(92);
    let h = (KEYMAP.len() as u16 + 4).min(area.height);
    let r = Rect {
        x: area.x + (area.width - w) / 2,
        y: area.y + (area.height - h) / 2,
        width: w,
        height: h,
    };
    Clear.render(r, buf);
    let mut lines: Vec<Line> = KEYMAP
        .iter()
        .map(|(k, what)| {
            Line::from(vec![
                Span::styled(
                    format!("{k:>12}  "),
                    Style::default().add_modifier(Modifier::BOLD),
                ),
                Span::raw(*what),
            ])
        })
        .collect();
    lines.push(Line::from(""));
    lines.push(Line::from(Span::styled(
        "? closes this; the bridge's 100 ms deadman stops a jog the pendant stops renewing",
        Style::default().fg(Color::DarkGray),
    )));
    Paragraph::new(lines)
        .block(Block::bordered().title(" keys "))
        .render(r, buf);
}

#[cfg(test)]
mod tests;
