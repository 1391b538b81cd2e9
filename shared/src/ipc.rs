//! Typed iceoryx2 ports. Every topic is publish-subscribe with history 1,
//! subscriber buffer 1 and safe overflow, paired with a same-named event
//! service: a publisher notifies after each send, so subscribers can sleep in a
//! WaitSet. The domain (iceoryx2 prefix) keeps one vehicle's mesh, or one test's,
//! apart from every other.
//!
//! Every sample a [`Sub`] hands out has passed [`crate::validate`]: one that
//! breaks a rule (an unknown enum byte, a count over capacity, a NaN, a bool
//! byte other than 0 or 1) is refused, counted ([`Sub::refused`]) and logged
//! (the first at once, then at most every [`REFUSAL_LOG_PERIOD`]), and the
//! caller keeps its previous sample. The subscriber maps a sample as
//! [`Unchecked`] bytes, so that no reference to an unchecked payload exists.

use crate::config::{ConfigError, config_dir};
use crate::topics::{Topic, qos};
use crate::validate::{Invalid, Validate, read_checked};
use iceoryx2::node::{NodeView, NodeWaitFailure};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::cell::Cell;
use std::fmt::Debug;
use std::mem::MaybeUninit;
use std::path::Path;
use std::time::{Duration, Instant};

/// Overrides the whole domain prefix (tests give each run its own).
pub const PREFIX_ENV: &str = "FORKMESH_PREFIX";

#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("iceoryx2: {what}: {detail}")]
    Iceoryx { what: String, detail: String },
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("domain prefix `{prefix}`{source_}: {reason}")]
    Prefix {
        prefix: String,
        /// Where it came from (` (FORKMESH_PREFIX)`), or empty.
        source_: String,
        reason: String,
    },
}

fn iox<E: Debug>(what: impl Into<String>) -> impl FnOnce(E) -> IpcError {
    let what = what.into();
    move |e| IpcError::Iceoryx {
        what,
        detail: format!("{e:?}"),
    }
}

/// The iceoryx2 domain of one mesh: the prefix of every file it creates.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Domain {
    pub prefix: String,
}

/// The longest domain prefix: iceoryx2 appends a service's hash and a
/// suffix to it, within a file name of 255 bytes.
pub const PREFIX_MAX: usize = 64;

impl Domain {
    /// `$FORKMESH_PREFIX`, else config/iceoryx2.toml's `global.prefix` followed
    /// by the vehicle id, so two vehicles on one host never share a service.
    /// Either is checked ([`Domain::check`]) before anything uses it.
    pub fn resolve(vehicle_id: &str) -> Result<Self, IpcError> {
        if let Some(p) = std::env::var_os(PREFIX_ENV) {
            let prefix = p.into_string().map_err(|p| IpcError::Prefix {
                prefix: p.to_string_lossy().into_owned(),
                source_: format!(" ({PREFIX_ENV})"),
                reason: "not UTF-8".into(),
            })?;
            return Self::check(&prefix)
                .map(|()| Self {
                    prefix: prefix.clone(),
                })
                .map_err(|reason| IpcError::Prefix {
                    prefix,
                    source_: format!(" ({PREFIX_ENV})"),
                    reason,
                });
        }
        let base = base_config(&config_dir().join("iceoryx2.toml"))?;
        Self::new(format!("{}{}_", base.global.prefix, vehicle_id))
    }

    /// A domain with a checked prefix.
    pub fn new(prefix: String) -> Result<Self, IpcError> {
        match Self::check(&prefix) {
            Ok(()) => Ok(Self { prefix }),
            Err(reason) => Err(IpcError::Prefix {
                prefix,
                source_: String::new(),
                reason,
            }),
        }
    }

    /// A prefix names files in /dev/shm and /tmp/iceoryx2 and is the name of
    /// the domain's folders of locks and checkpoints, which are removed with
    /// `remove_dir_all`: so it is a plain name, never a path. ASCII letters,
    /// digits, `-` and `_`; it starts with a letter or a digit (never `.`,
    /// `..`, `/` or empty once the trailing `_` is cut) and ends with `_`
    /// (the separator from what iceoryx2 appends); at most [`PREFIX_MAX`].
    pub fn check(prefix: &str) -> Result<(), String> {
        if prefix.is_empty() {
            return Err("empty".into());
        }
        if prefix.len() > PREFIX_MAX {
            return Err(format!("longer than {PREFIX_MAX} bytes"));
        }
        if let Some(c) = prefix
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '-' || *c == '_'))
        {
            return Err(format!(
                "`{}` is not allowed (only ASCII letters, digits, `-` and `_`)",
                c.escape_default()
            ));
        }
        if !prefix.starts_with(|c: char| c.is_ascii_alphanumeric()) {
            return Err("must start with a letter or a digit".into());
        }
        if !prefix.ends_with('_') {
            return Err("must end with `_`".into());
        }
        Ok(())
    }

    pub fn config(&self) -> Result<Config, IpcError> {
        let mut c = base_config(&config_dir().join("iceoryx2.toml"))?;
        c.global.prefix = FileName::new(self.prefix.as_bytes())
            .map_err(iox(format!("prefix `{}`", self.prefix)))?;
        Ok(c)
    }
}

