//! The finished table of one image pair: the counted pairs sorted by (a, b) with
//! duplicates summed (partial tables of blocks repeat pairs), and both marginals.
//!
//! Sorting is most of this work once there are many pairs. Both label ranges are known
//! after one pass over the raw table, so each pair is packed into a key of only the bits
//! those ranges need (a 16-bit range a side fits a u32 key, with its count beside it in
//! one word), and the keys are sorted by `radix::sort_by_bits`: one pass from memory into
//! cache-sized buckets, then passes in the cache. Where every count is one (noise: a run
//! per pixel) the items are the bare keys and the counts come from runs of equal keys.
//! B's marginal is sorted the same way, carrying each pair's count, so that no pass
//! gathers from the whole table in random order.

use crate::parallel::both;
use crate::radix::{sort_by_bits, sort_by_bits_on};
use crate::strategy::{key_span, KeyRange};
use crate::table::{huge_vec, HashKey, Label};
use std::mem::MaybeUninit;

/// The finished table of one image pair: pairs sorted by (a, b), and the marginals.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Contingency<T> {
    pub pairs_a: Vec<T>,
    pub pairs_b: Vec<T>,
    pub counts: Vec<u64>,
    /// Position of each pair's labels in `labels_a` / `labels_b`.
    pub index_a: Vec<i64>,
    pub index_b: Vec<i64>,
    pub labels_a: Vec<T>,
    pub areas_a: Vec<u64>,
    pub labels_b: Vec<T>,
    pub areas_b: Vec<u64>,
}

impl<T: Label> Contingency<T> {
    /// Append the next pair in (a, b) order, and count it in A's marginal.
    #[inline(always)]
    fn push_pair(&mut self, a: T, b: T, n: u64) {
        self.pairs_a.push(a);
        self.pairs_b.push(b);
        self.counts.push(n);
        if self.labels_a.last() == Some(&a) {
            *self.areas_a.last_mut().unwrap() += n;
        } else {
            self.labels_a.push(a);
            self.areas_a.push(n);
        }
        self.index_a.push((self.labels_a.len() - 1) as i64);
    }
}

/// What one pass over the raw table saw: the key ranges, the largest count, and whether
/// it is sorted already (the dense strategy hands its cells over in order).
#[derive(Clone, Copy, Debug)]
struct Survey {
    range: KeyRange,
    max_n: u64,
    all_one: bool,
    sorted: bool,
}

fn survey<T: Label>(raw: &[(T, T, u64)]) -> Survey {
    let mut s = Survey {
        range: KeyRange {
            min_a: u64::MAX,
            max_a: 0,
            min_b: u64::MAX,
            max_b: 0,
        },
        max_n: 0,
        all_one: true,
        sorted: true,
    };
    let mut last = None;
    for &(a, b, n) in raw {
        let (ka, kb) = (a.key(), b.key());
        let r = &mut s.range;
        (r.min_a, r.max_a) = (r.min_a.min(ka), r.max_a.max(ka));
        (r.min_b, r.max_b) = (r.min_b.min(kb), r.max_b.max(kb));
        s.max_n = s.max_n.max(n);
        s.all_one &= n == 1;
        s.sorted &= last.is_none_or(|l| l <= (ka, kb));
        last = Some((ka, kb));
    }
    s
}

/// Whether the pair (a, b) is counted: neither label among the (sorted) ignored ones.
#[inline(always)]
fn kept_pair<T: Ord>(ignore_a: &[T], ignore_b: &[T], a: &T, b: &T) -> bool {
    ignore_a.binary_search(a).is_err() && ignore_b.binary_search(b).is_err()
}

/// Bits that hold every value of `0..=span`.
fn bits_of(span: u64) -> u32 {
    64 - span.leading_zeros()
}

/// How a pair is packed into one key of `bits_a + bits_b` bits that sorts like (a, b):
/// A's offset from its minimum above B's offset from its minimum.
#[derive(Clone, Copy, Debug)]
struct Packing {
    min_a: u64,
    min_b: u64,
    bits_b: u32,
}

impl Packing {
    /// The packing of pairs in `range`, and its key bits; None where they exceed 64.
    fn fit(range: &KeyRange) -> Option<(Packing, u32)> {
        let bits_b = bits_of(range.max_b - range.min_b);
        let bits = bits_of(range.max_a - range.min_a) + bits_b;
        let packing = Packing {
            min_a: range.min_a,
            min_b: range.min_b,
            bits_b,
        };
        (bits <= 64).then_some((packing, bits))
    }

    #[inline(always)]
    fn key<T: Label>(&self, a: T, b: T) -> u64 {
        // A's offset is 0 when B takes all 64 bits (a shift by 64 would overflow).
        let a = (a.key() - self.min_a).checked_shl(self.bits_b).unwrap_or(0);
        a | (b.key() - self.min_b)
    }

    #[inline(always)]
    fn labels<T: Label>(&self, k: u64) -> (T, T) {
        let a = k.checked_shr(self.bits_b).unwrap_or(0);
        let b = k ^ a.checked_shl(self.bits_b).unwrap_or(0);
        (T::from_key(self.min_a + a), T::from_key(self.min_b + b))
    }
}

