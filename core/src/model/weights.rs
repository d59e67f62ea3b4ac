//! The layers a config implies, in execution order; checking a model file's tensors against
//! them; folding BatchNorm and packing the weights into the arena.
//!
//! One enumeration ([`for_each_layer`]) is the single source of truth: the checks, the
//! packing, the forward pass (which consumes the packed weights in the same order), the
//! tensor list of `docs/model-format.md` and the host-side writers all follow it.

use crate::error::{Error, ModelFault, Name};
use crate::model::config::{Block, Config, Renderer, REG_OUTPUTS, STAGES};
use crate::model::safetensors::{Dtype, SafeTensors, TensorInfo};
use crate::num::Elem;

/// What a layer is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LayerKind {
    /// `k`×`k` conv (no bias) → BatchNorm, folded; stride 1 or 2, padding `k/2`.
    ConvBn { k: usize, stride: usize },
    /// 3×3 conv with a bias and no BatchNorm (the classification and regression outputs).
    ConvBias,
    /// Linear (no bias) → BatchNorm, folded.
    LinearBn,
    /// Rigid KPConv with `kernel_points` points (no bias) → BatchNorm, folded.
    KpConvBn { kernel_points: usize },
}

/// One layer: the tensor-name prefix, kind and widths.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layer {
    pub prefix: Name,
    pub kind: LayerKind,
    pub c_in: usize,
    pub c_out: usize,
}

impl Layer {
    /// Elements this layer takes in the packed weight store (type `T`).
    pub fn weight_len(&self) -> usize {
        match self.kind {
            LayerKind::ConvBn { k, .. } => self.c_out * self.c_in * k * k,
            LayerKind::ConvBias => self.c_out * self.c_in * 9,
            LayerKind::LinearBn => self.c_out * self.c_in,
            LayerKind::KpConvBn { kernel_points } => kernel_points * self.c_in * self.c_out,
        }
    }
    /// Elements this layer takes in the f32 store: the (folded) bias, then kernel points.
    pub fn bias_len(&self) -> usize {
        match self.kind {
            LayerKind::KpConvBn { kernel_points } => self.c_out + 2 * kernel_points,
            _ => self.c_out,
        }
    }
}

fn name2(prefix: &str, a: usize) -> Name {
    let mut n = Name::new(prefix);
    n.push(".");
    n.push_u32(a as u32);
    n
}

fn name_idx(base: &Name, idx: usize, suffix: &str) -> Name {
    let mut n = *base;
    n.push(".");
    n.push_u32(idx as u32);
    n.push(suffix);
    n
}

