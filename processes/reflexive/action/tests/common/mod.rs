//! Shared helpers of the closed-loop tests: the repository's vehicle.toml and
//! a summary printer.

#![allow(dead_code)]

use action::control::{Direction, Obstacle, Pose2};
use action::offline::{LawKind, ObstacleSource, Setup};
use shared::config::VehicleConfig;

pub fn config() -> VehicleConfig {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config/vehicle.toml");
    VehicleConfig::load(&path).expect("config/vehicle.toml")
}

pub fn setup(law: LawKind, from: Pose2, to: Pose2, seed: u64) -> Setup {
    Setup {
        law,
        from,
        to,
        via: Vec::new(),
        obstacles: Vec::<Obstacle>::new(),
        direction: None::<Direction>,
        obstacles_from: ObstacleSource::Truth,
        duration_s: 120.0,
        seed,
        noise: true,
    }
}

/// Median and maximum of a sample.
pub fn median_max(v: &[f64]) -> (f64, f64) {
    let mut s: Vec<f64> = v.to_vec();
    s.sort_by(f64::total_cmp);
    if s.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    (s[s.len() / 2], s[s.len() - 1])
}

/// Noise seeds start here; FORKMESH_TEST_SEED overrides it to try other draws.
pub fn seed_base() -> u64 {
    std::env::var("FORKMESH_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1000)
}
