//! The PLC's register map over Modbus RTU (unit 1), framed by rmodbus. The plc-bridge
//! writes set-points and reads measurements (client side); the simulator's PLC emulator
//! answers with [`handle_request`] over a [`PlcRegisters`] store (device side).
//!
//! RTU frames carry no start marker: a receiver finds them by the 3.5-character silence
//! between frames and by their CRC. The [`FrameCollector`] takes the length from the
//! first bytes (rmodbus' guess helpers), checks the CRC, and throws the whole buffer away
//! on a bad CRC or an impossible header, since nothing after a broken frame can be
//! trusted until the line goes quiet; the caller calls [`FrameCollector::reset`] on each
//! inter-frame gap (a read timeout) so a half frame never swallows the next one.

use rmodbus::{
    ErrorKind, ModbusProto,
    client::ModbusRequest,
    consts::ModbusFunction,
    guess_request_frame_len, guess_response_frame_len,
    server::{ModbusFrame, storage::ModbusStorage},
};
use thiserror::Error;

/// The PLC's Modbus address.
pub const UNIT_ID: u8 = 1;
/// Holding registers 0..5: velocity, steering, fork height, heartbeat, control word.
pub const HOLDING_COUNT: usize = 5;
/// Input registers 0..6: traction encoder (2), steering, fork height, status, heartbeat.
pub const INPUT_COUNT: usize = 6;

pub const FC_READ_HOLDINGS: u8 = 0x03;
pub const FC_READ_INPUTS: u8 = 0x04;
pub const FC_WRITE_HOLDINGS: u8 = 0x10;

/// Modbus exception codes the emulator sends.
pub const EXCEPTION_ILLEGAL_FUNCTION: u8 = 0x01;
pub const EXCEPTION_ILLEGAL_ADDRESS: u8 = 0x02;
pub const EXCEPTION_ILLEGAL_VALUE: u8 = 0x03;

/// Bits of the control word (holding register 4).
pub mod control {
    pub const DRIVE_ENABLE: u16 = 1 << 0;
    pub const LIFT_ENABLE: u16 = 1 << 1;
    /// Clears a trip; the PLC re-arms only if the heartbeat changes too.
    pub const FAULT_RESET: u16 = 1 << 2;
}

/// Bits of the status word (input register 4); one home, shared with the bus message.
pub use contracts::msg::plc_status as status;

/// CRC-16/MODBUS (poly 0xA001 reflected, init 0xFFFF); sent low byte first.
pub fn crc16(bytes: &[u8]) -> u16 {
    bytes.iter().fold(0xFFFF, |mut crc, &b| {
        crc ^= u16::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xA001
            } else {
                crc >> 1
            };
        }
        crc
    })
}

/// A frame (at least 3 bytes) whose last two bytes are the CRC of the rest.
fn crc_ok(frame: &[u8]) -> bool {
    frame.len() >= 3 && {
        let (body, crc) = frame.split_at(frame.len() - 2);
        crc16(body) == u16::from_le_bytes([crc[0], crc[1]])
    }
}

/// m/s to mm/s, saturating at the i16 limits; NaN gives 0 (callers refuse NaN first).
pub fn mm_s_from_mps(v_mps: f64) -> i16 {
    // Float-to-int `as` saturates and maps NaN to 0.
    (v_mps * 1000.0).round() as i16
}

pub fn mps_from_mm_s(v_mm_s: i16) -> f64 {
    f64::from(v_mm_s) / 1000.0
}

/// Radians to 0.01 degree, saturating at +-327.67 degrees; NaN gives 0.
pub fn cdeg_from_rad(rad: f64) -> i16 {
    (rad.to_degrees() * 100.0).round() as i16
}

pub fn rad_from_cdeg(cdeg: i16) -> f64 {
    (f64::from(cdeg) / 100.0).to_radians()
}

/// Metres to mm, saturating at 0 and 65.535 m; NaN gives 0.
pub fn mm_from_m(m: f64) -> u16 {
    (m * 1000.0).round() as u16
}

pub fn m_from_mm(mm: u16) -> f64 {
    f64::from(mm) / 1000.0
}

/// Holding registers, written by the PC every bridge cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Holding {
    pub v_mm_s: i16,
    pub steer_cdeg: i16,
    pub fork_mm: u16,
    /// Must change every cycle, or the PLC trips after 200 ms.
    pub heartbeat: u16,
    /// See [`control`].
    pub control: u16,
}