fn base_config(file: &Path) -> Result<Config, IpcError> {
    if !file.exists() {
        return Ok(Config::default());
    }
    let path = FilePath::new(file.as_os_str().as_encoded_bytes())
        .map_err(iox(format!("{}", file.display())))?;
    Config::from_file(&path).map_err(iox(format!("{}", file.display())))
}

/// One process's node on the mesh.
pub struct Mesh {
    node: Node<ipc::Service>,
    pub domain: Domain,
    pub name: String,
    heartbeat: Notifier<ipc::Service>,
    last_beat: std::cell::Cell<std::time::Instant>,
}

/// A listener of an event service (heartbeats, topic wake-ups).
pub type EventListener = Listener<ipc::Service>;

/// How often a process emits its heartbeat at most.
pub const HEARTBEAT_PERIOD: Duration = Duration::from_millis(100);

/// The event service on which process `name` beats (the supervisor listens).
pub fn heartbeat_service(name: &str) -> String {
    format!("forkmesh/heartbeat/{name}")
}

/// Signals: only SIGINT and SIGTERM end a process of the mesh.
///
/// iceoryx2 0.10 installs a handler for every catchable signal the first
/// time it is asked about one (`Node::wait`, a WaitSet's wait); the handler
/// keeps the last signal caught, nothing more, and has no SA_RESTART. So
/// `Node::wait` returns `Interrupt` when *any* of them breaks its sleep (the
/// SIGCONT after a Ctrl-Z or a SIGSTOP, a SIGURG, ...), and
/// `TerminationRequest` only when it is asked while the last signal is
/// SIGINT or SIGTERM, and asking clears it. Taking every `Interrupt` for a
/// stop ended the whole mesh at a `fg`; going on after one without more
/// would lose the SIGTERM that a shell's `kill %1` and systemd send to a
/// stopped job just before their SIGCONT (the SIGCONT is then the last
/// signal). Hence a flag that SIGINT and SIGTERM set and nothing clears,
/// seen by every node of the process (iceoryx2 hands its request to the
/// first that asks); our handler then calls iceoryx2's, whose WaitSets go
/// on seeing the request. SIGTSTP (Ctrl-Z) gets its default action back:
/// caught by iceoryx2 it suspended nothing; now the job stops, like any
/// other in a terminal, and goes on at `fg`. SIGCONT gets its default back
/// too: with iceoryx2's handler (no SA_RESTART) every resume broke the
/// blocking calls of every thread with EINTR (a serial read, a sleep);
/// without a handler the kernel restarts most of them, and what it does not
/// (a WaitSet's epoll_wait) returns `Interrupt`, which is no stop.
mod signals {
    use super::*;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

    static TERMINATION: AtomicBool = AtomicBool::new(false);
    /// iceoryx2's handlers of SIGINT and SIGTERM, called after ours.
    static CHAINED: [AtomicUsize; 2] = [AtomicUsize::new(0), AtomicUsize::new(0)];
    const SIGNALS: [libc::c_int; 2] = [libc::SIGINT, libc::SIGTERM];

    pub fn requested() -> bool {
        TERMINATION.load(Ordering::SeqCst)
    }

    pub fn note(r: Result<(), NodeWaitFailure>) {
        if let Err(NodeWaitFailure::TerminationRequest) = r {
            TERMINATION.store(true, Ordering::SeqCst);
        }
    }

    extern "C" fn on_termination(sig: libc::c_int) {
        TERMINATION.store(true, Ordering::SeqCst);
        let i = usize::from(sig == libc::SIGTERM);
        let previous = CHAINED[i].load(Ordering::SeqCst);
        if previous != 0 {
            // SAFETY: `previous` is the plain handler (not SA_SIGINFO) that
            // was installed for this signal before ours, checked in
            // `install`; iceoryx2's stores the signal in an atomic, which is
            // async-signal-safe.
            let f: extern "C" fn(libc::c_int) = unsafe { std::mem::transmute(previous) };
            f(sig);
        }
    }

    /// Once per process, at its first beat.
    pub fn install(node: &Node<ipc::Service>) {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            // iceoryx2 installs its handlers when it is first asked: now,
            // so that ours go on top and it never replaces them.
            note(node.wait(Duration::ZERO));
            for (i, sig) in SIGNALS.into_iter().enumerate() {
                // SAFETY: sigaction with zeroed structs that we fill; the
                // handler only touches atomics.
                unsafe {
                    let mut old: libc::sigaction = std::mem::zeroed();
                    if libc::sigaction(sig, std::ptr::null(), &mut old) != 0 {
                        continue;
                    }
                    let plain = old.sa_flags & libc::SA_SIGINFO == 0
                        && old.sa_sigaction != libc::SIG_DFL
                        && old.sa_sigaction != libc::SIG_IGN;
                    if plain {
                        CHAINED[i].store(old.sa_sigaction, Ordering::SeqCst);
                    }
                    let mut new: libc::sigaction = std::mem::zeroed();
                    new.sa_sigaction = on_termination as extern "C" fn(libc::c_int) as usize;
                    // No SA_RESTART, as iceoryx2's: a blocking call returns
                    // and the loop sees the request at once.
                    new.sa_flags = 0;
                    libc::sigemptyset(&mut new.sa_mask);
                    libc::sigaction(sig, &new, std::ptr::null_mut());
                }
            }
            // SAFETY: restores the default disposition of two signals.
            unsafe {
                libc::signal(libc::SIGTSTP, libc::SIG_DFL);
                libc::signal(libc::SIGCONT, libc::SIG_DFL);
            }
        });
    }
}

