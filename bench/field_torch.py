"""PyTorch CPU peer of `unifusion bench field`: the same Stage 1 field training step.

One step = multi-resolution 2-D grid lookup (4 levels, 8 channels, bilinear, border padding,
align_corners=False) + 60-bin 1-D depth grid (summed) + 32-64-64-64-1 ReLU MLP whose two
64x64 layers carry a rank-8 ResField residual (W_t = W + sum_r c_t[r] M[r]) + MSE loss +
backward + Adam (eps 1e-15). Points are split over 2 frames. Prints one line per size with
ms_per_step= (median over 10 steps after 2 warm-up steps).

    python3 bench/field_torch.py            # torch.set_num_threads(2)
"""
import sys
import time

import torch
import torch.nn.functional as F

torch.set_num_threads(2)
torch.manual_seed(0)

W, H = 160, 120
sizes = [(int(s * W), int(s * H)) for s in (0.05, 0.1, 0.2, 0.4)]
frames, rank = 2, 8


class Field(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.grids = torch.nn.ParameterList(
            [torch.nn.Parameter(torch.empty(1, 8, h, w).uniform_(-1e-4, 1e-4)) for (w, h) in sizes]
        )
        self.zgrid = torch.nn.Parameter(torch.empty(60, 32).uniform_(-1e-4, 1e-4))
        dims = [32, 64, 64, 64, 1]
        self.w = torch.nn.ParameterList()
        self.b = torch.nn.ParameterList()
        for i, o in zip(dims[:-1], dims[1:]):
            wt = torch.empty(o, i)
            torch.nn.init.xavier_normal_(wt, gain=2 ** 0.5)
            self.w.append(torch.nn.Parameter(wt))
            self.b.append(torch.nn.Parameter(torch.zeros(o)))
        self.res_layers = [1, 2]
        self.c = torch.nn.ParameterList([torch.nn.Parameter(0.01 * torch.randn(frames, rank)) for _ in self.res_layers])
        self.m = torch.nn.ParameterList([torch.nn.Parameter(0.01 * torch.randn(rank, 64 * 64)) for _ in self.res_layers])

    def encode(self, uv, u):
        g = (uv * 2 - 1).view(1, -1, 1, 2)
        feats = [F.grid_sample(p, g, mode="bilinear", padding_mode="border", align_corners=False).view(8, -1).t() for p in self.grids]
        x = u.clamp(0, 1) * 59
        i0 = x.floor().clamp(max=58).long()
        f = (x - i0).unsqueeze(1)
        z = self.zgrid[i0] * (1 - f) + self.zgrid[i0 + 1] * f
        return torch.cat(feats, 1) + z

    def mlp(self, x, frame):
        for l in range(4):
            w = self.w[l]
            if l in self.res_layers:
                k = self.res_layers.index(l)
                w = w + (self.c[k][frame] @ self.m[k]).view(64, 64)
            x = F.linear(x, w, self.b[l])
            if l < 3:
                x = torch.relu(x)
        return x


def bench(n, steps=10):
    f = Field()
    opt = torch.optim.Adam(f.parameters(), lr=1e-3, eps=1e-15)
    uv, u, target = torch.rand(n, 2), torch.rand(n), torch.rand(n, 1) - 0.5
    per = n // frames
    times = []
    for it in range(steps + 2):
        t0 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        feat = f.encode(uv, u)
        out = torch.cat([f.mlp(feat[k * per:(k + 1) * per], k) for k in range(frames)])
        loss = ((out - target) ** 2).mean()
        loss.backward()
        opt.step()
        if it >= 2:
            times.append(time.perf_counter() - t0)
    # Median step: robust to other jobs on a shared machine (the Rust side does the same).
    return 1e3 * sorted(times)[len(times) // 2]


if __name__ == "__main__":
    sizes_n = [int(a) for a in sys.argv[1:]] or [65536, 262144]
    print(f"torch {torch.__version__} threads={torch.get_num_threads()}")
    for n in sizes_n:
        print(f"torch field points={n} frames={frames} ms_per_step={bench(n):.2f}")
