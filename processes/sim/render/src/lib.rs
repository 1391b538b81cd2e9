//! Simulator side: what the webcam sees, for sim/frame. A pinhole camera
//! ray-casting a world of flat grey surfaces (floor, walls, boxes) and
//! tag36h11 plates on pallet faces, box-filtered over each pixel, plus
//! Gaussian sensor noise.
//!
//! Sub-pixel corner accuracy needs a true pixel box filter, not just smoothing:
//! a regular supersampling grid quantises the coverage of an edge that runs
//! along the pixel grid (a vertical tag edge in front of a level camera) to
//! 1/n, coherently along the whole edge, which biases the edge by up to 1/(2n)
//! px. So every pixel is first classified by its centre sample and its eight
//! neighbours': a pixel whose neighbourhood lies inside one tag plate gets the
//! exact area of each tag cell inside it (the pixel's corners mapped onto the
//! plate, the quad clipped against the cells); other pixels that an edge
//! crosses (the plate's rim, pallets, walls) get 4 x 4 jittered samples; flat
//! pixels keep their single sample. Objects are only tested where their
//! projected bounding box lies.
//!
//! A crate of its own, not a module of the simulator: the camera's tests,
//! benchmark and examples render views with it too (`testkit`), and they
//! should not compile the simulator's ptys and device emulators for that.
//! The camera process itself does not carry it.

// Pixel and cell grids read clearer with their indices.
#![allow(clippy::needless_range_loop)]

pub mod testkit;

use camera::CameraConfig;
use camera::geometry::CameraModel;
use camera::geometry::{Intrinsics, PalletPose, TagPlacement, body_in_world, camera_in_body};
use camera::tag36h11::{self, Bitmap, TOTAL_CELLS};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use shared::geometry::Pose2;
use shared::map::Map;
use shared::msg::Frame;

/// Grey levels of the world (0..255).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Palette {
    pub floor: f32,
    pub wall: f32,
    pub ceiling: f32,
    pub pallet: f32,
    pub opening: f32,
    pub support: f32,
    pub tag_white: f32,
    pub tag_black: f32,
}

impl Default for Palette {
    fn default() -> Self {
        Self {
            floor: 90.0,
            wall: 150.0,
            ceiling: 175.0,
            pallet: 140.0,
            opening: 40.0,
            support: 110.0,
            tag_white: 220.0,
            tag_black: 30.0,
        }
    }
}

/// A vertical wall quad over a floor segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wall {
    pub a: [f64; 2],
    pub b: [f64; 2],
    pub height_m: f64,
    pub grey: f32,
}

/// A box: `pose` places its centre; `half` are its half extents along its axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Block {
    pub pose: Isometry3<f64>,
    pub half: Vector3<f64>,
    pub grey: f32,
}

impl Block {
    /// An axis-aligned-in-z box from its bottom centre, heading and size.
    pub fn upright(x: f64, y: f64, z_bottom: f64, yaw: f64, size: [f64; 3], grey: f32) -> Self {
        Self {
            pose: Isometry3::from_parts(
                Translation3::new(x, y, z_bottom + size[2] / 2.0),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            ),
            half: Vector3::new(size[0] / 2.0, size[1] / 2.0, size[2] / 2.0),
            grey,
        }
    }
}

/// A printed tag: the plate's frame has x along the tag's columns (right), y
/// along its rows (down) and z into the face; the origin is the tag's centre.
#[derive(Debug, Clone, PartialEq)]
pub struct TagPlate {
    pub pose: Isometry3<f64>,
    /// Edge of one cell (the black border is 8 cells).
    pub cell_m: f64,
    pub bitmap: Bitmap,
    pub id: u32,
}

/// A pallet in the world: where it is and which tag its face carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimPallet {
    pub pose: PalletPose,
    pub tag_id: u32,
}

/// A pallet's body (EUR pallet seen from its 1200 mm side by default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PalletShape {
    pub width_m: f64,
    pub depth_m: f64,
    pub height_m: f64,
    /// The two fork openings: width, height above the base, bottom above the base,
    /// and the lateral distance of their centres from the face centre.
    pub opening_width_m: f64,
    pub opening_height_m: f64,
    pub opening_bottom_m: f64,
    pub opening_centre_m: f64,
}

