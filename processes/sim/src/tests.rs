//! The physics step with its parts together: mission events into the world
//! and the e-stop, pallets on the fork into the PLC's status and bumper.

use super::*;
use shared::config::{EventKind, Source};
use shared::msg::plc_status;
use std::path::Path;

const MAP: &str = r#"
name = "t"
start = { name = "s", x_m = 2.0, y_m = 2.0, theta_rad = 0.0 }
walls = [{ name = "box", points = [[0.0, 0.0], [12.0, 0.0], [12.0, 4.0], [0.0, 4.0]] }]
stations = [{ name = "pick", x_m = 8.0, y_m = 2.0, theta_rad = 0.0 }]
pallets = [{ name = "P1", station = "pick", tag_id = 1 }]
"#;

fn sim() -> Sim {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/vehicle.toml");
    let cfg = VehicleConfig::load(&file).expect("config/vehicle.toml");
    let map = Source::from_text(Path::new("t"), MAP).parse(&[]).unwrap();
    Sim::new(cfg, map)
}

fn event(kind: EventKind) -> EventSpec {
    EventSpec {
        name: "e".into(),
        ..EventSpec::of(kind)
    }
}

const DT: f64 = 0.001;

/// Step from `t0` for `secs`, the PLC every 10 ms; the time reached.
fn run_for(sim: &Sim, t0: f64, secs: f64) -> f64 {
    let n = (secs / DT).round() as usize;
    for k in 0..n {
        sim.step(t0 + k as f64 * DT, DT, k % 10 == 0);
    }
    t0 + n as f64 * DT
}

/// Straight ahead along +x from the start.
fn ray(sim: &Sim, y: f64, t: f64) -> Option<f64> {
    sim.world.raycast(2.0, y, 0.0, 20.0, t)
}

#[test]
fn an_obstacle_appears_at_its_time_and_the_laser_sees_it() {
    let sim = sim().with_events(vec![EventSpec {
        at_s: Some(0.5),
        x_m: 5.0,
        y_m: 3.0,
        r_m: 0.3,
        ..event(EventKind::Obstacle)
    }]);
    let t = run_for(&sim, 0.0, 0.45);
    assert!(
        (ray(&sim, 3.0, t).unwrap() - 10.0).abs() < 1e-9,
        "the far wall"
    );
    let t = run_for(&sim, t, 0.1);
    assert!((ray(&sim, 3.0, t).unwrap() - 2.7).abs() < 1e-9);
}

#[test]
fn a_wall_event_blocks_the_passage() {
    let sim = sim().with_events(vec![EventSpec {
        near: Some([2.0, 2.0, 0.5]),
        points: vec![[6.0, 0.0], [6.0, 4.0]],
        ..event(EventKind::Wall)
    }]);
    assert!((ray(&sim, 1.0, 0.0).unwrap() - 10.0).abs() < 1e-9);
    run_for(&sim, 0.0, 0.01);
    assert!((ray(&sim, 1.0, 0.0).unwrap() - 4.0).abs() < 1e-9);
    assert!(!sim.world.line_of_sight((2.0, 1.0), (12.0, 1.0), 0.0));
}

#[test]
fn an_estop_event_presses_and_releases_the_button() {
    let sim = sim().with_events(vec![EventSpec {
        at_s: Some(0.2),
        for_s: Some(0.3),
        ..event(EventKind::Estop)
    }]);
    let t = run_for(&sim, 0.0, 0.1);
    assert!(!sim.lock().estop);
    let t = run_for(&sim, t, 0.2);
    assert!(sim.lock().estop);
    assert!(sim.truth(1).plc_status & plc_status::ESTOP != 0);
    run_for(&sim, t, 0.3);
    assert!(!sim.lock().estop);
}

/// The vehicle with its carriage `gap_m` before the pallet's face (x = 8),
/// the fork at `fork_m`, driven at `v_mps` with the fork going to `lift_m`.
fn place(sim: &Sim, gap_m: f64, fork_m: f64, v_mps: f64, lift_m: f64) {
    let mut s = sim.lock();
    s.vehicle.state.x_m = 8.0 - gap_m - sim.cfg.geometry.front_m;
    s.vehicle.state.fork_m = fork_m;
    s.plc_out.setpoints = Setpoints {
        v_mps,
        steer_rad: 0.0,
        fork_m: lift_m,
    };
}

