//! SICK NAV200 laser positioning telegrams: STX, LEN, MODE, FUNC, data, BCC. The nav200
//! driver encodes requests and parses answers; the simulator's emulator does the reverse.
//!
//! LEN counts the whole telegram, STX and BCC included; BCC is the XOR of every byte
//! before it, so the XOR over a whole valid telegram is 0. Multi-byte fields are
//! little-endian. The layouts of the position answer and of the speed inputs follow the
//! two public drivers written against real units (Player's sicknav200 and Robotnik's ROS
//! nav200 node): `P v` carries vx, vy; `P w` (vehicle frame) and `P V` (world frame)
//! carry vx, vy and omega; the answer to all of `P P`, `P v`, `P w`, `P V` is a `P P`
//! telegram.

use std::f64::consts::PI;

use thiserror::Error;

pub const STX: u8 = 0x02;
/// STX, LEN, MODE, FUNC and BCC: a telegram without data.
pub const MIN_LEN: usize = 5;
/// LEN is one byte.
pub const MAX_LEN: usize = 255;
/// Quality values that mean "no valid position".
pub const QUALITY_NO_POSITION: u8 = 0xFF;
pub const QUALITY_NO_POSITION_ALT: u8 = 0xFE;

/// XOR of `bytes`; appended as the BCC it makes the XOR of the telegram 0.
pub fn bcc(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0, |acc, b| acc ^ b)
}

/// Heading in the NAV200's units (32768 = pi, so the i16 wraps once per turn) from
/// radians, any angle accepted; pi and -pi both give -32768. NaN gives 0.
pub fn heading_from_rad(rad: f64) -> i16 {
    if !rad.is_finite() {
        return 0;
    }
    let turns = (rad / (2.0 * PI) * 65536.0).round().rem_euclid(65536.0);
    // In 0..65536 after rem_euclid; the u16 bit pattern is the wrapped i16.
    (turns as u32 as u16) as i16
}

/// Heading in radians, in [-pi, pi).
pub fn heading_to_rad(heading: i16) -> f64 {
    f64::from(heading) * PI / 32768.0
}

/// Angular velocity for `P w` / `P V` in heading units per second (32768 = pi rad/s),
/// saturating; NaN gives 0.
pub fn omega_from_rad_s(rad_s: f64) -> i16 {
    // `as` saturates and maps NaN to 0.
    (rad_s * 32768.0 / PI).round() as i16
}

pub fn omega_to_rad_s(omega: i16) -> f64 {
    f64::from(omega) * PI / 32768.0
}

/// Speed in mm/s for the speed inputs from m/s, saturating; NaN gives 0.
pub fn mm_s_from_mps(v_mps: f64) -> i16 {
    (v_mps * 1000.0).round() as i16
}

/// One telegram's content: mode and function letters and the data bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Telegram {
    pub mode: u8,
    pub func: u8,
    pub data: Vec<u8>,
}

impl Telegram {
    pub fn new(mode: u8, func: u8, data: Vec<u8>) -> Self {
        Self { mode, func, data }
    }

