// The resident gradient (binding 3) and f32 addition into it.
@group(0) @binding(3) var<storage, read_write> grad: array<atomic<u32>>;

// f32 addition into a word by compare-and-swap (WGSL has no float atomics); the order of
// the additions is the device's, so sums agree with the CPU's to rounding, not to the bit.
fn add(i: u32, v: f32) {
    var old = atomicLoad(&grad[i]);
    loop {
        let r = atomicCompareExchangeWeak(&grad[i], old, bitcast<u32>(bitcast<f32>(old) + v));
        if r.exchanged {
            break;
        }
        old = r.old_value;
    }
}
