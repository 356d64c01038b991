use mvassoc_geometry::{ImageSize, WorldPoint};
use std::fmt;
use std::str::FromStr;

/// The dataset families whose layout mvassoc reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DatasetKind {
    /// WILDTRACK (Chavdarova et al. 2018): 7 cameras, world in cm.
    Wildtrack,
    /// MultiviewX (Hou et al. 2020): 6 synthetic cameras, world in metres.
    MultiviewX,
}

impl FromStr for DatasetKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "wildtrack" => Ok(Self::Wildtrack),
            "multiviewx" => Ok(Self::MultiviewX),
            _ => Err(format!("unknown dataset kind '{s}' (expected wildtrack or multiviewx)")),
        }
    }
}

impl fmt::Display for DatasetKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Wildtrack => "wildtrack",
            Self::MultiviewX => "multiviewx",
        })
    }
}

/// What the calibration and annotation files alone do not say: the camera
/// names, the native image size, the ground grid and the world unit.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetDescription {
    /// The family this description is for.
    pub kind: DatasetKind,
    /// Calibration file stems in camera order: `intr_{name}.xml`, `extr_{name}.xml`.
    pub camera_names: Vec<String>,
    /// Size of the images the calibrations refer to (1920x1080 for both
    /// families; a synthetic dataset's `mvassoc-synth.json` may change it).
    pub native_size: ImageSize,
    /// Grid cells along X (positionID % cols).
    pub grid_cols: u32,
    /// Grid cells along Y (positionID / cols).
    pub grid_rows: u32,
    /// Cell size in world units.
    pub cell: f64,
    /// World position of grid cell (0, 0), in world units.
    pub origin: (f64, f64),
    /// World units per centimetre (1 for cm, 0.01 for metres).
    pub units_per_cm: f64,
}

impl DatasetDescription {
    /// The published layout of a dataset family.
    pub fn of(kind: DatasetKind) -> Self {
        match kind {
            DatasetKind::Wildtrack => Self {
                kind,
                camera_names: ["CVLab1", "CVLab2", "CVLab3", "CVLab4", "IDIAP1", "IDIAP2", "IDIAP3"]
                    .map(String::from)
                    .to_vec(),
                native_size: ImageSize::new(1920, 1080),
                grid_cols: 480,
                grid_rows: 1440,
                cell: 2.5,
                origin: (-300.0, -900.0),
                units_per_cm: 1.0,
            },
            DatasetKind::MultiviewX => Self {
                kind,
                camera_names: (1..=6).map(|i| format!("Camera{i}")).collect(),
                native_size: ImageSize::new(1920, 1080),
                grid_cols: 1000,
                grid_rows: 640,
                cell: 0.025,
                origin: (0.0, 0.0),
                units_per_cm: 0.01,
            },
        }
    }

    /// Number of cameras of the family.
    pub fn num_cameras(&self) -> usize {
        self.camera_names.len()
    }

    /// Number of grid positions.
    pub fn grid_len(&self) -> u64 {
        self.grid_cols as u64 * self.grid_rows as u64
    }

    /// The ground point (Z = 0) of a positionID, or `None` outside the grid.
    pub fn position_to_world(&self, position_id: i64) -> Option<WorldPoint> {
        if position_id < 0 || position_id as u64 >= self.grid_len() {
            return None;
        }
        let col = (position_id as u64 % self.grid_cols as u64) as f64;
        let row = (position_id as u64 / self.grid_cols as u64) as f64;
        Some(WorldPoint::new(self.origin.0 + self.cell * col, self.origin.1 + self.cell * row, 0.0))
    }

    /// The world unit's name for axis labels: `cm` (WILDTRACK), `m`
    /// (MultiviewX), else `world unit`.
    pub fn unit_name(&self) -> &'static str {
        match self.units_per_cm {
            u if (u - 1.0).abs() < 1e-9 => "cm",
            u if (u - 0.01).abs() < 1e-9 => "m",
            _ => "world unit",
        }
    }

    /// The ground grid's extent `(xmin, xmax, ymin, ymax)` in world units
    /// (the centres of its corner cells).
    pub fn grid_extent(&self) -> (f64, f64, f64, f64) {
        let (c, r) = (self.grid_cols as i64, self.grid_rows as i64);
        let corners = [0, c - 1, (r - 1) * c, r * c - 1];
        let pts: Vec<_> = corners.iter().filter_map(|&p| self.position_to_world(p)).collect();
        let fold = |f: fn(&WorldPoint) -> f64| pts.iter().map(f).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
        let (x0, x1) = fold(|p| p.x);
        let (y0, y1) = fold(|p| p.y);
        (x0, x1, y0, y1)
    }

    /// The positionID of the grid cell nearest a ground point, or `None`
    /// outside the grid.
    pub fn world_to_position(&self, x: f64, y: f64) -> Option<i64> {
        let col = ((x - self.origin.0) / self.cell).round();
        let row = ((y - self.origin.1) / self.cell).round();
        if !(col >= 0.0 && row >= 0.0 && col < self.grid_cols as f64 && row < self.grid_rows as f64) {
            return None;
        }
        Some(row as i64 * self.grid_cols as i64 + col as i64)
    }

    /// Every grid point on the ground (Z = 0), positionID order.
    pub fn grid_points(&self) -> Vec<WorldPoint> {
        (0..self.grid_len() as i64).map(|p| self.position_to_world(p).unwrap()).collect()
    }

    /// Converts centimetres to this dataset's world unit.
    pub fn cm(&self, centimetres: f64) -> f64 {
        centimetres * self.units_per_cm
    }

    /// Guesses the kind from calibration file names present in `calib_dir`.
    pub fn detect(intrinsic_dir: &std::path::Path) -> Option<DatasetKind> {
        [DatasetKind::Wildtrack, DatasetKind::MultiviewX].into_iter().find(|&k| {
            let d = Self::of(k);
            intrinsic_dir.join(format!("intr_{}.xml", d.camera_names[0])).is_file()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wildtrack_grid_matches_the_readme() {
        let d = DatasetDescription::of(DatasetKind::Wildtrack);
        // X = -300 + 2.5 * (id % 480), Y = -900 + 2.5 * (id / 480)
        let p = d.position_to_world(456826).unwrap();
        assert_eq!((p.x, p.y), (-300.0 + 2.5 * (456826 % 480) as f64, -900.0 + 2.5 * (456826 / 480) as f64));
        assert_eq!(d.world_to_position(p.x, p.y), Some(456826));
        assert_eq!(d.position_to_world(480 * 1440), None);
        assert_eq!(d.position_to_world(-1), None);
        assert_eq!(d.grid_points().len(), 691_200);
    }

    #[test]
    fn multiviewx_is_in_metres() {
        let d = DatasetDescription::of(DatasetKind::MultiviewX);
        let p = d.position_to_world(1000 * 3 + 7).unwrap();
        assert!((p.x - 0.175).abs() < 1e-12 && (p.y - 0.075).abs() < 1e-12);
        assert!((d.cm(100.0) - 1.0).abs() < 1e-12);
        assert_eq!(d.num_cameras(), 6);
    }
}
