//! The mission's record: the runner hands it every plan, sequencer state,
//! sim truth and vehicle sample it sees, with the time it saw them at; it
//! keeps the figures and the paths, and says when the mission has ended. No
//! iceoryx2 and no clock here: plain values in, a [`Summary`] out.

use serde::Serialize;
use shared::config::Mission;
use shared::geometry::wrap;
use shared::map::Map;
use shared::msg::{
    self, MAX_PALLETS, PalletTruth, Plan, PlanStatus, SeqState, SequencerState, SimTruth, StepKind,
    VehicleState,
};

/// How the run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum End {
    /// Every task done.
    Completed,
    /// The plan or the sequencer failed, with why.
    Failed(String),
    /// `--timeout-s` passed.
    Timeout(f64),
    /// SIGINT / SIGTERM.
    Interrupted,
    /// The supervisor stopped on its own (an error).
    MeshStopped(String),
}

impl End {
    pub fn completed(&self) -> bool {
        *self == End::Completed
    }

    pub fn describe(&self) -> String {
        match self {
            End::Completed => "completed".into(),
            End::Failed(why) => format!("failed: {why}"),
            End::Timeout(s) => format!("timed out after {s:.0} s"),
            End::Interrupted => "interrupted".into(),
            End::MeshStopped(why) => format!("the mesh stopped: {why}"),
        }
    }
}

/// One state of the sequencer's trace.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TraceEntry {
    pub state: &'static str,
    /// Since the runner started.
    pub t_s: f64,
    /// The sequencer's reason for the transition.
    pub cause: String,
}

/// Append `e` unless the trace already ends in that state.
pub fn push_trace(trace: &mut Vec<TraceEntry>, e: TraceEntry) {
    if trace.last().is_none_or(|last| last.state != e.state) {
        trace.push(e);
    }
}

/// One travel step of one plan revision: the polyline to drive.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedPath {
    pub task_id: u32,
    pub revision: u32,
    pub points: Vec<[f64; 2]>,
}

/// A point of the driven path and the sequencer's state when it was driven.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrivenPoint {
    pub x_m: f64,
    pub y_m: f64,
    pub state: SeqState,
}

/// A pallet's face pose (x, y, heading into the pallet).
pub type Pose = [f64; 3];

/// The first plan seen of each task: what the mission is measured against.
#[derive(Debug, Clone, Copy)]
struct FirstPlan {
    task_id: u32,
    path_length_m: f64,
    lower_bound_s: f64,
    kinematic_bound_s: Option<f64>,
}

/// The limits the second bound ([`kinematic_bound_s`]) is computed with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub v_max_mps: f64,
    /// Engage, place and retreat are driven at this speed (mission.v_dock_mps).
    pub v_dock_mps: f64,
    pub accel_mps2: f64,
}

/// Time to drive `length_m` from rest to rest at most `v` and `a`: the
/// trapezoid (a triangle when the step is too short to reach `v`).
pub fn rest_to_rest_s(length_m: f64, v: f64, a: f64) -> f64 {
    if !(length_m > 0.0 && v > 0.0 && a > 0.0) {
        return 0.0;
    }
    if length_m >= v * v / a {
        length_m / v + v / a
    } else {
        2.0 * (length_m / a).sqrt()
    }
}

/// The second bound of a plan: the fork's travel as in the plan's lower
/// bound (its `lower_bound_s` less `path_length_m / v_max`), and each motion
/// step from rest to rest with the acceleration limit, travel at v_max and
/// docking (engage, place, retreat) at v_dock. The plan's steps each end at
/// rest (the camera measures, the fork moves, the direction reverses), so
/// this time cannot be saved. Turning is not added: a turn taken at speed on
/// the truck's radius costs no time over the planned length.
pub fn kinematic_bound_s(p: &Plan, l: &Limits) -> Option<f64> {
    if !(l.v_max_mps > 0.0 && p.lower_bound_s.is_finite()) {
        return None;
    }
    let fork_s = (p.lower_bound_s - p.path_length_m / l.v_max_mps).max(0.0);
    let motion: f64 = p
        .steps()
        .iter()
        .map(|s| match StepKind::try_from(s.kind) {
            Ok(StepKind::Travel) => rest_to_rest_s(s.length_m, l.v_max_mps, l.accel_mps2),
            Ok(StepKind::Engage | StepKind::Place | StepKind::Retreat) => {
                rest_to_rest_s(s.length_m, l.v_dock_mps.min(l.v_max_mps), l.accel_mps2)
            }
            _ => 0.0,
        })
        .sum();
    Some(fork_s + motion)
}

/// A restart, from the supervisor's death history.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Restart {
    pub process: String,
    /// Since the supervisor started.
    pub at_s: f64,
    pub cause: String,
    /// From the death to ready again; None if it never came back.
    pub downtime_s: Option<f64>,
}

/// The sensor periods the run used.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SensorPeriods {
    pub nav200_poll_ms: u64,
    pub camera_rate_hz: f64,
    pub lrf_scan_skip: u8,
}

