//! How numbers appear in messages: short whatever their size (`1e308`, not 309 digits).

/// A number for an error message: plain in `[1e-4, 1e6)`, else in exponent form.
pub fn show(x: f64) -> String {
    let a = x.abs();
    if x == 0.0 || !x.is_finite() || (1e-4..1e6).contains(&a) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn huge_and_tiny_numbers_stay_short() {
        assert_eq!(super::show(1e308), "1e308");
        assert_eq!(super::show(-2.5e-9), "-2.5e-9");
        assert_eq!(super::show(0.25), "0.25");
        assert_eq!(super::show(f64::NAN), "NaN");
    }
}
