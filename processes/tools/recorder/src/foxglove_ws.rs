//! The Foxglove WebSocket protocol (subprotocol `foxglove.websocket.v1`),
//! the server's side of what `forkmesh view` speaks: its JSON messages
//! (serverInfo, advertise, status), the binary messageData frame, and one
//! client's subscriptions. Pure: text and bytes in, text and bytes out; the
//! sockets are [`crate::view`]'s.
//!
//! Only what a viewer needs: no client publishing, parameters or services
//! (the server announces no capability), so a client's advertise or
//! binary message is answered with an error status and changes nothing.

use crate::foxglove;
use serde_json::{Value, json};
use std::collections::BTreeMap;

/// The WebSocket subprotocol a client must offer.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// The binary opcode of a messageData frame (server to client).
pub const MESSAGE_DATA: u8 = 0x01;

/// Status levels (the protocol's, not foxglove.Log's).
pub mod status_level {
    pub const INFO: u8 = 0;
    pub const WARNING: u8 = 1;
    pub const ERROR: u8 = 2;
}

/// A channel the server advertises: one of [`foxglove::CHANNELS`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channel {
    pub id: u32,
    pub topic: &'static str,
    pub schema_name: &'static str,
}

/// The channels of the Foxglove topics in `topics` (all of
/// [`foxglove::CHANNELS`] that are asked), ids from 1 in that order: the
/// same id for the same channel in every run, as the protocol allows.
pub fn channels(topics: &[&str]) -> Vec<Channel> {
    foxglove::CHANNELS
        .iter()
        .zip(1..)
        .filter(|((topic, _), _)| topics.contains(topic))
        .map(|(&(topic, schema_name), id)| Channel {
            id,
            topic,
            schema_name,
        })
        .collect()
}

/// serverInfo, sent first on every connection.
pub fn server_info(name: &str, session_id: &str) -> String {
    json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": [],
        "metadata": {},
        "sessionId": session_id,
    })
    .to_string()
}

/// advertise of `channels`: JSON messages, each with the recorder's JSON
/// schema ([`foxglove::schema`]) as a string, schema encoding `jsonschema`.
pub fn advertise(channels: &[Channel]) -> String {
    let list: Vec<Value> = channels
        .iter()
        .map(|c| {
            json!({
                "id": c.id,
                "topic": c.topic,
                "encoding": "json",
                "schemaName": c.schema_name,
                "schema": foxglove::schema(c.schema_name).to_string(),
                "schemaEncoding": "jsonschema",
            })
        })
        .collect();
    json!({ "op": "advertise", "channels": list }).to_string()
}

/// A status message for the client.
pub fn status(level: u8, message: &str) -> String {
    json!({ "op": "status", "level": level, "message": message }).to_string()
}

/// A messageData frame: opcode, subscription id (u32), timestamp in ns
/// (u64), both little-endian, then the message's bytes.
pub fn message_data(subscription: u32, timestamp_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut frame = Vec::with_capacity(1 + 4 + 8 + payload.len());
    frame.push(MESSAGE_DATA);
    frame.extend_from_slice(&subscription.to_le_bytes());
    frame.extend_from_slice(&timestamp_ns.to_le_bytes());
    frame.extend_from_slice(payload);
    frame
}

/// One client's subscriptions: subscription id (the client's choice) to
/// channel id, at most one per channel.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Session {
    subscriptions: BTreeMap<u32, u32>,
}

impl Session {
    /// The client's subscription to `channel`, if it has one.
    pub fn subscription(&self, channel: u32) -> Option<u32> {
        self.subscriptions
            .iter()
            .find(|&(_, &c)| c == channel)
            .map(|(&s, _)| s)
    }

    pub fn is_subscribed(&self, channel: u32) -> bool {
        self.subscription(channel).is_some()
    }

    pub fn len(&self) -> usize {
        self.subscriptions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.subscriptions.is_empty()
    }

    /// Apply one text message of the client; the status messages to send
    /// back (none when all went well). Nothing a client sends panics or
    /// changes another subscription than the ones it names.
    pub fn handle(&mut self, text: &str, channels: &[Channel]) -> Vec<String> {
        let Ok(msg) = serde_json::from_str::<Value>(text) else {
            return vec![status(status_level::ERROR, "not a JSON message")];
        };
        match msg["op"].as_str() {
            Some("subscribe") => self.subscribe(&msg["subscriptions"], channels),
            Some("unsubscribe") => self.unsubscribe(&msg["subscriptionIds"]),
            Some(op) => vec![status(
                status_level::ERROR,
                &format!("op `{op}` is not supported by this server (capabilities: none)"),
            )],
            None => vec![status(status_level::ERROR, "a message without `op`")],
        }
    }

