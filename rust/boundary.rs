//! Boundary agreement of label images, the counts behind the DAVIS F measure.
//!
//! A mask's boundary map marks pixel (y, x) when the 2×2 block of the mask starting
//! there is not uniform (the boundary sits half a pixel toward the origin); on the
//! last row only the right neighbour counts, on the last column only the one below,
//! and the bottom-right pixel is never a boundary. For the mask `L == k` of a label
//! image `L`, the block is non-uniform exactly when the block of `L` holds more than
//! one label and `k` is one of them, so one raster pass gives the boundary pixels of
//! every label at once, in raster order.
//!
//! DAVIS then dilates each map by a structuring element (a disk) over the whole
//! frame and counts the boundary pixels of one mask that fall inside the other's
//! dilation. Here only boundary pixels are dilated: each label's boundary marks, as
//! row bitsets over its bounding box widened by the element, the pixels from which
//! it is within reach, and a pair's count is one bit test per boundary pixel of the
//! other mask. The cost follows the boundaries' length times the element's height,
//! not the frame's area, and the bitsets of a label serve every pair it is in.

use std::borrow::Cow;
use std::io::Read;
use std::ops::Range;
use std::path::Path;

use crate::decode::{decode_png_into, Cast, DecodeError, Pixels};
use crate::parallel::map_jobs;
use crate::table::Label;

/// A structuring element: for each row offset `dy`, the column offsets `lo..=hi`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StructuringElement {
    /// (dy, lo, hi), nearest rows first: most points find a partner close by.
    rows: Vec<(i64, i64, i64)>,
}

impl StructuringElement {
    /// The rows of an element as (dy, lo, hi), `lo <= hi`; empty rows are left out.
    pub fn new(rows: impl IntoIterator<Item = (i64, i64, i64)>) -> Result<Self, String> {
        let mut rows: Vec<(i64, i64, i64)> = rows.into_iter().collect();
        for &(dy, lo, hi) in &rows {
            if lo > hi {
                return Err(format!(
                    "element row {dy}: column range {lo}..={hi} is empty"
                ));
            }
        }
        rows.sort_by_key(|&(dy, _, _)| (dy.abs(), dy));
        if rows.windows(2).any(|w| w[0].0 == w[1].0) {
            return Err("element rows must have distinct row offsets".into());
        }
        Ok(StructuringElement { rows })
    }

    /// The disk `dx² + dy² <= r²` of an integer radius.
    pub fn disk(radius: u32) -> Self {
        let r = i64::from(radius);
        let rows = (-r..=r).map(|dy| {
            let mut half = 0;
            while (half + 1) * (half + 1) + dy * dy <= r * r {
                half += 1;
            }
            (dy, -half, half)
        });
        StructuringElement::new(rows).expect("a disk's rows are valid")
    }

    /// Offsets that reach furthest: (min dy, max dy, min dx, max dx), or None if empty.
    fn reach(&self) -> Option<(i64, i64, i64, i64)> {
        let dy0 = self.rows.iter().map(|r| r.0).min()?;
        let dy1 = self.rows.iter().map(|r| r.0).max()?;
        let dx0 = self.rows.iter().map(|r| r.1).min()?;
        let dx1 = self.rows.iter().map(|r| r.2).max()?;
        Some((dy0, dy1, dx0, dx1))
    }
}

/// The boundary pixels of one label, indexed by row.
#[derive(Default, Debug)]
struct Boundary {
    /// First and last row holding a boundary pixel (meaningless when empty).
    y0: usize,
    y1: usize,
    /// Columns of the boundary pixels, row after row, increasing within a row.
    xs: Vec<u32>,
    /// `xs[starts[y - y0]..starts[y - y0 + 1]]` are the columns of row y.
    starts: Vec<u32>,
    /// Column range of all points.
    x0: u32,
    x1: u32,
}

impl Boundary {
    fn len(&self) -> usize {
        self.xs.len()
    }

    /// The points, row by row: (y, columns of that row).
    fn rows(&self) -> impl Iterator<Item = (i64, &[u32])> {
        self.starts.windows(2).enumerate().map(move |(r, pair)| {
            (
                (self.y0 + r) as i64,
                &self.xs[pair[0] as usize..pair[1] as usize],
            )
        })
    }
}

/// Collects, in raster order, the boundary pixels of the `wanted` labels.
struct Builder {
    rows: Vec<Vec<(u32, u32)>>,
}

impl Builder {
    fn finish(self) -> Vec<Boundary> {
        self.rows
            .into_iter()
            .map(|pts| {
                let Some(&(y0, _)) = pts.first() else {
                    return Boundary::default();
                };
                let y1 = pts.last().map_or(y0, |p| p.0);
                let mut starts = vec![0u32; (y1 - y0) as usize + 2];
                for &(y, _) in &pts {
                    starts[(y - y0) as usize + 1] += 1;
                }
                for i in 1..starts.len() {
                    starts[i] += starts[i - 1];
                }
                let xs: Vec<u32> = pts.iter().map(|p| p.1).collect();
                let x0 = xs.iter().copied().min().unwrap_or(0);
                let x1 = xs.iter().copied().max().unwrap_or(0);
                Boundary {
                    y0: y0 as usize,
                    y1: y1 as usize,
                    xs,
                    starts,
                    x0,
                    x1,
                }
            })
            .collect()
    }
}

/// Pixels per chunk tested at once for a uniform stretch.
const CHUNK: usize = 32;

/// Bit k set when the 2×2 block starting at `x + k` (rows r0, r1) is not uniform;
/// None when the chunk does not fit before the last column. Labels are compared with XOR
/// so that the test of a whole chunk is branch-free; the chunk is taken as arrays of a
/// length known when compiling, so the test is a few vector instructions with no bounds
/// checks (over slices it compiled to a byte-at-a-time loop, 3 ms of a 480×854 frame).
#[inline(always)]
fn chunk_edges<T: Label>(r0: &[T], r1: &[T], x: usize) -> Option<u32> {
    let top: &[T; CHUNK + 1] = r0.get(x..x + CHUNK + 1)?.try_into().ok()?;
    let bottom: &[T; CHUNK + 1] = r1.get(x..x + CHUNK + 1)?.try_into().ok()?;
    let differ =
        |k: usize| (top[k] ^ top[k + 1]) | (top[k] ^ bottom[k]) | (bottom[k] ^ bottom[k + 1]);
    let mut acc = T::default();
    for k in 0..CHUNK {
        acc = acc | differ(k);
    }
    if acc == T::default() {
        return Some(0);
    }
    let mut edges = 0u32;
    for k in 0..CHUNK {
        edges |= u32::from(differ(k) != T::default()) << k;
    }
    Some(edges)
}

