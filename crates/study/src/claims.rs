//! Checks the H-ReIL paper's claims (Cao et al., RSS 2020) on one scenario's evaluation episodes,
//! and aggregates metrics and verdicts across master seeds.
//!
//! Every method drives the same episodes (common random numbers), so each comparison is paired
//! by episode index: pairing removes the episode-to-episode variance the methods share, which an
//! unpaired comparison would wrongly count as noise.

use nearmiss_metrics::nan_as_null;
use serde::{Deserialize, Serialize};
use statrs::distribution::{Binomial, ContinuousCDF, DiscreteCDF, Normal, StudentsT};

/// Name of the method whose claims are checked.
const HREIL: &str = "hreil";
/// Significance level of every test (95 % intervals).
const ALPHA: f64 = 0.05;

/// One episode's outcome, as the claims need it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Episode {
    /// Total reward of the episode.
    pub reward: f64,
    /// Whether the episode is a difficult one (the collision claims look only at these).
    pub difficult: bool,
    /// Whether the ego car collided.
    pub collision: bool,
    /// Whether the ego car reached the destination.
    pub destination: bool,
    /// Time taken, in seconds (meaningful when `destination` is true).
    pub time: f64,
}

/// One method's episodes, index-aligned with every other method's.
#[derive(Clone, Copy, Debug)]
pub struct MethodEpisodes<'a> {
    /// Method name: `hreil`, `il`, `aggressive`, `timid`, `random`, ...
    pub name: &'a str,
    /// Episode `k` here is episode `k` of every other method.
    pub episodes: &'a [Episode],
}

/// Outcome of checking one claim.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// The data support the claim.
    Holds,
    /// The data cannot test the claim (too few pairs, no events); `detail` says why.
    NotTestable,
    /// Testable, but neither supported nor contradicted (or the inputs are inconsistent).
    Inconclusive,
    /// The data significantly contradict the claim.
    Contradicted,
    /// A method the claim needs is absent from the input; `detail` names it.
    Missing,
}

/// One checked claim, with its test and numbers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    /// Stable key: `reward-best`, `collisions-vs-aggressive`, `collisions-vs-il`,
    /// `collisions-vs-random`, `faster-than-timid`.
    pub id: String,
    /// Human sentence of the claim.
    pub claim: String,
    /// The outcome.
    pub verdict: Verdict,
    /// Which test was used.
    pub test: String,
    /// The difference H-ReIL − other, in the claim's units (reward; collision rate as a
    /// fraction; seconds). `None` when not computed or not finite.
    pub estimate: Option<f64>,
    /// 95 % interval of the difference, where the test has one.
    pub ci95: Option<(f64, f64)>,
    /// Two-sided p-value of the test.
    pub p_value: Option<f64>,
    /// Number of pairs used.
    pub n: usize,
    /// One readable line with the numbers, or why the claim could not be tested.
    pub detail: String,
}

/// The five claims, in output order: id, sentence, the other method (None: the best other).
const CLAIMS: [(&str, &str, Option<&str>); 5] = [
    ("reward-best", REWARD_SENTENCE, None),
    (
        "collisions-vs-aggressive",
        "H-ReIL collides less than Aggressive",
        Some("aggressive"),
    ),
    (
        "collisions-vs-il",
        "H-ReIL collides less than IL",
        Some("il"),
    ),
    (
        "collisions-vs-random",
        "H-ReIL collides less than Random",
        Some("random"),
    ),
    (
        "faster-than-timid",
        "H-ReIL completes faster than Timid",
        Some("timid"),
    ),
];
const REWARD_SENTENCE: &str = "H-ReIL's mean reward is the best of the methods, or comparable";
const REWARD_TEST: &str =
    "paired difference vs the best other method, 95 % t interval; two-sided paired t-test";
const COLLISION_TEST: &str =
    "exact McNemar (two-sided) on difficult episodes; 95 % Wald interval with the paired variance";
const TIME_TEST: &str =
    "paired difference of time on episodes both completed, 95 % t interval; two-sided paired t-test";

