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
}

/// What a recording held, for the log and the figures.
#[derive(Debug, Default)]
pub struct Recorded {
    pub messages: BTreeMap<String, u64>,
    pub refused: u64,
    pub seconds: f64,
}

fn wall_ns() -> u64 {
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
            "{{\"type_name\":\"{}\",\"size\":{},\"layout\":\"repr(C), little-endian x86_64/aarch64; see shared/src/msg.rs\"}}",
            e.type_name, e.size
        );
        let schema = w.add_schema(e.type_name, RAW_ENCODING, layout.as_bytes())?;
        let meta = BTreeMap::from([
            ("type_name".to_string(), e.type_name.to_string()),
            ("size".to_string(), e.size.to_string()),
        ]);
        raw.push(w.add_channel(schema, e.name, RAW_ENCODING, &meta)?);
    }
    let mut native = BTreeMap::new();
    for (topic, name) in crate::foxglove::CHANNELS {
        let schema = serde_json::to_vec(&crate::foxglove::schema(name))?;
        let id = w.add_schema(name, "jsonschema", &schema)?;
        native.insert(topic, w.add_channel(id, topic, "json", &BTreeMap::new())?);
    }
    Ok(Channels { raw, native })
}

/// Record `domain` into `args.output` until a termination request (or
/// `args.duration_s`).
pub fn record(domain: &Domain, args: &RecordArgs) -> Result<Recorded> {
    let mut entries = catalog::select(&args.topics).map_err(anyhow::Error::msg)?;
    if args.no_images {
        entries.retain(|e| e.name != shared::topics::SIM_FRAME.name);
    }
    if let Some(dir) = args.output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    }
    let file = File::create(&args.output)
        .with_context(|| format!("create {}", args.output.display()))?;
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
    let clock = WallClock::now();
    let mut natives = Natives::new(NativeOptions {
        image_scale: if args.no_images {
            0
        } else {
            usize::from(args.image_scale)
        },
    });
    let mut recorded = Recorded::default();
    let mut buffer = Vec::new();
    let mut error: Option<anyhow::Error> = None;
    let start = Instant::now();
    tracing::info!(
        "recording {} topics of domain {} into {}",
        entries.len(),
        domain.prefix,
        args.output.display()
    );
    let mut take = |w: &mut mcap::Writer<BufWriter<File>>| -> Result<()> {
        for (i, sub) in subs.iter().enumerate() {
            let _ = sub.listener().try_wait(|_| {});
            let entry = &entries[i];
            let mut failed = None;
            sub.drain(&mut buffer, &mut |bytes| {
                if failed.is_some() {
                    return;
                }
                let log_time = wall_ns();
                let (stamp, seq) = catalog::header(bytes).unwrap_or((0, 0));
                let header = MessageHeader {
                    channel_id: channels.raw[i],
                    sequence: seq as u32,
                    log_time,
                    publish_time: if stamp == 0 { log_time } else { clock.wall(stamp) },
                };
                if let Err(e) = w.write_to_known_channel(&header, bytes) {
                    failed = Some(e);
                    return;
                }
                *recorded.messages.entry(entry.name.to_string()).or_default() += 1;
                for n in natives.convert(entry.name, bytes, |s| clock.wall(s)) {
                    let Some(&channel_id) = channels.native.get(n.topic) else {
                        continue;
                    };
                    let header = MessageHeader {
                        channel_id,
                        sequence: seq as u32,
                        log_time,
                        publish_time: header.publish_time,
                    };
                    let data = n.json.to_string();
                    if let Err(e) = w.write_to_known_channel(&header, data.as_bytes()) {
                        failed = Some(e);
                        return;
                    }
                    *recorded.messages.entry(n.topic.to_string()).or_default() += 1;
                }
            })?;
            if let Some(e) = failed {
                return Err(e).context("write the recording");
            }
        }
        Ok(())
    };
    let run = waitset.wait_and_process(|_| {
        if let Err(e) = take(&mut w) {
            error = Some(e);
            return CallbackProgression::Stop;
        }
        let over = args
            .duration_s
            .is_some_and(|d| start.elapsed().as_secs_f64() >= d);
        if over || !mesh.running() {
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    if let Ok(r) = run
        && terminates(r)
    {
        tracing::debug!("recorder: termination requested");
    }
    // What arrived since the last wake-up goes in too.
    if error.is_none()
        && let Err(e) = take(&mut w)
    {
        error = Some(e);
    }
    w.finish()
        .with_context(|| format!("finish {}", args.output.display()))?;
    recorded.refused = natives.refused;
    recorded.seconds = start.elapsed().as_secs_f64();
    if let Some(e) = error {
        return Err(e);
    }
    run.context("the recorder's wait set")?;
    let total: u64 = recorded.messages.values().sum();
    tracing::info!(
        "recorded {total} messages in {:.1} s into {} ({} refused by the checks)",
        recorded.seconds,
        args.output.display(),
        recorded.refused
    );
    Ok(recorded)
}

#[cfg(test)]
mod tests {
    use super::*;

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
