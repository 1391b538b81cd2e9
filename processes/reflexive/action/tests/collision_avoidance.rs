//! Collision avoidance closed-loop against the vehicle model (the PLC's lag,
//! NAV200 noise and rates, scans ray-cast with range noise), over random
//! obstacle layouts that may or may not leave a way:
//!
//! * 200 random layouts (README's benchmark): a via point 6-9 m ahead, 1-4
//!   disks, the first on or near the straight line, nothing else imposed;
//! * 40 rings: the via point inside a ring of disks with a gap of 1-4
//!   missing disks, so about half of them have no way in.
//!
//! Whether a way exists is decided geometrically ([`way_exists`]): a path on
//! a 5 cm grid for the vehicle's disk grown by the barrier's margin (the
//! clearance the law promises to keep). Asserted: no collision in any
//! layout; the via point reached in >= 90 % of the layouts with a way (rings
//! seen by the laser: >= 50 %, see [`RINGS_SCANNED_MIN`]); every layout
//! without a way reported blocked within STALL_S of the vehicle's last
//! motion. The full sets run in release as ignored tests:
//!
//!     cargo test --release -p forkmesh-action --test collision_avoidance -- --ignored --nocapture
//!
//! `cargo test` (debug) runs a seeded subset of each.

mod common;

use action::control::avoidance::STALL_S;
use action::control::{ControlParams, Obstacle, Pose2};
use action::offline::{LawKind, ObstacleSource, run};
use rand::{Rng, SeedableRng, rngs::StdRng};

const LAYOUTS: usize = 200;
const RINGS: usize = 40;

#[derive(Debug, Clone)]
struct Layout {
    from: Pose2,
    to: Pose2,
    obstacles: Vec<Obstacle>,
    /// A way exists for the disk (O_b, r + avoid_margin_m).
    way: bool,
}

/// Is there a path for a disk of radius `r` from start to goal? Breadth-
/// first search over the grid's cells whose centres are free, 5 cm cells,
/// 4 m around the start and the goal (the law's own view).
fn way_exists(from: Pose2, to: Pose2, obstacles: &[Obstacle], r: f64) -> bool {
    let h = 0.05;
    let (x0, x1) = (from.x.min(to.x) - 4.0, from.x.max(to.x) + 4.0);
    let (y0, y1) = (from.y.min(to.y) - 4.0, from.y.max(to.y) + 4.0);
    let (nx, ny) = (((x1 - x0) / h) as usize + 1, ((y1 - y0) / h) as usize + 1);
    let free = |i: usize, j: usize| {
        let (x, y) = (x0 + i as f64 * h, y0 + j as f64 * h);
        obstacles
            .iter()
            .all(|o| (x - o.x_m).hypot(y - o.y_m) > r + o.r_m)
    };
    let cell = |x: f64, y: f64| {
        (
            ((x - x0) / h).round() as usize,
            ((y - y0) / h).round() as usize,
        )
    };
    let (s, g) = (cell(from.x, from.y), cell(to.x, to.y));
    if !free(s.0, s.1) || !free(g.0, g.1) {
        return false;
    }
    let mut seen = vec![false; nx * ny];
    let mut queue = std::collections::VecDeque::from([s]);
    seen[s.1 * nx + s.0] = true;
    while let Some((i, j)) = queue.pop_front() {
        if (i, j) == g {
            return true;
        }
        for (di, dj) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
            let (a, b) = (i as i64 + di, j as i64 + dj);
            if a < 0 || b < 0 || a >= nx as i64 || b >= ny as i64 {
                continue;
            }
            let (a, b) = (a as usize, b as usize);
            if !seen[b * nx + a] && free(a, b) {
                seen[b * nx + a] = true;
                queue.push_back((a, b));
            }
        }
    }
    false
}

fn layout(p: &ControlParams, from: Pose2, to: Pose2, obstacles: Vec<Obstacle>) -> Layout {
    let way = way_exists(from, to, &obstacles, p.radius_m + p.avoid_margin_m);
    Layout {
        from,
        to,
        obstacles,
        way,
    }
}

/// README's random layouts: a via point 6-9 m ahead, 1-4 disks, the first
/// on or near the straight line (so that OB is set), start and goal clear of
/// them by 0.3 m beyond r + r_i. Whether a way exists is left to chance.
fn random_layouts(p: &ControlParams, n: usize) -> Vec<Layout> {
    let mut rng = StdRng::seed_from_u64(2024);
    let mut out = Vec::new();
    while out.len() < n {
        let to = Pose2::new(
            rng.random_range(6.0..9.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-0.5..0.5),
        );
        let from = Pose2::new(0.0, 0.0, rng.random_range(-0.4..0.4));
        let k = rng.random_range(1..=4);
        let mut obstacles = Vec::new();
        for i in 0..k {
            let r_m = rng.random_range(0.15..0.5);
            let (x_m, y_m) = if i == 0 {
                let x = rng.random_range(2.5..to.x - 2.5);
                (x, to.y * x / to.x + rng.random_range(-0.6..0.6))
            } else {
                (
                    rng.random_range(1.5..to.x - 1.0),
                    rng.random_range(-2.5..2.5),
                )
            };
            obstacles.push(Obstacle { x_m, y_m, r_m });
        }
        let clear = |x: f64, y: f64| {
            obstacles
                .iter()
                .all(|o| (x - o.x_m).hypot(y - o.y_m) > p.radius_m + o.r_m + 0.3)
        };
        if clear(from.x, from.y) && clear(to.x, to.y) {
            out.push(layout(p, from, to, obstacles));
        }
    }
    out
}

