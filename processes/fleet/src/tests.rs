//! The manager and the vehicle core together, with many simulated vehicles
//! and no processes (the step simulation of `sim`).

use crate::graph::Graph;
use crate::link::{self, Link, Verdict};
use crate::script::cross;
use crate::sim::World;
use crate::traffic::{Manager, Outgoing, TaskStatus};
use crate::vda5050 as v;
use std::sync::Arc;

fn done_by(w: &World) -> Vec<(String, String)> {
    w.manager
        .tasks()
        .map(|(t, s)| {
            let by = match s {
                TaskStatus::Done(by) => format!("done {by}"),
                other => format!("{other:?}"),
            };
            (t.id.clone(), by)
        })
        .collect()
}

fn all_done(w: &World) -> bool {
    w.manager
        .tasks()
        .all(|(_, s)| matches!(s, TaskStatus::Done(_)))
}

/// A valid first order for a vehicle at `kw` on the crossing: kw w c, pick at w.
fn order(serial: &str, id: &str, update: u32, nodes: &[(&str, bool)], first_seq: u32) -> v::Order {
    let node = |i: usize, (n, rel): (&str, bool)| v::Node {
        node_id: n.into(),
        sequence_id: first_seq + 2 * i as u32,
        released: rel,
        node_position: None,
        actions: Vec::new(),
    };
    let nodes: Vec<v::Node> = nodes.iter().enumerate().map(|(i, &n)| node(i, n)).collect();
    let edges = nodes
        .windows(2)
        .map(|p| v::Edge {
            edge_id: cross_edge(&p[0].node_id, &p[1].node_id),
            sequence_id: p[0].sequence_id + 1,
            released: p[1].released,
            start_node_id: p[0].node_id.clone(),
            end_node_id: p[1].node_id.clone(),
            max_speed: None,
            length: None,
            actions: Vec::new(),
        })
        .collect();
    v::Order {
        header: v::Header::new(1, 0, serial),
        order_id: id.into(),
        order_update_id: update,
        nodes,
        edges,
    }
}

fn cross_edge(a: &str, b: &str) -> String {
    let g = cross();
    let (x, y) = (g.node(a), g.node(b));
    match (x, y) {
        (Some(x), Some(y)) => g
            .edge_between(x, y)
            .map_or(format!("{a}-{b}"), |e| g.edges[e].name.clone()),
        _ => format!("{a}-{b}"),
    }
}

fn link_at(node: &str) -> Link {
    let g = Arc::new(cross());
    let n = g.node(node).unwrap();
    Link::new("t1", g, n)
}

fn rejected(verdict: Verdict) -> link::Rejection {
    match verdict {
        Verdict::Rejected(r) => r,
        other => panic!("not rejected: {other:?}"),
    }
}

#[test]
fn the_link_accepts_an_order_from_where_it_stands_and_drives_its_base_only() {
    let mut l = link_at("kw");
    let o = order("t1", "o1", 0, &[("kw", true), ("w", true), ("c", false)], 0);
    assert_eq!(l.on_order(&o), Verdict::Accepted);
    for _ in 0..100 {
        l.step(0.1, 1.0);
    }
    let s = l.state(0);
    assert_eq!(s.last_node_id, "w");
    assert_eq!(s.last_node_sequence_id, 2);
    assert!(!s.driving, "stops at the end of the base");
    assert!(l.held_up());
    assert_eq!(s.node_states.len(), 1);
    assert!(!s.node_states[0].released);
    // The update stitches at w (#2) and releases c.
    let u = order("t1", "o1", 1, &[("w", true), ("c", true)], 2);
    assert_eq!(l.on_order(&u), Verdict::Accepted);
    assert_eq!(l.on_order(&u), Verdict::Duplicate);
    for _ in 0..60 {
        l.step(0.1, 1.0);
    }
    let s = l.state(0);
    assert_eq!((s.last_node_id.as_str(), s.last_node_sequence_id), ("c", 4));
    assert!(s.node_states.is_empty() && s.edge_states.is_empty());
    assert!(l.idle());
}

