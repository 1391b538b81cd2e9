//! `forkmesh view` against a third-party Foxglove WebSocket client
//! (tests/thirdparty/foxglove_ws_client.py: the PyPI `websockets` client and
//! `foxglove-websocket`'s protocol types, no forkmesh code): a simulator and
//! the NAV200 driver publish, the client subscribes to /pose and decodes
//! poses equal to what a subscriber of resource/pose saw, while a second
//! client that stops reading loses its own frames and nobody else's.

use harness::TestMesh;
use harness::pyenv::{ChildGuard, python, thirdparty_dir};
use serde_json::Value as Json;
use shared::topics;
use std::io::{Read, Write};
use std::process::{Command, Stdio};
use std::thread::JoinHandle;
use std::time::Duration;

/// Poses the first client collects.
const POSES: usize = 30;

/// Start the client with `args`; its stdout and stderr once it exits.
fn client(url: &str, args: &[&str]) -> (ChildGuard, JoinHandle<String>, JoinHandle<String>) {
    let mut cmd = Command::new(python());
    cmd.arg(thirdparty_dir().join("foxglove_ws_client.py"))
        .arg(url)
        .args(args)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = ChildGuard(Some(cmd.spawn().expect("spawn the Foxglove client")));
    let (out, err) = child.collect_output();
    (child, out, err)
}

/// Wait for a client's exit; its JSON.
fn result(
    t: &TestMesh,
    (mut child, out, err): (ChildGuard, JoinHandle<String>, JoinHandle<String>),
    tick: &mut impl FnMut(),
) -> Json {
    let status = child
        .wait_timeout(Duration::from_secs(120), tick)
        .expect("the client finishes within 120 s");
    let (out, err) = (out.join().unwrap(), err.join().unwrap());
    let json: Json = serde_json::from_str(out.trim())
        .unwrap_or_else(|e| panic!("foxglove_ws_client.py: {e}: {out:?}\n{err}\n{}", t.logs()));
    assert!(
        status.success() && json["ok"] == true,
        "foxglove_ws_client.py: {status}: {}\n{err}\n{}",
        json["error"],
        t.logs()
    );
    json
}

/// The address the view logged, `ws://127.0.0.1:PORT`.
fn listening(t: &TestMesh) -> String {
    t.wait_for(Duration::from_secs(30), "the view did not start", || {
        let log = t.log("view");
        let at = log.find("listening on ws://")? + "listening on ".len();
        log[at..].split_whitespace().next().map(str::to_string)
    })
}

