//! The in-process buses from outside the crate: a lockstep exchange on the clock-free
//! `SyncBus`, and the async `Bus` enum carrying a SYNC / TPDO round trip.

use urcan::bus::{Bus, BusEvent, IdFilter, InProcessBus, SyncBus};
use urcan::canopen::CanFrame;

/// Master sends SYNC each 2 ms of virtual time; six "drives" answer with a TPDO1 each.
/// Returns everything the master saw, with virtual timestamps.
fn lockstep_run(cycles: u64) -> Vec<(CanFrame, u64)> {
    let bus = SyncBus::new();
    let master = bus.endpoint("master");
    let drives: Vec<_> = (1..=6u16)
        .map(|n| {
            let ep = bus.endpoint(&format!("drive{n}"));
            ep.set_filters(&[IdFilter::exact(0x080)]);
            (n, ep)
        })
        .collect();
    let mut seen = Vec::new();
    for cycle in 0..cycles {
        bus.set_time_us(cycle * 2000);
        master.send(&CanFrame::new(0x080, &[]).unwrap());
        for (n, ep) in &drives {
            while let Some(f) = ep.try_recv() {
                assert_eq!(f.id(), 0x080);
                let pos = (cycle as i32 * 100 + i32::from(*n)).to_le_bytes();
                ep.send(&CanFrame::new(0x180 + n, &pos).unwrap());
            }
        }
        while let Some(x) = master.try_recv_stamped() {
            seen.push(x);
        }
        assert_eq!(master.try_recv_error(), None);
    }
    seen
}

#[test]
fn lockstep_exchange_is_deterministic() {
    let a = lockstep_run(50);
    assert_eq!(a.len(), 50 * 6);
    // Drives answer in creation order, each cycle stamped with that cycle's virtual time.
    for (i, (f, ts)) in a.iter().enumerate() {
        let cycle = (i / 6) as u64;
        assert_eq!(f.id(), 0x181 + (i % 6) as u16);
        assert_eq!(*ts, cycle * 2000);
    }
    assert_eq!(a, lockstep_run(50), "same run, same frames, same order");
}

#[tokio::test]
async fn async_bus_round_trip_through_the_enum() {
    let hub = InProcessBus::new();
    let master: Bus = hub.endpoint("master").into();
    let drive: Bus = hub.endpoint("drive1").into();
    let drive_task = tokio::spawn(async move {
        loop {
            match drive.recv().await.unwrap() {
                BusEvent::Frame { frame, .. } if frame.id() == 0x080 => {
                    drive
                        .send(&CanFrame::new(0x181, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap())
                        .await
                        .unwrap();
                    break;
                }
                _ => {}
            }
        }
    });
    master
        .send(&CanFrame::new(0x080, &[]).unwrap())
        .await
        .unwrap();
    let reply = tokio::time::timeout(std::time::Duration::from_secs(5), master.recv())
        .await
        .unwrap()
        .unwrap();
    match reply {
        BusEvent::Frame { frame, .. } => assert_eq!(frame.to_string(), "181#0102030405060708"),
        e => panic!("{e:?}"),
    }
    drive_task.await.unwrap();
}
