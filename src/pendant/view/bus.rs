//! The bus panel: where the frames come from, the measured load against `urcan busload`'s
//! range, the rate of every COB-ID (yellow when more than 5 % off the prediction), and the
//! newest frames that pass the filters, decoded by [`crate::commands::decode::describe`] —
//! the same text `urcan decode` prints.

use crate::pendant::rates::cob_label;
use crate::pendant::state::{BusSource, Model};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Paragraph, Widget};

/// Width of one rate cell: `181 TPDO1 n1   500.0/s  `.
const CELL: usize = 26;

fn status_line(m: &Model) -> Line<'static> {
    let b = &m.bus;
    let source = match &m.bus_source {
        BusSource::Relay => "bridge relay".to_string(),
        BusSource::Iface(i) => i.clone(),
        BusSource::None(_) => "none".to_string(),
    };
    let load = b.rates.load(m.budget.bitrate) * 100.0;
    Line::from(vec![
        Span::styled("source ", Style::default().add_modifier(Modifier::BOLD)),
        Span::raw(format!(
            "{source} · {:.0} frames/s · load {load:.1} % (busload {:.0}-{:.0} %) · ",
            b.rates.total_rate(),
            m.budget.load_min * 100.0,
            m.budget.load_max * 100.0,
        )),
        Span::styled(
            format!("lost {}", b.lost),
            Style::default().fg(if b.lost > 0 {
                Color::Red
            } else {
                Color::DarkGray
            }),
        ),
    ])
}

fn filter_line(m: &Model) -> Line<'static> {
    let b = &m.bus;
    Line::from(vec![
        Span::styled("filter ", Style::default().add_modifier(Modifier::BOLD)),
        Span::raw(format!(
            "node {} · kind {} · ",
            b.node.map_or("all".to_string(), |n| n.to_string()),
            b.kind.label()
        )),
        if b.paused {
            Span::styled(
                format!("PAUSED (+{} frames)", b.while_paused),
                Style::default().fg(Color::Black).bg(Color::Yellow),
            )
        } else {
            Span::styled("live", Style::default().fg(Color::Green))
        },
    ])
}

fn prediction_line(m: &Model) -> Line<'static> {
    let per = 1e6 / f64::from(m.info.config.bus.sync_period_us);
    let n = m.info.config.joints.len();
    Line::from(Span::styled(
        format!(
            "busload: SYNC {per:.0}/s · TPDO1 {n}x{per:.0}/s · {} {n}x{per:.0}/s ({} frames per {} us)",
            if m.info.csp { "RPDO2" } else { "RPDO1" },
            m.budget.frames_per_cycle,
            m.budget.period_us
        ),
        Style::default().fg(Color::DarkGray),
    ))
}

fn rate_lines(m: &Model, width: usize, max_rows: usize) -> Vec<Line<'static>> {
    let cols = (width / CELL).max(1);
    let rates = m.bus.rates.rates();
    let mut lines = Vec::new();
    for row in rates.chunks(cols).take(max_rows) {
        let spans: Vec<Span> = row
            .iter()
            .map(|&(id, r)| {
                let off = m
                    .predicted
                    .get(&id)
                    .is_some_and(|p| (r - p).abs() > 0.05 * p);
                let st = if off {
                    Style::default().fg(Color::Yellow)
                } else {
                    Style::default()
                };
                Span::styled(format!("{id:03X} {:<10}{r:>8.1}/s  ", cob_label(id)), st)
            })
            .collect();
        lines.push(Line::from(spans));
    }
    lines
}

/// Draws the panel.
pub fn render(m: &Model, area: Rect, buf: &mut Buffer) {
    let block = Block::bordered().title(" Bus (n node · t kind · p pause) ");
    let inner = block.inner(area);
    block.render(area, buf);
    let width = inner.width as usize;
    let height = inner.height as usize;
    let mut lines = vec![status_line(m), filter_line(m), prediction_line(m)];
    if m.bus.total == 0 {
        lines.push(Line::from(Span::styled(
            match &m.bus_source {
                BusSource::None(why) => format!("no frames: {why}"),
                _ => "waiting for frames".to_string(),
            },
            Style::default().fg(Color::Yellow),
        )));
    }
    // Rates take at most half the room; the log gets the rest.
    let rate_rows = height.saturating_sub(lines.len() + 2).div_ceil(2).max(1);
    lines.extend(rate_lines(m, width, rate_rows));
    lines.push(Line::from(Span::styled(
        "frames (newest last): time s, COB-ID, data, meaning",
        Style::default().add_modifier(Modifier::BOLD),
    )));
    let room = height.saturating_sub(lines.len());
    for f in m.bus.visible(room) {
        let data: String = f
            .frame
            .data()
            .iter()
            .map(|b| format!("{b:02X}"))
            .collect::<Vec<_>>()
            .join(" ");
        let text = crate::commands::decode::describe(&m.info.config, &f.frame);
        let st = if text.starts_with("EMCY") || text.starts_with("MALFORMED") {
            Style::default().fg(Color::Red)
        } else {
            Style::default()
        };
        lines.push(Line::from(vec![
            Span::styled(
                format!(
                    "{:>10.6} {:03X} [{}] {data:<23}  ",
                    m.bus.rel_s(f.t_us),
                    f.frame.id(),
                    f.frame.len()
                ),
                Style::default().fg(Color::DarkGray),
            ),
            Span::styled(text, st),
        ]));
    }
    Paragraph::new(lines).render(inner, buf);
}
