//! The iceoryx2 cases. Two kinds of ports, on the same services (names in
//! [`crate::payload::topics`], QoS of `shared::topics::qos`: history 1,
//! buffer 1, safe overflow, lossless with one message in flight):
//!
//! - [`Direct`]: iceoryx2's own API, the transport itself. The sender loans a
//!   sample, writes the payload into it, stamps it and calls `send()`; the
//!   receiver reads the stamp in place. Busy: no event service at all.
//!   WaitSet: a notify after each send, the receiver sleeps in a WaitSet and
//!   drains its listener when woken.
//! - [`Helper`]: forkmesh's `shared::ipc` ports as the processes use them,
//!   busy polling: `Pub::publish(value)` (stamp, then loan, copy, send,
//!   notify) and `Sub::latest()` (a copy out); frames `publish_in_place` and
//!   `with_latest`. Its difference to the direct case is what the helpers
//!   cost per hop.
//!
//! WaitSets are created with signal handling disabled: iceoryx2 would
//! otherwise install a SIGINT handler, and Ctrl-C would no longer stop the tool.

use crate::payload::{Payload, STOP_SEQ};
use anyhow::{Context, Result, anyhow, bail};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shared::clock::now_ns;
use shared::ipc::{Domain, Mesh, Pub, Sub};
use shared::topics::{Topic, qos};
use std::time::{Duration, Instant};

/// How a receiver learns that a sample is there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// Spin on `receive` (a core stays busy).
    Busy,
    /// Sleep in a WaitSet on the topic's event service.
    WaitSet,
}

/// Which ports: iceoryx2 directly, or forkmesh's helpers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ports {
    Direct(Wake),
    Helper,
}

/// One side's pair of ports: send on one topic, receive on the other.
pub trait Endpoint<P: Payload> {
    /// Send `template` with `seq`; returns the stamp it carries.
    fn send(&self, template: &P, seq: u64) -> Result<u64>;
    /// The next sample, as (seq, its stamp, now_ns() when it was read).
    fn take(&self) -> Result<Option<(u64, u64, u64)>>;
    /// The listener to sleep on, for the WaitSet case.
    fn listener(&self) -> Option<&Listener<ipc::Service>>;
    /// Consume pending wake-ups.
    fn drain(&self);
}

fn iox<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> anyhow::Error {
    move |e| anyhow!("iceoryx2: {what}: {e:?}")
}

/// iceoryx2's own ports.
pub struct Direct<P: Payload> {
    _mesh: Mesh,
    publisher: Publisher<ipc::Service, P, ()>,
    subscriber: Subscriber<ipc::Service, P, ()>,
    events: Option<(Notifier<ipc::Service>, Listener<ipc::Service>)>,
}

