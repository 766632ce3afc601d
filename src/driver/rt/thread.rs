//! The cycle's loop on a thread of its own: a current-thread tokio runtime (its own epoll, in
//! which the cycle's timerfd and its CAN socket wait together) on a std thread that the
//! real-time settings are applied to. The caller's runtime keeps everything else (the control
//! socket, telemetry subscribers, logging of what the cycle reports through channels) and
//! waits for the result without blocking.

use std::future::Future;

use super::settings::{self, Outcome};
use crate::config::rt::RtConfig;

/// Stack of the cycle thread beyond the prefaulted part, bytes (the loop's own frames).
const STACK_BASE: usize = 2 << 20;

/// Runs `task()` on a new thread named `name`, with `rt`'s settings applied to it first (None:
/// an ordinary thread), on a current-thread runtime with I/O and time enabled. `task` is called
/// on that thread with the outcomes of the settings, so that anything it opens (a SocketCAN
/// socket, a timerfd) registers with that thread's reactor. The receiver yields its output, or
/// why the thread could not run it.
pub fn spawn_cycle<T, F, Fut>(
    name: &str,
    rt: Option<RtConfig>,
    task: F,
) -> Result<tokio::sync::oneshot::Receiver<Result<T, String>>, String>
where
    T: Send + 'static,
    F: FnOnce(Vec<Outcome>) -> Fut + Send + 'static,
    Fut: Future<Output = T>,
{
    let (tx, rx) = tokio::sync::oneshot::channel();
    let prefault = rt
        .as_ref()
        .map_or(0, |r| r.prefault_stack_kib as usize * 1024);
    std::thread::Builder::new()
        .name(name.to_owned())
        .stack_size(STACK_BASE + prefault)
        .spawn(move || {
            let outcomes = rt.as_ref().map(settings::apply).unwrap_or_default();
            let r = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .map_err(|e| format!("the cycle thread's runtime: {e}"))
                .map(|runtime| runtime.block_on(task(outcomes)));
            // The receiver gone: nobody waits for the result any more.
            let _ = tx.send(r);
        })
        .map_err(|e| format!("starting the cycle thread: {e}"))?;
    Ok(rx)
}

/// Waits for [`spawn_cycle`]'s result; a thread that died without one (a panic) is an error.
pub async fn join<T>(rx: tokio::sync::oneshot::Receiver<Result<T, String>>) -> Result<T, String> {
    rx.await
        .map_err(|_| "the cycle thread ended without a result (it panicked)".to_owned())?
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::driver::rt::timer::MonotonicTimer;
    use std::time::Duration;
    use tokio::time::Instant;

    /// The task runs on the named thread, with its own runtime, and its result comes back to
    /// the caller's runtime; deadlines it waits for on its timer fire in order.
    #[tokio::test]
    async fn the_cycle_thread_delivers_deadlines_in_order() {
        let rx = spawn_cycle("urcan-cycle-test", None, |outcomes| async move {
            assert!(outcomes.is_empty());
            let name = std::thread::current().name().map(str::to_owned);
            let mut timer = MonotonicTimer::new().unwrap();
            let t0 = Instant::now();
            // Deadlines given out of order are waited for in order.
            let mut deadlines = [3000u64, 1000, 2000, 500].map(Duration::from_micros);
            deadlines.sort();
            let mut woke = Vec::new();
            for d in deadlines {
                timer.sleep_until(t0 + d).await.unwrap();
                woke.push(t0.elapsed());
            }
            (name, deadlines, woke)
        })
        .unwrap();
        let (name, deadlines, woke) = join(rx).await.unwrap();
        assert_eq!(name.as_deref(), Some("urcan-cycle-test"));
        for (d, w) in deadlines.iter().zip(&woke) {
            assert!(w >= d, "woke at {w:?} before its deadline {d:?}");
        }
        assert!(woke.windows(2).all(|w| w[0] <= w[1]), "{woke:?}");
    }

    /// A task that panics is reported as such, not as a hang.
    #[tokio::test]
    async fn a_panicking_cycle_is_an_error() {
        let rx = spawn_cycle("urcan-cycle-panic", None, |_| async {
            if true {
                panic!("boom");
            }
        })
        .unwrap();
        assert!(join::<()>(rx).await.unwrap_err().contains("panicked"));
    }
}
