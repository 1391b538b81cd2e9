//! Pallets and the fork: engagement, lift, carry, set-down and tine strikes. A
//! pure model the physics loop steps with the vehicle's true pose and fork
//! height; the PLC's load sensor and the bumper latch read its outcome.
//!
//! Frames as in camera::PalletPose: a pallet's origin is the centre of its face
//! at its base height z, its x axis points from the face into the pallet. The
//! fork's tines start at the carriage, `front_m` ahead of O_b.
//!
//! Left out on purpose: the laser does not see a pallet (the URG's plane is
//! above a floor pallet) and the body outline does not collide with one (the
//! tines, 1 m ahead of it, meet a pallet first). Tines pressing on a pallet's
//! boards are not modelled either: a strike is counted as the tines enter the
//! footprint, not afterwards, so the set-down may lower the fork below the
//! pockets' bottom (mission.set_down_m) while the tines are still inside.
//!
//! In a world of several trucks ([`Truck`] is an index) the pallets are one
//! set: each truck steps them with its own fork, a pallet on truck A's fork
//! follows A only, and what a fork did to a pallet (engaged, tines in,
//! struck) is kept per truck, so one truck passing by does not undo another's
//! engagement.

use camera::PalletPose;
use render::PalletShape;
use shared::config::Geometry;
use shared::geometry::{Pose2, wrap};
use shared::map::Map;

pub const TINE_THICKNESS_M: f64 = 0.05;
pub const TINE_WIDTH_M: f64 = 0.12;
/// Lateral distance of each tine's centre from the carriage centre.
pub const TINE_SPREAD_M: f64 = 0.2635;
/// Engaged: the vehicle's heading within this of the pallet's.
pub const HEADING_TOLERANCE_RAD: f64 = 3.0 * std::f64::consts::PI / 180.0;
/// Engaged: the tine tips at least this far past the face.
pub const MIN_INSERTION_M: f64 = 0.6;
/// Tips this far past the face of a pallet's footprint are in it.
pub const STRIKE_DEPTH_M: f64 = 0.05;
/// After a strike, the tips back out this much further before another counts:
/// a vehicle pushing on against the face is one strike, not one per step.
const STRIKE_CLEAR_M: f64 = 0.02;
/// A station holds a pallet whose face centre is within this of the station's.
pub const SUPPORT_RADIUS_M: f64 = 0.35;
/// Slack of the height comparisons (the fork stops at its set-point exactly).
const EPS_M: f64 = 1e-9;

/// The fork as the pallet model sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fork {
    /// Body x of the carriage (the tines' root) ahead of O_b.
    pub carriage_m: f64,
    pub length_m: f64,
}

impl Fork {
    pub fn from_geometry(g: &Geometry) -> Self {
        Self {
            carriage_m: g.front_m,
            length_m: g.fork_length_m,
        }
    }
}

/// Where a pallet can be set down above the floor: a station's face centre and level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Support {
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Pallet {
    pub name: String,
    pub tag_id: u32,
    pub pose: PalletPose,
    pub shape: PalletShape,
    /// While on a fork: whose, and its pose in that vehicle's frame, fixed
    /// at the attach.
    on_fork: Option<(Truck, Pose2)>,
    /// What each truck's fork did to it, by truck index.
    touch: Vec<Touch>,
}

/// A truck of the world, by index (0 in a world of one).
pub type Truck = usize;

/// One truck's fork against one pallet.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Touch {
    engaged: bool,
    /// The tine tips were in the footprint at the last step.
    tines_in: bool,
    /// Struck, and the tines have not backed out since.
    struck: bool,
}

/// The fork seen from one pallet, in the pallet's frame.
#[derive(Debug, Clone, Copy)]
struct Relation {
    heading_rad: f64,
    carriage: (f64, f64),
    /// Centre of the tine tips.
    tip: (f64, f64),
    tips: [(f64, f64); 2],
    /// Tine underside above the pallet's base.
    under_m: f64,
}

impl Relation {
    fn depth_m(&self) -> f64 {
        self.tip.0
    }

    fn top_m(&self) -> f64 {
        self.under_m + TINE_THICKNESS_M
    }
}

impl Pallet {
    pub fn new(name: &str, tag_id: u32, pose: PalletPose) -> Self {
        Self {
            name: name.to_string(),
            tag_id,
            pose,
            shape: PalletShape::default(),
            on_fork: None,
            touch: Vec::new(),
        }
    }

