//! The order as the vehicle's own layers run it: pure, no I/O. An accepted
//! order that moves a pallet (a pick at one station, then a drop at
//! another) becomes one task of the deliberative layer (pallet, from, to);
//! the sequencer's progress on that task becomes the order's progress:
//!
//! - a via point of the order is reached when the vehicle's pose comes
//!   within `reach_m` of it (every released node before it too: a pose
//!   sample may fall between two);
//! - the pick's station is reached, and the pick runs, when the sequencer
//!   starts the task's Engage step; it is finished after the Lift (the
//!   pallet is on the fork);
//! - the drop's station is reached, and the drop runs, at the Place step;
//!   it is finished when the deliberative layer counts the task done.
//!
//! The deliberative layer plans its own path with its A* over the same
//! roadmap: the route in the order is checked (the link's core refuses a
//! node or an edge not on the map) and reported, not steered along
//! (docs/fleet.md says what is missing). Traffic control still holds: at
//! the end of its base, with more of the order not released, the truck is
//! held by the operator's pause ([`TrafficHold`]) until the base grows. An order the layers cannot do is
//! rejected whole before the link takes it; a task they refuse or fail
//! later fails the order, the reason in `state.errors`.

use fleet::link::{self, Link, Measured, Rejection, Verdict};
use fleet::vda5050 as v;
use shared::msg::{self, Plan, PlanStatus, SeqState, SequencerState, StepKind, TaskRequest};

/// The truck held at the end of its base: the deliberative layer drives
/// its own path on through the order's nodes, so the link stops it there
/// with the operator's pause (the sequencer holds in Paused from any
/// state) and lets it go with a resume when the manager releases more.
/// A pause of the manager's own (startPause) is never undone by it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrafficHold {
    pub holding: bool,
}

impl TrafficHold {
    /// `held_up`: the link stands at the end of its base with more of the
    /// order not released (`Link::held_up`); `paused`: the manager paused
    /// it. Some(true) to pause now, Some(false) to resume now.
    pub fn step(&mut self, held_up: bool, paused: bool) -> Option<bool> {
        match (self.holding, held_up) {
            (false, true) => {
                self.holding = true;
                Some(true)
            }
            (true, false) => {
                self.holding = false;
                (!paused).then_some(false)
            }
            _ => None,
        }
    }
}

/// The pallet move of the running order, as asked of the deliberative layer.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Work {
    pub order_id: String,
    /// The request's seq on deliberative/task (a new seq is a new request).
    pub request_seq: u64,
    pub pallet: String,
    pub from: String,
    pub to: String,
    /// The order's nodes, the way the truck follows (the manager's route:
    /// traffic control holds only along it).
    #[serde(default)]
    pub route: Vec<String>,
    /// The deliberative layer's task id once it runs it, and its count of
    /// tasks done then (one more: this one is done).
    pub task_id: Option<u32>,
    pub done_before: u32,
    /// The deliberative layer answered the request (accepted).
    pub answered: bool,
}

/// The link's core and the work it gave the vehicle's layers.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Follower {
    pub link: Link,
    pub work: Option<Work>,
    reach_m: f64,
}

/// What the mesh says now.
#[derive(Debug, Clone, Copy, Default)]
pub struct Mesh {
    /// The NAV200's pose, when valid.
    pub pose: Option<(f64, f64, f64)>,
    pub speed_mps: f64,
    pub plan: Option<Plan>,
    pub sequencer: Option<SequencerState>,
}

impl Follower {
    pub fn new(link: Link, reach_m: f64) -> Self {
        Self {
            link,
            work: None,
            reach_m,
        }
    }

