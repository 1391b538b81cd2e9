//! Missions (config/missions/*.toml): the tasks the deliberative layer is given
//! and the scripted events the simulator plays (an obstacle that appears, a
//! blocked passage, an e-stop). And the `[mission]` table of vehicle.toml: how
//! this vehicle picks and places (fork heights, approach distance, timeouts).

use super::{Bounds, ConfigError, Source, overrides_for, positive};
use crate::map::MAX_COORD_M;
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mission {
    pub name: String,
    /// The map the mission is written for (else vehicle.toml's site.map).
    #[serde(default)]
    pub map: Option<PathBuf>,
    #[serde(default, rename = "task")]
    pub tasks: Vec<TaskSpec>,
    #[serde(default, rename = "event")]
    pub events: Vec<EventSpec>,
}

/// "Move pallet `pallet` from station `from` to station `to`."
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    pub pallet: String,
    pub from: String,
    pub to: String,
    /// The way to follow, node by node (via points and the two stations by
    /// name, from where the truck stands), when a fleet manager gives it;
    /// empty: the deliberative layer's A* finds the way.
    /// (Always written: the checkpoints' postcard skips no field.)
    #[serde(default)]
    pub route: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EventKind {
    /// A disk (x_m, y_m, r_m) appears in the world (people, a dropped box).
    Obstacle,
    /// Walls (`points`, a polyline) appear: a passage blocked.
    Wall,
    /// The emergency stop is pressed for `for_s`; the operator resets
    /// `reset_after_s` after its release (absent: `forkmesh reset` by hand).
    Estop,
}

/// When an event fires: at `at_s` seconds of simulated time, or when the
/// vehicle comes within `near[2]` metres of (`near[0]`, `near[1]`); with
/// neither, from the start.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventSpec {
    pub kind: EventKind,
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub at_s: Option<f64>,
    #[serde(default)]
    pub near: Option<[f64; 3]>,
    #[serde(default)]
    pub x_m: f64,
    #[serde(default)]
    pub y_m: f64,
    #[serde(default)]
    pub r_m: f64,
    #[serde(default)]
    pub points: Vec<[f64; 2]>,
    /// How long it lasts (obstacle, e-stop); absent: for ever.
    #[serde(default)]
    pub for_s: Option<f64>,
    #[serde(default)]
    pub reset_after_s: Option<f64>,
}

impl EventSpec {
    /// An event of `kind` firing from the start, everything else empty
    /// (to be filled in: tests, events made in code).
    pub fn of(kind: EventKind) -> Self {
        Self {
            kind,
            name: String::new(),
            at_s: None,
            near: None,
            x_m: 0.0,
            y_m: 0.0,
            r_m: 0.0,
            points: Vec::new(),
            for_s: None,
            reset_after_s: None,
        }
    }

    /// Has the trigger fired, at simulated time `t_s` with the vehicle at (x, y)?
    pub fn triggered(&self, t_s: f64, x: f64, y: f64) -> bool {
        match (self.at_s, self.near) {
            (Some(at), _) => t_s >= at,
            (None, Some([nx, ny, within])) => (x - nx).hypot(y - ny) <= within,
            (None, None) => true,
        }
    }
}

impl Mission {
    /// A mission file, with `FORKMESH_SET` entries prefixed `mission:` applied.
    pub fn load(file: &Path) -> Result<Self, ConfigError> {
        let src = Source::read(file)?;
        let m: Self = src.parse(&overrides_for("mission")?)?;
        m.validate(&src)?;
        Ok(m)
    }

