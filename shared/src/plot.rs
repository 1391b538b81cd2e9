//! Pictures of runs, as plain SVG text (feature `plot`): a plan view in the
//! world frame (y up, flipped to SVG's y down) with the map (walls, racks,
//! fixed and moving obstacles, the roadmap graph, stations), a mission's
//! events, pallets, any number of paths each with its label and colour, and
//! a legend below. `forkmesh simulate`, `forkmesh mission` and the fleet's
//! pictures are drawn with it, so a map looks the same in every one.
//!
//! Plain text rather than an SVG crate: the pictures are a few hundred
//! elements of five kinds, and no process that does not draw compiles this.

use crate::config::{EventKind, EventSpec, Geometry};
use crate::geometry::Pose2;
use crate::map::Map;
use std::fmt::Write;

/// A pallet's footprint: the face centre at the pose, `PALLET_DEPTH_M` deep
/// along the heading, `PALLET_WIDTH_M` wide across it.
pub const PALLET_DEPTH_M: f64 = 0.8;
pub const PALLET_WIDTH_M: f64 = 1.2;
/// Colours of successive trucks (or plan revisions), cycled.
pub const PALETTE: [&str; 8] = [
    "#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860", "#da8bc3", "#8c8c8c",
];
/// Colour of a mission's scripted events.
pub const EVENT_COLOUR: &str = "#b22222";

const MARGIN_PX: f64 = 20.0;
const TITLE_PX: f64 = 30.0;
const SUBTITLE_PX: f64 = 22.0;
const LEGEND_ROW_PX: f64 = 18.0;
const LEGEND_COLUMN_PX: f64 = 220.0;

/// The world's extent, in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

impl Default for Bounds {
    fn default() -> Self {
        Self::new()
    }
}

impl Bounds {
    /// Nothing yet: the first finite point sets it.
    pub fn new() -> Self {
        Self {
            x0: f64::INFINITY,
            y0: f64::INFINITY,
            x1: f64::NEG_INFINITY,
            y1: f64::NEG_INFINITY,
        }
    }

    /// Take in a point; a NaN or infinite one is left out.
    pub fn add(&mut self, x: f64, y: f64) {
        if x.is_finite() && y.is_finite() {
            self.x0 = self.x0.min(x);
            self.y0 = self.y0.min(y);
            self.x1 = self.x1.max(x);
            self.y1 = self.y1.max(y);
        }
    }

    pub fn add_all(&mut self, pts: impl IntoIterator<Item = [f64; 2]>) {
        for [x, y] in pts {
            self.add(x, y);
        }
    }

    /// A disk, whole.
    pub fn add_disk(&mut self, x: f64, y: f64, r: f64) {
        self.add(x - r, y - r);
        self.add(x + r, y + r);
    }

    /// The map's walls, racks, via points, stations and start.
    pub fn add_map(&mut self, m: &Map) {
        for s in m.segments() {
            self.add(s[0], s[1]);
            self.add(s[2], s[3]);
        }
        self.add_all(m.via_points.iter().map(|v| [v.x_m, v.y_m]));
        self.add_all(m.stations.iter().map(|s| [s.x_m, s.y_m]));
        self.add(m.start.x_m, m.start.y_m);
    }

    /// Grown by `m` on every side; a 10 m square at the origin when empty.
    pub fn padded(self, m: f64) -> Self {
        if self.x0 > self.x1 || self.y0 > self.y1 {
            return Self {
                x0: 0.0,
                y0: 0.0,
                x1: 10.0,
                y1: 10.0,
            };
        }
        Self {
            x0: self.x0 - m,
            y0: self.y0 - m,
            x1: self.x1 + m,
            y1: self.y1 + m,
        }
    }
}

/// How metres become pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    /// A fixed scale; the picture is as large as the world.
    PxPerM(f64),
    /// The largest scale (at least 1 px/m) that fits the world in this many
    /// pixels; the picture is that wide.
    Fit { width_px: f64, height_px: f64 },
}

