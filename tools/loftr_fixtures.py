#!/usr/bin/env python3
"""Parity fixtures for the candle LoFTR port (crates/matchers/src/loftr/).

Not run by CI. Builds kornia's LoFTR (kornia 0.9.x) with random weights from a
fixed seed, runs it on a real image pair (a scikit-image sample photo and a
homography-warped copy) with the coarse threshold lowered so that matches exist,
and stores the intermediate tensors and the final matches as .npy files.

  reduced config -> fixtures/matchers/loftr/     (committed; weights ~1.5 MB)
  full outdoor   -> target/fixtures-loftr-full/  (not committed; --full-out DIR or
                    $MVASSOC_LOFTR_FULL_FIXTURES, which the ignored full-config parity test reads)

With --f64 the same model (weights and inputs cast exactly) also runs in float64, and the
float64 results are stored as references for the precision of the float32 paths (kornia's and
ours): `*_f64*.npy` (float32 arrays of the float64 values, see `save_f64`). --f64-only writes only
those files (the float32 fixtures and the weights are left untouched); --out DIR writes the
reduced fixtures to DIR instead (to check that a rerun reproduces the committed files), and
--f64-dump DIR also writes the whole float64 and float32 confidence matrices there (analysis).

Usage: python3 tools/loftr_fixtures.py [--full] [--reduced] [--f64 | --f64-only]
       [--out DIR] [--full-out DIR] [--f64-dump DIR]
(python3 of a virtual environment with torch, kornia 0.9.x, opencv-python and scikit-image.)
"""
import argparse
import copy
import json
import os

import cv2
import numpy as np
import torch
from kornia.feature.loftr.loftr import LoFTR, default_cfg
from kornia.feature.loftr.utils.position_encoding import PositionEncodingSine
from skimage import data as skdata

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RED_DIR = os.path.join(REPO, "fixtures", "matchers", "loftr")
FULL_DIR = os.environ.get("MVASSOC_LOFTR_FULL_FIXTURES") or os.path.join(REPO, "target", "fixtures-loftr-full")


def reduced_cfg():
    cfg = copy.deepcopy(default_cfg)
    cfg["resnetfpn"] = {"initial_dim": 24, "block_dims": [24, 40, 64]}
    cfg["coarse"].update({"d_model": 64, "d_ffn": 64, "nhead": 8, "layer_names": ["self", "cross"] * 2})
    cfg["fine"].update({"d_model": 24, "d_ffn": 24, "nhead": 4, "layer_names": ["self", "cross"]})
    return cfg


