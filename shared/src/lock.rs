//! One of a kind per domain. `forkmesh up` holds `up.lock` and each
//! `forkmesh run X` holds `X.lock` in the domain's lock folder,
//! `/tmp/forkmesh/<domain prefix>/`: a second supervisor, or a second process
//! of a kind, is refused with the holder's pid before it touches anything of
//! the running mesh (device links, checkpoints, shared memory, serial ports).
//!
//! The lock is a POSIX record lock on the whole file (fcntl `F_SETLK`):
//! - taking it is one system call, atomic in the kernel: of two launches
//!   started at the same moment exactly one gets it;
//! - the kernel drops it when its holder dies, SIGKILL included, so a killed
//!   supervisor leaves nothing that blocks the next launch (the file stays,
//!   the lock does not), and no pid file can be stale;
//! - `F_GETLK` names the holder's pid, from the kernel.
//!
//! iceoryx2's node liveness (a lock file per node) says whether a node is
//! alive, but node names are not unique and listing the nodes and then
//! creating one is not atomic: two launches could both find no supervisor
//! and both start. `forkmesh clean` uses it on top of these locks, to see
//! that no tool is attached either.
//!
//! Two rules come with POSIX locks: they belong to the process, and it loses
//! one when it closes *any* descriptor of that file; so a process takes each
//! lock once and never opens that file otherwise ([`holder`] is for the
//! locks of others). And a lock file is never removed while a process of its
//! domain may run: a process that opened the old file could lock it while a
//! newcomer locks a new one of the same name.

use crate::ipc::Domain;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

/// Where the domains' lock folders are: a fixed path, as iceoryx2's own
/// /tmp/iceoryx2 (a `TMPDIR` of one shell must not split a domain in two).
pub const LOCK_ROOT: &str = "/tmp/forkmesh";

/// The lock of `forkmesh up`.
pub const UP: &str = "up";

/// The lock of a vehicle's simulator: `forkmesh run sim`, `up --sim`'s, or
/// the fleet world's, which holds it in the domain of each of its trucks.
pub const SIM: &str = "sim";

#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error("{name} holds domain {prefix} as pid {pid}")]
    Held {
        name: String,
        prefix: String,
        pid: i32,
    },
    #[error("lock {path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("domain prefix `{0}`: {1}")]
    Prefix(String, String),
}

/// A lock held until dropped (or until the process dies).
#[derive(Debug)]
pub struct Held {
    _file: File,
    pub path: PathBuf,
}

/// The lock folder of a domain.
pub fn dir(domain: &Domain) -> Result<PathBuf, LockError> {
    Domain::check(&domain.prefix).map_err(|r| LockError::Prefix(domain.prefix.clone(), r))?;
    Ok(Path::new(LOCK_ROOT).join(&domain.prefix))
}

fn path(domain: &Domain, name: &str) -> Result<PathBuf, LockError> {
    Ok(dir(domain)?.join(format!("{name}.lock")))
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LockError + '_ {
    move |error| LockError::Io {
        path: path.to_path_buf(),
        error,
    }
}

fn whole_file(kind: libc::c_short) -> libc::flock {
    // SAFETY: flock is plain data; zero is a valid value of every field.
    let mut l: libc::flock = unsafe { std::mem::zeroed() };
    l.l_type = kind;
    l.l_whence = libc::SEEK_SET as libc::c_short;
    l
}

/// The pid holding a lock on `file`, if any.
fn holder_of(file: &File, path: &Path) -> Result<Option<i32>, LockError> {
    let mut l = whole_file(libc::F_WRLCK as libc::c_short);
    // SAFETY: F_GETLK on our descriptor with a valid flock.
    if unsafe { libc::fcntl(file.as_raw_fd(), libc::F_GETLK, &mut l) } != 0 {
        return Err(io(path)(std::io::Error::last_os_error()));
    }
    Ok((l.l_type != libc::F_UNLCK as libc::c_short).then_some(l.l_pid))
}

