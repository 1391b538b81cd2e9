//! Resource layer: the Hokuyo URG-04LX driver (SCIP 2.0). Opens the configured
//! serial port, runs the sensor's start-up sequence (QT, SCIP2.0, VV, PP, BM,
//! MD) and publishes every scan on resource/scan, stamped when its last byte
//! arrived. Survives a missing port, corrupt lines, a silent sensor and error
//! statuses: it counts, reports on the topic, re-initialises and keeps trying.

use anyhow::{Context, Result, anyhow, bail};
use shared::config::VehicleConfig;
use shared::ipc::{Domain, Mesh, Pub};
use shared::msg::{SCAN_STEPS, Scan, scan_flags};
use shared::protocol::scip::{
    self, Command, Continuous, Encoding, Reply, ReplyParser, Request, ScanRequest, status,
};
use shared::serial::{Line, PortSpec};
use shared::topics;
use std::time::{Duration, Instant};

/// The sensor answered with an error status: reported on the topic.
#[derive(Debug, thiserror::Error)]
#[error("{what} answered status {}", String::from_utf8_lossy(.status))]
struct DeviceStatus {
    what: &'static str,
    status: [u8; 2],
}

/// Counters that outlive one session with the sensor.
#[derive(Default)]
struct Counters {
    seq: u64,
    dropped_lines: u32,
    log: Option<shared::stats::PublishLog>,
}

pub fn run(cfg: &VehicleConfig, domain: &Domain) -> Result<()> {
    let mesh = Mesh::open("lrf", domain)?;
    let scans = mesh.publisher(topics::SCAN)?;
    let spec = PortSpec::from_config(&cfg.serial.lrf);
    let timeout = Duration::from_millis(cfg.sensors.device_timeout_ms);
    let mut counters = Counters::default();
    while mesh.running() {
        let Some(mut line) = Line::open_with_backoff(&spec, |d| mesh.sleep(d)) else {
            break;
        };
        match session(
            &mesh,
            &mut line,
            &scans,
            &mut counters,
            cfg.sensors.lrf_scan_skip,
            timeout,
        ) {
            Ok(()) => break,
            Err(e) => {
                tracing::warn!("URG-04LX: {e:#}; re-initialising");
                // One sample says both what went wrong and that the driver resyncs:
                // a latest-value topic keeps only the newest.
                match e.downcast_ref::<DeviceStatus>() {
                    Some(d) => report(
                        &scans,
                        &mut counters,
                        d.status,
                        scan_flags::DEVICE_ERROR | scan_flags::RESYNC,
                    )?,
                    None => report(&scans, &mut counters, [b'0', b'0'], scan_flags::RESYNC)?,
                }
                if !mesh.sleep(Duration::from_millis(200)) {
                    break;
                }
            }
        }
    }
    // Leave the sensor quiet, as a driver should; best effort.
    if let Ok(mut line) = Line::open(&spec) {
        let _ = line.write_all(&Request::new(Command::Quit).encode());
    }
    Ok(())
}

/// Publish a scan without ranges that says what went wrong.
fn report(scans: &Pub<Scan>, c: &mut Counters, status: [u8; 2], flags: u16) -> Result<()> {
    c.seq += 1;
    let mut s = Scan::zeroed();
    s.stamp_ns = shared::clock::now_ns();
    s.seq = c.seq;
    s.status = u16::from_be_bytes(status);
    s.flags = flags;
    s.dropped_lines = c.dropped_lines;
    scans.publish(s)?;
    Ok(())
}

/// The URG-04LX's scan period (600 rpm).
const SCAN_PERIOD: Duration = Duration::from_millis(100);

/// The continuous scan this driver asks for: every step, 3-character
/// encoding, every `skip + 1`-th scan, for ever.
fn stream_request(skip: u8) -> Request {
    Request::new(Command::Scan(ScanRequest::full(
        Encoding::Three,
        Some(Continuous {
            interval: skip.min(9),
            scans: 0,
        }),
    )))
}

