//! Descriptive statistics and the one-tailed Wilcoxon signed-rank test behind `orchestrator sweep`.
//!
//! The thesis reports, per map and team size, the mean completion time and redundancy over 25 runs
//! from random starts and the percentage improvement of the proposed algorithm over each baseline
//! (Tables 4.1-4.3, section 4.9.2; Tables 5.1-5.3, section 5.9.1). It gives no spread and no test
//! of significance. A sweep adds both: the sample standard deviation, and a paired test of "a needs
//! fewer iterations (or less redundancy) than b" over runs that share a seed, hence start positions.
//!
//! The test is meant to agree with SciPy, so that a reader can check a sweep's summary with a
//! one-liner: [`wilcoxon_less`] returns what `scipy.stats.wilcoxon(a, b, alternative="less",
//! method=...)` returns with its defaults otherwise (`zero_method="wilcox"`, `correction=False`),
//! using `method="exact"` when the exact null distribution applies and `method="asymptotic"`
//! otherwise. This module is pure arithmetic: no IO, no allocation beyond small vectors.

use std::f64::consts::FRAC_1_SQRT_2;

/// The largest sample for which the exact null distribution is used, as in SciPy's `method="auto"`.
///
/// The subset-sum counts for n = 50 are at most 2^50, so they fit in `u64` and their running sum
/// converts to `f64` without rounding; that is what makes the exact p-value exact.
pub const EXACT_MAX_N: usize = 50;

/// The arithmetic mean, or `None` for an empty sample.
pub fn mean(sample: &[f64]) -> Option<f64> {
    if sample.is_empty() {
        return None;
    }
    Some(sample.iter().sum::<f64>() / sample.len() as f64)
}

/// The sample standard deviation (denominator n - 1), or `None` for fewer than two values, where
/// it is undefined.
pub fn sample_sd(sample: &[f64]) -> Option<f64> {
    if sample.len() < 2 {
        return None;
    }
    let centre = mean(sample)?;
    // Two passes rather than a running sum of squares: the values (hundreds of iterations that
    // differ by a few) would otherwise lose most of their significant digits to cancellation.
    let squares: f64 = sample.iter().map(|x| (x - centre) * (x - centre)).sum();
    Some((squares / (sample.len() - 1) as f64).sqrt())
}

/// How a p-value was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum WilcoxonMethod {
    /// The exact null distribution of R+ over all 2^n sign assignments.
    Exact,
    /// The normal approximation with tie-corrected variance and no continuity correction.
    Asymptotic,
}

/// The outcome of [`wilcoxon_less`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Wilcoxon {
    /// R+, the sum of the (average) ranks of |d| over the positive differences d = a - b. It is
    /// NaN when a difference is NaN.
    pub statistic: f64,
    /// The probability, under the null hypothesis of differences symmetric about zero, of an R+ no
    /// larger than the one observed. `None` when it is undefined: no non-zero difference is left
    /// (SciPy returns NaN there), or a difference is NaN.
    pub p_value: Option<f64>,
    /// The number of pairs used, after zero differences are dropped.
    pub n: usize,
    /// Which distribution gave the p-value.
    pub method: WilcoxonMethod,
}