/// What a driver's loop needs of its process: whether to go on, and a
/// sleep that a stop ends. [`Mesh`] is the live one (both beat); a unit
/// test's is [`Deadline`], so a session runs in-process with no iceoryx2.
pub trait Running {
    fn running(&self) -> bool;
    /// Sleep `d`; false when the loop should end.
    fn sleep(&self, d: Duration) -> bool;
}

impl Running for Mesh {
    fn running(&self) -> bool {
        Mesh::running(self)
    }

    fn sleep(&self, d: Duration) -> bool {
        Mesh::sleep(self, d)
    }
}

/// Runs until a point in time: a unit test's [`Running`].
#[derive(Debug, Clone, Copy)]
pub struct Deadline(pub std::time::Instant);

impl Deadline {
    pub fn after(d: Duration) -> Self {
        Self(std::time::Instant::now() + d)
    }
}

impl Running for Deadline {
    fn running(&self) -> bool {
        std::time::Instant::now() < self.0
    }

    fn sleep(&self, d: Duration) -> bool {
        let left = self.0.saturating_duration_since(std::time::Instant::now());
        std::thread::sleep(d.min(left));
        self.running()
    }
}

/// Where a driver's samples go: a [`Pub`] in the process, a
/// `RefCell<Vec<T>>` that keeps them in a unit test.
pub trait Publish<T> {
    fn publish(&self, value: T) -> Result<(), IpcError>;
}

impl<T: Debug + ZeroCopySend + Validate + 'static> Publish<T> for Pub<T> {
    fn publish(&self, value: T) -> Result<(), IpcError> {
        Pub::publish(self, value)
    }
}

impl<T> Publish<T> for std::cell::RefCell<Vec<T>> {
    fn publish(&self, value: T) -> Result<(), IpcError> {
        self.borrow_mut().push(value);
        Ok(())
    }
}

/// True once SIGINT or SIGTERM reached this process (sticky; see [`signals`]).
pub fn termination_requested() -> bool {
    signals::requested()
}

/// For a loop on a WaitSet: whether what its wait returned ends the loop.
/// A termination request does (now or earlier); an `Interrupt` alone is any
/// other signal (the SIGCONT of a resume) and does not.
pub fn terminates(r: iceoryx2::waitset::WaitSetRunResult) -> bool {
    use iceoryx2::waitset::WaitSetRunResult;
    matches!(r, WaitSetRunResult::TerminationRequest) || termination_requested()
}

impl Mesh {
    /// `name` is the process name; it shows in iceoryx2's node list.
    pub fn open(name: &str, domain: &Domain) -> Result<Self, IpcError> {
        let config = domain.config()?;
        let node_name = NodeName::new(name).map_err(iox(format!("node name `{name}`")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(iox(format!("create node `{name}`")))?;
        let heartbeat = event_service(&node, &heartbeat_service(name))?
            .notifier_builder()
            .create()
            .map_err(iox(format!("heartbeat notifier of `{name}`")))?;
        Ok(Self {
            node,
            domain: domain.clone(),
            name: name.to_string(),
            heartbeat,
            last_beat: std::cell::Cell::new(std::time::Instant::now() - HEARTBEAT_PERIOD),
        })
    }

    /// Emit the heartbeat if one is due. It is called from [`Mesh::running`] and
    /// [`Mesh::sleep`], that is from each process's own loop: a loop that hangs
    /// (deadlock, SIGSTOP) stops beating, which a heartbeat thread would hide.
    ///
    /// The first beat of a process installs its signal handling (see
    /// [`signals`]): a process that only reads the mesh and never loops on
    /// it (a test's observer) keeps the default dispositions, so Ctrl-C
    /// still ends it.
    pub fn beat(&self) {
        signals::install(&self.node);
        if self.last_beat.get().elapsed() >= HEARTBEAT_PERIOD {
            self.last_beat.set(std::time::Instant::now());
            if let Err(e) = self.heartbeat.notify() {
                tracing::debug!("heartbeat of {}: {e:?}", self.name);
            }
        }
    }

    /// A listener on another process's heartbeat (the supervisor's side).
    pub fn heartbeat_listener(&self, name: &str) -> Result<Listener<ipc::Service>, IpcError> {
        event_service(&self.node, &heartbeat_service(name))?
            .listener_builder()
            .create()
            .map_err(iox(format!("heartbeat listener of `{name}`")))
    }

    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Remove what dead nodes of this domain left (their ports in every service,
    /// their shared memory): a restarted process then starts clean.
    pub fn cleanup_dead_nodes(&self) -> (u64, u64) {
        let s = self.node.try_cleanup_dead_nodes();
        (s.cleanups, s.failed_cleanups)
    }

    /// False once SIGINT or SIGTERM arrived: the loop should end. Beats.
    pub fn running(&self) -> bool {
        self.beat();
        signals::note(self.node.wait(Duration::ZERO));
        !signals::requested()
    }

    /// Sleep `d`, returning false on a termination request. Beats while it
    /// sleeps, so a long back-off is not mistaken for a hang. Any other
    /// signal that breaks the sleep (SIGCONT after a stop) does not end it.
    pub fn sleep(&self, d: Duration) -> bool {
        let end = std::time::Instant::now() + d;
        loop {
            self.beat();
            let left = end.saturating_duration_since(std::time::Instant::now());
            signals::note(self.node.wait(left.min(HEARTBEAT_PERIOD)));
            if signals::requested() {
                return false;
            }
            if std::time::Instant::now() >= end {
                return true;
            }
        }
    }

    fn pubsub<T: Debug + ZeroCopySend + 'static>(
        &self,
        topic: Topic<T>,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        IpcError,
    > {
        pubsub_service(&self.node, topic)
    }

    fn event(
        &self,
        name: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
        event_service(&self.node, name)
    }

    pub fn publisher<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: Topic<T>,
    ) -> Result<Pub<T>, IpcError> {
        let publisher = self
            .pubsub(topic)?
            .publisher_builder()
            .create()
            .map_err(iox(format!("publisher {}", topic.name)))?;
        let notifier = self
            .event(topic.name)?
            .notifier_builder()
            .create()
            .map_err(iox(format!("notifier {}", topic.name)))?;
        Ok(Pub {
            publisher,
            notifier,
            name: topic.name,
            reported: Cell::new(false),
        })
    }

    /// A publisher of unchecked payload bytes on `topic`: what a foreign or
    /// broken sender can put in shared memory (tests of the validation).
    pub fn raw_publisher<T: Debug + ZeroCopySend + 'static>(
        &self,
        topic: Topic<T>,
    ) -> Result<RawPub<T>, IpcError> {
        let publisher = pubsub_named::<Unchecked<T>>(&self.node, topic.name, topic.buffer)?
            .publisher_builder()
            .create()
            .map_err(iox(format!("publisher {}", topic.name)))?;
        let notifier = self
            .event(topic.name)?
            .notifier_builder()
            .create()
            .map_err(iox(format!("notifier {}", topic.name)))?;
        Ok(RawPub {
            publisher,
            notifier,
            name: topic.name,
        })
    }

    /// A subscriber with its listener, for a loop that waits on the topic.
    pub fn subscriber<T: Debug + ZeroCopySend + Validate + 'static>(
        &self,
        topic: Topic<T>,
    ) -> Result<Sub<T>, IpcError> {
        let poll = self.poller(topic)?;
        let listener = self
            .event(topic.name)?
            .listener_builder()
            .create()
            .map_err(iox(format!("listener {}", topic.name)))?;
        Ok(Sub { poll, listener })
    }

