//! Sub-pixel points on the edges of a decoded tag: the four outer edges of its
//! black border and every boundary between black and white cells inside it
//! (the decoded id gives the whole pattern, so every edge is known).
//!
//! Each point comes from the area under the edge, not from a gradient peak or a
//! half-level crossing: across a window that holds the whole blurred edge and
//! nothing but one black and one white cell, the summed darkness
//! (W - I) / (W - B) is exactly the dark area, so the edge position follows
//! without bias at any sub-pixel phase, slope or symmetric blur. (Interpolating
//! a half-level crossing is biased by up to 0.08 px with the phase, and that
//! bias is coherent along an edge that runs along the pixel grid: enough to
//! tilt a far tag by degrees.) B and W are measured half a cell either side of
//! the outer edges; their spread gives the noise figure.

use crate::tag36h11::{Bitmap, TOTAL_CELLS};
use nalgebra::{Matrix3, Vector2, Vector3};

/// A straight boundary between black and white cells, in cell coordinates
/// (0..10 across the printed tag, x right, y down), with the dark side on the
/// right of a -> b (image coordinates, y down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Run {
    pub a: Vector2<f64>,
    pub b: Vector2<f64>,
}

/// The outer edges of the black border: top, right, bottom, left (corner i to i + 1).
pub const OUTER: [Run; 4] = [
    Run {
        a: Vector2::new(1.0, 1.0),
        b: Vector2::new(9.0, 1.0),
    },
    Run {
        a: Vector2::new(9.0, 1.0),
        b: Vector2::new(9.0, 9.0),
    },
    Run {
        a: Vector2::new(9.0, 9.0),
        b: Vector2::new(1.0, 9.0),
    },
    Run {
        a: Vector2::new(1.0, 9.0),
        b: Vector2::new(1.0, 1.0),
    },
];

/// Every black/white boundary of a tag: the four outer edges first, then the
/// inner ones, each as long as the cells on both sides stay the same.
pub fn runs(bitmap: &Bitmap) -> Vec<Run> {
    let mut out = OUTER.to_vec();
    let white = |r: usize, c: usize| bitmap[r][c];
    for horizontal in [true, false] {
        for g in 2..TOTAL_CELLS - 1 {
            // Units 1..=8 of grid line g lie along the black border's span; 9 ends a run.
            let mut open: Option<(usize, (bool, bool))> = None;
            for c in 1..TOTAL_CELLS {
                let sides = (c < TOTAL_CELLS - 1)
                    .then(|| {
                        if horizontal {
                            (white(g - 1, c), white(g, c))
                        } else {
                            (white(c, g - 1), white(c, g))
                        }
                    })
                    .filter(|(x, y)| x != y);
                if let Some((start, cur)) = open {
                    if sides == Some(cur) {
                        continue;
                    }
                    out.push(run(horizontal, g, start, c, cur.0));
                    open = None;
                }
                if let Some(s) = sides {
                    open = Some((c, s));
                }
            }
        }
    }
    out
}

/// A run on grid line g from unit `start` to `end` (exclusive). Dark on the
/// right of a -> b: a horizontal run goes +x with the right side below, a
/// vertical one goes +y with the right side to the left; so a run whose
/// "before" cell (above / left) is white is reversed for horizontal runs.
fn run(horizontal: bool, g: usize, start: usize, end: usize, before_white: bool) -> Run {
    let (g, s, e) = (g as f64, start as f64, end as f64);
    let (a, b) = if horizontal {
        (Vector2::new(s, g), Vector2::new(e, g))
    } else {
        (Vector2::new(g, s), Vector2::new(g, e))
    };
    // Horizontal, +x: right side = below (the "after" cell). Dark below <=> before is white.
    // Vertical, +y: right side = left (the "before" cell). Dark left <=> before is black.
    let forward = if horizontal {
        before_white
    } else {
        !before_white
    };
    if forward {
        Run { a, b }
    } else {
        Run { a: b, b: a }
    }
}

/// Measured points of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunPoints {
    pub run: Run,
    pub points: Vec<Vector2<f64>>,
    /// Columns (or rows) tried.
    pub tried: usize,
}

/// All measured edges of one tag.
#[derive(Debug, Clone, PartialEq)]
pub struct TagEdges {
    /// The outer edges first (see [`OUTER`]).
    pub runs: Vec<RunPoints>,
    pub black: f64,
    pub white: f64,
    /// Robust standard deviation of the grey levels either side of the outer edges.
    pub noise: f64,
    /// Border corners (TL, TR, BR, BL) where the fitted outer edges meet.
    pub corners: [Vector2<f64>; 4],
}

impl TagEdges {
    /// Image noise over tag contrast.
    pub fn noise_ratio(&self) -> f64 {
        self.noise / (self.white - self.black).max(1.0)
    }

