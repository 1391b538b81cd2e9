//! Every topic of [`shared::topics`] with its payload's type name and size,
//! and ports that move its raw bytes: a subscriber that copies a sample's
//! bytes out of shared memory (the recorder) and a publisher that puts bytes
//! back (the replay). The bytes are the `#[repr(C)]` payload as it lies in
//! shared memory; decoding goes through [`shared::validate::from_bytes`].

use crate::foxglove::{self, Native};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shared::ipc::{self as fipc, EventListener, IpcError, Mesh, RawPub, Unchecked};
use shared::msg::*;
use shared::topics::{self, Topic};
use shared::validate::{Validate, from_bytes};
use std::fmt::Debug;
use std::mem::offset_of;

/// Opens a port of a topic (name, buffer) on a node.
type OpenPort<P> = fn(&Mesh, &'static str, usize) -> Result<Box<P>, IpcError>;

/// A topic the recorder knows.
#[derive(Clone, Copy)]
pub struct Entry {
    pub name: &'static str,
    pub type_name: &'static str,
    pub size: usize,
    pub buffer: usize,
    /// Where the payload's `stamp_ns` and `seq` (u64 each) lie.
    pub stamp_offset: usize,
    pub seq_offset: usize,
    /// Where its CLOCK_MONOTONIC instants lie (u64 ns: stamps, deadlines),
    /// which a replay moves to its own time ([`Entry::restamp`]).
    pub times: &'static [usize],
    subscribe: OpenPort<dyn RawSub>,
    publish: OpenPort<dyn RawOut>,
}

impl std::fmt::Debug for Entry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.describe())
    }
}

impl Entry {
    fn of<T: Debug + ZeroCopySend + Validate + 'static>(
        topic: Topic<T>,
        stamp_offset: usize,
        seq_offset: usize,
        times: &'static [usize],
    ) -> Self {
        Self {
            name: topic.name,
            // SAFETY: iceoryx2's type name of a payload type; `type_name`
            // is unsafe only because an implementation could lie about it.
            type_name: unsafe { <T as ZeroCopySend>::type_name() },
            size: size_of::<T>(),
            buffer: topic.buffer,
            stamp_offset,
            seq_offset,
            times,
            subscribe: subscribe::<T>,
            publish: publish::<T>,
        }
    }

    pub fn describe(&self) -> String {
        format!("{} ({}, {} bytes)", self.name, self.type_name, self.size)
    }

    pub fn subscriber(&self, mesh: &Mesh) -> Result<Box<dyn RawSub>, IpcError> {
        (self.subscribe)(mesh, self.name, self.buffer)
    }

    pub fn publisher(&self, mesh: &Mesh) -> Result<Box<dyn RawOut>, IpcError> {
        (self.publish)(mesh, self.name, self.buffer)
    }

    /// Move every instant of a payload by `shift_ns` (0, unset, stays 0):
    /// recorded inputs look fresh to a process that checks their age.
    pub fn restamp(&self, bytes: &mut [u8], shift_ns: i64) {
        for &at in self.times {
            let Some(b) = bytes.get_mut(at..at + 8) else {
                continue;
            };
            let t = u64::from_ne_bytes(b.try_into().unwrap_or([0; 8]));
            if t != 0 {
                b.copy_from_slice(&t.saturating_add_signed(shift_ns).to_ne_bytes());
            }
        }
    }

    /// A payload's `stamp_ns` and `seq`.
    pub fn header(&self, bytes: &[u8]) -> Option<(u64, u64)> {
        let u64_at = |at: usize| {
            let b = bytes.get(at..at + 8)?;
            Some(u64::from_ne_bytes(b.try_into().ok()?))
        };
        Some((u64_at(self.stamp_offset)?, u64_at(self.seq_offset)?))
    }
}

