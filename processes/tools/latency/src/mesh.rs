//! The mesh cases of `forkmesh latency`: the simulated vehicle with its real
//! drivers under the supervisor, in a domain and devices folder of its own.
//!
//! - recovery: SIGKILL of a process to its first fresh sample published again
//!   (the supervisor restarts it), per process, several kills each; for the
//!   bridge, whether the PLC's watchdog tripped meanwhile; for the processes
//!   with no topic of their own to watch, the supervisor's death -> ready;
//! - end to end: the action process drives to a configuration goal; for each
//!   motor command computed on a pose's arrival, the time from the NAV200
//!   driver reading the answer's last byte to the bridge writing the
//!   set-points on the serial line, split per hop by the stamps every message
//!   carries (driver + iceoryx2 to the action, the action's step, the action to
//!   the bridge's write), with the wire time of the write beside it;
//! - action kill: SIGKILL of the action process while it drives to a goal, to
//!   its successor's first motor command; whether the PLC's drive set-point
//!   fell to zero meanwhile (the bridge's command deadline), and how much the
//!   set-point and the truck's speed fell (sim/truth at 1 kHz).

use crate::report::Figures;
use anyhow::{Context, Result, bail};
use serde::Serialize;
use shared::clock::now_ns;
use shared::ipc::{Domain, Mesh, Sub, clean_domain};
use shared::msg::SupervisorStatus;
use shared::msg::plc_status::WATCHDOG_TRIPPED;
use shared::stats::{Latency, human};
use shared::topics;
use std::cell::Cell;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Processes killed in the recovery case, with the topic that shows them
/// back (None: ready by heartbeat, the supervisor's own figure only).
pub const TARGETS: [(&str, Option<&str>); 6] = [
    ("plc-bridge", Some("resource/vehicle")),
    ("nav200", Some("resource/pose")),
    ("lrf", Some("resource/scan")),
    ("sim", Some("sim/truth")),
    ("sequencer", None),
    ("deliberative", None),
];

#[derive(Debug, Clone, Serialize)]
pub struct Recovery {
    pub process: String,
    /// Empty for a process ready by heartbeat.
    pub topic: String,
    /// SIGKILL to the first fresh sample of its topic (no samples without one).
    pub kill_to_publishing: Figures,
    /// Death to ready again, as the supervisor measured it.
    pub supervisor_downtime: Figures,
    /// Kills after which the PLC's watchdog tripped before the process was
    /// back (looked for in every case; only a bridge kill can trip it, and
    /// the simulator's restart starts a new, tripped PLC: not counted).
    pub plc_trips: u32,
}

