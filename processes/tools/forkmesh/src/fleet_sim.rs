//! `forkmesh fleet world` and `forkmesh fleet sim`: several trucks in one
//! simulated world. `world` is the simulator of N vehicles (sim::run_world):
//! each vehicle's devices in its own folder, its sim/truth in its own
//! domain. `sim` starts the world, one `forkmesh up --fleet` supervisor per
//! vehicle (no simulator of its own, pointed at its devices) and the fleet
//! manager, gives the manager the mission's tasks once every vehicle has
//! joined, follows them to their end and prints a summary per task and per
//! vehicle; every child is stopped and its files removed at the end, on
//! Ctrl-C too.

use anyhow::{Context, Result, bail};
use clap::Args;
use fleet::vda5050 as v;
use fleet_link::manager::{Client, Status, TaskAsk};
use shared::config::{Mission, VehicleConfig};
use shared::geometry::Pose2;
use shared::ipc::{Domain, Mesh};
use shared::map::Map;
use shared::topics;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Vehicle `i` (from 1) of a fleet simulation.
pub fn serial(i: usize) -> String {
    format!("fm{i:02}")
}

/// The domain of vehicle `serial` under the world's prefix.
pub fn vehicle_domain(prefix: &str, serial: &str) -> Result<Domain> {
    Ok(Domain::new(format!("{prefix}{serial}_"))?)
}

/// Where each truck starts: truck i (from 1) at the map's station
/// `park<i>`, O_b on the station, heading its theta_rad.
pub fn starts(map: &Map, map_file: &Path, n: usize) -> Result<Vec<Pose2>> {
    (1..=n)
        .map(|i| {
            let name = format!("park{i}");
            let s = map.station(&name).with_context(|| {
                format!(
                    "{}: no station `{name}` for truck {i} to start at (a fleet map has \
                     park1 .. parkN)",
                    map_file.display()
                )
            })?;
            Ok(Pose2::new(s.x_m, s.y_m, s.theta_rad))
        })
        .collect()
}

#[derive(Args, Debug)]
pub struct WorldArgs {
    /// The map (with stations park1 .. parkN, where the trucks start).
    #[arg(long)]
    pub map: PathBuf,
    /// The vehicles' serial numbers, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub vehicles: Vec<String>,
    /// Vehicle S's domain is `<prefix>S_`.
    #[arg(long)]
    pub prefix: String,
    /// Vehicle S's device links are in DIR/S (nav200, lrf, plc).
    #[arg(long)]
    pub devices: PathBuf,
}

/// `forkmesh fleet world`: the simulator of several trucks.
pub fn world(args: &WorldArgs) -> Result<()> {
    shared::logging::init_process("world");
    supervisor::die_with_parent();
    let cfg = VehicleConfig::load_default().context("load the vehicle configuration")?;
    let map = Map::load(&args.map)?;
    let starts = starts(&map, &args.map, args.vehicles.len())?;
    let mut trucks = Vec::new();
    // The world is each truck's simulator: it holds the simulator's lock in
    // every truck's domain, so a second world (or `forkmesh run sim`) with
    // the same prefix is refused before it replaces a device link; the
    // trucks' supervisors (`up --fleet`, no simulator of their own) start
    // beside it (`Launch::claim`).
    let mut _locks = Vec::new();
    for (i, (serial, start)) in args.vehicles.iter().zip(starts).enumerate() {
        let domain = vehicle_domain(&args.prefix, serial)?;
        _locks.push(
            shared::lock::acquire(&domain, shared::lock::SIM).map_err(|e| match e {
                shared::lock::LockError::Held { pid, .. } => anyhow::anyhow!(
                    "truck {serial}'s simulator already runs in domain {} as pid {pid}; \
                     not starting a second world",
                    domain.prefix
                ),
                e => e.into(),
            })?,
        );
        let dir = args.devices.join(serial);
        let mut c = cfg.clone();
        c.sim.devices_dir = dir.clone();
        c.serial.nav200.path = dir.join("nav200");
        c.serial.lrf.path = dir.join("lrf");
        c.serial.plc.path = dir.join("plc");
        c.site.map = args.map.clone();
        // Each truck's sensors their own noise.
        c.sim.seed ^= (i as u64 + 1) * 0x9e37_79b9;
        tracing::info!(
            "truck {serial} at ({:.2}, {:.2}, {:.2}) in domain {}, devices in {}",
            start.x,
            start.y,
            start.theta,
            domain.prefix,
            dir.display()
        );
        trucks.push(sim::WorldTruck {
            cfg: c,
            domain,
            start,
        });
    }
    sim::run_world(map, trucks)
}

