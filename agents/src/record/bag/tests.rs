use super::*;
use std::borrow::Cow;

const AGENT_STATE: &str = "builtin_interfaces/Time stamp\nuint64 step\nuint32 agent\nfloat64[] x\n";
const CONTROL: &str = "builtin_interfaces/Time stamp\nuint64 step\nuint32 agent\nfloat64 u\n";

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mas-bag-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// AgentState as CDR (little endian, encapsulation header 00 01 00 00).
fn agent_state_cdr(sec: i32, nanosec: u32, step: u64, agent: u32, x: &[f64]) -> Vec<u8> {
    let mut b = vec![0, 1, 0, 0];
    b.extend_from_slice(&sec.to_le_bytes());
    b.extend_from_slice(&nanosec.to_le_bytes());
    b.extend_from_slice(&step.to_le_bytes());
    b.extend_from_slice(&agent.to_le_bytes());
    b.extend_from_slice(&(x.len() as u32).to_le_bytes());
    // offset (after the header) is 24 here: already 8-aligned for the doubles
    for v in x {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b
}

fn control_cdr(sec: i32, nanosec: u32, step: u64, agent: u32, u: f64) -> Vec<u8> {
    let mut b = vec![0, 1, 0, 0];
    b.extend_from_slice(&sec.to_le_bytes());
    b.extend_from_slice(&nanosec.to_le_bytes());
    b.extend_from_slice(&step.to_le_bytes());
    b.extend_from_slice(&agent.to_le_bytes());
    b.extend_from_slice(&[0; 4]); // pad to 8 for the double
    b.extend_from_slice(&u.to_le_bytes());
    b
}

struct Expected {
    channel: u16,
    sequence: u32,
    time: u64,
    data: Vec<u8>,
}

/// Writes `steps` steps of /leader/state, /follower_1/measurement (both AgentState) and
/// /follower_1/control (Control) at dt = 1 ms.
fn write_run(path: &Path, steps: u64) -> (Vec<(String, u16)>, Vec<Expected>) {
    let state_schema = ros2msg_schema(AGENT_STATE, &[BUILTIN_INTERFACES_TIME]);
    let control_schema = ros2msg_schema(CONTROL, &[BUILTIN_INTERFACES_TIME]);
    let mut bag = BagWriter::create(path).unwrap();
    let leader = bag
        .add_topic(
            "/leader/state",
            "mas_msgs/msg/AgentState",
            &state_schema,
            &BTreeMap::new(),
        )
        .unwrap();
    let meas = bag
        .add_topic(
            "/follower_1/measurement",
            "mas_msgs/msg/AgentState",
            &state_schema,
            &BTreeMap::new(),
        )
        .unwrap();
    let control = bag
        .add_topic(
            "/follower_1/control",
            "mas_msgs/msg/Control",
            &control_schema,
            &BTreeMap::new(),
        )
        .unwrap();
    let mut expected = Vec::new();
    for k in 0..steps {
        let ns = k * 1_000_000;
        let (sec, nanosec) = ((ns / 1_000_000_000) as i32, (ns % 1_000_000_000) as u32);
        let t = k as f64 * 1e-3;
        let msgs = [
            (leader, agent_state_cdr(sec, nanosec, k, 0, &[t.sin(), t.cos()])),
            (meas, agent_state_cdr(sec, nanosec, k, 1, &[-0.0, f64::NAN, 1e300])),
            (control, control_cdr(sec, nanosec, k, 1, -(k as f64) / 3.0)),
        ];
        for (ch, data) in msgs {
            // the control topic misses every 10th step
            if ch == control && k % 10 == 9 {
                continue;
            }
            bag.write(ch, k as u32, ns, ns, &data).unwrap();
            expected.push(Expected {
                channel: ch,
                sequence: k as u32,
                time: ns,
                data,
            });
        }
    }
    bag.finish().unwrap();
    let topics = vec![
        ("/leader/state".to_string(), leader),
        ("/follower_1/measurement".to_string(), meas),
        ("/follower_1/control".to_string(), control),
    ];
    (topics, expected)
}

#[test]
fn the_writer_can_move_into_an_async_task() {
    fn send<T: Send + 'static>() {}
    fn sync<T: Sync>() {}
    sync::<BagError>();
    send::<BagWriter>();
    send::<BagError>();
}

#[test]
fn schema_text_is_the_concatenated_ros2msg_form() {
    let s = ros2msg_schema(AGENT_STATE, &[BUILTIN_INTERFACES_TIME, BUILTIN_INTERFACES_TIME]);
    assert_eq!(
        s,
        format!(
            "{}\n{}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n",
            AGENT_STATE.trim_end(),
            "=".repeat(80)
        )
    );
    assert_eq!(ros2msg_schema("float64 u\n\n", &[]), "float64 u\n");
    let clock = ros2msg_schema(ROSGRAPH_MSGS_CLOCK, &[BUILTIN_INTERFACES_TIME]);
    assert!(clock.starts_with("builtin_interfaces/Time clock\n===="));
}

#[test]
fn round_trip_through_the_mcap_reader() {
    let path = tmp("round_trip.mcap");
    let steps = 300;
    let (topics, expected) = write_run(&path, steps);
    let bytes = std::fs::read(&path).unwrap();

    // header
    match mcap::read::LinearReader::new(&bytes).unwrap().next().unwrap().unwrap() {
        mcap::records::Record::Header(h) => {
            assert_eq!(h.profile, "ros2");
            assert_eq!(h.library, "mas-consensus");
        }
        r => panic!("first record is {r:?}"),
    }

    // summary
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
    assert_eq!(summary.schemas.len(), 2, "AgentState is shared by two topics");
    assert_eq!(summary.channels.len(), 3);
    let mut names: Vec<&str> = summary.schemas.values().map(|s| s.name.as_str()).collect();
    names.sort();
    assert_eq!(names, ["mas_msgs/msg/AgentState", "mas_msgs/msg/Control"]);
    for s in summary.schemas.values() {
        assert_eq!(s.encoding, "ros2msg");
        let text = std::str::from_utf8(&s.data).unwrap();
        assert!(text.contains("\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"));
    }
    for (topic, id) in &topics {
        let c = &summary.channels[id];
        assert_eq!(&c.topic, topic);
        assert_eq!(c.message_encoding, "cdr");
        let ty = if topic.ends_with("control") {
            "mas_msgs/msg/Control"
        } else {
            "mas_msgs/msg/AgentState"
        };
        assert_eq!(c.schema.as_ref().unwrap().name, ty);
    }
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(stats.message_count, expected.len() as u64);
    assert_eq!(stats.schema_count, 2);
    assert_eq!(stats.channel_count, 3);
    assert_eq!(stats.message_start_time, 0);
    assert_eq!(stats.message_end_time, (steps - 1) * 1_000_000);
    let (leader, control) = (topics[0].1, topics[2].1);
    assert_eq!(stats.channel_message_counts[&leader], steps);
    assert_eq!(stats.channel_message_counts[&topics[1].1], steps);
    assert_eq!(stats.channel_message_counts[&control], steps - steps / 10);
    assert!(!summary.chunk_indexes.is_empty());
    for c in &summary.chunk_indexes {
        assert_eq!(c.compression, "zstd");
        assert!(c.compressed_size < c.uncompressed_size);
    }

    // messages, in order, bytes exact
    let got: Vec<mcap::Message> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(got.len(), expected.len());
    for (g, e) in got.iter().zip(&expected) {
        assert_eq!(g.channel.id, e.channel);
        assert_eq!(g.sequence, e.sequence);
        assert_eq!(g.log_time, e.time);
        assert_eq!(g.publish_time, e.time);
        assert_eq!(g.data, Cow::<[u8]>::Borrowed(&e.data));
    }
    // per-channel counts from the messages themselves
    let mut counts: HashMap<u16, u64> = HashMap::new();
    for g in &got {
        *counts.entry(g.channel.id).or_default() += 1;
    }
    assert_eq!(counts[&control], steps - steps / 10);

    // the indexed path: message indexes point at the same messages
    let mut indexed = 0;
    for ci in &summary.chunk_indexes {
        let idx = summary.read_message_indexes(&bytes, ci).unwrap();
        for entries in idx.values() {
            for entry in entries {
                let m = summary.seek_message(&bytes, ci, entry).unwrap();
                assert_eq!(m.log_time, entry.log_time);
                indexed += 1;
            }
        }
    }
    assert_eq!(indexed, expected.len());
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn many_messages_make_many_chunks() {
    let path = tmp("many.mcap");
    let (_, expected) = write_run(&path, 20_000);
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert!(
        summary.chunk_indexes.len() >= 3,
        "{} chunks",
        summary.chunk_indexes.len()
    );
    for c in &summary.chunk_indexes {
        assert!(c.uncompressed_size <= CHUNK_SIZE + 200);
    }
    let n = mcap::MessageStream::new(&bytes).unwrap().count();
    assert_eq!(n, expected.len());
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn drop_without_finish_writes_the_summary() {
    let path = tmp("dropped.mcap");
    {
        let mut bag = BagWriter::create(&path).unwrap();
        let ch = bag
            .add_topic(
                "/clock",
                "rosgraph_msgs/msg/Clock",
                &ros2msg_schema(ROSGRAPH_MSGS_CLOCK, &[BUILTIN_INTERFACES_TIME]),
                &BTreeMap::new(),
            )
            .unwrap();
        for k in 0..10u32 {
            let mut cdr = vec![0, 1, 0, 0];
            cdr.extend_from_slice(&(k as i32).to_le_bytes());
            cdr.extend_from_slice(&0u32.to_le_bytes());
            bag.write(ch, k, k as u64 * 1_000_000_000, k as u64 * 1_000_000_000, &cdr)
                .unwrap();
        }
    }
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert_eq!(summary.stats.unwrap().message_count, 10);
    assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 10);
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_crash_leaves_the_flushed_chunks_readable() {
    let path = tmp("crashed.mcap");
    let schema = ros2msg_schema(AGENT_STATE, &[BUILTIN_INTERFACES_TIME]);
    let mut bag = BagWriter::create(&path).unwrap();
    let ch = bag
        .add_topic("/leader/state", "mas_msgs/msg/AgentState", &schema, &BTreeMap::new())
        .unwrap();
    for k in 0..100u64 {
        bag.write(ch, k as u32, k, k, &agent_state_cdr(0, k as u32, k, 0, &[1.0]))
            .unwrap();
    }
    bag.flush().unwrap();
    for k in 100..150u64 {
        bag.write(ch, k as u32, k, k, &agent_state_cdr(0, k as u32, k, 0, &[1.0]))
            .unwrap();
    }
    // no finish, no drop: as if the process died here
    std::mem::forget(bag);
    let bytes = std::fs::read(&path).unwrap();
    assert!(mcap::Summary::read(&bytes).is_err() || mcap::Summary::read(&bytes).unwrap().is_none());
    let mut ok = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        match m {
            Ok(m) => {
                assert_eq!(m.log_time, ok);
                ok += 1;
            }
            Err(_) => break,
        }
    }
    assert_eq!(ok, 100, "the flushed chunk is readable");
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn write_flushes_by_itself_after_the_interval() {
    let path = tmp("interval.mcap");
    let schema = ros2msg_schema(AGENT_STATE, &[BUILTIN_INTERFACES_TIME]);
    let mut bag = BagWriter::create(&path).unwrap();
    let ch = bag
        .add_topic("/leader/state", "mas_msgs/msg/AgentState", &schema, &BTreeMap::new())
        .unwrap();
    let on_disk = || {
        let bytes = std::fs::read(&path).unwrap();
        mcap::MessageStream::new(&bytes)
            .unwrap()
            .take_while(|m| m.is_ok())
            .count()
    };
    bag.write(ch, 0, 0, 0, &agent_state_cdr(0, 0, 0, 0, &[1.0])).unwrap();
    assert_eq!(on_disk(), 0, "still in the open chunk");
    std::thread::sleep(FLUSH_INTERVAL + Duration::from_millis(50));
    bag.write(ch, 1, 1, 1, &agent_state_cdr(0, 1, 1, 0, &[2.0])).unwrap();
    assert_eq!(on_disk(), 2, "the chunk was closed and flushed");
    bag.finish().unwrap();
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn errors_name_the_file_and_the_cause() {
    let missing = Path::new("/nonexistent-dir-for-bag-test/run.mcap");
    let e = BagWriter::create(missing).unwrap_err();
    let s = e.to_string();
    assert!(
        s.contains("/nonexistent-dir-for-bag-test/run.mcap") && s.contains("create"),
        "{s}"
    );
    assert!(std::error::Error::source(&e).is_some());

    let path = tmp("errors.mcap");
    let schema = ros2msg_schema(AGENT_STATE, &[BUILTIN_INTERFACES_TIME]);
    let mut bag = BagWriter::create(&path).unwrap();
    let a = bag
        .add_topic("/a", "mas_msgs/msg/AgentState", &schema, &BTreeMap::new())
        .unwrap();
    assert_eq!(
        bag.add_topic("/a", "mas_msgs/msg/AgentState", &schema, &BTreeMap::new())
            .unwrap(),
        a
    );
    let e = bag
        .add_topic("/a", "mas_msgs/msg/Control", CONTROL, &BTreeMap::new())
        .unwrap_err();
    assert!(matches!(e, BagError::TopicConflict { .. }), "{e}");
    let e = bag
        .add_topic("/b", "mas_msgs/msg/AgentState", AGENT_STATE, &BTreeMap::new())
        .unwrap_err();
    assert!(matches!(e, BagError::SchemaConflict { .. }), "{e}");
    assert!(e.to_string().contains("errors.mcap"), "{e}");
    assert!(matches!(
        bag.add_topic("", "x/msg/Y", "", &BTreeMap::new()).unwrap_err(),
        BagError::BadName { .. }
    ));
    let e = bag.write(a + 7, 0, 0, 0, &[0, 1, 0, 0]).unwrap_err();
    assert!(matches!(e, BagError::UnknownChannel { .. }), "{e}");
    let e = bag.write(a, 0, 0, 0, &[0, 1]).unwrap_err();
    assert!(matches!(e, BagError::BadCdr { len: 2, .. }), "{e}");
    bag.write(a, 0, 5, 5, &agent_state_cdr(0, 5, 0, 0, &[])).unwrap();
    bag.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert_eq!(summary.schemas.len(), 1);
    assert_eq!(summary.channels.len(), 1);
    assert_eq!(summary.stats.unwrap().message_count, 1);
    std::fs::remove_file(&path).unwrap();
}
