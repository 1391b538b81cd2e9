//! The fleet link's core, the vehicle side of VDA 5050: it accepts or
//! rejects an order, follows the released base node by node, runs the pick
//! and drop actions at their nodes and builds the state message. Pure: the
//! caller feeds it messages and elapsed time; motion here is the step
//! simulation's (a constant speed along the lanes), the mesh's fleet-link
//! process will feed it the vehicle's own progress instead.
//!
//! An order is checked whole before anything of it is applied: an order the
//! vehicle cannot follow is rejected with the reason in `state.errors` and the
//! vehicle goes on with what it had, never half-running the new one.

use crate::graph::Graph;
use crate::vda5050::{self as v, ActionState, ActionStatus, Header};
use std::sync::Arc;

/// Error types in `state.errors` (VDA 5050 2.1, section 6.11 names these).
pub const VALIDATION_ERROR: &str = "validationError";
pub const NO_ROUTE_ERROR: &str = "noRouteError";
pub const ORDER_UPDATE_ERROR: &str = "orderUpdateError";
pub const ORDER_ERROR: &str = "orderError";

/// Why an order was rejected: the state's error entry.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejection {
    pub error_type: &'static str,
    pub description: String,
    /// (referenceKey, referenceValue): orderId, orderUpdateId, nodeId, ...
    pub references: Vec<(String, String)>,
}

impl Rejection {
    pub fn new(error_type: &'static str, order: &v::Order, description: String) -> Self {
        Self {
            error_type,
            description,
            references: vec![
                ("orderId".into(), order.order_id.clone()),
                ("orderUpdateId".into(), order.order_update_id.to_string()),
            ],
        }
    }

    pub fn with(mut self, key: &str, value: &str) -> Self {
        self.references.push((key.into(), value.into()));
        self
    }
}

/// What the link did with an order.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    Accepted,
    /// The same orderId and orderUpdateId again (a resend): nothing changes.
    Duplicate,
    Rejected(Rejection),
}

/// The time a pick or a drop takes in the step simulation, s.
pub const HANDLING_S: f64 = 4.0;

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Running {
    action_id: String,
    left_s: f64,
}

/// Where the vehicle is and whether it drives, as its own localisation says
/// (the fleet-link process); without it the state shows the step motion.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Measured {
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    pub driving: bool,
}

/// Serialisable (JSON: the VDA types skip absent fields) without the graph,
/// for the fleet-link's checkpoint: [`Link::with_graph`] puts it back.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Link {
    pub serial: String,
    #[serde(skip)]
    graph: Arc<Graph>,
    /// The last node reached, and its sequence id in the current order.
    node: usize,
    node_seq: u32,
    order_id: String,
    order_update_id: u32,
    /// Nodes and edges still ahead (the last node reached is not in it).
    nodes: Vec<v::Node>,
    edges: Vec<v::Edge>,
    /// The actions at the last node reached still to run, in order.
    here: Vec<v::Action>,
    running: Option<Running>,
    /// Metres along the first edge ahead (when driving it).
    along_m: f64,
    action_states: Vec<ActionState>,
    errors: Vec<v::Error>,
    load: Option<String>,
    paused: bool,
    cancel: Option<String>,
    header_id: u32,
    #[serde(default)]
    measured: Option<Measured>,
}

impl Link {
    /// A vehicle standing at `node` with no order (and none before: `orderId` "").
    pub fn new(serial: &str, graph: Arc<Graph>, node: usize) -> Self {
        Self {
            serial: serial.into(),
            graph,
            node,
            node_seq: 0,
            order_id: String::new(),
            order_update_id: 0,
            nodes: Vec::new(),
            edges: Vec::new(),
            here: Vec::new(),
            running: None,
            along_m: 0.0,
            action_states: Vec::new(),
            errors: Vec::new(),
            load: None,
            paused: false,
            cancel: None,
            header_id: 0,
            measured: None,
        }
    }

    /// A link read back from a checkpoint, on its graph again. None when
    /// what it holds is not on this graph (a checkpoint of another map).
    pub fn with_graph(mut self, graph: Arc<Graph>) -> Option<Self> {
        let known = self.node < graph.nodes.len()
            && self.nodes.iter().all(|n| graph.node(&n.node_id).is_some())
            && self.edges.iter().all(|e| graph.edge(&e.edge_id).is_some());
        self.graph = graph;
        known.then_some(self)
    }

    pub fn order_id(&self) -> &str {
        &self.order_id
    }