/// The machine the run was on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Host {
    pub nproc: usize,
    /// /proc/loadavg's 1, 5 and 15 minute figures.
    pub loadavg_start: [f64; 3],
    pub loadavg_end: [f64; 3],
}

/// What the runner knows beside the samples.
pub struct RunInfo {
    pub end: End,
    pub elapsed_s: f64,
    pub restarts: Vec<Restart>,
    pub sensors: SensorPeriods,
    pub host: Host,
}

/// The mission's JSON summary.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub mission: String,
    pub completed: bool,
    pub end: String,
    pub tasks_completed: u32,
    pub tasks_total: u32,
    /// From the first active plan to the plan saying done.
    pub mission_time_s: Option<f64>,
    /// The whole run, the mesh's start included.
    pub wall_time_s: f64,
    /// Planned: the first plan of each task, summed.
    pub path_length_m: f64,
    /// Integrated from the simulator's truth.
    pub driven_length_m: f64,
    /// The first plan of each task's lower bound, summed.
    pub lower_bound_time_s: f64,
    /// mission_time_s / lower_bound_time_s.
    pub time_ratio: Option<f64>,
    /// The second bound ([`kinematic_bound_s`]) of each task's first plan,
    /// summed, and mission_time_s over it.
    pub kinematic_bound_time_s: Option<f64>,
    pub kinematic_ratio: Option<f64>,
    pub collisions: u32,
    pub pallet_strikes: u32,
    pub min_clearance_m: Option<f64>,
    /// The closest approach, where and in which state; and the closest
    /// while travelling and while docking ([`Phase`]).
    pub min_clearance: Option<Clearance>,
    pub min_clearance_travelling: Option<Clearance>,
    pub min_clearance_docking: Option<Clearance>,
    /// The first task's pallet, at the start and at the end of the run (the picture's).
    pub pallet_start: Option<Pose>,
    pub pallet_final: Option<Pose>,
    /// Of the tasks, the one whose pallet ended farthest from its
    /// destination: that destination and the pallet's errors against it.
    pub pallet_destination: Option<String>,
    pub pallet_position_error_m: Option<f64>,
    pub pallet_heading_error_rad: Option<f64>,
    pub pallet_height_error_m: Option<f64>,
    /// Each task: its pallet, where that ended against its destination, its
    /// engagements and its time.
    pub tasks: Vec<TaskSummary>,
    pub fsm_trace: Vec<TraceEntry>,
    pub replans: u32,
    pub engage_attempts: u32,
    pub missed_engagements: u32,
    pub restarts: Vec<Restart>,
    pub sensors: SensorPeriods,
    pub host: Host,
}

/// Where the vehicle was in a task: travelling (path tracking, avoidance,
/// turning, configuration control to an approach pose, planning, idle) or
/// docking (measuring, engaging, lifting, lowering, retreating, placing).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Phase {
    Travelling,
    Docking,
}

impl Phase {
    pub fn of(s: SeqState) -> Self {
        use SeqState::*;
        match s {
            Measuring | Engaging | ForkUp | ForkDown | Retreating | Placing => Phase::Docking,
            _ => Phase::Travelling,
        }
    }
}

/// A clearance with where the vehicle (O_b) was and what it was doing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Clearance {
    pub m: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub state: &'static str,
    pub phase: Phase,
    /// Since the runner started (the truth's simulated time).
    pub sim_time_s: f64,
}

/// One task of the mission.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TaskSummary {
    pub task_id: u32,
    pub pallet: String,
    pub from: String,
    pub to: String,
    pub completed: bool,
    /// From its first active plan to the next task's (or the mission's end).
    pub time_s: Option<f64>,
    /// The pallet where the task ended it (face centre, heading) and its height.
    pub pallet_final: Option<Pose>,
    pub pallet_z_m: Option<f64>,
    /// Against the destination station's pose and level.
    pub position_error_m: Option<f64>,
    pub heading_error_rad: Option<f64>,
    pub height_error_m: Option<f64>,
    pub engage_attempts: u32,
    pub missed_engagements: u32,
}

/// A task as the recorder follows it.
#[derive(Debug, Clone)]
struct TaskRecord {
    task_id: u32,
    pallet: String,
    from: String,
    to: String,
    start_s: f64,
    end_s: Option<f64>,
    /// The sequencer counts attempts per task (from 0 at each new task).
    engage_attempts: u32,
    /// Its count of misses is the mission's: the largest seen in this task.
    missed_max: u32,
    /// Every pallet's truth when the task ended (else the last seen).
    pallets_at_end: Option<[PalletTruth; MAX_PALLETS]>,
}

/// A driven point is kept when the vehicle moved this far since the last one
/// (or the state changed): enough for the picture, small for a long run.
const KEEP_EVERY_M: f64 = 0.05;
/// A jump longer than this between two truth samples is a restarted simulator,
/// not driving.
const JUMP_M: f64 = 2.0;

