//! The tag's pose from its measured border edges.
//!
//! A homography of the four corners, decomposed with the intrinsics, gives a
//! first 6-DOF pose. The tag hangs on a vertical pallet face and the camera's
//! mounting is known, so the pose that is reported has 4 degrees of freedom:
//! the tag centre (x, y, z) in the carriage frame (the body frame with the fork
//! down) and the face's heading psi. It is fitted by Levenberg-Marquardt to
//! every edge point (distance to the projected border edge), from the first
//! pose and from its mirror about the line of sight (the planar-pose ambiguity,
//! weak for a small, far tag), keeping the better fit. The residuals give the
//! noise, and the noise and the Jacobian give the covariance: the quality
//! figure rests on what the image supports, not on a guess.

use crate::edges::TagEdges;
use crate::geometry::Intrinsics;
use nalgebra::{
    Isometry3, Matrix3, Matrix4, Rotation3, SMatrix, SVector, Vector2, Vector3, Vector4,
};

/// Homography from tag-plane coordinates to pixels (4 points, DLT with h33 = 1).
pub fn homography(obj: &[Vector2<f64>; 4], img: &[Vector2<f64>; 4]) -> Option<Matrix3<f64>> {
    let mut a = SMatrix::<f64, 8, 8>::zeros();
    let mut b = SVector::<f64, 8>::zeros();
    for i in 0..4 {
        let (x, y) = (obj[i].x, obj[i].y);
        let (u, v) = (img[i].x, img[i].y);
        let r = 2 * i;
        a.row_mut(r)
            .copy_from_slice(&[x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y]);
        a.row_mut(r + 1)
            .copy_from_slice(&[0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y]);
        b[r] = u;
        b[r + 1] = v;
    }
    let h = a.lu().solve(&b)?;
    Some(Matrix3::new(
        h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0,
    ))
}

/// Camera-from-tag rotation and translation of a plane-to-image homography.
pub fn decompose(h: &Matrix3<f64>, k: &Intrinsics) -> Option<(Rotation3<f64>, Vector3<f64>)> {
    let m = k.matrix().try_inverse()? * h;
    let (m1, m2, m3) = (
        m.column(0).into_owned(),
        m.column(1).into_owned(),
        m.column(2).into_owned(),
    );
    let mut s = 2.0 / (m1.norm() + m2.norm());
    if m3.z * s < 0.0 {
        s = -s; // the tag is in front of the camera
    }
    let r1 = m1 * s;
    let r2 = m2 * s;
    let r3 = r1.cross(&r2);
    let approx = Matrix3::from_columns(&[r1, r2, r3]);
    let svd = approx.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        r = -r;
    }
    Some((Rotation3::from_matrix_unchecked(r), m3 * s))
}

/// The fitted 4-DOF tag pose in the carriage frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UprightFit {
    /// Tag centre.
    pub centre: Vector3<f64>,
    /// Heading of the face normal into the face (the pallet's theta in this frame).
    pub psi: f64,
    /// Covariance of (x, y, z, psi).
    pub cov: Matrix4<f64>,
    pub rms_px: f64,
    pub inliers: usize,
    pub points: usize,
    /// Cost of the other (mirrored) solution over the chosen one's, and its
    /// heading: a ratio near 1 with a different heading is an ambiguous pose.
    pub mirror_ratio: f64,
    pub mirror_psi: f64,
}

/// A solution, its cost and J^T J.
type Solution = (Vector4<f64>, f64, Matrix4<f64>);

/// The residual floor: a fit never claims edges better than this (px).
const SIGMA_FLOOR_PX: f64 = 0.02;

struct Problem<'a> {
    k: &'a Intrinsics,
    cb: Isometry3<f64>,
    /// Model edges on the tag plane (u right, v down, metres from the centre).
    lines: Vec<(Vector2<f64>, Vector2<f64>)>,
    /// Undistorted edge points, with the model edge they belong to.
    points: Vec<(usize, Vector2<f64>)>,
}

