//! The action process: the imperative shell around [`control`](crate::control).
//!
//! Every control period (control.rate_hz, a WaitSet interval) it takes the
//! newest resource/pose, resource/scan and resource/vehicle samples, hands
//! them to [`ActionCore`] and publishes the command on
//! reflexive/motor_command, stamped with the newest input it used.
//!
//! Safety decisions (DESIGN.md section 3):
//! * No pose fix within control.pose_deadline_ms, an invalid fix, or no
//!   action command: zero speed. A stale pose is never dead-reckoned past
//!   its deadline, however good the odometry looks.
//! * Collision avoidance with no scan within control.scan_deadline_ms: zero
//!   speed (it would be blind).
//! * Between fixes the pose is propagated with the PLC's measured speed and
//!   steering angle through (1)-(3).
//!
//! Latency: a new pose is acted on when it arrives, not at the next period
//! (the WaitSet also wakes on resource/pose); the step then uses the time
//! since the previous step, so the limits hold whatever the step rate.
//!
//! [`run`] takes its commands from sequencer/action_command (a new seq
//! replaces the running action at once) and reports on action/status;
//! [`run_with`] runs one fixed command.

use crate::control::{
    CollisionAvoidance, Command, ConfigurationControl, ControlParams, Direction, Obstacle,
    ObstacleMemory, Path, PathTracker, Pose2, PoseEstimator,
};
use anyhow::Context;
use iceoryx2::prelude::*;
use shared::config::VehicleConfig;
use shared::ipc::{Domain, Mesh};
use shared::msg::{CommandMode, MotorCommand, Pose, Scan, VehicleState};
use shared::topics;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// What the sequencer asks the action layer to do (the content the proposed
/// sequencer/action_command message will carry).
#[derive(Debug, Clone, PartialEq)]
pub enum ActionGoal {
    Idle,
    Configuration {
        goal: Pose2,
        direction: Option<Direction>,
    },
    Path {
        points: Vec<(f64, f64)>,
        direction: Direction,
    },
    Avoid {
        goal: Pose2,
    },
    /// Stand still and bring the fork to `height_m`.
    Fork {
        height_m: f64,
    },
    /// Turn nearly on the spot to `heading`.
    Turn {
        heading: f64,
    },
}

/// How an action is run besides its goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionLimits {
    /// Speed limit (None: the vehicle's).
    pub v_max_mps: Option<f64>,
    /// Fork set-point (None: hold the fork where it is when the action starts).
    pub fork_m: Option<f64>,
}

impl ActionLimits {
    pub const NONE: Self = Self {
        v_max_mps: None,
        fork_m: None,
    };
}

enum Active {
    Idle,
    Fork(f64),
    Turn(crate::control::turn::Turn),
    Config(ConfigurationControl),
    Path(PathTracker),
    Avoid(CollisionAvoidance),
}

/// What one tick decided, besides the command (the content of the proposed
/// action/status message).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickStatus {
    /// Goal (configuration), end of path (path) or via point (avoid) reached.
    pub reached: bool,
    pub next_via: u32,
    /// Obstacle on the way to the next via point (the OB event).
    pub ob: bool,
    /// Avoidance found a local minimum (its descent stalled).
    pub blocked: bool,
    /// Eq. (16), avoid only (NaN otherwise).
    pub v_value: f64,
    pub distance_m: f64,
    pub stale_pose: bool,
    pub stale_scan: bool,
}

