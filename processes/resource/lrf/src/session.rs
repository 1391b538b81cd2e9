//! The URG-04LX session over any [`Port`]: adopt a stream a predecessor
//! left running, or run the start-up sequence; then stream, each scan
//! decoded and published, corrupt lines counted and dropped, an error status
//! or a silent sensor ended as a failed session that is reported on the topic
//! for the shell to reopen. No device and no iceoryx2 of its own: the unit
//! tests run it against the emulator's codec over an in-memory port.

use anyhow::{Context, Result, anyhow, bail};
use codecs::scip::{
    self, Command, Continuous, Encoding, Reply, ReplyParser, Request, ScanRequest, status,
};
use shared::ipc::{Publish, Running};
use shared::msg::{SCAN_STEPS, Scan, scan_flags};
use shared::serial::{Line, Port};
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
pub struct Counters {
    seq: u64,
    dropped_lines: u32,
    log: Option<shared::stats::PublishLog>,
}

/// A session ended: one sample says both what went wrong and that the
/// driver resyncs (a latest-value topic keeps only the newest).
pub fn report_failure(
    scans: &impl Publish<Scan>,
    c: &mut Counters,
    e: &anyhow::Error,
) -> Result<()> {
    match e.downcast_ref::<DeviceStatus>() {
        Some(d) => report(
            scans,
            c,
            d.status,
            scan_flags::DEVICE_ERROR | scan_flags::RESYNC,
        ),
        None => report(scans, c, [b'0', b'0'], scan_flags::RESYNC),
    }
}

/// What the driver sends to leave the sensor quiet.
pub fn quit() -> Vec<u8> {
    Request::new(Command::Quit).encode()
}

