//! Turning on the spot: not one of the paper's laws, the manoeuvre a
//! rear-steered truck uses to face a via point behind it. At full lock
//! (delta_max = 1.3 rad) O_b moves at v cos(delta) (0.27 v) while the body turns
//! at theta' = -(v / l) sin(delta): it pivots about a point l / tan(delta)
//! (0.33 m) from O_b, and the rear sweeps a circle of about its length. The
//! forward laws cannot turn toward a goal behind them (their speed is
//! k1 rho cos(alpha) <= 0 there), so the sequencer turns first and then
//! tracks the path.
//!
//! Steering: delta = -sign(e) 0.95 delta_max for a heading error e (a
//! positive e needs theta' > 0, that is sin(delta) < 0 with v > 0); speed
//! the sweep's ([`turn_speed`]: no point of the body faster than v_max),
//! braking at profile_decel_mps2 on the wheel's travel left to the
//! tolerance, at least v_min, the wheel reaching its angle first.
//! Done within TURN_TOLERANCE_RAD; the path tracker takes the rest. The
//! action process refuses to turn (reports blocked) while anything the laser
//! sees or remembers is within [`sweep_radius`] of O_b.

use super::{Command, ControlParams, Limiter, Pose2};
use shared::config::VehicleConfig;
use shared::geometry::{limit, wrap};

/// The radius about O_b that the body sweeps while turning at 0.95 full
/// lock: the pivot's offset l / tan(delta), the far rear corner from the
/// pivot, and a margin.
pub fn sweep_radius(cfg: &VehicleConfig) -> f64 {
    let g = &cfg.geometry;
    let pivot = g.wheelbase_m / (0.95 * cfg.limits.steer_max_rad).tan();
    pivot + g.rear_m.hypot(g.width_m / 2.0 + pivot) + 0.1
}

/// The wheel speed at which no point of the body (the rear corners, the
/// fork's tips) moves faster than v_max while pivoting at 0.95 full lock:
/// the body turns at theta' = v sin(delta) / l about the pivot, and the
/// farthest point is r_far from it, so v = v_max l / (sin(delta) r_far)
/// (0.56 m/s for the forklift; 0.4 m/s was a constant before).
pub fn turn_speed(cfg: &VehicleConfig) -> f64 {
    let g = &cfg.geometry;
    let delta = 0.95 * cfg.limits.steer_max_rad;
    let pivot = g.wheelbase_m / delta.tan();
    let side = g.width_m / 2.0 + pivot;
    let r_far = g
        .rear_m
        .hypot(side)
        .max((g.front_m + g.fork_length_m).hypot(side));
    let v = cfg.limits.v_max_mps * g.wheelbase_m / (delta.sin() * r_far);
    if v.is_finite() && v > 0.0 {
        v.min(cfg.limits.v_max_mps)
    } else {
        cfg.control.v_min_mps
    }
}

/// The turn's speed before [`Turn::with_speed`] is given the sweep's.
pub const V_TURN_MPS: f64 = 0.4;
pub const TURN_TOLERANCE_RAD: f64 = 0.087;

#[derive(Debug, Clone)]
pub struct Turn {
    heading: f64,
    v_turn: f64,
    limiter: Limiter,
    reached: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurnOutput {
    pub command: Command,
    pub reached: bool,
    pub error_rad: f64,
}

impl Turn {
    pub fn new(heading: f64) -> Self {
        Self::with_speed(heading, V_TURN_MPS)
    }

    /// A turn at most at `v_turn` (see [`turn_speed`]).
    pub fn with_speed(heading: f64, v_turn: f64) -> Self {
        Self {
            heading,
            v_turn: if v_turn.is_finite() && v_turn > 0.0 {
                v_turn
            } else {
                V_TURN_MPS
            },
            limiter: Limiter::new(),
            reached: false,
        }
    }

    pub fn limiter_mut(&mut self) -> &mut Limiter {
        &mut self.limiter
    }

