//! LoFTR (Sun et al., CVPR 2021) in candle: a port of `kornia.feature.LoFTR` (kornia 0.9.x).
//!
//! Parts (one file each, following kornia's files):
//! - [`config`]: `default_cfg` of `loftr.py` (the outdoor model) and JSON loading;
//! - [`backbone`]: `ResNetFPN_8_2` (`backbone/resnet_fpn.py`);
//! - [`position_encoding`]: `PositionEncodingSine` (`utils/position_encoding.py`);
//! - [`transformer`]: `LocalFeatureTransformer` + `LinearAttention` (`loftr_module/`);
//! - [`coarse_matching`]: dual-softmax `CoarseMatching` (`utils/coarse_matching.py`), tiled;
//! - [`fine_preprocess`]: `FinePreprocess` (`loftr_module/fine_preprocess.py`);
//! - [`fine_matching`]: `FineMatching` (`utils/fine_matching.py`).
//!
//! # Weights
//! No weights are committed. [`Loftr::load`] reads the official `outdoor_ds.ckpt` (from the
//! "Download" section of the README of the authors' repository, zju3dv/LoFTR) or kornia's
//! `loftr_outdoor.ckpt` (what `kornia.feature.LoFTR("outdoor")` downloads into the torch hub
//! cache, `~/.cache/torch/hub/checkpoints/`): Lightning-style files holding a `state_dict`,
//! keys with or without a `matcher.` prefix. Plain state dicts (`torch.save(model.state_dict())`)
//! and `.safetensors` files load too. Weights that do not fit the configuration fail with one
//! error listing every missing, unexpected and mis-shaped tensor. candle's pickle reader takes
//! dicts, lists, tuples and tensors (a Lightning file with optimizer states loads); a checkpoint
//! that also pickles custom objects (e.g. a yacs `CfgNode` in `hyper_parameters`) fails with
//! an error pointing to `tools/loftr_convert_ckpt.py`, which rewrites it as a plain state dict.
//!
//! # Coordinates
//! kornia's `keypoints0/1` are `8 * (column, row)` of a coarse cell (plus the fine offset for
//! image 1) "in the frame of the reference implementation, in which the pretrained models put
//! the centre of pixel (x, y) at (x + 0.5, y + 0.5)" (kornia's LoFTR docstring): the models were
//! supervised with MegaDepth/COLMAP intrinsics, whose pixel centres sit at +0.5. This crate's
//! convention is OpenCV's (centre of the top-left pixel at (0, 0)), so [`Loftr`]'s
//! [`Matcher`] output is kornia's keypoints minus 0.5 on both axes. [`LoftrOutput`] keeps
//! kornia's raw values.
//!
//! # Masks
//! As kornia: the pixel masks are sampled at the coarse cell positions
//! (`mask[..., ::8, ::8]`), masked cells take no part in attention or matching, and border
//! removal measures the valid extent from the coarse masks (`mask_border_with_padding`).
//! Masked coarse tokens are dropped before the transformer instead of being zeroed.
//!
//! # Memory, masks and the association setting
//! The dual softmax is streamed in row tiles ([`coarse_matching`]): the `N0 x N1` confidence
//! matrix (830 MB at 1280x720) is never materialised. With masks, the ResNet computes each
//! layer only on the receptive field of the unmasked coarse cells, grown by the margin the fine
//! branch reads ([`conv::Spans`], [`backbone::ResNetFpn82::forward_coarse_spans`]): those cells'
//! features are bit-identical to the whole-image computation (tests/loftr_spans.rs), which is
//! all kornia uses of its full maps. [`Loftr::match_pair_in_boxes`] also computes the fine FPN
//! branch (the 1/4 and 1/2 levels) only in the windows of coarse matches whose image-a point
//! lies in a box; the result equals filtering [`Matcher::match_pair`]'s output by the boxes,
//! bit for bit (tests/loftr_parity.rs).
//!
//! # CPU kernels
//! Convolutions are im2col + GEMM (the `gemm` crate, AVX-512 kernels when the CPU has them)
//! with BatchNorm, residual and activation fused into the output pass, and Winograd
//! F(2x2, 3x3) for 3x3 stride-1 layers ([`conv`]); the encoder layers run as three fused,
//! parallel passes over row blocks ([`transformer`]). `cargo bench --bench loftr_layers`
//! prints each kernel's throughput.
//!
//! Image sizes need not be multiples of 8 (kornia 0.9's behaviour: ceil-sized maps, the FPN
//! upsampling cropped to the skip size).

