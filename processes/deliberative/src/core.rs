//! The deliberative layer's core: tasks in, plans out, no I/O. It takes
//! tasks (the mission file's, `forkmesh task`'s requests), plans each with
//! [`TaskPlanner`] from the vehicle's pose, follows the sequencer's reports
//! (a replan request after the collision-avoidance timeout, a completed
//! task, a failure) and says when the plan to publish changed. The process
//! ([`crate::process`]) opens the ports and feeds it; the tests and the
//! fuzzer drive the same core.
//!
//! What a restarted process needs to go on is the core's own [`State`]: the
//! checkpoint writes it as it is and a successor is built from it
//! ([`Deliberative::resume`]), so there is no copy of its fields to keep in
//! step.

use crate::tasks::{Inventory, Location, Step, TaskError, TaskPlanner};
use shared::config::{Mission, TaskSpec};
use shared::geometry::Pose2;
use shared::msg::{
    self, NOT_A_NODE, Plan, PlanStatus, PlanStep, SeqState, SequencerState, StepKind, TaskRequest,
};
use std::collections::VecDeque;

/// The running task.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Running {
    id: u32,
    spec: TaskSpec,
    steps: Vec<Step>,
    failed: Vec<(usize, usize)>,
    resume_step: usize,
}

/// What the layer has decided, and all a restarted process needs to go on:
/// the tasks (queued, running, done), where the pallets are and what it has
/// answered. The checkpoint holds it as it is.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct State {
    pub inventory: Inventory,
    queue: VecDeque<TaskSpec>,
    running: Option<Running>,
    status: PlanStatus,
    next_id: u32,
    pub tasks_total: u32,
    pub tasks_done: u32,
    replans: u32,
    /// Counts every change of the running plan (new task, replan, cancel):
    /// a new revision replaces the running action at once.
    pub revision: u32,
    seen_replans: u32,
    seen_completed: u32,
    seen_request: u64,
    request_accepted: bool,
    reason: String,
}

impl shared::checkpoint::Consistent for State {
    /// The counts agree (every accepted task is done, running, queued or
    /// failed: `cancel` subtracts the running and queued ones from the total
    /// and underflowed when it was below them), the running task's steps fit
    /// a plan message and are finite, and the counters have room to count on.
    fn check(&self) -> Result<(), String> {
        let running = u32::from(self.running.is_some());
        let owed = (self.queue.len() as u64) + u64::from(running) + u64::from(self.tasks_done);
        if u64::from(self.tasks_total) < owed {
            return Err(format!(
                "tasks_total {} is below the {} done, running and queued",
                self.tasks_total, owed
            ));
        }
        // Task ids start at 1: the sequencer's "no task" is 0, and a task 0
        // would be taken for a replan of no task (found by fuzzing: a
        // checkpoint with next_id 0 was taken and its next task got id 0).
        if self.next_id == 0 {
            return Err("next_id 0 (task ids start at 1)".into());
        }
        shared::checkpoint::room_to_count(
            &[
                ("next_id", self.next_id),
                ("tasks_total", self.tasks_total),
                ("replans", self.replans),
                ("revision", self.revision),
                ("seen_replans", self.seen_replans),
                ("seen_completed", self.seen_completed),
            ],
            u32::MAX / 2,
        )?;
        if let Some(r) = &self.running {
            if r.id == 0 || r.id >= self.next_id {
                return Err(format!(
                    "running task {} with next id {}",
                    r.id, self.next_id
                ));
            }
            if r.steps.is_empty()
                || r.steps.len() > msg::MAX_STEPS
                || r.resume_step >= r.steps.len()
            {
                return Err(format!(
                    "running task with {} steps, resuming at {}",
                    r.steps.len(),
                    r.resume_step
                ));
            }
            // Physical values, not only finite ones: a fork height of 1e307
            // made the plan's lower bound (fork travel / speed) infinite, a
            // plan the sequencer refuses (found by the property tests).
            use shared::map::MAX_COORD_M;
            let coord = |v: f64| v.is_finite() && v.abs() <= MAX_COORD_M;
            for (i, st) in r.steps.iter().enumerate() {
                if st.via.len() > msg::MAX_VIA_POINTS
                    || !st.via.iter().all(|v| coord(v.x) && coord(v.y))
                    || !(coord(st.goal.x) && coord(st.goal.y) && coord(st.goal.theta))
                    || !(st.fork_m.is_nan() || (0.0..=65.0).contains(&st.fork_m))
                    || !(st.length_m >= 0.0 && st.length_m <= 1e6)
                    || ![
                        msg::direction::AUTO,
                        msg::direction::FORWARD,
                        msg::direction::BACKWARD,
                    ]
                    .contains(&st.direction)
                {
                    return Err(format!("step {i} of the running task is not a plan step"));
                }
            }
        }
        Ok(())
    }
}

