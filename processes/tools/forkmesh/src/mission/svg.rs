//! A picture of a mission run, drawn with `shared::plot`: the map, the
//! mission's events, every plan revision's travel path, the driven path
//! coloured by the sequencer's state, the pallet where it started and where
//! it ended.

use super::summary::{DrivenPoint, PlannedPath, Pose};
use shared::config::EventSpec;
use shared::map::Map;
use shared::msg::SeqState;
use shared::plot::{Bounds, Mark, PALETTE, PalletStyle, Plot, Scale};

/// The sequencer's states as the picture groups them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    PathTracking,
    CollisionAvoidance,
    ConfigurationControl,
    Planning,
    MeasuringEngaging,
    Fork,
    RetreatingPlacing,
    FaultPaused,
    IdleDone,
}

impl Phase {
    pub const ALL: [Phase; 9] = [
        Phase::PathTracking,
        Phase::CollisionAvoidance,
        Phase::ConfigurationControl,
        Phase::Planning,
        Phase::MeasuringEngaging,
        Phase::Fork,
        Phase::RetreatingPlacing,
        Phase::FaultPaused,
        Phase::IdleDone,
    ];

    pub fn of(s: SeqState) -> Self {
        use SeqState::*;
        match s {
            PathTracking => Phase::PathTracking,
            CollisionAvoidance => Phase::CollisionAvoidance,
            ConfigurationControl => Phase::ConfigurationControl,
            Planning | Turning => Phase::Planning,
            Measuring | Engaging => Phase::MeasuringEngaging,
            ForkUp | ForkDown => Phase::Fork,
            Retreating | Placing => Phase::RetreatingPlacing,
            Fault | Paused | Failed => Phase::FaultPaused,
            Idle | Done => Phase::IdleDone,
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Phase::PathTracking => "path tracking",
            Phase::CollisionAvoidance => "collision avoidance",
            Phase::ConfigurationControl => "configuration control",
            Phase::Planning => "planning / turning",
            Phase::MeasuringEngaging => "measuring / engaging",
            Phase::Fork => "fork",
            Phase::RetreatingPlacing => "retreating / placing",
            Phase::FaultPaused => "fault / paused",
            Phase::IdleDone => "idle / done",
        }
    }

    pub fn colour(self) -> &'static str {
        match self {
            Phase::PathTracking => "#1f77b4",
            Phase::CollisionAvoidance => "#d62728",
            Phase::ConfigurationControl => "#2ca02c",
            Phase::Planning => "#9467bd",
            Phase::MeasuringEngaging => "#ff7f0e",
            Phase::Fork => "#8c564b",
            Phase::RetreatingPlacing => "#e377c2",
            Phase::FaultPaused => "#000000",
            Phase::IdleDone => "#7f7f7f",
        }
    }
}

/// What goes into the picture.
pub struct Scene<'a> {
    pub title: String,
    pub map: &'a Map,
    pub events: &'a [EventSpec],
    pub plans: &'a [PlannedPath],
    pub driven: &'a [DrivenPoint],
    /// Every pallet at the start and at the end of the run.
    pub pallets_start: Vec<Pose>,
    pub pallets_final: Vec<Pose>,
}

const PX_PER_M: f64 = 30.0;

