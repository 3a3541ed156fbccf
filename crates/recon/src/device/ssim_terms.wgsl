// Per pixel and channel the SSIM of the filtered statistics and its derivatives with respect
// to the filtered mean, E[x^2] and E[xy], each over N (`loss::ssim_channel`), into
// terms[(3 c + f) N + i]; the SSIM values summed into word 1 of loss slot params[2].
// params: width, height, slot.

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> fil: array<f32>;
@group(0) @binding(2) var<storage, read_write> terms: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let i = gid.x + gid.y * nw.x * 64u;
    let n = params[0] * params[1];
    let fnp = f32(n);
    let c1 = 0.01 * 0.01;
    let c2 = 0.03 * 0.03;
    var s = 0.0;
    if i < n {
        for (var c = 0u; c < 3u; c++) {
            let b = 5u * c * n + i;
            let mx = fil[b];
            let my = fil[b + n];
            let exx = fil[b + 2u * n];
            let eyy = fil[b + 3u * n];
            let exy = fil[b + 4u * n];
            let a1 = 2.0 * mx * my + c1;
            let a2 = 2.0 * (exy - mx * my) + c2;
            let b1 = mx * mx + my * my + c1;
            let b2 = (exx - mx * mx) + (eyy - my * my) + c2;
            let v = a1 * a2 / (b1 * b2);
            s += v;
            let o = 3u * c * n + i;
            terms[o] = ((2.0 * my * a2 - 2.0 * my * a1) / (b1 * b2) - v * (2.0 * mx / b1 - 2.0 * mx / b2)) / fnp;
            terms[o + n] = -v / b2 / fnp;
            terms[o + 2u * n] = 2.0 * a1 / (b1 * b2) / fnp;
        }
    }
    slots_sum(li, s, 4u * params[2] + 1u);
}