/// The layer: its [`State`] and what a start rebuilds (the planner, the plan
/// as last published, the newest pose and fork height).
pub struct Deliberative {
    pub planner: TaskPlanner,
    state: State,
    /// The plan as last published, with the answer to the last request.
    plan: Plan,
    /// Where the vehicle is (for planning).
    pose: Option<Pose2>,
    fork_m: f64,
    changed: bool,
}

impl Deliberative {
    pub fn new(planner: TaskPlanner) -> Self {
        let state = State {
            inventory: Inventory::from_map(&planner.map),
            queue: VecDeque::new(),
            running: None,
            status: PlanStatus::Idle,
            next_id: 1,
            tasks_total: 0,
            tasks_done: 0,
            replans: 0,
            revision: 0,
            seen_replans: 0,
            seen_completed: 0,
            seen_request: 0,
            request_accepted: false,
            reason: String::new(),
        };
        Self::resume(planner, state)
    }

    /// Go on from a predecessor's state: the same plan (same revision) is
    /// published again, so the sequencer sees no change.
    pub fn resume(planner: TaskPlanner, state: State) -> Self {
        let plan = Plan {
            request_seq: state.seen_request,
            request_accepted: state.request_accepted,
            ..Plan::default()
        };
        Self {
            planner,
            state,
            plan,
            pose: None,
            fork_m: 0.0,
            changed: true,
        }
    }

    /// What the checkpoint keeps.
    pub fn state(&self) -> &State {
        &self.state
    }

    pub fn inventory(&self) -> &Inventory {
        &self.state.inventory
    }

    /// The mission file's tasks, in order. A task it cannot do is refused
    /// and said so, not a crash (a restart would only refuse it again).
    pub fn take_mission(&mut self, m: &Mission) {
        tracing::info!("mission `{}`: {} task(s)", m.name, m.tasks.len());
        for (i, t) in m.tasks.iter().enumerate() {
            if let Err(e) = self.submit(t.clone()) {
                tracing::error!("mission `{}`: task {} refused: {e}", m.name, i + 1);
                self.state.reason = format!("mission task {} refused: {e}", i + 1);
            }
        }
    }

    /// Requests up to this one were answered by the process before.
    pub fn answered_up_to(&mut self, seq: u64) {
        self.state.seen_request = self.state.seen_request.max(seq);
    }

    /// The vehicle's pose; a fix not valid is left out.
    pub fn on_pose(&mut self, p: &msg::Pose) {
        if p.valid {
            self.pose = Some(Pose2::new(p.x_m, p.y_m, p.theta_rad));
        }
    }

    /// The fork's height, for the plan's lower bound.
    pub fn on_fork(&mut self, fork_m: f64) {
        self.fork_m = fork_m;
    }

    /// Queue a task after checking it against the map and the inventory
    /// (with what the queued tasks will have moved).
    pub fn submit(&mut self, task: TaskSpec) -> Result<(), TaskError> {
        let mut inv = self.state.inventory.clone();
        if let Some(r) = &self.state.running {
            inv.pallets
                .insert(r.spec.pallet.clone(), Location::Carried(r.id));
            if r.spec.pallet == task.pallet {
                return Err(TaskError::Carried(task.pallet.clone()));
            }
        }
        for q in &self.state.queue {
            inv.pallets
                .insert(q.pallet.clone(), Location::At(q.to.clone()));
        }
        self.planner.check(&task, &inv)?;
        if matches!(
            self.state.status,
            PlanStatus::Failed | PlanStatus::Cancelled
        ) {
            // A new task after a failure or a cancel: a fresh start.
            self.state.status = PlanStatus::Idle;
            self.state.revision += 1;
        }
        tracing::info!(
            "task accepted: {} from {} to {} ({} queued before it)",
            task.pallet,
            task.from,
            task.to,
            self.state.queue.len() + usize::from(self.state.running.is_some())
        );
        self.state.queue.push_back(task);
        self.state.tasks_total += 1;
        self.changed = true;
        Ok(())
    }

