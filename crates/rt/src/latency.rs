//! Latency statistics: nanosecond histograms (hdrhistogram) and their percentiles.
use hdrhistogram::Histogram;

/// p50/p99/p99.9/max of a histogram (µs).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl Percentiles {
    pub fn of(h: &Histogram<u64>) -> Self {
        if h.is_empty() {
            return Self::default();
        }
        Self {
            p50: h.value_at_quantile(0.5) as f64 / 1e3,
            p99: h.value_at_quantile(0.99) as f64 / 1e3,
            p999: h.value_at_quantile(0.999) as f64 / 1e3,
            max: h.max() as f64 / 1e3,
        }
    }
}

/// A histogram for nanosecond timings from 1 ns to 60 s, 3 significant digits.
pub fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid histogram bounds")
}
