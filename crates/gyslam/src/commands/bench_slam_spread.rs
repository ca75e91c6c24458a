//! `gyslam bench slam`, beyond the paper: how far the runs of one sequence spread, and whether
//! two modes differ by more than that. Threaded runs of the same sequence differ (which frames
//! local mapping has caught up with decides which points a frame sees), and at a few
//! millimetres of ATE a median of three swings by 10-40% between benchmarks
//! (docs/BENCHMARKS.md); "mode A is worse than mode B on this sequence" needs a test, not two
//! medians. The test is the Mann-Whitney U test (rank sum, two-sided, as
//! scipy.stats.mannwhitneyu's default: exact without ties when a side has at most 8 runs, the
//! normal approximation with tie correction and continuity otherwise): it assumes nothing about the
//! error's distribution, and the runs' ATE has heavy tails (a run that loses track costs 10x).
//! The approximation is statrs's; the exact p is computed here, because statrs 0.19.1's exact
//! branch returns the complement for equal sample sizes (1 - 1/252 instead of 2/252 for five
//! runs a side, all of one below all of the other; scipy gives 0.0079), which is the
//! benchmark's usual case.

use statrs::stats_tests::mannwhitneyu::{mannwhitneyu, MannWhitneyUMethod};
use statrs::stats_tests::Alternative;

/// The spread of one sequence and mode's figures over its runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    pub median: f64,
    pub min: f64,
    pub max: f64,
}

impl Spread {
    /// `None` for no values (or any non-finite one).
    pub fn of(values: &[f64]) -> Option<Spread> {
        if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let stats = gy_eval::Statistics::from_errors(values);
        Some(Spread {
            median: stats.median,
            min: stats.min,
            max: stats.max,
        })
    }
}

/// Mode `a`'s runs against mode `b`'s on one sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RankTest {
    /// U of `a`: the pairs (a run, b run) where `a`'s figure is higher, ties counting half.
    pub u: f64,
    /// Two-sided p-value of "both come from the same distribution".
    pub p: f64,
    /// `a`'s median over `b`'s.
    pub median_ratio: f64,
}

/// Below this p, the report calls a difference more than the runs' spread.
pub const SIGNIFICANCE: f64 = 0.05;

impl RankTest {
    /// `None` when either side has no run or a non-finite figure.
    pub fn of(a: &[f64], b: &[f64]) -> Option<RankTest> {
        let (sa, sb) = (Spread::of(a)?, Spread::of(b)?);
        let u: f64 = a
            .iter()
            .flat_map(|x| b.iter().map(move |y| (x, y)))
            .map(|(x, y)| match x.total_cmp(y) {
                std::cmp::Ordering::Greater => 1.0,
                std::cmp::Ordering::Equal => 0.5,
                std::cmp::Ordering::Less => 0.0,
            })
            .sum();
        let mut pooled: Vec<f64> = a.iter().chain(b).copied().collect();
        pooled.sort_by(f64::total_cmp);
        let ties = pooled.windows(2).any(|w| w[0] == w[1]);
        let p = if !ties && a.len().min(b.len()) <= 8 {
            let larger = u.max((a.len() * b.len()) as f64 - u) as usize;
            (2.0 * exact_upper_tail(a.len(), b.len(), larger)).min(1.0)
        } else {
            let method = MannWhitneyUMethod::AsymptoticInclContinuityCorrection;
            mannwhitneyu(a, b, method, Alternative::TwoSided).ok()?.1
        };
        Some(RankTest {
            u,
            p,
            median_ratio: sa.median / sb.median,
        })
    }

    /// "lower", "higher" (at p < [`SIGNIFICANCE`]) or "within the spread".
    pub fn verdict(&self, na: usize, nb: usize) -> &'static str {
        if self.p >= SIGNIFICANCE {
            "within the spread"
        } else if self.u < (na * nb) as f64 / 2.0 {
            "lower"
        } else {
            "higher"
        }
    }
}

/// P(U >= u) under the null hypothesis, without ties: the share of the C(n + m, n) equally
/// likely orderings of the pooled runs in which U reaches u. Counts by the recurrence
/// c(n, m, u) = c(n - 1, m, u - m) + c(n, m - 1, u) (the largest value is from the first
/// sample or from the second).
fn exact_upper_tail(n: usize, m: usize, u: usize) -> f64 {
    // counts[i][j]: the distribution of U for i and j runs, as a vector over u.
    let mut counts: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); m + 1]; n + 1];
    for i in 0..=n {
        for j in 0..=m {
            counts[i][j] = if i == 0 || j == 0 {
                vec![1.0]
            } else {
                let mut c = vec![0.0; i * j + 1];
                for (k, &v) in counts[i - 1][j].iter().enumerate() {
                    c[k + j] += v;
                }
                for (k, &v) in counts[i][j - 1].iter().enumerate() {
                    c[k] += v;
                }
                c
            };
        }
    }
    let dist = &counts[n][m];
    let total: f64 = dist.iter().sum();
    dist.iter().skip(u).sum::<f64>() / total
}