/// Checks the five claims, always returning all five in the order of the ids above.
///
/// Methods are looked up by name (the first of duplicates wins). A claim whose method is absent
/// gets [`Verdict::Missing`]; without `hreil` all five do. Episode lists of different lengths make
/// the affected claim [`Verdict::Inconclusive`] ("episode counts differ"). The reward claim
/// compares against the other method (any name but `hreil`) with the highest mean reward.
/// The collision interval is a Wald interval of the paired difference of proportions,
/// `(b − c)/N ± z·sqrt(b + c − (b − c)²/N)/N`, clamped to [−1, 1]; it is approximate and, with
/// few discordant pairs, can exclude 0 while the exact test (which alone sets the verdict) does not.
pub fn check_claims(methods: &[MethodEpisodes<'_>]) -> Vec<Claim> {
    let find = |name: &str| methods.iter().find(|m| m.name == name);
    let hreil = find(HREIL);
    CLAIMS
        .iter()
        .map(|&(id, sentence, other)| {
            let test = match other {
                None => REWARD_TEST,
                Some("timid") => TIME_TEST,
                Some(_) => COLLISION_TEST,
            };
            let mut claim = Claim {
                id: id.to_string(),
                claim: sentence.to_string(),
                verdict: Verdict::Missing,
                test: test.to_string(),
                estimate: None,
                ci95: None,
                p_value: None,
                n: 0,
                detail: String::new(),
            };
            let Some(h) = hreil else {
                claim.detail = format!("method {HREIL} is missing");
                return claim;
            };
            match other {
                None => reward_claim(&mut claim, h, methods),
                Some(name) => match find(name) {
                    None => claim.detail = format!("method {name} is missing"),
                    Some(x) if x.episodes.len() != h.episodes.len() => {
                        settle(&mut claim, Verdict::Inconclusive, counts_differ(h, x))
                    }
                    Some(x) if name == "timid" => completion_claim(&mut claim, h, x),
                    Some(x) => collision_claim(&mut claim, h, x),
                },
            }
            claim
        })
        .collect()
}

/// Sets a verdict that comes with no numbers, only a reason.
fn settle(claim: &mut Claim, verdict: Verdict, detail: String) {
    claim.verdict = verdict;
    claim.detail = detail;
}

fn counts_differ(h: &MethodEpisodes<'_>, x: &MethodEpisodes<'_>) -> String {
    format!(
        "episode counts differ: {} has {}, {} has {}",
        h.name,
        h.episodes.len(),
        x.name,
        x.episodes.len()
    )
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    sum / n as f64
}

fn reward_claim(claim: &mut Claim, h: &MethodEpisodes<'_>, methods: &[MethodEpisodes<'_>]) {
    let mean_reward = |m: &MethodEpisodes<'_>| mean(m.episodes.iter().map(|e| e.reward));
    // NaN means rank lowest (NaN.max(x) is x) so a broken method is never picked as the best.
    let key = |m: &MethodEpisodes<'_>| mean_reward(m).max(f64::NEG_INFINITY);
    let others: Vec<&MethodEpisodes<'_>> = methods.iter().filter(|m| m.name != HREIL).collect();
    let Some(best) = others
        .iter()
        .copied()
        .max_by(|a, b| key(a).total_cmp(&key(b)))
    else {
        let why = format!("no method besides {HREIL}");
        return settle(claim, Verdict::Missing, why);
    };
    if best.episodes.len() != h.episodes.len() {
        return settle(claim, Verdict::Inconclusive, counts_differ(h, best));
    }
    let diffs: Vec<f64> = h
        .episodes
        .iter()
        .zip(best.episodes)
        .map(|(a, b)| a.reward - b.reward)
        .collect();
    claim.n = diffs.len();
    let Some(t) = t_stats(&diffs) else {
        let why = format!("fewer than 2 paired episodes ({})", diffs.len());
        return settle(claim, Verdict::NotTestable, why);
    };
    let means = format!(
        "{HREIL} mean {:.3}, best other {} mean {:.3} (of {} others)",
        mean_reward(h),
        best.name,
        mean_reward(best),
        others.len()
    );
    if !t.is_finite() {
        let why = format!("non-finite rewards; {means}");
        return settle(claim, Verdict::Inconclusive, why);
    }
    let (lo, hi) = t.ci;
    claim.verdict = if t.mean >= 0.0 || (lo <= 0.0 && hi >= 0.0) {
        Verdict::Holds
    } else if hi < 0.0 {
        Verdict::Contradicted
    } else {
        Verdict::Inconclusive
    };
    claim.detail = format!("{means}; {}", t.describe());
    t.fill(claim);
}

