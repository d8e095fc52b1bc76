//! Python binding of the mapper's per-cell store (`CellStore`, see `src/cells.rs`).
//! See `python/crowdmap/_core.pyi` for the contract.

use numpy::ndarray::{s, Array2};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyReadwriteArray3,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use rayon::prelude::*;

use crate::cells::{self, Chunk, KeyKind};
use crate::kmeans::{cluster_cell_with, KMeansParams, Scratch};
use crate::modes::{cell_modes, kappa_from_resultant, CellModes, Clustering, ModeOptions};

type DirtyOut<'py> = (
    Bound<'py, PyArray2<i64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<u64>>,
    Bound<'py, PyArray1<f64>>,
);

/// (N, 2) pairs of (row, col) as an int64 array.
fn key_array(keys: impl ExactSizeIterator<Item = (i64, i64)>) -> Array2<i64> {
    let mut out = Array2::<i64>::zeros((keys.len(), 2));
    for (i, (r, c)) in keys.enumerate() {
        out[[i, 0]] = r;
        out[[i, 1]] = c;
    }
    out
}

/// A 1-D array's elements: borrowed when contiguous, else copied.
fn slice_of<'a, T: numpy::Element + Copy>(
    a: &'a PyReadonlyArray1<'_, T>,
) -> std::borrow::Cow<'a, [T]> {
    match a.as_slice() {
        Ok(s) => std::borrow::Cow::Borrowed(s),
        Err(_) => std::borrow::Cow::Owned(a.as_array().iter().copied().collect()),
    }
}

/// SplitMix64 finaliser (as `crowdmap.mapper._splitmix64`, wrapping arithmetic).
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A cell's generator seed from the mapper's seed and its key (as
/// `crowdmap.mapper._cell_seeds`; keys are reinterpreted as u64, as numpy's astype does).
fn cell_seed(seed: u64, (row, col): (i64, i64)) -> u64 {
    splitmix64(splitmix64(row as u64 ^ splitmix64(seed)) ^ col as u64)
}

/// `crowdmap.grid.cell_indices` of one coordinate: floor((v - origin) / resolution +
/// 1e-9) cast as numpy casts a float to int64 (a value outside its range, which no
/// grid reaches, becomes its minimum).
fn cell_index(v: f64, origin: f64, resolution: f64) -> i64 {
    const BOUNDARY_EPS: f64 = 1e-9; // crowdmap.grid._BOUNDARY_EPS
    let f = (v - origin) / resolution + BOUNDARY_EPS;
    if !(i64::MIN as f64..-(i64::MIN as f64)).contains(&f) {
        return i64::MIN;
    }
    // floor without libm's (x86_64's baseline has no rounding instruction): truncated
    // toward zero, one less where that rounded a negative value up
    let t = f as i64;
    if (t as f64) > f {
        t - 1
    } else {
        t
    }
}

/// The columns of a chunk of movements, owned.
struct OwnedChunk {
    rows: Vec<i64>,
    cols: Vec<i64>,
    priority: Vec<u64>,
    velocity: Vec<[f64; 2]>,
    time: Vec<f64>,
    slow: Vec<bool>,
}

impl OwnedChunk {
    fn with_capacity(n: usize) -> Self {
        OwnedChunk {
            rows: Vec::with_capacity(n),
            cols: Vec::with_capacity(n),
            priority: Vec::with_capacity(n),
            velocity: Vec::with_capacity(n),
            time: Vec::with_capacity(n),
            slow: Vec::with_capacity(n),
        }
    }

    fn as_chunk(&self) -> Chunk<'_> {
        Chunk {
            rows: &self.rows,
            cols: &self.cols,
            priority: &self.priority,
            key: None,
            velocity: &self.velocity,
            time: &self.time,
            slow: &self.slow,
        }
    }
}

/// Longest `CellStore::points` kept between calls (1 MiB).
const KEEP_POINTS: usize = 1 << 16;

/// Per-cell bounded samples of a crowd-flow mapper (see `src/cells.rs`).
#[pyclass(module = "crowdmap._core")]
pub struct CellStore {
    inner: cells::CellStore,
    /// `recluster`'s copy of the dirty cells' samples, kept from call to call while at
    /// most `KEEP_POINTS` long (a new one would be fresh pages for the kernel to zero at
    /// every small update).
    points: Vec<[f64; 2]>,
}

