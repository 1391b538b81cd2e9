//! `forkmesh simulate`: one action module against the vehicle model, faster
//! than real time, with no processes. The world reproduces what the live mesh
//! gives the action process: the model's drive and steering lag (the PLC's
//! 100 Hz PD loop, eq. (4)-(7)), set-points held by the bridge at its rate,
//! NAV200 fixes measured at its own rate with Gaussian noise and polled every
//! nav200_poll_ms (so a fix is up to one measurement period old), odometry
//! from the quantised traction encoder, and LRF scans ray-cast at the scan
//! rate with range noise. All rates and noise levels come from vehicle.toml.
//! The decisions are the action process's own: [`run`] drives
//! [`ActionCore`] with those samples on a simulated clock, and reads what
//! it reports of the law from the status each tick returns.

use crate::control::{
    ControlParams, Direction, NavigationFunction, Obstacle, Path, PathTracker, Pose2,
};
use crate::core::{ActionCore, ActionGoal};
use crate::scan_synth::synthesize_scan;
use anyhow::{Context, bail};
use model::{ModelParams, PlantState, Setpoints, Vehicle};
use rand::{SeedableRng, rngs::StdRng};
use rand_distr::{Distribution, Normal};
use serde::Serialize;
use shared::config::VehicleConfig;
use shared::geometry::wrap;
use shared::msg::{MotorCommand, Pose, ProtectiveStop, VehicleState};
use shared::plot::{Bounds, Mark, Panel, Plot, Scale};
use std::fmt::Write as _;
use std::path::PathBuf;

/// Which action module to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum LawKind {
    /// Configuration control, eq. (11)-(14), to --to.
    Configuration,
    /// Path tracking, eq. (15), from --from through every --via to --to.
    Path,
    /// Collision avoidance, eq. (16), to --to (a via point) among --obstacle disks.
    Avoid,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DirectionArg {
    /// The paper's rule: forward when the goal (first via point) is in front.
    Auto,
    Forward,
    Backward,
}

/// Where collision avoidance gets its obstacles from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ObstacleSource {
    /// Clusters of a ray-cast LRF scan, as on the vehicle.
    Scan,
    /// The true disks (tests of the law itself).
    Truth,
}

/// `forkmesh simulate` options.
#[derive(Debug, Clone, clap::Args)]
pub struct SimulateArgs {
    /// The action module.
    #[arg(long, value_enum)]
    pub law: LawKind,
    /// Start pose x,y,theta (metres, radians; append `deg` for degrees).
    #[arg(long, value_parser = parse_pose, default_value = "0,0,0", allow_hyphen_values = true)]
    pub from: Pose2,
    /// Goal pose x,y,theta (the path's end for `path`, the via point for `avoid`).
    #[arg(long, value_parser = parse_pose, allow_hyphen_values = true)]
    pub to: Pose2,
    /// Via point x,y between --from and --to (path), repeatable.
    #[arg(long = "via", value_parser = parse_point, allow_hyphen_values = true)]
    pub via: Vec<(f64, f64)>,
    /// Obstacle disk x,y,r, repeatable.
    #[arg(long = "obstacle", value_parser = parse_disk, allow_hyphen_values = true)]
    pub obstacle: Vec<Obstacle>,
    /// Gain overrides, e.g. k_v1=0.5,k_v2=1.5,k_q=3 (also kappa, avoid_lambda_per_s,
    /// avoid_margin_m, v_min_mps, fix_gain).
    #[arg(long)]
    pub gains: Option<String>,
    #[arg(long, value_enum, default_value = "auto")]
    pub direction: DirectionArg,
    /// Obstacles for `avoid`: from a simulated scan (default) or the true disks.
    #[arg(long, value_enum, default_value = "scan")]
    pub obstacles_from: ObstacleSource,
    /// Write the trajectory and the summary as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write a picture of the run.
    #[arg(long)]
    pub svg: Option<PathBuf>,
    #[arg(long, default_value = "config/vehicle.toml")]
    pub config: PathBuf,
    /// Simulated seconds before giving up.
    #[arg(long, default_value_t = 120.0)]
    pub duration: f64,
    /// Noise seed (default: sim.seed of vehicle.toml).
    #[arg(long)]
    pub seed: Option<u64>,
    /// No pose or range noise.
    #[arg(long)]
    pub no_noise: bool,
}

fn numbers(s: &str, n: usize, what: &str) -> Result<Vec<f64>, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != n {
        return Err(format!("expected {what}, got `{s}`"));
    }
    let mut out = Vec::with_capacity(n);
    for (i, p) in parts.iter().enumerate() {
        let (text, scale) = match p.strip_suffix("deg") {
            Some(t) if i == 2 && what.ends_with("theta") => {
                (t.trim(), std::f64::consts::PI / 180.0)
            }
            _ => (*p, 1.0),
        };
        let v: f64 = text
            .parse()
            .map_err(|_| format!("`{p}` in `{s}` is not a number"))?;
        if !v.is_finite() {
            return Err(format!("`{p}` in `{s}` is not finite"));
        }
        out.push(v * scale);
    }
    Ok(out)
}

pub fn parse_pose(s: &str) -> Result<Pose2, String> {
    let v = numbers(s, 3, "x,y,theta")?;
    Ok(Pose2::new(v[0], v[1], wrap(v[2])))
}

pub fn parse_point(s: &str) -> Result<(f64, f64), String> {
    let v = numbers(s, 2, "x,y")?;
    Ok((v[0], v[1]))
}