    pub fn carried(&self) -> bool {
        self.on_fork.is_some()
    }

    /// The truck whose fork carries it.
    pub fn carrier(&self) -> Option<Truck> {
        self.on_fork.map(|(t, _)| t)
    }

    /// Some truck's tines are in the pockets, within tolerance (always while
    /// carried).
    pub fn engaged(&self) -> bool {
        self.carried() || self.touch.iter().any(|t| t.engaged)
    }

    fn touch_mut(&mut self, truck: Truck) -> &mut Touch {
        if self.touch.len() <= truck {
            self.touch.resize(truck + 1, Touch::default());
        }
        &mut self.touch[truck]
    }

    fn frame(&self) -> Pose2 {
        Pose2::new(self.pose.x_m, self.pose.y_m, self.pose.theta_rad)
    }

    fn pocket_top_m(&self) -> f64 {
        self.shape.opening_bottom_m + self.shape.opening_height_m
    }

    fn relation(&self, fork: &Fork, vehicle: &Pose2, fork_m: f64) -> Relation {
        let frame = self.frame();
        let local = |bx: f64, by: f64| {
            let (x, y) = vehicle.to_world(bx, by);
            frame.to_local(x, y)
        };
        let tip_x = fork.carriage_m + fork.length_m;
        Relation {
            heading_rad: wrap(vehicle.theta - self.pose.theta_rad),
            carriage: local(fork.carriage_m, 0.0),
            tip: local(tip_x, 0.0),
            tips: [local(tip_x, TINE_SPREAD_M), local(tip_x, -TINE_SPREAD_M)],
            under_m: fork_m - self.pose.z_m,
        }
    }

    /// Both tines inside their openings laterally, the fork's centre line
    /// `lateral_m` off the face centre: |lat| <= (0.382 - 0.12) / 2 = 0.131 m.
    fn fits_laterally(&self, lateral_m: f64) -> bool {
        let slack = (self.shape.opening_width_m - TINE_WIDTH_M) / 2.0;
        let offset = TINE_SPREAD_M - self.shape.opening_centre_m;
        (lateral_m + offset).abs() <= slack + EPS_M && (lateral_m - offset).abs() <= slack + EPS_M
    }

    /// Tine underside at or above the pockets' bottom.
    fn above_pocket_bottom(&self, r: &Relation) -> bool {
        r.under_m >= self.shape.opening_bottom_m - EPS_M
    }

    fn in_pocket_height(&self, r: &Relation) -> bool {
        self.above_pocket_bottom(r) && r.top_m() <= self.pocket_top_m() + EPS_M
    }

    /// What the engagement asks of the fork but its height below the pocket top:
    /// heading, lateral offset of the carriage, insertion depth (the carriage
    /// not past the face), tine underside above the pocket bottom.
    fn aligned(&self, fork: &Fork, r: &Relation) -> bool {
        r.heading_rad.abs() <= HEADING_TOLERANCE_RAD
            && self.fits_laterally(r.carriage.1)
            && r.depth_m() >= MIN_INSERTION_M
            && r.depth_m() <= fork.length_m + EPS_M
            && self.above_pocket_bottom(r)
    }

    /// A tine tip more than `past_face_m` into the footprint, at a height that
    /// meets the pallet.
    fn in_footprint(&self, r: &Relation, past_face_m: f64) -> bool {
        let half = self.shape.width_m / 2.0 + TINE_WIDTH_M / 2.0;
        let meets = r.under_m < self.shape.height_m && r.top_m() > 0.0;
        meets
            && r.carriage.0 < self.shape.depth_m
            && r.tips
                .iter()
                .any(|&(x, y)| x > past_face_m && y.abs() < half)
    }

    /// The tips, as they cross the face, go into the pockets.
    fn enters_pockets(&self, r: &Relation) -> bool {
        self.in_pocket_height(r) && self.fits_laterally(r.tip.1)
    }

    /// Set down where the base would go below the support under the pallet:
    /// the highest station level within reach of its face centre that it is
    /// not below already (a pallet carried low past a rack does not jump onto
    /// it), else the floor.
    fn support_m(&self, supports: &[Support], x: f64, y: f64) -> f64 {
        supports
            .iter()
            .filter(|s| (s.x_m - x).hypot(s.y_m - y) <= SUPPORT_RADIUS_M)
            .map(|s| s.z_m)
            .filter(|&z| z <= self.pose.z_m + EPS_M)
            .fold(0.0, f64::max)
    }
}

