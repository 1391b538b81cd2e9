//! The sequencing layer's decisions, as a pure function of the samples it is
//! given and the time ([`Sequencer::tick`]); the process ([`crate::process`])
//! feeds it and publishes what it decides.
//!
//! A plan (deliberative/plan) is a series of steps. A travel step runs the FSM
//! of Figure 7 ([`crate::fsm`]) over the action modules: path tracking through
//! the via points, collision avoidance (with its timer) to the next via point
//! when an obstacle is on the way, planning (a replan request without the
//! failed edge) on a timeout, configuration control into the goal
//! configuration after the final via point. The pick-and-place steps around
//! it: measuring (the camera's estimate of the pallet, averaged, at the
//! approach pose), engaging (vision-guided configuration control), fork up /
//! down (with the load sensor's answer: a lift that carries nothing is a
//! missed engagement, retried after backing out), retreating, placing.
//!
//! Around all of it: Fault (e-stop, bumper: held until an operator's reset;
//! a PLC trip: held until the PLC is armed again) and Paused (the operator,
//! or the supervisor's safe stop). Leaving either restarts the interrupted
//! step from where the vehicle is. Any step that takes longer than
//! mission.step_timeout_s fails the task, with the reason.

use crate::fsm::{self, Events};
use shared::config::MissionParams;
use shared::geometry::{Pose2, wrap};
use shared::msg::{
    ActionCommand, ActionMode, ActionStatus, MAX_VIA_POINTS, NOT_A_NODE, OperatorCommand, Pallet,
    Plan, PlanStatus, PlanStep, SeqState, SequencerState, StepKind, VehicleState, action_flags,
    direction,
};
use std::collections::VecDeque;

/// Everything the sequencer looks at in one tick.
#[derive(Debug, Clone, Copy, Default)]
pub struct Inputs<'a> {
    pub now_ns: u64,
    pub plan: Option<&'a Plan>,
    pub action: Option<&'a ActionStatus>,
    pub vehicle: Option<&'a VehicleState>,
    pub pose: Option<Pose2>,
    pub pallet: Option<&'a Pallet>,
    pub operator: Option<&'a OperatorCommand>,
    /// The supervisor's safe stop, with its reason.
    pub safe_stop: Option<&'a str>,
    /// Inputs past their deadlines ([`shared::msg::stale_input`] bits): the
    /// process's own view of resource/pose, resource/vehicle and
    /// action/status, and what the action process reports stale.
    pub stale: u8,
}

/// Why the sequencer holds in Fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub(crate) enum FaultCause {
    /// E-stop or bumper: an operator's reset.
    Safety,
    /// The PLC's watchdog: the bridge re-arms it.
    Trip,
    /// An input past its deadline: held until every input is fresh again,
    /// no operator needed.
    Stale,
}

/// The vehicle's shape as the sequencer needs it.
#[derive(Debug, Clone, Copy)]
pub struct Geometry {
    pub front_m: f64,
}

pub struct Sequencer {
    p: MissionParams,
    geometry: Geometry,
    /// What a restart goes on from, written by the checkpoint as it is.
    progress: Progress,
    previous: SeqState,
    reason: String,
    events: Events,
    plan: Option<Plan>,
    current: Option<PlanStep>,
    path_base: usize,
    /// A command not yet published.
    pending: bool,
    step_started_ns: u64,
    avoid_started_ns: u64,
    measure_started_ns: u64,
    samples: Vec<Pallet>,
    /// Path tracking runs a reversed leg to `via_index`.
    reversing: bool,
    /// ... that ends short of it (REVERSE_MAX_M).
    reverse_short: bool,
    /// The running path command stops at this via point: the way on from
    /// it turns behind (see [`Sequencer::path_from_here`]).
    path_end: Option<usize>,
    /// Collision avoidance has reported blocked since this time.
    blocked_since: Option<u64>,
    /// Backing out after TO, since this time.
    backing_out: Option<u64>,
    /// The PLC has been ready (armed) at least once.
    seen_ready: bool,
    /// Plans refused because their status byte names no status (counted once
    /// per revision), and the revision refused last.
    refused_plans: u64,
    refused_revision: Option<u32>,
    /// Since when some input is stale.
    stale_since: Option<u64>,
    /// The operator pressed reset (seen, not yet acted on).
    reset_pressed: bool,
    distance_left_m: f64,
    last_pose: Option<Pose2>,
    /// Restored from a checkpoint: adopt the plan of the saved revision and
    /// go on with the saved step when it arrives.
    resuming: bool,
    /// sequencer/state of each transition since the last tick's output.
    emitted: Vec<SequencerState>,
    now_ns: u64,
}

/// The part of the sequencer's state a restarted sequencer goes on from
/// (the plan itself comes again from the deliberative layer): the core's
/// own fields, written by the checkpoint as they are on every change
/// ([`shared::checkpoint`]) and checked on load ([`crate::resume`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Progress {
    pub(crate) state: SeqState,
    pub(crate) transitions: u64,
    pub(crate) task_id: u32,
    pub(crate) revision: u32,
    pub(crate) step_index: usize,
    /// Recovery steps run before `step_index` (after a missed engagement).
    pub(crate) extra: VecDeque<PlanStep>,
    /// The next via point of a travel step, and the via point the running
    /// path command's second point is.
    pub(crate) via_index: usize,
    /// The last command (a restarted sequencer counts on from its seq, so
    /// that its first command is new to the action process).
    pub(crate) command: ActionCommand,
    pub(crate) engage_goal: Option<(Pose2, f64)>,
    pub(crate) waiting_replan: bool,
    pub(crate) replan_requests: u32,
    pub(crate) failed: (u16, u16),
    pub(crate) tasks_completed: u32,
    pub(crate) engage_attempts: u32,
    pub(crate) missed_engagements: u32,
    pub(crate) fault: Option<FaultCause>,
    pub(crate) operator_seq: u64,
    pub(crate) paused_by_operator: bool,
}

/// What a tick decided.
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    /// A new action command to publish.
    pub command: Option<ActionCommand>,
    /// sequencer/state of every transition of this tick, in order (each to be
    /// published: the `seq` is left to the publisher).
    pub transitions: Vec<SequencerState>,
}

/// A stale input holds the step only once it has lasted this long (brief
/// gaps under load are the action process's protective stop alone).
const STALE_HOLD_NS: u64 = 300_000_000;

/// A restarted sequencer's first command seq is this far past the saved one.
const RESUME_SEQ_GAP: u64 = 1000;

/// A via point more than this off the heading is behind: turn to it first.
const BEHIND_RAD: f64 = 1.75;

/// A via point closer than this to the vehicle is not turned to.
const NEAR_M: f64 = 0.5;

/// A reversed leg (blind: the laser looks ahead) is at most this long;
/// then the turn on the spot is tried again. The cross-dock mission once
/// reversed 18 m toward a replanned route's first via point, and stood
/// where its rear protection refused a way behind it had not seen.
const REVERSE_MAX_M: f64 = 3.0;

/// A back-out that has not ended by then is given up (the route goes on).
const BACKOUT_TIMEOUT_S: f64 = 15.0;

fn is_active(s: SeqState) -> bool {
    !matches!(
        s,
        SeqState::Idle | SeqState::Done | SeqState::Failed | SeqState::Fault | SeqState::Paused
    )
}

fn fig7(s: SeqState) -> Option<fsm::State> {
    Some(match s {
        SeqState::Planning => fsm::State::Planning,
        SeqState::PathTracking => fsm::State::PathTracking,
        SeqState::CollisionAvoidance => fsm::State::CollisionAvoidance,
        SeqState::ConfigurationControl => fsm::State::ConfigurationControl,
        _ => return None,
    })
}

fn from_fig7(s: fsm::State) -> SeqState {
    match s {
        fsm::State::Planning => SeqState::Planning,
        fsm::State::PathTracking => SeqState::PathTracking,
        fsm::State::CollisionAvoidance => SeqState::CollisionAvoidance,
        fsm::State::ConfigurationControl => SeqState::ConfigurationControl,
    }
}

impl Sequencer {
    pub fn new(p: MissionParams, geometry: Geometry) -> Self {
        Self {
            p,
            geometry,
            progress: Progress {
                state: SeqState::Idle,
                transitions: 0,
                task_id: 0,
                revision: 0,
                step_index: 0,
                extra: VecDeque::new(),
                via_index: 0,
                command: ActionCommand::default(),
                engage_goal: None,
                waiting_replan: false,
                replan_requests: 0,
                failed: (NOT_A_NODE, NOT_A_NODE),
                tasks_completed: 0,
                engage_attempts: 0,
                missed_engagements: 0,
                fault: None,
                operator_seq: 0,
                paused_by_operator: false,
            },
            previous: SeqState::Idle,
            reason: "no plan yet".into(),
            events: Events::default(),
            plan: None,
            current: None,
            path_base: 0,
            pending: false,
            step_started_ns: 0,
            avoid_started_ns: 0,
            measure_started_ns: 0,
            samples: Vec::new(),
            backing_out: None,
            blocked_since: None,
            reversing: false,
            reverse_short: false,
            path_end: None,
            seen_ready: false,
            refused_plans: 0,
            refused_revision: None,
            stale_since: None,
            reset_pressed: false,
            distance_left_m: 0.0,
            last_pose: None,
            emitted: Vec::new(),
            now_ns: 0,
            resuming: false,
        }
    }

