//! The view on ratatui's `TestBackend`: the sizes people use render without a panic and with
//! the layout where it belongs (borders on the edges, every joint row, the help line last).

use super::*;
use crate::api::tap::TappedFrame;
use crate::canopen::CanFrame;
use crate::pendant::keys::Action;
use crate::pendant::state::testing::{model, running};
use ratatui::backend::TestBackend;
use ratatui::Terminal;
use std::time::Instant;

/// Renders `m` at `w`×`h` and returns the screen as text, one string per row.
fn screen(m: &Model, w: u16, h: u16) -> Vec<String> {
    let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
    t.draw(|f| render(m, f.area(), f.buffer_mut())).unwrap();
    let buf = t.backend().buffer();
    (0..h)
        .map(|y| (0..w).map(|x| buf[(x, y)].symbol()).collect::<String>())
        .collect()
}

/// A model with telemetry, ten seconds of history and a second of the cyclic frames.
fn live() -> Model {
    let mut m = model();
    for k in 0..=300u64 {
        let mut s = running("running");
        s.at_us = 1_000_000 + k * 33_333;
        s.motion.tcp_speed = 0.02 * (k as f64 / 300.0);
        s.tcp.position = [-0.3494, -0.1092, 0.4090];
        s.tcp.rotvec = [2.2206, 2.2206, 0.0];
        m.on_telemetry(s);
    }
    let mut frames = Vec::new();
    for c in 0..600u64 {
        let t = 1_000_000 + 2000 * c;
        frames.push(TappedFrame {
            t_us: t,
            frame: CanFrame::new(0x080, &[]).unwrap(),
        });
        // In the order the bus carries them: the TPDOs after the SYNC, then the RPDOs.
        for n in 1..=6u16 {
            frames.push(TappedFrame {
                t_us: t + 100 * u64::from(n),
                frame: CanFrame::new(0x180 + n, &[0, 1, 0, 0, 0x10, 0, 0x20, 0]).unwrap(),
            });
        }
        for n in 1..=6u16 {
            frames.push(TappedFrame {
                t_us: t + 900 + 50 * u64::from(n),
                frame: CanFrame::new(0x200 + n, &[0x0F, 0, 0xE8, 0x03]).unwrap(),
            });
        }
    }
    m.on_frames(&frames, 0);
    m.on_event(
        "running",
        "all drives in Operation enabled; controller running".into(),
    );
    m
}

#[test]
fn arm_view_at_80x24_is_laid_out() {
    let m = live();
    let s = screen(&m, 80, 24);
    assert!(
        s[0].contains("urcan pendant") && s[0].contains("RUNNING"),
        "{}",
        s[0]
    );
    assert!(s[0].contains("disarmed"), "{}", s[0]);
    assert!(s[1].contains("[Arm]") && s[1].contains("Plots"), "{}", s[1]);
    assert!(s[2].starts_with('┌') && s[2].ends_with('┐'), "{}", s[2]);
    assert!(s[21].starts_with('└') && s[21].ends_with('┘'), "{}", s[21]);
    assert!(s[23].starts_with("␣ STOP"), "{}", s[23]);
    for j in 1..=6 {
        let row = &s[3 + j];
        assert!(row.starts_with(&format!("│J{j} ")), "row {j}: {row}");
        assert!(row.ends_with('│'), "row {j}: {row}");
    }
    // J2 at -1.9 rad = -108.86°; the CiA 402 state is shown.
    assert!(
        s[5].contains("-108.86") && s[5].contains("enabled"),
        "{}",
        s[5]
    );
    let text = s.join("\n");
    for needle in [
        "TCP mm",
        "x  -349.40",
        "rotvec",
        "RPY",
        "jog  base · 10 % = 25 mm/s",
        "warnings none",
        "fault none",
        "events",
    ] {
        assert!(text.contains(needle), "{needle} missing:\n{text}");
    }
}

