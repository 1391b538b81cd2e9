//! The device emulators, one thread each on its own pseudo-terminal, symlinked
//! at the path vehicle.toml gives the driver.

pub mod nav200;
pub mod plc;
pub mod urg;

use crate::Sim;
use crate::pty::PtyDevice;
use anyhow::Result;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use shared::config::{Device, FaultKind};
use std::sync::Arc;
use std::thread::JoinHandle;

/// A device's line with its fault schedule applied: silent drops replies,
/// corrupt flips a bit in a share of them. `Error` is the emulator's to act on.
pub struct Line {
    pub dev: PtyDevice,
    device: Device,
    rng: StdRng,
    pub corrupted: u64,
}

impl Line {
    pub fn new(dev: PtyDevice, device: Device, seed: u64) -> Self {
        Self {
            dev,
            device,
            rng: StdRng::seed_from_u64(seed ^ device as u64),
            corrupted: 0,
        }
    }

    pub fn fault(&self, sim: &Sim) -> Option<FaultKind> {
        sim.cfg
            .sim
            .fault(self.device, sim.elapsed_s())
            .map(|f| f.kind)
    }

    /// The line is cut (sim/control): nothing crosses it either way.
    pub fn cut(&self, sim: &Sim) -> bool {
        sim.cut(self.device, sim.elapsed_s())
    }

    pub fn send(&mut self, sim: &Sim, mut bytes: Vec<u8>) {
        if self.cut(sim) {
            return;
        }
        match sim.cfg.sim.fault(self.device, sim.elapsed_s()) {
            Some(f) if f.kind == FaultKind::Silent => return,
            Some(f)
                if f.kind == FaultKind::Corrupt
                    && !bytes.is_empty()
                    && self.rng.random_bool(f.ratio) =>
            {
                let i = self.rng.random_range(0..bytes.len());
                bytes[i] ^= 1 << self.rng.random_range(0..8);
                self.corrupted += 1;
            }
            _ => {}
        }
        if let Err(e) = self.dev.write(&bytes) {
            tracing::warn!("{:?} emulator write: {e:#}", self.device);
        }
    }
}

pub fn spawn_all(sim: &Arc<Sim>) -> Result<Vec<JoinHandle<()>>> {
    let mut threads = Vec::new();
    let serial = &sim.cfg.serial;
    let urg = PtyDevice::create(&serial.lrf.path)?;
    tracing::info!("URG-04LX on {}", urg.link().display());
    let s = sim.clone();
    let line = Line::new(urg, Device::Lrf, sim.cfg.sim.seed);
    threads.push(
        std::thread::Builder::new()
            .name("urg".into())
            .spawn(move || urg::serve(s, line))?,
    );
    let nav = PtyDevice::create(&serial.nav200.path)?;
    tracing::info!("NAV200 on {}", nav.link().display());
    let s = sim.clone();
    let line = Line::new(nav, Device::Nav200, sim.cfg.sim.seed);
    threads.push(
        std::thread::Builder::new()
            .name("nav200".into())
            .spawn(move || nav200::serve(s, line))?,
    );
    let plc = PtyDevice::create(&serial.plc.path)?;
    tracing::info!("PLC on {}", plc.link().display());
    let s = sim.clone();
    let line = Line::new(plc, Device::Plc, sim.cfg.sim.seed);
    threads.push(
        std::thread::Builder::new()
            .name("plc".into())
            .spawn(move || plc::serve(s, line))?,
    );
    Ok(threads)
}
