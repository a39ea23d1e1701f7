//! Property tests: the kernel against a plain reference on random inputs, for every
//! label type, with masks, ignored labels, several frames and thread counts, and every
//! counting strategy forced (each case runs all of them).
//! `PROPTEST_CASES=10000 cargo test --release --no-default-features proptests`
//! runs a longer search than the default 64 cases per type.

use std::collections::BTreeMap;

use proptest::prelude::*;

use crate::parallel::{contingency_frames_with, FramePair};
use crate::strategy::Strategy;
use crate::table::{Contingency, Label};

const STRATEGIES: [Strategy; 4] = [
    Strategy::Auto,
    Strategy::Runs,
    Strategy::Dense,
    Strategy::Sort,
];

/// Cases per label type: `PROPTEST_CASES` or 64.
fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(64)
}

/// The table of one frame by a map: pairs sorted by (a, b), marginals and indices.
fn reference<T: Label>(
    a: &[T],
    b: &[T],
    mask: Option<&[bool]>,
    ignore_a: &[T],
    ignore_b: &[T],
) -> Contingency<T> {
    let mut pairs = BTreeMap::new();
    for i in 0..a.len() {
        if mask.is_some_and(|m| !m[i]) || ignore_a.contains(&a[i]) || ignore_b.contains(&b[i]) {
            continue;
        }
        *pairs.entry((a[i], b[i])).or_insert(0u64) += 1;
    }
    let mut area_a = BTreeMap::new();
    let mut area_b = BTreeMap::new();
    for (&(x, y), &n) in &pairs {
        *area_a.entry(x).or_insert(0u64) += n;
        *area_b.entry(y).or_insert(0u64) += n;
    }
    let position = |m: &BTreeMap<T, u64>, x: T| m.keys().position(|&k| k == x).unwrap() as i64;
    Contingency {
        pairs_a: pairs.keys().map(|k| k.0).collect(),
        pairs_b: pairs.keys().map(|k| k.1).collect(),
        counts: pairs.values().copied().collect(),
        index_a: pairs.keys().map(|k| position(&area_a, k.0)).collect(),
        index_b: pairs.keys().map(|k| position(&area_b, k.1)).collect(),
        labels_a: area_a.keys().copied().collect(),
        areas_a: area_a.values().copied().collect(),
        labels_b: area_b.keys().copied().collect(),
        areas_b: area_b.values().copied().collect(),
    }
}

/// A piecewise-constant image: runs of the given (label choice, length) pairs,
/// repeated `tile` times (so that some inputs are large enough for several workers).
fn image<T: Copy>(labels: &[T], runs: &[(usize, usize)], tile: usize) -> Vec<T> {
    let mut one = Vec::new();
    for &(k, len) in runs {
        one.extend(std::iter::repeat_n(labels[k % labels.len()], len));
    }
    let mut out = Vec::with_capacity(one.len() * tile);
    for _ in 0..tile {
        out.extend_from_slice(&one);
    }
    out
}

macro_rules! kernel_proptest {
    ($name:ident, $t:ty) => {
        proptest! {
            #![proptest_config(ProptestConfig { cases: cases(), ..ProptestConfig::default() })]
            #[test]
            fn $name(
                // a label pool with the type's extremes next to random values
                pool in prop::collection::vec(any::<$t>(), 1..40),
                runs_a in prop::collection::vec((0usize..64, 1usize..40), 0..120),
                runs_b in prop::collection::vec((0usize..64, 1usize..40), 0..120),
                mask_runs in prop::option::of(prop::collection::vec((0usize..2, 1usize..60), 1..40)),
                tile in prop_oneof![4 => Just(1usize), 1 => 1usize..3000],
                n_frames in 1usize..4,
                n_ignore in 0usize..3,
                threads in 1usize..5,
                // runs of 1-3 pixels, as noise and crowded tables have
                short_runs in any::<bool>(),
            ) {
                let shorten = |r: &[(usize, usize)]| -> Vec<(usize, usize)> {
                    r.iter().map(|&(k, n)| (k, if short_runs { n % 3 + 1 } else { n })).collect()
                };
                let (runs_a, runs_b) = (shorten(&runs_a), shorten(&runs_b));
                let mut labels = pool.clone();
                labels.extend([<$t>::MIN, <$t>::MAX, 0 as $t]);
                let a = image(&labels, &runs_a, tile);
                let mut b = image(&labels, &runs_b, tile);
                b.resize(a.len(), labels[0]);
                let mask = mask_runs.map(|r| {
                    let mut m = image(&[false, true], &r, tile);
                    m.resize(a.len(), true);
                    m
                });
                let mut ignore_a: Vec<$t> = labels.iter().copied().take(n_ignore).collect();
                let ignore_b: Vec<$t> = labels.iter().rev().copied().take(n_ignore / 2).collect();
                // frames: consecutive pieces of the images, of unequal lengths
                let cut: Vec<usize> = (0..=n_frames).map(|k| k * a.len() / n_frames).collect();
                let frames: Vec<FramePair<'_, $t>> = cut
                    .windows(2)
                    .map(|w| FramePair {
                        a: &a[w[0]..w[1]],
                        b: &b[w[0]..w[1]],
                        mask: mask.as_ref().map(|m| &m[w[0]..w[1]]),
                    })
                    .collect();
                let want: Vec<Contingency<$t>> = frames
                    .iter()
                    .map(|f| reference(f.a, f.b, f.mask, &ignore_a, &ignore_b))
                    .collect();
                ignore_a.sort_unstable();
                let mut sorted_b = ignore_b.clone();
                sorted_b.sort_unstable();
                for strategy in STRATEGIES {
                    let got = contingency_frames_with(
                        &frames, &ignore_a, &sorted_b, threads, strategy, &mut || false,
                    ).unwrap();
                    prop_assert_eq!(&got.tables, &want, "strategy {:?}", strategy);
                    if strategy != Strategy::Auto {
                        prop_assert!(got.strategies.iter().all(|&s| s == strategy));
                    }
                }
            }
        }
    };
}

kernel_proptest!(proptest_u8, u8);
kernel_proptest!(proptest_i8, i8);
kernel_proptest!(proptest_u16, u16);
kernel_proptest!(proptest_i16, i16);
kernel_proptest!(proptest_u32, u32);
kernel_proptest!(proptest_i32, i32);
kernel_proptest!(proptest_u64, u64);
kernel_proptest!(proptest_i64, i64);