/// Every topic of the mesh, in the order of [`shared::topics`].
pub fn all() -> Vec<Entry> {
    vec![
        Entry::of(
            topics::POSE,
            offset_of!(Pose, stamp_ns),
            offset_of!(Pose, seq),
            &[offset_of!(Pose, stamp_ns)],
        ),
        Entry::of(
            topics::SCAN,
            offset_of!(Scan, stamp_ns),
            offset_of!(Scan, seq),
            &[offset_of!(Scan, stamp_ns)],
        ),
        Entry::of(
            topics::VEHICLE,
            offset_of!(VehicleState, stamp_ns),
            offset_of!(VehicleState, seq),
            &[
                offset_of!(VehicleState, stamp_ns),
                offset_of!(VehicleState, command_stamp_ns),
                offset_of!(VehicleState, command_source_stamp_ns),
                offset_of!(VehicleState, command_written_ns),
            ],
        ),
        Entry::of(
            topics::MOTOR_COMMAND,
            offset_of!(MotorCommand, stamp_ns),
            offset_of!(MotorCommand, seq),
            &[
                offset_of!(MotorCommand, stamp_ns),
                offset_of!(MotorCommand, source_stamp_ns),
                offset_of!(MotorCommand, source_received_ns),
            ],
        ),
        Entry::of(
            topics::ACTION_COMMAND,
            offset_of!(ActionCommand, stamp_ns),
            offset_of!(ActionCommand, seq),
            &[
                offset_of!(ActionCommand, stamp_ns),
                offset_of!(ActionCommand, deadline_ns),
            ],
        ),
        Entry::of(
            topics::ACTION_STATUS,
            offset_of!(ActionStatus, stamp_ns),
            offset_of!(ActionStatus, seq),
            &[offset_of!(ActionStatus, stamp_ns)],
        ),
        Entry::of(
            topics::PALLET,
            offset_of!(Pallet, stamp_ns),
            offset_of!(Pallet, seq),
            &[
                offset_of!(Pallet, stamp_ns),
                offset_of!(Pallet, frame_stamp_ns),
            ],
        ),
        Entry::of(
            topics::SIM_TRUTH,
            offset_of!(SimTruth, stamp_ns),
            offset_of!(SimTruth, seq),
            &[offset_of!(SimTruth, stamp_ns)],
        ),
        Entry::of(
            topics::SIM_FRAME,
            offset_of!(Frame, stamp_ns),
            offset_of!(Frame, seq),
            &[offset_of!(Frame, stamp_ns)],
        ),
        Entry::of(
            topics::SIM_CONTROL,
            offset_of!(SimControl, stamp_ns),
            offset_of!(SimControl, seq),
            &[offset_of!(SimControl, stamp_ns)],
        ),
        Entry::of(
            topics::TASK_REQUEST,
            offset_of!(TaskRequest, stamp_ns),
            offset_of!(TaskRequest, seq),
            &[offset_of!(TaskRequest, stamp_ns)],
        ),
        Entry::of(
            topics::PLAN,
            offset_of!(Plan, stamp_ns),
            offset_of!(Plan, seq),
            &[offset_of!(Plan, stamp_ns)],
        ),
        Entry::of(
            topics::SEQUENCER_STATE,
            offset_of!(SequencerState, stamp_ns),
            offset_of!(SequencerState, seq),
            &[offset_of!(SequencerState, stamp_ns)],
        ),
        Entry::of(
            topics::OPERATOR,
            offset_of!(OperatorCommand, stamp_ns),
            offset_of!(OperatorCommand, seq),
            &[offset_of!(OperatorCommand, stamp_ns)],
        ),
        Entry::of(
            topics::SUPERVISOR_STATUS,
            offset_of!(SupervisorStatus, stamp_ns),
            offset_of!(SupervisorStatus, seq),
            &[offset_of!(SupervisorStatus, stamp_ns)],
        ),
    ]
}

/// The topics named in `names` (a service name, or its tail after
/// `forkmesh/`, e.g. `resource/pose`); all of them when `names` is empty.
pub fn select(names: &[String]) -> Result<Vec<Entry>, String> {
    let all = all();
    if names.is_empty() {
        return Ok(all);
    }
    names
        .iter()
        .map(|n| {
            all.iter()
                .find(|e| e.name == n || e.name.strip_prefix("forkmesh/") == Some(n.as_str()))
                .copied()
                .ok_or_else(|| {
                    let known: Vec<&str> = all.iter().map(|e| e.name).collect();
                    format!("no topic `{n}` (known: {})", known.join(", "))
                })
        })
        .collect()
}

/// A subscriber handing out raw payload bytes.
pub trait RawSub {
    fn listener(&self) -> &EventListener;
    /// Every sample received since the last call, oldest first, each copied
    /// into `out` (cleared first) and handed to `f`.
    fn drain(&self, out: &mut Vec<u8>, f: &mut dyn FnMut(&[u8])) -> Result<(), IpcError>;
}

/// A publisher of raw payload bytes.
pub trait RawOut {
    fn publish(&self, bytes: &[u8]) -> Result<(), IpcError>;
}

struct RawSubscriber<T: Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<ipc::Service, Unchecked<T>, ()>,
    listener: EventListener,
    name: &'static str,
}

fn subscribe<T: Debug + ZeroCopySend + Validate + 'static>(
    mesh: &Mesh,
    name: &'static str,
    buffer: usize,
) -> Result<Box<dyn RawSub>, IpcError> {
    let topic: Topic<Unchecked<T>> = Topic::with_buffer(name, buffer);
    let subscriber = fipc::pubsub_service(mesh.node(), topic)?
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| IpcError::Iceoryx {
            what: format!("raw subscriber {name}"),
            detail: format!("{e:?}"),
        })?;
    let listener = fipc::event_service(mesh.node(), name)?
        .listener_builder()
        .create()
        .map_err(|e| IpcError::Iceoryx {
            what: format!("listener {name}"),
            detail: format!("{e:?}"),
        })?;
    Ok(Box::new(RawSubscriber {
        subscriber,
        listener,
        name,
    }))
}

