//! A small JSON reader that allocates nothing and never panics.
//!
//! It reads a byte slice in place. The slice may be *escaped*: the bytes are then the inside of
//! a JSON string literal (the safetensors `__metadata__` value that holds the config), so `\"`
//! stands for `"`, `\\` for `\`, `\/` for `/`, `\n` `\t` `\r` for those whitespace bytes and
//! `\u00XX` (below 0x80) for an ASCII byte. The reader decodes these on the fly: every access
//! goes through `JsonDoc::ch`, which yields one *logical* byte of the inner JSON text. Inner
//! strings may themselves hold escapes (`\\\"` in the raw bytes is an escaped quote inside an
//! inner string); both layers are decoded.
//!
//! [`JsonDoc::root`] validates the whole document once (grammar, nesting depth at most
//! [`MAX_DEPTH`], string escapes, UTF-8). A [`JsonValue`] is a span of a validated document;
//! every lookup rescans the value from its start, linear in the value's length. Every loop is
//! bounded by the document's length (each step consumes at least one byte) or by the depth.

use core::cmp::Ordering;
use core::str::FromStr;

/// Deepest nesting of arrays and objects a document may have.
pub const MAX_DEPTH: usize = 32;

/// A JSON document: the bytes and whether they are escaped (the inside of a string literal).
#[derive(Clone, Copy)]
pub struct JsonDoc<'a> {
    src: &'a [u8],
    escaped: bool,
}

/// A value of a validated document: the raw byte span `start..end` of its text.
#[derive(Clone, Copy)]
pub struct JsonValue<'a> {
    doc: JsonDoc<'a>,
    start: usize,
    end: usize,
}

/// The six JSON kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JsonKind {
    Null,
    Bool,
    Number,
    String,
    Array,
    Object,
}

fn is_ws(c: u8) -> bool {
    matches!(c, b' ' | b'\t' | b'\n' | b'\r')
}

fn hex_digit(c: u8) -> Option<u32> {
    match c {
        b'0'..=b'9' => Some(u32::from(c - b'0')),
        b'a'..=b'f' => Some(u32::from(c - b'a') + 10),
        b'A'..=b'F' => Some(u32::from(c - b'A') + 10),
        _ => None,
    }
}

impl<'a> JsonDoc<'a> {
    /// A document over `src`; `escaped` says the bytes are the inside of a JSON string literal.
    pub fn new(src: &'a [u8], escaped: bool) -> JsonDoc<'a> {
        JsonDoc { src, escaped }
    }

    /// Validates the whole document (one value, nothing but whitespace after it, nesting depth
    /// at most [`MAX_DEPTH`], strings and numbers well-formed, UTF-8) and returns its root value.
    pub fn root(&self) -> Option<JsonValue<'a>> {
        core::str::from_utf8(self.src).ok()?;
        let start = self.skip_ws(0);
        let end = self.skip_value(start)?;
        if self.skip_ws(end) != self.src.len() {
            return None;
        }
        Some(JsonValue { doc: *self, start, end })
    }

    /// The logical byte at raw position `pos` and the raw position after it. `None` at the end
    /// of the bytes, and in an escaped document at a malformed escape, a raw `"` or a raw
    /// control byte (none of which can occur inside a string literal).
    fn ch(&self, pos: usize) -> Option<(u8, usize)> {
        let b = *self.src.get(pos)?;
        if !self.escaped {
            return Some((b, pos + 1));
        }
        match b {
            b'"' | 0..=0x1f => None,
            b'\\' => {
                let e = *self.src.get(pos + 1)?;
                let out = match e {
                    b'"' => b'"',
                    b'\\' => b'\\',
                    b'/' => b'/',
                    b'n' => b'\n',
                    b't' => b'\t',
                    b'r' => b'\r',
                    b'u' => {
                        let hex = self.src.get(pos + 2..pos + 6)?;
                        let mut cp = 0u32;
                        for &h in hex {
                            cp = cp * 16 + hex_digit(h)?;
                        }
                        if cp >= 0x80 {
                            return None;
                        }
                        return Some((cp as u8, pos + 6));
                    }
                    _ => return None,
                };
                Some((out, pos + 2))
            }
            _ => Some((b, pos + 1)),
        }
    }

    fn peek(&self, pos: usize) -> Option<u8> {
        self.ch(pos).map(|(c, _)| c)
    }

    /// The position after the logical byte `c` at `pos`, if it is there.
    fn expect(&self, pos: usize, c: u8) -> Option<usize> {
        match self.ch(pos) {
            Some((got, next)) if got == c => Some(next),
            _ => None,
        }
    }

    fn skip_ws(&self, mut pos: usize) -> usize {
        for _ in 0..=self.src.len() {
            match self.ch(pos) {
                Some((c, next)) if is_ws(c) => pos = next,
                _ => break,
            }
        }
        pos
    }