    fn subscribe(&mut self, list: &Value, channels: &[Channel]) -> Vec<String> {
        let Some(list) = list.as_array() else {
            return vec![status(
                status_level::ERROR,
                "subscribe: no `subscriptions` array",
            )];
        };
        let mut replies = Vec::new();
        for s in list {
            let (Some(id), Some(channel)) = (u32_of(&s["id"]), u32_of(&s["channelId"])) else {
                replies.push(status(
                    status_level::ERROR,
                    &format!("subscribe: `id` and `channelId` must be u32: {s}"),
                ));
                continue;
            };
            if !channels.iter().any(|c| c.id == channel) {
                replies.push(status(
                    status_level::ERROR,
                    &format!("subscribe: no channel {channel}"),
                ));
            } else if self.subscriptions.contains_key(&id) {
                replies.push(status(
                    status_level::ERROR,
                    &format!("subscribe: subscription id {id} is in use"),
                ));
            } else if let Some(other) = self.subscription(channel) {
                replies.push(status(
                    status_level::ERROR,
                    &format!("subscribe: channel {channel} is already subscription {other}"),
                ));
            } else {
                self.subscriptions.insert(id, channel);
            }
        }
        replies
    }

    fn unsubscribe(&mut self, ids: &Value) -> Vec<String> {
        let Some(ids) = ids.as_array() else {
            return vec![status(
                status_level::ERROR,
                "unsubscribe: no `subscriptionIds` array",
            )];
        };
        let mut replies = Vec::new();
        for id in ids {
            match u32_of(id) {
                Some(id) if self.subscriptions.remove(&id).is_some() => {}
                _ => replies.push(status(
                    status_level::WARNING,
                    &format!("unsubscribe: no subscription {id}"),
                )),
            }
        }
        replies
    }
}

fn u32_of(v: &Value) -> Option<u32> {
    v.as_u64().and_then(|n| u32::try_from(n).ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all() -> Vec<Channel> {
        let topics: Vec<&str> = foxglove::CHANNELS.iter().map(|c| c.0).collect();
        channels(&topics)
    }

    #[test]
    fn channels_keep_their_ids_when_some_are_left_out() {
        let all = all();
        assert_eq!(all.len(), foxglove::CHANNELS.len());
        assert_eq!(all[0].id, 1);
        let some = channels(&["/scan", "/pose"]);
        assert_eq!(some.len(), 2);
        assert_eq!(some[0].topic, "/pose");
        let scan = all.iter().find(|c| c.topic == "/scan").unwrap();
        assert_eq!(some[1], *scan);
    }

    #[test]
    fn advertise_carries_each_channels_schema_as_a_json_string() {
        let a: Value = serde_json::from_str(&advertise(&all())).unwrap();
        assert_eq!(a["op"], "advertise");
        let list = a["channels"].as_array().unwrap();
        assert_eq!(list.len(), foxglove::CHANNELS.len());
        for c in list {
            assert_eq!(c["encoding"], "json");
            assert_eq!(c["schemaEncoding"], "jsonschema");
            let schema: Value = serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
            assert_eq!(schema["title"], c["schemaName"]);
        }
        let info: Value = serde_json::from_str(&server_info("forkmesh", "7")).unwrap();
        assert_eq!(info["op"], "serverInfo");
        assert_eq!(info["capabilities"], json!([]));
    }

    #[test]
    fn a_message_data_frame_is_opcode_subscription_timestamp_payload() {
        let f = message_data(0x0102_0304, 0x1122_3344_5566_7788, b"{}");
        assert_eq!(
            f,
            [
                0x01, 0x04, 0x03, 0x02, 0x01, 0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11, b'{',
                b'}'
            ]
        );
    }

    #[test]
    fn subscribe_and_unsubscribe_follow_the_spec() {
        let ch = all();
        let mut s = Session::default();
        let r = s.handle(
            r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":1},{"id":5,"channelId":4}]}"#,
            &ch,
        );
        assert!(r.is_empty(), "{r:?}");
        assert_eq!((s.subscription(1), s.subscription(4)), (Some(0), Some(5)));
        assert!(!s.is_subscribed(2));
        // An id in use, a channel subscribed twice, an unknown channel, a
        // bad id: each refused with a status, nothing else changed.
        let r = s.handle(
            r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":2},{"id":9,"channelId":1},{"id":3,"channelId":99},{"id":-1,"channelId":2}]}"#,
            &ch,
        );
        assert_eq!(r.len(), 4, "{r:?}");
        assert!(r.iter().all(|m| m.contains("\"level\":2")));
        assert_eq!(s.len(), 2);
        let r = s.handle(r#"{"op":"unsubscribe","subscriptionIds":[0, 77]}"#, &ch);
        assert_eq!(r.len(), 1, "the unknown id is warned about: {r:?}");
        assert_eq!(s.subscription(1), None);
        assert_eq!(s.subscription(4), Some(5));
        // The id can be used again after its unsubscribe.
        assert!(
            s.handle(
                r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":2}]}"#,
                &ch
            )
            .is_empty()
        );
        assert_eq!(s.subscription(2), Some(0));
    }

    #[test]
    fn what_the_server_does_not_support_is_answered_not_obeyed() {
        let ch = all();
        let mut s = Session::default();
        for text in [
            "not json",
            "[]",
            r#"{"op":"advertise","channels":[]}"#,
            r#"{"op":"subscribe"}"#,
            r#"{"op":"unsubscribe","subscriptionIds":"x"}"#,
        ] {
            let r = s.handle(text, &ch);
            assert_eq!(r.len(), 1, "{text}: {r:?}");
            assert!(r[0].contains("\"op\":\"status\""), "{r:?}");
        }
        assert!(s.is_empty());
    }
}
