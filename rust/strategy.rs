//! How one frame's table is counted, chosen from a cheap look at the frame.
//!
//! Three ways to count the same table:
//! - **runs**: runs of equal (a, b) along memory order, one lookup of the keyed pair hash per
//!   run (`table::HashTable`, or the 256 x 256 array for 8-bit labels). Best for few pairs and
//!   long runs: most pixels are skipped 64 bytes at a time.
//! - **dense**: both label ranges are small enough that every possible pair has a counter in
//!   an array of at most `DENSE_CELLS` (L2-sized): no hashing, no probing, and the cells come
//!   out already sorted, so the finish does not sort. Labels outside the range (the look sees
//!   a sample, not every pixel) are kept aside and sorted in with the rest.
//! - **sort**: each pixel's pair is packed into a key of the bits both label ranges need, the
//!   keys are radix sorted and each run of equal keys is a pair (`finish::by_sort`, which
//!   counts the frame whole in its finish). When nearly every pixel is a new pair (noise,
//!   crowded tables with short runs) a hash table only scatters cache misses over a growing
//!   table; linear passes of a sort do not. 64-bit ids whose ranges need more than a 64-bit
//!   key have their runs appended (`Appended`) and sorted by the finish instead.
//!
//! The table is the same whichever way counted it (the tests check this for every strategy).

use crate::table::{Label, PairTable};

/// How a frame's table is counted. `Auto` chooses one of the other three per frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Strategy {
    Auto,
    Runs,
    Dense,
    Sort,
}

impl Strategy {
    /// The name Python uses for it.
    pub fn name(self) -> &'static str {
        match self {
            Strategy::Auto => "auto",
            Strategy::Runs => "runs",
            Strategy::Dense => "dense",
            Strategy::Sort => "sort",
        }
    }

    /// The strategy called `name`, if there is one.
    pub fn from_name(name: &str) -> Option<Strategy> {
        [
            Strategy::Auto,
            Strategy::Runs,
            Strategy::Dense,
            Strategy::Sort,
        ]
        .into_iter()
        .find(|s| s.name() == name)
    }
}

/// Counters of the dense table at most: 1 MiB of u32, the L2 of the machines this was tuned on.
pub const DENSE_CELLS: u64 = 1 << 18;
/// Frames smaller than this are counted by runs without a look: the look would cost more than
/// any strategy could save.
const LOOK_FROM: usize = 1 << 14;
/// The look reads this many windows of `WINDOW` pixels, spread evenly over the frame.
const WINDOWS: usize = 16;
const WINDOW: usize = 32;
/// Mean run length (pixels) below which runs are "short": counting pixel by pixel then beats
/// finding runs first, and a hash lookup per run is a lookup per pixel or two.
const SHORT_RUN: usize = 3;

/// Key ranges of both images as far as a look saw them (inclusive), and how the frame counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Plan {
    pub strategy: Strategy,
    /// Dense only: the counted key ranges; labels outside them are kept aside.
    pub range: KeyRange,
    /// Dense only: count pixel by pixel (short runs) rather than run by run.
    pub per_pixel: bool,
    /// Run starts per 1,024 pixels the look saw (1,024 where there was no look: a frame that
    /// small is little work whatever its runs).
    pub starts_per_kpx: u32,
}

/// Cost of counting one pixel, and one run, in units of a pixel read at memory speed (the
/// cheapest count there is: long runs skipped 64 bytes at a time). From the kernel's rates on
/// one core (README "Speed"): a hash add of a crowded table costs ~30 pixel reads, a dense
/// add a few, a pixel's key written, sorted and summed by the sort strategy ~60.
#[derive(Clone, Copy)]
struct Cost {
    pixel: usize,
    run: usize,
}