    /// A decoder of the string whose opening quote is at `start`.
    fn str_iter(&self, start: usize) -> Option<StrIter<'a>> {
        let pos = self.expect(start, b'"')?;
        Some(StrIter { doc: *self, pos, buf: [0; 4], at: 0, len: 0, state: StrState::Running })
    }

    /// The raw position after the string at `start`, if it is well-formed.
    fn skip_string(&self, start: usize) -> Option<usize> {
        if !self.escaped && self.src.get(start) == Some(&b'"') {
            // Fast path: a plain string without escapes.
            let rest = self.src.get(start + 1..)?;
            let stop = rest.iter().position(|&b| b == b'"' || b == b'\\' || b < 0x20)?;
            match rest.get(stop) {
                Some(b'"') => return Some(start + stop + 2),
                Some(b'\\') => {}
                _ => return None,
            }
        }
        let mut it = self.str_iter(start)?;
        for _ in &mut it {}
        (it.state == StrState::Done).then_some(it.pos)
    }

    /// The raw position after the number at `start`. Numbers are plain ASCII (never escaped).
    fn skip_number(&self, start: usize) -> Option<usize> {
        let s = self.src;
        let digit = |p: usize| s.get(p).is_some_and(|b| b.is_ascii_digit());
        let mut p = start;
        if s.get(p) == Some(&b'-') {
            p += 1;
        }
        match s.get(p) {
            Some(b'0') => p += 1,
            Some(b'1'..=b'9') => {
                while digit(p) {
                    p += 1;
                }
            }
            _ => return None,
        }
        if s.get(p) == Some(&b'.') {
            p += 1;
            if !digit(p) {
                return None;
            }
            while digit(p) {
                p += 1;
            }
        }
        if matches!(s.get(p), Some(b'e' | b'E')) {
            p += 1;
            if matches!(s.get(p), Some(b'+' | b'-')) {
                p += 1;
            }
            if !digit(p) {
                return None;
            }
            while digit(p) {
                p += 1;
            }
        }
        Some(p)
    }

    fn skip_literal(&self, start: usize, lit: &[u8]) -> Option<usize> {
        let end = start.checked_add(lit.len())?;
        (self.src.get(start..end)? == lit).then_some(end)
    }

    /// From the opening quote of an object key at `p`: the position of its value (past the
    /// colon and whitespace).
    fn skip_key(&self, p: usize) -> Option<usize> {
        if self.peek(p) != Some(b'"') {
            return None;
        }
        let p = self.skip_ws(self.skip_string(p)?);
        let p = self.expect(p, b':')?;
        Some(self.skip_ws(p))
    }

    /// Validates the value whose first byte is at `start` (no leading whitespace) and returns
    /// the raw position after it. Iterative: a bit stack remembers which open containers are
    /// objects.
    fn skip_value(&self, start: usize) -> Option<usize> {
        let mut objects: u64 = 0;
        let mut depth: usize = 0;
        let mut pos = start;
        // Each round consumes at least one byte (the first byte of a value).
        for _ in 0..=self.src.len() {
            let (c, next) = self.ch(pos)?;
            match c {
                b'{' | b'[' => {
                    if depth >= MAX_DEPTH {
                        return None;
                    }
                    let obj = c == b'{';
                    if obj {
                        objects |= 1 << depth;
                    } else {
                        objects &= !(1 << depth);
                    }
                    depth += 1;
                    let p = self.skip_ws(next);
                    match self.expect(p, if obj { b'}' } else { b']' }) {
                        Some(after) => {
                            depth -= 1;
                            pos = after;
                        }
                        None => {
                            pos = if obj { self.skip_key(p)? } else { p };
                            continue;
                        }
                    }
                }
                b'"' => pos = self.skip_string(pos)?,
                b't' => pos = self.skip_literal(pos, b"true")?,
                b'f' => pos = self.skip_literal(pos, b"false")?,
                b'n' => pos = self.skip_literal(pos, b"null")?,
                b'-' | b'0'..=b'9' => pos = self.skip_number(pos)?,
                _ => return None,
            }
            // A value ends at `pos`: close containers until one continues with a comma.
            let mut more = false;
            for _ in 0..=MAX_DEPTH {
                if depth == 0 {
                    return Some(pos);
                }
                let obj = objects & (1 << (depth - 1)) != 0;
                let (c, n) = self.ch(self.skip_ws(pos))?;
                if c == b',' {
                    let p = self.skip_ws(n);
                    pos = if obj { self.skip_key(p)? } else { p };
                    more = true;
                    break;
                }
                if c != if obj { b'}' } else { b']' } {
                    return None;
                }
                depth -= 1;
                pos = n;
            }
            if !more {
                return None;
            }
        }
        None
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum StrState {
    Running,
    Done,
    Failed,
}

/// Decodes one string value byte by byte (UTF-8 out, `\u` escapes and surrogate pairs
/// included). Stops at the closing quote (`Done`) or at a malformed byte (`Failed`).
struct StrIter<'a> {
    doc: JsonDoc<'a>,
    pos: usize,
    buf: [u8; 4],
    at: usize,
    len: usize,
    state: StrState,
}