/// The decisions of the action process, as a pure function of the samples
/// it is given and the time.
pub struct ActionCore {
    /// The vehicle's parameters, and those of the running action (its speed limit).
    base: ControlParams,
    params: ControlParams,
    fork_tolerance_m: f64,
    /// While turning on the spot the body sweeps a circle of this radius
    /// about O_b: nothing the laser sees or remembers may be inside it.
    sweep_m: f64,
    /// The fork set-point of the running action (None: latch the measured
    /// height at the next step).
    fork_m: Option<f64>,
    pose_deadline_ns: u64,
    scan_deadline_ns: u64,
    estimator: PoseEstimator,
    /// Stamp of the last valid fix.
    fix_stamp_ns: u64,
    /// When the estimate was last propagated.
    predicted_ns: u64,
    vehicle: Option<VehicleState>,
    scan_stamp_ns: u64,
    obstacles: Vec<Obstacle>,
    memory: ObstacleMemory,
    scan_points: Vec<(f64, f64)>,
    active: Active,
    seq: u64,
    /// When the previous step ran (its dt is the time since).
    last_tick_ns: u64,
    /// What the next step is computed on the arrival of.
    trigger: (u8, u64),
}

impl ActionCore {
    pub fn new(cfg: &VehicleConfig) -> anyhow::Result<Self> {
        let params = ControlParams::from_config(cfg)?;
        Ok(Self {
            estimator: PoseEstimator::new(params.fix_gain),
            base: params.clone(),
            params,
            fork_tolerance_m: cfg.mission.fork_tolerance_m,
            sweep_m: crate::control::turn::sweep_radius(cfg),
            fork_m: None,
            pose_deadline_ns: cfg.control.pose_deadline_ms * 1_000_000,
            scan_deadline_ns: cfg.control.scan_deadline_ms * 1_000_000,
            fix_stamp_ns: 0,
            predicted_ns: 0,
            vehicle: None,
            scan_stamp_ns: 0,
            obstacles: Vec::new(),
            memory: ObstacleMemory::new(crate::offline::OBSTACLE_MEMORY_S),
            scan_points: Vec::new(),
            active: Active::Idle,
            seq: 0,
            last_tick_ns: 0,
            trigger: (shared::msg::source_kind::TICK, 0),
        })
    }

    pub fn params(&self) -> &ControlParams {
        &self.params
    }

    /// A new command from the sequencer.
    pub fn command(&mut self, goal: &ActionGoal) -> anyhow::Result<()> {
        self.command_with(goal, ActionLimits::NONE)
    }

    /// A new command with its speed limit and fork set-point. A command the
    /// laws cannot run (a speed limit below control.v_min_mps, a path that is
    /// not one) is refused with the reason and changes nothing.
    pub fn command_with(&mut self, goal: &ActionGoal, limits: ActionLimits) -> anyhow::Result<()> {
        let mut params = self.base.clone();
        if let Some(v) = limits.v_max_mps.filter(|v| v.is_finite() && *v > 0.0) {
            // The laws keep a moving vehicle at v_min or above: a cap below it
            // has no speed that obeys both (the clamps of the turn and of
            // collision avoidance panicked on it).
            anyhow::ensure!(
                v >= self.base.v_min_mps,
                "speed limit {v} m/s is below control.v_min_mps = {} m/s",
                self.base.v_min_mps
            );
            params.v_max_mps = v.min(self.base.v_max_mps);
        }
        let mut fork_m = limits.fork_m.filter(|f| f.is_finite());
        let active = match goal {
            ActionGoal::Idle => Active::Idle,
            ActionGoal::Fork { height_m } => {
                fork_m = Some(*height_m);
                Active::Fork(*height_m)
            }
            ActionGoal::Turn { heading } => Active::Turn(crate::control::turn::Turn::new(*heading)),
            ActionGoal::Configuration { goal, direction } => {
                Active::Config(ConfigurationControl::new(*goal, *direction))
            }
            ActionGoal::Path { points, direction } => {
                Active::Path(PathTracker::new(Path::new(points)?, *direction))
            }
            ActionGoal::Avoid { goal } => Active::Avoid(CollisionAvoidance::new(*goal)),
        };
        (self.params, self.fork_m, self.active) = (params, fork_m, active);
        Ok(())
    }

    fn propagate(&mut self, now_ns: u64) {
        if let (true, Some(v)) = (
            now_ns > self.predicted_ns && self.predicted_ns != 0,
            self.vehicle,
        ) {
            let dt = (now_ns - self.predicted_ns) as f64 * 1e-9;
            self.estimator
                .predict(v.speed_mps, v.steer_rad, dt, self.params.wheelbase_m);
        }
        self.predicted_ns = self.predicted_ns.max(now_ns);
    }

