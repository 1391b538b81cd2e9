//! Logs through tracing. A tool (`forkmesh watch`, `status`, ...) and a
//! process run alone (`forkmesh run X`) log to stderr as `RUST_LOG` says
//! (default info). A process of a mesh also writes its full log to
//! `$FORKMESH_LOG_DIR/<process>.log`, which the supervisor sets for its
//! children, and keeps its terminal quiet:
//!
//! | where | `RUST_LOG` unset | `RUST_LOG` set |
//! |---|---|---|
//! | `<log dir>/<process>.log` | info | `RUST_LOG` |
//! | stderr of a process of the mesh | warn | `RUST_LOG` |
//! | stderr of `forkmesh up` itself (supervisor, mission runner) | info | `RUST_LOG` |
//!
//! The lines of `up` itself are state changes (a process started, ready,
//! dead, restarted; a safe stop; with `--mission`, the sequencer's
//! transitions, printed above the live line), so its terminal shows those,
//! every warning of every process, the live line, and no rate line.
//!
//! Nothing is lost when a process dies: each line is one `write(2)` to a
//! file opened with O_APPEND, with no buffer in between; a restarted process
//! appends to its predecessor's file; a panic and the error a process exits
//! with go into the file too. Files are rotated by size ([`RotatingFile`]).

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use tracing_subscriber::EnvFilter;
use tracing_subscriber::Layer;
use tracing_subscriber::fmt::MakeWriter;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

/// Where a process of the mesh writes `<process>.log`.
pub const LOG_DIR_ENV: &str = "FORKMESH_LOG_DIR";

/// The target of lines meant for the log file only (what also went to the
/// terminal by other means: a panic's message, the error a process exits with).
const FILE_ONLY: &str = "forkmesh::file_only";

/// A live line is on stderr, drawn with `\r` and no newline (the mission's
/// progress line). Whoever draws it sets this while holding stderr's lock;
/// a log line erases it first (and clears this), so the log line takes its
/// row and the live line is drawn again below it.
pub static LIVE_LINE: AtomicBool = AtomicBool::new(false);

/// stderr. On a terminal, each log line first erases the row the cursor is
/// on (`\r` and erase-line): the processes of a mesh share `up`'s terminal,
/// and the row may hold `up`'s live line, which is redrawn below. A log
/// file or a pipe gets the lines as they are.
struct TerminalOut;

fn stderr_is_terminal() -> bool {
    static TTY: OnceLock<bool> = OnceLock::new();
    *TTY.get_or_init(|| std::io::IsTerminal::is_terminal(&io::stderr()))
}

struct TerminalWriter(io::StderrLock<'static>);

impl<'a> MakeWriter<'a> for TerminalOut {
    type Writer = TerminalWriter;
    fn make_writer(&'a self) -> Self::Writer {
        TerminalWriter(io::stderr().lock())
    }
}

impl Write for TerminalWriter {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let live = LIVE_LINE.swap(false, Ordering::SeqCst);
        if live || stderr_is_terminal() {
            self.0.write_all(b"\r\x1b[K")?;
        }
        self.0.write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.0.flush()
    }
}

/// A log file is rotated when it would grow past this...
pub const MAX_BYTES: u64 = 8 * 1024 * 1024;
/// ... and this many rotated files are kept (`<process>.log.1` newest), so a
/// process's logs take at most (1 + KEEP) x MAX_BYTES.
pub const KEEP: usize = 3;

/// How much the terminal shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Terminal {
    /// `RUST_LOG`, default info.
    Full,
    /// `RUST_LOG`, default warnings and errors.
    Quiet,
}

/// The filters of the file and the terminal, given `RUST_LOG`.
pub fn filters(rust_log: Option<&str>, terminal: Terminal) -> (String, String) {
    let rust_log = rust_log.map(str::trim).filter(|s| !s.is_empty());
    let file = rust_log.unwrap_or("info").to_string();
    let term = match (rust_log, terminal) {
        (Some(f), _) => f.to_string(),
        (None, Terminal::Full) => "info".to_string(),
        (None, Terminal::Quiet) => "warn".to_string(),
    };
    (file, term)
}

/// A tool, or a process run alone: stderr only, as `RUST_LOG` says.
pub fn init(process: &str) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(TerminalOut)
        .with_target(false)
        .try_init();
    tracing::debug!("{process} logging ready");
}

