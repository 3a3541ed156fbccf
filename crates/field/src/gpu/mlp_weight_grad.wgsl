// q = [n, fi, fo]; one invocation per weight (o, i) and per bias (i = fi):
// dwt[o, i] = sum_p d[p, o] x[p, i] (this call's, written), gw += dwt, gb[o] += sum_p d[p, o].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> d: array<f32>;
@group(0) @binding(2) var<storage, read> x: array<f32>;
@group(0) @binding(3) var<storage, read_write> dwt: array<f32>;
@group(0) @binding(4) var<storage, read_write> gw: array<f32>;
@group(0) @binding(5) var<storage, read_write> gb: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x + gid.y * 65535u * 64u;
    let n = q[0];
    let fi = q[1];
    let fo = q[2];
    if k >= fo * (fi + 1u) {
        return;
    }
    let o = k / (fi + 1u);
    let i = k % (fi + 1u);
    var a = 0.0;
    if i == fi {
        for (var p = 0u; p < n; p++) {
            a += d[p * fo + o];
        }
        gb[o] += a;
        return;
    }
    for (var p = 0u; p < n; p++) {
        a += d[p * fo + o] * x[p * fi + i];
    }
    dwt[o * fi + i] = a;
    gw[o * fi + i] += a;
}
