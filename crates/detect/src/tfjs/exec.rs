//! Runs a TF.js graph model: each node's op as tfjs-converter 4.22 maps it
//! (`operations/executors/*`) and as tfjs-backend-cpu computes it, node by
//! node in graph order, each value dropped after its last use.
//!
//! The graph is NHWC with HWIO filters and TensorFlow's SAME padding, which
//! pads stride-2 layers asymmetrically; candle's `conv2d` is NCHW with
//! symmetric padding and runs a grouped (depthwise) convolution as one
//! convolution per group. So the convolutions are written here on the NHWC
//! buffers: a 1x1 convolution is one matrix product, a KxK one a matrix
//! product of its im2col patches (both on `gemm`, candle's CPU matmul
//! kernels), a depthwise one a direct loop over rows in parallel. Elementwise ops compute in f64
//! and store f32, as the CPU kernels do.

use super::model::{GraphModel, Node};
use super::tensor::{Data, Tensor};
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::Arc;

/// A node that cannot run: the node, its op and why.
#[derive(Debug, thiserror::Error)]
#[error("node '{node}' ({op}): {why}")]
pub struct ExecError {
    /// The node's name.
    pub node: String,
    /// Its op.
    pub op: String,
    /// What is wrong.
    pub why: String,
}

type R<T> = Result<T, String>;

impl GraphModel {
    /// Runs the graph on `feeds` (Placeholder name → value) and returns the
    /// named nodes' first outputs (`name` or `name:k`), in order.
    pub fn execute(&self, feeds: &[(&str, Tensor)], outputs: &[&str]) -> Result<Vec<Tensor>, ExecError> {
        let top = |why: String| ExecError { node: String::new(), op: String::new(), why };
        let mut wanted = Vec::with_capacity(outputs.len());
        for o in outputs {
            let (name, k) = match o.rsplit_once(':') {
                Some((a, b)) if b.chars().all(|c| c.is_ascii_digit()) => (a, b.parse().unwrap_or(0)),
                _ => (*o, 0),
            };
            let node = *self.index.get(name).ok_or_else(|| top(format!("'{o}' is not a node of {}", self.path.display())))?;
            wanted.push((node, k));
        }
        // Only what the outputs need, each value kept until its last use.
        let mut needed = vec![false; self.nodes.len()];
        let mut stack: Vec<usize> = wanted.iter().map(|w| w.0).collect();
        while let Some(k) = stack.pop() {
            if !std::mem::replace(&mut needed[k], true) {
                stack.extend(self.nodes[k].inputs.iter().map(|i| i.node));
            }
        }
        let (hswish, folded) = self.hard_swishes(&needed, &wanted);
        let mut last_use = vec![0usize; self.nodes.len()];
        for (k, n) in self.nodes.iter().enumerate() {
            if needed[k] && !folded[k] {
                let inputs = match hswish.get(&k) {
                    Some(h) => vec![h.x],
                    None => n.inputs.clone(),
                };
                for i in inputs {
                    last_use[i.node] = last_use[i.node].max(k);
                }
            }
        }
        for &(w, _) in &wanted {
            last_use[w] = usize::MAX;
        }
        let feeds: HashMap<&str, &Tensor> = feeds.iter().map(|(n, t)| (*n, t)).collect();
        // MVASSOC_TFJS_PROFILE=1: time per op on stderr (where a port is slow).
        let profile = std::env::var_os("MVASSOC_TFJS_PROFILE").is_some();
        let mut spent: HashMap<&str, (f64, usize)> = HashMap::new();
        let mut values: Vec<Option<Vec<Arc<Tensor>>>> = vec![None; self.nodes.len()];
        for (k, n) in self.nodes.iter().enumerate() {
            if !needed[k] || folded[k] {
                continue;
            }
            let err = |why: String| ExecError { node: n.name.clone(), op: n.op.clone(), why };
            let out = match n.op.as_str() {
                "Placeholder" => vec![Arc::new((*feeds.get(n.name.as_str()).ok_or_else(|| err("no value was fed for this input".into()))?).clone())],
                "Const" => vec![self.weights[&n.name].clone()],
                _ if hswish.contains_key(&k) => {
                    let h = &hswish[&k];
                    let x = values[h.x.node].as_ref().and_then(|v| v.get(h.x.output)).ok_or_else(|| err("the hard-swish input is gone".into()))?;
                    vec![Arc::new(hard_swish(x, h.c, h.three).map_err(err)?)]
                }
                _ => {
                    let ins: Vec<&Tensor> = n
                        .inputs
                        .iter()
                        .map(|i| {
                            values[i.node]
                                .as_ref()
                                .and_then(|v| v.get(i.output))
                                .map(|t| t.as_ref())
                                .ok_or_else(|| err(format!("input {} has no output {}", self.nodes[i.node].name, i.output)))
                        })
                        .collect::<Result<_, _>>()?;
                    let t = std::time::Instant::now();
                    let out = run_op(n, &ins).map_err(err)?;
                    if profile {
                        let e = spent.entry(n.op.as_str()).or_default();
                        e.0 += t.elapsed().as_secs_f64();
                        e.1 += 1;
                    }
                    out.into_iter().map(Arc::new).collect()
                }
            };
            values[k] = Some(out);
            let inputs = match hswish.get(&k) {
                Some(h) => vec![h.x],
                None => n.inputs.clone(),
            };
            for i in inputs {
                if last_use[i.node] == k {
                    values[i.node] = None;
                }
            }
        }
        if profile {
            let mut v: Vec<_> = spent.into_iter().collect();
            v.sort_by(|a, b| b.1 .0.total_cmp(&a.1 .0));
            for (op, (secs, n)) in v {
                eprintln!("{op:>28}: {:8.2} ms in {n} nodes", secs * 1e3);
            }
        }
        wanted
            .iter()
            .map(|&(w, k)| {
                values[w].as_ref().and_then(|v| v.get(k)).map(|t| t.as_ref().clone()).ok_or_else(|| top(format!("node '{}' has no output {k}", self.nodes[w].name)))
            })
            .collect()
    }
}

