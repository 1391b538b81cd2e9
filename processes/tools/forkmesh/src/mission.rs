//! `forkmesh up --mission`: run one mission on the mesh and follow it to its
//! end. The supervisor runs in a thread of its own (iceoryx2 nodes and ports
//! are not Send, so each thread makes its own); this thread watches
//! deliberative/plan, sequencer/state, resource/vehicle and sim/truth, shows a
//! progress line, plays the operator who resets after an e-stop
//! (sequencer/operator, reflexive/motor_command), and at the end stops the
//! mesh and writes the JSON summary and the SVG picture. It fails (exit 1)
//! unless every task was done.

pub mod bench;
mod summary;
mod svg;

use crate::operator::ResetButton;
use crate::up::UpArgs;
use anyhow::{Context, Result, bail};
use shared::clock::now_ns;
use shared::config::{EventKind, Mission, SET_ENV, VehicleConfig};
use shared::ipc::{Domain, Mesh, Sub};
use shared::map::Map;
use shared::msg::{Plan, SequencerState, SimTruth, StepKind, VehicleState};
use shared::topics;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use summary::{End, Host, Recorder, Restart, RunInfo, SensorPeriods, Summary};

const TICK: Duration = Duration::from_millis(20);

pub fn run(args: UpArgs) -> Result<()> {
    // Before anything starts (`Duration::from_secs_f64(inf)` panicked later,
    // with the mesh up).
    let timeout = crate::args::seconds(&args.timeout_s.to_string())
        .map_err(|e| anyhow::anyhow!("--timeout-s: {e}"))?;
    let mission_file = args.mission.clone().context("no --mission given")?;
    let mission = Mission::load(&mission_file)?;
    let map_file = args.map.clone().or_else(|| mission.map.clone());
    point_children_at(
        &mission_file,
        map_file.as_deref(),
        args.map.is_some(),
        args.sensors,
    )?;
    let (cfg, domain) = crate::load()?;
    // Before any port is opened: a mission never starts in the domain of a
    // running mesh (its task would go to that mesh).
    let launch = supervisor::Launch::claim(&domain, args.sim)?;
    let map_file = map_file.unwrap_or_else(|| cfg.site.map.clone());
    let map = Map::load(&map_file)?;
    check_tasks(&mission, &mission_file, &map, &map_file)?;
    let sensors = SensorPeriods {
        nav200_poll_ms: cfg.sensors.nav200_poll_ms,
        camera_rate_hz: camera::CameraConfig::load_for(&cfg)?.rate_hz,
        lrf_scan_skip: cfg.sensors.lrf_scan_skip,
    };
    let loadavg_start = loadavg();
    tracing::info!(
        "mission `{}` from {}: {} task(s), {} event(s), map {}",
        mission.name,
        mission_file.display(),
        mission.tasks.len(),
        mission.events.len(),
        map_file.display()
    );

    let started = Instant::now();
    let mut recorder = Recorder::new();
    recorder.limits = Some(summary::Limits {
        v_max_mps: cfg.limits.v_max_mps,
        v_dock_mps: cfg.mission.v_dock_mps,
        accel_mps2: cfg.limits.accel_max_mps2,
    });
    let stop = Arc::new(AtomicBool::new(false));
    // Our subscribers exist before the supervisor starts a child, so no
    // transition and no plan goes by unseen.
    let ports = Ports::open(&domain, &cfg, &mission)?;
    let supervisor = {
        let opts = supervisor::Options {
            sim: args.sim,
            mesh_file: args.mesh.clone(),
            history_file: args.history.clone(),
            stop: Some(stop.clone()),
            launch,
            record: args.record.clone(),
            fleet: args.fleet,
        };
        let domain = domain.clone();
        std::thread::Builder::new()
            .name("supervisor".into())
            .spawn(move || supervisor::supervise(opts, &domain))
            .context("start the supervisor's thread")?
    };
    let end = follow(
        &ports,
        &mut recorder,
        &mission,
        &stop,
        &supervisor,
        Duration::from_secs_f64(timeout),
    );
    let loadavg_end = loadavg();
    // Our ports go before the supervisor removes the domain's files.
    drop(ports);
    stop.store(true, Ordering::SeqCst);
    let (history, mesh_error) = match supervisor.join() {
        Ok(Ok(history)) => (history, None),
        Ok(Err(e)) => (Vec::new(), Some(e)),
        Err(_) => (Vec::new(), Some(anyhow::anyhow!("the supervisor panicked"))),
    };
    let end = match (end?, &mesh_error) {
        (End::MeshStopped(_), Some(e)) => End::MeshStopped(format!("{e:#}")),
        (end, _) => end,
    };

    let summary = recorder.summary(
        &mission,
        &map,
        RunInfo {
            end,
            elapsed_s: started.elapsed().as_secs_f64(),
            restarts: history
                .into_iter()
                .map(|d| Restart {
                    process: d.process,
                    at_s: d.at_s,
                    cause: d.cause,
                    downtime_s: d.downtime_s,
                })
                .collect(),
            sensors,
            host: Host {
                nproc: std::thread::available_parallelism().map_or(0, |n| n.get()),
                loadavg_start,
                loadavg_end,
            },
        },
    );
    let out = |given: &Option<PathBuf>, ext: &str| {
        given.clone().unwrap_or_else(|| {
            PathBuf::from("target/forkmesh").join(format!("{}.{ext}", mission.name))
        })
    };
    let (json_file, svg_file) = (out(&args.summary, "json"), out(&args.svg, "svg"));
    write(&json_file, &serde_json::to_string_pretty(&summary)?)?;
    let picture = svg::render(&svg::Scene {
        title: title(&summary),
        map: &map,
        events: &mission.events,
        plans: &recorder.paths,
        driven: &recorder.driven,
        pallets_start: recorder.pallets_start(),
        pallets_final: recorder.pallets_final(),
    });
    write(&svg_file, &picture)?;
    print!("{}", report(&summary, &json_file, &svg_file));
    if let Some(e) = mesh_error {
        return Err(e.context("the supervisor"));
    }
    if !summary.completed {
        bail!("mission `{}` {}", summary.mission, summary.end);
    }
    Ok(())
}