/// Publish a scan without ranges that says what went wrong.
fn report(scans: &impl Publish<Scan>, c: &mut Counters, status: [u8; 2], flags: u16) -> Result<()> {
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
pub fn session(
    mesh: &impl Running,
    line: &mut Line<impl Port>,
    scans: &impl Publish<Scan>,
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
    line: &mut Line<impl Port>,
    parser: &mut ReplyParser,
    scans: &impl Publish<Scan>,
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
    line: &mut Line<impl Port>,
    parser: &mut ReplyParser,
    c: &mut Counters,
    md: &Request,
    timeout: Duration,
) -> Result<()> {
    *parser = ReplyParser::new();
    // Stop a stream left running by an earlier driver, then drop what it sent.
    line.write_all(&quit())?;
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
    mesh: &impl Running,
    line: &mut Line<impl Port>,
    parser: &mut ReplyParser,
    scans: &impl Publish<Scan>,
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
    line: &mut Line<impl Port>,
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

#[cfg(test)]
mod tests {
    use super::*;
    use codecs::scip::CommandParser;
    use serialport::Parity;
    use shared::ipc::Deadline;
    use shared::serial::PortSpec;
    use shared::serial::memory::{self, DeviceEnd, MemoryPort};
    use std::cell::RefCell;
    use std::path::Path;

    /// The bytes of the stream's k-th scan (from 0): sent as they are,
    /// changed, or not at all.
    type Shape = Box<dyn FnMut(i64, Vec<u8>) -> Option<Vec<u8>> + Send>;

    /// How the played sensor behaves.
    struct Urg {
        /// Streams `stream_request(0)` from the start (a killed predecessor's).
        streaming: bool,
        /// Each answer to a command comes this long after the command.
        answer_after: Duration,
        shape: Shape,
    }

    impl Default for Urg {
        fn default() -> Self {
            Self {
                streaming: false,
                answer_after: Duration::ZERO,
                shape: Box::new(|_, b| Some(b)),
            }
        }
    }

    /// Scan k's ranges: 1000 + k mm at every step.
    fn ranges(k: i64) -> Vec<u16> {
        vec![1000 + k as u16; SCAN_STEPS]
    }

    /// A URG-04LX played in a thread with the codec its emulator uses
    /// (processes/sim/src/devices/urg.rs): SCIP2.0 answered 0E (already in
    /// SCIP 2.0), VV and PP as a real sensor's, BM and QT acknowledged, MD
    /// acknowledged and then a scan every 100 ms. Returns the echoes of the
    /// commands it got once the driver's side is gone.
    fn urg(dev: DeviceEnd, mut u: Urg) -> std::thread::JoinHandle<Vec<String>> {
        std::thread::spawn(move || {
            let mut parser = CommandParser::new();
            let mut seen = Vec::new();
            let period = Duration::from_millis(100);
            let mut stream = u
                .streaming
                .then(|| (stream_request(0), Instant::now() + period, 0));
            let mut answers: Vec<(Instant, Vec<u8>)> = Vec::new();
            while let Ok(bytes) = dev.read(Duration::from_millis(5)) {
                parser.push(&bytes);
                while let Some(req) = parser.next_request() {
                    let reply = match req {
                        Err(rejected) => rejected.reply(),
                        Ok(req) => {
                            let echo = req.echo();
                            seen.push(String::from_utf8_lossy(&echo).into_owned());
                            match req.command {
                                Command::Scip20 => Reply::status(echo, status::UNDEFINED_COMMAND),
                                Command::Version => Reply::info(echo, scip::version_info()),
                                Command::Parameters => Reply::info(echo, scip::parameter_info()),
                                Command::Scan(_) => {
                                    stream = Some((req, Instant::now() + period, 0));
                                    Reply::status(echo, status::OK)
                                }
                                Command::Quit => {
                                    stream = None;
                                    Reply::status(echo, status::OK)
                                }
                                _ => Reply::status(echo, status::OK),
                            }
                        }
                    };
                    let due = Instant::now() + u.answer_after;
                    answers.push((due, reply.encode().expect("an encodable answer")));
                }
                let now = Instant::now();
                for (_, bytes) in answers.extract_if(.., |(due, _)| *due <= now) {
                    dev.write(&bytes);
                }
                if let Some((req, next, k)) = &mut stream
                    && now >= *next
                {
                    let scan =
                        Reply::scan(req.echo_with_remaining(0), status::SCAN_DATA, 0, ranges(*k));
                    if let Some(bytes) = (u.shape)(*k, scan.encode().expect("a scan")) {
                        dev.write(&bytes);
                    }
                    *next += period;
                    *k += 1;
                }
            }
            seen
        })
    }

    /// One session against `u` for at most `for_`, with the device
    /// timeout `timeout`: the scans, the session's end, the commands.
    fn session_with(
        u: Urg,
        for_: Duration,
        timeout: Duration,
    ) -> (Vec<Scan>, Result<()>, Vec<String>) {
        let (port, dev) = memory::pair();
        let spec = PortSpec::new(Path::new("urg"), 19_200, Parity::None);
        let mut line: Line<MemoryPort> = Line::over(port, spec);
        let device = urg(dev, u);
        let scans = RefCell::new(Vec::new());
        let mut c = Counters::default();
        let end = session(
            &Deadline::after(for_),
            &mut line,
            &scans,
            &mut c,
            0,
            timeout,
        );
        drop(line);
        (scans.into_inner(), end, device.join().unwrap())
    }

    const TIMEOUT: Duration = Duration::from_millis(1000);

    /// Each scan's range at step 0, less 1000: which scan of the stream it was.
    fn ks(scans: &[Scan]) -> Vec<i64> {
        scans
            .iter()
            .map(|s| i64::from(s.ranges_mm[0]) - 1000)
            .collect()
    }

    #[test]
    fn a_session_starts_the_sensor_up_and_publishes_each_scan() {
        let (scans, end, seen) = session_with(Urg::default(), Duration::from_millis(900), TIMEOUT);
        end.unwrap();
        assert_eq!(seen, ["QT", "SCIP2.0", "VV", "PP", "BM", "MD0044072501000"]);
        assert!(scans.len() >= 3, "{} scans", scans.len());
        assert_eq!(ks(&scans), (0..scans.len() as i64).collect::<Vec<_>>());
        for (s, k) in scans.iter().zip(0..) {
            assert_eq!(s.flags, scan_flags::VALID);
            assert_eq!(usize::from(s.count), SCAN_STEPS);
            assert!(s.ranges_mm.iter().all(|&r| r == 1000 + k), "scan {k}");
            assert_eq!(s.dropped_lines, 0);
        }
        assert!(
            scans
                .windows(2)
                .all(|w| w[1].seq == w[0].seq + 1 && w[1].stamp_ns > w[0].stamp_ns)
        );
    }

    #[test]
    fn a_sensor_already_streaming_is_adopted_without_a_command() {
        let u = Urg {
            streaming: true,
            ..Urg::default()
        };
        let (scans, end, seen) = session_with(u, Duration::from_millis(450), TIMEOUT);
        end.unwrap();
        assert!(seen.is_empty(), "the driver sent {seen:?}");
        assert!(scans.len() >= 3, "{} scans", scans.len());
        assert_eq!(ks(&scans)[0], 0, "the adopted scan is published");
    }

    #[test]
    fn a_silent_sensor_ends_the_session_with_an_error_and_no_scan() {
        let (port, _dev) = memory::pair();
        let mut line = Line::over(port, PortSpec::new(Path::new("urg"), 19_200, Parity::None));
        let scans = RefCell::new(Vec::new());
        let mut c = Counters::default();
        let t = Instant::now();
        let timeout = Duration::from_millis(300);
        let end = session(
            &Deadline::after(Duration::from_secs(5)),
            &mut line,
            &scans,
            &mut c,
            0,
            timeout,
        );
        let e = format!("{:#}", end.unwrap_err());
        assert!(
            e.contains("stopped answering") && e.contains("SCIP2.0"),
            "{e}"
        );
        assert!(scans.borrow().is_empty());
        assert!(t.elapsed() < Duration::from_secs(2));
    }

    #[test]
    fn a_stream_that_stops_is_given_up_after_the_device_timeout() {
        let u = Urg {
            shape: Box::new(|k, b| (k < 3).then_some(b)),
            ..Urg::default()
        };
        let timeout = Duration::from_millis(400);
        let (scans, end, _) = session_with(u, Duration::from_secs(5), timeout);
        let e = format!("{:#}", end.unwrap_err());
        assert!(e.contains("no scan for 400ms"), "{e}");
        assert_eq!(ks(&scans), [0, 1, 2]);
    }

    #[test]
    fn garbage_between_scans_is_counted_and_the_stream_resyncs() {
        let u = Urg {
            shape: Box::new(|k, b| {
                Some(if k == 1 {
                    [b"#$%&\n\x01\x02\n\n".as_slice(), &b].concat()
                } else {
                    b
                })
            }),
            ..Urg::default()
        };
        let (scans, end, _) = session_with(u, Duration::from_millis(900), TIMEOUT);
        end.unwrap();
        assert_eq!(
            ks(&scans),
            (0..scans.len() as i64).collect::<Vec<_>>(),
            "a scan was lost"
        );
        assert!(scans.len() >= 3);
        assert_eq!(scans[0].dropped_lines, 0);
        assert!(scans[1..].iter().all(|s| s.dropped_lines == 1));
    }

    #[test]
    fn a_corrupt_scan_is_counted_and_dropped() {
        let u = Urg {
            shape: Box::new(|k, mut b| {
                if k == 1 {
                    // A range character of the first data line, after the
                    // echo, status and time stamp lines.
                    let at = b
                        .iter()
                        .enumerate()
                        .filter(|(_, c)| **c == b'\n')
                        .nth(2)
                        .unwrap()
                        .0
                        + 5;
                    b[at] ^= 0x01;
                }
                Some(b)
            }),
            ..Urg::default()
        };
        let (scans, end, _) = session_with(u, Duration::from_millis(1000), TIMEOUT);
        end.unwrap();
        let ks = ks(&scans);
        assert_eq!(ks[..3], [0, 2, 3], "the corrupt scan 1 was published");
        assert!(scans[1..].iter().all(|s| s.dropped_lines == 1));
    }

    #[test]
    fn a_sensor_that_answers_late_is_asked_again_and_its_answer_taken() {
        // A third of the timeout is one attempt: each answer comes during
        // the second.
        let u = Urg {
            answer_after: Duration::from_millis(150),
            ..Urg::default()
        };
        let timeout = Duration::from_millis(300);
        let (scans, end, seen) = session_with(u, Duration::from_millis(1600), timeout);
        end.unwrap();
        assert!(scans.len() >= 2, "{} scans", scans.len());
        assert!(scans.iter().all(|s| s.flags == scan_flags::VALID));
        assert_eq!(seen.iter().filter(|e| *e == "VV").count(), 2, "{seen:?}");
    }

    #[test]
    fn a_laser_fault_at_start_up_is_a_device_status() {
        let (port, dev) = memory::pair();
        let mut line = Line::over(port, PortSpec::new(Path::new("urg"), 19_200, Parity::None));
        let device = std::thread::spawn(move || {
            let mut parser = CommandParser::new();
            while let Ok(bytes) = dev.read(Duration::from_millis(5)) {
                parser.push(&bytes);
                while let Some(Ok(req)) = parser.next_request() {
                    let s = match req.command {
                        Command::LaserOn => status::LASER_MALFUNCTION,
                        Command::Version => {
                            dev.write(
                                &Reply::info(req.echo(), scip::version_info())
                                    .encode()
                                    .unwrap(),
                            );
                            continue;
                        }
                        Command::Parameters => {
                            dev.write(
                                &Reply::info(req.echo(), scip::parameter_info())
                                    .encode()
                                    .unwrap(),
                            );
                            continue;
                        }
                        _ => status::OK,
                    };
                    dev.write(&Reply::status(req.echo(), s).encode().unwrap());
                }
            }
        });
        let scans = RefCell::new(Vec::new());
        let mut c = Counters::default();
        let end = session(
            &Deadline::after(Duration::from_secs(5)),
            &mut line,
            &scans,
            &mut c,
            0,
            TIMEOUT,
        );
        let e = end.unwrap_err();
        let d = e.downcast_ref::<DeviceStatus>().expect("a device status");
        assert_eq!(
            (d.what, d.status),
            ("BM (laser on)", status::LASER_MALFUNCTION)
        );
        drop(line);
        device.join().unwrap();
    }
}
