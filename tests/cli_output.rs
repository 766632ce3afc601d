//! What a person sees of the `urcan` binary's output: no escape codes in logs that go to a file
//! or a pipe, colour on a terminal unless NO_COLOR, timestamped log lines on stderr and nothing
//! but the result on stdout, progress for long work, and plots (PNG and SVG) that decode and are
//! labelled.
//!
//! `urcan tune --budget 1` is the short command that logs: one evaluation (two closed-loop runs),
//! its progress at info level and the candidate at debug level.

use std::path::PathBuf;
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_urcan");

fn tune_cmd() -> Command {
    let mut c = Command::new(BIN);
    c.args(["tune", "--controller", "pd", "--budget", "1"])
        .env("URCAN_LOG", "debug")
        .env_remove("NO_COLOR")
        .env_remove("URCAN_PROGRESS");
    c
}

/// `2026-12-16T06:53:45.162042Z`: RFC 3339, UTC.
fn starts_with_timestamp(line: &str) -> bool {
    let b = line.as_bytes();
    b.len() > 20
        && b[..4].iter().all(u8::is_ascii_digit)
        && b[4] == b'-'
        && b[7] == b'-'
        && b[10] == b'T'
        && b[13] == b':'
        && b[16] == b':'
        && line[..32.min(line.len())].contains('Z')
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("urcan-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// The literal `urcan tune … 2>&1 | cat` of a person saving a log: no ESC byte anywhere, and the
/// progress lines are there (as plain lines, since stderr is a pipe).
#[test]
fn tune_piped_through_cat_has_no_escape_codes() {
    let o = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "'{BIN}' tune --controller pd --budget 1 2>&1 | cat"
        ))
        .env("URCAN_LOG", "debug")
        .env_remove("NO_COLOR")
        .env_remove("URCAN_PROGRESS")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        !o.stdout.contains(&0x1b),
        "escape codes in piped output:\n{text:?}"
    );
    assert!(
        text.contains("tune pd: 0/1") && text.contains("tune pd: 1/1"),
        "no progress lines in:\n{text}"
    );
    assert!(
        text.contains("DEBUG") && text.contains("omega  10.00"),
        "no candidate log line in:\n{text}"
    );
}

/// With `--json`, stdout is one JSON document and nothing else (no progress, no log, no
/// timestamp); stderr has the progress and log lines, each starting with its timestamp.
#[test]
fn tune_json_keeps_stdout_machine_readable_and_stderr_timestamped() {
    let o = tune_cmd()
        .arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let out = String::from_utf8(o.stdout).unwrap();
    let err = String::from_utf8(o.stderr).unwrap();
    assert_eq!(out.lines().count(), 1, "stdout:\n{out}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("stdout is JSON");
    assert_eq!(v["controller"], "pd");
    assert_eq!(v["budget"], 1);
    assert_eq!(v["evaluations"], 1);
    assert_eq!(v["tried"].as_array().map(Vec::len), Some(1));
    assert!(!err.contains('\x1b'), "escape codes on a piped stderr");
    let logs: Vec<&str> = err.lines().filter(|l| !l.starts_with("urcan: ")).collect();
    assert!(logs.len() >= 3, "expected progress and debug lines:\n{err}");
    for l in &logs {
        assert!(
            starts_with_timestamp(l),
            "log line without a timestamp: {l:?}"
        );
    }
    assert!(logs.iter().any(|l| l.contains("urcan::progress")));
}

/// URCAN_PROGRESS=off silences the progress lines and leaves other logging alone.
#[test]
fn progress_can_be_switched_off() {
    let o = tune_cmd()
        .env("URCAN_PROGRESS", "off")
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let err = String::from_utf8(o.stderr).unwrap();
    assert!(!err.contains("urcan::progress"), "{err}");
    assert!(err.contains("omega  10.00"), "{err}");
}

#[cfg(target_os = "linux")]
mod terminal {
    use super::*;
    use std::io::Read;
    use std::os::fd::{FromRawFd, OwnedFd};

    /// Runs the command with stderr on a pseudo-terminal (stdout to a pipe); returns what the
    /// terminal received.
    fn on_a_terminal(mut cmd: Command) -> Vec<u8> {
        let (mut master, mut slave) = (0, 0);
        let ws = libc::winsize {
            ws_row: 40,
            ws_col: 160,
            ws_xpixel: 0,
            ws_ypixel: 0,
        };
        // SAFETY: openpty writes two fds into the pointers; a null name and termios are allowed.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                &ws,
            )
        };
        assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
        // SAFETY: both fds were just opened for us and are owned by nothing else.
        let (master, slave) =
            unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
        let mut child = cmd
            .stdout(Stdio::null())
            .stderr(Stdio::from(slave))
            .spawn()
            .unwrap();
        // The Command keeps its copy of the slave end until dropped; after that the child holds
        // the only one, and reading the master ends (EIO) when the child exits.
        drop(cmd);
        let mut reader = std::fs::File::from(master);
        let t = std::thread::spawn(move || {
            let mut out = Vec::new();
            let mut buf = [0u8; 4096];
            loop {
                match reader.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => out.extend_from_slice(&buf[..n]),
                }
            }
            out
        });
        child.wait().unwrap();
        t.join().unwrap()
    }

    fn has_sgr(b: &[u8]) -> bool {
        // ESC [ digits/semicolons m: a colour or attribute.
        b.windows(2).enumerate().any(|(i, w)| {
            w == b"\x1b[" && {
                let rest = &b[i + 2..];
                let n = rest
                    .iter()
                    .take_while(|c| c.is_ascii_digit() || **c == b';')
                    .count();
                rest.get(n) == Some(&b'm')
            }
        })
    }

    /// On a terminal the log is coloured; NO_COLOR=1 turns the colour off (the bar is off in
    /// both runs, so only log lines reach the terminal).
    #[test]
    fn logs_are_coloured_on_a_terminal_unless_no_color() {
        let mut c = tune_cmd();
        c.env("URCAN_PROGRESS", "off");
        let coloured = on_a_terminal(c);
        assert!(
            String::from_utf8_lossy(&coloured).contains("omega"),
            "nothing logged on the terminal: {:?}",
            String::from_utf8_lossy(&coloured)
        );
        assert!(has_sgr(&coloured), "no colour on a terminal");
        let mut c = tune_cmd();
        c.env("URCAN_PROGRESS", "off").env("NO_COLOR", "1");
        let plain = on_a_terminal(c);
        assert!(String::from_utf8_lossy(&plain).contains("omega"));
        assert!(
            !plain.contains(&0x1b),
            "NO_COLOR=1 still coloured: {:?}",
            String::from_utf8_lossy(&plain)
        );
    }

    /// On a terminal `urcan tune` draws a bar with the count and the best score so far.
    #[test]
    fn tune_draws_a_bar_on_a_terminal() {
        let mut c = tune_cmd();
        c.env("URCAN_LOG", "warn");
        let screen = String::from_utf8_lossy(&on_a_terminal(c)).into_owned();
        assert!(
            screen.contains("tune pd [") && screen.contains("0/1"),
            "no bar: {screen:?}"
        );
        assert!(screen.contains("ETA"), "no ETA: {screen:?}");
    }
}

