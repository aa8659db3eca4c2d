//! DDS Security without a run: keystore.sh's keystore (SROS2's layout, signed documents), each
//! node's permissions as its own stack checks them, and what a node does with a missing or bad
//! enclave under Enforce and Permissive. Each test on its own ROS_DOMAIN_ID; every process
//! spawned is killed at the end.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use systest::*;

const BASE: u32 = 200;

#[test]
fn a_valid_identity_without_the_permission_cannot_create_the_writer() {
    // docs/src/security.md: each node publishes only what its permissions allow, checked by its
    // own stack when it creates the endpoint. Only follower 2 may write /follower_2/state: the
    // recorder (subscribes only), the plant (measurements and /clock), the leader
    // (/leader/state) and follower 1 (its own topics) are refused.
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let ks = tmp.path().join("keystore");
    keystore(&ks, d, &[]);
    let forge_with = |enclave: &str| {
        Command::new(bin("dds_forger"))
            .arg("--enclave")
            .arg(ks.join("enclaves").join(enclave))
            .args(["--seconds", "0.5"])
            .env("ROS_DOMAIN_ID", d.to_string())
            .output()
            .unwrap()
    };
    for enclave in ["recorder", "plant", "leader", "follower_1"] {
        let o = forge_with(enclave);
        let text = String::from_utf8_lossy(&o.stdout);
        assert_eq!(
            o.status.code(),
            Some(3),
            "{enclave}: {text}{}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(
            text.contains("not allowed by security") && text.contains("rt/follower_2/state"),
            "{enclave}: {text}"
        );
    }
    // the one it belongs to creates it (and its reader of /follower_2/measurement)
    let o = forge_with("follower_2");
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(0),
        "follower_2: {text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let r: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
    assert!(r["published"].as_u64().unwrap() > 0, "follower_2: {r}");
}

/// A follower started by hand with the security variables; its exit status and stderr.
fn follower_with(env: &[(&str, &str)], enclave: &str, d: u32, tmp: &Path) -> (Option<i32>, String) {
    let sc = tmp.join("scenario.toml");
    if !sc.exists() {
        resolve(&[], &sc);
    }
    let mut cmd = Command::new(bin("follower"));
    cmd.arg("--scenario")
        .arg(&sc)
        .args(["--index", "2", "--ros-args", "--enclave", enclave])
        .env("ROS_DOMAIN_ID", d.to_string())
        .env_remove("ROS_SECURITY_ENCLAVE_OVERRIDE")
        .envs(env.iter().copied());
    let o = cmd.output().unwrap();
    (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
}

#[test]
fn enforce_refuses_to_start_without_a_valid_enclave_naming_the_file() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let ks = tmp.path().join("keystore");
    keystore(&ks, d, &[]);
    let k = ks.to_str().unwrap();
    let enforce = [
        ("ROS_SECURITY_ENABLE", "true"),
        ("ROS_SECURITY_STRATEGY", "Enforce"),
        ("ROS_SECURITY_KEYSTORE", k),
    ];
    // no such enclave
    let (code, err) = follower_with(&enforce, "/follower_9", d, tmp.path());
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains(&format!("enclave directory {k}/enclaves/follower_9 does not exist")),
        "{err}"
    );
    // a missing file
    let broken = tmp.path().join("broken");
    let cp = Command::new("cp").arg("-a").arg(&ks).arg(&broken).status().unwrap();
    assert!(cp.success());
    let b = broken.to_str().unwrap();
    std::fs::remove_file(broken.join("enclaves/follower_2/key.pem")).unwrap();
    let env = [enforce[0], enforce[1], ("ROS_SECURITY_KEYSTORE", b)];
    let (code, err) = follower_with(&env, "/follower_2", d, tmp.path());
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains(&format!("enclave file {b}/enclaves/follower_2/key.pem cannot be read")),
        "{err}"
    );
    // a tampered permissions.p7s: the signed text allows another domain
    let p = broken.join("enclaves/follower_3/permissions.p7s");
    let text = std::fs::read_to_string(&p).unwrap();
    let tampered = text.replace(&format!("<id>{d}</id>"), &format!("<id>{}</id>", d + 1));
    assert_ne!(text, tampered);
    std::fs::write(&p, tampered).unwrap();
    let (code, err) = follower_with(&env, "/follower_3", d, tmp.path());
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains(&format!("the enclave {b}/enclaves/follower_3 was refused")),
        "{err}"
    );
    // no keystore at all
    let (code, err) = follower_with(&enforce[..2], "/follower_2", d, tmp.path());
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("ROS_SECURITY_KEYSTORE is not set"), "{err}");
}