pub fn parse_disk(s: &str) -> Result<Obstacle, String> {
    let v = numbers(s, 3, "x,y,r")?;
    if v[2] <= 0.0 {
        return Err(format!("radius in `{s}` must be positive"));
    }
    Ok(Obstacle {
        x_m: v[0],
        y_m: v[1],
        r_m: v[2],
    })
}

/// Apply `k=v,k=v` overrides to the `[control]` table.
pub fn apply_gains(cfg: &mut VehicleConfig, spec: &str) -> anyhow::Result<()> {
    for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (k, v) = item
            .split_once('=')
            .with_context(|| format!("--gains: `{item}` is not key=value"))?;
        let v: f64 = v
            .trim()
            .parse()
            .with_context(|| format!("--gains: `{item}`: not a number"))?;
        if !(v.is_finite() && v > 0.0) {
            bail!("--gains: `{item}`: must be a positive number");
        }
        let c = &mut cfg.control;
        match k.trim() {
            "k_v1" => c.k_v1 = v,
            "k_v2" => c.k_v2 = v,
            "k_q" => c.k_q = v,
            "kappa" => c.kappa = v,
            "avoid_lambda_per_s" | "lambda" => c.avoid_lambda_per_s = v,
            "avoid_margin_m" => c.avoid_margin_m = v,
            "v_min_mps" => c.v_min_mps = v,
            "fix_gain" if v <= 1.0 => c.fix_gain = v,
            other => bail!("--gains: unknown or out-of-range key `{other}`"),
        }
    }
    Ok(())
}

/// The result of a run, as written to the JSON's `summary`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub law: LawKind,
    pub direction: Direction,
    /// The law reported its goal reached (configuration: inside the
    /// tolerance; path: end of path; avoid: via point).
    pub reached: bool,
    /// Simulated time until the law reported reached (or the run ended).
    pub time_s: f64,
    /// True final pose against --to, after the vehicle came to rest.
    pub final_position_error_m: f64,
    pub final_heading_error_rad: f64,
    /// Smallest distance between the vehicle's disk (O_b, r) and an obstacle
    /// disk; null without obstacles.
    pub min_clearance_m: Option<f64>,
    /// Largest increase of eq. (16) between control steps, on the true state
    /// and the true disks (avoid only; 0 when V never increased).
    #[serde(rename = "max_V_increase")]
    pub max_v_increase: Option<f64>,
    /// Path: largest distance from the path.
    pub max_cross_track_m: Option<f64>,
    pub collided: bool,
    /// Configuration control: forward/backward switches (automatic direction).
    pub direction_switches: u32,
    /// reached / timeout / blocked (avoid: the law reported a stall; the
    /// FSM's TO replans at once, so the run ends there).
    pub stop_reason: String,
    /// Length of the path driven by O_b (true state).
    pub path_length_m: f64,
    /// Blocked runs: from the last time the vehicle moved (true speed above
    /// 1 cm/s) to the law's report.
    pub blocked_after_rest_s: Option<f64>,
    /// Control steps the core's protective stop overrode the law (a field,
    /// the rear protection, a stale input; the trajectory says which).
    pub protective_steps: u32,
}

/// One control step of a run.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Sample {
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    pub v_mps: f64,
    pub steer_rad: f64,
    pub cmd_v_mps: f64,
    pub cmd_steer_rad: f64,
    pub est_x_m: f64,
    pub est_y_m: f64,
    pub est_theta_rad: f64,
    /// Eq. (16) on the true state and disks (avoid only).
    #[serde(rename = "V")]
    pub v_value: Option<f64>,
    /// Moving goal (path) or goal.
    pub goal_x_m: f64,
    pub goal_y_m: f64,
    /// The protective stop the core applied at this step ("none" if none).
    pub protective: &'static str,
}

