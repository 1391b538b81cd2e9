//! The free-space distance to the via point: the attractive term of (16)
//! measured in the world the vehicle can drive in.
//!
//! (16) attracts through rho, the straight-line distance to the via point,
//! and repels through gamma_i. Where an obstacle stands on the straight way,
//! the two oppose and (16) has critical points in front of it: a saddle for
//! one disk, minima between overlapping ones and along walls. The world is
//! transformed instead: D(x, y) is the length of the shortest way from
//! (x, y) to the via point for the vehicle's disk, with the way's cost
//! raised near obstacles so that it keeps clearance where it can
//! ([`SOFT_BAND_M`]). D is the viscosity solution of the eikonal equation
//! |grad D| F = 1 with D = 0 at the via point, F = 0 where the disk (O_b, r)
//! would touch an obstacle. Such a D is a navigation function in the
//! numerical sense (Barraquand and Latombe's NF1, here with the fast
//! marching method so that its level sets are circles in the open rather
//! than octagons): it has no local minimum other than the via point, since
//! every point it is finite at lies on a way of decreasing D; it is infinite
//! exactly where no way exists (up to the grid); and where the straight way
//! is clear and away from obstacles it equals rho, so the law's reference
//! heading is (16)'s own bearing alpha = 0 there. Overlapping inflated disks
//! and the rows of disks that a wall gives the laser are simply a wall in
//! the grid: no notches, no row of minima.
//!
//! The grid covers the vehicle and the via point with [`PAD_M`] around them
//! (the laser's range: nothing farther is known); what lies beyond it is
//! taken as free. Its cells are [`CELL_M`], coarser for long legs so that a
//! grid has at most [`MAX_CELLS`] cells.

use super::avoidance::Obstacle;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Margin of the grid around the vehicle and the via point.
pub const PAD_M: f64 = 4.0;
/// Grid resolution.
pub const CELL_M: f64 = 0.1;
pub const MAX_CELLS: usize = 40_000;
/// Beyond r + r_i + margin, the cost of the way falls from 1 / F_MIN to 1
/// over this band: the way keeps this clearance where there is room.
pub const SOFT_BAND_M: f64 = 0.6;
pub const F_MIN: f64 = 0.3;
/// Inside the barrier's margin (between r + r_i and r + r_i + margin) the
/// way may pass, at this speed: a vehicle pushed there by noise still has a
/// way out.
pub const F_MARGIN: f64 = 0.05;

/// D over a grid.
#[derive(Debug, Clone)]
pub struct Geodesic {
    x0: f64,
    y0: f64,
    h: f64,
    nx: usize,
    ny: usize,
    d: Vec<f64>,
    goal: (f64, f64),
    /// What it was built from (to tell when it must be rebuilt).
    obstacles: Vec<Obstacle>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Item(f64, usize);
impl Eq for Item {}
impl PartialOrd for Item {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Item {
    // Min-heap on the distance.
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
}

impl Geodesic {
    /// D to `goal` over a grid that covers `pose` and `goal`; the disk of
    /// radius `radius_m` may not touch any obstacle, and keeps `margin_m`
    /// beyond where it can.
    pub fn build(
        goal: (f64, f64),
        pose: (f64, f64),
        obstacles: &[Obstacle],
        radius_m: f64,
        margin_m: f64,
    ) -> Self {
        let obstacles: Vec<Obstacle> = obstacles
            .iter()
            .filter(|o| super::finite(&[o.x_m, o.y_m, o.r_m]))
            .copied()
            .collect();
        let (xa, xb) = (goal.0.min(pose.0) - PAD_M, goal.0.max(pose.0) + PAD_M);
        let (ya, yb) = (goal.1.min(pose.1) - PAD_M, goal.1.max(pose.1) + PAD_M);
        let area = (xb - xa) * (yb - ya);
        let h = CELL_M.max((area / MAX_CELLS as f64).sqrt());
        let nx = (((xb - xa) / h).ceil() as usize + 1).max(2);
        let ny = (((yb - ya) / h).ceil() as usize + 1).max(2);
        let mut g = Self {
            x0: xa,
            y0: ya,
            h,
            nx,
            ny,
            d: vec![f64::INFINITY; nx * ny],
            goal,
            obstacles,
        };
        let speed = g.speeds(radius_m, margin_m);
        g.march(&speed);
        g
    }

