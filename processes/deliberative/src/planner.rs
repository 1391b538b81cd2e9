//! Section 4.1: A* over the via-point graph of a map (the via points are
//! assigned by hand, as in the paper's Figure 5). Edge costs are Euclidean
//! lengths, the heuristic the straight-line distance to the goal (admissible),
//! so the path is the shortest through the graph. Edges that failed (the
//! sequencer's timeout in collision avoidance) are left out of a replan.
//! A point off the graph (a station's approach, where the vehicle stands)
//! joins it at the nearest point of the nearest edge ([`Graph::join`]), so a
//! station between two via points is entered from the aisle beside it.

use pathfinding::prelude::astar;
use shared::map::Map;
use std::collections::HashSet;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("unknown via point `{0}`")]
    UnknownViaPoint(String),
    #[error("no path from `{from}` to `{to}`{}", if *.excluded > 0 { format!(" without the {} failed edge(s)", .excluded) } else { String::new() })]
    NoPath {
        from: String,
        to: String,
        excluded: usize,
    },
}

/// A path through via points, with its length.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    pub via_points: Vec<String>,
    pub points: Vec<(f64, f64)>,
    pub length_m: f64,
}

/// Where a point off the graph joins it: the nearest point of the nearest
/// edge `a`-`b` (`a` itself when that is a via point's place).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Join {
    pub a: usize,
    pub b: usize,
    pub x: f64,
    pub y: f64,
}

impl Join {
    /// The join is a via point itself.
    pub fn node(&self) -> Option<usize> {
        (self.a == self.b).then_some(self.a)
    }
}

/// Closer than this to a via point, a join is that via point.
pub const AT_NODE_M: f64 = 0.5;

/// The via-point graph of a map.
#[derive(Debug, Clone)]
pub struct Graph {
    names: Vec<String>,
    xy: Vec<(f64, f64)>,
    adjacency: Vec<Vec<usize>>,
}

/// An undirected edge by index, smaller first.
pub(crate) fn key(a: usize, b: usize) -> (usize, usize) {
    (a.min(b), a.max(b))
}

impl Graph {
    pub fn from_map(map: &Map) -> Result<Self, PlanError> {
        let names: Vec<String> = map.via_points.iter().map(|v| v.name.clone()).collect();
        let xy = map.via_points.iter().map(|v| (v.x_m, v.y_m)).collect();
        let mut g = Self {
            adjacency: vec![Vec::new(); names.len()],
            names,
            xy,
        };
        for [a, b] in &map.edges {
            let (i, j) = (g.index(a)?, g.index(b)?);
            if !g.adjacency[i].contains(&j) {
                g.adjacency[i].push(j);
                g.adjacency[j].push(i);
            }
        }
        Ok(g)
    }

    /// Every edge, each once (smaller node first).
    pub fn edges(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.adjacency
            .iter()
            .enumerate()
            .flat_map(|(i, n)| n.iter().filter(move |&&j| i < j).map(move |&j| (i, j)))
    }

    /// The graph node of a via point (its index in the map's list).
    pub fn node(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// The name of a graph node.
    pub fn name(&self, node: usize) -> Option<&str> {
        self.names.get(node).map(String::as_str)
    }

    fn index(&self, name: &str) -> Result<usize, PlanError> {
        self.names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| PlanError::UnknownViaPoint(name.to_string()))
    }

    fn dist(&self, i: usize, j: usize) -> f64 {
        let (a, b) = (self.xy[i], self.xy[j]);
        (a.0 - b.0).hypot(a.1 - b.1)
    }

    /// The place of a graph node.
    pub fn xy(&self, node: usize) -> Option<(f64, f64)> {
        self.xy.get(node).copied()
    }