    /// The bytes on the wire, or `None` when the data do not fit LEN's one byte.
    pub fn encode(&self) -> Option<Vec<u8>> {
        let len = MIN_LEN + self.data.len();
        let len_byte = u8::try_from(len).ok()?;
        let mut out = Vec::with_capacity(len);
        out.extend_from_slice(&[STX, len_byte, self.mode, self.func]);
        out.extend_from_slice(&self.data);
        out.push(bcc(&out));
        Some(out)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Direction {
    Requests,
    Replies,
}

/// LEN each known telegram must have, so a corrupted LEN is refused at once instead of
/// stalling the parser until that many bytes arrive.
fn expected_len(dir: Direction, mode: u8, func: u8) -> Option<usize> {
    match dir {
        Direction::Requests => match (mode, func) {
            (b'S', b'A') | (b'P', b'A') | (b'P', b'P') => Some(5),
            (b'P', b'N') => Some(6),
            (b'P', b'v') => Some(9),
            (b'P', b'w') | (b'P', b'V') => Some(11),
            _ => None,
        },
        Direction::Replies => match (mode, func) {
            (_, b'E') => Some(9),
            (b'P', b'P') => Some(17),
            (b'S', b'A') | (b'P', b'A') => Some(5),
            _ => None,
        },
    }
}

/// Turns a byte stream, in any chunking, into telegrams. Bytes before an STX are
/// dropped; a candidate with a bad LEN or BCC costs only its STX byte, and the search
/// restarts right after it, so a good telegram behind garbage is still found.
#[derive(Debug)]
pub struct TelegramParser {
    dir: Direction,
    buf: Vec<u8>,
    dropped_bytes: u64,
    dropped_frames: u64,
}

impl TelegramParser {
    /// Device side: the emulator reading the driver's requests.
    pub fn for_requests() -> Self {
        Self::new(Direction::Requests)
    }

    /// Client side: the driver reading the NAV200's answers.
    pub fn for_replies() -> Self {
        Self::new(Direction::Replies)
    }

    fn new(dir: Direction) -> Self {
        Self {
            dir,
            buf: Vec::new(),
            dropped_bytes: 0,
            dropped_frames: 0,
        }
    }

    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next valid telegram, `None` until more bytes come.
    pub fn next_telegram(&mut self) -> Option<Telegram> {
        let mut pos = 0;
        let found = loop {
            let rest = &self.buf[pos..];
            let Some(skip) = rest.iter().position(|&b| b == STX) else {
                self.dropped_bytes += rest.len() as u64;
                pos = self.buf.len();
                break None;
            };
            self.dropped_bytes += skip as u64;
            pos += skip;
            let rest = &self.buf[pos..];
            if rest.len() < 2 {
                break None;
            }
            let len = usize::from(rest[1]);
            let len_ok = len >= MIN_LEN
                && (rest.len() < 4
                    || expected_len(self.dir, rest[2], rest[3]).is_none_or(|e| e == len));
            if !len_ok {
                self.reject(&mut pos);
                continue;
            }
            if rest.len() < len {
                break None;
            }
            if bcc(&rest[..len]) != 0 {
                self.reject(&mut pos);
                continue;
            }
            let t = Telegram {
                mode: rest[2],
                func: rest[3],
                data: rest[4..len - 1].to_vec(),
            };
            pos += len;
            break Some(t);
        };
        self.buf.drain(..pos);
        found
    }

    fn reject(&mut self, pos: &mut usize) {
        self.dropped_frames += 1;
        self.dropped_bytes += 1;
        *pos += 1;
    }

    /// Drops what is buffered, e.g. when an answer timed out, so a half telegram cannot
    /// swallow the next answer.
    pub fn reset(&mut self) {
        self.dropped_bytes += self.buf.len() as u64;
        self.buf.clear();
    }

    /// Bytes discarded: garbage, rejected STX bytes and resets.
    pub fn dropped_bytes(&self) -> u64 {
        self.dropped_bytes
    }

    /// Telegram candidates refused for a bad LEN or BCC.
    pub fn dropped_frames(&self) -> u64 {
        self.dropped_frames
    }
}

/// A telegram that is not what its mode and function say.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum Nav200Error {
    #[error("telegram {mode}{func} has {got} data bytes, expected {expected}", mode = char::from(*.mode), func = char::from(*.func))]
    DataLength {
        mode: u8,
        func: u8,
        expected: usize,
        got: usize,
    },
}

fn need(t: &Telegram, expected: usize) -> Result<&[u8], Nav200Error> {
    if t.data.len() == expected {
        Ok(&t.data)
    } else {
        Err(Nav200Error::DataLength {
            mode: t.mode,
            func: t.func,
            expected,
            got: t.data.len(),
        })
    }
}

fn i16_at(d: &[u8], i: usize) -> i16 {
    i16::from_le_bytes([d[i], d[i + 1]])
}

/// Speed input in the vehicle frame (`P v`, `P w`) or the world frame (`P V`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Speed {
    pub vx_mm_s: i16,
    pub vy_mm_s: i16,
    /// Heading units per second (32768 = pi rad/s); `P v` does not carry it.
    pub omega: i16,
}

