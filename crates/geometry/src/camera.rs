use crate::distortion::Distortion;
use crate::types::{ImageSize, Pixel, Resize, WorldPoint};
use crate::GeometryError;
use nalgebra::{Matrix2, Matrix3, Point2, Rotation3, Vector3};
use std::fmt;

/// Rodrigues' formula: the rotation matrix of a rotation vector (axis times
/// angle in radians), as OpenCV's `cv::Rodrigues`.
pub fn rodrigues(rvec: &Vector3<f64>) -> Matrix3<f64> {
    // nalgebra's scaled-axis constructor is exactly Rodrigues' formula, with
    // the small-angle case handled.
    Rotation3::from_scaled_axis(*rvec).into_inner()
}

/// The inverse of [`rodrigues`]: the rotation vector of a rotation matrix.
pub fn rotation_to_rvec(r: &Matrix3<f64>) -> Vector3<f64> {
    Rotation3::from_matrix_unchecked(*r).scaled_axis()
}

/// A calibrated camera: `x ~ K D(R X + t)`, with `D` OpenCV's lens distortion
/// on normalized coordinates ([`Distortion`]; none by default: the pinhole
/// `x ~ K (R X + t)`).
///
/// Pixels come in two kinds (docs/METHOD.md §0.1): pixels *as given* (of the
/// images as they are, distorted) and *ideal* pixels (where the pinhole camera
/// with the same K would see the point). [`Camera::project`],
/// [`Camera::ray_direction`] and [`Camera::back_project_to_plane`] take and
/// give pixels as given; [`Camera::plane_to_image`] and every homography
/// built from it work on ideal pixels; [`Camera::undistort_pixel`] and
/// [`Camera::distort_pixel`] convert. Without distortion the two coincide and
/// every method computes exactly what the pinhole camera did.
///
/// The intrinsics refer to `size`; use [`Camera::scaled_to`] to get the same
/// camera at another (working) resolution (the distortion, being on
/// normalized coordinates, is the same at every resolution).
#[derive(Clone, PartialEq)]
pub struct Camera {
    /// Intrinsics K, for images of `size`.
    pub k: Matrix3<f64>,
    /// Rotation R, world to camera frame.
    pub r: Matrix3<f64>,
    /// Translation t, world to camera frame (world units).
    pub t: Vector3<f64>,
    /// The image size K refers to.
    pub size: ImageSize,
    /// Lens distortion ([`Distortion::NONE`] for the pinhole camera).
    pub distortion: Distortion,
}

impl fmt::Debug for Camera {
    /// As derived, but the distortion is shown only when it is not zero: the
    /// correspondence cache keys hash this text (docs/METHOD.md §7.4), and a
    /// pinhole camera keeps the key it had before cameras had distortion.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut d = f.debug_struct("Camera");
        d.field("k", &self.k).field("r", &self.r).field("t", &self.t).field("size", &self.size);
        if !self.distortion.is_zero() {
            d.field("distortion", &self.distortion.coefficients());
        }
        d.finish()
    }
}

/// The largest magnitude an entry of K may have (pixels): a focal length of
/// ten million pixels is a 0.1 arc-second per pixel telescope.
pub const MAX_INTRINSIC: f64 = 1e7;

impl Camera {
    /// Builds a camera, rejecting non-finite numbers, singular intrinsics and
    /// entries of K beyond [`MAX_INTRINSIC`].
    pub fn new(
        k: Matrix3<f64>,
        r: Matrix3<f64>,
        t: Vector3<f64>,
        size: ImageSize,
    ) -> Result<Self, GeometryError> {
        if k.iter().chain(r.iter()).chain(t.iter()).any(|v| !v.is_finite()) {
            return Err(GeometryError::NonFinite("camera matrix contains NaN or infinity".into()));
        }
        if k.determinant().abs() < 1e-12 {
            return Err(GeometryError::Degenerate("camera matrix K is singular".into()));
        }
        // Beyond this every product of pixels and K overflows or loses all
        // precision (a fuzzed focal length of 1e308 made undistortion NaN); no
        // real camera comes near it.
        if let Some(v) = k.iter().find(|v| v.abs() > MAX_INTRINSIC) {
            return Err(GeometryError::Degenerate(format!("camera matrix K has an entry {v}, beyond the {MAX_INTRINSIC:e} pixels a camera can have")));
        }
        if (r.determinant() - 1.0).abs() > 1e-6 || (r.transpose() * r - Matrix3::identity()).norm() > 1e-6 {
            return Err(GeometryError::Degenerate("R is not a rotation".into()));
        }
        Ok(Self { k, r, t, size, distortion: Distortion::NONE })
    }

