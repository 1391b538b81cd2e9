//! The three payloads measured (forkmesh's real message types, unchanged) and
//! how each one travels: in place through iceoryx2, or serialized with postcard
//! for the socket alternatives.
//!
//! Serialization: the whole struct goes on the wire, field by field in
//! declaration order, as postcard encodes it (varints for integers). `Pose` and
//! `Scan` use serde's remote derive (`PoseDef`, `ScanDef`): the definitions must
//! list every field, so a field added to the shared type is a compile error
//! here, not a silently shorter message. `Scan::ranges_mm` (682 values, beyond
//! serde's 32-element arrays) is a fixed-length tuple of u16. `Frame` (300 KB)
//! is never built on the stack: it is serialized through the mirror
//! [`FrameWire`] whose pixels borrow the frame (postcard bytes: a length and
//! the raw bytes, one memcpy) and deserialized borrowing the receive buffer,
//! then copied into the receiver's boxed `Frame`, which is what a receiver that
//! wants a `Frame` has to do.

use anyhow::{Context, Result};
use serde::de::{SeqAccess, Visitor};
use serde::ser::SerializeTuple;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use shared::clock::now_ns;
use shared::ipc::{Pub, Sub};
use shared::msg::{FRAME_HEIGHT, FRAME_WIDTH, Frame, Pose, SCAN_STEPS, Scan, scan_flags};
use shared::topics::Topic;
use std::fmt::Debug;

/// Benchmark services, in the run's own domain: one topic per direction, so
/// neither side ever reads its own messages.
pub mod topics {
    use super::*;
    pub const POSE_PING: Topic<Pose> = Topic::new("forkmesh/latency/pose/ping");
    pub const POSE_PONG: Topic<Pose> = Topic::new("forkmesh/latency/pose/pong");
    pub const SCAN_PING: Topic<Scan> = Topic::new("forkmesh/latency/scan/ping");
    pub const SCAN_PONG: Topic<Scan> = Topic::new("forkmesh/latency/scan/pong");
    pub const FRAME_PING: Topic<Frame> = Topic::new("forkmesh/latency/frame/ping");
    pub const FRAME_PONG: Topic<Frame> = Topic::new("forkmesh/latency/frame/pong");
}

/// The seq that tells an iceoryx2 peer to stop (sockets just close).
pub const STOP_SEQ: u64 = u64::MAX;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PayloadKind {
    Pose,
    Scan,
    Frame,
}

impl PayloadKind {
    pub const ALL: [PayloadKind; 3] = [PayloadKind::Pose, PayloadKind::Scan, PayloadKind::Frame];

    pub fn name(self) -> &'static str {
        match self {
            PayloadKind::Pose => "pose",
            PayloadKind::Scan => "scan",
            PayloadKind::Frame => "frame",
        }
    }

    pub fn parse(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .with_context(|| format!("unknown payload `{s}` (pose, scan, frame)"))
    }

    /// Size of the struct in shared memory.
    pub fn bytes(self) -> usize {
        match self {
            PayloadKind::Pose => size_of::<Pose>(),
            PayloadKind::Scan => size_of::<Scan>(),
            PayloadKind::Frame => size_of::<Frame>(),
        }
    }
}

/// What the measuring code needs from a payload type.
pub trait Payload:
    Debug + iceoryx2::prelude::ZeroCopySend + shared::validate::Validate + Copy + 'static
{
    const KIND: PayloadKind;
    const PING: Topic<Self>;
    const PONG: Topic<Self>;

    /// A message with realistic content (the encoded size depends on it).
    fn sample() -> Box<Self>;
    fn seq(&self) -> u64;
    fn stamp_ns(&self) -> u64;
    fn set_seq_stamp(&mut self, seq: u64, stamp_ns: u64);

    /// Publish `template` with `seq`, stamped just before the send; returns
    /// the stamp.
    fn publish(port: &Pub<Self>, template: &Self, seq: u64) -> Result<u64>;
    /// The newest sample's (seq, stamp_ns), if one arrived.
    fn take(port: &Sub<Self>) -> Result<Option<(u64, u64)>>;

    /// Append the postcard encoding of the whole struct to `out`.
    fn encode(&self, out: &mut Vec<u8>) -> Result<()>;
    /// Decode a whole struct from `bytes` into `self`.
    fn decode_into(&mut self, bytes: &[u8]) -> Result<()>;
}

fn postcard_into<T: Serialize>(value: &T, out: &mut Vec<u8>) -> Result<()> {
    let buf = std::mem::take(out);
    *out = postcard::to_extend(value, buf).context("postcard encode")?;
    Ok(())
}

