//! NAV200 emulator: the telegram protocol at 19200 8E1 on a pseudo-terminal.
//! The unit measures at its own rate (its mirror turns at 8 Hz) and answers a
//! position request with its newest measurement of its own pose (not the
//! vehicle's: the driver applies the mounting offset), with noise, a quality
//! figure and the number of reflectors it sees; too few reflectors give quality
//! 0xFE (no position). Requests it does not know get an error telegram.

use super::Line;
use crate::{Sim, pose_of};
use codecs::nav200::{self, ErrorCode, Position, Reply, Request, TelegramParser};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use shared::config::FaultKind;
use shared::geometry::Pose2;
use std::sync::Arc;

/// The NAV200 sees reflectors up to this distance.
const REFLECTOR_RANGE_M: f64 = 28.0;
const MIN_REFLECTORS: usize = 3;

#[derive(PartialEq)]
enum Mode {
    Standby,
    Positioning,
}

pub fn serve(sim: Arc<Sim>, mut line: Line) {
    let mut parser = TelegramParser::for_requests();
    let mut rng = StdRng::seed_from_u64(sim.cfg.sim.seed ^ 0x0a72);
    let xy = Normal::new(0.0, sim.cfg.sim.nav200_noise_xy_m.max(0.0)).expect("finite noise");
    let th = Normal::new(0.0, sim.cfg.sim.nav200_noise_theta_rad.max(0.0)).expect("finite noise");
    let period = 1.0 / sim.cfg.sensors.nav200_rate_hz;
    let mut mode = Mode::Standby;
    let mut next_measurement = 0.0;
    let mut latest = Position {
        quality: nav200::QUALITY_NO_POSITION,
        ..Default::default()
    };
    let mut buf = [0u8; 256];
    while !sim.stopping() {
        let bytes = match line.dev.read(&mut buf) {
            Ok(b) => b.to_vec(),
            Err(e) => {
                tracing::error!("NAV200 emulator: {e:#}");
                return;
            }
        };
        let now = sim.elapsed_s();
        if mode == Mode::Positioning && now >= next_measurement {
            next_measurement = now + period;
            latest = measure(&sim, &mut rng, &xy, &th);
        }
        parser.push(&bytes);
        while let Some(t) = parser.next_telegram() {
            let reply = match Request::decode(&t) {
                Err(_) => Reply::Error {
                    mode: t.mode,
                    code: ErrorCode::unknown_command(t.func),
                },
                Ok(req) => match req {
                    Request::Standby => {
                        mode = Mode::Standby;
                        Reply::ack_for(&req).expect("standby ack")
                    }
                    Request::Positioning | Request::PositioningN(_) => {
                        if mode != Mode::Positioning {
                            // The first fix takes one revolution.
                            next_measurement = now + period;
                            latest.quality = nav200::QUALITY_NO_POSITION;
                        }
                        mode = Mode::Positioning;
                        Reply::ack_for(&req).expect("positioning ack")
                    }
                    Request::GetPosition
                    | Request::GetPositionSpeed(_)
                    | Request::GetPositionVelocity(_)
                    | Request::GetPositionVelocityAbs(_)
                        if line.fault(&sim) == Some(FaultKind::Error) =>
                    {
                        Reply::Error {
                            mode: t.mode,
                            // Class 4: measurement; group 7: positioning.
                            code: ErrorCode {
                                command: t.func,
                                class: 4,
                                group: 7,
                                code: 3,
                            },
                        }
                    }
                    Request::GetPosition
                    | Request::GetPositionSpeed(_)
                    | Request::GetPositionVelocity(_)
                    | Request::GetPositionVelocityAbs(_) => match mode {
                        Mode::Positioning => Reply::Position(latest),
                        Mode::Standby => Reply::Error {
                            mode: t.mode,
                            code: ErrorCode::wrong_mode(t.func, 2),
                        },
                    },
                    Request::Other(t) => Reply::Error {
                        mode: t.mode,
                        code: ErrorCode::unknown_command(t.func),
                    },
                },
            };
            line.send(&sim, reply.encode());
        }
    }
}

/// The unit's own pose with noise, and how many reflectors it sees.
fn measure(sim: &Sim, rng: &mut StdRng, xy: &Normal<f64>, th: &Normal<f64>) -> Position {
    let (pose, t) = {
        let s = sim.lock();
        (pose_of(&s.vehicle.state), s.sim_time_s)
    };
    let m = sim.cfg.geometry.nav200_mount;
    let unit: Pose2 = pose.compose(m.x_m, m.y_m, m.theta_rad);
    let world = sim.world.view(t);
    let seen = sim
        .world
        .map
        .reflectors
        .iter()
        .filter(|r| (r[0] - unit.x).hypot(r[1] - unit.y) <= REFLECTOR_RANGE_M)
        .filter(|r| world.line_of_sight((unit.x, unit.y), (r[0], r[1])))
        .count();
    drop(world);
    if seen < MIN_REFLECTORS {
        return Position {
            quality: nav200::QUALITY_NO_POSITION_ALT,
            reflectors: seen as u8,
            ..Default::default()
        };
    }
    Position {
        x_mm: ((unit.x + xy.sample(rng)) * 1000.0).round() as i32,
        y_mm: ((unit.y + xy.sample(rng)) * 1000.0).round() as i32,
        heading: nav200::heading_from_rad(unit.theta + th.sample(rng)),
        quality: (40 + 10 * seen).min(100) as u8,
        reflectors: seen.min(255) as u8,
    }
}
