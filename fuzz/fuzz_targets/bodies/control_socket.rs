// The body of the `control_socket` fuzz target, shared with tests/fuzz_seeds.rs (which runs it
// over fuzz/seeds/control_socket on the stable toolchain).

use urcan::api::protocol::{parse, Reply, Request};

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// One request line as the server reads it (bytes that are not UTF-8 are refused before the
/// parser, as the server does): no panic; a refusal has a message and becomes a reply of one
/// line; an accepted request carries only finite numbers, in range where the range is the
/// protocol's.
pub fn control_socket(data: &[u8]) {
    let Ok(line) = std::str::from_utf8(data) else {
        return;
    };
    match parse(line) {
        Err(e) => {
            assert!(!e.message.is_empty());
            let reply = Reply::bad_request(e).to_line();
            assert_eq!(reply.matches('\n').count(), 1, "{reply}");
            assert!(serde_json::from_str::<serde_json::Value>(&reply).is_ok());
        }
        Ok(env) => match env.request {
            Request::Subscribe { rate_hz } => {
                assert!(rate_hz.is_finite() && (0.0..=1000.0).contains(&rate_hz))
            }
            Request::Jog {
                linear, angular, ..
            } => assert!(all_finite(&linear) && all_finite(&angular)),
            Request::JogJoint { joint, speed } => {
                assert!((1..=6).contains(&joint) && speed.is_finite())
            }
            Request::MoveJoints {
                target,
                duration,
                speed,
            } => {
                assert!(all_finite(&target));
                assert!(duration.is_none_or(|d| d > 0.0 && d <= 3600.0));
                assert!(speed.is_none_or(|s| s > 0.0 && s <= 1.0));
            }
            Request::MovePose {
                position,
                rotvec,
                speed,
            } => {
                assert!(all_finite(&position) && all_finite(&rotvec));
                assert!(speed.is_none_or(|s| s.is_finite() && s > 0.0));
            }
            _ => {}
        },
    }
}
