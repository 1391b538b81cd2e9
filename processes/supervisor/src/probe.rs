//! Readiness: how the supervisor sees that a started child is ready, by
//! the first valid sample stamped after its start on the topic its
//! config/mesh.toml entry names (`ready_topic`), or by its first heartbeat.

use anyhow::Result;
use shared::ipc::{Mesh, Sub};
use shared::msg::{Pallet, Pose, Scan, SimTruth, VehicleState};
use shared::topics::{self, ReadyTopic};

/// How a readiness probe recognises the first fresh sample.
pub enum Probe {
    Heartbeat,
    Pose(Sub<Pose>),
    Scan(Sub<Scan>),
    Vehicle(Sub<VehicleState>),
    Pallet(Sub<Pallet>),
    Truth(Sub<SimTruth>),
}

impl Probe {
    pub fn open(mesh: &Mesh, topic: Option<&str>) -> Result<Self> {
        let Some(name) = topic else {
            return Ok(Probe::Heartbeat);
        };
        let topic =
            ReadyTopic::parse(name).ok_or_else(|| anyhow::anyhow!("unknown ready topic {name}"))?;
        Ok(match topic {
            ReadyTopic::Pose => Probe::Pose(mesh.subscriber(topics::POSE)?),
            ReadyTopic::Scan => Probe::Scan(mesh.subscriber(topics::SCAN)?),
            ReadyTopic::Vehicle => Probe::Vehicle(mesh.subscriber(topics::VEHICLE)?),
            ReadyTopic::Pallet => Probe::Pallet(mesh.subscriber(topics::PALLET)?),
            ReadyTopic::SimTruth => Probe::Truth(mesh.subscriber(topics::SIM_TRUTH)?),
        })
    }

    /// The listener whose wake-up may mean ready: the topic's (None for
    /// heartbeat readiness: the heartbeat's listener is the one).
    pub fn listener(&self) -> Option<&shared::ipc::EventListener> {
        match self {
            Probe::Heartbeat => None,
            Probe::Pose(s) => Some(s.listener()),
            Probe::Scan(s) => Some(s.listener()),
            Probe::Vehicle(s) => Some(s.listener()),
            Probe::Pallet(s) => Some(s.listener()),
            Probe::Truth(s) => Some(s.listener()),
        }
    }

    /// A valid sample stamped after `since_ns` arrived (or, for heartbeat
    /// readiness, a beat was seen).
    pub fn ready(&self, since_ns: u64, beat_seen: bool) -> bool {
        if let Some(l) = self.listener() {
            // Its wake-ups are consumed here, or the wait would spin on them.
            let _ = l.try_wait(|_| {});
        }
        let fresh = |stamp: u64| stamp >= since_ns;
        match self {
            Probe::Heartbeat => beat_seen,
            Probe::Pose(s) => s
                .latest()
                .ok()
                .flatten()
                .is_some_and(|p| p.valid && fresh(p.stamp_ns)),
            Probe::Scan(s) => s
                .latest()
                .ok()
                .flatten()
                .is_some_and(|p| p.is_valid() && fresh(p.stamp_ns)),
            Probe::Vehicle(s) => s.latest().ok().flatten().is_some_and(|p| fresh(p.stamp_ns)),
            Probe::Pallet(s) => s.latest().ok().flatten().is_some_and(|p| fresh(p.stamp_ns)),
            Probe::Truth(s) => s.latest().ok().flatten().is_some_and(|p| fresh(p.stamp_ns)),
        }
    }
}
