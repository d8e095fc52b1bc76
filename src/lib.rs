//! `crowdmap._core`: the compiled hot loops of crowdmap. The Python layer validates its
//! inputs before calling here; the checks below guard only what would otherwise panic.

use numpy::ndarray::{Array2, Array3, Array4};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArray4, PyReadonlyArray1, PyReadonlyArray2,
    PyReadonlyArray3, PyReadonlyArray4,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pub mod astar;
pub mod cells;
mod cells_bindings;
pub mod dstar;
pub mod elbow;
pub mod flow;
pub mod grid8;
pub mod kmeans;
pub mod lidar;
pub mod modes;
mod par;
mod planning_bindings;

use elbow::{choose_k, ElbowParams, Selection};
use kmeans::{cluster_cells, KMeansParams};

type ClusterOutput<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray4<f64>>,
    Bound<'py, PyArray3<i64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray1<i64>>,
);

pub(crate) fn elbow_params(
    selection: Option<&str>,
    wss_threshold: f64,
    min_wss_drop: f64,
) -> PyResult<ElbowParams> {
    let selection = Selection::parse(selection).ok_or_else(|| {
        PyValueError::new_err(format!(
            "selection: expected None, 'mean', 'paper' or 'bic', got {selection:?}"
        ))
    })?;
    if !(wss_threshold.is_finite() && wss_threshold > 0.0) {
        return Err(PyValueError::new_err(format!(
            "wss_threshold: expected a positive number, got {wss_threshold}"
        )));
    }
    if !(0.0..1.0).contains(&min_wss_drop) {
        return Err(PyValueError::new_err(format!(
            "min_wss_drop: expected a fraction in [0, 1), got {min_wss_drop}"
        )));
    }
    Ok(ElbowParams {
        selection,
        wss_threshold,
        min_wss_drop,
    })
}

/// Cluster many cells' 2-D points with K-means for K = 1, 2, ... and choose K per cell.
///
/// See `python/crowdmap/_core.pyi` for the full contract.
#[pyfunction]
#[pyo3(signature = (
    points, offsets, seeds, max_k, n_init=3, max_iter=100,
    selection=None, wss_threshold=0.5, min_wss_drop=0.3,
))]
#[allow(clippy::too_many_arguments)] // mirrors the Python keyword arguments one to one
fn kmeans_cells<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    offsets: PyReadonlyArray1<'py, i64>,
    seeds: PyReadonlyArray1<'py, u64>,
    max_k: usize,
    n_init: usize,
    max_iter: usize,
    selection: Option<&str>,
    wss_threshold: f64,
    min_wss_drop: f64,
) -> PyResult<ClusterOutput<'py>> {
    let elbow = elbow_params(selection, wss_threshold, min_wss_drop)?;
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
    let cells = py.detach(|| cluster_cells(&flat, &offsets_usize, &seeds, params, elbow));

    let n_cells = cells.len();
    let mut wss = Array2::<f64>::from_elem((n_cells, max_k), f64::NAN);
    let mut centers = Array4::<f64>::from_elem((n_cells, max_k, max_k, 2), f64::NAN);
    let mut counts = Array3::<i64>::zeros((n_cells, max_k, max_k));
    let mut norms = Array3::<f64>::from_elem((n_cells, max_k, max_k), f64::NAN);
    let chosen: Vec<i64> = cells.iter().map(|cell| cell.k as i64).collect();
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
        chosen.into_pyarray(py),
    ))
}

type ModesOutput<'py> = (
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<i64>>,
    Bound<'py, PyArray2<i64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
);