pub mod backbone;
pub mod coarse_matching;
pub mod config;
pub mod fine_matching;
pub mod fine_preprocess;
pub mod position_encoding;
pub mod transformer;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::Mutex;

use candle_core::{DType, Device, Shape, Tensor};
use candle_nn::VarBuilder;

pub use config::LoftrConfig;

use crate::{filter_for_boxes, in_any_box, model_err, BoxesAB, Correspondence, Grayscale, Mask, MatchError, Matcher, MatcherImage, PixelBox};
use crate::conv;
use backbone::{CoarseOut, ResNetFpn82};
use coarse_matching::CoarseMatch;
use fine_preprocess::{FineMap, FinePreprocess};
use transformer::LocalFeatureTransformer;

/// Records the tensors a model asks for (name, shape), answering with zeros.
struct ShapeRecorder(Mutex<Vec<(String, Shape)>>);

impl candle_nn::var_builder::SimpleBackend for ShapeRecorder {
    fn get(&self, s: Shape, name: &str, _: candle_nn::Init, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        self.0.lock().unwrap().push((name.to_string(), s.clone()));
        Tensor::zeros(s, dtype, dev)
    }
    fn get_unchecked(&self, name: &str, _: DType, _: &Device) -> candle_core::Result<Tensor> {
        candle_core::bail!("ShapeRecorder: unchecked get of {name}")
    }
    fn contains_tensor(&self, _: &str) -> bool {
        true
    }
}

/// All parameter tensors (name, shape) a configuration needs, as named in kornia's state dict.
pub fn expected_tensors(cfg: &LoftrConfig) -> Result<Vec<(String, Vec<usize>)>, MatchError> {
    let rec = std::sync::Arc::new(ShapeRecorder(Mutex::new(vec![])));
    struct Shared(std::sync::Arc<ShapeRecorder>);
    impl candle_nn::var_builder::SimpleBackend for Shared {
        fn get(&self, s: Shape, n: &str, h: candle_nn::Init, d: DType, dev: &Device) -> candle_core::Result<Tensor> {
            self.0.get(s, n, h, d, dev)
        }
        fn get_unchecked(&self, n: &str, d: DType, dev: &Device) -> candle_core::Result<Tensor> {
            self.0.get_unchecked(n, d, dev)
        }
        fn contains_tensor(&self, n: &str) -> bool {
            self.0.contains_tensor(n)
        }
    }
    let vb = VarBuilder::from_backend(Box::new(Shared(rec.clone())), DType::F32, Device::Cpu);
    Parts::load(vb, cfg)?;
    let v = rec.0.lock().unwrap().iter().map(|(n, s)| (n.clone(), s.dims().to_vec())).collect();
    Ok(v)
}

/// Read a checkpoint: a Lightning-style `.ckpt` (`state_dict` inside, keys possibly prefixed
/// with `matcher.`) or a plain state dict (`.pt`/`.pth`), or a `.safetensors` file.
pub fn read_checkpoint(path: &Path) -> Result<HashMap<String, Tensor>, MatchError> {
    let err = |e: candle_core::Error| MatchError::Weights(format!("LoFTR weights {}: {e}", path.display()));
    let raw: Vec<(String, Tensor)> = if path.extension().is_some_and(|e| e == "safetensors") {
        candle_core::safetensors::load(path, &Device::Cpu).map_err(err)?.into_iter().collect()
    } else {
        match candle_core::pickle::read_all_with_key(path, Some("state_dict")) {
            Ok(v) if !v.is_empty() => v,
            first => match candle_core::pickle::read_all_with_key(path, None) {
                Ok(v) if !v.is_empty() => v,
                second => {
                    let e = match (first, second) {
                        (Err(e), _) | (_, Err(e)) => first_line(&e.to_string()),
                        _ => "no tensors found".to_string(),
                    };
                    return Err(MatchError::Weights(format!(
                        "LoFTR weights {}: cannot read the checkpoint ({e}). Checkpoints that \
                         pickle custom objects next to the weights (e.g. a yacs CfgNode in \
                         Lightning's hyper_parameters) are beyond candle's pickle reader: convert \
                         once with `python tools/loftr_convert_ckpt.py IN.ckpt OUT.pt` (keeps the \
                         state_dict only)",
                        path.display()
                    )));
                }
            },
        }
    };
    let mut out = HashMap::new();
    for (k, t) in raw {
        let k = k.strip_prefix("matcher.").map(str::to_string).unwrap_or(k);
        out.insert(k, t);
    }
    Ok(out)
}

