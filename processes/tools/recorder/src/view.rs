//! `forkmesh view`: a live Foxglove WebSocket server with the recorder's
//! Foxglove channels, so Foxglove connects to a running mesh. Subscribes
//! (only) to the topics that have a Foxglove view, converts a sample with
//! the recorder's own [`Natives::convert`] when a client asks for one of
//! its channels, and hands each client its messageData frames.
//!
//! Threads: the subscriber loop (a WaitSet, as in the recorder) converts
//! and fans out; one thread per client writes to its socket. Between them
//! each client has a bounded [`Outbox`]: a client that reads slowly fills
//! its own outbox, which then drops its oldest frames (counted), so it
//! never holds up the loop, the mesh (subscriber only, safe overflow) or
//! another client. Each client's socket has a small send buffer, so the
//! backlog of a slow client lies in its outbox, where it is bounded and
//! counted, rather than in kernel buffers.

use crate::catalog::{self, Entry, NativeOptions, Natives, RawSub};
use crate::foxglove_ws::{self as ws, Channel, Session};
use crate::record::WallClock;
use anyhow::{Context, Result};
use iceoryx2::prelude::*;
use shared::ipc::{Domain, Mesh, terminates};
use std::collections::VecDeque;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tungstenite::http::{HeaderValue, StatusCode};
use tungstenite::protocol::CloseFrame;
use tungstenite::protocol::frame::coding::CloseCode;
use tungstenite::{Message, WebSocket};

/// Foxglove's default connection string; loopback only.
pub const DEFAULT_BIND: &str = "127.0.0.1:8765";

/// Most bytes of frames waiting for one client before its oldest go, by
/// default (`--outbox-kib`; 4 MiB, ten full-size camera images).
pub const OUTBOX_MAX_BYTES: usize = 4 << 20;

/// A client socket's send buffer (the kernel doubles it).
const SEND_BUFFER_BYTES: libc::c_int = 128 << 10;

/// How long a client thread waits for frames before it looks at the
/// client's own messages and at a stop request.
const CLIENT_POLL: Duration = Duration::from_millis(20);

/// A write that makes no progress this long ends the client (it stopped
/// reading altogether; Foxglove reconnects by itself).
const WRITE_TIMEOUT: Duration = Duration::from_secs(30);

/// At a stop, how long the client threads get to close by themselves
/// before their sockets are shut (one blocked in a write to a client that
/// reads nothing would wait for its write timeout).
const CLOSE_GRACE: Duration = Duration::from_millis(500);

#[derive(clap::Args, Debug, Clone)]
pub struct ViewArgs {
    /// Address to listen on. Loopback by default; another interface only
    /// when named here (e.g. 0.0.0.0:8765: anyone who reaches it sees the mesh).
    #[arg(long, default_value = DEFAULT_BIND)]
    pub bind: SocketAddr,
    /// Only the Foxglove channels of these topics (e.g. resource/pose resource/scan); default all.
    #[arg(long, num_args = 1..)]
    pub topics: Vec<String>,
    /// Camera images on /camera: every n-th pixel of every n-th row.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u16).range(1..))]
    pub image_scale: u16,
    /// No /camera channel (sim/frame is not even subscribed to).
    #[arg(long)]
    pub no_images: bool,
    /// Most KiB of frames waiting for one client; past it a client that
    /// reads too slowly loses its oldest frames (counted). A frame larger
    /// than this (a full-size image is 410 KiB) is never sent.
    #[arg(long, default_value_t = (OUTBOX_MAX_BYTES >> 10) as u32, value_parser = clap::value_parser!(u32).range(16..))]
    pub outbox_kib: u32,
    /// Stop after this long, s (default: at SIGINT or SIGTERM).
    #[arg(long)]
    pub duration_s: Option<f64>,
}

/// Frames waiting for one client, at most `max_bytes` of them: past that
/// the oldest are dropped and counted (the client sees the newest state).
#[derive(Debug)]
pub struct Outbox {
    state: Mutex<OutboxState>,
    ready: Condvar,
    max_bytes: usize,
}

