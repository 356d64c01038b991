//! The fused output pass of every convolution: eval BatchNorm (or a bias), residual,
//! activation.

use candle_core::Tensor;

/// The activation that ends an [`Epilogue`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Act {
    None,
    Relu,
    /// LeakyReLU with this negative slope.
    Leaky(f32),
    /// SELU (`torch.nn.SELU`, ALIKED's gate).
    Selu,
}

/// SELU's constants, as `torch.nn.functional.selu`.
pub const SELU_ALPHA: f32 = 1.673_263_2;
pub const SELU_SCALE: f32 = 1.050_701;

/// `torch.selu` of one value: `scale * x` above 0, `scale * alpha * (exp(x) - 1)` otherwise
/// (ATen's ELU kernel with SELU's coefficients). `exp(x) - 1` by the vectorising
/// [`fast_exp`](crate::loftr::coarse_matching::fast_exp) rather than libm's `expm1f` (a sixth
/// of ALIKED's time when scalar): off by at most ~1e-7 absolute near 0, where `expm1` is exact.
#[inline(always)]
pub fn selu(x: f32) -> f32 {
    let neg = (crate::loftr::coarse_matching::fast_exp(x.min(0.0)) - 1.0) * (SELU_ALPHA * SELU_SCALE);
    if x > 0.0 {
        x * SELU_SCALE
    } else {
        neg
    }
}

/// What follows the convolution, fused into its output pass (same arithmetic order as
/// PyTorch's separate ops): `y * scale + shift` (eval BatchNorm), `+ residual`, activation.
pub struct Epilogue<'a> {
    /// Per output channel `(scale, shift)`; a bias is `(1, bias)`.
    pub bn: Option<(&'a [f32], &'a [f32])>,
    /// Added after the BatchNorm; has the output's shape.
    pub residual: Option<&'a Tensor>,
    pub act: Act,
}

impl Epilogue<'_> {
    /// The bare convolution.
    pub const NONE: Epilogue<'static> = Epilogue { bn: None, residual: None, act: Act::None };
}

/// `y * scale + shift`, `+ residual`, activation, in PyTorch's order, over one output segment.
#[inline(always)]
pub(super) fn epilogue(seg: &mut [f32], bn: Option<(f32, f32)>, res: Option<&[f32]>, act: Act) {
    if let Some((a, c)) = bn {
        seg.iter_mut().for_each(|v| *v = *v * a + c);
    }
    if let Some(r) = res {
        seg.iter_mut().zip(r).for_each(|(v, q)| *v += q);
    }
    match act {
        Act::None => {}
        Act::Relu => seg.iter_mut().for_each(|v| *v = v.max(0.0)),
        Act::Leaky(s) => seg.iter_mut().for_each(|v| {
            if *v < 0.0 {
                *v *= s
            }
        }),
        Act::Selu => seg.iter_mut().for_each(|v| *v = selu(*v)),
    }
}
