//! What `--zenoh` and its options ask for, checked, and the Zenoh configuration they make:
//! pure (JSON values in and out), so every rule is tested without opening a session.
//!
//! The configuration starts from the `--zenoh-config` file (Zenoh's own JSON5) or nothing,
//! then: `mode` is `peer` unless the file says otherwise; multicast scouting is *off* unless
//! the file sets `scouting.multicast.enabled` itself (a bridge does not announce itself on
//! every interface of its host by default); `--zenoh-listen` and `--zenoh-connect` replace the
//! file's `listen.endpoints` and `connect.endpoints`.

use serde_json::{json, Map, Value};

/// The name a bridge has on the network when `--arm` is not given.
pub const DEFAULT_ARM: &str = "urcan";

/// `/joint_states`' default rate, Hz.
pub const DEFAULT_JOINT_STATES_HZ: f64 = 100.0;

/// The fastest `/joint_states` rate accepted, Hz (a sample per millisecond: faster than any
/// cycle urcan runs, so more would only repeat snapshots).
pub const MAX_JOINT_STATES_HZ: f64 = 1000.0;

/// The largest ROS domain id (the DDS port arithmetic ROS 2 keeps across middlewares).
pub const MAX_ROS_DOMAIN: u32 = 232;

/// The link protocols this build of urcan can open (the `zenoh` crate's features).
pub const PROTOCOLS: &[&str] = &["tcp"];

/// A bridge's Zenoh transport, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct NetOptions {
    /// The bridge's name on the network: the ROS 2 node, `/<arm>/…` topics, `urcan/<arm>/…`.
    pub arm: String,
    /// ROS domain id.
    pub domain: u32,
    /// The `--zenoh-config` file's content (a JSON object), if one was given.
    pub file: Option<Value>,
    /// `--zenoh-listen` endpoints (replace the file's).
    pub listen: Vec<String>,
    /// `--zenoh-connect` endpoints (replace the file's).
    pub connect: Vec<String>,
    /// `/joint_states` and `/<arm>/tcp_pose` rate, Hz.
    pub joint_states_hz: f64,
}

impl NetOptions {
    /// Checks every field, each error naming the option and the value.
    pub fn new(
        arm: &str,
        domain: u32,
        file: Option<Value>,
        listen: Vec<String>,
        connect: Vec<String>,
        joint_states_hz: f64,
    ) -> Result<Self, String> {
        check_arm(arm)?;
        if domain > MAX_ROS_DOMAIN {
            return Err(format!(
                "--ros-domain {domain}: a ROS domain id is 0..={MAX_ROS_DOMAIN}"
            ));
        }
        if !(joint_states_hz > 0.0 && joint_states_hz <= MAX_JOINT_STATES_HZ) {
            return Err(format!(
                "--joint-states-rate {joint_states_hz}: the rate is in (0, {MAX_JOINT_STATES_HZ}] Hz"
            ));
        }
        for e in &listen {
            check_endpoint(e).map_err(|m| format!("--zenoh-listen {e}: {m}"))?;
        }
        for e in &connect {
            check_endpoint(e).map_err(|m| format!("--zenoh-connect {e}: {m}"))?;
        }
        if let Some(f) = &file {
            if !f.is_object() {
                return Err("--zenoh-config: the file must hold one JSON5 object".into());
            }
        }
        Ok(Self {
            arm: arm.to_string(),
            domain,
            file,
            listen,
            connect,
            joint_states_hz,
        })
    }

    /// The Zenoh configuration for the bridge's session (see the module's rules).
    pub fn session_config(&self) -> Value {
        self.config("peer")
    }

    /// The configuration of a client program (`urcan status --zenoh`): the same rules, but
    /// `client` mode unless the file says otherwise, so it listens on nothing and talks
    /// through the endpoints it connects to.
    pub fn client_config(&self) -> Value {
        self.config("client")
    }