impl Plan {
    /// Work of counting `pixels` of the frame this way, in pixel reads (`Cost`): what decides
    /// whether a second worker pays for itself.
    pub fn work(&self, pixels: usize) -> usize {
        let cost = match self.strategy {
            Strategy::Dense if self.per_pixel => Cost { pixel: 4, run: 0 },
            Strategy::Dense => Cost { pixel: 1, run: 8 },
            Strategy::Sort => Cost { pixel: 1, run: 60 },
            Strategy::Runs | Strategy::Auto => Cost { pixel: 1, run: 30 },
        };
        let runs = pixels / 1024 * self.starts_per_kpx as usize
            + pixels % 1024 * self.starts_per_kpx as usize / 1024;
        pixels.saturating_mul(cost.pixel) + runs.saturating_mul(cost.run)
    }
}

/// Inclusive ranges of the order-preserving keys (`Label::key`) of A and of B.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct KeyRange {
    pub min_a: u64,
    pub max_a: u64,
    pub min_b: u64,
    pub max_b: u64,
}

impl KeyRange {
    /// The ranges of A and of B from their (smallest, largest) keys, as `key_span` gives them.
    pub fn from_spans((min_a, max_a): (u64, u64), (min_b, max_b): (u64, u64)) -> KeyRange {
        KeyRange {
            min_a,
            max_a,
            min_b,
            max_b,
        }
    }

    /// Counters a dense table of these ranges needs (saturating).
    pub fn cells(&self) -> u64 {
        let na = (self.max_a - self.min_a).saturating_add(1);
        let nb = (self.max_b - self.min_b).saturating_add(1);
        na.saturating_mul(nb)
    }
}

/// What the look saw: key ranges, pixels, run starts and distinct pairs among them.
#[derive(Clone, Copy, Debug, Default)]
struct Look {
    range: KeyRange,
    pixels: usize,
    starts: usize,
}

/// Read `WINDOWS` windows of the frame (unmasked: the strategy only has to be fast, and a mask
/// changes neither the ranges much nor the run lengths).
fn look<T: Label>(a: &[T], b: &[T]) -> Look {
    let n = a.len();
    let mut range = KeyRange {
        min_a: u64::MAX,
        max_a: 0,
        min_b: u64::MAX,
        max_b: 0,
    };
    let (mut pixels, mut starts) = (0, 0);
    for w in 0..WINDOWS {
        let from = w * (n - WINDOW) / (WINDOWS - 1).max(1);
        for i in from..from + WINDOW {
            let (ka, kb) = (a[i].key(), b[i].key());
            range.min_a = range.min_a.min(ka);
            range.max_a = range.max_a.max(ka);
            range.min_b = range.min_b.min(kb);
            range.max_b = range.max_b.max(kb);
            if i > from {
                starts += (a[i] != a[i - 1] || b[i] != b[i - 1]) as usize;
            }
        }
        pixels += WINDOW - 1;
    }
    Look {
        range,
        pixels,
        starts,
    }
}

/// The largest key (`Label::key`) a label of `T` has.
fn last_key<T: Label>() -> u64 {
    if T::BYTES == 8 {
        u64::MAX
    } else {
        (1u64 << (8 * T::BYTES)) - 1
    }
}

/// The ranges a dense table of `T` needs at least: the whole type for 8-bit labels, else what
/// the look saw with a margin for ids it missed, within the type's keys.
fn dense_range<T: Label>(seen: KeyRange) -> KeyRange {
    if T::BYTES == 1 {
        return KeyRange {
            min_a: 0,
            max_a: 255,
            min_b: 0,
            max_b: 255,
        };
    }
    let top = last_key::<T>();
    let widen = |lo: u64, hi: u64| {
        let margin = (hi - lo) / 16 + 1;
        (
            lo.saturating_sub(margin),
            hi.saturating_add(margin).min(top),
        )
    };
    let (min_a, max_a) = widen(seen.min_a, seen.max_a);
    let (min_b, max_b) = widen(seen.min_b, seen.max_b);
    KeyRange {
        min_a,
        max_a,
        min_b,
        max_b,
    }
}