#[derive(Debug, Default)]
struct OutboxState {
    frames: VecDeque<Vec<u8>>,
    bytes: usize,
    dropped: u64,
}

impl Outbox {
    pub fn new(max_bytes: usize) -> Self {
        Self {
            state: Mutex::default(),
            ready: Condvar::new(),
            max_bytes,
        }
    }

    fn lock(&self) -> MutexGuard<'_, OutboxState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Queue a frame, dropping the oldest to make room; one larger than the
    /// whole outbox is dropped itself.
    pub fn push(&self, frame: Vec<u8>) {
        let mut s = self.lock();
        if frame.len() > self.max_bytes {
            s.dropped += 1;
            return;
        }
        while s.bytes + frame.len() > self.max_bytes {
            let Some(old) = s.frames.pop_front() else {
                break;
            };
            s.bytes -= old.len();
            s.dropped += 1;
        }
        s.bytes += frame.len();
        s.frames.push_back(frame);
        drop(s);
        self.ready.notify_one();
    }

    /// Every frame queued, oldest first, waiting up to `wait` for one.
    pub fn take(&self, wait: Duration) -> Vec<Vec<u8>> {
        let s = self.lock();
        let (mut s, _) = self
            .ready
            .wait_timeout_while(s, wait, |s| s.frames.is_empty())
            .unwrap_or_else(|p| p.into_inner());
        s.bytes = 0;
        s.frames.drain(..).collect()
    }

    pub fn dropped(&self) -> u64 {
        self.lock().dropped
    }
}

/// A connected client, as the subscriber loop sees it.
struct Peer {
    id: u64,
    session: Session,
    outbox: Arc<Outbox>,
}

/// The connected clients.
#[derive(Default)]
struct Hub {
    peers: Mutex<Vec<Peer>>,
}

impl Hub {
    fn lock(&self) -> MutexGuard<'_, Vec<Peer>> {
        self.peers.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn wants(&self, channels: &[u32]) -> bool {
        self.lock()
            .iter()
            .any(|p| channels.iter().any(|&c| p.session.is_subscribed(c)))
    }
}

/// What a view served, for its last log line and the tests.
#[derive(Debug, Default)]
pub struct Served {
    pub clients: u64,
    /// Messages converted (once each, whatever the number of clients).
    pub messages: u64,
    /// Frames dropped because a client's outbox was full.
    pub dropped: u64,
    pub refused: u64,
    pub seconds: f64,
}

/// The channels the view can serve for `entries`.
fn served_channels(entries: &[Entry]) -> Vec<Channel> {
    let fed: Vec<&str> = entries
        .iter()
        .flat_map(|e| catalog::feeds(e.name).iter().copied())
        .collect();
    ws::channels(&fed)
}

