//! Reading a TF.js graph model: `model.json` (the graph's nodes and the
//! weights manifest) and its binary weight shards, dequantised as the
//! manifest says. Follows tfjs-core 4.22 `io/io_utils.ts` (`decodeWeights`,
//! the float16 table decoder, the uint8/uint16 affine `q * scale + min`) and
//! tfjs-converter's `operation_mapper.ts` (node inputs `name`, `name:k`,
//! control inputs `^name`; attributes as TensorFlow's `AttrValue` in JSON).

use super::tensor::{Data, Tensor};
use base64::Engine;
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// A model that cannot be read: the file and what is wrong with it, in one line.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A file of the model is missing or unreadable.
    #[error("{path}: {why}")]
    File { path: PathBuf, why: String },
    /// The graph or its weights are not what this reader understands.
    #[error("{path}: {why}")]
    Invalid { path: PathBuf, why: String },
}

#[derive(Deserialize)]
struct ModelJson {
    #[serde(default)]
    format: Option<String>,
    #[serde(rename = "modelTopology")]
    topology: Topology,
    #[serde(rename = "weightsManifest")]
    manifest: Vec<ManifestGroup>,
    #[serde(default)]
    signature: Option<serde_json::Value>,
}

#[derive(Deserialize)]
struct Topology {
    node: Vec<NodeJson>,
}

#[derive(Deserialize)]
struct NodeJson {
    name: String,
    op: String,
    #[serde(default)]
    input: Vec<String>,
    #[serde(default)]
    attr: BTreeMap<String, serde_json::Value>,
}

#[derive(Deserialize)]
struct ManifestGroup {
    paths: Vec<String>,
    weights: Vec<WeightEntry>,
}

#[derive(Deserialize)]
struct WeightEntry {
    name: String,
    shape: Vec<usize>,
    dtype: String,
    #[serde(default)]
    quantization: Option<Quantization>,
}

#[derive(Deserialize)]
struct Quantization {
    dtype: String,
    #[serde(default)]
    scale: Option<f64>,
    #[serde(default)]
    min: Option<f64>,
}

/// One attribute of a node (TensorFlow's `AttrValue` as TF.js writes it).
#[derive(Clone, Debug)]
pub struct Attr(serde_json::Value);

impl Attr {
    /// A string attribute (`s`, base64 in the JSON).
    pub fn string(&self) -> Option<String> {
        let s = self.0.get("s")?.as_str()?;
        let bytes = base64::engine::general_purpose::STANDARD.decode(s).ok()?;
        String::from_utf8(bytes).ok()
    }
    /// An integer attribute (`i`, a string or a number in the JSON).
    pub fn int(&self) -> Option<i64> {
        json_int(self.0.get("i")?)
    }
    /// A float attribute (`f`).
    pub fn float(&self) -> Option<f64> {
        self.0.get("f")?.as_f64()
    }
    /// A dtype attribute (`type`, e.g. `DT_FLOAT`).
    pub fn dtype(&self) -> Option<String> {
        self.0.get("type")?.as_str().map(String::from)
    }
    /// A boolean attribute (`b`).
    pub fn bool(&self) -> Option<bool> {
        self.0.get("b")?.as_bool()
    }
    /// An integer list attribute (`list.i`; an empty list has no `i`).
    pub fn ints(&self) -> Option<Vec<i64>> {
        let list = self.0.get("list")?;
        match list.get("i") {
            None => Some(Vec::new()),
            Some(v) => v.as_array()?.iter().map(json_int).collect(),
        }
    }
    /// A string list attribute (`list.s`, each base64).
    pub fn strings(&self) -> Option<Vec<String>> {
        let list = self.0.get("list")?;
        match list.get("s") {
            None => Some(Vec::new()),
            Some(v) => v
                .as_array()?
                .iter()
                .map(|x| {
                    let b = base64::engine::general_purpose::STANDARD.decode(x.as_str()?).ok()?;
                    String::from_utf8(b).ok()
                })
                .collect(),
        }
    }
}

fn json_int(v: &serde_json::Value) -> Option<i64> {
    match v {
        serde_json::Value::String(s) => s.parse().ok(),
        serde_json::Value::Number(n) => n.as_i64(),
        _ => None,
    }
}

/// An input of a node: the producing node's index and which of its outputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Input {
    /// Index of the producing node in [`GraphModel::nodes`].
    pub node: usize,
    /// Its output (`name:k`; 0 for `name`).
    pub output: usize,
}