/// Shrink `range` until its dense table has at most `DENSE_CELLS` counters (a forced dense
/// count of wide ranges: what falls outside is kept aside, so the table is still right).
fn fit(mut range: KeyRange) -> KeyRange {
    while range.cells() > DENSE_CELLS {
        let (na, nb) = (range.max_a - range.min_a, range.max_b - range.min_b);
        if na >= nb {
            range.max_a = range.min_a + na / 2;
        } else {
            range.max_b = range.min_b + nb / 2;
        }
    }
    range
}

/// The ranges of a per-pixel dense count: a grid whose sides are powers of two, from the
/// smallest keys `seen`, where `count_unchecked` needs no range tests (a label the look missed
/// makes it count that piece again with them); `range` fitted where that grid would be too
/// large.
fn per_pixel_range<T: Label>(seen: KeyRange, range: KeyRange) -> KeyRange {
    let top = last_key::<T>();
    // A side of 2^k keys from `lo` (moved down where it would pass the type's last key).
    let side = |lo: u64, hi: u64| {
        let n = (hi - lo).checked_add(1)?.checked_next_power_of_two()?;
        let lo = lo.min(top - (n - 1));
        Some((lo, lo + (n - 1)))
    };
    let grid = if T::BYTES == 1 {
        Some(range)
    } else {
        side(seen.min_a, seen.max_a)
            .zip(side(seen.min_b, seen.max_b))
            .map(|((min_a, max_a), (min_b, max_b))| KeyRange {
                min_a,
                max_a,
                min_b,
                max_b,
            })
    };
    match grid {
        Some(g) if g.cells() <= DENSE_CELLS => g,
        _ => fit(range),
    }
}

/// How to count the frame `a`, `b` when `asked` (Auto: from a look at it).
pub fn plan<T: Label>(a: &[T], b: &[T], asked: Strategy) -> Plan {
    let runs = Plan {
        strategy: Strategy::Runs,
        range: KeyRange::default(),
        per_pixel: false,
        starts_per_kpx: 1024,
    };
    if a.len() < WINDOW * WINDOWS {
        // Too small for a look. A forced strategy still runs (the tests force every one on
        // every input), with the whole type's ranges fitted.
        return match asked {
            Strategy::Auto | Strategy::Runs => runs,
            s => {
                let seen = full_range::<T>(a, b);
                let per_pixel = a.len() % 2 == 0;
                let range = dense_range::<T>(seen);
                Plan {
                    strategy: s,
                    range: if per_pixel {
                        per_pixel_range::<T>(seen, range)
                    } else {
                        fit(range)
                    },
                    per_pixel,
                    ..runs
                }
            }
        };
    }
    let seen = look(a, b);
    let short = seen.starts * SHORT_RUN > seen.pixels;
    let range = dense_range::<T>(seen.range);
    let runs = Plan {
        starts_per_kpx: (seen.starts * 1024 / seen.pixels).clamp(1, 1024) as u32,
        ..runs
    };
    let dense = Plan {
        strategy: Strategy::Dense,
        range: if short {
            per_pixel_range::<T>(seen.range, range)
        } else {
            fit(range)
        },
        per_pixel: short,
        ..runs
    };
    match asked {
        Strategy::Runs => runs,
        Strategy::Dense => dense,
        Strategy::Sort => Plan {
            strategy: Strategy::Sort,
            ..runs
        },
        Strategy::Auto if a.len() < LOOK_FROM => runs,
        // The dense array must be small next to the frame, or clearing and draining it costs
        // more than counting.
        Strategy::Auto if range.cells() <= DENSE_CELLS && range.cells() <= 4 * a.len() as u64 => {
            dense
        }
        // Nearly every pixel starts a run: appending beats hashing (a new pair almost every time).
        Strategy::Auto if seen.starts * 10 > seen.pixels * 9 => Plan {
            strategy: Strategy::Sort,
            ..runs
        },
        Strategy::Auto => runs,
    }
}

/// Exact key ranges of two images of one length (all zeros when they are empty).
pub fn full_range<T: Label>(a: &[T], b: &[T]) -> KeyRange {
    if a.is_empty() {
        return KeyRange::default();
    }
    KeyRange::from_spans(key_span(a), key_span(b))
}