/// A hard-swish as the MobileNetV3 graphs write it, four nodes on `x`:
/// `Mul(Mul(c, x), Relu6(Add(x, three)))` (c is float16(1/6), three 3.0).
struct HardSwish {
    x: super::model::Input,
    c: f32,
    three: f32,
}

impl GraphModel {
    /// The hard-swishes among the needed nodes whose three inner nodes feed
    /// nothing else (those are then `folded`: computed inside the last node,
    /// one pass instead of four with the same f32 operations in the same
    /// order, so the values are the graph's).
    fn hard_swishes(&self, needed: &[bool], wanted: &[(usize, usize)]) -> (HashMap<usize, HardSwish>, Vec<bool>) {
        let mut consumers = vec![0usize; self.nodes.len()];
        for (k, n) in self.nodes.iter().enumerate() {
            if needed[k] {
                for i in &n.inputs {
                    consumers[i.node] += 1;
                }
            }
        }
        for &(w, _) in wanted {
            consumers[w] += 1;
        }
        let scalar = |k: usize| -> Option<f32> {
            let n = &self.nodes[k];
            (n.op == "Const").then(|| self.weights.get(&n.name)).flatten().filter(|t| t.len() == 1).and_then(|t| t.as_f32().ok().map(|v| v[0]))
        };
        let only = |i: &super::model::Input| i.output == 0 && consumers[i.node] == 1;
        let mut out = HashMap::new();
        let mut folded = vec![false; self.nodes.len()];
        for (k, n) in self.nodes.iter().enumerate() {
            if !needed[k] || n.op != "Mul" || n.inputs.len() != 2 {
                continue;
            }
            for (mi, ri) in [(0, 1), (1, 0)] {
                let (m, r) = (n.inputs[mi], n.inputs[ri]);
                let (mn, rn) = (&self.nodes[m.node], &self.nodes[r.node]);
                if !(only(&m) && only(&r) && mn.op == "Mul" && rn.op == "Relu6" && mn.inputs.len() == 2 && rn.inputs.len() == 1) {
                    continue;
                }
                let a = rn.inputs[0];
                let an = &self.nodes[a.node];
                if !(only(&a) && an.op == "Add" && an.inputs.len() == 2) {
                    continue;
                }
                // Mul(c, x) either way round, Add(x, 3) either way round, the same x.
                let mx = [(0, 1), (1, 0)].into_iter().find_map(|(ci, xi)| scalar(mn.inputs[ci].node).map(|c| (c, mn.inputs[xi])));
                let ax = [(0, 1), (1, 0)].into_iter().find_map(|(ci, xi)| scalar(an.inputs[ci].node).map(|t| (t, an.inputs[xi])));
                if let (Some((c, x)), Some((three, x2))) = (mx, ax) {
                    if x == x2 && scalar(x.node).is_none() {
                        out.insert(k, HardSwish { x, c, three });
                        folded[m.node] = true;
                        folded[r.node] = true;
                        folded[a.node] = true;
                        break;
                    }
                }
            }
        }
        (out, folded)
    }
}

/// `(c * x) * min(max(x + three, 0), 6)` in f32, each operation as the graph's node does it.
fn hard_swish(x: &Tensor, c: f32, three: f32) -> R<Tensor> {
    let v = x
        .as_f32()?
        .par_iter()
        .with_min_len(4096)
        .map(|&x| {
            let m = c * x;
            let r = (x + three).clamp(0.0, 6.0);
            m * r
        })
        .collect();
    Ok(Tensor::f32(x.shape.clone(), v))
}

fn arg<'a>(ins: &[&'a Tensor], k: usize) -> R<&'a Tensor> {
    ins.get(k).copied().ok_or_else(|| format!("input {k} is missing"))
}

fn run_op(n: &Node, ins: &[&Tensor]) -> R<Vec<Tensor>> {
    let one = |t: Tensor| Ok(vec![t]);
    match n.op.as_str() {
        "Identity" => one(arg(ins, 0)?.clone()),
        "_FusedConv2D" | "Conv2D" => {
            let (ops, bias) = fused(n, ins)?;
            one(conv2d(arg(ins, 0)?, arg(ins, 1)?, bias, &conv_params(n)?, ops.activation)?)
        }
        "FusedDepthwiseConv2dNative" | "DepthwiseConv2dNative" => {
            let (ops, bias) = fused(n, ins)?;
            one(depthwise(arg(ins, 0)?, arg(ins, 1)?, bias, &conv_params(n)?, ops.activation)?)
        }
        "MaxPool" => one(max_pool(n, arg(ins, 0)?)?),
        "Add" | "AddV2" => one(binary(arg(ins, 0)?, arg(ins, 1)?, |a, b| a + b, |a, b| a.wrapping_add(b))?),
        "Sub" => one(binary(arg(ins, 0)?, arg(ins, 1)?, |a, b| a - b, |a, b| a.wrapping_sub(b))?),
        "Mul" => one(binary(arg(ins, 0)?, arg(ins, 1)?, |a, b| a * b, |a, b| a.wrapping_mul(b))?),
        "FloorDiv" => one(binary(arg(ins, 0)?, arg(ins, 1)?, |a, b| (a as f64 / b as f64).floor() as f32, |a, b| (a as f64 / b as f64).floor() as i32)?),
        "FloorMod" | "Mod" => one(binary(arg(ins, 0)?, arg(ins, 1)?, |a, b| floor_mod_f(a as f64, b as f64) as f32, floor_mod_i)?),
        "Equal" => one(equal(arg(ins, 0)?, arg(ins, 1)?)?),
        "Relu" => one(unary(arg(ins, 0)?, |x| x.max(0.0))?),
        "Relu6" => one(unary(arg(ins, 0)?, |x| x.clamp(0.0, 6.0))?),
        "Sigmoid" => one(unary(arg(ins, 0)?, |x| 1.0 / (1.0 + (-x).exp()))?),
        "LeakyRelu" => {
            let alpha = n.attr("alpha").and_then(|a| a.float()).unwrap_or(0.2);
            one(unary(arg(ins, 0)?, move |x| if x < 0.0 { alpha * x } else { x })?)
        }
        "Mean" => one(mean(n, arg(ins, 0)?, arg(ins, 1)?)?),
        "ConcatV2" => {
            let (tensors, axis) = ins.split_at(ins.len().saturating_sub(1));
            one(concat(tensors, axis.first().ok_or("no axis")?)?)
        }
        "ResizeBilinear" => one(resize_bilinear_op(n, arg(ins, 0)?, arg(ins, 1)?)?),
        "Cast" => one(cast(n, arg(ins, 0)?)?),
        "Reshape" => one(reshape(arg(ins, 0)?, &arg(ins, 1)?.ints())?),
        "ExpandDims" => {
            let x = arg(ins, 0)?;
            let axis = *arg(ins, 1)?.ints().first().ok_or("no axis")?;
            let r = x.shape.len() as i64;
            let a = if axis < 0 { axis + r + 1 } else { axis };
            if !(0..=r).contains(&a) {
                return Err(format!("axis {axis} of a rank-{r} tensor"));
            }
            let mut shape = x.shape.clone();
            shape.insert(a as usize, 1);
            one(Tensor { shape, data: x.data.clone() })
        }
        "TopKV2" => topk(n, arg(ins, 0)?, arg(ins, 1)?),
        "GatherV2" => one(gather(arg(ins, 0)?, arg(ins, 1)?, ins.get(2).map(|a| a.ints()).and_then(|v| v.first().copied()).unwrap_or(0), n)?),
        "StridedSlice" => one(strided_slice(n, arg(ins, 0)?, &arg(ins, 1)?.ints(), &arg(ins, 2)?.ints(), &arg(ins, 3)?.ints())?),
        op => Err(format!("op {op} is not supported by this reader")),
    }
}

