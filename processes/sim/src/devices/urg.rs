//! URG-04LX emulator: the SCIP 2.0 command set (SCIP2.0, VV, PP, II, BM, QT, RS,
//! TM, SS, GD/GS, MD/MS) on a pseudo-terminal. The mirror turns at 600 rpm:
//! revolution k starts at k * 100 ms (its time stamp) and has measured steps
//! 44..725 by 70.8 ms into it. GD/GS answer with the newest completed
//! revolution (the same data and stamp until the next one completes); MD/MS
//! send each revolution that starts after the command, when its last requested
//! step is measured. Ranges are ray-cast against the world from the sensor's
//! mounting pose, with noise, and error code 0 where nothing returns. MD/MS
//! switch the laser on and, after a finite number of scans, off again if it was
//! off before (SCIP 2.0 spec, MD).

use super::Line;
use crate::{Sim, pose_of};
use codecs::scip::{self, Command, CommandParser, Reply, Request, ScanRequest, status};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use shared::config::FaultKind;
use std::sync::Arc;

const SCAN_PERIOD_S: f64 = 0.1;

struct Stream {
    request: Request,
    scan: ScanRequest,
    /// Scans still to send; None streams until QT.
    remaining: Option<u8>,
    interval: u8,
    /// The next revolution to send.
    next_rev: i64,
    /// The laser was off when the stream started: off again when it ends.
    laser_was_off: bool,
}

/// One revolution's ranges, steps FIRST_STEP..=LAST_STEP.
struct Revolution {
    k: i64,
    ranges: Vec<u16>,
}

/// When step `step` of revolution `k` is measured.
fn step_time(k: i64, step: u16) -> f64 {
    (k as f64 + f64::from(step + 1) / f64::from(scip::STEPS_PER_REV)) * SCAN_PERIOD_S
}

/// SCIP's "hardware trouble" range is 50-97; 50 stands for a laser fault.
const HARDWARE_TROUBLE: [u8; 2] = *b"50";

pub fn serve(sim: Arc<Sim>, mut line: Line) {
    let mut parser = CommandParser::new();
    let mut rng = StdRng::seed_from_u64(sim.cfg.sim.seed ^ 0x5c1b);
    let noise = Normal::new(0.0, sim.cfg.sim.lrf_noise_mm.max(0.0)).expect("finite noise");
    let mut laser_on = false;
    let mut stream: Option<Stream> = None;
    let mut rev: Option<Revolution> = None;
    let mut buf = [0u8; 512];
    while !sim.stopping() {
        let bytes = match line.dev.read(&mut buf) {
            Ok(b) => b.to_vec(),
            Err(e) => {
                tracing::error!("URG emulator: {e:#}");
                return;
            }
        };
        parser.push(&bytes);
        let now = sim.elapsed_s();
        let time_ms = (now * 1000.0) as u32 & 0x00FF_FFFF;
        let fault = line.fault(&sim);
        if fault == Some(FaultKind::Silent) {
            // A hung sensor: it reads, answers nothing and its stream stops.
            while parser.next_request().is_some() {}
            stream = None;
            continue;
        }
        while let Some(req) = parser.next_request() {
            let reply = match req {
                Ok(req)
                    if fault == Some(FaultKind::Error)
                        && matches!(req.command, Command::LaserOn | Command::Scan(_)) =>
                {
                    laser_on = false;
                    stream = None;
                    Reply::status(
                        req.echo(),
                        if matches!(req.command, Command::LaserOn) {
                            status::LASER_MALFUNCTION
                        } else {
                            HARDWARE_TROUBLE
                        },
                    )
                }
                Err(rejected) => rejected.reply(),
                Ok(req) => {
                    let echo = req.echo();
                    match &req.command {
                        Command::Scip20 => Reply::status(echo, status::UNDEFINED_COMMAND),
                        Command::Version => Reply::info(echo, scip::version_info()),
                        Command::Parameters => Reply::info(echo, scip::parameter_info()),
                        Command::State => Reply::info(echo, scip::state_info(laser_on, time_ms)),
                        Command::LaserOn if laser_on => {
                            Reply::status(echo, status::LASER_ALREADY_ON)
                        }
                        Command::LaserOn => {
                            laser_on = true;
                            Reply::status(echo, status::OK)
                        }
                        Command::Quit | Command::Reset => {
                            laser_on = false;
                            stream = None;
                            Reply::status(echo, status::OK)
                        }
                        Command::Time(1) => Reply::time(echo, time_ms),
                        Command::Time(_) | Command::BitRate(_) => Reply::status(echo, status::OK),
                        Command::Scan(sr) => match sr.continuous {
                            Some(c) => {
                                // MD/MS switch the laser on by themselves.
                                let laser_was_off = !laser_on;
                                laser_on = true;
                                stream = Some(Stream {
                                    request: req.clone(),
                                    scan: *sr,
                                    remaining: (c.scans > 0).then_some(c.scans),
                                    interval: c.interval,
                                    next_rev: (now / SCAN_PERIOD_S).floor() as i64 + 1,
                                    laser_was_off,
                                });
                                Reply::status(echo, status::OK)
                            }
                            None if !laser_on => Reply::status(echo, status::LASER_OFF),
                            None => {
                                // The newest revolution whose requested steps are all measured.
                                let mut k = (now / SCAN_PERIOD_S).floor() as i64;
                                if step_time(k, sr.end) > now {
                                    k -= 1;
                                }
                                let full = revolution(&sim, &mut rev, k, &mut rng, &noise);
                                Reply::scan(echo, status::OK, rev_stamp_ms(k), select(sr, full))
                            }
                        },
                    }
                }
            };
            send(&sim, &mut line, &reply);
        }
        if fault == Some(FaultKind::Error) && stream.is_some() {
            // The laser fails mid-stream: the sensor reports it in place of data.
            let s = stream.take().expect("stream");
            laser_on = false;
            send(
                &sim,
                &mut line,
                &Reply::status(s.request.echo_with_remaining(0), HARDWARE_TROUBLE),
            );
        }
        if let Some(s) = &mut stream
            && now >= step_time(s.next_rev, s.scan.end)
        {
            let remaining = s.remaining.map(|r| r.saturating_sub(1));
            let echo = s.request.echo_with_remaining(remaining.unwrap_or(0));
            let k = s.next_rev;
            let full = revolution(&sim, &mut rev, k, &mut rng, &noise);
            let reply = Reply::scan(
                echo,
                status::SCAN_DATA,
                rev_stamp_ms(k),
                select(&s.scan, full),
            );
            send(&sim, &mut line, &reply);
            s.next_rev += i64::from(s.interval) + 1;
            // A stalled emulator skips revolutions rather than bursting.
            let current = (now / SCAN_PERIOD_S).floor() as i64;
            if s.next_rev <= current {
                s.next_rev = current + 1;
            }
            s.remaining = remaining;
            if remaining == Some(0) {
                if s.laser_was_off {
                    laser_on = false;
                }
                stream = None;
            }
        }
    }
}

