//! DDS Security, configured as ROS 2 does (rcl `security.c`, rmw_dds_common file names).
//!
//! - `ROS_SECURITY_ENABLE`: security is on only when it is exactly `true`.
//! - `ROS_SECURITY_STRATEGY`: `Enforce` (exactly) refuses to start without valid credentials;
//!   anything else is Permissive: without them the node runs unsecured and warns.
//! - `ROS_SECURITY_KEYSTORE`: the keystore (SROS2 layout, `launch_scripts/keystore.sh`).
//! - The enclave: `ROS_SECURITY_ENCLAVE_OVERRIDE` if set, else `--ros-args --enclave PATH`,
//!   else `/`; its directory is `$KEYSTORE/enclaves/<enclave>` (`/` is `enclaves/` itself).
//!
//! The enclave directory holds [`ENCLAVE_FILES`]; RustDDS's builtin plugins (PKI-DH,
//! access control, AES-GCM) load them when the participant is built.

use std::fmt;
use std::path::{Path, PathBuf};

/// The files of an enclave (rmw_dds_common `security.cpp`), in the order they are checked.
pub const ENCLAVE_FILES: [&str; 6] = [
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
];

/// Enforce or Permissive (`ROS_SECURITY_STRATEGY`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Strategy {
    Enforce,
    Permissive,
}

/// What the environment asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Security {
    /// `ROS_SECURITY_ENABLE` is not `true`.
    Off,
    /// Security on, with the enclave directory to load.
    On { strategy: Strategy, enclave: PathBuf },
    /// Security on, Permissive, and no usable enclave: run unsecured (the reason is warned).
    Unsecured { reason: String },
}

/// Enforce, and no usable enclave: the node must not start.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("security (ROS_SECURITY_STRATEGY=Enforce): {0}")]
pub struct SecurityError(pub String);

/// The security variables as read from the environment (`None`: unset).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SecurityEnv {
    pub enable: Option<String>,
    pub strategy: Option<String>,
    pub keystore: Option<String>,
    pub enclave_override: Option<String>,
}

impl SecurityEnv {
    pub fn from_env() -> SecurityEnv {
        let var = |n: &str| std::env::var(n).ok();
        SecurityEnv {
            enable: var("ROS_SECURITY_ENABLE"),
            strategy: var("ROS_SECURITY_STRATEGY"),
            keystore: var("ROS_SECURITY_KEYSTORE"),
            enclave_override: var("ROS_SECURITY_ENCLAVE_OVERRIDE"),
        }
    }
}

fn non_empty(v: &Option<String>) -> Option<&str> {
    v.as_deref().filter(|s| !s.is_empty())
}

/// The enclave directory for `enclave` in `keystore` (rcl `exact_match_lookup`).
pub fn enclave_dir(keystore: &Path, enclave: &str) -> PathBuf {
    let enclaves = keystore.join("enclaves");
    match enclave.trim_start_matches('/') {
        "" => enclaves,
        rel => enclaves.join(rel),
    }
}

/// The first missing or unreadable file of an enclave directory, named with its reason.
pub fn check_enclave(dir: &Path) -> Result<(), String> {
    if !dir.is_dir() {
        return Err(format!("enclave directory {} does not exist", dir.display()));
    }
    for f in ENCLAVE_FILES {
        let p = dir.join(f);
        std::fs::File::open(&p).map_err(|e| format!("enclave file {} cannot be read: {e}", p.display()))?;
    }
    Ok(())
}

/// Resolves the security settings as rcl does; `enclave` is `--ros-args --enclave`.
pub fn resolve(env: &SecurityEnv, enclave: Option<&str>) -> Result<Security, SecurityError> {
    if env.enable.as_deref() != Some("true") {
        return Ok(Security::Off);
    }
    let strategy = if env.strategy.as_deref() == Some("Enforce") {
        Strategy::Enforce
    } else {
        Strategy::Permissive
    };
    let found = match non_empty(&env.keystore) {
        None => Err("ROS_SECURITY_ENABLE=true but ROS_SECURITY_KEYSTORE is not set".to_string()),
        Some(ks) => {
            let name = non_empty(&env.enclave_override).or(enclave).unwrap_or("/");
            let dir = enclave_dir(Path::new(ks), name);
            check_enclave(&dir).map(|()| dir)
        }
    };
    match (found, strategy) {
        (Ok(enclave), strategy) => Ok(Security::On { strategy, enclave }),
        (Err(e), Strategy::Enforce) => Err(SecurityError(e)),
        (Err(reason), Strategy::Permissive) => Ok(Security::Unsecured { reason }),
    }
}

