// The photometric loss's gradient with respect to the render's colour, (1 - lambda) sign(d) /
// 3N - lambda / 3 (dSSIM/dx) with dSSIM/dx = G^T[dmx] + 2 x G^T[dexx] + y G^T[dexy]
// (`loss::photometric_into`; sign(0) = +1 as f64::signum), written over dmaps' colour part;
// |d| summed into word 0 of loss slot params[2]. params: width, height, slot, lambda (bits).

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> render: array<f32>;
@group(0) @binding(2) var<storage, read> target_rgb: array<f32>;
@group(0) @binding(3) var<storage, read> adj: array<f32>;
@group(0) @binding(4) var<storage, read_write> dmaps: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let i = gid.x + gid.y * nw.x * 64u;
    let n = params[0] * params[1];
    let lambda = bitcast<f32>(params[3]);
    let n3 = 3.0 * f32(n);
    var l1 = 0.0;
    if i < n {
        for (var c = 0u; c < 3u; c++) {
            let x = render[3u * i + c];
            let y = target_rgb[3u * i + c];
            let d = x - y;
            l1 += abs(d);
            let o = 3u * c * n + i;
            let ds = adj[o] + 2.0 * x * adj[o + n] + y * adj[o + 2u * n];
            dmaps[3u * i + c] = (1.0 - lambda) * select(1.0, -1.0, d < 0.0) / n3 - lambda * ds / 3.0;
        }
    }
    slots_sum(li, l1, 4u * params[2]);
}