#[derive(Default)]
pub struct Recorder {
    /// For the second bound; without them it is not computed.
    pub limits: Option<Limits>,
    first_plans: Vec<FirstPlan>,
    pub paths: Vec<PlannedPath>,
    plan: Option<Plan>,
    active_since_s: Option<f64>,
    done_at_s: Option<f64>,
    transitions: Option<u64>,
    pub trace: Vec<TraceEntry>,
    state: Option<SequencerState>,
    first_truth: Option<SimTruth>,
    truth: Option<SimTruth>,
    collisions: u32,
    strikes: u32,
    driven_m: f64,
    min_clearance: Option<Clearance>,
    min_travelling: Option<Clearance>,
    min_docking: Option<Clearance>,
    tasks: Vec<TaskRecord>,
    tasks_done: u32,
    pub driven: Vec<DrivenPoint>,
    vehicle: Option<VehicleState>,
}

/// Counter increments, across a restart of the counting process (the
/// counter starting again from zero).
fn increment(last: u32, now: u32) -> u32 {
    if now >= last { now - last } else { now }
}

impl Recorder {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn plan(&mut self, p: &Plan, t_s: f64) {
        let Ok(status) = PlanStatus::try_from(p.status) else {
            // A status byte that names nothing is not recorded (a checked
            // port never hands one out).
            return;
        };
        if status == PlanStatus::Active {
            self.active_since_s.get_or_insert(t_s);
        }
        if status == PlanStatus::Done && p.tasks_total > 0 && p.tasks_done == p.tasks_total {
            self.done_at_s.get_or_insert(t_s);
        }
        self.follow_tasks(p, status, t_s);
        if p.task_id > 0 && p.step_count > 0 {
            if !self.first_plans.iter().any(|f| f.task_id == p.task_id) {
                self.first_plans.push(FirstPlan {
                    task_id: p.task_id,
                    path_length_m: p.path_length_m,
                    lower_bound_s: p.lower_bound_s,
                    kinematic_bound_s: self.limits.and_then(|l| kinematic_bound_s(p, &l)),
                });
            }
            let seen = self
                .paths
                .iter()
                .any(|q| q.task_id == p.task_id && q.revision == p.revision);
            if !seen {
                self.paths.extend(travel_paths(p));
            }
        }
        self.plan = Some(*p);
    }

    /// A new task id begins a task and ends the one before; the mission's
    /// end (done, failed, cancelled) ends the last one. A task is completed
    /// once the plan's count of tasks done passes it.
    fn follow_tasks(&mut self, p: &Plan, status: PlanStatus, t_s: f64) {
        let pallets = self.truth.map(|t| t.pallets);
        let close = |r: &mut TaskRecord| {
            if r.end_s.is_none() {
                r.end_s = Some(t_s);
                r.pallets_at_end = pallets;
            }
        };
        if status == PlanStatus::Active
            && p.task_id > 0
            && !self.tasks.iter().any(|r| r.task_id == p.task_id)
        {
            if let Some(last) = self.tasks.last_mut() {
                close(last);
            }
            self.tasks.push(TaskRecord {
                task_id: p.task_id,
                pallet: msg::text(&p.pallet).to_string(),
                from: msg::text(&p.from).to_string(),
                to: msg::text(&p.to).to_string(),
                start_s: t_s,
                end_s: None,
                engage_attempts: 0,
                missed_max: 0,
                pallets_at_end: None,
            });
        }
        if matches!(
            status,
            PlanStatus::Done | PlanStatus::Failed | PlanStatus::Cancelled
        ) && let Some(last) = self.tasks.last_mut()
        {
            close(last);
        }
        self.tasks_done = self.tasks_done.max(p.tasks_done);
    }

    pub fn sequencer(&mut self, s: &SequencerState, t_s: f64) {
        if SeqState::try_from(s.state).is_err() {
            // A state byte that names nothing is not recorded (a checked port
            // never hands one out), so the recorded state is always known.
            return;
        }
        if let Some(r) = self
            .tasks
            .iter_mut()
            .find(|r| r.task_id == s.task_id && r.end_s.is_none())
        {
            r.engage_attempts = r.engage_attempts.max(s.engage_attempts);
            r.missed_max = r.missed_max.max(s.missed_engagements);
        }
        if self.transitions != Some(s.transitions) {
            // More than one transition since the last sample (or any before
            // the first one seen): the state before the last one shows as
            // `previous`, its own sample was not seen.
            let missed = match self.transitions {
                Some(n) => s.transitions > n + 1,
                None => s.transitions > 0,
            };
            if missed {
                push_trace(
                    &mut self.trace,
                    TraceEntry {
                        state: SeqState::label_of(s.previous),
                        t_s,
                        cause: "(transition not seen)".into(),
                    },
                );
            }
            push_trace(
                &mut self.trace,
                TraceEntry {
                    state: SeqState::label_of(s.state),
                    t_s,
                    cause: msg::text(&s.reason).to_string(),
                },
            );
            self.transitions = Some(s.transitions);
        }
        self.state = Some(*s);
    }