#[test]
fn the_link_rejects_what_it_cannot_follow_whole_with_the_reason_in_its_errors() {
    let mut l = link_at("kw");
    let ok = order("t1", "o1", 3, &[("kw", true), ("w", true), ("c", false)], 0);
    assert_eq!(l.on_order(&ok), Verdict::Accepted);
    let before = l.state(0);
    let same_but = |f: &dyn Fn(&mut v::Order)| {
        let mut o = order("t1", "o2", 0, &[("kw", true), ("w", true)], 0);
        f(&mut o);
        o
    };
    let mut cases: Vec<(v::Order, &str, &str)> = vec![
        // A new order while o1 runs.
        (
            same_but(&|_| {}),
            link::ORDER_ERROR,
            "while order `o1` runs",
        ),
        // An update going back.
        (
            order("t1", "o1", 2, &[("w", true), ("c", true)], 2),
            link::ORDER_UPDATE_ERROR,
            "goes back",
        ),
        // An update that does not stitch at the end of the base.
        (
            order("t1", "o1", 4, &[("c", true), ("e", true)], 4),
            link::ORDER_UPDATE_ERROR,
            "not at the end of the base",
        ),
        (
            order("t1", "o1", 4, &[("w", true), ("nowhere", true)], 2),
            link::VALIDATION_ERROR,
            "unknown node `nowhere`",
        ),
        (
            order("t1", "o1", 4, &[("w", true), ("e", true)], 2),
            link::VALIDATION_ERROR,
            "does not join `w` to `e`",
        ),
    ];
    let mut weld = order("t1", "o1", 4, &[("w", true), ("c", true)], 2);
    weld.nodes[1].actions.push(v::Action {
        action_type: "weld".into(),
        action_id: "a1".into(),
        blocking_type: v::BlockingType::Hard,
        action_parameters: Vec::new(),
    });
    cases.push((
        weld,
        link::ORDER_ERROR,
        "`weld` at `c`: this vehicle cannot do it",
    ));
    let mut gap = order("t1", "o1", 4, &[("w", true), ("c", false), ("e", true)], 2);
    gap.edges[1].released = true;
    cases.push((gap, link::VALIDATION_ERROR, "base"));
    for (o, kind, why) in cases {
        let r = rejected(l.on_order(&o));
        assert_eq!(r.error_type, kind, "{}", r.description);
        assert!(
            r.description.contains(why),
            "{} (wanted {why})",
            r.description
        );
        let s = l.state(0);
        let e = s.errors.last().unwrap();
        assert_eq!(e.error_type, kind);
        assert!(
            e.error_references
                .iter()
                .any(|r| r.reference_key == "orderUpdateId"
                    && r.reference_value == o.order_update_id.to_string())
        );
        // Nothing of it was applied.
        assert_eq!((s.order_id.as_str(), s.order_update_id), ("o1", 3));
        assert_eq!(s.node_states, before.node_states);
        assert_eq!(s.edge_states, before.edge_states);
    }
    // A new order must start where the vehicle stands.
    let mut idle = link_at("kw");
    let r = rejected(idle.on_order(&order("t1", "o9", 0, &[("w", true), ("c", true)], 0)));
    assert_eq!(r.error_type, link::NO_ROUTE_ERROR);
    assert!(
        r.description.contains("stands at `kw`"),
        "{}",
        r.description
    );
    assert_eq!(idle.state(0).order_id, "");
}

#[test]
fn pick_and_drop_run_at_their_nodes_and_the_load_shows_in_the_state() {
    let mut w = World::new(Arc::new(cross()), &[("t1", "pw")]).unwrap();
    w.task("T1", "P1", "kw", "ke").unwrap();
    let mut carried = false;
    for _ in 0..600 {
        w.tick().unwrap();
        let s = w.links[0].state(0);
        carried |= s.loads.first().and_then(|l| l.load_id.as_deref()) == Some("P1");
    }
    assert!(carried);
    assert!(all_done(&w), "{:?}", done_by(&w));
    assert_eq!(w.links[0].load(), None);
    // Gone home after the drop: the parking spur it started from.
    assert_eq!(w.manager.graph().nodes[w.links[0].node()].name, "pw");
}

#[test]
fn a_task_goes_to_the_vehicle_it_costs_least_counting_its_queue() {
    let g = Arc::new(Graph::grid(6, 1, 4.0));
    let mut m = Manager::new(Arc::clone(&g));
    m.add_vehicle("near", "s0_0").unwrap();
    m.add_vehicle("far", "s5_0").unwrap();
    for (id, from, to) in [("A", "s1_0", "s2_0"), ("B", "s1_0", "s0_0")] {
        m.add_task(crate::traffic::Task {
            id: id.into(),
            pallet: id.into(),
            from: from.into(),
            to: to.into(),
        })
        .unwrap();
    }
    m.step(0);
    let by: Vec<TaskStatus> = m.tasks().map(|(_, s)| s.clone()).collect();
    assert_eq!(by[0], TaskStatus::Running("near".into()));
    // Alone, B would cost near 14.8 m and far 26.8 m; after A in near's
    // queue it costs near 29.6 m: far takes it.
    assert_eq!(by[1], TaskStatus::Running("far".into()));
}