fn first_line(s: &str) -> String {
    s.lines().next().unwrap_or("").to_string()
}

/// Compare a state dict with what `cfg` needs; the error lists every missing, unexpected
/// and mis-shaped tensor (`num_batches_tracked` counters are accepted and ignored).
pub fn check_state_dict(sd: &HashMap<String, Tensor>, cfg: &LoftrConfig) -> Result<(), MatchError> {
    let exp = expected_tensors(cfg)?;
    let expm: BTreeMap<_, _> = exp.iter().cloned().collect();
    let mut missing = vec![];
    let mut shape = vec![];
    for (n, s) in &exp {
        match sd.get(n) {
            None => missing.push(n.clone()),
            Some(t) if t.dims() != s.as_slice() => shape.push(format!("{n}: file {:?}, model {:?}", t.dims(), s)),
            _ => {}
        }
    }
    let mut unexpected: Vec<_> =
        sd.keys().filter(|k| !expm.contains_key(*k) && !k.ends_with(".num_batches_tracked")).cloned().collect();
    unexpected.sort();
    missing.sort();
    shape.sort();
    if missing.is_empty() && unexpected.is_empty() && shape.is_empty() {
        return Ok(());
    }
    let mut msg = String::from("LoFTR weights do not fit the configuration:");
    for (t, l) in [("missing", &missing), ("unexpected", &unexpected), ("mis-shaped", &shape)] {
        if !l.is_empty() {
            msg.push_str(&format!("\n  {} {t}: {}", l.len(), l.join(", ")));
        }
    }
    Err(MatchError::Weights(msg))
}

/// The modules, loaded from a VarBuilder with kornia's names.
#[derive(Clone, Debug)]
pub struct Parts {
    pub backbone: ResNetFpn82,
    pub loftr_coarse: LocalFeatureTransformer,
    pub fine_preprocess: FinePreprocess,
    pub loftr_fine: LocalFeatureTransformer,
}

impl Parts {
    pub fn load(vb: VarBuilder, cfg: &LoftrConfig) -> Result<Self, MatchError> {
        cfg.validate().map_err(MatchError::Weights)?;
        Self::load_modules(vb, cfg).map_err(model_err)
    }

    fn load_modules(vb: VarBuilder, cfg: &LoftrConfig) -> candle_core::Result<Self> {
        let r = &cfg.resnetfpn;
        Ok(Self {
            backbone: ResNetFpn82::load(vb.pp("backbone"), r.initial_dim, &r.block_dims)?,
            loftr_coarse: LocalFeatureTransformer::load(
                vb.pp("loftr_coarse"),
                cfg.coarse.d_model,
                cfg.coarse.nhead,
                &cfg.coarse.layer_names,
            )?,
            fine_preprocess: FinePreprocess::load(
                vb.pp("fine_preprocess"),
                cfg.coarse.d_model,
                cfg.fine.d_model,
                cfg.fine_window_size,
                cfg.fine_concat_coarse_feat,
            )?,
            loftr_fine: LocalFeatureTransformer::load(
                vb.pp("loftr_fine"),
                cfg.fine.d_model,
                cfg.fine.nhead,
                &cfg.fine.layer_names,
            )?,
        })
    }
}

/// Matches as kornia returns them (reference frame, see the module docs) plus the coarse indices.
#[derive(Clone, Debug, Default)]
pub struct LoftrOutput {
    /// kornia `keypoints0`: `8 * (x, y)` of the coarse cell.
    pub keypoints0: Vec<[f32; 2]>,
    /// kornia `keypoints1`.
    pub keypoints1: Vec<[f32; 2]>,
    /// kornia `confidence` (coarse `mconf`).
    pub confidence: Vec<f32>,
    /// Coarse cell indices (row-major over the coarse grids).
    pub i_ids: Vec<usize>,
    pub j_ids: Vec<usize>,
    /// Heatmap std of the fine stage (kornia `expec_f[:, 2]`).
    pub std: Vec<f32>,
}