/// The via point inside a ring of 12 disks (r_i 0.45 m, 2 m from it,
/// overlapping once inflated) with 1-4 consecutive disks missing at a random
/// bearing: a gap of 1 or 2 leaves no way in for the vehicle, 3 or 4 do.
fn ring_layouts(p: &ControlParams, n: usize) -> Vec<Layout> {
    let mut rng = StdRng::seed_from_u64(77);
    (0..n)
        .map(|_| {
            let to = Pose2::new(rng.random_range(7.0..9.0), rng.random_range(-1.0..1.0), 0.0);
            let from = Pose2::new(0.0, 0.0, rng.random_range(-0.4..0.4));
            let gap = rng.random_range(1..=4usize);
            let first = rng.random_range(0..12usize);
            let obstacles = (0..12)
                .filter(|k| (k + 12 - first) % 12 >= gap)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / 12.0;
                    Obstacle {
                        x_m: to.x + 2.0 * a.cos(),
                        y_m: to.y + 2.0 * a.sin(),
                        r_m: 0.45,
                    }
                })
                .collect();
            layout(p, from, to, obstacles)
        })
        .collect()
}

#[derive(Debug, Default)]
struct Stats {
    layouts: usize,
    with_way: usize,
    reached_with_way: usize,
    reached: usize,
    collisions: Vec<String>,
    not_reached_with_way: Vec<String>,
    /// Layouts without a way that did not end blocked, or late.
    missed_dead_ends: Vec<String>,
    dead_end_detect_s: Vec<f64>,
    times: Vec<f64>,
    lengths: Vec<f64>,
    per_metre: Vec<f64>,
    min_clear: f64,
}

fn median(v: &[f64]) -> f64 {
    common::median_max(v).0
}

fn bench(layouts: &[Layout], source: ObstacleSource) -> Stats {
    let cfg = common::config();
    let p = ControlParams::from_config(&cfg).unwrap();
    let mut st = Stats {
        min_clear: f64::INFINITY,
        ..Default::default()
    };
    for (i, l) in layouts.iter().enumerate() {
        let mut s = common::setup(LawKind::Avoid, l.from, l.to, common::seed_base() + i as u64);
        s.obstacles = l.obstacles.clone();
        s.obstacles_from = source;
        s.duration_s = 90.0;
        let sum = run(&cfg, &s).expect("run").summary;
        st.layouts += 1;
        st.with_way += l.way as usize;
        st.reached += sum.reached as usize;
        st.min_clear = st
            .min_clear
            .min(sum.min_clearance_m.unwrap_or(f64::INFINITY));
        if sum.collided {
            st.collisions.push(format!("layout {i}: {l:?}: {sum}"));
        }
        if l.way {
            if sum.reached {
                st.reached_with_way += 1;
                st.times.push(sum.time_s);
                st.lengths.push(sum.path_length_m);
                let straight = (l.to.x - l.from.x).hypot(l.to.y - l.from.y);
                st.per_metre.push(sum.time_s / straight);
            } else {
                st.not_reached_with_way
                    .push(format!("layout {i}: {l:?}: {sum}"));
            }
        } else {
            match sum.blocked_after_rest_s {
                Some(d) if d <= STALL_S + 2.0 * p.period_s => st.dead_end_detect_s.push(d),
                _ => st
                    .missed_dead_ends
                    .push(format!("layout {i}: {l:?}: {sum}")),
            }
        }
    }
    println!(
        "collision avoidance, obstacles from {source:?}, {} layouts ({} with a way): reached {} of {} with a way \
         ({:.1} %), {} of all ({:.1} %); collisions {}; min clearance {:.3} m; time median {:.1} s, {:.2} s per metre \
         of straight line; path length median {:.1} m; without a way: {} blocked within {STALL_S} s of the last motion \
         (median {:.2} s), {} not",
        st.layouts,
        st.with_way,
        st.reached_with_way,
        st.with_way,
        100.0 * st.reached_with_way as f64 / st.with_way.max(1) as f64,
        st.reached,
        100.0 * st.reached as f64 / st.layouts.max(1) as f64,
        st.collisions.len(),
        st.min_clear,
        median(&st.times),
        median(&st.per_metre),
        median(&st.lengths),
        st.dead_end_detect_s.len(),
        median(&st.dead_end_detect_s),
        st.missed_dead_ends.len(),
    );
    for s in st.not_reached_with_way.iter().chain(&st.missed_dead_ends) {
        println!("  {s}");
    }
    st
}

