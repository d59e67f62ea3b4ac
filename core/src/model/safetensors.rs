//! The safetensors container (see `docs/model-format.md`): an 8-byte little-endian header
//! length `n`, `n` bytes of a JSON object, then the tensor data. Read in place, at any
//! alignment, with no allocation; [`SafeTensors::parse`] validates every entry once, later
//! lookups rescan the header (linear per call).

use core::cmp::Ordering;

use crate::error::{prefix, prefix_mut, Error, ModelFault, Name, MAX_NAME_BYTES};
use crate::model::json::{JsonDoc, JsonKind, JsonValue};
use crate::model::plan::{MAX_LAYERS, TENSORS_PER_LAYER};

/// Longest header accepted, in bytes.
pub const MAX_HEADER_BYTES: u64 = 16 << 20;
/// Most tensors a file may hold: as many as the largest plan needs. A bound on the header
/// passes of the no-alloc duplicate and overlap checks (one per [`KEY_CHUNK`] / [`CHUNK`]
/// tensors), so that a hostile header costs at most a dozen passes at init.
pub const MAX_TENSORS: usize = MAX_LAYERS * TENSORS_PER_LAYER;
/// Most `__metadata__` entries.
pub const MAX_METADATA: usize = 1024;
/// Most dimensions of a tensor.
pub const MAX_DIMS: usize = 4;

/// Ranges held at once by the no-alloc overlap check (2 KiB of stack on 64-bit targets): a
/// file whose tensors are not in offset order takes one header pass per `CHUNK` tensors.
const CHUNK: usize = 128;
/// Keys held at once by the duplicate check (2 KiB of stack): a file whose names are not in
/// increasing order takes one header pass per `KEY_CHUNK` names.
const KEY_CHUNK: usize = 256;

const METADATA: &str = "__metadata__";

/// The element types the core reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    F32,
    F16,
}

impl Dtype {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            Dtype::F32 => 4,
            Dtype::F16 => 2,
        }
    }
}

/// One tensor: its dtype, shape and data bytes (little-endian, any alignment).
#[derive(Clone, Copy)]
pub struct TensorInfo<'m> {
    pub dtype: Dtype,
    /// The first `ndim` entries are the shape; the rest are 1.
    pub shape: [usize; MAX_DIMS],
    pub ndim: usize,
    /// Exactly `numel() * dtype.size()` bytes for a parsed tensor.
    pub data: &'m [u8],
}

impl TensorInfo<'_> {
    /// Elements: the product of the shape (0 if it overflows).
    pub fn numel(&self) -> usize {
        self.shape().iter().try_fold(1usize, |acc, &d| acc.checked_mul(d)).unwrap_or(0)
    }

    /// The shape (`ndim` dimensions, at most [`MAX_DIMS`]).
    pub fn shape(&self) -> &[usize] {
        self.shape.split_at(self.ndim.min(MAX_DIMS)).0
    }

    /// Element `i` as `f32` (F16 widened exactly); `None` out of range.
    pub fn get_f32(&self, i: usize) -> Option<f32> {
        if i >= self.numel() {
            return None;
        }
        match self.dtype {
            Dtype::F32 => {
                let at = i.checked_mul(4)?;
                let b = self.data.get(at..at.checked_add(4)?)?;
                Some(f32::from_le_bytes(b.try_into().ok()?))
            }
            Dtype::F16 => {
                let at = i.checked_mul(2)?;
                let b = self.data.get(at..at.checked_add(2)?)?;
                Some(half::f16::from_bits(u16::from_le_bytes(b.try_into().ok()?)).to_f32())
            }
        }
    }
}

/// Entries [`SafeTensors::tensor_near`] tries after its cursor before it scans from the start.
const LOOKAHEAD: usize = 8;

/// Where the last [`SafeTensors::tensor_near`] lookup found its tensor, in which header.
#[derive(Clone, Copy, Default)]
pub(crate) struct Cursor {
    at: Option<((usize, usize), usize)>,
}

/// A parsed safetensors file: the validated header and the data section.
#[derive(Clone, Copy)]
pub struct SafeTensors<'m> {
    header: JsonValue<'m>,
    data: &'m [u8],
    count: usize,
}

/// A tensor name as an error `Name` (decoded, cut to [`MAX_NAME_BYTES`] at a character
/// boundary).
fn key_name(key: &JsonValue<'_>) -> Name {
    let mut buf = [0u8; MAX_NAME_BYTES];
    let n = key.copy_str_prefix(&mut buf).unwrap_or(0);
    let bytes = prefix(&buf, n, "copy_str_prefix: count beyond its buffer");
    let s = match core::str::from_utf8(bytes) {
        Ok(s) => s,
        // The longest valid prefix (a cut inside a character, or invalid bytes of the file).
        Err(e) => core::str::from_utf8(bytes.split_at(e.valid_up_to().min(bytes.len())).0).unwrap_or(""),
    };
    Name::new(s)
}

