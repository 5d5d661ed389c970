//! The statistics of the analysis: a sample's mean and t interval, Welch's two-sample t-test
//! and the Mann–Whitney U test. Distributions come from `statrs`; nothing here knows surveys.
//!
//! Undefined results are `None` or [`Testable::NotTestable`] with a reason, never NaN, so
//! that neither JSON nor the text table shows a NaN as if it were a number.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, Normal, StudentsT};

/// Mean, standard deviation and 95 % interval of a sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Number of values.
    pub n: usize,
    /// Mean; `None` with no values.
    pub mean: Option<f64>,
    /// Sample standard deviation (n − 1 denominator); `None` with fewer than 2 values.
    pub sd: Option<f64>,
    /// 95 % Student t interval of the mean, `mean ± t(0.975, n − 1) · sd / √n`; `None` with
    /// fewer than 2 values. A zero sd gives `[mean, mean]`.
    pub ci95: Option<(f64, f64)>,
}

/// A test's result, or why it could not be run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Testable<T> {
    /// The test ran.
    Tested(T),
    /// The test is undefined on these data.
    NotTestable {
        /// Why (e.g. "fewer than 2 ratings of il").
        reason: String,
    },
}

impl<T> Testable<T> {
    /// The result, if the test ran.
    pub fn tested(&self) -> Option<&T> {
        match self {
            Testable::Tested(t) => Some(t),
            Testable::NotTestable { .. } => None,
        }
    }
}

/// Welch's two-sample t-test (unequal variances) of `mean(a) − mean(b)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Welch {
    /// `(mean(a) − mean(b)) / √(var(a)/n_a + var(b)/n_b)`.
    pub t: f64,
    /// Welch–Satterthwaite degrees of freedom.
    pub df: f64,
    /// Two-sided p-value, `2 · P(T_df > |t|)`.
    pub p: f64,
}

/// The Mann–Whitney U test (Wilcoxon rank-sum) of `a` against `b`.
///
/// The p-value is the **normal approximation** with the tie correction of the variance and a
/// continuity correction of ½ (as R's `wilcox.test(exact = FALSE)` and SciPy's
/// `mannwhitneyu(method="asymptotic")`): fine at the study's sizes (tens of ratings per
/// method, where exact tables are moot with ties on a 7-point scale anyway).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MannWhitney {
    /// `U` of `a`: the number of pairs (x from a, y from b) with x > y, ties counting ½.
    pub u: f64,
    /// `(U − n_a n_b / 2 ∓ ½) / σ_U`, signed: positive when `a` tends to be larger.
    pub z: f64,
    /// Two-sided p-value from the standard normal, `2 · P(Z > |z|)`, at most 1.
    pub p: f64,
}

/// Mean, sd and 95 % t interval of `x`.
pub fn summary(x: &[f64]) -> Summary {
    let n = x.len();
    if n == 0 {
        return Summary {
            n,
            mean: None,
            sd: None,
            ci95: None,
        };
    }
    let m = mean(x);
    if n < 2 {
        return Summary {
            n,
            mean: Some(m),
            sd: None,
            ci95: None,
        };
    }
    let sd = variance(x, m).sqrt();
    let half = t_quantile_975((n - 1) as f64).map(|q| q * sd / (n as f64).sqrt());
    Summary {
        n,
        mean: Some(m),
        sd: Some(sd),
        ci95: half.map(|h| (m - h, m + h)),
    }
}

/// Welch's t-test of `a` against `b`; not testable with fewer than 2 values in either, or
/// when both have zero variance (the standard error is 0).
pub fn welch(a: &[f64], b: &[f64]) -> Testable<Welch> {
    if a.len() < 2 || b.len() < 2 {
        return not_testable("fewer than 2 ratings in a group");
    }
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (ma, mb) = (mean(a), mean(b));
    let (va, vb) = (variance(a, ma) / na, variance(b, mb) / nb);
    let se2 = va + vb;
    if se2 <= 0.0 || !se2.is_finite() {
        return not_testable("all ratings within each group are identical (zero variance)");
    }
    let t = (ma - mb) / se2.sqrt();
    let df = se2 * se2 / (va * va / (na - 1.0) + vb * vb / (nb - 1.0));
    match StudentsT::new(0.0, 1.0, df) {
        Ok(dist) => Testable::Tested(Welch {
            t,
            df,
            p: (2.0 * dist.sf(t.abs())).min(1.0),
        }),
        Err(_) => not_testable("the degrees of freedom are undefined"),
    }
}

