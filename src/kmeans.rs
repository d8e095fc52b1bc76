//! Batched K-means over many small 2-D point sets (one set per grid cell).
//!
//! Each cell is clustered for every K in `1..=max_k` with k-means++ seeding and Lloyd
//! iterations, keeping the best of `n_init` restarts. Cells are independent, so they run in
//! parallel; each cell draws from its own generator seeded by the caller, so the result does
//! not depend on thread scheduling or on which other cells are in the batch.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;

use crate::elbow::{choose_k, ElbowParams};

/// Settings shared by every cell of a batch.
#[derive(Clone, Copy, Debug)]
pub struct KMeansParams {
    /// Largest number of clusters tried (K = 1..=max_k).
    pub max_k: usize,
    /// Restarts per K (K >= 2); the restart with the lowest WSS is kept.
    pub n_init: usize,
    /// Lloyd iterations per restart, at most.
    pub max_iter: usize,
}

/// The clusterings of one cell for the K its elbow rule looked at.
///
/// Index `k - 1` holds the clustering with `k` clusters; per-cluster slices have `max_k`
/// entries of which the first `k` are used. Clusters are ordered by decreasing size.
#[derive(Clone, Debug)]
pub struct CellClustering {
    /// The K the elbow rule chose (0 for a cell without points).
    pub k: usize,
    /// Within-cluster sum of squares per K; NaN where K exceeds the number of points or
    /// the rule stopped before it.
    pub wss: Vec<f64>,
    /// Cluster centres, `max_k * max_k` points: `[k - 1][j]`.
    pub centers: Vec<[f64; 2]>,
    /// Members per cluster, `max_k * max_k`.
    pub counts: Vec<i64>,
    /// Mean norm of the members' vectors per cluster, `max_k * max_k`.
    pub mean_norm: Vec<f64>,
}

fn sq_dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    dx * dx + dy * dy
}

/// Index and squared distance of the centre nearest to `p`.
fn nearest(p: [f64; 2], centers: &[[f64; 2]]) -> (usize, f64) {
    let mut best = (0, f64::INFINITY);
    for (j, &c) in centers.iter().enumerate() {
        let d = sq_dist(p, c);
        if d < best.1 {
            best = (j, d);
        }
    }
    best
}

/// k-means++ seeding: the first centre uniformly, each next one with probability
/// proportional to the squared distance to the nearest centre chosen so far. The centres
/// go into `centers` (cleared first); `d2` is scratch space.
fn kmeanspp(
    points: &[[f64; 2]],
    k: usize,
    rng: &mut Pcg64Mcg,
    centers: &mut Vec<[f64; 2]>,
    d2: &mut Vec<f64>,
) {
    let n = points.len();
    centers.clear();
    centers.push(points[rng.random_range(0..n)]);
    d2.clear();
    d2.extend(points.iter().map(|&p| sq_dist(p, centers[0])));
    while centers.len() < k {
        let total: f64 = d2.iter().sum();
        let idx = if total > 0.0 {
            let mut r = rng.random::<f64>() * total;
            let mut chosen = n - 1;
            for (i, &d) in d2.iter().enumerate() {
                if r < d {
                    chosen = i;
                    break;
                }
                r -= d;
            }
            chosen
        } else {
            // All points coincide with chosen centres: any point is as good as another.
            rng.random_range(0..n)
        };
        let c = points[idx];
        centers.push(c);
        for (d, &p) in d2.iter_mut().zip(points) {
            *d = d.min(sq_dist(p, c));
        }
    }
}

