//! The lidar likelihood-field log-likelihood of one scan for many particle poses.
//!
//! Implements `crowdmap.localization.lidar_model.LikelihoodFieldModel.log_likelihood` (the
//! Python docstring defines the model): beam end = pose + r (cos, sin)(theta + a), cell
//! lookup as `crowdmap.grid.cell_indices`, and numpy's pairwise sum over beams. The beam
//! direction comes from the angle-sum identity with one sin_cos per particle and per beam
//! instead of per particle-beam (libm's sin and cos per particle-beam were half the time:
//! 100,000 particles x 60 beams took 118 ms on 2 threads with them, 63 ms without); it
//! differs from cos(theta + a) by an ulp or so, so a beam end within about 1e-15 m of a
//! cell edge may fall in the neighbouring cell.

/// A per-cell log p table, row-major `rows x cols`, and log p off the grid.
pub struct Field<'a> {
    pub origin: [f64; 2],
    pub resolution: f64,
    pub rows: usize,
    pub cols: usize,
    pub log_p: &'a [f64],
    pub log_p_off: f64,
}

/// numpy's float64 sum of a contiguous run (its `pairwise_sum` for up to 128 values:
/// eight interleaved partial sums combined as a tree, then the tail in order).
fn numpy_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        return a.iter().fold(0.0, |s, &v| s + v);
    }
    if n > 128 {
        // numpy halves longer runs (at a multiple of 8) and adds the halves
        let half = (n / 2) - (n / 2) % 8;
        return numpy_sum(&a[..half]) + numpy_sum(&a[half..]);
    }
    let mut r = [0.0f64; 8];
    r.copy_from_slice(&a[..8]);
    let blocks = n - n % 8;
    for chunk in a[8..blocks].chunks_exact(8) {
        for (acc, &v) in r.iter_mut().zip(chunk) {
            *acc += v;
        }
    }
    let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for &v in &a[blocks..] {
        res += v;
    }
    res
}

/// Log-likelihood per pose (P x [x, y, theta]) of beams with ranges `ranges` at robot-frame
/// angles `angles` (the used beams only).
pub fn log_likelihood(
    field: &Field,
    poses: &[[f64; 3]],
    ranges: &[f64],
    angles: &[f64],
) -> Vec<f64> {
    let beams: Vec<(f64, f64, f64)> = ranges
        .iter()
        .zip(angles)
        .map(|(&r, &a)| {
            let (sin, cos) = a.sin_cos();
            (r, cos, sin)
        })
        .collect();
    let one = |p: &[f64; 3]| -> f64 {
        let (sin, cos) = p[2].sin_cos();
        let mut terms = Vec::with_capacity(beams.len());
        for &(r, cos_a, sin_a) in &beams {
            let x = p[0] + r * (cos * cos_a - sin * sin_a);
            let y = p[1] + r * (sin * cos_a + cos * sin_a);
            let fx = (x - field.origin[0]) / field.resolution + 1e-9;
            let fy = (y - field.origin[1]) / field.resolution + 1e-9;
            // floor(f) is in [0, n) exactly when f is, and for f >= 0 the cast below is
            // floor, without the libm call floor() is on baseline x86-64 (63 -> 45 ms)
            let inside = fx >= 0.0 && fy >= 0.0 && fx < field.cols as f64 && fy < field.rows as f64;
            terms.push(if inside {
                field.log_p[fy as usize * field.cols + fx as usize]
            } else {
                field.log_p_off
            });
        }
        numpy_sum(&terms)
    };
    crate::par::map_items(poses, ranges.len(), one)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn beams_ending_on_the_wall_score_its_cell() {
        // 1 x 3 cells of 1 m: log p = -1, -2, -3; off the grid -9
        let log_p = [-1.0, -2.0, -3.0];
        let field = Field {
            origin: [0.0, 0.0],
            resolution: 1.0,
            rows: 1,
            cols: 3,
            log_p: &log_p,
            log_p_off: -9.0,
        };
        let poses = [[0.5, 0.5, 0.0], [0.5, 0.5, std::f64::consts::PI]];
        let ll = log_likelihood(&field, &poses, &[2.0, 1.0], &[0.0, 0.0]);
        assert_eq!(ll, vec![-3.0 + -2.0, -9.0 + -9.0]);
    }

    #[test]
    fn sum_matches_pairwise_blocks() {
        let a: Vec<f64> = (0..61).map(|i| 0.1 * i as f64).collect();
        let plain: f64 = a.iter().sum();
        assert!((numpy_sum(&a) - plain).abs() < 1e-9);
    }
}