#[derive(Args, Debug)]
pub struct SimArgs {
    /// How many trucks (each starts at the map's park<i>).
    #[arg(long, default_value_t = 3)]
    pub vehicles: usize,
    /// The mission: its `[[task]]`s go to the fleet manager.
    #[arg(long, default_value = "config/missions/fleet.toml")]
    pub mission: PathBuf,
    /// The map (default: the mission's).
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Give up after this long, s.
    #[arg(long, default_value_t = 1800.0)]
    pub timeout_s: f64,
    /// Write the summary as JSON here too.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// The run's folder: logs, devices, the manager's messages (default
    /// target/forkmesh/fleet-sim-<pid>).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Keep the run's folder instead of removing it at the end.
    #[arg(long)]
    pub keep: bool,
    /// SIGKILL a truck's whole mesh (its supervisor and every child) this
    /// many seconds after the tasks were given, e.g. `fm02@20`; repeatable.
    /// The summary says when the manager saw it lost and what became of
    /// its tasks.
    #[arg(long, value_name = "SERIAL@S")]
    pub kill: Vec<String>,
    /// Write the picture of the run here too (every truck's driven path, the
    /// pallets where they started and ended); it is always in the run's
    /// folder as fleet.svg.
    #[arg(long)]
    pub svg: Option<PathBuf>,
}

/// The picture of a fleet run: the map, each truck's driven path in a
/// colour of its own (named in the legend), the pallets where they stood
/// at the start and where they are at the end.
fn picture(title: &str, map: &Map, tracks: &[shared::plot::TruckPath], end: &[[f64; 3]]) -> String {
    use shared::plot::{Bounds, PalletStyle, Plot, Scale};
    let mut bounds = Bounds::new();
    bounds.add_map(map);
    for t in tracks {
        bounds.add_all(t.points.iter().copied());
    }
    let mut p = Plot::new(title, "", bounds.padded(0.5), Scale::PxPerM(20.0));
    p.map(map);
    p.trucks(tracks);
    for pallet in &map.pallets {
        if let Some(s) = map.station(&pallet.station) {
            p.pallet([s.x_m, s.y_m, s.theta_rad], PalletStyle::Start);
        }
    }
    for &pose in end {
        p.pallet(pose, PalletStyle::End);
    }
    p.finish()
}

/// `--kill SERIAL@S` of a run of these trucks.
fn parse_kill(arg: &str, serials: &[String]) -> Result<(String, f64)> {
    let (serial, at) = arg
        .split_once('@')
        .with_context(|| format!("--kill {arg}: SERIAL@SECONDS, e.g. fm02@20"))?;
    if !serials.iter().any(|s| s == serial) {
        bail!(
            "--kill {arg}: no truck `{serial}` in this run ({})",
            serials.join(", ")
        );
    }
    let at = crate::args::seconds(at).map_err(|e| anyhow::anyhow!("--kill {arg}: {e}"))?;
    Ok((serial.to_string(), at))
}

/// The children of a run, stopped (SIGTERM, then SIGKILL) when dropped, and
/// the run's folder and domains removed.
struct Run {
    dir: PathBuf,
    keep: bool,
    children: Vec<(String, Child)>,
    domains: Vec<Domain>,
}

