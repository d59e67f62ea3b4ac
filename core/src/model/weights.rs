//! A model file's tensors checked against the plan's layers; BatchNorm folded and the weights
//! packed into the arena at the places the plan gives; the packed weights read back by layer.
//!
//! The layers themselves (names, shapes, order, offsets) come from [`Plan`], the one
//! description of the network: the checks, the packing, the executors and the host-side
//! writers all read it.

use crate::error::{prefix, Error, ModelFault, Name};
use crate::model::config::Config;
use crate::model::plan::{ConvOp, Part, Plan};
pub use crate::model::plan::{Layer, LayerKind};
use crate::model::safetensors::{Cursor, Dtype, SafeTensors, TensorInfo};
use crate::num::Elem;

/// A callback over `(tensor name, shape)`.
pub type TensorVisitor<'f> = dyn FnMut(&Name, &[usize]) -> Result<(), Error> + 'f;

/// Calls `f(name, shape)` for every tensor the model file must hold, in layer order.
pub fn for_each_tensor(plan: &Plan, f: &mut TensorVisitor<'_>) -> Result<(), Error> {
    for layer in plan.layers() {
        let prefix = layer.prefix();
        let t = |suffix: &str| {
            let mut n = prefix;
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
    }
    Ok(())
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

/// Sizes of the packed stores of `plan`.
pub fn weight_sizes(plan: &Plan) -> Result<WeightSizes, Error> {
    let mut s = WeightSizes { weights: plan.weight_len(), biases: plan.bias_len(), tensors: 0 };
    for_each_tensor(plan, &mut |_, _| {
        s.tensors += 1;
        Ok(())
    })?;
    Ok(s)
}

/// Weight precision of a model file (all `*.weight` tensors agree).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightDtype {
    /// f32 weights.
    F32,
    /// f16 weights (the detector then stores its grids and point features as f16 too).
    F16,
}

/// Checks every tensor of `st` against `cfg` (presence, shape, finiteness, no extras), and
/// that the values BatchNorm folding gives are finite in the weight precision, which it
/// returns. Touches no arena; `arena_bytes` and `Detector::new` both run it.
pub fn check(cfg: &Config, plan: &Plan, st: &SafeTensors<'_>) -> Result<WeightDtype, Error> {
    let eps = cfg.bn_eps;
    let mut dtype: Option<Dtype> = None;
    let mut count = 0usize;
    // Lookups in the plan's order: a file written in that order (`train/`'s export) is read
    // once per pass, not once per tensor.
    let mut cur = Cursor::default();
    for_each_tensor(plan, &mut |name, shape| {
        count += 1;
        let t = st.tensor_near(name.as_str(), &mut cur)?;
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
        let variance = name.as_str().ends_with(".running_var");
        for i in 0..t.numel() {
            let v = t.get_f32(i).ok_or(Error::InvalidModel { fault: ModelFault::BadOffsets, tensor: *name })?;
            if !v.is_finite() {
                return Err(Error::InvalidModel { fault: ModelFault::NonFinite, tensor: *name });
            }
            if variance && v < 0.0 {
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
            for_each_tensor(plan, &mut |name, _| {
                found |= key.str_eq(name.as_str());
                Ok(())
            })?;
            if !found {
                let mut buf = [0u8; crate::error::MAX_NAME_BYTES];
                let n = key.copy_str(&mut buf).unwrap_or(0);
                let s = core::str::from_utf8(prefix(&buf, n, "check: a name longer than its buffer")).unwrap_or("?");
                return Err(Error::model(ModelFault::UnexpectedTensor, s));
            }
        }
        return Err(Error::model(ModelFault::UnexpectedTensor, "(duplicate tensor)"));
    }
    let dtype = match dtype {
        Some(Dtype::F16) => WeightDtype::F16,
        _ => WeightDtype::F32,
    };
    // The folded values too, so that `arena_bytes` and `Detector::new` (whose `pack` folds the
    // same way) accept the same files.
    let mut cur = Cursor::default();
    for layer in plan.layers() {
        match dtype {
            WeightDtype::F32 => fold::<f32>(eps, layer, st, &mut cur, &mut |_, _| {}, &mut |_, _| {})?,
            WeightDtype::F16 => fold::<half::f16>(eps, layer, st, &mut cur, &mut |_, _| {}, &mut |_, _| {})?,
        }
    }
    Ok(dtype)
}

fn tensor_of<'m>(st: &SafeTensors<'m>, cur: &mut Cursor, layer: &Layer, suffix: &str) -> Result<TensorInfo<'m>, Error> {
    let mut n = layer.prefix();
    n.push(suffix);
    st.tensor_near(n.as_str(), cur)
}

/// FNV-1a's 64-bit offset basis and prime: the weights id's hash.
const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// One step of the weights id: a packed value's f32 bits, FNV-1a style (one word a step).
fn mix(h: u64, v: f32) -> u64 {
    (h ^ u64::from(v.to_bits())).wrapping_mul(FNV_PRIME)
}

/// Folds BatchNorm and writes every layer's weights into `w` and biases / kernel points into
/// `b`, at the plan's offsets. Expects `check` to have passed (which folds the same way, so
/// no folded value is non-finite here); still never panics. `w` or `b` shorter than the
/// plan's stores is `Internal` (the arena is carved from the same plan).
///
/// Returns the weights id: a hash of every packed value (widened to f32) in packing order.
/// It is the same wherever one file is packed (the detector, a backend holding its own
/// copy), so [`crate::Backbone::weights_id`] can tell another file's weights from this one's.
pub fn pack<T: Elem>(
    cfg: &Config,
    plan: &Plan,
    st: &SafeTensors<'_>,
    w: &mut [T],
    b: &mut [f32],
) -> Result<u64, Error> {
    let (mut hw, mut hb) = (FNV_OFFSET, FNV_OFFSET);
    let mut cur = Cursor::default();
    for layer in plan.layers() {
        let (wo, bo) = (layer.w_off, layer.b_off);
        let (wl, bl) = (layer.weight_len(), layer.bias_len());
        let (Some(wdst), Some(bdst)) = (w.get_mut(wo..wo + wl), b.get_mut(bo..bo + bl)) else {
            return Err(Error::internal("pack: weight stores shorter than the plan"));
        };
        fold::<T>(
            cfg.bn_eps,
            layer,
            st,
            &mut cur,
            &mut |i, v| {
                hw = mix(hw, v.to_f32());
                if let Some(d) = wdst.get_mut(i) {
                    *d = v;
                }
            },
            &mut |i, v| {
                hb = mix(hb, v);
                if let Some(d) = bdst.get_mut(i) {
                    *d = v;
                }
            },
        )?;
    }
    Ok(hw ^ hb.rotate_left(32))
}

/// `layer`'s packed values, BatchNorm folded in: `w(i, v)` for packed weight `i` (rounded to
/// `T`), `b(i, v)` for its bias `i < c_out` and then its kernel points. A folded value that is
/// not finite in `T` (e.g. a tiny BN variance, or F32 weights that overflow F16) is
/// `InvalidModel { fault: NonFinite }` naming the layer's `.weight` or `.bn.bias`: the file's
/// values are finite (`check`), the detector's must be too, so no input turns them into NaN
/// detections.
fn fold<T: Elem>(
    eps: f32,
    layer: &Layer,
    st: &SafeTensors<'_>,
    cur: &mut Cursor,
    w: &mut dyn FnMut(usize, T),
    b: &mut dyn FnMut(usize, f32),
) -> Result<(), Error> {
    let finite = |v: f32, suffix: &str| {
        if v.is_finite() {
            Ok(v)
        } else {
            let mut n = layer.prefix();
            n.push(suffix);
            Err(Error::model(ModelFault::NonFinite, n.as_str()))
        }
    };
    // In `for_each_tensor`'s order (a KPConv's points first), as the files list them.
    let points = match layer.kind {
        LayerKind::KpConvBn { kernel_points } => Some((tensor_of(st, cur, layer, ".kernel_points")?, kernel_points)),
        _ => None,
    };
    let weight = tensor_of(st, cur, layer, ".weight")?;
    let (wl, bl, co) = (layer.weight_len(), layer.bias_len(), layer.c_out);
    if layer.kind == LayerKind::ConvBias {
        let bias = tensor_of(st, cur, layer, ".bias")?;
        for i in 0..wl {
            let v = T::from_f32(weight.get_f32(i).unwrap_or(0.0));
            finite(v.to_f32(), ".weight")?;
            w(i, v);
        }
        for i in 0..bl {
            b(i, bias.get_f32(i).unwrap_or(0.0));
        }
        return Ok(());
    }
    let g = tensor_of(st, cur, layer, ".bn.weight")?;
    let beta = tensor_of(st, cur, layer, ".bn.bias")?;
    let mean = tensor_of(st, cur, layer, ".bn.running_mean")?;
    let var = tensor_of(st, cur, layer, ".bn.running_var")?;
    let scale = |c: usize| {
        let gv = g.get_f32(c).unwrap_or(0.0);
        let vv = var.get_f32(c).unwrap_or(1.0);
        gv / libm::sqrtf(vv + eps)
    };
    let (per_out, co1) = (wl.checked_div(co).unwrap_or(0), co.max(1));
    for i in 0..wl {
        // The file's element for packed element i, and its output channel. A Linear's
        // weights are stored transposed, `[c_in, c_out]`, so that its outputs are computed
        // side by side (`nn/linear.rs`); the others keep the file's layout.
        let (src, c) = match layer.kind {
            LayerKind::LinearBn => ((i % co1) * per_out + i / co1, i % co1),
            LayerKind::KpConvBn { .. } => (i, i % co1),
            _ => (i, i / per_out.max(1)),
        };
        let v = T::from_f32(weight.get_f32(src).unwrap_or(0.0) * scale(c));
        finite(v.to_f32(), ".weight")?;
        w(i, v);
    }
    for c in 0..co {
        b(c, finite(beta.get_f32(c).unwrap_or(0.0) - mean.get_f32(c).unwrap_or(0.0) * scale(c), ".bn.bias")?);
    }
    if let Some((pts, kernel_points)) = points {
        for i in 0..2 * kernel_points {
            b(co + i, pts.get_f32(i).unwrap_or(0.0));
        }
    }
    Ok(())
}

/// One layer's packed weights (several consecutive layers read as one: a head's fused
/// classification + regression conv).
#[derive(Clone, Copy)]
pub struct Packed<'w, T> {
    /// Folded weights in the file's layout, except a Linear's: transposed, `[c_in, c_out]`
    /// (`pack`).
    pub w: &'w [T],
    /// Folded bias, one per output channel.
    pub bias: &'w [f32],
    /// A KPConv's kernel points `[K, 2]` (empty for the others).
    pub kernel_points: &'w [f32],
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
}

