//! How a number someone typed is printed back in an error message: as written for everyday
//! magnitudes, in exponent form for the extremes, so `latency = 1e300` is not echoed as a line of
//! three hundred digits (Rust's `Display` for `f64` never uses an exponent).

use std::fmt;

/// `x` for an error message: plain between 10⁻⁴ and 10⁹ (and for 0, NaN and ±∞), else `1e300`.
pub fn shown(x: &f64) -> Shown {
    Shown(*x)
}

/// See [`shown`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shown(pub f64);

impl fmt::Display for Shown {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let x = self.0;
        if x == 0.0 || !x.is_finite() || (1e-4..1e9).contains(&x.abs()) {
            write!(f, "{x}")
        } else {
            write!(f, "{x:e}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extremes_take_an_exponent_and_everyday_values_do_not() {
        let s = |x: f64| shown(&x).to_string();
        assert_eq!(s(1e300), "1e300");
        assert_eq!(s(-1e308), "-1e308");
        assert_eq!(s(2.5e-7), "2.5e-7");
        assert_eq!(s(0.05), "0.05");
        assert_eq!(s(-12.0), "-12");
        assert_eq!(s(123456789.0), "123456789");
        assert_eq!(s(0.0), "0");
        assert_eq!(s(f64::NAN), "NaN");
        assert_eq!(s(f64::NEG_INFINITY), "-inf");
    }
}