    /// Plans refused so far: their status byte named no status.
    pub fn refused_plans(&self) -> u64 {
        self.refused_plans
    }

    pub fn state(&self) -> SeqState {
        self.progress.state
    }

    /// What a checkpoint keeps of now.
    pub fn progress(&self) -> &Progress {
        &self.progress
    }

    /// Go on from a predecessor's checkpoint: the running step starts again
    /// from where the vehicle is once the plan of that revision arrives.
    pub fn resume_from(&mut self, saved: &Progress) {
        let state = saved.state;
        self.progress = saved.clone();
        // Well past the last saved seq (the predecessor may have published
        // commands after its last checkpoint); the command itself is made
        // again by the step.
        self.progress.command = ActionCommand {
            seq: saved.command.seq.saturating_add(RESUME_SEQ_GAP),
            ..Default::default()
        };
        // A fault held before the restart is held still: only a reset clears
        // it. A trip or a stale input is seen again from the inputs.
        self.progress.fault = saved.fault.filter(|&f| f == FaultCause::Safety);
        self.progress.state = if self.progress.fault.is_some() {
            SeqState::Fault
        } else if matches!(state, SeqState::Done | SeqState::Failed | SeqState::Idle) {
            state
        } else {
            // Until the plan of the saved revision arrives.
            SeqState::Idle
        };
        self.resuming = is_active(state) || state == SeqState::Fault || state == SeqState::Paused;
        self.reason = format!("resumed from a checkpoint in {}", state.label());
    }

    /// Operator presses older than this process were handled by the one before.
    pub fn ignore_operator_before(&mut self, seq: u64) {
        self.progress.operator_seq = seq;
    }

    fn go(&mut self, next: SeqState, reason: impl Into<String>) {
        let reason = reason.into();
        if next != self.progress.state {
            tracing::info!(
                "{} -> {}: {reason}",
                self.progress.state.label(),
                next.label()
            );
            self.previous = self.progress.state;
            self.progress.state = next;
            self.progress.transitions += 1;
            self.reason = reason;
            let m = self.message(self.now_ns, 0);
            self.emitted.push(m);
        } else {
            self.reason = reason;
        }
    }

    fn issue(&mut self, now_ns: u64, mode: ActionMode, f: impl FnOnce(&mut ActionCommand)) {
        let mut c = ActionCommand {
            stamp_ns: now_ns,
            seq: self.progress.command.seq + 1,
            step_id: self.progress.task_id << 8 | self.progress.step_index as u32,
            mode: mode as u8,
            ..Default::default()
        };
        if let Some(s) = &self.current {
            c.fork_m = s.fork_m;
        }
        f(&mut c);
        self.progress.command = c;
        self.pending = true;
    }

    /// Stand still with the fork held at the step's set-point.
    fn stand(&mut self, now_ns: u64) {
        let fork = self
            .current
            .map(|s| s.fork_m)
            .filter(|f| f.is_finite())
            .or(self
                .progress
                .command
                .fork_m
                .is_finite()
                .then_some(self.progress.command.fork_m));
        match fork {
            Some(h) => self.issue(now_ns, ActionMode::Fork, |c| c.fork_m = h),
            None => self.issue(now_ns, ActionMode::Idle, |_| {}),
        }
    }

