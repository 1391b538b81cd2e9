//! vehicle.toml's `[fleet]` table: who this vehicle is to the fleet and
//! where its manager is. Read here (like `[camera]` by the camera crate),
//! so that the shared config knows nothing of Zenoh.

use anyhow::{Context, Result, bail};
use serde::Deserialize;
use shared::config::VehicleConfig;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetConfig {
    /// VDA 5050's serialNumber; empty: the vehicle id.
    #[serde(default)]
    pub serial: String,
    /// The fleet manager's Zenoh endpoints (`forkmesh fleet run --listen`).
    #[serde(default = "default_endpoints")]
    pub connect: Vec<String>,
    /// The link's own endpoints; empty: a free port (Zenoh's default).
    #[serde(default)]
    pub listen: Vec<String>,
    /// An unchanged state goes out this often (VDA 5050: at least every 30 s;
    /// the issue asks 1 Hz).
    #[serde(default = "default_state_period_ms")]
    pub state_period_ms: u64,
    /// A via point of the order counts as reached within this of it, m.
    #[serde(default = "default_reach_m")]
    pub reach_m: f64,
}

pub fn default_endpoints() -> Vec<String> {
    vec!["tcp/127.0.0.1:7447".into()]
}

fn default_state_period_ms() -> u64 {
    1000
}

fn default_reach_m() -> f64 {
    1.0
}

impl FleetConfig {
    /// The `[fleet]` table of `cfg` (absent: the defaults), checked.
    pub fn from_vehicle(cfg: &VehicleConfig) -> Result<Self> {
        let table = cfg.fleet.clone();
        let mut f: FleetConfig = table
            .try_into()
            .context("vehicle.toml [fleet]: not a fleet table")?;
        if f.serial.is_empty() {
            f.serial = cfg.id.clone();
        }
        // One level of the key expressions: no wildcard, no separator.
        if f.serial.contains(['/', '*', '$', '?', '#']) {
            bail!(
                "vehicle.toml [fleet] serial = {:?}: one key level (no / * $ ? #)",
                f.serial
            );
        }
        if f.connect.is_empty() {
            bail!("vehicle.toml [fleet] connect: the manager's endpoint (e.g. tcp/127.0.0.1:7447)");
        }
        if !(100..=30_000).contains(&f.state_period_ms) {
            bail!(
                "vehicle.toml [fleet] state_period_ms = {}: 100 to 30000 ms",
                f.state_period_ms
            );
        }
        if !(f.reach_m > 0.0 && f.reach_m <= 5.0) {
            bail!(
                "vehicle.toml [fleet] reach_m = {}: above 0, at most 5 m",
                f.reach_m
            );
        }
        Ok(f)
    }
}
