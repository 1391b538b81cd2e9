//! What comes from the environment is checked before it is used:
//! `FORKMESH_PREFIX` before anything is created or removed with it, and
//! every `FORKMESH_SET` entry is said in the log or refused. And what a
//! process is built from: it compiles only what it uses (`cargo tree`).

use harness::TestMesh;

/// Hole 12 of issue 11. Before: `FORKMESH_PREFIX` went unchecked into the
/// checkpoint folder's `remove_dir_all` (the supervisor clears it first
/// thing): a prefix that is an absolute path, or climbs out with `..`,
/// removed that folder (here a test folder), before
/// iceoryx2 refused the name. After: it is refused, naming the variable,
/// and the folder is still there.
#[test]
fn a_domain_prefix_that_is_a_path_is_refused_before_anything_is_removed() {
    let t = TestMesh::new("launch_prefix");
    // The checkpoint folder is `<state_dir>/<prefix without its last _>`.
    let victim = t.dir.join("victim");
    std::fs::create_dir_all(&victim).unwrap();
    std::fs::write(victim.join("keep"), b"not the mesh's").unwrap();
    let state = harness::repo_root().join("target/forkmesh/state");
    let up = "../".repeat(state.components().count() - 1);
    let absolute = format!("{}_", victim.display());
    let relative = format!("{up}{}_", victim.strip_prefix("/").unwrap().display());
    for prefix in [absolute, relative] {
        let prefix = prefix.as_str();
        let out = t
            .command(&["up", "--sim"], "up")
            .env("FORKMESH_PREFIX", prefix)
            .status()
            .unwrap();
        let log = t.log("up");
        assert!(!out.success(), "{log}");
        assert!(log.contains("FORKMESH_PREFIX"), "{log}");
        assert!(victim.join("keep").exists(), "{prefix}: removed\n{log}");
    }
}

/// Hole 12 of issue 11, overrides. Before: `FORKMESH_SET` entries were
/// applied without a word, and one for a file that does not exist
/// (`vehicel:limits.v_max_mps=0.5`) was dropped without a word. After: each
/// applied entry is logged with the value it replaces, and an entry for an
/// unknown file is refused.
#[test]
fn forkmesh_set_entries_are_reported_and_unknown_files_refused() {
    let mut t = TestMesh::new("launch_set");
    t.set("limits.v_max_mps=0.5");
    let out = t.command(&["clean"], "clean").status().unwrap();
    let log = t.log("clean");
    assert!(out.success(), "{log}");
    assert!(
        log.contains("FORKMESH_SET") && log.contains("limits.v_max_mps = 0.5"),
        "{log}"
    );
    t.set("vehicel:limits.v_max_mps=0.5");
    let out = t.command(&["clean"], "clean").status().unwrap();
    let log = t.log("clean");
    assert!(!out.success(), "{log}");
    assert!(log.contains("vehicel"), "{log}");
}

/// The crates of `package`'s normal dependency tree, by name in the order
/// `cargo tree --offline` prints them (the package first), as resolved for
/// that package alone.
fn cargo_tree(package: &str, more: &[&str]) -> Vec<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .current_dir(harness::repo_root())
        .args(["tree", "--offline", "-e", "normal", "--prefix", "none"])
        .args(["--format", "{p}", "-p", package])
        .args(more)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "cargo tree -p {package}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_string)
        .collect()
}

