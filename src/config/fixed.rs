//! Fixed-size number arrays that reject the wrong number of elements in both directions.
//!
//! serde's own `[T; N]` reads the first N elements of a TOML array and silently drops the rest
//! (`gravity = [1, 2, 3, 4, 5]` became `[1, 2, 3]`); these read every element, so a longer array
//! is an error that says how many were given and how many are expected.

use serde::de::{Deserializer, Error, IgnoredAny, SeqAccess, Visitor};
use std::fmt;

struct Exact<const N: usize>;

impl<'de, const N: usize> Visitor<'de> for Exact<N> {
    type Value = [f64; N];

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "an array of exactly {N} numbers")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut out = [0.0; N];
        for (i, slot) in out.iter_mut().enumerate() {
            *slot = seq
                .next_element::<f64>()?
                .ok_or_else(|| A::Error::invalid_length(i, &self))?;
        }
        // Count the surplus (the file size is capped, so this is bounded).
        let mut extra = 0usize;
        while seq.next_element::<IgnoredAny>()?.is_some() {
            extra += 1;
        }
        if extra > 0 {
            return Err(A::Error::invalid_length(N + extra, &self));
        }
        Ok(out)
    }
}

/// `#[serde(deserialize_with = "fixed::array")]` for `[f64; N]`.
pub fn array<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<[f64; N], D::Error> {
    d.deserialize_seq(Exact::<N>)
}

/// The same for an optional array (`Option<[f64; N]>`, with `#[serde(default)]`).
pub fn option_array<'de, D: Deserializer<'de>, const N: usize>(
    d: D,
) -> Result<Option<[f64; N]>, D::Error> {
    d.deserialize_seq(Exact::<N>).map(Some)
}

#[cfg(test)]
mod tests {
    #[derive(Debug, serde::Deserialize)]
    struct T {
        #[serde(deserialize_with = "super::array")]
        v: [f64; 3],
    }

    fn parse(text: &str) -> Result<[f64; 3], String> {
        toml::from_str::<T>(text)
            .map(|t| t.v)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn exact_length_is_required_both_ways() {
        assert_eq!(parse("v = [1, 2.5, -3]").unwrap(), [1.0, 2.5, -3.0]);
        let e = parse("v = [1, 2, 3, 4, 5]").unwrap_err();
        assert!(
            e.contains("invalid length 5") && e.contains("exactly 3"),
            "{e}"
        );
        let e = parse("v = [1, 2]").unwrap_err();
        assert!(
            e.contains("invalid length 2") && e.contains("exactly 3"),
            "{e}"
        );
        assert!(parse("v = [1, 2, \"x\"]").is_err());
        assert!(parse("v = 3").is_err());
    }
}
