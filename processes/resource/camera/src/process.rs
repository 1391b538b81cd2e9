//! The camera process: frames in (sim/frame or a webcam), resource/pose and
//! resource/vehicle (fork height) in, resource/pallet out at the configured rate.
//! deliberative/plan in: the tag measured is the one of the pallet the running
//! task names ([`crate::wanted`]); vehicle.toml's `camera.tag_id` until then.
//!
//! A frame is measured as soon as it arrives, in place in shared memory; its
//! result then waits until a vehicle pose newer than the frame's stamp has
//! arrived, so the pose at the stamp is interpolated, never extrapolated (the
//! NAV200 gives a fix every 100 ms; a frame waits at most `pose_wait_ms`, then
//! is published as not valid). Results are published in frame order.
//!
//! Poses and fork heights are collected by a thread of their own: the topics
//! keep only their newest sample, so a loop busy measuring a frame would lose
//! the very poses around the frame's stamp.

use crate::config::{CameraConfig, Source};
use crate::estimate::{Estimate, Measured, Measurer, Rejection, Tracker};
use crate::history::{History, Lookup};
use crate::source::{FrameSource, SimFrames};
use anyhow::{Context, Result};
use iceoryx2::prelude::*;
use shared::clock::now_ns;
use shared::config::VehicleConfig;
use shared::geometry::Pose2;
use shared::ipc::{Domain, Mesh, Pub};
use shared::msg::Pallet;
use shared::stats::{Latency, PublishLog};
use shared::topics;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The process entry point (`forkmesh run camera`).
pub fn run(cfg: &VehicleConfig, domain: &Domain) -> Result<()> {
    let cam = CameraConfig::load_for(cfg).context("camera configuration")?;
    let stop = AtomicBool::new(false);
    run_with(&cam, domain, &stop)
}

/// Run until SIGINT / SIGTERM or until `stop` is set (tests).
pub fn run_with(cam: &CameraConfig, domain: &Domain, stop: &AtomicBool) -> Result<()> {
    let mesh = Mesh::open("camera", domain)?;
    let source: Box<dyn FrameSource> = match cam.source {
        Source::Sim => Box::new(SimFrames::open(&mesh)?),
        #[cfg(feature = "v4l2")]
        Source::V4l2 => Box::new(crate::source::V4l2Frames::open(
            &cam.device,
            cam.width_px,
            cam.height_px,
        )?),
        #[cfg(not(feature = "v4l2"))]
        Source::V4l2 => {
            anyhow::bail!("camera.source = \"v4l2\" needs a build with the `v4l2` feature")
        }
    };
    run_loop(cam, &mesh, source.as_ref(), stop)
}

/// Vehicle poses and fork heights by stamp, shared with the collector thread.
struct Histories {
    poses: History<Pose2>,
    forks: History<f64>,
}

type Shared = Arc<Mutex<Histories>>;

struct State {
    cam: CameraConfig,
    measurer: Measurer,
    tracker: Tracker,
    histories: Shared,
    pending: VecDeque<Measured>,
    last_processed: Option<u64>,
    last_frame: Instant,
    last_timeout_publish: Instant,
    seq: u64,
    detect: Latency,
    detect_since: Instant,
    log: PublishLog,
}

/// Sets the flag when dropped: the collector ends with the main loop, however it ends.
struct Done<'a>(&'a AtomicBool);

impl Drop for Done<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

fn run_loop(
    cam: &CameraConfig,
    mesh: &Mesh,
    source: &dyn FrameSource,
    stop: &AtomicBool,
) -> Result<()> {
    let gap_ns = cam.pose_max_gap_ms * 1_000_000;
    let histories: Shared = Arc::new(Mutex::new(Histories {
        poses: History::new(64, gap_ns),
        forks: History::new(256, gap_ns),
    }));
    let done = AtomicBool::new(false);
    let domain = mesh.domain.clone();
    std::thread::scope(|s| {
        let collector = s.spawn(|| collect(&domain, &histories, stop, &done));
        let result = {
            let _done = Done(&done);
            frames_loop(cam, mesh, source, stop, histories.clone())
        };
        let collected = collector
            .join()
            .unwrap_or_else(|_| Err(anyhow::anyhow!("pose collector panicked")));
        result.and(collected)
    })
}