/// The one-tailed Wilcoxon signed-rank test of "a is lower than b" over paired samples.
///
/// `pairs` holds (a_i, b_i). Zero differences are dropped before ranking (Wilcoxon's own
/// treatment). With at most [`EXACT_MAX_N`] differences left, no zero dropped and no two equal
/// |d|, the p-value is P(R+ <= r_plus) under the exact null distribution; otherwise it is
/// Φ((r_plus - n(n+1)/4) / σ) with σ² = n(n+1)(2n+1)/24 - Σ(t³ - t)/48 over groups of t tied |d|.
/// The exact distribution assumes integer ranks, so zeros and ties fall back to the approximation
/// rather than to SciPy's permutation test, which would need a random generator to be reproducible.
pub fn wilcoxon_less(pairs: &[(f64, f64)]) -> Wilcoxon {
    let all: Vec<f64> = pairs.iter().map(|(a, b)| a - b).collect();
    let zeros = all.iter().filter(|d| **d == 0.0).count();
    let differences: Vec<f64> = all.into_iter().filter(|d| *d != 0.0).collect();
    let n = differences.len();

    if differences.iter().any(|d| d.is_nan()) {
        return Wilcoxon { statistic: f64::NAN, p_value: None, n, method: WilcoxonMethod::Asymptotic };
    }

    let ranking = rank_magnitudes(&differences);
    let statistic: f64 = differences.iter().zip(&ranking.ranks).filter(|(d, _)| **d > 0.0).map(|(_, rank)| rank).sum();

    if n == 0 {
        return Wilcoxon { statistic, p_value: None, n, method: WilcoxonMethod::Asymptotic };
    }

    if n <= EXACT_MAX_N && zeros == 0 && ranking.tie_term == 0.0 {
        // Without ties every rank is an integer, so R+ is an exact integer in f64.
        let r_plus = statistic as usize;
        return Wilcoxon { statistic, p_value: Some(exact_cdf(n, r_plus)), n, method: WilcoxonMethod::Exact };
    }

    let count = n as f64;
    let centre = count * (count + 1.0) / 4.0;
    let variance = (count * (count + 1.0) * (2.0 * count + 1.0) - ranking.tie_term / 2.0) / 24.0;
    // For n >= 1 the variance is positive even when every |d| is tied (it is then n(n+1)²/16),
    // so the division is safe.
    let z = (statistic - centre) / variance.sqrt();
    Wilcoxon { statistic, p_value: Some(normal_cdf(z)), n, method: WilcoxonMethod::Asymptotic }
}

/// Average ranks of |d| (1-based, ties share the mean of their positions) and Σ(t³ - t) over the
/// groups of t equal magnitudes.
struct Ranking {
    ranks: Vec<f64>,
    tie_term: f64,
}

fn rank_magnitudes(differences: &[f64]) -> Ranking {
    let mut order: Vec<usize> = (0..differences.len()).collect();
    // The caller has rejected NaN, so the total order agrees with numeric order here.
    order.sort_by(|i, j| differences[*i].abs().total_cmp(&differences[*j].abs()));
    let mut ranks = vec![0.0; differences.len()];
    let mut tie_term = 0.0;
    let mut start = 0;
    while start < order.len() {
        let magnitude = differences[order[start]].abs();
        let mut end = start + 1;
        while end < order.len() && differences[order[end]].abs() == magnitude {
            end += 1;
        }
        // Positions start..end hold ranks start+1..=end; their mean is (start + 1 + end) / 2.
        let shared = (start + 1 + end) as f64 / 2.0;
        for index in &order[start..end] {
            ranks[*index] = shared;
        }
        let tied = (end - start) as f64;
        tie_term += tied * tied * tied - tied;
        start = end;
    }
    Ranking { ranks, tie_term }
}

/// P(R+ <= r_plus) when each of the ranks 1..=n is positive with probability 1/2, independently.
///
/// The number of sign assignments with R+ = s is the number of subsets of {1, ..., n} summing to
/// s, counted by the usual 0/1-knapsack recurrence; dividing by 2^n gives the probability.
fn exact_cdf(n: usize, r_plus: usize) -> f64 {
    debug_assert!(n <= EXACT_MAX_N);
    let largest = n * (n + 1) / 2;
    let mut counts = vec![0u64; largest + 1];
    counts[0] = 1;
    for rank in 1..=n {
        // Downwards, so that each rank joins a subset at most once.
        for sum in (rank..=rank * (rank + 1) / 2).rev() {
            counts[sum] += counts[sum - rank];
        }
    }
    let at_most: u64 = counts[..=r_plus.min(largest)].iter().sum();
    // Both numbers are at most 2^50, hence exact in f64, and the quotient by a power of two is
    // exact too unless it underflows, which it cannot at n <= 50.
    at_most as f64 / (n as f64).exp2()
}

