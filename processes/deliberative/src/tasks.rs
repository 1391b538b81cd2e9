//! A task ("move pallet P from station A to station B") as the paper's series
//! of actions: travel to the pallet's approach area, engage it with
//! vision-guided configuration control, lift, retreat, travel through via
//! points to the drop station, raise the load to the station's level, place
//! it, lower, retreat. Pure: the process ([`crate::process`]) feeds it the map,
//! the vehicle's pose and where the pallets are.
//!
//! Geometry (a station is where a pallet's face stands, `theta_rad` pointing
//! from the face into the pallet): engaged, the fork carriage is
//! `engage_gap_m` from the face, so O_b is `front_m + engage_gap_m` behind it;
//! at the approach pose the carriage is `approach_m` from the face, where the
//! camera measures the pallet and from where the last via point leads in.

use crate::planner::{AT_NODE_M, Graph, Join, PlanError, key};
use shared::config::{MissionParams, TaskSpec, VehicleConfig};
use shared::geometry::Pose2;
use shared::map::{Map, Station};
use shared::msg::{StepKind, direction};
use std::collections::BTreeMap;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TaskError {
    #[error("unknown pallet `{0}`")]
    UnknownPallet(String),
    #[error("unknown station `{0}`")]
    UnknownStation(String),
    #[error("pallet `{pallet}` is not at `{station}` (it is {at})")]
    NotThere {
        pallet: String,
        station: String,
        at: String,
    },
    #[error("pallet `{0}` is already carried")]
    Carried(String),
    #[error("station `{station}` is taken by pallet `{by}`")]
    Occupied { station: String, by: String },
    #[error("{0}")]
    NoPath(#[from] PlanError),
    #[error("the map has no via points to plan over")]
    NoGraph,
    #[error("the route given does not pass station `{0}`")]
    RouteMisses(String),
    #[error(
        "station `{station}` needs the fork at {need_m:.3} m, beyond its range (limits.fork_max_m = {max_m} m)"
    )]
    OutOfReach {
        station: String,
        need_m: f64,
        max_m: f64,
    },
}

/// Where a pallet is.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Location {
    At(String),
    /// On the fork, by the task with this id.
    Carried(u32),
}

/// Where every pallet of the map is.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Inventory {
    pub pallets: BTreeMap<String, Location>,
}

impl Inventory {
    pub fn from_map(map: &Map) -> Self {
        Self {
            pallets: map
                .pallets
                .iter()
                .map(|p| (p.name.clone(), Location::At(p.station.clone())))
                .collect(),
        }
    }

    fn at(&self, station: &str) -> Option<&str> {
        self.pallets
            .iter()
            .find(|(_, l)| matches!(l, Location::At(s) if s == station))
            .map(|(p, _)| p.as_str())
    }
}

/// A via point of a travel step: a graph node or a free point.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Via {
    pub node: Option<usize>,
    pub x: f64,
    pub y: f64,
}

/// One action of a plan.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Step {
    pub kind: StepKind,
    pub direction: u8,
    pub via: Vec<Via>,
    pub goal: Pose2,
    pub fork_m: f64,
    pub tag_id: u32,
    pub loaded_after: bool,
    pub length_m: f64,
}

/// A station's poses for the vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct Site {
    pub name: String,
    pub engaged: Pose2,
    pub approach: Pose2,
    pub z_m: f64,
    /// Where the approach joins the graph.
    pub entry: Join,
}

pub struct TaskPlanner {
    pub map: Map,
    pub graph: Graph,
    pub params: MissionParams,
    front_m: f64,
    v_max_mps: f64,
    fork_speed_mps: f64,
    fork_max_m: f64,
}

/// Append `v` to a route: a point within [`AT_NODE_M`] of the last one is
/// the same place (a via point stands for a free point there, the vehicle at
/// a via point starts at the via point itself).
fn push(via: &mut Vec<Via>, v: Via) {
    if let Some(last) = via.last().copied()
        && (last.x - v.x).hypot(last.y - v.y) < AT_NODE_M
    {
        if last.node.is_some() && (v.node.is_none() || v.node == last.node) {
            return;
        }
        via.pop();
    }
    via.push(v);
}

fn polyline_length(points: &[Via]) -> f64 {
    points
        .windows(2)
        .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
        .sum()
}

