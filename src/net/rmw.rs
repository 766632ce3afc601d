//! rmw_zenoh's mapping of the ROS 2 graph onto Zenoh, pure: what a ROS 2 node running
//! `rmw_zenoh_cpp` expects to find on the network, as strings and bytes, so that urcan's
//! topics are ROS 2 topics without ROS installed.
//!
//! - data key expressions `<domain>/<topic without its outer slashes>/<DDS type name>/<RIHS01
//!   hash>` ([`topic_keyexpr`]);
//! - liveliness tokens, one per node and per publisher, subscription or service
//!   ([`node_token`], [`entity_token`]), whose appearance and disappearance *are* the ROS 2
//!   graph (`ros2 node list`, `ros2 topic list -t` read them);
//! - the QoS as rmw_zenoh writes it into a token ([`Qos::keyexpr`]): each field left empty where
//!   it equals rmw_zenoh's own default;
//! - the attachment of every sample ([`Attachment`]): sequence number, source timestamp and
//!   source GID in the Zenoh serialization format.
//!
//! The payload is the CDR encoding with its 4-byte encapsulation header
//! ([`crate::ros2::Message::encode`]).

use crate::ros2::schema::{self, TypeDesc};

/// The key prefix of every liveliness token of the ROS 2 graph.
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// What rmw_zenoh writes for `/` inside a name that must stay one key chunk.
const SLASH_REPLACEMENT: char = '%';

/// `pkg/msg/Name` → `pkg::msg::dds_::Name_`: the type name rmw_zenoh's type support reports
/// (the DDS-mangled one) and puts in key expressions and tokens. `None` for a name that is not
/// three non-empty parts.
pub fn dds_type_name(ros_name: &str) -> Option<String> {
    let mut parts = ros_name.split('/');
    let (pkg, kind, name) = (parts.next()?, parts.next()?, parts.next()?);
    if parts.next().is_some() || pkg.is_empty() || kind.is_empty() || name.is_empty() {
        return None;
    }
    Some(format!("{pkg}::{kind}::dds_::{name}_"))
}

/// A name with every `/` replaced by `%`, as rmw_zenoh mangles names into one key chunk.
pub fn mangle(name: &str) -> String {
    name.replace('/', &SLASH_REPLACEMENT.to_string())
}

fn strip_slashes(name: &str) -> &str {
    let name = name.strip_prefix('/').unwrap_or(name);
    name.strip_suffix('/').unwrap_or(name)
}

/// One ROS 2 topic or service as rmw_zenoh names it: the ROS name, the type and its hash.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic {
    /// Fully qualified ROS name, `/joint_states`.
    pub name: String,
    /// DDS type name, `sensor_msgs::msg::dds_::JointState_`.
    pub dds_type: String,
    /// `RIHS01_` and 64 hex digits.
    pub type_hash: String,
}

impl Topic {
    /// The topic `name` carrying the described type (a message, or a service's `srv` type).
    pub fn new(name: &str, desc: &TypeDesc) -> Self {
        Self {
            name: name.to_string(),
            dds_type: dds_type_name(desc.name)
                .unwrap_or_else(|| panic!("{} is not a pkg/kind/Name type name", desc.name)),
            type_hash: schema::type_hash(desc),
        }
    }

    /// Its data key expression on domain `domain` ([`topic_keyexpr`]).
    pub fn keyexpr(&self, domain: u32) -> String {
        topic_keyexpr(domain, &self.name, &self.dds_type, &self.type_hash)
    }
}

/// The key expression samples of a topic (or a service's queries) are put on:
/// `<domain>/<name without leading and trailing slash>/<dds type>/<type hash>`; the slashes
/// inside the name stay, so `/arm/tcp_pose` is `0/arm/tcp_pose/…`.
pub fn topic_keyexpr(domain: u32, name: &str, dds_type: &str, type_hash: &str) -> String {
    format!("{domain}/{}/{dds_type}/{type_hash}", strip_slashes(name))
}

/// rmw's reliability values (rmw/types.h).
pub mod reliability {
    /// Every sample delivered, retransmitted as needed.
    pub const RELIABLE: u8 = 1;
    /// Samples may be lost.
    pub const BEST_EFFORT: u8 = 2;
}

/// rmw's durability values.
pub mod durability {
    /// Late joiners get the last `depth` samples.
    pub const TRANSIENT_LOCAL: u8 = 1;
    /// Late joiners get only what is published after they join.
    pub const VOLATILE: u8 = 2;
}

