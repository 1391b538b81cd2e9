//! What the action process decides around its core, as a pure state
//! machine: the samples of one step and the time in, the motor command and
//! action/status out ([`ActionNode::step`]). Which sequencer command runs
//! (a refresh moves its deadline on, a new seq replaces it, a command that
//! cannot run is refused once and the truck stands), the hold before a
//! restarted process has a command, the status the sequencer reads (VP,
//! FVP, the protective stop), what a successor takes over ([`Carry`]) and
//! when the seen map is written. The process ([`crate::process`]) only
//! moves samples between the ports and this node.

use crate::carry::Carry;
use crate::core::{ActionCore, ActionGoal, command_deadline, goal_of, limits_of};
use crate::protective::seen::SeenSnapshot;
use shared::config::VehicleConfig;
use shared::msg::{
    ActionCommand, ActionMode, ActionStatus, MotorCommand, Pose, ProtectiveStop, Scan,
    VehicleState, source_kind, stale_input,
};

/// How often the seen map is written for a successor.
pub const SEEN_SAVE_NS: u64 = 2_000_000_000;

/// The newest samples of one step (None: nothing new on that topic).
#[derive(Debug, Clone, Copy, Default)]
pub struct Samples<'a> {
    pub command: Option<ActionCommand>,
    pub vehicle: Option<VehicleState>,
    pub pose: Option<Pose>,
    /// The step runs because this pose arrived (the latency figures count
    /// from it).
    pub pose_event: bool,
    pub scan: Option<&'a Scan>,
}

/// What one step decided.
#[derive(Debug, Clone)]
pub struct Step {
    /// The motor command and the status, unless the step holds (a
    /// restarted process without a command yet: see [`ActionNode::step`]).
    pub out: Option<(MotorCommand, ActionStatus)>,
    /// What a successor takes over, when a sample of this step changed it.
    pub carry: Option<Carry>,
    /// The seen map to write for a successor, every [`SEEN_SAVE_NS`].
    pub seen: Option<SeenSnapshot>,
}

/// The sequencer's commands as the action process took them: the one
/// running, and the last one refused (logged once, not again when
/// republished).
struct Commands {
    running: ActionCommand,
    refused_seq: u64,
    refused: u64,
    deadline_ns: u64,
}

impl Commands {
    /// A command from the topic (or carried over): a refresh of the running
    /// one moves its deadline on; a new one replaces it, or is refused.
    fn take(&mut self, core: &mut ActionCore, c: ActionCommand, now: u64) -> anyhow::Result<()> {
        if c.seq == self.running.seq && c.seq != 0 {
            // A refresh: the same command, a later deadline.
            if c.stamp_ns >= self.running.stamp_ns {
                self.running = c;
                core.set_command_deadline(Some(command_deadline(&c, self.deadline_ns, now)));
            }
        } else if c.seq != self.refused_seq {
            // A command that cannot be run is refused, never a crash: the
            // topic keeps it (history 1) for the next action process, so a
            // crash would be a crash loop. The vehicle stands. The port
            // refused non-finite goals, limits and fork heights
            // (shared::validate); the core refuses a speed limit below v_min.
            match goal_of(&c).and_then(|goal| core.command_with(&goal, limits_of(&c))) {
                Ok(()) => {
                    tracing::info!("action command {}: {}", c.seq, ActionMode::label_of(c.mode));
                    core.set_command_deadline(Some(command_deadline(&c, self.deadline_ns, now)));
                    self.running = c;
                }
                Err(e) => {
                    self.refused_seq = c.seq;
                    self.refused += 1;
                    tracing::warn!(
                        "action command {} refused ({} so far): {e:#}; standing",
                        c.seq,
                        self.refused
                    );
                    core.command(&ActionGoal::Idle)?;
                }
            }
        }
        Ok(())
    }
}

pub struct ActionNode {
    core: ActionCore,
    took: Commands,
    /// A fixed goal (`forkmesh run action` with a goal, tests): commands on
    /// the topic are not taken.
    fixed: bool,
    carry: Carry,
    started_ns: u64,
    hold_ns: u64,
    status_seq: u64,
    last_stop: (ProtectiveStop, u8),
    seen_saved_ns: u64,
}