fn fault(fault: ModelFault, key: &JsonValue<'_>) -> Error {
    Error::InvalidModel { fault, tensor: key_name(key) }
}

/// A JSON number as a `usize`: `Err(BadHeader)` if not a non-negative integer, `Err(BadOffsets)`
/// if it does not fit (it cannot then lie in the file).
fn json_usize(v: Option<JsonValue<'_>>, key: &JsonValue<'_>) -> Result<usize, Error> {
    let n = v.and_then(|v| v.as_u64()).ok_or_else(|| fault(ModelFault::BadHeader, key))?;
    usize::try_from(n).map_err(|_| fault(ModelFault::BadOffsets, key))
}

/// Parses one tensor entry; returns it and its data range within the data section.
fn parse_entry<'m>(
    key: &JsonValue<'m>,
    v: &JsonValue<'m>,
    data: &'m [u8],
) -> Result<(TensorInfo<'m>, (usize, usize)), Error> {
    let header = || fault(ModelFault::BadHeader, key);
    if v.kind() != JsonKind::Object {
        return Err(header());
    }
    let dt = v.get("dtype").filter(|d| d.kind() == JsonKind::String).ok_or_else(header)?;
    let dtype = if dt.str_eq("F32") {
        Dtype::F32
    } else if dt.str_eq("F16") {
        Dtype::F16
    } else {
        return Err(fault(ModelFault::BadDtype, key));
    };
    let sv = v.get("shape").filter(|s| s.kind() == JsonKind::Array).ok_or_else(header)?;
    let ndim = sv.len();
    if ndim == 0 || ndim > MAX_DIMS {
        return Err(header());
    }
    let mut shape = [1usize; MAX_DIMS];
    for (i, d) in shape.iter_mut().enumerate().take(ndim) {
        *d = json_usize(sv.index(i), key)?;
    }
    let ov = v.get("data_offsets").filter(|o| o.kind() == JsonKind::Array && o.len() == 2).ok_or_else(header)?;
    let begin = json_usize(ov.index(0), key)?;
    let end = json_usize(ov.index(1), key)?;
    let info = TensorInfo { dtype, shape, ndim, data: &[] };
    let bytes = shape
        .iter()
        .take(ndim)
        .try_fold(dtype.size(), |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| fault(ModelFault::BadOffsets, key))?;
    if begin > end || end - begin != bytes {
        return Err(fault(ModelFault::BadOffsets, key));
    }
    let bytes = data.get(begin..end).ok_or_else(|| fault(ModelFault::BadOffsets, key))?;
    Ok((TensorInfo { data: bytes, ..info }, (begin, end)))
}

/// `__metadata__`: an object of strings, at most [`MAX_METADATA`] entries, keys unique.
fn check_metadata(meta: &JsonValue<'_>) -> Result<(), Error> {
    let bad = || Error::model(ModelFault::BadHeader, METADATA);
    if meta.kind() != JsonKind::Object {
        return Err(bad());
    }
    let mut count = 0usize;
    for (_, v) in meta.entries() {
        count += 1;
        if count > MAX_METADATA {
            return Err(Error::unsupported("more safetensors metadata entries than MAX_METADATA"));
        }
        if v.kind() != JsonKind::String {
            return Err(bad());
        }
    }
    match unique_keys(meta, count, |_| true) {
        Ok(()) => Ok(()),
        Err(_) => Err(bad()),
    }
}