impl TaskPlanner {
    pub fn new(map: Map, cfg: &VehicleConfig) -> Result<Self, TaskError> {
        if map.via_points.is_empty() {
            return Err(TaskError::NoGraph);
        }
        Ok(Self {
            graph: Graph::from_map(&map)?,
            map,
            params: cfg.mission.clone(),
            front_m: cfg.geometry.front_m,
            v_max_mps: cfg.limits.v_max_mps,
            fork_speed_mps: cfg.dynamics.fork_speed_max_mps,
            fork_max_m: cfg.limits.fork_max_m,
        })
    }

    fn station(&self, name: &str) -> Result<&Station, TaskError> {
        self.map
            .station(name)
            .ok_or_else(|| TaskError::UnknownStation(name.to_string()))
    }

    /// The vehicle's poses at a station.
    pub fn site(&self, name: &str) -> Result<Site, TaskError> {
        let s = self.station(name)?;
        let face = Pose2::new(s.x_m, s.y_m, s.theta_rad);
        let approach_m = s.approach_m.unwrap_or(self.params.approach_m);
        let engaged = face.compose(-(self.front_m + self.params.engage_gap_m), 0.0, 0.0);
        let approach = face.compose(-(self.front_m + approach_m), 0.0, 0.0);
        let entry = self
            .graph
            .join(approach.x, approach.y)
            .ok_or(TaskError::NoGraph)?;
        Ok(Site {
            name: name.to_string(),
            engaged,
            approach,
            z_m: s.z_m,
            entry,
        })
    }

    /// The via points of the task's route before its pick (leg 0) and
    /// between its pick and its drop (leg 1), stations left out; None
    /// when the task gives no route.
    pub fn route_leg(&self, task: &TaskSpec, leg: usize) -> Result<Option<Vec<usize>>, TaskError> {
        if task.route.is_empty() {
            return Ok(None);
        }
        let pick = task
            .route
            .iter()
            .position(|n| n == &task.from)
            .ok_or_else(|| TaskError::RouteMisses(task.from.clone()))?;
        let drop = task.route[pick + 1..]
            .iter()
            .position(|n| n == &task.to)
            .map(|d| pick + 1 + d)
            .ok_or_else(|| TaskError::RouteMisses(task.to.clone()))?;
        let names = if leg == 0 {
            &task.route[..pick]
        } else {
            &task.route[pick + 1..drop]
        };
        Ok(Some(
            names.iter().filter_map(|n| self.graph.node(n)).collect(),
        ))
    }