    /// The same camera with lens distortion `d`. Refused when the model folds
    /// back inside the image (the distorted radius stops growing before the
    /// image's corners: no lens does that, and undistortion would be ambiguous).
    pub fn with_distortion(self, d: Distortion) -> Result<Self, GeometryError> {
        let cam = Camera { distortion: d, ..self };
        if d.is_zero() {
            return Ok(cam);
        }
        let r2 = d.max_radius2();
        if r2.is_finite() {
            let rd_max = d.distort(Point2::new(r2.sqrt(), 0.0)).x.abs();
            let (w, h) = (cam.size.width as f64, cam.size.height as f64);
            let k_inv = cam.k.try_inverse().ok_or_else(|| GeometryError::Degenerate("camera matrix K is singular".into()))?;
            for (x, y) in [(-0.5, -0.5), (w - 0.5, -0.5), (-0.5, h - 0.5), (w - 0.5, h - 0.5)] {
                let n = k_inv * Vector3::new(x, y, 1.0);
                if (n.x / n.z).hypot(n.y / n.z) >= rd_max || cam.distortion.try_undistort(Point2::new(n.x / n.z, n.y / n.z)).is_none() {
                    return Err(GeometryError::Degenerate(format!(
                        "distortion {:?} folds back inside the image (the distorted radius stops growing at {:.3}, before the corner ({x}, {y}))",
                        d.coefficients(),
                        rd_max
                    )));
                }
            }
        }
        Ok(cam)
    }

    /// Whether the camera has lens distortion.
    pub fn is_distorted(&self) -> bool {
        !self.distortion.is_zero()
    }

    /// Normalized coordinates `K⁻¹ (u, v, 1)` of a pixel.
    fn normalized(&self, p: &Pixel) -> Point2<f64> {
        let k_inv = self.k.try_inverse().expect("K was checked non-singular at construction");
        let n = k_inv * Vector3::new(p.x, p.y, 1.0);
        Point2::new(n.x / n.z, n.y / n.z)
    }

    /// The pixel `K (x, y, 1)` of normalized coordinates.
    fn pixel_of(&self, n: Point2<f64>) -> Pixel {
        let p = self.k * Vector3::new(n.x, n.y, 1.0);
        Pixel::new(p.x / p.z, p.y / p.z)
    }

    /// The ideal pixel of a pixel as given: where the pinhole camera with the
    /// same K sees the point this camera shows at `p` (solved to double
    /// precision, [`Distortion::undistort`]). The identity without distortion.
    pub fn undistort_pixel(&self, p: &Pixel) -> Pixel {
        if self.distortion.is_zero() {
            return *p;
        }
        self.pixel_of(self.distortion.undistort(self.normalized(p)))
    }

    /// The pixel as given of an ideal pixel (the inverse of
    /// [`Self::undistort_pixel`]); `None` beyond the model's limit
    /// ([`Distortion::max_radius2`]), far outside the image.
    pub fn distort_pixel(&self, ideal: &Pixel) -> Option<Pixel> {
        if self.distortion.is_zero() {
            return Some(*ideal);
        }
        let n = self.normalized(ideal);
        if n.coords.norm_squared() >= self.distortion.max_radius2() {
            return None;
        }
        Some(self.pixel_of(self.distortion.distort(n)))
    }

