//! The `[camera]` table of config/vehicle.toml: intrinsics, the mounting pose,
//! the tag on the pallet face and the validity gates. Plain data on shared's
//! config types only, so that it can move as is into shared/config/src/ (then
//! `VehicleConfig` gets `#[serde(default)] pub camera: CameraConfig` and
//! [`CameraConfig::load_for`] becomes `cfg.camera.clone()`); what the camera
//! makes of it lives in [`crate::geometry::CameraModel`]. Every key has a
//! default, so a vehicle.toml without the table still runs.

use serde::Deserialize;
use shared::config::Source as File;
use shared::config::{ConfigError, config_dir, overrides_for};
use std::path::{Path, PathBuf};

/// Ids of the tag36h11 family.
const TAG36H11_CODES: u32 = 587;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// How often a frame is processed and resource/pallet published (the
    /// paper samples the webcam every 500 ms).
    pub rate_hz: f64,
    pub width_px: u32,
    pub height_px: u32,
    /// Horizontal field of view; gives fx = (width / 2) / tan(hfov / 2) unless
    /// a calibration (`fx_px` ...) is given.
    pub hfov_deg: f64,
    /// Calibrated intrinsics of a real webcam (pixel centres at integers).
    pub fx_px: Option<f64>,
    pub fy_px: Option<f64>,
    pub cx_px: Option<f64>,
    pub cy_px: Option<f64>,
    /// Radial distortion (Brown): x_d = x (1 + k1 r^2 + k2 r^4), normalised.
    pub k1: f64,
    pub k2: f64,
    pub mount: CameraMount,
    /// The camera rides on the fork carriage: its height is mount.z_m + fork_m.
    pub on_carriage: bool,
    /// Where frames come from: `sim` (sim/frame) or `v4l2` (a webcam, feature `v4l2`).
    pub source: Source,
    /// V4L2 device of a real webcam.
    pub device: PathBuf,
    /// The tag36h11 id of the pallet to engage; any other id is not valid.
    pub tag_id: u32,
    /// Edge of the tag's black border (8 of the 10 cells of a tag36h11 tag).
    pub tag_size_m: f64,
    /// Tag centre in the pallet frame: left of the face centre, above the base.
    pub tag_offset_y_m: f64,
    pub tag_offset_z_m: f64,
    /// Bit errors accepted when decoding (tag36h11 has minimum distance 11).
    pub max_hamming: u8,
    /// Decision margin of the decoder below which a tag is not trusted.
    pub min_decision_margin: f32,
    /// Estimated 1-sigma errors above these make the estimate not valid.
    pub max_sigma_m: f64,
    pub max_sigma_rad: f64,
    /// Image noise over tag contrast above this: the image is not trusted.
    pub max_noise_ratio: f64,
    /// A pallet that moved more than this since the last valid estimate is a
    /// jump: not valid until `jump_confirm` frames in a row agree.
    pub jump_m: f64,
    pub jump_rad: f64,
    pub jump_confirm: u32,
    /// The last valid estimate older than this is no reference for jumps.
    pub jump_window_ms: u64,
    /// Vehicle poses further apart than this are not interpolated.
    pub pose_max_gap_ms: u64,
    /// How long a measured frame waits for a vehicle pose newer than its stamp.
    pub pose_wait_ms: u64,
    /// No frame for this long: publish not-valid at the rate.
    pub frame_timeout_ms: u64,
}

/// The frame source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    Sim,
    V4l2,
}

/// The camera's pose on the vehicle, in the body frame (x forward, y left, z
/// up, from O_b on the floor). Pitch is positive looking down.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraMount {
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub yaw_rad: f64,
    pub pitch_rad: f64,
    pub roll_rad: f64,
}

