//! The world the simulator ray-casts and collides against: the map's walls and
//! racks (segments), static disks and scripted moving disks, and what mission
//! events add while the sim runs (disks, walls).
//!
//! The added parts sit behind an RwLock that only an event writes. A device
//! takes a [`View`] once per measurement (a URG revolution is 682 rays): the
//! lock is read and the moving disks placed once, not once per ray.
//!
//! In a world of several trucks each truck has its own `World` (its own
//! events), all sharing one [`Bodies`]: where every truck's outline is now.
//! A view holds the other trucks' outlines as four segments each, so the
//! laser, the NAV200's line of sight and the body contact see them like
//! walls that move; a contact with one is also flagged as a truck contact.

use shared::geometry::{Pose2, point_segment, ray_disk, ray_segment, segments_intersect};
use shared::map::Map;
use std::sync::{Arc, RwLock, RwLockReadGuard};

pub struct World {
    pub map: Map,
    segments: Vec<[f64; 4]>,
    live: RwLock<Live>,
    /// The trucks of a shared world, and which of them this world's is.
    bodies: Option<(Arc<Bodies>, usize)>,
}

/// Every truck's body in a world of several: its outline where it is now.
/// A truck writes its own pose after each physics step.
#[derive(Debug)]
pub struct Bodies {
    outlines: Vec<Outline>,
    poses: RwLock<Vec<Pose2>>,
}

impl Bodies {
    /// The trucks' outlines and start poses, by truck index.
    pub fn new(trucks: Vec<(Outline, Pose2)>) -> Self {
        let (outlines, poses) = trucks.into_iter().unzip();
        Self {
            outlines,
            poses: RwLock::new(poses),
        }
    }

    pub fn len(&self) -> usize {
        self.outlines.len()
    }

    pub fn is_empty(&self) -> bool {
        self.outlines.is_empty()
    }

    /// Truck `truck` is now at `pose`.
    pub fn set(&self, truck: usize, pose: Pose2) {
        let mut poses = self.poses.write().unwrap_or_else(|p| p.into_inner());
        if let Some(p) = poses.get_mut(truck) {
            *p = pose;
        }
    }

    pub fn pose(&self, truck: usize) -> Option<Pose2> {
        self.poses
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .get(truck)
            .copied()
    }

    /// The edges of every truck's outline but `except`'s.
    pub fn edges_but(&self, except: usize) -> Vec<[f64; 4]> {
        let poses = self.poses.read().unwrap_or_else(|p| p.into_inner());
        self.outlines
            .iter()
            .zip(poses.iter())
            .enumerate()
            .filter(|(i, _)| *i != except)
            .flat_map(|(_, (o, p))| o.edges(p))
            .collect()
    }
}

/// What mission events added, keyed by the event's index.
#[derive(Debug, Default)]
struct Live {
    disks: Vec<(usize, (f64, f64, f64))>,
    segments: Vec<(usize, [f64; 4])>,
}

/// The vehicle body as a rectangle around O_b.
#[derive(Debug, Clone, Copy)]
pub struct Outline {
    pub front_m: f64,
    pub rear_m: f64,
    pub half_width_m: f64,
}

impl Outline {
    /// Corners in the world, front-left first, counter-clockwise.
    pub fn corners(&self, pose: &Pose2) -> [(f64, f64); 4] {
        [
            pose.to_world(self.front_m, self.half_width_m),
            pose.to_world(-self.rear_m, self.half_width_m),
            pose.to_world(-self.rear_m, -self.half_width_m),
            pose.to_world(self.front_m, -self.half_width_m),
        ]
    }

    fn edges(&self, pose: &Pose2) -> [[f64; 4]; 4] {
        let c = self.corners(pose);
        std::array::from_fn(|i| {
            let (a, b) = (c[i], c[(i + 1) % 4]);
            [a.0, a.1, b.0, b.1]
        })
    }

    fn contains(&self, pose: &Pose2, x: f64, y: f64) -> bool {
        let (lx, ly) = pose.to_local(x, y);
        lx <= self.front_m && lx >= -self.rear_m && ly.abs() <= self.half_width_m
    }