    /// The nodes ahead (the last node reached is not in it).
    pub fn ahead(&self) -> &[v::Node] {
        &self.nodes
    }

    /// The action of the node reached that runs now, or runs next.
    pub fn due_action(&self) -> Option<&v::Action> {
        match &self.running {
            Some(r) => self.here.iter().find(|a| a.action_id == r.action_id),
            None => self.here.first(),
        }
    }

    /// Whether the due action has started.
    pub fn action_running(&self) -> bool {
        self.running.is_some()
    }

    /// The vehicle's own pose and motion, for the state.
    pub fn set_measured(&mut self, m: Measured) {
        self.measured = Some(m);
    }

    /// The next node was reached (when it and the edge to it are
    /// released): its actions are due. False when nothing released is ahead.
    pub fn arrive(&mut self) -> bool {
        let (Some(edge), Some(next)) = (self.edges.first(), self.nodes.first()) else {
            return false;
        };
        if !(edge.released && next.released) {
            return false;
        }
        self.along_m = 0.0;
        self.edges.remove(0);
        let reached = self.nodes.remove(0);
        self.node = self.graph.node(&reached.node_id).unwrap_or(self.node);
        self.node_seq = reached.sequence_id;
        self.here.extend(reached.actions);
        if self.cancel.is_some() {
            self.finish_cancel();
        }
        true
    }

    /// Every released node ahead up to the first `node_id` reached (a
    /// vehicle that passed some without being seen at them). False, and
    /// nothing changed, when `node_id` is not released ahead.
    pub fn arrive_through(&mut self, node_id: &str) -> bool {
        let Some(i) = self
            .nodes
            .iter()
            .position(|n| n.node_id == node_id)
            .filter(|&i| self.edges.get(i).is_some_and(|e| e.released) && self.nodes[i].released)
        else {
            return false;
        };
        for _ in 0..=i {
            self.arrive();
        }
        true
    }

    /// Start the due action (its status Running); its id.
    pub fn start_action(&mut self) -> Option<String> {
        if self.running.is_some() || self.paused {
            return None;
        }
        let id = self.here.first()?.action_id.clone();
        self.running = Some(Running {
            action_id: id.clone(),
            left_s: HANDLING_S,
        });
        self.set_status(&id, ActionStatus::Running);
        Some(id)
    }

    /// The running action finished: a pick puts its load on the fork, a
    /// drop takes it off. False when none runs.
    pub fn finish_action(&mut self) -> bool {
        let Some(id) = self.running.take().map(|r| r.action_id) else {
            return false;
        };
        if let Some(i) = self.here.iter().position(|a| a.action_id == id) {
            let a = self.here.remove(i);
            match a.action_type.as_str() {
                v::PICK => self.load = a.param(v::LOAD_ID).map(String::from),
                v::DROP => self.load = None,
                _ => {}
            }
        }
        self.set_status(&id, ActionStatus::Finished);
        true
    }

    pub fn node(&self) -> usize {
        self.node
    }

    /// On the lane `edge` (between the last node reached and the next one).
    pub fn on_edge(&self) -> Option<usize> {
        (self.along_m > 0.0)
            .then(|| self.edges.first())
            .flatten()
            .and_then(|e| self.graph.edge(&e.edge_id))
    }

    pub fn load(&self) -> Option<&str> {
        self.load.as_deref()
    }

    pub fn paused(&self) -> bool {
        self.paused
    }

    /// Nothing left to drive or do.
    pub fn idle(&self) -> bool {
        self.nodes.is_empty() && self.here.is_empty() && self.running.is_none()
    }

    /// Stopped at a node with more of the order ahead but not released:
    /// waiting for the manager (traffic control).
    pub fn held_up(&self) -> bool {
        self.running.is_none()
            && self.here.is_empty()
            && !self.paused
            && self.edges.first().is_some_and(|e| !e.released)
    }

    pub fn errors(&self) -> &[v::Error] {
        &self.errors
    }

    /// The actions this vehicle can do at a node.
    pub fn can_do(action_type: &str) -> bool {
        matches!(action_type, v::PICK | v::DROP)
    }

    /// Accept the order (new, or an update of the current one) or reject it
    /// whole, the reason then in `state.errors`.
    pub fn on_order(&mut self, order: &v::Order) -> Verdict {
        match self.check(order) {
            Ok(Verdict::Accepted) => {
                self.apply(order);
                Verdict::Accepted
            }
            Ok(other) => other,
            Err(r) => self.reject(r),
        }
    }