impl StrIter<'_> {
    fn hex4(&mut self) -> Option<u32> {
        let mut cp = 0u32;
        for _ in 0..4 {
            let (h, next) = self.doc.ch(self.pos)?;
            cp = cp * 16 + hex_digit(h)?;
            self.pos = next;
        }
        Some(cp)
    }

    /// The next decoded character, its UTF-8 bytes stored in `buf`.
    fn decode(&mut self) -> Option<u8> {
        let (c, next) = self.doc.ch(self.pos)?;
        self.pos = next;
        match c {
            b'"' => {
                self.state = StrState::Done;
                None
            }
            0..=0x1f => None,
            b'\\' => {
                let (e, next) = self.doc.ch(self.pos)?;
                self.pos = next;
                let byte = match e {
                    b'"' => b'"',
                    b'\\' => b'\\',
                    b'/' => b'/',
                    b'b' => 0x08,
                    b'f' => 0x0c,
                    b'n' => b'\n',
                    b'r' => b'\r',
                    b't' => b'\t',
                    b'u' => {
                        let mut cp = self.hex4()?;
                        if (0xdc00..0xe000).contains(&cp) {
                            return None;
                        }
                        if (0xd800..0xdc00).contains(&cp) {
                            self.pos = self.doc.expect(self.pos, b'\\')?;
                            self.pos = self.doc.expect(self.pos, b'u')?;
                            let lo = self.hex4()?;
                            if !(0xdc00..0xe000).contains(&lo) {
                                return None;
                            }
                            cp = 0x10000 + ((cp - 0xd800) << 10) + (lo - 0xdc00);
                        }
                        let ch = char::from_u32(cp)?;
                        self.len = ch.encode_utf8(&mut self.buf).len();
                        self.at = 1;
                        return self.buf.first().copied();
                    }
                    _ => return None,
                };
                Some(byte)
            }
            _ => Some(c),
        }
    }
}

impl Iterator for StrIter<'_> {
    type Item = u8;

    fn next(&mut self) -> Option<u8> {
        if self.at < self.len {
            let b = self.buf.get(self.at).copied();
            self.at += 1;
            return b;
        }
        if self.state != StrState::Running {
            return None;
        }
        let b = self.decode();
        if b.is_none() && self.state == StrState::Running {
            self.state = StrState::Failed;
        }
        b
    }
}

/// The members of an array or object, in order: `(key, value)`, the key `None` in an array.
#[derive(Clone)]
struct Members<'a> {
    doc: JsonDoc<'a>,
    pos: usize,
    obj: bool,
    first: bool,
    done: bool,
}

impl<'a> Members<'a> {
    fn step(&mut self) -> Option<(Option<JsonValue<'a>>, JsonValue<'a>)> {
        let d = self.doc;
        let mut p = d.skip_ws(self.pos);
        let close = if self.obj { b'}' } else { b']' };
        if self.first {
            self.first = false;
            if d.peek(p) == Some(close) {
                return None;
            }
        } else {
            p = d.skip_ws(d.expect(p, b',')?);
        }
        let key = if self.obj {
            let end = d.skip_string(p)?;
            let key = JsonValue { doc: d, start: p, end };
            p = d.skip_ws(d.expect(d.skip_ws(end), b':')?);
            Some(key)
        } else {
            None
        };
        let end = d.skip_value(p)?;
        self.pos = end;
        Some((key, JsonValue { doc: d, start: p, end }))
    }
}

impl<'a> Iterator for Members<'a> {
    type Item = (Option<JsonValue<'a>>, JsonValue<'a>);

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let item = self.step();
        if item.is_none() {
            self.done = true;
        }
        item
    }
}

/// The entries `(key, value)` of an object, in order (empty for any other kind); see
/// [`JsonValue::entries`].
#[derive(Clone)]
pub struct Entries<'a>(Members<'a>);

impl<'a> Iterator for Entries<'a> {
    type Item = (JsonValue<'a>, JsonValue<'a>);

    fn next(&mut self) -> Option<Self::Item> {
        let (k, v) = self.0.next()?;
        Some((k?, v))
    }
}

impl Entries<'_> {
    /// Where the scan stands: the end of the last entry it gave (see `JsonValue::entries_from`).
    pub(crate) fn position(&self) -> usize {
        self.0.pos
    }
}

impl<'a> JsonValue<'a> {
    /// The kind of the value.
    pub fn kind(&self) -> JsonKind {
        match self.doc.peek(self.start) {
            Some(b'{') => JsonKind::Object,
            Some(b'[') => JsonKind::Array,
            Some(b'"') => JsonKind::String,
            Some(b't' | b'f') => JsonKind::Bool,
            Some(b'n') => JsonKind::Null,
            _ => JsonKind::Number,
        }
    }

