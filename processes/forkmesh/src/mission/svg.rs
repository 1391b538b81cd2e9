//! A picture of a mission run, as plain SVG text: the map, the mission's
//! events, every plan revision's travel path, the driven path coloured by
//! the sequencer's state, the pallet where it started and where it ended.
//! World y points up; SVG's points down, so y is flipped.

use super::summary::{DrivenPoint, PlannedPath, Pose};
use shared::config::{EventKind, EventSpec};
use shared::map::Map;
use shared::msg::SeqState;
use std::fmt::Write;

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

/// A pallet's footprint: the face centre at the pose, `PALLET_DEPTH_M` deep
/// along the heading, `PALLET_WIDTH_M` wide across it.
const PALLET_DEPTH_M: f64 = 0.8;
const PALLET_WIDTH_M: f64 = 1.2;
const PX_PER_M: f64 = 30.0;
const MARGIN_PX: f64 = 20.0;
const TITLE_PX: f64 = 30.0;
const LEGEND_ROW_PX: f64 = 18.0;
const LEGEND_COLUMN_PX: f64 = 190.0;
/// Colours of successive plan revisions.
const PLAN_COLOURS: [&str; 4] = ["#4c72b0", "#dd8452", "#55a868", "#c44e52"];

/// World to picture.
struct View {
    x0: f64,
    y1: f64,
}

impl View {
    fn x(&self, x: f64) -> f64 {
        MARGIN_PX + (x - self.x0) * PX_PER_M
    }

    fn y(&self, y: f64) -> f64 {
        TITLE_PX + (self.y1 - y) * PX_PER_M
    }

    fn points(&self, pts: impl IntoIterator<Item = [f64; 2]>) -> String {
        let mut s = String::new();
        for [x, y] in pts {
            let _ = write!(s, "{:.1},{:.1} ", self.x(x), self.y(y));
        }
        s.trim_end().to_string()
    }
}

/// Text safe inside an XML element or attribute.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            c => out.push(c),
        }
    }
    out
}

/// The corners of a pallet's footprint at face pose `p`.
fn pallet_corners(p: Pose) -> [[f64; 2]; 4] {
    let (c, s) = (p[2].cos(), p[2].sin());
    let (ux, uy) = (c * PALLET_DEPTH_M, s * PALLET_DEPTH_M);
    let (nx, ny) = (-s * PALLET_WIDTH_M / 2.0, c * PALLET_WIDTH_M / 2.0);
    [
        [p[0] + nx, p[1] + ny],
        [p[0] - nx, p[1] - ny],
        [p[0] - nx + ux, p[1] - ny + uy],
        [p[0] + nx + ux, p[1] + ny + uy],
    ]
}

/// The world's extent: walls, racks, stations, via points, what was driven.
fn bounds(scene: &Scene) -> (f64, f64, f64, f64) {
    let m = scene.map;
    let mut pts: Vec<[f64; 2]> = m
        .segments()
        .iter()
        .flat_map(|s| [[s[0], s[1]], [s[2], s[3]]])
        .collect();
    pts.extend(m.via_points.iter().map(|v| [v.x_m, v.y_m]));
    pts.extend(m.stations.iter().map(|s| [s.x_m, s.y_m]));
    pts.push([m.start.x_m, m.start.y_m]);
    pts.extend(scene.driven.iter().map(|p| [p.x_m, p.y_m]));
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for [x, y] in pts
        .into_iter()
        .filter(|p| p[0].is_finite() && p[1].is_finite())
    {
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        return (0.0, 0.0, 10.0, 10.0);
    }
    (x0 - 0.5, y0 - 0.5, x1 + 0.5, y1 + 0.5)
}