    pub fn on_vehicle(&mut self, v: VehicleState) {
        self.propagate(v.stamp_ns);
        self.vehicle = Some(v);
    }

    pub fn on_pose(&mut self, p: Pose) {
        if !p.valid || p.stamp_ns == 0 {
            return;
        }
        self.propagate(p.stamp_ns);
        self.estimator.fix(Pose2::new(p.x_m, p.y_m, p.theta_rad));
        self.fix_stamp_ns = p.stamp_ns;
        if self.predicted_ns == 0 {
            self.predicted_ns = p.stamp_ns;
        }
    }

    pub fn on_scan(&mut self, s: &Scan) {
        if !s.is_valid() {
            return;
        }
        let Some(pose) = self.estimator.pose() else {
            return;
        };
        self.scan_stamp_ns = s.stamp_ns;
        let pts = crate::control::scan_to_points(s, pose, &self.params.obstacles);
        self.scan_points = pts.iter().map(|p| (p.x_m, p.y_m)).collect();
        let seen = crate::control::obstacles_from_points(&pts, pose, &self.params.obstacles);
        self.obstacles = self.memory.update(
            &seen,
            pose,
            s.stamp_ns as f64 * 1e-9,
            &self.params.obstacles,
        );
    }

    /// One control period at `now_ns`.
    pub fn tick(&mut self, now_ns: u64) -> (MotorCommand, TickStatus) {
        self.propagate(now_ns);
        let p = &self.params;
        // The time since the previous step, within (0, 2 periods]: a step on a
        // pose's arrival comes between periodic ones.
        let dt = match self.last_tick_ns {
            0 => p.period_s,
            last => ((now_ns.saturating_sub(last)) as f64 * 1e-9).clamp(1e-4, 2.0 * p.period_s),
        };
        self.last_tick_ns = now_ns;
        let pose_age = shared::clock::age_ns(self.fix_stamp_ns, now_ns);
        let scan_age = shared::clock::age_ns(self.scan_stamp_ns, now_ns);
        let mut st = TickStatus {
            v_value: f64::NAN,
            distance_m: f64::NAN,
            stale_pose: pose_age > self.pose_deadline_ns,
            stale_scan: scan_age > self.scan_deadline_ns,
            ..Default::default()
        };
        let pose = if st.stale_pose {
            None
        } else {
            self.estimator.pose()
        };
        let steer = self.vehicle.map(|v| v.steer_rad);
        let mut source = self
            .fix_stamp_ns
            .max(self.vehicle.map_or(0, |v| v.stamp_ns));
        let fork_now = self.vehicle.map(|v| v.fork_m);
        if self.fork_m.is_none() {
            self.fork_m = fork_now;
        }
        let (cmd, mode) = match (&mut self.active, pose) {
            (Active::Idle, _) => (Command::ZERO, CommandMode::Idle),
            (Active::Fork(h), _) => {
                let err = fork_now.map_or(f64::INFINITY, |f| (f - *h).abs());
                st.reached = err <= self.fork_tolerance_m;
                st.distance_m = err;
                (Command::ZERO, CommandMode::Auto)
            }
            (Active::Turn(t), Some(pose)) => {
                let r = self.sweep_m;
                let inside = |x: f64, y: f64, rad: f64| (x - pose.x).hypot(y - pose.y) - rad < r;
                let blocked = self.obstacles.iter().any(|o| inside(o.x_m, o.y_m, o.r_m))
                    || self.scan_points.iter().any(|&(x, y)| inside(x, y, 0.0));
                let o = t.step(p, pose, steer, dt);
                st.reached = o.reached;
                st.distance_m = o.error_rad.abs();
                if blocked && !o.reached {
                    // Not here: the rear would swing into it.
                    st.blocked = true;
                    (t.limiter_mut().stop(p, dt), CommandMode::Auto)
                } else {
                    (o.command, CommandMode::Auto)
                }
            }
            (Active::Config(c), Some(pose)) => {
                let o = c.step(p, pose, steer, dt);
                st.reached = o.reached;
                st.distance_m = o.position_error_m;
                (o.command, CommandMode::Auto)
            }
            (Active::Path(t), Some(pose)) => {
                let o = t.step(p, pose, steer, dt);
                st.reached = o.done;
                st.next_via = o.next_via as u32;
                let next = t.path().points()[o.next_via.min(t.path().points().len() - 1)];
                st.distance_m = (next.0 - pose.x).hypot(next.1 - pose.y);
                let hw = p.width_m / 2.0 + p.ob_margin_m;
                st.ob = crate::control::obstacle_on_the_way(
                    pose,
                    next,
                    self.scan_points.iter().copied(),
                    hw,
                );
                (o.command, CommandMode::Auto)
            }
            (Active::Avoid(a), Some(pose)) if !st.stale_scan => {
                source = source.max(self.scan_stamp_ns);
                let o = a.step(p, pose, steer, &self.obstacles, dt);
                st.reached = o.reached;
                st.blocked = o.blocked;
                st.v_value = o.v_value.unwrap_or(f64::NAN);
                st.distance_m = o.distance_m;
                let g = a.goal();
                let hw = p.width_m / 2.0 + p.ob_margin_m;
                st.ob = crate::control::obstacle_on_the_way(
                    pose,
                    (g.x, g.y),
                    self.scan_points.iter().copied(),
                    hw,
                );
                (o.command, CommandMode::Auto)
            }
            // Stale pose, or blind while avoiding: stop, and let the law start
            // from standstill when data flows again.
            (active, _) => {
                match active {
                    Active::Config(c) => c.limiter_mut().reset(Command::ZERO),
                    Active::Turn(t) => t.limiter_mut().reset(Command::ZERO),
                    Active::Avoid(a) => a.limiter_mut().reset(Command::ZERO),
                    _ => {}
                }
                (Command::ZERO, CommandMode::Auto)
            }
        };
        self.seq += 1;
        let cmd = if cmd.is_finite() { cmd } else { Command::ZERO };
        let msg = MotorCommand {
            stamp_ns: now_ns,
            source_stamp_ns: source,
            seq: self.seq,
            v_mps: cmd.v_mps,
            steer_rad: cmd.steer_rad,
            fork_m: self.fork_m.unwrap_or(0.0),
            mode: mode as u8,
            fault_reset: false,
            source_kind: self.trigger.0,
            source_received_ns: self.trigger.1,
        };
        self.trigger = (shared::msg::source_kind::TICK, 0);
        (msg, st)
    }

