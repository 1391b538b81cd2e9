//! The pallet mission end to end, as real processes: `forkmesh up --sim
//! --mission` starts the whole mesh (simulator with the camera's view, the
//! drivers, PLC bridge, action, camera, deliberative, sequencer), runs the
//! mission to its end and writes the JSON summary these tests read.

use harness::{MISSION_TIMEOUT_S, TestMesh, repo_root};
use serde_json::Value;
use shared::msg::SeqState;
use shared::topics;
use std::time::{Duration, Instant};

fn start(name: &str, mission: &str) -> TestMesh {
    let mut t = TestMesh::new(name);
    t.start_mission(&repo_root().join(mission));
    t
}

fn trace(v: &Value) -> Vec<String> {
    v["fsm_trace"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["state"].as_str().unwrap().to_string())
        .collect()
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("summary has no number `{key}`:\n{v:#}"))
}

/// `needle` appears in `hay` in this order (not necessarily adjacent).
fn in_order(hay: &[String], needle: &[&str]) -> bool {
    let mut it = hay.iter();
    needle.iter().all(|n| it.any(|h| h == n))
}

fn assert_placed(v: &Value) {
    assert_eq!(num(v, "collisions"), 0.0, "{v:#}");
    assert_eq!(num(v, "tasks_completed"), 1.0, "{v:#}");
    let pos = num(v, "pallet_position_error_m");
    let head = num(v, "pallet_heading_error_rad");
    assert!(
        pos < 0.05,
        "pallet placed {pos:.3} m from the station\n{v:#}"
    );
    assert!(
        head < 2f64.to_radians(),
        "pallet placed {:.2} deg off\n{v:#}",
        head.to_degrees()
    );
}

#[test]
fn the_paper_mission_picks_and_places_the_pallet_without_a_collision() {
    let mut t = start("mission_paper", "config/missions/paper.toml");
    let v = t.finish_mission();
    assert_placed(&v);
    let t = trace(&v);
    // The pick-up with the obstacle on the way, then the transfer and unload.
    assert!(
        in_order(
            &t,
            &[
                "path-tracking",
                "collision-avoidance",
                "configuration-control",
                "measuring",
                "engaging",
                "fork-up",
                "retreating",
                "path-tracking",
                "configuration-control",
                "fork-up",
                "placing",
                "fork-down",
                "retreating",
            ]
        ),
        "{t:?}"
    );
    assert!(num(&v, "mission_time_s") > num(&v, "lower_bound_time_s"));
}

#[test]
fn the_blocked_mission_replans_round_the_other_aisle_and_completes() {
    let mut t = start("mission_blocked", "config/missions/blocked.toml");
    let v = t.finish_mission();
    assert_placed(&v);
    assert!(num(&v, "replans") >= 1.0, "{v:#}");
    let t = trace(&v);
    assert!(
        in_order(
            &t,
            &[
                "collision-avoidance",
                "planning",
                "path-tracking",
                "measuring"
            ]
        ),
        "{t:?}"
    );
}

