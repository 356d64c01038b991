//! What a camera pair needs before matching: both cameras at working
//! resolution, the paper's homography for the plane Z = h (docs/METHOD.md §1.2), and
//! the overlap masks (docs/METHOD.md §1.3).

use anyhow::{Context, Result};
use mvassoc_datasets::{CameraIndex, Dataset, DatasetDescription};
use mvassoc_geometry::{paper_homography, Camera, Homography, ImageSize, Pixel};
use mvassoc_correspondence::Mask;
use rayon::prelude::*;
use std::sync::OnceLock;

/// A camera pair (a, b) at working resolution.
#[derive(Clone, Debug)]
pub struct PairGeometry {
    pub a: CameraIndex,
    pub b: CameraIndex,
    pub cam_a: Camera,
    pub cam_b: Camera,
    /// Maps pixels of a to b for the plane Z = h (RANSAC fit on the grid).
    pub h_ab: Homography,
    pub h_ba: Homography,
    /// The overlap masks of a and b, computed on first use ([`Self::masks`]):
    /// only matching needs them, and they are most of a pair's set-up time
    /// (two back-projections per working pixel).
    masks: OnceLock<(Mask, Mask)>,
    /// Plane height in world units.
    pub plane_height: f64,
}

impl PairGeometry {
    pub fn new(ds: &Dataset, a: CameraIndex, b: CameraIndex, size: ImageSize, plane_height_cm: f64) -> Result<Self> {
        Self::of_calibration(&ds.description, ds.camera(a)?, ds.camera(b)?, a, b, size, plane_height_cm)
    }

    /// [`Self::new`] from a calibration alone (the live service has no
    /// dataset): cameras `cam_a`, `cam_b` at native resolution.
    pub fn of_calibration(
        desc: &DatasetDescription,
        cam_a: &Camera,
        cam_b: &Camera,
        a: CameraIndex,
        b: CameraIndex,
        size: ImageSize,
        plane_height_cm: f64,
    ) -> Result<Self> {
        let (cam_a, cam_b) = (cam_a.scaled_to(size), cam_b.scaled_to(size));
        let h = desc.cm(plane_height_cm);
        let fit = paper_homography(&cam_a, &cam_b, &desc.grid_points(), h, 10.0)
            .with_context(|| format!("pair ({},{})", a.one_based(), b.one_based()))?;
        let h_ab = fit.homography;
        let h_ba = h_ab.inverse().context("the pair's homography is not invertible")?;
        Ok(Self { a, b, cam_a, cam_b, h_ab, h_ba, masks: OnceLock::new(), plane_height: h })
    }

    /// A pair from its parts (a matching job's): both cameras at working
    /// resolution, the paper's homography a → b for the plane, its height.
    pub fn from_parts(a: CameraIndex, b: CameraIndex, cam_a: Camera, cam_b: Camera, h_ab: Homography, plane_height: f64) -> Result<Self> {
        let h_ba = h_ab.inverse().context("the pair's homography is not invertible")?;
        Ok(Self { a, b, cam_a, cam_b, h_ab, h_ba, masks: OnceLock::new(), plane_height })
    }

    /// The overlap masks of views a and b (docs/METHOD.md §1.3), computed once.
    pub fn masks(&self) -> (&Mask, &Mask) {
        let (a, b) = self.masks.get_or_init(|| {
            (
                overlap_mask(&self.cam_a, &self.cam_b, &self.h_ab, self.plane_height),
                overlap_mask(&self.cam_b, &self.cam_a, &self.h_ba, self.plane_height),
            )
        });
        (a, b)
    }

    /// 1-based pair as the user writes it.
    pub fn label(&self) -> String {
        format!("{},{}", self.a.one_based(), self.b.one_based())
    }
}

/// docs/METHOD.md §1.3: pixels p of view `from` whose image `H p` lies inside view
/// `to`. A homography alone cannot tell a plane point in front of the second
/// camera from one behind it (both land at finite pixels), so a pixel also
/// needs its ray to meet the plane in front of `from` and the plane point to
/// be in front of `to`. With lens distortion the mask is over the pixels of
/// the images as given (the matcher's), `h` maps ideal pixels (docs/METHOD.md §0.1).
pub fn overlap_mask(from: &Camera, to: &Camera, h: &Homography, plane_height: f64) -> Mask {
    let (w, hgt) = (from.size.width, from.size.height);
    let data: Vec<bool> = (0..hgt)
        .into_par_iter()
        .flat_map_iter(|y| {
            (0..w).map(move |x| {
                // The pixel as given, its ideal pixel (what H maps), and H's
                // image back in b's image as given.
                let p = from.undistort_pixel(&Pixel::new(x as f64, y as f64));
                let Some(world) = from.back_project_ideal_to_plane(&p, plane_height) else { return false };
                if to.depth(&world) <= 0.0 {
                    return false;
                }
                h.apply(&p).and_then(|q| to.distort_pixel(&q)).is_some_and(|q| to.size.contains(&q))
            })
        })
        .collect();
    Mask { width: w, height: hgt, data }
}

/// Fraction of `true` pixels.
pub fn coverage(m: &Mask) -> f64 {
    m.data.iter().filter(|&&v| v).count() as f64 / m.data.len().max(1) as f64
}