/// What a fused convolution adds after the convolution.
struct Fused {
    activation: Activation,
}

#[derive(Clone, Copy, PartialEq)]
enum Activation {
    None,
    Relu,
    Relu6,
}

/// The fused ops of `_FusedConv2D`/`FusedDepthwiseConv2dNative` (BiasAdd and an
/// optional activation, as tfjs-converter's `convolution.ts` reads them) and the bias.
fn fused<'a>(n: &Node, ins: &[&'a Tensor]) -> R<(Fused, Option<&'a [f32]>)> {
    if !n.op.starts_with("Fused") && !n.op.starts_with("_Fused") {
        return Ok((Fused { activation: Activation::None }, None));
    }
    let ops = n.attr("fused_ops").and_then(|a| a.strings()).unwrap_or_default();
    let num_args = n.attr("num_args").and_then(|a| a.int()).unwrap_or(0);
    let (extra, act) = (ops.first().map(String::as_str), ops.get(1).map(String::as_str));
    let bias = match extra {
        Some("BiasAdd") => {
            if num_args != 1 {
                return Err(format!("BiasAdd with num_args {num_args}"));
            }
            Some(arg(ins, 2)?.as_f32()?)
        }
        None => None,
        Some(e) => return Err(format!("fused op {e} is not supported")),
    };
    let activation = match act {
        None => Activation::None,
        Some("Relu") => Activation::Relu,
        Some("Relu6") => Activation::Relu6,
        Some(a) => return Err(format!("fused activation {a} is not supported")),
    };
    Ok((Fused { activation }, bias))
}

/// Strides and padding of a convolution (NHWC, dilation 1).
struct ConvParams {
    stride: [usize; 2],
    same: bool,
}

fn conv_params(n: &Node) -> R<ConvParams> {
    let s = n.attr("strides").and_then(|a| a.ints()).unwrap_or_else(|| vec![1, 1, 1, 1]);
    if s.len() != 4 || s[1] < 1 || s[2] < 1 {
        return Err(format!("strides {s:?}"));
    }
    let pad = n.attr("padding").and_then(|a| a.string()).unwrap_or_else(|| "VALID".into());
    if let Some(f) = n.attr("data_format").and_then(|a| a.string()) {
        if f != "NHWC" {
            return Err(format!("data_format {f} (only NHWC)"));
        }
    }
    if let Some(d) = n.attr("dilations").and_then(|a| a.ints()) {
        if d.iter().any(|&x| x != 1) {
            return Err(format!("dilations {d:?} (only 1)"));
        }
    }
    let same = match pad.as_str() {
        "SAME" => true,
        "VALID" => false,
        p => return Err(format!("padding {p}")),
    };
    Ok(ConvParams { stride: [s[1] as usize, s[2] as usize], same })
}

/// TensorFlow's output size and (top/left) padding along one axis.
fn out_and_pad(input: usize, k: usize, stride: usize, same: bool) -> (usize, usize) {
    if same {
        let out = input.div_ceil(stride);
        let total = ((out - 1) * stride + k).saturating_sub(input);
        (out, total / 2)
    } else {
        ((input + 1).saturating_sub(k).div_ceil(stride), 0)
    }
}

/// A sliding window over an NHWC input: its size, channels, kernel, strides
/// and top/left padding.
struct Window {
    h: usize,
    w: usize,
    c: usize,
    kh: usize,
    kw: usize,
    stride: [usize; 2],
    pad: [usize; 2],
}

impl Window {
    /// Calls `f(ky * kw + kx, offset of the input pixel's channels)` for each
    /// tap of output pixel (oy, ox) of image `b` that lies inside the input,
    /// in (ky, kx) order.
    #[inline]
    fn taps(&self, b: usize, oy: usize, ox: usize, mut f: impl FnMut(usize, usize)) {
        for ky in 0..self.kh {
            let iy = (oy * self.stride[0] + ky) as isize - self.pad[0] as isize;
            if iy < 0 || iy >= self.h as isize {
                continue;
            }
            for kx in 0..self.kw {
                let ix = (ox * self.stride[1] + kx) as isize - self.pad[1] as isize;
                if ix < 0 || ix >= self.w as isize {
                    continue;
                }
                f(ky * self.kw + kx, ((b * self.h + iy as usize) * self.w + ix as usize) * self.c);
            }
        }
    }
}