/// Sort raw (a, b, n) triples, sum duplicates (from merged partial tables), drop
/// ignored labels and derive both marginals. `ignore_a` / `ignore_b` must be sorted.
#[inline(never)]
pub fn finish<T: Label>(raw: Vec<(T, T, u64)>, ignore_a: &[T], ignore_b: &[T]) -> Contingency<T> {
    if raw.is_empty() {
        return Contingency::default();
    }
    let s = survey(&raw);
    let Some((pk, bits)) = Packing::fit(&s.range) else {
        return finish_wide(raw, &s.range, ignore_a, ignore_b);
    };
    if s.sorted && ignore_a.is_empty() && ignore_b.is_empty() {
        // In order already (the dense strategy's cells), nothing to drop: the table straight
        // from the raw triples, without packing them into sort items first.
        let mut out = emit(&raw, pk, |p| (pk.key(p.0, p.1), p.2));
        drop(raw);
        margin_b(&mut out, Spare::default(), None);
        return out;
    }
    let ignores = !(ignore_a.is_empty() && ignore_b.is_empty());
    let kept = ignores.then_some(|p: &(T, T, u64)| kept_pair(ignore_a, ignore_b, &p.0, &p.1));
    let items = Items {
        kept,
        sort_bits: if s.sorted { 0 } else { bits },
        pk,
    };
    // The smallest item that holds a pair and its count: bare keys where every count is one.
    if s.all_one && bits <= 32 {
        items.finish(raw, |p| pk.key(p.0, p.1) as u32, |&k| (k as u64, 1))
    } else if s.all_one {
        items.finish(raw, |p| pk.key(p.0, p.1), |&k| (k, 1))
    } else if bits <= 32 && s.max_n <= u32::MAX as u64 {
        items.finish(
            raw,
            |p| (pk.key(p.0, p.1) << 32) | p.2,
            |&x| (x >> 32, x & 0xFFFF_FFFF),
        )
    } else {
        items.finish(raw, |p| (pk.key(p.0, p.1), p.2), |&x| x)
    }
}

/// The table of one image pair counted by sorting its pixels: each pixel's pair packed into
/// a key of the bits the two label ranges need (a u32 where they fit, else a u64), the keys
/// sorted, and every run of equal keys one pair. This is the sort strategy: where nearly every
/// pixel is a new pair, one linear write of keys and a radix sort beat both a hash table and
/// appending (a, b, count) triples for the finish to pack. `None` when the ranges need more
/// than 64 bits together (64-bit ids spread wide): the caller counts those another way.
/// `ignore_a` / `ignore_b` must be sorted.
pub fn by_sort<T: Label>(
    a: &[T],
    b: &[T],
    mask: Option<&[bool]>,
    ignore_a: &[T],
    ignore_b: &[T],
) -> Option<Contingency<T>> {
    by_sort_on(a, b, mask, ignore_a, ignore_b, None)
}

/// `by_sort`, its passes over the pixels and the sort of their keys shared with a thread of
/// `helper` where one is given (a frame whose table is the whole call's work): the same table.
pub fn by_sort_on<T: Label>(
    a: &[T],
    b: &[T],
    mask: Option<&[bool]>,
    ignore_a: &[T],
    ignore_b: &[T],
    helper: Option<&rayon::ThreadPool>,
) -> Option<Contingency<T>> {
    assert_eq!(a.len(), b.len(), "label slices of different lengths");
    if a.is_empty() {
        return Some(Contingency::default());
    }
    // Ranges of every pixel, masked or not: a superset of the counted ones, cheap to find.
    let (span_a, span_b) = both(helper, || key_span(a), || key_span(b));
    let range = KeyRange::from_spans(span_a, span_b);
    let (pk, bits) = Packing::fit(&range)?;
    let pixels = Pixels {
        a,
        b,
        mask,
        ignore_a,
        ignore_b,
    };
    let mut spare = Spare::default();
    let mut out = if bits <= 32 {
        let mut keys = pixels.keys(|x, y| pk.key(x, y) as u32, helper);
        sort_by_bits_on(&mut keys, &mut Vec::new(), bits, |&k| k as u64, helper);
        emit(&keys, pk, |&k| (k as u64, 1))
    } else {
        let (mut keys, mut tmp) = (pixels.keys(|x, y| pk.key(x, y), helper), Vec::new());
        sort_by_bits_on(&mut keys, &mut tmp, bits, |&k| k, helper);
        // B's marginal may sort as many items (at most) when its range is wide: it takes the
        // key buffers over. Otherwise the sort's scratch goes before the table is written (the
        // 8000^2 noise pair's peak was 234 MiB higher with it kept), and the keys after.
        let keep = sorts_b(range.max_b - range.min_b, a.len());
        if !keep {
            drop(std::mem::take(&mut tmp));
        }
        let out = emit(&keys, pk, |&k| (k, 1));
        if keep {
            spare.0 = vec![keys, tmp];
        }
        out
    };
    margin_b(&mut out, spare, helper);
    Some(out)
}

/// The pixels `by_sort` counts: those the mask keeps, without ignored labels.
struct Pixels<'a, T> {
    a: &'a [T],
    b: &'a [T],
    mask: Option<&'a [bool]>,
    ignore_a: &'a [T],
    ignore_b: &'a [T],
}

