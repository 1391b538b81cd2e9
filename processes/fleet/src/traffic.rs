//! The fleet manager (VDA 5050's master control) as pure logic: the task
//! queue, the assignment of each task to a vehicle by cost, the routes on
//! the roadmap and traffic control. It takes the vehicles' states and
//! returns the orders and instant actions to send; the transport (Zenoh, in
//! the mesh's fleet-link) is a shell around it.
//!
//! Traffic control. Every node and every edge is a resource. When a route is
//! planned, the vehicle takes a ticket at the back of the queue of each
//! resource on it; a resource is released to a vehicle (VDA 5050's base)
//! only when its ticket is at the head of that queue, which is also when no
//! other vehicle holds it; the rest of the route is the horizon. The release
//! grows node by node as the resources ahead clear, and a resource is freed
//! when the vehicle reports the next node reached. A base always ends at a
//! node, so a vehicle that waits, waits at a node, never in an edge.
//!
//! Deadlocks are avoided by the order of the tickets, not detected and
//! broken: tickets are handed out in one global order (the order in which
//! routes are planned), so a vehicle only ever waits for a vehicle whose
//! route was planned before its own, and the wait-for graph has no cycle
//! (the argument of a fixed global precedence, as in the action dependency
//! graphs of Hoenig et al. for executing multi-robot plans). This holds
//! as long as no planned route needs a node where a vehicle will stay: a
//! route avoids the nodes of idle and lost vehicles and the last node of
//! every other order, since a truck parked there would never pass it on.
//! A head-on on a single lane is then a vehicle waiting at the lane's end
//! for the other to come out, and a 3-cycle of vehicles around a loop goes
//! in the order the routes were planned. The price is lost concurrency: the
//! precedence is fixed when a route is planned, even if a later vehicle
//! could have passed first. [`Manager::deadlock`] checks the wait-for graph
//! anyway: a replan after a vehicle's loss re-tickets at the back of the
//! queues, and that step is outside the argument above.

use crate::graph::Graph;
use crate::vda5050::{self as v, ActionStatus, Header};
use std::collections::{HashMap, VecDeque};
use std::sync::Arc;

/// A pallet to move from one node to another.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    pub id: String,
    pub pallet: String,
    pub from: String,
    pub to: String,
}

#[derive(Debug, Clone, PartialEq)]
pub enum TaskStatus {
    /// Waiting for a vehicle.
    Queued,
    /// In a vehicle's queue, not started.
    Assigned(String),
    /// Its order sent: on the way to the pallet.
    Running(String),
    /// The pallet is on the vehicle's fork.
    Carrying(String),
    Done(String),
    /// The vehicle was lost with the pallet on its fork (or its pick
    /// under way): reported, not reassigned.
    Stranded(String),
    /// The vehicle rejected the order (the reason from its state.errors).
    Failed(String),
    /// Cancelled on the way (cancelOrder), before its pallet was picked.
    Cancelled,
    /// Its pallet or its destination cut off by what a lost vehicle
    /// blocks (the serials): reported, left to the operator.
    CutOff(String),
}

/// A message for a vehicle.
#[derive(Debug, Clone, PartialEq)]
pub enum Outgoing {
    Order(v::Order),
    InstantActions(v::InstantActions),
}

impl Outgoing {
    pub fn serial(&self) -> &str {
        match self {
            Outgoing::Order(o) => &o.header.serial_number,
            Outgoing::InstantActions(i) => &i.header.serial_number,
        }
    }
}

/// A node or an edge of the roadmap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Resource {
    Node(usize),
    Edge(usize),
}

#[derive(Debug, Clone)]
struct Route {
    order_id: String,
    update_id: u32,
    /// The task it runs (None: a drive to the vehicle's home).
    task: Option<usize>,
    nodes: Vec<usize>,
    /// `edges[i]` joins `nodes[i]` and `nodes[i + 1]`.
    edges: Vec<usize>,
    /// The index in `nodes` of the pick (the drop is at the last node).
    pick_at: Option<usize>,
    /// Index of the last node reached, of the last node released, and of
    /// the base's end in the last message sent (an update stitches there).
    reached: usize,
    released: usize,
    sent_base: usize,
    /// VDA 5050 sequence id of nodes[0] (node i is first + 2 i).
    first_seq: u32,
    /// cancelOrder sent: the vehicle stops at its next node.
    cancelled: bool,
}

impl Route {
    fn seq(&self, i: usize) -> u32 {
        self.first_seq + 2 * i as u32
    }

    /// Resource `k` of the route: nodes and edges alternate, node 0 first.
    fn resource(&self, k: usize) -> Resource {
        if k.is_multiple_of(2) {
            Resource::Node(self.nodes[k / 2])
        } else {
            Resource::Edge(self.edges[k / 2])
        }
    }

    fn goal(&self) -> usize {
        *self.nodes.last().expect("a route has nodes")
    }
}

#[derive(Debug, Clone)]
pub struct VehicleView {
    pub serial: String,
    /// The last node reached.
    pub node: usize,
    pub home: usize,
    pub lost: bool,
    pub load: Option<String>,
    queue: VecDeque<usize>,
    /// A task whose pallet it carries with no order to drop it (the
    /// order was cut short): planned again first.
    resume: Option<usize>,
    route: Option<Route>,
    orders_sent: u32,
    order_header: u32,
    ia_header: u32,
    pick_status: Option<ActionStatus>,
    drop_status: Option<ActionStatus>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub stamp_ms: u64,
    pub text: String,
}

