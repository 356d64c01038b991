//! Host memory for the kernels: the f32 values of CPU tensors, and the output pointer that
//! parallel jobs share.

use candle_core::{Result, Tensor};

/// `f` over the f32 values of a CPU tensor (made contiguous first); an error on other devices.
pub(crate) fn with_slice<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let t = if t.is_contiguous() { t.clone() } else { t.contiguous()? };
    let (g, l) = t.storage_and_layout();
    match &*g {
        candle_core::Storage::Cpu(c) => {
            let v = c.as_slice::<f32>()?;
            f(&v[l.start_offset()..l.start_offset() + l.shape().elem_count()])
        }
        _ => candle_core::bail!("CPU kernels: CPU tensors only"),
    }
}

/// `f` over the f32 values of a tensor that is on the CPU, f32 and contiguous already; `None`
/// for any other tensor (callers then take a general path instead of copying).
pub(crate) fn with_cpu_slice<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Option<R> {
    let (st, l) = t.storage_and_layout();
    match &*st {
        candle_core::Storage::Cpu(cs) => {
            let s = cs.as_slice::<f32>().ok()?;
            let off = l.start_offset();
            l.is_contiguous().then(|| f(&s[off..off + l.shape().elem_count()]))
        }
        _ => None,
    }
}

/// [`with_slice`] for the optional fused residual, which must hold `len`
/// values (the convolution's output size).
pub(super) fn with_opt_slice<R>(t: Option<&Tensor>, len: usize, f: impl FnOnce(Option<&[f32]>) -> Result<R>) -> Result<R> {
    match t {
        Some(t) => with_slice(t, |s| {
            if s.len() != len {
                candle_core::bail!("convolution: residual has {} values, the output {len}", s.len());
            }
            f(Some(s))
        }),
        None => f(None),
    }
}

/// The output buffer of a parallel kernel, shared by its jobs; each job writes its own,
/// disjoint part. [`Self::get`] (a method, not the field) makes closures capture the whole
/// `SendPtr` rather than the bare `*mut f32`, which is neither `Send` nor `Sync`.
#[derive(Clone, Copy)]
pub(crate) struct SendPtr(pub(crate) *mut f32);

// SAFETY: a SendPtr points into a buffer that outlives the parallel loop using it (the owner
// reads the buffer only after rayon has joined), and the jobs write disjoint ranges, so
// handing the pointer to other threads cannot make two of them touch the same element.
unsafe impl Send for SendPtr {}
// SAFETY: as for Send: shared access only ever writes disjoint ranges.
unsafe impl Sync for SendPtr {}

impl SendPtr {
    #[inline(always)]
    pub(crate) fn get(self) -> *mut f32 {
        self.0
    }
}
