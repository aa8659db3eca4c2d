//! Least-privilege DDS permissions of a run's nodes, derived from the scenario's graph
//! (`mas policy`, behind `launch_scripts/keystore.sh`).
//!
//! Layer: node. The topics are the ones the nodes create (`follower`, `plant`, `recorder`,
//! the leader crate), built with the same [`topics`] functions and the same graph.

use crate::scenario::Scenario;
use mas_msgs::topics;
use mas_node::security::Grant;

/// The grant of every node of a run of `sc`: recorder, leader, followers, plant.
///
/// - follower j publishes `/follower_j/{state,control,controller_state}` and subscribes to
///   `/follower_j/measurement`, the states of its in-neighbours (a_jk > 0) and `/leader/state`
///   if b_j > 0;
/// - the plant publishes the measurements and `/clock`, subscribes to the controls;
/// - the leader publishes `/leader/state` (and reads `/clock`, as every node does);
/// - the recorder publishes nothing of ours and subscribes to every topic of the run (its bag
///   holds them all): `/leader/state`, each follower's four topics, `/parameter_events`.
pub fn grants(sc: &Scenario) -> Vec<Grant> {
    let nf = sc.followers() as u32;
    let all = |f: fn(u32) -> String| (1..=nf).map(f).collect::<Vec<_>>();
    let mut g = vec![
        Grant {
            node: topics::RECORDER_NODE.into(),
            publish: vec![],
            subscribe: [
                vec![topics::LEADER_STATE.to_string()],
                all(topics::follower_measurement),
                all(topics::follower_controller_state),
                all(topics::follower_state),
                all(topics::follower_control),
                vec![mas_msgs::rcl::PARAMETER_EVENTS.to_string()],
            ]
            .concat(),
        },
        Grant {
            node: topics::LEADER_NODE.into(),
            publish: vec![topics::LEADER_STATE.into()],
            subscribe: vec![],
        },
    ];
    // what a follower may ever hear (a switching graph changes it during the run)
    let graph = sc.graphs.union();
    for j in 0..nf as usize {
        let a = j as u32 + 1;
        let mut subscribe = vec![topics::follower_measurement(a)];
        subscribe.extend(
            graph
                .in_neighbours(j)
                .iter()
                .map(|(k, _)| topics::follower_state(*k as u32 + 1)),
        );
        if graph.b[j] > 0.0 {
            subscribe.push(topics::LEADER_STATE.into());
        }
        g.push(Grant {
            node: topics::follower_node(a),
            publish: vec![
                topics::follower_state(a),
                topics::follower_control(a),
                topics::follower_controller_state(a),
            ],
            subscribe,
        });
    }
    g.push(Grant {
        node: topics::PLANT_NODE.into(),
        publish: [all(topics::follower_measurement), vec![topics::CLOCK.to_string()]].concat(),
        subscribe: all(topics::follower_control),
    });
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_graph_gives_each_follower_its_in_neighbours_only() {
        let sc = Scenario::load(None, &[]).unwrap();
        let g = grants(&sc);
        let names: Vec<&str> = g.iter().map(|g| g.node.as_str()).collect();
        assert_eq!(
            names,
            [
                "/recorder",
                "/leader",
                "/follower_1",
                "/follower_2",
                "/follower_3",
                "/follower_4",
                "/plant"
            ]
        );
        // the paper's graph: 2 -> 1, 2 -> 3, 3 -> 4, and only follower 2 hears the leader
        let subs: Vec<Vec<&str>> = g[2..6]
            .iter()
            .map(|g| g.subscribe.iter().map(String::as_str).collect())
            .collect();
        assert_eq!(subs[0], ["/follower_1/measurement", "/follower_2/state"]);
        assert_eq!(subs[1], ["/follower_2/measurement", "/leader/state"]);
        assert_eq!(subs[2], ["/follower_3/measurement", "/follower_2/state"]);
        assert_eq!(subs[3], ["/follower_4/measurement", "/follower_3/state"]);
        assert_eq!(
            g[3].publish,
            [
                "/follower_2/state",
                "/follower_2/control",
                "/follower_2/controller_state"
            ]
        );
        // nobody but follower k may publish /follower_k/state
        for gr in &g {
            for t in &gr.publish {
                if let Some(k) = t.strip_prefix("/follower_").and_then(|r| r.strip_suffix("/state")) {
                    assert_eq!(gr.node, format!("/follower_{k}"), "{t}");
                }
            }
        }
        assert_eq!(g[6].publish.last().map(String::as_str), Some("/clock"));
        assert!(g[0].publish.is_empty());
        // the recorder reads every topic of the run for its bag (/clock is every node's)
        assert_eq!(g[0].subscribe.len(), 1 + 4 * 4 + 1, "{:?}", g[0].subscribe);
        for t in [
            "/follower_4/state",
            "/follower_1/control",
            "/parameter_events",
            "/leader/state",
        ] {
            assert!(g[0].subscribe.iter().any(|s| s == t), "{t}: {:?}", g[0].subscribe);
        }
    }
}