    /// Builds a camera from a Rodrigues vector and a translation.
    pub fn from_rvec(
        k: Matrix3<f64>,
        rvec: Vector3<f64>,
        tvec: Vector3<f64>,
        size: ImageSize,
    ) -> Result<Self, GeometryError> {
        if rvec.iter().chain(tvec.iter()).any(|v| !v.is_finite()) {
            return Err(GeometryError::NonFinite("rvec/tvec contains NaN or infinity".into()));
        }
        Self::new(k, rodrigues(&rvec), tvec, size)
    }

    /// A camera at `centre` looking at `target`, with image rows going
    /// downwards in the world's -Z direction (Z is up).
    pub fn look_at(
        k: Matrix3<f64>,
        centre: WorldPoint,
        target: WorldPoint,
        size: ImageSize,
    ) -> Result<Self, GeometryError> {
        let forward = (target - centre).normalize();
        let right = forward.cross(&Vector3::z());
        if right.norm() < 1e-9 {
            return Err(GeometryError::Degenerate("look_at: viewing direction is vertical".into()));
        }
        let right = right.normalize();
        let down = forward.cross(&right);
        let r = Matrix3::from_rows(&[right.transpose(), down.transpose(), forward.transpose()]);
        Self::new(k, r, -(r * centre.coords), size)
    }

    /// The camera centre in world coordinates, `-R^T t`.
    pub fn centre(&self) -> WorldPoint {
        WorldPoint::from(-(self.r.transpose() * self.t))
    }

    /// A world point in the camera frame (Z along the optical axis).
    pub fn to_camera_frame(&self, x: &WorldPoint) -> Vector3<f64> {
        self.r * x.coords + self.t
    }

    /// Depth of a world point along the optical axis (negative: behind).
    pub fn depth(&self, x: &WorldPoint) -> f64 {
        self.to_camera_frame(x).z
    }

    /// Projects a world point to its pixel as given (distorted, as OpenCV's
    /// `projectPoints`); `None` when it is not in front of the camera, or
    /// beyond the distortion model's limit ([`Distortion::max_radius2`], where
    /// OpenCV folds far-off points back into the image). The pixel may lie
    /// outside the image.
    ///
    /// A camera 3 m up looking at a point of the ground, the projection of a
    /// foot and its back-projection onto the ground plane Z = 0 (what the
    /// geometric affinity does with a box's bottom-centre):
    ///
    /// ```
    /// use mvassoc_geometry::{Camera, ImageSize, WorldPoint};
    /// use nalgebra::Matrix3;
    ///
    /// let k = Matrix3::new(1000.0, 0.0, 959.5, 0.0, 1000.0, 539.5, 0.0, 0.0, 1.0);
    /// let size = ImageSize::new(1920, 1080);
    /// let cam = Camera::look_at(k, WorldPoint::new(0.0, -300.0, 300.0), WorldPoint::new(0.0, 200.0, 0.0), size)?;
    ///
    /// // The target lands on the principal point.
    /// let p = cam.project(&WorldPoint::new(0.0, 200.0, 0.0)).unwrap();
    /// assert!((p.x - 959.5).abs() < 1e-9 && (p.y - 539.5).abs() < 1e-9);
    ///
    /// // A foot on the ground, to the image and back onto Z = 0.
    /// let foot = WorldPoint::new(40.0, 250.0, 0.0);
    /// let q = cam.project(&foot).unwrap();
    /// assert!(size.contains(&q));
    /// let back = cam.back_project_to_plane(&q, 0.0).unwrap();
    /// assert!((back - foot).norm() < 1e-6);
    ///
    /// // The same camera at half the resolution sees the same point at the
    /// // pixel-area-mapped position, (x + 0.5) / 2 - 0.5.
    /// let small = cam.scaled_to(ImageSize::new(960, 540));
    /// let r = small.project(&foot).unwrap();
    /// assert!((r.x - ((q.x + 0.5) / 2.0 - 0.5)).abs() < 1e-9);
    ///
    /// // Behind the camera: no pixel.
    /// assert!(cam.project(&WorldPoint::new(0.0, -600.0, 300.0)).is_none());
    /// # Ok::<(), mvassoc_geometry::GeometryError>(())
    /// ```
    pub fn project(&self, x: &WorldPoint) -> Option<Pixel> {
        if self.distortion.is_zero() {
            return self.project_ideal(x);
        }
        let c = self.to_camera_frame(x);
        if c.z <= 1e-9 {
            return None;
        }
        let n = Point2::new(c.x / c.z, c.y / c.z);
        if n.coords.norm_squared() >= self.distortion.max_radius2() {
            return None;
        }
        Some(self.pixel_of(self.distortion.distort(n)))
    }

