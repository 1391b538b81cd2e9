//! The `[control]` table of vehicle.toml: the action modules' rate, gains,
//! tolerances, collision-avoidance tuning and staleness deadlines.
//!
//! The keys added after the first release have serde defaults, so that a
//! vehicle.toml written before them still loads; the defaults are the values
//! the closed-loop tests in processes/reflexive/action were run with.

use super::{Bounds, ConfigError, MAX_MS, Source};
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    /// Outer-loop rate of the action process.
    pub rate_hz: f64,
    /// Eq. (11)-(14) gains: k_v2 > 2 k_v1 > 0.
    pub k_v1: f64,
    pub k_v2: f64,
    /// Eq. (15): path tracking slows down by the tracking error over k_q.
    pub k_q: f64,
    /// Specified goal tolerance (position, heading) of configuration control.
    pub goal_tolerance_m: f64,
    pub goal_tolerance_rad: f64,
    /// A pose older than this stops the vehicle.
    pub pose_deadline_ms: u64,
    /// A scan older than this stops the vehicle while avoiding obstacles.
    pub scan_deadline_ms: u64,
    /// The law stops when the *estimated* error is below this fraction of the
    /// goal tolerance, so that pose noise leaves the true error inside it.
    #[serde(default = "d::stop_fraction")]
    pub stop_fraction: f64,
    /// Smallest speed command while a goal is not reached: below about 17 mm/s
    /// the PLC's P-only drive loop cannot overcome rolling friction, and a
    /// law whose speed decays with the error would stall short of the goal.
    #[serde(default = "d::v_min_mps")]
    pub v_min_mps: f64,
    /// Path tracking / collision avoidance: a via point is reached within this.
    #[serde(default = "d::via_tolerance_m")]
    pub via_tolerance_m: f64,
    /// Weight of a NAV200 fix against the odometry prediction (1 = take the fix).
    #[serde(default = "d::fix_gain")]
    pub fix_gain: f64,
    /// Eq. (16): the navigation function's exponent kappa.
    #[serde(default = "d::kappa")]
    pub kappa: f64,
    /// Collision avoidance barrier rate lambda: d(gamma_i)/dt >= -lambda gamma_i.
    /// At most accel_max / v_max, so the speed cap it implies can be followed.
    #[serde(default = "d::avoid_lambda_per_s")]
    pub avoid_lambda_per_s: f64,
    /// Extra clearance the barrier keeps beyond r + r_i (lag, noise).
    #[serde(default = "d::avoid_margin_m")]
    pub avoid_margin_m: f64,
    /// Scan clustering: consecutive points farther apart start a new cluster.
    #[serde(default = "d::cluster_gap_m")]
    pub cluster_gap_m: f64,
    /// Longer clusters (walls) are split into pieces at most this long.
    #[serde(default = "d::cluster_max_diameter_m")]
    pub cluster_max_diameter_m: f64,
    /// Added to each cluster's enclosing radius (range noise, unseen back side).
    #[serde(default = "d::obstacle_margin_m")]
    pub obstacle_margin_m: f64,
    /// The nearest obstacles kept for eq. (16).
    #[serde(default = "d::max_obstacles")]
    pub max_obstacles: usize,
    /// OB test corridor: vehicle width plus this margin on each side.
    #[serde(default = "d::ob_margin_m")]
    pub ob_margin_m: f64,
    /// Path tracking rounds the via points' corners with arcs that leave
    /// the polyline by at most this (0: no rounding, the corners stay sharp).
    #[serde(default = "d::corner_cut_m")]
    pub corner_cut_m: f64,
    /// The braking the speed profiles plan with (path tracking's end and
    /// corners, the docking approach, the end of a turn); at most
    /// limits.accel_max_mps2.
    #[serde(default = "d::profile_decel_mps2")]
    pub profile_decel_mps2: f64,
}

