//! A device's serial port in simulation: a pseudo-terminal pair whose slave name
//! is symlinked at the path the driver is configured to open. The slave side is
//! kept open here; without it, reads on the master fail with EIO/BrokenPipe as
//! soon as no driver holds the port.

use anyhow::{Context, Result};
use serialport::{SerialPort, TTYPort};
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

pub struct PtyDevice {
    pub master: TTYPort,
    _slave: TTYPort,
    link: PathBuf,
}

impl PtyDevice {
    pub fn create(link: &Path) -> Result<Self> {
        let (mut master, slave) = TTYPort::pair().context("open a pseudo-terminal pair")?;
        let slave_name = slave.name().context("pseudo-terminal without a name")?;
        if let Some(dir) = link.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
        }
        match std::fs::symlink_metadata(link) {
            Ok(m) if m.file_type().is_symlink() => std::fs::remove_file(link)?,
            Ok(_) => anyhow::bail!(
                "{} exists and is not a symlink: not replacing it",
                link.display()
            ),
            Err(_) => {}
        }
        std::os::unix::fs::symlink(&slave_name, link)
            .with_context(|| format!("symlink {} -> {slave_name}", link.display()))?;
        master.set_timeout(Duration::from_millis(5))?;
        Ok(Self {
            master,
            _slave: slave,
            link: link.to_path_buf(),
        })
    }

    /// Read what the driver sent; an empty slice when nothing came in time,
    /// or when a signal broke the read (a device must not die of a SIGCONT).
    pub fn read<'a>(&mut self, buf: &'a mut [u8]) -> Result<&'a [u8]> {
        match self.master.read(buf) {
            Ok(n) => Ok(&buf[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                ) =>
            {
                Ok(&buf[..0])
            }
            Err(e) => Err(e.into()),
        }
    }

    /// Write a reply. A line nobody reads fills up and then drops data, as a
    /// real serial line does; that is not an error.
    pub fn write(&mut self, bytes: &[u8]) -> Result<bool> {
        match self.master.write_all(bytes) {
            Ok(()) => Ok(true),
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => {
                Ok(false)
            }
            Err(e) => Err(e.into()),
        }
    }

    pub fn link(&self) -> &Path {
        &self.link
    }
}

impl Drop for PtyDevice {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.link);
    }
}