pub fn render(scene: &Scene) -> String {
    let mut bounds = Bounds::new();
    bounds.add_map(scene.map);
    bounds.add_all(scene.driven.iter().map(|p| [p.x_m, p.y_m]));
    let mut p = Plot::new(
        &scene.title,
        "",
        bounds.padded(0.5),
        Scale::PxPerM(PX_PER_M),
    );
    for ph in Phase::ALL {
        p.legend(Mark::line(ph.colour()), ph.label());
    }
    p.legend(
        Mark::dashed(PALETTE[0], 1.5, "5 3"),
        "planned (per revision)",
    );
    p.map(scene.map);
    p.events(scene.events);
    // Every plan revision's travel path, a colour per revision.
    let mut revisions: Vec<(u32, u32)> = scene
        .plans
        .iter()
        .map(|p| (p.task_id, p.revision))
        .collect();
    revisions.dedup();
    for plan in scene.plans {
        let k = revisions
            .iter()
            .position(|&r| r == (plan.task_id, plan.revision))
            .unwrap_or(0);
        p.polyline(
            plan.points.iter().copied(),
            &format!(
                r#"stroke="{}" stroke-width="1" stroke-dasharray="5 3""#,
                PALETTE[k % PALETTE.len()]
            ),
            &format!("task {} revision {}", plan.task_id, plan.revision),
        );
    }
    let driven: Vec<([f64; 2], &str)> = scene
        .driven
        .iter()
        .map(|d| ([d.x_m, d.y_m], Phase::of(d.state).colour()))
        .collect();
    p.coloured_path(&driven, 2.5);
    for &pose in &scene.pallets_start {
        p.pallet(pose, PalletStyle::Start);
    }
    for &pose in &scene.pallets_final {
        p.pallet(pose, PalletStyle::End);
    }
    p.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The repository's warehouse: the picture of the paper's mission.
    fn map() -> Map {
        let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../config/maps/warehouse.toml");
        Map::load(&file).unwrap()
    }

    fn picture() -> String {
        let map = map();
        let events = [EventSpec {
            kind: shared::config::EventKind::Obstacle,
            name: "box".into(),
            at_s: None,
            near: Some([5.0, 1.0, 1.0]),
            x_m: 6.0,
            y_m: 1.0,
            r_m: 0.4,
            points: vec![],
            for_s: None,
            reset_after_s: None,
        }];
        let plans = [
            PlannedPath {
                task_id: 1,
                revision: 1,
                points: vec![[3.0, 3.0], [23.0, 3.0], [23.0, 11.8]],
            },
            PlannedPath {
                task_id: 1,
                revision: 2,
                points: vec![[3.0, 3.0], [5.0, 11.8], [23.0, 11.8]],
            },
        ];
        let driven: Vec<DrivenPoint> = [
            (1.0, SeqState::PathTracking),
            (2.0, SeqState::PathTracking),
            (3.0, SeqState::CollisionAvoidance),
            (4.0, SeqState::ConfigurationControl),
        ]
        .iter()
        .map(|&(x, state)| DrivenPoint {
            x_m: x,
            y_m: 1.0,
            state,
        })
        .collect();
        render(&Scene {
            title: "t: completed".into(),
            map: &map,
            events: &events,
            plans: &plans,
            driven: &driven,
            pallets_start: vec![[27.5, 11.8, 0.0]],
            pallets_final: vec![[14.0, 8.2, -std::f64::consts::FRAC_PI_2]],
        })
    }

    #[test]
    fn the_legend_names_every_phase_and_the_picture_every_element() {
        let svg = picture();
        shared::plot::check_xml(&svg).unwrap_or_else(|e| panic!("{e}\n{svg}"));
        for ph in Phase::ALL {
            assert!(svg.contains(&format!(">{}<", ph.label())), "{ph:?}");
        }
        for label in [
            ">drop<",
            ">home<",
            ">box<",
            "mission events",
            "pallet at the end",
        ] {
            assert!(svg.contains(label), "{label} missing");
        }
        assert_eq!(
            svg.matches("<polygon").count(),
            4,
            "two racks and two pallets"
        );
    }

    #[test]
    fn each_plan_revision_has_its_colour() {
        let svg = picture();
        let plans: Vec<&str> = svg.lines().filter(|l| l.contains("<title>task")).collect();
        assert_eq!(plans.len(), 2, "{plans:?}");
        assert!(plans[0].contains(PALETTE[0]) && plans[1].contains(PALETTE[1]));
    }

    #[test]
    fn driven_runs_take_their_phase_colour() {
        let svg = picture();
        let driven: Vec<&str> = svg
            .lines()
            .filter(|l| l.contains(r#"stroke-width="2.5""#))
            .collect();
        assert_eq!(driven.len(), 3, "{driven:?}");
        assert!(driven[0].contains(Phase::PathTracking.colour()));
        assert!(driven[1].contains(Phase::CollisionAvoidance.colour()));
        assert!(driven[2].contains(Phase::ConfigurationControl.colour()));
    }
}