fn decode_png(path: &std::path::Path) -> (u32, u32, Vec<u8>, png::ColorType) {
    let dec = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut r = dec.read_info().expect("a PNG header");
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).expect("PNG data decodes");
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf, info.color_type)
}

/// `urcan sim --plot F.png` writes a PNG of the documented size (four 540×400 panels in a row)
/// that decodes, is not blank, and has text (dark pixels in the title band, where no data line
/// is drawn); `--plot F.svg` the same figure as SVG with its keys and axis units.
#[test]
fn sim_plot_writes_png_and_svg() {
    let png_path = tmp("sim.png");
    let svg_path = tmp("sim.svg");
    for p in [&png_path, &svg_path] {
        let o = Command::new(BIN)
            .args([
                "sim",
                "--controller",
                "pd",
                "--trajectory",
                "circle",
                "--plot",
            ])
            .arg(p)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let (w, h, px, ct) = decode_png(&png_path);
    assert_eq!((w, h), (2160, 400));
    assert_eq!(ct, png::ColorType::Rgb);
    let dark = |x0: u32, x1: u32, y0: u32, y1: u32| {
        let mut n = 0;
        for y in y0..y1 {
            for x in x0..x1 {
                let i = 3 * (y * w + x) as usize;
                n += usize::from(px[i] < 100 && px[i + 1] < 100 && px[i + 2] < 100);
            }
        }
        n
    };
    // The title band of the first panel (below the key strip): text only.
    assert!(dark(100, 440, 30, 58) > 200, "no title text in the PNG");
    let coloured = px
        .chunks(3)
        .filter(|p| p[0].abs_diff(p[1]) > 60 || p[1].abs_diff(p[2]) > 60)
        .count();
    assert!(
        coloured > 5000,
        "hardly any coloured data lines ({coloured} px)"
    );
    let svg = std::fs::read_to_string(&svg_path).unwrap();
    for s in [
        "joint motion",
        "reference",
        "J6",
        "tool path in its plane",
        "y (mm",
        "Cartesian error along the path",
        "q - q_ref (mrad)",
    ] {
        assert!(svg.contains(s), "SVG lacks {s:?}");
    }
}

/// `urcan demo` ends with its jog part: a table of what the true TCP did for each jog, the
/// peak speeds against the limit, and a plot. The figures are the jog engine's promises.
#[test]
fn demo_jogs_the_tool_and_plots_it() {
    let dir = tmp("demo");
    let out = Command::new(BIN)
        .args(["demo", "--plant", "fast", "--out"])
        .arg(&dir)
        .env("URCAN_PROGRESS", "off")
        .output()
        .expect("urcan demo");
    assert!(out.status.success(), "{out:?}");
    let text = String::from_utf8_lossy(&out.stdout);
    let row = |label: &str| -> Vec<f64> {
        let l = text
            .lines()
            .find(|l| l.starts_with(&format!("| {label}")))
            .unwrap_or_else(|| panic!("no row {label} in\n{text}"));
        l.split('|')
            .nth(2)
            .unwrap()
            .split(',')
            .map(|x| x.trim().parse().unwrap())
            .collect()
    };
    let x = row("base +X 50 mm");
    assert!((x[0] - 50.0).abs() < 2.0 && x[1].hypot(x[2]) < 1.0, "{x:?}");
    let back = row("base -X 50 mm");
    assert!((back[0] + 50.0).abs() < 2.0, "{back:?}");
    let end = text
        .lines()
        .find(|l| l.starts_with("peak TCP speed"))
        .expect("peak line");
    let ends: f64 = end
        .split("ends ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{end}"));
    assert!(ends < 1.0, "{end}");
    for f in ["demo-jog.svg", "demo-jog.png"] {
        let len = std::fs::metadata(dir.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 1000, "{f}: {len} bytes");
    }
    let svg = std::fs::read_to_string(dir.join("demo-jog.svg")).unwrap();
    assert!(svg.contains("TCP speed") && svg.contains("travel (mm)"));
}
