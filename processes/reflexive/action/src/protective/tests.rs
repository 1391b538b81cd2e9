use super::*;
use crate::control::testutil::vehicle_config;
use shared::msg::{SCAN_STEPS, Scan, scan_flags};

const MS: u64 = 1_000_000;

fn inputs<'a>(now_ns: u64, pose: Pose2, wish: Command, scan: &'a [(f64, f64)]) -> StepInputs<'a> {
    StepInputs {
        now_ns,
        dt_s: 0.05,
        pose,
        wish,
        previous: wish,
        measured_v_mps: wish.v_mps,
        scan,
        sensor: Some(pose.compose(0.3, 0.0, 0.0)),
        mute: None,
        v_limit_mps: 0.8,
    }
}

fn cmd(v: f64, steer: f64) -> Command {
    Command {
        v_mps: v,
        steer_rad: steer,
    }
}

/// A scan of `ranges` (every step the same) taken at `stamp_ns`.
fn scan(stamp_ns: u64, range_mm: u16) -> Scan {
    let mut s = Scan::zeroed();
    s.stamp_ns = stamp_ns;
    s.flags = scan_flags::VALID;
    s.count = SCAN_STEPS as u16;
    s.angle_min_rad = -2.0;
    s.angle_step_rad = (4.0 / (SCAN_STEPS - 1) as f64) as f32;
    s.ranges_mm = [range_mm; SCAN_STEPS];
    s
}

#[test]
fn a_stale_input_ramps_to_standstill_at_the_stop_deceleration() {
    let cfg = vehicle_config();
    let mut p = Protection::new(&cfg);
    let mut c = cmd(0.8, 0.3);
    let mut t = 0.0;
    while c.v_mps > 0.0 {
        let v = p.stale(c, 0.05);
        assert_eq!(v.stop, ProtectiveStop::Stale);
        assert!((c.v_mps - v.command.v_mps) <= cfg.safety.stop_decel_mps2 * 0.05 + 1e-12);
        assert_eq!(v.command.steer_rad, 0.3, "steering held");
        c = v.command;
        t += 0.05;
    }
    // 0.8 m/s at 0.6 m/s^2: 1.33 s.
    assert!((t - 0.8 / cfg.safety.stop_decel_mps2).abs() < 0.06, "{t}");
    let back = p.stale(cmd(-0.3, 0.0), 0.05).command;
    assert!(
        (back.v_mps + 0.27).abs() < 1e-9,
        "reversing ramps toward zero too"
    );
}

#[test]
fn something_ahead_within_the_stopping_distance_stops_the_truck_until_it_is_gone() {
    let cfg = vehicle_config();
    let mut p = Protection::new(&cfg);
    let pose = Pose2::new(5.0, 3.0, 0.0);
    let tips = 5.0 + cfg.geometry.front_m + cfg.geometry.fork_length_m;
    // 0.8 m/s: ~0.16 m of reaction + 0.53 m of braking + 0.15 m margin.
    let near = [(tips + 0.6, 3.0)];
    let far = [(tips + 1.5, 3.0)];
    let v = p.filter(&inputs(MS, pose, cmd(0.8, 0.0), &far));
    assert_eq!(v.stop, ProtectiveStop::None);
    let v = p.filter(&inputs(2 * MS, pose, cmd(0.8, 0.0), &near));
    assert_eq!(v.stop, ProtectiveStop::FieldFront);
    assert!(
        v.command.v_mps < 0.8 && v.command.v_mps > 0.7,
        "a ramp, {v:?}"
    );
    // Gone: held for HOLD_S, then released.
    let t1 = 2 * MS + (HOLD_S * 1e9) as u64 / 2;
    assert_eq!(
        p.filter(&inputs(t1, pose, cmd(0.8, 0.0), &[])).stop,
        ProtectiveStop::FieldFront
    );
    let t2 = 2 * MS + (HOLD_S * 1e9) as u64 + MS;
    assert_eq!(
        p.filter(&inputs(t2, pose, cmd(0.8, 0.0), &[])).stop,
        ProtectiveStop::None
    );
    // Slow, the same point is outside the field.
    let v = p.filter(&inputs(t2 + MS, pose, cmd(0.2, 0.0), &near));
    assert_eq!(v.stop, ProtectiveStop::None);
}

#[test]
fn the_bay_of_a_docking_move_is_muted_and_nothing_else() {
    let cfg = vehicle_config();
    let mut p = Protection::new(&cfg);
    let pose = Pose2::new(5.0, 3.0, 0.0);
    let tips = 5.0 + cfg.geometry.front_m + cfg.geometry.fork_length_m;
    // The goal 1.5 m ahead; the rack's face where the goal's carriage stops.
    let rack_face = [(tips + 0.55, 3.0), (tips + 0.55, 3.3)];
    let mut inp = inputs(MS, pose, cmd(0.6, 0.0), &rack_face);
    assert_eq!(p.filter(&inp).stop, ProtectiveStop::FieldFront);
    let mut p = Protection::new(&cfg);
    inp.mute = Some(Mute {
        at: Pose2::new(5.0 + 1.5, 3.0, 0.0),
        x0_m: cfg.geometry.front_m - 0.05,
        x1_m: cfg.geometry.front_m + cfg.geometry.fork_length_m + 0.5,
        half_width_m: 0.75,
    });
    assert_eq!(p.filter(&inp).stop, ProtectiveStop::None);
    // A leg between the tips and the bay: still seen.
    let leg = [(tips + 0.55, 3.0), (tips + 0.2, 3.1)];
    inp.scan = &leg;
    assert_eq!(p.filter(&inp).stop, ProtectiveStop::FieldFront);
}

