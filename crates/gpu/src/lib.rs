//! The GPU device of the domain operations that have a WGSL kernel (issue 22): one wgpu
//! adapter chosen at start (`--device auto|cpu|gpu`), storage buffers, compute dispatches and
//! read-back. The kernels themselves live with the CPU code they mirror (`uf_splat::gpu`);
//! this crate only knows devices, buffers and two generic primitives (`sort`: prefix sums
//! and a stable radix sort). Any Vulkan, Metal or DX12 adapter serves,
//! including lavapipe (Mesa's Vulkan on the CPU), which the tests use where no GPU is present.

use std::sync::Arc;

pub mod sort;
pub use sort::Sorter;

/// Invocations per workgroup of the one-dimensional kernels (`@workgroup_size(64)`).
pub const GROUP: usize = 64;

/// `n` as a kernel's 32-bit size or index word, refused beyond.
pub fn word(n: usize) -> Result<u32, String> {
    u32::try_from(n).map_err(|_| format!("size {n} is beyond the device kernels' 32-bit indices"))
}

/// Workgroups of `GROUP` invocations for `items`, refused where an invocation's index would
/// not fit 32 bits.
pub fn groups(items: usize) -> Result<u32, String> {
    if items > u32::MAX as usize - GROUP {
        return Err(format!("{items} work items are beyond the device kernels' 32-bit indices"));
    }
    Ok(items.div_ceil(GROUP) as u32)
}

/// The f32 bits of `x`, as the kernels' parameter words carry floats.
pub fn bits(x: f64) -> u32 {
    (x as f32).to_bits()
}

/// WGSL: an f32 addition by compare-and-swap into binding `b`, called as `{name}_add(i, v)`
/// (WGSL has no float atomics).
pub fn cas_add(name: &str, b: u32) -> String {
    format!(
        "@group(0) @binding({b}) var<storage, read_write> {name}: array<atomic<u32>>;
fn {name}_add(i: u32, v: f32) {{
    var old = atomicLoad(&{name}[i]);
    loop {{
        let r = atomicCompareExchangeWeak(&{name}[i], old, bitcast<u32>(bitcast<f32>(old) + v));
        if r.exchanged {{
            break;
        }}
        old = r.old_value;
    }}
}}
"
    )
}

/// WGSL: `{name}_sum(li, v, i)`: a workgroup's 64 values summed by a fixed tree, then one
/// f32 addition (`{name}_add`, `cas_add`) into word `i` of binding `b`. Every invocation of
/// the 64-wide workgroup calls it from uniform control flow (it has barriers); out-of-range
/// invocations pass 0.
pub fn workgroup_sum(name: &str, b: u32) -> String {
    cas_add(name, b)
        + &format!(
            "var<workgroup> {name}_part: array<f32, 64>;
fn {name}_sum(li: u32, v: f32, i: u32) {{
    {name}_part[li] = v;
    workgroupBarrier();
    for (var k = 32u; k > 0u; k >>= 1u) {{
        if li < k {{
            {name}_part[li] += {name}_part[li + k];
        }}
        workgroupBarrier();
    }}
    if li == 0u {{
        {name}_add(i, {name}_part[0]);
    }}
}}
"
        )
}

/// Which device a command runs on (`--device`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Choice {
    /// A GPU adapter when one is present, else the CPU.
    #[default]
    Auto,
    Cpu,
    Gpu,
}

impl std::str::FromStr for Choice {
    type Err = String;
    fn from_str(s: &str) -> Result<Choice, String> {
        match s {
            "auto" => Ok(Choice::Auto),
            "cpu" => Ok(Choice::Cpu),
            "gpu" => Ok(Choice::Gpu),
            _ => Err(format!("unknown device {s:?} (auto, cpu or gpu)")),
        }
    }
}

/// An opened adapter with its queue.
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    /// "name (backend, device type)", printed at start (a software adapter shows `Cpu`).
    pub name: String,
    /// Dispatches recorded since the last submission: they go to the queue together at the
    /// next read-back, wait or write (`flush`), or every `BATCH` dispatches, since a
    /// submission per kernel costs more than many small kernels on a real GPU.
    pending: std::sync::Mutex<(Option<wgpu::CommandEncoder>, usize)>,
}

/// Dispatches recorded before a submission is forced.
const BATCH: usize = 256;

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Gpu({})", self.name)
    }
}

