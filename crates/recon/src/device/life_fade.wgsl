@group(0) @binding(1) var<storage, read> fac: array<f32>;
@group(0) @binding(2) var<storage, read> src: array<f32>;
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = index(gid);
    if j >= params[0] * STRIDE {
        return;
    }
    var x = src[j];
    if j % STRIDE == 9u {
        let f = fac[j / STRIDE];
        if f == 0.0 {
            x = -60.0;
        } else if f < 1.0 {
            let a = sigmoid(x) * f;
            x = log(a / (1.0 - a));
        }
    }
    dst[j] = x;
}
