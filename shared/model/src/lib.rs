//! The vehicle model: kinematics (1)-(3), rear-wheel dynamics (4)-(7) and the
//! PLC's inner loop (PD per motor at its own rate, zero-order hold between
//! updates). The simulator and the offline tuning simulator both step this, so
//! that v and delta lag their set-points exactly as on the live mesh.
//!
//! Deviation from print: (6) adds the wheel inertias I_f, I_r to a mass, which
//! is dimensionally wrong; we use I_f / r_f^2 and I_r / r_r^2 (as (7) does).

use config::VehicleConfig;
use geometry::{limit, wrap};

#[derive(Debug, Clone)]
pub struct ModelParams {
    pub wheelbase_m: f64,
    pub mass_kg: f64,
    pub inertia_body_kgm2: f64,
    pub inertia_steer_kgm2: f64,
    pub inertia_front_wheel_kgm2: f64,
    pub inertia_rear_wheel_kgm2: f64,
    pub rear_wheel_radius_m: f64,
    pub front_wheel_radius_m: f64,
    pub rolling_friction_n: f64,
    pub steer_friction_nm: f64,
    pub drive_torque_max_nm: f64,
    pub steer_torque_max_nm: f64,
    pub fork_speed_max_mps: f64,
    pub steer_max_rad: f64,
    pub fork_min_m: f64,
    pub fork_max_m: f64,
    pub plc_rate_hz: f64,
    pub drive_kp: f64,
    pub drive_kd: f64,
    pub steer_kp: f64,
    pub steer_kd: f64,
    pub fork_kp: f64,
}

impl ModelParams {
    pub fn from_config(c: &VehicleConfig) -> Self {
        let d = &c.dynamics;
        Self {
            wheelbase_m: c.geometry.wheelbase_m,
            mass_kg: d.mass_kg,
            inertia_body_kgm2: d.inertia_body_kgm2,
            inertia_steer_kgm2: d.inertia_steer_kgm2,
            inertia_front_wheel_kgm2: d.inertia_front_wheel_kgm2,
            inertia_rear_wheel_kgm2: d.inertia_rear_wheel_kgm2,
            rear_wheel_radius_m: d.rear_wheel_radius_m,
            front_wheel_radius_m: d.front_wheel_radius_m,
            rolling_friction_n: d.rolling_friction_n,
            steer_friction_nm: d.steer_friction_nm,
            drive_torque_max_nm: d.drive_torque_max_nm,
            steer_torque_max_nm: d.steer_torque_max_nm,
            fork_speed_max_mps: d.fork_speed_max_mps,
            steer_max_rad: c.limits.steer_max_rad,
            fork_min_m: c.limits.fork_min_m,
            fork_max_m: c.limits.fork_max_m,
            plc_rate_hz: c.plc.rate_hz,
            drive_kp: c.plc.drive_kp,
            drive_kd: c.plc.drive_kd,
            steer_kp: c.plc.steer_kp,
            steer_kd: c.plc.steer_kd,
            fork_kp: c.plc.fork_kp,
        }
    }
}

/// The true physical state.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlantState {
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    /// Rear wheel speed v.
    pub v_mps: f64,
    /// Rear wheel steering angle delta.
    pub steer_rad: f64,
    pub steer_rate_radps: f64,
    pub fork_m: f64,
    /// Distance rolled by the rear wheel (the traction encoder).
    pub odometer_m: f64,
}

/// What the PLC is asked to hold.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Setpoints {
    pub v_mps: f64,
    pub steer_rad: f64,
    pub fork_m: f64,
}

/// Eq. (1)-(3): (x', y', theta').
pub fn kinematics(theta: f64, v: f64, delta: f64, l: f64) -> (f64, f64, f64) {
    (
        v * theta.cos() * delta.cos(),
        v * theta.sin() * delta.cos(),
        -(v / l) * delta.sin(),
    )
}

/// The vehicle with its PLC: call [`Vehicle::step`] with the set-points the PLC
/// holds; the PD outputs are refreshed at `plc_rate_hz` in between.
#[derive(Debug, Clone)]
pub struct Vehicle {
    pub params: ModelParams,
    pub state: PlantState,
    /// Extra mass carried on the fork.
    pub load_kg: f64,
    drive_torque_nm: f64,
    steer_torque_nm: f64,
    fork_speed_mps: f64,
    last_drive_error: f64,
    since_plc_s: f64,
    /// When false the PLC outputs zero torque (motors off) and brakes the drive.
    pub motors_enabled: bool,
}

impl Vehicle {
    pub fn new(params: ModelParams, state: PlantState) -> Self {
        Self {
            params,
            state,
            load_kg: 0.0,
            drive_torque_nm: 0.0,
            steer_torque_nm: 0.0,
            fork_speed_mps: 0.0,
            last_drive_error: 0.0,
            since_plc_s: f64::INFINITY,
            motors_enabled: true,
        }
    }