/// One node of the graph.
#[derive(Clone, Debug)]
pub struct Node {
    /// The node's name (tensors are named as the graph names them).
    pub name: String,
    /// The TensorFlow op.
    pub op: String,
    /// Data inputs (control inputs `^name` dropped).
    pub inputs: Vec<Input>,
    /// Attributes by name.
    pub attrs: HashMap<String, Attr>,
}

impl Node {
    /// An attribute, if the node has it.
    pub fn attr(&self, name: &str) -> Option<&Attr> {
        self.attrs.get(name)
    }
}

/// A TF.js graph model: its nodes in an order where every input comes first,
/// and each `Const` node's value from the weights.
pub struct GraphModel {
    /// Where it was read from (for messages).
    pub path: PathBuf,
    /// The nodes, topologically ordered.
    pub nodes: Vec<Node>,
    /// Node name → index.
    pub index: HashMap<String, usize>,
    /// The weights by name, dequantised (shared with every run, never copied).
    pub weights: HashMap<String, std::sync::Arc<Tensor>>,
    /// The model's signature (`inputs`/`outputs` names and shapes), as written.
    pub signature: Option<serde_json::Value>,
}

impl GraphModel {
    /// Reads `model.json` and the weight shards it names (beside it).
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let invalid = |why: String| ModelError::Invalid { path: path.to_path_buf(), why };
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::File { path: path.to_path_buf(), why: format!("cannot read the model ({e})") })?;
        let json: ModelJson = serde_json::from_str(&text).map_err(|e| invalid(format!("not a TF.js model.json ({e})")))?;
        if let Some(f) = &json.format {
            if f != "graph-model" {
                return Err(invalid(format!("format '{f}': only TF.js graph models are read (layers models are not)")));
            }
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let weights = read_weights(dir, path, &json.manifest)?;
        let nodes = order(&json.topology.node).map_err(invalid)?;
        let index: HashMap<String, usize> = nodes.iter().enumerate().map(|(k, n)| (n.name.to_string(), k)).collect();
        let mut out = Vec::with_capacity(nodes.len());
        for n in &nodes {
            let inputs = n
                .input
                .iter()
                .filter(|i| !i.starts_with('^'))
                .map(|i| {
                    let (name, output) = match i.rsplit_once(':') {
                        Some((a, b)) if b.chars().all(|c| c.is_ascii_digit()) => (a, b.parse().unwrap_or(0)),
                        _ => (i.as_str(), 0),
                    };
                    let node = *index.get(name).ok_or_else(|| invalid(format!("node '{}' takes '{i}', which is not a node of the graph", n.name)))?;
                    Ok(Input { node, output })
                })
                .collect::<Result<Vec<_>, ModelError>>()?;
            let attrs = n.attr.iter().map(|(k, v)| (k.clone(), Attr(v.clone()))).collect();
            out.push(Node { name: n.name.clone(), op: n.op.clone(), inputs, attrs });
        }
        for n in &out {
            if n.op == "Const" && !weights.contains_key(&n.name) {
                return Err(invalid(format!("Const node '{}' has no entry in the weights manifest", n.name)));
            }
        }
        Ok(Self { path: path.to_path_buf(), nodes: out, index, weights, signature: json.signature })
    }
}

/// The nodes in an order where each one's inputs come before it (TF.js writes
/// them so; a graph that is not is put in order, a cycle refused).
fn order(nodes: &[NodeJson]) -> Result<Vec<&NodeJson>, String> {
    let pos: HashMap<&str, usize> = nodes.iter().enumerate().map(|(k, n)| (n.name.as_str(), k)).collect();
    if pos.len() != nodes.len() {
        return Err("two nodes have the same name".into());
    }
    let deps = |n: &NodeJson| -> Vec<usize> {
        n.input
            .iter()
            .filter_map(|i| {
                let name = i.trim_start_matches('^');
                let name = match name.rsplit_once(':') {
                    Some((a, b)) if b.chars().all(|c| c.is_ascii_digit()) => a,
                    _ => name,
                };
                pos.get(name).copied()
            })
            .collect()
    };
    // 0 unvisited, 1 on the stack, 2 done; iterative depth-first search.
    let mut state = vec![0u8; nodes.len()];
    let mut out = Vec::with_capacity(nodes.len());
    for start in 0..nodes.len() {
        if state[start] != 0 {
            continue;
        }
        let mut stack = vec![(start, 0usize)];
        state[start] = 1;
        while let Some(&mut (k, ref mut next)) = stack.last_mut() {
            let d = deps(&nodes[k]);
            if *next < d.len() {
                let j = d[*next];
                *next += 1;
                match state[j] {
                    0 => {
                        state[j] = 1;
                        stack.push((j, 0));
                    }
                    1 => return Err(format!("the graph has a cycle through node '{}'", nodes[j].name)),
                    _ => {}
                }
            } else {
                state[k] = 2;
                out.push(&nodes[k]);
                stack.pop();
            }
        }
    }
    Ok(out)
}

