//! docs/cli.md is the reference of every `urcan` subcommand and the README's command table its
//! summary: this test fails when `urcan --help` lists a subcommand either of them lacks, or
//! when a subcommand's `--help` has an option its rows in docs/cli.md never mention.
//!
//! The subcommands and options come from the binary's own help, so a new one does not pass
//! until the page says what it does. A docs/cli.md row belongs to every command its first cell
//! names (`urcan enable \| disable` belongs to both); an option counts as documented when it
//! appears as `--name` anywhere in one of the command's rows.

use std::collections::BTreeMap;
use std::process::Command;

const CLI_PAGE: &str = include_str!("../docs/cli.md");
const README: &str = include_str!("../README.md");

fn help(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_urcan"))
        .args(args)
        .arg("--help")
        .env("COLUMNS", "200")
        .output()
        .expect("urcan runs");
    assert!(out.status.success(), "urcan {args:?} --help failed");
    String::from_utf8(out.stdout).expect("help is UTF-8")
}

/// The subcommands `urcan --help` lists (without `help`).
fn subcommands() -> Vec<String> {
    let text = help(&[]);
    let mut names = Vec::new();
    let mut listing = false;
    for line in text.lines() {
        if line.starts_with("Commands:") {
            listing = true;
        } else if !line.starts_with(' ') {
            listing = false;
        } else if listing && !line.starts_with("   ") {
            // A name line is indented by two; a wrapped description by more.
            if let Some(name) = line.split_whitespace().next() {
                if name != "help" {
                    names.push(name.to_string());
                }
            }
        }
    }
    assert!(names.len() > 10, "too few subcommands parsed from:\n{text}");
    names
}

/// The long options a subcommand's `--help` lists (without `--help`).
fn options(cmd: &str) -> Vec<String> {
    let mut opts = Vec::new();
    for line in help(&[cmd]).lines() {
        // An option line is indented by at most six; its description, below it, by more.
        if line.len() - line.trim_start().len() > 6 {
            continue;
        }
        let t = line.trim_start();
        let t = t.strip_prefix("-h, ").unwrap_or(t);
        let t = match t.find(", --") {
            Some(at) if t.starts_with('-') && !t.starts_with("--") => &t[at + 2..],
            _ => t,
        };
        if let Some(rest) = t.strip_prefix("--") {
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                .collect();
            if !name.is_empty() && name != "help" {
                opts.push(format!("--{name}"));
            }
        }
    }
    opts
}

/// docs/cli.md's table rows, by every command their first cell names.
fn rows() -> BTreeMap<String, Vec<&'static str>> {
    let mut by_command: BTreeMap<String, Vec<&'static str>> = BTreeMap::new();
    for line in CLI_PAGE.lines().filter(|l| l.starts_with("| `urcan ")) {
        let first = line[1..].split(" | ").next().unwrap_or("");
        // `urcan enable \| disable \| stop \| reset [--socket P]`: before the first option,
        // every alternative is a command.
        let after = first.trim().trim_start_matches("`urcan ");
        let end = [after.find('['), after.find('`'), after.find(" -")]
            .into_iter()
            .flatten()
            .min()
            .unwrap_or(after.len());
        let head = &after[..end];
        let names: Vec<&str> = head
            .split("\\|")
            .map(str::trim)
            .filter(|w| !w.is_empty() && w.chars().all(|c| c.is_ascii_lowercase() || c == '-'))
            .collect();
        for n in names {
            by_command.entry(n.to_string()).or_default().push(line);
        }
    }
    by_command
}

/// Whether `text` names the option `opt` (not as the prefix of a longer one).
fn mentions(text: &str, opt: &str) -> bool {
    text.match_indices(opt).any(|(at, _)| {
        let next = text[at + opt.len()..].chars().next();
        !matches!(next, Some(c) if c.is_ascii_alphanumeric() || c == '-')
    })
}

#[test]
fn every_subcommand_and_option_is_in_docs_cli() {
    let rows = rows();
    let mut missing = Vec::new();
    for cmd in subcommands() {
        let Some(lines) = rows.get(&cmd) else {
            missing.push(format!("urcan {cmd}: no row in docs/cli.md"));
            continue;
        };
        let text = lines.join("\n");
        for opt in options(&cmd) {
            if !mentions(&text, &opt) {
                missing.push(format!("urcan {cmd} {opt}: not in its docs/cli.md rows"));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "docs/cli.md lacks:\n{}",
        missing.join("\n")
    );
}

#[test]
fn the_readme_command_table_names_every_subcommand() {
    let table: Vec<&str> = README
        .lines()
        .skip_while(|l| !l.starts_with("## Commands"))
        .take_while(|l| !l.starts_with("## ") || l.starts_with("## Commands"))
        .filter(|l| l.starts_with("| `urcan"))
        .collect();
    assert!(
        !table.is_empty(),
        "README.md has no command table under ## Commands"
    );
    let first_cells: String = table
        .iter()
        .map(|l| l[1..].split(" | ").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n");
    let missing: Vec<String> = subcommands()
        .into_iter()
        .filter(|c| {
            let word =
                |w: &str| w.trim_matches(|ch: char| !ch.is_ascii_alphanumeric() && ch != '-') == c;
            !first_cells.split_whitespace().any(word)
        })
        .collect();
    assert!(
        missing.is_empty(),
        "README's command table lacks: {missing:?}"
    );
}

#[test]
fn the_parsers_see_what_they_must() {
    // Every subcommand has --help; `run` has --iface; a row list maps `enable` and `reset`.
    assert!(subcommands().iter().any(|c| c == "run"));
    assert!(options("run").iter().any(|o| o == "--iface"));
    let rows = rows();
    assert!(
        rows.contains_key("enable") && rows.contains_key("reset"),
        "{:?}",
        rows.keys()
    );
    assert!(mentions("[--plant fast]", "--plant"));
    assert!(!mentions("--plant-args", "--plant"));
}