impl Run {
    fn spawn(&mut self, label: &str, cmd: &mut Command) -> Result<()> {
        let log = std::fs::File::create(self.dir.join(format!("{label}.log")))?;
        let child = cmd
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| format!("start {label}"))?;
        self.children.push((label.to_string(), child));
        Ok(())
    }

    /// A child that ended by itself (its label and status).
    fn exited(&mut self) -> Option<String> {
        self.children.iter_mut().find_map(|(l, c)| {
            c.try_wait()
                .ok()
                .flatten()
                .map(|s| format!("{l} exited ({s})"))
        })
    }

    /// SIGKILL the child `label` and every process below it, all at once
    /// (none of them gets to stop cleanly); the number of processes.
    fn kill_tree(&mut self, label: &str) -> usize {
        let Some(i) = self.children.iter().position(|(l, _)| l == label) else {
            return 0;
        };
        let (_, mut child) = self.children.remove(i);
        let tree = shared::procfs::tree(child.id());
        for &p in &tree {
            // SAFETY: kill on pids of our own child's tree.
            unsafe {
                libc::kill(p as i32, libc::SIGKILL);
            }
        }
        let _ = child.wait();
        tree.len()
    }

    /// CPU time of the child `label` and everything below it, s.
    fn cpu_s(&self, label: &str) -> Option<f64> {
        let (_, c) = self.children.iter().find(|(l, _)| l == label)?;
        // Every live process's time and what the reaped ones had used.
        Some(
            shared::procfs::tree(c.id())
                .iter()
                .filter_map(|&p| shared::procfs::cpu_seconds(p, true))
                .sum(),
        )
    }

    fn stop(&mut self) {
        // The vehicles first (their supervisors stop their meshes), the
        // world and the manager after.
        for (_, c) in self.children.iter().rev() {
            // SAFETY: kill on our own child's pid.
            unsafe {
                // SIGTERM, not SIGINT: a run started in the background
                // (a shell's `&`) hands its children SIGINT ignored, and the
                // manager's handler leaves an ignored signal ignored.
                libc::kill(c.id() as i32, libc::SIGTERM);
            }
        }
        let deadline = Instant::now() + Duration::from_secs(15);
        for (label, c) in &mut self.children {
            loop {
                match c.try_wait() {
                    Ok(Some(_)) | Err(_) => break,
                    Ok(None) if Instant::now() > deadline => {
                        eprintln!("{label} did not stop: killed");
                        let _ = c.kill();
                        let _ = c.wait();
                        break;
                    }
                    Ok(None) => std::thread::sleep(Duration::from_millis(50)),
                }
            }
        }
        self.children.clear();
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        self.stop();
        // Every child is gone: the domains' files and their process locks
        // (a supervisor's lock folder would otherwise stay in /tmp/forkmesh).
        for d in &self.domains {
            shared::lock::remove_domain(d);
        }
        if self.keep {
            eprintln!("the run's folder: {}", self.dir.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// One vehicle as the run sees it.
#[derive(Debug, Default, Clone, serde::Serialize)]
struct VehicleFigures {
    serial: String,
    distance_m: f64,
    collisions: u32,
    /// Times it stood at the end of its base waiting for a release, and how long.
    waits: u32,
    wait_s: f64,
    tasks_done: u32,
    #[serde(skip)]
    odometer_start: Option<f64>,
    #[serde(skip)]
    waiting_since: Option<Instant>,
    /// `--kill`: when its mesh was SIGKILLed (s after the tasks were
    /// given), and how long after that the manager reported it lost, s.
    killed_at_s: Option<f64>,
    lost_after_s: Option<f64>,
    /// Its connection as the manager saw it last.
    connection: String,
    /// CPU time of its whole mesh (supervisor and children) over the run,
    /// s, and that as a share of one core over the run's wall time.
    cpu_s: Option<f64>,
    cpu_cores: Option<f64>,
}

#[derive(Debug, Default, Clone, serde::Serialize)]
struct TaskFigures {
    id: String,
    pallet: String,
    from: String,
    to: String,
    status: String,
    /// From the task given to the manager to its end, s.
    time_s: Option<f64>,
    /// The pallet's distance from its destination station at the end.
    error_m: Option<f64>,
}

#[derive(Debug, Default, serde::Serialize)]
struct Summary {
    mission: String,
    vehicles: Vec<VehicleFigures>,
    tasks: Vec<TaskFigures>,
    makespan_s: f64,
    all_done: bool,
    collisions: u32,
    /// The world's CPU time over the run, s, and as a share of one core.
    world_cpu_s: Option<f64>,
    world_cpu_cores: Option<f64>,
}

fn free_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(l.local_addr()?.port())
}

/// Waiting for the manager: stopped at a node, the next edge not released,
/// no action running.
fn waiting(s: &v::State) -> bool {
    !s.driving
        && s.edge_states.first().is_some_and(|e| !e.released)
        && !s
            .action_states
            .iter()
            .any(|a| a.action_status == v::ActionStatus::Running)
}

/// `forkmesh fleet sim`.
pub fn sim(args: SimArgs) -> Result<()> {
    if args.vehicles == 0 {
        bail!("--vehicles: 1 or more");
    }
    let timeout = crate::args::seconds(&args.timeout_s.to_string())
        .map(Duration::from_secs_f64)
        .map_err(|e| anyhow::anyhow!("--timeout-s: {e}"))?;
    let mission = Mission::load(&args.mission)?;
    let serials: Vec<String> = (1..=args.vehicles).map(serial).collect();
    let mut kills = args
        .kill
        .iter()
        .map(|k| parse_kill(k, &serials))
        .collect::<Result<Vec<_>>>()?;
    let map_file = args
        .map
        .clone()
        .or_else(|| mission.map.clone())
        .with_context(|| format!("{}: no map (give --map)", args.mission.display()))?;
    let map_file = std::path::absolute(&map_file)?;
    let map = Map::load(&map_file)?;
    starts(&map, &map_file, args.vehicles)?;
    for t in &mission.tasks {
        for s in [&t.from, &t.to] {
            if map.station(s).is_none() {
                bail!(
                    "{}: task {} names station `{s}`, not on {}",
                    args.mission.display(),
                    t.pallet,
                    map_file.display()
                );
            }
        }
    }
    let exe = std::env::current_exe()?;
    let pid = std::process::id();
    let dir = args
        .dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("target/forkmesh/fleet-sim-{pid}")));
    let dir = std::path::absolute(dir)?;
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("logs"))?;
    let prefix = format!("fs{pid}_");
    let serial_list = serials.join(",");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
    let devices = dir.join("devices");
    let mut run = Run {
        dir: dir.clone(),
        keep: args.keep,
        children: Vec::new(),
        domains: serials
            .iter()
            .map(|s| vehicle_domain(&prefix, s))
            .collect::<Result<_>>()?,
    };
    // The camera's view is rendered (the pallet's tag is measured); the
    // sensors at the paper's periods, as a mission's default (`up
    // --sensors paper`): N trucks' renders share the machine.
    let mut common = vec![
        format!("site.map=\"{}\"", map_file.display()),
        "sim.render_camera=true".to_string(),
    ];
    common.extend(
        crate::up::SensorProfile::Paper
            .overrides()
            .iter()
            .map(|s| s.to_string()),
    );
    let set_of = |extra: Vec<String>| -> String {
        let outer = std::env::var(shared::config::SET_ENV).unwrap_or_default();
        let mut all: Vec<String> = outer
            .split(';')
            .filter(|s| !s.is_empty())
            .map(String::from)
            .collect();
        all.extend(common.iter().cloned());
        all.extend(extra);
        all.join(";")
    };
    run.spawn(
        "world",
        Command::new(&exe)
            .args(["fleet", "world", "--map"])
            .arg(&map_file)
            .args([
                "--vehicles",
                serial_list.as_str(),
                "--prefix",
                prefix.as_str(),
            ])
            .arg("--devices")
            .arg(&devices)
            .env(supervisor::PARENT_ENV, pid.to_string())
            .env(shared::logging::LOG_DIR_ENV, dir.join("logs"))
            .env(shared::config::SET_ENV, set_of(Vec::new())),
    )?;
    // The vehicles' observers: their truth, and the Ctrl-C of this run.
    let meshes: Vec<Mesh> = run
        .domains
        .iter()
        .map(|d| Mesh::open("fleet-sim", d))
        .collect::<Result<_, _>>()?;
    let truths = meshes
        .iter()
        .map(|m| m.subscriber(topics::SIM_TRUTH))
        .collect::<Result<Vec<_>, _>>()?;
    let started = Instant::now();
    let ready = |s: &str| {
        ["nav200", "lrf", "plc"]
            .iter()
            .all(|d| devices.join(s).join(d).exists())
    };
    while !serials.iter().all(|s| ready(s)) {
        if !meshes[0].sleep(Duration::from_millis(100)) {
            return Ok(());
        }
        if let Some(e) = run.exited() {
            bail!("{e}: see {}", dir.join("world.log").display());
        }
        if started.elapsed() > Duration::from_secs(60) {
            bail!("the world's devices did not appear within 60 s");
        }
    }
    for (s, d) in serials.iter().zip(&run.domains.clone()) {
        let mut set = shared::config::device_overrides(&devices.join(s));
        set.extend([
            format!("fleet.serial=\"{s}\""),
            format!("fleet.connect=[\"{endpoint}\"]"),
            "fleet.listen=[\"tcp/127.0.0.1:0\"]".to_string(),
        ]);
        run.spawn(
            s,
            Command::new(&exe)
                .args(["up", "--fleet"])
                .env("FORKMESH_PREFIX", &d.prefix)
                .env(shared::logging::LOG_DIR_ENV, dir.join("logs").join(s))
                .env(shared::config::SET_ENV, set_of(set)),
        )?;
    }
    run.spawn(
        "manager",
        Command::new(&exe)
            .args(["fleet", "run", "--map"])
            .arg(&map_file)
            .args([
                "--vehicles",
                serial_list.as_str(),
                "--listen",
                endpoint.as_str(),
            ])
            .arg("--messages")
            .arg(dir.join("messages"))
            .env(shared::logging::LOG_DIR_ENV, dir.join("logs")),
    )?;
    std::fs::create_dir_all(dir.join("messages"))?;
    println!(
        "fleet sim: {} truck(s), mission `{}` ({} tasks), map {}, manager on {endpoint}",
        args.vehicles,
        mission.name,
        mission.tasks.len(),
        map_file.display()
    );
    // Every vehicle joined (its first state seen by the manager).
    let client = Client::open(&endpoint)?;
    let status = |_: &str| client.status().ok();
    loop {
        if !meshes[0].sleep(Duration::from_millis(500)) {
            println!("interrupted");
            return Ok(());
        }
        if let Some(e) = run.exited() {
            bail!("{e} before every vehicle joined: see {}", dir.display());
        }
        if started.elapsed() > Duration::from_secs(180) {
            bail!(
                "not every vehicle joined within 180 s: see {}",
                dir.display()
            );
        }
        if status(&endpoint)
            .is_some_and(|s: Status| s.vehicles.iter().all(|v| v.connection == "online"))
        {
            break;
        }
    }
    println!(
        "every vehicle joined after {:.0} s",
        started.elapsed().as_secs_f64()
    );
    let mut figures: Vec<VehicleFigures> = serials
        .iter()
        .map(|s| VehicleFigures {
            serial: s.clone(),
            ..Default::default()
        })
        .collect();
    let t0 = Instant::now();
    let mut ids = Vec::new();
    for t in &mission.tasks {
        let a = client.task(&TaskAsk {
            pallet: t.pallet.clone(),
            from: t.from.clone(),
            to: t.to.clone(),
        })?;
        if !a.accepted {
            bail!("task {} refused by the manager: {}", t.pallet, a.reason);
        }
        ids.push(a.id);
    }
    let mut ended: BTreeMap<String, f64> = BTreeMap::new();
    // The last truth of each truck (`latest` gives only a new one), and
    // the way each drove (a point every 0.1 m).
    let mut seen: Vec<Option<shared::msg::SimTruth>> = vec![None; truths.len()];
    let mut tracks: Vec<shared::plot::TruckPath> = serials
        .iter()
        .map(|s| shared::plot::TruckPath {
            name: s.clone(),
            points: Vec::new(),
        })
        .collect();
    let mut last = Status::default();
    let mut last_line = Instant::now();
    loop {
        if !meshes[0].sleep(Duration::from_millis(200)) {
            println!("interrupted");
            break;
        }
        if let Some(e) = run.exited() {
            eprintln!("{e}: stopping (see {})", dir.display());
            break;
        }
        let now_s = t0.elapsed().as_secs_f64();
        for (serial, _) in kills.iter().filter(|(_, at)| now_s >= *at) {
            let n = run.kill_tree(serial);
            println!("{now_s:>7.1} s  {serial}: its mesh SIGKILLed ({n} processes)");
            if let Some(f) = figures.iter_mut().find(|f| &f.serial == serial) {
                f.killed_at_s = Some(now_s);
            }
        }
        kills.retain(|(_, at)| now_s < *at);
        for (serial, s) in client.states() {
            let Some(f) = figures.iter_mut().find(|f| f.serial == serial) else {
                continue;
            };
            match (waiting(&s), f.waiting_since) {
                (true, None) => {
                    f.waits += 1;
                    f.waiting_since = Some(Instant::now());
                }
                (false, Some(since)) => {
                    f.wait_s += since.elapsed().as_secs_f64();
                    f.waiting_since = None;
                }
                _ => {}
            }
        }
        for (((f, truth), last), track) in figures
            .iter_mut()
            .zip(&truths)
            .zip(&mut seen)
            .zip(&mut tracks)
        {
            if let Ok(Some(t)) = truth.latest() {
                let p = [t.x_m, t.y_m];
                if track
                    .points
                    .last()
                    .is_none_or(|q| (q[0] - p[0]).hypot(q[1] - p[1]) >= 0.1)
                {
                    track.points.push(p);
                }
                let start = *f.odometer_start.get_or_insert(t.odometer_m);
                f.distance_m = t.odometer_m - start;
                f.collisions = t.collisions;
                *last = Some(t);
            }
        }
        if let Some(s) = status(&endpoint) {
            for v in &s.vehicles {
                let Some(f) = figures.iter_mut().find(|f| f.serial == v.serial) else {
                    continue;
                };
                f.connection = v.connection.clone();
                if let (Some(k), None, "lost") =
                    (f.killed_at_s, f.lost_after_s, v.connection.as_str())
                {
                    let after = t0.elapsed().as_secs_f64() - k;
                    f.lost_after_s = Some(after);
                    println!(
                        "{:>7.1} s  {}: lost, {:.2} s after the kill",
                        t0.elapsed().as_secs_f64(),
                        v.serial,
                        after
                    );
                }
            }
            for t in &s.tasks {
                let end = t.status.starts_with("done")
                    || t.status.starts_with("failed")
                    || t.status.starts_with("stranded")
                    || t.status.starts_with("cut off")
                    || t.status == "cancelled";
                if end && !ended.contains_key(&t.id) {
                    let at = t0.elapsed().as_secs_f64();
                    println!("{:>7.1} s  task {} ({}): {}", at, t.id, t.pallet, t.status);
                    ended.insert(t.id.clone(), at);
                }
            }
            last = s;
        }
        if last_line.elapsed() > Duration::from_secs(10) {
            last_line = Instant::now();
            let line: Vec<String> = last
                .vehicles
                .iter()
                .map(|v| {
                    format!(
                        "{} {} {}",
                        v.serial,
                        v.node,
                        v.load.as_deref().unwrap_or("-")
                    )
                })
                .collect();
            println!(
                "{:>7.1} s  {}/{} tasks ended; {}",
                t0.elapsed().as_secs_f64(),
                ended.len(),
                ids.len(),
                line.join(", ")
            );
        }
        if ended.len() >= ids.len() {
            break;
        }
        if t0.elapsed() > timeout {
            println!("timed out after {:.0} s", timeout.as_secs_f64());
            break;
        }
    }
    let makespan = ended.values().copied().fold(0.0, f64::max);
    // CPU per mesh and of the world, over the whole run (from its start).
    let wall_s = started.elapsed().as_secs_f64();
    for f in &mut figures {
        f.cpu_s = run.cpu_s(&f.serial);
        f.cpu_cores = f.cpu_s.map(|c| c / wall_s);
    }
    let world_cpu_s = run.cpu_s("world");
    for f in &mut figures {
        if let Some(since) = f.waiting_since.take() {
            f.wait_s += since.elapsed().as_secs_f64();
        }
    }
    // The pallets where the world has them (every truck's truth carries them all).
    let world = seen.iter().flatten().max_by_key(|t| t.stamp_ns);
    let mut summary = Summary {
        mission: mission.name.clone(),
        makespan_s: makespan,
        world_cpu_s,
        world_cpu_cores: world_cpu_s.map(|c| c / wall_s),
        ..Default::default()
    };
    for (id, t) in ids.iter().zip(&mission.tasks) {
        let line = last.tasks.iter().find(|k| &k.id == id);
        let status = line.map_or("unknown".to_string(), |k| k.status.clone());
        if let Some(v) = status.strip_prefix("done by ")
            && let Some(f) = figures.iter_mut().find(|f| f.serial == v)
        {
            f.tasks_done += 1;
        }
        let error_m = world.and_then(|w| {
            let i = map.pallets.iter().position(|p| p.name == t.pallet)?;
            let p = w.pallets().get(i)?;
            let s = map.station(&t.to)?;
            Some((p.x_m - s.x_m).hypot(p.y_m - s.y_m))
        });
        summary.tasks.push(TaskFigures {
            id: id.clone(),
            pallet: t.pallet.clone(),
            from: t.from.clone(),
            to: t.to.clone(),
            status,
            time_s: ended.get(id).copied(),
            error_m,
        });
    }
    summary.all_done = summary.tasks.iter().all(|t| t.status.starts_with("done"));
    summary.collisions = figures.iter().map(|f| f.collisions).sum();
    summary.vehicles = figures;
    print_summary(&summary);
    let end: Vec<[f64; 3]> = world
        .map(|w| {
            w.pallets()
                .iter()
                .map(|p| [p.x_m, p.y_m, p.theta_rad])
                .collect()
        })
        .unwrap_or_default();
    let svg = picture(
        &format!(
            "fleet sim: mission `{}`, {} trucks, makespan {:.1} s",
            mission.name, args.vehicles, makespan
        ),
        &map,
        &tracks,
        &end,
    );
    for file in std::iter::once(dir.join("fleet.svg")).chain(args.svg.clone()) {
        std::fs::write(&file, &svg).with_context(|| format!("write {}", file.display()))?;
    }
    if let Some(f) = &args.svg {
        println!("the picture: {}", f.display());
    }
    if let Some(file) = &args.summary {
        std::fs::write(file, serde_json::to_string_pretty(&summary)?)
            .with_context(|| format!("write {}", file.display()))?;
    }
    client.close();
    // The observers' ports and nodes go before the domains are cleaned.
    drop(truths);
    drop(meshes);
    drop(run);
    if !summary.all_done {
        bail!("not every task was done");
    }
    Ok(())
}