pub fn render(scene: &Scene) -> String {
    let (x0, y0, x1, y1) = bounds(scene);
    let view = View { x0, y1 };
    let width = 2.0 * MARGIN_PX + (x1 - x0) * PX_PER_M;
    let map_bottom = view.y(y0);
    let legend = legend_entries(scene);
    let columns = ((width - 2.0 * MARGIN_PX) / LEGEND_COLUMN_PX)
        .floor()
        .max(1.0) as usize;
    let rows = legend.len().div_ceil(columns);
    let height = map_bottom + MARGIN_PX + rows as f64 * LEGEND_ROW_PX + MARGIN_PX;

    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.0} {height:.0}" font-family="sans-serif" font-size="11">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{MARGIN_PX}" y="20" font-size="14" font-weight="bold">{}</text>"#,
        escape(&scene.title)
    );
    draw_map(&mut s, &view, scene.map);
    draw_events(&mut s, &view, scene.events);
    draw_plans(&mut s, &view, scene.plans);
    draw_driven(&mut s, &view, scene.driven);
    for &p in &scene.pallets_start {
        let _ = writeln!(
            s,
            r##"<polygon points="{}" fill="none" stroke="#8b6914" stroke-width="1.5" stroke-dasharray="4 2"/>"##,
            view.points(pallet_corners(p))
        );
    }
    for &p in &scene.pallets_final {
        let _ = writeln!(
            s,
            r##"<polygon points="{}" fill="#d2a04a" fill-opacity="0.6" stroke="#8b6914" stroke-width="1.5"/>"##,
            view.points(pallet_corners(p))
        );
    }
    draw_legend(&mut s, map_bottom + MARGIN_PX, columns, &legend);
    s.push_str("</svg>\n");
    s
}

fn draw_map(s: &mut String, v: &View, m: &Map) {
    for r in &m.racks {
        let _ = writeln!(
            s,
            r##"<polygon points="{}" fill="#e0e0e0"/>"##,
            v.points(r.points.iter().copied())
        );
    }
    for seg in m.segments() {
        let _ = writeln!(
            s,
            r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#333" stroke-width="2"/>"##,
            v.x(seg[0]),
            v.y(seg[1]),
            v.x(seg[2]),
            v.y(seg[3])
        );
    }
    for o in &m.obstacles {
        let _ = writeln!(
            s,
            r##"<circle cx="{:.1}" cy="{:.1}" r="{:.1}" fill="#999"/>"##,
            v.x(o.x_m),
            v.y(o.y_m),
            o.r_m * PX_PER_M
        );
    }
    for o in &m.moving {
        let track = o.waypoints.iter().map(|w| [w[0], w[1]]);
        let _ = writeln!(
            s,
            r##"<polyline points="{}" fill="none" stroke="#999" stroke-dasharray="1 3"/>"##,
            v.points(track)
        );
    }
    for [a, b] in &m.edges {
        let node = |n: &str| m.via_points.iter().find(|p| p.name == n);
        if let (Some(a), Some(b)) = (node(a), node(b)) {
            let _ = writeln!(
                s,
                r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#bbb" stroke-width="1"/>"##,
                v.x(a.x_m),
                v.y(a.y_m),
                v.x(b.x_m),
                v.y(b.y_m)
            );
        }
    }
    for p in &m.via_points {
        let (x, y) = (v.x(p.x_m), v.y(p.y_m));
        let _ = writeln!(
            s,
            r##"<circle cx="{x:.1}" cy="{y:.1}" r="3" fill="#555"/><text x="{:.1}" y="{:.1}" fill="#555">{}</text>"##,
            x + 5.0,
            y - 5.0,
            escape(&p.name)
        );
    }
    let start = std::iter::once(&m.start);
    for st in m.stations.iter().chain(start) {
        let (x, y) = (v.x(st.x_m), v.y(st.y_m));
        let (hx, hy) = (
            v.x(st.x_m + 0.8 * st.theta_rad.cos()),
            v.y(st.y_m + 0.8 * st.theta_rad.sin()),
        );
        let _ = writeln!(
            s,
            r##"<circle cx="{x:.1}" cy="{y:.1}" r="4" fill="none" stroke="#006400" stroke-width="1.5"/><line x1="{x:.1}" y1="{y:.1}" x2="{hx:.1}" y2="{hy:.1}" stroke="#006400" stroke-width="1.5"/><text x="{:.1}" y="{:.1}" fill="#006400">{}</text>"##,
            x + 6.0,
            y + 14.0,
            escape(&st.name)
        );
    }
}