/// What happened to a pallet (by index) in a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Happened {
    /// The tines met it outside its pockets.
    Strike(usize),
    /// The fork took it.
    Attached(usize),
    /// It was set down at this height.
    SetDown(usize, f64),
}

/// The outcome of one step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outcome {
    /// The tines would enter a pallet outside its pockets: the vehicle must
    /// stay where it was (a front bumper contact). Nothing else moved.
    pub refused: bool,
    pub happened: Vec<Happened>,
}

/// Every pallet of the world and where they can be set down.
#[derive(Debug, Clone)]
pub struct Pallets {
    pub items: Vec<Pallet>,
    supports: Vec<Support>,
    fork: Fork,
}

impl Pallets {
    pub fn new(items: Vec<Pallet>, supports: Vec<Support>, fork: Fork) -> Self {
        Self {
            items,
            supports,
            fork,
        }
    }

    /// The map's pallets on their stations (in the map's order), each moved
    /// by its offset (as a pallet left by a person stands); every station is
    /// a support.
    pub fn from_map(map: &Map, fork: Fork) -> Self {
        let items = map
            .pallets
            .iter()
            .filter_map(|p| {
                let s = map.station(&p.station)?;
                let [dx, dy, dth] = p.offset;
                let pose = PalletPose::new(s.x_m + dx, s.y_m + dy, s.theta_rad + dth, s.z_m);
                Some(Pallet::new(&p.name, p.tag_id, pose))
            })
            .collect();
        let supports = map
            .stations
            .iter()
            .map(|s| Support {
                x_m: s.x_m,
                y_m: s.y_m,
                z_m: s.z_m,
            })
            .collect();
        Self::new(items, supports, fork)
    }

    /// The load sensor: a pallet rides on the fork (of any truck; a world
    /// of one).
    pub fn load(&self) -> bool {
        self.items.iter().any(Pallet::carried)
    }

    /// Truck `truck`'s load sensor: a pallet rides on its fork.
    pub fn load_of(&self, truck: Truck) -> bool {
        self.items.iter().any(|p| p.carrier() == Some(truck))
    }

    /// [`Pallets::step_truck`] in a world of one truck.
    pub fn step(&mut self, vehicle: &Pose2, fork_m: f64) -> Outcome {
        self.step_truck(0, vehicle, fork_m)
    }

