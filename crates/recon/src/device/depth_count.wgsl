// The pixels the depth loss scores (`loss::depth_l1_into`): a target depth and a rendered
// alpha above 0.05, counted into word 0 of `count`. params: as `depth_l1.wgsl`.

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> maps: array<f32>;
@group(0) @binding(2) var<storage, read> depth: array<f32>;
@group(0) @binding(3) var<storage, read_write> count: array<atomic<u32>>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let i = gid.x + gid.y * nw.x * 64u;
    let n = params[0] * params[1];
    if i < n && depth[i] > 0.0 && maps[3u * n + i] > 0.05 {
        atomicAdd(&count[0], 1u);
    }
}
