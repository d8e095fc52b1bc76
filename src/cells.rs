//! The per-cell store of a crowd-flow mapper: for each grid cell, a bounded sample of
//! the movements that started in it (bottom-k by key), how many it was fed, and whether
//! it changed since it was last clustered.
//!
//! Bottom-k sampling keeps the `cap` movements with the smallest keys. The keys are the
//! movements' random priorities (a uniform sample without replacement) or, with
//! forgetting, float keys the caller computes (a sample weighted by recency). Ties are
//! broken by arrival, as a stable sort over [the cell's sample, then the new movements in
//! the order given] does, so the sample is the same whichever chunks the movements came
//! in. A cell's sample is kept unsorted (a new movement is appended, or replaces the
//! sample's last in (key, arrival) order) and sorted by (key, arrival) when taken.

use std::cmp::Ordering;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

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
    /// Arrival rank in the store, breaking ties of keys.
    pub arrival: u64,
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
    /// Whether `a`'s key is strictly below `b`'s.
    fn key_before(self, a: &Sample, b: &Sample) -> bool {
        match self {
            KeyKind::Priority => a.priority < b.priority,
            KeyKind::Float => a.key < b.key || (b.key.is_nan() && !a.key.is_nan()),
        }
    }

    /// Whether `a` comes before `b` by (key, arrival): a total order.
    fn before(self, a: &Sample, b: &Sample) -> bool {
        self.key_before(a, b) || (!self.key_before(b, a) && a.arrival < b.arrival)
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

/// FxHash's multiply-rotate hash: cell keys are not adversarial, and SipHash's cost
/// would dominate a lookup.
#[derive(Default)]
struct FxHasher(u64);

impl Hasher for FxHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }

    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }

    fn write_i64(&mut self, x: i64) {
        self.write_u64(x as u64);
    }

    fn finish(&self) -> u64 {
        self.0
    }
}

type FxMap<K, V> = HashMap<K, V, BuildHasherDefault<FxHasher>>;

#[derive(Debug, Default)]
struct Cell {
    sample: Vec<Sample>,
    count: u64,
    /// Fed (or aged) since it was last taken.
    dirty: bool,
    /// `count` changed since counts were last taken.
    recounted: bool,
    /// Index of the sample's last by (key, arrival), once the sample is full.
    last: usize,
    /// The sample's first `sorted` movements are in (key, arrival) order (those after
    /// them came since the sample was last sorted).
    sorted: usize,
}

/// Largest dense index, entries (4 bytes each), and its largest size per cell stored.
const DENSE_MAX: i64 = 1 << 24;
const DENSE_PER_CELL: i64 = 64;

/// The slots of the cells in a rectangle of (row, col) keys, `u32::MAX` where no cell
/// is: a lookup there stays in cache where a hash map's would not.
#[derive(Debug, Default)]
struct DenseIndex {
    row0: i64,
    col0: i64,
    rows: i64,
    cols: i64,
    slot: Vec<u32>,
}

impl DenseIndex {
    /// Position of `key` in `slot`, None outside the rectangle.
    fn at(&self, (r, c): (i64, i64)) -> Option<usize> {
        let (dr, dc) = (r.wrapping_sub(self.row0), c.wrapping_sub(self.col0));
        ((0..self.rows).contains(&dr) && (0..self.cols).contains(&dc))
            .then(|| (dr * self.cols + dc) as usize)
    }

    /// An index over `keys`' bounding box, widened by half its size each way so that a
    /// growing map rebuilds it rarely; None if that is too large.
    fn covering(keys: &[(i64, i64)], bounds: (i64, i64, i64, i64)) -> Option<Self> {
        let (r0, c0, r1, c1) = bounds;
        // checked: keys of far-off positions (a corrupt coordinate) must not wrap around
        let h = r1.checked_sub(r0)?.checked_add(1)?;
        let w = c1.checked_sub(c0)?.checked_add(1)?;
        let (row0, col0) = (r0.checked_sub(h / 2)?, c0.checked_sub(w / 2)?);
        let (rows, cols) = (h.checked_mul(2)?, w.checked_mul(2)?);
        let limit = DENSE_MAX.min(DENSE_PER_CELL * (keys.len() as i64 + 1024));
        if rows.checked_mul(cols).is_none_or(|area| area > limit) {
            return None;
        }
        let mut index = DenseIndex {
            row0,
            col0,
            rows,
            cols,
            slot: vec![u32::MAX; (rows * cols) as usize],
        };
        for (s, &key) in keys.iter().enumerate() {
            if let Some(at) = index.at(key) {
                index.slot[at] = s as u32;
            }
        }
        Some(index)
    }
}

