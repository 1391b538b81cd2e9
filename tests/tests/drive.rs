//! `forkmesh drive` moves the fork only when told to: without `--fork` it
//! holds the fork at the height the PLC measures, and with no vehicle state
//! to measure it from it refuses to drive rather than command a height.

use harness::TestMesh;
use shared::msg::MotorCommand;
use shared::topics;
use std::time::{Duration, Instant};

/// Hole 7 of issue 11. Before: `drive` without `--fork` commanded fork
/// height 0: a fork raised to 0.3 m (as under a carried load) came down at
/// the fork's full speed while the truck jogged. After: it stays where it
/// was measured before the first command.
#[test]
fn drive_without_fork_holds_the_fork_where_it_is() {
    let mut t = TestMesh::new("drive_fork");
    t.start_sim().spawn("plc-bridge");
    let obs = t.observer();
    let vehicle = obs.subscriber(topics::VEHICLE).unwrap();
    t.wait_for(Duration::from_secs(20), "no vehicle state", || {
        vehicle.latest().unwrap()
    });
    t.spawn_args(
        "lift",
        &["drive", "--v", "0", "--fork", "0.3", "--for", "4"],
    );
    let lifted = t.wait_for(Duration::from_secs(10), "the fork did not rise", || {
        vehicle.latest().unwrap().filter(|v| v.fork_m > 0.28)
    });
    t.wait_exit("lift", Duration::from_secs(10))
        .expect("the lift did not end");
    t.spawn_args("jog", &["drive", "--v", "0.3", "--for", "2"]);
    let start = Instant::now();
    let (mut lowest, mut fastest) = (lifted.fork_m, 0.0f64);
    while start.elapsed() < Duration::from_secs(3) {
        if let Some(v) = vehicle.latest().unwrap() {
            lowest = lowest.min(v.fork_m);
            fastest = fastest.max(v.speed_mps);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let status = t
        .wait_exit("jog", Duration::from_secs(5))
        .expect("the jog did not end");
    assert!(status.success(), "{}", t.log("jog"));
    assert!(
        fastest > 0.1,
        "the truck did not move ({fastest} m/s)\n{}",
        t.logs()
    );
    assert!(
        lowest > lifted.fork_m - 0.02,
        "the fork went down from {:.3} m to {lowest:.3} m\n{}",
        lifted.fork_m,
        t.log("jog")
    );
}

/// Hole 7 of issue 11, no measurement. Before: with no PLC bridge (no
/// resource/vehicle) `drive` published commands with fork height 0. After:
/// it refuses and publishes nothing.
#[test]
fn drive_without_fork_and_without_vehicle_state_refuses() {
    let mut t = TestMesh::new("drive_nostate");
    let obs = t.observer();
    let commands = obs.subscriber(topics::MOTOR_COMMAND).unwrap();
    t.spawn_args("jog", &["drive", "--v", "0.3", "--for", "1"]);
    let status = t
        .wait_exit("jog", Duration::from_secs(10))
        .expect("drive did not end");
    let log = t.log("jog");
    assert!(!status.success(), "{log}");
    assert!(
        log.contains("resource/vehicle") && log.contains("fork"),
        "{log}"
    );
    let sent: Vec<MotorCommand> = commands.drain().unwrap();
    assert!(sent.is_empty(), "commands sent: {sent:?}");
}
