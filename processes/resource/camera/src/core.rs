//! What the camera process decides, as plain values: which frames to measure
//! (the configured rate), when a measured frame's result may go out (once the
//! vehicle pose at its stamp is known, or will not be), the "no frame" report
//! at the rate, the tag the task names, and the seq numbering of
//! resource/pallet. The shell ([`crate::process`]) moves frames, poses and
//! plans in and publishes the [`Pallet`]s this returns.
//!
//! Time comes in as `now_ns` (shared::clock::now_ns in the shell), so every
//! rule here is a unit test without a clock, iceoryx2 or threads; so does the
//! shell's measure of the detection time, whose percentiles this keeps.
//!
//! A result waits for a pose newer than its frame: the pose at the stamp is
//! interpolated, never extrapolated (the NAV200 gives a fix every 100 ms); a
//! result waits at most `pose_wait_ms`, then goes out as not valid. Results go
//! out in frame order: one still waiting holds back those behind it.

use crate::config::CameraConfig;
use crate::detect::DetectError;
use crate::estimate::{Estimate, Measured, Measurer, Rejection, Tracker};
use crate::history::{History, Lookup};
use shared::geometry::Pose2;
use shared::msg::Pallet;
use shared::stats::{Latency, Percentiles};
use std::collections::VecDeque;

/// Vehicle poses and fork heights by stamp (the shell's collector fills them).
pub struct Histories {
    pub poses: History<Pose2>,
    pub forks: History<f64>,
}

impl Histories {
    /// Interpolation between samples at most `pose_max_gap_ms` apart.
    pub fn new(cam: &CameraConfig) -> Self {
        let gap_ns = cam.pose_max_gap_ms * 1_000_000;
        Self {
            poses: History::new(64, gap_ns),
            forks: History::new(256, gap_ns),
        }
    }
}

/// Results waiting for their vehicle pose: more should not happen at 2 Hz.
const MAX_PENDING: usize = 4;

/// How often the detection time is logged.
const DETECT_LOG_NS: u64 = 10_000_000_000;

pub struct CameraCore {
    cam: CameraConfig,
    measurer: Measurer,
    tracker: Tracker,
    pending: VecDeque<Measured>,
    last_processed: Option<u64>,
    last_frame_ns: u64,
    last_timeout_ns: u64,
    seq: u64,
    detect: Latency,
    detect_since_ns: u64,
}

impl CameraCore {
    /// A core started at `now_ns`: the frame timeout counts from here.
    pub fn new(cam: &CameraConfig, now_ns: u64) -> Result<Self, DetectError> {
        Ok(Self {
            cam: cam.clone(),
            measurer: Measurer::new(cam)?,
            tracker: Tracker::new(cam),
            pending: VecDeque::new(),
            last_processed: None,
            last_frame_ns: now_ns,
            last_timeout_ns: now_ns,
            seq: 0,
            detect: Latency::new(),
            detect_since_ns: now_ns,
        })
    }

    /// The tag measured now (vehicle.toml's until the plan names another).
    pub fn tag_id(&self) -> u32 {
        self.cam.tag_id
    }

    /// Measure the tag `id` from the next frame on; true if that is a change.
    pub fn want(&mut self, id: u32) -> bool {
        if id == self.measurer.tag_id() {
            return false;
        }
        self.measurer.set_tag(id);
        self.tracker.set_tag(id);
        self.cam.tag_id = id;
        true
    }

    /// A frame arrived at `now_ns`. Frames that come faster than the
    /// configured rate (by their stamps, with 10 % slack) are skipped; true if
    /// this one was measured (its result is now pending).
    pub fn on_frame(
        &mut self,
        now_ns: u64,
        stamp_ns: u64,
        pixels: &[u8],
        width: usize,
        height: usize,
    ) -> bool {
        self.last_frame_ns = now_ns;
        let period = self.cam.period_ns();
        if self
            .last_processed
            .is_some_and(|last| stamp_ns < last + period * 9 / 10)
        {
            return false;
        }
        self.last_processed = Some(stamp_ns);
        let m = self.measurer.measure(stamp_ns, pixels, width, height);
        self.enqueue(m);
        true
    }

