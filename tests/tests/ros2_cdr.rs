//! Our CDR bytes equal what rosidl generates from msgs/msg/*.msg (rclpy's serialize_message),
//! and both sides decode each other's bytes: several messages, empty and long arrays,
//! extreme values.

use mas_msgs::cdr::{from_cdr_bytes, to_cdr_bytes};
use mas_msgs::{AgentState, Clock, Control, ControllerState, Time};
use serde_json::{json, Value};
use systest::*;

fn f(v: f64) -> Value {
    if v.is_nan() {
        json!("nan")
    } else if v.is_infinite() {
        json!(if v > 0.0 { "inf" } else { "-inf" })
    } else {
        json!(v)
    }
}

fn fs(v: &[f64]) -> Value {
    Value::Array(v.iter().map(|x| f(*x)).collect())
}

fn t(s: &Time) -> Value {
    json!({"sec": s.sec, "nanosec": s.nanosec})
}

enum Case {
    A(AgentState),
    C(Control),
    Cs(ControllerState),
    K(Clock),
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn same(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()))
}

#[test]
fn cdr_bytes_match_rosidl_both_ways() {
    let extremes = [
        f64::MAX,
        f64::MIN,
        f64::MIN_POSITIVE,
        5e-324,
        -0.0,
        0.0,
        1e300,
        -1e-300,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    let long: Vec<f64> = (0..1000).map(|i| (i as f64 * 0.37).sin() * 1e3).collect();
    let stamp = Time {
        sec: 12,
        nanosec: 345_678_901,
    };
    let cases: Vec<(&str, Case)> = vec![
        (
            "agent_state_empty",
            Case::A(AgentState {
                stamp: Time::ZERO,
                step: 0,
                agent: 0,
                x: vec![],
            }),
        ),
        (
            "agent_state_paper",
            Case::A(AgentState {
                stamp,
                step: 12_345,
                agent: 3,
                x: vec![-1.2, 1.0],
            }),
        ),
        (
            "agent_state_long",
            Case::A(AgentState {
                stamp,
                step: u64::MAX,
                agent: u32::MAX,
                x: long.clone(),
            }),
        ),
        (
            "agent_state_extremes",
            Case::A(AgentState {
                stamp: Time {
                    sec: i32::MAX,
                    nanosec: 999_999_999,
                },
                step: 1,
                agent: 1,
                x: extremes.to_vec(),
            }),
        ),
        (
            "agent_state_negative_sec",
            Case::A(AgentState {
                stamp: Time { sec: -5, nanosec: 1 },
                step: 2,
                agent: 2,
                x: vec![0.5],
            }),
        ),
        (
            "control_basic",
            Case::C(Control {
                stamp,
                step: 7,
                agent: 2,
                u: -1391.861747847196,
            }),
        ),
        (
            "control_nan",
            Case::C(Control {
                stamp: Time::ZERO,
                step: 0,
                agent: 4,
                u: f64::NAN,
            }),
        ),
        (
            "control_max",
            Case::C(Control {
                stamp: Time::ZERO,
                step: 1 << 40,
                agent: 1,
                u: f64::MAX,
            }),
        ),
        (
            "controller_state_empty",
            Case::Cs(ControllerState {
                stamp: Time::ZERO,
                step: 0,
                agent: 1,
                z: vec![],
                alpha: vec![],
                zeta: vec![],
                chi_hat: vec![],
                u: 0.0,
                active_links: vec![],
                dropped_links: vec![],
                deadline_misses: 0,
            }),
        ),
        (
            "controller_state_paper",
            Case::Cs(ControllerState {
                stamp,
                step: 239,
                agent: 4,
                z: vec![-2.4, 55.7178904796803],
                alpha: vec![-56.3178904796803],
                zeta: vec![-56.3178904796803],
                chi_hat: vec![0.0, 0.0034735393653896962],
                u: -1391.861747847196,
                active_links: vec![3],
                dropped_links: vec![],
                deadline_misses: 0,
            }),
        ),
        (
            "controller_state_long",
            Case::Cs(ControllerState {
                stamp,
                step: 9,
                agent: 16,
                z: long[..300].to_vec(),
                alpha: extremes.to_vec(),
                zeta: vec![1.0],
                chi_hat: long[300..].to_vec(),
                u: f64::NEG_INFINITY,
                active_links: (0..200).collect(),
                dropped_links: vec![0, 7, u32::MAX],
                deadline_misses: u64::MAX,
            }),
        ),
        ("clock_zero", Case::K(Clock { clock: Time::ZERO })),
        (
            "clock_late",
            Case::K(Clock {
                clock: Time {
                    sec: 86_400,
                    nanosec: 1,
                },
            }),
        ),
    ];
    let mut json_cases = Vec::new();
    for (name, c) in &cases {
        let (ty, fields, bytes) = match c {
            Case::A(m) => (
                "AgentState",
                json!({"stamp": t(&m.stamp), "step": m.step, "agent": m.agent, "x": fs(&m.x)}),
                to_cdr_bytes(m),
            ),
            Case::C(m) => (
                "Control",
                json!({"stamp": t(&m.stamp), "step": m.step, "agent": m.agent, "u": f(m.u)}),
                to_cdr_bytes(m),
            ),
            Case::Cs(m) => (
                "ControllerState",
                json!({"stamp": t(&m.stamp), "step": m.step, "agent": m.agent, "z": fs(&m.z), "alpha": fs(&m.alpha),
                       "zeta": fs(&m.zeta), "chi_hat": fs(&m.chi_hat), "u": f(m.u), "active_links": m.active_links,
                       "dropped_links": m.dropped_links, "deadline_misses": m.deadline_misses}),
                to_cdr_bytes(m),
            ),
            Case::K(m) => ("Clock", json!({"clock": t(&m.clock)}), to_cdr_bytes(m)),
        };
        json_cases.push(json!({"name": name, "type": ty, "fields": fields, "hex": hex(&bytes.unwrap())}));
    }
    let tmp = systest::tempdir();
    let cases_path = tmp.path().join("cases.json");
    let dump = tmp.path().join("rosidl.json");
    std::fs::write(&cases_path, serde_json::to_string_pretty(&json_cases).unwrap()).unwrap();
    let o = ros2_python(&[
        &ros2_script("cdr_check.py"),
        "--dump",
        dump.to_str().unwrap(),
        cases_path.to_str().unwrap(),
    ])
    .output()
    .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "rosidl disagrees:\n{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(out.contains(&format!("{} passed, 0 failed", cases.len())), "{out}");
    // the other direction: rosidl's own bytes decode to the same message on our side
    let rosidl: serde_json::Map<String, Value> =
        serde_json::from_str(&std::fs::read_to_string(&dump).unwrap()).unwrap();
    for (name, c) in &cases {
        let b = unhex(rosidl[*name].as_str().unwrap());
        match c {
            Case::A(m) => {
                let d: AgentState = from_cdr_bytes(&b).unwrap();
                assert!(
                    d.stamp == m.stamp && d.step == m.step && d.agent == m.agent && same(&d.x, &m.x),
                    "{name}"
                );
            }
            Case::C(m) => {
                let d: Control = from_cdr_bytes(&b).unwrap();
                assert!(
                    d.stamp == m.stamp && d.step == m.step && d.agent == m.agent && same(&[d.u], &[m.u]),
                    "{name}"
                );
            }
            Case::Cs(m) => {
                let d: ControllerState = from_cdr_bytes(&b).unwrap();
                assert!(
                    same(&d.z, &m.z)
                        && same(&d.alpha, &m.alpha)
                        && same(&d.zeta, &m.zeta)
                        && same(&d.chi_hat, &m.chi_hat),
                    "{name}"
                );
                assert!(
                    same(&[d.u], &[m.u]) && d.active_links == m.active_links && d.dropped_links == m.dropped_links,
                    "{name}"
                );
                assert!(
                    d.deadline_misses == m.deadline_misses && d.step == m.step && d.stamp == m.stamp,
                    "{name}"
                );
            }
            Case::K(m) => {
                let d: Clock = from_cdr_bytes(&b).unwrap();
                assert_eq!(d, *m, "{name}");
            }
        }
    }
}
