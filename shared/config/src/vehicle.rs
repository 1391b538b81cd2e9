//! config/vehicle.toml: geometry, limits, dynamics, the PLC inner loop, serial
//! ports and sensor rates of one vehicle.

use super::{Bounds, ConfigError, ControlConfig, MAX_MS, Source, config_dir, overrides_for};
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
    /// The site: its map and the mission run at start (read by the layers,
    /// and by the simulator, which emulates that site).
    pub site: super::SiteConfig,
    pub sim: SimConfig,
    /// How this vehicle picks and places; the sequencer's timeouts.
    #[serde(default)]
    pub mission: super::MissionParams,
    /// The `[camera]` table: read and validated by the camera crate
    /// (`camera::CameraConfig`), which both the camera process and the
    /// simulator's renderer use.
    #[serde(default)]
    pub camera: toml::Table,
    /// The `[fleet]` table: read and validated by the fleet-link crate
    /// (`fleet_link::FleetConfig`), the vehicle's VDA 5050 identity and its
    /// manager's Zenoh endpoint.
    #[serde(default)]
    pub fleet: toml::Table,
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
    /// The tines' length, from the carriage at `front_m`: their tips are
    /// `front_m + fork_length_m` ahead of O_b.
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
/// (Its world is the site's map, `site.map`.)
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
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
        Self::from_source(&Source::read(file)?, &overrides_for("vehicle")?)
    }

    /// `src` with `overrides` applied, parsed and validated; a key that
    /// moved (`sim.map`, now `site.map`) is refused with its new name.
    pub fn from_source(src: &Source, overrides: &[(String, String)]) -> Result<Self, ConfigError> {
        src.refuse_moved(overrides, &super::site::MOVED)?;
        let cfg: Self = src.parse(overrides)?;
        cfg.validate(src)?;
        Ok(cfg)
    }

    /// Every number finite and within what the vehicle and the code can take
    /// (see [`Bounds`]), then the rules between keys. The first key that
    /// breaks one is the error, with its file and line.
    pub fn validate(&self, src: &Source) -> Result<(), ConfigError> {
        use Bounds::*;
        use std::f64::consts::{FRAC_PI_2, PI, TAU};
        let g = &self.geometry;
        let l = &self.limits;
        let d = &self.dynamics;
        let plc = &self.plc;
        let s = &self.sensors;
        let sim = &self.sim;
        let (nav, lrf) = (g.nav200_mount, g.lrf_mount);
        let rules = [
            ("geometry.wheelbase_m", g.wheelbase_m, Positive(10.0)),
            ("geometry.radius_m", g.radius_m, Positive(10.0)),
            ("geometry.front_m", g.front_m, NonNegative(10.0)),
            ("geometry.rear_m", g.rear_m, NonNegative(20.0)),
            ("geometry.width_m", g.width_m, Positive(10.0)),
            ("geometry.fork_length_m", g.fork_length_m, NonNegative(10.0)),
            ("geometry.lrf_mount.x_m", lrf.x_m, Within(-10.0, 10.0)),
            ("geometry.lrf_mount.y_m", lrf.y_m, Within(-10.0, 10.0)),
            (
                "geometry.lrf_mount.theta_rad",
                lrf.theta_rad,
                Within(-TAU, TAU),
            ),
            ("geometry.nav200_mount.x_m", nav.x_m, Within(-10.0, 10.0)),
            ("geometry.nav200_mount.y_m", nav.y_m, Within(-10.0, 10.0)),
            (
                "geometry.nav200_mount.theta_rad",
                nav.theta_rad,
                Within(-TAU, TAU),
            ),
            // The PLC's registers: speed in mm/s as i16, fork height in mm as u16.
            ("limits.v_max_mps", l.v_max_mps, Positive(10.0)),
            ("limits.accel_max_mps2", l.accel_max_mps2, Positive(20.0)),
            (
                "limits.steer_rate_max_radps",
                l.steer_rate_max_radps,
                Positive(20.0),
            ),
            ("limits.fork_min_m", l.fork_min_m, NonNegative(65.0)),
            ("limits.fork_max_m", l.fork_max_m, NonNegative(65.0)),
            ("dynamics.mass_kg", d.mass_kg, Positive(1e5)),
            (
                "dynamics.inertia_body_kgm2",
                d.inertia_body_kgm2,
                NonNegative(1e6),
            ),
            (
                "dynamics.inertia_steer_kgm2",
                d.inertia_steer_kgm2,
                Positive(1e6),
            ),
            (
                "dynamics.inertia_front_wheel_kgm2",
                d.inertia_front_wheel_kgm2,
                NonNegative(1e6),
            ),
            (
                "dynamics.inertia_rear_wheel_kgm2",
                d.inertia_rear_wheel_kgm2,
                NonNegative(1e6),
            ),
            (
                "dynamics.rear_wheel_radius_m",
                d.rear_wheel_radius_m,
                Positive(5.0),
            ),
            (
                "dynamics.front_wheel_radius_m",
                d.front_wheel_radius_m,
                Positive(5.0),
            ),
            (
                "dynamics.rolling_friction_n",
                d.rolling_friction_n,
                NonNegative(1e6),
            ),
            (
                "dynamics.steer_friction_nm",
                d.steer_friction_nm,
                NonNegative(1e6),
            ),
            (
                "dynamics.drive_torque_max_nm",
                d.drive_torque_max_nm,
                Positive(1e6),
            ),
            (
                "dynamics.steer_torque_max_nm",
                d.steer_torque_max_nm,
                Positive(1e6),
            ),
            (
                "dynamics.fork_speed_max_mps",
                d.fork_speed_max_mps,
                Positive(5.0),
            ),
            ("plc.rate_hz", plc.rate_hz, Within(10.0, 1000.0)),
            ("plc.drive_kp", plc.drive_kp, NonNegative(1e6)),
            ("plc.drive_kd", plc.drive_kd, NonNegative(1e6)),
            ("plc.steer_kp", plc.steer_kp, NonNegative(1e6)),
            ("plc.steer_kd", plc.steer_kd, NonNegative(1e6)),
            ("plc.fork_kp", plc.fork_kp, NonNegative(1e6)),
            (
                "plc.watchdog_ms",
                plc.watchdog_ms as f64,
                Positive(60_000.0),
            ),
            ("plc.ticks_per_m", plc.ticks_per_m, Positive(1e6)),
            // Modbus RTU unit ids; 0 is a broadcast, which the PLC ignores.
            ("plc.unit_id", plc.unit_id.into(), Within(1.0, 247.0)),
            ("bridge.rate_hz", self.bridge.rate_hz, Within(50.0, 100.0)),
            (
                "bridge.command_deadline_ms",
                self.bridge.command_deadline_ms as f64,
                Positive(10_000.0),
            ),
            (
                "bridge.response_timeout_ms",
                self.bridge.response_timeout_ms as f64,
                Positive(1000.0),
            ),
            (
                "sensors.nav200_poll_ms",
                s.nav200_poll_ms as f64,
                Positive(10_000.0),
            ),
            ("sensors.nav200_rate_hz", s.nav200_rate_hz, Positive(100.0)),
            // SCIP's scan interval is one digit.
            (
                "sensors.lrf_scan_skip",
                s.lrf_scan_skip.into(),
                NonNegative(9.0),
            ),
            (
                "sensors.device_timeout_ms",
                s.device_timeout_ms as f64,
                Positive(MAX_MS),
            ),
            ("sim.physics_hz", sim.physics_hz, Within(10.0, 100_000.0)),
            (
                "sim.truth_hz",
                sim.truth_hz,
                Positive(sim.physics_hz.min(1000.0)),
            ),
            (
                "sim.nav200_noise_xy_m",
                sim.nav200_noise_xy_m,
                NonNegative(10.0),
            ),
            (
                "sim.nav200_noise_theta_rad",
                sim.nav200_noise_theta_rad,
                NonNegative(PI),
            ),
            ("sim.lrf_noise_mm", sim.lrf_noise_mm, NonNegative(1000.0)),
            (
                "sim.camera_noise_dn",
                sim.camera_noise_dn,
                NonNegative(255.0),
            ),
        ];
        src.check_bounds(&rules)?;
        if !(l.steer_max_rad > 0.0 && l.steer_max_rad < FRAC_PI_2) {
            return Err(src.invalid(
                "limits.steer_max_rad",
                format!("must be a number in (0, pi/2), is {}", l.steer_max_rad),
            ));
        }
        if l.fork_max_m <= l.fork_min_m {
            return Err(src.invalid("limits.fork_max_m", "must exceed limits.fork_min_m"));
        }
        if self.plc.watchdog_ms as f64 <= 1000.0 / self.bridge.rate_hz {
            return Err(src.invalid("plc.watchdog_ms", "must exceed one bridge cycle"));
        }
        for (name, port) in [
            ("serial.nav200", &self.serial.nav200),
            ("serial.lrf", &self.serial.lrf),
            ("serial.plc", &self.serial.plc),
        ] {
            if port.path.as_os_str().is_empty() {
                return Err(src.invalid(&format!("{name}.path"), "must not be empty"));
            }
            if !(50..=4_000_000).contains(&port.baud) {
                return Err(src.invalid(
                    &format!("{name}.baud"),
                    format!("must be 50..=4000000, is {}", port.baud),
                ));
            }
        }
        for (i, f) in self.sim.faults.iter().enumerate() {
            let times = Bounds::NonNegative(1e9);
            if !(times.contains(f.at_s) && times.contains(f.for_s)) {
                return Err(src.invalid(
                    &format!("sim.faults[{i}]"),
                    format!("at_s and for_s must be numbers in {times}"),
                ));
            }
            if !(0.0..=1.0).contains(&f.ratio) {
                return Err(src.invalid(
                    &format!("sim.faults[{i}].ratio"),
                    format!("must be a number in [0, 1], is {}", f.ratio),
                ));
            }
        }
        if self.id.is_empty()
            || self.id.len() > 32
            || !self
                .id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_')
        {
            return Err(src.invalid("id", "must be 1-32 ASCII letters, digits or _"));
        }
        self.site.validate(src)?;
        self.control.validate(src)?;
        self.safety.validate(src, self.limits.accel_max_mps2)?;
        self.mission.validate(src)?;
        // Between tables.
        if self.control.v_min_mps >= l.v_max_mps {
            return Err(src.invalid(
                "control.v_min_mps",
                format!("must be below limits.v_max_mps = {}", l.v_max_mps),
            ));
        }
        let dock = self.mission.v_dock_mps;
        if !(dock >= self.control.v_min_mps && dock <= l.v_max_mps) {
            return Err(src.invalid(
                "mission.v_dock_mps",
                format!(
                    "must be within control.v_min_mps = {} and limits.v_max_mps = {} \
                     (the action process refuses a speed limit below v_min)",
                    self.control.v_min_mps, l.v_max_mps
                ),
            ));
        }
        // Collision avoidance's barrier caps the speed at what it can brake
        // from: its rate may not exceed accel_max / v_max.
        let lam_max = l.accel_max_mps2 / l.v_max_mps;
        if self.control.avoid_lambda_per_s > lam_max + 1e-12 {
            return Err(src.invalid(
                "control.avoid_lambda_per_s",
                format!("must not exceed limits.accel_max_mps2 / limits.v_max_mps = {lam_max:.3}"),
            ));
        }
        // The speed profiles brake at this; the limiter must be able to.
        if self.control.profile_decel_mps2 > l.accel_max_mps2 {
            return Err(src.invalid(
                "control.profile_decel_mps2",
                format!(
                    "must not exceed limits.accel_max_mps2 = {}",
                    l.accel_max_mps2
                ),
            ));
        }
        if self.mission.carry_height_m > l.fork_max_m {
            return Err(src.invalid(
                "mission.carry_height_m",
                format!("must not exceed limits.fork_max_m = {}", l.fork_max_m),
            ));
        }
        Ok(())
    }

    /// The simulated devices folder (symlinks to pseudo-terminals).
    pub fn devices_dir(&self) -> &Path {
        &self.sim.devices_dir
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = "config/vehicle.toml";

    fn text() -> String {
        std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../..")
                .join(FILE),
        )
        .unwrap()
    }

    /// vehicle.toml with `key`'s line replaced by `key = value` (the key's
    /// leaf must be written on a line of its own in the file).
    fn with(key: &str, value: &str) -> Result<VehicleConfig, ConfigError> {
        let src = Source::from_text(Path::new(FILE), &text());
        let line = src.line_of(key);
        let leaf = key.rsplit('.').next().unwrap();
        let edited: Vec<String> = text()
            .lines()
            .enumerate()
            .map(|(i, l)| {
                if i + 1 == line {
                    assert!(l.trim_start().starts_with(leaf), "{key} at {line}: {l}");
                    format!("{leaf} = {value}")
                } else {
                    l.to_string()
                }
            })
            .collect();
        let src = Source::from_text(Path::new(FILE), &edited.join("\n"));
        VehicleConfig::from_source(&src, &[])
    }

    fn err(key: &str, value: &str) -> String {
        match with(key, value) {
            Ok(_) => panic!("{key} = {value} was accepted"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn the_shipped_file_loads() {
        with("limits.fork_min_m", "0.0").unwrap();
    }

    /// Hole 9 (issue 11), `limits.fork_min_m = nan`. Before: `fork_max_m <=
    /// fork_min_m` is false for NaN, so the file loaded, and `clamp(nan,
    /// 1.5)` panicked in the bridge's guard and in the simulator's PLC model
    /// on the first command. After: refused with the file, line and key.
    #[test]
    fn a_nan_fork_limit_is_refused_with_file_line_and_key() {
        assert_eq!(
            err("limits.fork_min_m", "nan"),
            "config/vehicle.toml:21: key `limits.fork_min_m`: must be a number in [0, 65], is NaN"
        );
        assert!(err("limits.fork_max_m", "inf").contains(":22: key `limits.fork_max_m`"));
        assert!(
            err("limits.fork_min_m", "1.6")
                .contains("limits.fork_max_m`: must exceed limits.fork_min_m")
        );
        // Through FORKMESH_SET the error says where the value came from.
        let src = Source::from_text(Path::new(FILE), &text());
        let cfg: VehicleConfig = src
            .parse(&[("limits.fork_min_m".into(), "nan".into())])
            .unwrap();
        let e = cfg.validate(&src).unwrap_err().to_string();
        assert!(
            e.ends_with("is NaN (the value comes from FORKMESH_SET)"),
            "{e}"
        );
    }

    /// Hole 9 (issue 11), `control.v_min_mps` above a command's speed limit.
    /// Before: v_min 0.9 > v_max 0.8 loaded, and collision avoidance's
    /// `clamp(v_min, v_max)` and the turn's panicked in the action process.
    /// After: v_min must be below limits.v_max_mps, and the docking speed
    /// (the sequencer's speed limit for engage, place, retreat) at least v_min.
    #[test]
    fn v_min_above_a_speed_limit_is_refused() {
        let e = err("control.v_min_mps", "0.9");
        assert!(
            e.starts_with(
                "config/vehicle.toml:64: key `control.v_min_mps`: must be below limits.v_max_mps"
            ),
            "{e}"
        );
        let e = err("mission.v_dock_mps", "0.01");
        assert!(
            e.contains(":123: key `mission.v_dock_mps`: must be within control.v_min_mps"),
            "{e}"
        );
    }

    /// Issue 14's keys: a profile braking harder than the limiter can, or a
    /// negative cut, is refused with file and key.
    #[test]
    fn the_speed_profile_keys_are_bounded() {
        let e = err("control.profile_decel_mps2", "0.9");
        assert!(
            e.starts_with("config/vehicle.toml:76: key `control.profile_decel_mps2`: must not exceed limits.accel_max_mps2"),
            "{e}"
        );
        assert!(
            err("control.profile_decel_mps2", "0.0")
                .contains(":76: key `control.profile_decel_mps2`")
        );
        assert!(err("control.corner_cut_m", "-0.1").contains(":75: key `control.corner_cut_m`"));
        assert!(err("control.corner_cut_m", "nan").contains("control.corner_cut_m"));
    }

    /// Hole 9 (issue 11), `control.rate_hz` above 20 kHz. Before: 1 / rate
    /// under 50 us made the action step's `dt.clamp(1e-4, 2 period)` cross
    /// its bounds and panic. After: 1-1000 Hz.
    #[test]
    fn a_control_rate_above_1_khz_is_refused() {
        let e = err("control.rate_hz", "25000.0");
        assert_eq!(
            e,
            "config/vehicle.toml:55: key `control.rate_hz`: must be a number in [1, 1000], is 25000"
        );
        assert!(err("control.rate_hz", "0.0").contains("control.rate_hz"));
    }

    /// Hole 9 (issue 11), deadline multiplications that overflow. Before:
    /// `pose_deadline_ms * 1_000_000` overflowed u64 from 1.8e13 ms (a panic
    /// in debug builds, a wrapped, tiny deadline in release). After: every
    /// deadline and timeout is 1 ms to one hour.
    #[test]
    fn deadlines_that_overflow_in_nanoseconds_are_refused() {
        for key in [
            "control.pose_deadline_ms",
            "control.scan_deadline_ms",
            "bridge.command_deadline_ms",
            "sensors.device_timeout_ms",
        ] {
            let e = err(key, "20000000000000");
            assert!(
                e.contains(&format!("key `{key}`: must be a number in (0, ")),
                "{e}"
            );
            assert!(err(key, "0").contains(key));
        }
    }

    #[test]
    fn other_keys_out_of_physical_range_are_refused() {
        for (key, v) in [
            ("geometry.wheelbase_m", "-1.0"),
            ("limits.v_max_mps", "inf"),
            ("limits.steer_max_rad", "nan"),
            ("dynamics.mass_kg", "nan"),
            ("plc.rate_hz", "1e9"),
            ("plc.unit_id", "0"),
            ("bridge.rate_hz", "nan"),
            ("sensors.lrf_scan_skip", "10"),
            ("sensors.nav200_rate_hz", "inf"),
            ("sim.physics_hz", "1e12"),
            ("sim.nav200_noise_xy_m", "nan"),
            ("sim.lrf_noise_mm", "-1.0"),
            ("control.k_v1", "nan"),
            ("control.kappa", "inf"),
            ("control.max_obstacles", "0"),
            ("mission.step_timeout_s", "inf"),
            ("mission.camera_samples", "0"),
            ("mission.carry_height_m", "2.0"),
        ] {
            let e = err(key, v);
            assert!(e.contains(&format!("key `{key}`")), "{key} = {v}: {e}");
        }
        // A mount's key is found by its inline table's line.
        let src = Source::from_text(Path::new(FILE), &text());
        assert_eq!(src.line_of("geometry.lrf_mount.x_m"), 13);
        assert_eq!(src.line_of("serial.plc.baud"), 94);
    }
}