/// Pose and Scan are small: forkmesh publishes them by value (`Pub::publish`
/// copies into the loaned sample, inside the measured window) and reads them
/// by value (`Sub::latest`).
macro_rules! by_value_iox {
    () => {
        fn publish(port: &Pub<Self>, template: &Self, seq: u64) -> Result<u64> {
            let mut v = *template;
            let stamp = now_ns();
            v.seq = seq;
            v.stamp_ns = stamp;
            port.publish(v)?;
            Ok(stamp)
        }

        fn take(port: &Sub<Self>) -> Result<Option<(u64, u64)>> {
            Ok(port.latest()?.map(|v| (v.seq, v.stamp_ns)))
        }

        fn seq(&self) -> u64 {
            self.seq
        }

        fn stamp_ns(&self) -> u64 {
            self.stamp_ns
        }

        fn set_seq_stamp(&mut self, seq: u64, stamp_ns: u64) {
            self.seq = seq;
            self.stamp_ns = stamp_ns;
        }
    };
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "Pose")]
struct PoseDef {
    stamp_ns: u64,
    seq: u64,
    x_m: f64,
    y_m: f64,
    theta_rad: f64,
    quality: u8,
    reflectors: u8,
    valid: bool,
    dropped_frames: u32,
}

#[derive(Serialize)]
struct PoseOut<'a>(#[serde(with = "PoseDef")] &'a Pose);

#[derive(Deserialize)]
struct PoseIn(#[serde(with = "PoseDef")] Pose);

impl Payload for Pose {
    const KIND: PayloadKind = PayloadKind::Pose;
    const PING: Topic<Self> = topics::POSE_PING;
    const PONG: Topic<Self> = topics::POSE_PONG;

    fn sample() -> Box<Self> {
        Box::new(Pose {
            stamp_ns: 0,
            seq: 0,
            x_m: 12.345,
            y_m: -3.21,
            theta_rad: 1.234,
            quality: 92,
            reflectors: 5,
            valid: true,
            dropped_frames: 3,
        })
    }

    by_value_iox!();

    fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        postcard_into(&PoseOut(self), out)
    }

    fn decode_into(&mut self, bytes: &[u8]) -> Result<()> {
        *self = postcard::from_bytes::<PoseIn>(bytes)
            .context("postcard decode pose")?
            .0;
        Ok(())
    }
}

/// `[u16; SCAN_STEPS]` as a fixed-length tuple (no length on the wire).
mod fixed_u16 {
    use super::*;

    pub fn serialize<S: Serializer>(v: &[u16; SCAN_STEPS], s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(SCAN_STEPS)?;
        for x in v {
            t.serialize_element(x)?;
        }
        t.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[u16; SCAN_STEPS], D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = [u16; SCAN_STEPS];
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "{SCAN_STEPS} u16 ranges")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut out = [0u16; SCAN_STEPS];
                for (i, slot) in out.iter_mut().enumerate() {
                    *slot = seq
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(out)
            }
        }
        d.deserialize_tuple(SCAN_STEPS, V)
    }
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "Scan")]
struct ScanDef {
    stamp_ns: u64,
    seq: u64,
    sensor_time_ms: u32,
    first_step: u16,
    count: u16,
    angle_min_rad: f32,
    angle_step_rad: f32,
    #[serde(with = "fixed_u16")]
    ranges_mm: [u16; SCAN_STEPS],
    status: u16,
    flags: u16,
    dropped_lines: u32,
}

#[derive(Serialize)]
struct ScanOut<'a>(#[serde(with = "ScanDef")] &'a Scan);

#[derive(Deserialize)]
struct ScanIn(#[serde(with = "ScanDef")] Scan);

impl Payload for Scan {
    const KIND: PayloadKind = PayloadKind::Scan;
    const PING: Topic<Self> = topics::SCAN_PING;
    const PONG: Topic<Self> = topics::SCAN_PONG;

    /// A rectangular room seen from inside: ranges of 0.5 to 4 m, a few error
    /// codes, as the URG-04LX reports them.
    fn sample() -> Box<Self> {
        let mut s = Box::new(Scan::zeroed());
        s.first_step = 44;
        s.count = SCAN_STEPS as u16;
        s.angle_step_rad = std::f32::consts::TAU / 1024.0;
        s.angle_min_rad = (44.0 - 384.0) * s.angle_step_rad;
        s.status = (u16::from(b'9') << 8) | u16::from(b'9');
        s.flags = scan_flags::VALID;
        for (i, r) in s.ranges_mm.iter_mut().enumerate() {
            let a = s.angle_min_rad + s.angle_step_rad * i as f32;
            let (c, sn) = (a.cos().abs().max(1e-3), a.sin().abs().max(1e-3));
            let d = (2.5 / c).min(1.8 / sn).min(4.0);
            *r = if i % 97 == 13 { 7 } else { (d * 1000.0) as u16 };
        }
        s
    }

    by_value_iox!();

    fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        postcard_into(&ScanOut(self), out)
    }

    fn decode_into(&mut self, bytes: &[u8]) -> Result<()> {
        *self = postcard::from_bytes::<ScanIn>(bytes)
            .context("postcard decode scan")?
            .0;
        Ok(())
    }
}

/// The frame's mirror on the wire: same fields, same order, pixels borrowed.
#[derive(Serialize, Deserialize)]
struct FrameWire<'a> {
    stamp_ns: u64,
    seq: u64,
    width: u32,
    height: u32,
    #[serde(serialize_with = "as_bytes")]
    pixels: &'a [u8],
}

