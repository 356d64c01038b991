//! OpenCV FileStorage YAML, as far as camera calibrations use it
//! (docs/METHOD.md §7.2): top-level nodes that are an `opencv-matrix`
//! (`rows`, `cols`, `dt`, `data`), a flow list of numbers or a number.
//! (FileStorage XML is read with roxmltree in `calibration.rs`.)
//!
//! YAML is read by the small reader below, not by a YAML library: OpenCV
//! writes YAML 1.0 (`%YAML:1.0`, a directive YAML 1.1/1.2 parsers reject) with
//! the tag `!!opencv-matrix`, which serde-style YAML readers refuse as an
//! unknown tag; the subset FileStorage writes for matrices and scalars is
//! small and line-oriented.
//!
//! Every error is one line naming the file, the line where one is known, and
//! the node.

use crate::DatasetError;
use std::path::Path;

/// A numeric node: a matrix (`rows` x `cols`, row-major) or a plain list
/// (`rows` = number of values, `cols` = 1).
#[derive(Clone, Debug, PartialEq)]
pub struct FsNode {
    /// Rows (1 x n or n x 1 for vectors).
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// The values, row-major, all finite.
    pub data: Vec<f64>,
    /// 1-based line of the node in its file.
    pub line: usize,
}

/// The numeric top-level nodes of a FileStorage file, by name, in file order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FileStorage {
    /// `(name, node)` pairs.
    pub nodes: Vec<(String, FsNode)>,
}

impl FileStorage {
    /// Parses FileStorage YAML text read from `path` (named in errors).
    pub fn parse_yaml(path: &Path, text: &str) -> Result<Self, DatasetError> {
        parse_yaml(path, text)
    }

    /// The node called `name`, or an error naming the file and the node.
    pub fn get(&self, path: &Path, name: &str) -> Result<&FsNode, DatasetError> {
        self.nodes
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v)
            .ok_or_else(|| DatasetError::new(path, format!("no node '{name}'")))
    }

    /// The node called `name`, if present.
    pub fn find(&self, name: &str) -> Option<&FsNode> {
        self.nodes.iter().find(|(n, _)| n == name).map(|(_, v)| v)
    }
}

/// A number token, finite; errors name the node and the line.
fn number(path: &Path, node: &str, line: usize, tok: &str) -> Result<f64, DatasetError> {
    let v: f64 = tok
        .parse()
        .map_err(|_| DatasetError::new(path, format!("line {line}: {node}: {:?} is not a number", short(tok))))?;
    if !v.is_finite() {
        return Err(DatasetError::new(path, format!("line {line}: {node}: value {:?} is not finite", short(tok))));
    }
    Ok(v)
}

/// A token shortened for a message (a mutated file may hold megabytes in one).
fn short(s: &str) -> String {
    if s.chars().count() > 40 {
        format!("{}...", s.chars().take(40).collect::<String>())
    } else {
        s.to_string()
    }
}

/// Checks the shape of a matrix node against its data.
fn matrix(path: &Path, name: &str, line: usize, rows: Option<usize>, cols: Option<usize>, data: Vec<f64>) -> Result<FsNode, DatasetError> {
    let (Some(rows), Some(cols)) = (rows, cols) else {
        return Err(DatasetError::new(path, format!("line {line}: {name}: an opencv-matrix needs rows and cols")));
    };
    if rows.checked_mul(cols) != Some(data.len()) {
        return Err(DatasetError::new(
            path,
            format!("line {line}: {name}: rows x cols = {rows} x {cols} but data has {} numbers", data.len()),
        ));
    }
    Ok(FsNode { rows, cols, data, line })
}

fn count(path: &Path, name: &str, line: usize, what: &str, text: &str) -> Result<usize, DatasetError> {
    text.trim()
        .parse::<usize>()
        .ok()
        .filter(|&n| n <= 1 << 20)
        .ok_or_else(|| DatasetError::new(path, format!("line {line}: {name}: {what} {:?} is not a count", short(text.trim()))))
}