impl<T: Label> Pixels<'_, T> {
    /// The key `key` makes of each counted pixel, in pixel order; where every pixel counts,
    /// the two halves of the frame at once on the calling thread and one of `helper`'s.
    fn keys<K: Send>(
        &self,
        key: impl Fn(T, T) -> K + Sync,
        helper: Option<&rayon::ThreadPool>,
    ) -> Vec<K> {
        let pairs = self.a.iter().copied().zip(self.b.iter().copied());
        let filter = !self.ignore_a.is_empty() || !self.ignore_b.is_empty();
        let n = self.a.len();
        let mut keys = huge_vec(n);
        if self.mask.is_none() && !filter {
            // The common case, as loops the compiler can vectorise.
            let half = if helper.is_some() { n / 2 } else { n };
            let (first, second) = keys.spare_capacity_mut()[..n].split_at_mut(half);
            let write = |to: &mut [MaybeUninit<K>], from: usize| {
                let pairs = self.a[from..].iter().zip(&self.b[from..]);
                for (place, (&x, &y)) in to.iter_mut().zip(pairs) {
                    place.write(key(x, y));
                }
            };
            both(helper, || write(first, 0), || write(second, half));
            // SAFETY: the two halves wrote every place of `keys[..n]`, within its capacity n.
            unsafe { keys.set_len(n) };
            return keys;
        }
        let kept = |i: usize, x: &T, y: &T| {
            self.mask.is_none_or(|m| m[i]) && kept_pair(self.ignore_a, self.ignore_b, x, y)
        };
        keys.extend(
            pairs
                .enumerate()
                .filter(|(i, (x, y))| kept(*i, x, y))
                .map(|(_, (x, y))| key(x, y)),
        );
        keys
    }
}

/// How the raw table becomes sort items: which triples are kept (all where `kept` is None),
/// the key bits to sort (0: sorted already) and how keys are packed.
struct Items<F> {
    kept: Option<F>,
    sort_bits: u32,
    pk: Packing,
}

impl<F> Items<F> {
    /// The table of `raw` through items made by `make`, `split` giving an item's (key,
    /// count). The raw table is freed before the sort's scratch is made, and the items
    /// before B's marginal, so that at most two of the three live at once.
    fn finish<T: Label, I: Copy + Send + Sync>(
        self,
        raw: Vec<(T, T, u64)>,
        make: impl Fn(&(T, T, u64)) -> I,
        split: impl Fn(&I) -> (u64, u64) + Copy + Sync,
    ) -> Contingency<T>
    where
        F: Fn(&(T, T, u64)) -> bool,
    {
        // Without a filter the items are written by one loop of known length, not pushed.
        let mut items: Vec<I> = match &self.kept {
            None => collected(raw.len(), raw.iter().map(make)),
            Some(kept) => collected(raw.len(), raw.iter().filter(|p| kept(p)).map(make)),
        };
        drop(raw);
        sort_by_bits(&mut items, self.sort_bits, move |x| split(x).0);
        let mut out = emit(&items, self.pk, split);
        drop(items);
        margin_b(&mut out, Spare::default(), None);
        out
    }
}

/// The table of items sorted by key, `split` giving an item's (key, count): repeats
/// summed, and A's marginal (in the same order).
fn emit<T: Label, I>(items: &[I], pk: Packing, split: impl Fn(&I) -> (u64, u64)) -> Contingency<T> {
    // Every array is made at the most it can hold (a pair or a label per item) and written
    // once, in one pass, then cut to what was written: a pass to count the pairs first and
    // zeroed arrays cost a read of the items and a write of every array more (on noise, a pair
    // per pixel, that was a third of the finish). Pages past the written part are never
    // touched, and shrinking a mapped allocation gives them back without a copy.
    let n = items.len();
    let mut out = Contingency {
        pairs_a: huge_vec(n),
        pairs_b: huge_vec(n),
        counts: huge_vec(n),
        index_a: huge_vec(n),
        labels_a: huge_vec(n),
        areas_a: huge_vec(n),
        ..Contingency::default()
    };
    let (pairs, labels) = fill(&mut out, items, pk, split);
    // SAFETY: `fill` wrote the first `pairs` places of the pair arrays and the first `labels`
    // of A's, each at most `n`, the capacity of every array.
    unsafe {
        cut_to(&mut out.pairs_a, pairs);
        cut_to(&mut out.pairs_b, pairs);
        cut_to(&mut out.counts, pairs);
        cut_to(&mut out.index_a, pairs);
        cut_to(&mut out.labels_a, labels);
        cut_to(&mut out.areas_a, labels);
    }
    out
}

/// Make the first `len` places of the empty `v`'s spare capacity its items, and give the
/// rest of its capacity back (pages never touched are returned without a copy).
///
/// # Safety
/// Those `len` places were written, and `len` is at most the capacity.
unsafe fn cut_to<X>(v: &mut Vec<X>, len: usize) {
    debug_assert!(v.is_empty() && len <= v.capacity());
    // SAFETY: the caller wrote the places, within the capacity.
    unsafe { v.set_len(len) };
    v.shrink_to_fit();
}

