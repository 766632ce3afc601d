//! The frame tap: every frame on the bridge's bus, relayed to control-socket clients that ask
//! with `subscribe_frames` (the pendant's bus view when it has no CAN interface of its own, as
//! with `urcan demo --serve`'s in-process bus).
//!
//! Why it cannot hold up the cycle: the bus side only ever does a non-blocking
//! [`broadcast::Sender::send`] (a receiver that falls behind loses the oldest frames and is told
//! how many), and each subscriber's batching and JSON formatting runs on its own OS thread, not
//! on the runtime that runs the master, into that client's bounded queue (a full queue drops the
//! batch and counts it). What is lost is reported in the next batch's `lost`, so a reader knows
//! its frame rates are low rather than believing them.
//!
//! Wire format, one line per batch: `{"frames": [[t_us, cob_id, "hex data"], …], "lost": n}`;
//! `t_us` is the bus's receive timestamp (µs on the bus's own clock: compare only differences).

use crate::bus::{Bus, BusErrorKind, BusEvent};
use crate::canopen::CanFrame;
use serde_json::Value;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{broadcast, mpsc};

/// Frames the broadcast holds for a lagging subscriber: ~2.5 s of the default cycle's 6 500
/// frames/s, far more than one batch.
pub const TAP_CAPACITY: usize = 16 * 1024;

/// At most this many frames per pushed line (a long batch is split), so a line stays well
/// under a megabyte.
pub const MAX_FRAMES_PER_LINE: usize = 4096;

/// One frame with its bus timestamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TappedFrame {
    /// Receive time, µs on the bus's clock.
    pub t_us: u64,
    /// The frame.
    pub frame: CanFrame,
}

/// What the tap carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tapped {
    /// A frame seen on the bus.
    Frame(TappedFrame),
    /// Frames the tap's own bus endpoint lost (its receive queue overflowed).
    Lost(u64),
}

/// The sending side of a tap; subscribers call `subscribe()` on it.
pub type FrameTap = broadcast::Sender<Tapped>;

/// A new tap with [`TAP_CAPACITY`].
pub fn channel() -> FrameTap {
    broadcast::channel(TAP_CAPACITY).0
}

/// Copies every frame `bus` receives into `tap` until the bus fails; returns why it ended.
/// `bus` is an endpoint (or socket) of its own that only listens, so it sees the frames of
/// the master and of the drives alike.
pub async fn forward(bus: Bus, tap: FrameTap) -> String {
    loop {
        match bus.recv().await {
            Ok(BusEvent::Frame {
                frame,
                timestamp_us,
            }) => {
                // No receiver is not an error: nobody is watching.
                let _ = tap.send(Tapped::Frame(TappedFrame {
                    t_us: timestamp_us,
                    frame,
                }));
            }
            Ok(BusEvent::Error(BusErrorKind::RxOverflow { dropped })) => {
                let _ = tap.send(Tapped::Lost(dropped));
            }
            Ok(BusEvent::Error(_)) => {}
            Err(e) => return format!("frame tap on {}: {e}", bus.name()),
        }
    }
}

/// One pushed line (newline included).
pub fn frames_line(frames: &[TappedFrame], lost: u64) -> String {
    let list: Vec<Value> = frames
        .iter()
        .map(|f| {
            let hex: String = f.frame.data().iter().map(|b| format!("{b:02X}")).collect();
            Value::Array(vec![f.t_us.into(), f.frame.id().into(), hex.into()])
        })
        .collect();
    let mut s = serde_json::json!({ "frames": list, "lost": lost }).to_string();
    s.push('\n');
    s
}

/// Reads a pushed `{"frames": …, "lost": …}` object back (the client side of
/// [`frames_line`]).
pub fn parse_frames(v: &Value) -> Result<(Vec<TappedFrame>, u64), String> {
    let list = v["frames"]
        .as_array()
        .ok_or_else(|| "frames: not an array".to_string())?;
    let mut out = Vec::with_capacity(list.len());
    for item in list {
        let bad = || format!("frames: malformed entry {item}");
        let a = item.as_array().filter(|a| a.len() == 3).ok_or_else(bad)?;
        let t_us = a[0].as_u64().ok_or_else(bad)?;
        let id = a[1]
            .as_u64()
            .and_then(|i| u16::try_from(i).ok())
            .ok_or_else(bad)?;
        let hex = a[2].as_str().filter(|h| h.len() % 2 == 0).ok_or_else(bad)?;
        let data = (0..hex.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&hex[i..i + 2], 16))
            .collect::<Result<Vec<u8>, _>>()
            .map_err(|_| bad())?;
        let frame = CanFrame::new(id, &data).map_err(|e| format!("frames: {e}"))?;
        out.push(TappedFrame { t_us, frame });
    }
    Ok((out, v["lost"].as_u64().unwrap_or(0)))
}