/// Checks that the keys of `obj`'s entries for which `keep` holds (`count` of them) are
/// distinct after decoding; `Err(key)` names a repeated one. One pass if they are in strictly
/// increasing order, else one pass per [`KEY_CHUNK`] keys (sorted, then binary-searched).
fn unique_keys<'m>(
    obj: &JsonValue<'m>,
    count: usize,
    keep: impl Fn(&JsonValue<'m>) -> bool,
) -> Result<(), JsonValue<'m>> {
    let keys = || obj.entries().map(|(k, _)| k).filter(|k| keep(k));
    let mut sorted = true;
    let mut prev: Option<JsonValue<'m>> = None;
    for k in keys() {
        if prev.is_some_and(|p| p.str_cmp(&k) != Ordering::Less) {
            sorted = false;
            break;
        }
        prev = Some(k);
    }
    if sorted {
        return Ok(());
    }
    // Spans of keys: the header is at most 16 MiB, so offsets fit a `u32`.
    let mut buf = [(0u32, 0u32); KEY_CHUNK];
    let span32 = |k: &JsonValue<'_>| {
        let (a, b) = k.span();
        (u32::try_from(a).unwrap_or(u32::MAX), u32::try_from(b).unwrap_or(u32::MAX))
    };
    for pass in 0..count.div_ceil(KEY_CHUNK) {
        let first = pass * KEY_CHUNK;
        let mut n = 0;
        for (slot, k) in buf.iter_mut().zip(keys().skip(first)) {
            *slot = span32(&k);
            n += 1;
        }
        let chunk = prefix_mut(&mut buf, n, "unique_keys: more keys than the chunk holds");
        let value = |s: &(u32, u32)| obj.with_span(s.0 as usize, s.1 as usize);
        chunk.sort_unstable_by(|a, b| value(a).str_cmp(&value(b)));
        for pair in chunk.windows(2) {
            if let [a, b] = pair {
                if value(a).str_cmp(&value(b)) == Ordering::Equal {
                    return Err(value(b));
                }
            }
        }
        for k in keys().skip(first + n) {
            if chunk.binary_search_by(|s| value(s).str_cmp(&k)).is_ok() {
                return Err(k);
            }
        }
    }
    Ok(())
}

impl<'m> SafeTensors<'m> {
    /// Parses and validates the file: the header length (inside the file, at most 16 MiB), the
    /// header (a JSON object), every tensor entry (dtype F32 / F16, 1 to 4 dims, offsets inside
    /// the data with exactly `numel × size` bytes), no two tensors' bytes overlapping, no name
    /// twice, and `__metadata__` (an object of strings).
    pub fn parse(bytes: &'m [u8]) -> Result<SafeTensors<'m>, Error> {
        let truncated = || Error::model(ModelFault::Truncated, "header");
        let (len_bytes, rest) = bytes.split_first_chunk::<8>().ok_or_else(truncated)?;
        let n = u64::from_le_bytes(*len_bytes);
        if n > rest.len() as u64 {
            return Err(truncated());
        }
        if n > MAX_HEADER_BYTES {
            return Err(Error::unsupported("safetensors header over 16 MiB"));
        }
        let n = n as usize;
        let (head, data) = rest.split_at_checked(n).ok_or_else(truncated)?;
        let header = JsonDoc::new(head, false)
            .root()
            .filter(|h| h.kind() == JsonKind::Object)
            .ok_or_else(|| Error::model(ModelFault::BadHeader, "header"))?;
        let mut count = 0usize;
        let mut metadata = false;
        // Whether the non-empty ranges come in increasing, disjoint order (the usual layout).
        let mut in_order = true;
        let mut prev_end = 0usize;
        for (k, v) in header.entries() {
            if k.str_eq(METADATA) {
                if metadata {
                    return Err(Error::model(ModelFault::BadHeader, METADATA));
                }
                metadata = true;
                check_metadata(&v)?;
                continue;
            }
            count += 1;
            if count > MAX_TENSORS {
                return Err(Error::unsupported("more tensors than MAX_TENSORS"));
            }
            let (_, (begin, end)) = parse_entry(&k, &v, data)?;
            if begin < end {
                in_order &= begin >= prev_end;
                prev_end = end;
            }
        }
        let st = SafeTensors { header, data, count };
        if let Err(k) = unique_keys(&header, count, |k| !k.str_eq(METADATA)) {
            return Err(fault(ModelFault::BadHeader, &k));
        }
        if !in_order {
            st.check_overlaps()?;
        }
        Ok(st)
    }

    /// The tensor entries in header order.
    fn tensors(&self) -> impl Iterator<Item = (JsonValue<'m>, JsonValue<'m>)> + 'm {
        self.header.entries().filter(|(k, _)| !k.str_eq(METADATA))
    }

    /// The data range of a tensor entry that `parse` accepted (empty if malformed).
    fn range_of(v: &JsonValue<'m>) -> (usize, usize) {
        let off = v.get("data_offsets");
        let at = |i| off.and_then(|o| o.index(i)).and_then(|x| x.as_u64()).and_then(|x| usize::try_from(x).ok());
        match (at(0), at(1)) {
            (Some(b), Some(e)) if b <= e => (b, e),
            _ => (0, 0),
        }
    }

