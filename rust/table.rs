//! The pair-counting kernel: one pass over two label images that counts every
//! (label in A, label in B) pair.
//!
//! Label images are piecewise constant, so the pass walks *runs* of identical
//! (a, b) along memory order and touches the table once per run, not once per
//! pixel. Run starts are found by comparing every pixel with its left neighbour
//! (`starts.rs`); masked images split runs where the mask changes, eight bytes at a
//! time.
//!
//! Tables: 8-bit labels go into a direct 256 x 256 array; wider labels into an
//! open-addressing hash table keyed by the pair, whose memory is proportional to
//! the number of distinct pairs, never to the largest id. Both keep a list of the
//! slots they touched, so draining and resetting cost O(pairs) and the buffers
//! can be reused frame after frame without touching fresh memory.

use std::hash::Hash;
use std::ops::{BitOr, BitXor};

pub use crate::finish::{finish, Contingency};
use crate::starts::{has_avx2, STARTS_SLACK};

/// A label type the kernels count: the eight integer widths, signed or not. The bit
/// operations serve the boundary measure (`boundary.rs`), whose uniform-block test is a
/// branch-free XOR.
pub trait Label:
    Copy
    + Ord
    + Eq
    + Hash
    + Send
    + Sync
    + Default
    + std::fmt::Debug
    + BitXor<Output = Self>
    + BitOr<Output = Self>
    + 'static
{
    /// The table that suits this type.
    type Table: PairTable<Self> + Footprint + 'static;
    /// The bit pattern, zero-extended; only used for hashing.
    fn bits(self) -> u64;
    /// Bytes of the type (1, 2, 4 or 8).
    const BYTES: usize;
    /// An unsigned key that sorts like the label (the sign bit flipped for signed types).
    fn key(self) -> u64;
    /// The label of a key made by `key`.
    fn from_key(k: u64) -> Self;
    /// Write to `starts` the index of every pixel that starts a run of equal
    /// (a, b), beginning with 0, then `a.len()`; return the number of runs.
    /// `starts` must hold `a.len() + STARTS_SLACK` entries; `sparse`: the runs are
    /// expected long (`starts::find_starts`).
    fn find_starts(a: &[Self], b: &[Self], starts: &mut [u32], avx2: bool, sparse: bool) -> usize;
}

/// Runs ahead of the current one whose slot is prefetched.
const AHEAD: usize = 8;

/// Reinterpret a slice of one integer type as another of the same width.
#[inline(always)]
fn same_width<T, U>(x: &[T]) -> &[U] {
    assert_eq!(std::mem::size_of::<T>(), std::mem::size_of::<U>());
    // SAFETY: both are plain integers of the same size and alignment.
    unsafe { std::slice::from_raw_parts(x.as_ptr() as *const U, x.len()) }
}

/// Something that accumulates pair counts and hands them back.
pub trait PairTable<T>: Send + Default {
    /// Add `n` pixels to the pair (a, b). `n` is never 0.
    fn add(&mut self, a: T, b: T, n: u64);
    /// True when the table has outgrown the first-level cache, so that prefetches
    /// pay for themselves.
    #[inline(always)]
    fn is_large(&self) -> bool {
        false
    }
    /// Ask the memory system for the slot where (a, b) would be looked up.
    #[inline(always)]
    fn prefetch(&self, _a: T, _b: T) {}
    /// Add the runs of a block: run `r` is `a[starts[r]..starts[r + 1]]` (with `b`'s), for
    /// every `r` below `starts.len() - 1`. Once the table outgrows the first-level cache,
    /// each add first prefetches the slot of a run a few ahead, so that the cache misses of
    /// a large table overlap instead of queueing.
    #[inline(always)]
    fn add_runs(&mut self, a: &[T], b: &[T], starts: &[u32])
    where
        T: Copy,
    {
        let runs = starts.len().saturating_sub(1);
        if self.is_large() {
            for r in 0..runs {
                // starts[runs] is the block's end: clamp the look-ahead inside the block.
                let ahead = starts[(r + AHEAD).min(runs - 1)] as usize;
                self.prefetch(a[ahead], b[ahead]);
                let (s, e) = (starts[r] as usize, starts[r + 1] as usize);
                self.add(a[s], b[s], (e - s) as u64);
            }
        } else {
            for r in 0..runs {
                let (s, e) = (starts[r] as usize, starts[r + 1] as usize);
                self.add(a[s], b[s], (e - s) as u64);
            }
        }
    }
    /// Append every non-zero (a, b, count) to `out` in no particular order and
    /// leave the table empty, ready for reuse.
    fn drain_into(&mut self, out: &mut Vec<(T, T, u64)>);
}

/// Bytes a table holds on to, whatever it counts now.
pub trait Footprint {
    fn bytes(&self) -> usize;
}

impl Footprint for DenseTable {
    fn bytes(&self) -> usize {
        self.counts.capacity() * 8 + self.used.capacity() * 2
    }
}

impl<T> Footprint for HashTable<T> {
    fn bytes(&self) -> usize {
        self.slots.capacity() * std::mem::size_of::<Slot<T>>()
            + self.used.capacity() * 4
            + self.appended.capacity() * std::mem::size_of::<(T, T, u64)>()
    }
}

/// Direct table for 8-bit labels: 65,536 counters and the list of those in use.
pub struct DenseTable {
    counts: Vec<u64>,
    used: Vec<u16>,
}

