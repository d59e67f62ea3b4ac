//! Headless adapter and device selection. `WGPU_BACKEND` (e.g. `vulkan`, `metal`, `dx12`, a
//! comma list) limits the backends; `WGPU_ADAPTER_NAME` picks the first adapter whose name
//! contains it (case-insensitive). Without either, wgpu's default high-performance choice.
//! The device asks for `Limits::default()` (what the kernels are sized for), raising only the
//! buffer-size limits to what the model needs, and for `SHADER_F16` when the model is f16
//! and the adapter has it.

use crate::error::GpuError;

/// Adapter and device, and what the device was created with.
pub struct Gpu {
    pub adapter: wgpu::Adapter,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    /// `SHADER_F16` was enabled (f16 weights read as f16 in the shaders).
    pub f16: bool,
    /// `TIMESTAMP_QUERY` was enabled (per-dispatch timings available).
    pub timestamps: bool,
}

/// A one-line description of an adapter (name, backend, driver).
pub fn describe(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?}, driver {} {})", info.name, info.backend, info.device_type, info.driver, info.driver_info)
}

pub use wgpu::Backends;

/// The adapter the environment asks for (`WGPU_BACKEND`, `WGPU_ADAPTER_NAME`).
pub fn select_adapter() -> Result<wgpu::Adapter, GpuError> {
    let backends = Backends::from_env().unwrap_or(Backends::all());
    let name = std::env::var("WGPU_ADAPTER_NAME").ok().filter(|n| !n.is_empty());
    find_adapter(backends, name.as_deref())
}

/// The first adapter on `backends` whose name contains `name` (case-insensitive), or without
/// a name wgpu's high-performance default; [`GpuError::NoAdapter`] when there is none.
pub fn find_adapter(backends: Backends, name: Option<&str>) -> Result<wgpu::Adapter, GpuError> {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = backends;
    let instance = wgpu::Instance::new(desc);
    let none = || GpuError::NoAdapter { backends: format!("{backends:?}"), name: name.map(str::to_string) };
    match name {
        Some(n) => {
            let want = n.to_lowercase();
            let adapters = pollster::block_on(instance.enumerate_adapters(backends));
            adapters.into_iter().find(|a| a.get_info().name.to_lowercase().contains(&want)).ok_or_else(none)
        }
        None => {
            let opts = wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::from_env().unwrap_or(wgpu::PowerPreference::HighPerformance),
                ..Default::default()
            };
            pollster::block_on(instance.request_adapter(&opts)).map_err(|_| none())
        }
    }
}

/// Opens a device on `adapter` for a model whose largest buffer is `max_buffer` bytes.
pub fn open(adapter: wgpu::Adapter, want_f16: bool, max_buffer: u64) -> Result<Gpu, GpuError> {
    let have = adapter.features();
    let f16 = want_f16 && have.contains(wgpu::Features::SHADER_F16);
    let timestamps = have.contains(wgpu::Features::TIMESTAMP_QUERY);
    let mut features = wgpu::Features::empty();
    if f16 {
        features |= wgpu::Features::SHADER_F16;
    }
    if timestamps {
        features |= wgpu::Features::TIMESTAMP_QUERY;
    }
    let al = adapter.limits();
    let mut limits = wgpu::Limits::default();
    if max_buffer > limits.max_storage_buffer_binding_size || max_buffer > limits.max_buffer_size {
        if max_buffer > al.max_storage_buffer_binding_size || max_buffer > al.max_buffer_size {
            return Err(GpuError::Device(format!(
                "a buffer of {max_buffer} bytes exceeds the adapter's limits ({} binding, {} buffer)",
                al.max_storage_buffer_binding_size, al.max_buffer_size
            )));
        }
        limits.max_storage_buffer_binding_size = al.max_storage_buffer_binding_size;
        limits.max_buffer_size = al.max_buffer_size;
    }
    let desc = wgpu::DeviceDescriptor {
        label: Some("kpbev"),
        required_features: features,
        required_limits: limits,
        ..Default::default()
    };
    let (device, queue) = pollster::block_on(adapter.request_device(&desc))
        .map_err(|e| GpuError::Device(format!("request_device: {e}")))?;
    Ok(Gpu { adapter, device, queue, f16, timestamps })
}
