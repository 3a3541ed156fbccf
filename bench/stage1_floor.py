#!/usr/bin/env python3
"""What error is left after Stage 1's initial depth, on a synth scene (docs/BENCHMARKS.md,
session 12): AbsRel of the init, of oracle fits to the whole ground truth (best affine map per
chart; affine + a smooth K x K cosine scale field), of that field fitted robustly to the
reference points alone (what `init_smooth` does), and the share of the error within 3 px of
depth edges. An analysis, not a method: the oracle rows use ground truth.

usage: stage1_floor.py SCENE ALIGN_DIR [K]     (ALIGN_DIR from `align --config init_smooth = 0`)
"""
import glob, os, sys
import numpy as np

sc, al = sys.argv[1], sys.argv[2]
K = int(sys.argv[3]) if len(sys.argv) > 3 else 4


def dilate(m, it):
    for _ in range(it):
        n = m.copy(); n[1:] |= m[:-1]; n[:-1] |= m[1:]; n[:, 1:] |= m[:, :-1]; n[:, :-1] |= m[:, 1:]; m = n
    return m


rows = {}
def add(k, v): rows.setdefault(k, []).append(v)
edge_share, edge_err, all_err = [], [], []
for f in sorted(glob.glob(f'{al}/init/*/*.npy')):
    cam, fr = f.split('/')[-2:]
    z0 = np.load(f).astype(float)
    gt = np.load(f'{sc}/gt/depth/{cam}/{fr}').astype(float)
    disp = np.load(f'{sc}/mono/{cam}/{fr}').astype(float)
    rp = f'{sc}/reference/{cam}/{fr}'
    ref = np.load(rp).astype(float) if os.path.exists(rp) else np.zeros_like(gt)
    g, m = gt > 0, ref > 0.01
    rel = lambda z: np.abs(z[g] - gt[g]) / gt[g]
    add('initial depth (align init/)', rel(z0))
    X = np.stack([np.ones(g.sum()), disp[g]], 1)
    p = np.linalg.lstsq(X, 1 / gt[g], rcond=None)[0]
    add('oracle: best affine map (all GT)', rel(1 / np.maximum(p[0] + p[1] * disp, 1e-9)))
    H, W = gt.shape
    v, u = np.mgrid[0:H, 0:W]; u = (u + 0.5) / W; v = (v + 0.5) / H
    B = np.stack([np.cos(np.pi * i * u) * np.cos(np.pi * j * v) for i in range(K) for j in range(K)], -1)
    c = np.linalg.lstsq(B[g], np.log(gt[g] / z0[g]), rcond=None)[0]
    add(f'oracle: init x smooth {K}x{K} field (all GT)', rel(z0 * np.exp(B @ c)))
    if m.sum() >= max(10, K * K):
        A, y = B[m], np.log(ref[m] / z0[m])
        pen = np.diag([0.0] + [1.0 + i * i + j * j for i in range(K) for j in range(K)][1:])
        c = np.linalg.solve(A.T @ A + pen * len(y) / 100, A.T @ y)
        add('field from the reference, ridge LS (no robust weights)', rel(z0 * np.exp(B @ c)))
        w = np.ones(len(y))
        for _ in range(15):
            Aw = A * w[:, None]
            c = np.linalg.solve(Aw.T @ A + pen * w.sum() / 100, Aw.T @ y)
            w = 1 / (1 + ((A @ c - y) / 0.03) ** 2)
        add('field from the reference, Cauchy + ridge', rel(z0 * np.exp(B @ c)))
    lg = np.log(np.maximum(gt, 1e-6))
    e = dilate((np.abs(np.diff(lg, axis=1, prepend=lg[:, :1])) > 0.05) | (np.abs(np.diff(lg, axis=0, prepend=lg[:1])) > 0.05), 3)
    ar = np.abs(z0 - gt) / np.maximum(gt, 1e-6)
    edge_share.append((g & e).sum() / g.sum()); edge_err.append(ar[g & e]); all_err.append(ar[g])
for k, l in rows.items():
    print(f'{k:45s} AbsRel {np.mean(np.concatenate(l)):.4f}')
E_, T = np.concatenate(edge_err), np.concatenate(all_err)
print(f'edge band (3 px): {np.mean(edge_share):.1%} of pixels, {E_.sum() / T.sum():.1%} of the error, AbsRel {E_.mean():.4f} there, {(T.sum() - E_.sum()) / (len(T) - len(E_)):.4f} elsewhere')
