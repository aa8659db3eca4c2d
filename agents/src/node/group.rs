//! Several followers in one process (`follower --index 1,2,3`, `launch.sh --per-process K`), as
//! ROS 2 composition runs several nodes in one process: one DDS participant, and on it one
//! ROS 2 node per follower, each with its own name, topics, parameters, checkpoint and report.
//! This module is the plan of such a group (pure); [`run`] runs it.

use super::Checkpointing;
use crate::scenario::Scenario;
use mas_node::rosargs::RosArgs;
use mas_node::runtime::{NodeRuntime, SharedProvenance};
use mas_node::RunError;
use std::path::{Path, PathBuf};
use tracing::Instrument;

/// What is replaced by the follower's index in a group's `--stats` and `--checkpoint` paths.
pub const INDEX_FIELD: &str = "{j}";

/// One follower of a group: its index (1..N), its stats file and its checkpoint.
#[derive(Debug, Clone, PartialEq)]
pub struct Member {
    pub index: u32,
    pub stats: Option<PathBuf>,
    pub checkpoint: Option<(PathBuf, bool)>,
}

impl Member {
    pub fn checkpointing(&self) -> Option<Checkpointing> {
        self.checkpoint
            .clone()
            .map(|(path, resume)| Checkpointing { path, resume })
    }
}

/// Why a group cannot be formed; each names the flag.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GroupError {
    #[error("--index: expected at least one follower index")]
    Empty,
    #[error("--index {0}: the scenario has followers 1..{1}")]
    OutOfRange(u32, usize),
    #[error("--index {0}: given twice")]
    Twice(u32),
    #[error("--{flag} {path}: with several followers (--index {indices}) the path must hold {INDEX_FIELD}, replaced by each follower's index")]
    NoIndexField {
        flag: &'static str,
        path: String,
        indices: String,
    },
    #[error("--ros-args {what}: with several followers in one process it would apply to all of them ({why})")]
    RosArg { what: &'static str, why: &'static str },
}

/// The members of the group `indices` of a scenario with `followers` followers. With one index
/// the paths are as given; with several, `{j}` in them becomes each index, and `resume`
/// applies to the members whose checkpoint exists (a group killed before one of its members
/// wrote its first checkpoint starts that member afresh). `exists` says whether a file exists.
pub fn members(
    indices: &[u32],
    followers: usize,
    stats: Option<&Path>,
    checkpoint: Option<(&Path, bool)>,
    ros: &RosArgs,
    exists: impl Fn(&Path) -> bool,
) -> Result<Vec<Member>, GroupError> {
    if indices.is_empty() {
        return Err(GroupError::Empty);
    }
    for (i, &j) in indices.iter().enumerate() {
        if j == 0 || j as usize > followers {
            return Err(GroupError::OutOfRange(j, followers));
        }
        if indices[..i].contains(&j) {
            return Err(GroupError::Twice(j));
        }
    }
    if indices.len() == 1 {
        return Ok(vec![Member {
            index: indices[0],
            stats: stats.map(Path::to_path_buf),
            checkpoint: checkpoint.map(|(p, r)| (p.to_path_buf(), r)),
        }]);
    }
    let list = indices.iter().map(u32::to_string).collect::<Vec<_>>().join(",");
    let templated = |flag: &'static str, p: &Path| {
        let s = p.to_string_lossy();
        if s.contains(INDEX_FIELD) {
            Ok(s.into_owned())
        } else {
            Err(GroupError::NoIndexField {
                flag,
                path: s.into_owned(),
                indices: list.clone(),
            })
        }
    };
    if ros.node_name.is_some() {
        return Err(GroupError::RosArg {
            what: "-r __node:=NAME",
            why: "each follower keeps its own node name",
        });
    }
    if ros.enclave.is_some() {
        return Err(GroupError::RosArg {
            what: "--enclave",
            why: "a secured node has an enclave of its own, so a secured run has one follower per process",
        });
    }
    let stats = stats.map(|p| templated("stats", p)).transpose()?;
    let checkpoint = checkpoint
        .map(|(p, r)| templated("checkpoint", p).map(|t| (t, r)))
        .transpose()?;
    let at = |t: &str, j: u32| PathBuf::from(t.replace(INDEX_FIELD, &j.to_string()));
    Ok(indices
        .iter()
        .map(|&j| Member {
            index: j,
            stats: stats.as_deref().map(|t| at(t, j)),
            checkpoint: checkpoint.as_ref().map(|(t, resume)| {
                let p = at(t, j);
                let resume = *resume && exists(&p);
                (p, resume)
            }),
        })
        .collect())
}

