//! Foxglove's well-known schemas, JSON-encoded: what a forkmesh payload
//! looks like in Foxglove with no plugin. Pure: payloads in, JSON out.
//!
//! Foxglove recognises a channel by its schema name (`foxglove.LaserScan`)
//! whatever the encoding; JSON (schema encoding `jsonschema`, message
//! encoding `json`) needs no code generation and any MCAP reader decodes it
//! (docs/recording.md says why not protobuf).

use base64::Engine;
use serde_json::{Value, json};
use shared::msg::{
    Frame, Pallet, Plan, Pose, Scan, SeqState, SequencerState, SimTruth, StepKind, text,
};

/// The frame of the map (world) and of the vehicle.
pub const MAP_FRAME: &str = "map";
pub const VEHICLE_FRAME: &str = "base_link";
pub const TRUTH_FRAME: &str = "truth";
pub const LASER_FRAME: &str = "laser";
pub const CAMERA_FRAME: &str = "camera";

/// Foxglove's log levels (foxglove.Log.level).
pub mod level {
    pub const INFO: u8 = 2;
    pub const WARNING: u8 = 3;
    pub const ERROR: u8 = 4;
}

/// The Foxglove channels the recorder writes: topic, schema name.
pub const CHANNELS: [(&str, &str); 8] = [
    ("/pose", "foxglove.PoseInFrame"),
    ("/truth", "foxglove.PoseInFrame"),
    ("/tf", "foxglove.FrameTransform"),
    ("/scan", "foxglove.LaserScan"),
    ("/camera", "foxglove.RawImage"),
    ("/fsm", "foxglove.Log"),
    ("/plan", "foxglove.SceneUpdate"),
    ("/pallet", "foxglove.SceneUpdate"),
];

/// A message of a Foxglove channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Native {
    pub topic: &'static str,
    pub json: Value,
}

