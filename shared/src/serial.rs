//! Serial ports as the drivers use them: open with retry and back-off (a USB
//! adapter may not be there yet), read in chunks stamped when they arrived.
//! A real port and a simulator's pseudo-terminal look the same from here;
//! modem-line calls fail on a pty (ENOTTY) and are best effort only.
//!
//! A [`Line`] is generic over its [`Port`], so that a driver's session, written
//! against `Line<impl Port>`, runs unchanged over the TTY on the vehicle, the
//! simulator's pseudo-terminal and, in unit tests, [`memory`]'s in-process line.

pub mod memory;

use serialport::{ClearBuffer, DataBits, Parity, SerialPort, StopBits, TTYPort};
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Debug, Clone)]
pub struct PortSpec {
    pub path: PathBuf,
    pub baud: u32,
    pub parity: Parity,
}

impl PortSpec {
    pub fn new(path: &Path, baud: u32, parity: Parity) -> Self {
        Self {
            path: path.to_path_buf(),
            baud,
            parity,
        }
    }

    /// Time on the wire for `bytes` bytes with this framing (start, 8 data,
    /// parity, stop): the physical floor of any latency over this line.
    pub fn wire_time(&self, bytes: usize) -> Duration {
        let bits = 10 + usize::from(self.parity != Parity::None);
        Duration::from_secs_f64((bytes * bits) as f64 / self.baud as f64)
    }

    /// A port as vehicle.toml configures it.
    pub fn from_config(port: &crate::config::SerialPort) -> Self {
        Self::new(&port.path, port.baud, parity(port.parity))
    }
}

/// vehicle.toml's parity as the serial port crate names it.
fn parity(p: crate::config::Parity) -> Parity {
    match p {
        crate::config::Parity::None => Parity::None,
        crate::config::Parity::Even => Parity::Even,
        crate::config::Parity::Odd => Parity::Odd,
    }
}

/// What a driver needs of its port: bytes both ways, a timeout on each
/// read and write (a read that times out returns `TimedOut` or
/// `WouldBlock`, as a TTY's does), and a way to drop unread input.
pub trait Port: Read + Write {
    fn set_timeout(&mut self, timeout: Duration);
    /// Discard what arrived and was not read yet; best effort.
    fn clear_input(&mut self);
}

impl Port for TTYPort {
    fn set_timeout(&mut self, timeout: Duration) {
        let _ = SerialPort::set_timeout(self, timeout);
    }

    fn clear_input(&mut self) {
        let _ = self.clear(ClearBuffer::Input);
    }
}

pub struct Line<P: Port = TTYPort> {
    port: P,
    pub spec: PortSpec,
}

#[derive(Debug, thiserror::Error)]
pub enum LineError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl Line {
    /// One attempt to open and configure the port; input left over from before
    /// is discarded so that the first reply parsed is really the first reply.
    pub fn open(spec: &PortSpec) -> Result<Self, serialport::Error> {
        let port = serialport::new(spec.path.to_string_lossy(), spec.baud)
            .data_bits(DataBits::Eight)
            .parity(spec.parity)
            .stop_bits(StopBits::One)
            .timeout(Duration::from_millis(10))
            .open_native()?;
        let _ = port.clear(ClearBuffer::All);
        Ok(Self {
            port,
            spec: spec.clone(),
        })
    }

    /// Open, retrying with capped exponential back-off (100 ms .. 2 s) while
    /// `keep_trying()` holds. Logs when the port is missing and when it appears.
    pub fn open_with_backoff(
        spec: &PortSpec,
        mut keep_trying: impl FnMut(Duration) -> bool,
    ) -> Option<Self> {
        let mut delay = Duration::from_millis(100);
        let mut failures = 0u32;
        loop {
            match Self::open(spec) {
                Ok(line) => {
                    if failures > 0 {
                        tracing::info!("{}: opened after {failures} attempts", spec.path.display());
                    } else {
                        tracing::info!("{}: opened at {} baud", spec.path.display(), spec.baud);
                    }
                    return Some(line);
                }
                Err(e) => {
                    if failures == 0 || failures.is_power_of_two() {
                        tracing::warn!(
                            "{}: cannot open ({e}); retrying every {:?}",
                            spec.path.display(),
                            delay
                        );
                    }
                    failures += 1;
                }
            }
            if !keep_trying(delay) {
                return None;
            }
            delay = (delay * 2).min(Duration::from_secs(2));
        }
    }
}

impl<P: Port> Line<P> {
    /// A line over a port that is already open and configured (the
    /// in-memory line of the tests); `spec` names it in errors.
    pub fn over(port: P, spec: PortSpec) -> Self {
        Self { port, spec }
    }

    /// Read what arrived within `timeout` (possibly nothing), with the
    /// CLOCK_MONOTONIC stamp taken right after the bytes were read.
    pub fn read_chunk<'a>(
        &mut self,
        buf: &'a mut [u8],
        timeout: Duration,
    ) -> Result<(&'a [u8], u64), LineError> {
        self.port.set_timeout(timeout);
        match self.port.read(buf) {
            Ok(n) => Ok((&buf[..n], crate::clock::now_ns())),
            // A signal (the termination request) interrupts a read: not an error.
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                ) =>
            {
                Ok((&buf[..0], crate::clock::now_ns()))
            }
            Err(source) => Err(LineError::Io {
                path: self.spec.path.clone(),
                source,
            }),
        }
    }

    /// Hand `bytes` to the kernel's serial driver. No drain (tcdrain)
    /// after it: every request here is followed by a wait for its answer,
    /// which cannot come before the bytes left, so a drain would only block
    /// the caller for the wire time (on a pseudo-terminal: until the
    /// simulator's device thread has read them) and delay the time it
    /// stamps as written.
    pub fn write_all(&mut self, bytes: &[u8]) -> Result<(), LineError> {
        self.port.set_timeout(Duration::from_millis(200));
        self.port.write_all(bytes).map_err(|source| LineError::Io {
            path: self.spec.path.clone(),
            source,
        })
    }

    /// Discard unread input (before a new request, after garbage).
    pub fn clear_input(&mut self) {
        self.port.clear_input();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_time_counts_start_parity_and_stop_bits() {
        let even = PortSpec::new(Path::new("/dev/null"), 115_200, Parity::Even);
        // 19 bytes x 11 bits at 115200 baud.
        assert_eq!(even.wire_time(19).as_nanos(), 1_814_236);
        let none = PortSpec::new(Path::new("/dev/null"), 19_200, Parity::None);
        assert_eq!(none.wire_time(2).as_micros(), 1041);
    }
}
