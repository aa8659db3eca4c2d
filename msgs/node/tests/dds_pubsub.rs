//! In-process DDS tests: two participants (one Context + Node each, as two
//! processes would have) on loopback, own domain ids, bounded by timeouts.

use std::{fmt::Debug, time::Duration};

use futures::{pin_mut, StreamExt};
use mas_msgs::{qos, topics, AgentState, Clock, Control, ControllerState, RosMessageType, Time};
use mas_node::{
    discovery::{self, DiscoveryError, Requirement},
    domain::{create_context, DiscoveryRange, DomainConfig},
    node::{create_node, create_publisher, create_subscription, spawn_spinner, NodeSettings},
};
use ros2_client::{Publisher, Subscription};

const TEST_TIMEOUT: Duration = Duration::from_secs(60);

fn init_tracing() {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_test_writer()
        .try_init();
}

/// Domains 3-5: below what the multi-process tests claim (tests/src/locks.rs, MIN_DOMAIN).
fn cfg(domain_id: u16) -> DomainConfig {
    DomainConfig {
        domain_id,
        range: DiscoveryRange::Localhost,
    }
}

/// Publishes `msg` every 50 ms until `sub` yields a message, then checks it.
async fn roundtrip<M>(publisher: &Publisher<M>, sub: &Subscription<M>, msg: M) -> Result<(), String>
where
    M: RosMessageType + PartialEq + Debug,
{
    let stream = sub.async_stream();
    pin_mut!(stream);
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let deadline = tokio::time::sleep(Duration::from_secs(10));
    pin_mut!(deadline);
    loop {
        tokio::select! {
            _ = &mut deadline => return Err(format!("no {} received within 10 s", M::ros_type())),
            _ = tick.tick() => {
                if let Err(e) = publisher.async_publish(msg.clone()).await {
                    eprintln!("publish {} not ready yet: {e}", M::ros_type());
                }
            }
            got = stream.next() => match got {
                Some(Ok((received, _info))) => {
                    return if received == msg {
                        Ok(())
                    } else {
                        Err(format!("received {received:?}, expected {msg:?}"))
                    };
                }
                Some(Err(e)) => return Err(format!("receive error on {}: {e}", M::ros_type())),
                None => return Err("subscription stream ended".into()),
            }
        }
    }
}