/// A process of the mesh: with `$FORKMESH_LOG_DIR` set (the supervisor sets
/// it), its log file and a quiet terminal; without, as [`init`].
pub fn init_process(process: &str) {
    match std::env::var_os(LOG_DIR_ENV).filter(|d| !d.is_empty()) {
        Some(dir) => init_to(process, Path::new(&dir), Terminal::Quiet),
        None => init(process),
    }
}

/// Log to `<dir>/<process>.log` and to stderr as `terminal` says. A file
/// that cannot be opened leaves the terminal as [`Terminal::Full`], with a
/// warning: a process never fails for its log.
pub fn init_to(process: &str, dir: &Path, terminal: Terminal) {
    let rust_log = std::env::var("RUST_LOG").ok();
    let path = dir.join(format!("{process}.log"));
    let file = match RotatingFile::open(&path, MAX_BYTES, KEEP) {
        Ok(f) => Arc::new(Mutex::new(f)),
        Err(e) => {
            init(process);
            tracing::warn!(
                "{process}: cannot open its log file {}: {e}; logging to the terminal only",
                path.display()
            );
            return;
        }
    };
    let (file_spec, term_spec) = filters(rust_log.as_deref(), terminal);
    let term_filter = parse_filter(&term_spec).add_directive(
        format!("{FILE_ONLY}=off")
            .parse()
            .expect("a valid directive"),
    );
    let file_filter = parse_filter(&file_spec);
    let term_layer = tracing_subscriber::fmt::layer()
        .with_writer(TerminalOut)
        .with_target(false)
        .with_filter(term_filter);
    let file_layer = tracing_subscriber::fmt::layer()
        .with_writer(SharedFile(file.clone()))
        .with_ansi(false)
        .with_target(false)
        .with_filter(file_filter);
    let installed = tracing_subscriber::registry()
        .with(term_layer)
        .with(file_layer)
        .try_init()
        .is_ok();
    if !installed {
        return;
    }
    let _ = FILE.set(file);
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        tracing::error!(target: FILE_ONLY, "panic: {info}");
        default_hook(info);
    }));
    tracing::info!(
        "{process} (pid {}) logs to {}",
        std::process::id(),
        path.display()
    );
}

/// A bad `RUST_LOG` keeps the default, as `EnvFilter::try_from_default_env`
/// does in [`init`].
fn parse_filter(spec: &str) -> EnvFilter {
    EnvFilter::try_new(spec).unwrap_or_else(|_| EnvFilter::new("info"))
}

static FILE: OnceLock<Arc<Mutex<RotatingFile>>> = OnceLock::new();

/// The error a process exits with: on stderr as ever (`forkmesh: ...`), and
/// in its log file when it has one.
pub fn fatal(message: &str) {
    if FILE.get().is_some() {
        tracing::error!(target: FILE_ONLY, "exiting: {message}");
    }
    eprintln!("forkmesh: {message}");
}

/// The log directory a process of the mesh writes to, if any.
pub fn log_dir() -> Option<PathBuf> {
    std::env::var_os(LOG_DIR_ENV)
        .filter(|d| !d.is_empty())
        .map(PathBuf::from)
}

#[derive(Clone)]
struct SharedFile(Arc<Mutex<RotatingFile>>);

struct Guard<'a>(MutexGuard<'a, RotatingFile>);

impl<'a> MakeWriter<'a> for SharedFile {
    type Writer = Guard<'a>;
    fn make_writer(&'a self) -> Self::Writer {
        // A thread that panicked while writing leaves the file usable.
        Guard(self.0.lock().unwrap_or_else(|e| e.into_inner()))
    }
}

impl Write for Guard<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0.write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.0.flush()
    }
}

/// An append-only log file rotated by size: before a write would take it
/// past `max_bytes`, `<file>.<k>` becomes `<file>.<k+1>` (the oldest of
/// `keep` goes), `<file>` becomes `<file>.1`, and a new `<file>` is opened.
/// Each `write` is one `write(2)` of the whole line (tracing's fmt layer
/// hands over a formatted event at once), with no buffer in between.
///
/// tracing-appender rotates by time only (minutely to daily), not by size,
/// and its non-blocking writer buffers lines in a thread that a SIGKILL
/// takes with it; a supervised process is SIGKILLed when it hangs, and its
/// last lines are the ones wanted.
pub struct RotatingFile {
    path: PathBuf,
    file: File,
    size: u64,
    max_bytes: u64,
    keep: usize,
}