/// Intermediate tensors of one run, for tests.
#[derive(Default)]
pub struct Trace {
    pub coarse0: Option<Tensor>,
    pub coarse1: Option<Tensor>,
    pub fine0: Option<Tensor>,
    pub fine1: Option<Tensor>,
    /// Transformer outputs of the unmasked tokens and their grid ids.
    pub tr0: Option<(Tensor, Vec<usize>)>,
    pub tr1: Option<(Tensor, Vec<usize>)>,
    pub fine_tr: Option<(Tensor, Tensor)>,
}

/// A LoFTR matcher.
pub struct Loftr {
    pub cfg: LoftrConfig,
    pub parts: Parts,
    device: Device,
    fingerprint: String,
}

fn fnv(h: &mut u64, bytes: &[u8]) {
    for b in bytes {
        *h ^= *b as u64;
        *h = h.wrapping_mul(0x100000001b3);
    }
}

/// Coarse cells around a matched cell that the fine branch reads (through the FPN's 3x3
/// convs and two bilinear upsamplings: rows y-2..=y+3 of the 1/8 map, plus one for the
/// Winograd tiles of `layer2_outconv2`).
pub const FINE_MARGIN: usize = 4;

/// Row hulls of the set cells of an `hc x wc` grid.
fn row_hulls(cells: &[bool], hc: usize, wc: usize) -> conv::Spans {
    conv::Spans(
        (0..hc)
            .map(|y| {
                let row = &cells[y * wc..(y + 1) * wc];
                match (row.iter().position(|&v| v), row.iter().rposition(|&v| v)) {
                    (Some(a), Some(b)) => (a, b + 1),
                    _ => (0, 0),
                }
            })
            .collect(),
    )
}

/// The coarse cells whose backbone values a masked run uses: the unmasked cells `cm` (their
/// row hulls), and around those that may be matched with a fine refinement (`fine`: all of
/// them, or in the association setting those in a box) the [`FINE_MARGIN`] the fine branch
/// reads.
pub fn coarse_need(cm: &[bool], fine: Option<&[bool]>, hc: usize, wc: usize) -> conv::Spans {
    let k = 2 * FINE_MARGIN + 1;
    let f: Vec<bool> = match fine {
        Some(f) => cm.iter().zip(f).map(|(&a, &b)| a && b).collect(),
        None => cm.to_vec(),
    };
    row_hulls(cm, hc, wc).union(&row_hulls(&f, hc, wc).dilate(k, 1, FINE_MARGIN, hc, wc))
}

/// Coarse cells of an `hc x wc` grid whose keypoint (OpenCV pixels: `8 x` cell - 0.5) lies in
/// one of `boxes` ([`in_any_box`], the test the output is filtered with).
pub fn cells_in_boxes(boxes: &[PixelBox], hc: usize, wc: usize) -> Vec<bool> {
    (0..hc * wc)
        .map(|i| in_any_box([((i % wc) * 8) as f32 - 0.5, ((i / wc) * 8) as f32 - 0.5], boxes))
        .collect()
}

/// `b` grown by `by` pixels on every side.
fn grown(b: &PixelBox, by: f32) -> PixelBox {
    let by = f64::from(by);
    PixelBox { xmin: b.xmin - by, ymin: b.ymin - by, xmax: b.xmax + by, ymax: b.ymax + by }
}

/// One image's backbone outputs in [`Loftr::run`]: the coarse map, the ResNet maps (kept when
/// the fine branch runs on regions later), the whole fine map, and the fine map for a trace.
type Side = (Tensor, Option<CoarseOut>, Option<FineMap>, Option<Tensor>);

/// Coarse grid size of an image side (kornia: `ceil(n / 8)` for any size).
pub fn coarse_len(n: usize) -> usize {
    n.div_ceil(8)
}

impl Loftr {
    /// Load a checkpoint (see [`read_checkpoint`]) for a configuration.
    pub fn load(weights: &Path, cfg: LoftrConfig, device: &Device) -> Result<Self, MatchError> {
        let sd = read_checkpoint(weights)?;
        Self::from_state_dict(sd, cfg, device)
    }

