// Each splat's tile count in depth order (`order`), and a 0 after the last, so that one scan of
// n + 1 words gives every splat its first pair and the total.

@group(0) @binding(1) var<storage, read> order: array<u32>;
@group(0) @binding(2) var<storage, read> counts: array<u32>;
@group(0) @binding(3) var<storage, read_write> out: array<u32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let s = gid.x + gid.y * nw.x * 64u;
    let n = params[0];
    if s < n {
        out[s] = counts[order[s]];
    } else if s == n {
        out[s] = 0u;
    }
}
