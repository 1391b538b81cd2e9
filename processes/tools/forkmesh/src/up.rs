//! `forkmesh up`: the supervisor on the vehicle (or, with --sim, on the
//! simulated vehicle); with --mission, it also follows the mission to its end
//! (live progress, JSON summary, SVG picture) and then stops the mesh.

use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
pub struct UpArgs {
    /// Also start the simulator (the built-in simulated vehicle and its devices).
    #[arg(long)]
    pub sim: bool,
    /// The mesh to supervise (default: config/mesh.toml).
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// Write the death history (JSON) here when stopping.
    #[arg(long)]
    pub history: Option<PathBuf>,
    /// Run this mission (config/missions/*.toml): its tasks go to the
    /// deliberative layer, its events to the simulator; the mesh stops when
    /// it ends.
    #[arg(long)]
    pub mission: Option<PathBuf>,
    /// The map (default: the mission's, else vehicle.toml's site.map).
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Where the mission's JSON summary goes (default target/forkmesh/<mission>.json).
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Where the mission's SVG picture goes (default target/forkmesh/<mission>.svg).
    #[arg(long)]
    pub svg: Option<PathBuf>,
    /// Give up on the mission after this long, s.
    #[arg(long, default_value_t = 900.0)]
    pub timeout_s: f64,
    /// Sensor periods of a mission run: the paper's (NAV200 100 ms, laser
    /// and camera 500 ms), a fast profile (laser and camera 100 ms), or as
    /// vehicle.toml says.
    #[arg(long, value_enum, default_value = "paper")]
    pub sensors: SensorProfile,
    /// Record every topic into this MCAP file, from a supervised recorder
    /// (mesh.toml's `record_only` process); a restarted recorder writes the
    /// next segment (FILE's stem.1.mcap, ...).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// A vehicle of a fleet: also start the fleet link (mesh.toml's
    /// `fleet_only` process), which takes its orders from `forkmesh fleet
    /// run` over Zenoh (vehicle.toml's `[fleet]`).
    #[arg(long)]
    pub fleet: bool,
    /// Where every process writes `<process>.log` (default: $FORKMESH_LOG_DIR,
    /// else mesh.toml's supervisor.log_dir, target/forkmesh/logs).
    #[arg(long)]
    pub log_dir: Option<PathBuf>,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensorProfile {
    Paper,
    Fast,
    Config,
}

impl SensorProfile {
    /// The `FORKMESH_SET` entries of the profile (the URG scans every 100 ms;
    /// skipping 4 of 5 gives 500 ms).
    pub fn overrides(self) -> &'static [&'static str] {
        match self {
            Self::Paper => &["sensors.lrf_scan_skip=4", "camera.rate_hz=2.0"],
            Self::Fast => &["sensors.lrf_scan_skip=0", "camera.rate_hz=10.0"],
            Self::Config => &[],
        }
    }
}

impl UpArgs {
    /// `cargo run --release` with no arguments: the paper's mission on the
    /// simulated vehicle.
    pub fn simulated() -> Self {
        Self {
            sim: true,
            mesh: None,
            history: None,
            mission: Some(PathBuf::from("config/missions/paper.toml")),
            map: None,
            summary: None,
            svg: None,
            timeout_s: 900.0,
            sensors: SensorProfile::Paper,
            record: None,
            fleet: false,
            log_dir: None,
        }
    }
}

pub fn up(args: UpArgs) -> Result<()> {
    let dir = log_dir(&args);
    // SAFETY: first thing in `forkmesh up`, before any thread is started
    // (no iceoryx2 node yet, logging spawns none): no other thread reads the
    // environment while it changes. The children inherit it.
    unsafe {
        std::env::set_var(shared::logging::LOG_DIR_ENV, &dir);
    }
    shared::logging::init_to("supervisor", &dir, shared::logging::Terminal::Full);
    if args.mission.is_some() {
        return crate::mission::run(args);
    }
    let (_cfg, domain) = crate::load()?;
    // First: a second `up` in the domain of a running mesh touches nothing.
    let launch = supervisor::Launch::claim(&domain, args.sim)?;
    supervisor::up(
        supervisor::Options {
            sim: args.sim,
            mesh_file: args.mesh,
            history_file: args.history,
            stop: None,
            launch,
            record: args.record,
            fleet: args.fleet,
        },
        &domain,
    )
}

/// `--log-dir`, else `$FORKMESH_LOG_DIR`, else the mesh file's
/// `supervisor.log_dir` (a mesh file that does not load is reported by the
/// supervisor itself, later): made absolute, so that it means the same to
/// every child.
fn log_dir(args: &UpArgs) -> PathBuf {
    let dir = args
        .log_dir
        .clone()
        .or_else(shared::logging::log_dir)
        .or_else(|| {
            let mesh = match &args.mesh {
                Some(f) => shared::config::MeshConfig::load(f),
                None => shared::config::MeshConfig::load_default(),
            };
            mesh.ok().map(|m| m.supervisor.log_dir)
        })
        .unwrap_or_else(|| PathBuf::from("target/forkmesh/logs"));
    std::path::absolute(&dir).unwrap_or(dir)
}