#[test]
fn crossing_routes_one_waits_at_a_node_none_in_an_edge_no_deadlock() {
    let mut w = World::new(Arc::new(cross()), &[("t1", "pw"), ("t2", "ps")]).unwrap();
    w.task("T1", "P1", "kw", "ke").unwrap();
    w.task("T2", "P2", "ks", "kn").unwrap();
    // Every tick checks: no two on a node or edge, only on what is
    // released, nobody stopped in an edge, no cycle of waits.
    let mut t1_waited_on_its_task = None;
    while !all_done(&w) {
        w.tick().unwrap();
        assert!(w.now_ms < 1_766_361_600_000 + 200_000, "{:?}", done_by(&w));
        if t1_waited_on_its_task.is_none() && done_by(&w)[0].1 == "done t1" {
            t1_waited_on_its_task = Some(w.driven[0].waited_s);
        }
    }
    // The same length to c, planned second: t2 waits for t1 to clear c,
    // at s (a node), and t1 never waits on its task (it may on its way
    // home, behind t2).
    assert!(w.driven[1].waited_s > 0.0, "{:?}", w.driven);
    assert_eq!(w.driven[1].waited_at[0], "s", "{:?}", w.driven);
    assert_eq!(t1_waited_on_its_task, Some(0.0), "{:?}", w.driven);
    // And both get home.
    w.run(200.0).unwrap();
}

/// Two junctions joined by one lane, a spur for parking and two stations
/// at each end; trucks from each end swap pallets through the lane.
fn single_lane() -> Graph {
    let nodes = [
        ("a", 0.0, 0.0),
        ("l1", 4.0, 0.0),
        ("l2", 8.0, 0.0),
        ("l3", 12.0, 0.0),
        ("b", 16.0, 0.0),
        ("pa", -2.0, 0.0),
        ("ka1", 0.0, 2.0),
        ("ka2", 0.0, -2.0),
        ("pb", 18.0, 0.0),
        ("kb1", 16.0, 2.0),
        ("kb2", 16.0, -2.0),
    ];
    let edges = [
        ("a", "l1"),
        ("l1", "l2"),
        ("l2", "l3"),
        ("l3", "b"),
        ("a", "pa"),
        ("a", "ka1"),
        ("a", "ka2"),
        ("b", "pb"),
        ("b", "kb1"),
        ("b", "kb2"),
    ];
    Graph::new(&nodes, &edges).unwrap()
}

#[test]
fn a_head_on_on_a_single_lane_waits_at_its_end_and_does_not_lock() {
    let mut w = World::new(Arc::new(single_lane()), &[("t1", "pa"), ("t2", "pb")]).unwrap();
    w.task("T1", "P1", "ka1", "kb2").unwrap();
    w.task("T2", "P2", "kb1", "ka2").unwrap();
    w.run(300.0).unwrap();
    assert!(all_done(&w), "{:?}", done_by(&w));
    let waits: f64 = w.driven.iter().map(|d| d.waited_s).sum();
    assert!(
        waits > 0.0,
        "one of them waits for the lane: {:?}",
        w.driven
    );
    // Nobody waited inside the lane: only at its ends' junctions or spurs.
    for d in &w.driven {
        for n in &d.waited_at {
            assert!(
                !n.starts_with('l'),
                "waited in the lane at {n}: {:?}",
                w.driven
            );
        }
    }
}

/// Three junctions in a ring, each with a parking spur and a station.
fn ring3() -> Graph {
    let nodes = [
        ("r0", 0.0, 0.0),
        ("r1", 8.0, 0.0),
        ("r2", 4.0, 7.0),
        ("p0", -2.0, -1.0),
        ("k0", -2.0, 1.0),
        ("p1", 10.0, -1.0),
        ("k1", 10.0, 1.0),
        ("p2", 3.0, 9.0),
        ("k2", 5.0, 9.0),
    ];
    let edges = [
        ("r0", "r1"),
        ("r1", "r2"),
        ("r2", "r0"),
        ("r0", "p0"),
        ("r0", "k0"),
        ("r1", "p1"),
        ("r1", "k1"),
        ("r2", "p2"),
        ("r2", "k2"),
    ];
    Graph::new(&nodes, &edges).unwrap()
}