/// Issue 13: the sequencer and the deliberative layer (and the other
/// processes that talk to no device) compile neither the serial line nor a
/// device codec (serialport, rmodbus), nor the latency statistics
/// (hdrhistogram), nor the log files' subscriber: shared's features
/// `devices`, `stats` and `logging` are off for them, and they do not take
/// forkmesh-codecs. A driver shows that the check sees these crates where
/// they are.
#[test]
fn processes_that_talk_to_no_device_compile_no_device_codec() {
    const NOT_FOR_THEM: [&str; 5] = [
        "serialport",
        "forkmesh-codecs",
        "rmodbus",
        "hdrhistogram",
        "tracing-subscriber",
    ];
    for package in [
        "forkmesh-sequencer",
        "forkmesh-deliberative",
        "forkmesh-supervisor",
        "forkmesh-action",
        "forkmesh-contracts",
    ] {
        let deps = cargo_tree(package, &[]);
        assert!(deps.iter().any(|d| d == "iceoryx2"), "{package}: {deps:?}");
        let found: Vec<_> = NOT_FOR_THEM
            .iter()
            .filter(|c| deps.iter().any(|d| d == *c))
            .collect();
        assert!(found.is_empty(), "{package} compiles {found:?}");
    }
    // A driver compiles the serial line and its own device's codec: the
    // laser's no Modbus.
    let lrf = cargo_tree("forkmesh-lrf", &[]);
    for c in ["serialport", "forkmesh-codecs", "hdrhistogram"] {
        assert!(
            lrf.iter().any(|d| d == c),
            "forkmesh-lrf: no {c} in {lrf:?}"
        );
    }
    assert!(!lrf.iter().any(|d| d == "rmodbus"), "{lrf:?}");
    let bridge = cargo_tree("forkmesh-plc-bridge", &[]);
    assert!(bridge.iter().any(|d| d == "rmodbus"), "{bridge:?}");
    // The vehicle model is the simulator's and the action layer's (its
    // offline simulator) alone; the configuration and the geometry are
    // crates of their own, and the configuration needs no iceoryx2 port.
    for package in [
        "forkmesh-sequencer",
        "forkmesh-deliberative",
        "forkmesh-supervisor",
    ] {
        let deps = cargo_tree(package, &[]);
        assert!(
            !deps.iter().any(|d| d == "forkmesh-model"),
            "{package}: {deps:?}"
        );
    }
    assert!(
        cargo_tree("forkmesh-sim", &[])
            .iter()
            .any(|d| d == "forkmesh-model")
    );
    let config = cargo_tree("forkmesh-config", &["--depth", "1"]);
    assert_eq!(
        config,
        [
            "forkmesh-config",
            "forkmesh-contracts",
            "serde",
            "thiserror",
            "toml",
            "tracing"
        ]
    );
    assert_eq!(
        cargo_tree("forkmesh-geometry", &["--depth", "1"]),
        ["forkmesh-geometry", "nalgebra", "serde"]
    );
    // The codecs are bytes in, values out: no iceoryx2, no serial line.
    let codecs = cargo_tree("forkmesh-codecs", &["--depth", "1", "--all-features"]);
    assert_eq!(
        codecs,
        [
            "forkmesh-codecs",
            "arbitrary",
            "forkmesh-contracts",
            "rmodbus",
            "thiserror"
        ]
    );
    // The contracts crate depends on iceoryx2 and serde only (and serde's
    // helper for the scan's 682 ranges).
    let direct = cargo_tree("forkmesh-contracts", &["--depth", "1"]);
    assert_eq!(
        direct,
        ["forkmesh-contracts", "iceoryx2", "serde", "serde-big-array"]
    );
}

/// The features `shared` is compiled with for `package` alone.
fn shared_features(package: &str) -> Vec<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .current_dir(harness::repo_root())
        .args(["tree", "--offline", "-e", "normal", "--prefix", "none"])
        .args(["--format", "{p} [{f}]", "-p", package])
        .output()
        .unwrap();
    assert!(out.status.success(), "cargo tree -p {package}");
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.starts_with("forkmesh-shared "))
        .unwrap_or_else(|| panic!("{package} does not use shared: {text}"));
    let inner = &line[line.rfind('[').unwrap() + 1..line.rfind(']').unwrap()];
    inner
        .split(',')
        .filter(|f| !f.is_empty())
        .map(str::to_string)
        .collect()
}

/// Issue 13: the simulator's renderer is not compiled into the camera
/// process (the camera takes it for its tests only), and the pictures'
/// module (shared's feature `plot`) only into what draws: `forkmesh
/// simulate` (the action crate) and the forkmesh binary.
#[test]
fn the_renderer_and_the_plots_are_compiled_only_where_they_are_drawn() {
    let camera = cargo_tree("forkmesh-camera", &[]);
    assert!(
        !camera.iter().any(|d| d == "forkmesh-render"),
        "the camera process compiles the renderer: {camera:?}"
    );
    let sim = cargo_tree("forkmesh-sim", &[]);
    assert!(sim.iter().any(|d| d == "forkmesh-render"), "{sim:?}");
    for package in [
        "forkmesh-sequencer",
        "forkmesh-deliberative",
        "forkmesh-supervisor",
        "forkmesh-camera",
        "forkmesh-sim",
    ] {
        let f = shared_features(package);
        assert!(!f.iter().any(|f| f == "plot"), "{package}: {f:?}");
    }
    for package in ["forkmesh-action", "forkmesh"] {
        let f = shared_features(package);
        assert!(f.iter().any(|f| f == "plot"), "{package}: {f:?}");
    }
}