/// The boundary pixels of each label in `wanted` (in that order) of an H×W image: the
/// raster pass built for AVX2 where the CPU has it (a chunk's test is then one vector wide
/// for 8-bit labels, two SSE2 halves otherwise), the same code either way.
/// Only the blocks of rows `rows` are tested: a caller that knows where the labels are
/// gives the rows from one above the first that holds one to the last.
fn boundaries<T: Label>(
    img: &[T],
    (h, w): (usize, usize),
    wanted: &[T],
    rows: Range<usize>,
) -> Vec<Boundary> {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, the only feature the function is built with.
        return unsafe { boundaries_avx2(img, (h, w), wanted, rows) };
    }
    boundaries_any(img, (h, w), wanted, rows)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn boundaries_avx2<T: Label>(
    img: &[T],
    shape: (usize, usize),
    wanted: &[T],
    rows: Range<usize>,
) -> Vec<Boundary> {
    boundaries_any(img, shape, wanted, rows)
}

#[inline(always)]
fn boundaries_any<T: Label>(
    img: &[T],
    (h, w): (usize, usize),
    wanted: &[T],
    rows: Range<usize>,
) -> Vec<Boundary> {
    let mut out = Builder {
        rows: vec![Vec::new(); wanted.len()],
    };
    if h == 0 || w == 0 {
        return out.finish();
    }
    let mut mark = |y: usize, x: usize, labels: &[T]| {
        for (k, &v) in labels.iter().enumerate() {
            if labels[..k].contains(&v) {
                continue;
            }
            if let Some(slot) = wanted.iter().position(|&l| l == v) {
                out.rows[slot].push((y as u32, x as u32));
            }
        }
    };
    for y in rows.start..rows.end.min(h) {
        let r0 = &img[y * w..(y + 1) * w];
        if y + 1 == h {
            // Last row: only the right neighbour counts; the last pixel never.
            for x in 0..w.saturating_sub(1) {
                if r0[x] != r0[x + 1] {
                    mark(y, x, &[r0[x], r0[x + 1]]);
                }
            }
            break;
        }
        let r1 = &img[(y + 1) * w..(y + 2) * w];
        let mut x = 0;
        while x + 1 < w {
            if let Some(mut edges) = chunk_edges(r0, r1, x) {
                while edges != 0 {
                    let xx = x + edges.trailing_zeros() as usize;
                    mark(y, xx, &[r0[xx], r0[xx + 1], r1[xx], r1[xx + 1]]);
                    edges &= edges - 1;
                }
                x += CHUNK;
            } else if let Some(back) = (x + CHUNK + 1).checked_sub(w).filter(|&b| b <= x) {
                // The row's tail: one chunk that ends at the last column, less the bits of
                // the blocks already tested (`back` of them, fewer than CHUNK).
                let mut edges = chunk_edges(r0, r1, x - back).unwrap_or(0) >> back;
                while edges != 0 {
                    let xx = x + edges.trailing_zeros() as usize;
                    mark(y, xx, &[r0[xx], r0[xx + 1], r1[xx], r1[xx + 1]]);
                    edges &= edges - 1;
                }
                x = w - 1;
            } else {
                let v = [r0[x], r0[x + 1], r1[x], r1[x + 1]];
                if v[0] != v[1] || v[0] != v[2] || v[0] != v[3] {
                    mark(y, x, &v);
                }
                x += 1;
            }
        }
        // Last column: only the pixel below counts.
        let x = w - 1;
        if r0[x] != r1[x] {
            mark(y, x, &[r0[x], r1[x]]);
        }
    }
    out.finish()
}

/// The pixels from which a boundary is within reach: each boundary pixel q marks
/// every p = q - offset, row by row as bit runs, over the boundary's bounding box
/// widened by the element and clipped to the image. Built once per label and frame,
/// it answers "is a pixel of this boundary at one of p's offsets" with one bit.
struct Reach {
    y0: i64,
    y1: i64,
    x0: i64,
    x1: i64,
    words: usize,
    bits: Vec<u64>,
}

/// Sets bits `c0..=c1` of a row of words.
fn set_bits(row: &mut [u64], c0: usize, c1: usize) {
    let (w0, w1) = (c0 / 64, c1 / 64);
    let (b0, b1) = (c0 % 64, c1 % 64);
    if w0 == w1 {
        row[w0] |= (u64::MAX << b0) & (u64::MAX >> (63 - b1));
        return;
    }
    row[w0] |= u64::MAX << b0;
    for word in &mut row[w0 + 1..w1] {
        *word = u64::MAX;
    }
    row[w1] |= u64::MAX >> (63 - b1);
}

impl Reach {
    fn new(boundary: &Boundary, element: &StructuringElement, h: usize, w: usize) -> Option<Reach> {
        let (dy0, dy1, dx0, dx1) = element.reach()?;
        if boundary.len() == 0 {
            return None;
        }
        let y0 = (boundary.y0 as i64 - dy1).max(0);
        let y1 = (boundary.y1 as i64 - dy0).min(h as i64 - 1);
        let x0 = (i64::from(boundary.x0) - dx1).max(0);
        let x1 = (i64::from(boundary.x1) - dx0).min(w as i64 - 1);
        if y0 > y1 || x0 > x1 {
            return None;
        }
        let words = ((x1 - x0 + 1) as usize).div_ceil(64);
        let mut bits = vec![0u64; (y1 - y0 + 1) as usize * words];
        for (y, xs) in boundary.rows() {
            for &(dy, lo, hi) in &element.rows {
                let py = y - dy;
                if py < y0 || py > y1 {
                    continue;
                }
                let row = (py - y0) as usize * words;
                let row = &mut bits[row..row + words];
                let mut set = |c0: i64, c1: i64| {
                    let (c0, c1) = (c0.max(x0), c1.min(x1));
                    if c0 <= c1 {
                        set_bits(row, (c0 - x0) as usize, (c1 - x0) as usize);
                    }
                };
                // The columns are increasing, so the ranges of neighbouring points (a
                // boundary's horizontal stretches) are merged and each run is set once.
                let mut run: Option<(i64, i64)> = None;
                for &x in xs {
                    let (c0, c1) = (i64::from(x) - hi, i64::from(x) - lo);
                    run = match run {
                        Some((r0, r1)) if c0 <= r1 + 1 => Some((r0, c1)),
                        Some((r0, r1)) => {
                            set(r0, r1);
                            Some((c0, c1))
                        }
                        None => Some((c0, c1)),
                    };
                }
                if let Some((r0, r1)) = run {
                    set(r0, r1);
                }
            }
        }
        Some(Reach {
            y0,
            y1,
            x0,
            x1,
            words,
            bits,
        })
    }

