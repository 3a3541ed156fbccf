#!/usr/bin/env python3
"""Reference outputs for the Rust Depth Anything V2 port (crates/prior, feature `dav2`).

The reference is Hugging Face transformers 4.44.2's DepthAnythingForDepthEstimation, a port of the
official Depth-Anything-V2 code whose DINOv2 position-embedding interpolation (bicubic, scale
factor with the +0.1 offset) is the official one; later transformers releases changed it. The
weights are re-keyed to the official checkpoint names (`pretrained.*`, `depth_head.*`), which is
what users convert from the released .pth files. Pre-processing follows the official
`infer_image`: cv2 INTER_CUBIC resize to a multiple of 14 with the shorter side >= input_size
(lower bound, numpy round-half-even), ImageNet mean/std, and the output resized back with
bilinear align_corners=True.

    pip install torch "transformers==4.44.2" opencv-python-headless safetensors
    python tools/dav2_fixture.py crates/prior/tests/fixtures/dav2_tiny

Writes a tiny random model (embed 32, 4 blocks, 2 heads; 4x4 position grid so that the test
inputs exercise the interpolation), inputs and expected outputs as .npy / .png.
"""
import math
import sys
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import save_file
from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config

EMBED, DEPTH, HEADS, FEATURES = 32, 4, 2, 16
OUT_CHANNELS = [8, 16, 24, 32]
LAYERS = [0, 1, 2, 3]  # official `intermediate_layer_idx` analogue for the tiny model
MEAN = np.array([0.485, 0.456, 0.406])
STD = np.array([0.229, 0.224, 0.225])


def build():
    torch.manual_seed(0)
    bb = Dinov2Config(image_size=56, patch_size=14, hidden_size=EMBED, num_hidden_layers=DEPTH,
                      num_attention_heads=HEADS, mlp_ratio=4, layer_norm_eps=1e-6,
                      out_indices=[i + 1 for i in LAYERS], reshape_hidden_states=False,
                      apply_layernorm=True)
    cfg = DepthAnythingConfig(backbone_config=bb, fusion_hidden_size=FEATURES,
                              neck_hidden_sizes=OUT_CHANNELS, reassemble_hidden_size=EMBED,
                              head_hidden_size=32, patch_size=14)
    m = DepthAnythingForDepthEstimation(cfg).eval()
    # Random weights of a realistic spread (the default init leaves LayerScale at 1, biases at 0
    # and position embeddings tiny, which would hide mistakes in those paths).
    with torch.no_grad():
        for name, p in m.named_parameters():
            if "norm" in name and name.endswith("weight"):
                p.copy_(1.0 + 0.2 * torch.randn_like(p))
            elif "lambda1" in name:
                p.copy_(0.5 + 0.5 * torch.rand_like(p))
            elif p.dim() >= 2:
                fan_in = p[0].numel() if p.dim() > 1 else 1
                p.copy_(torch.randn_like(p) / math.sqrt(max(fan_in, 1)))
            else:
                p.copy_(0.1 * torch.randn_like(p))
        # The last conv feeds a ReLU: a positive bias keeps most of the output alive.
        m.head.conv3.bias.fill_(0.5)
    return m


