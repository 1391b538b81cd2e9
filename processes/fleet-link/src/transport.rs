//! The Zenoh session of a fleet process: peer mode, the endpoints given and
//! nothing found by multicast, so that a test's fleet on loopback (its own
//! port) never meets another's. A peer that connects keeps retrying in the
//! background (Zenoh's default for peers), so a vehicle may start before
//! its manager.

use anyhow::{Result, anyhow};
use zenoh::Wait;
use zenoh::{handlers::FifoChannelHandler, pubsub::Subscriber, sample::Sample};

/// A session listening on `listen` (the manager's endpoint; empty: Zenoh's
/// default, a free port) and connecting to `connect` (the vehicles').
pub fn open(listen: &[String], connect: &[String]) -> Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow!("zenoh config {key} = {value}: {e}"))
    };
    set(&mut c, "mode", "\"peer\"".into())?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    // A lost manager is found again within a second, not four. (`retry`
    // is absent from the default config: set as a whole, not key by key.)
    set(
        &mut c,
        "connect/retry",
        r#"{ "period_max_ms": 1000 }"#.into(),
    )?;
    if !listen.is_empty() {
        set(&mut c, "listen/endpoints", serde_json::to_string(listen)?)?;
    }
    if !connect.is_empty() {
        set(&mut c, "connect/endpoints", serde_json::to_string(connect)?)?;
    }
    zenoh::open(c).wait().map_err(|e| {
        anyhow!("open the Zenoh session (listen {listen:?}, connect {connect:?}): {e}")
    })
}

/// A JSON message as the bytes of a Zenoh payload.
pub fn json<T: serde::Serialize>(value: &T) -> Result<Vec<u8>> {
    Ok(serde_json::to_vec(value)?)
}

/// A subscriber's payloads received since the last look, oldest first.
pub fn drain(s: &Subscriber<FifoChannelHandler<Sample>>) -> Result<Vec<Vec<u8>>> {
    let mut all = Vec::new();
    while let Some(sample) = s.try_recv().map_err(|e| anyhow!("zenoh: {e}"))? {
        all.push(sample.payload().to_bytes().into_owned());
    }
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every key set above is one Zenoh knows (a wrong one fails only when
    /// the process opens its session, as `connect/retry/period_max_ms` did).
    #[test]
    fn a_session_opens_with_these_settings() {
        let s = open(&["tcp/127.0.0.1:0".into()], &["tcp/127.0.0.1:9".into()]).unwrap();
        s.close().wait().unwrap();
    }

    #[test]
    fn drain_hands_over_every_payload_oldest_first() {
        let s = open(&["tcp/127.0.0.1:0".into()], &[]).unwrap();
        let key = "forkmesh/test/drain";
        let sub = s.declare_subscriber(key).wait().unwrap();
        assert!(drain(&sub).unwrap().is_empty());
        s.put(key, "one").wait().unwrap();
        s.put(key, "two").wait().unwrap();
        let mut got = Vec::new();
        for _ in 0..100 {
            got.extend(drain(&sub).unwrap());
            if got.len() >= 2 {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        assert_eq!(got, [b"one".to_vec(), b"two".to_vec()]);
        s.close().wait().unwrap();
    }
}
