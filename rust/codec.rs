//! The compressed data of label files read to the end of their stream, and PNG scanlines
//! unfiltered.
//!
//! The png and tiff crates stop decompressing once they have the last pixel they need, so a
//! fault after it (a wrong Adler-32, a broken last deflate block, an invalid LZW code in a
//! tile's padding) goes unseen where Pillow and tifffile refuse the file. The functions here
//! read a stream to its end, the pixels into the caller's buffer and whatever follows them
//! through a small rolling window, so that checking costs no memory the frame does not
//! already take.

use std::fmt;

/// What is wrong with a compressed stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StreamError(pub String);

impl fmt::Display for StreamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// How far back a deflate match may reach.
const DEFLATE_WINDOW: usize = 32 * 1024;
/// The rolling buffer past the caller's: the window and room for output after it.
const ROLLING: usize = DEFLATE_WINDOW + 64 * 1024;

/// Inflate the zlib stream made of `pieces` (a PNG's IDAT chunk bodies, or one TIFF segment)
/// to its end, Adler-32 checked: its first `out.len()` bytes go to `out`, the rest are
/// inflated and dropped. Returns how many bytes `out` got (fewer than its length when the
/// stream is shorter). Bytes after the stream's end are ignored, as zlib and libpng ignore
/// them; a stream that stops before its end is an error.
pub fn inflate_to_end<'a>(
    pieces: impl IntoIterator<Item = &'a [u8]>,
    out: &mut [u8],
) -> Result<usize, StreamError> {
    let mut inflater = fdeflate::Decompressor::new();
    let mut filled = 0;
    let mut rolling: Vec<u8> = Vec::new();
    let mut position = 0;
    let mut pieces = pieces.into_iter().peekable();
    while let Some(piece) = pieces.next() {
        let last = pieces.peek().is_none();
        let mut input = piece;
        loop {
            let (used, wrote) = if filled < out.len() {
                let (used, wrote) = inflater
                    .read(input, out, filled, last)
                    .map_err(deflate_error)?;
                filled += wrote;
                (used, wrote)
            } else {
                if rolling.is_empty() {
                    // The window continues from the last bytes of `out`.
                    rolling = vec![0; ROLLING];
                    let keep = filled.min(DEFLATE_WINDOW);
                    rolling[..keep].copy_from_slice(&out[filled - keep..filled]);
                    position = keep;
                } else if position == rolling.len() {
                    rolling.copy_within(position - DEFLATE_WINDOW..position, 0);
                    position = DEFLATE_WINDOW;
                }
                let (used, wrote) = inflater
                    .read(input, &mut rolling, position, last)
                    .map_err(deflate_error)?;
                position += wrote;
                (used, wrote)
            };
            input = &input[used..];
            if inflater.is_done() {
                return Ok(filled);
            }
            if input.is_empty() {
                break;
            }
            // There is always room for output here (the window moves before it fills), so
            // an inflater that takes and gives nothing is stuck on bad data.
            if used == 0 && wrote == 0 {
                return Err(StreamError("corrupt deflate stream: no progress".into()));
            }
        }
    }
    Err(StreamError(
        "the compressed data end before their stream does (truncated data)".into(),
    ))
}

fn deflate_error(e: fdeflate::DecompressionError) -> StreamError {
    use fdeflate::DecompressionError as E;
    StreamError(match e {
        E::WrongChecksum => "incorrect data check: the Adler-32 checksum is wrong".into(),
        E::InsufficientInput => {
            "the compressed data end before their stream does (truncated data)".into()
        }
        other => format!("corrupt deflate stream: {other:?}"),
    })
}

