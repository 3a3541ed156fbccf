// A loss value summed on the device: each workgroup's 64 terms by a fixed tree, then one
// atomic f32 addition per workgroup into word `slot` of binding 3 (`add` of atomic_add.wgsl).
// Call from uniform control flow (it has barriers): out-of-range invocations pass 0.
var<workgroup> part: array<f32, 64>;

fn reduce_into(lid: u32, x: f32, slot: u32) {
    part[lid] = x;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s = s >> 1u) {
        if lid < s {
            part[lid] += part[lid + s];
        }
        workgroupBarrier();
    }
    if lid == 0u {
        add(slot, part[0]);
    }
}