    /// Reject an order whole for a reason of the caller's (what the
    /// vehicle's own layers cannot do): the reason goes to `state.errors`.
    pub fn reject(&mut self, r: Rejection) -> Verdict {
        self.record(&r);
        Verdict::Rejected(r)
    }

    fn record(&mut self, r: &Rejection) {
        self.errors.push(v::Error {
            error_type: r.error_type.into(),
            error_references: r
                .references
                .iter()
                .map(|(k, val)| v::ErrorReference {
                    reference_key: k.clone(),
                    reference_value: val.clone(),
                })
                .collect(),
            error_description: Some(r.description.clone()),
            error_level: v::ErrorLevel::Warning,
        });
    }

    /// The vehicle's layers gave up on the running order (a task refused
    /// or failed): what is left of it is dropped, its actions not finished
    /// fail, and the reason goes to `state.errors`. The vehicle stays at
    /// its last node, ready for a new order.
    pub fn fail_order(&mut self, error_type: &'static str, description: String) {
        let r = Rejection {
            error_type,
            description: description.clone(),
            references: vec![
                ("orderId".into(), self.order_id.clone()),
                ("orderUpdateId".into(), self.order_update_id.to_string()),
            ],
        };
        self.record(&r);
        for s in &mut self.action_states {
            if matches!(
                s.action_status,
                ActionStatus::Waiting | ActionStatus::Running
            ) {
                s.action_status = ActionStatus::Failed;
                s.result_description = Some(description.clone());
            }
        }
        self.running = None;
        self.here.clear();
        self.nodes.clear();
        self.edges.clear();
        self.along_m = 0.0;
    }

    pub fn order_update_id(&self) -> u32 {
        self.order_update_id
    }

    pub fn action_states(&self) -> &[ActionState] {
        &self.action_states
    }

