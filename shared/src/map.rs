//! config/maps/*.toml: the world the vehicle works in. Walls and racks are
//! polygons, static obstacles disks, moving obstacles follow scripted waypoints;
//! via points and edges form the planner's graph; stations hold pallets.

use crate::config::{ConfigError, Source};
use serde::Deserialize;
use std::collections::HashSet;
use std::path::Path;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Map {
    pub name: String,
    pub start: Station,
    #[serde(default)]
    pub walls: Vec<Polygon>,
    #[serde(default)]
    pub racks: Vec<Polygon>,
    #[serde(default)]
    pub obstacles: Vec<Disk>,
    #[serde(default)]
    pub moving: Vec<MovingObstacle>,
    #[serde(default)]
    pub via_points: Vec<ViaPoint>,
    #[serde(default)]
    pub edges: Vec<[String; 2]>,
    #[serde(default)]
    pub stations: Vec<Station>,
    /// NAV200 reflectors (position only; the emulator counts those in range).
    #[serde(default)]
    pub reflectors: Vec<[f64; 2]>,
    /// Pallets and where they stand at the start.
    #[serde(default)]
    pub pallets: Vec<PalletSpec>,
}

/// A pallet on a station, carrying an AprilTag (tag36h11) on its face.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PalletSpec {
    pub name: String,
    pub station: String,
    pub tag_id: u32,
}

/// A closed polygon (walls are its edges).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Polygon {
    pub name: String,
    pub points: Vec<[f64; 2]>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disk {
    pub x_m: f64,
    pub y_m: f64,
    pub r_m: f64,
}

/// A disk moving through timed waypoints `[x_m, y_m, t_s]` (linear in between,
/// resting at the first before and at the last after).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MovingObstacle {
    pub name: String,
    pub r_m: f64,
    pub waypoints: Vec<[f64; 3]>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViaPoint {
    pub name: String,
    pub x_m: f64,
    pub y_m: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Station {
    pub name: String,
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    #[serde(default)]
    pub z_m: f64,
    /// Fork carriage to the face at the approach pose (else mission.approach_m).
    #[serde(default)]
    pub approach_m: Option<f64>,
}

impl MovingObstacle {
    /// Position at time `t_s`.
    pub fn at(&self, t_s: f64) -> (f64, f64) {
        let w = &self.waypoints;
        match w.len() {
            0 => (f64::NAN, f64::NAN),
            _ if t_s <= w[0][2] => (w[0][0], w[0][1]),
            _ => {
                for pair in w.windows(2) {
                    let (a, b) = (pair[0], pair[1]);
                    if t_s <= b[2] {
                        let f = if b[2] > a[2] {
                            (t_s - a[2]) / (b[2] - a[2])
                        } else {
                            1.0
                        };
                        return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]));
                    }
                }
                let last = w[w.len() - 1];
                (last[0], last[1])
            }
        }
    }
}

impl Map {
    pub fn load(file: &Path) -> Result<Self, ConfigError> {
        let src = Source::read(file)?;
        let map: Map = src.parse(&[])?;
        map.validate(&src)?;
        Ok(map)
    }

    pub fn validate(&self, src: &Source) -> Result<(), ConfigError> {
        for p in self.walls.iter().chain(&self.racks) {
            if p.points.len() < 2 {
                return Err(src.invalid(
                    "points",
                    format!("polygon `{}` needs two points or more", p.name),
                ));
            }
        }
        for m in &self.moving {
            if m.waypoints.is_empty() || m.waypoints.windows(2).any(|w| w[1][2] < w[0][2]) {
                return Err(src.invalid(
                    "waypoints",
                    format!("`{}`: times must not decrease", m.name),
                ));
            }
        }
        let names: HashSet<&str> = self.via_points.iter().map(|v| v.name.as_str()).collect();
        if names.len() != self.via_points.len() {
            return Err(src.invalid("via_points", "via point names must be unique"));
        }
        for [a, b] in &self.edges {
            for n in [a, b] {
                if !names.contains(n.as_str()) {
                    return Err(src.invalid("edges", format!("edge names unknown via point `{n}`")));
                }
            }
        }
        for p in &self.pallets {
            if self.station(&p.station).is_none() {
                return Err(src.invalid(
                    "pallets",
                    format!(
                        "pallet `{}` stands on unknown station `{}`",
                        p.name, p.station
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Every wall and rack edge as a segment `[x0, y0, x1, y1]`.
    pub fn segments(&self) -> Vec<[f64; 4]> {
        let mut out = Vec::new();
        for p in self.walls.iter().chain(&self.racks) {
            let n = p.points.len();
            for i in 0..n {
                let a = p.points[i];
                let b = p.points[(i + 1) % n];
                if n == 2 && i == 1 {
                    break;
                }
                out.push([a[0], a[1], b[0], b[1]]);
            }
        }
        out
    }

    pub fn station(&self, name: &str) -> Option<&Station> {
        self.stations.iter().find(|s| s.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MAP: &str = r#"
name = "t"
start = { name = "start", x_m = 1.0, y_m = 1.0, theta_rad = 0.0 }
walls = [{ name = "box", points = [[0.0, 0.0], [10.0, 0.0], [10.0, 5.0], [0.0, 5.0]] }]
via_points = [{ name = "a", x_m = 1.0, y_m = 1.0 }, { name = "b", x_m = 5.0, y_m = 1.0 }]
edges = [["a", "b"]]
moving = [{ name = "m", r_m = 0.3, waypoints = [[0.0, 0.0, 1.0], [2.0, 0.0, 3.0]] }]
"#;

    #[test]
    fn loads_and_builds_segments() {
        let src = Source::from_text(Path::new("t.toml"), MAP);
        let map: Map = src.parse(&[]).unwrap();
        map.validate(&src).unwrap();
        assert_eq!(map.segments().len(), 4);
        assert_eq!(map.moving[0].at(0.0), (0.0, 0.0));
        assert_eq!(map.moving[0].at(2.0), (1.0, 0.0));
        assert_eq!(map.moving[0].at(9.0), (2.0, 0.0));
    }

    #[test]
    fn unknown_edge_is_refused_with_key() {
        let text = MAP.replace(r#"["a", "b"]"#, r#"["a", "zz"]"#);
        let src = Source::from_text(Path::new("t.toml"), &text);
        let map: Map = src.parse(&[]).unwrap();
        let e = map.validate(&src).unwrap_err().to_string();
        assert!(e.contains("edges") && e.contains("zz"), "{e}");
    }
}
