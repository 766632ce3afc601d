//! The INI layer of CiA 306: lines into sections of `key=value` pairs, each with its line.
//!
//! What the format allows and what this layer refuses, so that the layer above sees only
//! well-formed sections:
//! - `;` starts a comment line; `value ;comment` (a `;` after white space) ends a value, as
//!   python-canopen's reader (configparser with `inline_comment_prefixes=';'`) treats it;
//! - LF or CRLF line ends, a UTF-8 byte-order mark, white space around keys and values;
//! - section names and keys are case-insensitive: `[1018SUB1]` is `[1018sub1]`, and two
//!   spellings of one name are a duplicate (an error naming both lines);
//! - a line that is neither a header, a pair nor a comment, a pair before the first header,
//!   and control characters (binary data) are errors naming their line.

use super::EdsError;

/// One `key=value` line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pair {
    /// The key as written.
    pub key: String,
    /// The value, trimmed, without an inline comment.
    pub value: String,
    /// 1-based line number.
    pub line: usize,
}

/// One `[name]` section and its pairs in file order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Section {
    /// The name as written (between the brackets, trimmed).
    pub name: String,
    /// 1-based line of the header.
    pub line: usize,
    /// The pairs, in file order, keys unique (case-insensitively).
    pub pairs: Vec<Pair>,
}

impl Section {
    /// The pair with `key` (case-insensitive).
    pub fn get(&self, key: &str) -> Option<&Pair> {
        self.pairs.iter().find(|p| p.key.eq_ignore_ascii_case(key))
    }
}

fn err(file: &str, line: usize, message: impl Into<String>) -> EdsError {
    EdsError {
        file: file.to_string(),
        line,
        message: message.into(),
    }
}

/// Splits `text` into sections. `file` names the file in errors.
pub fn sections(text: &str, file: &str) -> Result<Vec<Section>, EdsError> {
    let text = text.strip_prefix('\u{FEFF}').unwrap_or(text);
    let mut out: Vec<Section> = Vec::new();
    let mut names: std::collections::HashMap<String, usize> = Default::default();
    let mut keys: std::collections::HashMap<String, usize> = Default::default();
    let n_lines = text.split('\n').count();
    for (i, raw) in text.split('\n').enumerate() {
        let line = i + 1;
        let raw = raw.strip_suffix('\r').unwrap_or(raw);
        // A DOS end-of-file mark (Ctrl-Z) on the last line is what old editors left behind.
        let raw = if line == n_lines {
            raw.trim_end_matches('\u{1A}')
        } else {
            raw
        };
        if let Some(c) = raw.chars().find(|c| c.is_control() && *c != '\t') {
            return Err(err(
                file,
                line,
                format!(
                    "control character U+{:04X}: binary data, not an EDS text line",
                    c as u32
                ),
            ));
        }
        let t = raw.trim();
        if t.is_empty() || t.starts_with(';') {
            continue;
        }
        if let Some(rest) = t.strip_prefix('[') {
            let Some(close) = rest.find(']') else {
                return Err(err(file, line, format!("section header without ']': {t}")));
            };
            let name = rest[..close].trim();
            let after = strip_inline_comment(rest[close + 1..].trim());
            if !after.is_empty() {
                return Err(err(
                    file,
                    line,
                    format!("text after the section header [{name}]: {after}"),
                ));
            }
            if name.is_empty() {
                return Err(err(file, line, "empty section name []"));
            }
            let lower = name.to_ascii_lowercase();
            if let Some(first) = names.get(&lower) {
                return Err(err(
                    file,
                    line,
                    format!("duplicate section [{name}] (first at line {first})"),
                ));
            }
            names.insert(lower, line);
            keys.clear();
            out.push(Section {
                name: name.to_string(),
                line,
                pairs: Vec::new(),
            });
            continue;
        }
        let Some((k, v)) = t.split_once('=') else {
            return Err(err(
                file,
                line,
                format!("expected [section], key=value or a ; comment, found: {t}"),
            ));
        };
        let key = k.trim();
        if key.is_empty() {
            return Err(err(file, line, format!("empty key: {t}")));
        }
        let Some(sec) = out.last_mut() else {
            return Err(err(
                file,
                line,
                format!("{key}= before the first [section]"),
            ));
        };
        let lower = key.to_ascii_lowercase();
        if let Some(first) = keys.get(&lower) {
            return Err(err(
                file,
                line,
                format!(
                    "duplicate key {key} in [{}] (first at line {first})",
                    sec.name
                ),
            ));
        }
        keys.insert(lower, line);
        sec.pairs.push(Pair {
            key: key.to_string(),
            value: strip_inline_comment(v.trim()).to_string(),
            line,
        });
    }
    Ok(out)
}

/// `value ;comment` → `value` (a `;` counts only after white space, as in configparser).
fn strip_inline_comment(v: &str) -> &str {
    if v.starts_with(';') {
        return "";
    }
    let b = v.as_bytes();
    for i in 1..b.len() {
        if b[i] == b';' && (b[i - 1] == b' ' || b[i - 1] == b'\t') {
            return v[..i].trim_end();
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_comments_crlf_and_bom() {
        let s = sections(
            "\u{FEFF}; head\r\n[A]\r\nx = 1 ; one\r\ny=a;b\r\n\r\n[b]\nz=\n",
            "f.eds",
        )
        .unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].name, "A");
        assert_eq!(s[0].line, 2);
        assert_eq!(s[0].get("X").unwrap().value, "1");
        assert_eq!(s[0].get("y").unwrap().value, "a;b");
        assert_eq!(s[1].get("z").unwrap().value, "");
        assert_eq!(s[1].get("z").unwrap().line, 7);
    }

    #[test]
    fn errors_name_the_line() {
        let e = sections("[A]\nx=1\n[a]\n", "f.eds").unwrap_err();
        assert_eq!((e.line, e.file.as_str()), (3, "f.eds"));
        assert!(e.message.contains("duplicate section"), "{e}");
        let e = sections("[A]\nx=1\nX=2\n", "f.eds").unwrap_err();
        assert_eq!(e.line, 3);
        assert!(e.message.contains("duplicate key"), "{e}");
        assert_eq!(sections("x=1\n", "f").unwrap_err().line, 1);
        assert_eq!(sections("[A]\njunk\n", "f").unwrap_err().line, 2);
        assert_eq!(sections("[A\n", "f").unwrap_err().line, 1);
        assert_eq!(sections("[A]\n\0\u{1}x\n", "f").unwrap_err().line, 2);
        assert!(sections("[A]\nx=1\n\u{1A}", "f").is_ok());
    }
}