impl Default for DenseTable {
    fn default() -> Self {
        DenseTable {
            counts: vec![0; 1 << 16],
            used: Vec::new(),
        }
    }
}

/// 8-bit label types map to a dense index by their bit pattern.
pub trait Byte: Copy {
    fn byte(self) -> u8;
    fn from_byte(b: u8) -> Self;
}
impl Byte for u8 {
    #[inline(always)]
    fn byte(self) -> u8 {
        self
    }
    #[inline(always)]
    fn from_byte(b: u8) -> Self {
        b
    }
}
impl Byte for i8 {
    #[inline(always)]
    fn byte(self) -> u8 {
        self as u8
    }
    #[inline(always)]
    fn from_byte(b: u8) -> Self {
        b as i8
    }
}

impl<T: Byte> PairTable<T> for DenseTable {
    #[inline(always)]
    fn add(&mut self, a: T, b: T, n: u64) {
        let slot = ((a.byte() as usize) << 8) | b.byte() as usize;
        // SAFETY-free: slot < 65536 == counts.len() by construction.
        let c = &mut self.counts[slot];
        if *c == 0 {
            self.used.push(slot as u16);
        }
        *c += n;
    }

    /// The runs of a block (see `PairTable::add_runs`) with the counters and the list of used
    /// slots held in locals, which `add` would reload from `self` at every run.
    fn add_runs(&mut self, a: &[T], b: &[T], starts: &[u32]) {
        let Some((&first, ends)) = starts.split_first() else {
            return;
        };
        let b = &b[..a.len()];
        let (counts, used) = (&mut self.counts[..1 << 16], &mut self.used);
        let mut s = first as usize;
        for &e in ends {
            let e = e as usize;
            let slot = ((a[s].byte() as usize) << 8) | b[s].byte() as usize;
            let c = &mut counts[slot];
            if *c == 0 {
                used.push(slot as u16);
            }
            *c += (e - s) as u64;
            s = e;
        }
    }

    fn drain_into(&mut self, out: &mut Vec<(T, T, u64)>) {
        for &slot in &self.used {
            let c = std::mem::take(&mut self.counts[slot as usize]);
            out.push((T::from_byte((slot >> 8) as u8), T::from_byte(slot as u8), c));
        }
        self.used.clear();
    }
}

/// `n` empty slots. A table of many megabytes is looked up at random: with 4 KiB pages
/// nearly every lookup also misses the TLB, so large tables ask for huge pages (before the
/// first touch, so that the page faults hand out 2 MiB pages where the system allows it).
fn empty_slots<T: Copy + Default>(n: usize) -> Vec<Slot<T>> {
    let mut v: Vec<Slot<T>> = huge_vec(n);
    v.resize(n, Slot::default());
    v
}

/// An empty vector with room for `n` items, on huge pages where it is large: a buffer of
/// many megabytes written once (the sort strategy's keys and scratch, the arrays of a table
/// of millions of pairs) would otherwise pay a page fault every 4 KiB, which costs as much
/// as the writing on the machines this was measured on.
pub fn huge_vec<T>(n: usize) -> Vec<T> {
    let mut v = Vec::with_capacity(n);
    huge_pages(v.as_mut_ptr() as *mut u8, n * std::mem::size_of::<T>());
    v
}