    pub fn truth(&mut self, t: &SimTruth) {
        if let Some(last) = &self.truth {
            let step = (t.x_m - last.x_m).hypot(t.y_m - last.y_m);
            if step < JUMP_M {
                self.driven_m += step;
            }
            self.collisions += increment(last.collisions, t.collisions);
            self.strikes += increment(last.pallet_strikes, t.pallet_strikes);
        } else {
            self.first_truth = Some(*t);
        }
        let state = self.seq_state();
        if t.clearance_m.is_finite() {
            let here = Clearance {
                m: t.clearance_m,
                x_m: t.x_m,
                y_m: t.y_m,
                state: state.label(),
                phase: Phase::of(state),
                sim_time_s: t.sim_time_s,
            };
            let lower = |slot: &mut Option<Clearance>| {
                if slot.is_none_or(|c| here.m < c.m) {
                    *slot = Some(here);
                }
            };
            lower(&mut self.min_clearance);
            lower(match here.phase {
                Phase::Travelling => &mut self.min_travelling,
                Phase::Docking => &mut self.min_docking,
            });
        }
        let keep = self.driven.last().is_none_or(|p| {
            p.state != state || (t.x_m - p.x_m).hypot(t.y_m - p.y_m) >= KEEP_EVERY_M
        });
        if keep {
            self.driven.push(DrivenPoint {
                x_m: t.x_m,
                y_m: t.y_m,
                state,
            });
        }
        self.truth = Some(*t);
    }

    pub fn vehicle(&mut self, v: &VehicleState) {
        self.vehicle = Some(*v);
    }

    /// The sequencer's last state; Idle (its start state) before its first
    /// sample.
    pub fn seq_state(&self) -> SeqState {
        self.state
            .and_then(|s| SeqState::try_from(s.state).ok())
            .unwrap_or(SeqState::Idle)
    }

    pub fn last_plan(&self) -> Option<&Plan> {
        self.plan.as_ref()
    }

    pub fn last_state(&self) -> Option<&SequencerState> {
        self.state.as_ref()
    }

    pub fn last_vehicle(&self) -> Option<&VehicleState> {
        self.vehicle.as_ref()
    }

    pub fn collisions(&self) -> u32 {
        self.collisions
    }

    /// Every pallet at the start of the run.
    pub fn pallets_start(&self) -> Vec<Pose> {
        self.first_truth.as_ref().map_or(Vec::new(), |t| {
            t.pallets().iter().map(pallet_pose).collect()
        })
    }

    /// Every pallet at the end of the run.
    pub fn pallets_final(&self) -> Vec<Pose> {
        self.truth.as_ref().map_or(Vec::new(), |t| {
            t.pallets().iter().map(pallet_pose).collect()
        })
    }

    /// The first pallet at the start of the run.
    pub fn pallet_start(&self) -> Option<Pose> {
        self.first_truth
            .as_ref()
            .and_then(|t| t.pallets().first())
            .map(pallet_pose)
    }

    /// The first pallet at the end of the run.
    pub fn pallet_final(&self) -> Option<Pose> {
        self.truth
            .as_ref()
            .and_then(|t| t.pallets().first())
            .map(pallet_pose)
    }

