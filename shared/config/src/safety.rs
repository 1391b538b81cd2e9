//! The `[safety]` table of vehicle.toml: the protective stop's deadlines, the
//! laser protective field and the rear protection (docs/safety.md).
//!
//! Every key has a default, so a vehicle.toml written before the table
//! loads unchanged. Bounds are physical: a deadline of zero would stop the
//! truck for ever, one above a minute would never stop it; a field margin
//! of metres would stop it in every aisle.

use super::{ConfigError, Source};
use serde::Deserialize;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// resource/vehicle older than this: the PLC link is gone or the bridge
    /// hung; odometry stops integrating and the truck is brought to a stop.
    pub vehicle_deadline_ms: u64,
    /// The sequencer's command must be refreshed within this (it republishes
    /// it every `command_refresh_ms`); older, the action ramps to a stop.
    pub command_deadline_ms: u64,
    pub command_refresh_ms: u64,
    /// action/status older than this makes the sequencer hold (the action
    /// process is down or hung).
    pub status_deadline_ms: u64,
    /// Deceleration of a protective stop (within limits.accel_max_mps2).
    pub stop_decel_mps2: f64,
    /// Added to the stopping distance of the protective field.
    pub field_margin_m: f64,
    /// Added to each side of the body (and fork) in the protective field.
    pub field_side_m: f64,
    /// What the laser saw free or occupied is kept this long for the rear
    /// protection (reversing is blind: the laser looks ahead). Long: a truck
    /// that waited in an aisle must still back out of it; what came in
    /// behind it since is the rear bumper's, at a speed the bumper stops.
    pub seen_keep_s: f64,
    /// The rear bumper's travel from contact to the body, and the brake's
    /// deceleration with the motors off: reversing is capped at the speed
    /// these stop within the travel.
    pub rear_bumper_travel_m: f64,
    pub brake_decel_mps2: f64,
    /// From a bumper contact to the brake (PLC cycle and relay).
    pub brake_reaction_ms: u64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            vehicle_deadline_ms: 200,
            command_deadline_ms: 500,
            command_refresh_ms: 50,
            status_deadline_ms: 500,
            stop_decel_mps2: 0.6,
            field_margin_m: 0.15,
            field_side_m: 0.10,
            seen_keep_s: 600.0,
            rear_bumper_travel_m: 0.05,
            brake_decel_mps2: 2.0,
            brake_reaction_ms: 10,
        }
    }
}

impl SafetyConfig {
    /// The fastest reversing speed the rear bumper stops within its travel:
    /// v t_r + v^2 / (2 b) = d.
    pub fn reverse_max_mps(&self) -> f64 {
        let (b, d) = (self.brake_decel_mps2, self.rear_bumper_travel_m);
        let t = self.brake_reaction_ms as f64 * 1e-3;
        b * (-t + (t * t + 2.0 * d / b).sqrt())
    }

    pub fn validate(&self, src: &Source, accel_max_mps2: f64) -> Result<(), ConfigError> {
        let ms = [
            ("safety.vehicle_deadline_ms", self.vehicle_deadline_ms),
            ("safety.command_deadline_ms", self.command_deadline_ms),
            ("safety.command_refresh_ms", self.command_refresh_ms),
            ("safety.status_deadline_ms", self.status_deadline_ms),
        ];
        for (key, v) in ms {
            if !(1..=60_000).contains(&v) {
                return Err(src.invalid(key, format!("must be 1..=60000 ms, is {v}")));
            }
        }
        if self.command_refresh_ms * 2 > self.command_deadline_ms {
            return Err(src.invalid(
                "safety.command_refresh_ms",
                format!(
                    "must be at most half of safety.command_deadline_ms = {} (one lost refresh must not stop the truck)",
                    self.command_deadline_ms
                ),
            ));
        }
        if self.brake_reaction_ms > 1000 {
            return Err(src.invalid("safety.brake_reaction_ms", "must be at most 1000 ms"));
        }
        let ranges = [
            ("safety.stop_decel_mps2", self.stop_decel_mps2, 0.05, 10.0),
            ("safety.field_margin_m", self.field_margin_m, 0.0, 2.0),
            ("safety.field_side_m", self.field_side_m, 0.0, 1.0),
            ("safety.seen_keep_s", self.seen_keep_s, 1.0, 3600.0),
            (
                "safety.rear_bumper_travel_m",
                self.rear_bumper_travel_m,
                0.005,
                0.5,
            ),
            ("safety.brake_decel_mps2", self.brake_decel_mps2, 0.1, 20.0),
        ];
        for (key, v, lo, hi) in ranges {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(src.invalid(key, format!("must be in {lo}..={hi}, is {v}")));
            }
        }
        if self.stop_decel_mps2 > accel_max_mps2 {
            return Err(src.invalid(
                "safety.stop_decel_mps2",
                format!("must not exceed limits.accel_max_mps2 = {accel_max_mps2}"),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reversing_cap_stops_within_the_bumper_travel() {
        let s = SafetyConfig::default();
        let v = s.reverse_max_mps();
        let d = v * s.brake_reaction_ms as f64 * 1e-3 + v * v / (2.0 * s.brake_decel_mps2);
        assert!(
            (d - s.rear_bumper_travel_m).abs() < 1e-9,
            "{v} m/s stops in {d} m"
        );
        assert!(v > 0.3 && v < 0.5, "{v}");
    }

    #[test]
    fn a_refresh_slower_than_half_the_deadline_is_refused() {
        let src = Source::from_text(
            "vehicle.toml".as_ref(),
            "[safety]\ncommand_refresh_ms = 300\n",
        );
        let s = SafetyConfig {
            command_refresh_ms: 300,
            ..Default::default()
        };
        let e = s.validate(&src, 0.6).unwrap_err().to_string();
        assert!(
            e.contains("vehicle.toml:2") && e.contains("safety.command_refresh_ms"),
            "{e}"
        );
    }
}