impl Speed {
    fn to_bytes(self, with_omega: bool) -> Vec<u8> {
        let mut d = Vec::with_capacity(6);
        d.extend_from_slice(&self.vx_mm_s.to_le_bytes());
        d.extend_from_slice(&self.vy_mm_s.to_le_bytes());
        if with_omega {
            d.extend_from_slice(&self.omega.to_le_bytes());
        }
        d
    }

    fn from_bytes(d: &[u8]) -> Self {
        Self {
            vx_mm_s: i16_at(d, 0),
            vy_mm_s: i16_at(d, 2),
            omega: if d.len() >= 6 { i16_at(d, 4) } else { 0 },
        }
    }
}

/// What the driver asks.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    /// `S A`: standby.
    Standby,
    /// `P A`: enter positioning.
    Positioning,
    /// `P N`: enter positioning, the answer averaged over `n` measurements.
    PositioningN(u8),
    /// `P P`: get the position.
    GetPosition,
    /// `P v`: get the position, giving the vehicle-frame speed (omega not sent).
    GetPositionSpeed(Speed),
    /// `P w`: get the position, giving vehicle-frame speed and angular velocity.
    GetPositionVelocity(Speed),
    /// `P V`: as `P w` with the speed in the world frame.
    GetPositionVelocityAbs(Speed),
    /// Any other telegram, for the emulator to refuse or handle.
    Other(Telegram),
}

impl Request {
    pub fn to_telegram(&self) -> Telegram {
        let p = |func: u8, data: Vec<u8>| Telegram::new(b'P', func, data);
        match self {
            Request::Standby => Telegram::new(b'S', b'A', vec![]),
            Request::Positioning => p(b'A', vec![]),
            Request::PositioningN(n) => p(b'N', vec![*n]),
            Request::GetPosition => p(b'P', vec![]),
            Request::GetPositionSpeed(s) => p(b'v', s.to_bytes(false)),
            Request::GetPositionVelocity(s) => p(b'w', s.to_bytes(true)),
            Request::GetPositionVelocityAbs(s) => p(b'V', s.to_bytes(true)),
            Request::Other(t) => t.clone(),
        }
    }

    /// Client side: the bytes to send. Only `Other` with over 250 data bytes is too
    /// long; it is cut to 250.
    pub fn encode(&self) -> Vec<u8> {
        let mut t = self.to_telegram();
        t.data.truncate(MAX_LEN - MIN_LEN);
        t.encode().unwrap_or_default()
    }

    /// Device side: what a telegram asks; a known telegram with the wrong data length is
    /// an error (the request parser already refuses those by LEN).
    pub fn decode(t: &Telegram) -> Result<Request, Nav200Error> {
        Ok(match (t.mode, t.func) {
            (b'S', b'A') => need(t, 0).map(|_| Request::Standby)?,
            (b'P', b'A') => need(t, 0).map(|_| Request::Positioning)?,
            (b'P', b'N') => Request::PositioningN(need(t, 1)?[0]),
            (b'P', b'P') => need(t, 0).map(|_| Request::GetPosition)?,
            (b'P', b'v') => Request::GetPositionSpeed(Speed::from_bytes(need(t, 4)?)),
            (b'P', b'w') => Request::GetPositionVelocity(Speed::from_bytes(need(t, 6)?)),
            (b'P', b'V') => Request::GetPositionVelocityAbs(Speed::from_bytes(need(t, 6)?)),
            _ => Request::Other(t.clone()),
        })
    }
}

/// A position fix as the NAV200 reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Position {
    pub x_mm: i32,
    pub y_mm: i32,
    /// 32768 = pi; see [`heading_to_rad`].
    pub heading: i16,
    /// 0..=100 %; 0xFF / 0xFE: no valid position.
    pub quality: u8,
    pub reflectors: u8,
}

impl Position {
    pub fn is_valid(&self) -> bool {
        self.quality != QUALITY_NO_POSITION && self.quality != QUALITY_NO_POSITION_ALT
    }

    pub fn heading_rad(&self) -> f64 {
        heading_to_rad(self.heading)
    }

    fn to_bytes(self) -> Vec<u8> {
        let mut d = Vec::with_capacity(12);
        d.extend_from_slice(&self.x_mm.to_le_bytes());
        d.extend_from_slice(&self.y_mm.to_le_bytes());
        d.extend_from_slice(&self.heading.to_le_bytes());
        d.push(self.quality);
        d.push(self.reflectors);
        d
    }