    /// Each task against the map: its pallet (by its place in the map's
    /// list, which is the truth's order) against its destination station.
    fn task_summaries(&self, map: &Map) -> Vec<TaskSummary> {
        let mut missed_before = 0;
        self.tasks
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let index = map.pallets.iter().position(|p| p.name == r.pallet);
                let pallets = r.pallets_at_end.or(self.truth.map(|t| t.pallets));
                let count = self.truth.map_or(0, |t| t.pallets().len());
                let pallet = index
                    .filter(|&i| i < count)
                    .zip(pallets)
                    .map(|(i, all)| all[i]);
                let station = map.station(&r.to);
                let errors = pallet.zip(station).map(|(p, s)| {
                    pallet_error(pallet_pose(&p), [s.x_m, s.y_m, s.theta_rad], p.z_m - s.z_m)
                });
                let missed = r.missed_max.saturating_sub(missed_before);
                missed_before = missed_before.max(r.missed_max);
                TaskSummary {
                    task_id: r.task_id,
                    pallet: r.pallet.clone(),
                    from: r.from.clone(),
                    to: r.to.clone(),
                    completed: (k as u32) < self.tasks_done,
                    time_s: r.end_s.map(|e| e - r.start_s),
                    pallet_final: pallet.as_ref().map(pallet_pose),
                    pallet_z_m: pallet.map(|p| p.z_m),
                    position_error_m: errors.map(|e| e.0),
                    heading_error_rad: errors.map(|e| e.1),
                    height_error_m: errors.map(|e| e.2),
                    engage_attempts: r.engage_attempts,
                    missed_engagements: missed,
                }
            })
            .collect()
    }

    /// Has the mission ended by itself (done, or failed)?
    pub fn end(&self) -> Option<End> {
        if self.done_at_s.is_some() {
            return Some(End::Completed);
        }
        if let Some(p) = self
            .plan
            .as_ref()
            .filter(|p| PlanStatus::try_from(p.status) == Ok(PlanStatus::Failed))
        {
            return Some(End::Failed(format!(
                "plan of task {}: {}",
                p.task_id,
                msg::text(&p.reason)
            )));
        }
        if let Some(s) = self
            .state
            .as_ref()
            .filter(|s| SeqState::try_from(s.state) == Ok(SeqState::Failed))
        {
            return Some(End::Failed(format!(
                "sequencer, task {} step {}: {}",
                s.task_id,
                s.step_index,
                msg::text(&s.reason)
            )));
        }
        None
    }

    pub fn summary(&self, mission: &Mission, map: &Map, run: RunInfo) -> Summary {
        let path_length_m = self.first_plans.iter().map(|f| f.path_length_m).sum();
        let lower_bound_time_s = self.first_plans.iter().map(|f| f.lower_bound_s).sum();
        let mission_time_s = self.active_since_s.zip(self.done_at_s).map(|(a, d)| d - a);
        let kinematic_bound_time_s: Option<f64> =
            self.first_plans.iter().map(|f| f.kinematic_bound_s).sum();
        let tasks = self.task_summaries(map);
        let worst = tasks
            .iter()
            .filter_map(|t| t.position_error_m.map(|e| (e, t)))
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, t)| t);
        let plan = self.plan.as_ref();
        let state = self.state.as_ref();
        Summary {
            mission: mission.name.clone(),
            completed: run.end.completed(),
            end: run.end.describe(),
            tasks_completed: plan.map_or(0, |p| p.tasks_done),
            tasks_total: plan.map_or(mission.tasks.len() as u32, |p| p.tasks_total),
            mission_time_s,
            wall_time_s: run.elapsed_s,
            path_length_m,
            driven_length_m: self.driven_m,
            lower_bound_time_s,
            time_ratio: mission_time_s.and_then(|t| ratio(t, lower_bound_time_s)),
            kinematic_bound_time_s,
            kinematic_ratio: mission_time_s
                .zip(kinematic_bound_time_s)
                .and_then(|(t, b)| ratio(t, b)),
            collisions: self.collisions,
            pallet_strikes: self.strikes,
            min_clearance_m: self.min_clearance.map(|c| c.m),
            min_clearance: self.min_clearance,
            min_clearance_travelling: self.min_travelling,
            min_clearance_docking: self.min_docking,
            pallet_start: self.pallet_start(),
            pallet_final: self.pallet_final(),
            pallet_destination: worst.map(|t| t.to.clone()),
            pallet_position_error_m: worst.and_then(|t| t.position_error_m),
            pallet_heading_error_rad: worst.and_then(|t| t.heading_error_rad),
            pallet_height_error_m: worst.and_then(|t| t.height_error_m),
            fsm_trace: self.trace.clone(),
            replans: plan.map_or(0, |p| p.replans),
            engage_attempts: tasks.iter().map(|t| t.engage_attempts).sum(),
            missed_engagements: state.map_or(0, |s| s.missed_engagements),
            tasks,
            restarts: run.restarts,
            sensors: run.sensors,
            host: run.host,
        }
    }
}

fn pallet_pose(p: &PalletTruth) -> Pose {
    [p.x_m, p.y_m, p.theta_rad]
}

/// (position, |heading|, height) error of a pallet's face pose against a
/// station's; the heading wrapped to (-pi, pi] first.
pub fn pallet_error(pallet: Pose, station: Pose, dz_m: f64) -> (f64, f64, f64) {
    let dp = (pallet[0] - station[0]).hypot(pallet[1] - station[1]);
    let dtheta = wrap(pallet[2] - station[2]).abs();
    (dp, dtheta, dz_m)
}

/// `time / lower_bound`, when the bound is a positive number.
pub fn ratio(time_s: f64, lower_bound_s: f64) -> Option<f64> {
    (lower_bound_s.is_finite() && lower_bound_s > 0.0).then(|| time_s / lower_bound_s)
}

