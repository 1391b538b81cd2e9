//! The PLC's own logic, as a safety PLC runs it: heartbeat watchdog, arming
//! by a fault reset, bumper and e-stop latches, and which set-points reach
//! the motors. Bumpers and the e-stop act here, not in the PC's software.
//! The fork's load sensor only reports, in the status word.
//!
//! The reset rule (ISO 3691-4's reset: a deliberate act, at standstill):
//! a latch (e-stop, bumper) or a watchdog trip is cleared only on the
//! rising edge of the fault-reset bit, and only when the heartbeat is alive,
//! no contact is pressed, the truck stands (|v| below [`STANDSTILL_MPS`])
//! and the drive set-point is zero. A reset bit held high clears nothing
//! that latches after its edge; a reset sent with a speed set-point is
//! ignored. The status word shows the latches (bits 6-7) apart from the
//! contacts (bits 0-2), so that a PC starting after a press and release
//! still sees that the truck waits for the operator.

use model::Setpoints;
use shared::msg::plc_status;

use codecs::plc::{Holding, control};

/// Below this the encoder says the truck stands.
pub const STANDSTILL_MPS: f64 = 0.01;

#[derive(Debug, Clone)]
pub struct PlcLogic {
    watchdog_s: f64,
    last_heartbeat: Option<u16>,
    last_change_s: f64,
    /// Starts tripped: the PC must show a live heartbeat and reset the fault.
    pub tripped: bool,
    bumper_latched: bool,
    estop_latched: bool,
    /// The fault-reset bit in the previous cycle (resets act on its edge).
    reset_before: bool,
    /// Trips since start (watchdog only).
    pub watchdog_trips: u32,
    /// Resets refused (not at standstill, speed set-point, contact pressed).
    pub refused_resets: u32,
}

/// What the PLC reads from the vehicle in one cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlcInputs {
    /// Bumper contacts (front, rear).
    pub bumpers: (bool, bool),
    pub estop: bool,
    pub fork_m: f64,
    /// The fork's load sensor.
    pub load: bool,
    /// The traction encoder's speed.
    pub speed_mps: f64,
}

/// What the PLC decided in one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlcOutput {
    pub setpoints: Setpoints,
    /// False: motor drivers switched off (bumper, e-stop): the drive brakes.
    pub motors_enabled: bool,
    pub status: u16,
}

impl PlcLogic {
    pub fn new(watchdog_ms: u64) -> Self {
        Self {
            watchdog_s: watchdog_ms as f64 / 1000.0,
            last_heartbeat: None,
            last_change_s: f64::NEG_INFINITY,
            tripped: true,
            bumper_latched: false,
            estop_latched: false,
            reset_before: false,
            watchdog_trips: 0,
            refused_resets: 0,
        }
    }

