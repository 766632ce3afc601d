//! The control socket: how people and programs talk to a *running* bridge.
//!
//! - [`protocol`]: the line-delimited JSON requests and replies, parsed and checked without I/O.
//! - [`server`]: the Unix-socket listener inside `urcan run` / `urcan demo --serve` (tokio).
//! - [`client`]: the blocking client behind `urcan status`, `jog`, `move`, `enable`, ….
//! - [`tap`]: the bus frames a bridge relays to `subscribe_frames` clients (the pendant's bus
//!   view): a broadcast channel the cycle never waits on.
//!
//! Threat model: local users only. The socket is a filesystem object with mode 0600 in the
//! user's runtime directory; nothing listens on a network address.

#[cfg(all(unix, feature = "tokio"))]
pub mod client;
pub mod protocol;
#[cfg(all(unix, feature = "tokio"))]
pub mod server;
#[cfg(feature = "tokio")]
pub mod tap;

/// The default socket path for an interface: `$XDG_RUNTIME_DIR/urcan.sock` (one bridge per
/// user session), else `/tmp/urcan-<iface>.sock`.
pub fn default_socket_path(iface: &str) -> std::path::PathBuf {
    match std::env::var_os("XDG_RUNTIME_DIR") {
        Some(d) if !d.is_empty() => std::path::Path::new(&d).join("urcan.sock"),
        _ => std::path::PathBuf::from(format!("/tmp/urcan-{iface}.sock")),
    }
}

/// The master command a request maps to (`None`: answered by the server itself).
pub fn to_command(req: &protocol::Request) -> Option<crate::bridge::master::Command> {
    use crate::bridge::master::Command;
    use crate::control::jog::{JogFrame, JogInput};
    use crate::control::{MotionCommand, Program};
    use protocol::Request;
    Some(match req {
        Request::Status
        | Request::Subscribe { .. }
        | Request::Config
        | Request::SubscribeFrames { .. } => return None,
        Request::Enable => Command::Enable,
        Request::Disable => Command::Disable,
        Request::Stop => Command::Stop,
        Request::ResetFault => Command::ResetFault,
        Request::Jog {
            linear,
            angular,
            frame,
        } => Command::Motion(MotionCommand::Jog(JogInput::Twist {
            linear: *linear,
            angular: *angular,
            frame: match frame {
                protocol::Frame::Base => JogFrame::Base,
                protocol::Frame::Tool => JogFrame::Tool,
            },
        })),
        Request::JogJoint { joint, speed } => {
            Command::Motion(MotionCommand::Jog(JogInput::Joint {
                joint: joint - 1,
                speed: *speed,
            }))
        }
        Request::JogStop => Command::Motion(MotionCommand::Jog(JogInput::Stop)),
        Request::MoveJoints {
            target,
            duration,
            speed,
        } => Command::Motion(MotionCommand::Program(Program::MoveJoints {
            target: *target,
            timing: match duration {
                Some(d) => crate::control::trajectory::MoveTiming::Duration(*d),
                None => {
                    crate::control::trajectory::MoveTiming::LimitFraction(speed.unwrap_or(0.25))
                }
            },
        })),
        Request::MovePose {
            position,
            rotvec,
            speed,
        } => Command::Motion(MotionCommand::Program(Program::MovePose {
            position: *position,
            rotvec: *rotvec,
            speed: speed.unwrap_or(0.1),
        })),
    })
}