    /// Travel from `from` to the approach pose of `to`, over the graph from
    /// the via point `start` (a replan: where the failed leg began), else from
    /// where `from` joins the graph, without `failed` edges. A join on an edge
    /// leads on to either end of it, whichever makes the shorter route; start
    /// and goal on one edge go straight along it.
    ///
    /// Kept to `route` when one is given (the via points of a fleet
    /// manager's route, in order): the way may use only the edges between
    /// its consecutive via points and the edges where the start and the
    /// goal join the graph. Failed edges are not left out then: the manager
    /// holds the way for this truck along its route only, so a blocked way
    /// is tried again, not driven round.
    pub fn travel(
        &self,
        from: Pose2,
        start: Option<usize>,
        to: &Site,
        failed: &[(usize, usize)],
        fork_m: f64,
        route: Option<&[usize]>,
    ) -> Result<Step, TaskError> {
        let g = &self.graph;
        let start_join = match start {
            Some(n) => {
                let (x, y) = g
                    .xy(n)
                    .ok_or_else(|| PlanError::UnknownViaPoint(format!("#{n}")))?;
                Join { a: n, b: n, x, y }
            }
            None => g.join(from.x, from.y).ok_or(TaskError::NoGraph)?,
        };
        let off_route: Vec<(usize, usize)>;
        let failed = match route {
            Some(via) => {
                let on = |a: usize, b: usize| {
                    let e = key(a, b);
                    via.windows(2).any(|w| key(w[0], w[1]) == e)
                        || key(start_join.a, start_join.b) == e
                        || key(to.entry.a, to.entry.b) == e
                };
                off_route = g.edges().filter(|&(a, b)| !on(a, b)).collect();
                off_route.as_slice()
            }
            None => failed,
        };
        let start = start_join;
        let goal = to.entry;
        let name = |n: usize| g.name(n).unwrap_or("?").to_string();
        let failed_names: Vec<(String, String)> =
            failed.iter().map(|&(a, b)| (name(a), name(b))).collect();
        let is_failed = |a: usize, b: usize| failed.iter().any(|&(p, q)| key(p, q) == key(a, b));
        // Nodes of joins and paths are the graph's own.
        let at = |n: usize| g.xy(n).unwrap_or((f64::NAN, f64::NAN));
        let dist = |j: &Join, n: usize| {
            let (x, y) = at(n);
            (j.x - x).hypot(j.y - y)
        };
        let ends = |j: &Join| {
            let mut v = vec![j.a];
            if j.b != j.a && !is_failed(j.a, j.b) {
                v.push(j.b);
            }
            v
        };
        // (length, via points between the joins)
        let mut best: Option<(f64, Vec<usize>)> = None;
        let same_edge = start.node().is_none()
            && goal.node().is_none()
            && (start.a, start.b) == (goal.a, goal.b)
            && !is_failed(start.a, start.b);
        if same_edge {
            best = Some(((start.x - goal.x).hypot(start.y - goal.y), Vec::new()));
        }
        let mut last_error = None;
        for s in ends(&start) {
            for t in ends(&goal) {
                match g.shortest(&name(s), &name(t), &failed_names) {
                    Ok(path) => {
                        let len = dist(&start, s) + path.length_m + dist(&goal, t);
                        if best.as_ref().is_none_or(|(b, _)| len < *b) {
                            let nodes = path.via_points.iter().filter_map(|n| g.node(n));
                            best = Some((len, nodes.collect()));
                        }
                    }
                    Err(e) => last_error = Some(e),
                }
            }
        }
        let Some((_, nodes)) = best else {
            return Err(last_error.map_or(TaskError::NoGraph, TaskError::NoPath));
        };
        let free = |x: f64, y: f64| Via { node: None, x, y };
        let mut via = vec![free(from.x, from.y)];
        let join_via = |j: &Join| match j.node() {
            Some(n) => Via {
                node: Some(n),
                x: j.x,
                y: j.y,
            },
            None => free(j.x, j.y),
        };
        push(&mut via, join_via(&start));
        for n in nodes {
            let (x, y) = at(n);
            push(
                &mut via,
                Via {
                    node: Some(n),
                    x,
                    y,
                },
            );
        }
        push(&mut via, join_via(&goal));
        let approach = free(to.approach.x, to.approach.y);
        let last = via[via.len() - 1];
        if via.len() > 1 && (last.x - approach.x).hypot(last.y - approach.y) < AT_NODE_M {
            via.pop();
        }
        via.push(approach);
        if via.len() < 2 {
            via.insert(0, free(from.x, from.y));
        }
        via.truncate(shared::msg::MAX_VIA_POINTS);
        Ok(Step {
            kind: StepKind::Travel,
            direction: direction::FORWARD,
            length_m: polyline_length(&via),
            via,
            goal: to.approach,
            fork_m,
            tag_id: 0,
            loaded_after: false,
        })
    }

    fn dock(&self, kind: StepKind, from: Pose2, goal: Pose2, fork_m: f64, loaded: bool) -> Step {
        Step {
            kind,
            direction: if kind == StepKind::Retreat {
                direction::BACKWARD
            } else {
                direction::FORWARD
            },
            via: Vec::new(),
            goal,
            fork_m,
            tag_id: 0,
            loaded_after: loaded,
            length_m: from.distance(&goal),
        }
    }

    fn fork(&self, kind: StepKind, at: Pose2, fork_m: f64, loaded: bool) -> Step {
        Step {
            kind,
            direction: direction::AUTO,
            via: Vec::new(),
            goal: at,
            fork_m,
            tag_id: 0,
            loaded_after: loaded,
            length_m: 0.0,
        }
    }

