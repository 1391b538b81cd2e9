//! A stand-in for the sequencer's refresh, for the tools and tests that give
//! the action process a command of their own (`forkmesh latency`, the e2e
//! tests): the action process stops the truck when its command is not
//! refreshed within safety.command_deadline_ms, as it must for a hung
//! sequencer. [`Commander`] republishes the newest command every period,
//! with a new stamp and deadline, from a thread with its own node.

use crate::clock::now_ns;
use crate::ipc::{Domain, IpcError, Mesh};
use crate::msg::ActionCommand;
use crate::topics;
use std::sync::mpsc;
use std::time::Duration;

enum Msg {
    Command(Box<ActionCommand>),
    /// Stop refreshing (a hung sequencer), or start again.
    Silence(bool),
}

pub struct Commander {
    tx: Option<mpsc::Sender<Msg>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Commander {
    /// Refresh every `period`, each copy valid for `deadline`.
    pub fn start(domain: &Domain, period: Duration, deadline: Duration) -> Result<Self, IpcError> {
        let (tx, rx) = mpsc::channel::<Msg>();
        let (ready_tx, ready_rx) = mpsc::channel();
        let domain = domain.clone();
        let thread = std::thread::spawn(move || {
            let publisher = Mesh::open("commander", &domain)
                .and_then(|m| Ok((m.publisher(topics::ACTION_COMMAND)?, m)));
            let (publisher, _mesh) = match publisher {
                Ok(p) => {
                    let _ = ready_tx.send(Ok(()));
                    p
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            let mut current: Option<ActionCommand> = None;
            let mut silent = false;
            loop {
                match rx.recv_timeout(period) {
                    Ok(Msg::Command(c)) => current = Some(*c),
                    Ok(Msg::Silence(s)) => silent = s,
                    Err(mpsc::RecvTimeoutError::Timeout) => {}
                    Err(mpsc::RecvTimeoutError::Disconnected) => return,
                }
                if let Some(c) = current.as_mut().filter(|_| !silent) {
                    c.stamp_ns = now_ns();
                    c.deadline_ns = c.stamp_ns + deadline.as_nanos() as u64;
                    if let Err(e) = publisher.publish(*c) {
                        tracing::warn!("commander: {e}");
                    }
                }
            }
        });
        ready_rx.recv().map_err(|_| IpcError::Iceoryx {
            what: "commander".into(),
            detail: "its thread ended".into(),
        })??;
        Ok(Self {
            tx: Some(tx),
            thread: Some(thread),
        })
    }

    /// The defaults of vehicle.toml's [safety]: every 100 ms, valid 500 ms.
    pub fn with_defaults(domain: &Domain) -> Result<Self, IpcError> {
        let s = crate::config::SafetyConfig::default();
        Self::start(
            domain,
            Duration::from_millis(s.command_refresh_ms),
            Duration::from_millis(s.command_deadline_ms),
        )
    }

    /// Publish `c` now, and keep it fresh until the next one.
    pub fn send(&self, c: ActionCommand) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(Msg::Command(Box::new(c)));
        }
    }

    /// Stop refreshing (as a hung sequencer would), or go on again.
    pub fn silence(&self, silent: bool) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(Msg::Silence(silent));
        }
    }
}

impl Drop for Commander {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
