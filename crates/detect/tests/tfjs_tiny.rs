//! The TF.js reader and executor against TF.js itself: a hand-made tiny graph
//! (`fixtures/detector/tiny`, written by `tools/detector/reference.mjs
//! --tiny` with @tensorflow/tfjs 4.22's CPU backend) through every op the
//! CenterNet graph uses, its weights float16-, uint8-quantised and plain,
//! with TF.js's value of every node.

use mvassoc_detect::tfjs::{Data, GraphModel, Tensor};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn tiny() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/detector/tiny")
}

fn expected() -> Value {
    serde_json::from_str(&std::fs::read_to_string(tiny().join("expected.json")).unwrap()).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect()
}

fn out_shape(e: &Value) -> Vec<usize> {
    e["input"]["shape"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as usize).collect()
}

fn values(t: &Tensor) -> Vec<f64> {
    t.f64s()
}

#[test]
fn every_weight_decodes_as_tfjs_decodes_it() {
    let m = GraphModel::load(&tiny().join("model.json")).unwrap();
    let e = expected();
    let weights = e["weights"].as_object().unwrap();
    assert_eq!(weights.len(), m.weights.len());
    for (name, w) in weights {
        let t = &m.weights[name];
        let shape: Vec<usize> = w["shape"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as usize).collect();
        assert_eq!(t.shape, shape, "{name}");
        // Exact: the decoded f32 (or int32) is what TF.js holds (the fixture
        // writes each f32 in its shortest form).
        let f32s = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect::<Vec<_>>();
        assert_eq!(f32s(values(t)), f32s(floats(&w["values"])), "{name} ({})", w["quantization"]);
    }
}

#[test]
fn every_node_computes_what_tfjs_computes() {
    let m = GraphModel::load(&tiny().join("model.json")).unwrap();
    let e = expected();
    let input = &e["input"];
    let shape: Vec<usize> = input["shape"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as usize).collect();
    let x = Tensor::f32(shape, floats(&input["values"]).iter().map(|&v| v as f32).collect());
    let nodes = e["nodes"].as_object().unwrap();
    let names: Vec<&str> = nodes.keys().map(String::as_str).collect();
    let out = m.execute(&[(input["name"].as_str().unwrap(), x)], &names).unwrap();
    let mut ops = std::collections::BTreeSet::new();
    for (name, got) in names.iter().zip(&out) {
        let want = &nodes[*name];
        ops.insert(want["op"].as_str().unwrap().to_string());
        let shape: Vec<usize> = want["shape"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as usize).collect();
        assert_eq!(got.shape, shape, "{name}");
        assert_eq!(got.dtype(), want["dtype"].as_str().unwrap(), "{name}");
        let (g, w) = (values(got), floats(&want["values"]));
        for (k, (a, b)) in g.iter().zip(&w).enumerate() {
            let tol = 1e-5 * (1.0 + b.abs());
            assert!((a - b).abs() <= tol, "{name}[{k}]: {a} against TF.js's {b}");
        }
        if let Data::I32(_) | Data::Bool(_) = got.data {
            assert_eq!(g, w, "{name}: integers are exact");
        }
    }
    // Only the outputs asked for: the hard-swishes are then computed in one
    // pass each (their inner nodes are no one's output), to the same values.
    let finals = ["detections", "keypoints", "wh", "stem/hard_swish/mul_1"];
    let x = Tensor::f32(out_shape(&e), floats(&input["values"]).iter().map(|&v| v as f32).collect());
    let alone = m.execute(&[(input["name"].as_str().unwrap(), x)], &finals).unwrap();
    for (name, got) in finals.iter().zip(&alone) {
        let k = names.iter().position(|n| n == name).unwrap();
        assert_eq!(got, &out[k], "{name}: alone and with every node fetched");
    }
    for op in ["_FusedConv2D", "FusedDepthwiseConv2dNative", "DepthwiseConv2dNative", "Conv2D", "MaxPool", "Mean", "ResizeBilinear", "TopKV2", "GatherV2", "StridedSlice", "FloorDiv", "FloorMod", "Equal", "Cast", "ConcatV2"] {
        assert!(ops.contains(op), "the fixture exercises {op}");
    }
}

#[test]
fn a_broken_manifest_is_a_one_line_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let copy = |bin: Option<&[u8]>, json: &dyn Fn(&mut Value)| -> String {
        let mut m: Value = serde_json::from_str(&std::fs::read_to_string(tiny().join("model.json")).unwrap()).unwrap();
        json(&mut m);
        std::fs::write(dir.path().join("model.json"), serde_json::to_string(&m).unwrap()).unwrap();
        let _ = std::fs::remove_file(dir.path().join("group1-shard1of1.bin"));
        if let Some(b) = bin {
            std::fs::write(dir.path().join("group1-shard1of1.bin"), b).unwrap();
        }
        match GraphModel::load(&dir.path().join("model.json")) {
            Ok(_) => panic!("accepted"),
            Err(e) => e.to_string(),
        }
    };
    let bin = std::fs::read(tiny().join("group1-shard1of1.bin")).unwrap();
    let mut longer = bin.clone();
    longer.push(0);
    let cases: Vec<(String, &[&str])> = vec![
        (copy(None, &|_| {}), &["group1-shard1of1.bin", "cannot be read"]),
        (copy(Some(&bin[..bin.len() - 3]), &|_| {}), &["model.json", "needs", "bytes"]),
        (copy(Some(&longer), &|_| {}), &["model.json", "the manifest's weights"]),
        (copy(Some(&bin), &|m| m["weightsManifest"][0]["weights"][0]["dtype"] = "complex64".into()), &["model.json", "complex64"]),
        (copy(Some(&bin), &|m| m["modelTopology"]["node"][5]["input"][0] = "nowhere".into()), &["model.json", "'nowhere', which is not a node"]),
    ];
    for (e, want) in cases {
        assert!(want.iter().all(|w| e.contains(w)), "{e} should contain {want:?}");
        assert!(!e.contains('\n'), "one line: {e}");
    }
}
