//! rmw_zenoh's (Jazzy) names for a node and its topics, as a non-ROS peer must write them
//! (ros2/rmw_zenoh `liveliness_utils.cpp`; research notes §3.1–3.2):
//!
//! - data key `<domain>/<topic without outer '/'>/<pkg>::msg::dds_::<Type>_/RIHS01_<hash>`;
//! - liveliness tokens `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/
//!   <namespace>/<node>[/<topic>/<type>/<hash>/<qos>]`, names with `/` mangled to `%`; the
//!   graph (`ros2 node list`, `ros2 topic list`, `echo`'s type lookup, `pub`'s wait for a
//!   matched subscription) is built from these;
//! - an entity's GID: XXH3-128 of its token, low 64 bits then high 64, little-endian.

use xxhash_rust::xxh3::xxh3_128;

/// The node all our topics belong to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Node {
    /// ROS domain id.
    pub domain_id: u32,
    /// The Zenoh session id.
    pub zid: String,
    /// Absolute namespace, e.g. `/rover1`.
    pub namespace: String,
    /// Node name.
    pub name: String,
}

/// What a topic entity does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Publisher (`MP`).
    Publisher,
    /// Subscription (`MS`).
    Subscription,
}

/// One publisher or subscription of the node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    /// Entity id, unique in the node (the node itself is 0).
    pub id: u32,
    /// Publisher or subscription.
    pub role: Role,
    /// Absolute topic name, e.g. `/rover1/odom`.
    pub topic: String,
    /// DDS type name, `pkg::msg::dds_::Type_`.
    pub dds_type: String,
    /// `RIHS01_<hash>`.
    pub hash: String,
    /// History depth (KEEP_LAST; reliable, volatile, no deadline or lifespan).
    pub depth: u32,
}

/// `/` → `%`, and an empty name as `%`.
fn mangle(name: &str) -> String {
    if name.is_empty() { "%".into() } else { name.replace('/', "%") }
}

/// rmw_zenoh's QoS chunk: reliability, durability, history + depth, deadline, lifespan,
/// liveliness, each field empty where it is rmw_zenoh's default (reliable, volatile, keep
/// last, no deadline or lifespan, automatic liveliness).
fn qos(depth: u32) -> String {
    format!("::,{depth}:,:,:,,")
}

impl Node {
    /// The node's own token.
    pub fn token(&self) -> String {
        format!("{}/NN/%/{}/{}", self.prefix(0), mangle(&self.namespace), mangle(&self.name))
    }

    /// `@ros2_lv/<domain>/<zid>/<node id>/<id>` (the node id is 0: one node per session).
    fn prefix(&self, id: u32) -> String {
        format!("@ros2_lv/{}/{}/0/{id}", self.domain_id, self.zid)
    }

    /// The data key of `endpoint`.
    pub fn data_key(&self, e: &Endpoint) -> String {
        format!("{}/{}/{}/{}", self.domain_id, e.topic.trim_matches('/'), e.dds_type, e.hash)
    }

    /// The token of `endpoint`.
    pub fn endpoint_token(&self, e: &Endpoint) -> String {
        let role = match e.role {
            Role::Publisher => "MP",
            Role::Subscription => "MS",
        };
        format!(
            "{}/{role}/%/{}/{}/{}/{}/{}/{}",
            self.prefix(e.id),
            mangle(&self.namespace),
            mangle(&self.name),
            mangle(&e.topic),
            e.dds_type,
            e.hash,
            qos(e.depth)
        )
    }
}

/// The GID rmw_zenoh gives the entity holding `token`.
pub fn gid(token: &str) -> [u8; 16] {
    xxh3_128(token.as_bytes()).to_le_bytes()
}

/// `topic` resolved in `namespace` as ROS resolves a relative name.
pub fn resolve(namespace: &str, topic: &str) -> String {
    if topic.starts_with('/') {
        topic.to_string()
    } else {
        format!("{}/{topic}", namespace.trim_end_matches('/'))
    }
}

/// Whether `name` is a valid ROS name: tokens of letters, digits and `_`, none starting
/// with a digit, separated by single `/`; `absolute` asks for a leading `/` (and accepts
/// `/` alone, the root namespace).
pub fn is_valid_name(name: &str, absolute: bool) -> bool {
    let body = match name.strip_prefix('/') {
        Some("") => return absolute,
        Some(rest) => rest,
        None if absolute => return false,
        None => name,
    };
    body.split('/').all(|t| {
        !t.is_empty()
            && !t.starts_with(|c: char| c.is_ascii_digit())
            && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node() -> Node {
        Node {
            domain_id: 0,
            zid: "943f9ebc7ed2".into(),
            namespace: "/rover1".into(),
            name: "ugv_gateway".into(),
        }
    }

    fn cmd_vel() -> Endpoint {
        Endpoint {
            id: 4,
            role: Role::Subscription,
            topic: "/rover1/cmd_vel".into(),
            dds_type: "geometry_msgs::msg::dds_::Twist_".into(),
            hash: "RIHS01_9c45".into(),
            depth: 10,
        }
    }

    #[test]
    fn keys_and_tokens_have_rmw_zenohs_layout() {
        let (n, e) = (node(), cmd_vel());
        assert_eq!(n.data_key(&e), "0/rover1/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45");
        assert_eq!(n.token(), "@ros2_lv/0/943f9ebc7ed2/0/0/NN/%/%rover1/ugv_gateway");
        assert_eq!(
            n.endpoint_token(&e),
            "@ros2_lv/0/943f9ebc7ed2/0/4/MS/%/%rover1/ugv_gateway/%rover1%cmd_vel/\
             geometry_msgs::msg::dds_::Twist_/RIHS01_9c45/::,10:,:,:,,"
        );
        let root = Node { namespace: "/".into(), ..n };
        assert!(root.token().ends_with("/NN/%/%/ugv_gateway"), "{}", root.token());
    }

    #[test]
    fn the_gid_is_xxh3_128_of_the_token_low_half_first() {
        // XXH3-128 of the empty input is 99aa06d3014798d86001c324468d497f (canonical,
        // high half first); the GID stores the low half first, little-endian.
        let g = gid("");
        assert_eq!(g[..8], 0x6001_c324_468d_497f_u64.to_le_bytes());
        assert_eq!(g[8..], 0x99aa_06d3_0147_98d8_u64.to_le_bytes());
        assert_ne!(gid("a"), gid("b"));
    }

    #[test]
    fn names_resolve_and_bad_ones_are_refused() {
        assert_eq!(resolve("/rover1", "odom"), "/rover1/odom");
        assert_eq!(resolve("/", "odom"), "/odom");
        assert_eq!(resolve("/rover1", "/map"), "/map");
        assert!(is_valid_name("/rover1", true) && is_valid_name("/", true));
        assert!(is_valid_name("cmd_vel", false) && is_valid_name("/a/b_2", false));
        for bad in ["rover1", "/a//b", "/a/", "odom-2", "/2odom", ""] {
            assert!(!is_valid_name(bad, true), "{bad:?}");
        }
        for bad in ["odom-2", "2odom", "", "/", "a//b"] {
            assert!(!is_valid_name(bad, false), "{bad:?}");
        }
    }
}
