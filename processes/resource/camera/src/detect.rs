//! Tag36h11 detection with kornia-apriltag (pure Rust): quads, decoded ids and
//! the four outer corners of each tag's black border, in the order top-left,
//! top-right, bottom-right, bottom-left as the tag is read upright. The
//! detector's corners seed the sub-pixel edge fit (crate::edges); the pose never
//! rests on them alone.

use kornia_apriltag::family::TagFamilyKind;
use kornia_apriltag::{AprilTagDecoder, DecodeTagsConfig};
use kornia_image::{Image, ImageSize};
use nalgebra::Vector2;

#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    #[error("frame is {got_w}x{got_h}, the detector was built for {want_w}x{want_h}")]
    Size {
        got_w: usize,
        got_h: usize,
        want_w: usize,
        want_h: usize,
    },
    #[error("apriltag: {0}")]
    AprilTag(String),
}

/// A decoded tag.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagDetection {
    pub id: u32,
    pub hamming: u8,
    pub decision_margin: f32,
    /// Top-left, top-right, bottom-right, bottom-left (pixels, centres at integers).
    pub corners: [Vector2<f64>; 4],
}

/// A tag36h11 detector for frames of one size; keeps its buffers between frames.
/// It searches quads at half resolution first (kornia misses large tags at full
/// resolution) and at full resolution when the wanted id is not found (small,
/// far tags); the corners are refined at full resolution anyway.
pub struct TagDetector {
    coarse: AprilTagDecoder,
    fine: AprilTagDecoder,
    image: Image<u8, 1>,
    width: usize,
    height: usize,
}

fn decoder(width: usize, height: usize, decimate: usize) -> Result<AprilTagDecoder, DetectError> {
    let err = |e: &dyn std::fmt::Display| DetectError::AprilTag(e.to_string());
    let mut config = DecodeTagsConfig::new(vec![TagFamilyKind::Tag36H11]).map_err(|e| err(&e))?;
    config.downscale_factor = decimate;
    config.min_tag_width = (8 / decimate).max(3);
    AprilTagDecoder::new(config, ImageSize { width, height }).map_err(|e| err(&e))
}

impl TagDetector {
    pub fn new(width: usize, height: usize) -> Result<Self, DetectError> {
        let image = Image::from_size_val(ImageSize { width, height }, 0u8)
            .map_err(|e| DetectError::AprilTag(e.to_string()))?;
        Ok(Self {
            coarse: decoder(width, height, 2)?,
            fine: decoder(width, height, 1)?,
            image,
            width,
            height,
        })
    }

    /// The tags in a frame: the half-resolution search, and the full-resolution
    /// one too when `want` is not among them.
    pub fn detect_for(
        &mut self,
        pixels: &[u8],
        width: usize,
        height: usize,
        want: u32,
    ) -> Result<Vec<TagDetection>, DetectError> {
        let mut found = self.detect(pixels, width, height)?;
        if !found.iter().any(|d| d.id == want) {
            let fine = decode(&mut self.fine, &self.image)?;
            for d in fine {
                // Keep the coarse detections; add what only the fine search saw.
                if !found
                    .iter()
                    .any(|f| f.id == d.id && (f.corners[0] - d.corners[0]).norm() < 5.0)
                {
                    found.push(d);
                }
            }
        }
        Ok(found)
    }

    /// Every tag36h11 tag in a grey frame (row-major, `width * height` bytes).
    pub fn detect(
        &mut self,
        pixels: &[u8],
        width: usize,
        height: usize,
    ) -> Result<Vec<TagDetection>, DetectError> {
        if width != self.width || height != self.height || pixels.len() < width * height {
            return Err(DetectError::Size {
                got_w: width,
                got_h: height,
                want_w: self.width,
                want_h: self.height,
            });
        }
        self.image
            .as_slice_mut()
            .copy_from_slice(&pixels[..width * height]);
        decode(&mut self.coarse, &self.image)
    }
}

fn decode(
    decoder: &mut AprilTagDecoder,
    image: &Image<u8, 1>,
) -> Result<Vec<TagDetection>, DetectError> {
    let found = decoder
        .decode(image)
        .map_err(|e| DetectError::AprilTag(e.to_string()))?;
    decoder.clear();
    Ok(found
        .into_iter()
        .map(|d| {
            // kornia orders [TR, BR, BL, TL] (its object points (s,-s), (s,s),
            // (-s,s), (-s,-s) with y down); ours start at the top-left.
            let c = |i: usize| {
                Vector2::new(
                    f64::from(d.quad.corners[i].x),
                    f64::from(d.quad.corners[i].y),
                )
            };
            TagDetection {
                id: u32::from(d.id),
                hamming: d.hamming,
                decision_margin: d.decision_margin,
                corners: [c(3), c(0), c(1), c(2)],
            }
        })
        .collect())
}
