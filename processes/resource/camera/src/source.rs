//! Where frames come from: the simulator's sim/frame topic (read in place in
//! shared memory) or a V4L2 webcam (feature `v4l2`). The process cannot tell
//! the difference: both hand it a grey 640 x 480 view with its capture stamp.

use crate::config::{CameraConfig, Source};
use anyhow::Result;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use shared::ipc::{Mesh, Sub};
use shared::msg::Frame;
use shared::topics;

/// One grey frame, borrowed for the length of a callback.
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    /// CLOCK_MONOTONIC when the frame was captured.
    pub stamp_ns: u64,
    pub seq: u64,
    pub width: usize,
    pub height: usize,
    /// Row-major, `width * height` bytes.
    pub pixels: &'a [u8],
}

/// The source that vehicle.toml's `camera.source` names.
pub fn open(cam: &CameraConfig, mesh: &Mesh) -> Result<Box<dyn FrameSource>> {
    Ok(match cam.source {
        Source::Sim => Box::new(SimFrames::open(mesh)?),
        #[cfg(feature = "v4l2")]
        Source::V4l2 => Box::new(V4l2Frames::open(&cam.device, cam.width_px, cam.height_px)?),
        #[cfg(not(feature = "v4l2"))]
        Source::V4l2 => {
            anyhow::bail!("camera.source = \"v4l2\" needs a build with the `v4l2` feature")
        }
    })
}

