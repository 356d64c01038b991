//! MakeHuman shape targets (`*.target.gz`): gzipped text, one line per moved
//! vertex, `index dx dy dz` (the base mesh's 0-based vertex number and its
//! offset at full weight, in the mesh's units: decimetres). A body is the
//! base mesh plus a weighted sum of targets (MakeHuman's macro targets mix
//! sex, age, muscle, weight and height by such weights).

use std::io::Read;
use std::path::Path;

/// One target's offsets.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Target {
    pub offsets: Vec<(u32, [f64; 3])>,
}

impl Target {
    /// Reads a `.target.gz` (or a plain `.target`); an error is one line,
    /// `FILE:LINE: problem`. `vertices` is the base mesh's vertex count: an
    /// index at or beyond it is an error.
    pub fn read(path: &Path, vertices: usize) -> Result<Self, String> {
        let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let text = if bytes.starts_with(&[0x1f, 0x8b]) {
            let mut s = String::new();
            flate2::read::GzDecoder::new(&bytes[..]).read_to_string(&mut s).map_err(|e| format!("{}: not gzip text: {e}", path.display()))?;
            s
        } else {
            String::from_utf8(bytes).map_err(|_| format!("{}: not text", path.display()))?
        };
        Self::parse(&text, vertices).map_err(|(line, m)| format!("{}:{line}: {m}", path.display()))
    }

    /// Parses target text; the error carries its 1-based line.
    pub fn parse(text: &str, vertices: usize) -> Result<Self, (usize, String)> {
        let mut offsets = Vec::new();
        for (k, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() != 4 {
                return Err((k + 1, format!("'{line}' is not 'index dx dy dz'")));
            }
            let i: u32 = f[0].parse().map_err(|_| (k + 1, format!("'{}' is not a vertex number", f[0])))?;
            if i as usize >= vertices {
                return Err((k + 1, format!("vertex {i} is not among the mesh's {vertices}")));
            }
            let mut d = [0.0; 3];
            for (x, s) in d.iter_mut().zip(&f[1..]) {
                *x = s.parse().ok().filter(|v: &f64| v.is_finite()).ok_or_else(|| (k + 1, format!("'{s}' is not a number")))?;
            }
            offsets.push((i, d));
        }
        Ok(Self { offsets })
    }

    /// Adds the target at `weight` to `positions`.
    pub fn apply(&self, positions: &mut [[f64; 3]], weight: f64) {
        for &(i, d) in &self.offsets {
            let p = &mut positions[i as usize];
            for k in 0..3 {
                p[k] += weight * d[k];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_are_added_at_their_weight() {
        let t = Target::parse("0 .5 0 -1\n# a comment\n2 0 2 0\n", 3).unwrap();
        let mut p = vec![[1.0, 1.0, 1.0]; 3];
        t.apply(&mut p, 0.5);
        assert_eq!(p, vec![[1.25, 1.0, 0.5], [1.0, 1.0, 1.0], [1.0, 2.0, 1.0]]);
        for (text, line, want) in [("0 1 2\n", 1, "is not 'index"), ("0 0 0 0\n3 0 0 0\n", 2, "vertex 3 is not among"), ("x 0 0 0\n", 1, "vertex number"), ("0 0 nan 0\n", 1, "'nan' is not a number")] {
            let (l, e) = Target::parse(text, 3).unwrap_err();
            assert!(l == line && e.contains(want), "{text:?}: {l}: {e}");
        }
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("t.target.gz");
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        std::io::Write::write_all(&mut gz, b"1 0 0 .25\n").unwrap();
        std::fs::write(&path, gz.finish().unwrap()).unwrap();
        assert_eq!(Target::read(&path, 3).unwrap().offsets, vec![(1, [0.0, 0.0, 0.25])]);
        assert!(Target::read(&path, 1).unwrap_err().starts_with(&format!("{}:1: ", path.display())));
    }
}