#[derive(Debug, Clone)]
pub struct Manager {
    graph: Arc<Graph>,
    tasks: Vec<(Task, TaskStatus)>,
    vehicles: Vec<VehicleView>,
    /// Per resource (nodes, then edges): the vehicles' tickets, in order.
    queues: Vec<VecDeque<usize>>,
    /// Per resource: the vehicle it is released to (or where it stands).
    held: Vec<Option<usize>>,
    /// Routes planned so far (orderIds are `<serial>-<n>`).
    pub events: Vec<Event>,
    now_ms: u64,
    /// Shortest distances from a node to every node, m, filled as asked
    /// (the costs of assignment; routes are searched anew around blockages).
    distances: HashMap<usize, Vec<f64>>,
    /// Number of nodes released ahead of the last node reached at most
    /// (the base's length); the rest of a route stays horizon.
    pub lookahead: usize,
    /// A vehicle with nothing to do drives back to its home. Off in the
    /// mesh for now: the vehicle's layers take pallet moves, not bare
    /// drives (docs/fleet.md), so it waits where its last drop left it.
    pub go_home: bool,
}

impl Manager {
    pub fn new(graph: Arc<Graph>) -> Self {
        let n = graph.nodes.len() + graph.edges.len();
        Self {
            graph,
            tasks: Vec::new(),
            vehicles: Vec::new(),
            queues: vec![VecDeque::new(); n],
            held: vec![None; n],
            events: Vec::new(),
            now_ms: 0,
            distances: HashMap::new(),
            lookahead: 3,
            go_home: true,
        }
    }

    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// The index of a resource in the queues: a node's is its zone's.
    fn res(&self, r: Resource) -> usize {
        match r {
            Resource::Node(n) => self.graph.zone(n),
            Resource::Edge(e) => self.graph.nodes.len() + e,
        }
    }

    fn log(&mut self, text: String) {
        self.events.push(Event {
            stamp_ms: self.now_ms,
            text,
        });
    }

    /// A vehicle standing at `node`, which is also its home (where it goes
    /// when it has nothing to do). Errors when another stands there.
    pub fn add_vehicle(&mut self, serial: &str, node: &str) -> Result<(), String> {
        let n = self
            .graph
            .node(node)
            .ok_or_else(|| format!("vehicle {serial}: unknown node `{node}`"))?;
        let r = self.res(Resource::Node(n));
        if let Some(o) = self.held[r] {
            return Err(format!(
                "vehicle {serial}: `{node}` is taken by {}",
                self.vehicles[o].serial
            ));
        }
        let i = self.vehicles.len();
        self.held[r] = Some(i);
        self.queues[r].push_front(i);
        self.vehicles.push(VehicleView {
            serial: serial.into(),
            node: n,
            home: n,
            lost: false,
            load: None,
            queue: VecDeque::new(),
            resume: None,
            route: None,
            orders_sent: 0,
            order_header: 0,
            ia_header: 0,
            pick_status: None,
            drop_status: None,
        });
        Ok(())
    }

    /// Queue a task; refused when a node is unknown.
    pub fn add_task(&mut self, task: Task) -> Result<usize, String> {
        for n in [&task.from, &task.to] {
            if self.graph.node(n).is_none() {
                return Err(format!("task {}: unknown node `{n}`", task.id));
            }
        }
        self.tasks.push((task, TaskStatus::Queued));
        Ok(self.tasks.len() - 1)
    }

    pub fn tasks(&self) -> impl Iterator<Item = (&Task, &TaskStatus)> {
        self.tasks.iter().map(|(t, s)| (t, s))
    }

    pub fn vehicles(&self) -> &[VehicleView] {
        &self.vehicles
    }

    fn vehicle(&self, serial: &str) -> Option<usize> {
        self.vehicles.iter().position(|v| v.serial == serial)
    }

    /// Every resource and the vehicle it is released to.
    pub fn reservations(&self) -> Vec<(Resource, &str)> {
        let nn = self.graph.nodes.len();
        self.held
            .iter()
            .enumerate()
            .filter_map(|(r, h)| {
                let res = if r < nn {
                    Resource::Node(r)
                } else {
                    Resource::Edge(r - nn)
                };
                h.map(|v| (res, self.vehicles[v].serial.as_str()))
            })
            .collect()
    }

    /// Which vehicle waits for which: the vehicle at the head of the queue
    /// of the next resource it needs. A cycle (the serials in it) is a
    /// deadlock; None when there is none.
    pub fn deadlock(&self) -> Option<Vec<String>> {
        self.cycle()
            .map(|c| c.iter().map(|&i| self.vehicles[i].serial.clone()).collect())
    }

    /// Per waiting vehicle: where it stands, the resources it waits for,
    /// the head of their queues and who holds them.
    pub fn waits(&self) -> Vec<String> {
        let g = &self.graph;
        let name = |r: Resource| match r {
            Resource::Node(n) => g.nodes[n].name.clone(),
            Resource::Edge(e) => g.edges[e].name.clone(),
        };
        let serial =
            |i: Option<usize>| i.map_or("-".to_string(), |i| self.vehicles[i].serial.clone());
        let mut out = Vec::new();
        for (i, v) in self.vehicles.iter().enumerate() {
            let Some(route) = &v.route else { continue };
            if v.lost || route.released + 1 >= route.nodes.len() {
                continue;
            }
            let k = 2 * route.released + 1;
            let what: Vec<String> = [route.resource(k), route.resource(k + 1)]
                .into_iter()
                .map(|r| {
                    let j = self.res(r);
                    format!(
                        "{} (queue {:?}, held by {})",
                        name(r),
                        self.queues[j]
                            .iter()
                            .map(|&q| serial(Some(q)))
                            .collect::<Vec<_>>(),
                        serial(self.held[j])
                    )
                })
                .collect();
            out.push(format!(
                "{} at {} (base to {}) waits for {}",
                serial(Some(i)),
                g.nodes[route.nodes[route.reached]].name,
                g.nodes[route.nodes[route.released]].name,
                what.join(", ")
            ));
        }
        out
    }

