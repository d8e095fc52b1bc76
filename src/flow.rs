//! The flow-matching log-likelihood of crowd observations for many particle poses.
//!
//! Mirrors `crowdmap.localization.flow_model.FlowMatchingModel.log_likelihood` (the Python
//! docstring defines the models); this loop over particles x observations x modes is what
//! numpy could only express with (P, M, K) temporaries. `log_likelihood` is the angle-only
//! score ("calibrated", "paper"), `mixture_log_likelihood` the (speed, direction) mixture.

use std::f64::consts::PI;

/// A flow map's modes on its grid, flattened row-major: cell (r, c) owns
/// `angles[(r * cols + c) * k .. + k]` (NaN where absent) and `scale[r * cols + c]`, the
/// factor turning pi minus the angle to the nearest mode into the score s.
pub struct FlowGrid<'a> {
    pub origin: [f64; 2],
    pub resolution: f64,
    pub rows: usize,
    pub cols: usize,
    pub k: usize,
    pub angles: &'a [f64],
    pub scale: &'a [f64],
}

/// How an observation's score s becomes a likelihood (see the Python model).
#[derive(Clone, Copy)]
pub struct FlowScore {
    pub floor: f64,
    pub empty: f64,
}

/// `a` wrapped to (-pi, pi]: one addition for an angle within one turn of that range (a
/// wrapped heading plus a wrapped direction), a division only beyond it.
fn wrap(a: f64) -> f64 {
    let once = if a > PI {
        a - 2.0 * PI
    } else if a <= -PI {
        a + 2.0 * PI
    } else {
        return a;
    };
    if once > PI || once <= -PI {
        let w = PI - (PI - a).rem_euclid(2.0 * PI);
        if w <= -PI {
            w + 2.0 * PI
        } else {
            w
        }
    } else {
        once
    }
}

/// Smallest unsigned angle between two directions in (-pi, pi], in [0, pi].
fn angle_between(a: f64, b: f64) -> f64 {
    let d = (a - b).abs();
    d.min(2.0 * PI - d)
}

/// Score s of one observation with world start (x, y) and world direction `theta`.
fn score(grid: &FlowGrid, s: FlowScore, x: f64, y: f64, theta: f64) -> f64 {
    let fx = (x - grid.origin[0]) / grid.resolution + 1e-9;
    let fy = (y - grid.origin[1]) / grid.resolution + 1e-9;
    // For non-negative values truncation is floor (and avoids a libm call).
    if !(fx >= 0.0 && fy >= 0.0 && fx < grid.cols as f64 && fy < grid.rows as f64) {
        return s.empty;
    }
    let cell = fy as usize * grid.cols + fx as usize;
    let modes = &grid.angles[cell * grid.k..(cell + 1) * grid.k];
    let theta = wrap(theta);
    let mut best = f64::INFINITY;
    for &m in modes {
        if !m.is_nan() {
            best = best.min(angle_between(theta, m));
        }
    }
    if best == f64::INFINITY {
        return s.empty;
    }
    (PI - best) * grid.scale[cell]
}

/// A sum of logarithms taken one `ln` per 16 factors (ln is the costliest step of the
/// flow kernels): factors are multiplied, and the product is folded into the sum every
/// 16th factor, or as soon as it leaves [`FOLD_BELOW`, `FOLD_ABOVE`]; a factor beyond
/// those bounds is added by its own logarithm. The product then stays within them, and
/// times a factor within them it cannot under- or overflow, whatever the factors (each
/// positive). While every factor and product stays within the bounds, the sum is the
/// same, to the bit, as with a fold every 16th factor only.
struct LogProduct {
    log_sum: f64,
    product: f64,
    n: usize,
}

/// Bounds of the running product and of the factors multiplied into it: the product of two
/// values within them stays inside f64's range (about 1e-308 to 1e308).
const FOLD_BELOW: f64 = 1e-150;
const FOLD_ABOVE: f64 = 1e150;

impl LogProduct {
    fn new() -> Self {
        Self {
            log_sum: 0.0,
            product: 1.0,
            n: 0,
        }
    }

    fn push(&mut self, factor: f64) {
        if !(FOLD_BELOW..=FOLD_ABOVE).contains(&factor) {
            self.log_sum += factor.ln();
            return;
        }
        self.product *= factor;
        self.n += 1;
        if self.n.is_multiple_of(16) || !(FOLD_BELOW..=FOLD_ABOVE).contains(&self.product) {
            self.log_sum += self.product.ln();
            self.product = 1.0;
        }
    }

    /// Add a factor given by its logarithm (one too large or too small for an f64).
    fn push_ln(&mut self, log_factor: f64) {
        self.log_sum += log_factor;
    }

    fn ln(self) -> f64 {
        self.log_sum + self.product.ln()
    }
}

