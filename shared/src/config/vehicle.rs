//! config/vehicle.toml: geometry, limits, dynamics, the PLC inner loop, serial
//! ports and sensor rates of one vehicle.

use super::{ConfigError, ControlConfig, Source, config_dir, overrides_for};
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// Vehicle id; part of the iceoryx2 domain so vehicles on one host never meet.
    pub id: String,
    pub geometry: Geometry,
    pub limits: Limits,
    pub dynamics: Dynamics,
    pub plc: PlcConfig,
    pub bridge: BridgeConfig,
    pub control: ControlConfig,
    /// The protective stop: deadlines, the laser field, the rear protection.
    #[serde(default)]
    pub safety: super::SafetyConfig,
    pub serial: SerialPorts,
    pub sensors: Sensors,
    pub sim: SimConfig,
    /// How this vehicle picks and places; the sequencer's timeouts.
    #[serde(default)]
    pub mission: super::MissionParams,
    /// The `[camera]` table: read and validated by the camera crate
    /// (`camera::CameraConfig`), which both the camera process and the
    /// simulator's renderer use.
    #[serde(default)]
    pub camera: toml::Table,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// l: rear wheel to the reference point O_b (mid-point of the front wheels).
    pub wheelbase_m: f64,
    /// r: radius of the disk that covers the vehicle (collision avoidance).
    pub radius_m: f64,
    /// Body outline, measured from O_b: forward to the rear bumper is negative.
    pub front_m: f64,
    pub rear_m: f64,
    pub width_m: f64,
    /// Fork tines ahead of O_b.
    pub fork_length_m: f64,
    pub lrf_mount: Mount,
    pub nav200_mount: Mount,
}

/// A sensor's pose in the body frame.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mount {
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    pub v_max_mps: f64,
    pub steer_max_rad: f64,
    pub accel_max_mps2: f64,
    pub steer_rate_max_radps: f64,
    pub fork_min_m: f64,
    pub fork_max_m: f64,
}

/// Eq. (4)-(7): rear-wheel dynamics.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dynamics {
    /// m, without load.
    pub mass_kg: f64,
    /// I_b about O_b.
    pub inertia_body_kgm2: f64,
    /// I_delta of the rear wheel about the vertical axis.
    pub inertia_steer_kgm2: f64,
    /// I_f, I_r about the wheels' rolling axes.
    pub inertia_front_wheel_kgm2: f64,
    pub inertia_rear_wheel_kgm2: f64,
    /// r_r, r_f.
    pub rear_wheel_radius_m: f64,
    pub front_wheel_radius_m: f64,
    /// f_v: rolling friction force at the rear wheel.
    pub rolling_friction_n: f64,
    /// f_delta: steering friction torque (Coulomb).
    pub steer_friction_nm: f64,
    pub drive_torque_max_nm: f64,
    pub steer_torque_max_nm: f64,
    pub fork_speed_max_mps: f64,
}

