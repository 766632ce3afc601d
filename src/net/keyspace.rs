//! urcan's own keyspace on Zenoh, `urcan/<arm>/…`, pure: where a bridge publishes what its
//! control socket would tell a client, so a program that is not ROS reads the same JSON over
//! the network (`urcan status --zenoh ARM`).

/// The first chunk of every native key.
pub const PREFIX: &str = "urcan";

/// How often `urcan/<arm>/status` is put, at most, Hz: the pendant's and `urcan status`'
/// needs, not the cycle's rate (`/joint_states` carries that).
pub const STATUS_HZ: f64 = 10.0;

/// `urcan/<arm>/status`: the telemetry JSON of the socket's `status` reply
/// ([`crate::api::protocol::status_json`]), one sample per put.
pub fn status_key(arm: &str) -> String {
    format!("{PREFIX}/{arm}/status")
}

#[cfg(test)]
mod tests {
    #[test]
    fn keys() {
        assert_eq!(super::status_key("cell_a"), "urcan/cell_a/status");
    }
}
