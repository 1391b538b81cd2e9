//! Seeing a child's death at once: a pidfd per child (Linux 5.3+), polled
//! with the supervisor's tick as the timeout. A pidfd becomes readable when
//! its process exits, so the supervisor wakes at the death rather than at its
//! next tick; where pidfd_open is refused (an old kernel, a seccomp filter)
//! the tick alone finds it, as before, within 10 ms.

use std::os::fd::{FromRawFd, OwnedFd, RawFd};
use std::time::Duration;

/// A pidfd of `pid`, or None where the kernel refuses one.
pub fn pidfd(pid: u32) -> Option<OwnedFd> {
    let pid = libc::pid_t::try_from(pid).ok()?;
    // SAFETY: pidfd_open takes a pid and flags and returns a new descriptor
    // (or -1); it touches no memory of ours.
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid, 0) };
    let fd = i32::try_from(fd).ok().filter(|&fd| fd >= 0)?;
    // SAFETY: `fd` was just returned by the kernel and is owned by no one else.
    Some(unsafe { OwnedFd::from_raw_fd(fd) })
}

/// Wait up to `timeout` for any of `fds` to become readable (a pidfd: its
/// process exited; a listener: an event came), or for a signal. Returns true
/// when one did.
pub fn wait_any(fds: impl IntoIterator<Item = RawFd>, timeout: Duration) -> bool {
    let mut polled: Vec<libc::pollfd> = fds
        .into_iter()
        .map(|fd| libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let ms = i32::try_from(timeout.as_millis()).unwrap_or(i32::MAX);
    // SAFETY: `polled` is a valid array of `polled.len()` pollfd structs that
    // lives across the call; the descriptors are open (owned by the caller).
    let n = unsafe { libc::poll(polled.as_mut_ptr(), polled.len() as libc::nfds_t, ms) };
    n > 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::AsRawFd;
    use std::time::Instant;

    #[test]
    fn a_pidfd_wakes_the_wait_when_its_process_exits() {
        let mut child = std::process::Command::new("sleep")
            .arg("0.2")
            .spawn()
            .unwrap();
        let fd = pidfd(child.id()).expect("pidfd_open (Linux 5.3+)");
        assert!(
            !wait_any([fd.as_raw_fd()], Duration::from_millis(20)),
            "readable before the exit"
        );
        let t = Instant::now();
        assert!(
            wait_any([fd.as_raw_fd()], Duration::from_secs(5)),
            "no wake at the exit"
        );
        assert!(t.elapsed() < Duration::from_secs(4), "woke at the timeout");
        assert!(child.try_wait().unwrap().is_some(), "woke but not exited");
    }

    #[test]
    fn with_no_child_the_wait_is_the_timeout() {
        let t = Instant::now();
        assert!(!wait_any([] as [RawFd; 0], Duration::from_millis(30)));
        assert!(t.elapsed() >= Duration::from_millis(25));
    }
}