    /// Share of the tried columns / rows that gave a point, on the worst outer edge.
    pub fn coverage(&self) -> f64 {
        self.runs[..4]
            .iter()
            .map(|e| {
                if e.tried == 0 {
                    0.0
                } else {
                    e.points.len() as f64 / e.tried as f64
                }
            })
            .fold(1.0, f64::min)
    }

    pub fn point_count(&self) -> usize {
        self.runs.iter().map(|r| r.points.len()).sum()
    }
}

/// A line through `p` with unit direction `d`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    pub p: Vector2<f64>,
    pub d: Vector2<f64>,
}

/// Total least squares line of points (None for fewer than two).
pub fn fit_line(points: &[Vector2<f64>]) -> Option<Line> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let m = points.iter().sum::<Vector2<f64>>() / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let q = p - m;
        sxx += q.x * q.x;
        sxy += q.x * q.y;
        syy += q.y * q.y;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    Some(Line {
        p: m,
        d: Vector2::new(angle.cos(), angle.sin()),
    })
}

fn intersect(a: &Line, b: &Line) -> Option<Vector2<f64>> {
    let det = a.d.x * b.d.y - a.d.y * b.d.x;
    if det.abs() < 1e-9 {
        return None;
    }
    let w = b.p - a.p;
    let t = (w.x * b.d.y - w.y * b.d.x) / det;
    Some(a.p + a.d * t)
}

/// Corners where adjacent lines of the four outer edges meet (TL, TR, BR, BL).
fn corners_of(lines: &[Line; 4]) -> Option<[Vector2<f64>; 4]> {
    let mut c = [Vector2::zeros(); 4];
    for (i, corner) in c.iter_mut().enumerate() {
        // Corner i joins edge i - 1 (ending there) and edge i (starting there).
        *corner = intersect(&lines[(i + 3) % 4], &lines[i])?;
    }
    Some(c)
}

/// Homography from cell coordinates to pixels through the border corners.
fn cell_homography(corners: &[Vector2<f64>; 4]) -> Option<Matrix3<f64>> {
    let cells = [OUTER[0].a, OUTER[1].a, OUTER[2].a, OUTER[3].a];
    crate::pose::homography(&cells, corners)
}

fn apply(h: &Matrix3<f64>, p: &Vector2<f64>) -> Vector2<f64> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    Vector2::new(q.x / q.z, q.y / q.z)
}

/// A grey image borrowed from a frame.
#[derive(Clone, Copy)]
pub struct Gray<'a> {
    pub pixels: &'a [u8],
    pub width: usize,
    pub height: usize,
}

impl Gray<'_> {
    #[inline]
    fn at(&self, x: i64, y: i64) -> Option<f64> {
        (x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height)
            .then(|| f64::from(self.pixels[y as usize * self.width + x as usize]))
    }

    /// Bilinear sample (pixel centres at integers).
    pub fn sample(&self, x: f64, y: f64) -> Option<f64> {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let a = self.at(x0, y0)?;
        let b = self.at(x0 + 1, y0)?;
        let c = self.at(x0, y0 + 1)?;
        let d = self.at(x0 + 1, y0 + 1)?;
        Some(a * (1.0 - fx) * (1.0 - fy) + b * fx * (1.0 - fy) + c * (1.0 - fx) * fy + d * fx * fy)
    }
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    Some(v[v.len() / 2])
}

/// Median absolute deviation scaled to a Gaussian sigma.
fn mad_sigma(v: &[f64], m: f64) -> f64 {
    let mut d: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
    1.4826 * median(&mut d).unwrap_or(0.0)
}

/// Levels either side of the outer edges: (black, white, noise).
fn levels(img: &Gray, corners: &[Vector2<f64>; 4], h: &Matrix3<f64>) -> Option<(f64, f64, f64)> {
    let (mut blacks, mut whites) = (Vec::new(), Vec::new());
    for (k, r) in OUTER.iter().enumerate() {
        let len = (corners[(k + 1) % 4] - corners[k]).norm();
        let steps = (len as usize).max(8);
        let d = r.b - r.a;
        let n_in = Vector2::new(-d.y, d.x) / d.norm();
        for s in 0..=steps {
            let t = 0.15 + 0.7 * s as f64 / steps as f64;
            let p = r.a + d * t;
            let inside = apply(h, &(p + n_in * 0.5));
            let outside = apply(h, &(p - n_in * 0.5));
            if let Some(v) = img.sample(inside.x, inside.y) {
                blacks.push(v);
            }
            if let Some(v) = img.sample(outside.x, outside.y) {
                whites.push(v);
            }
        }
    }
    let black = median(&mut blacks.clone())?;
    let white = median(&mut whites.clone())?;
    let noise =
        ((mad_sigma(&blacks, black).powi(2) + mad_sigma(&whites, white).powi(2)) / 2.0).sqrt();
    Some((black, white, noise))
}

