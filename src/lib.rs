//! `crowdmap._core`: the compiled hot loops of crowdmap. The Python layer validates its
//! inputs before calling here; the checks below guard only what would otherwise panic.

use numpy::ndarray::{Array2, Array3, Array4};
use numpy::{IntoPyArray, PyArray2, PyArray3, PyArray4, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pub mod kmeans;

use kmeans::{cluster_cells, KMeansParams};

type ClusterOutput<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray4<f64>>,
    Bound<'py, PyArray3<i64>>,
    Bound<'py, PyArray3<f64>>,
);

/// Cluster many cells' 2-D points with K-means for every K in 1..=max_k.
///
/// See `python/crowdmap/_core.pyi` for the full contract.
#[pyfunction]
#[pyo3(signature = (points, offsets, seeds, max_k, n_init=3, max_iter=100))]
fn kmeans_cells<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    offsets: PyReadonlyArray1<'py, i64>,
    seeds: PyReadonlyArray1<'py, u64>,
    max_k: usize,
    n_init: usize,
    max_iter: usize,
) -> PyResult<ClusterOutput<'py>> {
    let pts = points.as_array();
    if pts.ncols() != 2 {
        return Err(PyValueError::new_err(format!(
            "points: expected shape (N, 2), got (N, {})",
            pts.ncols()
        )));
    }
    if max_k == 0 || n_init == 0 || max_iter == 0 {
        return Err(PyValueError::new_err(
            "max_k, n_init and max_iter must be at least 1",
        ));
    }
    let seeds: Vec<u64> = seeds.as_array().to_vec();
    let offs = offsets.as_array();
    if offs.len() != seeds.len() + 1 {
        return Err(PyValueError::new_err(format!(
            "offsets: expected {} entries (one more than seeds), got {}",
            seeds.len() + 1,
            offs.len()
        )));
    }
    let mut offsets_usize = Vec::with_capacity(offs.len());
    let mut prev = 0i64;
    for (i, &o) in offs.iter().enumerate() {
        let bad_first = i == 0 && o != 0;
        if bad_first || o < prev || o as usize > pts.nrows() {
            return Err(PyValueError::new_err(format!(
                "offsets: must start at 0, never decrease and end at len(points) = {}; \
                 entry {i} is {o}",
                pts.nrows()
            )));
        }
        prev = o;
        offsets_usize.push(o as usize);
    }
    if offsets_usize.last().copied() != Some(pts.nrows()) {
        return Err(PyValueError::new_err(format!(
            "offsets: last entry must equal len(points) = {}",
            pts.nrows()
        )));
    }
    let flat: Vec<[f64; 2]> = match pts.as_slice() {
        Some(s) => s.chunks_exact(2).map(|r| [r[0], r[1]]).collect(),
        None => pts.rows().into_iter().map(|r| [r[0], r[1]]).collect(),
    };
    let params = KMeansParams {
        max_k,
        n_init,
        max_iter,
    };
    // The clustering touches only Rust-owned copies, so the GIL can be released.
    let cells = py.detach(|| cluster_cells(&flat, &offsets_usize, &seeds, params));

    let n_cells = cells.len();
    let mut wss = Array2::<f64>::from_elem((n_cells, max_k), f64::NAN);
    let mut centers = Array4::<f64>::from_elem((n_cells, max_k, max_k, 2), f64::NAN);
    let mut counts = Array3::<i64>::zeros((n_cells, max_k, max_k));
    let mut norms = Array3::<f64>::from_elem((n_cells, max_k, max_k), f64::NAN);
    for (c, cell) in cells.iter().enumerate() {
        for k in 0..max_k {
            wss[[c, k]] = cell.wss[k];
            for j in 0..max_k {
                let at = k * max_k + j;
                centers[[c, k, j, 0]] = cell.centers[at][0];
                centers[[c, k, j, 1]] = cell.centers[at][1];
                counts[[c, k, j]] = cell.counts[at];
                norms[[c, k, j]] = cell.mean_norm[at];
            }
        }
    }
    Ok((
        wss.into_pyarray(py),
        centers.into_pyarray(py),
        counts.into_pyarray(py),
        norms.into_pyarray(py),
    ))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(kmeans_cells, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