    /// Cancel the running task (and the queue).
    pub fn cancel(&mut self) {
        if let Some(r) = self.state.running.take() {
            tracing::warn!("task {} cancelled", r.id);
            self.state.tasks_total = self.state.tasks_total.saturating_sub(1);
            // Where the pallet ends up is not known: the operator will say.
            self.state.status = PlanStatus::Cancelled;
            self.state.revision += 1;
        }
        self.state.tasks_total = self
            .state
            .tasks_total
            .saturating_sub(self.state.queue.len() as u32);
        self.state.queue.clear();
        self.changed = true;
    }

    /// A request from `forkmesh task`.
    pub fn on_request(&mut self, r: &TaskRequest) {
        if r.seq == self.state.seen_request {
            return;
        }
        self.state.seen_request = r.seq;
        let (accepted, reason) = if r.cancel {
            let had = self.state.running.is_some();
            self.cancel();
            (
                had,
                if had {
                    "cancelled".to_string()
                } else {
                    "no task to cancel".into()
                },
            )
        } else {
            let task = TaskSpec {
                pallet: msg::text(&r.pallet).to_string(),
                from: msg::text(&r.from).to_string(),
                to: msg::text(&r.to).to_string(),
                route: r.route().map(String::from).collect(),
            };
            match self.submit(task) {
                Ok(()) => (true, "accepted".to_string()),
                Err(e) => {
                    tracing::warn!("task refused: {e}");
                    (false, e.to_string())
                }
            }
        };
        self.plan.request_seq = r.seq;
        self.plan.request_accepted = accepted;
        self.state.request_accepted = accepted;
        self.state.reason = reason;
        self.changed = true;
    }

    /// What the sequencer reports.
    pub fn on_sequencer(&mut self, s: &SequencerState) {
        // A sequencer that restarted without its checkpoint counts from 0.
        self.state.seen_replans = self.state.seen_replans.min(s.replan_requests);
        self.state.seen_completed = self.state.seen_completed.min(s.tasks_completed);
        if s.replan_requests > self.state.seen_replans {
            self.state.seen_replans = s.replan_requests;
            if self
                .state
                .running
                .as_ref()
                .is_some_and(|r| r.id == s.task_id)
            {
                self.replan(s);
            }
        }
        if s.tasks_completed > self.state.seen_completed {
            self.state.seen_completed = s.tasks_completed;
            if self
                .state
                .running
                .as_ref()
                .is_some_and(|r| r.id == s.task_id)
            {
                let r = self.state.running.take().expect("checked");
                tracing::info!("task {} done: {} at {}", r.id, r.spec.pallet, r.spec.to);
                self.state
                    .inventory
                    .pallets
                    .insert(r.spec.pallet.clone(), Location::At(r.spec.to.clone()));
                self.state.tasks_done += 1;
                self.changed = true;
            }
        }
        if SeqState::try_from(s.state) == Ok(SeqState::Failed)
            && self.state.status == PlanStatus::Active
            && self
                .state
                .running
                .as_ref()
                .is_some_and(|r| r.id == s.task_id)
        {
            self.state.status = PlanStatus::Failed;
            self.state.revision += 1;
            self.state.reason = format!("the sequencer failed: {}", msg::text(&s.reason));
            tracing::error!("task {}: {}", s.task_id, self.state.reason);
            self.state.running = None;
            self.changed = true;
        }
    }

