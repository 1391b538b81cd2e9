//! The codecs' properties (feature `fuzzing`): SCIP 2.0, NAV200 and Modbus
//! RTU, each fed arbitrary bytes in arbitrary chunkings. `cargo test` runs
//! them with arbtest for a few seconds; the cargo-fuzz targets in fuzz/ run
//! them for as long as one likes (docs/validation.md).

use crate::{nav200, plc, scip};
use arbitrary::{Result, Unstructured};

/// Up to `max` arbitrary bytes.
fn junk(u: &mut Unstructured, max: usize) -> Result<Vec<u8>> {
    let n = u.int_in_range(0..=max.min(u.len()))?;
    Ok(u.bytes(n)?.to_vec())
}

/// Split `bytes` into chunks of arbitrary sizes (a serial line's reads).
fn chunks<'a>(u: &mut Unstructured, bytes: &'a [u8]) -> Result<Vec<&'a [u8]>> {
    let mut out = Vec::new();
    let mut rest = bytes;
    while !rest.is_empty() {
        let n = u.int_in_range(1..=rest.len().min(300))?;
        out.push(&rest[..n]);
        rest = &rest[n..];
    }
    Ok(out)
}

/// SCIP 2.0: arbitrary bytes never panic either parser, and a good reply
/// after garbage and an empty line still comes through; commands the parser
/// accepts encode back to themselves; scan replies round-trip in any
/// chunking.
pub fn scip(u: &mut Unstructured) -> Result<()> {
    match u.int_in_range(0..=2)? {
        0 => {
            let bytes = junk(u, 2000)?;
            let mut p = scip::ReplyParser::new();
            for c in chunks(u, &bytes)? {
                p.push(c);
                while p.next_reply().is_some() {}
            }
            p.push(b"\n\n");
            while p.next_reply().is_some() {}
            let good = scip::Reply::status("QT", scip::status::OK);
            p.push(&good.encode().expect("encodable"));
            assert_eq!(p.next_reply(), Some(Ok(good)));
        }
        1 => {
            let bytes = junk(u, 600)?;
            let mut p = scip::CommandParser::new();
            for c in chunks(u, &bytes)? {
                p.push(c);
                while let Some(r) = p.next_request() {
                    if let Ok(req) = r {
                        // What the sensor accepted, it can be sent again.
                        assert_eq!(scip::parse_command(&req.echo()), Ok(req.clone()));
                        let _ = scip::Reply::status(req.echo(), scip::status::OK).encode();
                    }
                }
            }
        }
        _ => {
            let encoding = if u.arbitrary()? {
                scip::Encoding::Two
            } else {
                scip::Encoding::Three
            };
            let start = u.int_in_range(0..=scip::MAX_STEP)?;
            let end = u.int_in_range(start..=scip::MAX_STEP)?;
            let continuous = if u.arbitrary()? {
                Some(scip::Continuous {
                    interval: u.int_in_range(0..=9)?,
                    scans: u.int_in_range(0..=99)?,
                })
            } else {
                None
            };
            let req = scip::ScanRequest {
                encoding,
                start,
                end,
                cluster: u.int_in_range(0..=99)?,
                continuous,
            };
            let mut ranges = Vec::with_capacity(req.value_count());
            for _ in 0..req.value_count() {
                ranges.push(u.arbitrary::<u16>()?);
            }
            let stamp = u.int_in_range(0..=0x00FF_FFFF)?;
            let echo = scip::Request::new(scip::Command::Scan(req)).echo();
            let status = if continuous.is_some() {
                scip::status::SCAN_DATA
            } else {
                scip::status::OK
            };
            let reply = scip::Reply::scan(echo, status, stamp, ranges.clone());
            let bytes = reply.encode().expect("a scan reply encodes");
            let mut p = scip::ReplyParser::new();
            let mut got = Vec::new();
            for c in chunks(u, &bytes)? {
                p.push(c);
                while let Some(r) = p.next_reply() {
                    got.push(r);
                }
            }
            // The 2-character code cannot carry over 4095: sent as 0 (an error code).
            let sent: Vec<u16> = ranges
                .iter()
                .map(|&r| {
                    if encoding == scip::Encoding::Two && r > 0x0FFF {
                        0
                    } else {
                        r
                    }
                })
                .collect();
            assert_eq!(got.len(), 1, "{got:?}");
            let back = got.remove(0).expect("a good scan decodes");
            assert_eq!((back.ranges, back.timestamp_ms), (sent, Some(stamp)));
        }
    }
    Ok(())
}

