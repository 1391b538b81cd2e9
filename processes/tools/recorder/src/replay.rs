//! `forkmesh replay`: the raw channels of a recording published back into a
//! domain with their recorded spacing (log times, scaled by `--speed`), so
//! that any process runs on recorded data. Every instant in a payload
//! (stamps, deadlines) moves by one shift, from the recording's time to now:
//! the payloads keep their spacing and look as fresh as they were.

use crate::catalog::{self, Entry, RawOut};
use crate::record::RAW_ENCODING;
use anyhow::{Context, Result, bail};
use shared::ipc::{Domain, Mesh};
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args, Debug, Clone)]
pub struct ReplayArgs {
    /// The MCAP file (from `forkmesh record`).
    pub file: PathBuf,
    /// Replay speed: 2 plays twice as fast.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Only these topics (e.g. resource/pose resource/scan); default all
    /// that the file holds.
    #[arg(long, num_args = 1..)]
    pub topics: Vec<String>,
}

/// One raw message of a recording.
#[derive(Debug, Clone)]
pub struct RawMessage {
    /// Index into [`catalog::all`].
    pub entry: usize,
    pub log_time_ns: u64,
    pub bytes: Vec<u8>,
}

/// The raw messages of `file` on the topics of `entries`, in log-time order.
/// A channel whose type name or size differs from this build's payload is
/// refused (a recording of another layout).
pub fn read(file: &std::path::Path, entries: &[Entry]) -> Result<Vec<RawMessage>> {
    let data = std::fs::read(file).with_context(|| format!("read {}", file.display()))?;
    let mut out = Vec::new();
    let stream = mcap::MessageStream::new(&data).with_context(|| format!("{}", file.display()))?;
    let mut checked = std::collections::BTreeSet::new();
    for m in stream {
        let m = m.with_context(|| format!("{}", file.display()))?;
        if m.channel.message_encoding != RAW_ENCODING {
            continue;
        }
        let Some(entry) = entries.iter().position(|e| e.name == m.channel.topic) else {
            continue;
        };
        let e = &entries[entry];
        if checked.insert(entry) {
            let meta = &m.channel.metadata;
            let (type_name, size) = (meta.get("type_name"), meta.get("size"));
            if type_name.map(String::as_str) != Some(e.type_name)
                || size.and_then(|s| s.parse::<usize>().ok()) != Some(e.size)
            {
                bail!(
                    "{}: channel {} holds {:?} of {:?} bytes; this build's payload is {}",
                    file.display(),
                    e.name,
                    type_name,
                    size,
                    e.describe()
                );
            }
        }
        if m.data.len() != e.size {
            bail!(
                "{}: a message of {} has {} bytes, not {}",
                file.display(),
                e.name,
                m.data.len(),
                e.size
            );
        }
        out.push(RawMessage {
            entry,
            log_time_ns: m.log_time,
            bytes: m.data.into_owned(),
        });
    }
    out.sort_by_key(|m| m.log_time_ns);
    Ok(out)
}

/// When a message is due, from the start of the replay: its log time after
/// the first message's, divided by `speed`.
pub fn due(first_log_ns: u64, log_ns: u64, speed: f64) -> Duration {
    let after = log_ns.saturating_sub(first_log_ns) as f64 * 1e-9;
    Duration::from_secs_f64((after / speed).max(0.0))
}

/// Lateness of the published messages against their due times.
#[derive(Debug, Default, Clone, Copy)]
pub struct Timing {
    pub messages: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

pub fn replay(domain: &Domain, args: &ReplayArgs) -> Result<Timing> {
    if !(args.speed.is_finite() && args.speed > 0.0) {
        bail!("--speed {}: must be a positive number", args.speed);
    }
    let entries = catalog::select(&args.topics).map_err(anyhow::Error::msg)?;
    let messages = read(&args.file, &entries)?;
    let Some(first) = messages.first() else {
        bail!(
            "{}: no raw messages on the topics asked",
            args.file.display()
        );
    };
    let first_log = first.log_time_ns;
    // The recording's CLOCK_MONOTONIC at its first message: the first
    // payload's stamp, as near as the file says.
    let first_stamp = entries[first.entry]
        .header(&first.bytes)
        .map_or(0, |(s, _)| s);
    let mesh = Mesh::open("replay", domain)?;
    let mut ports: Vec<Option<Box<dyn RawOut>>> = (0..entries.len()).map(|_| None).collect();
    for m in &messages {
        if ports[m.entry].is_none() {
            ports[m.entry] = Some(entries[m.entry].publisher(&mesh)?);
        }
    }
    tracing::info!(
        "replaying {} messages of {} into domain {} at speed {}",
        messages.len(),
        args.file.display(),
        domain.prefix,
        args.speed
    );
    let start = std::time::Instant::now();
    let shift = shared::clock::now_ns() as i64 - first_stamp as i64;
    let mut late_us = Vec::with_capacity(messages.len());
    let mut bytes = Vec::new();
    for m in &messages {
        let at = due(first_log, m.log_time_ns, args.speed);
        let wait = at.saturating_sub(start.elapsed());
        if !wait.is_zero() && !mesh.sleep(wait) {
            break;
        }
        if !mesh.running() {
            break;
        }
        bytes.clear();
        bytes.extend_from_slice(&m.bytes);
        entries[m.entry].restamp(&mut bytes, shift);
        if let Some(p) = &ports[m.entry] {
            p.publish(&bytes)?;
        }
        late_us.push(start.elapsed().saturating_sub(at).as_secs_f64() * 1e6);
    }
    late_us.sort_by(f64::total_cmp);
    let timing = Timing {
        messages: late_us.len() as u64,
        p50_us: percentile(&late_us, 0.5),
        p99_us: percentile(&late_us, 0.99),
        max_us: late_us.last().copied().unwrap_or(0.0),
    };
    tracing::info!(
        "replayed {} messages; published after their due time by p50 {:.0} us, p99 {:.0} us, max {:.0} us",
        timing.messages,
        timing.p50_us,
        timing.p99_us,
        timing.max_us
    );
    Ok(timing)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_due_at_their_recorded_spacing_over_the_speed() {
        assert_eq!(due(1_000, 1_000, 1.0), Duration::ZERO);
        assert_eq!(due(1_000, 501_000, 1.0), Duration::from_micros(500));
        assert_eq!(due(1_000, 501_000, 2.0), Duration::from_micros(250));
        assert_eq!(
            due(1_000, 500, 1.0),
            Duration::ZERO,
            "never before the start"
        );
    }

    #[test]
    fn percentiles_of_sorted_values() {
        let v: Vec<f64> = (0..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), 50.0);
        assert_eq!(percentile(&v, 0.99), 99.0);
        assert_eq!(percentile(&[], 0.5), 0.0);
    }
}
