//! The live view (`live`, node `/live`): subscribes to every topic of a run
//! ([`TopicId::all`]) and serves it over the Foxglove WebSocket protocol ([`protocol`]), so the
//! Foxglove app plots a run as it happens. Each topic is a channel of CDR messages with its
//! ros2msg schema; message timestamps and the server's Time frames are the run's simulated
//! time (the stamps, and `/clock`). Clients get bounded queues ([`server`]): a slow one loses
//! frames (counted per client and topic, in the node's report), never slows the run. The node
//! ends with the run: once every topic has carried the run's last step, or the run went quiet.

pub mod protocol;
pub mod server;

use crate::protocol::recorder::Waits;
use crate::scenario::Scenario;
use futures::stream::{select_all, BoxStream, StreamExt};
use mas_msgs::topics::{self, TopicId};
use mas_msgs::{AgentState, Clock, Control, ControllerState, RosMessageType, Time};
use mas_node::node::NodeSettings;
use mas_node::provenance::Provenance;
use mas_node::runtime::NodeRuntime;
use mas_node::RunError;
use ros2_client::Subscription;
use std::collections::BTreeMap;
use std::net::IpAddr;
use std::sync::Arc;
use std::time::Duration;

/// The node's default name.
pub const LIVE_NODE: &str = "/live";
/// How long the clients get, once the run is over, to take what their queues hold.
const LINGER: Duration = Duration::from_secs(2);
/// The kernel's send buffer of a client's socket: a viewer that does not read holds at most this
/// (and its own receive buffer) beyond its queue, so its backlog stays bounded and what it
/// cannot take is dropped (and counted) rather than shown late. Plenty for a reader on
/// loopback or a LAN.
const SEND_BUFFER: u32 = 128 * 1024;
/// Samples handled before the client tasks get the thread (one thread runs everything).
const YIELD_EVERY: usize = 32;

/// Where the server listens and how many frames a client's queue holds.
#[derive(Debug, Clone)]
pub struct LiveSettings {
    pub bind: IpAddr,
    pub port: u16,
    pub queue: usize,
}

/// A sample off a subscription: its channel, step (none for /clock), stamp [ns], CDR bytes.
enum Event {
    Sample {
        channel: u32,
        step: Option<u64>,
        t_ns: u64,
        cdr: Vec<u8>,
    },
    Undecodable {
        channel: u32,
        why: String,
    },
}

fn nanos(t: &Time) -> u64 {
    u64::try_from(t.to_nanos()).unwrap_or(0)
}

/// The node that owns `t` (its samples are taken only from that node's writers).
fn owner(t: TopicId) -> String {
    t.publisher_node().name()
}

/// The subscriptions, by message type, each with its topic and channel id.
#[derive(Default)]
struct Subs {
    state: Vec<(TopicId, u32, Subscription<AgentState>)>,
    control: Vec<(TopicId, u32, Subscription<Control>)>,
    cs: Vec<(TopicId, u32, Subscription<ControllerState>)>,
    clock: Vec<(TopicId, u32, Subscription<Clock>)>,
}

impl Subs {
    /// Every topic of the run, on the scenario's profile (`/clock` on its own).
    fn new(rt: &mut NodeRuntime, sc: &Scenario, channels: &[protocol::Channel]) -> Result<Subs, RunError> {
        let profile = sc.timing.qos_kind().profile(sc.timing.depth);
        let mut s = Subs::default();
        for c in channels {
            let t = TopicId::parse(&c.topic).ok_or_else(|| RunError::Internal(format!("no topic {}", c.topic)))?;
            let name = c.topic.as_str();
            match t {
                TopicId::Clock => s.clock.push((t, c.id, rt.subscription(name, &mas_msgs::qos::clock())?)),
                TopicId::FollowerControl(_) => s.control.push((t, c.id, rt.subscription(name, &profile)?)),
                TopicId::FollowerControllerState(_) => s.cs.push((t, c.id, rt.subscription(name, &profile)?)),
                _ => s.state.push((t, c.id, rt.subscription(name, &profile)?)),
            }
        }
        Ok(s)
    }

