// Each splat's gradient of its record: its pairs' gradients summed in emitted order (= tile
// order, as `fast::Sums::get` sums them), then the pair count, SG words per splat.

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> order: array<u32>;
@group(0) @binding(2) var<storage, read> offsets: array<u32>;
@group(0) @binding(3) var<storage, read> inv: array<u32>;
@group(0) @binding(4) var<storage, read> pair_grads: array<f32>;
@group(0) @binding(5) var<storage, read_write> sgrad: array<f32>;

const G: u32 = 20u;
const SG: u32 = 21u;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let s = gid.x + gid.y * nw.x * 64u;
    if s >= params[0] {
        return;
    }
    let i = order[s];
    var acc = array<f32, 20>();
    let a = offsets[s];
    let b = offsets[s + 1u];
    for (var p = a; p < b; p++) {
        let k = inv[p];
        for (var j = 0u; j < G; j++) {
            acc[j] += pair_grads[k * G + j];
        }
    }
    for (var j = 0u; j < G; j++) {
        sgrad[i * SG + j] = acc[j];
    }
    sgrad[i * SG + G] = f32(b - a);
}