/// Serve `domain` on `args.bind` until a termination request (or
/// `args.duration_s`).
pub fn view(domain: &Domain, args: &ViewArgs) -> Result<Served> {
    let mut entries = catalog::select(&args.topics).map_err(anyhow::Error::msg)?;
    entries.retain(|e| !catalog::feeds(e.name).is_empty());
    if args.no_images {
        entries.retain(|e| e.name != shared::topics::SIM_FRAME.name);
    }
    let channels = Arc::new(served_channels(&entries));
    anyhow::ensure!(
        !channels.is_empty(),
        "none of the topics asked has a Foxglove channel"
    );
    // Each topic's channel ids, in `entries`' order.
    let feeds: Vec<Vec<u32>> = entries
        .iter()
        .map(|e| {
            channels
                .iter()
                .filter(|c| catalog::feeds(e.name).contains(&c.topic))
                .map(|c| c.id)
                .collect()
        })
        .collect();
    let listener =
        TcpListener::bind(args.bind).with_context(|| format!("listen on {}", args.bind))?;
    listener
        .set_nonblocking(true)
        .context("a non-blocking listener")?;
    let addr = listener.local_addr().context("the listener's address")?;
    let mesh = Mesh::open("view", domain)?;
    let subs: Vec<Box<dyn RawSub>> = entries
        .iter()
        .map(|e| e.subscriber(&mesh))
        .collect::<Result<_, _>>()?;
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    let mut guards = Vec::new();
    for s in &subs {
        guards.push(waitset.attach_notification(s.listener())?);
    }
    let _tick = waitset.attach_interval(Duration::from_millis(100))?;
    let mut natives = Natives::new(NativeOptions {
        image_scale: usize::from(args.image_scale),
    });
    let topics: Vec<&str> = channels.iter().map(|c| c.topic).collect();
    if addr.ip().is_loopback() {
        tracing::info!(
            "listening on ws://{addr} (Foxglove: open connection, Foxglove WebSocket), channels {}",
            topics.join(" ")
        );
    } else {
        tracing::warn!(
            "listening on ws://{addr}, not loopback: anyone who reaches this address sees the mesh; channels {}",
            topics.join(" ")
        );
    }
    let clock = WallClock::now();
    let hub = Arc::new(Hub::default());
    let stop = Arc::new(AtomicBool::new(false));
    let dropped_total = Arc::new(AtomicU64::new(0));
    let session_id = crate::record::wall_ns().to_string();
    let mut clients: Vec<(std::thread::JoinHandle<()>, Option<TcpStream>)> = Vec::new();
    let mut served = Served::default();
    let start = Instant::now();
    let mut buffer = Vec::new();
    let mut next_id = 0u64;
    let mut error: Option<anyhow::Error> = None;
    let mut step = || -> Result<()> {
        loop {
            match listener.accept() {
                Ok((stream, peer)) => {
                    let shut = stream.try_clone().ok();
                    next_id += 1;
                    served.clients += 1;
                    let client = Client {
                        id: next_id,
                        peer,
                        hub: hub.clone(),
                        channels: channels.clone(),
                        stop: stop.clone(),
                        dropped: dropped_total.clone(),
                        session_id: session_id.clone(),
                        outbox_bytes: (args.outbox_kib as usize) << 10,
                    };
                    let thread = std::thread::Builder::new()
                        .name(format!("view-client-{next_id}"))
                        .spawn(move || client.serve(stream))
                        .context("start a client thread")?;
                    clients.push((thread, shut));
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) => {
                    tracing::warn!("accept: {e}");
                    break;
                }
            }
        }
        clients.retain(|(c, _)| !c.is_finished());
        for (i, sub) in subs.iter().enumerate() {
            let _ = sub.listener().try_wait(|_| {});
            let wanted = hub.wants(&feeds[i]);
            let name = entries[i].name;
            let entry = &entries[i];
            sub.drain(&mut buffer, &mut |bytes| {
                if !wanted {
                    return;
                }
                let stamp = entry.header(bytes).map_or(0, |(s, _)| s);
                let timestamp = if stamp == 0 {
                    crate::record::wall_ns()
                } else {
                    clock.wall(stamp)
                };
                for n in natives.convert(name, bytes, |s| clock.wall(s)) {
                    let Some(channel) = channels.iter().find(|c| c.topic == n.topic) else {
                        continue;
                    };
                    let payload = n.json.to_string();
                    served.messages += 1;
                    for p in hub.lock().iter() {
                        if let Some(sub) = p.session.subscription(channel.id) {
                            p.outbox
                                .push(ws::message_data(sub, timestamp, payload.as_bytes()));
                        }
                    }
                }
            })?;
        }
        Ok(())
    };
    let run = crate::record::wake_until_stopped(
        &waitset,
        &mesh,
        args.duration_s.map(|d| (start, d)),
        &mut error,
        &mut step,
    );
    if let Ok(r) = run
        && terminates(r)
    {
        tracing::debug!("view: termination requested");
    }
    stop.store(true, Ordering::SeqCst);
    let grace = Instant::now() + CLOSE_GRACE;
    while Instant::now() < grace && clients.iter().any(|(c, _)| !c.is_finished()) {
        std::thread::sleep(Duration::from_millis(10));
    }
    for (c, shut) in clients {
        if !c.is_finished()
            && let Some(s) = shut
        {
            let _ = s.shutdown(std::net::Shutdown::Both);
        }
        let _ = c.join();
    }
    served.dropped = dropped_total.load(Ordering::SeqCst);
    served.refused = natives.refused;
    served.seconds = start.elapsed().as_secs_f64();
    if let Some(e) = error {
        return Err(e);
    }
    run.context("the view's wait set")?;
    tracing::info!(
        "view stopped after {:.1} s: {} clients, {} messages converted, {} frames dropped (a client's outbox full), {} payloads refused by the checks",
        served.seconds,
        served.clients,
        served.messages,
        served.dropped,
        served.refused
    );
    Ok(served)
}

