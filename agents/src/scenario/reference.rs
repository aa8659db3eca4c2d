//! The scenario reference: every key of a scenario file with its type, default, allowed values
//! and meaning. `mas scenario-reference` prints it as Markdown (the book's
//! `docs/src/scenario-reference.md` is that output); `reference_tests` hold it to the types:
//! every key a fully populated scenario serializes to has an entry, every entry is such a key,
//! and every default written as a value is the one the parser fills in.

/// A key's default.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KeyDefault {
    /// The key must be given (in its table or array entry).
    Required,
    /// A TOML value, the one a scenario without the key gets (checked by the tests).
    Value(&'static str),
    /// Said in words (it depends on other keys, or there is none).
    Text(&'static str),
}

/// One key of a scenario file.
#[derive(Clone, Copy, Debug)]
pub struct Key {
    /// Dotted path as `--set` takes it; `[]` marks an array of tables, `<name>` a key of the
    /// user's choosing.
    pub path: &'static str,
    pub ty: &'static str,
    pub default: KeyDefault,
    pub allowed: &'static str,
    pub meaning: &'static str,
}

/// One table of a scenario file.
#[derive(Clone, Copy, Debug)]
pub struct Table {
    pub heading: &'static str,
    pub about: &'static str,
    pub keys: &'static [Key],
}

const fn key(
    path: &'static str,
    ty: &'static str,
    default: KeyDefault,
    allowed: &'static str,
    meaning: &'static str,
) -> Key {
    Key {
        path,
        ty,
        default,
        allowed,
        meaning,
    }
}

use KeyDefault::{Required, Text, Value};

/// Every table, in the order of a scenario file.
pub const TABLES: &[Table] = &[
    Table {
        heading: "Top level",
        about: "",
        keys: &[
            key("name", "string", Text("the file's path"), "any", "the run's name in reports and summary.json"),
            key("description", "string", Text("none"), "any", "free text"),
        ],
    },
    Table {
        heading: "[graph]",
        about: "The communication graph: N followers (the rows of `adjacency`) and the leader 0.",
        keys: &[
            key("graph.adjacency", "N arrays of N numbers", Required,
                "finite, >= 0; the diagonal 0; every follower needs a directed path from the leader",
                "a_jk: row j lists the weights of the links k -> j (j hears k); the graph from t = 0 on (z_{j,1}, (3.3))"),
            key("graph.leader", "N numbers", Required, "finite, >= 0",
                "b_j, the diagonal of B: follower j hears the leader with weight b_j"),
            key("graph.period", "number [s]", Text("none: no repeat"),
                "> 0, a whole number of steps of `timing.dt`; needs at least one `[[graph.switch]]`",
                "the sequence (this graph from 0, then the switches) repeats every `period` seconds"),
            key("graph.switch[].at", "number [s]", Required,
                "> 0, a whole number of steps of `timing.dt`, increasing from switch to switch, before `graph.period`",
                "from this time on, the switch's graph; step k uses the graph of t_k"),
            key("graph.switch[].adjacency", "N arrays of N numbers", Required,
                "as `graph.adjacency`, with the same N; every follower reached from the leader in this interval",
                "a_jk from `at` on"),
            key("graph.switch[].leader", "N numbers", Required, "finite, >= 0", "b_j from `at` on"),
        ],
    },
    Table {
        heading: "[leader]",
        about: "The leader's output y_0(t) (3.2), a sum of sinusoids with exact derivatives, or an expression of t. \
                Without a `[leader]` table: the paper's y_0 = -cos(1.5 t) + sin(0.5 t).",
        keys: &[
            key("leader.offset", "number", Value("0.0"), "finite", "constant term of y_0"),
            key("leader.terms[].kind", "string", Required, "`\"sin\"`, `\"cos\"`", "the wave of the term amplitude * wave(omega t + phase)"),
            key("leader.terms[].amplitude", "number", Required, "finite", "its amplitude"),
            key("leader.terms[].omega", "number [rad/s]", Required, "finite, >= 0", "its angular frequency"),
            key("leader.terms[].phase", "number [rad]", Value("0.0"), "finite", "its phase"),
            key("leader.y0", "string (expression of t)", Text("none"),
                "an expression whose derivatives up to order n - 1 can be derived (not `abs`, `floor`, ...) and agree \
                 with finite differences; without `offset` and `terms`",
                "y_0(t) as an expression; y_0', y_0'', ... derived symbolically at load"),
        ],
    },
    Table {
        heading: "[plant]",
        about: "The followers' dynamics in strict-feedback form (3.1). The order n of every follower follows from the model.",
        keys: &[
            key("plant.model", "string", Required, "`\"paper51\"`, `\"strict3\"`, `\"chain\"`, `\"expr\"`",
                "`paper51`: the paper's example (5.1), n = 2; `strict3`: a third-order strict-feedback model; \
                 `chain`: an integrator chain x_i' = x_{i+1}, x_n' = u; `expr`: f and tau written as expressions"),
            key("plant.c", "N numbers", Text("the paper's c_j = 1 + 0.1 (j - 1)"), "`paper51`, `strict3`: N finite numbers, or empty",
                "c_j of each follower"),
            key("plant.disturbance", "numbers", Text("[0.25, 0.25] (`paper51`), [0.1, 0.1, 0.1] (`strict3`)"),
                "`paper51`: 2 finite numbers, `strict3`: 3",
                "amplitudes of the disturbances: d1 sin t, d2 cos t (5.1); `strict3`: d1 sin t, d2 cos t, d3 sin 2t; \
                 the plant's parameter `disturbance` changes them live"),
            key("plant.order", "integer", Required, "`chain` only: 2..=8", "the order n of the chain"),
            key("plant.f", "n strings (expressions)", Required,
                "`expr` only: 2..=8 terms; f_i may use x1..xi (strict-feedback), t and the parameters; finite at every initial state",
                "f_{j,1}, ..., f_{j,n} of (3.1): x_i' = f_i + tau_i + x_{i+1}, x_n' = f_n + tau_n + u; n = their number"),
            key("plant.tau", "n strings (expressions)", Text("none"), "`expr` only: n terms of t and one-value parameters",
                "the disturbances tau_1, ..., tau_n, shared by all followers"),
            key("plant.params.<name>", "number, or N numbers", Text("none"),
                "`expr` only: the name letters, digits and `_`, starting with a letter, not `t` or `x1`, `x2`, ...; finite values; a per-follower parameter may not appear in `tau`",
                "a parameter of the expressions: one value for all followers, or one per follower"),
            key("plant.override[].followers", "integers", Required, "`expr` only: followers 1..N", "the followers that get other f terms"),
            key("plant.override[].f", "n strings (expressions)", Required, "as `plant.f`", "their f terms"),
        ],
    },
    Table {
        heading: "[initial]",
        about: "",
        keys: &[
            key("initial.x", "N arrays of n numbers", Required, "finite; the model finite there",
                "x_j(0) of each follower"),
            key("initial.chi_hat", "number", Value("0.0"), "finite, >= 0 (Lemma 2.6)",
                "chi_hat_j(0), the adaptive estimate of every follower"),
        ],
    },
    Table {
        heading: "[controller]",
        about: "The law and its design constants; the gains mu1 = 6/(nu T), mu2 = 3/(nu T 2^(1-nu/2)), \
                mu3 = 3 n^(nu/2)/(2 nu T) follow from T and nu (Theorem 4.1).",
        keys: &[
            key("controller.kind", "string", Value("\"proposed\""), "`\"proposed\"`, `\"baseline\"`",
                "`proposed`: the law (4.7)/(4.23)/(4.32) with the adaptive laws (4.9)/(4.25)/(4.34); \
                 `baseline`: the comparison law (5.2), without the mu1 term and Xi"),
            key("controller.T", "number [s]", Required, "finite, > 0, > `timing.dt`",
                "the predefined time T: every z_{j,1} is in [-nu, nu] from T on (Theorem 4.1)"),
            key("controller.nu", "string \"k1/k2\"", Required, "k1 even, k2 odd, 0 < k1/k2 < 1/e (Lemma 2.7), e.g. \"16/121\"",
                "the band: |z_{j,1}| <= nu after T; 1 ± nu are then ratios of odd integers"),
            key("controller.omega", "number", Required, "finite, > 0",
                "omega of tanh(z psi / omega) in the adaptive laws (4.9)/(4.25)/(4.34)"),
            key("controller.varpi", "number", Required, "finite, > 0",
                "the command filters' gain: zeta' = -varpi (zeta - alpha) (3.5)"),
            key("controller.k2", "number", Text("2^-(1-nu)/(2-nu)"), "finite, > 0",
                "K2 of Lemma 2.4 (its printed formula is garbled; the default is ours)"),
            key("controller.link_policy", "string", Value("\"hold\""), "`\"hold\"`, `\"disconnect\"`",
                "what a follower does with an in-link that delivers nothing: `hold` uses the last value it delivered, \
                 `disconnect` removes the edge from z_{j,1} and d_j until it returns"),
            key("controller.fuzzy.lo", "number", Value("-5.0"), "finite; lo < hi (lo = hi only for count = 1)",
                "the lowest centre of the fuzzy basis (2.6)-(2.8)"),
            key("controller.fuzzy.hi", "number", Value("5.0"), "finite", "the highest centre"),
            key("controller.fuzzy.count", "integer", Value("11"), "1..=64", "the number of Gaussians, centres equally spaced on [lo, hi]"),
            key("controller.fuzzy.width", "number", Value("2.0"), "finite, > 0", "their width: exp(-((x - c_s)/width)^2)"),
        ],
    },
    Table {
        heading: "[timing]",
        about: "Step, horizon and how the distributed system advances; every node reads this table.",
        keys: &[
            key("timing.dt", "number [s]", Required, "finite, > 0, <= `t_end`, < `controller.T`; t_end/dt <= 2 000 000 000 steps",
                "the step: the plant one RK4 step with zero-order hold, the controllers one forward-Euler step"),
            key("timing.t_end", "number [s]", Required, "finite, > 0", "the horizon: steps k = 0..=round(t_end/dt)"),
            key("timing.mode", "string", Value("\"lockstep\""), "`\"lockstep\"`, `\"realtime\"`",
                "`lockstep`: the plant is the clock master, every message carries its step, the run is deterministic; \
                 `realtime`: the plant integrates at 1/dt of wall-clock time with zero-order hold of the newest u_j"),
            key("timing.deadline_ms", "number [ms]", Value("500.0"), "finite, > 0",
                "lockstep: how long a node waits for a step's message before it counts a deadline miss"),
            key("timing.discovery_timeout_s", "number [s]", Value("30.0"), "finite, > 0",
                "how long a node waits for its peers at start-up; then it exits naming what is missing"),
            key("timing.qos", "string", Text("`reliable` in lockstep, `best_effort` in real time"), "`\"reliable\"`, `\"best_effort\"`",
                "reliability of the state and control topics"),
            key("timing.depth", "integer", Value("1000"), "1..=100000",
                "keep-last depth of those topics; the recorder writes a row still incomplete this many steps behind the plant"),
            key("timing.clock_period_s", "number [s]", Value("0.01"), "finite, > 0",
                "lockstep: `/clock` is published every this many seconds of simulated time, and at a step begun 1 s of wall time after the last one (slow steps); the leader runs at most two periods ahead"),
            key("timing.absent_after", "integer", Value("3"), ">= 0; 0 = always wait",
                "lockstep: a source that misses this many deadlines in a row is absent"),
            key("timing.on_absent", "string", Value("\"wait\""), "`\"wait\"`, `\"hold\"`, `\"zero\"`",
                "lockstep: `wait`: simulated time waits for an absent source (an outage is a pause); `hold`: go on without it, \
                 the plant holds its last u_j; `zero`: as `hold`, but the plant applies u_j = 0"),
            key("timing.absent_timeout_s", "number [s]", Value("120.0"), "finite, > 0",
                "under `wait`: how long a node waits for one missing message before the run ends with an error naming the source"),
            key("timing.observer_wait_s", "number [s]", Value("2.0"), "finite, >= 0; 0 = no wait",
                "before its first sample, a writing node waits at most this long until its writers matched every subscription of \
                 the ROS 2 participants already there (an observer started first gets step 0)"),
            key("timing.wait_for_subscribers.<topic>", "integer", Text("none"),
                "a topic of the run (`/leader/state`, `/clock`, `/follower_J/state`, ...) of a follower J <= N; a count >= 1",
                "the topic's writer waits at step 0 for this many subscriptions from outside the run, at most \
                 `discovery_timeout_s` (`launch.sh --wait-for TOPIC=COUNT`)"),
        ],
    },
    Table {
        heading: "[simulation]",
        about: "",
        keys: &[key("simulation.divergence_bound", "number", Value("1e6"), "finite, > 0",
            "a run has diverged once any |state| exceeds this (exit status 3)")],
    },
    Table {
        heading: "[[faults]]",
        about: "Scheduled link faults, applied alike by `mas simulate` and the follower nodes. Without `loss` and \
                `delay_steps` the link is dropped over the window.",
        keys: &[
            key("faults[].link", "string \"k->j\"", Required, "an edge of the graph; k = 0 is the leader, j a follower",
                "the link from k to follower j"),
            key("faults[].from", "number [s]", Text("0"), ">= 0", "start of the window [from, until)"),
            key("faults[].until", "number [s]", Text("the end of the run"), "> `from`", "its end (exclusive)"),
            key("faults[].loss", "number", Text("none: the link is dropped"), "in [0, 1]; not with `delay_steps`",
                "each message of the window is lost with this probability (seeded)"),
            key("faults[].seed", "integer", Text("0"), "only with `loss`", "the seed of the loss draws"),
            key("faults[].delay_steps", "integer", Text("none"), "1..=100000; not with `loss`",
                "step k uses the source's state of step k - delay_steps"),
        ],
    },
];

/// Every key, in table order.
pub fn keys() -> impl Iterator<Item = &'static Key> {
    TABLES.iter().flat_map(|t| t.keys.iter())
}