#[test]
fn reversing_is_capped_and_refused_into_space_never_seen_free() {
    let cfg = vehicle_config();
    let mut p = Protection::new(&cfg);
    let pose = Pose2::new(5.0, 3.0, 0.0);
    let v = p.filter(&inputs(MS, pose, cmd(-0.8, 0.0), &[]));
    assert!(v.capped);
    assert_eq!(v.stop, ProtectiveStop::RearUnseen, "nothing was ever seen");
    // Seen free from a pose facing the other way, 3 m of free space.
    let facing_back = Pose2::new(5.0, 3.0, std::f64::consts::PI);
    p.on_scan(facing_back.compose(0.3, 0.0, 0.0), &scan(2 * MS, 3000));
    // (the refusal is held for HOLD_S after it clears)
    let t = (HOLD_S * 1e9) as u64 + 2 * MS;
    let v = p.filter(&inputs(t, pose, cmd(-0.8, 0.0), &[]));
    assert_eq!(v.stop, ProtectiveStop::None);
    assert!(
        (v.command.v_mps + p.reverse_max_mps()).abs() < 1e-12,
        "{v:?}"
    );
    // Too long ago.
    let late = 2 * MS + (cfg.safety.seen_keep_s * 1e9) as u64 + MS;
    let v = p.filter(&inputs(late, pose, cmd(-0.3, 0.0), &[]));
    assert_eq!(v.stop, ProtectiveStop::RearUnseen);
}

#[test]
fn something_seen_behind_stops_a_reversing_truck() {
    let cfg = vehicle_config();
    let mut p = Protection::new(&cfg);
    let pose = Pose2::new(5.0, 3.0, 0.0);
    let facing_back = Pose2::new(5.0, 3.0, std::f64::consts::PI);
    // The wall behind is 0.1 m past the rear bumper.
    let rear = cfg.geometry.rear_m;
    let range = ((rear - 0.3 + 0.1) * 1000.0) as u16;
    p.on_scan(facing_back.compose(0.3, 0.0, 0.0), &scan(2 * MS, range));
    let v = p.filter(&inputs(3 * MS, pose, cmd(-0.3, 0.0), &[]));
    assert_eq!(v.stop, ProtectiveStop::FieldRear);
    // Forward is free to go.
    let mut p2 = Protection::new(&cfg);
    p2.on_scan(facing_back.compose(0.3, 0.0, 0.0), &scan(2 * MS, range));
    assert_eq!(
        p2.filter(&inputs(3 * MS, pose, cmd(0.3, 0.0), &[])).stop,
        ProtectiveStop::None
    );
}

#[test]
fn the_rear_swinging_into_something_seen_earlier_stops_a_turn() {
    let cfg = vehicle_config();
    let mut p = Protection::new(&cfg);
    // Seen from the other side: a post now 8 cm beside the rear corner.
    let pose = Pose2::new(5.0, 3.0, 0.0);
    let post = (5.0 - 1.42, 3.0 + 0.5 + 0.08);
    let from = Pose2::new(post.0, post.1 + 2.0, -std::f64::consts::FRAC_PI_2);
    let mut s = scan(2 * MS, 0);
    // Only the ray straight ahead returns, 2 m.
    // (every other ray is traced: 340, not 341)
    s.ranges_mm[340] = 2000;
    s.angle_min_rad = -340.0 * s.angle_step_rad;
    p.on_scan(from, &s);
    assert_eq!(p.seen.at(post.0, post.1, 3 * MS), Seen::Occupied);
    // Straight on: the post stays beside. Steering hard: the rear swings into it.
    assert_eq!(
        p.filter(&inputs(3 * MS, pose, cmd(0.3, 0.0), &[])).stop,
        ProtectiveStop::None
    );
    let v = p.filter(&inputs(4 * MS, pose, cmd(0.3, 1.2), &[]));
    assert_eq!(v.stop, ProtectiveStop::FieldFront, "{v:?}");
}

/// Seen on the paper mission: backing out of the rack with the fork still in
/// the bay and the wheel a hair off straight, the rack's face beside the
/// fork tines came millimetres closer over the sweep and stopped the truck
/// for good. Approaching by less than APPROACH_M is not toward it.
#[test]
fn backing_out_of_a_bay_past_the_rack_face_is_not_a_hit() {
    let cfg = vehicle_config();
    let mut p = Protection::new(&cfg);
    // Facing -y at (14, 9), the fork in the rack whose face is y = 8.2.
    let pose = Pose2::new(14.0, 9.0, -std::f64::consts::FRAC_PI_2);
    // Seen from the aisle earlier: free behind, the face occupied.
    let from = Pose2::new(14.0, 11.8, -std::f64::consts::FRAC_PI_2);
    p.on_scan(from, &scan(MS, 3600));
    let mut face = Scan::zeroed();
    face.stamp_ns = 2 * MS;
    face.flags = scan_flags::VALID;
    face.count = 1;
    for (k, dx) in [-0.58f64, -0.55, 0.55, 0.58].iter().enumerate() {
        let (dx, dy) = (*dx, 11.8 - 8.2);
        let mut s = face;
        s.angle_min_rad = -(dx.atan2(dy) as f32);
        s.ranges_mm[0] = (dx.hypot(dy) * 1000.0) as u16;
        s.stamp_ns = 2 * MS + k as u64;
        p.on_scan(from, &s);
    }
    let v = p.filter(&inputs(3 * MS, pose, cmd(-0.4, 0.004), &[]));
    assert_eq!(v.stop, ProtectiveStop::None, "{v:?}");
}