/// World (metres, y up) to picture (pixels, y down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    x0: f64,
    y1: f64,
    px_per_m: f64,
    left: f64,
    top: f64,
}

impl View {
    pub fn x(&self, x: f64) -> f64 {
        self.left + (x - self.x0) * self.px_per_m
    }

    pub fn y(&self, y: f64) -> f64 {
        self.top + (self.y1 - y) * self.px_per_m
    }

    /// A length in metres, in pixels.
    pub fn len(&self, m: f64) -> f64 {
        m * self.px_per_m
    }

    /// An SVG `points` list.
    pub fn points(&self, pts: impl IntoIterator<Item = [f64; 2]>) -> String {
        let mut s = String::new();
        for [x, y] in pts {
            if x.is_finite() && y.is_finite() {
                let _ = write!(s, "{:.1},{:.1} ", self.x(x), self.y(y));
            }
        }
        s.trim_end().to_string()
    }
}

/// How a legend entry is drawn: SVG attributes of a short line, a small
/// rectangle or a small disk.
#[derive(Debug, Clone, PartialEq)]
pub enum Mark {
    Line(String),
    Rect(String),
    Disk(String),
}

impl Mark {
    /// A solid line of `colour`, 3 px.
    pub fn line(colour: &str) -> Self {
        Mark::Line(format!(r#"stroke="{colour}" stroke-width="3""#))
    }

    /// A dashed line of `colour`.
    pub fn dashed(colour: &str, width: f64, dash: &str) -> Self {
        Mark::Line(format!(
            r#"stroke="{colour}" stroke-width="{width}" stroke-dasharray="{dash}""#
        ))
    }
}

/// The two ways a pallet is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PalletStyle {
    /// Where it was at the start: a dashed outline.
    Start,
    /// Where it ended: filled.
    End,
}

impl PalletStyle {
    fn attributes(self) -> &'static str {
        match self {
            PalletStyle::Start => {
                r##"fill="none" stroke="#8b6914" stroke-width="1.5" stroke-dasharray="4 2""##
            }
            PalletStyle::End => {
                r##"fill="#d2a04a" fill-opacity="0.6" stroke="#8b6914" stroke-width="1.5""##
            }
        }
    }

    fn label(self) -> &'static str {
        match self {
            PalletStyle::Start => "pallet at the start",
            PalletStyle::End => "pallet at the end",
        }
    }
}

/// One truck's driven path, for [`Plot::trucks`].
#[derive(Debug, Clone, PartialEq)]
pub struct TruckPath {
    /// Its name in the legend (the serial number).
    pub name: String,
    pub points: Vec<[f64; 2]>,
}

/// Where a drawing below the legend goes (the simulator's strip chart).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Panel {
    pub left: f64,
    pub top: f64,
    pub width: f64,
    pub height: f64,
}

/// A picture being drawn: elements go in the order they are drawn (later
/// ones on top), legend entries in the order they are added, once each.
pub struct Plot {
    view: View,
    width: f64,
    map_h: f64,
    head: String,
    body: String,
    legend: Vec<(Mark, String)>,
}

impl Plot {
    /// A picture of `bounds` with a title and, when not empty, a subtitle.
    pub fn new(title: &str, subtitle: &str, bounds: Bounds, scale: Scale) -> Self {
        let b = bounds;
        let (dx, dy) = ((b.x1 - b.x0).max(1e-3), (b.y1 - b.y0).max(1e-3));
        let (px_per_m, map_w) = match scale {
            Scale::PxPerM(s) => (s, dx * s),
            Scale::Fit {
                width_px,
                height_px,
            } => ((width_px / dx).min(height_px / dy).max(1.0), width_px),
        };
        let mut head = format!(
            r##"<text x="{MARGIN_PX}" y="20" font-size="16" font-weight="bold" fill="#222">{}</text>"##,
            escape(title)
        );
        let mut top = TITLE_PX;
        if !subtitle.is_empty() {
            let _ = write!(
                head,
                r##"<text x="{MARGIN_PX}" y="{:.0}" font-size="13" fill="#555">{}</text>"##,
                TITLE_PX + 12.0,
                escape(subtitle)
            );
            top += SUBTITLE_PX;
        }
        Self {
            view: View {
                x0: b.x0,
                y1: b.y1,
                px_per_m,
                left: MARGIN_PX,
                top,
            },
            width: map_w + 2.0 * MARGIN_PX,
            map_h: dy * px_per_m,
            head,
            body: String::new(),
            legend: Vec::new(),
        }
    }

