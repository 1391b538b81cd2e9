//! The right to run a domain's mesh, taken before `forkmesh up` touches
//! anything (checkpoints, device links, shared memory, the PLC) and held
//! until the mesh is stopped and cleaned. A second `forkmesh up` in the
//! domain of a running mesh is refused with the running supervisor's pid:
//! taking the mesh over would recreate its device links, clear its
//! checkpoints and lose the running mission's task and its pallet. See
//! `shared::lock` for why a kernel record lock and not a pid file or
//! iceoryx2's node list.

use anyhow::{Result, bail};
use shared::ipc::Domain;
use shared::lock::{self, Held, LockError};
use std::time::{Duration, Instant};

/// How long a launch waits for the processes of a mesh whose supervisor
/// died: they follow it (PR_SET_PDEATHSIG, SIGTERM) within tens of ms, or
/// within their stop timeout (at most 3 s in config/mesh.toml).
pub const EARLIER_MESH_GRACE: Duration = Duration::from_secs(4);

/// Held for as long as the mesh runs; see the module doc.
#[derive(Debug)]
pub struct Launch {
    _up: Held,
}

impl Launch {
    /// Take the domain, or say who has it. Then wait for any process of
    /// the domain still alive (`forkmesh run X`, or a child of a killed
    /// supervisor that has not exited yet): after the grace, refuse with
    /// its name and pid rather than start a second one beside it. A mesh
    /// without a simulator of its own (`sim` false: a real vehicle, or a
    /// truck of the fleet world) starts beside the simulator that holds the
    /// domain's [`lock::SIM`]: that is its world, not a second mesh.
    pub fn claim(domain: &Domain, sim: bool) -> Result<Self> {
        let up = match lock::acquire(domain, lock::UP) {
            Ok(h) => h,
            Err(LockError::Held { pid, .. }) => bail!(
                "a mesh already runs in domain {}: its supervisor is pid {pid}; \
                 not starting a second one (stop it first: kill -INT {pid})",
                domain.prefix
            ),
            Err(e) => return Err(e.into()),
        };
        let ours: &[&str] = if sim {
            &[lock::UP]
        } else {
            &[lock::UP, lock::SIM]
        };
        let start = Instant::now();
        let mut said = false;
        loop {
            let others = lock::held(domain, ours)?;
            if others.is_empty() {
                return Ok(Self { _up: up });
            }
            let list = others
                .iter()
                .map(|(name, pid)| format!("{name} (pid {pid})"))
                .collect::<Vec<_>>()
                .join(", ");
            if start.elapsed() >= EARLIER_MESH_GRACE {
                bail!(
                    "already running in domain {} without a supervisor: {list}; \
                     not starting a mesh beside it (stop it first)",
                    domain.prefix
                );
            }
            if !said {
                tracing::info!("waiting for {list} to exit");
                said = true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}