    /// A subscriber without a listener, for a loop that only polls on its
    /// own period (the sequencer, the deliberative layer). It opens one
    /// service instead of two, which shortens a restart, and the topic's
    /// publishers have one listener less to wake on every sample.
    pub fn poller<T: Debug + ZeroCopySend + Validate + 'static>(
        &self,
        topic: Topic<T>,
    ) -> Result<Poll<T>, IpcError> {
        let subscriber = pubsub_named::<Unchecked<T>>(&self.node, topic.name, topic.buffer)?
            .subscriber_builder()
            .buffer_size(topic.buffer)
            .create()
            .map_err(iox(format!("subscriber {}", topic.name)))?;
        Ok(Poll {
            subscriber,
            name: topic.name,
            node: self.name.clone(),
            refused: Cell::new(0),
            logged: Cell::new(None),
        })
    }
}

/// The descriptor a listener's wake-ups arrive on, for a `poll` that waits
/// on it beside other descriptors (the supervisor: pidfds and listeners).
/// Only to poll: reading or closing it is the listener's business.
pub fn listener_fd(listener: &EventListener) -> std::os::fd::RawFd {
    use iceoryx2::prelude::FileDescriptorBased;
    // SAFETY: the handle of a descriptor that lives as long as `listener`;
    // the caller only polls it.
    unsafe { listener.file_descriptor().native_handle() }
}

/// A topic's publish-subscribe service with forkmesh's QoS (see [`qos`]);
/// for tools that need iceoryx2's own ports (the latency tool).
pub fn pubsub_service<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    topic: Topic<T>,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    IpcError,
> {
    pubsub_named::<T>(node, topic.name, topic.buffer)
}

fn pubsub_named<P: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    buffer: usize,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, P, ()>,
    IpcError,
> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<P>()
        .history_size(qos::HISTORY)
        .subscriber_max_buffer_size(buffer)
        .enable_safe_overflow(true)
        .max_publishers(qos::MAX_PUBLISHERS)
        .max_subscribers(qos::MAX_SUBSCRIBERS)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(iox(format!("open {name}")))
}

/// A payload as it lies in shared memory, before it is checked: any bytes.
/// Subscribers map samples as this type, so that nothing holds a `&T` to bytes
/// that may not be a valid `T` (a bool slot with a 2 in it). Same layout
/// (`repr(transparent)` over `MaybeUninit<T>`) and same iceoryx2 type name as
/// `T`, so it connects to the publishers of `T`.
#[repr(transparent)]
pub struct Unchecked<T>(MaybeUninit<T>);

impl<T> Debug for Unchecked<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Unchecked<{}>", std::any::type_name::<T>())
    }
}

// SAFETY: `Unchecked<T>` has the layout of `T` and holds no pointers when `T`
// holds none; it takes `T`'s type name because it is `T`'s bytes.
unsafe impl<T: ZeroCopySend> ZeroCopySend for Unchecked<T> {
    unsafe fn type_name() -> &'static str {
        // SAFETY: the same type, in the same layout.
        unsafe { <T as ZeroCopySend>::type_name() }
    }
}

