"""Checks `unifusion eval --a --b` against scikit-image on generated test images.

PSNR: skimage.metrics.peak_signal_noise_ratio(data_range=1).
SSIM: skimage.metrics.structural_similarity(gaussian_weights=True, sigma=1.5,
      use_sample_covariance=False, data_range=1, channel_axis=2).
Prints the largest absolute differences; exits 1 when either exceeds 1e-4.

    pip install scikit-image && python3 bench/check_metrics.py [target/release/unifusion]
"""
import os
import subprocess
import sys
import tempfile

import numpy as np
from PIL import Image
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

exe = sys.argv[1] if len(sys.argv) > 1 else "target/release/unifusion"
rng = np.random.default_rng(0)
worst_p = worst_s = 0.0
with tempfile.TemporaryDirectory() as d:
    for k in range(6):
        h, w = rng.integers(24, 90, size=2)
        base = rng.random((h, w, 3))
        # Smooth structure plus noise, then a distorted copy (blur-free shift, noise, gain).
        yy, xx = np.mgrid[0:h, 0:w]
        a = 0.5 + 0.3 * (np.sin(xx / (3 + k)) * np.cos(yy / (4 + k)))[..., None] + 0.2 * base
        b = np.clip(a * (0.9 + 0.02 * k) + 0.05 * rng.standard_normal(a.shape), 0, 1)
        a8 = (np.clip(a, 0, 1) * 255).round().astype(np.uint8)
        b8 = (b * 255).round().astype(np.uint8)
        pa, pb = os.path.join(d, f"a{k}.png"), os.path.join(d, f"b{k}.png")
        Image.fromarray(a8).save(pa)
        Image.fromarray(b8).save(pb)
        x, y = a8.astype(np.float64) / 255, b8.astype(np.float64) / 255
        ref_p = peak_signal_noise_ratio(x, y, data_range=1)
        ref_s = structural_similarity(x, y, gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=1, channel_axis=2)
        out = subprocess.run([exe, "eval", "--a", pa, "--b", pb], capture_output=True, text=True, check=True).stdout
        vals = dict(t.split("=") for t in out.split())
        dp, ds = abs(float(vals["psnr"]) - ref_p), abs(float(vals["ssim"]) - ref_s)
        worst_p, worst_s = max(worst_p, dp), max(worst_s, ds)
        print(f"{w}x{h}: psnr {float(vals['psnr']):.6f} vs {ref_p:.6f}  ssim {float(vals['ssim']):.6f} vs {ref_s:.6f}")
print(f"max |dPSNR| = {worst_p:.2e}, max |dSSIM| = {worst_s:.2e}")
sys.exit(0 if worst_p < 1e-4 and worst_s < 1e-4 else 1)
