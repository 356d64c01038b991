//! A frame counter drawn into an image, legible after lossy video coding:
//! the tests' videos of known content (every frame says its own number).

use image::{Rgb, RgbImage};

/// Bits drawn, as a 4 x 4 grid of black (0) and white (1) cells.
const BITS: u32 = 16;

/// A `w` x `h` image that shows `n` (modulo 2^16).
pub fn draw(n: u32, w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        let bit = (y * 4 / h) * 4 + x * 4 / w;
        if (n >> bit) & 1 == 1 {
            Rgb([235, 235, 235])
        } else {
            Rgb([20, 20, 20])
        }
    })
}

/// The number an image of [`draw`] shows: each cell's centre, thresholded.
pub fn read(img: &RgbImage) -> u32 {
    let (w, h) = img.dimensions();
    (0..BITS)
        .filter(|bit| {
            let (cx, cy) = (((bit % 4) * 2 + 1) * w / 8, ((bit / 4) * 2 + 1) * h / 8);
            img.get_pixel(cx, cy).0[1] > 128
        })
        .fold(0, |acc, bit| acc | (1 << bit))
}

#[cfg(test)]
mod tests {
    #[test]
    fn reads_what_it_draws() {
        for n in [0, 1, 5, 1234, 65535] {
            assert_eq!(super::read(&super::draw(n, 64, 48)), n);
        }
    }
}
