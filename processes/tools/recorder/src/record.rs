//! The recorder process: subscribes to every topic of a domain (subscriber
//! only, so it cannot slow a publisher: a full buffer overwrites its own
//! oldest sample) and writes each sample twice into an MCAP file: its raw
//! payload on a channel named after the service, and its Foxglove view
//! ([`crate::foxglove`]) where it has one.

use crate::catalog::{self, Entry, NativeOptions, Natives, RawSub};
use anyhow::{Context, Result};
use iceoryx2::prelude::*;
use mcap::records::MessageHeader;
use shared::ipc::{Domain, Mesh, terminates};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Message encoding (and schema encoding) of the raw channels: the
/// payload's bytes as `#[repr(C)]` lays them out on this host.
pub const RAW_ENCODING: &str = "forkmesh.repr_c";

#[derive(clap::Args, Debug, Clone)]
pub struct RecordArgs {
    /// The MCAP file to write.
    #[arg(short = 'o', long, default_value = "target/forkmesh/recording.mcap")]
    pub output: PathBuf,
    /// Only these topics (e.g. resource/pose resource/scan); default all.
    #[arg(long, num_args = 1..)]
    pub topics: Vec<String>,
    /// Camera images on /camera: every n-th pixel of every n-th row.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u16).range(1..))]
    pub image_scale: u16,
    /// No camera images at all (neither sim/frame raw nor /camera).
    #[arg(long)]
    pub no_images: bool,
    /// Stop after this long, s (default: at SIGINT or SIGTERM).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Never overwrite: if the file exists, write the next free segment
    /// (`run.mcap`, then `run.1.mcap`, `run.2.mcap`, ...). The supervised
    /// recorder (`forkmesh up --record`) runs so, so that a restarted one keeps
    /// what its predecessor wrote.
    #[arg(long)]
    pub segment: bool,
    /// Also record the log lines of the mesh's processes from this folder
    /// (`<process>.log`, on `/log`); default: $FORKMESH_LOG_DIR, which the
    /// supervisor sets for its children.
    #[arg(long)]
    pub log_dir: Option<PathBuf>,
}

/// Foxglove channel of the processes' log lines.
pub const LOG_CHANNEL: &str = "/log";

/// The recording's own Foxglove channels besides the topics' ones: the log
/// lines, the map's scene and the vehicle's outline (schema names).
pub const OWN_CHANNELS: [(&str, &str); 3] = [
    (LOG_CHANNEL, "foxglove.Log"),
    ("/map", "foxglove.SceneUpdate"),
    ("/vehicle", "foxglove.SceneUpdate"),
];

/// The map and the outline are written at the start and again this often,
/// so that a player that seeks finds them near any moment.
pub const STATIC_EVERY: Duration = Duration::from_secs(10);

/// The static scene of this vehicle: its map (vehicle.toml's `site.map`, the
/// one the mission runner points the mesh at) and its outline. What does not
/// load is left out with a warning: the recording goes on without it.
fn static_scene() -> Vec<crate::foxglove::Native> {
    let cfg = match shared::config::VehicleConfig::load_default() {
        Ok(c) => c,
        Err(e) => {
            tracing::warn!("recorder: no map or outline in the recording: {e}");
            return Vec::new();
        }
    };
    let mut out = vec![crate::foxglove::vehicle_scene(&cfg.geometry, 0)];
    match shared::map::Map::load(&cfg.site.map) {
        Ok(map) => out.push(crate::foxglove::map_scene(&map, 0)),
        Err(e) => tracing::warn!("recorder: no map in the recording: {e}"),
    }
    out
}