    /// An order (new or an update): checked whole by the link's core, and
    /// a new one also for what the vehicle's layers can do. The request to
    /// publish on deliberative/task when it starts a pallet move; `seq` is
    /// the time now in ns (a new seq is a new request), also its stamp.
    pub fn on_order(&mut self, order: &v::Order, seq: u64) -> (Verdict, Option<TaskRequest>) {
        let new = order.order_id != self.link.order_id();
        let mv = if new {
            match pallet_move(order).and_then(|mv| {
                if let Some(n) = order.nodes.iter().find(|n| n.node_id.len() > msg::NAME_LEN) {
                    Err(format!(
                        "node `{}`: this vehicle's layers take names of {} bytes at most",
                        n.node_id,
                        msg::NAME_LEN
                    ))
                } else if order.nodes.len() > msg::MAX_ROUTE {
                    Err(format!(
                        "{} nodes: this vehicle's layers follow a route of {} at most",
                        order.nodes.len(),
                        msg::MAX_ROUTE
                    ))
                } else {
                    Ok(mv)
                }
            }) {
                Ok(mv) => Some(mv),
                Err(why) => {
                    return (
                        self.link
                            .reject(Rejection::new(link::ORDER_ERROR, order, why)),
                        None,
                    );
                }
            }
        } else {
            None
        };
        let verdict = self.link.on_order(order);
        let request = match (&verdict, mv) {
            (Verdict::Accepted, Some((pallet, from, to))) => {
                let w = Work {
                    order_id: order.order_id.clone(),
                    request_seq: seq,
                    pallet,
                    from,
                    to,
                    route: order.nodes.iter().map(|n| n.node_id.clone()).collect(),
                    task_id: None,
                    done_before: 0,
                    answered: false,
                };
                let r = w.request(seq);
                self.work = Some(w);
                Some(r)
            }
            _ => None,
        };
        (verdict, request)
    }

    /// The request to publish again while the deliberative layer has not
    /// answered it (iceoryx2 hands a late subscriber the latest sample only
    /// on the next send), stamped `now_ns`.
    pub fn pending_request(&self, now_ns: u64) -> Option<TaskRequest> {
        self.work
            .as_ref()
            .filter(|w| !w.answered && w.order_id == self.link.order_id())
            .map(|w| w.request(now_ns))
    }

    /// Follow the vehicle's layers; true when something the state reports
    /// changed (a node reached, an action's status, an error).
    pub fn follow(&mut self, m: &Mesh) -> bool {
        let before = self.signature();
        if let Some((x, y, theta)) = m.pose {
            self.link.set_measured(Measured {
                x_m: x,
                y_m: y,
                theta_rad: theta,
                driving: m.speed_mps.abs() > 0.02,
            });
            self.reach_via_points(x, y);
        }
        if let Some(plan) = &m.plan {
            self.on_plan(plan);
        }
        if let (Some(plan), Some(s)) = (&m.plan, &m.sequencer) {
            self.on_progress(plan, s);
        }
        self.signature() != before
    }

    fn on_plan(&mut self, p: &Plan) {
        let Some(w) = self.work.as_mut() else { return };
        if w.order_id != self.link.order_id() || self.link.idle() {
            return;
        }
        if p.request_seq == w.request_seq && !w.answered {
            if !p.request_accepted {
                let why = format!("the vehicle refused the task: {}", msg::text(&p.reason));
                self.fail(why);
                return;
            }
            w.answered = true;
        }
        let ours = p.task_id != 0
            && msg::text(&p.pallet) == w.pallet
            && msg::text(&p.from) == w.from
            && msg::text(&p.to) == w.to;
        if w.answered && w.task_id.is_none() && ours && p.status == PlanStatus::Active as u8 {
            w.task_id = Some(p.task_id);
            w.done_before = p.tasks_done;
        }
        if w.task_id == Some(p.task_id)
            && matches!(
                PlanStatus::try_from(p.status),
                Ok(PlanStatus::Failed | PlanStatus::Cancelled)
            )
        {
            let why = format!("the task failed: {}", msg::text(&p.reason));
            self.fail(why);
            return;
        }
        // Done: the deliberative layer counted it (the sequencer completed it).
        if w.task_id.is_some() && p.tasks_done > w.done_before {
            let to = w.to.clone();
            self.link.arrive_through(&to);
            self.run_due(v::DROP);
            self.finish_due(v::DROP);
        }
    }

