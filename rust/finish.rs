//! The finished table of one image pair: the counted pairs sorted by (a, b) with
//! duplicates summed (partial tables of blocks repeat pairs), and both marginals.
//!
//! Sorting is most of this work once there are many pairs, so pairs are sorted as
//! fixed-width unsigned keys by a least-significant-digit radix sort, a byte at a
//! time, skipping every byte that is the same in all keys (the high bytes of small labels):
//! a few linear passes instead of a comparison sort's log2(P) rounds of branches.
//! Small tables, where the passes' fixed cost dominates, use the standard sort.

use crate::table::Label;

/// The finished table of one image pair: pairs sorted by (a, b), and the marginals.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Contingency<T> {
    pub pairs_a: Vec<T>,
    pub pairs_b: Vec<T>,
    pub counts: Vec<u64>,
    /// Position of each pair's labels in `labels_a` / `labels_b`.
    pub index_a: Vec<u32>,
    pub index_b: Vec<u32>,
    pub labels_a: Vec<T>,
    pub areas_a: Vec<u64>,
    pub labels_b: Vec<T>,
    pub areas_b: Vec<u64>,
}

/// Below this many items the standard sort is faster than the radix passes.
const RADIX_FROM: usize = 512;

/// A pair as one sort key: `hi` then `lo`, each an order-preserving unsigned key.
/// Labels of up to 32 bits pack both into `lo` (and leave `hi` zero), so their pairs
/// sort on 8 bytes at most.
#[derive(Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Debug)]
struct PairKey {
    hi: u64,
    lo: u64,
}

impl PairKey {
    #[inline(always)]
    fn new<T: Label>(a: T, b: T) -> Self {
        if T::BYTES <= 4 {
            PairKey {
                hi: 0,
                lo: (a.key() << 32) | b.key(),
            }
        } else {
            PairKey {
                hi: a.key(),
                lo: b.key(),
            }
        }
    }

    #[inline(always)]
    fn labels<T: Label>(self) -> (T, T) {
        if T::BYTES <= 4 {
            (
                T::from_key(self.lo >> 32),
                T::from_key(self.lo & 0xFFFF_FFFF),
            )
        } else {
            (T::from_key(self.hi), T::from_key(self.lo))
        }
    }

    /// Digit `d` of the key, least significant first: `DIGITS_64` digits of `lo`, then of `hi`.
    #[inline(always)]
    fn digit(&self, d: usize) -> usize {
        if d < DIGITS_64 {
            digit(self.lo, d)
        } else {
            digit(self.hi, d - DIGITS_64)
        }
    }
}

/// Bits of one radix digit: 256 buckets, few enough write streams for the TLB and L1
/// (11 bits, 2,048 streams, made a pass over 4 M pairs 1.5-2 times slower here).
const DIGIT_BITS: usize = 8;
/// Digits of a 64-bit key.
const DIGITS_64: usize = 64_usize.div_ceil(DIGIT_BITS);

#[inline(always)]
fn digit(key: u64, d: usize) -> usize {
    ((key >> (DIGIT_BITS * d)) & ((1 << DIGIT_BITS) - 1)) as usize
}

/// Sort `v` by the `digits` low digits of its key, least significant first (stable
/// passes, so the result is sorted by the whole key). Passes over a digit that every
/// key shares are skipped. `tmp` is scratch space, left with unspecified content.
#[inline(never)]
fn radix_sort<I: Copy>(
    v: &mut Vec<I>,
    tmp: &mut Vec<I>,
    digits: usize,
    digit: impl Fn(&I, usize) -> usize,
) {
    let n = v.len();
    let mut hist = vec![[0usize; 1 << DIGIT_BITS]; digits];
    for x in v.iter() {
        for (d, h) in hist.iter_mut().enumerate() {
            h[digit(x, d)] += 1;
        }
    }
    tmp.clear();
    tmp.reserve(n);
    for (d, h) in hist.iter().enumerate() {
        if h.contains(&n) {
            continue; // every key has the same digit here
        }
        let mut next = [0usize; 1 << DIGIT_BITS];
        let mut sum = 0;
        for (slot, &c) in next.iter_mut().zip(h.iter()) {
            *slot = sum;
            sum += c;
        }
        let out = tmp.as_mut_ptr();
        for x in v.iter() {
            let k = digit(x, d);
            // SAFETY: `next[k]` runs over the positions of bucket k, which the
            // histogram sized; together the buckets cover 0..n exactly once, and
            // `tmp` has capacity n.
            unsafe { out.add(next[k]).write(*x) };
            next[k] += 1;
        }
        // SAFETY: all n positions were written above.
        unsafe { tmp.set_len(n) };
        std::mem::swap(v, tmp);
    }
}