/// The smallest two-sided p the exact test can give with `n` and `m` runs (every run of one
/// side below every run of the other): 2 / C(n + m, n). Three runs a side cannot go below 0.1.
pub fn smallest_p(n: usize, m: usize) -> f64 {
    let mut arrangements = 1.0f64;
    for i in 0..n.min(m) {
        arrangements = arrangements * (n + m - i) as f64 / (i + 1) as f64;
    }
    (2.0 / arrangements).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_median_min_max() {
        assert_eq!(
            Spread::of(&[3.0, 1.0, 2.0]),
            Some(Spread {
                median: 2.0,
                min: 1.0,
                max: 3.0
            })
        );
        assert_eq!(Spread::of(&[4.0, 1.0]).unwrap().median, 2.5);
        assert_eq!(Spread::of(&[]), None);
        assert_eq!(Spread::of(&[1.0, f64::NAN]), None);
    }

    #[test]
    fn rank_test_matches_scipy() {
        // scipy.stats.mannwhitneyu([19, 22, 16, 29, 24], [20, 11, 17, 12]): U 17, p 0.1111
        // (exact, two-sided).
        let t = RankTest::of(&[19.0, 22.0, 16.0, 29.0, 24.0], &[20.0, 11.0, 17.0, 12.0]).unwrap();
        assert_eq!(t.u, 17.0);
        assert!((t.p - 0.111_111_111_111_111_1).abs() < 1e-12, "{t:?}");
        assert_eq!(t.verdict(5, 4), "within the spread");
        // Five runs a side, all of `a` below all of `b`: p = 2 / C(10, 5).
        let a = [1.0, 1.1, 1.2, 1.3, 1.4];
        let b = [2.0, 2.1, 2.2, 2.3, 2.4];
        let t = RankTest::of(&a, &b).unwrap();
        assert_eq!(t.u, 0.0);
        assert!((t.p - 2.0 / 252.0).abs() < 1e-12, "{t:?}");
        assert!((t.p - smallest_p(5, 5)).abs() < 1e-12);
        assert_eq!(t.verdict(5, 5), "lower");
        assert_eq!(RankTest::of(&b, &a).unwrap().verdict(5, 5), "higher");
        assert!((t.median_ratio - 1.2 / 2.2).abs() < 1e-12);
        // Three runs a side can never be told apart at 5%.
        assert!((smallest_p(3, 3) - 0.1).abs() < 1e-12);
        let t = RankTest::of(&[1.0, 1.1, 1.2], &[2.0, 2.1, 2.2]).unwrap();
        assert_eq!(t.verdict(3, 3), "within the spread");
        // Interleaved: scipy 0.5476.
        let t = RankTest::of(&[1.0, 2.0, 5.0, 7.0, 9.0], &[3.0, 4.0, 6.0, 8.0, 10.0]).unwrap();
        assert_eq!(t.u, 9.0);
        assert!((t.p - 0.547_619_047_619_047_7).abs() < 1e-12, "{t:?}");
        // Ties: the normal approximation, as scipy (0.06360 for three identical runs against
        // three others; 1.0 for all identical: sequential mode, or a deterministic sequence).
        let t = RankTest::of(&[2.456, 2.456, 2.456], &[2.29, 2.42, 2.44]).unwrap();
        assert_eq!(t.u, 9.0);
        assert!((t.p - 0.063_602_569_620_753_67).abs() < 1e-9, "{t:?}");
        let t = RankTest::of(&[2.0, 2.0, 2.0], &[2.0, 2.0, 2.0]).unwrap();
        assert!((t.p - 1.0).abs() < 1e-12, "{t:?}");
        // Ten runs against three, no ties: still exact, as scipy decides by the smaller side
        // (0.468531; its normal approximation would give 0.4469).
        let ten = [1.5, 2.5, 3.5, 4.5, 5.5, 6.5, 7.5, 8.5, 9.5, 10.5];
        let t = RankTest::of(&ten, &[3.0, 9.0, 11.0]).unwrap();
        assert_eq!(t.u, 10.0);
        assert!((t.p - 0.468_531_468_531_468_5).abs() < 1e-12, "{t:?}");
        assert_eq!(RankTest::of(&[], &[1.0]), None);
    }
}
