//! The exact multinomial goodness-of-fit test against equal preference, as the paper applies to
//! each questionnaire question: with `n` answers over `k` methods, the p value is the total
//! probability, under equal chances `1/k`, of every outcome no more probable than the observed
//! one (R's `EMT::multinomial.test`, "probability" method). Exact while the outcomes number at
//! most [`EXACT_MAX_OUTCOMES`]; above that, Pearson's chi-square with `k − 1` degrees of
//! freedom.

/// Largest number of possible outcomes (compositions of n into k) enumerated exactly.
pub const EXACT_MAX_OUTCOMES: u64 = 5_000_000;

/// How the p value was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MultinomialMethod {
    Exact,
    ChiSquare,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Multinomial {
    /// Answers counted.
    pub n: u64,
    /// Categories (methods offered).
    pub k: usize,
    /// `None` with no answers or fewer than two categories (nothing to test).
    pub p: Option<f64>,
    pub method: MultinomialMethod,
}

/// Tests `counts` (one per category, every category offered) against equal probabilities.
pub fn multinomial_equal(counts: &[u64]) -> Multinomial {
    let n: u64 = counts.iter().sum();
    let k = counts.len();
    let mut result = Multinomial {
        n,
        k,
        p: None,
        method: MultinomialMethod::Exact,
    };
    if n == 0 || k < 2 {
        return result;
    }
    if outcomes(n, k as u64) > EXACT_MAX_OUTCOMES {
        let expected = n as f64 / k as f64;
        let chi2: f64 = counts
            .iter()
            .map(|&c| (c as f64 - expected).powi(2) / expected)
            .sum();
        result.method = MultinomialMethod::ChiSquare;
        result.p = Some(gamma_q((k - 1) as f64 / 2.0, chi2 / 2.0));
        return result;
    }
    let ln_fact: Vec<f64> = std::iter::once(0.0)
        .chain((1..=n).scan(0.0, |acc, i| {
            *acc += (i as f64).ln();
            Some(*acc)
        }))
        .collect();
    let base = ln_fact[n as usize] - n as f64 * (k as f64).ln();
    let ln_p = |ys: &[u64]| base - ys.iter().map(|&y| ln_fact[y as usize]).sum::<f64>();
    let observed = ln_p(counts);
    // Outcomes as probable as the observed one up to rounding count as "no more probable".
    let threshold = observed + 1e-7;
    let mut total = 0.0;
    let mut ys = vec![0u64; k];
    compositions(n, 0, &mut ys, &mut |ys| {
        let lp = ln_p(ys);
        if lp <= threshold {
            total += lp.exp();
        }
    });
    result.p = Some(total.min(1.0));
    result
}

/// C(n + k − 1, k − 1), saturating.
fn outcomes(n: u64, k: u64) -> u64 {
    let mut c: u128 = 1;
    for i in 1..k {
        c = c * (n + i) as u128 / i as u128;
        if c > u64::MAX as u128 {
            return u64::MAX;
        }
    }
    c as u64
}

/// Calls `visit` with every way to put `left` answers into the categories from `at` on.
fn compositions(left: u64, at: usize, ys: &mut [u64], visit: &mut impl FnMut(&[u64])) {
    if at + 1 == ys.len() {
        ys[at] = left;
        visit(ys);
        return;
    }
    for y in 0..=left {
        ys[at] = y;
        compositions(left - y, at + 1, ys, visit);
    }
}

/// ln Γ(x) for x > 0 (Lanczos, g = 7, nine terms; about 1e-15 relative).
fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularised upper incomplete gamma function Q(a, x): the chi-square survival function
/// is Q(df/2, x/2). A series below a + 1, a continued fraction (modified Lentz) above.
fn gamma_q(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    let ln_pre = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        let mut sum = 1.0 / a;
        let mut term = sum;
        let mut ap = a;
        for _ in 0..500 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        (1.0 - sum * ln_pre.exp()).clamp(0.0, 1.0)
    } else {
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..500 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (ln_pre.exp() * h).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1e-300)
    }

    #[test]
    fn exact_p_values_match_hand_enumeration() {
        // Two categories, n = 4: probabilities 1,4,6,4,1 / 16. Observed (4, 0): 2/16.
        let r = multinomial_equal(&[4, 0]);
        assert_eq!(r.method, MultinomialMethod::Exact);
        assert!(close(r.p.unwrap(), 2.0 / 16.0, 1e-12), "{r:?}");
        // Observed (3, 1): everything as or less probable than 4/16: 1+4+4+1 = 10/16.
        assert!(close(
            multinomial_equal(&[3, 1]).p.unwrap(),
            10.0 / 16.0,
            1e-12
        ));
        // The most probable outcome has p = 1.
        assert!(close(multinomial_equal(&[2, 2]).p.unwrap(), 1.0, 1e-12));
    }

    #[test]
    fn ten_participants_all_for_one_method_of_four() {
        // (10, 0, 0, 0): the 4 outcomes with all answers in one category each have 4^-10, and
        // no outcome is less probable.
        let r = multinomial_equal(&[10, 0, 0, 0]);
        assert!(close(r.p.unwrap(), 4.0 / 4f64.powi(10), 1e-9), "{r:?}");
        assert!(r.p.unwrap() < 0.001);
        // Spread answers are not significant.
        assert!(multinomial_equal(&[3, 3, 2, 2]).p.unwrap() > 0.5);
    }

    #[test]
    fn nothing_to_test_gives_no_p() {
        assert_eq!(multinomial_equal(&[0, 0, 0]).p, None);
        assert_eq!(multinomial_equal(&[5]).p, None);
        assert_eq!(multinomial_equal(&[]).p, None);
    }

    #[test]
    fn large_samples_use_the_chi_square_and_agree_with_known_values() {
        // Chi-square survival: df 2 at x is exp(-x/2); df 1 at 3.841459 is 0.05.
        assert!(close(gamma_q(1.0, 3.0), (-3.0f64).exp(), 1e-12));
        assert!(close(gamma_q(0.5, 3.841_458_820_694_124 / 2.0), 0.05, 1e-9));
        assert!(close(gamma_q(1.5, 0.5), 0.801_251_956_901_765_2, 1e-9));
        let r = multinomial_equal(&[900, 800, 700, 600]);
        assert_eq!(r.method, MultinomialMethod::ChiSquare);
        // chi2 = (150² + 50² + 50² + 150²) / 750 = 66.67, df 3.
        assert!(r.p.unwrap() < 1e-12);
        // Exact and chi-square agree roughly where both apply.
        let exact = multinomial_equal(&[12, 8, 5, 5]).p.unwrap();
        let chi2: f64 = [12.0f64, 8.0, 5.0, 5.0]
            .iter()
            .map(|c| (c - 7.5f64).powi(2) / 7.5)
            .sum();
        let approx = gamma_q(1.5, chi2 / 2.0);
        assert!((exact - approx).abs() < 0.1, "{exact} vs {approx}");
    }
}