    /// The ends of the chains of waits: per vehicle that others wait for
    /// (at the head of a queue it needs) but that waits for nobody, what
    /// it is doing (its route's progress).
    pub fn chain_ends(&self) -> Vec<String> {
        let g = &self.graph;
        let mut ends = std::collections::BTreeMap::<usize, usize>::new();
        for i in 0..self.vehicles.len() {
            let Some(mut at) = self.waits_for(i) else {
                continue;
            };
            let mut steps = 0;
            while let Some(n) = self.waits_for(at) {
                at = n;
                steps += 1;
                if steps > self.vehicles.len() {
                    break;
                }
            }
            *ends.entry(at).or_default() += 1;
        }
        ends.into_iter()
            .map(|(e, n)| {
                let v = &self.vehicles[e];
                let what = match &v.route {
                    Some(r) => format!(
                        "route {} reached {} released {} of {} nodes, last {}",
                        r.order_id,
                        r.reached,
                        r.released,
                        r.nodes.len(),
                        g.nodes[r.goal()].name
                    ),
                    None => format!("no route, {} queued", v.queue.len()),
                };
                format!(
                    "{} waited for by {n}: at {}, {what}",
                    v.serial, g.nodes[v.node].name
                )
            })
            .collect()
    }

    /// Per vehicle without a route but with tasks queued: where it stands
    /// and why its next task does not start (its stations' holders).
    pub fn idle_report(&self) -> Vec<String> {
        let g = &self.graph;
        let mut out = Vec::new();
        for (w, v) in self.vehicles.iter().enumerate() {
            if v.lost || v.route.is_some() {
                continue;
            }
            let Some(&t) = v.queue.front() else { continue };
            let task = &self.tasks[t].0;
            let blocked = self.blocked_nodes(w);
            let why: Vec<String> = [&task.from, &task.to]
                .iter()
                .filter_map(|n| g.node(n))
                .filter(|&n| blocked[n])
                .map(|n| {
                    let by: Vec<&str> = self
                        .vehicles
                        .iter()
                        .enumerate()
                        .filter(|&(i, o)| {
                            i != w
                                && match &o.route {
                                    Some(r) => g.zone(r.goal()) == g.zone(n),
                                    None => g.zone(o.node) == g.zone(n),
                                }
                        })
                        .map(|(_, o)| o.serial.as_str())
                        .collect();
                    format!("{} taken by {by:?}", g.nodes[n].name)
                })
                .collect();
            out.push(format!(
                "{} idle at {} with {} queued: next {} {}->{} {}",
                v.serial,
                g.nodes[v.node].name,
                v.queue.len(),
                task.id,
                task.from,
                task.to,
                why.join(", ")
            ));
        }
        out
    }

    /// The vehicle `i` waits for: the head of the queue of the next
    /// resource it needs, when that is another vehicle.
    fn waits_for(&self, i: usize) -> Option<usize> {
        let route = self.vehicles[i].route.as_ref()?;
        // Still a base to drive, or nothing more to ask for: not waiting.
        if route.released + 1 >= route.nodes.len()
            || route.released >= route.reached + self.lookahead
            || self.vehicles[i].lost
        {
            return None;
        }
        let k = 2 * route.released + 1;
        [route.resource(k), route.resource(k + 1)]
            .into_iter()
            .find_map(|r| {
                let q = &self.queues[self.res(r)];
                q.front().copied().filter(|&h| h != i)
            })
    }

    fn cycle(&self) -> Option<Vec<usize>> {
        let waits: Vec<Option<usize>> = (0..self.vehicles.len())
            .map(|i| self.waits_for(i))
            .collect();
        for start in 0..waits.len() {
            let mut seen = vec![start];
            let mut at = start;
            while let Some(next) = waits[at] {
                if next == start {
                    return Some(seen);
                }
                if seen.contains(&next) {
                    break;
                }
                seen.push(next);
                at = next;
            }
        }
        None
    }

    /// Break a cycle of waits, which only a replan after a loss can make
    /// (its new tickets go to the back of the queues): the first vehicle
    /// of the cycle that waits for a resource nobody holds goes to the head
    /// of that queue, and is released what it then can (the update into
    /// `out`). False when there is no cycle, or when every resource the
    /// cycle waits for is held (then it stays reported by [`Self::deadlock`]).
    fn break_cycle(&mut self, out: &mut Vec<Outgoing>) -> bool {
        let Some(cycle) = self.cycle() else {
            return false;
        };
        for a in cycle {
            let Some(route) = self.vehicles[a].route.as_ref() else {
                continue;
            };
            let k = 2 * route.released + 1;
            let mut moved = false;
            for i in [self.res(route.resource(k)), self.res(route.resource(k + 1))] {
                if self.held[i].is_none() && self.queues[i].front() != Some(&a) {
                    // All its tickets there, together (see `push_ticket`).
                    let n = self.queues[i].iter().filter(|&&t| t == a).count();
                    self.queues[i].retain(|&t| t != a);
                    for _ in 0..n {
                        self.queues[i].push_front(a);
                    }
                    moved = n > 0;
                }
            }
            if moved {
                let text = format!(
                    "{}: a cycle of waits broken, goes first",
                    self.vehicles[a].serial
                );
                self.log(text);
                if self.release(a) {
                    out.push(self.update_message(a));
                }
                return true;
            }
        }
        false
    }

