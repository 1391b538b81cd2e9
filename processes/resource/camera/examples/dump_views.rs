//! Write the benchmark's rendered views as PGM files with their true tag
//! corners, to compare detectors outside this crate:
//! `dump_views DIR` -> DIR/view_NN.pgm and DIR/truth.txt
//! (name, then TL TR BR BL corners x y in pixels, centres at integers).
use camera::CameraConfig;
use camera::CameraModel;
use camera::detect::TagDetector;
use render::testkit::{Uniform, View, dump_pgm};
use std::io::Write;

fn main() {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).expect("usage: dump_views DIR"));
    std::fs::create_dir_all(&dir).unwrap();
    let cam = CameraConfig::default();
    let k = cam.intrinsics();
    let mut u = Uniform::new(11);
    let mut truth = std::fs::File::create(dir.join("truth.txt")).unwrap();
    let mut det = TagDetector::new(k.width, k.height).unwrap();
    let mut errs = Vec::new();
    for i in 0..20 {
        let range = 1.0 + 3.0 * i as f64 / 19.0;
        let mut v = View::new(range, u.next(-12.0, 12.0), u.next(-30.0, 30.0));
        v.seed = i + 1;
        let img = v.render(&cam, &[]);
        let name = format!("view_{i:02}.pgm");
        dump_pgm(&dir.join(&name), &img, &cam).unwrap();
        let wc = v.camera_pose(&cam);
        let wp = v.pallet(&cam).iso();
        let corners: Vec<_> = cam
            .tag_placement()
            .corners()
            .iter()
            .map(|c| k.project(&(wc.inverse() * (wp * c))).unwrap())
            .collect();
        write!(truth, "{name}").unwrap();
        for c in &corners {
            write!(truth, " {:.4} {:.4}", c.x, c.y).unwrap();
        }
        writeln!(truth).unwrap();
        for d in det.detect_for(&img, k.width, k.height, cam.tag_id).unwrap() {
            for (c, t) in d.corners.iter().zip(&corners) {
                errs.push((
                    (c.x - 0.5 - t.x).hypot(c.y - 0.5 - t.y),
                    (c.x - t.x).hypot(c.y - t.y),
                ));
            }
        }
    }
    errs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mean = |f: &dyn Fn(&(f64, f64)) -> f64| errs.iter().map(f).sum::<f64>() / errs.len() as f64;
    println!(
        "kornia-apriltag corners ({}): mean error {:.3} px after -0.5 px, {:.3} px as given; median {:.3}, max {:.3} px",
        errs.len(),
        mean(&|e| e.0),
        mean(&|e| e.1),
        errs[errs.len() / 2].0,
        errs[errs.len() - 1].0
    );
}