/// Φ, the standard normal distribution function.
///
/// Arranged as Cephes' `ndtr` (which SciPy uses): erf near the centre, where 1 - erfc would
/// cancel, and erfc in the tails, where it keeps full relative precision down to ~1e-300.
pub fn normal_cdf(z: f64) -> f64 {
    let x = z * FRAC_1_SQRT_2;
    if x.abs() < FRAC_1_SQRT_2 {
        0.5 + 0.5 * erf(x)
    } else {
        let tail = 0.5 * erfc(x.abs());
        if x > 0.0 {
            1.0 - tail
        } else {
            tail
        }
    }
}

// W. J. Cody's rational Chebyshev approximations ("Rational Chebyshev approximations for the
// error function", Math. Comp. 23 (1969), 631-637, as coded in Netlib SPECFUN's CALERF), good to
// about 1e-16 relative in double precision. A/B approximate erf on |x| <= 0.46875, C/D
// exp(x²)·erfc(x) on (0.46875, 4], P/Q the asymptotic series of exp(x²)·x·erfc(x) beyond 4.
// The tables keep their published digits.
#[allow(clippy::excessive_precision)]
const ERF_A: [f64; 5] =
    [3.16112374387056560e00, 1.13864154151050156e02, 3.77485237685302021e02, 3.20937758913846947e03, 1.85777706184603153e-1];
#[allow(clippy::excessive_precision)]
const ERF_B: [f64; 4] = [2.36012909523441209e01, 2.44024637934444173e02, 1.28261652607737228e03, 2.84423683343917062e03];
#[allow(clippy::excessive_precision)]
const ERFC_C: [f64; 9] = [
    5.64188496988670089e-1,
    8.88314979438837594e00,
    6.61191906371416295e01,
    2.98635138197400131e02,
    8.81952221241769090e02,
    1.71204761263407058e03,
    2.05107837782607147e03,
    1.23033935479799725e03,
    2.15311535474403846e-8,
];
#[allow(clippy::excessive_precision)]
const ERFC_D: [f64; 8] = [
    1.57449261107098347e01,
    1.17693950891312499e02,
    5.37181101862009858e02,
    1.62138957456669019e03,
    3.29079923573345963e03,
    4.36261909014324716e03,
    3.43936767414372164e03,
    1.23033935480374942e03,
];
#[allow(clippy::excessive_precision)]
const ERFC_P: [f64; 6] = [
    3.05326634961232344e-1,
    3.60344899949804439e-1,
    1.25781726111229246e-1,
    1.60837851487422766e-2,
    6.58749161529837803e-4,
    1.63153871373020978e-2,
];
#[allow(clippy::excessive_precision)]
const ERFC_Q: [f64; 5] =
    [2.56852019228982242e00, 1.87295284992346047e00, 5.27905102951428412e-1, 6.05183413124413191e-2, 2.33520497626869185e-3];
#[allow(clippy::excessive_precision)]
const ONE_OVER_SQRT_PI: f64 = 5.6418958354775628695e-1;
/// Beyond this erfc(x) is below the smallest subnormal double.
const ERFC_ZERO_BEYOND: f64 = 26.543;

/// The error function.
pub fn erf(x: f64) -> f64 {
    if x.abs() <= 0.46875 {
        erf_central(x)
    } else {
        let upper = 1.0 - erfc_positive(x.abs());
        if x < 0.0 {
            -upper
        } else {
            upper
        }
    }
}

/// The complementary error function, 1 - erf(x), accurate in relative terms for large x.
pub fn erfc(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x.abs() <= 0.46875 {
        return 1.0 - erf_central(x);
    }
    let upper = erfc_positive(x.abs());
    if x < 0.0 {
        2.0 - upper
    } else {
        upper
    }
}

fn erf_central(x: f64) -> f64 {
    let square = x * x;
    let mut numerator = ERF_A[4] * square;
    let mut denominator = square;
    for i in 0..3 {
        numerator = (numerator + ERF_A[i]) * square;
        denominator = (denominator + ERF_B[i]) * square;
    }
    x * (numerator + ERF_A[3]) / (denominator + ERF_B[3])
}

