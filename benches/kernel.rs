//! Kernel throughput without Python: `cargo bench --no-default-features --bench kernel`.
//! The inputs mimic the three cases of benches/bench_core.py (traffic frames, many
//! labels, huge ids); throughput is pixels of one image per second.

use std::hint::black_box;

use _core::parallel::{contingency_frames, FramePair};
use _core::table::contingency;
use criterion::{criterion_group, Criterion, Throughput};
use rand::{rngs::StdRng, Rng, SeedableRng};

/// ~12 ellipses on 0 in A; in B a big segment 1, ~30 diamonds, 10 % holes, a 16 px border of 0.
fn traffic(h: usize, w: usize, seed: u64) -> (Vec<u16>, Vec<u16>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut a = vec![0u16; h * w];
    let mut b = vec![1u16; h * w];
    for k in 0..12 {
        let (cy, cx) = (rng.gen_range(0..h) as f64, rng.gen_range(0..w) as f64);
        let (ry, rx) = (rng.gen_range(15.0..40.0), rng.gen_range(25.0..70.0));
        for y in 0..h {
            for x in 0..w {
                let (dy, dx) = ((y as f64 - cy) / ry, (x as f64 - cx) / rx);
                if dy * dy + dx * dx < 1.0 {
                    a[y * w + x] = k + 1;
                }
            }
        }
    }
    for k in 0..30 {
        let (cy, cx, r) = (
            rng.gen_range(0..h) as i64,
            rng.gen_range(0..w) as i64,
            rng.gen_range(15..60),
        );
        for y in 0..h {
            for x in 0..w {
                if (y as i64 - cy).abs() + (x as i64 - cx).abs() < r {
                    b[y * w + x] = k + 2;
                }
            }
        }
    }
    for by in 0..h / 8 {
        for bx in 0..w / 8 {
            if rng.gen::<f64>() < 0.1 {
                for y in by * 8..by * 8 + 8 {
                    b[y * w + bx * 8..y * w + bx * 8 + 8].fill(0);
                }
            }
        }
    }
    for y in 0..h {
        for x in 0..w {
            if y < 16 || y >= h - 16 || x < 16 || x >= w - 16 {
                b[y * w + x] = 0;
            }
        }
    }
    (a, b)
}