#[test]
fn a_pallet_engaged_and_lifted_is_carried_and_the_load_sensor_sees_it() {
    let sim = sim();
    place(&sim, 1.2, 0.045, 0.3, 0.045);
    // Steps without a PLC cycle keep the set-points placed.
    for k in 0..4000 {
        sim.step(k as f64 * DT, DT, false);
        if sim.lock().vehicle.state.x_m >= 8.0 - 0.02 - 0.35 {
            break;
        }
    }
    {
        let mut s = sim.lock();
        s.plc_out.setpoints = Setpoints {
            fork_m: 0.15,
            ..Default::default()
        };
    }
    for k in 0..2000 {
        sim.step(4.0 + k as f64 * DT, DT, false);
    }
    let truth = sim.truth(1);
    assert!(
        truth.pallets()[0].carried && truth.pallets()[0].engaged,
        "{truth:?}"
    );
    assert_eq!(truth.pallet_strikes, 0);
    assert!((truth.pallets()[0].z_m - (truth.fork_m + 0.05 - 0.122)).abs() < 1e-9);
    assert!(truth.pallets()[0].z_m > 0.05);
    // The PLC reports the load at its next cycle.
    sim.step(6.0, DT, true);
    assert!(sim.truth(2).plc_status & plc_status::LOAD != 0);
}

#[test]
fn tines_below_the_pockets_strike_stop_the_vehicle_and_latch_the_bumper() {
    let sim = sim();
    place(&sim, 1.2, 0.0, 0.3, 0.0);
    for k in 0..4000 {
        sim.step(k as f64 * DT, DT, false);
    }
    let truth = sim.truth(1);
    assert_eq!(
        (truth.pallet_strikes, truth.collisions),
        (1, 1),
        "{truth:?}"
    );
    let tips = truth.x_m + 0.35 + 1.0;
    assert!(
        tips <= 8.05 && tips > 8.0,
        "stopped at the face: tips at {tips}"
    );
    assert!(!truth.pallets()[0].carried && truth.pallets()[0].x_m == 8.0);
    // The strike was one step's contact: the PLC still latches it.
    sim.step(4.0, DT, true);
    let s = sim.lock();
    assert!(s.plc_out.status & plc_status::BUMPER_FRONT != 0);
    assert!(!s.plc_out.motors_enabled);
}

/// Before: the truth carried the map's first pallet only, always on its
/// station. After: every pallet, with its tag, where its offset puts it.
#[test]
fn the_truth_carries_every_pallet_where_it_stands() {
    let text = MAP.replace(
        "stations = [{ name = \"pick\", x_m = 8.0, y_m = 2.0, theta_rad = 0.0 }]\npallets = [{ name = \"P1\", station = \"pick\", tag_id = 1 }]",
        "stations = [\n  { name = \"pick\", x_m = 8.0, y_m = 2.0, theta_rad = 0.0 },\n  { name = \"rack\", x_m = 10.0, y_m = 3.0, theta_rad = 1.5708, z_m = 0.8 },\n]\npallets = [\n  { name = \"P1\", station = \"pick\", tag_id = 1 },\n  { name = \"P2\", station = \"rack\", tag_id = 9, offset = [0.1, -0.05, 0.03] },\n]",
    );
    assert_ne!(text, MAP);
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/vehicle.toml");
    let cfg = VehicleConfig::load(&file).unwrap();
    let src = Source::from_text(Path::new("t"), &text);
    let map: Map = src.parse(&[]).unwrap();
    map.validate(&src).unwrap();
    let truth = Sim::new(cfg, map).truth(1);
    let p = truth.pallets();
    assert_eq!(p.len(), 2, "{truth:?}");
    assert_eq!((p[0].tag_id, p[0].x_m, p[0].y_m), (1, 8.0, 2.0));
    assert_eq!(
        (p[1].tag_id, p[1].x_m, p[1].y_m, p[1].z_m),
        (9, 10.1, 2.95, 0.8)
    );
    assert!((p[1].theta_rad - 1.6008).abs() < 1e-9);
    shared::validate::Validate::check(&truth).unwrap();
}

