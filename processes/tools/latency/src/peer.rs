//! The other processes of a measurement: the echo peer, the CPU burner of the
//! load cases and the stamp child of the tests. They are the measuring
//! executable itself, started again with `latency-peer <role> <args...>`.
//!
//! Nothing may outlive the tool. Every child is held by a [`ChildGuard`] that
//! kills and reaps it when dropped (errors and panics included). A child also
//! asks the kernel for SIGKILL when its parent dies (PR_SET_PDEATHSIG), and
//! checks that the parent it was started by is still its parent, since the
//! parent may have died before the prctl: then even a SIGKILLed tool leaves
//! no busy loop behind.

use crate::iox::{self, Ports, Wake};
use crate::payload::{Payload, PayloadKind};
use crate::sock::{self, SockKind};
use anyhow::{Context, Result, bail};
use shared::ipc::Domain;
use shared::msg::{Frame, Pose, Scan};
use std::ffi::OsString;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The forkmesh subcommand that routes to [`peer_main`].
pub const PEER_SUBCOMMAND: &str = "latency-peer";
/// The pid of the process that started a peer (checked against getppid).
const PARENT_ENV: &str = "FORKMESH_LATENCY_PARENT";
/// A peer gives up after this long without a message.
const PEER_IDLE: Duration = Duration::from_secs(30);

/// How to start the peer: an executable and the arguments before the role.
#[derive(Debug, Clone)]
pub struct Peer {
    pub exe: PathBuf,
    pub leading: Vec<OsString>,
}

impl Peer {
    /// This executable again, as `<exe> latency-peer <role> ...` (forkmesh).
    pub fn current_exe() -> Result<Self> {
        Ok(Self {
            exe: std::env::current_exe().context("find the running executable")?,
            leading: vec![PEER_SUBCOMMAND.into()],
        })
    }

    /// An executable whose argv is `<exe> <role> ...`, such as the
    /// `forkmesh-latency-peer` binary of this crate.
    pub fn standalone(exe: impl Into<PathBuf>) -> Self {
        Self {
            exe: exe.into(),
            leading: Vec::new(),
        }
    }

    pub fn command(&self, role: &str, args: &[&str]) -> Command {
        let mut c = Command::new(&self.exe);
        c.args(&self.leading).arg(role).args(args);
        c.env(PARENT_ENV, std::process::id().to_string());
        c.stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        // A process group of its own: Ctrl-C at the terminal reaches only the
        // tool, which then stops its children in order.
        c.process_group(0);
        c
    }

    pub fn spawn(&self, role: &str, args: &[&str]) -> Result<ChildGuard> {
        let what = format!("peer `{role} {}`", args.join(" "));
        let child = self
            .command(role, args)
            .spawn()
            .with_context(|| format!("start {what} from {}", self.exe.display()))?;
        Ok(ChildGuard {
            child: Some(child),
            what,
        })
    }
}

/// A child process that is killed and reaped when the guard goes.
pub struct ChildGuard {
    child: Option<Child>,
    what: String,
}

impl ChildGuard {
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, |c| c.id())
    }

    /// Err if the child has already exited (it should still be working).
    pub fn check_alive(&mut self) -> Result<()> {
        if let Some(c) = self.child.as_mut()
            && let Some(status) = c.try_wait()?
        {
            bail!("{} exited early: {status}", self.what);
        }
        Ok(())
    }

    /// Wait up to `timeout` for a clean exit; kill it after that.
    pub fn finish(mut self, timeout: Duration) -> Result<()> {
        let Some(mut c) = self.child.take() else {
            return Ok(());
        };
        let give_up = Instant::now() + timeout;
        loop {
            if let Some(status) = c.try_wait()? {
                if !status.success() {
                    bail!("{} failed: {status}", self.what);
                }
                return Ok(());
            }
            if Instant::now() >= give_up {
                let _ = c.kill();
                let _ = c.wait();
                bail!("{} did not stop within {timeout:?}: killed", self.what);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Kill now (the burner has no clean end).
    pub fn kill(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        self.stop();
    }
}

#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum, serde::Serialize,
)]
pub enum Transport {
    #[value(name = "iox-busy")]
    #[serde(rename = "iox-busy")]
    IoxBusy,
    #[value(name = "iox-wait")]
    #[serde(rename = "iox-wait")]
    IoxWait,
    #[value(name = "fm-ipc")]
    #[serde(rename = "fm-ipc")]
    FmIpc,
    #[value(name = "uds")]
    #[serde(rename = "uds")]
    Uds,
    #[value(name = "tcp")]
    #[serde(rename = "tcp")]
    Tcp,
}

