//! RIHS01 type hashes (REP-2011), as the rmw implementations of Jazzy and later announce them:
//! every endpoint's SEDP USER_DATA carries `typehash=RIHS01_<hex>;`, and `ros2 topic info -v`
//! prints it ("Topic type hash"). Without it the CLI shows "INVALID".
//!
//! The hash is SHA-256 over the JSON of the type's description (`type_description_interfaces`:
//! the type's fields, then every type it refers to, sorted by name), without default values,
//! with `", "` and `": "` separators, exactly as `rosidl_generator_type_description` writes it.
//! The description is read from the `.msg` text of each [`RosMessageType`], so the hash and the
//! interface package built from `msgs/` by rosidl cannot disagree (a test compares them).

use crate::msg::RosMessageType;

/// `type_description_interfaces/msg/FieldType` ids.
fn primitive_id(t: &str) -> Option<u8> {
    Some(match t {
        "int8" => 2,
        "uint8" => 3,
        "int16" => 4,
        "uint16" => 5,
        "int32" => 6,
        "uint32" => 7,
        "int64" => 8,
        "uint64" => 9,
        "float32" => 10,
        "float64" => 11,
        "char" => 13,
        "bool" => 15,
        "byte" => 16,
        "string" => 17,
        "wstring" => 18,
        _ => return None,
    })
}

const NESTED: u8 = 1;
const BOUNDED_STRING: u8 = 21;
const BOUNDED_WSTRING: u8 = 22;
/// Added to an element type's id: `T[N]`, `T[<=N]`, `T[]`.
const ARRAY: u8 = 48;
const BOUNDED_SEQUENCE: u8 = 96;
const UNBOUNDED_SEQUENCE: u8 = 144;

/// One field of a type description.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    pub name: String,
    pub type_id: u8,
    pub capacity: u64,
    pub string_capacity: u64,
    /// `pkg/msg/Name` of a nested type, else empty.
    pub nested_type_name: String,
}

/// The fields of a `.msg` text; `own_package` resolves nested types written without one.
pub fn parse_fields(definition: &str, own_package: &str) -> Result<Vec<Field>, String> {
    let mut fields = Vec::new();
    for (i, raw) in definition.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut words = line.split_whitespace();
        let (Some(ty), Some(name)) = (words.next(), words.next()) else {
            return Err(format!("line {}: expected TYPE NAME, got '{line}'", i + 1));
        };
        if name.contains('=') || words.clone().next() == Some("=") {
            continue; // a constant: not a field
        }
        let (elem, suffix) = match ty.find('[') {
            Some(p) => (&ty[..p], Some(&ty[p..])),
            None => (ty, None),
        };
        let (mut type_id, string_capacity, nested_type_name) = if let Some((base, cap)) = elem.split_once("<=") {
            let cap: u64 = cap
                .parse()
                .map_err(|_| format!("line {}: bad string bound in '{ty}'", i + 1))?;
            let id = match base {
                "string" => BOUNDED_STRING,
                "wstring" => BOUNDED_WSTRING,
                _ => return Err(format!("line {}: only strings take a bound, got '{ty}'", i + 1)),
            };
            (id, cap, String::new())
        } else if let Some(id) = primitive_id(elem) {
            (id, 0, String::new())
        } else {
            let (pkg, name) = elem.split_once('/').unwrap_or((own_package, elem));
            (NESTED, 0, format!("{pkg}/msg/{name}"))
        };
        let capacity = match suffix {
            None => 0,
            Some("[]") => {
                type_id += UNBOUNDED_SEQUENCE;
                0
            }
            Some(s) => {
                let inner = s.trim_start_matches('[').trim_end_matches(']');
                let (bounded, n) = match inner.strip_prefix("<=") {
                    Some(n) => (true, n),
                    None => (false, inner),
                };
                let n: u64 = n
                    .parse()
                    .map_err(|_| format!("line {}: bad array size in '{ty}'", i + 1))?;
                type_id += if bounded { BOUNDED_SEQUENCE } else { ARRAY };
                n
            }
        };
        fields.push(Field {
            name: name.to_string(),
            type_id,
            capacity,
            string_capacity,
            nested_type_name,
        });
    }
    Ok(fields)
}

