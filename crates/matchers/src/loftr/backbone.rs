//! ResNet-FPN 8/2 backbone: `ResNetFPN_8_2` and `BasicBlock` of kornia's
//! `kornia/feature/loftr/backbone/resnet_fpn.py`. Eval mode: BatchNorm uses its running
//! statistics, applied as `x * scale + shift` like PyTorch's CPU inference kernel.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use crate::conv;

/// `nn.BatchNorm2d` in eval mode.
#[derive(Clone, Debug)]
pub struct BatchNorm {
    scale: Tensor,
    shift: Tensor,
    scale_v: Vec<f32>,
    shift_v: Vec<f32>,
}

impl BatchNorm {
    pub fn load(vb: VarBuilder, c: usize) -> Result<Self> {
        let w = vb.get(c, "weight")?;
        let b = vb.get(c, "bias")?;
        let mean = vb.get(c, "running_mean")?;
        let var = vb.get(c, "running_var")?;
        // alpha = weight / sqrt(var + eps), beta = bias - mean * alpha (eps = 1e-5)
        let scale = w.div(&(var + 1e-5)?.sqrt()?)?;
        let shift = b.sub(&mean.mul(&scale)?)?;
        Ok(Self {
            scale_v: scale.to_vec1::<f32>()?,
            shift_v: shift.to_vec1::<f32>()?,
            scale: scale.reshape((1, c, 1, 1))?,
            shift: shift.reshape((1, c, 1, 1))?,
        })
    }
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        x.broadcast_mul(&self.scale)?.broadcast_add(&self.shift)
    }
    fn vecs(&self) -> (&[f32], &[f32]) {
        (&self.scale_v, &self.shift_v)
    }
}

/// A bias-free `nn.Conv2d` (`conv1x1`, `conv3x3`, or the 7x7 stem). 3x3 stride-1 convs run
/// as Winograd F(2x2, 3x3) (set `MVASSOC_LOFTR_NO_WINOGRAD` for the im2col GEMM).
#[derive(Clone, Debug)]
pub struct Conv {
    pub weight: Tensor,
    pub stride: usize,
    pub padding: usize,
    winograd: Option<std::sync::Arc<Vec<f32>>>,
}

fn use_winograd() -> bool {
    !crate::knobs::get().loftr_no_winograd
}

impl Conv {
    pub fn load(vb: VarBuilder, cin: usize, cout: usize, k: usize, stride: usize) -> Result<Self> {
        let weight = vb.get((cout, cin, k, k), "weight")?;
        let winograd = if k == 3 && stride == 1 && cin >= 8 && weight.device().is_cpu() {
            Some(std::sync::Arc::new(conv::winograd_weights(&weight)?))
        } else {
            None
        };
        Ok(Self { weight, stride, padding: k / 2, winograd })
    }
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_fused(x, None, None, conv::Act::None, false)
    }
    /// Unpadded ("valid") convolution, for crops that already carry their halo.
    pub fn forward_valid(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_fused(x, None, None, conv::Act::None, true)
    }
    /// `act(bn(conv(x)) [+ residual])` in one pass.
    pub fn forward_fused(
        &self,
        x: &Tensor,
        bn: Option<&BatchNorm>,
        residual: Option<&Tensor>,
        act: conv::Act,
        valid: bool,
    ) -> Result<Tensor> {
        self.run(x, bn, residual, act, if valid { 0 } else { self.padding }, None)
    }
    /// The one place that picks the kernel (Winograd for 3x3 stride 1, else im2col GEMM).
    fn run(
        &self,
        x: &Tensor,
        bn: Option<&BatchNorm>,
        residual: Option<&Tensor>,
        act: conv::Act,
        pad: usize,
        spans: Option<&conv::Spans>,
    ) -> Result<Tensor> {
        let ep = conv::Epilogue { bn: bn.map(|b| b.vecs()), residual, act };
        if let (Some(u), true) = (&self.winograd, use_winograd()) {
            return conv::conv3x3_winograd_spans(x, u, self.weight.dim(0)?, pad, &ep, spans);
        }
        conv::conv2d_fused_spans(x, &self.weight, pad, self.stride, &ep, spans)
    }
    fn k(&self) -> usize {
        self.weight.dims()[2]
    }
    fn runs_winograd(&self) -> bool {
        self.winograd.is_some() && use_winograd()
    }
    /// Output size along one axis for an input of `n`.
    fn out_len(&self, n: usize) -> usize {
        (n + 2 * self.padding - self.k()) / self.stride + 1
    }
    /// The input pixels (of an `h x w` input) whose values the outputs `out` depend on,
    /// numerically: a Winograd tile reads all 16 of its inputs, so its whole 2x2 output tile
    /// counts as needed.
    pub fn input_spans(&self, out: &conv::Spans, h: usize, w: usize) -> conv::Spans {
        let out = if self.runs_winograd() { out.tile_aligned(self.out_len(w)) } else { out.clone() };
        out.dilate(self.k(), self.stride, self.padding, h, w)
    }
    /// [`Self::forward_fused`] (padded) computing only the outputs `spans` (the rest is 0).
    pub fn forward_fused_spans(
        &self,
        x: &Tensor,
        bn: Option<&BatchNorm>,
        residual: Option<&Tensor>,
        act: conv::Act,
        spans: Option<&conv::Spans>,
    ) -> Result<Tensor> {
        self.run(x, bn, residual, act, self.padding, spans)
    }
}

