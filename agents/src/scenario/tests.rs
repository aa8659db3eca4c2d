use super::*;
use crate::control::law::LawKind;

fn load(sets: &[&str]) -> Result<Scenario, ScenarioError> {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Scenario::load(None, &sets)
}

fn message(sets: &[&str]) -> String {
    load(sets).unwrap_err().to_string()
}

#[test]
fn paper_scenario_resolves() {
    let s = load(&[]).unwrap();
    assert_eq!((s.followers(), s.n, s.steps), (4, 2, 10_000));
    assert_eq!(s.nu, NuFraction { k1: 16, k2: 121 });
    assert_eq!(s.law.kind, LawKind::Proposed);
    assert_eq!(s.graph.b.as_slice(), &[0.0, 1.0, 0.0, 0.0]);
    assert_eq!(s.x0[3], vec![1.4, -0.6]);
    assert_eq!(s.controller_config(2).neighbours, vec![(1, 1.0)]);
}

#[test]
fn set_overrides() {
    let s = load(&[
        "controller.nu=8/121",
        "controller.kind=baseline",
        "timing.dt=1e-4",
        "timing.t_end=20",
    ])
    .unwrap();
    assert_eq!(s.nu.to_string(), "8/121");
    assert_eq!(s.law.kind, LawKind::Baseline);
    assert_eq!((s.dt, s.t_end, s.steps), (1e-4, 20.0, 200_000));
    let s = load(&["initial.x=[[0,0],[1,1],[2,2],[3,3]]"]).unwrap();
    assert_eq!(s.x0[2], vec![2.0, 2.0]);
}

#[test]
fn nu_rules() {
    assert_eq!(
        message(&["controller.nu=3/121"]),
        "scenario paper (built-in): controller.nu: k1 must be even and k2 odd so that 1 ± nu are ratios of odd integers (Section 4), got 3/121"
    );
    assert_eq!(
        message(&["controller.nu=16/120"]),
        "scenario paper (built-in): controller.nu: k1 must be even and k2 odd so that 1 ± nu are ratios of odd integers (Section 4), got 16/120"
    );
    assert!(message(&["controller.nu=2/5"])
        .contains("controller.nu: must lie in (0, 1/e) = (0, 0.367879) (Lemma 2.7), got 2/5 = 0.4"));
    assert!(message(&["controller.nu=0/5"]).contains("controller.nu: k1 and k2 must be positive"));
    assert!(message(&["controller.nu=x/5"]).contains("controller.nu: k1 in \"x/5\" must be a positive integer"));
    assert!(message(&["controller.nu=0.13"]).contains(
        "controller.nu: invalid type: floating point `0.13`, expected a string (write nu as a fraction string"
    ));
    assert!(message(&["controller.nu=abc"]).contains("controller.nu: must be a fraction \"k1/k2\""));
}

#[test]
fn positive_settings() {
    for key in [
        "controller.T",
        "controller.omega",
        "controller.varpi",
        "timing.dt",
        "timing.t_end",
    ] {
        let m = message(&[&format!("{key}=0")]);
        assert!(
            m.ends_with(&format!("{key}: must be a finite number > 0, got 0")),
            "{m}"
        );
        let m = message(&[&format!("{key}=-1.5")]);
        assert!(
            m.ends_with(&format!("{key}: must be a finite number > 0, got -1.5")),
            "{m}"
        );
    }
    assert!(message(&["timing.dt=nan"]).ends_with("timing.dt: must be a finite number > 0, got NaN"));
    assert!(message(&["timing.dt=2.5"])
        .ends_with("timing.dt: must be smaller than the predefined time controller.T = 2, got 2.5"));
    assert!(message(&["timing.dt=0.5", "timing.t_end=0.2"])
        .ends_with("timing.dt: must not exceed timing.t_end = 0.2, got 0.5"));
}

