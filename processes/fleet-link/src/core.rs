//! The fleet link's decisions, pure: the bytes of the order and
//! instantActions keys and the mesh's samples in, what to publish and put
//! out as values ([`Out`]). No Zenoh, no iceoryx2, no clock: `now_ns` (the
//! monotonic clock) runs the timers and numbers the requests, `wall_ms`
//! stamps the VDA 5050 messages. [`crate::process`] moves the bytes.
//!
//! Per [`LinkCore::step`], in this order:
//! - the connection (Online) and the factsheet, at the first step and every
//!   5 s: Zenoh keeps no retained message, so a manager that starts later
//!   learns of the vehicle from the next;
//! - orders, then instantActions: one that does not decode is counted and
//!   dropped (decode, don't default); an accepted new pallet move is one
//!   task request; cancelOrder with work running cancels the task,
//!   startPause and stopPause are the operator's pause and resume;
//! - the mesh followed ([`Follower::follow`]) once per sequencer state, the
//!   traffic hold ([`TrafficHold`]), an unanswered request sent again every
//!   500 ms (iceoryx2 hands a late subscriber the latest sample only on the
//!   next send);
//! - on a change the checkpoint, then the state; the state also every
//!   state period.
//!
//! Every request and command takes a seq of its own, the time now but
//! always above the last: the deliberative layer and the sequencer drop a
//! seq they have seen, and two of one step are two.

use crate::follow::{Follower, Mesh, TrafficHold};
use fleet::graph::Graph;
use fleet::link::{Link, Verdict};
use fleet::vda5050 as v;
use shared::msg::{self, OperatorCommand, Plan, Pose, SequencerState, TaskRequest, VehicleState};
use std::sync::Arc;

/// The connection and the factsheet again this often.
pub const ANNOUNCE_NS: u64 = 5_000_000_000;
/// An unanswered task request is sent again this often.
pub const REQUEST_AGAIN_NS: u64 = 500_000_000;

/// The link's checkpoint: the follower as JSON (the VDA types leave absent
/// fields out, which postcard cannot read back), in the postcard file.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Resume {
    pub json: String,
}

impl shared::checkpoint::Consistent for Resume {
    fn check(&self) -> Result<(), String> {
        serde_json::from_str::<Follower>(&self.json)
            .map(|_| ())
            .map_err(|e| format!("not a fleet link ({e})"))
    }
}

impl Resume {
    /// The follower it holds, on `graph` again, if it is vehicle `serial`'s.
    pub fn follower(&self, graph: &Arc<Graph>, serial: &str) -> Option<Follower> {
        let mut f = serde_json::from_str::<Follower>(&self.json).ok()?;
        f.link = f.link.with_graph(Arc::clone(graph))?;
        (f.link.serial == serial).then_some(f)
    }
}

/// A vehicle with no checkpoint: at the roadmap's node nearest its pose.
pub fn fresh(
    serial: &str,
    graph: &Arc<Graph>,
    x_m: f64,
    y_m: f64,
    reach_m: f64,
) -> Option<Follower> {
    let d = |n: usize| (graph.nodes[n].x_m - x_m).hypot(graph.nodes[n].y_m - y_m);
    let node = (0..graph.nodes.len()).min_by(|&a, &b| d(a).total_cmp(&d(b)))?;
    Some(Follower::new(
        Link::new(serial, Arc::clone(graph), node),
        reach_m,
    ))
}

/// What came in since the last step.
#[derive(Debug, Clone, Default)]
pub struct Inputs {
    /// The payloads on the order key, oldest first.
    pub orders: Vec<Vec<u8>>,
    pub instant_actions: Vec<Vec<u8>>,
    /// The mesh's latest samples (None: none yet).
    pub pose: Option<Pose>,
    pub vehicle: Option<VehicleState>,
    pub plan: Option<Plan>,
    /// Every sequencer state since the last step, oldest first.
    pub sequencer: Vec<SequencerState>,
}

