// ResField effective weights (`Mlp::effective_weights`, paper eq. 5):
// q = [size, rank, frame]; bindings: w, c, m, wt. wt = w + sum_r c[frame, r] m[r].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> ew: array<f32>;
@group(0) @binding(2) var<storage, read> ec: array<f32>;
@group(0) @binding(3) var<storage, read> em: array<f32>;
@group(0) @binding(4) var<storage, read_write> ewt: array<f32>;

@compute @workgroup_size(64)
fn effective(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = gid.x + gid.y * 65535u * 64u;
    let sz = q[0];
    if j >= sz {
        return;
    }
    var a = ew[j];
    for (var r = 0u; r < q[1]; r++) {
        a += ec[q[2] * q[1] + r] * em[r * sz + j];
    }
    ewt[j] = a;
}