    fn contains(&self, y: i64, x: i64) -> bool {
        if y < self.y0 || y > self.y1 || x < self.x0 || x > self.x1 {
            return false;
        }
        let c = (x - self.x0) as usize;
        let word = self.bits[(y - self.y0) as usize * self.words + c / 64];
        word >> (c % 64) & 1 == 1
    }
}

/// How many points of `from` have a point of the boundary behind `to` within reach.
fn matched(from: &Boundary, to: Option<&Reach>) -> u64 {
    let Some(to) = to else {
        return 0;
    };
    from.rows()
        .map(|(y, xs)| xs.iter().filter(|&&x| to.contains(y, i64::from(x))).count() as u64)
        .sum()
}

/// The counts of one (label in A, label in B) pair in one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PairCounts {
    /// Boundary pixels of A's mask and of B's mask.
    pub n_a: u64,
    pub n_b: u64,
    /// Boundary pixels of A with a boundary pixel of B within the element, and the reverse.
    pub matched_a: u64,
    pub matched_b: u64,
}

/// One frame: two H×W label images (row-major) and optional void pixels, which count
/// as label `T::default()` in both.
#[derive(Clone, Copy)]
pub struct Frame<'a, T> {
    pub a: &'a [T],
    pub b: &'a [T],
    pub void: Option<&'a [bool]>,
}

fn without_void<'a, T: Label>(img: &'a [T], void: Option<&[bool]>) -> Cow<'a, [T]> {
    match void {
        None => Cow::Borrowed(img),
        Some(v) => Cow::Owned(
            img.iter()
                .zip(v)
                .map(|(&l, &is_void)| if is_void { T::default() } else { l })
                .collect(),
        ),
    }
}

/// Counts of every pair `(pairs_a[i], pairs_b[i])` in one frame.
pub fn frame_counts<T: Label>(
    frame: &Frame<'_, T>,
    h: usize,
    w: usize,
    pairs_a: &[T],
    pairs_b: &[T],
    element: &StructuringElement,
) -> Vec<PairCounts> {
    let a = without_void(frame.a, frame.void);
    let b = without_void(frame.b, frame.void);
    let everywhere = (0..h, 0..h);
    pair_counts(&a, &b, (h, w), (pairs_a, pairs_b), element, everywhere)
}

/// [`frame_counts`] of two images without void pixels, the boundaries sought only in the
/// rows of blocks `rows` (of A, of B).
fn pair_counts<T: Label>(
    a: &[T],
    b: &[T],
    (h, w): (usize, usize),
    (pairs_a, pairs_b): (&[T], &[T]),
    element: &StructuringElement,
    rows: (Range<usize>, Range<usize>),
) -> Vec<PairCounts> {
    let (wanted_a, wanted_b) = (distinct(pairs_a), distinct(pairs_b));
    let ba = boundaries(a, (h, w), &wanted_a, rows.0);
    let bb = boundaries(b, (h, w), &wanted_b, rows.1);
    let reach = |bs: &[Boundary]| -> Vec<Option<Reach>> {
        bs.iter().map(|bd| Reach::new(bd, element, h, w)).collect()
    };
    let (ra, rb) = (reach(&ba), reach(&bb));
    pairs_a
        .iter()
        .zip(pairs_b)
        .map(|(la, lb)| {
            let ia = wanted_a.iter().position(|l| l == la).unwrap_or(0);
            let ib = wanted_b.iter().position(|l| l == lb).unwrap_or(0);
            let (pa, pb) = (&ba[ia], &bb[ib]);
            let (n_a, n_b) = (pa.len() as u64, pb.len() as u64);
            let both = n_a > 0 && n_b > 0;
            PairCounts {
                n_a,
                n_b,
                matched_a: if both {
                    matched(pa, rb[ib].as_ref())
                } else {
                    0
                },
                matched_b: if both {
                    matched(pb, ra[ia].as_ref())
                } else {
                    0
                },
            }
        })
        .collect()
}

/// The pixels behind region similarity J of one pair in one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RegionCounts {
    /// Pixels in both masks, in A's mask, in B's mask.
    pub both: u64,
    pub area_a: u64,
    pub area_b: u64,
}

/// What one pass over a frame's two images finds for J: the pairs' counts, the largest label
/// of A, and in each image the first and last pixel (flat index) that holds one of the
/// pairs' labels, None where none does.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Regions<T> {
    pub counts: Vec<RegionCounts>,
    pub largest_a: T,
    pub span_a: Option<(usize, usize)>,
    pub span_b: Option<(usize, usize)>,
}

/// `span` widened to the pixels `start..start + n`.
fn widen(span: &mut Option<(usize, usize)>, start: usize, n: usize) {
    let last = start + n - 1;
    *span = Some(span.map_or((start, last), |(f, l)| (f.min(start), l.max(last))));
}

/// The labels in first-seen order, each once.
fn distinct<T: Label>(labels: &[T]) -> Vec<T> {
    let mut out: Vec<T> = Vec::new();
    for &l in labels {
        if !out.contains(&l) {
            out.push(l);
        }
    }
    out
}

/// Whether every label of a chunk is `label`, in a loop of a length known when compiling.
#[inline(always)]
fn holds_only<T: Label>(chunk: &[T], label: T) -> bool {
    let Ok(chunk) = <&[T; CHUNK]>::try_from(chunk) else {
        return false;
    };
    let mut spread = T::default();
    for &v in chunk {
        spread = spread | (v ^ label);
    }
    spread == T::default()
}

/// Region counts of every pair `(pairs_a[i], pairs_b[i])` of two equal-length label images,
/// and the largest label of A. Only the pairs' labels are counted, so a frame of a few
/// objects needs no contingency table: chunks where both images hold one label each (most
/// of a mask) add to one slot at once, the others pixel by pixel.
pub fn region_counts<T: Label>(a: &[T], b: &[T], pairs_a: &[T], pairs_b: &[T]) -> Regions<T> {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, the only feature the function is built with.
        return unsafe { region_counts_avx2(a, b, pairs_a, pairs_b) };
    }
    region_counts_any(a, b, pairs_a, pairs_b)
}

/// [`region_counts`] built for AVX2, as the raster pass is (a chunk's test in one vector).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn region_counts_avx2<T: Label>(
    a: &[T],
    b: &[T],
    pairs_a: &[T],
    pairs_b: &[T],
) -> Regions<T> {
    region_counts_any(a, b, pairs_a, pairs_b)
}