/// Decode a TIFF LZW segment (codes of 9 to 12 bits, most significant bit first, the early
/// width change) to its end code, the output dropped: an invalid code anywhere before the end
/// code is an error. Data that end without an end code pass; the tiff crate has already
/// decided whether the pixels are all there.
pub fn check_lzw(segment: &[u8]) -> Result<(), StreamError> {
    // A TIFF LZW segment starts with the Clear code (256, nine bits); weezl decodes a stream
    // that does not, tifffile refuses it. Refusing is never wrong; reading it may be.
    if let [first, second, ..] = segment {
        let code = (u16::from(*first) << 1) | u16::from(*second >> 7);
        if code != 256 {
            return Err(StreamError(format!(
                "corrupt LZW data: the segment starts with code {code}, not the Clear code"
            )));
        }
    }
    let mut decoder = weezl::decode::Decoder::with_tiff_size_switch(weezl::BitOrder::Msb, 8);
    let mut sink = vec![0u8; 64 * 1024];
    let mut input = segment;
    loop {
        let result = decoder.decode_bytes(input, &mut sink);
        input = &input[result.consumed_in..];
        match result.status {
            Ok(weezl::LzwStatus::Done) | Ok(weezl::LzwStatus::NoProgress) => return Ok(()),
            Ok(weezl::LzwStatus::Ok) => {
                if input.is_empty() && result.consumed_out < sink.len() {
                    return Ok(());
                }
            }
            Err(e) => return Err(StreamError(format!("corrupt LZW data: {e}"))),
        }
    }
}

/// Walk a TIFF PackBits segment to its end: a run whose bytes go past the end of the segment
/// (a literal of n + 1 bytes, or a repeat without its byte) is an error, as tifffile says,
/// although the tiff crate stops at the last pixel it needs and never sees it. A header of 128
/// is a no-op.
pub fn check_packbits(segment: &[u8]) -> Result<(), StreamError> {
    let mut at = 0;
    while at < segment.len() {
        let header = segment[at];
        let needs = match header {
            0..=127 => header as usize + 1,
            128 => 0,
            129..=255 => 1,
        };
        if segment.len() - at - 1 < needs {
            return Err(StreamError(format!(
                "corrupt PackBits data: the run at byte {at} needs {needs} bytes, the segment \
                 has {} left",
                segment.len() - at - 1
            )));
        }
        at += 1 + needs;
    }
    Ok(())
}

/// Undo the PNG filter of `rows` rows: `filtered` holds each row's filter byte and `line`
/// bytes, `out` gets the `line` bytes of each row. `bpp` is the filters' bytes per pixel (at
/// least 1).
pub fn unfilter(
    filtered: &[u8],
    line: usize,
    bpp: usize,
    out: &mut [u8],
) -> Result<(), StreamError> {
    let rows = out.len() / line.max(1);
    debug_assert!(filtered.len() >= rows * (line + 1) && out.len() == rows * line);
    for y in 0..rows {
        let row = &filtered[y * (line + 1)..(y + 1) * (line + 1)];
        let (done, rest) = out.split_at_mut(y * line);
        let current = &mut rest[..line];
        let above = (y > 0).then(|| &done[(y - 1) * line..]);
        unfilter_row(row[0], &row[1..], above, bpp, current)
            .map_err(|f| StreamError(format!("unknown filter type {f} in row {y}")))?;
    }
    Ok(())
}

/// One row: `above` is the row before it (None for the first, all zeros by the standard).
fn unfilter_row(
    filter: u8,
    src: &[u8],
    above: Option<&[u8]>,
    bpp: usize,
    out: &mut [u8],
) -> Result<(), u8> {
    // Pixels of a fixed width unroll into independent byte lanes; any other width (PNG has
    // none: rows are whole pixels of 1, 2, 3, 4, 6 or 8 bytes) takes the byte loop.
    macro_rules! by_width {
        ($f:ident($($arg:expr),*)) => {
            match bpp {
                1 => $f::<1>($($arg),*),
                2 => $f::<2>($($arg),*),
                3 => $f::<3>($($arg),*),
                4 => $f::<4>($($arg),*),
                6 => $f::<6>($($arg),*),
                _ => $f::<8>($($arg),*),
            }
        };
    }
    if !(matches!(bpp, 1 | 2 | 3 | 4 | 6 | 8) && src.len() % bpp == 0) {
        return unfilter_bytes(filter, src, above, bpp.max(1), out);
    }
    let zeros;
    let up = match above {
        Some(up) => up,
        None if matches!(filter, 2..=4) => {
            zeros = vec![0u8; src.len()];
            &zeros[..]
        }
        None => &[],
    };
    match filter {
        0 => out.copy_from_slice(src),
        1 => by_width!(sub(src, out)),
        2 => {
            for ((o, &s), &u) in out.iter_mut().zip(src).zip(up) {
                *o = s.wrapping_add(u);
            }
        }
        3 => by_width!(average(src, up, out)),
        4 => by_width!(paeth_row(src, up, out)),
        other => return Err(other),
    }
    Ok(())
}

