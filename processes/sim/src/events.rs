//! A mission's scripted events (config/missions/*.toml `[[event]]`) as the
//! simulator plays them: an obstacle or a wall appears, the e-stop is pressed.
//! Pure: the physics loop steps it with the simulated time and the vehicle's
//! true pose, and applies the changes it returns to the world and the e-stop.
//!
//! Nothing appears on top of the vehicle: an obstacle or wall whose trigger
//! fires while it would lie within [`CLEARANCE_M`] of the vehicle outline is
//! held back, and appears as soon as the vehicle is that far from it (its
//! trigger need not hold any more: a `near` event has fired once the vehicle
//! came near). Put there, a body in contact could never move out again: the
//! sim refuses every move that touches. This applies to every trigger, not
//! only `near`: an `at_s` obstacle can land on the vehicle just as well.

use crate::world::Outline;
use shared::config::{EventKind, EventSpec};
use shared::geometry::Pose2;
use std::fmt;

/// The least distance between the vehicle outline and something appearing.
pub const CLEARANCE_M: f64 = 0.3;

/// One change to apply, by the event's index.
#[derive(Debug, Clone, PartialEq)]
pub struct Change {
    pub id: usize,
    pub name: String,
    pub what: What,
}

#[derive(Debug, Clone, PartialEq)]
pub enum What {
    /// A disk (x, y, r) appears, for `for_s` or for ever.
    Obstacle((f64, f64, f64), Option<f64>),
    /// Wall segments appear, for `for_s` or for ever.
    Walls(Vec<[f64; 4]>, Option<f64>),
    /// The obstacle or wall of the event goes.
    Gone(EventKind),
    /// The e-stop is pressed for so many seconds.
    EstopPressed(f64),
    EstopReleased,
    /// The trigger fired but the thing would appear on the vehicle: later.
    Held,
}

impl fmt::Display for Change {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let lasting = |d: &Option<f64>| match d {
            Some(s) => format!(" for {s} s"),
            None => String::new(),
        };
        write!(f, "event `{}`: ", self.name)?;
        match &self.what {
            What::Obstacle((x, y, r), d) => write!(
                f,
                "obstacle appears at ({x:.2}, {y:.2}) r {r:.2} m{}",
                lasting(d)
            ),
            What::Walls(s, d) => {
                let (a, b) = (s[0], s[s.len() - 1]);
                write!(
                    f,
                    "wall appears from ({:.2}, {:.2}) to ({:.2}, {:.2}), {} segment(s){}",
                    a[0],
                    a[1],
                    b[2],
                    b[3],
                    s.len(),
                    lasting(d)
                )
            }
            What::Gone(EventKind::Wall) => write!(f, "wall is gone"),
            What::Gone(_) => write!(f, "obstacle is gone"),
            What::EstopPressed(d) => write!(f, "e-stop pressed for {d} s"),
            What::EstopReleased => write!(f, "e-stop released"),
            What::Held => write!(
                f,
                "held back: it would appear within {CLEARANCE_M} m of the vehicle"
            ),
        }
    }
}

/// The events of a mission and how far they have played.
#[derive(Debug, Clone, Default)]
pub struct Events {
    specs: Vec<EventSpec>,
    /// Not fired yet (only these are checked each step).
    waiting: Vec<usize>,
    /// Triggered, by index: held back until clear of the vehicle.
    armed: Vec<bool>,
    /// Fired and lasting: (index, sim time it ends).
    running: Vec<(usize, f64)>,
    /// E-stop events holding the button now.
    estops: usize,
}

impl Events {
    pub fn new(specs: Vec<EventSpec>) -> Self {
        Self {
            waiting: (0..specs.len()).collect(),
            armed: vec![false; specs.len()],
            running: Vec::new(),
            estops: 0,
            specs,
        }
    }

    /// Some event holds the e-stop pressed.
    pub fn estop(&self) -> bool {
        self.estops > 0
    }

    /// Time `t_s` with the vehicle (outline) at `vehicle`: what fires and what ends.
    pub fn step(&mut self, t_s: f64, vehicle: &Pose2, outline: &Outline) -> Vec<Change> {
        let mut out = Vec::new();
        if self.waiting.is_empty() && self.running.is_empty() {
            return out;
        }
        let mut k = 0;
        while k < self.running.len() {
            let (i, end) = self.running[k];
            if t_s < end {
                k += 1;
                continue;
            }
            self.running.swap_remove(k);
            let what = match self.specs[i].kind {
                EventKind::Estop => {
                    self.estops -= 1;
                    What::EstopReleased
                }
                kind => What::Gone(kind),
            };
            out.push(self.change(i, what));
        }
        let mut k = 0;
        while k < self.waiting.len() {
            let i = self.waiting[k];
            let e = &self.specs[i];
            let newly = !self.armed[i] && e.triggered(t_s, vehicle.x, vehicle.y);
            self.armed[i] |= newly;
            if !self.armed[i] {
                k += 1;
                continue;
            }
            let what = match e.kind {
                EventKind::Obstacle => What::Obstacle((e.x_m, e.y_m, e.r_m), e.for_s),
                EventKind::Wall => What::Walls(polyline(&e.points), e.for_s),
                EventKind::Estop => What::EstopPressed(e.for_s.unwrap_or(f64::INFINITY)),
            };
            if on_vehicle(&what, vehicle, outline) {
                if newly {
                    out.push(self.change(i, What::Held));
                }
                k += 1;
                continue;
            }
            self.waiting.swap_remove(k);
            if e.kind == EventKind::Estop {
                self.estops += 1;
            }
            if let Some(d) = e.for_s {
                self.running.push((i, t_s + d));
            }
            out.push(self.change(i, what));
        }
        out
    }

