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
///
/// Each pass over the points updates their distances and sums them in the same sweep
/// (the order of the additions is that of a separate sum), and the last centre's
/// distances, which nothing reads, are not computed.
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
    // as `Iterator::sum` adds: from -0.0, in order
    let mut total = d2.iter().fold(-0.0, |t, &d| t + d);
    while centers.len() < k {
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
        if centers.len() < k {
            total = -0.0;
            for (d, &p) in d2.iter_mut().zip(points) {
                *d = d.min(sq_dist(p, c));
                total += *d;
            }
        }
    }
}

/// Move the empty cluster `j` onto the point farthest from its own centre (as `centers`
/// now stand) and give that point to it.
fn refill_empty(points: &[[f64; 2]], centers: &mut [[f64; 2]], labels: &mut [u64], j: usize) {
    let (far, _) = labels
        .iter()
        .zip(points)
        .map(|(&l, &p)| sq_dist(p, centers[l as usize]))
        .enumerate()
        .fold(
            (0, -1.0),
            |best, (i, d)| if d > best.1 { (i, d) } else { best },
        );
    centers[j] = points[far];
    labels[far] = j as u64;
}

/// One Lloyd run from `centers` (updated in place); returns the WSS, with each point's
/// cluster in `labels`. `sums` and `counts` are scratch space.
///
/// Each pass assigns every point to its nearest centre and accumulates the new centres in
/// the same sweep. When a pass changes no label, the centres it was measured against are
/// already the means of their clusters, so that pass's WSS is final. An empty cluster
/// moves onto the point farthest from its centre (`refill_empty`).
fn lloyd(
    points: &[[f64; 2]],
    centers: &mut [[f64; 2]],
    max_iter: usize,
    labels: &mut Vec<u64>,
    scratch: &mut (Vec<[f64; 2]>, Vec<usize>),
) -> f64 {
    let k = centers.len();
    labels.clear();
    labels.resize(points.len(), u64::MAX);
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
            if *label != j as u64 {
                *label = j as u64;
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
                refill_empty(points, centers, labels, j);
            }
        }
    }
}

/// The points of a cell as separate x and y columns, so that a pass computes the
/// distances of several points to a centre at once.
#[derive(Default)]
struct Columns {
    x: Vec<f64>,
    y: Vec<f64>,
}

impl Columns {
    fn fill(&mut self, points: &[[f64; 2]]) {
        self.x.clear();
        self.x.extend(points.iter().map(|p| p[0]));
        self.y.clear();
        self.y.extend(points.iter().map(|p| p[1]));
    }
}

/// Each point's nearest centre in `c` (the first of equal distances) into `label`, and
/// its squared distance into `best`; the points are the columns `xs`, `ys`. Returns
/// whether a label changed.
///
/// The distances are `sq_dist`'s, and each point compares the centres in index order
/// with a strict `<`, as `nearest` does, so both give the same labels and distances.
#[cfg(target_arch = "x86_64")]
#[inline]
fn nearest_all<const K: usize>(
    xs: &[f64],
    ys: &[f64],
    c: &[[f64; 2]; K],
    best: &mut [f64],
    label: &mut [u64],
) -> bool {
    // SAFETY: SSE2 is part of the x86_64 baseline: every CPU this target runs on has it.
    unsafe { nearest_all_sse2(xs, ys, c, best, label) }
}

