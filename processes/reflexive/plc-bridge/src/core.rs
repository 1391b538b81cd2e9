//! The bridge's core: what goes to the PLC and what resource/vehicle says,
//! with no I/O. The shell ([`crate::run`]) owns the serial line and the
//! ports; each cycle it asks the core for the holding registers to write
//! ([`BridgeCore::cycle`]), says when they left ([`BridgeCore::wrote`]) and
//! hands it the input registers the PLC answered
//! ([`BridgeCore::on_inputs`]), which become the vehicle state to publish.
//!
//! What is written is decided by [`crate::guard`] (zero on a stale command,
//! clamped to the limits, non-finite values refused) and [`crate::arming`]
//! (read before the first write, never reset a safety latch on its own, zero
//! after a re-arm until a newer command), and held at zero with the fork
//! where it is once the supervisor declares a safe stop.

use crate::arming::Arming;
use crate::guard::{self, Guard};
use codecs::plc::{self, Holding, Inputs, control, status};
use shared::config::VehicleConfig;
use shared::msg::{MotorCommand, SupervisorStatus, VehicleState};
use std::collections::VecDeque;

/// Samples in the speed window (5 cycles: 100 ms at 50 Hz).
const SPEED_WINDOW: usize = 5;

/// One cycle's decision: the set-points, and the registers to write (none
/// before the first read of a session, see [`Arming`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cycle {
    pub decision: guard::Decision,
    pub write: Option<Holding>,
}

pub struct BridgeCore {
    cfg: VehicleConfig,
    guard: Guard,
    heartbeat: u16,
    commands: guard::Selector,
    seq: u64,
    link_errors: u32,
    /// Fault resets and the hold after a re-arm.
    arming: Arming,
    /// Recent (traction ticks, stamp) pairs: speed is taken over this window.
    history: VecDeque<(i32, u64)>,
    fork_m: f64,
    /// The supervisor declared a safe stop.
    safe_stop: bool,
    /// The last command written: (seq, stamp, source stamp, written).
    written: Option<(u64, u64, u64, u64)>,
    /// The PLC's status word at the previous read.
    last_status: Option<u16>,
    /// Motor commands the port refused as malformed (shared::validate).
    port_refused: u32,
}

