//! Hokuyo URG-04LX, SCIP 2.0 (Hokuyo "Communication Protocol Specification for SCIP2.0",
//! C-42-03320B): 6-bit character codes, line sums, commands and replies. The lrf driver
//! encodes commands and parses replies; the simulator's emulator does the reverse.
//!
//! Wire format, as the spec and real sensors have it: a command is one line (LF, CR or
//! CR LF); a reply is the command echo, a status line (two characters and their sum),
//! body lines each ending in their own sum, and an empty line. Scan data come in lines of
//! at most 64 characters. Info lines (VV, PP, II) are `NAME:value;sum` where the sum
//! covers `NAME:value` but not the `;` (checked against the spec's PP example and a real
//! URG-04LX's VV/PP/II answers); the parser also accepts a sum that includes the `;`,
//! as Hokuyo's own urg_library does, because some firmware computes it that way.

use std::f64::consts::PI;

use thiserror::Error;

/// First measured step (PP `AMIN`).
pub const FIRST_STEP: u16 = 44;
/// Last measured step (PP `AMAX`).
pub const LAST_STEP: u16 = 725;
/// Step on the sensor's front axis (PP `AFRT`).
pub const FRONT_STEP: u16 = 384;
/// Steps in a full revolution (PP `ARES`).
pub const STEPS_PER_REV: u16 = 1024;
/// Highest step a command may name (step D); 726..=768 lie in the dead zone.
pub const MAX_STEP: u16 = 768;
/// Ranges below this are error codes, not distances (PP `DMIN`).
pub const MIN_RANGE_MM: u16 = 20;
/// PP `DMAX`.
pub const MAX_RANGE_MM: u16 = 5600;
/// Data characters per line, before the line's sum.
pub const BLOCK_LEN: usize = 64;
/// Longest `;tag` (the spec's "string characters").
pub const MAX_TAG_LEN: usize = 16;

/// Longest reply line kept; anything longer is garbage (real lines are at most 65 bytes,
/// the longest II line about 50).
const MAX_LINE: usize = 128;
/// Most lines in one reply: echo, status, time stamp and 37 data lines for 769 steps of
/// 3-character data, with room to spare.
const MAX_LINES: usize = 64;
/// Longest command line kept (the longest valid one, MD with a 16-character tag, is 32).
const MAX_COMMAND_LINE: usize = 64;

/// Bearing of `step` in the sensor frame: (step - 384) * 2 pi / 1024, counter-clockwise.
pub fn step_angle_rad(step: u16) -> f64 {
    (f64::from(step) - f64::from(FRONT_STEP)) * 2.0 * PI / f64::from(STEPS_PER_REV)
}

/// SCIP sum of a line: (sum of its bytes & 0x3F) + 0x30, a printable character.
pub fn sum(bytes: &[u8]) -> u8 {
    (bytes.iter().fold(0u8, |acc, b| acc.wrapping_add(*b)) & 0x3F) + 0x30
}

/// Appends the `chars`-character 6-bit code of `value` (most significant first); only
/// the low 6 * `chars` bits are sent.
pub fn encode_value(value: u32, chars: usize, out: &mut Vec<u8>) {
    for i in (0..chars).rev() {
        let shift = u32::try_from(6 * i).unwrap_or(u32::MAX);
        out.push((value.checked_shr(shift).unwrap_or(0) & 0x3F) as u8 + 0x30);
    }
}

/// Decodes one 6-bit coded value (2, 3 or 4 characters in SCIP, up to 5 fit a u32).
pub fn decode_value(chars: &[u8]) -> Result<u32, ScipError> {
    if chars.len() > 5 {
        return Err(ScipError::BadWidth(chars.len()));
    }
    chars.iter().try_fold(0u32, |acc, &c| match c {
        0x30..=0x6F => Ok((acc << 6) | u32::from(c - 0x30)),
        _ => Err(ScipError::BadChar(c)),
    })
}

/// Decodes joined scan data (the data lines without their sums) into ranges in mm.
pub fn decode_ranges(data: &[u8], chars_per_value: usize) -> Result<Vec<u16>, ScipError> {
    if !(2..=3).contains(&chars_per_value) {
        return Err(ScipError::BadWidth(chars_per_value));
    }
    if !data.len().is_multiple_of(chars_per_value) {
        return Err(ScipError::DataLength(data.len()));
    }
    data.chunks(chars_per_value)
        .map(|c| {
            let v = decode_value(c)?;
            u16::try_from(v).map_err(|_| ScipError::RangeOverflow(v))
        })
        .collect()
}

/// How many characters carry one range: MS/GS use 2 (max 4095), MD/GD 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    Two,
    Three,
}

impl Encoding {
    pub fn chars(self) -> usize {
        match self {
            Encoding::Two => 2,
            Encoding::Three => 3,
        }
    }

    fn letter(self) -> u8 {
        match self {
            Encoding::Two => b'S',
            Encoding::Three => b'D',
        }
    }

    /// The encoding of a GD/GS/MD/MS echo, `None` for any other reply.
    pub fn of_echo(echo: &[u8]) -> Option<Self> {
        match echo.get(..2)? {
            b"GS" | b"MS" => Some(Encoding::Two),
            b"GD" | b"MD" => Some(Encoding::Three),
            _ => None,
        }
    }
}

/// Status codes the spec defines. Most are per command, so the same two characters
/// mean different things after different commands.
pub mod status {
    /// Command accepted.
    pub const OK: [u8; 2] = *b"00";
    /// MD/MS: scan data follow.
    pub const SCAN_DATA: [u8; 2] = *b"99";
    /// GD/GS/MD/MS: starting step is not numeric.
    pub const START_NOT_NUMERIC: [u8; 2] = *b"01";
    /// GD/GS/MD/MS: end step is not numeric.
    pub const END_NOT_NUMERIC: [u8; 2] = *b"02";
    /// GD/GS/MD/MS: cluster count is not numeric.
    pub const CLUSTER_NOT_NUMERIC: [u8; 2] = *b"03";
    /// GD/GS/MD/MS: end step beyond the last step (768).
    pub const END_OUT_OF_RANGE: [u8; 2] = *b"04";
    /// GD/GS/MD/MS: end step before the starting step.
    pub const END_BEFORE_START: [u8; 2] = *b"05";
    /// MD/MS: scan interval is not numeric.
    pub const INTERVAL_NOT_NUMERIC: [u8; 2] = *b"06";
    /// MD/MS: number of scans is not numeric.
    pub const SCANS_NOT_NUMERIC: [u8; 2] = *b"07";
    /// GD/GS: the laser is off (send BM first).
    pub const LASER_OFF: [u8; 2] = *b"10";
    /// BM: laser malfunction.
    pub const LASER_MALFUNCTION: [u8; 2] = *b"01";
    /// BM: the laser is already on.
    pub const LASER_ALREADY_ON: [u8; 2] = *b"02";
    /// TM: control code is not 0, 1 or 2.
    pub const TM_INVALID_CODE: [u8; 2] = *b"01";
    /// TM0 while the adjust mode is already on.
    pub const TM_ALREADY_ON: [u8; 2] = *b"02";
    /// TM2 while the adjust mode is already off.
    pub const TM_ALREADY_OFF: [u8; 2] = *b"03";
    /// TM1 while the adjust mode is off.
    pub const TM_NOT_ADJUSTING: [u8; 2] = *b"04";
    /// SS: bit rate is not numeric.
    pub const SS_NOT_NUMERIC: [u8; 2] = *b"01";
    /// SS: bit rate not supported.
    pub const SS_INVALID_RATE: [u8; 2] = *b"02";
    /// SS: already at that bit rate.
    pub const SS_ALREADY_SET: [u8; 2] = *b"03";
    /// Known command with missing or extra parameters.
    pub const BAD_PARAMETERS: [u8; 2] = *b"0C";
    /// Undefined command. Also the answer of a sensor that is already in SCIP 2.0 mode to
    /// `SCIP2.0` (drivers such as Rock's hokuyo driver expect exactly this).
    pub const UNDEFINED_COMMAND: [u8; 2] = *b"0E";
    /// The tag is longer than 16 characters.
    pub const TAG_TOO_LONG: [u8; 2] = *b"0G";
    /// The tag has a character outside letters, digits, space and `._+@`.
    pub const TAG_INVALID: [u8; 2] = *b"0H";
}