    /// A measured frame took `start_ns..end_ns` (the shell's clock around
    /// [`Self::on_frame`]): the percentiles to log, every 10 s.
    pub fn detection_time(&mut self, start_ns: u64, end_ns: u64) -> Option<Percentiles> {
        self.detect.record_between(start_ns, end_ns);
        if end_ns.saturating_sub(self.detect_since_ns) < DETECT_LOG_NS {
            return None;
        }
        let p = self.detect.percentiles();
        self.detect.reset();
        self.detect_since_ns = end_ns;
        Some(p)
    }

    fn enqueue(&mut self, m: Measured) {
        if self.pending.len() >= MAX_PENDING {
            // Keep the newest.
            self.pending.pop_front();
        }
        self.pending.push_back(m);
    }

    /// The pending results whose vehicle pose is known (or will not be), in
    /// frame order, stamped `now_ns`.
    pub fn resolve(&mut self, now_ns: u64, h: &Histories) -> Vec<Pallet> {
        let wait_ns = self.cam.pose_wait_ms * 1_000_000;
        let mut out = Vec::new();
        while let Some(m) = self.pending.front().copied() {
            let stamp = m.frame_stamp_ns;
            let waited_out = now_ns.saturating_sub(stamp) > wait_ns;
            let estimate = if m.result.is_err() {
                self.tracker.update(&m, None, 0.0)
            } else {
                let lift = if self.cam.on_carriage {
                    h.forks.at(stamp)
                } else {
                    Lookup::Found(0.0)
                };
                match (h.poses.at(stamp), lift) {
                    (Lookup::Found(p), Lookup::Found(l)) => self.tracker.update(&m, Some(p), l),
                    (Lookup::Missing, _) | (_, Lookup::Missing) => {
                        self.tracker.update(&m, None, 0.0)
                    }
                    _ if waited_out => self.tracker.update(&m, None, 0.0),
                    _ => break,
                }
            };
            self.pending.pop_front();
            out.push(self.pallet(now_ns, &estimate));
        }
        out
    }

    /// No frame for `frame_timeout_ms`: a "no frame" report, at most one a period.
    pub fn frame_timeout(&mut self, now_ns: u64) -> Option<Pallet> {
        let timeout_ns = self.cam.frame_timeout_ms * 1_000_000;
        if now_ns.saturating_sub(self.last_frame_ns) > timeout_ns
            && now_ns.saturating_sub(self.last_timeout_ns) >= self.cam.period_ns()
        {
            self.last_timeout_ns = now_ns;
            let e = Estimate::invalid(0, self.cam.tag_id, Rejection::NoFrame);
            return Some(self.pallet(now_ns, &e));
        }
        None
    }