/// The smallest and largest key (`Label::key`) of `v`, (u64::MAX, 0) when it is empty: one
/// pass the compiler vectorises.
pub fn key_span<T: Label>(v: &[T]) -> (u64, u64) {
    v.iter().fold((u64::MAX, 0), |(lo, hi), x| {
        (lo.min(x.key()), hi.max(x.key()))
    })
}

/// The dense table: a counter for every (a, b) of a key range, A-major, so that the cells in
/// order are the pairs in sorted order. Pairs outside the range go to `aside`.
pub struct DenseCounts<T> {
    counts: Vec<u32>,
    range: KeyRange,
    width: u64,
    height: u64,
    /// Pixels added since the counters were last emptied: u32 counters are emptied into
    /// `emptied` before any could overflow.
    added: u64,
    emptied: Vec<(T, T, u64)>,
    aside: Vec<(T, T, u64)>,
}

impl<T> Default for DenseCounts<T> {
    fn default() -> Self {
        DenseCounts {
            counts: Vec::new(),
            range: KeyRange::default(),
            width: 0,
            height: 0,
            added: 0,
            emptied: Vec::new(),
            aside: Vec::new(),
        }
    }
}

impl<T> crate::table::Footprint for DenseCounts<T> {
    fn bytes(&self) -> usize {
        self.counts.capacity() * 4
            + (self.emptied.capacity() + self.aside.capacity()) * std::mem::size_of::<(T, T, u64)>()
    }
}

impl<T: Label> DenseCounts<T> {
    /// Count the ranges of `range` from now on; the table must be empty (drained).
    pub fn set_range(&mut self, range: KeyRange) {
        debug_assert!(range.cells() <= DENSE_CELLS);
        self.range = range;
        self.height = range.max_a - range.min_a + 1;
        self.width = range.max_b - range.min_b + 1;
        let cells = (self.height * self.width) as usize;
        if self.counts.len() < cells {
            self.counts.resize(cells, 0);
        }
    }

    /// The table's shape, to be held in locals by loops over many pairs.
    #[inline(always)]
    fn grid(&self) -> Grid {
        Grid {
            min_a: self.range.min_a,
            min_b: self.range.min_b,
            height: self.height,
            width: self.width,
        }
    }

    /// Make room for `n` more pixels in the u32 counters.
    #[inline(always)]
    fn reserve(&mut self, n: u64) {
        if self.added + n > u32::MAX as u64 {
            let mut out = std::mem::take(&mut self.emptied);
            self.empty_into(&mut out);
            self.emptied = out;
        }
        self.added += n;
    }

    /// Move every non-zero counter, in cell order, to `out`.
    fn empty_into(&mut self, out: &mut Vec<(T, T, u64)>) {
        let (w, cells) = (self.width as usize, (self.height * self.width) as usize);
        // Row by row: a division per counter to find its labels costs more than the rest.
        for (row, counts) in self.counts[..cells].chunks_exact_mut(w).enumerate() {
            let a = T::from_key(self.range.min_a + row as u64);
            for (col, c) in counts.iter_mut().enumerate() {
                if *c != 0 {
                    let b = T::from_key(self.range.min_b + col as u64);
                    out.push((a, b, std::mem::take(c) as u64));
                }
            }
        }
        self.added = 0;
    }