/// Everything a run needs, independent of the command line.
#[derive(Debug, Clone)]
pub struct Setup {
    pub law: LawKind,
    pub from: Pose2,
    pub to: Pose2,
    pub via: Vec<(f64, f64)>,
    pub obstacles: Vec<Obstacle>,
    pub direction: Option<Direction>,
    pub obstacles_from: ObstacleSource,
    pub duration_s: f64,
    pub seed: u64,
    pub noise: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct Run {
    pub summary: Summary,
    pub trajectory: Vec<Sample>,
    /// Scan-derived obstacles at the end of an avoid run (for the picture).
    pub last_obstacles: Vec<Obstacle>,
}

/// The simulated clock starts here (the core reads a stamp of 0 as "none").
const T0_NS: u64 = 1_000_000_000;

/// The goal a run asks the core for, as the sequencer would: a path's
/// direction is chosen once, at the start (PathTracker's rule).
fn goal_of_setup(setup: &Setup, path_points: &[(f64, f64)]) -> anyhow::Result<ActionGoal> {
    Ok(match setup.law {
        LawKind::Configuration => ActionGoal::Configuration {
            goal: setup.to,
            direction: setup.direction,
        },
        LawKind::Path => {
            let direction = match setup.direction {
                Some(d) => d,
                None => PathTracker::auto_direction(&Path::new(path_points)?, setup.from),
            };
            ActionGoal::Path {
                points: path_points.to_vec(),
                direction,
            }
        }
        LawKind::Avoid => ActionGoal::Avoid { goal: setup.to },
    })
}

/// What the laser saw before the run: the truck came to its start along
/// the way it is sent, so the floor around the route (its points and every
/// metre between them, looking both ways) is known, as it is to a truck
/// that drove there. Without it the rear protection refuses every
/// reversal, as it does for a truck that has never looked behind. The
/// marks reach the core the way a restarted process's do: a predecessor's
/// seen map (`ActionCore::restore_seen`).
fn seen_before_the_run(
    cfg: &VehicleConfig,
    p: &ControlParams,
    setup: &Setup,
    route: &[(f64, f64)],
) -> anyhow::Result<crate::protective::seen::SeenSnapshot> {
    let mut looked = ActionCore::new(cfg)?;
    let mut points = vec![route[0]];
    for w in route.windows(2) {
        let n = ((w[1].0 - w[0].0).hypot(w[1].1 - w[0].1)).ceil().max(1.0) as usize;
        points.extend((1..=n).map(|i| {
            let f = i as f64 / n as f64;
            (
                w[0].0 + f * (w[1].0 - w[0].0),
                w[0].1 + f * (w[1].1 - w[0].1),
            )
        }));
    }
    let inside = |x: f64, y: f64| {
        setup
            .obstacles
            .iter()
            .any(|o| (x - o.x_m).hypot(y - o.y_m) <= o.r_m + p.radius_m)
    };
    let mut seq = 0;
    for (x, y) in points.into_iter().filter(|&(x, y)| !inside(x, y)) {
        for heading in [
            setup.from.theta,
            wrap(setup.from.theta + std::f64::consts::PI),
        ] {
            seq += 1;
            let at = Pose2::new(x, y, heading);
            looked.on_pose(Pose {
                stamp_ns: T0_NS,
                seq,
                x_m: at.x,
                y_m: at.y,
                theta_rad: at.theta,
                quality: 100,
                reflectors: 4,
                valid: true,
                dropped_frames: 0,
            });
            let mut scan = synthesize_scan(at, &p.obstacles, &setup.obstacles, &[], 0.0, None);
            scan.stamp_ns = T0_NS;
            looked.on_scan(&scan);
        }
    }
    Ok(looked.seen_snapshot(T0_NS))
}

/// Run one law in the simulated world: the action process's own core
/// ([`ActionCore`]) fed the samples the live mesh would give it, at their
/// rates and with their stamps, on a simulated clock.
pub fn run(cfg: &VehicleConfig, setup: &Setup) -> anyhow::Result<Run> {
    let p = ControlParams::from_config(cfg)?;
    let path_points: Vec<(f64, f64)> = std::iter::once((setup.from.x, setup.from.y))
        .chain(setup.via.iter().copied())
        .chain(std::iter::once((setup.to.x, setup.to.y)))
        .collect();
    let mut core = ActionCore::new(cfg)?;
    core.command(&goal_of_setup(setup, &path_points)?)?;
    if setup.obstacles_from == ObstacleSource::Truth {
        core.set_known_obstacles(Some(setup.obstacles.clone()));
    }
    let seen = seen_before_the_run(cfg, &p, setup, &path_points)?;
    core.restore_seen(&seen, T0_NS);
    let path_for_xtrack = (setup.law == LawKind::Path)
        .then(|| Path::new(&path_points))
        .transpose()?;

    // The pose noise draws from one stream, the scans' from another: the
    // fixes of a run do not depend on how many scans it took.
    let mut rng = StdRng::seed_from_u64(setup.seed);
    let mut scan_rng = StdRng::seed_from_u64(setup.seed ^ 0x5ca7);
    let noise = |sd: f64| if setup.noise { sd.max(0.0) } else { 0.0 };
    let n_xy = Normal::new(0.0, noise(cfg.sim.nav200_noise_xy_m)).context("nav200 noise")?;
    let n_th = Normal::new(0.0, noise(cfg.sim.nav200_noise_theta_rad)).context("nav200 noise")?;
    let lrf_noise = noise(cfg.sim.lrf_noise_mm);

    let mut vehicle = Vehicle::new(
        ModelParams::from_config(cfg),
        PlantState {
            x_m: setup.from.x,
            y_m: setup.from.y,
            theta_rad: setup.from.theta,
            ..Default::default()
        },
    );
    // Event periods in microseconds; the physics steps 1 ms.
    let us = |s: f64| (s * 1e6).round().max(1.0) as u64;
    let dt_us = us(1.0 / cfg.sim.physics_hz.max(1000.0));
    let dt = dt_us as f64 * 1e-6;
    let nav_meas_us = us(1.0 / cfg.sensors.nav200_rate_hz);
    let nav_poll_us = (cfg.sensors.nav200_poll_ms * 1000).max(1);
    let bridge_us = us(1.0 / cfg.bridge.rate_hz);
    let scan_us = 100_000 * (cfg.sensors.lrf_scan_skip as u64 + 1);
    let control_us = us(p.period_s);
    let end_us = us(setup.duration_s.max(0.1));
    let ticks_per_m = cfg.plc.ticks_per_m;
    let now_ns = |t_us: u64| T0_NS + t_us * 1000;

    let mut nav_meas: Option<Pose2> = None;
    let mut last_ticks = (vehicle.state.odometer_m * ticks_per_m).floor();
    let mut command = MotorCommand::default();
    let mut setpoints = Setpoints::default();
    let (mut seq_vehicle, mut seq_pose) = (0u64, 0u64);
    let mut direction: Option<Direction> = None;
    let mut trajectory = Vec::new();
    let mut reached_at: Option<f64> = None;
    let mut stop_reason = "timeout".to_string();
    let mut settle_until: Option<u64> = None;
    let mut prev_v_true: Option<f64> = None;
    let mut max_v_increase: f64 = 0.0;
    let mut v_defined = true;
    let mut min_clearance = f64::INFINITY;
    let mut max_xtrack: f64 = 0.0;
    let mut collided = false;
    let mut switches = 0u32;
    let mut path_length = 0.0;
    let mut last_xy = (setup.from.x, setup.from.y);
    let mut last_moving_s = 0.0;
    let mut blocked_after_rest: Option<f64> = None;
    let mut protective_steps = 0u32;
    let nf_truth = NavigationFunction {
        goal: setup.to,
        obstacles: &setup.obstacles,
        radius_m: p.radius_m,
        kappa: p.kappa,
    };

    let mut t_us = 0u64;
    loop {
        let now = now_ns(t_us);
        // --- the devices and the bridge at their own rates ---
        if t_us.is_multiple_of(nav_meas_us) {
            let s = vehicle.state;
            nav_meas = Some(Pose2::new(
                s.x_m + n_xy.sample(&mut rng),
                s.y_m + n_xy.sample(&mut rng),
                wrap(s.theta_rad + n_th.sample(&mut rng)),
            ));
        }
        if t_us.is_multiple_of(bridge_us) {
            // The bridge's cycle: the PLC's input registers (the encoder's
            // change, the steering angle in 0.01 deg) become resource/vehicle,
            // and the newest motor command becomes the set-points.
            let s = vehicle.state;
            let ticks = (s.odometer_m * ticks_per_m).floor();
            let speed = (ticks - last_ticks) / ticks_per_m / (bridge_us as f64 * 1e-6);
            last_ticks = ticks;
            let steer = ((s.steer_rad.to_degrees() * 100.0).round() / 100.0).to_radians();
            seq_vehicle += 1;
            core.on_vehicle(VehicleState {
                stamp_ns: now,
                seq: seq_vehicle,
                speed_mps: speed,
                steer_rad: steer,
                fork_m: s.fork_m,
                traction_ticks: ticks as i32,
                ready: true,
                setpoint_v_mps: setpoints.v_mps,
                setpoint_steer_rad: setpoints.steer_rad,
                ..Default::default()
            });
            setpoints = Setpoints {
                v_mps: command.v_mps,
                steer_rad: command.steer_rad,
                fork_m: command.fork_m,
            };
        }
        if let (true, Some(z)) = (t_us.is_multiple_of(nav_poll_us), nav_meas) {
            // The driver's poll answers with the newest measurement.
            seq_pose += 1;
            core.on_pose(Pose {
                stamp_ns: now,
                seq: seq_pose,
                x_m: z.x,
                y_m: z.y,
                theta_rad: z.theta,
                quality: 100,
                reflectors: 4,
                valid: true,
                dropped_frames: 0,
            });
        }
        if t_us.is_multiple_of(scan_us) {
            let s = vehicle.state;
            let truth_pose = Pose2::new(s.x_m, s.y_m, s.theta_rad);
            let mut scan = synthesize_scan(
                truth_pose,
                &p.obstacles,
                &setup.obstacles,
                &[],
                lrf_noise,
                Some(&mut scan_rng),
            );
            scan.stamp_ns = now;
            core.on_scan(&scan);
        }
        // --- the control step ---
        if t_us.is_multiple_of(control_us) {
            let (msg, st) = core.tick(now);
            command = msg;
            let t_s = t_us as f64 * 1e-6;
            let s = vehicle.state;
            let truth = Pose2::new(s.x_m, s.y_m, s.theta_rad);
            direction = direction.or(st.direction);
            switches = switches.max(st.switches);
            protective_steps += u32::from(st.protective != ProtectiveStop::None);
            let done = st.reached;
            let blocked = st.blocked && !st.reached;
            // Bookkeeping on the true state.
            let v_true = (setup.law == LawKind::Avoid)
                .then(|| nf_truth.value(truth))
                .flatten();
            if setup.law == LawKind::Avoid && reached_at.is_none() {
                match (v_true, prev_v_true) {
                    (Some(v), Some(pv)) => max_v_increase = max_v_increase.max(v - pv),
                    (None, _) => v_defined = false,
                    _ => {}
                }
                prev_v_true = v_true;
            }
            for o in &setup.obstacles {
                let c = (o.x_m - s.x_m).hypot(o.y_m - s.y_m) - p.radius_m - o.r_m;
                min_clearance = min_clearance.min(c);
                collided |= c < 0.0;
            }
            if let Some(path) = &path_for_xtrack {
                max_xtrack = max_xtrack.max(path.project(s.x_m, s.y_m).1);
            }
            let e = st.pose.unwrap_or(Pose2::new(f64::NAN, f64::NAN, f64::NAN));
            let goal = |v: f64, or: f64| if v.is_finite() { v } else { or };
            trajectory.push(Sample {
                t_s,
                x_m: s.x_m,
                y_m: s.y_m,
                theta_rad: s.theta_rad,
                v_mps: s.v_mps,
                steer_rad: s.steer_rad,
                cmd_v_mps: msg.v_mps,
                cmd_steer_rad: msg.steer_rad,
                est_x_m: e.x,
                est_y_m: e.y,
                est_theta_rad: e.theta,
                v_value: v_true,
                goal_x_m: goal(st.goal_x_m, setup.to.x),
                goal_y_m: goal(st.goal_y_m, setup.to.y),
                protective: st.protective.label(),
            });
            if done && reached_at.is_none() {
                reached_at = Some(t_s);
                stop_reason = "reached".into();
                // Let the vehicle come to rest before measuring the final error.
                settle_until = Some(t_us + 1_500_000);
            }
            if reached_at.is_none() {
                path_length += (s.x_m - last_xy.0).hypot(s.y_m - last_xy.1);
                last_xy = (s.x_m, s.y_m);
                if s.v_mps.abs() > 0.01 {
                    last_moving_s = t_s;
                }
            }
            if blocked && reached_at.is_none() {
                stop_reason = "blocked".into();
                settle_until = Some(t_us + 1_000_000);
                reached_at = Some(t_s);
                blocked_after_rest = Some(t_s - last_moving_s);
            }
        }
        if settle_until.is_some_and(|u| t_us >= u) || t_us >= end_us {
            break;
        }
        vehicle.step(setpoints, dt);
        t_us += dt_us;
    }
    let s = vehicle.state;
    let reached = stop_reason == "reached";
    let time_s = match reached_at {
        Some(t) if t.is_finite() => t,
        _ => t_us as f64 * 1e-6,
    };
    let summary = Summary {
        law: setup.law,
        direction: direction.unwrap_or(Direction::Forward),
        reached,
        time_s,
        final_position_error_m: (s.x_m - setup.to.x).hypot(s.y_m - setup.to.y),
        final_heading_error_rad: wrap(setup.to.theta - s.theta_rad),
        min_clearance_m: (!setup.obstacles.is_empty()).then_some(min_clearance),
        max_v_increase: (setup.law == LawKind::Avoid && v_defined).then_some(max_v_increase),
        max_cross_track_m: path_for_xtrack.is_some().then_some(max_xtrack),
        collided,
        direction_switches: switches,
        stop_reason,
        path_length_m: path_length,
        blocked_after_rest_s: blocked_after_rest,
        protective_steps,
    };
    Ok(Run {
        summary,
        trajectory,
        last_obstacles: if setup.law == LawKind::Avoid
            && setup.obstacles_from == ObstacleSource::Scan
        {
            core.obstacles().to_vec()
        } else {
            Vec::new()
        },
    })
}

impl SimulateArgs {
    pub fn setup(&self, cfg: &VehicleConfig) -> Setup {
        Setup {
            law: self.law,
            from: self.from,
            to: self.to,
            via: self.via.clone(),
            obstacles: self.obstacle.clone(),
            direction: match self.direction {
                DirectionArg::Auto => None,
                DirectionArg::Forward => Some(Direction::Forward),
                DirectionArg::Backward => Some(Direction::Backward),
            },
            obstacles_from: self.obstacles_from,
            duration_s: self.duration,
            seed: self.seed.unwrap_or(cfg.sim.seed),
            noise: !self.no_noise,
        }
    }
}

/// `forkmesh simulate`: run, write --json / --svg, return the summary.
pub fn simulate(args: &SimulateArgs) -> anyhow::Result<Summary> {
    let mut cfg = VehicleConfig::load(&args.config)
        .with_context(|| format!("loading {}", args.config.display()))?;
    if let Some(g) = &args.gains {
        apply_gains(&mut cfg, g)?;
        // The file's rules hold for the overrides too (v_min below v_max:
        // collision avoidance's clamp panicked on --gains v_min_mps=5).
        let src = shared::config::Source::read(&args.config)?;
        cfg.validate(&src).context("with --gains")?;
    }
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 86_400.0) {
        bail!("--duration must be a number of seconds in (0, 86400]");
    }
    let setup = args.setup(&cfg);
    let result = run(&cfg, &setup)?;
    if let Some(file) = &args.json {
        #[derive(Serialize)]
        struct Out<'a> {
            summary: &'a Summary,
            trajectory: &'a [Sample],
        }
        let text = serde_json::to_string_pretty(&Out {
            summary: &result.summary,
            trajectory: &result.trajectory,
        })?;
        std::fs::write(file, text).with_context(|| format!("writing {}", file.display()))?;
    }
    if let Some(file) = &args.svg {
        std::fs::write(file, svg(&cfg, &setup, &result))
            .with_context(|| format!("writing {}", file.display()))?;
    }
    Ok(result.summary)
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:?} {:?}: {} after {:.1} s, final error {:.1} mm / {:.2} deg",
            self.law,
            self.direction,
            if self.reached {
                "reached"
            } else {
                self.stop_reason.as_str()
            },
            self.time_s,
            self.final_position_error_m * 1000.0,
            self.final_heading_error_rad.to_degrees()
        )?;
        if let Some(c) = self.min_clearance_m {
            write!(f, ", min clearance {c:.2} m")?;
        }
        if let Some(v) = self.max_v_increase {
            write!(f, ", max V increase {v:.2e}")?;
        }
        if let Some(x) = self.max_cross_track_m {
            write!(f, ", max cross-track {:.0} mm", x * 1000.0)?;
        }
        if self.protective_steps > 0 {
            write!(f, ", protective stop {} steps", self.protective_steps)?;
        }
        if self.collided {
            write!(f, ", COLLIDED")?;
        }
        Ok(())
    }
}

