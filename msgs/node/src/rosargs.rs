//! ROS 2 command-line conventions for our binaries: everything between `--ros-args` and `--`
//! (or the end) is ROS's, the rest the program's. Understood: `-r/--remap __node:=NAME`,
//! `-r __ns:=/NS`, `-p/--param NAME:=VALUE`, `--log-level LEVEL`, `-e/--enclave PATH` (DDS Security, [`crate::security`]),
//! `--params-file FILE` (flat `NAME: VALUE` lines under `/**:` or the node's name and
//! `ros__parameters:`). A ROS 2 launch file can start our nodes like any other.

use ros2_client::ParameterValue;
use std::fmt;

/// What the ROS arguments asked for.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RosArgs {
    pub node_name: Option<String>,
    pub namespace: Option<String>,
    pub params: Vec<(String, ParameterValue)>,
    pub log_level: Option<String>,
    /// Topic remaps `from:=to` (applied to our absolute topic names).
    pub remaps: Vec<(String, String)>,
    /// `--enclave PATH`: the security enclave (absolute, e.g. `/follower_1`).
    pub enclave: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RosArgsError(pub String);

impl fmt::Display for RosArgsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "--ros-args: {}", self.0)
    }
}

impl std::error::Error for RosArgsError {}

/// Splits `argv` (program name first) into the program's own arguments and the ROS ones.
pub fn split(argv: impl IntoIterator<Item = String>) -> Result<(Vec<String>, RosArgs), RosArgsError> {
    let mut own = Vec::new();
    let mut ros = RosArgs::default();
    let mut it = argv.into_iter().peekable();
    while let Some(a) = it.next() {
        if a != "--ros-args" {
            own.push(a);
            continue;
        }
        while let Some(r) = it.next() {
            let mut value = |flag: &str| it.next().ok_or_else(|| RosArgsError(format!("{flag} needs a value")));
            match r.as_str() {
                "--" => break,
                "--ros-args" => {}
                "-r" | "--remap" => {
                    let v = value(&r)?;
                    let (from, to) = v
                        .split_once(":=")
                        .ok_or_else(|| RosArgsError(format!("{r} {v}: expected FROM:=TO, e.g. __node:=follower_1")))?;
                    // a node-specific remap `node:from:=to` applies to every node we start
                    let from = from.rsplit_once(':').map_or(from, |(_, f)| f);
                    match from {
                        "__node" | "__name" => ros.node_name = Some(valid_name(to, "__node")?.to_string()),
                        "__ns" => ros.namespace = Some(valid_namespace(to)?),
                        _ => ros.remaps.push((from.to_string(), to.to_string())),
                    }
                }
                "-p" | "--param" => {
                    let v = value(&r)?;
                    let (name, val) = v.split_once(":=").ok_or_else(|| {
                        RosArgsError(format!("{r} {v}: expected NAME:=VALUE, e.g. dropped_links:=[2]"))
                    })?;
                    let name = name.rsplit_once(':').map_or(name, |(_, n)| n);
                    ros.params.push((name.to_string(), parse_value(val)));
                }
                "--params-file" => {
                    let path = value(&r)?;
                    let text = std::fs::read_to_string(&path)
                        .map_err(|e| RosArgsError(format!("--params-file {path}: {e}")))?;
                    ros.params.extend(
                        parse_params_file(&text).map_err(|e| RosArgsError(format!("--params-file {path}: {e}")))?,
                    );
                }
                "--log-level" => ros.log_level = Some(log_level(&value(&r)?)?),
                "-e" | "--enclave" => {
                    let v = value(&r)?;
                    if !v.starts_with('/') {
                        return Err(RosArgsError(format!(
                            "{r} {v}: an enclave is an absolute path, e.g. /follower_1"
                        )));
                    }
                    ros.enclave = Some(v);
                }
                "--log-config-file" => {
                    value(&r)?;
                }
                "--disable-rosout-logs"
                | "--enable-rosout-logs"
                | "--disable-stdout-logs"
                | "--enable-stdout-logs"
                | "--disable-external-lib-logs"
                | "--enable-external-lib-logs" => {}
                other => {
                    return Err(RosArgsError(format!(
                    "unknown ROS argument '{other}' (understood: -r/--remap, -p/--param, --params-file, --log-level, -e/--enclave)"
                )))
                }
            }
        }
    }
    Ok((own, ros))
}