fn collision_claim(claim: &mut Claim, h: &MethodEpisodes<'_>, x: &MethodEpisodes<'_>) {
    // Only pairs difficult for both count: `difficult` should agree, but never trust it blindly.
    let pairs: Vec<(bool, bool)> = h
        .episodes
        .iter()
        .zip(x.episodes)
        .filter(|(a, b)| a.difficult && b.difficult)
        .map(|(a, b)| (a.collision, b.collision))
        .collect();
    let n = pairs.len();
    claim.n = n;
    if n == 0 {
        let why = format!("no difficult episodes (of {})", h.episodes.len());
        return settle(claim, Verdict::NotTestable, why);
    }
    let count = |f: fn(&(bool, bool)) -> bool| pairs.iter().filter(|p| f(p)).count();
    let h_coll = count(|p| p.0);
    let x_coll = count(|p| p.1);
    let b = count(|p| p.0 && !p.1);
    let c = count(|p| !p.0 && p.1);
    if h_coll + x_coll == 0 {
        let why = format!("neither collides in {n} difficult episodes");
        return settle(claim, Verdict::NotTestable, why);
    }
    let p = mcnemar_exact(b as u64, c as u64);
    let nf = n as f64;
    let d = (b as f64 - c as f64) / nf;
    let var = ((b + c) as f64 - (b as f64 - c as f64).powi(2) / nf) / (nf * nf);
    let half = z975() * var.max(0.0).sqrt();
    claim.estimate = Some(d);
    claim.ci95 = Some(((d - half).max(-1.0), (d + half).min(1.0)));
    claim.p_value = Some(p);
    claim.verdict = if c > b && p < ALPHA {
        Verdict::Holds
    } else if b > c && p < ALPHA {
        Verdict::Contradicted
    } else {
        Verdict::Inconclusive
    };
    claim.detail = format!(
        "{n} difficult episodes: {HREIL} collides in {h_coll} ({:.1} %), {} in {x_coll} ({:.1} %); \
         discordant b = {b} (only {HREIL}), c = {c} (only {}); p = {p:.4}",
        100.0 * h_coll as f64 / nf,
        x.name,
        100.0 * x_coll as f64 / nf,
        x.name
    );
}

fn completion_claim(claim: &mut Claim, h: &MethodEpisodes<'_>, x: &MethodEpisodes<'_>) {
    // Times only compare on episodes both finished: the others have no time to pair with.
    let pairs: Vec<(f64, f64)> = h
        .episodes
        .iter()
        .zip(x.episodes)
        .filter(|(a, b)| a.destination && b.destination)
        .map(|(a, b)| (a.time, b.time))
        .collect();
    claim.n = pairs.len();
    let diffs: Vec<f64> = pairs.iter().map(|(a, b)| a - b).collect();
    let Some(t) = t_stats(&diffs) else {
        let why = format!(
            "fewer than 2 episodes where both reached the destination ({} of {})",
            pairs.len(),
            h.episodes.len()
        );
        return settle(claim, Verdict::NotTestable, why);
    };
    let means = format!(
        "{} of {} episodes completed by both: {HREIL} mean {:.3} s, {} mean {:.3} s",
        pairs.len(),
        h.episodes.len(),
        mean(pairs.iter().map(|p| p.0)),
        x.name,
        mean(pairs.iter().map(|p| p.1))
    );
    if !t.is_finite() {
        let why = format!("non-finite times; {means}");
        return settle(claim, Verdict::Inconclusive, why);
    }
    claim.verdict = if t.ci.1 < 0.0 {
        Verdict::Holds
    } else if t.ci.0 > 0.0 {
        Verdict::Contradicted
    } else {
        Verdict::Inconclusive
    };
    claim.detail = format!("{means}; {}", t.describe());
    t.fill(claim);
}

/// Exact two-sided McNemar test on discordant counts `b` and `c`:
/// `min(1, 2·P(Bin(b + c, 1/2) ≤ min(b, c)))`.
fn mcnemar_exact(b: u64, c: u64) -> f64 {
    match Binomial::new(0.5, b + c) {
        Ok(bin) => (2.0 * bin.cdf(b.min(c))).min(1.0),
        Err(_) => 1.0,
    }
}

fn z975() -> f64 {
    Normal::new(0.0, 1.0)
        .map(|z| z.inverse_cdf(1.0 - ALPHA / 2.0))
        .unwrap_or(1.959_963_984_540_054)
}