/// The device `choice` names: `Ok(None)` for the CPU (asked for, or `Auto` without an
/// adapter), an error when `Gpu` was asked for and none opens. `auto` prefers a hardware
/// adapter over a software one; a software adapter (lavapipe) serves `gpu` and, when
/// `UF_GPU_ALLOW_SOFTWARE=1`, `auto` (it is slower than the CPU path).
pub fn open(choice: Choice) -> Result<Option<Arc<Gpu>>, String> {
    if choice == Choice::Cpu {
        return Ok(None);
    }
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let mut adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
    // Hardware first: discrete, integrated, virtual, then CPU implementations.
    let rank = |a: &wgpu::Adapter| match a.get_info().device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    };
    adapters.sort_by_key(rank);
    let allow_software = choice == Choice::Gpu || std::env::var("UF_GPU_ALLOW_SOFTWARE").is_ok_and(|v| v == "1");
    let Some(adapter) = adapters.into_iter().find(|a| allow_software || a.get_info().device_type != wgpu::DeviceType::Cpu) else {
        return match choice {
            Choice::Gpu => Err("--device gpu: no GPU adapter (Vulkan, Metal or DX12) was found".into()),
            _ => Ok(None),
        };
    };
    let info = adapter.get_info();
    // The adapter's own sizes for storage bindings and workgroup memory (the kernels size
    // their reductions by the latter); the WebGPU defaults otherwise.
    let have = adapter.limits();
    let limits = wgpu::Limits {
        max_storage_buffer_binding_size: have.max_storage_buffer_binding_size,
        max_buffer_size: have.max_buffer_size,
        max_compute_workgroup_storage_size: have.max_compute_workgroup_storage_size,
        ..wgpu::Limits::default()
    };
    let desc = wgpu::DeviceDescriptor { label: Some("unifusion"), required_limits: limits, ..Default::default() };
    let (device, queue) =
        pollster::block_on(adapter.request_device(&desc)).map_err(|e| format!("GPU adapter {}: cannot open a device: {e}", info.name))?;
    let name = format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type);
    Ok(Some(Arc::new(Gpu { device, queue, name, pending: Default::default() })))
}

/// A compiled kernel: one WGSL entry point whose bindings are storage buffers 0..n of group 0
/// (`read` ones first, as the WGSL declares them).
pub struct Kernel {
    pipeline: wgpu::ComputePipeline,
}

