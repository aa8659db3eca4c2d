//! Joining the DDS domain: `ROS_DOMAIN_ID`, discovery range, [`Context`].
//!
//! `ros2_client::Context::new()` always joins domain 0 and uses every
//! network interface. [`context_from_env`] instead reads
//!
//! - `ROS_DOMAIN_ID`: integer `0..=232`, default 0 when unset or empty
//!   (as rcl does);
//! - `ROS_AUTOMATIC_DISCOVERY_RANGE` (`LOCALHOST` | `SUBNET`), or else the
//!   older `ROS_LOCALHOST_ONLY=1`; **default `LOCALHOST`** (ROS 2 defaults to
//!   `SUBNET`). All nodes of this project run on one host, and the
//!   development sandbox must not send DDS multicast off the machine.
//!
//! `SUBNET` builds the participant with `DomainParticipantBuilder::new(id)`
//! (what `Context::with_options(ContextOptions::new().domain_id(id))` does
//! without security). `LOCALHOST`
//! builds the RustDDS participant with
//! `DomainParticipantBuilder::new(id).with_only_networks([127.0.0.1])`
//! (ContextOptions has no interface filter) and wraps it with
//! `Context::from_domain_participant`; RustDDS then announces and discovers
//! only over 127.0.0.1 (its "same host loopback" SPDP to the well-known
//! localhost ports), and joins no multicast on other interfaces.

use std::{fmt, net::Ipv4Addr};

use ros2_client::{
    dds::rustdds::{DomainParticipantBuilder, DomainParticipantSecurityConfigFiles},
    Context, CreateError,
};

use crate::security::{self, Security, SecurityEnv, SecurityError, Strategy};
use crate::settle::{self, SettleLimits};

/// Name of the domain id variable.
pub const ROS_DOMAIN_ID: &str = "ROS_DOMAIN_ID";
/// Largest domain id ROS 2 allows.
pub const MAX_DOMAIN_ID: u16 = 232;

/// Bad `ROS_DOMAIN_ID`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DomainIdError {
    #[error("ROS_DOMAIN_ID='{0}' is not a number, expected an integer in 0..=232")]
    NotANumber(String),
    #[error("ROS_DOMAIN_ID={0} is out of range, expected an integer in 0..=232")]
    OutOfRange(u64),
    #[error("ROS_DOMAIN_ID is not valid unicode, expected an integer in 0..=232")]
    NotUnicode,
}

/// Parses a `ROS_DOMAIN_ID` value. `None`, empty or blank means 0.
pub fn parse_domain_id(value: Option<&str>) -> Result<u16, DomainIdError> {
    let s = match value.map(str::trim) {
        None | Some("") => return Ok(0),
        Some(s) => s,
    };
    let n: u64 = s.parse().map_err(|_| DomainIdError::NotANumber(s.to_owned()))?;
    if n > MAX_DOMAIN_ID as u64 {
        return Err(DomainIdError::OutOfRange(n));
    }
    Ok(n as u16)
}

/// Reads and validates `ROS_DOMAIN_ID` from the environment.
pub fn domain_id_from_env() -> Result<u16, DomainIdError> {
    match std::env::var(ROS_DOMAIN_ID) {
        Ok(v) => parse_domain_id(Some(&v)),
        Err(std::env::VarError::NotPresent) => Ok(0),
        Err(std::env::VarError::NotUnicode(_)) => Err(DomainIdError::NotUnicode),
    }
}

/// Which interfaces DDS discovery and data use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum DiscoveryRange {
    /// 127.0.0.1 only.
    #[default]
    Localhost,
    /// All interfaces (RustDDS default, multicast discovery).
    Subnet,
}

impl fmt::Display for DiscoveryRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DiscoveryRange::Localhost => "LOCALHOST",
            DiscoveryRange::Subnet => "SUBNET",
        })
    }
}

/// Bad discovery-range variable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{var}='{value}' is not supported, expected {expected}")]
pub struct DiscoveryRangeError {
    pub var: &'static str,
    pub value: String,
    pub expected: &'static str,
}