/// The first of `file`, `<stem>.1.<ext>`, `<stem>.2.<ext>`, ... for which
/// `exists` is false.
pub fn next_segment(file: &std::path::Path, exists: impl Fn(&std::path::Path) -> bool) -> PathBuf {
    if !exists(file) {
        return file.to_path_buf();
    }
    let stem = file
        .file_stem()
        .map_or_else(Default::default, |s| s.to_string_lossy().into_owned());
    let ext = file.extension().map(|e| e.to_string_lossy().into_owned());
    (1u32..)
        .map(|n| {
            let name = match &ext {
                Some(ext) => format!("{stem}.{n}.{ext}"),
                None => format!("{stem}.{n}"),
            };
            file.with_file_name(name)
        })
        .find(|f| !exists(f))
        .expect("a free segment name")
}

/// What a recording held, for the log and the figures.
#[derive(Debug, Default)]
pub struct Recorded {
    pub messages: BTreeMap<String, u64>,
    pub refused: u64,
    /// Samples not written because the writer was too far behind.
    pub dropped: u64,
    pub seconds: f64,
}

pub(crate) fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Monotonic stamps (every payload's) to wall time (MCAP's and Foxglove's).
#[derive(Debug, Clone, Copy)]
pub struct WallClock {
    offset_ns: i128,
}

impl WallClock {
    pub fn now() -> Self {
        Self {
            offset_ns: i128::from(wall_ns()) - i128::from(shared::clock::now_ns()),
        }
    }

    pub fn wall(&self, mono_ns: u64) -> u64 {
        (i128::from(mono_ns) + self.offset_ns).max(0) as u64
    }
}

struct Channels {
    raw: Vec<u16>,
    native: BTreeMap<&'static str, u16>,
}

fn add_channels<W: std::io::Write + std::io::Seek>(
    w: &mut mcap::Writer<W>,
    entries: &[Entry],
) -> Result<Channels> {
    let mut raw = Vec::new();
    for e in entries {
        let layout = format!(
            "{{\"type_name\":\"{}\",\"size\":{},\"layout\":\"repr(C), little-endian x86_64/aarch64; see shared/contracts/src/msg.rs\"}}",
            e.type_name, e.size
        );
        let schema = w.add_schema(e.type_name, RAW_ENCODING, layout.as_bytes())?;
        let meta = BTreeMap::from([
            ("type_name".to_string(), e.type_name.to_string()),
            ("size".to_string(), e.size.to_string()),
            ("stamp_offset".to_string(), e.stamp_offset.to_string()),
            ("seq_offset".to_string(), e.seq_offset.to_string()),
        ]);
        raw.push(w.add_channel(schema, e.name, RAW_ENCODING, &meta)?);
    }
    let mut native = BTreeMap::new();
    for (topic, name) in crate::foxglove::CHANNELS {
        let schema = serde_json::to_vec(&crate::foxglove::schema(name))?;
        let id = w.add_schema(name, "jsonschema", &schema)?;
        native.insert(topic, w.add_channel(id, topic, "json", &BTreeMap::new())?);
    }
    for (topic, name) in OWN_CHANNELS {
        let schema = serde_json::to_vec(&crate::foxglove::schema(name))?;
        let id = w.add_schema(name, "jsonschema", &schema)?;
        native.insert(topic, w.add_channel(id, topic, "json", &BTreeMap::new())?);
    }
    Ok(Channels { raw, native })
}

/// Wake at every event the wait set has attached and run `step`, until
/// `step` fails (its error into `error`), the duration (from its start) has
/// passed, or a termination is requested: the loop of the recorder and of
/// the live view.
pub(crate) fn wake_until_stopped(
    waitset: &iceoryx2::waitset::WaitSet<ipc::Service>,
    mesh: &Mesh,
    duration: Option<(Instant, f64)>,
    error: &mut Option<anyhow::Error>,
    step: &mut impl FnMut() -> Result<()>,
) -> Result<iceoryx2::waitset::WaitSetRunResult, iceoryx2::waitset::WaitSetRunError> {
    waitset.wait_and_process(|_| {
        if let Err(e) = step() {
            *error = Some(e);
            return CallbackProgression::Stop;
        }
        let over = duration.is_some_and(|(start, d)| start.elapsed().as_secs_f64() >= d);
        if over || !mesh.running() {
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    })
}

/// Record `domain` into `args.output` until a termination request (or
/// `args.duration_s`).
pub fn record(domain: &Domain, args: &RecordArgs) -> Result<Recorded> {
    let mut args = args.clone();
    if args.segment {
        args.output = next_segment(&args.output, std::path::Path::exists);
    }
    let args = &args;
    let mut entries = catalog::select(&args.topics).map_err(anyhow::Error::msg)?;
    if args.no_images {
        entries.retain(|e| e.name != shared::topics::SIM_FRAME.name);
    }
    if let Some(dir) = args.output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    }
    let file =
        File::create(&args.output).with_context(|| format!("create {}", args.output.display()))?;
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .library(concat!("forkmesh-recorder ", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))
        .with_context(|| format!("start {}", args.output.display()))?;
    let channels = add_channels(&mut w, &entries)?;
    let mesh = Mesh::open("recorder", domain)?;
    let subs: Vec<Box<dyn RawSub>> = entries
        .iter()
        .map(|e| e.subscriber(&mesh))
        .collect::<Result<_, _>>()?;
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    let mut guards = Vec::new();
    for s in &subs {
        guards.push(waitset.attach_notification(s.listener())?);
    }
    let _tick = waitset.attach_interval(Duration::from_millis(100))?;
    let natives = Natives::new(NativeOptions {
        image_scale: if args.no_images {
            0
        } else {
            usize::from(args.image_scale)
        },
    });
    let queue = Queue::default();
    let (tx, rx) = std::sync::mpsc::channel::<Taken>();
    let writer_entries = entries.clone();
    let output = args.output.clone();
    let scene = static_scene();
    let tail = args
        .log_dir
        .clone()
        .or_else(shared::logging::log_dir)
        .map(|d| crate::logs::Tail::new(&d));
    let writer = {
        let queue = queue.clone();
        std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || {
                let sink = Sink {
                    channels: &channels,
                    entries: &writer_entries,
                    natives,
                    tail,
                    scene,
                };
                write_all(w, sink, rx, &queue, &output)
            })
            .context("start the writer thread")?
    };
    let start = Instant::now();
    tracing::info!(
        "recording {} topics of domain {} into {}",
        entries.len(),
        domain.prefix,
        args.output.display()
    );
    let mut buffer = Vec::new();
    let mut dropped = 0u64;
    let mut error: Option<anyhow::Error> = None;
    let mut take = || -> Result<()> {
        for (i, sub) in subs.iter().enumerate() {
            let _ = sub.listener().try_wait(|_| {});
            sub.drain(&mut buffer, &mut |bytes| {
                if !queue.admit(bytes.len()) {
                    dropped += 1;
                    return;
                }
                let _ = tx.send(Taken {
                    index: i,
                    log_time: wall_ns(),
                    bytes: bytes.to_vec(),
                });
            })?;
        }
        Ok(())
    };
    let run = wake_until_stopped(
        &waitset,
        &mesh,
        args.duration_s.map(|d| (start, d)),
        &mut error,
        &mut take,
    );
    // What arrived since the last wake-up goes in too.
    if error.is_none()
        && let Err(e) = take()
    {
        error = Some(e);
    }
    if let Ok(r) = run
        && terminates(r)
    {
        tracing::debug!("recorder: termination requested");
    }
    drop(tx);
    let mut recorded = writer
        .join()
        .map_err(|_| anyhow::anyhow!("the writer thread panicked"))??;
    recorded.dropped = dropped;
    recorded.seconds = start.elapsed().as_secs_f64();
    if let Some(e) = error {
        return Err(e);
    }
    run.context("the recorder's wait set")?;
    let total: u64 = recorded.messages.values().sum();
    tracing::info!(
        "recorded {total} messages in {:.1} s into {} ({} refused by the checks, {} dropped: writer behind)",
        recorded.seconds,
        args.output.display(),
        recorded.refused,
        recorded.dropped
    );
    Ok(recorded)
}

