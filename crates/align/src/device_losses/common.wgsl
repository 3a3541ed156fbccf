// Shared by Stage 1's device loss kernels (device_losses/mod.rs): the flat invocation index,
// the CPU losses' sign convention and a workgroup sum.

fn flat(gid: vec3<u32>) -> u32 {
    return gid.x + gid.y * 65535u * 64u;
}

// f64::signum: +1 at zero. It decides the median element's share of the SSI gradient, so the
// device follows it rather than WGSL's sign (0 at zero).
fn sgn(x: f32) -> f32 {
    return select(-1.0, 1.0, x >= 0.0);
}

var<workgroup> wpart: array<f32, 64>;

// The sum of x over the workgroup's 64 invocations (a fixed tree), returned to all of them.
// Call from uniform control flow; out-of-range invocations pass 0.
fn wsum(lid: u32, x: f32) -> f32 {
    workgroupBarrier();
    wpart[lid] = x;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s = s >> 1u) {
        if lid < s {
            wpart[lid] += wpart[lid + s];
        }
        workgroupBarrier();
    }
    return wpart[0];
}

fn f(w: u32) -> f32 {
    return bitcast<f32>(w);
}
