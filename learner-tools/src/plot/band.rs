//! The mean and min–max band of a group's curves on a common x grid.

use super::runs::Curve;

/// A group's curves summarized: at each `x`, the mean, the least and the greatest value.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Band {
    pub x: Vec<f64>,
    pub mean: Vec<f64>,
    pub min: Vec<f64>,
    pub max: Vec<f64>,
}

impl Band {
    /// The curves on one grid: every x of any curve within the range all of them cover (so no
    /// value is extrapolated, and where a seed is shorter the band ends with it), each curve
    /// interpolated linearly there. Seeds of one config log the same steps, so on the steps axis
    /// the grid is their own points and nothing is interpolated but across skipped nulls. Empty
    /// when the curves share no x range (or there are none).
    pub fn of(curves: &[&Curve]) -> Self {
        let covered = curves
            .iter()
            .map(|c| Some((*c.x.first()?, *c.x.last()?)))
            .try_fold((f64::NEG_INFINITY, f64::INFINITY), |(lo, hi), range| {
                range.map(|(first, last)| (lo.max(first), hi.min(last)))
            });
        let Some((lo, hi)) = covered.filter(|(lo, hi)| !curves.is_empty() && lo <= hi) else {
            return Self::default();
        };
        let mut grid: Vec<f64> = curves
            .iter()
            .flat_map(|c| c.x.iter().copied())
            .filter(|x| (lo..=hi).contains(x))
            .collect();
        grid.sort_by(f64::total_cmp);
        grid.dedup();
        let mut band = Self::default();
        for x in grid {
            let values: Vec<f64> = curves.iter().map(|c| interpolate(c, x)).collect();
            band.x.push(x);
            band.mean
                .push(values.iter().sum::<f64>() / values.len() as f64);
            band.min
                .push(values.iter().copied().fold(f64::INFINITY, f64::min));
            band.max
                .push(values.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        }
        band
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

/// `curve` at `x`, linear between its neighbouring points; `x` lies within the curve's range.
fn interpolate(curve: &Curve, x: f64) -> f64 {
    let right = curve.x.partition_point(|&p| p < x);
    if right == curve.x.len() {
        return curve.y[right - 1];
    }
    if curve.x[right] == x || right == 0 {
        return curve.y[right];
    }
    let (x0, x1) = (curve.x[right - 1], curve.x[right]);
    let (y0, y1) = (curve.y[right - 1], curve.y[right]);
    y0 + (y1 - y0) * (x - x0) / (x1 - x0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(points: &[(f64, f64)]) -> Curve {
        Curve {
            x: points.iter().map(|p| p.0).collect(),
            y: points.iter().map(|p| p.1).collect(),
        }
    }

    /// Invariant: on the common range, the grid is the union of the curves' x, each curve
    /// interpolated linearly, mean/min/max taken across curves; outside it nothing is drawn.
    #[test]
    fn mean_and_band_on_the_common_grid() {
        let a = curve(&[(0.0, 0.0), (2.0, 2.0), (4.0, 4.0)]);
        let b = curve(&[(1.0, 10.0), (3.0, 30.0), (5.0, 50.0)]);
        let band = Band::of(&[&a, &b]);
        assert_eq!(band.x, [1.0, 2.0, 3.0, 4.0]);
        // b at 2 and 4 is interpolated (20, 40); a at 1 and 3 (1, 3).
        assert_eq!(band.min, [1.0, 2.0, 3.0, 4.0]);
        assert_eq!(band.max, [10.0, 20.0, 30.0, 40.0]);
        assert_eq!(band.mean, [5.5, 11.0, 16.5, 22.0]);
    }

    /// One curve is its own mean, min and max, point for point.
    #[test]
    fn one_curve_is_its_own_band() {
        let a = curve(&[(0.0, 3.0), (1.0, -1.0), (7.0, 2.5)]);
        let band = Band::of(&[&a]);
        assert_eq!(band.x, a.x);
        assert_eq!(band.mean, a.y);
        assert_eq!(band.min, a.y);
        assert_eq!(band.max, a.y);
    }

    /// Curves that share no x range, or none at all, give an empty band.
    #[test]
    fn disjoint_curves_give_no_band() {
        let a = curve(&[(0.0, 1.0), (1.0, 1.0)]);
        let b = curve(&[(2.0, 1.0), (3.0, 1.0)]);
        assert!(Band::of(&[&a, &b]).is_empty());
        assert!(Band::of(&[]).is_empty());
        assert!(Band::of(&[&a, &Curve::default()]).is_empty());
    }
}