    /// Is this grid still right for `goal`, `pose` and `obstacles`? (The same
    /// goal, the pose well inside, every obstacle within `tol_m` of one it
    /// was built with and none new.)
    pub fn fits(
        &self,
        goal: (f64, f64),
        pose: (f64, f64),
        obstacles: &[Obstacle],
        tol_m: f64,
    ) -> bool {
        let inside = pose.0 > self.x0 + 1.0
            && pose.1 > self.y0 + 1.0
            && pose.0 < self.x0 + (self.nx - 1) as f64 * self.h - 1.0
            && pose.1 < self.y0 + (self.ny - 1) as f64 * self.h - 1.0;
        let close = |a: &Obstacle, b: &Obstacle| {
            (a.x_m - b.x_m).hypot(a.y_m - b.y_m) + (a.r_m - b.r_m).abs() <= tol_m
        };
        let valid: Vec<&Obstacle> = obstacles
            .iter()
            .filter(|o| super::finite(&[o.x_m, o.y_m, o.r_m]))
            .collect();
        goal == self.goal
            && inside
            && valid.len() == self.obstacles.len()
            && valid
                .iter()
                .all(|o| self.obstacles.iter().any(|b| close(o, b)))
            && self
                .obstacles
                .iter()
                .all(|b| valid.iter().any(|o| close(o, b)))
    }

    fn center(&self, i: usize, j: usize) -> (f64, f64) {
        (self.x0 + i as f64 * self.h, self.y0 + j as f64 * self.h)
    }

    /// F per node: 0 where the disk touches an obstacle, F_MARGIN inside the
    /// barrier's margin, rising from F_MIN to 1 over the soft band.
    fn speeds(&self, radius_m: f64, margin_m: f64) -> Vec<f64> {
        let mut clear = vec![f64::INFINITY; self.nx * self.ny];
        let reach = margin_m + SOFT_BAND_M;
        for o in &self.obstacles {
            let rr = radius_m + o.r_m;
            let ext = rr + reach + self.h;
            let i0 = (((o.x_m - ext - self.x0) / self.h).floor().max(0.0)) as usize;
            let j0 = (((o.y_m - ext - self.y0) / self.h).floor().max(0.0)) as usize;
            let i1 = (((o.x_m + ext - self.x0) / self.h).ceil()).min((self.nx - 1) as f64);
            let j1 = (((o.y_m + ext - self.y0) / self.h).ceil()).min((self.ny - 1) as f64);
            if i1 < 0.0 || j1 < 0.0 {
                continue;
            }
            for j in j0..=(j1 as usize) {
                for i in i0..=(i1 as usize) {
                    let (x, y) = self.center(i, j);
                    let c = (x - o.x_m).hypot(y - o.y_m) - rr;
                    let k = j * self.nx + i;
                    clear[k] = clear[k].min(c);
                }
            }
        }
        clear
            .into_iter()
            .map(|c| {
                if c <= 0.0 {
                    0.0
                } else if c <= margin_m {
                    F_MARGIN
                } else {
                    F_MIN + (1.0 - F_MIN) * ((c - margin_m) / SOFT_BAND_M).min(1.0)
                }
            })
            .collect()
    }

    /// The fast marching method from the goal's cell.
    fn march(&mut self, speed: &[f64]) {
        let (nx, ny, h) = (self.nx, self.ny, self.h);
        let mut known = vec![false; nx * ny];
        let mut heap = BinaryHeap::new();
        let gi = ((self.goal.0 - self.x0) / h).floor();
        let gj = ((self.goal.1 - self.y0) / h).floor();
        if !(gi >= 0.0 && gj >= 0.0 && (gi as usize) < nx - 1 && (gj as usize) < ny - 1) {
            return;
        }
        let (gi, gj) = (gi as usize, gj as usize);
        for (i, j) in [(gi, gj), (gi + 1, gj), (gi, gj + 1), (gi + 1, gj + 1)] {
            let k = j * nx + i;
            if speed[k] > 0.0 {
                let (x, y) = self.center(i, j);
                let d = (x - self.goal.0).hypot(y - self.goal.1) / speed[k];
                self.d[k] = d;
                heap.push(Item(d, k));
            }
        }
        while let Some(Item(dk, k)) = heap.pop() {
            if known[k] || dk > self.d[k] {
                continue;
            }
            known[k] = true;
            let (i, j) = (k % nx, k / nx);
            let mut nbrs = [usize::MAX; 4];
            if i > 0 {
                nbrs[0] = k - 1;
            }
            if i + 1 < nx {
                nbrs[1] = k + 1;
            }
            if j > 0 {
                nbrs[2] = k - nx;
            }
            if j + 1 < ny {
                nbrs[3] = k + nx;
            }
            for &m in &nbrs {
                if m == usize::MAX || known[m] || speed[m] <= 0.0 {
                    continue;
                }
                let u = self.solve(m, speed[m], &known);
                if u < self.d[m] {
                    self.d[m] = u;
                    heap.push(Item(u, m));
                }
            }
        }
    }