impl BridgeCore {
    pub fn new(cfg: &VehicleConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            guard: Guard::new(cfg.bridge.command_deadline_ms),
            heartbeat: 0,
            commands: guard::Selector::default(),
            seq: 0,
            link_errors: 0,
            arming: Arming::default(),
            history: VecDeque::new(),
            fork_m: 0.0,
            safe_stop: false,
            written: None,
            last_status: None,
            port_refused: 0,
        }
    }

    /// A new serial session: read before the first write, since a latch set
    /// while no bridge ran must be known before anything is written.
    pub fn new_session(&mut self) {
        self.arming = Arming::default();
    }

    /// A motor command from reflexive/motor_command.
    pub fn on_command(&mut self, c: MotorCommand) {
        self.commands.offer(c);
    }

    /// The port refused a malformed command (`total` refused so far): hold
    /// at once, as the guard does for a NaN one, rather than go on with the
    /// last good command until its deadline.
    pub fn on_refused(&mut self, total: u64) {
        self.commands = guard::Selector::default();
        self.port_refused = total.min(u32::MAX.into()) as u32;
    }

    /// The supervisor's status: a safe stop holds zero motion.
    pub fn on_supervisor(&mut self, s: &SupervisorStatus) {
        if s.safe_stop && !self.safe_stop {
            tracing::error!("safe stop: {}; holding zero motion", s.reason());
        }
        self.safe_stop = s.safe_stop;
    }

    /// A transaction with the PLC failed.
    pub fn on_link_error(&mut self) {
        self.link_errors += 1;
    }

    /// This cycle's set-points and the registers to write (with the next
    /// heartbeat), at `now_ns`.
    pub fn cycle(&mut self, now_ns: u64) -> Cycle {
        let (decision, write) = self.decide(now_ns);
        Cycle {
            decision,
            write: write.then(|| self.holding(&decision)),
        }
    }

    /// The registers of `cycle` left at `written_ns`: the first write of a
    /// command is its latency (later cycles write it again).
    pub fn wrote(&mut self, cycle: &Cycle, written_ns: u64, now_ns: u64) {
        if cycle.decision.live
            && let Some(c) = self.commands.select(now_ns, self.guard.deadline_ns)
            && self.written.is_none_or(|w| w.0 != c.seq)
        {
            self.written = Some((c.seq, c.stamp_ns, c.source_stamp_ns, written_ns));
        }
    }

    /// The PLC's input registers, read at `stamp_ns` in `cycle`: the
    /// vehicle state to publish.
    pub fn on_inputs(&mut self, i: &Inputs, stamp_ns: u64, cycle: &Cycle) -> VehicleState {
        self.observe(i);
        let state = self.state(i, stamp_ns, &cycle.decision);
        self.arming.observe(i.status, state.speed_mps, stamp_ns);
        state
    }

    fn decide(&mut self, now: u64) -> (guard::Decision, bool) {
        let selected = self.commands.select(now, self.guard.deadline_ns).copied();
        let d = self
            .guard
            .decide(selected.as_ref(), now, &self.cfg.limits, self.fork_m);
        let command_stamp = selected.filter(|_| d.live).map(|c| c.stamp_ns);
        let arm = self.arming.decide(d.fault_reset, command_stamp);
        if self.safe_stop {
            // Restarts are exhausted: no motion, the fork held where it is.
            let hold = guard::Decision {
                fork_m: self.fork_m,
                ..Default::default()
            };
            return (hold, arm.write);
        }
        let d = if arm.hold_zero {
            guard::Decision {
                v_mps: 0.0,
                steer_rad: 0.0,
                fork_m: if d.live { d.fork_m } else { self.fork_m },
                fault_reset: arm.fault_reset,
                live: false,
            }
        } else {
            guard::Decision {
                fault_reset: false,
                ..d
            }
        };
        (d, arm.write)
    }

    fn holding(&mut self, d: &guard::Decision) -> Holding {
        let mut ctl = control::DRIVE_ENABLE | control::LIFT_ENABLE;
        if d.fault_reset {
            ctl |= control::FAULT_RESET;
        }
        self.heartbeat = self.heartbeat.wrapping_add(1);
        Holding {
            v_mm_s: plc::mm_s_from_mps(d.v_mps),
            steer_cdeg: plc::cdeg_from_rad(d.steer_rad),
            fork_mm: plc::mm_from_m(d.fork_m),
            heartbeat: self.heartbeat,
            control: ctl,
        }
    }

    /// Log what changed in the PLC's safety state (the arming rules act on it).
    fn observe(&mut self, i: &Inputs) {
        let latched = status::ESTOP_LATCHED | status::BUMPER_LATCHED;
        let before = self.last_status;
        if i.status & latched != 0 && before.is_none_or(|b| b & latched == 0) {
            tracing::warn!(
                "PLC holds a bumper/e-stop latch (status {:#06x}); waiting for the operator's reset",
                i.status
            );
        }
        let trip = status::WATCHDOG_TRIPPED;
        if i.status & trip != 0 && i.status & latched == 0 && before.is_some_and(|b| b & trip == 0)
        {
            tracing::warn!("PLC watchdog tripped; re-arming at standstill");
        }
        self.last_status = Some(i.status);
        self.fork_m = plc::m_from_mm(i.fork_mm);
    }

    fn state(&mut self, i: &Inputs, stamp_ns: u64, d: &guard::Decision) -> VehicleState {
        // Over about 100 ms, so that read jitter does not show as speed noise.
        if self.history.len() >= SPEED_WINDOW {
            self.history.pop_front();
        }
        let speed = match self.history.front() {
            Some(&(ticks, t)) if stamp_ns > t => {
                let dticks = i.traction_ticks.wrapping_sub(ticks);
                f64::from(dticks) / self.cfg.plc.ticks_per_m / ((stamp_ns - t) as f64 * 1e-9)
            }
            _ => 0.0,
        };
        self.history.push_back((i.traction_ticks, stamp_ns));
        self.seq += 1;
        VehicleState {
            stamp_ns,
            seq: self.seq,
            speed_mps: speed,
            steer_rad: plc::rad_from_cdeg(i.steer_cdeg),
            fork_m: plc::m_from_mm(i.fork_mm),
            traction_ticks: i.traction_ticks,
            bumpers: (i.status & (status::BUMPER_FRONT | status::BUMPER_REAR)) as u8,
            estop: i.status & status::ESTOP != 0,
            watchdog_tripped: i.status & status::WATCHDOG_TRIPPED != 0,
            ready: i.status & status::DRIVE_READY != 0,
            setpoint_v_mps: d.v_mps,
            setpoint_steer_rad: d.steer_rad,
            refused_commands: self.guard.refused.saturating_add(self.port_refused),
            stale_cycles: self.guard.stale_cycles,
            link_errors: self.link_errors,
            command_seq: self.written.map_or(0, |w| w.0),
            command_stamp_ns: self.written.map_or(0, |w| w.1),
            command_source_stamp_ns: self.written.map_or(0, |w| w.2),
            command_written_ns: self.written.map_or(0, |w| w.3),
            loaded: i.status & status::LOAD != 0,
            safety_latched: i.status & (status::ESTOP_LATCHED | status::BUMPER_LATCHED) != 0,
            rearm_hold: self.arming.rearm_hold(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::msg::CommandMode;

    const MS: u64 = 1_000_000;

    fn core() -> BridgeCore {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config/vehicle.toml");
        BridgeCore::new(&VehicleConfig::load(&path).unwrap())
    }

    fn command(seq: u64, stamp_ns: u64, v_mps: f64) -> MotorCommand {
        MotorCommand {
            stamp_ns,
            source_stamp_ns: stamp_ns - MS,
            seq,
            v_mps,
            steer_rad: 0.1,
            fork_m: 0.2,
            mode: CommandMode::Auto as u8,
            ..Default::default()
        }
    }

    fn ready(ticks: i32) -> Inputs {
        Inputs {
            traction_ticks: ticks,
            fork_mm: 200,
            status: status::DRIVE_READY,
            ..Default::default()
        }
    }

    /// A core that has read the PLC ready twice (the speed known, at rest).
    fn armed(t: u64) -> BridgeCore {
        let mut c = core();
        for (i, at) in [t - 40 * MS, t - 20 * MS].into_iter().enumerate() {
            let cycle = c.cycle(at);
            assert!(
                i > 0 || cycle.write.is_none(),
                "nothing before the first read"
            );
            c.on_inputs(&ready(0), at, &cycle);
        }
        c
    }

    #[test]
    fn nothing_is_written_before_the_first_read_then_the_command_with_a_new_heartbeat() {
        let t = 1_000 * MS;
        let mut c = core();
        assert_eq!(c.cycle(t).write, None);
        let mut c = armed(t);
        c.on_command(command(1, t, 0.5));
        let first = c.cycle(t + MS);
        let w = first.write.expect("written once read");
        assert_eq!((w.v_mm_s, w.fork_mm), (500, 200));
        assert_ne!(w.control & control::DRIVE_ENABLE, 0);
        let second = c.cycle(t + 2 * MS).write.unwrap();
        assert_ne!(
            second.heartbeat, w.heartbeat,
            "the heartbeat changes every write"
        );
    }

    #[test]
    fn a_stale_command_writes_zero_and_holds_the_fork() {
        let t = 1_000 * MS;
        let mut c = armed(t);
        c.on_command(command(1, t, 0.5));
        let late = c.cycle(t + 151 * MS);
        let w = late.write.unwrap();
        assert_eq!((w.v_mm_s, w.fork_mm), (0, 200));
        assert!(!late.decision.live);
    }

    #[test]
    fn a_command_the_port_refused_holds_at_once() {
        let t = 1_000 * MS;
        let mut c = armed(t);
        c.on_command(command(1, t, 0.5));
        assert_eq!(c.cycle(t + MS).write.unwrap().v_mm_s, 500);
        c.on_refused(1);
        let cycle = c.cycle(t + 2 * MS);
        assert_eq!(cycle.write.unwrap().v_mm_s, 0, "not the last good command");
        assert_eq!(
            c.on_inputs(&ready(0), t + 3 * MS, &cycle).refused_commands,
            1
        );
    }

    #[test]
    fn a_safe_stop_holds_zero_motion_and_the_fork_where_it_is() {
        let t = 1_000 * MS;
        let mut c = armed(t);
        c.on_command(command(1, t, 0.5));
        c.on_supervisor(&SupervisorStatus {
            safe_stop: true,
            ..Default::default()
        });
        let w = c.cycle(t + MS).write.unwrap();
        assert_eq!((w.v_mm_s, w.steer_cdeg, w.fork_mm), (0, 0, 200));
    }

    #[test]
    fn the_first_write_of_a_command_is_its_latency_and_the_speed_comes_from_the_ticks() {
        let t = 1_000 * MS;
        let mut c = armed(t);
        c.on_command(command(7, t, 0.5));
        let cycle = c.cycle(t + MS);
        c.wrote(&cycle, t + 2 * MS, t + 2 * MS);
        // Written again in the next cycle: the stamps of the first write stay.
        let again = c.cycle(t + 20 * MS);
        c.wrote(&again, t + 21 * MS, t + 21 * MS);
        // 0.5 m/s for 20 ms at 4096 ticks/m: 41 ticks.
        let s = c.on_inputs(&ready(41), t + 22 * MS, &again);
        assert_eq!(
            (s.command_seq, s.command_stamp_ns, s.command_written_ns),
            (7, t, t + 2 * MS)
        );
        assert_eq!(s.command_source_stamp_ns, t - MS);
        // Over the window: from the first read (t - 40 ms) to now, 62 ms.
        let expected = 41.0 / 4096.0 / 0.062;
        assert!((s.speed_mps - expected).abs() < 1e-9, "{}", s.speed_mps);
        assert_eq!(s.setpoint_v_mps, 0.5);
        assert!(s.ready && !s.safety_latched);
    }

    #[test]
    fn link_errors_are_counted_in_the_vehicle_state() {
        let t = 1_000 * MS;
        let mut c = armed(t);
        c.on_link_error();
        c.on_link_error();
        let cycle = c.cycle(t);
        assert_eq!(c.on_inputs(&ready(0), t + MS, &cycle).link_errors, 2);
    }
}