/// A pair as one sort key that orders like (a, b): one word for labels of up to 32 bits, a
/// `PairKey` for wider ones.
trait SortKey: Copy + Ord + Default {
    /// Radix digits of the key.
    const DIGITS: usize;
    fn of<T: Label>(a: T, b: T) -> Self;
    fn labels<T: Label>(self) -> (T, T);
    fn digit(&self, d: usize) -> usize;
}

impl SortKey for u64 {
    const DIGITS: usize = DIGITS_64;
    #[inline(always)]
    fn of<T: Label>(a: T, b: T) -> Self {
        (a.key() << 32) | b.key()
    }
    #[inline(always)]
    fn labels<T: Label>(self) -> (T, T) {
        (T::from_key(self >> 32), T::from_key(self & 0xFFFF_FFFF))
    }
    #[inline(always)]
    fn digit(&self, d: usize) -> usize {
        digit(*self, d)
    }
}

impl SortKey for PairKey {
    const DIGITS: usize = 2 * DIGITS_64;
    #[inline(always)]
    fn of<T: Label>(a: T, b: T) -> Self {
        PairKey::new(a, b)
    }
    #[inline(always)]
    fn labels<T: Label>(self) -> (T, T) {
        PairKey::labels(self)
    }
    #[inline(always)]
    fn digit(&self, d: usize) -> usize {
        PairKey::digit(self, d)
    }
}

/// Sort raw (a, b, n) triples, sum duplicates (from merged partial tables), drop
/// ignored labels and derive both marginals. `ignore_a` / `ignore_b` must be sorted.
#[inline(never)]
pub fn finish<T: Label>(raw: Vec<(T, T, u64)>, ignore_a: &[T], ignore_b: &[T]) -> Contingency<T> {
    if T::BYTES <= 4 {
        finish_keyed::<T, u64>(raw, ignore_a, ignore_b)
    } else {
        finish_keyed::<T, PairKey>(raw, ignore_a, ignore_b)
    }
}

fn finish_keyed<T: Label, K: SortKey>(
    raw: Vec<(T, T, u64)>,
    ignore_a: &[T],
    ignore_b: &[T],
) -> Contingency<T> {
    let filter = !ignore_a.is_empty() || !ignore_b.is_empty();
    // For 32-bit labels and narrower the items are as large as the triples: collected in place.
    let mut items: Vec<(K, u64)> = raw
        .into_iter()
        .filter(|&(a, b, _)| {
            !filter || (ignore_a.binary_search(&a).is_err() && ignore_b.binary_search(&b).is_err())
        })
        .map(|(a, b, n)| (K::of(a, b), n))
        .collect();
    // The dense strategy hands its table over already sorted: one pass sees it.
    if !items.windows(2).all(|w| w[0].0 <= w[1].0) {
        if items.len() < RADIX_FROM {
            items.sort_unstable_by_key(|x| x.0);
        } else {
            let mut tmp = Vec::new();
            radix_sort(&mut items, &mut tmp, K::DIGITS, |x, d| x.0.digit(d));
        }
    }
    // Sum repeats in place.
    let mut kept = 0;
    for i in 0..items.len() {
        if kept > 0 && items[kept - 1].0 == items[i].0 {
            items[kept - 1].1 += items[i].1;
        } else {
            items[kept] = items[i];
            kept += 1;
        }
    }
    items.truncate(kept);
    let mut out = Contingency::default();
    let p = items.len();
    out.pairs_a.reserve_exact(p);
    out.pairs_b.reserve_exact(p);
    out.counts.reserve_exact(p);
    for &(k, n) in &items {
        let (a, b) = k.labels::<T>();
        out.pairs_a.push(a);
        out.pairs_b.push(b);
        out.counts.push(n);
    }
    drop(items);
    // A's marginal follows the sort order directly.
    out.index_a.reserve_exact(p);
    for (&a, &n) in out.pairs_a.iter().zip(&out.counts) {
        if out.labels_a.last() == Some(&a) {
            *out.areas_a.last_mut().unwrap() += n;
        } else {
            out.labels_a.push(a);
            out.areas_a.push(n);
        }
        out.index_a.push((out.labels_a.len() - 1) as u32);
    }
    margin_b(&mut out);
    out
}