    /// Projects a world point to its ideal pixel (the pinhole camera with the
    /// same K, no distortion); `None` when it is not in front of the camera.
    pub fn project_ideal(&self, x: &WorldPoint) -> Option<Pixel> {
        let c = self.to_camera_frame(x);
        if c.z <= 1e-9 {
            return None;
        }
        let p = self.k * c;
        Some(Pixel::new(p.x / p.z, p.y / p.z))
    }

    /// The same camera with intrinsics for another image size (the image
    /// being resized, not cropped).
    pub fn scaled_to(&self, size: ImageSize) -> Camera {
        let s = Resize::new(self.size, size).matrix();
        Camera { k: s * self.k, r: self.r, t: self.t, size, distortion: self.distortion }
    }

    /// The camera's field of view on the ground: its image border
    /// back-projected to Z = 0 (96 points, clockwise in the image from the
    /// top-left corner); the rays that miss the ground (above the horizon) or
    /// meet it farther than `far` world units from the camera are cut at
    /// `far` along their horizontal direction.
    pub fn ground_footprint(&self, far: f64) -> Vec<(f64, f64)> {
        let (w, h) = (self.size.width as f64 - 1.0, self.size.height as f64 - 1.0);
        let n = 24;
        let t = |k: usize| k as f64 / n as f64;
        let border = (0..n)
            .map(|k| Pixel::new(w * t(k), 0.0))
            .chain((0..n).map(|k| Pixel::new(w, h * t(k))))
            .chain((0..n).map(|k| Pixel::new(w * (1.0 - t(k)), h)))
            .chain((0..n).map(|k| Pixel::new(0.0, h * (1.0 - t(k)))));
        let c = self.centre();
        border
            .map(|p| match self.back_project_to_plane(&p, 0.0) {
                Some(g) if ((g.x - c.x).powi(2) + (g.y - c.y).powi(2)).sqrt() <= far => (g.x, g.y),
                _ => {
                    let d = self.ray_direction(&p);
                    let n = (d.x * d.x + d.y * d.y).sqrt().max(1e-9);
                    (c.x + far * d.x / n, c.y + far * d.y / n)
                }
            })
            .collect()
    }

    /// The viewing ray of a pixel as given as a world direction (not normalised).
    pub fn ray_direction(&self, p: &Pixel) -> Vector3<f64> {
        self.ray_direction_ideal(&self.undistort_pixel(p))
    }

    /// The viewing ray of an ideal pixel as a world direction (not normalised).
    pub fn ray_direction_ideal(&self, p: &Pixel) -> Vector3<f64> {
        let k_inv = self.k.try_inverse().expect("K was checked non-singular at construction");
        self.r.transpose() * (k_inv * Vector3::new(p.x, p.y, 1.0))
    }

    /// Back-projects a pixel as given onto the horizontal plane Z = h: the
    /// point of the plane that projects to `p`, or `None` if the ray meets the
    /// plane behind the camera or runs parallel to it.
    pub fn back_project_to_plane(&self, p: &Pixel, h: f64) -> Option<WorldPoint> {
        self.back_project_ideal_to_plane(&self.undistort_pixel(p), h)
    }

    /// [`Self::back_project_to_plane`] for an ideal pixel.
    pub fn back_project_ideal_to_plane(&self, p: &Pixel, h: f64) -> Option<WorldPoint> {
        self.ray_to_plane(p, h).map(|(point, _, _)| point)
    }

