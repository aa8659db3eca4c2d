//! The Foxglove WebSocket protocol v1 (subprotocol `foxglove.websocket.v1`,
//! github.com/foxglove/ws-protocol docs/spec.md), the server's part a live view needs: the JSON
//! ops serverInfo, advertise and status; the binary Message Data (0x01) and Time (0x02) frames,
//! integers little-endian; and a client's subscribe and unsubscribe. Pure: bytes and strings in
//! and out, the socket is `server.rs`'s.

use mas_msgs::topics::TopicId;
use mas_msgs::{AgentState, Clock, Control, ControllerState, RosMessageType};
use serde::Serialize;
use std::collections::BTreeMap;

/// The WebSocket subprotocol a client must offer.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
const OP_MESSAGE_DATA: u8 = 0x01;
const OP_TIME: u8 = 0x02;

/// A server channel as the Advertise op lists it: one ROS topic, CDR messages, its ros2msg
/// schema (the concatenated form rosbag2 and MCAP store).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct Channel {
    pub id: u32,
    pub topic: String,
    pub encoding: &'static str,
    pub schema_name: String,
    pub schema: String,
    pub schema_encoding: &'static str,
}

/// The channels of a run with `followers` followers: every topic ([`TopicId::all`]), ids from 1
/// in that order.
pub fn channels(followers: u32) -> Vec<Channel> {
    TopicId::all(followers)
        .into_iter()
        .zip(1..)
        .map(|(t, id)| {
            let (schema_name, schema) = match t {
                TopicId::LeaderState | TopicId::FollowerState(_) | TopicId::FollowerMeasurement(_) => {
                    (AgentState::ros_type(), AgentState::schema_text())
                }
                TopicId::FollowerControl(_) => (Control::ros_type(), Control::schema_text()),
                TopicId::FollowerControllerState(_) => (ControllerState::ros_type(), ControllerState::schema_text()),
                TopicId::Clock => (Clock::ros_type(), Clock::schema_text()),
            };
            Channel {
                id,
                topic: t.name(),
                encoding: "cdr",
                schema_name,
                schema,
                schema_encoding: "ros2msg",
            }
        })
        .collect()
}

/// The Server Info op: the `time` capability (Time frames carry the run's simulated time).
pub fn server_info(name: &str, session_id: &str, metadata: &BTreeMap<String, String>) -> String {
    serde_json::json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": ["time"],
        "metadata": metadata,
        "sessionId": session_id,
    })
    .to_string()
}

/// The Advertise op of `channels`.
pub fn advertise(channels: &[Channel]) -> String {
    serde_json::json!({"op": "advertise", "channels": channels}).to_string()
}

/// Status levels of the Status op.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Info = 0,
    Warning = 1,
    Error = 2,
}

/// The Status op.
pub fn status(level: Level, message: &str) -> String {
    serde_json::json!({"op": "status", "level": level as u8, "message": message}).to_string()
}

/// A Message Data frame: opcode 0x01, subscription id (u32), receive timestamp [ns] (u64),
/// the payload.
pub fn message_data(subscription: u32, timestamp_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut f = Vec::with_capacity(13 + payload.len());
    f.push(OP_MESSAGE_DATA);
    f.extend_from_slice(&subscription.to_le_bytes());
    f.extend_from_slice(&timestamp_ns.to_le_bytes());
    f.extend_from_slice(payload);
    f
}

/// A Time frame: opcode 0x02, the server's time [ns] (u64).
pub fn time(timestamp_ns: u64) -> Vec<u8> {
    let mut f = Vec::with_capacity(9);
    f.push(OP_TIME);
    f.extend_from_slice(&timestamp_ns.to_le_bytes());
    f
}

/// One client's subscriptions: subscription id -> channel id, at most one per channel (the
/// spec's rule).
#[derive(Debug, Default)]
pub struct Session {
    subs: BTreeMap<u32, u32>,
    by_channel: BTreeMap<u32, u32>,
}

/// What a text op from a client was: the status messages to send back (empty when all was
/// well).
impl Session {
    /// The subscription of channel `channel`, if the client has one.
    pub fn subscription(&self, channel: u32) -> Option<u32> {
        self.by_channel.get(&channel).copied()
    }