/// One Lloyd run from `centers` (updated in place); returns the WSS, with each point's
/// cluster in `labels`. `sums` and `counts` are scratch space.
///
/// Each pass assigns every point to its nearest centre and accumulates the new centres in
/// the same sweep. When a pass changes no label, the centres it was measured against are
/// already the means of their clusters, so that pass's WSS is final.
fn lloyd(
    points: &[[f64; 2]],
    centers: &mut [[f64; 2]],
    max_iter: usize,
    labels: &mut Vec<usize>,
    scratch: &mut (Vec<[f64; 2]>, Vec<usize>),
) -> f64 {
    let k = centers.len();
    labels.clear();
    labels.resize(points.len(), usize::MAX);
    let (sums, counts) = scratch;
    sums.clear();
    sums.resize(k, [0.0; 2]);
    counts.clear();
    counts.resize(k, 0);
    let mut iter = 0;
    loop {
        let mut changed = false;
        let mut wss = 0.0;
        sums.iter_mut().for_each(|s| *s = [0.0, 0.0]);
        counts.iter_mut().for_each(|c| *c = 0);
        for (label, &p) in labels.iter_mut().zip(points) {
            let (j, d) = nearest(p, centers);
            wss += d;
            if *label != j {
                *label = j;
                changed = true;
            }
            sums[j][0] += p[0];
            sums[j][1] += p[1];
            counts[j] += 1;
        }
        iter += 1;
        if !changed || iter >= max_iter {
            return wss;
        }
        for j in 0..k {
            if counts[j] > 0 {
                let n = counts[j] as f64;
                centers[j] = [sums[j][0] / n, sums[j][1] / n];
            } else {
                // Empty cluster: move it onto the point farthest from its own centre (as
                // measured in this pass) and give that point to it.
                let (far, _) = labels
                    .iter()
                    .zip(points)
                    .map(|(&l, &p)| sq_dist(p, centers[l]))
                    .enumerate()
                    .fold(
                        (0, -1.0),
                        |best, (i, d)| if d > best.1 { (i, d) } else { best },
                    );
                centers[j] = points[far];
                labels[far] = j;
            }
        }
    }
}

/// Buffers one cell's clustering reuses from run to run (their contents are scratch).
#[derive(Default)]
struct Scratch {
    centers: Vec<[f64; 2]>,
    labels: Vec<usize>,
    best_centers: Vec<[f64; 2]>,
    best_labels: Vec<usize>,
    d2: Vec<f64>,
    lloyd: (Vec<[f64; 2]>, Vec<usize>),
}

/// The best of `n_init` k-means++ + Lloyd runs with `k` clusters (exact for `k == 1`):
/// its WSS, with its centres and labels in `scratch.best_centers` and `.best_labels`.
fn best_kmeans(
    points: &[[f64; 2]],
    k: usize,
    params: KMeansParams,
    rng: &mut Pcg64Mcg,
    scratch: &mut Scratch,
) -> f64 {
    let n = points.len();
    if k == 1 {
        let sum = points
            .iter()
            .fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
        let c = [sum[0] / n as f64, sum[1] / n as f64];
        scratch.best_centers.clear();
        scratch.best_centers.push(c);
        scratch.best_labels.clear();
        scratch.best_labels.resize(n, 0);
        return points.iter().map(|&p| sq_dist(p, c)).sum();
    }
    let mut best = f64::INFINITY;
    for run in 0..params.n_init.max(1) {
        kmeanspp(points, k, rng, &mut scratch.centers, &mut scratch.d2);
        let wss = lloyd(
            points,
            &mut scratch.centers,
            params.max_iter,
            &mut scratch.labels,
            &mut scratch.lloyd,
        );
        if run == 0 || wss < best {
            best = wss;
            std::mem::swap(&mut scratch.centers, &mut scratch.best_centers);
            std::mem::swap(&mut scratch.labels, &mut scratch.best_labels);
        }
    }
    best
}

