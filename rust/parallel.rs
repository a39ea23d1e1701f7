//! Many frames, or blocks of one large image, over a few threads.
//!
//! The contingency table is additive: tables of disjoint pixel blocks sum to the
//! table of the whole. So a frame set is cut into work units (whole frames, or
//! blocks of a frame when there are fewer frames than workers, and never more than
//! `MAX_UNIT` pixels so that an interruption is seen soon), workers take units in
//! order from a shared counter, each counts into its own table and hands back the
//! partial table of a frame when it moves on to another. The partial tables of a
//! frame are merged when it is finished, and results come out in frame order, so
//! they never depend on scheduling.
//!
//! The calling thread is one of the workers: it also polls `interrupted` between
//! units and stops every worker when that says so. The number of workers follows the
//! work (`MIN_WORK` pixels each at least), not only `threads`, so that small inputs
//! do not pay for waking threads they cannot use.

use std::any::Any;
use std::fmt;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use crate::finish::by_sort_on;
use crate::radix::SPLIT_FROM;
use crate::strategy::{plan, Appended, DenseCounts, Plan, Strategy};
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

/// The most threads one call may ask for. More than the cores cannot make a call faster,
/// and every thread costs memory (its stack) whether it finds work or not.
pub const MAX_THREADS: usize = 1024;

/// Below this many pixels a block of a frame is not worth its own unit.
const MIN_BLOCK: usize = 1 << 16;
/// Pixels per cell below which a frame counted densely pixel by pixel is not split between
/// workers (`counting_workers`).
const DENSE_SPLIT_PIXELS: u64 = 256;
/// No unit is longer than this, so that workers see an interruption within a few
/// milliseconds (a unit of the slowest input, random noise, takes ~20 ms).
const MAX_UNIT: usize = 1 << 20;
/// Pixels of work that pay for one more worker (waking a thread and merging its table).
const MIN_WORK: usize = 1 << 17;
/// Work of counting (`Plan::work`, in pixel reads: ~1 ms on one core) that pays for one more
/// counting worker. Waking a thread, handing back and merging its partial table and sorting
/// the merged one cost a few hundred microseconds on a frame: a 576x768 frame of long runs
/// (0.5 M pixel reads of work) counts faster on one worker than on two, a 1024² frame of
/// 14,000 pairs (6 M) or a 512² slice of a crowded volume (2.3 M) faster on two.
const MIN_COUNT_WORK: usize = 1 << 20;

/// Why a call gave no tables.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Error {
    /// `threads` is 0 or above `MAX_THREADS`.
    Threads(usize),
    /// The worker threads could not be started (the system refused a thread).
    Spawn { threads: usize, reason: String },
    /// `interrupted` said so; no table is returned.
    Interrupted,
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Threads(n) => write!(
                f,
                "threads must be between 1 and {MAX_THREADS}, got {n} (more threads than cores \
                 cannot make the count faster)"
            ),
            Error::Spawn { threads, reason } => {
                write!(f, "cannot start {threads} worker threads: {reason}")
            }
            Error::Interrupted => write!(f, "interrupted"),
        }
    }
}

impl std::error::Error for Error {}

/// A work unit: a block of one frame.
struct Unit {
    frame: usize,
    range: Range<usize>,
}