impl fmt::Display for Security {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Security::Off => f.write_str("off"),
            Security::On { strategy, enclave } => write!(f, "{strategy:?}, enclave {}", enclave.display()),
            Security::Unsecured { reason } => write!(f, "Permissive, unsecured: {reason}"),
        }
    }
}

/// How the governance protects data and metadata (`keystore.sh --encrypt`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protection {
    /// Every sample and submessage carries an AES-GMAC of its writer: readable, not forgeable.
    Sign,
    /// AES-GCM: neither readable nor forgeable.
    Encrypt,
}

impl Protection {
    fn kind(self) -> &'static str {
        match self {
            Protection::Sign => "SIGN",
            Protection::Encrypt => "ENCRYPT",
        }
    }
}

/// One node's permissions: the ROS topics it may publish and subscribe to (its own plumbing,
/// [`ros_plumbing`], is added by [`permissions_xml`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Grant {
    /// Fully qualified node name, also the enclave and the certificate's `CN`.
    pub node: String,
    pub publish: Vec<String>,
    pub subscribe: Vec<String>,
}

/// The DDS topic of a ROS topic (`/a/b` is `rt/a/b`).
pub fn dds_topic(ros_topic: &str) -> String {
    format!("rt/{}", ros_topic.trim_start_matches('/'))
}

/// What every ROS node of ours needs, as DDS topic expressions (publish, subscribe):
/// `ros_discovery_info` both ways, `/rosout` and `/parameter_events` out, `/clock` in, and the
/// node's own parameter services (requests in, replies out).
pub fn ros_plumbing(node: &str) -> (Vec<String>, Vec<String>) {
    let n = node.trim_start_matches('/');
    (
        vec![
            "ros_discovery_info".into(),
            "rt/rosout".into(),
            "rt/parameter_events".into(),
            format!("rr/{n}/*Reply"),
        ],
        vec![
            "ros_discovery_info".into(),
            "rt/clock".into(),
            format!("rq/{n}/*Request"),
        ],
    )
}

fn topics_xml(out: &mut String, tag: &str, topics: &[String]) {
    out.push_str(&format!("        <{tag}>\n          <topics>\n"));
    for t in topics {
        out.push_str(&format!("            <topic>{t}</topic>\n"));
    }
    out.push_str(&format!("          </topics>\n        </{tag}>\n"));
}

/// The permissions document of `grant` on `domain` (OMG DDS Security 1.1, as SROS2 writes
/// it): allowed are its topics and its plumbing, everything else is denied. Dates are
/// `YYYY-MM-DDTHH:MM:SS` (UTC).
pub fn permissions_xml(grant: &Grant, domain: u16, not_before: &str, not_after: &str) -> String {
    let (mut publish, mut subscribe) = ros_plumbing(&grant.node);
    publish.extend(grant.publish.iter().map(|t| dds_topic(t)));
    subscribe.extend(grant.subscribe.iter().map(|t| dds_topic(t)));
    let mut x = String::from(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<dds xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" \
         xsi:noNamespaceSchemaLocation=\"http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd\">\n  <permissions>\n",
    );
    x.push_str(&format!(
        "    <grant name=\"{node}\">\n      <subject_name>CN={node}</subject_name>\n      <validity>\n        \
         <not_before>{not_before}</not_before>\n        <not_after>{not_after}</not_after>\n      </validity>\n      \
         <allow_rule>\n        <domains>\n          <id>{domain}</id>\n        </domains>\n",
        node = grant.node
    ));
    topics_xml(&mut x, "publish", &publish);
    topics_xml(&mut x, "subscribe", &subscribe);
    x.push_str("      </allow_rule>\n      <default>DENY</default>\n    </grant>\n  </permissions>\n</dds>\n");
    x
}