    pub fn step(
        &mut self,
        p: &ControlParams,
        pose: Pose2,
        measured_steer: Option<f64>,
        dt: f64,
    ) -> TurnOutput {
        let e = wrap(self.heading - pose.theta);
        if !e.is_finite() {
            return TurnOutput {
                command: self.limiter.stop(p, dt),
                reached: false,
                error_rad: e,
            };
        }
        if e.abs() < TURN_TOLERANCE_RAD {
            self.reached = true;
        }
        if self.reached {
            return TurnOutput {
                command: self.limiter.stop(p, dt),
                reached: true,
                error_rad: e,
            };
        }
        let delta = 0.95 * p.steer_max_rad;
        // The wheel's travel left to the tolerance, and the speed that stops
        // in it at profile_decel_mps2 (a trapezoid on the angle left).
        let left = (e.abs() - TURN_TOLERANCE_RAD).max(0.0) * p.wheelbase_m / delta.sin().max(1e-3);
        let want =
            super::profile::stopping_speed(left, p.profile_decel_mps2, p.v_min_mps, self.v_turn);
        let raw = Command {
            // `limit`: a speed limit below v_min (a command's) is the cap,
            // where `clamp` panicked (hole 9 of issue 11).
            v_mps: limit(want, p.v_min_mps, self.v_turn.min(p.v_max_mps)),
            steer_rad: -e.signum() * delta,
        };
        TurnOutput {
            command: self.limiter.apply_steer_first(raw, measured_steer, p, dt),
            reached: false,
            error_rad: e,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testutil::{drive_model, params};

    /// Closed loop on the kinematics with the wheel following the set-point
    /// at the steering rate limit.
    fn run(theta0: f64, heading: f64) -> (Pose2, f64, bool) {
        let p = params();
        let mut t = Turn::with_speed(
            heading,
            turn_speed(&crate::control::testutil::vehicle_config()),
        );
        let mut pose = Pose2::new(0.0, 0.0, theta0);
        let mut steer = 0.0;
        let mut travel: f64 = 0.0;
        for _ in 0..2000 {
            let o = t.step(&p, pose, Some(steer), p.period_s);
            if o.reached {
                return (pose, travel, true);
            }
            let ds = p.steer_rate_max_radps * p.period_s;
            steer += (o.command.steer_rad - steer).clamp(-ds, ds);
            pose = drive_model(pose, o.command.v_mps, steer, p.wheelbase_m, 50);
            travel = travel.max(pose.x.hypot(pose.y));
        }
        (pose, travel, false)
    }

    /// Hole 9 (issue 11), `control.v_min_mps` above a command's speed limit.
    /// Before: `(K_TURN |e|).clamp(v_min 0.05, v_max 0.01)` panicked
    /// ("min > max") in the action process. After: the cap wins, the wheel
    /// turns no faster than the command's limit.
    #[test]
    fn a_speed_limit_below_v_min_caps_the_turn_and_does_not_panic() {
        let mut p = params();
        p.v_max_mps = 0.01;
        let mut t = Turn::new(3.0);
        let mut top: f64 = 0.0;
        for _ in 0..100 {
            let o = t.step(&p, Pose2::new(0.0, 0.0, 0.0), Some(-1.2), p.period_s);
            top = top.max(o.command.v_mps.abs());
        }
        assert!(top > 0.0 && top <= 0.01, "{top}");
    }

    /// The sweep's speed: the farthest point of the body at v_max.
    #[test]
    fn the_turn_runs_at_the_speed_its_sweep_allows() {
        let cfg = crate::control::testutil::vehicle_config();
        let v = turn_speed(&cfg);
        let g = &cfg.geometry;
        let delta = 0.95 * cfg.limits.steer_max_rad;
        let pivot = g.wheelbase_m / delta.tan();
        let rate = v * delta.sin() / g.wheelbase_m;
        let corner = rate * g.rear_m.hypot(g.width_m / 2.0 + pivot);
        assert!((corner - cfg.limits.v_max_mps).abs() < 1e-9, "{corner}");
        assert!(v > V_TURN_MPS && v < cfg.limits.v_max_mps, "{v}");
        // Faster than the constant it replaces, and still within the tolerance.
        let (pose, _, reached) = run(0.0, 3.1);
        assert!(reached && wrap(pose.theta - 3.1).abs() < TURN_TOLERANCE_RAD + 0.05);
    }

    #[test]
    fn it_turns_round_either_way_nearly_on_the_spot() {
        for (from, to) in [(0.0, 3.1), (0.0, -3.1), (1.0, -1.0), (-2.5, 2.5)] {
            let (pose, travel, reached) = run(from, to);
            assert!(reached, "{from} -> {to}: {pose:?}");
            assert!(wrap(pose.theta - to).abs() < TURN_TOLERANCE_RAD + 0.02);
            // O_b stays within a small circle: l / tan(0.95 delta_max) and the
            // steering transients.
            assert!(travel < 1.2, "{from} -> {to}: O_b moved {travel:.2} m");
        }
    }
}