/// Parses `ROS_AUTOMATIC_DISCOVERY_RANGE` and `ROS_LOCALHOST_ONLY` values
/// (the first wins when set and non-empty). Both unset: [`Localhost`].
///
/// [`Localhost`]: DiscoveryRange::Localhost
pub fn parse_discovery_range(
    automatic_discovery_range: Option<&str>,
    localhost_only: Option<&str>,
) -> Result<DiscoveryRange, DiscoveryRangeError> {
    match automatic_discovery_range.map(str::trim) {
        None | Some("") => {}
        Some(v) => {
            return match v.to_ascii_uppercase().as_str() {
                "LOCALHOST" => Ok(DiscoveryRange::Localhost),
                "SUBNET" | "SYSTEM_DEFAULT" => Ok(DiscoveryRange::Subnet),
                _ => Err(DiscoveryRangeError {
                    var: "ROS_AUTOMATIC_DISCOVERY_RANGE",
                    value: v.to_owned(),
                    expected: "LOCALHOST or SUBNET",
                }),
            }
        }
    }
    match localhost_only.map(str::trim) {
        None | Some("") => Ok(DiscoveryRange::Localhost),
        Some("1") => Ok(DiscoveryRange::Localhost),
        Some("0") => Ok(DiscoveryRange::Subnet),
        Some(v) => Err(DiscoveryRangeError {
            var: "ROS_LOCALHOST_ONLY",
            value: v.to_owned(),
            expected: "0 or 1",
        }),
    }
}

/// Reads the discovery range from the environment (see module docs).
pub fn discovery_range_from_env() -> Result<DiscoveryRange, DiscoveryRangeError> {
    let a = std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE").ok();
    let l = std::env::var("ROS_LOCALHOST_ONLY").ok();
    parse_discovery_range(a.as_deref(), l.as_deref())
}