    /// The vehicle's loss (its connection broken, its liveliness gone): the
    /// resources released to it stay blocked (it may be anywhere on its
    /// base), its unreleased tickets go, and what it had not started goes
    /// back to the queue. A task whose pick finished or was under way is
    /// stranded: the pallet may be on the fork. Routes of others that
    /// needed its place are planned again around it.
    pub fn vehicle_lost(&mut self, serial: &str, now_ms: u64) -> Vec<Outgoing> {
        self.now_ms = now_ms;
        let Some(i) = self.vehicle(serial) else {
            return Vec::new();
        };
        if self.vehicles[i].lost {
            return Vec::new();
        }
        self.vehicles[i].lost = true;
        self.log(format!(
            "{serial} lost at {}",
            self.graph.nodes[self.vehicles[i].node].name
        ));
        // Its last place: the node of its last state, and the edge and
        // node after it when released (a state comes with every node
        // reached, so it is at most one edge further on).
        let mut place = vec![self.res(Resource::Node(self.vehicles[i].node))];
        if let Some(r) = &self.vehicles[i].route
            && r.released > r.reached
        {
            place.push(self.res(r.resource(2 * r.reached + 1)));
            place.push(self.res(r.resource(2 * r.reached + 2)));
        }
        for (r, q) in self.queues.iter_mut().enumerate() {
            if !place.contains(&r) {
                q.retain(|&t| t != i);
                if self.held[r] == Some(i) {
                    self.held[r] = None;
                }
            }
        }
        let mut back: Vec<usize> = self.vehicles[i].queue.drain(..).collect();
        if let Some(t) = self.vehicles[i].resume.take() {
            self.tasks[t].1 = TaskStatus::Stranded(serial.into());
            let text = format!(
                "task {} stranded: pallet {} on lost {serial}'s fork",
                self.tasks[t].0.id, self.tasks[t].0.pallet
            );
            self.log(text);
        }
        if let Some(route) = &self.vehicles[i].route
            && let Some(t) = route.task
        {
            let v = &self.vehicles[i];
            let pick_started = v.pick_status.is_some_and(|s| s != ActionStatus::Waiting);
            if pick_started || v.load.is_some() {
                self.tasks[t].1 = TaskStatus::Stranded(serial.into());
                let text = format!(
                    "task {} stranded: pallet {} on lost {serial}'s fork",
                    self.tasks[t].0.id, self.tasks[t].0.pallet
                );
                self.log(text);
            } else {
                back.push(t);
            }
        }
        for t in back {
            self.tasks[t].1 = TaskStatus::Queued;
            let text = format!("task {} back in the queue", self.tasks[t].0.id);
            self.log(text);
        }
        let mut out = Vec::new();
        for w in 0..self.vehicles.len() {
            if w != i && !self.vehicles[w].lost && self.needs_held_by(w, i) {
                out.extend(self.replan(w));
            }
        }
        out
    }

    /// Whether `w`'s unreleased route crosses what `by` holds.
    fn needs_held_by(&self, w: usize, by: usize) -> bool {
        let Some(route) = &self.vehicles[w].route else {
            return false;
        };
        (2 * route.released + 1..2 * route.nodes.len() - 1)
            .any(|k| self.held[self.res(route.resource(k))] == Some(by))
    }

    /// Plan `w`'s horizon again from the end of its base (an order update).
    fn replan(&mut self, w: usize) -> Option<Outgoing> {
        let route = self.vehicles[w].route.clone()?;
        let from = route.nodes[route.released];
        let blocked = self.blocked_nodes(w);
        let pick = route
            .pick_at
            .filter(|&p| p > route.released)
            .map(|p| route.nodes[p]);
        let Some((way, pick_at)) = self.way(from, pick, route.goal(), &blocked) else {
            return self.cut_short(w);
        };
        for k in 2 * route.released + 1..2 * route.nodes.len() - 1 {
            let r = self.res(route.resource(k));
            if let Some(pos) = self.queues[r].iter().position(|&t| t == w) {
                self.queues[r].remove(pos);
            }
        }
        let mut new = route.clone();
        new.nodes.truncate(route.released);
        new.edges.truncate(route.released);
        let offset = new.nodes.len();
        new.nodes.extend(&way);
        for pair in way.windows(2) {
            new.edges.push(self.graph.edge_between(pair[0], pair[1])?);
        }
        new.pick_at = match pick_at {
            Some(p) => Some(offset + p),
            None => route.pick_at,
        };
        for k in 2 * route.released + 1..2 * new.nodes.len() - 1 {
            let r = self.res(new.resource(k));
            self.push_ticket(r, w);
        }
        let text = format!(
            "{} replanned around a lost vehicle",
            self.vehicles[w].serial
        );
        self.log(text);
        self.vehicles[w].route = Some(new);
        self.release(w);
        Some(self.update_message(w))
    }

    /// No way around a lost vehicle: `w` stops at its next node
    /// (cancelOrder) and hands its tickets on; its task goes back to the
    /// queue, or, when its pick has started, it keeps the pallet and the
    /// drop is planned again later.
    fn cut_short(&mut self, w: usize) -> Option<Outgoing> {
        let v = &mut self.vehicles[w];
        let route = v.route.as_mut()?;
        route.cancelled = true;
        let picked = v.load.is_some() || v.pick_status.is_some_and(|s| s != ActionStatus::Waiting);
        if let Some(t) = route.task.take() {
            if picked && route.pick_at.is_some_and(|p| p <= route.released) {
                v.resume = Some(t);
            } else {
                self.tasks[t].1 = TaskStatus::Queued;
            }
        }
        let serial = v.serial.clone();
        let text = format!("{serial}: no way around the lost vehicle, stops at its next node");
        self.log(text);
        let now = self.now_ms;
        self.instant(&serial, v::CANCEL_ORDER, now)
    }