/// A table cell: `|` escaped.
fn cell(s: &str) -> String {
    s.replace('|', "\\|")
}

/// The reference as Markdown (`mas scenario-reference`).
pub fn markdown() -> String {
    let mut out = String::from(
        "# Scenario reference\n\n\
         <!-- generated by `mas scenario-reference` from agents/src/scenario/reference.rs; do not edit: \
         target/release/mas scenario-reference > docs/src/scenario-reference.md -->\n\n\
         Every key a scenario file (TOML) may hold. Unknown keys are errors, and so is a value that breaks its \
         rule: the message names the key and the rule, and the program exits 2. `--set KEY=VALUE` (of `mas`, \
         `launch.sh` and `run.sh`) takes the same dotted paths, e.g. `--set controller.nu=8/121`; an array of \
         tables (`[]` below) is set whole, e.g. `--set 'faults=[{link=\"2->3\",from=3.0}]'`. \
         N is the number of followers (the rows of `graph.adjacency`), n their order (from `[plant]`). \
         Equation numbers are the paper's.\n",
    );
    for t in TABLES {
        out.push_str(&format!("\n## {}\n\n", t.heading));
        if !t.about.is_empty() {
            out.push_str(&format!("{}\n\n", t.about));
        }
        out.push_str("| key | type | default | allowed | meaning |\n| --- | --- | --- | --- | --- |\n");
        for k in t.keys {
            let default = match k.default {
                Required => "required".to_string(),
                Value(v) => format!("`{v}`"),
                Text(s) => s.to_string(),
            };
            out.push_str(&format!(
                "| `{}` | {} | {} | {} | {} |\n",
                k.path,
                cell(k.ty),
                cell(&default),
                cell(k.allowed),
                cell(k.meaning)
            ));
        }
    }
    out
}

#[cfg(test)]
#[path = "reference_tests.rs"]
mod tests;
