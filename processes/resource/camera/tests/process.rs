//! The process end to end over real iceoryx2: rendered frames on sim/frame
//! (written in place in shared memory, as the simulator does), vehicle poses on
//! resource/pose while the vehicle drives towards the pallet, fork heights on
//! resource/vehicle; resource/pallet is compared with the true pallet pose.
//! Then the poses stop (not valid: no vehicle pose) and the frames stop (not
//! valid: no frame, still published at the rate).

use camera::CameraModel;
use camera::{CameraConfig, PalletPose};
use render::{RenderOptions, Renderer, Scene, SimPallet, render_frame};
use shared::clock::now_ns;
use shared::geometry::{Pose2, wrap};
use shared::ipc::{Domain, Mesh, clean_domain};
use shared::msg::{Frame, Pallet, Pose, VehicleState};
use shared::stats::Latency;
use shared::topics;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::time::{Duration, Instant};

const SPEED_MPS: f64 = 0.3;

/// The vehicle drives along x from (0, 0) at SPEED_MPS, heading 0.
fn vehicle_at(t0: u64, t: u64) -> Pose2 {
    let s = (t.saturating_sub(t0)) as f64 * 1e-9;
    Pose2::new(SPEED_MPS * s, 0.02 * s, 0.01 * s)
}

#[test]
fn frames_in_pallet_out() {
    let domain = Domain {
        prefix: format!("fm_cam{}_", std::process::id()),
    };
    let cam = CameraConfig {
        rate_hz: 2.0,
        // A debug build on a busy machine may render slower than 1 frame / 1.5 s.
        frame_timeout_ms: 2000,
        ..Default::default()
    };
    // A pallet ahead at 3.5 m, turned 10 degrees, at fork height.
    let truth = PalletPose::new(3.9, 0.3, 0.17, 0.0);
    let stop = AtomicBool::new(false);
    // 0: poses and frames, 1: frames without poses, 2: nothing.
    let phase = AtomicU8::new(0);
    let t0 = now_ns();
    let mut got: Vec<(Pallet, u64)> = Vec::new();
    let mut sent_frames: Vec<u64> = Vec::new();
    std::thread::scope(|s| {
        let process = s.spawn(|| camera::run_with(&cam, &domain, &stop));
        // Poses at 10 Hz and fork heights at 50 Hz, as the NAV200 driver and the PLC bridge.
        s.spawn(|| {
            let mesh = Mesh::open("test-drivers", &domain).unwrap();
            let poses = mesh.publisher(topics::POSE).unwrap();
            let vehicle = mesh.publisher(topics::VEHICLE).unwrap();
            let mut k = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let t = now_ns();
                if k.is_multiple_of(5) && phase.load(Ordering::Relaxed) == 0 {
                    let p = vehicle_at(t0, t);
                    poses
                        .publish(Pose {
                            stamp_ns: t,
                            seq: k / 5,
                            x_m: p.x,
                            y_m: p.y,
                            theta_rad: p.theta,
                            quality: 100,
                            reflectors: 4,
                            valid: true,
                            dropped_frames: 0,
                        })
                        .unwrap();
                }
                vehicle
                    .publish(VehicleState {
                        stamp_ns: t,
                        seq: k,
                        fork_m: 0.0,
                        ready: true,
                        ..Default::default()
                    })
                    .unwrap();
                k += 1;
                std::thread::sleep(Duration::from_millis(20));
            }
        });
        // The simulator's side: render at the camera rate straight into the loaned sample.
        let frames = s.spawn(|| {
            let mesh = Mesh::open("test-sim", &domain).unwrap();
            let publisher = mesh.publisher(topics::SIM_FRAME).unwrap();
            let mut scene = Scene::new();
            scene.add_pallet(
                &SimPallet {
                    pose: truth,
                    tag_id: cam.tag_id,
                },
                &cam.tag_placement(),
                &Default::default(),
            );
            let mut renderer = Renderer::new(&cam, scene, RenderOptions::default());
            let mut stamps = Vec::new();
            let mut seq = 0;
            let mut next = Instant::now();
            while phase.load(Ordering::Relaxed) < 2 && !stop.load(Ordering::Relaxed) {
                let stamp = now_ns();
                let pose = vehicle_at(t0, stamp);
                seq += 1;
                publisher
                    .publish_in_place(|f: &mut Frame| {
                        render_frame(&mut renderer, &pose, 0.0, stamp, seq, f)
                    })
                    .unwrap();
                stamps.push(stamp);
                next += Duration::from_millis(500);
                std::thread::sleep(next.saturating_duration_since(Instant::now()));
            }
            stamps
        });
        let mesh = Mesh::open("test-probe", &domain).unwrap();
        let pallets = mesh.subscriber(topics::PALLET).unwrap();
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(15) {
            let t = start.elapsed();
            let p = if t < Duration::from_secs(7) {
                0
            } else if t < Duration::from_secs(10) {
                1
            } else {
                2
            };
            phase.store(p, Ordering::Relaxed);
            if let Some(m) = pallets.wait(Duration::from_millis(50)).unwrap() {
                got.push((m, p as u64));
            }
        }
        stop.store(true, Ordering::Relaxed);
        sent_frames = frames.join().unwrap();
        process.join().unwrap().unwrap();
    });
    clean_domain(&domain);

    let mut e2e = Latency::new();
    let mut valid = 0;
    for (m, phase) in &got {
        println!(
            "phase {phase}: seq {} frame {:>6} ms valid {} x {:.4} y {:.4} theta {:.4} z {:.4} q {:.2}",
            m.seq,
            m.frame_stamp_ns.saturating_sub(t0) / 1_000_000,
            m.valid,
            m.x_m,
            m.y_m,
            m.theta_rad,
            m.z_m,
            m.quality
        );
        if m.frame_stamp_ns != 0 {
            assert!(
                sent_frames.contains(&m.frame_stamp_ns),
                "a frame stamp that was never sent"
            );
        }
        if m.valid {
            e2e.record_between(m.frame_stamp_ns, m.stamp_ns);
            valid += 1;
            let dp = (m.x_m - truth.x_m).hypot(m.y_m - truth.y_m);
            let dh = wrap(m.theta_rad - truth.theta_rad).abs();
            assert!(
                dp <= 0.02 && dh <= 1.5f64.to_radians(),
                "valid but off: {dp:.4} m {:.3} deg",
                dh.to_degrees()
            );
            assert!((m.z_m - truth.z_m).abs() < 0.02);
            assert_eq!(m.tag_id, cam.tag_id);
        }
    }
    // Rendering (a frame is stamped before it is drawn), waiting for the first
    // 10 Hz pose after the stamp, measuring, publishing.
    println!(
        "frame stamp -> valid resource/pallet: {}",
        e2e.percentiles().line()
    );
    assert!(
        got.windows(2).all(|w| w[1].0.seq > w[0].0.seq),
        "seq increases"
    );
    // Phase 0 (7 s at 2 Hz, less what a debug build cannot render in time): valid estimates.
    // (The first frames may come before the first pose.)
    let phase0: Vec<_> = got
        .iter()
        .filter(|(m, p)| *p == 0 && m.frame_stamp_ns > t0 + 300_000_000)
        .collect();
    let valid0 = phase0.iter().filter(|(m, _)| m.valid).count();
    assert!(
        valid0 >= 3 && valid0 * 10 >= phase0.len() * 7,
        "{valid0} valid of {} ({valid} in all)",
        phase0.len()
    );
    // Phase 1: frames but no poses: none valid, for want of a vehicle pose.
    let late: Vec<_> = got
        .iter()
        .filter(|(m, p)| *p == 1 && m.frame_stamp_ns > t0 + 7_300_000_000)
        .collect();
    assert!(!late.is_empty(), "frames without poses are still answered");
    assert!(late.iter().all(|(m, _)| !m.valid));
    // Phase 2: no frames: not valid, published at about the rate.
    let silent: Vec<_> = got
        .iter()
        .filter(|(m, p)| *p == 2 && m.frame_stamp_ns == 0)
        .collect();
    assert!(silent.len() >= 2, "no-frame reports: {}", silent.len());
    assert!(silent.iter().all(|(m, _)| !m.valid));
}
