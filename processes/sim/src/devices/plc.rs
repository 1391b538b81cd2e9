//! PLC emulator: a Modbus RTU slave (unit 1) on a pseudo-terminal serving the
//! register map of docs/design.md (Devices). The PLC's logic (watchdog, latches, the PD
//! loops) runs in the physics loop; this thread only moves frames. A frame with
//! a bad CRC gets no answer, as in Modbus RTU.

use super::Line;
use crate::Sim;
use codecs::plc::{FrameCollector, crc16, handle_request};
use shared::config::FaultKind;
use std::sync::Arc;

pub fn serve(sim: Arc<Sim>, mut line: Line) {
    let mut collector = FrameCollector::for_requests();
    let mut buf = [0u8; 512];
    while !sim.stopping() {
        let bytes = match line.dev.read(&mut buf) {
            Ok(b) => b,
            Err(e) => {
                tracing::error!("PLC emulator: {e:#}");
                return;
            }
        };
        if bytes.is_empty() {
            // Silence on the line ends a frame: what is left is broken.
            collector.reset();
            continue;
        }
        collector.push(bytes);
        while let Some(frame) = collector.next_frame() {
            if line.cut(&sim) {
                // A cut line: the request never arrived.
                continue;
            }
            let reply = if line.fault(&sim) == Some(FaultKind::Error) {
                // Modbus exception 04: server device failure.
                let mut r = vec![frame[0], frame[1] | 0x80, 0x04];
                r.extend_from_slice(&crc16(&r).to_le_bytes());
                Some(r)
            } else {
                handle_request(&mut sim.lock().regs, &frame)
            };
            if let Some(reply) = reply {
                line.send(&sim, reply);
            }
        }
    }
}