/// `BasicBlock` (two 3x3 convs, optional 1x1 downsample).
#[derive(Clone, Debug)]
pub struct BasicBlock {
    conv1: Conv,
    bn1: BatchNorm,
    conv2: Conv,
    bn2: BatchNorm,
    downsample: Option<(Conv, BatchNorm)>,
}

impl BasicBlock {
    pub fn load(vb: VarBuilder, cin: usize, planes: usize, stride: usize) -> Result<Self> {
        let conv1 = Conv::load(vb.pp("conv1"), cin, planes, 3, stride)?;
        let bn1 = BatchNorm::load(vb.pp("bn1"), planes)?;
        let conv2 = Conv::load(vb.pp("conv2"), planes, planes, 3, 1)?;
        let bn2 = BatchNorm::load(vb.pp("bn2"), planes)?;
        let downsample = if stride == 1 {
            None
        } else {
            let d = vb.pp("downsample");
            Some((Conv::load(d.pp("0"), cin, planes, 1, stride)?, BatchNorm::load(d.pp("1"), planes)?))
        };
        Ok(Self { conv1, bn1, conv2, bn2, downsample })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        use conv::Act;
        let y = self.conv1.forward_fused(x, Some(&self.bn1), None, Act::Relu, false)?;
        let x = match &self.downsample {
            Some((c, bn)) => c.forward_fused(x, Some(bn), None, Act::None, false)?,
            None => x.clone(),
        };
        // relu(x + bn2(conv2(y)))
        self.conv2.forward_fused(&y, Some(&self.bn2), Some(&x), Act::Relu, false)
    }

    /// Output size for an `h x w` input.
    fn out_size(&self, h: usize, w: usize) -> (usize, usize) {
        (self.conv1.out_len(h), self.conv1.out_len(w))
    }

    /// Input pixels (of an `h x w` input) that the outputs `out` depend on.
    pub fn input_spans(&self, out: &conv::Spans, h: usize, w: usize) -> conv::Spans {
        let (mh, mw) = self.out_size(h, w);
        let mid = self.conv2.input_spans(out, mh, mw);
        let a = self.conv1.input_spans(&mid, h, w);
        let r = match &self.downsample {
            Some((c, _)) => c.input_spans(out, h, w),
            None => out.clone(),
        };
        a.union(&r)
    }

