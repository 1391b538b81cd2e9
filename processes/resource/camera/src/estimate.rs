//! From a frame to the pallet configuration, as plain values (no I/O):
//!
//! 1. [`Measurer`]: detect tag36h11 tags, keep the id of the pallet to
//!    engage, measure its border edges, fit the upright tag pose and turn it
//!    into the pallet face's pose in the carriage frame, with its estimated
//!    1-sigma errors;
//! 2. [`Tracker`]: with the vehicle pose (and fork height) at the frame's stamp,
//!    the pallet configuration in the world; a jump from the last valid
//!    estimate is not valid until it is confirmed.
//!
//! Every way to fail has its own [`Rejection`]; a rejected frame is published as
//! not valid, never with a guessed pose.

use crate::config::CameraConfig;
use crate::detect::{TagDetection, TagDetector};
use crate::edges::{self, Gray};
use crate::geometry::CameraModel;
use crate::geometry::{Intrinsics, PLATE_GAP_M, PalletPose, camera_in_body};
use crate::pose::{UprightFit, fit_upright};
use nalgebra::{Isometry3, Matrix2x4, Vector2};
use shared::geometry::{Pose2, wrap};

/// Why a frame gave no valid pallet configuration.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Rejection {
    #[error("no tag in view")]
    NoTag,
    #[error("only tag {0} in view, not the pallet's")]
    OtherId(u32),
    #[error("the pallet's tag is in view more than once")]
    Duplicate,
    #[error("tag decoded with {0} bit errors")]
    BitErrors(u8),
    #[error("decision margin {0:.0} too low")]
    LowMargin(f32),
    #[error("tag too small or too close to the image border to measure")]
    TooSmall,
    #[error("tag edges only partly visible (occluded?)")]
    Occluded,
    #[error("image too noisy (noise / contrast {0:.3})")]
    Noisy(f64),
    #[error("the tag pose does not fit its edges")]
    NoFit,
    #[error("estimated error {sigma_m:.3} m / {sigma_rad:.4} rad over the limits")]
    Uncertain { sigma_m: f64, sigma_rad: f64 },
    #[error("two tag poses fit about as well (headings {0:.3} and {1:.3} rad)")]
    Ambiguous(f64, f64),
    #[error("implausible tag pose")]
    Implausible,
    #[error("no frame from the camera")]
    NoFrame,
    #[error("no vehicle pose at the frame's stamp")]
    NoVehiclePose,
    #[error("pallet jumped {dist_m:.3} m / {dtheta_rad:.3} rad from the last estimate")]
    Jump { dist_m: f64, dtheta_rad: f64 },
}

/// The pallet face as measured in one frame, in the carriage frame (the body
/// frame with the fork down: add the lift to z when the camera rides on it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    pub tag_id: u32,
    pub pallet: PalletPose,
    /// Estimated 1-sigma errors: position (radial, horizontal) and heading.
    pub sigma_m: f64,
    pub sigma_rad: f64,
    /// 0..1, see [`Measurer::measure`].
    pub quality: f32,
    pub decision_margin: f32,
    pub rms_px: f64,
    pub noise_ratio: f64,
    pub fit: UprightFit,
}

/// The outcome of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    pub frame_stamp_ns: u64,
    pub result: Result<Measurement, Rejection>,
    /// The id that was looked at (the pallet's, or the other one in view).
    pub seen_id: Option<u32>,
}

/// Detection and pose of the configured tag in frames.
pub struct Measurer {
    cfg: CameraConfig,
    k: Intrinsics,
    /// T_CB with the fork down.
    cb: Isometry3<f64>,
    detector: TagDetector,
}

impl Measurer {
    pub fn new(cfg: &CameraConfig) -> Result<Self, crate::detect::DetectError> {
        let k = cfg.intrinsics();
        Ok(Self {
            cfg: cfg.clone(),
            k,
            cb: camera_in_body(&cfg.mount, 0.0).inverse(),
            detector: TagDetector::new(k.width, k.height)?,
        })
    }

    pub fn config(&self) -> &CameraConfig {
        &self.cfg
    }

    /// The id of the tag to measure: vehicle.toml's until the plan names the
    /// pallet to engage ([`crate::wanted::engage_tag`]).
    pub fn tag_id(&self) -> u32 {
        self.cfg.tag_id
    }

