//! ROS 2 parameters of our nodes (served through the standard `rcl_interfaces` services) and
//! the ROS command-line conventions (`--ros-args -p name:=value -r __ns:=/ns -r __node:=name`).

use crate::scenario::{NuFraction, Scenario};
use mas_msgs::topics::node_name;
use mas_node::node::{create_node_with_options, NodeError, NodeSettings};
use mas_node::rosargs::RosArgs;
use mas_node::runtime::NodeRuntime;
use mas_node::RunError;
use ros2_client::{Node, NumericRange, ParameterDescriptor, ParameterValue};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

pub use crate::control::faults::LinkPolicy;

/// The node's fully qualified name after `-r __ns:=` and `-r __node:=` (our topic names are
/// absolute, so, as in ROS, a namespace moves the node and not the topics).
pub fn node_fqn(default_fqn: &str, ros: &RosArgs) -> String {
    let (ns, name) = default_fqn.rsplit_once('/').unwrap_or(("", default_fqn));
    let ns = ros.namespace.clone().unwrap_or_else(|| ns.to_string());
    let name = ros.node_name.clone().unwrap_or_else(|| name.to_string());
    format!("{}/{name}", ns.trim_end_matches('/'))
}

/// A declared parameter: its value from the scenario and what `ros2 param describe` says.
#[derive(Debug, Clone)]
pub struct Param {
    pub value: ParameterValue,
    pub descriptor: ParameterDescriptor,
}

impl Param {
    fn new(value: ParameterValue, name: &str, description: &str) -> Param {
        let descriptor = ParameterDescriptor::new(name, value.to_parameter_type(), description);
        Param { value, descriptor }
    }

    fn constraints(mut self, c: &str) -> Param {
        self.descriptor = self.descriptor.constraints(c);
        self
    }

    fn range(mut self, r: NumericRange) -> Param {
        self.descriptor = self.descriptor.range(r);
        self
    }

    pub fn name(&self) -> &str {
        &self.descriptor.name
    }
}

/// Greater than 0: the range is [0, inf], the constraint text says 0 itself is refused.
fn positive_range() -> NumericRange {
    NumericRange::FloatingPointRange {
        from_value: 0.0,
        to_value: f64::INFINITY,
        step: 0.0,
    }
}

/// Parameters of follower j with their values from the scenario; `in_links` are its
/// in-neighbours (what `dropped_links` may name). All can change while the node runs.
pub fn follower_defaults(sc: &Scenario, in_links: &[u32]) -> Vec<Param> {
    let gains = "the gains mu1, mu2, mu3 follow from T and nu (proof of Theorem 4.1)";
    vec![
        Param::new(
            ParameterValue::Double(sc.t_pred),
            "T",
            &format!("predefined time T [s]: every z_j1 is in [-nu, nu] by t = T (Theorem 4.1); {gains}"),
        )
        .range(positive_range())
        .constraints("greater than 0"),
        Param::new(
            ParameterValue::String(sc.nu.to_string()),
            "nu",
            &format!("band nu of the consensus errors |z_j1| <= nu after T (Theorem 4.1); {gains}"),
        )
        .constraints("a fraction \"k1/k2\", k1 even, k2 odd, 0 < k1/k2 < 1/e, e.g. \"16/121\""),
        Param::new(
            ParameterValue::Double(sc.law.omega),
            "omega",
            "omega of the fuzzy compensation tanh(z psi / omega) (4.10)",
        )
        .range(positive_range())
        .constraints("greater than 0"),
        Param::new(
            ParameterValue::Double(sc.law.varpi),
            "varpi",
            "varpi [1/s] of the command filters zeta' = -varpi (zeta - alpha) (4.4)",
        )
        .range(positive_range())
        .constraints("greater than 0"),
        Param::new(
            ParameterValue::IntegerArray(vec![]),
            "dropped_links",
            "in-links dropped now, by the agent index of their sender (0 is the leader)",
        )
        .constraints(&format!(
            "each an in-link of this follower: {in_links:?}; [] (of any element type) for none"
        )),
        Param::new(
            ParameterValue::String(sc.link_policy.name().into()),
            "link_policy",
            "what a dropped or silent in-link contributes: its last value (hold), or nothing (disconnect)",
        )
        .constraints("\"hold\" or \"disconnect\""),
    ]
}

