//! Sorting items by the low bits of a key: the finish's sorts of crowded tables.
//!
//! A least-significant-digit radix sort over a large array reads and writes the whole
//! array once per digit, from memory. Here one most-significant-digit pass first scatters
//! the items into buckets of about `CACHE_BYTES` each (one pass from memory), and each
//! bucket is then sorted by its remaining digits with LSD passes that stay in the cache.
//! Digits that every key of a bucket shares cost no pass. Only the `bits` low bits of the
//! key are sorted on: the finish packs both labels into the fewest bits their ranges need.

use std::mem::size_of;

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
pub fn sort_by_bits<I: Copy>(v: &mut Vec<I>, bits: u32, key: impl Fn(&I) -> u64 + Copy) {
    let n = v.len();
    if bits == 0 || n < 2 {
        return;
    }
    if n < RADIX_FROM {
        v.sort_unstable_by_key(|x| low(key(x), bits));
        return;
    }
    let mut tmp: Vec<I> = Vec::with_capacity(n);
    let fits = CACHE_BYTES / size_of::<I>().max(1);
    // In the cache already, or two digits at most: plain LSD passes.
    if n <= fits || bits <= 2 * DIGIT_BITS {
        // SAFETY: `lsd` writes all of `tmp[..n]` before reading any of it (every pass
        // writes every position), and it is only read where a pass wrote it.
        unsafe { tmp.set_len(n) };
        if lsd(v, &mut tmp, bits, key) {
            v.copy_from_slice(&tmp);
        }
        return;
    }
    // Bits of the first pass: enough buckets that each fits the cache.
    let want = (n / fits).next_power_of_two().trailing_zeros() + 1;
    let top = want.clamp(DIGIT_BITS, MSD_BITS).min(bits);
    let shift = bits - top;
    let buckets = 1usize << top;
    let mut start = vec![0usize; buckets + 1];
    for x in v.iter() {
        start[(low(key(x), bits) >> shift) as usize + 1] += 1;
    }
    for k in 0..buckets {
        start[k + 1] += start[k];
    }
    let mut next = start.clone();
    let out = tmp.as_mut_ptr();
    for x in v.iter() {
        let k = (low(key(x), bits) >> shift) as usize;
        // SAFETY: `next[k]` runs over bucket k's positions, which the histogram sized;
        // together the buckets cover 0..n once, and `tmp` has capacity n.
        unsafe { out.add(next[k]).write(*x) };
        next[k] += 1;
    }
    // SAFETY: every position of 0..n was written above.
    unsafe { tmp.set_len(n) };
    // Each bucket by its remaining bits, with the same range of `v` (now spare) as scratch.
    for k in 0..buckets {
        let (s, e) = (start[k], start[k + 1]);
        if e - s < 2 || shift == 0 {
            continue;
        }
        let (bucket, spare) = (&mut tmp[s..e], &mut v[s..e]);
        if e - s < RADIX_FROM {
            bucket.sort_unstable_by_key(|x| low(key(x), shift));
        } else if lsd(bucket, spare, shift, key) {
            bucket.copy_from_slice(spare);
        }
    }
    std::mem::swap(v, &mut tmp);
}

/// Stable LSD passes over the low `bits` bits of the keys, one per digit that not every
/// key shares, alternating between `v` and `spare` (of the same length). Returns true when
/// the sorted items ended in `spare`.
fn lsd<I: Copy>(v: &mut [I], spare: &mut [I], bits: u32, key: impl Fn(&I) -> u64) -> bool {
    const MAX_DIGITS: usize = 8;
    const RADIX: usize = 1 << DIGIT_BITS;
    let n = v.len();
    let digits = bits.div_ceil(DIGIT_BITS) as usize;
    assert!(digits <= MAX_DIGITS && spare.len() == n);
    // The sorted bits alone: the top digit may be narrower than the others.
    let sorted = |x: &I| low(key(x), bits);
    let mut hist = [[0usize; RADIX]; MAX_DIGITS];
    for x in v.iter() {
        let k = sorted(x);
        for (d, h) in hist[..digits].iter_mut().enumerate() {
            h[(k >> (DIGIT_BITS as usize * d)) as usize % RADIX] += 1;
        }
    }
    let mut in_spare = false;
    for (d, h) in hist[..digits].iter().enumerate() {
        if h.contains(&n) {
            continue; // every key has the same digit here
        }
        let mut next = [0usize; RADIX];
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
        let out = to.as_mut_ptr();
        let shift = DIGIT_BITS as usize * d;
        for x in from {
            let k = (sorted(x) >> shift) as usize % RADIX;
            // SAFETY: `next[k]` runs over the positions of digit k, which the histogram
            // sized; together the digits cover 0..n once, and `to` holds n items.
            unsafe { out.add(next[k]).write(*x) };
            next[k] += 1;
        }
        in_spare = !in_spare;
    }
    in_spare
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    #[test]
    fn sorts_by_the_low_bits_at_every_size() {
        let mut rng = StdRng::seed_from_u64(7);
        let fits = CACHE_BYTES / 16;
        for n in [0, 1, 2, RADIX_FROM - 1, RADIX_FROM, fits, fits + 1, 300_000] {
            for bits in [1u32, 7, 8, 16, 17, 33, 63, 64] {
                // Few distinct keys (repeats) spread over all `bits`, and a payload above
                // them that the sort must ignore.
                let v: Vec<(u64, u64)> = (0..n)
                    .map(|i| {
                        let k = low(
                            rng.gen_range(0..997u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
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