    fn check(&self, order: &v::Order) -> Result<Verdict, Rejection> {
        let reject = |t, why: String| Rejection::new(t, order, why);
        if order.header.serial_number != self.serial {
            return Err(reject(
                VALIDATION_ERROR,
                format!("order for `{}`", order.header.serial_number),
            ));
        }
        if order.header.version.split('.').next() != Some("2") {
            return Err(reject(
                VALIDATION_ERROR,
                format!(
                    "protocol version {} (this link speaks 2.x)",
                    order.header.version
                ),
            ));
        }
        let same = order.order_id == self.order_id && !self.order_id.is_empty();
        if same && order.order_update_id < self.order_update_id {
            return Err(reject(
                ORDER_UPDATE_ERROR,
                format!(
                    "orderUpdateId {} goes back (the vehicle has {})",
                    order.order_update_id, self.order_update_id
                ),
            ));
        }
        if same && order.order_update_id == self.order_update_id {
            return Ok(Verdict::Duplicate);
        }
        let (nodes, edges) = (&order.nodes, &order.edges);
        let Some(first) = nodes.first() else {
            return Err(reject(VALIDATION_ERROR, "an order without nodes".into()));
        };
        if edges.len() + 1 != nodes.len() {
            return Err(reject(
                VALIDATION_ERROR,
                format!(
                    "{} nodes need {} edges, not {}",
                    nodes.len(),
                    nodes.len() - 1,
                    edges.len()
                ),
            ));
        }
        for n in nodes {
            if self.graph.node(&n.node_id).is_none() {
                return Err(
                    reject(VALIDATION_ERROR, format!("unknown node `{}`", n.node_id))
                        .with("nodeId", &n.node_id),
                );
            }
        }
        for (i, e) in edges.iter().enumerate() {
            let (a, b) = (&nodes[i].node_id, &nodes[i + 1].node_id);
            let known = self.graph.edge(&e.edge_id).map(|k| &self.graph.edges[k]);
            let joins = known.is_some_and(|k| {
                let ends = [&self.graph.nodes[k.a].name, &self.graph.nodes[k.b].name];
                (ends == [a, b] || ends == [b, a]) && e.start_node_id == *a && e.end_node_id == *b
            });
            if !joins {
                return Err(reject(
                    VALIDATION_ERROR,
                    format!(
                        "edge `{}` does not join `{a}` to `{b}` on the map",
                        e.edge_id
                    ),
                )
                .with("edgeId", &e.edge_id));
            }
            if nodes[i].sequence_id + 1 != e.sequence_id
                || e.sequence_id + 1 != nodes[i + 1].sequence_id
            {
                return Err(reject(
                    VALIDATION_ERROR,
                    format!("sequence ids do not alternate at edge `{}`", e.edge_id),
                )
                .with("edgeId", &e.edge_id));
            }
            if !e.actions.is_empty() {
                return Err(reject(
                    ORDER_ERROR,
                    format!("edge actions on `{}`: this vehicle has none", e.edge_id),
                )
                .with("edgeId", &e.edge_id));
            }
        }
        // The base is a prefix: released nodes and edges, then the horizon.
        let released: Vec<bool> = nodes
            .iter()
            .zip(edges.iter().map(Some).chain([None]))
            .flat_map(|(n, e)| [Some(n.released), e.map(|e| e.released)])
            .flatten()
            .collect();
        if !first.released || released.windows(2).any(|w| !w[0] && w[1]) {
            return Err(reject(
                VALIDATION_ERROR,
                "released nodes and edges must come first (the base), then the horizon".into(),
            ));
        }
        for n in nodes {
            for a in &n.actions {
                if !Self::can_do(&a.action_type) {
                    return Err(reject(
                        ORDER_ERROR,
                        format!(
                            "action `{}` at `{}`: this vehicle cannot do it",
                            a.action_type, n.node_id
                        ),
                    )
                    .with("nodeId", &n.node_id)
                    .with("actionId", &a.action_id));
                }
                if a.param(v::LOAD_ID).is_none() {
                    return Err(reject(
                        ORDER_ERROR,
                        format!("{} `{}` names no loadId", a.action_type, a.action_id),
                    )
                    .with("actionId", &a.action_id));
                }
            }
        }
        let here = &self.graph.nodes[self.node].name;
        if same {
            // An update goes on from the last node of the current base.
            let base_end = self
                .nodes
                .iter()
                .rev()
                .find(|n| n.released)
                .map_or((here, self.node_seq), |n| (&n.node_id, n.sequence_id));
            if (&first.node_id, first.sequence_id) != base_end {
                return Err(reject(
                    ORDER_UPDATE_ERROR,
                    format!(
                        "the update starts at `{}` #{}, not at the end of the base `{}` #{}",
                        first.node_id, first.sequence_id, base_end.0, base_end.1
                    ),
                )
                .with("nodeId", &first.node_id));
            }
        } else {
            if !self.idle() {
                return Err(reject(
                    ORDER_ERROR,
                    format!("a new order while order `{}` runs", self.order_id),
                ));
            }
            if first.node_id != *here {
                return Err(reject(
                    NO_ROUTE_ERROR,
                    format!(
                        "the order starts at `{}`, the vehicle stands at `{here}`",
                        first.node_id
                    ),
                )
                .with("nodeId", &first.node_id));
            }
        }
        Ok(Verdict::Accepted)
    }

    fn apply(&mut self, order: &v::Order) {
        let mut nodes = order.nodes.clone();
        let mut edges = order.edges.clone();
        if order.order_id == self.order_id {
            // Keep the base driven so far, replace the rest from the stitching node.
            let keep = self
                .nodes
                .iter()
                .position(|n| !n.released)
                .unwrap_or(self.nodes.len());
            self.nodes.truncate(keep);
            self.edges.truncate(keep);
            // The stitching node's actions were sent with the base: only new ones join.
            let stitch = nodes.remove(0);
            let fresh: Vec<v::Action> = stitch
                .actions
                .into_iter()
                .filter(|a| {
                    !self
                        .action_states
                        .iter()
                        .any(|s| s.action_id == a.action_id)
                })
                .collect();
            if let Some(last) = self.nodes.last_mut() {
                last.actions.extend(fresh);
            } else {
                self.push_actions(&fresh, true);
            }
            self.nodes.extend(nodes);
            self.edges.append(&mut edges);
        } else {
            self.order_id = order.order_id.clone();
            self.action_states.clear();
            let first = nodes.remove(0);
            self.node_seq = first.sequence_id;
            self.nodes = nodes;
            self.edges = edges;
            self.push_actions(&first.actions, true);
        }
        self.order_update_id = order.order_update_id;
        for n in &self.nodes {
            for a in &n.actions {
                if !self
                    .action_states
                    .iter()
                    .any(|s| s.action_id == a.action_id)
                {
                    self.action_states.push(waiting(a));
                }
            }
        }
        // The rejections of earlier orders no longer stand.
        self.errors.clear();
    }

