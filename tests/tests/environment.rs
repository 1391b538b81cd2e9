//! What comes from the environment is checked before it is used:
//! `FORKMESH_PREFIX` before anything is created or removed with it, and
//! every `FORKMESH_SET` entry is said in the log or refused.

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
