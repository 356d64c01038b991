//! CPU kernels shared by the matchers, one file per concern:
//! - [`im2col`](conv2d_fused): im2col + GEMM convolutions with BatchNorm (or bias), residual
//!   and activation fused into the output pass ([`Epilogue`]);
//! - [`winograd`](conv3x3_winograd): Winograd F(2x2, 3x3) for 3x3 stride-1 layers;
//! - `direct`: XFeat's register-blocked direct 3x3 convolution for few channels;
//! - [`spans`](Spans): the span-restricted variants' output sets (compute only some outputs);
//! - [`upsample`](upsample2x_region): the FPN's `F.interpolate(scale_factor=2,
//!   mode="bilinear", align_corners=True)` followed by a crop (kornia's `ResNetFPN_8_2.forward`);
//! - `gemm`, `simd` and `host`: the single-threaded GEMM wrappers, the run-time SIMD dispatch
//!   and the CPU-tensor access every kernel (the transformer's and coarse matching's too) uses.
//!
//! Hand-written because candle 0.11's CPU conv2d reached ~50 GFLOP/s here against ~220 for
//! these (BENCHMARKS.md, "LoFTR"). Tuning knobs: `MVASSOC_CONV_COLBUF`,
//! `MVASSOC_WINOGRAD_TILES`, `MVASSOC_MAX_SIMD` ([`crate::knobs`], docs/ENVIRONMENT.md);
//! `cargo bench -p mvassoc-matchers --bench loftr_layers` shows their effect.

mod direct;
mod epilogue;
pub(crate) mod gemm;
mod host;
mod im2col;
mod simd;
mod spans;
mod upsample;
mod winograd;

pub(crate) use direct::{conv3x3_direct, direct_layout};
pub use epilogue::{selu, Act, Epilogue};
pub(crate) use gemm::{gemm_rowmajor, gemm_strided};
pub(crate) use host::{with_cpu_slice, with_slice, SendPtr};
pub use im2col::{conv2d, conv2d_candle, conv2d_fused, conv2d_fused_spans};
pub(crate) use simd::{simd_dispatch, simd_fn, simd_level};
pub use spans::Spans;
pub use upsample::{upsample2x_align_corners, upsample2x_region, upsample_src_range};
pub use winograd::{conv3x3_winograd, conv3x3_winograd_spans, winograd_weights};
