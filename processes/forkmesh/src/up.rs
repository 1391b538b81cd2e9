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
    /// The map (default: the mission's, else vehicle.toml's sim.map).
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
        }
    }
}

pub fn up(args: UpArgs) -> Result<()> {
    shared::logging::init("up");
    if args.mission.is_some() {
        return crate::mission::run(args);
    }
    let (_cfg, domain) = crate::load()?;
    // First: a second `up` in the domain of a running mesh touches nothing.
    let launch = supervisor::Launch::claim(&domain)?;
    supervisor::up(
        supervisor::Options {
            sim: args.sim,
            mesh_file: args.mesh,
            history_file: args.history,
            stop: None,
            launch,
            record: args.record,
        },
        &domain,
    )
}