    /// The next step is computed on the arrival of this input, received at
    /// `received_ns` (for the per-hop latency figures).
    pub fn triggered_by(&mut self, kind: u8, received_ns: u64) {
        self.trigger = (kind, received_ns);
    }
}

/// The goal an action command asks for.
pub fn goal_of(c: &shared::msg::ActionCommand) -> anyhow::Result<ActionGoal> {
    use shared::msg::{ActionMode, direction};
    let goal = Pose2::new(c.goal_x_m, c.goal_y_m, c.goal_theta_rad);
    let dir = match c.direction {
        direction::FORWARD => Some(Direction::Forward),
        direction::BACKWARD => Some(Direction::Backward),
        _ => None,
    };
    Ok(match ActionMode::from_u8(c.mode) {
        ActionMode::Idle => ActionGoal::Idle,
        ActionMode::Configuration => ActionGoal::Configuration {
            goal,
            direction: dir,
        },
        ActionMode::Path => {
            let n = usize::from(c.via_count).min(shared::msg::MAX_VIA_POINTS);
            anyhow::ensure!(n >= 2, "a path needs two via points or more, got {n}");
            let points = (0..n).map(|i| (c.via_x_m[i], c.via_y_m[i])).collect();
            ActionGoal::Path {
                points,
                direction: dir.unwrap_or(Direction::Forward),
            }
        }
        ActionMode::Avoid => ActionGoal::Avoid { goal },
        ActionMode::Fork => {
            anyhow::ensure!(c.fork_m.is_finite(), "a fork action needs a height");
            ActionGoal::Fork { height_m: c.fork_m }
        }
        ActionMode::Turn => ActionGoal::Turn {
            heading: c.goal_theta_rad,
        },
    })
}