    /// One PLC cycle at time `now_s` with the holding registers as last
    /// written and the vehicle's inputs.
    pub fn cycle(&mut self, now_s: f64, regs: &Holding, i: &PlcInputs) -> PlcOutput {
        let hb = regs.heartbeat;
        if self.last_heartbeat != Some(hb) {
            self.last_heartbeat = Some(hb);
            self.last_change_s = now_s;
        }
        let heartbeat_alive = now_s - self.last_change_s < self.watchdog_s;
        if !heartbeat_alive && !self.tripped {
            self.tripped = true;
            self.watchdog_trips += 1;
        }
        let pressed = i.bumpers.0 || i.bumpers.1;
        if pressed {
            self.bumper_latched = true;
        }
        if i.estop {
            self.estop_latched = true;
        }
        let control = regs.control;
        let reset = control & control::FAULT_RESET != 0;
        if reset && !self.reset_before {
            let standstill = i.speed_mps.abs() < STANDSTILL_MPS && regs.v_mm_s == 0;
            if heartbeat_alive && !i.estop && !pressed && standstill {
                self.tripped = false;
                self.bumper_latched = false;
                self.estop_latched = false;
            } else if self.tripped || self.bumper_latched || self.estop_latched {
                self.refused_resets += 1;
            }
        }
        self.reset_before = reset;
        let ready = !self.tripped && !self.bumper_latched && !self.estop_latched;
        let mut status = 0;
        if i.bumpers.0 {
            status |= plc_status::BUMPER_FRONT;
        }
        if i.bumpers.1 {
            status |= plc_status::BUMPER_REAR;
        }
        if i.estop {
            status |= plc_status::ESTOP;
        }
        if self.tripped {
            status |= plc_status::WATCHDOG_TRIPPED;
        }
        if i.load {
            status |= plc_status::LOAD;
        }
        if self.estop_latched {
            status |= plc_status::ESTOP_LATCHED;
        }
        if self.bumper_latched {
            status |= plc_status::BUMPER_LATCHED;
        }
        if ready && control & control::DRIVE_ENABLE != 0 {
            status |= plc_status::DRIVE_READY;
        }
        let drive = ready && control & control::DRIVE_ENABLE != 0;
        let lift = ready && control & control::LIFT_ENABLE != 0;
        let setpoints = Setpoints {
            v_mps: if drive {
                f64::from(regs.v_mm_s) / 1000.0
            } else {
                0.0
            },
            steer_rad: if drive {
                (f64::from(regs.steer_cdeg) / 100.0).to_radians()
            } else {
                0.0
            },
            // A fork that may not lift holds where it is: never drop a pallet.
            fork_m: if lift {
                f64::from(regs.fork_mm) / 1000.0
            } else {
                i.fork_m
            },
        };
        PlcOutput {
            setpoints,
            motors_enabled: !(self.bumper_latched || self.estop_latched),
            status,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn regs(v_mm_s: i16, heartbeat: u16, control: u16) -> Holding {
        Holding {
            v_mm_s,
            heartbeat,
            control,
            ..Default::default()
        }
    }

    const ARM: u16 = control::DRIVE_ENABLE | control::LIFT_ENABLE | control::FAULT_RESET;
    const RUN: u16 = control::DRIVE_ENABLE | control::LIFT_ENABLE;

    fn inp(bumpers: (bool, bool), estop: bool, speed_mps: f64) -> PlcInputs {
        PlcInputs {
            bumpers,
            estop,
            speed_mps,
            ..Default::default()
        }
    }

    const FREE: (bool, bool) = (false, false);

    /// Arm from the start: a reset edge at standstill with zero set-points.
    fn armed() -> PlcLogic {
        let mut plc = PlcLogic::new(200);
        plc.cycle(0.0, &regs(0, 1, RUN), &inp(FREE, false, 0.0));
        let out = plc.cycle(0.01, &regs(0, 2, ARM), &inp(FREE, false, 0.0));
        assert!(out.status & plc_status::DRIVE_READY != 0);
        plc
    }

    #[test]
    fn starts_tripped_and_arms_on_a_reset_at_standstill_with_zero_setpoints() {
        let mut plc = PlcLogic::new(200);
        let out = plc.cycle(0.0, &regs(500, 1, RUN), &inp(FREE, false, 0.0));
        assert_eq!(out.setpoints.v_mps, 0.0);
        assert!(out.status & plc_status::WATCHDOG_TRIPPED != 0);
        // Before: a reset in the same frame as a speed armed the PLC and the
        // truck moved at once. Now it is refused.
        let out = plc.cycle(0.02, &regs(500, 2, ARM), &inp(FREE, false, 0.0));
        assert_eq!(out.setpoints.v_mps, 0.0);
        assert_eq!(plc.refused_resets, 1);
        plc.cycle(0.03, &regs(0, 3, RUN), &inp(FREE, false, 0.0));
        let out = plc.cycle(0.04, &regs(0, 4, ARM), &inp(FREE, false, 0.0));
        assert!(out.status & plc_status::DRIVE_READY != 0);
        let out = plc.cycle(0.05, &regs(500, 5, RUN), &inp(FREE, false, 0.0));
        assert!((out.setpoints.v_mps - 0.5).abs() < 1e-9);
    }

    #[test]
    fn a_stalled_heartbeat_trips_after_the_watchdog_and_needs_a_reset() {
        let mut plc = armed();
        let ok = plc.cycle(0.19, &regs(500, 2, RUN), &inp(FREE, false, 0.5));
        assert!(ok.setpoints.v_mps > 0.0);
        let tripped = plc.cycle(0.22, &regs(500, 2, RUN), &inp(FREE, false, 0.5));
        assert_eq!(tripped.setpoints.v_mps, 0.0);
        assert_eq!(plc.watchdog_trips, 1);
        // A live heartbeat alone does not re-arm; nor a reset while rolling.
        let still = plc.cycle(0.25, &regs(0, 3, RUN), &inp(FREE, false, 0.3));
        assert_eq!(still.setpoints.v_mps, 0.0);
        plc.cycle(0.26, &regs(0, 4, ARM), &inp(FREE, false, 0.3));
        assert!(plc.tripped, "a reset while the truck rolls is refused");
        plc.cycle(0.27, &regs(0, 5, RUN), &inp(FREE, false, 0.0));
        let armed = plc.cycle(0.28, &regs(0, 6, ARM), &inp(FREE, false, 0.0));
        assert!(armed.status & plc_status::DRIVE_READY != 0);
    }

    #[test]
    fn bumper_switches_the_motors_off_until_reset_and_the_latch_shows() {
        let mut plc = armed();
        let hit = plc.cycle(0.02, &regs(500, 3, RUN), &inp((true, false), false, 0.3));
        assert!(!hit.motors_enabled && hit.setpoints.v_mps == 0.0);
        assert!(hit.status & plc_status::BUMPER_FRONT != 0);
        let clear = plc.cycle(0.03, &regs(0, 4, RUN), &inp(FREE, false, 0.0));
        assert!(!clear.motors_enabled, "latched until reset");
        assert!(clear.status & plc_status::BUMPER_LATCHED != 0);
        assert!(clear.status & plc_status::BUMPER_FRONT == 0);
        let reset = plc.cycle(0.04, &regs(0, 5, ARM), &inp(FREE, false, 0.0));
        assert!(reset.motors_enabled);
        assert!(reset.status & plc_status::BUMPER_LATCHED == 0);
    }

    #[test]
    fn a_reset_held_high_does_not_clear_a_later_estop() {
        let mut plc = armed();
        // The reset bit stays set (a stuck button, a PC that keeps asking).
        plc.cycle(0.02, &regs(0, 3, ARM), &inp(FREE, true, 0.0));
        let out = plc.cycle(0.03, &regs(0, 4, ARM), &inp(FREE, false, 0.0));
        assert!(!out.motors_enabled, "no edge, no reset");
        assert!(out.status & plc_status::ESTOP_LATCHED != 0);
        plc.cycle(0.04, &regs(0, 5, RUN), &inp(FREE, false, 0.0));
        let out = plc.cycle(0.05, &regs(0, 6, ARM), &inp(FREE, false, 0.0));
        assert!(out.motors_enabled);
    }

    #[test]
    fn estop_blocks_reset_while_pressed() {
        let mut plc = armed();
        plc.cycle(0.02, &regs(0, 3, RUN), &inp(FREE, true, 0.0));
        let out = plc.cycle(0.03, &regs(0, 4, ARM), &inp(FREE, true, 0.0));
        assert!(!out.motors_enabled && out.status & plc_status::ESTOP != 0);
    }

    #[test]
    fn fork_holds_without_lift_enable() {
        let mut plc = PlcLogic::new(200);
        let regs = Holding {
            fork_mm: 900,
            heartbeat: 1,
            ..Default::default()
        };
        let i = PlcInputs {
            fork_m: 0.4,
            ..Default::default()
        };
        assert_eq!(plc.cycle(0.0, &regs, &i).setpoints.fork_m, 0.4);
    }

    #[test]
    fn the_load_sensor_shows_in_the_status_whatever_the_state() {
        let mut plc = PlcLogic::new(200);
        let loaded = PlcInputs {
            load: true,
            ..Default::default()
        };
        let tripped = plc.cycle(0.0, &regs(0, 1, RUN), &loaded);
        assert!(tripped.status & plc_status::LOAD != 0);
        let armed = plc.cycle(0.01, &regs(0, 2, ARM), &PlcInputs::default());
        assert!(armed.status & plc_status::LOAD == 0);
    }
}