    /// The raw bytes of the value's text; `None` for a span outside the document (only a
    /// [`with_span`](Self::with_span) of another document's span gives one).
    fn raw(&self) -> Option<&'a [u8]> {
        self.doc.src.get(self.start..self.end)
    }

    fn members(&self) -> Members<'a> {
        let obj = self.kind() == JsonKind::Object;
        let open = self.doc.ch(self.start);
        let done = !matches!(open, Some((b'{' | b'[', _)));
        let pos = open.map_or(self.end, |(_, next)| next);
        Members { doc: self.doc, pos, obj, first: true, done }
    }

    /// The value of the first field named `key`; `None` if absent or not an object.
    pub fn get(&self, key: &str) -> Option<JsonValue<'a>> {
        if self.kind() != JsonKind::Object {
            return None;
        }
        self.members().find(|(k, _)| k.is_some_and(|k| k.str_eq(key))).map(|(_, v)| v)
    }

    /// Element `i` of an array.
    pub fn index(&self, i: usize) -> Option<JsonValue<'a>> {
        if self.kind() != JsonKind::Array {
            return None;
        }
        self.members().nth(i).map(|(_, v)| v)
    }

    /// Elements of an array or entries of an object; 0 for any other kind.
    pub fn len(&self) -> usize {
        match self.kind() {
            JsonKind::Array | JsonKind::Object => self.members().count(),
            _ => 0,
        }
    }

    /// Whether [`len`](Self::len) is 0.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The entries of an object in order, in one linear scan (empty if not an object).
    pub fn entries(&self) -> Entries<'a> {
        let mut m = self.members();
        m.done |= !m.obj;
        Entries(m)
    }

    /// The entries of this object after `pos`, a `position` of a scan of its `entries` (any
    /// other position may read a nested member as an entry: crate-internal for that reason).
    /// Empty if not an object.
    pub(crate) fn entries_from(&self, pos: usize) -> Entries<'a> {
        let obj = self.kind() == JsonKind::Object;
        let inside = self.start < pos && pos < self.end;
        Entries(Members { doc: self.doc, pos, obj, first: false, done: !(obj && inside) })
    }

    /// Which value of which document this is: the address of the document's bytes and the
    /// value's offset (a cursor from one header is then not used on another).
    pub(crate) fn identity(&self) -> (usize, usize) {
        (self.doc.src.as_ptr() as usize, self.start)
    }

    /// Entry `i` of an object: its key (a string value) and value.
    pub fn entry(&self, i: usize) -> Option<(JsonValue<'a>, JsonValue<'a>)> {
        if self.kind() != JsonKind::Object {
            return None;
        }
        let (k, v) = self.members().nth(i)?;
        Some((k?, v))
    }

    /// A number as `f64`; `None` if not a number or out of the finite range.
    pub fn as_f64(&self) -> Option<f64> {
        if self.kind() != JsonKind::Number {
            return None;
        }
        let s = core::str::from_utf8(self.raw()?).ok()?;
        f64::from_str(s).ok().filter(|v| v.is_finite())
    }

    /// A number as `f32`, rounded once from the decimal text (so that the shortest `{:?}` text
    /// of an `f32` reads back exactly); `None` if not a number or out of the finite range.
    pub fn as_f32(&self) -> Option<f32> {
        if self.kind() != JsonKind::Number {
            return None;
        }
        let s = core::str::from_utf8(self.raw()?).ok()?;
        f32::from_str(s).ok().filter(|v| v.is_finite())
    }

    /// A non-negative integer literal (no sign, fraction or exponent) that fits a `u64`.
    pub fn as_u64(&self) -> Option<u64> {
        let raw = self.raw()?;
        if raw.is_empty() || self.kind() != JsonKind::Number {
            return None;
        }
        let mut v = 0u64;
        for &b in raw {
            if !b.is_ascii_digit() {
                return None;
            }
            v = v.checked_mul(10)?.checked_add(u64::from(b - b'0'))?;
        }
        Some(v)
    }

    /// `true` or `false`.
    pub fn as_bool(&self) -> Option<bool> {
        match self.raw()? {
            b"true" => Some(true),
            b"false" => Some(false),
            _ => None,
        }
    }

    /// Whether the value is `null`.
    pub fn is_null(&self) -> bool {
        self.kind() == JsonKind::Null
    }

    /// Whether the value is a string equal to `s` after decoding.
    pub fn str_eq(&self, s: &str) -> bool {
        if let Some(raw) = self.plain_str() {
            return raw == s.as_bytes();
        }
        let Some(mut it) = self.doc.str_iter(self.start) else { return false };
        let mut want = s.bytes();
        for b in &mut it {
            if want.next() != Some(b) {
                return false;
            }
        }
        it.state == StrState::Done && want.next().is_none()
    }

    /// Compares the decoded bytes of two string values lexicographically (a value that is not
    /// a string reads as empty): a total order, equal exactly when the decoded strings are.
    pub fn str_cmp(&self, other: &JsonValue<'_>) -> Ordering {
        if let (Some(a), Some(b)) = (self.plain_str(), other.plain_str()) {
            return a.cmp(b);
        }
        let a = self.doc.str_iter(self.start);
        let b = other.doc.str_iter(other.start);
        a.into_iter().flatten().cmp(b.into_iter().flatten())
    }

    /// The bytes of a string value of an unescaped document that holds no escape: they are
    /// its decoded bytes (the fast path of comparisons).
    fn plain_str(&self) -> Option<&'a [u8]> {
        if self.doc.escaped || self.doc.src.get(self.start) != Some(&b'"') {
            return None;
        }
        let inner = self.doc.src.get(self.start + 1..self.end.checked_sub(1)?)?;
        let closed = self.doc.src.get(self.end - 1) == Some(&b'"');
        (closed && !inner.contains(&b'\\')).then_some(inner)
    }

    /// The raw byte span of the value in its document.
    pub(crate) fn span(&self) -> (usize, usize) {
        (self.start, self.end)
    }

    /// The value of the same document at the raw span `start..end` (one that [`span`] gave
    /// for a value of this document; any other span is harmless, its accessors just fail).
    pub(crate) fn with_span(&self, start: usize, end: usize) -> JsonValue<'a> {
        JsonValue { doc: self.doc, start, end }
    }

    /// Copies the decoded bytes of a string value into `out` and returns their count; `None`
    /// if not a string or longer than `out`.
    pub fn copy_str(&self, out: &mut [u8]) -> Option<usize> {
        let mut it = self.doc.str_iter(self.start)?;
        let mut n = 0;
        for b in &mut it {
            *out.get_mut(n)? = b;
            n += 1;
        }
        (it.state == StrState::Done).then_some(n)
    }

    /// Copies as many decoded bytes of a string value as fit into `out` (possibly ending inside
    /// a UTF-8 character) and returns their count; `None` if not a string.
    pub fn copy_str_prefix(&self, out: &mut [u8]) -> Option<usize> {
        let mut it = self.doc.str_iter(self.start)?;
        let mut n = 0;
        for (slot, b) in out.iter_mut().zip(&mut it) {
            *slot = b;
            n += 1;
        }
        Some(n)
    }

    /// The contents of a string value of an unescaped document, as an escaped document (the
    /// safetensors metadata value that holds the config). `None` if not a string, or if this
    /// document is itself escaped.
    pub fn string_doc(&self) -> Option<JsonDoc<'a>> {
        if self.doc.escaped || self.kind() != JsonKind::String {
            return None;
        }
        let inner = self.doc.src.get(self.start + 1..self.end.checked_sub(1)?)?;
        Some(JsonDoc::new(inner, true))
    }
}