/// Labels of jittered grid cells: `cells` per axis, ids drawn by `id`.
fn cells<T: Copy>(
    shape: &[usize],
    cell: &[f64],
    offset: &[f64],
    id: &mut impl FnMut(usize) -> T,
) -> Vec<T> {
    let n: usize = shape.iter().product();
    let per_axis: Vec<usize> = shape
        .iter()
        .zip(cell)
        .map(|(&s, &c)| (s as f64 / c).ceil() as usize + 2)
        .collect();
    let ids: Vec<T> = (0..per_axis.iter().product()).map(id).collect();
    let mut out = Vec::with_capacity(n);
    let mut idx = vec![0usize; shape.len()];
    for _ in 0..n {
        let mut flat = 0;
        for d in 0..shape.len() {
            let c = ((idx[d] as f64 + offset[d]) / cell[d]) as usize;
            flat = flat * per_axis[d] + c;
        }
        out.push(ids[flat]);
        for d in (0..shape.len()).rev() {
            idx[d] += 1;
            if idx[d] < shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let (h, w) = (576, 768);
    let frames: Vec<(Vec<u16>, Vec<u16>)> = (0..8).map(|s| traffic(h, w, s)).collect();
    let mut g = c.benchmark_group("traffic_u16");
    g.throughput(Throughput::Elements((h * w * frames.len()) as u64));
    g.sample_size(20);
    g.bench_function("one_thread", |bench| {
        bench.iter(|| {
            for (a, b) in &frames {
                black_box(contingency(a, b, None, &[], &[]));
            }
        })
    });
    let pairs: Vec<_> = frames
        .iter()
        .map(|(a, b)| FramePair { a, b, mask: None })
        .collect();
    g.bench_function("two_threads", |bench| {
        bench.iter(|| black_box(contingency_frames(&pairs, &[], &[], 2, &mut || false).unwrap()))
    });
    g.bench_function("read_both", |bench| {
        bench.iter(|| {
            let mut s = 0u64;
            for (a, b) in &frames {
                s += a.iter().zip(b).map(|(&x, &y)| (x ^ y) as u64).sum::<u64>();
            }
            black_box(s)
        })
    });
    g.finish();

    let mut rng = StdRng::seed_from_u64(1);
    let a = cells(&[1024, 1024], &[18.7, 18.7], &[0.0, 0.0], &mut |_| {
        rng.gen::<u32>()
    });
    let b = cells(&[1024, 1024], &[18.7, 18.7], &[7.0, 11.0], &mut |_| {
        rng.gen::<u32>()
    });
    let mut g = c.benchmark_group("many_labels_u32");
    g.throughput(Throughput::Elements(a.len() as u64));
    g.sample_size(20);
    g.bench_function("one_thread", |bench| {
        bench.iter(|| black_box(contingency(&a, &b, None, &[], &[])))
    });
    g.finish();

    let shape = [128, 512, 512];
    let a = cells(&shape, &[8.5, 8.5, 8.5], &[0.0, 0.0, 0.0], &mut |_| {
        rng.gen::<u64>() >> 24
    });
    let b = cells(&shape, &[8.5, 8.5, 8.5], &[3.0, 5.0, 2.0], &mut |_| {
        rng.gen::<u64>() >> 24
    });
    let mut g = c.benchmark_group("huge_ids_u64");
    g.throughput(Throughput::Elements(a.len() as u64));
    g.sample_size(10);
    g.bench_function("one_thread", |bench| {
        bench.iter(|| black_box(contingency(&a, &b, None, &[], &[])))
    });
    g.finish();
}

/// `KERNEL_QUICK=1 cargo bench ...`: best of 15 per case, no statistics, for quick looks
/// on a busy machine (the minimum is the least disturbed run).
fn quick() {
    // This thread's CPU time, so that waiting for a busy CPU is not counted.
    let cpu = || -> f64 {
        let mut t = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: a valid clock id and a valid pointer.
        unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
        t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
    };
    let best = |f: &mut dyn FnMut()| {
        (0..15)
            .map(|_| {
                let t = cpu();
                f();
                cpu() - t
            })
            .fold(f64::INFINITY, f64::min)
    };
    let frames: Vec<(Vec<u16>, Vec<u16>)> = (0..8).map(|s| traffic(576, 768, s)).collect();
    let px = (576 * 768 * frames.len()) as f64;
    let t = best(&mut || {
        for (a, b) in &frames {
            black_box(contingency(a, b, None, &[], &[]));
        }
    });
    let runs: usize = frames
        .iter()
        .map(|(a, b)| {
            (1..a.len())
                .filter(|&i| a[i] != a[i - 1] || b[i] != b[i - 1])
                .count()
        })
        .sum();
    println!(
        "traffic_u16  {:8.1} Mpx/s  ({:.1} px per run)",
        px / t / 1e6,
        px / runs as f64
    );
    let mut rng = StdRng::seed_from_u64(1);
    let a = cells(&[1024, 1024], &[18.7, 18.7], &[0.0, 0.0], &mut |_| {
        rng.gen::<u32>()
    });
    let b = cells(&[1024, 1024], &[18.7, 18.7], &[7.0, 11.0], &mut |_| {
        rng.gen::<u32>()
    });
    let t = best(&mut || {
        black_box(contingency(&a, &b, None, &[], &[]));
    });
    let c = contingency(&a, &b, None, &[], &[]);
    println!(
        "many_u32     {:8.1} Mpx/s  ({} pairs)",
        a.len() as f64 / t / 1e6,
        c.counts.len()
    );
    let shape = [128, 512, 512];
    let a = cells(&shape, &[8.5, 8.5, 8.5], &[0.0, 0.0, 0.0], &mut |_| {
        rng.gen::<u64>() >> 24
    });
    let b = cells(&shape, &[8.5, 8.5, 8.5], &[3.0, 5.0, 2.0], &mut |_| {
        rng.gen::<u64>() >> 24
    });
    let t = best(&mut || {
        black_box(contingency(&a, &b, None, &[], &[]));
    });
    let c = contingency(&a, &b, None, &[], &[]);
    println!(
        "huge_u64     {:8.1} Mpx/s  ({} pairs)",
        a.len() as f64 / t / 1e6,
        c.counts.len()
    );
    let mut table = <u64 as _core::table::Label>::Table::default();
    let mut raw = Vec::new();
    let t = best(&mut || {
        _core::table::count_pairs(&a, &b, None, &mut table);
        raw.clear();
        _core::table::PairTable::drain_into(&mut table, &mut raw);
    });
    println!(
        "  counting only {:8.1} Mpx/s (the rest is sorting and marginals)",
        a.len() as f64 / t / 1e6
    );
}

fn main() {
    if std::env::var_os("KERNEL_QUICK").is_some() {
        quick();
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}

criterion_group!(benches, bench);