impl Default for CameraMount {
    fn default() -> Self {
        Self {
            x_m: 0.40,
            y_m: 0.0,
            z_m: 0.10,
            yaw_rad: 0.0,
            pitch_rad: 0.0,
            roll_rad: 0.0,
        }
    }
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            rate_hz: 2.0,
            width_px: 640,
            height_px: 480,
            hfov_deg: 50.0,
            fx_px: None,
            fy_px: None,
            cx_px: None,
            cy_px: None,
            k1: 0.0,
            k2: 0.0,
            mount: CameraMount::default(),
            on_carriage: true,
            source: Source::Sim,
            device: PathBuf::from("/dev/video0"),
            tag_id: 1,
            tag_size_m: 0.20,
            tag_offset_y_m: 0.0,
            tag_offset_z_m: 0.125,
            max_hamming: 1,
            min_decision_margin: 30.0,
            max_sigma_m: 0.01,
            max_sigma_rad: 0.0131,
            max_noise_ratio: 0.08,
            jump_m: 0.15,
            jump_rad: 0.15,
            jump_confirm: 2,
            jump_window_ms: 5000,
            pose_max_gap_ms: 250,
            pose_wait_ms: 250,
            frame_timeout_ms: 1500,
        }
    }
}

#[derive(Deserialize)]
struct VehicleFileCamera {
    #[serde(default)]
    camera: CameraConfig,
}

impl CameraConfig {
    /// The `[camera]` table of the vehicle.toml in the configuration folder,
    /// with `FORKMESH_SET` applied; defaults when the table is absent.
    pub fn load_default() -> Result<Self, ConfigError> {
        Self::load(&config_dir().join("vehicle.toml"))
    }

    pub fn load(file: &Path) -> Result<Self, ConfigError> {
        let src = File::read(file)?;
        let overrides: Vec<_> = overrides_for("vehicle")?
            .into_iter()
            .filter(|(k, _)| k.starts_with("camera."))
            .collect();
        let cfg = src.parse::<VehicleFileCamera>(&overrides)?.camera;
        cfg.validate(&src)?;
        Ok(cfg)
    }

    /// The camera configuration of a vehicle: today from the vehicle file's
    /// `[camera]` table (defaults without one); once `VehicleConfig` carries
    /// the table this is `cfg.camera.clone()`.
    pub fn load_for(_vehicle: &shared::config::VehicleConfig) -> Result<Self, ConfigError> {
        let file = config_dir().join("vehicle.toml");
        if file.exists() {
            Self::load(&file)
        } else {
            Ok(Self::default())
        }
    }

    pub fn validate(&self, src: &File) -> Result<(), ConfigError> {
        self.check()
            .map_err(|(key, reason)| src.invalid(&format!("camera.{key}"), reason))
    }

