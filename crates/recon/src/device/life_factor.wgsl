@group(0) @binding(1) var<storage, read> life: array<f32>;
@group(0) @binding(2) var<storage, read_write> fac: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= params[0] {
        return;
    }
    let u = (bitcast<f32>(params[1]) - life[2u * i]) * life[2u * i + 1u];
    let f = exp(-0.5 * u * u);
    fac[i] = select(0.0, f, f >= MIN_FACTOR);
}