    /// [`Self::forward`] computing only the outputs `out`; exact there when `x` is exact on
    /// [`Self::input_spans`].
    pub fn forward_spans(&self, x: &Tensor, out: &conv::Spans) -> Result<Tensor> {
        use conv::Act;
        let (_, _, h, w) = x.dims4()?;
        let (mh, mw) = self.out_size(h, w);
        let mid = self.conv2.input_spans(out, mh, mw);
        let y = self.conv1.forward_fused_spans(x, Some(&self.bn1), None, Act::Relu, Some(&mid))?;
        let x = match &self.downsample {
            Some((c, bn)) => c.forward_fused_spans(x, Some(bn), None, Act::None, Some(out))?,
            None => x.clone(),
        };
        self.conv2.forward_fused_spans(&y, Some(&self.bn2), Some(&x), Act::Relu, Some(out))
    }
}

/// `layer{1,2}_outconv2`: conv3x3, BatchNorm, LeakyReLU(0.01), conv3x3.
#[derive(Clone, Debug)]
pub struct OutConv2 {
    pub conv0: Conv,
    pub bn: BatchNorm,
    pub conv3: Conv,
}

impl OutConv2 {
    pub fn load(vb: VarBuilder, cin: usize, cout: usize) -> Result<Self> {
        Ok(Self {
            conv0: Conv::load(vb.pp("0"), cin, cin, 3, 1)?,
            bn: BatchNorm::load(vb.pp("1"), cin)?,
            conv3: Conv::load(vb.pp("3"), cin, cout, 3, 1)?,
        })
    }
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.conv0.forward_fused(x, Some(&self.bn), None, conv::Act::Leaky(0.01), false)?;
        self.conv3.forward(&y)
    }
}

/// What the coarse path computes; the fine FPN branch continues from it.
pub struct CoarseOut {
    /// layer1 output, 1/2 resolution.
    pub x1: Tensor,
    /// layer2 output, 1/4 resolution.
    pub x2: Tensor,
    /// `layer3_outconv(layer3(x2))`, 1/8 resolution: the coarse feature map.
    pub x3_out: Tensor,
}

/// `ResNetFPN_8_2`.
#[derive(Clone, Debug)]
pub struct ResNetFpn82 {
    conv1: Conv,
    bn1: BatchNorm,
    layer1: [BasicBlock; 2],
    layer2: [BasicBlock; 2],
    layer3: [BasicBlock; 2],
    pub layer3_outconv: Conv,
    pub layer2_outconv: Conv,
    pub layer2_outconv2: OutConv2,
    pub layer1_outconv: Conv,
    pub layer1_outconv2: OutConv2,
}

impl ResNetFpn82 {
    pub fn load(vb: VarBuilder, initial_dim: usize, dims: &[usize]) -> Result<Self> {
        let (d1, d2, d3) = (dims[0], dims[1], dims[2]);
        let layer = |name: &str, cin: usize, d: usize, stride: usize| -> Result<[BasicBlock; 2]> {
            let v = vb.pp(name);
            Ok([BasicBlock::load(v.pp("0"), cin, d, stride)?, BasicBlock::load(v.pp("1"), d, d, 1)?])
        };
        Ok(Self {
            conv1: Conv::load(vb.pp("conv1"), 1, initial_dim, 7, 2)?,
            bn1: BatchNorm::load(vb.pp("bn1"), initial_dim)?,
            layer1: layer("layer1", initial_dim, d1, 1)?,
            layer2: layer("layer2", d1, d2, 2)?,
            layer3: layer("layer3", d2, d3, 2)?,
            layer3_outconv: Conv::load(vb.pp("layer3_outconv"), d3, d3, 1, 1)?,
            layer2_outconv: Conv::load(vb.pp("layer2_outconv"), d2, d3, 1, 1)?,
            layer2_outconv2: OutConv2::load(vb.pp("layer2_outconv2"), d3, d2)?,
            layer1_outconv: Conv::load(vb.pp("layer1_outconv"), d1, d2, 1, 1)?,
            layer1_outconv2: OutConv2::load(vb.pp("layer1_outconv2"), d2, d1)?,
        })
    }