/// Two trucks of one world on the test map: truck 0 at the start, truck 1
/// at `at1`; one set of pallets.
fn two_trucks(at1: Pose2) -> [Sim; 2] {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/vehicle.toml");
    let cfg = VehicleConfig::load(&file).unwrap();
    let map: Map = Source::from_text(Path::new("t"), MAP).parse(&[]).unwrap();
    let at0 = Pose2::new(2.0, 2.0, 0.0);
    let outline = outline_of(&cfg.geometry);
    let bodies = Arc::new(Bodies::new(vec![(outline, at0), (outline, at1)]));
    let pallets = Pallets::from_map(&map, Fork::from_geometry(&cfg.geometry));
    let pallets = Arc::new(Mutex::new(pallets));
    let truck = |i: usize, at: Pose2| {
        let world = World::shared(map.clone(), bodies.clone(), i);
        Sim::with_world(cfg.clone(), world, at, i, pallets.clone())
    };
    [truck(0, at0), truck(1, at1)]
}

#[test]
fn a_truck_driven_into_another_stops_there_with_one_truck_collision() {
    // Truck 1 stands across the aisle 3 m ahead, clear of the pallet.
    let [a, b] = two_trucks(Pose2::new(5.5, 2.0, std::f64::consts::FRAC_PI_2));
    a.lock().plc_out.setpoints = Setpoints {
        v_mps: 0.3,
        steer_rad: 0.0,
        fork_m: 0.0,
    };
    for k in 0..15000 {
        let t = k as f64 * DT;
        a.step(t, DT, false);
        b.step(t, DT, false);
    }
    let (ta, tb) = (a.truth(1), b.truth(1));
    // Stopped at truck 1's side (x = 5.0): its front 0.4 m ahead of O_b.
    let front = ta.x_m + a.cfg.geometry.front_m;
    assert!(front <= 5.0 + 1e-6 && front > 4.95, "front at {front}");
    assert_eq!(ta.collisions, 1, "{ta:?}");
    assert_eq!(a.lock().truck_collisions, 1);
    // Counted once, by the truck that moved into the other: truck 0 is put
    // back short of truck 1 each step, so truck 1 never overlaps it.
    assert_eq!(tb.collisions, 0, "{tb:?}");
    assert_eq!((tb.x_m, tb.y_m), (5.5, 2.0), "truck 1 was not pushed");
}

#[test]
fn a_pallet_taken_by_one_truck_is_carried_in_the_others_truth() {
    let [a, b] = two_trucks(Pose2::new(2.0, 3.2, 0.0));
    place(&a, 1.2, 0.045, 0.3, 0.045);
    for k in 0..4000 {
        a.step(k as f64 * DT, DT, false);
        b.step(k as f64 * DT, DT, false);
        if a.lock().vehicle.state.x_m >= 8.0 - 0.02 - 0.35 {
            break;
        }
    }
    a.lock().plc_out.setpoints = Setpoints {
        fork_m: 0.15,
        ..Default::default()
    };
    for k in 0..2000 {
        let t = 4.0 + k as f64 * DT;
        a.step(t, DT, false);
        b.step(t, DT, false);
    }
    // The PLCs' next cycle reads the load sensors.
    a.step(6.0, DT, true);
    b.step(6.0, DT, true);
    let (ta, tb) = (a.truth(1), b.truth(1));
    assert!(ta.pallets()[0].carried && tb.pallets()[0].carried);
    assert_eq!(ta.pallets()[0].x_m, tb.pallets()[0].x_m);
    // Only the truck that carries it has a load.
    assert!(ta.plc_status & plc_status::LOAD != 0, "{ta:?}");
    assert!(tb.plc_status & plc_status::LOAD == 0, "{tb:?}");
}