/// A line of the YAML subset: its indentation and content without comments.
fn yaml_lines(text: &str) -> Vec<(usize, usize, &str)> {
    text.lines()
        .enumerate()
        .filter_map(|(i, l)| {
            let l = l.trim_end_matches('\r');
            // FileStorage writes no '#' inside values; a comment runs to the end.
            let l = l.split_once('#').map_or(l, |(a, _)| a);
            let content = l.trim_start_matches(' ');
            if content.trim().is_empty() {
                return None;
            }
            Some((i + 1, l.len() - content.len(), content.trim_end()))
        })
        .collect()
}

/// `key: value` split; `None` when the line has no key.
fn key_value(s: &str) -> Option<(&str, &str)> {
    let (k, v) = s.split_once(':')?;
    let k = k.trim().trim_matches('"');
    (!k.is_empty()).then_some((k, v.trim()))
}

/// A flow sequence `[ a, b, ... ]` that may span several lines starting at
/// `lines[*i]` with `first` (the text after the key). Advances `*i` past it.
fn flow_numbers(path: &Path, name: &str, lines: &[(usize, usize, &str)], i: &mut usize, first: &str) -> Result<Vec<f64>, DatasetError> {
    let line = lines[*i].0;
    let Some(rest) = first.strip_prefix('[') else {
        return Err(DatasetError::new(path, format!("line {line}: {name}: expected a list [ ... ], found {:?}", short(first))));
    };
    let mut body = String::new();
    let mut chunk = rest;
    loop {
        if let Some((inside, after)) = chunk.split_once(']') {
            body.push_str(inside);
            if !after.trim().is_empty() {
                return Err(DatasetError::new(path, format!("line {}: {name}: text after the list: {:?}", lines[*i].0, short(after.trim()))));
            }
            break;
        }
        body.push_str(chunk);
        body.push(' ');
        *i += 1;
        // A list runs on over indented lines; a line at the margin is the next node.
        if *i >= lines.len() || lines[*i].1 == 0 {
            *i -= 1;
            return Err(DatasetError::new(path, format!("line {line}: {name}: the list is not closed with ']'")));
        }
        chunk = lines[*i].2.trim();
    }
    body.split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| number(path, name, line, t))
        .collect()
}