    fn on_progress(&mut self, p: &Plan, s: &SequencerState) {
        let Some(w) = &self.work else { return };
        let Some(id) = w.task_id else { return };
        if s.task_id != id || p.task_id != id {
            return;
        }
        if SeqState::try_from(s.state) == Ok(SeqState::Failed) {
            let why = format!("the sequencer failed: {}", msg::text(&s.reason));
            self.fail(why);
            return;
        }
        let first = |kind: StepKind| {
            p.steps()
                .iter()
                .position(|st| StepKind::try_from(st.kind) == Ok(kind))
        };
        let i = usize::from(s.step_index);
        let (from, to) = (w.from.clone(), w.to.clone());
        if first(StepKind::Engage).is_some_and(|e| i >= e) {
            self.link.arrive_through(&from);
            self.run_due(v::PICK);
        }
        if first(StepKind::Lift).is_some_and(|l| i > l) {
            self.finish_due(v::PICK);
        }
        if first(StepKind::Place).is_some_and(|pl| i >= pl) {
            self.link.arrive_through(&to);
            self.run_due(v::DROP);
        }
    }

    /// The layers gave up on the work: the order fails once, and the work
    /// goes (the failed plan and sequencer state stay the latest samples, and
    /// would fail it again on every look, each time one more error).
    fn fail(&mut self, why: String) {
        self.link.fail_order(link::ORDER_ERROR, why);
        self.work = None;
    }

    /// Start the due action if it is of `kind`.
    fn run_due(&mut self, kind: &str) {
        if self
            .link
            .due_action()
            .is_some_and(|a| a.action_type == kind)
            && !self.link.action_running()
        {
            self.link.start_action();
        }
    }

    /// Finish the running action if it is of `kind`.
    fn finish_due(&mut self, kind: &str) {
        if self
            .link
            .due_action()
            .is_some_and(|a| a.action_type == kind)
            && self.link.action_running()
        {
            self.link.finish_action();
        }
    }

    /// Via points ahead, up to the next station (reached by the sequencer's
    /// steps, not by the pose: its spur's node is the pallet's face).
    fn reach_via_points(&mut self, x: f64, y: f64) {
        let stations: Vec<&str> = self
            .work
            .iter()
            .flat_map(|w| [w.from.as_str(), w.to.as_str()])
            .collect();
        let hit = self
            .link
            .ahead()
            .iter()
            .take_while(|n| !stations.contains(&n.node_id.as_str()))
            .filter(|n| {
                n.node_position
                    .as_ref()
                    .is_some_and(|p| (p.x - x).hypot(p.y - y) <= self.reach_m)
            })
            .map(|n| n.node_id.clone())
            .last();
        if let Some(n) = hit {
            self.link.arrive_through(&n);
        }
    }

    /// What a state reports, apart from the pose and the stamps.
    fn signature(&self) -> String {
        let l = &self.link;
        let actions: Vec<String> = l
            .action_states()
            .iter()
            .map(|a| format!("{}:{:?}", a.action_id, a.action_status))
            .collect();
        format!(
            "{}/{}/{}/{}/{:?}/{}/{}/{}",
            l.order_id(),
            l.order_update_id(),
            l.node(),
            l.ahead().len(),
            l.load(),
            l.errors().len(),
            l.paused(),
            actions.join(",")
        )
    }
}

impl Work {
    fn request(&self, stamp_ns: u64) -> TaskRequest {
        TaskRequest {
            stamp_ns,
            seq: self.request_seq,
            cancel: false,
            pallet: msg::name(&self.pallet),
            from: msg::name(&self.from),
            to: msg::name(&self.to),
            route_len: self.route.len().min(msg::MAX_ROUTE) as u8,
            route: std::array::from_fn(|i| msg::name(self.route.get(i).map_or("", String::as_str))),
        }
    }
}

