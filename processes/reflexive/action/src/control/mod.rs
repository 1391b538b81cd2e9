//! The action modules of the reflexive layer (paper section 4.4-4.6) as pure
//! functions of plain values: no I/O, no iceoryx2, no clock. Every law takes a
//! pose estimate and the control period and returns PLC set-points that are
//! inside the vehicle's limits and never NaN.
//!
//! Model (1)-(3): x' = v cos(theta) cos(delta), y' = v sin(theta) cos(delta),
//! theta' = -(v / l) sin(delta). Writing u = v cos(delta) (speed of O_b along
//! the heading) and w = theta' = -(v / l) sin(delta), every law is first
//! designed in (u, w) and then converted with v = +-sqrt(u^2 + l^2 w^2),
//! delta = atan(-l w / u) (see [`configuration`]).
//!
//! # Backward configuration control: the sign of (14)
//!
//! Reverse the vehicle: theta_r = theta + pi, v_r = -v, delta_r = -delta. Then
//! x' = v_r cos(theta_r) cos(delta_r) and theta_r' = -(v_r / l) sin(delta_r):
//! the reversed vehicle obeys (1)-(3) unchanged. Its navigation variables to the
//! goal (x_g, y_g, theta_g + pi) are rho_r = rho, alpha_r = alpha - pi,
//! phi_r = phi + pi (both wrapped). Applying the forward law (11)-(12) to them
//! and mapping back (v = -v_r, delta = -delta_r) gives (13) as printed and
//! delta = +atan(l (k2 sin(alpha) + (k2 + k1 cos(alpha)) (phi - pi)) / (k1 rho cos(alpha))):
//! the printed (14) has the opposite sign and drives the vehicle away (a test
//! runs both). The implementation computes the backward law exactly this way,
//! so it inherits the forward law's proof; `phi - pi` is wrapped, which the
//! printed formula leaves implicit but needs (phi near -pi would give -2 pi).
//!
//! # Speed: profiles as time scalings
//!
//! The laws are designed on the kinematic model, where a positive scaling
//! of the speed (v, w) -> lambda (v, w) leaves the path in the plane and
//! every equilibrium unchanged. Path tracking, docking and the turn use
//! that to drive at the truck's speed ([`profile`]): path tracking at a
//! profile along a route with rounded corners (v_max where straight,
//! slower on arcs, braking for the end), configuration control at the
//! trapezoid's tail on the distance left instead of k1 rho's decay, the
//! turn at the speed its sweep allows. Each module's docs say what it
//! changes and why the paper's stability argument still holds.
//!
//! # Collision avoidance: tracking the free-space descent direction
//!
//! See [`avoidance`]: a strict descent of (16) stalls in front of an
//! obstacle on the way (the truck moves along its heading only). The law
//! keeps (16)'s attractive term but measures it in free space: D, the length
//! of the shortest way to the via point for the vehicle's disk, computed on a
//! grid by fast marching ([`geodesic`]), has no minimum but the via point.
//! The truck steers along D's descent direction as a reference heading,
//! reverses when that lies behind it, is capped by a barrier on gamma_i that
//! keeps its disk out of every obstacle, and reports blocked when no way is
//! known or it has made no progress for 2 s.

pub mod avoidance;
pub mod configuration;
pub mod estimator;
pub mod geodesic;
pub mod nav;
pub mod obstacles;
pub mod path;
pub mod profile;
pub mod turn;

pub use avoidance::{AvoidOutput, CollisionAvoidance, NavigationFunction, Obstacle};
pub use configuration::{ConfigOutput, ConfigurationControl, choose_direction};
pub use estimator::PoseEstimator;
pub use nav::NavVars;
pub use obstacles::{
    ObstacleMemory, ObstacleParams, obstacle_on_the_way, obstacles_from_points, scan_to_points,
};
pub use path::{Path, PathOutput, PathTracker};
pub use shared::geometry::Pose2;

use serde::Serialize;
use shared::config::VehicleConfig;

/// Which way the vehicle drives to its goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    Forward,
    Backward,
}

impl Direction {
    pub fn sign(self) -> f64 {
        match self {
            Direction::Forward => 1.0,
            Direction::Backward => -1.0,
        }
    }
}

/// Set-points for the PLC: rear wheel speed and steering angle.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Command {
    pub v_mps: f64,
    pub steer_rad: f64,
}

impl Command {
    pub const ZERO: Command = Command {
        v_mps: 0.0,
        steer_rad: 0.0,
    };

