//! What the laser has seen lately: a grid of cells around the vehicle, each
//! with the last time a ray passed through it (free) and the last time a
//! ray ended in it (occupied).
//!
//! The URG-04LX looks 120 degrees to either side of ahead, so a reversing
//! truck is blind behind. What it may back into is what the laser saw free
//! when that space was in view (on the way in, or while turning) and has not
//! seen occupied since: the rear protection asks this map, and refuses to
//! reverse into space that was never seen or was seen too long ago.
//!
//! The grid is a torus of `SIZE` x `SIZE` cells (51.2 m square at 0.1 m):
//! a cell is found at its world index modulo the size and remembers that
//! index, so a cell of a place far away is never mistaken for one near (it
//! reads unknown). The map covers any warehouse; it remembers the last
//! 51.2 m square the truck looked at, more than the laser's range in every
//! direction.
//!
//! Range codes: a range of 0 is the URG's "nothing returned within its
//! range" and marks the ray free to the range limit; the other error codes
//! (1-19) say nothing and mark nothing.

use shared::geometry::Pose2;

const BITS: usize = 9;
const SIZE: usize = 1 << BITS;
const MASK: i64 = SIZE as i64 - 1;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seen {
    /// Never seen, or not for `keep`.
    Unknown,
    Free,
    Occupied,
}

#[derive(Debug, Clone, Copy)]
struct Cell {
    ix: i32,
    iy: i32,
    free_ns: u64,
    occupied_ns: u64,
}

const EMPTY: Cell = Cell {
    ix: i32::MIN,
    iy: i32::MIN,
    free_ns: 0,
    occupied_ns: 0,
};

/// What a successor needs of a [`SeenMap`]: every cell with a mark within
/// `keep` (CLOCK_MONOTONIC stamps, so good on the same boot only), written
/// by the action process to its checkpoint so that a restarted process
/// still knows the way behind (a fresh map refuses every reversal until the
/// laser has looked there again).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SeenSnapshot {
    pub cell_m: f64,
    /// (ix, iy, free_ns, occupied_ns).
    pub cells: Vec<(i32, i32, u64, u64)>,
}

impl shared::checkpoint::Consistent for SeenSnapshot {
    fn check(&self) -> Result<(), String> {
        if !(self.cell_m.is_finite() && self.cell_m > 0.0) {
            return Err(format!("cell size {}", self.cell_m));
        }
        if self.cells.len() > SIZE * SIZE {
            return Err(format!(
                "{} cells of at most {}",
                self.cells.len(),
                SIZE * SIZE
            ));
        }
        Ok(())
    }
}

#[derive(Debug, Clone)]
pub struct SeenMap {
    cell_m: f64,
    keep_ns: u64,
    max_range_m: f64,
    cells: Vec<Cell>,
    /// Scans inserted (for tests and status).
    pub scans: u64,
}

impl SeenMap {
    pub fn new(cell_m: f64, keep_s: f64, max_range_m: f64) -> Self {
        Self {
            cell_m,
            keep_ns: (keep_s * 1e9) as u64,
            max_range_m,
            cells: vec![EMPTY; SIZE * SIZE],
            scans: 0,
        }
    }

    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    fn index(&self, x: f64, y: f64) -> Option<(i32, i32)> {
        let (fx, fy) = ((x / self.cell_m).floor(), (y / self.cell_m).floor());
        let lim = f64::from(i32::MAX / 2);
        (fx.abs() < lim && fy.abs() < lim).then_some((fx as i32, fy as i32))
    }

    fn slot(ix: i32, iy: i32) -> usize {
        (((i64::from(iy) & MASK) as usize) << BITS) | ((i64::from(ix) & MASK) as usize)
    }

    fn mark(&mut self, ix: i32, iy: i32, stamp_ns: u64, occupied: bool) {
        let c = &mut self.cells[Self::slot(ix, iy)];
        if c.ix != ix || c.iy != iy {
            *c = Cell { ix, iy, ..EMPTY };
        }
        if occupied {
            c.occupied_ns = c.occupied_ns.max(stamp_ns);
        } else {
            c.free_ns = c.free_ns.max(stamp_ns);
        }
    }