    pub fn from_state_dict(sd: HashMap<String, Tensor>, cfg: LoftrConfig, device: &Device) -> Result<Self, MatchError> {
        check_state_dict(&sd, &cfg)?;
        let mut names: Vec<_> = sd.keys().filter(|k| !k.ends_with("num_batches_tracked")).cloned().collect();
        names.sort();
        let mut h = 0xcbf29ce484222325u64;
        let mut sd32 = HashMap::new();
        for n in names {
            let t = sd[&n].to_dtype(DType::F32).map_err(model_err)?;
            fnv(&mut h, n.as_bytes());
            for v in t.flatten_all().and_then(|t| t.to_vec1::<f32>()).map_err(model_err)? {
                fnv(&mut h, &v.to_le_bytes());
            }
            sd32.insert(n, t.to_device(device).map_err(model_err)?);
        }
        let cfg_json = serde_json::to_string(&cfg).unwrap_or_default();
        let mut hc = 0xcbf29ce484222325u64;
        fnv(&mut hc, cfg_json.as_bytes());
        let vb = VarBuilder::from_tensors(sd32, DType::F32, device);
        let parts = Parts::load(vb, &cfg)?;
        Ok(Self { cfg, parts, device: device.clone(), fingerprint: format!("loftr-w{h:016x}-c{hc:016x}-v1") })
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// `(1, 1, H, W)` image in [0, 1] (kornia's input: a grayscale float tensor, from a colour
    /// image by kornia's `rgb_to_grayscale`: [`Grayscale::Kornia`], which [`Matcher::input`]
    /// applies).
    pub fn image_tensor(&self, img: &MatcherImage) -> Result<Tensor, MatchError> {
        let (w, h) = img.dimensions();
        Tensor::from_slice(img.as_slice(), (1, 1, h as usize, w as usize), &self.device).map_err(model_err)
    }

    /// Coarse cells kept by a pixel mask: kornia's `mask[..., ::8, ::8]`.
    pub fn coarse_mask(mask: &Mask) -> Vec<bool> {
        let (hc, wc) = (coarse_len(mask.height as usize), coarse_len(mask.width as usize));
        let mut m = vec![false; hc * wc];
        for y in 0..hc {
            for x in 0..wc {
                m[y * wc + x] = mask.get((x * 8) as u32, (y * 8) as u32);
            }
        }
        m
    }

    /// The whole pipeline as `LoFTR.forward` for one pair. `pix_masks` as kornia's
    /// `mask0`/`mask1`; `boxes`, when given, keeps only the matches that [`BoxFilter`] names
    /// and computes the fine FPN branch only where those matches need it (same values as the
    /// full computation).
    pub fn run(
        &self,
        img0: &Tensor,
        img1: &Tensor,
        pix_masks: Option<(&Mask, &Mask)>,
        boxes: Option<BoxFilter>,
        trace: Option<&mut Trace>,
    ) -> Result<LoftrOutput, MatchError> {
        self.run_tensors(img0, img1, pix_masks, boxes, trace).map_err(model_err)
    }

    /// [`Self::run`] with candle's error.
    fn run_tensors(
        &self,
        img0: &Tensor,
        img1: &Tensor,
        pix_masks: Option<(&Mask, &Mask)>,
        boxes: Option<BoxFilter>,
        mut trace: Option<&mut Trace>,
    ) -> candle_core::Result<LoftrOutput> {
        let p = &self.parts;
        let bb = &p.backbone;
        // stage timings: one span per stage (free without a subscriber; the CLI prints them
        // with MVASSOC_TRACE)
        let _run = tracing::info_span!("loftr", masks = pix_masks.is_some(), boxes = boxes.is_some()).entered();
        let stage = tracing::info_span!("backbone").entered();
        // One image at a time: backbone, then (full runs) the fine branch right away, keeping
        // only the coarse map and the fine map, so that at most one image's 1/2-resolution
        // intermediates are alive. Box-restricted runs keep the ResNet maps for later.
        let want_trace = trace.is_some();
        let (cm0, cm1) = match pix_masks {
            Some((m0, m1)) => (Some(Self::coarse_mask(m0)), Some(Self::coarse_mask(m1))),
            None => (None, None),
        };
        // With masks, the ResNet runs only on the receptive field of the unmasked cells grown by
        // FINE_MARGIN cells (what the fine branch reads around a matched cell): kornia computes
        // everything and then ignores the masked cells, so the values used are the same.
        let side = |img: &Tensor, cm: Option<&Vec<bool>>, margin_boxes: Option<&[PixelBox]>| -> candle_core::Result<Side> {
            let c = match cm {
                Some(cm) => {
                    let (_, _, h, w) = img.dims4()?;
                    let (hc, wc) = (coarse_len(h), coarse_len(w));
                    let inb = margin_boxes.map(|b| cells_in_boxes(b, hc, wc));
                    let need = coarse_need(cm, inb.as_deref(), hc, wc);
                    let (c, frac) = bb.forward_coarse_spans(img, &need)?;
                    tracing::debug!(percent = (100.0 * frac).round(), "backbone on part of the pixels");
                    c
                }
                None => bb.forward_coarse(img)?,
            };
            if boxes.is_some() {
                return Ok((c.x3_out.clone(), Some(c), None, None));
            }
            let x3 = c.x3_out.clone();
            let f = bb.forward_fine(&c)?;
            drop(c);
            let fm = FineMap::whole(&f)?;
            Ok((x3, None, Some(fm), if want_trace { Some(f) } else { None }))
        };
        // the fine margin of image a only around cells in boxes when only those can match
        let margin_a = match boxes {
            Some(BoxFilter::A(a)) => Some(a),
            _ => None,
        };
        let (x3_0, c0, fm0, tf0) = side(img0, cm0.as_ref(), margin_a)?;
        let (x3_1, c1, fm1, tf1) = side(img1, cm1.as_ref(), None)?;
        drop(stage);
        let stage = tracing::info_span!("coarse_transformer").entered();
        if let Some(t) = trace.as_deref_mut() {
            t.coarse0 = Some(x3_0.clone());
            t.coarse1 = Some(x3_1.clone());
            t.fine0 = tf0;
            t.fine1 = tf1;
        }
        let (_, cc, h0c, w0c) = x3_0.dims4()?;
        let (_, _, h1c, w1c) = x3_1.dims4()?;
        let tokens = |x: &Tensor, h: usize, w: usize| -> candle_core::Result<Tensor> {
            let pe = position_encoding::position_encoding(cc, h, w, self.cfg.coarse.temp_bug_fix, &self.device)?;
            x.squeeze(0)?.add(&pe)?.reshape((cc, h * w))?.t()?.contiguous()
        };
        let t0 = tokens(&x3_0, h0c, w0c)?;
        let t1 = tokens(&x3_1, h1c, w1c)?;
        let ids = |m: &Option<Vec<bool>>, n: usize| -> Vec<usize> {
            match m {
                Some(m) => (0..n).filter(|&i| m[i]).collect(),
                None => (0..n).collect(),
            }
        };
        let ids0 = ids(&cm0, h0c * w0c);
        let ids1 = ids(&cm1, h1c * w1c);
        let sel = |t: &Tensor, ids: &[usize], n: usize| -> candle_core::Result<Tensor> {
            if ids.len() == n {
                return t.unsqueeze(0);
            }
            let ix = Tensor::from_vec(ids.iter().map(|&i| i as u32).collect::<Vec<_>>(), ids.len(), &self.device)?;
            t.index_select(&ix, 0)?.unsqueeze(0)
        };
        if ids0.is_empty() || ids1.is_empty() {
            return Ok(LoftrOutput::default());
        }
        let (f0, f1) = p.loftr_coarse.forward(&sel(&t0, &ids0, h0c * w0c)?, &sel(&t1, &ids1, h1c * w1c)?)?;
        let (f0, f1) = (f0.squeeze(0)?, f1.squeeze(0)?);
        drop(stage);
        let stage = tracing::info_span!("coarse_matching").entered();
        if let Some(t) = trace.as_deref_mut() {
            t.tr0 = Some((f0.clone(), ids0.clone()));
            t.tr1 = Some((f1.clone(), ids1.clone()));
        }
        let mc = &self.cfg.match_coarse;
        let border0 = coarse_matching::off_border(h0c, w0c, mc.border_rm, cm0.as_deref());
        let border1 = coarse_matching::off_border(h1c, w1c, mc.border_rm, cm1.as_deref());
        let mut matches: Vec<CoarseMatch> =
            coarse_matching::coarse_match(&f0, &f1, &ids0, &ids1, &border0, &border1, mc.dsmax_temperature, mc.thr)?;
        match boxes {
            Some(BoxFilter::A(a)) => {
                let inb = cells_in_boxes(a, h0c, w0c);
                matches.retain(|m| inb[m.i]);
            }
            Some(BoxFilter::Either(bx)) => {
                // image b's keypoint moves by at most `half` px in the fine stage: keep the
                // cells within that of a box, then filter exactly after refinement
                let half = self.fine_half_px();
                let grown_b: Vec<PixelBox> = bx.b.iter().map(|q| grown(q, half)).collect();
                let (ina, inb) = (cells_in_boxes(bx.a, h0c, w0c), cells_in_boxes(&grown_b, h1c, w1c));
                matches.retain(|m| ina[m.i] || inb[m.j]);
            }
            None => {}
        }
        drop(stage);
        let mut out = LoftrOutput::default();
        if matches.is_empty() {
            return Ok(out);
        }
        let stage = tracing::info_span!("fine", matches = matches.len()).entered();
        let stride = self.cfg.resolution[0] / self.cfg.resolution[1];
        let cells0: Vec<(usize, usize)> = matches.iter().map(|m| (m.i / w0c, m.i % w0c)).collect();
        let cells1: Vec<(usize, usize)> = matches.iter().map(|m| (m.j / w1c, m.j % w1c)).collect();
        let win = self.cfg.fine_window_size;
        let (fm0, fm1) = match (fm0, fm1, &c0, &c1) {
            (Some(a), Some(b), _, _) => (a, b),
            (_, _, Some(c0), Some(c1)) => {
                (bb.fine_regions(c0, &cells0, stride, win)?, bb.fine_regions(c1, &cells1, stride, win)?)
            }
            _ => unreachable!("fine maps or ResNet maps are kept"),
        };
        drop((c0, c1));
        let w0 = fm0.windows(&cells0, stride, win, &self.device)?;
        let w1 = fm1.windows(&cells1, stride, win, &self.device)?;
        // coarse tokens of the matched cells: row of grid id in the unmasked token list
        let rowmap = |ids: &[usize], n: usize| {
            let mut r = vec![u32::MAX; n];
            for (k, &i) in ids.iter().enumerate() {
                r[i] = k as u32;
            }
            r
        };
        let (rm0, rm1) = (rowmap(&ids0, h0c * w0c), rowmap(&ids1, h1c * w1c));
        let ix0 = Tensor::from_vec(matches.iter().map(|m| rm0[m.i]).collect::<Vec<_>>(), matches.len(), &self.device)?;
        let ix1 = Tensor::from_vec(matches.iter().map(|m| rm1[m.j]).collect::<Vec<_>>(), matches.len(), &self.device)?;
        let (fw0, fw1) = p.fine_preprocess.forward(&w0, &w1, &f0.index_select(&ix0, 0)?, &f1.index_select(&ix1, 0)?)?;
        let (fw0, fw1) = p.loftr_fine.forward(&fw0, &fw1)?;
        if let Some(t) = trace {
            t.fine_tr = Some((fw0.clone(), fw1.clone()));
        }
        let (offs, stds) = fine_matching::fine_offsets(&fw0, &fw1)?;
        drop(stage);
        let half = self.fine_half_px();
        let sc = self.cfg.resolution[0] as f32;
        for (k, m) in matches.iter().enumerate() {
            let k0 = [(m.i % w0c) as f32 * sc, (m.i / w0c) as f32 * sc];
            let k1c = [(m.j % w1c) as f32 * sc, (m.j / w1c) as f32 * sc];
            out.keypoints0.push(k0);
            out.keypoints1.push([k1c[0] + offs[k][0] * half, k1c[1] + offs[k][1] * half]);
            out.confidence.push(m.conf);
            out.i_ids.push(m.i);
            out.j_ids.push(m.j);
            out.std.push(stds[k]);
        }
        Ok(out)
    }

    /// How far (pixels) the fine stage can move image b's keypoint from its coarse cell:
    /// kornia's `(W // 2) * resolution[1]` times an expectation in [-1, 1].
    fn fine_half_px(&self) -> f32 {
        (self.cfg.fine_window_size / 2) as f32 * self.cfg.resolution[1] as f32
    }

    fn check_inputs(a: &MatcherImage, b: &MatcherImage, masks: Option<(&Mask, &Mask)>) -> Result<(), MatchError> {
        if let Some((m0, m1)) = masks {
            if (m0.width, m0.height) != a.dimensions() || (m1.width, m1.height) != b.dimensions() {
                return Err(MatchError::Size(format!(
                    "masks {}x{} / {}x{} vs images {:?} / {:?}",
                    m0.width,
                    m0.height,
                    m1.width,
                    m1.height,
                    a.dimensions(),
                    b.dimensions()
                )));
            }
        }
        for (n, i) in [("a", a), ("b", b)] {
            if i.width() < 16 || i.height() < 16 {
                return Err(MatchError::Size(format!("image {n} {:?} is too small for LoFTR", i.dimensions())));
            }
        }
        Ok(())
    }

    fn to_correspondences(o: &LoftrOutput) -> Vec<Correspondence> {
        // kornia's reference frame -> OpenCV convention (module docs)
        (0..o.confidence.len())
            .map(|k| Correspondence {
                pa: [o.keypoints0[k][0] - 0.5, o.keypoints0[k][1] - 0.5],
                pb: [o.keypoints1[k][0] - 0.5, o.keypoints1[k][1] - 0.5],
                confidence: o.confidence[k].clamp(0.0, 1.0),
            })
            .collect()
    }

    /// The association setting: the matches of [`Matcher::match_pair`] whose point in `a` lies
    /// inside one of `boxes_a` (OpenCV pixels, inclusive: [`in_any_box`]), computing the fine
    /// stage only for those. Identical to filtering the full call's output.
    pub fn match_pair_in_boxes(
        &self,
        a: &MatcherImage,
        b: &MatcherImage,
        masks: Option<(&Mask, &Mask)>,
        boxes_a: &[PixelBox],
    ) -> Result<Vec<Correspondence>, MatchError> {
        Self::check_inputs(a, b, masks)?;
        let o = self.run(&self.image_tensor(a)?, &self.image_tensor(b)?, masks, Some(BoxFilter::A(boxes_a)), None)?;
        Ok(Self::to_correspondences(&o))
    }
}

/// Which matches a box-restricted [`Loftr::run`] keeps (boxes in OpenCV pixels, inclusive).
#[derive(Clone, Copy, Debug)]
pub enum BoxFilter<'a> {
    /// Matches whose image-a point lies in a box of image a (the association setting,
    /// [`Loftr::match_pair_in_boxes`]).
    A(&'a [PixelBox]),
    /// Matches whose image-a point lies in a box of image a or whose image-b point lies in a
    /// box of image b: what the box affinities count ([`Matcher::match_pair_for_boxes`]).
    Either(BoxesAB<'a>),
}

impl Matcher for Loftr {
    fn name(&self) -> &str {
        "loftr"
    }
    fn fingerprint(&self) -> String {
        self.fingerprint.clone()
    }
    fn grayscale(&self) -> Grayscale {
        Grayscale::Kornia
    }
    fn match_pair(&self, a: &MatcherImage, b: &MatcherImage, masks: Option<(&Mask, &Mask)>) -> Result<Vec<Correspondence>, MatchError> {
        Self::check_inputs(a, b, masks)?;
        let o = self.run(&self.image_tensor(a)?, &self.image_tensor(b)?, masks, None, None)?;
        Ok(Self::to_correspondences(&o))
    }
    /// The fine stage only for coarse matches that can end in a box (see [`BoxFilter::Either`]);
    /// equal to filtering [`Matcher::match_pair`]'s output (tests/loftr_parity.rs).
    fn match_pair_for_boxes(
        &self,
        a: &MatcherImage,
        b: &MatcherImage,
        masks: Option<(&Mask, &Mask)>,
        boxes: BoxesAB,
    ) -> Result<Vec<Correspondence>, MatchError> {
        Self::check_inputs(a, b, masks)?;
        let o = self.run(&self.image_tensor(a)?, &self.image_tensor(b)?, masks, Some(BoxFilter::Either(boxes)), None)?;
        Ok(filter_for_boxes(Self::to_correspondences(&o), boxes))
    }
}