fn draw_events(s: &mut String, v: &View, events: &[EventSpec]) {
    const EVENT: &str = "#b22222";
    for e in events {
        match e.kind {
            EventKind::Obstacle => {
                let _ = writeln!(
                    s,
                    r##"<circle cx="{:.1}" cy="{:.1}" r="{:.1}" fill="none" stroke="{EVENT}" stroke-width="1.5" stroke-dasharray="4 3"/><text x="{:.1}" y="{:.1}" fill="{EVENT}">{}</text>"##,
                    v.x(e.x_m),
                    v.y(e.y_m),
                    e.r_m * PX_PER_M,
                    v.x(e.x_m + e.r_m) + 3.0,
                    v.y(e.y_m + e.r_m),
                    escape(&e.name)
                );
            }
            EventKind::Wall => {
                let _ = writeln!(
                    s,
                    r##"<polyline points="{}" fill="none" stroke="{EVENT}" stroke-width="3" stroke-dasharray="6 3"/>"##,
                    v.points(e.points.iter().copied())
                );
                if let Some(p) = e.points.first() {
                    let _ = writeln!(
                        s,
                        r##"<text x="{:.1}" y="{:.1}" fill="{EVENT}">{}</text>"##,
                        v.x(p[0]) + 4.0,
                        v.y(p[1]) - 4.0,
                        escape(&e.name)
                    );
                }
            }
            EventKind::Estop => {
                if let Some([x, y, r]) = e.near {
                    let _ = writeln!(
                        s,
                        r##"<circle cx="{:.1}" cy="{:.1}" r="{:.1}" fill="none" stroke="{EVENT}" stroke-dasharray="2 2"/><text x="{:.1}" y="{:.1}" fill="{EVENT}">e-stop: {}</text>"##,
                        v.x(x),
                        v.y(y),
                        r * PX_PER_M,
                        v.x(x) - r * PX_PER_M,
                        v.y(y) + r * PX_PER_M + 12.0,
                        escape(&e.name)
                    );
                }
            }
        }
    }
}

fn draw_plans(s: &mut String, v: &View, plans: &[PlannedPath]) {
    let mut revisions: Vec<(u32, u32)> = plans.iter().map(|p| (p.task_id, p.revision)).collect();
    revisions.dedup();
    for p in plans {
        let k = revisions
            .iter()
            .position(|&r| r == (p.task_id, p.revision))
            .unwrap_or(0);
        let _ = writeln!(
            s,
            r##"<polyline points="{}" fill="none" stroke="{}" stroke-width="1" stroke-dasharray="5 3"><title>task {} revision {}</title></polyline>"##,
            v.points(p.points.iter().copied()),
            PLAN_COLOURS[k % PLAN_COLOURS.len()],
            p.task_id,
            p.revision
        );
    }
}

fn draw_driven(s: &mut String, v: &View, driven: &[DrivenPoint]) {
    // One polyline per run of points in one phase; each starts at the last
    // point of the run before, so the path has no gaps.
    let mut i = 0;
    while i + 1 < driven.len() {
        let phase = Phase::of(driven[i + 1].state);
        let mut j = i + 1;
        while j + 1 < driven.len() && Phase::of(driven[j + 1].state) == phase {
            j += 1;
        }
        let _ = writeln!(
            s,
            r##"<polyline points="{}" fill="none" stroke="{}" stroke-width="2.5" stroke-linejoin="round"/>"##,
            v.points(driven[i..=j].iter().map(|p| [p.x_m, p.y_m])),
            phase.colour()
        );
        i = j;
    }
}