/// Calls `f` on every layer of `cfg`, in execution order.
pub fn for_each_layer(cfg: &Config, f: &mut dyn FnMut(&Layer) -> Result<(), Error>) -> Result<(), Error> {
    let k = cfg.kernel_points as usize;
    let rc = cfg.render_channels as usize;
    let mut emit = |prefix: Name, kind: LayerKind, c_in: usize, c_out: usize| f(&Layer { prefix, kind, c_in, c_out });
    if let Some(p) = cfg.preprocess {
        let mut c_in = crate::model::config::RAW_FEATURES;
        for l in 0..p.layers as usize {
            emit(name2("preprocess", l), LayerKind::KpConvBn { kernel_points: k }, c_in, p.channels as usize)?;
            c_in = p.channels as usize;
        }
    }
    let cp = cfg.point_channels();
    for i in 0..cfg.num_scales() {
        let base = name2("render", i);
        match cfg.renderer {
            Renderer::PointPillars => {
                let mut n = base;
                n.push(".linear");
                emit(n, LayerKind::LinearBn, cp + 4, rc)?
            }
            Renderer::Kpbev => {
                let mut a = base;
                a.push(".linear1");
                emit(a, LayerKind::LinearBn, cp + 7, rc)?;
                let mut b = base;
                b.push(".kpconv");
                emit(b, LayerKind::KpConvBn { kernel_points: k }, rc, rc)?;
                let mut c = base;
                c.push(".linear2");
                emit(c, LayerKind::LinearBn, rc, rc)?;
            }
        }
    }
    let stem = Name::new("backbone.stem");
    let mut c_in = rc;
    for l in 0..cfg.stem_convs as usize {
        emit(name_idx(&stem, l, ""), LayerKind::ConvBn { k: 3, stride: 1 }, c_in, cfg.stem_channels as usize)?;
        c_in = cfg.stem_channels as usize;
    }
    for s in 0..STAGES {
        let mut c_in = cfg.stage_in(s);
        let w = cfg.stage_widths.get(s).copied().unwrap_or(0) as usize;
        let out = cfg.stage_out(s);
        let blocks = cfg.stage_blocks.get(s).copied().unwrap_or(0) as usize;
        let stage = name2("backbone.stages", s);
        for b in 0..blocks {
            let mut blk = stage;
            blk.push(".blocks.");
            blk.push_u32(b as u32);
            let stride = if b == 0 { 2 } else { 1 };
            let unit = |suffix: &str| {
                let mut n = blk;
                n.push(suffix);
                n
            };
            if b == 0 {
                emit(unit(".downsample"), LayerKind::ConvBn { k: 1, stride: 2 }, c_in, out)?;
            }
            match cfg.block {
                Block::Basic => {
                    emit(unit(".conv1"), LayerKind::ConvBn { k: 3, stride }, c_in, w)?;
                    emit(unit(".conv2"), LayerKind::ConvBn { k: 3, stride: 1 }, w, w)?;
                }
                Block::Bottleneck => {
                    emit(unit(".conv1"), LayerKind::ConvBn { k: 1, stride: 1 }, c_in, w)?;
                    emit(unit(".conv2"), LayerKind::ConvBn { k: 3, stride }, w, w)?;
                    emit(unit(".conv3"), LayerKind::ConvBn { k: 1, stride: 1 }, w, out)?;
                }
            }
            c_in = out;
        }
    }
    let fc = cfg.fpn_channels as usize;
    let h = cfg.head_stage();
    emit(name2("fpn.lateral", STAGES - 1), LayerKind::ConvBn { k: 1, stride: 1 }, cfg.stage_out(STAGES - 1), fc)?;
    for j in (h..STAGES - 1).rev() {
        emit(name2("fpn.up", j), LayerKind::ConvBn { k: 3, stride: 1 }, fc, fc)?;
        emit(name2("fpn.lateral", j), LayerKind::ConvBn { k: 1, stride: 1 }, cfg.stage_out(j), fc)?;
    }
    let hc = cfg.head_channels as usize;
    for (g, grp) in cfg.groups().iter().enumerate() {
        let head = name2("heads", g);
        let mut c_in = fc;
        for t in 0..cfg.head_convs as usize {
            let mut n = head;
            n.push(".tower");
            emit(name_idx(&n, t, ""), LayerKind::ConvBn { k: 3, stride: 1 }, c_in, hc)?;
            c_in = hc;
        }
        let mut cls = head;
        cls.push(".cls");
        emit(cls, LayerKind::ConvBias, c_in, grp.num_classes as usize)?;
        let mut reg = head;
        reg.push(".reg");
        emit(reg, LayerKind::ConvBias, c_in, REG_OUTPUTS)?;
    }
    Ok(())
}

/// A callback over `(tensor name, shape)`.
pub type TensorVisitor<'f> = dyn FnMut(&Name, &[usize]) -> Result<(), Error> + 'f;

/// Calls `f(name, shape)` for every tensor the model file must hold, in layer order.
pub fn for_each_tensor(cfg: &Config, f: &mut TensorVisitor<'_>) -> Result<(), Error> {
    for_each_layer(cfg, &mut |layer| {
        let t = |suffix: &str| {
            let mut n = layer.prefix;
            n.push(suffix);
            n
        };
        let (ci, co) = (layer.c_in, layer.c_out);
        match layer.kind {
            LayerKind::ConvBn { k, .. } => f(&t(".weight"), &[co, ci, k, k])?,
            LayerKind::ConvBias => {
                f(&t(".weight"), &[co, ci, 3, 3])?;
                f(&t(".bias"), &[co])?;
            }
            LayerKind::LinearBn => f(&t(".weight"), &[co, ci])?,
            LayerKind::KpConvBn { kernel_points } => {
                f(&t(".kernel_points"), &[kernel_points, 2])?;
                f(&t(".weight"), &[kernel_points, ci, co])?;
            }
        }
        if layer.kind != LayerKind::ConvBias {
            for s in [".bn.weight", ".bn.bias", ".bn.running_mean", ".bn.running_var"] {
                f(&t(s), &[co])?;
            }
        }
        Ok(())
    })
}

