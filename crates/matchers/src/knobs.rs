//! The matchers' tuning and comparison knobs, read from the environment once, on first use
//! (the kernels ask for them on every convolution). They change speed or pick an alternative
//! kernel for measurements; none is needed for normal use. docs/ENVIRONMENT.md lists them with
//! every other `MVASSOC_*` variable of the repository.
//!
//! A value that does not parse is ignored (the default applies); the switches count as set
//! whatever their value.

use std::sync::OnceLock;

/// The knobs in force.
#[derive(Clone, Debug, PartialEq)]
pub struct Knobs {
    /// `MVASSOC_CONV_COLBUF`: f32 values of im2col columns per strip of output rows (default
    /// 524288, 2 MiB).
    pub conv_colbuf: usize,
    /// `MVASSOC_WINOGRAD_TILES`: 2x2 output tiles per Winograd job (default 192, at least 2).
    pub winograd_tiles: usize,
    /// `MVASSOC_MAX_SIMD` = `avx512` | `avx2` | `baseline`: the widest SIMD level the
    /// hand-written kernels may use (default: whatever the CPU has), as 2, 1 or 0. Only XFeat's
    /// direct convolution rounds differently at another level; elsewhere it changes speed.
    pub max_simd: u8,
    /// `MVASSOC_LOFTR_NO_WINOGRAD` (set): LoFTR's 3x3 stride-1 convolutions by im2col + GEMM
    /// instead of Winograd (values within ~1e-6).
    pub loftr_no_winograd: bool,
    /// `MVASSOC_LOFTR_CANDLE_TRANSFORMER` (set): LoFTR's encoder layers with candle's ops
    /// instead of the fused CPU passes (same arithmetic up to summation order).
    pub loftr_candle_transformer: bool,
}

impl Default for Knobs {
    fn default() -> Self {
        Self {
            conv_colbuf: 512 << 10,
            winograd_tiles: 192,
            max_simd: 2,
            loftr_no_winograd: false,
            loftr_candle_transformer: false,
        }
    }
}

impl Knobs {
    /// The knobs from a variable lookup (`std::env::var` for the process's).
    pub fn from_lookup(var: impl Fn(&str) -> Option<String>) -> Self {
        let d = Self::default();
        let num = |k: &str, dflt: usize| var(k).and_then(|v| v.trim().parse().ok()).unwrap_or(dflt);
        let max_simd = match var("MVASSOC_MAX_SIMD").map(|v| v.trim().to_ascii_lowercase()).as_deref() {
            Some("avx512") => 2,
            Some("avx2") => 1,
            Some("baseline") => 0,
            _ => d.max_simd,
        };
        Self {
            conv_colbuf: num("MVASSOC_CONV_COLBUF", d.conv_colbuf),
            // a job of fewer than 2 tiles would outgrow its scratch buffers (balanced_chunks
            // never makes 1-tile jobs)
            winograd_tiles: num("MVASSOC_WINOGRAD_TILES", d.winograd_tiles).max(2),
            max_simd,
            loftr_no_winograd: var("MVASSOC_LOFTR_NO_WINOGRAD").is_some(),
            loftr_candle_transformer: var("MVASSOC_LOFTR_CANDLE_TRANSFORMER").is_some(),
        }
    }
}

/// The process's knobs (read from the environment on the first call).
pub fn get() -> &'static Knobs {
    static KNOBS: OnceLock<Knobs> = OnceLock::new();
    KNOBS.get_or_init(|| Knobs::from_lookup(|k| std::env::var(k).ok()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_values_and_falls_back_to_defaults() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| pairs.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
        };
        assert_eq!(Knobs::from_lookup(env(&[])), Knobs::default());
        let k = Knobs::from_lookup(env(&[
            ("MVASSOC_CONV_COLBUF", "1024"),
            ("MVASSOC_WINOGRAD_TILES", "1"),
            ("MVASSOC_MAX_SIMD", "AVX2"),
            ("MVASSOC_LOFTR_NO_WINOGRAD", ""),
        ]));
        assert_eq!((k.conv_colbuf, k.winograd_tiles, k.max_simd, k.loftr_no_winograd), (1024, 2, 1, true));
        assert!(!k.loftr_candle_transformer);
        let k = Knobs::from_lookup(env(&[("MVASSOC_CONV_COLBUF", "lots"), ("MVASSOC_MAX_SIMD", "sse9")]));
        assert_eq!((k.conv_colbuf, k.max_simd), (512 << 10, 2));
    }
}
