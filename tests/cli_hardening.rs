//! Bad inputs to the `urcan` binary: each is refused with an error that names what
//! was wrong, before anything is opened or run, and nothing prints NaN or hangs.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

const URCAN: &str = env!("CARGO_BIN_EXE_urcan");

fn urcan(args: &[&str]) -> Output {
    Command::new(URCAN)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("runs urcan")
}

fn urcan_stdin(args: &[&str], input: &[u8]) -> Output {
    let mut child = Command::new(URCAN)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("runs urcan");
    child.stdin.take().unwrap().write_all(input).unwrap();
    child.wait_with_output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Asserts a failure whose stderr contains every needle; returns stderr.
#[track_caller]
fn fails_with(o: &Output, needles: &[&str]) -> String {
    let err = text(&o.stderr);
    assert!(
        !o.status.success(),
        "expected failure, got success: {}\n{err}",
        text(&o.stdout)
    );
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}:\n{err}");
    }
    err
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("urcan-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ur5_text() -> &'static str {
    urcan::config::PRESETS
        .iter()
        .find(|(n, _)| *n == "ur5")
        .unwrap()
        .1
}

/// Writes a UR5 config with `edit` applied; returns its path.
fn config_file(name: &str, body: String) -> String {
    let p = tmp_dir(name).join("robot.toml");
    std::fs::write(&p, body).unwrap();
    p.display().to_string()
}

const Q0: [&str; 6] = ["0", "-1.57", "0", "-1.57", "0", "0"];

fn fk_with(model: &str) -> Output {
    let mut a = vec!["fk", "--model", model];
    a.extend(Q0);
    urcan(&a)
}

#[test]
fn too_long_gravity_array_is_refused() {
    let p = config_file(
        "gravity",
        ur5_text().replacen("gravity = [", "gravity = [4.0, 5.0, ", 1),
    );
    fails_with(&fk_with(&p), &["gravity", "invalid length 5", "exactly 3"]);
}

#[test]
fn seven_value_dh_d_is_refused() {
    let p = config_file("dh7", ur5_text().replacen("d = [", "d = [0.1, ", 1));
    fails_with(
        &fk_with(&p),
        &["kinematics.d", "invalid length 7", "exactly 6"],
    );
}

#[test]
fn huge_array_is_refused_without_reading_it_all() {
    // Two million elements: over the 1 MiB config limit.
    let big = vec!["0"; 2_000_000].join(",");
    let p = config_file(
        "huge",
        ur5_text().replacen("gravity = [", &format!("gravity = [{big}, "), 1),
    );
    fails_with(&fk_with(&p), &["robot.toml", "limit of 1048576 bytes"]);
}

#[test]
fn endless_config_file_is_capped() {
    fails_with(
        &fk_with("/dev/zero"),
        &["/dev/zero", "limit of 1048576 bytes"],
    );
}

#[test]
fn toml_syntax_error_has_line_and_column() {
    let body = format!("{}\n[bus]\nbitrate = = 5\n", ur5_text());
    let line = body.lines().count();
    let p = config_file("syntax", body);
    fails_with(&fk_with(&p), &[&format!("line {line}, column ")]);
}

#[test]
fn missing_config_file_is_no_such_file() {
    let err = fails_with(
        &fk_with("configs/nonexistent.toml"),
        &["configs/nonexistent.toml", "No such file"],
    );
    assert!(!err.contains("unknown model"), "{err}");
    // A bare word is still an unknown model, with the presets listed.
    fails_with(&fk_with("ur7"), &["unknown model 'ur7'", "ur5e"]);
}

#[test]
fn sync_period_has_an_upper_bound() {
    for v in ["1000000000", "4294967250"] {
        let p = config_file(
            &format!("sync{v}"),
            format!("{}\n[bus]\nsync_period_us = {v}\n", ur5_text()),
        );
        fails_with(&fk_with(&p), &["bus.sync_period_us", v, "<= 100000"]);
    }
}

#[test]
fn dyn_overflow_is_an_error_not_nan() {
    for args in [
        vec!["dyn", "--q=0,0,0,0,0,0", "--qd=1e200,0,0,0,0,0"],
        vec!["dyn", "--q=0,0,0,0,0,0", "--qdd=1e308,0,0,0,0,0"],
        vec!["dyn", "--q=0,0,0,0,0,0", "--payload", "1e308"],
        vec!["dyn", "--q=0,0,0,0,0,0", "--payload", "1e308", "--json"],
    ] {
        let o = urcan(&args);
        fails_with(&o, &["overflows"]);
        let out = text(&o.stdout);
        assert!(
            !out.contains("NaN") && !out.contains("null"),
            "{args:?}: {out}"
        );
    }
    // Negative payloads read as values, and are refused as such.
    fails_with(
        &urcan(&["dyn", "--q=0,0,0,0,0,0", "--payload", "-inf"]),
        &["--payload -inf", ">= 0 kg"],
    );
}