    /// No two non-empty ranges overlap: one pass per [`CHUNK`] tensors, each sorting a chunk's
    /// ranges and binary-searching every later tensor's range in it.
    fn check_overlaps(&self) -> Result<(), Error> {
        let mut buf = [(0usize, 0usize); CHUNK];
        for pass in 0..self.count.div_ceil(CHUNK) {
            let first = pass * CHUNK;
            let mut n = 0;
            let mut taken = 0;
            for (_, v) in self.tensors().skip(first).take(CHUNK) {
                taken += 1;
                let r = Self::range_of(&v);
                if r.0 < r.1 {
                    if let Some(slot) = buf.get_mut(n) {
                        *slot = r;
                        n += 1;
                    }
                }
            }
            let chunk =
                buf.get_mut(..n).ok_or_else(|| Error::internal("check_overlaps: more ranges than the chunk holds"))?;
            chunk.sort_unstable();
            let overlap = chunk.windows(2).any(|p| matches!(p, [a, b] if b.0 < a.1));
            if overlap {
                // Name the first tensor of the chunk that overlaps another one of it.
                for (k, v) in self.tensors().skip(first).take(CHUNK) {
                    let r = Self::range_of(&v);
                    let hits = chunk.iter().filter(|c| c.0 < r.1 && r.0 < c.1).count();
                    if r.0 < r.1 && hits > 1 {
                        return Err(fault(ModelFault::BadOffsets, &k));
                    }
                }
                return Err(Error::model(ModelFault::BadOffsets, "header"));
            }
            for (k, v) in self.tensors().skip(first + taken) {
                let (b, e) = Self::range_of(&v);
                // The last chunk range that starts before `e` is the only one that can overlap.
                let at = chunk.partition_point(|c| c.0 < e);
                if b < e && at > 0 && chunk.get(at - 1).is_some_and(|c| c.1 > b) {
                    return Err(fault(ModelFault::BadOffsets, &k));
                }
            }
        }
        Ok(())
    }

