//! The fleet over Zenoh end to end, as real processes: the manager
//! (`forkmesh fleet run`) and one vehicle (`forkmesh up --sim --fleet`, its
//! own iceoryx2 domain), Zenoh in peer mode on loopback with no router, the
//! manager on a port of this test's own (multicast scouting is off, so
//! tests running side by side never meet). The vehicle starts in the aisle
//! 4 m before the pick-up (the short mission's map); vehicle.toml's sensor
//! periods (`up` without a mission applies no sensor profile: laser every
//! 100 ms, the fast one), the camera rendered.

use harness::pyenv::validate_vda5050;
use harness::{TestMesh, all_ready, pids, wait_until, warehouse_with_start};
use serde_json::Value as Json;
use shared::topics;
use std::time::{Duration, Instant};

const SERIAL: &str = "fm01";

/// A free loopback port for the manager (asked of the kernel, then let go).
fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

/// `forkmesh ARGS` to its end: (succeeded, stdout and stderr).
fn run(t: &TestMesh, args: &[&str]) -> (bool, String) {
    t.output(args, "cli")
}

fn status(t: &TestMesh, endpoint: &str) -> Option<Json> {
    let (ok, text) = run(t, &["fleet", "status", "--json", "--connect", endpoint]);
    let start = text.find('{')?;
    ok.then(|| serde_json::from_str(&text[start..]).ok())
        .flatten()
}

fn vehicle(s: &Json) -> &Json {
    s["vehicles"]
        .as_array()
        .unwrap()
        .iter()
        .find(|v| v["serial"] == SERIAL)
        .unwrap_or_else(|| panic!("no {SERIAL} in {s:#}"))
}

/// A pallet move from where the vehicle stands (`v4`) to a node not on
/// the map: a good pick, a drop at `nowhere`.
fn order_to_nowhere() -> String {
    let action = |kind: &str| {
        format!(
            r#"{{"actionType":"{kind}","actionId":"bad-{kind}","blockingType":"HARD","actionParameters":[{{"key":"loadId","value":"P1"}}]}}"#
        )
    };
    format!(
        r#"{{"headerId":1,"timestamp":"2026-12-22T05:00:00.000Z","version":"2.1.0","manufacturer":"forkmesh","serialNumber":"{SERIAL}","orderId":"bad-1","orderUpdateId":0,
"nodes":[{{"nodeId":"v4","sequenceId":0,"released":true,"actions":[]}},
{{"nodeId":"pickup","sequenceId":2,"released":true,"actions":[{}]}},
{{"nodeId":"nowhere","sequenceId":4,"released":true,"actions":[{}]}}],
"edges":[{{"edgeId":"v4-pickup","sequenceId":1,"released":true,"startNodeId":"v4","endNodeId":"pickup","actions":[]}},
{{"edgeId":"pickup-nowhere","sequenceId":3,"released":true,"startNodeId":"pickup","endNodeId":"nowhere","actions":[]}}]}}"#,
        action("pick"),
        action("drop")
    )
}