#[test]
fn negative_numbers_are_values_not_flags() {
    let o = urcan(&["fk", "0", "-inf", "0", "0", "0", "0"]);
    fails_with(&o, &["q[1] = -inf is not a finite number"]);
    let o = urcan(&["fk", "0", "-1.57", "0", "-1.57", "0", "0", "--json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&o.stdout).starts_with("{\"position\""));
    let o = urcan(&["ik", "-inf", "0", "0", "0", "0", "0"]);
    fails_with(&o, &["pose[0] = -inf is not a finite number"]);
    let o = urcan(&["ik", "-.3", "-.1", "0.4", "-1", "0", "0", "--json"]);
    assert!(
        !text(&o.stderr).contains("unexpected argument"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn sdo_node_is_checked_before_the_interface_opens() {
    for n in ["-1", "0", "128", "x"] {
        let o = urcan(&["sdo", "--iface", "nosuchcan0", "--node", n, "0x1000"]);
        let err = fails_with(&o, &["1..=127"]);
        assert!(!err.contains("nosuchcan0"), "{n}: {err}");
    }
    let o = urcan(&[
        "sdo",
        "--iface",
        "nosuchcan0",
        "--node",
        "2",
        "0x1000",
        "--timeout-ms",
        "0",
    ]);
    fails_with(&o, &["1..=60000"]);
}

#[test]
fn emulate_fault_flags_are_checked_before_the_interface_opens() {
    for args in [
        vec!["--silent", "9@1"],
        vec!["--drop", "9:0.5"],
        vec!["--nodes", "1,2", "--reboot", "3@1"],
        vec!["--silent", "2@2..1"],
        vec!["--silent", "-1@1"],
        vec!["--nodes", "-1"],
        vec!["--torque-noise", "-inf"],
        vec!["--delay", "1:0.5:99999999999"],
    ] {
        let mut a = vec!["emulate", "--iface", "nosuchcan0"];
        a.extend(&args);
        let o = urcan(&a);
        let err = fails_with(&o, &[]);
        assert!(!err.contains("nosuchcan0"), "{args:?}: {err}");
    }
    fails_with(
        &urcan(&["emulate", "--iface", "nosuchcan0", "--silent", "9@1"]),
        &["--silent", "node 9", "not emulated"],
    );
}

#[test]
fn far_pose_is_out_of_reach_in_short_words() {
    let o = urcan(&["ik", "1e308", "0", "0", "0", "0", "0"]);
    let err = fails_with(&o, &["out of reach", "1e308"]);
    assert!(err.len() < 400 && !err.contains("wrist"), "{err}");
}

#[test]
fn huge_rotation_vector_is_named_finite() {
    let o = urcan(&["ik", "0.3", "0.1", "0.2", "1e308", "1e308", "0"]);
    let err = fails_with(&o, &["rotvec", "too large"]);
    assert!(!err.contains("non-finite") && err.len() < 400, "{err}");
}

#[test]
fn huge_joint_angles_are_refused_in_short_numbers() {
    for args in [
        vec!["fk", "1e308", "0", "0", "0", "0", "0"],
        vec!["dyn", "--q=1e308,0,0,0,0,0"],
        vec![
            "ik",
            "0.3",
            "0.1",
            "0.2",
            "3.1",
            "0",
            "0",
            "--seed",
            "1e308,0,0,0,0,0",
        ],
    ] {
        let err = fails_with(&urcan(&args), &["1e308 rad", "too large to name an angle"]);
        assert!(err.len() < 300, "{err}");
    }
}

#[test]
fn ik_stdin_invalid_utf8_names_the_line() {
    let mut fk = vec!["fk", "--json"];
    fk.extend(Q0);
    let good = urcan(&fk).stdout;
    assert!(good.ends_with(b"\n"));
    let mut input = good.clone();
    input.extend_from_slice(b"{\"position\":[0.3,\xff]}\n");
    input.extend_from_slice(&good);
    let o = urcan_stdin(&["ik", "--stdin"], &input);
    fails_with(&o, &["1 input line"]);
    let out = text(&o.stdout);
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 3, "{out}");
    assert!(
        lines[1].contains("line 2") && lines[1].contains("UTF-8"),
        "{out}"
    );
    assert!(lines[2].contains("solutions"), "{out}");
}

#[test]
fn sim_plot_to_a_bad_path_fails_first_and_names_it() {
    let o = urcan(&["sim", "--plot", "/nonexistent-dir/x.svg"]);
    fails_with(&o, &["--plot /nonexistent-dir/x.svg"]);
    assert!(
        text(&o.stdout).is_empty(),
        "ran anyway: {}",
        text(&o.stdout)
    );
    let o = urcan(&["sim", "--log", "/nonexistent-dir/x.log"]);
    fails_with(&o, &["--log /nonexistent-dir/x.log"]);
}

#[test]
fn sim_duration_is_bounded_and_too_short_says_so() {
    fails_with(
        &urcan(&["sim", "--duration", "1e9"]),
        &["1e9", "at most 3600"],
    );
    fails_with(
        &urcan(&["run", "--iface", "nosuchcan0", "--duration", "1e300"]),
        &["1e300", "at most"],
    );
    let o = urcan(&["sim", "--duration", "0.05", "--plant", "fast"]);
    fails_with(&o, &["never reached its path", "--duration 0.05"]);
    assert!(!text(&o.stdout).contains("RMS"), "{}", text(&o.stdout));
}

#[test]
fn sim_refuses_a_cycle_over_the_bus_budget() {
    let p = config_file(
        "sim1000",
        format!("{}\n[bus]\nsync_period_us = 1000\n", ur5_text()),
    );
    let o = urcan(&["sim", "--config", &p, "--plant", "fast"]);
    fails_with(&o, &["over 100 %", "bus.sync_period_us"]);
    assert!(text(&o.stdout).is_empty());
}

#[test]
fn tune_checks_its_output_file_before_searching() {
    let o = urcan(&[
        "tune",
        "--controller",
        "pd",
        "--write",
        "/nonexistent-dir/ur5.toml",
    ]);
    fails_with(&o, &["/nonexistent-dir/ur5.toml", "No such file"]);
}

/// Replaces the first line starting with `key =` in the UR5 preset.
fn ur5_with(key: &str, value: &str) -> String {
    let mut done = false;
    let body: Vec<String> = ur5_text()
        .lines()
        .map(|l| {
            if !done && l.starts_with(&format!("{key} =")) {
                done = true;
                format!("{key} = {value}")
            } else {
                l.to_string()
            }
        })
        .collect();
    assert!(done, "no {key} in the preset");
    body.join("\n") + "\n"
}

#[test]
fn finite_but_absurd_config_values_are_refused_naming_the_key() {
    for (key, value, needles) in [
        (
            "stiffness",
            "1e300",
            &["joints[0].stiffness", "1e300", "<= 1e9"][..],
        ),
        ("gear_ratio", "1e300", &["joints[0].gear_ratio", "<= 1e4"]),
        (
            "position_limits",
            "[-1e300, 1e300]",
            &["joints[0].position_limits[0]", "rad"],
        ),
        (
            "velocity_limit",
            "1e300",
            &["joints[0].velocity_limit", "<= 100 rad/s"],
        ),
        (
            "gravity",
            "[0.0, 0.0, -1e300]",
            &["gravity[2]", "<= 100 m/s^2"],
        ),
        ("mass", "1e300", &["payload.mass", "<= 1e4 kg"]),
        (
            "encoder_counts",
            "4294967295",
            &["joints[0].encoder_counts", "INTEGER32"],
        ),
        (
            "max_current",
            "1000.0",
            &["joints[0].max_current", "32.767"],
        ),
    ] {
        let p = config_file(&format!("absurd-{key}"), ur5_with(key, value));
        fails_with(&fk_with(&p), needles);
        // And the simulation, which used to print NaN or wrapped positions and exit 0.
        let o = urcan(&["sim", "--config", &p, "--plant", "fast", "--duration", "1"]);
        fails_with(&o, needles);
        assert!(text(&o.stdout).is_empty(), "{key}: {}", text(&o.stdout));
    }
}

#[test]
fn sim_plant_arguments_are_bounded_and_negative_numbers_are_values() {
    for (args, needles) in [
        (
            vec!["--impulse", "1,0,0", "--impulse-at", "1e9"],
            &["--impulse-at 1e9", "0 to 600"][..],
        ),
        (
            vec!["--impulse", "1e308,0,0"],
            &["1e308", "beyond 1000 N*m"],
        ),
        (
            vec!["--impulse", "1,0,0", "--impulse-for", "-1"],
            &["--impulse-for -1", "(0, 10] s"],
        ),
        (vec!["--payload", "-1"], &["--payload -1", "0 to 100"]),
        (
            vec!["--impulse", "1,0,0", "--impulse-at", "5", "--duration", "2"],
            &["--duration 2", "never be applied"],
        ),
    ] {
        let mut a = vec!["sim", "--plant", "fast"];
        a.extend(&args);
        let o = urcan(&a);
        let err = fails_with(&o, needles);
        assert!(!err.contains("unexpected argument"), "{args:?}: {err}");
        assert!(text(&o.stdout).is_empty(), "{args:?}: ran anyway");
    }
}

#[test]
fn tune_budget_is_bounded() {
    for b in ["100000000", "0", "-5"] {
        fails_with(
            &urcan(&["tune", "--controller", "pd", "--budget", b]),
            &[b, "1..=2000"],
        );
    }
}

#[test]
fn socket_client_arguments_are_checked_before_connecting() {
    let sock = "/nonexistent-dir/urcan.sock";
    for (args, needle) in [
        (
            vec!["move", "--joints", "0,0,0,0,0,0", "--speed", "nan"],
            "not a finite number",
        ),
        (
            vec!["move", "--joints", "0,0,0,0,0,0", "--speed", "-1"],
            "must be > 0",
        ),
        (
            vec!["jog", "--joint", "1", "--speed", "inf", "--for", "1s"],
            "not a finite number",
        ),
        (
            vec!["jog", "--joint", "1", "--speed", "-1e999", "--for", "1s"],
            "not a finite number",
        ),
    ] {
        let mut a = args.clone();
        a.extend(["--socket", sock]);
        let err = fails_with(&urcan(&a), &[needle]);
        assert!(!err.contains("no urcan bridge"), "{args:?}: {err}");
    }
}

#[test]
fn emulate_start_pose_outside_the_joint_limits_is_refused_first() {
    let o = urcan(&[
        "emulate",
        "--iface",
        "nosuchcan0",
        "--pose",
        "0,1e308,0,0,0,0",
    ]);
    let err = fails_with(&o, &["--pose", "q[1] = 1e308", "joint 2's limits"]);
    assert!(!err.contains("nosuchcan0"), "{err}");
}

#[test]
fn sim_script_times_are_bounded_by_the_hour_of_sim_duration() {
    let p = tmp_dir("script").join("late.jsonl");
    std::fs::write(&p, "{\"at\": 1e6, \"cmd\": \"status\"}\n").unwrap();
    let o = urcan(&["sim", "--script", p.to_str().unwrap(), "--plant", "fast"]);
    fails_with(&o, &["late.jsonl", "line 1", "'at'", "0..=3600"]);
}

#[test]
fn sim_that_diverges_says_so_instead_of_printing_nan() {
    // Within every bound, but far too stiff for the wrist's tiny link inertias at the plant's
    // step: the integration blows up.
    let p = config_file(
        "diverge",
        ur5_text().replace("stiffness = 15000.0", "stiffness = 1e9"),
    );
    for json in [false, true] {
        let mut a = vec!["sim", "--config", &p, "--plant", "fast", "--duration", "2"];
        if json {
            a.push("--json");
        }
        let o = urcan(&a);
        fails_with(&o, &["diverged", "is NaN"]);
        assert!(text(&o.stdout).is_empty(), "{}", text(&o.stdout));
    }
}

#[test]
fn run_checks_budget_and_socket_before_the_interface_opens() {
    let p = config_file(
        "run1000",
        format!("{}\n[bus]\nsync_period_us = 1000\n", ur5_text()),
    );
    let err = fails_with(
        &urcan(&["run", "--iface", "nosuchcan0", "--config", &p]),
        &["over 100 %"],
    );
    assert!(!err.contains("nosuchcan0"), "{err}");
    let err = fails_with(
        &urcan(&[
            "run",
            "--iface",
            "nosuchcan0",
            "--socket",
            "/nonexistent-dir/x.sock",
        ]),
        &["--socket /nonexistent-dir/x.sock", "does not exist"],
    );
    assert!(!err.contains("nosuchcan0"), "{err}");
    let long = format!("/tmp/{}.sock", "a".repeat(120));
    let err = fails_with(
        &urcan(&["run", "--iface", "nosuchcan0", "--socket", &long]),
        &["shorter than 108"],
    );
    assert!(!err.contains("nosuchcan0"), "{err}");
}

#[test]
fn decode_skips_an_endless_line_and_quotes_briefly() {
    let mut input = vec![0u8; 20_000_000];
    input.extend_from_slice(b"\n(1.000000) vcan0 080#\n");
    input.extend_from_slice(format!("(2.0) {} 080#\n", "i".repeat(300)).as_bytes());
    let o = urcan_stdin(&["decode"], &input);
    let err = fails_with(&o, &["2 malformed"]);
    let out = text(&o.stdout);
    assert!(out.contains("SYNC"), "{out}");
    assert!(
        out.contains("line 1") && out.contains("longer than 4096 bytes"),
        "{out}"
    );
    assert!(out.contains("(300 bytes in all)"), "{out}");
    assert!(
        out.len() + err.len() < 2000,
        "{} bytes of output",
        out.len()
    );
}