/// The governance document for `domain`: only authenticated participants join, discovery,
/// liveliness, every topic's data and metadata protected as `protection` says, and read and
/// write access controlled on every topic.
pub fn governance_xml(domain: u16, protection: Protection) -> String {
    let k = protection.kind();
    format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<dds xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" \
         xsi:noNamespaceSchemaLocation=\"http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd\">\n  \
         <domain_access_rules>\n    <domain_rule>\n      <domains>\n        <id>{domain}</id>\n      </domains>\n      \
         <allow_unauthenticated_participants>false</allow_unauthenticated_participants>\n      \
         <enable_join_access_control>true</enable_join_access_control>\n      \
         <discovery_protection_kind>{k}</discovery_protection_kind>\n      \
         <liveliness_protection_kind>{k}</liveliness_protection_kind>\n      \
         <rtps_protection_kind>NONE</rtps_protection_kind>\n      <topic_access_rules>\n        <topic_rule>\n          \
         <topic_expression>*</topic_expression>\n          <enable_discovery_protection>true</enable_discovery_protection>\n          \
         <enable_liveliness_protection>true</enable_liveliness_protection>\n          \
         <enable_read_access_control>true</enable_read_access_control>\n          \
         <enable_write_access_control>true</enable_write_access_control>\n          \
         <metadata_protection_kind>{k}</metadata_protection_kind>\n          \
         <data_protection_kind>{k}</data_protection_kind>\n        </topic_rule>\n      </topic_access_rules>\n    \
         </domain_rule>\n  </domain_access_rules>\n</dds>\n"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(enable: &str, strategy: &str, keystore: &str, over: &str) -> SecurityEnv {
        let o = |s: &str| (!s.is_empty()).then(|| s.to_string());
        SecurityEnv {
            enable: o(enable),
            strategy: o(strategy),
            keystore: o(keystore),
            enclave_override: o(over),
        }
    }

    fn enclave(root: &Path, name: &str) -> PathBuf {
        let d = enclave_dir(root, name);
        std::fs::create_dir_all(&d).unwrap();
        for f in ENCLAVE_FILES {
            std::fs::write(d.join(f), "x").unwrap();
        }
        d
    }

    #[test]
    fn enable_must_be_exactly_true() {
        for v in ["", "1", "True", "TRUE", "yes"] {
            assert_eq!(
                resolve(&env(v, "Enforce", "/nowhere", ""), None),
                Ok(Security::Off),
                "{v:?}"
            );
        }
    }

    #[test]
    fn enclave_paths_as_rcl() {
        let ks = Path::new("/ks");
        assert_eq!(enclave_dir(ks, "/"), PathBuf::from("/ks/enclaves"));
        assert_eq!(enclave_dir(ks, "/follower_1"), PathBuf::from("/ks/enclaves/follower_1"));
        assert_eq!(
            enclave_dir(ks, "/fleet/plant"),
            PathBuf::from("/ks/enclaves/fleet/plant")
        );
    }

    #[test]
    fn override_wins_over_the_argument_and_strategies_differ_on_a_missing_enclave() {
        let tmp = std::env::temp_dir().join(format!("mas-sec-{}", std::process::id()));
        let ks = tmp.to_str().unwrap();
        let f1 = enclave(&tmp, "/follower_1");
        let p = enclave(&tmp, "/plant");
        assert_eq!(
            resolve(&env("true", "Enforce", ks, ""), Some("/follower_1")),
            Ok(Security::On {
                strategy: Strategy::Enforce,
                enclave: f1
            })
        );
        assert_eq!(
            resolve(&env("true", "Enforce", ks, "/plant"), Some("/follower_1")),
            Ok(Security::On {
                strategy: Strategy::Enforce,
                enclave: p.clone()
            })
        );
        assert_eq!(
            resolve(&env("true", "Permissive", ks, ""), Some("/plant")),
            Ok(Security::On {
                strategy: Strategy::Permissive,
                enclave: p.clone()
            })
        );
        let e = resolve(&env("true", "Enforce", ks, ""), Some("/follower_9")).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "security (ROS_SECURITY_STRATEGY=Enforce): enclave directory {}/enclaves/follower_9 does not exist",
                ks
            )
        );
        // anything but "Enforce" is Permissive, as in rcl
        match resolve(&env("true", "enforce", ks, ""), Some("/follower_9")) {
            Ok(Security::Unsecured { reason }) => assert!(reason.contains("follower_9 does not exist"), "{reason}"),
            other => panic!("expected Unsecured, got {other:?}"),
        }
        std::fs::remove_file(p.join("permissions.p7s")).unwrap();
        let e = resolve(&env("true", "Enforce", ks, ""), Some("/plant")).unwrap_err();
        assert!(
            e.0.starts_with(&format!("enclave file {}/permissions.p7s cannot be read", p.display())),
            "{e}"
        );
        let e = resolve(&env("true", "Enforce", "", ""), Some("/plant")).unwrap_err();
        assert_eq!(e.0, "ROS_SECURITY_ENABLE=true but ROS_SECURITY_KEYSTORE is not set");
        std::fs::remove_dir_all(&tmp).unwrap();
    }
}