    pub fn is_finite(&self) -> bool {
        self.v_mps.is_finite() && self.steer_rad.is_finite()
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    #[error("gain `{key}`: {reason}")]
    Gain { key: &'static str, reason: String },
    #[error("parameter `{key}`: {reason}")]
    Param { key: &'static str, reason: String },
    #[error("path: {0}")]
    Path(String),
}

/// Eq. (11)-(15) gains. Construct with [`Gains::new`], which enforces
/// k_v2 > 2 k_v1 > 0 (the condition of the paper's stability proof).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Gains {
    k_v1: f64,
    k_v2: f64,
    k_q: f64,
}

impl Gains {
    pub fn new(k_v1: f64, k_v2: f64, k_q: f64) -> Result<Self, ControlError> {
        if !(k_v1.is_finite() && k_v1 > 0.0) {
            return Err(ControlError::Gain {
                key: "k_v1",
                reason: format!("must be positive, is {k_v1}"),
            });
        }
        if !(k_v2.is_finite() && k_v2 > 2.0 * k_v1) {
            return Err(ControlError::Gain {
                key: "k_v2",
                reason: format!("must exceed 2 k_v1 = {} (eq. 11-12), is {k_v2}", 2.0 * k_v1),
            });
        }
        if !(k_q.is_finite() && k_q > 0.0) {
            return Err(ControlError::Gain {
                key: "k_q",
                reason: format!("must be positive, is {k_q}"),
            });
        }
        Ok(Self { k_v1, k_v2, k_q })
    }

    pub fn k_v1(&self) -> f64 {
        self.k_v1
    }
    pub fn k_v2(&self) -> f64 {
        self.k_v2
    }
    pub fn k_q(&self) -> f64 {
        self.k_q
    }
}

/// Everything the laws need, from vehicle.toml (geometry, limits, `[control]`).
#[derive(Debug, Clone, PartialEq)]
pub struct ControlParams {
    pub gains: Gains,
    /// Eq. (16) exponent.
    pub kappa: f64,
    /// l.
    pub wheelbase_m: f64,
    /// r: the vehicle's disk about O_b in (16).
    pub radius_m: f64,
    pub width_m: f64,
    pub v_max_mps: f64,
    pub steer_max_rad: f64,
    pub accel_max_mps2: f64,
    pub steer_rate_max_radps: f64,
    pub v_min_mps: f64,
    pub goal_tolerance_m: f64,
    pub goal_tolerance_rad: f64,
    pub stop_fraction: f64,
    pub via_tolerance_m: f64,
    pub avoid_lambda_per_s: f64,
    pub avoid_margin_m: f64,
    pub ob_margin_m: f64,
    pub fix_gain: f64,
    /// The rounded route leaves the via points' polyline by at most this.
    pub corner_cut_m: f64,
    /// The braking the speed profiles plan with (path, docking, turn).
    pub profile_decel_mps2: f64,
    pub obstacles: ObstacleParams,
    /// Control period 1 / rate_hz.
    pub period_s: f64,
}

impl ControlParams {
    pub fn from_config(cfg: &VehicleConfig) -> Result<Self, ControlError> {
        let c = &cfg.control;
        let m = cfg.geometry.lrf_mount;
        let p = Self {
            gains: Gains::new(c.k_v1, c.k_v2, c.k_q)?,
            kappa: c.kappa,
            wheelbase_m: cfg.geometry.wheelbase_m,
            radius_m: cfg.geometry.radius_m,
            width_m: cfg.geometry.width_m,
            v_max_mps: cfg.limits.v_max_mps,
            steer_max_rad: cfg.limits.steer_max_rad,
            accel_max_mps2: cfg.limits.accel_max_mps2,
            steer_rate_max_radps: cfg.limits.steer_rate_max_radps,
            v_min_mps: c.v_min_mps,
            goal_tolerance_m: c.goal_tolerance_m,
            goal_tolerance_rad: c.goal_tolerance_rad,
            stop_fraction: c.stop_fraction,
            via_tolerance_m: c.via_tolerance_m,
            avoid_lambda_per_s: c.avoid_lambda_per_s,
            avoid_margin_m: c.avoid_margin_m,
            ob_margin_m: c.ob_margin_m,
            fix_gain: c.fix_gain,
            corner_cut_m: c.corner_cut_m,
            profile_decel_mps2: c.profile_decel_mps2,
            obstacles: ObstacleParams {
                lrf_mount: Pose2::new(m.x_m, m.y_m, m.theta_rad),
                max_range_m: obstacles::LRF_MAX_RANGE_M,
                gap_m: c.cluster_gap_m,
                max_diameter_m: c.cluster_max_diameter_m,
                margin_m: c.obstacle_margin_m,
                max_count: c.max_obstacles,
            },
            period_s: 1.0 / c.rate_hz,
        };
        p.validate()?;
        Ok(p)
    }

    /// Cross-table conditions vehicle.toml's own validation cannot see.
    pub fn validate(&self) -> Result<(), ControlError> {
        let bad = |key, reason: String| Err(ControlError::Param { key, reason });
        if self.v_min_mps.is_nan() || self.v_min_mps >= self.v_max_mps {
            return bad(
                "control.v_min_mps",
                format!("must be below limits.v_max_mps = {}", self.v_max_mps),
            );
        }
        let lam_max = self.accel_max_mps2 / self.v_max_mps;
        if self.avoid_lambda_per_s > lam_max + 1e-12 {
            return bad(
                "control.avoid_lambda_per_s",
                format!(
                    "must not exceed accel_max / v_max = {lam_max:.3} (the barrier's speed cap must be followable)"
                ),
            );
        }
        if !(self.profile_decel_mps2 > 0.0 && self.profile_decel_mps2 <= self.accel_max_mps2) {
            return bad(
                "control.profile_decel_mps2",
                format!(
                    "must be positive and at most limits.accel_max_mps2 = {} (the limiter must follow the profile)",
                    self.accel_max_mps2
                ),
            );
        }
        if !(self.kappa.is_finite() && self.kappa > 0.0) {
            return bad(
                "control.kappa",
                format!("must be positive, is {}", self.kappa),
            );
        }
        if !(self.period_s.is_finite() && self.period_s > 0.0) {
            return bad("control.rate_hz", "must be positive".into());
        }
        Ok(())
    }

    /// The estimated error inside which configuration control stops.
    pub fn stop_tolerance(&self) -> (f64, f64) {
        (
            self.goal_tolerance_m * self.stop_fraction,
            self.goal_tolerance_rad * self.stop_fraction,
        )
    }
}

/// Clamps, rate limits and the NaN guard applied to every law's output.
///
/// The speed and steering set-points move by at most accel_max * dt and
/// steer_rate_max * dt per step from the previous command; a non-finite wish
/// gives a stop (speed 0 at once: a stop is never rate-limited, the PLC's
/// torque limit shapes the deceleration) with the steering eased toward 0.
#[derive(Debug, Clone, Default)]
pub struct Limiter {
    prev: Command,
}

impl Limiter {
    pub fn new() -> Self {
        Self::default()
    }

    /// The last command this limiter let through.
    pub fn previous(&self) -> Command {
        self.prev
    }

    /// Start from a known command (e.g. the vehicle's measured state).
    pub fn reset(&mut self, c: Command) {
        self.prev = if c.is_finite() { c } else { Command::ZERO };
    }

    /// The steering range reachable in one step, clamped to the limits.
    pub fn steer_window(&self, p: &ControlParams, dt: f64) -> (f64, f64) {
        let d = p.steer_rate_max_radps * dt;
        (
            (self.prev.steer_rad - d).max(-p.steer_max_rad),
            (self.prev.steer_rad + d).min(p.steer_max_rad),
        )
    }

    /// A law's command, steering first (see [`configuration::steer_first`])
    /// against the wheel's measured angle, else the previous set-point, then
    /// limited.
    pub fn apply_steer_first(
        &mut self,
        raw: Command,
        measured_steer: Option<f64>,
        p: &ControlParams,
        dt: f64,
    ) -> Command {
        let wheel = measured_steer
            .filter(|s| s.is_finite())
            .unwrap_or(self.previous().steer_rad);
        self.apply(configuration::steer_first(raw, wheel, p.v_min_mps), p, dt)
    }

    pub fn apply(&mut self, want: Command, p: &ControlParams, dt: f64) -> Command {
        let dt = if dt.is_finite() && dt > 0.0 {
            dt
        } else {
            p.period_s
        };
        if !want.is_finite() {
            return self.stop(p, dt);
        }
        let dv = p.accel_max_mps2 * dt;
        let ds = p.steer_rate_max_radps * dt;
        let v = want.v_mps.clamp(-p.v_max_mps, p.v_max_mps);
        let s = want.steer_rad.clamp(-p.steer_max_rad, p.steer_max_rad);
        let out = Command {
            v_mps: (self.prev.v_mps + (v - self.prev.v_mps).clamp(-dv, dv))
                .clamp(-p.v_max_mps, p.v_max_mps),
            steer_rad: (self.prev.steer_rad + (s - self.prev.steer_rad).clamp(-ds, ds))
                .clamp(-p.steer_max_rad, p.steer_max_rad),
        };
        self.prev = out;
        out
    }

    /// Zero speed now; steering eased toward straight.
    pub fn stop(&mut self, p: &ControlParams, dt: f64) -> Command {
        let dt = if dt.is_finite() && dt > 0.0 {
            dt
        } else {
            p.period_s
        };
        let ds = p.steer_rate_max_radps * dt;
        let s = if self.prev.steer_rad.is_finite() {
            self.prev.steer_rad - self.prev.steer_rad.clamp(-ds, ds)
        } else {
            0.0
        };
        self.prev = Command {
            v_mps: 0.0,
            steer_rad: s.clamp(-p.steer_max_rad, p.steer_max_rad),
        };
        self.prev
    }
}

/// True when every value is finite.
pub(crate) fn finite(vals: &[f64]) -> bool {
    vals.iter().all(|v| v.is_finite())
}

pub(crate) fn pose_finite(p: &Pose2) -> bool {
    finite(&[p.x, p.y, p.theta])
}

#[cfg(test)]
pub(crate) mod testutil {
    use super::*;

    /// Parameters from the repository's config/vehicle.toml.
    pub fn params() -> ControlParams {
        ControlParams::from_config(&vehicle_config()).expect("control params")
    }

    /// The kinematic model (1)-(3) stepped by Euler in 1 ms steps for
    /// `ms` milliseconds (the laws' closed-loop tests).
    pub fn drive_model(
        pose: Pose2,
        v_mps: f64,
        steer_rad: f64,
        wheelbase_m: f64,
        ms: u32,
    ) -> Pose2 {
        let mut pose = pose;
        for _ in 0..ms {
            let (dx, dy, dth) = model::kinematics(pose.theta, v_mps, steer_rad, wheelbase_m);
            pose = Pose2::new(
                pose.x + dx * 1e-3,
                pose.y + dy * 1e-3,
                pose.theta + dth * 1e-3,
            );
        }
        pose
    }

    pub fn vehicle_config() -> VehicleConfig {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config/vehicle.toml");
        VehicleConfig::load(&path).expect("config/vehicle.toml")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gains_validate_the_stability_condition() {
        assert!(Gains::new(0.4, 1.2, 2.0).is_ok());
        assert!(
            Gains::new(0.4, 0.8, 2.0).is_err(),
            "k_v2 = 2 k_v1 is not enough"
        );
        assert!(Gains::new(0.0, 1.0, 2.0).is_err());
        assert!(Gains::new(-0.1, 1.0, 2.0).is_err());
        assert!(Gains::new(f64::NAN, 1.0, 2.0).is_err());
        assert!(Gains::new(0.4, f64::INFINITY, 2.0).is_err());
        assert!(Gains::new(0.4, 1.2, 0.0).is_err());
        let e = Gains::new(0.4, 0.5, 2.0).unwrap_err().to_string();
        assert!(e.contains("k_v2"), "{e}");
    }

    #[test]
    fn config_file_loads_and_rejects_a_bad_gain_by_key() {
        let p = testutil::params();
        assert!(p.gains.k_v2() > 2.0 * p.gains.k_v1());
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config/vehicle.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let src = shared::config::Source::from_text(&path, &text);
        let mut cfg: VehicleConfig = src.parse(&[("control.k_v2".into(), "0.7".into())]).unwrap();
        let e = cfg.validate(&src).unwrap_err().to_string();
        assert!(e.contains("control.k_v2"), "{e}");
        cfg.control.k_v2 = 1.2;
        cfg.control.fix_gain = 1.5;
        let e = cfg.validate(&src).unwrap_err().to_string();
        assert!(e.contains("control.fix_gain"), "{e}");
    }

    #[test]
    fn limiter_clamps_rate_limits_and_refuses_nan() {
        let p = testutil::params();
        let dt = p.period_s;
        let mut l = Limiter::new();
        let c = l.apply(
            Command {
                v_mps: 5.0,
                steer_rad: 3.0,
            },
            &p,
            dt,
        );
        assert!((c.v_mps - p.accel_max_mps2 * dt).abs() < 1e-12);
        assert!((c.steer_rad - p.steer_rate_max_radps * dt).abs() < 1e-12);
        for _ in 0..1000 {
            l.apply(
                Command {
                    v_mps: 5.0,
                    steer_rad: 3.0,
                },
                &p,
                dt,
            );
        }
        assert_eq!(l.previous().v_mps, p.v_max_mps);
        assert_eq!(l.previous().steer_rad, p.steer_max_rad);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let c = l.apply(
                Command {
                    v_mps: bad,
                    steer_rad: 0.1,
                },
                &p,
                dt,
            );
            assert_eq!(c.v_mps, 0.0);
            assert!(c.steer_rad.is_finite());
            let c = l.apply(
                Command {
                    v_mps: 0.1,
                    steer_rad: bad,
                },
                &p,
                f64::NAN,
            );
            assert!(c.is_finite());
        }
    }
}
