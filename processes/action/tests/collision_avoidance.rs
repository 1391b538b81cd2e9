//! Collision avoidance (16) over random obstacle layouts that have a free
//! path: V never increases (beyond numerical tolerance) along the kinematics,
//! the vehicle's disk never enters an obstacle disk, and the share of layouts
//! in which the via point is reached is reported (a stop short of it is a
//! local minimum, which the FSM's timeout turns into a replan). Run with
//! --nocapture for the statistics.

mod common;

use action::control::avoidance::relevant_obstacles;
use action::control::{CollisionAvoidance, ControlParams, NavigationFunction, Obstacle, Pose2};
use action::offline::{LawKind, ObstacleSource, run};
use rand::{Rng, SeedableRng, rngs::StdRng};
use shared::geometry::wrap;
use shared::model::kinematics;

const LAYOUTS: usize = 200;

#[derive(Debug, Clone)]
struct Layout {
    from: Pose2,
    to: Pose2,
    obstacles: Vec<Obstacle>,
}

/// Is there a path for the vehicle's disk (O_b, r) from start to goal?
/// Breadth-first search on a 5 cm grid over the free configuration space.
fn free_path(l: &Layout, r: f64) -> bool {
    let h = 0.05;
    let (x0, x1, y0, y1) = (-3.0, l.to.x + 3.0, -5.0, 5.0);
    let (nx, ny) = (((x1 - x0) / h) as usize, ((y1 - y0) / h) as usize);
    let free = |i: usize, j: usize| {
        let (x, y) = (x0 + i as f64 * h, y0 + j as f64 * h);
        l.obstacles
            .iter()
            .all(|o| (x - o.x_m).hypot(y - o.y_m) > r + o.r_m + 0.05)
    };
    let cell = |x: f64, y: f64| {
        (
            ((x - x0) / h).round() as usize,
            ((y - y0) / h).round() as usize,
        )
    };
    let (s, g) = (cell(l.from.x, l.from.y), cell(l.to.x, l.to.y));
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

/// Random layouts: a via point 6-9 m ahead, 1-4 disks, the first one on or
/// near the straight line (so that OB is set), start and goal clear of them,
/// and a free path.
fn layouts(p: &ControlParams) -> Vec<Layout> {
    let mut rng = StdRng::seed_from_u64(2024);
    let mut out = Vec::new();
    while out.len() < LAYOUTS {
        let to = Pose2::new(
            rng.random_range(6.0..9.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-0.5..0.5),
        );
        let from = Pose2::new(0.0, 0.0, rng.random_range(-0.4..0.4));
        let n = rng.random_range(1..=4);
        let mut obstacles = Vec::new();
        for k in 0..n {
            let r_m = rng.random_range(0.15..0.5);
            let (x_m, y_m) = if k == 0 {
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
        let l = Layout {
            from,
            to,
            obstacles,
        };
        let clear = |x: f64, y: f64, m: f64| {
            l.obstacles
                .iter()
                .all(|o| (x - o.x_m).hypot(y - o.y_m) > p.radius_m + o.r_m + m)
        };
        if clear(from.x, from.y, 0.3) && clear(to.x, to.y, 0.3) && free_path(&l, p.radius_m) {
            out.push(l);
        }
    }
    out
}

/// The law against the pure kinematics (1)-(3): exact pose, the set-points
/// applied at once and held for the control period, V of the true disks the
/// law takes into account in that period ([`relevant_obstacles`]) checked
/// every millisecond; clearance against every disk.
#[test]
fn along_the_kinematics_v_never_increases() {
    let cfg = common::config();
    let p = ControlParams::from_config(&cfg).unwrap();
    let mut worst_increase: f64 = f64::NEG_INFINITY;
    let mut reached = 0;
    let mut min_clear = f64::INFINITY;
    let substeps = (p.period_s / 1e-3).round() as usize;
    for l in layouts(&p) {
        let mut law = CollisionAvoidance::new(l.to);
        let mut s = l.from;
        let mut steer = 0.0;
        for _ in 0..(60.0 / p.period_s) as usize {
            let relevant = relevant_obstacles(&p, s, l.to, &l.obstacles);
            let nf = NavigationFunction {
                goal: l.to,
                obstacles: &relevant,
                radius_m: p.radius_m,
                kappa: p.kappa,
            };
            let mut v_prev = nf.value(s).unwrap();
            let o = law.step(&p, s, Some(steer), &l.obstacles, p.period_s);
            if o.reached {
                reached += 1;
                break;
            }
            steer = o.command.steer_rad;
            for _ in 0..substeps {
                let (dx, dy, dth) = kinematics(s.theta, o.command.v_mps, steer, p.wheelbase_m);
                s = Pose2::new(s.x + dx * 1e-3, s.y + dy * 1e-3, wrap(s.theta + dth * 1e-3));
                let v = nf.value(s).expect("the vehicle entered an obstacle disk");
                worst_increase = worst_increase.max(v - v_prev);
                v_prev = v;
                for ob in &l.obstacles {
                    min_clear =
                        min_clear.min((s.x - ob.x_m).hypot(s.y - ob.y_m) - p.radius_m - ob.r_m);
                }
            }
        }
    }
    println!(
        "collision avoidance, kinematics, {LAYOUTS} layouts: worst V increase per ms {worst_increase:.2e}, \
         min clearance {min_clear:.3} m, via point reached in {reached} ({:.0} %)",
        100.0 * reached as f64 / LAYOUTS as f64
    );
    assert!(min_clear > 0.0);
    assert!(worst_increase <= 1e-9, "V increased by {worst_increase:e}");
}

fn closed_loop(source: ObstacleSource) {
    let cfg = common::config();
    let p = ControlParams::from_config(&cfg).unwrap();
    let mut reached = 0;
    let mut by_count = [(0usize, 0usize); 5];
    let mut collisions = Vec::new();
    let mut worst_increase: f64 = 0.0;
    let mut min_clear = f64::INFINITY;
    let mut times = Vec::new();
    for (i, l) in layouts(&p).into_iter().enumerate() {
        let mut s = common::setup(LawKind::Avoid, l.from, l.to, common::seed_base() + i as u64);
        s.obstacles = l.obstacles.clone();
        s.obstacles_from = source;
        s.duration_s = 90.0;
        let r = run(&cfg, &s).expect("run");
        let sum = r.summary;
        let k = l.obstacles.len().min(4);
        by_count[k].1 += 1;
        if sum.reached {
            reached += 1;
            by_count[k].0 += 1;
            times.push(sum.time_s);
        }
        if sum.collided {
            collisions.push(format!("layout {i}: {l:?}: {sum}"));
        }
        if let Some(v) = sum.max_v_increase {
            worst_increase = worst_increase.max(v);
        }
        min_clear = min_clear.min(sum.min_clearance_m.unwrap_or(f64::INFINITY));
    }
    let (tm, tx) = common::median_max(&times);
    println!(
        "collision avoidance, vehicle model, obstacles from {source:?}, {LAYOUTS} layouts: via point reached in {reached} \
         ({:.0} %), time median {tm:.1} s worst {tx:.1} s, min clearance {min_clear:.3} m, worst V increase between \
         control steps {worst_increase:.2e}, collisions {}",
        100.0 * reached as f64 / LAYOUTS as f64,
        collisions.len()
    );
    for (k, (hit, n)) in by_count.iter().enumerate().skip(1) {
        println!("  {k} obstacle(s): {hit} of {n} reached");
    }
    assert!(collisions.is_empty(), "{}", collisions.join("\n"));
    // With the PLC's lag, the hold between control steps and the pose noise V
    // can rise a little between steps (the kinematic test above shows the
    // law itself never lets it); a law that climbed V (a sign error) would
    // show increases of order 1e-2.
    assert!(
        worst_increase < 1e-3,
        "V increased by {worst_increase:e} between control steps"
    );
    // Performance floor of the current law on these layouts (see the report
    // printed above): a regression that stops it reaching any fails here.
    assert!(reached >= LAYOUTS / 25, "only {reached} layouts reached");
}

#[test]
fn with_the_true_disks_no_layout_is_entered() {
    closed_loop(ObstacleSource::Truth);
}

#[test]
fn with_scanned_obstacles_no_layout_is_entered() {
    closed_loop(ObstacleSource::Scan);
}
