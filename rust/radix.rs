//! Sorting items by the low bits of a key: the finish's sorts of crowded tables.
//!
//! A least-significant-digit radix sort over a large array reads and writes the whole
//! array once per digit, from memory. Here one most-significant-digit pass first scatters
//! the items into buckets of about `CACHE_BYTES` each (one pass from memory), and each
//! bucket is then sorted by its remaining digits in the cache: LSD passes where its keys are
//! dense, one more MSD pass into parts of an item or two where they are sparse (a 64-bit key
//! per pixel of noise). Digits that every key of a bucket shares cost no pass. Only the `bits` low bits of the
//! key are sorted on: the finish packs both labels into the fewest bits their ranges need.

use std::mem::size_of;
use std::ops::Range;

use crate::parallel::both;

/// Below this many items the standard sort is faster than the radix passes.
pub const RADIX_FROM: usize = 512;

/// Bits of one in-cache digit: 256 buckets, few enough write streams for L1.
const DIGIT_BITS: u32 = 8;
/// A bucket of the first pass, with the scratch of its passes, fits in an L2 of 1 MiB.
const CACHE_BYTES: usize = 256 << 10;
/// Bits of the first pass at most: more write streams than this thrash the TLB.
const MSD_BITS: u32 = 10;

#[inline(always)]
fn low(key: u64, bits: u32) -> u64 {
    if bits >= 64 {
        key
    } else {
        key & ((1u64 << bits) - 1)
    }
}

/// Sort `v` by the low `bits` bits of `key(item)`. Items with equal sort bits end up
/// adjacent in an unspecified order (the callers merge or number them, and their result
/// does not depend on the order).
pub fn sort_by_bits<I: Copy + Send + Sync>(
    v: &mut Vec<I>,
    bits: u32,
    key: impl Fn(&I) -> u64 + Copy + Sync,
) {
    sort_by_bits_on(v, &mut Vec::new(), bits, key, None);
}