    /// One scan taken from `sensor` (the LRF's pose in the world) at
    /// `stamp_ns`: ray `i` at angle `angle0 + i step`, range `ranges_mm[i]`.
    pub fn insert(
        &mut self,
        sensor: Pose2,
        angle0: f64,
        step: f64,
        ranges_mm: &[u16],
        min_valid_mm: u16,
        stamp_ns: u64,
    ) {
        if ![sensor.x, sensor.y, sensor.theta, angle0, step]
            .iter()
            .all(|v| v.is_finite())
        {
            return;
        }
        self.scans += 1;
        // Two rays per cell at the range limit is enough: every other one.
        for (i, &mm) in ranges_mm.iter().enumerate().step_by(2) {
            let (range, hit) = match mm {
                0 => (self.max_range_m, false),
                mm if mm < min_valid_mm => continue,
                mm => ((f64::from(mm) / 1000.0).min(self.max_range_m), true),
            };
            let a = sensor.theta + angle0 + step * i as f64;
            self.trace(sensor.x, sensor.y, a, range, hit, stamp_ns);
        }
    }

    /// Cells along a ray (Amanatides-Woo traversal): free up to the end, the
    /// end cell occupied when the ray returned.
    fn trace(&mut self, ox: f64, oy: f64, a: f64, range: f64, hit: bool, stamp_ns: u64) {
        let (dx, dy) = (a.cos(), a.sin());
        let (ex, ey) = (ox + range * dx, oy + range * dy);
        let (Some((mut ix, mut iy)), Some((jx, jy))) = (self.index(ox, oy), self.index(ex, ey))
        else {
            return;
        };
        let c = self.cell_m;
        let step_x = if dx > 0.0 { 1 } else { -1 };
        let step_y = if dy > 0.0 { 1 } else { -1 };
        let next = |i: i32, s: i32, o: f64, d: f64| {
            if d == 0.0 {
                return f64::INFINITY;
            }
            let edge = f64::from(i + i32::from(s > 0)) * c;
            (edge - o) / d
        };
        let mut t_x = next(ix, step_x, ox, dx);
        let mut t_y = next(iy, step_y, oy, dy);
        let dt_x = if dx == 0.0 {
            f64::INFINITY
        } else {
            c / dx.abs()
        };
        let dt_y = if dy == 0.0 {
            f64::INFINITY
        } else {
            c / dy.abs()
        };
        let cells = (range / c) as usize * 2 + 4;
        for _ in 0..cells {
            if (ix, iy) == (jx, jy) {
                break;
            }
            self.mark(ix, iy, stamp_ns, false);
            if t_x < t_y {
                ix += step_x;
                t_x += dt_x;
            } else {
                iy += step_y;
                t_y += dt_y;
            }
        }
        self.mark(jx, jy, stamp_ns, hit);
    }

    /// What is known of the cell holding (x, y) at `now_ns`: the later of its
    /// free and occupied marks, if within `keep`.
    pub fn at(&self, x: f64, y: f64, now_ns: u64) -> Seen {
        let Some((ix, iy)) = self.index(x, y) else {
            return Seen::Unknown;
        };
        let c = &self.cells[Self::slot(ix, iy)];
        if c.ix != ix || c.iy != iy {
            return Seen::Unknown;
        }
        let fresh = |t: u64| t != 0 && now_ns.saturating_sub(t) <= self.keep_ns;
        match (fresh(c.free_ns), fresh(c.occupied_ns)) {
            (_, true) if c.occupied_ns >= c.free_ns => Seen::Occupied,
            (true, _) => Seen::Free,
            (false, true) => Seen::Occupied,
            (false, false) => Seen::Unknown,
        }
    }

    /// The cells with a mark within `keep` at `now_ns`.
    pub fn snapshot(&self, now_ns: u64) -> SeenSnapshot {
        let fresh = |t: u64| t != 0 && t <= now_ns && now_ns - t <= self.keep_ns;
        SeenSnapshot {
            cell_m: self.cell_m,
            cells: self
                .cells
                .iter()
                .filter(|c| fresh(c.free_ns) || fresh(c.occupied_ns))
                .map(|c| (c.ix, c.iy, c.free_ns, c.occupied_ns))
                .collect(),
        }
    }