fn positive(name: &str, v: &ParameterValue) -> Result<f64, String> {
    match v {
        ParameterValue::Double(x) if x.is_finite() && *x > 0.0 => Ok(*x),
        ParameterValue::Integer(i) if *i > 0 => Ok(*i as f64),
        other => Err(format!("{name} must be a finite number > 0, got {other:?}")),
    }
}

/// Checks one follower parameter; the error is the reason returned to the setter.
pub fn check_follower_param(in_links: &[u32], name: &str, v: &ParameterValue) -> Result<(), String> {
    match name {
        "T" | "omega" | "varpi" => positive(name, v).map(|_| ()),
        "nu" => match v {
            ParameterValue::String(s) => NuFraction::parse(s)
                .map(|_| ())
                .map_err(|e| format!("nu: {}", e.message)),
            other => Err(format!("nu must be a string \"k1/k2\", got {other:?}")),
        },
        "dropped_links" => match v {
            ParameterValue::IntegerArray(ks) => {
                for k in ks {
                    if *k < 0 || !in_links.contains(&(*k as u32)) {
                        return Err(format!(
                            "dropped_links: {k} is not an in-link of this follower (in-links: {in_links:?})"
                        ));
                    }
                }
                Ok(())
            }
            other => Err(format!(
                "dropped_links must be an integer array such as [2], got {other:?}"
            )),
        },
        "link_policy" => match v {
            ParameterValue::String(s) => LinkPolicy::parse(s).map(|_| ()),
            other => Err(format!("link_policy must be a string, got {other:?}")),
        },
        "use_sim_time" => match v {
            ParameterValue::Boolean(_) => Ok(()),
            other => Err(format!("use_sim_time must be a boolean, got {other:?}")),
        },
        _ => Err(format!("{name} is not a parameter of this node")),
    }
}

/// Plant parameters: the disturbance amplitudes of its model (can change while it runs).
pub fn plant_defaults(sc: &Scenario) -> Vec<Param> {
    let d = sc.plant.disturbance_amplitudes();
    vec![Param::new(
        ParameterValue::DoubleArray(d.to_vec()),
        "disturbance",
        &format!("amplitudes of the disturbances of plant model {}", sc.plant.name()),
    )
    .constraints(&format!("{} finite numbers", d.len()))]
}

pub fn check_plant_param(sc: &Scenario, name: &str, v: &ParameterValue) -> Result<(), String> {
    match (name, v) {
        ("disturbance", ParameterValue::DoubleArray(d)) => {
            let want = sc.plant.disturbance_amplitudes().len();
            if d.len() != want {
                Err(format!(
                    "disturbance must have {want} amplitudes for plant model {}, got {}",
                    sc.plant.name(),
                    d.len()
                ))
            } else if let Some(x) = d.iter().find(|x| !x.is_finite()) {
                Err(format!("disturbance amplitudes must be finite, got {x}"))
            } else {
                Ok(())
            }
        }
        ("disturbance", other) => Err(format!("disturbance must be a double array, got {other:?}")),
        ("use_sim_time", ParameterValue::Boolean(_)) => Ok(()),
        _ => Err(format!("{name} is not a parameter of this node")),
    }
}

/// The DDS participant a node is made on.
pub enum Participant<'a> {
    /// Its own, from the environment, with this security enclave.
    Own(Option<&'a str>),
    /// One shared with the other nodes of its process.
    Shared(ros2_client::Context),
}