    /// Nodes a new route of `w` must not pass: where idle and lost vehicles
    /// stand, the last node of every other order, what lost vehicles hold.
    fn blocked_nodes(&self, w: usize) -> Vec<bool> {
        let mut blocked = vec![false; self.graph.nodes.len()];
        for (i, v) in self.vehicles.iter().enumerate() {
            if i == w {
                continue;
            }
            match &v.route {
                Some(r) if !v.lost => blocked[r.goal()] = true,
                _ => blocked[v.node] = true,
            }
        }
        for (n, b) in self.lost_places().into_iter().enumerate() {
            blocked[n] |= b;
        }
        self.whole_zones(blocked)
    }

    /// A node blocked blocks every node of its zone.
    fn whole_zones(&self, mut blocked: Vec<bool>) -> Vec<bool> {
        let mut zone = vec![false; blocked.len()];
        for (n, &b) in blocked.iter().enumerate() {
            zone[self.graph.zone(n)] |= b;
        }
        for (n, b) in blocked.iter_mut().enumerate() {
            *b = zone[self.graph.zone(n)];
        }
        blocked
    }

    /// Nodes lost vehicles block (where they may stand, both ends of an edge).
    fn lost_places(&self) -> Vec<bool> {
        let mut blocked = vec![false; self.graph.nodes.len()];
        for (r, h) in self.held.iter().enumerate() {
            if let Some(h) = h
                && self.vehicles[*h].lost
            {
                if r < self.graph.nodes.len() {
                    blocked[r] = true;
                } else {
                    let e = &self.graph.edges[r - self.graph.nodes.len()];
                    blocked[e.a] = true;
                    blocked[e.b] = true;
                }
            }
        }
        self.whole_zones(blocked)
    }

    /// Task `t` is cut off by the lost vehicles: reported.
    fn cut(&mut self, t: usize, note: &str) {
        let lost: Vec<&str> = self
            .vehicles
            .iter()
            .filter(|v| v.lost)
            .map(|v| v.serial.as_str())
            .collect();
        let lost = lost.join(", ");
        let text = format!("task {} cut off by lost {lost}{note}", self.tasks[t].0.id);
        self.tasks[t].1 = TaskStatus::CutOff(lost);
        self.log(text);
    }

    /// Whether task `t` can be done from `at` at all while the lost
    /// vehicles stay where they are.
    fn cut_off(&self, at: usize, t: usize) -> bool {
        let lost = self.lost_places();
        let task = &self.tasks[t].0;
        let (Some(from), Some(to)) = (self.graph.node(&task.from), self.graph.node(&task.to))
        else {
            return true;
        };
        self.way(at, Some(from), to, &lost).is_none()
    }

    /// from -> (pick) -> to around `blocked`; the pick's index in the way.
    fn way(
        &self,
        from: usize,
        pick: Option<usize>,
        to: usize,
        blocked: &[bool],
    ) -> Option<(Vec<usize>, Option<usize>)> {
        let b = |n: usize| blocked[n];
        if blocked[to] || pick.is_some_and(|p| blocked[p]) {
            return None;
        }
        match pick {
            None => Some((self.graph.shortest(from, to, b)?.0, None)),
            Some(p) => {
                let (mut way, _) = self.graph.shortest(from, p, b)?;
                let at = way.len() - 1;
                let (rest, _) = self.graph.shortest(p, to, b)?;
                way.extend(&rest[1..]);
                Some((way, Some(at)))
            }
        }
    }

    /// The cost of giving vehicle `w` the task `t`: the length still to
    /// drive for its route and its queue, then to the pallet and on to its
    /// destination, m.
    fn cost(&mut self, w: usize, t: usize) -> Option<f64> {
        let g = Arc::clone(&self.graph);
        let v = &self.vehicles[w];
        let mut cost = 0.0;
        let mut at = v.node;
        if let Some(r) = &v.route {
            cost += g.length(&r.nodes[r.reached..]);
            at = r.goal();
        }
        let mut legs = Vec::new();
        for &q in v.queue.iter().chain([&t]) {
            let task = &self.tasks[q].0;
            let (from, to) = (g.node(&task.from)?, g.node(&task.to)?);
            legs.push((at, from));
            legs.push((from, to));
            at = to;
        }
        for (a, b) in legs {
            let d = self
                .distances
                .entry(a)
                .or_insert_with(|| g.distances_from(a))[b];
            if !d.is_finite() {
                return None;
            }
            cost += d;
        }
        Some(cost)
    }

