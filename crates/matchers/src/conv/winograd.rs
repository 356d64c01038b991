//! Winograd F(2x2, 3x3) for 3x3 stride-1 convolutions, with the fused epilogue.

use candle_core::{Result, Tensor};

use super::epilogue::{epilogue, Epilogue};
use super::gemm::{at_least_two, balanced_chunks, gemm_rowmajor};
use super::host::{with_opt_slice, with_slice, SendPtr};
use super::simd::simd_dispatch;
use super::Spans;

/// Winograd F(2x2, 3x3) weights `U = G g G^T`, laid out `(16, Cout, Cin)`.
pub fn winograd_weights(w: &Tensor) -> Result<Vec<f32>> {
    let (cout, cin, kh, kw) = w.dims4()?;
    if kh != 3 || kw != 3 {
        candle_core::bail!("winograd: 3x3 kernels only");
    }
    let g = w.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
    let gm = [[1.0f32, 0.0, 0.0], [0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [0.0, 0.0, 1.0]];
    let mut u = vec![0f32; 16 * cout * cin];
    for co in 0..cout {
        for ci in 0..cin {
            let k = &g[(co * cin + ci) * 9..(co * cin + ci + 1) * 9];
            // t = G k (4x3), U = t G^T (4x4)
            let mut t = [[0f32; 3]; 4];
            for i in 0..4 {
                for j in 0..3 {
                    t[i][j] = gm[i][0] * k[j] + gm[i][1] * k[3 + j] + gm[i][2] * k[6 + j];
                }
            }
            for i in 0..4 {
                for j in 0..4 {
                    let v = t[i][0] * gm[j][0] + t[i][1] * gm[j][1] + t[i][2] * gm[j][2];
                    u[((i * 4 + j) * cout + co) * cin + ci] = v;
                }
            }
        }
    }
    Ok(u)
}

/// One channel's Winograd input transform `V = B^T d B` for `nt` tiles of one tile row,
/// vectorised across tiles: each of the 4 input rows is split into its even and odd columns,
/// so that the 4 values of tile `t` are `E[t], O[t], E[t+1], O[t+1]` (contiguous loads).
/// Writes `vbuf[(p * cin + ci) * nt + t]` for the 16 positions `p`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn wg_input(
    plane: &[f32],
    h: usize,
    wd: usize,
    iy0: isize,
    ix0: isize,
    nt: usize,
    eo: &mut [f32],
    vbuf: &mut [f32],
    ci: usize,
    cin: usize,
) {
    let n1 = nt + 1;
    for r in 0..4 {
        let (e, o) = eo[2 * r * n1..(2 * r + 2) * n1].split_at_mut(n1);
        let iy = iy0 + r as isize;
        if iy < 0 || iy >= h as isize {
            e.fill(0.0);
            o.fill(0.0);
            continue;
        }
        let row = &plane[iy as usize * wd..(iy as usize + 1) * wd];
        // k in lo..hi reads two columns inside the row (the fast, vectorised copy); the few
        // others touch the zero padding
        let lo = if ix0 < 0 { ((-ix0) as usize).div_ceil(2) } else { 0 }.min(n1);
        let hi = if (ix0 + 2) as usize <= wd { ((wd as isize - ix0) as usize / 2).min(n1) } else { 0 }.max(lo);
        let at = |ix: isize| if ix >= 0 && ix < wd as isize { row[ix as usize] } else { 0.0 };
        for k in (0..lo).chain(hi..n1) {
            e[k] = at(ix0 + 2 * k as isize);
            o[k] = at(ix0 + 2 * k as isize + 1);
        }
        if lo < hi {
            let s0 = (ix0 + 2 * lo as isize) as usize;
            let src = &row[s0..s0 + 2 * (hi - lo)];
            for ((ev, ov), p) in e[lo..hi].iter_mut().zip(o[lo..hi].iter_mut()).zip(src.chunks_exact(2)) {
                *ev = p[0];
                *ov = p[1];
            }
        }
    }
    // vertical transform (B^T over the 4 rows) on the even and the odd columns, in place
    for par in 0..2 {
        let at = |r: usize| (2 * r + par) * n1;
        let (r0, rest) = eo[at(0)..].split_at_mut(2 * n1);
        let (r1, rest) = rest.split_at_mut(2 * n1);
        let (r2, r3) = rest.split_at_mut(2 * n1);
        let (r0, r1, r2, r3) = (&mut r0[..n1], &mut r1[..n1], &mut r2[..n1], &mut r3[..n1]);
        for k in 0..n1 {
            let (d0, d1, d2, d3) = (r0[k], r1[k], r2[k], r3[k]);
            r0[k] = d0 - d2;
            r1[k] = d1 + d2;
            r2[k] = d2 - d1;
            r3[k] = d1 - d3;
        }
    }
    // horizontal transform of each transformed row a into the 4 positions p = a * 4 + q
    let vp = vbuf.as_mut_ptr();
    for a in 0..4 {
        let e = &eo[2 * a * n1..(2 * a + 1) * n1];
        let o = &eo[(2 * a + 1) * n1..(2 * a + 2) * n1];
        // SAFETY: the four rows p = a * 4 + q (q = 0..4) of channel ci are disjoint `nt`-long
        // ranges of `vbuf`, which holds 16 x cin x nt values; nothing else borrows it here.
        let row = |q: usize| unsafe { std::slice::from_raw_parts_mut(vp.add(((a * 4 + q) * cin + ci) * nt), nt) };
        let (v0, v1, v2, v3) = (row(0), row(1), row(2), row(3));
        for t in 0..nt {
            let (e0, o0, e1, o1) = (e[t], o[t], e[t + 1], o[t + 1]);
            v0[t] = e0 - e1;
            v1[t] = o0 + e1;
            v2[t] = e1 - o0;
            v3[t] = o0 - o1;
        }
    }
}

