//! The protective stop: one rule that every moving mode of the action
//! process obeys, applied to the law's command before it leaves.
//!
//! 1. Deadlines. The pose, the scan, the vehicle state (the PLC's odometry)
//!    and the sequencer's command each have one ([safety] and [control] of
//!    vehicle.toml). Any input past it: the truck is ramped to standstill
//!    at `safety.stop_decel_mps2`, steering held, and action/status says
//!    which input ([`shared::msg::stale_input`]). The law starts again from
//!    standstill once every input is fresh.
//! 2. The protective field ahead ([`field`]): the space the body and the
//!    fork sweep within the stopping distance at the present speed, checked
//!    against the newest scan and against what the laser saw occupied out
//!    of its view ([`seen`]). Inside a docking move the load's bay at the
//!    goal is muted (the pallet the camera measured, or the rack it goes
//!    into); nothing else is.
//! 3. The rear protection. Reversing is blind: its speed is capped at what
//!    the rear bumper stops within its travel, the field behind is checked
//!    against what the laser saw, and reversing into space it has not seen
//!    free within `safety.seen_keep_s` is refused (a protective stop that
//!    says so).
//!
//! A stop for the field is held for [`HOLD_S`] after the field is clear at
//! the speed the law asks for, so that the truck does not creep toward what
//! stopped it in a series of starts.

pub mod field;
pub mod seen;

use crate::control::Command;
use field::{FieldParams, Mute, Outline, Sweep};
use seen::{Seen, SeenMap};
use shared::config::VehicleConfig;
use shared::geometry::Pose2;
use shared::msg::ProtectiveStop;

/// A field stop is held this long after the field is clear again.
pub const HOLD_S: f64 = 0.5;
/// Cells of the seen map.
const CELL_M: f64 = 0.1;

/// What the filter needs of one step.
#[derive(Debug, Clone, Copy)]
pub struct StepInputs<'a> {
    pub now_ns: u64,
    pub dt_s: f64,
    pub pose: Pose2,
    /// The law's command for this step.
    pub wish: Command,
    /// The last command sent (the ramp starts from it).
    pub previous: Command,
    /// The measured rear-wheel speed.
    pub measured_v_mps: f64,
    /// World points of the newest scan (already placed with its pose).
    pub scan: &'a [(f64, f64)],
    /// The LRF's pose when the newest scan was taken (for what it could see).
    pub sensor: Option<Pose2>,
    /// Inside a docking move: the bay to mute.
    pub mute: Option<Mute>,
    /// The running action's speed limit.
    pub v_limit_mps: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    pub command: Command,
    pub stop: ProtectiveStop,
    /// The reversing cap lowered the law's speed.
    pub capped: bool,
}

pub struct Protection {
    field: FieldParams,
    seen: SeenMap,
    stop_decel_mps2: f64,
    reverse_max_mps: f64,
    /// Control period + bridge cycle: added to the laser's period.
    reaction_base_s: f64,
    /// The laser's recent scan intervals (ns), newest last.
    intervals: [u64; 4],
    last_scan_ns: u64,
    /// The field stop being held, and when its field was last seen occupied.
    holding: Option<(ProtectiveStop, u64)>,
    half_fov_rad: f64,
    max_range_m: f64,
}

impl Protection {
    pub fn new(cfg: &VehicleConfig) -> Self {
        let g = &cfg.geometry;
        let s = &cfg.safety;
        Self {
            field: FieldParams {
                outline: Outline {
                    front_m: g.front_m + g.fork_length_m,
                    rear_m: g.rear_m,
                    half_width_m: g.width_m / 2.0,
                },
                wheelbase_m: g.wheelbase_m,
                side_m: s.field_side_m,
                margin_m: s.field_margin_m,
                stop_decel_mps2: s.stop_decel_mps2,
            },
            seen: SeenMap::new(
                CELL_M,
                s.seen_keep_s,
                crate::control::obstacles::LRF_MAX_RANGE_M,
            ),
            stop_decel_mps2: s.stop_decel_mps2,
            reverse_max_mps: s.reverse_max_mps(),
            reaction_base_s: 1.0 / cfg.control.rate_hz + 1.0 / cfg.bridge.rate_hz,
            intervals: [0; 4],
            last_scan_ns: 0,
            holding: None,
            half_fov_rad: crate::control::obstacles::LRF_HALF_FOV_RAD,
            max_range_m: crate::control::obstacles::LRF_MAX_RANGE_M,
        }
    }

