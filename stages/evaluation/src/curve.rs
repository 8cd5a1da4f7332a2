//! The error measures of DESIGN.md §5 on per-vertex geodesic errors d_X(f(x), g(x)) of a
//! unit-area mesh, which are therefore already divided by √area: the Princeton error curve
//! and the correspondence rate of Kim et al. 2010.

/// The largest threshold of the Princeton error curve (errors over √area).
pub const PRINCETON_MAX_THRESHOLD: f64 = 0.25;

/// Threshold steps of the curve over [0, [`PRINCETON_MAX_THRESHOLD`]]: 100 steps of 0.0025,
/// so 0.05 and 0.1 are points of it.
pub const PRINCETON_STEPS: usize = 100;

/// The correspondence-rate threshold of Kim et al. 2010 on a unit-area mesh: an image counts
/// as correct when its error is below √(area / (20π)).
pub fn kim_threshold() -> f64 {
    (1.0 / (20.0 * std::f64::consts::PI)).sqrt()
}

/// The Princeton error curve: at each threshold, the fraction of scored vertices whose
/// error (over √area) is at most that threshold.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ErrorCurve {
    /// Thresholds, ascending, from 0 to [`PRINCETON_MAX_THRESHOLD`].
    pub thresholds: Vec<f64>,
    /// Fraction of vertices within each threshold, non-decreasing, in [0, 1].
    pub fractions: Vec<f64>,
}

/// Fraction of `errors` at most `threshold`; 0 for no errors.
pub fn fraction_within(errors: &[f64], threshold: f64) -> f64 {
    if errors.is_empty() {
        return 0.0;
    }
    errors.iter().filter(|&&e| e <= threshold).count() as f64 / errors.len() as f64
}

/// The Kim et al. correspondence rate: fraction of `errors` strictly below
/// [`kim_threshold`]; 0 for no errors.
pub fn correspondence_rate(errors: &[f64]) -> f64 {
    if errors.is_empty() {
        return 0.0;
    }
    let threshold = kim_threshold();
    errors.iter().filter(|&&e| e < threshold).count() as f64 / errors.len() as f64
}

/// The Princeton curve of `errors` at [`PRINCETON_STEPS`] + 1 evenly spaced thresholds.
pub fn princeton_curve(errors: &[f64]) -> ErrorCurve {
    let mut sorted = errors.to_vec();
    sorted.sort_by(f64::total_cmp);
    let thresholds: Vec<f64> = (0..=PRINCETON_STEPS)
        .map(|i| PRINCETON_MAX_THRESHOLD * i as f64 / PRINCETON_STEPS as f64)
        .collect();
    let fractions = thresholds
        .iter()
        .map(|&t| {
            if sorted.is_empty() {
                0.0
            } else {
                sorted.partition_point(|&e| e <= t) as f64 / sorted.len() as f64
            }
        })
        .collect();
    ErrorCurve {
        thresholds,
        fractions,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kim_threshold_is_the_radius_of_a_twentieth_of_the_area() {
        // π r² = area / 20 on a unit-area surface.
        let r = kim_threshold();
        assert!((std::f64::consts::PI * r * r - 0.05).abs() < 1e-15, "{r}");
        assert!((r - 0.126_156_626_101_008).abs() < 1e-12, "{r}");
    }

    #[test]
    fn curve_counts_errors_at_most_each_threshold() {
        let errors = [0.0, 0.05, 0.05 + 1e-9, 0.2, 0.3];
        let curve = princeton_curve(&errors);
        assert_eq!(curve.thresholds.len(), PRINCETON_STEPS + 1);
        assert_eq!(curve.thresholds[0], 0.0);
        assert_eq!(curve.thresholds[20], 0.05);
        assert_eq!(curve.thresholds[40], 0.1);
        assert_eq!(curve.thresholds[PRINCETON_STEPS], PRINCETON_MAX_THRESHOLD);
        assert_eq!(curve.fractions[0], 0.2);
        assert_eq!(curve.fractions[20], 0.4);
        assert_eq!(curve.fractions[21], 0.6);
        assert_eq!(curve.fractions[80], 0.8);
        assert_eq!(curve.fractions[PRINCETON_STEPS], 0.8);
        for (i, &t) in curve.thresholds.iter().enumerate() {
            assert_eq!(curve.fractions[i], fraction_within(&errors, t), "at {t}");
        }
    }

    #[test]
    fn correspondence_rate_is_strictly_below_the_threshold() {
        let r = kim_threshold();
        assert_eq!(correspondence_rate(&[0.0, r, r * 0.999, 1.0]), 0.5);
        assert_eq!(correspondence_rate(&[]), 0.0);
        assert_eq!(fraction_within(&[], 0.1), 0.0);
        assert!(princeton_curve(&[]).fractions.iter().all(|&f| f == 0.0));
    }
}