fn nhwc(t: &Tensor) -> R<[usize; 4]> {
    match t.shape[..] {
        [n, h, w, c] => Ok([n, h, w, c]),
        _ => Err(format!("a [N,H,W,C] tensor was expected, not {:?}", t.shape)),
    }
}

fn activate(v: &mut [f32], bias: Option<&[f32]>, act: Activation, c: usize) {
    v.par_chunks_mut(c.max(1) * 256).for_each(|chunk| {
        for (k, x) in chunk.iter_mut().enumerate() {
            let mut y = *x;
            if let Some(b) = bias {
                y += b[k % c];
            }
            *x = match act {
                Activation::None => y,
                Activation::Relu => y.max(0.0),
                Activation::Relu6 => y.clamp(0.0, 6.0),
            };
        }
    });
}

/// `bias + [m, k] x [k, n]`, row-major, by `gemm` (the kernels candle's CPU
/// matmul calls) straight into the output: the bias is written first and
/// accumulated onto, so neither operand nor the result is copied (through
/// candle tensors a convolution cost three extra passes over its maps).
fn matmul_bias(a: &[f32], m: usize, k: usize, b: &[f32], n: usize, bias: Option<&[f32]>) -> Vec<f32> {
    assert!(a.len() == m * k && b.len() == k * n && bias.is_none_or(|x| x.len() == n), "matmul shapes");
    let mut out = match bias {
        Some(bias) => bias.repeat(m),
        None => vec![0f32; m * n],
    };
    if m == 0 || n == 0 || k == 0 {
        return out;
    }
    let threads = rayon::current_num_threads();
    let par = if threads > 1 && m * n * k > 1 << 16 { gemm::Parallelism::Rayon(threads) } else { gemm::Parallelism::None };
    // SAFETY: the three buffers are live and exactly m x n, m x k and k x n
    // row-major (checked above); column stride 1, row stride the width; the
    // output does not alias the inputs.
    unsafe {
        gemm::gemm(m, n, k, out.as_mut_ptr(), 1, n as isize, true, a.as_ptr(), 1, k as isize, b.as_ptr(), 1, n as isize, 1.0, 1.0, false, false, false, par);
    }
    out
}

fn conv2d(x: &Tensor, f: &Tensor, bias: Option<&[f32]>, p: &ConvParams, act: Activation) -> R<Tensor> {
    let [n, h, w, c] = nhwc(x)?;
    let [kh, kw, ci, co] = match f.shape[..] {
        [a, b, c, d] => [a, b, c, d],
        _ => return Err(format!("filter shape {:?}", f.shape)),
    };
    if ci != c {
        return Err(format!("filter takes {ci} channels, the input has {c}"));
    }
    let xs = x.as_f32()?;
    let fs = f.as_f32()?;
    let (oh, pt) = out_and_pad(h, kh, p.stride[0], p.same);
    let (ow, pl) = out_and_pad(w, kw, p.stride[1], p.same);
    let rows = n * oh * ow;
    let mut out = if kh == 1 && kw == 1 && p.stride == [1, 1] {
        matmul_bias(xs, rows, c, fs, co, bias)
    } else {
        // im2col: each output pixel's patch, zero outside the image, in the
        // filter's (kh, kw, cin) order.
        let patch = kh * kw * c;
        let mut cols = vec![0f32; rows * patch];
        let win = Window { h, w, c, kh, kw, stride: p.stride, pad: [pt, pl] };
        cols.par_chunks_mut(ow * patch).enumerate().for_each(|(r, row)| {
            let (b, oy) = (r / oh, r % oh);
            for ox in 0..ow {
                win.taps(b, oy, ox, |tap, src| {
                    let dst = ox * patch + tap * c;
                    row[dst..dst + c].copy_from_slice(&xs[src..src + c]);
                });
            }
        });
        matmul_bias(&cols, rows, patch, fs, co, bias)
    };
    if act != Activation::None {
        activate(&mut out, None, act, co);
    }
    Ok(Tensor::f32(vec![n, oh, ow, co], out))
}

fn depthwise(x: &Tensor, f: &Tensor, bias: Option<&[f32]>, p: &ConvParams, act: Activation) -> R<Tensor> {
    let [n, h, w, c] = nhwc(x)?;
    let [kh, kw, fc, mult] = match f.shape[..] {
        [a, b, c, d] => [a, b, c, d],
        _ => return Err(format!("filter shape {:?}", f.shape)),
    };
    if fc != c || mult != 1 {
        return Err(format!("depthwise filter {:?} on {c} channels (channel multiplier 1 only)", f.shape));
    }
    let xs = x.as_f32()?;
    let fs = f.as_f32()?;
    let (oh, pt) = out_and_pad(h, kh, p.stride[0], p.same);
    let (ow, pl) = out_and_pad(w, kw, p.stride[1], p.same);
    // Each output starts from its bias (TF.js adds it after the sum: the
    // same value but for the order of one rounding).
    let mut out = match bias {
        Some(b) => b.repeat(n * oh * ow),
        None => vec![0f32; n * oh * ow * c],
    };
    let sx = p.stride[1];
    out.par_chunks_mut(ow * c).enumerate().for_each(|(r, row)| {
        let (b, oy) = (r / oh, r % oh);
        // Tap by tap over the whole output row: the columns a tap reaches
        // are one range, so the inner loops have no bounds to test. Each
        // output still sums its taps in (ky, kx) order.
        for ky in 0..kh {
            let iy = (oy * p.stride[0] + ky) as isize - pt as isize;
            if iy < 0 || iy >= h as isize {
                continue;
            }
            let src_row = &xs[(b * h + iy as usize) * w * c..][..w * c];
            for kx in 0..kw {
                let wk = &fs[(ky * kw + kx) * c..][..c];
                // ox with 0 <= ox * sx + kx - pl < w.
                let lo = pl.saturating_sub(kx).div_ceil(sx);
                let hi = if w + pl > kx { ((w + pl - kx - 1) / sx + 1).min(ow) } else { 0 };
                for ox in lo..hi {
                    let ix = ox * sx + kx - pl;
                    let src = &src_row[ix * c..][..c];
                    let acc = &mut row[ox * c..][..c];
                    for ((a, &s), &k) in acc.iter_mut().zip(src).zip(wk) {
                        *a += s * k;
                    }
                }
            }
        }
    });
    if act != Activation::None {
        activate(&mut out, None, act, c);
    }
    Ok(Tensor::f32(vec![n, oh, ow, c], out))
}