    fn from_bytes(d: &[u8]) -> Self {
        Self {
            x_mm: i32::from_le_bytes([d[0], d[1], d[2], d[3]]),
            y_mm: i32::from_le_bytes([d[4], d[5], d[6], d[7]]),
            heading: i16_at(d, 8),
            quality: d[10],
            reflectors: d[11],
        }
    }
}

/// The four error bytes of an `E` answer, as Player's driver decodes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ErrorCode {
    /// The command letter the error refers to.
    pub command: u8,
    /// 1 user software, 2 transputer, 3 TPU-sensor link, 4 measurement, 5 angle
    /// measurement, 6 reflector memory, 7 RS-232 link.
    pub class: u8,
    /// Where: 1 telegram traffic, 2 standby, 3 reference reflectors, 4 download,
    /// 5 upload, 6 mapping, 7 positioning, 8 test, 9 navigation in general.
    pub group: u8,
    /// 1 unknown command, 2 not implemented, 3 wrong command, 4 reflector not
    /// available, 5 wrong reflector number, 6 wrong data block, 7 input not possible,
    /// 8 invalid layer, 9 no reflectors in layer, ... (see the operating instructions).
    pub code: u8,
}

impl ErrorCode {
    /// The answer to a telegram the unit does not know.
    pub fn unknown_command(func: u8) -> Self {
        Self {
            command: func,
            class: 1,
            group: 1,
            code: 1,
        }
    }

    /// The answer to a command the current mode does not allow (e.g. `P P` in standby).
    pub fn wrong_mode(func: u8, group: u8) -> Self {
        Self {
            command: func,
            class: 1,
            group,
            code: 3,
        }
    }
}

/// What the NAV200 answers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// An echo of mode and function with no data: `S A`, `P A` (also the answer to `P N`).
    Ack { mode: u8, func: u8 },
    /// `P P`: the answer to every get-position request.
    Position(Position),
    /// Function `E`; `mode` is the mode of the refused request.
    Error { mode: u8, code: ErrorCode },
    /// Any other telegram.
    Other(Telegram),
}

impl Reply {
    /// Device side: the acknowledgment of a mode change, `None` for other requests.
    /// `P N` is acknowledged as `P A`, as Player's driver expects of a real unit.
    pub fn ack_for(req: &Request) -> Option<Reply> {
        match req {
            Request::Standby => Some(Reply::Ack {
                mode: b'S',
                func: b'A',
            }),
            Request::Positioning | Request::PositioningN(_) => Some(Reply::Ack {
                mode: b'P',
                func: b'A',
            }),
            _ => None,
        }
    }

    pub fn to_telegram(&self) -> Telegram {
        match self {
            Reply::Ack { mode, func } => Telegram::new(*mode, *func, vec![]),
            Reply::Position(p) => Telegram::new(b'P', b'P', p.to_bytes()),
            Reply::Error { mode, code } => Telegram::new(
                *mode,
                b'E',
                vec![code.command, code.class, code.group, code.code],
            ),
            Reply::Other(t) => t.clone(),
        }
    }

    /// Device side: the bytes to send (an over-long `Other` is cut to 250 data bytes).
    pub fn encode(&self) -> Vec<u8> {
        let mut t = self.to_telegram();
        t.data.truncate(MAX_LEN - MIN_LEN);
        t.encode().unwrap_or_default()
    }