#[test]
fn wide_layout_shows_every_panel_at_200x60() {
    let m = live();
    let s = screen(&m, 200, 60);
    assert!(s[1].starts_with("┌ Arm"), "{}", s.join("\n"));
    assert!(s[1][..].contains("┌ Plots"), "{}", s[1]);
    // Arm and plots side by side, the bus under them.
    let bus_top = 1 + arm::HEIGHT as usize;
    assert!(s[bus_top].starts_with("┌ Bus"), "{}", s[bus_top]);
    assert!(s[57].starts_with('└'), "{}", s[57]);
    let text = s.join("\n");
    assert!(!text.contains("[Arm]"), "no tabs when everything fits");
    assert!(
        text.contains("080 SYNC") && text.contains("500.0/s"),
        "{text}"
    );
    assert!(
        text.contains("TPDO1 J1 (node 1)"),
        "decoded like urcan decode:\n{text}"
    );
    assert!(text.contains("tracking error"), "{text}");
    // The braille plot has points.
    assert!(text.chars().any(|c| ('\u{2801}'..='\u{28FF}').contains(&c)));
}

#[test]
fn every_view_and_size_renders() {
    let t0 = Instant::now();
    let mut m = live();
    for view in 0..3 {
        for (w, h) in [
            (80, 24),
            (200, 60),
            (120, 40),
            (40, 12),
            (159, 44),
            (160, 45),
            (300, 100),
        ] {
            let s = screen(&m, w, h);
            assert_eq!(s.len(), h as usize);
            assert!(
                s[0].contains("urcan pendant"),
                "{w}x{h} view {view}: {}",
                s[0]
            );
        }
        m.on_action(Action::NextView, t0);
    }
    // Help over everything.
    m.on_action(Action::Help, t0);
    let s = screen(&m, 80, 24).join("\n");
    assert!(
        s.contains("STOP: end the jog") && s.contains("┌ keys"),
        "{s}"
    );
    // Too small: says so instead of drawing a garbled layout.
    let s = screen(&m, 30, 8).join("");
    assert!(s.contains("too small"), "{s}");
}

#[test]
fn plots_and_bus_views_at_80x24() {
    let t0 = Instant::now();
    let mut m = live();
    m.on_action(Action::NextView, t0);
    let s = screen(&m, 80, 24);
    assert!(s[1].contains("[Plots]"));
    let text = s.join("\n");
    assert!(
        text.contains("TCP speed") && text.contains("-10 s"),
        "{text}"
    );
    m.on_action(Action::NextView, t0);
    let s = screen(&m, 80, 24);
    let text = s.join("\n");
    assert!(s[1].contains("[Bus]"), "{}", s[1]);
    assert!(text.contains("source bridge relay"), "{text}");
    assert!(text.contains("RPDO1 J1"), "{text}");
    m.on_action(Action::BusPause, t0);
    m.on_action(Action::BusKind, t0);
    let text = screen(&m, 80, 24).join("\n");
    assert!(
        text.contains("PAUSED") && text.contains("kind SYNC"),
        "{text}"
    );
    assert!(
        text.contains("SYNC") && !text.contains("TPDO1 J1 (node 1)"),
        "{text}"
    );
}

#[test]
fn fault_jog_and_warnings_are_shown() {
    let t0 = Instant::now();
    let mut m = live();
    let mut s = running("running");
    s.at_us = 20_000_000;
    s.motion.source = "jog".into();
    s.motion.jog = Some(crate::pendant::snapshot::Jog {
        warnings: vec![crate::pendant::snapshot::Warning {
            kind: "singularity_approach".into(),
            which: Some("wrist".into()),
            measure: Some(0.2),
            ..Default::default()
        }],
        ..Default::default()
    });
    m.on_telemetry(s);
    m.on_action(Action::Enable, t0);
    m.on_action(
        Action::Jog(crate::pendant::keys::JogKey {
            axis: crate::pendant::keys::Axis::Z,
            positive: false,
        }),
        t0,
    );
    m.tick(t0);
    let text = screen(&m, 80, 24).join("\n");
    assert!(
        text.contains("ENABLED") && text.contains("JOG -Z"),
        "{text}"
    );
    assert!(text.contains("approaching the wrist singularity"), "{text}");
    let mut f = running("fault");
    f.at_us = 20_100_000;
    f.fault_text = Some("node 4: EMCY 0x2310 over-current".into());
    m.on_telemetry(f);
    let text = screen(&m, 80, 24).join("\n");
    assert!(text.contains("FAULT: node 4: EMCY 0x2310"), "{text}");
    assert!(
        text.contains("disarmed") && text.contains("r to reset"),
        "{text}"
    );
}