/// `emit`'s pass: the spare capacity (at least `items.len()`) of every array of `out` written
/// from the start, through slices taken out first, so that no store makes the compiler load
/// an array's place again (they are fields behind `&mut`, which any store of a label might
/// have changed for all it knows: that doubled the instructions of a pair). Returns how many
/// pairs and labels of A were written.
fn fill<T: Label, I>(
    out: &mut Contingency<T>,
    items: &[I],
    pk: Packing,
    split: impl Fn(&I) -> (u64, u64),
) -> (usize, usize) {
    let n = items.len();
    let pairs_a = &mut out.pairs_a.spare_capacity_mut()[..n];
    let pairs_b = &mut out.pairs_b.spare_capacity_mut()[..n];
    let counts = &mut out.counts.spare_capacity_mut()[..n];
    let index_a = &mut out.index_a.spare_capacity_mut()[..n];
    let labels_a = &mut out.labels_a.spare_capacity_mut()[..n];
    let areas_a = &mut out.areas_a.spare_capacity_mut()[..n];
    let a_of = |k: u64| k.checked_shr(pk.bits_b).unwrap_or(0);
    let (mut p, mut l, mut sum, mut area) = (0, 0, 0, 0);
    // One place that writes a pair (at the end of its run) and one that writes a label (at
    // the end of its pairs), so that both are inlined: a closure called from two places was
    // not, and cost a call and reloads per pair.
    for (i, x) in items.iter().enumerate() {
        let (key, count) = split(x);
        sum += count;
        let next = items.get(i + 1).map(|y| split(y).0);
        if next == Some(key) {
            continue;
        }
        let (a, b) = pk.labels::<T>(key);
        pairs_a[p].write(a);
        pairs_b[p].write(b);
        counts[p].write(sum);
        index_a[p].write(l as i64);
        area += sum;
        p += 1;
        sum = 0;
        if next.is_none_or(|k| a_of(k) != a_of(key)) {
            labels_a[l].write(a);
            areas_a[l].write(area);
            l += 1;
            area = 0;
        }
    }
    (p, l)
}

/// The `n` items of `items` in a vector on huge pages where that is many megabytes.
fn collected<X>(n: usize, items: impl Iterator<Item = X>) -> Vec<X> {
    let mut v = huge_vec(n);
    v.extend(items);
    v
}

/// `finish` for 64-bit labels whose ranges need more than 64 bits together (ids spread over
/// more than 2^64 possible pairs: 40-bit ids of a volume's supervoxels). No single key holds a
/// pair, so the triples are radix sorted by A's key alone, and each run of one label of A
/// (a label of A meets few of B) is then sorted by B's key. `range` holds the key ranges of
/// `raw` (`survey`'s).
fn finish_wide<T: Label>(
    raw: Vec<(T, T, u64)>,
    range: &KeyRange,
    ignore_a: &[T],
    ignore_b: &[T],
) -> Contingency<T> {
    // In place: the triples of 64-bit labels are as wide as the items.
    let mut items: Vec<(u64, u64, u64)> = raw
        .into_iter()
        .filter(|(a, b, _)| kept_pair(ignore_a, ignore_b, a, b))
        .map(|(a, b, n)| (a.key(), b.key(), n))
        .collect();
    let lo = range.min_a;
    sort_by_bits(&mut items, bits_of(range.max_a - lo), |x| x.0 - lo);
    let mut out = Contingency::default();
    for group in items.chunk_by_mut(|x, y| x.0 == y.0) {
        group.sort_unstable_by_key(|x| x.1);
        for run in group.chunk_by(|x, y| x.1 == y.1) {
            let n = run.iter().map(|x| x.2).sum();
            out.push_pair(T::from_key(run[0].0), T::from_key(run[0].1), n);
        }
    }
    margin_b(&mut out, Spare::default(), None);
    out
}

/// Buffers of u64 that one step of a frame's finish is done with and a later step takes, so
/// that the later step writes pages mapped already instead of faulting in fresh ones (at
/// 2^32 labels a side, zeroing fresh pages was a sixth of the call).
#[derive(Default)]
struct Spare(Vec<Vec<u64>>);

impl Spare {
    /// An empty vector with room for `n` items: a kept one if one is large enough.
    fn take(&mut self, n: usize) -> Vec<u64> {
        match self.0.iter().position(|v| v.capacity() >= n) {
            Some(i) => {
                let mut v = self.0.swap_remove(i);
                v.clear();
                v
            }
            None => huge_vec(n),
        }
    }
}

/// Whether `margin_b` sorts `pairs` pairs whose B keys span `span`: when no array over the
/// span would be small next to them.
fn sorts_b(span: u64, pairs: usize) -> bool {
    span >= (4 * pairs as u64).max(1 << 16)
}

