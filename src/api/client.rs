//! A blocking client of the control socket, for the CLI (`urcan status`, `jog`, `move`, …):
//! send one request, read lines until the reply with its id (pushed telemetry and events in
//! between are skipped).

use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A connection to a running bridge.
pub struct Client {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
    path: PathBuf,
    next_id: u64,
}

/// What went wrong talking to the bridge.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// No bridge at that path.
    #[error("no urcan bridge at {path} ({source}); start one with `urcan run --iface …` or `urcan demo --serve`, or pass --socket")]
    Connect {
        /// The path tried.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The connection broke.
    #[error("control socket {path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The bridge answered no.
    #[error("{message}")]
    Refused {
        /// The error code.
        code: String,
        /// Its message.
        message: String,
    },
    /// The bridge said something that is not a reply.
    #[error("control socket {path}: unexpected reply {line}")]
    Protocol {
        /// The path.
        path: PathBuf,
        /// The line.
        line: String,
    },
}

/// Where a client looks for the bridge when no `--socket` is given: the path
/// [`super::default_socket_path`] uses under `$XDG_RUNTIME_DIR`, else the one `/tmp/urcan-*.sock`
/// there is.
pub fn find_socket() -> Result<PathBuf, String> {
    if let Some(d) = std::env::var_os("XDG_RUNTIME_DIR").filter(|d| !d.is_empty()) {
        return Ok(Path::new(&d).join("urcan.sock"));
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir("/tmp")
        .map_err(|e| format!("/tmp: {e}"))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("urcan-") && n.ends_with(".sock"))
        })
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err("no control socket found (no $XDG_RUNTIME_DIR/urcan.sock, no /tmp/urcan-*.sock): is a bridge running? pass --socket".into()),
        _ => Err(format!(
            "several control sockets: {}; pass --socket",
            found.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
        )),
    }
}

impl Client {
    /// Connects.
    pub fn connect(path: &Path) -> Result<Self, ClientError> {
        let s = UnixStream::connect(path).map_err(|source| ClientError::Connect {
            path: path.to_path_buf(),
            source,
        })?;
        let _ = s.set_read_timeout(Some(Duration::from_secs(10)));
        let writer = s.try_clone().map_err(|source| ClientError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            reader: BufReader::new(s),
            writer,
            path: path.to_path_buf(),
            next_id: 1,
        })
    }

    fn io(&self, source: std::io::Error) -> ClientError {
        ClientError::Io {
            path: self.path.clone(),
            source,
        }
    }

    /// Sends `cmd` with `fields`, returns the reply's `result` (Null when none).
    pub fn request(&mut self, cmd: &str, fields: Value) -> Result<Value, ClientError> {
        let id = self.send(cmd, fields)?;
        self.reply(id)
    }

    /// Sends without waiting; returns the id to wait for with [`Client::reply`].
    pub fn send(&mut self, cmd: &str, fields: Value) -> Result<u64, ClientError> {
        let id = self.next_id;
        self.next_id += 1;
        let mut req = json!({ "id": id, "cmd": cmd });
        if let (Value::Object(r), Value::Object(f)) = (&mut req, fields) {
            r.extend(f);
        }
        let mut line = req.to_string();
        line.push('\n');
        self.writer
            .write_all(line.as_bytes())
            .map_err(|e| self.io(e))?;
        Ok(id)
    }

    /// Reads until the reply to `id`.
    pub fn reply(&mut self, id: u64) -> Result<Value, ClientError> {
        loop {
            let mut line = String::new();
            let n = self.reader.read_line(&mut line).map_err(|e| self.io(e))?;
            if n == 0 {
                return Err(self.io(std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    "the bridge closed the connection",
                )));
            }
            let v: Value = serde_json::from_str(&line).map_err(|_| ClientError::Protocol {
                path: self.path.clone(),
                line: line.trim().to_string(),
            })?;
            if v.get("id") != Some(&Value::from(id)) {
                continue;
            }
            if v["ok"] == true {
                return Ok(v.get("result").cloned().unwrap_or(Value::Null));
            }
            return Err(ClientError::Refused {
                code: v["error"]["code"].as_str().unwrap_or("error").to_string(),
                message: v["error"]["message"]
                    .as_str()
                    .unwrap_or("refused")
                    .to_string(),
            });
        }
    }

    /// The bridge's status.
    pub fn status(&mut self) -> Result<Value, ClientError> {
        self.request("status", json!({}))
    }
}