/// The figures the README reports; `min_rate` of the layouts with a way reached.
fn check(st: &Stats, min_rate: f64) {
    assert!(st.collisions.is_empty(), "{}", st.collisions.join("\n"));
    assert!(st.min_clear > 0.0);
    let rate = st.reached_with_way as f64 / st.with_way.max(1) as f64;
    assert!(
        rate >= min_rate,
        "reached {} of {} layouts with a way",
        st.reached_with_way,
        st.with_way
    );
    assert!(
        st.missed_dead_ends.is_empty(),
        "dead ends not reported blocked within {STALL_S} s:\n{}",
        st.missed_dead_ends.join("\n")
    );
}

fn params() -> ControlParams {
    ControlParams::from_config(&common::config()).unwrap()
}

/// The layouts of the debug run: every 10th random layout, every 4th ring.
fn subset(l: Vec<Layout>, every: usize) -> Vec<Layout> {
    l.into_iter().step_by(every).collect()
}

#[test]
fn random_layouts_true_disks_subset() {
    check(
        &bench(
            &subset(random_layouts(&params(), LAYOUTS), 10),
            ObstacleSource::Truth,
        ),
        0.9,
    );
}

#[test]
fn random_layouts_scanned_subset() {
    check(
        &bench(
            &subset(random_layouts(&params(), LAYOUTS), 10),
            ObstacleSource::Scan,
        ),
        0.9,
    );
}

#[test]
fn rings_true_disks_subset() {
    let l = subset(ring_layouts(&params(), RINGS), 4);
    assert!(l.iter().any(|l| l.way) && l.iter().any(|l| !l.way));
    check(&bench(&l, ObstacleSource::Truth), 0.9);
}

/// From scans the rings are harder: the laser shows the ring's near side
/// only, so the way round is planned through space not yet seen, and the
/// gap is found only on arrival (and the scan keeps the 12 nearest
/// obstacles). The floor is what the law reaches with the action process's
/// protective field in the loop (9 of 16 with a way, 2026-12-22: the law
/// slows to what the field lets through and keeps the side it goes round
/// on). Of the 7 misses, 3 end 0.155-0.157 m from the via point (its
/// tolerance 0.15 m) with the field holding: the fork and the field at
/// v_min reach 1.6 m ahead of O_b, the ring's inside is 1.48-1.55 m from
/// the via point; 3 stall outside the ring on the side kept, 1 inside it.
const RINGS_SCANNED_MIN: f64 = 0.5;

/// The debug subset has 4 rings with a way, too few for a rate: it checks
/// collisions and dead ends; the full run (release) asserts the rate.
#[test]
fn rings_scanned_subset() {
    check(
        &bench(
            &subset(ring_layouts(&params(), RINGS), 4),
            ObstacleSource::Scan,
        ),
        0.0,
    );
}

#[test]
#[ignore = "release benchmark: cargo test --release ... -- --ignored"]
fn random_layouts_true_disks() {
    check(
        &bench(&random_layouts(&params(), LAYOUTS), ObstacleSource::Truth),
        0.9,
    );
}

#[test]
#[ignore = "release benchmark: cargo test --release ... -- --ignored"]
fn random_layouts_scanned() {
    check(
        &bench(&random_layouts(&params(), LAYOUTS), ObstacleSource::Scan),
        0.9,
    );
}

#[test]
#[ignore = "release benchmark: cargo test --release ... -- --ignored"]
fn rings_true_disks() {
    check(
        &bench(&ring_layouts(&params(), RINGS), ObstacleSource::Truth),
        0.9,
    );
}

#[test]
#[ignore = "release benchmark: cargo test --release ... -- --ignored"]
fn rings_scanned() {
    check(
        &bench(&ring_layouts(&params(), RINGS), ObstacleSource::Scan),
        RINGS_SCANNED_MIN,
    );
}

/// README's example and the two-disk example of the issue, both obstacle
/// sources: reached, no collision.
#[test]
fn the_readme_examples_are_reached() {
    let mut cfg = common::config();
    cfg.control.kappa = 8.0;
    let disks = [
        Obstacle {
            x_m: 4.0,
            y_m: 0.2,
            r_m: 0.5,
        },
        Obstacle {
            x_m: 6.0,
            y_m: -0.6,
            r_m: 0.4,
        },
    ];
    for n in [1, 2] {
        for source in [ObstacleSource::Truth, ObstacleSource::Scan] {
            let mut s = common::setup(
                LawKind::Avoid,
                Pose2::new(0.0, 0.0, 0.0),
                Pose2::new(8.0, 0.5, 0.0),
                cfg.sim.seed,
            );
            s.obstacles = disks[..n].to_vec();
            s.obstacles_from = source;
            let sum = run(&cfg, &s).unwrap().summary;
            println!(
                "{n} disk(s), {source:?}: {sum}, path {:.1} m",
                sum.path_length_m
            );
            assert!(
                sum.reached && !sum.collided,
                "{n} disk(s), {source:?}: {sum}"
            );
        }
    }
}