    /// Count every pixel of `a`, `b` (where `mask` says so) one by one: for short runs, where
    /// finding runs first costs more than it saves.
    pub fn count_pixels(&mut self, a: &[T], b: &[T], mask: Option<&[bool]>) {
        // Pieces short enough for the u32 counters whatever was counted before.
        const PIECE: usize = 1 << 30;
        for start in (0..a.len()).step_by(PIECE) {
            let end = (start + PIECE).min(a.len());
            self.reserve((end - start) as u64);
            let grid = self.grid();
            let cells = (self.height * self.width) as usize;
            let counts = &mut self.counts[..cells];
            let (a, b) = (&a[start..end], &b[start..end]);
            let mask = mask.map(|m| &m[start..end]);
            if grid.height.is_power_of_two() && grid.width.is_power_of_two() {
                if count_on_grid(counts, grid, a, b, mask, 1) {
                    continue;
                }
                // A pixel outside the grid (a label the look missed) was counted in a wrong
                // cell: take the piece back out, cell by cell as it went in, and count it
                // with range tests.
                count_on_grid(counts, grid, a, b, mask, u32::MAX);
            }
            match mask {
                None => count_each(counts, grid, a, b, |_| true, &mut self.aside),
                Some(m) => count_each(counts, grid, a, b, |i| m[i], &mut self.aside),
            }
        }
    }
}

/// The dense table's shape, copied out of `DenseCounts` for the per-pixel loop.
#[derive(Clone, Copy)]
struct Grid {
    min_a: u64,
    min_b: u64,
    height: u64,
    width: u64,
}

impl Grid {
    /// The counter of (a, b), or None outside the grid.
    #[inline(always)]
    fn cell<T: Label>(self, a: T, b: T) -> Option<usize> {
        let ia = a.key().wrapping_sub(self.min_a);
        let ib = b.key().wrapping_sub(self.min_b);
        (ia < self.height && ib < self.width).then(|| (ia * self.width + ib) as usize)
    }
}

/// Add one to the counter of each pixel's pair where `keep(i)`; pairs outside `grid` go to
/// `aside`. A free function over locals rather than a method: through `&mut self` the
/// compiler must reload the table's pointer, length and shape after every possible push, which
/// tripled the loop's instructions.
#[inline(always)]
fn count_each<T: Label>(
    counts: &mut [u32],
    grid: Grid,
    a: &[T],
    b: &[T],
    keep: impl Fn(usize) -> bool,
    aside: &mut Vec<(T, T, u64)>,
) {
    for (i, (&x, &y)) in a.iter().zip(b).enumerate() {
        let ia = x.key().wrapping_sub(grid.min_a);
        let ib = y.key().wrapping_sub(grid.min_b);
        let kept = keep(i);
        if ia < grid.height && ib < grid.width {
            // In range, so below height * width = counts.len(); the mask adds 0 or 1 without
            // a branch.
            counts[(ia * grid.width + ib) as usize] += kept as u32;
        } else if kept {
            keep_aside(aside, x, y, 1);
        }
    }
}

/// `count_unchecked` with the grid's corner at keys (0, 0) where it is (labels counted from
/// 0, the usual case), so that the offsets need no subtraction.
fn count_on_grid<T: Label>(
    counts: &mut [u32],
    grid: Grid,
    a: &[T],
    b: &[T],
    mask: Option<&[bool]>,
    step: u32,
) -> bool {
    let at_zero = Grid {
        min_a: 0,
        min_b: 0,
        ..grid
    };
    match (mask, grid.min_a == 0 && grid.min_b == 0) {
        (None, true) => count_unchecked(counts, at_zero, a, b, |_| step),
        (None, false) => count_unchecked(counts, grid, a, b, |_| step),
        (Some(m), true) => count_unchecked(counts, at_zero, a, b, |i| {
            step & 0u32.wrapping_sub(m[i] as u32)
        }),
        (Some(m), false) => count_unchecked(counts, grid, a, b, |i| {
            step & 0u32.wrapping_sub(m[i] as u32)
        }),
    }
}