/// Bit rates SS accepts.
pub const BIT_RATES: [u32; 7] = [19_200, 38_400, 57_600, 115_200, 250_000, 500_000, 750_000];

/// MD/MS only: how often and how long to stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Continuous {
    /// Scans skipped between two sent scans (0..=9).
    pub interval: u8,
    /// Scans to send (0..=99); 0 streams until QT.
    pub scans: u8,
}

/// GD/GS (one scan) or MD/MS (`continuous`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanRequest {
    pub encoding: Encoding,
    pub start: u16,
    pub end: u16,
    /// Adjacent steps merged into one value (their minimum); 0 and 1 both mean none.
    pub cluster: u8,
    pub continuous: Option<Continuous>,
}

impl ScanRequest {
    /// The whole measured range (44..=725), one value per step.
    pub fn full(encoding: Encoding, continuous: Option<Continuous>) -> Self {
        Self {
            encoding,
            start: FIRST_STEP,
            end: LAST_STEP,
            cluster: 1,
            continuous,
        }
    }

    /// Values one scan carries: one per cluster, the last cluster possibly partial.
    pub fn value_count(&self) -> usize {
        let span = usize::from(self.end.saturating_sub(self.start)) + 1;
        span.div_ceil(usize::from(self.cluster.max(1)))
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// `SCIP2.0`: leave SCIP 1.1. A sensor already in 2.0 mode answers
    /// [`status::UNDEFINED_COMMAND`].
    Scip20,
    /// VV: vendor, product, firmware, protocol, serial.
    Version,
    /// PP: model, range limits and step geometry.
    Parameters,
    /// II: laser, motor, bit rate, time, health.
    State,
    /// BM: laser on.
    LaserOn,
    /// QT: laser off, stops MD/MS.
    Quit,
    /// RS: laser off, defaults back, timer reset.
    Reset,
    /// TM0 adjust mode on, TM1 time request, TM2 adjust mode off.
    Time(u8),
    /// SS: change the RS-232 bit rate.
    BitRate(u32),
    Scan(ScanRequest),
}

/// One command line: the command and its optional `;tag`, echoed back in the reply.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    pub command: Command,
    pub tag: Option<String>,
}

fn tag_char_ok(c: u8) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, b' ' | b'.' | b'_' | b'+' | b'@')
}

fn check_tag(tag: &[u8]) -> Result<(), [u8; 2]> {
    if tag.len() > MAX_TAG_LEN {
        Err(status::TAG_TOO_LONG)
    } else if !tag.iter().copied().all(tag_char_ok) {
        Err(status::TAG_INVALID)
    } else {
        Ok(())
    }
}

fn push_number(out: &mut Vec<u8>, value: u32, digits: usize) {
    let max = 10u32.saturating_pow(u32::try_from(digits).unwrap_or(9)) - 1;
    out.extend_from_slice(format!("{:0digits$}", value.min(max)).as_bytes());
}

impl Request {
    pub fn new(command: Command) -> Self {
        Self { command, tag: None }
    }

    /// Adds a tag; refused when the sensor would refuse it (over 16 characters or outside
    /// letters, digits, space and `._+@`).
    pub fn with_tag(mut self, tag: &str) -> Result<Self, ScipError> {
        check_tag(tag.as_bytes()).map_err(|_| ScipError::BadTag)?;
        self.tag = Some(tag.to_owned());
        Ok(self)
    }

    /// The command line without its terminator: what the sensor echoes.
    pub fn echo(&self) -> Vec<u8> {
        let scans = match &self.command {
            Command::Scan(ScanRequest {
                continuous: Some(c),
                ..
            }) => c.scans,
            _ => 0,
        };
        self.echo_with_remaining(scans)
    }

    /// The echo of an MD/MS data reply, which shows the scans still to come in place of
    /// the number of scans asked for. Same as [`Request::echo`] for other commands.
    pub fn echo_with_remaining(&self, remaining: u8) -> Vec<u8> {
        let mut out = Vec::with_capacity(32);
        match &self.command {
            Command::Scip20 => out.extend_from_slice(b"SCIP2.0"),
            Command::Version => out.extend_from_slice(b"VV"),
            Command::Parameters => out.extend_from_slice(b"PP"),
            Command::State => out.extend_from_slice(b"II"),
            Command::LaserOn => out.extend_from_slice(b"BM"),
            Command::Quit => out.extend_from_slice(b"QT"),
            Command::Reset => out.extend_from_slice(b"RS"),
            Command::Time(code) => {
                out.extend_from_slice(b"TM");
                push_number(&mut out, u32::from(*code), 1);
            }
            Command::BitRate(rate) => {
                out.extend_from_slice(b"SS");
                push_number(&mut out, *rate, 6);
            }
            Command::Scan(s) => {
                out.push(if s.continuous.is_some() { b'M' } else { b'G' });
                out.push(s.encoding.letter());
                push_number(&mut out, u32::from(s.start), 4);
                push_number(&mut out, u32::from(s.end), 4);
                push_number(&mut out, u32::from(s.cluster), 2);
                if let Some(c) = s.continuous {
                    push_number(&mut out, u32::from(c.interval), 1);
                    push_number(&mut out, u32::from(remaining), 2);
                }
            }
        }
        if let Some(tag) = &self.tag {
            out.push(b';');
            out.extend_from_slice(tag.as_bytes());
        }
        out
    }

    /// Client side: the bytes to send.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = self.echo();
        out.push(b'\n');
        out
    }
}

/// Device side: a command line the sensor refuses. Answer it with [`Rejected::reply`].
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("SCIP command refused with status {}", String::from_utf8_lossy(.status))]
pub struct Rejected {
    /// The line as received, echoed back unchanged.
    pub echo: Vec<u8>,
    pub status: [u8; 2],
}

impl Rejected {
    pub fn reply(&self) -> Reply {
        Reply::status(self.echo.clone(), self.status)
    }
}

fn digits(bytes: &[u8]) -> Option<u32> {
    if bytes.is_empty() || !bytes.iter().all(u8::is_ascii_digit) {
        return None;
    }
    Some(
        bytes
            .iter()
            .fold(0u32, |acc, d| acc * 10 + u32::from(d - b'0')),
    )
}