/// How one legend entry is drawn.
enum Mark {
    Line(&'static str),
    Dashed(&'static str),
    Pallet { filled: bool },
}

fn legend_entries(scene: &Scene) -> Vec<(Mark, String)> {
    let mut out: Vec<(Mark, String)> = Phase::ALL
        .iter()
        .map(|p| (Mark::Line(p.colour()), p.label().to_string()))
        .collect();
    out.push((
        Mark::Dashed(PLAN_COLOURS[0]),
        "planned (per revision)".into(),
    ));
    if !scene.events.is_empty() {
        out.push((Mark::Dashed("#b22222"), "mission events".into()));
    }
    out.push((Mark::Pallet { filled: false }, "pallet at the start".into()));
    out.push((Mark::Pallet { filled: true }, "pallet at the end".into()));
    out
}

fn draw_legend(s: &mut String, top: f64, columns: usize, entries: &[(Mark, String)]) {
    for (k, (mark, label)) in entries.iter().enumerate() {
        let x = MARGIN_PX + (k % columns) as f64 * LEGEND_COLUMN_PX;
        let y = top + (k / columns) as f64 * LEGEND_ROW_PX;
        match mark {
            Mark::Line(c) => {
                let _ = write!(
                    s,
                    r##"<line x1="{x:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{c}" stroke-width="3"/>"##,
                    y + 5.0,
                    x + 24.0,
                    y + 5.0
                );
            }
            Mark::Dashed(c) => {
                let _ = write!(
                    s,
                    r##"<line x1="{x:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{c}" stroke-width="1.5" stroke-dasharray="5 3"/>"##,
                    y + 5.0,
                    x + 24.0,
                    y + 5.0
                );
            }
            Mark::Pallet { filled } => {
                let style = if *filled {
                    r##"fill="#d2a04a" fill-opacity="0.6" stroke="#8b6914""##
                } else {
                    r##"fill="none" stroke="#8b6914" stroke-dasharray="4 2""##
                };
                let _ = write!(
                    s,
                    r#"<rect x="{:.1}" y="{y:.1}" width="16" height="10" {style}/>"#,
                    x + 4.0
                );
            }
        }
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}">{}</text>"#,
            x + 30.0,
            y + 9.0,
            escape(label)
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map() -> Map {
        let text = r#"
name = "t"
start = { name = "home", x_m = 1.0, y_m = 1.0, theta_rad = 0.0 }
walls = [{ name = "box", points = [[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]] }]
racks = [{ name = "r", points = [[3.0, 3.0], [6.0, 3.0], [6.0, 4.0], [3.0, 4.0]] }]
obstacles = [{ x_m = 8.0, y_m = 5.0, r_m = 0.3 }]
via_points = [{ name = "v1", x_m = 1.0, y_m = 1.0 }, { name = "v2", x_m = 8.0, y_m = 1.0 }]
edges = [["v1", "v2"]]
stations = [{ name = "drop", x_m = 9.0, y_m = 3.0, theta_rad = 0.0 }]
"#;
        let src = shared::config::Source::from_text(std::path::Path::new("t.toml"), text);
        src.parse(&[]).unwrap()
    }

    fn event(kind: EventKind) -> EventSpec {
        EventSpec {
            kind,
            name: "box <&>".into(),
            at_s: None,
            near: Some([5.0, 1.0, 1.0]),
            x_m: 6.0,
            y_m: 1.0,
            r_m: 0.4,
            points: vec![[7.0, 0.0], [7.0, 2.0]],
            for_s: Some(2.0),
            reset_after_s: None,
        }
    }

    fn picture() -> String {
        let map = map();
        let events = [
            event(EventKind::Obstacle),
            event(EventKind::Wall),
            event(EventKind::Estop),
        ];
        let plans = [PlannedPath {
            task_id: 1,
            revision: 1,
            points: vec![[1.0, 1.0], [8.0, 1.0], [9.0, 3.0]],
        }];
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
            pallets_start: vec![[9.0, 3.0, 0.0]],
            pallets_final: vec![[4.0, 4.0, -std::f64::consts::FRAC_PI_2]],
        })
    }

    #[test]
    fn the_picture_is_one_svg_element_with_labels() {
        let svg = picture();
        assert!(svg.starts_with("<svg"), "{svg}");
        assert!(svg.trim_end().ends_with("</svg>"));
        for label in [
            ">v1<",
            ">v2<",
            ">drop<",
            ">home<",
            "path tracking",
            "fault / paused",
        ] {
            assert!(svg.contains(label), "{label} missing");
        }
        assert!(svg.contains("box &lt;&amp;&gt;"), "names are escaped");
        assert!(!svg.contains("<&>"));
        assert_eq!(svg.matches("<svg").count(), 1);
        assert_eq!(svg.matches("<polygon").count(), 3, "a rack and two pallets");
    }

    #[test]
    fn driven_runs_join_and_take_their_phase_colour() {
        let svg = picture();
        let driven: Vec<&str> = svg
            .lines()
            .filter(|l| l.contains(r#"stroke-width="2.5""#))
            .collect();
        assert_eq!(driven.len(), 3, "{driven:?}");
        assert!(driven[0].contains(Phase::PathTracking.colour()));
        assert!(driven[1].contains(Phase::CollisionAvoidance.colour()));
        // Each run starts where the one before ended (x0 = -0.5 m, 30 px/m,
        // 20 px margin: x = 2 m at 95 px, 3 m at 125 px).
        assert!(driven[1].contains("\"95.0,") && driven[2].contains("\"125.0,"));
    }

    #[test]
    fn y_points_up_and_the_pallet_extends_along_its_heading() {
        let v = View { x0: 0.0, y1: 10.0 };
        assert!(v.y(9.0) < v.y(1.0));
        let c = pallet_corners([0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        // Across the heading: 1.2 m wide; along it: 0.8 m deep, away from the face.
        assert!((c[0][0] - -0.6).abs() < 1e-12 && (c[1][0] - 0.6).abs() < 1e-12);
        assert!((c[2][1] - 0.8).abs() < 1e-12 && (c[3][1] - 0.8).abs() < 1e-12);
    }
}
