//! `urcan pendant`: a terminal teach pendant and live bus monitor, a client of a running
//! bridge's control socket (`urcan run`, `urcan demo --serve`).
//!
//! It shows the arm (joints against their limits, the drives' CiA 402 states, the TCP pose,
//! jog settings, warnings, the fault), plots of the last ten seconds (tracking error, TCP
//! speed) and the bus (frames decoded as `urcan decode` does, rates per COB-ID, load), and
//! jogs with held keys — never by itself: arming (`e`) and a held jog key are two separate
//! steps, as with a three-position enabling device.
//!
//! Split so that everything but the terminal and the socket is pure and tested:
//! - [`snapshot`]: the status and configuration JSON, typed.
//! - [`state`]: the model and its safety rules (inputs in, requests out).
//! - [`keys`]: the key map; [`hold`]: hold-to-jog (key releases, or a 150 ms window).
//! - [`history`]: the plots' ten seconds; [`bus`]: the frame log and its filters; [`rates`]:
//!   rates per COB-ID and the exact load.
//! - [`view`]: ratatui rendering into a buffer.
//! - [`link`]: the socket and CAN reader threads; `run`: the terminal shell.

pub mod bus;
pub mod history;
pub mod hold;
pub mod keys;
pub mod link;
pub mod rates;
mod run;
pub mod snapshot;
pub mod state;
pub mod view;

pub use run::{run, Options};