fn parse_scan(code: &[u8], params: &[u8]) -> Result<ScanRequest, [u8; 2]> {
    let continuous = code[0] == b'M';
    let encoding = if code[1] == b'S' {
        Encoding::Two
    } else {
        Encoding::Three
    };
    if params.len() != if continuous { 13 } else { 10 } {
        return Err(status::BAD_PARAMETERS);
    }
    let start = digits(&params[0..4]).ok_or(status::START_NOT_NUMERIC)?;
    let end = digits(&params[4..8]).ok_or(status::END_NOT_NUMERIC)?;
    let cluster = digits(&params[8..10]).ok_or(status::CLUSTER_NOT_NUMERIC)?;
    if end > u32::from(MAX_STEP) {
        return Err(status::END_OUT_OF_RANGE);
    }
    if end < start {
        return Err(status::END_BEFORE_START);
    }
    let continuous = if continuous {
        let interval = digits(&params[10..11]).ok_or(status::INTERVAL_NOT_NUMERIC)?;
        let scans = digits(&params[11..13]).ok_or(status::SCANS_NOT_NUMERIC)?;
        // One and two digits: the casts cannot truncate.
        Some(Continuous {
            interval: interval as u8,
            scans: scans as u8,
        })
    } else {
        None
    };
    Ok(ScanRequest {
        encoding,
        // At most 768 and 99 after the checks above.
        start: start as u16,
        end: end as u16,
        cluster: cluster as u8,
        continuous,
    })
}

fn parse_body(body: &[u8]) -> Result<Command, [u8; 2]> {
    if body == b"SCIP2.0" {
        return Ok(Command::Scip20);
    }
    if body.len() < 2 {
        return Err(status::UNDEFINED_COMMAND);
    }
    let (code, params) = body.split_at(2);
    let bare = |c: Command| {
        if params.is_empty() {
            Ok(c)
        } else {
            Err(status::BAD_PARAMETERS)
        }
    };
    match code {
        b"VV" => bare(Command::Version),
        b"PP" => bare(Command::Parameters),
        b"II" => bare(Command::State),
        b"BM" => bare(Command::LaserOn),
        b"QT" => bare(Command::Quit),
        b"RS" => bare(Command::Reset),
        b"TM" => match params {
            [c @ b'0'..=b'2'] => Ok(Command::Time(c - b'0')),
            [_] => Err(status::TM_INVALID_CODE),
            _ => Err(status::BAD_PARAMETERS),
        },
        b"SS" => {
            if params.len() != 6 {
                return Err(status::BAD_PARAMETERS);
            }
            let rate = digits(params).ok_or(status::SS_NOT_NUMERIC)?;
            if BIT_RATES.contains(&rate) {
                Ok(Command::BitRate(rate))
            } else {
                Err(status::SS_INVALID_RATE)
            }
        }
        b"GD" | b"GS" | b"MD" | b"MS" => parse_scan(code, params).map(Command::Scan),
        _ => Err(status::UNDEFINED_COMMAND),
    }
}

/// Device side: parses one command line (without its terminator).
pub fn parse_command(line: &[u8]) -> Result<Request, Rejected> {
    let reject = |status| Rejected {
        echo: line.to_vec(),
        status,
    };
    let (body, tag) = match line.iter().position(|&c| c == b';') {
        Some(i) => (&line[..i], Some(&line[i + 1..])),
        None => (line, None),
    };
    if let Some(tag) = tag {
        check_tag(tag).map_err(reject)?;
    }
    let command = parse_body(body).map_err(reject)?;
    // check_tag admitted only ASCII.
    let tag = tag.map(|t| String::from_utf8_lossy(t).into_owned());
    Ok(Request { command, tag })
}

/// Device side: splits the byte stream from the host into command lines.
#[derive(Debug, Default)]
pub struct CommandParser {
    buf: Vec<u8>,
    /// Inside a line that grew too long: drop bytes up to its terminator.
    skipping: bool,
    dropped_bytes: u64,
}

impl CommandParser {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete command line, if one has arrived. Empty lines (a CR LF
    /// terminator, a leading LF some drivers send) are skipped; over-long lines are
    /// dropped without an answer and counted.
    pub fn next_request(&mut self) -> Option<Result<Request, Rejected>> {
        loop {
            let Some(end) = self.buf.iter().position(|&c| c == b'\n' || c == b'\r') else {
                if self.buf.len() > MAX_COMMAND_LINE {
                    self.dropped_bytes += self.buf.len() as u64;
                    self.buf.clear();
                    self.skipping = true;
                }
                return None;
            };
            let line: Vec<u8> = self.buf.drain(..=end).take(end).collect();
            if self.skipping || line.len() > MAX_COMMAND_LINE {
                self.skipping = false;
                self.dropped_bytes += line.len() as u64 + 1;
                continue;
            }
            if !line.is_empty() {
                return Some(parse_command(&line));
            }
        }
    }

    /// Bytes thrown away in over-long lines.
    pub fn dropped_bytes(&self) -> u64 {
        self.dropped_bytes
    }
}

/// A reply, in both directions: built by the emulator and encoded, or parsed by the
/// driver. What the body holds follows from the echo and the status.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Reply {
    /// The command line as the sensor echoed it (MD/MS data: remaining scans).
    pub echo: Vec<u8>,
    pub status: [u8; 2],
    /// Scan time (GD/GS/MD/MS data) or the answer to TM1: the sensor's 24-bit ms clock.
    pub timestamp_ms: Option<u32>,
    /// Scan data in mm, one value per cluster; values under 20 are error codes.
    pub ranges: Vec<u16>,
    /// VV/PP/II `NAME:value` lines.
    pub info: Vec<(String, String)>,
}

impl Reply {
    /// A reply with no body: acknowledgments and refusals.
    pub fn status(echo: impl Into<Vec<u8>>, status: [u8; 2]) -> Self {
        Self {
            echo: echo.into(),
            status,
            ..Self::default()
        }
    }

    /// A VV/PP/II answer.
    pub fn info(echo: impl Into<Vec<u8>>, fields: Vec<(String, String)>) -> Self {
        Self {
            echo: echo.into(),
            status: status::OK,
            info: fields,
            ..Self::default()
        }
    }

    /// The answer to TM1.
    pub fn time(echo: impl Into<Vec<u8>>, time_ms: u32) -> Self {
        Self {
            echo: echo.into(),
            status: status::OK,
            timestamp_ms: Some(time_ms),
            ..Self::default()
        }
    }

    /// A scan: status `00` after GD/GS, `99` after MD/MS.
    pub fn scan(
        echo: impl Into<Vec<u8>>,
        status: [u8; 2],
        timestamp_ms: u32,
        ranges: Vec<u16>,
    ) -> Self {
        Self {
            echo: echo.into(),
            status,
            timestamp_ms: Some(timestamp_ms),
            ranges,
            info: vec![],
        }
    }