fn as_bytes<S: Serializer>(b: &&[u8], s: S) -> Result<S::Ok, S::Error> {
    s.serialize_bytes(b)
}

/// A zeroed frame on the heap, never on the stack.
pub fn boxed_frame() -> Box<Frame> {
    let b = Box::<Frame>::new_zeroed();
    // SAFETY: Frame holds only integers and an integer array, for which all
    // zero bytes are a valid value.
    unsafe { b.assume_init() }
}

impl Payload for Frame {
    const KIND: PayloadKind = PayloadKind::Frame;
    const PING: Topic<Self> = topics::FRAME_PING;
    const PONG: Topic<Self> = topics::FRAME_PONG;

    /// A grey gradient with a bright square (the content does not change the
    /// encoded size: pixels are raw bytes).
    fn sample() -> Box<Self> {
        let mut f = boxed_frame();
        f.width = FRAME_WIDTH as u32;
        f.height = FRAME_HEIGHT as u32;
        for (i, p) in f.pixels.iter_mut().enumerate() {
            let (x, y) = (i % FRAME_WIDTH, i / FRAME_WIDTH);
            *p = if (200..260).contains(&x) && (150..210).contains(&y) {
                250
            } else {
                ((x + y) / 5) as u8
            };
        }
        f
    }

    fn seq(&self) -> u64 {
        self.seq
    }

    fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }

    fn set_seq_stamp(&mut self, seq: u64, stamp_ns: u64) {
        self.seq = seq;
        self.stamp_ns = stamp_ns;
    }

    /// Written in place in the loaned sample, the way the simulator publishes
    /// frames. The loan and its placement default (zeroing 300 KB) come before
    /// the stamp: they stand for the producer writing its image, not for the
    /// transport.
    fn publish(port: &Pub<Self>, _template: &Self, seq: u64) -> Result<u64> {
        let mut stamp = 0;
        port.publish_in_place(|f| {
            f.seq = seq;
            f.width = FRAME_WIDTH as u32;
            f.height = FRAME_HEIGHT as u32;
            stamp = now_ns();
            f.stamp_ns = stamp;
        })?;
        Ok(stamp)
    }

    /// Read in place: the receiver has the whole frame in shared memory.
    fn take(port: &Sub<Self>) -> Result<Option<(u64, u64)>> {
        Ok(port.with_latest(|f| (f.seq, f.stamp_ns))?)
    }

    fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        let wire = FrameWire {
            stamp_ns: self.stamp_ns,
            seq: self.seq,
            width: self.width,
            height: self.height,
            pixels: &self.pixels,
        };
        postcard_into(&wire, out)
    }

    fn decode_into(&mut self, bytes: &[u8]) -> Result<()> {
        let w: FrameWire = postcard::from_bytes(bytes).context("postcard decode frame")?;
        anyhow::ensure!(
            w.pixels.len() == self.pixels.len(),
            "frame of {} pixels, expected {}",
            w.pixels.len(),
            self.pixels.len()
        );
        self.stamp_ns = w.stamp_ns;
        self.seq = w.seq;
        self.width = w.width;
        self.height = w.height;
        self.pixels.copy_from_slice(w.pixels);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip<P: Payload + PartialEq>(blank: Box<P>) -> usize {
        let mut msg = P::sample();
        msg.set_seq_stamp(42, 1_234_567_890);
        let mut buf = Vec::new();
        msg.encode(&mut buf).unwrap();
        let mut back = blank;
        back.decode_into(&buf).unwrap();
        assert_eq!(*back, *msg);
        buf.len()
    }

    #[test]
    fn pose_and_scan_survive_postcard_whole() {
        let n = round_trip::<Pose>(Box::default());
        assert!(n > 20 && n < size_of::<Pose>() + 8, "{n}");
        let n = round_trip::<Scan>(Box::new(Scan::zeroed()));
        // Ranges of 0.5..4 m are two varint bytes each.
        assert!(n > 2 * SCAN_STEPS && n < 3 * SCAN_STEPS, "{n}");
    }

    #[test]
    fn frame_survives_postcard_whole() {
        let mut msg = Frame::sample();
        msg.set_seq_stamp(7, 99);
        let mut buf = Vec::new();
        msg.encode(&mut buf).unwrap();
        assert!(
            buf.len() > FRAME_WIDTH * FRAME_HEIGHT && buf.len() < FRAME_WIDTH * FRAME_HEIGHT + 32
        );
        let mut back = boxed_frame();
        back.decode_into(&buf).unwrap();
        assert_eq!(
            (back.seq, back.stamp_ns, back.width, back.height),
            (7, 99, 640, 480)
        );
        assert!(back.pixels[..] == msg.pixels[..]);
    }

    #[test]
    fn a_short_frame_is_refused() {
        let mut buf = Vec::new();
        postcard_into(
            &FrameWire {
                stamp_ns: 1,
                seq: 2,
                width: 3,
                height: 4,
                pixels: &[1, 2, 3],
            },
            &mut buf,
        )
        .unwrap();
        assert!(boxed_frame().decode_into(&buf).is_err());
        assert!(Pose::default().decode_into(&[1, 2]).is_err());
    }
}