impl ActionNode {
    /// A node on `core` (already given a predecessor's seen map, if any),
    /// running `fixed` if given, else taking over what `carried` holds (a
    /// predecessor's command and newest samples).
    pub fn new(
        mut core: ActionCore,
        cfg: &VehicleConfig,
        fixed: Option<&ActionGoal>,
        mut carried: Carry,
        now_ns: u64,
    ) -> anyhow::Result<Self> {
        if let Some(goal) = fixed {
            core.command(goal)?;
            // A fixed goal is the command; a carried one is not.
            carried.command = None;
        }
        let mut node = Self {
            core,
            took: Commands {
                running: ActionCommand::default(),
                refused_seq: 0,
                refused: 0,
                deadline_ns: cfg.safety.command_deadline_ms.saturating_mul(1_000_000),
            },
            fixed: fixed.is_some(),
            carry: Carry::default(),
            started_ns: now_ns,
            hold_ns: (cfg.safety.command_refresh_ms + 50).saturating_mul(1_000_000),
            status_seq: 0,
            last_stop: (ProtectiveStop::None, 0),
            seen_saved_ns: now_ns,
        };
        if carried != Carry::default() {
            tracing::info!("carried over: {}", carried.describe(now_ns));
            if let Some(c) = carried.command {
                node.took.take(&mut node.core, c, now_ns)?;
            }
            // Order as in a step: odometry, the fix, the scan.
            if let Some(v) = carried.vehicle {
                node.core.on_vehicle(v);
            }
            if let Some(p) = carried.pose {
                node.core.on_pose(p);
            }
            if let Some(s) = &carried.scan {
                node.core.on_scan(s);
            }
        }
        node.carry = carried;
        Ok(node)
    }

    pub fn core(&self) -> &ActionCore {
        &self.core
    }

    /// The motor command from what a predecessor carried over, before the
    /// topics are open, if it carried a command that runs.
    pub fn first_command(&mut self, now_ns: u64) -> Option<MotorCommand> {
        (self.took.running.seq != 0).then(|| self.core.tick(now_ns).0)
    }

    /// The seq of the command running (0: none).
    pub fn running_seq(&self) -> u64 {
        self.took.running.seq
    }

    /// One step: the newest samples in, in the order odometry, fix, scan
    /// (the scan placed with the freshest pose); the motor command and the
    /// status out.
    pub fn step(&mut self, s: Samples, now: u64) -> anyhow::Result<Step> {
        let mut fresh = false;
        if !self.fixed
            && let Some(c) = s.command
        {
            self.carry.command = Some(c);
            fresh = true;
            self.took.take(&mut self.core, c, now)?;
        }
        if let Some(v) = s.vehicle {
            self.core.on_vehicle(v);
            self.carry.vehicle = Some(v);
            fresh = true;
        }
        if let Some(p) = s.pose {
            self.core.on_pose(p);
            if s.pose_event {
                self.core.triggered_by(source_kind::POSE, now);
            }
            self.carry.pose = Some(p);
            fresh = true;
        }
        if let Some(scan) = s.scan {
            self.core.on_scan(scan);
            self.carry.scan = Some(*scan);
            fresh = true;
        }
        let carry = fresh.then(|| self.carry.clone());
        // A process that has no command yet commands nothing for a while: a
        // successor's topics deliver their newest samples only when their
        // publishers next send (the sequencer refreshes every
        // command_refresh_ms), and an Idle zero meanwhile would brake a truck
        // that the bridge still drives on the predecessor's last command
        // (until its own deadline). Past the hold, Idle as before.
        if !self.fixed
            && self.took.running.seq == 0
            && self.took.refused == 0
            && now.saturating_sub(self.started_ns) < self.hold_ns
        {
            return Ok(Step {
                out: None,
                carry,
                seen: None,
            });
        }
        let (motor, st) = self.core.tick(now);
        self.log_protective(st.protective, st.stale_inputs);
        let seen = (now.saturating_sub(self.seen_saved_ns) >= SEEN_SAVE_NS).then(|| {
            self.seen_saved_ns = now;
            self.core.seen_snapshot(now)
        });
        self.status_seq += 1;
        let running = &self.took.running;
        let mode = ActionMode::try_from(running.mode);
        let status = ActionStatus {
            stamp_ns: now,
            seq: self.status_seq,
            command_seq: running.seq,
            step_id: running.step_id,
            mode: running.mode,
            reached: st.reached,
            vp: st.reached && mode == Ok(ActionMode::Avoid),
            fvp: st.reached && mode == Ok(ActionMode::Path),
            ob: st.ob,
            blocked: st.blocked,
            stale_pose: st.stale_pose,
            stale_scan: st.stale_scan,
            stale_inputs: st.stale_inputs,
            protective: st.protective as u8,
            next_via: st.next_via.min(u32::from(u16::MAX)) as u16,
            v_value: st.v_value,
            distance_m: st.distance_m,
        };
        Ok(Step {
            out: Some((motor, status)),
            carry,
            seen,
        })
    }