    /// The next resource/pallet sample.
    fn pallet(&mut self, now_ns: u64, e: &Estimate) -> Pallet {
        self.seq += 1;
        if let Some(why) = e.rejection {
            tracing::debug!("camera: frame {}: not valid: {why}", e.frame_stamp_ns);
        }
        Pallet {
            stamp_ns: now_ns,
            frame_stamp_ns: e.frame_stamp_ns,
            seq: self.seq,
            tag_id: e.tag_id,
            valid: e.valid,
            x_m: e.pallet.x_m,
            y_m: e.pallet.y_m,
            theta_rad: e.pallet.theta_rad,
            z_m: e.pallet.z_m,
            quality: e.quality,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::Measurement;
    use crate::geometry::{CameraModel, PalletPose};
    use crate::pose::UprightFit;

    const MS: u64 = 1_000_000;
    const S: u64 = 1_000_000_000;

    fn core(cam: &CameraConfig) -> CameraCore {
        CameraCore::new(cam, 0).unwrap()
    }

    /// A grey frame: no tag in view, so its result (NoTag) needs no pose.
    fn blank(cam: &CameraConfig) -> (Vec<u8>, usize, usize) {
        let k = cam.intrinsics();
        (vec![128; k.width * k.height], k.width, k.height)
    }

    fn frame(c: &mut CameraCore, cam: &CameraConfig, now_ns: u64, stamp_ns: u64) -> bool {
        let (px, w, h) = blank(cam);
        c.on_frame(now_ns, stamp_ns, &px, w, h)
    }

    /// The pallet 3 m ahead of the carriage, as a measured frame would give it.
    fn measured(stamp_ns: u64, tag_id: u32) -> Measured {
        Measured {
            frame_stamp_ns: stamp_ns,
            result: Ok(Measurement {
                tag_id,
                pallet: PalletPose::new(3.0, 0.5, 0.1, 0.05),
                sigma_m: 0.001,
                sigma_rad: 0.001,
                quality: 0.8,
                decision_margin: 150.0,
                rms_px: 0.05,
                noise_ratio: 0.01,
                fit: UprightFit {
                    centre: Default::default(),
                    psi: 0.1,
                    cov: Default::default(),
                    rms_px: 0.05,
                    inliers: 100,
                    points: 100,
                    mirror_ratio: 10.0,
                    mirror_psi: 0.1,
                },
            }),
            seen_id: Some(tag_id),
        }
    }

    /// The vehicle along x at 1 m/s (fork at 0.2 m) from 0 to `until_ns`, every 100 ms.
    fn driving(cam: &CameraConfig, until_ns: u64) -> Histories {
        let mut h = Histories::new(cam);
        for t in (0..=until_ns).step_by(100 * MS as usize) {
            h.poses.push(t, Some(Pose2::new(t as f64 * 1e-9, 0.0, 0.0)));
            h.forks.push(t, Some(0.2));
        }
        h
    }

    #[test]
    fn frames_faster_than_the_rate_are_skipped() {
        let cam = CameraConfig::default(); // 2 Hz: 500 ms, 450 ms with the slack
        let mut c = core(&cam);
        assert!(frame(&mut c, &cam, S, S));
        assert!(!frame(&mut c, &cam, S + 300 * MS, S + 300 * MS));
        assert!(!frame(&mut c, &cam, S + 449 * MS, S + 449 * MS));
        assert!(frame(&mut c, &cam, S + 450 * MS, S + 450 * MS));
        // The rate counts from the last frame measured, by the frames' stamps.
        assert!(!frame(&mut c, &cam, 5 * S, S + 800 * MS));
        assert!(frame(&mut c, &cam, 5 * S, S + 900 * MS));
        let out = c.resolve(5 * S, &Histories::new(&cam));
        let stamps: Vec<u64> = out.iter().map(|p| p.frame_stamp_ns).collect();
        assert_eq!(stamps, [S, S + 450 * MS, S + 900 * MS]);
        assert!(out.iter().all(|p| !p.valid && p.tag_id == cam.tag_id));
    }

    #[test]
    fn a_result_waits_for_a_newer_pose_and_goes_out_with_it() {
        let cam = CameraConfig::default();
        let mut c = core(&cam);
        let stamp = S + 150 * MS;
        c.enqueue(measured(stamp, cam.tag_id));
        let mut h = driving(&cam, S + 100 * MS);
        assert!(
            c.resolve(S + 160 * MS, &h).is_empty(),
            "no pose after the stamp yet"
        );
        assert!(c.resolve(S + 250 * MS, &h).is_empty());
        h.poses.push(S + 200 * MS, Some(Pose2::new(1.2, 0.0, 0.0)));
        assert!(c.resolve(S + 260 * MS, &h).is_empty(), "nor a fork height");
        h.forks.push(S + 200 * MS, Some(0.2));
        let out = c.resolve(S + 270 * MS, &h);
        // Vehicle at x 1.15 (interpolated), heading 0; the lift adds to z.
        let want = Pallet {
            stamp_ns: S + 270 * MS,
            frame_stamp_ns: stamp,
            seq: 1,
            tag_id: cam.tag_id,
            valid: true,
            x_m: 1.15 + 3.0,
            y_m: 0.5,
            theta_rad: 0.1,
            z_m: 0.25,
            quality: 0.8,
        };
        assert_eq!(out.len(), 1, "{out:?}");
        let p = out[0];
        assert!(
            (p.x_m - want.x_m).abs() < 1e-9 && (p.z_m - want.z_m).abs() < 1e-9,
            "{p:?}"
        );
        assert_eq!(
            Pallet {
                x_m: want.x_m,
                z_m: want.z_m,
                ..p
            },
            want
        );
        assert!(c.resolve(S + 280 * MS, &h).is_empty(), "published once");
    }

    #[test]
    fn off_the_carriage_the_lift_is_not_waited_for() {
        let cam = CameraConfig {
            on_carriage: false,
            ..Default::default()
        };
        let mut c = core(&cam);
        c.enqueue(measured(S + 150 * MS, cam.tag_id));
        let mut h = driving(&cam, S + 100 * MS);
        h.poses.push(S + 200 * MS, Some(Pose2::new(1.2, 0.0, 0.0)));
        let out = c.resolve(S + 210 * MS, &h);
        assert!(out.len() == 1 && out[0].valid, "{out:?}");
        assert!((out[0].z_m - 0.05).abs() < 1e-9, "no lift: {}", out[0].z_m);
    }

    #[test]
    fn a_pose_that_never_comes_is_not_valid_after_pose_wait_ms() {
        let cam = CameraConfig::default(); // pose_wait_ms 250
        let mut c = core(&cam);
        c.enqueue(measured(S, cam.tag_id));
        let h = driving(&cam, S - 100 * MS);
        assert!(
            c.resolve(S + 250 * MS, &h).is_empty(),
            "still waiting at 250 ms"
        );
        let out = c.resolve(S + 251 * MS, &h);
        assert_eq!(out.len(), 1);
        assert!(!out[0].valid && out[0].frame_stamp_ns == S && out[0].seq == 1);
        assert_eq!((out[0].x_m, out[0].quality), (0.0, 0.0), "no guessed pose");
    }

    #[test]
    fn a_missing_pose_or_fork_height_is_not_valid_at_once() {
        let cam = CameraConfig::default();
        // An invalid fix around the stamp.
        let mut c = core(&cam);
        c.enqueue(measured(S + 150 * MS, cam.tag_id));
        let mut h = driving(&cam, S + 100 * MS);
        h.poses.push(S + 200 * MS, None);
        h.forks.push(S + 200 * MS, Some(0.2));
        let out = c.resolve(S + 160 * MS, &h);
        assert!(out.len() == 1 && !out[0].valid, "{out:?}");
        // A fork height that is not known (older than the history).
        let mut c = core(&cam);
        c.enqueue(measured(S + 150 * MS, cam.tag_id));
        let mut h = Histories::new(&cam);
        h.poses.push(S, Some(Pose2::new(0.0, 0.0, 0.0)));
        h.poses.push(S + 200 * MS, Some(Pose2::new(0.2, 0.0, 0.0)));
        h.forks.push(S + 180 * MS, Some(0.0));
        h.forks.push(S + 200 * MS, Some(0.0));
        let out = c.resolve(S + 160 * MS, &h);
        assert!(out.len() == 1 && !out[0].valid, "{out:?}");
    }

    #[test]
    fn no_frames_give_one_no_frame_report_a_period() {
        let cam = CameraConfig::default(); // timeout 1500 ms, period 500 ms
        let mut c = CameraCore::new(&cam, 10 * S).unwrap();
        assert_eq!(c.frame_timeout(10 * S + 1500 * MS), None, "not yet over");
        let first = c
            .frame_timeout(10 * S + 1501 * MS)
            .expect("over the timeout");
        let want = Pallet {
            stamp_ns: 10 * S + 1501 * MS,
            frame_stamp_ns: 0,
            seq: 1,
            tag_id: cam.tag_id,
            valid: false,
            ..Default::default()
        };
        assert_eq!(first, want);
        // Polled every 10 ms for 5 s more: one report each 500 ms, not more.
        let mut at = Vec::new();
        for k in 1..=500 {
            let now = 10 * S + 1501 * MS + k * 10 * MS;
            if let Some(p) = c.frame_timeout(now) {
                at.push((now - (10 * S + 1501 * MS), p.seq));
            }
        }
        let want: Vec<(u64, u64)> = (1..=10).map(|i| (i * 500 * MS, i + 1)).collect();
        assert_eq!(at, want);
        // A frame ends the reports, until it is the last one for the timeout.
        let t = 20 * S;
        frame(&mut c, &cam, t, t);
        c.resolve(t, &Histories::new(&cam));
        assert_eq!(c.frame_timeout(t + 1500 * MS), None);
        assert!(c.frame_timeout(t + 1501 * MS).is_some());
    }

    #[test]
    fn results_go_out_in_frame_order_numbered_1_2_3() {
        let cam = CameraConfig {
            pose_wait_ms: 2000,
            ..Default::default()
        };
        let mut c = core(&cam);
        c.enqueue(measured(S + 150 * MS, cam.tag_id));
        // Two frames without a tag: their results need no pose.
        frame(&mut c, &cam, S + 660 * MS, S + 650 * MS);
        frame(&mut c, &cam, S + 1160 * MS, S + 1150 * MS);
        let mut h = driving(&cam, S + 100 * MS);
        assert!(
            c.resolve(S + 1200 * MS, &h).is_empty(),
            "the first waits for its pose and holds back the two behind it"
        );
        h.poses.push(S + 200 * MS, Some(Pose2::new(1.2, 0.0, 0.0)));
        h.forks.push(S + 200 * MS, Some(0.2));
        let out = c.resolve(S + 1210 * MS, &h);
        let got: Vec<(u64, u64, bool)> = out
            .iter()
            .map(|p| (p.frame_stamp_ns, p.seq, p.valid))
            .collect();
        assert_eq!(
            got,
            [
                (S + 150 * MS, 1, true),
                (S + 650 * MS, 2, false),
                (S + 1150 * MS, 3, false)
            ]
        );
        let timeout = c.frame_timeout(10 * S).map(|p| p.seq);
        assert_eq!(timeout, Some(4), "one seq for every report");
    }

    #[test]
    fn at_most_four_results_wait_and_the_oldest_goes() {
        let cam = CameraConfig::default();
        let mut c = core(&cam);
        for k in 1..=6 {
            c.enqueue(measured(k * S, cam.tag_id));
        }
        let out = c.resolve(100 * S, &Histories::new(&cam));
        let stamps: Vec<u64> = out.iter().map(|p| p.frame_stamp_ns).collect();
        assert_eq!(stamps, [3 * S, 4 * S, 5 * S, 6 * S]);
    }

    #[test]
    fn the_detection_time_comes_out_every_10_s_then_starts_afresh() {
        let cam = CameraConfig::default();
        let mut c = core(&cam);
        for k in 0..19 {
            assert_eq!(
                c.detection_time(k * S / 2, k * S / 2 + 40 * MS),
                None,
                "{k}"
            );
        }
        let p = c
            .detection_time(19 * S / 2, 10 * S)
            .expect("10 s after the start");
        assert_eq!(p.samples, 20);
        assert!((39 * MS..=41 * MS).contains(&p.p50_ns), "{p:?}");
        assert!(p.max_ns >= 499 * MS, "the last frame took 500 ms: {p:?}");
        assert_eq!(c.detection_time(10 * S, 10 * S + MS), None);
        let p = c
            .detection_time(19 * S, 20 * S)
            .expect("10 s after the last log");
        assert_eq!(p.samples, 2, "counted afresh");
    }

    #[test]
    fn want_switches_the_tag() {
        let cam = CameraConfig::default();
        let mut c = core(&cam);
        assert!(!c.want(cam.tag_id), "the same tag is no change");
        assert!(c.want(7));
        assert!(!c.want(7));
        assert_eq!((c.tag_id(), c.measurer.tag_id()), (7, 7));
        frame(&mut c, &cam, S, S);
        let out = c.resolve(S, &Histories::new(&cam));
        assert_eq!(out.len(), 1);
        assert_eq!(
            out[0].tag_id, 7,
            "a frame without the tag names the wanted one"
        );
        assert_eq!(c.frame_timeout(10 * S).map(|p| p.tag_id), Some(7));
    }
}
