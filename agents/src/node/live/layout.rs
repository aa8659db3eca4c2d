//! The Foxglove layout shipped for the live view (launch_scripts/foxglove/mas-layout.json): every
//! message path its panels plot names a topic of the paper's run and a field of that topic's
//! message definition, indexed only where the field is an array and within the state dimension.

use super::protocol::channels;
use mas_msgs::{AgentState, Clock, Control, ControllerState, RosMessageType};

/// The fields of a `.msg` definition: (name, is an array).
fn fields(definition: &str) -> Vec<(String, bool)> {
    definition
        .lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.is_empty() && !l.contains('='))
        .filter_map(|l| {
            let mut w = l.split_whitespace();
            let (ty, name) = (w.next()?, w.next()?);
            Some((name.to_string(), ty.ends_with(']')))
        })
        .collect()
}

fn definition(schema_name: &str) -> &'static str {
    match schema_name {
        "mas_msgs/msg/AgentState" => AgentState::DEFINITION,
        "mas_msgs/msg/Control" => Control::DEFINITION,
        "mas_msgs/msg/ControllerState" => ControllerState::DEFINITION,
        "rosgraph_msgs/msg/Clock" => Clock::DEFINITION,
        other => panic!("no definition of {other}"),
    }
}

/// Checks a message path `topic.field[i]` against the paper's channels (n = 2); what is wrong.
fn check_path(path: &str) -> Result<(), String> {
    let (topic, rest) = path.split_once('.').ok_or(format!("{path}: no .field"))?;
    let all = channels(4);
    let ch = all
        .iter()
        .find(|c| c.topic == topic)
        .ok_or(format!("{path}: no topic {topic} in the run"))?;
    let (field, index) = match rest.split_once('[') {
        Some((f, i)) => {
            let i: usize = i
                .strip_suffix(']')
                .and_then(|i| i.parse().ok())
                .ok_or(format!("{path}: bad index"))?;
            (f, Some(i))
        }
        None => (rest, None),
    };
    let fs = fields(definition(&ch.schema_name));
    let (_, array) = fs.iter().find(|(n, _)| n == field).ok_or(format!(
        "{path}: {} has no field {field} (it has {fs:?})",
        ch.schema_name
    ))?;
    match (index, array) {
        (Some(i), true) if i < 2 => Ok(()),
        (Some(i), true) => Err(format!("{path}: index {i} beyond the state dimension 2")),
        (Some(_), false) => Err(format!("{path}: {field} is not an array")),
        (None, true) => Err(format!("{path}: {field} is an array, plot one element")),
        (None, false) => Ok(()),
    }
}

#[test]
fn every_path_of_the_shipped_layout_is_a_field_of_a_topic_of_the_run() {
    let p = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../launch_scripts/foxglove/mas-layout.json"
    );
    let layout: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
    let panels = layout["configById"].as_object().expect("configById");
    let mut paths = Vec::new();
    for (id, cfg) in panels {
        assert!(id.starts_with("Plot!"), "{id}: only plot panels");
        for v in cfg["paths"].as_array().unwrap_or_else(|| panic!("{id}: no paths")) {
            paths.push(v["value"].as_str().unwrap().to_string());
        }
    }
    for p in &paths {
        check_path(p).unwrap();
    }
    // z_{j,1}, u_j and x_{j,1} of each of the 4 followers, and y_0
    assert_eq!(paths.len(), 3 * 4 + 1, "{paths:?}");
    for j in 1..=4 {
        for want in [
            format!("/follower_{j}/controller_state.z[0]"),
            format!("/follower_{j}/control.u"),
            format!("/follower_{j}/measurement.x[0]"),
        ] {
            assert!(paths.contains(&want), "{want} is not plotted");
        }
    }
    assert!(paths.iter().any(|p| p == "/leader/state.x[0]"));
    // the layout's tree names only its panels
    let tree = layout["layout"].to_string();
    for id in panels.keys() {
        assert!(tree.contains(&format!("\"{id}\"")), "{id} is not placed in the layout");
    }
}

#[test]
fn a_wrong_path_is_caught() {
    assert!(check_path("/follower_9/control.u").unwrap_err().contains("no topic"));
    assert!(check_path("/follower_1/control.v")
        .unwrap_err()
        .contains("has no field v"));
    assert!(check_path("/follower_1/control.u[0]")
        .unwrap_err()
        .contains("not an array"));
    assert!(check_path("/follower_1/controller_state.z")
        .unwrap_err()
        .contains("is an array"));
    assert!(check_path("/follower_1/controller_state.z[2]")
        .unwrap_err()
        .contains("beyond"));
    assert_eq!(
        fields("# c\nbuiltin_interfaces/Time stamp\nfloat64[] x # s\n"),
        [("stamp".into(), false), ("x".into(), true)]
    );
}