/// rmw's history values.
pub mod history {
    /// The last `depth` samples are kept.
    pub const KEEP_LAST: u8 = 1;
    /// Every sample is kept.
    pub const KEEP_ALL: u8 = 2;
}

/// rmw's liveliness values.
pub mod liveliness {
    /// The middleware asserts liveliness for the entity.
    pub const AUTOMATIC: u8 = 1;
}

/// A duration as rmw keeps it: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RmwDuration {
    /// Seconds.
    pub sec: u64,
    /// Nanoseconds.
    pub nsec: u64,
}

/// rmw's infinite duration (`RMW_DURATION_INFINITE`: `INT64_MAX` ns as seconds and ns).
pub const INFINITE: RmwDuration = RmwDuration {
    sec: 9_223_372_036,
    nsec: 854_775_807,
};

/// A QoS profile as it goes into a liveliness token (rmw's values, after rmw_zenoh has
/// replaced "system default" by its own defaults).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// [`reliability`] value.
    pub reliability: u8,
    /// [`durability`] value.
    pub durability: u8,
    /// [`history`] value.
    pub history: u8,
    /// History depth.
    pub depth: u32,
    /// Deadline.
    pub deadline: RmwDuration,
    /// Lifespan.
    pub lifespan: RmwDuration,
    /// [`liveliness`] value.
    pub liveliness: u8,
    /// Liveliness lease duration.
    pub lease: RmwDuration,
}

impl Qos {
    /// rmw_zenoh's defaults (reliable, transient local, keep last 42, durations infinite,
    /// automatic liveliness): a token leaves a field empty where the profile has this value.
    pub const RMW_ZENOH_DEFAULT: Qos = Qos {
        reliability: reliability::RELIABLE,
        durability: durability::TRANSIENT_LOCAL,
        history: history::KEEP_LAST,
        depth: 42,
        deadline: INFINITE,
        lifespan: INFINITE,
        liveliness: liveliness::AUTOMATIC,
        lease: INFINITE,
    };

    /// rclcpp's default profile as rmw_zenoh resolves it (reliable, volatile, keep last 10,
    /// the durations "default", which rmw_zenoh turns into infinite): what a ROS 2 node's
    /// `create_publisher(topic, 10)` declares, and what urcan's publishers declare.
    pub const ROS_DEFAULT: Qos = Qos {
        durability: durability::VOLATILE,
        depth: 10,
        ..Qos::RMW_ZENOH_DEFAULT
    };

    /// `<rel>:<dur>:<hist>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<lease
    /// s>,<ns>`, each field empty where it equals [`Qos::RMW_ZENOH_DEFAULT`]'s.
    pub fn keyexpr(&self) -> String {
        let d = Qos::RMW_ZENOH_DEFAULT;
        fn field<T: PartialEq + ToString>(v: T, default: T) -> String {
            if v == default {
                String::new()
            } else {
                v.to_string()
            }
        }
        let dur = |v: RmwDuration, def: RmwDuration| {
            format!("{},{}", field(v.sec, def.sec), field(v.nsec, def.nsec))
        };
        format!(
            "{}:{}:{},{}:{}:{}:{},{}",
            field(self.reliability, d.reliability),
            field(self.durability, d.durability),
            field(self.history, d.history),
            field(self.depth, d.depth),
            dur(self.deadline, d.deadline),
            dur(self.lifespan, d.lifespan),
            field(self.liveliness, d.liveliness),
            dur(self.lease, d.lease),
        )
    }
}

/// The kind of graph entity a token announces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    /// A node (`NN`).
    Node,
    /// A publisher (`MP`).
    Publisher,
    /// A subscription (`MS`).
    Subscription,
    /// A service server (`SS`).
    Service,
    /// A service client (`SC`).
    Client,
}

impl EntityKind {
    /// The token's two letters.
    pub fn code(self) -> &'static str {
        match self {
            EntityKind::Node => "NN",
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
            EntityKind::Service => "SS",
            EntityKind::Client => "SC",
        }
    }
}

/// The node every token of one urcan bridge belongs to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Node {
    /// ROS domain id.
    pub domain: u32,
    /// The Zenoh session's id as text (its `Display`).
    pub zid: String,
    /// The node's entity id within the session.
    pub id: u64,
    /// The security enclave, `/` for none.
    pub enclave: String,
    /// The namespace, `/` for none.
    pub namespace: String,
    /// The node's name.
    pub name: String,
}