impl Holding {
    // The `as` casts below reinterpret the i16 bits; they are the register contents.
    pub fn to_registers(&self) -> [u16; HOLDING_COUNT] {
        [
            self.v_mm_s as u16,
            self.steer_cdeg as u16,
            self.fork_mm,
            self.heartbeat,
            self.control,
        ]
    }

    pub fn from_registers(r: &[u16; HOLDING_COUNT]) -> Self {
        Self {
            v_mm_s: r[0] as i16,
            steer_cdeg: r[1] as i16,
            fork_mm: r[2],
            heartbeat: r[3],
            control: r[4],
        }
    }
}

/// Input registers, read by the PC every bridge cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Inputs {
    /// Registers 0 (high word) and 1 (low word).
    pub traction_ticks: i32,
    pub steer_cdeg: i16,
    pub fork_mm: u16,
    /// See [`status`].
    pub status: u16,
    /// The last heartbeat the PLC saw.
    pub heartbeat_echo: u16,
}

impl Inputs {
    pub fn to_registers(&self) -> [u16; INPUT_COUNT] {
        let t = self.traction_ticks as u32;
        [
            (t >> 16) as u16,
            t as u16,
            self.steer_cdeg as u16,
            self.fork_mm,
            self.status,
            self.heartbeat_echo,
        ]
    }

    pub fn from_registers(r: &[u16; INPUT_COUNT]) -> Self {
        Self {
            traction_ticks: ((u32::from(r[0]) << 16) | u32::from(r[1])) as i32,
            steer_cdeg: r[2] as i16,
            fork_mm: r[3],
            status: r[4],
            heartbeat_echo: r[5],
        }
    }
}

