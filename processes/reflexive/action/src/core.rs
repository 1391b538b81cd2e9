//! The action process's core: [`ActionCore`], a pure state machine fed the
//! newest samples (pose, scan, vehicle state), the command and the time,
//! that returns the motor command and what it decided ([`TickStatus`]). The
//! process ([`crate::process`], through [`crate::node`]) and `forkmesh
//! simulate` ([`crate::offline`]) drive this one core, so what is tuned
//! offline is what runs on the truck.
//!
//! Safety decisions (docs/safety.md, [`crate::protective`]):
//! * In every moving mode, a pose, scan, vehicle state or command past its
//!   deadline ramps the truck to a standstill (a stale pose is never
//!   dead-reckoned past its deadline, however good the odometry looks); so
//!   do the protective field ahead and the rear protection. No command, or
//!   no fix yet: zero speed.
//! * Between fixes the pose is propagated with the PLC's measured speed and
//!   steering angle through (1)-(3), while that speed is fresh.
//!
//! A step uses the time since the previous step, so the limits hold
//! whatever the step rate (the process steps on each pose's arrival as well
//! as on its period).

use crate::control::{
    CollisionAvoidance, Command, ConfigurationControl, ControlParams, Direction, Obstacle,
    ObstacleMemory, Path, PathTracker, Pose2, PoseEstimator,
};
use crate::protective::field::Mute;
use crate::protective::{Protection, StepInputs};
use shared::config::VehicleConfig;
use shared::msg::{
    CommandMode, MotorCommand, Pose, ProtectiveStop, Scan, VehicleState, stale_input,
};

/// How long obstacles out of the LRF's view are remembered (longer than an
/// avoidance episode lasts before the FSM's timeout).
pub const OBSTACLE_MEMORY_S: f64 = 120.0;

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
    /// A docking move: the protective field is muted in the bay at the goal.
    pub dock: bool,
}