#[test]
fn permissive_without_an_enclave_runs_unsecured_and_says_so() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let sc = tmp.path().join("scenario.toml");
    resolve(&[], &sc);
    let log = tmp.path().join("follower.log");
    let mut cmd = Command::new(bin("follower"));
    cmd.arg("--scenario")
        .arg(&sc)
        .args(["--index", "2", "--ros-args", "--enclave", "/follower_2"])
        .env("ROS_SECURITY_ENABLE", "true")
        .env("ROS_SECURITY_STRATEGY", "Permissive")
        .env("ROS_SECURITY_KEYSTORE", tmp.path().join("nowhere"))
        .stderr(Stdio::from(std::fs::File::create(&log).unwrap()));
    let mut g = Group::spawn("follower", cmd, d);
    let start = Instant::now();
    let text = loop {
        let t = std::fs::read_to_string(&log).unwrap_or_default();
        if t.contains("joined the DDS domain") || start.elapsed() > Duration::from_secs(20) {
            break t;
        }
        assert!(g.child.try_wait().unwrap().is_none(), "the follower exited:\n{t}");
        std::thread::sleep(Duration::from_millis(20));
    };
    g.kill();
    assert!(text.contains("running WITHOUT DDS Security"), "{text}");
    assert!(text.contains("nowhere/enclaves/follower_2 does not exist"), "{text}");
    assert!(text.contains("joined the DDS domain"), "{text}");
}

#[test]
fn the_keystore_has_sros2s_layout_and_verifiable_signatures() {
    let d = domain(BASE);
    let tmp = systest::tempdir();
    let ks = tmp.path().join("ks");
    keystore(&ks, d, &["--encrypt"]);
    for f in [
        "public/ca.cert.pem",
        "public/identity_ca.cert.pem",
        "public/permissions_ca.cert.pem",
        "private/ca.key.pem",
        "enclaves/governance.xml",
        "enclaves/governance.p7s",
    ] {
        assert!(ks.join(f).is_file(), "{f}");
    }
    let g = std::fs::read_to_string(ks.join("enclaves/governance.xml")).unwrap();
    assert!(
        g.contains("<data_protection_kind>ENCRYPT</data_protection_kind>"),
        "{g}"
    );
    assert!(g.contains("<allow_unauthenticated_participants>false"), "{g}");
    assert!(g.contains(&format!("<id>{d}</id>")), "{g}");
    let ca = ks.join("public/permissions_ca.cert.pem");
    for node in PAPER_NODES {
        let e = ks.join("enclaves").join(node);
        for f in mas_node::security::ENCLAVE_FILES.iter().chain(&["permissions.xml"]) {
            assert!(e.join(f).is_file(), "{node}/{f}");
        }
        for doc in ["permissions.p7s", "governance.p7s"] {
            let o = openssl(&[
                "smime",
                "-verify",
                "-in",
                e.join(doc).to_str().unwrap(),
                "-CAfile",
                ca.to_str().unwrap(),
                "-out",
                "/dev/null",
            ]);
            assert!(
                o.status.success(),
                "{node}/{doc}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        let o = openssl(&[
            "x509",
            "-noout",
            "-subject",
            "-in",
            e.join("cert.pem").to_str().unwrap(),
        ]);
        let subject = String::from_utf8_lossy(&o.stdout);
        assert!(subject.contains(&format!("CN = /{node}")), "{node}: {subject}");
        let o = openssl(&[
            "verify",
            "-CAfile",
            ks.join("public/identity_ca.cert.pem").to_str().unwrap(),
            e.join("cert.pem").to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{node}: {}", String::from_utf8_lossy(&o.stdout));
    }
    // follower 3 hears follower 2 only: exactly its topics, and the plumbing
    let p = std::fs::read_to_string(ks.join("enclaves/follower_3/permissions.xml")).unwrap();
    let topics: Vec<&str> = p
        .split("<topic>")
        .skip(1)
        .map(|t| t.split('<').next().unwrap())
        .collect();
    assert_eq!(
        topics,
        [
            "ros_discovery_info",
            "rt/rosout",
            "rt/parameter_events",
            "rr/follower_3/*Reply",
            "rt/follower_3/state",
            "rt/follower_3/control",
            "rt/follower_3/controller_state",
            "ros_discovery_info",
            "rt/clock",
            "rq/follower_3/*Request",
            "rt/follower_3/measurement",
            "rt/follower_2/state",
        ]
    );
    // a second call keeps the CA and the keys, and signs again
    let key = std::fs::read(ks.join("enclaves/plant/key.pem")).unwrap();
    let ca_before = std::fs::read(ks.join("public/ca.cert.pem")).unwrap();
    keystore(&ks, d, &[]);
    assert_eq!(std::fs::read(ks.join("enclaves/plant/key.pem")).unwrap(), key);
    assert_eq!(std::fs::read(ks.join("public/ca.cert.pem")).unwrap(), ca_before);
    let g = std::fs::read_to_string(ks.join("enclaves/governance.xml")).unwrap();
    assert!(g.contains("<data_protection_kind>SIGN</data_protection_kind>"), "{g}");
}