/// `--log-level LEVEL` as a tracing level: ROS's debug, info, warn, error, fatal (fatal is
/// tracing's error), any case.
fn log_level(v: &str) -> Result<String, RosArgsError> {
    match v.to_ascii_lowercase().as_str() {
        l @ ("debug" | "info" | "warn" | "error") => Ok(l.to_string()),
        "fatal" => Ok("error".to_string()),
        _ => Err(RosArgsError(format!(
            "--log-level {v}: expected debug, info, warn, error or fatal"
        ))),
    }
}

fn valid_name<'a>(s: &'a str, what: &str) -> Result<&'a str, RosArgsError> {
    let ok = !s.is_empty()
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !s.starts_with(|c: char| c.is_ascii_digit());
    if ok {
        Ok(s)
    } else {
        Err(RosArgsError(format!(
            "{what}:={s}: a node name is letters, digits and '_', not starting with a digit"
        )))
    }
}

fn valid_namespace(s: &str) -> Result<String, RosArgsError> {
    let ns = if s.starts_with('/') {
        s.to_string()
    } else {
        format!("/{s}")
    };
    let ns = ns.trim_end_matches('/').to_string();
    for part in ns.split('/').skip(1) {
        valid_name(part, "__ns")
            .map_err(|_| RosArgsError(format!("__ns:={s}: namespace parts are letters, digits and '_'")))?;
    }
    Ok(ns)
}

/// A parameter value as ROS writes it on the command line (YAML scalars and flat lists).
pub fn parse_value(v: &str) -> ParameterValue {
    let v = v.trim();
    if let Some(inner) = v.strip_prefix('[').and_then(|s| s.strip_suffix(']')) {
        let items: Vec<&str> = inner.split(',').map(str::trim).filter(|s| !s.is_empty()).collect();
        if items.is_empty() {
            return ParameterValue::IntegerArray(vec![]);
        }
        if let Ok(ints) = items.iter().map(|s| s.parse::<i64>()).collect::<Result<Vec<_>, _>>() {
            return ParameterValue::IntegerArray(ints);
        }
        if let Ok(fs) = items.iter().map(|s| s.parse::<f64>()).collect::<Result<Vec<_>, _>>() {
            return ParameterValue::DoubleArray(fs);
        }
        if let Ok(bs) = items
            .iter()
            .map(|s| parse_bool(s).ok_or(()))
            .collect::<Result<Vec<_>, _>>()
        {
            return ParameterValue::BooleanArray(bs);
        }
        return ParameterValue::StringArray(items.iter().map(|s| unquote(s).to_string()).collect());
    }
    if let Some(b) = parse_bool(v) {
        return ParameterValue::Boolean(b);
    }
    if let Ok(i) = v.parse::<i64>() {
        return ParameterValue::Integer(i);
    }
    if let Ok(f) = v.parse::<f64>() {
        return ParameterValue::Double(f);
    }
    ParameterValue::String(unquote(v).to_string())
}

fn parse_bool(s: &str) -> Option<bool> {
    match s {
        "true" | "True" | "TRUE" => Some(true),
        "false" | "False" | "FALSE" => Some(false),
        _ => None,
    }
}

fn unquote(s: &str) -> &str {
    s.strip_prefix('"')
        .and_then(|t| t.strip_suffix('"'))
        .or_else(|| s.strip_prefix('\'').and_then(|t| t.strip_suffix('\'')))
        .unwrap_or(s)
}