    /// [`Self::back_project_to_plane`] with its Jacobian `∂(X, Y) / ∂(u, v)`
    /// at the pixel `p` as given: how a pixel error at `p` moves the plane
    /// point (columns: per pixel of u, of v), so a pixel covariance `Σ_p`
    /// becomes `J Σ_p Jᵀ` on the plane. Far from the camera the plane error is
    /// long along the viewing direction and short across it. `None` where the
    /// back-projection is.
    ///
    /// For an ideal pixel, with `d = Rᵀ K⁻¹ (u, v, 1)` and `λ = (h − C_z) / d_z`,
    /// `∂w/∂u = λ (m_u − d m_u,z / d_z)` (`m_u` the first column of `Rᵀ K⁻¹`), in
    /// closed form. Under lens distortion it is chained with the Jacobian of
    /// the undistortion by central differences (±0.5 px): that inverse is
    /// iterative and has no closed-form derivative, and its curvature over a
    /// pixel is far below the pixel errors this Jacobian carries.
    pub fn back_project_to_plane_with_jacobian(&self, p: &Pixel, h: f64) -> Option<(WorldPoint, Matrix2<f64>)> {
        let m = self.r.transpose() * self.k.try_inverse().expect("K was checked non-singular at construction");
        let (point, d, lambda) = self.ray_to_plane(&self.undistort_pixel(p), h)?;
        let column = |k: usize| {
            let mk = m.column(k);
            let g = (mk - d * (mk.z / d.z)) * lambda;
            (g.x, g.y)
        };
        let ((xu, yu), (xv, yv)) = (column(0), column(1));
        let ideal_jacobian = Matrix2::new(xu, xv, yu, yv);
        if !self.is_distorted() {
            return Some((point, ideal_jacobian));
        }
        let e = 0.5;
        let du = self.undistort_pixel(&Pixel::new(p.x + e, p.y)) - self.undistort_pixel(&Pixel::new(p.x - e, p.y));
        let dv = self.undistort_pixel(&Pixel::new(p.x, p.y + e)) - self.undistort_pixel(&Pixel::new(p.x, p.y - e));
        let undistortion = Matrix2::new(du.x, dv.x, du.y, dv.y) / (2.0 * e);
        Some((point, ideal_jacobian * undistortion))
    }

    /// Where the viewing ray of an ideal pixel meets the plane Z = h: the
    /// point, the ray direction `d` (not normalised) and `λ` with
    /// `point = C + λ d`; `None` behind the camera or parallel to the plane.
    fn ray_to_plane(&self, p: &Pixel, h: f64) -> Option<(WorldPoint, Vector3<f64>, f64)> {
        let c = self.centre();
        let d = self.ray_direction_ideal(p);
        if d.z.abs() < 1e-12 {
            return None;
        }
        let lambda = (h - c.z) / d.z;
        if lambda <= 0.0 {
            return None;
        }
        Some((c + d * lambda, d, lambda))
    }

    /// The 3x3 matrix that maps plane coordinates (X, Y, 1) of the plane
    /// Z = h to ideal pixels: `K [r1 r2 (h r3 + t)]` (a homography cannot
    /// model the distortion; see [`Self::undistort_pixel`]).
    pub fn plane_to_image(&self, h: f64) -> Matrix3<f64> {
        let mut m = Matrix3::zeros();
        m.set_column(0, &self.r.column(0));
        m.set_column(1, &self.r.column(1));
        m.set_column(2, &(self.r.column(2) * h + self.t));
        self.k * m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> Camera {
        let k = Matrix3::new(1700.0, 0.0, 950.0, 0.0, 1700.0, 540.0, 0.0, 0.0, 1.0);
        Camera::from_rvec(
            k,
            Vector3::new(1.76, 0.47, -0.33),
            Vector3::new(-525.9, 45.4, 986.7),
            ImageSize::new(1920, 1080),
        )
        .unwrap()
    }

    #[test]
    fn rodrigues_round_trip_and_known_values() {
        let v = Vector3::new(0.3, -1.2, 0.5);
        let r = rodrigues(&v);
        assert!((rotation_to_rvec(&r) - v).norm() < 1e-12);
        // A quarter turn about Z sends X to Y.
        let rz = rodrigues(&Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2));
        assert!((rz * Vector3::x() - Vector3::y()).norm() < 1e-12);
        assert_eq!(rodrigues(&Vector3::zeros()), Matrix3::identity());
    }

