// q = [n, fi, fo, relu]; out[p, o] = (relu)(sum_i x[p, i] wt[o, i] + b[o]).
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> wt: array<f32>;
@group(0) @binding(3) var<storage, read> b: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x + gid.y * 65535u * 64u;
    let fi = q[1];
    let fo = q[2];
    if k >= q[0] * fo {
        return;
    }
    let p = k / fo;
    let o = k % fo;
    var a = b[o];
    for (var i = 0u; i < fi; i++) {
        a += x[p * fi + i] * wt[o * fi + i];
    }
    if q[3] != 0u {
        a = max(a, 0.0);
    }
    out[k] = a;
}