/// 3x3 stride-1 convolution by Winograd F(2x2, 3x3) (2.25x fewer multiplications than the
/// direct GEMM; the transforms only use 0, +-1, +-0.5, so the values stay within ~1e-6 of it),
/// with the same fused epilogue as [`conv2d_fused`](super::conv2d_fused). `u` from
/// [`winograd_weights`].
pub fn conv3x3_winograd(x: &Tensor, u: &[f32], cout: usize, padding: usize, ep: &Epilogue) -> Result<Tensor> {
    conv3x3_winograd_spans(x, u, cout, padding, ep, None)
}

/// [`conv3x3_winograd`] computing only the 2x2 tiles that touch the outputs of `spans` (the
/// rest stays 0).
pub fn conv3x3_winograd_spans(
    x: &Tensor,
    u: &[f32],
    cout: usize,
    padding: usize,
    ep: &Epilogue,
    spans: Option<&Spans>,
) -> Result<Tensor> {
    use rayon::prelude::*;
    let (b, cin, h, wd) = x.dims4()?;
    if u.len() != 16 * cout * cin || h + 2 * padding < 3 || wd + 2 * padding < 3 {
        candle_core::bail!("winograd: bad shapes");
    }
    let oh = h + 2 * padding - 2;
    let ow = wd + 2 * padding - 2;
    if let Some(s) = spans {
        if s.0.len() != oh {
            candle_core::bail!("winograd: {} spans for {oh} output rows", s.0.len());
        }
    }
    let (nty, ntx) = (oh.div_ceil(2), ow.div_ceil(2));
    // tile range of each tile row
    let tiles: Vec<(usize, usize)> = (0..nty)
        .map(|ty| match spans {
            None => (0, ntx),
            Some(s) => {
                let mut lo = usize::MAX;
                let mut hi = 0;
                for oy in [2 * ty, 2 * ty + 1] {
                    if let Some(&(a, bb)) = s.0.get(oy) {
                        if a < bb {
                            lo = lo.min(a / 2);
                            hi = hi.max(bb.min(ow).div_ceil(2));
                        }
                    }
                }
                if lo < hi { at_least_two(lo, hi, ntx) } else { (0, 0) }
            }
        })
        .collect();
    // tiles per job (a tile row is split into chunks)
    let chunk = crate::knobs::get().winograd_tiles;
    let jobs: Vec<(usize, usize, usize, usize)> = (0..b)
        .flat_map(|bi| {
            let tiles = &tiles;
            (0..nty).flat_map(move |ty| {
                let (lo, hi) = tiles[ty];
                balanced_chunks(lo, hi, chunk).map(move |(t0, t1)| (bi, ty, t0, t1 - t0))
            })
        })
        .collect();
    let mut out = vec![0f32; b * cout * oh * ow];
    with_slice(x, |xv| with_opt_slice(ep.residual, b * cout * oh * ow, |res| {
        let op = SendPtr(out.as_mut_ptr());
        jobs.par_iter().for_each_init(
            || (vec![0f32; 16 * cin * chunk], vec![0f32; 16 * cout * chunk], vec![0f32; 8 * (chunk + 1)], vec![0f32; 2 * chunk]),
            |(vbuf, mbuf, eo, ybuf), &job| {
                let ctx = WgCtx { xv, u, res, ep, op, cin, cout, h, wd, oh, ow, padding };
                simd_dispatch!(wg_job(&ctx, vbuf, mbuf, eo, ybuf, job));
            },
        );
        Ok(())
    }))?;
    Tensor::from_vec(out, (b, cout, oh, ow), x.device())
}