    fn config(&self, mode: &str) -> Value {
        let mut c = self.file.clone().unwrap_or_else(|| json!({}));
        let root = c.as_object_mut().expect("checked in new");
        root.entry("mode").or_insert_with(|| json!(mode));
        let multicast = object_at(root, &["scouting", "multicast"]);
        multicast.entry("enabled").or_insert(json!(false));
        if !self.listen.is_empty() {
            object_at(root, &["listen"]).insert("endpoints".into(), json!(self.listen));
        }
        if !self.connect.is_empty() {
            object_at(root, &["connect"]).insert("endpoints".into(), json!(self.connect));
        }
        c
    }

    /// Whether the configuration authenticates peers: user/password
    /// (`transport.auth.usrpwd` with a `user` or a `dictionary_file`) or TLS client
    /// certificates (`transport.link.tls.enable_mtls`). Without it the network is told
    /// telemetry only.
    pub fn authenticates(&self) -> bool {
        let c = self.session_config();
        let at = |path: &[&str]| path.iter().try_fold(&c, |v, k| v.get(*k));
        let set = |v: Option<&Value>| v.is_some_and(|v| !v.is_null());
        set(at(&["transport", "auth", "usrpwd", "user"]))
            || set(at(&["transport", "auth", "usrpwd", "dictionary_file"]))
            || at(&["transport", "link", "tls", "enable_mtls"]) == Some(&json!(true))
    }
}

/// The object at `path` under `root`, created (or replacing a non-object) as needed.
fn object_at<'a>(root: &'a mut Map<String, Value>, path: &[&str]) -> &'a mut Map<String, Value> {
    let mut m = root;
    for k in path {
        let v = m.entry(k.to_string()).or_insert_with(|| json!({}));
        if !v.is_object() {
            *v = json!({});
        }
        m = v.as_object_mut().expect("made an object");
    }
    m
}

/// A bridge name: a ROS 2 node name (`[A-Za-z_][A-Za-z0-9_]*`), which also makes it one
/// chunk of every key expression and topic it appears in.
pub fn check_arm(arm: &str) -> Result<(), String> {
    let mut chars = arm.chars();
    let ok = match chars.next() {
        Some(c) if c.is_ascii_alphabetic() || c == '_' => {
            chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
        }
        _ => false,
    };
    if ok {
        Ok(())
    } else {
        Err(format!(
            "--arm {arm:?}: a name is a letter or _ then letters, digits or _ (a ROS 2 node name)"
        ))
    }
}

/// An endpoint `<protocol>/<host>:<port>` of a protocol this build has.
pub fn check_endpoint(e: &str) -> Result<(), String> {
    let Some((proto, addr)) = e.split_once('/') else {
        return Err("an endpoint is <protocol>/<address>, e.g. tcp/127.0.0.1:7447".into());
    };
    if !PROTOCOLS.contains(&proto) {
        return Err(format!(
            "protocol {proto:?}: this build has {}",
            PROTOCOLS.join(", ")
        ));
    }
    let addr = addr.split('#').next().unwrap_or(addr);
    let Some((host, port)) = addr.rsplit_once(':') else {
        return Err("the address needs a port, e.g. 127.0.0.1:7447".into());
    };
    if host.is_empty() {
        return Err("the address has no host".into());
    }
    port.parse::<u16>()
        .map_err(|_| format!("port {port:?} is not 0..=65535"))?;
    Ok(())
}