#[test]
fn graph_rules_reach_the_user() {
    assert_eq!(
        message(&["graph.leader=[0,0,0,0]"]),
        "scenario paper (built-in): graph: follower 1 has no directed path from the leader (unreached followers: 1, 2, 3, 4); give some follower b_j > 0 and connect the rest through graph.adjacency"
    );
    assert!(message(&["graph.adjacency=[[1,1,0,0],[0,0,0,0],[0,1,0,0],[0,0,1,0]]"])
        .contains("graph.adjacency[0][0]: self-loop on follower 1"));
    assert!(message(&["graph.adjacency=[[0,-1,0,0],[0,0,0,0],[0,1,0,0],[0,0,1,0]]"])
        .contains("graph.adjacency[0][1]: weights must be finite and >= 0, got -1"));
    assert!(message(&["graph.adjacency=[[0,1,0],[0,0,0],[0,1,0]]"]).contains("graph.leader: must have 3 entries"));
    assert!(message(&["graph.adjacency=[[0,1,0,0],[0,0,0],[0,1,0,0],[0,0,1,0]]"])
        .contains("graph.adjacency[1]: must have 4 entries"));
}

#[test]
fn initial_condition_rules() {
    assert!(message(&["initial.x=[[0,0],[1,1],[2,2]]"])
        .ends_with("initial.x: must have one row per follower (N = 4 from graph.adjacency), got 3 rows"));
    assert!(message(&["initial.x=[[0,0],[1,1,1],[2,2],[3,3]]"])
        .ends_with("initial.x[1]: must have n = 2 entries (plant model paper51 has order 2), got 3"));
    assert!(message(&["initial.x=[[0,0],[1,1],[2,inf],[3,3]]"]).ends_with("initial.x[2][1]: must be finite, got inf"));
    assert!(message(&["initial.chi_hat=-1"]).ends_with("initial.chi_hat: must be finite and >= 0 (Lemma 2.6), got -1"));
}

#[test]
fn unknown_keys_and_types() {
    let m = message(&["controller.gain=3"]);
    assert_eq!(
        m,
        "scenario paper (built-in): controller.gain: unknown field `gain`, expected one of `kind`, `T`, `nu`, `omega`, `varpi`, `k2`, `fuzzy`, `link_policy`"
    );
    let m = message(&["timng.dt=3"]);
    assert!(m.contains("unknown field `timng`"), "{m}");
    let m = message(&["timing.dt=\"fast\""]);
    assert!(
        m.contains("timing.dt: invalid type: string \"fast\", expected f64"),
        "{m}"
    );
    let m = message(&["plant.model=quadrotor"]);
    assert!(m.contains("plant") && m.contains("unknown variant `quadrotor`"), "{m}");
    let m = message(&["plant.gain=3"]);
    assert!(m.contains("unknown field `gain`"), "{m}");
    let m = message(&["timing.dt.x=3"]);
    assert_eq!(m, "--set timing.dt.x=3: timing.dt is not a table, so it has no key x");
    assert_eq!(
        message(&["timing.dt"]),
        "--set timing.dt: expected KEY=VALUE, e.g. controller.nu=8/121"
    );
    let e = Scenario::from_toml("x.toml", "graph = [", &[]).unwrap_err().to_string();
    assert!(e.starts_with("scenario x.toml: TOML parse error at line 1"), "{e}");
    let e = Scenario::from_toml(
        "x.toml",
        &PAPER_TOML.replace("varpi = 100.0", "varpi = 100.0\nvarpy = 1"),
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.starts_with("scenario x.toml: controller.varpy: TOML parse error at line 47"),
        "{e}"
    );
    assert!(e.contains("unknown field `varpy`"), "{e}");
}

#[test]
fn plant_rules() {
    assert!(message(&["plant.c=[1,2]"]).ends_with("plant.c: must have 4 entries, got 2"));
    assert!(message(&["plant.disturbance=[0.25]"]).ends_with("plant.disturbance: must have 2 entries, got 1"));
    let m = message(&["plant.model=chain", "plant.order=1", "plant.disturbance=[]"]);
    assert!(
        m.contains("unknown field `disturbance`") || m.contains("plant.order"),
        "{m}"
    );
    let m = message(&["plant={model=\"chain\", order=1}"]);
    assert!(m.ends_with("plant.order: must be in 2..=8, got 1"), "{m}");
}