    /// First-order upwind update of node m from its known neighbours.
    fn solve(&self, m: usize, f: f64, known: &[bool]) -> f64 {
        let (nx, ny) = (self.nx, self.ny);
        let (i, j) = (m % nx, m / nx);
        let val = |k: usize| if known[k] { self.d[k] } else { f64::INFINITY };
        let a = (if i > 0 { val(m - 1) } else { f64::INFINITY }).min(if i + 1 < nx {
            val(m + 1)
        } else {
            f64::INFINITY
        });
        let b = (if j > 0 { val(m - nx) } else { f64::INFINITY }).min(if j + 1 < ny {
            val(m + nx)
        } else {
            f64::INFINITY
        });
        let t = self.h / f;
        let (lo, hi) = (a.min(b), a.max(b));
        if !hi.is_finite() || hi - lo >= t {
            lo + t
        } else {
            0.5 * (lo + hi + (2.0 * t * t - (hi - lo) * (hi - lo)).sqrt())
        }
    }

    /// D at a point (bilinear between the nodes around it); infinite where
    /// no way leads (or outside the grid).
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        match self.patch(x, y) {
            Some((d, _, _)) => d,
            None => f64::INFINITY,
        }
    }

    /// (D, dD/dx, dD/dy) where the four nodes around (x, y) are reachable.
    fn patch(&self, x: f64, y: f64) -> Option<(f64, f64, f64)> {
        let fi = (x - self.x0) / self.h;
        let fj = (y - self.y0) / self.h;
        if !(fi >= 0.0 && fj >= 0.0) {
            return None;
        }
        let (i, j) = (fi.floor() as usize, fj.floor() as usize);
        if i + 1 >= self.nx || j + 1 >= self.ny {
            return None;
        }
        let (tx, ty) = (fi - i as f64, fj - j as f64);
        let k = j * self.nx + i;
        let (d00, d10, d01, d11) = (
            self.d[k],
            self.d[k + 1],
            self.d[k + self.nx],
            self.d[k + self.nx + 1],
        );
        if !super::finite(&[d00, d10, d01, d11]) {
            // At the edge of the reachable region: the nearest reachable node.
            let best = [
                (d00, tx.hypot(ty)),
                (d10, (1.0 - tx).hypot(ty)),
                (d01, tx.hypot(1.0 - ty)),
                (d11, (1.0 - tx).hypot(1.0 - ty)),
            ]
            .into_iter()
            .filter(|(d, _)| d.is_finite())
            .map(|(d, r)| d + r * self.h)
            .fold(f64::INFINITY, f64::min);
            return best.is_finite().then_some((best, f64::NAN, f64::NAN));
        }
        let d = d00 * (1.0 - tx) * (1.0 - ty)
            + d10 * tx * (1.0 - ty)
            + d01 * (1.0 - tx) * ty
            + d11 * tx * ty;
        let gx = ((d10 - d00) * (1.0 - ty) + (d11 - d01) * ty) / self.h;
        let gy = ((d01 - d00) * (1.0 - tx) + (d11 - d10) * tx) / self.h;
        Some((d, gx, gy))
    }

    /// The point `dist_m` down the way of steepest descent from (x, y)
    /// (5 cm steps; the via point if it is nearer). None where no way leads.
    pub fn lookahead(&self, x: f64, y: f64, dist_m: f64) -> Option<(f64, f64)> {
        let step = 0.05;
        let (mut px, mut py) = (x, y);
        let mut gone = 0.0;
        while gone < dist_m {
            if (px - self.goal.0).hypot(py - self.goal.1) <= step {
                return Some(self.goal);
            }
            let h = self.descent(px, py)?;
            px += step * h.cos();
            py += step * h.sin();
            gone += step;
        }
        Some((px, py))
    }