/// A cell's sample is first allocated for at least this many movements (then at least
/// doubles, up to the cap).
const FIRST_CAPACITY: usize = 16;

/// How many movements ahead `CellStore::ingest` prefetches a cell's sample end.
const PREFETCH_AHEAD: usize = 8;

/// Hint the CPU to fetch the cache line where `sample`'s next element goes.
#[inline(always)]
fn prefetch(sample: &Vec<Sample>) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let end = sample
            .as_ptr()
            .wrapping_add(sample.len().min(sample.capacity()));
        // SAFETY: a prefetch is only a hint; it never faults or reads into the program,
        // whatever the address.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(end.cast()) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = sample;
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

/// The dirty cells, in the order they were first fed.
#[derive(Debug, Default, PartialEq)]
pub struct DirtyCells {
    /// (row, col) per cell.
    pub cells: Vec<(i64, i64)>,
    /// Cell c owns the samples `offsets[c]..offsets[c + 1]` of those emitted.
    pub offsets: Vec<usize>,
}

/// Per-cell bounded samples keyed by (row, col).
#[derive(Debug)]
pub struct CellStore {
    cap: usize,
    kind: KeyKind,
    /// Every cell's slot (index into `cells`); `dense` caches those in a rectangle.
    index: FxMap<(i64, i64), usize>,
    dense: DenseIndex,
    keys: Vec<(i64, i64)>,
    cells: Vec<Cell>,
    /// Cells with `dirty` set, and with `recounted` set.
    dirty: Vec<usize>,
    recounted: Vec<usize>,
    /// Movements ingested so far (the next arrival rank).
    arrivals: u64,
    /// (row_min, col_min, row_max, col_max) of the cells, None while empty.
    bounds: Option<(i64, i64, i64, i64)>,
    sort_scratch: SortScratch,
}

impl CellStore {
    /// An empty store keeping at most `cap` (>= 1) samples per cell.
    pub fn new(cap: usize, kind: KeyKind) -> Self {
        CellStore {
            cap: cap.max(1),
            kind,
            index: FxMap::default(),
            dense: DenseIndex::default(),
            keys: Vec::new(),
            cells: Vec::new(),
            dirty: Vec::new(),
            recounted: Vec::new(),
            arrivals: 0,
            bounds: None,
            sort_scratch: SortScratch::default(),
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
        let at = self.dense.at(key);
        match at {
            Some(at) if self.dense.slot[at] != u32::MAX => return self.dense.slot[at] as usize,
            Some(_) => {}
            None => {
                if let Some(&s) = self.index.get(&key) {
                    return s;
                }
            }
        }
        let s = self.cells.len();
        assert!(s < u32::MAX as usize, "more than 2^32 - 1 cells");
        self.index.insert(key, s);
        self.keys.push(key);
        self.cells.push(Cell {
            dirty: true,
            ..Cell::default()
        });
        self.dirty.push(s);
        let (r, c) = key;
        self.bounds = Some(match self.bounds {
            None => (r, c, r, c),
            Some((r0, c0, r1, c1)) => (r0.min(r), c0.min(c), r1.max(r), c1.max(c)),
        });
        match at {
            Some(at) => self.dense.slot[at] = s as u32,
            None => {
                if let Some(dense) =
                    DenseIndex::covering(&self.keys, self.bounds.unwrap_or_default())
                {
                    self.dense = dense;
                }
            }
        }
        s
    }

    /// Add a chunk: every movement counts in its cell, the non-slow ones compete for the
    /// cell's sample and mark it dirty. New cells are dirty too.
    pub fn ingest(&mut self, chunk: &Chunk<'_>) {
        let n = chunk.rows.len();
        let slots: Vec<u32> = (0..n)
            .map(|j| self.slot((chunk.rows[j], chunk.cols[j])) as u32)
            .collect();
        let order = by_slot(&slots, self.cells.len());
        let mut at = 0;
        while at < n {
            // the movements of one cell, in the order fed
            let s = slots[order[at] as usize] as usize;
            let mut end = at + 1;
            while end < n && slots[order[end] as usize] as usize == s {
                end += 1;
            }
            // the sample ends of the next cells are cache misses: start them
            if let Some(&ahead) = order.get(end + PREFETCH_AHEAD) {
                prefetch(&self.cells[slots[ahead as usize] as usize].sample);
            }
            let cell = &mut self.cells[s];
            cell.count += (end - at) as u64;
            if !cell.recounted {
                cell.recounted = true;
                self.recounted.push(s);
            }
            let offered = order[at..end]
                .iter()
                .filter(|&&j| !chunk.slow[j as usize])
                .count();
            reserve(&mut cell.sample, offered, self.cap);
            for &j in &order[at..end] {
                let j = j as usize;
                if chunk.slow[j] {
                    continue;
                }
                if !cell.dirty {
                    cell.dirty = true;
                    self.dirty.push(s);
                }
                let new = Sample {
                    priority: chunk.priority[j],
                    key: chunk.key.map_or(0.0, |k| k[j]),
                    velocity: chunk.velocity[j],
                    time: chunk.time[j],
                    arrival: self.arrivals + j as u64,
                };
                offer(cell, new, self.cap, self.kind);
            }
            at = end;
        }
        self.arrivals += n as u64;
    }

    /// Mark every cell dirty (forgetting's clock advanced: every sample aged).
    pub fn mark_all_dirty(&mut self) {
        for (s, cell) in self.cells.iter_mut().enumerate() {
            if !cell.dirty {
                cell.dirty = true;
                self.dirty.push(s);
            }
        }
    }

    /// The dirty cells and their samples (`emit`ted in order: cell by cell, each sorted
    /// by (key, arrival)); their dirty flags are cleared.
    pub fn take_dirty(&mut self, mut emit: impl FnMut(&Sample)) -> DirtyCells {
        let mut dirty = std::mem::take(&mut self.dirty);
        dirty.sort_unstable();
        let kind = self.kind;
        let mut out = DirtyCells {
            cells: Vec::with_capacity(dirty.len()),
            offsets: Vec::with_capacity(dirty.len() + 1),
        };
        out.offsets.push(0);
        let mut total = 0;
        for &s in &dirty {
            let cell = &mut self.cells[s];
            cell.dirty = false;
            sort_sample(cell, kind, &mut self.sort_scratch);
            cell.last = cell.sample.len().saturating_sub(1);
            cell.sample.iter().for_each(&mut emit);
            total += cell.sample.len();
            out.cells.push(self.keys[s]);
            out.offsets.push(total);
        }
        dirty.clear();
        self.dirty = dirty; // keep the allocation
        out
    }

    /// Keys (row, col) of the dirty cells, in no particular order.
    pub fn dirty_keys(&self) -> impl Iterator<Item = (i64, i64)> + '_ {
        self.dirty.iter().map(|&s| self.keys[s])
    }