/// Totals of a config's packed weights.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WeightSizes {
    /// Elements of the weight store (type `T`).
    pub weights: usize,
    /// Elements of the f32 store (biases, kernel points).
    pub biases: usize,
    /// Tensors the file must hold.
    pub tensors: usize,
}

/// Sizes of the packed stores, with checked arithmetic.
pub fn weight_sizes(cfg: &Config) -> Result<WeightSizes, Error> {
    let mut s = WeightSizes::default();
    for_each_layer(cfg, &mut |l| {
        s.weights = s.weights.checked_add(l.weight_len()).ok_or_else(Error::overflow)?;
        s.biases = s.biases.checked_add(l.bias_len()).ok_or_else(Error::overflow)?;
        Ok(())
    })?;
    for_each_tensor(cfg, &mut |_, _| {
        s.tensors += 1;
        Ok(())
    })?;
    Ok(s)
}

/// Weight precision of a model file (all `*.weight` tensors agree).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightDtype {
    F32,
    F16,
}

/// Checks every tensor of `st` against `cfg` (presence, shape, finiteness, no extras) and
/// returns the weight precision. Touches no arena; `arena_bytes` and `Detector::new` both run it.
pub fn check(cfg: &Config, st: &SafeTensors<'_>) -> Result<WeightDtype, Error> {
    let mut dtype: Option<Dtype> = None;
    let mut count = 0usize;
    for_each_tensor(cfg, &mut |name, shape| {
        count += 1;
        let t = st.tensor(name.as_str())?;
        if t.shape() != shape {
            return Err(Error::InvalidModel { fault: ModelFault::BadShape, tensor: *name });
        }
        if name.as_str().ends_with(".weight") && !name.as_str().ends_with(".bn.weight") {
            match dtype {
                None => dtype = Some(t.dtype),
                Some(d) if d != t.dtype => {
                    return Err(Error::UnsupportedModel { what: *name });
                }
                Some(_) => {}
            }
        }
        for i in 0..t.numel() {
            let v = t.get_f32(i).ok_or(Error::InvalidModel { fault: ModelFault::BadOffsets, tensor: *name })?;
            if !v.is_finite() {
                return Err(Error::InvalidModel { fault: ModelFault::NonFinite, tensor: *name });
            }
            if name.as_str().ends_with(".running_var") && v < 0.0 {
                return Err(Error::InvalidModel { fault: ModelFault::NonFinite, tensor: *name });
            }
        }
        Ok(())
    })?;
    if st.len() != count {
        // Name the first tensor of the file that the config does not use.
        for i in 0..st.len() {
            let Some((key, _)) = st.tensor_at(i) else { continue };
            let mut found = false;
            for_each_tensor(cfg, &mut |name, _| {
                found |= key.str_eq(name.as_str());
                Ok(())
            })?;
            if !found {
                let mut buf = [0u8; crate::error::MAX_NAME_BYTES];
                let n = key.copy_str(&mut buf).unwrap_or(0);
                let s = core::str::from_utf8(buf.get(..n).unwrap_or(&[])).unwrap_or("?");
                return Err(Error::model(ModelFault::UnexpectedTensor, s));
            }
        }
        return Err(Error::model(ModelFault::UnexpectedTensor, "(duplicate tensor)"));
    }
    Ok(match dtype {
        Some(Dtype::F16) => WeightDtype::F16,
        _ => WeightDtype::F32,
    })
}

fn tensor_of<'m>(st: &SafeTensors<'m>, layer: &Layer, suffix: &str) -> Result<TensorInfo<'m>, Error> {
    let mut n = layer.prefix;
    n.push(suffix);
    st.tensor(n.as_str())
}