/// Log-likelihood per particle: sum over observations of log(floor + (1 - floor) s),
/// each term at least `log_tiny`. `poses` is P x [x, y, theta]; `obs` is M x
/// [x, y, l, theta] in the robot frame.
pub fn log_likelihood(
    grid: &FlowGrid,
    s: FlowScore,
    poses: &[[f64; 3]],
    obs: &[[f64; 4]],
    log_tiny: f64,
) -> Vec<f64> {
    let tiny = log_tiny.exp();
    let one = |p: &[f64; 3]| -> f64 {
        let (sin, cos) = p[2].sin_cos();
        // Clamping each factor at exp(log_tiny) equals clamping each log; `LogProduct`
        // folds the product before it underflows.
        let mut total = LogProduct::new();
        for o in obs {
            let x = p[0] + cos * o[0] - sin * o[1];
            let y = p[1] + sin * o[0] + cos * o[1];
            let like = s.floor + (1.0 - s.floor) * score(grid, s, x, y, o[3] + p[2]);
            total.push(like.max(tiny));
        }
        total.ln()
    };
    crate::par::map_items(poses, obs.len(), one)
}

/// Values per mode in `MixtureGrid::modes`: cos mu, sin mu, kappa, a, s, b. Everything
/// that depends on neither the particle nor the observation is folded in: the mode adds
/// `exp(a + kappa * cos(phi - mu) - b * (l - s)^2 + c)` to p_cell / p_ref, where `a` is
/// its log weight plus the von Mises and truncated-normal log normalisers minus kappa, `s`
/// its mean speed (m/s), `b` = 1 / (2 sigma^2) and `c` the observation's -log p_ref.
pub const MODE_WIDTH: usize = 6;

/// The mixture model's map: per cell (row-major) its modes
/// `modes[(cell * k + j) * MODE_WIDTH ..]` for j < `n_modes[cell]` and its presence factor
/// `presence[cell]` = (1 - eps) rho, negative where the cell was never watched (the
/// observation is then neutral).
pub struct MixtureGrid<'a> {
    pub origin: [f64; 2],
    pub resolution: f64,
    pub rows: usize,
    pub cols: usize,
    pub k: usize,
    pub modes: &'a [f64],
    pub n_modes: &'a [i64],
    pub presence: &'a [f64],
    pub eps: f64,
    /// Factor (exp of the log-ratio) of a movement off the grid or in a never-watched cell.
    pub unwatched: f64,
}

/// Sum over observations of log[(1 - eps) rho p_c / p_ref + eps] per particle (movements
/// off the grid or in never-watched cells add log `unwatched`, 0 by default). `obs` is M x [x, y, l, theta] in the robot frame; `neg_log_ref[i]` is
/// -log p_ref of observation i, or NaN for a movement scored by presence only (too slow
/// to have a direction: p_c is taken as p_ref).
pub fn mixture_log_likelihood(
    grid: &MixtureGrid,
    poses: &[[f64; 3]],
    obs: &[[f64; 4]],
    neg_log_ref: &[f64],
) -> Vec<f64> {
    // The observations' own direction, once: the world direction's cosine and sine then
    // follow from the angle-addition formulas without a trig call per particle-observation.
    let trig: Vec<(f64, f64)> = obs.iter().map(|o| o[3].sin_cos()).collect();
    let one = |p: &[f64; 3]| -> f64 {
        let (sin, cos) = p[2].sin_cos();
        // Each factor is at least eps (the binding checks unwatched >= ln eps); above, it
        // is unbounded (a movement far faster than p_ref expects, in a cell whose speeds
        // spread wider). `LogProduct` folds the product before it overflows, and a factor
        // that overflows on its own is added by its logarithm.
        let mut total = LogProduct::new();
        for (i, o) in obs.iter().enumerate() {
            let x = p[0] + cos * o[0] - sin * o[1];
            let y = p[1] + sin * o[0] + cos * o[1];
            let fx = (x - grid.origin[0]) / grid.resolution + 1e-9;
            let fy = (y - grid.origin[1]) / grid.resolution + 1e-9;
            let on_grid = fx >= 0.0 && fy >= 0.0 && fx < grid.cols as f64 && fy < grid.rows as f64;
            // truncation is floor for non-negative values
            let cell = if on_grid {
                fy as usize * grid.cols + fx as usize
            } else {
                0
            };
            if !on_grid || grid.presence[cell] < 0.0 {
                total.push(grid.unwatched);
                continue;
            }
            let c = neg_log_ref[i];
            let n = grid.n_modes[cell] as usize;
            let ratio = if n == 0 || c.is_nan() {
                1.0
            } else {
                let (so, co) = trig[i];
                // world direction phi = theta_obs + theta_particle
                let cos_phi = co * cos - so * sin;
                let sin_phi = so * cos + co * sin;
                let l = o[2];
                let first = cell * grid.k * MODE_WIDTH;
                let modes = &grid.modes[first..first + n * MODE_WIDTH];
                let exponent = |m: &[f64]| {
                    let cos_d = cos_phi * m[0] + sin_phi * m[1];
                    let dl = l - m[4];
                    m[3] + m[2] * cos_d - m[5] * dl * dl + c
                };
                let mut sum = 0.0;
                for m in modes.chunks_exact(MODE_WIDTH) {
                    sum += exponent(m).exp();
                }
                if sum == f64::INFINITY && grid.presence[cell] > 0.0 {
                    // log[(1 - eps) rho sum + eps] from the exponents (log-sum-exp); eps is
                    // then negligible
                    let top = modes
                        .chunks_exact(MODE_WIDTH)
                        .map(exponent)
                        .fold(f64::NEG_INFINITY, f64::max);
                    let rest: f64 = modes
                        .chunks_exact(MODE_WIDTH)
                        .map(|m| (exponent(m) - top).exp())
                        .sum();
                    total.push_ln(grid.presence[cell].ln() + top + rest.ln());
                    continue;
                }
                sum
            };
            let presence = grid.presence[cell];
            // a cell with rho = 0 scores eps whatever the ratio (0 x inf would be NaN)
            total.push(
                (if presence > 0.0 {
                    presence * ratio
                } else {
                    0.0
                }) + grid.eps,
            );
        }
        total.ln()
    };
    crate::par::map_items(poses, obs.len(), one)
}

