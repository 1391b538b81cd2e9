//! The PLC's own logic, as the real one runs it: heartbeat watchdog, arming by a
//! fault reset, bumper and e-stop latches, and which set-points reach the motors.
//! Bumpers and the e-stop act here, not in the PC's software (DESIGN.md §3.2).
//! The fork's load sensor only reports, in the status word.

use shared::model::Setpoints;
use shared::msg::plc_status;

use shared::protocol::plc::{Holding, control};

#[derive(Debug, Clone)]
pub struct PlcLogic {
    watchdog_s: f64,
    last_heartbeat: Option<u16>,
    last_change_s: f64,
    /// Starts tripped: the PC must show a live heartbeat and reset the fault.
    pub tripped: bool,
    bumper_latched: bool,
    estop_latched: bool,
    /// Trips since start (watchdog only).
    pub watchdog_trips: u32,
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
            watchdog_trips: 0,
        }
    }

    /// One PLC cycle at time `now_s` with the holding registers as last written,
    /// the bumper contacts (front, rear), the e-stop input, the fork height and
    /// the fork's load sensor.
    pub fn cycle(
        &mut self,
        now_s: f64,
        regs: &Holding,
        bumpers: (bool, bool),
        estop: bool,
        fork_m: f64,
        load: bool,
    ) -> PlcOutput {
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
        if bumpers.0 || bumpers.1 {
            self.bumper_latched = true;
        }
        if estop {
            self.estop_latched = true;
        }
        let control = regs.control;
        if control & control::FAULT_RESET != 0
            && heartbeat_alive
            && !estop
            && !(bumpers.0 || bumpers.1)
        {
            self.tripped = false;
            self.bumper_latched = false;
            self.estop_latched = false;
        }
        let ready = !self.tripped && !self.bumper_latched && !self.estop_latched;
        let mut status = 0;
        if bumpers.0 {
            status |= plc_status::BUMPER_FRONT;
        }
        if bumpers.1 {
            status |= plc_status::BUMPER_REAR;
        }
        if estop {
            status |= plc_status::ESTOP;
        }
        if self.tripped {
            status |= plc_status::WATCHDOG_TRIPPED;
        }
        if load {
            status |= plc_status::LOAD;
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
                fork_m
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

    #[test]
    fn starts_tripped_and_arms_on_reset_with_live_heartbeat() {
        let mut plc = PlcLogic::new(200);
        let out = plc.cycle(0.0, &regs(500, 1, RUN), (false, false), false, 0.0, false);
        assert_eq!(out.setpoints.v_mps, 0.0);
        assert!(out.status & plc_status::WATCHDOG_TRIPPED != 0);
        let out = plc.cycle(0.02, &regs(500, 2, ARM), (false, false), false, 0.0, false);
        assert!((out.setpoints.v_mps - 0.5).abs() < 1e-9);
        assert!(out.status & plc_status::DRIVE_READY != 0);
    }

    #[test]
    fn a_stalled_heartbeat_trips_after_the_watchdog_and_needs_a_reset() {
        let mut plc = PlcLogic::new(200);
        plc.cycle(0.0, &regs(500, 1, ARM), (false, false), false, 0.0, false);
        let ok = plc.cycle(0.19, &regs(500, 1, RUN), (false, false), false, 0.0, false);
        assert!(ok.setpoints.v_mps > 0.0);
        let tripped = plc.cycle(0.21, &regs(500, 1, RUN), (false, false), false, 0.0, false);
        assert_eq!(tripped.setpoints.v_mps, 0.0);
        assert_eq!(plc.watchdog_trips, 1);
        // A live heartbeat alone does not re-arm.
        let still = plc.cycle(0.25, &regs(500, 2, RUN), (false, false), false, 0.0, false);
        assert_eq!(still.setpoints.v_mps, 0.0);
        let armed = plc.cycle(0.27, &regs(500, 3, ARM), (false, false), false, 0.0, false);
        assert!(armed.setpoints.v_mps > 0.0);
    }

    #[test]
    fn bumper_switches_the_motors_off_until_reset() {
        let mut plc = PlcLogic::new(200);
        plc.cycle(0.0, &regs(500, 1, ARM), (false, false), false, 0.0, false);
        let hit = plc.cycle(0.01, &regs(500, 2, RUN), (true, false), false, 0.0, false);
        assert!(!hit.motors_enabled && hit.setpoints.v_mps == 0.0);
        assert!(hit.status & plc_status::BUMPER_FRONT != 0);
        let clear = plc.cycle(0.02, &regs(500, 3, RUN), (false, false), false, 0.0, false);
        assert!(!clear.motors_enabled, "latched until reset");
        let reset = plc.cycle(0.03, &regs(500, 4, ARM), (false, false), false, 0.0, false);
        assert!(reset.motors_enabled);
    }

    #[test]
    fn estop_blocks_reset_while_pressed() {
        let mut plc = PlcLogic::new(200);
        plc.cycle(0.0, &regs(500, 1, ARM), (false, false), true, 0.0, false);
        let out = plc.cycle(0.01, &regs(500, 2, ARM), (false, false), true, 0.0, false);
        assert!(!out.motors_enabled && out.status & plc_status::ESTOP != 0);
    }

    #[test]
    fn fork_holds_without_lift_enable() {
        let mut plc = PlcLogic::new(200);
        let out = plc.cycle(
            0.0,
            &Holding {
                fork_mm: 900,
                heartbeat: 1,
                ..Default::default()
            },
            (false, false),
            false,
            0.4,
            false,
        );
        assert_eq!(out.setpoints.fork_m, 0.4);
    }

    #[test]
    fn the_load_sensor_shows_in_the_status_whatever_the_state() {
        let mut plc = PlcLogic::new(200);
        let tripped = plc.cycle(0.0, &regs(0, 1, RUN), (false, false), false, 0.1, true);
        assert!(tripped.status & plc_status::LOAD != 0);
        let armed = plc.cycle(0.01, &regs(0, 2, ARM), (false, false), false, 0.1, false);
        assert!(armed.status & plc_status::LOAD == 0);
    }
}