/// Add `step(i)` (wrapping: u32::MAX takes one away) to each pixel's counter on a grid whose
/// sides are powers of two, without range tests: the offsets from the grid's corner are
/// OR-ed together instead, and the cell index masked to the grid, so that a label outside it
/// lands in some wrong cell but never outside the table. Returns whether every pixel was
/// inside (all offsets below the sides), that is whether the counts are right. Five fewer
/// operations a pixel than `count_each`, which makes it about 1.5x faster on noise.
#[inline(always)]
fn count_unchecked<T: Label>(
    counts: &mut [u32],
    grid: Grid,
    a: &[T],
    b: &[T],
    step: impl Fn(usize) -> u32,
) -> bool {
    let last = counts.len() - 1;
    debug_assert_eq!(counts.len() as u64, grid.height * grid.width);
    let (mut seen_a, mut seen_b) = (0u64, 0u64);
    let mut one = |i: usize, x: T, y: T| {
        let ia = x.key().wrapping_sub(grid.min_a);
        let ib = y.key().wrapping_sub(grid.min_b);
        seen_a |= ia;
        seen_b |= ib;
        let cell = (ia.wrapping_mul(grid.width).wrapping_add(ib)) as usize & last;
        // SAFETY: `cell` is masked to `last`, and `counts.len()` is a power of two (the
        // grid's sides are), so `cell < counts.len()`.
        let c = unsafe { counts.get_unchecked_mut(cell) };
        *c = c.wrapping_add(step(i));
    };
    // Two pixels a turn: the loop's own test and increment are a third of the work at one.
    let pairs = a.len() / 2;
    for (k, (x, y)) in a.chunks_exact(2).zip(b.chunks_exact(2)).enumerate() {
        one(2 * k, x[0], y[0]);
        one(2 * k + 1, x[1], y[1]);
    }
    if a.len() % 2 == 1 {
        one(2 * pairs, a[2 * pairs], b[2 * pairs]);
    }
    seen_a < grid.height && seen_b < grid.width
}

/// `n` pixels of a pair outside the dense range, kept aside: out of the way of the adds' and
/// the per-pixel loops, whose registers it would otherwise take (the look's margin makes such
/// pairs rare).
#[cold]
#[inline(never)]
fn keep_aside<T: Copy>(aside: &mut Vec<(T, T, u64)>, a: T, b: T, n: u64) {
    aside.push((a, b, n));
}

impl<T: Label> PairTable<T> for DenseCounts<T> {
    #[inline(always)]
    fn add(&mut self, a: T, b: T, n: u64) {
        match self.grid().cell(a, b) {
            Some(i) => {
                self.reserve(n);
                self.counts[i] += n as u32;
            }
            None => self.aside.push((a, b, n)),
        }
    }

    /// The runs of a block (see `PairTable::add_runs`) with the range and the counters held
    /// in locals, and room made once for the block's pixels: a run's add is then its cell and
    /// one increment, where `add` reloads every field behind `&mut self` at every run (long
    /// runs of few pairs, traffic: those loads were a third of the adds' instructions).
    fn add_runs(&mut self, a: &[T], b: &[T], starts: &[u32]) {
        let runs = starts.len().saturating_sub(1);
        if runs == 0 {
            return;
        }
        self.reserve((starts[runs] - starts[0]) as u64);
        let b = &b[..a.len()];
        let grid = self.grid();
        let counts = &mut self.counts[..(grid.height * grid.width) as usize];
        let mut s = starts[0] as usize;
        for &e in &starts[1..=runs] {
            let e = e as usize;
            match grid.cell(a[s], b[s]) {
                Some(i) => counts[i] += (e - s) as u32,
                None => keep_aside(&mut self.aside, a[s], b[s], (e - s) as u64),
            }
            s = e;
        }
    }

    fn drain_into(&mut self, out: &mut Vec<(T, T, u64)>) {
        // Emptied counters first, then the counters, then pairs kept aside: with neither of
        // the first and last, `out` is sorted and the finish sees it.
        out.append(&mut self.emptied);
        self.empty_into(out);
        out.append(&mut self.aside);
    }
}

/// The sort strategy's "table" where a pair does not fit a 64-bit key: runs appended as they
/// come, summed by the finish's sort.
#[derive(Default)]
pub struct Appended<T> {
    runs: Vec<(T, T, u64)>,
}

impl<T> crate::table::Footprint for Appended<T> {
    fn bytes(&self) -> usize {
        self.runs.capacity() * std::mem::size_of::<(T, T, u64)>()
    }
}

