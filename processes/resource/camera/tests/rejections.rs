//! Issue 4: a pallet out of view, an occluded tag, a tag of another id and a
//! very noisy image give valid = false; the estimate is never a guess.

use camera::CameraModel;
use camera::{CameraConfig, Estimate, Measurer, Rejection};
use render::Block;
use render::testkit::{View, errors};

fn run(cam: &CameraConfig, v: &View, extra: &[Block]) -> Estimate {
    let mut m = Measurer::new(cam).unwrap();
    let img = v.render(cam, extra);
    v.estimate(cam, &mut m, &img)
}

/// A grey board `ahead_m` in front of the tag plate along the line of sight,
/// hiding the part of the plate between `from` and `to` (fractions of the plate
/// from its left edge as the camera sees it, or from its top edge).
fn occluder(
    cam: &CameraConfig,
    v: &View,
    ahead_m: f64,
    from: f64,
    to: f64,
    vertical: bool,
) -> Block {
    let p = v.pallet(cam);
    let tag = cam.tag_placement();
    let plate = tag.size_m * 10.0 / 8.0;
    let wp = p.iso();
    // The middle of the hidden part, on the plate, in the world.
    let mid = (from + to) / 2.0;
    let target = if vertical {
        wp * tag.point(-plate / 2.0 + mid * plate, 0.0)
    } else {
        wp * tag.point(0.0, -plate / 2.0 + mid * plate)
    };
    let camera = v.camera_pose(cam).translation.vector;
    let los = camera - target.coords;
    let range = los.norm();
    let centre = target.coords + los * (ahead_m / range);
    // Nearer the camera the board looks larger: shrink it to hide just that part.
    let scale = 1.0 - ahead_m / range;
    let (w, h) = if vertical {
        ((to - from) * plate * scale, 2.0 * plate)
    } else {
        (2.0 * plate, (to - from) * plate * scale)
    };
    Block::upright(
        centre.x,
        centre.y,
        centre.z - h / 2.0,
        p.theta_rad,
        [0.005, w, h],
        100.0,
    )
}

#[test]
fn a_visible_tag_is_valid_so_the_rejections_below_mean_something() {
    let cam = CameraConfig::default();
    for v in [View::new(2.5, 5.0, 10.0), View::new(3.5, -12.0, -20.0)] {
        let e = run(&cam, &v, &[]);
        assert!(e.valid, "{e:?}");
        let (dp, dh, _) = errors(&e, &v.pallet(&cam));
        assert!(dp < 0.02 && dh < 1.5f64.to_radians(), "{dp} m {dh} rad");
    }
}

#[test]
fn out_of_view_is_not_valid() {
    let cam = CameraConfig::default();
    // Beyond the 25 deg half field of view, far to the side, and behind.
    for (bearing, rel) in [(34.0, 0.0), (-40.0, 20.0), (180.0, 0.0)] {
        let e = run(&cam, &View::new(2.5, bearing, rel), &[]);
        assert!(!e.valid, "bearing {bearing}: {e:?}");
        assert_eq!(e.rejection, Some(Rejection::NoTag), "bearing {bearing}");
    }
    // Straddling the image border: half the tag in view.
    let v = View::new(2.0, 25.0, 0.0);
    let e = run(&cam, &v, &[]);
    assert!(!e.valid, "{e:?}");
}

#[test]
fn half_covered_tag_is_not_valid() {
    let cam = CameraConfig::default();
    for v in [View::new(2.0, 0.0, 0.0), View::new(3.0, 8.0, -15.0)] {
        for (from, to, vertical) in [(0.0, 0.5, true), (0.5, 1.0, true), (0.0, 0.5, false)] {
            let e = run(&cam, &v, &[occluder(&cam, &v, 0.3, from, to, vertical)]);
            assert!(!e.valid, "covered {from}..{to} vertical {vertical}: {e:?}");
        }
    }
}

#[test]
fn a_thin_post_in_front_gives_not_valid_or_an_accurate_estimate_never_a_wrong_one() {
    let cam = CameraConfig::default();
    let v = View::new(2.5, 3.0, 12.0);
    for (from, to) in [(0.45, 0.55), (0.1, 0.2), (0.8, 0.9)] {
        let e = run(&cam, &v, &[occluder(&cam, &v, 0.25, from, to, true)]);
        if e.valid {
            let (dp, dh, _) = errors(&e, &v.pallet(&cam));
            assert!(
                dp < 0.02 && dh < 1.5f64.to_radians(),
                "post {from}..{to}: valid but {dp} m {dh} rad"
            );
        }
        println!("post {from}..{to}: valid {} {:?}", e.valid, e.rejection);
    }
}

#[test]
fn another_id_is_not_valid_and_is_reported() {
    let cam = CameraConfig::default();
    let mut v = View::new(2.5, 0.0, 5.0);
    v.tag_id = 7;
    let e = run(&cam, &v, &[]);
    assert!(!e.valid);
    assert_eq!(e.rejection, Some(Rejection::OtherId(7)));
    assert_eq!(e.tag_id, 7);
}

#[test]
fn heavy_noise_is_not_valid() {
    let cam = CameraConfig::default();
    for (range, noise) in [(1.5, 40.0), (2.5, 30.0), (3.5, 60.0), (2.0, 80.0)] {
        let mut v = View::new(range, 4.0, -10.0);
        v.noise_dn = noise;
        let e = run(&cam, &v, &[]);
        assert!(!e.valid, "{range} m, noise {noise}: {e:?}");
        println!("{range} m, noise {noise} DN: {:?}", e.rejection);
    }
    // Moderate noise still measures.
    let mut v = View::new(2.5, 4.0, -10.0);
    v.noise_dn = 5.0;
    let e = run(&cam, &v, &[]);
    assert!(e.valid, "{e:?}");
}
