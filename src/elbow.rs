//! Elbow rules: how many clusters a cell's K-means should keep.
//!
//! The rules read the within-cluster sum of squares (WSS) of K = 1, 2, ... lazily, so the
//! clustering can stop at the first K the rule settles on (as a loop over K would).

/// Which rule chooses K.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Selection {
    /// Every K up to `max_k` is computed and the largest available one is kept.
    All,
    /// First K whose WSS per observation is below the threshold (crowdmap's default).
    Mean,
    /// First K whose absolute WSS is below the threshold (the paper, read literally).
    Paper,
    /// Minimum Bayesian information criterion of an isotropic 2-D Gaussian mixture.
    Bic,
}

impl Selection {
    /// Parse the names the Python layer uses.
    pub fn parse(name: Option<&str>) -> Option<Self> {
        match name {
            None => Some(Self::All),
            Some("mean") => Some(Self::Mean),
            Some("paper") => Some(Self::Paper),
            Some("bic") => Some(Self::Bic),
            Some(_) => None,
        }
    }
}

/// Parameters of the threshold rules (`Mean`, `Paper`).
#[derive(Clone, Copy, Debug)]
pub struct ElbowParams {
    pub selection: Selection,
    /// Threshold on the (per-observation or absolute) WSS, (m/s)^2.
    pub wss_threshold: f64,
    /// K is accepted only if its WSS is at least this fraction below that of K - 1.
    pub min_wss_drop: f64,
}

/// Variance floor of the BIC rule, (m/s)^2: keeps log(0) away from duplicated points.
const BIC_VARIANCE_FLOOR: f64 = 1e-4;

/// Choose K in `1..=max_k` for a cell of `n >= 1` points; `wss_at(k)` returns the WSS of
/// the best K-means with `k` clusters and is called for increasing k only, each at most
/// once, never beyond `min(max_k, n)`.
pub fn choose_k(
    n: usize,
    max_k: usize,
    params: ElbowParams,
    mut wss_at: impl FnMut(usize) -> f64,
) -> usize {
    let top = max_k.min(n).max(1);
    match params.selection {
        Selection::All => {
            for k in 1..=top {
                wss_at(k);
            }
            top
        }
        Selection::Bic => {
            let nf = n as f64;
            let mut best = (1, f64::INFINITY);
            for k in 1..=top {
                let variance = (wss_at(k) / (2.0 * nf)).max(BIC_VARIANCE_FLOOR);
                // 2K means, K - 1 weights and one shared variance.
                let bic = 2.0 * nf * variance.ln() + 3.0 * k as f64 * nf.ln();
                if bic < best.1 {
                    best = (k, bic);
                }
            }
            best.0
        }
        Selection::Mean | Selection::Paper => {
            let scale = if params.selection == Selection::Mean {
                1.0 / n as f64
            } else {
                1.0
            };
            let mut previous = f64::NAN;
            for k in 1..=top {
                let score = wss_at(k) * scale;
                if k > 1 && score > (1.0 - params.min_wss_drop) * previous {
                    return k - 1; // no marked drop: K - 1 was the elbow
                }
                if score < params.wss_threshold {
                    return k;
                }
                previous = score;
            }
            top
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule(selection: Selection) -> ElbowParams {
        ElbowParams {
            selection,
            wss_threshold: 0.5,
            min_wss_drop: 0.3,
        }
    }

    #[test]
    fn mean_rule_stops_below_threshold_per_observation() {
        let wss = [40.0, 8.0, 7.0];
        // Per observation (n = 20): 2.0, 0.4 -> K = 2 without looking at K = 3.
        let mut asked = Vec::new();
        let k = choose_k(20, 3, rule(Selection::Mean), |k| {
            asked.push(k);
            wss[k - 1]
        });
        assert_eq!(k, 2);
        assert_eq!(asked, vec![1, 2]);
    }

    #[test]
    fn no_marked_drop_keeps_previous_k() {
        let wss = [40.0, 35.0, 1.0];
        assert_eq!(choose_k(20, 3, rule(Selection::Mean), |k| wss[k - 1]), 1);
    }

    #[test]
    fn paper_rule_uses_absolute_wss() {
        let wss = [40.0, 8.0, 0.4];
        assert_eq!(choose_k(20, 3, rule(Selection::Paper), |k| wss[k - 1]), 3);
    }

    #[test]
    fn never_asks_beyond_the_points() {
        let k = choose_k(2, 4, rule(Selection::All), |k| {
            assert!(k <= 2);
            0.0
        });
        assert_eq!(k, 2);
    }
}