#[test]
fn a_foxglove_client_subscribes_and_decodes_the_poses_the_mesh_publishes() {
    let mut t = TestMesh::new("view");
    t.start_sim().spawn("nav200");
    // Port 0: the kernel's free port, which the view logs.
    t.spawn_args(
        "view",
        &["view", "--bind", "127.0.0.1:0", "--outbox-kib", "32"],
    );
    let url = listening(&t);
    assert!(url.starts_with("ws://127.0.0.1:"), "{url}");
    let port: u16 = url.rsplit(':').next().unwrap().parse().unwrap();

    // A client that does not offer the subprotocol is refused.
    let mut raw = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    raw.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        raw,
        "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    )
    .unwrap();
    let mut answer = String::new();
    let _ = raw.read_to_string(&mut answer);
    assert!(answer.starts_with("HTTP/1.1 400"), "{answer:?}");

    // What a subscriber of resource/pose sees meanwhile.
    let observer = t.observer();
    let poses = observer.subscriber(topics::POSE).unwrap();
    let mut seen: Vec<shared::msg::Pose> = Vec::new();
    let mut watch = || seen.extend(poses.drain().unwrap());

    // A client that subscribes to everything and then reads nothing for
    // 15 s, through a small receive buffer (the kernel's buffers held about
    // 600 KB of its frames, its 32 KiB outbox the next; then the oldest go);
    // then the one that reads.
    let slow = client(
        &url,
        &[
            "--subscribe",
            "all",
            "--stall",
            "15",
            "--recv-buffer",
            "16384",
        ],
    );
    std::thread::sleep(Duration::from_millis(500));
    let fast = client(
        &url,
        &["--subscribe", "/pose", "--poses", &POSES.to_string()],
    );
    let fast = result(&t, fast, &mut watch);
    let slow = result(&t, slow, &mut watch);
    watch();

    // The handshake, serverInfo and the recorder's channels with their schemas.
    assert_eq!(fast["subprotocol"], "foxglove.websocket.v1");
    assert_eq!(fast["server_info"]["op"], "serverInfo");
    let channels = fast["channels"].as_array().unwrap();
    let advertised: Vec<(&str, &str)> = channels
        .iter()
        .map(|c| {
            (
                c["topic"].as_str().unwrap(),
                c["schemaName"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(advertised, recorder::foxglove::CHANNELS, "{channels:?}");
    for c in channels {
        assert_eq!(
            (&c["encoding"], &c["schemaEncoding"]),
            (&"json".into(), &"jsonschema".into())
        );
        let schema: Json = serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
        assert_eq!(schema["title"], c["schemaName"], "{c}");
    }
    assert_eq!(fast["errors"], serde_json::json!([]), "{fast}");

    // Every pose decoded is a fix the NAV200 driver published, bit for bit.
    let decoded = fast["poses"].as_array().unwrap();
    assert!(decoded.len() >= POSES, "{} poses", decoded.len());
    assert_eq!(
        fast["received"].as_object().unwrap().len(),
        1,
        "{}",
        fast["received"]
    );
    for p in decoded {
        let (x, y) = (p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap());
        let bits = (p["x_bits"].as_u64(), p["y_bits"].as_u64());
        let fix = seen
            .iter()
            .find(|s| bits == (Some(s.x_m.to_bits()), Some(s.y_m.to_bits())))
            .unwrap_or_else(|| {
                let near = seen.iter().min_by(|a, b| {
                    let d = |s: &&shared::msg::Pose| (s.x_m - x).hypot(s.y_m - y);
                    d(a).total_cmp(&d(b))
                });
                panic!(
                    "pose {p} is no fix of resource/pose ({} seen; nearest {near:?})",
                    seen.len()
                )
            });
        let yaw = p["yaw"].as_f64().unwrap();
        assert!(
            (yaw - fix.theta_rad).abs() < 1e-9,
            "{yaw} against {}",
            fix.theta_rad
        );
        assert_eq!(p["frame_id"], "map");
        assert_eq!(
            p["stamp_ns"], p["frame_ts_ns"],
            "messageData's timestamp is the message's"
        );
    }
    assert!(
        seen.iter().any(|s| s.x_m.abs() + s.y_m.abs() > 0.1),
        "the vehicle's fixes are not all at the origin"
    );
    assert_eq!(fast["after_unsubscribe"], 0, "poses after the unsubscribe");

    // The slow client lost frames of its own; the one that read lost none.
    let log = t.log("view");
    let dropped = |client: &Json| -> Option<u64> {
        let peer = format!("(127.0.0.1:{}) left: ", client["local_port"]);
        log.lines().filter(|l| l.contains(&peer)).find_map(|l| {
            let at = l.find(" frames sent, ")? + " frames sent, ".len();
            l[at..].split_whitespace().next()?.parse().ok()
        })
    };
    let clients: Vec<&str> = log.lines().filter(|l| l.contains(") left: ")).collect();
    assert_eq!(clients.len(), 2, "{log}");
    assert!(slow["received"]["/truth"].as_u64() > Some(0), "{slow}");
    assert!(
        dropped(&slow).is_some_and(|d| d > 0),
        "the slow client\n{log}"
    );
    assert_eq!(dropped(&fast), Some(0), "the client that read\n{log}");
    eprintln!(
        "pose latency (debug build): {}\n{}",
        fast["pose_latency_ns"],
        clients.join("\n")
    );

    t.signal("view", libc::SIGTERM);
    let exit = t.wait_exit("view", Duration::from_secs(20));
    assert!(
        exit.is_some_and(|s| s.success()),
        "the view: {exit:?}\n{}",
        t.log("view")
    );
    assert!(t.log("view").contains("view stopped"), "{}", t.log("view"));
}