/// B's marginal and `index_b`, which need B's own order: a direct array over B's key range
/// where that range is small next to the pairs, else a sort of (b, pair, count) items, with
/// the buffers of `spare` where they serve, and a thread of `helper` to share that sort.
fn margin_b<T: Label>(out: &mut Contingency<T>, spare: Spare, helper: Option<&rayon::ThreadPool>) {
    let p = out.pairs_b.len();
    if p == 0 {
        return;
    }
    let (lo, hi) = key_span(&out.pairs_b);
    // Written once, every place by either branch (no zeroed array filled again).
    let mut index_b: Vec<i64> = huge_vec(p);
    let span = hi - lo;
    if sorts_b(span, p) {
        let places = &mut index_b.spare_capacity_mut()[..p];
        if !margin_b_hashed(out, places) {
            margin_b_sorted(out, lo, span, places, spare, helper);
        }
    } else {
        drop(spare);
        margin_b_dense(out, lo, span, &mut index_b.spare_capacity_mut()[..p]);
    }
    // SAFETY: both branches wrote every place of `index_b[..p]` (one per pair).
    unsafe { index_b.set_len(p) };
    out.index_b = index_b;
}

/// `margin_b` over B's key range `lo..=lo + span`: the position of each present label among
/// the present ones, by a prefix count.
fn margin_b_dense<T: Label>(
    out: &mut Contingency<T>,
    lo: u64,
    span: u64,
    index_b: &mut [MaybeUninit<i64>],
) {
    let mut slot = vec![0u32; span as usize + 1];
    for b in &out.pairs_b {
        slot[(b.key() - lo) as usize] = 1;
    }
    let mut next = 0u32;
    for (k, s) in slot.iter_mut().enumerate() {
        if *s != 0 {
            out.labels_b.push(T::from_key(lo + k as u64));
            *s = next;
            next += 1;
        }
    }
    let mut areas_b = vec![0; next as usize];
    for ((b, &n), place) in out.pairs_b.iter().zip(&out.counts).zip(index_b) {
        let j = slot[(b.key() - lo) as usize];
        place.write(j as i64);
        areas_b[j as usize] += n;
    }
    out.areas_b = areas_b;
}

/// B's labels at most, for every this many pairs, that `margin_b_hashed` counts; past them
/// sorting the pairs costs less than numbering a label per pair or two.
const PAIRS_PER_HASHED_LABEL: usize = 4;
/// B's labels at most that `margin_b_hashed` counts in any table: its slots (16 bytes, twice
/// as many) fill the L2 cache, and where there are more, finding out (a pass that stops at
/// the first label past them) costs little beside the sort that follows (noise: every pair
/// a new label, a table of a quarter of the pairs was a seventh of the call).
const HASHED_LABELS_MAX: usize = 1 << 16;
/// Probe steps a lookup takes on average at most before `margin_b_hashed` gives up (keys
/// that collide in its table, as ids of a regular stride might): sorting costs the same
/// whatever the keys.
const HASHED_PROBES: usize = 4;

/// `margin_b` where B has few labels next to its pairs (a label in several pairs, as where
/// the images overlap in larger objects) and a wide key range: each pair's label numbered
/// through a hash table of B's labels, and only those sorted, rather than a sort of every
/// pair. Returns false, having written nothing of `out`, where the labels are more than one
/// in `PAIRS_PER_HASHED_LABEL` pairs or collide: then the caller sorts. Each pair's
/// place is first its label's slot, then the label's place among the sorted labels.
fn margin_b_hashed<T: Label>(out: &mut Contingency<T>, index_b: &mut [MaybeUninit<i64>]) -> bool {
    let p = out.pairs_b.len();
    let most = (p / PAIRS_PER_HASHED_LABEL).min(HASHED_LABELS_MAX);
    // At most half full, so that probes stay short.
    let slots = (2 * most).next_power_of_two().max(16);
    let shift = 64 - slots.trailing_zeros();
    const EMPTY: u32 = u32::MAX;
    // (label key, the label's number in first-seen order) a slot, and a label.
    let mut table = vec![(0u64, EMPTY); slots];
    let mut seen: Vec<(u64, u32)> = Vec::with_capacity(most);
    let (mut probes, budget) = (0usize, HASHED_PROBES * p);
    // The process's keyed hash, as the pair tables use: ids cannot be chosen to collide.
    let hash = HashKey::process();
    for (b, place) in out.pairs_b.iter().zip(index_b.iter_mut()) {
        let key = b.key();
        let mut at = (hash.one(key) >> shift) as usize;
        loop {
            let (k, id) = table[at];
            if id == EMPTY {
                if seen.len() == most {
                    return false;
                }
                table[at] = (key, seen.len() as u32);
                seen.push(table[at]);
                break;
            }
            if k == key {
                break;
            }
            at = (at + 1) & (slots - 1);
            probes += 1;
        }
        if probes > budget {
            return false;
        }
        place.write(table[at].1 as i64);
    }
    // The labels sorted, and each one's place among them by its first-seen number.
    seen.sort_unstable_by_key(|x| x.0);
    let mut place_of = vec![0i64; seen.len()];
    for (j, &(_, id)) in seen.iter().enumerate() {
        place_of[id as usize] = j as i64;
    }
    let mut areas_b = vec![0u64; seen.len()];
    for (place, &n) in index_b.iter_mut().zip(&out.counts) {
        // SAFETY: the loop above wrote every place (it returned before any it did not).
        let j = place_of[unsafe { place.assume_init() } as usize];
        place.write(j);
        areas_b[j as usize] += n;
    }
    out.labels_b = seen.iter().map(|x| T::from_key(x.0)).collect();
    out.areas_b = areas_b;
    true
}

