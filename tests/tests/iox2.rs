//! `forkmesh iox2-config`: the iceoryx2 config it writes has the vehicle's
//! domain as its prefix, and the upstream `iox2` tool (where it is
//! installed) sees a running simulator's services with it and nothing from
//! the repository's root.

use harness::{TestMesh, repo_root};
use std::path::PathBuf;
use std::process::Command;

/// `iox2` on PATH, or installed into target/iox2 (`cargo install
/// iceoryx2-cli --root target/iox2`).
fn iox2() -> Option<PathBuf> {
    let local = repo_root().join("target/iox2/bin/iox2");
    if local.exists() {
        return Some(local);
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join("iox2"))
        .find(|p| p.exists())
}

fn service_list(iox2: &PathBuf, dir: &std::path::Path) -> String {
    // iox2 runs its subcommands (iox2-service) from its own folder or PATH.
    let mut path = iox2.parent().unwrap().as_os_str().to_owned();
    path.push(":");
    path.push(std::env::var_os("PATH").unwrap_or_default());
    let out = Command::new(iox2)
        .args(["service", "list"])
        .current_dir(dir)
        .env("PATH", path)
        .output()
        .expect("run iox2");
    String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr)
}

#[test]
fn the_config_has_the_domains_prefix_and_iox2_sees_the_mesh() {
    let mut t = TestMesh::new("iox2_config");
    let out = t.dir.join("iox2/config/iceoryx2.toml");
    let run = t
        .command(
            &["iox2-config", "--out", out.to_str().unwrap()],
            "iox2-config",
        )
        .status()
        .unwrap();
    let said = t.log("iox2-config");
    assert!(run.success(), "{said}");
    let text = std::fs::read_to_string(&out).unwrap();
    let v: toml::Value = toml::from_str(&text).unwrap();
    assert_eq!(
        v["global"]["prefix"].as_str(),
        Some(t.domain.prefix.as_str()),
        "{text}"
    );
    // The printed commands run iox2 in the folder above config/.
    let folder = t.dir.join("iox2");
    assert!(
        said.contains(&format!("(cd {} && iox2 service list)", folder.display())),
        "{said}"
    );

    // A file iox2 would never read is refused.
    let bad = t.dir.join("iceoryx2-vehicle.toml");
    let run = t
        .command(&["iox2-config", "--out", bad.to_str().unwrap()], "bad")
        .status()
        .unwrap();
    assert!(!run.success(), "{}", t.log("bad"));
    assert!(!bad.exists());

    let Some(iox2) = iox2() else {
        println!(
            "SKIPPED the iox2 half: iox2 is not installed (cargo install iceoryx2-cli \
             --root target/iox2)"
        );
        return;
    };
    t.start_sim();
    let truth = shared::topics::SIM_TRUTH.name;
    let listed = harness::wait_until(std::time::Duration::from_secs(10), || {
        let l = service_list(&iox2, &folder);
        l.contains(truth).then_some(l)
    });
    assert!(
        listed.is_some(),
        "iox2 service list in {} does not show {truth}:\n{}\n{}",
        folder.display(),
        service_list(&iox2, &folder),
        t.logs()
    );
    // From the repository's root it reads config/iceoryx2.toml (prefix
    // fm_): not this domain.
    let from_root = service_list(&iox2, &repo_root());
    assert!(!from_root.contains(truth), "{from_root}");
}
