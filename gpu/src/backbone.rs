//! [`WgpuBackbone`]: the core's backbone + FPN + heads on a wgpu device, plugged in through
//! `kpbev_core::Backbone`. Init uploads the folded weights once and builds every pipeline,
//! buffer and bind group of the plan; a frame is the grid uploads, one command buffer with
//! every dispatch, and one readback of the head maps.

use core::num::NonZeroU64;
use std::sync::{mpsc, Arc, Mutex};
use std::time::Instant;

use half::f16;
use kpbev_core::internal::model::{ModelFile, WeightDtype};
use kpbev_core::{Backbone, Config, Grids};
use wgpu::util::DeviceExt;

use crate::adapter::{self, Gpu};
use crate::error::GpuError;
use crate::plan::{plan, Buf, Op, Plan};
use kpbev_core::plan::Slot;

/// Bytes between two ops' parameter blocks (`min_uniform_buffer_offset_alignment` default).
const PARAM_STRIDE: u64 = 256;
/// Bytes of one parameter block (16 u32).
const PARAM_BYTES: u64 = 64;
/// Output tile side and output channels per workgroup of `conv.wgsl`.
const TILE: usize = 8;
const CO: usize = 8;
/// Invocations per workgroup of `upsample.wgsl`.
const UP_WG: usize = 256;

/// Weight precision on the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GpuPrecision {
    /// f32 weights (an f32 model, or an f16 model widened because the adapter lacks `SHADER_F16`).
    F32,
    /// f16 weights read as f16 by the shaders (`SHADER_F16`), f32 accumulation.
    F16,
}

/// Timings of the last frame (when profiling is on, see [`WgpuBackbone::set_profiling`]).
#[derive(Clone, Debug, Default)]
pub struct GpuTimes {
    /// Host time to convert and queue the grid uploads.
    pub upload_ns: u64,
    /// Host time from submit until the head maps were mapped (GPU work + wait).
    pub execute_ns: u64,
    /// Host time to copy the mapped head maps out.
    pub readback_ns: u64,
    /// Per op, in plan order: GPU time from timestamp queries (`None` without them, and for copies).
    pub ops_ns: Vec<Option<u64>>,
}

/// The GPU backend of one model.
pub struct WgpuBackbone {
    gpu: Gpu,
    cfg: Config,
    plan: Plan,
    precision: GpuPrecision,
    bufs: Vec<wgpu::Buffer>,
    /// Conv pipelines by [`conv_variant`]: (1×1 | 3×3) × (stride 1 | 2).
    conv: [wgpu::ComputePipeline; 4],
    up: wgpu::ComputePipeline,
    /// Per op: bind group and workgroup counts (`None` for copies).
    dispatches: Vec<Option<(wgpu::BindGroup, [u32; 3])>>,
    readback: wgpu::Buffer,
    staging: Vec<f32>,
    errors: Arc<Mutex<Vec<String>>>,
    /// The model's `Detector::weights_id` (from the same packing).
    weights_id: u64,
    queries: Option<Queries>,
    profiling: bool,
    times: GpuTimes,
}

/// Timestamp queries: two per op, resolved and read back with the head maps when profiling.
struct Queries {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    read: wgpu::Buffer,
    period_ns: f64,
}

fn f32_bytes(v: &[f32]) -> &[u8] {
    bytemuck::cast_slice(v)
}

fn dev<E: core::fmt::Display>(what: &str) -> impl FnOnce(E) -> GpuError + '_ {
    move |e| GpuError::Device(format!("{what}: {e}"))
}

impl WgpuBackbone {
    /// Builds the backend of `model` on the adapter the environment selects
    /// (`WGPU_BACKEND`, `WGPU_ADAPTER_NAME`).
    pub fn new(model: &[u8]) -> Result<WgpuBackbone, GpuError> {
        let file = ModelFile::parse(model)?;
        let adapter = adapter::select_adapter()?;
        WgpuBackbone::on_adapter(&file, adapter)
    }

    /// Builds the backend of a parsed model on `adapter`.
    pub fn on_adapter(file: &ModelFile<'_>, adapter: wgpu::Adapter) -> Result<WgpuBackbone, GpuError> {
        WgpuBackbone::on_adapter_with(file, adapter, true)
    }