/// Bytes per stored element of a manifest dtype.
fn stored_bytes(dtype: &str) -> Option<usize> {
    Some(match dtype {
        "float32" | "int32" => 4,
        "float16" | "uint16" => 2,
        "uint8" | "bool" => 1,
        _ => return None,
    })
}

/// Decodes every manifest entry from the concatenation of its group's shards.
fn read_weights(dir: &Path, model: &Path, groups: &[ManifestGroup]) -> Result<HashMap<String, std::sync::Arc<Tensor>>, ModelError> {
    let mut out = HashMap::new();
    for g in groups {
        let mut bytes = Vec::new();
        for p in &g.paths {
            let file = dir.join(p);
            let b = std::fs::read(&file).map_err(|e| ModelError::File { path: file.clone(), why: format!("weight shard named by {} cannot be read ({e})", model.display()) })?;
            bytes.extend_from_slice(&b);
        }
        let shards = g.paths.join(", ");
        let invalid = |why: String| ModelError::Invalid { path: model.to_path_buf(), why };
        let mut offset = 0usize;
        for w in &g.weights {
            let n: usize = w.shape.iter().product();
            let stored = w.quantization.as_ref().map_or(w.dtype.as_str(), |q| q.dtype.as_str());
            let size = stored_bytes(stored).ok_or_else(|| invalid(format!("weight '{}': unknown dtype '{stored}'", w.name)))?;
            let len = n * size;
            let chunk = bytes.get(offset..offset + len).ok_or_else(|| {
                invalid(format!("weight '{}' needs {len} bytes at offset {offset}, the shards ({shards}) hold {} bytes", w.name, bytes.len()))
            })?;
            offset += len;
            let data = decode(&w.dtype, w.quantization.as_ref(), chunk).map_err(|e| invalid(format!("weight '{}': {e}", w.name)))?;
            out.insert(w.name.clone(), std::sync::Arc::new(Tensor { shape: w.shape.clone(), data }));
        }
        if offset != bytes.len() {
            return Err(invalid(format!("the shards ({shards}) hold {} bytes, the manifest's weights {offset}", bytes.len())));
        }
    }
    Ok(out)
}

fn decode(dtype: &str, q: Option<&Quantization>, b: &[u8]) -> Result<Data, String> {
    let f32s = |b: &[u8]| b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect::<Vec<_>>();
    match (dtype, q.map(|q| q.dtype.as_str())) {
        ("float32", None) => Ok(Data::F32(f32s(b))),
        ("int32", None) => Ok(Data::I32(b.chunks_exact(4).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())),
        ("bool", None) => Ok(Data::Bool(b.iter().map(|&x| x != 0).collect())),
        ("float32", Some("float16")) => Ok(Data::F32(b.chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()).collect())),
        (dt @ ("float32" | "int32"), Some(qd @ ("uint8" | "uint16"))) => {
            let q = q.expect("quantised");
            let (Some(scale), Some(min)) = (q.scale, q.min) else { return Err(format!("{qd} quantisation without scale and min")) };
            let raw: Vec<f64> = match qd {
                "uint8" => b.iter().map(|&x| x as f64).collect(),
                _ => b.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]]) as f64).collect(),
            };
            // JS numbers: q * scale + min in f64, then stored in a Float32Array
            // (an int32 weight is rounded, as tfjs-core's decodeWeights does).
            Ok(match dt {
                "float32" => Data::F32(raw.iter().map(|&v| (v * scale + min) as f32).collect()),
                _ => Data::I32(raw.iter().map(|&v| (v * scale + min).round() as i32).collect()),
            })
        }
        (dt, qd) => Err(format!("dtype '{dt}' stored as '{}' is not supported", qd.unwrap_or(dt))),
    }
}