    /// Distance from the outline at `pose` to a disk (0 when they overlap).
    pub fn distance_to_disk(&self, pose: &Pose2, (cx, cy, r): (f64, f64, f64)) -> f64 {
        if self.contains(pose, cx, cy) {
            return 0.0;
        }
        let d = self
            .edges(pose)
            .iter()
            .map(|e| point_segment(cx, cy, e))
            .fold(f64::INFINITY, f64::min);
        (d - r).max(0.0)
    }

    /// Distance from the outline at `pose` to a segment (0 when they touch).
    pub fn distance_to_segment(&self, pose: &Pose2, s: &[f64; 4]) -> f64 {
        let edges = self.edges(pose);
        let ends = [(s[0], s[1]), (s[2], s[3])];
        if edges.iter().any(|e| segments_intersect(s, e))
            || ends.iter().any(|&(x, y)| self.contains(pose, x, y))
        {
            return 0.0;
        }
        let from_corners = self.corners(pose).map(|(x, y)| point_segment(x, y, s));
        let from_ends = ends.map(|(x, y)| {
            edges
                .iter()
                .map(|e| point_segment(x, y, e))
                .fold(f64::INFINITY, f64::min)
        });
        from_corners
            .into_iter()
            .chain(from_ends)
            .fold(f64::INFINITY, f64::min)
    }
}

/// Where the vehicle outline touches the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    pub front: bool,
    pub rear: bool,
    /// Smallest distance from the outline to anything (0 when touching).
    pub clearance_m: f64,
    /// What it touches is another truck's body.
    pub truck: bool,
}

impl World {
    pub fn new(map: Map) -> Self {
        let segments = map.segments();
        Self {
            map,
            segments,
            live: RwLock::default(),
            bodies: None,
        }
    }

    /// Truck `me`'s world among `bodies`: the others' outlines are in it.
    pub fn shared(map: Map, bodies: Arc<Bodies>, me: usize) -> Self {
        Self {
            bodies: Some((bodies, me)),
            ..Self::new(map)
        }
    }

    /// The trucks of a shared world and this world's own index.
    pub fn bodies(&self) -> Option<(&Arc<Bodies>, usize)> {
        self.bodies.as_ref().map(|(b, me)| (b, *me))
    }

    fn live(&self) -> RwLockReadGuard<'_, Live> {
        self.live.read().unwrap_or_else(|p| p.into_inner())
    }

    fn edit(&self, f: impl FnOnce(&mut Live)) {
        f(&mut self.live.write().unwrap_or_else(|p| p.into_inner()));
    }

    /// Event `id` puts a disk into the world.
    pub fn add_disk(&self, id: usize, disk: (f64, f64, f64)) {
        self.edit(|l| l.disks.push((id, disk)));
    }

    /// Event `id` puts walls into the world.
    pub fn add_segments(&self, id: usize, segments: &[[f64; 4]]) {
        self.edit(|l| l.segments.extend(segments.iter().map(|s| (id, *s))));
    }

    /// What event `id` added leaves the world.
    pub fn remove(&self, id: usize) {
        self.edit(|l| {
            l.disks.retain(|(i, _)| *i != id);
            l.segments.retain(|(i, _)| *i != id);
        });
    }

    /// The world at time `t_s`, for a run of queries. Hold it only while
    /// querying: an event waits for it to add or remove.
    pub fn view(&self, t_s: f64) -> View<'_> {
        let live = self.live();
        let fixed = self.map.obstacles.iter().map(|d| (d.x_m, d.y_m, d.r_m));
        let moving = self.map.moving.iter().map(|m| {
            let (x, y) = m.at(t_s);
            (x, y, m.r_m)
        });
        let added = live.disks.iter().map(|(_, d)| *d);
        let disks = fixed.chain(moving).chain(added).collect();
        let trucks = match &self.bodies {
            Some((b, me)) => b.edges_but(*me),
            None => Vec::new(),
        };
        View {
            segments: &self.segments,
            live,
            disks,
            trucks,
        }
    }

    /// Range along a ray, up to `max_m`.
    pub fn raycast(&self, ox: f64, oy: f64, angle: f64, max_m: f64, t_s: f64) -> Option<f64> {
        self.view(t_s).raycast(ox, oy, angle, max_m)
    }

    /// Is the straight line between two points free of walls and disks?
    pub fn line_of_sight(&self, a: (f64, f64), b: (f64, f64), t_s: f64) -> bool {
        self.view(t_s).line_of_sight(a, b)
    }

    /// Contact between the outline at `pose` and the world.
    pub fn contact(&self, outline: &Outline, pose: &Pose2, t_s: f64) -> Contact {
        self.view(t_s).contact(outline, pose)
    }
}