/// The units of `frames` for `workers` workers, in frame order.
fn units(frames: &[FramePair<'_, impl Sized>], workers: usize) -> Vec<Unit> {
    // A few units per worker keep them all busy to the end when units differ in speed.
    let want = 4 * workers;
    let mut out = Vec::new();
    for (f, fr) in frames.iter().enumerate() {
        let n = fr.a.len();
        let mut pieces = n.div_ceil(MAX_UNIT);
        if workers > 1 && frames.len() < want {
            pieces = pieces.max(want.div_ceil(frames.len()).min(n / MIN_BLOCK));
        }
        let step = n.div_ceil(pieces.max(1)).max(1);
        let mut start = 0;
        loop {
            let end = (start + step).min(n);
            out.push(Unit {
                frame: f,
                range: start..end,
            });
            start = end;
            if start >= n {
                break;
            }
        }
    }
    out
}

/// Workers worth starting for `pixels` of work in `jobs` units, at most `threads`.
fn workers_for(pixels: usize, jobs: usize, threads: usize) -> usize {
    threads.min(jobs).min(pixels / MIN_WORK).max(1)
}

/// Workers worth starting to count `frames` as `plans` say, at most `threads`: one per
/// `MIN_COUNT_WORK` of work, so that a frame too small to split is counted on the caller.
fn counting_workers<T>(frames: &[FramePair<'_, T>], plans: &[Plan], threads: usize) -> usize {
    // A frame counted densely pixel by pixel splits badly where its cells are many for its
    // pixels: each further worker's table is emptied and merged by a sort, which costs about
    // what that worker saved (noise of 256 labels a side, 65,536 cells for 4 M pixels, ran at
    // 0.7-0.9x one worker on two). Fewer such frames than threads are counted on one.
    let splits_badly = |(f, p): (&FramePair<'_, T>, &Plan)| {
        p.strategy == Strategy::Dense
            && p.per_pixel
            && (f.a.len() as u64) < DENSE_SPLIT_PIXELS * p.range.cells()
    };
    if frames.len() < threads && frames.iter().zip(plans).all(splits_badly) {
        return 1;
    }
    let work: usize = frames
        .iter()
        .zip(plans)
        .map(|(f, p)| p.work(f.a.len()))
        .fold(0, usize::saturating_add);
    // The jobs there are to share: a frame the sort strategy counts is one, its finish, or
    // two where it is the call's only frame and large, since its passes then split in two
    // (`finish::by_sort_on`); any other frame is its units.
    let sorted = |f: usize| plans[f].strategy == Strategy::Sort;
    let sort_jobs = |f: usize| 1 + usize::from(splits_its_sort(frames, f));
    let jobs = units(frames, threads)
        .iter()
        .filter(|u| !sorted(u.frame))
        .count()
        + (0..frames.len())
            .filter(|&f| sorted(f))
            .map(sort_jobs)
            .sum::<usize>();
    threads.min(jobs).min(work / MIN_COUNT_WORK).max(1)
}

/// Whether frame `f`, if the sort strategy counts it, shares its sort with a second worker:
/// where it is the only frame (more frames share the workers between them) and large enough
/// that a second thread pays for its waking.
fn splits_its_sort<T>(frames: &[FramePair<'_, T>], f: usize) -> bool {
    frames.len() == 1 && frames[f].a.len() >= SPLIT_FROM
}

/// Tables of every frame pair, in frame order, with up to `threads` workers (the
/// calling thread is one of them), each frame counted the way a look at it suggests.
/// `interrupted` is called on the calling thread between units; when it returns true the
/// call stops and returns `Error::Interrupted`.
pub fn contingency_frames<T: Label>(
    frames: &[FramePair<'_, T>],
    ignore_a: &[T],
    ignore_b: &[T],
    threads: usize,
    interrupted: &mut dyn FnMut() -> bool,
) -> Result<Vec<Contingency<T>>, Error> {
    contingency_frames_with(
        frames,
        ignore_a,
        ignore_b,
        threads,
        Strategy::Auto,
        interrupted,
    )
    .map(|c| c.tables)
}

/// The tables of a call and the strategy that counted each.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Counted<T> {
    pub tables: Vec<Contingency<T>>,
    /// One per table, never `Strategy::Auto`.
    pub strategies: Vec<Strategy>,
}

/// What one worker counts with: a table per strategy (leased from the pool, so grown
/// tables are reused call after call), the frame it is on and the partial tables it has
/// handed back.
struct Worker<T: Label> {
    runs: Pooled<T::Table>,
    dense: Pooled<DenseCounts<T>>,
    frame: Option<usize>,
    done: Vec<(usize, RawTable<T>)>,
}

impl<T: Label> Worker<T> {
    fn new() -> Self {
        Worker {
            runs: Pooled::take(),
            dense: Pooled::take(),
            frame: None,
            done: Vec::new(),
        }
    }

    /// Hand back the partial table of the current frame, if any.
    fn hand_back(&mut self, plans: &[Plan]) {
        if let Some(f) = self.frame.take() {
            let raw = match plans[f].strategy {
                Strategy::Dense => drain(self.dense.get()),
                Strategy::Sort | Strategy::Runs | Strategy::Auto => drain(self.runs.get()),
            };
            self.done.push((f, raw));
        }
    }

    fn count(&mut self, frame: usize, pair: &FramePair<'_, T>, range: Range<usize>, plan: &Plan) {
        if self.frame != Some(frame) {
            self.frame = Some(frame);
            match plan.strategy {
                Strategy::Dense => self.dense.get().set_range(plan.range),
                Strategy::Sort | Strategy::Runs | Strategy::Auto => {}
            }
        }
        let (a, b) = (&pair.a[range.clone()], &pair.b[range.clone()]);
        let mask = pair.mask.map(|m| &m[range]);
        match plan.strategy {
            Strategy::Dense if plan.per_pixel => self.dense.get().count_pixels(a, b, mask),
            Strategy::Dense => count_pairs(a, b, mask, self.dense.get()),
            // Frames counted by sorting never reach a worker (they are counted whole by
            // their finish); runs would count them right all the same.
            Strategy::Sort | Strategy::Runs | Strategy::Auto => {
                count_pairs(a, b, mask, self.runs.get())
            }
        }
    }
}

/// `contingency_frames` with the strategy chosen by the caller (`Strategy::Auto`: per frame
/// from a look at it), saying which strategy counted each table.
pub fn contingency_frames_with<T: Label>(
    frames: &[FramePair<'_, T>],
    ignore_a: &[T],
    ignore_b: &[T],
    threads: usize,
    strategy: Strategy,
    interrupted: &mut dyn FnMut() -> bool,
) -> Result<Counted<T>, Error> {
    check_threads(threads)?;
    let threads = threads.min(usable_cores());
    let plans: Vec<Plan> = frames.iter().map(|f| plan(f.a, f.b, strategy)).collect();
    let workers = counting_workers(frames, &plans, threads);
    // Frames counted by sorting are counted whole by their finish (`finish::by_sort`).
    let by_sorting = |f: usize| plans[f].strategy == Strategy::Sort;
    let mut work = units(frames, workers);
    work.retain(|u| !by_sorting(u.frame));
    // The calling thread is a worker too: the pool supplies the others.
    let pool = if workers > 1 {
        Some(pool(workers - 1)?)
    } else {
        None
    };
    let pool = pool.as_deref().map(|p| (p, workers - 1));

    // Count: each worker keeps its tables and hands back a frame's partial table when
    // its next unit belongs to another frame (or at the end).
    let partials: Vec<Vec<(usize, RawTable<T>)>> = jobs(
        work.len(),
        pool,
        Order::Spans,
        interrupted,
        Worker::<T>::new,
        |w, j| {
            let u = &work[j];
            if w.frame.is_some_and(|f| f != u.frame) {
                w.hand_back(&plans);
            }
            w.count(u.frame, &frames[u.frame], u.range.clone(), &plans[u.frame]);
        },
        |mut w| {
            // Also after an interruption: a pooled table must go back empty.
            w.hand_back(&plans);
            w.done
        },
    )?;
    let per_frame: Vec<Mutex<RawTable<T>>> =
        (0..frames.len()).map(|_| Mutex::new(Vec::new())).collect();
    for (f, raw) in partials.into_iter().flatten() {
        let mut slot = per_frame[f].lock().unwrap_or_else(|e| e.into_inner());
        if slot.is_empty() {
            *slot = raw;
        } else {
            slot.extend(raw);
        }
    }

    // A frame that shares its sort is the only one: it is counted on the calling thread, the
    // pool's thread helping it.
    if let Some((pool, _)) = pool.filter(|_| by_sorting(0) && splits_its_sort(frames, 0)) {
        if interrupted() {
            return Err(Error::Interrupted);
        }
        return Ok(Counted {
            tables: vec![sorted_table(&frames[0], ignore_a, ignore_b, Some(pool))],
            strategies: vec![plans[0].strategy],
        });
    }
    // Finish every frame: sort, sum duplicates from the partial tables, marginals.
    let finished: Vec<Vec<(usize, Contingency<T>)>> = jobs(
        frames.len(),
        pool,
        Order::Shared,
        interrupted,
        Vec::new,
        |out, f| {
            let table = if by_sorting(f) {
                sorted_table(&frames[f], ignore_a, ignore_b, None)
            } else {
                let mut slot = per_frame[f].lock().unwrap_or_else(|e| e.into_inner());
                finish(std::mem::take(&mut *slot), ignore_a, ignore_b)
            };
            out.push((f, table));
        },
        |out| out,
    )?;
    let mut tables: Vec<Option<Contingency<T>>> = (0..frames.len()).map(|_| None).collect();
    for (f, c) in finished.into_iter().flatten() {
        tables[f] = Some(c);
    }
    Ok(Counted {
        tables: tables.into_iter().map(Option::unwrap_or_default).collect(),
        strategies: plans.iter().map(|p| p.strategy).collect(),
    })
}

/// The table of a frame that the sort strategy counts: its pixels' keys sorted (with a
/// thread of `helper` where one is given), or, where the two label ranges need more than a
/// 64-bit key, its runs appended and finished.
fn sorted_table<T: Label>(
    pair: &FramePair<'_, T>,
    ignore_a: &[T],
    ignore_b: &[T],
    helper: Option<&rayon::ThreadPool>,
) -> Contingency<T> {
    by_sort_on(pair.a, pair.b, pair.mask, ignore_a, ignore_b, helper).unwrap_or_else(|| {
        let mut runs = Appended::default();
        runs.expect(pair.a.len());
        count_pairs(pair.a, pair.b, pair.mask, &mut runs);
        finish(drain(&mut runs), ignore_a, ignore_b)
    })
}

fn drain<T, P: PairTable<T>>(table: &mut P) -> RawTable<T> {
    let mut raw = Vec::new();
    table.drain_into(&mut raw);
    raw
}

/// How workers take the jobs `0..n`.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Order {
    /// From one counter: every worker takes the next job, so its jobs come in increasing order.
    Shared,
    /// From one contiguous span of the jobs per worker, front first; a worker whose span is
    /// done takes the last job of the span with the most left. So a worker's units of a large
    /// frame are neighbours, and its table holds the pairs of one part of the frame (not of
    /// all of it, as with jobs taken in turns): two workers' tables together are the size of
    /// one, and both stay in the shared cache.
    Spans,
}

/// The jobs left, as `Order` hands them out.
enum Queue {
    Shared(AtomicUsize, usize),
    Spans(Vec<Mutex<Range<usize>>>),
}

impl Queue {
    fn new(n: usize, workers: usize, order: Order) -> Self {
        match order {
            Order::Shared => Queue::Shared(AtomicUsize::new(0), n),
            Order::Spans => Queue::Spans(
                (0..workers)
                    .map(|w| Mutex::new(n * w / workers..n * (w + 1) / workers))
                    .collect(),
            ),
        }
    }

    /// The next job of `worker`, if any is left.
    fn next(&self, worker: usize) -> Option<usize> {
        match self {
            Queue::Shared(next, n) => Some(next.fetch_add(1, Ordering::Relaxed)).filter(|j| j < n),
            Queue::Spans(spans) => {
                let lock =
                    |s: &Mutex<Range<usize>>| s.lock().unwrap_or_else(|e| e.into_inner()).clone();
                let own = &spans[worker % spans.len()];
                if let Some(j) = own.lock().unwrap_or_else(|e| e.into_inner()).next() {
                    return Some(j);
                }
                // Steal from the back of the fullest span; spans only shrink, so a span seen
                // empty stays empty and the loop ends.
                loop {
                    let fullest = spans.iter().max_by_key(|s| lock(s).len())?;
                    let mut span = fullest.lock().unwrap_or_else(|e| e.into_inner());
                    if span.is_empty() {
                        return None;
                    }
                    if let Some(j) = span.next_back() {
                        return Some(j);
                    }
                }
            }
        }
    }
}

/// Run jobs `0..n` on the calling thread and, with `(pool, k)`, on `k` threads of
/// the pool too, taken in `order`. Each worker builds its state with `init`, runs `step` on
/// the jobs it takes and ends with `end`; the results come back one per worker. The calling
/// thread asks `interrupted` before each of its jobs; once it says so, every worker stops
/// taking jobs and the call returns `Error::Interrupted`.
fn jobs<S, R: Send>(
    n: usize,
    pool: Option<(&rayon::ThreadPool, usize)>,
    order: Order,
    interrupted: &mut dyn FnMut() -> bool,
    init: impl Fn() -> S + Sync,
    step: impl Fn(&mut S, usize) + Sync,
    end: impl Fn(S) -> R + Sync,
) -> Result<Vec<R>, Error> {
    let helpers = pool.map_or(0, |(_, k)| k);
    let queue = Queue::new(n, helpers + 1, order);
    let stop = AtomicBool::new(false);
    let results: Mutex<Vec<R>> = Mutex::new(Vec::new());
    let work = |worker: usize, check: &mut dyn FnMut() -> bool| {
        let mut state = init();
        while !stop.load(Ordering::Relaxed) {
            if check() {
                stop.store(true, Ordering::Relaxed);
                break;
            }
            let Some(j) = queue.next(worker) else {
                break;
            };
            step(&mut state, j);
        }
        let r = end(state);
        results.lock().unwrap_or_else(|e| e.into_inner()).push(r);
    };
    match pool {
        None => work(0, interrupted),
        Some((pool, helpers)) => pool.in_place_scope(|s| {
            let work = &work;
            for w in 1..=helpers {
                s.spawn(move |_| work(w, &mut || false));
            }
            work(0, interrupted);
        }),
    }
    if stop.load(Ordering::Relaxed) {
        return Err(Error::Interrupted);
    }
    Ok(results.into_inner().unwrap_or_else(|e| e.into_inner()))
}

/// Run `a` and `b`, on the calling thread and a thread of `helper` at once where one is
/// given, else one after the other.
pub(crate) fn both<A: Send, B: Send>(
    helper: Option<&rayon::ThreadPool>,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    let Some(pool) = helper else {
        return (a(), b());
    };
    let mut second = None;
    let first = pool.in_place_scope(|s| {
        s.spawn(|_| second = Some(b()));
        a()
    });
    (first, second.expect("the scope waits for its spawned job"))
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

/// Results of `work(state, k)` for the jobs `k` in `0..n`, in job order, on the one pool:
/// the decoders and the boundary measure run here. The workers (the calling thread is one)
/// are at most `threads`, the jobs, the cores this process may use, and one per `MIN_WORK`
/// of the `pixels` the jobs hold in all, so a call starts no thread its work cannot use.
/// Each worker makes its state once with `init` and takes jobs in increasing order.
pub fn map_jobs<S, R: Send>(
    n: usize,
    pixels: usize,
    threads: usize,
    init: impl Fn() -> S + Sync,
    work: impl Fn(&mut S, usize) -> R + Sync,
) -> Result<Vec<R>, Error> {
    check_threads(threads)?;
    let workers = workers_for(pixels, n, threads.min(usable_cores()));
    let pool = if workers > 1 {
        Some(pool(workers - 1)?)
    } else {
        None
    };
    let done: Vec<Vec<(usize, R)>> = jobs(
        n,
        pool.as_deref().map(|p| (p, workers - 1)),
        Order::Shared,
        &mut || false,
        || (init(), Vec::new()),
        |(state, out), k| out.push((k, work(state, k))),
        |(_, out)| out,
    )?;
    // Each worker's results are in job order: put them in their places.
    let mut slots: Vec<Option<R>> = (0..n).map(|_| None).collect();
    for (k, r) in done.into_iter().flatten() {
        slots[k] = Some(r);
    }
    Ok(slots.into_iter().flatten().collect())
}

/// The cores this process may run on: its CPU affinity where the OS reports one (as
/// `segconsist.overlap.usable_cores` reads it), else what the standard library says. Read
/// at every call, which costs a system call: affinity can change while a process runs.
pub fn usable_cores() -> usize {
    #[cfg(test)]
    if let Some(n) = tests::CORES.with(|c| c.get()) {
        return n;
    }
    affinity().unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

#[cfg(target_os = "linux")]
fn affinity() -> Option<usize> {
    // SAFETY: `set` is a plain bit set that sched_getaffinity fills for this process (pid
    // 0); its size is passed, and CPU_COUNT only reads it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return None;
        }
        usize::try_from(libc::CPU_COUNT(&set))
            .ok()
            .filter(|&n| n > 0)
    }
}

#[cfg(not(target_os = "linux"))]
fn affinity() -> Option<usize> {
    None
}

/// `threads` if it is a thread count any of the crate's parallel calls accepts (1 to
/// `MAX_THREADS`), the same bound for counting, decoding and the boundary measure.
pub fn check_threads(threads: usize) -> Result<usize, Error> {
    if threads == 0 || threads > MAX_THREADS {
        return Err(Error::Threads(threads));
    }
    Ok(threads)
}

/// The one pool of worker threads, grown when a call needs more threads than it has
/// (the smaller pool's threads then exit) and rebuilt in a forked child (a pool's
/// threads do not survive `fork`). So the threads alive never exceed the most any
/// call used, whatever the sequence of `threads` values.
fn pool(threads: usize) -> Result<Arc<rayon::ThreadPool>, Error> {
    static POOL: Mutex<Option<(u32, Arc<rayon::ThreadPool>)>> = Mutex::new(None);
    let pid = std::process::id();
    let mut kept = POOL.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((p, pool)) = kept.as_ref() {
        if *p == pid && pool.current_num_threads() >= threads {
            return Ok(pool.clone());
        }
    }
    // Drop the old pool first, so that its threads and the new ones never add up.
    let size = threads.max(kept.as_ref().map_or(0, |(p, pool)| {
        if *p == pid {
            pool.current_num_threads()
        } else {
            0
        }
    }));
    *kept = None;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(size)
        .thread_name(|i| format!("segconsist-{i}"))
        .build()
        .map_err(|e| Error::Spawn {
            threads: size,
            reason: e.to_string(),
        })?;
    let pool = Arc::new(pool);
    *kept = Some((pid, pool.clone()));
    Ok(pool)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::table::contingency;
    use std::cell::Cell;

    thread_local! {
        /// `usable_cores` on this test's thread: a test that checks how work is spread over
        /// more workers than the machine has cores sets it.
        pub(super) static CORES: Cell<Option<usize>> = const { Cell::new(None) };
    }

    fn count<T: Label>(
        frames: &[FramePair<'_, T>],
        ignore_a: &[T],
        ignore_b: &[T],
        threads: usize,
    ) -> Vec<Contingency<T>> {
        contingency_frames(frames, ignore_a, ignore_b, threads, &mut || false).unwrap()
    }

    #[test]
    fn a_lone_frame_sorted_on_two_workers_equals_one() {
        // Noise, every pixel a new pair: the sort strategy, and one frame large enough that
        // its sort is shared with the pool's thread. Two frames are not split (each is a job).
        CORES.with(|c| c.set(Some(2)));
        let mut x = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u32
        };
        let n = SPLIT_FROM + 999;
        let a: Vec<u32> = (0..n).map(|_| next()).collect();
        let b: Vec<u32> = (0..n).map(|_| next() % 50_000).collect();
        let frame = FramePair {
            a: &a,
            b: &b,
            mask: None,
        };
        let plans = [plan(&a, &b, Strategy::Auto)];
        assert_eq!(plans[0].strategy, Strategy::Sort);
        assert!(splits_its_sort(&[frame], 0) && !splits_its_sort(&[frame, frame], 0));
        assert_eq!(counting_workers(&[frame], &plans, 2), 2);
        let want = contingency(&a, &b, None, &[7], &[]);
        for threads in [1, 2] {
            assert_eq!(count(&[frame], &[7], &[], threads), vec![want.clone()]);
        }
        let mut asked = false;
        let stopped = contingency_frames(&[frame], &[], &[], 2, &mut || {
            asked = true;
            true
        });
        assert!(asked && stopped == Err(Error::Interrupted));
    }

    #[test]
    fn split_and_parallel_equal_single_thread() {
        // More workers than a small machine's cores, to see partial tables merged.
        CORES.with(|c| c.set(Some(8)));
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
            let got = count(&one, &[0], &[], threads);
            assert_eq!(got, vec![want.clone()], "threads={threads}");
        }
        let many: Vec<_> = (0..9)
            .map(|k| FramePair {
                a: &a[k..],
                b: &b[k..],
                mask: None,
            })
            .collect();
        let serial = count(&many, &[], &[], 1);
        assert_eq!(count(&many, &[], &[], 2), serial);
        assert_eq!(serial[3], contingency(&a[3..], &b[3..], None, &[], &[]));
        // Unmasked, split into blocks.
        let rows = [FramePair {
            a: &a[..n / 100 * 100],
            b: &b[..n / 100 * 100],
            mask: None,
        }];
        let want = contingency(rows[0].a, rows[0].b, None, &[], &[]);
        for threads in [1, 2, 3] {
            assert_eq!(count(&rows, &[], &[], threads), vec![want.clone()]);
        }
    }

    #[test]
    fn spans_hand_each_worker_neighbouring_jobs_then_the_rest() {
        let q = Queue::new(10, 2, Order::Spans);
        // Worker 1's span is 5..10, taken from the front.
        assert_eq!((q.next(1), q.next(1)), (Some(5), Some(6)));
        // Worker 0 takes 0..5, then steals from the back of the fullest span.
        let mine: Vec<_> = (0..5).map(|_| q.next(0).unwrap()).collect();
        assert_eq!(mine, vec![0, 1, 2, 3, 4]);
        assert_eq!(q.next(0), Some(9));
        assert_eq!((q.next(1), q.next(1), q.next(0)), (Some(7), Some(8), None));
        assert_eq!(q.next(1), None);
        // Every job exactly once whatever the interleaving, with more workers than jobs too.
        for (n, workers) in [(0, 1), (1, 3), (7, 3), (100, 4)] {
            let q = Queue::new(n, workers, Order::Spans);
            let mut seen: Vec<usize> = std::iter::from_fn(|| {
                (0..workers)
                    .map(|w| q.next(w))
                    .find(Option::is_some)
                    .flatten()
            })
            .collect();
            seen.sort_unstable();
            assert_eq!(seen, (0..n).collect::<Vec<_>>(), "n={n} workers={workers}");
        }
    }

    #[test]
    fn counting_workers_follow_the_work_of_the_plan() {
        CORES.with(|c| c.set(Some(8)));
        // A 576x768 frame of long runs (the traffic frames): too little work for two.
        let (h, w) = (576, 768);
        let a: Vec<u16> = (0..h * w).map(|i| ((i % w) / 50) as u16).collect();
        let b: Vec<u16> = (0..h * w).map(|i| ((i / w) / 40) as u16).collect();
        let one = [FramePair {
            a: &a,
            b: &b,
            mask: None,
        }];
        let plans: Vec<Plan> = one.iter().map(|f| plan(f.a, f.b, Strategy::Auto)).collect();
        assert!(plans[0].work(a.len()) < 2 * MIN_COUNT_WORK);
        assert_eq!(counting_workers(&one, &plans, 2), 1);
        // Four such frames, or one frame of short runs, pay for a second worker.
        let four = [one[0]; 4];
        assert_eq!(counting_workers(&four, &[plans[0]; 4], 2), 2);
        let short: Vec<u32> = (0..h * w).map(|i| (i / 3) as u32).collect();
        let crowded = [FramePair {
            a: &short,
            b: &short,
            mask: None,
        }];
        let p = plan(&short, &short, Strategy::Runs);
        assert!(p.starts_per_kpx > 300, "{}", p.starts_per_kpx);
        assert_eq!(counting_workers(&crowded, &[p], 2), 2);
        // A frame counted pixel by pixel into 65,536 dense cells: too few pixels per cell
        // to split (merging the second table costs what it saves); 16 cells: split.
        let noise = vec![0u32; 1 << 21];
        let dense_noise = [FramePair {
            a: &noise,
            b: &noise,
            mask: None,
        }];
        let grid = |side: u64| Plan {
            strategy: Strategy::Dense,
            range: crate::strategy::KeyRange {
                min_a: 0,
                max_a: side - 1,
                min_b: 0,
                max_b: side - 1,
            },
            per_pixel: true,
            starts_per_kpx: 1024,
        };
        assert_eq!(counting_workers(&dense_noise, &[grid(256)], 2), 1);
        assert_eq!(counting_workers(&dense_noise, &[grid(4)], 2), 2);
        // Frames counted by sorting: one worker a frame, whatever their work, but two for a
        // lone frame large enough to share its sort.
        let sort = Plan {
            strategy: Strategy::Sort,
            ..grid(256)
        };
        assert!(sort.work(noise.len()) > 4 * MIN_COUNT_WORK);
        assert_eq!(counting_workers(&dense_noise, &[sort], 2), 2);
        assert_eq!(counting_workers(&dense_noise, &[sort], 4), 2);
        let two = [dense_noise[0]; 2];
        assert_eq!(counting_workers(&two, &[sort; 2], 4), 2);
        let small = [FramePair {
            a: &noise[..SPLIT_FROM - 1],
            b: &noise[..SPLIT_FROM - 1],
            mask: None,
        }];
        assert!(sort.work(small[0].a.len()) > 2 * MIN_COUNT_WORK);
        assert_eq!(counting_workers(&small, &[sort], 2), 1);
        // The boundary: one worker below 2 x MIN_COUNT_WORK of work, two at it.
        let flat = vec![1u8; 2 * MIN_COUNT_WORK];
        let at = [FramePair {
            a: &flat,
            b: &flat,
            mask: None,
        }];
        let p = plan(&flat, &flat, Strategy::Runs);
        assert_eq!(
            p.work(flat.len()),
            2 * MIN_COUNT_WORK + 2 * MIN_COUNT_WORK / 1024 * 30
        );
        assert_eq!(counting_workers(&at, &[p], 2), 2);
        let below = [FramePair {
            a: &flat[..MIN_COUNT_WORK],
            b: &flat[..MIN_COUNT_WORK],
            mask: None,
        }];
        assert_eq!(counting_workers(&below, &[p], 2), 1);
        // Whatever the workers, the tables are the same.
        for threads in [1, 2] {
            assert_eq!(
                count(&crowded, &[], &[], threads),
                vec![contingency(&short, &short, None, &[], &[])]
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
        let got = count(&frames, &[], &[], 2);
        assert_eq!(got.len(), 3);
        assert!(got
            .iter()
            .all(|c| c.counts.is_empty() && c.labels_a.is_empty()));
    }

    #[test]
    fn threads_out_of_bounds_is_an_error_not_a_panic() {
        let a = [1u16, 2, 3];
        let one = [FramePair {
            a: &a,
            b: &a,
            mask: None,
        }];
        for threads in [0, MAX_THREADS + 1, usize::MAX] {
            let got = contingency_frames(&one, &[], &[], threads, &mut || false);
            assert_eq!(got, Err(Error::Threads(threads)));
            assert!(got.unwrap_err().to_string().contains("1024"));
        }
        assert!(contingency_frames(&one, &[], &[], MAX_THREADS, &mut || false).is_ok());
    }

    #[test]
    fn workers_follow_the_work() {
        // One small frame: one worker whatever `threads`; a large one: up to `threads`.
        assert_eq!(workers_for(1000, 1, 64), 1);
        assert_eq!(workers_for(3 * MIN_WORK, 12, 2), 2);
        assert_eq!(workers_for(3 * MIN_WORK, 12, 8), 3);
        assert_eq!(workers_for(100 * MIN_WORK, 2, 8), 2);
        let frame = vec![0u8; 5 * MAX_UNIT + 7];
        let fr = [FramePair {
            a: &frame,
            b: &frame,
            mask: None,
        }];
        // never more than MAX_UNIT pixels per unit, even on one thread
        let u = units(&fr, 1);
        assert_eq!(u.len(), 6);
        assert!(u.iter().all(|u| u.range.len() <= MAX_UNIT));
        assert_eq!(u.last().unwrap().range.end, frame.len());
    }

    #[test]
    fn an_interruption_stops_every_worker_and_gives_no_tables() {
        CORES.with(|c| c.set(Some(3)));
        let n = 4 * MAX_UNIT;
        let a: Vec<u32> = (0..n).map(|i| (i / 7) as u32).collect();
        let frames: Vec<_> = (0..6)
            .map(|_| FramePair {
                a: &a,
                b: &a,
                mask: None,
            })
            .collect();
        for threads in [1, 2, 3] {
            let mut calls = 0;
            let got = contingency_frames(&frames, &[], &[], threads, &mut || {
                calls += 1;
                calls > 3
            });
            assert_eq!(got, Err(Error::Interrupted), "threads={threads}");
            assert_eq!(calls, 4, "the caller stops at the first yes");
            // The pooled tables went back empty: the next call is right.
            let small = [frames[0]];
            assert_eq!(
                count(&small[..], &[], &[], threads),
                vec![contingency(&a, &a, None, &[], &[])]
            );
        }
    }

    #[test]
    fn pool_threads_stay_bounded_by_the_largest_call() {
        let a = vec![3u16; 64 * MIN_WORK];
        let one = [FramePair {
            a: &a,
            b: &a,
            mask: None,
        }];
        for threads in 2..=12 {
            count(&one, &[], &[], threads);
            let size = pool(1).unwrap().current_num_threads();
            assert!(size <= 11, "threads={threads}: a pool of {size}");
        }
    }

    /// The distinct threads that ran `map_jobs`'s jobs, and its results.
    fn threads_of_map_jobs(n: usize, pixels: usize, threads: usize) -> (usize, Vec<usize>) {
        let ids = Mutex::new(std::collections::BTreeSet::new());
        let got = map_jobs(n, pixels, threads, Vec::new, |seen: &mut Vec<usize>, k| {
            ids.lock()
                .unwrap()
                .insert(format!("{:?}", std::thread::current().id()));
            // Long enough that a helper wakes before the caller has taken every job.
            std::thread::sleep(std::time::Duration::from_millis(5));
            seen.push(k);
            // Each worker sees its jobs in increasing order.
            assert!(seen.windows(2).all(|w| w[0] < w[1]));
            k * k
        })
        .unwrap();
        let n_ids = ids.lock().unwrap().len();
        (n_ids, got)
    }

    #[test]
    fn map_jobs_keeps_job_order_and_caps_workers_by_work_and_cores() {
        let want: Vec<usize> = (0..40).map(|k| k * k).collect();
        CORES.with(|c| c.set(Some(3)));
        let (n_ids, got) = threads_of_map_jobs(40, 40 * MIN_WORK, 8);
        assert_eq!(got, want);
        assert_eq!(n_ids, 3, "three cores: the caller and two helpers");
        // The cores this process may use bound the workers whatever `threads` asks.
        CORES.with(|c| c.set(Some(2)));
        let (n_ids, got) = threads_of_map_jobs(40, 40 * MIN_WORK, MAX_THREADS);
        assert_eq!(got, want);
        assert!(n_ids <= 2, "{n_ids} threads for two cores");
        // So do the jobs and the pixels: three small files are decoded on the caller.
        CORES.with(|c| c.set(Some(8)));
        assert_eq!(threads_of_map_jobs(3, 3 * 1000, MAX_THREADS).0, 1);
        assert!(threads_of_map_jobs(2, 2 * MIN_WORK, MAX_THREADS).0 <= 2);
        assert_eq!(threads_of_map_jobs(0, 0, 4), (0, vec![]));
        assert!(matches!(
            map_jobs(3, 0, 0, || (), |_, k| k),
            Err(Error::Threads(0))
        ));
        assert!(usable_cores_of_this_process() >= 1);
    }

    fn usable_cores_of_this_process() -> usize {
        CORES.with(|c| c.set(None));
        usable_cores()
    }

    #[test]
    fn helpers_take_jobs_beside_the_caller() {
        // Jobs long enough that a helper wakes before the caller has taken them all.
        let p = pool(2).unwrap();
        let ids = Mutex::new(std::collections::BTreeSet::new());
        let got = jobs(
            40,
            Some((&p, 2)),
            Order::Shared,
            &mut || false,
            || (),
            |_, _| {
                ids.lock()
                    .unwrap()
                    .insert(format!("{:?}", std::thread::current().id()));
                std::thread::sleep(std::time::Duration::from_millis(5));
            },
            |_| 1,
        )
        .unwrap();
        assert_eq!(got.iter().sum::<i32>(), 3, "one result per worker");
        assert_eq!(
            ids.lock().unwrap().len(),
            3,
            "the caller and both helpers took jobs"
        );
    }
}