/// A response the bridge cannot use.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum PlcError {
    #[error("frame of {0} bytes is too short")]
    Short(usize),
    #[error("bad CRC")]
    Crc,
    #[error("response from unit {0}")]
    WrongUnit(u8),
    #[error("response to function {got:#04x}, expected {expected:#04x}")]
    WrongFunction { expected: u8, got: u8 },
    #[error("Modbus exception {code:#04x} ({}) to function {function:#04x}", ErrorKind::from_modbus_error(*.code))]
    Exception { function: u8, code: u8 },
    #[error("malformed response: {0}")]
    Malformed(&'static str),
    #[error(transparent)]
    Modbus(#[from] ErrorKind),
}

fn request_frame(
    build: impl FnOnce(&mut ModbusRequest, &mut Vec<u8>) -> Result<(), ErrorKind>,
) -> Vec<u8> {
    let mut req = ModbusRequest::new(UNIT_ID, ModbusProto::Rtu);
    let mut out = Vec::with_capacity(32);
    // Fixed, small register counts: rmodbus refuses only more than 125 registers.
    build(&mut req, &mut out).expect("the register map fits one frame");
    out
}

/// Client side: fc 16, write all holding registers.
pub fn write_holdings_request(h: &Holding) -> Vec<u8> {
    request_frame(|req, out| req.generate_set_holdings_bulk(0, &h.to_registers(), out))
}

/// Client side: fc 04, read all input registers.
pub fn read_inputs_request() -> Vec<u8> {
    request_frame(|req, out| req.generate_get_inputs(0, INPUT_COUNT as u16, out))
}

/// Client side: fc 03, read the holding registers back (to check what the PLC holds).
pub fn read_holdings_request() -> Vec<u8> {
    request_frame(|req, out| req.generate_get_holdings(0, HOLDING_COUNT as u16, out))
}

/// Checks what rmodbus' parser does not (exact length, byte count), so that only
/// well-formed frames reach it; an exception response becomes [`PlcError::Exception`].
fn check_response(frame: &[u8], func: u8, len: usize) -> Result<(), PlcError> {
    if frame.len() < 5 {
        return Err(PlcError::Short(frame.len()));
    }
    if !crc_ok(frame) {
        return Err(PlcError::Crc);
    }
    if frame[0] != UNIT_ID {
        return Err(PlcError::WrongUnit(frame[0]));
    }
    if frame[1] == func | 0x80 {
        return if frame.len() == 5 {
            Err(PlcError::Exception {
                function: func,
                code: frame[2],
            })
        } else {
            Err(PlcError::Malformed("exception response length"))
        };
    }
    if frame[1] != func {
        return Err(PlcError::WrongFunction {
            expected: func,
            got: frame[1],
        });
    }
    if frame.len() != len {
        return Err(PlcError::Malformed("length"));
    }
    Ok(())
}

fn parse_registers<const N: usize>(
    frame: &[u8],
    func: ModbusFunction,
) -> Result<[u16; N], PlcError> {
    check_response(frame, func.byte(), 5 + 2 * N)?;
    if usize::from(frame[2]) != 2 * N {
        return Err(PlcError::Malformed("byte count"));
    }
    let mut req = ModbusRequest::new(UNIT_ID, ModbusProto::Rtu);
    req.func = func;
    req.count = N as u16;
    let mut regs = Vec::with_capacity(N);
    req.parse_u16(frame, &mut regs)?;
    regs.try_into()
        .map_err(|_| PlcError::Malformed("register count"))
}

/// Client side: the answer to [`write_holdings_request`].
pub fn parse_write_holdings_response(frame: &[u8]) -> Result<(), PlcError> {
    check_response(frame, FC_WRITE_HOLDINGS, 8)?;
    if frame[2..6] != [0, 0, 0, HOLDING_COUNT as u8] {
        return Err(PlcError::Malformed("echoed address or count"));
    }
    let mut req = ModbusRequest::new(UNIT_ID, ModbusProto::Rtu);
    req.func = ModbusFunction::SetHoldingsBulk;
    req.count = HOLDING_COUNT as u16;
    Ok(req.parse_ok(frame)?)
}

/// Client side: the answer to [`read_inputs_request`].
pub fn parse_read_inputs_response(frame: &[u8]) -> Result<Inputs, PlcError> {
    parse_registers(frame, ModbusFunction::GetInputs).map(|r| Inputs::from_registers(&r))
}

/// Client side: the answer to [`read_holdings_request`].
pub fn parse_read_holdings_response(frame: &[u8]) -> Result<Holding, PlcError> {
    parse_registers(frame, ModbusFunction::GetHoldings).map(|r| Holding::from_registers(&r))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Requests,
    Responses,
}

/// Collects whole RTU frames from a byte stream in any chunking (see the module doc for
/// the resync strategy).
#[derive(Debug)]
pub struct FrameCollector {
    side: Side,
    buf: Vec<u8>,
    crc_errors: u64,
    dropped_bytes: u64,
}

impl FrameCollector {
    /// Device side: the emulator collecting the bridge's requests.
    pub fn for_requests() -> Self {
        Self::new(Side::Requests)
    }

    /// Client side: the bridge collecting the PLC's responses.
    pub fn for_responses() -> Self {
        Self::new(Side::Responses)
    }

    fn new(side: Side) -> Self {
        Self {
            side,
            buf: Vec::with_capacity(256),
            crc_errors: 0,
            dropped_bytes: 0,
        }
    }

    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next whole frame with a good CRC, `None` until more bytes come.
    pub fn next_frame(&mut self) -> Option<Vec<u8>> {
        if self.buf.is_empty() {
            return None;
        }
        let guess = match self.side {
            Side::Requests => guess_request_frame_len(&self.buf, ModbusProto::Rtu),
            Side::Responses => guess_response_frame_len(&self.buf, ModbusProto::Rtu),
        };
        let len = match guess {
            Ok(len) => usize::from(len),
            Err(ErrorKind::OOB) => return None,
            // An unknown function code or an impossible length.
            Err(_) => {
                self.discard();
                return None;
            }
        };
        if self.buf.len() < len {
            return None;
        }
        if !crc_ok(&self.buf[..len]) {
            self.crc_errors += 1;
            self.discard();
            return None;
        }
        Some(self.buf.drain(..len).collect())
    }

    /// Call on every inter-frame gap (3.5 characters of silence, in practice a read
    /// timeout): whatever is buffered then is a broken frame.
    pub fn reset(&mut self) {
        self.discard();
    }

    fn discard(&mut self) {
        self.dropped_bytes += self.buf.len() as u64;
        self.buf.clear();
    }

    /// Frames discarded for a bad CRC.
    pub fn crc_errors(&self) -> u64 {
        self.crc_errors
    }

    /// Bytes discarded: bad frames, impossible headers and resets.
    pub fn dropped_bytes(&self) -> u64 {
        self.dropped_bytes
    }
}

/// Device side: the PLC's registers as the emulator holds them.
#[derive(Debug, Default)]
pub struct PlcRegisters {
    storage: ModbusStorage<0, 0, INPUT_COUNT, HOLDING_COUNT>,
}

impl PlcRegisters {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn holding_regs(&self) -> &[u16; HOLDING_COUNT] {
        &self.storage.holdings
    }

    pub fn holding(&self) -> Holding {
        Holding::from_registers(&self.storage.holdings)
    }

    pub fn set_holding(&mut self, h: &Holding) {
        self.storage.holdings = h.to_registers();
    }

    pub fn input_regs(&self) -> &[u16; INPUT_COUNT] {
        &self.storage.inputs
    }

    pub fn inputs(&self) -> Inputs {
        Inputs::from_registers(&self.storage.inputs)
    }

    pub fn set_inputs(&mut self, i: &Inputs) {
        self.storage.inputs = i.to_registers();
    }
}

fn exception_response(func: u8, code: u8) -> Vec<u8> {
    let mut out = vec![UNIT_ID, func | 0x80, code];
    out.extend_from_slice(&crc16(&out).to_le_bytes());
    out
}

/// Device side: answers one request frame (as [`FrameCollector::for_requests`] gives
/// them) the way the PLC does: fc 03, 04 and 16 on the register map, a Modbus exception
/// for other functions, bad counts and addresses outside the map, and no answer at all
/// for a bad CRC, another unit or a broadcast.
///
/// The structure is checked before rmodbus sees the frame: rmodbus answers an unknown
/// function without checking the CRC, serves fc 05/06 too, and trusts fc 16's byte count.
pub fn handle_request(regs: &mut PlcRegisters, frame: &[u8]) -> Option<Vec<u8>> {
    if frame.len() < 4 || !crc_ok(frame) || frame[0] != UNIT_ID {
        return None;
    }
    let func = frame[1];
    match func {
        FC_READ_HOLDINGS | FC_READ_INPUTS => {
            if frame.len() != 8 {
                return None;
            }
            let count = u16::from_be_bytes([frame[4], frame[5]]);
            if !(1..=125).contains(&count) {
                return Some(exception_response(func, EXCEPTION_ILLEGAL_VALUE));
            }
        }
        FC_WRITE_HOLDINGS => {
            if frame.len() < 9 || frame.len() != 9 + usize::from(frame[6]) {
                return None;
            }
            let count = u16::from_be_bytes([frame[4], frame[5]]);
            if !(1..=123).contains(&count) || u16::from(frame[6]) != 2 * count {
                return Some(exception_response(func, EXCEPTION_ILLEGAL_VALUE));
            }
        }
        _ => return Some(exception_response(func, EXCEPTION_ILLEGAL_FUNCTION)),
    }
    let mut response = Vec::with_capacity(32);
    {
        let mut mf = ModbusFrame::new(UNIT_ID, frame, ModbusProto::Rtu, &mut response)
            .with_broadcast_units(&[]);
        mf.parse().ok()?;
        if mf.processing_required {
            if mf.readonly {
                mf.process_read(&regs.storage).ok()?;
            } else {
                mf.process_write(&mut regs.storage).ok()?;
            }
        }
        if !mf.response_required {
            return None;
        }
        mf.finalize_response().ok()?;
    }
    Some(response)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestRng;

    fn with_crc(body: &[u8]) -> Vec<u8> {
        let mut f = body.to_vec();
        f.extend_from_slice(&crc16(body).to_le_bytes());
        f
    }

    fn sample_inputs() -> Inputs {
        Inputs {
            traction_ticks: -123_456_789,
            steer_cdeg: -4500,
            fork_mm: 1234,
            status: status::DRIVE_READY | status::BUMPER_REAR,
            heartbeat_echo: 0xBEEF,
        }
    }

    #[test]
    fn crc_known_vectors() {
        assert_eq!(crc16(b"123456789"), 0x4B37);
        // Modbus spec examples, CRC low byte first on the wire.
        assert_eq!(
            with_crc(&[0x01, 0x03, 0x00, 0x00, 0x00, 0x0A])[6..],
            [0xC5, 0xCD]
        );
        assert_eq!(
            with_crc(&[0x11, 0x03, 0x00, 0x6B, 0x00, 0x03])[6..],
            [0x76, 0x87]
        );
        assert!(crc_ok(&[0x11, 0x03, 0x00, 0x6B, 0x00, 0x03, 0x76, 0x87]));
        assert!(!crc_ok(&[0x11, 0x03, 0x00, 0x6B, 0x00, 0x03, 0x87, 0x76]));
        assert!(!crc_ok(&[0xFF, 0xFF]));
    }

    #[test]
    fn request_frames_are_exact() {
        assert_eq!(read_inputs_request(), with_crc(&[1, 4, 0, 0, 0, 6]));
        assert_eq!(read_holdings_request(), with_crc(&[1, 3, 0, 0, 0, 5]));
        let h = Holding {
            v_mm_s: -2,
            steer_cdeg: 300,
            fork_mm: 0x1234,
            heartbeat: 7,
            control: 5,
        };
        assert_eq!(
            write_holdings_request(&h),
            with_crc(&[
                1, 16, 0, 0, 0, 5, 10, 0xFF, 0xFE, 0x01, 0x2C, 0x12, 0x34, 0, 7, 0, 5
            ])
        );
    }

    #[test]
    fn register_maps_round_trip() {
        let i = sample_inputs();
        let r = i.to_registers();
        assert_eq!(r[0], (-123_456_789i32 as u32 >> 16) as u16);
        assert_eq!(Inputs::from_registers(&r), i);
        let h = Holding {
            v_mm_s: i16::MIN,
            steer_cdeg: i16::MAX,
            fork_mm: 9,
            heartbeat: 1,
            control: 2,
        };
        assert_eq!(Holding::from_registers(&h.to_registers()), h);
        let r = Inputs {
            traction_ticks: 0x0001_0002,
            ..Inputs::default()
        }
        .to_registers();
        assert_eq!(r[..2], [1, 2]);
    }

    #[test]
    fn unit_conversions_saturate() {
        assert_eq!(mm_s_from_mps(1.2345), 1235);
        assert_eq!(mm_s_from_mps(-0.0004), 0);
        assert_eq!(mm_s_from_mps(100.0), i16::MAX);
        assert_eq!(mm_s_from_mps(-100.0), i16::MIN);
        assert_eq!(mm_s_from_mps(f64::NAN), 0);
        assert_eq!(mm_s_from_mps(f64::INFINITY), i16::MAX);
        assert_eq!(mps_from_mm_s(-1500), -1.5);
        assert_eq!(cdeg_from_rad(std::f64::consts::FRAC_PI_2), 9000);
        assert_eq!(cdeg_from_rad(-10.0), i16::MIN);
        assert_eq!(cdeg_from_rad(f64::NAN), 0);
        assert!((rad_from_cdeg(9000) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(mm_from_m(1.5), 1500);
        assert_eq!(mm_from_m(-1.0), 0);
        assert_eq!(mm_from_m(70.0), u16::MAX);
        assert_eq!(m_from_mm(250), 0.25);
    }

    #[test]
    fn client_and_device_round_trip() {
        let mut plc = PlcRegisters::new();
        plc.set_inputs(&sample_inputs());
        let h = Holding {
            v_mm_s: 800,
            steer_cdeg: -1234,
            fork_mm: 150,
            heartbeat: 42,
            control: 3,
        };

        let resp = handle_request(&mut plc, &write_holdings_request(&h)).unwrap();
        assert_eq!(parse_write_holdings_response(&resp), Ok(()));
        assert_eq!(plc.holding(), h);
        assert_eq!(plc.holding_regs(), &h.to_registers());

        let resp = handle_request(&mut plc, &read_inputs_request()).unwrap();
        assert_eq!(parse_read_inputs_response(&resp), Ok(sample_inputs()));
        assert_eq!(plc.inputs(), sample_inputs());
        assert_eq!(plc.input_regs(), &sample_inputs().to_registers());

        let resp = handle_request(&mut plc, &read_holdings_request()).unwrap();
        assert_eq!(parse_read_holdings_response(&resp), Ok(h));
    }

    #[test]
    fn bad_crc_other_unit_and_broadcast_get_no_answer() {
        let mut plc = PlcRegisters::new();
        let mut bad = read_inputs_request();
        bad[3] ^= 0x01;
        assert_eq!(handle_request(&mut plc, &bad), None);
        assert_eq!(
            handle_request(&mut plc, &with_crc(&[2, 4, 0, 0, 0, 6])),
            None
        );
        let bcast = write_holdings_request(&Holding {
            heartbeat: 9,
            ..Holding::default()
        });
        let mut bcast = bcast[..bcast.len() - 2].to_vec();
        bcast[0] = 0;
        assert_eq!(handle_request(&mut plc, &with_crc(&bcast)), None);
        assert_eq!(plc.holding().heartbeat, 0);
        // An unknown function with a bad CRC: rmodbus alone would answer it.
        assert_eq!(handle_request(&mut plc, &[1, 0x2B, 0, 0]), None);
        assert_eq!(handle_request(&mut plc, &[]), None);
    }

    #[test]
    fn exceptions_for_bad_functions_counts_and_addresses() {
        let mut plc = PlcRegisters::new();
        let mut ask = |body: &[u8]| handle_request(&mut plc, &with_crc(body)).unwrap();
        // Past the map.
        assert_eq!(ask(&[1, 4, 0, 0, 0, 7]), with_crc(&[1, 0x84, 2]));
        assert_eq!(ask(&[1, 3, 0, 5, 0, 1]), with_crc(&[1, 0x83, 2]));
        assert_eq!(ask(&[1, 4, 0xFF, 0xFF, 0, 2]), with_crc(&[1, 0x84, 2]));
        assert_eq!(
            ask(&[1, 16, 0, 3, 0, 3, 6, 0, 1, 0, 2, 0, 3]),
            with_crc(&[1, 0x90, 2])
        );
        // Counts.
        assert_eq!(ask(&[1, 4, 0, 0, 0, 0]), with_crc(&[1, 0x84, 3]));
        assert_eq!(ask(&[1, 3, 0, 0, 0, 126]), with_crc(&[1, 0x83, 3]));
        assert_eq!(ask(&[1, 16, 0, 0, 0, 2, 2, 0, 1]), with_crc(&[1, 0x90, 3]));
        // Functions the PLC does not serve, single-register writes included.
        assert_eq!(ask(&[1, 6, 0, 0, 0, 1]), with_crc(&[1, 0x86, 1]));
        assert_eq!(ask(&[1, 1, 0, 0, 0, 1]), with_crc(&[1, 0x81, 1]));
        assert_eq!(ask(&[1, 0x2B, 0x0E, 1, 0]), with_crc(&[1, 0xAB, 1]));
        assert_eq!(plc.holding(), Holding::default());
    }

    #[test]
    fn client_sees_exceptions_and_malformed_responses() {
        assert_eq!(
            parse_read_inputs_response(&with_crc(&[1, 0x84, 2])),
            Err(PlcError::Exception {
                function: 4,
                code: 2
            })
        );
        assert_eq!(
            parse_write_holdings_response(&with_crc(&[1, 0x90, 4])),
            Err(PlcError::Exception {
                function: 16,
                code: 4
            })
        );
        assert_eq!(
            parse_read_inputs_response(&[1, 4, 0]),
            Err(PlcError::Short(3))
        );
        let good = {
            let mut plc = PlcRegisters::new();
            handle_request(&mut plc, &read_inputs_request()).unwrap()
        };
        let mut bad = good.clone();
        bad[5] ^= 0x80;
        assert_eq!(parse_read_inputs_response(&bad), Err(PlcError::Crc));
        let mut other_unit = good[..good.len() - 2].to_vec();
        other_unit[0] = 7;
        assert_eq!(
            parse_read_inputs_response(&with_crc(&other_unit)),
            Err(PlcError::WrongUnit(7))
        );
        assert_eq!(
            parse_read_holdings_response(&good),
            Err(PlcError::WrongFunction {
                expected: 3,
                got: 4
            })
        );
        // Byte count 0 with a good CRC: rmodbus' own parser would underflow on it.
        assert_eq!(
            parse_read_inputs_response(&with_crc(&[1, 4, 0])),
            Err(PlcError::Malformed("length"))
        );
        let mut wrong_count = good[..good.len() - 2].to_vec();
        wrong_count[2] = 10;
        assert_eq!(
            parse_read_inputs_response(&with_crc(&wrong_count)),
            Err(PlcError::Malformed("byte count"))
        );
        assert_eq!(
            parse_write_holdings_response(&with_crc(&[1, 16, 0, 1, 0, 5])),
            Err(PlcError::Malformed("echoed address or count"))
        );
        assert!(
            PlcError::Exception {
                function: 4,
                code: 2
            }
            .to_string()
            .contains("ILLEGAL DATA ADDRESS")
        );
    }

    #[test]
    fn collector_handles_any_chunking_both_ways() {
        let mut plc = PlcRegisters::new();
        let reqs = [
            write_holdings_request(&Holding {
                heartbeat: 3,
                ..Holding::default()
            }),
            read_inputs_request(),
            read_holdings_request(),
        ];
        let resps: Vec<Vec<u8>> = reqs
            .iter()
            .map(|r| handle_request(&mut plc, r).unwrap())
            .collect();
        let mut exc = with_crc(&[1, 0x84, 2]);
        let mut resps_wire: Vec<u8> = resps.concat();
        resps_wire.append(&mut exc);
        for (mut c, wire, n) in [
            (FrameCollector::for_requests(), reqs.concat(), 3),
            (FrameCollector::for_responses(), resps_wire, 4),
        ] {
            for chunk in 1..wire.len() {
                let mut got = vec![];
                for part in wire.chunks(chunk) {
                    c.push(part);
                    got.extend(std::iter::from_fn(|| c.next_frame()));
                }
                assert_eq!(got.len(), n, "chunk {chunk}");
                assert_eq!(got.concat(), wire);
            }
            assert_eq!((c.crc_errors(), c.dropped_bytes()), (0, 0));
        }
    }

    #[test]
    fn collector_discards_bad_frames_and_resets() {
        let good = read_inputs_request();
        let mut bad = good.clone();
        bad[2] ^= 0x04;
        let mut c = FrameCollector::for_requests();
        c.push(&bad);
        assert_eq!(c.next_frame(), None);
        assert_eq!((c.crc_errors(), c.dropped_bytes()), (1, 8));
        c.push(&good);
        assert_eq!(c.next_frame(), Some(good.clone()));
        // Half a frame, then the line goes quiet: reset, and the next frame is clean.
        c.push(&good[..5]);
        assert_eq!(c.next_frame(), None);
        c.reset();
        c.push(&good);
        assert_eq!(c.next_frame(), Some(good));
        // A response with an unknown function code cannot be sized.
        let mut r = FrameCollector::for_responses();
        r.push(&[1, 0x2B, 5, 5]);
        assert_eq!(r.next_frame(), None);
        assert_eq!(r.dropped_bytes(), 4);
    }

    #[test]
    fn random_bytes_and_random_valid_crc_frames_never_panic() {
        let mut rng = TestRng::new(3);
        let mut plc = PlcRegisters::new();
        for round in 0..20_000 {
            let n = rng.below(270);
            let mut f = rng.bytes(n);
            if round % 2 == 0 && n >= 2 {
                // Plausible headers with a good CRC reach the deeper paths.
                f[0] = UNIT_ID;
                f[1] = [3, 4, 16, 6, 1, 0x83, 0x84, 0x90][rng.below(8)];
                if f.len() > 8 && rng.below(2) == 0 {
                    f[6] = (f.len() - 9) as u8;
                }
                let body = f[..n.saturating_sub(2)].to_vec();
                f = with_crc(&body);
            }
            if let Some(resp) = handle_request(&mut plc, &f) {
                assert!(crc_ok(&resp) && resp[0] == UNIT_ID);
            }
            let _ = parse_read_inputs_response(&f);
            let _ = parse_read_holdings_response(&f);
            let _ = parse_write_holdings_response(&f);
            for mut c in [
                FrameCollector::for_requests(),
                FrameCollector::for_responses(),
            ] {
                for part in f.chunks(1 + rng.below(20)) {
                    c.push(part);
                    while let Some(frame) = c.next_frame() {
                        assert!(crc_ok(&frame));
                        let _ = handle_request(&mut plc, &frame);
                    }
                }
                assert!(c.buf.len() <= 256);
            }
        }
    }

    #[test]
    fn truncated_frames_get_no_answer() {
        let mut plc = PlcRegisters::new();
        let w = write_holdings_request(&Holding {
            heartbeat: 5,
            ..Holding::default()
        });
        for cut in 0..w.len() {
            assert_eq!(handle_request(&mut plc, &w[..cut]), None);
            assert!(parse_write_holdings_response(&w[..cut]).is_err());
        }
        assert_eq!(plc.holding(), Holding::default());
    }
}
