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

#[cfg(test)]
mod tests {
    use super::*;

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