impl<T: Debug + ZeroCopySend + 'static> RawSub for RawSubscriber<T> {
    fn listener(&self) -> &EventListener {
        &self.listener
    }

    fn drain(&self, out: &mut Vec<u8>, f: &mut dyn FnMut(&[u8])) -> Result<(), IpcError> {
        loop {
            let sample = self.subscriber.receive().map_err(|e| IpcError::Iceoryx {
                what: format!("receive {}", self.name),
                detail: format!("{e:?}"),
            })?;
            let Some(sample) = sample else {
                return Ok(());
            };
            out.clear();
            out.resize(size_of::<T>(), 0);
            // SAFETY: a received sample is `size_of::<T>()` readable bytes of
            // shared memory (iceoryx2 checked the payload's size); they are
            // copied as bytes, never read as a `T`. Bytes of padding are
            // whatever the sender's chunk held: memory another process wrote.
            unsafe {
                std::ptr::copy_nonoverlapping(
                    (sample.payload() as *const Unchecked<T>).cast::<u8>(),
                    out.as_mut_ptr(),
                    size_of::<T>(),
                );
            }
            drop(sample);
            f(out);
        }
    }
}

struct RawPublisher<T: Debug + ZeroCopySend + 'static>(RawPub<T>);

fn publish<T: Debug + ZeroCopySend + Validate + 'static>(
    mesh: &Mesh,
    name: &'static str,
    buffer: usize,
) -> Result<Box<dyn RawOut>, IpcError> {
    let topic: Topic<T> = Topic::with_buffer(name, buffer);
    Ok(Box::new(RawPublisher(mesh.raw_publisher(topic)?)))
}

impl<T: Debug + ZeroCopySend + 'static> RawOut for RawPublisher<T> {
    fn publish(&self, bytes: &[u8]) -> Result<(), IpcError> {
        self.0.publish_bytes(bytes)
    }
}

/// What [`Natives`] needs from the recorder's options.
#[derive(Debug, Clone, Copy)]
pub struct NativeOptions {
    /// Camera images: every n-th pixel and row; 0 writes none.
    pub image_scale: usize,
}

/// The Foxglove channels of raw payloads: decodes each through the
/// mesh's own checks and keeps what a channel needs across samples (the
/// FSM's last logged transition).
#[derive(Debug)]
pub struct Natives {
    options: NativeOptions,
    fsm_transitions: Option<u64>,
    /// Payloads that failed their check (they are recorded raw anyway).
    pub refused: u64,
}

/// The Foxglove channels that payloads of topic `name` become in
/// [`Natives::convert`] (none for a topic without a Foxglove view): what
/// the live view must be asked for before it converts a sample.
pub fn feeds(name: &str) -> &'static [&'static str] {
    match name {
        n if n == topics::POSE.name => &["/pose", "/tf"],
        n if n == topics::SIM_TRUTH.name => &["/truth", "/tf"],
        n if n == topics::SCAN.name => &["/scan"],
        n if n == topics::SIM_FRAME.name => &["/camera"],
        n if n == topics::SEQUENCER_STATE.name => &["/fsm"],
        n if n == topics::PLAN.name => &["/plan"],
        n if n == topics::PALLET.name => &["/pallet"],
        _ => &[],
    }
}

impl Natives {
    pub fn new(options: NativeOptions) -> Self {
        Self {
            options,
            fsm_transitions: None,
            refused: 0,
        }
    }