#[test]
fn missing_file_is_named() {
    let e = Scenario::load(Some(Path::new("/nonexistent/s.toml")), &[])
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("cannot read scenario /nonexistent/s.toml: "), "{e}");
}

#[test]
fn generated_topologies_are_valid_scenarios_and_random_ones_follow_the_seed() {
    for t in [Topology::Chain, Topology::Ring, Topology::Star, Topology::Random] {
        for (nf, n) in [(1, 2), (6, 3), (12, 4)] {
            let text = generated(t, nf, n, 5, 2.0, leader_share(n));
            let s = Scenario::from_toml("generated", &text, &[])
                .unwrap_or_else(|e| panic!("{t:?} N={nf} n={n}: {e}\n{text}"));
            assert_eq!((s.followers(), s.n), (nf, n), "{t:?}");
        }
    }
    let (a, b) = topology(Topology::Ring, 4, 0);
    assert_eq!(
        (a[0][3], a[1][0], a[3][2], b[0], b[1]),
        (1.0, 1.0, 1.0, 1.0, 0.0),
        "a cycle"
    );
    let (a, _) = topology(Topology::Star, 4, 0);
    assert!(
        (1..4).all(|j| a[j][0] == 1.0 && a[j].iter().sum::<f64>() == 1.0),
        "hub 1"
    );
    assert_eq!(topology(Topology::Random, 8, 7), topology(Topology::Random, 8, 7));
    assert_ne!(topology(Topology::Random, 8, 7), topology(Topology::Random, 8, 8));
    assert_eq!(
        Topology::parse("tree").unwrap_err(),
        "--topology tree: expected chain, ring, star or random"
    );
}

fn switching(edit: &dyn Fn(&mut String)) -> Result<Scenario, ScenarioError> {
    let p = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../launch_scripts/scenarios/switching.toml"
    );
    let mut text = std::fs::read_to_string(p).unwrap();
    edit(&mut text);
    Scenario::from_toml("switching.toml", &text, &[])
}

#[test]
fn a_switching_graph_resolves_to_its_intervals() {
    let s = switching(&|_| {}).unwrap();
    let g = &s.graphs;
    assert_eq!((g.starts.clone(), g.period), (vec![0, 1000, 2000], Some(3000)));
    assert_eq!(g.interval(3500), 0, "the sequence repeats every 3 s");
    // follower 3 hears 2 in the chain, 1 in the star; follower 4 hears the leader in the star
    assert_eq!(g.at(999).in_neighbours(2), vec![(1, 1.0)]);
    assert_eq!(g.at(1000).in_neighbours(2), vec![(0, 1.0)]);
    assert_eq!(g.at(1500).b[3], 1.0);
    assert_eq!(g.sources(3, 999, 1), vec![0, 3], "subscribed a step ahead");
    assert_eq!(s.graph, g.graphs[0]);
}

