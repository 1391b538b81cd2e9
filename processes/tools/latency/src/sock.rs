//! The alternatives a user would otherwise pick: a Unix domain socket
//! (SOCK_STREAM, abstract address: nothing in the file system) and TCP over
//! 127.0.0.1 with TCP_NODELAY, both blocking, each message a little-endian u32
//! length followed by the postcard encoding of the whole struct, written with
//! one `write_all`. The sender's stamp is taken before serializing, the
//! receiver's after deserializing: the copies in and out are the price of the
//! alternative.

use crate::payload::Payload;
use anyhow::{Context, Result, bail};
use shared::clock::now_ns;
use std::io::{ErrorKind, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixListener, UnixStream};
use std::time::{Duration, Instant};

/// Refuse absurd lengths from a broken stream instead of allocating them.
const MAX_MESSAGE: usize = 16 << 20;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SockKind {
    Uds,
    Tcp,
}

pub enum Listener {
    Uds(UnixListener),
    Tcp(TcpListener),
}

pub enum Stream {
    Uds(UnixStream),
    Tcp(TcpStream),
}

impl Read for Stream {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Stream::Uds(s) => s.read(buf),
            Stream::Tcp(s) => s.read(buf),
        }
    }
}

impl Write for Stream {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self {
            Stream::Uds(s) => s.write(buf),
            Stream::Tcp(s) => s.write(buf),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match self {
            Stream::Uds(s) => s.flush(),
            Stream::Tcp(s) => s.flush(),
        }
    }
}

impl Stream {
    /// Blocking, with timeouts so that a dead peer is an error, not a hang;
    /// TCP without Nagle.
    fn configure(&self, timeout: Duration) -> Result<()> {
        match self {
            Stream::Uds(s) => {
                s.set_nonblocking(false)?;
                s.set_read_timeout(Some(timeout))?;
                s.set_write_timeout(Some(timeout))?;
            }
            Stream::Tcp(s) => {
                s.set_nonblocking(false)?;
                s.set_nodelay(true)?;
                s.set_read_timeout(Some(timeout))?;
                s.set_write_timeout(Some(timeout))?;
            }
        }
        Ok(())
    }
}

/// Listen on a fresh endpoint; returns it as the peer's argument: the
/// abstract socket name, or `127.0.0.1:<port>`.
pub fn listen(kind: SockKind, name: &str) -> Result<(Listener, String)> {
    match kind {
        SockKind::Uds => {
            let addr = SocketAddr::from_abstract_name(name.as_bytes())?;
            let l = UnixListener::bind_addr(&addr)
                .with_context(|| format!("bind abstract unix socket `{name}`"))?;
            l.set_nonblocking(true)?;
            Ok((Listener::Uds(l), name.to_string()))
        }
        SockKind::Tcp => {
            let l = TcpListener::bind("127.0.0.1:0").context("bind 127.0.0.1:0")?;
            l.set_nonblocking(true)?;
            let endpoint = l.local_addr()?.to_string();
            Ok((Listener::Tcp(l), endpoint))
        }
    }
}

impl Listener {
    /// The peer's connection, polling `alive` so that a peer that died before
    /// connecting is reported at once.
    pub fn accept(
        &self,
        timeout: Duration,
        mut alive: impl FnMut() -> Result<()>,
    ) -> Result<Stream> {
        let give_up = Instant::now() + timeout;
        loop {
            let r = match self {
                Listener::Uds(l) => l.accept().map(|(s, _)| Stream::Uds(s)),
                Listener::Tcp(l) => l.accept().map(|(s, _)| Stream::Tcp(s)),
            };
            match r {
                Ok(s) => {
                    s.configure(timeout)?;
                    return Ok(s);
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => {}
                Err(e) => return Err(e).context("accept"),
            }
            alive()?;
            if Instant::now() >= give_up {
                bail!("the peer did not connect within {timeout:?}");
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

pub fn connect(kind: SockKind, endpoint: &str, timeout: Duration) -> Result<Stream> {
    let s = match kind {
        SockKind::Uds => {
            let addr = SocketAddr::from_abstract_name(endpoint.as_bytes())?;
            Stream::Uds(
                UnixStream::connect_addr(&addr)
                    .with_context(|| format!("connect to `{endpoint}`"))?,
            )
        }
        SockKind::Tcp => Stream::Tcp(
            TcpStream::connect(endpoint).with_context(|| format!("connect to {endpoint}"))?,
        ),
    };
    s.configure(timeout)?;
    Ok(s)
}

/// Frame and write one message; returns its size on the wire.
fn send<P: Payload>(s: &mut Stream, msg: &P, buf: &mut Vec<u8>) -> Result<usize> {
    buf.clear();
    buf.extend_from_slice(&[0; 4]);
    msg.encode(buf)?;
    let len = u32::try_from(buf.len() - 4).context("message too long")?;
    buf[..4].copy_from_slice(&len.to_le_bytes());
    s.write_all(buf).context("write")?;
    Ok(buf.len())
}

/// Read and decode one message into `msg`; false on a clean end of stream
/// (the other side closed between two messages).
fn recv<P: Payload>(s: &mut Stream, msg: &mut P, buf: &mut Vec<u8>) -> Result<bool> {
    let mut head = [0u8; 4];
    match s.read_exact(&mut head) {
        Ok(()) => {}
        Err(e) if e.kind() == ErrorKind::UnexpectedEof => return Ok(false),
        Err(e) => return Err(e).context("read length"),
    }
    let len = u32::from_le_bytes(head) as usize;
    if len > MAX_MESSAGE {
        bail!("message of {len} bytes: the stream is broken");
    }
    if buf.len() < len {
        buf.resize(len, 0);
    }
    s.read_exact(&mut buf[..len]).context("read message")?;
    msg.decode_into(&buf[..len])?;
    Ok(true)
}

/// The measuring side: `body` gets `round(seq)` -> (one-way ns of the echo,
/// round-trip ns). Returns `body`'s result and the message size on the wire.
pub fn session<P: Payload, R>(
    mut stream: Stream,
    body: impl FnOnce(&mut dyn FnMut(u64) -> Result<(u64, u64)>) -> Result<R>,
) -> Result<(R, usize)> {
    let mut out = P::sample();
    let mut back = P::sample();
    let (mut tx, mut rx) = (Vec::new(), Vec::new());
    let mut wire = 0;
    let mut round = |seq: u64| -> Result<(u64, u64)> {
        let sent = now_ns();
        out.set_seq_stamp(seq, sent);
        wire = send(&mut stream, &*out, &mut tx)?;
        if !recv(&mut stream, &mut *back, &mut rx)? {
            bail!("the peer closed the connection");
        }
        let seen = now_ns();
        if back.seq() != seq {
            bail!("echo of seq {}, expected {seq}", back.seq());
        }
        Ok((
            seen.saturating_sub(back.stamp_ns()),
            seen.saturating_sub(sent),
        ))
    };
    let r = body(&mut round)?;
    Ok((r, wire))
}

/// The peer's side: decode each message, stamp it just before encoding it
/// back, until the measuring side closes the connection.
pub fn echo<P: Payload>(kind: SockKind, endpoint: &str, idle: Duration) -> Result<()> {
    let mut stream = connect(kind, endpoint, idle)?;
    let mut msg = P::sample();
    let mut buf = Vec::new();
    while recv(&mut stream, &mut *msg, &mut buf)? {
        let seq = msg.seq();
        msg.set_seq_stamp(seq, now_ns());
        send(&mut stream, &*msg, &mut buf)?;
    }
    Ok(())
}
