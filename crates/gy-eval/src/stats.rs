//! Error statistics as evo reports them (numpy semantics: population std, median of the two
//! middle values for an even count).

use serde::Serialize;

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Statistics {
    pub rmse: f64,
    pub mean: f64,
    pub median: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
    pub sse: f64,
}

impl Statistics {
    /// Statistics of a non-empty error vector.
    pub fn from_errors(errors: &[f64]) -> Statistics {
        assert!(!errors.is_empty(), "statistics of no errors");
        let n = errors.len() as f64;
        let sse: f64 = errors.iter().map(|e| e * e).sum();
        let mean = errors.iter().sum::<f64>() / n;
        let var = errors.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / n;
        let mut sorted = errors.to_vec();
        sorted.sort_by(f64::total_cmp);
        let mid = sorted.len() / 2;
        let median = if sorted.len() % 2 == 1 {
            sorted[mid]
        } else {
            (sorted[mid - 1] + sorted[mid]) / 2.0
        };
        Statistics {
            rmse: (sse / n).sqrt(),
            mean,
            median,
            std: var.sqrt(),
            min: sorted[0],
            max: sorted[sorted.len() - 1],
            sse,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_numpy() {
        // numpy: rmse 2.7386127875258306, std 1.118033988749895, median 2.5
        let s = Statistics::from_errors(&[4.0, 1.0, 3.0, 2.0]);
        assert_eq!((s.mean, s.median, s.min, s.max, s.sse), (2.5, 2.5, 1.0, 4.0, 30.0));
        assert!((s.rmse - 2.7386127875258306).abs() < 1e-15);
        assert!((s.std - 1.118033988749895).abs() < 1e-15);
        assert_eq!(Statistics::from_errors(&[3.0, 1.0, 2.0]).median, 2.0);
    }
}