/// The world at one instant: every segment and disk, the added ones included.
pub struct View<'a> {
    segments: &'a [[f64; 4]],
    live: RwLockReadGuard<'a, Live>,
    disks: Vec<(f64, f64, f64)>,
    /// The other trucks' outlines, four edges each.
    trucks: Vec<[f64; 4]>,
}

impl View<'_> {
    /// Every segment: walls, racks, added walls, the other trucks' edges.
    pub fn segments(&self) -> impl Iterator<Item = &[f64; 4]> + '_ {
        let added = self.live.segments.iter().map(|(_, s)| s);
        self.segments.iter().chain(added).chain(&self.trucks)
    }

    /// Every disk (static, moving where it is, added by an event).
    pub fn disks(&self) -> &[(f64, f64, f64)] {
        &self.disks
    }

    /// Range along a ray, up to `max_m`.
    pub fn raycast(&self, ox: f64, oy: f64, angle: f64, max_m: f64) -> Option<f64> {
        let (dy, dx) = angle.sin_cos();
        let walls = self
            .segments()
            .filter_map(|s| ray_segment(ox, oy, dx, dy, s));
        let disks = self
            .disks
            .iter()
            .filter_map(|&(cx, cy, r)| ray_disk(ox, oy, dx, dy, cx, cy, r));
        walls
            .chain(disks)
            .filter(|d| *d <= max_m)
            .min_by(f64::total_cmp)
    }

    /// Is the straight line between two points free of walls and disks? (A
    /// disk stands for a person or a stack of boxes: it hides a reflector.)
    pub fn line_of_sight(&self, a: (f64, f64), b: (f64, f64)) -> bool {
        let len = (b.0 - a.0).hypot(b.1 - a.1);
        if len < 1e-9 {
            return true;
        }
        // Stop 5 cm short: a reflector is mounted on a wall.
        let f = (len - 0.05).max(0.0) / len;
        let seg = [a.0, a.1, a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1)];
        !self.segments().any(|s| segments_intersect(&seg, s))
            && !self
                .disks
                .iter()
                .any(|&(cx, cy, r)| point_segment(cx, cy, &seg) < r)
    }

    /// Contact between the outline at `pose` and the world.
    pub fn contact(&self, outline: &Outline, pose: &Pose2) -> Contact {
        let edges = outline.edges(pose);
        let corners = outline.corners(pose);
        let mut front = false;
        let mut rear = false;
        let mut clearance = f64::INFINITY;
        let mut truck = false;
        let fixed = self.segments().count() - self.trucks.len();
        // Which end was hit: by the contact point's body x.
        let mut mark = |x: f64, y: f64| {
            let (lx, _) = pose.to_local(x, y);
            if lx >= 0.0 { front = true } else { rear = true }
        };
        for (i, s) in self.segments().enumerate() {
            let is_truck = i >= fixed;
            for e in &edges {
                if let Some((x, y)) = intersection(s, e) {
                    mark(x, y);
                    truck |= is_truck;
                }
            }
            for (x, y) in corners {
                clearance = clearance.min(point_segment(x, y, s));
            }
            for (x, y) in [(s[0], s[1]), (s[2], s[3])] {
                if outline.contains(pose, x, y) {
                    mark(x, y);
                    truck |= is_truck;
                }
                for e in &edges {
                    clearance = clearance.min(point_segment(x, y, e));
                }
            }
        }
        for &(cx, cy, r) in &self.disks {
            let d = edges
                .iter()
                .map(|e| point_segment(cx, cy, e))
                .fold(f64::INFINITY, f64::min);
            let inside = outline.contains(pose, cx, cy);
            if inside || d <= r {
                mark(cx, cy);
            }
            clearance = clearance.min(if inside { 0.0 } else { (d - r).max(0.0) });
        }
        if front || rear {
            clearance = 0.0;
        }
        Contact {
            front,
            rear,
            clearance_m: clearance,
            truck,
        }
    }
}