/// Make the children see the mission and its map: `site.mission` and
/// `site.map` appended to `FORKMESH_SET` (later entries win), before this
/// process loads its configuration and before any child is spawned. A map
/// given on the command line also overrides the mission's own `map`, which
/// the simulator and the deliberative layer prefer to `site.map`.
fn point_children_at(
    mission: &Path,
    map: Option<&Path>,
    map_from_cli: bool,
    sensors: crate::up::SensorProfile,
) -> Result<()> {
    // The sensor profile first: the operator's own FORKMESH_SET wins over it.
    let profile = sensors.overrides().join("; ");
    let mut entries = vec![format!("site.mission={}", toml_string(mission)?)];
    if let Some(map) = map {
        entries.push(format!("site.map={}", toml_string(map)?));
        if map_from_cli {
            entries.push(format!("mission:map={}", toml_string(map)?));
        }
    }
    let old = std::env::var(SET_ENV).unwrap_or_default();
    let value = [profile.as_str(), old.trim(), &entries.join("; ")]
        .iter()
        .filter(|e| !e.is_empty())
        .copied()
        .collect::<Vec<_>>()
        .join("; ");
    // SAFETY: called first thing in `forkmesh up --mission`, before any
    // thread is started (no iceoryx2 node yet, logging spawns none), so no
    // other thread reads the environment while it changes.
    unsafe {
        std::env::set_var(SET_ENV, value);
    }
    Ok(())
}

/// A path as a TOML string for `FORKMESH_SET`, whose entries `;` separates.
fn toml_string(p: &Path) -> Result<String> {
    let s = p
        .to_str()
        .with_context(|| format!("{}: not UTF-8", p.display()))?;
    if s.contains(';') {
        bail!("{s}: a path with `;` cannot go through {SET_ENV}");
    }
    Ok(serde_json::to_string(s)?)
}