/// The polylines of a plan's travel steps: the via points, then the goal.
fn travel_paths(p: &Plan) -> Vec<PlannedPath> {
    p.steps()
        .iter()
        .filter(|s| StepKind::try_from(s.kind) == Ok(StepKind::Travel))
        .map(|s| {
            let n = usize::from(s.via_count).min(msg::MAX_VIA_POINTS);
            let mut points: Vec<[f64; 2]> = (0..n).map(|i| [s.via_x_m[i], s.via_y_m[i]]).collect();
            let goal = [s.goal_x_m, s.goal_y_m];
            if points.last() != Some(&goal) {
                points.push(goal);
            }
            PlannedPath {
                task_id: p.task_id,
                revision: p.revision,
                points,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::msg::{MAX_STEPS, PlanStep};
    use std::f64::consts::{FRAC_PI_2, PI};

    fn plan(task_id: u32, revision: u32, status: PlanStatus, lb: f64, len: f64) -> Plan {
        let mut p = Plan {
            task_id,
            revision,
            status: status as u8,
            step_count: 1,
            tasks_total: 1,
            path_length_m: len,
            lower_bound_s: lb,
            steps: [PlanStep::default(); MAX_STEPS],
            ..Default::default()
        };
        p.steps[0].kind = StepKind::Travel as u8;
        p.steps[0].via_count = 2;
        p.steps[0].via_x_m[..2].copy_from_slice(&[0.0, 5.0]);
        p.steps[0].via_y_m[..2].copy_from_slice(&[0.0, 0.0]);
        p.steps[0].goal_x_m = 5.0;
        p.steps[0].goal_y_m = 2.0;
        p
    }

    fn seq(transitions: u64, state: SeqState, previous: SeqState, why: &str) -> SequencerState {
        let mut s = SequencerState {
            transitions,
            state: state as u8,
            previous: previous as u8,
            ..Default::default()
        };
        msg::set_text(&mut s.reason, why);
        s
    }

    fn truth(x: f64, collisions: u32, clearance: f64) -> SimTruth {
        SimTruth {
            x_m: x,
            collisions,
            clearance_m: clearance,
            ..Default::default()
        }
    }

    #[test]
    fn the_trace_drops_repeats_and_notes_a_missed_transition() {
        let mut r = Recorder::new();
        r.sequencer(&seq(0, SeqState::Idle, SeqState::Idle, ""), 0.0);
        // The periodic sample repeats the state: no new entry.
        r.sequencer(&seq(0, SeqState::Idle, SeqState::Idle, ""), 0.2);
        r.sequencer(&seq(1, SeqState::Planning, SeqState::Idle, "plan 1"), 1.0);
        // Two transitions in one go: the one in between shows as `previous`.
        r.sequencer(
            &seq(
                3,
                SeqState::CollisionAvoidance,
                SeqState::PathTracking,
                "OB",
            ),
            2.0,
        );
        let states: Vec<_> = r.trace.iter().map(|e| e.state).collect();
        assert_eq!(
            states,
            ["idle", "planning", "path-tracking", "collision-avoidance"]
        );
        // A runner that first sees the sequencer after its first transition
        // still gets the state it left.
        let mut late = Recorder::new();
        late.sequencer(&seq(1, SeqState::Planning, SeqState::Idle, "plan 1"), 1.0);
        let states: Vec<_> = late.trace.iter().map(|e| e.state).collect();
        assert_eq!(states, ["idle", "planning"]);
        assert_eq!(r.trace[1].cause, "plan 1");
        assert_eq!(r.trace[3].cause, "OB");
        let mut t = r.trace.clone();
        push_trace(
            &mut t,
            TraceEntry {
                state: "collision-avoidance",
                t_s: 3.0,
                cause: String::new(),
            },
        );
        assert_eq!(t.len(), 4);
    }

    #[test]
    fn pallet_heading_error_is_wrapped() {
        let (dp, dth, dz) = pallet_error([3.0, 4.0, PI - 0.01], [0.0, 0.0, -PI + 0.01], 0.02);
        assert!((dp - 5.0).abs() < 1e-12);
        assert!((dth - 0.02).abs() < 1e-9, "{dth}");
        assert_eq!(dz, 0.02);
        let (_, dth, _) = pallet_error([0.0, 0.0, -FRAC_PI_2], [0.0, 0.0, 3.0 * FRAC_PI_2], 0.0);
        assert!(dth < 1e-4, "{dth}");
    }

    #[test]
    fn the_second_bound_adds_acceleration_and_docking_speed() {
        // 0.8 m/s, 0.6 m/s2: 0.8^2 / 0.6 = 1.07 m to reach v and stop again.
        assert!((rest_to_rest_s(8.0, 0.8, 0.6) - (10.0 + 0.8 / 0.6)).abs() < 1e-12);
        assert!((rest_to_rest_s(0.6, 0.8, 0.6) - 2.0).abs() < 1e-12);
        assert_eq!(rest_to_rest_s(0.0, 0.8, 0.6), 0.0);
        let mut p = plan(1, 1, PlanStatus::Active, 0.0, 0.0);
        p.step_count = 3;
        p.steps[0].length_m = 8.0;
        p.steps[1].kind = StepKind::Engage as u8;
        p.steps[1].length_m = 2.4;
        p.steps[2].kind = StepKind::Lift as u8;
        p.path_length_m = 10.4;
        // The plan's own bound: 10.4 m at 0.8 m/s and 4 s of fork travel.
        p.lower_bound_s = 13.0 + 4.0;
        let l = Limits {
            v_max_mps: 0.8,
            v_dock_mps: 0.4,
            accel_mps2: 0.6,
        };
        let want = 4.0 + (10.0 + 0.8 / 0.6) + (6.0 + 0.4 / 0.6);
        assert!((kinematic_bound_s(&p, &l).unwrap() - want).abs() < 1e-9);
        assert!(kinematic_bound_s(&p, &l).unwrap() > p.lower_bound_s);
    }

    #[test]
    fn time_ratio_needs_a_positive_bound() {
        assert_eq!(ratio(150.0, 100.0), Some(1.5));
        assert_eq!(ratio(150.0, 0.0), None);
        assert_eq!(ratio(150.0, f64::NAN), None);
    }

    #[test]
    fn first_plan_per_task_counts_and_done_ends_the_mission() {
        let mut r = Recorder::new();
        r.plan(&plan(0, 0, PlanStatus::Idle, 0.0, 0.0), 0.5);
        assert_eq!(r.end(), None);
        r.plan(&plan(1, 1, PlanStatus::Active, 100.0, 60.0), 2.0);
        // A replan: a new revision is drawn but does not change the bound.
        r.plan(&plan(1, 2, PlanStatus::Active, 130.0, 80.0), 40.0);
        r.plan(&plan(1, 2, PlanStatus::Active, 130.0, 80.0), 41.0);
        assert_eq!(r.paths.len(), 2);
        assert_eq!(r.paths[0].points, [[0.0, 0.0], [5.0, 0.0], [5.0, 2.0]]);
        let mut done = plan(1, 2, PlanStatus::Done, 130.0, 80.0);
        done.tasks_done = 1;
        done.replans = 1;
        r.plan(&done, 152.0);
        assert_eq!(r.end(), Some(End::Completed));
        let s = r.summary(&mission(), &map(), run(End::Completed));
        assert_eq!(s.path_length_m, 60.0);
        assert_eq!(s.lower_bound_time_s, 100.0);
        assert_eq!(s.mission_time_s, Some(150.0));
        assert_eq!(s.time_ratio, Some(1.5));
        assert_eq!((s.tasks_completed, s.tasks_total, s.replans), (1, 1, 1));
        assert!(s.completed);
    }

    #[test]
    fn failures_end_the_mission_with_their_reason() {
        let mut r = Recorder::new();
        r.sequencer(
            &seq(5, SeqState::Failed, SeqState::Engaging, "missed twice"),
            9.0,
        );
        assert!(matches!(r.end(), Some(End::Failed(why)) if why.contains("missed twice")));
        let mut r = Recorder::new();
        let mut p = plan(1, 3, PlanStatus::Failed, 1.0, 1.0);
        msg::set_text(&mut p.reason, "replan failed: no route");
        r.plan(&p, 3.0);
        assert!(matches!(r.end(), Some(End::Failed(why)) if why.contains("no route")));
    }

    #[test]
    fn truth_gives_length_collisions_and_clearance() {
        let mut r = Recorder::new();
        r.truth(&truth(0.0, 2, 1.0));
        r.truth(&truth(1.0, 2, 0.4));
        r.truth(&truth(2.5, 3, 0.6));
        // The simulator restarts: back at the start, counters from zero.
        r.truth(&truth(-20.0, 0, 2.0));
        r.truth(&truth(-19.0, 1, 2.0));
        let s = r.summary(&mission(), &map(), run(End::Interrupted));
        assert!((s.driven_length_m - 3.5).abs() < 1e-12);
        assert_eq!(s.collisions, 2);
        assert_eq!(s.min_clearance_m, Some(0.4));
        assert!(!s.completed);
        assert_eq!(s.mission_time_s, None);
        // No task ran: no pallet is measured against anything.
        assert_eq!(s.pallet_position_error_m, None);
        assert!(s.tasks.is_empty());
        let c = s.min_clearance.unwrap();
        assert_eq!(
            (c.m, c.x_m, c.state, c.phase),
            (0.4, 1.0, "idle", Phase::Travelling)
        );
    }

    fn task_plan(task_id: u32, pallet: &str, from: &str, to: &str, done: u32) -> Plan {
        let mut p = plan(task_id, 1, PlanStatus::Active, 10.0, 8.0);
        p.tasks_total = 2;
        p.tasks_done = done;
        p.pallet = msg::name(pallet);
        p.from = msg::name(from);
        p.to = msg::name(to);
        p
    }

    fn pallets(at: &[(f64, f64, f64, f64)]) -> SimTruth {
        let mut t = truth(0.0, 0, 1.0);
        t.pallet_count = at.len() as u32;
        for (slot, &(x, y, th, z)) in t.pallets.iter_mut().zip(at) {
            *slot = PalletTruth {
                x_m: x,
                y_m: y,
                theta_rad: th,
                z_m: z,
                ..Default::default()
            };
        }
        t
    }

    /// Before: the summary measured the map's first pallet against the last
    /// task's destination ("22.161 m off station `outbound`" for a pallet
    /// that was placed well) and took the engagements of the last task for
    /// the mission's (the sequencer counts them per task). After: each task
    /// its own pallet against its own destination, its own engagements and
    /// time; the mission's engagements their sum.
    #[test]
    fn each_task_is_summarised_with_its_own_pallet_and_destination() {
        let mut r = Recorder::new();
        // P1 (first in the map) a -> drop; P2 drop2 -> a after it.
        r.truth(&pallets(&[(9.0, 3.0, 0.0, 0.0), (4.0, 5.0, 0.0, 0.8)]));
        r.plan(&task_plan(1, "P1", "a", "drop", 0), 1.0);
        let mut s1 = seq(1, SeqState::Engaging, SeqState::Measuring, "");
        s1.task_id = 1;
        s1.engage_attempts = 1;
        r.sequencer(&s1, 5.0);
        // P1 placed on `drop` 3 mm and 0.002 rad off, 0.4 m up.
        r.truth(&pallets(&[(3.003, 4.0, 1.5728, 0.4), (4.0, 5.0, 0.0, 0.8)]));
        r.plan(&task_plan(2, "P2", "drop2", "a", 1), 50.0);
        let mut s2 = seq(2, SeqState::Engaging, SeqState::Measuring, "");
        s2.task_id = 2;
        s2.engage_attempts = 2;
        s2.missed_engagements = 1;
        r.sequencer(&s2, 60.0);
        r.truth(&pallets(&[
            (3.003, 4.0, 1.5728, 0.4),
            (9.0, 3.01, 0.0, 0.0),
        ]));
        let mut done = task_plan(2, "P2", "drop2", "a", 2);
        done.status = PlanStatus::Done as u8;
        r.plan(&done, 130.0);
        let s = r.summary(&mission(), &map(), run(End::Completed));
        assert_eq!(s.tasks.len(), 2);
        let (t1, t2) = (&s.tasks[0], &s.tasks[1]);
        assert_eq!((t1.pallet.as_str(), t1.to.as_str()), ("P1", "drop"));
        assert!(
            (t1.position_error_m.unwrap() - 0.003).abs() < 1e-9,
            "{t1:?}"
        );
        assert!(
            (t1.heading_error_rad.unwrap() - 0.002).abs() < 1e-3,
            "{t1:?}"
        );
        assert!(t1.height_error_m.unwrap().abs() < 1e-9, "{t1:?}");
        assert_eq!((t1.engage_attempts, t1.missed_engagements), (1, 0));
        assert_eq!(t1.time_s, Some(49.0));
        assert_eq!((t2.pallet.as_str(), t2.to.as_str()), ("P2", "a"));
        assert!((t2.position_error_m.unwrap() - 0.01).abs() < 1e-9, "{t2:?}");
        assert_eq!((t2.engage_attempts, t2.missed_engagements), (2, 1));
        assert_eq!(t2.time_s, Some(80.0));
        assert!(t1.completed && t2.completed);
        // The mission's: every engagement, and its worst pallet.
        assert_eq!((s.engage_attempts, s.missed_engagements), (3, 1));
        assert_eq!(s.pallet_destination.as_deref(), Some("a"));
        assert!((s.pallet_position_error_m.unwrap() - 0.01).abs() < 1e-9);
    }

    #[test]
    fn the_closest_approach_says_where_and_whether_travelling_or_docking() {
        let mut r = Recorder::new();
        let mut s = seq(1, SeqState::PathTracking, SeqState::Idle, "");
        r.sequencer(&s, 0.0);
        let mut t = truth(2.0, 0, 0.30);
        t.y_m = 1.5;
        r.truth(&t);
        r.truth(&truth(3.0, 0, 0.25));
        s.transitions = 2;
        s.state = SeqState::Engaging as u8;
        r.sequencer(&s, 1.0);
        r.truth(&truth(4.0, 0, 0.01));
        r.truth(&truth(4.1, 0, 0.02));
        let sum = r.summary(&mission(), &map(), run(End::Interrupted));
        let c = sum.min_clearance.unwrap();
        assert_eq!(
            (c.m, c.x_m, c.state, c.phase),
            (0.01, 4.0, "engaging", Phase::Docking)
        );
        let c = sum.min_clearance_travelling.unwrap();
        assert_eq!((c.m, c.x_m, c.state), (0.25, 3.0, "path-tracking"));
        assert_eq!(sum.min_clearance_docking.unwrap().m, 0.01);
        assert_eq!(sum.min_clearance_m, Some(0.01));
    }

    fn mission() -> Mission {
        toml_mission("name = \"t\"\n[[task]]\npallet = \"P1\"\nfrom = \"a\"\nto = \"drop\"\n")
    }

    fn toml_mission(text: &str) -> Mission {
        let src = shared::config::Source::from_text(std::path::Path::new("m.toml"), text);
        src.parse(&[]).unwrap()
    }

    fn map() -> Map {
        let text = r#"
name = "t"
start = { name = "home", x_m = 1.0, y_m = 1.0, theta_rad = 0.0 }
walls = [{ name = "box", points = [[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]] }]
via_points = [{ name = "v1", x_m = 1.0, y_m = 1.0 }, { name = "v2", x_m = 8.0, y_m = 1.0 }]
edges = [["v1", "v2"]]
stations = [
  { name = "a", x_m = 9.0, y_m = 3.0, theta_rad = 0.0 },
  { name = "drop", x_m = 3.0, y_m = 4.0, theta_rad = 1.5708, z_m = 0.4 },
  { name = "drop2", x_m = 4.0, y_m = 5.0, theta_rad = 0.0, z_m = 0.8 },
]
pallets = [
  { name = "P1", station = "a", tag_id = 1 },
  { name = "P2", station = "drop2", tag_id = 2 },
]
"#;
        let src = shared::config::Source::from_text(std::path::Path::new("t.toml"), text);
        src.parse(&[]).unwrap()
    }

    fn run(end: End) -> RunInfo {
        RunInfo {
            end,
            elapsed_s: 200.0,
            restarts: Vec::new(),
            sensors: SensorPeriods {
                nav200_poll_ms: 100,
                camera_rate_hz: 2.0,
                lrf_scan_skip: 0,
            },
            host: Host {
                nproc: 2,
                loadavg_start: [0.0; 3],
                loadavg_end: [0.0; 3],
            },
        }
    }
}