/// NAV200: arbitrary bytes never panic either parser or the decoders; after
/// a reset a good telegram parses; requests and answers round-trip behind
/// garbage without STX, in any chunking.
pub fn nav200(u: &mut Unstructured) -> Result<()> {
    use nav200::*;
    if u.arbitrary()? {
        let bytes = junk(u, 1200)?;
        for (mut p, good) in [
            (
                TelegramParser::for_requests(),
                Request::GetPosition.encode(),
            ),
            (
                TelegramParser::for_replies(),
                Reply::Ack {
                    mode: b'P',
                    func: b'A',
                }
                .encode(),
            ),
        ] {
            for c in chunks(u, &bytes)? {
                p.push(c);
                while let Some(t) = p.next_telegram() {
                    let _ = Request::decode(&t);
                    let _ = Reply::decode(&t);
                    assert!(t.encode().is_some(), "a parsed telegram fits LEN");
                }
            }
            p.reset();
            p.push(&good);
            let got: Vec<_> = std::iter::from_fn(|| p.next_telegram()).collect();
            assert_eq!(got.len(), 1, "{got:?}");
            assert_eq!(got[0].encode().as_ref(), Some(&good));
        }
        return Ok(());
    }
    let speed = Speed {
        vx_mm_s: u.arbitrary()?,
        vy_mm_s: u.arbitrary()?,
        omega: u.arbitrary()?,
    };
    let request = match u.int_in_range(0..=6)? {
        0 => Request::Standby,
        1 => Request::Positioning,
        2 => Request::PositioningN(u.arbitrary()?),
        3 => Request::GetPosition,
        4 => Request::GetPositionSpeed(Speed { omega: 0, ..speed }),
        5 => Request::GetPositionVelocity(speed),
        _ => Request::GetPositionVelocityAbs(speed),
    };
    let position = Position {
        x_mm: u.arbitrary()?,
        y_mm: u.arbitrary()?,
        heading: u.arbitrary()?,
        quality: u.arbitrary()?,
        reflectors: u.arbitrary()?,
    };
    let reply = match u.int_in_range(0..=2)? {
        0 => Reply::Position(position),
        1 => Reply::Ack {
            mode: b'S',
            func: b'A',
        },
        _ => Reply::Error {
            mode: b'P',
            code: ErrorCode {
                command: u.arbitrary()?,
                class: u.arbitrary()?,
                group: u.arbitrary()?,
                code: u.arbitrary()?,
            },
        },
    };
    let mut prefix = junk(u, 100)?;
    prefix.retain(|&b| b != STX);
    for (mut p, bytes, is_request) in [
        (TelegramParser::for_requests(), request.encode(), true),
        (TelegramParser::for_replies(), reply.encode(), false),
    ] {
        let mut wire = prefix.clone();
        wire.extend(&bytes);
        let mut got = Vec::new();
        for c in chunks(u, &wire)? {
            p.push(c);
            got.extend(std::iter::from_fn(|| p.next_telegram()));
        }
        assert_eq!(got.len(), 1, "{got:?}");
        if is_request {
            assert_eq!(Request::decode(&got[0]).as_ref(), Ok(&request));
        } else {
            assert_eq!(Reply::decode(&got[0]).as_ref(), Ok(&reply));
        }
    }
    Ok(())
}