/// `margin_b` by sorting (b, pair, count) items by B's key (`span` past `lo` at most).
fn margin_b_sorted<T: Label>(
    out: &mut Contingency<T>,
    lo: u64,
    span: u64,
    index_b: &mut [MaybeUninit<i64>],
    mut spare: Spare,
    helper: Option<&rayon::ThreadPool>,
) {
    let p = out.pairs_b.len();
    let bits = bits_of(span);
    let ones = out.counts.iter().all(|&n| n == 1);
    if bits <= 32 && ones {
        // (b, pair) in one word; every count is one.
        let mut by_b = spare.take(p);
        by_b.extend(
            (out.pairs_b.iter().enumerate()).map(|(i, b)| ((b.key() - lo) << 32) | i as u64),
        );
        let mut tmp = spare.take(p);
        sort_by_bits_on(&mut by_b, &mut tmp, bits, |&x| x >> 32, helper);
        let split = |&x: &u64| (x >> 32, x & 0xFFFF_FFFF, 1);
        number_b(out, lo, &by_b, index_b, split, &mut tmp);
    } else if bits <= 32 {
        // Items of two words, which the spare buffers cannot hold: they go before the items
        // are made, and the grouping scratch is made after the sort has freed its own.
        drop(spare);
        let mut by_b: Vec<(u64, u64)> = collected(
            p,
            (out.pairs_b.iter().zip(&out.counts).enumerate())
                .map(|(i, (b, &n))| (((b.key() - lo) << 32) | i as u64, n)),
        );
        sort_by_bits(&mut by_b, bits, |x| x.0 >> 32);
        let split = |x: &(u64, u64)| (x.0 >> 32, x.0 & 0xFFFF_FFFF, x.1);
        number_b(out, lo, &by_b, index_b, split, &mut Vec::new());
    } else {
        // Keys of more than 32 bits: (b, pair), and the count looked up (64-bit ids only).
        drop(spare);
        let mut by_b: Vec<(u64, u64)> = collected(
            p,
            (out.pairs_b.iter().enumerate()).map(|(i, b)| (b.key() - lo, i as u64)),
        );
        sort_by_bits(&mut by_b, bits, |x| x.0);
        let counts = std::mem::take(&mut out.counts);
        let split = |x: &(u64, u64)| (x.0, x.1, counts[x.1 as usize]);
        number_b(out, lo, &by_b, index_b, split, &mut Vec::new());
        out.counts = counts;
    }
}

/// Pairs from which `number_b` writes `index_b` in groups: past this its places (8 bytes
/// each) spread over more than the L2 cache, and writing them in B's order, each at a random
/// place, misses the cache at nearly every write (at 2^32 labels a side those writes were a
/// fifth of the call).
const GROUPED_FROM: usize = 1 << 17;
/// A group's pairs, log2: 16,384 places, 128 KiB of `index_b`, in L2 while it is written.
const GROUP_BITS: u32 = 14;
/// Groups at most, log2: the write streams of the grouping pass.
const GROUPS_BITS: u32 = 10;

/// Labels, areas and positions of B from items sorted by B's key, `split` giving an item's
/// (key - lo, pair, count), where each pair is in `by_b` once; `index_b` gets the place of
/// every pair. Many pairs are first grouped by their position, in `scratch`, so that each
/// group's places are written while they are in the cache.
fn number_b<T: Label, I>(
    out: &mut Contingency<T>,
    lo: u64,
    by_b: &[I],
    index_b: &mut [MaybeUninit<i64>],
    split: impl Fn(&I) -> (u64, u64, u64),
    scratch: &mut Vec<u64>,
) {
    let n = by_b.len();
    if n < GROUPED_FROM {
        number_b_walk(out, lo, by_b, &split, |i, j| {
            index_b[i as usize].write(j as i64);
        });
        return;
    }
    // Group g holds the pairs `g << shift ..` up to the next group's first: each pair is in
    // `by_b` once, so a group's items fill exactly its own range of `scratch`.
    let shift = GROUP_BITS.max(bits_of(n as u64 - 1).saturating_sub(GROUPS_BITS));
    let groups = ((n - 1) >> shift) + 1;
    let end = |g: usize| ((g + 1) << shift).min(n);
    let mut next: Vec<usize> = (0..groups).map(|g| g << shift).collect();
    scratch.clear();
    scratch.reserve(n);
    let grouped = &mut scratch.spare_capacity_mut()[..n];
    number_b_walk(out, lo, by_b, &split, |i, j| {
        let g = (i >> shift) as usize;
        grouped[next[g]].write((i << 32) | j as u64);
        next[g] += 1;
    });
    // Each group got as many items as its range holds (not more: the ranges are disjoint), so
    // every place of `grouped` was written once.
    assert!(
        (0..groups).all(|g| next[g] == end(g)),
        "a pair is missing from B's order"
    );
    // SAFETY: all n places were written, by the assertion just above.
    unsafe { scratch.set_len(n) };
    for &x in scratch.iter() {
        index_b[(x >> 32) as usize].write((x & 0xFFFF_FFFF) as i64);
    }
}