/// The packed stores of a plan, read by layer.
#[derive(Clone, Copy)]
pub struct Weights<'w, T> {
    w: &'w [T],
    b: &'w [f32],
}

impl<'w, T: Elem> Weights<'w, T> {
    /// The stores [`pack`] filled.
    pub fn new(w: &'w [T], b: &'w [f32]) -> Self {
        Weights { w, b }
    }

    /// The weights of `layers` (consecutive in the stores), as one layer of their summed output
    /// channels. `Internal` if the stores are shorter than the plan says.
    fn span(&self, layers: &[Layer]) -> Result<Packed<'w, T>, Error> {
        let (Some(first), Some(last)) = (layers.first(), layers.last()) else {
            return Err(Error::internal("weights: an op without layers"));
        };
        let c_out = layers.iter().map(|l| l.c_out).sum();
        let kp = 2 * first.kernel_points();
        let w = self.w.get(first.w_off..last.w_off + last.weight_len());
        let bias = self.b.get(first.b_off..first.b_off + c_out);
        let points = self.b.get(first.b_off + first.c_out..first.b_off + first.c_out + kp);
        match (w, bias, points) {
            (Some(w), Some(bias), Some(kernel_points)) => {
                Ok(Packed { w, bias, kernel_points, c_in: first.c_in, c_out })
            }
            _ => Err(Error::internal("weights: stores shorter than the plan")),
        }
    }

    /// The weights of a conv op of `plan`. The layers must be convs of the op's window, stride
    /// and input width whose output widths sum to the op's (else `Internal`: the op and the
    /// layer list disagree).
    pub fn conv(&self, plan: &Plan, op: &ConvOp) -> Result<Packed<'w, T>, Error> {
        let layers = plan.layers().get(op.layer..op.layer + op.layers).unwrap_or(&[]);
        let fits = |l: &Layer| {
            let stride = match l.kind {
                LayerKind::ConvBn { stride, .. } => stride,
                LayerKind::ConvBias => 1,
                _ => 0,
            };
            l.window() == op.k && stride == op.stride && l.c_in == op.c_in
        };
        let summed: usize = layers.iter().map(|l| l.c_out).sum();
        if layers.len() != op.layers || !layers.iter().all(fits) || summed != op.c_out {
            return Err(Error::internal("weights: a conv op and its layers disagree"));
        }
        self.span(layers)
    }
}