#[inline(always)]
fn region_counts_any<T: Label>(a: &[T], b: &[T], pairs_a: &[T], pairs_b: &[T]) -> Regions<T> {
    let (wanted_a, wanted_b) = (distinct(pairs_a), distinct(pairs_b));
    let nb = wanted_b.len();
    let mut area_a = vec![0u64; wanted_a.len()];
    let mut area_b = vec![0u64; nb];
    let mut joint = vec![0u64; wanted_a.len() * nb];
    // Neighbouring chunks mostly hold the same labels: their slots are looked up once.
    let mut last: Option<(T, T, Option<usize>, Option<usize>)> = None;
    let (mut span_a, mut span_b) = (None, None);
    // `n` pixels from `start` hold la in A and lb in B.
    let mut add = |la: T, lb: T, start: usize, n: usize| {
        let (ia, ib) = match last {
            Some((pa, pb, ia, ib)) if pa == la && pb == lb => (ia, ib),
            _ => {
                let ia = wanted_a.iter().position(|&l| l == la);
                let ib = wanted_b.iter().position(|&l| l == lb);
                last = Some((la, lb, ia, ib));
                (ia, ib)
            }
        };
        if let Some(ia) = ia {
            area_a[ia] += n as u64;
            widen(&mut span_a, start, n);
        }
        if let Some(ib) = ib {
            area_b[ib] += n as u64;
            widen(&mut span_b, start, n);
        }
        if let (Some(ia), Some(ib)) = (ia, ib) {
            joint[ia * nb + ib] += n as u64;
        }
    };
    let mut largest = T::default();
    let n = a.len().min(b.len());
    let mut i = 0;
    while i + CHUNK <= n {
        // A stretch of chunks that hold one label in each image (most of a frame) is
        // one add; the scan over it is a vector loop.
        let (la, lb) = (a[i], b[i]);
        let start = i;
        while i + CHUNK <= n && holds_only(&a[i..i + CHUNK], la) && holds_only(&b[i..i + CHUNK], lb)
        {
            i += CHUNK;
        }
        if i > start {
            largest = largest.max(la);
            add(la, lb, start, i - start);
        } else {
            // A chunk where a label changes: one add per run of one pair.
            let end = i + CHUNK;
            while i < end {
                let (la, lb, start) = (a[i], b[i], i);
                while i < end && a[i] == la && b[i] == lb {
                    i += 1;
                }
                largest = largest.max(la);
                add(la, lb, start, i - start);
            }
        }
    }
    for k in i..n {
        largest = largest.max(a[k]);
        add(a[k], b[k], k, 1);
    }
    let counts = pairs_a
        .iter()
        .zip(pairs_b)
        .map(|(la, lb)| {
            let ia = wanted_a.iter().position(|l| l == la).unwrap_or(0);
            let ib = wanted_b.iter().position(|l| l == lb).unwrap_or(0);
            RegionCounts {
                both: joint[ia * nb + ib],
                area_a: area_a[ia],
                area_b: area_b[ib],
            }
        })
        .collect();
    Regions {
        counts,
        largest_a: largest,
        span_a,
        span_b,
    }
}

/// Why a set of frames cannot be counted.
#[derive(Debug, PartialEq, Eq)]
pub enum BoundaryError {
    /// A frame's images or void mask do not hold H×W pixels.
    Size {
        frame: usize,
        what: &'static str,
        len: usize,
        expected: usize,
    },
    /// The pair lists differ in length.
    Pairs { a: usize, b: usize },
    /// `threads` is out of bounds, or the worker threads could not be started.
    Parallel(crate::parallel::Error),
    /// A frame file cannot be read or decoded, or holds labels this count does not take.
    Decode(DecodeError),
}

impl std::fmt::Display for BoundaryError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BoundaryError::Size {
                frame,
                what,
                len,
                expected,
            } => write!(
                f,
                "frame {frame}: {what} holds {len} pixels, expected {expected}"
            ),
            BoundaryError::Pairs { a, b } => {
                write!(f, "{a} labels of A for {b} labels of B: pairs must match")
            }
            BoundaryError::Parallel(e) => e.fmt(f),
            BoundaryError::Decode(e) => e.fmt(f),
        }
    }
}

/// Counts of every pair in every frame (frame-major), frames spread over `threads`.
pub fn boundary_counts<T: Label>(
    frames: &[Frame<'_, T>],
    h: usize,
    w: usize,
    pairs_a: &[T],
    pairs_b: &[T],
    element: &StructuringElement,
    threads: usize,
) -> Result<Vec<Vec<PairCounts>>, BoundaryError> {
    if pairs_a.len() != pairs_b.len() {
        return Err(BoundaryError::Pairs {
            a: pairs_a.len(),
            b: pairs_b.len(),
        });
    }
    let n = h * w;
    for (f, fr) in frames.iter().enumerate() {
        let checks = [("A", fr.a.len()), ("B", fr.b.len())]
            .into_iter()
            .chain(fr.void.map(|v| ("the void mask", v.len())));
        for (what, len) in checks {
            if len != n {
                return Err(BoundaryError::Size {
                    frame: f,
                    what,
                    len,
                    expected: n,
                });
            }
        }
    }
    // Frames on the crate's one pool, the workers capped by the frames, pixels and cores.
    let one = |(): &mut (), f: usize| frame_counts(&frames[f], h, w, pairs_a, pairs_b, element);
    map_jobs(frames.len(), frames.len() * n, threads, || (), one).map_err(BoundaryError::Parallel)
}

/// One frame as two PNG files (A's, B's), each named for messages.
#[derive(Clone, Copy, Debug)]
pub struct PngPair<'a> {
    pub a: &'a Path,
    pub b: &'a Path,
    pub at_a: &'a str,
    pub at_b: &'a str,
}

/// Everything DAVIS scores in one frame: per pair the boundary counts (F) and the region
/// counts (J), and the largest label of A (the result ids the protocol checks).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FrameCounts {
    pub boundary: Vec<PairCounts>,
    pub region: Vec<RegionCounts>,
    pub largest_a: u64,
}

/// A worker's buffers, reused from frame to frame so that no frame pays for fresh pages.
#[derive(Default)]
struct Buffers {
    file: Vec<u8>,
    scratch: Vec<u8>,
    a: Option<Pixels>,
    b: Option<Pixels>,
    wide_a: Vec<u16>,
    wide_b: Vec<u16>,
}

