//! Several trucks in one simulated world, end to end: `forkmesh fleet sim`
//! starts the world (one simulator serving every truck, each with its own
//! devices and domain), one `forkmesh up --fleet` mesh per truck and the
//! fleet manager over Zenoh on loopback, gives the manager the mission's
//! tasks and writes its summary. The map is config/maps/fleet.toml; the
//! trucks start at its parking places.

use harness::TestMesh;
use serde_json::Value as Json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A mission of these tasks on the fleet map, in the test's folder.
fn mission(t: &TestMesh, tasks: &[(&str, &str, &str)]) -> PathBuf {
    let map = harness::repo_root().join("config/maps/fleet.toml");
    let mut text = format!("name = \"{}\"\nmap = \"{}\"\n", t.name, map.display());
    for (pallet, from, to) in tasks {
        text += &format!("\n[[task]]\npallet = \"{pallet}\"\nfrom = \"{from}\"\nto = \"{to}\"\n");
    }
    let file = t.dir.join("mission.toml");
    std::fs::write(&file, text).unwrap();
    file
}

/// Run `fleet sim` to its end: its summary and the run's folder.
fn fleet_sim(
    t: &TestMesh,
    vehicles: usize,
    mission: &Path,
    timeout_s: u32,
    extra: &[&str],
) -> (Json, PathBuf, String) {
    let run = t.dir.join("run");
    let summary = t.dir.join("summary.json");
    let started = Instant::now();
    let (vehicles, timeout_s) = (vehicles.to_string(), timeout_s.to_string());
    let mut args = vec![
        "fleet",
        "sim",
        "--vehicles",
        &vehicles,
        "--mission",
        mission.to_str().unwrap(),
        "--summary",
        summary.to_str().unwrap(),
        "--dir",
        run.to_str().unwrap(),
        "--keep",
        "--timeout-s",
        &timeout_s,
    ];
    args.extend(extra);
    let (ok, text) = t.output(&args, "fleet-sim");
    eprintln!(
        "fleet sim ran {:.0} s\n{text}",
        started.elapsed().as_secs_f64()
    );
    let json = std::fs::read_to_string(&summary)
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or_else(|| panic!("no summary (ok {ok})\n{text}"));
    (json, run, text)
}

/// Nothing of the run is left: no process of its domains.
fn none_left(run: &Path) {
    let out = std::process::Command::new("pgrep")
        .args(["-af", &run.display().to_string()])
        .output()
        .unwrap();
    let left = String::from_utf8_lossy(&out.stdout);
    assert!(left.trim().is_empty(), "left running: {left}");
}

#[test]
fn two_trucks_on_crossing_routes_one_waits_at_a_node_both_done_no_collision() {
    let t = TestMesh::new("fleet_world_cross");
    // P3 from the south face of rack_sw to rack_ne's south face, P4 from
    // rack_ne's north face to rack_sw's north face: both ways go through
    // the centre cross aisle and its middle node m_c.
    let m = mission(&t, &[("P3", "a0", "b2"), ("P4", "b3", "a1")]);
    let (s, run, text) = fleet_sim(&t, 2, &m, 400, &[]);
    none_left(&run);
    assert_eq!(s["all_done"], true, "{s:#}\n{text}");
    assert_eq!(s["collisions"], 0, "{s:#}");
    for task in s["tasks"].as_array().unwrap() {
        let e = task["error_m"].as_f64().unwrap();
        assert!(e < 0.05, "{} {e:.3} m from {}", task["pallet"], task["to"]);
    }
    let vehicles = s["vehicles"].as_array().unwrap();
    assert!(
        vehicles.iter().all(|v| v["tasks_done"] == 1),
        "each truck did one: {s:#}"
    );
    let waits: u64 = vehicles.iter().map(|v| v["waits"].as_u64().unwrap()).sum();
    assert!(waits >= 1, "one truck waited for the other: {s:#}");
    // Every wait was at a node: a state stopped with its next edge not
    // released stands within 1.5 m of the node it reached last (reach_m
    // 1 m, and the stop), and the edge it stopped before was nobody's
    // else (the other truck never held it at the same time is the
    // manager's promise; here: the truck stood at a node, not in a lane).
    let wire = run.join("messages");
    for serial in ["fm01", "fm02"] {
        let states = harness::manager_messages(&wire, "state", Some(serial));
        assert!(!states.is_empty(), "no state of {serial}");
        let orders = harness::manager_messages(&wire, "order", Some(serial));
        let node_at = |id: &str| {
            orders.iter().find_map(|o| {
                o["nodes"].as_array().unwrap().iter().find_map(|n| {
                    (n["nodeId"] == id).then(|| {
                        let p = &n["nodePosition"];
                        (p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap())
                    })
                })
            })
        };
        for st in &states {
            let waiting = st["driving"] == false
                && st["edgeStates"]
                    .as_array()
                    .unwrap()
                    .first()
                    .is_some_and(|e| e["released"] == false);
            if !waiting {
                continue;
            }
            let last = st["lastNodeId"].as_str().unwrap();
            let Some((x, y)) = node_at(last) else {
                continue;
            };
            let p = &st["agvPosition"];
            let d = (p["x"].as_f64().unwrap() - x).hypot(p["y"].as_f64().unwrap() - y);
            assert!(d < 1.5, "{serial} waited {d:.2} m from `{last}`: {st:#}");
        }
    }
}