    /// The ResNet part and the 1/8 output conv.
    pub fn forward_coarse(&self, x: &Tensor) -> Result<CoarseOut> {
        let x0 = self.conv1.forward_fused(x, Some(&self.bn1), None, conv::Act::Relu, false)?;
        let x1 = self.layer1[1].forward(&self.layer1[0].forward(&x0)?)?;
        drop(x0);
        let x2 = self.layer2[1].forward(&self.layer2[0].forward(&x1)?)?;
        let x3 = self.layer3[1].forward(&self.layer3[0].forward(&x2)?)?;
        let x3_out = self.layer3_outconv.forward(&x3)?;
        Ok(CoarseOut { x1, x2, x3_out })
    }

    /// [`Self::forward_coarse`] computing only what the coarse outputs `need` (spans of the
    /// 1/8 map) depend on: every layer's output restricted to the receptive field of those
    /// cells, exact there (same arithmetic as the whole map); elsewhere the maps hold 0.
    /// Returns the maps and the fraction of the full backbone's conv outputs computed.
    pub fn forward_coarse_spans(&self, x: &Tensor, need: &conv::Spans) -> Result<(CoarseOut, f64)> {
        let (_, _, h, w) = x.dims4()?;
        let s0 = (self.conv1.out_len(h), self.conv1.out_len(w));
        let blocks = [&self.layer1[0], &self.layer1[1], &self.layer2[0], &self.layer2[1], &self.layer3[0], &self.layer3[1]];
        // input size of every block
        let mut sizes = vec![s0];
        for b in &blocks {
            let (hh, ww) = *sizes.last().unwrap();
            sizes.push(b.out_size(hh, ww));
        }
        let h3 = sizes[6].0;
        if need.0.len() != h3 {
            candle_core::bail!("backbone: {} spans for {h3} coarse rows", need.0.len());
        }
        // backwards: outs[k] = outputs block k must produce; outs[6] = `need`
        let mut outs = vec![need.clone(); 7];
        for k in (0..6).rev() {
            let (hh, ww) = sizes[k];
            outs[k] = blocks[k].input_spans(&outs[k + 1], hh, ww);
        }
        let (done, total): (usize, usize) =
            (0..7).map(|k| (outs[k].area(), sizes[k].0 * sizes[k].1)).fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        let mut y = self.conv1.forward_fused_spans(x, Some(&self.bn1), None, conv::Act::Relu, Some(&outs[0]))?;
        let mut kept = vec![];
        for (k, b) in blocks.iter().enumerate() {
            y = b.forward_spans(&y, &outs[k + 1])?;
            if k == 1 || k == 3 {
                kept.push(y.clone());
            }
        }
        let x3_out = self.layer3_outconv.forward_fused_spans(&y, None, None, conv::Act::None, Some(need))?;
        let x2 = kept.pop().unwrap();
        let x1 = kept.pop().unwrap();
        Ok((CoarseOut { x1, x2, x3_out }, done as f64 / total as f64))
    }

    /// The FPN top-down branch over the whole image: the 1/2-resolution fine map.
    /// Upsample by 2 (bilinear, align_corners) and crop to the skip size, as kornia does.
    pub fn forward_fine(&self, c: &CoarseOut) -> Result<Tensor> {
        let (_, _, h2, w2) = c.x2.dims4()?;
        let (_, _, h1, w1) = c.x1.dims4()?;
        // `outconv(skip) + up` in one pass (the epilogue adds the upsampled map)
        let up = conv::upsample2x_align_corners(&c.x3_out, h2, w2)?;
        let t = self.layer2_outconv.forward_fused(&c.x2, None, Some(&up), conv::Act::None, false)?;
        drop(up);
        let x2_out = self.layer2_outconv2.forward(&t)?;
        drop(t);
        let up = conv::upsample2x_align_corners(&x2_out, h1, w1)?;
        drop(x2_out);
        let t = self.layer1_outconv.forward_fused(&c.x1, None, Some(&up), conv::Act::None, false)?;
        drop(up);
        let oc = &self.layer1_outconv2;
        let y = oc.conv0.forward_fused(&t, Some(&oc.bn), None, conv::Act::Leaky(0.01), false)?;
        drop(t);
        oc.conv3.forward(&y)
    }