/// The pallet move of a new order: one pick, then one drop of the same
/// load, at different nodes. Anything else this vehicle's layers cannot do
/// (a bare drive, a drop without its pick, two moves in one order): the
/// reason.
pub fn pallet_move(order: &v::Order) -> Result<(String, String, String), String> {
    let mut picks = Vec::new();
    let mut drops = Vec::new();
    for n in &order.nodes {
        for a in &n.actions {
            let load = a.param(v::LOAD_ID).unwrap_or_default().to_string();
            match a.action_type.as_str() {
                v::PICK => picks.push((load, n.node_id.clone(), n.sequence_id)),
                v::DROP => drops.push((load, n.node_id.clone(), n.sequence_id)),
                _ => {}
            }
        }
    }
    match (picks.as_slice(), drops.as_slice()) {
        ([(pl, from, ps)], [(dl, to, ds)]) if pl == dl && ps < ds && from != to => {
            Ok((pl.clone(), from.clone(), to.clone()))
        }
        ([], []) => Err(
            "an order without a pick and a drop: this vehicle's layers take pallet moves only"
                .into(),
        ),
        _ => Err(format!(
            "{} pick(s) and {} drop(s): this vehicle takes one pick, then the drop of the same load elsewhere",
            picks.len(),
            drops.len()
        )),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use fleet::graph::Graph;
    use fleet::traffic::{Manager, Outgoing, Task, TaskStatus};
    use shared::map::Map;
    use shared::msg::PlanStep;
    use std::path::Path;
    use std::sync::Arc;

    pub(crate) fn graph() -> Arc<Graph> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let map = Map::load(&root.join("config/maps/warehouse.toml")).unwrap();
        Arc::new(Graph::from_map_with_stations(&map).unwrap())
    }

    pub(crate) fn follower(g: &Arc<Graph>) -> Follower {
        Follower::new(Link::new("t1", Arc::clone(g), g.node("v1").unwrap()), 1.0)
    }

    fn orders(out: Vec<Outgoing>) -> Vec<v::Order> {
        out.into_iter()
            .filter_map(|o| match o {
                Outgoing::Order(o) => Some(o),
                _ => None,
            })
            .collect()
    }

    /// The deliberative layer's plan for the task: the paper's series of
    /// steps (travel, engage, lift, retreat, travel, lift, place, lower, retreat).
    pub(crate) fn plan(seq: u64, status: PlanStatus, done: u32) -> Plan {
        use StepKind::*;
        let kinds = [
            Travel, Engage, Lift, Retreat, Travel, Lift, Place, Lower, Retreat,
        ];
        let mut p = Plan {
            request_seq: seq,
            request_accepted: true,
            task_id: 1,
            status: status as u8,
            tasks_done: done,
            step_count: kinds.len() as u8,
            pallet: msg::name("P1"),
            from: msg::name("pickup"),
            to: msg::name("drop"),
            ..Default::default()
        };
        for (slot, k) in p.steps.iter_mut().zip(kinds) {
            *slot = PlanStep {
                kind: k as u8,
                ..Default::default()
            };
        }
        p
    }

    fn at_step(i: u8) -> SequencerState {
        SequencerState {
            task_id: 1,
            step_index: i,
            state: SeqState::PathTracking as u8,
            ..Default::default()
        }
    }

    #[test]
    fn a_managers_order_runs_as_one_task_of_the_deliberative_layer() {
        let g = graph();
        let mut mgr = Manager::new(Arc::clone(&g));
        mgr.go_home = false;
        mgr.add_vehicle("t1", "v1").unwrap();
        mgr.add_task(Task {
            id: "t1".into(),
            pallet: "P1".into(),
            from: "pickup".into(),
            to: "drop".into(),
        })
        .unwrap();
        let mut f = follower(&g);
        let first = orders(mgr.step(0)).remove(0);
        let (verdict, request) = f.on_order(&first, 42);
        assert_eq!(verdict, Verdict::Accepted);
        let r = request.expect("a task for the deliberative layer");
        assert_eq!(
            (
                r.seq,
                msg::text(&r.pallet),
                msg::text(&r.from),
                msg::text(&r.to)
            ),
            (42, "P1", "pickup", "drop")
        );
        // The whole route of the order, horizon included, to keep to.
        let route: Vec<&str> = r.route().collect();
        let sent: Vec<&str> = first.nodes.iter().map(|n| n.node_id.as_str()).collect();
        assert_eq!(route, sent);
        assert!(route.len() >= 3 && route.contains(&"pickup"), "{route:?}");
        assert!(f.pending_request(43).is_some(), "sent again until answered");
        let mut m = Mesh {
            plan: Some(plan(42, PlanStatus::Active, 0)),
            ..Default::default()
        };
        f.follow(&m);
        assert!(f.pending_request(44).is_none(), "answered");
        assert_eq!(f.work.as_ref().unwrap().task_id, Some(1));
        // Drive past the via points: each is reached, the manager grows the base.
        let mut tick = 1;
        let mut drive_to = |f: &mut Follower, mgr: &mut Manager, m: &mut Mesh, node: &str| {
            let n = &g.nodes[g.node(node).unwrap()];
            m.pose = Some((n.x_m + 0.3, n.y_m, 0.0));
            f.follow(m);
            mgr.on_state(&f.link.state(tick));
            tick += 1;
            for o in orders(mgr.step(tick)) {
                assert_eq!(f.on_order(&o, 0).0, Verdict::Accepted, "{o:?}");
            }
        };
        let way: Vec<String> = first.nodes.iter().map(|n| n.node_id.clone()).collect();
        let pick_at = way.iter().position(|n| n == "pickup").unwrap();
        for n in &way[1..pick_at] {
            drive_to(&mut f, &mut mgr, &mut m, n);
            assert_eq!(g.nodes[f.link.node()].name, *n);
        }
        // Engage: at the station, the pick runs; after the lift it is done.
        m.sequencer = Some(at_step(1));
        assert!(f.follow(&m));
        assert_eq!(g.nodes[f.link.node()].name, "pickup");
        assert!(f.link.action_running());
        m.sequencer = Some(at_step(3));
        f.follow(&m);
        assert_eq!(f.link.load(), Some("P1"));
        mgr.on_state(&f.link.state(100));
        assert_eq!(
            mgr.tasks().next().unwrap().1,
            &TaskStatus::Carrying("t1".into())
        );
        for o in orders(mgr.step(101)) {
            assert_eq!(f.on_order(&o, 0).0, Verdict::Accepted);
        }
        // Place at the drop's station, then the task counted done.
        m.sequencer = Some(at_step(6));
        f.follow(&m);
        assert_eq!(g.nodes[f.link.node()].name, "drop", "{:?}", f.link.ahead());
        m.plan = Some(plan(42, PlanStatus::Done, 1));
        f.follow(&m);
        assert!(f.link.idle() && f.link.load().is_none());
        mgr.on_state(&f.link.state(102));
        assert_eq!(
            mgr.tasks().next().unwrap().1,
            &TaskStatus::Done("t1".into())
        );
        // The checkpoint reads back, on the graph again.
        let json = serde_json::to_string(&f).unwrap();
        let back: Follower = serde_json::from_str(&json).unwrap();
        let link = back.link.with_graph(Arc::clone(&g)).unwrap();
        assert_eq!(
            (link.node(), link.order_id()),
            (f.link.node(), f.link.order_id())
        );
    }

    pub(crate) fn order(nodes: &[&str], actions: &[(usize, &str)]) -> v::Order {
        let g = graph();
        let node = |i: usize, name: &str| v::Node {
            node_id: name.into(),
            sequence_id: 2 * i as u32,
            released: true,
            node_position: None,
            actions: actions
                .iter()
                .filter(|(at, _)| *at == i)
                .map(|(_, kind)| v::Action {
                    action_type: (*kind).into(),
                    action_id: format!("a{i}{kind}"),
                    blocking_type: v::BlockingType::Hard,
                    action_parameters: vec![v::ActionParameter {
                        key: v::LOAD_ID.into(),
                        value: "P1".into(),
                    }],
                })
                .collect(),
        };
        v::Order {
            header: v::Header::new(1, 0, "t1"),
            order_id: "o1".into(),
            order_update_id: 0,
            nodes: nodes.iter().enumerate().map(|(i, n)| node(i, n)).collect(),
            edges: nodes
                .windows(2)
                .enumerate()
                .map(|(i, w)| v::Edge {
                    edge_id: g
                        .edge_between(g.node(w[0]).unwrap_or(0), g.node(w[1]).unwrap_or(0))
                        .map_or(format!("{}-{}", w[0], w[1]), |e| g.edges[e].name.clone()),
                    sequence_id: 2 * i as u32 + 1,
                    released: true,
                    start_node_id: w[0].into(),
                    end_node_id: w[1].into(),
                    max_speed: None,
                    length: None,
                    actions: Vec::new(),
                })
                .collect(),
        }
    }

    #[test]
    fn an_order_with_an_unknown_node_is_rejected_whole_with_the_reason() {
        let g = graph();
        let mut f = follower(&g);
        let o = order(&["v1", "nowhere", "drop"], &[(0, v::PICK), (2, v::DROP)]);
        let (verdict, request) = f.on_order(&o, 1);
        assert!(matches!(verdict, Verdict::Rejected(_)), "{verdict:?}");
        assert!(request.is_none(), "no task for the layers");
        let e = &f.link.errors()[0];
        assert_eq!(e.error_type, link::VALIDATION_ERROR);
        assert!(
            e.error_description
                .as_deref()
                .unwrap()
                .contains("unknown node `nowhere`"),
            "{e:?}"
        );
        assert!(f.link.idle() && f.link.order_id().is_empty());
    }

    #[test]
    fn what_the_layers_cannot_do_is_rejected_before_the_link_takes_it() {
        let g = graph();
        let mut f = follower(&g);
        // A bare drive: no pallet move.
        let (verdict, _) = f.on_order(&order(&["v1", "v2"], &[]), 1);
        assert!(matches!(verdict, Verdict::Rejected(_)));
        assert_eq!(f.link.errors()[0].error_type, link::ORDER_ERROR);
        assert!(f.link.order_id().is_empty());
        // A drop before its pick.
        let o = order(&["v1", "v6", "v5", "drop"], &[(1, v::DROP), (3, v::PICK)]);
        assert!(pallet_move(&o).is_err());
        let ok = order(&["v1", "v6", "v5", "drop"], &[(0, v::PICK), (3, v::DROP)]);
        assert_eq!(
            pallet_move(&ok).unwrap(),
            ("P1".into(), "v1".into(), "drop".into())
        );
    }

    #[test]
    fn a_task_the_deliberative_layer_refuses_fails_the_order_with_its_reason() {
        let g = graph();
        let mut f = follower(&g);
        let o = order(&["v1", "v6", "v5", "drop"], &[(0, v::PICK), (3, v::DROP)]);
        assert_eq!(f.on_order(&o, 7).0, Verdict::Accepted);
        let mut p = plan(7, PlanStatus::Idle, 0);
        p.request_accepted = false;
        msg::set_text(&mut p.reason, "pallet `P1` is not at `v1`");
        f.follow(&Mesh {
            plan: Some(p),
            ..Default::default()
        });
        assert!(f.link.idle());
        let e = f.link.errors().last().unwrap();
        assert!(
            e.error_description
                .as_deref()
                .unwrap()
                .contains("is not at `v1`")
        );
        assert!(
            f.link
                .action_states()
                .iter()
                .all(|a| a.action_status == v::ActionStatus::Failed)
        );
    }

    /// Seen on a real mesh: the sequencer's failed state is its latest
    /// sample, read again on every look; the order failed once per look and
    /// the state grew one error every 50 ms.
    #[test]
    fn a_failed_task_fails_the_order_once() {
        let g = graph();
        let mut f = follower(&g);
        let o = order(&["v1", "v6", "v5", "drop"], &[(0, v::PICK), (3, v::DROP)]);
        assert_eq!(f.on_order(&o, 7).0, Verdict::Accepted);
        let mut running = plan(7, PlanStatus::Active, 0);
        running.from = msg::name("v1"); // the order's pick
        let mut failed = at_step(1);
        failed.state = SeqState::Failed as u8;
        msg::set_text(&mut failed.reason, "the camera did not see the pallet");
        let seen = Mesh {
            plan: Some(running),
            sequencer: Some(failed),
            ..Default::default()
        };
        assert!(f.follow(&seen), "the failure is a change");
        for _ in 0..5 {
            assert!(!f.follow(&seen), "and only once");
        }
        assert_eq!(f.link.errors().len(), 1, "{:?}", f.link.errors());
        assert!(f.work.is_none() && f.link.idle());
    }

    #[test]
    fn the_truck_is_held_at_the_end_of_its_base_and_let_go_when_it_grows() {
        let mut h = TrafficHold::default();
        assert_eq!(h.step(false, false), None, "driving its base");
        assert_eq!(
            h.step(true, false),
            Some(true),
            "the end of its base: pause"
        );
        assert_eq!(h.step(true, false), None, "once");
        assert_eq!(h.step(false, false), Some(false), "released: resume");
        assert_eq!(h.step(false, false), None);
        // Held, then the manager's startPause: the link's own hold ends
        // (held_up is false while paused), but it does not resume.
        assert_eq!(h.step(true, false), Some(true));
        assert_eq!(h.step(false, true), None);
        assert!(!h.holding);
    }
}