    /// Number of samples of the dirty cells.
    pub fn dirty_samples(&self) -> usize {
        self.dirty.iter().map(|&s| self.cells[s].sample.len()).sum()
    }

    /// (row, col) and count of every cell whose count changed since the last call, in
    /// the order the cells were first fed.
    pub fn take_counts(&mut self) -> Vec<((i64, i64), u64)> {
        let mut changed = std::mem::take(&mut self.recounted);
        changed.sort_unstable();
        let out = changed
            .iter()
            .map(|&s| {
                self.cells[s].recounted = false;
                (self.keys[s], self.cells[s].count)
            })
            .collect();
        changed.clear();
        self.recounted = changed;
        out
    }
}

/// The movements of a chunk ordered by cell slot (`slots`, each below `cells`), those of
/// one cell in the order fed: a stable counting sort, or for a chunk much smaller than
/// the store a sort of (slot, index) pairs, which touches no per-cell array.
fn by_slot(slots: &[u32], cells: usize) -> Vec<u32> {
    let n = slots.len();
    if n < cells / 8 {
        let mut pairs: Vec<u64> = slots
            .iter()
            .enumerate()
            .map(|(j, &s)| (s as u64) << 32 | j as u64)
            .collect();
        pairs.sort_unstable();
        return pairs.into_iter().map(|p| p as u32).collect();
    }
    let mut start = vec![0u32; cells + 1];
    for &s in slots {
        start[s as usize + 1] += 1;
    }
    for s in 1..start.len() {
        start[s] += start[s - 1];
    }
    let mut order = vec![0u32; n];
    for (j, &s) in slots.iter().enumerate() {
        order[start[s as usize] as usize] = j as u32;
        start[s as usize] += 1;
    }
    order
}

/// Make room in `sample` for `more` movements (at most `cap` in all) with one
/// allocation: at least double the room (from `FIRST_CAPACITY`), as `Vec` would, but
/// never beyond `cap`.
fn reserve(sample: &mut Vec<Sample>, more: usize, cap: usize) {
    let need = (sample.len() + more).min(cap);
    if need > sample.capacity() {
        let room = need.max(2 * sample.capacity()).max(FIRST_CAPACITY).min(cap);
        sample.reserve_exact(room - sample.len());
    }
}

