//! Frames and the pinhole model shared by the renderer and the estimator.
//!
//! - world W: x, y on the floor, z up.
//! - body B: O_b on the floor, x forward, y left, z up (a `Pose2` in W).
//! - camera C (as OpenCV and AprilTag): x right, y down, z along the optical axis.
//! - pallet P: origin at the centre of the pallet face at the pallet's base
//!   height (the station's x, y, z), x into the pallet (the heading a vehicle
//!   has when it engages it, theta_g), y left, z up. The face is the plane x = 0.
//! - tag: a tag36h11 square on a plate just in front of the face; its image
//!   columns run along -y_P and its rows along -z_P (upright, read from the front).

use crate::config::{CameraConfig, CameraMount};
use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3,
};
use shared::geometry::Pose2;

/// Pinhole intrinsics with radial distortion; pixel centres are at integers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub k1: f64,
    pub k2: f64,
    pub width: usize,
    pub height: usize,
}

impl Intrinsics {
    /// Pixel of a point in the camera frame (None behind the camera).
    pub fn project(&self, p: &Point3<f64>) -> Option<Vector2<f64>> {
        if p.z <= 1e-9 {
            return None;
        }
        let (x, y) = self.distort(p.x / p.z, p.y / p.z);
        Some(Vector2::new(self.fx * x + self.cx, self.fy * y + self.cy))
    }

    /// Pinhole pixel of normalised coordinates (no distortion).
    pub fn to_pixel(&self, x: f64, y: f64) -> Vector2<f64> {
        Vector2::new(self.fx * x + self.cx, self.fy * y + self.cy)
    }

    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        if self.k1 == 0.0 && self.k2 == 0.0 {
            return (x, y);
        }
        let r2 = x * x + y * y;
        let s = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        (x * s, y * s)
    }

    /// Normalised, undistorted coordinates of a pixel (fixed-point iteration).
    pub fn normalise(&self, u: f64, v: f64) -> (f64, f64) {
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        if self.k1 == 0.0 && self.k2 == 0.0 {
            return (xd, yd);
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let r2 = x * x + y * y;
            let s = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
            x = xd / s;
            y = yd / s;
        }
        (x, y)
    }

    /// A pixel moved to where an ideal pinhole camera would have seen it.
    pub fn undistort_pixel(&self, u: f64, v: f64) -> Vector2<f64> {
        let (x, y) = self.normalise(u, v);
        self.to_pixel(x, y)
    }

    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    pub fn hfov_rad(&self) -> f64 {
        2.0 * ((self.width as f64 / 2.0) / self.fx).atan()
    }
}

/// What the camera makes of its configuration.
pub trait CameraModel {
    /// The pinhole intrinsics, from the calibration or from the field of view.
    fn intrinsics(&self) -> Intrinsics;
    /// The tag's placement on the pallet face.
    fn tag_placement(&self) -> TagPlacement;
}

impl CameraModel for CameraConfig {
    fn intrinsics(&self) -> Intrinsics {
        let w = f64::from(self.width_px);
        let h = f64::from(self.height_px);
        let f = (w / 2.0) / (self.hfov_deg.to_radians() / 2.0).tan();
        Intrinsics {
            fx: self.fx_px.unwrap_or(f),
            fy: self.fy_px.or(self.fx_px).unwrap_or(f),
            cx: self.cx_px.unwrap_or((w - 1.0) / 2.0),
            cy: self.cy_px.unwrap_or((h - 1.0) / 2.0),
            k1: self.k1,
            k2: self.k2,
            width: self.width_px as usize,
            height: self.height_px as usize,
        }
    }

    fn tag_placement(&self) -> TagPlacement {
        TagPlacement {
            size_m: self.tag_size_m,
            offset_y_m: self.tag_offset_y_m,
            offset_z_m: self.tag_offset_z_m,
        }
    }
}

/// Where the tag sits on the pallet face (the tag's centre in the pallet frame
/// is (-PLATE_GAP_M, offset_y_m, offset_z_m)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagPlacement {
    /// Edge of the black border.
    pub size_m: f64,
    pub offset_y_m: f64,
    pub offset_z_m: f64,
}

