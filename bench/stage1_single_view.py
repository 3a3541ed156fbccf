#!/usr/bin/env python3
"""Where a sparse-reference Stage 1 can and cannot reach, on a synth scene (docs/BENCHMARKS.md,
session 29). Splits each training view's pixels as metrics.json does (covisible: ground truth
shows the pixel to another training camera within 1 %; single-view: no other camera sees it)
and prints, besides the aligned depth's AbsRel on each part, two oracle fits of the prior
(ground truth used, an analysis, not a method):

- transfer: per chart, the best affine map of the prior's disparity fitted to ground truth on
  the covisible pixels only, applied to the single-view pixels. No method that learns a chart's
  map where a second camera looks can beat it there with a chart-wide affine map.
- own: the best affine map fitted on the single-view pixels themselves.

and `reach`: the all-pixel AbsRel with every covisible pixel exact and the single-view pixels
at the better of the aligned depth and `transfer`, as a ratio to the affine init (the issue's
bar is <= 0.6x).

usage: stage1_single_view.py SCENE ALIGN_DIR INIT_DIR   (INIT_DIR: `align --iters 1` with
       init_smooth = 0, the paper's affine init, e.g. bench quality --suite's paper-affine-init)
"""
import json, os, sys
import numpy as np


def train_views(scene):
    """The scene's training cameras and its frame files."""
    sj = json.load(open(f'{scene}/scene.json'))
    cams = [c for c in sj['cameras'] if c['split'] == 'train']
    return cams, sorted(os.listdir(f"{scene}/gt/depth/{cams[0]['name']}"))


def K(c):
    return np.array([[c['fx'], 0, c['cx']], [0, c['fy'], c['cy']], [0, 0, 1.0]])


def covisible(G, c, cams):
    """uf_metrics::depth::covisible against every other training camera, or-ed."""
    g = G[c['name']]; h, w = g.shape; ys, xs = np.mgrid[0:h, 0:w]
    pix = np.stack([xs + 0.5, ys + 0.5, np.ones_like(xs)], -1).reshape(-1, 3).astype(float)
    M = np.array(c['camera_to_world'])
    Pw = ((pix @ np.linalg.inv(K(c)).T) * g.reshape(-1, 1)) @ M[:3, :3].T + M[:3, 3]
    seen = np.zeros(h * w, bool)
    for o in cams:
        if o is c:
            continue
        Mo = np.array(o['camera_to_world']); Pc = (Pw - Mo[:3, 3]) @ Mo[:3, :3]; z = Pc[:, 2]
        uv = Pc @ K(o).T; x = uv[:, 0] / np.maximum(z, 1e-9) - 0.5; y = uv[:, 1] / np.maximum(z, 1e-9) - 0.5
        ok = (z > 0) & (x >= 0) & (y >= 0) & (x <= w - 1) & (y <= h - 1)
        xi = np.clip(np.floor(x + 0.5), 0, w - 1).astype(int); yi = np.clip(np.floor(y + 0.5), 0, h - 1).astype(int)
        go = G[o['name']][yi, xi]
        seen |= ok & (go > 0) & (np.abs(go - z) < 0.01 * z)
    return seen.reshape(h, w) & (g > 0)


def affine(p, g, m):
    """Least squares of 1 / g on the prior's disparity p over mask m; the mapped depth."""
    a = np.linalg.lstsq(np.vstack([p[m], np.ones(m.sum())]).T, 1 / g[m], rcond=None)[0]
    return 1 / np.maximum(a[0] * p + a[1], 1e-6)


def main(scene, run, init):
    cams, frames = train_views(scene)
    S = {}

    def add(k, e, m):
        s = S.setdefault(k, [0, 0.0]); s[0] += m.sum(); s[1] += e[m].sum()

    for f in frames:
        G = {c['name']: np.load(f"{scene}/gt/depth/{c['name']}/{f}").astype(float) for c in cams}
        for c in cams:
            n = c['name']; g = G[n]; v = g > 0; co = covisible(G, c, cams); sv = v & ~co
            rel = lambda d: np.abs(d - g) / np.where(v, g, 1)
            p = np.load(f'{scene}/mono/{n}/{f}').astype(float)
            d = np.load(f'{run}/depth/{n}/{f}').astype(float)
            add('init', rel(np.load(f'{init}/depth/{n}/{f}').astype(float)), v)
            add('aligned', rel(d), v); add('aligned_cov', rel(d), co); add('aligned_sv', rel(d), sv)
            if co.sum() >= 20 and sv.sum() > 0:
                t = rel(affine(p, g, co)); add('transfer_sv', t, sv)
                add('reach_sv', t if t[sv].sum() < rel(d)[sv].sum() else rel(d), sv)
            else:
                add('transfer_sv', rel(d), sv); add('reach_sv', rel(d), sv)
            if sv.sum() >= 20:
                add('own_sv', rel(affine(p, g, sv)), sv)

    m = lambda k: S[k][1] / max(S[k][0], 1)
    share = S['aligned_cov'][0] / S['aligned'][0]
    reach = S['reach_sv'][1] / S['aligned'][0]
    print(f"{os.path.basename(os.path.dirname(os.path.abspath(scene)))}: init {m('init'):.4f} aligned {m('aligned'):.4f} "
          f"({m('aligned') / m('init'):.2f}x) covisible share {share:.2f} | covisible aligned {m('aligned_cov'):.4f} | "
          f"single-view aligned {m('aligned_sv'):.4f} transfer {m('transfer_sv'):.4f} own {m('own_sv'):.4f} | "
          f"reach {reach:.4f} ({reach / m('init'):.2f}x)")


if __name__ == '__main__':
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    main(*sys.argv[1:4])