/// The collector thread: every pose and fork height into the histories.
fn collect(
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

fn frames_loop(
    cam: &CameraConfig,
    mesh: &Mesh,
    source: &dyn FrameSource,
    stop: &AtomicBool,
    histories: Shared,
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
    let mut st = State {
        cam: cam.clone(),
        measurer: Measurer::new(cam)?,
        tracker: Tracker::new(cam),
        histories,
        pending: VecDeque::new(),
        last_processed: None,
        last_frame: Instant::now(),
        last_timeout_publish: Instant::now(),
        seq: 0,
        detect: Latency::new(),
        detect_since: Instant::now(),
        log: PublishLog::new("resource/pallet", Duration::from_secs(10)),
    };
    tracing::info!(
        "camera: tag36h11 id {}, {:.0} mm, {:?} frames at {} Hz",
        cam.tag_id,
        cam.tag_size_m * 1e3,
        cam.source,
        cam.rate_hz
    );
    while !stop.load(Ordering::Relaxed) {
        // The supervisor's heartbeat, from this loop: a hung detection stops it.
        mesh.beat();
        let r =
            waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, tick)?;
        // An interrupt alone (the SIGCONT of a resume) is no reason to stop.
        if shared::ipc::terminates(r) {
            break;
        }
        if let Some(id) = plans.latest()?.as_ref().and_then(crate::wanted::engage_tag) {
            st.want(id);
        }
        source.drain();
        source.poll(&mut |frame| {
            st.on_frame(frame.stamp_ns, frame.pixels, frame.width, frame.height)
        })?;
        st.resolve(&pallets)?;
        st.frame_timeout(&pallets)?;
    }
    Ok(())
}

impl State {
    /// Measure the tag `id` from the next frame on.
    fn want(&mut self, id: u32) {
        if id != self.measurer.tag_id() {
            tracing::info!("camera: now measuring tag36h11 id {id} (the task's pallet)");
            self.measurer.set_tag(id);
            self.tracker.set_tag(id);
            self.cam.tag_id = id;
        }
    }

    fn on_frame(&mut self, stamp_ns: u64, pixels: &[u8], width: usize, height: usize) {
        self.last_frame = Instant::now();
        // The configured rate: frames that come faster are skipped.
        let period = self.cam.period_ns();
        if self
            .last_processed
            .is_some_and(|last| stamp_ns < last + period * 9 / 10)
        {
            return;
        }
        self.last_processed = Some(stamp_ns);
        let t0 = now_ns();
        let m = self.measurer.measure(stamp_ns, pixels, width, height);
        self.detect.record_between(t0, now_ns());
        if self.detect_since.elapsed() >= Duration::from_secs(10) {
            tracing::info!(
                "camera: detection time {}",
                self.detect.percentiles().line()
            );
            self.detect.reset();
            self.detect_since = Instant::now();
        }
        if self.pending.len() >= 4 {
            // Should not happen at 2 Hz; keep the newest.
            self.pending.pop_front();
        }
        self.pending.push_back(m);
    }

    /// Publish the pending results whose vehicle pose is known (or will not be).
    fn resolve(&mut self, out: &Pub<Pallet>) -> Result<()> {
        let wait_ns = self.cam.pose_wait_ms * 1_000_000;
        while let Some(m) = self.pending.front().copied() {
            let stamp = m.frame_stamp_ns;
            let waited_out = now_ns().saturating_sub(stamp) > wait_ns;
            let estimate = if m.result.is_err() {
                self.tracker.update(&m, None, 0.0)
            } else {
                let (pose, lift) = {
                    let h = self.histories.lock().unwrap_or_else(|p| p.into_inner());
                    let lift = if self.cam.on_carriage {
                        h.forks.at(stamp)
                    } else {
                        Lookup::Found(0.0)
                    };
                    (h.poses.at(stamp), lift)
                };
                match (pose, lift) {
                    (Lookup::Found(p), Lookup::Found(l)) => self.tracker.update(&m, Some(p), l),
                    (Lookup::Missing, _) | (_, Lookup::Missing) => {
                        self.tracker.update(&m, None, 0.0)
                    }
                    _ if waited_out => self.tracker.update(&m, None, 0.0),
                    _ => break,
                }
            };
            self.pending.pop_front();
            self.publish(out, &estimate)?;
        }
        Ok(())
    }

    /// No frames: say so at the configured rate.
    fn frame_timeout(&mut self, out: &Pub<Pallet>) -> Result<()> {
        let timeout = Duration::from_millis(self.cam.frame_timeout_ms);
        let period = Duration::from_nanos(self.cam.period_ns());
        if self.last_frame.elapsed() > timeout && self.last_timeout_publish.elapsed() >= period {
            self.last_timeout_publish = Instant::now();
            let e = Estimate::invalid(0, self.cam.tag_id, Rejection::NoFrame);
            self.publish(out, &e)?;
        }
        Ok(())
    }

    fn publish(&mut self, out: &Pub<Pallet>, e: &Estimate) -> Result<()> {
        self.seq += 1;
        if let Some(why) = e.rejection {
            tracing::debug!("camera: frame {}: not valid: {why}", e.frame_stamp_ns);
        }
        out.publish(Pallet {
            stamp_ns: now_ns(),
            frame_stamp_ns: e.frame_stamp_ns,
            seq: self.seq,
            tag_id: e.tag_id,
            valid: e.valid,
            x_m: e.pallet.x_m,
            y_m: e.pallet.y_m,
            theta_rad: e.pallet.theta_rad,
            z_m: e.pallet.z_m,
            quality: e.quality,
        })?;
        if e.frame_stamp_ns != 0 {
            self.log.published(e.frame_stamp_ns);
        }
        Ok(())
    }
}