/// How often a port logs its refused samples at most (the first at once).
pub const REFUSAL_LOG_PERIOD: Duration = Duration::from_secs(5);

/// A topic's event service with forkmesh's QoS.
pub fn event_service(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(qos::MAX_NOTIFIERS)
        .max_listeners(qos::MAX_LISTENERS)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(iox(format!("open event {name}")))
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(iox(format!("service name `{name}`")))
}

/// A publisher with its notifier.
pub struct Pub<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    pub name: &'static str,
    /// Debug builds: a sample of ours that subscribers would refuse was
    /// reported (once per port).
    reported: Cell<bool>,
}

impl<T: Debug + ZeroCopySend + Validate + 'static> Pub<T> {
    /// Send a copy and wake the subscribers.
    pub fn publish(&self, value: T) -> Result<(), IpcError> {
        if cfg!(debug_assertions)
            && let Err(e) = value.check()
            && !self.reported.replace(true)
        {
            // Our own sample breaks the rules its readers apply: a bug here or
            // in the rules (tests run debug builds and see this in the log).
            tracing::error!(
                "{}: publishing a sample subscribers will refuse: {e}",
                self.name
            );
        }
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(iox(format!("loan {}", self.name)))?;
        sample
            .write_payload(value)
            .send()
            .map_err(iox(format!("send {}", self.name)))?;
        self.notify();
        Ok(())
    }

    /// Build the sample in shared memory, without a copy on the stack: for large
    /// payloads (a camera frame). `fill` gets a default-initialised payload.
    pub fn publish_in_place(&self, fill: impl FnOnce(&mut T)) -> Result<(), IpcError>
    where
        T: PlacementDefault,
    {
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(iox(format!("loan {}", self.name)))?;
        // SAFETY: placement_default initialises every byte of the payload in
        // place, so assume_init is sound afterwards.
        let mut sample = unsafe {
            T::placement_default(sample.payload_mut().as_mut_ptr());
            sample.assume_init()
        };
        fill(sample.payload_mut());
        sample.send().map_err(iox(format!("send {}", self.name)))?;
        self.notify();
        Ok(())
    }

    /// Wake the subscribers. A missed deadline is reported by iceoryx2 after
    /// delivering, so it is not an error here.
    fn notify(&self) {
        if let Err(e) = self.notifier.notify() {
            tracing::debug!("notify {}: {e:?}", self.name);
        }
    }
}

/// Publishes raw bytes as a payload of `T` ([`Mesh::raw_publisher`]).
pub struct RawPub<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<ipc::Service, Unchecked<T>, ()>,
    notifier: Notifier<ipc::Service>,
    pub name: &'static str,
}

impl<T: Debug + ZeroCopySend + 'static> RawPub<T> {
    /// Send `bytes` (exactly `size_of::<T>()` of them) and wake the subscribers.
    pub fn publish_bytes(&self, bytes: &[u8]) -> Result<(), IpcError> {
        if bytes.len() != size_of::<T>() {
            return Err(IpcError::Iceoryx {
                what: format!("raw publish {}", self.name),
                detail: format!("{} bytes, the payload has {}", bytes.len(), size_of::<T>()),
            });
        }
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(iox(format!("loan {}", self.name)))?;
        // SAFETY: the loaned payload has room for size_of::<T>() bytes; once
        // they are all written the `Unchecked<T>` (any bytes) is initialised.
        let sample = unsafe {
            std::ptr::copy_nonoverlapping(
                bytes.as_ptr(),
                sample.payload_mut().as_mut_ptr().cast::<u8>(),
                bytes.len(),
            );
            sample.assume_init()
        };
        sample.send().map_err(iox(format!("send {}", self.name)))?;
        if let Err(e) = self.notifier.notify() {
            tracing::debug!("notify {}: {e:?}", self.name);
        }
        Ok(())
    }
}

/// A subscriber with its listener (attach the listener to a WaitSet). Hands
/// out checked samples only (see the module's doc); what it reads is
/// [`Poll`]'s.
pub struct Sub<T: Debug + ZeroCopySend + 'static> {
    poll: Poll<T>,
    listener: Listener<ipc::Service>,
}

impl<T: Debug + ZeroCopySend + 'static> std::ops::Deref for Sub<T> {
    type Target = Poll<T>;

    fn deref(&self) -> &Poll<T> {
        &self.poll
    }
}

/// A subscriber that hands out checked samples only (see the module's doc),
/// without a listener.
pub struct Poll<T: Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<ipc::Service, Unchecked<T>, ()>,
    pub name: &'static str,
    /// The node (process) the port belongs to, for the log.
    node: String,
    refused: Cell<u64>,
    /// When the last refusal was logged, and the count then.
    logged: Cell<Option<(Instant, u64)>>,
}

type UncheckedSample<T> = iceoryx2::sample::Sample<ipc::Service, Unchecked<T>, ()>;