/// Failure to join the domain.
#[derive(Debug, thiserror::Error)]
pub enum ContextError {
    #[error(transparent)]
    DomainId(#[from] DomainIdError),
    #[error(transparent)]
    DiscoveryRange(#[from] DiscoveryRangeError),
    #[error(transparent)]
    Security(#[from] SecurityError),
    #[error("type hash of a message type: {0}")]
    TypeHash(String),
    #[error("cannot join DDS domain {domain_id} (discovery range {range}): {source}")]
    Create {
        domain_id: u16,
        range: DiscoveryRange,
        #[source]
        source: CreateError,
    },
}

/// How to join the domain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct DomainConfig {
    pub domain_id: u16,
    pub range: DiscoveryRange,
}

impl DomainConfig {
    /// From `ROS_DOMAIN_ID` and the discovery-range variables.
    pub fn from_env() -> Result<DomainConfig, ContextError> {
        Ok(DomainConfig {
            domain_id: domain_id_from_env()?,
            range: discovery_range_from_env()?,
        })
    }
}

/// Creates a ros2-client [`Context`] (one DDS participant) for `cfg`, without DDS Security.
///
/// Before the Context (and so any endpoint) exists, it waits until the
/// non-RustDDS participants already on the domain have processed ours
/// ([`settle::wait_for_known_peers`], at most 1.5 s): endpoints announced
/// earlier can be missed for good by Fast DDS peers.
///
/// Use one Context per process and normally one Node per Context: RustDDS
/// has a single participant-wide status channel, and each Node's Spinner
/// consumes from it, so two spinning Nodes on one Context each see only part
/// of the match events (their matched counts become unreliable).
pub fn create_context(cfg: DomainConfig) -> Result<Context, ContextError> {
    create_secured_context(cfg, &Security::Off)
}

/// [`create_context`] with DDS Security as `security` says ([`security::resolve`]): the
/// participant loads the enclave's six files (RustDDS builtin plugins). Enforce: any failure
/// is an error naming the enclave; Permissive: a failure is warned and the node runs
/// unsecured, as [`Security::Unsecured`] does.
pub fn create_secured_context(cfg: DomainConfig, security: &Security) -> Result<Context, ContextError> {
    if cfg.domain_id > MAX_DOMAIN_ID {
        return Err(DomainIdError::OutOfRange(cfg.domain_id as u64).into());
    }
    let wrap = |source| ContextError::Create {
        domain_id: cfg.domain_id,
        range: cfg.range,
        source,
    };
    let builder = || {
        let b = DomainParticipantBuilder::new(cfg.domain_id);
        match cfg.range {
            DiscoveryRange::Subnet => b,
            DiscoveryRange::Localhost => b.with_only_networks([Ipv4Addr::LOCALHOST]),
        }
    };
    let participant = match security {
        Security::Off => builder().build().map_err(|e| wrap(e.into()))?,
        Security::Unsecured { reason } => {
            tracing::warn!(%reason, "ROS_SECURITY_ENABLE=true, Permissive: running WITHOUT DDS Security");
            builder().build().map_err(|e| wrap(e.into()))?
        }
        Security::On { strategy, enclave } => {
            let files = DomainParticipantSecurityConfigFiles::with_ros_default_names(enclave, String::new());
            match (builder().builtin_security(files).build(), strategy) {
                (Ok(p), _) => {
                    tracing::info!(enclave = %enclave.display(), ?strategy, "DDS Security on");
                    p
                }
                (Err(e), Strategy::Enforce) => {
                    return Err(ContextError::Security(SecurityError(format!(
                        "the enclave {} was refused: {e}",
                        enclave.display()
                    ))))
                }
                (Err(e), Strategy::Permissive) => {
                    tracing::warn!(enclave = %enclave.display(), error = %e,
                        "ROS_SECURITY_STRATEGY=Permissive: the enclave was refused; running WITHOUT DDS Security");
                    builder().build().map_err(|e| wrap(e.into()))?
                }
            }
        }
    };
    joined(cfg, settle::wait_for_known_peers(&participant, SettleLimits::default()));
    Context::from_domain_participant(participant).map_err(wrap)
}

fn joined(cfg: DomainConfig, s: settle::Settled) {
    tracing::info!(
        domain_id = cfg.domain_id,
        range = %cfg.range,
        waited_ms = s.waited.as_millis() as u64,
        peers = s.peers,
        answered = s.answered,
        "joined the DDS domain; creating endpoints"
    );
}

/// [`create_secured_context`] with [`DomainConfig::from_env`] and the security variables;
/// `enclave` is `--ros-args --enclave`.
pub fn context_from_env(enclave: Option<&str>) -> Result<Context, ContextError> {
    // before any endpoint: each announces its type's RIHS01 hash, as rmw does
    mas_msgs::typehash::announce_all().map_err(ContextError::TypeHash)?;
    let security = security::resolve(&SecurityEnv::from_env(), enclave)?;
    create_secured_context(DomainConfig::from_env()?, &security)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn domain_id_parsing() {
        assert_eq!(parse_domain_id(None), Ok(0));
        assert_eq!(parse_domain_id(Some("")), Ok(0));
        assert_eq!(parse_domain_id(Some(" 77 ")), Ok(77));
        assert_eq!(parse_domain_id(Some("232")), Ok(232));
        assert_eq!(parse_domain_id(Some("0")), Ok(0));
        let e = parse_domain_id(Some("233")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "ROS_DOMAIN_ID=233 is out of range, expected an integer in 0..=232"
        );
        let e = parse_domain_id(Some("seven")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "ROS_DOMAIN_ID='seven' is not a number, expected an integer in 0..=232"
        );
        assert!(parse_domain_id(Some("-1")).is_err());
        assert!(parse_domain_id(Some("99999999999999999999999")).is_err());
    }

    #[test]
    fn discovery_range_parsing() {
        use DiscoveryRange::*;
        assert_eq!(parse_discovery_range(None, None), Ok(Localhost));
        assert_eq!(parse_discovery_range(Some("SUBNET"), None), Ok(Subnet));
        assert_eq!(parse_discovery_range(Some("localhost"), Some("0")), Ok(Localhost));
        assert_eq!(parse_discovery_range(Some(""), Some("0")), Ok(Subnet));
        assert_eq!(parse_discovery_range(None, Some("1")), Ok(Localhost));
        let e = parse_discovery_range(Some("OFF"), None).unwrap_err();
        assert!(e.to_string().contains("ROS_AUTOMATIC_DISCOVERY_RANGE='OFF'"));
        assert!(parse_discovery_range(None, Some("yes")).is_err());
    }
}