fn max_pool(n: &Node, x: &Tensor) -> R<Tensor> {
    let [b, h, w, c] = nhwc(x)?;
    let k = n.attr("ksize").and_then(|a| a.ints()).ok_or("no ksize")?;
    let p = conv_params(n)?;
    if k.len() != 4 {
        return Err(format!("ksize {k:?}"));
    }
    let (kh, kw) = (k[1] as usize, k[2] as usize);
    let xs = x.as_f32()?;
    let (oh, pt) = out_and_pad(h, kh, p.stride[0], p.same);
    let (ow, pl) = out_and_pad(w, kw, p.stride[1], p.same);
    let mut out = vec![f32::NEG_INFINITY; b * oh * ow * c];
    let win = Window { h, w, c, kh, kw, stride: p.stride, pad: [pt, pl] };
    out.par_chunks_mut(ow * c).enumerate().for_each(|(r, row)| {
        let (bb, oy) = (r / oh, r % oh);
        for ox in 0..ow {
            let m = &mut row[ox * c..(ox + 1) * c];
            win.taps(bb, oy, ox, |_, src| {
                for (a, &s) in m.iter_mut().zip(&xs[src..src + c]) {
                    // Picks an input value (no arithmetic): `Equal` with it is exact.
                    if s > *a {
                        *a = s;
                    }
                }
            });
        }
    });
    Ok(Tensor::f32(vec![b, oh, ow, c], out))
}

/// Numpy broadcasting of two shapes.
fn broadcast_shape(a: &[usize], b: &[usize]) -> R<Vec<usize>> {
    let r = a.len().max(b.len());
    (0..r)
        .map(|i| {
            let x = if i + a.len() >= r { a[i + a.len() - r] } else { 1 };
            let y = if i + b.len() >= r { b[i + b.len() - r] } else { 1 };
            match (x, y) {
                (x, y) if x == y => Ok(x),
                (1, y) => Ok(y),
                (x, 1) => Ok(x),
                _ => Err(format!("shapes {a:?} and {b:?} do not broadcast")),
            }
        })
        .collect()
}

/// For each element of `out`, the flat index into a tensor of shape `s` broadcast to it.
fn broadcast_index(s: &[usize], out: &[usize]) -> Vec<usize> {
    let r = out.len();
    let total: usize = out.iter().product();
    if s.iter().product::<usize>() == total {
        return (0..total).collect();
    }
    // Strides of s aligned to out's rank, 0 where s broadcasts.
    let mut strides = vec![0usize; r];
    let mut acc = 1;
    for i in (0..s.len()).rev() {
        let j = i + r - s.len();
        strides[j] = if s[i] == 1 { 0 } else { acc };
        acc *= s[i];
    }
    let mut idx = vec![0usize; total];
    let mut pos = vec![0usize; r];
    for v in idx.iter_mut() {
        *v = pos.iter().zip(&strides).map(|(p, s)| p * s).sum();
        for d in (0..r).rev() {
            pos[d] += 1;
            if pos[d] < out[d] {
                break;
            }
            pos[d] = 0;
        }
    }
    idx
}

/// How an operand of shape `s` is read for an output of shape `out`: every
/// element, one element, the last axis repeated, or a general broadcast.
enum Reader {
    Same,
    Scalar,
    Inner(usize),
    Index(Vec<usize>),
}

impl Reader {
    fn of(s: &[usize], out: &[usize]) -> Self {
        let n: usize = s.iter().product();
        if n == out.iter().product::<usize>() {
            Reader::Same
        } else if n == 1 {
            Reader::Scalar
        } else if s.last() == out.last() && s[..s.len() - 1].iter().all(|&d| d == 1) {
            Reader::Inner(n)
        } else {
            Reader::Index(broadcast_index(s, out))
        }
    }
    #[inline]
    fn at(&self, k: usize) -> usize {
        match self {
            Reader::Same => k,
            Reader::Scalar => 0,
            Reader::Inner(n) => k % n,
            Reader::Index(v) => v[k],
        }
    }
}