/// One client's thread: the handshake, serverInfo and advertise, then its
/// frames out and its (un)subscribe requests in, until it leaves or the
/// view stops.
struct Client {
    id: u64,
    peer: SocketAddr,
    hub: Arc<Hub>,
    channels: Arc<Vec<Channel>>,
    stop: Arc<AtomicBool>,
    dropped: Arc<AtomicU64>,
    session_id: String,
    outbox_bytes: usize,
}

impl Client {
    fn serve(self, stream: TcpStream) {
        let outbox = Arc::new(Outbox::new(self.outbox_bytes));
        let result = self.run(stream, &outbox);
        self.hub.lock().retain(|p| p.id != self.id);
        let dropped = outbox.dropped();
        self.dropped.fetch_add(dropped, Ordering::SeqCst);
        match result {
            Ok(sent) => tracing::info!(
                "client {} ({}) left: {sent} frames sent, {dropped} dropped (outbox full)",
                self.id,
                self.peer
            ),
            Err(e) => tracing::info!(
                "client {} ({}) ended: {e:#}; {dropped} frames dropped (outbox full)",
                self.id,
                self.peer
            ),
        }
    }

    fn run(&self, stream: TcpStream, outbox: &Arc<Outbox>) -> Result<u64> {
        stream.set_nonblocking(false)?;
        stream.set_nodelay(true)?;
        stream.set_read_timeout(Some(Duration::from_secs(5)))?;
        stream.set_write_timeout(Some(WRITE_TIMEOUT))?;
        set_send_buffer(&stream, SEND_BUFFER_BYTES);
        let mut socket = tungstenite::accept_hdr(stream, choose_subprotocol)
            .map_err(|e| anyhow::anyhow!("handshake: {e}"))?;
        socket.get_mut().set_read_timeout(None)?;
        tracing::info!("client {} connected from {}", self.id, self.peer);
        socket.send(Message::text(ws::server_info(
            "forkmesh view",
            &self.session_id,
        )))?;
        socket.send(Message::text(ws::advertise(&self.channels)))?;
        self.hub.lock().push(Peer {
            id: self.id,
            session: Session::default(),
            outbox: outbox.clone(),
        });
        let mut sent = 0u64;
        while !self.stop.load(Ordering::Relaxed) {
            let frames = outbox.take(CLIENT_POLL);
            if !frames.is_empty() {
                for f in frames {
                    socket.write(Message::binary(f))?;
                    sent += 1;
                }
                socket.flush()?;
            }
            if !self.read_requests(&mut socket)? {
                return Ok(sent);
            }
        }
        let _ = socket.close(Some(CloseFrame {
            code: CloseCode::Away,
            reason: "the view stops".into(),
        }));
        let _ = socket.flush();
        Ok(sent)
    }