    /// Client side: what an answer telegram says.
    pub fn decode(t: &Telegram) -> Result<Reply, Nav200Error> {
        Ok(match (t.mode, t.func) {
            (_, b'E') => {
                let d = need(t, 4)?;
                Reply::Error {
                    mode: t.mode,
                    code: ErrorCode {
                        command: d[0],
                        class: d[1],
                        group: d[2],
                        code: d[3],
                    },
                }
            }
            (b'P', b'P') => Reply::Position(Position::from_bytes(need(t, 12)?)),
            _ if t.data.is_empty() => Reply::Ack {
                mode: t.mode,
                func: t.func,
            },
            _ => Reply::Other(t.clone()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestRng;

    fn all(parser: &mut TelegramParser, bytes: &[u8]) -> Vec<Telegram> {
        parser.push(bytes);
        std::iter::from_fn(|| parser.next_telegram()).collect()
    }

    fn requests() -> Vec<Request> {
        let s = Speed {
            vx_mm_s: -1200,
            vy_mm_s: 35,
            omega: omega_from_rad_s(-0.5),
        };
        vec![
            Request::Standby,
            Request::Positioning,
            Request::PositioningN(3),
            Request::GetPosition,
            Request::GetPositionSpeed(Speed { omega: 0, ..s }),
            Request::GetPositionVelocity(s),
            Request::GetPositionVelocityAbs(s),
        ]
    }

    fn replies() -> Vec<Reply> {
        vec![
            Reply::Ack {
                mode: b'S',
                func: b'A',
            },
            Reply::Ack {
                mode: b'P',
                func: b'A',
            },
            Reply::Position(Position {
                x_mm: 12_345,
                y_mm: -67_890,
                heading: heading_from_rad(1.0),
                quality: 87,
                reflectors: 5,
            }),
            Reply::Position(Position {
                x_mm: i32::MIN,
                y_mm: i32::MAX,
                heading: i16::MIN,
                quality: QUALITY_NO_POSITION,
                reflectors: 0,
            }),
            Reply::Error {
                mode: b'P',
                code: ErrorCode::unknown_command(b'X'),
            },
        ]
    }

    #[test]
    fn wire_layout_is_exact() {
        assert_eq!(
            Request::Positioning.encode(),
            [0x02, 0x05, b'P', b'A', 0x02 ^ 0x05 ^ b'P' ^ b'A']
        );
        assert_eq!(Request::Standby.encode()[2..4], *b"SA");
        assert_eq!(
            Request::PositioningN(3).encode()[..5],
            [0x02, 6, b'P', b'N', 3]
        );
        let w = Request::GetPositionVelocity(Speed {
            vx_mm_s: 0x0102,
            vy_mm_s: -2,
            omega: 0x7FFF,
        })
        .encode();
        assert_eq!(
            w[..10],
            [0x02, 11, b'P', b'w', 0x02, 0x01, 0xFE, 0xFF, 0xFF, 0x7F]
        );
        let p = Reply::Position(Position {
            x_mm: 1,
            y_mm: -1,
            heading: -2,
            quality: 100,
            reflectors: 4,
        })
        .encode();
        assert_eq!(p.len(), 17);
        assert_eq!(
            p[..16],
            [
                0x02, 17, b'P', b'P', 1, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF, 0xFE, 0xFF, 100, 4
            ]
        );
        let e = Reply::Error {
            mode: b'S',
            code: ErrorCode {
                command: b'P',
                class: 1,
                group: 2,
                code: 3,
            },
        }
        .encode();
        assert_eq!(e[..8], [0x02, 9, b'S', b'E', b'P', 1, 2, 3]);
    }

    #[test]
    fn xor_over_a_valid_telegram_is_zero() {
        for bytes in requests()
            .iter()
            .map(Request::encode)
            .chain(replies().iter().map(Reply::encode))
        {
            assert_eq!(bcc(&bytes), 0);
            assert_eq!(usize::from(bytes[1]), bytes.len());
        }
    }

    #[test]
    fn requests_and_replies_round_trip() {
        let mut dev = TelegramParser::for_requests();
        for r in requests() {
            let got = all(&mut dev, &r.encode());
            assert_eq!(got.len(), 1);
            assert_eq!(Request::decode(&got[0]), Ok(r));
        }
        let mut cli = TelegramParser::for_replies();
        for r in replies() {
            let got = all(&mut cli, &r.encode());
            assert_eq!(Reply::decode(&got[0]), Ok(r));
        }
        assert_eq!((dev.dropped_bytes(), cli.dropped_frames()), (0, 0));
    }

    #[test]
    fn acks_follow_the_mode_changes() {
        assert_eq!(
            Reply::ack_for(&Request::Standby),
            Some(Reply::Ack {
                mode: b'S',
                func: b'A'
            })
        );
        assert_eq!(
            Reply::ack_for(&Request::PositioningN(4)),
            Some(Reply::Ack {
                mode: b'P',
                func: b'A'
            })
        );
        assert_eq!(Reply::ack_for(&Request::GetPosition), None);
        let other = Telegram::new(b'S', b'V', vec![]);
        assert_eq!(Request::decode(&other), Ok(Request::Other(other.clone())));
    }

    #[test]
    fn heading_conversion_wraps_at_pi() {
        assert_eq!(heading_from_rad(0.0), 0);
        assert_eq!(heading_from_rad(PI), i16::MIN);
        assert_eq!(heading_from_rad(-PI), i16::MIN);
        assert_eq!(heading_from_rad(PI / 2.0), 16384);
        assert_eq!(heading_from_rad(-PI / 2.0), -16384);
        assert_eq!(heading_from_rad(3.0 * PI / 2.0), -16384);
        assert_eq!(heading_from_rad(2.0 * PI), 0);
        assert_eq!(heading_from_rad(f64::NAN), 0);
        assert_eq!(heading_from_rad(f64::INFINITY), 0);
        // Far outside one turn, still no panic and still an i16.
        let _ = (
            heading_from_rad(1e20),
            heading_from_rad(-1e-300),
            heading_from_rad(-1e300),
        );
        assert_eq!(heading_to_rad(i16::MIN), -PI);
        assert!((heading_to_rad(i16::MAX) - PI).abs() < 1e-4);
        assert_eq!(heading_to_rad(16384), PI / 2.0);
        for i in -200..=200 {
            let a = f64::from(i) * 0.0157;
            let back = heading_to_rad(heading_from_rad(a));
            let d = (back - a).rem_euclid(2.0 * PI);
            assert!(d.min(2.0 * PI - d) < 1e-4, "{a} -> {back}");
        }
        assert_eq!(omega_from_rad_s(PI), i16::MAX);
        assert_eq!(omega_from_rad_s(-10.0), i16::MIN);
        assert_eq!(omega_to_rad_s(16384), PI / 2.0);
        assert_eq!(mm_s_from_mps(1.2345), 1235);
        assert_eq!(mm_s_from_mps(-40.0), i16::MIN);
        assert_eq!(mm_s_from_mps(f64::NAN), 0);
    }

    #[test]
    fn position_validity() {
        let p = Position {
            quality: 0xFE,
            ..Position::default()
        };
        assert!(!p.is_valid());
        assert!(!Position { quality: 0xFF, ..p }.is_valid());
        assert!(Position { quality: 0, ..p }.is_valid());
    }

    #[test]
    fn wrong_data_lengths_are_errors() {
        let t = Telegram::new(b'P', b'P', vec![0; 11]);
        assert!(matches!(
            Reply::decode(&t),
            Err(Nav200Error::DataLength {
                expected: 12,
                got: 11,
                ..
            })
        ));
        assert!(Reply::decode(&Telegram::new(b'P', b'E', vec![1, 2])).is_err());
        assert!(Request::decode(&Telegram::new(b'P', b'N', vec![])).is_err());
        assert!(Request::decode(&Telegram::new(b'P', b'v', vec![0; 6])).is_err());
        assert_eq!(
            Reply::decode(&Telegram::new(b'S', b'V', vec![1, 2, 3])),
            Ok(Reply::Other(Telegram::new(b'S', b'V', vec![1, 2, 3])))
        );
        assert!(Telegram::new(b'X', b'Y', vec![0; 251]).encode().is_none());
        assert_eq!(
            Telegram::new(b'X', b'Y', vec![0; 250])
                .encode()
                .map(|b| b.len()),
            Some(255)
        );
    }

    #[test]
    fn any_chunking_gives_the_same_telegrams() {
        let wire: Vec<u8> = replies().iter().flat_map(Reply::encode).collect();
        let whole = all(&mut TelegramParser::for_replies(), &wire);
        assert_eq!(whole.len(), replies().len());
        for chunk in 1..wire.len() {
            let mut p = TelegramParser::for_replies();
            let mut got = vec![];
            for c in wire.chunks(chunk) {
                got.extend(all(&mut p, c));
            }
            assert_eq!(got, whole, "chunk {chunk}");
        }
    }

    #[test]
    fn resyncs_after_garbage_and_bad_frames_and_counts_them() {
        let good = Reply::Position(Position {
            x_mm: 7,
            ..Position::default()
        })
        .encode();
        let mut bad_bcc = good.clone();
        *bad_bcc.last_mut().unwrap() ^= 0x10;
        let mut wire = vec![0xAA, 0x55, STX, 0x01, 0x00]; // garbage, then an STX with LEN 1
        wire.extend(&bad_bcc);
        wire.extend(&good);
        let mut p = TelegramParser::for_replies();
        let got = all(&mut p, &wire);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].encode().unwrap(), good);
        assert_eq!(p.dropped_frames(), 2);
        assert_eq!(p.dropped_bytes(), (5 + bad_bcc.len()) as u64);
        // A LEN that contradicts the telegram type is refused before waiting for bytes.
        let mut p = TelegramParser::for_replies();
        assert!(all(&mut p, &[STX, 200, b'P', b'P']).is_empty());
        assert_eq!((p.dropped_frames(), p.buf.len()), (1, 0));
        // reset drops a half telegram.
        let mut p = TelegramParser::for_replies();
        assert!(all(&mut p, &good[..10]).is_empty());
        p.reset();
        assert_eq!(all(&mut p, &good).len(), 1);
    }

    #[test]
    fn single_bit_flips_are_never_accepted() {
        let frames: Vec<(Vec<u8>, bool)> = requests()
            .iter()
            .map(|r| (r.encode(), true))
            .chain(replies().iter().map(|r| (r.encode(), false)))
            .collect();
        let tail = Reply::Ack {
            mode: b'S',
            func: b'A',
        }
        .encode();
        let tail_req = Request::GetPosition.encode();
        for (frame, is_request) in &frames {
            for bit in 0..frame.len() * 8 {
                let mut bad = frame.clone();
                bad[bit / 8] ^= 1 << (bit % 8);
                let (mut p, tail) = if *is_request {
                    (TelegramParser::for_requests(), &tail_req)
                } else {
                    (TelegramParser::for_replies(), &tail)
                };
                let mut wire = bad.clone();
                wire.extend(tail);
                // Up to MAX_LEN padding lets a lengthened LEN resolve too.
                wire.extend(std::iter::repeat_n(0u8, MAX_LEN));
                let got = all(&mut p, &wire);
                assert_eq!(got.len(), 1, "flip {bit} of {frame:02x?}: {got:02x?}");
                assert_eq!(&got[0].encode().unwrap(), tail);
            }
        }
    }

    #[test]
    fn random_bytes_never_panic_and_stay_bounded() {
        let mut rng = TestRng::new(7);
        let good_req = Request::GetPosition.encode();
        let good_reply = Reply::Ack {
            mode: b'P',
            func: b'A',
        }
        .encode();
        for round in 0..10_000 {
            let n = rng.below(300);
            let mut junk = rng.bytes(n);
            if round % 3 == 0 {
                // Plenty of STX and plausible lengths.
                for b in junk.iter_mut().step_by(4) {
                    *b = STX;
                }
            }
            for (mut p, good) in [
                (TelegramParser::for_requests(), &good_req),
                (TelegramParser::for_replies(), &good_reply),
            ] {
                let mut got = all(&mut p, &junk);
                assert!(p.buf.len() < MAX_LEN);
                for t in &got {
                    let _ = Request::decode(t);
                    let _ = Reply::decode(t);
                }
                p.reset();
                got = all(&mut p, good);
                assert_eq!(got.len(), 1);
            }
        }
        // Corrupted valid frames, several random flips each, never decode to a panic.
        let frames: Vec<Vec<u8>> = replies().iter().map(Reply::encode).collect();
        for _ in 0..10_000 {
            let mut f = frames[rng.below(frames.len())].clone();
            for _ in 0..1 + rng.below(3) {
                let i = rng.below(f.len());
                f[i] ^= rng.next_u64() as u8 | 1;
            }
            let mut p = TelegramParser::for_replies();
            for t in all(&mut p, &f) {
                let _ = Reply::decode(&t);
            }
        }
    }
}