async fn pubsub_body() -> Result<(), String> {
    let ctx_pub = create_context(cfg(3)).map_err(|e| e.to_string())?;
    let ctx_sub = create_context(cfg(3)).map_err(|e| e.to_string())?;
    assert_eq!(ctx_pub.domain_id(), 3);

    let mut pn = create_node(&ctx_pub, &NodeSettings::new("/test_pub")).map_err(|e| e.to_string())?;
    let mut sn =
        create_node(&ctx_sub, &NodeSettings::new("/test_sub").enable_rosout(false)).map_err(|e| e.to_string())?;

    let lock = qos::lockstep(8);
    let state_t = topics::LEADER_STATE;
    let control_t = topics::follower_control(1);
    let cs_t = topics::follower_controller_state(1);
    let clock_t = topics::CLOCK;

    let e = |e: mas_node::node::NodeError| e.to_string();
    let p_state = create_publisher::<AgentState>(&ctx_pub, &mut pn, state_t, &lock).map_err(e)?;
    let p_control = create_publisher::<Control>(&ctx_pub, &mut pn, &control_t, &lock).map_err(e)?;
    let p_cs = create_publisher::<ControllerState>(&ctx_pub, &mut pn, &cs_t, &lock).map_err(e)?;
    let p_clock = create_publisher::<Clock>(&ctx_pub, &mut pn, clock_t, &qos::clock()).map_err(e)?;
    let s_state = create_subscription::<AgentState>(&ctx_sub, &mut sn, state_t, &lock).map_err(e)?;
    let s_control = create_subscription::<Control>(&ctx_sub, &mut sn, &control_t, &lock).map_err(e)?;
    let s_cs = create_subscription::<ControllerState>(&ctx_sub, &mut sn, &cs_t, &lock).map_err(e)?;
    let s_clock = create_subscription::<Clock>(&ctx_sub, &mut sn, clock_t, &qos::clock()).map_err(e)?;

    let spin_p = spawn_spinner(&mut pn).map_err(e)?;
    let spin_s = spawn_spinner(&mut sn).map_err(e)?;

    let pub_reqs = [
        Requirement::new(&p_state, state_t, 1).peers(["/test_sub"]),
        Requirement::new(&p_control, control_t.clone(), 1),
        Requirement::new(&p_cs, cs_t.clone(), 1),
        Requirement::new(&p_clock, clock_t, 1),
    ];
    let sub_reqs = [
        Requirement::new(&s_state, state_t, 1).peers(["/test_pub"]),
        Requirement::new(&s_control, control_t.clone(), 1),
        Requirement::new(&s_cs, cs_t.clone(), 1),
        Requirement::new(&s_clock, clock_t, 1),
    ];
    let t0 = std::time::Instant::now();
    let (a, b) = tokio::join!(
        discovery::wait_for_matches(&pn, &pub_reqs, Duration::from_secs(20)),
        discovery::wait_for_matches(&sn, &sub_reqs, Duration::from_secs(20)),
    );
    a.map_err(|e| e.to_string())?;
    b.map_err(|e| e.to_string())?;
    eprintln!("discovery took {:?}", t0.elapsed());
    for s in discovery::match_status(&pn, &pub_reqs) {
        eprintln!("{s:?}");
    }

    let stamp = Time::from_secs_f64(12.5).map_err(|e| e.to_string())?;
    roundtrip(
        &p_state,
        &s_state,
        AgentState {
            stamp,
            step: 42,
            agent: 0,
            x: vec![1.0, -2.5, 3.25e-3],
        },
    )
    .await?;
    roundtrip(
        &p_control,
        &s_control,
        Control {
            stamp,
            step: 42,
            agent: 1,
            u: -0.75,
        },
    )
    .await?;
    roundtrip(
        &p_cs,
        &s_cs,
        ControllerState {
            stamp,
            step: 42,
            agent: 1,
            z: vec![0.1, 0.2],
            alpha: vec![1.5],
            zeta: vec![],
            chi_hat: vec![9.0, 8.0, 7.0],
            u: -0.75,
            active_links: vec![0, 2],
            dropped_links: vec![3],
            deadline_misses: 5,
        },
    )
    .await?;
    roundtrip(&p_clock, &s_clock, Clock { clock: stamp }).await?;

    // what shutdown waits for: acknowledged means the reliable reader holds every sample
    let entities = (&p_state, &s_cs, vec![&p_control]);
    let mut writers = Vec::new();
    mas_node::runtime::Entities::writers(&entities, &mut writers);
    assert_eq!(
        writers.len(),
        2,
        "the publishers among the entities, not the subscription"
    );
    for k in 100..105 {
        let m = AgentState {
            stamp,
            step: k,
            agent: 0,
            x: vec![k as f64],
        };
        p_state
            .async_publish(m)
            .await
            .map_err(|e| format!("publish {k}: {e}"))?;
    }
    if mas_node::runtime::acknowledged(&writers, Duration::from_secs(10))
        .await
        .is_none()
    {
        return Err("5 samples not acknowledged within 10 s".into());
    }
    let held: Vec<u64> = {
        let stream = s_state.async_stream();
        pin_mut!(stream);
        let mut got = Vec::new();
        while let Some(Some(Ok((m, _)))) = futures::FutureExt::now_or_never(stream.next()) {
            got.push(m.step);
        }
        got
    };
    let held: Vec<u64> = held.into_iter().filter(|k| *k >= 100).collect();
    assert_eq!(
        held,
        (100..105).collect::<Vec<_>>(),
        "acknowledged but not held by the reader"
    );

    drop(pub_reqs);
    drop(sub_reqs);
    spin_p
        .shutdown(pn, Duration::from_secs(5))
        .await
        .map_err(|e| e.to_string())?;
    spin_s
        .shutdown(sn, Duration::from_secs(5))
        .await
        .map_err(|e| e.to_string())?;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn publishes_and_receives_every_message_type() {
    init_tracing();
    match tokio::time::timeout(TEST_TIMEOUT, pubsub_body()).await {
        Err(_) => panic!("test timed out after {TEST_TIMEOUT:?}"),
        Ok(Err(e)) => panic!("{e}"),
        Ok(Ok(())) => {}
    }
}

async fn timeout_body() {
    let ctx = create_context(cfg(4)).expect("context");
    let mut n = create_node(&ctx, &NodeSettings::new("/lonely")).expect("node");
    let p = create_publisher::<Control>(&ctx, &mut n, "/nobody/listens", &qos::lockstep(4)).expect("publisher");

    // Without a spinner the wait fails at once.
    let err = discovery::wait_for_subscribers(&n, &p, "/nobody/listens", 1, Duration::from_secs(5))
        .await
        .unwrap_err();
    assert!(matches!(err, DiscoveryError::NoSpinner { .. }), "{err}");

    let spin = spawn_spinner(&mut n).expect("spinner");
    let t0 = std::time::Instant::now();
    let err = discovery::wait_for_matches(
        &n,
        &[Requirement::new(&p, "/nobody/listens", 2).peers(["/plant", "/recorder"])],
        Duration::from_millis(800),
    )
    .await
    .unwrap_err();
    let waited = t0.elapsed();
    assert!(
        waited >= Duration::from_millis(800) && waited < Duration::from_secs(3),
        "{waited:?}"
    );
    let text = err.to_string();
    assert!(
        text.contains("node '/lonely': discovery timed out after 0.8 s; missing: /nobody/listens: publisher has 0 matched subscriptions, expected at least 2 (from /plant, /recorder)"),
        "{text}"
    );
    match err {
        DiscoveryError::Timeout { missing, .. } => {
            assert_eq!(missing.len(), 1);
            assert_eq!(missing[0].topic, "/nobody/listens");
        }
        other => panic!("unexpected {other}"),
    }
    spin.shutdown(n, Duration::from_secs(5)).await.expect("shutdown");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn discovery_timeout_names_missing_topics() {
    init_tracing();
    tokio::time::timeout(TEST_TIMEOUT, timeout_body())
        .await
        .expect("test timed out");
}

/// Node-side types and futures can move into `tokio::spawn`.
#[test]
fn handles_and_futures_are_send() {
    fn send_sync<T: Send + Sync>() {}
    fn send<T: Send>(_: &T) {}
    send_sync::<ros2_client::Context>();
    send_sync::<ros2_client::Node>();
    send_sync::<Publisher<AgentState>>();
    send_sync::<Subscription<ControllerState>>();
    send_sync::<mas_node::node::SpinnerHandle>();
    #[allow(unused)]
    fn check(n: &ros2_client::Node, p: &Publisher<Control>) {
        let reqs = [Requirement::new(p, "/x", 1)];
        let f = discovery::wait_for_matches(n, &reqs, Duration::from_secs(1));
        send(&f);
    }
}

async fn sim_time_body() -> Result<(), String> {
    let ctx_a = create_context(cfg(5)).map_err(|e| e.to_string())?;
    let ctx_b = create_context(cfg(5)).map_err(|e| e.to_string())?;
    let mut plant = create_node(&ctx_a, &NodeSettings::new("/plant")).map_err(|e| e.to_string())?;
    let mut follower =
        create_node(&ctx_b, &NodeSettings::new("/follower_1").use_sim_time(true)).map_err(|e| e.to_string())?;
    let clock_pub =
        create_publisher::<Clock>(&ctx_a, &mut plant, topics::CLOCK, &qos::clock()).map_err(|e| e.to_string())?;
    let spin_a = spawn_spinner(&mut plant).map_err(|e| e.to_string())?;
    let spin_b = spawn_spinner(&mut follower).map_err(|e| e.to_string())?;
    discovery::wait_for_subscribers(&plant, &clock_pub, topics::CLOCK, 1, Duration::from_secs(20))
        .await
        .map_err(|e| e.to_string())?;
    let stamp = Time::new(7, 250_000_000);
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        let _ = clock_pub.async_publish(Clock { clock: stamp }).await;
        tokio::time::sleep(Duration::from_millis(20)).await;
        let now = follower.time_now().to_nanos();
        if now == stamp.to_nanos() {
            break;
        }
        if std::time::Instant::now() > deadline {
            return Err(format!(
                "follower time_now() is {now} ns, expected {}",
                stamp.to_nanos()
            ));
        }
    }
    drop(clock_pub);
    spin_a
        .shutdown(plant, Duration::from_secs(5))
        .await
        .map_err(|e| e.to_string())?;
    spin_b
        .shutdown(follower, Duration::from_secs(5))
        .await
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// ros2-client's Spinner subscribes `/clock` as `builtin_interfaces/Time`;
/// our `rosgraph_msgs/Clock` has the same bytes, so `use_sim_time` works.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn clock_drives_ros2_client_sim_time() {
    init_tracing();
    match tokio::time::timeout(TEST_TIMEOUT, sim_time_body()).await {
        Err(_) => panic!("test timed out after {TEST_TIMEOUT:?}"),
        Ok(Err(e)) => panic!("{e}"),
        Ok(Ok(())) => {}
    }
}
