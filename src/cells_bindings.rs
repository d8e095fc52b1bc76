//! Python binding of the mapper's per-cell store (`CellStore`, see `src/cells.rs`).
//! See `python/crowdmap/_core.pyi` for the contract.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::cells::{self, Chunk, KeyKind};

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

/// Per-cell bounded samples of a crowd-flow mapper (see `src/cells.rs`).
#[pyclass(module = "crowdmap._core")]
pub struct CellStore {
    inner: cells::CellStore,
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