    fn replan(&mut self, s: &SequencerState) {
        let Some(r) = self.state.running.as_mut() else {
            return;
        };
        let i = usize::from(s.step_index);
        let (a, b) = (s.failed_from, s.failed_to);
        let Some(step) = r.steps.get(i).filter(|st| st.kind == StepKind::Travel) else {
            return;
        };
        let from = self.pose.unwrap_or(step.goal);
        // The leg from a free point (where the vehicle stood) to the first
        // node failed: leave out the edge from the node nearest that point.
        let a = if a == NOT_A_NODE {
            self.planner
                .graph
                .nearest(from.x, from.y)
                .and_then(|n| self.planner.graph.node(n))
                .map_or(NOT_A_NODE, |n| n as u16)
        } else {
            a
        };
        let start = (a != NOT_A_NODE).then_some(usize::from(a));
        if a != NOT_A_NODE && b != NOT_A_NODE && a != b {
            r.failed.push((usize::from(a), usize::from(b)));
        }
        let to_site = if i == 0 { &r.spec.from } else { &r.spec.to };
        let leg = usize::from(i != 0);
        let result = self.planner.site(to_site).and_then(|site| {
            let route = self.planner.route_leg(&r.spec, leg)?;
            self.planner
                .travel(from, start, &site, &r.failed, step.fork_m, route.as_deref())
        });
        match result {
            Ok(mut travel) => {
                travel.loaded_after = step.loaded_after;
                r.steps[i] = travel;
                r.resume_step = i;
                self.state.replans += 1;
                self.state.revision += 1;
                if r.spec.route.is_empty() {
                    tracing::info!(
                        "task {} replanned (revision {}) without {} failed edge(s)",
                        r.id,
                        self.state.revision,
                        r.failed.len()
                    );
                } else {
                    tracing::info!(
                        "task {} replanned (revision {}) on its route again (the manager's)",
                        r.id,
                        self.state.revision
                    );
                }
            }
            Err(e) => {
                tracing::error!("task {}: no route left: {e}", r.id);
                self.state.status = PlanStatus::Failed;
                self.state.revision += 1;
                self.state.reason = format!("replan failed: {e}");
                self.state.running = None;
            }
        }
        self.changed = true;
    }

    /// Start the next task when none runs.
    fn advance(&mut self) {
        if self.state.running.is_some() || self.state.status == PlanStatus::Failed {
            return;
        }
        let Some(pose) = self.pose else {
            return; // no pose yet: cannot plan the first travel
        };
        while let Some(spec) = self.state.queue.pop_front() {
            match self.planner.plan(&spec, pose, &self.state.inventory) {
                Ok(steps) => {
                    let id = self.state.next_id;
                    self.state.next_id += 1;
                    tracing::info!(
                        "task {id}: {} from {} to {}: {} steps, {:.1} m",
                        spec.pallet,
                        spec.from,
                        spec.to,
                        steps.len(),
                        steps.iter().map(|s| s.length_m).sum::<f64>()
                    );
                    self.state.running = Some(Running {
                        id,
                        spec,
                        steps,
                        failed: Vec::new(),
                        resume_step: 0,
                    });
                    self.state.status = PlanStatus::Active;
                    self.state.revision += 1;
                    self.changed = true;
                    return;
                }
                Err(e) => {
                    tracing::error!("task {} dropped: {e}", spec.pallet);
                    self.state.reason = e.to_string();
                    self.state.tasks_total -= 1;
                    self.changed = true;
                }
            }
        }
        if self.state.tasks_total > 0 && self.state.tasks_done == self.state.tasks_total {
            if self.state.status != PlanStatus::Done {
                tracing::info!("all {} task(s) done", self.state.tasks_done);
                // A new revision: the sequencer takes Done as a change of plan.
                self.state.revision += 1;
                self.changed = true;
            }
            self.state.status = PlanStatus::Done;
        }
    }

    /// The plan to publish, if it changed since the last call.
    pub fn poll(&mut self, now_ns: u64) -> Option<Plan> {
        self.advance();
        if !std::mem::take(&mut self.changed) {
            return None;
        }
        let p = &mut self.plan;
        p.stamp_ns = now_ns;
        p.seq += 1;
        p.status = self.state.status as u8;
        p.tasks_total = self.state.tasks_total;
        p.tasks_done = self.state.tasks_done;
        p.replans = self.state.replans;
        p.queued = self.state.queue.len() as u32;
        p.revision = self.state.revision;
        msg::set_text(&mut p.reason, &self.state.reason);
        match &self.state.running {
            Some(r) => {
                p.task_id = r.id;
                p.pallet = msg::name(&r.spec.pallet);
                p.from = msg::name(&r.spec.from);
                p.to = msg::name(&r.spec.to);
                p.resume_step = r.resume_step as u8;
                p.step_count = r.steps.len().min(msg::MAX_STEPS) as u8;
                p.steps = [PlanStep::default(); msg::MAX_STEPS];
                for (slot, s) in p.steps.iter_mut().zip(&r.steps) {
                    *slot = to_msg(s);
                }
                p.path_length_m = r.steps.iter().map(|s| s.length_m).sum();
                p.lower_bound_s = self.planner.lower_bound_s(&r.steps, self.fork_m);
            }
            None => {
                p.step_count = 0;
            }
        }
        Some(*p)
    }
}