pub trait FrameSource {
    /// Call `f` with the newest frame since the last call, if there is one.
    fn poll(&self, f: &mut dyn FnMut(FrameView<'_>)) -> Result<bool>;

    /// A listener that fires when a frame arrives (else the process polls).
    fn listener(&self) -> Option<&Listener<ipc::Service>> {
        None
    }

    /// Consume pending wake-ups of the listener.
    fn drain(&self) {}
}

/// The simulator's frames: zero-copy from sim/frame.
pub struct SimFrames {
    sub: Sub<Frame>,
}

impl SimFrames {
    pub fn open(mesh: &Mesh) -> Result<Self> {
        Ok(Self {
            sub: mesh.subscriber(topics::SIM_FRAME)?,
        })
    }
}

impl FrameSource for SimFrames {
    fn poll(&self, f: &mut dyn FnMut(FrameView<'_>)) -> Result<bool> {
        let seen = self.sub.with_latest(|frame: &Frame| {
            let (w, h) = (frame.width as usize, frame.height as usize);
            let pixels = &frame.pixels[..(w * h).min(frame.pixels.len())];
            f(FrameView {
                stamp_ns: frame.stamp_ns,
                seq: frame.seq,
                width: w,
                height: h,
                pixels,
            });
        })?;
        Ok(seen.is_some())
    }

    fn listener(&self) -> Option<&Listener<ipc::Service>> {
        Some(self.sub.listener())
    }

    fn drain(&self) {
        self.sub.drain_events();
    }
}

#[cfg(feature = "v4l2")]
pub use webcam::V4l2Frames;

#[cfg(feature = "v4l2")]
mod webcam {
    //! A UVC webcam through V4L2 (linuxvideo: ioctls in pure Rust, no libv4l).
    //! A capture thread keeps the newest frame's luma plane; `poll` takes it.
    //! The stamp is taken when the buffer is dequeued (the driver's own
    //! timestamp is not used: its clock is not guaranteed to be MONOTONIC).

    use super::{FrameSource, FrameView};
    use anyhow::{Context, Result, bail};
    use linuxvideo::format::{PixFormat, PixelFormat};
    use linuxvideo::{BufType, Device};
    use std::path::Path;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Mutex};

    struct Latest {
        stamp_ns: u64,
        seq: u64,
        fresh: bool,
        pixels: Vec<u8>,
    }

    pub struct V4l2Frames {
        latest: Arc<Mutex<Latest>>,
        stop: Arc<AtomicBool>,
        width: usize,
        height: usize,
        thread: Option<std::thread::JoinHandle<()>>,
        taken: Mutex<Vec<u8>>,
    }

    impl V4l2Frames {
        /// Open `path` at `width` x `height` (YUYV or GREY) and start capturing.
        pub fn open(path: &Path, width: u32, height: u32) -> Result<Self> {
            let device = Device::open(path).with_context(|| format!("open {}", path.display()))?;
            let formats: Vec<PixelFormat> = device
                .formats(BufType::VIDEO_CAPTURE)
                .filter_map(|f| f.ok().map(|f| f.pixel_format()))
                .collect();
            let grey = PixelFormat::from_fourcc(*b"GREY");
            let format = if formats.contains(&grey) {
                grey
            } else if formats.contains(&PixelFormat::YUYV) {
                PixelFormat::YUYV
            } else {
                bail!(
                    "{}: neither GREY nor YUYV among {formats:?}",
                    path.display()
                );
            };
            let capture = device.video_capture(PixFormat::new(width, height, format))?;
            let got = capture.format();
            if (got.width(), got.height()) != (width, height) {
                bail!(
                    "{}: asked {width}x{height}, the device gives {}x{}",
                    path.display(),
                    got.width(),
                    got.height()
                );
            }
            let stride = got.bytes_per_line() as usize;
            let (w, h) = (width as usize, height as usize);
            let step = if format == PixelFormat::YUYV { 2 } else { 1 };
            let mut stream = capture.into_stream()?;
            let latest = Arc::new(Mutex::new(Latest {
                stamp_ns: 0,
                seq: 0,
                fresh: false,
                pixels: vec![0; w * h],
            }));
            let stop = Arc::new(AtomicBool::new(false));
            let (l, s) = (latest.clone(), stop.clone());
            let thread = std::thread::Builder::new()
                .name("v4l2".into())
                .spawn(move || {
                    let mut seq = 0;
                    while !s.load(Ordering::Relaxed) {
                        let r = stream.dequeue(|buf| {
                            let stamp = shared::clock::now_ns();
                            let data = buf.raw_buffer();
                            if buf.is_error() || data.len() < stride * (h - 1) + w * step {
                                return Ok(());
                            }
                            seq += 1;
                            let mut latest = l.lock().unwrap_or_else(|p| p.into_inner());
                            for y in 0..h {
                                let row = &data[y * stride..];
                                for x in 0..w {
                                    latest.pixels[y * w + x] = row[x * step];
                                }
                            }
                            latest.stamp_ns = stamp;
                            latest.seq = seq;
                            latest.fresh = true;
                            Ok(())
                        });
                        if let Err(e) = r {
                            tracing::warn!("v4l2: {e}");
                            std::thread::sleep(std::time::Duration::from_millis(100));
                        }
                    }
                })?;
            Ok(Self {
                latest,
                stop,
                width: w,
                height: h,
                thread: Some(thread),
                taken: Mutex::new(vec![0; w * h]),
            })
        }
    }

    impl FrameSource for V4l2Frames {
        fn poll(&self, f: &mut dyn FnMut(FrameView<'_>)) -> Result<bool> {
            let mut taken = self.taken.lock().unwrap_or_else(|p| p.into_inner());
            let (stamp_ns, seq) = {
                let mut l = self.latest.lock().unwrap_or_else(|p| p.into_inner());
                if !l.fresh {
                    return Ok(false);
                }
                l.fresh = false;
                std::mem::swap(&mut l.pixels, &mut *taken);
                (l.stamp_ns, l.seq)
            };
            f(FrameView {
                stamp_ns,
                seq,
                width: self.width,
                height: self.height,
                pixels: &taken,
            });
            Ok(true)
        }
    }

    impl Drop for V4l2Frames {
        fn drop(&mut self) {
            self.stop.store(true, Ordering::Relaxed);
            // The thread ends after its next frame (dequeue blocks until one).
            if let Some(t) = self.thread.take() {
                drop(t);
            }
        }
    }
}
