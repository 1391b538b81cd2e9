//! When the bridge may ask the PLC for a fault reset, and when it must hold
//! zero after one: a pure state machine fed with what the PLC reports.
//!
//! The rules (docs/safety.md):
//! * Nothing is written before the PLC has been read once: a bridge that
//!   starts (or restarts) first learns whether the PLC holds a latch.
//! * An e-stop or bumper latch is never reset by the bridge on its own;
//!   only a motor command that asks for it (the operator's reset button,
//!   `forkmesh reset`) passes the reset bit on.
//! * A watchdog trip alone (the link was lost, the PLC's power came up) is
//!   re-armed by the bridge, at standstill only.
//! * A frame that carries the reset bit carries zero speed: the PLC refuses
//!   a reset with a speed set-point, and the truck never moves in the frame
//!   that arms it.
//! * The PLC resets on the bit's rising edge: the bridge raises it on every
//!   other write while a reset is wanted, so a refused edge is tried again.
//! * After any re-arm (not ready -> ready) the bridge holds zero until a
//!   motor command stamped after the re-arm arrives: what was commanded
//!   before the trip was decided by someone who did not know of it.

use shared::msg::plc_status as status;

/// Below this the bridge's speed estimate says the truck stands.
pub const STANDSTILL_MPS: f64 = 0.01;

#[derive(Debug, Clone, Default)]
pub struct Arming {
    /// The PLC's status word at the last read (None: not read yet).
    status: Option<u16>,
    /// Speed from the traction encoder at the last read.
    speed_mps: f64,
    /// When the PLC was last seen to become ready (a re-arm).
    rearmed_ns: Option<u64>,
    /// The reset bit in the last write (edges).
    bit_before: bool,
    /// Reads so far: the speed is known from the second on.
    reads: u32,
}

/// What this cycle's write must do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ArmDecision {
    /// Write at all (false until the PLC was read once).
    pub write: bool,
    /// Set the fault-reset bit in this write (the speed set-point must be 0).
    pub fault_reset: bool,
    /// Zero motion whatever the command says.
    pub hold_zero: bool,
}

impl Arming {
    /// A read of the PLC's status word at `stamp_ns`, the truck at `speed_mps`.
    pub fn observe(&mut self, status_word: u16, speed_mps: f64, stamp_ns: u64) {
        let ready = status_word & status::DRIVE_READY != 0;
        let was_ready = self.status.is_some_and(|s| s & status::DRIVE_READY != 0);
        // The first read after a start counts as a re-arm only if the PLC
        // is tripped now and ready later: a PLC found ready at once (a fast
        // restart within the watchdog) has not been re-armed.
        if ready && !was_ready && self.status.is_some() {
            self.rearmed_ns = Some(stamp_ns);
        }
        self.status = Some(status_word);
        self.speed_mps = speed_mps;
        self.reads = self.reads.saturating_add(1);
    }

    /// An e-stop or bumper is pressed or latched.
    pub fn safety_latched(&self) -> bool {
        self.status.is_some_and(|s| {
            s & (status::ESTOP_LATCHED
                | status::BUMPER_LATCHED
                | status::ESTOP
                | status::BUMPER_FRONT
                | status::BUMPER_REAR)
                != 0
        })
    }

    pub fn tripped(&self) -> bool {
        self.status
            .is_some_and(|s| s & status::WATCHDOG_TRIPPED != 0)
    }

    /// This write: `operator_reset` when the selected command asks for a
    /// reset, `command_stamp_ns` the stamp of the fresh command (if any).
    pub fn decide(&mut self, operator_reset: bool, command_stamp_ns: Option<u64>) -> ArmDecision {
        let Some(s) = self.status else {
            return ArmDecision {
                write: false,
                fault_reset: false,
                hold_zero: true,
            };
        };
        let ready = s & status::DRIVE_READY != 0;
        let standstill = self.reads >= 2 && self.speed_mps.abs() < STANDSTILL_MPS;
        let want = !ready
            && standstill
            && if self.safety_latched() {
                operator_reset
            } else {
                operator_reset || self.tripped()
            };
        // Raise the bit on every other write while wanted: each raise is an edge.
        let bit = want && !self.bit_before;
        self.bit_before = bit;
        let after_rearm = self
            .rearmed_ns
            .is_some_and(|t| command_stamp_ns.is_none_or(|c| c <= t));
        if !after_rearm {
            self.rearmed_ns = None;
        }
        ArmDecision {
            write: true,
            fault_reset: bit,
            hold_zero: bit || !ready || after_rearm,
        }
    }

    /// Holding zero since a re-arm, waiting for a newer command.
    pub fn rearm_hold(&self) -> bool {
        self.rearmed_ns.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const READY: u16 = status::DRIVE_READY;
    const TRIPPED: u16 = status::WATCHDOG_TRIPPED;
    const MS: u64 = 1_000_000;

    #[test]
    fn nothing_is_written_before_the_plc_was_read() {
        let mut a = Arming::default();
        let d = a.decide(true, Some(5));
        assert!(!d.write && !d.fault_reset && d.hold_zero);
    }

    #[test]
    fn a_watchdog_trip_is_rearmed_at_standstill_with_zero_speed_in_that_frame() {
        let mut a = Arming::default();
        a.observe(TRIPPED, 0.0, 0);
        assert!(!a.decide(false, Some(1)).fault_reset, "speed not known yet");
        a.observe(TRIPPED, 0.4, 0);
        assert!(!a.decide(false, Some(1)).fault_reset, "not while rolling");
        a.observe(TRIPPED, 0.0, 10 * MS);
        let d = a.decide(false, Some(11 * MS));
        assert!(d.fault_reset && d.hold_zero, "{d:?}");
        // The next write lowers the bit (an edge needs it low in between).
        assert!(!a.decide(false, Some(12 * MS)).fault_reset);
        assert!(a.decide(false, Some(13 * MS)).fault_reset);
    }

    /// Hole 4: a restarted bridge set its reset bit at once and cleared an
    /// e-stop pressed and released while it was down.
    #[test]
    fn a_safety_latch_is_reset_only_when_a_command_asks() {
        let mut a = Arming::default();
        a.observe(TRIPPED | status::ESTOP_LATCHED, 0.0, 0);
        a.observe(TRIPPED | status::ESTOP_LATCHED, 0.0, 0);
        for k in 0..10 {
            let d = a.decide(false, Some(k));
            assert!(!d.fault_reset && d.hold_zero);
        }
        assert!(a.decide(true, Some(20)).fault_reset, "the operator's reset");
    }

    /// Hole 5: after a re-arm the live set-point went out in the same frame.
    #[test]
    fn after_a_rearm_zero_is_held_until_a_newer_command() {
        let mut a = Arming::default();
        a.observe(TRIPPED, 0.0, 0);
        a.observe(TRIPPED, 0.0, 0);
        assert!(a.decide(false, Some(MS)).fault_reset);
        a.observe(READY, 0.0, 100 * MS);
        assert!(a.rearm_hold());
        let d = a.decide(false, Some(90 * MS));
        assert!(
            d.hold_zero && !d.fault_reset,
            "a command from before the re-arm"
        );
        let d = a.decide(false, Some(120 * MS));
        assert!(!d.hold_zero && !a.rearm_hold());
        // No further hold once released.
        assert!(!a.decide(false, Some(120 * MS)).hold_zero);
    }

    #[test]
    fn a_plc_found_ready_at_start_is_not_a_rearm() {
        let mut a = Arming::default();
        a.observe(READY, 0.0, 100 * MS);
        assert!(!a.decide(false, Some(50 * MS)).hold_zero);
    }
}
