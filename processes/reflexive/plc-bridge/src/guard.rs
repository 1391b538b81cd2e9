//! What the bridge writes to the PLC, decided from the newest motor command:
//! zero whenever the command is older than its deadline, clamped to the
//! vehicle's limits, NaN or infinite values refused and counted (docs/safety.md).

use shared::config::Limits;
use shared::geometry::limit;
use shared::msg::{CommandMode, MotorCommand};

/// Set-points for one bridge cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Decision {
    pub v_mps: f64,
    pub steer_rad: f64,
    pub fork_m: f64,
    pub fault_reset: bool,
    /// The command was fresh and accepted.
    pub live: bool,
}

#[derive(Debug, Clone, Default)]
pub struct Guard {
    pub deadline_ns: u64,
    pub refused: u32,
    pub stale_cycles: u32,
    /// Last accepted fork height: a stale link holds the fork, never drops it.
    fork_hold_m: Option<f64>,
    last_refused_seq: Option<u64>,
}

impl Guard {
    pub fn new(deadline_ms: u64) -> Self {
        Self {
            deadline_ns: deadline_ms * 1_000_000,
            ..Default::default()
        }
    }

    /// `cmd` is the newest command received so far (if any), `fork_now_m` the
    /// measured fork height.
    pub fn decide(
        &mut self,
        cmd: Option<&MotorCommand>,
        now_ns: u64,
        limits: &Limits,
        fork_now_m: f64,
    ) -> Decision {
        let hold = Decision {
            fork_m: self.fork_hold_m.unwrap_or(fork_now_m),
            ..Default::default()
        };
        let Some(c) = cmd else {
            self.stale_cycles += 1;
            return hold;
        };
        if ![c.v_mps, c.steer_rad, c.fork_m]
            .iter()
            .all(|v| v.is_finite())
        {
            if self.last_refused_seq != Some(c.seq) {
                self.refused += 1;
                self.last_refused_seq = Some(c.seq);
                tracing::warn!("refused motor command {}: non-finite value", c.seq);
            }
            return hold;
        }
        if now_ns.saturating_sub(c.stamp_ns) > self.deadline_ns || c.stamp_ns > now_ns {
            self.stale_cycles += 1;
            return Decision {
                fault_reset: false,
                ..hold
            };
        }
        // `limit`, not `clamp`: bounds from configuration never panic here.
        let fork = limit(c.fork_m, limits.fork_min_m, limits.fork_max_m);
        self.fork_hold_m = Some(fork);
        Decision {
            v_mps: limit(c.v_mps, -limits.v_max_mps, limits.v_max_mps),
            steer_rad: limit(c.steer_rad, -limits.steer_max_rad, limits.steer_max_rad),
            fork_m: fork,
            fault_reset: c.fault_reset,
            live: true,
        }
    }
}

/// An operator's manual commands (`forkmesh drive`) take precedence over the
/// automatic ones while they are fresh, like a forklift's manual-mode switch:
/// an idle action process publishing zeros does not fight a jog.
#[derive(Debug, Clone, Default)]
pub struct Selector {
    manual: Option<MotorCommand>,
    auto: Option<MotorCommand>,
}

impl Selector {
    pub fn offer(&mut self, c: MotorCommand) {
        if c.mode == CommandMode::Manual as u8 {
            self.manual = Some(c);
        } else {
            self.auto = Some(c);
        }
    }