    /// Device side: the reply's bytes, empty line included. Refused when a field would
    /// break the framing (a CR or LF inside) or data come without a scan echo.
    pub fn encode(&self) -> Result<Vec<u8>, ScipError> {
        let breaks = |b: &[u8]| b.iter().any(|&c| c == b'\n' || c == b'\r');
        if breaks(&self.echo) || breaks(&self.status) {
            return Err(ScipError::Unencodable("line break in echo or status"));
        }
        let mut out = Vec::with_capacity(64 + self.ranges.len() * 3 * 66 / 64);
        out.extend_from_slice(&self.echo);
        out.push(b'\n');
        out.extend_from_slice(&self.status);
        out.push(sum(&self.status));
        out.push(b'\n');
        if let Some(t) = self.timestamp_ms {
            let start = out.len();
            encode_value(t & 0x00FF_FFFF, 4, &mut out);
            out.push(sum(&out[start..]));
            out.push(b'\n');
        }
        if !self.ranges.is_empty() {
            let enc = Encoding::of_echo(&self.echo).ok_or(ScipError::Unencodable(
                "scan data without a GD/GS/MD/MS echo",
            ))?;
            let mut data = Vec::with_capacity(self.ranges.len() * enc.chars());
            for &r in &self.ranges {
                // A range the 2-character code cannot carry goes out as 0, an error
                // code, rather than as a wrong distance.
                let r = if enc == Encoding::Two && r > 0x0FFF {
                    0
                } else {
                    r
                };
                encode_value(u32::from(r), enc.chars(), &mut data);
            }
            for block in data.chunks(BLOCK_LEN) {
                out.extend_from_slice(block);
                out.push(sum(block));
                out.push(b'\n');
            }
        }
        for (name, value) in &self.info {
            if breaks(name.as_bytes()) || breaks(value.as_bytes()) || name.contains(':') {
                return Err(ScipError::Unencodable(
                    "info field with a line break or ':'",
                ));
            }
            let start = out.len();
            out.extend_from_slice(name.as_bytes());
            out.push(b':');
            out.extend_from_slice(value.as_bytes());
            let s = sum(&out[start..]);
            out.push(b';');
            out.push(s);
            out.push(b'\n');
        }
        out.push(b'\n');
        Ok(out)
    }

    pub fn is_ok(&self) -> bool {
        self.status == status::OK || self.status == status::SCAN_DATA
    }

    /// The value of an info field (`"DMAX"`, `"STAT"`, ...).
    pub fn field(&self, name: &str) -> Option<&str> {
        self.info
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }
}

/// What can be wrong with a reply, a coded value or a tag.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ScipError {
    #[error("character {0:#04x} outside the 6-bit code")]
    BadChar(u8),
    #[error("{0} characters per value")]
    BadWidth(usize),
    #[error("{0} data characters are not a whole number of values")]
    DataLength(usize),
    #[error("range {0} does not fit 16 bits")]
    RangeOverflow(u32),
    #[error("bad sum on reply line {0}")]
    BadSum(usize),
    #[error("reply has no status line")]
    MissingStatus,
    #[error("malformed status line")]
    BadStatus,
    #[error("malformed time stamp line")]
    BadTimestamp,
    #[error("data line {line} has {len} characters, blocks before the last have 64")]
    BlockLength { line: usize, len: usize },
    #[error("scan has {got} values, the echo asks for {expected}")]
    ValueCount { expected: usize, got: usize },
    #[error("malformed info line {0}")]
    BadInfoLine(usize),
    #[error("unexpected body line after this echo and status")]
    UnexpectedBody,
    #[error("reply line longer than {MAX_LINE} bytes")]
    LineTooLong,
    #[error("reply longer than {MAX_LINES} lines")]
    TooManyLines,
    #[error("tag longer than 16 characters or with a character the sensor refuses")]
    BadTag,
    #[error("cannot encode reply: {0}")]
    Unencodable(&'static str),
}

/// Splits a line into its content and its trailing sum, checking the sum.
fn checked(line: &[u8], index: usize) -> Result<&[u8], ScipError> {
    match line.split_last() {
        Some((&s, content)) if !content.is_empty() && sum(content) == s => Ok(content),
        _ => Err(ScipError::BadSum(index)),
    }
}

fn decode_scan_body(
    echo: &[u8],
    enc: Encoding,
    body: &[Vec<u8>],
) -> Result<(u32, Vec<u16>), ScipError> {
    let (ts_line, data_lines) = body.split_first().ok_or(ScipError::BadTimestamp)?;
    let ts = checked(ts_line, 2)?;
    if ts.len() != 4 {
        return Err(ScipError::BadTimestamp);
    }
    let timestamp = decode_value(ts)?;
    let mut data = Vec::with_capacity(data_lines.len() * BLOCK_LEN);
    for (i, line) in data_lines.iter().enumerate() {
        let block = checked(line, i + 3)?;
        let last = i + 1 == data_lines.len();
        if block.len() > BLOCK_LEN || (!last && block.len() != BLOCK_LEN) {
            return Err(ScipError::BlockLength {
                line: i + 3,
                len: block.len(),
            });
        }
        data.extend_from_slice(block);
    }
    let ranges = decode_ranges(&data, enc.chars())?;
    // The count check catches a lost data line, which the per-line sums cannot see. An
    // uneven last cluster is accepted either dropped or kept.
    if let Ok(Request {
        command: Command::Scan(s),
        ..
    }) = parse_command(echo)
    {
        let span = usize::from(s.end - s.start) + 1;
        let cluster = usize::from(s.cluster.max(1));
        if !(span / cluster..=span.div_ceil(cluster)).contains(&ranges.len()) {
            return Err(ScipError::ValueCount {
                expected: s.value_count(),
                got: ranges.len(),
            });
        }
    }
    Ok((timestamp, ranges))
}

fn decode_info_line(line: &[u8], index: usize) -> Result<(String, String), ScipError> {
    let bad = ScipError::BadInfoLine(index);
    let n = line.len();
    if n < 3 || line[n - 2] != b';' {
        return Err(bad);
    }
    let content = &line[..n - 2];
    let s = line[n - 1];
    if sum(content) != s && sum(&line[..n - 1]) != s {
        return Err(ScipError::BadSum(index));
    }
    let colon = content.iter().position(|&c| c == b':').ok_or(bad)?;
    Ok((
        String::from_utf8_lossy(&content[..colon]).into_owned(),
        String::from_utf8_lossy(&content[colon + 1..]).into_owned(),
    ))
}