/// The PLC's inner loop (100 Hz PD per motor) and its encoder scaling.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlcConfig {
    pub rate_hz: f64,
    pub drive_kp: f64,
    pub drive_kd: f64,
    pub steer_kp: f64,
    pub steer_kd: f64,
    pub fork_kp: f64,
    /// Heartbeat register must change within this, or the PLC trips.
    pub watchdog_ms: u64,
    pub ticks_per_m: f64,
    pub unit_id: u8,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    pub rate_hz: f64,
    /// A motor command older than this gives zero set-points.
    pub command_deadline_ms: u64,
    /// Answer timeout for one Modbus transaction.
    pub response_timeout_ms: u64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SerialPorts {
    pub nav200: SerialPort,
    pub lrf: SerialPort,
    pub plc: SerialPort,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SerialPort {
    /// /dev/ttyS0 on a vehicle; a symlink to a pseudo-terminal in simulation.
    pub path: PathBuf,
    pub baud: u32,
    /// 8 data bits, 1 stop bit and this parity.
    #[serde(default)]
    pub parity: Parity,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Parity {
    #[default]
    None,
    Even,
    Odd,
}

impl From<Parity> for serialport::Parity {
    fn from(p: Parity) -> Self {
        match p {
            Parity::None => serialport::Parity::None,
            Parity::Even => serialport::Parity::Even,
            Parity::Odd => serialport::Parity::Odd,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensors {
    /// How often the driver asks the NAV200 for a position.
    pub nav200_poll_ms: u64,
    /// The NAV200's own measurement rate (its mirror turns at 8 Hz).
    pub nav200_rate_hz: f64,
    /// The URG's scan interval parameter: publish every (skip + 1)th scan.
    pub lrf_scan_skip: u8,
    /// A device that has not answered for this long is re-initialised.
    pub device_timeout_ms: u64,
}

/// What the simulator emulates beyond the model: sensor noise and rates.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    pub map: PathBuf,
    pub devices_dir: PathBuf,
    pub physics_hz: f64,
    pub truth_hz: f64,
    pub nav200_noise_xy_m: f64,
    pub nav200_noise_theta_rad: f64,
    pub lrf_noise_mm: f64,
    pub seed: u64,
    /// Render the camera's frames on sim/frame (costly in debug builds).
    #[serde(default = "yes")]
    pub render_camera: bool,
    /// Camera sensor noise, grey levels (1 sigma).
    #[serde(default = "two")]
    pub camera_noise_dn: f64,
    /// Scheduled device faults, to test that drivers survive them.
    #[serde(default)]
    pub faults: Vec<Fault>,
    /// The mission being run (config/missions/*.toml; empty: none): the
    /// simulator plays its events, the deliberative layer takes its tasks.
    #[serde(default)]
    pub mission: PathBuf,
}

/// A device misbehaving for a while, as real ones do.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    pub device: Device,
    pub kind: FaultKind,
    /// Start, seconds after the simulator started.
    pub at_s: f64,
    pub for_s: f64,
    /// Corrupt: the share of replies with a flipped bit.
    #[serde(default = "one")]
    pub ratio: f64,
}

fn one() -> f64 {
    1.0
}

fn two() -> f64 {
    2.0
}

fn yes() -> bool {
    true
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Device {
    Nav200,
    Lrf,
    Plc,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// Reads requests, answers nothing.
    Silent,
    /// Flips a bit in a share of the replies.
    Corrupt,
    /// Answers with the device's error status (URG hardware trouble, NAV200
    /// error telegram, Modbus exception).
    Error,
}

impl SimConfig {
    /// The fault of `device` active at `t_s`, if any.
    pub fn fault(&self, device: Device, t_s: f64) -> Option<&Fault> {
        self.faults
            .iter()
            .find(|f| f.device == device && t_s >= f.at_s && t_s < f.at_s + f.for_s)
    }
}

impl VehicleConfig {
    /// config/vehicle.toml from [`config_dir`], with `FORKMESH_SET` applied.
    pub fn load_default() -> Result<Self, ConfigError> {
        Self::load(&config_dir().join("vehicle.toml"))
    }

    pub fn load(file: &Path) -> Result<Self, ConfigError> {
        let src = Source::read(file)?;
        let cfg: Self = src.parse(&overrides_for("vehicle")?)?;
        cfg.validate(&src)?;
        Ok(cfg)
    }

    pub fn validate(&self, src: &Source) -> Result<(), ConfigError> {
        let positive = [
            ("geometry.wheelbase_m", self.geometry.wheelbase_m),
            ("geometry.radius_m", self.geometry.radius_m),
            ("geometry.width_m", self.geometry.width_m),
            ("limits.v_max_mps", self.limits.v_max_mps),
            ("limits.steer_max_rad", self.limits.steer_max_rad),
            ("limits.accel_max_mps2", self.limits.accel_max_mps2),
            (
                "limits.steer_rate_max_radps",
                self.limits.steer_rate_max_radps,
            ),
            ("dynamics.mass_kg", self.dynamics.mass_kg),
            (
                "dynamics.inertia_steer_kgm2",
                self.dynamics.inertia_steer_kgm2,
            ),
            (
                "dynamics.rear_wheel_radius_m",
                self.dynamics.rear_wheel_radius_m,
            ),
            (
                "dynamics.front_wheel_radius_m",
                self.dynamics.front_wheel_radius_m,
            ),
            (
                "dynamics.drive_torque_max_nm",
                self.dynamics.drive_torque_max_nm,
            ),
            (
                "dynamics.steer_torque_max_nm",
                self.dynamics.steer_torque_max_nm,
            ),
            (
                "dynamics.fork_speed_max_mps",
                self.dynamics.fork_speed_max_mps,
            ),
            ("plc.rate_hz", self.plc.rate_hz),
            ("plc.ticks_per_m", self.plc.ticks_per_m),
            ("bridge.rate_hz", self.bridge.rate_hz),
            ("sensors.nav200_rate_hz", self.sensors.nav200_rate_hz),
            ("sim.physics_hz", self.sim.physics_hz),
            ("sim.truth_hz", self.sim.truth_hz),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(src.invalid(key, format!("must be a positive number, is {v}")));
            }
        }
        if self.limits.steer_max_rad >= std::f64::consts::FRAC_PI_2 {
            return Err(src.invalid("limits.steer_max_rad", "must be below pi/2"));
        }
        if self.limits.fork_max_m <= self.limits.fork_min_m {
            return Err(src.invalid("limits.fork_max_m", "must exceed limits.fork_min_m"));
        }
        if !(50.0..=100.0).contains(&self.bridge.rate_hz) {
            return Err(src.invalid("bridge.rate_hz", "the PLC expects 50-100 Hz"));
        }
        if self.bridge.command_deadline_ms == 0 {
            return Err(src.invalid("bridge.command_deadline_ms", "must be positive"));
        }
        if self.plc.watchdog_ms as f64 <= 1000.0 / self.bridge.rate_hz {
            return Err(src.invalid("plc.watchdog_ms", "must exceed one bridge cycle"));
        }
        for (i, f) in self.sim.faults.iter().enumerate() {
            if !(f.for_s >= 0.0 && f.at_s >= 0.0 && (0.0..=1.0).contains(&f.ratio)) {
                return Err(src.invalid(
                    "sim.faults",
                    format!("fault {i}: times must be >= 0 and ratio in 0..=1"),
                ));
            }
        }
        if self.id.is_empty()
            || !self
                .id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_')
        {
            return Err(src.invalid("id", "must be non-empty ASCII letters, digits or _"));
        }
        self.control.validate(src)?;
        self.safety.validate(src, self.limits.accel_max_mps2)?;
        self.mission.validate(src)?;
        Ok(())
    }

    /// The simulated devices folder (symlinks to pseudo-terminals).
    pub fn devices_dir(&self) -> &Path {
        &self.sim.devices_dir
    }
}