/// A picture of a run, drawn with `shared::plot`: the plan view (obstacles
/// with their inflated disks, path, trajectory coloured by driving
/// direction, vehicle outlines every few seconds, start and goal) over a
/// strip chart of speed, steering and V.
pub fn svg(cfg: &VehicleConfig, setup: &Setup, run: &Run) -> String {
    let g = &cfg.geometry;
    let r = g.radius_m;
    let mut bounds = Bounds::new();
    bounds.add(setup.from.x, setup.from.y);
    bounds.add(setup.to.x, setup.to.y);
    bounds.add_all(run.trajectory.iter().map(|s| [s.x_m, s.y_m]));
    bounds.add_all(setup.via.iter().map(|v| [v.0, v.1]));
    for o in &setup.obstacles {
        bounds.add_disk(o.x_m, o.y_m, o.r_m + r);
    }
    let pad = g.rear_m.max(g.fork_length_m) + 0.5;
    let s = &run.summary;
    let status = if s.reached {
        "reached"
    } else {
        s.stop_reason.as_str()
    };
    let title = format!(
        "forkmesh simulate: {:?} ({:?}) — {status} in {:.1} s",
        s.law, s.direction, s.time_s
    );
    let mut sub = format!(
        "final error {:.1} mm, {:.2}°",
        s.final_position_error_m * 1000.0,
        s.final_heading_error_rad.to_degrees()
    );
    if let Some(c) = s.min_clearance_m {
        let _ = write!(sub, " · min clearance {c:.2} m");
    }
    if let Some(v) = s.max_v_increase {
        let _ = write!(sub, " · max ΔV {v:.1e}");
    }
    if let Some(x) = s.max_cross_track_m {
        let _ = write!(sub, " · max cross-track {:.0} mm", x * 1000.0);
    }
    if s.collided {
        sub.push_str(" · COLLISION");
    }
    let mut p = Plot::new(
        &title,
        &sub,
        bounds.padded(pad),
        Scale::Fit {
            width_px: 960.0,
            height_px: 640.0,
        },
    );
    const FORWARD: &str = "#2ca02c";
    const BACKWARD: &str = "#ff7f0e";
    const PLANNED: &str = "#337ab7";
    const OUTLINE: &str = r##"fill="#5bc0de" fill-opacity="0.10" stroke="#31708f" stroke-opacity="0.55" stroke-width="1""##;
    const START: &str = r##"fill="#999" fill-opacity="0.25" stroke="#333" stroke-width="1.5""##;
    const GOAL: &str = r##"fill="none" stroke="#2e8b57" stroke-width="2" stroke-dasharray="6,3""##;
    const INFLATED: &str = r##"fill="#d9534f" fill-opacity="0.07" stroke="#d9534f" stroke-dasharray="5,4" stroke-width="1""##;
    const SEEN: &str = r##"fill="none" stroke="#f0ad4e" stroke-width="1.5""##;
    p.legend(Mark::line(FORWARD), "trajectory of O_b, forward");
    p.legend(Mark::line(BACKWARD), "trajectory, backward");
    p.legend(Mark::Rect(OUTLINE.into()), "vehicle every few seconds");
    p.legend(Mark::Rect(START.into()), "start");
    p.legend(Mark::Rect(GOAL.into()), "goal");
    if setup.law == LawKind::Path {
        p.legend(
            Mark::dashed(PLANNED, 2.0, "8,5"),
            "planned path, via points",
        );
    }
    if !setup.obstacles.is_empty() {
        p.legend(Mark::Disk(r##"fill="#6b6b6b""##.into()), "obstacle");
        p.legend(
            Mark::Disk(INFLATED.into()),
            "O_b must stay outside (r + r_i)",
        );
    }
    if !run.last_obstacles.is_empty() {
        p.legend(Mark::Disk(SEEN.into()), "obstacles seen in the last scan");
    }
    p.grid(1.0);
    // Obstacles: the disk and the region O_b must stay out of (r + r_i).
    for ob in &setup.obstacles {
        p.disk([ob.x_m, ob.y_m], ob.r_m + r, INFLATED);
        p.disk(
            [ob.x_m, ob.y_m],
            ob.r_m,
            r##"fill="#6b6b6b" stroke="#333" stroke-width="1""##,
        );
    }
    for ob in &run.last_obstacles {
        p.disk([ob.x_m, ob.y_m], ob.r_m, SEEN);
    }
    // Planned path.
    if setup.law == LawKind::Path {
        let pts = std::iter::once([setup.from.x, setup.from.y])
            .chain(setup.via.iter().map(|v| [v.0, v.1]))
            .chain(std::iter::once([setup.to.x, setup.to.y]));
        p.polyline(
            pts,
            &format!(r#"stroke="{PLANNED}" stroke-width="2" stroke-dasharray="8,5""#),
            "planned path",
        );
        for (i, v) in setup.via.iter().enumerate() {
            let fill = format!(r#"fill="{PLANNED}""#);
            p.dot([v.0, v.1], 4.0, &fill);
            p.text([v.0, v.1], 6.0, -6.0, &format!("VP{}", i + 1), &fill);
        }
    }
    // Vehicle outlines at intervals, start and goal.
    let traj = &run.trajectory;
    let total = traj.last().map(|s| s.t_s).unwrap_or(0.0);
    let every = (total / 10.0).max(1.0);
    let mut next = every;
    for s in traj {
        if s.t_s >= next {
            p.vehicle(
                g,
                Pose2::new(s.x_m, s.y_m, s.theta_rad),
                s.steer_rad,
                OUTLINE,
            );
            next += every;
        }
    }
    p.vehicle(g, setup.from, 0.0, START);
    p.vehicle(g, setup.to, 0.0, GOAL);
    // Trajectory of O_b, green forward / orange backward (a standstill
    // keeps the direction before it).
    let mut forward = true;
    let driven: Vec<([f64; 2], &str)> = traj
        .iter()
        .map(|s| {
            if s.v_mps.abs() >= 1e-3 {
                forward = s.v_mps > 0.0;
            }
            ([s.x_m, s.y_m], if forward { FORWARD } else { BACKWARD })
        })
        .collect();
    p.coloured_path(&driven, 2.5);
    p.dot([setup.from.x, setup.from.y], 5.0, r##"fill="#333""##);
    p.dot(
        [setup.to.x, setup.to.y],
        6.0,
        r##"fill="none" stroke="#2e8b57" stroke-width="2.5""##,
    );
    p.finish_with(170.0, |o, panel| strip_chart(o, panel, cfg, traj))
}

/// Speed (actual, set-point), steering and V against time.
fn strip_chart(o: &mut String, panel: Panel, cfg: &VehicleConfig, traj: &[Sample]) {
    let (left, cy0, cw, chart_h) = (panel.left, panel.top, panel.width, panel.height);
    let _ = writeln!(
        o,
        r##"<rect x="{left}" y="{cy0:.1}" width="{cw:.1}" height="{chart_h}" fill="#fff" stroke="#ccc"/>"##
    );
    let Some(last) = traj.last() else {
        return;
    };
    let tmax = last.t_s.max(1e-3);
    let vmax = cfg.limits.v_max_mps;
    let smax = cfg.limits.steer_max_rad;
    let tx = |t: f64| left + t / tmax * cw;
    let mid = cy0 + chart_h / 2.0;
    let vy = |v: f64| mid - v / vmax * (chart_h / 2.0 - 8.0);
    let sy = |d: f64| mid - d / smax * (chart_h / 2.0 - 8.0);
    let _ = writeln!(
        o,
        r##"<line x1="{left}" y1="{mid:.1}" x2="{:.1}" y2="{mid:.1}" stroke="#ddd"/>"##,
        left + cw
    );
    let line = |o: &mut String,
                f: &dyn Fn(&Sample) -> Option<(f64, f64)>,
                colour: &str,
                dash: &str| {
        let pts: Vec<String> = traj
            .iter()
            .filter_map(f)
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .map(|(x, y)| format!("{x:.1},{y:.1}"))
            .collect();
        if pts.len() >= 2 {
            let _ = writeln!(
                o,
                r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="1.5" stroke-dasharray="{dash}"/>"#,
                pts.join(" ")
            );
        }
    };
    line(o, &|s| Some((tx(s.t_s), vy(s.cmd_v_mps))), "#9467bd", "4,3");
    line(o, &|s| Some((tx(s.t_s), vy(s.v_mps))), "#1f77b4", "");
    line(o, &|s| Some((tx(s.t_s), sy(s.steer_rad))), "#8c564b", "");
    let vmax_v = traj.iter().filter_map(|s| s.v_value).fold(0.0f64, f64::max);
    if vmax_v > 0.0 {
        line(
            o,
            &|s| {
                s.v_value.map(|v| {
                    (
                        tx(s.t_s),
                        cy0 + chart_h - 6.0 - v / vmax_v * (chart_h - 12.0),
                    )
                })
            },
            "#d62728",
            "",
        );
    }
    let labels = [
        ("#1f77b4", format!("v (±{vmax} m/s)")),
        ("#9467bd", "v set-point".to_string()),
        ("#8c564b", format!("steering δ (±{smax} rad)")),
        ("#d62728", "V of eq. (16), scaled".to_string()),
    ];
    for (i, (c, t)) in labels.iter().enumerate() {
        if i == 3 && vmax_v <= 0.0 {
            continue;
        }
        let x = left + 10.0 + 190.0 * i as f64;
        let _ = writeln!(
            o,
            r##"<line x1="{x:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{c}" stroke-width="2"/><text x="{:.1}" y="{:.1}" font-size="11" fill="#333">{t}</text>"##,
            cy0 + 14.0,
            x + 18.0,
            cy0 + 14.0,
            x + 22.0,
            cy0 + 18.0
        );
    }
    let _ = writeln!(
        o,
        r##"<text x="{:.1}" y="{:.1}" font-size="11" fill="#777" text-anchor="end">t = {tmax:.1} s</text><text x="{left}" y="{:.1}" font-size="11" fill="#777">t = 0</text>"##,
        left + cw,
        cy0 + chart_h + 16.0,
        cy0 + chart_h + 16.0
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_command_line_shapes() {
        let p = parse_pose("1,2,90deg").unwrap();
        assert!((p.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(parse_pose("1, 2, 0.5").unwrap(), Pose2::new(1.0, 2.0, 0.5));
        assert!(parse_pose("1,2").is_err());
        assert!(parse_pose("1,2,nan").is_err());
        assert!(parse_point("3,4deg").is_err());
        assert!(parse_disk("1,1,0").is_err());
        assert_eq!(parse_disk("1,1,0.3").unwrap().r_m, 0.3);
    }

    /// `--gains` overrides obey the rules of vehicle.toml, and the error
    /// names the key and its line (before: only the control parameters'
    /// cross-checks ran, without a line). `--duration 1e300` saturated to
    /// u64::MAX microseconds: a run that never ended unless the goal was
    /// reached, its trajectory growing; now at most a day.
    #[test]
    fn gains_that_break_the_config_rules_are_an_error_not_a_panic() {
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            args: SimulateArgs,
        }
        let file =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config/vehicle.toml");
        let parse = |gains: &str, duration: &str| {
            <Cli as clap::Parser>::try_parse_from([
                "simulate",
                "--law",
                "avoid",
                "--to",
                "3,0.5,0",
                "--gains",
                gains,
                "--duration",
                duration,
                "--config",
                file.to_str().unwrap(),
            ])
            .unwrap()
            .args
        };
        let e = simulate(&parse("v_min_mps=5", "5")).unwrap_err();
        assert!(
            format!("{e:#}").contains("key `control.v_min_mps`"),
            "{e:#}"
        );
        let e = simulate(&parse("kappa=12", "1e300")).unwrap_err();
        assert!(e.to_string().contains("--duration"), "{e}");
    }

    fn setup(law: LawKind, from: Pose2, to: Pose2) -> Setup {
        Setup {
            law,
            from,
            to,
            via: Vec::new(),
            obstacles: Vec::new(),
            direction: None,
            obstacles_from: ObstacleSource::Scan,
            duration_s: 40.0,
            seed: 7,
            noise: true,
        }
    }

    /// The run is the action process's core, its protection included: a box
    /// behind a truck sent backward (seen on the way in) stops it in the
    /// rear protection, short of the box. The laws alone, as simulate wired
    /// them before, drove into it.
    #[test]
    fn a_box_behind_stops_the_run_in_the_cores_rear_protection() {
        let cfg = crate::control::testutil::vehicle_config();
        let mut s = setup(
            LawKind::Configuration,
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(-5.0, 0.0, 0.0),
        );
        s.obstacles = vec![Obstacle {
            x_m: -3.5,
            y_m: 0.0,
            r_m: 0.3,
        }];
        let r = run(&cfg, &s).unwrap();
        let sum = &r.summary;
        assert_eq!(sum.direction, Direction::Backward, "{sum}");
        assert!(!sum.reached && !sum.collided, "{sum}");
        assert!(sum.protective_steps > 0, "{sum}");
        assert!(
            r.trajectory
                .iter()
                .any(|t| t.protective == ProtectiveStop::FieldRear.label()),
            "{sum}"
        );
        let moved = r.trajectory.iter().map(|t| -t.x_m).fold(0.0, f64::max);
        assert!(moved > 0.5, "it reversed toward the box first ({moved} m)");
        // It reversed at the rear protection's cap, not at v_max.
        let fastest = r
            .trajectory
            .iter()
            .map(|t| -t.cmd_v_mps)
            .fold(0.0, f64::max);
        assert!(
            fastest <= cfg.safety.reverse_max_mps() + 1e-9,
            "reversed at {fastest} m/s"
        );
    }

    /// What the summary and the trajectory say of the law comes from the
    /// core's tick: the direction it chose, the moving goal along the route.
    /// The route behind was seen before the run, so the reversal is not
    /// refused as unseen.
    /// A path 3 m straight behind the truck, run.
    fn path_behind() -> (VehicleConfig, Setup, Run) {
        let cfg = crate::control::testutil::vehicle_config();
        let s = setup(
            LawKind::Path,
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(-3.0, 0.0, 0.0),
        );
        let r = run(&cfg, &s).unwrap();
        (cfg, s, r)
    }

    #[test]
    fn a_path_behind_is_driven_backward_from_the_cores_status() {
        let (_, _, r) = path_behind();
        let sum = &r.summary;
        assert!(sum.reached, "{sum}");
        assert_eq!(sum.direction, Direction::Backward, "{sum}");
        assert_eq!(sum.protective_steps, 0, "{sum}");
        let first = r.trajectory.first().unwrap();
        let last = r.trajectory.last().unwrap();
        assert!(first.goal_x_m > -1.0, "the goal starts near the truck");
        assert!((last.goal_x_m + 3.0).abs() < 0.05, "{}", last.goal_x_m);
        assert!(last.est_x_m.is_finite(), "the estimate is the core's");
    }

    #[test]
    fn the_picture_of_a_run_is_well_formed_and_shows_its_direction() {
        let (cfg, s, r) = path_behind();
        let pic = svg(&cfg, &s, &r);
        let names = shared::plot::check_xml(&pic).unwrap_or_else(|e| panic!("{e}\n{pic}"));
        for label in ["trajectory, backward", "planned path, via points", "t = 0"] {
            assert!(pic.contains(label), "{label} missing");
        }
        // Driven backward all the way: every run of the trajectory is orange.
        let runs: Vec<&str> = pic
            .lines()
            .filter(|l| l.starts_with("<polyline") && l.contains(r#"stroke-width="2.5""#))
            .collect();
        assert!(!runs.is_empty(), "no trajectory");
        assert!(runs.iter().all(|l| l.contains("#ff7f0e")), "{runs:?}");
        // Start, goal and the outlines every few seconds.
        assert!(names.iter().filter(|n| *n == "polygon").count() >= 3);
    }

    #[test]
    fn gains_overrides_are_checked() {
        let mut cfg = crate::control::testutil::vehicle_config();
        apply_gains(&mut cfg, "k_v1=0.5,k_v2=1.5").unwrap();
        assert_eq!(cfg.control.k_v1, 0.5);
        assert!(ControlParams::from_config(&cfg).is_ok());
        apply_gains(&mut cfg, "k_v2=0.9").unwrap();
        assert!(ControlParams::from_config(&cfg).is_err(), "k_v2 < 2 k_v1");
        assert!(apply_gains(&mut cfg, "bogus=1").is_err());
        assert!(apply_gains(&mut cfg, "k_v1=-1").is_err());
        assert!(apply_gains(&mut cfg, "fix_gain=2").is_err());
    }
}