/// Each cell's modes from its chosen clustering (see `_core.pyi` and `src/modes.rs`).
#[pyfunction]
#[pyo3(signature = (
    points, offsets, centers, counts, mean_speed, median=false, eight=false,
    default_speed_std=0.3, min_speed_std=0.05,
))]
#[allow(clippy::too_many_arguments)] // mirrors the Python keyword arguments one to one
fn cell_modes<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    offsets: PyReadonlyArray1<'py, i64>,
    centers: PyReadonlyArray3<'py, f64>,
    counts: PyReadonlyArray2<'py, i64>,
    mean_speed: PyReadonlyArray2<'py, f64>,
    median: bool,
    eight: bool,
    default_speed_std: f64,
    min_speed_std: f64,
) -> PyResult<ModesOutput<'py>> {
    let (p, o, c) = (points.as_array(), offsets.as_array(), centers.as_array());
    let (n_count, s) = (counts.as_array(), mean_speed.as_array());
    let (cells, k, two) = c.dim();
    let bad_offsets = o.len() != cells + 1
        || o.first() != Some(&0)
        || o.last().is_none_or(|&last| last as usize != p.nrows())
        || o.windows(2).into_iter().any(|w| w[1] < w[0]);
    let empty_cell =
        (0..cells).any(|cell| o[cell + 1] == o[cell] || n_count.row(cell).iter().all(|&m| m <= 0));
    if p.ncols() != 2
        || two != 2
        || k == 0
        || bad_offsets
        || n_count.dim() != (cells, k)
        || s.dim() != (cells, k)
        || empty_cell
    {
        return Err(PyValueError::new_err(
            "points, offsets, centers, counts, mean_speed: expected (N, 2), (C + 1,) from 0 \
             to N, increasing, (C, K, 2), (C, K) with a positive count per cell, and (C, K)",
        ));
    }
    let pts = rows_of::<2>(&p);
    let flat_centers: Vec<[f64; 2]> = contiguous(&c)
        .chunks_exact(2)
        .map(|xy| [xy[0], xy[1]])
        .collect();
    let flat_counts: Vec<i64> = n_count.iter().copied().collect();
    let flat_speed = contiguous(&s);
    let clusterings: Vec<modes::Clustering<'_>> = (0..cells)
        .map(|cell| modes::Clustering {
            centers: &flat_centers[cell * k..(cell + 1) * k],
            counts: &flat_counts[cell * k..(cell + 1) * k],
            mean_speed: &flat_speed[cell * k..(cell + 1) * k],
        })
        .collect();
    let offsets: Vec<usize> = o.iter().map(|&v| v as usize).collect();
    let options = modes::ModeOptions {
        median,
        eight,
        default_speed_std,
        min_speed_std,
    };
    let out = modes::cells_modes(&pts, &offsets, &clusterings, k, options);
    let floats = |f: fn(&modes::CellModes) -> &Vec<f64>| {
        let flat: Vec<f64> = out.iter().flat_map(|m| f(m).iter().copied()).collect();
        Array2::from_shape_vec((cells, k), flat).expect("k per cell")
    };
    let ints = |f: fn(&modes::CellModes) -> &Vec<i64>| {
        let flat: Vec<i64> = out.iter().flat_map(|m| f(m).iter().copied()).collect();
        Array2::from_shape_vec((cells, k), flat).expect("k per cell")
    };
    let n: Vec<i64> = out.iter().map(|m| m.n as i64).collect();
    Ok((
        n.into_pyarray(py),
        floats(|m| &m.angle).into_pyarray(py),
        floats(|m| &m.speed).into_pyarray(py),
        floats(|m| &m.weight).into_pyarray(py),
        ints(|m| &m.count).into_pyarray(py),
        ints(|m| &m.members).into_pyarray(py),
        floats(|m| &m.resultant).into_pyarray(py),
        floats(|m| &m.speed_std).into_pyarray(py),
    ))
}

/// Apply an elbow rule to precomputed WSS values (see `_core.pyi`).
#[pyfunction]
#[pyo3(signature = (wss, n, selection="mean", wss_threshold=0.5, min_wss_drop=0.3))]
fn select_k<'py>(
    py: Python<'py>,
    wss: PyReadonlyArray2<'py, f64>,
    n: PyReadonlyArray1<'py, i64>,
    selection: Option<&str>,
    wss_threshold: f64,
    min_wss_drop: f64,
) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let elbow = elbow_params(selection, wss_threshold, min_wss_drop)?;
    let wss = wss.as_array();
    let n = n.as_array();
    if n.len() != wss.nrows() || wss.ncols() == 0 {
        return Err(PyValueError::new_err(format!(
            "wss, n: expected shapes (C, max_k >= 1) and (C,), got ({}, {}) and ({},)",
            wss.nrows(),
            wss.ncols(),
            n.len()
        )));
    }
    let mut out = Vec::with_capacity(n.len());
    for (row, &count) in wss.rows().into_iter().zip(n.iter()) {
        if count < 1 {
            return Err(PyValueError::new_err(format!(
                "n: every cell needs at least one observation, got {count}"
            )));
        }
        out.push(choose_k(count as usize, row.len(), elbow, |k| row[k - 1]) as i64);
    }
    Ok(out.into_pyarray(py))
}

