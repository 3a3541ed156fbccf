// q = [n, fi, fo, masked]; dx[p, i] = sum_o d[p, o] wt[o, i], zero where the layer's input
// (the previous layer's ReLU output) was not positive when `masked`.
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> d: array<f32>;
@group(0) @binding(2) var<storage, read> wt: array<f32>;
@group(0) @binding(3) var<storage, read> act: array<f32>;
@group(0) @binding(4) var<storage, read_write> dx: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x + gid.y * 65535u * 64u;
    let fi = q[1];
    let fo = q[2];
    if k >= q[0] * fi {
        return;
    }
    let p = k / fi;
    let i = k % fi;
    var a = 0.0;
    if q[3] == 0u || act[k] > 0.0 {
        for (var o = 0u; o < fo; o++) {
            a += d[p * fo + o] * wt[o * fi + i];
        }
    }
    dx[k] = a;
}