/// SIGKILL of the commanding action process while it drives.
#[derive(Debug, Clone, Serialize)]
pub struct ActionKill {
    pub kills: u32,
    /// SIGKILL -> the first motor command stamped after it (the successor's).
    pub kill_to_first_command: Figures,
    /// Kills after which the PLC's drive set-point fell to zero within the
    /// second after the kill (the bridge's deadline ran out).
    pub zero_setpoint: u32,
    /// The largest fall of the PLC's drive set-point below its value at the
    /// kill, within that second, over the kills (m/s).
    pub max_setpoint_drop_mps: f64,
    /// The same for the truck's true speed (m/s).
    pub max_speed_drop_mps: f64,
    pub command_deadline_ms: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct EndToEnd {
    /// Pose-triggered commands matched to the bridge's write.
    pub chains: u64,
    /// Matched commands left out because their stamps do not follow one
    /// another (read <= received <= published <= written): the command's
    /// source stamp is its newest input's, and when the PLC's state came
    /// after the pose it is that state's, not the NAV200 read.
    pub not_from_the_pose: u64,
    /// NAV200 bytes read -> set-points written by the bridge (excluding the wire).
    pub pose_to_setpoints: Figures,
    /// Bytes read -> the action received the pose (driver, iceoryx2, wake-up).
    pub driver_hop: Figures,
    /// The action's step: pose received -> motor command published.
    pub action_hop: Figures,
    /// Motor command published -> set-points written on the line.
    pub bridge_hop: Figures,
    /// The fc 16 request (19 bytes) at the configured baud and framing: the
    /// physical floor after the write.
    pub wire_time_ns: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct MeshReport {
    pub kills_per_process: u32,
    pub end_to_end: EndToEnd,
    pub settings: Vec<String>,
    pub recovery: Vec<Recovery>,
    pub action_kill: ActionKill,
    /// One input stale at a time -> standstill.
    pub protective: Vec<crate::protective::ProtectiveCase>,
    /// With `--recorder`.
    pub recorder: Option<RecorderCost>,
}

/// A supervisor (`forkmesh up --sim`) we started: stopped on drop.
struct MeshUnderTest {
    up: Child,
    env: Vec<(String, String)>,
    dir: PathBuf,
    domain: Domain,
}

impl MeshUnderTest {
    fn start(exe: &Path) -> Result<Self> {
        Self::start_with(exe, "latmesh", &[])
    }

    /// `forkmesh up --sim <up_args>` in a domain `fm_<tag><pid>_` of its own.
    fn start_with(exe: &Path, tag: &str, up_args: &[&str]) -> Result<Self> {
        let prefix = format!("fm_{tag}{}_", std::process::id());
        let domain = Domain {
            prefix: prefix.clone(),
        };
        clean_domain(&domain);
        let dir = std::env::temp_dir().join(format!("{prefix}devices"));
        std::fs::create_dir_all(&dir)?;
        let mut set = shared::config::device_overrides(&dir);
        set.extend([
            // The PLC's set-points at 1 ms resolution.
            "sim.truth_hz=1000.0".to_string(),
            // Every kill is a first restart after stable running (no
            // back-off), and many kills do not add up to a safe stop.
            "mesh:supervisor.stable_after_s=0.5".to_string(),
            "mesh:supervisor.intensity=10000".to_string(),
        ]);
        let env = vec![
            ("FORKMESH_PREFIX".to_string(), prefix),
            ("FORKMESH_SET".to_string(), set.join(";")),
            ("RUST_LOG".to_string(), "warn".to_string()),
            (
                shared::logging::LOG_DIR_ENV.to_string(),
                dir.join("logs").display().to_string(),
            ),
        ];
        let up = Command::new(exe)
            .args(["up", "--sim"])
            .args(up_args)
            .envs(env.iter().cloned())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .context("start forkmesh up --sim")?;
        Ok(Self {
            up,
            env,
            dir,
            domain,
        })
    }

    fn settings(&self) -> Vec<String> {
        self.env.iter().map(|(k, v)| format!("{k}={v}")).collect()
    }
}

impl Drop for MeshUnderTest {
    fn drop(&mut self) {
        // SAFETY: kill(2) on our own child.
        unsafe {
            libc::kill(self.up.id() as i32, libc::SIGTERM);
        }
        let deadline = Instant::now() + Duration::from_secs(15);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.up.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.up.kill();
        let _ = self.up.wait();
        // Its files and the launch locks' folder (/tmp/forkmesh/<domain>/).
        shared::lock::remove_domain(&self.domain);
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn wait<T>(timeout: Duration, what: &str, mut f: impl FnMut() -> Result<Option<T>>) -> Result<T> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = f()? {
            return Ok(v);
        }
        if Instant::now() >= deadline {
            bail!("timed out waiting for {what}");
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

fn ready(sup: &Sub<SupervisorStatus>) -> Result<Option<SupervisorStatus>> {
    Ok(sup
        .latest()?
        .filter(|s| s.count > 0 && s.rows().iter().all(|r| r.ready)))
}

fn kill(pid: u32) {
    // SAFETY: kill(2) on a pid the supervisor reported as its child.
    unsafe {
        libc::kill(pid as i32, libc::SIGKILL);
    }
}

/// Run the mesh cases with the forkmesh executable `exe`.
pub fn measure(exe: &Path, kills: u32, deadline_ms: u64, e2e_seconds: f64) -> Result<MeshReport> {
    let m = MeshUnderTest::start(exe)?;
    let obs = Mesh::open("latency-mesh", &m.domain)?;
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS)?;
    let (pose, scan) = (obs.subscriber(topics::POSE)?, obs.subscriber(topics::SCAN)?);
    let (vehicle, truth) = (
        obs.subscriber(topics::VEHICLE)?,
        obs.subscriber(topics::SIM_TRUTH)?,
    );
    let commands = obs.subscriber(topics::MOTOR_COMMAND)?;
    wait(Duration::from_secs(60), "the mesh to be ready", || {
        ready(&sup)
    })?;
    let end_to_end = end_to_end(&m.domain, &vehicle, &commands, &truth, e2e_seconds)?;
    // The protective stop next, while the truck stands 11 m down the aisle
    // it has just seen: its runs go ahead and back over that ground (the
    // sim's kills below put the truck back at the start, a wall behind).
    let protective = crate::protective::measure(&m.domain, kills)?;
    eprintln!(
        "latency: mesh: end to end: {} pose-triggered chains",
        end_to_end.chains
    );
    let mut recovery = Vec::new();
    for (name, topic) in TARGETS {
        let (mut back, mut down, mut plc_trips) = (Latency::new(), Latency::new(), 0);
        for i in 0..kills {
            let status = wait(Duration::from_secs(60), "the mesh to be ready", || {
                ready(&sup)
            })?;
            // Stable running resets the back-off; give it that.
            std::thread::sleep(Duration::from_millis(600));
            // A trip counts only if the kill caused it: the simulator's
            // restart starts a tripped PLC, which the bridge re-arms.
            wait(Duration::from_secs(10), "the PLC armed", || {
                Ok(truth
                    .latest()?
                    .filter(|t| t.plc_status & WATCHDOG_TRIPPED == 0))
            })?;
            let pid = status
                .rows()
                .iter()
                .find(|r| r.name() == name)
                .map(|r| r.pid)
                .context("no such process")?;
            let t0 = now_ns();
            kill(pid);
            let fresh = |stamp: u64| stamp > t0;
            // The truth is read in one place: a second reader of the topic
            // would find its samples taken.
            let (tripped, truth_back) = (Cell::new(false), Cell::new(false));
            let trip_seen = || -> Result<()> {
                if let Some(t) = truth.latest()?.filter(|t| fresh(t.stamp_ns)) {
                    truth_back.set(true);
                    tripped.set(tripped.get() || t.plc_status & WATCHDOG_TRIPPED != 0);
                }
                Ok(())
            };
            let mut published = None;
            if topic.is_some() {
                wait(
                    Duration::from_secs(30),
                    &format!("{name} publishing again"),
                    || {
                        trip_seen()?;
                        Ok(match name {
                            "plc-bridge" => {
                                vehicle.latest()?.filter(|v| fresh(v.stamp_ns)).map(|_| ())
                            }
                            "nav200" => pose
                                .latest()?
                                .filter(|p| p.valid && fresh(p.stamp_ns))
                                .map(|_| ()),
                            "lrf" => scan
                                .latest()?
                                .filter(|s| s.is_valid() && fresh(s.stamp_ns))
                                .map(|_| ()),
                            _ => truth_back.get().then_some(()),
                        })
                    },
                )?;
                let took = now_ns().saturating_sub(t0);
                back.record(took);
                published = Some(took);
            }
            let after = wait(Duration::from_secs(60), "the supervisor's report", || {
                trip_seen()?;
                Ok(sup.latest()?.filter(|s| {
                    s.rows().iter().any(|r| {
                        r.name() == name && r.ready && r.pid != pid && r.last_downtime_ms > 0
                    })
                }))
            })?;
            // A trip shows within the PLC's watchdog period after the kill;
            // look on for that long after the process is back.
            let until = Instant::now() + Duration::from_millis(300);
            while Instant::now() < until {
                trip_seen()?;
                std::thread::sleep(Duration::from_micros(500));
            }
            if tripped.get() && name != "sim" {
                plc_trips += 1;
            }
            let downtime = after
                .rows()
                .iter()
                .find(|r| r.name() == name)
                .map(|r| u64::from(r.last_downtime_ms) * 1_000_000);
            if let Some(d) = downtime {
                down.record(d);
            }
            eprintln!(
                "latency: mesh: {name} kill {}/{kills}: {}death -> ready {}{}",
                i + 1,
                match (topic, published) {
                    (Some(t), Some(ns)) => format!("publishing {t} again after {}, ", human(ns)),
                    _ => String::new(),
                },
                downtime.map_or("?".into(), human),
                if tripped.get() && name != "sim" {
                    ", the PLC tripped"
                } else {
                    ""
                }
            );
        }
        recovery.push(Recovery {
            process: name.into(),
            topic: topic.unwrap_or_default().into(),
            kill_to_publishing: Figures::of(&back),
            supervisor_downtime: Figures::of(&down),
            plc_trips,
        });
    }
    // Action kill: the action process drives to a goal 4 m ahead and is
    // SIGKILLed while it commands motion. Ahead each time: the sim's kills
    // before this put the truck back at the map's start, 3 m in front of a
    // wall it has never seen behind it, and the rear protection refuses to
    // reverse into space not seen free (docs/safety.md). Each round moves
    // the truck well under a metre (it is stopped once the kill is measured).
    // The sequencer's part: the command, refreshed (the action stops without).
    let action_commands = shared::commander::Commander::with_defaults(&m.domain)?;
    let mut first = Latency::new();
    let debug = std::env::var_os("FM_DEBUG_KILL").is_some();
    let (mut zero_setpoint, mut max_sp_drop, mut max_v_drop) = (0, 0.0f64, 0.0f64);
    for i in 0..kills {
        let status = wait(Duration::from_secs(60), "the mesh to be ready", || {
            ready(&sup)
        })?;
        let here = wait(Duration::from_secs(10), "the true pose", || {
            Ok(truth.latest()?)
        })?;
        action_commands.send(shared::msg::ActionCommand {
            stamp_ns: now_ns(),
            seq: 100 + u64::from(i) * 2,
            mode: shared::msg::ActionMode::Configuration as u8,
            goal_x_m: here.x_m + 4.0 * here.theta_rad.cos(),
            goal_y_m: here.y_m + 4.0 * here.theta_rad.sin(),
            goal_theta_rad: here.theta_rad,
            v_max_mps: 0.8,
            ..Default::default()
        });
        let at_kill = wait(
            Duration::from_secs(20),
            "the action process to move the vehicle",
            || Ok(truth.latest()?.filter(|s| s.plc_setpoint_v_mps.abs() > 0.3)),
        )?;
        let pid = status
            .rows()
            .iter()
            .find(|r| r.name() == "action")
            .map(|r| r.pid)
            .context("no action process")?;
        let t0 = now_ns();
        kill(pid);
        // A second of the PLC's set-point and the truck's speed, and the
        // first command stamped after the kill: the successor's.
        let (mut first_ns, mut min_sp, mut min_v) = (None, f64::MAX, f64::MAX);
        while now_ns().saturating_sub(t0) < 1_000_000_000 {
            if let Some(c) = commands.latest()?.filter(|c| c.stamp_ns > t0) {
                first_ns.get_or_insert(c.stamp_ns - t0);
                if debug && c.stamp_ns - t0 < 400_000_000 {
                    eprintln!("  +{} v {:.3}", human(c.stamp_ns - t0), c.v_mps);
                }
            }
            if let Some(t) = truth.latest()?.filter(|t| t.stamp_ns > t0) {
                min_sp = min_sp.min(t.plc_setpoint_v_mps);
                min_v = min_v.min(t.v_mps);
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        let first_ns = first_ns.context("no motor command within 1 s of the action's kill")?;
        first.record(first_ns);
        let zero = min_sp <= 0.0;
        zero_setpoint += u32::from(zero);
        max_sp_drop = max_sp_drop.max(at_kill.plc_setpoint_v_mps - min_sp);
        max_v_drop = max_v_drop.max(at_kill.v_mps - min_v);
        eprintln!(
            "latency: mesh: action SIGKILL {}/{kills}: first command after {}, set-point {:.2} -> min {:.2} m/s{}",
            i + 1,
            human(first_ns),
            at_kill.plc_setpoint_v_mps,
            min_sp,
            if zero { " (ZERO)" } else { "" }
        );
        // The restarted action resumes the goal (the command topic keeps its
        // newest sample); stop it before the next round.
        action_commands.send(shared::msg::ActionCommand {
            stamp_ns: now_ns(),
            seq: 101 + u64::from(i) * 2,
            ..Default::default()
        });
        wait(Duration::from_secs(20), "the vehicle at rest", || {
            Ok(truth.latest()?.filter(|s| s.v_mps.abs() < 1e-3))
        })?;
    }
    drop(action_commands);
    drop(sup);
    drop((pose, scan, vehicle, truth, commands));
    drop(obs);
    Ok(MeshReport {
        kills_per_process: kills,
        end_to_end,
        settings: m.settings(),
        recovery,
        action_kill: ActionKill {
            kills,
            kill_to_first_command: Figures::of(&first),
            zero_setpoint,
            max_setpoint_drop_mps: max_sp_drop,
            max_speed_drop_mps: max_v_drop,
            command_deadline_ms: deadline_ms,
        },
        protective,
        recorder: None,
    })
}

/// Drive to a goal 11 m ahead and match every pose-triggered motor command
/// with the bridge's write of it.
fn end_to_end(
    domain: &shared::ipc::Domain,
    vehicle: &Sub<shared::msg::VehicleState>,
    commands: &Sub<shared::msg::MotorCommand>,
    truth: &Sub<shared::msg::SimTruth>,
    seconds: f64,
) -> Result<EndToEnd> {
    use shared::msg::{ActionCommand, ActionMode, source_kind};
    use std::collections::HashMap;
    let action = shared::commander::Commander::with_defaults(domain)?;
    let start = wait(Duration::from_secs(20), "the true pose", || {
        Ok(truth.latest()?)
    })?;
    let goal = ActionCommand {
        stamp_ns: now_ns(),
        seq: 1,
        mode: ActionMode::Configuration as u8,
        goal_x_m: start.x_m + 11.0 * start.theta_rad.cos(),
        goal_y_m: start.y_m + 11.0 * start.theta_rad.sin(),
        goal_theta_rad: start.theta_rad,
        v_max_mps: 0.8,
        ..Default::default()
    };
    action.send(goal);
    // seq -> (pose read, action received, command published) of pose-triggered commands.
    let mut pending: HashMap<u64, (u64, u64, u64)> = HashMap::new();
    let (mut total, mut driver, mut act, mut bridge) = (
        Latency::new(),
        Latency::new(),
        Latency::new(),
        Latency::new(),
    );
    let mut last_written = 0;
    let mut not_from_the_pose = 0;
    let until = Instant::now() + Duration::from_secs_f64(seconds);
    while Instant::now() < until {
        if let Some(c) = commands.latest()?
            && c.source_kind == source_kind::POSE
            && c.source_received_ns > 0
        {
            pending.insert(c.seq, (c.source_stamp_ns, c.source_received_ns, c.stamp_ns));
        }
        if let Some(v) = vehicle.latest()?
            && v.command_written_ns != last_written
        {
            last_written = v.command_written_ns;
            if let Some((read, received, published)) = pending.remove(&v.command_seq) {
                let written = v.command_written_ns;
                if read <= received && received <= published && published <= written {
                    total.record_between(read, written);
                    driver.record_between(read, received);
                    act.record_between(received, published);
                    bridge.record_between(published, written);
                } else {
                    not_from_the_pose += 1;
                }
            }
        }
        pending.retain(|_, (read, ..)| now_ns().saturating_sub(*read) < 1_000_000_000);
        std::thread::sleep(Duration::from_micros(200));
    }
    action.send(ActionCommand {
        stamp_ns: now_ns(),
        seq: 2,
        ..Default::default()
    });
    let cfg = shared::config::VehicleConfig::load_default()?;
    // The bridge's set-point write: one fc 16 request.
    let write_bytes = codecs::plc::write_holdings_request(&Default::default()).len();
    let wire = shared::serial::PortSpec::from_config(&cfg.serial.plc).wire_time(write_bytes);
    Ok(EndToEnd {
        chains: total.hist.len(),
        not_from_the_pose,
        pose_to_setpoints: Figures::of(&total),
        driver_hop: Figures::of(&driver),
        action_hop: Figures::of(&act),
        bridge_hop: Figures::of(&bridge),
        wire_time_ns: wire.as_nanos() as u64,
    })
}

/// The recorder's cost, measured side by side in one run: the same drive in
/// two fresh meshes, the first without a recorder, the second with the
/// supervised one (`up --record`) recording every topic, images included.
#[derive(Debug, Clone, Serialize)]
pub struct RecorderCost {
    pub without: EndToEnd,
    pub with: EndToEnd,
    /// The recorder process's CPU time over the drive, % of one core.
    pub recorder_cpu_percent: f64,
    /// Of the whole mesh (the supervisor and its children), without and with.
    pub mesh_cpu_percent_without: f64,
    pub mesh_cpu_percent_with: f64,
    /// The MCAP file's size after the mesh stopped, and per minute of the
    /// mesh's life (start-up, the drive, the stop).
    pub mcap_bytes: u64,
    pub mcap_mb_per_min: f64,
    pub seconds: f64,
}

/// The supervisor's and its children's pids, by name ("up" for the supervisor).
fn mesh_pids(status: &SupervisorStatus) -> Vec<(String, u32)> {
    let mut pids = vec![("up".to_string(), status.supervisor_pid)];
    pids.extend(
        status
            .rows()
            .iter()
            .filter(|r| r.pid > 0)
            .map(|r| (r.name().to_string(), r.pid)),
    );
    pids
}

/// One drive in a fresh mesh: its end-to-end figures, and the CPU % of one
/// core of the whole mesh and of the recorder (0 without one).
fn drive_and_measure(
    exe: &Path,
    tag: &str,
    up_args: &[&str],
    seconds: f64,
) -> Result<(EndToEnd, f64, f64, f64)> {
    let born = Instant::now();
    let measured = drive_in(exe, tag, up_args, seconds);
    // The mesh (and its recorder) stopped at the end of drive_in.
    measured.map(|(e, mesh, rec)| (e, mesh, rec, born.elapsed().as_secs_f64()))
}

fn drive_in(exe: &Path, tag: &str, up_args: &[&str], seconds: f64) -> Result<(EndToEnd, f64, f64)> {
    let m = MeshUnderTest::start_with(exe, tag, up_args)?;
    let obs = Mesh::open("latency-recorder", &m.domain)?;
    let sup = obs.subscriber(topics::SUPERVISOR_STATUS)?;
    let vehicle = obs.subscriber(topics::VEHICLE)?;
    let truth = obs.subscriber(topics::SIM_TRUTH)?;
    let commands = obs.subscriber(topics::MOTOR_COMMAND)?;
    let status = wait(Duration::from_secs(60), "the mesh to be ready", || {
        ready(&sup)
    })?;
    let pids = mesh_pids(&status);
    let before: Vec<Option<f64>> = pids
        .iter()
        .map(|(_, p)| shared::procfs::cpu_seconds(*p, false))
        .collect();
    let t0 = Instant::now();
    let e2e = end_to_end(&m.domain, &vehicle, &commands, &truth, seconds)?;
    let wall = t0.elapsed().as_secs_f64();
    let (mut mesh_cpu, mut recorder_cpu) = (0.0, 0.0);
    for ((name, pid), b) in pids.iter().zip(before) {
        if let (Some(b), Some(a)) = (b, shared::procfs::cpu_seconds(*pid, false)) {
            let pct = 100.0 * (a - b) / wall;
            mesh_cpu += pct;
            if name == "recorder" {
                recorder_cpu = pct;
            }
        }
    }
    Ok((e2e, mesh_cpu, recorder_cpu))
}

/// `forkmesh latency --recorder`: see [`RecorderCost`].
pub fn recorder_cost(exe: &Path, seconds: f64) -> Result<RecorderCost> {
    let file = std::env::temp_dir().join(format!("fm_latrec{}.mcap", std::process::id()));
    let _ = std::fs::remove_file(&file);
    eprintln!("latency: recorder cost: a drive without the recorder");
    let (without, mesh_without, _, _) = drive_and_measure(exe, "latnorec", &[], seconds)?;
    eprintln!("latency: recorder cost: the same drive with `up --record`");
    let record = file.display().to_string();
    let measured = drive_and_measure(exe, "latrec", &["--record", &record], seconds);
    // The mesh has stopped (the recorder finished its file) by now.
    let mcap_bytes = std::fs::metadata(&file).map_or(0, |m| m.len());
    let _ = std::fs::remove_file(&file);
    let (with, mesh_with, recorder_cpu, life_s) = measured?;
    if mcap_bytes == 0 {
        bail!(
            "the supervised recorder wrote nothing into {}",
            file.display()
        );
    }
    Ok(RecorderCost {
        without,
        with,
        recorder_cpu_percent: recorder_cpu,
        mesh_cpu_percent_without: mesh_without,
        mesh_cpu_percent_with: mesh_with,
        mcap_bytes,
        // The file holds the mesh's start-up and stop too: per minute of
        // the mesh's whole life (start to stopped).
        mcap_mb_per_min: mcap_bytes as f64 / 1e6 / (life_s / 60.0),
        seconds,
    })
}

impl RecorderCost {
    pub fn table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "\nmesh: the recorder's cost (two fresh meshes, the same {:.0} s drive; `up --record`, every topic, images at 1/4)",
            self.seconds
        );
        let _ = writeln!(
            s,
            "  {:<34} {:>8} {:>10} {:>10} {:>10} {:>12}",
            "NAV200 bytes -> set-points", "chains", "p50", "p99", "max", "mesh CPU"
        );
        for (what, e, cpu) in [
            (
                "without a recorder",
                &self.without,
                self.mesh_cpu_percent_without,
            ),
            ("with the recorder", &self.with, self.mesh_cpu_percent_with),
        ] {
            let f = &e.pose_to_setpoints;
            let _ = writeln!(
                s,
                "  {what:<34} {:>8} {:>10} {:>10} {:>10} {:>11.1}%",
                e.chains,
                human(f.p50_ns),
                human(f.p99_ns),
                human(f.max_ns),
                cpu
            );
        }
        let _ = writeln!(
            s,
            "  recorder process: {:.1}% of one core over the drive; MCAP {:.1} MB ({:.1} MB per minute of the mesh's life)",
            self.recorder_cpu_percent,
            self.mcap_bytes as f64 / 1e6,
            self.mcap_mb_per_min
        );
        s
    }
}

impl MeshReport {
    pub fn table(&self) -> String {
        let ms = |ns: u64| format!("{:.1} ms", ns as f64 / 1e6);
        let mut s = String::new();
        let e = &self.end_to_end;
        let _ = writeln!(
            s,
            "\nmesh: end to end, NAV200 bytes read -> set-points written by the bridge ({} chains, action driving; {} left out, their source the PLC's state)",
            e.chains, e.not_from_the_pose
        );
        let _ = writeln!(
            s,
            "  {:<40} {:>10} {:>10} {:>10} {:>10} {:>10}",
            "hop", "p50", "p90", "p99", "p99.9", "max"
        );
        for (what, f) in [
            ("total (excluding the wire)", &e.pose_to_setpoints),
            ("driver + iceoryx2 -> action received", &e.driver_hop),
            ("action step -> motor command", &e.action_hop),
            ("iceoryx2 + bridge -> set-points written", &e.bridge_hop),
        ] {
            let _ = writeln!(
                s,
                "  {what:<40} {:>10} {:>10} {:>10} {:>10} {:>10}",
                human(f.p50_ns),
                human(f.p90_ns),
                human(f.p99_ns),
                human(f.p999_ns),
                human(f.max_ns)
            );
        }
        let _ = writeln!(
            s,
            "  wire time of the set-point write (19 bytes): {} (the physical floor, after the above)",
            human(e.wire_time_ns)
        );
        let _ = writeln!(
            s,
            "\nmesh: recovery under the supervisor ({} kills per process, the first restart immediate)",
            self.kills_per_process
        );
        let _ = writeln!(
            s,
            "  {:<12} {:<17} {:>28}   {:>28}   {:>9}",
            "process",
            "back when",
            "kill -> publishing p50/p99/max",
            "death -> ready p50/p99/max",
            "PLC trips"
        );
        let three = |f: &Figures| {
            if f.samples == 0 {
                "-".to_string()
            } else {
                format!("{} / {} / {}", ms(f.p50_ns), ms(f.p99_ns), ms(f.max_ns))
            }
        };
        for r in &self.recovery {
            let _ = writeln!(
                s,
                "  {:<12} {:<17} {:>28}   {:>28}   {:>9}",
                r.process,
                if r.topic.is_empty() {
                    "its heartbeat"
                } else {
                    &r.topic
                },
                three(&r.kill_to_publishing),
                three(&r.supervisor_downtime),
                r.plc_trips
            );
        }
        let a = &self.action_kill;
        let _ = writeln!(
            s,
            "  action SIGKILL while driving (bridge deadline {} ms), {} kills: kill -> first command {}; \
             set-point fell to zero {} times; largest fall: set-point {:.3} m/s, speed {:.3} m/s",
            a.command_deadline_ms,
            a.kills,
            three(&a.kill_to_first_command),
            a.zero_setpoint,
            a.max_setpoint_drop_mps,
            a.max_speed_drop_mps
        );
        s.push_str(&crate::protective::table(&self.protective));
        if let Some(r) = &self.recorder {
            s.push_str(&r.table());
        }
        s
    }
}