/// Measure the edges of a tag with pattern `bitmap` whose border corners are
/// roughly at `corners` (TL, TR, BR, BL, pixels). None when the tag is too
/// small for windows that hold one edge only (cells under about 3 px).
pub fn measure(img: &Gray, corners: &[Vector2<f64>; 4], bitmap: &Bitmap) -> Option<TagEdges> {
    let mut corners = *corners;
    let mut h = cell_homography(&corners)?;
    let (black, white, noise) = levels(img, &corners, &h)?;
    if white - black < 10.0 {
        return None;
    }
    // Two passes on the outer edges: each re-centres the windows on the last fit.
    for _ in 0..2 {
        let mut lines = [Line {
            p: Vector2::zeros(),
            d: Vector2::x(),
        }; 4];
        for (k, r) in OUTER.iter().enumerate() {
            let pts = measure_run(img, &h, r, black, white);
            lines[k] = fit_line(&pts.points)?;
        }
        corners = corners_of(&lines)?;
        h = cell_homography(&corners)?;
    }
    let all = runs(bitmap);
    let measured: Vec<RunPoints> = all
        .iter()
        .map(|r| measure_run(img, &h, r, black, white))
        .collect();
    Some(TagEdges {
        runs: measured,
        black,
        white,
        noise,
        corners,
    })
}