/// A node with parameter services, the given parameters declared (command-line values applied
/// and checked first) and a validator, on `participant`; and the watcher its loop polls for
/// parameters set while it runs.
pub fn create_param_node(
    fqn: &str,
    mut params: Vec<Param>,
    overrides: &[(String, ParameterValue)],
    participant: Participant<'_>,
    use_sim_time: bool,
    check: impl Fn(&str, &ParameterValue) -> Result<(), String> + Send + Sync + Clone + 'static,
) -> Result<(NodeRuntime, ParamWatch), RunError> {
    for (name, v) in overrides {
        if name == "use_sim_time" {
            continue;
        }
        check(name, v).map_err(|e| RunError::Input(format!("--ros-args -p {name}: {e}")))?;
        match params.iter_mut().find(|p| p.name() == name) {
            Some(slot) => slot.value = v.clone(),
            None => {
                return Err(RunError::Input(format!(
                    "--ros-args -p {name}: not a parameter of this node"
                )))
            }
        }
    }
    let mut settings = NodeSettings::new(fqn).parameter_services(true);
    for p in params {
        settings = settings
            .declare_parameter(p.name(), p.value.clone())
            .describe_parameter(p.descriptor);
    }
    let generation = Arc::new(AtomicU64::new(0));
    let g = generation.clone();
    let c = check.clone();
    let options = settings
        .options()
        .parameter_validator(Box::new(move |n: &str, v: &ParameterValue| c(n, v)))
        .parameter_set_action(Box::new(move |_: &str, _: &ParameterValue| {
            g.fetch_add(1, Ordering::SeqCst);
            Ok(())
        }));
    let name = node_name(fqn).map_err(NodeError::from)?;
    let ctx = match participant {
        Participant::Own(enclave) => NodeRuntime::context(enclave)?,
        Participant::Shared(ctx) => ctx,
    };
    let node = create_node_with_options(&ctx, name, options)?;
    let sim = overrides
        .iter()
        .find(|(n, _)| n == "use_sim_time")
        .map(|(_, v)| matches!(v, ParameterValue::Boolean(true)))
        .unwrap_or(use_sim_time);
    node.set_parameter("use_sim_time", ParameterValue::Boolean(sim))
        .map_err(|e| RunError::Input(format!("use_sim_time: {e}")))?;
    Ok((NodeRuntime::new(ctx, node), ParamWatch { generation, seen: None }))
}

/// Whether any parameter of a node was set since its loop last looked (one atomic load).
#[derive(Debug)]
pub struct ParamWatch {
    generation: Arc<AtomicU64>,
    seen: Option<u64>,
}

impl ParamWatch {
    /// True at the first call, then each time a parameter was set since the call before.
    pub fn changed(&mut self) -> bool {
        let g = self.generation.load(Ordering::SeqCst);
        if self.seen == Some(g) {
            return false;
        }
        self.seen = Some(g);
        true
    }
}

pub fn get_f64(node: &Node, name: &str) -> Option<f64> {
    match node.get_parameter(name)? {
        ParameterValue::Double(x) => Some(x),
        ParameterValue::Integer(i) => Some(i as f64),
        _ => None,
    }
}

pub fn get_string(node: &Node, name: &str) -> Option<String> {
    match node.get_parameter(name)? {
        ParameterValue::String(s) => Some(s),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_watch_sees_the_first_look_and_each_set() {
        let generation = Arc::new(AtomicU64::new(0));
        let mut w = ParamWatch {
            generation: generation.clone(),
            seen: None,
        };
        assert!(w.changed(), "the first look reads the parameters");
        assert!(!w.changed(), "nothing set since");
        generation.fetch_add(2, Ordering::SeqCst);
        assert!(w.changed(), "two sets since the last look");
        assert!(!w.changed());
    }

    #[test]
    fn names_and_checks() {
        let mut ros = RosArgs::default();
        assert_eq!(node_fqn("/follower_1", &ros), "/follower_1");
        ros.namespace = Some("/fleet".into());
        assert_eq!(node_fqn("/follower_1", &ros), "/fleet/follower_1");
        ros.node_name = Some("f1".into());
        assert_eq!(node_fqn("/follower_1", &ros), "/fleet/f1");
        let links = [2u32];
        assert_eq!(
            check_follower_param(&links, "dropped_links", &ParameterValue::IntegerArray(vec![2])),
            Ok(())
        );
        assert_eq!(
            check_follower_param(&links, "dropped_links", &ParameterValue::IntegerArray(vec![3])),
            Err("dropped_links: 3 is not an in-link of this follower (in-links: [2])".into())
        );
        assert!(
            check_follower_param(&links, "nu", &ParameterValue::String("3/121".into()))
                .unwrap_err()
                .starts_with("nu: k1 must be even")
        );
        assert_eq!(
            check_follower_param(&links, "T", &ParameterValue::Double(-1.0)),
            Err("T must be a finite number > 0, got Double(-1.0)".into())
        );
        assert_eq!(
            check_follower_param(&links, "link_policy", &ParameterValue::String("drop".into())),
            Err("link_policy must be \"hold\" or \"disconnect\", got \"drop\"".into())
        );
        assert_eq!(
            check_follower_param(&links, "gain", &ParameterValue::Double(1.0)),
            Err("gain is not a parameter of this node".into())
        );
    }
}