/// The Mann–Whitney U test of `a` against `b` (see [`MannWhitney`]); not testable when either
/// is empty or every value is the same.
pub fn mann_whitney(a: &[f64], b: &[f64]) -> Testable<MannWhitney> {
    if a.is_empty() || b.is_empty() {
        return not_testable("a group has no ratings");
    }
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let n = na + nb;
    let mut all: Vec<(f64, bool)> = a
        .iter()
        .map(|&v| (v, true))
        .chain(b.iter().map(|&v| (v, false)))
        .collect();
    all.sort_by(|x, y| x.0.total_cmp(&y.0));
    // Mid-ranks over runs of ties, and Σ(t³ − t) over those runs for the variance.
    let mut rank_sum_a = 0.0;
    let mut ties = 0.0;
    let mut i = 0;
    while i < all.len() {
        let mut j = i;
        while j + 1 < all.len() && all[j + 1].0 == all[i].0 {
            j += 1;
        }
        let run = (j - i + 1) as f64;
        let mid_rank = (i + j) as f64 / 2.0 + 1.0;
        rank_sum_a += mid_rank * all[i..=j].iter().filter(|v| v.1).count() as f64;
        ties += run * run * run - run;
        i = j + 1;
    }
    let u = rank_sum_a - na * (na + 1.0) / 2.0;
    let mu = na * nb / 2.0;
    let var = na * nb / 12.0 * ((n + 1.0) - ties / (n * (n - 1.0)));
    if var <= 0.0 || !var.is_finite() {
        return not_testable("every rating is the same (no ranks to compare)");
    }
    let d = u - mu;
    let z = d.signum() * (d.abs() - 0.5).max(0.0) / var.sqrt();
    let p = Normal::new(0.0, 1.0).map_or(f64::NAN, |dist| (2.0 * dist.sf(z.abs())).min(1.0));
    Testable::Tested(MannWhitney { u, z, p })
}

