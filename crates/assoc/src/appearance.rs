//! A person's appearance in one view: colour histograms of three horizontal
//! stripes of its box (docs/METHOD.md §9.2), and how far two of them are.
//!
//! The stripes are the head (hair, skin), the torso and the legs; each is a
//! histogram over hue and brightness, the classical re-identification
//! feature (HSV histograms on horizontal stripes). They replaced the two
//! stripes' median RGB because a median cannot tell a patterned top from a
//! plain one or dark trousers from dark jeans: telling a box's person from the
//! neighbours of the step before (within 1.5 box heights), the median colours
//! were right 55.1 % of the time and these histograms 87.0 % (full-body
//! detector boxes of two scenes, `tools/appearance_study.py`, BENCHMARKS "A
//! stronger appearance"). The pixels are read in `mvassoc_pipeline::appearance`; this
//! crate only compares.

use serde::{Deserialize, Serialize};

/// Hue sectors of a saturated colour.
pub const HUES: usize = 8;
/// Brightness levels of a saturated colour.
pub const LEVELS: usize = 3;
/// Brightness levels of an unsaturated one (black to white).
pub const GREYS: usize = 4;
/// Bins of one stripe's histogram.
pub const BINS: usize = HUES * LEVELS + GREYS;
/// Head, torso, legs.
pub const STRIPES: usize = 3;

/// Below this saturation, or this brightness, a colour counts as a grey:
/// the hue of a dark or washed-out pixel is noise.
const MIN_SATURATION: f32 = 0.25;
const MIN_BRIGHTNESS: f32 = 0.15;

/// A box's stripes' histograms, each summing to 1.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Colours {
    /// Head, torso, legs; bin [`bin`] of a pixel.
    pub stripes: [[f32; BINS]; STRIPES],
}

/// The histogram bin of an sRGB pixel: hue sector and brightness level when
/// saturated, else a grey level. Hand-written: the HSV formula is three lines
/// and no crate here converts colours.
pub fn bin(rgb: [u8; 3]) -> usize {
    let [r, g, b] = rgb.map(|v| v as f32 / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let sat = if max > 0.0 { (max - min) / max } else { 0.0 };
    if sat < MIN_SATURATION || max < MIN_BRIGHTNESS {
        return HUES * LEVELS + ((max * GREYS as f32) as usize).min(GREYS - 1);
    }
    let d = max - min;
    // Hue in sixths of a turn, 0..6.
    let h = if max == r {
        ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        (b - r) / d + 2.0
    } else {
        (r - g) / d + 4.0
    };
    let sector = ((h / 6.0 * HUES as f32) as usize).min(HUES - 1);
    sector * LEVELS + ((max * LEVELS as f32) as usize).min(LEVELS - 1)
}

impl Colours {
    /// The stripes' histograms from their pixels' bins (`None` when a stripe has none).
    pub fn from_bins(stripes: [&[usize]; STRIPES]) -> Option<Self> {
        let mut out = Self { stripes: [[0.0; BINS]; STRIPES] };
        for (h, bins) in out.stripes.iter_mut().zip(stripes) {
            if bins.is_empty() {
                return None;
            }
            for &k in bins {
                h[k] += 1.0;
            }
            let n = bins.len() as f32;
            h.iter_mut().for_each(|v| *v /= n);
        }
        Some(out)
    }

    /// The mean over the stripes of the Hellinger distance of their
    /// histograms: 0 for equal ones, 1 for ones with no bin in common.
    pub fn distance(&self, other: &Self) -> f64 {
        let mut sum = 0.0;
        for (a, b) in self.stripes.iter().zip(&other.stripes) {
            let bc: f64 = a.iter().zip(b).map(|(x, y)| ((x * y) as f64).sqrt()).sum();
            sum += (1.0 - bc).max(0.0).sqrt();
        }
        sum / STRIPES as f64
    }

    /// `self` moved a fraction `w` of the way to `other` (each stripe still sums to 1).
    pub fn blend(&mut self, other: &Self, w: f32) {
        for (a, b) in self.stripes.iter_mut().zip(&other.stripes) {
            for (x, y) in a.iter_mut().zip(b) {
                *x += w * (y - *x);
            }
        }
    }

    /// A box of one flat colour in every stripe (tests, scripted scenes).
    pub fn flat(rgb: [u8; 3]) -> Self {
        let k = bin(rgb);
        Self::from_bins([&[k], &[k], &[k]]).expect("one pixel per stripe")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_by_hand() {
        // Pure red, green, blue at full brightness: sectors 0, 8/3 → 2, 16/3 → 5; top level.
        assert_eq!(bin([255, 0, 0]), 2);
        assert_eq!(bin([0, 255, 0]), 2 * LEVELS + 2);
        assert_eq!(bin([0, 0, 255]), 5 * LEVELS + 2);
        // A dark red (brightness 0.3, saturated): sector 0, level 0.
        assert_eq!(bin([77, 10, 10]), 0);
        // Magenta wraps to the last sectors, not the first: hue 5/6 → sector 6.
        assert_eq!(bin([255, 0, 255]), 6 * LEVELS + 2);
        // Greys: black, a mid grey, white; and a nearly black red counts as black.
        assert_eq!(bin([0, 0, 0]), HUES * LEVELS);
        assert_eq!(bin([128, 128, 128]), HUES * LEVELS + 2);
        assert_eq!(bin([255, 255, 255]), HUES * LEVELS + 3);
        assert_eq!(bin([30, 0, 0]), HUES * LEVELS);
    }

    #[test]
    fn distances_and_blends() {
        let red = Colours::flat([200, 20, 20]);
        let blue = Colours::flat([20, 20, 200]);
        assert_eq!(red.distance(&red), 0.0);
        assert!((red.distance(&blue) - 1.0).abs() < 1e-12, "no common bin");
        // Half red, half blue in every stripe: Bhattacharyya coefficient sqrt(1/2).
        let mut mix = red;
        mix.blend(&blue, 0.5);
        let want = (1.0 - 0.5f64.sqrt()).sqrt();
        assert!((mix.distance(&red) - want).abs() < 1e-6, "{}", mix.distance(&red));
        assert!(mix.stripes.iter().all(|h| (h.iter().sum::<f32>() - 1.0).abs() < 1e-6));
        // One stripe different of three: a third of the distance.
        let mut legs_blue = red;
        legs_blue.stripes[2] = blue.stripes[2];
        assert!((red.distance(&legs_blue) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(Colours::from_bins([&[1], &[], &[2]]), None);
    }
}