/// Mean, sample sd, 95 % t interval and two-sided p (H0: mean 0) of a sample.
struct TStats {
    mean: f64,
    sd: f64,
    ci: (f64, f64),
    p: f64,
    n: usize,
}

impl TStats {
    fn is_finite(&self) -> bool {
        self.mean.is_finite()
            && self.sd.is_finite()
            && self.ci.0.is_finite()
            && self.ci.1.is_finite()
    }

    fn describe(&self) -> String {
        format!(
            "paired diff {:+.3} [{:+.3}, {:+.3}], sd {:.3}, n {}, p = {:.4}",
            self.mean, self.ci.0, self.ci.1, self.sd, self.n, self.p
        )
    }

    fn fill(&self, claim: &mut Claim) {
        claim.estimate = Some(self.mean);
        claim.ci95 = Some(self.ci);
        claim.p_value = Some(self.p);
    }
}

/// `None` with fewer than 2 values. A zero sd gives the interval [mean, mean] and p = 1 when
/// the mean is 0 (else 0), rather than the NaN that 0/0 would give.
fn t_stats(values: &[f64]) -> Option<TStats> {
    let n = values.len();
    if n < 2 {
        return None;
    }
    let m = mean(values.iter().copied());
    let var = values.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1) as f64;
    let sd = var.sqrt();
    let se = sd / (n as f64).sqrt();
    let df = (n - 1) as f64;
    let t = StudentsT::new(0.0, 1.0, df).ok();
    // statrs asserts on NaN arguments: keep non-finite input away from it.
    let (ci, p) = if !(m.is_finite() && se.is_finite()) {
        ((f64::NAN, f64::NAN), f64::NAN)
    } else if se == 0.0 {
        ((m, m), if m == 0.0 { 1.0 } else { 0.0 })
    } else {
        let q = t.map_or(f64::NAN, |t| t.inverse_cdf(1.0 - ALPHA / 2.0));
        let p = t.map_or(f64::NAN, |t| (2.0 * t.sf((m / se).abs())).min(1.0));
        ((m - q * se, m + q * se), p)
    };
    Some(TStats {
        mean: m,
        sd,
        ci,
        p,
        n,
    })
}

/// A metric's spread across seeds: mean and 95 % t interval of the per-seed values (None when
/// fewer than 2 finite values), plus min, max, the count of values used.
///
/// Non-finite numbers serialize as `null` (JSON has no NaN) and `null` deserializes as NaN.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Mean of the values used; NaN when none.
    #[serde(with = "nan_as_null")]
    pub mean: f64,
    /// 95 % Student t interval of the mean; `None` with fewer than 2 values.
    pub ci95: Option<(f64, f64)>,
    /// Smallest value used; NaN when none.
    #[serde(with = "nan_as_null")]
    pub min: f64,
    /// Largest value used; NaN when none.
    #[serde(with = "nan_as_null")]
    pub max: f64,
    /// Count of values used (the finite ones).
    pub n: usize,
}

/// Spread of per-seed values. Ignores NaN (and infinite) values, e.g. a seed where a metric was
/// undefined; with none left the mean, min and max are NaN and `n` is 0.
pub fn spread(values: &[f64]) -> Spread {
    let used: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    let t = t_stats(&used);
    Spread {
        mean: mean(used.iter().copied()),
        // An overflowing sd would give an infinite interval, which JSON could not carry.
        ci95: t
            .map(|t| t.ci)
            .filter(|c| c.0.is_finite() && c.1.is_finite()),
        min: used.iter().copied().reduce(f64::min).unwrap_or(f64::NAN),
        max: used.iter().copied().reduce(f64::max).unwrap_or(f64::NAN),
        n: used.len(),
    }
}

/// How a claim fared across seeds: counts per verdict.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct VerdictCounts {
    /// Seeds where the claim held.
    pub holds: usize,
    /// Seeds where it could not be tested.
    pub not_testable: usize,
    /// Seeds where it was inconclusive.
    pub inconclusive: usize,
    /// Seeds where it was contradicted.
    pub contradicted: usize,
    /// Seeds where a needed method was missing.
    pub missing: usize,
}

