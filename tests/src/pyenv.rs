//! The Python environment of the third-party clients and readers (the
//! device clients of tests/thirdparty, the MCAP reader): a virtual
//! environment made once under the target folder (`<target>/pyenv`, from
//! tests/thirdparty/requirements.txt; PyPI must be reachable the first
//! time), shared by concurrent tests and test binaries through a file lock,
//! and remade when the requirements change.

use crate::repo_root;
use std::io::Read;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// `<target>` from this test binary's path, `<target>/<profile>/deps/<test>`.
pub fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent()
        .and_then(Path::parent)
        .and_then(Path::parent)
        .expect("target dir")
        .to_path_buf()
}

pub fn thirdparty_dir() -> PathBuf {
    repo_root().join("tests/thirdparty")
}

/// Run a command to completion within `timeout`, killing it past that.
pub fn run_to_end(cmd: &mut Command, timeout: Duration) -> Result<String, String> {
    let what = format!("{cmd:?}");
    let mut child = ChildGuard(Some(
        cmd.stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("{what}: {e}"))?,
    ));
    let (out, err) = child.collect_output();
    let status = child
        .wait_timeout(timeout, || {})
        .ok_or_else(|| format!("{what}: no exit within {timeout:?}"))?;
    let (out, err) = (out.join().unwrap(), err.join().unwrap());
    if status.success() {
        Ok(out)
    } else {
        Err(format!("{what}: {status}\n{out}\n{err}"))
    }
}

/// The environment's python, making the environment when it is missing or stale.
pub fn python() -> PathBuf {
    static PYTHON: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    PYTHON
        .get_or_init(make_env)
        .clone()
        .unwrap_or_else(|e| panic!("Python environment for the third-party clients: {e}"))
}

fn make_env() -> Result<PathBuf, String> {
    let target = target_dir();
    std::fs::create_dir_all(&target).map_err(|e| e.to_string())?;
    let venv = target.join("pyenv");
    let python = venv.join("bin/python");
    let requirements = thirdparty_dir().join("requirements.txt");
    let wanted = std::fs::read_to_string(&requirements)
        .map_err(|e| format!("{}: {e}", requirements.display()))?;
    let marker = venv.join(".forkmesh-requirements");
    // One maker at a time across test binaries and `cargo test` runs.
    let lock = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(target.join("pyenv.lock"))
        .map_err(|e| e.to_string())?;
    // SAFETY: flock on a descriptor we own; released when `lock` is closed.
    if unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX) } != 0 {
        return Err(format!("flock: {}", std::io::Error::last_os_error()));
    }
    if std::fs::read_to_string(&marker).is_ok_and(|m| m == wanted) && python.exists() {
        return Ok(python);
    }
    eprintln!(
        "making the Python environment {} from {}",
        venv.display(),
        requirements.display()
    );
    let _ = std::fs::remove_dir_all(&venv);
    let system_python = std::env::var("FORKMESH_PYTHON").unwrap_or_else(|_| "python3".into());
    run_to_end(
        Command::new(&system_python).args(["-m", "venv"]).arg(&venv),
        Duration::from_secs(120),
    )?;
    run_to_end(
        Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "--disable-pip-version-check",
                "--no-input",
                "-q",
                "-r",
            ])
            .arg(&requirements),
        Duration::from_secs(600),
    )?;
    run_to_end(
        Command::new(&python).args([
            "-c",
            "import minimalmodbus, serial, mcap, jsonschema, rfc3339_validator",
        ]),
        Duration::from_secs(30),
    )?;
    let tmp = venv.join(".forkmesh-requirements.tmp");
    std::fs::write(&tmp, &wanted).map_err(|e| e.to_string())?;
    std::fs::rename(&tmp, &marker).map_err(|e| e.to_string())?;
    Ok(python)
}

/// A child that is killed and reaped however the test ends.
pub struct ChildGuard(pub Option<Child>);

impl ChildGuard {
    pub fn child(&mut self) -> &mut Child {
        self.0.as_mut().expect("child")
    }

    /// Drain stdout and stderr on threads, so a full pipe never blocks the child.
    pub fn collect_output(
        &mut self,
    ) -> (
        std::thread::JoinHandle<String>,
        std::thread::JoinHandle<String>,
    ) {
        fn drain(mut r: impl Read + Send + 'static) -> std::thread::JoinHandle<String> {
            std::thread::spawn(move || {
                let mut s = String::new();
                let _ = r.read_to_string(&mut s);
                s
            })
        }
        let out = drain(self.child().stdout.take().expect("piped stdout"));
        let err = drain(self.child().stderr.take().expect("piped stderr"));
        (out, err)
    }

    /// Wait for the exit, calling `tick` meanwhile; None (and killed) past `timeout`.
    pub fn wait_timeout(
        &mut self,
        timeout: Duration,
        mut tick: impl FnMut(),
    ) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(Some(s)) = self.child().try_wait() {
                self.0 = None;
                return Some(s);
            }
            if Instant::now() >= deadline {
                return None;
            }
            tick();
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The VDA 5050 validator's verdict on a folder of messages
/// (`<n>-<topic>-<serial>.json`), against the official 2.1 schemas in
/// processes/fleet/schemas/: (all valid, its JSON report: files, counts per
/// topic, errors).
pub fn validate_vda5050(dir: &Path) -> (bool, serde_json::Value) {
    let mut cmd = Command::new(python());
    cmd.arg(thirdparty_dir().join("vda5050_validate.py"))
        .arg(repo_root().join("processes/fleet/schemas"))
        .arg(dir)
        .env("PYTHONDONTWRITEBYTECODE", "1");
    let (ok, out) = match run_to_end(&mut cmd, Duration::from_secs(120)) {
        Ok(out) => (true, out),
        Err(e) => (false, e),
    };
    let line = out
        .lines()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("no JSON from the validator: {out}"));
    (ok, serde_json::from_str(line).unwrap())
}
