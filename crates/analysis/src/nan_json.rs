//! Reading back the NaN that JSON cannot hold. serde_json writes a non-finite f64 as `null`
//! (a study whose every sample was rejected has no quantiles); these read `null` as NaN, so a
//! study's own output always reads back (`levsim robust merge`).
use serde::{Deserialize, Deserializer};

/// An f64, `null` read as NaN.
pub fn f64<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// `N` entries, each `null` read as NaN.
fn exactly<E: serde::de::Error, const N: usize>(v: Vec<Option<f64>>) -> Result<[f64; N], E> {
    let n = v.len();
    let values: Vec<f64> = v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect();
    values
        .try_into()
        .map_err(|_| E::invalid_length(n, &format!("{N} numbers").as_str()))
}

/// An array of f64, each `null` read as NaN.
pub fn array<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<[f64; N], D::Error> {
    exactly(Vec::<Option<f64>>::deserialize(d)?)
}

/// An optional array of f64, each `null` inside read as NaN.
pub fn opt_array<'de, D: Deserializer<'de>, const N: usize>(
    d: D,
) -> Result<Option<[f64; N]>, D::Error> {
    Option::<Vec<Option<f64>>>::deserialize(d)?
        .map(exactly)
        .transpose()
}

/// A vector of f64, each `null` read as NaN.
pub fn vec<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(Vec::<Option<f64>>::deserialize(d)?
        .into_iter()
        .map(|v| v.unwrap_or(f64::NAN))
        .collect())
}