/// `number_b`'s pass over the items in B's order: B's labels and areas written, and `place`
/// told the place `j` of each pair `i`.
fn number_b_walk<T: Label, I>(
    out: &mut Contingency<T>,
    lo: u64,
    by_b: &[I],
    split: impl Fn(&I) -> (u64, u64, u64),
    mut place: impl FnMut(u64, u32),
) {
    // At most a label per item, written in one pass and cut to size (as in `emit`).
    let n = by_b.len();
    let mut labels_b: Vec<T> = huge_vec(n);
    let mut areas_b: Vec<u64> = huge_vec(n);
    let labels = &mut labels_b.spare_capacity_mut()[..n];
    let areas = &mut areas_b.spare_capacity_mut()[..n];
    let (mut j, mut area) = (0, 0);
    for (at, x) in by_b.iter().enumerate() {
        let (kb, i, count) = split(x);
        place(i, j as u32);
        area += count;
        if by_b.get(at + 1).is_none_or(|y| split(y).0 != kb) {
            labels[j].write(T::from_key(lo + kb));
            areas[j].write(area);
            j += 1;
            area = 0;
        }
    }
    // SAFETY: the first `j` places of both were written, and `j <= n`, their capacity.
    unsafe {
        cut_to(&mut labels_b, j);
        cut_to(&mut areas_b, j);
    }
    (out.labels_b, out.areas_b) = (labels_b, areas_b);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::radix::RADIX_FROM;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    /// The plain way: a comparison sort of the triples and a binary search per pair.
    fn by_comparison<T: Label>(
        mut raw: Vec<(T, T, u64)>,
        ig_a: &[T],
        ig_b: &[T],
    ) -> Contingency<T> {
        raw.retain(|(a, b, _)| !ig_a.contains(a) && !ig_b.contains(b));
        raw.sort_unstable_by_key(|x| (x.0, x.1));
        let mut out = Contingency::default();
        for (a, b, n) in raw {
            if out.pairs_a.last() == Some(&a) && out.pairs_b.last() == Some(&b) {
                *out.counts.last_mut().unwrap() += n;
            } else {
                out.pairs_a.push(a);
                out.pairs_b.push(b);
                out.counts.push(n);
            }
        }
        out.labels_a = out.pairs_a.clone();
        out.labels_a.dedup();
        out.labels_b = out.pairs_b.clone();
        out.labels_b.sort_unstable();
        out.labels_b.dedup();
        out.areas_a = vec![0; out.labels_a.len()];
        out.areas_b = vec![0; out.labels_b.len()];
        for k in 0..out.counts.len() {
            let ia = out.labels_a.binary_search(&out.pairs_a[k]).unwrap();
            let ib = out.labels_b.binary_search(&out.pairs_b[k]).unwrap();
            out.index_a.push(ia as i64);
            out.index_b.push(ib as i64);
            out.areas_a[ia] += out.counts[k];
            out.areas_b[ib] += out.counts[k];
        }
        out
    }

    macro_rules! finish_test {
        ($name:ident, $t:ty) => {
            #[test]
            fn $name() {
                let mut rng = StdRng::seed_from_u64(3);
                // Below and above RADIX_FROM and the sort's cache-sized buckets; narrow ranges
                // (a 32-bit key and its count in one word), full ranges (wide keys, B's
                // marginal sorted), the extremes, duplicates as partial tables give them;
                // counts of one (bare keys), small, and past u32 (the wide items).
                for n in [
                    0usize,
                    1,
                    5,
                    RADIX_FROM - 1,
                    RADIX_FROM,
                    3000,
                    40_000,
                    100_000,
                ] {
                    // Spreads of A and B: (300, 0) packs a few bits of A with all of B's.
                    for (spread_a, spread_b) in [(3u32, 3u32), (300, 300), (0, 0), (300, 0)] {
                        let label = |rng: &mut StdRng, spread: u32| -> $t {
                            match spread {
                                0 => rng.gen::<$t>(),
                                s => match rng.gen_range(0..s + 2) {
                                    0 => <$t>::MIN,
                                    1 => <$t>::MAX,
                                    x => (x as $t).wrapping_sub(s as $t / 2),
                                },
                            }
                        };
                        for counts in [1u64, 50, 1 << 40] {
                            let raw: Vec<($t, $t, u64)> = (0..n)
                                .map(|_| {
                                    let a = label(&mut rng, spread_a);
                                    (a, label(&mut rng, spread_b), rng.gen_range(1..=counts))
                                })
                                .collect();
                            check_finish(raw, &[0 as $t, <$t>::MAX]);
                        }
                    }
                }
            }
        };
    }

    /// `finish` against the plain way on `raw`, with and without the (sorted) `ignore`
    /// labels, and sorted already (as the dense strategy hands its cells over).
    fn check_finish<T: Label>(mut raw: Vec<(T, T, u64)>, ignore: &[T]) {
        assert_eq!(
            finish(raw.clone(), &[], &[]),
            by_comparison(raw.clone(), &[], &[])
        );
        assert_eq!(
            finish(raw.clone(), ignore, &ignore[..1]),
            by_comparison(raw.clone(), ignore, &ignore[..1])
        );
        raw.sort_unstable_by_key(|x| (x.0, x.1));
        assert_eq!(
            finish(raw.clone(), &[], ignore),
            by_comparison(raw, &[], ignore)
        );
    }

    finish_test!(finish_u8, u8);
    finish_test!(finish_i8, i8);
    finish_test!(finish_u16, u16);
    finish_test!(finish_i16, i16);
    finish_test!(finish_u32, u32);
    finish_test!(finish_i32, i32);
    finish_test!(finish_u64, u64);
    finish_test!(finish_i64, i64);

    #[test]
    fn b_numbered_in_groups_past_the_cache() {
        // Enough pairs that `number_b` groups its writes, B spread over its whole type (B's
        // marginal sorted), in each of its three item shapes: u32 keys with counts of one and
        // with counts, and 64-bit keys; the group count not a power of two.
        let mut rng = StdRng::seed_from_u64(5);
        let n = 3 * GROUPED_FROM + 12_345;
        for counts in [1u64, 50] {
            let raw: Vec<(u32, u32, u64)> = (0..n)
                .map(|_| (rng.gen_range(0..70), rng.gen(), rng.gen_range(1..=counts)))
                .collect();
            check_finish(raw, &[0, u32::MAX]);
        }
        let raw: Vec<(u64, u64, u64)> = (0..n).map(|_| (rng.gen(), rng.gen(), 1)).collect();
        check_finish(raw, &[0, u64::MAX]);
    }

    #[test]
    fn few_wide_b_labels_numbered_through_their_table() {
        // B's labels few next to the pairs but spread over the whole type (B's marginal by
        // hashing), just under and over the labels it takes (then sorted), with repeats.
        let mut rng = StdRng::seed_from_u64(13);
        for (n, labels) in [
            (40usize, 3usize),
            (3000, 60),
            (3000, 749),
            (3000, 751),
            (100_000, 2000),
        ] {
            let wide: Vec<u64> = (0..labels).map(|_| rng.gen()).collect();
            for counts in [1u64, 50] {
                let raw32: Vec<(u32, u32, u64)> = (0..n)
                    .map(|_| {
                        let b = wide[rng.gen_range(0..labels)] as u32;
                        (rng.gen_range(0..100), b, rng.gen_range(1..=counts))
                    })
                    .collect();
                check_finish(raw32, &[0, u32::MAX]);
                let raw64: Vec<(i64, i64, u64)> = (0..n)
                    .map(|_| {
                        let b = wide[rng.gen_range(0..labels)] as i64;
                        (rng.gen_range(-50..50), b, rng.gen_range(1..=counts))
                    })
                    .collect();
                check_finish(raw64, &[0, i64::MAX]);
            }
        }
    }

    #[test]
    fn sorted_pixels_give_the_table_of_their_triples() {
        // The sort strategy on noise over the whole u32 range (64-bit keys, its buffers taken
        // over by B's marginal) and over a narrow one (u32 keys), against the plain way.
        let mut rng = StdRng::seed_from_u64(9);
        let n = 2 * GROUPED_FROM + 777;
        for top in [u32::MAX, 3000] {
            let a: Vec<u32> = (0..n).map(|_| rng.gen_range(0..=top)).collect();
            let b: Vec<u32> = (0..n).map(|_| rng.gen_range(0..=top)).collect();
            let got = by_sort(&a, &b, None, &[], &[]).unwrap();
            let raw = a.iter().zip(&b).map(|(&x, &y)| (x, y, 1)).collect();
            assert_eq!(got, by_comparison(raw, &[], &[]), "labels up to {top}");
        }
    }

    #[test]
    fn sorted_pixels_on_two_threads_give_the_table_of_one() {
        // A frame large enough that its passes split, with keys of 32 and 64 bits, unmasked
        // (the keys written in two halves) and masked with an ignored label (in one pass).
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let mut rng = StdRng::seed_from_u64(19);
        let n = crate::radix::SPLIT_FROM + 4321;
        let m: Vec<bool> = (0..n).map(|i| i % 7 != 0).collect();
        for top in [u32::MAX, 60_000] {
            let a: Vec<u32> = (0..n).map(|_| rng.gen_range(0..=top)).collect();
            let b: Vec<u32> = (0..n).map(|_| rng.gen_range(0..=top)).collect();
            for (mask, ignore) in [(None, &[][..]), (Some(&m[..]), &[0u32, 5][..])] {
                let one = by_sort_on(&a, &b, mask, ignore, &[], None).unwrap();
                let two = by_sort_on(&a, &b, mask, ignore, &[], Some(&pool)).unwrap();
                assert_eq!(one, two, "labels up to {top}, masked {}", mask.is_some());
                let raw = (0..n)
                    .filter(|&i| mask.is_none_or(|m| m[i]))
                    .map(|i| (a[i], b[i], 1))
                    .collect();
                assert_eq!(one, by_comparison(raw, ignore, &[]));
            }
        }
    }

    #[test]
    fn keys_sort_like_labels() {
        let v = [i64::MIN, -1, 0, 1, i64::MAX];
        assert!(v.windows(2).all(|w| w[0].key() < w[1].key()));
        assert!(v.iter().all(|&x| i64::from_key(x.key()) == x));
        let w = [i8::MIN, -1, 0, 1, i8::MAX];
        assert!(w.windows(2).all(|p| p[0].key() < p[1].key()));
        assert!(w.iter().all(|&x| i8::from_key(x.key()) == x));
    }
}