/// `sort_by_bits` with `tmp` as its scratch (emptied first, and grown only where it holds
/// fewer than `v.len()` items): a buffer of an earlier step of the caller's, whose pages are
/// mapped already. The sorted items may end in either vector's allocation; `tmp` comes back
/// with the other one, its contents unspecified.
///
/// With a `helper` and many items, the passes over the whole array are shared with one of
/// its threads: the first pass's histogram and scatter each split in two halves of the items,
/// and the buckets after it in two runs of about half the items each. The items end in the
/// same order as on one thread (a bucket's items of the first half before the second's, as
/// one pass in order puts them).
pub fn sort_by_bits_on<I: Copy + Send + Sync>(
    v: &mut Vec<I>,
    tmp: &mut Vec<I>,
    bits: u32,
    key: impl Fn(&I) -> u64 + Copy + Sync,
    helper: Option<&rayon::ThreadPool>,
) {
    let n = v.len();
    if bits == 0 || n < 2 {
        return;
    }
    if n < RADIX_FROM {
        v.sort_unstable_by_key(|x| low(key(x), bits));
        return;
    }
    tmp.clear();
    if tmp.capacity() < n {
        *tmp = crate::table::huge_vec(n);
    }
    let fits = CACHE_BYTES / size_of::<I>().max(1);
    // In the cache already, or two digits at most: plain LSD passes.
    if bits <= 2 * DIGIT_BITS {
        // SAFETY: `lsd` writes all of `tmp[..n]` before reading any of it (every pass
        // writes every position), and it is only read where a pass wrote it.
        unsafe { tmp.set_len(n) };
        if lsd(v, tmp, bits, key) {
            v.copy_from_slice(tmp);
        }
        return;
    }
    if n <= fits {
        tmp.extend_from_slice(v);
        in_cache(v, tmp, bits, key);
        return;
    }
    // Bits of the first pass: enough buckets that each fits the cache.
    let want = (n / fits).next_power_of_two().trailing_zeros() + 1;
    let top = want.clamp(DIGIT_BITS, MSD_BITS).min(bits);
    let shift = bits - top;
    let buckets = 1usize << top;
    let bucket = move |x: &I| (low(key(x), bits) >> shift) as usize;
    let helper = helper.filter(|_| n >= SPLIT_FROM);
    // The items in two halves, each with its own histogram and its own places in each
    // bucket: the first half's from the bucket's start, the second's after them.
    let (first, second) = v.split_at(if helper.is_some() { n / 2 } else { n });
    let histogram = |part: &[I]| {
        let mut h = vec![0usize; buckets];
        for x in part {
            h[bucket(x)] += 1;
        }
        h
    };
    let (h1, h2) = both(helper, || histogram(first), || histogram(second));
    let mut start = vec![0usize; buckets + 1];
    for k in 0..buckets {
        start[k + 1] = start[k] + h1[k] + h2[k];
    }
    let mut next1 = start[..buckets].to_vec();
    let mut next2: Vec<usize> = next1.iter().zip(&h1).map(|(s, c)| s + c).collect();
    let out = Places(tmp.as_mut_ptr());
    let (out1, out2) = (&out, &out);
    both(
        helper,
        // SAFETY: each half's `next[k]` runs over the places of its own items of bucket k,
        // which its histogram counted; together the halves and buckets cover 0..n once,
        // within `tmp`'s capacity n, and no place is written by both halves.
        || unsafe { scatter(first, out1.0, &mut next1, bucket) },
        || unsafe { scatter(second, out2.0, &mut next2, bucket) },
    );
    // SAFETY: every position of 0..n was written above.
    unsafe { tmp.set_len(n) };
    // Each bucket by its remaining bits, with the same range of `v` (now spare) as scratch:
    // the buckets in two runs of about half the items each, a run for each thread.
    let split = if helper.is_some() {
        start.partition_point(|&s| s < n / 2).min(buckets)
    } else {
        buckets
    };
    let at = start[split];
    let (sorted1, sorted2) = tmp.split_at_mut(at);
    let (spare1, spare2) = v.split_at_mut(at);
    let sort_buckets = |sorted: &mut [I], spare: &mut [I], ks: Range<usize>, base: usize| {
        for k in ks {
            let (s, e) = (start[k] - base, start[k + 1] - base);
            if e - s < 2 || shift == 0 {
                continue;
            }
            in_cache(&mut sorted[s..e], &mut spare[s..e], shift, key);
        }
    };
    both(
        helper,
        || sort_buckets(sorted1, spare1, 0..split, 0),
        || sort_buckets(sorted2, spare2, split..buckets, at),
    );
    std::mem::swap(v, tmp);
}

/// Items at least for the passes of `sort_by_bits_on` to be shared with a second thread:
/// below, waking it costs about what it would save.
pub const SPLIT_FROM: usize = 1 << 18;

/// The start of an array that two threads write at disjoint places.
struct Places<I>(*mut I);

// SAFETY: `Places` only carries the pointer to the threads of one `sort_by_bits_on`, which
// write disjoint places of the array it points to, while that array is borrowed.
unsafe impl<I: Send> Sync for Places<I> {}

/// Write each item of `from` at its bucket's next place of `out`, and move that place on.
///
/// # Safety
/// `bucket` of every item is an index of `next`, and the places `next[k]` runs over (as many
/// as `from` has items of bucket k) are places of `out`'s allocation that nothing else
/// reads or writes meanwhile.
unsafe fn scatter<I: Copy>(
    from: &[I],
    out: *mut I,
    next: &mut [usize],
    bucket: impl Fn(&I) -> usize,
) {
    for x in from {
        let k = bucket(x);
        // SAFETY: the caller's contract.
        unsafe { out.add(next[k]).write(*x) };
        next[k] += 1;
    }
}

