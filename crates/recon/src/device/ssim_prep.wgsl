// The D-SSIM term's inputs per colour channel c (`loss::ssim_channel`): x (render), y (target),
// x^2, y^2, xy at maps[(5 c + f) N + i]. params: width, height.

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> render: array<f32>;
@group(0) @binding(2) var<storage, read> target_rgb: array<f32>;
@group(0) @binding(3) var<storage, read_write> maps: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let i = gid.x + gid.y * nw.x * 64u;
    let n = params[0] * params[1];
    if i >= n {
        return;
    }
    for (var c = 0u; c < 3u; c++) {
        let x = render[3u * i + c];
        let y = target_rgb[3u * i + c];
        let b = 5u * c * n + i;
        maps[b] = x;
        maps[b + n] = y;
        maps[b + 2u * n] = x * x;
        maps[b + 3u * n] = y * y;
        maps[b + 4u * n] = x * y;
    }
}