/// `nearest_all` on two points at a time.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn nearest_all_sse2<const K: usize>(
    xs: &[f64],
    ys: &[f64],
    c: &[[f64; 2]; K],
    best: &mut [f64],
    label: &mut [u64],
) -> bool {
    use std::arch::x86_64::{
        _mm_add_pd, _mm_and_pd, _mm_andnot_pd, _mm_castpd_si128, _mm_castsi128_pd, _mm_cmplt_pd,
        _mm_cvtsd_f64, _mm_cvtsi128_si64, _mm_min_pd, _mm_mul_pd, _mm_or_pd, _mm_set1_epi64x,
        _mm_set1_pd, _mm_set_pd, _mm_sub_pd, _mm_unpackhi_epi64, _mm_unpackhi_pd,
    };
    let cx: [_; K] = std::array::from_fn(|j| _mm_set1_pd(c[j][0]));
    let cy: [_; K] = std::array::from_fn(|j| _mm_set1_pd(c[j][1]));
    // the labels ride in the bits of the float lanes, selected with the comparison masks
    let index: [_; K] = std::array::from_fn(|j| _mm_castsi128_pd(_mm_set1_epi64x(j as i64)));
    let mut changed = 0;
    let pairs = xs.len() / 2;
    for q in 0..pairs {
        let i = 2 * q;
        let x = _mm_set_pd(xs[i + 1], xs[i]);
        let y = _mm_set_pd(ys[i + 1], ys[i]);
        let mut b = _mm_set1_pd(f64::INFINITY);
        let mut l = index[0];
        for j in 0..K {
            let dx = _mm_sub_pd(x, cx[j]);
            let dy = _mm_sub_pd(y, cy[j]);
            let d = _mm_add_pd(_mm_mul_pd(dx, dx), _mm_mul_pd(dy, dy));
            let closer = _mm_cmplt_pd(d, b);
            b = _mm_min_pd(d, b); // d < b ? d : b, lane by lane
            l = _mm_or_pd(_mm_and_pd(closer, index[j]), _mm_andnot_pd(closer, l));
        }
        best[i] = _mm_cvtsd_f64(b);
        best[i + 1] = _mm_cvtsd_f64(_mm_unpackhi_pd(b, b));
        let l = _mm_castpd_si128(l);
        let (l0, l1) = (
            _mm_cvtsi128_si64(l) as u64,
            _mm_cvtsi128_si64(_mm_unpackhi_epi64(l, l)) as u64,
        );
        changed |= (label[i] ^ l0) | (label[i + 1] ^ l1);
        (label[i], label[i + 1]) = (l0, l1);
    }
    if xs.len() % 2 == 1 {
        let i = xs.len() - 1;
        let (j, d) = nearest([xs[i], ys[i]], c);
        changed |= label[i] ^ j as u64;
        (best[i], label[i]) = (d, j as u64);
    }
    changed != 0
}

/// `nearest` of every point (see the x86_64 version).
#[cfg(not(target_arch = "x86_64"))]
fn nearest_all<const K: usize>(
    xs: &[f64],
    ys: &[f64],
    c: &[[f64; 2]; K],
    best: &mut [f64],
    label: &mut [u64],
) -> bool {
    let mut changed = false;
    for i in 0..xs.len() {
        let (j, d) = nearest([xs[i], ys[i]], c);
        changed |= label[i] != j as u64;
        (best[i], label[i]) = (d, j as u64);
    }
    changed
}

/// `lloyd` for `K` clusters known at compile time, with the same result to the bit.
///
/// A pass first finds every point's nearest centre, centre by centre over all points (a
/// loop the compiler vectorises; each point still compares the centres in index order,
/// keeping the first of equal distances), then checks whether a label changed. Only the
/// last pass needs the WSS, and only the others the new centres, each summed in the
/// order of the points as `lloyd` sums them.
fn lloyd_fixed<const K: usize>(
    points: &[[f64; 2]],
    columns: &Columns,
    centers: &mut [[f64; 2]],
    max_iter: usize,
    labels: &mut Vec<u64>,
    best: &mut Vec<f64>,
) -> f64 {
    let n = points.len();
    let mut c: [[f64; 2]; K] = centers.try_into().expect("K centres");
    labels.clear();
    labels.resize(n, u64::MAX);
    let (xs, ys) = (&columns.x[..n], &columns.y[..n]);
    let mut iter = 0;
    loop {
        best.resize(n, 0.0);
        let changed = nearest_all(xs, ys, &c, &mut best[..n], labels);
        iter += 1;
        if !changed || iter >= max_iter {
            centers.copy_from_slice(&c);
            return best[..n].iter().fold(0.0, |wss, &d| wss + d);
        }
        let mut sums = [[0.0f64; 2]; K];
        for (&j, &p) in labels.iter().zip(points) {
            let j = j as usize;
            sums[j][0] += p[0];
            sums[j][1] += p[1];
        }
        let counts: [usize; K] =
            std::array::from_fn(|j| labels.iter().filter(|&&l| l == j as u64).count());
        for j in 0..K {
            if counts[j] > 0 {
                let n = counts[j] as f64;
                c[j] = [sums[j][0] / n, sums[j][1] / n];
            } else {
                refill_empty(points, &mut c, labels, j);
            }
        }
    }
}