    /// Check a task against the inventory; returns the pallet's tag.
    pub fn check(&self, task: &TaskSpec, inv: &Inventory) -> Result<u32, TaskError> {
        let pallet = self
            .map
            .pallets
            .iter()
            .find(|p| p.name == task.pallet)
            .ok_or_else(|| TaskError::UnknownPallet(task.pallet.clone()))?;
        self.station(&task.from)?;
        self.station(&task.to)?;
        match inv.pallets.get(&task.pallet) {
            Some(Location::Carried(_)) => return Err(TaskError::Carried(task.pallet.clone())),
            Some(Location::At(s)) if *s != task.from => {
                return Err(TaskError::NotThere {
                    pallet: task.pallet.clone(),
                    station: task.from.clone(),
                    at: format!("at `{s}`"),
                });
            }
            _ => {}
        }
        if let Some(by) = inv.at(&task.to).filter(|p| *p != task.pallet) {
            return Err(TaskError::Occupied {
                station: task.to.clone(),
                by: by.to_string(),
            });
        }
        Ok(pallet.tag_id)
    }

    /// The whole task from the vehicle's pose `from`.
    pub fn plan(
        &self,
        task: &TaskSpec,
        from: Pose2,
        inv: &Inventory,
    ) -> Result<Vec<Step>, TaskError> {
        let tag_id = self.check(task, inv)?;
        let (pick, drop) = (self.site(&task.from)?, self.site(&task.to)?);
        let p = &self.params;
        let engage_h = pick.z_m + p.engage_height_m;
        let lifted_h = engage_h + p.lift_m;
        let place_h = (drop.z_m + p.engage_height_m + p.lift_m).max(p.carry_height_m);
        let set_down_h = drop.z_m + p.engage_height_m - p.set_down_m;
        // Any rack level within the fork's range; beyond it, refused here
        // rather than by the action process half way through the task.
        for (station, need_m) in [(&pick.name, lifted_h), (&drop.name, place_h)] {
            if need_m > self.fork_max_m {
                return Err(TaskError::OutOfReach {
                    station: station.clone(),
                    need_m,
                    max_m: self.fork_max_m,
                });
            }
        }
        let mut engage = self.dock(
            StepKind::Engage,
            pick.approach,
            pick.engaged,
            engage_h,
            false,
        );
        engage.tag_id = tag_id;
        let (leg0, leg1) = (self.route_leg(task, 0)?, self.route_leg(task, 1)?);
        Ok(vec![
            self.travel(from, None, &pick, &[], engage_h, leg0.as_deref())?,
            engage,
            self.fork(StepKind::Lift, pick.engaged, lifted_h, true),
            self.dock(
                StepKind::Retreat,
                pick.engaged,
                pick.approach,
                lifted_h,
                true,
            ),
            self.travel(
                pick.approach,
                None,
                &drop,
                &[],
                p.carry_height_m,
                leg1.as_deref(),
            )
            .map(|mut s| {
                s.loaded_after = true;
                s
            })?,
            self.fork(StepKind::Lift, drop.approach, place_h, true),
            self.dock(StepKind::Place, drop.approach, drop.engaged, place_h, true),
            self.fork(StepKind::Lower, drop.engaged, set_down_h, false),
            self.dock(
                StepKind::Retreat,
                drop.engaged,
                drop.approach,
                set_down_h,
                false,
            ),
        ])
    }

