//! Test harness for end-to-end tests: runs the real `forkmesh` processes, each
//! test in its own iceoryx2 domain and its own devices folder, so tests run in
//! parallel and never see each other. Dropping a [`TestMesh`] stops every
//! process it started and removes the domain's files.

pub mod pyenv;

use shared::config::VehicleConfig;
use shared::ipc::{Domain, Mesh};
use shared::msg::SupervisorStatus;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Once;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The workspace root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The `forkmesh` executable of the profile these tests were built with;
/// built once per test binary (a no-op when it is up to date).
pub fn forkmesh_exe() -> PathBuf {
    static BUILD: Once = Once::new();
    let test_exe = std::env::current_exe().unwrap();
    // <target>/<profile>/deps/<test>-<hash>
    let profile_dir = test_exe.parent().unwrap().parent().unwrap().to_path_buf();
    let release = profile_dir.file_name().is_some_and(|n| n == "release");
    BUILD.call_once(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.current_dir(repo_root())
            .args(["build", "-q", "-p", "forkmesh", "--bin", "forkmesh"]);
        if release {
            cmd.arg("--release");
        }
        let status = cmd.status().expect("run cargo build");
        assert!(status.success(), "cargo build of forkmesh failed");
    });
    profile_dir.join("forkmesh")
}

static COUNTER: AtomicU32 = AtomicU32::new(0);

pub struct TestMesh {
    pub name: String,
    pub domain: Domain,
    pub dir: PathBuf,
    set: Vec<String>,
    children: Vec<(String, Child)>,
}

