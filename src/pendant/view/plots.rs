//! The plots: each joint's tracking error (q_ref − q, mrad) and the measured TCP speed
//! (mm/s) over the last ten seconds of bus time, scrolling right to left. The error axis is
//! symmetric and follows the largest error in the window, so a hold (µrad) and a jog (mrad)
//! are both readable.

use super::JOINT_COLORS;
use crate::pendant::history::WINDOW_S;
use crate::pendant::state::Model;
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style};
use ratatui::symbols::Marker;
use ratatui::text::Span;
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, Widget};

fn time_axis() -> Axis<'static> {
    Axis::default()
        .bounds([-WINDOW_S, 0.0])
        .labels(["-10 s", "-5 s", "now"])
        .style(Style::default().fg(Color::DarkGray))
}

/// A bound a little above `max`, never zero.
fn headroom(max: f64, floor: f64) -> f64 {
    (max * 1.15).max(floor)
}

/// Draws the panel.
pub fn render(m: &Model, area: Rect, buf: &mut Buffer) {
    let block = Block::bordered().title(" Plots: last 10 s ");
    let inner = block.inner(area);
    block.render(area, buf);
    let [top, bottom] =
        Layout::vertical([Constraint::Percentage(62), Constraint::Min(0)]).areas(inner);
    let h = &m.history;
    let errors: Vec<Vec<(f64, f64)>> = (0..6).map(|j| h.error_points(j)).collect();
    let e = headroom(h.max_error(), 0.01);
    let datasets: Vec<Dataset> = errors
        .iter()
        .enumerate()
        .map(|(j, pts)| {
            Dataset::default()
                .name(format!("J{}", j + 1))
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::default().fg(JOINT_COLORS[j]))
                .data(pts)
        })
        .collect();
    Chart::new(datasets)
        .block(Block::default().title(Span::styled(
            "tracking error q_ref - q (mrad)",
            Style::default().fg(Color::Gray),
        )))
        .x_axis(time_axis())
        .y_axis(
            Axis::default()
                .bounds([-e, e])
                .labels([format!("{:.2}", -e), "0".into(), format!("{e:.2}")])
                .style(Style::default().fg(Color::DarkGray)),
        )
        .render(top, buf);
    let speed = h.speed_points();
    let v = headroom(h.max_speed(), 1.0);
    Chart::new(vec![Dataset::default()
        .name("TCP")
        .marker(Marker::Braille)
        .graph_type(GraphType::Line)
        .style(Style::default().fg(Color::White))
        .data(&speed)])
    .block(Block::default().title(Span::styled(
        "TCP speed (mm/s)",
        Style::default().fg(Color::Gray),
    )))
    .x_axis(time_axis())
    .y_axis(
        Axis::default()
            .bounds([0.0, v])
            .labels(["0".to_string(), format!("{v:.0}")])
            .style(Style::default().fg(Color::DarkGray)),
    )
    .render(bottom, buf);
}
