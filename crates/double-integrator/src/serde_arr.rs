//! Serde support for `[f64; D]` with a const-generic `D` (serde itself only covers
//! fixed lengths up to 32 through separate impls, which a generic `D` cannot name).
//! Arrays are written as sequences and read back with a length check.

use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serializer};

pub(crate) fn serialize<S: Serializer, const D: usize>(
    x: &[f64; D],
    s: S,
) -> Result<S::Ok, S::Error> {
    s.collect_seq(x.iter())
}

pub(crate) fn deserialize<'de, De: Deserializer<'de>, const D: usize>(
    d: De,
) -> Result<[f64; D], De::Error> {
    let v = Vec::<f64>::deserialize(d)?;
    let n = v.len();
    v.try_into()
        .map_err(|_| De::Error::custom(format!("expected {D} coordinates, got {n}")))
}