impl TestMesh {
    /// A fresh domain `fm_t<pid>x<n>_` and a devices folder under /tmp.
    pub fn new(name: &str) -> Self {
        let n = COUNTER.fetch_add(1, Ordering::SeqCst);
        let prefix = format!("fm_t{}x{n}_", std::process::id());
        let dir = std::env::temp_dir().join(format!("{prefix}{name}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let devices = dir.join("devices");
        let mut set = shared::config::device_overrides(&devices);
        // Rendering the camera's view costs a core in debug builds: only
        // the tests that need it turn it on.
        set.push("sim.render_camera=false".to_string());
        Self {
            name: name.to_string(),
            domain: Domain { prefix },
            dir,
            set,
            children: Vec::new(),
        }
    }

    /// Add a configuration override (`key=value`, as in FORKMESH_SET).
    pub fn set(&mut self, entry: &str) -> &mut Self {
        self.set.push(entry.to_string());
        self
    }

    pub fn device(&self, name: &str) -> PathBuf {
        self.dir.join("devices").join(name)
    }

    /// A `forkmesh` command in this test's domain, logging to the test folder.
    pub fn command(&self, args: &[&str], log: &str) -> Command {
        let mut cmd = Command::new(forkmesh_exe());
        let log = std::fs::File::create(self.dir.join(format!("{log}.log"))).unwrap();
        cmd.args(args);
        self.environment(&mut cmd)
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log);
        cmd
    }

    /// `forkmesh ARGS` run to its end: (succeeded, its stdout then stderr).
    pub fn output(&self, args: &[&str], log: &str) -> (bool, String) {
        let out = self
            .command(args, log)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .output()
            .expect("run forkmesh");
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        (out.status.success(), text)
    }

    /// Where this test's processes write their log files
    /// (`<process>.log`, as `forkmesh up` makes its children do).
    pub fn log_dir(&self) -> PathBuf {
        self.dir.join("logs")
    }

    /// This test's working folder and environment (domain, configuration,
    /// log files). `RUST_LOG` is info unless the test run sets it, so the
    /// terminal of every process shows what it did before log files.
    fn environment<'c>(&self, cmd: &'c mut Command) -> &'c mut Command {
        cmd.current_dir(repo_root())
            .env("FORKMESH_CONFIG", repo_root().join("config"))
            .env(shared::logging::LOG_DIR_ENV, self.log_dir())
            .env("FORKMESH_PREFIX", &self.domain.prefix)
            .env("FORKMESH_SET", self.set.join(";"))
            .env(
                "RUST_LOG",
                std::env::var("RUST_LOG").unwrap_or_else(|_| "info".into()),
            )
    }

    /// Start `forkmesh run <process>`.
    pub fn spawn(&mut self, process: &str) -> &mut Self {
        let child = self
            .command(&["run", process], process)
            .spawn()
            .expect("spawn forkmesh");
        self.children.push((process.to_string(), child));
        self
    }

    /// Start any `forkmesh` subcommand, tracked like a process.
    pub fn spawn_args(&mut self, label: &str, args: &[&str]) -> &mut Self {
        let child = self.command(args, label).spawn().expect("spawn forkmesh");
        self.children.push((label.to_string(), child));
        self
    }

    /// Track a process started from [`TestMesh::command`] like one started
    /// by [`TestMesh::spawn_args`] (stopped when the test ends).
    pub fn track(&mut self, label: &str, child: Child) -> &mut Self {
        self.children.push((label.to_string(), child));
        self
    }

    /// The pid of a started process.
    pub fn pid(&self, label: &str) -> u32 {
        self.children
            .iter()
            .find(|(l, _)| l == label)
            .map(|(_, c)| c.id())
            .unwrap_or_else(|| panic!("no process `{label}`"))
    }

    /// Send `signal` to a started process.
    pub fn signal(&mut self, label: &str, signal: i32) {
        for (l, c) in &self.children {
            if l == label {
                // SAFETY: kill on our own child's pid.
                unsafe {
                    libc::kill(c.id() as i32, signal);
                }
            }
        }
    }

    /// SIGKILL a process and reap it.
    pub fn kill(&mut self, label: &str) {
        if let Some(i) = self.children.iter().position(|(l, _)| l == label) {
            let (_, mut c) = self.children.remove(i);
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Wait for a started process to exit by itself. It is looked at at
    /// least once: `Duration::ZERO` asks whether it has exited.
    pub fn wait_exit(
        &mut self,
        label: &str,
        timeout: Duration,
    ) -> Option<std::process::ExitStatus> {
        let i = self.children.iter().position(|(l, _)| l == label)?;
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(Some(s)) = self.children[i].1.try_wait() {
                self.children.remove(i);
                return Some(s);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn log(&self, label: &str) -> String {
        std::fs::read_to_string(self.dir.join(format!("{label}.log"))).unwrap_or_default()
    }

    /// All logs, for a failing assertion's message.
    pub fn logs(&self) -> String {
        let mut out = String::new();
        for (l, _) in &self.children {
            out += &format!("----- {l}\n{}\n", self.log(l));
        }
        out
    }

    /// An observer node in this test's domain.
    pub fn observer(&self) -> Mesh {
        Mesh::open("test", &self.domain).expect("open an observer node")
    }

    /// Wait until every path exists (the simulator's device links).
    pub fn wait_for_paths(&self, paths: &[PathBuf], timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if paths.iter().all(|p| p.exists()) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }

    /// Start the simulator and wait for its devices.
    pub fn start_sim(&mut self) -> &mut Self {
        self.spawn("sim");
        let devices = ["nav200", "lrf", "plc"].map(|d| self.device(d));
        assert!(
            self.wait_for_paths(&devices, Duration::from_secs(20)),
            "simulator devices did not appear\n{}",
            self.logs()
        );
        self
    }
}

/// Poll `f` until it returns Some, or time out.
pub fn wait_until<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if Instant::now() >= deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

impl Drop for TestMesh {
    fn drop(&mut self) {
        for (_, c) in self.children.iter().rev() {
            // SAFETY: kill on our own children's pids.
            unsafe {
                libc::kill(c.id() as i32, libc::SIGTERM);
            }
        }
        let deadline = Instant::now() + Duration::from_secs(3);
        for (_, c) in &mut self.children {
            while Instant::now() < deadline {
                if let Ok(Some(_)) = c.try_wait() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
        // Every process of the domain is gone: its files and locks can go,
        // and the checkpoints a SIGKILLed supervisor could not remove
        // (vehicle.toml's mission.state_dir, relative to the folder the
        // processes ran in).
        shared::lock::remove_domain(&self.domain);
        shared::checkpoint::clear(&repo_root().join("target/forkmesh/state"), &self.domain);
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        } else {
            eprintln!("test files kept in {}", self.dir.display());
        }
    }
}

/// How long a mission may take on a loaded 2-core machine in a debug build.
pub const MISSION_TIMEOUT_S: u64 = 600;

impl TestMesh {
    /// The paper mission's one task from 4 m before the pick-up (the
    /// warehouse map with its start moved into the aisle): a short mission
    /// that still picks, carries and places. Written into the test folder.
    pub fn short_mission(&self) -> PathBuf {
        let map_file = self.write_map(&warehouse_with_start(
            r#"start = { name = "aisle", x_m = 21.0, y_m = 11.8, theta_rad = 0.0 }"#,
        ));
        let mission = format!(
            "name = \"short\"\nmap = \"{}\"\n\n[[task]]\npallet = \"P1\"\nfrom = \"pickup\"\nto = \"drop\"\n",
            map_file.display()
        );
        let file = self.dir.join("short.toml");
        std::fs::write(&file, mission).expect("write the mission");
        file
    }

    /// Start `forkmesh up --sim --mission <file>` (camera view rendered),
    /// writing its summary and picture into the test folder.
    pub fn start_mission(&mut self, mission: &Path) -> &mut Self {
        self.set("sim.render_camera=true");
        let summary = self.dir.join("summary.json");
        let svg = self.dir.join("run.svg");
        let timeout = MISSION_TIMEOUT_S.to_string();
        self.spawn_args(
            "up",
            &[
                "up",
                "--sim",
                "--mission",
                mission.to_str().unwrap(),
                "--summary",
                summary.to_str().unwrap(),
                "--svg",
                svg.to_str().unwrap(),
                "--timeout-s",
                &timeout,
            ],
        )
    }

    /// Wait for the mission runner to end; its summary, which must say
    /// completed (with exit code 0).
    pub fn finish_mission(&mut self) -> serde_json::Value {
        let status = self
            .wait_exit("up", Duration::from_secs(MISSION_TIMEOUT_S + 60))
            .unwrap_or_else(|| panic!("the mission did not end\n{}", self.logs()));
        let file = self.dir.join("summary.json");
        let text = std::fs::read_to_string(&file)
            .unwrap_or_else(|e| panic!("no summary ({e}); exit {status}\n{}", self.logs()));
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert!(
            status.success() && v["completed"] == serde_json::Value::Bool(true),
            "exit {status}, summary:\n{text}\n{}",
            self.logs()
        );
        v
    }
}

/// The state letter of a process in /proc (`R`, `S`, `T` stopped, `Z`, ...);
/// None once it is gone.
pub fn proc_state(pid: u32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.rsplit(')').next()?.trim_start().chars().next()
}

/// Alive and not a zombie (a zombie runs no code).
pub fn alive(pid: u32) -> bool {
    proc_state(pid).is_some_and(|s| s != 'Z')
}

/// An interactive shell on a real pseudo-terminal, with job control, as an
/// operator's terminal is: `type` what the operator types (`"\x1a"` is
/// Ctrl-Z, `"\x03"` Ctrl-C, `"fg\n"`). It runs in the test's domain and
/// environment; `$FORKMESH` is the executable. Everything the terminal shows
/// goes to `<label>.log`. Dropping it kills every process of its session.
pub struct Terminal {
    master: std::fs::File,
    shell: Child,
    pub log: PathBuf,
}

impl TestMesh {
    pub fn terminal(&self, label: &str) -> Terminal {
        use std::os::fd::{FromRawFd, OwnedFd};
        use std::os::unix::process::CommandExt;
        // SAFETY: plain libc calls on descriptors we own; the pty's names
        // are read into a buffer of the size given.
        let (master, slave) = unsafe {
            let m = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY);
            assert!(m >= 0, "posix_openpt");
            assert_eq!(libc::grantpt(m), 0);
            assert_eq!(libc::unlockpt(m), 0);
            let mut name = [0 as libc::c_char; 128];
            assert_eq!(libc::ptsname_r(m, name.as_mut_ptr(), name.len()), 0);
            let s = libc::open(name.as_ptr(), libc::O_RDWR | libc::O_NOCTTY);
            assert!(s >= 0, "open the pty's slave");
            (OwnedFd::from_raw_fd(m), OwnedFd::from_raw_fd(s))
        };
        let slave = std::fs::File::from(slave);
        let mut cmd = Command::new("bash");
        cmd.args(["--norc", "--noprofile", "-i"])
            .env("FORKMESH", forkmesh_exe())
            .env("PS1", "$ ")
            .stdin(slave.try_clone().unwrap())
            .stdout(slave.try_clone().unwrap())
            .stderr(slave);
        self.environment(&mut cmd);
        // SAFETY: setsid and ioctl are async-signal-safe; between fork and
        // exec they make the shell a session leader with the pty as its
        // controlling terminal.
        unsafe {
            cmd.pre_exec(|| {
                if libc::setsid() < 0 || libc::ioctl(0, libc::TIOCSCTTY, 0) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let shell = cmd.spawn().expect("start bash on a pty");
        let master = std::fs::File::from(master);
        let log = self.dir.join(format!("{label}.log"));
        let mut reader = master.try_clone().unwrap();
        let mut out = std::fs::File::create(&log).unwrap();
        std::thread::spawn(move || {
            // Ends with EIO once no process holds the slave side any more.
            let _ = std::io::copy(&mut reader, &mut out);
        });
        Terminal { master, shell, log }
    }
}

impl Terminal {
    /// Type into the terminal.
    pub fn type_keys(&mut self, keys: &str) {
        use std::io::Write;
        self.master.write_all(keys.as_bytes()).unwrap();
        self.master.flush().unwrap();
    }

    /// What the terminal has shown so far.
    pub fn screen(&self) -> String {
        String::from_utf8_lossy(&std::fs::read(&self.log).unwrap_or_default()).into_owned()
    }

    /// The pids of every process of the shell's session.
    pub fn session(&self) -> Vec<u32> {
        let sid = self.shell.id() as i64;
        let Ok(dir) = std::fs::read_dir("/proc") else {
            return Vec::new();
        };
        dir.flatten()
            .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
            .filter(|&pid| {
                std::fs::read_to_string(format!("/proc/{pid}/stat"))
                    .ok()
                    .and_then(|s| {
                        let rest = s.rsplit(')').next()?.to_string();
                        // state ppid pgrp session ...
                        rest.split_whitespace().nth(3)?.parse::<i64>().ok()
                    })
                    == Some(sid)
            })
            .collect()
    }
}

impl Drop for Terminal {
    fn drop(&mut self) {
        for pid in self.session() {
            // SAFETY: kill(2) on the processes of our own shell's session.
            unsafe {
                libc::kill(pid as i32, libc::SIGKILL);
            }
        }
        let _ = self.shell.kill();
        let _ = self.shell.wait();
    }
}

/// Send `sig` to `pid` (kill(2)); a pid already gone is no error.
pub fn kill(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a pid; at worst ESRCH.
    unsafe {
        libc::kill(pid as i32, sig);
    }
}

/// The pid of process `name` in a supervisor status, while it has one.
pub fn pid_of(s: &SupervisorStatus, name: &str) -> Option<u32> {
    s.rows()
        .iter()
        .find(|r| r.name() == name)
        .map(|r| r.pid)
        .filter(|&p| p > 0)
}

/// The pid of process `name` once it is ready.
pub fn ready_pid_of(s: &SupervisorStatus, name: &str) -> Option<u32> {
    s.rows()
        .iter()
        .find(|r| r.name() == name && r.ready)
        .map(|r| r.pid)
        .filter(|&p| p > 0)
}

/// Every process of the status is ready (and there is one).
pub fn all_ready(s: &SupervisorStatus) -> bool {
    s.count > 0 && s.rows().iter().all(|r| r.ready)
}

/// Each process's name and pid (0: none running).
pub fn pids(s: &SupervisorStatus) -> Vec<(String, u32)> {
    s.rows()
        .iter()
        .map(|r| (r.name().to_string(), r.pid))
        .collect()
}

/// config/vehicle.toml, as the processes load it.
pub fn vehicle_config() -> VehicleConfig {
    VehicleConfig::load(&repo_root().join("config/vehicle.toml")).expect("config/vehicle.toml")
}

/// config/maps/warehouse.toml's text with its `start = ...` line replaced
/// by `start`.
pub fn warehouse_with_start(start: &str) -> String {
    let map = std::fs::read_to_string(repo_root().join("config/maps/warehouse.toml"))
        .expect("config/maps/warehouse.toml");
    let line = map
        .lines()
        .find(|l| l.starts_with("start ="))
        .expect("the map's start");
    map.replace(line, start)
}

impl TestMesh {
    /// Write a map into the test folder (map.toml); its path.
    pub fn write_map(&self, text: &str) -> PathBuf {
        let file = self.dir.join("map.toml");
        std::fs::write(&file, text).expect("write the map");
        file
    }

    /// Poll `f` until it returns Some, or panic after `timeout` saying
    /// `what` with every process's log.
    pub fn wait_for<T>(&self, timeout: Duration, what: &str, f: impl FnMut() -> Option<T>) -> T {
        wait_until(timeout, f).unwrap_or_else(|| panic!("{what}\n{}", self.logs()))
    }
}

/// The messages the fleet manager wrote to `dir` (`fleet run --messages`:
/// files `<n>-<topic>-<serial>.json`) of one topic, and of one vehicle when
/// `serial` is given, in their order.
pub fn manager_messages(dir: &Path, topic: &str, serial: Option<&str>) -> Vec<serde_json::Value> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                let mut parts = n.trim_end_matches(".json").split('-');
                parts.nth(1) == Some(topic) && serial.is_none_or(|s| parts.next() == Some(s))
            })
        })
        .collect();
    files.sort();
    files
        .iter()
        .filter_map(|p| serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok())
        .collect()
}
