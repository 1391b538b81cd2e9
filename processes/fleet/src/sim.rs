//! The step simulation of a fleet, with no processes: N vehicle cores
//! ([`Link`]) drive their released routes at a constant speed, the manager
//! plans and releases, and messages pass at once between them. Every tick
//! checks what traffic control promises: no two vehicles on the same node or
//! edge, each vehicle only where it was released, and no cycle of waits.

use crate::graph::Graph;
use crate::link::{Link, Verdict};
use crate::traffic::{Manager, Outgoing, Resource, Task, TaskStatus};
use crate::vda5050 as v;
use std::collections::HashMap;
use std::sync::Arc;

/// A message that passed, as JSON, with its kind (`order`,
/// `instantActions`, `state`, `connection`, `factsheet`) and the vehicle.
#[derive(Debug, Clone)]
pub struct Sent {
    pub kind: &'static str,
    pub serial: String,
    pub json: serde_json::Value,
}

/// Per vehicle: how far it drove and how long it waited for reservations.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Driven {
    pub distance_m: f64,
    /// Time stopped at a node with the rest of its route not yet released, s.
    pub waited_s: f64,
    /// Where it waited, node names, each once in order.
    pub waited_at: Vec<String>,
}

pub struct World {
    pub manager: Manager,
    pub links: Vec<Link>,
    lost: Vec<bool>,
    pub now_ms: u64,
    pub dt_ms: u64,
    pub v_mps: f64,
    /// A state is sent on every change and at least this often, ms.
    pub state_every_ms: u64,
    last_state_ms: Vec<u64>,
    pub driven: Vec<Driven>,
    /// Every message that passed, when recording.
    pub record: Option<Vec<Sent>>,
    /// Orders the vehicles rejected (serial, reason).
    pub rejected: Vec<(String, String)>,
    /// The most vehicles that waited at once.
    pub max_waiting: usize,
}

fn json<T: serde::Serialize>(m: &T) -> serde_json::Value {
    serde_json::to_value(m).expect("messages serialise")
}

impl World {
    /// Vehicles `(serial, node)`; each node is also the vehicle's home.
    pub fn new(graph: Arc<Graph>, vehicles: &[(&str, &str)]) -> Result<Self, String> {
        let mut manager = Manager::new(Arc::clone(&graph));
        let mut links = Vec::new();
        for (serial, node) in vehicles {
            manager.add_vehicle(serial, node)?;
            let n = graph
                .node(node)
                .ok_or_else(|| format!("unknown node `{node}`"))?;
            links.push(Link::new(serial, Arc::clone(&graph), n));
        }
        let n = links.len();
        Ok(Self {
            manager,
            links,
            lost: vec![false; n],
            now_ms: 1_766_361_600_000,
            dt_ms: 100,
            v_mps: 1.0,
            state_every_ms: 1000,
            last_state_ms: vec![0; n],
            driven: vec![Driven::default(); n],
            record: None,
            rejected: Vec::new(),
            max_waiting: 0,
        })
    }

    pub fn task(&mut self, id: &str, pallet: &str, from: &str, to: &str) -> Result<(), String> {
        self.manager
            .add_task(Task {
                id: id.into(),
                pallet: pallet.into(),
                from: from.into(),
                to: to.into(),
            })
            .map(|_| ())
    }

    fn index(&self, serial: &str) -> Option<usize> {
        self.links.iter().position(|l| l.serial == serial)
    }

    fn log(&mut self, kind: &'static str, serial: &str, json: serde_json::Value) {
        if let Some(r) = &mut self.record {
            r.push(Sent {
                kind,
                serial: serial.into(),
                json,
            });
        }
    }

    /// Hand messages from the manager to the vehicles.
    pub fn deliver(&mut self, out: Vec<Outgoing>) {
        for m in out {
            let Some(i) = self.index(m.serial()) else {
                continue;
            };
            match &m {
                Outgoing::Order(o) => self.log("order", &o.header.serial_number.clone(), json(o)),
                Outgoing::InstantActions(a) => {
                    self.log("instantActions", &a.header.serial_number.clone(), json(a))
                }
            }
            if self.lost[i] {
                continue;
            }
            match m {
                Outgoing::Order(o) => {
                    if let Verdict::Rejected(r) = self.links[i].on_order(&o) {
                        self.rejected
                            .push((o.header.serial_number.clone(), r.description));
                    }
                }
                Outgoing::InstantActions(a) => self.links[i].on_instant_actions(&a),
            }
            self.publish(i);
        }
    }

    /// Vehicle `i` publishes its state now.
    pub fn publish(&mut self, i: usize) {
        let s = self.links[i].state(self.now_ms);
        self.last_state_ms[i] = self.now_ms;
        self.log("state", &s.header.serial_number.clone(), json(&s));
        self.manager.on_state(&s);
    }