/// Folds BatchNorm and writes every layer's weights into `w` and biases / kernel points into
/// `b`, in execution order. Expects `check` to have passed; still never panics.
pub fn pack<T: Elem>(cfg: &Config, st: &SafeTensors<'_>, w: &mut [T], b: &mut [f32]) -> Result<(), Error> {
    let mut wo = 0usize;
    let mut bo = 0usize;
    let eps = cfg.bn_eps;
    for_each_layer(cfg, &mut |layer| {
        let weight = tensor_of(st, layer, ".weight")?;
        let wl = layer.weight_len();
        let bl = layer.bias_len();
        let (Some(wdst), Some(bdst)) = (w.get_mut(wo..wo + wl), b.get_mut(bo..bo + bl)) else {
            return Err(Error::model(ModelFault::BadShape, layer.prefix.as_str()));
        };
        wo += wl;
        bo += bl;
        let co = layer.c_out;
        if layer.kind == LayerKind::ConvBias {
            let bias = tensor_of(st, layer, ".bias")?;
            for (i, d) in wdst.iter_mut().enumerate() {
                *d = T::from_f32(weight.get_f32(i).unwrap_or(0.0));
            }
            for (i, d) in bdst.iter_mut().enumerate() {
                *d = bias.get_f32(i).unwrap_or(0.0);
            }
            return Ok(());
        }
        let g = tensor_of(st, layer, ".bn.weight")?;
        let beta = tensor_of(st, layer, ".bn.bias")?;
        let mean = tensor_of(st, layer, ".bn.running_mean")?;
        let var = tensor_of(st, layer, ".bn.running_var")?;
        let scale = |c: usize| {
            let gv = g.get_f32(c).unwrap_or(0.0);
            let vv = var.get_f32(c).unwrap_or(1.0);
            gv / libm::sqrtf(vv + eps)
        };
        // Output channel of weight element i in the file's layout.
        let kp = match layer.kind {
            LayerKind::KpConvBn { kernel_points } => Some(kernel_points),
            _ => None,
        };
        let per_out = wl.checked_div(co).unwrap_or(0);
        for (i, d) in wdst.iter_mut().enumerate() {
            let c = if kp.is_some() { i % co.max(1) } else { i / per_out.max(1) };
            *d = T::from_f32(weight.get_f32(i).unwrap_or(0.0) * scale(c));
        }
        for c in 0..co {
            if let Some(d) = bdst.get_mut(c) {
                *d = beta.get_f32(c).unwrap_or(0.0) - mean.get_f32(c).unwrap_or(0.0) * scale(c);
            }
        }
        if let Some(kpn) = kp {
            let pts = tensor_of(st, layer, ".kernel_points")?;
            for i in 0..2 * kpn {
                if let Some(d) = bdst.get_mut(co + i) {
                    *d = pts.get_f32(i).unwrap_or(0.0);
                }
            }
        }
        Ok(())
    })
}

/// Reads the packed weights back in execution order (the forward pass's side of [`pack`]).
pub struct WeightCursor<'w, T> {
    w: &'w [T],
    b: &'w [f32],
}

/// One layer's packed weights.
#[derive(Clone, Copy)]
pub struct Packed<'w, T> {
    pub w: &'w [T],
    pub bias: &'w [f32],
    pub kernel_points: &'w [f32],
    pub c_in: usize,
    pub c_out: usize,
}

impl<'w, T: Elem> WeightCursor<'w, T> {
    pub fn new(w: &'w [T], b: &'w [f32]) -> Self {
        WeightCursor { w, b }
    }

    /// Takes the next layer, which must have `c_in` → `c_out` and `wlen` weights and `kp` kernel points.
    pub fn take(&mut self, c_in: usize, c_out: usize, wlen: usize, kp: usize) -> Result<Packed<'w, T>, Error> {
        let bad = || Error::model(ModelFault::BadShape, "packed weights (internal layout)");
        if self.w.len() < wlen || self.b.len() < c_out + 2 * kp {
            return Err(bad());
        }
        let (w, rest) = self.w.split_at(wlen);
        self.w = rest;
        let (bias, rest) = self.b.split_at(c_out);
        let (kernel_points, rest) = rest.split_at(2 * kp);
        self.b = rest;
        Ok(Packed { w, bias, kernel_points, c_in, c_out })
    }

    /// Next conv (k×k) layer.
    pub fn conv(&mut self, c_in: usize, c_out: usize, k: usize) -> Result<Packed<'w, T>, Error> {
        self.take(c_in, c_out, c_out * c_in * k * k, 0)
    }
    /// Next linear layer.
    pub fn linear(&mut self, c_in: usize, c_out: usize) -> Result<Packed<'w, T>, Error> {
        self.take(c_in, c_out, c_out * c_in, 0)
    }
    /// Next KPConv layer.
    pub fn kpconv(&mut self, c_in: usize, c_out: usize, k: usize) -> Result<Packed<'w, T>, Error> {
        self.take(c_in, c_out, k * c_in * c_out, k)
    }
}