/// What to send, in the order to send it.
#[derive(Debug, Clone, PartialEq)]
pub enum Out {
    /// On deliberative/task (boxed: its route makes it the largest).
    Request(Box<TaskRequest>),
    /// On sequencer/operator.
    Operator(OperatorCommand),
    Connection(v::Connection),
    Factsheet(v::Factsheet),
    State(v::State),
    /// Save it now (before the state that reports the change).
    Checkpoint(Resume),
}

/// The follower, the traffic hold and the timers of one fleet link.
#[derive(Debug)]
pub struct LinkCore {
    follower: Follower,
    graph: Arc<Graph>,
    state_period_ns: u64,
    seen: Mesh,
    hold: TrafficHold,
    connection_header: u32,
    announced_ns: Option<u64>,
    last_state_ns: Option<u64>,
    last_request_ns: Option<u64>,
    last_seq: u64,
    corrupt: u64,
}

impl LinkCore {
    pub fn new(follower: Follower, graph: Arc<Graph>, state_period_ms: u64) -> Self {
        Self {
            follower,
            graph,
            state_period_ns: state_period_ms * 1_000_000,
            seen: Mesh::default(),
            hold: TrafficHold::default(),
            connection_header: 0,
            announced_ns: None,
            last_state_ns: None,
            last_request_ns: None,
            last_seq: 0,
            corrupt: 0,
        }
    }

    pub fn follower(&self) -> &Follower {
        &self.follower
    }

    /// Orders and instantActions that did not decode.
    pub fn corrupt(&self) -> u64 {
        self.corrupt
    }

