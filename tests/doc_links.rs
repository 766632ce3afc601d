//! The README is the newcomer's way in: it stays short (at most 250 lines) and every link in it,
//! and in the pages of docs/, goes somewhere — a file that exists and, after a `#`, a heading
//! of that page. This test fails on a page renamed or a heading reworded under a link, and
//! on a README that grows back into a notebook.
//!
//! Anchors follow GitHub's rule for headings: lower case, everything but letters, digits,
//! `-`, `_` and spaces dropped, spaces turned into `-`, a repeated heading suffixed `-1`, `-2`.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

const README_MAX_LINES: usize = 250;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The text outside fenced code blocks: a `](` inside an example is not a link.
fn prose(text: &str) -> String {
    let mut out = String::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if !fenced {
            out.push_str(line);
        }
        out.push('\n');
    }
    out
}

/// The anchors GitHub gives the headings of a Markdown page.
fn anchors(text: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    for line in prose(text).lines() {
        let hashes = line.chars().take_while(|&c| c == '#').count();
        if hashes == 0 || hashes > 6 || !line[hashes..].starts_with(' ') {
            continue;
        }
        let base: String = line[hashes..]
            .trim()
            .to_lowercase()
            .chars()
            .filter(|c| c.is_alphanumeric() || matches!(c, '-' | '_' | ' '))
            .map(|c| if c == ' ' { '-' } else { c })
            .collect();
        let mut slug = base.clone();
        let mut n = 0;
        while seen.contains(&slug) {
            n += 1;
            slug = format!("{base}-{n}");
        }
        seen.insert(slug);
    }
    seen
}

/// Every inline link target `[text](target)` of a page, with its line number.
fn links(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (i, line) in prose(text).lines().enumerate() {
        let mut rest = line;
        while let Some(at) = rest.find("](") {
            let after = &rest[at + 2..];
            let Some(end) = after.find(')') else { break };
            let target = after[..end].split_whitespace().next().unwrap_or("");
            out.push((i + 1, target.to_string()));
            rest = &after[end..];
        }
    }
    out
}

/// What is wrong with one link of `page`, or None when it resolves.
fn check(page: &Path, target: &str) -> Option<String> {
    if target.contains("://") || target.starts_with("mailto:") {
        return None;
    }
    let (path, anchor) = match target.split_once('#') {
        Some((p, a)) => (p, Some(a)),
        None => (target, None),
    };
    let file = if path.is_empty() {
        page.to_path_buf()
    } else {
        page.parent().expect("a page has a directory").join(path)
    };
    if !file.exists() {
        return Some(format!("{} does not exist", file.display()));
    }
    let anchor = anchor?;
    if file.extension().and_then(|e| e.to_str()) != Some("md") {
        return Some(format!(
            "an anchor into {}, which is not Markdown",
            file.display()
        ));
    }
    let text = std::fs::read_to_string(&file).expect("a linked page reads");
    let known = anchors(&text);
    if known.contains(anchor) {
        None
    } else {
        Some(format!(
            "{} has no heading #{anchor} (its anchors: {known:?})",
            file.display()
        ))
    }
}

fn pages() -> Vec<PathBuf> {
    let mut pages = vec![root().join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root().join("docs"))
        .expect("docs/ lists")
        .map(|e| e.expect("a docs/ entry").path())
        .filter(|p| p.extension().and_then(|e| e.to_str()) == Some("md"))
        .collect();
    docs.sort();
    pages.extend(docs);
    pages
}

#[test]
fn every_link_in_the_readme_and_docs_resolves() {
    let mut broken = Vec::new();
    let mut count = 0;
    for page in pages() {
        let text = std::fs::read_to_string(&page).expect("the page reads");
        for (line, target) in links(&text) {
            count += 1;
            if let Some(why) = check(&page, &target) {
                broken.push(format!("{}:{line}: ({target}): {why}", page.display()));
            }
        }
    }
    assert!(
        count > 20,
        "only {count} links found: the scanner lost them"
    );
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn the_readme_is_short_and_links_every_page_of_docs() {
    let readme = std::fs::read_to_string(root().join("README.md")).expect("README.md reads");
    let lines = readme.lines().count();
    assert!(
        lines <= README_MAX_LINES,
        "README.md has {lines} lines, at most {README_MAX_LINES}: move detail into docs/"
    );
    let linked: BTreeSet<String> = links(&readme).into_iter().map(|(_, t)| t).collect();
    let unlinked: Vec<String> = pages()
        .into_iter()
        .skip(1)
        .map(|p| format!("docs/{}", p.file_name().unwrap().to_string_lossy()))
        .filter(|p| {
            !linked
                .iter()
                .any(|t| t == p || t.starts_with(&format!("{p}#")))
        })
        .collect();
    assert!(
        unlinked.is_empty(),
        "pages of docs/ the README does not link: {unlinked:?}"
    );
}

#[test]
fn the_checker_finds_a_broken_file_and_a_broken_anchor() {
    let readme = root().join("README.md");
    assert_eq!(check(&readme, "docs/cli.md"), None);
    assert!(check(&readme, "docs/no-such-page.md").is_some());
    let cli = std::fs::read_to_string(root().join("docs/cli.md")).unwrap();
    let first = anchors(&cli)
        .into_iter()
        .next()
        .expect("docs/cli.md has headings");
    assert_eq!(check(&readme, &format!("docs/cli.md#{first}")), None);
    assert!(check(&readme, "docs/cli.md#no-such-heading").is_some());
    assert!(check(&readme, "https://example.org/#x").is_none());
}

#[test]
fn anchors_follow_the_heading_rule() {
    let page = "# urcan\n## The vcan guest\n```\n# not a heading\n```\n## `urcan run` (the bridge)\n## The vcan guest\n";
    let got: Vec<String> = anchors(page).into_iter().collect();
    assert_eq!(
        got,
        [
            "the-vcan-guest",
            "the-vcan-guest-1",
            "urcan",
            "urcan-run-the-bridge"
        ]
    );
    assert_eq!(
        links("see [a](x.md) and [b](y.md#z)\n```\n[c](no.md)\n```\n"),
        [(1, "x.md".to_string()), (1, "y.md#z".to_string())]
    );
}
