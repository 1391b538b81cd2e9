//! Checkpoints: what a restarted process needs to go on where its
//! predecessor was (the sequencer's step, the deliberative layer's tasks),
//! written with serde + postcard on every change and replaced atomically
//! (write a temporary file, then rename), so that a SIGKILL at any moment
//! leaves either the old or the new checkpoint, never half of one.
//!
//! They live in `mission.state_dir/<domain prefix>/`: one mesh's checkpoints
//! are never another's. The supervisor removes the folder when a mesh starts
//! and after a clean stop: a checkpoint is for a restart within one run.

use crate::ipc::Domain;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, PoisonError};

/// The folder of a domain's checkpoints.
pub fn dir(state_dir: &Path, domain: &Domain) -> PathBuf {
    state_dir.join(domain.prefix.trim_end_matches('_'))
}

/// Remove a domain's checkpoints (a fresh run). Only for a domain whose
/// prefix is a plain name: `dir` joins it to `state_dir`, and a `/` or `..`
/// in it would point `remove_dir_all` elsewhere.
pub fn clear(state_dir: &Path, domain: &Domain) {
    if let Err(reason) = Domain::check(&domain.prefix) {
        tracing::error!(
            "not removing checkpoints of domain `{}`: {reason}",
            domain.prefix
        );
        return;
    }
    let d = dir(state_dir, domain);
    match std::fs::remove_dir_all(&d) {
        Ok(()) => tracing::debug!("removed checkpoints in {}", d.display()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => tracing::warn!("cannot remove checkpoints in {}: {e}", d.display()),
    }
}

/// What a checkpoint must hold to be taken: its values consistent with each
/// other and within what the process can count on from them (a seq that
/// cannot overflow when counted on, a count that cannot underflow). A file
/// that decodes but breaks a rule is refused like one that does not decode:
/// the process starts fresh.
pub trait Consistent {
    fn check(&self) -> Result<(), String>;
}

/// A [`Consistent`] rule: counters are at most half their type's range
/// (`half`), so a successor has room to count on for longer than any mission
/// runs. The first counter past it is named.
pub fn room_to_count<T: PartialOrd + std::fmt::Display + Copy>(
    counters: &[(&str, T)],
    half: T,
) -> Result<(), String> {
    match counters.iter().find(|(_, v)| *v > half) {
        Some((what, v)) => Err(format!("{what} {v} leaves no room to count on")),
        None => Ok(()),
    }
}

/// A checkpoint's bytes (postcard).
pub fn encode<T: Serialize>(value: &T) -> std::io::Result<Vec<u8>> {
    postcard::to_stdvec(value).map_err(std::io::Error::other)
}

/// A checkpoint from its bytes, if they decode and it is [`Consistent`];
/// else why not ("not readable (...)", "inconsistent (...)").
pub fn decode<T: DeserializeOwned + Consistent>(bytes: &[u8]) -> Result<T, String> {
    let v: T = postcard::from_bytes(bytes).map_err(|e| format!("not readable ({e})"))?;
    v.check().map_err(|why| format!("inconsistent ({why})"))?;
    Ok(v)
}

pub struct Checkpoint {
    path: PathBuf,
    last: Vec<u8>,
}

impl Checkpoint {
    pub fn new(state_dir: &Path, domain: &Domain, name: &str) -> Self {
        Self {
            path: dir(state_dir, domain).join(format!("{name}.ckpt")),
            last: Vec::new(),
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The checkpoint a predecessor left, if any. One that cannot be read or
    /// decoded, or that is not [`Consistent`], is reported and ignored (the
    /// process starts fresh).
    pub fn load<T: DeserializeOwned + Consistent>(&mut self) -> Option<T> {
        let bytes = match std::fs::read(&self.path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
            Err(e) => {
                tracing::warn!("checkpoint {}: {e}; starting fresh", self.path.display());
                return None;
            }
        };
        match decode::<T>(&bytes) {
            Ok(v) => {
                self.last = bytes;
                Some(v)
            }
            Err(why) => {
                tracing::warn!(
                    "checkpoint {} is {why}; starting fresh",
                    self.path.display()
                );
                None
            }
        }
    }

    /// Write `value` if it differs from what was last written.
    pub fn save<T: Serialize>(&mut self, value: &T) -> std::io::Result<bool> {
        let bytes = encode(value)?;
        if bytes == self.last {
            return Ok(false);
        }
        if let Some(d) = self.path.parent() {
            std::fs::create_dir_all(d)?;
        }
        let tmp = self.path.with_extension("tmp");
        std::fs::write(&tmp, &bytes)?;
        std::fs::rename(&tmp, &self.path)?;
        self.last = bytes;
        Ok(true)
    }
}

/// A checkpoint written off the caller's thread, the newest value winning:
/// a control loop hands a value over and goes on, and a value handed over
/// while the last is still being written replaces the one waiting (it is
/// never dropped for an older one), so the file ends with the newest value
/// offered. The writer thread leaves real-time scheduling (file writes are
/// not the control loop's work) and ends when this is dropped, after writing
/// what was still waiting.
pub struct Background<T> {
    slot: Option<Arc<Slot<T>>>,
}

struct Slot<T> {
    /// The value waiting to be written, and whether the owner is gone.
    waiting: Mutex<(Option<T>, bool)>,
    wake: Condvar,
}

impl<T: Serialize + Send + 'static> Background<T> {
    /// Start the writer of `checkpoint`; `what` names it in the log and the
    /// thread's name. Without a thread (refused by the system) nothing is
    /// kept, and the log says so.
    pub fn start(mut checkpoint: Checkpoint, what: &'static str) -> Self {
        let slot = Arc::new(Slot {
            waiting: Mutex::new((None, false)),
            wake: Condvar::new(),
        });
        let theirs = Arc::clone(&slot);
        let spawned = std::thread::Builder::new()
            .name(format!("{what}-saver"))
            .spawn(move || {
                crate::rt::leave_realtime();
                loop {
                    let next = {
                        let mut g = theirs
                            .waiting
                            .lock()
                            .unwrap_or_else(PoisonError::into_inner);
                        while g.0.is_none() && !g.1 {
                            g = theirs.wake.wait(g).unwrap_or_else(PoisonError::into_inner);
                        }
                        match g.0.take() {
                            Some(v) => v,
                            None => return,
                        }
                    };
                    if let Err(e) = checkpoint.save(&next) {
                        tracing::warn!("{what} checkpoint {}: {e}", checkpoint.path().display());
                    }
                }
            });
        match spawned {
            Ok(_) => Self { slot: Some(slot) },
            Err(e) => {
                tracing::warn!("{what} checkpoint: no writer thread ({e}); not kept");
                Self { slot: None }
            }
        }
    }

    /// Hand `value` to the writer, replacing one still waiting.
    pub fn offer(&self, value: T) {
        if let Some(slot) = &self.slot {
            slot.waiting
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .0 = Some(value);
            slot.wake.notify_one();
        }
    }
}

impl<T> Drop for Background<T> {
    fn drop(&mut self) {
        if let Some(slot) = &self.slot {
            slot.waiting
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .1 = true;
            slot.wake.notify_one();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_counter_past_half_its_range_is_named() {
        let half = u32::MAX / 2;
        assert_eq!(room_to_count(&[("a", 1u32), ("b", half)], half), Ok(()));
        assert_eq!(
            room_to_count(&[("a", 1u32), ("b", half + 1)], half),
            Err(format!("b {} leaves no room to count on", half + 1))
        );
    }

    #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    struct S {
        step: u32,
        name: String,
    }

    impl Consistent for S {
        fn check(&self) -> Result<(), String> {
            if self.step < 100 {
                Ok(())
            } else {
                Err(format!("step {} of 100", self.step))
            }
        }
    }

    #[test]
    fn the_background_writer_ends_with_the_newest_value() {
        let root = std::env::temp_dir().join(format!("fm_ckpt_bg_{}", std::process::id()));
        let domain = Domain {
            prefix: "fm_t2_".into(),
        };
        let writer = Background::start(Checkpoint::new(&root, &domain, "bg"), "test");
        for step in 0..50u32 {
            writer.offer(S {
                step,
                name: "x".repeat(step as usize),
            });
        }
        // Dropping it writes what was still waiting, then the thread ends.
        drop(writer);
        let path = Checkpoint::new(&root, &domain, "bg").path().to_path_buf();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        let last = loop {
            let got = Checkpoint::new(&root, &domain, "bg").load::<S>();
            if got.as_ref().is_some_and(|s| s.step == 49) || std::time::Instant::now() > deadline {
                break got;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        };
        assert_eq!(
            last.map(|s| s.step),
            Some(49),
            "{} does not hold the newest value",
            path.display()
        );
        clear(&root, &domain);
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn saves_on_change_and_loads_back() {
        let root = std::env::temp_dir().join(format!("fm_ckpt_{}", std::process::id()));
        let domain = Domain {
            prefix: "fm_t1_".into(),
        };
        let mut c = Checkpoint::new(&root, &domain, "seq");
        assert_eq!(c.load::<S>(), None);
        let v = S {
            step: 3,
            name: "engage".into(),
        };
        assert!(c.save(&v).unwrap());
        assert!(!c.save(&v).unwrap(), "unchanged: not written again");
        let mut again = Checkpoint::new(&root, &domain, "seq");
        assert_eq!(again.load::<S>(), Some(v));
        // A corrupt file is ignored, not a crash.
        std::fs::write(again.path(), [0xff, 0xff, 0xff]).unwrap();
        assert_eq!(Checkpoint::new(&root, &domain, "seq").load::<S>(), None);
        // So is one that decodes but is not consistent.
        let mut c = Checkpoint::new(&root, &domain, "seq");
        c.save(&S {
            step: 1000,
            name: String::new(),
        })
        .unwrap();
        assert_eq!(Checkpoint::new(&root, &domain, "seq").load::<S>(), None);
        clear(&root, &domain);
        assert!(!dir(&root, &domain).exists());
        let _ = std::fs::remove_dir_all(&root);
    }
}
