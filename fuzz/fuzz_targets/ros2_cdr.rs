//! The CDR decoders of the ROS 2 messages (TwistStamped, JointJog, Trigger and the rest): none
//! may panic, a count may not make them allocate beyond the input, and a message that decodes
//! re-encodes to its own bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;

include!("bodies/ros2_cdr.rs");

fuzz_target!(|data: &[u8]| {
    ros2_cdr(data);
});
