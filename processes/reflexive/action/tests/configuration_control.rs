//! Configuration control (11)-(14) in closed loop against the vehicle model
//! (PLC lag, friction dead band, NAV200 noise and rate, odometry), over grids
//! of start configurations with the goal in front and behind: every run must
//! end within 2 cm and 1 degree of the goal (the true pose, after the vehicle
//! came to rest). Run with --nocapture for the statistics.

mod common;

use action::control::{Direction, Pose2};
use action::offline::{LawKind, run};
use shared::geometry::wrap;

/// The goal frame is deliberately not the world frame.
const GOAL: Pose2 = Pose2::new(2.0, -1.0, 0.7);

fn grid(behind: bool) -> Vec<(f64, f64, f64)> {
    let mut out = Vec::new();
    for &d in &[1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0] {
        for &lam in &[-30.0f64, -15.0, 0.0, 15.0, 30.0] {
            for &th in &[-60.0f64, -45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0, 60.0] {
                let s = if behind { 1.0 } else { -1.0 };
                out.push((
                    s * d * lam.to_radians().cos(),
                    s * d * lam.to_radians().sin(),
                    th.to_radians(),
                ));
            }
        }
    }
    out
}

fn run_grid(behind: bool) {
    let cfg = common::config();
    let tol_m = cfg.control.goal_tolerance_m;
    let tol_rad = cfg.control.goal_tolerance_rad;
    let mut failures = Vec::new();
    let (mut pos, mut head, mut times) = (Vec::new(), Vec::new(), Vec::new());
    let (mut retreats, mut switches, mut other_dir) = (0, 0, 0);
    let starts = grid(behind);
    for (i, &(x, y, th)) in starts.iter().enumerate() {
        let (wx, wy) = GOAL.to_world(x, y);
        let from = Pose2::new(wx, wy, wrap(GOAL.theta + th));
        let s = common::setup(
            LawKind::Configuration,
            from,
            GOAL,
            common::seed_base() + i as u64,
        );
        let r = run(&cfg, &s).expect("run");
        let sum = &r.summary;
        let expect = if behind {
            Direction::Backward
        } else {
            Direction::Forward
        };
        if sum.direction != expect {
            other_dir += 1;
        }
        switches += sum.direction_switches;
        retreats += r
            .trajectory
            .windows(2)
            .filter(|w| w[0].cmd_v_mps * w[1].cmd_v_mps < 0.0)
            .count();
        pos.push(sum.final_position_error_m);
        head.push(sum.final_heading_error_rad.abs());
        times.push(sum.time_s);
        if sum.final_position_error_m > 0.015 || sum.final_heading_error_rad.abs() > 0.0095 {
            println!(
                "  close call from ({x:.2}, {y:.2}, {:.0} deg): {sum}",
                th.to_degrees()
            );
        }
        let ok = sum.reached
            && sum.final_position_error_m < tol_m
            && sum.final_heading_error_rad.abs() < tol_rad;
        if !ok {
            failures.push(format!(
                "start (goal frame) ({x:.2}, {y:.2}, {:.0} deg): {sum}",
                th.to_degrees()
            ));
        }
    }
    let (pm, px) = common::median_max(&pos);
    let (hm, hx) = common::median_max(&head);
    let (tm, tx) = common::median_max(&times);
    println!(
        "configuration control, goal {}: {} runs, position error median {:.1} mm worst {:.1} mm, \
         heading error median {:.3} deg worst {:.3} deg, time to goal median {:.1} s worst {:.1} s, \
         {} started in the other direction (goal beside), {} direction switches, {} reversals of the speed command",
        if behind { "behind" } else { "in front" },
        starts.len(),
        pm * 1e3,
        px * 1e3,
        hm.to_degrees(),
        hx.to_degrees(),
        tm,
        tx,
        other_dir,
        switches,
        retreats,
    );
    assert!(
        failures.is_empty(),
        "{} of {} runs missed 2 cm / 1 deg:\n{}",
        failures.len(),
        starts.len(),
        failures.join("\n")
    );
}

#[test]
fn forward_goals_in_front_end_within_2_cm_and_1_degree() {
    run_grid(false);
}

#[test]
fn backward_goals_behind_end_within_2_cm_and_1_degree() {
    run_grid(true);
}
