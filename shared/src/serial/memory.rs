//! An in-process serial line for the drivers' unit tests: [`pair`] gives the
//! driver's [`MemoryPort`] (a [`Port`](super::Port), so a [`Line`](super::Line)
//! runs over it) and the device's [`DeviceEnd`], which a test plays with the
//! device's codec in a thread of its own. Bytes cross in order and are never
//! lost; a read waits up to its timeout for the first byte and then returns
//! what is there, as a TTY's read does. A side that is dropped hangs the line
//! up: the other side's reads then fail with `BrokenPipe`.

use std::collections::VecDeque;
use std::io::{Error, ErrorKind, Read, Write};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

#[derive(Default)]
struct Wire {
    to_device: VecDeque<u8>,
    to_driver: VecDeque<u8>,
    /// One side was dropped.
    hung_up: bool,
}

#[derive(Default)]
struct Shared {
    wire: Mutex<Wire>,
    moved: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Wire> {
        // A test thread that panicked holding the lock leaves the bytes as
        // they were: still a consistent wire.
        self.wire.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Wait up to `timeout` until `queue` holds a byte, then take up to
    /// `buf.len()` of them. Ok(0) when none came in time.
    fn read(
        &self,
        buf: &mut [u8],
        timeout: Duration,
        queue: fn(&mut Wire) -> &mut VecDeque<u8>,
    ) -> std::io::Result<usize> {
        let deadline = Instant::now() + timeout;
        let mut wire = self.lock();
        loop {
            let q = queue(&mut wire);
            if !q.is_empty() {
                let n = buf.len().min(q.len());
                for (b, v) in buf.iter_mut().zip(q.drain(..n)) {
                    *b = v;
                }
                return Ok(n);
            }
            if wire.hung_up {
                return Err(Error::new(ErrorKind::BrokenPipe, "the other side hung up"));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(0);
            }
            wire = self
                .moved
                .wait_timeout(wire, left)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    fn write(&self, bytes: &[u8], queue: fn(&mut Wire) -> &mut VecDeque<u8>) {
        queue(&mut self.lock()).extend(bytes);
        self.moved.notify_all();
    }

    fn hang_up(&self) {
        self.lock().hung_up = true;
        self.moved.notify_all();
    }
}

fn to_device(w: &mut Wire) -> &mut VecDeque<u8> {
    &mut w.to_device
}

fn to_driver(w: &mut Wire) -> &mut VecDeque<u8> {
    &mut w.to_driver
}

/// The driver's side of an in-memory line.
pub struct MemoryPort {
    shared: Arc<Shared>,
    timeout: Duration,
}

/// The device's side of an in-memory line.
pub struct DeviceEnd {
    shared: Arc<Shared>,
}

/// A connected pair: the driver's port and the device's end.
pub fn pair() -> (MemoryPort, DeviceEnd) {
    let shared = Arc::new(Shared::default());
    (
        MemoryPort {
            shared: shared.clone(),
            timeout: Duration::ZERO,
        },
        DeviceEnd { shared },
    )
}

impl Read for MemoryPort {
    /// As a TTY with a timeout: `TimedOut` when nothing came within it.
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self.shared.read(buf, self.timeout, to_driver)? {
            0 if !buf.is_empty() => Err(ErrorKind::TimedOut.into()),
            n => Ok(n),
        }
    }
}

impl Write for MemoryPort {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.shared.write(bytes, to_device);
        Ok(bytes.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl super::Port for MemoryPort {
    fn set_timeout(&mut self, timeout: Duration) {
        self.timeout = timeout;
    }

    fn clear_input(&mut self) {
        self.shared.lock().to_driver.clear();
    }
}

impl Drop for MemoryPort {
    fn drop(&mut self) {
        self.shared.hang_up();
    }
}

impl DeviceEnd {
    /// What the driver sent, waiting up to `timeout` for the first byte;
    /// empty when nothing came. Err once the driver's side is dropped and
    /// everything it sent was read.
    pub fn read(&self, timeout: Duration) -> std::io::Result<Vec<u8>> {
        let mut buf = [0u8; 4096];
        let n = self.shared.read(&mut buf, timeout, to_device)?;
        Ok(buf[..n].to_vec())
    }

    /// Send bytes to the driver.
    pub fn write(&self, bytes: &[u8]) {
        self.shared.write(bytes, to_driver);
    }
}

impl Drop for DeviceEnd {
    fn drop(&mut self) {
        self.shared.hang_up();
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Line, PortSpec};
    use super::*;
    use std::path::Path;

    fn line(port: MemoryPort) -> Line<MemoryPort> {
        let spec = PortSpec::new(Path::new("memory"), 19_200, serialport::Parity::None);
        Line::over(port, spec)
    }

    #[test]
    fn bytes_cross_in_order_and_a_quiet_read_times_out() {
        let (port, dev) = pair();
        let mut line = line(port);
        let mut buf = [0u8; 8];
        let t = Instant::now();
        let (got, _) = line
            .read_chunk(&mut buf, Duration::from_millis(20))
            .unwrap();
        assert!(got.is_empty());
        assert!(t.elapsed() >= Duration::from_millis(15), "did not wait");
        line.write_all(b"PP\n").unwrap();
        assert_eq!(dev.read(Duration::ZERO).unwrap(), b"PP\n");
        dev.write(b"0123456789");
        let (got, _) = line.read_chunk(&mut buf, Duration::ZERO).unwrap();
        assert_eq!(got, b"01234567", "at most the buffer");
        line.clear_input();
        let (got, _) = line.read_chunk(&mut buf, Duration::ZERO).unwrap();
        assert!(got.is_empty(), "cleared input came back: {got:?}");
    }

    #[test]
    fn a_read_wakes_when_bytes_arrive_and_a_hang_up_is_an_error() {
        let (port, dev) = pair();
        let mut line = line(port);
        let writer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            dev.write(b"x");
            dev
        });
        let mut buf = [0u8; 8];
        let (got, _) = line.read_chunk(&mut buf, Duration::from_secs(5)).unwrap();
        assert_eq!(got, b"x");
        drop(writer.join().unwrap());
        assert!(line.read_chunk(&mut buf, Duration::ZERO).is_err());
    }
}
