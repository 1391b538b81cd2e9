//! Compute time of one control step per law (and of the scan pipeline), as
//! percentiles over many calls at varied poses. `cargo bench -p forkmesh-action`.
//! Times include the law's own state updates; poses are drawn beforehand.

use action::control::{
    CollisionAvoidance, ConfigurationControl, ControlParams, Direction, Obstacle, Path,
    PathTracker, Pose2, geodesic::Geodesic, obstacles::obstacles_from_scan,
};
use action::scan_synth::synthesize_scan;
use hdrhistogram::Histogram;
use rand::{Rng, SeedableRng, rngs::StdRng};
use shared::config::VehicleConfig;
use std::hint::black_box;
use std::time::Instant;

fn measure(name: &str, n: usize, mut f: impl FnMut(usize)) {
    // Warm-up.
    for i in 0..n / 10 {
        f(i);
    }
    let mut h = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).expect("histogram");
    for i in 0..n {
        let t = Instant::now();
        f(i);
        let ns = t.elapsed().as_nanos() as u64;
        h.record(ns.max(1)).expect("record");
    }
    println!(
        "{name:<42} n {n:>7}  median {:>8.2} us  p99 {:>8.2} us  p99.9 {:>8.2} us  max {:>8.2} us",
        h.value_at_quantile(0.5) as f64 / 1e3,
        h.value_at_quantile(0.99) as f64 / 1e3,
        h.value_at_quantile(0.999) as f64 / 1e3,
        h.max() as f64 / 1e3
    );
}

fn obstacles(rng: &mut StdRng, n: usize) -> Vec<Obstacle> {
    (0..n)
        .map(|_| Obstacle {
            x_m: rng.random_range(2.0..7.0),
            y_m: rng.random_range(-2.5..2.5),
            r_m: rng.random_range(0.15..0.5),
        })
        .collect()
}

fn main() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config/vehicle.toml");
    let cfg = VehicleConfig::load(&path).expect("config/vehicle.toml");
    let p = ControlParams::from_config(&cfg).expect("params");
    let dt = p.period_s;
    let mut rng = StdRng::seed_from_u64(1);
    let poses: Vec<Pose2> = (0..4096)
        .map(|_| {
            Pose2::new(
                rng.random_range(-8.0..0.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-1.0..1.0),
            )
        })
        .collect();
    let pose = |i: usize| poses[i % poses.len()];
    println!(
        "forkmesh-action control step, {} cores available",
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );

    let goal = Pose2::new(0.0, 0.0, 0.0);
    let mut c = ConfigurationControl::new(goal, None);
    measure("configuration control (11)-(14)", 200_000, |i| {
        black_box(c.step(&p, black_box(pose(i)), Some(0.1), dt));
    });

    let s: Vec<(f64, f64)> = (0..=12)
        .map(|i| {
            (
                -8.0 + i as f64,
                1.5 * (std::f64::consts::PI * i as f64 / 6.0).sin(),
            )
        })
        .collect();
    let mut t = PathTracker::new(Path::new(&s).expect("path"), Direction::Forward);
    measure("path tracking (15), 13 via points", 200_000, |i| {
        black_box(t.step(&p, black_box(pose(i)), Some(0.1), dt));
    });

    // Collision avoidance: a step with the grid of D cached (the obstacles
    // as at the last step: poses near one another, a fresh law every 30
    // steps so that the stall latch never makes steps trivial), and the
    // grid's rebuild (a scan that moved an obstacle by more than 5 cm).
    for n in [1usize, 4, 12] {
        let obs = obstacles(&mut rng, n);
        let goal = Pose2::new(8.0, 0.0, 0.0);
        let base = Pose2::new(-4.0, 0.0, 0.0);
        let mut a = CollisionAvoidance::new(goal);
        a.step(&p, base, Some(0.0), &obs, dt);
        measure(
            &format!("collision avoidance, {n} obstacles, grid cached"),
            20_000,
            |i| {
                if i % 30 == 0 {
                    let g = a.geodesic().cloned();
                    a = CollisionAvoidance::new(goal);
                    a.set_geodesic(g);
                }
                let q = pose(i);
                let q = Pose2::new(base.x + 0.1 * q.x, base.y + 0.1 * q.y, q.theta);
                black_box(a.step(&p, black_box(q), Some(0.1), &obs, dt));
            },
        );
        measure(
            &format!("free-space distance D, {n} obstacles (rebuild)"),
            500,
            |i| {
                let q = pose(i);
                black_box(Geodesic::build(
                    (goal.x, goal.y),
                    (q.x, q.y),
                    black_box(&obs),
                    p.radius_m,
                    p.avoid_margin_m,
                ));
            },
        );
    }

    let obs = obstacles(&mut rng, 4);
    let scans: Vec<_> = (0..64)
        .map(|i| {
            synthesize_scan(
                pose(i),
                &p.obstacles,
                &obs,
                &[[-10.0, 3.0, 10.0, 3.0]],
                10.0,
                Some(&mut rng),
            )
        })
        .collect();
    measure(
        "scan -> obstacles (682 ranges, cluster, disks)",
        20_000,
        |i| {
            black_box(obstacles_from_scan(
                black_box(&scans[i % scans.len()]),
                pose(i),
                &p.obstacles,
            ));
        },
    );
}