/// Counts each verdict, e.g. one claim's verdicts over the seeds.
pub fn tally(verdicts: &[Verdict]) -> VerdictCounts {
    let mut counts = VerdictCounts::default();
    for v in verdicts {
        match v {
            Verdict::Holds => counts.holds += 1,
            Verdict::NotTestable => counts.not_testable += 1,
            Verdict::Inconclusive => counts.inconclusive += 1,
            Verdict::Contradicted => counts.contradicted += 1,
            Verdict::Missing => counts.missing += 1,
        }
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;
    use Verdict::*;

    fn ep(reward: f64) -> Episode {
        Episode {
            reward,
            difficult: false,
            collision: false,
            destination: false,
            time: 0.0,
        }
    }
    fn rewards(n: usize, f: impl Fn(usize) -> f64) -> Vec<Episode> {
        (0..n).map(|k| ep(f(k))).collect()
    }
    /// Episodes from `(difficult, collision)` flags.
    fn coll(flags: &[(bool, bool)]) -> Vec<Episode> {
        let e = |&(difficult, collision)| Episode {
            difficult,
            collision,
            ..ep(0.0)
        };
        flags.iter().map(e).collect()
    }
    /// `n` difficult episodes, the first `k` of them collisions.
    fn difficult(n: usize, k: usize) -> Vec<Episode> {
        coll(&(0..n).map(|i| (true, i < k)).collect::<Vec<_>>())
    }
    fn trip(destination: bool, time: f64) -> Episode {
        Episode {
            destination,
            time,
            ..ep(0.0)
        }
    }
    /// All five methods get `base` unless overridden; names in `drop` are left out.
    fn run(base: &[Episode], over: &[(&str, Vec<Episode>)], drop: &[&str]) -> Vec<Claim> {
        let pick = |name| {
            over.iter()
                .find(|(n, _)| *n == name)
                .map_or(base, |o| &o.1[..])
        };
        let methods: Vec<MethodEpisodes<'_>> = ["hreil", "il", "aggressive", "timid", "random"]
            .into_iter()
            .filter(|n| !drop.contains(n))
            .map(|name| MethodEpisodes {
                name,
                episodes: pick(name),
            })
            .collect();
        check_claims(&methods)
    }
    fn get<'c>(claims: &'c [Claim], id: &str) -> &'c Claim {
        claims.iter().find(|c| c.id == id).expect("claim present")
    }
    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }
    /// Reward claim with IL as the one serious rival (the others score -100).
    fn reward_vs_il(h: Vec<Episode>, il: Vec<Episode>) -> Claim {
        let low = rewards(h.len(), |_| -100.0);
        run(&low, &[("hreil", h), ("il", il)], &[]).remove(0)
    }

    #[test]
    fn always_five_claims_in_order() {
        let ids: Vec<String> = run(&difficult(5, 1), &[], &[])
            .into_iter()
            .map(|c| c.id)
            .collect();
        let want = [
            "reward-best",
            "collisions-vs-aggressive",
            "collisions-vs-il",
            "collisions-vs-random",
            "faster-than-timid",
        ];
        assert_eq!(ids, want);
        assert_eq!(check_claims(&[]).len(), 5);
    }

    #[test]
    fn reward_holds_when_ahead() {
        let c = reward_vs_il(rewards(40, |k| 1.0 + (k % 3) as f64), rewards(40, |_| 0.0));
        assert_eq!((c.verdict, c.n), (Holds, 40));
        assert!(
            close(c.estimate.unwrap(), 2.0 - 1.0 / 40.0, 1e-9),
            "{:?}",
            c.estimate
        );
    }

    #[test]
    fn reward_holds_when_behind_but_comparable() {
        // Differences alternate +2 / -2.2: mean -0.1, interval wide around 0.
        let h = rewards(40, |k| k as f64 + if k % 2 == 0 { 2.0 } else { -2.2 });
        let c = reward_vs_il(h, rewards(40, |k| k as f64));
        assert!(close(c.estimate.unwrap(), -0.1, 1e-9));
        let (lo, hi) = c.ci95.unwrap();
        assert!(lo < 0.0 && hi > 0.0 && c.p_value.unwrap() > 0.05);
        assert_eq!(c.verdict, Holds);
    }

    #[test]
    fn reward_contradicted_when_clearly_behind() {
        let h = rewards(40, |k| 5.0 + (k % 5) as f64 + 0.1 * (k % 2) as f64);
        let c = reward_vs_il(h, rewards(40, |k| 10.0 + (k % 5) as f64));
        assert_eq!(c.verdict, Contradicted);
        assert!(c.ci95.unwrap().1 < 0.0 && c.p_value.unwrap() < 1e-6);
    }

    #[test]
    fn reward_paired_differs_from_unpaired() {
        // Rewards vary a lot by episode but H-ReIL is always ~0.1 behind IL on the same episode.
        let il: Vec<f64> = (0..50).map(|k| (k * 7 % 50) as f64).collect();
        let h: Vec<f64> = (0..50)
            .map(|k| il[k] - 0.1 + [0.01, -0.01][k % 2])
            .collect();
        // Unpaired, the two 95 % intervals overlap heavily.
        let (hci, ici) = (spread(&h).ci95.unwrap(), spread(&il).ci95.unwrap());
        assert!(hci.1 > ici.0 && ici.1 > hci.0);
        let c = reward_vs_il(rewards(50, |k| h[k]), rewards(50, |k| il[k]));
        assert_eq!(c.verdict, Contradicted);
        assert!(close(c.estimate.unwrap(), -0.1, 1e-9) && c.ci95.unwrap().1 < 0.0);
    }

    #[test]
    fn reward_best_other_is_the_highest_mean() {
        // H-ReIL beats IL and the rest but trails Aggressive by a steady 1.
        let h = rewards(30, |k| 9.0 + 0.1 * (k % 3) as f64);
        let agg = rewards(30, |k| 10.0 + 0.1 * (k % 3) as f64 + 0.01 * (k % 2) as f64);
        let over = [
            ("hreil", h),
            ("il", rewards(30, |_| 5.0)),
            ("aggressive", agg),
        ];
        let c = &run(&rewards(30, |_| 0.0), &over, &[])[0];
        assert_eq!(c.verdict, Contradicted);
        assert!(c.detail.contains("best other aggressive"), "{}", c.detail);
        assert!(close(c.estimate.unwrap(), -1.005, 1e-9));
    }

    #[test]
    fn reward_identical_methods_hold_with_zero_interval() {
        let same = rewards(20, |k| k as f64 * 0.5);
        let c = reward_vs_il(same.clone(), same);
        assert_eq!(
            (c.verdict, c.estimate, c.ci95),
            (Holds, Some(0.0), Some((0.0, 0.0)))
        );
        assert_eq!(c.p_value, Some(1.0));
    }

    #[test]
    fn reward_single_pair_not_testable_and_no_rival_missing() {
        assert_eq!(run(&[ep(1.0)], &[], &[])[0].verdict, NotTestable);
        let eps = rewards(5, |_| 1.0);
        let only = [MethodEpisodes {
            name: "hreil",
            episodes: &eps,
        }];
        assert_eq!(check_claims(&only)[0].verdict, Missing);
    }

    #[test]
    fn mcnemar_exact_values() {
        assert_eq!((mcnemar_exact(0, 0), mcnemar_exact(5, 5)), (1.0, 1.0));
        assert!(close(mcnemar_exact(0, 2), 0.5, 1e-12));
        // 2·(C(10,0) + C(10,1)) / 2^10, either way round.
        assert!(close(mcnemar_exact(1, 9), 22.0 / 1024.0, 1e-12));
        assert!(close(mcnemar_exact(9, 1), 22.0 / 1024.0, 1e-12));
        // 2·(C(10,0) + C(10,1) + C(10,2)) / 2^10
        assert!(close(mcnemar_exact(2, 8), 112.0 / 1024.0, 1e-12));
        assert!(close(mcnemar_exact(0, 20), 2.0 * 0.5f64.powi(20), 1e-15));
    }

    #[test]
    fn collisions_two_of_47_is_not_holds() {
        let claims = run(&difficult(47, 0), &[("aggressive", difficult(47, 2))], &[]);
        let c = get(&claims, "collisions-vs-aggressive");
        assert_eq!(c.verdict, Inconclusive);
        assert!(close(c.p_value.unwrap(), 0.5, 1e-12));
        assert!(close(c.estimate.unwrap(), -2.0 / 47.0, 1e-12));
        let (lo, hi) = c.ci95.unwrap();
        assert!(lo < 0.0 && hi > 0.0);
        assert!(
            c.detail.contains("4.3 %") && c.detail.contains("c = 2"),
            "{}",
            c.detail
        );
    }

    #[test]
    fn collisions_zero_vs_twenty_holds_and_reverse_contradicts() {
        let claims = run(&difficult(47, 0), &[("il", difficult(47, 20))], &[]);
        let c = get(&claims, "collisions-vs-il");
        assert_eq!((c.verdict, c.n), (Holds, 47));
        assert!(close(c.p_value.unwrap(), 2.0 * 0.5f64.powi(20), 1e-15));
        assert!(c.ci95.unwrap().1 < 0.0);
        let claims = run(&difficult(47, 0), &[("hreil", difficult(47, 20))], &[]);
        for c in &claims[1..4] {
            assert_eq!(c.verdict, Contradicted, "{}", c.id);
            assert!(close(c.estimate.unwrap(), 20.0 / 47.0, 1e-12));
        }
    }

    #[test]
    fn collisions_none_or_only_concordant() {
        let c = &run(&difficult(47, 0), &[], &[])[1];
        assert_eq!(c.verdict, NotTestable);
        assert_eq!(c.detail, "neither collides in 47 difficult episodes");
        // Both collide on the same episodes: no discordant pair, p = 1.
        let c = &run(&difficult(30, 5), &[], &[])[1];
        assert_eq!(
            (c.verdict, c.p_value, c.estimate),
            (Inconclusive, Some(1.0), Some(0.0))
        );
    }

    #[test]
    fn collisions_on_easy_episodes_are_ignored() {
        // 30 easy episodes where only H-ReIL collides, then 30 difficult where only Random does.
        let h: Vec<_> = (0..60).map(|i| (i >= 30, i < 30)).collect();
        let r: Vec<_> = (0..60).map(|i| (i >= 30, (30..45).contains(&i))).collect();
        let claims = run(&coll(&r), &[("hreil", coll(&h))], &[]);
        let c = get(&claims, "collisions-vs-random");
        assert_eq!((c.verdict, c.n), (Holds, 30));
        assert!(close(c.estimate.unwrap(), -0.5, 1e-12));
    }

    #[test]
    fn collisions_use_pairs_difficult_for_both() {
        // Where the flags disagree the pair is left out, so H-ReIL's collision there is unseen.
        let h = coll(&[(true, true), (true, false), (true, false)]);
        let x = coll(&[(false, false), (true, true), (true, false)]);
        let c = &run(&x, &[("hreil", h)], &[])[2];
        assert_eq!(c.n, 2);
        assert!(close(c.estimate.unwrap(), -0.5, 1e-12));
    }

    #[test]
    fn collisions_no_difficult_episodes_not_testable() {
        let h = coll(&[(false, false); 10]);
        let c = &run(&coll(&[(false, true); 10]), &[("hreil", h)], &[])[2];
        assert_eq!((c.verdict, c.n), (NotTestable, 0));
        assert!(c.detail.contains("no difficult episodes"), "{}", c.detail);
    }

    #[test]
    fn completion_uses_only_common_completions() {
        // Both finish 0..10 (H-ReIL ~2 s faster); only H-ReIL finishes 10..20, slowly, so
        // unpaired means would say H-ReIL is slower (≈ 20 s vs 12 s).
        let h: Vec<_> = (0..20)
            .map(|k| trip(true, [10.0, 10.1, 10.2, 30.0][k % 3 + k / 10]))
            .collect();
        let t: Vec<_> = (0..20).map(|k| trip(k < 10, 12.0)).collect();
        let c = run(&t, &[("hreil", h.clone())], &[]).remove(4);
        assert_eq!((c.verdict, c.n), (Holds, 10));
        assert!(
            c.ci95.unwrap().1 < 0.0 && c.detail.contains("10 of 20"),
            "{}",
            c.detail
        );
        // Swapped roles: H-ReIL slower on the common episodes.
        assert_eq!(run(&h, &[("hreil", t)], &[])[4].verdict, Contradicted);
    }

    #[test]
    fn completion_inconclusive_and_not_testable() {
        let h: Vec<_> = (0..10).map(|k| trip(true, 10.0 + (k % 2) as f64)).collect();
        let t: Vec<_> = (0..10).map(|k| trip(true, 11.1 - (k % 2) as f64)).collect();
        // Mean difference -0.1 s but the interval covers 0.
        let c = run(&t, &[("hreil", h)], &[]).remove(4);
        assert!(close(c.estimate.unwrap(), -0.1, 1e-9) && c.ci95.unwrap().1 > 0.0);
        assert_eq!(c.verdict, Inconclusive);
        let h: Vec<_> = (0..10).map(|k| trip(k < 2, 10.0)).collect();
        let t: Vec<_> = (0..10).map(|k| trip(k >= 1, 12.0)).collect();
        let c = &run(&t, &[("hreil", h)], &[])[4];
        assert_eq!((c.verdict, c.n), (NotTestable, 1));
    }

    #[test]
    fn missing_method_fails_only_its_claim() {
        let claims = run(&difficult(20, 0), &[("il", difficult(20, 15))], &["random"]);
        let c = get(&claims, "collisions-vs-random");
        assert!(c.verdict == Missing && c.detail.contains("random"), "{c:?}");
        assert_eq!(get(&claims, "collisions-vs-il").verdict, Holds);
        assert_eq!(get(&claims, "reward-best").verdict, Holds);
    }

    #[test]
    fn missing_hreil_fails_all_five() {
        let claims = run(&difficult(20, 3), &[], &["hreil"]);
        assert_eq!(claims.len(), 5);
        assert!(claims
            .iter()
            .all(|c| c.verdict == Missing && c.detail.contains("hreil")));
    }

    #[test]
    fn length_mismatch_does_not_panic() {
        let claims = run(&difficult(20, 3), &[("il", rewards(5, |_| 50.0))], &[]);
        for id in ["collisions-vs-il", "reward-best"] {
            let c = get(&claims, id);
            assert_eq!(c.verdict, Inconclusive, "{id}");
            assert!(
                c.detail.starts_with("episode counts differ"),
                "{}",
                c.detail
            );
        }
        let claims = run(&difficult(20, 3), &[("timid", vec![])], &[]);
        assert_eq!(claims[4].verdict, Inconclusive);
        let claims = run(&[], &[("hreil", difficult(3, 1))], &[]);
        assert!(claims.iter().all(|c| c.verdict == Inconclusive));
    }

    #[test]
    fn non_finite_values_do_not_panic() {
        let mut h = rewards(40, |_| 0.0);
        h[3].reward = f64::NAN;
        let c = reward_vs_il(h, rewards(40, |_| -1.0));
        assert_eq!((c.verdict, c.estimate), (Inconclusive, None));
        let t: Vec<_> = (0..5).map(|k| trip(true, [1.0, f64::NAN][k % 2])).collect();
        assert_eq!(run(&t, &[], &[])[4].verdict, Inconclusive);
    }

    #[test]
    fn spread_known_values() {
        let s = spread(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        // t(0.975, 4) = 2.776445, sd = 1.58114 → half-width 1.96324.
        let (lo, hi) = s.ci95.unwrap();
        assert!(close(lo, 3.0 - 1.963243, 1e-5) && close(hi, 3.0 + 1.963243, 1e-5));
        assert_eq!((s.mean, s.min, s.max, s.n), (3.0, 1.0, 5.0, 5));
        assert_eq!(spread(&[f64::NAN, 1.0, 2.0, 3.0, 4.0, f64::NAN, 5.0]), s);
    }

    #[test]
    fn spread_one_value_and_empty() {
        let s = spread(&[2.5, f64::NAN]);
        assert_eq!(
            (s.mean, s.ci95, s.min, s.max, s.n),
            (2.5, None, 2.5, 2.5, 1)
        );
        let e = spread(&[f64::NAN]);
        assert!(e.mean.is_nan() && e.min.is_nan() && e.max.is_nan());
        assert_eq!((e.ci95, e.n, spread(&[]).n), (None, 0, 0));
    }

    #[test]
    fn spread_serializes_nan_as_null_and_back() {
        let json = serde_json::to_value(spread(&[])).unwrap();
        assert!(json["mean"].is_null() && json["min"].is_null() && json["max"].is_null());
        assert!(serde_json::from_value::<Spread>(json)
            .unwrap()
            .mean
            .is_nan());
        let s = spread(&[1.0, 3.0]);
        let back: Spread = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn verdicts_serialize_kebab_case() {
        let json = serde_json::to_string(&[NotTestable, Missing, Holds]).unwrap();
        assert_eq!(json, r#"["not-testable","missing","holds"]"#);
    }

    #[test]
    fn tally_counts() {
        let t = tally(&[
            Holds,
            Holds,
            Missing,
            Contradicted,
            NotTestable,
            Holds,
            Inconclusive,
        ]);
        let (holds, not_testable, inconclusive, contradicted, missing) = (3, 1, 1, 1, 1);
        let want = VerdictCounts {
            holds,
            not_testable,
            inconclusive,
            contradicted,
            missing,
        };
        assert_eq!((t, tally(&[])), (want, VerdictCounts::default()));
    }
}