/// What every Winograd job reads.
struct WgCtx<'a> {
    xv: &'a [f32],
    u: &'a [f32],
    res: Option<&'a [f32]>,
    ep: &'a Epilogue<'a>,
    op: SendPtr,
    cin: usize,
    cout: usize,
    h: usize,
    wd: usize,
    oh: usize,
    ow: usize,
    padding: usize,
}

/// One Winograd job: tiles `t0..t0 + nt` of tile row `ty` of image `bi`. Scratch: `vbuf`
/// (16 x Cin x nt transformed inputs), `mbuf` (16 x Cout x nt products), `eo` (even/odd
/// input columns), `ybuf` (2 x nt outputs of one row).
#[inline(always)]
fn wg_job(c: &WgCtx, vbuf: &mut [f32], mbuf: &mut [f32], eo: &mut [f32], ybuf: &mut [f32], (bi, ty, t0, nt): (usize, usize, usize, usize)) {
    let WgCtx { xv, u, res, ep, op, cin, cout, h, wd, oh, ow, padding } = *c;
    let xb = &xv[bi * cin * h * wd..(bi + 1) * cin * h * wd];
    let iy0 = (2 * ty) as isize - padding as isize;
    let ix0 = (2 * t0) as isize - padding as isize;
    for ci in 0..cin {
        wg_input(&xb[ci * h * wd..(ci + 1) * h * wd], h, wd, iy0, ix0, nt, eo, vbuf, ci, cin);
    }
    // 16 GEMMs: M[p] (Cout, nt) = U[p] (Cout, Cin) @ V[p] (Cin, nt)
    for p in 0..16 {
        // SAFETY: U[p] (cout, cin), V[p] (cin, nt) and M[p] (cout, nt) are row-major blocks
        // inside `u` (16 x cout x cin), `vbuf` (16 x cin x nt) and `mbuf` (16 x cout x nt).
        unsafe {
            gemm_rowmajor(cout, nt, cin, mbuf.as_mut_ptr().add(p * cout * nt), nt, u.as_ptr().add(p * cout * cin), cin, vbuf.as_ptr().add(p * cin * nt), nt)
        };
    }
    // output transform Y = A^T M A (vectorised across tiles), epilogue, store
    let (ye, yo) = ybuf[..2 * nt].split_at_mut(nt);
    let (x0, x1) = (2 * t0, (2 * (t0 + nt)).min(ow));
    for co in 0..cout {
        let base = (bi * cout + co) * oh * ow;
        let ms: [&[f32]; 16] = std::array::from_fn(|p| &mbuf[(p * cout + co) * nt..(p * cout + co + 1) * nt]);
        for r in 0..2 {
            let oy = 2 * ty + r;
            if oy >= oh {
                continue;
            }
            // A^T over the rows a of M: output row 0 = m0 + m1 + m2, row 1 = m1 - m2 - m3 (per
            // column q); then the same over the columns
            let [a0, a1, a2] = if r == 0 { [&ms[0..4], &ms[4..8], &ms[8..12]] } else { [&ms[4..8], &ms[8..12], &ms[12..16]] };
            let plus = r == 0;
            for t in 0..nt {
                let col = |q: usize| if plus { a0[q][t] + a1[q][t] + a2[q][t] } else { a0[q][t] - a1[q][t] - a2[q][t] };
                let (c0, c1, c2, c3) = (col(0), col(1), col(2), col(3));
                ye[t] = c0 + c1 + c2;
                yo[t] = c1 - c2 - c3;
            }
            let off = base + oy * ow + x0;
            // SAFETY: columns x0..x1 of output row oy, channel co: inside `out`, and this job's
            // tiles only (jobs cover disjoint tile ranges).
            let seg = unsafe { std::slice::from_raw_parts_mut(op.get().add(off), x1 - x0) };
            let mut pairs = seg.chunks_exact_mut(2);
            for (t, pr) in (&mut pairs).enumerate() {
                pr[0] = ye[t];
                pr[1] = yo[t];
            }
            if let [last] = pairs.into_remainder() {
                *last = ye[(x1 - x0) / 2];
            }
            epilogue(seg, ep.bn.map(|(a, c)| (a[co], c[co])), res.map(|rr| &rr[off..off + (x1 - x0)]), ep.act);
        }
    }
}
