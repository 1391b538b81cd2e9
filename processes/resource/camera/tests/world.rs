//! The simulator's use: a map's walls and racks and a pallet at a station,
//! rendered from a vehicle approaching it, then measured; a second pallet with
//! another id in view does not disturb the measurement; of two pallets with
//! their own tags, the one the task names is measured.

use camera::CameraModel;
use camera::{CameraConfig, Measurer, PalletPose, Tracker};
use render::{RenderOptions, Renderer, Scene, SimPallet};
use shared::config::Source;
use shared::geometry::{Pose2, wrap};
use shared::map::Map;
use std::path::Path;

const MAP: &str = r#"
name = "t"
start = { name = "home", x_m = 3.0, y_m = 3.0, theta_rad = 0.0 }
walls = [{ name = "outer", points = [[0.0, 0.0], [30.0, 0.0], [30.0, 16.0], [0.0, 16.0]] }]
racks = [{ name = "rack_a", points = [[8.0, 7.0], [20.0, 7.0], [20.0, 8.2], [8.0, 8.2]] }]
stations = [
  { name = "pickup", x_m = 26.5, y_m = 10.0, theta_rad = 0.0, z_m = 0.0 },
  { name = "drop", x_m = 14.0, y_m = 8.9, theta_rad = -1.5708, z_m = 0.4 },
]
"#;

fn measure(cam: &CameraConfig, scene: Scene, vehicle: Pose2, fork_m: f64) -> camera::Estimate {
    let mut r = Renderer::new(cam, scene, RenderOptions::default());
    let mut img = vec![0u8; 640 * 480];
    r.render(&vehicle, fork_m, &mut img);
    let mut m = Measurer::new(cam).unwrap();
    let meas = m.measure(1, &img, 640, 480);
    Tracker::new(cam).update(&meas, Some(vehicle), fork_m)
}

#[test]
fn pallets_at_map_stations_are_measured_among_walls_and_racks() {
    let src = Source::from_text(Path::new("t.toml"), MAP);
    let map: Map = src.parse(&[]).unwrap();
    let cam = CameraConfig::default();
    let stations: Vec<SimPallet> = map
        .stations
        .iter()
        .map(|s| SimPallet {
            pose: PalletPose::new(s.x_m, s.y_m, s.theta_rad, s.z_m),
            tag_id: cam.tag_id,
        })
        .collect();
    // Floor station, approached along +x from 2.5 m; rack station on the first
    // level, approached from the aisle with the fork lifted to 0.4 m.
    for (i, vehicle, fork) in [
        (0, Pose2::new(23.6, 10.1, 0.05), 0.0),
        (1, Pose2::new(14.1, 11.6, -std::f64::consts::FRAC_PI_2), 0.4),
    ] {
        let scene = Scene::from_map(&map, &stations[i..=i], &cam.tag_placement());
        assert!(!scene.walls.is_empty());
        let e = measure(&cam, scene, vehicle, fork);
        let t = stations[i].pose;
        assert!(e.valid, "station {i}: {e:?}");
        let dp = (e.pallet.x_m - t.x_m).hypot(e.pallet.y_m - t.y_m);
        let dh = wrap(e.pallet.theta_rad - t.theta_rad).abs();
        assert!(
            dp < 0.02 && dh < 1.5f64.to_radians() && (e.pallet.z_m - t.z_m).abs() < 0.02,
            "station {i}: {e:?}"
        );
    }
}

#[test]
fn another_pallet_in_view_with_another_id_does_not_disturb() {
    let cam = CameraConfig::default();
    let ours = PalletPose::new(3.0, 0.4, 0.1, 0.0);
    let mut scene = Scene::new();
    let tag = cam.tag_placement();
    scene.add_pallet(
        &SimPallet {
            pose: ours,
            tag_id: cam.tag_id,
        },
        &tag,
        &Default::default(),
    );
    scene.add_pallet(
        &SimPallet {
            pose: PalletPose::new(3.3, -1.0, -0.1, 0.0),
            tag_id: 7,
        },
        &tag,
        &Default::default(),
    );
    let e = measure(&cam, scene, Pose2::new(0.0, 0.0, 0.0), 0.0);
    assert!(e.valid, "{e:?}");
    assert_eq!(e.tag_id, cam.tag_id);
    let dp = (e.pallet.x_m - ours.x_m).hypot(e.pallet.y_m - ours.y_m);
    assert!(dp < 0.02, "{dp}");
}

/// Two pallets side by side with tags 3 and 7, neither vehicle.toml's id:
/// the camera measures the one whose tag the task names, each where it
/// stands, and switching from one to the other is no jump of one pallet.
#[test]
fn of_two_pallets_in_view_the_one_the_task_names_is_measured() {
    let cam = CameraConfig::default();
    let a = PalletPose::new(3.0, 0.5, 0.08, 0.0);
    let b = PalletPose::new(3.2, -0.9, -0.12, 0.0);
    let tag = cam.tag_placement();
    let mut scene = Scene::new();
    for (pose, tag_id) in [(a, 3), (b, 7)] {
        scene.add_pallet(&SimPallet { pose, tag_id }, &tag, &Default::default());
    }
    let vehicle = Pose2::new(0.0, 0.0, 0.0);
    let mut r = Renderer::new(&cam, scene, RenderOptions::default());
    let mut img = vec![0u8; 640 * 480];
    r.render(&vehicle, 0.0, &mut img);
    let mut m = Measurer::new(&cam).unwrap();
    let mut t = Tracker::new(&cam);
    // vehicle.toml's id (1) is on neither pallet.
    let e = t.update(
        &m.measure(1_000_000_000, &img, 640, 480),
        Some(vehicle),
        0.0,
    );
    assert!(
        !e.valid && matches!(e.rejection, Some(camera::Rejection::OtherId(_))),
        "{e:?}"
    );
    for (k, (id, truth)) in [(3, a), (7, b), (3, a)].into_iter().enumerate() {
        m.set_tag(id);
        t.set_tag(id);
        let stamp = 2_000_000_000 + k as u64 * 500_000_000;
        let e = t.update(&m.measure(stamp, &img, 640, 480), Some(vehicle), 0.0);
        assert!(e.valid, "tag {id}: {e:?}");
        assert_eq!(e.tag_id, id);
        let dp = (e.pallet.x_m - truth.x_m).hypot(e.pallet.y_m - truth.y_m);
        let dh = wrap(e.pallet.theta_rad - truth.theta_rad).abs();
        assert!(
            dp < 0.02 && dh < 1.5f64.to_radians(),
            "tag {id}: {dp} m {dh} rad"
        );
    }
}