/// Points along one run (the windows need cells of about 3 px or more).
fn measure_run(img: &Gray, h: &Matrix3<f64>, run: &Run, black: f64, white: f64) -> RunPoints {
    let mut out = RunPoints {
        run: *run,
        points: Vec::new(),
        tried: 0,
    };
    let a = apply(h, &run.a);
    let b = apply(h, &run.b);
    let ab = b - a;
    let len = ab.norm();
    if len < 2.0 {
        return out;
    }
    let d = ab / len;
    let n_in = Vector2::new(-d.y, d.x);
    let horizontal = d.x.abs() >= d.y.abs();
    let slope = if horizontal { d.y / d.x } else { d.x / d.y };
    // One cell across the run, measured along the scan's cross axis.
    let rd = run.b - run.a;
    let rn = Vector2::new(-rd.y, rd.x) / rd.norm();
    let mid = (run.a + run.b) / 2.0;
    let across = apply(h, &(mid + rn * 0.5)) - apply(h, &(mid - rn * 0.5));
    let cell_cross = if horizontal {
        across.y.abs()
    } else {
        across.x.abs()
    };
    // The perpendicular cell edges' slope against the scan axis (their cotangent).
    let cot = if horizontal {
        (across.x / across.y).abs()
    } else {
        (across.y / across.x).abs()
    };
    // Fractional pixels reach this far from the edge across the scan.
    let frac = 0.5 + 0.5 * slope.abs();
    let half = (cell_cross / 2.0).min(cell_cross - frac - 1.0);
    if half.is_nan() || half < frac {
        return out;
    }
    // Keep the pixel strips clear of the cell edges that end the run.
    let margin = 1.0 + (half + 1.0) * cot + 0.25;
    let (along_a, along_b) = if horizontal { (a.x, b.x) } else { (a.y, b.y) };
    let (lo, hi) = if along_a < along_b {
        (along_a, along_b)
    } else {
        (along_b, along_a)
    };
    let (start, end) = ((lo + margin).ceil() as i64, (hi - margin).floor() as i64);
    // Which way the dark side lies on the cross axis (+1: towards larger coordinates).
    let dark_sign = if horizontal {
        n_in.y.signum()
    } else {
        n_in.x.signum()
    };
    let inv = 1.0 / (white - black);
    for q in start..=end {
        out.tried += 1;
        // The edge's cross coordinate at the column / row centre.
        let f = (q as f64 - along_a) / (along_b - along_a);
        let c = if horizontal {
            a.y + f * ab.y
        } else {
            a.x + f * ab.x
        };
        let (r0, r1) = ((c - half).round() as i64, (c + half).round() as i64);
        let mut dark = 0.0;
        let mut ok = true;
        for r in r0..=r1 {
            let v = if horizontal {
                img.at(q, r)
            } else {
                img.at(r, q)
            };
            match v {
                Some(v) => dark += (white - v) * inv,
                None => {
                    ok = false;
                    break;
                }
            }
        }
        if !ok {
            continue;
        }
        let edge = if dark_sign > 0.0 {
            r1 as f64 + 0.5 - dark
        } else {
            r0 as f64 - 0.5 + dark
        };
        // The whole ramp must lie inside the window.
        if edge - (r0 as f64 - 0.5) < frac || (r1 as f64 + 0.5) - edge < frac {
            continue;
        }
        out.points.push(if horizontal {
            Vector2::new(q as f64, edge)
        } else {
            Vector2::new(edge, q as f64)
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tag under an affine map, box-filtered by dense integration.
    fn tag_image(
        w: usize,
        h: usize,
        bitmap: &Bitmap,
        origin: Vector2<f64>,
        ex: Vector2<f64>,
        ey: Vector2<f64>,
    ) -> Vec<u8> {
        let inv = nalgebra::Matrix2::from_columns(&[ex, ey])
            .try_inverse()
            .unwrap();
        let mut img = vec![0u8; w * h];
        let grey = |p: Vector2<f64>| {
            let c = inv * (p - origin);
            let inside = (0.0..10.0).contains(&c.x) && (0.0..10.0).contains(&c.y);
            if !inside {
                120.0
            } else if bitmap[c.y as usize][c.x as usize] {
                220.0
            } else {
                30.0
            }
        };
        let n = 24;
        for y in 0..h {
            for x in 0..w {
                let at = |dx: f64, dy: f64| grey(Vector2::new(x as f64 + dx, y as f64 + dy));
                // Flat where the corners and the centre agree (cells are 9 px wide).
                let probes = [
                    at(0.0, 0.0),
                    at(-0.5, -0.5),
                    at(0.5, -0.5),
                    at(0.5, 0.5),
                    at(-0.5, 0.5),
                ];
                if probes.iter().all(|&g| g == probes[0]) {
                    img[y * w + x] = probes[0] as u8;
                    continue;
                }
                let mut s = 0.0;
                for k in 0..n * n {
                    s += at(
                        ((k % n) as f64 + 0.5) / n as f64 - 0.5,
                        ((k / n) as f64 + 0.5) / n as f64 - 0.5,
                    );
                }
                img[y * w + x] = (s / (n * n) as f64).round() as u8;
            }
        }
        img
    }

    #[test]
    fn runs_cover_every_boundary_with_the_dark_side_on_the_right() {
        let b = crate::tag36h11::bitmap(5).unwrap();
        let all = runs(&b);
        let mut units = 0;
        for r in &all[4..] {
            let d = r.b - r.a;
            let n = Vector2::new(-d.y, d.x) / d.norm();
            let mid = (r.a + r.b) / 2.0;
            let right = mid + n * 0.5;
            let left = mid - n * 0.5;
            assert!(
                !b[right.y as usize][right.x as usize],
                "dark on the right of {r:?}"
            );
            assert!(
                b[left.y as usize][left.x as usize],
                "white on the left of {r:?}"
            );
            units += d.norm() as usize;
        }
        let mut expected = 0;
        for g in 2..9 {
            for c in 1..9 {
                expected += (b[g - 1][c] != b[g][c]) as usize + (b[c][g - 1] != b[c][g]) as usize;
            }
        }
        assert_eq!(units, expected);
    }

    #[test]
    fn edges_of_a_rotated_tag_are_found_to_a_few_hundredths_of_a_pixel() {
        let (w, h) = (140, 140);
        let bitmap = crate::tag36h11::bitmap(5).unwrap();
        let (s, c) = 0.07f64.sin_cos();
        let cell = 9.3;
        let ex = Vector2::new(c, s) * cell;
        let ey = Vector2::new(-s, c) * cell;
        let origin = Vector2::new(70.3, 69.8) - (ex + ey) * 5.0;
        let img = tag_image(w, h, &bitmap, origin, ex, ey);
        let gray = Gray {
            pixels: &img,
            width: w,
            height: h,
        };
        let at = |p: Vector2<f64>| origin + ex * p.x + ey * p.y;
        let truth = [OUTER[0].a, OUTER[1].a, OUTER[2].a, OUTER[3].a].map(at);
        let rough = truth.map(|p| p + Vector2::new(0.6, -0.4));
        let e = measure(&gray, &rough, &bitmap).unwrap();
        for i in 0..4 {
            assert!(
                (e.corners[i] - truth[i]).norm() < 0.03,
                "corner {i}: {:?} vs {:?}",
                e.corners[i],
                truth[i]
            );
        }
        let mut worst: f64 = 0.0;
        for r in &e.runs {
            let (a, b) = (at(r.run.a), at(r.run.b));
            let d = (b - a).normalize();
            for p in &r.points {
                let q = p - a;
                worst = worst.max((d.x * q.y - d.y * q.x).abs());
            }
        }
        assert!(worst < 0.03, "an edge point is {worst} px off its edge");
        assert!(e.point_count() > 4 * 60, "{} points", e.point_count());
        assert!(e.coverage() > 0.9);
        assert!(e.noise_ratio() < 0.02);
    }
}