    /// Truck `truck` moved to `vehicle` with the tines' underside at `fork_m`.
    /// First the strikes: tines entering an uncarried pallet's footprint not
    /// through its pockets refuse the move. Else each carried pallet follows
    /// the fork (and is set down on its support), and an engaged one attaches
    /// as the tine top reaches the pocket top.
    /// Pallets on another truck's fork are not this fork's to meet.
    pub fn step_truck(&mut self, truck: Truck, vehicle: &Pose2, fork_m: f64) -> Outcome {
        let mut out = Outcome::default();
        let fork = self.fork;
        for (i, p) in self.items.iter_mut().enumerate() {
            if p.carried() {
                continue;
            }
            let r = p.relation(&fork, vehicle, fork_m);
            let hits = p.in_footprint(&r, STRIKE_DEPTH_M) && !p.enters_pockets(&r);
            let touch = p.touch_mut(truck);
            if !touch.tines_in && hits {
                out.refused = true;
                if !touch.struck {
                    touch.struck = true;
                    out.happened.push(Happened::Strike(i));
                }
            }
        }
        if out.refused {
            return out;
        }
        for (i, p) in self.items.iter_mut().enumerate() {
            if p.carrier().is_some_and(|t| t != truck) {
                continue;
            }
            let pocket_top = p.pocket_top_m();
            if let Some((_, rel)) = p.on_fork {
                let at = vehicle.compose(rel.x, rel.y, rel.theta);
                let z = fork_m + TINE_THICKNESS_M - pocket_top;
                let support = p.support_m(&self.supports, at.x, at.y);
                p.pose = PalletPose::new(at.x, at.y, at.theta, z.max(support));
                if z < support {
                    p.on_fork = None;
                    out.happened.push(Happened::SetDown(i, support));
                }
            } else {
                let r = p.relation(&fork, vehicle, fork_m);
                let engaged = p.touch_mut(truck).engaged;
                if engaged && p.aligned(&fork, &r) && r.top_m() >= pocket_top - EPS_M {
                    let (x, y) = vehicle.to_local(p.pose.x_m, p.pose.y_m);
                    let rel = Pose2::new(x, y, wrap(p.pose.theta_rad - vehicle.theta));
                    p.on_fork = Some((truck, rel));
                    p.pose.z_m = fork_m + TINE_THICKNESS_M - pocket_top;
                    out.happened.push(Happened::Attached(i));
                }
            }
            let r = p.relation(&fork, vehicle, fork_m);
            let engaged = p.carried() || (p.aligned(&fork, &r) && p.in_pocket_height(&r));
            let tines_in = p.in_footprint(&r, STRIKE_DEPTH_M);
            let clear = !p.in_footprint(&r, STRIKE_DEPTH_M - STRIKE_CLEAR_M);
            let touch = p.touch_mut(truck);
            touch.engaged = engaged;
            touch.tines_in = tines_in;
            if clear {
                touch.struck = false;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FORK: Fork = Fork {
        carriage_m: 0.35,
        length_m: 1.0,
    };
    /// Tine underside above the base while engaging (vehicle.toml's default).
    const ENGAGE_M: f64 = 0.045;

    fn pallets(z_m: f64, supports: &[Support]) -> Pallets {
        let p = Pallet::new("P1", 1, PalletPose::new(5.0, 0.0, 0.0, z_m));
        Pallets::new(vec![p], supports.to_vec(), FORK)
    }

    /// The vehicle pose that puts the carriage at (x, y) with heading theta.
    fn carriage_at(x: f64, y: f64, theta: f64) -> Pose2 {
        Pose2::new(x - 0.35 * theta.cos(), y - 0.35 * theta.sin(), theta)
    }

    /// Drive in a straight line in `n` steps as the sim does: a refused step
    /// leaves the vehicle where it was. The pose reached and the strikes.
    fn drive(p: &mut Pallets, from: Pose2, to: Pose2, fork_m: f64, n: usize) -> (Pose2, u32) {
        let (mut at, mut strikes) = (from, 0);
        for k in 1..=n {
            let f = k as f64 / n as f64;
            let next = Pose2::new(
                from.x + f * (to.x - from.x),
                from.y + f * (to.y - from.y),
                from.theta + f * (to.theta - from.theta),
            );
            let out = p.step(&next, fork_m);
            strikes += out
                .happened
                .iter()
                .filter(|h| matches!(h, Happened::Strike(_)))
                .count() as u32;
            if !out.refused {
                at = next;
            }
        }
        (at, strikes)
    }

    /// Move the fork from `from` to `to` in 1 mm steps with the vehicle still.
    fn lift(p: &mut Pallets, at: &Pose2, from: f64, to: f64) {
        let n = ((to - from).abs() / 0.001).ceil() as usize;
        for k in 1..=n {
            p.step(at, from + (to - from) * k as f64 / n as f64);
        }
    }

    /// Straight in along the heading to the carriage 2 cm from the face,
    /// (lateral, heading) off the pallet's axis.
    fn engage(p: &mut Pallets, lateral: f64, theta: f64, fork_m: f64) -> (Pose2, u32) {
        let end = carriage_at(4.98, lateral, theta);
        let start = Pose2::new(end.x - 1.5 * theta.cos(), end.y - 1.5 * theta.sin(), theta);
        drive(p, start, end, fork_m, 300)
    }

    #[test]
    fn an_aligned_approach_and_lift_attaches_and_the_pallet_follows_and_rises() {
        let mut p = pallets(
            0.0,
            &[Support {
                x_m: 5.0,
                y_m: 0.0,
                z_m: 0.0,
            }],
        );
        let (at, strikes) = engage(&mut p, 0.0, 0.0, ENGAGE_M);
        assert_eq!(strikes, 0);
        assert!((at.x - 4.63).abs() < 1e-9);
        assert!(p.items[0].engaged() && !p.items[0].carried() && !p.load());
        // Not yet: the tine top still below the pocket top (0.122 m).
        lift(&mut p, &at, ENGAGE_M, 0.070);
        assert!(!p.items[0].carried());
        lift(&mut p, &at, 0.070, 0.073);
        assert!(p.items[0].carried() && p.load());
        lift(&mut p, &at, 0.073, 0.15);
        let pose = p.items[0].pose;
        assert!((pose.z_m - (0.15 + 0.05 - 0.122)).abs() < 1e-9, "{pose:?}");
        assert!((pose.x_m - 5.0).abs() < 1e-9 && pose.y_m.abs() < 1e-9);
        // It rides on the fork: 2 cm ahead of the carriage, turned with it.
        let moved = Pose2::new(8.0, 3.0, 0.7);
        p.step(&moved, 0.3);
        let (fx, fy) = moved.to_world(0.37, 0.0);
        let pose = p.items[0].pose;
        assert!((pose.x_m - fx).abs() < 1e-9 && (pose.y_m - fy).abs() < 1e-9);
        assert!((pose.theta_rad - 0.7).abs() < 1e-9);
        assert!((pose.z_m - (0.3 + 0.05 - 0.122)).abs() < 1e-9);
        assert!(p.items[0].engaged());
    }

    #[test]
    fn ten_centimetres_off_laterally_still_fits_the_pockets() {
        // (0.382 - 0.12) / 2 = 0.131 m of lateral slack.
        let mut p = pallets(0.0, &[]);
        let (at, strikes) = engage(&mut p, 0.10, 0.0, ENGAGE_M);
        assert_eq!(strikes, 0);
        lift(&mut p, &at, ENGAGE_M, 0.15);
        assert!(p.load());
    }

    #[test]
    fn a_lift_six_degrees_off_is_a_missed_engagement() {
        let mut p = pallets(0.0, &[]);
        let (at, strikes) = engage(&mut p, 0.0, 6f64.to_radians(), ENGAGE_M);
        assert_eq!(strikes, 0, "the tips cross the face inside the pockets");
        assert!(!p.items[0].engaged());
        lift(&mut p, &at, ENGAGE_M, 0.3);
        assert!(!p.load() && !p.items[0].carried());
        assert_eq!(p.items[0].pose.z_m, 0.0);
    }

    #[test]
    fn a_lift_with_the_tines_in_too_shallow_is_a_missed_engagement() {
        let mut p = pallets(0.0, &[]);
        // Tips 0.4 m past the face, under the 0.6 m asked for.
        let end = carriage_at(4.4, 0.0, 0.0);
        let (at, strikes) = drive(&mut p, carriage_at(3.0, 0.0, 0.0), end, ENGAGE_M, 200);
        assert_eq!(strikes, 0);
        lift(&mut p, &at, ENGAGE_M, 0.3);
        assert!(!p.load());
    }

    #[test]
    fn set_down_on_a_rack_level_and_on_the_floor() {
        let rack = Support {
            x_m: 10.0,
            y_m: 0.0,
            z_m: 0.4,
        };
        let mut p = pallets(
            0.0,
            &[
                Support {
                    x_m: 5.0,
                    y_m: 0.0,
                    z_m: 0.0,
                },
                rack,
            ],
        );
        let (at, _) = engage(&mut p, 0.0, 0.0, ENGAGE_M);
        lift(&mut p, &at, ENGAGE_M, 0.15);
        assert!(p.load());
        // Carried low past the rack's station: it does not jump onto it.
        let by_rack = carriage_at(9.98, 0.0, 0.0);
        p.step(&by_rack, 0.15);
        assert!(p.items[0].carried() && (p.items[0].pose.z_m - 0.078).abs() < 1e-9);
        // Up, and lowered onto the level.
        lift(&mut p, &by_rack, 0.15, 0.6);
        lift(&mut p, &by_rack, 0.6, 0.4 + ENGAGE_M - 0.04);
        let pallet = &p.items[0];
        assert!(!pallet.carried() && !p.load());
        assert_eq!(pallet.pose.z_m, 0.4);
        assert!((pallet.pose.x_m - 10.0).abs() < 1e-9);
        // The fork backs out from under it: no strike, it stays.
        let (_, strikes) = drive(&mut p, by_rack, carriage_at(8.0, 0.0, 0.0), 0.405, 200);
        assert_eq!(strikes, 0);
        assert_eq!(p.items[0].pose.z_m, 0.4);

        // Taken again and set down on the floor away from any station.
        let mut p = pallets(0.0, &[]);
        let (at, _) = engage(&mut p, 0.0, 0.0, ENGAGE_M);
        lift(&mut p, &at, ENGAGE_M, 0.15);
        let away = carriage_at(12.0, 4.0, 1.0);
        p.step(&away, 0.15);
        lift(&mut p, &away, 0.15, 0.005);
        let pallet = &p.items[0];
        assert!(!pallet.carried() && pallet.pose.z_m == 0.0);
        let (fx, fy) = away.to_world(0.37, 0.0);
        assert!((pallet.pose.x_m - fx).abs() < 1e-9 && (pallet.pose.y_m - fy).abs() < 1e-9);
    }

    #[test]
    fn tines_below_or_above_the_pockets_strike_the_face() {
        for fork_m in [0.0, 0.10] {
            let mut p = pallets(0.0, &[]);
            let (at, strikes) = engage(&mut p, 0.0, 0.0, fork_m);
            assert_eq!(
                strikes, 1,
                "fork at {fork_m}: one strike, however long it pushes"
            );
            // Stopped with the tips at the face.
            let tip = at.x + 1.35;
            assert!(tip - 5.0 <= STRIKE_DEPTH_M && tip - 5.0 > 0.04, "{at:?}");
            assert!(!p.load());
            // Backed off and tried again: a second strike.
            let back = carriage_at(3.5, 0.0, 0.0);
            drive(&mut p, at, back, fork_m, 50);
            let (_, again) = drive(&mut p, back, carriage_at(4.98, 0.0, 0.0), fork_m, 150);
            assert_eq!(again, 1);
        }
    }

    #[test]
    fn tines_off_the_pockets_laterally_strike_and_over_the_pallet_pass() {
        let mut p = pallets(0.0, &[]);
        assert_eq!(engage(&mut p, 0.14, 0.0, ENGAGE_M).1, 1);
        let mut p = pallets(0.0, &[]);
        assert_eq!(
            engage(&mut p, 0.0, 0.0, 0.2).1,
            0,
            "above the pallet's 0.144 m"
        );
        // A pallet on a rack level over the tines: they pass under it.
        let mut p = pallets(0.4, &[]);
        assert_eq!(engage(&mut p, 0.0, 0.0, 0.3).1, 0);
    }

    #[test]
    fn a_pallet_on_one_trucks_fork_follows_that_truck_only() {
        let mut p = pallets(0.0, &[]);
        let end = carriage_at(4.98, 0.0, 0.0);
        let start = Pose2::new(end.x - 1.5, end.y, 0.0);
        // Truck 1 engages; truck 0 stands far away and steps every time too.
        let far = Pose2::new(-20.0, 10.0, 0.0);
        for k in 1..=300 {
            let f = k as f64 / 300.0;
            let at = Pose2::new(start.x + f * (end.x - start.x), 0.0, 0.0);
            assert!(!p.step_truck(1, &at, ENGAGE_M).refused);
            p.step_truck(0, &far, 0.0);
        }
        assert!(p.items[0].engaged(), "truck 0's steps do not undo it");
        let n = 100;
        for k in 1..=n {
            let fork = ENGAGE_M + (0.15 - ENGAGE_M) * k as f64 / n as f64;
            p.step_truck(1, &end, fork);
            p.step_truck(0, &far, 0.0);
        }
        assert_eq!(p.items[0].carrier(), Some(1));
        assert!(p.load_of(1) && !p.load_of(0) && p.load());
        // Truck 0 moving does not move it; truck 1 moving does.
        p.step_truck(0, &Pose2::new(-15.0, 10.0, 1.0), 0.3);
        assert!((p.items[0].pose.x_m - 5.0).abs() < 1e-9);
        let moved = Pose2::new(8.0, 3.0, 0.7);
        p.step_truck(1, &moved, 0.15);
        let (fx, fy) = moved.to_world(0.37, 0.0);
        assert!((p.items[0].pose.x_m - fx).abs() < 1e-9 && (p.items[0].pose.y_m - fy).abs() < 1e-9);
        // Gone from its station for truck 0: its tines pass where it stood.
        let (from, to) = (carriage_at(3.0, 0.0, 0.0), carriage_at(4.98, 0.0, 0.0));
        for k in 1..=200 {
            let f = k as f64 / 200.0;
            let at = Pose2::new(from.x + f * (to.x - from.x), 0.0, 0.0);
            assert_eq!(p.step_truck(0, &at, 0.0), Outcome::default());
        }
    }
}