    /// A protective stop is logged when it begins, changes or ends.
    fn log_protective(&mut self, protective: ProtectiveStop, stale_inputs: u8) {
        let stop = match protective {
            ProtectiveStop::Stale => (protective, stale_inputs),
            p => (p, 0),
        };
        if stop == self.last_stop {
            return;
        }
        match protective {
            ProtectiveStop::None => tracing::info!("protective stop released"),
            ProtectiveStop::Stale => tracing::warn!(
                "protective stop: stale {}",
                stale_input::names(stale_inputs)
            ),
            p => tracing::warn!("protective stop: {}", p.label()),
        }
        self.last_stop = stop;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testutil::vehicle_config;

    const MS: u64 = 1_000_000;

    fn node(fixed: Option<&ActionGoal>, carried: Carry, now: u64) -> ActionNode {
        let cfg = vehicle_config();
        ActionNode::new(ActionCore::new(&cfg).unwrap(), &cfg, fixed, carried, now).unwrap()
    }

    /// A configuration-control command to (x, 0, 0).
    fn drive(seq: u64, stamp_ns: u64, x: f64) -> ActionCommand {
        ActionCommand {
            stamp_ns,
            seq,
            mode: ActionMode::Configuration as u8,
            goal_x_m: x,
            ..Default::default()
        }
    }

    fn with_command(n: &mut ActionNode, c: ActionCommand, now: u64) -> Step {
        let s = Samples {
            command: Some(c),
            ..Default::default()
        };
        n.step(s, now).unwrap()
    }

    #[test]
    fn a_new_seq_replaces_the_running_command_and_a_refresh_keeps_it() {
        let mut n = node(None, Carry::default(), 0);
        let (_, st) = with_command(&mut n, drive(7, 0, 3.0), MS).out.unwrap();
        assert_eq!(
            (st.command_seq, st.mode),
            (7, ActionMode::Configuration as u8)
        );
        // The same seq again, later: a refresh, still command 7.
        let (_, st) = with_command(&mut n, drive(7, 100 * MS, 3.0), 100 * MS)
            .out
            .unwrap();
        assert_eq!(st.command_seq, 7);
        let (_, st) = with_command(&mut n, drive(8, 200 * MS, 5.0), 200 * MS)
            .out
            .unwrap();
        assert_eq!(st.command_seq, 8);
        assert_eq!(n.running_seq(), 8);
    }

    #[test]
    fn a_command_that_cannot_run_is_refused_once_and_the_truck_stands() {
        let mut n = node(None, Carry::default(), 0);
        with_command(&mut n, drive(3, 0, 3.0), MS);
        // A speed limit below v_min has no speed that obeys both laws.
        let slow = ActionCommand {
            v_max_mps: 0.001,
            ..drive(4, 10 * MS, 3.0)
        };
        let (motor, st) = with_command(&mut n, slow, 10 * MS).out.unwrap();
        assert_eq!(n.took.refused, 1);
        assert_eq!(st.command_seq, 3, "the refused command is not running");
        assert_eq!(motor.v_mps, 0.0, "the truck stands");
        // Republished by the sequencer: not refused (nor logged) again.
        with_command(&mut n, slow, 20 * MS);
        assert_eq!(n.took.refused, 1);
    }

    /// A process without a command holds its output for a while (the bridge
    /// may still drive the predecessor's last command), then commands Idle.
    #[test]
    fn no_command_holds_then_idles() {
        let cfg = vehicle_config();
        let hold = (cfg.safety.command_refresh_ms + 50) * MS;
        let mut n = node(None, Carry::default(), 0);
        let s = n.step(Samples::default(), hold / 2).unwrap();
        assert!(s.out.is_none() && s.carry.is_none());
        let (motor, st) = n.step(Samples::default(), hold + MS).unwrap().out.unwrap();
        assert_eq!((motor.v_mps, st.command_seq), (0.0, 0));
        // A fixed goal never holds.
        let mut f = node(Some(&ActionGoal::Idle), Carry::default(), 0);
        assert!(f.step(Samples::default(), MS).unwrap().out.is_some());
    }

    /// A predecessor's carried command runs at once, before any topic
    /// delivers; a fixed goal is the command, not the carried one.
    #[test]
    fn a_carried_command_runs_before_the_topics_deliver() {
        let carried = Carry {
            command: Some(drive(42, 0, 3.0)),
            ..Default::default()
        };
        let mut n = node(None, carried.clone(), MS);
        assert_eq!(n.running_seq(), 42);
        assert!(n.first_command(2 * MS).is_some());
        let mut f = node(Some(&ActionGoal::Idle), carried, MS);
        assert_eq!(f.running_seq(), 0);
        assert!(f.first_command(2 * MS).is_none());
    }

    /// What changed is offered to the carry writer, and the seen map is
    /// written every SEEN_SAVE_NS, not every step.
    #[test]
    fn the_carry_follows_each_sample_and_the_seen_map_its_period() {
        let mut n = node(Some(&ActionGoal::Idle), Carry::default(), 0);
        let v = VehicleState {
            stamp_ns: MS,
            ..Default::default()
        };
        let s = n
            .step(
                Samples {
                    vehicle: Some(v),
                    ..Default::default()
                },
                MS,
            )
            .unwrap();
        assert_eq!(s.carry.unwrap().vehicle, Some(v));
        assert!(s.seen.is_none());
        let s = n.step(Samples::default(), 2 * MS).unwrap();
        assert!(s.carry.is_none(), "nothing new, nothing to write");
        assert!(
            n.step(Samples::default(), SEEN_SAVE_NS + MS)
                .unwrap()
                .seen
                .is_some()
        );
        assert!(
            n.step(Samples::default(), SEEN_SAVE_NS + 2 * MS)
                .unwrap()
                .seen
                .is_none()
        );
    }
}