/// The shipped fleet mission: 3 trucks, 6 crossing moves. Three debug
/// meshes and the world do not fit this 2-core machine beside other work
/// (docs/fleet.md), so it runs in release, by hand:
/// `cargo test --release -p forkmesh-tests --test fleet_world -- --ignored`.
#[test]
#[ignore = "three meshes: release, by hand (docs/fleet.md)"]
fn three_trucks_do_the_fleet_mission_every_pallet_within_5_cm_no_collision() {
    let t = TestMesh::new("fleet_world_three");
    let m = harness::repo_root().join("config/missions/fleet.toml");
    let (s, run, text) = fleet_sim(&t, 3, &m, 1500, &[]);
    none_left(&run);
    assert_eq!(s["all_done"], true, "{s:#}\n{text}");
    assert_eq!(s["collisions"], 0, "{s:#}");
    assert_eq!(s["tasks"].as_array().unwrap().len(), 6);
    for task in s["tasks"].as_array().unwrap() {
        let e = task["error_m"].as_f64().unwrap();
        assert!(e < 0.05, "{} {e:.3} m from {}", task["pallet"], task["to"]);
    }
}

#[test]
fn a_trucks_whole_mesh_killed_before_its_pick_is_lost_within_a_second_and_its_task_done_by_the_other()
 {
    let t = TestMesh::new("fleet_world_kill");
    // P4 waits at b3, off the north aisle: 7.5 m nearer fm02 (park2, under
    // the centre cross aisle) than fm01 (park1), so it goes to fm02.
    let m = mission(&t, &[("P4", "b3", "a1")]);
    let (s, run, text) = fleet_sim(&t, 2, &m, 400, &["--kill", "fm02@4"]);
    none_left(&run);
    let vehicles = s["vehicles"].as_array().unwrap();
    let fm02 = &vehicles[1];
    assert_eq!(fm02["serial"], "fm02");
    assert_eq!(fm02["connection"], "lost", "{s:#}\n{text}");
    let lost_after = fm02["lost_after_s"].as_f64().expect("seen lost");
    // The summary polls the manager every 200 ms: a bound from above.
    assert!(lost_after < 1.0, "lost {lost_after:.2} s after the kill");
    // The manager had sent fm02 the order (the task was under way), and
    // put it back in the queue for fm01 when fm02 was lost before its pick.
    let events = std::fs::read_to_string(run.join("manager.log")).unwrap();
    assert!(events.contains("fm02 order fm02-1"), "{events}");
    assert!(events.contains("task t1 back in the queue"), "{events}");
    assert_eq!(s["all_done"], true, "{s:#}\n{text}");
    assert_eq!(s["tasks"][0]["status"], "done by fm01", "{s:#}");
    assert_eq!(s["collisions"], 0, "{s:#}");
    let e = s["tasks"][0]["error_m"].as_f64().unwrap();
    assert!(e < 0.05, "P4 {e:.3} m from a1");
    assert_eq!(vehicles[0]["tasks_done"], 1, "{s:#}");
    // The picture of the run: both trucks' paths, named.
    let svg = std::fs::read_to_string(run.join("fleet.svg")).unwrap();
    shared::plot::check_xml(&svg).unwrap_or_else(|e| panic!("{e}"));
    assert!(svg.matches("<polyline").count() >= 2, "{svg}");
    for serial in ["fm01", "fm02"] {
        assert!(
            svg.contains(&format!(">{serial}<")),
            "{serial} not in the legend"
        );
    }
}