    /// Vehicle `serial` is lost: it stops where it is and sends nothing more.
    pub fn lose(&mut self, serial: &str) {
        let Some(i) = self.index(serial) else { return };
        self.lost[i] = true;
        let c = self.links[i].connection(2, self.now_ms, v::ConnectionState::Connectionbroken);
        self.log("connection", serial, json(&c));
        let out = self.manager.vehicle_lost(serial, self.now_ms);
        self.deliver(out);
    }

    /// One tick: the manager plans, the vehicles move and report, and the
    /// promises of traffic control are checked.
    pub fn tick(&mut self) -> Result<(), String> {
        self.tick_with(|m, now_ms| m.step(now_ms))
    }

    /// [`Self::tick`] with the manager's planning round done by `plan`
    /// (the bench times it there).
    pub fn tick_with(
        &mut self,
        plan: impl FnOnce(&mut Manager, u64) -> Vec<Outgoing>,
    ) -> Result<(), String> {
        let out = plan(&mut self.manager, self.now_ms);
        // After the planning round, which breaks what cycle it can.
        if let Some(cycle) = self.manager.deadlock() {
            return Err(format!("t={} ms: deadlock {cycle:?}", self.now_ms));
        }
        self.deliver(out);
        let dt_s = self.dt_ms as f64 / 1000.0;
        let mut waiting = 0;
        for i in 0..self.links.len() {
            if self.lost[i] {
                continue;
            }
            let before = self.links[i].position();
            let changed = self.links[i].step(dt_s, self.v_mps);
            let after = self.links[i].position();
            let moved = (after.0 - before.0).hypot(after.1 - before.1);
            self.driven[i].distance_m += moved;
            if moved == 0.0 && self.links[i].on_edge().is_some() && !self.links[i].paused() {
                return Err(format!(
                    "t={} ms: {} stopped in an edge",
                    self.now_ms, self.links[i].serial
                ));
            }
            if moved == 0.0 && self.links[i].held_up() {
                waiting += 1;
                self.driven[i].waited_s += dt_s;
                let here = self.manager.graph().nodes[self.links[i].node()]
                    .name
                    .clone();
                if self.driven[i].waited_at.last() != Some(&here) {
                    self.driven[i].waited_at.push(here);
                }
            }
            if changed || self.now_ms >= self.last_state_ms[i] + self.state_every_ms {
                self.publish(i);
            }
        }
        self.max_waiting = self.max_waiting.max(waiting);
        self.now_ms += self.dt_ms;
        self.check()
    }

    /// Where each vehicle is: its node, or its edge and the node it drives
    /// to (a node as its zone, which traffic control holds whole).
    pub fn occupied(&self, i: usize) -> Vec<Resource> {
        let l = &self.links[i];
        let g = self.manager.graph();
        let mut r = vec![Resource::Node(g.zone(l.node()))];
        if let Some(e) = l.on_edge() {
            let next = if g.edges[e].a == l.node() {
                g.edges[e].b
            } else {
                g.edges[e].a
            };
            r.push(Resource::Edge(e));
            r.push(Resource::Node(g.zone(next)));
        }
        r
    }

    /// No two vehicles on one node or edge; each only on what the manager
    /// released to it (the cycle of waits is checked after each planning round).
    pub fn check(&self) -> Result<(), String> {
        let held: HashMap<Resource, &str> = self.manager.reservations().into_iter().collect();
        let mut at: HashMap<Resource, usize> = HashMap::new();
        let g = self.manager.graph();
        let name = |r: Resource| match r {
            Resource::Node(n) => g.nodes[n].name.clone(),
            Resource::Edge(e) => g.edges[e].name.clone(),
        };
        for i in 0..self.links.len() {
            for r in self.occupied(i) {
                // (Both ends of a spur may be one zone.)
                if let Some(o) = at.insert(r, i)
                    && o != i
                {
                    return Err(format!(
                        "t={} ms: {} and {} both on {}",
                        self.now_ms,
                        self.links[o].serial,
                        self.links[i].serial,
                        name(r)
                    ));
                }
                if held.get(&r) != Some(&self.links[i].serial.as_str()) {
                    return Err(format!(
                        "t={} ms: {} on {} released to {:?}",
                        self.now_ms,
                        self.links[i].serial,
                        name(r),
                        held.get(&r)
                    ));
                }
            }
        }
        Ok(())
    }

    /// Tick until every task is settled and every vehicle idle, at most
    /// `max_s` of simulated time; Err on a broken promise or the time out.
    pub fn run(&mut self, max_s: f64) -> Result<f64, String> {
        let start = self.now_ms;
        let end = start + (max_s * 1000.0) as u64;
        while self.now_ms < end {
            self.tick()?;
            if self.manager.settled() && self.manager.at_rest() {
                return Ok((self.now_ms - start) as f64 / 1000.0);
            }
        }
        let open: Vec<String> = self
            .manager
            .tasks()
            .filter(|(_, s)| !matches!(s, TaskStatus::Done(_)))
            .map(|(t, s)| format!("{} {s:?}", t.id))
            .collect();
        Err(format!("not settled after {max_s} s: {open:?}"))
    }
}