    /// The tensor `name`; `InvalidModel { MissingTensor }` naming it if absent.
    pub fn tensor(&self, name: &str) -> Result<TensorInfo<'m>, Error> {
        self.tensor_near(name, &mut Cursor::default())
    }

    /// [`SafeTensors::tensor`], first among the few entries after the one `cursor` last found,
    /// then from the first entry: looking tensors up in the file's order (`train/`'s export
    /// writes the plan's) reads the header once in all, not once a tensor, and another order
    /// costs at most [`LOOKAHEAD`] entries more a lookup than `tensor`'s scan. The names are
    /// unique (`parse`), so the result is `tensor`'s.
    pub(crate) fn tensor_near(&self, name: &str, cursor: &mut Cursor) -> Result<TensorInfo<'m>, Error> {
        let id = self.header.identity();
        let resumed = match cursor.at {
            Some((h, pos)) if h == id => Some((self.header.entries_from(pos), LOOKAHEAD)),
            _ => None,
        };
        for (mut scan, most) in resumed.into_iter().chain([(self.header.entries(), usize::MAX)]) {
            for _ in 0..most {
                let Some((k, v)) = scan.next() else { break };
                if k.str_eq(name) && !k.str_eq(METADATA) {
                    cursor.at = Some((id, scan.position()));
                    return parse_entry(&k, &v, self.data).map(|(t, _)| t);
                }
            }
        }
        Err(Error::model(ModelFault::MissingTensor, name))
    }

    /// Number of tensors (`__metadata__` excluded).
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether the file holds no tensor.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Tensor `i` in header order: its name (a JSON string value) and info.
    pub fn tensor_at(&self, i: usize) -> Option<(JsonValue<'m>, TensorInfo<'m>)> {
        let (k, v) = self.tensors().nth(i)?;
        let (t, _) = parse_entry(&k, &v, self.data).ok()?;
        Some((k, t))
    }

    /// The `__metadata__` string `key`, as an escaped JSON document over its raw bytes.
    pub fn metadata(&self, key: &str) -> Option<JsonDoc<'m>> {
        self.header.get(METADATA)?.get(key)?.string_doc()
    }

    /// The header object (tensor entries and `__metadata__`).
    pub fn header(&self) -> JsonValue<'m> {
        self.header
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::format;
    use std::string::String;
    use std::vec::Vec;

    /// A safetensors file from a header JSON text and the data bytes.
    fn file(header: &str, data: &[u8]) -> Vec<u8> {
        let mut f = Vec::new();
        f.extend_from_slice(&(header.len() as u64).to_le_bytes());
        f.extend_from_slice(header.as_bytes());
        f.extend_from_slice(data);
        f
    }

    fn entry(name: &str, dtype: &str, shape: &str, b: usize, e: usize) -> String {
        format!(r#""{name}": {{"dtype": "{dtype}", "shape": {shape}, "data_offsets": [{b}, {e}]}}"#)
    }

    fn err(bytes: &[u8]) -> Error {
        match SafeTensors::parse(bytes) {
            Ok(_) => panic!("parsed"),
            Err(e) => e,
        }
    }

    fn model(fault: ModelFault, name: &str) -> Error {
        Error::InvalidModel { fault, tensor: Name::new(name) }
    }

    fn sample() -> Vec<u8> {
        let mut data = Vec::new();
        for v in [1.0f32, -2.5, 3.25, f32::MAX, 0.0, -0.0] {
            data.extend_from_slice(&v.to_le_bytes());
        }
        for v in
            [half::f16::from_f32(1.5), half::f16::from_f32(-0.25), half::f16::MAX, half::f16::MIN_POSITIVE_SUBNORMAL]
        {
            data.extend_from_slice(&v.to_bits().to_le_bytes());
        }
        let header = format!(
            r#"{{"__metadata__": {{"kpbev.format_version": "1", "kpbev.config": "{{\"a\": [1, 2.5], \"b\": \"x\"}}"}}, {}, {}, {}}}  "#,
            entry("w", "F32", "[2, 3]", 0, 24),
            entry("h", "F16", "[2, 1, 1, 2]", 24, 32),
            entry("empty", "F32", "[0, 5]", 7, 7),
        );
        file(&header, &data)
    }

    #[test]
    fn reads_tensors_and_metadata() {
        let bytes = sample();
        // Any alignment: parse the file at an odd offset too.
        let mut shifted = std::vec![0u8];
        shifted.extend_from_slice(&bytes);
        for b in [&bytes[..], &shifted[1..]] {
            let st = SafeTensors::parse(b).unwrap();
            assert_eq!(st.len(), 3);
            assert!(!st.is_empty());
            let w = st.tensor("w").unwrap();
            assert_eq!(w.dtype, Dtype::F32);
            assert_eq!(w.shape(), &[2, 3]);
            assert_eq!(w.numel(), 6);
            let vals: Vec<f32> = (0..6).map(|i| w.get_f32(i).unwrap()).collect();
            assert_eq!(vals, [1.0, -2.5, 3.25, f32::MAX, 0.0, -0.0]);
            assert_eq!(w.get_f32(6), None);
            let h = st.tensor("h").unwrap();
            assert_eq!(h.dtype, Dtype::F16);
            assert_eq!(h.dtype.size(), 2);
            assert_eq!(h.shape(), &[2, 1, 1, 2]);
            let vals: Vec<f32> = (0..4).map(|i| h.get_f32(i).unwrap()).collect();
            assert_eq!(vals, [1.5, -0.25, 65504.0, 2f32.powi(-24)]);
            assert_eq!(h.get_f32(4), None);
            let e = st.tensor("empty").unwrap();
            assert_eq!((e.numel(), e.data.len(), e.get_f32(0)), (0, 0, None));
            let names: Vec<bool> =
                ["w", "h", "empty"].iter().enumerate().map(|(i, n)| st.tensor_at(i).unwrap().0.str_eq(n)).collect();
            assert_eq!(names, [true; 3]);
            assert_eq!(st.tensor_at(1).unwrap().1.shape(), &[2, 1, 1, 2]);
            assert!(st.tensor_at(3).is_none());
            assert_eq!(st.tensor("nope").err(), Some(model(ModelFault::MissingTensor, "nope")));
            assert_eq!(st.tensor("__metadata__").err(), Some(model(ModelFault::MissingTensor, "__metadata__")));
            let v = st.metadata("kpbev.format_version").unwrap().root().unwrap();
            assert_eq!(v.as_u64(), Some(1));
            let cfg = st.metadata("kpbev.config").unwrap().root().unwrap();
            assert_eq!(cfg.get("a").unwrap().index(1).unwrap().as_f64(), Some(2.5));
            assert!(cfg.get("b").unwrap().str_eq("x"));
            assert!(st.metadata("missing").is_none());
            assert_eq!(st.header().len(), 4);
        }
        // No metadata, no tensors.
        let f = file("{}", &[]);
        let st = SafeTensors::parse(&f).unwrap();
        assert!(st.is_empty());
        assert!(st.metadata("kpbev.config").is_none());
        // A user-built TensorInfo with an inconsistent ndim / data never panics.
        let t = TensorInfo { dtype: Dtype::F32, shape: [usize::MAX, 2, 1, 1], ndim: 9, data: &[0; 3] };
        assert_eq!((t.shape().len(), t.numel(), t.get_f32(0)), (4, 0, None));
        let t = TensorInfo { dtype: Dtype::F16, shape: [4, 1, 1, 1], ndim: 1, data: &[0; 3] };
        assert_eq!((t.get_f32(0), t.get_f32(1)), (Some(0.0), None));
    }

    #[test]
    fn truncated_and_bad_header() {
        let bytes = sample();
        for n in 0..8 {
            assert_eq!(err(&bytes[..n]), model(ModelFault::Truncated, "header"));
        }
        let hlen = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        for n in 8..8 + hlen {
            assert_eq!(err(&bytes[..n]), model(ModelFault::Truncated, "header"), "{n}");
        }
        // Data cut short: the last tensors' ranges leave the file.
        assert_eq!(err(&bytes[..bytes.len() - 1]), model(ModelFault::BadOffsets, "h"));
        let mut huge = bytes.clone();
        huge[..8].copy_from_slice(&u64::MAX.to_le_bytes());
        assert_eq!(err(&huge), model(ModelFault::Truncated, "header"));
        // Over 16 MiB.
        let mut big = std::vec![b' '; 8 + (16 << 20) + 3];
        big[..8].copy_from_slice(&((16u64 << 20) + 1).to_le_bytes());
        big[8] = b'{';
        big[8 + (16 << 20)] = b'}';
        assert!(matches!(err(&big), Error::UnsupportedModel { .. }));
        // Exactly 16 MiB is fine.
        big[..8].copy_from_slice(&(16u64 << 20).to_le_bytes());
        big[8 + (16 << 20) - 1] = b'}';
        assert!(SafeTensors::parse(&big).is_ok());
        for h in ["", "[]", "1", "\"x\"", "{", "{} x", "{\"a\": 1,}", "{\"\\ud800\": 1}"] {
            assert_eq!(err(&file(h, &[])), model(ModelFault::BadHeader, "header"), "{h}");
        }
    }

    #[test]
    fn entry_errors_name_the_tensor() {
        let data = [0u8; 64];
        let one = |e: String| file(&format!("{{{}, {e}}}", entry("ok", "F32", "[1]", 60, 64)), &data);
        let cases: [(String, ModelFault); 21] = [
            (entry("t", "I64", "[2]", 0, 16), ModelFault::BadDtype),
            (entry("t", "BF16", "[2]", 0, 4), ModelFault::BadDtype),
            (entry("t", "f32", "[2]", 0, 8), ModelFault::BadDtype),
            (r#""t": {"dtype": 4, "shape": [2], "data_offsets": [0, 8]}"#.into(), ModelFault::BadHeader),
            (r#""t": {"shape": [2], "data_offsets": [0, 8]}"#.into(), ModelFault::BadHeader),
            (r#""t": {"dtype": "F32", "data_offsets": [0, 8]}"#.into(), ModelFault::BadHeader),
            (r#""t": {"dtype": "F32", "shape": [2]}"#.into(), ModelFault::BadHeader),
            (r#""t": [1]"#.into(), ModelFault::BadHeader),
            (entry("t", "F32", "[]", 0, 4), ModelFault::BadHeader),
            (entry("t", "F32", "[1, 1, 1, 1, 1]", 0, 4), ModelFault::BadHeader),
            (entry("t", "F32", "[1.5]", 0, 4), ModelFault::BadHeader),
            (entry("t", "F32", "[-1]", 0, 4), ModelFault::BadHeader),
            (entry("t", "F32", "2", 0, 8), ModelFault::BadHeader),
            (r#""t": {"dtype": "F32", "shape": [2], "data_offsets": [0]}"#.into(), ModelFault::BadHeader),
            (r#""t": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8, 9]}"#.into(), ModelFault::BadHeader),
            (entry("t", "F32", "[2]", 8, 0), ModelFault::BadOffsets),
            (entry("t", "F32", "[2]", 0, 12), ModelFault::BadOffsets),
            (entry("t", "F32", "[2]", 60, 68), ModelFault::BadOffsets),
            (entry("t", "F32", "[4294967296, 4294967296, 4294967296]", 0, 8), ModelFault::BadOffsets),
            (
                r#""t": {"dtype": "F32", "shape": [2], "data_offsets": [0, 99999999999999999999]}"#.into(),
                ModelFault::BadHeader,
            ),
            (r#""t": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8.0]}"#.into(), ModelFault::BadHeader),
        ];
        for (e, f) in cases {
            assert_eq!(err(&one(e.clone())), model(f, "t"), "{e}");
        }
        // A name with escapes is decoded; a long one is cut to MAX_NAME_BYTES.
        let long = "n".repeat(100);
        assert_eq!(err(&one(entry(&long, "I8", "[1]", 0, 1))), model(ModelFault::BadDtype, &long[..MAX_NAME_BYTES]));
        assert_eq!(err(&one(entry(r"a\u0041\\b", "I8", "[1]", 0, 1))), model(ModelFault::BadDtype, r"aA\b"));
        assert_eq!(err(&one(entry("ü", "I8", "[1]", 0, 1))), model(ModelFault::BadDtype, "ü"));
        let short = "a".repeat(MAX_NAME_BYTES - 1);
        let accented = format!("{short}é");
        assert_eq!(err(&one(entry(&accented, "I8", "[1]", 0, 1))), model(ModelFault::BadDtype, &short));
    }

    #[test]
    fn metadata_errors() {
        for m in
            [r#""x""#, "[]", "1", r#"{"a": 1}"#, r#"{"a": "1", "b": null}"#, r#"{"a": {}}"#, r#"{"a": "1", "a": "2"}"#]
        {
            let h = format!(r#"{{"__metadata__": {m}}}"#);
            assert_eq!(err(&file(&h, &[])), model(ModelFault::BadHeader, "__metadata__"), "{m}");
        }
        let h = r#"{"__metadata__": {}, "__metadata__": {}}"#;
        assert_eq!(err(&file(h, &[])), model(ModelFault::BadHeader, "__metadata__"));
        let h = r#"{"__metadata__": {"a": "1"}, "__metadata__": {"b": "2"}}"#;
        assert_eq!(err(&file(h, &[])), model(ModelFault::BadHeader, "__metadata__"));
        // Metadata strings are not parsed at load; a bad config is found when it is read.
        let f = file(r#"{"__metadata__": {"c": "{\"a\": "}}"#, &[]);
        let st = SafeTensors::parse(&f).unwrap();
        assert!(st.metadata("c").unwrap().root().is_none());
        // Too many entries.
        let many: Vec<String> = (0..1025).map(|i| format!(r#""k{i}": "v""#)).collect();
        let h = format!(r#"{{"__metadata__": {{{}}}}}"#, many.join(","));
        assert!(matches!(err(&file(&h, &[])), Error::UnsupportedModel { .. }));
        let h = format!(r#"{{"__metadata__": {{{}}}}}"#, many[..1024].join(","));
        assert!(SafeTensors::parse(&file(&h, &[])).is_ok());
    }

    /// `n` tensors of one f32 each, named `t{i}`, tensor `i` at byte range `order[i]`.
    fn tensors(names: &[String], ranges: &[(usize, usize)]) -> Vec<u8> {
        let entries: Vec<String> =
            names.iter().zip(ranges).map(|(n, &(b, e))| entry(n, "F32", &format!("[{}]", (e - b) / 4), b, e)).collect();
        let len = ranges.iter().map(|r| r.1).max().unwrap_or(0);
        file(&format!("{{{}}}", entries.join(", ")), &std::vec![0u8; len])
    }

    #[test]
    fn lookups_near_a_cursor_find_what_a_full_scan_finds() {
        let n = 40;
        let names: Vec<String> = (0..n).map(|i| format!("t{i}")).collect();
        let ranges: Vec<(usize, usize)> = (0..n).map(|i| (4 * i, 4 * i + 4)).collect();
        let f = tensors(&names, &ranges);
        let st = SafeTensors::parse(&f).unwrap();
        let other = tensors(&names[..3], &ranges[..3]);
        let other = SafeTensors::parse(&other).unwrap();
        // In file order, backwards, in strides past the lookahead, and repeated: one cursor.
        let orders: [Vec<usize>; 4] = [
            (0..n).collect(),
            (0..n).rev().collect(),
            (0..n).map(|i| (i * 17) % n).collect(),
            [5, 5, 6, 5, 39, 0, 39].into(),
        ];
        for order in &orders {
            let mut cur = Cursor::default();
            for &i in order {
                let want = st.tensor(&names[i]).unwrap();
                let got = st.tensor_near(&names[i], &mut cur).unwrap();
                assert_eq!(got.shape(), want.shape(), "t{i}");
                // The same bytes: tensor i's range of the data section, 4i .. 4i + 4.
                assert!(core::ptr::eq(got.data, want.data), "t{i}");
                assert!(core::ptr::eq(got.data, &st.data[4 * i..4 * i + 4]), "t{i}");
                // A cursor of this file is not one of another file's.
                let mut c = cur;
                assert!(core::ptr::eq(other.tensor_near("t1", &mut c).unwrap().data, &other.data[4..8]));
            }
            assert_eq!(st.tensor_near("t40", &mut cur).err(), Some(model(ModelFault::MissingTensor, "t40")));
            assert!(st.tensor_near("__metadata__", &mut cur).is_err());
        }
    }

    #[test]
    fn overlaps_and_duplicates() {
        let names = |n: usize| (0..n).map(|i| format!("t{i}")).collect::<Vec<_>>();
        // In order, out of order, across chunks: all disjoint.
        for n in [1, 2, 63, 64, 65, 200] {
            let fwd: Vec<(usize, usize)> = (0..n).map(|i| (4 * i, 4 * i + 4)).collect();
            let rev: Vec<(usize, usize)> = fwd.iter().rev().copied().collect();
            let mut mixed = fwd.clone();
            for i in (0..n).step_by(3) {
                mixed.swap(i, n - 1 - i);
            }
            for r in [&fwd, &rev, &mixed] {
                let f = tensors(&names(n), r);
                let st = SafeTensors::parse(&f).unwrap();
                assert_eq!(st.len(), n);
                // Reversed names too (unsorted keys).
                let mut rn = names(n);
                rn.reverse();
                assert!(SafeTensors::parse(&tensors(&rn, r)).is_ok());
            }
            // One overlap, wherever it is, is found and names a tensor that overlaps another.
            for (a, b) in [(0, n - 1), (n - 1, 0), (n / 2, n / 3), (n - 1, n.saturating_sub(2))] {
                if a == b {
                    continue;
                }
                for base in [&fwd, &rev] {
                    let mut r = base.clone();
                    r[a] = (r[b].0 + 2, r[b].1 + 2);
                    let e = err(&tensors(&names(n), &r));
                    let overlapping = |i: usize| (0..n).any(|j| j != i && r[i].0 < r[j].1 && r[j].0 < r[i].1);
                    let ok = (0..n).any(|i| overlapping(i) && e == model(ModelFault::BadOffsets, &format!("t{i}")));
                    assert!(ok, "{n} {a} {b} {e:?}");
                }
            }
            // A repeated name, wherever it is.
            for (a, b) in [(0, n - 1), (n / 2, n / 3), (n - 1, n.saturating_sub(2))] {
                if a == b {
                    continue;
                }
                let mut nm = names(n);
                nm[a] = nm[b].clone();
                let e = err(&tensors(&nm, &fwd));
                assert_eq!(e, model(ModelFault::BadHeader, &nm[b]), "{n} {a} {b}");
            }
        }
        // Empty tensors overlap nothing; a tensor inside another does.
        let st = tensors(&names(3), &[(0, 8), (4, 4), (8, 8)]);
        assert!(SafeTensors::parse(&st).is_ok());
        let e = err(&tensors(&names(2), &[(0, 16), (4, 8)]));
        assert!(e == model(ModelFault::BadOffsets, "t0") || e == model(ModelFault::BadOffsets, "t1"));
        let e = err(&tensors(&names(2), &[(4, 8), (0, 16)]));
        assert!(e == model(ModelFault::BadOffsets, "t0") || e == model(ModelFault::BadOffsets, "t1"));
        // Same decoded name, written differently.
        let h = format!("{{{}, {}}}", entry("ab", "F32", "[1]", 0, 4), entry(r"a\u0062", "F32", "[1]", 4, 8));
        assert!(matches!(err(&file(&h, &[0; 8])), Error::InvalidModel { fault: ModelFault::BadHeader, .. }));
    }

    #[test]
    fn tensor_count_cap() {
        let names = |n: usize| (0..n).map(|i| format!("t{i:05}")).collect::<Vec<_>>();
        let h = |n: usize| {
            let e: Vec<String> = names(n).iter().map(|s| entry(s, "F32", "[0]", 0, 0)).collect();
            file(&format!("{{{}}}", e.join(",")), &[])
        };
        assert_eq!(SafeTensors::parse(&h(MAX_TENSORS)).unwrap().len(), MAX_TENSORS);
        assert!(matches!(err(&h(MAX_TENSORS + 1)), Error::UnsupportedModel { .. }));
    }

    #[test]
    fn no_panic_on_truncations_and_mutations() {
        let bytes = sample();
        let full = SafeTensors::parse(&bytes).unwrap();
        assert_eq!(full.len(), 3);
        let exercise = |b: &[u8]| {
            if let Ok(st) = SafeTensors::parse(b) {
                for i in 0..st.len() + 1 {
                    if let Some((k, t)) = st.tensor_at(i) {
                        let mut name = [0u8; MAX_NAME_BYTES];
                        let n = k.copy_str(&mut name).unwrap();
                        let t2 = st.tensor(core::str::from_utf8(&name[..n]).unwrap()).unwrap();
                        assert_eq!(t2.data.len(), t.data.len());
                        assert_eq!(t.data.len(), t.numel() * t.dtype.size());
                        for j in 0..t.numel() + 1 {
                            let _ = t.get_f32(j);
                        }
                    }
                }
                let _ = st.metadata("kpbev.config").map(|d| d.root().map(|r| r.len()));
            }
        };
        for n in 0..bytes.len() {
            let e = SafeTensors::parse(&bytes[..n]);
            assert!(e.is_err(), "{n}");
            exercise(&bytes[..n]);
        }
        let mut m = bytes.clone();
        for i in 0..bytes.len() {
            for b in 0..=255u8 {
                m[i] = b;
                exercise(&m);
            }
            m[i] = bytes[i];
        }
    }
}