    /// One planning round at `now_ms`: assign queued tasks, start the
    /// next task of each free vehicle (a new order), grow the bases that
    /// can grow (order updates).
    pub fn step(&mut self, now_ms: u64) -> Vec<Outgoing> {
        self.now_ms = now_ms;
        let mut out = Vec::new();
        for t in 0..self.tasks.len() {
            if self.tasks[t].1 != TaskStatus::Queued {
                continue;
            }
            let mut best: Option<(f64, usize)> = None;
            for w in 0..self.vehicles.len() {
                if self.vehicles[w].lost {
                    continue;
                }
                if let Some(c) = self.cost(w, t)
                    && best.is_none_or(|(b, _)| c < b)
                {
                    best = Some((c, w));
                }
            }
            if let Some((c, w)) = best {
                self.vehicles[w].queue.push_back(t);
                self.tasks[t].1 = TaskStatus::Assigned(self.vehicles[w].serial.clone());
                let text = format!(
                    "task {} to {} (cost {c:.1} m)",
                    self.tasks[t].0.id, self.vehicles[w].serial
                );
                self.log(text);
            }
        }
        for w in 0..self.vehicles.len() {
            if self.vehicles[w].lost {
                continue;
            }
            if self.vehicles[w].route.is_none() {
                out.extend(self.start_next(w));
            } else if self.release(w) {
                out.push(self.update_message(w));
            }
        }
        for _ in 0..self.vehicles.len() {
            if !self.break_cycle(&mut out) {
                break;
            }
        }
        out
    }

    /// Plan the vehicle's next task (or its way home) as a new order.
    fn start_next(&mut self, w: usize) -> Option<Outgoing> {
        let blocked = self.blocked_nodes(w);
        let at = self.vehicles[w].node;
        let home = self.vehicles[w].home;
        // What a lost vehicle cuts off for good is reported, not waited for.
        let lost = self.lost_places();
        if let Some(t) = self.vehicles[w].resume {
            let to = self.graph.node(&self.tasks[t].0.to)?;
            if self.way(at, None, to, &lost).is_none() {
                self.vehicles[w].resume = None;
                self.cut(
                    t,
                    &format!(" (pallet on {}'s fork)", self.vehicles[w].serial),
                );
            }
        }
        if let Some(&t) = self.vehicles[w].queue.front()
            && self.cut_off(at, t)
        {
            self.vehicles[w].queue.pop_front();
            self.cut(t, "");
            return None;
        }
        // A pallet on the fork first (its drop only), then the queue.
        let resume = self.vehicles[w].resume.and_then(|t| {
            let to = self.graph.node(&self.tasks[t].0.to)?;
            let (way, _) = self.way(at, None, to, &blocked)?;
            Some((Some(t), way, None))
        });
        let next = self.vehicles[w].queue.front().and_then(|&t| {
            let task = &self.tasks[t].0;
            let (from, to) = (self.graph.node(&task.from)?, self.graph.node(&task.to)?);
            let (way, pick_at) = self.way(at, Some(from), to, &blocked)?;
            Some((Some(t), way, pick_at))
        });
        let pending = self.vehicles[w].resume.is_some();
        let (task, way, pick_at) = match (resume, next) {
            (Some(resume), _) => {
                self.vehicles[w].resume = None;
                resume
            }
            (None, Some(next)) if !pending => {
                self.vehicles[w].queue.pop_front();
                next
            }
            // Nothing to do, or the next stations taken for now (one may
            // be taken by this very truck standing there): home, off the
            // aisles, rather than wait on a node others need.
            _ if at != home && self.go_home => {
                let (way, _) = self.way(at, None, home, &blocked)?;
                (None, way, None)
            }
            _ => return None,
        };
        let mut edges = Vec::with_capacity(way.len());
        for pair in way.windows(2) {
            edges.push(self.graph.edge_between(pair[0], pair[1])?);
        }
        let v = &mut self.vehicles[w];
        v.orders_sent += 1;
        v.pick_status = None;
        v.drop_status = None;
        let route = Route {
            order_id: format!("{}-{}", v.serial, v.orders_sent),
            update_id: 0,
            task,
            nodes: way,
            edges,
            pick_at,
            reached: 0,
            released: 0,
            sent_base: 0,
            first_seq: 0,
            cancelled: false,
        };
        // Tickets for everything after the node it stands on (whose
        // ticket it has at the head already).
        for k in 1..2 * route.nodes.len() - 1 {
            let r = self.res(route.resource(k));
            self.push_ticket(r, w);
        }
        if let Some(t) = task
            && pick_at.is_some()
        {
            self.tasks[t].1 = TaskStatus::Running(self.vehicles[w].serial.clone());
        }
        let text = format!(
            "{} order {}: {}",
            self.vehicles[w].serial,
            route.order_id,
            route
                .nodes
                .iter()
                .map(|&n| self.graph.nodes[n].name.as_str())
                .collect::<Vec<_>>()
                .join(" ")
        );
        self.log(text);
        self.vehicles[w].route = Some(route);
        self.release(w);
        Some(self.order_message(w, 0))
    }

    /// Release to `w` the edges and nodes ahead whose ticket is at the
    /// head of their queue, up to [`Self::lookahead`] nodes past the last
    /// reached. True when the base grew.
    fn release(&mut self, w: usize) -> bool {
        let Some(route) = self.vehicles[w].route.clone() else {
            return false;
        };
        let mut released = route.released;
        while released + 1 < route.nodes.len() && released < route.reached + self.lookahead {
            let (e, n) = (
                route.resource(2 * released + 1),
                route.resource(2 * released + 2),
            );
            let free = |r: Resource| {
                let i = self.res(r);
                self.queues[i].front() == Some(&w) && self.held[i].is_none_or(|h| h == w)
            };
            if !(free(e) && free(n)) {
                break;
            }
            for r in [e, n] {
                let i = self.res(r);
                self.held[i] = Some(w);
            }
            released += 1;
        }
        let grew = released > route.released;
        if let Some(r) = &mut self.vehicles[w].route {
            r.released = released;
        }
        grew
    }

    fn header(&mut self, w: usize, ia: bool) -> Header {
        let v = &mut self.vehicles[w];
        let id = if ia {
            v.ia_header += 1;
            v.ia_header
        } else {
            v.order_header += 1;
            v.order_header
        };
        Header::new(id, self.now_ms, &v.serial)
    }