/// Below this many items a bucket is sorted by insertion.
const INSERTION_BELOW: usize = 24;
/// Bits of an in-cache MSD pass at most: 16,384 counters, 64 KiB, beside a bucket in L2.
const PART_BITS: u32 = 14;

/// Sort a bucket that fits the cache by the low `bits` bits of its keys, `spare` (of the
/// same length) as scratch. Dense keys (many items for their bits) take LSD passes, one per
/// digit. Sparse ones (a 64-bit key per pixel of noise) would pay a pass for every digit
/// although the top few already set the order: they take one MSD pass on enough top bits to
/// leave parts of an item or two, each part then sorted by insertion (a part that comes out
/// large, where keys cluster, is sorted the same way on its remaining bits).
fn in_cache<I: Copy>(bucket: &mut [I], spare: &mut [I], bits: u32, key: impl Fn(&I) -> u64 + Copy) {
    let n = bucket.len();
    if n < 2 || bits == 0 {
        return;
    }
    if n < INSERTION_BELOW {
        insertion(bucket, |x| low(key(x), bits));
        return;
    }
    let dense = bits <= 3 * DIGIT_BITS || (n as u64) >= 1u64 << (bits - 4).min(63);
    if dense {
        if n < RADIX_FROM {
            bucket.sort_unstable_by_key(|x| low(key(x), bits));
        } else if lsd(bucket, spare, bits, key) {
            bucket.copy_from_slice(spare);
        }
        return;
    }
    // As many top bits as n has, for parts of an item or two: sorting the few parts of
    // three or more by insertion costs less than its mispredicted branches would on parts of
    // four.
    let width = (usize::BITS - n.leading_zeros())
        .clamp(DIGIT_BITS, PART_BITS)
        .min(bits);
    let shift = bits - width;
    let part = |x: &I| (low(key(x), bits) >> shift) as usize;
    let mut start = vec![0u32; (1 << width) + 1];
    for x in bucket.iter() {
        start[part(x) + 1] += 1;
    }
    let mut largest = 0;
    for k in 0..1 << width {
        largest = largest.max(start[k + 1]);
        start[k + 1] += start[k];
    }
    let mut next = start.clone();
    for x in bucket.iter() {
        let k = part(x);
        spare[next[k] as usize] = *x;
        next[k] += 1;
    }
    if (largest as usize) < INSERTION_BELOW {
        // Every part small: the parts are in order, so one insertion pass over the whole
        // bucket moves items only within their part, and costs a compare an item where a
        // walk over the parts mispredicted a branch on every part's size.
        insertion(spare, |x| low(key(x), bits));
        bucket.copy_from_slice(spare);
        return;
    }
    for k in 0..1 << width {
        let (s, e) = (start[k] as usize, start[k + 1] as usize);
        match e - s {
            0 | 1 => {}
            m if m < INSERTION_BELOW => insertion(&mut spare[s..e], |x| low(key(x), shift)),
            // Keys that cluster (a label in many pairs) may share more top bits than the
            // part's: those cost no pass.
            _ => {
                let part = &mut spare[s..e];
                let bits = differing_bits(part, shift, key);
                in_cache(part, &mut bucket[s..e], bits, key)
            }
        }
    }
    bucket.copy_from_slice(spare);
}

/// The low bits of the keys of `v` (their low `bits` bits) below and at the highest bit that
/// not all of them share: sorting on those sorts them the same, the shared ones above cost no
/// pass. 0 where the keys are all equal.
fn differing_bits<I>(v: &[I], bits: u32, key: impl Fn(&I) -> u64) -> u32 {
    let Some(first) = v.first().map(|x| low(key(x), bits)) else {
        return 0;
    };
    let differ = v.iter().fold(0, |d, x| d | (low(key(x), bits) ^ first));
    64 - differ.leading_zeros()
}

/// Insertion sort by `key`: the fastest for the few items of an MSD part.
fn insertion<I: Copy>(v: &mut [I], key: impl Fn(&I) -> u64) {
    for i in 1..v.len() {
        let x = v[i];
        let k = key(&x);
        let mut j = i;
        while j > 0 && key(&v[j - 1]) > k {
            v[j] = v[j - 1];
            j -= 1;
        }
        v[j] = x;
    }
}

