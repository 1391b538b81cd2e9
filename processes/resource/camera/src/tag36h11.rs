//! The tag36h11 family as printed: 10 x 10 cells, a one-cell white ring, a
//! one-cell black border and 6 x 6 data bits. The codes and the bit layout are
//! the detector crate's tables (identical to AprilRobotics' tag36h11.c: 587
//! codes, minimum Hamming distance 11), so the renderer draws exactly what the
//! detector decodes; a test decodes rendered tags to prove the layout.

use kornia_apriltag::family::{TagFamily, tag36h11::CODE_DATA};
use std::sync::OnceLock;

/// Number of ids in the family.
pub const CODES: usize = 587;
/// Cells across the printed tag (white ring included).
pub const TOTAL_CELLS: usize = 10;
/// Cells across the black border (the tag size of pose estimation).
pub const BORDER_CELLS: usize = 8;

/// Cell colours of a printed tag, row-major from the top-left as read from the
/// front: true = white.
pub type Bitmap = [[bool; TOTAL_CELLS]; TOTAL_CELLS];

struct Layout {
    bit_x: Vec<i8>,
    bit_y: Vec<i8>,
}

fn layout() -> &'static Layout {
    static L: OnceLock<Layout> = OnceLock::new();
    L.get_or_init(|| {
        let f = TagFamily::tag36_h11().expect("the built-in tag36h11 family");
        assert_eq!(
            (f.nbits, f.total_width, f.width_at_border),
            (36, TOTAL_CELLS, BORDER_CELLS)
        );
        Layout {
            bit_x: f.bit_x,
            bit_y: f.bit_y,
        }
    })
}

/// The code word of `id` (None past the family's end).
pub fn code(id: u32) -> Option<u64> {
    CODE_DATA.get(id as usize).map(|&c| c as u64)
}

/// The printed tag of `id` (as AprilRobotics' `apriltag_to_image`).
pub fn bitmap(id: u32) -> Option<Bitmap> {
    let code = code(id)?;
    let l = layout();
    let mut b = [[false; TOTAL_CELLS]; TOTAL_CELLS];
    for i in 0..TOTAL_CELLS {
        b[0][i] = true;
        b[TOTAL_CELLS - 1][i] = true;
        b[i][0] = true;
        b[i][TOTAL_CELLS - 1] = true;
    }
    let start = (TOTAL_CELLS - BORDER_CELLS) / 2;
    for i in 0..36 {
        if code & (1u64 << (35 - i)) != 0 {
            let x = l.bit_x[i] as usize + start;
            let y = l.bit_y[i] as usize + start;
            b[y][x] = true;
        }
    }
    Some(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_the_published_ones() {
        // First, second and last code of AprilRobotics' tag36h11.c.
        assert_eq!(code(0), Some(0x0000_000d_7e00_984b));
        assert_eq!(code(1), Some(0x0000_000d_da66_4ca7));
        assert_eq!(code(586), Some(0x0000_000e_8b77_2fe0));
        assert_eq!(code(587), None);
        assert_eq!(CODE_DATA.len(), CODES);
        assert!(
            crate::CameraConfig {
                tag_id: CODES as u32,
                ..Default::default()
            }
            .check()
            .is_err()
        );
    }

    #[test]
    fn bitmap_has_white_ring_black_border_and_the_code_bits() {
        let b = bitmap(0).unwrap();
        for i in 0..10 {
            assert!(b[0][i] && b[9][i] && b[i][0] && b[i][9]);
        }
        for i in 1..9 {
            assert!(!b[1][i] && !b[8][i] && !b[i][1] && !b[i][8]);
        }
        let white = b.iter().flatten().filter(|&&w| w).count();
        let ring = 36;
        assert_eq!(white - ring, code(0).unwrap().count_ones() as usize);
    }
}