fn not_testable<T>(reason: &str) -> Testable<T> {
    Testable::NotTestable {
        reason: reason.to_string(),
    }
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Sample variance (n − 1) about `m`.
fn variance(x: &[f64], m: f64) -> f64 {
    x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (x.len() - 1) as f64
}

fn t_quantile_975(df: f64) -> Option<f64> {
    StudentsT::new(0.0, 1.0, df)
        .ok()
        .map(|t| t.inverse_cdf(0.975))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} vs {b} (tolerance {tol})");
    }

    #[test]
    fn welch_by_hand() {
        // a = [5, 6, 7, 6]: mean 24/4 = 6, deviations -1 0 1 0, var = 2/3.
        // b = [3, 4, 4, 2, 5]: mean 18/5 = 3.6, deviations -0.6 0.4 0.4 -1.6 1.4,
        //   squares 0.36 0.16 0.16 2.56 1.96 = 5.2, var = 5.2/4 = 1.3.
        // va/na = (2/3)/4 = 1/6, vb/nb = 1.3/5 = 0.26, se² = 0.426667, se = 0.653197.
        // t = 2.4 / 0.653197 = 3.674235.
        // df = se⁴ / ((1/6)²/3 + 0.26²/4) = 0.182044 / (0.009259 + 0.0169) = 6.959083.
        let a = [5.0, 6.0, 7.0, 6.0];
        let b = [3.0, 4.0, 4.0, 2.0, 5.0];
        let w = welch(&a, &b).tested().cloned().expect("testable");
        close(w.t, 2.4 / (1.0f64 / 6.0 + 0.26).sqrt(), 1e-12);
        close(w.t, 3.674_234_614_174_767, 1e-9);
        let se2 = 1.0 / 6.0 + 0.26;
        close(
            w.df,
            se2 * se2 / ((1.0f64 / 6.0).powi(2) / 3.0 + 0.26f64.powi(2) / 4.0),
            1e-12,
        );
        // scipy.stats.ttest_ind(a, b, equal_var=False): statistic 3.6742346141747673,
        // df 6.959082542828825, pvalue 0.008001922858589377 (SciPy 1.x, computed once).
        close(w.df, WELCH_DF, 1e-9);
        close(w.df, 6.959_08, 1e-5);
        close(w.p, WELCH_P, 1e-6);
        // Symmetric: swapping the groups flips t and keeps df and p.
        let back = welch(&b, &a).tested().cloned().expect("testable");
        close(back.t, -w.t, 1e-12);
        close(back.p, w.p, 1e-12);
    }
    const WELCH_DF: f64 = 6.959_082_542_828_825;
    const WELCH_P: f64 = 0.008_001_922_858_589_377;

    #[test]
    fn summary_by_hand() {
        // [5, 6, 7, 6]: mean 6, sd √(2/3) = 0.816497, t(0.975, 3) = 3.182446,
        // half-width 3.182446 · 0.816497 / 2 = 1.299237.
        let s = summary(&[5.0, 6.0, 7.0, 6.0]);
        assert_eq!(s.n, 4);
        close(s.mean.unwrap(), 6.0, 1e-12);
        close(s.sd.unwrap(), (2.0f64 / 3.0).sqrt(), 1e-12);
        let (lo, hi) = s.ci95.unwrap();
        close(
            hi - 6.0,
            3.182_446_305_283_708 * (2.0f64 / 3.0).sqrt() / 2.0,
            1e-9,
        );
        close(6.0 - lo, hi - 6.0, 1e-12);
        // One value: a mean, no sd, no interval.
        let one = summary(&[4.0]);
        assert_eq!((one.mean, one.sd, one.ci95), (Some(4.0), None, None));
        let none = summary(&[]);
        assert_eq!((none.n, none.mean), (0, None));
        // Identical values: sd 0, the interval collapses to the mean.
        let same = summary(&[3.0, 3.0, 3.0]);
        assert_eq!((same.sd, same.ci95), (Some(0.0), Some((3.0, 3.0))));
    }

    #[test]
    fn welch_edge_cases_are_not_testable() {
        assert!(matches!(
            welch(&[1.0], &[2.0, 3.0]),
            Testable::NotTestable { .. }
        ));
        assert!(matches!(
            welch(&[4.0, 4.0, 4.0], &[2.0, 2.0]),
            Testable::NotTestable { .. }
        ));
        // One group constant, the other not: testable, df = n_b − 1.
        let w = welch(&[4.0, 4.0, 4.0], &[1.0, 2.0, 3.0])
            .tested()
            .cloned()
            .unwrap();
        close(w.df, 2.0, 1e-12);
    }

    #[test]
    fn mann_whitney_with_ties_by_hand() {
        // a = [5, 6, 7, 6], b = [3, 4, 4, 2, 5]; pooled sorted:
        //   2(b) 3(b) 4(b) 4(b) 5(a) 5(b) 6(a) 6(a) 7(a)
        //   ranks 1 2 3.5 3.5 5.5 5.5 7.5 7.5 9
        // R_a = 5.5 + 7.5 + 7.5 + 9 = 29.5, U_a = 29.5 − 4·5/2 = 19.5 (of 20 pairs).
        // ties: runs of 2 at 4, 5, 6 → Σ(t³ − t) = 3 · 6 = 18.
        // σ² = 4·5/12 · (10 − 18/(9·8)) = 1.666667 · 9.75 = 16.25.
        // z = (19.5 − 10 − 0.5) / √16.25 = 9 / 4.031129 = 2.232623.
        let a = [5.0, 6.0, 7.0, 6.0];
        let b = [3.0, 4.0, 4.0, 2.0, 5.0];
        let m = mann_whitney(&a, &b).tested().cloned().expect("testable");
        close(m.u, 19.5, 1e-12);
        close(m.z, 9.0 / 16.25f64.sqrt(), 1e-12);
        // scipy.stats.mannwhitneyu(a, b, method="asymptotic"): statistic 19.5, pvalue 0.025573669368214636.
        close(m.p, MW_P, 1e-6);
        let back = mann_whitney(&b, &a).tested().cloned().expect("testable");
        close(back.u, 0.5, 1e-12);
        close(back.z, -m.z, 1e-12);
        close(back.p, m.p, 1e-12);
        // Equal samples: U at its mean, z 0, p 1.
        let eq = mann_whitney(&[1.0, 2.0], &[1.0, 2.0])
            .tested()
            .cloned()
            .unwrap();
        assert_eq!((eq.u, eq.z, eq.p), (2.0, 0.0, 1.0));
        assert!(matches!(
            mann_whitney(&[3.0, 3.0], &[3.0]),
            Testable::NotTestable { .. }
        ));
        assert!(matches!(
            mann_whitney(&[], &[3.0]),
            Testable::NotTestable { .. }
        ));
    }
    const MW_P: f64 = 0.025_573_669_368_214_636;
}