/// Parses a `--zenoh-config` file's text (JSON5, as Zenoh reads it).
#[cfg(feature = "zenoh")]
pub fn parse_config(text: &str) -> Result<Value, String> {
    json5::from_str::<Value>(text).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(file: Option<Value>, listen: &[&str], connect: &[&str]) -> NetOptions {
        NetOptions::new(
            "urcan",
            0,
            file,
            listen.iter().map(|s| s.to_string()).collect(),
            connect.iter().map(|s| s.to_string()).collect(),
            100.0,
        )
        .unwrap()
    }

    #[test]
    fn peer_mode_and_no_multicast_by_default() {
        let c = opts(None, &[], &[]).session_config();
        assert_eq!(
            c,
            json!({"mode": "peer", "scouting": {"multicast": {"enabled": false}}})
        );
    }

    #[test]
    fn a_client_program_is_in_client_mode() {
        let c = opts(None, &[], &["tcp/127.0.0.1:7447"]).client_config();
        assert_eq!(c["mode"], "client");
        assert_eq!(c["scouting"]["multicast"]["enabled"], false);
        assert_eq!(c["connect"]["endpoints"], json!(["tcp/127.0.0.1:7447"]));
        let c = opts(Some(json!({"mode": "peer"})), &[], &[]).client_config();
        assert_eq!(c["mode"], "peer");
    }

    #[test]
    fn the_file_decides_mode_and_multicast_when_it_says() {
        let file = json!({"mode": "client", "scouting": {"multicast": {"enabled": true}},
                          "listen": {"endpoints": ["tcp/0.0.0.0:1"]}});
        let c = opts(Some(file), &["tcp/127.0.0.1:7447"], &["tcp/127.0.0.1:7448"]).session_config();
        assert_eq!(c["mode"], "client");
        assert_eq!(c["scouting"]["multicast"]["enabled"], true);
        assert_eq!(c["listen"]["endpoints"], json!(["tcp/127.0.0.1:7447"]));
        assert_eq!(c["connect"]["endpoints"], json!(["tcp/127.0.0.1:7448"]));
        // Other multicast keys of the file stay, the default is added beside them.
        let c = opts(
            Some(json!({"scouting": {"multicast": {"interface": "lo"}}})),
            &[],
            &[],
        )
        .session_config();
        assert_eq!(
            c["scouting"]["multicast"],
            json!({"interface": "lo", "enabled": false})
        );
    }

    #[test]
    fn authentication_is_seen_in_the_config() {
        assert!(!opts(None, &[], &[]).authenticates());
        let usr = json!({"transport": {"auth": {"usrpwd": {"user": "op", "password": "x"}}}});
        assert!(opts(Some(usr), &[], &[]).authenticates());
        let dict = json!({"transport": {"auth": {"usrpwd": {"dictionary_file": "users.txt"}}}});
        assert!(opts(Some(dict), &[], &[]).authenticates());
        let mtls = json!({"transport": {"link": {"tls": {"enable_mtls": true}}}});
        assert!(opts(Some(mtls), &[], &[]).authenticates());
        let off = json!({"transport": {"link": {"tls": {"enable_mtls": false}}}});
        assert!(!opts(Some(off), &[], &[]).authenticates());
    }

    #[test]
    fn bad_values_are_named() {
        let e = |arm: &str, dom: u32, l: &str, hz: f64| {
            NetOptions::new(arm, dom, None, vec![l.to_string()], vec![], hz).unwrap_err()
        };
        let ok = "tcp/127.0.0.1:7447";
        assert!(e("9arm", 0, ok, 100.0).contains("--arm \"9arm\""));
        assert!(e("arm-1", 0, ok, 100.0).contains("ROS 2 node name"));
        assert!(e("", 0, ok, 100.0).contains("--arm"));
        assert!(e("a", 233, ok, 100.0).contains("--ros-domain 233"));
        assert!(e("a", 0, ok, 0.0).contains("--joint-states-rate 0"));
        assert!(e("a", 0, ok, 5000.0).contains("(0, 1000]"));
        assert!(e("a", 0, "127.0.0.1:7447", 1.0).contains("--zenoh-listen 127.0.0.1:7447"));
        assert!(e("a", 0, "udp/127.0.0.1:7447", 1.0).contains("this build has tcp"));
        assert!(e("a", 0, "tcp/127.0.0.1", 1.0).contains("needs a port"));
        assert!(e("a", 0, "tcp/127.0.0.1:99999", 1.0).contains("port \"99999\""));
        assert!(
            NetOptions::new("a", 0, Some(json!([1])), vec![], vec![], 1.0)
                .unwrap_err()
                .contains("one JSON5 object")
        );
        check_endpoint("tcp/[::1]:7447").unwrap();
        check_endpoint("tcp/localhost:0").unwrap();
    }

    #[cfg(feature = "zenoh")]
    #[test]
    fn json5_files_parse() {
        let v = parse_config(
            "{ mode: 'peer', // a comment\n listen: { endpoints: ['tcp/127.0.0.1:0'] }, }",
        )
        .unwrap();
        assert_eq!(v["listen"]["endpoints"][0], "tcp/127.0.0.1:0");
        assert!(parse_config("{ mode: ").is_err());
    }
}