/// A sample taken off the mesh, on its way to the writer thread.
struct Taken {
    index: usize,
    log_time: u64,
    bytes: Vec<u8>,
}

/// How often the writer closes its chunk and flushes the file.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// Most bytes waiting for the writer: past this the recorder drops (and
/// counts) samples rather than grow without bound.
pub const QUEUE_MAX_BYTES: usize = 64 << 20;

/// The bytes between the subscriber loop and the writer thread.
#[derive(Clone, Default)]
struct Queue(std::sync::Arc<std::sync::atomic::AtomicUsize>);

impl Queue {
    fn admit(&self, n: usize) -> bool {
        use std::sync::atomic::Ordering;
        if self.0.load(Ordering::Relaxed) + n > QUEUE_MAX_BYTES {
            return false;
        }
        self.0.fetch_add(n, Ordering::Relaxed);
        true
    }

    fn release(&self, n: usize) {
        self.0.fetch_sub(n, std::sync::atomic::Ordering::Relaxed);
    }
}

/// The writer thread: raw payload, then its Foxglove messages, per sample;
/// compression happens here, off the subscriber loop.
/// What the writer thread writes with.
struct Sink<'a> {
    channels: &'a Channels,
    entries: &'a [Entry],
    natives: Natives,
    /// The processes' log files, when there is a log folder.
    tail: Option<crate::logs::Tail>,
    /// The map and the outline ([`static_scene`]).
    scene: Vec<crate::foxglove::Native>,
}

