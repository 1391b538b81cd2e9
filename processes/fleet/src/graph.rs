//! The fleet's roadmap: the map's via points as nodes and its edges as
//! undirected lanes (config/maps/*.toml, `via_points` and `edges`), or a
//! generated grid warehouse for tests and the bench. Node and edge names are
//! the VDA 5050 `nodeId` and `edgeId`; an edge is one lane shared by both
//! directions, so it is one resource for traffic control.
//!
//! Zones. A truck standing at a node covers more than the node: at a
//! station it waits and turns at the approach pose, its rear toward the
//! aisle, and at a crossing it may turn on the spot. Nodes whose covered
//! disks overlap are one zone ([`Graph::zoned`]), and traffic control holds
//! a zone as one resource: on config/maps/fleet.toml a truck at station b1
//! reaches 0.5 m past the middle aisle's crossing m_b, so b1, m_b and b2
//! (across the aisle) are one zone, and no truck is let into m_b while
//! another stands at b1.

use pathfinding::prelude::{dijkstra, dijkstra_all};
use shared::map::Map;
use std::collections::HashMap;

#[derive(Debug, Clone, PartialEq)]
pub struct GraphNode {
    pub name: String,
    pub x_m: f64,
    pub y_m: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct GraphEdge {
    pub name: String,
    pub a: usize,
    pub b: usize,
    pub length_m: f64,
}

#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum GraphError {
    #[error("node `{0}` is declared twice")]
    DuplicateNode(String),
    #[error("edge {0}: unknown node `{1}`")]
    UnknownNode(usize, String),
    #[error("edge {0}: `{1}` to itself")]
    Loop(usize, String),
    #[error("edge {0}: `{1}`-`{2}` is declared twice")]
    DuplicateEdge(usize, String, String),
}

/// What a standing truck covers, for the zones of [`Graph::zoned`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// The disk a truck covers turning on the spot about O_b: to the
    /// farthest corner of its outline, fork included, m.
    pub radius_m: f64,
    /// O_b to the front of the body, m.
    pub front_m: f64,
    /// The carriage's distance to a pallet's face at the approach pose for
    /// a station that gives none (mission.approach_m), m.
    pub approach_m: f64,
}

impl Footprint {
    pub fn of(g: &shared::config::Geometry, approach_m: f64) -> Self {
        let half = g.width_m / 2.0;
        // The tines run fork_length_m from the carriage at the front.
        let ahead = g.front_m + g.fork_length_m;
        Self {
            radius_m: ahead.max(g.rear_m).hypot(half),
            front_m: g.front_m,
            approach_m,
        }
    }
}

#[derive(Debug, Clone, Default)]
pub struct Graph {
    pub nodes: Vec<GraphNode>,
    pub edges: Vec<GraphEdge>,
    /// Per node: (neighbour, edge).
    adjacent: Vec<Vec<(usize, usize)>>,
    /// Per node: its zone, the zone's first node (itself unless zoned).
    zone: Vec<usize>,
    by_name: HashMap<String, usize>,
    edge_by_name: HashMap<String, usize>,
}

impl Graph {
    /// Nodes `(name, x_m, y_m)` and undirected edges between named nodes;
    /// an edge is named `a-b`.
    pub fn new(nodes: &[(&str, f64, f64)], edges: &[(&str, &str)]) -> Result<Self, GraphError> {
        let mut g = Graph::default();
        for (name, x_m, y_m) in nodes {
            g.add_node(name, *x_m, *y_m)?;
        }
        for (i, (a, b)) in edges.iter().enumerate() {
            let ia = *g
                .by_name
                .get(*a)
                .ok_or_else(|| GraphError::UnknownNode(i, a.to_string()))?;
            let ib = *g
                .by_name
                .get(*b)
                .ok_or_else(|| GraphError::UnknownNode(i, b.to_string()))?;
            if ia == ib {
                return Err(GraphError::Loop(i, a.to_string()));
            }
            if g.edge_between(ia, ib).is_some() {
                return Err(GraphError::DuplicateEdge(i, a.to_string(), b.to_string()));
            }
            g.add_edge(ia, ib);
        }
        Ok(g)
    }

    /// The map's via points and edges (validated by [`Map::load`]).
    pub fn from_map(map: &Map) -> Result<Self, GraphError> {
        let nodes: Vec<(&str, f64, f64)> = map
            .via_points
            .iter()
            .map(|v| (v.name.as_str(), v.x_m, v.y_m))
            .collect();
        let edges: Vec<(&str, &str)> = map
            .edges
            .iter()
            .map(|[a, b]| (a.as_str(), b.as_str()))
            .collect();
        Self::new(&nodes, &edges)
    }

