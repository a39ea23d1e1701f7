//! Many frames, or blocks of one large image, over rayon.
//!
//! The contingency table is additive: tables of disjoint pixel blocks sum to the
//! table of the whole. So a frame set is cut into work units (whole frames when
//! there are enough of them to keep every thread busy, otherwise blocks of each
//! frame), each unit is counted into a table reused by the worker, and the partial
//! tables of one frame are merged when it is finished. Results come out in frame
//! order, so they never depend on scheduling.

use std::any::Any;
use std::ops::Range;
use std::sync::{Arc, Mutex};

use rayon::prelude::*;

use crate::table::{count_pairs, finish, Contingency, Footprint, Label, PairTable};

/// One image pair: equal-length label slices and an optional mask of the same length.
#[derive(Clone, Copy)]
pub struct FramePair<'a, T> {
    pub a: &'a [T],
    pub b: &'a [T],
    pub mask: Option<&'a [bool]>,
}

/// The (label in A, label in B, count) triples of one frame or block, unsorted.
type RawTable<T> = Vec<(T, T, u64)>;

/// Below this many pixels a block is not worth its own task.
const MIN_BLOCK: usize = 1 << 16;

fn units(frames: &[FramePair<'_, impl Sized>], threads: usize) -> Vec<(usize, Range<usize>)> {
    let want = 2 * threads;
    let mut out = Vec::new();
    for (f, fr) in frames.iter().enumerate() {
        let n = fr.a.len();
        let pieces = if threads == 1 || frames.len() >= want {
            1
        } else {
            want.div_ceil(frames.len()).min(n / MIN_BLOCK).max(1)
        };
        let step = n.div_ceil(pieces).max(1);
        let mut start = 0;
        loop {
            let end = (start + step).min(n);
            out.push((f, start..end));
            start = end;
            if start >= n {
                break;
            }
        }
    }
    out
}

/// Tables of every frame pair, in frame order.
pub fn contingency_frames<T: Label>(
    frames: &[FramePair<'_, T>],
    ignore_a: &[T],
    ignore_b: &[T],
    threads: usize,
) -> Vec<Contingency<T>> {
    let threads = threads.max(1);
    let work = units(frames, threads);
    let count_unit = |table: &mut Pooled<T::Table>, (f, r): &(usize, Range<usize>)| {
        let table = table.get();
        let fr = &frames[*f];
        count_pairs(
            &fr.a[r.clone()],
            &fr.b[r.clone()],
            fr.mask.map(|m| &m[r.clone()]),
            table,
        );
        let mut raw = Vec::new();
        table.drain_into(&mut raw);
        (*f, raw)
    };
    if threads == 1 {
        let mut table = Pooled::take();
        let mut out: Vec<Vec<(T, T, u64)>> = vec![Vec::new(); frames.len()];
        for u in &work {
            let (f, raw) = count_unit(&mut table, u);
            out[f].extend(raw);
        }
        return out
            .into_iter()
            .map(|raw| finish(raw, ignore_a, ignore_b))
            .collect();
    }
    pool(threads).install(|| {
        let raws: Vec<(usize, RawTable<T>)> =
            work.par_iter().map_init(Pooled::take, count_unit).collect();
        // Units are in frame order: gather each frame's partial tables.
        let mut per_frame: Vec<Vec<(T, T, u64)>> = (0..frames.len()).map(|_| Vec::new()).collect();
        for (f, raw) in raws {
            if per_frame[f].is_empty() {
                per_frame[f] = raw;
            } else {
                per_frame[f].extend(raw);
            }
        }
        per_frame
            .into_par_iter()
            .map(|raw| finish(raw, ignore_a, ignore_b))
            .collect()
    })
}

/// Tables kept between calls. A grown table's memory has already been touched, and
/// touching fresh memory is slow (page faults), so reusing tables beats allocating
/// them per call. The pool keeps a few, none larger than `KEPT_BYTES`.
static TABLES: Mutex<Vec<Box<dyn Any + Send>>> = Mutex::new(Vec::new());
/// Tables kept at most (two per thread of a small machine is plenty).
const KEPT_TABLES: usize = 8;
/// A table larger than this goes back to the allocator rather than sit in the pool.
const KEPT_BYTES: usize = 64 << 20;

/// A table leased from `TABLES`, handed back when dropped.
struct Pooled<P: PairTableAny>(Option<P>);

/// What the pool needs of a table.
trait PairTableAny: Any + Send + Default {
    fn footprint(&self) -> usize;
}

impl<P: Any + Send + Default + Footprint> PairTableAny for P {
    fn footprint(&self) -> usize {
        Footprint::bytes(self)
    }
}

impl<P: PairTableAny> Pooled<P> {
    fn take() -> Self {
        let mut kept = TABLES.lock().unwrap_or_else(|e| e.into_inner());
        let found = kept.iter().position(|t| t.is::<P>());
        let table = found
            .and_then(|k| kept.swap_remove(k).downcast::<P>().ok())
            .map_or_else(P::default, |t| *t);
        Pooled(Some(table))
    }

    fn get(&mut self) -> &mut P {
        self.0.get_or_insert_with(P::default)
    }
}

impl<P: PairTableAny> Drop for Pooled<P> {
    fn drop(&mut self) {
        // A table dropped while unwinding may hold counts: never reuse it.
        if std::thread::panicking() {
            return;
        }
        if let Some(table) = self.0.take() {
            let mut kept = TABLES.lock().unwrap_or_else(|e| e.into_inner());
            if kept.len() < KEPT_TABLES && table.footprint() <= KEPT_BYTES {
                kept.push(Box::new(table));
            }
        }
    }
}

/// A rayon pool per thread count, built on first use and rebuilt in a forked child
/// (a pool's threads do not survive `fork`).
fn pool(threads: usize) -> Arc<rayon::ThreadPool> {
    static POOLS: Mutex<Vec<(u32, usize, Arc<rayon::ThreadPool>)>> = Mutex::new(Vec::new());
    let pid = std::process::id();
    let mut pools = POOLS.lock().unwrap_or_else(|e| e.into_inner());
    pools.retain(|(p, _, _)| *p == pid);
    if let Some((_, _, p)) = pools.iter().find(|(_, n, _)| *n == threads) {
        return p.clone();
    }
    let p = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("segconsist-{i}"))
            .build()
            .expect("cannot start worker threads"),
    );
    pools.push((pid, threads, p.clone()));
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::table::contingency;

    #[test]
    fn split_and_parallel_equal_single_thread() {
        // Big enough that one frame is cut into blocks.
        let n = 5 * MIN_BLOCK + 123;
        let a: Vec<u32> = (0..n).map(|i| ((i / 97) % 13) as u32 * 1_000_003).collect();
        let b: Vec<u32> = (0..n).map(|i| ((i / 61) % 7) as u32).collect();
        let m: Vec<bool> = (0..n).map(|i| i % 1001 != 0).collect();
        let one = [FramePair {
            a: &a,
            b: &b,
            mask: Some(&m),
        }];
        let want = contingency(&a, &b, Some(&m), &[0], &[]);
        for threads in [1, 2, 3, 8] {
            let got = contingency_frames(&one, &[0], &[], threads);
            assert_eq!(got, vec![want.clone()], "threads={threads}");
        }
        let many: Vec<_> = (0..9)
            .map(|k| FramePair {
                a: &a[k..],
                b: &b[k..],
                mask: None,
            })
            .collect();
        let serial = contingency_frames(&many, &[], &[], 1);
        assert_eq!(contingency_frames(&many, &[], &[], 2), serial);
        assert_eq!(serial[3], contingency(&a[3..], &b[3..], None, &[], &[]));
        // Unmasked, split into blocks.
        let rows = [FramePair {
            a: &a[..n / 100 * 100],
            b: &b[..n / 100 * 100],
            mask: None,
        }];
        let want = contingency(rows[0].a, rows[0].b, None, &[], &[]);
        for threads in [1, 2, 3] {
            assert_eq!(
                contingency_frames(&rows, &[], &[], threads),
                vec![want.clone()]
            );
        }
    }

    #[test]
    fn empty_frames_give_empty_tables() {
        let e: [u16; 0] = [];
        let frames = [FramePair {
            a: &e[..],
            b: &e[..],
            mask: None,
        }; 3];
        let got = contingency_frames(&frames, &[], &[], 2);
        assert_eq!(got.len(), 3);
        assert!(got
            .iter()
            .all(|c| c.counts.is_empty() && c.labels_a.is_empty()));
    }
}