    /// The command to act on: a manual one within `deadline_ns`, else the
    /// newest automatic one (the guard then judges its age).
    pub fn select(&self, now_ns: u64, deadline_ns: u64) -> Option<&MotorCommand> {
        match &self.manual {
            Some(m) if now_ns.saturating_sub(m.stamp_ns) <= deadline_ns => Some(m),
            _ => self.auto.as_ref().or(self.manual.as_ref()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> Limits {
        Limits {
            v_max_mps: 0.8,
            steer_max_rad: 1.3,
            accel_max_mps2: 0.6,
            steer_rate_max_radps: 1.5,
            fork_min_m: 0.0,
            fork_max_m: 1.5,
        }
    }

    fn cmd(stamp_ns: u64, v: f64, steer: f64, fork: f64) -> MotorCommand {
        MotorCommand {
            stamp_ns,
            seq: stamp_ns,
            v_mps: v,
            steer_rad: steer,
            fork_m: fork,
            ..Default::default()
        }
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn fresh_commands_pass_clamped() {
        let mut g = Guard::new(150);
        let d = g.decide(
            Some(&cmd(100 * MS, 2.0, -3.0, 9.0)),
            120 * MS,
            &limits(),
            0.0,
        );
        assert!(d.live);
        assert_eq!((d.v_mps, d.steer_rad, d.fork_m), (0.8, -1.3, 1.5));
    }

    /// Hole 9 (issue 11), `limits.fork_min_m = nan`. Before: the guard's
    /// `fork_m.clamp(nan, 1.5)` panicked on the first fresh command (and the
    /// config let the NaN through). After: the config refuses it (see
    /// shared's vehicle tests) and the guard's limits cannot panic whatever
    /// they are: a NaN bound is no bound, crossed bounds give the upper one.
    #[test]
    fn limits_from_a_bad_config_do_not_panic_the_guard() {
        let mut g = Guard::new(150);
        let mut l = limits();
        l.fork_min_m = f64::NAN;
        let d = g.decide(Some(&cmd(100 * MS, 0.5, 0.0, 0.7)), 110 * MS, &l, 0.0);
        assert_eq!((d.v_mps, d.fork_m, d.live), (0.5, 0.7, true));
        l.v_max_mps = f64::NAN;
        l.fork_min_m = 2.0;
        let d = g.decide(Some(&cmd(100 * MS, 0.5, 0.0, 0.7)), 110 * MS, &l, 0.0);
        assert_eq!(d.fork_m, 1.5, "crossed bounds: the upper one");
    }

    /// Any valid command (set-points far outside the limits, any age, any
    /// mode) gives set-points within the shipped limits, zero when stale.
    #[test]
    fn any_valid_command_gives_set_points_within_the_limits() {
        let l = shared::fuzz::vehicle_config().limits;
        shared::fuzz::run_for("bridge guard", 1000, |u| {
            let mut g = Guard::new(150);
            let mut now = 1_000 * MS;
            for _ in 0..u.int_in_range(1..=20)? {
                now += u64::from(u.int_in_range(0..=400u32)?) * MS;
                let age = u64::from(u.int_in_range(0..=300u32)?) * MS;
                let c = shared::fuzz::motor_command(u, now.saturating_sub(age))?;
                let d = g.decide(Some(&c), now, &l, shared::fuzz::num(u, -1.0, 3.0)?);
                assert!(d.v_mps.abs() <= l.v_max_mps && d.steer_rad.abs() <= l.steer_max_rad);
                assert!(d.v_mps.is_finite() && d.steer_rad.is_finite() && d.fork_m.is_finite());
                if d.live {
                    assert!((l.fork_min_m..=l.fork_max_m).contains(&d.fork_m), "{d:?}");
                } else {
                    assert_eq!((d.v_mps, d.steer_rad), (0.0, 0.0));
                }
                assert_eq!(d.live, age <= 150 * MS, "{d:?}");
            }
            Ok(())
        });
    }

    #[test]
    fn stale_commands_give_zero_and_hold_the_fork() {
        let mut g = Guard::new(150);
        g.decide(
            Some(&cmd(100 * MS, 0.5, 0.2, 0.7)),
            110 * MS,
            &limits(),
            0.0,
        );
        let at_deadline = g.decide(
            Some(&cmd(100 * MS, 0.5, 0.2, 0.7)),
            250 * MS,
            &limits(),
            0.0,
        );
        assert!(at_deadline.live, "exactly at the deadline is still fresh");
        let d = g.decide(
            Some(&cmd(100 * MS, 0.5, 0.2, 0.7)),
            251 * MS,
            &limits(),
            0.0,
        );
        assert!(!d.live);
        assert_eq!((d.v_mps, d.steer_rad, d.fork_m), (0.0, 0.0, 0.7));
        assert_eq!(g.stale_cycles, 1);
    }

    #[test]
    fn no_command_holds_the_measured_fork() {
        let mut g = Guard::new(150);
        let d = g.decide(None, 5, &limits(), 0.42);
        assert_eq!((d.v_mps, d.fork_m, d.live), (0.0, 0.42, false));
    }

    #[test]
    fn non_finite_is_refused_and_counted_once() {
        let mut g = Guard::new(150);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut c = cmd(100 * MS, bad, 0.0, 0.0);
            c.seq = bad.to_bits();
            let d = g.decide(Some(&c), 101 * MS, &limits(), 0.0);
            assert!(!d.live && d.v_mps == 0.0);
            g.decide(Some(&c), 102 * MS, &limits(), 0.0);
        }
        assert_eq!(g.refused, 3);
    }

    #[test]
    fn a_command_from_the_future_is_not_trusted() {
        let mut g = Guard::new(150);
        assert!(
            !g.decide(
                Some(&cmd(500 * MS, 0.5, 0.0, 0.0)),
                100 * MS,
                &limits(),
                0.0
            )
            .live
        );
    }

    #[test]
    fn a_fresh_manual_command_wins_over_automatic_ones() {
        let mut sel = Selector::default();
        let mut auto = cmd(100 * MS, 0.0, 0.0, 0.0);
        auto.mode = CommandMode::Idle as u8;
        let mut manual = cmd(90 * MS, 0.4, 0.1, 0.0);
        manual.mode = CommandMode::Manual as u8;
        sel.offer(manual);
        sel.offer(auto);
        assert_eq!(sel.select(120 * MS, 150 * MS).unwrap().v_mps, 0.4);
        // Once the jog stops, the automatic commands take over again.
        assert_eq!(sel.select(300 * MS, 150 * MS).unwrap().v_mps, 0.0);
        assert!(Selector::default().select(0, 150 * MS).is_none());
    }
}