#[test]
fn three_trucks_each_wanting_the_next_ones_junction_do_not_lock() {
    let mut w = World::new(
        Arc::new(ring3()),
        &[("t0", "p0"), ("t1", "p1"), ("t2", "p2")],
    )
    .unwrap();
    // Each picks at its own junction and drops at the next one's: all
    // three junctions are wanted around the ring at once.
    w.task("T0", "P0", "k0", "k1").unwrap();
    w.task("T1", "P1", "k1", "k2").unwrap();
    w.task("T2", "P2", "k2", "k0").unwrap();
    w.run(300.0).unwrap();
    assert!(all_done(&w), "{:?}", done_by(&w));
    let by: Vec<String> = done_by(&w).into_iter().map(|(_, b)| b).collect();
    assert_eq!(by, ["done t0", "done t1", "done t2"]);
}

/// A small deterministic generator (64-bit LCG) for the random tasks.
struct Lcg(u64);
impl Lcg {
    fn below(&mut self, n: usize) -> usize {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 33) % n as u64) as usize
    }
}

/// `n` vehicles parked on spurs of a `cols` x `rows` grid and `tasks`
/// random pallet moves between the other spurs.
fn grid_world(cols: usize, rows: usize, n: usize, tasks: usize, seed: u64) -> World {
    let g = Arc::new(Graph::grid(cols, rows, 4.0));
    let mut spurs: Vec<String> = (0..rows)
        .flat_map(|r| (0..cols).map(move |c| format!("s{c}_{r}")))
        .collect();
    let mut rng = Lcg(seed);
    for i in (1..spurs.len()).rev() {
        spurs.swap(i, rng.below(i + 1));
    }
    let homes: Vec<(String, String)> = (0..n)
        .map(|i| (format!("t{i}"), spurs[i].clone()))
        .collect();
    let refs: Vec<(&str, &str)> = homes
        .iter()
        .map(|(a, b)| (a.as_str(), b.as_str()))
        .collect();
    let mut w = World::new(g, &refs).unwrap();
    let stations = &spurs[n..];
    for t in 0..tasks {
        let from = rng.below(stations.len());
        let to = (from + 1 + rng.below(stations.len() - 1)) % stations.len();
        w.task(
            &format!("T{t}"),
            &format!("P{t}"),
            &stations[from],
            &stations[to],
        )
        .unwrap();
    }
    w
}

#[test]
fn twenty_trucks_on_a_grid_finish_sixty_tasks_without_a_conflict_or_a_lock() {
    for seed in [1, 2, 3] {
        let mut w = grid_world(8, 8, 20, 60, seed);
        w.run(3000.0).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert!(all_done(&w), "seed {seed}: {:?}", done_by(&w));
        assert!(
            w.max_waiting > 0,
            "seed {seed}: traffic control had no work"
        );
        let busy = w.driven.iter().filter(|d| d.distance_m > 0.0).count();
        assert!(busy >= 10, "seed {seed}: {busy} trucks drove");
    }
}

#[test]
fn a_lost_trucks_unstarted_tasks_go_to_the_others_and_its_place_stays_blocked() {
    let mut w = grid_world(5, 5, 3, 9, 7);
    for _ in 0..20 {
        w.tick().unwrap();
    }
    let had: Vec<String> = w
        .manager
        .tasks()
        .filter(
            |(_, s)| matches!(s, TaskStatus::Assigned(by) | TaskStatus::Running(by) if by == "t2"),
        )
        .map(|(t, _)| t.id.clone())
        .collect();
    assert!(!had.is_empty(), "t2 had work: {:?}", done_by(&w));
    assert!(w.links[2].load().is_none(), "lost before its first pick");
    let place = w.occupied(2);
    w.lose("t2");
    let blocked: Vec<_> = w.manager.reservations();
    for r in &place {
        assert!(blocked.contains(&(*r, "t2")), "{r:?} stays t2's");
    }
    w.run(2000.0).unwrap();
    assert!(all_done(&w), "{:?}", done_by(&w));
    for (id, by) in done_by(&w) {
        assert_ne!(by, "done t2", "{id}");
    }
    assert!(
        w.manager
            .events
            .iter()
            .any(|e| e.text.contains("back in the queue")),
        "{:?}",
        w.manager.events
    );
}