impl<T: Debug + ZeroCopySend + Validate + 'static> Poll<T> {
    fn receive(&self) -> Result<Option<UncheckedSample<T>>, IpcError> {
        self.subscriber
            .receive()
            .map_err(iox(format!("receive {}", self.name)))
    }

    /// The sample's value if it passes [`Validate`], else refused and counted.
    fn checked(&self, s: &UncheckedSample<T>) -> Option<T> {
        // SAFETY: a received sample is `size_of::<T>()` bytes in shared memory,
        // aligned for `T` (iceoryx2 checked the type's size and alignment),
        // and every byte of it was written by a publisher.
        match unsafe { read_checked(s.payload().0.as_ptr()) } {
            Ok(v) => Some(v),
            Err(e) => {
                self.refuse(e);
                None
            }
        }
    }

    fn refuse(&self, e: Invalid) {
        let n = self.refused.get() + 1;
        self.refused.set(n);
        let now = Instant::now();
        match self.logged.get() {
            Some((at, _)) if now.duration_since(at) < REFUSAL_LOG_PERIOD => {}
            last => {
                let since = n - last.map_or(0, |(_, k)| k);
                tracing::warn!(
                    "{}: {}: sample refused: {e} ({since} since the last report, {n} refused in all)",
                    self.node,
                    self.name
                );
                self.logged.set(Some((now, n)));
            }
        }
    }

    /// Samples refused so far by this port (malformed: see [`crate::validate`]).
    pub fn refused(&self) -> u64 {
        self.refused.get()
    }

    /// Look at the newest valid sample in place (no copy: for large payloads,
    /// a frame). The check looks in place too: a sender that rewrote a sample
    /// after sending it (iceoryx2's API does not let it) could change a bool
    /// between the check and `f`, so use it for payloads without bools;
    /// [`Poll::latest`] copies first.
    pub fn with_latest<R>(&self, f: impl FnOnce(&T) -> R) -> Result<Option<R>, IpcError> {
        let mut last = None;
        while let Some(s) = self.receive()? {
            // SAFETY: as in `checked`; the bool bytes are checked before the
            // bytes are looked at as a `T`.
            let ok = unsafe { T::check_bytes(s.payload().0.as_ptr().cast()) }.and_then(|_| {
                // SAFETY: the bool bytes are bools, every other field takes any
                // bit pattern (the contract of `Validate`).
                unsafe { &*s.payload().0.as_ptr() }.check()
            });
            match ok {
                Ok(()) => last = Some(s),
                Err(e) => self.refuse(e),
            }
        }
        // SAFETY: checked above.
        Ok(last.map(|s| f(unsafe { &*s.payload().0.as_ptr() })))
    }

    /// The newest valid sample since the last call, if any (older ones are
    /// dropped, invalid ones refused).
    pub fn latest(&self) -> Result<Option<T>, IpcError> {
        let mut last = None;
        while let Some(s) = self.receive()? {
            if let Some(v) = self.checked(&s) {
                last = Some(v);
            }
        }
        Ok(last)
    }

    /// Every valid sample since the last call, oldest first (up to the
    /// topic's buffer).
    pub fn drain(&self) -> Result<Vec<T>, IpcError> {
        let mut out = Vec::new();
        while let Some(s) = self.receive()? {
            out.extend(self.checked(&s));
        }
        Ok(out)
    }
}

impl<T: Debug + ZeroCopySend + Validate + 'static> Sub<T> {
    /// Consume pending wake-ups (call from the WaitSet callback, or it spins).
    pub fn drain_events(&self) {
        let _ = self.listener.try_wait(|_| {});
    }

    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// Block up to `timeout` for the next sample.
    pub fn wait(&self, timeout: Duration) -> Result<Option<T>, IpcError> {
        if let Some(v) = self.latest()? {
            return Ok(Some(v));
        }
        self.wait_event(timeout);
        self.latest()
    }

    /// Block up to `timeout` for a publisher's wake-up, consuming it.
    ///
    /// iceoryx2 0.10's listener waits on a Unix datagram socket with the
    /// timeout as `SO_RCVTIMEO`, and a timeout of zero there (any duration
    /// under a microsecond, rounded to a timeval) means *no* timeout: the
    /// read blocks until the next wake-up. A loop that waits for what is left
    /// of its cycle asks for zero whenever it runs late, and then slept
    /// until a publisher sent something, forever once none was left (the PLC
    /// bridge of a mesh whose supervisor was killed, and its heartbeat to
    /// the PLC, stopped with the commands). Under a microsecond is a poll.
    pub fn wait_event(&self, timeout: Duration) {
        if timeout < Duration::from_micros(1) {
            let _ = self.listener.try_wait(|_| {});
        } else {
            let _ = self.listener.timed_wait(|_| {}, timeout);
        }
    }
}

/// The nodes of a domain whose process is alive, as (name, pid), by
/// iceoryx2's own liveness (a lock per node that dies with its process).
pub fn alive_nodes(domain: &Domain) -> Result<Vec<(String, u32)>, IpcError> {
    let mut alive = Vec::new();
    Node::<ipc::Service>::list(&domain.config()?, |state| {
        if let NodeState::Alive(view) = state {
            let (name, pid) = view.details().as_ref().map_or_else(
                || ("?".to_string(), 0),
                |d| (d.name().to_string(), d.process_id().value() as u32),
            );
            alive.push((name, pid));
        }
        CallbackProgression::Continue
    })
    .map_err(iox(format!("list the nodes of domain {}", domain.prefix)))?;
    Ok(alive)
}

