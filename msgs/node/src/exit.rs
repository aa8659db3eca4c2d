//! Why a node's run failed, and the exit status that says so; [`block_on`] runs a node's
//! future and exits with it.
//!
//! | status | meaning | [`RunError`] |
//! | --- | --- | --- |
//! | 0 | done | |
//! | 1 | DDS or I/O failure: joining the domain, security, entities, start-up time-outs, files | `Context`, `Node`, `Spinner`, `Discovery`, `Observers`, `Closed`, `Internal`, `Io` |
//! | 2 | bad input or configuration: scenario, arguments, parameters, checkpoint, `ROS_DOMAIN_ID` and the discovery range | `Input`, `Context` of those two |
//! | 3 | the run diverged (as `mas simulate` says it) | `Divergence` |
//! | 4 | a peer was absent past its time-out (`timing.absent_timeout_s`, the plant gone) | `PeerAbsent` |

use std::process::ExitCode;

use crate::discovery::DiscoveryError;
use crate::domain::ContextError;
use crate::node::{NodeError, SpinnerError};
use crate::observers::ObserverTimeout;

/// Exit status of a DDS or I/O failure.
pub const EXIT_IO: u8 = 1;
/// Exit status of bad input or configuration.
pub const EXIT_INPUT: u8 = 2;
/// Exit status of a run that diverged (`mas simulate` and `mas convergence` use it too).
pub const EXIT_DIVERGED: u8 = 3;
/// Exit status of a node whose peer was absent past its time-out.
pub const EXIT_PEER_ABSENT: u8 = 4;

/// Why a node's run failed; [`RunError::exit_code`] is its exit status.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Bad input or configuration (scenario, arguments, parameters, a checkpoint).
    #[error("{0}")]
    Input(String),
    /// The DDS domain could not be joined (`ROS_DOMAIN_ID`, discovery range, security).
    #[error(transparent)]
    Context(#[from] ContextError),
    /// A node or one of its entities could not be created.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// The spinner failed or did not stop.
    #[error(transparent)]
    Spinner(#[from] SpinnerError),
    /// Start-up discovery timed out; names the node and what is missing.
    #[error(transparent)]
    Discovery(#[from] DiscoveryError),
    /// Subscriptions a writer waits for did not come; names the topic.
    #[error(transparent)]
    Observers(#[from] ObserverTimeout),
    /// Every subscription behind a stream has closed.
    #[error(transparent)]
    Closed(#[from] Closed),
    /// A node's own invariant broke (a bug).
    #[error("internal: {0}")]
    Internal(String),
    /// Another DDS or I/O failure (a write, a file).
    #[error("{0}")]
    Io(String),
    /// A peer was absent past its time-out; names it and the step.
    #[error("{0}")]
    PeerAbsent(String),
    /// The run diverged; names the follower, time and reason.
    #[error("{0}")]
    Divergence(String),
}

/// Every subscription behind a stream has closed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("all subscriptions closed")]
pub struct Closed;

impl RunError {
    /// The exit status that says what went wrong (module doc).
    pub fn exit_code(&self) -> u8 {
        match self {
            RunError::Input(_) | RunError::Context(ContextError::DomainId(_) | ContextError::DiscoveryRange(_)) => {
                EXIT_INPUT
            }
            RunError::Divergence(_) => EXIT_DIVERGED,
            RunError::PeerAbsent(_) => EXIT_PEER_ABSENT,
            RunError::Context(_)
            | RunError::Node(_)
            | RunError::Spinner(_)
            | RunError::Discovery(_)
            | RunError::Observers(_)
            | RunError::Closed(_)
            | RunError::Internal(_)
            | RunError::Io(_) => EXIT_IO,
        }
    }
}

/// Runs a node's future on a current-thread runtime: `Ok` exits 0, an error is printed
/// (`error: NAME: ...`) and exits with [`RunError::exit_code`].
///
/// A node that is stopped and continued (SIGSTOP/SIGTSTP, then SIGCONT) just carries on: on
/// Linux `epoll_wait` fails with EINTR after a stop even without a signal handler (signal(7)),
/// and the vendored RustDDS takes that for a wake-up without events (its patch 14; 0.15.1 as
/// published ended its event and discovery loops on it).
pub fn block_on(name: &str, fut: impl std::future::Future<Output = Result<(), RunError>>) -> ExitCode {
    let rt = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: {name}: cannot start the async runtime: {e}");
            return ExitCode::from(EXIT_IO);
        }
    };
    match rt.block_on(fut) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {name}: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_of_failure_has_its_exit_status() {
        let s = |e: RunError| e.exit_code();
        assert_eq!(s(RunError::Input("bad".into())), 2);
        let domain = crate::domain::DomainIdError::OutOfRange(999);
        assert_eq!(
            s(ContextError::from(domain).into()),
            2,
            "a bad ROS_DOMAIN_ID is bad configuration"
        );
        assert_eq!(s(RunError::Io("disk".into())), 1);
        assert_eq!(s(RunError::Closed(Closed)), 1);
        assert_eq!(s(RunError::Divergence("diverged".into())), 3);
        assert_eq!(s(RunError::PeerAbsent("gone".into())), 4);
        let timeout = DiscoveryError::Timeout {
            node: "/follower_1".into(),
            waited: std::time::Duration::from_secs(2),
            missing: Vec::new(),
        };
        assert_eq!(s(timeout.into()), 1, "tests/tests/distributed.rs relies on 1");
        // launch.sh restarts on 101 and > 128 only
        for code in [EXIT_IO, EXIT_INPUT, EXIT_DIVERGED, EXIT_PEER_ABSENT] {
            assert!(code != 101 && code <= 128);
        }
    }
}