    fn push_actions(&mut self, actions: &[v::Action], now: bool) {
        for a in actions {
            if !self
                .action_states
                .iter()
                .any(|s| s.action_id == a.action_id)
            {
                self.action_states.push(waiting(a));
            }
            if now {
                self.here.push(a.clone());
            }
        }
    }

    /// cancelOrder (stop at the next node, drop the rest; actions not
    /// started fail), startPause, stopPause. Other actions fail.
    pub fn on_instant_actions(&mut self, ia: &v::InstantActions) {
        for a in &ia.actions {
            let status = match a.action_type.as_str() {
                v::START_PAUSE => {
                    self.paused = true;
                    ActionStatus::Finished
                }
                v::STOP_PAUSE => {
                    self.paused = false;
                    ActionStatus::Finished
                }
                v::CANCEL_ORDER => {
                    self.cancel = Some(a.action_id.clone());
                    ActionStatus::Running
                }
                _ => ActionStatus::Failed,
            };
            self.action_states.push(ActionState {
                action_id: a.action_id.clone(),
                action_type: Some(a.action_type.clone()),
                action_status: status,
                result_description: (status == ActionStatus::Failed).then(|| {
                    format!(
                        "`{}` is not an instant action of this vehicle",
                        a.action_type
                    )
                }),
            });
        }
        if self.cancel.is_some() && self.along_m == 0.0 {
            self.finish_cancel();
        }
    }

    fn finish_cancel(&mut self) {
        let Some(id) = self.cancel.take() else { return };
        let left: Vec<String> = self
            .here
            .iter()
            .chain(self.nodes.iter().flat_map(|n| &n.actions))
            .map(|a| a.action_id.clone())
            .collect();
        for s in &mut self.action_states {
            if left.contains(&s.action_id) && s.action_status == ActionStatus::Waiting {
                s.action_status = ActionStatus::Failed;
                s.result_description = Some("order cancelled".into());
            }
            if s.action_id == id {
                s.action_status = ActionStatus::Finished;
            }
        }
        self.here.retain(|a| {
            self.running
                .as_ref()
                .is_some_and(|r| r.action_id == a.action_id)
        });
        self.nodes.clear();
        self.edges.clear();
    }

    /// Advance by `dt_s` at `v_mps`: run the actions at the node, else drive
    /// the next released edge; a node reached ends the step. True when
    /// something a state reports changed (a node reached, an action's status).
    pub fn step(&mut self, dt_s: f64, v_mps: f64) -> bool {
        if self.paused {
            return false;
        }
        if let Some(r) = &mut self.running {
            r.left_s -= dt_s;
            if r.left_s > 0.0 {
                return false;
            }
            return self.finish_action();
        }
        if self.start_action().is_some() {
            return true;
        }
        if self.cancel.is_some() && self.along_m == 0.0 {
            self.finish_cancel();
            return true;
        }
        let (Some(edge), Some(next)) = (self.edges.first(), self.nodes.first()) else {
            return false;
        };
        if !(edge.released && next.released) {
            return false;
        }
        let Some(e) = self.graph.edge(&edge.edge_id) else {
            return false;
        };
        self.along_m += v_mps * dt_s;
        if self.along_m < self.graph.edges[e].length_m {
            return false;
        }
        self.arrive()
    }

    fn set_status(&mut self, id: &str, status: ActionStatus) {
        if let Some(s) = self.action_states.iter_mut().find(|s| s.action_id == id) {
            s.action_status = status;
        }
    }

    /// Where the vehicle is: on its lane at `along_m`, or at its node.
    pub fn position(&self) -> (f64, f64, f64) {
        if let Some(m) = self.measured {
            return (m.x_m, m.y_m, m.theta_rad);
        }
        let g = &self.graph;
        let a = &g.nodes[self.node];
        let Some(e) = self.on_edge() else {
            return (a.x_m, a.y_m, 0.0);
        };
        let b = &g.nodes[if g.edges[e].a == self.node {
            g.edges[e].b
        } else {
            g.edges[e].a
        }];
        let f = (self.along_m / g.edges[e].length_m).min(1.0);
        let theta = (b.y_m - a.y_m).atan2(b.x_m - a.x_m);
        (
            a.x_m + f * (b.x_m - a.x_m),
            a.y_m + f * (b.y_m - a.y_m),
            theta,
        )
    }