    /// Both outputs `[coarse (B, C3, H/8, W/8), fine (B, C1, H/2, W/2)]` as kornia's forward.
    pub fn forward(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let c = self.forward_coarse(x)?;
        let f = self.forward_fine(&c)?;
        Ok((c.x3_out, f))
    }
}

type R = std::ops::Range<usize>;

fn grow(r: &R, by: usize, n: usize) -> R {
    r.start.saturating_sub(by)..(r.end + by).min(n)
}

fn crop(x: &Tensor, rows: &R, cols: &R) -> Result<Tensor> {
    x.narrow(2, rows.start, rows.len())?.narrow(3, cols.start, cols.len())
}

/// Zero-pad `x`, which holds rows `have` / cols `have_c`, to rows `want` / cols `want_c`
/// (`want` may start below 0: the zero padding of the whole map).
fn pad_to(x: &Tensor, have: &R, have_c: &R, want: (i64, i64), want_c: (i64, i64)) -> Result<Tensor> {
    let x = x.pad_with_zeros(2, (have.start as i64 - want.0) as usize, (want.1 - have.end as i64) as usize)?;
    x.pad_with_zeros(3, (have_c.start as i64 - want_c.0) as usize, (want_c.1 - have_c.end as i64) as usize)
}

/// `r.start - top .. r.end + bottom`, clamped to `0..n`.
fn grow2(r: &R, top: usize, bottom: usize, n: usize) -> R {
    r.start.saturating_sub(top)..(r.end + bottom).min(n)
}

impl OutConv2 {
    /// Output rows `r` / cols `c` (of an `h x w` map; `r.start`, `c.start` even) from the input
    /// `t` given on `grow2(r, 3, 2)` x `grow2(c, 3, 2)`: the same values as
    /// [`OutConv2::forward`] on the whole map. Both convs produce outputs starting at even
    /// rows/cols, so Winograd's 2x2 tiles coincide with the whole map's and so does rounding.
    fn forward_region(&self, t: &Tensor, r: &R, c: &R, h: usize, w: usize) -> Result<Tensor> {
        let (r3, c3) = (grow2(r, 3, 2, h), grow2(c, 3, 2, w));
        let (ri, ci) = ((r.start as i64, r.end as i64), (c.start as i64, c.end as i64));
        let tp = pad_to(t, &r3, &c3, (ri.0 - 3, ri.1 + 2), (ci.0 - 3, ci.1 + 2))?;
        // conv0 output: rows r.start-2 .. r.end+1 (even start)
        let y = self.conv0.forward_fused(&tp, Some(&self.bn), None, conv::Act::Leaky(0.01), true)?;
        // conv3 input: rows r.start-1 .. r.end+1, zero outside the map as the whole-map conv sees
        let (r1, c1) = (grow(r, 1, h), grow(c, 1, w));
        let y = y.narrow(2, (r1.start as i64 - (ri.0 - 2)) as usize, r1.len())?;
        let y = y.narrow(3, (c1.start as i64 - (ci.0 - 2)) as usize, c1.len())?;
        let y = pad_to(&y, &r1, &c1, (ri.0 - 1, ri.1 + 1), (ci.0 - 1, ci.1 + 1))?;
        self.conv3.forward_valid(&y)
    }
}