/// The byte-at-a-time filters, for any `bpp`.
fn unfilter_bytes(
    filter: u8,
    src: &[u8],
    above: Option<&[u8]>,
    bpp: usize,
    out: &mut [u8],
) -> Result<(), u8> {
    for i in 0..src.len() {
        let left = if i >= bpp { out[i - bpp] } else { 0 };
        let up = above.map_or(0, |a| a[i]);
        let corner = match above {
            Some(a) if i >= bpp => a[i - bpp],
            _ => 0,
        };
        let predicted = match filter {
            0 => 0,
            1 => left,
            2 => up,
            3 => ((u16::from(left) + u16::from(up)) / 2) as u8,
            4 => paeth(left, up, corner),
            other => return Err(other),
        };
        out[i] = src[i].wrapping_add(predicted);
    }
    Ok(())
}

// The three filters below go pixel by pixel with a fixed-size lane per byte of the pixel, by
// index rather than by zipped chunk iterators, which the optimizer did not always inline.

fn sub<const N: usize>(src: &[u8], out: &mut [u8]) {
    let mut left = [0u8; N];
    for i in (0..src.len() / N * N).step_by(N) {
        for k in 0..N {
            left[k] = src[i + k].wrapping_add(left[k]);
            out[i + k] = left[k];
        }
    }
}

fn average<const N: usize>(src: &[u8], up: &[u8], out: &mut [u8]) {
    let mut left = [0u8; N];
    for i in (0..src.len() / N * N).step_by(N) {
        for k in 0..N {
            let mean = ((u16::from(left[k]) + u16::from(up[i + k])) / 2) as u8;
            left[k] = src[i + k].wrapping_add(mean);
            out[i + k] = left[k];
        }
    }
}

fn paeth_row<const N: usize>(src: &[u8], up: &[u8], out: &mut [u8]) {
    let (mut left, mut corner) = ([0u8; N], [0u8; N]);
    let (up, out) = (&up[..src.len()], &mut out[..src.len()]);
    for i in (0..src.len() / N * N).step_by(N) {
        for k in 0..N {
            let above = up[i + k];
            left[k] = src[i + k].wrapping_add(paeth(left[k], above, corner[k]));
            corner[k] = above;
            out[i + k] = left[k];
        }
    }
}