/// The same services, with the same QoS, as the forkmesh topics.
fn pubsub<P: Payload>(
    node: &Node<ipc::Service>,
    topic: Topic<P>,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, P, ()>> {
    Ok(shared::ipc::pubsub_service(node, topic)?)
}

fn event(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
    Ok(shared::ipc::event_service(node, name)?)
}

impl<P: Payload> Direct<P> {
    pub fn open(
        name: &str,
        domain: &Domain,
        tx: Topic<P>,
        rx: Topic<P>,
        wake: Wake,
    ) -> Result<Self> {
        let mesh = Mesh::open(name, domain)?;
        let node = mesh.node();
        let publisher = pubsub(node, tx)?
            .publisher_builder()
            .create()
            .map_err(iox("publisher"))?;
        let subscriber = pubsub(node, rx)?
            .subscriber_builder()
            .buffer_size(qos::SUBSCRIBER_BUFFER)
            .create()
            .map_err(iox("subscriber"))?;
        let events = match wake {
            Wake::Busy => None,
            Wake::WaitSet => Some((
                event(node, tx.name)?
                    .notifier_builder()
                    .create()
                    .map_err(iox("notifier"))?,
                event(node, rx.name)?
                    .listener_builder()
                    .create()
                    .map_err(iox("listener"))?,
            )),
        };
        Ok(Self {
            _mesh: mesh,
            publisher,
            subscriber,
            events,
        })
    }
}

impl<P: Payload> Endpoint<P> for Direct<P> {
    fn send(&self, template: &P, seq: u64) -> Result<u64> {
        let mut sample = self.publisher.loan_uninit().map_err(iox("loan"))?;
        // SAFETY: P is Copy (plain data without Drop or pointers), so a
        // bytewise copy of the valid `template` is a valid P; the loaned
        // sample and the template do not overlap. The copy goes straight into
        // shared memory, never through the stack (frames are 300 KB).
        let mut sample = unsafe {
            std::ptr::copy_nonoverlapping(
                template as *const P,
                sample.payload_mut().as_mut_ptr(),
                1,
            );
            sample.assume_init()
        };
        let stamp = now_ns();
        sample.payload_mut().set_seq_stamp(seq, stamp);
        sample.send().map_err(iox("send"))?;
        if let Some((notifier, _)) = &self.events {
            // A missed deadline is reported after delivering: not an error.
            let _ = notifier.notify();
        }
        Ok(stamp)
    }

    fn take(&self) -> Result<Option<(u64, u64, u64)>> {
        Ok(self.subscriber.receive().map_err(iox("receive"))?.map(|s| {
            let (seq, stamp) = (s.payload().seq(), s.payload().stamp_ns());
            (seq, stamp, now_ns())
        }))
    }

    fn listener(&self) -> Option<&Listener<ipc::Service>> {
        self.events.as_ref().map(|(_, l)| l)
    }

    fn drain(&self) {
        if let Some((_, l)) = &self.events {
            let _ = l.try_wait(|_| {});
        }
    }
}

/// forkmesh's `shared::ipc` ports.
pub struct Helper<P: Payload> {
    _mesh: Mesh,
    tx: Pub<P>,
    rx: Sub<P>,
}

impl<P: Payload> Helper<P> {
    pub fn open(name: &str, domain: &Domain, tx: Topic<P>, rx: Topic<P>) -> Result<Self> {
        let mesh = Mesh::open(name, domain)?;
        Ok(Self {
            tx: mesh.publisher(tx)?,
            rx: mesh.subscriber(rx)?,
            _mesh: mesh,
        })
    }
}

impl<P: Payload> Endpoint<P> for Helper<P> {
    fn send(&self, template: &P, seq: u64) -> Result<u64> {
        P::publish(&self.tx, template, seq)
    }

    fn take(&self) -> Result<Option<(u64, u64, u64)>> {
        Ok(P::take(&self.rx)?.map(|(seq, stamp)| (seq, stamp, now_ns())))
    }

    fn listener(&self) -> Option<&Listener<ipc::Service>> {
        None
    }

    fn drain(&self) {}
}

/// Receive through `ep`, busy or asleep in `waitset`.
struct Receiver<'a, P: Payload, E: Endpoint<P>> {
    ep: &'a E,
    waitset: Option<&'a WaitSet<ipc::Service>>,
    _p: std::marker::PhantomData<P>,
}

impl<P: Payload, E: Endpoint<P>> Receiver<'_, P, E> {
    /// The next sample with seq >= `expect`, as (seq, stamp, seen), or None
    /// at `deadline`. Older seqs are skipped (late answers to the handshake).
    fn next(&self, expect: u64, deadline: Instant) -> Result<Option<(u64, u64, u64)>> {
        let mut spins: u32 = 0;
        loop {
            if let Some(got) = self.ep.take()? {
                if got.0 >= expect {
                    return Ok(Some(got));
                }
                continue;
            }
            match self.waitset {
                None => {
                    spins = spins.wrapping_add(1);
                    if spins.is_multiple_of(1024) && Instant::now() >= deadline {
                        return Ok(None);
                    }
                    std::hint::spin_loop();
                }
                Some(ws) => {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        return Ok(None);
                    }
                    ws.wait_and_process_once_with_timeout(
                        |_| {
                            self.ep.drain();
                            CallbackProgression::Stop
                        },
                        left,
                    )
                    .map_err(iox("waitset"))?;
                }
            }
        }
    }
}