/// The time stamp of revolution k: when it started, on the 24-bit ms clock.
fn rev_stamp_ms(k: i64) -> u32 {
    ((k as f64 * SCAN_PERIOD_S * 1000.0).round() as i64 as u32) & 0x00FF_FFFF
}

fn send(sim: &Sim, line: &mut Line, reply: &Reply) {
    match reply.encode() {
        Ok(bytes) => line.send(sim, bytes),
        Err(e) => tracing::error!("URG emulator cannot encode a reply: {e}"),
    }
}

/// Revolution k's ranges over every measured step, ray-cast once (when first
/// asked for) with the world as it is then.
fn revolution<'a>(
    sim: &Sim,
    cache: &'a mut Option<Revolution>,
    k: i64,
    rng: &mut StdRng,
    noise: &Normal<f64>,
) -> &'a [u16] {
    if cache.as_ref().is_none_or(|r| r.k != k) {
        let (pose, t) = {
            let s = sim.lock();
            (pose_of(&s.vehicle.state), s.sim_time_s)
        };
        let m = sim.cfg.geometry.lrf_mount;
        let sensor = pose.compose(m.x_m, m.y_m, m.theta_rad);
        let max_m = f64::from(scip::MAX_RANGE_MM) / 1000.0;
        let world = sim.world.view(t);
        let ranges = (scip::FIRST_STEP..=scip::LAST_STEP)
            .map(|st| {
                let a = sensor.theta + scip::step_angle_rad(st);
                match world.raycast(sensor.x, sensor.y, a, max_m) {
                    Some(d) => {
                        let mm = d * 1000.0 + noise.sample(rng);
                        if mm < f64::from(scip::MIN_RANGE_MM) {
                            0
                        } else {
                            mm.min(f64::from(scip::MAX_RANGE_MM)) as u16
                        }
                    }
                    None => 0,
                }
            })
            .collect();
        *cache = Some(Revolution { k, ranges });
    }
    &cache.as_ref().expect("filled above").ranges
}

/// The requested steps of a revolution, one value per cluster: the cluster's
/// minimum, as the sensor does, where error codes lose against any distance.
fn select(sr: &ScanRequest, full: &[u16]) -> Vec<u16> {
    let at = |step: u16| {
        full.get(usize::from(step.saturating_sub(scip::FIRST_STEP)))
            .copied()
            .unwrap_or(0)
    };
    let cluster = u16::from(sr.cluster.max(1));
    let mut out = Vec::with_capacity(sr.value_count());
    let mut step = sr.start;
    while step <= sr.end {
        let last = (step + cluster - 1).min(sr.end);
        let best = (step..=last)
            .map(at)
            .fold(None, |best: Option<u16>, v| match best {
                None => Some(v),
                Some(b) if b < scip::MIN_RANGE_MM => Some(v.max(b)),
                Some(b) if v < scip::MIN_RANGE_MM => Some(b),
                Some(b) => Some(b.min(v)),
            });
        out.push(best.unwrap_or(0));
        step = last + 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use codecs::scip::Encoding;

    #[test]
    fn clusters_take_the_minimum_and_errors_lose() {
        let full: Vec<u16> = (0..682)
            .map(|i| if i % 5 == 0 { 1 } else { 1000 + i as u16 })
            .collect();
        let sr = ScanRequest {
            encoding: Encoding::Three,
            start: 44,
            end: 53,
            cluster: 3,
            continuous: None,
        };
        // Steps 44-46 are indices 0-2: index 0 is an error code.
        assert_eq!(select(&sr, &full), vec![1001, 1003, 1006, 1009]);
    }

    #[test]
    fn a_revolution_is_measured_after_its_steps() {
        // Steps 44..725 are all measured 70.8 ms into the revolution.
        assert!((step_time(3, scip::LAST_STEP) - 0.3708).abs() < 1e-4);
        assert_eq!(rev_stamp_ms(3), 300);
        // The 24-bit clock wraps.
        assert_eq!(rev_stamp_ms(167_773), 16_777_300 & 0x00FF_FFFF);
    }
}