/// Client side: decodes the lines of one reply (without LFs and the closing empty line).
pub fn decode_reply(lines: &[Vec<u8>]) -> Result<Reply, ScipError> {
    let (echo, rest) = lines.split_first().ok_or(ScipError::MissingStatus)?;
    let (status_line, body) = rest.split_first().ok_or(ScipError::MissingStatus)?;
    let status = match status_line.as_slice() {
        [a, b, s] if sum(&[*a, *b]) == *s => [*a, *b],
        [_, _, _] => return Err(ScipError::BadSum(1)),
        // A sensor still in SCIP 1.1 answers SCIP2.0 with one status digit, no sum;
        // "0" (switched) reads as "00".
        [c] if echo.as_slice() == b"SCIP2.0" => [b'0', *c],
        _ => return Err(ScipError::BadStatus),
    };
    let mut reply = Reply {
        echo: echo.clone(),
        status,
        ..Reply::default()
    };
    if body.is_empty() {
        return Ok(reply);
    }
    let code = echo.get(..2).unwrap_or_default();
    // Scan data follow `00` after GD/GS and `99` after MD/MS; MD/MS `00` is the ack.
    let data_status = if code.first() == Some(&b'G') {
        status::OK
    } else {
        status::SCAN_DATA
    };
    match Encoding::of_echo(echo) {
        Some(enc) if status == data_status => {
            let (t, ranges) = decode_scan_body(echo, enc, body)?;
            reply.timestamp_ms = Some(t);
            reply.ranges = ranges;
        }
        _ if code == b"TM" && status == status::OK => {
            let [line] = body else {
                return Err(ScipError::UnexpectedBody);
            };
            let t = checked(line, 2)?;
            if t.len() != 4 {
                return Err(ScipError::BadTimestamp);
            }
            reply.timestamp_ms = Some(decode_value(t)?);
        }
        _ if matches!(code, b"VV" | b"PP" | b"II") && status == status::OK => {
            reply.info = body
                .iter()
                .enumerate()
                .map(|(i, l)| decode_info_line(l, i + 2))
                .collect::<Result<_, _>>()?;
        }
        _ => return Err(ScipError::UnexpectedBody),
    }
    Ok(reply)
}

/// Client side: turns the byte stream from the sensor, in any chunking, into replies.
///
/// A reply ends at the first empty line, so a broken reply costs only itself: its error
/// is returned once the empty line arrives and the next reply parses clean. Lines and
/// replies are bounded, so garbage without line feeds cannot grow the buffer.
#[derive(Debug, Default)]
pub struct ReplyParser {
    buf: Vec<u8>,
    lines: Vec<Vec<u8>>,
    /// The reply in progress is already broken; skip to its empty line.
    error: Option<ScipError>,
    /// Inside an over-long line: drop bytes up to its LF.
    skipping: bool,
}

impl ReplyParser {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete reply, `Err` for one that arrived broken (the caller counts it),
    /// `None` until more bytes come.
    pub fn next_reply(&mut self) -> Option<Result<Reply, ScipError>> {
        let mut pos = 0;
        let result = loop {
            let Some(len) = self.buf[pos..].iter().position(|&c| c == b'\n') else {
                if self.buf.len() - pos > MAX_LINE {
                    pos = self.buf.len();
                    self.skipping = true;
                    self.error.get_or_insert(ScipError::LineTooLong);
                }
                break None;
            };
            let line = &self.buf[pos..pos + len];
            pos += len + 1;
            if self.skipping {
                self.skipping = false;
                continue;
            }
            if line.is_empty() {
                if self.lines.is_empty() && self.error.is_none() {
                    continue; // a stray LF between replies
                }
                let result = match self.error.take() {
                    Some(e) => Err(e),
                    None => decode_reply(&self.lines),
                };
                self.lines.clear();
                break Some(result);
            }
            if self.error.is_some() {
                continue;
            }
            if line.len() > MAX_LINE {
                self.error = Some(ScipError::LineTooLong);
            } else if self.lines.len() >= MAX_LINES {
                self.error = Some(ScipError::TooManyLines);
                self.lines.clear();
            } else {
                self.lines.push(line.to_vec());
            }
        };
        self.buf.drain(..pos);
        result
    }