/// Number of groups among movements `obs` (M x [x, y, l, theta]): single-linkage clusters
/// of movements whose starts are within `radius` and whose velocities
/// (l cos theta, l sin theta) are within `speed` of each other (both inclusive).
pub fn group_count(obs: &[[f64; 4]], radius: f64, speed: f64) -> usize {
    let v: Vec<[f64; 2]> = obs
        .iter()
        .map(|o| {
            let (s, c) = o[3].sin_cos();
            [o[2] * c, o[2] * s]
        })
        .collect();
    // union-find with path halving
    let mut parent: Vec<usize> = (0..obs.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    let (r2, s2) = (radius * radius, speed * speed);
    let mut groups = obs.len();
    for i in 0..obs.len() {
        for j in i + 1..obs.len() {
            let (dx, dy) = (obs[i][0] - obs[j][0], obs[i][1] - obs[j][1]);
            let (du, dv) = (v[i][0] - v[j][0], v[i][1] - v[j][1]);
            if dx * dx + dy * dy <= r2 && du * du + dv * dv <= s2 {
                let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                if a != b {
                    parent[a] = b;
                    groups -= 1;
                }
            }
        }
    }
    groups
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One cell of side `resolution` at `origin`, with directions `angles`.
    fn one_cell<'a>(
        origin: [f64; 2],
        resolution: f64,
        angles: &'a [f64],
        scale: &'a [f64],
    ) -> FlowGrid<'a> {
        FlowGrid {
            origin,
            resolution,
            rows: 1,
            cols: 1,
            k: angles.len(),
            angles,
            scale,
        }
    }

    /// A row of 1 m cells from the origin, one per entry of `n_modes`, with eps 0.1 and
    /// neutral never-watched cells.
    fn mixture_row<'a>(
        k: usize,
        modes: &'a [f64],
        n_modes: &'a [i64],
        presence: &'a [f64],
    ) -> MixtureGrid<'a> {
        MixtureGrid {
            origin: [0.0, 0.0],
            resolution: 1.0,
            rows: 1,
            cols: n_modes.len(),
            k,
            modes,
            n_modes,
            presence,
            eps: 0.1,
            unwatched: 1.0,
        }
    }

    #[test]
    fn one_east_cell_scores_by_hand() {
        let angles = [0.0, f64::NAN];
        let scale = [1.0 / (PI * 0.5)];
        let grid = one_cell([0.0, 0.0], 1.0, &angles, &scale);
        let s = FlowScore {
            floor: 0.2,
            empty: 0.0,
        };
        let poses = [[0.5, 0.5, 0.0], [0.5, 0.5, PI / 2.0], [5.0, 5.0, 0.0]];
        let obs = [[0.0, 0.0, 1.0, 0.0]];
        let ll = log_likelihood(&grid, s, &poses, &obs, -50.0);
        assert!((ll[0] - 1.8f64.ln()).abs() < 1e-12);
        assert!(ll[1].abs() < 1e-12);
        assert!((ll[2] - 0.2f64.ln()).abs() < 1e-12);
    }

    #[test]
    fn mixture_one_cell_by_hand() {
        // Cell 0: one mode east, kappa 2, speed 1, b = 2; cell 1 watched but empty; cell 2
        // never watched.
        let kappa: f64 = 2.0;
        let mut modes = vec![0.0; 3 * MODE_WIDTH];
        modes[..MODE_WIDTH].copy_from_slice(&[1.0, 0.0, kappa, -0.3 - kappa, 1.0, 2.0]);
        let n_modes = [1, 0, 0];
        let presence = [0.9 * 2.0, 0.9 * 0.1, -1.0];
        let grid = mixture_row(1, &modes, &n_modes, &presence);
        let obs = [[0.0, 0.0, 1.5, 0.0]];
        let c = [0.7];
        let poses = [
            [0.5, 0.5, PI / 2.0],
            [1.5, 0.5, 0.0],
            [2.5, 0.5, 0.0],
            [9.0, 0.5, 0.0],
        ];
        let ll = mixture_log_likelihood(&grid, &poses, &obs, &c);
        // direction pi/2 from the mode: cos = 0; speed 0.5 off
        let ratio = (-0.3 - kappa + 0.0 - 2.0 * 0.25 + 0.7f64).exp();
        assert!((ll[0] - (1.8 * ratio + 0.1).ln()).abs() < 1e-12);
        assert!((ll[1] - (0.09f64 + 0.1).ln()).abs() < 1e-12);
        assert_eq!(ll[2], 0.0);
        assert_eq!(ll[3], 0.0);
    }

    #[test]
    fn many_tiny_factors_do_not_underflow() {
        // floor 0: every movement off the grid scores the clamp exp(-50); 40 of them
        // multiplied would be 1e-869, below the smallest f64
        let (angles, scale) = ([0.0], [1.0 / PI]);
        let grid = one_cell([0.0, 0.0], 1.0, &angles, &scale);
        let s = FlowScore {
            floor: 0.0,
            empty: 0.0,
        };
        let obs = [[100.0, 0.0, 1.0, 0.0]; 40];
        let ll = log_likelihood(&grid, s, &[[0.5, 0.5, 0.0]], &obs, -50.0);
        assert!((ll[0] + 2000.0).abs() < 1e-9, "{}", ll[0]);
    }

    #[test]
    fn a_heading_many_turns_round_scores_as_its_wrapped_angle() {
        let (angles, scale) = ([0.0], [1.0 / PI]);
        let grid = one_cell([-10.0, -10.0], 20.0, &angles, &scale);
        let s = FlowScore {
            floor: 0.2,
            empty: 0.0,
        };
        let obs = [[0.0, 0.0, 1.0, 0.3]];
        let poses = [
            [0.0, 0.0, 0.5],
            [0.0, 0.0, 0.5 + 4.0 * PI],
            [0.0, 0.0, 0.5 - 6.0 * PI],
        ];
        let ll = log_likelihood(&grid, s, &poses, &obs, -50.0);
        assert!(
            (ll[1] - ll[0]).abs() < 1e-9 && (ll[2] - ll[0]).abs() < 1e-9,
            "{ll:?}"
        );
    }

    #[test]
    fn mixture_factors_beyond_f64_stay_finite() {
        // a flat mode (kappa 0, b 0), so each movement's exponent is its -log p_ref: 800
        // overflows exp on its own; 20 movements of 100 or 690 overflow a product
        let modes = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let (n_modes, presence) = ([1], [0.9]);
        let grid = mixture_row(1, &modes, &n_modes, &presence);
        let poses = [[0.5, 0.5, 0.0]];
        let huge = mixture_log_likelihood(&grid, &poses, &[[0.0, 0.0, 1.0, 0.0]], &[800.0]);
        assert!((huge[0] - (0.9f64.ln() + 800.0)).abs() < 1e-9, "{huge:?}");
        let obs = [[0.0, 0.0, 1.0, 0.0]; 20];
        for c in [100.0, 690.0] {
            // factors of e^100 overflow a product of 20; of e^690, finite, a product of two
            let many = mixture_log_likelihood(&grid, &poses, &obs, &[c; 20]);
            let one = 0.9f64.ln() + c;
            assert!((many[0] - 20.0 * one).abs() < 1e-9 * c, "{c}: {many:?}");
        }
    }

    #[test]
    fn groups_link_transitively() {
        let obs = [
            [0.0, 0.0, 1.0, 0.0],
            [0.9, 0.0, 1.0, 0.0],
            [1.8, 0.0, 1.0, 0.0], // linked to the first through the second
            [0.0, 0.0, 1.0, PI],  // same place, other way
        ];
        assert_eq!(group_count(&obs, 1.0, 0.3), 2);
        assert_eq!(group_count(&obs, 0.0, 0.3), 4);
        assert_eq!(group_count(&[], 1.0, 0.3), 0);
    }
}