/// Foxglove time from nanoseconds.
pub fn time(ns: u64) -> Value {
    json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

fn yaw(theta_rad: f64) -> Value {
    let h = theta_rad / 2.0;
    json!({ "x": 0.0, "y": 0.0, "z": h.sin(), "w": h.cos() })
}

fn pose2(x_m: f64, y_m: f64, theta_rad: f64) -> Value {
    json!({ "position": { "x": x_m, "y": y_m, "z": 0.0 }, "orientation": yaw(theta_rad) })
}

/// resource/pose: the fix as a pose in the map, and (when valid) the
/// map -> base_link transform that places the laser and the camera.
pub fn pose(p: &Pose, wall_ns: u64) -> Vec<Native> {
    let mut out = vec![Native {
        topic: "/pose",
        json: json!({
            "timestamp": time(wall_ns),
            "frame_id": MAP_FRAME,
            "pose": pose2(p.x_m, p.y_m, p.theta_rad),
        }),
    }];
    if p.valid {
        out.push(transform(
            wall_ns,
            MAP_FRAME,
            VEHICLE_FRAME,
            p.x_m,
            p.y_m,
            p.theta_rad,
        ));
    }
    out
}

/// A planar transform parent -> child.
pub fn transform(
    wall_ns: u64,
    parent: &str,
    child: &str,
    x_m: f64,
    y_m: f64,
    theta_rad: f64,
) -> Native {
    Native {
        topic: "/tf",
        json: json!({
            "timestamp": time(wall_ns),
            "parent_frame_id": parent,
            "child_frame_id": child,
            "translation": { "x": x_m, "y": y_m, "z": 0.0 },
            "rotation": yaw(theta_rad),
        }),
    }
}

/// sim/truth: where the simulated vehicle really is.
pub fn truth(t: &SimTruth, wall_ns: u64) -> Vec<Native> {
    vec![
        Native {
            topic: "/truth",
            json: json!({
                "timestamp": time(wall_ns),
                "frame_id": MAP_FRAME,
                "pose": pose2(t.x_m, t.y_m, t.theta_rad),
            }),
        },
        transform(wall_ns, MAP_FRAME, TRUTH_FRAME, t.x_m, t.y_m, t.theta_rad),
    ]
}

/// URG range values below this are error codes, not distances.
pub const URG_MIN_MM: u16 = 20;

/// resource/scan as foxglove.LaserScan in the laser's frame: one range per
/// step, in metres; an error code (or a scan that is not valid) reads 0,
/// which Foxglove draws at the sensor itself.
pub fn scan(s: &Scan, wall_ns: u64) -> Native {
    let n = usize::from(s.count).min(s.ranges_mm.len());
    let n = if n == 0 { s.ranges_mm.len() } else { n };
    let valid = s.is_valid();
    let ranges: Vec<f64> = s.ranges_mm[..n]
        .iter()
        .map(|&r| {
            if valid && r >= URG_MIN_MM {
                f64::from(r) / 1000.0
            } else {
                0.0
            }
        })
        .collect();
    let start = f64::from(s.angle_min_rad);
    let end = start + f64::from(s.angle_step_rad) * (n.saturating_sub(1)) as f64;
    Native {
        topic: "/scan",
        json: json!({
            "timestamp": time(wall_ns),
            "frame_id": LASER_FRAME,
            "pose": pose2(0.0, 0.0, 0.0),
            "start_angle": start,
            "end_angle": end,
            "ranges": ranges,
            "intensities": [],
        }),
    }
}

/// sim/frame as a grey foxglove.RawImage, every `scale`-th pixel of every
/// `scale`-th row (`scale` >= 1; 1 keeps the full image).
pub fn image(f: &Frame, wall_ns: u64, scale: usize) -> Native {
    let scale = scale.max(1);
    let (w, h) = (
        (f.width as usize).min(shared::msg::FRAME_WIDTH),
        (f.height as usize).min(shared::msg::FRAME_HEIGHT),
    );
    let (ow, oh) = (w.div_ceil(scale), h.div_ceil(scale));
    let mut data = Vec::with_capacity(ow * oh);
    for row in (0..h).step_by(scale) {
        let line = &f.pixels[row * w..row * w + w];
        data.extend(line.iter().step_by(scale));
    }
    Native {
        topic: "/camera",
        json: json!({
            "timestamp": time(wall_ns),
            "frame_id": CAMERA_FRAME,
            "width": ow,
            "height": oh,
            "encoding": "mono8",
            "step": ow,
            "data": base64::engine::general_purpose::STANDARD.encode(&data),
        }),
    }
}

/// A log line.
pub fn log(wall_ns: u64, level: u8, name: &str, message: String) -> Native {
    Native {
        topic: "/fsm",
        json: json!({
            "timestamp": time(wall_ns),
            "level": level,
            "message": message,
            "name": name,
            "file": "",
            "line": 0,
        }),
    }
}

/// sequencer/state: a log line per transition (`previous` is the count of
/// transitions of the last one logged; None at the first sample, which is
/// logged too).
pub fn fsm(s: &SequencerState, wall_ns: u64, previous: Option<u64>) -> Option<Native> {
    if previous == Some(s.transitions) {
        return None;
    }
    let state = SeqState::try_from(s.state).map_or("?", SeqState::label);
    let from = SeqState::try_from(s.previous).map_or("?", SeqState::label);
    let reason = text(&s.reason);
    let level = match SeqState::try_from(s.state) {
        Ok(SeqState::Fault | SeqState::Failed) => level::ERROR,
        Ok(SeqState::CollisionAvoidance | SeqState::Paused) => level::WARNING,
        _ => level::INFO,
    };
    let mut message = format!(
        "{from} -> {state} (task {}, step {})",
        s.task_id, s.step_index
    );
    if !reason.is_empty() {
        message += &format!(": {reason}");
    }
    Some(log(wall_ns, level, "sequencer", message))
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({ "r": r, "g": g, "b": b, "a": a })
}

fn entity(
    wall_ns: u64,
    id: &str,
    lines: Vec<Value>,
    cubes: Vec<Value>,
    texts: Vec<Value>,
) -> Value {
    json!({
        "timestamp": time(wall_ns),
        "frame_id": MAP_FRAME,
        "id": id,
        "lifetime": time(0),
        "frame_locked": false,
        "metadata": [],
        "arrows": [], "cubes": cubes, "spheres": [], "cylinders": [],
        "lines": lines, "triangles": [], "texts": texts, "models": [],
    })
}

/// deliberative/plan as a scene: one line strip per step through its via
/// points to its goal (travel blue, the others orange), and the step's kind
/// as a text at its goal.
pub fn plan(p: &Plan, wall_ns: u64) -> Native {
    let mut lines = Vec::new();
    let mut texts = Vec::new();
    for step in p.steps() {
        let n = usize::from(step.via_count).min(step.via_x_m.len());
        let mut points: Vec<Value> = (0..n)
            .map(|i| json!({ "x": step.via_x_m[i], "y": step.via_y_m[i], "z": 0.0 }))
            .collect();
        points.push(json!({ "x": step.goal_x_m, "y": step.goal_y_m, "z": 0.0 }));
        // Drawn as recorded: a kind byte that names nothing is labelled "?".
        let kind = StepKind::try_from(step.kind);
        let c = if kind == Ok(StepKind::Travel) {
            color(0.2, 0.4, 1.0, 1.0)
        } else {
            color(1.0, 0.6, 0.1, 1.0)
        };
        lines.push(json!({
            "type": 0,
            "pose": pose2(0.0, 0.0, 0.0),
            "thickness": 0.05,
            "scale_invariant": false,
            "points": points,
            "color": c,
            "colors": [],
            "indices": [],
        }));
        texts.push(json!({
            "pose": pose2(step.goal_x_m, step.goal_y_m, 0.0),
            "billboard": true,
            "font_size": 14.0,
            "scale_invariant": true,
            "color": color(1.0, 1.0, 1.0, 1.0),
            "text": StepKind::label_of(step.kind),
        }));
    }
    Native {
        topic: "/plan",
        json: json!({ "deletions": [], "entities": [entity(wall_ns, "plan", lines, vec![], texts)] }),
    }
}

/// Nominal pallet size (1.2 m x 0.8 m x 0.15 m), for the picture only.
const PALLET_SIZE_M: (f64, f64, f64) = (0.8, 1.2, 0.15);

/// resource/pallet: the pallet the camera measured, as a box.
pub fn pallet(p: &Pallet, wall_ns: u64) -> Native {
    let cubes = if p.valid {
        vec![json!({
            "pose": {
                "position": { "x": p.x_m, "y": p.y_m, "z": p.z_m + PALLET_SIZE_M.2 / 2.0 },
                "orientation": yaw(p.theta_rad),
            },
            "size": { "x": PALLET_SIZE_M.0, "y": PALLET_SIZE_M.1, "z": PALLET_SIZE_M.2 },
            "color": color(0.8, 0.6, 0.3, 0.8),
        })]
    } else {
        vec![]
    };
    Native {
        topic: "/pallet",
        json: json!({ "deletions": [], "entities": [entity(wall_ns, "pallet", vec![], cubes, vec![])] }),
    }
}

/// A closed or open polyline in the map plane.
fn polyline(points: &[[f64; 2]], closed: bool, thickness: f64, c: Value) -> Value {
    json!({
        "type": if closed { 1 } else { 0 },
        "pose": pose2(0.0, 0.0, 0.0),
        "thickness": thickness,
        "scale_invariant": false,
        "points": points.iter().map(|p| json!({ "x": p[0], "y": p[1], "z": 0.0 })).collect::<Vec<_>>(),
        "color": c,
        "colors": [],
        "indices": [],
    })
}

fn label(x_m: f64, y_m: f64, text: &str) -> Value {
    json!({
        "pose": pose2(x_m, y_m, 0.3),
        "billboard": true,
        "font_size": 12.0,
        "scale_invariant": true,
        "color": color(0.9, 0.9, 0.9, 1.0),
        "text": text,
    })
}

/// The map as a scene (frame `map`): walls grey and racks brown as line
/// loops, the roadmap (via points joined by its edges) as thin lines with
/// the via points' names, the stations as short arrows of their heading
/// with their names, the map's fixed obstacles as cubes.
pub fn map_scene(map: &shared::map::Map, wall_ns: u64) -> Native {
    let mut lines: Vec<Value> = map
        .walls
        .iter()
        .map(|w| polyline(&w.points, true, 0.05, color(0.6, 0.6, 0.6, 1.0)))
        .chain(
            map.racks
                .iter()
                .map(|r| polyline(&r.points, true, 0.05, color(0.6, 0.4, 0.2, 1.0))),
        )
        .collect();
    let via = |name: &str| {
        map.via_points
            .iter()
            .find(|v| v.name == name)
            .map(|v| [v.x_m, v.y_m])
    };
    for [a, b] in &map.edges {
        if let (Some(a), Some(b)) = (via(a), via(b)) {
            lines.push(polyline(&[a, b], false, 0.02, color(0.3, 0.8, 0.3, 0.6)));
        }
    }
    let mut texts: Vec<Value> = map
        .via_points
        .iter()
        .map(|v| label(v.x_m, v.y_m, &v.name))
        .collect();
    for s in &map.stations {
        let tip = [
            s.x_m + 0.5 * s.theta_rad.cos(),
            s.y_m + 0.5 * s.theta_rad.sin(),
        ];
        lines.push(polyline(
            &[[s.x_m, s.y_m], tip],
            false,
            0.06,
            color(1.0, 0.9, 0.2, 1.0),
        ));
        texts.push(label(s.x_m, s.y_m, &s.name));
    }
    let cubes = map
        .obstacles
        .iter()
        .map(|o| {
            json!({
                "pose": pose2(o.x_m, o.y_m, 0.0),
                "size": { "x": 2.0 * o.r_m, "y": 2.0 * o.r_m, "z": 1.0 },
                "color": color(0.9, 0.2, 0.2, 0.6),
            })
        })
        .collect();
    Native {
        topic: "/map",
        json: json!({ "deletions": [], "entities": [entity(wall_ns, "map", lines, cubes, texts)] }),
    }
}

/// The vehicle's outline (frame `base_link`, so it follows `/tf`): the body
/// from its rear bumper to its front and the fork's two tines ahead.
pub fn vehicle_scene(g: &shared::config::Geometry, wall_ns: u64) -> Native {
    // rear_m is the distance back to the rear bumper.
    let (f, r, w) = (g.front_m, -g.rear_m, g.width_m / 2.0);
    let body = polyline(
        &[[r, -w], [f, -w], [f, w], [r, w]],
        true,
        0.04,
        color(0.2, 0.7, 1.0, 1.0),
    );
    let tine = |y: f64| {
        polyline(
            &[[f, y], [f + g.fork_length_m, y]],
            false,
            0.08,
            color(0.9, 0.9, 0.9, 1.0),
        )
    };
    let mut e = entity(
        wall_ns,
        "vehicle",
        vec![body, tine(-0.3), tine(0.3)],
        vec![],
        vec![],
    );
    e["frame_id"] = json!(VEHICLE_FRAME);
    e["frame_locked"] = json!(true);
    Native {
        topic: "/vehicle",
        json: json!({ "deletions": [], "entities": [e] }),
    }
}

/// The JSON schema of a Foxglove schema name, as Foxglove publishes them
/// (the fields forkmesh writes; Foxglove reads by the schema's name).
pub fn schema(name: &str) -> Value {
    let num = json!({ "type": "number" });
    let time = json!({ "type": "object", "properties": {
        "sec": { "type": "integer", "minimum": 0 }, "nsec": { "type": "integer", "minimum": 0 } } });
    let vec3 = json!({ "type": "object", "properties": { "x": num, "y": num, "z": num } });
    let quat =
        json!({ "type": "object", "properties": { "x": num, "y": num, "z": num, "w": num } });
    let pose = json!({ "type": "object", "properties": { "position": vec3, "orientation": quat } });
    let string = json!({ "type": "string" });
    let props = match name {
        "foxglove.PoseInFrame" => json!({ "timestamp": time, "frame_id": string, "pose": pose }),
        "foxglove.FrameTransform" => json!({
            "timestamp": time, "parent_frame_id": string, "child_frame_id": string,
            "translation": vec3, "rotation": quat }),
        "foxglove.LaserScan" => json!({
            "timestamp": time, "frame_id": string, "pose": pose,
            "start_angle": num, "end_angle": num,
            "ranges": { "type": "array", "items": num },
            "intensities": { "type": "array", "items": num } }),
        "foxglove.RawImage" => json!({
            "timestamp": time, "frame_id": string, "width": { "type": "integer" },
            "height": { "type": "integer" }, "encoding": string, "step": { "type": "integer" },
            "data": { "type": "string", "contentEncoding": "base64" } }),
        "foxglove.Log" => json!({
            "timestamp": time, "level": { "type": "integer", "enum": [0, 1, 2, 3, 4, 5] },
            "message": string, "name": string, "file": string, "line": { "type": "integer" } }),
        "foxglove.SceneUpdate" => json!({
            "deletions": { "type": "array", "items": { "type": "object" } },
            "entities": { "type": "array", "items": { "type": "object" } } }),
        _ => json!({}),
    };
    json!({ "title": name, "type": "object", "properties": props })
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::msg::{SCAN_STEPS, scan_flags};

    #[test]
    fn a_valid_pose_gives_a_pose_and_the_vehicle_transform() {
        let p = Pose {
            x_m: 3.0,
            y_m: -1.5,
            theta_rad: std::f64::consts::FRAC_PI_2,
            valid: true,
            ..Pose::default()
        };
        let out = pose(&p, 1_500_000_000);
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].topic, "/pose");
        assert_eq!(out[0].json["pose"]["position"]["x"], 3.0);
        assert_eq!(out[0].json["timestamp"]["sec"], 1);
        assert_eq!(out[0].json["timestamp"]["nsec"], 500_000_000);
        let w = out[0].json["pose"]["orientation"]["w"].as_f64().unwrap();
        assert!((w - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        assert_eq!(out[1].json["child_frame_id"], VEHICLE_FRAME);
        let invalid = Pose { valid: false, ..p };
        assert_eq!(pose(&invalid, 0).len(), 1, "no transform from a lost fix");
    }

    #[test]
    fn a_scan_has_one_range_per_step_in_metres_and_error_codes_read_zero() {
        let mut s = Scan::zeroed();
        s.count = SCAN_STEPS as u16;
        s.flags = scan_flags::VALID;
        s.angle_min_rad = -2.0;
        s.angle_step_rad = 0.006;
        s.ranges_mm = [1234; SCAN_STEPS];
        s.ranges_mm[5] = 7; // an URG error code
        let j = scan(&s, 0).json;
        let ranges = j["ranges"].as_array().unwrap();
        assert_eq!(ranges.len(), SCAN_STEPS);
        assert_eq!(ranges[0], 1.234);
        assert_eq!(ranges[5], 0.0);
        let end = j["end_angle"].as_f64().unwrap();
        assert!((end - (-2.0 + 0.006 * 681.0)).abs() < 1e-4, "{end}");
        s.flags = 0;
        let j = scan(&s, 0).json;
        assert!(j["ranges"].as_array().unwrap().iter().all(|r| r == 0.0));
    }

    #[test]
    fn an_image_is_downscaled_by_sampling() {
        let mut f = Frame {
            stamp_ns: 0,
            seq: 0,
            width: shared::msg::FRAME_WIDTH as u32,
            height: shared::msg::FRAME_HEIGHT as u32,
            pixels: [0; shared::msg::FRAME_WIDTH * shared::msg::FRAME_HEIGHT],
        };
        f.pixels[shared::msg::FRAME_WIDTH * 4 + 8] = 200;
        let j = image(&f, 0, 4).json;
        assert_eq!(
            (j["width"].as_u64(), j["height"].as_u64()),
            (Some(160), Some(120))
        );
        let data = base64::engine::general_purpose::STANDARD
            .decode(j["data"].as_str().unwrap())
            .unwrap();
        assert_eq!(data.len(), 160 * 120);
        assert_eq!(data[160 + 2], 200);
        assert_eq!(data.iter().filter(|&&b| b != 0).count(), 1);
    }

    #[test]
    fn the_outline_runs_from_the_rear_bumper_to_the_tines_tips() {
        let cfg = shared::config::VehicleConfig::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config/vehicle.toml"),
        )
        .unwrap();
        let g = &cfg.geometry;
        let n = vehicle_scene(g, 5);
        let e = &n.json["entities"][0];
        assert_eq!(e["frame_id"], VEHICLE_FRAME);
        let xs: Vec<f64> = e["lines"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|l| l["points"].as_array().unwrap().iter())
            .map(|p| p["x"].as_f64().unwrap())
            .collect();
        let min = xs.iter().copied().fold(f64::INFINITY, f64::min);
        let max = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(min, -g.rear_m);
        assert_eq!(max, g.front_m + g.fork_length_m);
    }

    #[test]
    fn the_fsm_logs_each_transition_once() {
        let mut s = SequencerState {
            state: SeqState::PathTracking as u8,
            previous: SeqState::Planning as u8,
            transitions: 3,
            ..SequencerState::default()
        };
        let first = fsm(&s, 0, None).expect("the first sample is logged");
        assert!(
            first.json["message"]
                .as_str()
                .unwrap()
                .starts_with("planning -> path-tracking")
        );
        assert_eq!(first.json["level"], level::INFO);
        assert!(fsm(&s, 0, Some(3)).is_none());
        s.state = SeqState::Fault as u8;
        s.transitions = 4;
        assert_eq!(fsm(&s, 0, Some(3)).unwrap().json["level"], level::ERROR);
    }

    #[test]
    fn every_channel_has_a_schema_with_its_fields() {
        for (topic, name) in CHANNELS {
            let s = schema(name);
            assert!(
                s["properties"].as_object().is_some_and(|p| !p.is_empty()),
                "{topic}: {name}"
            );
        }
    }
}
