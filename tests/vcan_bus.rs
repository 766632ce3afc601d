//! SocketCAN tests against a real virtual CAN interface.
//!
//! Every test here is ignored by default: it needs a kernel with CAN and a `vcan` interface
//! that is up. scripts/vcan-tests.sh runs them (on the host where the kernel has vcan, in a
//! qemu guest where it does not). The interface is `$URCAN_VCAN`, default `vcan0`.
//!
//! The tests of one binary run in parallel on the same interface, so each test uses its own
//! identifier range and installs a kernel filter for it: no test sees another's frames.
#![cfg(target_os = "linux")]

use std::time::Duration;

use tokio::time::timeout;
use urcan::bus::{
    err_class, BusError, BusErrorKind, BusEvent, IdFilter, SocketCanBus, SocketCanOptions,
};
use urcan::canopen::CanFrame;

const WAIT: Duration = Duration::from_secs(5);

fn iface() -> String {
    std::env::var("URCAN_VCAN").unwrap_or_else(|_| "vcan0".to_owned())
}

/// Opens a socket for data-frame tests: error frames off (the error-frame test injects one,
/// and it must not surprise the tests running next to it).
fn open(filters: Vec<IdFilter>, recv_own: bool) -> SocketCanBus {
    let opts = SocketCanOptions {
        filters,
        recv_own,
        error_mask: 0,
        ..SocketCanOptions::default()
    };
    SocketCanBus::open_with(&iface(), &opts).unwrap_or_else(|e| panic!("{e}"))
}

async fn next_frame(bus: &SocketCanBus) -> CanFrame {
    match timeout(WAIT, bus.recv()).await {
        Ok(Ok(BusEvent::Frame { frame, .. })) => frame,
        Ok(Ok(other)) => panic!("expected a frame, got {other:?}"),
        Ok(Err(e)) => panic!("receive failed: {e}"),
        Err(_) => panic!("no frame within {WAIT:?}"),
    }
}