impl<T> Appended<T> {
    /// Room for `runs` more runs: at most a run per pixel, so a frame's pixels reserved at
    /// its first unit spare the copies of a growing buffer. Pages never written (long runs)
    /// are never touched, so they cost no memory.
    pub fn expect(&mut self, runs: usize) {
        self.runs.reserve(runs);
    }
}

impl<T: Label> PairTable<T> for Appended<T> {
    #[inline(always)]
    fn add(&mut self, a: T, b: T, n: u64) {
        self.runs.push((a, b, n));
    }

    fn drain_into(&mut self, out: &mut Vec<(T, T, u64)>) {
        if out.is_empty() {
            // Hand the buffer over rather than copy it.
            std::mem::swap(out, &mut self.runs);
        } else {
            out.append(&mut self.runs);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for s in [
            Strategy::Auto,
            Strategy::Runs,
            Strategy::Dense,
            Strategy::Sort,
        ] {
            assert_eq!(Strategy::from_name(s.name()), Some(s));
        }
        assert_eq!(Strategy::from_name("hash"), None);
    }

    #[test]
    fn the_look_picks_by_ranges_and_runs() {
        let n = 1 << 16;
        // 256 labels of noise: dense, pixel by pixel
        let mut x = 12345u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let a: Vec<u32> = (0..n).map(|_| (next() % 256) as u32).collect();
        let b: Vec<u32> = (0..n).map(|_| (next() % 256) as u32).collect();
        let p = plan(&a, &b, Strategy::Auto);
        assert_eq!((p.strategy, p.per_pixel), (Strategy::Dense, true));
        // wide noise: sort
        let a: Vec<u32> = (0..n).map(|_| next() as u32).collect();
        let b: Vec<u32> = (0..n).map(|_| next() as u32).collect();
        assert_eq!(plan(&a, &b, Strategy::Auto).strategy, Strategy::Sort);
        // long runs of wide ids: runs
        let a: Vec<u64> = (0..n).map(|i| (i as u64 / 500) << 40).collect();
        assert_eq!(plan(&a, &a, Strategy::Auto).strategy, Strategy::Runs);
        // forced dense on wide ids still fits the cache-sized array
        let p = plan(&a, &a, Strategy::Dense);
        assert!(p.range.cells() <= DENSE_CELLS);
    }

    #[test]
    fn dense_counters_never_overflow_and_keep_outsiders() {
        let mut t = DenseCounts::<u16>::default();
        t.set_range(KeyRange {
            min_a: 10,
            max_a: 12,
            min_b: 0,
            max_b: 1,
        });
        t.add(11, 1, u32::MAX as u64);
        t.add(11, 1, 7);
        t.add(99, 0, 3);
        t.count_pixels(&[10, 10, 500], &[0, 0, 0], None);
        let mut out = Vec::new();
        t.drain_into(&mut out);
        out.sort_unstable();
        assert_eq!(
            out,
            vec![
                (10, 0, 2),
                (11, 1, 7),
                (11, 1, u32::MAX as u64),
                (99, 0, 3),
                (500, 0, 1)
            ]
        );
        out.clear();
        t.drain_into(&mut out);
        assert!(out.is_empty(), "a drained table is empty");
    }

    #[test]
    fn dense_runs_of_a_block_count_as_their_adds_one_by_one() {
        // A block's runs in the range and outside it (A's label, then B's), added at once to
        // counters nearly full (the block's room is made first, emptying them), against the
        // same runs added one by one.
        let a: Vec<u16> = vec![10, 10, 10, 11, 11, 99, 99, 12, 12, 12];
        let b: Vec<u16> = vec![0, 0, 1, 1, 1, 0, 0, 5, 5, 0];
        let starts = [0u32, 2, 3, 5, 7, 9, 10];
        let range = KeyRange {
            min_a: 10,
            max_a: 12,
            min_b: 0,
            max_b: 1,
        };
        let full = u32::MAX as u64 - 4;
        let mut tables: [DenseCounts<u16>; 2] = Default::default();
        for t in &mut tables {
            t.set_range(range);
            t.add(11, 1, full);
        }
        tables[0].add_runs(&a, &b, &starts);
        for w in starts.windows(2) {
            let s = w[0] as usize;
            tables[1].add(a[s], b[s], (w[1] - w[0]) as u64);
        }
        let [runs, one_by_one] = tables.map(|mut t| {
            let mut out = Vec::new();
            t.drain_into(&mut out);
            out.sort_unstable();
            out
        });
        let want = vec![
            (10, 0, 2),
            (10, 1, 1),
            (11, 1, 2),
            (11, 1, full),
            (12, 0, 1),
            (12, 5, 2),
            (99, 0, 2),
        ];
        assert_eq!(runs, want);
        assert_eq!(one_by_one, want);
    }

    #[test]
    fn the_unchecked_count_takes_back_a_piece_with_labels_off_its_grid() {
        // Sides of 4 x 8 keys, with the corner at (100, 8) and at (0, 0): labels inside count
        // without range tests; one outside the grid (below or above either side) sends its
        // piece back to the counts with range tests.
        let mut next = 0x2545_f491_4f6c_dd1d_u64;
        let mut rand = |n: u64| {
            next ^= next << 13;
            next ^= next >> 7;
            next ^= next << 17;
            next % n
        };
        for (ka, kb) in [(100u32, 8u32), (0, 0)] {
            let grid = KeyRange {
                min_a: ka as u64,
                max_a: ka as u64 + 3,
                min_b: kb as u64,
                max_b: kb as u64 + 7,
            };
            let mut outsiders = vec![None, Some((ka + 4, kb + 1)), Some((ka + 2, kb + 8))];
            if ka > 0 {
                outsiders.extend([Some((ka - 1, kb)), Some((ka + 1, kb - 1))]);
            }
            for outsider in outsiders {
                for masked in [false, true] {
                    let n = 3001;
                    let mut a: Vec<u32> = (0..n).map(|_| ka + rand(4) as u32).collect();
                    let mut b: Vec<u32> = (0..n).map(|_| kb + rand(8) as u32).collect();
                    if let Some((x, y)) = outsider {
                        a[1234] = x;
                        b[1234] = y;
                    }
                    let mask: Vec<bool> = (0..n).map(|i| !masked || i % 3 != 0).collect();
                    let mut t = DenseCounts::<u32>::default();
                    t.set_range(grid);
                    t.count_pixels(&a, &b, masked.then_some(&mask[..]));
                    let mut out = Vec::new();
                    t.drain_into(&mut out);
                    out.sort_unstable();
                    let mut want = std::collections::BTreeMap::new();
                    for i in (0..n).filter(|&i| mask[i]) {
                        *want.entry((a[i], b[i])).or_insert(0u64) += 1;
                    }
                    let want: Vec<(u32, u32, u64)> =
                        want.into_iter().map(|((x, y), n)| (x, y, n)).collect();
                    assert_eq!(out, want, "corner {ka},{kb}: {outsider:?}, masked {masked}");
                }
            }
        }
    }

    #[test]
    fn per_pixel_grids_have_sides_of_powers_of_two_within_the_type() {
        let seen = KeyRange {
            min_a: 3,
            max_a: 200,
            min_b: 65_500,
            max_b: 65_535,
        };
        let g = per_pixel_range::<u16>(seen, dense_range::<u16>(seen));
        assert_eq!((g.min_a, g.max_a), (3, 258));
        // 36 keys: a side of 64 moved down so that it ends at the type's last key
        assert_eq!((g.min_b, g.max_b), (65_472, 65_535));
        // too many cells for a power-of-two grid: the fitted range instead
        let wide = KeyRange {
            max_a: 40_000,
            ..seen
        };
        let g = per_pixel_range::<u16>(wide, dense_range::<u16>(wide));
        assert!(g.cells() <= DENSE_CELLS);
        assert!(!(g.max_a - g.min_a + 1).is_power_of_two());
    }
}
