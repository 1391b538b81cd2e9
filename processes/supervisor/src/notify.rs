//! systemd's service notification (sd_notify(3)) without libsystemd: one
//! datagram of `KEY=VALUE` lines to the unix socket named by
//! `$NOTIFY_SOCKET`. The supervisor says `READY=1` once every process of the
//! mesh is ready, `WATCHDOG=1` from its own loop (so a hung supervisor is
//! killed and restarted by systemd's `WatchdogSec=`), and `STATUS=` when the
//! mesh's state changes. Outside systemd (`$NOTIFY_SOCKET` unset) it does
//! nothing.

use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::{Duration, Instant};

pub const SOCKET_ENV: &str = "NOTIFY_SOCKET";
pub const WATCHDOG_USEC_ENV: &str = "WATCHDOG_USEC";
pub const WATCHDOG_PID_ENV: &str = "WATCHDOG_PID";

/// One notification: the lines systemd reads.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Message {
    pub ready: bool,
    pub watchdog: bool,
    pub stopping: bool,
    /// Free text for `systemctl status` (one line).
    pub status: Option<String>,
}

impl Message {
    /// `READY=1\nSTATUS=...\n`: newline-separated assignments, as
    /// sd_notify(3) sends them. A newline in the status would start another
    /// assignment, so it becomes a space.
    pub fn encode(&self) -> String {
        let mut out = String::new();
        if self.ready {
            out += "READY=1\n";
        }
        if self.stopping {
            out += "STOPPING=1\n";
        }
        if self.watchdog {
            out += "WATCHDOG=1\n";
        }
        if let Some(s) = &self.status {
            out += "STATUS=";
            out += &s.replace(['\n', '\r'], " ");
            out += "\n";
        }
        out
    }
}

/// The socket address in `$NOTIFY_SOCKET`: a path, or `@name` for Linux's
/// abstract namespace. None for anything else (systemd sets only those).
pub fn address(value: &str) -> Option<SocketAddr> {
    if let Some(name) = value.strip_prefix('@') {
        use std::os::linux::net::SocketAddrExt;
        return SocketAddr::from_abstract_name(name.as_bytes()).ok();
    }
    if value.starts_with('/') {
        return SocketAddr::from_pathname(value).ok();
    }
    None
}

/// The watchdog's period from `$WATCHDOG_USEC`, when it is meant for this
/// process (`$WATCHDOG_PID` unset or our pid).
pub fn watchdog_period(usec: Option<&str>, pid: Option<&str>, own_pid: u32) -> Option<Duration> {
    if pid.is_some_and(|p| p.trim().parse::<u32>().ok() != Some(own_pid)) {
        return None;
    }
    let us = usec?.trim().parse::<u64>().ok().filter(|&us| us > 0)?;
    Some(Duration::from_micros(us))
}

/// The supervisor's link to systemd.
pub struct Notifier {
    socket: Option<(UnixDatagram, SocketAddr)>,
    /// Beat at least this often: half the watchdog's period.
    beat_every: Option<Duration>,
    last_beat: Option<Instant>,
    ready_sent: bool,
    last_status: Option<String>,
}

impl Notifier {
    /// From the environment systemd gives a `Type=notify` service.
    pub fn from_env() -> Self {
        let socket = std::env::var(SOCKET_ENV)
            .ok()
            .and_then(|v| {
                let addr = address(&v);
                if addr.is_none() {
                    tracing::warn!("{SOCKET_ENV}={v}: not a socket address; not notifying systemd");
                }
                addr
            })
            .and_then(|addr| UnixDatagram::unbound().ok().map(|s| (s, addr)));
        let period = watchdog_period(
            std::env::var(WATCHDOG_USEC_ENV).ok().as_deref(),
            std::env::var(WATCHDOG_PID_ENV).ok().as_deref(),
            std::process::id(),
        );
        Self::new(socket, period)
    }

    fn new(socket: Option<(UnixDatagram, SocketAddr)>, period: Option<Duration>) -> Self {
        Self {
            socket,
            beat_every: period.map(|p| p / 2),
            last_beat: None,
            ready_sent: false,
            last_status: None,
        }
    }

    pub fn active(&self) -> bool {
        self.socket.is_some()
    }

    fn send(&self, m: &Message) {
        if let Some((sock, addr)) = &self.socket
            && let Err(e) = sock.send_to_addr(m.encode().as_bytes(), addr)
        {
            tracing::warn!("sd_notify: {e}");
        }
    }