/// A WaitSet on `ep`'s listener, if it has one, attached while `f` runs.
fn with_receiver<P: Payload, E: Endpoint<P>, R>(
    ep: &E,
    f: impl FnOnce(&Receiver<'_, P, E>) -> Result<R>,
) -> Result<R> {
    match ep.listener() {
        None => f(&Receiver {
            ep,
            waitset: None,
            _p: std::marker::PhantomData,
        }),
        Some(listener) => {
            let ws = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .map_err(iox("create waitset"))?;
            let _guard = ws
                .attach_notification(listener)
                .map_err(iox("attach listener"))?;
            f(&Receiver {
                ep,
                waitset: Some(&ws),
                _p: std::marker::PhantomData,
            })
        }
    }
}

/// The measuring side's ports, opened before the peer starts.
pub enum Pinger<P: Payload> {
    Direct(Direct<P>),
    Helper(Helper<P>),
}

impl<P: Payload> Pinger<P> {
    pub fn open(domain: &Domain, ports: Ports) -> Result<Self> {
        Ok(match ports {
            Ports::Direct(wake) => {
                Pinger::Direct(Direct::open("latency", domain, P::PING, P::PONG, wake)?)
            }
            Ports::Helper => Pinger::Helper(Helper::open("latency", domain, P::PING, P::PONG)?),
        })
    }

    /// Run `body` with a round-trip function: `round(i)` sends a ping and
    /// returns (one-way ns of its echo, round-trip ns). `alive` is polled
    /// during the handshake, to fail fast when the peer died.
    pub fn session<R>(
        &self,
        timeout: Duration,
        alive: impl FnMut() -> Result<()>,
        body: impl FnOnce(&mut dyn FnMut(u64) -> Result<(u64, u64)>) -> Result<R>,
    ) -> Result<R> {
        match self {
            Pinger::Direct(ep) => session(ep, timeout, alive, body),
            Pinger::Helper(ep) => session(ep, timeout, alive, body),
        }
    }
}

fn session<P: Payload, E: Endpoint<P>, R>(
    ep: &E,
    timeout: Duration,
    mut alive: impl FnMut() -> Result<()>,
    body: impl FnOnce(&mut dyn FnMut(u64) -> Result<(u64, u64)>) -> Result<R>,
) -> Result<R> {
    let template = P::sample();
    let r = with_receiver(ep, |rx| {
        // Handshake: ping until the peer answers (its subscriber may connect
        // after our first sends).
        let mut seq = 0u64;
        let give_up = Instant::now() + timeout;
        loop {
            alive()?;
            ep.send(&template, seq)?;
            if let Some((got, _, _)) = rx.next(seq, Instant::now() + Duration::from_millis(20))? {
                seq = got + 1;
                break;
            }
            if Instant::now() >= give_up {
                bail!("no answer from the peer within {timeout:?}");
            }
            seq += 1;
        }
        let first = seq;
        let mut round = |i: u64| -> Result<(u64, u64)> {
            let seq = first + i;
            let sent = ep.send(&template, seq)?;
            let (got, stamp, seen) = rx
                .next(seq, Instant::now() + timeout)?
                .with_context(|| format!("no echo of seq {seq} within {timeout:?}"))?;
            if got != seq {
                bail!("echo of seq {got}, expected {seq}: a message was lost");
            }
            Ok((seen.saturating_sub(stamp), seen.saturating_sub(sent)))
        };
        body(&mut round)
    })?;
    ep.send(&template, STOP_SEQ)?;
    Ok(r)
}

/// The peer's side: answer every ping with a pong of the same seq, stamped
/// just before its send, until the stop seq or `idle` without a ping.
pub fn echo<P: Payload>(domain: &Domain, ports: Ports, idle: Duration) -> Result<()> {
    match ports {
        Ports::Direct(wake) => echo_on(
            &Direct::open("latency-peer", domain, P::PONG, P::PING, wake)?,
            idle,
        ),
        Ports::Helper => echo_on(
            &Helper::open("latency-peer", domain, P::PONG, P::PING)?,
            idle,
        ),
    }
}

fn echo_on<P: Payload, E: Endpoint<P>>(ep: &E, idle: Duration) -> Result<()> {
    let template = P::sample();
    with_receiver(ep, |rx| {
        loop {
            let Some((seq, _, _)) = rx.next(0, Instant::now() + idle)? else {
                bail!("no ping for {idle:?}");
            };
            if seq == STOP_SEQ {
                return Ok(());
            }
            ep.send(&template, seq)?;
        }
    })
}