/// Cluster one cell's points for K = 1, 2, ... until `elbow` settles on K.
///
/// Clusterings for K beyond the last one the rule needed stay NaN / 0 in the output.
pub fn cluster_cell(
    points: &[[f64; 2]],
    params: KMeansParams,
    elbow: ElbowParams,
    seed: u64,
) -> CellClustering {
    let mk = params.max_k;
    let mut out = CellClustering {
        k: 0,
        wss: vec![f64::NAN; mk],
        centers: vec![[f64::NAN; 2]; mk * mk],
        counts: vec![0; mk * mk],
        mean_norm: vec![f64::NAN; mk * mk],
    };
    if points.is_empty() {
        return out;
    }
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut scratch = Scratch::default();
    // each point's speed, once for every K tried
    let norm: Vec<f64> = points.iter().map(|p| p[0].hypot(p[1])).collect();
    let mut counts = vec![0i64; mk];
    let mut norms = vec![0.0f64; mk];
    let mut order: Vec<usize> = Vec::with_capacity(mk);
    out.k = choose_k(points.len(), mk, elbow, |k| {
        let wss = best_kmeans(points, k, params, &mut rng, &mut scratch);
        let (centers, labels) = (&scratch.best_centers, &scratch.best_labels);
        counts[..k].iter_mut().for_each(|c| *c = 0);
        norms[..k].iter_mut().for_each(|s| *s = 0.0);
        for (&j, &speed) in labels.iter().zip(&norm) {
            counts[j] += 1;
            norms[j] += speed;
        }
        // Order clusters by size (largest first), ties by centre, for a canonical output.
        order.clear();
        order.extend(0..k);
        order.sort_by(|&a, &b| {
            counts[b]
                .cmp(&counts[a])
                .then(centers[a][0].total_cmp(&centers[b][0]))
                .then(centers[a][1].total_cmp(&centers[b][1]))
        });
        out.wss[k - 1] = wss;
        for (slot, &j) in order.iter().enumerate() {
            let at = (k - 1) * mk + slot;
            out.centers[at] = centers[j];
            out.counts[at] = counts[j];
            out.mean_norm[at] = if counts[j] > 0 {
                norms[j] / counts[j] as f64
            } else {
                f64::NAN
            };
        }
        wss
    });
    out
}

/// Cluster every cell of a batch in parallel. `offsets` has one entry more than `seeds`;
/// cell `c` owns `points[offsets[c]..offsets[c + 1]]`.
pub fn cluster_cells(
    points: &[[f64; 2]],
    offsets: &[usize],
    seeds: &[u64],
    params: KMeansParams,
    elbow: ElbowParams,
) -> Vec<CellClustering> {
    (0..seeds.len())
        .into_par_iter()
        .map(|c| cluster_cell(&points[offsets[c]..offsets[c + 1]], params, elbow, seeds[c]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const PARAMS: KMeansParams = KMeansParams {
        max_k: 3,
        n_init: 3,
        max_iter: 100,
    };
    const ALL: ElbowParams = ElbowParams {
        selection: crate::elbow::Selection::All,
        wss_threshold: 0.5,
        min_wss_drop: 0.3,
    };

    #[test]
    fn two_separated_blobs_split_at_k2() {
        let mut pts = Vec::new();
        for i in 0..20 {
            let e = (i as f64) * 0.001;
            pts.push([1.0 + e, 0.0]);
            pts.push([-1.0 - e, 0.0]);
        }
        let r = cluster_cell(&pts, PARAMS, ALL, 7);
        assert!(r.wss[0] > 30.0);
        assert!(r.wss[1] < 1e-2);
        assert_eq!(r.counts[3], 20);
        assert_eq!(r.counts[4], 20);
    }

    #[test]
    fn k_above_n_is_nan() {
        let pts = [[0.0, 1.0], [1.0, 0.0]];
        let r = cluster_cell(&pts, PARAMS, ALL, 1);
        assert!(r.wss[1].abs() < 1e-12);
        assert!(r.wss[2].is_nan());
    }

    #[test]
    fn same_seed_same_result() {
        let pts: Vec<[f64; 2]> = (0..50)
            .map(|i| [((i * 37) % 11) as f64, ((i * 17) % 7) as f64])
            .collect();
        let a = cluster_cell(&pts, PARAMS, ALL, 42);
        let b = cluster_cell(&pts, PARAMS, ALL, 42);
        assert_eq!(a.wss, b.wss);
        assert_eq!(a.counts, b.counts);
    }
}