/// Take lock `name` of the domain, or say who holds it.
pub fn acquire(domain: &Domain, name: &str) -> Result<Held, LockError> {
    let path = path(domain, name)?;
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(io(d))?;
    }
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(io(&path))?;
    // The holder may go between a refused F_SETLK and the F_GETLK that asks
    // who it was: then try again.
    for _ in 0..10 {
        let l = whole_file(libc::F_WRLCK as libc::c_short);
        // SAFETY: F_SETLK on our descriptor with a valid flock.
        if unsafe { libc::fcntl(file.as_raw_fd(), libc::F_SETLK, &l) } == 0 {
            // The pid inside is for people (`cat`); the kernel's lock is
            // what counts.
            let _ = file.set_len(0);
            let _ = writeln!(file, "{}", std::process::id());
            return Ok(Held { _file: file, path });
        }
        let e = std::io::Error::last_os_error();
        if !matches!(e.raw_os_error(), Some(libc::EAGAIN) | Some(libc::EACCES)) {
            return Err(io(&path)(e));
        }
        if let Some(pid) = holder_of(&file, &path)? {
            return Err(LockError::Held {
                name: name.to_string(),
                prefix: domain.prefix.clone(),
                pid,
            });
        }
    }
    Err(io(&path)(std::io::Error::other(
        "held and released over and over",
    )))
}

/// Who holds lock `name` of the domain, without taking it. Never for a lock
/// this process holds (closing the probe would release it).
pub fn holder(domain: &Domain, name: &str) -> Result<Option<i32>, LockError> {
    let path = path(domain, name)?;
    match File::open(&path) {
        Ok(file) => holder_of(&file, &path),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(io(&path)(e)),
    }
}

/// Every lock of the domain that a live process holds, but `except` (the
/// caller's own), as (name, pid).
pub fn held(domain: &Domain, except: &[&str]) -> Result<Vec<(String, i32)>, LockError> {
    let d = dir(domain)?;
    let entries = match std::fs::read_dir(&d) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io(&d)(e)),
    };
    let mut out = Vec::new();
    for e in entries.flatten() {
        let file_name = e.file_name();
        let Some(name) = file_name.to_str().and_then(|n| n.strip_suffix(".lock")) else {
            continue;
        };
        if except.contains(&name) {
            continue;
        }
        if let Some(pid) = holder(domain, name)? {
            out.push((name.to_string(), pid));
        }
    }
    out.sort();
    Ok(out)
}

/// Remove a domain's lock folder: only once no process of the domain can
/// run any more (a test's end, after its processes were reaped).
pub fn remove_dir(domain: &Domain) {
    if let Ok(d) = dir(domain) {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// A domain that is over, every process of it reaped (a tool's or a test's
/// own mesh at its end): its iceoryx2 files ([`crate::ipc::clean_domain`])
/// and its lock folder go.
pub fn remove_domain(domain: &Domain) {
    crate::ipc::clean_domain(domain);
    remove_dir(domain);
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::{Command, Stdio};
    use std::time::{Duration, Instant};

    const HOLD_ENV: &str = "FM_LOCK_TEST_HOLD";

    /// Not a test by itself: the holder that the next test starts as a
    /// process of its own (POSIX locks never conflict within one process).
    #[test]
    fn hold_for_another_test() {
        if let Ok(prefix) = std::env::var(HOLD_ENV) {
            let _held = acquire(&Domain::new(prefix).unwrap(), "x").unwrap();
            std::thread::sleep(Duration::from_secs(30));
        }
    }

    #[test]
    fn a_held_lock_is_refused_with_its_holders_pid_and_dies_with_it() {
        let domain = Domain::new(format!("fm_lock{}_", std::process::id())).unwrap();
        assert_eq!(holder(&domain, "x").unwrap(), None, "never taken");
        let mut child = Command::new(std::env::current_exe().unwrap())
            .args(["--exact", "lock::tests::hold_for_another_test"])
            .env(HOLD_ENV, &domain.prefix)
            .stdout(Stdio::null())
            .spawn()
            .unwrap();
        let pid = child.id() as i32;
        let start = Instant::now();
        while holder(&domain, "x").unwrap() != Some(pid) {
            assert!(start.elapsed() < Duration::from_secs(10), "never held");
            std::thread::sleep(Duration::from_millis(10));
        }
        match acquire(&domain, "x") {
            Err(LockError::Held { pid: p, .. }) => assert_eq!(p, pid),
            other => panic!("not refused: {other:?}"),
        }
        assert_eq!(held(&domain, &[]).unwrap(), vec![("x".to_string(), pid)]);
        assert!(held(&domain, &["x"]).unwrap().is_empty());
        // SIGKILL: the kernel releases the lock, the file stays.
        child.kill().unwrap();
        child.wait().unwrap();
        let again = acquire(&domain, "x").expect("free after its holder's SIGKILL");
        assert!(again.path.exists());
        drop(again);
        remove_dir(&domain);
    }

    #[test]
    fn a_prefix_that_is_not_a_name_has_no_lock_folder() {
        let bad = Domain {
            prefix: "../x_".into(),
        };
        assert!(matches!(acquire(&bad, UP), Err(LockError::Prefix(..))));
    }
}
