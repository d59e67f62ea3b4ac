//! The detector's arena on the heap for the host tools: a failed allocation (a capacity the
//! core accepts can still ask for more memory than the machine gives) is an error to report,
//! not the abort of `vec![0; n]`.

/// `bytes` zeroed bytes, or an error that says how many could not be had.
pub fn zeroed(bytes: usize) -> Result<Vec<u8>, String> {
    let mut v = Vec::new();
    v.try_reserve_exact(bytes).map_err(|_| format!("cannot allocate the detector's arena of {bytes} bytes"))?;
    v.resize(bytes, 0);
    Ok(v)
}

#[cfg(test)]
mod tests {
    #[test]
    fn too_large_is_an_error_not_an_abort() {
        assert_eq!(super::zeroed(16).unwrap(), vec![0u8; 16]);
        let e = super::zeroed(usize::MAX / 2).unwrap_err();
        assert!(e.contains(&(usize::MAX / 2).to_string()), "{e}");
    }
}
