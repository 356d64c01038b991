//! Run-time SIMD dispatch. The build targets baseline x86-64 (SSE2), so the kernels' loops
//! use wide vectors only inside `#[target_feature]` functions, entered after checking the CPU
//! once ([`simd_level`]). This is the crate's only CPU-feature probe.

/// The widest SIMD level the kernels use (2: AVX-512F + AVX2 + FMA, 1: AVX2 + FMA,
/// 0: baseline): the CPU's, lowered by `MVASSOC_MAX_SIMD` ([`crate::knobs`]); detected once.
/// The `unsafe` calls of `target_feature` code below rely on it never exceeding the CPU's.
pub(crate) fn simd_level() -> u8 {
    static LEVEL: std::sync::OnceLock<u8> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| cpu_level().min(crate::knobs::get().max_simd))
}

fn cpu_level() -> u8 {
    #[cfg(target_arch = "x86_64")]
    {
        let (avx2, fma) = (std::is_x86_feature_detected!("avx2"), std::is_x86_feature_detected!("fma"));
        if std::is_x86_feature_detected!("avx512f") && avx2 && fma {
            return 2;
        }
        if avx2 && fma {
            return 1;
        }
    }
    0
}

/// Calls `f(args)` (an `#[inline(always)]` kernel body) compiled for [`simd_level`]: the
/// element-wise loops of the transforms and epilogues. No fast-math: every level gives the
/// same bits.
macro_rules! simd_dispatch {
    ($f:ident($($a:expr),* $(,)?)) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx512f,avx2,fma")]
            unsafe fn wide<F: FnOnce()>(g: F) {
                g()
            }
            #[target_feature(enable = "avx2,fma")]
            unsafe fn mid<F: FnOnce()>(g: F) {
                g()
            }
            match $crate::conv::simd_level() {
                // SAFETY: level 2 is only reported on CPUs with AVX-512F, AVX2 and FMA.
                2 => unsafe { wide(|| $f($($a),*)) },
                // SAFETY: level 1 is only reported on CPUs with AVX2 and FMA.
                1 => unsafe { mid(|| $f($($a),*)) },
                _ => $f($($a),*),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            $f($($a),*)
        }
    }};
}
pub(crate) use simd_dispatch;

/// Defines `fn name(args) -> r` that runs the `#[inline(always)]` function `body` compiled for
/// [`simd_level`] (the named-function form of [`simd_dispatch`], for kernels with a result).
macro_rules! simd_fn {
    ($name:ident, $body:ident, ($($a:ident: $t:ty),*) -> $r:ty) => {
        fn $name($($a: $t),*) -> $r {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                unsafe fn v4($($a: $t),*) -> $r { $body($($a),*) }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn v3($($a: $t),*) -> $r { $body($($a),*) }
                match $crate::conv::simd_level() {
                    // SAFETY: level 2 is only reported on CPUs with AVX-512F, AVX2 and FMA.
                    2 => return unsafe { v4($($a),*) },
                    // SAFETY: level 1 is only reported on CPUs with AVX2 and FMA.
                    1 => return unsafe { v3($($a),*) },
                    _ => {}
                }
            }
            $body($($a),*)
        }
    };
}
pub(crate) use simd_fn;