#[pymethods]
impl CellStore {
    #[new]
    #[pyo3(signature = (cap, float_keys))]
    fn new(cap: usize, float_keys: bool) -> PyResult<Self> {
        if cap == 0 {
            return Err(PyValueError::new_err(
                "cap: expected at least 1 sample per cell",
            ));
        }
        let kind = if float_keys {
            KeyKind::Float
        } else {
            KeyKind::Priority
        };
        Ok(CellStore {
            inner: cells::CellStore::new(cap, kind),
            points: Vec::new(),
        })
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// Add a chunk of N movements (see `_core.pyi`).
    #[pyo3(signature = (rows, cols, priority, velocity, time, slow, key=None))]
    #[allow(clippy::too_many_arguments)] // one array per movement attribute
    fn ingest(
        &mut self,
        rows: PyReadonlyArray1<'_, i64>,
        cols: PyReadonlyArray1<'_, i64>,
        priority: PyReadonlyArray1<'_, u64>,
        velocity: PyReadonlyArray2<'_, f64>,
        time: PyReadonlyArray1<'_, f64>,
        slow: PyReadonlyArray1<'_, bool>,
        key: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<()> {
        let n = rows.len()?;
        let v = velocity.as_array();
        let float_keys = self.inner.key_kind() == KeyKind::Float;
        let key_len = key.as_ref().map(|k| k.len()).transpose()?;
        if cols.len()? != n
            || priority.len()? != n
            || v.dim() != (n, 2)
            || time.len()? != n
            || slow.len()? != n
            || key_len.is_some_and(|k| k != n)
            || key_len.is_some() != float_keys
        {
            return Err(PyValueError::new_err(
                "rows, cols, priority, velocity, time, slow, key: expected shapes (N,), (N,), \
                 (N,), (N, 2), (N,), (N,) and (N,) given exactly when the store has float keys",
            ));
        }
        let velocity: Vec<[f64; 2]> = v.rows().into_iter().map(|r| [r[0], r[1]]).collect();
        let (rows, cols, priority) = (slice_of(&rows), slice_of(&cols), slice_of(&priority));
        let (time, slow) = (slice_of(&time), slice_of(&slow));
        let key = key.as_ref().map(slice_of);
        let chunk = Chunk {
            rows: &rows,
            cols: &cols,
            priority: &priority,
            key: key.as_deref(),
            velocity: &velocity,
            time: &time,
            slow: &slow,
        };
        // Run with the GIL held, so no Python code can change the borrowed arrays meanwhile.
        self.inner.ingest(&chunk);
        Ok(())
    }

    /// Feed N observations [x, y, l, theta] with everything `CrowdMapper.partial_fit` does
    /// to them in numpy, in one pass (see `_core.pyi`). Returns None, having fed nothing,
    /// if an observation is not finite or has l < 0; else (slow, outside) counts.
    #[pyo3(signature = (
        observations, dt, min_speed, seed, first_index, origin, resolution, extent=None,
        time=None,
    ))]
    #[allow(clippy::too_many_arguments)] // the mapper's settings, one by one
    fn feed(
        &mut self,
        observations: PyReadonlyArray2<'_, f64>,
        dt: f64,
        min_speed: f64,
        seed: u64,
        first_index: u64,
        origin: (f64, f64),
        resolution: f64,
        extent: Option<(i64, i64, f64, f64, f64, f64)>,
        time: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<Option<(usize, usize)>> {
        if self.inner.key_kind() != KeyKind::Priority {
            return Err(PyValueError::new_err(
                "feed: a store with float keys is fed its keys with ingest",
            ));
        }
        let obs = observations.as_array();
        let n = obs.nrows();
        if obs.ncols() != 4
            || n > u32::MAX as usize
            || time.as_ref().is_some_and(|t| t.len().ok() != Some(n))
        {
            return Err(PyValueError::new_err(
                "observations, time: expected shapes (N, 4) and (N,), N < 2^32",
            ));
        }
        let flat: std::borrow::Cow<'_, [f64]> = match obs.as_slice() {
            Some(flat) => flat.into(),
            None => obs.iter().copied().collect::<Vec<f64>>().into(),
        };
        let rows_of: &[[f64; 4]] = flat.as_chunks().0;
        if rows_of
            .iter()
            .any(|o| !o.iter().all(|v| v.is_finite()) || o[2] < 0.0)
        {
            return Ok(None);
        }
        let time = time.as_ref().map(slice_of);
        let salt = splitmix64(seed);
        let mut chunk = OwnedChunk::with_capacity(n);
        let (mut slow_count, mut outside) = (0, 0);
        for (i, &[x, y, l, theta]) in rows_of.iter().enumerate() {
            let speed = l / dt;
            let slow = speed < min_speed;
            slow_count += slow as usize;
            let (row, col) = (
                cell_index(y, origin.1, resolution),
                cell_index(x, origin.0, resolution),
            );
            if let Some((n_rows, n_cols, x_min, y_min, x_max, y_max)) = extent {
                let on_grid = (0..n_rows).contains(&row) && (0..n_cols).contains(&col);
                let within = x >= x_min && x < x_max && y >= y_min && y < y_max;
                if !(on_grid && within) {
                    outside += 1;
                    continue;
                }
            }
            chunk.rows.push(row);
            chunk.cols.push(col);
            let index = first_index.wrapping_add(i as u64);
            chunk.priority.push(splitmix64(index ^ salt));
            chunk
                .velocity
                .push([speed * theta.cos(), speed * theta.sin()]);
            chunk.time.push(time.as_ref().map_or(f64::NAN, |t| t[i]));
            chunk.slow.push(slow);
        }
        // Run with the GIL held, so no Python code can change the borrowed arrays meanwhile.
        self.inner.ingest(&chunk.as_chunk());
        Ok(Some((slow_count, outside)))
    }

    /// Mark every cell dirty.
    fn mark_all_dirty(&mut self) {
        self.inner.mark_all_dirty();
    }

    /// The dirty cells and their samples; clears their dirty flags (see `_core.pyi`).
    fn take_dirty<'py>(&mut self, py: Python<'py>) -> DirtyOut<'py> {
        let n = self.inner.dirty_samples();
        let mut velocity = Vec::with_capacity(2 * n);
        let mut priority = Vec::with_capacity(n);
        let mut time = Vec::with_capacity(n);
        let dirty = self.inner.take_dirty(|s| {
            velocity.extend_from_slice(&s.velocity);
            priority.push(s.priority);
            time.push(s.time);
        });
        let velocity = Array2::from_shape_vec((n, 2), velocity).expect("2 values per sample");
        let offsets: Vec<i64> = dirty.offsets.iter().map(|&o| o as i64).collect();
        (
            key_array(dirty.cells.into_iter()).into_pyarray(py),
            offsets.into_pyarray(py),
            velocity.into_pyarray(py),
            priority.into_pyarray(py),
            time.into_pyarray(py),
        )
    }

    /// Re-cluster the dirty cells and write their modes into the map's layers, in one pass
    /// (see `_core.pyi`): `take_dirty`, `kmeans_cells`, `cell_modes` and the von Mises
    /// concentrations without handing the samples to Python.
    #[pyo3(signature = (
        angle, speed, weight, count, kappa, speed_std, row0, col0, seed, n_init, max_iter,
        selection, wss_threshold, min_wss_drop, min_observations, median, eight,
        default_speed_std, min_speed_std, default_kappa,
    ))]
    #[allow(clippy::too_many_arguments)] // the layers, then the mapper's settings
    fn recluster(
        &mut self,
        mut angle: PyReadwriteArray3<'_, f64>,
        mut speed: PyReadwriteArray3<'_, f64>,
        mut weight: PyReadwriteArray3<'_, f64>,
        mut count: PyReadwriteArray3<'_, i64>,
        mut kappa: PyReadwriteArray3<'_, f64>,
        mut speed_std: PyReadwriteArray3<'_, f64>,
        row0: i64,
        col0: i64,
        seed: u64,
        n_init: usize,
        max_iter: usize,
        selection: Option<&str>,
        wss_threshold: f64,
        min_wss_drop: f64,
        min_observations: usize,
        median: bool,
        eight: bool,
        default_speed_std: f64,
        min_speed_std: f64,
        default_kappa: f64,
    ) -> PyResult<usize> {
        let elbow = crate::elbow_params(selection, wss_threshold, min_wss_drop)?;
        let shape = angle.dims();
        let (rows, cols, max_k) = (shape[0], shape[1], shape[2]);
        let same = [
            speed.dims(),
            weight.dims(),
            count.dims(),
            kappa.dims(),
            speed_std.dims(),
        ]
        .iter()
        .all(|d| *d == shape);
        if !same || max_k == 0 || n_init == 0 || max_iter == 0 {
            return Err(PyValueError::new_err(
                "angle, speed, weight, count, kappa, speed_std: expected one shape \
                 (rows, cols, K >= 1); n_init and max_iter at least 1",
            ));
        }
        // every dirty cell must lie on the layers before anything is taken from the store
        let outside = self.inner.dirty_keys().find(|&(r, c)| {
            let (i, j) = (r - row0, c - col0);
            i < 0 || j < 0 || i >= rows as i64 || j >= cols as i64
        });
        if let Some((r, c)) = outside {
            return Err(PyValueError::new_err(format!(
                "cell ({r}, {c}) lies outside the layers' {rows} x {cols} cells from \
                 ({row0}, {col0})"
            )));
        }
        let mut points = std::mem::take(&mut self.points);
        points.clear();
        points.reserve(self.inner.dirty_samples());
        let dirty = self.inner.take_dirty(|s| points.push(s.velocity));
        let params = KMeansParams {
            max_k,
            n_init,
            max_iter,
        };
        let options = ModeOptions {
            median,
            eight,
            default_speed_std,
            min_speed_std,
        };
        let offsets = &dirty.offsets;
        // The GIL stays held: the store is borrowed mutably for the whole call, and
        // another Python thread touching the mapper meanwhile should wait, not fail
        let modes: Vec<Option<CellModes>> = (0..dirty.cells.len())
            .into_par_iter()
            .map_init(Scratch::default, |scratch, c| {
                let own = &points[offsets[c]..offsets[c + 1]];
                if own.len() < min_observations.max(1) {
                    return None;
                }
                let cell_seed = cell_seed(seed, dirty.cells[c]);
                let cl = cluster_cell_with(own, params, elbow, cell_seed, scratch);
                let at = (cl.k - 1) * max_k..cl.k * max_k;
                let chosen = Clustering {
                    centers: &cl.centers[at.clone()],
                    counts: &cl.counts[at.clone()],
                    mean_speed: &cl.mean_norm[at],
                };
                Some(cell_modes(own, &chosen, max_k, options))
            })
            .collect();
        let (mut angle, mut speed, mut weight) = (
            angle.as_array_mut(),
            speed.as_array_mut(),
            weight.as_array_mut(),
        );
        let (mut count, mut kappa, mut speed_std) = (
            count.as_array_mut(),
            kappa.as_array_mut(),
            speed_std.as_array_mut(),
        );
        for (&(r, c), m) in dirty.cells.iter().zip(&modes) {
            let (i, j) = ((r - row0) as usize, (c - col0) as usize);
            let Some(m) = m else {
                angle.slice_mut(s![i, j, ..]).fill(f64::NAN);
                speed.slice_mut(s![i, j, ..]).fill(f64::NAN);
                weight.slice_mut(s![i, j, ..]).fill(f64::NAN);
                count.slice_mut(s![i, j, ..]).fill(0);
                kappa.slice_mut(s![i, j, ..]).fill(f64::NAN);
                speed_std.slice_mut(s![i, j, ..]).fill(f64::NAN);
                continue;
            };
            for k in 0..max_k {
                angle[[i, j, k]] = m.angle[k];
                speed[[i, j, k]] = m.speed[k];
                weight[[i, j, k]] = m.weight[k];
                count[[i, j, k]] = m.count[k];
                speed_std[[i, j, k]] = m.speed_std[k];
                kappa[[i, j, k]] = if k >= m.n {
                    f64::NAN
                } else if m.members[k] >= 2 {
                    // one member's resultant is 1 whatever the spread: no estimate
                    kappa_from_resultant(m.resultant[k], m.members[k] as f64)
                } else {
                    default_kappa
                };
            }
        }
        if points.capacity() <= KEEP_POINTS {
            self.points = points;
        }
        Ok(modes.iter().filter(|m| m.is_some()).count())
    }

    /// (row, col) and count of the cells whose count changed since the last call.
    #[allow(clippy::type_complexity)] // (keys, counts)
    fn take_counts<'py>(
        &mut self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray2<i64>>, Bound<'py, PyArray1<i64>>) {
        let changed = self.inner.take_counts();
        let counts: Vec<i64> = changed.iter().map(|&(_, n)| n as i64).collect();
        (
            key_array(changed.into_iter().map(|(k, _)| k)).into_pyarray(py),
            counts.into_pyarray(py),
        )
    }

    /// (row_min, col_min, row_max, col_max) of the cells fed, or None while empty.
    #[getter]
    fn bounds(&self) -> Option<(i64, i64, i64, i64)> {
        self.inner.bounds()
    }
}

#[cfg(test)]
mod tests {
    use super::cell_index;

    #[test]
    fn cell_index_is_numpy_floor_then_cast() {
        let values = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            -1.5,
            2.999_999_999_9,
            -1e-12,
            1e15 + 0.5,
            -4.5e15,
            9.3e18,
            -9.3e18,
            1e300,
            -1e300,
        ];
        for v in values {
            for (origin, resolution) in [(0.0, 1.0), (-0.25, 0.5), (3.0, 0.7)] {
                let f = ((v - origin) / resolution + 1e-9f64).floor();
                let numpy = if (i64::MIN as f64..-(i64::MIN as f64)).contains(&f) {
                    f as i64
                } else {
                    i64::MIN
                };
                assert_eq!(cell_index(v, origin, resolution), numpy, "{v}");
            }
        }
    }
}