/// The static scene, stamped now.
fn write_scene(
    w: &mut mcap::Writer<BufWriter<File>>,
    sink: &Sink<'_>,
    recorded: &mut Recorded,
) -> mcap::McapResult<()> {
    let now = wall_ns();
    for n in &sink.scene {
        let Some(&channel_id) = sink.channels.native.get(n.topic) else {
            continue;
        };
        let mut json = n.json.clone();
        for e in json["entities"].as_array_mut().into_iter().flatten() {
            e["timestamp"] = crate::foxglove::time(now);
        }
        write_now(w, channel_id, now, n.topic, &json, recorded)?;
    }
    Ok(())
}

/// The new log lines onto `/log`.
fn write_logs(
    w: &mut mcap::Writer<BufWriter<File>>,
    sink: &mut Sink<'_>,
    recorded: &mut Recorded,
) -> mcap::McapResult<()> {
    let (Some(tail), Some(&channel_id)) = (&mut sink.tail, sink.channels.native.get(LOG_CHANNEL))
    else {
        return Ok(());
    };
    for line in tail.poll() {
        let now = wall_ns();
        let n = crate::foxglove::log(now, line.level, &line.process, line.text);
        write_now(w, channel_id, now, LOG_CHANNEL, &n.json, recorded)?;
    }
    Ok(())
}

/// One message of the recording's own channels, logged and published now.
fn write_now(
    w: &mut mcap::Writer<BufWriter<File>>,
    channel_id: u16,
    now: u64,
    topic: &str,
    json: &serde_json::Value,
    recorded: &mut Recorded,
) -> mcap::McapResult<()> {
    let header = MessageHeader {
        channel_id,
        sequence: 0,
        log_time: now,
        publish_time: now,
    };
    w.write_to_known_channel(&header, json.to_string().as_bytes())?;
    *recorded.messages.entry(topic.to_string()).or_default() += 1;
    Ok(())
}

