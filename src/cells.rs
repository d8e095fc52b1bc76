//! The per-cell store of a crowd-flow mapper: for each grid cell, a bounded sample of
//! the movements that started in it (bottom-k by key), how many it was fed, and whether
//! it changed since it was last clustered.
//!
//! Bottom-k sampling keeps the `cap` movements with the smallest keys. The keys are the
//! movements' random priorities (a uniform sample without replacement) or, with
//! forgetting, float keys the caller computes (a sample weighted by recency). Either way
//! the sample is the same whichever chunks the movements came in. Ties are broken as a
//! stable sort over [the cell's sample, then the new movements in the order given] does,
//! so the sample is always sorted by (key, arrival).

use std::cmp::Ordering;
use std::collections::HashMap;

/// One sampled movement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Random priority, from which the caller derives keys and thinning draws.
    pub priority: u64,
    /// The float key with forgetting (unused, 0, without).
    pub key: f64,
    /// Velocity (vx, vy), m/s.
    pub velocity: [f64; 2],
    /// Time, s (NaN: unknown).
    pub time: f64,
}

/// What a sample is ordered by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KeyKind {
    /// The u64 priority.
    Priority,
    /// The f64 key, ordered as numpy sorts floats: NaN after everything, -0 equal to 0.
    Float,
}

impl KeyKind {
    /// Whether `a` comes strictly before `b`.
    fn before(self, a: &Sample, b: &Sample) -> bool {
        match self {
            KeyKind::Priority => a.priority < b.priority,
            KeyKind::Float => a.key < b.key || (b.key.is_nan() && !a.key.is_nan()),
        }
    }

    fn cmp(self, a: &Sample, b: &Sample) -> Ordering {
        if self.before(a, b) {
            Ordering::Less
        } else if self.before(b, a) {
            Ordering::Greater
        } else {
            Ordering::Equal
        }
    }
}

#[derive(Debug, Default)]
struct Cell {
    sample: Vec<Sample>,
    count: u64,
    /// Changed since its last clustering.
    dirty: bool,
    /// `count` changed since counts were last taken.
    recounted: bool,
    /// Indices (into the chunk being ingested) of the cell's new non-slow movements.
    pending: Vec<u32>,
}

/// One chunk of movements, all slices of equal length N.
pub struct Chunk<'a> {
    /// Cell row and column of each movement.
    pub rows: &'a [i64],
    pub cols: &'a [i64],
    pub priority: &'a [u64],
    /// The float keys (`KeyKind::Float` only).
    pub key: Option<&'a [f64]>,
    /// Velocities, m/s.
    pub velocity: &'a [[f64; 2]],
    /// Times, s (NaN: unknown).
    pub time: &'a [f64],
    /// Movements counted in their cell but not sampled.
    pub slow: &'a [bool],
}

/// The dirty cells' samples, concatenated in the order the cells were first fed.
#[derive(Debug, Default, PartialEq)]
pub struct DirtySamples {
    /// (row, col) per cell.
    pub cells: Vec<(i64, i64)>,
    /// Cell c owns samples `offsets[c]..offsets[c + 1]`.
    pub offsets: Vec<usize>,
    pub samples: Vec<Sample>,
}

/// Per-cell bounded samples keyed by (row, col).
#[derive(Debug)]
pub struct CellStore {
    cap: usize,
    kind: KeyKind,
    index: HashMap<(i64, i64), usize>,
    keys: Vec<(i64, i64)>,
    cells: Vec<Cell>,
    /// (row_min, col_min, row_max, col_max) of the cells, None while empty.
    bounds: Option<(i64, i64, i64, i64)>,
    /// Scratch buffer of merges, kept to avoid reallocating.
    merged: Vec<Sample>,
}

impl CellStore {
    /// An empty store keeping at most `cap` (>= 1) samples per cell.
    pub fn new(cap: usize, kind: KeyKind) -> Self {
        CellStore {
            cap: cap.max(1),
            kind,
            index: HashMap::new(),
            keys: Vec::new(),
            cells: Vec::new(),
            bounds: None,
            merged: Vec::new(),
        }
    }