#[test]
fn an_estop_stops_the_vehicle_and_the_mission_resumes_after_the_reset() {
    let mut t = start("mission_estop", "config/missions/estop.toml");
    let obs = t.observer();
    let vehicle = obs.subscriber(topics::VEHICLE).unwrap();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    // Follow the run: when the e-stop is seen, the true speed must reach zero.
    let (mut pressed, mut stopped_after) = (None::<Instant>, None::<Duration>);
    let deadline = Instant::now() + Duration::from_secs(MISSION_TIMEOUT_S);
    while Instant::now() < deadline && stopped_after.is_none() {
        if let Some(v) = vehicle.latest().unwrap()
            && v.estop
            && pressed.is_none()
        {
            pressed = Some(Instant::now());
        }
        if let (Some(at), Some(tr)) = (pressed, truth.latest().unwrap())
            && tr.v_mps.abs() < 0.01
        {
            stopped_after = Some(at.elapsed());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let stopped = stopped_after.expect("the e-stop was never seen");
    // The PLC cuts the drive at once; the vehicle coasts to rest on its
    // rolling friction from at most 0.8 m/s.
    assert!(
        stopped < Duration::from_millis(2500),
        "at rest {stopped:?} after the e-stop"
    );
    let v = t.finish_mission();
    assert_placed(&v);
    let t = trace(&v);
    assert!(
        in_order(&t, &["fault", "path-tracking", "fork-down"]),
        "{t:?}"
    );
}

/// `forkmesh task` against a running mesh: a task it cannot do is refused
/// with the reason, a good one is accepted and run, `--cancel` stops it.
#[test]
fn tasks_from_the_command_line_are_checked_run_and_cancelled() {
    let mut t = TestMesh::new("mission_cli");
    t.spawn_args("up", &["up", "--sim"]);
    let obs = t.observer();
    let states = obs.subscriber(topics::SEQUENCER_STATE).unwrap();
    let run = |args: &[&str]| t.output(args, "task");
    // The deliberative layer answers once the mesh is up.
    let deadline = Instant::now() + Duration::from_secs(60);
    let (ok, text) = loop {
        let r = run(&[
            "task", "--pallet", "P9", "--from", "pickup", "--to", "drop", "--wait-s", "2",
        ]);
        if !r.1.contains("no answer") || Instant::now() > deadline {
            break r;
        }
    };
    assert!(
        !ok && text.contains("unknown pallet `P9`"),
        "{text}\n{}",
        t.logs()
    );
    let (ok, text) = run(&["task", "--pallet", "P1", "--from", "drop", "--to", "pickup"]);
    assert!(!ok && text.contains("is not at `drop`"), "{text}");
    let (ok, text) = run(&["task", "--pallet", "P1", "--from", "pickup", "--to", "drop"]);
    assert!(ok && text.contains("accepted"), "{text}");
    // The sequencer starts it: path tracking toward the pick-up.
    let moving = harness::wait_until(Duration::from_secs(30), || {
        states
            .drain()
            .unwrap()
            .into_iter()
            .find(|s| SeqState::try_from(s.state) == Ok(SeqState::PathTracking))
    });
    assert!(moving.is_some(), "the task never ran\n{}", t.logs());
    let (ok, text) = run(&["task", "--cancel"]);
    assert!(ok && text.contains("cancelled"), "{text}");
    let idle = harness::wait_until(Duration::from_secs(10), || {
        states
            .drain()
            .unwrap()
            .into_iter()
            .find(|s| SeqState::try_from(s.state) == Ok(SeqState::Idle))
    });
    assert!(
        idle.is_some(),
        "the cancelled task still runs\n{}",
        t.logs()
    );
}

/// Two pallets side by side at the pick-up, with tags 3 and 7, neither
/// vehicle.toml's `camera.tag_id` (1): the task names P1 (tag 3), the camera
/// measures that one and the truck engages and lifts it, the other standing
/// where it stood. Before, the camera looked for tag 1 only and the task
/// failed at the pick-up (no valid estimate within `camera_timeout_s`). The
/// short mission's task, from 4 m before the pick-up, followed until the load
/// is on the fork (the transfer is the other tests').
#[test]
fn of_two_pallets_side_by_side_the_task_s_own_tag_is_engaged() {
    let mut t = TestMesh::new("mission_tags");
    let short = t.short_mission();
    let map_file = t.dir.join("map.toml");
    let map = std::fs::read_to_string(&map_file).unwrap();
    let pallets = r#"pallets = [
  { name = "P1", station = "pickup", tag_id = 1 },
]"#;
    assert!(map.contains(pallets), "the warehouse map's pallets changed");
    let map = map
        .replace(
            pallets,
            r#"pallets = [
  { name = "P1", station = "pickup", tag_id = 3 },
  { name = "P2", station = "beside", tag_id = 7 },
]"#,
        )
        .replace(
            "stations = [\n",
            "stations = [\n  { name = \"beside\", x_m = 27.5, y_m = 10.3, theta_rad = 0.0, z_m = 0.0 },\n",
        );
    std::fs::write(&map_file, map).unwrap();
    let obs = t.observer();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    let states = obs.subscriber(topics::SEQUENCER_STATE).unwrap();
    t.start_mission(&short);
    let lifted = harness::wait_until(Duration::from_secs(240), || {
        let tr = truth.latest().unwrap()?;
        let p = tr.pallets();
        (p.len() == 2 && p[0].carried && p[0].z_m > 0.05).then_some(tr)
    });
    let engaged = states
        .drain()
        .unwrap()
        .into_iter()
        .map(|s| s.engage_attempts)
        .max();
    t.signal("up", libc::SIGINT);
    let _ = t.wait_exit("up", Duration::from_secs(30));
    let tr = lifted.unwrap_or_else(|| panic!("P1 was never lifted\n{}", t.logs()));
    let p = tr.pallets();
    assert_eq!((p[0].tag_id, p[1].tag_id), (3, 7));
    assert!(
        !p[1].carried && (p[1].x_m, p[1].y_m) == (27.5, 10.3),
        "{tr:?}"
    );
    assert_eq!(tr.collisions, 0, "{tr:?}");
    assert_eq!(engaged, Some(1), "one engagement, no miss\n{}", t.logs());
}