fn json_str(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

fn individual_json(type_name: &str, fields: &[Field]) -> String {
    let fields: Vec<String> = fields
        .iter()
        .map(|f| {
            format!(
                "{{\"name\": {}, \"type\": {{\"type_id\": {}, \"capacity\": {}, \"string_capacity\": {}, \"nested_type_name\": {}}}}}",
                json_str(&f.name),
                f.type_id,
                f.capacity,
                f.string_capacity,
                json_str(&f.nested_type_name)
            )
        })
        .collect();
    format!(
        "{{\"type_name\": {}, \"fields\": [{}]}}",
        json_str(type_name),
        fields.join(", ")
    )
}

/// `pkg/Name` (a dependency's name) as `pkg/msg/Name`.
fn full_name(dep: &str) -> String {
    match dep.split_once('/') {
        Some((pkg, name)) if !name.contains('/') => format!("{pkg}/msg/{name}"),
        _ => dep.to_string(),
    }
}

/// The hashed JSON of `M`'s type description.
pub fn hashable_json<M: RosMessageType>() -> Result<String, String> {
    let main = individual_json(&M::ros_type(), &parse_fields(M::DEFINITION, M::PACKAGE)?);
    let mut refs: Vec<(String, String)> = Vec::new();
    for (name, def) in M::DEPENDENCIES {
        let full = full_name(name);
        let pkg = full.split('/').next().unwrap_or("");
        refs.push((full.clone(), individual_json(&full, &parse_fields(def, pkg)?)));
    }
    refs.sort();
    let refs: Vec<String> = refs.into_iter().map(|(_, j)| j).collect();
    Ok(format!(
        "{{\"type_description\": {main}, \"referenced_type_descriptions\": [{}]}}",
        refs.join(", ")
    ))
}

/// `RIHS01_<sha256 hex>` of `M`.
pub fn rihs01<M: RosMessageType>() -> Result<String, String> {
    let json = hashable_json::<M>()?;
    let digest = ring::digest::digest(&ring::digest::SHA256, json.as_bytes());
    let hex: String = digest.as_ref().iter().map(|b| format!("{b:02x}")).collect();
    Ok(format!("RIHS01_{hex}"))
}

/// What rmw puts in an endpoint's USER_DATA: `typehash=RIHS01_<hex>;`.
pub fn user_data<M: RosMessageType>() -> Result<Vec<u8>, String> {
    Ok(format!("typehash={};", rihs01::<M>()?).into_bytes())
}

/// Makes every endpoint of `M` that this process creates from now on announce its type hash
/// (RustDDS patch: `set_type_user_data`).
pub fn announce<M: RosMessageType>() -> Result<(), String> {
    let ud = user_data::<M>().map_err(|e| format!("{}: {e}", M::ros_type()))?;
    ros2_client::dds::rustdds::discovery::set_type_user_data(&M::dds_type(), &ud);
    Ok(())
}

/// [`announce`] for every message type of the project.
pub fn announce_all() -> Result<(), String> {
    use crate::msg::{AgentState, Clock, Control, ControllerState};
    announce::<AgentState>()?;
    announce::<Control>()?;
    announce::<ControllerState>()?;
    announce::<Clock>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{AgentState, Clock, Control, ControllerState};

    #[test]
    fn fields_of_the_msg_texts() {
        let f = parse_fields("# c\nbuiltin_interfaces/Time stamp\nfloat64[] x # state\nuint32[3] a\nstring<=5 s\nint8[<=4] b\nint32 K=3\n", "p").unwrap();
        let ids: Vec<(&str, u8, u64, u64, &str)> = f
            .iter()
            .map(|f| {
                (
                    f.name.as_str(),
                    f.type_id,
                    f.capacity,
                    f.string_capacity,
                    f.nested_type_name.as_str(),
                )
            })
            .collect();
        assert_eq!(
            ids,
            [
                ("stamp", 1, 0, 0, "builtin_interfaces/msg/Time"),
                ("x", 155, 0, 0, ""),
                ("a", 55, 3, 0, ""),
                ("s", 21, 0, 5, ""),
                ("b", 98, 4, 0, ""),
            ]
        );
        assert!(parse_fields("float64", "p").unwrap_err().contains("line 1"));
    }

    /// The hashes rosidl computed for msgs/ (Kilted, rosidl_generator_type_description 4.9.5;
    /// share/mas_msgs/msg/*.json) and rosgraph_msgs/msg/Clock. tests/ros2 checks them against
    /// the interface package it builds, too.
    #[test]
    fn hashes_equal_rosidl() {
        assert_eq!(
            rihs01::<AgentState>().unwrap(),
            "RIHS01_a85b47beaa092c0a6cc9768b720219d94b71fec3352b12b9e56bfc389ab0435c"
        );
        assert_eq!(
            rihs01::<Control>().unwrap(),
            "RIHS01_158df9637da0268604f24075ae0326d9ffcf0e069c290e0be9ce7d465b220019"
        );
        assert_eq!(
            rihs01::<ControllerState>().unwrap(),
            "RIHS01_766b4bb82c890269bca5855f2194987375b6e6d8f1e460fae6e5e9199374854f"
        );
        assert_eq!(
            rihs01::<Clock>().unwrap(),
            "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564"
        );
        assert_eq!(
            String::from_utf8(user_data::<Control>().unwrap()).unwrap(),
            "typehash=RIHS01_158df9637da0268604f24075ae0326d9ffcf0e069c290e0be9ce7d465b220019;"
        );
    }
}
