// q = [size, rank, frame]; the ResField chain rule of one call's dwt (`Mlp::backward`):
// gm[r, j] += c[frame, r] dwt[j] (invocations j < size) and gc[frame, r] += <m[r], dwt>
// (invocations size + r).
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> dwt: array<f32>;
@group(0) @binding(2) var<storage, read> c: array<f32>;
@group(0) @binding(3) var<storage, read> m: array<f32>;
@group(0) @binding(4) var<storage, read_write> gc: array<f32>;
@group(0) @binding(5) var<storage, read_write> gm: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x + gid.y * 65535u * 64u;
    let sz = q[0];
    let rank = q[1];
    let f = q[2];
    if k < sz {
        for (var r = 0u; r < rank; r++) {
            gm[r * sz + k] += c[f * rank + r] * dwt[k];
        }
    } else if k < sz + rank {
        let r = k - sz;
        var a = 0.0;
        for (var j = 0u; j < sz; j++) {
            a += m[r * sz + j] * dwt[j];
        }
        gc[f * rank + r] += a;
    }
}