    /// The heading of steepest descent of D at (x, y): the bilinear gradient
    /// where it is well defined, else (on a ridge where two ways tie, at the
    /// edge of the reachable region) the direction to the lowest of the 8
    /// nodes around. None where no way leads.
    pub fn descent(&self, x: f64, y: f64) -> Option<f64> {
        let (d, gx, gy) = self.patch(x, y)?;
        let n = gx.hypot(gy);
        if n.is_finite() && n > 0.3 {
            return Some((-gy).atan2(-gx));
        }
        // Lowest neighbour of the nearest node.
        let i = ((x - self.x0) / self.h).round() as i64;
        let j = ((y - self.y0) / self.h).round() as i64;
        let mut best = (d, None);
        for dj in -1..=1i64 {
            for di in -1..=1i64 {
                let (a, b) = (i + di, j + dj);
                if (di, dj) == (0, 0)
                    || a < 0
                    || b < 0
                    || a >= self.nx as i64
                    || b >= self.ny as i64
                {
                    continue;
                }
                let v = self.d[b as usize * self.nx + a as usize];
                if v < best.0 {
                    let (cx, cy) = self.center(a as usize, b as usize);
                    best = (v, Some((cy - y).atan2(cx - x)));
                }
            }
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disk(x: f64, y: f64, r: f64) -> Obstacle {
        Obstacle {
            x_m: x,
            y_m: y,
            r_m: r,
        }
    }

    /// In the open D is the straight-line distance (within the first-order
    /// scheme's error) and its descent is the bearing to the goal.
    #[test]
    fn in_the_open_d_is_the_distance() {
        let g = Geodesic::build((8.0, 0.5), (0.0, 0.0), &[], 0.9, 0.1);
        for &(x, y) in &[(0.0f64, 0.0f64), (3.0, -2.0), (6.0, 3.0), (10.0, 0.4)] {
            let rho = (8.0f64 - x).hypot(0.5 - y);
            let d = g.distance(x, y);
            assert!(
                (d - rho).abs() < 0.03 * rho + 0.05,
                "{d} vs {rho} at {x},{y}"
            );
            let h = g.descent(x, y).unwrap();
            let bearing = (0.5 - y).atan2(8.0 - x);
            assert!(
                shared::geometry::wrap(h - bearing).abs() < 0.05,
                "{h} vs {bearing}"
            );
        }
    }

    /// Behind a disk on the way D is the way round (longer than rho), the
    /// descent in front of it points past it, and inside it D is infinite.
    #[test]
    fn a_disk_on_the_way_is_gone_round() {
        let obs = [disk(4.0, 0.0, 0.5)];
        let g = Geodesic::build((8.0, 0.0), (0.0, 0.0), &obs, 0.9, 0.1);
        assert!(g.distance(4.0, 0.0).is_infinite());
        assert!(g.distance(4.0, 1.2).is_infinite(), "within r + r_i");
        assert!(
            g.distance(4.0, 1.45).is_finite(),
            "in the barrier's margin: slow, not walled"
        );
        assert!(g.distance(0.0, 0.0) > 8.3);
        // Just in front, off the axis: the descent turns away from the disk.
        let h = g.descent(2.0, 0.2).unwrap();
        assert!(h > 0.3, "{h}");
        let h = g.descent(2.0, -0.2).unwrap();
        assert!(h < -0.3, "{h}");
        // On the axis one side is taken, not neither.
        let h = g.descent(2.0, 0.0).unwrap();
        assert!(h.abs() > 0.3, "{h}");
    }

    /// No way: D is infinite at the vehicle; a rebuilt grid is needed only
    /// when the world moved.
    #[test]
    fn no_way_is_infinite_and_fits_tells_a_new_world() {
        let wall: Vec<Obstacle> = (-20..=20).map(|i| disk(3.0, i as f64 * 0.5, 0.3)).collect();
        let g = Geodesic::build((8.0, 0.0), (0.0, 0.0), &wall, 0.9, 0.1);
        assert!(g.distance(0.0, 0.0).is_infinite());
        assert!(g.descent(0.0, 0.0).is_none());
        assert!(g.fits((8.0, 0.0), (0.5, 0.0), &wall, 0.05));
        let mut moved = wall.clone();
        moved[3].x_m += 0.2;
        assert!(!g.fits((8.0, 0.0), (0.5, 0.0), &moved, 0.05));
        assert!(!g.fits((8.0, 0.0), (0.5, 0.0), &wall[1..], 0.05));
        assert!(!g.fits((8.0, 1.0), (0.5, 0.0), &wall, 0.05));
        // A gap two disks wide: a way.
        let gap: Vec<Obstacle> = wall.iter().filter(|o| o.y_m.abs() > 1.8).copied().collect();
        let g = Geodesic::build((8.0, 0.0), (0.0, 0.0), &gap, 0.9, 0.1);
        assert!(g.distance(0.0, 0.0).is_finite());
    }
}
