//! Numbers whose range is part of their type. serde checks it where a
//! scenario is read (`try_from`), so a bad value is refused with its key's
//! path and line, and the code that holds one need not check it again. They
//! serialize as the plain number.

use serde::{Deserialize, Serialize};

/// A finite number > 0.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct Positive(f64);

/// A finite number ≥ 0.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct NonNegative(f64);

/// Three finite numbers (a position or a velocity).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(try_from = "[f64; 3]", into = "[f64; 3]")]
pub struct Finite3([f64; 3]);

impl Positive {
    /// The number.
    pub const fn get(self) -> f64 {
        self.0
    }
}

impl NonNegative {
    /// The number.
    pub const fn get(self) -> f64 {
        self.0
    }
}

impl Finite3 {
    /// The three numbers.
    pub const fn get(self) -> [f64; 3] {
        self.0
    }
}

impl TryFrom<f64> for Positive {
    type Error = String;
    fn try_from(v: f64) -> Result<Self, String> {
        if v.is_finite() && v > 0.0 {
            Ok(Positive(v))
        } else {
            Err(format!("must be a finite number > 0 (got {v})"))
        }
    }
}

impl TryFrom<f64> for NonNegative {
    type Error = String;
    fn try_from(v: f64) -> Result<Self, String> {
        if v.is_finite() && v >= 0.0 {
            Ok(NonNegative(v))
        } else {
            Err(format!("must be a finite number >= 0 (got {v})"))
        }
    }
}

impl TryFrom<[f64; 3]> for Finite3 {
    type Error = String;
    fn try_from(v: [f64; 3]) -> Result<Self, String> {
        if v.iter().all(|c| c.is_finite()) {
            Ok(Finite3(v))
        } else {
            Err(format!("must be three finite numbers (got {v:?})"))
        }
    }
}

impl From<Positive> for f64 {
    fn from(v: Positive) -> f64 {
        v.0
    }
}

impl From<NonNegative> for f64 {
    fn from(v: NonNegative) -> f64 {
        v.0
    }
}

impl From<Finite3> for [f64; 3] {
    fn from(v: Finite3) -> [f64; 3] {
        v.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_hold() {
        assert_eq!(Positive::try_from(0.5).map(Positive::get), Ok(0.5));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = Positive::try_from(bad).unwrap_err();
            assert!(e.contains("> 0"), "{e}");
        }
        assert_eq!(NonNegative::try_from(0.0).map(NonNegative::get), Ok(0.0));
        for bad in [-1e-9, f64::NAN, f64::NEG_INFINITY] {
            assert!(NonNegative::try_from(bad).unwrap_err().contains(">= 0"));
        }
        assert_eq!(
            Finite3::try_from([1.0, 2.0, 3.0]).map(Finite3::get),
            Ok([1.0, 2.0, 3.0])
        );
        assert!(Finite3::try_from([1.0, f64::NAN, 3.0]).is_err());
        assert_eq!(Finite3::default().get(), [0.0; 3]);
    }

    #[derive(Debug, Deserialize, Serialize)]
    struct Doc {
        a: Positive,
        b: NonNegative,
        c: Finite3,
    }

    #[test]
    fn serde_checks_and_writes_the_plain_number() {
        let d: Doc = toml::from_str("a = 2\nb = 0.0\nc = [1, 2.5, 3]\n").unwrap();
        assert_eq!((d.a.get(), d.b.get(), d.c.get()), (2.0, 0.0, [1.0, 2.5, 3.0]));
        assert_eq!(toml::to_string(&d).unwrap(), "a = 2.0\nb = 0.0\nc = [1.0, 2.5, 3.0]\n");
        let e = toml::from_str::<Doc>("a = -2.0\nb = 0.0\nc = [1, 2, 3]\n").unwrap_err();
        assert!(e.message().contains("must be a finite number > 0 (got -2)"), "{e}");
    }
}