    /// The client's messages that have arrived, without waiting; false
    /// when it closed the connection.
    fn read_requests(&self, socket: &mut WebSocket<TcpStream>) -> Result<bool> {
        socket.get_mut().set_nonblocking(true)?;
        let mut replies = Vec::new();
        let open = loop {
            match socket.read() {
                Ok(Message::Text(text)) => {
                    let mut peers = self.hub.lock();
                    if let Some(p) = peers.iter_mut().find(|p| p.id == self.id) {
                        replies.extend(p.session.handle(text.as_str(), &self.channels));
                    }
                }
                Ok(Message::Binary(_)) => replies.push(ws::status(
                    ws::status_level::ERROR,
                    "this server takes no client messages (no clientPublish)",
                )),
                Ok(Message::Close(_)) => break false,
                Ok(_) => {}
                Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    break true;
                }
                Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => {
                    break false;
                }
                Err(e) => {
                    socket.get_mut().set_nonblocking(false)?;
                    return Err(e.into());
                }
            }
        };
        socket.get_mut().set_nonblocking(false)?;
        for r in replies {
            socket.send(Message::text(r))?;
        }
        if !open {
            let _ = socket.flush();
        }
        Ok(open)
    }
}

/// The handshake: the client must offer `foxglove.websocket.v1`, which
/// the answer then names.
#[allow(clippy::result_large_err)] // tungstenite's callback type
fn choose_subprotocol(req: &Request, mut resp: Response) -> Result<Response, ErrorResponse> {
    let offered = req
        .headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|p| p.trim() == ws::SUBPROTOCOL);
    if !offered {
        let mut refusal = ErrorResponse::new(Some(format!(
            "this server speaks the WebSocket subprotocol {} only",
            ws::SUBPROTOCOL
        )));
        *refusal.status_mut() = StatusCode::BAD_REQUEST;
        return Err(refusal);
    }
    resp.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_static(ws::SUBPROTOCOL),
    );
    Ok(resp)
}

/// A small send buffer: a slow client's backlog stays in its outbox.
fn set_send_buffer(stream: &TcpStream, bytes: libc::c_int) {
    // SAFETY: setsockopt on a socket this process owns, with a c_int
    // option value of the size given.
    let r = unsafe {
        libc::setsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_SNDBUF,
            (&bytes as *const libc::c_int).cast(),
            size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if r != 0 {
        tracing::debug!("SO_SNDBUF: {}", std::io::Error::last_os_error());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_outbox_drops_its_oldest_frames_and_counts_them() {
        let o = Outbox::new(10);
        o.push(vec![1; 4]);
        o.push(vec![2; 4]);
        o.push(vec![3; 4]);
        assert_eq!(o.dropped(), 1);
        assert_eq!(o.take(Duration::ZERO), vec![vec![2; 4], vec![3; 4]]);
        o.push(vec![4; 11]);
        assert_eq!(o.dropped(), 2, "larger than the outbox: dropped itself");
        assert!(o.take(Duration::from_millis(1)).is_empty());
        o.push(vec![5; 10]);
        assert_eq!(o.take(Duration::ZERO).len(), 1, "emptied: room again");
    }

    #[test]
    fn a_waiting_client_wakes_at_the_first_frame() {
        let o = Arc::new(Outbox::new(100));
        let producer = {
            let o = o.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(20));
                o.push(vec![7]);
            })
        };
        let t = Instant::now();
        let frames = o.take(Duration::from_secs(10));
        producer.join().unwrap();
        assert_eq!(frames, vec![vec![7]]);
        assert!(t.elapsed() < Duration::from_secs(5));
    }

    #[test]
    fn only_the_channels_of_the_topics_asked_are_served() {
        let some = catalog::select(&["resource/pose".into(), "resource/scan".into()]).unwrap();
        let topics: Vec<&str> = served_channels(&some).iter().map(|c| c.topic).collect();
        assert_eq!(topics, ["/pose", "/tf", "/scan"]);
        assert_eq!(
            served_channels(&catalog::all()).len(),
            crate::foxglove::CHANNELS.len()
        );
    }
}