/// One connection to the sensor: start-up, then stream until an error.
/// A sensor that already streams what this driver would ask for (a
/// predecessor started it and was killed) is adopted as it is: its next scan
/// is published, with no quit, no wait for the line to drain and no
/// start-up exchange, so a restarted driver is back within one scan.
fn session(
    mesh: &Mesh,
    line: &mut Line,
    scans: &Pub<Scan>,
    c: &mut Counters,
    skip: u8,
    timeout: Duration,
) -> Result<()> {
    let mut parser = ReplyParser::new();
    let md = stream_request(skip);
    // One interval of the stream and a margin: a scan arrives within it.
    let window = SCAN_PERIOD * (u32::from(skip.min(9)) + 1) + Duration::from_millis(30);
    if adopt(line, &mut parser, scans, c, &md, window)? {
        tracing::info!("URG: streaming (adopted the stream already running)");
    } else {
        start_up(line, &mut parser, c, &md, timeout)?;
        tracing::info!("URG: streaming");
    }
    stream(mesh, line, &mut parser, scans, c, timeout)
}

/// Watch the line for `window`: true, with the scan published, when a scan
/// of exactly `md`'s stream arrives (the echo says start, end, cluster,
/// interval and "for ever"), false when none does.
fn adopt(
    line: &mut Line,
    parser: &mut ReplyParser,
    scans: &Pub<Scan>,
    c: &mut Counters,
    md: &Request,
    window: Duration,
) -> Result<bool> {
    let echo = md.echo();
    let deadline = Instant::now() + window;
    let mut buf = [0u8; 4096];
    while Instant::now() < deadline {
        let (bytes, stamp_ns) = line.read_chunk(&mut buf, Duration::from_millis(20))?;
        parser.push(bytes);
        while let Some(reply) = parser.next_reply() {
            // Half a scan (the predecessor died in mid-frame) or another
            // stream does not count; the start-up deals with it.
            if let Ok(r) = reply
                && r.status == status::SCAN_DATA
                && r.echo == echo
                && let Ok(scan) = scan_of(&r, stamp_ns, c)
            {
                scans.publish(scan)?;
                return Ok(true);
            }
        }
    }
    Ok(false)
}

/// The full start-up: quit a stream, SCIP 2.0, version, parameters (the
/// geometry checked), laser on, the stream asked for.
fn start_up(
    line: &mut Line,
    parser: &mut ReplyParser,
    c: &mut Counters,
    md: &Request,
    timeout: Duration,
) -> Result<()> {
    *parser = ReplyParser::new();
    // Stop a stream left running by an earlier driver, then drop what it sent.
    line.write_all(&Request::new(Command::Quit).encode())?;
    std::thread::sleep(Duration::from_millis(120));
    line.clear_input();
    let scip20 = transact(line, parser, c, &Request::new(Command::Scip20), timeout)?;
    // 0E: the sensor is already in SCIP 2.0 mode.
    if !(scip20.status == status::OK || scip20.status == status::UNDEFINED_COMMAND) {
        bail!(
            "SCIP2.0 refused with status {}",
            String::from_utf8_lossy(&scip20.status)
        );
    }
    let vv = transact(line, parser, c, &Request::new(Command::Version), timeout)?;
    tracing::info!(
        "URG: {} firmware {} serial {}",
        vv.field("PROD").unwrap_or("?"),
        vv.field("FIRM").unwrap_or("?"),
        vv.field("SERI").unwrap_or("?")
    );
    let pp = transact(line, parser, c, &Request::new(Command::Parameters), timeout)?;
    let param = |k: &str| pp.field(k).and_then(|v| v.parse::<u16>().ok());
    if param("AMIN") != Some(scip::FIRST_STEP)
        || param("AMAX") != Some(scip::LAST_STEP)
        || param("AFRT") != Some(scip::FRONT_STEP)
    {
        bail!(
            "unexpected sensor geometry: AMIN {:?} AMAX {:?} AFRT {:?}",
            param("AMIN"),
            param("AMAX"),
            param("AFRT")
        );
    }
    let bm = transact(line, parser, c, &Request::new(Command::LaserOn), timeout)?;
    // 02: the laser is already on.
    if !(bm.status == status::OK || bm.status == status::LASER_ALREADY_ON) {
        return Err(DeviceStatus {
            what: "BM (laser on)",
            status: bm.status,
        }
        .into());
    }
    let ack = transact(line, parser, c, md, timeout)?;
    if ack.status != status::OK {
        return Err(DeviceStatus {
            what: "MD",
            status: ack.status,
        }
        .into());
    }
    Ok(())
}