    pub fn view(&self) -> View {
        self.view
    }

    /// Add a legend entry (an entry with the same label is kept once).
    pub fn legend(&mut self, mark: Mark, label: &str) {
        if !self.legend.iter().any(|(_, l)| l == label) {
            self.legend.push((mark, label.to_string()));
        }
    }

    /// A line through world points, with SVG attributes `style`, and a
    /// tooltip when `title` is not empty.
    pub fn polyline(&mut self, pts: impl IntoIterator<Item = [f64; 2]>, style: &str, title: &str) {
        let pts = self.view.points(pts);
        if title.is_empty() {
            let _ = writeln!(
                self.body,
                r#"<polyline points="{pts}" fill="none" {style}/>"#
            );
        } else {
            let _ = writeln!(
                self.body,
                r#"<polyline points="{pts}" fill="none" {style}><title>{}</title></polyline>"#,
                escape(title)
            );
        }
    }

    pub fn polygon(&mut self, pts: impl IntoIterator<Item = [f64; 2]>, style: &str) {
        let pts = self.view.points(pts);
        let _ = writeln!(self.body, r#"<polygon points="{pts}" {style}/>"#);
    }

    pub fn segment(&mut self, a: [f64; 2], b: [f64; 2], style: &str) {
        let v = self.view;
        let _ = writeln!(
            self.body,
            r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" {style}/>"#,
            v.x(a[0]),
            v.y(a[1]),
            v.x(b[0]),
            v.y(b[1])
        );
    }

    /// A disk of radius `r_m` metres.
    pub fn disk(&mut self, c: [f64; 2], r_m: f64, style: &str) {
        let r = self.view.len(r_m);
        self.dot(c, r, style);
    }

    /// A marker of radius `r_px` pixels, whatever the scale.
    pub fn dot(&mut self, c: [f64; 2], r_px: f64, style: &str) {
        let v = self.view;
        let _ = writeln!(
            self.body,
            r#"<circle cx="{:.1}" cy="{:.1}" r="{r_px:.1}" {style}/>"#,
            v.x(c[0]),
            v.y(c[1])
        );
    }

    /// Text at a world point, moved by (dx, dy) pixels (dy down).
    pub fn text(&mut self, at: [f64; 2], dx: f64, dy: f64, text: &str, style: &str) {
        let v = self.view;
        let _ = writeln!(
            self.body,
            r#"<text x="{:.1}" y="{:.1}" {style}>{}</text>"#,
            v.x(at[0]) + dx,
            v.y(at[1]) + dy,
            escape(text)
        );
    }

    /// A grid every `step_m` over the whole plan view, labelled.
    pub fn grid(&mut self, step_m: f64) {
        let v = self.view;
        let (x0, x1) = (v.x0, v.x0 + (self.width - 2.0 * MARGIN_PX) / v.px_per_m);
        let (y1, y0) = (v.y1, v.y1 - self.map_h / v.px_per_m);
        let _ = writeln!(self.body, r##"<g stroke="#e4e4de" stroke-width="1">"##);
        let mut gx = (x0 / step_m).ceil() * step_m;
        while gx <= x1 {
            let _ = writeln!(
                self.body,
                r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}"/>"#,
                v.x(gx),
                v.y(y1),
                v.x(gx),
                v.y(y0)
            );
            gx += step_m;
        }
        let mut gy = (y0 / step_m).ceil() * step_m;
        while gy <= y1 {
            let _ = writeln!(
                self.body,
                r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}"/>"#,
                v.x(x0),
                v.y(gy),
                v.x(x1),
                v.y(gy)
            );
            gy += step_m;
        }
        let _ = writeln!(self.body, "</g>");
        let _ = writeln!(
            self.body,
            r##"<text x="{:.1}" y="{:.1}" font-size="11" fill="#999" text-anchor="end">grid {step_m} m</text>"##,
            v.x(x1) - 6.0,
            v.y(y0) - 6.0
        );
    }