    /// How many subscriptions the client holds.
    pub fn len(&self) -> usize {
        self.subs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.subs.is_empty()
    }

    /// Handles one text message of the client against the advertised `channels`; the Status
    /// ops to send back, each naming what was wrong. The valid entries of a message are applied
    /// even when others in it are not.
    pub fn handle_text(&mut self, text: &str, channels: &[Channel]) -> Vec<String> {
        let err = |m: String| vec![status(Level::Error, &m)];
        let v: serde_json::Value = match serde_json::from_str(text) {
            Ok(v) => v,
            Err(e) => return err(format!("malformed JSON: {e}; expected an object with an \"op\" field")),
        };
        let Some(op) = v.get("op") else {
            return err("message without \"op\": expected {\"op\": \"subscribe\" | \"unsubscribe\", ...}".into());
        };
        match op.as_str() {
            Some("subscribe") => self.subscribe(&v, channels),
            Some("unsubscribe") => self.unsubscribe(&v),
            Some(other) => err(format!(
                "unknown op \"{other}\": this server (capabilities [\"time\"]) takes \"subscribe\" and \"unsubscribe\""
            )),
            None => err(format!("\"op\" is {op}, expected a string")),
        }
    }

    fn subscribe(&mut self, v: &serde_json::Value, channels: &[Channel]) -> Vec<String> {
        let Some(list) = v.get("subscriptions").and_then(|s| s.as_array()) else {
            return vec![status(
                Level::Error,
                "subscribe: \"subscriptions\" missing or not an array of {\"id\", \"channelId\"}",
            )];
        };
        let mut out = Vec::new();
        for (i, s) in list.iter().enumerate() {
            let field = |name: &str| s.get(name).and_then(|x| x.as_u64()).and_then(|x| u32::try_from(x).ok());
            let (Some(id), Some(ch)) = (field("id"), field("channelId")) else {
                out.push(status(
                    Level::Error,
                    &format!("subscribe: subscriptions[{i}] is {s}, expected {{\"id\": u32, \"channelId\": u32}}"),
                ));
                continue;
            };
            if !channels.iter().any(|c| c.id == ch) {
                out.push(status(
                    Level::Error,
                    &format!(
                        "subscribe: unknown channel id {ch} (subscription {id}); advertised are 1..={}",
                        channels.len()
                    ),
                ));
            } else if let Some(old) = self.subs.get(&id) {
                out.push(status(
                    Level::Error,
                    &format!(
                        "subscribe: duplicate subscription id {id} (in use for channel {old}); unsubscribe it first"
                    ),
                ));
            } else if let Some(old) = self.by_channel.get(&ch) {
                out.push(status(
                    Level::Error,
                    &format!("subscribe: channel {ch} is subscribed already (subscription {old}); one subscription per channel"),
                ));
            } else {
                self.subs.insert(id, ch);
                self.by_channel.insert(ch, id);
            }
        }
        out
    }

    fn unsubscribe(&mut self, v: &serde_json::Value) -> Vec<String> {
        let Some(list) = v.get("subscriptionIds").and_then(|s| s.as_array()) else {
            return vec![status(
                Level::Error,
                "unsubscribe: \"subscriptionIds\" missing or not an array of u32",
            )];
        };
        let mut out = Vec::new();
        for x in list {
            match x.as_u64().and_then(|x| u32::try_from(x).ok()) {
                Some(id) => match self.subs.remove(&id) {
                    Some(ch) => {
                        self.by_channel.remove(&ch);
                    }
                    None => out.push(status(Level::Warning, &format!("unsubscribe: no subscription {id}"))),
                },
                None => out.push(status(
                    Level::Error,
                    &format!("unsubscribe: subscription id {x}, expected a u32"),
                )),
            }
        }
        out
    }
}