    /// Called on every tick of the supervisor's loop: a watchdog beat when
    /// one is due, READY=1 the first time `ready`, STATUS= when it changed.
    pub fn tick(&mut self, ready: bool, status: &str) {
        if self.socket.is_none() {
            return;
        }
        let mut m = Message::default();
        if let Some(every) = self.beat_every
            && self.last_beat.is_none_or(|t| t.elapsed() >= every)
        {
            m.watchdog = true;
            self.last_beat = Some(Instant::now());
        }
        if ready && !self.ready_sent {
            m.ready = true;
            self.ready_sent = true;
        }
        if self.last_status.as_deref() != Some(status) {
            m.status = Some(status.to_string());
            self.last_status = Some(status.to_string());
        }
        if m != Message::default() {
            self.send(&m);
        }
    }

    /// The mesh is being stopped.
    pub fn stopping(&mut self) {
        self.send(&Message {
            stopping: true,
            status: Some("stopping the mesh".into()),
            ..Default::default()
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_newline_separated_assignments() {
        let m = Message {
            ready: true,
            watchdog: true,
            stopping: false,
            status: Some("8/8 ready\nsecond line".into()),
        };
        assert_eq!(
            m.encode(),
            "READY=1\nWATCHDOG=1\nSTATUS=8/8 ready second line\n"
        );
        assert_eq!(Message::default().encode(), "");
    }

    #[test]
    fn addresses_are_paths_or_abstract_names() {
        let a = address("/run/systemd/notify").unwrap();
        assert_eq!(
            a.as_pathname(),
            Some(std::path::Path::new("/run/systemd/notify"))
        );
        use std::os::linux::net::SocketAddrExt;
        let a = address("@/org/freedesktop/systemd1/notify/123").unwrap();
        assert_eq!(
            a.as_abstract_name(),
            Some(&b"/org/freedesktop/systemd1/notify/123"[..])
        );
        assert!(address("relative/path").is_none());
        assert!(address("").is_none());
    }

    #[test]
    fn the_watchdog_is_ours_only_for_our_pid() {
        let s = Duration::from_secs(5);
        assert_eq!(watchdog_period(Some("5000000"), None, 7), Some(s));
        assert_eq!(watchdog_period(Some("5000000"), Some("7"), 7), Some(s));
        assert_eq!(watchdog_period(Some("5000000"), Some("8"), 7), None);
        assert_eq!(watchdog_period(Some("0"), None, 7), None);
        assert_eq!(watchdog_period(Some("x"), None, 7), None);
        assert_eq!(watchdog_period(None, None, 7), None);
    }

    /// What systemd's manager receives, over a real unix datagram socket
    /// bound where `$NOTIFY_SOCKET` would point: the first tick carries
    /// READY=1, the watchdog and the status; a tick with nothing due sends
    /// nothing; a changed status is sent alone.
    #[test]
    fn a_real_socket_receives_the_notifications() {
        let dir = std::env::temp_dir().join(format!("fm_notify_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify");
        let manager = UnixDatagram::bind(&path).unwrap();
        manager.set_nonblocking(true).unwrap();
        let addr = address(path.to_str().unwrap()).unwrap();
        let mut n = Notifier::new(
            Some((UnixDatagram::unbound().unwrap(), addr)),
            Some(Duration::from_secs(3600)),
        );
        let mut buf = [0u8; 256];
        let mut recv = || match manager.recv(&mut buf) {
            Ok(len) => Some(String::from_utf8(buf[..len].to_vec()).unwrap()),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => None,
            Err(e) => panic!("{e}"),
        };
        n.tick(false, "starting: 0/8 ready");
        assert_eq!(
            recv().as_deref(),
            Some("WATCHDOG=1\nSTATUS=starting: 0/8 ready\n")
        );
        n.tick(false, "starting: 0/8 ready");
        assert_eq!(recv(), None, "nothing due, nothing sent");
        n.tick(true, "running: 8/8 ready");
        assert_eq!(
            recv().as_deref(),
            Some("READY=1\nSTATUS=running: 8/8 ready\n")
        );
        n.tick(true, "running: 8/8 ready");
        assert_eq!(recv(), None, "READY=1 is sent once");
        n.stopping();
        assert_eq!(
            recv().as_deref(),
            Some("STOPPING=1\nSTATUS=stopping the mesh\n")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_watchdog_beats_at_half_its_period() {
        let dir = std::env::temp_dir().join(format!("fm_notify_wd_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify");
        let manager = UnixDatagram::bind(&path).unwrap();
        manager.set_nonblocking(true).unwrap();
        let addr = address(path.to_str().unwrap()).unwrap();
        let mut n = Notifier::new(
            Some((UnixDatagram::unbound().unwrap(), addr)),
            Some(Duration::from_millis(40)),
        );
        let mut buf = [0u8; 256];
        n.tick(true, "s");
        let len = manager.recv(&mut buf).unwrap();
        assert!(
            std::str::from_utf8(&buf[..len])
                .unwrap()
                .contains("WATCHDOG=1")
        );
        std::thread::sleep(Duration::from_millis(30));
        n.tick(true, "s");
        let len = manager.recv(&mut buf).unwrap();
        assert_eq!(&buf[..len], b"WATCHDOG=1\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