impl Default for PalletShape {
    fn default() -> Self {
        Self {
            width_m: 1.2,
            depth_m: 0.8,
            height_m: 0.144,
            opening_width_m: 0.382,
            opening_height_m: 0.1,
            opening_bottom_m: 0.022,
            opening_centre_m: 0.2635,
        }
    }
}

/// Everything the camera can see.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scene {
    pub palette: Palette,
    pub walls: Vec<Wall>,
    pub blocks: Vec<Block>,
    pub tags: Vec<TagPlate>,
    /// Pallets, drawn as a body, fork openings and a tag plate each. The
    /// simulator moves them here (a carried pallet follows the fork).
    pub pallets: Vec<ScenePallet>,
}

/// A pallet of the scene with its tag placement and shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScenePallet {
    pub pallet: SimPallet,
    pub tag: TagPlacement,
    pub shape: PalletShape,
}

impl Scene {
    pub fn new() -> Self {
        Self::default()
    }

    /// The map's walls and racks as vertical quads, and the given pallets.
    pub fn from_map(map: &Map, pallets: &[SimPallet], tag: &TagPlacement) -> Self {
        let mut s = Self::new();
        for seg in map.segments() {
            s.add_wall([seg[0], seg[1]], [seg[2], seg[3]], 2.5);
        }
        for p in pallets {
            s.add_pallet(p, tag, &PalletShape::default());
        }
        s
    }

    pub fn add_wall(&mut self, a: [f64; 2], b: [f64; 2], height_m: f64) {
        let grey = self.palette.wall;
        self.walls.push(Wall {
            a,
            b,
            height_m,
            grey,
        });
    }

    pub fn add_block(&mut self, block: Block) {
        self.blocks.push(block);
    }

    /// A pallet body, its fork openings, a support under it when it stands
    /// above the floor, and its tag plate.
    pub fn add_pallet(&mut self, p: &SimPallet, tag: &TagPlacement, shape: &PalletShape) {
        self.pallets.push(ScenePallet {
            pallet: *p,
            tag: *tag,
            shape: *shape,
        });
    }

    /// The pallets' geometry: boxes and tag plates.
    fn pallet_geometry(&self) -> Scene {
        let mut out = Scene {
            palette: self.palette,
            ..Default::default()
        };
        for sp in &self.pallets {
            let (p, shape) = (&sp.pallet, &sp.shape);
            let wp = p.pose.iso();
            let at = |x: f64, y: f64| wp * Point3::new(x, y, 0.0);
            let c = at(shape.depth_m / 2.0, 0.0);
            let yaw = p.pose.theta_rad;
            let pal = self.palette;
            out.blocks.push(Block::upright(
                c.x,
                c.y,
                p.pose.z_m,
                yaw,
                [shape.depth_m, shape.width_m, shape.height_m],
                pal.pallet,
            ));
            // Openings: dark slabs 1 mm proud of the face (the tag plate is 2 mm).
            for side in [-1.0, 1.0] {
                let o = at(-0.0005, side * shape.opening_centre_m);
                out.blocks.push(Block::upright(
                    o.x,
                    o.y,
                    p.pose.z_m + shape.opening_bottom_m,
                    yaw,
                    [0.001, shape.opening_width_m, shape.opening_height_m],
                    pal.opening,
                ));
            }
            if p.pose.z_m > 0.01 {
                out.blocks.push(Block::upright(
                    c.x,
                    c.y,
                    0.0,
                    yaw,
                    [shape.depth_m, shape.width_m, p.pose.z_m - 0.001],
                    pal.support,
                ));
            }
            out.add_tag(&p.pose, p.tag_id, &sp.tag);
        }
        out
    }

    /// A tag plate alone on the face of a pallet at `pose` (no pallet body).
    pub fn add_tag(&mut self, pose: &PalletPose, id: u32, tag: &TagPlacement) {
        let Some(bitmap) = tag36h11::bitmap(id) else {
            return;
        };
        let wp = pose.iso();
        let centre = wp * tag.centre();
        // Plate axes in the world: x = -y_P (right), y = -z_P (down), z = +x_P (into the face).
        let rx = wp.rotation * -Vector3::y();
        let ry = wp.rotation * -Vector3::z();
        let rz = wp.rotation * Vector3::x();
        let r = nalgebra::Rotation3::from_basis_unchecked(&[rx, ry, rz]);
        self.tags.push(TagPlate {
            pose: Isometry3::from_parts(
                Translation3::new(centre.x, centre.y, centre.z),
                UnitQuaternion::from_rotation_matrix(&r),
            ),
            cell_m: tag.size_m / tag36h11::BORDER_CELLS as f64,
            bitmap,
            id,
        });
    }
}