/// The flat subset of the ROS 2 parameter-file YAML: `name: value` lines below
/// `ros__parameters:` (any node key, e.g. `/**:`).
pub fn parse_params_file(text: &str) -> Result<Vec<(String, ParameterValue)>, String> {
    let mut out = Vec::new();
    let mut inside = false;
    for (i, line) in text.lines().enumerate() {
        let t = line.split('#').next().unwrap_or("").trim_end();
        if t.trim().is_empty() {
            continue;
        }
        if t.trim() == "ros__parameters:" {
            inside = true;
            continue;
        }
        if !line.starts_with(' ') && !line.starts_with('\t') {
            inside = false;
            continue;
        }
        if !inside {
            continue;
        }
        let (k, v) = t
            .trim()
            .split_once(':')
            .ok_or_else(|| format!("line {}: expected NAME: VALUE", i + 1))?;
        if v.trim().is_empty() {
            return Err(format!(
                "line {}: nested parameter tables are not supported ({})",
                i + 1,
                k.trim()
            ));
        }
        out.push((k.trim().to_string(), parse_value(v)));
    }
    Ok(out)
}

/// [`split`] of this process's arguments; on a bad ROS argument prints it and exits with
/// status 2 (the convention of every binary here).
pub fn from_env_or_exit() -> (Vec<String>, RosArgs) {
    split(std::env::args()).unwrap_or_else(|e| {
        eprintln!("error: {e}");
        std::process::exit(2)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> Vec<String> {
        s.split_whitespace().map(String::from).collect()
    }

    #[test]
    fn splits_and_parses() {
        let (own, ros) = split(args(
            "follower --scenario s.toml --ros-args -r __node:=f1 -r __ns:=/fleet -p dropped_links:=[2] -p T:=3.0 -p link_policy:=disconnect --log-level debug -- --index 1",
        ))
        .unwrap();
        assert_eq!(own, args("follower --scenario s.toml --index 1"));
        assert_eq!(ros.node_name.as_deref(), Some("f1"));
        assert_eq!(ros.namespace.as_deref(), Some("/fleet"));
        assert_eq!(ros.log_level.as_deref(), Some("debug"));
        assert_eq!(
            ros.params,
            vec![
                ("dropped_links".into(), ParameterValue::IntegerArray(vec![2])),
                ("T".into(), ParameterValue::Double(3.0)),
                ("link_policy".into(), ParameterValue::String("disconnect".into())),
            ]
        );
    }

    #[test]
    fn values() {
        assert_eq!(parse_value("[]"), ParameterValue::IntegerArray(vec![]));
        assert_eq!(parse_value("[0.1, 2]"), ParameterValue::DoubleArray(vec![0.1, 2.0]));
        assert_eq!(parse_value("true"), ParameterValue::Boolean(true));
        assert_eq!(parse_value("\"8/121\""), ParameterValue::String("8/121".into()));
        assert_eq!(parse_value("8/121"), ParameterValue::String("8/121".into()));
        assert_eq!(parse_value("7"), ParameterValue::Integer(7));
    }

    #[test]
    fn errors_name_the_argument() {
        assert_eq!(
            split(args("x --ros-args -p nope")).unwrap_err().to_string(),
            "--ros-args: -p nope: expected NAME:=VALUE, e.g. dropped_links:=[2]"
        );
        assert_eq!(
            split(args("x --ros-args -r __node:=1bad")).unwrap_err().0,
            "__node:=1bad: a node name is letters, digits and '_', not starting with a digit"
        );
        assert!(split(args("x --ros-args --frobnicate"))
            .unwrap_err()
            .0
            .starts_with("unknown ROS argument '--frobnicate'"));
        assert_eq!(split(args("x --ros-args -p")).unwrap_err().0, "-p needs a value");
        assert_eq!(
            split(args("x --ros-args --log-level loud")).unwrap_err().0,
            "--log-level loud: expected debug, info, warn, error or fatal"
        );
        let level = |l: &str| {
            split(args(&format!("x --ros-args --log-level {l}")))
                .unwrap()
                .1
                .log_level
        };
        assert_eq!(level("FATAL").as_deref(), Some("error"));
        assert_eq!(level("Warn").as_deref(), Some("warn"));
    }

    #[test]
    fn params_file() {
        let p = parse_params_file("/**:\n  ros__parameters:\n    T: 2.5\n    dropped_links: [1, 3]\nother:\n  x: 1\n")
            .unwrap();
        assert_eq!(
            p,
            vec![
                ("T".into(), ParameterValue::Double(2.5)),
                ("dropped_links".into(), ParameterValue::IntegerArray(vec![1, 3]))
            ]
        );
    }
}