/// An elementwise op of two operands. Float operands are f32: one IEEE f32
/// add, subtract or multiply is the correctly rounded result that TF.js's
/// f64 arithmetic stored in a Float32Array also gives, and f32 keeps the
/// loops vectorised. The common layouts (equal shapes, a scalar, a
/// per-channel vector) have loops of their own.
fn binary(a: &Tensor, b: &Tensor, f: impl Fn(f32, f32) -> f32 + Sync + Send + Copy, g: impl Fn(i32, i32) -> i32) -> R<Tensor> {
    let shape = broadcast_shape(&a.shape, &b.shape)?;
    let total: usize = shape.iter().product();
    let (ra, rb) = (Reader::of(&a.shape, &shape), Reader::of(&b.shape, &shape));
    match (&a.data, &b.data) {
        (Data::I32(x), Data::I32(y)) => Ok(Tensor::i32(shape, (0..total).map(|k| g(x[ra.at(k)], y[rb.at(k)])).collect())),
        (Data::F32(x), Data::F32(y)) => {
            const CHUNK: usize = 1 << 14;
            let mut v = vec![0f32; total];
            match (&ra, &rb) {
                (Reader::Same, Reader::Same) => v.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).zip(y.par_chunks(CHUNK)).for_each(|((o, x), y)| {
                    for ((o, &a), &b) in o.iter_mut().zip(x).zip(y) {
                        *o = f(a, b);
                    }
                }),
                (Reader::Same, Reader::Scalar) => v.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(|(o, x)| {
                    for (o, &a) in o.iter_mut().zip(x) {
                        *o = f(a, y[0]);
                    }
                }),
                (Reader::Scalar, Reader::Same) => v.par_chunks_mut(CHUNK).zip(y.par_chunks(CHUNK)).for_each(|(o, y)| {
                    for (o, &b) in o.iter_mut().zip(y) {
                        *o = f(x[0], b);
                    }
                }),
                (Reader::Same, Reader::Inner(c)) | (Reader::Inner(c), Reader::Same) => {
                    let (big, small, swap) = if matches!(ra, Reader::Same) { (x, y, false) } else { (y, x, true) };
                    let c = *c;
                    let rows = (CHUNK / c).max(1) * c;
                    v.par_chunks_mut(rows).zip(big.par_chunks(rows)).for_each(|(o, big)| {
                        for (o, big) in o.chunks_mut(c).zip(big.chunks(c)) {
                            for ((o, &p), &q) in o.iter_mut().zip(big).zip(small) {
                                *o = if swap { f(q, p) } else { f(p, q) };
                            }
                        }
                    });
                }
                _ => v.par_iter_mut().with_min_len(4096).enumerate().for_each(|(k, o)| *o = f(x[ra.at(k)], y[rb.at(k)])),
            }
            Ok(Tensor::f32(shape, v))
        }
        _ => Err(format!("{} and {} operands", a.dtype(), b.dtype())),
    }
}

fn floor_mod_f(a: f64, b: f64) -> f64 {
    let r = a % b;
    if (a < 0.0 && b < 0.0) || (a >= 0.0 && b >= 0.0) {
        r
    } else {
        (r + b) % b
    }
}

fn floor_mod_i(a: i32, b: i32) -> i32 {
    if b == 0 {
        return 0;
    }
    let r = a % b;
    if (a < 0 && b < 0) || (a >= 0 && b >= 0) {
        r
    } else {
        (r + b) % b
    }
}

fn equal(a: &Tensor, b: &Tensor) -> R<Tensor> {
    let shape = broadcast_shape(&a.shape, &b.shape)?;
    let (ia, ib) = (broadcast_index(&a.shape, &shape), broadcast_index(&b.shape, &shape));
    let v = match (&a.data, &b.data) {
        (Data::F32(x), Data::F32(y)) => ia.iter().zip(&ib).map(|(&i, &j)| x[i] == y[j]).collect(),
        (Data::I32(x), Data::I32(y)) => ia.iter().zip(&ib).map(|(&i, &j)| x[i] == y[j]).collect(),
        _ => return Err(format!("{} and {} operands", a.dtype(), b.dtype())),
    };
    Ok(Tensor { shape, data: Data::Bool(v) })
}

fn unary(x: &Tensor, f: impl Fn(f64) -> f64 + Sync) -> R<Tensor> {
    let v = x.as_f32()?.par_iter().with_min_len(4096).map(|&a| f(a as f64) as f32).collect();
    Ok(Tensor::f32(x.shape.clone(), v))
}

/// `Mean` as the CPU kernel: each element divided by the count first, then summed (f64).
fn mean(n: &Node, x: &Tensor, axes: &Tensor) -> R<Tensor> {
    let r = x.shape.len() as i64;
    let mut ax: Vec<usize> = axes.ints().iter().map(|&a| if a < 0 { a + r } else { a }).map(|a| a as usize).collect();
    ax.sort_unstable();
    ax.dedup();
    if ax.iter().any(|&a| a >= x.shape.len()) {
        return Err(format!("axes {:?} of a rank-{r} tensor", axes.ints()));
    }
    let keep = n.attr("keep_dims").and_then(|a| a.bool()).unwrap_or(false);
    let count: usize = ax.iter().map(|&a| x.shape[a]).product();
    let kept: Vec<usize> = x.shape.iter().enumerate().map(|(i, &d)| if ax.contains(&i) { 1 } else { d }).collect();
    let xs = x.as_f32()?;
    let mut acc = vec![0f64; kept.iter().product()];
    let nf = count as f32;
    let r = x.shape.len();
    if r >= 3 && ax == (1..r - 1).collect::<Vec<_>>() {
        // NHWC over H and W (squeeze-excite): per image, per channel.
        let (n, c) = (x.shape[0], x.shape[r - 1]);
        let per = xs.len() / n.max(1);
        for b in 0..n {
            let a = &mut acc[b * c..(b + 1) * c];
            for px in xs[b * per..(b + 1) * per].chunks_exact(c) {
                for (a, &v) in a.iter_mut().zip(px) {
                    *a += (v / nf) as f64;
                }
            }
        }
    } else {
        let idx = broadcast_index(&kept, &x.shape);
        for (k, &v) in xs.iter().enumerate() {
            acc[idx[k]] += (v / nf) as f64;
        }
    }
    let shape = if keep { kept } else { x.shape.iter().enumerate().filter(|(i, _)| !ax.contains(i)).map(|(_, &d)| d).collect() };
    Ok(Tensor::f32(shape, acc.into_iter().map(|v| v as f32).collect()))
}