    /// What the samples are ordered by.
    pub fn key_kind(&self) -> KeyKind {
        self.kind
    }

    /// Number of cells fed so far.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// (row_min, col_min, row_max, col_max) of the cells fed, None if none.
    pub fn bounds(&self) -> Option<(i64, i64, i64, i64)> {
        self.bounds
    }

    fn slot(&mut self, key: (i64, i64)) -> usize {
        if let Some(&s) = self.index.get(&key) {
            return s;
        }
        let s = self.cells.len();
        self.index.insert(key, s);
        self.keys.push(key);
        self.cells.push(Cell {
            dirty: true,
            ..Cell::default()
        });
        let (r, c) = key;
        self.bounds = Some(match self.bounds {
            None => (r, c, r, c),
            Some((r0, c0, r1, c1)) => (r0.min(r), c0.min(c), r1.max(r), c1.max(c)),
        });
        s
    }

    /// Add a chunk: every movement counts in its cell, the non-slow ones compete for the
    /// cell's sample, and a cell whose sample gained one is marked dirty. New cells are
    /// dirty too.
    pub fn ingest(&mut self, chunk: &Chunk<'_>) {
        let n = chunk.rows.len();
        let mut touched = Vec::new();
        for i in 0..n {
            let s = self.slot((chunk.rows[i], chunk.cols[i]));
            let cell = &mut self.cells[s];
            cell.count += 1;
            cell.recounted = true;
            if !chunk.slow[i] {
                if cell.pending.is_empty() {
                    touched.push(s);
                }
                cell.pending.push(i as u32);
            }
        }
        let mut new = Vec::new();
        for s in touched {
            let pending = std::mem::take(&mut self.cells[s].pending);
            new.clear();
            new.extend(pending.iter().map(|&i| {
                let i = i as usize;
                Sample {
                    priority: chunk.priority[i],
                    key: chunk.key.map_or(0.0, |k| k[i]),
                    velocity: chunk.velocity[i],
                    time: chunk.time[i],
                }
            }));
            self.merge(s, &mut new);
            let cell = &mut self.cells[s];
            cell.pending = pending;
            cell.pending.clear();
            cell.dirty = true;
        }
    }

    /// Merge `new` (in arrival order) into cell `s`'s sample, keeping the `cap` first by
    /// (key, arrival).
    fn merge(&mut self, s: usize, new: &mut [Sample]) {
        let kind = self.kind;
        new.sort_by(|a, b| kind.cmp(a, b)); // stable: ties stay in arrival order
        let cap = self.cap;
        let old = &mut self.cells[s].sample;
        let fits = old.len() + new.len() <= cap;
        if fits && old.last().is_none_or(|last| !kind.before(&new[0], last)) {
            old.extend_from_slice(new);
            return;
        }
        let merged = &mut self.merged;
        merged.clear();
        let (mut i, mut j) = (0, 0);
        while merged.len() < cap && (i < old.len() || j < new.len()) {
            // an old sample goes first on a tie: it arrived earlier
            if j < new.len() && (i == old.len() || kind.before(&new[j], &old[i])) {
                merged.push(new[j]);
                j += 1;
            } else {
                merged.push(old[i]);
                i += 1;
            }
        }
        std::mem::swap(old, merged);
    }

    /// Mark every cell dirty (forgetting's clock advanced: every sample aged).
    pub fn mark_all_dirty(&mut self) {
        for cell in &mut self.cells {
            cell.dirty = true;
        }
    }

    /// The dirty cells' samples; their dirty flags are cleared.
    pub fn take_dirty(&mut self) -> DirtySamples {
        let mut out = DirtySamples {
            offsets: vec![0],
            ..DirtySamples::default()
        };
        for (cell, &key) in self.cells.iter_mut().zip(&self.keys) {
            if cell.dirty {
                cell.dirty = false;
                out.cells.push(key);
                out.samples.extend_from_slice(&cell.sample);
                out.offsets.push(out.samples.len());
            }
        }
        out
    }