    /// Advance by `dt_s` (use 1 ms or less) holding `sp`.
    pub fn step(&mut self, sp: Setpoints, dt_s: f64) {
        let p = &self.params;
        let plc_period = 1.0 / p.plc_rate_hz;
        self.since_plc_s += dt_s;
        if self.since_plc_s >= plc_period {
            let period = self.since_plc_s.min(plc_period * 2.0);
            self.since_plc_s = 0.0;
            self.plc_update(sp, period);
        }
        self.integrate(dt_s);
    }

    /// The inner loop: PD on drive speed, PD on steering angle, P on fork height.
    fn plc_update(&mut self, sp: Setpoints, period_s: f64) {
        let p = &self.params;
        let s = &self.state;
        if !self.motors_enabled {
            self.drive_torque_nm = 0.0;
            self.steer_torque_nm = 0.0;
            self.fork_speed_mps = 0.0;
            self.last_drive_error = 0.0;
            return;
        }
        let e = sp.v_mps - s.v_mps;
        let de = (e - self.last_drive_error) / period_s;
        self.last_drive_error = e;
        self.drive_torque_nm = limit(
            p.drive_kp * e + p.drive_kd * de,
            -p.drive_torque_max_nm,
            p.drive_torque_max_nm,
        );
        let steer_target = limit(sp.steer_rad, -p.steer_max_rad, p.steer_max_rad);
        self.steer_torque_nm = limit(
            p.steer_kp * (steer_target - s.steer_rad) - p.steer_kd * s.steer_rate_radps,
            -p.steer_torque_max_nm,
            p.steer_torque_max_nm,
        );
        let fork_target = limit(sp.fork_m, p.fork_min_m, p.fork_max_m);
        self.fork_speed_mps = limit(
            p.fork_kp * (fork_target - s.fork_m),
            -p.fork_speed_max_mps,
            p.fork_speed_max_mps,
        );
    }

    fn integrate(&mut self, dt: f64) {
        let p = &self.params;
        let s = &mut self.state;
        let m = p.mass_kg + self.load_kg;
        let rr = p.rear_wheel_radius_m;
        let l2 = p.wheelbase_m * p.wheelbase_m;
        let (sd, cd) = s.steer_rad.sin_cos();
        let i_f = p.inertia_front_wheel_kgm2 / (p.front_wheel_radius_m * p.front_wheel_radius_m);
        let i_r = p.inertia_rear_wheel_kgm2 / (rr * rr);
        // Eq. (6), (7).
        let m1 = rr * ((m + i_f) * cd * cd + (p.inertia_body_kgm2 / l2) * sd * sd + i_r);
        let c1 = rr * ((p.inertia_body_kgm2 / l2) - i_f - m) * cd * sd * s.steer_rate_radps;
        // Eq. (4) with Coulomb rolling friction; a motor that is off brakes.
        let friction = rr * p.rolling_friction_n * if self.motors_enabled { 1.0 } else { 20.0 };
        s.v_mps = coulomb_step(
            s.v_mps,
            (self.drive_torque_nm - c1 * s.v_mps) / m1,
            friction / m1,
            dt,
        );
        // Eq. (5).
        s.steer_rate_radps = coulomb_step(
            s.steer_rate_radps,
            self.steer_torque_nm / p.inertia_steer_kgm2,
            p.steer_friction_nm / p.inertia_steer_kgm2,
            dt,
        );
        s.steer_rad += s.steer_rate_radps * dt;
        if s.steer_rad.abs() > p.steer_max_rad {
            s.steer_rad = limit(s.steer_rad, -p.steer_max_rad, p.steer_max_rad);
            s.steer_rate_radps = 0.0;
        }
        // Eq. (1)-(3), midpoint in theta.
        let (_, _, w) = kinematics(s.theta_rad, s.v_mps, s.steer_rad, p.wheelbase_m);
        let mid = s.theta_rad + 0.5 * w * dt;
        let (dx, dy, _) = kinematics(mid, s.v_mps, s.steer_rad, p.wheelbase_m);
        s.x_m += dx * dt;
        s.y_m += dy * dt;
        s.theta_rad = wrap(s.theta_rad + w * dt);
        s.odometer_m += s.v_mps * dt;
        s.fork_m = limit(
            s.fork_m + self.fork_speed_mps * dt,
            p.fork_min_m,
            p.fork_max_m,
        );
    }

    /// Stop at once (a collision in the simulator: the bumper hit something).
    pub fn halt(&mut self) {
        self.state.v_mps = 0.0;
        self.drive_torque_nm = 0.0;
    }
}

