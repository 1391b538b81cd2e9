//! The webcam's view: a thread that renders what the camera sees (the pinhole
//! model of the camera crate, pallets with their AprilTags, walls) at the
//! camera's rate and publishes it on sim/frame, written in place in shared
//! memory. Its own node: iceoryx2 ports stay on the thread that made them, and
//! a render (~30 ms) must not stall the physics loop. Each frame places the
//! pallets where the sim has them now: a carried pallet moves with the fork.
//! In a world of several trucks, the other trucks' bodies are drawn too, as
//! four grey sides each (TRUCK_HEIGHT_M), where they are at the exposure.

use crate::{Sim, pose_of};
use anyhow::{Context, Result};
use camera::{CameraConfig, CameraModel};
use render::{RenderOptions, Renderer, Scene, SimPallet};
use shared::clock::now_ns;
use shared::ipc::{Domain, Mesh};
use shared::msg::Frame;
use shared::topics;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Height of another truck's body as the camera draws it (mast and guard).
pub const TRUCK_HEIGHT_M: f64 = 2.2;

/// The pallets where the sim has them now, in the sim's order.
pub fn pallets(sim: &Sim) -> Vec<SimPallet> {
    sim.pallets()
        .items
        .iter()
        .map(|p| SimPallet {
            pose: p.pose,
            tag_id: p.tag_id,
        })
        .collect()
}

pub fn spawn(sim: &Arc<Sim>, domain: &Domain) -> Result<Option<JoinHandle<()>>> {
    if !sim.cfg.sim.render_camera {
        return Ok(None);
    }
    let cam = CameraConfig::load_for(&sim.cfg).context("camera configuration")?;
    let scene = Scene::from_map(&sim.world.map, &pallets(sim), &cam.tag_placement());
    let options = RenderOptions {
        noise_dn: sim.cfg.sim.camera_noise_dn,
        seed: sim.cfg.sim.seed ^ 0xca3e,
        blur_px: 0.0,
    };
    let (sim, domain) = (sim.clone(), domain.clone());
    let period = Duration::from_secs_f64(1.0 / cam.rate_hz);
    let thread = std::thread::Builder::new()
        .name("camera".into())
        .spawn(move || {
            // Rendering is bulk work: never at the device loops' priority.
            shared::rt::leave_realtime();
            let result = (|| -> Result<()> {
                let mesh = Mesh::open("sim-camera", &domain)?;
                let frames = mesh.publisher(topics::SIM_FRAME)?;
                let mut renderer = Renderer::new(&cam, scene, options);
                let fixed_walls = renderer.scene.walls.len();
                let mut seq = 0;
                let mut next = Instant::now();
                while !sim.stopping() {
                    // The exposure: the vehicle as it is now, stamped now.
                    let (pose, fork) = {
                        let s = sim.lock();
                        let pallets = sim.pallets();
                        let now = pallets.items.iter();
                        for (drawn, p) in renderer.scene.pallets.iter_mut().zip(now) {
                            drawn.pallet.pose = p.pose;
                        }
                        (pose_of(&s.vehicle.state), s.vehicle.state.fork_m)
                    };
                    if let Some((bodies, me)) = sim.world.bodies() {
                        renderer.scene.walls.truncate(fixed_walls);
                        for e in bodies.edges_but(me) {
                            renderer
                                .scene
                                .add_wall([e[0], e[1]], [e[2], e[3]], TRUCK_HEIGHT_M);
                        }
                    }
                    let stamp = now_ns();
                    seq += 1;
                    frames.publish_in_place(|f: &mut Frame| {
                        render::render_frame(&mut renderer, &pose, fork, stamp, seq, f)
                    })?;
                    next += period;
                    let now = Instant::now();
                    if next < now {
                        next = now + period;
                    }
                    while Instant::now() < next && !sim.stopping() {
                        std::thread::sleep((next - Instant::now()).min(Duration::from_millis(20)));
                    }
                }
                Ok(())
            })();
            if let Err(e) = result {
                tracing::error!("camera view: {e:#}");
            }
        })?;
    Ok(Some(thread))
}