/// Hands out the point stages' layers (preprocessing, renderers) in the plan's order, each
/// checked against what the stage asks for: its part (hence its tensor names) and widths.
pub struct WeightCursor<'p, 'w, T> {
    weights: Weights<'w, T>,
    layers: &'p [Layer],
}

impl<'p, 'w, T: Elem> WeightCursor<'p, 'w, T> {
    /// The point layers of `plan` over its packed stores.
    pub fn new(plan: &'p Plan, weights: Weights<'w, T>) -> Self {
        WeightCursor { weights, layers: plan.point_layers() }
    }

    /// The next layer, which must be `part` with `c_in` → `c_out` (else `Internal`: a stage
    /// asked for a layer the plan has elsewhere, e.g. two layers of equal size swapped).
    pub fn take(&mut self, part: Part, c_in: usize, c_out: usize) -> Result<Packed<'w, T>, Error> {
        let Some((next, rest)) = self.layers.split_first() else {
            return Err(Error::internal("weights: a stage asked for more layers than the plan has"));
        };
        if next.part != part || next.c_in != c_in || next.c_out != c_out {
            return Err(Error::internal("weights: a stage asked for a layer the plan has elsewhere"));
        }
        self.layers = rest;
        self.weights.span(core::slice::from_ref(next))
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::model::config::{GridKind, Preset, Size};
    use crate::model::plan::Op;
    use std::vec;

