//! The flow-matching log-likelihood of crowd observations for many particle poses.
//!
//! Mirrors `crowdmap.localization.flow_model.FlowMatchingModel.log_likelihood` (the Python
//! docstring defines the model); this loop over particles x observations x modes is what
//! numpy could only express with (P, M, K) temporaries.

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

/// `a` (within one turn of (-pi, pi]) wrapped to (-pi, pi], without a division.
fn wrap(a: f64) -> f64 {
    if a > PI {
        a - 2.0 * PI
    } else if a <= -PI {
        a + 2.0 * PI
    } else {
        a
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
        // Multiply likelihoods and take one logarithm per 16 observations (ln is the
        // costliest step); clamping each factor at exp(log_tiny) keeps the product
        // above 1e-22^16, far from underflow, and equals clamping each log.
        let (mut log_sum, mut product) = (0.0, 1.0);
        for (i, o) in obs.iter().enumerate() {
            let x = p[0] + cos * o[0] - sin * o[1];
            let y = p[1] + sin * o[0] + cos * o[1];
            let like = s.floor + (1.0 - s.floor) * score(grid, s, x, y, o[3] + p[2]);
            product *= like.max(tiny);
            if i % 16 == 15 {
                log_sum += product.ln();
                product = 1.0;
            }
        }
        log_sum + product.ln()
    };
    crate::par::map_items(poses, obs.len(), one)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_east_cell_scores_by_hand() {
        let angles = [0.0, f64::NAN];
        let scale = [1.0 / (PI * 0.5)];
        let grid = FlowGrid {
            origin: [0.0, 0.0],
            resolution: 1.0,
            rows: 1,
            cols: 1,
            k: 2,
            angles: &angles,
            scale: &scale,
        };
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
}