impl Node {
    /// The node `name` in the root namespace and enclave, entity id 0, of session `zid`.
    pub fn new(domain: u32, zid: &str, name: &str) -> Self {
        Self {
            domain,
            zid: zid.to_string(),
            id: 0,
            enclave: "/".into(),
            namespace: "/".into(),
            name: name.to_string(),
        }
    }

    fn prefix(&self, id: u64, kind: EntityKind) -> String {
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{id}/{}/{}/{}/{}",
            self.domain,
            self.zid,
            self.id,
            kind.code(),
            mangle(&self.enclave),
            mangle(&self.namespace),
            mangle(&self.name)
        )
    }
}

/// The node's own token: `@ros2_lv/<domain>/<zid>/<node id>/<node id>/NN/<enclave>/<namespace>/<name>`
/// (names mangled).
pub fn node_token(node: &Node) -> String {
    node.prefix(node.id, EntityKind::Node)
}

/// A publisher's, subscription's or service's token: the node's part with entity `id` and
/// `kind`, then `/<mangled topic>/<dds type>/<type hash>/<qos>`.
pub fn entity_token(node: &Node, id: u64, kind: EntityKind, topic: &Topic, qos: &Qos) -> String {
    format!(
        "{}/{}/{}/{}/{}",
        node.prefix(id, kind),
        mangle(&topic.name),
        mangle(&topic.dds_type),
        mangle(&topic.type_hash),
        qos.keyexpr()
    )
}

/// The 16-byte GID of the entity announced by `token`. rmw_zenoh derives it from the token
/// too (an XXH3-128 of it); urcan takes the first 16 bytes of the token's SHA-256, which is as
/// stable and as unique, but not the same number: ROS 2 uses a publisher's GID as an opaque
/// identifier only (`message_info.publisher_gid`, matching a reply to its request).
pub fn gid(token: &str) -> [u8; 16] {
    let d = crate::ros2::sha256(token.as_bytes());
    let mut g = [0u8; 16];
    g.copy_from_slice(&d[..16]);
    g
}

/// The attachment rmw_zenoh puts on every sample, query and reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// Per publisher (or client), from 1.
    pub sequence_number: i64,
    /// When it was published, ns since the Unix epoch.
    pub source_timestamp: i64,
    /// The publisher's GID.
    pub source_gid: [u8; 16],
}

/// Why bytes are not an [`Attachment`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("attachment: {0}")]
pub struct AttachmentError(String);

impl Attachment {
    /// Its length on the wire.
    pub const LEN: usize = 8 + 8 + 1 + 16;