    pub fn reverse_max_mps(&self) -> f64 {
        self.reverse_max_mps
    }

    pub fn field(&self) -> &FieldParams {
        &self.field
    }

    /// What the laser saw, for a successor ([`seen::SeenSnapshot`]).
    pub fn seen_snapshot(&self, now_ns: u64) -> seen::SeenSnapshot {
        self.seen.snapshot(now_ns)
    }

    /// A predecessor's seen map; returns the cells taken.
    pub fn restore_seen(&mut self, snap: &seen::SeenSnapshot, now_ns: u64) -> usize {
        self.seen.restore(snap, now_ns)
    }

    /// A scan from `sensor` (the LRF's world pose) at `stamp_ns`.
    pub fn on_scan(&mut self, sensor: Pose2, scan: &shared::msg::Scan) {
        if self.last_scan_ns != 0 && scan.stamp_ns > self.last_scan_ns {
            self.intervals.rotate_left(1);
            self.intervals[3] = scan.stamp_ns - self.last_scan_ns;
        }
        self.last_scan_ns = self.last_scan_ns.max(scan.stamp_ns);
        let count = usize::from(scan.count).min(shared::msg::SCAN_STEPS);
        self.seen.insert(
            sensor,
            f64::from(scan.angle_min_rad),
            f64::from(scan.angle_step_rad),
            &scan.ranges_mm[..count],
            crate::control::obstacles::LRF_MIN_RANGE_MM,
            scan.stamp_ns,
        );
    }

    /// Until the next scan shows what entered the field: the laser's longest
    /// recent period (a tenth of a second before two scans were seen), a
    /// control period and a bridge cycle.
    pub fn reaction_s(&self) -> f64 {
        let period = self.intervals.iter().copied().max().unwrap_or(0);
        let period_s = if period == 0 {
            0.1
        } else {
            period as f64 * 1e-9
        };
        period_s.min(2.0) + self.reaction_base_s
    }

    /// A ramp from `previous` to standstill at the stop deceleration.
    pub fn ramp(&self, previous: Command, dt_s: f64) -> Command {
        let dv = self.stop_decel_mps2 * dt_s.max(0.0);
        let v = previous.v_mps;
        Command {
            v_mps: if v.is_finite() {
                v - v.clamp(-dv, dv)
            } else {
                0.0
            },
            steer_rad: if previous.steer_rad.is_finite() {
                previous.steer_rad
            } else {
                0.0
            },
        }
    }

    /// A protective stop for a stale input: the ramp; a held field stop is
    /// dropped (the law starts afresh).
    pub fn stale(&mut self, previous: Command, dt_s: f64) -> Verdict {
        self.holding = None;
        Verdict {
            command: self.ramp(previous, dt_s),
            stop: ProtectiveStop::Stale,
            capped: false,
        }
    }