    /// Measure the tag `id` from now on; every other id in view is told apart
    /// from it by its code and is not measured.
    pub fn set_tag(&mut self, id: u32) {
        self.cfg.tag_id = id;
    }

    /// Measure the pallet in a grey frame. Quality = (1 - the larger of the
    /// estimated errors over their limits) x min(1, decision margin / 100).
    pub fn measure(
        &mut self,
        stamp_ns: u64,
        pixels: &[u8],
        width: usize,
        height: usize,
    ) -> Measured {
        let done = |result, seen_id| Measured {
            frame_stamp_ns: stamp_ns,
            result,
            seen_id,
        };
        let found = match self
            .detector
            .detect_for(pixels, width, height, self.cfg.tag_id)
        {
            Ok(f) => f,
            Err(e) => {
                tracing::warn!("camera: {e}");
                return done(Err(Rejection::NoTag), None);
            }
        };
        let ours: Vec<&TagDetection> = found.iter().filter(|d| d.id == self.cfg.tag_id).collect();
        let det = match ours.as_slice() {
            [] => {
                let other = found.first().map(|d| d.id);
                return done(
                    Err(other.map_or(Rejection::NoTag, Rejection::OtherId)),
                    other,
                );
            }
            [d] => *d,
            _ => return done(Err(Rejection::Duplicate), Some(self.cfg.tag_id)),
        };
        let seen = Some(det.id);
        done(
            self.measure_tag(
                det,
                &Gray {
                    pixels,
                    width,
                    height,
                },
            ),
            seen,
        )
    }

    fn measure_tag(&self, det: &TagDetection, img: &Gray) -> Result<Measurement, Rejection> {
        let cfg = &self.cfg;
        if det.hamming > cfg.max_hamming {
            return Err(Rejection::BitErrors(det.hamming));
        }
        if det.decision_margin < cfg.min_decision_margin {
            return Err(Rejection::LowMargin(det.decision_margin));
        }
        // kornia's corners sit half a pixel off our pixel-centre convention.
        let corners = det.corners.map(|c| c - Vector2::new(0.5, 0.5));
        let bitmap = crate::tag36h11::bitmap(det.id).ok_or(Rejection::NoTag)?;
        let edges = edges::measure(img, &corners, &bitmap).ok_or(Rejection::TooSmall)?;
        let noise_ratio = edges.noise_ratio();
        if noise_ratio > cfg.max_noise_ratio {
            return Err(Rejection::Noisy(noise_ratio));
        }
        if edges.coverage() < 0.6 {
            return Err(Rejection::Occluded);
        }
        let fit = fit_upright(&edges, &self.k, &self.cb, cfg.tag_size_m).ok_or(Rejection::NoFit)?;
        if (fit.inliers as f64) < 0.85 * fit.points as f64 {
            return Err(Rejection::Occluded);
        }
        if fit.rms_px > 0.5 {
            return Err(Rejection::NoFit);
        }
        // Plausible: in front, within reach, the face turned towards the camera.
        let cam = self.cb.inverse().translation.vector;
        let (dx, dy) = (fit.centre.x - cam.x, fit.centre.y - cam.y);
        let range = dx.hypot(dy);
        let facing = wrap(fit.psi - dy.atan2(dx)).abs();
        if !(0.2..=10.0).contains(&range) || facing > 75f64.to_radians() {
            return Err(Rejection::Implausible);
        }
        // Tag centre -> pallet face reference (centre of the face at the base).
        let (s, c) = fit.psi.sin_cos();
        let (oy, oz) = (cfg.tag_offset_y_m, cfg.tag_offset_z_m);
        let x = fit.centre.x + PLATE_GAP_M * c + oy * s;
        let y = fit.centre.y + PLATE_GAP_M * s - oy * c;
        let z = fit.centre.z - oz;
        let j = Matrix2x4::new(
            1.0,
            0.0,
            0.0,
            -PLATE_GAP_M * s + oy * c,
            0.0,
            1.0,
            0.0,
            PLATE_GAP_M * c + oy * s,
        );
        let cov_xy = j * fit.cov * j.transpose();
        let sigma_m = cov_xy.trace().max(0.0).sqrt();
        let sigma_rad = fit.cov[(3, 3)].max(0.0).sqrt();
        if sigma_m > cfg.max_sigma_m || sigma_rad > cfg.max_sigma_rad {
            return Err(Rejection::Uncertain { sigma_m, sigma_rad });
        }
        // The planar-pose ambiguity: another heading that fits nearly as well.
        // The other fit's extra cost over the noise variance is its chi-square
        // distance; under 25 (5 sigma) the image does not tell the two apart.
        let apart = wrap(fit.mirror_psi - fit.psi).abs();
        let evidence = (fit.mirror_ratio - 1.0) * (fit.inliers as f64 - 4.0);
        if evidence < 25.0 && apart > (3.0 * sigma_rad).max(1f64.to_radians()) {
            return Err(Rejection::Ambiguous(fit.psi, fit.mirror_psi));
        }
        let geometric = 1.0 - (sigma_m / cfg.max_sigma_m).max(sigma_rad / cfg.max_sigma_rad);
        let quality =
            (geometric * (f64::from(det.decision_margin) / 100.0).min(1.0)).clamp(0.0, 1.0) as f32;
        Ok(Measurement {
            tag_id: det.id,
            pallet: PalletPose::new(x, y, fit.psi, z),
            sigma_m,
            sigma_rad,
            quality,
            decision_margin: det.decision_margin,
            rms_px: fit.rms_px,
            noise_ratio,
            fit,
        })
    }
}