    /// Drops everything buffered, e.g. after the driver restarts the sensor.
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

fn fields(pairs: &[(&str, &str)]) -> Vec<(String, String)> {
    pairs
        .iter()
        .map(|(n, v)| ((*n).to_owned(), (*v).to_owned()))
        .collect()
}

/// Device side: the VV answer of a URG-04LX (as a real sensor gives it).
pub fn version_info() -> Vec<(String, String)> {
    fields(&[
        ("VEND", "Hokuyo Automatic Co.,Ltd."),
        ("PROD", "SOKUIKI Sensor URG-04LX"),
        ("FIRM", "3.1.00(18/Jan./2007)"),
        ("PROT", "SCIP 2.0"),
        ("SERI", "H0614967"),
    ])
}

/// Device side: the PP answer of a URG-04LX.
pub fn parameter_info() -> Vec<(String, String)> {
    fields(&[
        ("MODL", "URG-04LX(Hokuyo Automatic Co.,Ltd.)"),
        ("DMIN", "20"),
        ("DMAX", "5600"),
        ("ARES", "1024"),
        ("AMIN", "44"),
        ("AMAX", "725"),
        ("AFRT", "384"),
        ("SCAN", "600"),
    ])
}

/// Device side: the II answer of a URG-04LX. `TIME` is the 24-bit timer in hex.
pub fn state_info(laser_on: bool, time_ms: u32) -> Vec<(String, String)> {
    let mut f = fields(&[
        ("MODL", "URG-04LX(Hokuyo Automatic Co.,Ltd.)"),
        ("LASR", if laser_on { "ON" } else { "OFF" }),
        ("SCSP", "Initial(600[rpm])<-Default setting by user"),
        (
            "MESM",
            if laser_on {
                "Measuring by Normal Mode"
            } else {
                "IDLE"
            },
        ),
        ("SBPS", "19200[bps]<-Default setting by user"),
    ]);
    f.push(("TIME".to_owned(), format!("{:06X}", time_ms & 0x00FF_FFFF)));
    f.push(("STAT".to_owned(), "Sensor works well.".to_owned()));
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestRng;

    fn enc(v: u32, n: usize) -> Vec<u8> {
        let mut out = vec![];
        encode_value(v, n, &mut out);
        out
    }

    fn parse_all(bytes: &[u8]) -> Vec<Result<Reply, ScipError>> {
        let mut p = ReplyParser::new();
        p.push(bytes);
        std::iter::from_fn(|| p.next_reply()).collect()
    }

    fn scan_request(s: &[u8]) -> ScanRequest {
        match parse_command(s).unwrap().command {
            Command::Scan(s) => s,
            c => panic!("not a scan: {c:?}"),
        }
    }

    #[test]
    fn spec_encoding_examples() {
        assert_eq!(enc(1234, 2), b"CB");
        assert_eq!(enc(5432, 3), b"1Dh");
        assert_eq!(enc(16_000_000, 4), b"m2@0");
        assert_eq!(decode_value(b"CB"), Ok(1234));
        assert_eq!(decode_value(b"1Dh"), Ok(5432));
        assert_eq!(decode_value(b"m2@0"), Ok(16_000_000));
    }

    #[test]
    fn encoding_round_trips_at_the_limits() {
        for (chars, max) in [(2, 4095u32), (3, 262_143), (4, 16_777_215)] {
            for v in [0, 1, 19, 20, 63, 64, max / 2, max] {
                assert_eq!(decode_value(&enc(v, chars)), Ok(v));
            }
            // Only the low bits travel.
            assert_eq!(decode_value(&enc(max + 1, chars)), Ok(0));
        }
        assert_eq!(decode_value(b"0/"), Err(ScipError::BadChar(b'/')));
        assert_eq!(decode_value(b"p0"), Err(ScipError::BadChar(b'p')));
        assert_eq!(decode_value(b"000000"), Err(ScipError::BadWidth(6)));
    }

    #[test]
    fn sum_matches_spec_and_real_sensor_lines() {
        assert_eq!(sum(b"00"), b'P');
        assert_eq!(sum(b"99"), b'b');
        assert_eq!(sum(b"0E"), b'e');
        // From the spec's PP example and a URG-04LX's VV/PP/II answers: the sum covers
        // the line up to, not including, the ';'.
        for line in [
            &b"VEND:Hokuyo Automatic Co.,Ltd.;["[..],
            b"PROD:SOKUIKI Sensor URG-04LX;[",
            b"FIRM:3.1.00(18/Jan./2007);`",
            b"PROT:SCIP 2.0;N",
            b"SERI:H0614967;V",
            b"MODL:URG-04LX(Hokuyo Automatic Co.,Ltd.);N",
            b"DMIN:20;4",
            b"DMAX:5600;_",
            b"ARES:1024;\\",
            b"AMIN:44;7",
            b"AMAX:725;o",
            b"AFRT:384;6",
            b"SCAN:600;e",
            b"LASR:OFF;7",
            b"SCSP:Initial(600[rpm])<-Default setting by user;A",
            b"MESM:IDLE;:",
            b"SBPS:19200[bps]<-Default setting by user;A",
            b"TIME:081615;N",
            b"STAT:Sensor works well.;8",
        ] {
            let n = line.len();
            assert_eq!(
                sum(&line[..n - 2]),
                line[n - 1],
                "{}",
                String::from_utf8_lossy(line)
            );
        }
    }

    #[test]
    fn decode_ranges_checks_width_and_length() {
        assert_eq!(decode_ranges(b"CB1Dh", 2), Err(ScipError::DataLength(5)));
        assert_eq!(decode_ranges(b"1Dh0CB", 3), Ok(vec![5432, 1234]));
        assert_eq!(decode_ranges(b"CB0C", 2), Ok(vec![1234, 19]));
        assert_eq!(decode_ranges(b"", 3), Ok(vec![]));
        assert_eq!(decode_ranges(b"CB", 1), Err(ScipError::BadWidth(1)));
        assert_eq!(
            decode_ranges(b"ooo", 3),
            Err(ScipError::RangeOverflow(262_143))
        );
    }

    #[test]
    fn geometry() {
        assert_eq!(step_angle_rad(FRONT_STEP), 0.0);
        assert!((step_angle_rad(FRONT_STEP + 256) - PI / 2.0).abs() < 1e-12);
        assert!((step_angle_rad(FIRST_STEP) + 340.0 * 2.0 * PI / 1024.0).abs() < 1e-12);
        let full = ScanRequest::full(Encoding::Three, None);
        assert_eq!(full.value_count(), 682);
        assert_eq!(ScanRequest { cluster: 3, ..full }.value_count(), 228);
        assert_eq!(ScanRequest { cluster: 0, ..full }.value_count(), 682);
    }

    #[test]
    fn commands_parse_and_encode_back() {
        for line in [
            &b"SCIP2.0"[..],
            b"VV",
            b"PP",
            b"II",
            b"BM",
            b"QT",
            b"RS;reset 1",
            b"TM0",
            b"TM1;t",
            b"TM2",
            b"SS115200",
            b"GD0044072501",
            b"GS0000076899;x_y+z@w.v",
            b"MD0044072501000",
            b"MS0100020003903;abcdefghijklmnop",
            b"VV;",
        ] {
            let req = parse_command(line).unwrap();
            assert_eq!(req.echo(), line, "{}", String::from_utf8_lossy(line));
            let mut wire = req.encode();
            assert_eq!(wire.pop(), Some(b'\n'));
            assert_eq!(wire, line);
        }
        let md = parse_command(b"MD0044072501005;scan").unwrap();
        assert_eq!(
            md.command,
            Command::Scan(ScanRequest {
                encoding: Encoding::Three,
                start: 44,
                end: 725,
                cluster: 1,
                continuous: Some(Continuous {
                    interval: 0,
                    scans: 5
                }),
            })
        );
        assert_eq!(md.tag.as_deref(), Some("scan"));
        assert_eq!(md.echo_with_remaining(4), b"MD0044072501004;scan");
    }

    #[test]
    fn client_requests_encode_as_drivers_send_them() {
        let md = Request::new(Command::Scan(ScanRequest::full(
            Encoding::Three,
            Some(Continuous {
                interval: 0,
                scans: 0,
            }),
        )));
        assert_eq!(md.encode(), b"MD0044072501000\n");
        let gs = Request::new(Command::Scan(ScanRequest::full(Encoding::Two, None)))
            .with_tag("a1")
            .unwrap();
        assert_eq!(gs.encode(), b"GS0044072501;a1\n");
        assert_eq!(Request::new(Command::Scip20).encode(), b"SCIP2.0\n");
        assert!(
            Request::new(Command::Version)
                .with_tag("seventeen chars!!")
                .is_err()
        );
        assert!(
            Request::new(Command::Version)
                .with_tag("semi;colon")
                .is_err()
        );
        // Out-of-range numbers cannot widen the fixed-width fields.
        let wide = Request::new(Command::Scan(ScanRequest {
            encoding: Encoding::Three,
            start: 10_000,
            end: 60_000,
            cluster: 200,
            continuous: None,
        }));
        assert_eq!(wide.echo(), b"GD9999999999");
    }

    #[test]
    fn command_errors_use_the_spec_status_codes() {
        let status_of = |l: &[u8]| parse_command(l).unwrap_err().status;
        assert_eq!(status_of(b"GDx044072501"), status::START_NOT_NUMERIC);
        assert_eq!(status_of(b"GD0044o72501"), status::END_NOT_NUMERIC);
        assert_eq!(status_of(b"GD00440725a1"), status::CLUSTER_NOT_NUMERIC);
        assert_eq!(status_of(b"GD0044076901"), status::END_OUT_OF_RANGE);
        assert_eq!(status_of(b"GD0400030001"), status::END_BEFORE_START);
        assert_eq!(status_of(b"MD0044072501x00"), status::INTERVAL_NOT_NUMERIC);
        assert_eq!(status_of(b"MD00440725010x0"), status::SCANS_NOT_NUMERIC);
        assert_eq!(status_of(b"GD00440725"), status::BAD_PARAMETERS);
        assert_eq!(status_of(b"MD0044072501"), status::BAD_PARAMETERS);
        assert_eq!(status_of(b"BM1"), status::BAD_PARAMETERS);
        assert_eq!(status_of(b"TM3"), status::TM_INVALID_CODE);
        assert_eq!(status_of(b"SS11520"), status::BAD_PARAMETERS);
        assert_eq!(status_of(b"SS11520a"), status::SS_NOT_NUMERIC);
        assert_eq!(status_of(b"SS009600"), status::SS_INVALID_RATE);
        assert_eq!(status_of(b"XX"), status::UNDEFINED_COMMAND);
        assert_eq!(status_of(b"X"), status::UNDEFINED_COMMAND);
        assert_eq!(status_of(b"SCIP1.1"), status::UNDEFINED_COMMAND);
        assert_eq!(status_of(b"VV;abcdefghijklmnopq"), status::TAG_TOO_LONG);
        assert_eq!(status_of(b"VV;a-b"), status::TAG_INVALID);
        let r = parse_command(b"ZZ9;t").unwrap_err();
        assert_eq!(r.reply().encode().unwrap(), b"ZZ9;t\n0Ee\n\n");
    }

    #[test]
    fn command_parser_splits_lines_in_any_chunking() {
        let stream = b"\nQT\nBM\r\nVV;1\rGD0044072501\nXX\n";
        for chunk in 1..stream.len() {
            let mut p = CommandParser::new();
            let mut got = vec![];
            for c in stream.chunks(chunk) {
                p.push(c);
                while let Some(r) = p.next_request() {
                    got.push(r.map(|r| r.echo()).map_err(|e| e.status));
                }
            }
            assert_eq!(
                got,
                vec![
                    Ok(b"QT".to_vec()),
                    Ok(b"BM".to_vec()),
                    Ok(b"VV;1".to_vec()),
                    Ok(b"GD0044072501".to_vec()),
                    Err(status::UNDEFINED_COMMAND),
                ]
            );
        }
    }

    #[test]
    fn command_parser_drops_overlong_lines() {
        let mut p = CommandParser::new();
        p.push(&[b'A'; 100]);
        assert!(p.next_request().is_none());
        p.push(&[b'B'; 100]);
        assert!(p.next_request().is_none());
        p.push(b"CCC\nBM\n");
        assert_eq!(p.next_request().unwrap().unwrap().command, Command::LaserOn);
        assert!(p.next_request().is_none());
        assert_eq!(p.dropped_bytes(), 204);
    }

    #[test]
    fn status_replies_are_byte_exact() {
        assert_eq!(
            Reply::status("QT", status::OK).encode().unwrap(),
            b"QT\n00P\n\n"
        );
        assert_eq!(
            Reply::status("SCIP2.0", status::UNDEFINED_COMMAND)
                .encode()
                .unwrap(),
            b"SCIP2.0\n0Ee\n\n"
        );
        assert_eq!(
            Reply::status("MD0044072501000", status::OK)
                .encode()
                .unwrap(),
            b"MD0044072501000\n00P\n\n"
        );
        assert_eq!(
            Reply::time("TM1", 16_000_000).encode().unwrap(),
            b"TM1\n00P\nm2@0?\n\n"
        );
    }

    #[test]
    fn info_replies_match_a_real_urg04lx() {
        let pp = Reply::info("PP", parameter_info()).encode().unwrap();
        let expected = "PP\n00P\n\
            MODL:URG-04LX(Hokuyo Automatic Co.,Ltd.);N\n\
            DMIN:20;4\nDMAX:5600;_\nARES:1024;\\\nAMIN:44;7\nAMAX:725;o\nAFRT:384;6\n\
            SCAN:600;e\n\n";
        assert_eq!(String::from_utf8(pp.clone()).unwrap(), expected);
        let vv = Reply::info("VV", version_info()).encode().unwrap();
        assert!(vv.ends_with(b"PROT:SCIP 2.0;N\nSERI:H0614967;V\n\n"));
        let ii = Reply::info("II", state_info(false, 0x081615))
            .encode()
            .unwrap();
        assert!(ii.windows(13).any(|w| w == b"TIME:081615;N"));
        assert!(ii.windows(25).any(|w| w == b"STAT:Sensor works well.;8"));

        let back = parse_all(&pp).remove(0).unwrap();
        assert_eq!(back.field("AMIN"), Some("44"));
        assert_eq!(
            back.field("MODL"),
            Some("URG-04LX(Hokuyo Automatic Co.,Ltd.)")
        );
        assert_eq!(back.info, parameter_info());
    }

    #[test]
    fn info_sum_including_the_semicolon_is_accepted() {
        let r = parse_all(b"PP\n00P\nDMIN:20;o\n\n").remove(0).unwrap();
        assert_eq!(r.field("DMIN"), Some("20"));
        assert_eq!(
            parse_all(b"PP\n00P\nDMIN:20;5\n\n")[0],
            Err(ScipError::BadSum(2))
        );
        let mut no_colon = b"PP\n00P\nDMIN20;".to_vec();
        no_colon.extend([sum(b"DMIN20"), b'\n', b'\n']);
        assert_eq!(parse_all(&no_colon)[0], Err(ScipError::BadInfoLine(2)));
    }

    fn ranges(n: usize, seed: u64) -> Vec<u16> {
        let mut rng = TestRng::new(seed);
        (0..n).map(|_| rng.below(5601) as u16).collect()
    }

    #[test]
    fn scan_replies_split_into_64_character_blocks() {
        let req = parse_command(b"GD0044072501").unwrap();
        let r = Reply::scan(req.echo(), status::OK, 0x123456, ranges(682, 1));
        let bytes = r.encode().unwrap();
        let text = String::from_utf8(bytes.clone()).unwrap();
        let lines: Vec<&str> = text.split('\n').collect();
        // echo, status, time stamp, 31 full blocks and one of 2046 - 31 * 64 = 62,
        // then the empty line (two trailing empty strings from the split).
        assert_eq!(lines.len(), 3 + 32 + 2);
        assert_eq!(lines[1], "00P");
        assert_eq!(lines[2].len(), 5);
        assert!(lines[3..34].iter().all(|l| l.len() == 65));
        assert_eq!(lines[34].len(), 63);
        assert_eq!(&lines[35..], ["", ""]);
        assert_eq!(parse_all(&bytes), vec![Ok(r)]);
    }

    #[test]
    fn data_that_fills_whole_blocks_has_no_extra_line() {
        // 64 values * 2 chars = 2 full blocks.
        let req = Request::new(Command::Scan(ScanRequest {
            encoding: Encoding::Two,
            start: 100,
            end: 163,
            cluster: 1,
            continuous: None,
        }));
        let r = Reply::scan(
            req.echo(),
            status::OK,
            7,
            ranges(64, 2).iter().map(|v| v % 4096).collect(),
        );
        let bytes = r.encode().unwrap();
        assert_eq!(bytes.iter().filter(|&&c| c == b'\n').count(), 2 + 1 + 2 + 1);
        assert_eq!(parse_all(&bytes), vec![Ok(r)]);
    }

    #[test]
    fn two_character_data_cannot_carry_more_than_4095() {
        let r = Reply::scan("GS0044004501", status::OK, 0, vec![4095, 4096]);
        let back = parse_all(&r.encode().unwrap()).remove(0).unwrap();
        assert_eq!(back.ranges, vec![4095, 0]);
    }

    #[test]
    fn md_stream_acknowledges_then_counts_down() {
        let req = parse_command(b"MD0044072501003;t").unwrap();
        let mut wire = Reply::status(req.echo(), status::OK).encode().unwrap();
        for remaining in (0..3).rev() {
            let r = Reply::scan(
                req.echo_with_remaining(remaining),
                status::SCAN_DATA,
                100,
                ranges(682, 3),
            );
            wire.extend(r.encode().unwrap());
        }
        let got: Vec<Reply> = parse_all(&wire).into_iter().map(Result::unwrap).collect();
        assert_eq!(got.len(), 4);
        assert_eq!(got[0].echo, b"MD0044072501003;t");
        assert!(got[0].ranges.is_empty() && got[0].timestamp_ms.is_none());
        assert_eq!(got[1].echo, b"MD0044072501002;t");
        assert_eq!(got[3].echo, b"MD0044072501000;t");
        assert!(
            got[1..]
                .iter()
                .all(|r| r.status == status::SCAN_DATA && r.ranges.len() == 682)
        );
    }

    #[test]
    fn reply_parser_handles_any_chunking() {
        let mut wire = Reply::status("BM", status::OK).encode().unwrap();
        let scan = Reply::scan("GD0044072501", status::OK, 99, ranges(682, 4));
        wire.extend(scan.encode().unwrap());
        wire.extend(Reply::info("VV", version_info()).encode().unwrap());
        let whole = parse_all(&wire);
        assert_eq!(whole.len(), 3);
        for chunk in [1, 2, 3, 7, 64, 65, 66, 500] {
            let mut p = ReplyParser::new();
            let mut got = vec![];
            for c in wire.chunks(chunk) {
                p.push(c);
                got.extend(std::iter::from_fn(|| p.next_reply()));
            }
            assert_eq!(got, whole, "chunk {chunk}");
        }
    }

    #[test]
    fn bad_sum_costs_one_reply_then_the_parser_resyncs() {
        let scan = Reply::scan("GD0044072501", status::OK, 99, ranges(682, 5));
        let good = scan.encode().unwrap();
        let mut bad = good.clone();
        bad[100] ^= 0x01; // inside a data block
        let mut wire = bad;
        wire.extend(&good);
        let got = parse_all(&wire);
        assert!(matches!(got[0], Err(ScipError::BadSum(_))), "{:?}", got[0]);
        assert_eq!(got[1], Ok(scan));
    }

    #[test]
    fn lost_lines_and_bad_blocks_are_caught() {
        // 682 two-character values: 21 full blocks and one of 20 characters.
        let scan = Reply::scan("GS0044072501", status::OK, 1, ranges(682, 6));
        let text = scan.encode().unwrap();
        let lines: Vec<&[u8]> = text.split(|&c| c == b'\n').collect();
        // Drop a full data block: every line sum still checks, the count does not.
        let mut lost: Vec<u8> = vec![];
        for (i, l) in lines.iter().enumerate() {
            if i == 10 || i == lines.len() - 1 {
                continue;
            }
            lost.extend_from_slice(l);
            lost.push(b'\n');
        }
        assert_eq!(
            parse_all(&lost),
            vec![Err(ScipError::ValueCount {
                expected: 682,
                got: 682 - 32
            })]
        );
        // A short block before the last.
        let block = enc(1000, 3).repeat(2);
        let mut short = b"GD0044004501\n00P\n00000\n".to_vec();
        for _ in 0..2 {
            short.extend_from_slice(&block);
            short.push(sum(&block));
            short.push(b'\n');
        }
        short.push(b'\n');
        assert_eq!(
            parse_all(&short),
            vec![Err(ScipError::BlockLength { line: 3, len: 6 })]
        );
    }

    #[test]
    fn malformed_replies_are_errors() {
        assert_eq!(parse_all(b"BM\n\n"), vec![Err(ScipError::MissingStatus)]);
        assert_eq!(parse_all(b"BM\n00Q\n\n"), vec![Err(ScipError::BadSum(1))]);
        assert_eq!(parse_all(b"BM\n0\n\n"), vec![Err(ScipError::BadStatus)]);
        assert_eq!(
            parse_all(b"BM\n00P\nxyz\n\n"),
            vec![Err(ScipError::UnexpectedBody)]
        );
        assert_eq!(parse_all(b"GD0044072501\n00P\n\n").len(), 1);
        assert_eq!(
            parse_all(b"GD0044072501\n00P\n0000\n\n"),
            vec![Err(ScipError::BadSum(2))]
        );
        assert_eq!(
            parse_all(b"TM1\n00P\n000@\n\n"),
            vec![Err(ScipError::BadTimestamp)]
        );
        // A sensor still in SCIP 1.1 acknowledges the switch with one digit.
        assert_eq!(
            parse_all(b"SCIP2.0\n0\n\n"),
            vec![Ok(Reply::status("SCIP2.0", status::OK))]
        );
        // Stray line feeds between replies are not replies.
        assert_eq!(
            parse_all(b"\n\n\nQT\n00P\n\n\n"),
            vec![Ok(Reply::status("QT", status::OK))]
        );
    }

    #[test]
    fn encode_refuses_what_would_break_framing() {
        assert!(Reply::status("B\nM", status::OK).encode().is_err());
        assert!(Reply::scan("BM", status::OK, 0, vec![1]).encode().is_err());
        let bad = vec![("NA:ME".to_owned(), "v".to_owned())];
        assert!(Reply::info("VV", bad).encode().is_err());
    }

    #[test]
    fn garbage_is_bounded_and_never_panics() {
        let mut rng = TestRng::new(42);
        let good = Reply::status("QT", status::OK).encode().unwrap();
        for round in 0..3000 {
            let mut p = ReplyParser::new();
            let n = rng.below(600);
            let mut junk = rng.bytes(n);
            if round % 2 == 0 {
                // Mostly-valid alphabet, so sums and codes get exercised.
                for b in &mut junk {
                    *b = match *b % 8 {
                        0 => b'\n',
                        _ => 0x30 + *b % 0x40,
                    };
                }
            }
            p.push(&junk);
            let mut replies = 0;
            while p.next_reply().is_some() {
                replies += 1;
                assert!(replies <= n);
            }
            assert!(p.buf.len() <= MAX_LINE && p.lines.len() <= MAX_LINES);
            // After garbage and an empty line, the next good reply comes through.
            p.push(b"\n\n");
            while p.next_reply().is_some() {}
            p.push(&good);
            assert_eq!(p.next_reply(), Some(Ok(Reply::status("QT", status::OK))));

            let mut c = CommandParser::new();
            c.push(&junk);
            while c.next_request().is_some() {}
            assert!(c.buf.len() <= MAX_COMMAND_LINE);
        }
    }

    #[test]
    fn truncated_and_bit_flipped_scans_never_pass_as_good() {
        let scan = Reply::scan("MD0044072501000", status::SCAN_DATA, 5, ranges(682, 7));
        let good = scan.encode().unwrap();
        for cut in 0..good.len() {
            let mut p = ReplyParser::new();
            p.push(&good[..cut]);
            // A prefix may end on the blank line only at the very end.
            assert!(p.next_reply().is_none(), "cut {cut}");
        }
        let mut rng = TestRng::new(9);
        for _ in 0..2000 {
            let mut bad = good.clone();
            let i = rng.below(bad.len());
            bad[i] ^= 1 << rng.below(8);
            for r in parse_all(&bad).into_iter().flatten() {
                // A flip in the echo's remaining-scans field is invisible to SCIP (the
                // echo has no sum); anything else must fail.
                assert_eq!(r.ranges, scan.ranges);
                assert_eq!(r.timestamp_ms, scan.timestamp_ms);
            }
        }
    }

    #[test]
    fn scan_request_fields() {
        let s = scan_request(b"MS0100020003903");
        assert_eq!((s.start, s.end, s.cluster), (100, 200, 3));
        assert_eq!(
            s.continuous,
            Some(Continuous {
                interval: 9,
                scans: 3
            })
        );
        assert_eq!(s.value_count(), 34);
    }
}