def official_state_dict(m):
    """Hugging Face names -> official Depth-Anything-V2 checkpoint names."""
    sd = {k: v.detach().clone().contiguous() for k, v in m.state_dict().items()}
    out = {}
    e = "backbone.embeddings."
    out["pretrained.cls_token"] = sd.pop(e + "cls_token")
    out["pretrained.mask_token"] = sd.pop(e + "mask_token")
    out["pretrained.pos_embed"] = sd.pop(e + "position_embeddings")
    for t in ("weight", "bias"):
        out[f"pretrained.patch_embed.proj.{t}"] = sd.pop(e + f"patch_embeddings.projection.{t}")
        out[f"pretrained.norm.{t}"] = sd.pop(f"backbone.layernorm.{t}")
    for i in range(DEPTH):
        h, o = f"backbone.encoder.layer.{i}.", f"pretrained.blocks.{i}."
        for t in ("weight", "bias"):
            out[o + f"attn.qkv.{t}"] = torch.cat(
                [sd.pop(h + f"attention.attention.{n}.{t}") for n in ("query", "key", "value")])
            out[o + f"attn.proj.{t}"] = sd.pop(h + f"attention.output.dense.{t}")
            for n in ("norm1", "norm2", "mlp.fc1", "mlp.fc2"):
                out[o + f"{n}.{t}"] = sd.pop(h + f"{n}.{t}")
        out[o + "ls1.gamma"] = sd.pop(h + "layer_scale1.lambda1")
        out[o + "ls2.gamma"] = sd.pop(h + "layer_scale2.lambda1")
    d = "depth_head."
    for i in range(4):
        r = f"neck.reassemble_stage.layers.{i}."
        for t in ("weight", "bias"):
            out[d + f"projects.{i}.{t}"] = sd.pop(r + f"projection.{t}")
            if i != 2:
                out[d + f"resize_layers.{i}.{t}"] = sd.pop(r + f"resize.{t}")
        out[d + f"scratch.layer{i + 1}_rn.weight"] = sd.pop(f"neck.convs.{i}.weight")
        # Hugging Face's fusion layer 0 is the deepest: official refinenet4.
        f, o = f"neck.fusion_stage.layers.{i}.", d + f"scratch.refinenet{4 - i}."
        for t in ("weight", "bias"):
            out[o + f"out_conv.{t}"] = sd.pop(f + f"projection.{t}")
            for a, b in (("residual_layer1", "resConfUnit1"), ("residual_layer2", "resConfUnit2")):
                for c in (1, 2):
                    out[o + f"{b}.conv{c}.{t}"] = sd.pop(f + f"{a}.convolution{c}.{t}")
    for t in ("weight", "bias"):
        out[d + f"scratch.output_conv1.{t}"] = sd.pop(f"head.conv1.{t}")
        out[d + f"scratch.output_conv2.0.{t}"] = sd.pop(f"head.conv2.{t}")
        out[d + f"scratch.output_conv2.2.{t}"] = sd.pop(f"head.conv3.{t}")
    assert not sd, f"unmapped: {list(sd)}"
    return out


def get_size(w, h, size, multiple=14):
    """The official Resize(keep_aspect_ratio, lower_bound, ensure_multiple_of) size rule."""
    sh, sw = size / h, size / w
    if sw > sh:
        sh = sw
    else:
        sw = sh

    def constrain(x, min_val):
        y = int(np.round(x / multiple) * multiple)
        if y < min_val:
            y = int(np.ceil(x / multiple) * multiple)
        return y

    return constrain(sw * w, size), constrain(sh * h, size)


def main(out_dir):
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    m = build()
    meta = {"num_heads": str(HEADS), "layers": ",".join(map(str, LAYERS)), "patch_size": "14"}
    save_file(official_state_dict(m), str(out / "model.safetensors"), metadata=meta)

    def forward(x):
        with torch.no_grad():
            return m(pixel_values=x).predicted_depth[0].numpy().astype(np.float32)

    rng = np.random.default_rng(0)
    # Square input at the native 4x4 patch grid, then a 5x7 grid (position interpolation).
    for name, (h, w) in (("square", (56, 56)), ("wide", (70, 98))):
        x = rng.standard_normal((1, 3, h, w)).astype(np.float32)
        np.save(out / f"{name}_input.npy", x)
        np.save(out / f"{name}_expected.npy", forward(torch.from_numpy(x)))

    # Whole official `infer_image` path on a small uint8 image (input_size 28 -> 28x42 network
    # input: a 2x3 patch grid, so the position embeddings are interpolated down).
    yy, xx = np.mgrid[0:37, 0:53]
    img = np.stack([(xx * 4.7 + 20 * np.sin(yy / 3.0)) % 256, (yy * 6.1 + xx * 1.3) % 256,
                    128 + 100 * np.cos((xx + yy) / 5.0)], -1)
    img = np.clip(img + rng.integers(-20, 20, img.shape), 0, 255).astype(np.uint8)
    cv2.imwrite(str(out / "image.png"), img[:, :, ::-1])  # cv2 writes BGR
    size = 28
    nw, nh = get_size(img.shape[1], img.shape[0], size)
    x = cv2.resize(img / 255.0, (nw, nh), interpolation=cv2.INTER_CUBIC)
    x = ((x - MEAN) / STD).transpose(2, 0, 1)
    x = np.ascontiguousarray(x).astype(np.float32)[None]
    np.save(out / "image_preprocessed.npy", x)
    d = torch.from_numpy(forward(torch.from_numpy(x)))[None, None]
    d = F.interpolate(d, img.shape[:2], mode="bilinear", align_corners=True)[0, 0]
    np.save(out / "image_expected.npy", d.numpy().astype(np.float32))
    print(f"wrote {out}: network input {nh}x{nw}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "crates/prior/tests/fixtures/dav2_tiny")