/// B's marginal and `index_b`, which need B's own order: a direct array over B's key range
/// where that range is small next to the pairs, else a sort of (b, pair).
fn margin_b<T: Label>(out: &mut Contingency<T>) {
    let p = out.pairs_b.len();
    let (lo, hi) = out.pairs_b.iter().fold((u64::MAX, 0), |(lo, hi), b| {
        (lo.min(b.key()), hi.max(b.key()))
    });
    out.index_b = vec![0; p];
    if p == 0 {
        return;
    }
    let span = hi - lo;
    if span < (4 * p as u64).max(1 << 16) {
        // Position of each present label among the present ones, by a prefix count.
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
        out.areas_b = vec![0; next as usize];
        for (i, (b, &n)) in out.pairs_b.iter().zip(&out.counts).enumerate() {
            let j = slot[(b.key() - lo) as usize];
            out.index_b[i] = j;
            out.areas_b[j as usize] += n;
        }
        return;
    }
    let mut by_b: Vec<(u64, u32)> = out
        .pairs_b
        .iter()
        .enumerate()
        .map(|(i, &b)| (b.key(), i as u32))
        .collect();
    if by_b.len() < RADIX_FROM {
        by_b.sort_unstable();
    } else {
        let mut tmp = Vec::new();
        radix_sort(&mut by_b, &mut tmp, DIGITS_64, |x, d| digit(x.0, d));
    }
    let mut last = None;
    for &(kb, i) in &by_b {
        if last != Some(kb) {
            last = Some(kb);
            out.labels_b.push(T::from_key(kb));
            out.areas_b.push(0);
        }
        let j = out.labels_b.len() - 1;
        out.index_b[i as usize] = j as u32;
        out.areas_b[j] += out.counts[i as usize];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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
            out.index_a.push(ia as u32);
            out.index_b.push(ib as u32);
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
                // Below and above RADIX_FROM; narrow ranges (bytes skipped), full
                // ranges, the extremes, and duplicates as partial tables give them.
                for n in [0usize, 1, 5, RADIX_FROM - 1, RADIX_FROM, 3000, 20_000] {
                    for spread in [3u32, 300, 0] {
                        let label = |rng: &mut StdRng| -> $t {
                            match spread {
                                0 => rng.gen::<$t>(),
                                s => match rng.gen_range(0..s + 2) {
                                    0 => <$t>::MIN,
                                    1 => <$t>::MAX,
                                    x => (x as $t).wrapping_sub(s as $t / 2),
                                },
                            }
                        };
                        let raw: Vec<($t, $t, u64)> = (0..n)
                            .map(|_| (label(&mut rng), label(&mut rng), rng.gen_range(1..50)))
                            .collect();
                        let ignore = [0 as $t, <$t>::MAX];
                        assert_eq!(
                            finish(raw.clone(), &[], &[]),
                            by_comparison(raw.clone(), &[], &[])
                        );
                        assert_eq!(
                            finish(raw.clone(), &ignore, &ignore[..1]),
                            by_comparison(raw, &ignore, &ignore[..1])
                        );
                    }
                }
            }
        };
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
    fn keys_sort_like_labels() {
        let v = [i64::MIN, -1, 0, 1, i64::MAX];
        assert!(v.windows(2).all(|w| w[0].key() < w[1].key()));
        assert!(v.iter().all(|&x| i64::from_key(x.key()) == x));
        let w = [i8::MIN, -1, 0, 1, i8::MAX];
        assert!(w.windows(2).all(|p| p[0].key() < p[1].key()));
        assert!(w.iter().all(|&x| i8::from_key(x.key()) == x));
    }
}
