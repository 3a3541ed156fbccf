#!/usr/bin/env python3
"""Convert an official Depth Anything V2 checkpoint (.pth) to safetensors for
`unifusion prepare --depth-model`. The tensor names are kept (pretrained.*, depth_head.*).

    pip install torch safetensors
    python tools/convert_dav2.py depth_anything_v2_vits.pth depth_anything_v2_vits.safetensors

Checkpoints: https://huggingface.co/depth-anything/Depth-Anything-V2-Small (vits),
-Base (vitb), -Large (vitl); the files are depth_anything_v2_vit{s,b,l}.pth.
"""
import sys

import torch
from safetensors.torch import save_file

src, dst = sys.argv[1], sys.argv[2]
sd = torch.load(src, map_location="cpu", weights_only=True)
if "model" in sd and isinstance(sd["model"], dict):
    sd = sd["model"]
tensors = {k: v.float().contiguous() for k, v in sd.items() if isinstance(v, torch.Tensor)}
missing = [k for k in ("pretrained.cls_token", "depth_head.scratch.output_conv1.weight") if k not in tensors]
if missing:
    sys.exit(f"{src}: not a Depth Anything V2 checkpoint (no {missing[0]})")
save_file(tensors, dst)
print(f"wrote {dst}: {len(tensors)} tensors")
