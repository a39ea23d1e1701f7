//! Run starts: the pixels where (a, b) differs from its left neighbour in memory order.
//!
//! The count touches its table once per run, so finding the starts is the part of the pass
//! that reads every pixel. With AVX2, 32 pixels are compared at a time into a 32-bit mask
//! (one bit a pixel, whatever the label width), and each byte of the mask is turned into
//! its start positions by one table lookup and one store of eight lanes (a compress-store,
//! which AVX2 lacks as an instruction): no loop over the set bits, and no branch that
//! depends on where they are. Without AVX2, a branch-free loop does one pixel at a time.

/// Extra room `find_starts` may scribble on past the last start.
pub const STARTS_SLACK: usize = 40;

/// Portable run-start detection: branch-free, one pixel at a time, from pixel `from` with
/// `k` starts already written.
#[inline(always)]
pub fn find_starts_scalar<T: PartialEq + Copy>(
    a: &[T],
    b: &[T],
    starts: &mut [u32],
    from: usize,
    mut k: usize,
) -> usize {
    let n = a.len();
    if n == 0 {
        return 0;
    }
    let starts = &mut starts[..n + STARTS_SLACK];
    for i in from.max(1)..n {
        starts[k] = i as u32;
        k += ((a[i] != a[i - 1]) | (b[i] != b[i - 1])) as usize;
    }
    starts[k] = n as u32;
    k
}

/// A label width the AVX2 finder reads: the bits of the pixels among 32 from `p` that
/// differ from their left neighbour, in `a` or in `b`.
#[cfg(target_arch = "x86_64")]
pub trait Lanes: Copy + PartialEq {
    /// # Safety
    /// AVX2 must be present, and `pa`/`pb` readable from one element before to 32 after.
    unsafe fn changes(pa: *const Self, pb: *const Self) -> u32;
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{find_starts_scalar, Lanes, STARTS_SLACK};
    use std::arch::x86_64::*;

    /// Entry `m`: the positions of the set bits of the byte `m`, lowest first, in the low
    /// lanes (the lanes past its set bits are never read as starts).
    static COMPRESS: [[u32; 8]; 256] = compress_table();

    const fn compress_table() -> [[u32; 8]; 256] {
        let mut table = [[0u32; 8]; 256];
        let mut m = 0;
        while m < 256 {
            let (mut bit, mut j) = (0, 0);
            while bit < 8 {
                if (m >> bit) & 1 == 1 {
                    table[m][j] = bit as u32;
                    j += 1;
                }
                bit += 1;
            }
            m += 1;
        }
        table
    }

