@group(0) @binding(1) var<storage, read> fac: array<f32>;
@group(0) @binding(2) var<storage, read> model: array<f32>;
@group(0) @binding(3) var<storage, read_write> pgrad: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= params[0] {
        return;
    }
    let f = fac[i];
    if f > 0.0 && f < 1.0 {
        let s = sigmoid(model[i * STRIDE + 9u]);
        pgrad[i * STRIDE + 9u] *= (1.0 - s) / (1.0 - s * f);
    }
}