/// The Status op for a binary message from a client: this server takes none.
pub fn binary_refused(len: usize) -> String {
    status(
        Level::Error,
        &format!(
            "binary message of {len} bytes refused: this server has no \"clientPublish\" or \"services\" capability"
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn message(s: &str) -> (u64, String) {
        let v: serde_json::Value = serde_json::from_str(s).unwrap();
        assert_eq!(v["op"], "status");
        (v["level"].as_u64().unwrap(), v["message"].as_str().unwrap().to_string())
    }

    #[test]
    fn channels_are_every_topic_with_its_ros2msg_schema() {
        let c = channels(4);
        assert_eq!(c.len(), 4 * 4 + 2);
        assert_eq!(c.iter().map(|c| c.id).collect::<Vec<_>>(), (1..=18).collect::<Vec<_>>());
        assert_eq!(
            (c[0].topic.as_str(), c[0].schema_name.as_str()),
            ("/clock", "rosgraph_msgs/msg/Clock")
        );
        let cs = c.iter().find(|c| c.topic == "/follower_3/controller_state").unwrap();
        assert_eq!(cs.schema_name, "mas_msgs/msg/ControllerState");
        assert_eq!(cs.schema, ControllerState::schema_text());
        assert!(cs
            .schema
            .contains("\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"));
        let v: serde_json::Value = serde_json::from_str(&advertise(&c[..1])).unwrap();
        assert_eq!(v["channels"][0]["schemaEncoding"], "ros2msg");
        assert_eq!(v["channels"][0]["encoding"], "cdr");
        assert_eq!(v["channels"][0]["schemaName"], "rosgraph_msgs/msg/Clock");
    }

    #[test]
    fn binary_frames_are_little_endian_as_the_spec_lays_them_out() {
        assert_eq!(
            message_data(0x0403_0201, 0x0c0b_0a09_0807_0605, &[0xaa, 0xbb]),
            [1, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 0xaa, 0xbb]
        );
        assert_eq!(time(1_000_000_001), [2, 0x01, 0xca, 0x9a, 0x3b, 0, 0, 0, 0]);
        let v: serde_json::Value = serde_json::from_str(&server_info("/live", "7", &BTreeMap::new())).unwrap();
        assert_eq!(v["capabilities"], serde_json::json!(["time"]));
        assert_eq!(v["op"], "serverInfo");
    }

    #[test]
    fn subscriptions_follow_the_spec_and_bad_ops_are_named() {
        let c = channels(2);
        let mut s = Session::default();
        let r = s.handle_text(
            r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":3},{"id":8,"channelId":99}]}"#,
            &c,
        );
        assert_eq!(s.subscription(3), Some(7));
        assert_eq!(r.len(), 1);
        assert_eq!(
            message(&r[0]),
            (
                2,
                "subscribe: unknown channel id 99 (subscription 8); advertised are 1..=10".into()
            )
        );
        let r = s.handle_text(r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":4}]}"#, &c);
        assert_eq!(
            message(&r[0]).1,
            "subscribe: duplicate subscription id 7 (in use for channel 3); unsubscribe it first"
        );
        let r = s.handle_text(r#"{"op":"subscribe","subscriptions":[{"id":9,"channelId":3}]}"#, &c);
        assert!(message(&r[0]).1.contains("channel 3 is subscribed already"), "{r:?}");
        assert_eq!((s.len(), s.subscription(4)), (1, None));
        assert!(s
            .handle_text(r#"{"op":"unsubscribe","subscriptionIds":[7]}"#, &c)
            .is_empty());
        assert_eq!((s.len(), s.subscription(3)), (0, None));
        let r = s.handle_text(r#"{"op":"unsubscribe","subscriptionIds":[7]}"#, &c);
        assert_eq!(message(&r[0]), (1, "unsubscribe: no subscription 7".into()));
        let r = s.handle_text("{not json", &c);
        assert!(message(&r[0]).1.starts_with("malformed JSON: "), "{r:?}");
        let r = s.handle_text(r#"{"op":"getParameters","parameterNames":[]}"#, &c);
        assert!(message(&r[0]).1.starts_with("unknown op \"getParameters\""), "{r:?}");
        let r = s.handle_text(r#"{"op":"subscribe","subscriptions":[{"id":-1,"channelId":1}]}"#, &c);
        assert!(message(&r[0]).1.contains("subscriptions[0]"), "{r:?}");
        let r = s.handle_text(r#"[1,2]"#, &c);
        assert!(message(&r[0]).1.contains("without \"op\""), "{r:?}");
        assert!(s.is_empty());
    }
}
