//! The NAV200 session over any [`Port`]: standby, then positioning, a
//! position asked for every poll period, each answer decoded and published
//! as the pose of O_b, corrupt telegrams counted and dropped, a silent unit
//! or an error answer ended as a failed session for the shell to reopen.
//! No device and no iceoryx2 of its own: the unit tests run it against the
//! emulator's codec over an in-memory port.

use anyhow::{Result, bail};
use codecs::nav200::{Position, Reply, Request, TelegramParser};
use shared::config::{Mount, VehicleConfig};
use shared::geometry::{Pose2, wrap};
use shared::ipc::{Publish, Running};
use shared::msg::Pose;
use shared::serial::{Line, Port};
use std::time::{Duration, Instant};

pub struct Driver {
    mount: Mount,
    poll: Duration,
    timeout: Duration,
    seq: u64,
    /// Frames dropped over all sessions.
    dropped: u32,
    /// When the last answer's last byte arrived.
    last_stamp: u64,
    /// Telegrams that framed correctly but did not decode.
    decode_errors: u32,
    log: shared::stats::PublishLog,
}

impl Driver {
    pub fn new(cfg: &VehicleConfig) -> Self {
        Self {
            mount: cfg.geometry.nav200_mount,
            poll: Duration::from_millis(cfg.sensors.nav200_poll_ms),
            timeout: Duration::from_millis(cfg.sensors.device_timeout_ms),
            seq: 0,
            dropped: 0,
            last_stamp: 0,
            decode_errors: 0,
            log: shared::stats::PublishLog::new("resource/pose", Duration::from_secs(10)),
        }
    }
}

/// Read and drop what arrives until the line has been quiet for `quiet`
/// (zero: only what is there now), for at most `cap`. Returns the bytes
/// dropped.
fn drain(line: &mut Line<impl Port>, quiet: Duration, cap: Duration) -> Result<usize> {
    let start = Instant::now();
    let mut last = Instant::now();
    let mut dropped = 0;
    let mut buf = [0u8; 256];
    loop {
        let (bytes, _) = line.read_chunk(&mut buf, quiet.min(Duration::from_millis(10)))?;
        if bytes.is_empty() {
            if last.elapsed() >= quiet || start.elapsed() >= cap {
                return Ok(dropped);
            }
        } else {
            dropped += bytes.len();
            last = Instant::now();
            if start.elapsed() >= cap {
                return Ok(dropped);
            }
        }
    }
}

/// The pose of O_b from the unit's own pose: vehicle ∘ mount = unit.
pub fn vehicle_pose(unit: Pose2, mount: &Mount) -> Pose2 {
    let theta = wrap(unit.theta - mount.theta_rad);
    let (s, c) = theta.sin_cos();
    Pose2::new(
        unit.x - (c * mount.x_m - s * mount.y_m),
        unit.y - (s * mount.x_m + c * mount.y_m),
        theta,
    )
}

impl Driver {
    /// One connection to the unit, until it fails (Err: the caller
    /// re-initialises) or `mesh` stops.
    pub fn session(
        &mut self,
        mesh: &impl Running,
        line: &mut Line<impl Port>,
        poses: &impl Publish<Pose>,
    ) -> Result<()> {
        let mut parser = TelegramParser::for_replies();
        let base = self.dropped;
        // A unit still in positioning mode (a predecessor put it there and
        // was killed) answers a position request: adopted as it is. Standby
        // and positioning again would cost its fix for a revolution.
        let adopted = match self.transact(line, &mut parser, &Request::GetPosition, base) {
            Ok(Reply::Position(p)) => {
                self.publish(poses, &p, self.last_stamp)?;
                true
            }
            _ => false,
        };
        if adopted {
            tracing::info!("NAV200: positioning (the unit was already)");
        } else {
            for req in [Request::Standby, Request::Positioning] {
                match self.transact(line, &mut parser, &req, base)? {
                    Reply::Ack { .. } => {}
                    Reply::Error { code, .. } => bail!("{req:?} refused: {code:?}"),
                    other => bail!("{req:?}: unexpected answer {other:?}"),
                }
            }
            tracing::info!("NAV200: positioning");
        }
        // The adopted answer was the first poll.
        if adopted && !mesh.sleep(self.poll) {
            return Ok(());
        }
        let mut next = Instant::now();
        let mut last_answer = Instant::now();
        while mesh.running() {
            match self.transact(line, &mut parser, &Request::GetPosition, base) {
                Ok(Reply::Position(p)) => {
                    last_answer = Instant::now();
                    self.publish(poses, &p, self.last_stamp)?;
                }
                Ok(Reply::Error { code, .. }) => {
                    // The unit is up but cannot position (e.g. lost positioning mode).
                    self.publish_invalid(poses, 0xFF, 0)?;
                    bail!("position request refused: {code:?}");
                }
                Ok(other) => tracing::debug!("NAV200: ignored answer {other:?}"),
                Err(e) => {
                    tracing::debug!("NAV200: {e:#}");
                    if last_answer.elapsed() > self.timeout {
                        bail!("no answer for {:?}", self.timeout);
                    }
                }
            }
            next += self.poll;
            let now = Instant::now();
            if next < now {
                next = now; // a slow answer: do not burst to catch up
            }
            if !mesh.sleep(next - now) {
                break;
            }
        }
        Ok(())
    }

