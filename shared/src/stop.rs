//! Ctrl-C and SIGTERM for a command that runs no iceoryx2 node (whose
//! handlers [`crate::ipc`] chains): the first sets a flag the command's loop
//! looks at (`forkmesh latency` finishes its round trip and cleans up, the
//! fleet manager stops at its next round); a second exits at once. Installed
//! by the command line only, never by library functions that tests call; a
//! signal that was ignored when the command started (a background job)
//! stays ignored.

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    if REQUESTED.swap(true, Ordering::SeqCst) {
        // SAFETY: _exit is async-signal-safe.
        unsafe { libc::_exit(130) }
    }
}

/// True once SIGINT or SIGTERM arrived.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

/// The flag itself, for a loop that takes one.
pub fn flag() -> &'static AtomicBool {
    &REQUESTED
}

pub fn install() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: sigaction with zeroed structs and a handler that only
        // touches an atomic and calls _exit (both async-signal-safe).
        unsafe {
            let mut old: libc::sigaction = std::mem::zeroed();
            if libc::sigaction(sig, std::ptr::null(), &mut old) != 0
                || old.sa_sigaction == libc::SIG_IGN
            {
                continue;
            }
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            libc::sigemptyset(&mut sa.sa_mask);
            sa.sa_flags = libc::SA_RESTART;
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
}
