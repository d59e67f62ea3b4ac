//! The few numpy routines the devkit's AP goes through, reproduced operation for operation so
//! that the results agree bit for bit (numpy 1.26, float64):
//!
//! - [`linspace`]: `np.linspace(start, stop, num)` = `i * step + start`, the last element set to
//!   `stop` (so `linspace(0, 1, 101)[3]` is `3 * 0.01`, not `0.03`).
//! - [`interp`]: `np.interp(x, xp, fp, left=fp[0], right)`, including its handling of repeated
//!   `xp` values (the last of a run of equal `xp` wins) and its exact-hit shortcut.
//! - [`sum`] / [`mean`]: `np.sum` / `np.mean` of a contiguous float64 array, which use pairwise
//!   summation with an 8-way unrolled base case of at most 128 elements.

/// `np.linspace(start, stop, num)` (endpoint = True).
pub fn linspace(start: f64, stop: f64, num: usize) -> Vec<f64> {
    match num {
        0 => Vec::new(),
        1 => vec![start],
        _ => {
            let div = (num - 1) as f64;
            let delta = stop - start;
            let step = delta / div;
            let mut y: Vec<f64> = if step == 0.0 {
                (0..num).map(|i| i as f64 / div * delta + start).collect()
            } else {
                (0..num).map(|i| i as f64 * step + start).collect()
            };
            y[num - 1] = stop;
            y
        }
    }
}

/// numpy's `binary_search_with_guess` for a non-decreasing `xp`: `-1` when `key < xp[0]`,
/// `len` when `key > xp[len - 1]`, otherwise the index of the last element `<= key` (every
/// search path of numpy's routine returns exactly that on sorted input, whatever the guess).
fn search(key: f64, xp: &[f64]) -> isize {
    let len = xp.len();
    if key > xp[len - 1] {
        return len as isize;
    }
    if key < xp[0] {
        return -1;
    }
    // Upper bound by bisection (the loop at the end of numpy's routine), minus one.
    let (mut lo, mut hi) = (0usize, len);
    while lo < hi {
        let mid = lo + ((hi - lo) >> 1);
        if key >= xp[mid] {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    lo as isize - 1
}

/// `np.interp(x, xp, fp, left, right)` for float64 inputs; `left = None` means numpy's default
/// `fp[0]`, `right = None` means `fp[-1]`. `xp` must be non-decreasing (numpy does not check
/// either); NaN in `x` gives NaN, as in numpy.
///
/// # Panics
/// When `xp` is empty or `xp` and `fp` differ in length (numpy raises `ValueError`).
pub fn interp(x: &[f64], xp: &[f64], fp: &[f64], left: Option<f64>, right: Option<f64>) -> Vec<f64> {
    assert!(!xp.is_empty(), "interp: xp is empty");
    assert_eq!(xp.len(), fp.len(), "interp: xp and fp differ in length");
    let n = xp.len();
    let lval = left.unwrap_or(fp[0]);
    let rval = right.unwrap_or(fp[n - 1]);
    if n == 1 {
        return x
            .iter()
            .map(|&v| {
                if v < xp[0] {
                    lval
                } else if v > xp[0] {
                    rval
                } else {
                    // Equal, or NaN (numpy's comparisons fall through to fp for NaN here).
                    fp[0]
                }
            })
            .collect();
    }
    x.iter()
        .map(|&v| {
            if v.is_nan() {
                return v;
            }
            let j = search(v, xp);
            if j == -1 {
                lval
            } else if j == n as isize {
                rval
            } else {
                let j = j as usize;
                if j == n - 1 || xp[j] == v {
                    fp[j]
                } else {
                    let slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]);
                    let r = slope * (v - xp[j]) + fp[j];
                    if !r.is_nan() {
                        r
                    } else {
                        let r2 = slope * (v - xp[j + 1]) + fp[j + 1];
                        if r2.is_nan() && fp[j] == fp[j + 1] {
                            fp[j]
                        } else {
                            r2
                        }
                    }
                }
            }
        })
        .collect()
}

