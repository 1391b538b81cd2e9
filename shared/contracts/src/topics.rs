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