/// Every task's pallet and stations are on the map: else the deliberative
/// layer refuses the task and the run would only time out.
fn check_tasks(mission: &Mission, file: &Path, map: &Map, map_file: &Path) -> Result<()> {
    for (i, t) in mission.tasks.iter().enumerate() {
        for (key, station) in [("from", &t.from), ("to", &t.to)] {
            if map.station(station).is_none() {
                bail!(
                    "{}: key `task[{i}].{key}`: station `{station}` is not on the map {}",
                    file.display(),
                    map_file.display()
                );
            }
        }
        if i == 0 && !map.pallets.iter().any(|p| p.name == t.pallet) {
            bail!(
                "{}: key `task[{i}].pallet`: pallet `{}` is not on the map {}",
                file.display(),
                t.pallet,
                map_file.display()
            );
        }
    }
    Ok(())
}

/// This thread's node and ports.
struct Ports {
    mesh: Mesh,
    plans: Sub<Plan>,
    states: Sub<SequencerState>,
    truth: Sub<SimTruth>,
    vehicle: Sub<VehicleState>,
    /// Only when the mission has the runner press it.
    reset: Option<ResetButton>,
}

impl Ports {
    fn open(domain: &Domain, cfg: &VehicleConfig, mission: &Mission) -> Result<Self> {
        let mesh = Mesh::open("mission", domain)?;
        // What a killed run left behind goes before we open services.
        mesh.cleanup_dead_nodes();
        let reset = if Operator::new(mission).plays() {
            Some(ResetButton::new(&mesh, cfg)?)
        } else {
            None
        };
        Ok(Self {
            plans: mesh.subscriber(topics::PLAN)?,
            states: mesh.subscriber(topics::SEQUENCER_STATE)?,
            truth: mesh.subscriber(topics::SIM_TRUTH)?,
            vehicle: mesh.subscriber(topics::VEHICLE)?,
            reset,
            mesh,
        })
    }
}

/// Watch the mission until it ends, by itself or not.
fn follow(
    ports: &Ports,
    rec: &mut Recorder,
    mission: &Mission,
    stop: &AtomicBool,
    supervisor: &std::thread::JoinHandle<Result<Vec<supervisor::Death>>>,
    timeout: Duration,
) -> Result<End> {
    let start = Instant::now();
    let start_ns = now_ns();
    let since_start = |stamp_ns: u64| {
        if stamp_ns >= start_ns {
            (stamp_ns - start_ns) as f64 * 1e-9
        } else {
            start.elapsed().as_secs_f64()
        }
    };
    let mut operator = Operator::new(mission);
    let mut progress = Progress::new();
    let mut seen_transitions = None;
    let end = loop {
        if !ports.mesh.sleep(TICK) {
            // The signal came to this thread's node: pass it on.
            stop.store(true, Ordering::SeqCst);
            break End::Interrupted;
        }
        if stop.load(Ordering::SeqCst) {
            break End::Interrupted;
        }
        if supervisor.is_finished() {
            break End::MeshStopped("the supervisor ended".into());
        }
        for s in ports.states.drain()? {
            if let Some(line) = transition_line(seen_transitions, &s) {
                // The sequencer's own line goes to its log file; the
                // terminal gets this one, in place of the live line, which
                // is drawn again below it.
                tracing::info!("{:6.1} s  {line}", since_start(s.stamp_ns));
            }
            seen_transitions = Some(s.transitions);
            rec.sequencer(&s, since_start(s.stamp_ns));
        }
        if let Some(p) = ports.plans.latest()? {
            rec.plan(&p, since_start(p.stamp_ns));
        }
        if let Some(t) = ports.truth.latest()? {
            rec.truth(&t);
        }
        if let Some(v) = ports.vehicle.latest()? {
            rec.vehicle(&v);
            operator.vehicle(v.estop, Instant::now());
        }
        if operator.due(Instant::now())
            && let (Some(button), Some(v)) = (&ports.reset, rec.last_vehicle())
        {
            tracing::info!("the operator resets after the e-stop");
            button.press(v.fork_m)?;
        }
        let elapsed = start.elapsed();
        progress.show(elapsed, rec);
        if let Some(end) = rec.end() {
            break end;
        }
        if elapsed >= timeout {
            break End::Timeout(timeout.as_secs_f64());
        }
    };
    progress.clear();
    Ok(end)
}

