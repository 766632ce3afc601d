//! The control socket: how people and programs talk to a *running* bridge.
//!
//! - [`protocol`]: the line-delimited JSON requests and replies, parsed and checked without I/O.
//! - [`server`]: the Unix-socket listener inside `urcan run` / `urcan demo --serve` (tokio).
//! - [`client`]: the blocking client behind `urcan status`, `jog`, `move`, `enable`, ….
//!
//! Threat model: local users only. The socket is a filesystem object with mode 0600 in the
//! user's runtime directory; nothing listens on a network address.

#[cfg(unix)]
pub mod client;
pub mod protocol;
#[cfg(unix)]
pub mod server;

/// The default socket path for an interface: `$XDG_RUNTIME_DIR/urcan.sock` (one bridge per
/// user session), else `/tmp/urcan-<iface>.sock`.
pub fn default_socket_path(iface: &str) -> std::path::PathBuf {
    match std::env::var_os("XDG_RUNTIME_DIR") {
        Some(d) if !d.is_empty() => std::path::Path::new(&d).join("urcan.sock"),
        _ => std::path::PathBuf::from(format!("/tmp/urcan-{iface}.sock")),
    }
}