/// One subscriber's relay, run on its own thread: every `batch`, everything the tap holds for
/// it goes to the client's queue as lines, until `stop` is set, the client's queue closes or
/// the tap does. Never blocks on the client: a full queue loses the batch (counted).
pub fn relay(
    mut rx: broadcast::Receiver<Tapped>,
    tx: mpsc::Sender<String>,
    batch: Duration,
    stop: Arc<AtomicBool>,
) {
    let mut frames = Vec::new();
    let mut lost = 0u64;
    loop {
        std::thread::sleep(batch);
        if stop.load(Ordering::Relaxed) || tx.is_closed() {
            return;
        }
        let mut closed = false;
        loop {
            match rx.try_recv() {
                Ok(Tapped::Frame(f)) => frames.push(f),
                Ok(Tapped::Lost(n)) => lost += n,
                Err(broadcast::error::TryRecvError::Lagged(n)) => lost += n,
                Err(broadcast::error::TryRecvError::Empty) => break,
                Err(broadcast::error::TryRecvError::Closed) => {
                    closed = true;
                    break;
                }
            }
        }
        let mut chunks: Vec<&[TappedFrame]> = frames.chunks(MAX_FRAMES_PER_LINE).collect();
        if chunks.is_empty() && lost > 0 {
            chunks.push(&[]);
        }
        for c in chunks {
            match tx.try_send(frames_line(c, lost)) {
                Ok(()) => lost = 0,
                Err(mpsc::error::TrySendError::Full(_)) => lost += c.len() as u64,
                Err(mpsc::error::TrySendError::Closed(_)) => return,
            }
        }
        frames.clear();
        if closed {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(id: u16, data: &[u8]) -> CanFrame {
        CanFrame::new(id, data).unwrap()
    }

    #[test]
    fn lines_round_trip() {
        let frames = [
            TappedFrame {
                t_us: 1_000_000,
                frame: f(0x080, &[]),
            },
            TappedFrame {
                t_us: 1_000_120,
                frame: f(0x181, &[1, 2, 3, 0xAB, 0, 0, 0, 0xFF]),
            },
        ];
        let line = frames_line(&frames, 7);
        assert!(line.ends_with('\n') && !line.trim_end().contains('\n'));
        let v: Value = serde_json::from_str(&line).unwrap();
        assert_eq!(
            v["frames"][1],
            serde_json::json!([1000120, 385, "010203AB000000FF"])
        );
        assert_eq!(parse_frames(&v).unwrap(), (frames.to_vec(), 7));
        for bad in [
            r#"{"frames": [[1, 2]]}"#,
            r#"{"frames": [[1, 4096, ""]]}"#,
            r#"{"frames": [[1, 1, "0"]]}"#,
            r#"{"frames": [[1, 1, "zz"]]}"#,
            r#"{"frames": [[1, 1, "000000000000000000"]]}"#,
            r#"{"frames": 3}"#,
        ] {
            let v: Value = serde_json::from_str(bad).unwrap();
            assert!(parse_frames(&v).is_err(), "{bad}");
        }
    }

    /// A subscriber whose client never reads loses batches (counted) and never blocks the
    /// sender; one that reads gets every frame, and what the tap lost upstream.
    #[test]
    fn relay_drops_for_a_full_client_and_reports_it() {
        let tap = channel();
        let (tx, mut rx) = mpsc::channel::<String>(1);
        let stop = Arc::new(AtomicBool::new(false));
        let sub = tap.subscribe();
        let s2 = stop.clone();
        let t = std::thread::spawn(move || relay(sub, tx, Duration::from_millis(10), s2));
        let send = |n: u64, base: u64| {
            for i in 0..n {
                tap.send(Tapped::Frame(TappedFrame {
                    t_us: base + i,
                    frame: f(0x080, &[]),
                }))
                .unwrap();
            }
        };
        send(5, 0);
        let first = rx.blocking_recv().unwrap();
        let v: Value = serde_json::from_str(&first).unwrap();
        assert_eq!(parse_frames(&v).unwrap().0.len(), 5);
        // Nobody reads now: the queue (1 line) fills, later batches are lost and counted.
        for k in 0..5 {
            send(10, 100 * (k + 1));
            std::thread::sleep(Duration::from_millis(25));
        }
        tap.send(Tapped::Lost(3)).unwrap();
        std::thread::sleep(Duration::from_millis(25));
        let queued = rx.blocking_recv().unwrap();
        let (got, _) = parse_frames(&serde_json::from_str(&queued).unwrap()).unwrap();
        assert!(got.len() >= 10, "the batch that fitted: {}", got.len());
        // The next line that fits says how much was lost in between.
        let mut total_lost = 0;
        let t0 = std::time::Instant::now();
        while total_lost == 0 && t0.elapsed() < Duration::from_secs(10) {
            if let Ok(l) = rx.try_recv() {
                total_lost = parse_frames(&serde_json::from_str(&l).unwrap()).unwrap().1;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        // Every frame is either delivered or counted: 50 sent while nobody read, 3 upstream.
        assert_eq!(got.len() as u64 + total_lost, 50 + 3, "lost {total_lost}");
        stop.store(true, Ordering::Relaxed);
        t.join().unwrap();
    }
}