    /// As [`WgpuBackbone::on_adapter`]; with `shader_f16` false an f16 model runs widened f32
    /// weights even where the adapter has `SHADER_F16` (the fallback path, testable anywhere).
    pub fn on_adapter_with(
        file: &ModelFile<'_>,
        adapter: wgpu::Adapter,
        shader_f16: bool,
    ) -> Result<WgpuBackbone, GpuError> {
        let cfg = *file.config();
        let plan = plan(&cfg)?;
        let sizes = file.weight_sizes()?;
        let mut biases = vec![0f32; sizes.biases.max(1)];
        let f16_model = file.dtype() == WeightDtype::F16;
        let largest = plan.sizes.iter().map(|&n| 4 * n as u64).chain([4 * sizes.weights as u64]).max().unwrap_or(4);
        let gpu = adapter::open(adapter, f16_model && shader_f16, largest)?;
        let errors = Arc::new(Mutex::new(Vec::new()));
        let sink = errors.clone();
        gpu.device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        let scope = gpu.device.push_error_scope(wgpu::ErrorFilter::Validation);

        // Weights: f16 words when the shaders read f16, else f32 (f16 widened exactly).
        let precision = if gpu.f16 { GpuPrecision::F16 } else { GpuPrecision::F32 };
        let storage = wgpu::BufferUsages::STORAGE;
        let (weights, weights_id) = if f16_model {
            let mut w = vec![f16::ZERO; sizes.weights.max(1)];
            let id = file.pack(&mut w, &mut biases)?;
            let buf = if gpu.f16 {
                let mut bits: Vec<u16> = w.iter().map(|v| v.to_bits()).collect();
                if bits.len() % 2 == 1 {
                    bits.push(0);
                }
                init_buffer(&gpu, "weights", bytemuck::cast_slice(&bits), storage)
            } else {
                let wide: Vec<f32> = w.iter().map(|v| v.to_f32()).collect();
                init_buffer(&gpu, "weights", f32_bytes(&wide), storage)
            };
            (buf, id)
        } else {
            let mut w = vec![0f32; sizes.weights.max(1)];
            let id = file.pack(&mut w, &mut biases)?;
            (init_buffer(&gpu, "weights", f32_bytes(&w), storage), id)
        };
        let biases = init_buffer(&gpu, "biases", f32_bytes(&biases), storage);

        let act = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST;
        let bufs: Vec<wgpu::Buffer> = plan
            .sizes
            .iter()
            .enumerate()
            .map(|(b, &n)| {
                gpu.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(&format!("activations {b}")),
                    size: 4 * n.max(1) as u64,
                    usage: act,
                    mapped_at_creation: false,
                })
            })
            .collect();

        let conv_src = conv_source(precision);
        let conv = [(1, 1), (1, 2), (3, 1), (3, 2)].map(|(k, s)| {
            pipeline(&gpu, &format!("conv{k}x{k}/s{s}"), &conv_src, &[("K", f64::from(k)), ("STRIDE", f64::from(s))])
        });
        let up = pipeline(&gpu, "upsample", include_str!("shaders/upsample.wgsl"), &[]);

        // One parameter block per op, and its bind group.
        let max_groups = gpu.device.limits().max_compute_workgroups_per_dimension;
        let mut params = vec![0u32; plan.ops.len().max(1) * (PARAM_STRIDE as usize / 4)];
        let mut counts = Vec::with_capacity(plan.ops.len());
        for (i, op) in plan.ops.iter().enumerate() {
            let block = params.get_mut(i * PARAM_STRIDE as usize / 4..i * PARAM_STRIDE as usize / 4 + 16);
            let (p, count) = op_params(op, max_groups)?;
            if let (Some(block), Some(p)) = (block, p) {
                block.copy_from_slice(&p);
            }
            counts.push(count);
        }
        let params = init_buffer(&gpu, "params", bytemuck::cast_slice(&params), wgpu::BufferUsages::UNIFORM);
        let mut dispatches = Vec::with_capacity(plan.ops.len());
        for (i, (op, count)) in plan.ops.iter().zip(counts).enumerate() {
            let param = wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &params,
                offset: i as u64 * PARAM_STRIDE,
                size: NonZeroU64::new(PARAM_BYTES),
            });
            let group = match *op {
                Op::Conv { src, dst, layer, stride, .. } => {
                    let (s, d) = (&bufs[src.buf.index()], &bufs[dst.buf.index()]);
                    Some(bind(
                        &gpu,
                        &conv[conv_variant(layer.k, stride)],
                        &[(0, param), (1, whole(s)), (2, whole(&weights)), (3, whole(&biases)), (4, whole(d))],
                    ))
                }
                Op::Upsample { src, dst, .. } => {
                    let (s, d) = (&bufs[src.buf.index()], &bufs[dst.buf.index()]);
                    Some(bind(&gpu, &up, &[(0, param), (1, whole(s)), (4, whole(d))]))
                }
                Op::Copy { .. } => None,
            };
            dispatches.push(group.map(|g| (g, count)));
        }

        let readback = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("head maps"),
            size: 4 * (plan.cls_len + plan.reg_len).max(1) as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let queries = if gpu.timestamps && 2 * plan.ops.len() <= wgpu::QUERY_SET_MAX_QUERIES as usize {
            let n = 2 * plan.ops.len().max(1) as u32;
            Some(Queries {
                set: gpu.device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("op timestamps"),
                    ty: wgpu::QueryType::Timestamp,
                    count: n,
                }),
                resolve: gpu.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("timestamps"),
                    size: 8 * u64::from(n),
                    usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                    mapped_at_creation: false,
                }),
                read: gpu.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("timestamps read"),
                    size: 8 * u64::from(n),
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                }),
                period_ns: f64::from(gpu.queue.get_timestamp_period()),
            })
        } else {
            None
        };
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Device(format!("building the pipelines: {e}")));
        }
        let staging = Vec::with_capacity(plan.grids.iter().flatten().map(|g| g.len).max().unwrap_or(0));
        let n_ops = plan.ops.len();
        let b = WgpuBackbone {
            gpu,
            cfg,
            plan,
            precision,
            bufs,
            conv,
            up,
            dispatches,
            readback,
            staging,
            errors,
            weights_id,
            queries,
            profiling: false,
            times: GpuTimes { ops_ns: vec![None; n_ops], ..GpuTimes::default() },
        };
        b.check_errors()?;
        Ok(b)
    }

    /// The adapter in use.
    pub fn adapter_info(&self) -> wgpu::AdapterInfo {
        self.gpu.adapter.get_info()
    }

    /// Weight precision on the device (f16 models fall back to f32 without `SHADER_F16`).
    pub fn precision(&self) -> GpuPrecision {
        self.precision
    }

    /// Whether per-op GPU timings are available (`TIMESTAMP_QUERY`).
    pub fn has_timestamps(&self) -> bool {
        self.queries.is_some()
    }

    /// The plan the backend runs (ops in order, buffer sizes).
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Turns per-op timestamps and host timings on or off (off by default: the queries
    /// add a resolve and a second readback to every frame).
    pub fn set_profiling(&mut self, on: bool) {
        self.profiling = on;
    }

    /// Timings of the last frame run with profiling on.
    pub fn times(&self) -> &GpuTimes {
        &self.times
    }

    fn check_errors(&self) -> Result<(), GpuError> {
        let mut v = self.errors.lock().map_err(|_| GpuError::Device("error sink poisoned".into()))?;
        if v.is_empty() {
            Ok(())
        } else {
            let msg = v.join("; ");
            v.clear();
            Err(GpuError::Device(msg))
        }
    }

    /// Runs the CNN on `grids`, writing the head maps (`cls`, `reg` as the core lays them out).
    pub fn run(&mut self, grids: Grids<'_>, cls: &mut [f32], reg: &mut [f32]) -> Result<(), GpuError> {
        let (cls_len, reg_len) = (self.plan.cls_len, self.plan.reg_len);
        let (Some(cls), Some(reg)) = (cls.get_mut(..cls_len), reg.get_mut(..reg_len)) else {
            return Err(GpuError::Internal("head map slices shorter than the GPU plan's"));
        };
        let t0 = Instant::now();
        for (i, slot) in self.plan.grids.iter().enumerate() {
            let Some(slot) = slot else { continue };
            self.staging.clear();
            match grids {
                Grids::F32(g) => self.staging.extend(g[i].iter().take(slot.len)),
                Grids::F16(g) => self.staging.extend(g[i].iter().take(slot.len).map(|v| v.to_f32())),
            }
            if self.staging.len() != slot.len {
                return Err(GpuError::Internal("a grid shorter than its GPU plan slot"));
            }
            self.gpu.queue.write_buffer(
                &self.bufs[slot.dst.buf.index()],
                4 * slot.dst.off as u64,
                f32_bytes(&self.staging),
            );
        }
        let t1 = Instant::now();

        let timed = self.profiling && self.queries.is_some();
        let mut enc = self.gpu.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        for (i, (op, d)) in self.plan.ops.iter().zip(self.dispatches.iter()).enumerate() {
            match (op, d) {
                (Op::Copy { src, dst, len }, _) => enc.copy_buffer_to_buffer(
                    &self.bufs[src.buf.index()],
                    4 * src.off as u64,
                    &self.bufs[dst.buf.index()],
                    4 * dst.off as u64,
                    4 * *len as u64,
                ),
                (_, Some((group, [x, y, z]))) => {
                    let writes = self.queries.as_ref().filter(|_| timed).map(|q| wgpu::ComputePassTimestampWrites {
                        query_set: &q.set,
                        beginning_of_pass_write_index: Some(2 * i as u32),
                        end_of_pass_write_index: Some(2 * i as u32 + 1),
                    });
                    let mut pass =
                        enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: writes });
                    pass.set_pipeline(match op {
                        Op::Conv { layer, stride, .. } => &self.conv[conv_variant(layer.k, *stride)],
                        _ => &self.up,
                    });
                    pass.set_bind_group(0, group, &[]);
                    pass.dispatch_workgroups(*x, *y, *z);
                }
                _ => {}
            }
        }
        enc.copy_buffer_to_buffer(&self.bufs[Buf::Slot(Slot::Cls).index()], 0, &self.readback, 0, 4 * cls_len as u64);
        enc.copy_buffer_to_buffer(
            &self.bufs[Buf::Slot(Slot::Reg).index()],
            0,
            &self.readback,
            4 * cls_len as u64,
            4 * reg_len as u64,
        );
        if let (true, Some(q)) = (timed, self.queries.as_ref()) {
            let n = 2 * self.plan.ops.len() as u32;
            enc.resolve_query_set(&q.set, 0..n, &q.resolve, 0);
            enc.copy_buffer_to_buffer(&q.resolve, 0, &q.read, 0, 8 * u64::from(n));
        }
        self.gpu.queue.submit([enc.finish()]);

        // Each mapping is a guard that unmaps when dropped, so an error below leaves no
        // buffer mapped (a mapped buffer would fail every later frame).
        let maps = map_read(&self.gpu, &self.readback)?;
        let stamps = match (timed, self.queries.as_ref()) {
            (true, Some(q)) => Some(map_read(&self.gpu, &q.read)?),
            _ => None,
        };
        let t2 = Instant::now();
        {
            let view = maps.slice.get_mapped_range().map_err(dev("mapping the head maps"))?;
            let vals: &[f32] = bytemuck::try_cast_slice(&view).map_err(dev("head map bytes"))?;
            // The readback buffer is made for the plan's two maps, so both are there.
            let (Some(c), Some(r)) = (vals.get(..cls_len), vals.get(cls_len..cls_len + reg_len)) else {
                return Err(GpuError::Internal("the readback is shorter than the plan's head maps"));
            };
            cls.copy_from_slice(c);
            reg.copy_from_slice(r);
        }
        drop(maps);
        let t3 = Instant::now();
        if let (Some(s), Some(q)) = (stamps, self.queries.as_ref()) {
            {
                let view = s.slice.get_mapped_range().map_err(dev("mapping the timestamps"))?;
                let ticks: &[u64] = bytemuck::try_cast_slice(&view).map_err(dev("timestamp bytes"))?;
                for (i, (t, op)) in self.times.ops_ns.iter_mut().zip(self.plan.ops.iter()).enumerate() {
                    *t = match (op, ticks.get(2 * i), ticks.get(2 * i + 1)) {
                        (Op::Copy { .. }, _, _) => None,
                        (_, Some(&a), Some(&b)) => Some((b.saturating_sub(a) as f64 * q.period_ns) as u64),
                        _ => None,
                    };
                }
            }
            drop(s);
        }
        if self.profiling {
            self.times.upload_ns = (t1 - t0).as_nanos() as u64;
            self.times.execute_ns = (t2 - t1).as_nanos() as u64;
            self.times.readback_ns = (t3 - t2).as_nanos() as u64;
        }
        self.check_errors()
    }
}