/// A plan step as it goes on shared memory.
pub fn to_msg(s: &Step) -> PlanStep {
    let mut m = PlanStep {
        kind: s.kind as u8,
        direction: s.direction,
        via_count: s.via.len().min(msg::MAX_VIA_POINTS) as u16,
        goal_x_m: s.goal.x,
        goal_y_m: s.goal.y,
        goal_theta_rad: s.goal.theta,
        fork_m: s.fork_m,
        tag_id: s.tag_id,
        loaded_after: s.loaded_after,
        length_m: s.length_m,
        ..Default::default()
    };
    for (i, v) in s.via.iter().take(msg::MAX_VIA_POINTS).enumerate() {
        m.via_node[i] = v.node.map_or(NOT_A_NODE, |n| n as u16);
        m.via_x_m[i] = v.x;
        m.via_y_m[i] = v.y;
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::checkpoint::Checkpoint;
    use shared::config::VehicleConfig;
    use shared::ipc::Domain;
    use shared::map::Map;
    use std::path::Path;

    fn core() -> Deliberative {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let map = Map::load(&root.join("config/maps/warehouse.toml")).unwrap();
        let cfg = VehicleConfig::load(&root.join("config/vehicle.toml")).unwrap();
        let mut d = Deliberative::new(TaskPlanner::new(map, &cfg).unwrap());
        d.on_pose(&pose(3.0, 3.0));
        d
    }

    fn pose(x_m: f64, y_m: f64) -> msg::Pose {
        msg::Pose {
            x_m,
            y_m,
            valid: true,
            ..Default::default()
        }
    }

    /// A successor built from `d`'s state as the checkpoint gives it back.
    fn restarted(d: &Deliberative) -> Deliberative {
        Deliberative::resume(core().planner, postcard_roundtrip(d.state()))
    }

    fn paper_task() -> TaskSpec {
        TaskSpec {
            pallet: "P1".into(),
            from: "pickup".into(),
            to: "drop".into(),
            ..Default::default()
        }
    }

    #[test]
    fn a_timeout_gives_a_new_revision_without_the_failed_edge_then_done() {
        let mut d = core();
        d.submit(paper_task()).unwrap();
        let p1 = d.poll(1).unwrap();
        assert_eq!(
            (p1.status, p1.revision, p1.task_id),
            (PlanStatus::Active as u8, 1, 1)
        );
        assert!(d.poll(2).is_none(), "unchanged");
        // The sequencer timed out on v2 -> v3 (nodes 1 -> 2) in step 0.
        d.on_pose(&pose(17.0, 3.0));
        d.on_sequencer(&SequencerState {
            task_id: 1,
            replan_requests: 1,
            failed_from: 1,
            failed_to: 2,
            ..Default::default()
        });
        let p2 = d.poll(3).unwrap();
        assert_eq!((p2.revision, p2.resume_step, p2.replans), (2, 0, 1));
        let s = p2.steps()[0];
        let nodes: Vec<u16> = s.via_node[..usize::from(s.via_count)].to_vec();
        // From v2 back by v1, v6, v5 to v4: never v2 -> v3.
        assert_eq!(&nodes[1..nodes.len() - 1], &[1, 0, 5, 4, 3]);
        // Done: the inventory follows, and the mission is complete.
        d.on_sequencer(&SequencerState {
            task_id: 1,
            replan_requests: 1,
            tasks_completed: 1,
            ..Default::default()
        });
        let p3 = d.poll(4).unwrap();
        assert_eq!((p3.status, p3.tasks_done), (PlanStatus::Done as u8, 1));
        assert_eq!(d.inventory().pallets["P1"], Location::At("drop".into()));
        // Moving it again from the pick-up is refused with the reason.
        let e = d.submit(paper_task()).unwrap_err();
        assert!(e.to_string().contains("is not at `pickup`"), "{e}");
    }

    #[test]
    fn after_a_cancel_the_next_task_runs_and_the_mission_can_end() {
        let mut d = core();
        d.submit(paper_task()).unwrap();
        let p1 = d.poll(1).unwrap();
        d.cancel();
        let p2 = d.poll(2).unwrap();
        assert_eq!(p2.status, PlanStatus::Cancelled as u8);
        assert!(p2.revision > p1.revision);
        assert_eq!(p2.tasks_total, 0, "the cancelled task is not owed");
        d.submit(paper_task()).unwrap();
        let p3 = d.poll(3).unwrap();
        assert_eq!((p3.status, p3.task_id), (PlanStatus::Active as u8, 2));
        assert!(p3.revision > p2.revision);
        d.on_sequencer(&SequencerState {
            task_id: 2,
            tasks_completed: 1,
            ..Default::default()
        });
        let p4 = d.poll(4).unwrap();
        assert_eq!(
            (p4.status, p4.tasks_done, p4.tasks_total),
            (PlanStatus::Done as u8, 1, 1)
        );
        assert!(p4.revision > p3.revision, "Done is a new revision");
    }

    #[test]
    fn a_restarted_deliberative_layer_publishes_the_same_plan() {
        let mut d = core();
        d.submit(paper_task()).unwrap();
        let p1 = d.poll(1).unwrap();
        let mut fresh = restarted(&d);
        fresh.on_pose(&pose(3.0, 3.0));
        let p = fresh.poll(2).unwrap();
        assert_eq!(
            (p.revision, p.task_id, p.status),
            (p1.revision, p1.task_id, p1.status)
        );
        assert_eq!(p.steps(), p1.steps());
        // A second copy of the mission's task is not queued again.
        assert_eq!(p.tasks_total, 1);
    }

    /// Hole 9 (issue 11), a checkpoint with `tasks_total` below the queue
    /// length. Before: it was taken as it was, and the next cancel's
    /// `tasks_total -= queue.len()` underflowed (a panic in debug builds, a
    /// total of ~4 billion tasks in release). After: `Checkpoint::load`
    /// refuses it (the process starts fresh, with a log line), and cancel
    /// cannot underflow.
    #[test]
    fn a_checkpoint_whose_counts_disagree_is_refused() {
        use shared::checkpoint::Consistent;
        let mut d = core();
        d.submit(paper_task()).unwrap();
        d.submit(TaskSpec {
            pallet: "P1".into(),
            from: "drop".into(),
            to: "pickup".into(),
            ..Default::default()
        })
        .unwrap();
        d.poll(1).unwrap();
        let mut r = d.state().clone();
        r.check().unwrap();
        r.tasks_total = 0;
        assert!(r.check().unwrap_err().contains("tasks_total 0 is below"));
        let dir = std::env::temp_dir().join(format!("fm_delib_bad_{}", std::process::id()));
        let domain = Domain {
            prefix: "fm_t_".into(),
        };
        Checkpoint::new(&dir, &domain, "deliberative")
            .save(&r)
            .unwrap();
        let loaded = Checkpoint::new(&dir, &domain, "deliberative").load::<State>();
        let _ = std::fs::remove_dir_all(&dir);
        assert!(loaded.is_none(), "an inconsistent checkpoint is not taken");
        // Even when resumed from without the check, a cancel does not underflow.
        let mut fresh = Deliberative::resume(core().planner, r);
        fresh.cancel();
        assert_eq!(fresh.poll(2).unwrap().tasks_total, 0);
    }

    fn postcard_roundtrip(r: &State) -> State {
        let dir = std::env::temp_dir().join(format!("fm_delib_{}", std::process::id()));
        let domain = Domain {
            prefix: "fm_t_".into(),
        };
        let mut c = Checkpoint::new(&dir, &domain, "deliberative");
        c.save(r).unwrap();
        let back = Checkpoint::new(&dir, &domain, "deliberative")
            .load()
            .unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        back
    }
}