    fn kpbev_ss() -> (Config, Plan) {
        let cfg = Config::preset(Preset::KpbevSs, GridKind::Astyx, Size::Compact);
        let plan = Plan::new(&cfg).unwrap();
        (cfg, plan)
    }

    /// `TENSORS_PER_LAYER` is the most any layer of any preset has, and some layer has it; so
    /// `MAX_TENSORS` is a bound every valid file keeps.
    #[test]
    fn tensors_per_layer_bounds_every_preset() {
        use crate::model::plan::TENSORS_PER_LAYER;
        use crate::model::safetensors::MAX_TENSORS;
        use std::string::{String, ToString};
        use std::vec::Vec;
        let mut most = 0;
        for p in Preset::ALL {
            for size in [Size::Compact, Size::Paper] {
                let plan = Plan::new(&Config::preset(p, GridKind::Nuscenes, size)).unwrap();
                // `for_each_tensor` visits the layers in order: each name starts with its
                // layer's prefix and a dot.
                let prefixes: Vec<String> =
                    plan.layers().iter().map(|l| l.prefix().as_str().to_string() + ".").collect();
                let mut per_layer = vec![0usize; prefixes.len()];
                let (mut at, mut all) = (0, 0);
                for_each_tensor(&plan, &mut |name, _| {
                    while !name.as_str().starts_with(&prefixes[at]) {
                        at += 1;
                    }
                    per_layer[at] += 1;
                    all += 1;
                    Ok(())
                })
                .unwrap();
                assert!(per_layer.iter().all(|&n| n > 0), "{p:?} {size:?}: a layer without tensors");
                most = most.max(per_layer.iter().copied().max().unwrap_or(0));
                assert!(all <= MAX_TENSORS, "{p:?} {size:?}: {all}");
            }
        }
        assert_eq!(most, TENSORS_PER_LAYER);
    }

    #[test]
    fn the_cursor_hands_out_the_layers_a_stage_asks_for() {
        let (cfg, plan) = kpbev_ss();
        let (w, b) = (vec![0f32; plan.weight_len()], vec![0f32; plan.bias_len()]);
        let mut wc = WeightCursor::new(&plan, Weights::new(&w, &b));
        let (cp, rc) = (cfg.point_channels(), cfg.render_channels as usize);
        let l1 = wc.take(Part::KpbevLinear1 { scale: 0 }, cp + 7, rc).unwrap();
        assert_eq!((l1.w.len(), l1.bias.len(), l1.kernel_points.len()), ((cp + 7) * rc, rc, 0));
        let kp = wc.take(Part::KpbevKpConv { scale: 0 }, rc, rc).unwrap();
        let k = cfg.kernel_points as usize;
        assert_eq!((kp.w.len(), kp.kernel_points.len()), (k * rc * rc, 2 * k));
    }

    /// A stage that takes the wrong layer (here: the KPConv before the first linear layer) is
    /// stopped, in debug by the invariant's `debug_assert!`, in release by `Internal`.
    #[test]
    #[cfg_attr(debug_assertions, should_panic(expected = "internal invariant"))]
    fn a_stage_asking_for_another_layer_is_an_internal_error() {
        let (cfg, plan) = kpbev_ss();
        let (w, b) = (vec![0f32; plan.weight_len()], vec![0f32; plan.bias_len()]);
        let mut wc = WeightCursor::new(&plan, Weights::new(&w, &b));
        let rc = cfg.render_channels as usize;
        let got = wc.take(Part::KpbevKpConv { scale: 0 }, rc, rc);
        assert!(matches!(got, Err(Error::Internal { .. })));
    }

    /// A conv op pointing at a layer of another shape is refused the same way.
    #[test]
    #[cfg_attr(debug_assertions, should_panic(expected = "internal invariant"))]
    fn a_conv_op_on_the_wrong_layer_is_an_internal_error() {
        let (_, plan) = kpbev_ss();
        let (w, b) = (vec![0f32; plan.weight_len()], vec![0f32; plan.bias_len()]);
        let weights = Weights::new(&w, &b);
        let Some(Op::Conv(mut c)) = plan.ops().first().copied() else { panic!("the stem conv comes first") };
        assert!(weights.conv(&plan, &c).is_ok());
        c.layer += 1; // the downsample 1×1 of stage 0, not a 3×3 of these widths
        assert!(matches!(weights.conv(&plan, &c), Err(Error::Internal { .. })));
    }
}