/// Bits of an LSD digit at most where the items are many: 4,096 counters a digit, which a
/// bucket of the first pass (about 16,384 items, in the cache) amortises, and 24 bits in two
/// passes rather than three.
const WIDE_DIGIT_BITS: u32 = 12;

/// Stable LSD passes over the low `bits` bits of the keys, one per digit that not every
/// key shares, alternating between `v` and `spare` (of the same length). Returns true when
/// the sorted items ended in `spare`.
fn lsd<I: Copy>(v: &mut [I], spare: &mut [I], bits: u32, key: impl Fn(&I) -> u64) -> bool {
    // Digits of 12 bits where the items are many enough that the counters (4,096 a digit)
    // cost little beside them, of 8 otherwise.
    if v.len() >= 2 << WIDE_DIGIT_BITS && bits > DIGIT_BITS {
        lsd_digits::<{ 1 << WIDE_DIGIT_BITS }, I>(v, spare, bits, key)
    } else {
        lsd_digits::<{ 1 << DIGIT_BITS }, I>(v, spare, bits, key)
    }
}

/// `lsd` with digits of `RADIX` values (a power of two), a constant so that a digit is a
/// mask and the counters are indexed without bounds checks.
fn lsd_digits<const RADIX: usize, I: Copy>(
    v: &mut [I],
    spare: &mut [I],
    bits: u32,
    key: impl Fn(&I) -> u64,
) -> bool {
    let width = RADIX.trailing_zeros();
    let n = v.len();
    let digits = bits.div_ceil(width) as usize;
    assert!(digits <= 64 && spare.len() == n);
    // The sorted bits alone: the top digit may be narrower than the others.
    let sorted = |x: &I| low(key(x), bits);
    let mut hist = vec![[0usize; RADIX]; digits];
    for x in v.iter() {
        let k = sorted(x);
        for (d, h) in hist.iter_mut().enumerate() {
            h[(k >> (width as usize * d)) as usize % RADIX] += 1;
        }
    }
    let mut in_spare = false;
    let mut next = vec![0usize; RADIX];
    for (d, h) in hist.iter().enumerate() {
        if h.contains(&n) {
            continue; // every key has the same digit here
        }
        let mut sum = 0;
        for (slot, &c) in next.iter_mut().zip(h.iter()) {
            *slot = sum;
            sum += c;
        }
        let (from, to): (&[I], &mut [I]) = if in_spare {
            (&*spare, &mut *v)
        } else {
            (&*v, &mut *spare)
        };
        let shift = width as usize * d;
        let digit = |x: &I| (sorted(x) >> shift) as usize % RADIX;
        // SAFETY: every digit is below RADIX, the length of `next`; `next[k]` runs over the
        // positions of digit k, which the histogram sized, and together the digits cover 0..n
        // once, within `to`'s n items, which nothing else touches meanwhile.
        unsafe { scatter(from, to.as_mut_ptr(), &mut next, digit) };
        in_spare = !in_spare;
    }
    in_spare
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    #[test]
    fn in_cache_passes_at_every_width() {
        // A bucket as the first pass leaves it: wide LSD digits (from 8,192 items), narrow
        // ones below, and sparse keys whose parts are all small (one insertion pass over the
        // bucket) or not (clustered keys: parts sorted one by one).
        let mut rng = StdRng::seed_from_u64(11);
        for n in [100usize, 8191, 8192, 20_000] {
            for bits in [9u32, 13, 20, 24, 25, 30, 40, 56, 64] {
                for clustered in [false, true] {
                    let v: Vec<u64> = (0..n)
                        .map(|_| {
                            let k = if clustered {
                                rng.gen_range(0..50u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                            } else {
                                rng.gen()
                            };
                            low(k, bits) | if bits < 64 { 1u64 << 63 } else { 0 }
                        })
                        .collect();
                    let mut got = v.clone();
                    let mut spare = vec![0u64; n];
                    in_cache(&mut got, &mut spare, bits, |&x| x);
                    let mut want = v;
                    want.sort_unstable_by_key(|&x| low(x, bits));
                    let sorted: Vec<u64> = got.iter().map(|&x| low(x, bits)).collect();
                    let expected: Vec<u64> = want.iter().map(|&x| low(x, bits)).collect();
                    assert_eq!(
                        sorted, expected,
                        "n {n}, bits {bits}, clustered {clustered}"
                    );
                }
            }
        }
    }

    #[test]
    fn two_threads_sort_as_one() {
        // Items from where the passes split in two, odd counts, keys of a narrow and a wide
        // range and few distinct ones (buckets that the halfway point falls inside), with a
        // payload the sort ignores: the same items, in the same order, whether one of the
        // pool's threads helps or not.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let mut rng = StdRng::seed_from_u64(17);
        for n in [SPLIT_FROM, SPLIT_FROM + 1, 3 * SPLIT_FROM + 7] {
            for (bits, distinct) in [(20u32, u64::MAX), (32, u64::MAX), (64, u64::MAX), (40, 5)] {
                let v: Vec<(u64, u32)> = (0..n)
                    .map(|i| {
                        let k = rng
                            .gen_range(0..distinct)
                            .wrapping_mul(0x9E37_79B9_7F4A_7C15);
                        (low(k, bits), i as u32)
                    })
                    .collect();
                let (mut one, mut two) = (v.clone(), v);
                sort_by_bits_on(&mut one, &mut Vec::new(), bits, |x| x.0, None);
                sort_by_bits_on(&mut two, &mut Vec::new(), bits, |x| x.0, Some(&pool));
                assert!(
                    one.windows(2).all(|w| w[0].0 <= w[1].0),
                    "n {n}, bits {bits}"
                );
                assert_eq!(one, two, "n {n}, bits {bits}");
            }
        }
    }

    #[test]
    fn sorts_by_the_low_bits_at_every_size() {
        let mut rng = StdRng::seed_from_u64(7);
        let fits = CACHE_BYTES / 16;
        for n in [0, 1, 2, RADIX_FROM - 1, RADIX_FROM, fits, fits + 1, 300_000] {
            for (bits, distinct) in [1u32, 7, 8, 16, 17, 33, 63, 64]
                .into_iter()
                .flat_map(|b| [(b, 997u64), (b, u64::MAX)])
            {
                // Few distinct keys (repeats) spread over all `bits`, or keys nearly all
                // distinct (sparse for their bits: the in-cache MSD parts), and a payload
                // above them that the sort must ignore.
                let v: Vec<(u64, u64)> = (0..n)
                    .map(|i| {
                        let k = low(
                            rng.gen_range(0..distinct)
                                .wrapping_mul(0x9E37_79B9_7F4A_7C15),
                            bits,
                        );
                        let payload = if bits < 64 {
                            rng.gen::<u64>() << bits
                        } else {
                            0
                        };
                        (k | payload, i as u64)
                    })
                    .collect();
                let mut got = v.clone();
                sort_by_bits(&mut got, bits, |x| x.0);
                assert!(
                    got.windows(2)
                        .all(|w| low(w[0].0, bits) <= low(w[1].0, bits)),
                    "n {n}, bits {bits}: not sorted"
                );
                // The same items: equal sort bits may come in any order.
                got.sort_by_key(|x| x.1);
                assert_eq!(got, v, "n {n}, bits {bits}: items lost or changed");
                let mut keys: Vec<u64> = v.iter().map(|x| x.0).collect();
                sort_by_bits(&mut keys, bits, |&x| x);
                assert!(keys.windows(2).all(|w| low(w[0], bits) <= low(w[1], bits)));
            }
        }
    }
}
