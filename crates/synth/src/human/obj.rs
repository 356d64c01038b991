//! A Wavefront OBJ reader for MakeHuman's base mesh: `v` positions, `vt`
//! texture coordinates, `f` faces of 3 or 4 corners written `v/vt` (or `v`,
//! or `v/vt/vn`), `g` groups (hm08 has the skin `body`, the helper
//! geometry `helper-*` and the joint cubes `joint-*` the rig is placed by).
//! Hand-written because the renderer needs the faces with their group and
//! their UVs exactly as indexed in the file (a general OBJ crate re-indexes
//! vertices per UV, which would break the targets' and the weights' vertex
//! numbers).

use std::path::Path;

/// One face: 3 or 4 corners, each a vertex and (when the file has them) a texture coordinate, 0-based.
#[derive(Clone, Debug, PartialEq)]
pub struct Face {
    pub vertices: Vec<u32>,
    pub uvs: Option<Vec<u32>>,
    /// Index into [`Mesh::groups`].
    pub group: usize,
}

/// The mesh as the file gives it, vertex numbers unchanged.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f64; 3]>,
    pub uvs: Vec<[f64; 2]>,
    pub faces: Vec<Face>,
    /// Group names in order of first appearance (`default` for faces before any `g`).
    pub groups: Vec<String>,
}

impl Mesh {
    /// Reads an OBJ file; an error is one line, `FILE:LINE: problem`.
    pub fn read(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::parse(&text).map_err(|(line, m)| format!("{}:{line}: {m}", path.display()))
    }

    /// Parses OBJ text; the error carries its 1-based line.
    pub fn parse(text: &str) -> Result<Self, (usize, String)> {
        let mut m = Mesh::default();
        let mut group: Option<usize> = None;
        for (k, line) in text.lines().enumerate() {
            let n = k + 1;
            let mut it = line.split_whitespace();
            let Some(tag) = it.next() else { continue };
            let nums = |it: std::str::SplitWhitespace, want: usize| -> Result<Vec<f64>, (usize, String)> {
                let v: Vec<f64> = it.map(|x| x.parse::<f64>().map_err(|_| (n, format!("'{x}' is not a number")))).collect::<Result<_, _>>()?;
                if v.len() < want || v.iter().any(|x| !x.is_finite()) {
                    return Err((n, format!("{tag} needs {want} finite numbers")));
                }
                Ok(v)
            };
            match tag {
                "v" => {
                    let v = nums(it, 3)?;
                    m.positions.push([v[0], v[1], v[2]]);
                }
                "vt" => {
                    let v = nums(it, 2)?;
                    m.uvs.push([v[0], v[1]]);
                }
                "g" => {
                    let name = it.collect::<Vec<_>>().join(" ");
                    let name = if name.is_empty() { "default".to_string() } else { name };
                    group = Some(m.groups.iter().position(|g| *g == name).unwrap_or_else(|| {
                        m.groups.push(name);
                        m.groups.len() - 1
                    }));
                }
                "f" => {
                    let corners: Vec<&str> = it.collect();
                    if !(3..=4).contains(&corners.len()) {
                        return Err((n, format!("a face has 3 or 4 corners, not {}", corners.len())));
                    }
                    let (mut vs, mut ts) = (Vec::new(), Vec::new());
                    for c in &corners {
                        let mut parts = c.split('/');
                        let index = |s: Option<&str>, count: usize, what: &str| -> Result<Option<u32>, (usize, String)> {
                            match s.filter(|s| !s.is_empty()) {
                                None => Ok(None),
                                Some(s) => {
                                    let i: usize = s.parse().map_err(|_| (n, format!("corner '{c}': '{s}' is not a {what} number")))?;
                                    if i == 0 || i > count {
                                        return Err((n, format!("corner '{c}': {what} {i} is not among the {count} read so far")));
                                    }
                                    Ok(Some((i - 1) as u32))
                                }
                            }
                        };
                        let v = index(parts.next(), m.positions.len(), "vertex")?.ok_or_else(|| (n, format!("corner '{c}' has no vertex")))?;
                        vs.push(v);
                        if let Some(t) = index(parts.next(), m.uvs.len(), "texture coordinate")? {
                            ts.push(t);
                        }
                    }
                    if !ts.is_empty() && ts.len() != vs.len() {
                        return Err((n, "some corners have a texture coordinate and some not".into()));
                    }
                    let g = *group.get_or_insert_with(|| {
                        m.groups.push("default".into());
                        m.groups.len() - 1
                    });
                    m.faces.push(Face { vertices: vs, uvs: (!ts.is_empty()).then_some(ts), group: g });
                }
                _ => {}
            }
        }
        Ok(m)
    }

    /// The group's index, if the mesh has it.
    pub fn group(&self, name: &str) -> Option<usize> {
        self.groups.iter().position(|g| g == name)
    }

    /// The faces of group `g` as triangles (a quad `a b c d` as `a b c`,
    /// `a c d`), each corner `(vertex, uv)`.
    pub fn triangles(&self, g: usize) -> Vec<[(u32, Option<u32>); 3]> {
        let mut out = Vec::new();
        for f in self.faces.iter().filter(|f| f.group == g) {
            let c = |k: usize| (f.vertices[k], f.uvs.as_ref().map(|t| t[k]));
            out.push([c(0), c(1), c(2)]);
            if f.vertices.len() == 4 {
                out.push([c(0), c(2), c(3)]);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_groups_quads_and_uvs_and_splits_quads() {
        let text = "# a quad and a triangle\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\ng body\ns off\nf 1/1 2/2 3/3 4/4\ng joint-pelvis\nf 1 2 3\n";
        let m = Mesh::parse(text).unwrap();
        assert_eq!((m.positions.len(), m.uvs.len(), m.faces.len()), (4, 4, 2));
        assert_eq!(m.groups, vec!["body", "joint-pelvis"]);
        let body = m.group("body").unwrap();
        assert_eq!(m.triangles(body), vec![[(0, Some(0)), (1, Some(1)), (2, Some(2))], [(0, Some(0)), (2, Some(2)), (3, Some(3))]]);
        assert_eq!(m.triangles(m.group("joint-pelvis").unwrap()), vec![[(0, None), (1, None), (2, None)]]);
    }

    #[test]
    fn bad_lines_are_named() {
        let cases = [
            ("v 0 0\n", 1, "needs 3"),
            ("v 0 0 0\nv 0 x 0\n", 2, "'x' is not a number"),
            ("v 0 0 0\nf 1 1\n", 2, "3 or 4 corners"),
            ("v 0 0 0\nf 1 2 1\n", 2, "vertex 2 is not among the 1"),
            ("v 0 0 0\nvt 0 0\nf 1/1 1 1\n", 3, "some corners"),
            ("v 0 0 0\nf 1/5 1/5 1/5\n", 2, "texture coordinate 5"),
        ];
        for (text, line, want) in cases {
            let (l, e) = Mesh::parse(text).unwrap_err();
            assert!(l == line && e.contains(want), "{text:?}: {l}: {e}");
        }
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("base.obj");
        std::fs::write(&p, "v 0 0 0\nf 1 1\n").unwrap();
        let e = Mesh::read(&p).unwrap_err();
        assert!(e.starts_with(&format!("{}:2: ", p.display())) && !e.contains('\n'), "{e}");
    }
}
