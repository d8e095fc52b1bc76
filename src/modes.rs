//! A cell's flow modes from its chosen clustering: directions, speeds, weights and spreads.
//!
//! Given the clusters K-means and the elbow rule chose for a cell, each sample is labelled
//! with its nearest centre; a mode's direction is its centre's (or, on request, the
//! circular median of its members' directions), its speed the mean of its members'
//! speeds, its weight its share of the cell's samples. With eight directions, modes are
//! snapped to multiples of pi/4 and those that land on one direction merged. Last, the
//! spreads: each mode's mean resultant length about its direction and the standard
//! deviation of its members' speeds. The Python side turns the resultant into a von Mises
//! concentration (`crowdmap.flowmap.kappa_from_resultant`).
//!
//! Sums run over the samples in order, as numpy's `bincount` does; the cosine of a
//! sample's angle to its mode is taken as a dot product of unit vectors, which agrees with
//! cos(atan2(vy, vx) - angle) to rounding and costs no trigonometry per sample.

use rayon::prelude::*;
use std::f64::consts::{FRAC_PI_4, PI};

/// Summed angles (rad) closer than this to the least are a tie in the circular median.
const MEDIAN_TIE: f64 = 1e-9;

/// Options of `cell_modes`.
#[derive(Clone, Copy, Debug)]
pub struct ModeOptions {
    /// A mode's direction is the circular median of its members (else its centre's).
    pub median: bool,
    /// Snap directions to multiples of pi/4 and merge the modes that coincide.
    pub eight: bool,
    /// Speed std of a mode with fewer than two members, m/s.
    pub default_speed_std: f64,
    /// Lower bound of every speed std, m/s.
    pub min_speed_std: f64,
}

/// One cell's clustering, as `kmeans::cluster_cells` gives it for the chosen K.
pub struct Clustering<'a> {
    /// Cluster centres (vx, vy), m/s, largest cluster first; `k` of them.
    pub centers: &'a [[f64; 2]],
    /// Members per cluster.
    pub counts: &'a [i64],
    /// Mean speed of each cluster's members, m/s.
    pub mean_speed: &'a [f64],
}

/// A cell's modes, heaviest first; every vector has `max_k` entries, those past `n`
/// NaN (floats) or 0 (counts).
#[derive(Clone, Debug, PartialEq)]
pub struct CellModes {
    /// Number of modes.
    pub n: usize,
    /// Direction, rad in (-pi, pi].
    pub angle: Vec<f64>,
    /// Mean speed, m/s.
    pub speed: Vec<f64>,
    /// Share of the cell's clustered samples.
    pub weight: Vec<f64>,
    /// Samples per mode, as the clustering counted them.
    pub count: Vec<i64>,
    /// Samples labelled with the mode (nearest centre).
    pub members: Vec<i64>,
    /// Mean of cos(direction - mode direction) over the members (0 without members).
    pub resultant: Vec<f64>,
    /// Standard deviation of the members' speeds (ddof 1), m/s, at least `min_speed_std`.
    pub speed_std: Vec<f64>,
}