    /// The map's roadmap with each station as a dead-end spur off its
    /// nearest via point: a pick or a drop is a node of the order (VDA 5050
    /// runs actions at nodes), and a truck at a station blocks no through
    /// way (the traffic rule of docs/fleet.md).
    pub fn from_map_with_stations(map: &Map) -> Result<Self, GraphError> {
        let mut g = Self::from_map(map)?;
        let vias = g.nodes.len();
        for s in &map.stations {
            let near = (0..vias).min_by(|&a, &b| {
                let d = |n: usize| (g.nodes[n].x_m - s.x_m).hypot(g.nodes[n].y_m - s.y_m);
                d(a).total_cmp(&d(b))
            });
            let n = g.add_node(&s.name, s.x_m, s.y_m)?;
            if let Some(near) = near {
                g.add_edge(near, n);
            }
        }
        Ok(g)
    }

    /// A grid warehouse: `cols` x `rows` aisle crossings `g<c>_<r>`, `spacing_m`
    /// apart, joined to their four neighbours, and at each crossing a dead-end
    /// spur `s<c>_<r>` (a pick/drop location or a parking place, off the aisle
    /// so that a truck standing there blocks no through way).
    pub fn grid(cols: usize, rows: usize, spacing_m: f64) -> Self {
        let mut g = Graph::default();
        for r in 0..rows {
            for c in 0..cols {
                let (x, y) = (c as f64 * spacing_m, r as f64 * spacing_m);
                g.add_node(&format!("g{c}_{r}"), x, y).expect("unique");
            }
        }
        let at = |c: usize, r: usize| r * cols + c;
        for r in 0..rows {
            for c in 0..cols {
                if c + 1 < cols {
                    g.add_edge(at(c, r), at(c + 1, r));
                }
                if r + 1 < rows {
                    g.add_edge(at(c, r), at(c, r + 1));
                }
            }
        }
        for r in 0..rows {
            for c in 0..cols {
                let (x, y) = (c as f64 * spacing_m, r as f64 * spacing_m);
                let s = g
                    .add_node(
                        &format!("s{c}_{r}"),
                        x + 0.3 * spacing_m,
                        y + 0.3 * spacing_m,
                    )
                    .expect("unique");
                g.add_edge(at(c, r), s);
            }
        }
        g
    }

    fn add_node(&mut self, name: &str, x_m: f64, y_m: f64) -> Result<usize, GraphError> {
        if self.by_name.contains_key(name) {
            return Err(GraphError::DuplicateNode(name.into()));
        }
        let i = self.nodes.len();
        self.nodes.push(GraphNode {
            name: name.into(),
            x_m,
            y_m,
        });
        self.adjacent.push(Vec::new());
        self.zone.push(i);
        self.by_name.insert(name.into(), i);
        Ok(i)
    }

    fn add_edge(&mut self, a: usize, b: usize) -> usize {
        let (na, nb) = (&self.nodes[a], &self.nodes[b]);
        let length_m = (na.x_m - nb.x_m).hypot(na.y_m - nb.y_m);
        let name = format!("{}-{}", na.name, nb.name);
        let e = self.edges.len();
        self.edge_by_name.insert(name.clone(), e);
        self.edges.push(GraphEdge {
            name,
            a,
            b,
            length_m,
        });
        self.adjacent[a].push((b, e));
        self.adjacent[b].push((a, e));
        e
    }