/// The tag plate stands this far in front of the face.
pub const PLATE_GAP_M: f64 = 0.002;

/// A pallet configuration (x_g, y_g, theta_g, z_g) in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PalletPose {
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    pub z_m: f64,
}

impl PalletPose {
    pub fn new(x_m: f64, y_m: f64, theta_rad: f64, z_m: f64) -> Self {
        Self {
            x_m,
            y_m,
            theta_rad,
            z_m,
        }
    }

    /// T_WP.
    pub fn iso(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.x_m, self.y_m, self.z_m),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.theta_rad),
        )
    }
}

impl TagPlacement {
    /// The tag centre in the pallet frame.
    pub fn centre(&self) -> Point3<f64> {
        Point3::new(-PLATE_GAP_M, self.offset_y_m, self.offset_z_m)
    }

    /// A point of the tag plane given in tag units (u right, v down, metres from
    /// the centre), in the pallet frame.
    pub fn point(&self, u: f64, v: f64) -> Point3<f64> {
        let c = self.centre();
        Point3::new(c.x, c.y - u, c.z - v)
    }

    /// The outer corners of the black border in the pallet frame, in the order
    /// top-left, top-right, bottom-right, bottom-left (as read from the front).
    pub fn corners(&self) -> [Point3<f64>; 4] {
        let h = self.size_m / 2.0;
        [
            self.point(-h, -h),
            self.point(h, -h),
            self.point(h, h),
            self.point(-h, h),
        ]
    }
}

/// T_BC: the camera in the body frame; `lift_m` is the fork height when the
/// camera rides on the carriage (else 0).
pub fn camera_in_body(mount: &CameraMount, lift_m: f64) -> Isometry3<f64> {
    // Camera axes in the body frame at zero angles: x_C = -y_B, y_C = -z_B, z_C = x_B.
    let base = Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
    ));
    let r = Rotation3::from_axis_angle(&Vector3::z_axis(), mount.yaw_rad)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), mount.pitch_rad)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), mount.roll_rad)
        * base;
    Isometry3::from_parts(
        Translation3::new(mount.x_m, mount.y_m, mount.z_m + lift_m),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// T_WB of a planar vehicle pose.
pub fn body_in_world(pose: &Pose2) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(pose.x, pose.y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pose.theta),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_level_camera_looks_along_the_body_x_axis() {
        let t = camera_in_body(&CameraMount::default(), 0.0);
        let z = t.rotation * Vector3::z();
        let x = t.rotation * Vector3::x();
        let y = t.rotation * Vector3::y();
        assert!((z - Vector3::x()).norm() < 1e-12);
        assert!((x + Vector3::y()).norm() < 1e-12);
        assert!((y + Vector3::z()).norm() < 1e-12);
        let down = camera_in_body(
            &CameraMount {
                pitch_rad: 0.2,
                ..Default::default()
            },
            0.0,
        );
        assert!(
            (down.rotation * Vector3::z()).z < -0.19,
            "positive pitch looks down"
        );
    }

    #[test]
    fn distortion_round_trips() {
        let k = Intrinsics {
            fx: 600.0,
            fy: 600.0,
            cx: 320.0,
            cy: 240.0,
            k1: -0.2,
            k2: 0.05,
            width: 640,
            height: 480,
        };
        let p = k.project(&Point3::new(0.3, -0.2, 1.0)).unwrap();
        let (x, y) = k.normalise(p.x, p.y);
        assert!((x - 0.3).abs() < 1e-9 && (y + 0.2).abs() < 1e-9);
    }

    #[test]
    fn tag_corners_read_upright_from_the_front() {
        let t = TagPlacement {
            size_m: 0.2,
            offset_y_m: 0.0,
            offset_z_m: 0.5,
        };
        let [tl, tr, br, bl] = t.corners();
        // Seen from the front (looking along +x_P), right is -y_P, up is +z_P.
        assert!(tl.y > tr.y && tl.z > bl.z && br.y < bl.y && (tl.z - bl.z - 0.2).abs() < 1e-12);
    }
}