/// Offer `new` to `cell`'s bottom-`cap` sample: kept if the sample is not full or if it
/// comes before the sample's last, which it then replaces.
fn offer(cell: &mut Cell, new: Sample, cap: usize, kind: KeyKind) {
    let sample = &mut cell.sample;
    if sample.len() < cap {
        sample.push(new);
        if sample.len() == cap {
            cell.last = last_of(sample, kind);
        }
    } else if kind.before(&new, &sample[cell.last]) {
        sample[cell.last] = new;
        cell.sorted = cell.sorted.min(cell.last);
        cell.last = last_of(sample, kind);
    }
}

/// At most this many movements added since a sample was last sorted are inserted into it
/// one by one; more, and it is sorted anew.
const INSERT_MAX: usize = 16;

/// Sort `cell`'s sample by (key, arrival): a total order, so any sort gives the same
/// order. A sample sorted before and fed a few movements since (a small update) has
/// them inserted into its sorted part.
fn sort_sample(cell: &mut Cell, kind: KeyKind, scratch: &mut SortScratch) {
    let sample = &mut cell.sample;
    let sorted = cell.sorted.min(sample.len());
    if sample.len() - sorted <= INSERT_MAX {
        for i in sorted..sample.len() {
            let new = sample[i];
            let at = sample[..i].partition_point(|s| kind.before(s, &new));
            sample[at..=i].rotate_right(1);
        }
    } else {
        match kind {
            KeyKind::Priority => sort_by_priority(sample, scratch),
            KeyKind::Float => sample.sort_unstable_by(|a, b| kind.cmp(a, b)),
        }
    }
    cell.sorted = sample.len();
}

/// Buffers `sort_by_priority` reuses from cell to cell.
#[derive(Debug, Default)]
struct SortScratch {
    starts: Vec<u32>,
    samples: Vec<Sample>,
}

/// Sort `sample` by (priority, arrival). The mapper's priorities are uniform random
/// numbers, so one pass that places each sample by the top bits of its priority (as many
/// buckets as samples, a stable counting sort) leaves it nearly sorted, and an insertion
/// sort then finishes it with few moves. Any priorities give the same order, only slower.
fn sort_by_priority(sample: &mut [Sample], scratch: &mut SortScratch) {
    let n = sample.len();
    if n < 2 {
        return;
    }
    let bits = (usize::BITS - (n - 1).leading_zeros()).min(16);
    let bucket = |s: &Sample| (s.priority >> (64 - bits)) as usize;
    let starts = &mut scratch.starts;
    starts.clear();
    starts.resize((1 << bits) + 1, 0);
    for s in sample.iter() {
        starts[bucket(s) + 1] += 1;
    }
    for b in 1..starts.len() {
        starts[b] += starts[b - 1];
    }
    let placed = &mut scratch.samples;
    placed.clear();
    placed.resize(n, sample[0]);
    for s in sample.iter() {
        let at = &mut starts[bucket(s)];
        placed[*at as usize] = *s;
        *at += 1;
    }
    let before = |a: &Sample, b: &Sample| (a.priority, a.arrival) < (b.priority, b.arrival);
    for i in 1..n {
        let s = placed[i];
        let mut j = i;
        while j > 0 && before(&s, &placed[j - 1]) {
            placed[j] = placed[j - 1];
            j -= 1;
        }
        placed[j] = s;
    }
    sample.copy_from_slice(placed);
}