/// After a mesh stopped: clean its dead nodes through iceoryx2, then remove
/// whatever files of the domain are left, unless a node of the domain is
/// still alive (a `forkmesh watch`, a test's observer): its files are not
/// stale, and removing them would cut it off from the services of the next
/// mesh. Returns the number of files removed.
pub fn clean_domain(domain: &Domain) -> usize {
    if let Ok(mesh) = Mesh::open("cleaner", domain) {
        mesh.cleanup_dead_nodes();
    }
    match alive_nodes(domain) {
        Ok(alive) if alive.is_empty() => remove_domain_files(&domain.prefix),
        Ok(alive) => {
            let list: Vec<String> = alive
                .iter()
                .map(|(n, p)| format!("{n} (pid {p})"))
                .collect();
            tracing::info!(
                "domain {}: leaving its files to the nodes still alive: {}",
                domain.prefix,
                list.join(", ")
            );
            0
        }
        Err(e) => {
            tracing::warn!("domain {}: {e}; leaving its files", domain.prefix);
            0
        }
    }
}

/// Where iceoryx2 (default config) keeps a domain's files, each named with
/// the domain's prefix: shared memory, and its bookkeeping under its root path.
pub const DOMAIN_DIRS: [&str; 4] = [
    "/dev/shm",
    "/tmp/iceoryx2",
    "/tmp/iceoryx2/services",
    "/tmp/iceoryx2/nodes",
];

/// Where iceoryx2 keeps a node's details: a folder per node id (no prefix
/// in its name), the file inside named with the domain's prefix.
const NODE_DIRS: &str = "/tmp/iceoryx2/nodes";

/// Remove what a domain left in the file system (tests, a killed mesh).
pub fn remove_domain_files(prefix: &str) -> usize {
    let mut removed = remove_node_details(Path::new(NODE_DIRS), prefix);
    for dir in DOMAIN_DIRS {
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        for e in entries.flatten() {
            let name = e.file_name();
            if name.to_string_lossy().starts_with(prefix) {
                let p = e.path();
                let ok = if p.is_dir() {
                    std::fs::remove_dir_all(&p).is_ok()
                } else {
                    std::fs::remove_file(&p).is_ok()
                };
                removed += ok as usize;
            }
        }
    }
    removed
}