    #[test]
    fn back_projection_inverts_projection() {
        let c = cam();
        for &(x, y, h) in &[(0.0, 0.0, 0.0), (300.0, 800.0, 100.0), (-200.0, 2000.0, 50.0)] {
            let w = WorldPoint::new(x, y, h);
            let p = c.project(&w).expect("in front");
            let back = c.back_project_to_plane(&p, h).unwrap();
            assert!((back - w).norm() < 1e-6, "{back} vs {w}");
            // The plane matrix agrees with full projection.
            let q = c.plane_to_image(h) * Vector3::new(x, y, 1.0);
            assert!((q.x / q.z - p.x).abs() < 1e-9 && (q.y / q.z - p.y).abs() < 1e-9);
        }
    }

    #[test]
    fn back_projection_jacobian_is_its_derivative_with_and_without_distortion() {
        let plain = cam();
        let distorted = cam().with_distortion(Distortion::new([-0.26, 0.08, 0.0012, -0.0007, -0.01]).unwrap()).unwrap();
        for c in [&plain, &distorted] {
            for &(x, y, h) in &[(0.0, 0.0, 0.0), (300.0, 800.0, 0.0), (-200.0, 2000.0, 50.0)] {
                let p = c.project(&WorldPoint::new(x, y, h)).unwrap();
                let (w, j) = c.back_project_to_plane_with_jacobian(&p, h).unwrap();
                assert_eq!(Some(w), c.back_project_to_plane(&p, h));
                // Central differences of the back-projection itself, at a step
                // small enough that its own error is below the tolerance.
                let e = 1e-3;
                let at = |dx: f64, dy: f64| c.back_project_to_plane(&Pixel::new(p.x + dx, p.y + dy), h).unwrap();
                let (du, dv) = ((at(e, 0.0) - at(-e, 0.0)) / (2.0 * e), (at(0.0, e) - at(0.0, -e)) / (2.0 * e));
                let numeric = Matrix2::new(du.x, dv.x, du.y, dv.y);
                let rel = (j - numeric).norm() / numeric.norm();
                assert!(rel < 1e-4, "camera distorted={}: {j} vs {numeric} ({rel:e})", c.is_distorted());
            }
        }
        // Far points: one pixel moves the ground point further along the view than across it.
        let p = plain.project(&WorldPoint::new(-200.0, 2000.0, 0.0)).unwrap();
        let sv = plain.back_project_to_plane_with_jacobian(&p, 0.0).unwrap().1.singular_values();
        assert!(sv.max() > 2.0 * sv.min(), "{sv}");
        // Behind the camera there is no ground point and no Jacobian.
        let above_horizon = Pixel::new(950.0, -5000.0);
        assert_eq!(plain.back_project_to_plane(&above_horizon, 0.0).is_none(), plain.back_project_to_plane_with_jacobian(&above_horizon, 0.0).is_none());
    }

    #[test]
    fn scaling_matches_resizing_the_image() {
        let c = cam();
        let small = c.scaled_to(ImageSize::new(1280, 720));
        let w = WorldPoint::new(100.0, 900.0, 0.0);
        let p = c.project(&w).unwrap();
        let q = small.project(&w).unwrap();
        let r = Resize::new(c.size, small.size).apply(&p);
        assert!((q - r).norm() < 1e-9);
        assert!((c.centre() - small.centre()).norm() < 1e-9);
    }