impl Backbone for WgpuBackbone {
    fn forward(
        &mut self,
        cfg: &Config,
        grids: Grids<'_>,
        cls: &mut [f32],
        reg: &mut [f32],
    ) -> Result<(), kpbev_core::Error> {
        if *cfg != self.cfg {
            return Err(kpbev_core::Error::UnsupportedModel {
                what: kpbev_core::Name::new("the GPU backbone was built for another model"),
            });
        }
        self.run(grids, cls, reg).map_err(Into::into)
    }

    /// The packed weights' id: the detector refuses this backend for another file's model.
    fn weights_id(&self) -> Option<u64> {
        Some(self.weights_id)
    }

    /// The config of the model file it was built from: the detector refuses another up front.
    fn built_for(&self) -> Option<&Config> {
        Some(&self.cfg)
    }
}

/// A buffer mapped for reading; unmapped when dropped.
struct Mapped<'b> {
    buf: &'b wgpu::Buffer,
    slice: wgpu::BufferSlice<'b>,
}

impl Drop for Mapped<'_> {
    fn drop(&mut self) {
        self.buf.unmap();
    }
}

/// Maps `buf` for reading and waits for it.
fn map_read<'b>(gpu: &Gpu, buf: &'b wgpu::Buffer) -> Result<Mapped<'b>, GpuError> {
    let slice = buf.slice(..);
    let (tx, rx) = mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    gpu.device.poll(wgpu::PollType::wait_indefinitely()).map_err(dev("waiting for the GPU"))?;
    match rx.recv() {
        Ok(Ok(())) => Ok(Mapped { buf, slice }),
        Ok(Err(e)) => Err(GpuError::Device(format!("readback: {e}"))),
        Err(e) => Err(GpuError::Device(format!("readback: {e}"))),
    }
}

