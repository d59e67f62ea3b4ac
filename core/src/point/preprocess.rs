//! The optional preprocessing of KPPillars / KPPillarsBEV (SPEC 4): KPConv layers on all
//! points (queries = supports), each KPConv → BN → ReLU, no residual; the result is appended to
//! the normalised raw features: `[raw 5 ‖ 64]`.

use crate::error::{prefix, Error};
use crate::grid::neighbors::RadiusIndex;
use crate::model::config::{Preprocess, RAW_FEATURES};
use crate::model::plan::Part;
use crate::model::weights::WeightCursor;
use crate::num::Elem;
use crate::par::split_rows;
use crate::point::kpconv::{kpconv_at, Rows};
use crate::point::scratch::{Scratch, Second};

/// Scratch of the preprocessing: the layers' ping-pong outputs and the calling thread's
/// point-loop scratch (its neighbour query and KPConv accumulators).
pub struct PreBuffers<'b, T> {
    pub ping: &'b mut [T],
    pub pong: &'b mut [T],
    pub scratch: Scratch<'b, T>,
}

/// Runs the layers over `n` points; `feat` has `stride` columns, the raw features in the
/// first 5, and receives the output in columns `5 .. 5 + channels`. Returns the number of
/// truncated neighbour lists (counted in the first layer). With `second`, each layer's loop
/// over the points runs as two halves at once.
#[allow(clippy::too_many_arguments)]
pub fn preprocess<T: Elem>(
    p: &Preprocess,
    index: &RadiusIndex<'_>,
    pos: &[f32],
    n: usize,
    feat: &mut [T],
    stride: usize,
    weights: &mut WeightCursor<'_, '_, T>,
    buf: PreBuffers<'_, T>,
    second: Option<Second<'_, T>>,
) -> Result<u32, Error> {
    let c = p.channels as usize;
    let PreBuffers { ping, pong, scratch: mut first } = buf;
    let (fork, mut other) = match second {
        Some(s) => (Some(s.fork), Some(s.scratch)),
        None => (None, None),
    };
    let mut truncated = 0u32;
    let mut c_in = RAW_FEATURES;
    for l in 0..p.layers as usize {
        let layer = weights.take(Part::Preprocess { layer: l as u8 }, c_in, c)?;
        let (src, dst): (Rows<'_, T>, &mut [T]) = if l == 0 {
            (Rows { data: feat, stride, offset: 0, channels: RAW_FEATURES }, &mut *ping)
        } else if l % 2 == 1 {
            (Rows { data: ping, stride: c, offset: 0, channels: c }, &mut *pong)
        } else {
            (Rows { data: pong, stride: c, offset: 0, channels: c }, &mut *ping)
        };
        let rows = |r: core::ops::Range<usize>, sc: &mut Scratch<'_, T>, out: &mut [T]| -> u32 {
            let (start, mut truncated) = (r.start, 0);
            for i in r {
                let Some(q) = pos.get(2 * i..2 * i + 2) else { break };
                let q = [q[0], q[1]];
                let (k, trunc) = index.query(pos, q, sc.cand, sc.nb);
                truncated += trunc as u32;
                let j = i - start;
                let Some(o) = out.get_mut(j * c..j * c + c) else { break };
                let nb = prefix(sc.nb, k, "RadiusIndex::query: count beyond its output");
                kpconv_at(q, nb, pos, src, &layer, p.rho_k, sc.acc, o);
            }
            truncated
        };
        let dst = dst
            .get_mut(..n * c)
            .ok_or_else(|| Error::internal("preprocess: layer output shorter than n x channels"))?;
        let t = split_rows(n, c, &mut first, fork.zip(other.as_mut()), dst, &rows);
        if l == 0 {
            truncated += t;
        }
        c_in = c;
    }
    let last: &[T] = if p.layers % 2 == 1 { ping } else { pong };
    for i in 0..n {
        let (Some(s), Some(d)) =
            (last.get(i * c..i * c + c), feat.get_mut(i * stride + RAW_FEATURES..i * stride + RAW_FEATURES + c))
        else {
            break;
        };
        d.copy_from_slice(s);
    }
    Ok(truncated)
}
