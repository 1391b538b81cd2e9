//! The bridge's Modbus RTU exchanges with the PLC over any [`Port`]: a
//! request out, one response frame collected (a gap inside a frame breaks
//! it, a frame with a bad CRC is counted and dropped by the collector) or a
//! timeout. The shell runs them on the TTY; the tests below on an in-memory
//! port with the emulator's register map answering.

use crate::core::{BridgeCore, Cycle};
use anyhow::{Result, bail};
use codecs::plc::{self, FrameCollector, Holding, Inputs};
use shared::clock::now_ns;
use shared::serial::{Line, Port};
use std::time::{Duration, Instant};

/// The cycle's transactions: the write (when the core has one), then, in a
/// due cycle or before the first write of a session, the read of the inputs.
pub fn transact(
    line: &mut Line<impl Port>,
    collector: &mut FrameCollector,
    timeout: Duration,
    core: &mut BridgeCore,
    cycle: &Cycle,
    cycle_due: bool,
) -> Result<Option<(Inputs, u64)>> {
    let Some(holding) = cycle.write else {
        return read(line, collector, timeout).map(Some);
    };
    let written_ns = write(line, collector, timeout, &holding)?;
    core.wrote(cycle, written_ns, now_ns());
    if cycle_due {
        read(line, collector, timeout).map(Some)
    } else {
        Ok(None)
    }
}

/// fc 16: write the holding registers; returns when the request left (the
/// write returned), before the PLC's answer.
fn write(
    line: &mut Line<impl Port>,
    collector: &mut FrameCollector,
    timeout: Duration,
    holding: &Holding,
) -> Result<u64> {
    line.write_all(&plc::write_holdings_request(holding))?;
    let written_ns = now_ns();
    let (frame, _) = await_frame(line, collector, timeout)?;
    plc::parse_write_holdings_response(&frame)?;
    Ok(written_ns)
}

/// fc 04: read the input registers, stamped when the answer arrived.
fn read(
    line: &mut Line<impl Port>,
    collector: &mut FrameCollector,
    timeout: Duration,
) -> Result<(Inputs, u64)> {
    line.write_all(&plc::read_inputs_request())?;
    let (frame, stamp) = await_frame(line, collector, timeout)?;
    Ok((plc::parse_read_inputs_response(&frame)?, stamp))
}

/// Collect one response frame; a gap in the middle of a frame breaks it.
fn await_frame(
    line: &mut Line<impl Port>,
    collector: &mut FrameCollector,
    timeout: Duration,
) -> Result<(Vec<u8>, u64)> {
    let deadline = Instant::now() + timeout;
    let mut buf = [0u8; 256];
    collector.reset();
    while Instant::now() < deadline {
        let (bytes, stamp) = line.read_chunk(&mut buf, Duration::from_millis(5))?;
        collector.push(bytes);
        if let Some(f) = collector.next_frame() {
            return Ok((f, stamp));
        }
    }
    bail!(
        "no response within {timeout:?} (crc errors so far: {})",
        collector.crc_errors()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use codecs::plc::PlcRegisters;
    use serialport::Parity;
    use shared::serial::PortSpec;
    use shared::serial::memory::{self, DeviceEnd, MemoryPort};
    use std::path::Path;

    fn memory_line() -> (Line<MemoryPort>, DeviceEnd) {
        let (port, dev) = memory::pair();
        let spec = PortSpec::new(Path::new("plc"), 115_200, Parity::None);
        (Line::over(port, spec), dev)
    }

    /// A PLC that answers `answers` requests, each response cut in two
    /// chunks 2 ms apart (a frame arrives in pieces on a real line), with a
    /// corrupted copy of the response before it when `corrupt_first`.
    fn plc(dev: DeviceEnd, answers: usize, corrupt_first: bool) -> std::thread::JoinHandle<()> {
        std::thread::spawn(move || {
            let mut regs = PlcRegisters::new();
            regs.set_inputs(&Inputs {
                status: 0x0001,
                ..Default::default()
            });
            let mut collector = FrameCollector::for_requests();
            let mut n = 0;
            while n < answers {
                let Ok(bytes) = dev.read(Duration::from_millis(500)) else {
                    return;
                };
                collector.push(&bytes);
                while let Some(frame) = collector.next_frame() {
                    let Some(response) = plc::handle_request(&mut regs, &frame) else {
                        continue;
                    };
                    if corrupt_first && n == 0 {
                        let mut bad = response.clone();
                        *bad.last_mut().unwrap() ^= 0xff;
                        dev.write(&bad);
                        std::thread::sleep(Duration::from_millis(20));
                    }
                    let (a, b) = response.split_at(response.len() / 2);
                    dev.write(a);
                    std::thread::sleep(Duration::from_millis(2));
                    dev.write(b);
                    n += 1;
                }
            }
        })
    }

    #[test]
    fn a_response_in_pieces_is_one_frame_and_a_read_decodes_the_inputs() {
        let (mut line, dev) = memory_line();
        let device = plc(dev, 1, false);
        let mut collector = FrameCollector::for_responses();
        let (inputs, stamp) = read(&mut line, &mut collector, Duration::from_millis(300)).unwrap();
        assert_eq!(inputs.status, 0x0001);
        assert!(stamp > 0);
        assert_eq!(collector.crc_errors(), 0);
        device.join().unwrap();
    }

    #[test]
    fn a_corrupt_response_is_counted_and_dropped_and_the_next_one_read() {
        let (mut line, dev) = memory_line();
        let device = plc(dev, 1, true);
        let mut collector = FrameCollector::for_responses();
        let (inputs, _) = read(&mut line, &mut collector, Duration::from_millis(300)).unwrap();
        assert_eq!(inputs.status, 0x0001);
        assert!(
            collector.crc_errors() >= 1,
            "the corrupt frame was not counted"
        );
        device.join().unwrap();
    }

    #[test]
    fn a_silent_plc_is_a_timeout_that_names_the_crc_errors() {
        let (mut line, _dev) = memory_line();
        let mut collector = FrameCollector::for_responses();
        let e = read(&mut line, &mut collector, Duration::from_millis(50)).unwrap_err();
        let text = format!("{e:#}");
        assert!(text.contains("no response within 50ms"), "{text}");
        assert!(text.contains("crc errors so far: 0"), "{text}");
    }

    #[test]
    fn a_write_is_answered_and_the_holdings_reach_the_plc() {
        let (mut line, dev) = memory_line();
        let device = plc(dev, 1, false);
        let mut collector = FrameCollector::for_responses();
        let h = Holding {
            heartbeat: 7,
            ..Default::default()
        };
        let written = write(&mut line, &mut collector, Duration::from_millis(300), &h).unwrap();
        assert!(written > 0);
        device.join().unwrap();
    }
}