fn parse_yaml(path: &Path, text: &str) -> Result<FileStorage, DatasetError> {
    let text = text.trim_start_matches('\u{feff}');
    let lines = yaml_lines(text);
    let mut out = FileStorage::default();
    let mut i = 0;
    // The directive and document markers.
    if let Some(&(_, _, l)) = lines.first() {
        if l.starts_with("%YAML") {
            i += 1;
        }
    }
    if lines.get(i).is_some_and(|l| l.2.trim() == "---") {
        i += 1;
    }
    while i < lines.len() {
        let (line, indent, content) = lines[i];
        if content.trim() == "..." || content.trim() == "---" {
            i += 1;
            continue;
        }
        if indent != 0 {
            return Err(DatasetError::new(path, format!("line {line}: unexpected indentation: {:?}", short(content))));
        }
        let Some((name, value)) = key_value(content) else {
            return Err(DatasetError::new(path, format!("line {line}: expected 'name: value', found {:?}", short(content))));
        };
        let name = name.to_string();
        if value.starts_with("!!opencv-matrix") || value.starts_with("!<tag:yaml.org,2002:opencv-matrix>") {
            // The matrix's fields, indented below it.
            let (mut rows, mut cols, mut data) = (None, None, None);
            i += 1;
            while i < lines.len() && lines[i].1 > 0 {
                let (l, _, c) = lines[i];
                let Some((k, v)) = key_value(c) else {
                    return Err(DatasetError::new(path, format!("line {l}: {name}: expected 'field: value', found {:?}", short(c))));
                };
                match k {
                    "rows" => rows = Some(count(path, &name, l, "rows", v)?),
                    "cols" => cols = Some(count(path, &name, l, "cols", v)?),
                    "dt" => {}
                    "data" => data = Some(flow_numbers(path, &format!("{name}.data"), &lines, &mut i, v)?),
                    other => {
                        return Err(DatasetError::new(path, format!("line {l}: {name}: unknown opencv-matrix field {:?}", short(other))))
                    }
                }
                i += 1;
            }
            let data = data.ok_or_else(|| DatasetError::new(path, format!("line {line}: {name}: an opencv-matrix needs data")))?;
            out.nodes.push((name.clone(), matrix(path, &name, line, rows, cols, data)?));
            continue;
        }
        if value.starts_with('[') {
            let data = flow_numbers(path, &name, &lines, &mut i, value)?;
            out.nodes.push((name, FsNode { rows: data.len(), cols: 1, data, line }));
        } else if value.is_empty() || value.starts_with('"') || value.starts_with('{') || value.starts_with('!') {
            // A nested map, a string or another tag: not a numeric node; its
            // indented lines are skipped.
            i += 1;
            while i < lines.len() && lines[i].1 > 0 {
                i += 1;
            }
            continue;
        } else if let Ok(v) = value.parse::<f64>() {
            if !v.is_finite() {
                return Err(DatasetError::new(path, format!("line {line}: {name}: value {:?} is not finite", short(value))));
            }
            out.nodes.push((name, FsNode { rows: 1, cols: 1, data: vec![v], line }));
        }
        // Other scalars (strings such as a calibration date) are not numeric nodes.
        i += 1;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const YAML: &str = "%YAML:1.0\n---\ncalibration_time: \"Mon 1 Jan\"\nimage_width: 1920\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1.7434478759765625e+03, 0., 9.3452020263671875e+02, 0.,\n       1.7351566162109375e+03, 4.4439877319335938e+02, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -2.6e-01, 8.0e-02, 1.2e-03, -7.0e-04, -1.0e-02 ]\nrvec: [ 1.76, 0.47, -0.33 ]\n";

    #[test]
    fn reads_opencv_yaml() {
        let fs = FileStorage::parse_yaml(Path::new("c.yml"), YAML).unwrap();
        let k = fs.get(Path::new("c.yml"), "camera_matrix").unwrap();
        assert_eq!((k.rows, k.cols, k.data.len(), k.line), (3, 3, 9, 5));
        assert_eq!(k.data[4], 1735.1566162109375);
        assert_eq!(fs.find("distortion_coefficients").unwrap().data[0], -0.26);
        assert_eq!(fs.find("rvec").unwrap().data, vec![1.76, 0.47, -0.33]);
        assert_eq!(fs.find("image_width").unwrap().data, vec![1920.0]);
        assert!(fs.find("calibration_time").is_none());
    }

    #[test]
    fn yaml_errors_name_the_file_the_line_and_the_node() {
        let p = Path::new("cam.yml");
        let e = FileStorage::parse_yaml(p, &YAML.replace("0., 0., 1. ]", "0., 0., 1.")).unwrap_err().to_string();
        assert!(e.contains("cam.yml") && e.contains("camera_matrix.data") && e.contains("not closed"), "{e}");
        let e = FileStorage::parse_yaml(p, &YAML.replace("rows: 3", "rows: 2")).unwrap_err().to_string();
        assert!(e.contains("line 5") && e.contains("2 x 3") && e.contains("9 numbers"), "{e}");
        let e = FileStorage::parse_yaml(p, &YAML.replace("-2.6e-01", "nan")).unwrap_err().to_string();
        assert!(e.contains("line 15") && e.contains("not finite"), "{e}");
        let e = FileStorage::parse_yaml(p, &YAML.replace("-2.6e-01", "abc")).unwrap_err().to_string();
        assert!(e.contains("\"abc\" is not a number") && !e.contains('\n'), "{e}");
    }
}