impl RotatingFile {
    /// Open (or create, with its folder) `path` to append to it.
    pub fn open(path: &Path, max_bytes: u64, keep: usize) -> io::Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let file = Self::append(path)?;
        let size = file.metadata()?.len();
        Ok(Self {
            path: path.to_path_buf(),
            file,
            size,
            max_bytes,
            keep,
        })
    }

    fn append(path: &Path) -> io::Result<File> {
        OpenOptions::new().create(true).append(true).open(path)
    }

    /// `<file>.<k>`.
    pub fn rotated(path: &Path, k: usize) -> PathBuf {
        let mut name = path.as_os_str().to_owned();
        name.push(format!(".{k}"));
        PathBuf::from(name)
    }

    fn rotate(&mut self) -> io::Result<()> {
        if self.keep == 0 {
            self.file.set_len(0)?;
        } else {
            for k in (1..self.keep).rev() {
                let from = Self::rotated(&self.path, k);
                if from.exists() {
                    std::fs::rename(&from, Self::rotated(&self.path, k + 1))?;
                }
            }
            std::fs::rename(&self.path, Self::rotated(&self.path, 1))?;
            self.file = Self::append(&self.path)?;
        }
        self.size = 0;
        Ok(())
    }
}

impl Write for RotatingFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.size > 0 && self.size + buf.len() as u64 > self.max_bytes {
            // A rotation that fails (the folder made read-only) goes on
            // writing to the file it has.
            let _ = self.rotate();
        }
        self.file.write_all(buf)?;
        self.size += buf.len() as u64;
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rule_for_files_and_terminals() {
        let quiet = "warn".to_string();
        assert_eq!(
            filters(None, Terminal::Quiet),
            ("info".into(), quiet.clone())
        );
        assert_eq!(filters(Some("  "), Terminal::Quiet), ("info".into(), quiet));
        assert_eq!(
            filters(None, Terminal::Full),
            ("info".into(), "info".into())
        );
        // RUST_LOG decides both, up or down.
        assert_eq!(
            filters(Some("debug"), Terminal::Quiet),
            ("debug".into(), "debug".into())
        );
        assert_eq!(
            filters(Some("error"), Terminal::Full),
            ("error".into(), "error".into())
        );
    }

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("fm_log_{name}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn files_rotate_by_size_and_keep_a_few() {
        let d = dir("rotate");
        let path = d.join("sub/sim.log");
        let mut f = RotatingFile::open(&path, 100, 2).unwrap();
        let line = |i: usize| format!("line {i:03} {}\n", "x".repeat(30));
        // 40 bytes a line: two fit in 100, the third rotates.
        for i in 0..7 {
            f.write_all(line(i).as_bytes()).unwrap();
        }
        let read = |p: &Path| std::fs::read_to_string(p).unwrap_or_default();
        assert_eq!(read(&path), line(6));
        assert_eq!(read(&RotatingFile::rotated(&path, 1)), line(4) + &line(5));
        assert_eq!(read(&RotatingFile::rotated(&path, 2)), line(2) + &line(3));
        assert!(!RotatingFile::rotated(&path, 3).exists(), "only 2 kept");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_restarted_process_appends() {
        let d = dir("append");
        let path = d.join("nav200.log");
        RotatingFile::open(&path, 1000, 2)
            .unwrap()
            .write_all(b"first\n")
            .unwrap();
        let mut f = RotatingFile::open(&path, 1000, 2).unwrap();
        f.write_all(b"second\n").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "first\nsecond\n");
        // Its size counts what was there: the next rotation comes on time.
        assert_eq!(f.size, 13);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_line_longer_than_the_limit_is_written_whole() {
        let d = dir("long");
        let path = d.join("lrf.log");
        let mut f = RotatingFile::open(&path, 10, 1).unwrap();
        f.write_all(b"a line longer than ten bytes\n").unwrap();
        f.write_all(b"next\n").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "next\n");
        assert_eq!(
            std::fs::read_to_string(RotatingFile::rotated(&path, 1)).unwrap(),
            "a line longer than ten bytes\n"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }
}
