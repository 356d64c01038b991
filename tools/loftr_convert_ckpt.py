#!/usr/bin/env python3
"""Rewrite a LoFTR checkpoint as a plain state dict that the Rust loader reads.

candle's pickle reader handles plain dicts, lists, tuples and tensors; a Lightning checkpoint
whose other entries pickle custom objects (e.g. a yacs CfgNode in `hyper_parameters`) makes it
fail. This keeps only `state_dict` (keys with the `matcher.` prefix stripped):

  python tools/loftr_convert_ckpt.py outdoor_ds.ckpt outdoor_ds_state_dict.pt
"""
import sys

import torch


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    ck = torch.load(sys.argv[1], map_location="cpu", weights_only=False)
    sd = ck.get("state_dict", ck) if isinstance(ck, dict) else ck
    sd = {(k[len("matcher."):] if k.startswith("matcher.") else k): v.contiguous() for k, v in sd.items()}
    torch.save(sd, sys.argv[2])
    print(f"{len(sd)} tensors -> {sys.argv[2]}")


if __name__ == "__main__":
    main()