impl Problem<'_> {
    fn project(&self, p: &Vector4<f64>, uv: &Vector2<f64>) -> Option<Vector2<f64>> {
        let (s, c) = p[3].sin_cos();
        // Tag axes in the carriage frame: u = -y_P = (sin, -cos, 0), v = -z.
        let pb = Vector3::new(p[0] + uv.x * s, p[1] - uv.x * c, p[2] - uv.y);
        let pc = self.cb * nalgebra::Point3::from(pb);
        if pc.z < 0.05 {
            return None;
        }
        Some(self.k.to_pixel(pc.x / pc.z, pc.y / pc.z))
    }

    fn residuals(&self, p: &Vector4<f64>, out: &mut Vec<f64>) -> bool {
        out.clear();
        let mut image_lines = Vec::with_capacity(self.lines.len());
        for (a, b) in &self.lines {
            let (Some(a), Some(b)) = (self.project(p, a), self.project(p, b)) else {
                return false;
            };
            image_lines.push((a, (b - a).normalize()));
        }
        for (k, m) in &self.points {
            let (a, d) = image_lines[*k];
            let w = m - a;
            out.push(d.x * w.y - d.y * w.x);
        }
        true
    }

    fn cost(&self, p: &Vector4<f64>, buf: &mut Vec<f64>) -> f64 {
        if self.residuals(p, buf) {
            buf.iter().map(|r| r * r).sum()
        } else {
            f64::INFINITY
        }
    }

    /// Levenberg-Marquardt from `p`; returns the solution, its cost and J^T J.
    fn solve(&self, mut p: Vector4<f64>) -> Option<Solution> {
        let mut r = Vec::new();
        let mut r2 = Vec::new();
        let mut cost = self.cost(&p, &mut r);
        if !cost.is_finite() {
            return None;
        }
        let mut lambda = 1e-3;
        let steps = [1e-6, 1e-6, 1e-6, 1e-6];
        let n = self.points.len();
        let mut jac = vec![[0.0; 4]; n];
        let mut jtj = Matrix4::zeros();
        for _ in 0..50 {
            self.residuals(&p, &mut r);
            for (j, h) in steps.iter().enumerate() {
                let mut q = p;
                q[j] += h;
                if !self.residuals(&q, &mut r2) {
                    return None;
                }
                for i in 0..n {
                    jac[i][j] = (r2[i] - r[i]) / h;
                }
            }
            jtj = Matrix4::zeros();
            let mut jtr = Vector4::zeros();
            for i in 0..n {
                let g = Vector4::from(jac[i]);
                jtj += g * g.transpose();
                jtr += g * r[i];
            }
            let mut improved = false;
            for _ in 0..10 {
                let mut a = jtj;
                for d in 0..4 {
                    a[(d, d)] *= 1.0 + lambda;
                }
                let Some(delta) = a.lu().solve(&(-jtr)) else {
                    lambda *= 10.0;
                    continue;
                };
                let q = p + delta;
                let c = self.cost(&q, &mut r2);
                if c < cost {
                    let small = delta.fixed_rows::<3>(0).norm() < 1e-9 && delta[3].abs() < 1e-9;
                    p = q;
                    cost = c;
                    lambda = (lambda * 0.3).max(1e-9);
                    improved = !small;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        Some((p, cost, jtj))
    }
}

/// Fit the upright tag to its measured edges. `cb` is T_CB (carriage to
/// camera), `size_m` the black border's edge.
pub fn fit_upright(
    edges: &TagEdges,
    k: &Intrinsics,
    cb: &Isometry3<f64>,
    size_m: f64,
) -> Option<UprightFit> {
    let half = size_m / 2.0;
    let cell = size_m / crate::tag36h11::BORDER_CELLS as f64;
    let centre_cells = crate::tag36h11::TOTAL_CELLS as f64 / 2.0;
    let metric = |c: &Vector2<f64>| (c - Vector2::new(centre_cells, centre_cells)) * cell;
    let mut lines = Vec::new();
    let mut points = Vec::new();
    for r in &edges.runs {
        if r.points.is_empty() {
            continue;
        }
        for p in &r.points {
            points.push((lines.len(), k.undistort_pixel(p.x, p.y)));
        }
        lines.push((metric(&r.run.a), metric(&r.run.b)));
    }
    if points.len() < 12 {
        return None;
    }
    let corners = edges.corners.map(|c| k.undistort_pixel(c.x, c.y));
    let obj = [
        Vector2::new(-half, -half),
        Vector2::new(half, -half),
        Vector2::new(half, half),
        Vector2::new(-half, half),
    ];
    let h = homography(&obj, &corners)?;
    let (r_ct, t_ct) = decompose(&h, k)?;
    let bc = cb.inverse();
    let centre = bc * nalgebra::Point3::from(t_ct);
    let normal = bc.rotation * (r_ct * Vector3::z());
    let psi0 = normal.y.atan2(normal.x);
    let cam = bc.translation.vector;
    let bearing = (centre.y - cam.y).atan2(centre.x - cam.x);
    let mirror = 2.0 * bearing - psi0;

    let mut problem = Problem {
        k,
        cb: *cb,
        lines,
        points,
    };
    let start = |psi: f64| Vector4::new(centre.x, centre.y, centre.z, psi);
    // Both starts; the better fit, with the other one's cost ratio and heading.
    let solve_both = |pr: &Problem| -> Option<(Solution, f64, f64)> {
        let a = pr.solve(start(psi0));
        let b = pr.solve(start(mirror));
        match (a, b) {
            (Some(a), Some(b)) => {
                let (best, other) = if a.1 <= b.1 { (a, b) } else { (b, a) };
                let ratio = other.1 / best.1.max(1e-30);
                Some((best, ratio, other.0[3]))
            }
            (Some(a), None) | (None, Some(a)) => Some((a, f64::INFINITY, a.0[3])),
            (None, None) => None,
        }
    };
    let ((p, _, _), _, _) = solve_both(&problem)?;
    // One pass of outlier rejection (occluders, specks), then the final fit.
    let total = problem.points.len();
    let mut r = Vec::new();
    problem.residuals(&p, &mut r);
    let mut abs: Vec<f64> = r.iter().map(|x| x.abs()).collect();
    abs.sort_by(|a, b| a.total_cmp(b));
    let scale = 1.4826 * abs[abs.len() / 2];
    let limit = (3.5 * scale).max(0.1);
    let kept: Vec<_> = problem
        .points
        .iter()
        .zip(&r)
        .filter(|(_, r)| r.abs() <= limit)
        .map(|(p, _)| *p)
        .collect();
    if kept.len() < 12 {
        return None;
    }
    problem.points = kept;
    let ((p, cost, jtj), mirror_ratio, other_psi) = solve_both(&problem)?;
    let n = problem.points.len();
    let sigma2 = (cost / (n as f64 - 4.0)).max(SIGMA_FLOOR_PX * SIGMA_FLOOR_PX);
    let cov = jtj.try_inverse()? * sigma2;
    Some(UprightFit {
        centre: Vector3::new(p[0], p[1], p[2]),
        psi: shared::geometry::wrap(p[3]),
        cov,
        rms_px: (cost / n as f64).sqrt(),
        inliers: n,
        points: total,
        mirror_ratio,
        mirror_psi: shared::geometry::wrap(other_psi),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homography_decomposition_recovers_a_known_pose() {
        use crate::geometry::CameraModel;
        let k = crate::CameraConfig::default().intrinsics();
        let r = Rotation3::from_euler_angles(0.1, -0.4, 0.05);
        let t = Vector3::new(0.2, -0.1, 2.5);
        let h = 0.1;
        let obj = [
            Vector2::new(-h, -h),
            Vector2::new(h, -h),
            Vector2::new(h, h),
            Vector2::new(-h, h),
        ];
        let img = obj.map(|o| {
            k.project(&nalgebra::Point3::from(r * Vector3::new(o.x, o.y, 0.0) + t))
                .unwrap()
        });
        let hm = homography(&obj, &img).unwrap();
        let (r2, t2) = decompose(&hm, &k).unwrap();
        assert!((t2 - t).norm() < 1e-9, "{t2:?}");
        assert!((r2.matrix() - r.matrix()).norm() < 1e-9, "{r2:?} vs {r:?}");
    }
}