    /// Zenoh's serialization of `(i64, i64, [u8; 16])`: the two numbers little-endian, then the
    /// GID as a sequence (its length as a LEB128 varint, 16, then the bytes).
    pub fn encode(&self) -> [u8; Self::LEN] {
        let mut b = [0u8; Self::LEN];
        b[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        b[8..16].copy_from_slice(&self.source_timestamp.to_le_bytes());
        b[16] = 16;
        b[17..].copy_from_slice(&self.source_gid);
        b
    }

    /// Reads an attachment, refusing any other length or a GID that is not 16 bytes.
    pub fn decode(b: &[u8]) -> Result<Self, AttachmentError> {
        if b.len() != Self::LEN {
            return Err(AttachmentError(format!(
                "{} bytes, expected {}",
                b.len(),
                Self::LEN
            )));
        }
        if b[16] != 16 {
            return Err(AttachmentError(format!(
                "the GID has {} bytes, expected 16",
                b[16]
            )));
        }
        let i64_at = |o: usize| i64::from_le_bytes(b[o..o + 8].try_into().expect("8 bytes"));
        let mut gid = [0u8; 16];
        gid.copy_from_slice(&b[17..]);
        Ok(Self {
            sequence_number: i64_at(0),
            source_timestamp: i64_at(8),
            source_gid: gid,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dds_type_names() {
        assert_eq!(
            dds_type_name("sensor_msgs/msg/JointState").as_deref(),
            Some("sensor_msgs::msg::dds_::JointState_")
        );
        assert_eq!(
            dds_type_name("std_srvs/srv/Trigger").as_deref(),
            Some("std_srvs::srv::dds_::Trigger_")
        );
        assert_eq!(dds_type_name("JointState"), None);
        assert_eq!(dds_type_name("a//b"), None);
        assert_eq!(dds_type_name("a/b/c/d"), None);
    }

    #[test]
    fn key_expressions_keep_inner_slashes() {
        let h = "RIHS01_00";
        assert_eq!(
            topic_keyexpr(0, "/joint_states", "sensor_msgs::msg::dds_::JointState_", h),
            "0/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_00"
        );
        assert_eq!(
            topic_keyexpr(7, "/arm1/tcp_pose/", "T_", h),
            "7/arm1/tcp_pose/T_/RIHS01_00"
        );
    }

    #[test]
    fn topic_uses_the_computed_type_hash() {
        let t = Topic::new("/joint_states", &schema::JOINT_STATE);
        assert_eq!(t.type_hash, schema::type_hash(&schema::JOINT_STATE));
        assert!(t
            .keyexpr(0)
            .starts_with("0/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_"));
        assert_eq!(t.keyexpr(0).len(), "0/joint_states/".len() + 35 + 1 + 71);
    }

    #[test]
    fn qos_fields_are_empty_at_rmw_zenoh_defaults() {
        assert_eq!(Qos::RMW_ZENOH_DEFAULT.keyexpr(), "::,:,:,:,,");
        assert_eq!(Qos::ROS_DEFAULT.keyexpr(), ":2:,10:,:,:,,");
        let q = Qos {
            reliability: reliability::BEST_EFFORT,
            history: history::KEEP_ALL,
            depth: 5,
            deadline: RmwDuration { sec: 1, nsec: 0 },
            lease: RmwDuration { sec: 3, nsec: 5 },
            ..Qos::ROS_DEFAULT
        };
        assert_eq!(q.keyexpr(), "2:2:2,5:1,0:,:,3,5");
    }

    #[test]
    fn tokens_byte_for_byte() {
        let node = Node::new(0, "aac3178e146ba6f1fc6e6a4085e77f21", "urcan");
        assert_eq!(
            node_token(&node),
            "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/urcan"
        );
        let topic = Topic {
            name: "/urcan/tcp_pose".into(),
            dds_type: "geometry_msgs::msg::dds_::PoseStamped_".into(),
            type_hash: "RIHS01_ab".into(),
        };
        assert_eq!(
            entity_token(&node, 2, EntityKind::Publisher, &topic, &Qos::ROS_DEFAULT),
            "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/2/MP/%/%/urcan/%urcan%tcp_pose/\
             geometry_msgs::msg::dds_::PoseStamped_/RIHS01_ab/:2:,10:,:,:,,"
        );
        let srv = Topic {
            name: "/urcan/enable".into(),
            dds_type: "std_srvs::srv::dds_::Trigger_".into(),
            type_hash: "RIHS01_cd".into(),
        };
        let mut ns = Node::new(3, "1f", "arm_b");
        ns.namespace = "/cell/two".into();
        assert_eq!(
            entity_token(&ns, 9, EntityKind::Service, &srv, &Qos::RMW_ZENOH_DEFAULT),
            "@ros2_lv/3/1f/0/9/SS/%/%cell%two/arm_b/%urcan%enable/std_srvs::srv::dds_::Trigger_/\
             RIHS01_cd/::,:,:,:,,"
        );
    }

    #[test]
    fn attachment_layout_byte_for_byte() {
        let a = Attachment {
            sequence_number: 0x0102,
            source_timestamp: 1_766_534_400_000_000_001,
            source_gid: std::array::from_fn(|i| 0xa0 + i as u8),
        };
        let b = a.encode();
        let mut want = vec![0x02, 0x01, 0, 0, 0, 0, 0, 0];
        want.extend_from_slice(&1_766_534_400_000_000_001i64.to_le_bytes());
        want.push(16);
        want.extend((0..16).map(|i| 0xa0 + i as u8));
        assert_eq!(b.to_vec(), want);
        assert_eq!(Attachment::decode(&b), Ok(a));
        assert!(Attachment::decode(&b[..32])
            .unwrap_err()
            .to_string()
            .contains("32 bytes, expected 33"));
        let mut bad = b;
        bad[16] = 24;
        assert!(Attachment::decode(&bad)
            .unwrap_err()
            .to_string()
            .contains("GID has 24 bytes"));
    }

    #[test]
    fn gid_is_stable_and_differs_per_token() {
        assert_eq!(gid("a"), gid("a"));
        assert_ne!(gid("a"), gid("b"));
    }
}