#[test]
fn a_task_whose_pallet_is_on_a_lost_trucks_fork_is_reported_not_reassigned() {
    let mut w = grid_world(5, 5, 3, 6, 11);
    let carrier = loop {
        w.tick().unwrap();
        if let Some(i) = w.links.iter().position(|l| l.load().is_some()) {
            break i;
        }
        assert!(w.now_ms < 1_766_361_600_000 + 600_000, "nobody picked");
    };
    let serial = w.links[carrier].serial.clone();
    let pallet = w.links[carrier].load().unwrap().to_string();
    w.lose(&serial);
    if let Err(e) = w.run(2000.0) {
        for ev in &w.manager.events {
            eprintln!("{} {}", ev.stamp_ms - 1_766_361_600_000, ev.text);
        }
        panic!("{e}");
    }
    let mut stranded = 0;
    for (t, s) in w.manager.tasks() {
        if t.pallet == pallet {
            assert_eq!(*s, TaskStatus::Stranded(serial.clone()));
            stranded += 1;
        } else {
            assert!(
                matches!(s, TaskStatus::Done(by) if *by != serial),
                "{} {s:?}",
                t.id
            );
        }
    }
    assert_eq!(stranded, 1);
    assert!(w.manager.events.iter().any(|e| {
        e.text
            .contains(&format!("pallet {pallet} on lost {serial}'s fork"))
    }));
}

#[test]
fn the_manager_never_releases_what_another_holds() {
    let g = Arc::new(cross());
    let mut m = Manager::new(Arc::clone(&g));
    m.lookahead = 10;
    m.add_vehicle("t1", "pw").unwrap();
    m.add_vehicle("t2", "ps").unwrap();
    for (id, from, to) in [("T1", "kw", "ke"), ("T2", "ks", "kn")] {
        m.add_task(crate::traffic::Task {
            id: id.into(),
            pallet: id.into(),
            from: from.into(),
            to: to.into(),
        })
        .unwrap();
    }
    let out = m.step(0);
    let orders: Vec<&v::Order> = out
        .iter()
        .filter_map(|o| match o {
            Outgoing::Order(o) => Some(o),
            _ => None,
        })
        .collect();
    assert_eq!(orders.len(), 2);
    let released = |o: &v::Order| -> Vec<String> {
        o.nodes
            .iter()
            .filter(|n| n.released)
            .map(|n| n.node_id.clone())
            .collect()
    };
    // t1 takes the whole way through c; t2 only up to its junction s,
    // the rest of its route (through c) stays horizon.
    assert_eq!(released(orders[0]), ["pw", "w", "kw", "w", "c", "e", "ke"]);
    assert_eq!(released(orders[1]), ["ps", "s", "ks", "s"]);
    assert!(
        orders[1]
            .nodes
            .iter()
            .any(|n| n.node_id == "c" && !n.released)
    );
    let held = m.reservations();
    let c = crate::traffic::Resource::Node(g.node("c").unwrap());
    assert!(held.contains(&(c, "t1")));
    assert!(!held.contains(&(c, "t2")));
}