/// The PNG Paeth predictor: of left `a`, above `b` and the corner `c`, the one nearest
/// a + b - c (ties to left, then above).
#[inline(always)]
fn paeth(a: u8, b: u8, c: u8) -> u8 {
    let (ia, ib, ic) = (i16::from(a), i16::from(b), i16::from(c));
    let (pa, pb, pc) = ((ib - ic).abs(), (ia - ic).abs(), (ia + ib - 2 * ic).abs());
    if pa <= pb && pa <= pc {
        a
    } else if pb <= pc {
        b
    } else {
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zlib(data: &[u8]) -> Vec<u8> {
        use std::io::Write;
        let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(6));
        e.write_all(data).unwrap();
        e.finish().unwrap()
    }

    fn pseudo_random(n: usize) -> Vec<u8> {
        let mut x = 12345u32;
        (0..n)
            .map(|_| {
                x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                (x >> 16) as u8 % 7
            })
            .collect()
    }

    #[test]
    fn packbits_runs_past_the_segment_end_are_refused() {
        // Whole runs (a literal, a repeat, a no-op) pass; as imagecodecs says, a literal or
        // a repeat cut by the end of the segment does not.
        for ok in [
            &b""[..],
            b"\x01\x05\x06",
            b"\xfe\x07",
            b"\x80",
            b"\x01\x05\x06\x80",
        ] {
            assert!(check_packbits(ok).is_ok(), "{ok:?}");
        }
        for bad in [
            &b"\x01\x05"[..],
            b"\xfe",
            b"\x02\x05\x06",
            b"\x01\x05\x06\xfe",
        ] {
            let e = check_packbits(bad).unwrap_err();
            assert!(e.0.contains("corrupt PackBits data"), "{bad:?}: {}", e.0);
        }
    }

    #[test]
    fn inflates_into_out_and_checks_the_rest_through_the_window() {
        let data = pseudo_random(300_000);
        let stream = zlib(&data);
        for take in [0, 1, 1000, 200_000, 300_000, 400_000] {
            let mut out = vec![0u8; take];
            let pieces = stream.chunks(777);
            let got = inflate_to_end(pieces, &mut out).unwrap();
            assert_eq!(got, take.min(data.len()));
            assert_eq!(&out[..got], &data[..got]);
        }
        let mut bad = stream.clone();
        *bad.last_mut().unwrap() ^= 1;
        let e = inflate_to_end([&bad[..]], &mut [0u8; 10]).unwrap_err();
        assert!(e.0.contains("Adler-32"), "{e}");
        let e = inflate_to_end([&stream[..stream.len() - 2]], &mut [0u8; 10]).unwrap_err();
        assert!(e.0.contains("truncated"), "{e}");
        let mut trailing = stream.clone();
        trailing.extend_from_slice(b"after the end");
        assert!(inflate_to_end([&trailing[..]], &mut []).is_ok());
    }

    #[test]
    fn lzw_is_checked_past_the_pixels() {
        let data = pseudo_random(50_000);
        let mut encoder = weezl::encode::Encoder::with_tiff_size_switch(weezl::BitOrder::Msb, 8);
        let stream = encoder.encode(&data).unwrap();
        assert!(check_lzw(&stream).is_ok());
        assert!(check_lzw(&stream[..stream.len() / 2]).is_ok()); // no end code: not decided here
        let mut bad = stream.clone();
        let k = bad.len() - 3;
        bad[k] = 0xFF; // high codes near the end, past every table entry
        bad[k + 1] = 0xFF;
        assert!(check_lzw(&bad).is_err());
        // The fuzz's finding: a segment that does not start with the Clear code (weezl would
        // decode it to one pixel of value 1; tifffile refuses it).
        assert!(
            stream.starts_with(&[0x80]),
            "weezl's streams start with Clear"
        );
        assert!(check_lzw(&[0x00, 0x80, 0x00, 0x20]).is_err());
    }

    /// `image` (rows of `line` bytes) filtered row by row with filter y % 5.
    fn filtered(image: &[u8], line: usize, bpp: usize) -> Vec<u8> {
        let rows = image.len() / line;
        let mut out = Vec::new();
        for y in 0..rows {
            let filter = (y % 5) as u8;
            out.push(filter);
            let at = |i: usize, dy: usize| {
                if y < dy {
                    0
                } else {
                    image[(y - dy) * line + i]
                }
            };
            for i in 0..line {
                let left = if i >= bpp { at(i - bpp, 0) } else { 0 };
                let up = at(i, 1);
                let corner = if i >= bpp { at(i - bpp, 1) } else { 0 };
                let predicted = match filter {
                    0 => 0,
                    1 => left,
                    2 => up,
                    3 => ((u16::from(left) + u16::from(up)) / 2) as u8,
                    _ => paeth(left, up, corner),
                };
                out.push(at(i, 0).wrapping_sub(predicted));
            }
        }
        out
    }

    #[test]
    fn every_filter_is_undone_at_every_pixel_width() {
        for (line, bpp) in [(12, 3), (16, 2), (9, 1), (24, 8), (24, 6), (16, 4), (10, 5)] {
            let rows = 11;
            let image = pseudo_random(line * rows);
            let mut data = filtered(&image, line, bpp);
            let mut out = vec![0u8; line * rows];
            unfilter(&data, line, bpp, &mut out).unwrap();
            assert_eq!(out, image, "line {line}, bpp {bpp}");
            data[line + 1] = 9;
            let e = unfilter(&data, line, bpp, &mut out).unwrap_err();
            assert!(e.0.contains("filter type 9 in row 1"), "{e}");
        }
    }

    #[test]
    fn paeth_is_the_standard_predictor() {
        for (a, b, c) in [(0u8, 0u8, 0u8), (10, 20, 15), (200, 3, 100), (5, 250, 128)] {
            let p = i16::from(a) + i16::from(b) - i16::from(c);
            let near = [a, b, c]
                .into_iter()
                .min_by_key(|&v| (p - i16::from(v)).abs())
                .unwrap();
            assert_eq!(paeth(a, b, c), near);
        }
    }
}
