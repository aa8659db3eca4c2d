//! `rcl_interfaces/msg/ParameterEvent`, on `/parameter_events`: what every node publishes when
//! a parameter is set (ros2-client writes it; the recorder records it into the bag).

use ros2_client::{parameters::raw, Message};
use serde::{Deserialize, Serialize};

use crate::msg::RosMessageType;

/// Topic of the parameter events of every node.
pub const PARAMETER_EVENTS: &str = "/parameter_events";

const PARAMETER_EVENT: &str = "builtin_interfaces/Time stamp
string node
Parameter[] new_parameters
Parameter[] changed_parameters
Parameter[] deleted_parameters
";
const PARAMETER: &str = "string name
ParameterValue value
";
const PARAMETER_VALUE: &str = "uint8 type
bool bool_value
int64 integer_value
float64 double_value
string string_value
byte[] byte_array_value
bool[] bool_array_value
int64[] integer_array_value
float64[] double_array_value
string[] string_array_value
";

/// ros2-client's wire form of a parameter event, as a [`RosMessageType`] (same CDR bytes).
#[derive(Serialize, Deserialize, Clone, Debug)]
#[serde(transparent)]
pub struct ParameterEvent(pub raw::ParameterEvent);

impl Message for ParameterEvent {}

impl RosMessageType for ParameterEvent {
    const PACKAGE: &'static str = "rcl_interfaces";
    const NAME: &'static str = "ParameterEvent";
    const DEFINITION: &'static str = PARAMETER_EVENT;
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &[
        ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
        ("rcl_interfaces/Parameter", PARAMETER),
        ("rcl_interfaces/ParameterValue", PARAMETER_VALUE),
    ];
}

#[cfg(test)]
mod tests {
    use super::*;

    /// rcl_interfaces 2.3.0 (Kilted), share/rcl_interfaces/msg/ParameterEvent.json.
    #[test]
    fn the_hash_is_kilted_s() {
        assert_eq!(
            crate::typehash::rihs01::<ParameterEvent>().unwrap(),
            "RIHS01_043e627780fcad87a22d225bc2a037361dba713fca6a6b9f4b869a5aa0393204"
        );
        assert_eq!(ParameterEvent::dds_type(), "rcl_interfaces::msg::dds_::ParameterEvent_");
    }

    #[test]
    fn cdr_round_trips_a_double_parameter() {
        let e = ParameterEvent(raw::ParameterEvent {
            stamp: ros2_client::builtin_interfaces::Time::new(3, 5),
            node: "/follower_3".into(),
            new_parameters: vec![],
            changed_parameters: vec![raw::Parameter {
                name: "nu".into(),
                value: raw::ParameterValue {
                    ptype: raw::ParameterType::DOUBLE,
                    boolean_value: false,
                    int_value: 0,
                    double_value: 0.25,
                    string_value: String::new(),
                    byte_array: vec![],
                    bool_array: vec![],
                    int_array: vec![],
                    double_array: vec![],
                    string_array: vec![],
                },
            }],
            deleted_parameters: vec![],
        });
        let b = crate::cdr::to_cdr_bytes(&e).unwrap();
        let back: ParameterEvent = crate::cdr::from_cdr_bytes(&b).unwrap();
        assert_eq!(back.0.changed_parameters[0].value.double_value, 0.25);
        assert_eq!(back.0.node, "/follower_3");
        assert_eq!(crate::cdr::to_cdr_bytes(&back).unwrap(), b);
    }
}