#[test]
fn switching_rules_name_the_switch_and_the_interval() {
    let e = |edit: &dyn Fn(&mut String)| switching(edit).unwrap_err().to_string();
    // the ring's leader link moved to follower 3: follower 1 is cut off from 2 s to 3 s
    let m = e(&|t| {
        *t = t.replacen(
            "leader = [1, 0, 0, 0, 0, 0]\n\n[leader]",
            "leader = [0, 0, 1, 0, 0, 0]\n\n[leader]",
            1,
        )
    });
    assert!(
        m.starts_with(
            "scenario switching.toml: graph.switch[1]: in the interval from 2 s to 3 s (and again every 3 \
             s): follower 1 has no directed path from the leader (unreached followers: 1)"
        ),
        "{m}"
    );
    let m = e(&|t| *t = t.replacen("at = 2.0", "at = 0.5", 1));
    assert!(
        m.ends_with(
            "graph.switch[1].at: switch times must increase: 0.5 s is not after the previous graph's start 1 s"
        ),
        "{m}"
    );
    let m = e(&|t| *t = t.replacen("at = 2.0", "at = 3.5", 1));
    assert!(
        m.ends_with("graph.switch[1].at: must be before graph.period = 3 s (the sequence repeats from there), got 3.5"),
        "{m}"
    );
    let m = e(&|t| *t = t.replacen("at = 1.0", "at = 1.0005", 1));
    assert!(
        m.ends_with("graph.switch[0].at: must be a whole number of steps of timing.dt = 0.001, got 1.0005"),
        "{m}"
    );
    let m = e(&|t| {
        *t = t.replacen(
            "  [1, 0, 0, 0, 0, 0],\n  [1, 0, 0, 0, 0, 0],\n  [0, 0, 0, 0, 0, 0],",
            "  [1, 0, 0, 0, 0, 0],\n  [1, 0, 0, 0, 0, -1],\n  [0, 0, 0, 0, 0, 0],",
            1,
        )
    });
    assert!(
        m.ends_with("graph.switch[0].adjacency[2][5]: weights must be finite and >= 0, got -1"),
        "{m}"
    );
    let m = e(&|t| *t = t.replacen("period = 3.0", "period = 0", 1));
    assert!(m.ends_with("graph.period: must be a finite number > 0, got 0"), "{m}");
    let m = e(&|t| {
        *t = t.replacen(
            "[[graph.switch]]\n# t in [1, 2)",
            "[[graph.switch]]\nsurprise = 1\n# t in [1, 2)",
            1,
        )
    });
    assert!(m.contains("unknown field `surprise`"), "{m}");
}

#[test]
fn generated_weights_are_normalised_and_every_follower_hears_the_leader() {
    let mut rows = 0;
    for t in [Topology::Chain, Topology::Ring, Topology::Star, Topology::Random] {
        for share in [0.0, leader_share(2), 0.5] {
            let (raw_a, raw_b) = topology(t, 16, 3);
            let (mut a, mut b) = (raw_a.clone(), raw_b.clone());
            weights_for_convergence(&mut a, &mut b, share);
            for j in 0..16 {
                rows += 1;
                let sum: f64 = a[j].iter().sum::<f64>() + b[j];
                assert!(
                    (sum - 1.0).abs() < 1e-12,
                    "{t:?} share {share} follower {}: d_j + b_j = {sum}",
                    j + 1
                );
                assert!(
                    b[j] >= share - 1e-12,
                    "{t:?} share {share} follower {}: b_j = {}",
                    j + 1,
                    b[j]
                );
                // the topology's own links keep their proportions and no link appears
                let d: f64 = raw_a[j].iter().sum();
                for k in 0..16 {
                    assert_eq!(a[j][k] == 0.0, raw_a[j][k] == 0.0, "{t:?} a[{j}][{k}]");
                    if d > 0.0 && a[j][k] > 0.0 {
                        let scale = a[j].iter().sum::<f64>() / d;
                        assert!((a[j][k] - raw_a[j][k] * scale).abs() < 1e-12, "{t:?} a[{j}][{k}]");
                    }
                }
                if share == 0.0 {
                    assert_eq!(b[j] == 0.0, raw_b[j] == 0.0, "{t:?} share 0 adds no leader link");
                }
            }
        }
    }
    assert!(rows >= 192, "{rows} rows");
    // the ring as written: follower 1 hears the leader and follower 4 half each, 2 hears 1 with 3/4
    let text = generated(Topology::Ring, 4, 2, 0, 1.0, leader_share(2));
    assert!(
        text.contains("adjacency = [\n  [0, 0, 0, 0.5],\n  [0.75, 0, 0, 0],\n  [0, 0.75, 0, 0],\n  [0, 0, 0.75, 0],\n]\nleader = [0.5, 0.25, 0.25, 0.25]"),
        "{text}"
    );
    assert!(text.contains("c = [1.0, 1.1, 1.2, 1.3]"), "{text}");
}