    /// The nearest point to (x, y) of the nearest edge; a via point without
    /// edges joins as itself. Within [`AT_NODE_M`] of an edge's end, the join
    /// is that via point. `None` for a graph without via points.
    pub fn join(&self, x: f64, y: f64) -> Option<Join> {
        let mut best: Option<(f64, Join)> = None;
        let mut offer = |d: f64, j: Join| {
            if best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, j));
            }
        };
        for (i, &(ax, ay)) in self.xy.iter().enumerate() {
            let at = |x, y| Join { a: i, b: i, x, y };
            offer((ax - x).hypot(ay - y), at(ax, ay));
            for &j in self.adjacency[i].iter().filter(|&&j| j > i) {
                let (bx, by) = self.xy[j];
                let (dx, dy) = (bx - ax, by - ay);
                let len2 = dx * dx + dy * dy;
                if len2 <= 0.0 {
                    continue;
                }
                let t = (((x - ax) * dx + (y - ay) * dy) / len2).clamp(0.0, 1.0);
                let (px, py) = (ax + t * dx, ay + t * dy);
                let len = len2.sqrt();
                let j = if t * len < AT_NODE_M {
                    at(ax, ay)
                } else if (1.0 - t) * len < AT_NODE_M {
                    Join {
                        a: j,
                        b: j,
                        x: bx,
                        y: by,
                    }
                } else {
                    Join {
                        a: i,
                        b: j,
                        x: px,
                        y: py,
                    }
                };
                // Snapping moves the join by < AT_NODE_M; rank by the edge's distance.
                offer((px - x).hypot(py - y), j);
            }
        }
        best.map(|(_, j)| j)
    }

    /// The via point nearest to (x, y).
    pub fn nearest(&self, x: f64, y: f64) -> Option<&str> {
        (0..self.names.len())
            .min_by(|&a, &b| {
                let da = (self.xy[a].0 - x).hypot(self.xy[a].1 - y);
                let db = (self.xy[b].0 - x).hypot(self.xy[b].1 - y);
                da.total_cmp(&db)
            })
            .map(|i| self.names[i].as_str())
    }

    /// The shortest path from `from` to `to`, leaving out `failed` edges.
    pub fn shortest(
        &self,
        from: &str,
        to: &str,
        failed: &[(String, String)],
    ) -> Result<Path, PlanError> {
        let (s, g) = (self.index(from)?, self.index(to)?);
        let mut excluded = HashSet::new();
        for (a, b) in failed {
            excluded.insert(key(self.index(a)?, self.index(b)?));
        }
        // Costs in integer micrometres: A* needs an Ord cost; 1 um is far below
        // any map's precision and 2^63 um is far above any warehouse.
        let um = |d: f64| (d * 1e6).round() as u64;
        let result = astar(
            &s,
            |&i| {
                self.adjacency[i]
                    .iter()
                    .filter(|&&j| !excluded.contains(&key(i, j)))
                    .map(|&j| (j, um(self.dist(i, j))))
                    .collect::<Vec<_>>()
            },
            // The straight line never overestimates; rounded down to stay admissible.
            |&i| (self.dist(i, g) * 1e6).floor() as u64,
            |&i| i == g,
        );
        let Some((nodes, _)) = result else {
            return Err(PlanError::NoPath {
                from: from.to_string(),
                to: to.to_string(),
                excluded: excluded.len(),
            });
        };
        let length_m = nodes.windows(2).map(|w| self.dist(w[0], w[1])).sum();
        Ok(Path {
            via_points: nodes.iter().map(|&i| self.names[i].clone()).collect(),
            points: nodes.iter().map(|&i| self.xy[i]).collect(),
            length_m,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::config::Source;
    use std::path::Path as FsPath;

    /// A square a-b-c-d with a long detour e, and an island f.
    ///
    /// ```text
    ///   d(0,10) ---- c(10,10)
    ///     |            |
    ///   a(0,0) ----- b(10,0)             f(50,50)
    ///     \               \
    ///      \______________ e(20,-5)
    /// ```
    fn graph() -> Graph {
        let text = r#"
name = "t"
start = { name = "s", x_m = 0.0, y_m = 0.0, theta_rad = 0.0 }
via_points = [
  { name = "a", x_m = 0.0, y_m = 0.0 }, { name = "b", x_m = 10.0, y_m = 0.0 },
  { name = "c", x_m = 10.0, y_m = 10.0 }, { name = "d", x_m = 0.0, y_m = 10.0 },
  { name = "e", x_m = 20.0, y_m = -5.0 }, { name = "f", x_m = 50.0, y_m = 50.0 },
]
edges = [["a", "b"], ["b", "c"], ["c", "d"], ["d", "a"], ["b", "e"], ["a", "e"]]
"#;
        let map: Map = Source::from_text(FsPath::new("t.toml"), text)
            .parse(&[])
            .unwrap();
        Graph::from_map(&map).unwrap()
    }

    #[test]
    fn shortest_path_on_a_known_graph() {
        let g = graph();
        let p = g.shortest("a", "c", &[]).unwrap();
        assert_eq!(p.length_m, 20.0);
        assert!(
            p.via_points == ["a", "b", "c"] || p.via_points == ["a", "d", "c"],
            "{:?}",
            p.via_points
        );
        // d-a-e 30.62 m beats d-c-b-e 31.18 m.
        let p = g.shortest("d", "e", &[]).unwrap();
        assert_eq!(p.via_points, ["d", "a", "e"]);
        assert!((p.length_m - (10.0 + 425f64.sqrt())).abs() < 1e-9);
        assert_eq!(g.shortest("a", "a", &[]).unwrap().via_points, ["a"]);
    }

    #[test]
    fn no_path_and_unknown_points_are_errors() {
        let g = graph();
        assert!(matches!(
            g.shortest("a", "f", &[]),
            Err(PlanError::NoPath { .. })
        ));
        assert_eq!(
            g.shortest("a", "zz", &[]),
            Err(PlanError::UnknownViaPoint("zz".into()))
        );
    }

    #[test]
    fn a_replan_leaves_out_the_failed_edge() {
        let g = graph();
        let failed = vec![("a".to_string(), "b".to_string())];
        let p = g.shortest("a", "c", &failed).unwrap();
        assert_eq!(p.via_points, ["a", "d", "c"]);
        // Either direction names the same edge: a-d-c-b (30 m) beats a-e-b (31.8 m).
        let p = g.shortest("a", "b", &[("b".into(), "a".into())]).unwrap();
        assert_eq!(p.via_points, ["a", "d", "c", "b"]);
        assert!((p.length_m - 30.0).abs() < 1e-9);
        let p = g
            .shortest(
                "a",
                "b",
                &[("b".into(), "a".into()), ("c".into(), "b".into())],
            )
            .unwrap();
        assert_eq!(p.via_points, ["a", "e", "b"]);
        let all = vec![
            ("a".into(), "b".into()),
            ("a".into(), "e".into()),
            ("a".into(), "d".into()),
        ];
        let e = g.shortest("a", "c", &all).unwrap_err();
        assert!(
            e.to_string().contains("without the 3 failed edge(s)"),
            "{e}"
        );
    }

    #[test]
    fn the_warehouse_map_plans() {
        let map = Map::load(
            &FsPath::new(env!("CARGO_MANIFEST_DIR")).join("../../config/maps/warehouse.toml"),
        )
        .unwrap();
        let g = Graph::from_map(&map).unwrap();
        let p = g.shortest("v1", "v4", &[]).unwrap();
        assert_eq!(p.via_points, ["v1", "v2", "v3", "v4"]);
        assert_eq!(g.nearest(3.0, 3.0), Some("v1"));
    }
}