fn concat(ts: &[&Tensor], axis: &Tensor) -> R<Tensor> {
    let first = ts.first().ok_or("nothing to concatenate")?;
    let r = first.shape.len() as i64;
    let a = *axis.ints().first().ok_or("no axis")?;
    let a = if a < 0 { a + r } else { a } as usize;
    if a >= first.shape.len() {
        return Err(format!("axis {a} of rank {r}"));
    }
    let outer: usize = first.shape[..a].iter().product();
    let mut shape = first.shape.clone();
    shape[a] = 0;
    for t in ts {
        if t.shape.len() != first.shape.len() || t.shape.iter().enumerate().any(|(i, &d)| i != a && d != first.shape[i]) {
            return Err(format!("shapes {:?} and {:?} do not concatenate on axis {a}", first.shape, t.shape));
        }
        shape[a] += t.shape[a];
    }
    let chunk = |t: &Tensor| t.shape[a..].iter().product::<usize>();
    match first.data {
        Data::F32(_) => {
            let mut v = Vec::with_capacity(shape.iter().product());
            for o in 0..outer {
                for t in ts {
                    let s = chunk(t);
                    v.extend_from_slice(&t.as_f32()?[o * s..(o + 1) * s]);
                }
            }
            Ok(Tensor::f32(shape, v))
        }
        Data::I32(_) => {
            let mut v = Vec::with_capacity(shape.iter().product());
            for o in 0..outer {
                for t in ts {
                    let s = chunk(t);
                    let Data::I32(d) = &t.data else { return Err("mixed dtypes".into()) };
                    v.extend_from_slice(&d[o * s..(o + 1) * s]);
                }
            }
            Ok(Tensor::i32(shape, v))
        }
        Data::Bool(_) => Err("bool concatenation".into()),
    }
}

fn resize_bilinear_op(n: &Node, x: &Tensor, size: &Tensor) -> R<Tensor> {
    let s = size.ints();
    if s.len() != 2 || s[0] < 1 || s[1] < 1 {
        return Err(format!("size {s:?}"));
    }
    let align = n.attr("align_corners").and_then(|a| a.bool()).unwrap_or(false);
    let half = n.attr("half_pixel_centers").and_then(|a| a.bool()).unwrap_or(false);
    resize_bilinear(x, s[0] as usize, s[1] as usize, align, half)
}

/// `tf.image.resizeBilinear` as tfjs-backend-cpu 4.22's `ResizeBilinear`
/// computes it (NHWC; f64 arithmetic, stored f32). With both flags false
/// (the default, and the detectors' preprocessing) source coordinates are
/// `scale * r`, TensorFlow 1's mapping, not the half-pixel one.
pub fn resize_bilinear(x: &Tensor, oh: usize, ow: usize, align_corners: bool, half_pixel: bool) -> R<Tensor> {
    let [b, h, w, c] = nhwc(x)?;
    let xs = x.as_f32()?;
    let eff = |inp: usize, out: usize| -> f64 {
        let (i, o) = if align_corners && out > 1 { (inp - 1, out - 1) } else { (inp, out) };
        i as f64 / o as f64
    };
    let (sy, sx) = (eff(h, oh), eff(w, ow));
    let src = |scale: f64, k: usize, len: usize| -> (usize, usize, f64) {
        let f = if half_pixel { scale * (k as f64 + 0.5) - 0.5 } else { scale * k as f64 };
        let lo = f.floor().max(0.0) as usize;
        let hi = (f.ceil() as usize).min(len - 1);
        (lo.min(len - 1), hi, f - lo as f64)
    };
    let cols: Vec<(usize, usize, f64)> = (0..ow).map(|k| src(sx, k, w)).collect();
    let mut out = vec![0f32; b * oh * ow * c];
    out.par_chunks_mut(ow * c).enumerate().for_each(|(r, row)| {
        let (bb, oy) = (r / oh, r % oh);
        let (y0, y1, dy) = src(sy, oy, h);
        let base = bb * h * w * c;
        for (ox, &(x0, x1, dx)) in cols.iter().enumerate() {
            for ch in 0..c {
                let at = |y: usize, x: usize| xs[base + (y * w + x) * c + ch] as f64;
                let (tl, tr, bl, br) = (at(y0, x0), at(y0, x1), at(y1, x0), at(y1, x1));
                let top = tl + (tr - tl) * dx;
                let bottom = bl + (br - bl) * dx;
                row[ox * c + ch] = (top + (bottom - top) * dy) as f32;
            }
        }
    });
    Ok(Tensor::f32(vec![b, oh, ow, c], out))
}

fn cast(n: &Node, x: &Tensor) -> R<Tensor> {
    let to = n.attr("DstT").and_then(|a| a.dtype()).ok_or("no DstT")?;
    let shape = x.shape.clone();
    Ok(match (to.as_str(), &x.data) {
        ("DT_FLOAT", Data::F32(v)) => Tensor::f32(shape, v.clone()),
        ("DT_FLOAT", Data::I32(v)) => Tensor::f32(shape, v.iter().map(|&a| a as f32).collect()),
        ("DT_FLOAT", Data::Bool(v)) => Tensor::f32(shape, v.iter().map(|&a| a as u8 as f32).collect()),
        ("DT_INT32", Data::F32(v)) => Tensor::i32(shape, v.iter().map(|&a| a as i32).collect()),
        ("DT_INT32", Data::I32(v)) => Tensor::i32(shape, v.clone()),
        ("DT_INT32", Data::Bool(v)) => Tensor::i32(shape, v.iter().map(|&a| a as i32).collect()),
        ("DT_BOOL", _) => Tensor { shape, data: Data::Bool(x.f64s().iter().map(|&a| a != 0.0).collect()) },
        (t, _) => return Err(format!("cast to {t}")),
    })
}

fn reshape(x: &Tensor, spec: &[i64]) -> R<Tensor> {
    let total = x.len();
    let known: i64 = spec.iter().filter(|&&d| d >= 0).product();
    let mut shape = Vec::with_capacity(spec.len());
    for &d in spec {
        shape.push(if d < 0 {
            if known == 0 || total as i64 % known != 0 {
                return Err(format!("cannot reshape {:?} to {spec:?}", x.shape));
            }
            (total as i64 / known) as usize
        } else {
            d as usize
        });
    }
    if shape.iter().product::<usize>() != total {
        return Err(format!("cannot reshape {:?} to {spec:?}", x.shape));
    }
    Ok(Tensor { shape, data: x.data.clone() })
}