    pub fn validate(&self, src: &Source) -> Result<(), ConfigError> {
        for (i, t) in self.tasks.iter().enumerate() {
            for (key, v) in [("pallet", &t.pallet), ("from", &t.from), ("to", &t.to)] {
                if v.is_empty() {
                    return Err(src.invalid_in_array("task", i, key, "must not be empty"));
                }
            }
            if t.from == t.to {
                return Err(src.invalid_in_array("task", i, "to", "is the same station as `from`"));
            }
        }
        for (i, e) in self.events.iter().enumerate() {
            let bad = |key: &str, why: &str| Err(src.invalid_in_array("event", i, key, why));
            if e.at_s.is_some_and(|t| !(t >= 0.0 && t.is_finite())) {
                return bad("at_s", "must be a time >= 0");
            }
            if e.near
                .is_some_and(|n| !(n.iter().all(|v| v.is_finite()) && n[2] > 0.0))
            {
                return bad("near", "must be [x_m, y_m, within_m] with within_m > 0");
            }
            if e.for_s.is_some_and(|t| !positive(t)) {
                return bad("for_s", "must be a positive duration");
            }
            if e.reset_after_s
                .is_some_and(|t| !(t >= 0.0 && t.is_finite()))
            {
                return bad("reset_after_s", "must be a duration >= 0");
            }
            let coord = Bounds::Within(-MAX_COORD_M, MAX_COORD_M);
            if !(coord.contains(e.x_m) && coord.contains(e.y_m)) {
                return bad("x_m", "coordinates must be numbers within +-10 km");
            }
            if !Bounds::NonNegative(MAX_COORD_M).contains(e.r_m) {
                return bad("r_m", "must be a radius in [0, 10 km]");
            }
            if e.points.iter().flatten().any(|&v| !coord.contains(v)) {
                return bad("points", "coordinates must be numbers within +-10 km");
            }
            match e.kind {
                EventKind::Obstacle if !positive(e.r_m) => {
                    return bad("r_m", "an obstacle needs a positive radius");
                }
                EventKind::Wall if e.points.len() < 2 => {
                    return bad("points", "a wall needs two points or more");
                }
                EventKind::Estop if e.for_s.is_none() => {
                    return bad("for_s", "an e-stop needs how long it is held");
                }
                _ => {}
            }
        }
        Ok(())
    }
}

/// How this vehicle picks and places, and how long the sequencer waits
/// (vehicle.toml `[mission]`; every key has a default).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MissionParams {
    /// The approach area: the fork carriage this far from the pallet's face,
    /// where the camera measures the pallet before the engagement.
    pub approach_m: f64,
    /// The fork carriage this far from the face when the tines are in.
    pub engage_gap_m: f64,
    /// Tine underside above the pallet's base while engaging (inside the
    /// pockets: 22-122 mm, tines 50 mm thick).
    pub engage_height_m: f64,
    /// Lift this far above the engage height to take the load.
    pub lift_m: f64,
    /// Fork height while travelling with a pallet.
    pub carry_height_m: f64,
    /// Lower this far below the engage height at the drop, so the pallet rests.
    pub set_down_m: f64,
    /// The fork counts as at its set-point within this.
    pub fork_tolerance_m: f64,
    /// Speed limit of the engage, place and retreat steps.
    pub v_dock_mps: f64,
    /// The collision-avoidance timer of Figure 7 (TO); the action's report
    /// of a stalled descent fires TO before it.
    pub avoid_timeout_s: f64,
    /// The action's blocked report (no way round in what it knows, or a
    /// stalled descent) fires TO once it has lasted this long: a person
    /// crossing the way is waited for, a dead end still costs seconds, not
    /// the whole timer. 0: TO on the first report.
    pub blocked_hold_s: f64,
    /// After TO the vehicle may back out this far (straight, slowly) before
    /// the replanned route (default 0: the route's first leg is reversed
    /// instead when a turn is not clear, see the sequencer).
    pub backout_m: f64,
    /// Any step taking longer than this faults the task.
    pub step_timeout_s: f64,
    /// Missed engagements retried before the task fails.
    pub engage_retries: u32,
    /// Valid camera estimates averaged for the engage goal.
    pub camera_samples: u32,
    /// Waiting this long for them at the approach pose is a failed step.
    pub camera_timeout_s: f64,
    /// Where the sequencer and the deliberative layer keep their checkpoints.
    pub state_dir: PathBuf,
}

