//! The camera process: frames in (sim/frame or a webcam), resource/pose and
//! resource/vehicle (fork height) in, resource/pallet out at the configured rate.
//! deliberative/plan in: the tag measured is the one of the pallet the running
//! task names ([`crate::wanted`]); vehicle.toml's `camera.tag_id` until then.
//!
//! The shell of [`crate::core`], which decides what to measure and when to
//! publish: it wakes on a frame or a tick, hands the core the clock's time and
//! publishes what comes back; poses come from a thread ([`crate::collect`]).

use crate::collect::{Done, Shared, collect};
use crate::config::CameraConfig;
use crate::core::{CameraCore, Histories};
use crate::source::FrameSource;
use anyhow::{Context, Result};
use iceoryx2::prelude::*;
use shared::clock::now_ns;
use shared::config::VehicleConfig;
use shared::ipc::{Domain, Mesh};
use shared::stats::PublishLog;
use shared::topics;
use std::sync::{Arc, Mutex, atomic::AtomicBool, atomic::Ordering};
use std::time::Duration;

/// The process entry point (`forkmesh run camera`).
pub fn run(cfg: &VehicleConfig, domain: &Domain) -> Result<()> {
    let cam = CameraConfig::load_for(cfg).context("camera configuration")?;
    let stop = AtomicBool::new(false);
    run_with(&cam, domain, &stop)
}

/// Run until SIGINT / SIGTERM or until `stop` is set (tests).
pub fn run_with(cam: &CameraConfig, domain: &Domain, stop: &AtomicBool) -> Result<()> {
    let mesh = Mesh::open("camera", domain)?;
    let source = crate::source::open(cam, &mesh)?;
    run_loop(cam, &mesh, source.as_ref(), stop)
}

/// The frames loop here, the pose collector beside it; each ends the other.
fn run_loop(
    cam: &CameraConfig,
    mesh: &Mesh,
    source: &dyn FrameSource,
    stop: &AtomicBool,
) -> Result<()> {
    let histories: Shared = Arc::new(Mutex::new(Histories::new(cam)));
    let done = AtomicBool::new(false);
    let domain = mesh.domain.clone();
    std::thread::scope(|s| {
        let collector = s.spawn(|| collect(&domain, &histories, stop, &done));
        let result = {
            let _done = Done(&done);
            frames_loop(cam, mesh, source, stop, &histories)
        };
        let collected = collector
            .join()
            .unwrap_or_else(|_| Err(anyhow::anyhow!("pose collector panicked")));
        result.and(collected)
    })
}

fn frames_loop(
    cam: &CameraConfig,
    mesh: &Mesh,
    source: &dyn FrameSource,
    stop: &AtomicBool,
    histories: &Shared,
) -> Result<()> {
    let pallets = mesh.publisher(topics::PALLET)?;
    let plans = mesh.subscriber(topics::PLAN)?;
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    let _g_frame = match source.listener() {
        Some(l) => Some(waitset.attach_notification(l)?),
        None => None,
    };
    // Wakes the loop for timeouts and pose arrivals, and polls a source without a listener.
    let tick = Duration::from_millis(20);
    let mut core = CameraCore::new(cam, now_ns())?;
    let mut log = PublishLog::new("resource/pallet", Duration::from_secs(10));
    let (id, mm, src, hz) = (cam.tag_id, cam.tag_size_m * 1e3, &cam.source, cam.rate_hz);
    tracing::info!("camera: tag36h11 id {id}, {mm:.0} mm, {src:?} frames at {hz} Hz");
    while !stop.load(Ordering::Relaxed) {
        // The supervisor's heartbeat, from this loop: a hung detection stops it.
        mesh.beat();
        let r =
            waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, tick)?;
        // An interrupt alone (the SIGCONT of a resume) is no reason to stop.
        if shared::ipc::terminates(r) {
            break;
        }
        if let Some(id) = plans.latest()?.as_ref().and_then(crate::wanted::engage_tag)
            && core.want(id)
        {
            tracing::info!("camera: now measuring tag36h11 id {id} (the task's pallet)");
        }
        source.drain();
        source.poll(&mut |f| {
            let t0 = now_ns();
            if core.on_frame(t0, f.stamp_ns, f.pixels, f.width, f.height)
                && let Some(p) = core.detection_time(t0, now_ns())
            {
                tracing::info!("camera: detection time {}", p.line());
            }
        })?;
        let now = now_ns();
        let out = core.resolve(now, &histories.lock().unwrap_or_else(|p| p.into_inner()));
        for p in out.into_iter().chain(core.frame_timeout(now)) {
            pallets.publish(p)?;
            if p.frame_stamp_ns != 0 {
                log.published(p.frame_stamp_ns);
            }
        }
    }
    Ok(())
}
