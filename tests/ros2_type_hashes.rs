//! The REP-2011 type hashes urcan computes from its type descriptions (`ros2::schema`) against
//! the values real ROS 2 interfaces have. A field written wrongly in a description, a wrong
//! FieldType id or a JSON form off by a space changes the hash, and an rmw_zenoh subscriber
//! would not match urcan's publisher.
//!
//! Reference values, each found in public code that pins it (the `search` of public
//! repositories for the type's RIHS01 string), ROS 2 Humble and later (these types have not
//! changed since):
//! - roslibrust's generated ROS 2 test messages (github.com/RosLibRust/roslibrust,
//!   roslibrust_test/src/ros2.rs, each type's `ROS2_HASH`; read at commit fd0c55f of the fork
//!   ShahhhVihaan/roslibrust): Time, Header, JointState, PoseStamped, TwistStamped, KeyValue,
//!   Trigger. JointState, PoseStamped, TwistStamped and Trigger also appear with these hashes
//!   in rmw_zenoh key expressions and liveliness tokens captured from live ROS 2 graphs
//!   (`0/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13ee3a3…`, a `ros2 topic pub`
//!   node's `…/TwistStamped_/RIHS01_5f0fcd4f…`, a Trigger queryable `…/RIHS01_eeff2cd6…`).
//! - DiagnosticStatus and DiagnosticArray: the values pinned by other ROS 2 client libraries'
//!   tests and type tables (one of them notes it took them from `ros2 topic info -v` on a live
//!   graph). roslibrust's values for these two differ: it hashes `byte level` with type id 1
//!   (a nested type) where rosidl has FIELD_TYPE_BYTE, 16 — with 1, urcan's form gives
//!   roslibrust's value exactly, so the rest of the description agrees.
//!
//! Trigger's request and response are checked through the service's hash, which contains
//! both descriptions (and the event message with service_msgs/ServiceEventInfo).

use urcan::ros2::schema::{self, type_hash, TypeDesc};

fn check(t: &TypeDesc, want: &str) {
    assert_eq!(
        type_hash(t),
        want,
        "{}: hashed form\n{}",
        t.name,
        schema::hashable_json(t)
    );
}

#[test]
fn builtin_and_std_types() {
    check(
        &schema::TIME,
        "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
    );
    check(
        &schema::HEADER,
        "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
    );
}

#[test]
fn joint_state() {
    check(
        &schema::JOINT_STATE,
        "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    );
}

#[test]
fn pose_stamped_and_twist_stamped() {
    check(
        &schema::POSE_STAMPED,
        "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    );
    check(
        &schema::TWIST_STAMPED,
        "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    );
}

#[test]
fn diagnostics() {
    check(
        &schema::KEY_VALUE,
        "RIHS01_d68081eaa540288c5440753baecef0c4e16e81a5f78ad68902ded5100413bb42",
    );
    check(
        &schema::DIAGNOSTIC_STATUS,
        "RIHS01_b0e3e692ea2d54a8af2f4ef1930e81556a2db55216b771f8a7d2724ed47bf0e4",
    );
    check(
        &schema::DIAGNOSTIC_ARRAY,
        "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
    );
}

#[test]
fn trigger_service() {
    // The service's own hash, the one rmw_zenoh's queryable key carries.
    check(
        &schema::TRIGGER,
        "RIHS01_eeff2cd6fa5ad9d27cdf4dec64818317839b62f212a91e6b5304b634b2062c5f",
    );
}

/// control_msgs/msg/JointJog: no published hash was found to compare with; what can be checked
/// is that its description is the message's (header, joint_names, displacements, velocities,
/// duration) in the hashed form, with the Header and Time it references, sorted.
#[test]
fn joint_jog_description() {
    let j = schema::hashable_json(&schema::JOINT_JOG);
    assert!(j.starts_with(
        "{\"type_description\": {\"type_name\": \"control_msgs/msg/JointJog\", \"fields\": [\
         {\"name\": \"header\", \"type\": {\"type_id\": 1, \"capacity\": 0, \"string_capacity\": 0, \
         \"nested_type_name\": \"std_msgs/msg/Header\"}}, {\"name\": \"joint_names\", \"type\": \
         {\"type_id\": 161, "
    ), "{j}");
    assert!(
        j.ends_with(
            "\"referenced_type_descriptions\": [{\"type_name\": \"builtin_interfaces/msg/Time\", \
         \"fields\": [{\"name\": \"sec\", \"type\": {\"type_id\": 6, \"capacity\": 0, \
         \"string_capacity\": 0, \"nested_type_name\": \"\"}}, {\"name\": \"nanosec\", \"type\": \
         {\"type_id\": 7, \"capacity\": 0, \"string_capacity\": 0, \"nested_type_name\": \"\"}}]}, \
         {\"type_name\": \"std_msgs/msg/Header\", \"fields\": [{\"name\": \"stamp\", \"type\": \
         {\"type_id\": 1, \"capacity\": 0, \"string_capacity\": 0, \"nested_type_name\": \
         \"builtin_interfaces/msg/Time\"}}, {\"name\": \"frame_id\", \"type\": {\"type_id\": 17, \
         \"capacity\": 0, \"string_capacity\": 0, \"nested_type_name\": \"\"}}]}]}"
        ),
        "{j}"
    );
    assert!(type_hash(&schema::JOINT_JOG).starts_with("RIHS01_"));
}