/// The crossing point of two segments, if they cross.
fn intersection(a: &[f64; 4], b: &[f64; 4]) -> Option<(f64, f64)> {
    if !segments_intersect(a, b) {
        return None;
    }
    let (dx, dy) = (a[2] - a[0], a[3] - a[1]);
    let len = dx.hypot(dy);
    let t = ray_segment(a[0], a[1], dx / len, dy / len, b)?;
    Some((a[0] + t * dx / len, a[1] + t * dy / len))
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::config::Source;
    use std::path::Path;

    fn world() -> World {
        let text = r#"
name = "t"
start = { name = "s", x_m = 2.0, y_m = 2.0, theta_rad = 0.0 }
walls = [{ name = "box", points = [[0.0, 0.0], [10.0, 0.0], [10.0, 4.0], [0.0, 4.0]] }]
obstacles = [{ x_m = 6.0, y_m = 2.0, r_m = 0.5 }]
"#;
        World::new(Source::from_text(Path::new("t"), text).parse(&[]).unwrap())
    }

    const BODY: Outline = Outline {
        front_m: 0.4,
        rear_m: 1.5,
        half_width_m: 0.5,
    };

    #[test]
    fn rays_hit_nearest() {
        let w = world();
        assert!((w.raycast(2.0, 2.0, 0.0, 20.0, 0.0).unwrap() - 3.5).abs() < 1e-9);
        assert!(
            (w.raycast(2.0, 2.0, std::f64::consts::FRAC_PI_2, 20.0, 0.0)
                .unwrap()
                - 2.0)
                .abs()
                < 1e-9
        );
        assert!(
            w.raycast(2.0, 2.0, std::f64::consts::PI, 1.0, 0.0)
                .is_none()
        );
    }

    #[test]
    fn contact_front_and_clearance() {
        let w = world();
        let free = w.contact(&BODY, &Pose2::new(3.0, 2.0, 0.0), 0.0);
        assert!(!free.front && !free.rear);
        assert!((free.clearance_m - 1.5).abs() < 1e-9, "{free:?}");
        let hit = w.contact(&BODY, &Pose2::new(5.3, 2.0, 0.0), 0.0);
        assert!(hit.front && !hit.rear, "{hit:?}");
        let back = w.contact(&BODY, &Pose2::new(1.2, 2.0, 0.0), 0.0);
        assert!(back.rear, "{back:?}");
    }

    #[test]
    fn added_disks_and_walls_are_seen_until_removed() {
        let w = world();
        assert!((w.raycast(2.0, 1.0, 0.0, 20.0, 0.0).unwrap() - 8.0).abs() < 1e-9);
        w.add_disk(3, (4.0, 1.0, 0.25));
        assert!((w.raycast(2.0, 1.0, 0.0, 20.0, 0.0).unwrap() - 1.75).abs() < 1e-9);
        assert!(!w.line_of_sight((2.0, 1.0), (10.0, 1.0), 0.0));
        assert!(w.contact(&BODY, &Pose2::new(3.5, 1.0, 0.0), 0.0).front);
        w.add_segments(4, &[[3.0, 0.0, 3.0, 4.0]]);
        assert!((w.raycast(2.0, 3.0, 0.0, 20.0, 0.0).unwrap() - 1.0).abs() < 1e-9);
        w.remove(3);
        assert!((w.raycast(2.0, 1.0, 0.0, 20.0, 0.0).unwrap() - 1.0).abs() < 1e-9);
        w.remove(4);
        assert!(w.line_of_sight((2.0, 1.0), (10.0, 1.0), 0.0));
    }

    #[test]
    fn outline_distances() {
        let pose = Pose2::new(3.0, 2.0, 0.0);
        assert!((BODY.distance_to_disk(&pose, (4.0, 2.0, 0.1)) - 0.5).abs() < 1e-9);
        assert_eq!(BODY.distance_to_disk(&pose, (3.0, 2.0, 0.1)), 0.0);
        let s = [4.0, 0.0, 4.0, 4.0];
        assert!((BODY.distance_to_segment(&pose, &s) - 0.6).abs() < 1e-9);
        assert_eq!(BODY.distance_to_segment(&pose, &[3.0, 0.0, 3.0, 4.0]), 0.0);
    }

    /// Two trucks in the box: truck 0 at (2, 2) facing +x, truck 1 at
    /// `at1`. The box without the fixed disk.
    fn two_trucks(at1: Pose2) -> (World, World, Arc<Bodies>) {
        let text = r#"
name = "t"
start = { name = "s", x_m = 2.0, y_m = 2.0, theta_rad = 0.0 }
walls = [{ name = "box", points = [[0.0, 0.0], [10.0, 0.0], [10.0, 4.0], [0.0, 4.0]] }]
"#;
        let map: Map = Source::from_text(Path::new("t"), text).parse(&[]).unwrap();
        let bodies = Arc::new(Bodies::new(vec![
            (BODY, Pose2::new(2.0, 2.0, 0.0)),
            (BODY, at1),
        ]));
        let w0 = World::shared(map.clone(), bodies.clone(), 0);
        let w1 = World::shared(map, bodies.clone(), 1);
        (w0, w1, bodies)
    }

    #[test]
    fn another_trucks_body_is_seen_by_the_laser_but_not_its_own() {
        let pi = std::f64::consts::PI;
        let (w0, w1, bodies) = two_trucks(Pose2::new(6.0, 2.1, pi));
        // Truck 1's front (0.4 m ahead of O_b, toward -x) is at x = 5.6.
        let ahead = w0.raycast(2.0, 2.0, 0.0, 20.0, 0.0).unwrap();
        assert!((ahead - 3.6).abs() < 1e-9, "{ahead}");
        // Truck 1 sees truck 0's front at x = 2.4, not its own body.
        let back = w1.raycast(6.0, 2.1, pi, 20.0, 0.0).unwrap();
        assert!((back - 3.6).abs() < 1e-9, "{back}");
        // It moves: the next view has it where it is now.
        bodies.set(1, Pose2::new(6.0, 3.5, pi));
        let free = w0.raycast(2.0, 2.0, 0.0, 20.0, 0.0).unwrap();
        assert!((free - 8.0).abs() < 1e-9, "the far wall: {free}");
        // A world of one truck sees no bodies at all.
        assert!((world().raycast(2.0, 3.0, 0.0, 20.0, 0.0).unwrap() - 8.0).abs() < 1e-9);
    }

    #[test]
    fn touching_another_truck_is_a_truck_contact_and_a_wall_is_not() {
        let pi = std::f64::consts::PI;
        let (w0, _w1, _) = two_trucks(Pose2::new(6.0, 2.1, pi));
        let clear = w0.contact(&BODY, &Pose2::new(4.9, 2.0, 0.0), 0.0);
        assert!(!clear.front && !clear.truck, "{clear:?}");
        assert!((clear.clearance_m - 0.3).abs() < 1e-9, "{clear:?}");
        // Fronts overlap by 10 cm.
        let hit = w0.contact(&BODY, &Pose2::new(5.3, 2.0, 0.0), 0.0);
        assert!(hit.front && !hit.rear && hit.truck, "{hit:?}");
        assert_eq!(hit.clearance_m, 0.0);
        // Backing into the wall: a contact, not with a truck.
        let wall = w0.contact(&BODY, &Pose2::new(1.2, 2.0, 0.0), 0.0);
        assert!(wall.rear && !wall.truck, "{wall:?}");
        // Side by side, a truck's corner inside the other's outline.
        let (w0, _, _) = two_trucks(Pose2::new(2.5, 2.9, 0.3));
        let side = w0.contact(&BODY, &Pose2::new(2.0, 2.0, 0.0), 0.0);
        assert!(side.truck && (side.front || side.rear), "{side:?}");
    }
}