/// Index of the last sample by (key, arrival).
fn last_of(sample: &[Sample], kind: KeyKind) -> usize {
    let mut last = 0;
    for (i, s) in sample.iter().enumerate().skip(1) {
        if kind.before(&sample[last], s) {
            last = i;
        }
    }
    last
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
                    arrival: i as u64,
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
                let mut got = Vec::new();
                store.take_dirty(|s| got.push(s.velocity[0]));
                assert_eq!(got, want, "{kind:?}, chunks of {step}");
            }
        }
    }

    #[test]
    fn a_sample_taken_between_chunks_is_sorted_as_a_fresh_one() {
        // many small takes (the insertion of a few new movements) and a few large ones
        let n = 600;
        let prio: Vec<u64> = (0..n as u64).map(|i| (i * 2_654_435_761) % 251).collect(); // ties
        let key: Vec<f64> = prio.iter().map(|&p| (p % 97) as f64).collect();
        let velocity: Vec<[f64; 2]> = (0..n).map(|i| [i as f64, 0.0]).collect();
        let (rows, time, slow) = (vec![0i64; n], vec![0.0; n], vec![false; n]);
        for kind in [KeyKind::Priority, KeyKind::Float] {
            for cap in [7, 40] {
                let mut store = CellStore::new(cap, kind);
                let mut fresh_order = Vec::new();
                let mut start = 0;
                for (step, size) in [1, 2, 1, 30, 3, 1, 100, 5].iter().cycle().enumerate() {
                    let end = (start + size).min(n);
                    store.ingest(&chunk_of(
                        &rows[start..end],
                        &prio[start..end],
                        (kind == KeyKind::Float).then_some(&key[start..end]),
                        &velocity[start..end],
                        &time[start..end],
                        &slow[start..end],
                    ));
                    start = end;
                    let mut got = Vec::new();
                    store.take_dirty(|s| got.push(s.velocity[0] as usize));
                    // the reference: a stable sort of everything fed so far, its `cap` first
                    fresh_order.clear();
                    fresh_order.extend(0..end);
                    fresh_order.sort_by(|&a, &b| {
                        let sample = |i: usize| Sample {
                            priority: prio[i],
                            key: key[i],
                            velocity: velocity[i],
                            time: 0.0,
                            arrival: i as u64,
                        };
                        kind.cmp(&sample(a), &sample(b))
                    });
                    fresh_order.truncate(cap);
                    assert_eq!(got, fresh_order, "{kind:?}, cap {cap}, step {step}");
                    if end == n {
                        break;
                    }
                }
            }
        }
    }

    #[test]
    fn sorting_by_priority_orders_ties_by_arrival() {
        let mut scratch = SortScratch::default();
        for n in [0, 1, 5, 21, 64, 300] {
            // arrivals descending along the sample, priorities with many ties
            let sample: Vec<Sample> = (0..n as u64)
                .map(|i| Sample {
                    priority: (i * 7) % 5,
                    key: 0.0,
                    velocity: [i as f64, 0.0],
                    time: 0.0,
                    arrival: 1000 - i,
                })
                .collect();
            let mut want = sample.clone();
            want.sort_by_key(|s| (s.priority, s.arrival));
            let mut got = sample;
            sort_by_priority(&mut got, &mut scratch);
            assert_eq!(got, want, "n = {n}");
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
        let dirty = store.take_dirty(|_| {});
        assert_eq!(dirty.cells, vec![(1, 1), (2, 2)]);
        assert_eq!(dirty.offsets, vec![0, 1, 1]);
        assert_eq!(store.take_dirty(|_| {}).cells, Vec::<(i64, i64)>::new());
        assert_eq!(store.take_counts(), vec![((1, 1), 2), ((2, 2), 1)]);
        assert!(store.take_counts().is_empty());
        store.mark_all_dirty();
        assert_eq!(store.take_dirty(|_| {}).cells.len(), 2);
    }

    #[test]
    fn keys_at_the_ends_of_i64_do_not_overflow_the_dense_index() {
        // a corrupt coordinate saturates its key: the bounding box's size overflows i64
        let mut store = CellStore::new(4, KeyKind::Priority);
        for (i, &c) in [i64::MIN, 0, i64::MAX].iter().enumerate() {
            store.ingest(&Chunk {
                rows: &[0],
                cols: &[c],
                priority: &[i as u64],
                key: None,
                velocity: &[[1.0, 0.0]],
                time: &[0.0],
                slow: &[false],
            });
        }
        assert_eq!(store.len(), 3);
        assert_eq!(store.bounds(), Some((0, i64::MIN, 0, i64::MAX)));
    }

    #[test]
    fn far_apart_and_growing_cells_keep_their_own_samples() {
        // near cells go through the dense index, far ones through the hash map only
        let keys = [
            (0i64, 0i64),
            (1, 1),
            (-5, 3),
            (1_000_000_000, 7),
            (2, 2),
            (-5, 3),
        ];
        let mut store = CellStore::new(4, KeyKind::Priority);
        for (i, &(r, c)) in keys.iter().enumerate() {
            store.ingest(&Chunk {
                rows: &[r],
                cols: &[c],
                priority: &[i as u64],
                key: None,
                velocity: &[[i as f64, 0.0]],
                time: &[0.0],
                slow: &[false],
            });
        }
        assert_eq!(store.len(), 5);
        assert_eq!(store.bounds(), Some((-5, 0, 1_000_000_000, 7)));
        let mut v = Vec::new();
        let dirty = store.take_dirty(|s| v.push(s.velocity[0]));
        assert_eq!(
            dirty.cells,
            vec![(0, 0), (1, 1), (-5, 3), (1_000_000_000, 7), (2, 2)]
        );
        assert_eq!(dirty.offsets, vec![0, 1, 2, 4, 5, 6]);
        assert_eq!(v, vec![0.0, 1.0, 2.0, 5.0, 3.0, 4.0]);
    }
}