/// A pallet configuration in the world, ready for resource/pallet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub frame_stamp_ns: u64,
    pub tag_id: u32,
    pub valid: bool,
    pub pallet: PalletPose,
    pub quality: f32,
    /// Estimated 1-sigma errors (0 when not valid).
    pub sigma_m: f64,
    pub sigma_rad: f64,
    pub rejection: Option<Rejection>,
}

impl Estimate {
    pub fn invalid(frame_stamp_ns: u64, tag_id: u32, why: Rejection) -> Self {
        Self {
            frame_stamp_ns,
            tag_id,
            valid: false,
            pallet: PalletPose::default(),
            quality: 0.0,
            sigma_m: 0.0,
            sigma_rad: 0.0,
            rejection: Some(why),
        }
    }
}

/// The carriage-frame pallet in the world, given the vehicle pose and the lift.
pub fn to_world(m: &PalletPose, vehicle: &Pose2, lift_m: f64) -> PalletPose {
    let (x, y) = vehicle.to_world(m.x_m, m.y_m);
    PalletPose::new(x, y, wrap(vehicle.theta + m.theta_rad), m.z_m + lift_m)
}

/// Validity over time: the jump gate.
pub struct Tracker {
    jump_m: f64,
    jump_rad: f64,
    confirm: u32,
    window_ns: u64,
    tag_id: u32,
    last: Option<(u64, PalletPose)>,
    candidate: Option<(PalletPose, u32)>,
}

fn moved(a: &PalletPose, b: &PalletPose) -> (f64, f64) {
    (
        (a.x_m - b.x_m).hypot(a.y_m - b.y_m).hypot(a.z_m - b.z_m),
        wrap(a.theta_rad - b.theta_rad).abs(),
    )
}

impl Tracker {
    pub fn new(cfg: &CameraConfig) -> Self {
        Self {
            jump_m: cfg.jump_m,
            jump_rad: cfg.jump_rad,
            confirm: cfg.jump_confirm,
            window_ns: cfg.jump_window_ms * 1_000_000,
            tag_id: cfg.tag_id,
            last: None,
            candidate: None,
        }
    }

