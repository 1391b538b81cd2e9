//! Path tracking (15) in closed loop against the vehicle model, along
//! straight, L- and S-shaped via-point paths, forward and backward: the end of
//! the path is reached and the cross-track error stays bounded. Run with
//! --nocapture for the statistics.

mod common;

use action::control::{Direction, Pose2};
use action::offline::{LawKind, run};

/// (name, via points after the start, end, bound on the cross-track error).
type Shape = (&'static str, Vec<(f64, f64)>, (f64, f64), f64);

fn shapes() -> Vec<Shape> {
    let s: Vec<(f64, f64)> = (1..12)
        .map(|i| {
            (
                i as f64,
                1.5 * (std::f64::consts::PI * i as f64 / 6.0).sin(),
            )
        })
        .collect();
    vec![
        // Straight: only noise and lag move it off the line.
        ("straight", vec![], (10.0, 0.0), 0.05),
        // A 90 degree corner: rounded within control.corner_cut_m (0.13 m)
        // and taken at the profile's speed; issue 14's bound (in a 3 m aisle
        // more is a rack). Before the profile it cut the corner by 0.39 m.
        ("L", vec![(6.0, 0.0)], (6.0, 6.0), 0.15),
        // One period of a sine, amplitude 1.5 m, via points every metre.
        ("S", s, (12.0, 0.0), 0.15),
    ]
}

fn run_shape(direction: Direction) {
    let cfg = common::config();
    let mut failures = Vec::new();
    for (i, (name, via, end, bound)) in shapes().into_iter().enumerate() {
        // Backward: the same shape mirrored behind a vehicle facing +x.
        let m = if direction == Direction::Backward {
            -1.0
        } else {
            1.0
        };
        let via: Vec<(f64, f64)> = via.iter().map(|&(x, y)| (m * x, y)).collect();
        let to = Pose2::new(m * end.0, end.1, 0.0);
        let mut s = common::setup(
            LawKind::Path,
            Pose2::new(0.0, 0.0, 0.0),
            to,
            common::seed_base() + i as u64,
        );
        s.via = via;
        s.direction = Some(direction);
        let r = run(&cfg, &s).expect("run");
        let sum = &r.summary;
        let xt = sum.max_cross_track_m.expect("cross-track");
        let len: f64 = {
            let mut pts = vec![(0.0, 0.0)];
            pts.extend(s.via.iter().copied());
            pts.push((to.x, to.y));
            pts.windows(2)
                .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
                .sum()
        };
        println!(
            "path tracking {direction:?} {name}: worst cross-track {:.0} mm (bound {:.0} mm), end reached {} after {:.1} s \
             ({:.2} m/s mean along {:.1} m), final distance to the end {:.0} mm",
            xt * 1e3,
            bound * 1e3,
            sum.reached,
            sum.time_s,
            len / sum.time_s,
            len,
            sum.final_position_error_m * 1e3
        );
        if !(sum.reached
            && xt < bound
            && sum.final_position_error_m < cfg.control.via_tolerance_m + 0.05)
        {
            failures.push(format!("{name}: {sum}"));
        }
        // The vehicle drove the way it was told.
        let moving: Vec<f64> = r
            .trajectory
            .iter()
            .map(|t| t.v_mps)
            .filter(|v| v.abs() > 0.05)
            .collect();
        let wrong = moving
            .iter()
            .filter(|v| v.signum() != direction.sign())
            .count();
        if wrong * 50 > moving.len() {
            failures.push(format!(
                "{name}: {wrong} of {} moving samples in the wrong direction",
                moving.len()
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn forward_along_straight_l_and_s_paths() {
    run_shape(Direction::Forward);
}

#[test]
fn backward_along_straight_l_and_s_paths() {
    run_shape(Direction::Backward);
}