    /// Send one request and wait for its answer (one outstanding request at a
    /// time, as the unit expects).
    ///
    /// The NAV200's answers carry no sequence number: an answer that comes
    /// after its request timed out would be read as the answer to the next
    /// request, and stamped when it was read, so an old position would look
    /// fresh. So: before a request, whatever the line and the parser still
    /// hold is dropped; after a timeout, the line is drained until it has
    /// been quiet for a poll period (the late answer, if it comes, comes
    /// then) and the parser is reset. An answer later than that is not told
    /// apart (the protocol cannot); the unit is then silent, not late, and
    /// the session re-initialises after `device_timeout_ms`.
    fn transact(
        &mut self,
        line: &mut Line<impl Port>,
        parser: &mut TelegramParser,
        req: &Request,
        base: u32,
    ) -> Result<Reply> {
        let stale = drain(line, Duration::ZERO, Duration::ZERO)?;
        if stale > 0 {
            tracing::debug!("NAV200: {stale} stale bytes dropped before {req:?}");
        }
        parser.reset();
        line.write_all(&req.encode())?;
        let deadline = Instant::now() + self.poll.min(self.timeout).max(Duration::from_millis(50));
        let mut buf = [0u8; 256];
        while Instant::now() < deadline {
            let (bytes, stamp) = line.read_chunk(&mut buf, Duration::from_millis(10))?;
            parser.push(bytes);
            let reply = parser.next_telegram();
            self.dropped = base + parser.dropped_frames() as u32 + self.decode_errors;
            if let Some(t) = reply {
                self.last_stamp = stamp;
                match Reply::decode(&t) {
                    Ok(r) => return Ok(r),
                    Err(e) => {
                        self.decode_errors += 1;
                        tracing::debug!("NAV200: bad answer: {e}");
                    }
                }
            }
        }
        let quiet = self.poll.max(Duration::from_millis(50));
        // At most two quiet periods: a unit that chatters on must not stop
        // the heartbeat (the loop beats between requests).
        let late = drain(line, quiet, 2 * quiet)?;
        parser.reset();
        bail!("no answer to {req:?} ({late} late bytes dropped)")
    }

    fn publish(&mut self, poses: &impl Publish<Pose>, p: &Position, stamp_ns: u64) -> Result<()> {
        if !p.is_valid() {
            return self.publish_invalid(poses, p.quality, p.reflectors);
        }
        let unit = Pose2::new(
            f64::from(p.x_mm) / 1000.0,
            f64::from(p.y_mm) / 1000.0,
            p.heading_rad(),
        );
        let v = vehicle_pose(unit, &self.mount);
        self.seq += 1;
        poses.publish(Pose {
            stamp_ns,
            seq: self.seq,
            x_m: v.x,
            y_m: v.y,
            theta_rad: v.theta,
            quality: p.quality,
            reflectors: p.reflectors,
            valid: true,
            dropped_frames: self.dropped,
        })?;
        self.log.published(stamp_ns);
        Ok(())
    }