/// The speed limit and fork set-point an action command asks for.
pub fn limits_of(c: &shared::msg::ActionCommand) -> ActionLimits {
    ActionLimits {
        v_max_mps: (c.v_max_mps > 0.0).then_some(c.v_max_mps),
        fork_m: c.fork_m.is_finite().then_some(c.fork_m),
    }
}

/// The action process: commands from sequencer/action_command, status on
/// action/status.
pub fn run(cfg: &VehicleConfig, domain: &Domain) -> anyhow::Result<()> {
    run_loop(cfg, domain, None, &AtomicBool::new(false))
}

/// The action process running one fixed command.
pub fn run_with(cfg: &VehicleConfig, domain: &Domain, goal: &ActionGoal) -> anyhow::Result<()> {
    run_until(cfg, domain, goal, &AtomicBool::new(false))
}

/// [`run_with`] that also returns when `stop` is set (tests, embedding).
pub fn run_until(
    cfg: &VehicleConfig,
    domain: &Domain,
    goal: &ActionGoal,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    run_loop(cfg, domain, Some(goal), stop)
}

fn run_loop(
    cfg: &VehicleConfig,
    domain: &Domain,
    fixed: Option<&ActionGoal>,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    use shared::msg::{ActionMode, ActionStatus, source_kind};
    let mesh = Mesh::open("action", domain)?;
    let pose_sub = mesh.subscriber(topics::POSE)?;
    let scan_sub = mesh.subscriber(topics::SCAN)?;
    let vehicle_sub = mesh.subscriber(topics::VEHICLE)?;
    let command_sub = mesh.subscriber(topics::ACTION_COMMAND)?;
    let commands = mesh.publisher(topics::MOTOR_COMMAND)?;
    let status = mesh.publisher(topics::ACTION_STATUS)?;
    let mut core = ActionCore::new(cfg)?;
    if let Some(goal) = fixed {
        core.command(goal)?;
    }
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
    let period = Duration::from_secs_f64(core.params().period_s);
    let tick = waitset
        .attach_interval(period)
        .map_err(|e| anyhow::anyhow!("waitset interval: {e:?}"))?;
    let on_pose = waitset
        .attach_notification(pose_sub.listener())
        .map_err(|e| anyhow::anyhow!("waitset pose: {e:?}"))?;
    let mut error: Option<anyhow::Error> = None;
    let (mut running, mut status_seq) = (shared::msg::ActionCommand::default(), 0u64);
    // The last command refused (logged once, not again when republished).
    let (mut refused_seq, mut refused) = (0u64, 0u64);
    let mut last_step = 0u64;
    let now_ns_since = |t: u64| shared::clock::now_ns().saturating_sub(t);
    let on_event = |id: WaitSetAttachmentId<ipc::Service>| {
        let pose_event = id.has_event_from(&on_pose);
        if !(pose_event || id.has_event_from(&tick)) {
            return CallbackProgression::Continue;
        }
        // A periodic step right after a step on a pose's arrival adds nothing:
        // skip it, so steps stay about a period apart.
        if !pose_event && now_ns_since(last_step) < period.as_nanos() as u64 / 2 {
            if !mesh.running() {
                return CallbackProgression::Stop;
            }
            return CallbackProgression::Continue;
        }
        if stop.load(Ordering::Relaxed) || !mesh.running() {
            return CallbackProgression::Stop;
        }
        let mut step = || -> anyhow::Result<()> {
            if fixed.is_none()
                && let Some(c) = command_sub.latest()?
                && c.seq != running.seq
                && c.seq != refused_seq
            {
                // A command that cannot be run is refused, never a crash: the
                // topic keeps it (history 1) for the next action process, so
                // a crash would be a crash loop. The vehicle stands.
                match goal_of(&c).and_then(|goal| core.command_with(&goal, limits_of(&c))) {
                    Ok(()) => {
                        tracing::info!(
                            "action command {}: {:?}",
                            c.seq,
                            ActionMode::from_u8(c.mode)
                        );
                        running = c;
                    }
                    Err(e) => {
                        refused_seq = c.seq;
                        refused += 1;
                        tracing::warn!(
                            "action command {} refused ({refused} so far): {e:#}; standing",
                            c.seq
                        );
                        core.command(&ActionGoal::Idle)?;
                    }
                }
            }
            // Order: odometry, then the fix, then the scan (placed with the
            // freshest pose).
            if let Some(v) = vehicle_sub.latest()? {
                core.on_vehicle(v);
            }
            if let Some(p) = pose_sub.latest()? {
                core.on_pose(p);
                if pose_event {
                    core.triggered_by(source_kind::POSE, shared::clock::now_ns());
                }
            }
            if let Some(s) = scan_sub.latest()? {
                core.on_scan(&s);
            }
            for s in [
                pose_sub.listener(),
                scan_sub.listener(),
                vehicle_sub.listener(),
                command_sub.listener(),
            ] {
                let _ = s.try_wait(|_| {});
            }
            let now = shared::clock::now_ns();
            last_step = now;
            let (msg, st) = core.tick(now);
            commands.publish(msg)?;
            status_seq += 1;
            status.publish(ActionStatus {
                stamp_ns: now,
                seq: status_seq,
                command_seq: running.seq,
                step_id: running.step_id,
                mode: running.mode,
                reached: st.reached,
                vp: st.reached && ActionMode::from_u8(running.mode) == ActionMode::Avoid,
                fvp: st.reached && ActionMode::from_u8(running.mode) == ActionMode::Path,
                ob: st.ob,
                blocked: st.blocked,
                stale_pose: st.stale_pose,
                stale_scan: st.stale_scan,
                next_via: st.next_via.min(u32::from(u16::MAX)) as u16,
                v_value: st.v_value,
                distance_m: st.distance_m,
            })?;
            Ok(())
        };
        match step() {
            Ok(()) => CallbackProgression::Continue,
            Err(e) => {
                error = Some(e);
                CallbackProgression::Stop
            }
        }
    };
    waitset
        .wait_and_process(on_event)
        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))
        .context("action loop")?;
    match error {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testutil::vehicle_config;

    fn pose(stamp_ns: u64, x: f64, y: f64, th: f64) -> Pose {
        Pose {
            stamp_ns,
            seq: 1,
            x_m: x,
            y_m: y,
            theta_rad: th,
            quality: 100,
            reflectors: 4,
            valid: true,
            dropped_frames: 0,
        }
    }

    #[test]
    fn no_command_no_pose_or_stale_pose_give_zero() {
        let cfg = vehicle_config();
        let mut core = ActionCore::new(&cfg).unwrap();
        let (m, _) = core.tick(1_000_000_000);
        assert_eq!((m.v_mps, m.mode), (0.0, CommandMode::Idle as u8));
        core.command(&ActionGoal::Configuration {
            goal: Pose2::new(5.0, 0.0, 0.0),
            direction: None,
        })
        .unwrap();
        let (m, st) = core.tick(1_000_000_000);
        assert!(st.stale_pose && m.v_mps == 0.0);
        let t0 = 2_000_000_000;
        core.on_pose(pose(t0, 0.0, 0.0, 0.0));
        let mut moving = false;
        for k in 1..5 {
            let (m, st) = core.tick(t0 + k * 50_000_000);
            assert!(!st.stale_pose);
            assert_eq!(m.source_stamp_ns, t0);
            moving |= m.v_mps > 0.0;
        }
        assert!(moving);
        // Past the deadline without a new fix: zero at once.
        let late = t0 + (cfg.control.pose_deadline_ms + 1) * 1_000_000;
        let (m, st) = core.tick(late);
        assert!(st.stale_pose && m.v_mps == 0.0, "{m:?}");
        // An invalid fix does not refresh it.
        let mut bad = pose(late, 0.0, 0.0, 0.0);
        bad.valid = false;
        core.on_pose(bad);
        assert_eq!(core.tick(late + 1).0.v_mps, 0.0);
    }

    /// Hole 9 (issue 11), the poison pill. Before: an action command whose
    /// speed limit (0.01 m/s) is below control.v_min_mps (0.05) was taken,
    /// the next step's clamp in the turn (and in collision avoidance)
    /// panicked, and the command, kept by the topic's history, was handed to
    /// every restarted action process: a crash loop. After: `command_with`
    /// refuses it and keeps the running action; the process loop logs it,
    /// counts it and stands (the e2e test tests/malformed.rs runs it live).
    #[test]
    fn a_speed_limit_below_v_min_is_refused_and_changes_nothing() {
        let cfg = vehicle_config();
        let mut core = ActionCore::new(&cfg).unwrap();
        let t0 = 1_000_000_000;
        core.on_pose(pose(t0, 0.0, 0.0, 0.0));
        let goal = ActionGoal::Configuration {
            goal: Pose2::new(5.0, 0.0, 0.0),
            direction: None,
        };
        core.command(&goal).unwrap();
        for mode in [
            shared::msg::ActionMode::Turn,
            shared::msg::ActionMode::Avoid,
        ] {
            let c = shared::msg::ActionCommand {
                seq: 7,
                mode: mode as u8,
                goal_x_m: 1.0,
                goal_theta_rad: 3.0,
                v_max_mps: 0.01,
                ..Default::default()
            };
            let e = goal_of(&c)
                .and_then(|g| core.command_with(&g, limits_of(&c)))
                .unwrap_err();
            assert!(e.to_string().contains("below control.v_min_mps"), "{e}");
        }
        let (m, _) = core.tick(t0 + 50_000_000);
        assert!(m.v_mps > 0.0, "the configuration goal still runs: {m:?}");
        assert_eq!(core.params().v_max_mps, cfg.limits.v_max_mps);
    }

    #[test]
    fn avoidance_without_a_scan_stops() {
        let cfg = vehicle_config();
        let mut core = ActionCore::new(&cfg).unwrap();
        core.command(&ActionGoal::Avoid {
            goal: Pose2::new(5.0, 0.0, 0.0),
        })
        .unwrap();
        let t0 = 1_000_000_000;
        core.on_pose(pose(t0, 0.0, 0.0, 0.0));
        let (m, st) = core.tick(t0 + 10_000_000);
        assert!(st.stale_scan && m.v_mps == 0.0);
        let mut scan = Scan::zeroed();
        scan.stamp_ns = t0;
        scan.flags = shared::msg::scan_flags::VALID;
        core.on_scan(&scan);
        let mut moved = false;
        for k in 1..6 {
            let (m, st) = core.tick(t0 + k * 50_000_000);
            assert!(!st.stale_scan);
            moved |= m.v_mps > 0.0;
        }
        assert!(moved);
    }

    #[test]
    fn odometry_propagates_between_fixes() {
        let cfg = vehicle_config();
        let mut core = ActionCore::new(&cfg).unwrap();
        let t0 = 1_000_000_000;
        core.on_pose(pose(t0, 1.0, 2.0, 0.0));
        let v = VehicleState {
            stamp_ns: t0,
            speed_mps: 0.5,
            ..Default::default()
        };
        core.on_vehicle(v);
        core.tick(t0 + 200_000_000);
        let p = core.estimator.pose().unwrap();
        assert!(
            (p.x - 1.1).abs() < 1e-9 && (p.y - 2.0).abs() < 1e-9,
            "{p:?}"
        );
    }
}