    /// Equal lanes of the vectors at `p` and `p - 1`, for `a` and `b` together.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn same<T>(
        pa: *const T,
        pb: *const T,
        cmp: impl Fn(__m256i, __m256i) -> __m256i,
    ) -> __m256i {
        let ea = cmp(
            _mm256_loadu_si256(pa as *const __m256i),
            _mm256_loadu_si256(pa.sub(1) as *const __m256i),
        );
        let eb = cmp(
            _mm256_loadu_si256(pb as *const __m256i),
            _mm256_loadu_si256(pb.sub(1) as *const __m256i),
        );
        _mm256_and_si256(ea, eb)
    }

    macro_rules! lanes {
        ($($t:ty => |$pa:ident, $pb:ident| $body:block)*) => {
            $(impl Lanes for $t {
                #[inline]
                #[target_feature(enable = "avx2")]
                unsafe fn changes($pa: *const $t, $pb: *const $t) -> u32 $body
            })*
        };
    }

    lanes! {
        u8 => |pa, pb| {
            !(_mm256_movemask_epi8(same(pa, pb, |x, y| _mm256_cmpeq_epi8(x, y))) as u32)
        }
        u16 => |pa, pb| {
            // Two vectors of 16 pixels, narrowed to bytes; the pack interleaves the 128-bit
            // halves of its inputs, which the 64-bit permute puts back in pixel order.
            let e0 = same(pa, pb, |x, y| _mm256_cmpeq_epi16(x, y));
            let e1 = same(pa.add(16), pb.add(16), |x, y| _mm256_cmpeq_epi16(x, y));
            let bytes = _mm256_permute4x64_epi64(_mm256_packs_epi16(e0, e1), 0b11_01_10_00);
            !(_mm256_movemask_epi8(bytes) as u32)
        }
        u32 => |pa, pb| {
            let mut eq = 0u32;
            for j in 0..4 {
                let e = same(pa.add(8 * j), pb.add(8 * j), |x, y| _mm256_cmpeq_epi32(x, y));
                eq |= (_mm256_movemask_ps(_mm256_castsi256_ps(e)) as u32) << (8 * j);
            }
            !eq
        }
        u64 => |pa, pb| {
            let mut eq = 0u32;
            for j in 0..8 {
                let e = same(pa.add(4 * j), pb.add(4 * j), |x, y| _mm256_cmpeq_epi64(x, y));
                eq |= (_mm256_movemask_pd(_mm256_castsi256_pd(e)) as u32) << (4 * j);
            }
            !eq
        }
    }

    /// Write the starts of the byte `m` of pixels from `at` at `sp + k`: eight lanes
    /// unconditionally, of which the first `m.count_ones()` are starts.
    #[inline]
    #[target_feature(enable = "avx2,popcnt")]
    unsafe fn emit8(sp: *mut u32, k: &mut usize, m: u32, at: usize) {
        let positions = _mm256_loadu_si256(COMPRESS[m as usize].as_ptr() as *const __m256i);
        let starts = _mm256_add_epi32(positions, _mm256_set1_epi32(at as i32));
        _mm256_storeu_si256(sp.add(*k) as *mut __m256i, starts);
        *k += m.count_ones() as usize;
    }

    /// `find_starts` with AVX2; `SPARSE` where the runs are long (see `find_starts`).
    ///
    /// # Safety
    /// The CPU must have AVX2 and POPCNT.
    #[target_feature(enable = "avx2,popcnt")]
    pub unsafe fn find_starts<T: Lanes, const SPARSE: bool>(
        a: &[T],
        b: &[T],
        starts: &mut [u32],
    ) -> usize {
        let n = a.len();
        if n == 0 {
            return 0;
        }
        assert!(b.len() == n && starts.len() >= n + STARTS_SLACK);
        assert!(
            n < u32::MAX as usize - 64,
            "a block of more pixels than u32 positions hold"
        );
        let sp = starts.as_mut_ptr();
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        *sp = 0;
        let (mut k, mut i) = (1usize, 1usize);
        // SAFETY: loads stay within [i - 1, i + 32) with i + 32 <= n. Stores stay below
        // k + 8 <= at + 8 <= n + 8, as k never exceeds the pixels already seen.
        while i + 32 <= n {
            let m = T::changes(pa.add(i), pb.add(i));
            // Long runs (most pixels of most images) skip 32 pixels at once. Where runs are
            // long, the one or two starts among 32 pixels are written from their bit
            // positions; more, by a compress-store a byte (a branch on their number would be
            // mispredicted where runs are short).
            if m != 0 {
                if SPARSE && m.count_ones() <= 2 {
                    let rest = m & (m - 1);
                    *sp.add(k) = (i + m.trailing_zeros() as usize) as u32;
                    // Past the last start where there is one only: written over later.
                    *sp.add(k + 1) = (i + rest.trailing_zeros() as usize) as u32;
                    k += m.count_ones() as usize;
                } else {
                    for j in 0..4 {
                        emit8(sp, &mut k, (m >> (8 * j)) & 0xFF, i + 8 * j);
                    }
                }
            }
            i += 32;
        }
        find_starts_scalar(a, b, starts, i, k)
    }
}

/// Write to `starts` the index of every pixel that starts a run of equal (a, b), beginning
/// with 0, then `a.len()`; return the number of runs. `starts` must hold `a.len() +
/// STARTS_SLACK` entries; `avx2` says the CPU has AVX2 and POPCNT. `sparse` says the runs
/// are expected long (tens of pixels): the starts are then written the way that suits one
/// or two in 32 pixels. Either way the starts are the same.
#[inline(always)]
#[cfg(target_arch = "x86_64")]
pub fn find_starts<T: Lanes>(
    a: &[T],
    b: &[T],
    starts: &mut [u32],
    avx2: bool,
    sparse: bool,
) -> usize {
    // SAFETY (both calls): the caller saw AVX2 and POPCNT on this CPU.
    match (avx2, sparse) {
        (true, true) => unsafe { avx2::find_starts::<T, true>(a, b, starts) },
        (true, false) => unsafe { avx2::find_starts::<T, false>(a, b, starts) },
        (false, _) => find_starts_scalar(a, b, starts, 1, 1),
    }
}