    /// The map: racks, walls, fixed obstacles, the moving ones' tracks, the
    /// roadmap's edges and via points (named), the stations and the start
    /// (named, with their heading).
    pub fn map(&mut self, m: &Map) {
        for r in &m.racks {
            self.polygon(r.points.iter().copied(), r##"fill="#e0e0e0""##);
        }
        for s in m.segments() {
            self.segment(
                [s[0], s[1]],
                [s[2], s[3]],
                r##"stroke="#333" stroke-width="2""##,
            );
        }
        for o in &m.obstacles {
            self.disk([o.x_m, o.y_m], o.r_m, r##"fill="#999""##);
        }
        for o in &m.moving {
            self.polyline(
                o.waypoints.iter().map(|w| [w[0], w[1]]),
                r##"stroke="#999" stroke-dasharray="1 3""##,
                &o.name,
            );
        }
        for [a, b] in &m.edges {
            let node = |n: &str| m.via_points.iter().find(|p| p.name == n);
            if let (Some(a), Some(b)) = (node(a), node(b)) {
                self.segment(
                    [a.x_m, a.y_m],
                    [b.x_m, b.y_m],
                    r##"stroke="#bbb" stroke-width="1""##,
                );
            }
        }
        for p in &m.via_points {
            self.dot([p.x_m, p.y_m], 3.0, r##"fill="#555""##);
            self.text([p.x_m, p.y_m], 5.0, -5.0, &p.name, r##"fill="#555""##);
        }
        for st in m.stations.iter().chain(std::iter::once(&m.start)) {
            let at = [st.x_m, st.y_m];
            let style = r##"stroke="#006400" stroke-width="1.5""##;
            self.dot(at, 4.0, &format!(r#"fill="none" {style}"#));
            let (c, s) = (st.theta_rad.cos(), st.theta_rad.sin());
            self.segment(at, [st.x_m + 0.8 * c, st.y_m + 0.8 * s], style);
            self.text(at, 6.0, 14.0, &st.name, r##"fill="#006400""##);
        }
    }

    /// A mission's scripted events: obstacles as dashed disks, walls as
    /// dashed lines, e-stops as the circle that triggers them; each named.
    pub fn events(&mut self, events: &[EventSpec]) {
        let fill = format!(r#"fill="{EVENT_COLOUR}""#);
        for e in events {
            match e.kind {
                EventKind::Obstacle => {
                    self.disk(
                        [e.x_m, e.y_m],
                        e.r_m,
                        &format!(
                            r#"fill="none" stroke="{EVENT_COLOUR}" stroke-width="1.5" stroke-dasharray="4 3""#
                        ),
                    );
                    self.text([e.x_m + e.r_m, e.y_m + e.r_m], 3.0, 0.0, &e.name, &fill);
                }
                EventKind::Wall => {
                    self.polyline(
                        e.points.iter().copied(),
                        &format!(
                            r#"stroke="{EVENT_COLOUR}" stroke-width="3" stroke-dasharray="6 3""#
                        ),
                        "",
                    );
                    if let Some(&p) = e.points.first() {
                        self.text(p, 4.0, -4.0, &e.name, &fill);
                    }
                }
                EventKind::Estop => {
                    if let Some([x, y, r]) = e.near {
                        self.disk(
                            [x, y],
                            r,
                            &format!(
                                r#"fill="none" stroke="{EVENT_COLOUR}" stroke-dasharray="2 2""#
                            ),
                        );
                        let r_px = self.view.len(r);
                        self.text(
                            [x, y],
                            -r_px,
                            r_px + 12.0,
                            &format!("e-stop: {}", e.name),
                            &fill,
                        );
                    }
                }
            }
        }
        if !events.is_empty() {
            self.legend(Mark::dashed(EVENT_COLOUR, 1.5, "5 3"), "mission events");
        }
    }

    /// A pallet's footprint at face pose (x, y, theta).
    pub fn pallet(&mut self, pose: [f64; 3], style: PalletStyle) {
        self.polygon(pallet_corners(pose), style.attributes());
        let mark = Mark::Rect(style.attributes().replace(r#" stroke-width="1.5""#, ""));
        self.legend(mark, style.label());
    }

    /// One path: a single polyline of `colour`, named in the legend.
    pub fn path(&mut self, label: &str, colour: &str, pts: &[[f64; 2]]) {
        self.polyline(
            pts.iter().copied(),
            &format!(
                r#"stroke="{colour}" stroke-width="2.5" stroke-linejoin="round" stroke-opacity="0.85""#
            ),
            label,
        );
        self.legend(Mark::line(colour), label);
    }

    /// Several trucks' driven paths: one colour per truck (in the order
    /// given, from [`PALETTE`]), each named in the legend.
    pub fn trucks(&mut self, trucks: &[TruckPath]) {
        for (k, t) in trucks.iter().enumerate() {
            self.path(&t.name, PALETTE[k % PALETTE.len()], &t.points);
        }
    }

    /// A driven path whose colour changes along it (by driving direction,
    /// by the sequencer's state): one polyline per run of points of one
    /// colour, each starting at the last point of the run before, so the
    /// path has no gaps. A run takes the colour of its points after the
    /// first.
    pub fn coloured_path(&mut self, pts: &[([f64; 2], &str)], width: f64) {
        let mut i = 0;
        while i + 1 < pts.len() {
            let colour = pts[i + 1].1;
            let mut j = i + 1;
            while j + 1 < pts.len() && pts[j + 1].1 == colour {
                j += 1;
            }
            self.polyline(
                pts[i..=j].iter().map(|p| p.0),
                &format!(r#"stroke="{colour}" stroke-width="{width}" stroke-linejoin="round""#),
                "",
            );
            i = j;
        }
    }

    /// A truck's outline at `pose` (body, fork tines, the rear wheel at
    /// its steering angle), the body with SVG attributes `style`.
    pub fn vehicle(&mut self, g: &Geometry, pose: Pose2, steer_rad: f64, style: &str) {
        let hw = g.width_m / 2.0;
        let body = [
            (g.front_m, hw),
            (g.front_m, -hw),
            (-g.rear_m, -hw),
            (-g.rear_m, hw),
        ];
        self.polygon(
            body.map(|(x, y)| {
                let (wx, wy) = pose.to_world(x, y);
                [wx, wy]
            }),
            style,
        );
        let world = |x: f64, y: f64| {
            let (wx, wy) = pose.to_world(x, y);
            [wx, wy]
        };
        for side in [-0.3 * hw, 0.3 * hw] {
            self.segment(
                world(g.front_m, side),
                world(g.front_m + g.fork_length_m, side),
                r##"stroke="#555" stroke-opacity="0.6" stroke-width="3""##,
            );
        }
        let [cx, cy] = world(-g.wheelbase_m, 0.0);
        let a = pose.theta + steer_rad;
        let (dx, dy) = (0.15 * a.cos(), 0.15 * a.sin());
        self.segment(
            [cx - dx, cy - dy],
            [cx + dx, cy + dy],
            r##"stroke="#111" stroke-width="4""##,
        );
    }

    /// The picture.
    pub fn finish(self) -> String {
        self.finish_with(0.0, |_, _| {})
    }

    /// The picture with a drawing of `height_px` below the legend (raw SVG
    /// elements written by `draw` into the panel it is given).
    pub fn finish_with(self, height_px: f64, draw: impl FnOnce(&mut String, Panel)) -> String {
        let map_bottom = self.view.top + self.map_h;
        let columns = ((self.width - 2.0 * MARGIN_PX) / LEGEND_COLUMN_PX)
            .floor()
            .max(1.0) as usize;
        let rows = self.legend.len().div_ceil(columns);
        let legend_top = map_bottom + MARGIN_PX;
        let panel = Panel {
            left: MARGIN_PX,
            top: legend_top + rows as f64 * LEGEND_ROW_PX + MARGIN_PX,
            width: self.width - 2.0 * MARGIN_PX,
            height: height_px,
        };
        let height = if height_px > 0.0 {
            panel.top + height_px + 30.0
        } else {
            panel.top
        };
        let width = self.width;
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.0} {height:.0}" font-family="Helvetica, Arial, sans-serif" font-size="11">"#
        );
        let _ = writeln!(s, r##"<rect width="100%" height="100%" fill="#fbfbf8"/>"##);
        let _ = writeln!(s, "{}", self.head);
        s.push_str(&self.body);
        for (k, (mark, label)) in self.legend.iter().enumerate() {
            let x = MARGIN_PX + (k % columns) as f64 * LEGEND_COLUMN_PX;
            let y = legend_top + (k / columns) as f64 * LEGEND_ROW_PX;
            match mark {
                Mark::Line(style) => {
                    let _ = write!(
                        s,
                        r#"<line x1="{x:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" {style}/>"#,
                        y + 5.0,
                        x + 24.0,
                        y + 5.0
                    );
                }
                Mark::Rect(style) => {
                    let _ = write!(
                        s,
                        r#"<rect x="{:.1}" y="{y:.1}" width="16" height="10" {style}/>"#,
                        x + 4.0
                    );
                }
                Mark::Disk(style) => {
                    let _ = write!(
                        s,
                        r#"<circle cx="{:.1}" cy="{:.1}" r="6" {style}/>"#,
                        x + 12.0,
                        y + 5.0
                    );
                }
            }
            let _ = writeln!(
                s,
                r##"<text x="{:.1}" y="{:.1}" fill="#333">{}</text>"##,
                x + 30.0,
                y + 9.0,
                escape(label)
            );
        }
        if height_px > 0.0 {
            draw(&mut s, panel);
        }
        s.push_str("</svg>\n");
        s
    }
}

/// The corners of a pallet's footprint at face pose `p` (x, y, theta).
pub fn pallet_corners(p: [f64; 3]) -> [[f64; 2]; 4] {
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

/// A structural XML check (no XML crate in the tree): every tag is
/// closed in order, attributes are quoted, text has no bare `<` or `&`
/// outside an entity, and there is one root. Returns the elements' names.
/// For the tests of the pictures drawn with this module.
pub fn check_xml(s: &str) -> Result<Vec<String>, String> {
    let mut open: Vec<String> = Vec::new();
    let mut names = Vec::new();
    let mut roots = 0;
    let mut rest = s.trim();
    while !rest.is_empty() {
        if let Some(tag) = rest.strip_prefix('<') {
            let end = tag.find('>').ok_or("a tag is not closed")?;
            let inner = &tag[..end];
            rest = &tag[end + 1..];
            if let Some(name) = inner.strip_prefix('/') {
                let top = open.pop().ok_or(format!("</{name}> closes nothing"))?;
                if top != name.trim() {
                    return Err(format!("</{name}> closes <{top}>"));
                }
                continue;
            }
            let self_closing = inner.ends_with('/');
            let inner = inner.trim_end_matches('/');
            let name = inner.split_whitespace().next().ok_or("an empty tag")?;
            let attrs = &inner[name.len()..];
            // name="value" pairs, each value quoted.
            let mut a = attrs.trim();
            while !a.is_empty() {
                let eq = a.find("=\"").ok_or(format!("<{name}>: unquoted {a}"))?;
                let key = a[..eq].trim();
                if key.is_empty() || key.contains(char::is_whitespace) {
                    return Err(format!("<{name}>: bad attribute name `{key}`"));
                }
                let after = &a[eq + 2..];
                let close = after.find('"').ok_or(format!("<{name}>: open quote"))?;
                check_text(&after[..close])?;
                a = after[close + 1..].trim_start();
            }
            if open.is_empty() {
                roots += 1;
            }
            names.push(name.to_string());
            if !self_closing {
                open.push(name.to_string());
            }
        } else {
            let end = rest.find('<').unwrap_or(rest.len());
            if open.is_empty() && !rest[..end].trim().is_empty() {
                return Err("text outside the root".into());
            }
            check_text(&rest[..end])?;
            rest = &rest[end..];
        }
    }
    if let Some(top) = open.pop() {
        return Err(format!("<{top}> is not closed"));
    }
    if roots != 1 {
        return Err(format!("{roots} roots"));
    }
    Ok(names)
}

fn check_text(t: &str) -> Result<(), String> {
    if t.contains('<') {
        return Err(format!("a bare < in `{t}`"));
    }
    for (i, _) in t.match_indices('&') {
        let ent = &t[i..];
        if !["&amp;", "&lt;", "&gt;", "&quot;"]
            .iter()
            .any(|e| ent.starts_with(e))
        {
            return Err(format!("a bare & in `{t}`"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The repository's warehouse (its outer wall from (0, 0) to (30, 18)).
    fn map() -> Map {
        let file =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/maps/warehouse.toml");
        Map::load(&file).unwrap()
    }

    fn plot(m: &Map) -> Plot {
        let mut b = Bounds::new();
        b.add_map(m);
        Plot::new("t <&> \"q\"", "", b.padded(0.5), Scale::PxPerM(30.0))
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

    fn three_trucks() -> Vec<TruckPath> {
        ["fm01", "fm02", "fm03"]
            .iter()
            .enumerate()
            .map(|(k, name)| TruckPath {
                name: name.to_string(),
                points: vec![[1.0, 1.0 + k as f64], [5.0, 2.0], [9.0, 3.0 + k as f64]],
            })
            .collect()
    }

    #[test]
    fn a_picture_with_every_element_is_well_formed_xml() {
        let m = map();
        let mut p = plot(&m);
        p.grid(1.0);
        p.map(&m);
        p.events(&[
            event(EventKind::Obstacle),
            event(EventKind::Wall),
            event(EventKind::Estop),
        ]);
        p.trucks(&three_trucks());
        p.coloured_path(
            &[
                ([1.0, 1.0], "#111"),
                ([2.0, 1.0], "#111"),
                ([3.0, 1.0], "#222"),
            ],
            2.5,
        );
        p.pallet([9.0, 3.0, 0.0], PalletStyle::Start);
        p.pallet([4.0, 4.0, 1.0], PalletStyle::End);
        let mount = crate::config::Mount {
            x_m: 0.0,
            y_m: 0.0,
            theta_rad: 0.0,
        };
        let g = Geometry {
            wheelbase_m: 1.2,
            radius_m: 1.0,
            front_m: 0.3,
            rear_m: 1.5,
            width_m: 1.0,
            fork_length_m: 1.2,
            lrf_mount: mount,
            nav200_mount: mount,
        };
        p.vehicle(
            &g,
            Pose2::new(2.0, 2.0, 0.3),
            0.1,
            r##"fill="none" stroke="#333""##,
        );
        let svg = p.finish_with(100.0, |s, panel| {
            let _ = writeln!(
                s,
                r##"<rect x="{}" y="{}" width="{}" height="{}" fill="#fff"/>"##,
                panel.left, panel.top, panel.width, panel.height
            );
        });
        let names = check_xml(&svg).unwrap_or_else(|e| panic!("{e}\n{svg}"));
        assert_eq!(names[0], "svg");
        for kind in [
            "polyline", "polygon", "circle", "line", "text", "rect", "title",
        ] {
            assert!(names.iter().any(|n| n == kind), "no <{kind}>");
        }
        // Names are escaped, in text and in tooltips.
        assert!(svg.contains("t &lt;&amp;&gt; &quot;q&quot;"));
        assert!(svg.contains("box &lt;&amp;&gt;") && !svg.contains("<&>"));
        for label in [">v1<", ">v2<", ">drop<", ">home<", "mission events"] {
            assert!(svg.contains(label), "{label} missing");
        }
        // Broken pictures are found: the check can fail.
        assert!(check_xml("<svg><g></svg>").is_err());
        assert!(check_xml("<svg x=1/>").is_err());
        assert!(check_xml("<svg>a < b</svg>").is_err());
        assert!(check_xml("<svg/><svg/>").is_err());
    }

    #[test]
    fn y_points_up_and_the_pallet_extends_along_its_heading() {
        let b = Bounds {
            x0: 0.0,
            y0: 0.0,
            x1: 10.0,
            y1: 10.0,
        };
        let v = Plot::new("t", "", b, Scale::PxPerM(30.0)).view();
        assert!(v.y(9.0) < v.y(1.0), "north is up");
        assert!(v.x(9.0) > v.x(1.0), "east is right");
        assert_eq!(v.y(10.0), TITLE_PX, "the top of the world under the title");
        assert_eq!(v.y(0.0) - v.y(1.0), 30.0);
        let with_subtitle = Plot::new("t", "s", b, Scale::PxPerM(30.0)).view();
        assert_eq!(with_subtitle.y(10.0), TITLE_PX + SUBTITLE_PX);
        let c = pallet_corners([0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        // Across the heading: 1.2 m wide; along it: 0.8 m deep, away from the face.
        assert!((c[0][0] - -0.6).abs() < 1e-12 && (c[1][0] - 0.6).abs() < 1e-12);
        assert!((c[2][1] - 0.8).abs() < 1e-12 && (c[3][1] - 0.8).abs() < 1e-12);
    }

    #[test]
    fn three_trucks_three_polylines_a_colour_each_and_a_legend_naming_every_truck() {
        let m = map();
        let mut p = plot(&m);
        p.map(&m);
        let trucks = three_trucks();
        p.trucks(&trucks);
        let p_view = p.view();
        let svg = p.finish();
        check_xml(&svg).unwrap();
        let lines: Vec<&str> = svg.lines().filter(|l| l.starts_with("<polyline")).collect();
        assert_eq!(lines.len(), 3, "one polyline per truck: {lines:?}");
        for (k, t) in trucks.iter().enumerate() {
            let mine: Vec<_> = lines
                .iter()
                .filter(|l| l.contains(&format!("<title>{}</title>", t.name)))
                .collect();
            assert_eq!(mine.len(), 1, "{}", t.name);
            assert!(mine[0].contains(PALETTE[k]));
            // The three points as given, in the picture's frame.
            let v = p_view;
            let want = v.points(t.points.iter().copied());
            assert!(
                mine[0].contains(&format!(r#"points="{want}""#)),
                "{}",
                mine[0]
            );
            let legend = format!(r##"fill="#333">{}</text>"##, t.name);
            assert!(svg.contains(&legend), "legend names {}", t.name);
        }
        let colours: std::collections::BTreeSet<_> = (0..3).map(|k| PALETTE[k]).collect();
        assert_eq!(colours.len(), 3, "a colour per truck");
    }

    #[test]
    fn a_coloured_path_is_one_polyline_per_run_joined_end_to_start() {
        let m = map();
        let mut p = plot(&m);
        let (a, b) = ("#aaaaaa", "#bbbbbb");
        let pts = [
            ([1.0, 1.0], a),
            ([2.0, 1.0], a),
            ([3.0, 1.0], b),
            ([4.0, 1.0], a),
            ([5.0, 1.0], a),
        ];
        p.coloured_path(&pts, 2.5);
        let svg = p.finish();
        let runs: Vec<&str> = svg.lines().filter(|l| l.starts_with("<polyline")).collect();
        assert_eq!(runs.len(), 3, "{runs:?}");
        assert!(runs[0].contains(a) && runs[1].contains(b) && runs[2].contains(a));
        // x0 = -0.5 m, 30 px/m, 20 px margin: x = 2 m at 95 px, 3 m at 125 px.
        assert!(runs[1].contains("\"95.0,") && runs[2].contains("\"125.0,"));
    }
}