impl Default for MissionParams {
    fn default() -> Self {
        Self {
            approach_m: 2.2,
            engage_gap_m: 0.02,
            engage_height_m: 0.045,
            lift_m: 0.10,
            carry_height_m: 0.15,
            set_down_m: 0.04,
            fork_tolerance_m: 0.006,
            v_dock_mps: 0.4,
            avoid_timeout_s: 60.0,
            blocked_hold_s: 5.0,
            backout_m: 0.0,
            step_timeout_s: 180.0,
            engage_retries: 2,
            camera_samples: 2,
            camera_timeout_s: 8.0,
            state_dir: PathBuf::from("target/forkmesh/state"),
        }
    }
}

impl MissionParams {
    pub fn validate(&self, src: &Source) -> Result<(), ConfigError> {
        use Bounds::*;
        const DAY_S: f64 = 86_400.0;
        src.check_bounds(&[
            ("mission.approach_m", self.approach_m, Positive(20.0)),
            ("mission.engage_gap_m", self.engage_gap_m, NonNegative(5.0)),
            (
                "mission.engage_height_m",
                self.engage_height_m,
                Positive(5.0),
            ),
            ("mission.lift_m", self.lift_m, Positive(5.0)),
            (
                "mission.carry_height_m",
                self.carry_height_m,
                Positive(65.0),
            ),
            ("mission.set_down_m", self.set_down_m, NonNegative(5.0)),
            (
                "mission.fork_tolerance_m",
                self.fork_tolerance_m,
                Positive(1.0),
            ),
            ("mission.v_dock_mps", self.v_dock_mps, Positive(10.0)),
            (
                "mission.avoid_timeout_s",
                self.avoid_timeout_s,
                Positive(DAY_S),
            ),
            (
                "mission.blocked_hold_s",
                self.blocked_hold_s,
                NonNegative(DAY_S),
            ),
            ("mission.backout_m", self.backout_m, NonNegative(50.0)),
            (
                "mission.step_timeout_s",
                self.step_timeout_s,
                Positive(DAY_S),
            ),
            (
                "mission.engage_retries",
                self.engage_retries.into(),
                NonNegative(100.0),
            ),
            (
                "mission.camera_samples",
                self.camera_samples.into(),
                Within(1.0, 1000.0),
            ),
            (
                "mission.camera_timeout_s",
                self.camera_timeout_s,
                Positive(DAY_S),
            ),
        ])?;
        if self.state_dir.as_os_str().is_empty() {
            return Err(src.invalid("mission.state_dir", "must not be empty"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str) -> Result<Mission, ConfigError> {
        let src = Source::from_text(Path::new("m.toml"), text);
        let m: Mission = src.parse(&[])?;
        m.validate(&src)?;
        Ok(m)
    }

    const EVENT: &str =
        "name = \"t\"\n[[event]]\nkind = \"obstacle\"\nx_m = 1.0\ny_m = 2.0\nr_m = 0.5\n";

    #[test]
    fn the_shipped_missions_load() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/missions");
        for m in ["paper", "blocked", "estop"] {
            Mission::load(&root.join(format!("{m}.toml"))).unwrap();
        }
        load(EVENT).unwrap();
    }

    #[test]
    fn events_with_non_finite_places_or_times_are_refused_with_line_and_key() {
        let e = load(&EVENT.replace("x_m = 1.0", "x_m = inf")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "m.toml:4: key `event[0].x_m`: coordinates must be numbers within +-10 km"
        );
        let e = load(&format!("{EVENT}at_s = nan\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("event[0].at_s"), "{e}");
        let e = load(&format!("{EVENT}for_s = inf\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("event[0].for_s"), "{e}");
        let wall = "name = \"t\"\n[[event]]\nkind = \"wall\"\npoints = [[0.0, 0.0], [nan, 1.0]]\n";
        let e = load(wall).unwrap_err().to_string();
        assert!(e.starts_with("m.toml:4: key `event[0].points`"), "{e}");
    }
}