    #[test]
    fn rejects_bad_cameras() {
        let k = Matrix3::zeros();
        let e = Camera::from_rvec(k, Vector3::zeros(), Vector3::zeros(), ImageSize::new(10, 10));
        assert!(matches!(e, Err(GeometryError::Degenerate(_))));
        let e = Camera::from_rvec(
            Matrix3::identity(),
            Vector3::new(f64::NAN, 0.0, 0.0),
            Vector3::zeros(),
            ImageSize::new(10, 10),
        );
        assert!(matches!(e, Err(GeometryError::NonFinite(_))));
    }

    #[test]
    fn look_at_centres_the_target() {
        let k = Matrix3::new(1000.0, 0.0, 960.0, 0.0, 1000.0, 540.0, 0.0, 0.0, 1.0);
        let c = Camera::look_at(k, WorldPoint::new(0.0, -300.0, 300.0), WorldPoint::new(0.0, 200.0, 0.0), ImageSize::new(1920, 1080)).unwrap();
        let p = c.project(&WorldPoint::new(0.0, 200.0, 0.0)).unwrap();
        assert!((p.x - 960.0).abs() < 1e-9 && (p.y - 540.0).abs() < 1e-9);
        // Higher world points appear higher in the image (smaller v).
        let q = c.project(&WorldPoint::new(0.0, 200.0, 100.0)).unwrap();
        assert!(q.y < p.y);
        // A point to the camera's right (+X when looking along +Y) has larger u.
        let r = c.project(&WorldPoint::new(50.0, 200.0, 0.0)).unwrap();
        assert!(r.x > p.x);
        assert!((c.centre() - WorldPoint::new(0.0, -300.0, 300.0)).norm() < 1e-9);
    }

    #[test]
    fn distorted_cameras_round_trip_and_refuse_a_model_that_folds_in_the_image() {
        let d = Distortion::new([-0.26, 0.08, 0.0012, -0.0007, -0.01]).unwrap();
        let c = cam().with_distortion(d).unwrap();
        for &(x, y, h) in &[(0.0, 0.0, 0.0), (300.0, 800.0, 100.0), (-200.0, 2000.0, 50.0)] {
            let w = WorldPoint::new(x, y, h);
            let p = c.project(&w).expect("in front");
            // The pixel as given moved away from the ideal one; undistorting it
            // gives the ideal pixel back, and back-projection the world point.
            let ideal = c.project_ideal(&w).unwrap();
            assert!((c.undistort_pixel(&p) - ideal).norm() < 1e-9);
            assert!((c.distort_pixel(&ideal).unwrap() - p).norm() < 1e-9);
            assert!((c.back_project_to_plane(&p, h).unwrap() - w).norm() < 1e-6);
        }
        // Resizing keeps the distortion (it acts on normalized coordinates).
        let small = c.scaled_to(ImageSize::new(1280, 720));
        let w = WorldPoint::new(100.0, 900.0, 0.0);
        let r = Resize::new(c.size, small.size).apply(&c.project(&w).unwrap());
        assert!((small.project(&w).unwrap() - r).norm() < 1e-9);
        // The cache key text of a pinhole camera is unchanged; a distorted one differs.
        assert!(!format!("{:?}", cam()).contains("distortion") && format!("{c:?}").contains("distortion"));
        // k3 < 0 makes this model's radius stop growing inside a wide image.
        let k = Matrix3::new(1000.0, 0.0, 962.0, 0.0, 1002.0, 537.0, 0.0, 0.0, 1.0);
        let wide = Camera::from_rvec(k, Vector3::new(1.9, 0.3, -0.2), Vector3::new(0.0, 0.0, 800.0), ImageSize::new(1920, 1080)).unwrap();
        let e = wide.with_distortion(Distortion::new([-0.42, 0.2, 0.0, 0.0, -0.045]).unwrap()).unwrap_err();
        assert!(e.to_string().contains("folds back inside the image"), "{e}");
    }

    #[test]
    fn points_behind_do_not_project() {
        let c = cam();
        let behind = c.centre() - c.r.transpose() * Vector3::z() * 100.0;
        assert!(c.project(&behind).is_none());
    }
}
