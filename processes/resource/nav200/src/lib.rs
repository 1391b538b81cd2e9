//! Resource layer: the SICK NAV200 driver. Opens the configured port (19200
//! 8E1), puts the unit in standby then positioning, asks for a position every
//! poll period and publishes resource/pose, stamped when the answer's last byte
//! arrived. The unit reports its own pose; the driver turns it into the pose of
//! O_b with the mounting offset. A missing port, corrupt telegrams, a silent unit
//! and error answers are counted, reported and recovered from.

pub mod driver;

pub use driver::{Driver, vehicle_pose};

use anyhow::Result;
use shared::config::VehicleConfig;
use shared::ipc::{Domain, Mesh};
use shared::serial::{Line, PortSpec};
use shared::topics;
use std::time::Duration;

pub fn run(cfg: &VehicleConfig, domain: &Domain) -> Result<()> {
    let mesh = Mesh::open("nav200", domain)?;
    let poses = mesh.publisher(topics::POSE)?;
    let spec = PortSpec::from_config(&cfg.serial.nav200);
    let mut driver = Driver::new(cfg);
    while mesh.running() {
        let Some(mut line) = Line::open_with_backoff(&spec, |d| mesh.sleep(d)) else {
            break;
        };
        match driver.session(&mesh, &mut line, &poses) {
            Ok(()) => break,
            Err(e) => {
                tracing::warn!("NAV200: {e:#}; re-initialising");
                driver.publish_invalid(&poses, 0, 0)?;
                if !mesh.sleep(Duration::from_millis(200)) {
                    break;
                }
            }
        }
    }
    Ok(())
}