/// Runs the followers of `members`: one alone as it always ran (its own participant); several
/// on one participant, each in a tracing span `follower{j=..}`, concurrently on this thread.
/// The first member to fail ends the group with its error (the others stop with it, as
/// launch.sh stops every node when one fails).
pub async fn run(sc: Scenario, members: Vec<Member>, ros: RosArgs) -> Result<(), RunError> {
    if let [m] = members.as_slice() {
        return super::follower::run(sc, m.index as usize - 1, m.stats.clone(), m.checkpointing(), ros, None).await;
    }
    let ctx = NodeRuntime::context(None)?;
    // one ros_discovery_info reader for the process, not one per follower
    let provenance = SharedProvenance::default();
    tracing::info!(
        followers = ?members.iter().map(|m| m.index).collect::<Vec<_>>(),
        "one process, one participant, one node per follower"
    );
    let runs = members.into_iter().map(|m| {
        let span = tracing::info_span!("follower", j = m.index);
        let (sc, ros) = (sc.clone(), ros.clone());
        let shared = super::follower::SharedParticipant {
            ctx: ctx.clone(),
            provenance: provenance.clone(),
        };
        async move {
            super::follower::run(
                sc,
                m.index as usize - 1,
                m.stats.clone(),
                m.checkpointing(),
                ros,
                Some(shared),
            )
            .await
            .inspect_err(|e| tracing::error!("follower {} failed: {e}", m.index))
        }
        .instrument(span)
    });
    futures::future::try_join_all(runs).await.map(drop)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> PathBuf {
        PathBuf::from(s)
    }

    #[test]
    fn one_index_keeps_the_paths_and_several_fill_in_j() {
        let ros = RosArgs::default();
        let one = members(&[3], 4, Some(&p("s.csv")), Some((&p("c.json"), true)), &ros, |_| false).unwrap();
        assert_eq!(
            one,
            vec![Member {
                index: 3,
                stats: Some(p("s.csv")),
                checkpoint: Some((p("c.json"), true))
            }]
        );
        let exists = |f: &Path| f == Path::new("run/follower_2.checkpoint.json");
        let g = members(
            &[2, 1, 4],
            4,
            Some(&p("stats/follower_{j}.csv")),
            Some((&p("run/follower_{j}.checkpoint.json"), true)),
            &ros,
            exists,
        )
        .unwrap();
        assert_eq!(g.len(), 3);
        assert_eq!(g.iter().map(|m| m.index).collect::<Vec<_>>(), vec![2, 1, 4]);
        assert_eq!(g[2].stats, Some(p("stats/follower_4.csv")));
        // resumes only where a checkpoint was written
        assert_eq!(g[0].checkpoint, Some((p("run/follower_2.checkpoint.json"), true)));
        assert_eq!(g[1].checkpoint, Some((p("run/follower_1.checkpoint.json"), false)));
        let fresh = members(&[1, 2], 4, None, Some((&p("c_{j}"), false)), &ros, |_| true).unwrap();
        assert!(
            fresh.iter().all(|m| m.checkpoint.as_ref().is_some_and(|c| !c.1)),
            "{fresh:?}"
        );
    }

    #[test]
    fn errors_name_the_flag_and_what_was_expected() {
        let ros = RosArgs::default();
        let e = |idx: &[u32], stats: Option<&str>, ros: &RosArgs| {
            members(idx, 4, stats.map(Path::new), None, ros, |_| false)
                .unwrap_err()
                .to_string()
        };
        assert_eq!(e(&[], None, &ros), "--index: expected at least one follower index");
        assert_eq!(e(&[1, 5], None, &ros), "--index 5: the scenario has followers 1..4");
        assert_eq!(e(&[0], None, &ros), "--index 0: the scenario has followers 1..4");
        assert_eq!(e(&[2, 3, 2], None, &ros), "--index 2: given twice");
        assert_eq!(
            e(&[1, 2], Some("s.csv"), &ros),
            "--stats s.csv: with several followers (--index 1,2) the path must hold {j}, replaced by each follower's index"
        );
        let named = RosArgs {
            node_name: Some("f".into()),
            ..RosArgs::default()
        };
        assert!(
            e(&[1, 2], None, &named).starts_with("--ros-args -r __node:=NAME: "),
            "{}",
            e(&[1, 2], None, &named)
        );
        // one follower alone may be renamed, as any node
        assert!(members(&[1], 4, None, None, &named, |_| false).is_ok());
        let secured = RosArgs {
            enclave: Some("/follower_1".into()),
            ..RosArgs::default()
        };
        assert!(
            e(&[1, 2], None, &secured).contains("--enclave"),
            "{}",
            e(&[1, 2], None, &secured)
        );
        let c = members(&[1, 2], 4, None, Some((Path::new("c.json"), false)), &ros, |_| false).unwrap_err();
        assert!(c.to_string().starts_with("--checkpoint c.json: "), "{c}");
    }
}