    /// Every subscription's samples as events, only their owners'.
    fn events<'a>(&'a self, prov: &Provenance, fqn: &str) -> Vec<BoxStream<'a, Event>> {
        let mut v = Vec::new();
        let step = |s: u64| Some(s);
        v.extend(self.state.iter().map(|(t, c, s)| {
            gated(prov, fqn, *t, *c, s, move |m: &AgentState| {
                (step(m.step), nanos(&m.stamp))
            })
        }));
        v.extend(
            self.control
                .iter()
                .map(|(t, c, s)| gated(prov, fqn, *t, *c, s, move |m: &Control| (step(m.step), nanos(&m.stamp)))),
        );
        v.extend(self.cs.iter().map(|(t, c, s)| {
            gated(prov, fqn, *t, *c, s, move |m: &ControllerState| {
                (step(m.step), nanos(&m.stamp))
            })
        }));
        v.extend(
            self.clock
                .iter()
                .map(|(t, c, s)| gated(prov, fqn, *t, *c, s, |m: &Clock| (None, nanos(&m.clock)))),
        );
        v
    }
}

/// `sub`'s samples from `t`'s owner, re-serialized to CDR, as events of channel `channel`.
fn gated<'a, M: RosMessageType>(
    prov: &Provenance,
    fqn: &str,
    t: TopicId,
    channel: u32,
    sub: &'a Subscription<M>,
    meta: impl Fn(&M) -> (Option<u64>, u64) + Send + 'a,
) -> BoxStream<'a, Event> {
    prov.gate(sub.async_stream(), &t.name(), &topics::peer(fqn, &owner(t)))
        .map(move |r| match r {
            Ok((m, _)) => match mas_msgs::cdr::to_cdr_bytes(&m) {
                Ok(cdr) => {
                    let (step, t_ns) = meta(&m);
                    Event::Sample {
                        channel,
                        step,
                        t_ns,
                        cdr,
                    }
                }
                Err(e) => Event::Undecodable {
                    channel,
                    why: e.to_string(),
                },
            },
            Err(e) => Event::Undecodable {
                channel,
                why: format!("{e:?}"),
            },
        })
        .boxed()
}

/// How far the run is: the newest step each channel carried, what was forwarded.
struct Progress {
    last: u64,
    newest: Vec<Option<u64>>,
    stepped: Vec<bool>,
    forwarded: Vec<u64>,
    undecodable: u64,
    time_ns: Option<u64>,
    waits: Waits,
}

impl Progress {
    fn new(sc: &Scenario, channels: &[protocol::Channel]) -> Progress {
        Progress {
            last: sc.steps,
            newest: vec![None; channels.len()],
            stepped: channels.iter().map(|c| c.topic != topics::CLOCK).collect(),
            forwarded: vec![0; channels.len()],
            undecodable: 0,
            time_ns: None,
            waits: Waits::new(&sc.timing),
        }
    }

    /// Every channel with steps has carried the last one.
    fn done(&self) -> bool {
        self.stepped
            .iter()
            .zip(&self.newest)
            .all(|(s, n)| !s || n.is_some_and(|k| k >= self.last))
    }

    /// How long to wait for the next sample before the run counts as over.
    fn wait(&self) -> Duration {
        match self.forwarded.iter().any(|&n| n > 0) {
            true => self.waits.idle,
            false => self.waits.first,
        }
    }
}

/// Runs the live view until the run is over; its report goes to `live.report.jsonl`.
pub async fn run(sc: Scenario, settings: LiveSettings, ros: mas_node::rosargs::RosArgs) -> Result<(), RunError> {
    let fqn = super::params::node_fqn(LIVE_NODE, &ros);
    let channels = protocol::channels(sc.followers() as u32);
    let mut rt = NodeRuntime::create(
        &NodeSettings::new(fqn.clone())
            .use_sim_time(true)
            .enclave(ros.enclave.clone()),
    )?;
    let subs = Subs::new(&mut rt, &sc, &channels)?;
    let listener = listen(&settings)?;
    let addr = listener
        .local_addr()
        .map_err(|e| RunError::Io(format!("live view: {e}")))?;
    let metadata = BTreeMap::from([
        ("scenario".to_string(), sc.name.clone()),
        ("followers".to_string(), sc.followers().to_string()),
        ("dt".to_string(), sc.dt.to_string()),
        ("steps".to_string(), sc.steps.to_string()),
    ]);
    let info = protocol::server_info(&fqn, &super::wall_ns().to_string(), &metadata);
    let hub = server::Hub::new(channels, info, settings.queue);
    let acceptor = tokio::spawn(server::accept(hub.clone(), listener));
    tracing::info!(%addr, queue = settings.queue, "live view listening: ws://{addr}");
    rt.start()?;
    let prov = rt.provenance()?.room_for_replay(sc.timing.depth).clone();
    let mut progress = Progress::new(&sc, &hub.channels);
    {
        let mut merged = select_all(subs.events(&prov, &fqn));
        forward(&hub, &mut merged, &mut progress).await;
    }
    hub.finish(LINGER).await;
    acceptor.abort();
    report(&fqn, &hub, &progress);
    drop(subs);
    rt.shutdown(Duration::ZERO, ()).await?;
    Ok(())
}