/// Write to `starts` the index of every pixel that starts a run of equal (a, b): the
/// portable loop on targets without AVX2.
#[inline(always)]
#[cfg(not(target_arch = "x86_64"))]
pub fn find_starts<T: Copy + PartialEq>(
    a: &[T],
    b: &[T],
    starts: &mut [u32],
    _avx2: bool,
    _sparse: bool,
) -> usize {
    find_starts_scalar(a, b, starts, 1, 1)
}

/// Whether the CPU has what the AVX2 finder uses.
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("popcnt")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    /// Labels with runs of random lengths (1 to `longest`), some changing in a only, some in
    /// b only, some in both.
    fn runs<T: TryFrom<u64>>(rng: &mut StdRng, n: usize, longest: usize) -> (Vec<T>, Vec<T>)
    where
        <T as TryFrom<u64>>::Error: std::fmt::Debug,
    {
        let (mut a, mut b) = (Vec::with_capacity(n), Vec::with_capacity(n));
        let (mut x, mut y) = (0u64, 0u64);
        while a.len() < n {
            match rng.gen_range(0..3) {
                0 => x = rng.gen_range(0..200),
                1 => y = rng.gen_range(0..200),
                _ => (x, y) = (rng.gen_range(0..200), rng.gen_range(0..200)),
            }
            for _ in 0..rng.gen_range(1..=longest).min(n - a.len()) {
                a.push(T::try_from(x).unwrap());
                b.push(T::try_from(y).unwrap());
            }
        }
        (a, b)
    }

    fn starts_of<T: Copy + PartialEq>(a: &[T], b: &[T]) -> Vec<u32> {
        let mut s = vec![0; a.len() + STARTS_SLACK];
        let runs = find_starts_scalar(a, b, &mut s, 1, 1);
        s.truncate(if a.is_empty() { 0 } else { runs + 1 });
        s
    }

    /// The plain definition: 0, every i where a or b differs from i - 1, then the length.
    fn by_definition<T: PartialEq>(a: &[T], b: &[T]) -> Vec<u32> {
        if a.is_empty() {
            return Vec::new();
        }
        let mut s = vec![0];
        s.extend(
            (1..a.len())
                .filter(|&i| a[i] != a[i - 1] || b[i] != b[i - 1])
                .map(|i| i as u32),
        );
        s.push(a.len() as u32);
        s
    }

    #[cfg(target_arch = "x86_64")]
    fn check_avx2<T: Lanes + TryFrom<u64>>()
    where
        <T as TryFrom<u64>>::Error: std::fmt::Debug,
    {
        if !has_avx2() {
            return;
        }
        let mut rng = StdRng::seed_from_u64(7);
        for case in 0..600 {
            let n = if case < 100 {
                case
            } else {
                rng.gen_range(0..3000)
            };
            let longest = [1, 2, 7, 40, 300][case % 5];
            let (a, b) = runs::<T>(&mut rng, n, longest);
            let want = by_definition(&a, &b);
            for sparse in [false, true] {
                let mut s = vec![u32::MAX; n + STARTS_SLACK];
                let runs = find_starts(&a, &b, &mut s, true, sparse);
                let got = if n == 0 {
                    Vec::new()
                } else {
                    s[..=runs].to_vec()
                };
                assert_eq!(got, want, "n {n}, runs up to {longest}, sparse {sparse}");
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_starts_equal_the_definition_for_every_width() {
        check_avx2::<u8>();
        check_avx2::<u16>();
        check_avx2::<u32>();
        check_avx2::<u64>();
    }

    #[test]
    fn scalar_starts_equal_the_definition() {
        let mut rng = StdRng::seed_from_u64(8);
        for n in (0..200).chain([1000, 4096]) {
            let (a, b) = runs::<u16>(&mut rng, n, 9);
            assert_eq!(starts_of(&a, &b), by_definition(&a, &b), "n {n}");
        }
    }
}