    /// The first key that is out of range, with the reason.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let positive = [
            ("rate_hz", self.rate_hz),
            ("tag_size_m", self.tag_size_m),
            ("max_sigma_m", self.max_sigma_m),
            ("max_sigma_rad", self.max_sigma_rad),
            ("max_noise_ratio", self.max_noise_ratio),
            ("jump_m", self.jump_m),
            ("jump_rad", self.jump_rad),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err((key, format!("must be a positive number, is {v}")));
            }
        }
        if !(self.hfov_deg > 5.0 && self.hfov_deg < 170.0) {
            return Err((
                "hfov_deg",
                format!("must be in 5..170, is {}", self.hfov_deg),
            ));
        }
        if self.width_px as usize != shared::msg::FRAME_WIDTH
            || self.height_px as usize != shared::msg::FRAME_HEIGHT
        {
            return Err((
                "width_px",
                format!(
                    "sim/frame carries {}x{} images",
                    shared::msg::FRAME_WIDTH,
                    shared::msg::FRAME_HEIGHT
                ),
            ));
        }
        for (key, v) in [("fx_px", self.fx_px), ("fy_px", self.fy_px)] {
            if v.is_some_and(|f| !(f.is_finite() && f > 0.0)) {
                return Err((key, "must be a positive number".into()));
            }
        }
        if self.tag_id >= TAG36H11_CODES {
            return Err(("tag_id", format!("tag36h11 has ids 0..{TAG36H11_CODES}")));
        }
        if self.max_hamming > 3 {
            return Err((
                "max_hamming",
                "more than 3 bit errors would confuse tag36h11 codes".into(),
            ));
        }
        if self.jump_confirm == 0 {
            return Err(("jump_confirm", "must be at least 1".into()));
        }
        // Finite and physical; the *_ms keys are multiplied into
        // nanoseconds, which overflowed a u64 from 1.8e13 ms.
        use shared::config::Bounds::*;
        let m = &self.mount;
        for (key, v, b) in [
            ("rate_hz", self.rate_hz, Positive(1000.0)),
            ("k1", self.k1, Within(-10.0, 10.0)),
            ("k2", self.k2, Within(-10.0, 10.0)),
            ("tag_offset_y_m", self.tag_offset_y_m, Within(-10.0, 10.0)),
            ("tag_offset_z_m", self.tag_offset_z_m, Within(-10.0, 10.0)),
            (
                "min_decision_margin",
                self.min_decision_margin.into(),
                NonNegative(1e6),
            ),
            ("mount.x_m", m.x_m, Within(-10.0, 10.0)),
            ("mount.y_m", m.y_m, Within(-10.0, 10.0)),
            ("mount.z_m", m.z_m, Within(-10.0, 10.0)),
            ("mount.yaw_rad", m.yaw_rad, Within(-7.0, 7.0)),
            ("mount.pitch_rad", m.pitch_rad, Within(-7.0, 7.0)),
            ("mount.roll_rad", m.roll_rad, Within(-7.0, 7.0)),
            (
                "jump_window_ms",
                self.jump_window_ms as f64,
                Positive(shared::config::MAX_MS),
            ),
            (
                "pose_max_gap_ms",
                self.pose_max_gap_ms as f64,
                Positive(shared::config::MAX_MS),
            ),
            (
                "pose_wait_ms",
                self.pose_wait_ms as f64,
                NonNegative(shared::config::MAX_MS),
            ),
            (
                "frame_timeout_ms",
                self.frame_timeout_ms as f64,
                Positive(shared::config::MAX_MS),
            ),
        ] {
            if !b.contains(v) {
                return Err((key, format!("must be a number in {b}, is {v}")));
            }
        }
        for (key, v) in [("cx_px", self.cx_px), ("cy_px", self.cy_px)] {
            if v.is_some_and(|c| !c.is_finite()) {
                return Err((key, "must be a finite number".into()));
            }
        }
        Ok(())
    }

    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_give_the_papers_fov() {
        use crate::geometry::CameraModel;
        let c = CameraConfig::default();
        c.check().unwrap();
        let k = c.intrinsics();
        let hfov = 2.0 * (320.0 / k.fx).atan();
        assert!((hfov.to_degrees() - 50.0).abs() < 1e-9);
        assert_eq!((k.cx, k.cy), (319.5, 239.5));
    }

    #[test]
    fn a_partial_table_keeps_defaults_and_unknown_keys_are_refused() {
        let src = File::from_text(
            Path::new("v.toml"),
            "id = \"x\"\n[camera]\ntag_id = 7\nmount = { z_m = 0.3 }\n",
        );
        let c = src.parse::<VehicleFileCamera>(&[]).unwrap().camera;
        assert_eq!(c.tag_id, 7);
        assert_eq!(c.mount.z_m, 0.3);
        assert_eq!(c.mount.x_m, CameraMount::default().x_m);
        let bad = File::from_text(Path::new("v.toml"), "[camera]\ntag_sise_m = 0.2\n");
        assert!(bad.parse::<VehicleFileCamera>(&[]).is_err());
        let out = File::from_text(Path::new("v.toml"), "[camera]\ntag_id = 9999\n");
        let c = out.parse::<VehicleFileCamera>(&[]).unwrap().camera;
        let e = c.validate(&out).unwrap_err().to_string();
        assert!(e.contains("camera.tag_id"), "{e}");
    }

    /// Hole 9 (issue 11), deadline multiplications that overflow: before,
    /// `pose_max_gap_ms = 20000000000000` loaded and `* 1_000_000` overflowed
    /// a u64 in the camera process (a panic in debug builds); after, refused
    /// with its line and key, as are non-finite numbers.
    #[test]
    fn overflowing_deadlines_and_non_finite_numbers_are_refused() {
        for (text, key) in [
            ("pose_max_gap_ms = 20000000000000", "camera.pose_max_gap_ms"),
            ("jump_window_ms = 20000000000000", "camera.jump_window_ms"),
            ("rate_hz = inf", "camera.rate_hz"),
            ("k1 = nan", "camera.k1"),
            ("mount = { pitch_rad = nan }", "camera.mount.pitch_rad"),
        ] {
            let src = File::from_text(Path::new("v.toml"), &format!("[camera]\n{text}\n"));
            let c = src.parse::<VehicleFileCamera>(&[]).unwrap().camera;
            let e = c.validate(&src).unwrap_err().to_string();
            assert!(e.starts_with(&format!("v.toml:2: key `{key}`")), "{e}");
        }
    }
}