    /// The estimate of a measured frame; `vehicle` is the pose at its stamp and
    /// `lift_m` the fork height when the camera rides on the carriage.
    pub fn update(&mut self, m: &Measured, vehicle: Option<Pose2>, lift_m: f64) -> Estimate {
        let stamp = m.frame_stamp_ns;
        let id = m.seen_id.unwrap_or(self.tag_id);
        let meas = match m.result {
            Ok(meas) => meas,
            Err(why) => {
                self.candidate = None;
                return Estimate::invalid(stamp, id, why);
            }
        };
        let Some(vehicle) = vehicle else {
            self.candidate = None;
            return Estimate::invalid(stamp, id, Rejection::NoVehiclePose);
        };
        let world = to_world(&meas.pallet, &vehicle, lift_m);
        let ok = Estimate {
            frame_stamp_ns: stamp,
            tag_id: meas.tag_id,
            valid: true,
            pallet: world,
            quality: meas.quality,
            sigma_m: meas.sigma_m,
            sigma_rad: meas.sigma_rad,
            rejection: None,
        };
        let reference = self
            .last
            .filter(|(s, _)| stamp.saturating_sub(*s) <= self.window_ns)
            .map(|(_, p)| p);
        let Some(reference) = reference else {
            self.accept(stamp, world);
            return ok;
        };
        let (d, dt) = moved(&world, &reference);
        if d <= self.jump_m && dt <= self.jump_rad {
            self.accept(stamp, world);
            return ok;
        }
        // A jump: valid only once `confirm` frames in a row agree on the new place.
        let count = match self.candidate {
            Some((c, n))
                if {
                    let (cd, ct) = moved(&world, &c);
                    cd <= self.jump_m && ct <= self.jump_rad
                } =>
            {
                n + 1
            }
            _ => 1,
        };
        if count >= self.confirm {
            self.accept(stamp, world);
            return ok;
        }
        self.candidate = Some((world, count));
        Estimate {
            valid: false,
            rejection: Some(Rejection::Jump {
                dist_m: d,
                dtheta_rad: dt,
            }),
            ..ok
        }
    }

    /// Track the tag `id` from now on: another pallet's estimates are no
    /// reference for the jump gate, so a change of id starts afresh.
    pub fn set_tag(&mut self, id: u32) {
        if id != self.tag_id {
            self.tag_id = id;
            self.last = None;
            self.candidate = None;
        }
    }

    fn accept(&mut self, stamp: u64, p: PalletPose) {
        self.last = Some((stamp, p));
        self.candidate = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn measured(stamp: u64, p: PalletPose) -> Measured {
        Measured {
            frame_stamp_ns: stamp,
            result: Ok(Measurement {
                tag_id: 1,
                pallet: p,
                sigma_m: 0.001,
                sigma_rad: 0.001,
                quality: 0.9,
                decision_margin: 150.0,
                rms_px: 0.05,
                noise_ratio: 0.01,
                fit: UprightFit {
                    centre: Default::default(),
                    psi: 0.0,
                    cov: Default::default(),
                    rms_px: 0.05,
                    inliers: 100,
                    points: 100,
                    mirror_ratio: 10.0,
                    mirror_psi: 0.0,
                },
            }),
            seen_id: Some(1),
        }
    }

    #[test]
    fn the_world_pose_composes_vehicle_and_measurement() {
        let w = to_world(
            &PalletPose::new(2.0, 0.5, 0.1, 0.0),
            &Pose2::new(1.0, 1.0, std::f64::consts::FRAC_PI_2),
            0.3,
        );
        assert!((w.x_m - 0.5).abs() < 1e-12 && (w.y_m - 3.0).abs() < 1e-12);
        assert!((w.theta_rad - (std::f64::consts::FRAC_PI_2 + 0.1)).abs() < 1e-12);
        assert!((w.z_m - 0.3).abs() < 1e-12);
    }

    #[test]
    fn a_jump_is_not_valid_until_confirmed_and_no_pose_is_not_valid() {
        let cfg = CameraConfig::default();
        let mut t = Tracker::new(&cfg);
        let v = Some(Pose2::new(0.0, 0.0, 0.0));
        let a = PalletPose::new(3.0, 0.0, 0.0, 0.0);
        let b = PalletPose::new(3.5, 0.0, 0.0, 0.0);
        assert!(t.update(&measured(1_000_000_000, a), v, 0.0).valid);
        assert!(t.update(&measured(1_500_000_000, a), v, 0.0).valid);
        let e = t.update(&measured(2_000_000_000, b), v, 0.0);
        assert!(
            !e.valid && matches!(e.rejection, Some(Rejection::Jump { .. })),
            "{e:?}"
        );
        assert!(
            t.update(&measured(2_500_000_000, b), v, 0.0).valid,
            "confirmed by a second frame"
        );
        assert!(t.update(&measured(3_000_000_000, b), v, 0.0).valid);
        let e = t.update(&measured(3_500_000_000, b), None, 0.0);
        assert_eq!(e.rejection, Some(Rejection::NoVehiclePose));
        // Far beyond the window, the old estimate is no reference.
        assert!(t.update(&measured(30_000_000_000, a), v, 0.0).valid);
    }
}