    /// The lower bound of a plan's time: its motion at v_max plus the fork's
    /// travel at full speed, starting from fork height `fork0`.
    pub fn lower_bound_s(&self, steps: &[Step], fork0: f64) -> f64 {
        let motion: f64 = steps.iter().map(|s| s.length_m).sum();
        let mut fork = fork0;
        let mut lift = 0.0;
        for s in steps {
            if s.fork_m.is_finite() {
                lift += (s.fork_m - fork).abs();
                fork = s.fork_m;
            }
        }
        motion / self.v_max_mps + lift / self.fork_speed_mps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn planner() -> TaskPlanner {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let map = Map::load(&root.join("config/maps/warehouse.toml")).unwrap();
        let cfg = VehicleConfig::load(&root.join("config/vehicle.toml")).unwrap();
        TaskPlanner::new(map, &cfg).unwrap()
    }

    fn task(p: &str, a: &str, b: &str) -> TaskSpec {
        TaskSpec {
            pallet: p.into(),
            from: a.into(),
            to: b.into(),
            ..Default::default()
        }
    }

    #[test]
    fn the_paper_task_is_the_series_of_actions() {
        let tp = planner();
        let inv = Inventory::from_map(&tp.map);
        let steps = tp
            .plan(
                &task("P1", "pickup", "drop"),
                Pose2::new(3.0, 3.0, 0.0),
                &inv,
            )
            .unwrap();
        let kinds: Vec<_> = steps.iter().map(|s| s.kind).collect();
        use StepKind::*;
        assert_eq!(
            kinds,
            [
                Travel, Engage, Lift, Retreat, Travel, Lift, Place, Lower, Retreat
            ]
        );
        // Home (3, 3) -> v1 -> v2 -> v3 -> v4 -> the pick-up's approach.
        let names: Vec<_> = steps[0]
            .via
            .iter()
            .map(|v| v.node.and_then(|n| tp.graph.name(n)).unwrap_or("*"))
            .collect();
        assert_eq!(names, ["*", "v1", "v2", "v3", "v4", "*"]);
        let pick = tp.site("pickup").unwrap();
        assert!((pick.approach.x - (27.5 - 0.35 - 2.2)).abs() < 1e-9);
        assert!((steps[1].goal.x - (27.5 - 0.37)).abs() < 1e-9);
        assert_eq!(steps[1].tag_id, 1);
        assert_eq!(steps[3].direction, direction::BACKWARD);
        // The load is raised to the rack level (0.4 m) plus pocket and lift.
        assert!(
            (steps[5].fork_m - 0.545).abs() < 1e-9,
            "{}",
            steps[5].fork_m
        );
        assert!(steps[7].fork_m < 0.4 + 0.022 && !steps[7].loaded_after);
        let lb = tp.lower_bound_s(&steps, 0.0);
        let motion: f64 = steps.iter().map(|s| s.length_m).sum();
        assert!(lb > motion / 0.8 && lb < motion / 0.8 + 20.0, "{lb}");
    }

    #[test]
    fn bad_tasks_are_rejected_with_the_reason() {
        let tp = planner();
        let mut inv = Inventory::from_map(&tp.map);
        let home = Pose2::new(3.0, 3.0, 0.0);
        let e = tp
            .plan(&task("P9", "pickup", "drop"), home, &inv)
            .unwrap_err();
        assert_eq!(e.to_string(), "unknown pallet `P9`");
        let e = tp
            .plan(&task("P1", "pickup", "dock7"), home, &inv)
            .unwrap_err();
        assert_eq!(e.to_string(), "unknown station `dock7`");
        let e = tp
            .plan(&task("P1", "drop", "pickup"), home, &inv)
            .unwrap_err();
        assert!(e.to_string().contains("is not at `drop`"), "{e}");
        inv.pallets.insert("P1".into(), Location::Carried(1));
        let e = tp
            .plan(&task("P1", "pickup", "drop"), home, &inv)
            .unwrap_err();
        assert_eq!(e, TaskError::Carried("P1".into()));
    }

    #[test]
    fn a_replanned_travel_avoids_the_failed_edge() {
        let tp = planner();
        let pick = tp.site("pickup").unwrap();
        let n = |s: &str| tp.graph.node(s).unwrap();
        // Stuck between v2 and v3: start again from v2 without v2-v3.
        let at = Pose2::new(17.0, 3.0, 0.0);
        let s = tp
            .travel(at, Some(n("v2")), &pick, &[(n("v2"), n("v3"))], 0.05, None)
            .unwrap();
        let names: Vec<_> = s
            .via
            .iter()
            .map(|v| v.node.and_then(|i| tp.graph.name(i)).unwrap_or("*"))
            .collect();
        assert_eq!(names, ["*", "v2", "v1", "v6", "v5", "v4", "*"]);
        // With both ways round cut, there is no route.
        let e = tp
            .travel(
                at,
                Some(n("v2")),
                &pick,
                &[(n("v2"), n("v3")), (n("v1"), n("v2"))],
                0.05,
                None,
            )
            .unwrap_err();
        assert!(matches!(e, TaskError::NoPath(_)), "{e}");
    }

    /// One aisle v1 (0, 0) - v2 (10, 0) - v3 (10, 8), a station on the
    /// aisle's side halfway between v1 and v2 (its approach 1 m off the aisle)
    /// and one at the end of v2 - v3.
    fn aisle() -> TaskPlanner {
        let text = r#"
name = "aisle"
start = { name = "home", x_m = -2.0, y_m = 0.0, theta_rad = 0.0 }
via_points = [
  { name = "v1", x_m = 0.0, y_m = 0.0 }, { name = "v2", x_m = 10.0, y_m = 0.0 },
  { name = "v3", x_m = 10.0, y_m = 8.0 },
]
edges = [["v1", "v2"], ["v2", "v3"]]
stations = [
  { name = "side", x_m = 6.0, y_m = 3.55, theta_rad = 1.5708 },
  { name = "end", x_m = 13.55, y_m = 8.0, theta_rad = 0.0 },
]
pallets = [{ name = "P1", station = "side", tag_id = 4 }]
"#;
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let src = shared::config::Source::from_text(Path::new("aisle.toml"), text);
        let map: Map = src.parse(&[]).unwrap();
        map.validate(&src).unwrap();
        let cfg = VehicleConfig::load(&root.join("config/vehicle.toml")).unwrap();
        TaskPlanner::new(map, &cfg).unwrap()
    }

    /// Before: the station joined the graph at its nearest via point (v2,
    /// 4 m from the join against v1's 6 m), so the vehicle drove 4 m past
    /// the station to v2 and 4 m back. After: it leaves the aisle where the
    /// station is beside it, and leaves it again from there.
    #[test]
    fn a_station_between_two_via_points_joins_at_the_nearest_point_of_its_edge() {
        let tp = aisle();
        let side = tp.site("side").unwrap();
        assert!((side.approach.x - 6.0).abs() < 1e-3 && (side.approach.y - 1.0).abs() < 1e-3);
        let j = side.entry;
        assert_eq!((j.node(), (j.a, j.b)), (None, (0, 1)), "{j:?}");
        assert!((j.x - 6.0).abs() < 1e-3 && j.y.abs() < 1e-9, "{j:?}");
        let home = Pose2::new(-2.0, 0.0, 0.0);
        let s = tp.travel(home, None, &side, &[], 0.05, None).unwrap();
        let xy: Vec<_> = s.via.iter().map(|v| (v.x, v.y)).collect();
        assert!(
            xy.iter().all(|p| p.0 < 6.0 + 1e-3),
            "drove past the station: {xy:?}"
        );
        assert_eq!(s.via[1].node, Some(0), "{xy:?}");
        // -2 -> 6 along the aisle, then 1 m to the approach.
        assert!((s.length_m - 9.0).abs() < 1e-3, "{}", s.length_m);
        // From the station on towards v3: straight to v2, not back by v1.
        let end = tp.site("end").unwrap();
        let s = tp
            .travel(side.approach, None, &end, &[], 0.05, None)
            .unwrap();
        let nodes: Vec<_> = s.via.iter().map(|v| v.node).collect();
        assert_eq!(nodes, [None, None, Some(1), Some(2), None], "{:?}", s.via);
        // 1 m onto the aisle, 4 m to v2, 8 m to v3, 1 m to the approach.
        assert!((s.length_m - 14.0).abs() < 0.01, "{}", s.length_m);
    }

    #[test]
    fn a_rack_level_beyond_the_fork_s_range_is_refused_before_the_task_runs() {
        let mut tp = aisle();
        tp.map.stations[1].z_m = 1.4;
        let inv = Inventory::from_map(&tp.map);
        let home = Pose2::new(-2.0, 0.0, 0.0);
        let e = tp.plan(&task("P1", "side", "end"), home, &inv).unwrap_err();
        assert!(
            matches!(&e, TaskError::OutOfReach { station, .. } if station == "end"),
            "{e}"
        );
        assert!(e.to_string().contains("1.545 m"), "{e}");
        tp.map.stations[1].z_m = 1.3;
        assert!(tp.plan(&task("P1", "side", "end"), home, &inv).is_ok());
    }

    #[test]
    fn two_joins_on_one_edge_go_straight_along_it() {
        let tp = aisle();
        let side = tp.site("side").unwrap();
        let s = tp
            .travel(Pose2::new(3.0, 0.8, 0.0), None, &side, &[], 0.05, None)
            .unwrap();
        let xy: Vec<_> = s.via.iter().map(|v| (v.x, v.y)).collect();
        assert_eq!(
            s.via.iter().filter(|v| v.node.is_some()).count(),
            0,
            "{xy:?}"
        );
        assert!((s.length_m - (0.8 + 3.0 + 1.0)).abs() < 1e-3, "{xy:?}");
    }

    /// The shipped cross-dock: between the rack stations of its middle aisle
    /// the route stays on the aisle's one edge, touching no via point.
    #[test]
    fn the_crossdock_map_plans_both_tasks() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let map = Map::load(&root.join("config/maps/crossdock.toml")).unwrap();
        let cfg = VehicleConfig::load(&root.join("config/vehicle.toml")).unwrap();
        let tp = TaskPlanner::new(map, &cfg).unwrap();
        let mut inv = Inventory::from_map(&tp.map);
        let home = Pose2::new(2.5, 3.0, 0.0);
        let first = tp
            .plan(&task("P9", "inbound", "rack_b_high"), home, &inv)
            .unwrap();
        assert_eq!(first[1].tag_id, 9);
        inv.pallets
            .insert("P9".into(), Location::At("rack_b_high".into()));
        let from = tp.site("rack_b_high").unwrap().approach;
        let second = tp
            .plan(&task("P5", "rack_a_low", "outbound"), from, &inv)
            .unwrap();
        assert_eq!(second[1].tag_id, 5);
        assert!(
            second[0].via.iter().all(|v| v.node.is_none()),
            "{:?}",
            second[0].via
        );
        // 1.05 m onto the aisle, 9 m along it, 1.05 m off.
        assert!(
            (second[0].length_m - 11.1).abs() < 0.01,
            "{}",
            second[0].length_m
        );
    }