/// numpy's pairwise summation (`DOUBLE_pairwise_sum`, block size 128, 8 accumulators).
fn pairwise(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        let mut res = 0.0;
        for &v in a {
            res += v;
        }
        res
    } else if n <= 128 {
        let mut r = [a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]];
        let mut i = 8;
        while i < n - (n % 8) {
            for (k, acc) in r.iter_mut().enumerate() {
                *acc += a[i + k];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        while i < n {
            res += a[i];
            i += 1;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise(&a[..n2]) + pairwise(&a[n2..])
    }
}

/// `np.sum(a)` of a contiguous float64 array.
pub fn sum(a: &[f64]) -> f64 {
    pairwise(a)
}

/// `np.mean(a)` of a contiguous float64 array (NaN for an empty one, as numpy, which warns).
pub fn mean(a: &[f64]) -> f64 {
    sum(a) / a.len() as f64
}

/// `np.cumsum` of 0/1 flags, as float64 (exact: the partial sums are small integers).
pub fn cumsum_flags(flags: &[bool]) -> Vec<f64> {
    let mut acc = 0.0;
    flags
        .iter()
        .map(|&f| {
            if f {
                acc += 1.0;
            }
            acc
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linspace_matches_numpy_construction() {
        let r = linspace(0.0, 1.0, 101);
        assert_eq!(r.len(), 101);
        assert_eq!(r[0], 0.0);
        assert_eq!(r[100], 1.0);
        for (i, &v) in r.iter().enumerate().take(100) {
            assert_eq!(v.to_bits(), (i as f64 * 0.01).to_bits(), "index {i}");
        }
        // i * 0.01 is not always the nearest double to i / 100: numpy's value, not the decimal.
        assert!((0..100).any(|i| r[i] != i as f64 / 100.0));
    }

    #[test]
    fn interp_basic_left_right() {
        let xp = [0.2, 0.4, 0.6];
        let fp = [1.0, 0.5, 0.25];
        let y = interp(&[0.0, 0.2, 0.3, 0.6, 0.7], &xp, &fp, None, Some(0.0));
        assert_eq!(y, vec![1.0, 1.0, 0.75, 0.25, 0.0]);
        let y = interp(&[0.7], &xp, &fp, None, None);
        assert_eq!(y, vec![0.25]);
        let y = interp(&[0.1], &xp, &fp, Some(-1.0), None);
        assert_eq!(y, vec![-1.0]);
    }

    #[test]
    fn interp_duplicate_xp_last_of_run_wins() {
        // xp = [0.5, 0.5, 0.5, 1.0]: at 0.5 numpy returns fp of the last 0.5 (index 2), and
        // between 0.5 and 1.0 it interpolates from that same point.
        let xp = [0.5, 0.5, 0.5, 1.0];
        let fp = [1.0, 0.5, 0.75, 0.25];
        let y = interp(&[0.25, 0.5, 0.75, 1.0, 1.5], &xp, &fp, None, Some(0.0));
        assert_eq!(y, vec![1.0, 0.75, 0.5, 0.25, 0.0]);
        // Duplicates at the end: the last element's fp.
        let xp = [0.0, 1.0, 1.0];
        let fp = [0.0, 0.5, 0.25];
        assert_eq!(interp(&[1.0, 0.5], &xp, &fp, None, Some(0.0)), vec![0.25, 0.25]);
        // A long array (numpy's bisection path, len > 4) with runs of duplicates.
        let xp = [0.0, 0.1, 0.1, 0.1, 0.2, 0.2, 0.3, 0.4, 0.4];
        let fp = [9.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        let y = interp(&[0.1, 0.15, 0.2, 0.4, 0.05], &xp, &fp, None, Some(0.0));
        assert_eq!(y, vec![3.0, 3.5, 5.0, 8.0, 5.0]); // values printed by numpy 1.26
    }

    #[test]
    fn interp_single_point_and_nan() {
        let y = interp(&[0.0, 0.5, 1.0, f64::NAN], &[0.5], &[0.3], None, Some(0.0));
        assert_eq!(&y[..3], &[0.3, 0.3, 0.0]);
        assert_eq!(y[3], 0.3);
        let y = interp(&[f64::NAN], &[0.0, 1.0], &[0.0, 1.0], None, None);
        assert!(y[0].is_nan());
    }

    #[test]
    fn pairwise_sum_order() {
        // 90 values (calc_ap's slice): the 8-accumulator order, not left to right.
        let a: Vec<f64> = (0..90).map(|i| if i % 8 == 0 { 1e16 } else { 1.0 + i as f64 * 1e-3 }).collect();
        let mut r = [0.0f64; 8];
        for (i, &v) in a.iter().enumerate().take(88) {
            r[i % 8] += v;
        }
        let want = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7])) + a[88] + a[89];
        assert_eq!(sum(&a).to_bits(), want.to_bits());
        let seq: f64 = a.iter().sum();
        assert_ne!(sum(&a), seq, "test data should tell the two orders apart");
        assert_eq!(mean(&[1.0, 2.0, 3.0, 4.0]), 2.5);
        // > 128 elements: split at n/2 rounded down to a multiple of 8.
        let b: Vec<f64> = (0..300).map(|i| (i as f64).sqrt()).collect();
        assert_eq!(sum(&b).to_bits(), (pairwise(&b[..144]) + pairwise(&b[144..])).to_bits());
    }

    #[test]
    fn cumsum_of_flags() {
        assert_eq!(cumsum_flags(&[true, false, true, true]), vec![1.0, 1.0, 2.0, 3.0]);
    }
}