    /// One pass: what came in, then what to send.
    pub fn step(
        &mut self,
        inp: Inputs,
        now_ns: u64,
        wall_ms: u64,
    ) -> Result<Vec<Out>, serde_json::Error> {
        let mut out = Vec::new();
        if self
            .announced_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= ANNOUNCE_NS)
        {
            self.connection_header += 1;
            let link = &self.follower.link;
            let c = link.connection(self.connection_header, wall_ms, v::ConnectionState::Online);
            out.push(Out::Connection(c));
            out.push(Out::Factsheet(link.factsheet(wall_ms)));
            self.announced_ns = Some(now_ns);
        }
        let mut changed = false;
        for bytes in &inp.orders {
            changed |= self.on_order(bytes, now_ns, &mut out);
        }
        for bytes in &inp.instant_actions {
            changed |= self.on_instant_actions(bytes, now_ns, &mut out);
        }
        self.seen.pose = inp
            .pose
            .filter(|p| p.valid)
            .map(|p| (p.x_m, p.y_m, p.theta_rad));
        if let Some(s) = inp.vehicle {
            self.seen.speed_mps = s.speed_mps;
        }
        if let Some(p) = inp.plan {
            self.seen.plan = Some(p);
        }
        if inp.sequencer.is_empty() {
            changed |= self.follower.follow(&self.seen);
        }
        for s in inp.sequencer {
            self.seen.sequencer = Some(s);
            changed |= self.follower.follow(&self.seen);
        }
        let link = &self.follower.link;
        if let Some(pause) = self.hold.step(link.held_up(), link.paused()) {
            tracing::info!(
                "{} at `{}`: {}",
                if pause { "held" } else { "let go" },
                self.graph.nodes[link.node()].name,
                if pause {
                    "the end of the base, the rest not released"
                } else {
                    "the base grew"
                }
            );
            out.push(Out::Operator(self.command(now_ns, pause, !pause)));
        }
        if let Some(r) = self.follower.pending_request(now_ns)
            && self
                .last_request_ns
                .is_none_or(|t| now_ns.saturating_sub(t) >= REQUEST_AGAIN_NS)
        {
            out.push(Out::Request(Box::new(r)));
            self.last_request_ns = Some(now_ns);
        }
        if changed {
            let json = serde_json::to_string(&self.follower)?;
            out.push(Out::Checkpoint(Resume { json }));
        }
        if changed
            || self
                .last_state_ns
                .is_none_or(|t| now_ns.saturating_sub(t) >= self.state_period_ns)
        {
            out.push(Out::State(self.follower.link.state(wall_ms)));
            self.last_state_ns = Some(now_ns);
        }
        Ok(out)
    }

    /// The last word at a stop: the connection Offline.
    pub fn stop(&mut self, wall_ms: u64) -> Out {
        self.connection_header += 1;
        let link = &self.follower.link;
        Out::Connection(link.connection(
            self.connection_header,
            wall_ms,
            v::ConnectionState::Offline,
        ))
    }

    /// An order's bytes; true when the state it reports changed.
    fn on_order(&mut self, bytes: &[u8], now_ns: u64, out: &mut Vec<Out>) -> bool {
        let order: v::Order = match serde_json::from_slice(bytes) {
            Ok(o) => o,
            Err(e) => {
                self.corrupt += 1;
                tracing::warn!("order {} not read, dropped: {e}", self.corrupt);
                return false;
            }
        };
        let seq = self.seq(now_ns);
        let (verdict, request) = self.follower.on_order(&order, seq);
        match &verdict {
            Verdict::Accepted => tracing::info!(
                "order `{}` update {} accepted ({} nodes)",
                order.order_id,
                order.order_update_id,
                order.nodes.len()
            ),
            Verdict::Duplicate => {}
            Verdict::Rejected(r) => tracing::warn!(
                "order `{}` update {} rejected: {} ({})",
                order.order_id,
                order.order_update_id,
                r.description,
                r.error_type
            ),
        }
        if let Some(r) = request {
            tracing::info!(
                "task for the deliberative layer: {} from {} to {}",
                msg::text(&r.pallet),
                msg::text(&r.from),
                msg::text(&r.to)
            );
            out.push(Out::Request(Box::new(r)));
            self.last_request_ns = Some(now_ns);
        }
        verdict != Verdict::Duplicate
    }

    /// An instantActions' bytes; true when they were read (the state
    /// reports each action).
    fn on_instant_actions(&mut self, bytes: &[u8], now_ns: u64, out: &mut Vec<Out>) -> bool {
        let ia: v::InstantActions = match serde_json::from_slice(bytes) {
            Ok(ia) => ia,
            Err(e) => {
                self.corrupt += 1;
                tracing::warn!("instantActions {} not read, dropped: {e}", self.corrupt);
                return false;
            }
        };
        for a in &ia.actions {
            match a.action_type.as_str() {
                v::CANCEL_ORDER if self.follower.work.is_some() => {
                    out.push(Out::Request(Box::new(TaskRequest {
                        stamp_ns: now_ns,
                        seq: self.seq(now_ns),
                        cancel: true,
                        ..Default::default()
                    })))
                }
                v::START_PAUSE | v::STOP_PAUSE => {
                    let pause = a.action_type == v::START_PAUSE;
                    out.push(Out::Operator(self.command(now_ns, pause, !pause)));
                }
                _ => {}
            }
        }
        self.follower.link.on_instant_actions(&ia);
        true
    }

    fn command(&mut self, now_ns: u64, pause: bool, resume: bool) -> OperatorCommand {
        OperatorCommand {
            stamp_ns: now_ns,
            seq: self.seq(now_ns),
            pause,
            resume,
            ..Default::default()
        }
    }

    /// The time now as a seq, above every seq before.
    fn seq(&mut self, now_ns: u64) -> u64 {
        self.last_seq = now_ns.max(self.last_seq + 1);
        self.last_seq
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::follow::tests::{follower, graph, order, plan};
    use shared::msg::PlanStatus;

    const MS: u64 = 1_000_000;
    /// A step's time: `ms` after a start well away from zero.
    fn at(ms: u64) -> u64 {
        1_000_000 * MS + ms * MS
    }

    fn core() -> LinkCore {
        let g = graph();
        LinkCore::new(follower(&g), g, 1000)
    }

    fn pallet_order() -> Vec<u8> {
        let o = order(&["v1", "v6", "v5", "drop"], &[(0, v::PICK), (3, v::DROP)]);
        serde_json::to_vec(&o).unwrap()
    }

    fn instant(kinds: &[&str]) -> Vec<u8> {
        let actions = kinds
            .iter()
            .map(|k| v::Action {
                action_type: (*k).into(),
                action_id: format!("ia-{k}"),
                blocking_type: v::BlockingType::Hard,
                action_parameters: Vec::new(),
            })
            .collect();
        let ia = v::InstantActions {
            header: v::Header::new(1, 0, "t1"),
            actions,
        };
        serde_json::to_vec(&ia).unwrap()
    }

    fn orders(o: Vec<Vec<u8>>) -> Inputs {
        Inputs {
            orders: o,
            ..Default::default()
        }
    }

    fn instants(ia: Vec<u8>) -> Inputs {
        Inputs {
            instant_actions: vec![ia],
            ..Default::default()
        }
    }

    fn step(c: &mut LinkCore, inp: Inputs, ms: u64) -> Vec<Out> {
        c.step(inp, at(ms), 1_700_000_000_000 + ms).unwrap()
    }

    fn requests(out: &[Out]) -> Vec<TaskRequest> {
        out.iter()
            .filter_map(|o| match o {
                Out::Request(r) => Some(**r),
                _ => None,
            })
            .collect()
    }

    fn commands(out: &[Out]) -> Vec<OperatorCommand> {
        out.iter()
            .filter_map(|o| match o {
                Out::Operator(c) => Some(*c),
                _ => None,
            })
            .collect()
    }

    fn count(out: &[Out], kind: fn(&Out) -> bool) -> usize {
        out.iter().filter(|o| kind(o)).count()
    }

    fn connections(out: &[Out]) -> Vec<(u32, v::ConnectionState)> {
        out.iter()
            .filter_map(|o| match o {
                Out::Connection(c) => Some((c.header.header_id, c.connection_state)),
                _ => None,
            })
            .collect()
    }

    fn is_state(o: &Out) -> bool {
        matches!(o, Out::State(_))
    }

    fn is_checkpoint(o: &Out) -> bool {
        matches!(o, Out::Checkpoint(_))
    }

    #[test]
    fn a_corrupt_order_is_counted_and_dropped_and_the_next_good_one_is_one_task() {
        let mut c = core();
        let out = step(&mut c, orders(vec![b"{\"orderId\": 7".to_vec()]), 0);
        assert_eq!(c.corrupt(), 1);
        assert!(requests(&out).is_empty(), "{out:?}");
        assert_eq!(count(&out, is_checkpoint), 0, "nothing changed");
        assert!(c.follower().link.order_id().is_empty());

        let out = step(&mut c, orders(vec![b"[]".to_vec(), pallet_order()]), 50);
        assert_eq!(c.corrupt(), 2, "the wrong shape counts too");
        assert_eq!(c.follower().link.order_id(), "o1");
        let r = requests(&out);
        assert_eq!(r.len(), 1, "{out:?}");
        assert_eq!(
            (
                r[0].seq,
                r[0].cancel,
                msg::text(&r[0].pallet),
                msg::text(&r[0].from),
                msg::text(&r[0].to)
            ),
            (at(50), false, "P1", "v1", "drop")
        );
        // A corrupt instantActions is counted the same way.
        step(&mut c, instants(b"{}".to_vec()), 100);
        assert_eq!(c.corrupt(), 3);
    }

    #[test]
    fn cancel_order_cancels_the_task_only_when_there_is_work() {
        let mut c = core();
        let out = step(&mut c, instants(instant(&[v::CANCEL_ORDER])), 0);
        assert!(requests(&out).is_empty(), "no work, no cancel: {out:?}");
        assert_eq!(count(&out, is_state), 1, "the action is reported");

        step(&mut c, orders(vec![pallet_order()]), 50);
        let out = step(&mut c, instants(instant(&[v::CANCEL_ORDER])), 100);
        let r = requests(&out);
        assert!(r[0].cancel && r[0].seq == at(100), "{r:?}");
        assert!(r[0].seq > at(50), "a seq of its own");
    }

    #[test]
    fn start_and_stop_pause_are_the_operators_pause_and_resume() {
        let mut c = core();
        let out = step(&mut c, instants(instant(&[v::START_PAUSE])), 0);
        let cmd = commands(&out);
        assert_eq!(cmd.len(), 1);
        assert!(cmd[0].pause && !cmd[0].resume);
        assert!(c.follower().link.paused());
        let out = step(&mut c, instants(instant(&[v::STOP_PAUSE])), 50);
        let cmd = commands(&out);
        assert!(!cmd[0].pause && cmd[0].resume);
        assert!(!c.follower().link.paused());
        // Both in one message: two commands, two seqs (the sequencer drops
        // a seq it has seen), in the message's order.
        let out = step(
            &mut c,
            instants(instant(&[v::START_PAUSE, v::STOP_PAUSE, "lights"])),
            100,
        );
        let cmd = commands(&out);
        assert_eq!(cmd.len(), 2, "{out:?}");
        assert!(cmd[0].pause && cmd[1].resume);
        assert!(cmd[0].seq < cmd[1].seq);
    }

    #[test]
    fn an_unanswered_request_is_sent_again_after_500_ms_and_not_before() {
        let mut c = core();
        let first = requests(&step(&mut c, orders(vec![pallet_order()]), 0))[0];
        assert!(requests(&step(&mut c, Inputs::default(), 499)).is_empty());
        let again = requests(&step(&mut c, Inputs::default(), 500));
        assert_eq!(again.len(), 1);
        assert_eq!((again[0].seq, again[0].stamp_ns), (first.seq, at(500)));
        assert!(requests(&step(&mut c, Inputs::default(), 999)).is_empty());
        assert_eq!(requests(&step(&mut c, Inputs::default(), 1000)).len(), 1);
        // Answered: no more.
        let answered = Inputs {
            plan: Some(plan(first.seq, PlanStatus::Active, 0)),
            ..Default::default()
        };
        step(&mut c, answered, 1100);
        assert!(requests(&step(&mut c, Inputs::default(), 2000)).is_empty());
    }

    #[test]
    fn connection_and_factsheet_are_announced_every_5_s() {
        let mut c = core();
        let out = step(&mut c, Inputs::default(), 0);
        assert_eq!(connections(&out), [(1, v::ConnectionState::Online)]);
        assert_eq!(count(&out, |o| matches!(o, Out::Factsheet(_))), 1);
        for ms in [50, 2500, 4999] {
            let out = step(&mut c, Inputs::default(), ms);
            assert!(connections(&out).is_empty(), "at {ms} ms");
            assert_eq!(count(&out, |o| matches!(o, Out::Factsheet(_))), 0);
        }
        let out = step(&mut c, Inputs::default(), 5000);
        assert_eq!(connections(&out), [(2, v::ConnectionState::Online)]);
        assert_eq!(count(&out, |o| matches!(o, Out::Factsheet(_))), 1);
        // At a stop, Offline, the header counting on.
        assert_eq!(
            connections(&[c.stop(1)]),
            [(3, v::ConnectionState::Offline)]
        );
    }

    #[test]
    fn the_state_goes_out_on_a_change_and_every_period() {
        let mut c = core();
        assert_eq!(count(&step(&mut c, Inputs::default(), 0), is_state), 1);
        assert_eq!(count(&step(&mut c, Inputs::default(), 100), is_state), 0);
        let out = step(&mut c, instants(instant(&[v::START_PAUSE])), 200);
        assert_eq!(count(&out, is_state), 1, "a change: at once");
        assert_eq!(count(&step(&mut c, Inputs::default(), 1199), is_state), 0);
        assert_eq!(count(&step(&mut c, Inputs::default(), 1200), is_state), 1);
        assert_eq!(count(&step(&mut c, Inputs::default(), 1250), is_state), 0);
    }

    #[test]
    fn the_checkpoint_is_saved_on_a_change_only_and_reads_back() {
        let mut c = core();
        assert_eq!(count(&step(&mut c, Inputs::default(), 0), is_checkpoint), 0);
        let out = step(&mut c, orders(vec![pallet_order()]), 50);
        let saved: Vec<&Resume> = out
            .iter()
            .filter_map(|o| match o {
                Out::Checkpoint(r) => Some(r),
                _ => None,
            })
            .collect();
        assert_eq!(saved.len(), 1);
        let at_state = out.iter().position(is_state).unwrap();
        assert!(out.iter().position(is_checkpoint).unwrap() < at_state);
        // The same order again is no change; nor is a quiet step.
        let out = step(&mut c, orders(vec![pallet_order()]), 100);
        assert_eq!(count(&out, is_checkpoint), 0, "{out:?}");
        assert_eq!(
            count(&step(&mut c, Inputs::default(), 1500), is_checkpoint),
            0
        );
        // It reads back for this vehicle only.
        let g = graph();
        let f = saved[0].follower(&g, "t1").expect("this vehicle's");
        assert_eq!(f.link.order_id(), "o1");
        assert!(f.work.is_some());
        assert!(saved[0].follower(&g, "t2").is_none());
    }

    #[test]
    fn the_truck_is_held_at_the_end_of_its_base_and_let_go_when_it_grows() {
        let g = graph();
        let mut c = core();
        // The pick at v5: nothing to do at v1 before driving on.
        let mut o = order(&["v1", "v6", "v5", "drop"], &[(2, v::PICK), (3, v::DROP)]);
        for n in &mut o.nodes {
            let at = &g.nodes[g.node(&n.node_id).unwrap()];
            n.node_position = Some(v::NodePosition {
                x: at.x_m,
                y: at.y_m,
                map_id: v::MAP_ID.into(),
            });
        }
        for n in &mut o.nodes[2..] {
            n.released = false;
        }
        for e in &mut o.edges[1..] {
            e.released = false;
        }
        step(&mut c, orders(vec![serde_json::to_vec(&o).unwrap()]), 0);
        let v6 = &g.nodes[g.node("v6").unwrap()];
        let at_v6 = || Inputs {
            pose: Some(Pose {
                x_m: v6.x_m,
                y_m: v6.y_m,
                valid: true,
                ..Default::default()
            }),
            ..Default::default()
        };
        let out = step(&mut c, at_v6(), 50);
        let cmd = commands(&out);
        assert_eq!(cmd.len(), 1, "{out:?}");
        assert!(cmd[0].pause && !cmd[0].resume);
        assert!(commands(&step(&mut c, at_v6(), 100)).is_empty(), "once");
        // The manager releases the rest: resume.
        o.order_update_id = 1;
        o.nodes.remove(0);
        o.edges.remove(0);
        for n in &mut o.nodes {
            n.released = true;
        }
        for e in &mut o.edges {
            e.released = true;
        }
        let mut grown = at_v6();
        grown.orders = vec![serde_json::to_vec(&o).unwrap()];
        let out = step(&mut c, grown, 150);
        let cmd = commands(&out);
        assert_eq!(cmd.len(), 1, "{out:?}");
        assert!(cmd[0].resume && !cmd[0].pause);
    }

    #[test]
    fn a_fresh_link_stands_at_the_node_nearest_its_pose() {
        let g = graph();
        let n = g.node("v6").unwrap();
        let f = fresh("t1", &g, g.nodes[n].x_m + 0.2, g.nodes[n].y_m - 0.1, 1.0).unwrap();
        assert_eq!(f.link.node(), n);
    }
}