/// Render options the simulator sets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Gaussian sensor noise, grey levels (1 sigma).
    pub noise_dn: f64,
    /// Seed of the noise and of the sample jitter.
    pub seed: u64,
    /// Optical blur: a Gaussian point spread of this sigma (pixels; 0 = none).
    pub blur_px: f64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            noise_dn: 2.0,
            seed: 1,
            blur_px: 0.0,
        }
    }
}

const KEY_CEILING: u32 = 0;
const KEY_FLOOR: u32 = 1;
const KEY_WALL: u32 = 1 << 24;
const KEY_BLOCK: u32 = 2 << 24;
const KEY_TAG: u32 = 3 << 24;

type V3 = [f64; 3];

#[inline(always)]
fn sub(a: &V3, b: &V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline(always)]
fn dot(a: &V3, b: &V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// A frame as plain numbers: rows of R^T (world -> local) and the origin.
/// The hot loop stays in plain f64 so that debug builds render in reasonable time.
#[derive(Clone, Copy)]
struct Local {
    rows: [V3; 3],
    origin: V3,
}

impl Local {
    fn of(iso: &Isometry3<f64>) -> Self {
        let m = iso.rotation.to_rotation_matrix().into_inner();
        let t = iso.translation.vector;
        Self {
            rows: [
                [m[(0, 0)], m[(1, 0)], m[(2, 0)]],
                [m[(0, 1)], m[(1, 1)], m[(2, 1)]],
                [m[(0, 2)], m[(1, 2)], m[(2, 2)]],
            ],
            origin: [t.x, t.y, t.z],
        }
    }

    #[inline(always)]
    fn point(&self, p: &V3) -> V3 {
        let q = sub(p, &self.origin);
        [
            dot(&self.rows[0], &q),
            dot(&self.rows[1], &q),
            dot(&self.rows[2], &q),
        ]
    }

    #[inline(always)]
    fn vector(&self, d: &V3) -> V3 {
        [
            dot(&self.rows[0], d),
            dot(&self.rows[1], d),
            dot(&self.rows[2], d),
        ]
    }
}

struct CBlock {
    local: Local,
    half: V3,
    grey: f32,
    bbox: Bbox,
}

struct CTag {
    local: Local,
    inv_cell: f64,
    bitmap: Bitmap,
    bbox: Bbox,
}

struct CWall {
    wall: Wall,
    bbox: Bbox,
}

/// Where an object can appear in the image (pixels), or everywhere.
#[derive(Clone, Copy)]
struct Bbox(Option<[f64; 4]>);

impl Bbox {
    /// The projected bounds of `corners` (world) seen from T_WC, with a margin;
    /// everywhere when a corner is behind the camera or the lens distorts.
    fn of(corners: &[V3], view: &Local, k: &Intrinsics) -> Self {
        if k.k1 != 0.0 || k.k2 != 0.0 {
            return Self(None);
        }
        let mut b = [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for c in corners {
            let p = view.point(c);
            if p[2] < 0.01 {
                return Self(None);
            }
            let (u, v) = (k.fx * p[0] / p[2] + k.cx, k.fy * p[1] / p[2] + k.cy);
            b = [b[0].min(u), b[1].max(u), b[2].min(v), b[3].max(v)];
        }
        Self(Some([b[0] - 2.0, b[1] + 2.0, b[2] - 2.0, b[3] + 2.0]))
    }

    #[inline(always)]
    fn contains(&self, u: f64, v: f64) -> bool {
        self.0
            .is_none_or(|b| u >= b[0] && u <= b[1] && v >= b[2] && v <= b[3])
    }
}

/// The scene compiled for ray casting from one camera pose.
struct Compiled {
    palette: Palette,
    walls: Vec<CWall>,
    blocks: Vec<CBlock>,
    tags: Vec<CTag>,
}

#[derive(Clone, Copy)]
struct Hit {
    t: f64,
    grey: f32,
    key: u32,
}

impl Compiled {
    /// `wc` is T_WC.
    fn of(scene: &Scene, wc: &Isometry3<f64>, k: &Intrinsics) -> Self {
        let view = Local::of(wc);
        let pallets = scene.pallet_geometry();
        let box_corners = |pose: &Isometry3<f64>, h: &Vector3<f64>| -> Vec<V3> {
            let mut c = Vec::with_capacity(8);
            for sx in [-1.0, 1.0] {
                for sy in [-1.0, 1.0] {
                    for sz in [-1.0, 1.0] {
                        let p = pose * Point3::new(sx * h.x, sy * h.y, sz * h.z);
                        c.push([p.x, p.y, p.z]);
                    }
                }
            }
            c
        };
        Self {
            palette: scene.palette,
            walls: scene
                .walls
                .iter()
                .map(|w| CWall {
                    wall: *w,
                    bbox: Bbox::of(
                        &[
                            [w.a[0], w.a[1], 0.0],
                            [w.b[0], w.b[1], 0.0],
                            [w.a[0], w.a[1], w.height_m],
                            [w.b[0], w.b[1], w.height_m],
                        ],
                        &view,
                        k,
                    ),
                })
                .collect(),
            blocks: scene
                .blocks
                .iter()
                .chain(&pallets.blocks)
                .map(|b| CBlock {
                    local: Local::of(&b.pose),
                    half: [b.half.x, b.half.y, b.half.z],
                    grey: b.grey,
                    bbox: Bbox::of(&box_corners(&b.pose, &b.half), &view, k),
                })
                .collect(),
            tags: scene
                .tags
                .iter()
                .chain(&pallets.tags)
                .map(|t| {
                    let h = t.cell_m * TOTAL_CELLS as f64 / 2.0;
                    CTag {
                        local: Local::of(&t.pose),
                        inv_cell: 1.0 / t.cell_m,
                        bitmap: t.bitmap,
                        bbox: Bbox::of(&box_corners(&t.pose, &Vector3::new(h, h, 0.0)), &view, k),
                    }
                })
                .collect(),
        }
    }

    /// The nearest surface along the ray of pixel (u, v), from `o` in direction `d`.
    fn cast(&self, o: &V3, d: &V3, u: f64, v: f64) -> Hit {
        let pal = &self.palette;
        let mut best = Hit {
            t: f64::INFINITY,
            grey: pal.ceiling,
            key: KEY_CEILING,
        };
        if d[2] < -1e-12 {
            let t = -o[2] / d[2];
            if t > 0.0 {
                best = Hit {
                    t,
                    grey: pal.floor,
                    key: KEY_FLOOR,
                };
            }
        }
        for (i, w) in self.walls.iter().enumerate() {
            if w.bbox.contains(u, v)
                && let Some(t) = ray_wall(o, d, &w.wall)
                && t < best.t
            {
                best = Hit {
                    t,
                    grey: w.wall.grey,
                    key: KEY_WALL | i as u32,
                };
            }
        }
        for (i, b) in self.blocks.iter().enumerate() {
            if b.bbox.contains(u, v)
                && let Some(t) = ray_block(o, d, b)
                && t < best.t
            {
                best = Hit {
                    t,
                    grey: b.grey,
                    key: KEY_BLOCK | i as u32,
                };
            }
        }
        for (i, tag) in self.tags.iter().enumerate() {
            if tag.bbox.contains(u, v)
                && let Some((t, white)) = ray_tag(o, d, tag)
                && t < best.t
            {
                best = Hit {
                    t,
                    grey: if white { pal.tag_white } else { pal.tag_black },
                    key: KEY_TAG | ((i as u32) << 1) | white as u32,
                };
            }
        }
        best
    }
}

#[inline(always)]
fn ray_wall(o: &V3, d: &V3, w: &Wall) -> Option<f64> {
    let (ex, ey) = (w.b[0] - w.a[0], w.b[1] - w.a[1]);
    let denom = d[0] * ey - d[1] * ex;
    if denom.abs() < 1e-15 {
        return None;
    }
    let (wx, wy) = (w.a[0] - o[0], w.a[1] - o[1]);
    let t = (wx * ey - wy * ex) / denom;
    let s = (wx * d[1] - wy * d[0]) / denom;
    let z = o[2] + t * d[2];
    (t > 0.0 && (0.0..=1.0).contains(&s) && (0.0..=w.height_m).contains(&z)).then_some(t)
}

#[inline(always)]
fn ray_block(o: &V3, d: &V3, b: &CBlock) -> Option<f64> {
    let lo = b.local.point(o);
    let ld = b.local.vector(d);
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        if ld[k].abs() < 1e-15 {
            if lo[k].abs() > b.half[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / ld[k];
        let (mut a, mut c) = ((-b.half[k] - lo[k]) * inv, (b.half[k] - lo[k]) * inv);
        if a > c {
            std::mem::swap(&mut a, &mut c);
        }
        t0 = t0.max(a);
        t1 = t1.min(c);
        if t0 > t1 {
            return None;
        }
    }
    (t0 > 0.0).then_some(t0)
}

/// Where a ray meets a tag plate's plane, in cell coordinates (0..10 across
/// the plate), and how far along the ray; None behind the plate or the camera.
#[inline(always)]
fn plate_cells(o: &V3, d: &V3, tag: &CTag) -> Option<(f64, f64, f64)> {
    let ld = tag.local.vector(d);
    // Visible from the front only (z of the plate points into the face).
    if ld[2] <= 1e-15 {
        return None;
    }
    let lo = tag.local.point(o);
    let t = -lo[2] / ld[2];
    if t <= 0.0 {
        return None;
    }
    let half = TOTAL_CELLS as f64 / 2.0;
    Some((
        t,
        (lo[0] + t * ld[0]) * tag.inv_cell + half,
        (lo[1] + t * ld[1]) * tag.inv_cell + half,
    ))
}

#[inline(always)]
fn ray_tag(o: &V3, d: &V3, tag: &CTag) -> Option<(f64, bool)> {
    let (t, cu, cv) = plate_cells(o, d, tag)?;
    if !(0.0..TOTAL_CELLS as f64).contains(&cu) || !(0.0..TOTAL_CELLS as f64).contains(&cv) {
        return None;
    }
    Some((t, tag.bitmap[cv as usize][cu as usize]))
}

/// Area of a polygon (shoelace).
fn area(p: &[[f64; 2]]) -> f64 {
    let n = p.len();
    let mut a = 0.0;
    for i in 0..n {
        let (x0, y0) = (p[i][0], p[i][1]);
        let (x1, y1) = (p[(i + 1) % n][0], p[(i + 1) % n][1]);
        a += x0 * y1 - x1 * y0;
    }
    0.5 * a.abs()
}

/// Clip a convex polygon to the half-plane `coord(axis) * sign >= bound * sign`.
fn clip(poly: &[[f64; 2]], axis: usize, bound: f64, keep_above: bool) -> Vec<[f64; 2]> {
    let inside = |p: &[f64; 2]| {
        if keep_above {
            p[axis] >= bound
        } else {
            p[axis] <= bound
        }
    };
    let mut out = Vec::with_capacity(poly.len() + 2);
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        let (ia, ib) = (inside(&a), inside(&b));
        if ia {
            out.push(a);
        }
        if ia != ib {
            let f = (bound - a[axis]) / (b[axis] - a[axis]);
            out.push([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]);
        }
    }
    out
}

/// The exact box-filtered value of a pixel that lies inside a tag plate: the
/// pixel's corners mapped onto the plate give a quad in cell coordinates (the
/// map is projective, affine to 1e-4 over one pixel), and each cell's share of
/// the quad's area weighs its grey.
fn tag_pixel(tag: &CTag, pal: &Palette, rays: &Rays, i: usize, j: usize) -> Option<f64> {
    let mut quad = [[0.0; 2]; 4];
    for (q, (du, dv)) in quad
        .iter_mut()
        .zip([(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)])
    {
        let (_, cu, cv) = plate_cells(&rays.origin, &rays.dir(i as f64 + du, j as f64 + dv), tag)?;
        *q = [cu, cv];
    }
    let total = area(&quad);
    if total <= 0.0 {
        return None;
    }
    let (mut lo_u, mut hi_u, mut lo_v, mut hi_v) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for q in &quad {
        lo_u = lo_u.min(q[0]);
        hi_u = hi_u.max(q[0]);
        lo_v = lo_v.min(q[1]);
        hi_v = hi_v.max(q[1]);
    }
    if lo_u < 0.0 || lo_v < 0.0 || hi_u >= TOTAL_CELLS as f64 || hi_v >= TOTAL_CELLS as f64 {
        return None;
    }
    let mut white = 0.0;
    for cv in lo_v as usize..=hi_v as usize {
        for cu in lo_u as usize..=hi_u as usize {
            if !tag.bitmap[cv][cu] {
                continue;
            }
            let (u0, v0) = (cu as f64, cv as f64);
            let mut p = clip(&quad, 0, u0, true);
            p = clip(&p, 0, u0 + 1.0, false);
            p = clip(&p, 1, v0, true);
            p = clip(&p, 1, v0 + 1.0, false);
            if p.len() >= 3 {
                white += area(&p);
            }
        }
    }
    let f = (white / total).clamp(0.0, 1.0);
    Some(f * f64::from(pal.tag_white) + (1.0 - f) * f64::from(pal.tag_black))
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn unit(z: u64) -> f64 {
    (z >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Rays of one camera pose: origin and the world direction of a pixel.
struct Rays {
    k: Intrinsics,
    rows: [V3; 3],
    origin: V3,
}

impl Rays {
    /// The world direction of a camera-frame x step.
    fn column(&self, dx: f64) -> V3 {
        [
            self.rows[0][0] * dx,
            self.rows[1][0] * dx,
            self.rows[2][0] * dx,
        ]
    }

    #[inline(always)]
    fn dir(&self, u: f64, v: f64) -> V3 {
        let (x, y) = self.k.normalise(u, v);
        let c = [x, y, 1.0];
        [
            dot(&self.rows[0], &c),
            dot(&self.rows[1], &c),
            dot(&self.rows[2], &c),
        ]
    }
}

/// A camera that renders a scene: owns the scratch buffers and the noise
/// generator, so that rendering a frame allocates little.
pub struct Renderer {
    pub scene: Scene,
    pub camera: CameraConfig,
    pub options: RenderOptions,
    intrinsics: Intrinsics,
    /// State of the noise stream (splitmix64, Box-Muller).
    noise_state: u64,
    frame_no: u64,
    keys: Vec<u32>,
    grey: Vec<f32>,
    scratch: Vec<f32>,
}

impl Renderer {
    pub fn new(camera: &CameraConfig, scene: Scene, options: RenderOptions) -> Self {
        let k = camera.intrinsics();
        Self {
            scene,
            camera: camera.clone(),
            options,
            intrinsics: k,
            noise_state: splitmix(options.seed ^ 0x006e_6f69_7365),
            frame_no: 0,
            keys: vec![0; k.width * k.height],
            grey: vec![0.0; k.width * k.height],
            scratch: Vec::new(),
        }
    }

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// T_WC for a vehicle pose and fork height.
    pub fn camera_pose(&self, vehicle: &Pose2, fork_m: f64) -> Isometry3<f64> {
        let lift = if self.camera.on_carriage { fork_m } else { 0.0 };
        body_in_world(vehicle) * camera_in_body(&self.camera.mount, lift)
    }

    /// A standard normal sample (Box-Muller on a splitmix64 stream: seedable,
    /// and cheap enough for every pixel of a frame in a debug build).
    fn gaussian(&mut self, spare: &mut Option<f64>) -> f64 {
        if let Some(z) = spare.take() {
            return z;
        }
        self.noise_state = self.noise_state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let a = unit(splitmix(self.noise_state)).max(1e-300);
        self.noise_state = self.noise_state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let b = unit(splitmix(self.noise_state));
        let r = (-2.0 * a.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * b).sin_cos();
        *spare = Some(r * s);
        r * c
    }

    /// Render the view from `vehicle` (fork at `fork_m`) into `out`
    /// (row-major, width x height grey levels).
    pub fn render(&mut self, vehicle: &Pose2, fork_m: f64, out: &mut [u8]) {
        let wc = self.camera_pose(vehicle, fork_m);
        self.render_from(&wc, out);
    }

    /// Render from a camera pose T_WC.
    pub fn render_from(&mut self, wc: &Isometry3<f64>, out: &mut [u8]) {
        let k = self.intrinsics;
        let (w, h) = (k.width, k.height);
        assert_eq!(out.len(), w * h, "output buffer is width x height");
        let scene = Compiled::of(&self.scene, wc, &k);
        let m = wc.rotation.to_rotation_matrix().into_inner();
        let rays = Rays {
            k,
            rows: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            origin: [wc.translation.x, wc.translation.y, wc.translation.z],
        };
        // Pass 1: one exact sample at each pixel centre (pinhole directions are
        // linear along a row).
        let pinhole = k.k1 == 0.0 && k.k2 == 0.0;
        let step = rays.column(1.0 / k.fx);
        for j in 0..h {
            let mut d = rays.dir(0.0, j as f64);
            for i in 0..w {
                let (u, v) = (i as f64, j as f64);
                if !pinhole {
                    d = rays.dir(u, v);
                }
                let hit = scene.cast(&rays.origin, &d, u, v);
                d = [d[0] + step[0], d[1] + step[1], d[2] + step[2]];
                self.keys[j * w + i] = hit.key;
                self.grey[j * w + i] = hit.grey;
            }
        }
        self.frame_no = self.frame_no.wrapping_add(1);
        let seed = splitmix(self.options.seed ^ self.frame_no.wrapping_mul(0x5851_f42d_4c95_7f2d));
        let sigma = self.options.noise_dn.max(0.0);
        let mut spare: Option<f64> = None;
        for j in 0..h {
            for i in 0..w {
                let idx = j * w + i;
                let key = self.keys[idx];
                // Same surface all around: flat. All one tag plate: exact cell areas.
                let (mut same, mut one_tag) = (true, key & 0xff00_0000 == KEY_TAG);
                for nj in j.saturating_sub(1)..(j + 2).min(h) {
                    for ni in i.saturating_sub(1)..(i + 2).min(w) {
                        let n = self.keys[nj * w + ni];
                        same &= n == key;
                        one_tag &= n >> 1 == key >> 1;
                    }
                }
                let edge_of_image = i == 0 || j == 0 || i + 1 == w || j + 1 == h;
                let mut value = f64::from(self.grey[idx]);
                if !same {
                    let exact = if one_tag && !edge_of_image {
                        tag_pixel(
                            &scene.tags[((key & 0x00ff_ffff) >> 1) as usize],
                            &scene.palette,
                            &rays,
                            i,
                            j,
                        )
                    } else {
                        None
                    };
                    value = exact.unwrap_or_else(|| pixel(&scene, &rays, i, j, seed));
                }
                self.grey[idx] = value as f32;
            }
        }
        if self.options.blur_px > 0.0 {
            blur(
                &mut self.grey,
                &mut self.scratch,
                w,
                h,
                self.options.blur_px,
            );
        }
        for idx in 0..w * h {
            let mut value = f64::from(self.grey[idx]);
            if sigma > 0.0 {
                value += sigma * self.gaussian(&mut spare);
            }
            out[idx] = value.round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// Separable Gaussian blur in place (edges clamp).
fn blur(img: &mut [f32], tmp: &mut Vec<f32>, w: usize, h: usize, sigma: f64) {
    let r = (3.0 * sigma).ceil() as i64;
    let mut k: Vec<f32> = (-r..=r)
        .map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    tmp.resize(w * h, 0.0);
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (t, kv) in k.iter().enumerate() {
                let xx = (x as i64 + t as i64 - r).clamp(0, w as i64 - 1) as usize;
                acc += kv * img[y * w + xx];
            }
            tmp[y * w + x] = acc;
        }
    }
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (t, kv) in k.iter().enumerate() {
                let yy = (y as i64 + t as i64 - r).clamp(0, h as i64 - 1) as usize;
                acc += kv * tmp[yy * w + x];
            }
            img[y * w + x] = acc;
        }
    }
}

/// The value of a pixel that an edge crosses: 4 x 4 jittered samples.
fn pixel(scene: &Compiled, rays: &Rays, i: usize, j: usize, seed: u64) -> f64 {
    let base = splitmix(seed ^ ((j as u64) << 32 | i as u64));
    let n = 4;
    let mut sum = 0.0;
    for s in 0..n * n {
        let r = splitmix(base.wrapping_add(s as u64));
        let u = i as f64 + ((s % n) as f64 + unit(r)) / n as f64 - 0.5;
        let v = j as f64 + ((s / n) as f64 + unit(splitmix(r))) / n as f64 - 0.5;
        sum += f64::from(scene.cast(&rays.origin, &rays.dir(u, v), u, v).grey);
    }
    sum / (n * n) as f64
}

/// For the simulator: render the camera's view from `vehicle` (fork at
/// `fork_m`) straight into a loaned sim/frame sample.
pub fn render_frame(
    renderer: &mut Renderer,
    vehicle: &Pose2,
    fork_m: f64,
    stamp_ns: u64,
    seq: u64,
    frame: &mut Frame,
) {
    frame.stamp_ns = stamp_ns;
    frame.seq = seq;
    frame.width = renderer.intrinsics.width as u32;
    frame.height = renderer.intrinsics.height as u32;
    renderer.render(vehicle, fork_m, &mut frame.pixels);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn level_camera() -> CameraConfig {
        CameraConfig {
            mount: camera::CameraMount {
                x_m: 0.0,
                z_m: 0.5,
                ..Default::default()
            },
            on_carriage: false,
            ..Default::default()
        }
    }

    #[test]
    fn floor_below_and_ceiling_above_the_horizon() {
        let mut r = Renderer::new(
            &level_camera(),
            Scene::new(),
            RenderOptions {
                noise_dn: 0.0,
                seed: 1,
                ..Default::default()
            },
        );
        let mut img = vec![0u8; 640 * 480];
        r.render(&Pose2::new(0.0, 0.0, 0.0), 0.0, &mut img);
        assert_eq!(img[10 * 640 + 320], 175);
        assert_eq!(img[470 * 640 + 320], 90);
    }

    #[test]
    fn a_frontal_tag_covers_the_predicted_pixels_with_exact_edge_coverage() {
        // Tag centre 2 m ahead at camera height; the black border spans
        // fx * 0.2 / 2 = 68.6 px: its left edge lands at a known sub-pixel place.
        let cam = level_camera();
        let tag = TagPlacement {
            size_m: 0.2,
            offset_y_m: 0.0,
            offset_z_m: 0.5,
        };
        let mut s = Scene::new();
        s.add_tag(
            &PalletPose::new(2.0 + camera::geometry::PLATE_GAP_M, 0.0, 0.0, 0.0),
            3,
            &tag,
        );
        let mut r = Renderer::new(
            &cam,
            s,
            RenderOptions {
                noise_dn: 0.0,
                seed: 3,
                ..Default::default()
            },
        );
        let mut img = vec![0u8; 640 * 480];
        r.render(&Pose2::new(0.0, 0.0, 0.0), 0.0, &mut img);
        let k = cam.intrinsics();
        let half_px = k.fx * 0.1 / 2.0;
        let left = k.cx - half_px; // outer edge of the black border
        // Darkness summed across the edge in the middle row band gives its position.
        let (b, wht) = (30.0, 220.0);
        let mut err_max: f64 = 0.0;
        for row in 230..250 {
            let c0 = left.round() as usize - 2;
            let dark: f64 = (c0..c0 + 5)
                .map(|c| (wht - f64::from(img[row * 640 + c])) / (wht - b))
                .sum();
            let edge = (c0 + 5) as f64 - 0.5 - dark;
            err_max = err_max.max((edge - left).abs());
        }
        assert!(err_max < 0.02, "edge off by {err_max} px");
    }

    #[test]
    fn noise_is_gaussian_with_the_configured_sigma_and_seedable() {
        let render = |seed: u64| {
            let mut r = Renderer::new(
                &level_camera(),
                Scene::new(),
                RenderOptions {
                    noise_dn: 3.0,
                    seed,
                    ..Default::default()
                },
            );
            let mut img = vec![0u8; 640 * 480];
            r.render(&Pose2::new(0.0, 0.0, 0.0), 0.0, &mut img);
            img
        };
        let img = render(9);
        // The floor (grey 90) fills the lower half.
        let v: Vec<f64> = img[300 * 640..480 * 640]
            .iter()
            .map(|&p| f64::from(p) - 90.0)
            .collect();
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let sd = (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n).sqrt();
        // Rounding to integers adds 1/12 to the variance.
        assert!(
            mean.abs() < 0.05 && (sd - (9.0f64 + 1.0 / 12.0).sqrt()).abs() < 0.05,
            "mean {mean} sd {sd}"
        );
        // |rounded| >= 7 <=> |noise| > 6.5 = 2.167 sigma: 3.03% of a Gaussian.
        let beyond = v.iter().filter(|x| x.abs() >= 7.0).count() as f64 / n;
        assert!(
            (beyond - 0.0303).abs() < 0.004,
            "share beyond 2.167 sigma {beyond}"
        );
        assert_eq!(render(9), img, "same seed, same frame");
        assert_ne!(render(10), img);
    }
}