/// Buffers a worker's clusterings reuse from run to run and from cell to cell (their
/// contents are scratch).
#[derive(Default)]
pub struct Scratch {
    centers: Vec<[f64; 2]>,
    labels: Vec<u64>,
    best_centers: Vec<[f64; 2]>,
    best_labels: Vec<u64>,
    columns: Columns,
    dist: Vec<f64>,
    d2: Vec<f64>,
    lloyd: (Vec<[f64; 2]>, Vec<usize>),
    norm: Vec<f64>,
    counts: Vec<i64>,
    norms: Vec<f64>,
    order: Vec<usize>,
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
    scratch.columns.fill(points);
    let mut best = f64::INFINITY;
    for run in 0..params.n_init.max(1) {
        kmeanspp(points, k, rng, &mut scratch.centers, &mut scratch.d2);
        let (centers, labels) = (&mut scratch.centers, &mut scratch.labels);
        let (cols, dist) = (&scratch.columns, &mut scratch.dist);
        let max_iter = params.max_iter;
        let wss = match k {
            2 => lloyd_fixed::<2>(points, cols, centers, max_iter, labels, dist),
            3 => lloyd_fixed::<3>(points, cols, centers, max_iter, labels, dist),
            4 => lloyd_fixed::<4>(points, cols, centers, max_iter, labels, dist),
            _ => lloyd(points, centers, max_iter, labels, &mut scratch.lloyd),
        };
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
    cluster_cell_with(points, params, elbow, seed, &mut Scratch::default())
}

/// `cluster_cell` with the buffers of `scratch` (for a worker that clusters many cells).
pub fn cluster_cell_with(
    points: &[[f64; 2]],
    params: KMeansParams,
    elbow: ElbowParams,
    seed: u64,
    scratch: &mut Scratch,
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
    // each point's speed, once for every K tried
    let mut norm = std::mem::take(&mut scratch.norm);
    norm.clear();
    norm.extend(points.iter().map(|p| p[0].hypot(p[1])));
    let mut counts = std::mem::take(&mut scratch.counts);
    let mut norms = std::mem::take(&mut scratch.norms);
    let mut order = std::mem::take(&mut scratch.order);
    counts.clear();
    counts.resize(mk, 0);
    norms.clear();
    norms.resize(mk, 0.0);
    out.k = choose_k(points.len(), mk, elbow, |k| {
        let wss = best_kmeans(points, k, params, &mut rng, scratch);
        let (centers, labels) = (&scratch.best_centers, &scratch.best_labels);
        counts[..k].iter_mut().for_each(|c| *c = 0);
        norms[..k].iter_mut().for_each(|s| *s = 0.0);
        for (&j, &speed) in labels.iter().zip(&norm) {
            counts[j as usize] += 1;
            norms[j as usize] += speed;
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
    (scratch.norm, scratch.counts, scratch.norms, scratch.order) = (norm, counts, norms, order);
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
        .map_init(Scratch::default, |scratch, c| {
            let own = &points[offsets[c]..offsets[c + 1]];
            cluster_cell_with(own, params, elbow, seeds[c], scratch)
        })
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
    fn fixed_k_lloyd_is_the_generic_one_to_the_bit() {
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        for trial in 0..300 {
            let n = rng.random_range(2..40);
            // coarse values: ties between distances and duplicated points
            let grid = if trial % 2 == 0 { 4.0 } else { 1e6 };
            let points: Vec<[f64; 2]> = (0..n)
                .map(|_| {
                    let v = [rng.random::<f64>() * 3.0 - 1.5, rng.random::<f64>() * 3.0];
                    [(v[0] * grid).round() / grid, (v[1] * grid).round() / grid]
                })
                .collect();
            let mut columns = Columns::default();
            columns.fill(&points);
            for k in 2..=4usize.min(n) {
                // starts from points (some repeated: empty clusters) and from far away
                let start: Vec<[f64; 2]> = (0..k)
                    .map(|j| match trial % 3 {
                        0 => points[rng.random_range(0..n)],
                        1 => points[j % 2],
                        _ => [10.0 * j as f64, -5.0],
                    })
                    .collect();
                let max_iter = 1 + trial % 7;
                let (mut a, mut b) = (start.clone(), start);
                let (mut la, mut lb, mut dist) = (Vec::new(), Vec::new(), Vec::new());
                let wa = lloyd(&points, &mut a, max_iter, &mut la, &mut Default::default());
                let wb = match k {
                    2 => lloyd_fixed::<2>(&points, &columns, &mut b, max_iter, &mut lb, &mut dist),
                    3 => lloyd_fixed::<3>(&points, &columns, &mut b, max_iter, &mut lb, &mut dist),
                    _ => lloyd_fixed::<4>(&points, &columns, &mut b, max_iter, &mut lb, &mut dist),
                };
                assert_eq!(wa.to_bits(), wb.to_bits(), "trial {trial}, k {k}");
                assert_eq!(la, lb);
                let bits =
                    |c: &[[f64; 2]]| c.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&a), bits(&b));
            }
        }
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
