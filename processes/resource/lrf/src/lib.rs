//! Resource layer: the Hokuyo URG-04LX driver (SCIP 2.0). Opens the configured
//! serial port, runs the sensor's start-up sequence (QT, SCIP2.0, VV, PP, BM,
//! MD) and publishes every scan on resource/scan, stamped when its last byte
//! arrived. Survives a missing port, corrupt lines, a silent sensor and error
//! statuses: it counts, reports on the topic, re-initialises and keeps trying.

pub mod session;

use anyhow::Result;
use session::{Counters, session};
use shared::config::VehicleConfig;
use shared::ipc::{Domain, Mesh};
use shared::serial::{Line, PortSpec};
use shared::topics;
use std::time::Duration;

pub fn run(cfg: &VehicleConfig, domain: &Domain) -> Result<()> {
    let mesh = Mesh::open("lrf", domain)?;
    let scans = mesh.publisher(topics::SCAN)?;
    let spec = PortSpec::from_config(&cfg.serial.lrf);
    let timeout = Duration::from_millis(cfg.sensors.device_timeout_ms);
    let mut counters = Counters::default();
    while mesh.running() {
        let Some(mut line) = Line::open_with_backoff(&spec, |d| mesh.sleep(d)) else {
            break;
        };
        match session(
            &mesh,
            &mut line,
            &scans,
            &mut counters,
            cfg.sensors.lrf_scan_skip,
            timeout,
        ) {
            Ok(()) => break,
            Err(e) => {
                tracing::warn!("URG-04LX: {e:#}; re-initialising");
                session::report_failure(&scans, &mut counters, &e)?;
                if !mesh.sleep(Duration::from_millis(200)) {
                    break;
                }
            }
        }
    }
    // Leave the sensor quiet, as a driver should; best effort.
    if let Ok(mut line) = Line::open(&spec) {
        let _ = line.write_all(&session::quit());
    }
    Ok(())
}
