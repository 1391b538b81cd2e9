//! What a restarted action process needs in its first cycle: the newest
//! sample of each of its inputs, as its predecessor took them.
//!
//! A new subscriber of an iceoryx2 topic gets the topic's newest sample
//! (history 1) only when the publisher next sends: the sequencer's refresh
//! up to 50 ms later, a NAV200 fix up to 125 ms (8 Hz), a scan up to 100 ms.
//! Until then a successor has no command to follow, no pose and no scan: it
//! would stand, or stop a truck that its predecessor was driving (a stale
//! scan is a protective stop). So the action process writes these samples to
//! its checkpoint whenever one changes (off the control loop, the newest
//! winning: [`shared::checkpoint::Background`]), and its successor takes
//! them in its first step as if the topics had handed them over at once.
//!
//! Nothing is trusted for being carried: the stamps are the senders' own, so
//! the command, pose, scan and vehicle deadlines judge a carried sample like
//! any other, and a carry left by a predecessor that was frozen for a second
//! is stale, a protective stop. The estimate is rebuilt from the carried fix
//! and odometry, not copied: it may differ from the predecessor's by what
//! the fix filter had blended in since that fix (millimetres at the speeds
//! of a mission), until the next fix.

use serde::{Deserialize, Serialize};
use shared::checkpoint::Consistent;
use shared::msg::{ActionCommand, Pose, Scan, VehicleState};
use shared::validate::Validate;

/// The newest input samples the action process took.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Carry {
    pub command: Option<ActionCommand>,
    pub vehicle: Option<VehicleState>,
    pub pose: Option<Pose>,
    pub scan: Option<Scan>,
}

impl Carry {
    /// The checkpoint's name in the domain's state folder.
    pub const NAME: &'static str = "action-carry";

    /// One line for the log: what was carried and how old, at `now_ns`.
    pub fn describe(&self, now_ns: u64) -> String {
        let age = |stamp: u64| {
            format!(
                "{:.0} ms old",
                shared::clock::age_ns(stamp, now_ns) as f64 * 1e-6
            )
        };
        let mut parts = Vec::new();
        if let Some(c) = &self.command {
            parts.push(format!("command {} ({})", c.seq, age(c.stamp_ns)));
        }
        if let Some(p) = &self.pose {
            parts.push(format!("pose {}", age(p.stamp_ns)));
        }
        if let Some(s) = &self.scan {
            parts.push(format!("scan {}", age(s.stamp_ns)));
        }
        if let Some(v) = &self.vehicle {
            parts.push(format!("vehicle {}", age(v.stamp_ns)));
        }
        if parts.is_empty() {
            "nothing".into()
        } else {
            parts.join(", ")
        }
    }
}

impl Consistent for Carry {
    /// Each sample passes the checks its topic's port applies.
    fn check(&self) -> Result<(), String> {
        fn valid<T: Validate>(what: &str, v: Option<&T>) -> Result<(), String> {
            v.map_or(Ok(()), |v| v.check().map_err(|e| format!("{what}: {e}")))
        }
        valid("command", self.command.as_ref())?;
        valid("vehicle", self.vehicle.as_ref())?;
        valid("pose", self.pose.as_ref())?;
        valid("scan", self.scan.as_ref())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::checkpoint::{decode, encode};

    #[test]
    fn a_carry_round_trips_and_a_broken_one_is_refused() {
        let mut scan = Scan {
            stamp_ns: 7,
            ..Default::default()
        };
        scan.ranges_mm[681] = 4095;
        let carry = Carry {
            command: Some(ActionCommand {
                stamp_ns: 5,
                seq: 3,
                mode: shared::msg::ActionMode::Path as u8,
                via_count: 2,
                ..Default::default()
            }),
            vehicle: Some(VehicleState {
                stamp_ns: 6,
                speed_mps: 0.7,
                ..Default::default()
            }),
            pose: Some(Pose {
                stamp_ns: 4,
                x_m: 1.5,
                valid: true,
                ..Default::default()
            }),
            scan: Some(scan),
        };
        let bytes = encode(&carry).unwrap();
        // Compared as bytes: the command's fork set-point is NaN (hold).
        let back = decode::<Carry>(&bytes).unwrap();
        assert_eq!(encode(&back).unwrap(), bytes);
        assert_eq!(back.scan.as_ref().unwrap().ranges_mm[681], 4095);
        // A pose that decodes but that no port would pass.
        let mut broken = carry;
        broken.pose.as_mut().unwrap().x_m = f64::NAN;
        let err = decode::<Carry>(&encode(&broken).unwrap()).unwrap_err();
        assert!(err.contains("pose"), "{err}");
        assert!(decode::<Carry>(&bytes[..bytes.len() / 2]).is_err());
    }
}