    /// Join into zones the nodes where two standing trucks would touch:
    /// each node's stand point (a via point itself; a station its approach
    /// pose, `front_m + approach_m` back from the face as the deliberative
    /// layer puts the truck there) covers a disk of the footprint's radius,
    /// and nodes whose disks overlap are one zone (transitively).
    pub fn zoned(mut self, map: &Map, fp: &Footprint) -> Self {
        let stand: Vec<(f64, f64)> = self
            .nodes
            .iter()
            .map(|n| match map.station(&n.name) {
                Some(s) => {
                    let back = fp.front_m + s.approach_m.unwrap_or(fp.approach_m);
                    (
                        s.x_m - back * s.theta_rad.cos(),
                        s.y_m - back * s.theta_rad.sin(),
                    )
                }
                None => (n.x_m, n.y_m),
            })
            .collect();
        let n = self.nodes.len();
        let mut parent: Vec<usize> = (0..n).collect();
        fn root(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        for a in 0..n {
            for b in a + 1..n {
                let d = (stand[a].0 - stand[b].0).hypot(stand[a].1 - stand[b].1);
                if d < 2.0 * fp.radius_m {
                    let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
                    parent[ra.max(rb)] = ra.min(rb);
                }
            }
        }
        // The zone's first node names it (a via point before its stations).
        self.zone = (0..n).map(|i| root(&mut parent, i)).collect();
        self
    }

    /// The zone of node `n` (see [`Graph::zoned`]).
    pub fn zone(&self, n: usize) -> usize {
        self.zone[n]
    }

    /// The zones of more than one node, each as its nodes' names.
    pub fn zones(&self) -> Vec<Vec<&str>> {
        let mut out: Vec<Vec<&str>> = Vec::new();
        for z in 0..self.nodes.len() {
            let members: Vec<&str> = (0..self.nodes.len())
                .filter(|&i| self.zone[i] == z)
                .map(|i| self.nodes[i].name.as_str())
                .collect();
            if members.len() > 1 {
                out.push(members);
            }
        }
        out
    }

    pub fn node(&self, name: &str) -> Option<usize> {
        self.by_name.get(name).copied()
    }

    pub fn edge(&self, name: &str) -> Option<usize> {
        self.edge_by_name.get(name).copied()
    }

    pub fn edge_between(&self, a: usize, b: usize) -> Option<usize> {
        self.adjacent
            .get(a)?
            .iter()
            .find(|(n, _)| *n == b)
            .map(|(_, e)| *e)
    }

    pub fn neighbours(&self, a: usize) -> &[(usize, usize)] {
        &self.adjacent[a]
    }

    /// The shortest way from `from` to `to` (nodes, first and last
    /// included) and its length, m, through no node for which `blocked` is
    /// true (`from` and `to` excepted).
    pub fn shortest(
        &self,
        from: usize,
        to: usize,
        blocked: impl Fn(usize) -> bool,
    ) -> Option<(Vec<usize>, f64)> {
        let (path, mm) = dijkstra(
            &from,
            |&n| {
                self.adjacent[n]
                    .iter()
                    .filter(|(m, _)| *m == to || !blocked(*m))
                    .map(|&(m, e)| (m, (self.edges[e].length_m * 1000.0).round() as u64))
                    .collect::<Vec<_>>()
            },
            |&n| n == to,
        )?;
        Some((path, mm as f64 / 1000.0))
    }

    /// The length of the shortest way from `from` to every node, m
    /// (infinite where there is none).
    pub fn distances_from(&self, from: usize) -> Vec<f64> {
        let parents = dijkstra_all(&from, |&n| {
            self.adjacent[n]
                .iter()
                .map(|&(m, e)| (m, (self.edges[e].length_m * 1000.0).round() as u64))
                .collect::<Vec<_>>()
        });
        let mut d = vec![f64::INFINITY; self.nodes.len()];
        d[from] = 0.0;
        for (n, (_, mm)) in parents {
            d[n] = mm as f64 / 1000.0;
        }
        d
    }

    /// The length of the shortest way, m, blocking nothing.
    pub fn distance(&self, from: usize, to: usize) -> Option<f64> {
        self.shortest(from, to, |_| false).map(|(_, d)| d)
    }

    /// Length of a way given as nodes, m.
    pub fn length(&self, way: &[usize]) -> f64 {
        way.windows(2)
            .map(|w| {
                self.edge_between(w[0], w[1])
                    .map_or(f64::INFINITY, |e| self.edges[e].length_m)
            })
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn the_warehouse_maps_graph_is_the_fleets_roadmap() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let map = Map::load(&root.join("config/maps/warehouse.toml")).unwrap();
        let g = Graph::from_map(&map).unwrap();
        assert_eq!(g.nodes.len(), 8);
        assert_eq!(g.edges.len(), 9);
        let (v1, v4) = (g.node("v1").unwrap(), g.node("v4").unwrap());
        let (way, len) = g.shortest(v1, v4, |_| false).unwrap();
        let names: Vec<&str> = way.iter().map(|&n| g.nodes[n].name.as_str()).collect();
        // Up the west side and along the middle aisle (9 + 8.8 + 9 + 9 m)
        // ties with the south aisle and up the east side (18 + 8.8 m).
        assert!((len - 26.8).abs() < 1e-9, "{names:?} {len}");
        // Blocking v2 leaves the way by v6 and v5.
        let (way, _) = g.shortest(v1, v4, |n| n == g.node("v2").unwrap()).unwrap();
        let names: Vec<&str> = way.iter().map(|&n| g.nodes[n].name.as_str()).collect();
        assert_eq!(names, ["v1", "v6", "v5", "v4"]);
    }

    #[test]
    fn stations_are_spurs_off_their_nearest_via_point() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let map = Map::load(&root.join("config/maps/warehouse.toml")).unwrap();
        let g = Graph::from_map_with_stations(&map).unwrap();
        assert_eq!((g.nodes.len(), g.edges.len()), (10, 11));
        let (pickup, drop) = (g.node("pickup").unwrap(), g.node("drop").unwrap());
        let ends = |n: usize| -> Vec<&str> {
            g.neighbours(n)
                .iter()
                .map(|&(m, _)| g.nodes[m].name.as_str())
                .collect()
        };
        // pickup (27.5, 11.8) is 4.5 m from v4; drop (14, 8.2) 3.6 m below v5.
        assert_eq!((ends(pickup), ends(drop)), (vec!["v4"], vec!["v5"]));
        assert!((g.edges[g.edge("v4-pickup").unwrap()].length_m - 4.5).abs() < 1e-9);
    }