    fn update_message(&mut self, w: usize) -> Outgoing {
        let Some(r) = &mut self.vehicles[w].route else {
            unreachable!("an update of a vehicle with a route");
        };
        r.update_id += 1;
        // The update stitches at the end of the base the vehicle was sent.
        let stitch = r.sent_base;
        self.order_message(w, stitch)
    }

    /// The order (or update) with the route's nodes from index `from`.
    fn order_message(&mut self, w: usize, from: usize) -> Outgoing {
        let header = self.header(w, false);
        let g = Arc::clone(&self.graph);
        let Some(r) = &mut self.vehicles[w].route else {
            unreachable!("an order of a vehicle with a route");
        };
        let task = r.task.map(|t| self.tasks[t].0.clone());
        let action = |kind: &str, task: &Task| v::Action {
            action_type: kind.into(),
            action_id: format!("{}-{kind}", r.order_id),
            blocking_type: v::BlockingType::Hard,
            action_parameters: vec![v::ActionParameter {
                key: v::LOAD_ID.into(),
                value: task.pallet.clone().into(),
            }],
        };
        let last = r.nodes.len() - 1;
        let nodes = (from..=last)
            .map(|i| {
                let n = &g.nodes[r.nodes[i]];
                let mut actions = Vec::new();
                // The stitching node's actions went with the base before.
                if let Some(task) = &task
                    && (i > from || r.update_id == 0)
                {
                    if r.pick_at == Some(i) {
                        actions.push(action(v::PICK, task));
                    }
                    if i == last {
                        actions.push(action(v::DROP, task));
                    }
                }
                v::Node {
                    node_id: n.name.clone(),
                    sequence_id: r.seq(i),
                    released: i <= r.released,
                    node_position: Some(v::NodePosition {
                        x: n.x_m,
                        y: n.y_m,
                        map_id: v::MAP_ID.into(),
                    }),
                    actions,
                }
            })
            .collect();
        let edges = (from..last)
            .map(|i| {
                let e = &g.edges[r.edges[i]];
                v::Edge {
                    edge_id: e.name.clone(),
                    sequence_id: r.seq(i) + 1,
                    released: i < r.released,
                    start_node_id: g.nodes[r.nodes[i]].name.clone(),
                    end_node_id: g.nodes[r.nodes[i + 1]].name.clone(),
                    max_speed: None,
                    length: Some(e.length_m),
                    actions: Vec::new(),
                }
            })
            .collect();
        r.sent_base = r.released;
        Outgoing::Order(v::Order {
            header,
            order_id: r.order_id.clone(),
            order_update_id: r.update_id,
            nodes,
            edges,
        })
    }

    /// instantActions for a vehicle: startPause, stopPause or cancelOrder.
    pub fn instant(&mut self, serial: &str, action_type: &str, now_ms: u64) -> Option<Outgoing> {
        self.now_ms = now_ms;
        let w = self.vehicle(serial)?;
        let header = self.header(w, true);
        Some(Outgoing::InstantActions(v::InstantActions {
            actions: vec![v::Action {
                action_type: action_type.into(),
                action_id: format!("{serial}-ia-{}", header.header_id),
                blocking_type: v::BlockingType::Hard,
                action_parameters: Vec::new(),
            }],
            header,
        }))
    }

    /// The vehicle whose order runs task `id`.
    pub fn running(&self, id: &str) -> Option<String> {
        self.vehicles
            .iter()
            .find(|v| {
                v.route
                    .as_ref()
                    .and_then(|r| r.task)
                    .is_some_and(|t| self.tasks[t].0.id == id)
            })
            .map(|v| v.serial.clone())
    }

    /// Cancel the vehicle's order: it stops at its next node, what it
    /// holds beyond is freed then. Its task is cancelled unless the pallet
    /// is on the fork (then it stays carried: the operator decides).
    pub fn cancel(&mut self, serial: &str, now_ms: u64) -> Option<Outgoing> {
        let w = self.vehicle(serial)?;
        let route = self.vehicles[w].route.as_mut()?;
        route.cancelled = true;
        let task = route.task;
        if let Some(t) = task
            && self.vehicles[w].load.is_none()
        {
            self.tasks[t].1 = TaskStatus::Cancelled;
        }
        let text = format!("{serial}: order cancelled");
        self.log(text);
        self.instant(serial, v::CANCEL_ORDER, now_ms)
    }