def make_pair(w, h):
    """Grayscale astronaut photo at w x h and a homography-warped copy."""
    img = cv2.cvtColor(skdata.astronaut(), cv2.COLOR_RGB2GRAY)
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    hm = np.array([[0.95, 0.06, 0.04 * w], [-0.04, 0.97, 0.03 * h], [0.00008 * 640 / w, -0.00005 * 480 / h, 1.0]])
    warped = cv2.warpPerspective(img, hm, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    return img, warped, hm


def homography_overlap(w, h, hm):
    """Pixels of a (w x h) whose image under `hm` lies in b, and pixels of b whose image under
    the inverse lies in a (like docs/METHOD.md §1.3)."""
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    pts = np.stack([xs.ravel(), ys.ravel(), np.ones(w * h)])

    def inside(hh):
        q = hh @ pts
        u, v = q[0] / q[2], q[1] / q[2]
        return ((u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)).reshape(h, w)

    return inside(hm), inside(np.linalg.inv(hm))


def overlap_masks(w, h, hm):
    """`homography_overlap` with a hole carved in as well."""
    m0, m1 = homography_overlap(w, h, hm)
    # carve a hole as well, so that the mask is not a padding rectangle
    m0[h // 3 : h // 2, w // 4 : w // 3] = False
    return m0, m1


def randomize(model, seed):
    g = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():
        for name, m in model.named_modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                c = m.num_features
                m.weight.copy_(0.5 + torch.rand(c, generator=g))
                m.bias.copy_(0.1 * torch.randn(c, generator=g))
                m.running_mean.copy_(0.1 * torch.randn(c, generator=g))
                m.running_var.copy_(0.5 + torch.rand(c, generator=g))
            if isinstance(m, torch.nn.LayerNorm):
                c = m.normalized_shape[0]
                m.weight.copy_(0.5 + torch.rand(c, generator=g))
                m.bias.copy_(0.1 * torch.randn(c, generator=g))
            if isinstance(m, torch.nn.Linear) and m.bias is not None:
                m.bias.copy_(0.05 * torch.randn(m.bias.shape, generator=g))


def build(cfg, seed, calib_images, sharpen):
    """Random LoFTR; the coarse/fine output convs are rescaled on the calibration pair so the
    features have unit std, and the last coarse norm2 gain is multiplied by `sharpen`, so that a
    random model gives a non-degenerate dual softmax (otherwise one hub cell takes every row)."""
    torch.manual_seed(seed)
    model = LoFTR(pretrained=None, config=cfg)
    randomize(model, seed)
    model.eval()
    with torch.no_grad():
        t = torch.cat([torch.from_numpy(i).float()[None, None] / 255.0 for i in calib_images], 0)
        fc, ff = model.backbone(t)
        model.backbone.layer3_outconv.weight.div_(fc.std())
        model.backbone.layer1_outconv2[3].weight.div_(ff.std())
        model.loftr_coarse.layers[-1].norm2.weight.mul_(sharpen)
    return model


class _Cfg(dict):
    """Stands in for the yacs CfgNode a real LoFTR checkpoint pickles in its hyper-parameters."""


def lightning_like(sd, with_objects=False):
    """A file shaped like a PyTorch Lightning checkpoint of LoFTR's PL_LoFTR module; with
    `with_objects`, its hyper-parameters hold a dict subclass (as a yacs CfgNode would)."""
    cfg = _Cfg if with_objects else dict
    params = [v for k, v in sd.items() if v.dtype.is_floating_point][:3]
    return {
        "epoch": 29,
        "global_step": 123456,
        "pytorch-lightning_version": "1.3.5",
        "state_dict": {"matcher." + k: v for k, v in sd.items()},
        "callbacks": {"ModelCheckpoint": {"best_model_score": torch.tensor(0.5), "monitor": "auc@10"}},
        "optimizer_states": [{"state": {i: {"step": 10, "exp_avg": torch.zeros_like(p)} for i, p in enumerate(params)},
                              "param_groups": [{"lr": 0.006, "betas": (0.9, 0.999), "params": [0, 1, 2]}]}],
        "lr_schedulers": [{"milestones": {3: 1, 6: 1}, "gamma": 0.5, "last_epoch": 29}],
        "hyper_parameters": {"config": cfg(LOFTR=cfg(RESOLUTION=(8, 2), COARSE=cfg(D_MODEL=256))),
                             "profiler": None, "pretrained_ckpt": None},
    }


# --f64-only: the float32 fixtures are computed (the float64 ones refer to them) but not written
WRITE_F32 = True


def save(d, name, t):
    if not WRITE_F32:
        return
    a = t.detach().cpu().numpy() if isinstance(t, torch.Tensor) else np.asarray(t)
    if a.dtype == np.float64:
        a = a.astype(np.float32)
    if a.dtype == np.bool_:
        a = a.astype(np.uint8)
    np.save(os.path.join(d, name + ".npy"), a)


def save_f64(d, name, t):
    """A float64 reference, stored as the float32 nearest to the float64 value (candle's
    `read_npy` reads both, float32 keeps the fixtures small; rounding adds <= 6e-8 relative)."""
    np.save(os.path.join(d, name + ".npy"), t.detach().cpu().numpy().astype(np.float32))


def capture(model, batch):
    """Forward pass; returns the output, the coarse transformer outputs and the coarse-matching data."""
    cap = {}
    h1 = model.loftr_coarse.register_forward_hook(lambda m, i, o: cap.__setitem__("coarse_tr", o))
    h2 = model.coarse_matching.register_forward_hook(lambda m, i, o: cap.__setitem__("cm_data", i[2]))
    with torch.no_grad():
        out = model(batch)
    h1.remove()
    h2.remove()
    return out, cap["coarse_tr"], cap["cm_data"]


def rel(a, b):
    """max |a - b| / max |b| (the parity test's measure)"""
    a, b = a.double(), b.double()
    return ((a - b).abs().max() / b.abs().max().clamp_min(1e-30)).item()


def run_f64(model, img0, img1, masks, out, tag, ref32, dump):
    """Same model and inputs in float64 (weights and the float32 images cast exactly). Stores the
    float64 coarse transformer outputs at the conf-row tokens (tr0) / every 29th token (tr1), the
    conf rows at every third conf-row index, and the float64 confidences of the float32 matches."""
    m64 = copy.deepcopy(model).double().eval()
    t0 = torch.from_numpy(img0).float()[None, None] / 255.0
    t1 = torch.from_numpy(img1).float()[None, None] / 255.0
    batch = {"image0": t0.double(), "image1": t1.double()}
    if masks is not None:
        batch["mask0"] = torch.from_numpy(masks[0])[None]
        batch["mask1"] = torch.from_numpy(masks[1])[None]
    o64, (c0, c1), d = capture(m64, batch)
    o32, (e0, e1), d32 = ref32
    conf64 = d["conf_matrix"][0]
    conf32 = d32["conf_matrix"][0]
    rows = torch.arange(0, conf64.shape[0], 29)
    rows3 = rows[::3]
    toks1 = torch.arange(0, c1.shape[1], 29)
    i32, j32 = d32["i_ids"], d32["j_ids"]
    same = torch.equal(d["i_ids"], i32) and torch.equal(d["j_ids"], j32)
    save_f64(out, f"coarse_tr0_f64{tag}", c0[0][rows])
    save_f64(out, f"coarse_tr1_f64{tag}", c1[0][toks1])
    save_f64(out, f"conf_rows_f64_idx{tag}", rows3.float())
    save_f64(out, f"conf_rows_f64{tag}", conf64[rows3])
    save_f64(out, f"mconf_f64{tag}", conf64[i32, j32])
    if dump:
        os.makedirs(dump, exist_ok=True)
        np.save(os.path.join(dump, f"conf64{tag}.npy"), conf64.numpy())
        np.save(os.path.join(dump, f"conf32{tag}.npy"), conf32.numpy())
        np.save(os.path.join(dump, f"coarse_tr0_64{tag}.npy"), c0[0].numpy())
        np.save(os.path.join(dump, f"coarse_tr1_64{tag}.npy"), c1[0].numpy())
    # kornia float32 against float64: the floor for any float32 implementation
    mc32 = o32["confidence"].double()
    mc64 = conf64[i32, j32]
    print(f"  float64 {tag or 'nomask'}: match sets {'identical' if same else 'DIFFER'} "
          f"({len(d['i_ids'])} vs {len(i32)})")
    print(f"  kornia f32 vs f64{tag}: coarse tr0 rel {rel(e0, c0):.3e}, tr1 rel {rel(e1, c1):.3e}, "
          f"conf all rows rel {rel(conf32, conf64):.3e}, conf rows rel {rel(conf32[rows], conf64[rows]):.3e}, "
          f"conf rows/3 rel {rel(conf32[rows3], conf64[rows3]):.3e}, mconf rel {rel(mc32, mc64):.3e}, "
          f"mconf per match {((mc32 - mc64).abs() / mc64.abs()).max().item():.3e}, "
          f"sim max |.| {(torch.einsum('lc,sc->ls', c0[0], c1[0]) / c0.shape[2] / 0.1).abs().max().item():.1f}")


def run(model, cfg, img0, img1, masks, out, tag, crop):
    """Run kornia step by step (same calls as LoFTR.forward) and store intermediates."""
    t0 = torch.from_numpy(img0).float()[None, None] / 255.0
    t1 = torch.from_numpy(img1).float()[None, None] / 255.0
    batch = {"image0": t0, "image1": t1}
    if masks is not None:
        batch["mask0"] = torch.from_numpy(masks[0])[None]
        batch["mask1"] = torch.from_numpy(masks[1])[None]
    with torch.no_grad():
        ref = model(batch)
        feat_c, feat_f = model.backbone(torch.cat([t0, t1], 0))
        if tag == "":
            save(out, "backbone_coarse", feat_c)
            y0, x0, s = crop
            save(out, "backbone_fine_crop", feat_f[:, :, y0 : y0 + s, x0 : x0 + s])
            save(out, "backbone_fine_stats", torch.stack([feat_f.sum(), feat_f.abs().sum(), feat_f.square().sum()]))
        # capture internal state with hooks on submodules
        cap = {}
        h1 = model.loftr_coarse.register_forward_hook(lambda m, i, o: cap.__setitem__("coarse_tr", o))
        h2 = model.loftr_fine.register_forward_hook(lambda m, i, o: cap.__setitem__("fine_tr", o))
        h3 = model.coarse_matching.register_forward_hook(lambda m, i, o: cap.__setitem__("cm_data", i[2]))
        out2 = model(batch)
        for h in (h1, h2, h3):
            h.remove()
    for k in ref:
        assert torch.equal(ref[k], out2[k])
    c0, c1 = cap["coarse_tr"]
    d = cap["cm_data"]
    save(out, f"coarse_tr0{tag}", c0[0])
    save(out, f"coarse_tr1{tag}", c1[0])
    conf = d["conf_matrix"][0]
    rows = torch.arange(0, conf.shape[0], 29)
    save(out, f"conf_rows_idx{tag}", rows.int())
    save(out, f"conf_rows{tag}", conf[rows])
    save(out, f"i_ids{tag}", d["i_ids"].int())
    save(out, f"j_ids{tag}", d["j_ids"].int())
    save(out, f"mconf{tag}", ref["confidence"])
    save(out, f"kpts0{tag}", ref["keypoints0"])
    save(out, f"kpts1{tag}", ref["keypoints1"])
    if "fine_tr" in cap:
        f0, f1 = cap["fine_tr"]
        save(out, f"fine_tr0{tag}", f0[:16])
        save(out, f"fine_tr1{tag}", f1[:16])
    print(f"{out} {tag or 'nomask'}: {len(ref['confidence'])} matches, conf max {conf.max().item():.4g}")
    return ref, (c0, c1), d


def to_json_cfg(cfg):
    c = copy.deepcopy(cfg)
    c["resolution"] = list(c["resolution"])
    return c


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--reduced", action="store_true")
    ap.add_argument("--f64", action="store_true", help="also float64 references")
    ap.add_argument("--f64-only", action="store_true", help="write only the float64 references")
    ap.add_argument("--out", default=RED_DIR, help="directory of the reduced fixtures")
    ap.add_argument("--full-out", default=FULL_DIR,
                    help="directory of the full-config fixtures (default $MVASSOC_LOFTR_FULL_FIXTURES, "
                         "else target/fixtures-loftr-full)")
    ap.add_argument("--f64-dump", default=None, help="also dump whole float64/float32 matrices here")
    a = ap.parse_args()
    global WRITE_F32
    WRITE_F32 = not a.f64_only
    a.f64 = a.f64 or a.f64_only
    if not (a.full or a.reduced):
        a.full = a.reduced = True
    torch.set_num_threads(2)

    # position encodings, both temp_bug_fix settings
    os.makedirs(a.out, exist_ok=True)
    for fix in (False, True):
        pe = PositionEncodingSine(64, max_shape=(30, 40), temp_bug_fix=fix).pe[0]
        save(a.out, f"pe64_fix{int(fix)}", pe)

    jobs = []
    if a.reduced:
        jobs.append(("reduced", a.out, 320, 240, 1e-7, (20, 30, 32), 4.0))
    if a.full:
        jobs.append(("full", a.full_out, 640, 480, 1e-7, (40, 60, 32), 8.0))
    for kind, out, w, h, thr, crop, sharpen in jobs:
        os.makedirs(out, exist_ok=True)
        cfg = reduced_cfg() if kind == "reduced" else copy.deepcopy(default_cfg)
        cfg["match_coarse"]["thr"] = thr
        img0, img1, hm = make_pair(w, h)
        model = build(cfg, 5, (img0, img1), sharpen)
        sd = {k: v.contiguous() for k, v in model.state_dict().items()}
        m0, m1 = overlap_masks(w, h, hm)
        if WRITE_F32:
            torch.save(sd, os.path.join(out, "loftr_random.pt"))
            # also a Lightning-style file with a `matcher.` prefix (checkpoint-loading test; not committed)
            if kind == "reduced":
                torch.save(lightning_like(sd), os.path.join(out, "loftr_random_lightning.ckpt"))
                torch.save(lightning_like(sd, True), os.path.join(out, "loftr_random_lightning_objects.ckpt"))
            with open(os.path.join(out, "config.json"), "w") as f:
                json.dump(to_json_cfg(cfg), f, indent=1)
            cv2.imwrite(os.path.join(out, "img0.png"), img0)
            cv2.imwrite(os.path.join(out, "img1.png"), img1)
            cv2.imwrite(os.path.join(out, "mask0.png"), m0.astype(np.uint8) * 255)
            cv2.imwrite(os.path.join(out, "mask1.png"), m1.astype(np.uint8) * 255)
        for masks, tag in ((None, ""), ((m0, m1), "_masked")):
            r32 = run(model, cfg, img0, img1, masks, out, tag, crop)
            if a.f64:
                dump = os.path.join(a.f64_dump, kind) if a.f64_dump else None
                run_f64(model, img0, img1, masks, out, tag, r32, dump)
        n = sum(v.numel() for v in sd.values())
        print(f"{kind}: {n} parameters, {os.path.getsize(os.path.join(out, 'loftr_random.pt')) / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