impl Buffers {
    fn bytes(&self) -> usize {
        let pixels = |p: &Option<Pixels>| {
            p.as_ref()
                .map_or(0, |p| p.len() * usize::from(p.kind().bits) / 8)
        };
        self.file.capacity()
            + self.scratch.capacity()
            + pixels(&self.a)
            + pixels(&self.b)
            + 2 * (self.wide_a.capacity() + self.wide_b.capacity())
    }
}

/// The most bytes of buffers a thread keeps between calls (a 1080p frame's need ~10 MB).
const KEPT_BYTES: usize = 32 << 20;

thread_local! {
    /// The buffers a thread used in its last call: a call is one sequence, and without them
    /// its first frames paid for zeroing fresh pages (~1 ms of a 480p sequence).
    static KEPT: std::cell::RefCell<Option<Buffers>> = const { std::cell::RefCell::new(None) };
}

/// A worker's buffers, taken from those its thread kept and given back when dropped.
struct Kept(Buffers);

impl Kept {
    fn take() -> Kept {
        Kept(
            KEPT.try_with(|k| k.take())
                .ok()
                .flatten()
                .unwrap_or_default(),
        )
    }
}

impl Drop for Kept {
    fn drop(&mut self) {
        let buffers = std::mem::take(&mut self.0);
        if buffers.bytes() <= KEPT_BYTES {
            // A thread that is exiting has no store left; its buffers are then freed.
            let _ = KEPT.try_with(|k| *k.borrow_mut() = Some(buffers));
        }
    }
}

/// The pairs' labels as `T`, None when one cannot be a pixel of that type.
fn labels_as<T: TryFrom<u64>>(labels: &[u64]) -> Option<Vec<T>> {
    labels.iter().map(|&l| T::try_from(l).ok()).collect()
}

/// The labels of a pair list as each pixel type a PNG decodes to.
struct PairLabels {
    u8s: Option<(Vec<u8>, Vec<u8>)>,
    u16s: Option<(Vec<u16>, Vec<u16>)>,
}

/// The PNG signature and the IHDR chunk header that must follow it.
const PNG_START: &[u8] = b"\x89PNG\r\n\x1a\n\x00\x00\x00\x0dIHDR";
/// Where IHDR's colour type is.
const COLOUR_TYPE_AT: usize = 25;

fn read_png(
    path: &Path,
    at: &str,
    buffers: &mut Buffers,
    out: &mut Option<Pixels>,
    max_pixels: usize,
) -> Result<(usize, usize), BoundaryError> {
    buffers.file.clear();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut buffers.file))
        .map_err(|e| {
            BoundaryError::Decode(DecodeError {
                unsupported: false,
                message: format!("{at}: cannot read {}: {e}", path.display()),
            })
        })?;
    // As the Python side reads them: only grey-level (colour type 0) and palette (3) PNGs
    // hold object ids as they are; the decoder would also take grey saved as colour.
    let colour = buffers.file.get(COLOUR_TYPE_AT).copied();
    if !buffers.file.starts_with(PNG_START) || !matches!(colour, Some(0 | 3)) {
        return Err(BoundaryError::Decode(DecodeError {
            unsupported: true,
            message: format!(
                "{at}: {} is not a grey-level or palette PNG",
                path.display()
            ),
        }));
    }
    let pixels = out.get_or_insert(Pixels::U8(Vec::new()));
    decode_png_into(&buffers.file, &mut buffers.scratch, pixels, max_pixels)
        .map_err(|p| BoundaryError::Decode(p.at(at, false)))
}

fn count_frame<T: Label>(
    a: &[T],
    b: &[T],
    (h, w): (usize, usize),
    pairs: (&[T], &[T]),
    element: &StructuringElement,
) -> FrameCounts {
    let regions = region_counts(a, b, pairs.0, pairs.1);
    // A label's boundary lies in the blocks of the rows it is in and of the row above, so
    // the raster pass skips the rest of the frame (most of it, for a few objects).
    let rows = |span: Option<(usize, usize)>| {
        span.map_or(0..0, |(first, last)| {
            (first / w).saturating_sub(1)..last / w + 1
        })
    };
    let rows = (rows(regions.span_a), rows(regions.span_b));
    FrameCounts {
        boundary: pair_counts(a, b, (h, w), pairs, element, rows),
        region: regions.counts,
        largest_a: regions.largest_a.bits(),
    }
}

/// One frame decoded into the worker's buffers and counted while its pixels are in cache.
fn png_frame(
    k: usize,
    pair: &PngPair<'_>,
    buffers: &mut Buffers,
    shape: (usize, usize),
    labels: &PairLabels,
    element: &StructuringElement,
    max_pixels: usize,
) -> Result<FrameCounts, BoundaryError> {
    let mut a = buffers.a.take();
    let mut b = buffers.b.take();
    let dims = [
        (
            read_png(pair.a, pair.at_a, buffers, &mut a, max_pixels)?,
            "A",
        ),
        (
            read_png(pair.b, pair.at_b, buffers, &mut b, max_pixels)?,
            "B",
        ),
    ];
    for ((fh, fw), what) in dims {
        if (fh, fw) != shape {
            return Err(BoundaryError::Size {
                frame: k,
                what,
                len: fh * fw,
                expected: shape.0 * shape.1,
            });
        }
    }
    let unsupported = |what: &str| {
        BoundaryError::Decode(DecodeError {
            unsupported: true,
            message: format!("frame {k}: {what}"),
        })
    };
    let counted = match (a.as_ref(), b.as_ref(), &labels.u8s, &labels.u16s) {
        (Some(Pixels::U8(va)), Some(Pixels::U8(vb)), Some((la, lb)), _) => {
            count_frame(va, vb, shape, (la, lb), element)
        }
        (
            Some(pa @ (Pixels::U8(_) | Pixels::U16(_))),
            Some(pb @ (Pixels::U8(_) | Pixels::U16(_))),
            _,
            Some((la, lb)),
        ) => {
            // 16-bit PNGs, or one of each: both as 16-bit labels.
            let n = shape.0 * shape.1;
            buffers.wide_a.resize(n, 0);
            buffers.wide_b.resize(n, 0);
            u16::cast_into(pa, &mut buffers.wide_a);
            u16::cast_into(pb, &mut buffers.wide_b);
            count_frame(&buffers.wide_a, &buffers.wide_b, shape, (la, lb), element)
        }
        (Some(Pixels::U8(_) | Pixels::U16(_)), Some(Pixels::U8(_) | Pixels::U16(_)), _, _) => {
            return Err(unsupported("a pair's label does not fit the frames' dtype"));
        }
        _ => return Err(unsupported("the frames are not 8- or 16-bit label PNGs")),
    };
    buffers.a = a;
    buffers.b = b;
    Ok(counted)
}