/// Modbus RTU (the PLC): arbitrary bytes never panic the collectors, the
/// emulator's request handler or the response parsers, and only frames with
/// a good CRC come out; set-points and inputs round-trip through the
/// registers, the request frames and the emulator.
pub fn plc(u: &mut Unstructured) -> Result<()> {
    use plc::*;
    let crc_ok =
        |f: &[u8]| f.len() >= 3 && crc16(&f[..f.len() - 2]).to_le_bytes() == f[f.len() - 2..];
    let mut regs = PlcRegisters::new();
    if u.arbitrary()? {
        let mut bytes = junk(u, 600)?;
        if u.arbitrary()? && bytes.len() >= 4 {
            // A plausible header and a good CRC reach the deeper paths.
            bytes[0] = UNIT_ID;
            let n = bytes.len() - 2;
            let crc = crc16(&bytes[..n]).to_le_bytes();
            bytes[n..].copy_from_slice(&crc);
        }
        if let Some(resp) = handle_request(&mut regs, &bytes) {
            assert!(crc_ok(&resp) && resp[0] == UNIT_ID);
        }
        let _ = parse_read_inputs_response(&bytes);
        let _ = parse_read_holdings_response(&bytes);
        let _ = parse_write_holdings_response(&bytes);
        for mut c in [
            FrameCollector::for_requests(),
            FrameCollector::for_responses(),
        ] {
            for part in chunks(u, &bytes)? {
                c.push(part);
                while let Some(frame) = c.next_frame() {
                    assert!(crc_ok(&frame), "{frame:02x?}");
                    let _ = handle_request(&mut regs, &frame);
                }
            }
        }
        return Ok(());
    }
    let h = Holding {
        v_mm_s: u.arbitrary()?,
        steer_cdeg: u.arbitrary()?,
        fork_mm: u.arbitrary()?,
        heartbeat: u.arbitrary()?,
        control: u.arbitrary()?,
    };
    let i = Inputs {
        traction_ticks: u.arbitrary()?,
        steer_cdeg: u.arbitrary()?,
        fork_mm: u.arbitrary()?,
        status: u.arbitrary()?,
        heartbeat_echo: u.arbitrary()?,
    };
    assert_eq!(Holding::from_registers(&h.to_registers()), h);
    assert_eq!(Inputs::from_registers(&i.to_registers()), i);
    regs.set_inputs(&i);
    let mut device = FrameCollector::for_requests();
    let mut client = FrameCollector::for_responses();
    let mut exchange = |req: Vec<u8>, u: &mut Unstructured| -> Result<Vec<u8>> {
        let mut frames = Vec::new();
        for c in chunks(u, &req)? {
            device.push(c);
            frames.extend(std::iter::from_fn(|| device.next_frame()));
        }
        assert_eq!(frames, std::slice::from_ref(&req));
        let resp = handle_request(&mut regs, &frames[0]).expect("an answer");
        let mut back = Vec::new();
        for c in chunks(u, &resp)? {
            client.push(c);
            back.extend(std::iter::from_fn(|| client.next_frame()));
        }
        assert_eq!(back, [resp]);
        Ok(back.remove(0))
    };
    let w = exchange(write_holdings_request(&h), u)?;
    assert_eq!(parse_write_holdings_response(&w), Ok(()));
    let r = exchange(read_inputs_request(), u)?;
    assert_eq!(parse_read_inputs_response(&r), Ok(i));
    let r = exchange(read_holdings_request(), u)?;
    assert_eq!(parse_read_holdings_response(&r), Ok(h));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::fuzz::run_for;

    // Budgets: the three run in a few seconds of a debug build.
    #[test]
    fn scip_codec_properties() {
        run_for("scip", 1500, scip);
    }

    #[test]
    fn nav200_codec_properties() {
        run_for("nav200", 1500, nav200);
    }

    #[test]
    fn plc_codec_properties() {
        run_for("plc", 1500, plc);
    }
}