    /// A fleet manager's route is followed, not the shortest way: on the
    /// fleet map the manager sent fm03 from east to a2 round by the north
    /// aisle while m_b was another truck's, and the truck's own A* took
    /// the middle aisle through m_b into that truck.
    #[test]
    fn a_route_given_is_followed_instead_of_the_shortest_way() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let map = Map::load(&root.join("config/maps/fleet.toml")).unwrap();
        let cfg = VehicleConfig::load(&root.join("config/vehicle.toml")).unwrap();
        let tp = TaskPlanner::new(map, &cfg).unwrap();
        let inv = Inventory::from_map(&tp.map);
        let park3 = Pose2::new(29.5, 2.0, std::f64::consts::FRAC_PI_2);
        let nodes = |s: &Step| -> Vec<String> {
            s.via
                .iter()
                .filter_map(|v| v.node.and_then(|n| tp.graph.name(n)).map(String::from))
                .collect()
        };
        let own = tp.plan(&task("P2", "east", "a2"), park3, &inv).unwrap();
        assert_eq!(nodes(&own[4]), ["m_e", "m_b", "m_c", "m_a"]);
        let route = "park3 s_b s_e m_e east m_e n_e n_b n_c m_c m_a a2";
        let mut t = task("P2", "east", "a2");
        t.route = route.split(' ').map(String::from).collect();
        let kept = tp.plan(&t, park3, &inv).unwrap();
        assert_eq!(nodes(&kept[0]), ["s_b", "s_e", "m_e"]);
        assert_eq!(nodes(&kept[4]), ["m_e", "n_e", "n_b", "n_c", "m_c", "m_a"]);
        // A failed edge on the route is not driven round: the way is the
        // manager's, tried again.
        let a2 = tp.site("a2").unwrap();
        let leg = tp.route_leg(&t, 1).unwrap();
        let (n_b, n_c) = (tp.graph.node("n_b").unwrap(), tp.graph.node("n_c").unwrap());
        let again = tp
            .travel(
                tp.site("east").unwrap().approach,
                None,
                &a2,
                &[(n_b, n_c)],
                0.2,
                leg.as_deref(),
            )
            .unwrap();
        assert_eq!(nodes(&again), nodes(&kept[4]));
        // A route that does not pass the pick is refused, with the reason.
        t.route = vec!["park3".into(), "s_b".into(), "a2".into()];
        let e = tp.plan(&t, park3, &inv).unwrap_err();
        assert_eq!(
            e.to_string(),
            "the route given does not pass station `east`"
        );
    }
}