fn print_summary(s: &Summary) {
    println!();
    println!(
        "mission `{}`: makespan {:.1} s, {} collision(s)",
        s.mission, s.makespan_s, s.collisions
    );
    println!(
        "{:<5} {:<7} {:<12} {:<12} {:>8} {:>8}  status",
        "task", "pallet", "from", "to", "time s", "error m"
    );
    for t in &s.tasks {
        let opt = |v: Option<f64>, p: usize| v.map_or("-".into(), |v| format!("{v:.p$}"));
        println!(
            "{:<5} {:<7} {:<12} {:<12} {:>8} {:>8}  {}",
            t.id,
            t.pallet,
            t.from,
            t.to,
            opt(t.time_s, 1),
            opt(t.error_m, 3),
            t.status
        );
    }
    println!(
        "{:<8} {:>6} {:>11} {:>6} {:>7} {:>11} {:>6}",
        "vehicle", "tasks", "distance m", "waits", "wait s", "collisions", "cores"
    );
    for v in &s.vehicles {
        let killed = match (v.killed_at_s, v.lost_after_s) {
            (Some(k), Some(l)) => format!("  killed at {k:.1} s, lost {l:.2} s after"),
            (Some(k), None) => format!("  killed at {k:.1} s, never seen lost"),
            _ => String::new(),
        };
        let cores = v.cpu_cores.map_or("-".into(), |c| format!("{c:.2}"));
        println!(
            "{:<8} {:>6} {:>11.1} {:>6} {:>7.1} {:>11} {cores:>6}{killed}",
            v.serial, v.tasks_done, v.distance_m, v.waits, v.wait_s, v.collisions
        );
    }
    if let (Some(c), Some(k)) = (s.world_cpu_s, s.world_cpu_cores) {
        println!("world: {c:.1} s of CPU, {k:.2} of a core");
    }
}
