//! A fixed-capacity open-addressing table from a cell key (u64) to a dense id (u32), in the
//! arena. Ids are handed out in first-insertion order, so the result depends only on the order
//! of the points, never on the hash function.

/// The key no real cell uses.
pub const EMPTY: u64 = u64::MAX;

/// Table slots for `n` keys: a power of two at least `2n` (load factor ≤ 1/2), at least 16.
pub fn slots_for(n: usize) -> usize {
    n.saturating_mul(2).max(16).checked_next_power_of_two().unwrap_or(usize::MAX)
}

/// The table over two arena slices of equal length (a power of two).
pub struct CellTable<'b> {
    keys: &'b mut [u64],
    vals: &'b mut [u32],
    mask: usize,
    len: u32,
}

#[inline]
fn mix(k: u64) -> u64 {
    let mut z = k.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl<'b> CellTable<'b> {
    /// An empty table using the largest power of two that fits both slices.
    pub fn new(keys: &'b mut [u64], vals: &'b mut [u32]) -> Self {
        let n = keys.len().min(vals.len());
        let cap = if n == 0 { 0 } else { 1usize << (usize::BITS - 1 - n.leading_zeros()) };
        // `cap <= n <= keys.len()`.
        let keys = keys.split_at_mut(cap).0;
        keys.fill(EMPTY);
        CellTable { keys, vals, mask: cap.wrapping_sub(1), len: 0 }
    }

    /// Number of distinct keys inserted.
    pub fn len(&self) -> u32 {
        self.len
    }

    /// True when nothing was inserted.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The id of `key`, inserting it with the next id if new: `(id, inserted)`.
    /// `None` when the table is full (never with `slots_for(n)` slots and ≤ n keys), and for
    /// the reserved key [`EMPTY`].
    pub fn insert(&mut self, key: u64) -> Option<(u32, bool)> {
        if key == EMPTY {
            return None;
        }
        let cap = self.keys.len();
        let mut i = (mix(key) as usize) & self.mask;
        for _ in 0..cap {
            let slot = self.keys.get_mut(i)?;
            if *slot == key {
                return self.vals.get(i).map(|v| (*v, false));
            }
            if *slot == EMPTY {
                *slot = key;
                let id = self.len;
                *self.vals.get_mut(i)? = id;
                self.len += 1;
                return Some((id, true));
            }
            i = (i + 1) & self.mask;
        }
        None
    }

    /// The id of `key`, if present (never for the reserved key [`EMPTY`]).
    pub fn get(&self, key: u64) -> Option<u32> {
        if key == EMPTY {
            return None;
        }
        let cap = self.keys.len();
        let mut i = (mix(key) as usize) & self.mask;
        for _ in 0..cap {
            let k = *self.keys.get(i)?;
            if k == key {
                return self.vals.get(i).copied();
            }
            if k == EMPTY {
                return None;
            }
            i = (i + 1) & self.mask;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_follow_first_insertion() {
        let mut k = [0u64; 64];
        let mut v = [0u32; 64];
        let mut t = CellTable::new(&mut k, &mut v);
        assert_eq!(t.insert(77), Some((0, true)));
        assert_eq!(t.insert(3), Some((1, true)));
        assert_eq!(t.insert(77), Some((0, false)));
        assert_eq!(t.get(3), Some(1));
        assert_eq!(t.get(4), None);
        assert_eq!(t.len(), 2);
    }

    #[test]
    fn full_table_reports_none() {
        let mut k = [0u64; 4];
        let mut v = [0u32; 4];
        let mut t = CellTable::new(&mut k, &mut v);
        for key in 0..4 {
            assert!(t.insert(key).is_some());
        }
        assert_eq!(t.insert(99), None);
        assert_eq!(t.get(99), None);
    }

    #[test]
    fn the_reserved_key_is_never_found() {
        let mut k = [0u64; 16];
        let mut v = [0u32; 16];
        let mut t = CellTable::new(&mut k, &mut v);
        assert_eq!(t.insert(EMPTY), None);
        assert_eq!(t.get(EMPTY), None);
        assert_eq!(t.insert(5), Some((0, true)));
        assert_eq!(t.get(EMPTY), None);
    }

    #[test]
    fn empty_slices_never_panic() {
        let mut t = CellTable::new(&mut [], &mut []);
        assert_eq!(t.insert(1), None);
        assert_eq!(t.get(1), None);
    }
}