    fn fleet_zones() -> Graph {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let map = Map::load(&root.join("config/maps/fleet.toml")).unwrap();
        let truck = shared::config::VehicleConfig::load(&root.join("config/vehicle.toml")).unwrap();
        let fp = Footprint::of(&truck.geometry, truck.mission.approach_m);
        // 1.55 m of rear and 0.5 m of half width: a disk of 1.63 m.
        assert!((fp.radius_m - 1.55f64.hypot(0.5)).abs() < 1e-9, "{fp:?}");
        Graph::from_map_with_stations(&map)
            .unwrap()
            .zoned(&map, &fp)
    }

    #[test]
    fn a_station_whose_standing_truck_reaches_the_crossing_shares_its_zone() {
        let g = fleet_zones();
        let zone = |n: &str| g.zone(g.node(n).unwrap());
        // At b1 the truck stands 1.85 m off the face (8.6 + 1.85 = 10.45),
        // 1.05 m from m_b; at b2 across the aisle 1.05 m from it too.
        assert_eq!(zone("b1"), zone("m_b"));
        assert_eq!(zone("b2"), zone("m_b"));
        assert_eq!(zone("b0"), zone("s_b"));
        // b0 and b1 are the rack's two faces: 4.9 m apart where the trucks
        // stand, the rack between them.
        assert_ne!(zone("b0"), zone("b1"));
        // Crossings 7.5 m apart are zones of their own.
        assert_ne!(zone("m_b"), zone("m_c"));
        assert_ne!(zone("m_c"), zone("s_c"));
        // A zone is named by a via point, and the trucks' parking places
        // (their approach poses behind the wall) are their own.
        assert_eq!(g.nodes[zone("b1")].name, "m_b");
        assert_ne!(zone("park1"), zone("s_a"));
        let zones = g.zones();
        assert!(zones.contains(&vec!["m_b", "b1", "b2"]), "{zones:?}");
    }

    #[test]
    fn without_zones_every_node_is_its_own() {
        let g = Graph::grid(3, 2, 2.0);
        assert!(g.zones().is_empty());
        assert!((0..g.nodes.len()).all(|n| g.zone(n) == n));
    }

    #[test]
    fn a_grid_has_its_crossings_and_spurs() {
        let g = Graph::grid(3, 2, 2.0);
        assert_eq!(g.nodes.len(), 12);
        // 2 rows x 2 + 3 columns x 1 aisle edges, 6 spurs.
        assert_eq!(g.edges.len(), 4 + 3 + 6);
        let (a, b) = (g.node("s0_0").unwrap(), g.node("s2_1").unwrap());
        let (way, _) = g.shortest(a, b, |_| false).unwrap();
        assert_eq!(way.len(), 6, "spur, 4 crossings, spur");
        assert!(g.edge("g0_0-s0_0").is_some());
    }

    #[test]
    fn bad_graphs_are_refused() {
        assert_eq!(
            Graph::new(&[("a", 0.0, 0.0)], &[("a", "b")]).unwrap_err(),
            GraphError::UnknownNode(0, "b".into())
        );
        assert!(Graph::new(&[("a", 0.0, 0.0), ("a", 1.0, 0.0)], &[]).is_err());
    }
}