mod d {
    pub fn stop_fraction() -> f64 {
        0.5
    }
    pub fn v_min_mps() -> f64 {
        0.05
    }
    pub fn via_tolerance_m() -> f64 {
        0.15
    }
    pub fn fix_gain() -> f64 {
        0.3
    }
    pub fn kappa() -> f64 {
        12.0
    }
    pub fn avoid_lambda_per_s() -> f64 {
        0.5
    }
    pub fn avoid_margin_m() -> f64 {
        0.1
    }
    pub fn cluster_gap_m() -> f64 {
        0.25
    }
    pub fn cluster_max_diameter_m() -> f64 {
        0.8
    }
    pub fn obstacle_margin_m() -> f64 {
        0.05
    }
    pub fn max_obstacles() -> usize {
        12
    }
    pub fn ob_margin_m() -> f64 {
        0.2
    }
    pub fn corner_cut_m() -> f64 {
        0.13
    }
    pub fn profile_decel_mps2() -> f64 {
        0.3
    }
}

impl ControlConfig {
    pub fn validate(&self, src: &Source) -> Result<(), ConfigError> {
        use Bounds::*;
        if !(self.k_v1 > 0.0 && self.k_v1 <= 100.0) {
            return Err(src.invalid(
                "control.k_v1",
                format!("must be a number in (0, 100], is {}", self.k_v1),
            ));
        }
        if !(self.k_v2 > 2.0 * self.k_v1 && self.k_v2 <= 1000.0) {
            return Err(src.invalid(
                "control.k_v2",
                format!("must exceed 2 k_v1 = {} (eq. 11-12)", 2.0 * self.k_v1),
            ));
        }
        src.check_bounds(&[
            // The step's dt is clamped to [0.1 ms, 2 periods]: a period under
            // 50 us (20 kHz) crossed that clamp's bounds and panicked.
            ("control.rate_hz", self.rate_hz, Within(1.0, 1000.0)),
            ("control.k_q", self.k_q, Positive(1000.0)),
            (
                "control.goal_tolerance_m",
                self.goal_tolerance_m,
                Positive(10.0),
            ),
            (
                "control.goal_tolerance_rad",
                self.goal_tolerance_rad,
                Positive(std::f64::consts::PI),
            ),
            // In nanoseconds these must fit a u64 (they did not from 1.8e13 ms).
            (
                "control.pose_deadline_ms",
                self.pose_deadline_ms as f64,
                Positive(MAX_MS),
            ),
            (
                "control.scan_deadline_ms",
                self.scan_deadline_ms as f64,
                Positive(MAX_MS),
            ),
            ("control.stop_fraction", self.stop_fraction, Positive(1.0)),
            ("control.v_min_mps", self.v_min_mps, Positive(10.0)),
            (
                "control.via_tolerance_m",
                self.via_tolerance_m,
                Positive(10.0),
            ),
            ("control.fix_gain", self.fix_gain, Positive(1.0)),
            ("control.kappa", self.kappa, Positive(1000.0)),
            (
                "control.avoid_lambda_per_s",
                self.avoid_lambda_per_s,
                Positive(100.0),
            ),
            (
                "control.avoid_margin_m",
                self.avoid_margin_m,
                NonNegative(10.0),
            ),
            ("control.cluster_gap_m", self.cluster_gap_m, Positive(10.0)),
            (
                "control.cluster_max_diameter_m",
                self.cluster_max_diameter_m,
                Positive(10.0),
            ),
            (
                "control.obstacle_margin_m",
                self.obstacle_margin_m,
                NonNegative(10.0),
            ),
            (
                "control.max_obstacles",
                self.max_obstacles as f64,
                Within(1.0, 64.0),
            ),
            ("control.ob_margin_m", self.ob_margin_m, NonNegative(10.0)),
            ("control.corner_cut_m", self.corner_cut_m, NonNegative(2.0)),
            (
                "control.profile_decel_mps2",
                self.profile_decel_mps2,
                Positive(10.0),
            ),
        ])
    }
}
