//! Every service name and its payload type, declared once. A process never
//! spells a service name itself; it passes one of these to `shared::ipc`.

use crate::msg::*;
use std::marker::PhantomData;

/// A publish-subscribe topic with a same-named event service.
pub struct Topic<T> {
    pub name: &'static str,
    /// Samples a subscriber keeps: 1 for "the latest value", more for a topic
    /// whose every sample counts (transitions).
    pub buffer: usize,
    _payload: PhantomData<fn() -> T>,
}

impl<T> Topic<T> {
    pub const fn new(name: &'static str) -> Self {
        Self::with_buffer(name, qos::SUBSCRIBER_BUFFER)
    }

    pub const fn with_buffer(name: &'static str, buffer: usize) -> Self {
        Self {
            name,
            buffer,
            _payload: PhantomData,
        }
    }
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Topic<T> {}

pub const POSE: Topic<Pose> = Topic::new("forkmesh/resource/pose");
pub const SCAN: Topic<Scan> = Topic::new("forkmesh/resource/scan");
pub const VEHICLE: Topic<VehicleState> = Topic::new("forkmesh/resource/vehicle");
pub const MOTOR_COMMAND: Topic<MotorCommand> = Topic::new("forkmesh/reflexive/motor_command");
pub const ACTION_COMMAND: Topic<ActionCommand> = Topic::new("forkmesh/sequencer/action_command");
pub const ACTION_STATUS: Topic<ActionStatus> = Topic::new("forkmesh/action/status");
pub const PALLET: Topic<Pallet> = Topic::new("forkmesh/resource/pallet");
pub const SIM_TRUTH: Topic<SimTruth> = Topic::new("forkmesh/sim/truth");
pub const SIM_FRAME: Topic<Frame> = Topic::new("forkmesh/sim/frame");
pub const SIM_CONTROL: Topic<SimControl> = Topic::with_buffer("forkmesh/sim/control", 16);
pub const TASK_REQUEST: Topic<TaskRequest> = Topic::new("forkmesh/deliberative/task");
pub const PLAN: Topic<Plan> = Topic::new("forkmesh/deliberative/plan");
pub const SEQUENCER_STATE: Topic<SequencerState> =
    Topic::with_buffer("forkmesh/sequencer/state", 64);
pub const OPERATOR: Topic<OperatorCommand> = Topic::new("forkmesh/sequencer/operator");
pub const SUPERVISOR_STATUS: Topic<SupervisorStatus> = Topic::new("forkmesh/supervisor/status");

/// The topics a process can be declared ready by (a process spec's
/// `ready_topic`): the supervisor's readiness probe waits for the first fresh
/// valid sample on it. A config names one by its service name without the
/// `forkmesh/` prefix ("resource/pose").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadyTopic {
    Pose,
    Scan,
    Vehicle,
    Pallet,
    SimTruth,
}

impl ReadyTopic {
    pub const ALL: [ReadyTopic; 5] = [
        Self::Pose,
        Self::Scan,
        Self::Vehicle,
        Self::Pallet,
        Self::SimTruth,
    ];

    /// The service name of its topic.
    pub const fn service(self) -> &'static str {
        match self {
            Self::Pose => POSE.name,
            Self::Scan => SCAN.name,
            Self::Vehicle => VEHICLE.name,
            Self::Pallet => PALLET.name,
            Self::SimTruth => SIM_TRUTH.name,
        }
    }

    /// As a config names it.
    pub fn config_name(self) -> &'static str {
        let s = self.service();
        s.strip_prefix(PREFIX).unwrap_or(s)
    }

    /// The ready topic a config names, if `name` is one.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.config_name() == name)
    }

    /// Every name a config may give, for its error message.
    pub fn config_names() -> Vec<&'static str> {
        Self::ALL.into_iter().map(Self::config_name).collect()
    }
}

/// What every service name starts with.
pub const PREFIX: &str = "forkmesh/";

/// QoS shared by every topic: "latest value of a sensor".
pub mod qos {
    /// A late joiner gets the newest sample at once.
    pub const HISTORY: usize = 1;
    /// Subscribers keep only the newest sample; older ones are overwritten.
    pub const SUBSCRIBER_BUFFER: usize = 1;
    /// Room for restarted processes and tools (drive, status, latency).
    pub const MAX_PUBLISHERS: usize = 4;
    pub const MAX_SUBSCRIBERS: usize = 16;
    pub const MAX_NODES: usize = 24;
    pub const MAX_NOTIFIERS: usize = 8;
    pub const MAX_LISTENERS: usize = 24;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ready_topic_is_named_by_its_service_without_the_prefix() {
        assert_eq!(ReadyTopic::Pose.config_name(), "resource/pose");
        assert_eq!(ReadyTopic::SimTruth.config_name(), "sim/truth");
        for t in ReadyTopic::ALL {
            assert_eq!(ReadyTopic::parse(t.config_name()), Some(t));
            assert!(t.service().starts_with(PREFIX));
        }
        assert_eq!(ReadyTopic::parse("forkmesh/resource/pose"), None);
        assert_eq!(ReadyTopic::parse("resource/plan"), None);
    }
}
