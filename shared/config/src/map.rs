//! config/maps/*.toml: the world the vehicle works in. Walls and racks are
//! polygons, static obstacles disks, moving obstacles follow scripted waypoints;
//! via points and edges form the planner's graph; stations hold pallets.

use crate::{ConfigError, Source};
use serde::Deserialize;
use std::collections::HashSet;
use std::path::Path;

/// Farthest a map coordinate may be from the origin, m: a warehouse is far
/// smaller, and every distance computed from these stays finite.
pub const MAX_COORD_M: f64 = 10_000.0;

/// The AprilTag family on the pallets (tag36h11) has this many ids.
pub const TAG36H11_IDS: u32 = 587;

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
    /// Where it stands off its station: `[x_m, y_m, theta_rad]` in the world
    /// frame (a pallet left by a person; the camera measures where it is).
    #[serde(default)]
    pub offset: [f64; 3],
}

/// Farthest a pallet may stand off its station, m and rad: beyond it the
/// camera at the approach pose would not have it in view.
pub const MAX_OFFSET_M: f64 = 0.3;
pub const MAX_OFFSET_RAD: f64 = 0.2;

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

    /// Coordinates finite and within [`MAX_COORD_M`], radii and heights
    /// physical, names unique, and every reference (an edge's via points, a
    /// pallet's station) to something the map declares. An error names the
    /// entry (`via_points[3].x_m`) and the line of its name.
    pub fn validate(&self, src: &Source) -> Result<(), ConfigError> {
        use crate::Bounds::{self, *};
        let coord = Within(-MAX_COORD_M, MAX_COORD_M);
        let bad = |array: &str, i: usize, name: &str, field: &str, why: String| {
            let needle = if name.is_empty() {
                String::from("\u{0}")
            } else {
                format!("\"{name}\"")
            };
            let key = match (array, field) {
                ("start", _) => format!("start.{field}"),
                (_, "") => format!("{array}[{i}]"),
                _ => format!("{array}[{i}].{field}"),
            };
            Err(src.invalid_near(array, &needle, &key, why))
        };
        let num = |v: f64, b: Bounds| b.contains(v);
        let point_ok = |p: &[f64; 2]| num(p[0], coord) && num(p[1], coord);
        let within = format!("must be numbers within +-{MAX_COORD_M} m");
        let station_ok = |s: &Station, array: &str, i: usize| -> Result<(), ConfigError> {
            if !(num(s.x_m, coord) && num(s.y_m, coord)) {
                return bad(array, i, &s.name, "x_m", format!("coordinates {within}"));
            }
            if !num(
                s.theta_rad,
                Within(-std::f64::consts::TAU, std::f64::consts::TAU),
            ) {
                return bad(
                    array,
                    i,
                    &s.name,
                    "theta_rad",
                    "must be a number in [-2 pi, 2 pi]".into(),
                );
            }
            if !num(s.z_m, NonNegative(65.0)) {
                return bad(
                    array,
                    i,
                    &s.name,
                    "z_m",
                    "must be a height in [0, 65] m".into(),
                );
            }
            if s.approach_m.is_some_and(|a| !num(a, Positive(50.0))) {
                return bad(
                    array,
                    i,
                    &s.name,
                    "approach_m",
                    "must be a distance in (0, 50] m".into(),
                );
            }
            Ok(())
        };
        if self.start.name.is_empty() {
            return Err(src.invalid("start", "the start needs a name"));
        }
        station_ok(&self.start, "start", 0)?;
        for (array, polygons) in [("walls", &self.walls), ("racks", &self.racks)] {
            for (i, p) in polygons.iter().enumerate() {
                if p.points.len() < 2 {
                    return bad(
                        array,
                        i,
                        &p.name,
                        "points",
                        "needs two points or more".into(),
                    );
                }
                if !p.points.iter().all(point_ok) {
                    return bad(array, i, &p.name, "points", format!("coordinates {within}"));
                }
            }
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            if !(num(o.x_m, coord) && num(o.y_m, coord)) {
                return bad("obstacles", i, "", "x_m", format!("coordinates {within}"));
            }
            if !num(o.r_m, Positive(1000.0)) {
                return bad(
                    "obstacles",
                    i,
                    "",
                    "r_m",
                    "must be a radius in (0, 1000] m".into(),
                );
            }
        }
        for (i, m) in self.moving.iter().enumerate() {
            if !num(m.r_m, Positive(1000.0)) {
                return bad(
                    "moving",
                    i,
                    &m.name,
                    "r_m",
                    "must be a radius in (0, 1000] m".into(),
                );
            }
            let times = NonNegative(1e9);
            if m.waypoints.is_empty()
                || !m
                    .waypoints
                    .iter()
                    .all(|w| point_ok(&[w[0], w[1]]) && num(w[2], times))
            {
                return bad(
                    "moving",
                    i,
                    &m.name,
                    "waypoints",
                    format!("needs [x_m, y_m, t_s] points: coordinates {within}, times in {times}"),
                );
            }
            if m.waypoints.windows(2).any(|w| w[1][2] < w[0][2]) {
                return bad(
                    "moving",
                    i,
                    &m.name,
                    "waypoints",
                    "times must not decrease".into(),
                );
            }
        }
        let mut names = HashSet::new();
        for (i, v) in self.via_points.iter().enumerate() {
            if v.name.is_empty() || !names.insert(v.name.as_str()) {
                return bad(
                    "via_points",
                    i,
                    &v.name,
                    "name",
                    "via point names must be unique and not empty".into(),
                );
            }
            if !(num(v.x_m, coord) && num(v.y_m, coord)) {
                return bad(
                    "via_points",
                    i,
                    &v.name,
                    "x_m",
                    format!("coordinates {within}"),
                );
            }
        }
        for (i, [a, b]) in self.edges.iter().enumerate() {
            for n in [a, b] {
                if !names.contains(n.as_str()) {
                    return bad(
                        "edges",
                        i,
                        n,
                        "",
                        format!("edge names unknown via point `{n}`"),
                    );
                }
            }
            if a == b {
                return bad("edges", i, a, "", format!("an edge from `{a}` to itself"));
            }
        }
        let mut stations = HashSet::new();
        for (i, st) in self.stations.iter().enumerate() {
            if st.name.is_empty() || !stations.insert(st.name.as_str()) {
                return bad(
                    "stations",
                    i,
                    &st.name,
                    "name",
                    "station names must be unique and not empty".into(),
                );
            }
            station_ok(st, "stations", i)?;
        }
        for (i, r) in self.reflectors.iter().enumerate() {
            if !point_ok(r) {
                return bad("reflectors", i, "", "", format!("coordinates {within}"));
            }
        }
        if self.pallets.len() > contracts::msg::MAX_PALLETS {
            return bad(
                "pallets",
                contracts::msg::MAX_PALLETS,
                &self.pallets[contracts::msg::MAX_PALLETS].name,
                "",
                format!(
                    "a map holds at most {} pallets",
                    contracts::msg::MAX_PALLETS
                ),
            );
        }
        let (mut pallets, mut taken) = (HashSet::new(), HashSet::new());
        for (i, p) in self.pallets.iter().enumerate() {
            if p.name.is_empty() || !pallets.insert(p.name.as_str()) {
                return bad(
                    "pallets",
                    i,
                    &p.name,
                    "name",
                    "pallet names must be unique and not empty".into(),
                );
            }
            if self.station(&p.station).is_none() {
                return bad(
                    "pallets",
                    i,
                    &p.name,
                    "station",
                    format!(
                        "pallet `{}` stands on unknown station `{}`",
                        p.name, p.station
                    ),
                );
            }
            if !taken.insert(p.station.as_str()) {
                return bad(
                    "pallets",
                    i,
                    &p.name,
                    "station",
                    format!("station `{}` holds two pallets", p.station),
                );
            }
            let [dx, dy, dth] = p.offset;
            if !(num(dx, Within(-MAX_OFFSET_M, MAX_OFFSET_M))
                && num(dy, Within(-MAX_OFFSET_M, MAX_OFFSET_M))
                && num(dth, Within(-MAX_OFFSET_RAD, MAX_OFFSET_RAD)))
            {
                return bad(
                    "pallets",
                    i,
                    &p.name,
                    "offset",
                    format!(
                        "must be [x_m, y_m, theta_rad] within +-{MAX_OFFSET_M} m and +-{MAX_OFFSET_RAD} rad"
                    ),
                );
            }
            if p.tag_id >= TAG36H11_IDS {
                return bad(
                    "pallets",
                    i,
                    &p.name,
                    "tag_id",
                    format!("tag36h11 has ids 0..{TAG36H11_IDS}"),
                );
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

    fn refused(text: &str) -> String {
        let src = Source::from_text(Path::new("t.toml"), text);
        let map: Map = src.parse(&[]).unwrap();
        map.validate(&src).unwrap_err().to_string()
    }

    /// Hole 9 (issue 11), map coordinates of `inf`. Before: the map loaded,
    /// and planning over it panicked in the A* search (`attempt to add with
    /// overflow`: the edge cost of an infinite length saturates a u64, and
    /// adding the heuristic overflows). After: refused, naming the entry and
    /// the line of its name.
    #[test]
    fn infinite_or_nan_coordinates_are_refused_with_entry_and_line() {
        let e = refused(&MAP.replace(r#"name = "b", x_m = 5.0"#, r#"name = "b", x_m = inf"#));
        assert_eq!(
            e,
            "t.toml:5: key `via_points[1].x_m`: coordinates must be numbers within +-10000 m"
        );
        let e = refused(&MAP.replace("[10.0, 5.0]", "[nan, 5.0]"));
        assert!(e.starts_with("t.toml:4: key `walls[0].points`"), "{e}");
        let e = refused(&MAP.replace("r_m = 0.3", "r_m = -inf"));
        assert!(e.contains("key `moving[0].r_m`"), "{e}");
        let e = refused(&MAP.replace("[2.0, 0.0, 3.0]", "[2.0, 0.0, nan]"));
        assert!(e.contains("key `moving[0].waypoints`"), "{e}");
        let e = refused(&MAP.replace("theta_rad = 0.0", "theta_rad = inf"));
        assert!(e.starts_with("t.toml:3: key `start.theta_rad`"), "{e}");
    }

    #[test]
    fn references_and_names_must_hold() {
        let with = |extra: &str| format!("{MAP}{extra}");
        let e = refused(&with(
            "stations = [{ name = \"s\", x_m = 1.0, y_m = 1.0, theta_rad = 0.0 }]\npallets = [{ name = \"P\", station = \"nope\", tag_id = 1 }]\n",
        ));
        assert!(
            e.contains("pallets[0].station") && e.contains("`nope`"),
            "{e}"
        );
        let e = refused(&with(
            "stations = [{ name = \"s\", x_m = 1.0, y_m = 1.0, theta_rad = 0.0 }]\npallets = [{ name = \"P\", station = \"s\", tag_id = 9999 }]\n",
        ));
        assert!(e.contains("pallets[0].tag_id"), "{e}");
        let e = refused(&with(
            "stations = [{ name = \"s\", x_m = 1.0, y_m = 1.0, theta_rad = 0.0 }]\npallets = [{ name = \"P\", station = \"s\", tag_id = 1, offset = [0.5, 0.0, 0.0] }]\n",
        ));
        assert!(e.contains("pallets[0].offset"), "{e}");
        let e = refused(&MAP.replace(r#"name = "b""#, r#"name = "a""#));
        assert!(e.contains("via_points[1].name"), "{e}");
        let e = refused(&MAP.replace(r#"["a", "b"]"#, r#"["a", "a"]"#));
        assert!(e.contains("to itself"), "{e}");
    }

    #[test]
    fn the_shipped_map_loads() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        Map::load(&root.join("config/maps/warehouse.toml")).unwrap();
        let m = Map::load(&root.join("config/maps/crossdock.toml")).unwrap();
        let tags: HashSet<u32> = m.pallets.iter().map(|p| p.tag_id).collect();
        assert_eq!(tags.len(), 2, "two pallets with their own tags");
        assert!(m.pallets.iter().any(|p| p.offset != [0.0; 3]));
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