#[test]
fn a_task_given_to_the_manager_is_done_by_the_vehicle_over_zenoh_and_its_loss_is_seen() {
    let mut t = TestMesh::new("fleet");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let map = t.write_map(&warehouse_with_start(
        r#"start = { name = "aisle", x_m = 21.0, y_m = 11.8, theta_rad = 0.0 }"#,
    ));
    let wire = t.dir.join("messages");
    t.set(&format!("site.map=\"{}\"", map.display()))
        .set("sim.render_camera=true")
        .set(&format!("fleet.serial=\"{SERIAL}\""))
        .set(&format!("fleet.connect=[\"{endpoint}\"]"))
        .set("fleet.listen=[\"tcp/127.0.0.1:0\"]");
    t.spawn_args(
        "manager",
        &[
            "fleet",
            "run",
            "--map",
            map.to_str().unwrap(),
            "--vehicles",
            SERIAL,
            "--listen",
            &endpoint,
            "--messages",
            wire.to_str().unwrap(),
        ],
    );
    t.spawn_args("up", &["up", "--sim", "--fleet"]);
    let obs = t.observer();
    let truth = obs.subscriber(topics::SIM_TRUTH).unwrap();
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS).unwrap();

    // The vehicle joins at the node nearest its pose.
    let joined = wait_until(Duration::from_secs(90), || {
        status(&t, &endpoint).filter(|s| vehicle(s)["connection"] == "online")
    })
    .unwrap_or_else(|| panic!("the vehicle never joined\n{}", t.logs()));
    assert_eq!(vehicle(&joined)["node"], "v4", "{joined:#}");

    // An order with a node not on the map: rejected whole, the reason in
    // state.errors, the vehicle still without an order.
    let bad = t.dir.join("bad.json");
    std::fs::write(&bad, order_to_nowhere()).unwrap();
    let (ok, text) = run(
        &t,
        &[
            "fleet",
            "send",
            "--serial",
            SERIAL,
            "--connect",
            &endpoint,
            bad.to_str().unwrap(),
        ],
    );
    assert!(ok, "{text}");
    let rejected = wait_until(Duration::from_secs(20), || {
        harness::manager_messages(&wire, "state", None)
            .into_iter()
            .find(|s| {
                s["errors"].as_array().unwrap().iter().any(|e| {
                    e["errorDescription"]
                        .as_str()
                        .is_some_and(|d| d.contains("unknown node `nowhere`"))
                })
            })
    })
    .unwrap_or_else(|| panic!("no state rejects the order\n{}", t.logs()));
    let e = &rejected["errors"][0];
    assert_eq!(e["errorType"], "validationError", "{rejected:#}");
    assert!(
        e["errorReferences"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r["referenceKey"] == "orderId" && r["referenceValue"] == "bad-1"),
        "{rejected:#}"
    );
    assert_eq!(rejected["orderId"], "", "not taken: {rejected:#}");
    assert!(rejected["nodeStates"].as_array().unwrap().is_empty());
    assert!(rejected["actionStates"].as_array().unwrap().is_empty());

    // The task: the manager assigns it, the vehicle picks and places.
    let (ok, text) = run(
        &t,
        &[
            "fleet",
            "task",
            "--pallet",
            "P1",
            "--from",
            "pickup",
            "--to",
            "drop",
            "--connect",
            &endpoint,
        ],
    );
    assert!(ok && text.contains("queued"), "{text}");
    let done = wait_until(Duration::from_secs(harness::MISSION_TIMEOUT_S), || {
        std::thread::sleep(Duration::from_millis(500));
        status(&t, &endpoint).filter(|s| {
            s["tasks"]
                .as_array()
                .unwrap()
                .iter()
                .filter_map(|k| k["status"].as_str())
                .any(|k| k.starts_with("done") || k.starts_with("failed"))
        })
    })
    .unwrap_or_else(|| panic!("the task did not end\n{}", t.logs()));
    let task = &done["tasks"][0];
    assert_eq!(task["status"], format!("done by {SERIAL}"), "{done:#}");
    let v = vehicle(&done);
    assert_eq!(v["connection"], "online");
    assert_eq!(v["node"], "drop", "{done:#}");
    assert!(v["load"].is_null(), "{done:#}");
    assert!(
        v["order"].as_str().unwrap().starts_with("fm01-1"),
        "{done:#}"
    );

    // The simulator's truth: P1 on the drop station's rack level.
    let world =
        wait_until(Duration::from_secs(5), || truth.latest().unwrap()).expect("no simulator truth");
    let p = world.pallets()[0];
    let d = (p.x_m - 14.0).hypot(p.y_m - 8.2);
    assert!(
        !p.carried && d < 0.05 && (p.z_m - 0.4).abs() < 0.05,
        "P1 at ({:.3}, {:.3}, {:.3}), {d:.3} m from `drop`, carried {}",
        p.x_m,
        p.y_m,
        p.z_m,
        p.carried
    );
    assert_eq!(world.collisions, 0, "collisions");

    // The order and the vehicle's progress, as the manager saw them.
    let orders = harness::manager_messages(&wire, "order", None);
    assert!(
        orders.len() >= 2,
        "an order and its updates: {}",
        orders.len()
    );
    let states = harness::manager_messages(&wire, "state", None);
    let last = states.last().unwrap();
    assert_eq!(last["orderId"], "fm01-1");
    assert_eq!(last["lastNodeId"], "drop");
    let finished: Vec<&str> = last["actionStates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["actionStatus"].as_str().unwrap())
        .collect();
    assert_eq!(finished, ["FINISHED", "FINISHED"], "{last:#}");

    // The whole vehicle mesh SIGKILLed: the manager sees it lost by its
    // liveliness token.
    let mesh = wait_until(Duration::from_secs(10), || {
        sup.latest().unwrap().filter(all_ready)
    })
    .expect("no supervisor status");
    let killed = Instant::now();
    t.kill("up");
    for (_, pid) in pids(&mesh) {
        harness::kill(pid, libc::SIGKILL);
    }
    let seen = wait_until(Duration::from_secs(10), || {
        t.log("manager")
            .contains(&format!("{SERIAL} lost"))
            .then(|| killed.elapsed())
    })
    .unwrap_or_else(|| panic!("the loss was not seen\n{}", t.log("manager")));
    eprintln!("lost seen {} ms after the SIGKILL", seen.as_millis());
    assert!(seen < Duration::from_secs(1), "lost after {seen:?}");
    let after = status(&t, &endpoint).expect("the manager answers");
    assert_eq!(vehicle(&after)["connection"], "lost", "{after:#}");

    // Every message on the wire against the official schemas.
    let connections: Vec<String> = harness::manager_messages(&wire, "connection", None)
        .iter()
        .map(|c| c["connectionState"].as_str().unwrap().to_string())
        .collect();
    assert!(
        connections.iter().any(|c| c == "ONLINE")
            && connections.iter().any(|c| c == "CONNECTIONBROKEN"),
        "{connections:?}"
    );
    let (ok, verdict) = validate_vda5050(&wire);
    assert!(ok, "invalid messages: {verdict:#}");
    for k in ["order", "state", "connection", "factsheet"] {
        assert!(verdict["counts"][k].as_u64() > Some(0), "{k}: {verdict}");
    }
}