/// Many seeds of the grid runs, each without and with a loss (`cargo
/// test -p forkmesh-fleet --release -- --ignored`). Without a loss every
/// run must finish; with one, a run may end locked (a deadlock the manager
/// reports and cannot break, or trucks waiting for ever: docs/fleet.md,
/// not done yet), counted and printed; a broken safety promise (two trucks
/// on one resource, one on what it was not released, one stopped in an
/// edge) fails the test.
#[test]
#[ignore = "a few minutes in a debug build"]
fn stress_many_seeds_and_losses() {
    let seeds = std::env::var("STRESS_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(40u64);
    let mut locked = Vec::new();
    for seed in 1..=seeds {
        let mut w = grid_world(8, 8, 20, 60, seed);
        w.run(5000.0)
            .unwrap_or_else(|e| panic!("seed {seed}, no loss: {e}"));
        let mut w = grid_world(8, 8, 20, 60, seed);
        for _ in 0..(seed * 7 % 200) {
            w.tick().unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        }
        w.lose(&format!("t{}", seed % 20));
        match w.run(5000.0) {
            Ok(_) => {}
            Err(e) if e.contains("deadlock") || e.contains("not settled") => locked.push(seed),
            Err(e) => panic!("seed {seed}: {e}\n{}", w.manager.waits().join("\n")),
        }
    }
    eprintln!(
        "{seeds} seeds: with a loss, {} ended locked (a deadlock or trucks waiting for ever): {locked:?}",
        locked.len()
    );
}

/// The fleet map as the manager of `forkmesh fleet sim` sees it: stations
/// as spurs, nodes zoned by the trucks' outline of config/vehicle.toml.
fn fleet_map_world() -> World {
    use crate::graph::Footprint;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let map = shared::map::Map::load(&root.join("config/maps/fleet.toml")).unwrap();
    let truck = shared::config::VehicleConfig::load(&root.join("config/vehicle.toml")).unwrap();
    let fp = Footprint::of(&truck.geometry, truck.mission.approach_m);
    let g = Graph::from_map_with_stations(&map)
        .unwrap()
        .zoned(&map, &fp);
    let mut w = World::new(
        Arc::new(g),
        &[("fm01", "park1"), ("fm02", "park2"), ("fm03", "park3")],
    )
    .unwrap();
    // As in the mesh: a truck waits where its last drop left it.
    w.manager.go_home = false;
    let mission = shared::config::Mission::load(&root.join("config/missions/fleet.toml")).unwrap();
    for (i, t) in mission.tasks.iter().enumerate() {
        w.task(&format!("t{}", i + 1), &t.pallet, &t.from, &t.to)
            .unwrap();
    }
    w
}

/// The stall of the first three-truck run in the simulator: fm01 stood at
/// b1 (its rear 0.5 m past the crossing m_b) while m_b was released to
/// fm03, which met it there. With b1, m_b and b2 one zone, no truck is
/// let into m_b while another stands at b1 or b2, and `check` (every tick)
/// finds no two trucks in one zone.
#[test]
fn the_fleet_mission_on_the_fleet_map_keeps_one_truck_per_zone_and_finishes() {
    let mut w = fleet_map_world();
    let mut b1_and_m_b = false;
    let (b1, m_b) = {
        let g = w.manager.graph();
        (g.node("b1").unwrap(), g.node("m_b").unwrap())
    };
    while !(w.manager.settled() && w.manager.at_rest()) {
        w.tick()
            .unwrap_or_else(|e| panic!("{e}: {:?}", done_by(&w)));
        assert!(
            w.now_ms < 1_766_361_600_000 + 1_800_000,
            "{:?}",
            done_by(&w)
        );
        // Never one truck standing at b1 while another drives to m_b.
        let at: Vec<Vec<usize>> = (0..3)
            .map(|i| {
                let l = &w.links[i];
                let g = w.manager.graph();
                let mut n = vec![l.node()];
                if let Some(e) = l.on_edge() {
                    n.push(g.edges[e].a);
                    n.push(g.edges[e].b);
                }
                n
            })
            .collect();
        for i in 0..3 {
            for j in 0..3 {
                if i != j && at[i] == [b1] && at[j].contains(&m_b) {
                    b1_and_m_b = true;
                }
            }
        }
    }
    assert!(all_done(&w), "{:?}", done_by(&w));
    assert!(!b1_and_m_b, "a truck at b1 while another used m_b");
    assert!(w.max_waiting > 0, "traffic control had no work");
}

/// The bench's report of where a fleet stands still: on a single lane the
/// truck planned second waits at the lane's end, and the end of its chain
/// of waits is the first truck, driving its released base.
#[test]
fn the_end_of_a_chain_of_waits_is_the_truck_everybody_waits_for() {
    let mut w = World::new(Arc::new(single_lane()), &[("t1", "pa"), ("t2", "pb")]).unwrap();
    w.task("T1", "P1", "ka1", "kb2").unwrap();
    w.task("T2", "P2", "kb1", "ka2").unwrap();
    let mut ends = Vec::new();
    for _ in 0..3000 {
        w.tick().unwrap();
        ends = w.manager.chain_ends();
        if !ends.is_empty() {
            break;
        }
    }
    assert_eq!(ends.len(), 1, "{ends:?}");
    assert!(ends[0].contains("waited for by 1"), "{ends:?}");
    let (first, other) = (
        &ends[0][..2],
        if ends[0].starts_with("t1") {
            "t2"
        } else {
            "t1"
        },
    );
    assert!(["t1", "t2"].contains(&first), "{ends:?}");
    // The other one is the one waiting.
    assert!(
        w.manager.waits().iter().any(|l| l.starts_with(other)),
        "{:?}",
        w.manager.waits()
    );
}