/// erfc(y) for y > 0.46875.
fn erfc_positive(y: f64) -> f64 {
    let scaled = if y <= 4.0 {
        let mut numerator = ERFC_C[8] * y;
        let mut denominator = y;
        for i in 0..7 {
            numerator = (numerator + ERFC_C[i]) * y;
            denominator = (denominator + ERFC_D[i]) * y;
        }
        (numerator + ERFC_C[7]) / (denominator + ERFC_D[7])
    } else if y < ERFC_ZERO_BEYOND {
        let inverse_square = 1.0 / (y * y);
        let mut numerator = ERFC_P[5] * inverse_square;
        let mut denominator = inverse_square;
        for i in 0..4 {
            numerator = (numerator + ERFC_P[i]) * inverse_square;
            denominator = (denominator + ERFC_Q[i]) * inverse_square;
        }
        let correction = inverse_square * (numerator + ERFC_P[4]) / (denominator + ERFC_Q[4]);
        (ONE_OVER_SQRT_PI - correction) / y
    } else {
        return 0.0;
    };
    // exp(-y²) is formed as exp(-h²)·exp(-(y-h)(y+h)) with h = y rounded down to a sixteenth, so
    // that the rounding error of y² is not magnified by the exponential (Cody's trick).
    let head = (y * 16.0).trunc() / 16.0;
    let rest = (y - head) * (y + head);
    (-head * head).exp() * (-rest).exp() * scaled
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn assert_relative(actual: f64, expected: f64, tolerance: f64, what: &str) {
        let error = if expected == 0.0 { actual.abs() } else { ((actual - expected) / expected).abs() };
        assert!(error <= tolerance, "{what}: got {actual:e}, expected {expected:e}, relative error {error:e}");
    }

    /// b = 100, a = 100 ± (i+1)/4: distinct magnitudes and no zeros, so the exact test applies.
    /// `positive(i)` picks the sign. Every value is a multiple of 1/4, so Python computes the same
    /// doubles.
    fn quarter_steps(n: usize, positive: impl Fn(usize) -> bool) -> Vec<(f64, f64)> {
        (0..n).map(|i| (100.0 + if positive(i) { 1.0 } else { -1.0 } * (i + 1) as f64 * 0.25, 100.0)).collect()
    }

    fn zip(a: &[f64], b: &[f64]) -> Vec<(f64, f64)> {
        a.iter().copied().zip(b.iter().copied()).collect()
    }

    // Reference values: SciPy 1.17.1 (NumPy 2.4.6), `scipy.stats.wilcoxon(a, b, alternative="less",
    // method=M)` with M = "exact" or "asymptotic" as the test name says, other arguments default.

    #[test]
    fn exact_n5_matches_scipy() {
        let result = wilcoxon_less(&zip(&[10.0, 12.0, 9.0, 15.0, 11.0], &[11.0, 14.0, 8.5, 18.0, 11.7]));
        assert_eq!((result.method, result.n, result.statistic), (WilcoxonMethod::Exact, 5, 1.0));
        assert_relative(result.p_value.unwrap(), 0.0625, 1e-9, "n=5");
    }

    #[test]
    fn exact_n10_matches_scipy() {
        let a = [3.1, 2.0, 5.5, 4.2, 6.0, 1.1, 7.3, 2.9, 4.4, 5.0];
        let b = [3.0, 2.8, 6.1, 4.0, 7.7, 2.6, 7.0, 4.0, 4.6, 8.3];
        let result = wilcoxon_less(&zip(&a, &b));
        assert_eq!((result.method, result.n, result.statistic), (WilcoxonMethod::Exact, 10, 8.0));
        assert_relative(result.p_value.unwrap(), 0.0244140625, 1e-9, "n=10");
    }

    #[test]
    fn exact_n25_matches_scipy() {
        let result = wilcoxon_less(&quarter_steps(25, |i| (i * 7) % 5 < 2));
        assert_eq!((result.method, result.n, result.statistic), (WilcoxonMethod::Exact, 25, 125.0));
        assert_relative(result.p_value.unwrap(), 0.162695974111557, 1e-9, "n=25");
    }

    #[test]
    fn exact_n50_matches_scipy() {
        let result = wilcoxon_less(&quarter_steps(50, |i| (i * 7) % 5 < 2));
        assert_eq!((result.method, result.n, result.statistic), (WilcoxonMethod::Exact, 50, 500.0));
        assert_relative(result.p_value.unwrap(), 0.09384195208670754, 1e-9, "n=50");

        let low = wilcoxon_less(&quarter_steps(50, |i| (i * 3) % 7 < 1));
        assert_eq!((low.method, low.statistic), (WilcoxonMethod::Exact, 204.0));
        assert_relative(low.p_value.unwrap(), 5.225910093109576e-06, 1e-9, "n=50, small p");
    }

    #[test]
    fn exact_one_sided_extremes_match_scipy() {
        let negative = wilcoxon_less(&zip(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], &[2.5, 4.0, 5.5, 7.0, 8.5, 10.0, 11.5, 13.0]));
        assert_eq!((negative.method, negative.statistic), (WilcoxonMethod::Exact, 0.0));
        assert_relative(negative.p_value.unwrap(), 0.00390625, 1e-9, "all negative, n=8");

        let positive = wilcoxon_less(&zip(&[2.0, 4.0, 6.0, 8.0, 10.0, 12.0], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]));
        assert_eq!((positive.method, positive.statistic), (WilcoxonMethod::Exact, 21.0));
        assert_relative(positive.p_value.unwrap(), 1.0, 1e-9, "all positive, n=6");

        let single = wilcoxon_less(&[(1.0, 2.0)]);
        assert_eq!((single.method, single.n), (WilcoxonMethod::Exact, 1));
        assert_relative(single.p_value.unwrap(), 0.5, 1e-9, "n=1");
    }

    #[test]
    fn asymptotic_above_fifty_matches_scipy() {
        let n51 = wilcoxon_less(&quarter_steps(51, |i| (i * 7) % 5 < 2));
        assert_eq!((n51.method, n51.n, n51.statistic), (WilcoxonMethod::Asymptotic, 51, 551.0));
        assert_relative(n51.p_value.unwrap(), 0.1468985331805579, 1e-7, "n=51");

        let n60 = wilcoxon_less(&quarter_steps(60, |i| (i * 7) % 5 < 2));
        assert_eq!((n60.method, n60.n, n60.statistic), (WilcoxonMethod::Asymptotic, 60, 720.0));
        assert_relative(n60.p_value.unwrap(), 0.07557054230932025, 1e-7, "n=60");
    }

    #[test]
    fn asymptotic_all_negative_n60_matches_scipy_deep_in_the_tail() {
        let pairs: Vec<(f64, f64)> = (0..60).map(|i| (i as f64, i as f64 + 0.5 + 0.01 * i as f64)).collect();
        let result = wilcoxon_less(&pairs);
        assert_eq!((result.method, result.statistic), (WilcoxonMethod::Asymptotic, 0.0));
        assert_relative(result.p_value.unwrap(), 8.147778971559672e-12, 1e-7, "all negative, n=60");
    }

    #[test]
    fn ties_use_the_tie_corrected_normal_approximation_like_scipy() {
        let a = [5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0];
        let b = [6.0, 5.0, 9.0, 9.0, 10.0, 12.0, 10.0, 14.0, 14.0, 13.0, 17.0, 17.0];
        let result = wilcoxon_less(&zip(&a, &b));
        assert_eq!((result.method, result.n, result.statistic), (WilcoxonMethod::Asymptotic, 12, 13.5));
        assert_relative(result.p_value.unwrap(), 0.018906292477913842, 1e-7, "ties, n=12");

        // Integer iteration counts, many ties: a_i = 500 + 37i mod 41, b_i = 510 + 53i mod 43.
        let pairs: Vec<(f64, f64)> = (0..40u64).map(|i| ((500 + (i * 37) % 41) as f64, (510 + (i * 53) % 43) as f64)).collect();
        let result = wilcoxon_less(&pairs);
        assert_eq!((result.method, result.n, result.statistic), (WilcoxonMethod::Asymptotic, 40, 145.5));
        assert_relative(result.p_value.unwrap(), 0.00018790818569250698, 1e-7, "integer ties, n=40");
    }

    #[test]
    fn zeros_are_dropped_and_force_the_approximation_like_scipy() {
        let a: Vec<f64> = (1..=15).map(f64::from).collect();
        let b = [1.0, 2.5, 3.0, 5.0, 4.2, 6.0, 9.0, 8.0, 8.7, 13.0, 11.0, 12.5, 16.0, 14.0, 19.0];
        let result = wilcoxon_less(&zip(&a, &b));
        assert_eq!((result.method, result.n, result.statistic), (WilcoxonMethod::Asymptotic, 9, 5.0));
        assert_relative(result.p_value.unwrap(), 0.01890687650420323, 1e-7, "zeros, n=15 -> 9");
    }

    #[test]
    fn no_nonzero_difference_has_no_p_value() {
        // SciPy returns NaN here.
        let result = wilcoxon_less(&zip(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]));
        assert_eq!((result.p_value, result.n, result.statistic), (None, 0, 0.0));
        assert_eq!(wilcoxon_less(&[]).p_value, None);
        assert_eq!(wilcoxon_less(&[(f64::NAN, 1.0), (1.0, 2.0)]).p_value, None);
    }

    #[test]
    fn exact_distribution_is_symmetric_and_sums_to_one() {
        for n in [1, 7, 20, 50] {
            let largest = n * (n + 1) / 2;
            assert_eq!(exact_cdf(n, largest), 1.0);
            for r in 0..largest {
                // P(R+ <= r) + P(R+ <= largest - r - 1) = 1 by the symmetry R+ ↔ largest - R+.
                assert_relative(exact_cdf(n, r) + exact_cdf(n, largest - r - 1), 1.0, 1e-15, "symmetry");
            }
        }
        assert_eq!(exact_cdf(50, 0), 2f64.powi(-50));
    }

    #[test]
    fn erfc_and_normal_cdf_match_scipy_special() {
        // scipy.special.erfc and scipy.special.ndtr, SciPy 1.17.1.
        let erfc_reference = [
            (-3.0, 1.9999779095030015),
            (-0.5, 1.5204998778130465),
            (0.0, 1.0),
            (0.1, 0.8875370839817152),
            (0.46875, 0.507386526782062),
            (0.5, 0.4795001221869535),
            (0.7, 0.3221988061625817),
            (1.0, 0.15729920705028516),
            (2.0, 0.004677734981047266),
            (3.9, 3.479224859723178e-08),
            (4.0, 1.541725790028002e-08),
            (4.5, 1.9661604415428878e-10),
            (6.0, 2.1519736712498913e-17),
            (10.0, 2.0884875837625446e-45),
            (26.0, 5.663192408856145e-296),
        ];
        for (x, expected) in erfc_reference {
            assert_relative(erfc(x), expected, 1e-13, &format!("erfc({x})"));
        }
        let ndtr_reference = [
            (-8.0, 6.22096057427174e-16),
            (-6.7, 1.0420976987965154e-11),
            (-3.0, 0.0013498980316300933),
            (-1.0, 0.15865525393145707),
            (-0.5, 0.3085375387259869),
            (0.0, 0.5),
            (0.3, 0.6179114221889526),
            (1.0, 0.8413447460685429),
            (2.5, 0.9937903346742238),
            (5.0, 0.9999997133484281),
        ];
        for (z, expected) in ndtr_reference {
            assert_relative(normal_cdf(z), expected, 1e-13, &format!("ndtr({z})"));
        }
        assert_eq!(erfc(30.0), 0.0);
        assert_eq!(erfc(-30.0), 2.0);
    }

    #[test]
    fn mean_and_sample_sd() {
        assert_eq!(mean(&[]), None);
        assert_eq!(mean(&[2.0, 4.0, 9.0]), Some(5.0));
        assert_eq!(sample_sd(&[3.0]), None);
        // Deviations -3, -1, 4: squares 26, over n - 1 = 2.
        assert_relative(sample_sd(&[2.0, 4.0, 9.0]).unwrap(), 13f64.sqrt(), 1e-15, "sd");
        assert_relative(sample_sd(&[1e9 + 1.0, 1e9 + 2.0, 1e9 + 3.0]).unwrap(), 1.0, 1e-12, "sd without cancellation");
    }
}
