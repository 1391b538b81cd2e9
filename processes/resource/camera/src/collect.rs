//! The camera's pose collector: a thread of its own that puts every vehicle
//! pose (resource/pose) and fork height (resource/vehicle) into the
//! [`Histories`]. The topics keep only their newest sample, so a loop busy
//! measuring a frame would lose the very poses around the frame's stamp.

use crate::core::Histories;
use anyhow::Result;
use iceoryx2::prelude::*;
use shared::geometry::Pose2;
use shared::ipc::{Domain, Mesh};
use shared::topics;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The histories, shared between the collector and the frames loop.
pub type Shared = Arc<Mutex<Histories>>;

/// Sets the flag when dropped: the collector ends with the main loop, however it ends.
pub struct Done<'a>(pub &'a AtomicBool);

impl Drop for Done<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// Collect until `stop` (the process) or `done` (the frames loop) is set.
pub fn collect(
    domain: &Domain,
    histories: &Shared,
    stop: &AtomicBool,
    done: &AtomicBool,
) -> Result<()> {
    let mesh = Mesh::open("camera-poses", domain)?;
    let pose_sub = mesh.subscriber(topics::POSE)?;
    let vehicle_sub = mesh.subscriber(topics::VEHICLE)?;
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    let _g_pose = waitset.attach_notification(pose_sub.listener())?;
    let _g_vehicle = waitset.attach_notification(vehicle_sub.listener())?;
    while !stop.load(Ordering::Relaxed) && !done.load(Ordering::Relaxed) {
        let r = waitset.wait_and_process_once_with_timeout(
            |_| CallbackProgression::Continue,
            Duration::from_millis(50),
        )?;
        // An interrupt alone (the SIGCONT of a resume) is no reason to stop.
        if shared::ipc::terminates(r) {
            break;
        }
        pose_sub.drain_events();
        vehicle_sub.drain_events();
        let pose = pose_sub.latest()?;
        let vehicle = vehicle_sub.latest()?;
        let mut h = histories.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(p) = pose {
            h.poses.push(
                p.stamp_ns,
                p.valid.then(|| Pose2::new(p.x_m, p.y_m, p.theta_rad)),
            );
        }
        if let Some(v) = vehicle {
            h.forks
                .push(v.stamp_ns, v.fork_m.is_finite().then_some(v.fork_m));
        }
    }
    Ok(())
}
