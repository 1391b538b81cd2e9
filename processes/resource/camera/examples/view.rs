//! Render one test view and measure it:
//! `view RANGE_M BEARING_DEG REL_HEADING_DEG [FORK_M] [SEED] [NOISE_DN]`
//! (writes /tmp/view.pgm).
use camera::{CameraConfig, Measurer};
use render::testkit::{View, errors};
use std::io::Write;

fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().unwrap())
        .collect();
    let cam = CameraConfig::default();
    let mut v = View::new(a[0], a[1], a[2]);
    v.fork_m = a.get(3).copied().unwrap_or(0.0);
    v.seed = a.get(4).copied().unwrap_or(1.0) as u64;
    v.noise_dn = a.get(5).copied().unwrap_or(2.0);
    let img = v.render(&cam, &[]);
    let mut f = std::fs::File::create("/tmp/view.pgm").unwrap();
    write!(f, "P5\n640 480\n255\n").unwrap();
    f.write_all(&img).unwrap();
    let mut m = Measurer::new(&cam).unwrap();
    let meas = m.measure(1, &img, 640, 480);
    println!(
        "{:#?}",
        meas.result.map(|r| (
            r.sigma_m,
            r.sigma_rad.to_degrees(),
            r.rms_px,
            r.fit.inliers,
            r.fit.points
        ))
    );
    let e = v.estimate(&cam, &mut m, &img);
    let (dp, dh, dz) = errors(&e, &v.pallet(&cam));
    println!(
        "valid {} {:?} q {:.2}: position {:.2} mm heading {:.3} deg height {:.2} mm",
        e.valid,
        e.rejection,
        e.quality,
        1e3 * dp,
        dh.to_degrees(),
        1e3 * dz
    );
}