impl ActionLimits {
    pub const NONE: Self = Self {
        v_max_mps: None,
        fork_m: None,
        dock: false,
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
    /// Every input past its deadline ([`stale_input`] bits).
    pub stale_inputs: u8,
    /// Why the truck is being stopped, if it is.
    pub protective: ProtectiveStop,
    /// The pose estimate the step ran on (None: none yet, or stale).
    pub pose: Option<Pose2>,
    /// The law's goal for this step: the moving goal on the route (path),
    /// the goal (configuration) or the via point (avoid); NaN otherwise.
    pub goal_x_m: f64,
    pub goal_y_m: f64,
    /// Path only: the moving goal's arc length along the route, and the
    /// estimate's distance to the via points' polyline (NaN otherwise).
    pub s_m: f64,
    pub cross_track_m: f64,
    /// The way the law drives (configuration, path; None otherwise).
    pub direction: Option<Direction>,
    /// Configuration control: forward/backward switches so far.
    pub switches: u32,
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
    vehicle_deadline_ns: u64,
    /// The running command is abandoned (protective stop) after this, unless
    /// refreshed (None: a fixed command that needs none).
    command_deadline_ns: Option<u64>,
    /// The protective field, the rear protection and the stop ramp.
    protection: Protection,
    /// The command sent last (a protective stop ramps down from it).
    last_out: Command,
    /// Inside a docking move (engage, place): the bay to mute.
    dock: bool,
    /// The fork height held while the command is stale.
    fork_hold_m: Option<f64>,
    estimator: PoseEstimator,
    /// Stamp of the last valid fix.
    fix_stamp_ns: u64,
    /// When the estimate was last propagated.
    predicted_ns: u64,
    vehicle: Option<VehicleState>,
    scan_stamp_ns: u64,
    obstacles: Vec<Obstacle>,
    memory: ObstacleMemory,
    /// Obstacles given instead of those the scans show ([`Self::set_known_obstacles`]).
    known_obstacles: Option<Vec<Obstacle>>,
    scan_points: Vec<(f64, f64)>,
    /// The LRF's pose when the newest scan was taken.
    sensor: Option<Pose2>,
    active: Active,
    seq: u64,
    /// When the previous step ran (its dt is the time since).
    last_tick_ns: u64,
    /// No moving law has run yet in this process: the first one goes on
    /// from the truck's measured motion ([`Self::continue_from_vehicle`]).
    resume_pending: bool,
    /// The turn's wheel speed that the sweep allows.
    turn_v_mps: f64,
    /// Body front, fork length, width (the docking bay).
    geometry: (f64, f64, f64),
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
            turn_v_mps: crate::control::turn::turn_speed(cfg),
            fork_m: None,
            pose_deadline_ns: cfg.control.pose_deadline_ms.saturating_mul(1_000_000),
            scan_deadline_ns: cfg.control.scan_deadline_ms.saturating_mul(1_000_000),
            vehicle_deadline_ns: cfg.safety.vehicle_deadline_ms.saturating_mul(1_000_000),
            command_deadline_ns: None,
            protection: Protection::new(cfg),
            last_out: Command::ZERO,
            dock: false,
            fork_hold_m: None,
            geometry: (
                cfg.geometry.front_m,
                cfg.geometry.fork_length_m,
                cfg.geometry.width_m,
            ),
            fix_stamp_ns: 0,
            predicted_ns: 0,
            vehicle: None,
            scan_stamp_ns: 0,
            obstacles: Vec::new(),
            memory: ObstacleMemory::new(OBSTACLE_MEMORY_S),
            known_obstacles: None,
            scan_points: Vec::new(),
            sensor: None,
            active: Active::Idle,
            seq: 0,
            last_tick_ns: 0,
            resume_pending: true,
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
            ActionGoal::Turn { heading } => Active::Turn(crate::control::turn::Turn::with_speed(
                *heading,
                self.turn_v_mps,
            )),
            ActionGoal::Configuration { goal, direction } => {
                Active::Config(ConfigurationControl::new(*goal, *direction))
            }
            ActionGoal::Path { points, direction } => {
                if *direction == Direction::Backward {
                    // The profile plans with the speed the rear protection
                    // lets through (its cap would otherwise cut it short).
                    params.v_max_mps = params
                        .v_max_mps
                        .min(self.protection.reverse_max_mps())
                        .max(self.base.v_min_mps);
                }
                Active::Path(PathTracker::new(Path::new(points)?, *direction))
            }
            ActionGoal::Avoid { goal } => Active::Avoid(CollisionAvoidance::new(*goal)),
        };
        (self.params, self.fork_m, self.active) = (params, fork_m, active);
        self.dock = limits.dock;
        self.fork_hold_m = None;
        Ok(())
    }

    /// The protection's seen map, for the checkpoint.
    pub fn seen_snapshot(&self, now_ns: u64) -> crate::protective::seen::SeenSnapshot {
        self.protection.seen_snapshot(now_ns)
    }

    /// A predecessor's seen map (a restart); returns the cells taken.
    pub fn restore_seen(
        &mut self,
        snap: &crate::protective::seen::SeenSnapshot,
        now_ns: u64,
    ) -> usize {
        self.protection.restore_seen(snap, now_ns)
    }

    /// The running command holds until `deadline_ns` (a refresh moves it on);
    /// None: no deadline (a fixed command, `forkmesh run action --goal`).
    pub fn set_command_deadline(&mut self, deadline_ns: Option<u64>) {
        self.command_deadline_ns = deadline_ns;
    }

    /// Odometry is integrated only while the PLC's measurement is fresh: a
    /// stale speed is not the speed the truck has.
    fn propagate(&mut self, now_ns: u64) {
        let fresh = |v: &VehicleState| {
            shared::clock::age_ns(v.stamp_ns, now_ns) <= self.vehicle_deadline_ns
        };
        if let (true, Some(v)) = (
            now_ns > self.predicted_ns && self.predicted_ns != 0,
            self.vehicle.filter(fresh),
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
        let m = self.params.obstacles.lrf_mount;
        self.sensor = Some(pose.compose(m.x, m.y, m.theta));
        self.protection.on_scan(pose.compose(m.x, m.y, m.theta), s);
        let pts = crate::control::scan_to_points(s, pose, &self.params.obstacles);
        self.scan_points = pts.iter().map(|p| (p.x_m, p.y_m)).collect();
        if self.known_obstacles.is_some() {
            return;
        }
        let seen = crate::control::obstacles_from_points(&pts, pose, &self.params.obstacles);
        self.obstacles = self.memory.update(
            &seen,
            pose,
            s.stamp_ns as f64 * 1e-9,
            &self.params.obstacles,
        );
    }

    /// The laws take these obstacles instead of the disks they find in the
    /// scans (None: the scans' again). `forkmesh simulate --obstacles-from
    /// truth` gives the true disks, to test a law apart from the laser's
    /// clustering; the scans still feed the protective field and OB.
    pub fn set_known_obstacles(&mut self, known: Option<Vec<Obstacle>>) {
        self.obstacles = known.clone().unwrap_or_default();
        self.known_obstacles = known;
    }

    /// The obstacle disks the laws use now (remembered from the scans, or
    /// the known ones).
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// Which inputs are past their deadlines at `now_ns` ([`stale_input`] bits).
    pub fn stale_inputs(&self, now_ns: u64) -> u8 {
        let age = |t: u64| shared::clock::age_ns(t, now_ns);
        let mut bits = 0;
        if age(self.fix_stamp_ns) > self.pose_deadline_ns {
            bits |= stale_input::POSE;
        }
        if age(self.scan_stamp_ns) > self.scan_deadline_ns {
            bits |= stale_input::SCAN;
        }
        if self
            .vehicle
            .is_none_or(|v| age(v.stamp_ns) > self.vehicle_deadline_ns)
        {
            bits |= stale_input::VEHICLE;
        }
        if self.command_deadline_ns.is_some_and(|d| now_ns > d) {
            bits |= stale_input::COMMAND;
        }
        bits
    }

    /// The docking bay at the running goal: from the goal's carriage to past
    /// the fork's tips, a little wider than the body.
    fn mute(&self) -> Option<Mute> {
        if !self.dock {
            return None;
        }
        let goal = match &self.active {
            Active::Config(c) => c.goal(),
            _ => return None,
        };
        let (front, fork, width) = self.geometry;
        Some(Mute {
            at: goal,
            x0_m: front - 0.05,
            x1_m: front + fork + 0.5,
            half_width_m: width / 2.0 + 0.25,
        })
    }

    /// One control period at `now_ns`: the running law, then the protective
    /// stop's rule ([`crate::protective`]) on what it asks.
    pub fn tick(&mut self, now_ns: u64) -> (MotorCommand, TickStatus) {
        self.propagate(now_ns);
        // The time since the previous step, within (0, 2 periods]: a step on a
        // pose's arrival comes between periodic ones.
        let period = self.params.period_s;
        if self.resume_pending && self.limiter().is_some() {
            self.resume_pending = false;
            self.continue_from_vehicle(now_ns);
        }
        let dt = match self.last_tick_ns {
            0 => period,
            last => ((now_ns.saturating_sub(last)) as f64 * 1e-9).clamp(1e-4, 2.0 * period),
        };
        self.last_tick_ns = now_ns;
        let stale = self.stale_inputs(now_ns);
        let mut st = TickStatus {
            v_value: f64::NAN,
            distance_m: f64::NAN,
            goal_x_m: f64::NAN,
            goal_y_m: f64::NAN,
            s_m: f64::NAN,
            cross_track_m: f64::NAN,
            stale_pose: stale & stale_input::POSE != 0,
            stale_scan: stale & stale_input::SCAN != 0,
            stale_inputs: stale,
            ..Default::default()
        };
        let pose = if st.stale_pose {
            None
        } else {
            self.estimator.pose()
        };
        st.pose = pose;
        let steer = self.vehicle.map(|v| v.steer_rad);
        let mut source = self
            .fix_stamp_ns
            .max(self.vehicle.map_or(0, |v| v.stamp_ns));
        let fork_now = self.vehicle.map(|v| v.fork_m);
        if self.fork_m.is_none() {
            self.fork_m = fork_now;
        }
        let moving = !matches!(self.active, Active::Idle | Active::Fork(_));
        let (wish, mode) = match (pose, stale) {
            (Some(pose), 0) => self.law(pose, steer, dt, &mut st),
            // A moving mode with a stale input: the law is not stepped.
            _ if moving => (Command::ZERO, CommandMode::Auto),
            _ => self.law(pose.unwrap_or_default(), steer, dt, &mut st),
        };
        if matches!(self.active, Active::Avoid(_)) {
            source = source.max(self.scan_stamp_ns);
        }
        let cmd = if !moving {
            wish
        } else if stale != 0 {
            let v = self.protection.stale(self.last_out, dt);
            st.protective = v.stop;
            v.command
        } else {
            let scan = std::mem::take(&mut self.scan_points);
            let v = self.protection.filter(&StepInputs {
                now_ns,
                dt_s: dt,
                pose: pose.unwrap_or_default(),
                wish,
                previous: self.last_out,
                measured_v_mps: self.vehicle.map_or(0.0, |v| v.speed_mps),
                scan: &scan,
                sensor: self.sensor,
                mute: self.mute(),
                v_limit_mps: self.params.v_max_mps,
            });
            self.scan_points = scan;
            st.protective = v.stop;
            v.command
        };
        let cmd = if cmd.is_finite() { cmd } else { Command::ZERO };
        // What the law asked is not what is sent: its limiter goes on from
        // what was sent, so that it ramps up again from there.
        if cmd != wish
            && let Some(l) = self.limiter()
        {
            l.reset(cmd);
        }
        self.last_out = cmd;
        // A stale command holds the fork where it is: the fork moves on the
        // sequencer's word only.
        let fork = if stale & stale_input::COMMAND != 0 {
            *self
                .fork_hold_m
                .get_or_insert(fork_now.or(self.fork_m).unwrap_or(0.0))
        } else {
            self.fork_hold_m = None;
            self.fork_m.unwrap_or(0.0)
        };
        self.seq += 1;
        let msg = MotorCommand {
            stamp_ns: now_ns,
            source_stamp_ns: source,
            seq: self.seq,
            v_mps: cmd.v_mps,
            steer_rad: cmd.steer_rad,
            fork_m: fork,
            mode: mode as u8,
            fault_reset: false,
            source_kind: self.trigger.0,
            source_received_ns: self.trigger.1,
        };
        self.trigger = (shared::msg::source_kind::TICK, 0);
        (msg, st)
    }

    /// The running law's limiter (the laws that have one).
    /// The first moving law of a process goes on from what the truck does
    /// now (the PLC's measured speed and steering, if fresh), not from rest:
    /// the law's limiter and the stop ramp start there. An action process
    /// restarted while the truck drives then carries on at its speed instead
    /// of braking it to zero and accelerating again; a protective stop ramps
    /// down from that speed. At a first start the truck stands, and this is
    /// zero as before.
    fn continue_from_vehicle(&mut self, now_ns: u64) {
        let Some(v) = self
            .vehicle
            .filter(|v| shared::clock::age_ns(v.stamp_ns, now_ns) <= self.vehicle_deadline_ns)
        else {
            return;
        };
        // Within the limits: a PLC that reports more (a fault, a wrong
        // scale) must not become a command.
        let (v_max, steer_max) = (self.base.v_max_mps, self.base.steer_max_rad);
        let now = Command {
            v_mps: v.speed_mps.clamp(-v_max, v_max),
            steer_rad: v.steer_rad.clamp(-steer_max, steer_max),
        };
        if !now.is_finite() {
            return;
        }
        self.last_out = now;
        if let Some(l) = self.limiter() {
            l.reset(now);
        }
    }

    fn limiter(&mut self) -> Option<&mut crate::control::Limiter> {
        match &mut self.active {
            Active::Config(c) => Some(c.limiter_mut()),
            Active::Turn(t) => Some(t.limiter_mut()),
            Active::Avoid(a) => Some(a.limiter_mut()),
            Active::Path(t) => Some(t.limiter_mut()),
            Active::Idle | Active::Fork(_) => None,
        }
    }

    /// The running law's step at `pose`.
    fn law(
        &mut self,
        pose: Pose2,
        steer: Option<f64>,
        dt: f64,
        st: &mut TickStatus,
    ) -> (Command, CommandMode) {
        let p = &self.params;
        let fork_now = self.vehicle.map(|v| v.fork_m);
        match &mut self.active {
            Active::Idle => (Command::ZERO, CommandMode::Idle),
            Active::Fork(h) => {
                let err = fork_now.map_or(f64::INFINITY, |f| (f - *h).abs());
                st.reached = err <= self.fork_tolerance_m;
                st.distance_m = err;
                (Command::ZERO, CommandMode::Auto)
            }
            Active::Turn(t) => {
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
            Active::Config(c) => {
                let o = c.step(p, pose, steer, dt);
                st.reached = o.reached;
                st.distance_m = o.position_error_m;
                (st.goal_x_m, st.goal_y_m) = (c.goal().x, c.goal().y);
                st.direction = Some(o.direction);
                st.switches = o.switches;
                (o.command, CommandMode::Auto)
            }
            Active::Path(t) => {
                let o = t.step(p, pose, steer, dt);
                st.reached = o.done;
                st.next_via = o.next_via as u32;
                st.blocked = o.stalled;
                (st.goal_x_m, st.goal_y_m) = (o.goal_x_m, o.goal_y_m);
                (st.s_m, st.cross_track_m) = (o.s_m, o.cross_track_m);
                st.direction = Some(t.direction());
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
            Active::Avoid(a) => {
                a.set_field(Some(crate::control::avoidance::FieldAhead {
                    params: *self.protection.field(),
                    reaction_s: self.protection.reaction_s(),
                    points: self.scan_points.clone(),
                }));
                let o = a.step(p, pose, steer, &self.obstacles, dt);
                st.reached = o.reached;
                st.blocked = o.blocked;
                st.v_value = o.v_value.unwrap_or(f64::NAN);
                st.distance_m = o.distance_m;
                let g = a.goal();
                (st.goal_x_m, st.goal_y_m) = (g.x, g.y);
                let hw = p.width_m / 2.0 + p.ob_margin_m;
                st.ob = crate::control::obstacle_on_the_way(
                    pose,
                    (g.x, g.y),
                    self.scan_points.iter().copied(),
                    hw,
                );
                (o.command, CommandMode::Auto)
            }
        }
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
    // Decode, don't default: an unknown mode refuses the command (counted
    // with the other refusals), it never reads as Idle.
    let mode = ActionMode::try_from(c.mode).map_err(|e| anyhow::anyhow!("mode: {e}"))?;
    Ok(match mode {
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

/// The speed limit, fork set-point and docking flag an action command asks for.
pub fn limits_of(c: &shared::msg::ActionCommand) -> ActionLimits {
    ActionLimits {
        v_max_mps: (c.v_max_mps > 0.0).then_some(c.v_max_mps),
        fork_m: c.fork_m.is_finite().then_some(c.fork_m),
        dock: c.flags & shared::msg::action_flags::DOCK != 0,
    }
}

/// When the command `c` must have been refreshed by: its own deadline, and
/// never later than `deadline_ns` after its stamp nor after now.
pub fn command_deadline(c: &shared::msg::ActionCommand, deadline_ns: u64, now_ns: u64) -> u64 {
    let own = if c.deadline_ns == 0 {
        u64::MAX
    } else {
        c.deadline_ns
    };
    own.min(c.stamp_ns.saturating_add(deadline_ns))
        .min(now_ns.saturating_add(deadline_ns))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testutil::vehicle_config;
    use shared::msg::{SCAN_STEPS, scan_flags};

    const MS: u64 = 1_000_000;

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

    /// A scan with nothing in range (every ray returns the URG's 0).
    fn clear_scan(stamp_ns: u64) -> Scan {
        let mut s = Scan::zeroed();
        s.stamp_ns = stamp_ns;
        s.flags = scan_flags::VALID;
        s.count = SCAN_STEPS as u16;
        s.angle_min_rad = -2.0;
        s.angle_step_rad = (4.0 / (SCAN_STEPS - 1) as f64) as f32;
        s
    }

    fn vehicle(stamp_ns: u64, speed: f64) -> VehicleState {
        VehicleState {
            stamp_ns,
            speed_mps: speed,
            ready: true,
            ..Default::default()
        }
    }

    /// The inputs a live mesh gives the core: pose, scan, vehicle state and
    /// the sequencer's refresh, each of which a test can stop.
    struct Feed {
        core: ActionCore,
        t: u64,
        x: f64,
        v: f64,
        stop_pose: bool,
        stop_scan: bool,
        stop_vehicle: bool,
        stop_command: bool,
    }

    impl Feed {
        fn new(goal: ActionGoal) -> Self {
            let cfg = vehicle_config();
            let mut core = ActionCore::new(&cfg).unwrap();
            let t = 1_000 * MS;
            // Seen from behind first: the way back is known free.
            core.on_vehicle(vehicle(t, 0.0));
            core.on_pose(pose(t, 5.0, 3.0, std::f64::consts::PI));
            core.on_scan(&clear_scan(t));
            core.on_pose(pose(t, 5.0, 3.0, 0.0));
            core.on_scan(&clear_scan(t));
            core.command(&goal).unwrap();
            core.set_command_deadline(Some(t + 500 * MS));
            Self {
                core,
                t,
                x: 5.0,
                v: 0.0,
                stop_pose: false,
                stop_scan: false,
                stop_vehicle: false,
                stop_command: false,
            }
        }

        /// 50 ms: the inputs that still flow, then a step; the truck follows
        /// the command's speed at once (the test is about the command).
        fn step(&mut self) -> (MotorCommand, TickStatus) {
            self.t += 50 * MS;
            self.x += self.v * 0.05;
            if !self.stop_vehicle {
                self.core.on_vehicle(vehicle(self.t, self.v));
            }
            if !self.stop_pose {
                self.core.on_pose(pose(self.t, self.x, 3.0, 0.0));
            }
            if !self.stop_scan && (self.t / (50 * MS)).is_multiple_of(2) {
                self.core.on_scan(&clear_scan(self.t));
            }
            if !self.stop_command {
                self.core.set_command_deadline(Some(self.t + 500 * MS));
            }
            let (m, st) = self.core.tick(self.t);
            self.v = m.v_mps;
            (m, st)
        }
    }

    fn goals() -> Vec<(&'static str, ActionGoal)> {
        vec![
            (
                "configuration",
                ActionGoal::Configuration {
                    goal: Pose2::new(15.0, 3.0, 0.0),
                    direction: None,
                },
            ),
            (
                "path",
                ActionGoal::Path {
                    points: vec![(5.0, 3.0), (20.0, 3.0)],
                    direction: Direction::Forward,
                },
            ),
            (
                "reversed path",
                ActionGoal::Path {
                    points: vec![(5.0, 3.0), (1.5, 3.0)],
                    direction: Direction::Backward,
                },
            ),
            (
                "avoidance",
                ActionGoal::Avoid {
                    goal: Pose2::new(15.0, 3.0, 0.0),
                },
            ),
        ]
    }

    /// Holes 1-3 of the protective-stop issue, in the core: before, a stale
    /// scan stopped collision avoidance only, a command was run for ever and
    /// odometry integrated a stale speed; now every moving mode ramps to
    /// standstill at the stop deceleration on any stale input, says which,
    /// and goes on once the input is fresh again.
    #[test]
    fn every_moving_mode_ramps_to_a_stop_on_every_stale_input() {
        let cfg = vehicle_config();
        let decel = cfg.safety.stop_decel_mps2;
        for (name, goal) in goals() {
            for input in [
                stale_input::POSE,
                stale_input::SCAN,
                stale_input::VEHICLE,
                stale_input::COMMAND,
            ] {
                let what = format!("{name}, stale {}", stale_input::names(input));
                let mut f = Feed::new(goal.clone());
                for _ in 0..60 {
                    f.step();
                }
                assert!(f.v.abs() > 0.2, "{what}: not moving ({})", f.v);
                match input {
                    stale_input::POSE => f.stop_pose = true,
                    stale_input::SCAN => f.stop_scan = true,
                    stale_input::VEHICLE => f.stop_vehicle = true,
                    _ => f.stop_command = true,
                }
                let (mut stopped, mut flagged) = (None, false);
                let mut prev = f.v;
                for k in 0..80 {
                    let (m, st) = f.step();
                    if st.stale_inputs & input != 0 {
                        flagged = true;
                        assert!(
                            m.v_mps.abs() <= prev.abs() + 1e-9,
                            "{what}: speed rose while stale at step {k}"
                        );
                        assert_eq!(st.protective, ProtectiveStop::Stale, "{what}");
                        assert!(
                            (prev - m.v_mps).abs() <= decel * 0.05 + 1e-9,
                            "{what}: harder than the stop deceleration"
                        );
                    }
                    if m.v_mps == 0.0 && stopped.is_none() {
                        stopped = Some(k);
                    }
                    prev = m.v_mps;
                }
                assert!(flagged, "{what}: never reported");
                let k = stopped.unwrap_or_else(|| panic!("{what}: never stopped"));
                // Deadline (<= 700 ms = 14 steps) plus the ramp (0.8 m/s: 27 steps).
                assert!(k <= 14 + 28, "{what}: stopped only after {k} steps");
                // Fresh again: it goes on.
                f.stop_pose = false;
                f.stop_scan = false;
                f.stop_vehicle = false;
                f.stop_command = false;
                for _ in 0..40 {
                    f.step();
                }
                assert!(f.v.abs() > 0.1, "{what}: did not go on ({})", f.v);
            }
        }
    }

    /// Known obstacles replace the scans' disks for the laws until taken
    /// back; the scans still feed the protection.
    #[test]
    fn known_obstacles_replace_the_scans_disks() {
        let cfg = vehicle_config();
        let mut core = ActionCore::new(&cfg).unwrap();
        let t = 1_000 * MS;
        core.on_pose(pose(t, 0.0, 0.0, 0.0));
        let known = vec![Obstacle {
            x_m: 2.0,
            y_m: 0.5,
            r_m: 0.3,
        }];
        core.set_known_obstacles(Some(known.clone()));
        core.on_scan(&clear_scan(t + 100 * MS));
        assert_eq!(core.obstacles(), &known[..]);
        core.set_known_obstacles(None);
        core.on_scan(&clear_scan(t + 200 * MS));
        assert!(core.obstacles().is_empty(), "{:?}", core.obstacles());
    }

    #[test]
    fn no_command_or_no_pose_gives_zero() {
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
        // An invalid fix does not refresh the pose.
        let mut bad = pose(1_100 * MS, 0.0, 0.0, 0.0);
        bad.valid = false;
        core.on_pose(bad);
        let (m, st) = core.tick(1_100 * MS);
        assert!(st.stale_pose && m.v_mps == 0.0);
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
        let mut f = Feed::new(ActionGoal::Configuration {
            goal: Pose2::new(15.0, 3.0, 0.0),
            direction: None,
        });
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
                .and_then(|g| f.core.command_with(&g, limits_of(&c)))
                .unwrap_err();
            assert!(e.to_string().contains("below control.v_min_mps"), "{e}");
        }
        let moving = (0..10).any(|_| f.step().0.v_mps > 0.0);
        assert!(moving, "the configuration goal still runs");
        assert_eq!(f.core.params().v_max_mps, cfg.limits.v_max_mps);
    }

    /// Hole 3: odometry integrated the last reported speed however old it was.
    #[test]
    fn odometry_propagates_between_fixes_only_on_a_fresh_speed() {
        let cfg = vehicle_config();
        let mut core = ActionCore::new(&cfg).unwrap();
        let t0 = 1_000_000_000;
        core.on_pose(pose(t0, 1.0, 2.0, 0.0));
        core.on_vehicle(vehicle(t0, 0.5));
        core.tick(t0 + 100 * MS);
        let p = core.estimator.pose().unwrap();
        assert!(
            (p.x - 1.05).abs() < 1e-9 && (p.y - 2.0).abs() < 1e-9,
            "{p:?}"
        );
        // 300 ms later with no new vehicle state: the speed is stale.
        core.tick(t0 + 400 * MS);
        let q = core.estimator.pose().unwrap();
        assert!(
            q.x - p.x < 0.5 * 0.1 + 1e-9,
            "integrated {} m on a stale speed",
            q.x - p.x
        );
    }

    /// The poison pill of hole 9: a speed limit below v_min used to panic a
    /// law's clamp, and history 1 handed it to every restarted process.
    #[test]
    fn a_command_no_law_can_run_is_refused_not_run() {
        use shared::validate::Validate;
        let cfg = vehicle_config();
        let mut core = ActionCore::new(&cfg).unwrap();
        let v_min = core.params().v_min_mps;
        let mut c = shared::msg::ActionCommand {
            mode: shared::msg::ActionMode::Turn as u8,
            v_max_mps: v_min / 2.0,
            ..Default::default()
        };
        let run = |core: &mut ActionCore, c: &shared::msg::ActionCommand| {
            c.check().map_err(anyhow::Error::from)?;
            goal_of(c).and_then(|g| core.command_with(&g, limits_of(c)))
        };
        assert!(run(&mut core, &c).is_err());
        c.v_max_mps = f64::NAN;
        assert!(run(&mut core, &c).is_err(), "refused at the port");
        c.v_max_mps = 0.4;
        c.goal_x_m = f64::INFINITY;
        assert!(run(&mut core, &c).is_err(), "refused at the port");
        c.goal_x_m = 1.0;
        c.fork_m = f64::INFINITY;
        assert!(run(&mut core, &c).is_err(), "refused at the port");
        c.fork_m = f64::NAN;
        assert!(run(&mut core, &c).is_ok());
        c.v_max_mps = 0.0;
        assert!(run(&mut core, &c).is_ok(), "0: the vehicle's own limit");
    }

    #[test]
    fn a_refresh_cannot_push_the_deadline_past_its_own_stamp() {
        let c = shared::msg::ActionCommand {
            stamp_ns: 1_000 * MS,
            deadline_ns: u64::MAX,
            ..Default::default()
        };
        assert_eq!(command_deadline(&c, 500 * MS, 1_000 * MS), 1_500 * MS);
        let old = shared::msg::ActionCommand { stamp_ns: 0, ..c };
        assert_eq!(command_deadline(&old, 500 * MS, 1_000 * MS), 500 * MS);
    }
}