    /// The field and the rear protection applied to the law's wish.
    pub fn filter(&mut self, inp: &StepInputs) -> Verdict {
        let mut wish = inp.wish;
        let mut capped = false;
        if wish.v_mps < -self.reverse_max_mps {
            wish.v_mps = -self.reverse_max_mps;
            capped = true;
        }
        // Which way the truck moves: the wish, or the way it still rolls.
        let moving = if wish.v_mps.abs() > 1e-6 {
            wish.v_mps
        } else {
            inp.measured_v_mps
        };
        let hit = if moving.abs() < 1e-3 {
            None
        } else {
            let v = moving.signum() * moving.abs().max(inp.measured_v_mps.abs());
            let sweep = self
                .field
                .sweep(inp.pose, v, wish.steer_rad, self.reaction_s());
            self.check(inp, &sweep)
        };
        let now = inp.now_ns;
        match (hit, self.holding) {
            (Some(stop), _) => self.holding = Some((stop, now)),
            (None, Some((_, since))) if now.saturating_sub(since) as f64 * 1e-9 >= HOLD_S => {
                self.holding = None
            }
            _ => {}
        }
        match self.holding {
            Some((stop, _)) => Verdict {
                command: self.ramp(inp.previous, inp.dt_s),
                stop,
                capped,
            },
            None => Verdict {
                command: wish,
                stop: ProtectiveStop::None,
                capped,
            },
        }
    }

    fn check(&self, inp: &StepInputs, sweep: &Sweep) -> Option<ProtectiveStop> {
        let f = &self.field;
        let muted = |x: f64, y: f64| inp.mute.is_some_and(|m| m.contains(x, y));
        let intrudes =
            |x: f64, y: f64, r: f64| !muted(x, y) && f.intrudes(&inp.pose, sweep, x, y, r);
        let cell_r = CELL_M * std::f64::consts::FRAC_1_SQRT_2;
        // The cells around the sweep, for what the laser saw out of its view.
        let reach = sweep.length_m
            + f.outline.front_m.max(f.outline.rear_m)
            + f.outline.half_width_m
            + f.side_m
            + CELL_M;
        let (x0, y0) = (inp.pose.x - reach, inp.pose.y - reach);
        let (x1, y1) = (inp.pose.x + reach, inp.pose.y + reach);
        if sweep.sign > 0.0 {
            if inp.scan.iter().any(|&(x, y)| intrudes(x, y, 0.0)) {
                return Some(ProtectiveStop::FieldFront);
            }
            let out_of_view = |x: f64, y: f64| match inp.sensor {
                Some(s) => {
                    let (dx, dy) = (x - s.x, y - s.y);
                    let bearing = shared::geometry::wrap(dy.atan2(dx) - s.theta);
                    bearing.abs() > self.half_fov_rad || dx.hypot(dy) > self.max_range_m
                }
                None => true,
            };
            let remembered = self.seen.centres(x0, y0, x1, y1).any(|(x, y)| {
                out_of_view(x, y)
                    && self.seen.at(x, y, inp.now_ns) == Seen::Occupied
                    && intrudes(x, y, cell_r)
            });
            return remembered.then_some(ProtectiveStop::FieldFront);
        }
        // Reversing: every cell the sweep enters must have been seen free.
        let mut unseen = false;
        for (x, y) in self.seen.centres(x0, y0, x1, y1) {
            if f.outline_contains(&inp.pose, x, y) {
                continue;
            }
            match self.seen.at(x, y, inp.now_ns) {
                Seen::Occupied if intrudes(x, y, cell_r) => {
                    return Some(ProtectiveStop::FieldRear);
                }
                Seen::Unknown if !unseen && intrudes(x, y, 0.0) => unseen = true,
                _ => {}
            }
        }
        if inp.scan.iter().any(|&(x, y)| intrudes(x, y, 0.0)) {
            return Some(ProtectiveStop::FieldRear);
        }
        unseen.then_some(ProtectiveStop::RearUnseen)
    }
}

impl FieldParams {
    /// Whether a world point is inside the outline at `pose` (the truck's
    /// own footprint: the laser cannot see there, nor need it).
    pub fn outline_contains(&self, pose: &Pose2, x: f64, y: f64) -> bool {
        let (s, c) = pose.theta.sin_cos();
        let (dx, dy) = (x - pose.x, y - pose.y);
        self.outline
            .distance_local(c * dx + s * dy, -s * dx + c * dy)
            == 0.0
    }
}

#[cfg(test)]
mod tests;
