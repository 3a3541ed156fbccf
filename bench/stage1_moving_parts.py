#!/usr/bin/env python3
"""Stage 1's error on the moving parts of a synth scene, and what its reference holds there
(docs/BENCHMARKS.md, session 30). Splits each training view's pixels by the ground-truth
dynamic mask (gt/mask) and by covisibility (as stage1_single_view.py and metrics.json do),
and prints per part: its share of the pixels, the init's and the aligned depth's AbsRel, the
part's share of the aligned error, how many pixels carry a reference depth, and how many of
those lie within 5 % of ground truth (and on which side the others are).

usage: stage1_moving_parts.py SCENE ALIGN_DIR INIT_DIR
       stage1_moving_parts.py --clean moving|wrong|fix-moving|dense-moving SCENE OUT_SCENE
  --clean writes an oracle copy of SCENE (links to everything but reference/) whose training
  views' reference depth is removed on the moving parts (`moving`) or wherever it is more
  than 5 % off ground truth (`wrong`): what Stage 1 would do with a perfectly filtered
  reference. `fix-moving` instead sets the reference pixels on the moving parts to the true
  depth (the same pixels, every one correct); `dense-moving` sets the true depth at every
  third pixel of the moving parts in x and y (confidence 1). Ground truth picks or sets the
  pixels: an oracle, not a method.
"""
import os, shutil, sys
import numpy as np
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from stage1_single_view import covisible, train_views  # noqa: E402


def moving(scene, cam, f):
    m = np.array(Image.open(f"{scene}/gt/mask/{cam}/{f[:-4]}.png")) > 0
    return m if m.ndim == 2 else m[..., 0]


def report(scene, run, init):
    cams, frames = train_views(scene)
    parts = ['moving, covisible', 'moving, single-view', 'static, covisible', 'static, single-view']
    S = {p: dict(px=0, e0=0.0, e=0.0, ref=0, good=0, far=0) for p in parts}
    for f in frames:
        G = {c['name']: np.load(f"{scene}/gt/depth/{c['name']}/{f}").astype(float) for c in cams}
        for c in cams:
            n = c['name']; g = G[n]; v = g > 0; co = covisible(G, c, cams); dm = moving(scene, n, f)
            rel = lambda d: np.abs(d - g) / np.where(v, g, 1)
            e0 = rel(np.load(f'{init}/depth/{n}/{f}').astype(float)); e = rel(np.load(f'{run}/depth/{n}/{f}').astype(float))
            ref = np.load(f'{scene}/reference/{n}/{f}').astype(float)
            eref = (ref - g) / np.where(v, g, 1)
            for p, m in zip(parts, [v & dm & co, v & dm & ~co, v & ~dm & co, v & ~dm & ~co]):
                s = S[p]; r = m & (ref > 0)
                s['px'] += m.sum(); s['e0'] += e0[m].sum(); s['e'] += e[m].sum()
                s['ref'] += r.sum(); s['good'] += (np.abs(eref[r]) < 0.05).sum(); s['far'] += (eref[r] > 0.05).sum()
    px = sum(s['px'] for s in S.values()); err = sum(s['e'] for s in S.values())
    print(f"{os.path.basename(os.path.dirname(os.path.abspath(scene)))}: aligned AbsRel {err / px:.4f}")
    print('| part | pixels | init AbsRel | aligned | x init | share of the error | reference per 1,000 px | within 5 % | too far |')
    print('|---|---|---|---|---|---|---|---|---|')
    for p, s in S.items():
        k = max(s['px'], 1); r = max(s['ref'], 1)
        print(f"| {p} | {s['px'] / px:.3f} | {s['e0'] / k:.4f} | {s['e'] / k:.4f} | {s['e'] / max(s['e0'], 1e-12):.2f} | "
              f"{s['e'] / err:.2f} | {1000 * s['ref'] / k:.1f} | {s['good'] / r:.2f} | {s['far'] / r:.2f} |")


def clean(mode, src, dst):
    if mode not in ('moving', 'wrong', 'fix-moving', 'dense-moving'):
        sys.exit(f'unknown --clean mode {mode!r} (moving, wrong, fix-moving, dense-moving)')
    if os.path.exists(dst):
        sys.exit(f'{dst}: exists; --clean writes a new scene folder and never overwrites one')
    os.makedirs(dst)
    for e in os.listdir(src):
        if e != 'reference' and not os.path.exists(f'{dst}/{e}'):
            os.symlink(os.path.abspath(f'{src}/{e}'), f'{dst}/{e}')
    shutil.copytree(f'{src}/reference', f'{dst}/reference', dirs_exist_ok=True)
    cams, frames = train_views(src)
    changed = kept = 0
    for c in cams:
        n = c['name']
        for f in frames:
            r = np.load(f'{src}/reference/{n}/{f}'); cf = np.load(f'{src}/reference/{n}/{f[:-4]}.conf.npy')
            g = np.load(f'{src}/gt/depth/{n}/{f}')
            if mode == 'wrong':
                pick = (r > 0) & (np.abs(r - g) > 0.05 * np.maximum(g, 1e-9))
            elif mode == 'dense-moving':
                grid = np.zeros_like(r, bool); grid[::3, ::3] = True
                pick = moving(src, n, f) & grid & (g > 0)
            else:
                pick = moving(src, n, f) & (r > 0)
            changed += pick.sum(); kept += ((r > 0) & ~pick).sum()
            if mode.endswith('-moving'):
                r[pick] = g[pick]
                if mode == 'dense-moving':
                    cf[pick] = 1.0
            else:
                r[pick] = 0; cf[pick] = 0
            np.save(f'{dst}/reference/{n}/{f}', r); np.save(f'{dst}/reference/{n}/{f[:-4]}.conf.npy', cf)
    print(f"{dst}: {kept} reference pixels kept, {changed} {'set to the truth' if mode.endswith('-moving') else 'dropped'}")


if __name__ == '__main__':
    if len(sys.argv) < 4 or (sys.argv[1] == '--clean' and len(sys.argv) < 5):
        sys.exit(__doc__)
    if sys.argv[1] == '--clean':
        clean(*sys.argv[2:5])
    else:
        report(*sys.argv[1:4])
