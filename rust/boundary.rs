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
/// so that the test of a whole chunk is branch-free and vectorises.
#[inline(always)]
fn chunk_edges<T: Label>(r0: &[T], r1: &[T], x: usize) -> Option<u32> {
    let (Some(a), Some(b), Some(c), Some(d)) = (
        r0.get(x..x + CHUNK),
        r0.get(x + 1..x + CHUNK + 1),
        r1.get(x..x + CHUNK),
        r1.get(x + 1..x + CHUNK + 1),
    ) else {
        return None;
    };
    let mut acc = T::default();
    for k in 0..CHUNK {
        acc = acc | (a[k] ^ b[k]) | (a[k] ^ c[k]) | (c[k] ^ d[k]);
    }
    if acc == T::default() {
        return Some(0);
    }
    let mut edges = 0u32;
    for k in 0..CHUNK {
        let differ = (a[k] ^ b[k]) | (a[k] ^ c[k]) | (c[k] ^ d[k]);
        edges |= u32::from(differ != T::default()) << k;
    }
    Some(edges)
}

/// The boundary pixels of each label in `wanted` (in that order) of an H×W image: the
/// raster pass built for AVX2 where the CPU has it (a chunk's test is then one vector wide
/// for 8-bit labels, two SSE2 halves otherwise), the same code either way.
fn boundaries<T: Label>(img: &[T], h: usize, w: usize, wanted: &[T]) -> Vec<Boundary> {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, the only feature the function is built with.
        return unsafe { boundaries_avx2(img, h, w, wanted) };
    }
    boundaries_any(img, h, w, wanted)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn boundaries_avx2<T: Label>(img: &[T], h: usize, w: usize, wanted: &[T]) -> Vec<Boundary> {
    boundaries_any(img, h, w, wanted)
}

#[inline(always)]
fn boundaries_any<T: Label>(img: &[T], h: usize, w: usize, wanted: &[T]) -> Vec<Boundary> {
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
    for y in 0..h {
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
                for &x in xs {
                    let c0 = (i64::from(x) - hi).max(x0);
                    let c1 = (i64::from(x) - lo).min(x1);
                    if c0 <= c1 {
                        set_bits(row, (c0 - x0) as usize, (c1 - x0) as usize);
                    }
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
    let dedup = |labels: &[T]| {
        let mut out: Vec<T> = Vec::new();
        for &l in labels {
            if !out.contains(&l) {
                out.push(l);
            }
        }
        out
    };
    let (wanted_a, wanted_b) = (dedup(pairs_a), dedup(pairs_b));
    let a = without_void(frame.a, frame.void);
    let b = without_void(frame.b, frame.void);
    let ba = boundaries(&a, h, w, &wanted_a);
    let bb = boundaries(&b, h, w, &wanted_b);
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