/// One explicit step of `x' = a - f sign(x)` that does not chatter through zero:
/// friction stops a motion and holds it while the drive is weaker than it.
fn coulomb_step(x: f64, a: f64, f: f64, dt: f64) -> f64 {
    if x == 0.0 {
        if a.abs() <= f {
            return 0.0;
        }
        return (a - f * a.signum()) * dt;
    }
    let next = x + (a - f * x.signum()) * dt;
    if next.signum() != x.signum() && a.abs() <= f {
        0.0
    } else {
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn params() -> ModelParams {
        ModelParams {
            wheelbase_m: 1.2,
            mass_kg: 1500.0,
            inertia_body_kgm2: 900.0,
            inertia_steer_kgm2: 2.0,
            inertia_front_wheel_kgm2: 0.3,
            inertia_rear_wheel_kgm2: 0.6,
            rear_wheel_radius_m: 0.15,
            front_wheel_radius_m: 0.1,
            rolling_friction_n: 220.0,
            steer_friction_nm: 4.0,
            drive_torque_max_nm: 300.0,
            steer_torque_max_nm: 150.0,
            fork_speed_max_mps: 0.15,
            steer_max_rad: 1.4,
            fork_min_m: 0.0,
            fork_max_m: 1.5,
            plc_rate_hz: 100.0,
            drive_kp: 2000.0,
            drive_kd: 0.0,
            steer_kp: 800.0,
            steer_kd: 60.0,
            fork_kp: 2.0,
        }
    }

    fn run(v: &mut Vehicle, sp: Setpoints, secs: f64) {
        for _ in 0..(secs * 1000.0) as usize {
            v.step(sp, 0.001);
        }
    }

    #[test]
    fn speed_and_steer_track_with_small_bounded_error() {
        let mut v = Vehicle::new(params(), PlantState::default());
        let sp = Setpoints {
            v_mps: 0.8,
            steer_rad: 0.3,
            fork_m: 0.5,
        };
        run(&mut v, sp, 6.0);
        assert!((v.state.v_mps - 0.8).abs() < 0.03, "v = {}", v.state.v_mps);
        assert!(
            (v.state.steer_rad - 0.3).abs() < 0.01,
            "delta = {}",
            v.state.steer_rad
        );
        assert!(
            (v.state.fork_m - 0.5).abs() < 0.01,
            "fork = {}",
            v.state.fork_m
        );
    }

    #[test]
    fn speed_lags_its_setpoint() {
        let mut v = Vehicle::new(params(), PlantState::default());
        run(
            &mut v,
            Setpoints {
                v_mps: 0.8,
                ..Default::default()
            },
            0.05,
        );
        assert!(
            v.state.v_mps > 0.0 && v.state.v_mps < 0.5,
            "v = {}",
            v.state.v_mps
        );
    }

    #[test]
    fn a_heavier_load_converges_slower() {
        let sp = Setpoints {
            v_mps: 0.8,
            ..Default::default()
        };
        let mut light = Vehicle::new(params(), PlantState::default());
        let mut heavy = Vehicle::new(params(), PlantState::default());
        heavy.load_kg = 1000.0;
        run(&mut light, sp, 0.3);
        run(&mut heavy, sp, 0.3);
        assert!(heavy.state.v_mps < light.state.v_mps);
    }

    #[test]
    fn constant_inputs_follow_the_circle_of_the_kinematics() {
        let mut v = Vehicle::new(params(), PlantState::default());
        // Steer first, then drive, so the whole run is at constant delta.
        run(
            &mut v,
            Setpoints {
                v_mps: 0.0,
                steer_rad: 0.25,
                fork_m: 0.0,
            },
            1.0,
        );
        v.state.x_m = 0.0;
        v.state.y_m = 0.0;
        run(
            &mut v,
            Setpoints {
                v_mps: 0.5,
                steer_rad: 0.25,
                fork_m: 0.0,
            },
            8.0,
        );
        let delta = v.state.steer_rad;
        let r = 1.2 / delta.tan();
        // delta > 0 turns clockwise: centre at (0, -r) from a pose at the origin facing +x.
        let d = v.state.x_m.hypot(v.state.y_m + r);
        assert!((d - r).abs() < 0.01, "distance to centre {d} vs radius {r}");
    }

    #[test]
    fn motors_off_brakes_to_zero() {
        let mut v = Vehicle::new(
            params(),
            PlantState {
                v_mps: 0.8,
                ..Default::default()
            },
        );
        v.motors_enabled = false;
        run(
            &mut v,
            Setpoints {
                v_mps: 0.8,
                ..Default::default()
            },
            1.0,
        );
        assert_eq!(v.state.v_mps, 0.0);
    }

    #[test]
    fn coulomb_holds_at_rest() {
        assert_eq!(coulomb_step(0.0, 0.5, 1.0, 0.01), 0.0);
        assert_eq!(coulomb_step(0.001, -0.5, 1.0, 0.01), 0.0);
        assert!(coulomb_step(0.0, 2.0, 1.0, 0.01) > 0.0);
    }
}
