//! The camera core on a rendered frame: the pallet's tag measured in it, its
//! result held until a vehicle pose newer than the frame arrives, then
//! published valid at the true place, and a frame with another pallet's tag
//! not valid once the task names this one. No iceoryx2, no threads: the
//! process's rules as tests/process.rs drives them, without its timing.

use camera::{CameraConfig, CameraCore, CameraModel, Histories};
use render::testkit::View;
use shared::geometry::wrap;

const MS: u64 = 1_000_000;

#[test]
fn a_rendered_tag_waits_for_its_pose_and_is_published_at_the_truth() {
    let cam = CameraConfig::default();
    let k = cam.intrinsics();
    let mut view = View::new(2.5, 4.0, -10.0);
    view.fork_m = 0.3;
    let truth = view.pallet(&cam);
    let img = view.render(&cam, &[]);
    let stamp = 5_000 * MS;
    let mut core = CameraCore::new(&cam, 4_000 * MS).unwrap();
    assert!(core.on_frame(stamp + 10 * MS, stamp, &img, k.width, k.height));

    // The vehicle stands still at the view's pose; its fork at the view's height.
    let mut h = Histories::new(&cam);
    let still = |h: &mut Histories, t: u64| {
        h.poses.push(t, Some(view.vehicle));
        h.forks.push(t, Some(view.fork_m));
    };
    still(&mut h, stamp - 60 * MS);
    assert!(
        core.resolve(stamp + 50 * MS, &h).is_empty(),
        "no pose after the frame yet"
    );
    still(&mut h, stamp + 40 * MS);
    let out = core.resolve(stamp + 60 * MS, &h);
    assert_eq!(out.len(), 1, "{out:?}");
    let p = out[0];
    assert!(p.valid, "{p:?}");
    assert_eq!(
        (p.stamp_ns, p.frame_stamp_ns, p.seq),
        (stamp + 60 * MS, stamp, 1)
    );
    assert_eq!(p.tag_id, cam.tag_id);
    let dp = (p.x_m - truth.x_m).hypot(p.y_m - truth.y_m);
    let (dh, dz) = (
        wrap(p.theta_rad - truth.theta_rad).abs(),
        (p.z_m - truth.z_m).abs(),
    );
    assert!(
        dp < 0.02 && dh < 1.5f64.to_radians() && dz < 0.02,
        "{dp:.4} m {dh:.4} rad {dz:.4} m"
    );

    // The task names another pallet: the same frame no longer gives a valid estimate.
    assert!(core.want(cam.tag_id + 1));
    let next = stamp + 500 * MS;
    assert!(core.on_frame(next, next, &img, k.width, k.height));
    let out = core.resolve(next + 10 * MS, &Histories::new(&cam));
    assert_eq!(out.len(), 1, "{out:?}");
    // Not valid at once (no pose needed), named after the tag that was in view.
    assert!(!out[0].valid && out[0].tag_id == cam.tag_id, "{:?}", out[0]);
    assert_eq!(out[0].seq, 2);
}