/// Publish the stream's scans until an error (or the process is asked to stop).
fn stream(
    mesh: &Mesh,
    line: &mut Line,
    parser: &mut ReplyParser,
    scans: &Pub<Scan>,
    c: &mut Counters,
    timeout: Duration,
) -> Result<()> {
    let mut buf = [0u8; 4096];
    let mut last_scan = Instant::now();
    while mesh.running() {
        let (bytes, stamp_ns) = line.read_chunk(&mut buf, Duration::from_millis(20))?;
        parser.push(bytes);
        while let Some(reply) = parser.next_reply() {
            match reply {
                Ok(r) if r.echo.starts_with(b"MD") && r.status == status::SCAN_DATA => {
                    match scan_of(&r, stamp_ns, c) {
                        Ok(scan) => {
                            scans.publish(scan)?;
                            c.log
                                .get_or_insert_with(|| {
                                    shared::stats::PublishLog::new(
                                        "resource/scan",
                                        Duration::from_secs(10),
                                    )
                                })
                                .published(scan.stamp_ns);
                            last_scan = Instant::now();
                        }
                        Err(e) => {
                            c.dropped_lines += 1;
                            tracing::debug!("scan dropped: {e}");
                        }
                    }
                }
                Ok(r) if r.echo.starts_with(b"MD") && r.status != status::OK => {
                    // The sensor reports a fault (e.g. laser malfunction) in place of data.
                    return Err(DeviceStatus {
                        what: "MD stream",
                        status: r.status,
                    }
                    .into());
                }
                Ok(_) => {}
                Err(e) => {
                    c.dropped_lines += 1;
                    tracing::debug!("reply dropped: {e}");
                }
            }
        }
        if last_scan.elapsed() > timeout {
            bail!("no scan for {:?}", timeout);
        }
    }
    Ok(())
}

/// Send `req` and wait for the reply that echoes it; other replies (a stream
/// still draining) are skipped, broken ones counted. A lost or broken answer
/// is asked for again, up to three times within `timeout`.
fn transact(
    line: &mut Line,
    parser: &mut ReplyParser,
    c: &mut Counters,
    req: &Request,
    timeout: Duration,
) -> Result<Reply> {
    const ATTEMPTS: u32 = 3;
    let echo = req.echo();
    let mut buf = [0u8; 1024];
    for _ in 0..ATTEMPTS {
        line.write_all(&req.encode())?;
        let deadline = Instant::now() + timeout / ATTEMPTS;
        'wait: while Instant::now() < deadline {
            let (bytes, _) = line.read_chunk(&mut buf, Duration::from_millis(20))?;
            parser.push(bytes);
            while let Some(reply) = parser.next_reply() {
                match reply {
                    Ok(r) if r.echo == echo => return Ok(r),
                    Ok(_) => {}
                    Err(_) => {
                        c.dropped_lines += 1;
                        break 'wait;
                    }
                }
            }
        }
    }
    Err(anyhow!(
        "no answer to {} within {:?}",
        String::from_utf8_lossy(&echo),
        timeout
    ))
    .context("the sensor stopped answering")
}

/// A resource/scan sample from an MD data reply.
fn scan_of(r: &Reply, stamp_ns: u64, c: &mut Counters) -> Result<Scan> {
    if r.ranges.len() != SCAN_STEPS {
        bail!("{} ranges, expected {SCAN_STEPS}", r.ranges.len());
    }
    c.seq += 1;
    let mut s = Scan::zeroed();
    s.stamp_ns = stamp_ns;
    s.seq = c.seq;
    s.sensor_time_ms = r.timestamp_ms.unwrap_or(0);
    s.first_step = scip::FIRST_STEP;
    s.count = SCAN_STEPS as u16;
    s.angle_min_rad = scip::step_angle_rad(scip::FIRST_STEP) as f32;
    s.angle_step_rad = (2.0 * std::f64::consts::PI / f64::from(scip::STEPS_PER_REV)) as f32;
    s.ranges_mm.copy_from_slice(&r.ranges);
    s.status = u16::from_be_bytes(r.status);
    s.flags = scan_flags::VALID;
    s.dropped_lines = c.dropped_lines;
    Ok(s)
}
