//! A scripted run of the step simulation that makes every kind of message
//! the manager and the vehicle core produce: connection and factsheet at
//! start, orders and their updates, startPause / stopPause / cancelOrder,
//! states (with a rejected order's error, a load on the fork, actions
//! finished and failed) and a broken connection. `forkmesh fleet messages`
//! writes them out; tests/tests/fleet_schema.rs validates them against the
//! official JSON schemas.

use crate::graph::Graph;
use crate::sim::{Sent, World};
use crate::vda5050 as v;
use std::sync::Arc;

/// A crossing: four aisle nodes around `c`, and off each a parking spur
/// (`p*`) and a pick/drop spur (`k*`).
///
/// ```text
///                kn
///           pn - n
///                |
///   kw - w ----- c ----- e - ke
///        |               |
///        pw         ps   pe
///                 \ |
///                   s
///                   |
///                   ks
/// ```
pub fn cross() -> Graph {
    let nodes = [
        ("c", 10.0, 10.0),
        ("w", 5.0, 10.0),
        ("e", 15.0, 10.0),
        ("n", 10.0, 15.0),
        ("s", 10.0, 5.0),
        ("pw", 5.0, 8.0),
        ("kw", 3.0, 10.0),
        ("pe", 15.0, 12.0),
        ("ke", 17.0, 10.0),
        ("pn", 8.0, 15.0),
        ("kn", 10.0, 17.0),
        ("ps", 12.0, 5.0),
        ("ks", 10.0, 3.0),
    ];
    let edges = [
        ("w", "c"),
        ("c", "e"),
        ("n", "c"),
        ("c", "s"),
        ("w", "pw"),
        ("w", "kw"),
        ("e", "pe"),
        ("e", "ke"),
        ("n", "pn"),
        ("n", "kn"),
        ("s", "ps"),
        ("s", "ks"),
    ];
    Graph::new(&nodes, &edges).expect("a valid graph")
}

/// The messages of the scripted run, in the order they passed.
pub fn messages() -> Result<Vec<Sent>, String> {
    let graph = Arc::new(cross());
    let mut w = World::new(Arc::clone(&graph), &[("t1", "pw"), ("t2", "ps")])?;
    w.record = Some(Vec::new());
    let start = w.now_ms;
    for i in 0..w.links.len() {
        let serial = w.links[i].serial.clone();
        let c = w.links[i].connection(1, start, v::ConnectionState::Online);
        let f = w.links[i].factsheet(start);
        let rec = w.record.as_mut().expect("recording");
        for (kind, json) in [
            ("connection", serde_json::to_value(c)),
            ("factsheet", serde_json::to_value(f)),
        ] {
            rec.push(Sent {
                kind,
                serial: serial.clone(),
                json: json.map_err(|e| e.to_string())?,
            });
        }
    }
    // Crossing routes: west to east and south to north, both through c.
    w.task("T1", "P1", "kw", "ke")?;
    w.task("T2", "P2", "ks", "kn")?;
    for _ in 0..60 {
        w.tick()?;
    }
    let pause = w.manager.instant("t1", v::START_PAUSE, w.now_ms);
    w.deliver(pause.into_iter().collect());
    for _ in 0..30 {
        w.tick()?;
    }
    let resume = w.manager.instant("t1", v::STOP_PAUSE, w.now_ms);
    w.deliver(resume.into_iter().collect());
    w.run(300.0)?;
    // An order the vehicle cannot follow: rejected, the reason in its state.
    let t2 = &w.links[1];
    let here = graph.nodes[t2.node()].name.clone();
    let bad = v::Order {
        header: v::Header::new(99, w.now_ms, "t2"),
        order_id: "t2-bad".into(),
        order_update_id: 0,
        nodes: [(here.as_str(), 0), ("nowhere", 2)]
            .iter()
            .map(|(id, seq)| v::Node {
                node_id: (*id).into(),
                sequence_id: *seq,
                released: true,
                node_position: None,
                actions: Vec::new(),
            })
            .collect(),
        edges: vec![v::Edge {
            edge_id: format!("{here}-nowhere"),
            sequence_id: 1,
            released: true,
            start_node_id: here.clone(),
            end_node_id: "nowhere".into(),
            max_speed: None,
            length: None,
            actions: Vec::new(),
        }],
    };
    w.links[1].on_order(&bad);
    w.publish(1);
    // A task cancelled on the way.
    w.task("T3", "P3", "kw", "ks")?;
    for _ in 0..50 {
        w.tick()?;
    }
    if let Some(serial) = w.manager.running("T3") {
        let cancel = w.manager.cancel(&serial, w.now_ms);
        w.deliver(cancel.into_iter().collect());
    }
    for _ in 0..200 {
        w.tick()?;
    }
    w.lose("t2");
    w.tick()?;
    Ok(w.record.take().unwrap_or_default())
}