/// Flow-matching log-likelihood of robot-frame observations for particle poses.
///
/// See `python/crowdmap/_core.pyi` for the contract.
#[pyfunction]
#[pyo3(signature = (poses, observations, origin, resolution, mode_angle, scale, floor, empty, log_tiny))]
#[allow(clippy::too_many_arguments)] // mirrors the Python model's fields one to one
fn flow_log_likelihood<'py>(
    py: Python<'py>,
    poses: PyReadonlyArray2<'py, f64>,
    observations: PyReadonlyArray2<'py, f64>,
    origin: (f64, f64),
    resolution: f64,
    mode_angle: numpy::PyReadonlyArray3<'py, f64>,
    scale: PyReadonlyArray2<'py, f64>,
    floor: f64,
    empty: f64,
    log_tiny: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let p = poses.as_array();
    let o = observations.as_array();
    let m = mode_angle.as_array();
    let e = scale.as_array();
    if p.ncols() != 3 || o.ncols() != 4 {
        return Err(PyValueError::new_err(
            "poses, observations: expected shapes (P, 3) and (M, 4)",
        ));
    }
    let (rows, cols, k) = m.dim();
    if e.dim() != (rows, cols) || resolution.is_nan() || resolution <= 0.0 {
        return Err(PyValueError::new_err(
            "mode_angle, scale, resolution: expected (R, C, K), (R, C) and resolution > 0",
        ));
    }
    let poses = rows_of::<3>(&p);
    let obs = rows_of::<4>(&o);
    let (angles, scale) = (contiguous(&m), contiguous(&e));
    let grid = flow::FlowGrid {
        origin: [origin.0, origin.1],
        resolution,
        rows,
        cols,
        k,
        angles: &angles,
        scale: &scale,
    };
    let score = flow::FlowScore { floor, empty };
    // Computed with the GIL held, so no Python code can change the borrowed map meanwhile.
    let out = flow::log_likelihood(&grid, score, &poses, &obs, log_tiny);
    Ok(out.into_pyarray(py))
}

/// Flow mixture-model log-likelihood (before tempering) of robot-frame observations for
/// particle poses.
///
/// See `python/crowdmap/_core.pyi` for the contract.
#[pyfunction]
#[pyo3(signature = (poses, observations, neg_log_ref, origin, resolution, modes, n_modes, presence, eps, unwatched=0.0))]
#[allow(clippy::too_many_arguments)] // mirrors the Python model's fields one to one
fn flow_mixture_log_likelihood<'py>(
    py: Python<'py>,
    poses: PyReadonlyArray2<'py, f64>,
    observations: PyReadonlyArray2<'py, f64>,
    neg_log_ref: PyReadonlyArray1<'py, f64>,
    origin: (f64, f64),
    resolution: f64,
    modes: PyReadonlyArray4<'py, f64>,
    n_modes: PyReadonlyArray2<'py, i64>,
    presence: PyReadonlyArray2<'py, f64>,
    eps: f64,
    unwatched: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (p, o, c) = (
        poses.as_array(),
        observations.as_array(),
        neg_log_ref.as_array(),
    );
    let (m, n, e) = (modes.as_array(), n_modes.as_array(), presence.as_array());
    if p.ncols() != 3 || o.ncols() != 4 || c.len() != o.nrows() {
        return Err(PyValueError::new_err(
            "poses, observations, neg_log_ref: expected shapes (P, 3), (M, 4) and (M,)",
        ));
    }
    let (rows, cols, k, width) = m.dim();
    let bad_count = n.iter().any(|&v| v < 0 || v as usize > k);
    if width != flow::MODE_WIDTH
        || n.dim() != (rows, cols)
        || e.dim() != (rows, cols)
        || bad_count
        || resolution.is_nan()
        || resolution <= 0.0
        || !(eps > 0.0 && eps < 1.0)
        || !(unwatched <= 0.0 && unwatched >= eps.ln())
    {
        return Err(PyValueError::new_err(
            "modes, n_modes, presence, resolution, eps, unwatched: expected (R, C, K, 6), \
             (R, C) in 0..=K, (R, C), resolution > 0, eps in (0, 1) and unwatched in [ln eps, 0]",
        ));
    }
    let modes = contiguous(&m);
    let counts = match n.as_slice() {
        Some(v) => std::borrow::Cow::Borrowed(v),
        None => std::borrow::Cow::Owned(n.iter().copied().collect()),
    };
    let presence = contiguous(&e);
    let grid = flow::MixtureGrid {
        origin: [origin.0, origin.1],
        resolution,
        rows,
        cols,
        k,
        modes: &modes,
        n_modes: &counts,
        presence: &presence,
        eps,
        unwatched: unwatched.exp(),
    };
    let (poses, obs, c) = (rows_of::<3>(&p), rows_of::<4>(&o), contiguous(&c));
    // Computed with the GIL held, so no Python code can change the borrowed map meanwhile.
    let out = flow::mixture_log_likelihood(&grid, &poses, &obs, &c);
    Ok(out.into_pyarray(py))
}

/// Number of groups of movements for the flow model's n_eff (see `_core.pyi`).
#[pyfunction]
fn flow_group_count(
    observations: PyReadonlyArray2<'_, f64>,
    radius: f64,
    speed: f64,
) -> PyResult<usize> {
    let o = observations.as_array();
    if o.ncols() != 4 {
        return Err(PyValueError::new_err("observations: expected shape (M, 4)"));
    }
    Ok(flow::group_count(&rows_of::<4>(&o), radius, speed))
}