    pub fn publish_invalid(
        &mut self,
        poses: &impl Publish<Pose>,
        quality: u8,
        reflectors: u8,
    ) -> Result<()> {
        self.seq += 1;
        poses.publish(Pose {
            stamp_ns: shared::clock::now_ns(),
            seq: self.seq,
            quality,
            reflectors,
            valid: false,
            dropped_frames: self.dropped,
            ..Default::default()
        })?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use codecs::nav200::{ErrorCode, Position, Reply};
    use serialport::Parity;
    use shared::ipc::Deadline;
    use shared::serial::PortSpec;
    use shared::serial::memory::{self, DeviceEnd, MemoryPort};
    use std::cell::RefCell;
    use std::path::Path;

    fn driver() -> Driver {
        Driver {
            mount: Mount {
                x_m: 0.0,
                y_m: 0.0,
                theta_rad: 0.0,
            },
            poll: Duration::from_millis(100),
            timeout: Duration::from_millis(1000),
            seq: 0,
            dropped: 0,
            last_stamp: 0,
            decode_errors: 0,
            log: shared::stats::PublishLog::new("test", Duration::from_secs(10)),
        }
    }

    fn fix(x_mm: i32) -> Position {
        Position {
            x_mm,
            y_mm: 0,
            heading: 0,
            quality: 90,
            reflectors: 4,
        }
    }

    /// A NAV200 played in a thread with the codec its emulator uses
    /// (processes/sim/src/devices/nav200.rs): standby and positioning are
    /// acknowledged, a position request in standby is refused as the unit
    /// refuses it, and the n-th position answer (from 0, fix 1000 + 10 n mm)
    /// goes through `shape`, which says after how long to send what, or
    /// nothing. Returns the requests it got once the driver's side is gone.
    fn unit(
        dev: DeviceEnd,
        positioning: bool,
        mut shape: impl FnMut(usize, Vec<u8>) -> Option<(Duration, Vec<u8>)> + Send + 'static,
    ) -> std::thread::JoinHandle<Vec<Request>> {
        std::thread::spawn(move || {
            let (mut parser, mut positioning, mut n) =
                (TelegramParser::for_requests(), positioning, 0);
            let mut seen = Vec::new();
            while let Ok(bytes) = dev.read(Duration::from_millis(10)) {
                parser.push(&bytes);
                while let Some(t) = parser.next_telegram() {
                    let req = Request::decode(&t).expect("the driver sends known requests");
                    seen.push(req.clone());
                    let reply = match req {
                        Request::Standby | Request::Positioning => {
                            positioning = req == Request::Positioning;
                            Reply::ack_for(&req).expect("an ack")
                        }
                        Request::GetPosition if positioning => {
                            n += 1;
                            let answer = Reply::Position(fix(1000 + 10 * (n as i32 - 1)));
                            if let Some((after, bytes)) = shape(n - 1, answer.encode()) {
                                std::thread::sleep(after);
                                dev.write(&bytes);
                            }
                            continue;
                        }
                        _ => Reply::Error {
                            mode: t.mode,
                            code: ErrorCode::wrong_mode(t.func, 2),
                        },
                    };
                    dev.write(&reply.encode());
                }
            }
            seen
        })
    }

    fn at_once(_: usize, bytes: Vec<u8>) -> Option<(Duration, Vec<u8>)> {
        Some((Duration::ZERO, bytes))
    }

    fn memory_line() -> (Line<MemoryPort>, DeviceEnd) {
        let (port, dev) = memory::pair();
        let spec = PortSpec::new(Path::new("nav200"), 19_200, Parity::Even);
        (Line::over(port, spec), dev)
    }

    /// Runs one session for at most `for_`; the poses, the session's end,
    /// the requests the unit got.
    fn session(
        d: &mut Driver,
        for_: Duration,
        positioning: bool,
        shape: impl FnMut(usize, Vec<u8>) -> Option<(Duration, Vec<u8>)> + Send + 'static,
    ) -> (Vec<Pose>, Result<()>, Vec<Request>) {
        let (mut line, dev) = memory_line();
        let unit = unit(dev, positioning, shape);
        let poses = RefCell::new(Vec::new());
        let end = d.session(&Deadline::after(for_), &mut line, &poses);
        drop(line);
        (poses.into_inner(), end, unit.join().unwrap())
    }

    fn xs_mm(poses: &[Pose]) -> Vec<i64> {
        poses
            .iter()
            .map(|p| (p.x_m * 1000.0).round() as i64)
            .collect()
    }

    #[test]
    fn a_session_puts_the_unit_in_positioning_and_publishes_each_fix() {
        let mut d = driver();
        let (poses, end, seen) = session(&mut d, Duration::from_millis(550), false, at_once);
        end.unwrap();
        // The adoption's request is refused in standby: then the start-up.
        assert_eq!(
            seen[..4],
            [
                Request::GetPosition,
                Request::Standby,
                Request::Positioning,
                Request::GetPosition
            ]
        );
        // One fix per 100 ms poll in 550 ms.
        assert!((4..=6).contains(&poses.len()), "{} poses", poses.len());
        let xs = xs_mm(&poses);
        assert_eq!(
            xs,
            (0..xs.len() as i64)
                .map(|n| 1000 + 10 * n)
                .collect::<Vec<_>>()
        );
        assert!(
            poses
                .iter()
                .all(|p| p.valid && p.quality == 90 && p.dropped_frames == 0)
        );
        assert!(
            poses
                .windows(2)
                .all(|w| w[1].seq == w[0].seq + 1 && w[1].stamp_ns > w[0].stamp_ns)
        );
    }

    #[test]
    fn a_unit_already_positioning_is_adopted_without_standby() {
        let mut d = driver();
        let (poses, end, seen) = session(&mut d, Duration::from_millis(350), true, at_once);
        end.unwrap();
        assert!(seen.iter().all(|r| *r == Request::GetPosition), "{seen:?}");
        assert_eq!(
            xs_mm(&poses)[..2],
            [1000, 1010],
            "the adopted answer is the first fix"
        );
    }

    #[test]
    fn a_silent_unit_ends_the_session_with_an_error_and_no_pose() {
        let mut d = driver();
        let (mut line, _dev) = memory_line();
        let poses = RefCell::new(Vec::new());
        let end = d.session(&Deadline::after(Duration::from_secs(5)), &mut line, &poses);
        let e = format!("{:#}", end.unwrap_err());
        assert!(e.contains("no answer to Standby"), "{e}");
        assert!(poses.borrow().is_empty());
    }

    #[test]
    fn a_unit_that_falls_silent_is_given_up_after_the_device_timeout() {
        let mut d = driver();
        d.timeout = Duration::from_millis(400);
        let t = Instant::now();
        let (poses, end, _) = session(&mut d, Duration::from_secs(5), false, |n, b| {
            (n < 3).then_some((Duration::ZERO, b))
        });
        let e = format!("{:#}", end.unwrap_err());
        assert!(e.contains("no answer for 400ms"), "{e}");
        assert_eq!(xs_mm(&poses), [1000, 1010, 1020]);
        assert!(
            t.elapsed() < Duration::from_secs(4),
            "gave up at the test's end"
        );
    }

    #[test]
    fn garbage_before_an_answer_is_skipped_and_the_answer_taken() {
        let mut d = driver();
        let (poses, end, _) = session(&mut d, Duration::from_millis(450), false, |_, b| {
            Some((
                Duration::ZERO,
                [b"\xff\x00 line noise \x7f".as_slice(), &b].concat(),
            ))
        });
        end.unwrap();
        let xs = xs_mm(&poses);
        assert!(xs.len() >= 3, "{xs:?}");
        assert_eq!(
            xs,
            (0..xs.len() as i64)
                .map(|n| 1000 + 10 * n)
                .collect::<Vec<_>>()
        );
        // Bytes before an STX are noise, not frames.
        assert!(poses.iter().all(|p| p.dropped_frames == 0));
    }

    #[test]
    fn a_corrupt_answer_is_counted_and_dropped_and_the_next_poll_answered() {
        let mut d = driver();
        let (poses, end, _) = session(&mut d, Duration::from_millis(650), false, |n, mut b| {
            if n == 1 {
                *b.last_mut().unwrap() ^= 0x10; // the check byte
            }
            Some((Duration::ZERO, b))
        });
        end.unwrap();
        let xs = xs_mm(&poses);
        assert_eq!(
            xs[..3],
            [1000, 1020, 1030],
            "the corrupt fix 1010 was published"
        );
        assert_eq!(poses[0].dropped_frames, 0);
        assert!(
            poses[1..].iter().all(|p| p.dropped_frames == 1),
            "{poses:?}"
        );
    }

    /// Hole 8 (issue 11). The unit answers the first position request
    /// 150 ms late, after the driver's 100 ms timeout, and the second one at
    /// once. Before: the driver kept the late answer (fix A) and returned it
    /// for the second request, stamped with that later read: an old pose
    /// that looked fresh. After: the late answer is drained after the
    /// timeout and the second request gets its own answer (fix B), stamped
    /// after it was sent.
    #[test]
    fn a_late_answer_is_not_taken_for_the_next_request() {
        let (mut line, dev) = memory_line();
        let unit = unit(dev, true, |n, b| {
            Some((Duration::from_millis(if n == 0 { 150 } else { 0 }), b))
        });
        let mut d = driver();
        let mut parser = TelegramParser::for_replies();
        assert!(
            d.transact(&mut line, &mut parser, &Request::GetPosition, 0)
                .is_err()
        );
        let sent = shared::clock::now_ns();
        let second = d
            .transact(&mut line, &mut parser, &Request::GetPosition, 0)
            .unwrap();
        assert_eq!(
            second,
            Reply::Position(fix(1010)),
            "the late fix A was taken"
        );
        assert!(d.last_stamp > sent);
        drop(line);
        assert_eq!(unit.join().unwrap().len(), 2);
    }

    #[test]
    fn mount_offset_round_trips() {
        let mount = Mount {
            x_m: -0.6,
            y_m: 0.1,
            theta_rad: 0.05,
        };
        let vehicle = Pose2::new(3.0, 4.0, 1.0);
        let unit = vehicle.compose(mount.x_m, mount.y_m, mount.theta_rad);
        let back = vehicle_pose(unit, &mount);
        assert!(
            (back.x - 3.0).abs() < 1e-12
                && (back.y - 4.0).abs() < 1e-12
                && (back.theta - 1.0).abs() < 1e-12
        );
    }
}