impl Transport {
    pub const ALL: [Transport; 5] = [
        Transport::IoxBusy,
        Transport::IoxWait,
        Transport::FmIpc,
        Transport::Uds,
        Transport::Tcp,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Transport::IoxBusy => "iox-busy",
            Transport::IoxWait => "iox-wait",
            Transport::FmIpc => "fm-ipc",
            Transport::Uds => "uds",
            Transport::Tcp => "tcp",
        }
    }

    pub fn parse(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .with_context(|| {
                format!("unknown transport `{s}` (iox-busy, iox-wait, fm-ipc, uds, tcp)")
            })
    }

    pub fn describe(self) -> &'static str {
        match self {
            Transport::IoxBusy => {
                "iceoryx2 ports, stamp right before send(), receiver busy-polls and reads in place"
            }
            Transport::IoxWait => {
                "the same, with a notify after send; the receiver sleeps in a WaitSet"
            }
            Transport::FmIpc => {
                "forkmesh's shared::ipc, busy poll: stamp, Pub::publish(value) (loan, copy, send, notify), Sub::latest() (copy out); frames in place"
            }
            Transport::Uds => {
                "Unix domain socket (stream, abstract address), u32 length + postcard, blocking"
            }
            Transport::Tcp => "TCP over 127.0.0.1, TCP_NODELAY, u32 length + postcard, blocking",
        }
    }
}

/// Kill this process when its parent dies, and end at once if the parent
/// that started it is already gone. Returns the parent's pid, to watch.
fn tie_to_parent() -> Result<i32> {
    // SAFETY: prctl(PR_SET_PDEATHSIG) takes a signal number and touches no
    // memory of ours.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong);
    }
    // SAFETY: getppid has no preconditions.
    let parent = unsafe { libc::getppid() };
    match std::env::var(PARENT_ENV)
        .ok()
        .and_then(|p| p.parse::<i32>().ok())
    {
        Some(expected) if expected != parent => bail!("started by pid {expected}, which is gone"),
        Some(expected) => Ok(expected),
        None => Ok(parent),
    }
}

/// The entry point of the other processes: `role` and its arguments, as the
/// measuring side passes them after `latency-peer`:
///
/// - `echo <transport> <payload> <endpoint>`: answer pings until told to stop
///   (transport iox-busy, iox-wait, fm-ipc, uds or tcp; payload pose, scan or
///   frame; endpoint: the iceoryx2 domain prefix, the abstract socket name,
///   or `127.0.0.1:<port>`);
/// - `burn`: a CPU-bound busy loop until killed (the load cases);
/// - `stamp`: print `now_ns()` on stdout and exit (the tests).
pub fn peer_main(role: &str, args: &[String]) -> Result<()> {
    let parent = tie_to_parent()?;
    match (role, args) {
        ("echo", [transport, payload, endpoint]) => {
            let transport = Transport::parse(transport)?;
            match PayloadKind::parse(payload)? {
                PayloadKind::Pose => echo::<Pose>(transport, endpoint),
                PayloadKind::Scan => echo::<Scan>(transport, endpoint),
                PayloadKind::Frame => echo::<Frame>(transport, endpoint),
            }
            .with_context(|| format!("latency peer: echo {} {payload}", transport.name()))
        }
        ("burn", []) => burn(parent),
        ("stamp", []) => {
            println!("{}", shared::clock::now_ns());
            Ok(())
        }
        _ => bail!(
            "usage: latency-peer echo <iox-busy|iox-wait|fm-ipc|uds|tcp> <pose|scan|frame> <endpoint> | burn | stamp (got `{role} {}`)",
            args.join(" ")
        ),
    }
}

impl Transport {
    /// The iceoryx2 ports of the case, if it is one.
    pub fn ports(self) -> Option<Ports> {
        match self {
            Transport::IoxBusy => Some(Ports::Direct(Wake::Busy)),
            Transport::IoxWait => Some(Ports::Direct(Wake::WaitSet)),
            Transport::FmIpc => Some(Ports::Helper),
            Transport::Uds | Transport::Tcp => None,
        }
    }

    /// The socket of the case, if it is one.
    pub fn socket(self) -> Option<SockKind> {
        match self {
            Transport::Uds => Some(SockKind::Uds),
            Transport::Tcp => Some(SockKind::Tcp),
            _ => None,
        }
    }
}

fn echo<P: Payload>(transport: Transport, endpoint: &str) -> Result<()> {
    if let Some(ports) = transport.ports() {
        let domain = Domain {
            prefix: endpoint.to_string(),
        };
        iox::echo::<P>(&domain, ports, PEER_IDLE)
    } else if let Some(kind) = transport.socket() {
        sock::echo::<P>(kind, endpoint, PEER_IDLE)
    } else {
        unreachable!("every transport is iceoryx2 or a socket")
    }
}

/// Spin on integer work until killed; look at the parent now and then in case
/// both the death signal and the guard failed.
fn burn(parent: i32) -> Result<()> {
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    loop {
        for _ in 0..10_000_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
        }
        std::hint::black_box(x);
        // SAFETY: getppid has no preconditions.
        if unsafe { libc::getppid() } != parent {
            return Ok(());
        }
    }
}
