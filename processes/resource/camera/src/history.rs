//! A short history of stamped values (vehicle poses, fork heights) to look a
//! value up at a frame's stamp. Values are interpolated between the two
//! samples around the stamp, never extrapolated: a frame newer than the newest
//! sample waits for the next one.

use shared::geometry::{Pose2, wrap};
use std::collections::VecDeque;

/// A value that can be interpolated (angles wrap).
pub trait Interpolate: Copy {
    fn lerp(&self, other: &Self, f: f64) -> Self;
}

impl Interpolate for Pose2 {
    fn lerp(&self, o: &Self, f: f64) -> Self {
        Pose2::new(
            self.x + f * (o.x - self.x),
            self.y + f * (o.y - self.y),
            wrap(self.theta + f * wrap(o.theta - self.theta)),
        )
    }
}

impl Interpolate for f64 {
    fn lerp(&self, o: &Self, f: f64) -> Self {
        self + f * (o - self)
    }
}

/// The outcome of a look-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lookup<T> {
    Found(T),
    /// The stamp is newer than the newest sample: ask again later.
    Pending,
    /// Older than the history, in a gap wider than allowed, or in an invalid stretch.
    Missing,
}

/// Stamped samples in stamp order; `None` marks a stretch without a valid value.
pub struct History<T> {
    samples: VecDeque<(u64, Option<T>)>,
    capacity: usize,
    max_gap_ns: u64,
}

impl<T: Interpolate> History<T> {
    pub fn new(capacity: usize, max_gap_ns: u64) -> Self {
        Self {
            samples: VecDeque::with_capacity(capacity),
            capacity: capacity.max(2),
            max_gap_ns,
        }
    }

    /// Add a sample (out-of-order ones are dropped).
    pub fn push(&mut self, stamp_ns: u64, value: Option<T>) {
        if self.samples.back().is_some_and(|(s, _)| *s >= stamp_ns) {
            return;
        }
        if self.samples.len() == self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back((stamp_ns, value));
    }

    pub fn newest_stamp(&self) -> Option<u64> {
        self.samples.back().map(|(s, _)| *s)
    }

    pub fn at(&self, stamp_ns: u64) -> Lookup<T> {
        let Some(&(newest, _)) = self.samples.back() else {
            return Lookup::Pending;
        };
        if stamp_ns > newest {
            return Lookup::Pending;
        }
        let i = self.samples.partition_point(|(s, _)| *s < stamp_ns);
        let (s1, v1) = self.samples[i];
        if s1 == stamp_ns {
            return v1.map_or(Lookup::Missing, Lookup::Found);
        }
        if i == 0 {
            return Lookup::Missing;
        }
        let (s0, v0) = self.samples[i - 1];
        match (v0, v1) {
            (Some(a), Some(b)) if s1 - s0 <= self.max_gap_ns => {
                Lookup::Found(a.lerp(&b, (stamp_ns - s0) as f64 / (s1 - s0) as f64))
            }
            _ => Lookup::Missing,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_inside_waits_past_the_end_and_refuses_gaps() {
        let mut h = History::new(8, 200);
        h.push(100, Some(Pose2::new(0.0, 0.0, 3.1)));
        h.push(200, Some(Pose2::new(1.0, 2.0, -3.1)));
        h.push(250, None);
        h.push(600, Some(Pose2::new(5.0, 5.0, 0.0)));
        let Lookup::Found(p) = h.at(150) else {
            panic!()
        };
        assert!((p.x - 0.5).abs() < 1e-12 && (p.y - 1.0).abs() < 1e-12);
        assert!(p.theta.abs() > 3.1, "interpolates across +-pi: {}", p.theta);
        assert_eq!(h.at(220), Lookup::Missing, "next to an invalid fix");
        assert_eq!(h.at(400), Lookup::Missing, "inside a gap");
        assert_eq!(h.at(50), Lookup::Missing, "older than the history");
        assert_eq!(h.at(700), Lookup::Pending);
        assert_eq!(h.at(600), Lookup::Found(Pose2::new(5.0, 5.0, 0.0)));
    }
}
