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
fn fleet_sim(t: &TestMesh, vehicles: usize, mission: &Path) -> (Json, PathBuf, String) {
    let run = t.dir.join("run");
    let summary = t.dir.join("summary.json");
    let started = Instant::now();
    let (ok, text) = t.output(
        &[
            "fleet",
            "sim",
            "--vehicles",
            &vehicles.to_string(),
            "--mission",
            mission.to_str().unwrap(),
            "--summary",
            summary.to_str().unwrap(),
            "--dir",
            run.to_str().unwrap(),
            "--keep",
            "--timeout-s",
            "400",
        ],
        "fleet-sim",
    );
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
    let (s, run, text) = fleet_sim(&t, 2, &m);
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