    /// Take a predecessor's marks (those of another cell size, or stamped
    /// after `now_ns`, e.g. on an earlier boot, are dropped); a newer mark
    /// of this map wins. Returns the cells taken.
    pub fn restore(&mut self, snap: &SeenSnapshot, now_ns: u64) -> usize {
        if snap.cell_m != self.cell_m {
            return 0;
        }
        let mut taken = 0;
        for &(ix, iy, free_ns, occupied_ns) in &snap.cells {
            if free_ns > now_ns || occupied_ns > now_ns || ix == i32::MIN {
                continue;
            }
            if free_ns != 0 {
                self.mark(ix, iy, free_ns, false);
            }
            if occupied_ns != 0 {
                self.mark(ix, iy, occupied_ns, true);
            }
            taken += 1;
        }
        taken
    }

    /// Centres of the cells within the box [x0, x1] x [y0, y1].
    pub fn centres(&self, x0: f64, y0: f64, x1: f64, y1: f64) -> impl Iterator<Item = (f64, f64)> {
        let c = self.cell_m;
        let (i0, i1) = ((x0 / c).floor() as i64, (x1 / c).floor() as i64);
        let (j0, j1) = ((y0 / c).floor() as i64, (y1 / c).floor() as i64);
        // A box beyond a few hundred cells is a caller's error: nothing.
        let ok = (i1 - i0) < 400 && (j1 - j0) < 400;
        let (i1, j1) = if ok { (i1, j1) } else { (i0 - 1, j0 - 1) };
        (j0..=j1)
            .flat_map(move |j| (i0..=i1).map(move |i| ((i as f64 + 0.5) * c, (j as f64 + 0.5) * c)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn map() -> SeenMap {
        SeenMap::new(0.1, 60.0, 4.0)
    }

    #[test]
    fn a_ray_marks_free_up_to_its_return_and_occupied_there() {
        let mut m = map();
        // One ray straight ahead (+x) from (0.05, 0.05), 2 m.
        m.insert(Pose2::new(0.05, 0.05, 0.0), 0.0, 0.0, &[2000], 20, S);
        assert_eq!(m.at(0.55, 0.05, S), Seen::Free);
        assert_eq!(m.at(1.95, 0.05, S), Seen::Free);
        assert_eq!(m.at(2.05, 0.05, S), Seen::Occupied);
        assert_eq!(m.at(2.55, 0.05, S), Seen::Unknown, "behind the return");
        assert_eq!(m.at(0.55, 0.55, S), Seen::Unknown, "beside the ray");
    }

    #[test]
    fn nothing_returned_is_free_to_the_range_and_error_codes_mark_nothing() {
        let mut m = map();
        m.insert(Pose2::new(0.05, 0.05, 0.0), 0.0, 0.0, &[0], 20, S);
        assert_eq!(m.at(3.85, 0.05, S), Seen::Free);
        let mut m = map();
        m.insert(Pose2::new(0.05, 0.05, 0.0), 0.0, 0.0, &[7], 20, S);
        assert_eq!(m.at(0.55, 0.05, S), Seen::Unknown);
    }

    #[test]
    fn marks_expire_and_the_newer_mark_wins() {
        let mut m = map();
        m.insert(Pose2::new(0.05, 0.05, 0.0), 0.0, 0.0, &[1000], 20, S);
        assert_eq!(m.at(1.05, 0.05, S), Seen::Occupied);
        // Later the obstacle has gone: the ray passes through.
        m.insert(Pose2::new(0.05, 0.05, 0.0), 0.0, 0.0, &[3000], 20, 2 * S);
        assert_eq!(m.at(1.05, 0.05, 2 * S), Seen::Free);
        assert_eq!(m.at(1.05, 0.05, 2 * S + 61 * S), Seen::Unknown, "too old");
    }

    #[test]
    fn a_cell_of_a_far_place_is_not_read_as_a_near_one() {
        let mut m = map();
        m.insert(Pose2::new(0.05, 0.05, 0.0), 0.0, 0.0, &[1000], 20, S);
        // Same slot of the torus, one period away.
        let far = SIZE as f64 * 0.1;
        assert_eq!(m.at(0.55 + far, 0.05, S), Seen::Unknown);
    }

    /// A restarted action process used to start with an empty map and
    /// refuse to reverse anywhere (seen in `forkmesh latency`: the second
    /// command-loss round, 4 m back, never moved). The snapshot carries the
    /// marks over; stale and future ones are not taken.
    #[test]
    fn a_snapshot_carries_the_marks_to_a_successor() {
        let mut m = map();
        // 99 s old at the snapshot: past a 60 s keep.
        m.insert(Pose2::new(0.05, 1.05, 0.0), 0.0, 0.0, &[2000], 20, S);
        m.insert(Pose2::new(0.05, 0.05, 0.0), 0.0, 0.0, &[2000], 20, 50 * S);
        m.insert(Pose2::new(0.05, 0.55, 0.0), 0.0, 0.0, &[1000], 20, 100 * S);
        let snap = m.snapshot(100 * S);
        let bytes = shared::checkpoint::encode(&snap).unwrap();
        let back: SeenSnapshot = shared::checkpoint::decode(&bytes).unwrap();
        let mut next = map();
        assert_eq!(next.at(1.05, 0.05, 100 * S), Seen::Unknown);
        // 2 m and 1 m rays: 20 and 10 cells free, the end cells occupied.
        assert_eq!(next.restore(&back, 100 * S), 21 + 11);
        for (x, y) in [(1.05, 0.05), (2.05, 0.05), (0.55, 0.55), (1.05, 0.55)] {
            assert_ne!(m.at(x, y, 100 * S), Seen::Unknown, "({x}, {y})");
            assert_eq!(next.at(x, y, 100 * S), m.at(x, y, 100 * S), "({x}, {y})");
        }
        assert_eq!(next.at(1.05, 1.05, 100 * S), Seen::Unknown, "too old");
        // Marks from the future (another boot) and another grid are dropped.
        assert_eq!(map().restore(&back, 40 * S), 0);
        let other = SeenSnapshot {
            cell_m: 0.2,
            ..back
        };
        assert_eq!(map().restore(&other, 100 * S), 0);
    }

    #[test]
    fn a_fan_of_rays_marks_every_cell_inside_it() {
        let mut m = map();
        let n = 682;
        let step = 4.0 / (n - 1) as f64;
        m.insert(
            Pose2::new(4.7, 3.0, std::f64::consts::PI),
            -2.0,
            step,
            &vec![3000u16; n],
            20,
            S,
        );
        for i in -30..30 {
            for j in -30..30 {
                let (x, y) = (4.7 + 0.1 * i as f64 + 0.05, 3.0 + 0.1 * j as f64 + 0.05);
                let (dx, dy) = (x - 4.7, y - 3.0);
                let d = dx.hypot(dy);
                let a = shared::geometry::wrap(dy.atan2(dx) - std::f64::consts::PI);
                if d < 2.8 && d > 0.2 && a.abs() < 1.9 {
                    assert_eq!(m.at(x, y, S), Seen::Free, "({x:.2}, {y:.2})");
                }
            }
        }
    }

    #[test]
    fn rays_in_every_direction_and_non_finite_poses_are_safe() {
        let mut m = map();
        let ranges = vec![1500u16; 64];
        m.insert(Pose2::new(3.3, -2.7, 0.4), -3.1, 0.1, &ranges, 20, S);
        for k in 0..32 {
            let a = 0.4 - 3.1 + 0.2 * k as f64;
            let (x, y) = (3.3 + 0.7 * a.cos(), -2.7 + 0.7 * a.sin());
            assert_eq!(m.at(x, y, S), Seen::Free, "ray {k}");
        }
        m.insert(Pose2::new(f64::NAN, 0.0, 0.0), 0.0, 0.1, &ranges, 20, S);
        m.insert(Pose2::new(1e300, 0.0, 0.0), 0.0, 0.1, &ranges, 20, S);
        assert_eq!(m.at(f64::INFINITY, 0.0, S), Seen::Unknown);
    }
}