impl core::fmt::Debug for JsonValue<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.raw() {
            Some(raw) => match core::str::from_utf8(raw) {
                Ok(s) => write!(f, "JsonValue({s})"),
                Err(_) => write!(f, "JsonValue({raw:?})"),
            },
            None => write!(f, "JsonValue(<span {}..{} outside the document>)", self.start, self.end),
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    fn root(s: &str) -> Option<JsonValue<'_>> {
        JsonDoc::new(s.as_bytes(), false).root()
    }
    fn root_esc(s: &str) -> Option<JsonValue<'_>> {
        JsonDoc::new(s.as_bytes(), true).root()
    }
    fn string(v: &JsonValue<'_>) -> std::vec::Vec<u8> {
        let mut buf = [0u8; crate::error::MAX_NAME_BYTES];
        let n = v.copy_str(&mut buf).unwrap();
        buf[..n].to_vec()
    }

    #[test]
    fn kinds_and_scalars() {
        let v = root(r#" {"a": null, "b": true, "c": false, "d": -1.5e2, "e": "x", "f": [], "g": {}} "#).unwrap();
        assert_eq!(v.kind(), JsonKind::Object);
        assert_eq!(v.len(), 7);
        assert!(v.get("a").unwrap().is_null());
        assert_eq!(v.get("a").unwrap().kind(), JsonKind::Null);
        assert_eq!(v.get("b").unwrap().as_bool(), Some(true));
        assert_eq!(v.get("b").unwrap().kind(), JsonKind::Bool);
        assert_eq!(v.get("c").unwrap().as_bool(), Some(false));
        assert_eq!(v.get("d").unwrap().as_f64(), Some(-150.0));
        assert_eq!(v.get("d").unwrap().as_f32(), Some(-150.0));
        assert_eq!(v.get("d").unwrap().as_u64(), None);
        assert_eq!(v.get("d").unwrap().kind(), JsonKind::Number);
        assert!(v.get("e").unwrap().str_eq("x"));
        assert_eq!(v.get("e").unwrap().kind(), JsonKind::String);
        assert_eq!(v.get("f").unwrap().kind(), JsonKind::Array);
        assert_eq!(v.get("f").unwrap().len(), 0);
        assert!(v.get("f").unwrap().index(0).is_none());
        assert_eq!(v.get("g").unwrap().kind(), JsonKind::Object);
        assert!(v.get("g").unwrap().is_empty());
        assert!(v.get("zz").is_none());
        // Accessors of the wrong kind.
        let e = v.get("e").unwrap();
        assert_eq!(e.as_f64(), None);
        assert_eq!(e.as_u64(), None);
        assert_eq!(e.as_bool(), None);
        assert!(e.get("x").is_none());
        assert!(e.index(0).is_none());
        assert!(e.entry(0).is_none());
        assert_eq!(e.len(), 0);
        assert!(!v.get("d").unwrap().str_eq("-1.5e2"));
        assert!(v.get("d").unwrap().copy_str(&mut [0; 8]).is_none());
        assert!(!v.str_eq(""));
        // Top-level scalars.
        assert_eq!(root("42").unwrap().as_u64(), Some(42));
        assert_eq!(root("0").unwrap().as_u64(), Some(0));
        assert!(root("null").unwrap().is_null());
        assert!(root("\"\"").unwrap().str_eq(""));
        assert_eq!(root(" true\n").unwrap().as_bool(), Some(true));
    }

    #[test]
    fn numbers() {
        assert_eq!(root("18446744073709551615").unwrap().as_u64(), Some(u64::MAX));
        assert_eq!(root("18446744073709551616").unwrap().as_u64(), None);
        assert_eq!(root("18446744073709551616").unwrap().as_f64(), Some(18446744073709551616.0));
        assert_eq!(root("-0").unwrap().as_u64(), None);
        assert_eq!(root("1.0").unwrap().as_u64(), None);
        assert_eq!(root("1e2").unwrap().as_u64(), None);
        assert_eq!(root("1e2").unwrap().as_f64(), Some(100.0));
        assert_eq!(root("0.001").unwrap().as_f32(), Some(0.001));
        assert_eq!(root("1E-7").unwrap().as_f32(), Some(1e-7));
        assert_eq!(root("2.5e+1").unwrap().as_f64(), Some(25.0));
        // Out of the finite range.
        assert_eq!(root("1e400").unwrap().as_f64(), None);
        assert_eq!(root("-1e400").unwrap().as_f64(), None);
        assert_eq!(root("1e39").unwrap().as_f32(), None);
        assert_eq!(root("1e39").unwrap().as_f64(), Some(1e39));
        let long = "1".repeat(400);
        assert!(root(&long).unwrap().as_f64().is_none());
        assert_eq!(root(&long).unwrap().as_u64(), None);
        let precise = std::format!("0.{}1", "0".repeat(500));
        assert_eq!(root(&precise).unwrap().as_f64(), Some(0.0));
        // Malformed.
        for bad in ["01", "-", "1.", ".5", "1e", "1e+", "+1", "--1", "0x10", "1.e5", "NaN", "Infinity", "-inf", "1 2"] {
            assert!(root(bad).is_none(), "{bad}");
        }
    }

    #[test]
    fn nesting_and_lookup() {
        let v = root(r#"{"a": [1, [2, {"b": [3, 4]}], {"c": "d"}], "a2": {"x": {"y": {"z": 7}}}, "a": 9}"#).unwrap();
        let a = v.get("a").unwrap();
        assert_eq!(a.len(), 3);
        assert_eq!(a.index(0).unwrap().as_u64(), Some(1));
        assert_eq!(a.index(1).unwrap().index(1).unwrap().get("b").unwrap().index(1).unwrap().as_u64(), Some(4));
        assert!(a.index(2).unwrap().get("c").unwrap().str_eq("d"));
        assert!(a.index(3).is_none());
        assert_eq!(v.get("a2").unwrap().get("x").unwrap().get("y").unwrap().get("z").unwrap().as_u64(), Some(7));
        // First match wins.
        assert_eq!(v.len(), 3);
        assert_eq!(v.get("a").unwrap().kind(), JsonKind::Array);
        let (k, val) = v.entry(2).unwrap();
        assert!(k.str_eq("a"));
        assert_eq!(val.as_u64(), Some(9));
        assert!(v.entry(3).is_none());
        let (k, _) = v.entry(1).unwrap();
        assert_eq!(string(&k), b"a2");
        // Depth limit: 32 levels are fine, 33 are not.
        let mut doc = [0u8; 66];
        doc[..32].fill(b'[');
        doc[32..64].fill(b']');
        assert!(JsonDoc::new(&doc[..64], false).root().is_some());
        doc[..33].fill(b'[');
        doc[33..66].fill(b']');
        assert!(JsonDoc::new(&doc[..66], false).root().is_none());
        let mut deep = [b'['; 100_000];
        deep[99_999] = b']';
        assert!(JsonDoc::new(&deep, false).root().is_none());
        // Mixed objects and arrays at depth 32.
        let mut mixed = [0u8; 32 * 7 + 32];
        let mut n = 0;
        for i in 0..32 {
            let open: &[u8] = if i % 2 == 0 { b"{\"k\":" } else { b"[" };
            mixed[n..n + open.len()].copy_from_slice(open);
            n += open.len();
        }
        mixed[n] = b'1';
        n += 1;
        for i in (0..32).rev() {
            mixed[n] = if i % 2 == 0 { b'}' } else { b']' };
            n += 1;
        }
        let m = JsonDoc::new(&mixed[..n], false).root().unwrap();
        assert_eq!(m.get("k").unwrap().index(0).unwrap().get("k").unwrap().kind(), JsonKind::Array);
    }

    #[test]
    fn entries_and_ordering() {
        let v = root(r#"{"b": 1, "a\u0062": [2], "ab": {}, "": null}"#).unwrap();
        let keys: std::vec::Vec<std::vec::Vec<u8>> = v.entries().map(|(k, _)| string(&k)).collect();
        assert_eq!(keys, [&b"b"[..], b"ab", b"ab", b""]);
        assert_eq!(v.entries().count(), v.len());
        assert_eq!(v.entries().nth(1).unwrap().1.index(0).unwrap().as_u64(), Some(2));
        assert_eq!(v.get("b").unwrap().entries().count(), 0);
        assert_eq!(root("[1, 2]").unwrap().entries().count(), 0);
        let k: std::vec::Vec<JsonValue<'_>> = v.entries().map(|(k, _)| k).collect();
        // Escaped and plain spellings of one string are equal; order is by decoded bytes.
        assert_eq!(k[1].str_cmp(&k[2]), Ordering::Equal);
        assert_eq!(k[2].str_cmp(&k[1]), Ordering::Equal);
        assert_eq!(k[0].str_cmp(&k[1]), Ordering::Greater);
        assert_eq!(k[1].str_cmp(&k[0]), Ordering::Less);
        assert_eq!(k[3].str_cmp(&k[2]), Ordering::Less);
        assert!(k[1].str_eq("ab") && k[2].str_eq("ab") && k[3].str_eq(""));
        let e = root_esc(r#"[\"ab\", \"a\\u0062\", \"b\"]"#).unwrap();
        assert_eq!(e.index(0).unwrap().str_cmp(&k[1]), Ordering::Equal);
        assert_eq!(e.index(1).unwrap().str_cmp(&k[2]), Ordering::Equal);
        assert_eq!(e.index(2).unwrap().str_cmp(&k[2]), Ordering::Greater);
    }

    #[test]
    fn strings_and_escapes() {
        let v = root(r#"["a\"b", "\\", "\/", "\n\t\r\b\f", "\u0041\u00e9\u20ac", "\ud83d\ude00", "ü"]"#).unwrap();
        let want: [&[u8]; 7] = [
            b"a\"b",
            b"\\",
            b"/",
            b"\n\t\r\x08\x0c",
            "A\u{e9}\u{20ac}".as_bytes(),
            "\u{1f600}".as_bytes(),
            "ü".as_bytes(),
        ];
        for (i, w) in want.iter().enumerate() {
            let s = v.index(i).unwrap();
            assert_eq!(string(&s), *w, "{i}");
            assert!(s.str_eq(core::str::from_utf8(w).unwrap()));
        }
        assert!(v.index(0).unwrap().str_eq("a\"b"));
        assert!(!v.index(0).unwrap().str_eq("a\"bc"));
        assert!(!v.index(0).unwrap().str_eq("a\""));
        // Too long for the buffer.
        assert_eq!(v.index(0).unwrap().copy_str(&mut [0; 2]), None);
        assert_eq!(v.index(0).unwrap().copy_str(&mut [0; 3]), Some(3));
        let mut two = [0u8; 2];
        assert_eq!(v.index(0).unwrap().copy_str_prefix(&mut two), Some(2));
        assert_eq!(&two, b"a\"");
        for bad in [
            r#""\x""#,
            r#""\u12""#,
            r#""\u12g4""#,
            r#""\ud800""#,
            r#""\ud800\u0041""#,
            r#""\udc00""#,
            "\"a\nb\"",
            "\"a\x01\"",
            r#""abc"#,
            r#""\"#,
            r#"{"a" 1}"#,
            r#"{a: 1}"#,
            r#"{"a": 1,}"#,
            r#"[1,]"#,
            r#"[1 2]"#,
            r#"{"a": 1 "b": 2}"#,
            r#"{"a"}"#,
            r#"{1: 2}"#,
        ] {
            assert!(root(bad).is_none(), "{bad}");
        }
        // Invalid UTF-8.
        assert!(JsonDoc::new(b"\"\xff\"", false).root().is_none());
        assert!(JsonDoc::new(b"\"\xc3\xa9\"", false).root().is_some());
    }

    #[test]
    fn malformed_documents() {
        for bad in [
            "", " ", "{", "[", "}", "]", "[1", "{\"a\":", "{\"a\":1", "[1]]", "{} {}", "[] x", "1 1", "tru", "nul",
            "falsey", "True", "[,]", "{,}", "[1,,2]", ":", "\"a\":1",
        ] {
            assert!(root(bad).is_none(), "{bad:?}");
        }
        assert!(root("[1]  \n\t\r ").is_some());
        assert!(root("\u{a0}[1]").is_none());
    }

    #[test]
    fn escaped_documents() {
        // The inside of the string literal "{\"a\": [1, \"x\\\"y\"],\n\"b\": {\"c\": true}}".
        let raw = r#"{\"a\": [1, \"x\\\"y\"],\n\t\"b\": {\"c\": true}, \"d\": \"\\u0041\\n\", \u0022e\u0022: 5}"#;
        let v = root_esc(raw).unwrap();
        assert_eq!(v.kind(), JsonKind::Object);
        assert_eq!(v.len(), 4);
        let a = v.get("a").unwrap();
        assert_eq!(a.index(0).unwrap().as_u64(), Some(1));
        assert_eq!(string(&a.index(1).unwrap()), b"x\"y");
        assert!(a.index(1).unwrap().str_eq("x\"y"));
        assert_eq!(v.get("b").unwrap().get("c").unwrap().as_bool(), Some(true));
        assert_eq!(string(&v.get("d").unwrap()), b"A\n");
        assert_eq!(v.get("e").unwrap().as_u64(), Some(5));
        // The same text read unescaped is a single string, not an object.
        assert!(root(raw).is_none());
        // Raw quotes and control bytes cannot occur inside a string literal.
        assert!(root_esc(r#"{"a": 1}"#).is_none());
        assert!(root_esc("[1,\n2]").is_none());
        assert!(root_esc(r"[1,\n2]").is_some());
        // Bad outer escapes.
        for bad in [r"[1\x]", r"[1]\", r"\u00e9", r"[\u00", r"[\u00zz]", r"\b[1]", r"[1]\f"] {
            assert!(root_esc(bad).is_none(), "{bad}");
        }
        assert!(root_esc(r"\u005b1\u005d").is_some());
        // A string value of a plain document, read as an escaped document.
        let outer = root(r#"{"__metadata__": {"cfg": "{\"k\": [1, 2.5]}"}}"#).unwrap();
        let cfg = outer.get("__metadata__").unwrap().get("cfg").unwrap();
        let inner = cfg.string_doc().unwrap().root().unwrap();
        assert_eq!(inner.get("k").unwrap().index(1).unwrap().as_f64(), Some(2.5));
        assert!(inner.get("k").unwrap().string_doc().is_none());
        assert!(outer.string_doc().is_none());
    }

    /// Calls every accessor on every value of the tree (bounded depth).
    fn walk(v: &JsonValue<'_>, depth: usize) -> usize {
        let mut buf = [0u8; 16];
        let _ = (v.kind(), v.as_f64(), v.as_f32(), v.as_u64(), v.as_bool(), v.is_null(), v.str_eq("a"));
        let _ = (v.copy_str(&mut buf), v.copy_str_prefix(&mut buf), v.string_doc().map(|d| d.root().is_some()));
        let _ = (v.get("a"), v.get("zz"), v.index(0), v.index(1000));
        let mut n = 1;
        if depth < 40 {
            for i in 0..v.len() + 1 {
                if let Some(e) = v.index(i) {
                    n += walk(&e, depth + 1);
                }
                if let Some((k, e)) = v.entry(i) {
                    n += walk(&k, depth + 1) + walk(&e, depth + 1);
                }
            }
        }
        n
    }

    #[test]
    fn no_panic_on_truncations_and_mutations() {
        let plain = br#"{"a": [1, -2.5e3, "s\"\u00e9"], "b": {"c": null, "d": true}, "e": false, "f": [[]]}"#;
        let escaped = br#"{\"a\": [1, -2.5e3, \"s\\\"\\u00e9\"], \"b\": {\"c\": null},\n\"e\": [[]]}"#;
        for (src, esc) in [(&plain[..], false), (&escaped[..], true)] {
            assert!(JsonDoc::new(src, esc).root().is_some());
            let mut ok = 0;
            for n in 0..src.len() {
                if let Some(v) = JsonDoc::new(&src[..n], esc).root() {
                    ok += walk(&v, 0);
                }
            }
            let mut buf = [0u8; 128];
            for i in 0..src.len() {
                for b in 0..=255u8 {
                    buf[..src.len()].copy_from_slice(src);
                    buf[i] = b;
                    if let Some(v) = JsonDoc::new(&buf[..src.len()], esc).root() {
                        ok += walk(&v, 0);
                    }
                }
            }
            assert!(ok > 0);
        }
    }
}