/// The domain's files in the node folders under `nodes` (a SIGKILLed
/// node whose dead-node cleanup did not run leaves one), and each of those
/// folders that is empty then.
fn remove_node_details(nodes: &Path, prefix: &str) -> usize {
    let mut removed = 0;
    let Ok(folders) = std::fs::read_dir(nodes) else {
        return 0;
    };
    for folder in folders.flatten().map(|e| e.path()).filter(|p| p.is_dir()) {
        let Ok(files) = std::fs::read_dir(&folder) else {
            continue;
        };
        let mut ours = false;
        for f in files.flatten() {
            if f.file_name().to_string_lossy().starts_with(prefix) {
                ours = true;
                removed += std::fs::remove_file(f.path()).is_ok() as usize;
            }
        }
        // Only a folder that held this domain's file, and only once empty:
        // another domain's node may be creating its own folder just now.
        if ours {
            let _ = std::fs::remove_dir(&folder);
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{FRAME_HEIGHT, FRAME_WIDTH, Frame};

    /// Before: a killed truck's node details stayed in their node folders
    /// after `fleet sim` cleaned its domain (the folders carry no prefix).
    #[test]
    fn a_domains_node_details_go_and_another_domains_stay() {
        let root = std::env::temp_dir().join(format!("fm_nodes{}", std::process::id()));
        let (mine, other, empty) = (root.join("111"), root.join("222"), root.join("333"));
        for d in [&mine, &other, &empty] {
            std::fs::create_dir_all(d).unwrap();
        }
        std::fs::write(mine.join("fm_a_node.details"), b"x").unwrap();
        std::fs::write(other.join("fm_b_node.details"), b"x").unwrap();
        assert_eq!(remove_node_details(&root, "fm_a_"), 1);
        assert!(!mine.exists(), "the emptied folder stays");
        assert!(other.join("fm_b_node.details").exists());
        assert!(empty.exists(), "a folder not of this domain went");
        std::fs::remove_dir_all(&root).unwrap();
    }
    use crate::topics;

    /// A wait for what is left of a late cycle (zero, or under the
    /// microsecond a timeval holds) returns at once. Before: iceoryx2 set it
    /// as the socket's receive timeout, where zero means none, and the wait
    /// blocked until a publisher woke it, which in this test is never. The
    /// waits run on a thread of their own so that a hang fails the test.
    #[test]
    fn a_zero_wait_for_a_wakeup_is_a_poll_not_forever() {
        let domain = Domain {
            prefix: format!("fm_w{}_", std::process::id()),
        };
        let (done, finished) = std::sync::mpsc::channel();
        let d = domain.clone();
        std::thread::spawn(move || {
            let mesh = Mesh::open("unit", &d).unwrap();
            let sub = mesh.subscriber(topics::POSE).unwrap();
            let _publisher = mesh.publisher(topics::POSE).unwrap();
            for t in [Duration::ZERO, Duration::from_nanos(500)] {
                sub.wait_event(t);
                assert!(sub.wait(t).unwrap().is_none());
            }
            sub.wait_event(Duration::from_millis(5));
            done.send(()).unwrap();
        });
        let returned = finished.recv_timeout(Duration::from_secs(20));
        clean_domain(&domain);
        assert!(returned.is_ok(), "a zero wait blocked");
    }

    /// A sample with a bool byte of 2, a NaN or an unknown enum byte is
    /// refused and counted by the port, and the good samples around it pass.
    /// Before: `latest()` read any bytes as the payload (a bool of 2 was
    /// undefined behaviour, a NaN pose was acted on).
    #[test]
    fn malformed_samples_are_refused_and_counted_and_good_ones_pass() {
        use crate::msg::{Pose, SequencerState};
        use std::mem::offset_of;
        let domain = Domain {
            prefix: format!("fm_v{}_", std::process::id()),
        };
        {
            let mesh = Mesh::open("unit", &domain).unwrap();
            // The checking subscriber first: publishers of the payload type
            // open the service it created.
            let sub = mesh.subscriber(topics::POSE).unwrap();
            let good = mesh.publisher(topics::POSE).unwrap();
            let raw = mesh.raw_publisher(topics::POSE).unwrap();
            let pose = |seq: u64, valid: u8, x: f64| {
                let mut b = vec![0u8; size_of::<Pose>()];
                b[offset_of!(Pose, seq)..][..8].copy_from_slice(&seq.to_ne_bytes());
                b[offset_of!(Pose, x_m)..][..8].copy_from_slice(&x.to_ne_bytes());
                b[offset_of!(Pose, valid)] = valid;
                b
            };
            good.publish(Pose {
                seq: 1,
                valid: true,
                ..Default::default()
            })
            .unwrap();
            assert_eq!(sub.latest().unwrap().map(|p| p.seq), Some(1));
            raw.publish_bytes(&pose(2, 2, 0.0)).unwrap();
            assert_eq!(sub.latest().unwrap(), None, "a bool byte of 2");
            raw.publish_bytes(&pose(3, 1, f64::NAN)).unwrap();
            assert_eq!(sub.latest().unwrap(), None, "a NaN position");
            assert_eq!(sub.refused(), 2);
            raw.publish_bytes(&pose(4, 1, 2.5)).unwrap();
            let p = sub.latest().unwrap().unwrap();
            assert_eq!((p.seq, p.x_m, p.valid), (4, 2.5, true));
            assert!(raw.publish_bytes(&[0; 3]).is_err(), "wrong size");
            // A topic read sample by sample drops only the bad ones.
            let states = mesh.subscriber(topics::SEQUENCER_STATE).unwrap();
            let raw_states = mesh.raw_publisher(topics::SEQUENCER_STATE).unwrap();
            let states_out = mesh.publisher(topics::SEQUENCER_STATE).unwrap();
            states_out
                .publish(SequencerState {
                    seq: 1,
                    ..Default::default()
                })
                .unwrap();
            let mut bad = vec![0u8; size_of::<SequencerState>()];
            bad[offset_of!(SequencerState, state)] = 200;
            raw_states.publish_bytes(&bad).unwrap();
            states_out
                .publish(SequencerState {
                    seq: 3,
                    ..Default::default()
                })
                .unwrap();
            let got: Vec<u64> = states.drain().unwrap().iter().map(|s| s.seq).collect();
            assert_eq!(got, [1, 3]);
            assert_eq!(states.refused(), 1);
        }
        clean_domain(&domain);
    }

    #[test]
    fn a_domain_prefix_is_a_plain_name() {
        for ok in ["fm_fm01_", "fm_t123x4_", "a_", "fm-1_"] {
            assert_eq!(Domain::check(ok), Ok(()), "{ok}");
        }
        for bad in [
            "",
            "_",
            "__",
            "/",
            "/tmp/x_",
            "../x_",
            "fm_/../_",
            "fm",
            ".x_",
            "fm x_",
            "fm\u{e9}_",
        ] {
            assert!(Domain::check(bad).is_err(), "`{bad}` accepted");
        }
        assert!(Domain::check(&format!("{}_", "a".repeat(PREFIX_MAX))).is_err());
        // SAFETY: this test alone reads or writes FORKMESH_PREFIX.
        unsafe { std::env::set_var(PREFIX_ENV, "/tmp/x_") };
        let e = Domain::resolve("fm01").unwrap_err().to_string();
        unsafe { std::env::remove_var(PREFIX_ENV) };
        assert!(e.contains(PREFIX_ENV) && e.contains("/tmp/x_"), "{e}");
    }

    #[test]
    fn a_frame_goes_through_in_place_and_the_domain_is_cleaned() {
        let domain = Domain {
            prefix: format!("fm_u{}_", std::process::id()),
        };
        {
            let mesh = Mesh::open("unit", &domain).unwrap();
            let publisher = mesh.publisher(topics::SIM_FRAME).unwrap();
            let subscriber = mesh.subscriber(topics::SIM_FRAME).unwrap();
            publisher
                .publish_in_place(|f: &mut Frame| {
                    f.seq = 7;
                    f.width = FRAME_WIDTH as u32;
                    f.height = FRAME_HEIGHT as u32;
                    f.pixels[FRAME_WIDTH * 10 + 3] = 200;
                })
                .unwrap();
            let got = subscriber
                .with_latest(|f| (f.seq, f.width, f.pixels[FRAME_WIDTH * 10 + 3], f.pixels[0]))
                .unwrap();
            assert_eq!(got, Some((7, FRAME_WIDTH as u32, 200, 0)));
            assert!(
                subscriber.with_latest(|f| f.seq).unwrap().is_none(),
                "a sample is read once"
            );
        }
        clean_domain(&domain);
        let left = std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&domain.prefix))
            .count();
        assert_eq!(left, 0);
    }
}
