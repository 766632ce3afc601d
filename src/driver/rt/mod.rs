//! The cycle on time (feature `rt`, Linux): a microsecond timer, a thread of its own and the
//! real-time settings the kernel is asked for.
//!
//! tokio's timer wheel has millisecond granularity, so a cycle woken by `tokio::time::sleep`
//! leaves up to a millisecond late by construction. Here instead:
//! - [`timer::MonotonicTimer`]: an absolute `CLOCK_MONOTONIC` timerfd. It is registered with the
//!   runtime's epoll like the CAN socket, so one `epoll_wait` waits for the deadline and the
//!   frames, and a deadline wakes the loop within the kernel's timer slack, not the wheel's
//!   millisecond ([`super::Wake::Monotonic`]).
//! - [`thread::spawn_cycle`]: the cycle's loop on a thread of its own with a current-thread
//!   runtime (its own epoll), real-time settings applied to that thread only; the control
//!   socket, telemetry and logging stay on the caller's runtime.
//! - [`settings`]: SCHED_FIFO, `mlockall`, a pre-faulted stack, CPU affinity — each applied when
//!   the system permits it and otherwise reported as one line naming what was refused and why
//!   ([`settings::Outcome`]); the explanation is pure ([`settings::explain_refusal`]).

pub mod settings;
pub mod thread;
pub mod timer;