/// `tf.topk` along the last axis: descending values, equal values by
/// ascending index (tfjs-backend-cpu's `topKImpl` comparator).
fn topk(n: &Node, x: &Tensor, k: &Tensor) -> R<Vec<Tensor>> {
    let k = *k.ints().first().ok_or("no k")? as usize;
    let last = *x.shape.last().ok_or("a scalar")?;
    if k > last {
        return Err(format!("k {k} > {last}"));
    }
    let _sorted = n.attr("sorted").and_then(|a| a.bool()).unwrap_or(true);
    let xs = x.as_f32()?;
    let rows = xs.len() / last.max(1);
    let (mut vals, mut idx) = (Vec::with_capacity(rows * k), Vec::with_capacity(rows * k));
    let cmp = |a: &(f32, usize), b: &(f32, usize)| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1));
    for r in 0..rows {
        let mut v: Vec<(f32, usize)> = xs[r * last..(r + 1) * last].iter().copied().zip(0..).collect();
        if k < v.len() && k > 0 {
            v.select_nth_unstable_by(k - 1, cmp);
            v.truncate(k);
        }
        v.sort_by(cmp);
        v.truncate(k);
        vals.extend(v.iter().map(|p| p.0));
        idx.extend(v.iter().map(|p| p.1 as i32));
    }
    let mut shape = x.shape.clone();
    *shape.last_mut().expect("rank >= 1") = k;
    Ok(vec![Tensor::f32(shape.clone(), vals), Tensor::i32(shape, idx)])
}

fn gather(x: &Tensor, indices: &Tensor, axis: i64, n: &Node) -> R<Tensor> {
    if n.attr("batch_dims").and_then(|a| a.int()).unwrap_or(0) != 0 {
        return Err("batch_dims other than 0".into());
    }
    let r = x.shape.len() as i64;
    let a = if axis < 0 { axis + r } else { axis } as usize;
    if a >= x.shape.len() {
        return Err(format!("axis {axis} of rank {r}"));
    }
    let outer: usize = x.shape[..a].iter().product();
    let inner: usize = x.shape[a + 1..].iter().product();
    let dim = x.shape[a];
    let ids = indices.ints();
    if let Some(&bad) = ids.iter().find(|&&i| i < 0 || i as usize >= dim) {
        return Err(format!("index {bad} outside 0..{dim}"));
    }
    let mut shape = x.shape[..a].to_vec();
    shape.extend_from_slice(&indices.shape);
    shape.extend_from_slice(&x.shape[a + 1..]);
    let xs = x.as_f32()?;
    let mut v = Vec::with_capacity(shape.iter().product());
    for o in 0..outer {
        for &i in &ids {
            let s = (o * dim + i as usize) * inner;
            v.extend_from_slice(&xs[s..s + inner]);
        }
    }
    Ok(Tensor::f32(shape, v))
}

/// `tf.stridedSlice` with begin/end masks and shrink axes (no ellipsis or new axes).
fn strided_slice(n: &Node, x: &Tensor, begin: &[i64], end: &[i64], strides: &[i64]) -> R<Tensor> {
    let mask = |name: &str| n.attr(name).and_then(|a| a.int()).unwrap_or(0);
    let (bm, em, shrink) = (mask("begin_mask"), mask("end_mask"), mask("shrink_axis_mask"));
    if mask("ellipsis_mask") != 0 || mask("new_axis_mask") != 0 {
        return Err("ellipsis or new-axis masks are not supported".into());
    }
    let r = x.shape.len();
    let mut ranges = Vec::with_capacity(r);
    for d in 0..r {
        let dim = x.shape[d] as i64;
        let s = strides.get(d).copied().unwrap_or(1);
        if s <= 0 {
            return Err(format!("stride {s} (only positive strides)"));
        }
        let norm = |v: i64| if v < 0 { v + dim } else { v };
        let (mut b, mut e) = (0, dim);
        if d < begin.len() && bm & (1 << d) == 0 {
            b = norm(begin[d]).clamp(0, dim);
        }
        if d < end.len() && em & (1 << d) == 0 {
            e = norm(end[d]).clamp(0, dim);
        }
        if shrink & (1 << d) != 0 {
            b = norm(begin.get(d).copied().unwrap_or(0));
            if !(0..dim).contains(&b) {
                return Err(format!("shrink index {b} outside 0..{dim}"));
            }
            e = b + 1;
        }
        ranges.push((b as usize, e.max(b) as usize, s as usize));
    }
    let out_dims: Vec<usize> = ranges.iter().map(|&(b, e, s)| (e - b).div_ceil(s)).collect();
    let xs = x.f64s();
    let total: usize = out_dims.iter().product();
    let mut v = Vec::with_capacity(total);
    let mut pos = vec![0usize; r];
    let in_strides: Vec<usize> = (0..r).map(|d| x.shape[d + 1..].iter().product()).collect();
    for _ in 0..total {
        let flat: usize = (0..r).map(|d| (ranges[d].0 + pos[d] * ranges[d].2) * in_strides[d]).sum();
        v.push(xs[flat]);
        for d in (0..r).rev() {
            pos[d] += 1;
            if pos[d] < out_dims[d] {
                break;
            }
            pos[d] = 0;
        }
    }
    let shape: Vec<usize> = out_dims.iter().enumerate().filter(|(d, _)| shrink & (1 << d) == 0).map(|(_, &s)| s).collect();
    Ok(match x.data {
        Data::I32(_) => Tensor::i32(shape, v.iter().map(|&a| a as i32).collect()),
        Data::F32(_) => Tensor::f32(shape, v.iter().map(|&a| a as f32).collect()),
        Data::Bool(_) => Tensor { shape, data: Data::Bool(v.iter().map(|&a| a != 0.0).collect()) },
    })
}