/// Boundary and region counts of every pair in every frame of PNG files, each frame decoded
/// and counted by one worker on the crate's one pool (its pixels never leave the worker's
/// buffers), frames in order. Every file must be an 8- or 16-bit grey or palette PNG of
/// `shape` (height, width); the first that is not, or cannot be read, is the error.
pub fn png_pair_counts(
    frames: &[PngPair<'_>],
    shape: (usize, usize),
    pairs_a: &[u64],
    pairs_b: &[u64],
    element: &StructuringElement,
    threads: usize,
    max_pixels: usize,
) -> Result<Vec<FrameCounts>, BoundaryError> {
    if pairs_a.len() != pairs_b.len() {
        return Err(BoundaryError::Pairs {
            a: pairs_a.len(),
            b: pairs_b.len(),
        });
    }
    let labels = PairLabels {
        u8s: labels_as(pairs_a).zip(labels_as(pairs_b)),
        u16s: labels_as(pairs_a).zip(labels_as(pairs_b)),
    };
    let pixels = frames.len() * 2 * shape.0 * shape.1;
    let one = |kept: &mut Kept, k: usize| {
        png_frame(
            k,
            &frames[k],
            &mut kept.0,
            shape,
            &labels,
            element,
            max_pixels,
        )
    };
    let counted = map_jobs(frames.len(), pixels, threads, Kept::take, one)
        .map_err(BoundaryError::Parallel)?;
    counted.into_iter().collect()
}

/// One PNG's size and largest label.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PngLabels {
    pub height: usize,
    pub width: usize,
    /// The largest label other than the one skipped; 0 when there is none.
    pub largest: u64,
}

