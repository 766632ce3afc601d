// The body of the `ros2_cdr` fuzz target, shared with tests/fuzz_seeds.rs (which runs it over
// fuzz/seeds/ros2_cdr on the stable toolchain).

use urcan::ros2::msg::{
    CanFrameMsg, DiagnosticArray, JointJog, JointState, PoseStamped, TriggerRequest,
    TriggerResponse, TwistStamped,
};
use urcan::ros2::Message;

/// A message that decodes re-encodes to no more bytes than it came from (padding may differ:
/// CDR does not say what padding bytes hold), and its encoding decodes and re-encodes to
/// itself.
fn same<M: Message>(data: &[u8]) -> bool {
    match M::decode(data) {
        Ok(m) => {
            let e = m.encode();
            assert!(e.len() <= data.len(), "{} grew", M::TYPE_NAME);
            let again = M::decode(&e).unwrap_or_else(|err| panic!("{}: {err}", M::TYPE_NAME));
            assert_eq!(again.encode(), e, "{} re-encodes differently", M::TYPE_NAME);
            true
        }
        Err(e) => {
            // An error names the byte it stopped at, inside the payload.
            assert!(e.at <= data.len(), "{e}");
            false
        }
    }
}

/// Every decoder of the ROS 2 messages urcan receives (and of those it sends, which a peer
/// could echo back): none may panic or allocate beyond what the input can hold.
pub fn ros2_cdr(data: &[u8]) -> usize {
    [
        same::<TwistStamped>(data),
        same::<JointJog>(data),
        same::<TriggerRequest>(data),
        same::<TriggerResponse>(data),
        same::<JointState>(data),
        same::<PoseStamped>(data),
        same::<DiagnosticArray>(data),
        same::<CanFrameMsg>(data),
    ]
    .iter()
    .filter(|ok| **ok)
    .count()
}