fn write_all(
    mut w: mcap::Writer<BufWriter<File>>,
    mut sink: Sink<'_>,
    rx: std::sync::mpsc::Receiver<Taken>,
    queue: &Queue,
    output: &std::path::Path,
) -> Result<Recorded> {
    use std::sync::mpsc::RecvTimeoutError;
    let clock = WallClock::now();
    let mut recorded = Recorded::default();
    let mut failed = None;
    let mut flushed = Instant::now();
    let mut scene_at: Option<Instant> = None;
    loop {
        if failed.is_none() && scene_at.is_none_or(|t| t.elapsed() >= STATIC_EVERY) {
            scene_at = Some(Instant::now());
            if let Err(e) = write_scene(&mut w, &sink, &mut recorded) {
                failed = Some(e);
            }
        }
        // The log lines, then the chunk closed and on disk, every
        // FLUSH_EVERY: a killed recorder loses at most that much (a torn
        // chunk is unreadable).
        if flushed.elapsed() >= FLUSH_EVERY {
            flushed = Instant::now();
            if failed.is_none()
                && let Err(e) =
                    write_logs(&mut w, &mut sink, &mut recorded).and_then(|()| w.flush())
            {
                failed = Some(e);
            }
        }
        let t = match rx.recv_timeout(FLUSH_EVERY.saturating_sub(flushed.elapsed())) {
            Ok(t) => t,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        queue.release(t.bytes.len());
        if failed.is_some() {
            continue;
        }
        let name = sink.entries[t.index].name;
        let (stamp, seq) = sink.entries[t.index].header(&t.bytes).unwrap_or((0, 0));
        let header = MessageHeader {
            channel_id: sink.channels.raw[t.index],
            sequence: seq as u32,
            log_time: t.log_time,
            publish_time: if stamp == 0 {
                t.log_time
            } else {
                clock.wall(stamp)
            },
        };
        if let Err(e) = w.write_to_known_channel(&header, &t.bytes) {
            failed = Some(e);
            continue;
        }
        *recorded.messages.entry(name.to_string()).or_default() += 1;
        for n in sink.natives.convert(name, &t.bytes, |s| clock.wall(s)) {
            let Some(&channel_id) = sink.channels.native.get(n.topic) else {
                continue;
            };
            let header = MessageHeader {
                channel_id,
                ..header
            };
            if let Err(e) = w.write_to_known_channel(&header, n.json.to_string().as_bytes()) {
                failed = Some(e);
                break;
            }
            *recorded.messages.entry(n.topic.to_string()).or_default() += 1;
        }
    }
    // The lines logged while the mesh stopped, before the file is closed.
    if failed.is_none()
        && let Err(e) = write_logs(&mut w, &mut sink, &mut recorded)
    {
        failed = Some(e);
    }
    recorded.refused = sink.natives.refused;
    let finished = w.finish();
    if let Some(e) = failed {
        return Err(e).context(format!("write {}", output.display()));
    }
    finished.with_context(|| format!("finish {}", output.display()))?;
    Ok(recorded)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_segment_never_overwrites_an_earlier_one() {
        use std::collections::HashSet;
        use std::path::Path;
        let taken: HashSet<PathBuf> = ["d/run.mcap", "d/run.1.mcap"].map(PathBuf::from).into();
        let has = |f: &Path| taken.contains(f);
        assert_eq!(
            next_segment(Path::new("d/run.mcap"), has),
            PathBuf::from("d/run.2.mcap")
        );
        assert_eq!(
            next_segment(Path::new("d/new.mcap"), has),
            PathBuf::from("d/new.mcap")
        );
        let taken: HashSet<PathBuf> = ["rec"].map(PathBuf::from).into();
        assert_eq!(
            next_segment(Path::new("rec"), |f| taken.contains(f)),
            PathBuf::from("rec.1")
        );
    }

    #[test]
    fn monotonic_stamps_map_to_wall_time_near_now() {
        let c = WallClock::now();
        let now = shared::clock::now_ns();
        let wall = c.wall(now);
        let diff = wall.abs_diff(wall_ns());
        assert!(diff < 1_000_000_000, "{diff} ns");
        assert_eq!(c.wall(now + 5) - wall, 5);
    }
}
