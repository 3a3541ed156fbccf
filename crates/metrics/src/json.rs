//! Metric values in JSON. serde_json writes a NaN (a metric with nothing to average) as `null`;
//! `nan_if_null` reads that back as NaN, so a metrics file round-trips through its struct.

use serde::{Deserialize, Deserializer};

/// `#[serde(deserialize_with = "uf_metrics::json::nan_if_null")]` on an f64 field.
pub fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// `#[serde(default = "uf_metrics::json::nan")]`: a field that older files lack reads as NaN.
pub fn nan() -> f64 {
    f64::NAN
}

#[cfg(test)]
mod tests {
    #[derive(serde::Serialize, serde::Deserialize)]
    struct M {
        #[serde(deserialize_with = "super::nan_if_null")]
        v: f64,
    }

    #[test]
    fn nan_round_trips_through_null() {
        let s = serde_json::to_string(&M { v: f64::NAN }).unwrap();
        assert_eq!(s, r#"{"v":null}"#);
        assert!(serde_json::from_str::<M>(&s).unwrap().v.is_nan());
        assert_eq!(serde_json::from_str::<M>(r#"{"v":0.25}"#).unwrap().v, 0.25);
    }
}