    /// The action status for the running command, if it has answered.
    fn status<'a>(&self, inp: &Inputs<'a>) -> Option<&'a ActionStatus> {
        inp.action
            .filter(|s| s.command_seq == self.progress.command.seq && !self.pending)
    }

    pub fn tick(&mut self, inp: &Inputs) -> Output {
        self.now_ns = inp.now_ns;
        if inp.pose.is_some() {
            self.last_pose = inp.pose;
        }
        self.on_operator(inp);
        if self.resuming
            && let Some(plan) = inp.plan.filter(|p| p.revision == self.progress.revision)
        {
            self.resuming = false;
            self.plan = Some(*plan);
            self.current = match self.progress.extra.front() {
                Some(s) => Some(*s),
                None => self.step_at(self.progress.step_index),
            };
            self.step_started_ns = inp.now_ns;
            if self.progress.state != SeqState::Fault && self.current.is_some() {
                self.start_step(inp.now_ns, false, "resumed after a restart".into());
            }
        }
        if let Some(plan) = inp.plan.filter(|p| p.revision != self.progress.revision) {
            self.resuming = false;
            self.on_plan(plan, inp.now_ns);
        }
        if self.hold(inp) {
            // Fault or Paused: nothing moves.
        } else if is_active(self.progress.state) {
            self.run(inp);
        }
        let command = std::mem::take(&mut self.pending).then_some(self.progress.command);
        Output {
            command,
            transitions: std::mem::take(&mut self.emitted),
        }
    }

    fn on_operator(&mut self, inp: &Inputs) {
        let Some(o) = inp.operator.filter(|o| o.seq != self.progress.operator_seq) else {
            return;
        };
        self.progress.operator_seq = o.seq;
        if o.reset {
            tracing::info!("operator: reset");
            self.reset_pressed = true;
        }
        if o.pause {
            tracing::info!("operator: pause");
            self.progress.paused_by_operator = true;
        }
        if o.resume {
            tracing::info!("operator: resume");
            self.progress.paused_by_operator = false;
        }
    }

    fn on_plan(&mut self, plan: &Plan, now_ns: u64) {
        // Decode, don't default: a plan whose status names nothing is not
        // acted on (not read as Idle); the running one goes on.
        let Ok(status) = PlanStatus::try_from(plan.status) else {
            if self.refused_revision != Some(plan.revision) {
                self.refused_revision = Some(plan.revision);
                self.refused_plans += 1;
                tracing::warn!(
                    "plan revision {} refused: status byte {} names no status ({} so far)",
                    plan.revision,
                    plan.status,
                    self.refused_plans
                );
            }
            return;
        };
        self.progress.revision = plan.revision;
        let held = matches!(self.progress.state, SeqState::Fault | SeqState::Paused);
        match status {
            PlanStatus::Active => {
                let same_task = plan.task_id == self.progress.task_id;
                self.plan = Some(*plan);
                self.progress.task_id = plan.task_id;
                self.progress.step_index = usize::from(plan.resume_step);
                self.progress.extra.clear();
                self.progress.waiting_replan = false;
                if !same_task {
                    self.progress.engage_attempts = 0;
                    self.progress.engage_goal = None;
                }
                let why = if same_task {
                    format!("plan revision {} (replanned)", plan.revision)
                } else {
                    format!(
                        "task {}: {} from {} to {}",
                        plan.task_id,
                        shared::msg::text(&plan.pallet),
                        shared::msg::text(&plan.from),
                        shared::msg::text(&plan.to)
                    )
                };
                if held {
                    self.current = self.step_at(self.progress.step_index);
                    self.progress.via_index = self.first_via();
                    self.reason = why;
                } else {
                    self.start_step(now_ns, true, why);
                }
            }
            status => {
                self.plan = None;
                self.current = None;
                self.progress.extra.clear();
                let (next, why) = match status {
                    PlanStatus::Cancelled => (SeqState::Idle, "the task was cancelled".to_string()),
                    PlanStatus::Done => (SeqState::Done, "every task is done".to_string()),
                    PlanStatus::Failed => (
                        SeqState::Failed,
                        format!("the plan failed: {}", shared::msg::text(&plan.reason)),
                    ),
                    _ => (SeqState::Idle, "no task".to_string()),
                };
                if !held {
                    self.stand(now_ns);
                    self.go(next, why);
                }
            }
        }
    }

    fn step_at(&self, i: usize) -> Option<PlanStep> {
        self.plan.as_ref().and_then(|p| p.steps().get(i).copied())
    }

    /// The first via point to aim at: the first is where the vehicle stood
    /// when the travel was planned.
    fn first_via(&self) -> usize {
        match &self.current {
            Some(s) if s.via_count > 1 && s.via_node[0] == NOT_A_NODE => 1,
            _ => 0,
        }
    }

    /// Start the next step: the recovery steps first, then the plan's.
    /// `fresh` starts it from its beginning; otherwise it resumes (after a
    /// fault or a pause) with what it had found out (via point, pallet pose).
    fn start_step(&mut self, now_ns: u64, fresh: bool, why: String) {
        if fresh {
            self.current = match self.progress.extra.front() {
                Some(s) => Some(*s),
                None => self.step_at(self.progress.step_index),
            };
            self.progress.via_index = self.first_via();
            self.reversing = false;
            self.path_end = None;
            self.step_started_ns = now_ns;
            if self
                .current
                .is_some_and(|s| StepKind::try_from(s.kind) == Ok(StepKind::Engage))
            {
                self.progress.engage_goal = None;
            }
        }
        let Some(step) = self.current else {
            self.progress.tasks_completed += 1;
            self.plan = None;
            self.stand(now_ns);
            self.go(
                SeqState::Idle,
                format!("task {} completed", self.progress.task_id),
            );
            return;
        };
        let Ok(kind) = StepKind::try_from(step.kind) else {
            // A step of no known kind cannot be run: the task fails (the
            // deliberative layer's plans never carry one).
            let why = format!(
                "step {}: kind byte {} names no kind",
                self.progress.step_index, step.kind
            );
            self.fail(now_ns, why);
            return;
        };
        let label = format!("{why}; step {} {}", self.progress.step_index, kind.label());
        match kind {
            StepKind::Travel => {
                if self.backing_out.is_none() || !fresh {
                    self.backing_out = None;
                    self.stand(now_ns);
                }
                self.go(SeqState::Planning, label);
            }
            StepKind::Engage => match self.progress.engage_goal {
                Some((goal, fork)) => self.engage(now_ns, goal, fork, label),
                None => {
                    self.samples.clear();
                    self.measure_started_ns = now_ns;
                    self.stand(now_ns);
                    self.go(SeqState::Measuring, label);
                }
            },
            StepKind::Lift | StepKind::Lower => {
                let h = step.fork_m;
                self.issue(now_ns, ActionMode::Fork, |c| c.fork_m = h);
                let next = if kind == StepKind::Lift {
                    SeqState::ForkUp
                } else {
                    SeqState::ForkDown
                };
                self.go(next, label);
            }
            StepKind::Retreat | StepKind::Place => {
                let v = self.p.v_dock_mps;
                self.issue(now_ns, ActionMode::Configuration, |c| {
                    (c.goal_x_m, c.goal_y_m, c.goal_theta_rad) =
                        (step.goal_x_m, step.goal_y_m, step.goal_theta_rad);
                    c.direction = step.direction;
                    c.v_max_mps = v;
                    if kind == StepKind::Place {
                        // The rack or floor station the load goes into.
                        c.flags |= action_flags::DOCK;
                    }
                });
                let next = if kind == StepKind::Retreat {
                    SeqState::Retreating
                } else {
                    SeqState::Placing
                };
                self.go(next, label);
            }
            StepKind::None => {
                self.next_step(now_ns, "an empty step".into());
            }
        }
    }

    fn next_step(&mut self, now_ns: u64, why: String) {
        if self.progress.extra.pop_front().is_none() {
            self.progress.step_index += 1;
        }
        self.start_step(now_ns, true, why);
    }

    fn engage(&mut self, now_ns: u64, goal: Pose2, fork: f64, why: String) {
        let v = self.p.v_dock_mps;
        self.issue(now_ns, ActionMode::Configuration, |c| {
            (c.goal_x_m, c.goal_y_m, c.goal_theta_rad) = (goal.x, goal.y, goal.theta);
            c.direction = direction::FORWARD;
            c.v_max_mps = v;
            c.fork_m = fork;
            // The pallet the camera measured is ahead: mute its bay.
            c.flags |= action_flags::DOCK;
        });
        self.go(SeqState::Engaging, why);
    }

    fn fail(&mut self, now_ns: u64, why: String) {
        tracing::error!("task {}: {why}", self.progress.task_id);
        self.stand(now_ns);
        // Nothing to resume: a reset or a pause must not restart the step.
        self.current = None;
        self.plan = None;
        self.progress.extra.clear();
        self.go(SeqState::Failed, why);
    }

    /// Fault and Paused. Returns whether the sequencer holds.
    fn hold(&mut self, inp: &Inputs) -> bool {
        let now = inp.now_ns;
        let v = inp.vehicle;
        let tripped = v.is_some_and(|v| v.watchdog_tripped);
        // The PLC latches a bumper or e-stop: once it has been ready, "not
        // ready and not tripped" is such a latch, even after the contact
        // itself (a few milliseconds) has passed between two reads.
        let latched = self.seen_ready && v.is_some_and(|v| !v.ready && !v.watchdog_tripped);
        let safety = v.is_some_and(|v| v.estop || v.bumpers != 0 || v.safety_latched) || latched;
        if v.is_some_and(|v| v.ready) {
            self.seen_ready = true;
        }
        let armed = v.is_some_and(|v| v.ready && !v.estop && v.bumpers == 0);
        // The action process stops the truck on a stale input at once; the
        // step is held (and later restarted) only for an outage that lasts.
        if inp.stale == 0 {
            self.stale_since = None;
        } else if self.stale_since.is_none() {
            self.stale_since = Some(now);
        }
        let stale_long = self
            .stale_since
            .is_some_and(|t| now.saturating_sub(t) >= STALE_HOLD_NS);
        let was_active = is_active(self.progress.state);
        // Enter.
        if safety && self.progress.fault != Some(FaultCause::Safety) {
            let what = match v {
                Some(v) if v.estop => "e-stop pressed".to_string(),
                Some(v) if v.bumpers != 0 => format!("bumper (status {:#04b})", v.bumpers),
                _ => "the PLC latched a bumper or the e-stop".to_string(),
            };
            self.reset_pressed = false;
            self.enter_hold(now, SeqState::Fault, format!("{what}: held until reset"));
            self.progress.fault = Some(FaultCause::Safety);
        } else if tripped
            && matches!(self.progress.fault, None | Some(FaultCause::Stale))
            && (was_active
                || self.progress.state == SeqState::Paused
                || self.progress.fault.is_some())
        {
            self.enter_hold(
                now,
                SeqState::Fault,
                "PLC tripped: held until it is armed".into(),
            );
            self.progress.fault = Some(FaultCause::Trip);
        } else if stale_long
            && self.progress.fault.is_none()
            && (was_active || self.progress.state == SeqState::Paused)
        {
            let what = shared::msg::stale_input::names(inp.stale);
            self.enter_hold(
                now,
                SeqState::Fault,
                format!("stale input ({what}): held until fresh"),
            );
            self.progress.fault = Some(FaultCause::Stale);
        }
        let pause = self.progress.paused_by_operator || inp.safe_stop.is_some();
        if self.progress.fault.is_none() && pause && self.progress.state != SeqState::Paused {
            let why = match inp.safe_stop {
                Some(r) => format!("safe stop: {r}"),
                None => "paused by the operator".into(),
            };
            if was_active || self.current.is_some() {
                self.enter_hold(now, SeqState::Paused, why);
            }
        }
        // Leave.
        match (self.progress.state, self.progress.fault) {
            (SeqState::Fault, Some(FaultCause::Safety)) if self.reset_pressed && armed => {
                self.reset_pressed = false;
                self.progress.fault = None;
                if pause {
                    self.enter_hold(now, SeqState::Paused, "reset, and still paused".into());
                } else {
                    self.release(now, "reset by the operator".into());
                }
            }
            (SeqState::Fault, Some(FaultCause::Trip)) if armed && !tripped => {
                self.progress.fault = None;
                if pause {
                    self.enter_hold(now, SeqState::Paused, "armed, and still paused".into());
                } else {
                    self.release(now, "the PLC is armed again".into());
                }
            }
            (SeqState::Fault, Some(FaultCause::Stale)) if inp.stale == 0 => {
                self.progress.fault = None;
                if pause {
                    self.enter_hold(now, SeqState::Paused, "fresh, and still paused".into());
                } else {
                    self.release(now, "inputs fresh again".into());
                }
            }
            (SeqState::Paused, _) if !pause => {
                self.release(now, "resumed".into());
            }
            _ => {}
        }
        matches!(self.progress.state, SeqState::Fault | SeqState::Paused)
    }

    fn enter_hold(&mut self, now_ns: u64, state: SeqState, why: String) {
        self.stand(now_ns);
        self.go(state, why);
    }

    fn release(&mut self, now_ns: u64, why: String) {
        // The step's time runs again from now: a long hold is not the step's.
        self.step_started_ns = now_ns;
        if self.current.is_some() {
            self.start_step(now_ns, false, why);
        } else {
            self.go(SeqState::Idle, why);
        }
    }

    fn run(&mut self, inp: &Inputs) {
        let now = inp.now_ns;
        let Some(step) = self.current else {
            return;
        };
        if now.saturating_sub(self.step_started_ns) as f64 * 1e-9 > self.p.step_timeout_s {
            let kind = StepKind::label_of(step.kind);
            self.fail(
                now,
                format!("step {} ({kind}) timed out", self.progress.step_index),
            );
            return;
        }
        let st = self.status(inp);
        if let Some(s) = st {
            self.distance_left_m = s.distance_m;
        }
        match self.progress.state {
            SeqState::Planning
            | SeqState::PathTracking
            | SeqState::CollisionAvoidance
            | SeqState::ConfigurationControl => self.travel(inp, &step, st),
            SeqState::Measuring => self.measure(inp, &step),
            SeqState::Turning if st.is_some_and(|s| s.reached) => {
                self.path_from_here(now, &step);
                self.go(SeqState::PathTracking, "facing the next via point");
            }
            SeqState::Turning if st.is_some_and(|s| s.blocked) => {
                self.reverse_leg(now, &step);
            }
            SeqState::Engaging | SeqState::Retreating | SeqState::Placing
                if st.is_some_and(|s| s.reached) =>
            {
                let what = self.progress.state.label();
                self.next_step(now, format!("{what}: goal reached"));
            }
            SeqState::ForkUp | SeqState::ForkDown if st.is_some_and(|s| s.reached) => {
                self.fork_done(inp, &step);
            }
            _ => {}
        }
    }

    fn fork_done(&mut self, inp: &Inputs, step: &PlanStep) {
        let now = inp.now_ns;
        let loaded = inp.vehicle.is_some_and(|v| v.loaded);
        match (step.loaded_after, loaded) {
            (true, false) => {
                // The tines missed the pockets: the load sensor sees nothing.
                self.progress.missed_engagements += 1;
                let engage_index = self.progress.step_index.saturating_sub(1);
                let is_engage = self
                    .step_at(engage_index)
                    .is_some_and(|s| StepKind::try_from(s.kind) == Ok(StepKind::Engage));
                let approach = self.step_at(engage_index.saturating_sub(1));
                if !is_engage || self.progress.engage_attempts > self.p.engage_retries {
                    self.fail(
                        now,
                        format!(
                            "the fork carries nothing after {} engagement(s)",
                            self.progress.engage_attempts
                        ),
                    );
                    return;
                }
                let engage = self.step_at(engage_index).unwrap_or_default();
                let back = PlanStep {
                    kind: StepKind::Retreat as u8,
                    direction: direction::BACKWARD,
                    fork_m: engage.fork_m,
                    ..approach.unwrap_or_default()
                };
                let lower = PlanStep {
                    kind: StepKind::Lower as u8,
                    fork_m: engage.fork_m,
                    loaded_after: false,
                    ..Default::default()
                };
                self.progress.extra = VecDeque::from([lower, back]);
                self.progress.step_index = engage_index;
                self.progress.engage_goal = None;
                tracing::warn!("missed engagement: backing out to measure again");
                self.start_step(now, true, "missed engagement: no load on the fork".into());
            }
            (false, true) if StepKind::try_from(step.kind) == Ok(StepKind::Lower) => {
                self.fail(now, "the load did not come off the fork".into());
            }
            _ => {
                let what = self.progress.state.label();
                self.next_step(now, format!("{what}: fork at {:.3} m", step.fork_m));
            }
        }
    }

    fn measure(&mut self, inp: &Inputs, step: &PlanStep) {
        let now = inp.now_ns;
        let fresh = inp.pallet.filter(|p| {
            p.valid
                && p.tag_id == step.tag_id
                && p.frame_stamp_ns > self.measure_started_ns
                && self
                    .samples
                    .last()
                    .is_none_or(|l| l.frame_stamp_ns != p.frame_stamp_ns)
        });
        if let Some(p) = fresh {
            // Where the plan expects the face: the engaged pose, forward.
            let expected = Pose2::new(step.goal_x_m, step.goal_y_m, step.goal_theta_rad).compose(
                self.geometry.front_m + self.p.engage_gap_m,
                0.0,
                0.0,
            );
            let off = (p.x_m - expected.x).hypot(p.y_m - expected.y);
            if off > 0.5 {
                tracing::warn!("pallet seen {off:.2} m from where the plan expects it: ignored");
            } else {
                self.samples.push(*p);
            }
        }
        if self.samples.len() >= self.p.camera_samples as usize {
            let n = self.samples.len() as f64;
            let (mut x, mut y, mut z, mut s, mut c) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for p in &self.samples {
                x += p.x_m / n;
                y += p.y_m / n;
                z += p.z_m / n;
                s += p.theta_rad.sin();
                c += p.theta_rad.cos();
            }
            let face = Pose2::new(x, y, wrap(s.atan2(c)));
            let goal = face.compose(-(self.geometry.front_m + self.p.engage_gap_m), 0.0, 0.0);
            let fork = z + self.p.engage_height_m;
            self.progress.engage_goal = Some((goal, fork));
            self.progress.engage_attempts += 1;
            let why = format!(
                "pallet at ({:.3}, {:.3}, {:.1} deg, z {:.3}) from {} frames",
                face.x,
                face.y,
                face.theta.to_degrees(),
                z,
                self.samples.len()
            );
            self.engage(now, goal, fork, why);
        } else if now.saturating_sub(self.measure_started_ns) as f64 * 1e-9
            > self.p.camera_timeout_s
        {
            self.fail(now, "the camera did not see the pallet".into());
        }
    }

    /// Via points of a step (the port refuses a count over capacity; this
    /// never indexes past the array whatever the count).
    fn via_count(step: &PlanStep) -> usize {
        usize::from(step.via_count).min(MAX_VIA_POINTS)
    }

    fn via(step: &PlanStep, i: usize) -> (f64, f64) {
        let i = i.min(Self::via_count(step).saturating_sub(1));
        (step.via_x_m[i], step.via_y_m[i])
    }

    fn last_via(step: &PlanStep) -> usize {
        Self::via_count(step).saturating_sub(1)
    }

    /// The heading to the next via point when it lies behind a vehicle that
    /// is to travel forward.
    fn behind(&self, step: &PlanStep) -> Option<f64> {
        let pose = self.last_pose?;
        let (x, y) = Self::via(step, self.progress.via_index);
        let heading = (y - pose.y).atan2(x - pose.x);
        let far = (x - pose.x).hypot(y - pose.y) > NEAR_M;
        (step.direction == direction::FORWARD
            && far
            && wrap(heading - pose.theta).abs() > BEHIND_RAD)
            .then_some(heading)
    }

    /// Into path tracking: turn first if the next via point is behind.
    fn follow(&mut self, now_ns: u64, step: &PlanStep, cause: String) {
        self.reversing = false;
        self.path_end = None;
        match self.behind(step) {
            Some(heading) => {
                // The forward laws cannot turn toward a point behind.
                self.issue(now_ns, ActionMode::Turn, |c| c.goal_theta_rad = heading);
                self.go(
                    SeqState::Turning,
                    format!("{cause}: the next via point is behind, turning"),
                );
            }
            None => {
                self.path_from_here(now_ns, step);
                self.go(SeqState::PathTracking, cause);
            }
        }
    }

    /// No room to turn: back to the next via point on a reversed leg (the
    /// way is usually the one just driven; the laser does not see behind),
    /// at most [`REVERSE_MAX_M`] of it: then the turn is tried again, from
    /// where what was in its sweep may no longer be.
    fn reverse_leg(&mut self, now_ns: u64, step: &PlanStep) {
        let Some(pose) = self.last_pose else {
            return;
        };
        let (x, y) = Self::via(step, self.progress.via_index);
        let d = (x - pose.x).hypot(y - pose.y);
        self.reverse_short = d > REVERSE_MAX_M;
        let (x, y) = if self.reverse_short {
            let k = REVERSE_MAX_M / d;
            (pose.x + k * (x - pose.x), pose.y + k * (y - pose.y))
        } else {
            (x, y)
        };
        self.path_base = self.progress.via_index;
        self.reversing = true;
        self.path_end = None;
        // No speed limit of its own: the action process drives a reversed
        // leg at the rear protection's cap.
        self.issue(now_ns, ActionMode::Path, |c| {
            c.direction = direction::BACKWARD;
            c.via_count = 2;
            (c.via_x_m[0], c.via_y_m[0]) = (pose.x, pose.y);
            (c.via_x_m[1], c.via_y_m[1]) = (x, y);
        });
        let how = if self.reverse_short {
            format!("{REVERSE_MAX_M} m toward")
        } else {
            "to".into()
        };
        self.go(
            SeqState::PathTracking,
            format!(
                "no room to turn: reversing {how} via point {}",
                self.progress.via_index
            ),
        );
    }

    /// Path tracking from the vehicle through the via points still ahead,
    /// up to the first corner that turns behind (more than [`BEHIND_RAD`]
    /// off the leg that leads to it). The forward laws cannot take such a
    /// corner where its legs are too short to round it: the goal stops at
    /// the corner while the truck circles it at full lock (the cross-dock
    /// mission orbited a via point 1.3 m ahead whose next leg turned
    /// 130 deg, until the step timed out). The path then ends at that via
    /// point, and its end is VP: the truck turns there to face the rest.
    fn path_from_here(&mut self, now_ns: u64, step: &PlanStep) {
        let Some(pose) = self.last_pose else {
            return;
        };
        let base = self.progress.via_index.min(Self::last_via(step));
        self.path_base = base;
        let mut n = (Self::via_count(step) - base).min(MAX_VIA_POINTS - 1);
        self.path_end = None;
        if step.direction == direction::FORWARD
            && let Some(k) = Self::corner_behind(step, pose, base, n)
        {
            n = k + 1;
            self.path_end = Some(base + k);
        }
        self.issue(now_ns, ActionMode::Path, |c| {
            c.direction = step.direction;
            c.via_count = (n + 1) as u16;
            c.via_x_m[0] = pose.x;
            c.via_y_m[0] = pose.y;
            for k in 0..n {
                c.via_x_m[k + 1] = step.via_x_m[base + k];
                c.via_y_m[k + 1] = step.via_y_m[base + k];
            }
        });
    }

    /// The first of the `n` via points from `base` at which the way turns
    /// behind (its offset from `base`), for a path that starts at `pose`.
    /// A first leg shorter than [`NEAR_M`] has the pose's heading and is
    /// not split: a path that short would end before it began.
    fn corner_behind(step: &PlanStep, pose: Pose2, base: usize, n: usize) -> Option<usize> {
        let mut from = (pose.x, pose.y);
        let mut first = true;
        for k in 0..n.saturating_sub(1) {
            let a = Self::via(step, base + k);
            let b = Self::via(step, base + k + 1);
            let short = (a.0 - from.0).hypot(a.1 - from.1) < NEAR_M;
            let h_in = if short && first {
                pose.theta
            } else {
                (a.1 - from.1).atan2(a.0 - from.0)
            };
            let h_out = (b.1 - a.1).atan2(b.0 - a.0);
            if !(short && first) && wrap(h_out - h_in).abs() > BEHIND_RAD {
                return Some(k);
            }
            if !short {
                from = a;
                first = false;
            }
        }
        None
    }

    fn avoid_to_next(&mut self, now_ns: u64, step: &PlanStep) {
        let (x, y) = Self::via(step, self.progress.via_index);
        let from = Self::via(step, self.progress.via_index.saturating_sub(1));
        let heading = (y - from.1).atan2(x - from.0);
        self.issue(now_ns, ActionMode::Avoid, |c| {
            (c.goal_x_m, c.goal_y_m, c.goal_theta_rad) = (x, y, heading);
        });
    }

    fn travel(&mut self, inp: &Inputs, step: &PlanStep, st: Option<&ActionStatus>) {
        let now = inp.now_ns;
        let last = Self::last_via(step);
        let ob = st.is_some_and(|s| s.ob);
        let mut e = Events {
            ob,
            ..Default::default()
        };
        match self.progress.state {
            SeqState::Planning => {
                if let Some(since) = self.backing_out {
                    let done = st.is_some_and(|s| s.reached)
                        || now.saturating_sub(since) as f64 * 1e-9 > BACKOUT_TIMEOUT_S;
                    if !done {
                        return;
                    }
                    self.backing_out = None;
                }
                if self.progress.waiting_replan || self.last_pose.is_none() {
                    return;
                }
            }
            SeqState::PathTracking if self.reversing => {
                // A reversed leg to one via point: its end is VP (or FVP).
                let Some(s) = st else { return };
                if s.fvp && self.reverse_short {
                    // Short of the via point: try the turn again from here.
                    self.reversing = false;
                    self.follow(now, step, format!("reversed {REVERSE_MAX_M} m"));
                    return;
                }
                if s.fvp {
                    self.reversing = false;
                    e.fvp = self.progress.via_index >= last;
                    e.vp = !e.fvp;
                    if e.vp {
                        self.progress.via_index += 1;
                        self.events = e;
                        let cause = format!(
                            "VP 1 (reversed to via point {})",
                            self.progress.via_index - 1
                        );
                        self.follow(now, step, cause);
                        return;
                    }
                }
            }
            SeqState::PathTracking if self.path_end.is_some() && st.is_some_and(|s| s.fvp) => {
                // The path stopped at a corner that turns behind: VP.
                let end = self.path_end.take().unwrap_or(self.progress.via_index);
                self.progress.via_index = (end + 1).min(last);
                e.vp = true;
                self.events = e;
                let cause = format!("VP 1 (stopped at via point {end}: the way on turns behind)");
                self.follow(now, step, cause);
                return;
            }
            SeqState::PathTracking if !self.reversing && st.is_some_and(|s| s.blocked) => {
                // Path tracking stalled: the truck circled a goal it cannot
                // reach ahead. Turn on the spot to the next via point (past
                // one it stands on); at the last, configuration control.
                let Some(pose) = self.last_pose else { return };
                let (x, y) = Self::via(step, self.progress.via_index);
                let near = (x - pose.x).hypot(y - pose.y) <= NEAR_M;
                if near && self.progress.via_index >= last {
                    e.fvp = true;
                } else {
                    if near {
                        self.progress.via_index += 1;
                    }
                    let (x, y) = Self::via(step, self.progress.via_index);
                    let heading = (y - pose.y).atan2(x - pose.x);
                    self.issue(now, ActionMode::Turn, |c| c.goal_theta_rad = heading);
                    self.go(
                        SeqState::Turning,
                        format!(
                            "path tracking made no progress: turning to via point {}",
                            self.progress.via_index
                        ),
                    );
                    return;
                }
            }
            SeqState::PathTracking => {
                let Some(s) = st else { return };
                let next = (self.path_base + usize::from(s.next_via)).saturating_sub(1);
                e.vp = next > self.progress.via_index;
                if e.vp {
                    self.progress.via_index = next.min(last);
                }
                e.fvp = s.fvp;
            }
            SeqState::CollisionAvoidance => {
                let reached = st.is_some_and(|s| s.vp);
                e.fvp = reached && self.progress.via_index >= last;
                e.vp = reached && !e.fvp;
                // TO: the timer ran out, or the action has found no way
                // round (or its descent stalled) for blocked_hold_s: what
                // blocks may be walking across.
                let blocked = st.is_some_and(|s| s.blocked);
                self.blocked_since = blocked.then(|| self.blocked_since.unwrap_or(now));
                let held = self
                    .blocked_since
                    .is_some_and(|t| now.saturating_sub(t) as f64 * 1e-9 >= self.p.blocked_hold_s);
                e.to = now.saturating_sub(self.avoid_started_ns) as f64 * 1e-9
                    > self.p.avoid_timeout_s
                    || held;
            }
            SeqState::ConfigurationControl => {
                if st.is_some_and(|s| s.reached) {
                    self.next_step(now, "the goal configuration is reached".into());
                }
                return;
            }
            _ => return,
        }
        self.events = e;
        let from = self.progress.state;
        let Some(f7) = fig7(from) else { return };
        let (next, fx) = fsm::step(f7, e);
        let next = from_fig7(next);
        let cause = format!(
            "FVP {} VP {} TO {} OB {}",
            u8::from(e.fvp),
            u8::from(e.vp),
            u8::from(e.to),
            u8::from(e.ob)
        );
        match next {
            SeqState::PathTracking if from != SeqState::PathTracking => {
                if from == SeqState::CollisionAvoidance && fx.next_via_point {
                    self.progress.via_index = (self.progress.via_index + 1).min(last);
                }
                self.follow(now, step, cause);
            }
            SeqState::CollisionAvoidance => {
                if from == SeqState::CollisionAvoidance && fx.next_via_point {
                    self.progress.via_index = (self.progress.via_index + 1).min(last);
                }
                if from != next || fx.next_via_point {
                    self.avoid_to_next(now, step);
                }
                if fx.start_timer || from != next {
                    self.avoid_started_ns = now;
                }
                if from != next || fx.next_via_point {
                    self.blocked_since = None;
                }
                self.go(next, cause);
            }
            SeqState::ConfigurationControl => {
                let goal = (step.goal_x_m, step.goal_y_m, step.goal_theta_rad);
                self.issue(now, ActionMode::Configuration, |c| {
                    (c.goal_x_m, c.goal_y_m, c.goal_theta_rad) = goal;
                    c.direction = direction::AUTO;
                });
                self.go(next, cause);
            }
            SeqState::Planning if fx.replan => {
                let node = |i: usize| step.via_node[i.min(MAX_VIA_POINTS - 1)];
                self.progress.failed = (
                    node(self.progress.via_index.saturating_sub(1)),
                    node(self.progress.via_index),
                );
                self.progress.replan_requests += 1;
                self.progress.waiting_replan = true;
                match self.last_pose.filter(|_| self.p.backout_m > 0.0) {
                    Some(pose) => {
                        let back = pose.compose(-self.p.backout_m, 0.0, 0.0);
                        let v = self.p.v_dock_mps;
                        self.issue(now, ActionMode::Configuration, |c| {
                            (c.goal_x_m, c.goal_y_m, c.goal_theta_rad) =
                                (back.x, back.y, back.theta);
                            c.direction = direction::BACKWARD;
                            c.v_max_mps = v;
                        });
                        self.backing_out = Some(now);
                    }
                    None => self.stand(now),
                }
                self.go(
                    next,
                    format!("{cause}: collision avoidance timed out, replanning"),
                );
            }
            _ => {
                if let (SeqState::PathTracking, Some(pose)) = (next, self.last_pose) {
                    let (x, y) = Self::via(step, self.progress.via_index);
                    let mut d = (x - pose.x).hypot(y - pose.y);
                    for i in self.progress.via_index..last {
                        let (a, b) = (Self::via(step, i), Self::via(step, i + 1));
                        d += (b.0 - a.0).hypot(b.1 - a.1);
                    }
                    self.distance_left_m = d;
                }
            }
        }
    }

    /// sequencer/state as of now.
    pub fn message(&self, now_ns: u64, seq: u64) -> SequencerState {
        let mut m = SequencerState {
            stamp_ns: now_ns,
            seq,
            transitions: self.progress.transitions,
            state: self.progress.state as u8,
            previous: self.previous as u8,
            fvp: self.events.fvp,
            vp: self.events.vp,
            to: self.events.to,
            ob: self.events.ob,
            task_id: self.progress.task_id,
            plan_revision: self.progress.revision,
            step_index: self.progress.step_index.min(255) as u8,
            step_kind: self.current.map_or(0, |s| s.kind),
            via_index: self.progress.via_index as u16,
            replan_requests: self.progress.replan_requests,
            failed_from: self.progress.failed.0,
            failed_to: self.progress.failed.1,
            tasks_completed: self.progress.tasks_completed,
            engage_attempts: self.progress.engage_attempts,
            missed_engagements: self.progress.missed_engagements,
            distance_left_m: self.distance_left_m,
            ..Default::default()
        };
        shared::msg::set_text(&mut m.reason, &self.reason);
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::msg::{MAX_STEPS, Plan};

    const S: u64 = 1_000_000_000;

    fn params() -> MissionParams {
        MissionParams {
            avoid_timeout_s: 10.0,
            camera_samples: 2,
            backout_m: 1.5,
            ..Default::default()
        }
    }

    fn seq() -> Sequencer {
        Sequencer::new(params(), Geometry { front_m: 0.35 })
    }

    fn travel(points: &[(Option<u16>, f64, f64)], goal: (f64, f64, f64)) -> PlanStep {
        let mut s = PlanStep {
            kind: StepKind::Travel as u8,
            direction: direction::FORWARD,
            via_count: points.len() as u16,
            goal_x_m: goal.0,
            goal_y_m: goal.1,
            goal_theta_rad: goal.2,
            fork_m: 0.05,
            ..Default::default()
        };
        for (i, (n, x, y)) in points.iter().enumerate() {
            s.via_node[i] = n.unwrap_or(NOT_A_NODE);
            (s.via_x_m[i], s.via_y_m[i]) = (*x, *y);
        }
        s
    }

    fn plan(revision: u32, task_id: u32, steps: &[PlanStep]) -> Plan {
        let mut p = Plan {
            revision,
            task_id,
            status: PlanStatus::Active as u8,
            step_count: steps.len() as u8,
            ..Default::default()
        };
        p.steps[..steps.len()].copy_from_slice(steps);
        assert!(steps.len() <= MAX_STEPS);
        p
    }

    /// Home (0, 0) -> a(5, 0) -> b(10, 0) -> approach (12, 0).
    fn straight() -> PlanStep {
        travel(
            &[
                (None, 0.0, 0.0),
                (Some(0), 5.0, 0.0),
                (Some(1), 10.0, 0.0),
                (None, 12.0, 0.0),
            ],
            (12.0, 0.0, 0.0),
        )
    }

    fn armed() -> VehicleState {
        VehicleState {
            ready: true,
            ..Default::default()
        }
    }

    fn status(cmd: &ActionCommand, f: impl FnOnce(&mut ActionStatus)) -> ActionStatus {
        let mut s = ActionStatus {
            command_seq: cmd.seq,
            mode: cmd.mode,
            ..Default::default()
        };
        f(&mut s);
        s
    }

    struct Run {
        sq: Sequencer,
        now: u64,
        cmd: ActionCommand,
        plan: Plan,
        vehicle: VehicleState,
        pallet: Option<Pallet>,
        operator: Option<OperatorCommand>,
        stale: u8,
        pose: Pose2,
    }

    impl Run {
        fn new(plan: Plan) -> Self {
            Self {
                sq: seq(),
                now: S,
                cmd: ActionCommand::default(),
                plan,
                vehicle: armed(),
                pallet: None,
                operator: None,
                stale: 0,
                pose: Pose2::new(1.0, 0.0, 0.0),
            }
        }

        /// One tick 50 ms later, with this action status (or none).
        fn tick(&mut self, st: Option<ActionStatus>) -> Output {
            self.now += S / 20;
            let out = self.sq.tick(&Inputs {
                now_ns: self.now,
                plan: Some(&self.plan),
                action: st.as_ref(),
                vehicle: Some(&self.vehicle),
                pose: Some(self.pose),
                pallet: self.pallet.as_ref(),
                operator: self.operator.as_ref(),
                safe_stop: None,
                stale: self.stale,
            });
            if let Some(c) = out.command {
                self.cmd = c;
            }
            out
        }

        fn answer(&mut self, f: impl FnOnce(&mut ActionStatus)) -> Output {
            let st = status(&self.cmd, f);
            self.tick(Some(st))
        }

        fn mode(&self) -> ActionMode {
            ActionMode::try_from(self.cmd.mode).expect("the sequencer commands known modes")
        }
    }

    #[test]
    fn a_plan_whose_status_names_nothing_is_refused_counted_once_and_not_read_as_idle() {
        let mut r = Run::new(plan(1, 1, &[straight()]));
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::PathTracking);
        // Revision 2 with status byte 9: refused; path tracking goes on.
        r.plan = plan(2, 1, &[straight()]);
        r.plan.status = 9;
        r.tick(None);
        r.tick(None);
        assert_eq!(r.sq.refused_plans(), 1);
        assert_eq!(r.sq.state(), SeqState::PathTracking);
        assert_eq!(r.mode(), ActionMode::Path);
        // The next good revision is taken.
        r.plan = plan(3, 1, &[straight()]);
        r.plan.status = PlanStatus::Cancelled as u8;
        r.tick(None);
        assert_eq!(r.sq.refused_plans(), 1);
        assert_ne!(r.sq.state(), SeqState::PathTracking);
    }

    #[test]
    fn a_step_whose_kind_names_nothing_fails_the_task() {
        let mut bad = straight();
        bad.kind = 42;
        let mut r = Run::new(plan(1, 1, &[bad]));
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::Failed);
        // It stands: a fork command that holds the step's fork height.
        assert_eq!(r.mode(), ActionMode::Fork);
        assert_eq!(r.cmd.fork_m, 0.05);
    }

    #[test]
    fn a_travel_runs_figure_7_over_the_action_modules() {
        let mut r = Run::new(plan(1, 1, &[straight()]));
        // Planning, and at once path tracking (FVP 0, OB 0): both published.
        let out = r.tick(None);
        let states: Vec<_> = out
            .transitions
            .iter()
            .map(|t| SeqState::try_from(t.state).expect("a known state"))
            .collect();
        assert_eq!(states, [SeqState::Planning, SeqState::PathTracking]);
        // Path tracking from where the vehicle is through the via points ahead.
        assert_eq!(r.mode(), ActionMode::Path);
        assert_eq!(r.cmd.via_count, 4);
        assert_eq!((r.cmd.via_x_m[0], r.cmd.via_x_m[1]), (1.0, 5.0));
        // VP: the tracker is past a (its next point is b, polyline index 2).
        r.answer(|s| s.next_via = 2);
        assert_eq!(r.sq.progress.via_index, 2);
        assert_eq!(r.sq.state(), SeqState::PathTracking);
        // OB: collision avoidance to the next via point, b.
        r.answer(|s| {
            s.next_via = 2;
            s.ob = true;
        });
        assert_eq!(r.sq.state(), SeqState::CollisionAvoidance);
        assert_eq!(r.mode(), ActionMode::Avoid);
        assert_eq!((r.cmd.goal_x_m, r.cmd.goal_y_m), (10.0, 0.0));
        // VP with the way clear: path tracking again from b's successor.
        r.answer(|s| s.vp = true);
        assert_eq!(r.sq.state(), SeqState::PathTracking);
        assert_eq!(r.mode(), ActionMode::Path);
        assert_eq!((r.cmd.via_count, r.cmd.via_x_m[1]), (2, 12.0));
        // FVP: configuration control into the goal configuration.
        r.answer(|s| s.fvp = true);
        assert_eq!(r.sq.state(), SeqState::ConfigurationControl);
        assert_eq!(r.mode(), ActionMode::Configuration);
        assert_eq!(r.cmd.goal_x_m, 12.0);
        // Reached: the plan has no more steps, the task is done.
        r.answer(|s| s.reached = true);
        assert_eq!(r.sq.state(), SeqState::Idle);
        assert_eq!(r.sq.message(0, 0).tasks_completed, 1);
    }

    /// No way round (the action's blocked) is TO only once it has lasted
    /// blocked_hold_s (5 s, 100 ticks here): one that clears before (a
    /// person walking across) is waited out, and its time starts again.
    #[test]
    fn a_blocked_way_is_waited_for_before_it_is_a_timeout() {
        let mut r = avoiding();
        let blocked = |s: &mut ActionStatus| {
            s.ob = true;
            s.blocked = true;
        };
        for _ in 0..95 {
            r.answer(blocked);
        }
        r.answer(|s| s.ob = true);
        for _ in 0..95 {
            r.answer(blocked);
        }
        assert_eq!(
            r.sq.state(),
            SeqState::CollisionAvoidance,
            "95 ticks blocked, twice"
        );
        for _ in 0..6 {
            r.answer(blocked);
        }
        assert_eq!(r.sq.state(), SeqState::Planning, "{}", r.sq.reason);
        assert!(r.sq.message(0, 0).to);
    }

    #[test]
    fn a_timeout_in_collision_avoidance_asks_for_a_replan_without_the_edge() {
        let mut r = avoiding();
        for _ in 0..190 {
            r.answer(|s| s.ob = true);
        }
        assert_eq!(
            r.sq.state(),
            SeqState::CollisionAvoidance,
            "before the timer"
        );
        for _ in 0..20 {
            r.answer(|s| s.ob = true);
        }
        assert_eq!(r.sq.state(), SeqState::Planning);
        let m = r.sq.message(0, 0);
        assert_eq!((m.replan_requests, m.failed_from, m.failed_to), (1, 0, 1));
        assert!(m.to);
        // It backs out straight, slowly, while the new plan comes.
        assert_eq!(r.mode(), ActionMode::Configuration);
        assert_eq!(r.cmd.direction, direction::BACKWARD);
        assert!((r.cmd.goal_x_m - (1.0 - 1.5)).abs() < 1e-9);
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::Planning);
        // The new revision: a detour from a, resumed at the same step.
        let detour = travel(
            &[
                (None, 7.0, 0.0),
                (Some(0), 5.0, 0.0),
                (Some(4), 5.0, 5.0),
                (None, 12.0, 0.0),
            ],
            (12.0, 0.0, 0.0),
        );
        r.plan = plan(2, 1, &[detour]);
        r.tick(None);
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::Planning, "still backing out");
        assert_eq!(r.mode(), ActionMode::Configuration);
        r.answer(|s| s.reached = true);
        assert_eq!(r.sq.state(), SeqState::PathTracking);
        assert_eq!((r.cmd.via_x_m[1], r.cmd.via_y_m[2]), (5.0, 5.0));
    }

    fn pick_plan() -> Plan {
        let approach = straight();
        let engage = PlanStep {
            kind: StepKind::Engage as u8,
            direction: direction::FORWARD,
            goal_x_m: 14.13,
            fork_m: 0.045,
            tag_id: 1,
            ..Default::default()
        };
        let lift = PlanStep {
            kind: StepKind::Lift as u8,
            fork_m: 0.145,
            loaded_after: true,
            ..Default::default()
        };
        plan(1, 1, &[approach, engage, lift])
    }

    #[test]
    fn a_missed_engagement_is_seen_by_the_load_sensor_and_retried() {
        let mut r = Run::new(pick_plan());
        r.tick(None);
        r.tick(None);
        r.answer(|s| s.fvp = true);
        r.answer(|s| s.reached = true);
        assert_eq!(r.sq.state(), SeqState::Measuring);
        assert_eq!(r.mode(), ActionMode::Fork);
        // Two frames of the tag (the face 0.37 m ahead of the engaged pose).
        for k in 1..=2u64 {
            r.pallet = Some(Pallet {
                valid: true,
                tag_id: 1,
                frame_stamp_ns: r.now + k,
                x_m: 14.5 + 0.01 * k as f64,
                y_m: 0.02,
                theta_rad: 0.01,
                z_m: 0.0,
                ..Default::default()
            });
            r.tick(None);
        }
        assert_eq!(r.sq.state(), SeqState::Engaging);
        assert_eq!(r.mode(), ActionMode::Configuration);
        assert!(
            (r.cmd.goal_x_m - (14.515 - 0.37)).abs() < 1e-3,
            "{}",
            r.cmd.goal_x_m
        );
        let face = Pose2::new(14.515, 0.02, 0.01);
        let goal = face.compose(-0.37, 0.0, 0.0);
        assert!((r.cmd.goal_y_m - goal.y).abs() < 1e-6);
        assert!((r.cmd.fork_m - 0.045).abs() < 1e-9);
        assert!(r.cmd.v_max_mps > 0.0 && r.cmd.v_max_mps < 0.8);
        assert!(r.cmd.flags & action_flags::DOCK != 0, "the bay is muted");
        r.answer(|s| s.reached = true);
        assert_eq!(r.sq.state(), SeqState::ForkUp);
        assert!((r.cmd.fork_m - 0.145).abs() < 1e-9);
        // The fork is up but carries nothing: back out and measure again.
        r.answer(|s| s.reached = true);
        assert_eq!(r.sq.state(), SeqState::ForkDown);
        assert_eq!(r.sq.message(0, 0).missed_engagements, 1);
        r.answer(|s| s.reached = true);
        assert_eq!(r.sq.state(), SeqState::Retreating);
        assert_eq!(r.cmd.direction, direction::BACKWARD);
        assert!(
            r.cmd.flags & action_flags::DOCK == 0,
            "reversing: nothing muted"
        );
        assert_eq!(r.cmd.goal_x_m, 12.0);
        r.answer(|s| s.reached = true);
        assert_eq!(r.sq.state(), SeqState::Measuring);
        // This time the tines are in: the load sensor answers.
        for k in 3..=4u64 {
            let mut p = r.pallet.unwrap();
            p.frame_stamp_ns = r.now + k;
            r.pallet = Some(p);
            r.tick(None);
        }
        assert_eq!(r.sq.state(), SeqState::Engaging);
        r.answer(|s| s.reached = true);
        r.vehicle.loaded = true;
        r.answer(|s| s.reached = true);
        assert_eq!(r.sq.state(), SeqState::Idle, "{}", r.sq.reason);
        assert_eq!(r.sq.message(0, 0).tasks_completed, 1);
    }

    #[test]
    fn an_estop_holds_until_the_operator_resets_then_the_step_resumes() {
        let mut r = Run::new(plan(1, 1, &[straight()]));
        r.tick(None);
        r.tick(None);
        r.answer(|s| s.next_via = 2);
        assert_eq!(r.sq.state(), SeqState::PathTracking);
        r.vehicle.estop = true;
        r.vehicle.ready = false;
        let out = r.answer(|s| s.next_via = 2);
        assert_eq!(out.transitions.len(), 1);
        assert_eq!(r.sq.state(), SeqState::Fault);
        assert_eq!(r.mode(), ActionMode::Fork, "stands with the fork held");
        // Released, but no reset yet: still held.
        r.vehicle.estop = false;
        for _ in 0..10 {
            r.tick(None);
        }
        assert_eq!(r.sq.state(), SeqState::Fault);
        r.operator = Some(OperatorCommand {
            seq: 7,
            reset: true,
            ..Default::default()
        });
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::Fault, "the PLC is not armed yet");
        r.vehicle.ready = true;
        r.tick(None);
        // The travel goes on from the via point it had reached.
        assert_eq!(r.sq.state(), SeqState::PathTracking);
        assert_eq!((r.cmd.via_count, r.cmd.via_x_m[1]), (3, 10.0));
    }

    #[test]
    fn a_hold_longer_than_the_step_timeout_does_not_fail_the_step() {
        let mut r = Run::new(plan(1, 1, &[straight()]));
        r.tick(None);
        r.operator = Some(OperatorCommand {
            seq: 1,
            pause: true,
            ..Default::default()
        });
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::Paused);
        r.now += 300 * S; // longer than step_timeout_s
        r.tick(None);
        r.operator = Some(OperatorCommand {
            seq: 2,
            resume: true,
            ..Default::default()
        });
        r.tick(None);
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::PathTracking, "{}", r.sq.reason);
    }

    /// The protective stop's sequencer half: before, a stale resource was
    /// not the sequencer's business (it drove on its last view); now any
    /// stale input holds the step in Fault, standing, until every input is
    /// fresh again, and the step goes on by itself.
    #[test]
    fn a_stale_input_holds_in_fault_until_fresh_and_the_step_goes_on() {
        use shared::msg::stale_input;
        let mut r = Run::new(plan(1, 1, &[straight()]));
        r.tick(None);
        r.tick(None);
        r.answer(|s| s.next_via = 2);
        assert_eq!(r.sq.state(), SeqState::PathTracking);
        for bits in [
            stale_input::POSE,
            stale_input::VEHICLE | stale_input::SCAN,
            stale_input::ACTION,
        ] {
            r.stale = bits;
            // A gap shorter than STALE_HOLD_NS is the action process's alone.
            for _ in 0..5 {
                r.tick(None);
            }
            assert_eq!(r.sq.state(), SeqState::PathTracking, "a short gap");
            r.tick(None);
            r.tick(None);
            assert_eq!(r.sq.state(), SeqState::Fault);
            assert!(r.sq.reason.contains("stale input"), "{}", r.sq.reason);
            assert_ne!(r.mode(), ActionMode::Path, "stands");
            for _ in 0..5 {
                r.tick(None);
            }
            assert_eq!(r.sq.state(), SeqState::Fault);
            r.stale = 0;
            r.tick(None);
            assert_eq!(r.sq.state(), SeqState::PathTracking, "{}", r.sq.reason);
            assert_eq!(r.mode(), ActionMode::Path);
        }
        // A stale input while idle is nobody's fault.
        let mut idle = Run::new(plan(1, 1, &[]));
        idle.stale = stale_input::POSE;
        idle.tick(None);
        assert_ne!(idle.sq.state(), SeqState::Fault);
    }

    /// Hole 4, the sequencer's half: an e-stop pressed and released while
    /// the bridge was down shows, once the bridge is back, only as the PLC's
    /// latch bit under a watchdog trip. Before, that was taken for a trip
    /// (resumed when re-armed, with no reset); now it is a safety fault.
    #[test]
    fn a_latch_under_a_trip_needs_the_operators_reset() {
        let mut r = Run::new(plan(1, 1, &[straight()]));
        r.tick(None);
        r.tick(None);
        r.answer(|s| s.next_via = 2);
        r.vehicle.watchdog_tripped = true;
        r.vehicle.ready = false;
        r.vehicle.safety_latched = true;
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::Fault);
        assert!(r.sq.reason.contains("until reset"), "{}", r.sq.reason);
        // The bridge does not re-arm a latch; even armed, no reset: held.
        r.vehicle.watchdog_tripped = false;
        for _ in 0..5 {
            r.tick(None);
        }
        assert_eq!(r.sq.state(), SeqState::Fault);
        r.operator = Some(OperatorCommand {
            seq: 9,
            reset: true,
            ..Default::default()
        });
        r.tick(None);
        r.vehicle.safety_latched = false;
        r.vehicle.ready = true;
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::PathTracking, "{}", r.sq.reason);
    }

    #[test]
    fn a_plc_trip_holds_until_the_plc_is_armed_again() {
        let mut r = Run::new(plan(1, 1, &[straight()]));
        r.tick(None);
        r.tick(None);
        r.vehicle.watchdog_tripped = true;
        r.vehicle.ready = false;
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::Fault);
        r.vehicle.watchdog_tripped = false;
        r.vehicle.ready = true;
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::PathTracking);
    }

    #[test]
    fn a_via_point_behind_is_turned_to_or_reversed_to_when_there_is_no_room() {
        // The vehicle (at (1, 0) heading east in these tests) is to go west.
        let back = travel(
            &[(None, 1.0, 0.0), (Some(0), -4.0, 0.0), (Some(1), 1.5, 5.0)],
            (1.5, 5.0, 1.57),
        );
        let mut r = Run::new(plan(1, 1, &[back]));
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::Turning);
        assert_eq!(r.mode(), ActionMode::Turn);
        assert!((r.cmd.goal_theta_rad.abs() - std::f64::consts::PI).abs() < 1e-9);
        // The action sees something within the sweep: reverse instead.
        r.answer(|s| s.blocked = true);
        assert_eq!(r.sq.state(), SeqState::PathTracking);
        assert_eq!(
            (r.mode(), r.cmd.direction),
            (ActionMode::Path, direction::BACKWARD)
        );
        // 3 m of the 5 (REVERSE_MAX_M), then the turn is tried again.
        assert_eq!((r.cmd.via_count, r.cmd.via_x_m[1]), (2, -2.0));
        r.pose = Pose2::new(-2.0, 0.0, 0.0);
        r.answer(|s| s.fvp = true);
        assert_eq!(r.sq.state(), SeqState::Turning, "{}", r.sq.reason);
        r.answer(|s| s.blocked = true);
        assert_eq!(
            (r.cmd.direction, r.cmd.via_x_m[1]),
            (direction::BACKWARD, -4.0)
        );
        // The reversed leg's end is VP: the next via point is not behind
        // (84 deg off from where the vehicle stands in this test), so path
        // tracking goes on forward.
        r.pose = Pose2::new(1.0, 0.0, 0.0);
        r.answer(|s| s.fvp = true);
        assert_eq!(r.sq.state(), SeqState::PathTracking);
        assert_eq!(r.cmd.direction, direction::FORWARD);
        assert_eq!((r.cmd.via_count, r.cmd.via_y_m[1]), (2, 5.0));
    }

    /// The straight plan in collision avoidance toward its second via
    /// point (OB seen in path tracking).
    fn avoiding() -> Run {
        let mut r = Run::new(plan(1, 1, &[straight()]));
        r.tick(None);
        r.tick(None);
        r.answer(|s| {
            s.next_via = 2;
            s.ob = true;
        });
        assert_eq!(r.sq.state(), SeqState::CollisionAvoidance);
        r
    }

    fn corner_step() -> PlanStep {
        travel(
            &[
                (None, 1.0, 0.0),
                (Some(0), 3.0, 0.0),
                (Some(1), 1.5, 1.0),
                (Some(2), 1.5, 4.0),
            ],
            (1.5, 4.0, 1.57),
        )
    }

    #[test]
    fn a_corner_that_turns_behind_ends_the_path_and_is_turned_at() {
        // From (1, 0) heading east: 2 m on to (3, 0), then back north-west
        // to (1.5, 1), 146 deg off that leg, then on to (1.5, 4).
        let mut r = Run::new(plan(1, 1, &[corner_step()]));
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::PathTracking);
        assert_eq!(r.mode(), ActionMode::Path);
        assert_eq!(
            (r.cmd.via_count, r.cmd.via_x_m[1], r.cmd.via_y_m[1]),
            (2, 3.0, 0.0),
            "the path stops at the corner"
        );
        // At the corner, facing east: the rest is behind, turn to it.
        r.pose = Pose2::new(3.0, 0.0, 0.0);
        r.answer(|s| s.fvp = true);
        assert_eq!(r.sq.state(), SeqState::Turning, "{}", r.sq.reason);
        assert_eq!(r.mode(), ActionMode::Turn);
        let to_next = (1.0f64).atan2(-1.5);
        assert!((r.cmd.goal_theta_rad - to_next).abs() < 1e-9);
        // Turned: the rest of the way (a 65 deg corner at (1.5, 1)) in one path.
        r.pose = Pose2::new(3.0, 0.0, to_next);
        r.answer(|s| s.reached = true);
        assert_eq!(r.sq.state(), SeqState::PathTracking);
        assert_eq!(
            (r.cmd.via_count, r.cmd.via_x_m[1], r.cmd.via_y_m[2]),
            (3, 1.5, 4.0)
        );
        // Had it circled instead (the action's stall), it would turn to
        // the via point ahead where it is.
        let mut r = Run::new(plan(1, 1, &[corner_step()]));
        r.tick(None);
        r.pose = Pose2::new(2.5, 0.5, 2.0);
        r.answer(|s| s.blocked = true);
        assert_eq!(r.sq.state(), SeqState::Turning, "{}", r.sq.reason);
        let to_corner = (-0.5f64).atan2(0.5);
        assert!((r.cmd.goal_theta_rad - to_corner).abs() < 1e-9);
        // A turn of 90 deg or less is not split.
        let square = travel(
            &[(None, 1.0, 0.0), (Some(0), 3.0, 0.0), (Some(1), 3.0, 3.0)],
            (3.0, 3.0, 1.57),
        );
        let mut r = Run::new(plan(1, 1, &[square]));
        r.tick(None);
        assert_eq!((r.mode(), r.cmd.via_count), (ActionMode::Path, 3));
    }

    #[test]
    fn a_restarted_sequencer_goes_on_from_its_checkpoint() {
        let mut r = Run::new(pick_plan());
        r.tick(None);
        r.answer(|s| s.fvp = true);
        r.answer(|s| s.reached = true);
        for k in 1..=2u64 {
            r.pallet = Some(Pallet {
                valid: true,
                tag_id: 1,
                frame_stamp_ns: r.now + k,
                x_m: 14.5,
                ..Default::default()
            });
            r.tick(None);
        }
        assert_eq!(r.sq.state(), SeqState::Engaging);
        let goal = (r.cmd.goal_x_m, r.cmd.goal_y_m);
        // SIGKILL: a new process with the checkpoint, the same plan revision.
        let saved = r.sq.progress().clone();
        let mut fresh = seq();
        fresh.resume_from(&saved);
        r.sq = fresh;
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::Engaging, "{}", r.sq.reason);
        assert_eq!(r.mode(), ActionMode::Configuration);
        assert_eq!(
            (r.cmd.goal_x_m, r.cmd.goal_y_m),
            goal,
            "the measured goal, not a new one"
        );
        assert!(
            r.cmd.seq > saved.command.seq,
            "a command the action has not seen"
        );
        // It goes on: engaged, lifted with the load, done (not started over).
        r.answer(|s| s.reached = true);
        r.vehicle.loaded = true;
        r.answer(|s| s.reached = true);
        assert_eq!(r.sq.message(0, 0).tasks_completed, 1);
    }

    #[test]
    fn a_cancelled_plan_stops_the_vehicle() {
        let mut r = Run::new(plan(1, 1, &[straight()]));
        r.tick(None);
        r.tick(None);
        assert_eq!(r.mode(), ActionMode::Path);
        r.plan = Plan {
            revision: 2,
            status: PlanStatus::Cancelled as u8,
            ..Default::default()
        };
        r.tick(None);
        assert_eq!(r.sq.state(), SeqState::Idle);
        assert_ne!(r.mode(), ActionMode::Path);
    }
}
