// One pass of the radix sort: each block of 256 keys counts its 4-bit digits at `shift` into
// hist[digit * blocks + block] (digit-major, so that one exclusive scan of `hist` gives every
// (digit, block) its first output slot). params: length, shift, blocks.

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> keys: array<u32>;
@group(0) @binding(2) var<storage, read_write> hist: array<u32>;

var<workgroup> count: array<atomic<u32>, 16>;

@compute @workgroup_size(256)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wg.x + wg.y * 65535u;
    let n = params[0];
    let blocks = params[2];
    if lid.x < 16u {
        atomicStore(&count[lid.x], 0u);
    }
    workgroupBarrier();
    let i = b * 256u + lid.x;
    if i < n {
        atomicAdd(&count[(keys[i] >> params[1]) & 15u], 1u);
    }
    workgroupBarrier();
    if lid.x < 16u && b < blocks {
        hist[lid.x * blocks + b] = atomicLoad(&count[lid.x]);
    }
}
