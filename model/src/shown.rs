//! How a number someone typed is printed back in an error message: as written for everyday
//! magnitudes, in exponent form for the extremes, so `latency = 1e300` is not echoed as a line of
//! three hundred digits (Rust's `Display` for `f64` never uses an exponent).

use std::fmt;

/// `x` for an error message: plain between 10⁻⁴ and 10⁹ (and for 0, NaN and ±∞), else `1e300`.
pub fn shown(x: &f64) -> Shown {
    Shown { value: *x, decimals: None }
}

/// [`shown`] with three decimals in the plain range (a measured figure rather than a typed one):
/// `0.028`, `1e308`.
pub fn shown3(x: &f64) -> Shown {
    Shown { value: *x, decimals: Some(3) }
}

/// A number as [`shown`] or [`shown3`] prints it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shown {
    value: f64,
    decimals: Option<usize>,
}

impl fmt::Display for Shown {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let x = self.value;
        if x == 0.0 || !x.is_finite() || (1e-4..1e9).contains(&x.abs()) {
            match self.decimals {
                Some(d) => write!(f, "{x:.d$}"),
                None => write!(f, "{x}"),
            }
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
        assert_eq!(shown3(&0.027860917482187598).to_string(), "0.028");
        assert_eq!(shown3(&1e308).to_string(), "1e308");
    }
}