    /// The state message (headerId counts up per state sent).
    pub fn state(&mut self, stamp_ms: u64) -> v::State {
        self.header_id += 1;
        let g = &self.graph;
        let (x, y, theta) = self.position();
        let position = |name: &str| {
            g.node(name).map(|n| v::NodePosition {
                x: g.nodes[n].x_m,
                y: g.nodes[n].y_m,
                map_id: v::MAP_ID.into(),
            })
        };
        v::State {
            header: Header::new(self.header_id, stamp_ms, &self.serial),
            order_id: self.order_id.clone(),
            order_update_id: self.order_update_id,
            last_node_id: g.nodes[self.node].name.clone(),
            last_node_sequence_id: self.node_seq,
            driving: self
                .measured
                .map_or(self.along_m > 0.0 && !self.paused, |m| m.driving),
            paused: Some(self.paused),
            distance_since_last_node: Some(self.along_m),
            operating_mode: v::OperatingMode::Automatic,
            node_states: self
                .nodes
                .iter()
                .map(|n| v::NodeState {
                    node_id: n.node_id.clone(),
                    sequence_id: n.sequence_id,
                    released: n.released,
                    node_position: position(&n.node_id),
                })
                .collect(),
            edge_states: self
                .edges
                .iter()
                .map(|e| v::EdgeState {
                    edge_id: e.edge_id.clone(),
                    sequence_id: e.sequence_id,
                    released: e.released,
                })
                .collect(),
            agv_position: Some(v::AgvPosition {
                x,
                y,
                theta,
                map_id: v::MAP_ID.into(),
                position_initialized: true,
            }),
            loads: self
                .load
                .iter()
                .map(|id| v::Load {
                    load_id: Some(id.clone()),
                    load_type: Some("EPAL".into()),
                    load_position: Some("fork".into()),
                })
                .collect(),
            action_states: self.action_states.clone(),
            battery_state: v::BatteryState {
                battery_charge: 80.0,
                charging: false,
            },
            errors: self.errors.clone(),
            safety_state: v::SafetyState {
                e_stop: v::EStop::None,
                field_violation: false,
            },
        }
    }

    /// The connection message (`ONLINE`, or the last will's `CONNECTIONBROKEN`).
    pub fn connection(
        &self,
        header_id: u32,
        stamp_ms: u64,
        state: v::ConnectionState,
    ) -> v::Connection {
        v::Connection {
            header: Header::new(header_id, stamp_ms, &self.serial),
            connection_state: state,
        }
    }

    /// What this vehicle is: a three-wheel forklift (two casters, one
    /// driven and steered rear wheel) that picks and drops pallets.
    pub fn factsheet(&self, stamp_ms: u64) -> v::Factsheet {
        let scopes = |s: &[&str]| s.iter().map(|s| s.to_string()).collect();
        let action = |t: &str, s: &[&str]| v::AgvAction {
            action_type: t.into(),
            action_scopes: scopes(s),
        };
        v::Factsheet {
            header: Header::new(1, stamp_ms, &self.serial),
            type_specification: v::TypeSpecification {
                series_name: "forkmesh".into(),
                agv_kinematic: "THREEWHEEL".into(),
                agv_class: "FORKLIFT".into(),
                max_load_mass: 1000.0,
                localization_types: scopes(&["REFLECTOR"]),
                navigation_types: scopes(&["AUTONOMOUS"]),
            },
            physical_parameters: v::PhysicalParameters {
                speed_min: 0.0,
                speed_max: 1.0,
                acceleration_max: 0.5,
                deceleration_max: 1.0,
                height_max: 2.0,
                width: 1.2,
                length: 2.6,
            },
            protocol_limits: v::ProtocolLimits {
                max_string_lens: Default::default(),
                max_array_lens: Default::default(),
                timing: v::Timing {
                    min_order_interval: 0.1,
                    min_state_interval: 0.1,
                },
            },
            protocol_features: v::ProtocolFeatures {
                optional_parameters: Vec::new(),
                agv_actions: vec![
                    action(v::PICK, &["NODE"]),
                    action(v::DROP, &["NODE"]),
                    action(v::CANCEL_ORDER, &["INSTANT"]),
                    action(v::START_PAUSE, &["INSTANT"]),
                    action(v::STOP_PAUSE, &["INSTANT"]),
                ],
            },
            agv_geometry: Default::default(),
            load_specification: Default::default(),
        }
    }
}

fn waiting(a: &v::Action) -> ActionState {
    ActionState {
        action_id: a.action_id.clone(),
        action_type: Some(a.action_type.clone()),
        action_status: ActionStatus::Waiting,
        result_description: None,
    }
}