impl Gpu {
    /// Compiles `entry` of `wgsl`; a WGSL or validation error comes back with its line.
    pub fn kernel(&self, label: &str, wgsl: &str, entry: &str) -> Result<Kernel, String> {
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(label), source: wgpu::ShaderSource::Wgsl(wgsl.into()) });
        let info = pollster::block_on(module.get_compilation_info());
        let errors: Vec<String> = (info.messages.iter())
            .filter(|m| m.message_type == wgpu::CompilationMessageType::Error)
            .map(|m| match m.location {
                Some(l) => format!("line {}:{}: {}", l.line_number, l.line_position, m.message),
                None => m.message.clone(),
            })
            .collect();
        if !errors.is_empty() {
            drop(pollster::block_on(scope.pop()));
            return Err(format!("kernel {label}: {}", errors.join("; ")));
        }
        let pipeline = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(label),
            layout: None,
            module: &module,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            cache: None,
        });
        match pollster::block_on(scope.pop()) {
            Some(e) => Err(format!("kernel {label}: {e}")),
            None => Ok(Kernel { pipeline }),
        }
    }

    /// A storage buffer holding `data` (at least 4 bytes: wgpu refuses empty bindings).
    pub fn upload<T: bytemuck::Pod>(&self, label: &str, data: &[T]) -> Result<wgpu::Buffer, String> {
        let mut bytes: Vec<u8> = bytemuck::cast_slice(data).to_vec();
        bytes.resize(bytes.len().max(4).next_multiple_of(4), 0);
        let buf = self.zeros(label, bytes.len() / 4)?;
        self.queue.write_buffer(&buf, 0, &bytes);
        Ok(buf)
    }

    /// A zeroed storage buffer of `len` 32-bit words; a size beyond what one binding of this
    /// device holds is an error (wgpu would otherwise abort on the validation failure).
    pub fn zeros(&self, label: &str, len: usize) -> Result<wgpu::Buffer, String> {
        let size = (len.max(1) as u64).saturating_mul(4);
        let limits = self.device.limits();
        let max = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        if size > max {
            return Err(format!("GPU {}: {label} needs {size} bytes, more than one buffer binding holds ({max})", self.name));
        }
        Ok(self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        }))
    }

    /// Records `kernel` over `groups` workgroups with `buffers` bound in order; it runs at the
    /// next `flush` (every read-back, `wait` and `write` flushes first).
    pub fn dispatch(&self, kernel: &Kernel, buffers: &[&wgpu::Buffer], groups: u32) {
        let layout = kernel.pipeline.get_bind_group_layout(0);
        let entries: Vec<wgpu::BindGroupEntry> =
            buffers.iter().enumerate().map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() }).collect();
        let bind = self.device.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout: &layout, entries: &entries });
        let mut p = self.pending.lock().unwrap_or_else(|e| e.into_inner());
        let enc = p.0.get_or_insert_with(|| self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None }));
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: None });
            pass.set_pipeline(&kernel.pipeline);
            pass.set_bind_group(0, &bind, &[]);
            // Up to 65,535 workgroups per dimension: larger counts wrap into y.
            let (x, y) = if groups <= 65_535 { (groups, 1) } else { (65_535, groups.div_ceil(65_535)) };
            pass.dispatch_workgroups(x, y, 1);
        }
        p.1 += 1;
        if p.1 >= BATCH {
            drop(p);
            self.flush();
        }
    }

    /// Submits the dispatches recorded so far. Buffer writes made since the last submission
    /// (`upload`) land before them, as the queue applies writes at the start of a submission.
    pub fn flush(&self) {
        let mut p = self.pending.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(enc) = p.0.take() {
            self.queue.submit([enc.finish()]);
        }
        p.1 = 0;
    }

    /// Overwrites `buf` from its start with `data`, after every dispatch recorded so far (a
    /// write is applied at the start of the next submission, so one made while dispatches
    /// that read the buffer are still unsubmitted would land before them).
    pub fn write<T: bytemuck::Pod>(&self, buf: &wgpu::Buffer, data: &[T]) {
        self.flush();
        self.queue.write_buffer(buf, 0, bytemuck::cast_slice(data));
    }

    /// Waits until every dispatch so far has finished (for timing).
    pub fn wait(&self) -> Result<(), String> {
        self.flush();
        self.device.poll(wgpu::PollType::wait_indefinitely()).map(|_| ()).map_err(|e| format!("GPU {}: {e}", self.name))
    }

    /// The first `len` elements of each buffer, copied back together: one staging buffer,
    /// one submission and one wait, where `read` per buffer waits once each (a host-device
    /// round trip per call on a real GPU).
    pub fn read_many<T: bytemuck::Pod>(&self, bufs: &[(&wgpu::Buffer, usize)]) -> Result<Vec<Vec<T>>, String> {
        self.flush();
        let sizes: Vec<u64> = bufs.iter().map(|&(_, len)| (len * std::mem::size_of::<T>()).next_multiple_of(4) as u64).collect();
        let total: u64 = sizes.iter().sum::<u64>().max(4);
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("read-back"),
            size: total,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        let mut at = 0;
        for (&(buf, _), &size) in bufs.iter().zip(&sizes) {
            if size > 0 {
                enc.copy_buffer_to_buffer(buf, 0, &staging, at, size);
            }
            at += size;
        }
        self.queue.submit([enc.finish()]);
        let slice = staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        let gpu_err = |e: &dyn std::fmt::Display| format!("GPU {}: {e}", self.name);
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| gpu_err(&e))?;
        rx.recv().map_err(|e| gpu_err(&e))?.map_err(|e| gpu_err(&e))?;
        let data = slice.get_mapped_range().map_err(|e| gpu_err(&e))?;
        let mut out = Vec::with_capacity(bufs.len());
        let mut at = 0;
        for (&(_, len), &size) in bufs.iter().zip(&sizes) {
            let bytes = len * std::mem::size_of::<T>();
            out.push(bytemuck::cast_slice::<u8, T>(&data[at..at + bytes]).to_vec());
            at += size as usize;
        }
        drop(data);
        staging.unmap();
        Ok(out)
    }

    /// The first `len` elements of `buf`, copied back to the host.
    pub fn read<T: bytemuck::Pod>(&self, buf: &wgpu::Buffer, len: usize) -> Result<Vec<T>, String> {
        Ok(self.read_many(&[(buf, len)])?.pop().unwrap_or_default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kernel_runs_on_whatever_adapter_is_present() {
        let Some(gpu) = open(Choice::Gpu).ok().flatten() else {
            println!("skipped: no GPU adapter (install mesa-vulkan-drivers for lavapipe)");
            return;
        };
        println!("adapter: {}", gpu.name);
        let k = gpu
            .kernel(
                "axpy",
                "@group(0) @binding(0) var<storage, read> x: array<f32>;
             @group(0) @binding(1) var<storage, read_write> y: array<f32>;
             @compute @workgroup_size(64) fn main(@builtin(global_invocation_id) id: vec3<u32>) {
                 if id.x < arrayLength(&x) { y[id.x] = 2.0 * x[id.x] + y[id.x]; }
             }",
                "main",
            )
            .unwrap();
        let x: Vec<f32> = (0..1000).map(|i| i as f32).collect();
        let (bx, by) = (gpu.upload("x", &x).unwrap(), gpu.upload("y", &vec![1.0f32; 1000]).unwrap());
        assert!(gpu.zeros("huge", usize::MAX / 8).unwrap_err().contains("more than one buffer binding holds"));
        gpu.dispatch(&k, &[&bx, &by], 1000u32.div_ceil(64));
        let y: Vec<f32> = gpu.read(&by, 1000).unwrap();
        assert!(y.iter().enumerate().all(|(i, &v)| v == 2.0 * i as f32 + 1.0));
        // Several buffers (parts and wholes, an empty one) in one read-back, as one `read` each.
        let many: Vec<Vec<f32>> = gpu.read_many(&[(&by, 1000), (&bx, 3), (&bx, 0), (&by, 17)]).unwrap();
        assert_eq!(many, vec![y.clone(), x[..3].to_vec(), vec![], y[..17].to_vec()]);
    }
}