    /// (row, col) and count of every cell whose count changed since the last call.
    pub fn take_counts(&mut self) -> Vec<((i64, i64), u64)> {
        let mut out = Vec::new();
        for (cell, &key) in self.cells.iter_mut().zip(&self.keys) {
            if cell.recounted {
                cell.recounted = false;
                out.push((key, cell.count));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk_of<'a>(
        rows: &'a [i64],
        priority: &'a [u64],
        key: Option<&'a [f64]>,
        velocity: &'a [[f64; 2]],
        time: &'a [f64],
        slow: &'a [bool],
    ) -> Chunk<'a> {
        Chunk {
            rows,
            cols: rows,
            priority,
            key,
            velocity,
            time,
            slow,
        }
    }

    #[test]
    fn bottom_k_matches_a_stable_sort_whatever_the_chunks() {
        let n = 40;
        // tied priorities and tied, signed-zero and NaN float keys
        let prio: Vec<u64> = (0..n as u64).map(|i| (i * 7919) % 13).collect();
        let key: Vec<f64> = prio
            .iter()
            .map(|&p| [1.0, f64::NAN, -0.0, 0.0, f64::NEG_INFINITY][p as usize % 5])
            .collect();
        // each movement's arrival index rides in its velocity, to identify it
        let velocity: Vec<[f64; 2]> = (0..n).map(|i| [i as f64, 0.0]).collect();
        let (rows, time, slow) = (vec![3i64; n], vec![0.0; n], vec![false; n]);
        let cap = 5;
        for kind in [KeyKind::Priority, KeyKind::Float] {
            let samples: Vec<Sample> = (0..n)
                .map(|i| Sample {
                    priority: prio[i],
                    key: key[i],
                    velocity: velocity[i],
                    time: 0.0,
                })
                .collect();
            let mut order: Vec<usize> = (0..n).collect();
            order.sort_by(|&a, &b| kind.cmp(&samples[a], &samples[b])); // stable
            let want: Vec<f64> = order[..cap].iter().map(|&i| i as f64).collect();
            for step in [1, 3, 7, n] {
                let mut store = CellStore::new(cap, kind);
                for start in (0..n).step_by(step) {
                    let end = (start + step).min(n);
                    store.ingest(&chunk_of(
                        &rows[start..end],
                        &prio[start..end],
                        (kind == KeyKind::Float).then_some(&key[start..end]),
                        &velocity[start..end],
                        &time[start..end],
                        &slow[start..end],
                    ));
                }
                let got: Vec<f64> = store
                    .take_dirty()
                    .samples
                    .iter()
                    .map(|s| s.velocity[0])
                    .collect();
                assert_eq!(got, want, "{kind:?}, chunks of {step}");
            }
        }
    }

    #[test]
    fn counts_slow_movements_and_clears_flags() {
        let mut store = CellStore::new(2, KeyKind::Priority);
        let rows = [1i64, 1, 2];
        store.ingest(&chunk_of(
            &rows,
            &[5, 4, 9],
            None,
            &[[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]],
            &[0.0; 3],
            &[false, true, true],
        ));
        assert_eq!(store.len(), 2);
        assert_eq!(store.bounds(), Some((1, 1, 2, 2)));
        let dirty = store.take_dirty();
        assert_eq!(dirty.cells, vec![(1, 1), (2, 2)]);
        assert_eq!(dirty.offsets, vec![0, 1, 1]);
        assert_eq!(store.take_dirty().cells, Vec::<(i64, i64)>::new());
        assert_eq!(store.take_counts(), vec![((1, 1), 2), ((2, 2), 1)]);
        assert!(store.take_counts().is_empty());
        store.mark_all_dirty();
        assert_eq!(store.take_dirty().cells.len(), 2);
    }
}