/// Size and largest label other than `skip` of each PNG (`files`: path and name for
/// messages), decoded with [`png_pair_counts`]'s checks and buffers: DAVIS's objects are
/// the ids of a sequence's first annotation, void (255) left out.
pub fn png_largest_labels(
    files: &[(&Path, &str)],
    skip: u64,
    threads: usize,
    max_pixels: usize,
) -> Result<Vec<PngLabels>, BoundaryError> {
    // In the pixels' own type, the skipped label taken as 0: a max over widened, filtered
    // values was a scalar loop, 2 ms of a sequence's two frames.
    fn largest<T: Copy + Ord + Default + Into<u64> + TryFrom<u64>>(v: &[T], skip: u64) -> u64 {
        let top = match T::try_from(skip) {
            Ok(skip) => v.iter().fold(T::default(), |m, &x| {
                m.max(if x == skip { T::default() } else { x })
            }),
            Err(_) => v.iter().copied().max().unwrap_or_default(),
        };
        top.into()
    }
    let one = |kept: &mut Kept, k: usize| {
        let (path, at) = files[k];
        let buffers = &mut kept.0;
        let mut pixels = buffers.a.take();
        let (height, width) = read_png(path, at, buffers, &mut pixels, max_pixels)?;
        let largest = match &pixels {
            Some(Pixels::U8(v)) => largest(v, skip),
            Some(Pixels::U16(v)) => largest(v, skip),
            _ => {
                return Err(BoundaryError::Decode(DecodeError {
                    unsupported: true,
                    message: format!("{at}: not an 8- or 16-bit label PNG"),
                }))
            }
        };
        buffers.a = pixels;
        Ok(PngLabels {
            height,
            width,
            largest,
        })
    };
    let pixels = files.len() * (1 << 18); // the sizes are not known before decoding
    let found =
        map_jobs(files.len(), pixels, threads, Kept::take, one).map_err(BoundaryError::Parallel)?;
    found.into_iter().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The definition, pixel by pixel: boundary maps, then a brute-force dilation.
    fn brute(
        a: &[u8],
        b: &[u8],
        h: usize,
        w: usize,
        la: u8,
        lb: u8,
        el: &StructuringElement,
    ) -> PairCounts {
        let bmap = |img: &[u8], l: u8| -> Vec<bool> {
            let m = |y: usize, x: usize| img[y * w + x] == l;
            let mut out = vec![false; h * w];
            for y in 0..h {
                for x in 0..w {
                    let v = m(y, x);
                    out[y * w + x] = if y + 1 < h && x + 1 < w {
                        v != m(y, x + 1) || v != m(y + 1, x) || v != m(y + 1, x + 1)
                    } else if y + 1 == h && x + 1 < w {
                        v != m(y, x + 1)
                    } else if x + 1 == w && y + 1 < h {
                        v != m(y + 1, x)
                    } else {
                        false
                    };
                }
            }
            out
        };
        let (ma, mb) = (bmap(a, la), bmap(b, lb));
        let near = |y: usize, x: usize, other: &[bool]| {
            el.rows.iter().any(|&(dy, lo, hi)| {
                (lo..=hi).any(|dx| {
                    let (yy, xx) = (y as i64 + dy, x as i64 + dx);
                    yy >= 0
                        && xx >= 0
                        && (yy as usize) < h
                        && (xx as usize) < w
                        && other[yy as usize * w + xx as usize]
                })
            })
        };
        let mut c = PairCounts::default();
        for y in 0..h {
            for x in 0..w {
                if ma[y * w + x] {
                    c.n_a += 1;
                    c.matched_a += u64::from(near(y, x, &mb));
                }
                if mb[y * w + x] {
                    c.n_b += 1;
                    c.matched_b += u64::from(near(y, x, &ma));
                }
            }
        }
        c
    }

    fn blobs(rng: &mut impl Rng, h: usize, w: usize, labels: u8) -> Vec<u8> {
        let mut img = vec![0u8; h * w];
        for _ in 0..rng.gen_range(0..6) {
            let (cy, cx) = (rng.gen_range(0..h) as i64, rng.gen_range(0..w) as i64);
            let (ry, rx) = (
                rng.gen_range(0..h as i64 / 2 + 1),
                rng.gen_range(0..w as i64 / 2 + 1),
            );
            let l = rng.gen_range(0..=labels);
            for y in 0..h as i64 {
                for x in 0..w as i64 {
                    if (y - cy).abs() <= ry && (x - cx).abs() <= rx && (y + x) % 7 != 0 {
                        img[y as usize * w + x as usize] = l;
                    }
                }
            }
        }
        img
    }

    #[test]
    fn equals_brute_force_on_random_images() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for case in 0..300 {
            let (h, w) = (rng.gen_range(1..40), rng.gen_range(1..100));
            let a = blobs(&mut rng, h, w, 3);
            let b = blobs(&mut rng, h, w, 3);
            let el = if case % 3 == 0 {
                StructuringElement::new([(0, -1, 0), (-1, -1, 0)]).unwrap() // an even element
            } else {
                StructuringElement::disk(rng.gen_range(0..6))
            };
            let pairs_a: Vec<u8> = vec![1, 2, 3, 1];
            let pairs_b: Vec<u8> = vec![1, 2, 3, 3];
            let frame = Frame {
                a: &a,
                b: &b,
                void: None,
            };
            let got = frame_counts(&frame, h, w, &pairs_a, &pairs_b, &el);
            for (i, (&la, &lb)) in pairs_a.iter().zip(&pairs_b).enumerate() {
                assert_eq!(
                    got[i],
                    brute(&a, &b, h, w, la, lb, &el),
                    "case {case} pair {i}"
                );
            }
        }
    }

    #[test]
    fn elements_wider_than_a_word() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(23);
        for case in 0..6 {
            let (h, w) = (rng.gen_range(1..14), rng.gen_range(60..200));
            let a = blobs(&mut rng, h, w, 2);
            let b = blobs(&mut rng, h, w, 2);
            let el = StructuringElement::disk(rng.gen_range(30..90));
            let frame = Frame {
                a: &a,
                b: &b,
                void: None,
            };
            let got = frame_counts(&frame, h, w, &[1, 2], &[2, 2], &el);
            assert_eq!(got[0], brute(&a, &b, h, w, 1, 2, &el), "case {case}");
            assert_eq!(got[1], brute(&a, &b, h, w, 2, 2, &el), "case {case}");
        }
    }

    #[test]
    fn void_pixels_count_as_background_in_both() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let (h, w) = (23, 31);
        let a = blobs(&mut rng, h, w, 2);
        let b = blobs(&mut rng, h, w, 2);
        let void: Vec<bool> = (0..h * w).map(|i| i % 5 == 0).collect();
        let clear = |img: &[u8]| -> Vec<u8> {
            img.iter()
                .zip(&void)
                .map(|(&l, &v)| if v { 0 } else { l })
                .collect()
        };
        let el = StructuringElement::disk(2);
        let frame = Frame {
            a: &a,
            b: &b,
            void: Some(&void),
        };
        let got = frame_counts(&frame, h, w, &[1, 2], &[1, 2], &el);
        let (ca, cb) = (clear(&a), clear(&b));
        assert_eq!(got[0], brute(&ca, &cb, h, w, 1, 1, &el));
        assert_eq!(got[1], brute(&ca, &cb, h, w, 2, 2, &el));
    }

    #[test]
    fn threads_give_the_same_counts_and_sizes_are_checked() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let (h, w) = (17, 45);
        let imgs: Vec<Vec<u8>> = (0..12).map(|_| blobs(&mut rng, h, w, 2)).collect();
        let frames: Vec<Frame<'_, u8>> = imgs
            .chunks(2)
            .map(|p| Frame {
                a: &p[0],
                b: &p[1],
                void: None,
            })
            .collect();
        let el = StructuringElement::disk(3);
        let one = boundary_counts(&frames, h, w, &[1, 2], &[2, 2], &el, 1).unwrap();
        let two = boundary_counts(&frames, h, w, &[1, 2], &[2, 2], &el, 2).unwrap();
        assert_eq!(one, two);
        let short = [Frame {
            a: &imgs[0][1..],
            b: &imgs[1],
            void: None,
        }];
        assert_eq!(
            boundary_counts(&short, h, w, &[1], &[1], &el, 1).unwrap_err(),
            BoundaryError::Size {
                frame: 0,
                what: "A",
                len: h * w - 1,
                expected: h * w
            }
        );
        assert!(boundary_counts(&frames, h, w, &[1], &[1, 2], &el, 1).is_err());
    }

    /// Region counts by their definition, pixel by pixel.
    fn region_brute<T: Label>(a: &[T], b: &[T], la: T, lb: T) -> RegionCounts {
        let mut c = RegionCounts::default();
        for (&x, &y) in a.iter().zip(b) {
            c.area_a += u64::from(x == la);
            c.area_b += u64::from(y == lb);
            c.both += u64::from(x == la && y == lb);
        }
        c
    }

    #[test]
    fn region_counts_equal_their_definition() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(31);
        for case in 0..200 {
            // lengths around the chunk size, and frames with a tail past the last chunk
            let (h, w) = (rng.gen_range(1..30), rng.gen_range(1..80));
            let a = blobs(&mut rng, h, w, 3);
            let b = blobs(&mut rng, h, w, 3);
            let pairs_a: Vec<u8> = vec![1, 2, 3, 1, 0, 9];
            let pairs_b: Vec<u8> = vec![1, 2, 1, 3, 0, 9];
            let got = region_counts(&a, &b, &pairs_a, &pairs_b);
            assert_eq!(
                got.largest_a,
                a.iter().copied().max().unwrap(),
                "case {case}"
            );
            for (i, (&la, &lb)) in pairs_a.iter().zip(&pairs_b).enumerate() {
                assert_eq!(
                    got.counts[i],
                    region_brute(&a, &b, la, lb),
                    "case {case} pair {i}"
                );
            }
            let span = |img: &[u8], labels: &[u8]| {
                let at = |i: &usize| labels.contains(&img[*i]);
                let first = (0..img.len()).find(at)?;
                Some((first, (0..img.len()).rev().find(at)?))
            };
            assert_eq!(got.span_a, span(&a, &pairs_a), "case {case}");
            assert_eq!(got.span_b, span(&b, &pairs_b), "case {case}");
            // the same labels as 16- and 64-bit, shifted past the 8-bit range
            let wide =
                |img: &[u8]| -> Vec<u64> { img.iter().map(|&v| u64::from(v) << 40).collect() };
            let (aw, bw) = (wide(&a), wide(&b));
            let (pw_a, pw_b) = (wide(&pairs_a), wide(&pairs_b));
            let got_w = region_counts(&aw, &bw, &pw_a, &pw_b);
            assert_eq!(got_w.counts, got.counts, "case {case}");
            assert_eq!((got_w.span_a, got_w.span_b), (got.span_a, got.span_b));
            assert_eq!(got_w.largest_a, u64::from(got.largest_a) << 40);
        }
        let none = region_counts::<u16>(&[], &[], &[1], &[1]);
        assert_eq!(none.counts, vec![RegionCounts::default()]);
        assert_eq!((none.largest_a, none.span_a, none.span_b), (0, None, None));
    }

    fn png_file(
        dir: &Path,
        name: &str,
        w: u32,
        h: u32,
        depth: png::BitDepth,
        data: &[u8],
    ) -> std::path::PathBuf {
        let path = dir.join(name);
        let file = std::fs::File::create(&path).unwrap();
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(depth);
        let mut writer = enc.write_header().unwrap();
        writer.write_image_data(data).unwrap();
        writer.finish().unwrap();
        path
    }

    fn scratch_dir(name: &str) -> std::path::PathBuf {
        let dir =
            std::env::temp_dir().join(format!("segconsist-boundary-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn png_pairs_count_as_the_decoded_frames_do() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let dir = scratch_dir("pairs");
        let (h, w) = (37, 101);
        let el = StructuringElement::disk(3);
        let (pairs_a, pairs_b) = ([1u64, 2, 2, 7], [1u64, 2, 1, 7]);
        let mut files = Vec::new();
        let mut want = Vec::new();
        for t in 0..5 {
            let a = blobs(&mut rng, h, w, 2);
            let b = blobs(&mut rng, h, w, 2);
            // frame 3's truth as a 16-bit PNG: both frames are then counted as 16-bit labels
            let pb = if t == 3 {
                let be: Vec<u8> = b.iter().flat_map(|&v| u16::from(v).to_be_bytes()).collect();
                png_file(
                    &dir,
                    &format!("b{t}.png"),
                    w as u32,
                    h as u32,
                    png::BitDepth::Sixteen,
                    &be,
                )
            } else {
                png_file(
                    &dir,
                    &format!("b{t}.png"),
                    w as u32,
                    h as u32,
                    png::BitDepth::Eight,
                    &b,
                )
            };
            let pa = png_file(
                &dir,
                &format!("a{t}.png"),
                w as u32,
                h as u32,
                png::BitDepth::Eight,
                &a,
            );
            files.push((pa, pb));
            let frame = Frame {
                a: &a,
                b: &b,
                void: None,
            };
            let la: Vec<u8> = pairs_a.iter().map(|&l| l as u8).collect();
            let lb: Vec<u8> = pairs_b.iter().map(|&l| l as u8).collect();
            let regions = region_counts(&a, &b, &la, &lb);
            want.push(FrameCounts {
                boundary: frame_counts(&frame, h, w, &la, &lb, &el),
                region: regions.counts,
                largest_a: u64::from(regions.largest_a),
            });
        }
        let pairs: Vec<PngPair<'_>> = files
            .iter()
            .map(|(a, b)| PngPair {
                a,
                b,
                at_a: "a",
                at_b: "b",
            })
            .collect();
        for threads in [1, 2] {
            let got = png_pair_counts(&pairs, (h, w), &pairs_a, &pairs_b, &el, threads, 1 << 20);
            assert_eq!(got.unwrap(), want, "{threads} threads");
        }
        // A frame of another size, a missing file, a label no 16-bit pixel holds.
        let mut bad = pairs.clone();
        let small = png_file(&dir, "small.png", 3, 2, png::BitDepth::Eight, &[0; 6]);
        bad[2].a = &small;
        let err = png_pair_counts(&bad, (h, w), &pairs_a, &pairs_b, &el, 1, 1 << 20).unwrap_err();
        assert_eq!(
            err.to_string(),
            format!("frame 2: A holds 6 pixels, expected {}", h * w)
        );
        let missing = dir.join("missing.png");
        bad[2].a = &missing;
        bad[2].at_a = "result frame 00002";
        let err = png_pair_counts(&bad, (h, w), &pairs_a, &pairs_b, &el, 1, 1 << 20).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("result frame 00002: cannot read"),
            "{err}"
        );
        let err = png_pair_counts(&pairs, (h, w), &[1 << 20], &[1], &el, 1, 1 << 20).unwrap_err();
        assert!(matches!(
            err,
            BoundaryError::Decode(DecodeError {
                unsupported: true,
                ..
            })
        ));
        // The largest labels of the files, one label skipped.
        let (a0, b3) = (&files[0].0, &files[3].1);
        let found = png_largest_labels(&[(a0, "a"), (b3, "b")], 2, 1, 1 << 20).unwrap();
        let shape = |l: &PngLabels| (l.height, l.width);
        assert_eq!(found.iter().map(shape).collect::<Vec<_>>(), vec![(h, w); 2]);
        assert!(found.iter().all(|l| l.largest == 1), "{found:?}"); // blobs of labels 0..=2
        let err = png_largest_labels(&[(&missing, "gone")], 2, 1, 1 << 20).unwrap_err();
        assert!(err.to_string().starts_with("gone: cannot read"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_rows_without_the_pairs_labels_are_skipped_exactly() {
        // Small objects in a few rows (the first and last included) among labels no pair
        // asks for: the raster pass over the objects' rows only counts what the whole does.
        let mut rng = rand::rngs::StdRng::seed_from_u64(41);
        for case in 0..300 {
            let (h, w) = (rng.gen_range(1..50), rng.gen_range(1..70));
            let mut img = || {
                let mut img: Vec<u8> = (0..h * w).map(|i| if i % 11 < 3 { 9 } else { 0 }).collect();
                for _ in 0..rng.gen_range(0..3) {
                    let (y, x) = (rng.gen_range(0..h), rng.gen_range(0..w));
                    let (y1, x1) = (
                        (y + rng.gen_range(1..4)).min(h),
                        (x + rng.gen_range(1..9)).min(w),
                    );
                    let label = rng.gen_range(1..3);
                    for yy in y..y1 {
                        img[yy * w + x..yy * w + x1].fill(label);
                    }
                }
                img
            };
            let (a, b) = (img(), img());
            let (pairs_a, pairs_b) = ([1u8, 2, 1], [1u8, 2, 2]);
            let el = StructuringElement::disk(rng.gen_range(0..4));
            let frame = Frame {
                a: &a,
                b: &b,
                void: None,
            };
            let got = count_frame(&a, &b, (h, w), (&pairs_a, &pairs_b), &el);
            let want = frame_counts(&frame, h, w, &pairs_a, &pairs_b, &el);
            assert_eq!(got.boundary, want, "case {case}");
        }
    }

    #[test]
    fn disk_rows() {
        assert_eq!(StructuringElement::disk(0).rows, vec![(0, 0, 0)]);
        let d = StructuringElement::disk(2);
        assert_eq!(d.rows.len(), 5);
        assert!(d.rows.contains(&(2, 0, 0)) && d.rows.contains(&(1, -1, 1)));
        assert!(d.rows.contains(&(0, -2, 2)));
        assert!(StructuringElement::new([(0, 1, 0)]).is_err());
    }
}