/// A wall across the whole open end of the warehouse, 0.55 m ahead of the
/// tines as the truck sets off, for 3 s (people walking across): collision
/// avoidance finds no way round and says blocked, and the sequencer waits
/// (`mission.blocked_hold_s`, 5 s) instead of replanning at once; the truck
/// stands, then goes on to the pick-up with no replan. With the hold at 0
/// (TO on the first blocked report, as before) this test failed: 17 replans
/// in those 3 s.
#[test]
fn people_crossing_the_way_are_waited_for_not_replanned_round() {
    let mut t = TestMesh::new("mission_crossing");
    let short = t.short_mission();
    let mut mission = std::fs::read_to_string(&short).unwrap();
    mission.push_str(
        "\n[[event]]\nkind = \"wall\"\nname = \"people crossing\"\n\
         at_s = 2.0\npoints = [[22.9, 0.0], [22.9, 18.0]]\nfor_s = 3.0\n",
    );
    std::fs::write(&short, mission).unwrap();
    let obs = t.observer();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    let states = obs.subscriber(topics::SEQUENCER_STATE).unwrap();
    t.start_mission(&short);
    let (mut seen, mut stood_since, mut stood_s) = (Vec::new(), None, 0.0f64);
    let measuring = harness::wait_until(Duration::from_secs(240), || {
        if let Some(tr) = truth.latest().unwrap() {
            let avoiding = seen.last() == Some(&SeqState::CollisionAvoidance);
            if avoiding && tr.v_mps.abs() < 0.01 {
                let since = *stood_since.get_or_insert(tr.stamp_ns);
                stood_s = stood_s.max(tr.stamp_ns.saturating_sub(since) as f64 * 1e-9);
            } else {
                stood_since = None;
            }
        }
        let mut found = None;
        for s in states.drain().unwrap() {
            let state = SeqState::try_from(s.state).expect("a checked sample names a state");
            if seen.last() != Some(&state) {
                seen.push(state);
            }
            if state == SeqState::Measuring {
                found = Some(s);
            }
        }
        found
    });
    t.signal("up", libc::SIGINT);
    let _ = t.wait_exit("up", Duration::from_secs(30));
    let s = measuring.unwrap_or_else(|| panic!("never measured: {seen:?}\n{}", t.logs()));
    assert!(
        seen.contains(&SeqState::CollisionAvoidance),
        "the wall was never avoided: {seen:?}"
    );
    assert_eq!(s.replan_requests, 0, "{seen:?}\n{}", t.logs());
    assert!(!seen.contains(&SeqState::Failed), "{seen:?}\n{}", t.logs());
    assert!(
        stood_s > 1.0,
        "the truck stood {stood_s:.2} s in collision avoidance: {seen:?}"
    );
}