fn init_buffer(gpu: &Gpu, label: &str, contents: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
    gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents, usage })
}

fn whole(b: &wgpu::Buffer) -> wgpu::BindingResource<'_> {
    b.as_entire_binding()
}

fn bind(gpu: &Gpu, p: &wgpu::ComputePipeline, entries: &[(u32, wgpu::BindingResource<'_>)]) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry<'_>> =
        entries.iter().map(|(binding, r)| wgpu::BindGroupEntry { binding: *binding, resource: r.clone() }).collect();
    gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &p.get_bind_group_layout(0),
        entries: &entries,
    })
}

/// The conv shader for a weight precision.
pub fn conv_source(p: GpuPrecision) -> String {
    let head = match p {
        GpuPrecision::F32 => "alias WT = f32;\n",
        GpuPrecision::F16 => "enable f16;\nalias WT = f16;\n",
    };
    format!("{head}{}", include_str!("shaders/conv.wgsl"))
}

/// Index of the conv pipeline for kernel size `k` (1 or 3) and `stride` (1 or 2).
fn conv_variant(k: usize, stride: usize) -> usize {
    usize::from(k == 3) * 2 + usize::from(stride == 2)
}

fn pipeline(gpu: &Gpu, label: &str, source: &str, constants: &[(&str, f64)]) -> wgpu::ComputePipeline {
    let module = gpu.device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    gpu.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(label),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        // Every workgroup array element is written before it is read.
        compilation_options: wgpu::PipelineCompilationOptions { constants, zero_initialize_workgroup_memory: false },
        cache: None,
    })
}