    /// A vehicle's state: the nodes it reached free what lies behind, the
    /// pick and drop move its task on, a finished order frees the vehicle.
    pub fn on_state(&mut self, s: &v::State) {
        let Some(w) = self.vehicle(&s.header.serial_number) else {
            return;
        };
        if self.vehicles[w].lost {
            return;
        }
        let g = Arc::clone(&self.graph);
        if let Some(n) = g.node(&s.last_node_id) {
            self.vehicles[w].node = n;
        }
        self.vehicles[w].load = s.loads.first().and_then(|l| l.load_id.clone());
        let Some(route) = self.vehicles[w].route.clone() else {
            return;
        };
        if s.order_id != route.order_id {
            // The vehicle never took this order: rejected, the reason in its errors.
            let rejected = s.errors.iter().any(|e| {
                e.error_references
                    .iter()
                    .any(|r| r.reference_key == "orderId" && r.reference_value == route.order_id)
            });
            if rejected {
                self.give_up(w, s);
            }
            return;
        }
        let status = |kind: &str| {
            let id = format!("{}-{kind}", route.order_id);
            s.action_states
                .iter()
                .find(|a| a.action_id == id)
                .map(|a| a.action_status)
        };
        let (pick, drop) = (status(v::PICK), status(v::DROP));
        self.vehicles[w].pick_status = pick;
        self.vehicles[w].drop_status = drop;
        // The vehicle's layers gave up on the order (it failed its actions).
        if pick == Some(ActionStatus::Failed) || drop == Some(ActionStatus::Failed) {
            self.give_up(w, s);
            return;
        }
        if let Some(t) = route.task {
            let serial = self.vehicles[w].serial.clone();
            if pick == Some(ActionStatus::Finished) && drop != Some(ActionStatus::Finished) {
                self.tasks[t].1 = TaskStatus::Carrying(serial.clone());
            }
            if drop == Some(ActionStatus::Finished)
                && self.tasks[t].1 != TaskStatus::Done(serial.clone())
            {
                self.tasks[t].1 = TaskStatus::Done(serial.clone());
                let text = format!("task {} done by {serial}", self.tasks[t].0.id);
                self.log(text);
            }
        }
        // The node reached: free what lies behind it.
        let reached = (s.last_node_sequence_id.saturating_sub(route.first_seq) / 2) as usize;
        if reached > route.reached && reached <= route.released {
            for k in 2 * route.reached..2 * reached {
                self.pass(w, route.resource(k));
            }
            if let Some(r) = &mut self.vehicles[w].route {
                r.reached = reached;
            }
        }
        if route.cancelled && s.node_states.is_empty() && !s.driving {
            let mut rest = route.clone();
            rest.reached = reached.max(route.reached);
            self.drop_route(w, &rest);
            self.vehicles[w].route = None;
            return;
        }
        let at_goal = reached + 1 == route.nodes.len();
        let busy = s.action_states.iter().any(|a| {
            matches!(
                a.action_status,
                ActionStatus::Waiting | ActionStatus::Running | ActionStatus::Initializing
            )
        });
        if at_goal && !busy && !s.driving {
            self.vehicles[w].route = None;
        }
    }

    /// A ticket of `w` for resource `r`: at the back of the queue, or
    /// right after the tickets `w` has there already (a node visited twice,
    /// the spur of a pick: g s g). A vehicle's tickets at one resource stay
    /// together, so passing its first visit never hands the resource to
    /// another vehicle between its two visits.
    fn push_ticket(&mut self, r: usize, w: usize) {
        let q = &mut self.queues[r];
        match q.iter().rposition(|&t| t == w) {
            Some(last) => q.insert(last + 1, w),
            None => q.push_back(w),
        }
    }

    /// `w` passed resource `r`: its ticket goes, and the hold with it.
    fn pass(&mut self, w: usize, r: Resource) {
        let i = self.res(r);
        if self.queues[i].front() == Some(&w) {
            self.queues[i].pop_front();
        }
        // Held on while a second visit's ticket of the same vehicle follows.
        if self.held[i] == Some(w) && self.queues[i].front() != Some(&w) {
            self.held[i] = None;
        }
    }

    /// The vehicle rejected its order, or its layers failed it: the task
    /// fails with the reason, the route's tickets and holds beyond where it
    /// stands go.
    fn give_up(&mut self, w: usize, s: &v::State) {
        let Some(route) = self.vehicles[w].route.take() else {
            return;
        };
        // This order's errors, each once (a state keeps the older ones).
        let mut why = Vec::<String>::new();
        for e in &s.errors {
            let ours = e
                .error_references
                .iter()
                .any(|r| r.reference_key == "orderId" && r.reference_value == route.order_id);
            if let Some(d) = e
                .error_description
                .as_ref()
                .filter(|d| ours && !why.contains(d))
            {
                why.push(d.clone());
            }
        }
        let why = why.join("; ");
        if let Some(t) = route.task {
            self.tasks[t].1 = TaskStatus::Failed(why.clone());
        }
        let text = format!(
            "{} gave up {}: {why}",
            self.vehicles[w].serial, route.order_id
        );
        self.log(text);
        self.drop_route(w, &route);
    }

    /// Free the tickets and holds of `route` past the node last reached.
    fn drop_route(&mut self, w: usize, route: &Route) {
        let here = self.res(Resource::Node(route.nodes[route.reached]));
        for k in 2 * route.reached + 1..2 * route.nodes.len() - 1 {
            let i = self.res(route.resource(k));
            if i == here {
                // A later visit of the node it stands on: one ticket goes.
                if self.queues[i].iter().filter(|&&t| t == w).count() > 1
                    && let Some(pos) = self.queues[i].iter().rposition(|&t| t == w)
                {
                    self.queues[i].remove(pos);
                }
                continue;
            }
            if let Some(pos) = self.queues[i].iter().position(|&t| t == w) {
                self.queues[i].remove(pos);
            }
            if self.held[i] == Some(w) {
                self.held[i] = None;
            }
        }
    }

    /// No vehicle (but the lost) has an order or a task in its queue.
    pub fn at_rest(&self) -> bool {
        self.vehicles
            .iter()
            .all(|v| v.lost || (v.route.is_none() && v.queue.is_empty()))
    }

    /// True when every task is done, stranded or failed.
    pub fn settled(&self) -> bool {
        self.tasks.iter().all(|(_, s)| {
            matches!(
                s,
                TaskStatus::Done(_)
                    | TaskStatus::Stranded(_)
                    | TaskStatus::Failed(_)
                    | TaskStatus::Cancelled
                    | TaskStatus::CutOff(_)
            )
        })
    }
}