/// Nothing more arrives within a short wait.
async fn assert_quiet(bus: &SocketCanBus) {
    if let Ok(ev) = timeout(Duration::from_millis(200), bus.recv()).await {
        panic!("expected nothing, got {ev:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
async fn two_sockets_exchange_frames_in_order() {
    // Range 0x100..0x17F.
    let range = IdFilter::new(0x100, 0x780);
    let tx = open(vec![range], false);
    let rx = open(vec![range], false);
    const N: u16 = 500;
    let reader = tokio::spawn(async move {
        let mut got = Vec::new();
        for _ in 0..N {
            got.push(next_frame(&rx).await);
        }
        got
    });
    for i in 0..N {
        let f = CanFrame::new(0x100 + (i % 0x80), &i.to_le_bytes()).unwrap();
        tx.send(&f).await.unwrap();
        if i % 32 == 31 {
            // Let the reader drain: a socket receive buffer is a few hundred frames.
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
    }
    let got = reader.await.unwrap();
    for (i, f) in got.iter().enumerate() {
        let i = i as u16;
        assert_eq!(f.id(), 0x100 + (i % 0x80), "frame {i}");
        assert_eq!(f.data(), i.to_le_bytes(), "frame {i} out of order");
    }
}

#[tokio::test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
async fn own_frames_only_when_enabled() {
    // Range 0x300..0x37F.
    let range = IdFilter::new(0x300, 0x780);
    let quiet = open(vec![range], false);
    let echo = open(vec![range], true);
    let f = CanFrame::new(0x301, &[1, 2]).unwrap();
    quiet.send(&f).await.unwrap();
    assert_eq!(next_frame(&echo).await, f, "other sockets see the frame");
    assert_quiet(&quiet).await;

    let g = CanFrame::new(0x302, &[3]).unwrap();
    echo.send(&g).await.unwrap();
    assert_eq!(
        next_frame(&echo).await,
        g,
        "own frame comes back with recv_own"
    );
    assert_eq!(next_frame(&quiet).await, g);

    echo.set_recv_own(false).unwrap();
    echo.send(&f).await.unwrap();
    assert_eq!(next_frame(&quiet).await, f);
    assert_quiet(&echo).await;
}

#[tokio::test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
async fn kernel_filters_select_ids() {
    // Range 0x200..0x27F for this test's traffic.
    let tx = open(vec![IdFilter::new(0x200, 0x780)], false);
    let rx = open(vec![IdFilter::exact(0x201), IdFilter::exact(0x203)], false);
    for id in [0x201, 0x202, 0x203, 0x204, 0x201] {
        tx.send(&CanFrame::new(id, &[id as u8]).unwrap())
            .await
            .unwrap();
    }
    let ids: Vec<u16> = [
        next_frame(&rx).await,
        next_frame(&rx).await,
        next_frame(&rx).await,
    ]
    .iter()
    .map(|f| f.id())
    .collect();
    assert_eq!(ids, [0x201, 0x203, 0x201]);
    assert_quiet(&rx).await;

    // An empty list receives nothing; then a new filter takes effect.
    rx.set_filters(&[]).unwrap();
    tx.send(&CanFrame::new(0x201, &[]).unwrap()).await.unwrap();
    assert_quiet(&rx).await;
    rx.set_filters(&[IdFilter::exact(0x204)]).unwrap();
    tx.send(&CanFrame::new(0x204, &[4]).unwrap()).await.unwrap();
    assert_eq!(next_frame(&rx).await.id(), 0x204);
}

#[tokio::test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
async fn unrepresentable_frames_are_reported() {
    use socketcan::{CanDataFrame, CanRemoteFrame, EmbeddedFrame, ExtendedId, Socket, StandardId};
    // Only this test's ids: extended 0x1ABCDE00 and an RTR for 0x5F0. A standard-id filter
    // excludes extended frames by design, so the receiver accepts all and skips others.
    let rx = open(vec![IdFilter::ACCEPT_ALL], false);
    let raw = socketcan::CanSocket::open(&iface()).unwrap();
    let ext = CanDataFrame::new(ExtendedId::new(0x1ABC_DE00).unwrap(), &[0xAA]).unwrap();
    raw.write_frame(&ext).unwrap();
    let rtr = CanRemoteFrame::new_remote(StandardId::new(0x5F0).unwrap(), 2).unwrap();
    raw.write_frame(&rtr).unwrap();
    let mut seen = Vec::new();
    while seen.len() < 2 {
        match timeout(WAIT, rx.recv()).await {
            Ok(Ok(BusEvent::Error(BusErrorKind::Unsupported { description, .. }))) => {
                if description == "1ABCDE00#AA" || description == "5F0#R2" {
                    seen.push(description);
                }
            }
            Ok(Ok(_)) => {} // another test's traffic
            Ok(Err(e)) => panic!("{e}"),
            Err(_) => panic!("unsupported frames not reported; saw {seen:?}"),
        }
    }
    assert_eq!(seen, ["1ABCDE00#AA", "5F0#R2"]);
}

#[tokio::test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
async fn error_frames_become_events() {
    use socketcan::{CanErrorFrame, Socket};
    // vcan has no controller to raise real error frames, but the kernel delivers an error
    // frame written to the interface to every socket whose error mask selects it. Data
    // frames are filtered out entirely, so other tests' traffic does not interfere.
    let rx = SocketCanBus::open_with(
        &iface(),
        &SocketCanOptions {
            filters: vec![],
            ..SocketCanOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let raw = socketcan::CanSocket::open(&iface()).unwrap();
    let err = CanErrorFrame::new_error(
        err_class::CRTL | err_class::BUSOFF,
        &[0, 0x20, 0, 0, 0, 0, 0, 0],
    )
    .unwrap();
    if let Err(e) = raw.write_frame(&err) {
        // Some kernels refuse user-space error frames; the decoding is unit-tested on a
        // constructed frame (src/bus/socket.rs), so this is not a failure of urcan.
        eprintln!("kernel refused to inject an error frame ({e}); decoding is unit-tested");
        return;
    }
    let first = timeout(WAIT, rx.recv())
        .await
        .expect("error frame")
        .unwrap();
    let second = timeout(WAIT, rx.recv())
        .await
        .expect("second event")
        .unwrap();
    assert_eq!(
        first,
        BusEvent::Error(BusErrorKind::Controller(urcan::bus::ControllerStatus(0x20)))
    );
    assert_eq!(second, BusEvent::Error(BusErrorKind::BusOff));
}

#[tokio::test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
async fn missing_interface_is_named() {
    let e = SocketCanBus::open("urcanmissing9").unwrap_err();
    assert!(matches!(e, BusError::NoSuchInterface { .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("urcanmissing9") && msg.contains("ip link add"),
        "{msg}"
    );
}

#[tokio::test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
async fn timestamps_are_wall_clock_micros() {
    // Range 0x400..0x47F.
    let range = IdFilter::new(0x400, 0x780);
    let tx = open(vec![range], false);
    let rx = open(vec![range], false);
    let before = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as u64;
    tx.send(&CanFrame::new(0x401, &[]).unwrap()).await.unwrap();
    match timeout(WAIT, rx.recv()).await.unwrap().unwrap() {
        BusEvent::Frame { timestamp_us, .. } => {
            assert!(
                timestamp_us + 1_000_000 >= before && timestamp_us <= before + 10_000_000,
                "timestamp {timestamp_us} far from now {before}"
            );
        }
        e => panic!("{e:?}"),
    }
}

#[tokio::test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
async fn frames_the_kernel_drops_are_counted() {
    // Range 0x480..0x4FF. A receiver with the smallest receive buffer that is not read while
    // 2000 frames go out: the kernel must drop most of them, and the counter must say exactly
    // how many of those sent did not arrive.
    let range = IdFilter::new(0x480, 0x780);
    let tx = open(vec![range], false);
    let rx = open(vec![range], false);
    rx.set_receive_buffer(0).unwrap();
    assert_eq!(
        rx.kernel_drops().unwrap(),
        0,
        "a fresh socket has dropped nothing"
    );
    const N: u64 = 2000;
    for k in 0..N {
        tx.send(&CanFrame::new(0x481, &(k as u32).to_le_bytes()).unwrap())
            .await
            .unwrap();
    }
    let mut received = 0u64;
    while let Ok(ev) = timeout(Duration::from_millis(300), rx.recv()).await {
        assert!(matches!(ev, Ok(BusEvent::Frame { .. })), "{ev:?}");
        received += 1;
    }
    let dropped = rx.kernel_drops().unwrap();
    assert!(
        dropped > 0,
        "2000 frames into a minimal buffer: none dropped?"
    );
    assert_eq!(
        received + dropped,
        N,
        "{received} received + {dropped} dropped"
    );
    // The sender's own counter is untouched.
    assert_eq!(tx.kernel_drops().unwrap(), 0);
}