    /// The Foxglove messages of one raw payload of topic `name`, stamped
    /// with `to_wall(stamp_ns)`.
    pub fn convert(
        &mut self,
        name: &str,
        bytes: &[u8],
        to_wall: impl Fn(u64) -> u64,
    ) -> Vec<Native> {
        fn decoded<T: Validate>(b: &[u8], refused: &mut u64) -> Option<T> {
            from_bytes::<T>(b).map_err(|_| *refused += 1).ok()
        }
        let r = &mut self.refused;
        match name {
            n if n == topics::POSE.name => decoded::<Pose>(bytes, r)
                .map(|p| foxglove::pose(&p, to_wall(p.stamp_ns)))
                .unwrap_or_default(),
            n if n == topics::SIM_TRUTH.name => decoded::<SimTruth>(bytes, r)
                .map(|t| foxglove::truth(&t, to_wall(t.stamp_ns)))
                .unwrap_or_default(),
            n if n == topics::SCAN.name => decoded::<Scan>(bytes, r)
                .map(|s| vec![foxglove::scan(&s, to_wall(s.stamp_ns))])
                .unwrap_or_default(),
            n if n == topics::SIM_FRAME.name && self.options.image_scale > 0 => {
                decoded::<Frame>(bytes, r)
                    .map(|f| {
                        vec![foxglove::image(
                            &f,
                            to_wall(f.stamp_ns),
                            self.options.image_scale,
                        )]
                    })
                    .unwrap_or_default()
            }
            n if n == topics::SEQUENCER_STATE.name => {
                let Some(s) = decoded::<SequencerState>(bytes, r) else {
                    return vec![];
                };
                let out = foxglove::fsm(&s, to_wall(s.stamp_ns), self.fsm_transitions);
                self.fsm_transitions = Some(s.transitions);
                out.into_iter().collect()
            }
            n if n == topics::PLAN.name => decoded::<Plan>(bytes, r)
                .map(|p| vec![foxglove::plan(&p, to_wall(p.stamp_ns))])
                .unwrap_or_default(),
            n if n == topics::PALLET.name => decoded::<Pallet>(bytes, r)
                .map(|p| vec![foxglove::pallet(&p, to_wall(p.stamp_ns))])
                .unwrap_or_default(),
            _ => vec![],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_topic_is_listed_once_with_its_type_name() {
        let all = all();
        assert_eq!(all.len(), 15);
        let mut names: Vec<_> = all.iter().map(|e| e.name).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), all.len());
        let pose = all.iter().find(|e| e.name == topics::POSE.name).unwrap();
        assert_eq!(pose.type_name, "forkmesh::Pose");
        assert_eq!(pose.size, size_of::<Pose>());
    }

    #[test]
    fn topics_are_selected_by_full_or_short_name() {
        let s = select(&["resource/pose".into(), "forkmesh/sim/truth".into()]).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s[1].name, topics::SIM_TRUTH.name);
        assert!(select(&["nope".into()]).unwrap_err().contains("nope"));
        assert_eq!(select(&[]).unwrap().len(), 15);
    }

    #[test]
    fn the_header_is_each_payloads_stamp_and_seq() {
        let all = all();
        let command = all
            .iter()
            .find(|e| e.name == topics::MOTOR_COMMAND.name)
            .unwrap();
        let mut b = vec![0u8; size_of::<MotorCommand>()];
        let seq = offset_of!(MotorCommand, seq);
        b[..8].copy_from_slice(&7u64.to_ne_bytes());
        b[seq..seq + 8].copy_from_slice(&9u64.to_ne_bytes());
        assert_eq!(command.header(&b), Some((7, 9)));
        assert_eq!(command.header(&b[..10]), None);
        command.restamp(&mut b, 5);
        assert_eq!(command.header(&b), Some((12, 9)), "the seq is no instant");
        let source = offset_of!(MotorCommand, source_stamp_ns);
        assert_eq!(b[source..source + 8], [0; 8], "unset stays unset");
        b[source..source + 8].copy_from_slice(&100u64.to_ne_bytes());
        command.restamp(&mut b, -40);
        assert_eq!(b[source..source + 8], 60u64.to_ne_bytes());
    }

    #[test]
    fn every_foxglove_channel_is_fed_and_a_pose_feeds_what_it_becomes() {
        for (channel, _) in crate::foxglove::CHANNELS {
            assert!(
                all().iter().any(|e| feeds(e.name).contains(&channel)),
                "{channel} is fed by no topic"
            );
        }
        let mut n = Natives::new(NativeOptions { image_scale: 1 });
        let mut bytes = vec![0u8; size_of::<Pose>()];
        bytes[std::mem::offset_of!(Pose, valid)] = 1;
        let out = n.convert(topics::POSE.name, &bytes, |t| t);
        assert!(!out.is_empty());
        assert!(
            out.iter()
                .all(|m| feeds(topics::POSE.name).contains(&m.topic))
        );
        assert!(feeds(topics::VEHICLE.name).is_empty());
    }

    #[test]
    fn a_malformed_payload_is_refused_not_converted() {
        let mut n = Natives::new(NativeOptions { image_scale: 0 });
        assert!(n.convert(topics::POSE.name, &[0u8; 3], |t| t).is_empty());
        assert_eq!(n.refused, 1);
        // A fix at x = 1 m, valid, the other fields (and the padding) zero.
        let mut bytes = vec![0u8; size_of::<Pose>()];
        let x = std::mem::offset_of!(Pose, x_m);
        bytes[x..x + 8].copy_from_slice(&1.0f64.to_ne_bytes());
        bytes[std::mem::offset_of!(Pose, valid)] = 1;
        let out = n.convert(topics::POSE.name, &bytes, |t| t + 1);
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].json["pose"]["position"]["x"], 1.0);
    }
}