fn u(v: usize, what: &str) -> Result<u32, GpuError> {
    u32::try_from(v).map_err(|_| GpuError::Device(format!("{what} {v} does not fit the shaders' u32 indices")))
}

/// The 16-word parameter block and workgroup counts of an op (`None` block for copies).
fn op_params(op: &Op, max_groups: u32) -> Result<(Option<[u32; 16]>, [u32; 3]), GpuError> {
    let too_many =
        |n: usize| GpuError::Device(format!("{n} workgroups exceed the adapter's {max_groups} per dimension"));
    match *op {
        Op::Conv { layer, src, dst, h, w, stride, accumulate, relu, .. } => {
            let oh = kpbev_core::internal::nn::conv::out_size(h, layer.k, stride);
            let ow = kpbev_core::internal::nn::conv::out_size(w, layer.k, stride);
            // Workgroups: x = tile column, y = tile row, z = 8-channel group, each within the
            // adapter's per-dimension limit (65535 by default: 524,280 cells a side, far past
            // the core's 8192).
            let (tiles_x, tiles_y) = (ow.div_ceil(TILE), oh.div_ceil(TILE));
            let chans = layer.c_out.div_ceil(CO);
            if let Some(&n) = [tiles_x, tiles_y, chans].iter().find(|&&n| n > max_groups as usize) {
                return Err(too_many(n));
            }
            let flags = u32::from(accumulate) | (u32::from(relu) << 1);
            let p = [
                u(layer.c_in, "c_in")?,
                u(layer.c_out, "c_out")?,
                u(h, "h")?,
                u(w, "w")?,
                u(oh, "oh")?,
                u(ow, "ow")?,
                u(layer.k, "k")?,
                u(stride, "stride")?,
                u(src.off, "offset")?,
                u(dst.off, "offset")?,
                u(layer.w_off, "weight offset")?,
                u(layer.b_off, "bias offset")?,
                flags,
                0,
                0,
                0,
            ];
            Ok((Some(p), [u(tiles_x, "workgroups")?, u(tiles_y, "workgroups")?, u(chans, "workgroups")?]))
        }
        Op::Upsample { src, dst, c, h, w } => {
            let total = c * 4 * h * w;
            let groups = total.div_ceil(UP_WG).max(1);
            let x = groups.min(max_groups as usize);
            let y = groups.div_ceil(x);
            if y > max_groups as usize {
                return Err(too_many(y));
            }
            let p = [
                u(c, "c")?,
                u(h, "h")?,
                u(w, "w")?,
                u(src.off, "offset")?,
                u(dst.off, "offset")?,
                u(x * UP_WG, "row")?,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            ];
            Ok((Some(p), [u(x, "workgroups")?, u(y, "workgroups")?, 1]))
        }
        Op::Copy { .. } => Ok((None, [0, 0, 0])),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kpbev_core::{Config, GridKind, Preset, Size};

    /// A grid of 2048 cells a side (1024 m at 0.5 m, inside the core's 8192) fits the default
    /// 65535 workgroups per dimension: its first convs have 256 × 256 tiles, which one
    /// dimension of tiles (65,536) did not.
    #[test]
    fn large_grids_fit_the_dispatch_limits() {
        let mut cfg = Config::preset(Preset::PointPillarsSs, GridKind::Astyx, Size::Compact);
        (cfg.grid.x_min, cfg.grid.x_max, cfg.grid.y_min, cfg.grid.y_max) = (0.0, 1024.0, -512.0, 512.0);
        let plan = plan(&cfg).expect("plan");
        let mut widest = [0u32; 3];
        for op in &plan.ops {
            let (_, n) = op_params(op, 65_535).expect("within the limits");
            if matches!(op, Op::Conv { .. }) {
                widest = [0, 1, 2].map(|d| widest[d].max(n[d]));
            }
        }
        assert_eq!(widest[..2], [256, 256]);
        assert!(matches!(op_params(&plan.ops[0], 255), Err(GpuError::Device(_))), "256 tiles over a 255 limit");
    }
}
