//! Per-particle maps that go parallel only when the work pays for waking rayon's pool.

use rayon::prelude::*;

/// Below this many units of work (particles x observations) one thread is faster than
/// waking the pool, and it leaves the other core to a second experiment process.
const PARALLEL_MIN: usize = 100_000;

/// `f` over `items`, in order; on rayon's pool when `items.len() * per_item` is large.
pub fn map_items<T: Sync, F: Fn(&T) -> f64 + Sync + Send>(
    items: &[T],
    per_item: usize,
    f: F,
) -> Vec<f64> {
    if items.len() * per_item < PARALLEL_MIN {
        items.iter().map(f).collect()
    } else {
        items.par_iter().map(f).collect()
    }
}