/// The listening socket; accepted client sockets inherit its [`SEND_BUFFER`].
fn listen(s: &LiveSettings) -> Result<tokio::net::TcpListener, RunError> {
    let addr = std::net::SocketAddr::new(s.bind, s.port);
    let io = |e: std::io::Error| RunError::Io(format!("live view: cannot listen on {addr}: {e}"));
    let sock = match addr {
        std::net::SocketAddr::V4(_) => tokio::net::TcpSocket::new_v4(),
        std::net::SocketAddr::V6(_) => tokio::net::TcpSocket::new_v6(),
    }
    .map_err(io)?;
    sock.set_reuseaddr(true).map_err(io)?;
    sock.set_send_buffer_size(SEND_BUFFER).map_err(io)?;
    sock.bind(addr).map_err(io)?;
    sock.listen(64).map_err(io)
}

/// Hands every sample to the hub until the run is over.
async fn forward(hub: &Arc<server::Hub>, events: &mut (impl futures::Stream<Item = Event> + Unpin), p: &mut Progress) {
    let mut since_yield = 0;
    while !p.done() {
        let ev = match tokio::time::timeout(p.wait(), events.next()).await {
            Ok(Some(ev)) => ev,
            Ok(None) => break,
            Err(_) => {
                tracing::warn!("nothing received for {:.1} s: the run is over", p.wait().as_secs_f64());
                break;
            }
        };
        match ev {
            Event::Sample {
                channel,
                step,
                t_ns,
                cdr,
            } => {
                let i = channel as usize - 1;
                hub.message(channel, &hub.channels[i].topic, t_ns, &cdr);
                p.forwarded[i] += 1;
                if let Some(k) = step {
                    p.newest[i] = Some(p.newest[i].map_or(k, |n| n.max(k)));
                } else if p.time_ns.is_none_or(|t| t_ns > t) {
                    // the server's time: /clock, never backwards
                    p.time_ns = Some(t_ns);
                    hub.time(t_ns);
                }
            }
            Event::Undecodable { channel, why } => {
                p.undecodable += 1;
                tracing::warn!(topic = %hub.channels[channel as usize - 1].topic, "undecodable sample: {why}");
            }
        }
        since_yield += 1;
        if since_yield >= YIELD_EVERY {
            since_yield = 0;
            tokio::task::yield_now().await;
        }
    }
}

/// The end-of-run report (`mas node-reports` folds it into summary.json) and the log lines of
/// every client that lost frames.
fn report(fqn: &str, hub: &server::Hub, p: &Progress) {
    let clients = hub.reports();
    let mut dropped = 0;
    for c in &clients {
        let d: u64 = c.dropped.values().sum();
        dropped += d;
        if d > 0 {
            tracing::warn!(peer = %c.peer, dropped = d, per_topic = ?c.dropped, "live view client was too slow: frames dropped");
        }
    }
    let forwarded: BTreeMap<&str, u64> = hub
        .channels
        .iter()
        .zip(&p.forwarded)
        .map(|(c, n)| (c.topic.as_str(), *n))
        .collect();
    tracing::info!(clients = clients.len(), dropped, "live view done");
    mas_node::report::append(
        fqn.trim_start_matches('/'),
        &serde_json::json!({
            "clients": clients,
            "dropped": dropped,
            "forwarded": forwarded,
            "undecodable": p.undecodable,
            "last_time_ns": p.time_ns,
        }),
    );
}

#[cfg(test)]
mod layout;