/// Lidar likelihood-field log-likelihood of one scan for particle poses, with optional
/// nav2-style beam skipping; also which beams were used.
///
/// See `python/crowdmap/_core.pyi` for the contract.
#[pyfunction]
#[pyo3(signature = (
    poses, ranges, angles, origin, resolution, log_p, log_p_off,
    near=None, skip_threshold=0.3, skip_error_threshold=0.9, score=true,
))]
#[allow(clippy::too_many_arguments)] // mirrors the Python model's fields one to one
#[allow(clippy::type_complexity)] // (log-likelihoods, kept beams)
fn lidar_log_likelihood<'py>(
    py: Python<'py>,
    poses: PyReadonlyArray2<'py, f64>,
    ranges: PyReadonlyArray1<'py, f64>,
    angles: PyReadonlyArray1<'py, f64>,
    origin: (f64, f64),
    resolution: f64,
    log_p: PyReadonlyArray2<'py, f64>,
    log_p_off: f64,
    near: Option<PyReadonlyArray1<'py, u8>>,
    skip_threshold: f64,
    skip_error_threshold: f64,
    score: bool,
) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<bool>>)> {
    let (p, r, a, table) = (
        poses.as_array(),
        ranges.as_array(),
        angles.as_array(),
        log_p.as_array(),
    );
    if p.ncols() != 3 || r.len() != a.len() || resolution.is_nan() || resolution <= 0.0 {
        return Err(PyValueError::new_err(
            "poses, ranges, angles, resolution: expected (P, 3), (B,), (B,) and resolution > 0",
        ));
    }
    let (rows, cols) = table.dim();
    let log_p = contiguous(&table);
    let field = lidar::Field {
        origin: [origin.0, origin.1],
        resolution,
        rows,
        cols,
        log_p: &log_p,
        log_p_off,
    };
    let (r, a) = (contiguous(&r), contiguous(&a));
    let poses = rows_of::<3>(&p);
    // Computed with the GIL held, so no Python code can change the borrowed arrays meanwhile.
    let (out, kept) = match near {
        None => {
            let out = if score {
                lidar::log_likelihood(&field, &poses, &r, &a)
            } else {
                Vec::new()
            };
            (out, vec![true; r.len()])
        }
        Some(near) => {
            let near = near.as_array();
            if near.len() != (rows * cols).div_ceil(8)
                || !(0.0..=1.0).contains(&skip_threshold)
                || !(0.0..=1.0).contains(&skip_error_threshold)
            {
                return Err(PyValueError::new_err(
                    "near, skip_threshold, skip_error_threshold: expected one bit per cell of \
                     log_p and thresholds in [0, 1]",
                ));
            }
            let copied: Vec<u8>;
            let near = match near.as_slice() {
                Some(s) => s,
                None => {
                    copied = near.iter().copied().collect();
                    &copied
                }
            };
            let skip = lidar::BeamSkip {
                near,
                threshold: skip_threshold,
                error_threshold: skip_error_threshold,
            };
            lidar::log_likelihood_skipping(&field, &skip, &poses, &r, &a, score)
        }
    };
    Ok((out.into_pyarray(py), kept.into_pyarray(py)))
}

/// The rows of an (N, W) array as fixed-size arrays.
fn rows_of<const W: usize>(a: &numpy::ndarray::ArrayView2<'_, f64>) -> Vec<[f64; W]> {
    a.rows()
        .into_iter()
        .map(|r| std::array::from_fn(|i| r[i]))
        .collect()
}

/// An array's elements in row-major order: borrowed when already contiguous, else copied.
fn contiguous<'a, D: numpy::ndarray::Dimension>(
    a: &'a numpy::ndarray::ArrayView<'_, f64, D>,
) -> std::borrow::Cow<'a, [f64]> {
    match a.as_slice() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => std::borrow::Cow::Owned(a.iter().copied().collect()),
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(kmeans_cells, m)?)?;
    m.add_function(wrap_pyfunction!(select_k, m)?)?;
    m.add_function(wrap_pyfunction!(cell_modes, m)?)?;
    m.add_function(wrap_pyfunction!(flow_log_likelihood, m)?)?;
    m.add_function(wrap_pyfunction!(flow_mixture_log_likelihood, m)?)?;
    m.add_function(wrap_pyfunction!(flow_group_count, m)?)?;
    m.add_function(wrap_pyfunction!(lidar_log_likelihood, m)?)?;
    m.add_function(wrap_pyfunction!(planning_bindings::astar_moves, m)?)?;
    m.add_function(wrap_pyfunction!(planning_bindings::astar_cells, m)?)?;
    m.add_class::<planning_bindings::DStarLite>()?;
    m.add_class::<cells_bindings::CellStore>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