    fn change(&self, id: usize, what: What) -> Change {
        let name = &self.specs[id].name;
        Change {
            id,
            name: if name.is_empty() {
                format!("#{id}")
            } else {
                name.clone()
            },
            what,
        }
    }
}

/// A polyline's segments (open: its last point does not join its first).
fn polyline(points: &[[f64; 2]]) -> Vec<[f64; 4]> {
    points
        .windows(2)
        .map(|w| [w[0][0], w[0][1], w[1][0], w[1][1]])
        .collect()
}

fn on_vehicle(what: &What, vehicle: &Pose2, outline: &Outline) -> bool {
    match what {
        What::Obstacle(d, _) => outline.distance_to_disk(vehicle, *d) < CLEARANCE_M,
        What::Walls(s, _) => s
            .iter()
            .any(|s| outline.distance_to_segment(vehicle, s) < CLEARANCE_M),
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BODY: Outline = Outline {
        front_m: 0.35,
        rear_m: 1.55,
        half_width_m: 0.5,
    };

    fn spec(kind: EventKind) -> EventSpec {
        EventSpec {
            name: "e".into(),
            ..EventSpec::of(kind)
        }
    }

    const HOME: Pose2 = Pose2::new(0.0, 0.0, 0.0);

    #[test]
    fn an_obstacle_appears_at_its_time_and_goes_after_its_duration() {
        let mut ev = Events::new(vec![EventSpec {
            at_s: Some(2.0),
            x_m: 5.0,
            r_m: 0.4,
            for_s: Some(3.0),
            ..spec(EventKind::Obstacle)
        }]);
        assert!(ev.step(1.99, &HOME, &BODY).is_empty());
        let c = ev.step(2.0, &HOME, &BODY);
        assert_eq!(c[0].what, What::Obstacle((5.0, 0.0, 0.4), Some(3.0)));
        assert_eq!(
            c[0].to_string(),
            "event `e`: obstacle appears at (5.00, 0.00) r 0.40 m for 3 s"
        );
        assert!(ev.step(4.9, &HOME, &BODY).is_empty());
        assert_eq!(
            ev.step(5.0, &HOME, &BODY)[0].what,
            What::Gone(EventKind::Obstacle)
        );
        assert!(ev.step(9.0, &HOME, &BODY).is_empty());
    }

    #[test]
    fn a_wall_appears_as_its_polyline() {
        let mut ev = Events::new(vec![EventSpec {
            points: vec![[4.0, -1.0], [4.0, 1.0], [5.0, 1.0]],
            ..spec(EventKind::Wall)
        }]);
        let c = ev.step(0.0, &HOME, &BODY);
        let segments = vec![[4.0, -1.0, 4.0, 1.0], [4.0, 1.0, 5.0, 1.0]];
        assert_eq!(c[0].what, What::Walls(segments, None));
    }

    #[test]
    fn an_estop_is_held_for_its_duration_overlaps_included() {
        let press = |at, d| EventSpec {
            at_s: Some(at),
            for_s: Some(d),
            ..spec(EventKind::Estop)
        };
        let mut ev = Events::new(vec![press(1.0, 2.0), press(2.0, 2.0)]);
        ev.step(1.0, &HOME, &BODY);
        assert!(ev.estop());
        ev.step(2.0, &HOME, &BODY);
        ev.step(3.0, &HOME, &BODY);
        assert!(ev.estop(), "the second still holds it");
        ev.step(4.0, &HOME, &BODY);
        assert!(!ev.estop());
    }

    #[test]
    fn a_near_obstacle_waits_until_the_vehicle_is_clear_of_it() {
        let mut ev = Events::new(vec![EventSpec {
            near: Some([0.0, 0.0, 0.1]),
            x_m: 0.8,
            r_m: 0.3,
            ..spec(EventKind::Obstacle)
        }]);
        // 0.8 - 0.35 - 0.3 = 0.15 m from the front: held back.
        let c = ev.step(0.0, &HOME, &BODY);
        assert_eq!(c[0].what, What::Held);
        assert!(ev.step(0.1, &HOME, &BODY).is_empty(), "reported once");
        // Backed off 0.2 m: 0.35 m clear. Out of `near` by then: it has fired.
        let c = ev.step(0.2, &Pose2::new(-0.2, 0.0, 0.0), &BODY);
        assert_eq!(c[0].what, What::Obstacle((0.8, 0.0, 0.3), None));
    }
}