/// `theta` in (-pi, pi], for `theta` within one turn of that range.
fn wrap(theta: f64) -> f64 {
    let w = PI - (PI - theta).rem_euclid(2.0 * PI);
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

/// The modes of one cell with samples `points` (velocities, m/s) and clustering `cl`.
pub fn cell_modes(
    points: &[[f64; 2]],
    cl: &Clustering<'_>,
    max_k: usize,
    options: ModeOptions,
) -> CellModes {
    // the clusters that have members, in the clustering's order (largest first)
    let slots: Vec<usize> = (0..cl.counts.len()).filter(|&j| cl.counts[j] > 0).collect();
    let mut labels: Vec<usize> = points
        .iter()
        .map(|&[x, y]| {
            let d2 = |j: usize| {
                let [cx, cy] = cl.centers[slots[j]];
                (x - cx) * (x - cx) + (y - cy) * (y - cy)
            };
            let (mut best, mut label) = (d2(0), 0);
            for j in 1..slots.len() {
                let d = d2(j);
                if d < best {
                    (best, label) = (d, j);
                }
            }
            label
        })
        .collect();
    let total: i64 = slots.iter().map(|&j| cl.counts[j]).sum();
    // every per-mode vector is made with room for `max_k`, so padding never reallocates
    let per_mode = |f: &dyn Fn(usize) -> f64| -> Vec<f64> {
        let mut v = Vec::with_capacity(max_k);
        v.extend(slots.iter().map(|&j| f(j)));
        v
    };
    let mut angle = per_mode(&|j| wrap(cl.centers[j][1].atan2(cl.centers[j][0])));
    let mut speed = per_mode(&|j| cl.mean_speed[j]);
    let mut weight = per_mode(&|j| cl.counts[j] as f64 / total as f64);
    let mut count: Vec<i64> = Vec::with_capacity(max_k);
    count.extend(slots.iter().map(|&j| cl.counts[j]));
    if options.median {
        // atan2 gives -pi for (-1, -0.0); the map's angles are in (-pi, pi] (only that
        // one value moves: `wrap` would change others in their last bit)
        let direction: Vec<f64> = points
            .iter()
            .map(|&[x, y]| match y.atan2(x) {
                a if a == -PI => PI,
                a => a,
            })
            .collect();
        for (m, a) in angle.iter_mut().enumerate() {
            let own: Vec<f64> = (0..points.len())
                .filter(|&i| labels[i] == m)
                .map(|i| direction[i])
                .collect();
            let cost: Vec<f64> = own
                .iter()
                .map(|&ai| own.iter().map(|&aj| wrap(ai - aj).abs()).sum::<f64>())
                .collect();
            // with an even number of members the two middle ones tie; rounding must not
            // decide, so the first member within MEDIAN_TIE of the least cost wins
            let least = cost.iter().copied().fold(f64::INFINITY, f64::min);
            if let Some(i) = cost.iter().position(|&c| c <= least + MEDIAN_TIE) {
                *a = own[i];
            }
        }
    }
    if options.eight {
        // sectors 0..8 as numpy's mod(round(angle / (pi / 4)), 8), halves to even
        let sector: Vec<usize> = angle
            .iter()
            .map(|a| ((a / FRAC_PI_4).round_ties_even() as i64).rem_euclid(8) as usize)
            .collect();
        let mut sectors: Vec<usize> = sector.clone();
        sectors.sort_unstable();
        sectors.dedup();
        let merged_count: Vec<i64> = sectors
            .iter()
            .map(|&s| {
                (0..count.len())
                    .filter(|&m| sector[m] == s)
                    .map(|m| count[m])
                    .sum()
            })
            .collect();
        let mut order: Vec<usize> = (0..sectors.len()).collect();
        order.sort_by_key(|&g| std::cmp::Reverse(merged_count[g])); // stable: ties by sector
        let mut rank = vec![0; sectors.len()];
        for (r, &g) in order.iter().enumerate() {
            rank[g] = r;
        }
        let group = |m: usize| sectors.binary_search(&sector[m]).expect("its own sector");
        let mut speed_sum = vec![0.0; sectors.len()];
        let mut weight_sum = vec![0.0; sectors.len()];
        for m in 0..count.len() {
            speed_sum[group(m)] += speed[m] * count[m] as f64;
            weight_sum[group(m)] += weight[m];
        }
        let relabel: Vec<usize> = (0..count.len()).map(|m| rank[group(m)]).collect();
        labels.iter_mut().for_each(|l| *l = relabel[*l]);
        angle = order
            .iter()
            .map(|&g| wrap(sectors[g] as f64 * FRAC_PI_4))
            .collect();
        speed = order
            .iter()
            .map(|&g| speed_sum[g] / merged_count[g] as f64)
            .collect();
        weight = order.iter().map(|&g| weight_sum[g]).collect();
        count = order.iter().map(|&g| merged_count[g]).collect();
    }
    let n = angle.len();
    let mut members = vec![0i64; max_k];
    let mut resultant = vec![0.0; max_k]; // sums of cosines, then their means
    let mut mean = vec![0.0; max_k]; // sums of speeds, then their means
    let unit: Vec<[f64; 2]> = angle.iter().map(|a| [a.cos(), a.sin()]).collect();
    for (&[x, y], &l) in points.iter().zip(&labels) {
        let norm = (x * x + y * y).sqrt();
        members[l] += 1;
        // cos(direction - mode direction) as a dot product: no angle per sample
        resultant[l] += if norm > 0.0 {
            (x * unit[l][0] + y * unit[l][1]) / norm
        } else {
            unit[l][0] // atan2(0, 0) = 0
        };
        mean[l] += norm;
    }
    for m in 0..n {
        let size = members[m].max(1) as f64;
        resultant[m] /= size;
        mean[m] /= size;
    }
    let mut speed_std = vec![0.0; max_k]; // sums of squares, then the std
    for (&[x, y], &l) in points.iter().zip(&labels) {
        speed_std[l] += ((x * x + y * y).sqrt() - mean[l]).powi(2);
    }
    for m in 0..n {
        let std = if members[m] > 1 {
            (speed_std[m] / (members[m] - 1) as f64).sqrt()
        } else {
            options.default_speed_std
        };
        speed_std[m] = std.max(options.min_speed_std);
    }
    for m in n..max_k {
        (resultant[m], speed_std[m]) = (f64::NAN, f64::NAN);
    }
    let pad = |mut v: Vec<f64>| {
        v.resize(max_k, f64::NAN);
        v
    };
    count.resize(max_k, 0);
    CellModes {
        n,
        angle: pad(angle),
        speed: pad(speed),
        weight: pad(weight),
        count,
        members,
        resultant,
        speed_std,
    }
}

/// Largest von Mises concentration a mode gets (`crowdmap.flowmap.KAPPA_MAX`).
pub const KAPPA_MAX: f64 = 100.0;

/// Von Mises concentration from a mean resultant length `r` of `n` members, as
/// `crowdmap.flowmap.kappa_from_resultant` computes it: Best and Fisher's piecewise
/// inverse of A1, their small-sample correction below 15 members, NaN and infinity
/// replaced by `KAPPA_MAX`, then clipped to [0, `KAPPA_MAX`]. (Its powers go through
/// libm's `pow`, numpy's through its own: they may round differently, which the formula
/// for r near 1 amplifies to relative differences of about 1e-13.)
pub fn kappa_from_resultant(r: f64, n: f64) -> f64 {
    let r = r.clamp(0.0, 1.0);
    let mut kappa = if r < 0.53 {
        2.0 * r + r.powf(3.0) + 5.0 * r.powf(5.0) / 6.0
    } else if r < 0.85 {
        -0.4 + 1.39 * r + 0.43 / (1.0 - r)
    } else {
        1.0 / (r.powf(3.0) - 4.0 * (r * r) + 3.0 * r) // numpy squares by multiplying
    };
    if n < 15.0 {
        kappa = if kappa < 2.0 {
            let corrected = kappa - 2.0 / (n * kappa);
            if corrected.is_nan() {
                corrected // numpy's maximum keeps NaN, Rust's max would not
            } else {
                corrected.max(0.0)
            }
        } else {
            (n - 1.0).powf(3.0) * kappa / (n.powf(3.0) + n)
        };
    }
    if kappa.is_nan() || kappa == f64::INFINITY {
        kappa = KAPPA_MAX;
    }
    kappa.clamp(0.0, KAPPA_MAX)
}

/// `cell_modes` of every cell, in parallel: cell `c` owns
/// `points[offsets[c]..offsets[c + 1]]` and `clusterings[c]`.
pub fn cells_modes(
    points: &[[f64; 2]],
    offsets: &[usize],
    clusterings: &[Clustering<'_>],
    max_k: usize,
    options: ModeOptions,
) -> Vec<CellModes> {
    clusterings
        .par_iter()
        .enumerate()
        .map(|(c, cl)| cell_modes(&points[offsets[c]..offsets[c + 1]], cl, max_k, options))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const OPTIONS: ModeOptions = ModeOptions {
        median: false,
        eight: false,
        default_speed_std: 0.3,
        min_speed_std: 0.05,
    };

    #[test]
    fn two_flows_get_their_members_and_spreads() {
        let points = [[1.0, 0.0], [1.2, 0.0], [1.1, 0.1], [-1.0, 0.0]];
        let cl = Clustering {
            centers: &[[1.1, 1.0 / 30.0], [-1.0, 0.0]],
            counts: &[3, 1],
            mean_speed: &[1.1, 1.0],
        };
        let m = cell_modes(&points, &cl, 3, OPTIONS);
        assert_eq!(m.n, 2);
        assert_eq!(m.members, vec![3, 1, 0]);
        assert_eq!(m.count, vec![3, 1, 0]);
        assert!((m.weight[0] - 0.75).abs() < 1e-12);
        assert!((m.angle[1] - PI).abs() < 1e-12); // atan2(0, -1), in (-pi, pi]
        assert_eq!(m.speed_std[1], 0.3); // one member: the default
        assert!(m.angle[2].is_nan() && m.resultant[2].is_nan());
    }

    #[test]
    fn eight_directions_merge_modes_on_one_sector() {
        let points = [[1.0, 0.05], [1.0, -0.05], [0.0, 1.0]];
        let cl = Clustering {
            centers: &[[0.0, 1.0], [1.0, 0.05], [1.0, -0.05]],
            counts: &[1, 1, 1],
            mean_speed: &[1.0, 1.0, 2.0],
        };
        let options = ModeOptions {
            eight: true,
            ..OPTIONS
        };
        let m = cell_modes(&points, &cl, 3, options);
        assert_eq!(m.n, 2);
        assert_eq!(m.count[..2], [2, 1]); // east merged, then north
        assert_eq!(m.angle[0], 0.0);
        assert!((m.speed[0] - 1.5).abs() < 1e-12);
        assert_eq!(m.members[..2], [2, 1]);
    }

    #[test]
    fn kappa_covers_both_ends_and_the_small_sample_correction() {
        assert_eq!(kappa_from_resultant(0.0, 20.0), 0.0);
        assert_eq!(kappa_from_resultant(0.0, 3.0), 0.0); // 0 - 2 / 0 = -inf, clipped
        assert_eq!(kappa_from_resultant(1.0, 20.0), KAPPA_MAX); // 1 / 0
        assert_eq!(kappa_from_resultant(1.0, 1.0), KAPPA_MAX); // 0 x inf = NaN
        let r = 0.7;
        let large = -0.4 + 1.39 * r + 0.43 / (1.0 - r);
        assert_eq!(kappa_from_resultant(r, 15.0), large);
        assert_eq!(
            kappa_from_resultant(r, 5.0),
            4.0f64.powf(3.0) * large / (5.0f64.powf(3.0) + 5.0)
        );
    }

    #[test]
    fn the_median_is_a_member_direction() {
        let points = [[1.0, 0.0], [1.0, 0.1], [1.0, 0.5]];
        let cl = Clustering {
            centers: &[[1.0, 0.2]],
            counts: &[3],
            mean_speed: &[1.0],
        };
        let options = ModeOptions {
            median: true,
            ..OPTIONS
        };
        let m = cell_modes(&points, &cl, 1, options);
        assert_eq!(m.angle[0], 0.1f64.atan2(1.0));
    }
}
