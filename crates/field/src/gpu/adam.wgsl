// One Adam step over a tensor on the device (`adam::span`): `k` holds lr, beta1, beta2, eps,
// 1 - beta1^t, 1 - beta2^t and the gradient scale as f32 bits, then the length. The gradient is
// zeroed as it is read, ready for the next step's accumulation.

@group(0) @binding(0) var<storage, read> kw: array<u32>;
@group(0) @binding(1) var<storage, read_write> grad: array<f32>;
@group(0) @binding(2) var<storage, read_write> m: array<f32>;
@group(0) @binding(3) var<storage, read_write> v: array<f32>;
@group(0) @binding(4) var<storage, read_write> param: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x + gid.y * 65535u * 64u;
    if i >= kw[7] {
        return;
    }
    var k: array<f32, 7>;
    for (var j = 0u; j < 7u; j++) {
        k[j] = bitcast<f32>(kw[j]);
    }
    let g = grad[i] * k[6];
    grad[i] = 0.0;
    let mi = k[1] * m[i] + (1.0 - k[1]) * g;
    let vi = k[2] * v[i] + (1.0 - k[2]) * g * g;
    m[i] = mi;
    v[i] = vi;
    param[i] = param[i] - k[0] * (mi / k[4]) / (sqrt(vi / k[5]) + k[3]);
}