/// A sequencer sample with a transition not shown yet: `from -> to: reason`
/// (`from` is the state before the last transition, so one missed between
/// two samples still shows where it came from).
fn transition_line(seen: Option<u64>, s: &SequencerState) -> Option<String> {
    if seen == Some(s.transitions) || s.transitions == 0 {
        return None;
    }
    use shared::msg::SeqState;
    Some(format!(
        "{} -> {}: {}",
        SeqState::label_of(s.previous),
        SeqState::label_of(s.state),
        shared::msg::text(&s.reason)
    ))
}

/// The operator of the mission's e-stop events: the k-th release of the
/// e-stop is followed by a reset `reset_after_s` later, when the k-th e-stop
/// event gives one (without, the reset is left to `forkmesh reset`).
struct Operator {
    resets: Vec<Option<f64>>,
    releases: usize,
    pressed: bool,
    due: Option<Instant>,
}

impl Operator {
    fn new(mission: &Mission) -> Self {
        Self {
            resets: mission
                .events
                .iter()
                .filter(|e| e.kind == EventKind::Estop)
                .map(|e| e.reset_after_s)
                .collect(),
            releases: 0,
            pressed: false,
            due: None,
        }
    }

    /// Will it ever press the reset?
    fn plays(&self) -> bool {
        self.resets.iter().any(Option::is_some)
    }

    fn vehicle(&mut self, estop: bool, now: Instant) {
        if self.pressed && !estop {
            if let Some(after) = self.resets.get(self.releases).copied().flatten() {
                tracing::info!("e-stop released: the operator resets in {after} s");
                self.due = Some(now + Duration::from_secs_f64(after));
            }
            self.releases += 1;
        }
        self.pressed = estop;
    }

    /// Time to press the reset (once per release).
    fn due(&mut self, now: Instant) -> bool {
        if self.due.is_some_and(|t| now >= t) {
            self.due = None;
            return true;
        }
        false
    }
}

/// The live progress line: redrawn in place on a terminal, one line every
/// two seconds otherwise (a log file).
struct Progress {
    tty: bool,
    last: Option<Instant>,
}

impl Progress {
    fn new() -> Self {
        Self {
            tty: std::io::stderr().is_terminal(),
            last: None,
        }
    }

    fn show(&mut self, elapsed: Duration, rec: &Recorder) {
        let every = if self.tty {
            Duration::from_millis(250)
        } else {
            Duration::from_secs(2)
        };
        if self.last.is_some_and(|t| t.elapsed() < every) {
            return;
        }
        self.last = Some(Instant::now());
        let line = progress_line(elapsed.as_secs_f64(), rec);
        let mut err = std::io::stderr().lock();
        if self.tty {
            // Cut to the terminal's width: a wrapped line is not redrawn in place.
            let line: String = line.chars().take(terminal_columns()).collect();
            let _ = write!(err, "\r{line}\x1b[K");
            // While we hold stderr's lock: a log line erases it first.
            shared::logging::LIVE_LINE.store(true, Ordering::SeqCst);
        } else {
            let _ = writeln!(err, "{line}");
        }
        let _ = err.flush();
    }

    /// End the line in place, before the report.
    fn clear(&mut self) {
        let mut err = std::io::stderr().lock();
        if shared::logging::LIVE_LINE.swap(false, Ordering::SeqCst) {
            let _ = writeln!(err);
        }
    }
}