/// Ask for transparent huge pages on the `bytes` from `at` (a hint: ignored where the
/// system has none, and below `HUGE_FROM`).
pub fn huge_pages(at: *mut u8, bytes: usize) {
    const HUGE_FROM: usize = 4 << 20;
    #[cfg(target_os = "linux")]
    if bytes >= HUGE_FROM {
        // madvise wants a page-aligned start: round in to whole pages of the buffer.
        const PAGE: usize = 4096;
        let start = (at as usize).next_multiple_of(PAGE);
        let end = (at as usize + bytes) & !(PAGE - 1);
        if end > start {
            // SAFETY: the range lies inside an allocation this process owns; MADV_HUGEPAGE
            // changes no contents, only how its pages are backed.
            unsafe { libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE) };
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (at, bytes);
}

/// Ask the memory system for slot `i` (a hint: nothing where the target has no prefetch).
#[inline(always)]
fn prefetch_slot<T>(slots: &[Slot<T>], i: usize) {
    prefetch(slots.as_ptr().wrapping_add(i));
}

/// Ask the memory system for the line at `at` (a hint: nothing where the target has none).
#[inline(always)]
fn prefetch<X>(at: *const X) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: prefetching is a hint and never faults, whatever the address.
    unsafe {
        std::arch::x86_64::_mm_prefetch(at as *const i8, std::arch::x86_64::_MM_HINT_T0)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = at;
}

#[derive(Clone, Copy, Default)]
struct Slot<T> {
    a: T,
    b: T,
    /// 0 marks an empty slot: runs always have a positive length.
    n: u64,
}

/// A random 64-bit value, different at every call (std's hasher keys come from the
/// operating system's random source).
pub fn random_u64() -> u64 {
    use std::hash::BuildHasher;
    use std::sync::atomic::{AtomicU64, Ordering};
    static CALLS: AtomicU64 = AtomicU64::new(0);
    std::collections::hash_map::RandomState::new().hash_one(CALLS.fetch_add(1, Ordering::Relaxed))
}

/// The key of the pair hash: drawn at random once per process, and again by a
/// table that sees a long probe sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HashKey(u64, u64);

impl HashKey {
    pub fn random() -> Self {
        HashKey(random_u64(), random_u64() | 1)
    }

    /// The key of this process.
    pub fn process() -> Self {
        static KEY: std::sync::OnceLock<HashKey> = std::sync::OnceLock::new();
        *KEY.get_or_init(HashKey::random)
    }

    /// A keyed mix of a pair: the 128-bit product of both halves, each xored with
    /// its secret word, folded to 64 bits. Without the key, ids that collide cannot
    /// be chosen (the mix of two known words is a plain multiply, which crafted ids
    /// like `b = a * K ^ c` defeat).
    #[inline(always)]
    pub fn pair(self, a: u64, b: u64) -> u64 {
        fold_mul(a ^ self.0, b ^ self.1)
    }

    /// The keyed mix of one value.
    #[inline(always)]
    pub fn one(self, x: u64) -> u64 {
        fold_mul(x ^ self.0, self.1)
    }
}

#[inline(always)]
fn fold_mul(x: u64, y: u64) -> u64 {
    let p = (x as u128) * (y as u128);
    (p as u64) ^ ((p >> 64) as u64)
}

/// Add the pair `(x, y)` with count `n` to `slots` (linear probing, from slot `from` of the
/// sequence that starts at `home`; `used` gets a new pair's slot). `Err(i)` where the probe
/// reached slot `i`, `limit` steps from `home`, before finding the pair or a free slot.
///
/// # Safety
/// `slots.len()` must be a power of two (a table's always is: the callers assert it once
/// for many probes, which this runs once a run).
#[inline(always)]
unsafe fn probe<T: Label>(
    slots: &mut [Slot<T>],
    used: &mut Vec<u32>,
    from: usize,
    home: usize,
    (x, y, n): (T, T, u64),
    limit: usize,
) -> Result<(), usize> {
    let mask = slots.len() - 1;
    let mut i = from & mask;
    loop {
        // SAFETY: `i` is masked by the table's length (a power of two) less one.
        let slot = unsafe { slots.get_unchecked_mut(i) };
        if slot.n == 0 {
            *slot = Slot { a: x, b: y, n };
            used.push(i as u32);
            return Ok(());
        }
        if (slot.a == x) & (slot.b == y) {
            slot.n += n;
            return Ok(());
        }
        i = (i + 1) & mask;
        // Only a collision pays for the test of the probe's length.
        if (i.wrapping_sub(home) & mask) >= limit {
            return Err(i);
        }
    }
}

/// A probe sequence this long at a load of one half at most is a sign of ids chosen to
/// collide (with random keys its chance is below 2^-40 per insert): draw a new key.
const LONG_PROBE: usize = 96;

/// Open-addressing (linear probing) table keyed by the label pair.
pub struct HashTable<T> {
    slots: Vec<Slot<T>>,
    used: Vec<u32>,
    shift: u32,
    key: HashKey,
    /// New keys drawn since the table last grew.
    rekeys: u32,
    /// Runs added since the last drain.
    runs: usize,
    /// Set once nearly every run has been a new pair in a table past `APPEND_FROM`
    /// (random noise): hashing then only scatters misses over a growing table, so
    /// runs are appended to `appended` as they come and the sort of the finished
    /// table sums the repeats.
    append: bool,
    appended: Vec<(T, T, u64)>,
}

const MIN_BITS: u32 = 8;
/// Tables below this many bytes grow at a load of one quarter, larger ones at one half.
const SPREAD_BELOW: usize = 1 << 20;
/// Distinct pairs (a table of 8 MiB or more) before runs may be appended instead.
const APPEND_FROM: usize = 1 << 18;

impl<T: Label> Default for HashTable<T> {
    fn default() -> Self {
        HashTable {
            slots: vec![Slot::default(); 1 << MIN_BITS],
            used: Vec::new(),
            shift: 64 - MIN_BITS,
            key: HashKey::process(),
            rekeys: 0,
            runs: 0,
            append: false,
            appended: Vec::new(),
        }
    }
}

impl<T: Label> HashTable<T> {
    #[inline(always)]
    fn home(&self, a: T, b: T) -> usize {
        (self.key.pair(a.bits(), b.bits()) >> self.shift) as usize
    }

    /// Slots per stored pair at least: 4 while the table is small enough to stay in the
    /// second-level cache at that load (fewer collisions, each a mispredicted branch), 2 past it.
    #[inline(always)]
    fn spread(&self) -> usize {
        if self.slots.len() * std::mem::size_of::<Slot<T>>() < SPREAD_BELOW {
            4
        } else {
            2
        }
    }

    /// Rebuild the table with `bits` index bits (and the current key).
    #[cold]
    fn rebuild(&mut self, bits: u32) {
        let old = std::mem::replace(&mut self.slots, empty_slots(1 << bits));
        self.shift = 64 - bits;
        let mask = self.slots.len() - 1;
        for entry in self.used.iter_mut() {
            let s = old[*entry as usize];
            let mut i = (self.key.pair(s.a.bits(), s.b.bits()) >> self.shift) as usize;
            while self.slots[i].n != 0 {
                i = (i + 1) & mask;
            }
            self.slots[i] = s;
            *entry = i as u32;
        }
    }

    /// Grow to `bits` index bits now (tests: a table of a chosen size).
    #[cfg(test)]
    fn grow_to(&mut self, bits: u32) {
        self.rebuild(bits);
    }

    #[cold]
    fn grow(&mut self) {
        self.rekeys = 0;
        self.rebuild(64 - self.shift + 1);
    }

    /// A long probe sequence: rehash with a new random key, or grow if new keys have
    /// not helped (a key that yields long probes by chance is drawn again and again only
    /// with vanishing probability; growing bounds the work even then).
    #[cold]
    fn long_probe(&mut self) {
        if self.rekeys < 4 {
            self.rekeys += 1;
            self.key = HashKey::random();
            self.rebuild(64 - self.shift);
        } else {
            self.grow();
        }
    }

    /// Add runs `from..` of a block (see `PairTable::add_runs`) with room for all of them
    /// as new pairs, `CHUNK` runs at a time: first each run's pair, length and home, every
    /// home's slot prefetched as soon as it is known (a loop without branches, whose misses
    /// overlap), then the adds. Returns where it stopped: the end, or the run after one that
    /// saw a long probe sequence and drew a new key (the homes hashed ahead are stale then).
    #[inline(always)]
    fn add_runs_from(&mut self, a: &[T], b: &[T], starts: &[u32], from: usize) -> usize {
        const CHUNK: usize = 64;
        let runs = starts.len() - 1;
        // Both images at one length, so that one bounds test serves a pixel of each.
        let b = &b[..a.len()];
        let (key, shift) = (self.key, self.shift);
        let slots = &mut self.slots[..];
        assert!(slots.len().is_power_of_two());
        let mut pairs = [(T::default(), T::default()); CHUNK];
        let mut lens = [0u64; CHUNK];
        let mut homes = [0usize; CHUNK];
        let mut r = from;
        while r < runs {
            let m = CHUNK.min(runs - r);
            // Cut to m + 1 starts as such, so that the compiler sees every `ends[j + 1]` below in
            // bounds (from `r..=r + m` it did not: a test and a branch a run).
            let ends = &starts[r..][..=m];
            for j in 0..m {
                let (s, e) = (ends[j] as usize, ends[j + 1] as usize);
                let (x, y) = (a[s], b[s]);
                let h = (key.pair(x.bits(), y.bits()) >> shift) as usize;
                (pairs[j], lens[j], homes[j]) = ((x, y), (e - s) as u64, h);
                prefetch(slots.as_ptr().wrapping_add(h));
            }
            for j in 0..m {
                let run = (pairs[j].0, pairs[j].1, lens[j]);
                let h = homes[j];
                // SAFETY: the length of `slots` was asserted a power of two above.
                if let Err(at) = unsafe { probe(slots, &mut self.used, h, h, run, LONG_PROBE) } {
                    // Count the run on from there, then rehash: the homes are stale.
                    // SAFETY: as above (the table has not changed since).
                    let _ = unsafe { probe(slots, &mut self.used, at, at, run, usize::MAX) };
                    self.long_probe();
                    return r + j + 1;
                }
            }
            r += m;
        }
        runs
    }

    /// The key in use (it changes when a long probe sequence is seen).
    pub fn key(&self) -> HashKey {
        self.key
    }

    /// The longest probe sequence a lookup of any stored pair takes now.
    pub fn longest_probe(&self) -> usize {
        let mask = self.slots.len() - 1;
        self.used
            .iter()
            .map(|&i| {
                let s = &self.slots[i as usize];
                let home = self.home(s.a, s.b);
                ((i as usize).wrapping_sub(home) & mask) + 1
            })
            .max()
            .unwrap_or(0)
    }
}

impl<T: Label> PairTable<T> for HashTable<T> {
    #[inline(always)]
    fn add(&mut self, a: T, b: T, n: u64) {
        if self.append {
            self.appended.push((a, b, n));
            return;
        }
        self.runs += 1;
        let home = self.home(a, b);
        let before = self.used.len();
        let run = (a, b, n);
        assert!(self.slots.len().is_power_of_two());
        // SAFETY: the length of the slots was asserted a power of two just above.
        let far = match unsafe {
            probe(&mut self.slots, &mut self.used, home, home, run, LONG_PROBE)
        } {
            Ok(()) => false,
            Err(at) => {
                // SAFETY: as above (the table has not changed since).
                let _ = unsafe { probe(&mut self.slots, &mut self.used, at, at, run, usize::MAX) };
                true
            }
        };
        if self.used.len() > before {
            if self.used.len() >= APPEND_FROM && self.used.len() * 4 > self.runs * 3 {
                self.append = true;
            }
            // Keep the load at or below a quarter or a half (`spread`) so probes stay short.
            if self.used.len() * self.spread() > self.slots.len() {
                self.grow();
                return;
            }
        }
        if far {
            self.long_probe();
        }
    }

    #[inline(always)]
    fn is_large(&self) -> bool {
        self.slots.len() * std::mem::size_of::<Slot<T>>() > 1 << 16
    }

    // Its own function: the block loop around it would otherwise take registers from its adds.
    #[inline(never)]
    fn add_runs(&mut self, a: &[T], b: &[T], starts: &[u32]) {
        let runs = starts.len().saturating_sub(1);
        if self.append {
            self.appended.extend(
                starts
                    .windows(2)
                    .map(|w| (a[w[0] as usize], b[w[0] as usize], (w[1] - w[0]) as u64)),
            );
            return;
        }
        // Room for every run of the block to be a new pair, so that the table does not grow
        // (and the homes computed ahead stay right) while the block is added.
        while (self.used.len() + runs) * self.spread() > self.slots.len() {
            self.grow();
        }
        let mut r = 0;
        while r < runs {
            r = self.add_runs_from(a, b, starts, r);
        }
        self.runs += runs;
        if self.used.len() >= APPEND_FROM && self.used.len() * 4 > self.runs * 3 {
            self.append = true;
        }
    }

    #[inline(always)]
    fn prefetch(&self, a: T, b: T) {
        prefetch_slot(&self.slots, self.home(a, b));
    }

    fn drain_into(&mut self, out: &mut Vec<(T, T, u64)>) {
        out.reserve(self.used.len() + self.appended.len());
        for &i in &self.used {
            let s = std::mem::take(&mut self.slots[i as usize]);
            out.push((s.a, s.b, s.n));
        }
        self.used.clear();
        out.append(&mut self.appended);
        self.append = false;
        self.runs = 0;
    }
}

macro_rules! label_impl {
    ($($t:ty => $table:ty, $unsigned:ty);* $(;)?) => {
        $(impl Label for $t {
            type Table = $table;
            #[inline(always)]
            fn bits(self) -> u64 {
                self as $unsigned as u64
            }
            const BYTES: usize = std::mem::size_of::<$t>();
            #[inline(always)]
            fn key(self) -> u64 {
                // MIN maps to 0: the order of the key is the order of the label.
                (self as $unsigned ^ (<$t>::MIN as $unsigned)) as u64
            }
            #[inline(always)]
            fn from_key(k: u64) -> Self {
                (k as $unsigned ^ (<$t>::MIN as $unsigned)) as $t
            }
            #[inline(always)]
            fn find_starts(
                a: &[Self],
                b: &[Self],
                starts: &mut [u32],
                avx2: bool,
                sparse: bool,
            ) -> usize {
                // Equality does not care about sign: compare as unsigned of the same width.
                let (a, b) = (same_width(a), same_width(b));
                crate::starts::find_starts::<$unsigned>(a, b, starts, avx2, sparse)
            }
        })*
    };
}

label_impl! {
    u8 => DenseTable, u8;
    i8 => DenseTable, u8;
    u16 => HashTable<u16>, u16;
    i16 => HashTable<i16>, u16;
    u32 => HashTable<u32>, u32;
    i32 => HashTable<i32>, u32;
    u64 => HashTable<u64>, u64;
    i64 => HashTable<i64>, u64;
}

/// The bytes of a label slice (every `Label` is a plain integer).
#[inline(always)]
fn as_bytes<T: Label>(x: &[T]) -> &[u8] {
    // SAFETY: integers have no padding and every byte pattern is a valid u8.
    unsafe { std::slice::from_raw_parts(x.as_ptr() as *const u8, std::mem::size_of_val(x)) }
}

#[inline(always)]
fn word(bytes: &[u8], at: usize) -> u64 {
    u64::from_ne_bytes(bytes[at..at + 8].try_into().unwrap())
}

/// Index of the first differing byte within a word whose non-zero bits mark differences.
#[inline(always)]
fn first_diff_byte(x: u64) -> usize {
    if cfg!(target_endian = "little") {
        x.trailing_zeros() as usize / 8
    } else {
        x.leading_zeros() as usize / 8
    }
}

/// The value's bytes repeated over a word, as a run of that value reads from memory.
#[inline(always)]
fn splat<T: Label>(v: T) -> u64 {
    let mut w = [0u8; 8];
    let size = std::mem::size_of::<T>();
    let one = as_bytes(std::slice::from_ref(&v));
    for k in 0..8 / size {
        w[k * size..(k + 1) * size].copy_from_slice(one);
    }
    u64::from_ne_bytes(w)
}

/// One past the last element of the run of (a[start], b[start]).
///
/// Compares eight bytes of each image at a time (two u32 or four u16 labels per
/// step, whatever the width): a run ends at the first byte that differs from the
/// run's value repeated, and that byte's position gives the element.
#[inline(always)]
fn run_end<T: Label>(a: &[T], b: &[T], start: usize) -> usize {
    let size = std::mem::size_of::<T>();
    let (ab, bb) = (as_bytes(a), as_bytes(b));
    let (va, vb) = (a[start], b[start]);
    let (pa, pb) = (splat(va), splat(vb));
    let n = ab.len();
    let mut at = (start + 1) * size;
    // Four words per step while the run goes on, so long runs cost one branch per 32 bytes.
    while at + 32 <= n {
        let x0 = (word(ab, at) ^ pa) | (word(bb, at) ^ pb);
        let x1 = (word(ab, at + 8) ^ pa) | (word(bb, at + 8) ^ pb);
        let x2 = (word(ab, at + 16) ^ pa) | (word(bb, at + 16) ^ pb);
        let x3 = (word(ab, at + 24) ^ pa) | (word(bb, at + 24) ^ pb);
        if (x0 | x1 | x2 | x3) != 0 {
            for (k, x) in [x0, x1, x2, x3].into_iter().enumerate() {
                if x != 0 {
                    return (at + 8 * k + first_diff_byte(x)) / size;
                }
            }
        }
        at += 32;
    }
    while at + 8 <= n {
        let x = (word(ab, at) ^ pa) | (word(bb, at) ^ pb);
        if x != 0 {
            return (at + first_diff_byte(x)) / size;
        }
        at += 8;
    }
    let mut i = at / size;
    while i < a.len() && a[i] == va && b[i] == vb {
        i += 1;
    }
    i
}

/// One past the end of the run of `m[start]` in `m[..end]`.
#[inline(always)]
fn mask_run_end(m: &[bool], start: usize, end: usize) -> usize {
    let bytes: &[u8] = {
        // SAFETY: bool is one byte holding 0 or 1.
        unsafe { std::slice::from_raw_parts(m.as_ptr() as *const u8, end) }
    };
    let p = if m[start] {
        0x0101_0101_0101_0101u64
    } else {
        0
    };
    let mut at = start + 1;
    while at + 8 <= end {
        let x = word(bytes, at) ^ p;
        if x != 0 {
            return at + first_diff_byte(x);
        }
        at += 8;
    }
    while at < end && m[at] == m[start] {
        at += 1;
    }
    at
}

#[inline(always)]
fn count_impl<T: Label, P: PairTable<T>>(a: &[T], b: &[T], m: Option<&[bool]>, table: &mut P) {
    let n = a.len();
    let mut i = 0;
    while i < n {
        let end = run_end(a, b, i);
        match m {
            None => table.add(a[i], b[i], (end - i) as u64),
            // Masks change rarely: split the (a, b) run where the mask changes.
            Some(m) => {
                let mut j = i;
                while j < end {
                    let k = mask_run_end(m, j, end);
                    if m[j] {
                        table.add(a[i], b[i], (k - j) as u64);
                    }
                    j = k;
                }
            }
        }
        i = end;
    }
}

/// Pixels per block of the two-phase count: 8 KiB of each image at most, so that
/// both images' block and its run starts are still in L1 when the runs are added.
const fn block_len<T>() -> usize {
    let by_bytes = 8192 / std::mem::size_of::<T>();
    if by_bytes < 4096 {
        by_bytes
    } else {
        4096
    }
}

/// Mean run length (pixels) of a block from which the next block's starts are found the way
/// that suits one or two starts in 32 pixels (`starts::find_starts`'s `sparse`).
const LONG_RUN: usize = 16;

/// Unmasked counting in two phases per block: find every run start with wide
/// compares (no data-dependent branches), then add the block's runs to the table.
fn count_blocks<T: Label, P: PairTable<T>>(a: &[T], b: &[T], table: &mut P) {
    let avx2 = has_avx2();
    let block = block_len::<T>();
    let mut starts = vec![0u32; block + STARTS_SLACK];
    let mut sparse = false;
    for (a, b) in a.chunks(block).zip(b.chunks(block)) {
        let runs = T::find_starts(a, b, &mut starts, avx2, sparse);
        // The next block's runs are likely about as long as this one's.
        sparse = runs * LONG_RUN <= a.len();
        table.add_runs(a, b, &starts[..=runs]);
    }
}

/// Count the pixel pairs of `a` and `b` (equal lengths) into `table`; where `mask`
/// is given, only pixels with `mask[i] == true` count.
///
/// # Panics
/// If the lengths differ: the bindings check shapes before calling.
#[inline(never)]
pub fn count_pairs<T: Label, P: PairTable<T>>(
    a: &[T],
    b: &[T],
    mask: Option<&[bool]>,
    table: &mut P,
) {
    assert_eq!(a.len(), b.len(), "label slices of different lengths");
    match mask {
        None => count_blocks(a, b, table),
        Some(m) => {
            assert_eq!(m.len(), a.len(), "mask of a different length");
            count_impl(a, b, Some(m), table)
        }
    }
}

/// The whole table of one image pair, single-threaded.
pub fn contingency<T: Label>(
    a: &[T],
    b: &[T],
    mask: Option<&[bool]>,
    ignore_a: &[T],
    ignore_b: &[T],
) -> Contingency<T> {
    let mut table = T::Table::default();
    count_pairs(a, b, mask, &mut table);
    let mut raw = Vec::new();
    table.drain_into(&mut raw);
    finish(raw, ignore_a, ignore_b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};
    use std::collections::BTreeMap;

    fn naive<T: Label>(a: &[T], b: &[T], m: Option<&[bool]>) -> BTreeMap<(T, T), u64> {
        let mut map = BTreeMap::new();
        for i in 0..a.len() {
            if m.is_none_or(|m| m[i]) {
                *map.entry((a[i], b[i])).or_insert(0) += 1;
            }
        }
        map
    }

    fn check<T: Label>(a: &[T], b: &[T], m: Option<&[bool]>) {
        let got = contingency(a, b, m, &[], &[]);
        let want = naive(a, b, m);
        let got_map: BTreeMap<(T, T), u64> = got
            .pairs_a
            .iter()
            .zip(&got.pairs_b)
            .zip(&got.counts)
            .map(|((&a, &b), &n)| ((a, b), n))
            .collect();
        assert_eq!(got_map, want);
        let keys: Vec<_> = want.keys().copied().collect();
        let got_keys: Vec<_> = got
            .pairs_a
            .iter()
            .copied()
            .zip(got.pairs_b.iter().copied())
            .collect();
        assert_eq!(got_keys, keys, "pairs must come sorted");
        let total: u64 = got.areas_a.iter().sum();
        assert_eq!(total, got.areas_b.iter().sum::<u64>());
        assert_eq!(
            total as usize,
            m.map_or(a.len(), |m| m.iter().filter(|&&x| x).count())
        );
        for (k, &ia) in got.index_a.iter().enumerate() {
            assert_eq!(got.labels_a[ia as usize], got.pairs_a[k]);
            assert_eq!(got.labels_b[got.index_b[k] as usize], got.pairs_b[k]);
        }
    }

    /// Piecewise-constant images: runs of random lengths, so both the probe and the
    /// wide compares are exercised, with a few labels or many.
    fn runs<T: Copy>(rng: &mut StdRng, n: usize, labels: &[T], max_run: usize) -> Vec<T> {
        let mut v = Vec::with_capacity(n);
        while v.len() < n {
            let len = rng.gen_range(1..=max_run).min(n - v.len());
            let x = labels[rng.gen_range(0..labels.len())];
            v.extend(std::iter::repeat_n(x, len));
        }
        v
    }

    macro_rules! random_test {
        ($name:ident, $t:ty) => {
            #[test]
            fn $name() {
                let mut rng = StdRng::seed_from_u64(7);
                let few: Vec<$t> = vec![<$t>::MIN, 0 as $t, 1 as $t, <$t>::MAX];
                let many: Vec<$t> = (0..300).map(|_| rng.gen::<$t>()).collect();
                for labels in [&few, &many] {
                    for max_run in [1usize, 3, 40, 500] {
                        for n in [0usize, 1, 2, 31, 32, 33, 1000, 4800, 5000] {
                            let a = runs(&mut rng, n, labels, max_run);
                            let b = runs(&mut rng, n, labels, max_run);
                            check(&a, &b, None);
                            let m: Vec<bool> = runs(&mut rng, n, &[true, false], max_run);
                            check(&a, &b, Some(&m));
                        }
                    }
                }
            }
        };
    }

    random_test!(random_u8, u8);
    random_test!(random_i8, i8);
    random_test!(random_u16, u16);
    random_test!(random_i16, i16);
    random_test!(random_u32, u32);
    random_test!(random_i32, i32);
    random_test!(random_u64, u64);
    random_test!(random_i64, i64);

    #[test]
    fn long_uniform_run_counts_every_pixel() {
        let a = vec![5u16; 100_003];
        let b = vec![9u16; 100_003];
        let c = contingency(&a, &b, None, &[], &[]);
        assert_eq!(c.counts, vec![100_003]);
        assert_eq!(c.labels_a, vec![5]);
        assert_eq!(c.areas_b, vec![100_003]);
    }

    #[test]
    fn ignore_drops_pairs_from_both_marginals() {
        let a = [0u32, 0, 1, 1, 2, 2];
        let b = [7u32, 8, 7, 8, 7, 9];
        let c = contingency(&a, &b, None, &[0], &[9]);
        // Left: (1,7) (1,8) (2,7); (0,*) and (2,9) are gone from every count.
        assert_eq!(c.pairs_a, vec![1, 1, 2]);
        assert_eq!(c.pairs_b, vec![7, 8, 7]);
        assert_eq!(c.labels_b, vec![7, 8]);
        assert_eq!(c.areas_b, vec![2, 1]);
        assert_eq!(c.labels_a, vec![1, 2]);
        assert_eq!(c.areas_a, vec![2, 1]);
    }

    #[test]
    fn hash_table_grows_and_is_reusable() {
        let mut t = HashTable::<u64>::default();
        for k in 0..10_000u64 {
            t.add(k << 40, k, 1);
            t.add(k << 40, k, 2);
        }
        let mut out = Vec::new();
        t.drain_into(&mut out);
        assert_eq!(out.len(), 10_000);
        assert!(out.iter().all(|&(a, b, n)| a == b << 40 && n == 3));
        out.clear();
        t.add(1, 2, 5);
        t.drain_into(&mut out);
        assert_eq!(out, vec![(1, 2, 5)]);
    }

    #[test]
    fn signed_labels_sort_numerically() {
        let a = [-3i16, 5, -3, 0];
        let b = [1i16, 1, -1, 1];
        let c = contingency(&a, &b, None, &[], &[]);
        assert_eq!(c.labels_a, vec![-3, 0, 5]);
        assert_eq!(c.labels_b, vec![-1, 1]);
        assert_eq!(c.pairs_a, vec![-3, -3, 0, 5]);
        assert_eq!(c.pairs_b, vec![-1, 1, 1, 1]);
    }

    #[test]
    fn crafted_ids_do_not_make_long_probes() {
        // b = a * K ^ c sent every pair of the former unkeyed mix, (a * K ^ b) * K2, to
        // one slot: 160,000 pixels took 20 s.
        let a: Vec<u64> = (1..=160_000).collect();
        let b: Vec<u64> = a
            .iter()
            .map(|&x| x.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 12345)
            .collect();
        let old_home = |x: u64, y: u64| (x.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ y) >> 40;
        assert!(a
            .iter()
            .zip(&b)
            .all(|(&x, &y)| old_home(x, y) == old_home(1, b[0])));
        let mut t = HashTable::<u64>::default();
        for (&x, &y) in a.iter().zip(&b) {
            t.add(x, y, 1);
        }
        assert!(t.longest_probe() < LONG_PROBE, "{}", t.longest_probe());
        // Labels chosen to collide under the former one-value mix x * K of the B index.
        let k_inv = {
            // the inverse of K modulo 2^64, by Newton's iteration
            let k: u64 = 0x9E37_79B9_7F4A_7C15;
            let mut x = k;
            for _ in 0..6 {
                x = x.wrapping_mul(2u64.wrapping_sub(k.wrapping_mul(x)));
            }
            assert_eq!(x.wrapping_mul(k), 1);
            x
        };
        let b2: Vec<u64> = (0..50_000u64).map(|i| i.wrapping_mul(k_inv)).collect();
        let a2 = vec![7u64; b2.len()];
        check(&a2, &b2, None);
        let c = contingency(&a2, &b2, None, &[], &[]);
        assert_eq!(c.labels_b.len(), 50_000);
    }

    /// The drained `raw` table, finished, holds exactly the pairs and counts of `a`, `b`.
    fn assert_finishes_to_naive(raw: Vec<(u32, u32, u64)>, a: &[u32], b: &[u32]) {
        let got = finish(raw, &[], &[]);
        let want = naive(a, b, None);
        assert_eq!(got.counts.len(), want.len());
        assert!(got
            .pairs_a
            .iter()
            .zip(&got.pairs_b)
            .zip(&got.counts)
            .all(|((&x, &y), &c)| want[&(x, y)] == c));
    }

    /// `count` pairs that share the home of (0, 0) in `t`, found by trying random pairs: as
    /// an adversary who knew the key would choose them.
    fn colliding_pairs(t: &HashTable<u32>, seed: u64, count: usize) -> Vec<(u32, u32)> {
        let mut rng = StdRng::seed_from_u64(seed);
        let target = t.home(0, 0);
        let mut colliding = Vec::new();
        while colliding.len() < count {
            let (x, y) = (rng.gen::<u32>(), rng.gen::<u32>());
            if t.home(x, y) == target {
                colliding.push((x, y));
            }
        }
        colliding
    }

    #[test]
    fn a_long_probe_sequence_draws_a_new_key() {
        // Pairs that share one home under the table's key, found by trying random pairs:
        // as an adversary who knew the key would choose them.
        let mut t = HashTable::<u32>::default();
        let mut colliding = colliding_pairs(&t, 11, 120);
        let key = t.key();
        for &(x, y) in &colliding {
            t.add(x, y, 2);
        }
        assert_ne!(
            t.key(),
            key,
            "a probe sequence of {LONG_PROBE} must change the key"
        );
        assert!(t.longest_probe() < LONG_PROBE);
        let mut out = Vec::new();
        t.drain_into(&mut out);
        out.sort_unstable();
        colliding.sort_unstable();
        colliding.dedup();
        assert_eq!(out.len(), colliding.len());
        assert!(out
            .iter()
            .zip(&colliding)
            .all(|(o, c)| (o.0, o.1) == *c && o.2 == 2));
    }

    #[test]
    fn a_long_probe_while_adding_a_block_rehashes_and_counts_every_run() {
        // The colliding pairs of the test above, as runs of one block: the block's adds
        // hash homes ahead, so the rekey in the middle of a block must start them again.
        let mut t = HashTable::<u32>::default();
        t.grow_to(12);
        let colliding = colliding_pairs(&t, 12, 200);
        let key = t.key();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for (k, &(x, y)) in colliding.iter().enumerate() {
            let len = 1 + k % 3;
            a.extend(std::iter::repeat_n(x, len));
            b.extend(std::iter::repeat_n(y, len));
        }
        // every pair twice, so that the second pass finds the first's slots again
        a.extend_from_within(..);
        b.extend_from_within(..);
        count_pairs(&a, &b, None, &mut t);
        assert_ne!(t.key(), key, "the block's long probe drew a new key");
        assert!(t.longest_probe() < LONG_PROBE);
        let mut raw = Vec::new();
        t.drain_into(&mut raw);
        assert_eq!(raw.len(), colliding.len(), "one slot per pair");
        assert_finishes_to_naive(raw, &a, &b);
    }

    #[test]
    fn probes_stay_short_on_ordinary_ids() {
        for ids in [
            (0..100_000u64).collect::<Vec<_>>(),
            (0..100_000u64).map(|i| i << 32).collect(),
            (0..100_000u64).map(|i| i * 4096).collect(),
        ] {
            let mut t = HashTable::<u64>::default();
            for (k, &x) in ids.iter().enumerate() {
                t.add(x, ids[(k * 7) % ids.len()], 1);
                t.add(x, 0, 1);
            }
            assert!(t.longest_probe() < 64, "{}", t.longest_probe());
            assert_eq!(t.rekeys, 0);
        }
    }

    #[test]
    fn noise_switches_to_appending_runs_and_counts_the_same() {
        let mut rng = StdRng::seed_from_u64(9);
        let n = 3 * APPEND_FROM;
        // noise, then a few pairs again and again: both before and after the switch
        let mut a: Vec<u32> = (0..n).map(|_| rng.gen()).collect();
        let mut b: Vec<u32> = (0..n).map(|_| rng.gen()).collect();
        a.extend((0..50_000).map(|i| (i % 3) as u32));
        b.extend((0..50_000).map(|i| (i % 5) as u32));
        a.extend_from_within(..1000);
        b.extend_from_within(..1000);
        let mut t = HashTable::<u32>::default();
        count_pairs(&a, &b, None, &mut t);
        assert!(t.append && !t.appended.is_empty());
        assert!(t.used.len() < n, "the table stopped growing");
        let mut raw = Vec::new();
        t.drain_into(&mut raw);
        assert!(!t.append && t.appended.is_empty() && t.runs == 0);
        assert_finishes_to_naive(raw, &a, &b);
        // a pooled table is used again from the start: it hashes again
        t.add(1, 2, 3);
        assert!(!t.append);
    }
}
