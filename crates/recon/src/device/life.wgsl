// Lifespans on the device (`temporal`): per splat the temporal opacity factor at the step's
// frame, exp(-u^2 / 2) with u = (frame - centre) / sigma, or 0 where it is below MIN_FACTOR
// (the splat is left out of the frame, as `temporal::active_into` leaves it out). Then
// `fade` forms the shown model with each opacity logit o replaced by logit(sigmoid(o) f)
// (left-out splats: -60, which the projection culls), `fade_back` chains the opacity
// gradients through it ((1 - s) / (1 - s f), s = sigmoid(o)), and the Adam kernel skips
// left-out splats (the CPU's selective Adam). params: [splats, frame (f32 bits)].

@group(0) @binding(0) var<storage, read> params: array<u32>;

const STRIDE: u32 = 58u;
const MIN_FACTOR: f32 = 0.01;

fn index(gid: vec3<u32>) -> u32 {
    return gid.x + gid.y * 65535u * 64u;
}

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}