/// The width of the terminal on stderr (80 when it cannot be told).
fn terminal_columns() -> usize {
    let mut size = libc::winsize {
        ws_row: 0,
        ws_col: 0,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    // SAFETY: TIOCGWINSZ writes a winsize into the struct we own.
    let ok = unsafe { libc::ioctl(libc::STDERR_FILENO, libc::TIOCGWINSZ, &mut size) } == 0;
    if ok && size.ws_col > 0 {
        usize::from(size.ws_col) - 1
    } else {
        80
    }
}

fn progress_line(t_s: f64, rec: &Recorder) -> String {
    let Some(s) = rec.last_state() else {
        return format!("{t_s:6.1} s  waiting for the sequencer");
    };
    let plan = rec.last_plan();
    let steps = plan.map_or(0, |p| p.step_count);
    let total = plan.map_or(0, |p| p.tasks_total);
    let (v, fork, loaded) = rec.last_vehicle().map_or((f64::NAN, f64::NAN, false), |v| {
        (v.speed_mps, v.fork_m, v.loaded)
    });
    format!(
        "{t_s:6.1} s  {:<21} step {}/{steps} {:<7} task {}/{total}  v {v:5.2} m/s  fork {fork:4.2} m  {}  left {:5.1} m  replans {}  collisions {}",
        rec.seq_state().label(),
        u32::from(s.step_index) + 1,
        StepKind::label_of(s.step_kind),
        s.task_id,
        if loaded { "loaded" } else { "empty " },
        s.distance_left_m,
        plan.map_or(0, |p| p.replans),
        rec.collisions()
    )
}

fn title(s: &Summary) -> String {
    let time = match (s.mission_time_s, s.time_ratio) {
        (Some(t), Some(r)) => format!(
            "mission {t:.1} s vs lower bound {:.1} s (x{r:.2})",
            s.lower_bound_time_s
        ),
        _ => format!(
            "lower bound {:.1} s, run {:.1} s",
            s.lower_bound_time_s, s.wall_time_s
        ),
    };
    format!(
        "{}: {} ({}/{} tasks), {time}",
        s.mission, s.end, s.tasks_completed, s.tasks_total
    )
}

/// The human summary.
fn report(s: &Summary, json: &Path, svg: &Path) -> String {
    let opt = |v: Option<f64>, unit: &str, digits: usize| {
        v.map_or("-".to_string(), |v| format!("{v:.digits$} {unit}"))
    };
    let trace: Vec<String> = s
        .fsm_trace
        .iter()
        .map(|e| format!("{} {:.1}", e.state, e.t_s))
        .collect();
    let restarts = if s.restarts.is_empty() {
        "none".to_string()
    } else {
        s.restarts
            .iter()
            .map(|r| {
                format!(
                    "{} at {:.1} s ({}), down {}",
                    r.process,
                    r.at_s,
                    r.cause,
                    opt(r.downtime_s, "s", 2)
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    };
    let mut out = format!("mission `{}`: {}\n", s.mission, s.end);
    let mut row = |k: &str, v: String| out.push_str(&format!("  {k:<14}{v}\n"));
    row("tasks", format!("{}/{}", s.tasks_completed, s.tasks_total));
    row(
        "mission time",
        format!(
            "{} (lower bound {:.1} s, ratio {}; with acceleration and docking {}, ratio {}), run {:.1} s",
            opt(s.mission_time_s, "s", 1),
            s.lower_bound_time_s,
            s.time_ratio.map_or("-".into(), |r| format!("{r:.2}")),
            opt(s.kinematic_bound_time_s, "s", 1),
            s.kinematic_ratio.map_or("-".into(), |r| format!("{r:.2}")),
            s.wall_time_s
        ),
    );
    row(
        "path",
        format!(
            "planned {:.1} m, driven {:.1} m",
            s.path_length_m, s.driven_length_m
        ),
    );
    let clearance = |c: &Option<summary::Clearance>| {
        c.map_or("-".to_string(), |c| {
            format!("{:.3} m at ({:.2}, {:.2}) {}", c.m, c.x_m, c.y_m, c.state)
        })
    };
    row(
        "collisions",
        format!(
            "{} (pallet strikes {}), min clearance {}",
            s.collisions,
            s.pallet_strikes,
            clearance(&s.min_clearance)
        ),
    );
    row(
        "clearance",
        format!(
            "travelling {}, docking {}",
            clearance(&s.min_clearance_travelling),
            clearance(&s.min_clearance_docking)
        ),
    );
    for t in &s.tasks {
        row(
            &format!("task {}", t.task_id),
            format!(
                "{} {} -> {}: {}, {} off `{}`, heading {}, height {}, engagements {} ({} missed), {}",
                t.pallet,
                t.from,
                t.to,
                if t.completed { "done" } else { "not done" },
                opt(t.position_error_m, "m", 3),
                t.to,
                opt(t.heading_error_rad, "rad", 4),
                opt(t.height_error_m, "m", 3),
                t.engage_attempts,
                t.missed_engagements,
                opt(t.time_s, "s", 1)
            ),
        );
    }
    row(
        "replans",
        format!(
            "{}, engagements {} ({} missed)",
            s.replans, s.engage_attempts, s.missed_engagements
        ),
    );
    row("restarts", restarts);
    row("trace", trace.join(" > "));
    row("summary", json.display().to_string());
    row("picture", svg.display().to_string());
    out
}

fn write(file: &Path, text: &str) -> Result<()> {
    if let Some(dir) = file.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    }
    std::fs::write(file, text).with_context(|| format!("write {}", file.display()))
}

/// /proc/loadavg's three averages (zeros if it cannot be read).
fn loadavg() -> [f64; 3] {
    let text = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let mut out = [0.0; 3];
    for (slot, v) in out.iter_mut().zip(text.split_whitespace()) {
        *slot = v.parse().unwrap_or(0.0);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_transition_is_shown_once_with_where_it_came_from() {
        use shared::msg::SeqState;
        let mut s = SequencerState {
            transitions: 0,
            ..Default::default()
        };
        assert_eq!(transition_line(None, &s), None, "no transition yet");
        s.transitions = 1;
        s.previous = SeqState::Idle as u8;
        s.state = SeqState::Planning as u8;
        shared::msg::set_text(&mut s.reason, "task 1");
        assert_eq!(
            transition_line(None, &s).as_deref(),
            Some("idle -> planning: task 1")
        );
        assert_eq!(transition_line(Some(1), &s), None, "shown already");
        // Two transitions between samples: the last one, from its state.
        s.transitions = 3;
        assert!(transition_line(Some(1), &s).is_some());
    }

    fn mission(text: &str) -> Mission {
        let src = shared::config::Source::from_text(Path::new("m.toml"), text);
        src.parse(&[]).unwrap()
    }

    #[test]
    fn the_operator_resets_after_each_release_that_asks_for_it() {
        let m = mission(
            r#"name = "e"
[[event]]
kind = "estop"
for_s = 2.0
reset_after_s = 1.5
[[event]]
kind = "estop"
for_s = 2.0
"#,
        );
        let mut op = Operator::new(&m);
        assert!(op.plays());
        let t0 = Instant::now();
        op.vehicle(false, t0);
        op.vehicle(true, t0);
        assert!(!op.due(t0 + Duration::from_secs(9)), "not while pressed");
        op.vehicle(false, t0);
        assert!(!op.due(t0 + Duration::from_secs(1)));
        assert!(op.due(t0 + Duration::from_secs(2)));
        assert!(!op.due(t0 + Duration::from_secs(3)), "once");
        // The second e-stop has no reset_after_s: left to the operator.
        op.vehicle(true, t0);
        op.vehicle(false, t0);
        assert!(!op.due(t0 + Duration::from_secs(60)));
    }

    #[test]
    fn paths_go_into_forkmesh_set_as_toml_strings() {
        assert_eq!(
            toml_string(Path::new("config/missions/paper.toml")).unwrap(),
            "\"config/missions/paper.toml\""
        );
        assert!(toml_string(Path::new("a;b.toml")).is_err());
        let o = shared::config::parse_overrides(
            &format!(
                "site.mission={}",
                toml_string(Path::new("x y.toml")).unwrap()
            ),
            "vehicle",
        )
        .unwrap();
        assert_eq!(o, vec![("site.mission".into(), "\"x y.toml\"".into())]);
    }
}