impl ResNetFpn82 {
    /// One FPN level on a region: `outconv2(skip_conv(skip) + up2x(coarser))` at rows `r` /
    /// cols `c` of the skip map; `coarser` holds rows/cols from `c_off` of a map of size `c_full`.
    #[allow(clippy::too_many_arguments)]
    fn level_region(
        skip: &Tensor,
        skip_conv: &Conv,
        coarser: &Tensor,
        c_off: (usize, usize),
        c_full: (usize, usize),
        oc: &OutConv2,
        r: &R,
        c: &R,
    ) -> Result<Tensor> {
        let (_, _, h, w) = skip.dims4()?;
        let (r2, c2) = (grow2(r, 3, 2, h), grow2(c, 3, 2, w));
        let up = conv::upsample2x_region(coarser, c_off, c_full, r2.clone(), c2.clone())?;
        let t = skip_conv.forward_fused(&crop(skip, &r2, &c2)?, None, Some(&up), conv::Act::None, false)?;
        oc.forward_region(&t, r, c, h, w)
    }

    /// The fine (1/2) map on rows `r` / cols `c` only (even starts), with the values of
    /// [`Self::forward_fine`].
    pub fn fine_region(&self, co: &CoarseOut, r: &R, c: &R) -> Result<Tensor> {
        let (_, _, h1, w1) = co.x1.dims4()?;
        let (_, _, h2, w2) = co.x2.dims4()?;
        let (_, _, h3, w3) = co.x3_out.dims4()?;
        let (r2, c2) = (grow2(r, 3, 2, h1), grow2(c, 3, 2, w1));
        let even = |q: R| (q.start & !1)..q.end;
        let q = even(conv::upsample_src_range(h2, &r2));
        let qc = even(conv::upsample_src_range(w2, &c2));
        let x2_out = Self::level_region(
            &co.x2,
            &self.layer2_outconv,
            &co.x3_out,
            (0, 0),
            (h3, w3),
            &self.layer2_outconv2,
            &q,
            &qc,
        )?;
        Self::level_region(
            &co.x1,
            &self.layer1_outconv,
            &x2_out,
            (q.start, qc.start),
            (h2, w2),
            &self.layer1_outconv2,
            r,
            c,
        )
    }

    /// Fine map regions covering the `win x win` windows of the coarse cells `cells` (y, x):
    /// cells are grouped in blocks of 8 x 8 coarse cells, one region per block.
    pub fn fine_regions(
        &self,
        co: &CoarseOut,
        cells: &[(usize, usize)],
        stride: usize,
        win: usize,
    ) -> Result<super::fine_preprocess::FineMap> {
        let (_, _, h1, w1) = co.x1.dims4()?;
        let mut blocks: std::collections::BTreeMap<(usize, usize), (usize, usize, usize, usize)> = Default::default();
        for &(y, x) in cells {
            let e = blocks.entry((y / 8, x / 8)).or_insert((y, y, x, x));
            e.0 = e.0.min(y);
            e.1 = e.1.max(y);
            e.2 = e.2.min(x);
            e.3 = e.3.max(x);
        }
        let r = win / 2;
        let mut regions = vec![];
        for (_, (ya, yb, xa, xb)) in blocks {
            // even starts: see OutConv2::forward_region
            let rows = ((ya * stride).saturating_sub(r) & !1)..(yb * stride + r + 1).min(h1);
            let cols = ((xa * stride).saturating_sub(r) & !1)..(xb * stride + r + 1).min(w1);
            if rows.is_empty() || cols.is_empty() {
                continue;
            }
            let t = self.fine_region(co, &rows, &cols)?;
            let (_, ch, hh, ww) = t.dims4()?;
            regions.push(super::fine_preprocess::FineRegion {
                data: t.flatten_all()?.to_vec1::<f32>()?,
                c: ch,
                y0: rows.start,
                x0: cols.start,
                h: hh,
                w: ww,
            });
        }
        Ok(super::fine_preprocess::FineMap { full_h: h1, full_w: w1, regions })
    }
}
