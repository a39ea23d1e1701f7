//! Label frames from PNG and TIFF files, decoded in Rust and counted without a
//! round trip through Python.
//!
//! The readers give exactly the arrays the Python readers (`segconsist/io.py`,
//! Pillow and tifffile) give: grey samples as they are stored (1-, 2- and 4-bit
//! grey keep their values, 16-bit PNG becomes native-order u16), palette PNG as
//! palette indices, 8-bit grey saved as RGB/RGBA/grey+alpha as its one grey
//! channel, single-sample integer TIFF (8, 16, 32 bits, signed or not, any of
//! uncompressed, LZW, Deflate and PackBits, in strips or tiles) as its samples.
//! What they do not handle (float or colour TIFF, JPEG-compressed TIFF, ...) is
//! reported as [`Problem::Unsupported`] so that the caller can hand the file to
//! the Python readers; broken files and images that cannot hold labels are errors
//! whose message names the file and the frame, worded as the Python readers word
//! them. Nothing here panics on bad input: a decoder panic becomes an error too.
//!
//! The batch functions decode frames on the crate's one pool ([`map_jobs`]): [`read_stack`]
//! into one (T, H, W) array, [`count_files`] straight into the contingency tables of frame
//! pairs, each pair decoded and counted by one worker with no frame kept.

use std::fs::File;
use std::io::{BufReader, Cursor, Read, Seek};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use crate::codec;
use crate::parallel::{contingency_frames, map_jobs, FramePair};
use crate::table::{Contingency, Label};

/// Largest decoded image accepted, in bytes (a forged header cannot ask for more).
const MAX_BYTES: usize = 1 << 32;

/// The most pixels a frame may have unless the caller says otherwise: Pillow's decompression
/// bomb threshold (twice `Image.MAX_IMAGE_PIXELS`), so that both decoders refuse the same
/// forged headers before allocating anything.
pub const DEFAULT_MAX_PIXELS: usize = 178_956_970;

/// A frame of `width` x `height` pixels must be at most `max_pixels`; checked on the header,
/// before a buffer is allocated.
fn check_size(width: usize, height: usize, max_pixels: usize) -> Result<usize, Problem> {
    match width.checked_mul(height) {
        Some(n) if n <= max_pixels => Ok(n),
        _ => Err(Problem::TooLarge(format!(
            "the image is {width} x {height} pixels, more than max_pixels={max_pixels} (a \
             decompression bomb or a forged header; pass a larger max_pixels if it is real)"
        ))),
    }
}

/// `n` zeros, or an error (never an abort) when the memory cannot be had. Allocated zeroed
/// (calloc): a large buffer's fresh pages come zeroed from the kernel, with no pass of
/// memset over a frame stack that the decoders then write anyway.
fn try_zeros<T: Cast>(n: usize) -> Result<Vec<T>, Problem> {
    if n == 0 {
        return Ok(Vec::new());
    }
    let layout = std::alloc::Layout::array::<T>(n).map_err(|_| out_of_memory(usize::MAX))?;
    // SAFETY: the layout is of non-zero size (n > 0, T an integer); all-zero bytes are a
    // value of every integer type; the Vec takes the allocation with the layout it would
    // have made itself for a capacity of n.
    unsafe {
        let pointer = std::alloc::alloc_zeroed(layout) as *mut T;
        if pointer.is_null() {
            return Err(out_of_memory(layout.size()));
        }
        Ok(Vec::from_raw_parts(pointer, n, n))
    }
}

/// `v` resized to `n` values (new ones zero), failing cleanly when memory runs out.
fn try_resize<T: Clone + Default>(v: &mut Vec<T>, n: usize) -> Result<(), Problem> {
    v.try_reserve_exact(n.saturating_sub(v.len()))
        .map_err(|_| out_of_memory(n * std::mem::size_of::<T>()))?;
    v.resize(n, T::default());
    Ok(())
}

fn out_of_memory(bytes: usize) -> Problem {
    Problem::TooLarge(format!("cannot allocate {bytes} bytes for the frame"))
}

// ------------------------------------------------------------------------------------------
// Label dtypes and pixels

/// A label dtype: integer, `bits` wide, signed or not (numpy's u8 ... i64).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kind {
    pub signed: bool,
    pub bits: u8,
}

impl Kind {
    pub const U8: Kind = Kind::new(false, 8);
    pub const U16: Kind = Kind::new(false, 16);

    const fn new(signed: bool, bits: u8) -> Kind {
        Kind { signed, bits }
    }

    /// numpy's dtype code: "u8", "i16", ...
    pub fn code(self) -> String {
        format!("{}{}", if self.signed { 'i' } else { 'u' }, self.bits)
    }

    /// The smallest kind that holds every value of both, as numpy's `promote_types`
    /// (an unsigned type next to a signed one needs a signed type twice as wide).
    pub fn promote(self, other: Kind) -> Kind {
        match (self.signed, other.signed) {
            (false, false) | (true, true) => Kind::new(self.signed, self.bits.max(other.bits)),
            (false, true) => Kind::new(true, other.bits.max(2 * self.bits)),
            (true, false) => other.promote(self),
        }
    }
}

/// The pixels of one or more frames, in one of the label dtypes.
#[derive(Debug, Clone, PartialEq)]
pub enum Pixels {
    U8(Vec<u8>),
    I8(Vec<i8>),
    U16(Vec<u16>),
    I16(Vec<i16>),
    U32(Vec<u32>),
    I32(Vec<i32>),
    I64(Vec<i64>),
}

/// Run `$body` with `$v` bound to the vector inside a `Pixels`, whatever its type.
macro_rules! with_pixels {
    ($pixels:expr, $v:ident => $body:expr) => {
        match $pixels {
            Pixels::U8($v) => $body,
            Pixels::I8($v) => $body,
            Pixels::U16($v) => $body,
            Pixels::I16($v) => $body,
            Pixels::U32($v) => $body,
            Pixels::I32($v) => $body,
            Pixels::I64($v) => $body,
        }
    };
}

/// A label type pixels can be cast into; `as` is exact wherever [`Kind::promote`] allows it.
pub trait Cast: Label {
    const KIND: Kind;
    fn from_i64(v: i64) -> Option<Self>;
    fn vec(p: Pixels) -> Option<Vec<Self>>;
    fn slice(p: &Pixels) -> Option<&[Self]>;
    /// `p` made a vector of `n` values of this type, reusing its memory if it is one.
    fn buffer(p: &mut Pixels, n: usize) -> Result<&mut Vec<Self>, Problem>;
    fn cast_into(p: &Pixels, out: &mut [Self]);
}

macro_rules! cast_impl {
    ($($t:ty => $variant:ident, $signed:expr, $bits:expr);* $(;)?) => {$(
        impl Cast for $t {
            const KIND: Kind = Kind::new($signed, $bits);
            fn from_i64(v: i64) -> Option<Self> {
                <$t>::try_from(v).ok()
            }
            fn vec(p: Pixels) -> Option<Vec<Self>> {
                match p {
                    Pixels::$variant(v) => Some(v),
                    _ => None,
                }
            }
            fn slice(p: &Pixels) -> Option<&[Self]> {
                match p {
                    Pixels::$variant(v) => Some(v),
                    _ => None,
                }
            }
            fn buffer(p: &mut Pixels, n: usize) -> Result<&mut Vec<Self>, Problem> {
                if !matches!(p, Pixels::$variant(_)) {
                    *p = Pixels::$variant(Vec::new());
                }
                let Pixels::$variant(v) = p else { unreachable!("made above") };
                try_resize(v, n)?;
                Ok(v)
            }
            fn cast_into(p: &Pixels, out: &mut [Self]) {
                with_pixels!(p, v => {
                    for (o, &x) in out.iter_mut().zip(v.iter()) {
                        *o = x as $t;
                    }
                })
            }
        }
    )*};
}

cast_impl! {
    u8 => U8, false, 8;
    i8 => I8, true, 8;
    u16 => U16, false, 16;
    i16 => I16, true, 16;
    u32 => U32, false, 32;
    i32 => I32, true, 32;
    i64 => I64, true, 64;
}

impl Pixels {
    pub fn kind(&self) -> Kind {
        match self {
            Pixels::U8(_) => u8::KIND,
            Pixels::I8(_) => i8::KIND,
            Pixels::U16(_) => u16::KIND,
            Pixels::I16(_) => i16::KIND,
            Pixels::U32(_) => u32::KIND,
            Pixels::I32(_) => i32::KIND,
            Pixels::I64(_) => i64::KIND,
        }
    }

    pub fn len(&self) -> usize {
        with_pixels!(self, v => v.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `len` zeros of `kind`; None for a kind no decoder makes (such as u64), an error when
    /// the memory cannot be had.
    pub fn zeros(kind: Kind, len: usize) -> Option<Result<Pixels, Problem>> {
        let made = match (kind.signed, kind.bits) {
            (false, 8) => try_zeros(len).map(Pixels::U8),
            (true, 8) => try_zeros(len).map(Pixels::I8),
            (false, 16) => try_zeros(len).map(Pixels::U16),
            (true, 16) => try_zeros(len).map(Pixels::I16),
            (false, 32) => try_zeros(len).map(Pixels::U32),
            (true, 32) => try_zeros(len).map(Pixels::I32),
            (true, 64) => try_zeros(len).map(Pixels::I64),
            _ => return None,
        };
        Some(made)
    }

    /// These pixels as `T`, cast if they are of another kind.
    pub fn into_vec<T: Cast>(self) -> Vec<T> {
        if self.kind() == T::KIND {
            return T::vec(self).unwrap_or_default();
        }
        let mut out = vec![T::default(); self.len()];
        T::cast_into(&self, &mut out);
        out
    }
}

/// One decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub height: usize,
    pub width: usize,
    pub pixels: Pixels,
}

// ------------------------------------------------------------------------------------------
// Errors

/// What went wrong with one file, before it is named.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Problem {
    /// Not readable as a PNG or TIFF (truncated, bad checksum, bad data): the decoder's words.
    Corrupt {
        format: &'static str,
        detail: String,
    },
    /// Read, but it cannot hold labels (colour, 16-bit colour, several pages in a folder).
    Labels(String),
    /// Valid but outside what this decoder handles; the Python readers may read it.
    Unsupported(String),
    /// Larger than `max_pixels`, or more than the memory there is.
    TooLarge(String),
}

/// An error that names the file and the frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodeError {
    /// True when the Python readers should be tried instead.
    pub unsupported: bool,
    pub message: String,
}

impl std::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for DecodeError {}

impl Problem {
    /// The message for the frame `at` ("path (frame 12)"), worded as io.py words it. A page
    /// of a multi-page TIFF says "cannot read (...)" as io.py's TIFF stack source does.
    pub fn at(self, at: &str, page_of_stack: bool) -> DecodeError {
        let (unsupported, message) = match self {
            Problem::Corrupt { detail, .. } if page_of_stack => {
                (false, format!("{at}: cannot read ({detail})"))
            }
            Problem::Corrupt { format, detail } => (
                false,
                format!("{at}: cannot read the {format} file ({detail})"),
            ),
            Problem::Labels(m) | Problem::TooLarge(m) => (false, format!("{at}: {m}")),
            Problem::Unsupported(m) => (true, format!("{at}: {m}")),
        };
        DecodeError {
            unsupported,
            message,
        }
    }
}

fn png_problem(e: png::DecodingError) -> Problem {
    Problem::Corrupt {
        format: "PNG",
        detail: e.to_string(),
    }
}

fn tiff_problem(e: tiff::TiffError) -> Problem {
    match e {
        tiff::TiffError::UnsupportedError(u) => Problem::Unsupported(format!("TIFF {u}")),
        other => Problem::Corrupt {
            format: "TIFF",
            detail: other.to_string(),
        },
    }
}

/// Run a decoder, turning a panic inside it into an error.
fn guarded<T>(format: &'static str, f: impl FnOnce() -> Result<T, Problem>) -> Result<T, Problem> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|panic| {
        let what = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no message".into());
        Err(Problem::Corrupt {
            format,
            detail: format!("the decoder failed: {what}"),
        })
    })
}

// ------------------------------------------------------------------------------------------
// PNG

/// Decode a PNG held in memory (at most [`DEFAULT_MAX_PIXELS`] pixels).
pub fn decode_png(data: &[u8]) -> Result<Frame, Problem> {
    let mut pixels = Pixels::U8(Vec::new());
    let (height, width) = decode_png_into(data, &mut Vec::new(), &mut pixels, DEFAULT_MAX_PIXELS)?;
    Ok(Frame {
        height,
        width,
        pixels,
    })
}

/// Decode a PNG of at most `max_pixels` pixels into `out`, reusing its memory (and
/// `scratch`'s) when it can; returns the (height, width). 8-bit grey and palette images and
/// 16-bit grey are inflated straight into `out`, without a copy.
pub fn decode_png_into(
    data: &[u8],
    scratch: &mut Vec<u8>,
    out: &mut Pixels,
    max_pixels: usize,
) -> Result<(usize, usize), Problem> {
    guarded("PNG", || png_into(data, scratch, out, max_pixels))
}

fn png_into(
    data: &[u8],
    scratch: &mut Vec<u8>,
    out: &mut Pixels,
    max_pixels: usize,
) -> Result<(usize, usize), Problem> {
    use png::{BitDepth, ColorType};
    let mut decoder = png::Decoder::new_with_limits(
        Cursor::new(data),
        png::Limits {
            bytes: MAX_BYTES.min(isize::MAX as usize),
        },
    );
    // Raw samples: 16 bits big-endian, palette indices, low bit depths packed.
    decoder.set_transformations(png::Transformations::IDENTITY);
    decoder.set_ignore_text_chunk(true);
    decoder.set_ignore_iccp_chunk(true);
    // The zlib Adler-32 too, as Pillow checks it: a changed pixel byte is an error, not a label.
    decoder.ignore_checksums(false);
    check_chunk_types(data)?;
    let mut reader = decoder.read_info().map_err(png_problem)?;
    let (colour, depth) = reader.output_color_type();
    let (width, height) = reader.info().size();
    let (width, height) = (width as usize, height as usize);
    let n = check_size(width, height, max_pixels)?;
    check_png_frames(reader.info())?;
    if depth == BitDepth::Sixteen
        && matches!(
            colour,
            ColorType::GrayscaleAlpha | ColorType::Rgb | ColorType::Rgba
        )
    {
        // As io.py: 16-bit colour cannot be reduced to one label channel without losing labels.
        let kind = if colour == ColorType::GrayscaleAlpha {
            "grey with alpha"
        } else {
            "RGB"
        };
        return Err(Problem::Labels(format!(
            "16-bit {kind} where labels are expected; save labels as one grey channel"
        )));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| Problem::Corrupt {
            format: "PNG",
            detail: "the image is too large".into(),
        })?;
    if size > MAX_BYTES {
        return Err(Problem::Corrupt {
            format: "PNG",
            detail: format!("the image would take {size} bytes"),
        });
    }
    if !reader.info().interlaced {
        // The rest of the chunk stream (to IEND) must be there and intact, as Pillow requires;
        // the png crate checks the chunks (CRCs, order) without inflating them here.
        reader.finish().map_err(png_problem)?;
        png_rows(data, reader.info(), scratch, out, n)?;
        return Ok((height, width));
    }
    match (colour, depth) {
        (ColorType::Grayscale | ColorType::Indexed, BitDepth::Eight) => {
            let v = u8::buffer(out, n)?;
            reader.next_frame(v).map_err(png_problem)?;
        }
        (ColorType::Grayscale, BitDepth::Sixteen) => {
            let v = u16::buffer(out, n)?;
            reader.next_frame(as_bytes_mut(v)).map_err(png_problem)?;
            for x in v.iter_mut() {
                *x = u16::from_be(*x);
            }
        }
        _ => {
            // Zeroed, not only sized: the interlaced passes of 1-, 2- and 4-bit images are
            // merged into the buffer bit by bit, so a reused buffer's old bits would stay.
            scratch.clear();
            try_resize(scratch, size)?;
            let line = reader.next_frame(scratch).map_err(png_problem)?.line_size;
            let v = u8::buffer(out, n)?;
            grey_of_rows(reader.info(), &scratch[..], line, v)?;
        }
    }
    reader.finish().map_err(png_problem)?;
    // The png crate stops inflating at the last row; the rest of the stream, to its Adler-32,
    // is checked here, as Pillow checks it.
    codec::inflate_to_end(idat_pieces(data), &mut []).map_err(png_stream_problem)?;
    Ok((height, width))
}

/// A non-interlaced PNG's `n` pixels into `out`: the image data inflated to the end of their
/// stream (Adler-32 checked) into `scratch`, then unfiltered straight into `out` (8-bit grey
/// and palette, 16-bit grey) or through a buffer of the raw rows (colour, low bit depths).
fn png_rows(
    data: &[u8],
    info: &png::Info<'_>,
    scratch: &mut Vec<u8>,
    out: &mut Pixels,
    n: usize,
) -> Result<(), Problem> {
    use png::{BitDepth, ColorType};
    let line = info.raw_row_length() - 1;
    let rows = info.height as usize;
    let need = rows * (line + 1);
    // Not zeroed: every byte is inflated over, or the file is refused.
    if scratch.len() < need {
        try_resize(scratch, need)?;
    }
    let filtered = &mut scratch[..need];
    let got = codec::inflate_to_end(idat_pieces(data), filtered).map_err(png_stream_problem)?;
    if got < need {
        return Err(png_stream_problem(codec::StreamError(format!(
            "the image data are truncated ({got} of {need} bytes)"
        ))));
    }
    let filtered = &scratch[..need];
    let bpp = info.bytes_per_pixel();
    let unfilter = |into: &mut [u8]| codec::unfilter(filtered, line, bpp, into);
    match (info.color_type, info.bit_depth) {
        (ColorType::Grayscale | ColorType::Indexed, BitDepth::Eight) => {
            unfilter(u8::buffer(out, n)?).map_err(png_stream_problem)?;
        }
        (ColorType::Grayscale, BitDepth::Sixteen) => {
            let v = u16::buffer(out, n)?;
            unfilter(as_bytes_mut(v)).map_err(png_stream_problem)?;
            for x in v.iter_mut() {
                *x = u16::from_be(*x);
            }
        }
        _ => {
            let mut raw = try_zeros::<u8>(rows * line)?;
            unfilter(&mut raw).map_err(png_stream_problem)?;
            grey_of_rows(info, &raw, line, u8::buffer(out, n)?)?;
        }
    }
    Ok(())
}

/// One grey channel of 8 bits from raw rows of `line` bytes (grey with alpha, 8-bit RGB and
/// RGBA whose channels agree, 1-, 2- and 4-bit grey unpacked).
fn grey_of_rows(
    info: &png::Info<'_>,
    raw: &[u8],
    line: usize,
    v: &mut [u8],
) -> Result<(), Problem> {
    use png::ColorType;
    let n = v.len();
    match info.color_type {
        ColorType::GrayscaleAlpha => {
            for (o, px) in v.iter_mut().zip(raw.chunks_exact(2)) {
                *o = px[0];
            }
        }
        ColorType::Rgb | ColorType::Rgba => {
            let channels = if info.color_type == ColorType::Rgb {
                3
            } else {
                4
            };
            grey_from_colour(&raw[..channels * n], channels, v)?;
        }
        _ => unpack(raw, line, info.width as usize, info.bit_depth as u8, v),
    }
    Ok(())
}

/// Every chunk type must be four ASCII letters, as the PNG standard says: Pillow refuses a
/// file with a chunk named otherwise, where the png crate skips it as an unknown ancillary
/// chunk. (Pillow takes digits and `_` too; refusing those is stricter, never wrong.)
fn check_chunk_types(data: &[u8]) -> Result<(), Problem> {
    for chunk in png_chunks(data) {
        if !chunk.kind.iter().all(u8::is_ascii_alphabetic) {
            return Err(Problem::Corrupt {
                format: "PNG",
                detail: format!(
                    "a chunk at byte {} is named {:?}, not four letters",
                    chunk.at,
                    String::from_utf8_lossy(chunk.kind)
                ),
            });
        }
    }
    Ok(())
}

/// The bodies of a PNG's IDAT chunks, in order (the chunks were checked by the png crate).
fn idat_pieces(data: &[u8]) -> Vec<&[u8]> {
    png_chunks(data)
        .filter(|chunk| chunk.kind == b"IDAT")
        .filter_map(|chunk| chunk.body)
        .collect()
}

/// One chunk of a PNG file: where it starts, its type, and its body unless the file ends
/// inside it.
struct Chunk<'a> {
    at: usize,
    kind: &'a [u8],
    body: Option<&'a [u8]>,
}

/// The chunks of a PNG file after its signature, up to IEND or the last whole chunk header
/// (a chunk whose body the file cuts is the last one).
fn png_chunks(data: &[u8]) -> impl Iterator<Item = Chunk<'_>> {
    let mut at = Some(8usize);
    std::iter::from_fn(move || {
        let start = at?;
        let head = data.get(start..start + 8)?;
        let length = u32::from_be_bytes([head[0], head[1], head[2], head[3]]) as usize;
        let kind = &head[4..8];
        let body = data.get(start + 8..start.saturating_add(8).saturating_add(length));
        at = (kind != b"IEND").then(|| start.saturating_add(12).saturating_add(length));
        Some(Chunk {
            at: start,
            kind,
            body,
        })
    })
}

fn png_stream_problem(e: codec::StreamError) -> Problem {
    Problem::Corrupt {
        format: "PNG",
        detail: e.0,
    }
}

/// The bytes of a slice of integer labels (native order).
fn as_bytes_mut<T: Cast>(v: &mut [T]) -> &mut [u8] {
    let len = std::mem::size_of_val(v);
    // SAFETY: integer types have no padding and take any bit pattern; the length is the
    // slice's size in bytes and the lifetime is the slice's.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr() as *mut u8, len) }
}

/// An animated PNG of several frames is refused, as in a folder a file is one frame. The
/// count is Pillow's `n_frames`: the animation's frames, plus the default image when it is
/// not the animation's first frame.
fn check_png_frames(info: &png::Info<'_>) -> Result<(), Problem> {
    let Some(animation) = info.animation_control() else {
        return Ok(());
    };
    let frames = animation.num_frames as usize + usize::from(info.frame_control.is_none());
    if frames <= 1 {
        return Ok(());
    }
    Err(Problem::Labels(format!(
        "an animated PNG of {frames} frames; a folder holds one frame per file (save each \
         frame as its own PNG)"
    )))
}

/// Samples of `bits` (1, 2 or 4) bits, packed high bits first in rows of `line` bytes.
fn unpack(raw: &[u8], line: usize, width: usize, bits: u8, out: &mut [u8]) {
    let per_byte = 8 / bits as usize;
    let mask = (1u8 << bits) - 1;
    for (row, samples) in raw.chunks_exact(line).zip(out.chunks_exact_mut(width)) {
        for (x, o) in samples.iter_mut().enumerate() {
            let shift = 8 - bits as usize * (x % per_byte + 1);
            *o = (row[x / per_byte] >> shift) & mask;
        }
    }
}

/// The labels of 8-bit RGB(A) whose colour channels are equal everywhere; alpha is ignored.
fn grey_from_colour(raw: &[u8], channels: usize, out: &mut [u8]) -> Result<(), Problem> {
    let mut same = true;
    for (o, px) in out.iter_mut().zip(raw.chunks_exact(channels)) {
        same &= (px[0] == px[1]) & (px[0] == px[2]);
        *o = px[0];
    }
    if !same {
        return Err(Problem::Labels(
            "RGB where labels are expected (the colour channels differ); save labels as a \
             grey or palette image"
                .into(),
        ));
    }
    Ok(())
}

// ------------------------------------------------------------------------------------------
// TIFF

/// An open TIFF file; pages are decoded one at a time, in any order.
pub struct Tiff<R: Read + Seek> {
    decoder: tiff::decoder::Decoder<Bounded<R>>,
    max_pixels: usize,
}

/// A reader that ends each strip or tile at its byte count. The `tiff` crate reads an
/// uncompressed or Deflate segment from its offset on without a limit, so a byte count that
/// is too small would go unnoticed (the pixels read from whatever follows); tifffile refuses
/// such a file, and with this reader so does this decoder. Limits apply while `segments` is
/// set (during the image data only): a seek to a segment's offset starts it (the decoder
/// seeks to each segment, even to one that follows the last), a read stops at its end, any
/// other seek lifts the limit.
pub struct Bounded<R> {
    inner: R,
    position: u64,
    /// (offset, end) of every stored segment, sorted.
    segments: Vec<(u64, u64)>,
    end: Option<u64>,
}

impl<R> Bounded<R> {
    fn new(inner: R) -> Bounded<R> {
        Bounded {
            inner,
            position: 0,
            segments: Vec::new(),
            end: None,
        }
    }

    /// The length of the stream (the position is kept).
    fn length(&mut self) -> std::io::Result<u64>
    where
        R: Seek,
    {
        let end = self.inner.seek(std::io::SeekFrom::End(0))?;
        self.inner.seek(std::io::SeekFrom::Start(self.position))?;
        Ok(end)
    }

    fn set_segments(&mut self, segments: Vec<(u64, u64)>) {
        self.segments = segments;
        self.segments.sort_unstable();
        self.end = None;
    }
}

impl<R: Read> Read for Bounded<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let room = match self.end {
            Some(end) => usize::try_from(end.saturating_sub(self.position)).unwrap_or(usize::MAX),
            None => buf.len(),
        };
        let take = room.min(buf.len());
        let got = self.inner.read(&mut buf[..take])?;
        self.position += got as u64;
        Ok(got)
    }
}

impl<R: Seek> Seek for Bounded<R> {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        let position = self.inner.seek(to)?;
        // Of segments sharing an offset (writers may share identical data), the longest.
        let first = self
            .segments
            .partition_point(|&(start, _)| start < position);
        self.end = self.segments[first..]
            .iter()
            .take_while(|&&(start, _)| start == position)
            .map(|&(_, end)| end)
            .max();
        self.position = position;
        Ok(position)
    }
}

impl Tiff<BufReader<File>> {
    pub fn open(path: &Path, max_pixels: usize) -> Result<Self, Problem> {
        let file = File::open(path).map_err(|e| Problem::Corrupt {
            format: "TIFF",
            detail: e.to_string(),
        })?;
        Tiff::new(BufReader::new(file), max_pixels)
    }
}

impl<R: Read + Seek> Tiff<R> {
    /// A TIFF whose pages may have at most `max_pixels` pixels each.
    pub fn new(reader: R, max_pixels: usize) -> Result<Self, Problem> {
        let mut limits = tiff::decoder::Limits::default();
        limits.decoding_buffer_size = MAX_BYTES;
        let decoder = guarded("TIFF", || {
            tiff::decoder::Decoder::new(Bounded::new(reader))
                .map(|d| d.with_limits(limits))
                .map_err(tiff_problem)
        })?;
        Ok(Tiff {
            decoder,
            max_pixels,
        })
    }

    /// The number of pages (walks the chain of directories once; later seeks are cheap).
    pub fn pages(&mut self) -> Result<usize, Problem> {
        let d = &mut self.decoder;
        guarded("TIFF", || {
            let mut k = 0;
            loop {
                d.seek_to_image(k).map_err(tiff_problem)?;
                k += 1;
                if !d.more_images() {
                    return Ok(k);
                }
            }
        })
    }

    /// Decode page `page`.
    pub fn page(&mut self, page: usize) -> Result<Frame, Problem> {
        let (d, max_pixels) = (&mut self.decoder, self.max_pixels);
        guarded("TIFF", || {
            d.inner().set_segments(Vec::new()); // in case a panic left limits behind
            d.seek_to_image(page).map_err(tiff_problem)?;
            tiff_frame(d, max_pixels)
        })
    }
}

fn tiff_frame<R: Read + Seek>(
    d: &mut tiff::decoder::Decoder<Bounded<R>>,
    max_pixels: usize,
) -> Result<Frame, Problem> {
    use tiff::tags::Tag;
    let (width, height) = d.dimensions().map_err(tiff_problem)?;
    let (width, height) = (width as usize, height as usize);
    let n = check_size(width, height, max_pixels)?;
    // A tile is decoded whole, by tifffile too: a forged tile size is a bomb of its own.
    let (tile_w, tile_h) = d.chunk_dimensions();
    check_size(tile_w as usize, tile_h as usize, max_pixels)?;
    check_samples(d)?;
    let colour = d.colortype().map_err(tiff_problem)?;
    // Only one grey sample per pixel, black is zero: tifffile gives the samples as they are
    // stored then, and so does this decoder. Everything else goes to tifffile.
    let photometric: Option<u16> = d
        .find_tag_unsigned(Tag::PhotometricInterpretation)
        .map_err(tiff_problem)?;
    let tiff::ColorType::Gray(bits @ (8 | 16 | 32)) = colour else {
        return Err(unsupported_colour(colour, photometric));
    };
    if photometric != Some(1) {
        return Err(unsupported_colour(colour, photometric));
    }
    let format: Option<u16> = d
        .find_tag_unsigned(Tag::SampleFormat)
        .map_err(tiff_problem)?;
    let kind = match format.unwrap_or(1) {
        1 => Kind::new(false, bits),
        2 => Kind::new(true, bits),
        _ => {
            return Err(Problem::Unsupported(
                "TIFF of float or 64-bit samples".into(),
            ))
        }
    };
    let segments = Segments::read(d)?;
    let mut pixels = Pixels::zeros(kind, n)
        .ok_or_else(|| Problem::Unsupported(format!("TIFF of {} samples", kind.code())))??;
    d.inner().set_segments(segments.stored());
    let read = with_pixels!(&mut pixels, v => {
        let bytes = as_bytes_mut(v);
        if segments.sparse() {
            read_sparse(d, &segments, bytes, width, usize::from(bits / 8))
        } else {
            d.read_image_bytes(bytes).map_err(tiff_problem)
        }
    });
    let read = read.and_then(|()| check_streams(d, &segments));
    d.inner().set_segments(Vec::new());
    read?;
    Ok(Frame {
        height,
        width,
        pixels,
    })
}

/// The tiff crate stops decoding a segment at the last pixel it needs, where tifffile decodes
/// a tile whole and a Deflate segment to its checksum and refuses a fault after the pixels.
/// So every stored segment of an LZW, Deflate or PackBits page is read to the end of its
/// stream here (one more pass over its compressed bytes, the output dropped). The segments
/// must be set on the reader.
fn check_streams<R: Read + Seek>(
    d: &mut tiff::decoder::Decoder<Bounded<R>>,
    segments: &Segments,
) -> Result<(), Problem> {
    let compression: u16 = d
        .find_tag_unsigned(tiff::tags::Tag::Compression)
        .map_err(tiff_problem)?
        .unwrap_or(1);
    let check: fn(&[u8]) -> Result<(), codec::StreamError> = match compression {
        5 => codec::check_lzw,
        8 | 32946 => |segment| codec::inflate_to_end([segment], &mut []).map(|_| ()),
        32773 => codec::check_packbits,
        _ => return Ok(()),
    };
    let mut bytes = Vec::new();
    for (offset, end) in segments.stored() {
        let reader = d.inner();
        bytes.clear();
        reader
            .seek(std::io::SeekFrom::Start(offset))
            .and_then(|_| reader.take(end - offset).read_to_end(&mut bytes))
            .map_err(|e| corrupt_tiff(e.to_string()))?;
        check(&bytes).map_err(|e| corrupt_tiff(format!("the segment at byte {offset}: {e}")))?;
    }
    Ok(())
}

fn unsupported_colour(colour: tiff::ColorType, photometric: Option<u16>) -> Problem {
    Problem::Unsupported(format!(
        "TIFF of colour type {colour:?} (photometric {photometric:?})"
    ))
}

/// A grey TIFF of several samples per pixel (planes side by side or one after another) holds
/// several label images: refused, as io.py refuses it, rather than read as its first plane.
/// Grey with an alpha sample, and colour, are left to tifffile.
fn check_samples<R: Read + Seek>(d: &mut tiff::decoder::Decoder<R>) -> Result<(), Problem> {
    use tiff::tags::Tag;
    let samples: u16 = d
        .find_tag_unsigned(Tag::SamplesPerPixel)
        .map_err(tiff_problem)?
        .unwrap_or(1);
    let photometric: u16 = d
        .find_tag_unsigned(Tag::PhotometricInterpretation)
        .map_err(tiff_problem)?
        .unwrap_or(1);
    let colour = match photometric {
        0 | 1 => 1,
        2 => 3,
        _ => return Ok(()),
    };
    if samples <= colour {
        return Ok(());
    }
    let extra: Vec<u16> = d
        .find_tag_unsigned_vec(Tag::ExtraSamples)
        .map_err(tiff_problem)?
        .unwrap_or_default();
    // Extra samples marked as alpha (1, 2) are dropped by tifffile's path; any other is one
    // more label plane.
    if usize::from(samples - colour) == extra.len() && extra.iter().all(|&e| e == 1 || e == 2) {
        return Err(Problem::Unsupported("TIFF with alpha".into()));
    }
    // io.py words both messages the same.
    Err(Problem::Labels(if colour == 1 {
        format!(
            "has {samples} samples per pixel (label planes); a label image has one: save \
             each plane as its own frame"
        )
    } else {
        format!(
            "RGB with {} extra samples that are not alpha; save labels as one grey channel",
            samples - colour
        )
    }))
}

/// Where the strips or tiles of a page are, and how many bytes each holds.
struct Segments {
    offsets: Vec<u64>,
    counts: Vec<u64>,
}

impl Segments {
    /// The page's segments, checked: an uncompressed one must hold all its bytes (tifffile
    /// refuses a shorter one too, where the decoder would read past it).
    fn read<R: Read + Seek>(
        d: &mut tiff::decoder::Decoder<Bounded<R>>,
    ) -> Result<Segments, Problem> {
        use tiff::tags::Tag;
        let tiled = d.get_chunk_type() == tiff::decoder::ChunkType::Tile;
        let (offset_tag, count_tag) = if tiled {
            (Tag::TileOffsets, Tag::TileByteCounts)
        } else {
            (Tag::StripOffsets, Tag::StripByteCounts)
        };
        let mut vec = |tag| -> Result<Vec<u64>, Problem> {
            Ok(d.find_tag_unsigned_vec(tag)
                .map_err(tiff_problem)?
                .unwrap_or_default())
        };
        let segments = Segments {
            offsets: vec(offset_tag)?,
            counts: vec(count_tag)?,
        };
        if segments.offsets.len() != segments.counts.len() {
            return Err(corrupt_tiff(format!(
                "{} segment offsets but {} byte counts",
                segments.offsets.len(),
                segments.counts.len()
            )));
        }
        let length = d
            .inner()
            .length()
            .map_err(|e| corrupt_tiff(e.to_string()))?;
        for (k, &end) in segments.stored().iter().map(|(_, end)| end).enumerate() {
            if end > length {
                return Err(corrupt_tiff(format!(
                    "a segment ends at byte {end}, past the end of the file ({length} bytes; \
                     segment {k} of those stored)"
                )));
            }
        }
        let compression: u16 = d
            .find_tag_unsigned(Tag::Compression)
            .map_err(tiff_problem)?
            .unwrap_or(1);
        let bytes = u64::from(d.colortype().map_err(tiff_problem)?.bit_depth() / 8);
        if compression == 1 && segments.offsets.len() == 1 && segments.is_sparse(0) {
            // tifffile reads a lone uncompressed segment from its offset whatever its byte
            // count says (from byte 0, the header, when the offset is 0), GDAL as sparse
            // zeros: neither reading is safe to pick.
            return Err(corrupt_tiff(format!(
                "the one segment has offset {} and byte count {} (sparse zeros to GDAL, \
                 data to tifffile)",
                segments.offsets[0], segments.counts[0]
            )));
        }
        if compression == 1 {
            for (k, &count) in segments.counts.iter().enumerate() {
                // A tile is stored whole, padding included (as tifffile requires); a strip has
                // the rows of the image it holds.
                let (w, h) = match d.get_chunk_type() {
                    tiff::decoder::ChunkType::Tile => {
                        chunk_size(d, k)?;
                        d.chunk_dimensions()
                    }
                    tiff::decoder::ChunkType::Strip => chunk_size(d, k)?,
                };
                let want = u64::from(w) * u64::from(h) * bytes;
                if count < want && !segments.is_sparse(k) {
                    return Err(corrupt_tiff(format!(
                        "segment {k} holds {count} bytes where {want} are needed"
                    )));
                }
            }
        }
        Ok(segments)
    }

    /// A segment that is not stored (offset or byte count 0, GDAL's SPARSE_OK) is zeros.
    fn is_sparse(&self, k: usize) -> bool {
        self.offsets[k] == 0 || self.counts[k] == 0
    }

    fn sparse(&self) -> bool {
        (0..self.offsets.len()).any(|k| self.is_sparse(k))
    }

    /// (offset, end) of the segments that are stored.
    fn stored(&self) -> Vec<(u64, u64)> {
        let pairs = self.offsets.iter().zip(&self.counts);
        pairs
            .filter(|&(&offset, &count)| offset != 0 && count != 0)
            .map(|(&offset, &count)| (offset, offset.saturating_add(count)))
            .collect()
    }
}

fn corrupt_tiff(detail: String) -> Problem {
    Problem::Corrupt {
        format: "TIFF",
        detail,
    }
}

/// The (width, height) of the data in segment `k`, or an error for a segment the page does
/// not have.
fn chunk_size<R: Read + Seek>(
    d: &mut tiff::decoder::Decoder<R>,
    k: usize,
) -> Result<(u32, u32), Problem> {
    let k = u32::try_from(k).map_err(|_| corrupt_tiff(format!("segment {k} of too many")))?;
    let count = match d.get_chunk_type() {
        tiff::decoder::ChunkType::Tile => d.tile_count(),
        tiff::decoder::ChunkType::Strip => d.strip_count(),
    }
    .map_err(tiff_problem)?;
    if k >= count {
        return Err(corrupt_tiff(format!(
            "segment {k} of a page of {count} segments"
        )));
    }
    Ok(d.chunk_data_dimensions(k))
}

/// Decode the stored segments one by one into `out` (zeros already, which the sparse
/// segments stay), `width` pixels of `bytes` bytes a row.
fn read_sparse<R: Read + Seek>(
    d: &mut tiff::decoder::Decoder<R>,
    segments: &Segments,
    out: &mut [u8],
    width: usize,
    bytes: usize,
) -> Result<(), Problem> {
    let (tile_w, tile_h) = d.chunk_dimensions();
    let (tile_w, tile_h) = (tile_w as usize, tile_h as usize);
    let across = width.div_ceil(tile_w.max(1)).max(1);
    let mut chunk: Vec<u8> = Vec::new();
    let row = width * bytes;
    for k in 0..segments.offsets.len() {
        if segments.is_sparse(k) {
            continue;
        }
        let (w, h) = chunk_size(d, k)?;
        let (w, h) = (w as usize, h as usize);
        let index = u32::try_from(k).expect("checked by chunk_size");
        let layout = d.image_chunk_buffer_layout(index).map_err(tiff_problem)?;
        try_resize(&mut chunk, layout.len)?;
        d.read_chunk_bytes(index, &mut chunk)
            .map_err(tiff_problem)?;
        let stride = layout.row_stride.map_or(w * bytes, |s| s.get());
        let (x0, y0) = ((k % across) * tile_w, (k / across) * tile_h);
        for y in 0..h {
            let start = (y0 + y) * row + x0 * bytes;
            let Some(target) = out.get_mut(start..start + w * bytes) else {
                return Err(corrupt_tiff(format!("segment {k} lies outside the image")));
            };
            target.copy_from_slice(&chunk[y * stride..y * stride + w * bytes]);
        }
    }
    Ok(())
}

// ------------------------------------------------------------------------------------------
// Files

/// Where a frame comes from: a file (PNG or single-page TIFF) or a page of a TIFF stack.
#[derive(Debug, Clone)]
pub struct Item {
    pub path: PathBuf,
    /// `Some(k)`: page k of a multi-page TIFF; `None`: the file is one frame.
    pub page: Option<usize>,
    /// How messages name the frame, e.g. "frames/gt000470.png (frame 470)".
    pub at: String,
}

impl Item {
    pub fn file(path: impl Into<PathBuf>, at: impl Into<String>) -> Item {
        Item {
            path: path.into(),
            page: None,
            at: at.into(),
        }
    }
}

fn suffix(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

/// Decode one frame file of at most `max_pixels` pixels: a PNG, or a TIFF that must hold
/// exactly one page.
pub fn read_file(path: &Path, max_pixels: usize) -> Result<Frame, Problem> {
    let format = match suffix(path).as_str() {
        "png" => "PNG",
        "tif" | "tiff" => "TIFF",
        other => {
            return Err(Problem::Unsupported(format!(
                "no decoder for .{other} files"
            )))
        }
    };
    let data = std::fs::read(path).map_err(|e| Problem::Corrupt {
        format,
        detail: e.to_string(),
    })?;
    if format == "PNG" {
        let mut pixels = Pixels::U8(Vec::new());
        let (height, width) = decode_png_into(&data, &mut Vec::new(), &mut pixels, max_pixels)?;
        return Ok(Frame {
            height,
            width,
            pixels,
        });
    }
    let mut tiff = Tiff::new(Cursor::new(&data[..]), max_pixels)?;
    let pages = tiff.pages()?;
    if pages != 1 {
        return Err(Problem::Labels(format!(
            "has {pages} pages; a folder holds one frame per file (open a multi-page TIFF by \
             its file name)"
        )));
    }
    tiff.page(0)
}

/// Decodes items into reused buffers, keeping an open TIFF between pages of the same file.
struct Reader {
    open: Option<(PathBuf, Tiff<BufReader<File>>)>,
    file: Vec<u8>,
    scratch: Vec<u8>,
    max_pixels: usize,
}

impl Reader {
    fn new(max_pixels: usize) -> Reader {
        Reader {
            open: None,
            file: Vec::new(),
            scratch: Vec::new(),
            max_pixels,
        }
    }

    /// Decode `item` into `out`; returns its (height, width).
    fn read(&mut self, item: &Item, out: &mut Pixels) -> Result<(usize, usize), DecodeError> {
        let named = |p: Problem| p.at(&item.at, item.page.is_some());
        let Some(page) = item.page else {
            if suffix(&item.path) != "png" {
                let frame = read_file(&item.path, self.max_pixels).map_err(named)?;
                *out = frame.pixels;
                return Ok((frame.height, frame.width));
            }
            self.file.clear();
            File::open(&item.path)
                .and_then(|mut f| f.read_to_end(&mut self.file))
                .map_err(|e| {
                    named(Problem::Corrupt {
                        format: "PNG",
                        detail: e.to_string(),
                    })
                })?;
            return decode_png_into(&self.file, &mut self.scratch, out, self.max_pixels)
                .map_err(named);
        };
        if self
            .open
            .as_ref()
            .map(|(p, _)| p != &item.path)
            .unwrap_or(true)
        {
            let tiff = Tiff::open(&item.path, self.max_pixels).map_err(named)?;
            self.open = Some((item.path.clone(), tiff));
        }
        let (_, tiff) = self.open.as_mut().expect("opened above");
        let frame = tiff.page(page).map_err(named)?;
        *out = frame.pixels;
        Ok((frame.height, frame.width))
    }

    fn frame(&mut self, item: &Item) -> Result<Frame, DecodeError> {
        let mut pixels = Pixels::U8(Vec::new());
        let (height, width) = self.read(item, &mut pixels)?;
        Ok(Frame {
            height,
            width,
            pixels,
        })
    }
}

/// "(576, 768)", as Python prints a shape.
fn shape((height, width): (usize, usize)) -> String {
    format!("({height}, {width})")
}

impl Frame {
    fn dims(&self) -> (usize, usize) {
        (self.height, self.width)
    }
}

/// A frame must have the shape of the first frame of its source.
fn check_shape(
    dims: (usize, usize),
    item: &Item,
    first: (usize, usize),
    first_item: &Item,
) -> Result<(), DecodeError> {
    if dims == first {
        return Ok(());
    }
    Err(DecodeError {
        unsupported: false,
        message: format!(
            "{} has shape {} but {} has shape {}; all frames of one source must have one shape",
            item.at,
            shape(dims),
            first_item.at,
            shape(first)
        ),
    })
}

/// Run `work` over `0..n` on the crate's one pool, results in order: at most `threads`
/// workers, and no more than the `pixels` of the frames and the cores can use.
fn run_parallel<T: Send, S>(
    n: usize,
    pixels: usize,
    threads: usize,
    init: impl Fn() -> S + Sync,
    work: impl Fn(&mut S, usize) -> T + Sync,
) -> Result<Vec<T>, DecodeError> {
    map_jobs(n, pixels, threads, init, work).map_err(|e| DecodeError {
        unsupported: false,
        message: format!("cannot decode in parallel: {e}"),
    })
}

/// The first error in item order, or every value.
fn first_error<T>(results: Vec<Result<T, DecodeError>>) -> Result<Vec<T>, DecodeError> {
    results.into_iter().collect()
}

/// A (T, H, W) stack of decoded frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Stack {
    pub frames: usize,
    pub height: usize,
    pub width: usize,
    /// In the kind that holds every frame's dtype (numpy's `result_type` of them).
    pub pixels: Pixels,
}

/// Decode `items` (of at most `max_pixels` pixels each) into one stack on `threads` threads.
/// Every frame must have the first's shape; the first error in item order is returned.
pub fn read_stack(items: &[Item], threads: usize, max_pixels: usize) -> Result<Stack, DecodeError> {
    let Some(first_item) = items.first() else {
        return Ok(Stack {
            frames: 0,
            height: 0,
            width: 0,
            pixels: Pixels::U8(Vec::new()),
        });
    };
    let first = Reader::new(max_pixels).frame(first_item)?;
    let len = first.height * first.width;
    let total = items
        .len()
        .checked_mul(len)
        .ok_or_else(|| out_of_memory(usize::MAX).at(&first_item.at, first_item.page.is_some()))?;
    // Decode into the first frame's kind; a wider frame later on means one more pass.
    let mut kind = first.pixels.kind();
    loop {
        let mut out = Pixels::zeros(kind, total)
            .ok_or_else(|| DecodeError {
                unsupported: true,
                message: format!("{}: frames of more than one dtype", first_item.at),
            })?
            .map_err(|p| p.at(&first_item.at, first_item.page.is_some()))?;
        let wider: Vec<Option<Kind>> =
            with_pixels!(&mut out, v => fill(v, items, &first, threads, max_pixels)?);
        match wider.into_iter().flatten().reduce(Kind::promote) {
            Some(w) if w.promote(kind) != kind => kind = w.promote(kind),
            _ => {
                return Ok(Stack {
                    frames: items.len(),
                    height: first.height,
                    width: first.width,
                    pixels: out,
                })
            }
        }
    }
}

/// Decode every item into its slice of `out`; a frame whose kind does not fit `T` is left
/// out and its kind returned.
fn fill<T: Cast>(
    out: &mut [T],
    items: &[Item],
    first: &Frame,
    threads: usize,
    max_pixels: usize,
) -> Result<Vec<Option<Kind>>, DecodeError> {
    let len = first.height * first.width;
    let slots: Vec<std::sync::Mutex<&mut [T]>> = out
        .chunks_mut(len.max(1))
        .map(std::sync::Mutex::new)
        .collect();
    let init = || (Reader::new(max_pixels), Pixels::U8(Vec::new()));
    let area = items.len() * len;
    let results = run_parallel(items.len(), area, threads, init, |(reader, pixels), k| {
        let dims = reader.read(&items[k], pixels)?;
        check_shape(dims, &items[k], first.dims(), &items[0])?;
        let kind = pixels.kind();
        if kind.promote(T::KIND) != T::KIND {
            return Ok(Some(kind));
        }
        if len > 0 {
            let mut slot = slots[k].lock().unwrap_or_else(|e| e.into_inner());
            T::cast_into(pixels, &mut slot);
        }
        Ok(None)
    })?;
    first_error(results)
}

// ------------------------------------------------------------------------------------------
// Decode and count

/// The counting options of [`count_files`].
#[derive(Debug, Clone, Default)]
pub struct CountOptions<'a> {
    pub ignore_a: &'a [i64],
    pub ignore_b: &'a [i64],
    /// One mask for every frame (pixels where false are not counted).
    pub mask: Option<&'a [bool]>,
    pub threads: usize,
    /// The (height, width) every frame must have; without it, that of the first frame of A.
    pub shape: Option<(usize, usize)>,
    /// Pixels (flat indices into a frame) on the edge of the view: with them, each table's
    /// labels of A found at one of them are marked in [`Counted::touching`].
    pub edge: Option<&'a [usize]>,
    /// The most pixels a frame may have; None for [`DEFAULT_MAX_PIXELS`].
    pub max_pixels: Option<usize>,
}

/// The tables of a run of frame pairs, labels widened to i64, with the dtype of each side
/// (numpy's `result_type` of the frames' dtypes, which holds every label exactly).
#[derive(Debug, Clone, PartialEq)]
pub struct Counted {
    pub tables: Vec<Contingency<i64>>,
    pub kind_a: Kind,
    pub kind_b: Kind,
    /// With [`CountOptions::edge`], per table: for each of its labels of A, whether the
    /// label is at an edge pixel of the frame (else empty).
    pub touching: Vec<Vec<bool>>,
}

/// Decode frame pairs `(a[k], b[k])` and count each into its contingency table: each pair is
/// decoded and counted by one worker, and only tables are kept. All frames of A must have
/// `options.shape` (or A[0]'s shape) and B[k] the shape of A[k]; the first error in pair
/// order is returned.
pub fn count_files(
    a: &[Item],
    b: &[Item],
    options: &CountOptions<'_>,
) -> Result<Counted, DecodeError> {
    if a.len() != b.len() {
        return Err(DecodeError {
            unsupported: false,
            message: format!("{} frames of A but {} of B", a.len(), b.len()),
        });
    }
    let threads = options.threads.max(1);
    let max_pixels = options.max_pixels.unwrap_or(DEFAULT_MAX_PIXELS);
    let new_state = || PairState::new(max_pixels);
    let mut out = Vec::with_capacity(a.len());
    let mut touching = Vec::new();
    let (mut kind_a, mut kind_b) = (None::<Kind>, None::<Kind>);
    let mut first = None;
    if !a.is_empty() {
        // Pair 0 first: its A frame is the shape every other frame is checked against.
        let pair = count_one(&mut new_state(), a, b, 0, None, options)?;
        out.push(pair.table);
        touching.push(pair.touching);
        (kind_a, kind_b) = (Some(pair.kinds.0), Some(pair.kinds.1));
        first = Some(pair.dims);
    }
    let rest_n = a.len().saturating_sub(1);
    let pixels = first.map_or(0, |(h, w)| rest_n * h * w);
    let rest = run_parallel(rest_n, pixels, threads, new_state, |state, k| {
        count_one(state, a, b, k + 1, first, options)
    })?;
    for pair in first_error(rest)? {
        out.push(pair.table);
        touching.push(pair.touching);
        kind_a = kind_a.map(|k| k.promote(pair.kinds.0));
        kind_b = kind_b.map(|k| k.promote(pair.kinds.1));
    }
    if options.edge.is_none() {
        touching.clear();
    }
    Ok(Counted {
        tables: out,
        kind_a: kind_a.unwrap_or(Kind::U8),
        kind_b: kind_b.unwrap_or(Kind::U8),
        touching,
    })
}

/// What one worker keeps between pairs: a reader per side (so that pages of two TIFF stacks
/// do not reopen each other's file) and the two frames' buffers.
struct PairState {
    reader_a: Reader,
    reader_b: Reader,
    pixels_a: Pixels,
    pixels_b: Pixels,
}

impl PairState {
    fn new(max_pixels: usize) -> PairState {
        PairState {
            reader_a: Reader::new(max_pixels),
            reader_b: Reader::new(max_pixels),
            pixels_a: Pixels::U8(Vec::new()),
            pixels_b: Pixels::U8(Vec::new()),
        }
    }
}

/// One counted pair.
struct CountedPair {
    table: Contingency<i64>,
    /// Per label of A, whether it is at an edge pixel (empty without `options.edge`).
    touching: Vec<bool>,
    kinds: (Kind, Kind),
    dims: (usize, usize),
}

/// Decode pair `k` and count it; `first` is the shape of A's first frame, once known.
fn count_one(
    state: &mut PairState,
    a: &[Item],
    b: &[Item],
    k: usize,
    first: Option<(usize, usize)>,
    options: &CountOptions<'_>,
) -> Result<CountedPair, DecodeError> {
    let da = state.reader_a.read(&a[k], &mut state.pixels_a)?;
    match (options.shape, first) {
        (Some(want), _) if da != want => {
            return Err(DecodeError {
                unsupported: false,
                message: format!(
                    "{} has shape {}; expected {}",
                    a[k].at,
                    shape(da),
                    shape(want)
                ),
            })
        }
        (None, Some(f)) => check_shape(da, &a[k], f, &a[0])?,
        _ => {}
    }
    let db = state.reader_b.read(&b[k], &mut state.pixels_b)?;
    check_pair(da, db, &a[k], &b[k], options.mask)?;
    let (pa, pb) = (&state.pixels_a, &state.pixels_b);
    let table = count_pair(pa, pb, options).map_err(|p| p.at(&a[k].at, a[k].page.is_some()))?;
    let touching = match options.edge {
        Some(edge) => edge_labels(pa, edge, &table.labels_a).ok_or_else(|| DecodeError {
            unsupported: false,
            message: format!(
                "{}: an edge pixel lies outside the frame {}",
                a[k].at,
                shape(da)
            ),
        })?,
        None => Vec::new(),
    };
    Ok(CountedPair {
        table,
        touching,
        kinds: (pa.kind(), pb.kind()),
        dims: da,
    })
}

/// The frames of a pair must have one shape, and the mask that shape's pixels.
fn check_pair(
    da: (usize, usize),
    db: (usize, usize),
    item_a: &Item,
    item_b: &Item,
    mask: Option<&[bool]>,
) -> Result<(), DecodeError> {
    if da != db {
        return Err(DecodeError {
            unsupported: false,
            message: format!(
                "frames of different shapes: {} is {}, {} is {}",
                item_a.at,
                shape(da),
                item_b.at,
                shape(db)
            ),
        });
    }
    match mask {
        Some(m) if m.len() != da.0 * da.1 => Err(DecodeError {
            unsupported: false,
            message: format!(
                "{}: the mask has {} pixels, the frame {} x {} = {}",
                item_a.at,
                m.len(),
                da.0,
                da.1,
                da.0 * da.1
            ),
        }),
        _ => Ok(()),
    }
}

/// For each of `labels` (sorted), whether it is the label of A at one of the `edge` pixels;
/// None if an edge pixel lies outside the frame.
fn edge_labels(a: &Pixels, edge: &[usize], labels: &[i64]) -> Option<Vec<bool>> {
    fn mark<T: Copy + Into<i64>>(a: &[T], edge: &[usize], labels: &[i64]) -> Option<Vec<bool>> {
        let mut on_edge = vec![false; labels.len()];
        for &i in edge {
            if let Ok(k) = labels.binary_search(&(*a.get(i)?).into()) {
                on_edge[k] = true;
            }
        }
        Some(on_edge)
    }
    with_pixels!(a, v => mark(v, edge, labels))
}

/// The table of one pair, counted in the kind that holds both frames' labels.
fn count_pair(
    a: &Pixels,
    b: &Pixels,
    options: &CountOptions<'_>,
) -> Result<Contingency<i64>, Problem> {
    match a.kind().promote(b.kind()) {
        Kind {
            bits: 8,
            signed: false,
        } => count_as::<u8>(a, b, options),
        Kind {
            bits: 8,
            signed: true,
        } => count_as::<i8>(a, b, options),
        Kind {
            bits: 16,
            signed: false,
        } => count_as::<u16>(a, b, options),
        Kind {
            bits: 16,
            signed: true,
        } => count_as::<i16>(a, b, options),
        Kind {
            bits: 32,
            signed: false,
        } => count_as::<u32>(a, b, options),
        Kind {
            bits: 32,
            signed: true,
        } => count_as::<i32>(a, b, options),
        _ => count_as::<i64>(a, b, options),
    }
}

fn count_as<T: Cast + Into<i64>>(
    a: &Pixels,
    b: &Pixels,
    options: &CountOptions<'_>,
) -> Result<Contingency<i64>, Problem> {
    // Frames already of the counting type are counted where they are; others are cast.
    let cast = |p: &Pixels| -> Result<Option<Vec<T>>, Problem> {
        if T::slice(p).is_some() {
            return Ok(None);
        }
        let mut v = try_zeros(p.len())?;
        T::cast_into(p, &mut v);
        Ok(Some(v))
    };
    let (ca, cb) = (cast(a)?, cast(b)?);
    let a = ca.as_deref().or(T::slice(a)).unwrap_or_default();
    let b = cb.as_deref().or(T::slice(b)).unwrap_or_default();
    let ignore = |values: &[i64]| {
        let mut kept: Vec<T> = values.iter().filter_map(|&v| T::from_i64(v)).collect();
        kept.sort_unstable();
        kept
    };
    let frame = [FramePair {
        a,
        b,
        mask: options.mask,
    }];
    // One thread and never interrupted: the call cannot fail (the caller's pool gives the
    // parallelism, one pair per worker).
    let table = contingency_frames(
        &frame,
        &ignore(options.ignore_a),
        &ignore(options.ignore_b),
        1,
        &mut || false,
    )
    .ok()
    .and_then(|mut tables| tables.pop())
    .unwrap_or_default();
    Ok(widen(table))
}

fn widen<T: Copy + Into<i64>>(t: Contingency<T>) -> Contingency<i64> {
    let w = |v: Vec<T>| v.into_iter().map(Into::into).collect::<Vec<i64>>();
    Contingency {
        pairs_a: w(t.pairs_a),
        pairs_b: w(t.pairs_b),
        counts: t.counts,
        index_a: t.index_a,
        index_b: t.index_b,
        labels_a: w(t.labels_a),
        areas_a: t.areas_a,
        labels_b: w(t.labels_b),
        areas_b: t.areas_b,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::table::contingency;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn png_bytes(
        w: u32,
        h: u32,
        colour: png::ColorType,
        depth: png::BitDepth,
        data: &[u8],
    ) -> Vec<u8> {
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(colour);
        enc.set_depth(depth);
        if colour == png::ColorType::Indexed {
            enc.set_palette(
                (0..=255u8)
                    .flat_map(|i| [i, 255 - i, i / 2])
                    .collect::<Vec<_>>(),
            );
        }
        let mut writer = enc.write_header().unwrap();
        writer.write_image_data(data).unwrap();
        writer.finish().unwrap();
        out
    }

    fn tiff_bytes<C: tiff::encoder::colortype::ColorType>(
        w: u32,
        h: u32,
        pages: &[&[C::Inner]],
        compression: tiff::encoder::Compression,
    ) -> Vec<u8>
    where
        [C::Inner]: tiff::encoder::TiffValue,
    {
        let mut out = Cursor::new(Vec::new());
        let mut enc = tiff::encoder::TiffEncoder::new(&mut out)
            .unwrap()
            .with_compression(compression);
        for page in pages {
            enc.write_image::<C>(w, h, page).unwrap();
        }
        out.into_inner()
    }

    /// A file in the temporary folder, unique to this test run.
    fn file(name: &str, bytes: &[u8]) -> PathBuf {
        static N: AtomicUsize = AtomicUsize::new(0);
        let dir = std::env::temp_dir().join(format!("segconsist-decode-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{}-{name}", N.fetch_add(1, Ordering::Relaxed)));
        std::fs::write(&path, bytes).unwrap();
        path
    }

    fn labels16(w: usize, h: usize) -> Vec<u16> {
        (0..w * h).map(|i| ((i / 7) % 1000) as u16 * 61).collect()
    }

    #[test]
    fn png_grey_and_palette_give_their_samples() {
        use png::{BitDepth as B, ColorType as C};
        let (w, h) = (13usize, 5usize);
        let v16 = labels16(w, h);
        let be: Vec<u8> = v16.iter().flat_map(|v| v.to_be_bytes()).collect();
        let got = decode_png(&png_bytes(13, 5, C::Grayscale, B::Sixteen, &be)).unwrap();
        assert_eq!((got.height, got.width), (5, 13));
        assert_eq!(got.pixels, Pixels::U16(v16));
        let v8: Vec<u8> = (0..w * h).map(|i| (i * 37 % 256) as u8).collect();
        for colour in [C::Grayscale, C::Indexed] {
            let got = decode_png(&png_bytes(13, 5, colour, B::Eight, &v8)).unwrap();
            assert_eq!(got.pixels, Pixels::U8(v8.clone()));
        }
        // 1, 2 and 4 bits: rows padded to whole bytes, high bits first.
        for (depth, bits) in [(B::One, 1usize), (B::Two, 2), (B::Four, 4)] {
            let values: Vec<u8> = (0..w * h).map(|i| (i * 5 % (1 << bits)) as u8).collect();
            let line = (w * bits).div_ceil(8);
            let mut packed = vec![0u8; line * h];
            for (i, &v) in values.iter().enumerate() {
                let (y, x) = (i / w, i % w);
                packed[y * line + x * bits / 8] |= v << (8 - bits - (x * bits) % 8);
            }
            for colour in [C::Grayscale, C::Indexed] {
                let got = decode_png(&png_bytes(13, 5, colour, depth, &packed)).unwrap();
                assert_eq!(
                    got.pixels,
                    Pixels::U8(values.clone()),
                    "{colour:?} {bits} bits"
                );
            }
        }
    }

    #[test]
    fn png_colour_is_grey_or_refused() {
        use png::{BitDepth as B, ColorType as C};
        let grey: Vec<u8> = (0..12u8).collect();
        let rgb: Vec<u8> = grey.iter().flat_map(|&g| [g, g, g]).collect();
        let got = decode_png(&png_bytes(4, 3, C::Rgb, B::Eight, &rgb)).unwrap();
        assert_eq!(got.pixels, Pixels::U8(grey.clone()));
        let la: Vec<u8> = grey.iter().flat_map(|&g| [g, 7]).collect();
        let got = decode_png(&png_bytes(4, 3, C::GrayscaleAlpha, B::Eight, &la)).unwrap();
        assert_eq!(got.pixels, Pixels::U8(grey.clone()));
        let mut rgba: Vec<u8> = grey.iter().flat_map(|&g| [g, g, g, 255]).collect();
        rgba[5] ^= 1;
        match decode_png(&png_bytes(4, 3, C::Rgba, B::Eight, &rgba)) {
            Err(Problem::Labels(m)) => {
                assert!(m.starts_with("RGB where labels are expected"), "{m}")
            }
            other => panic!("{other:?}"),
        }
        let rgb16 = vec![0u8; 4 * 3 * 6];
        match decode_png(&png_bytes(4, 3, C::Rgb, B::Sixteen, &rgb16)) {
            Err(Problem::Labels(m)) => assert!(m.starts_with("16-bit RGB where"), "{m}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn broken_png_is_an_error_naming_the_frame() {
        use png::{BitDepth as B, ColorType as C};
        let good = png_bytes(40, 30, C::Grayscale, B::Eight, &[3u8; 1200]);
        for cut in [0, 7, 20, 40, good.len() - 20, good.len() - 13] {
            let err = decode_png(&good[..cut]).unwrap_err();
            assert!(
                matches!(err, Problem::Corrupt { .. }),
                "cut at {cut}: {err:?}"
            );
        }
        // Change the CRC of the IDAT chunk.
        let idat = good.windows(4).position(|w| w == b"IDAT").unwrap();
        let length = u32::from_be_bytes(good[idat - 4..idat].try_into().unwrap()) as usize;
        let mut bad = good.clone();
        bad[idat + 4 + length] ^= 0x55;
        let err = decode_png(&bad).unwrap_err().at("x.png (frame 3)", false);
        assert!(!err.unsupported);
        assert!(
            err.message
                .starts_with("x.png (frame 3): cannot read the PNG file ("),
            "{}",
            err.message
        );
        assert!(
            err.message.to_lowercase().contains("crc"),
            "{}",
            err.message
        );
        // Garbage is never a panic, whatever it is.
        let mut noise = good.clone();
        for (i, byte) in noise.iter_mut().enumerate().skip(33) {
            *byte = (i as u8).wrapping_mul(151);
        }
        assert!(decode_png(&noise).is_err());
    }

    #[test]
    fn tiff_integers_every_compression_and_pages() {
        use tiff::encoder::{colortype, Compression, DeflateLevel};
        let (w, h) = (37usize, 19usize);
        let v16 = labels16(w, h);
        let pages: Vec<Vec<u16>> = (0..3u16)
            .map(|k| v16.iter().map(|v| v + k).collect())
            .collect();
        let refs: Vec<&[u16]> = pages.iter().map(|p| &p[..]).collect();
        for (name, c) in [
            ("none", Compression::Uncompressed),
            ("lzw", Compression::Lzw),
            ("deflate", Compression::Deflate(DeflateLevel::Balanced)),
            ("packbits", Compression::Packbits),
        ] {
            let bytes = tiff_bytes::<colortype::Gray16>(37, 19, &refs, c);
            let mut t = Tiff::new(Cursor::new(&bytes[..]), DEFAULT_MAX_PIXELS).unwrap();
            assert_eq!(t.pages().unwrap(), 3);
            for k in [2, 0, 1] {
                assert_eq!(
                    t.page(k).unwrap().pixels,
                    Pixels::U16(pages[k].clone()),
                    "{name}"
                );
            }
            let path = file("stack.tif", &bytes);
            match read_file(&path, DEFAULT_MAX_PIXELS) {
                Err(Problem::Labels(m)) => assert!(m.starts_with("has 3 pages;"), "{m}"),
                other => panic!("{other:?}"),
            }
        }
        let i32s: Vec<i32> = (0..(w * h) as i32)
            .map(|i| i * 1_000_003 - 7_000_000)
            .collect();
        let bytes = tiff_bytes::<colortype::GrayI32>(37, 19, &[&i32s], Compression::Lzw);
        assert_eq!(
            read_file(&file("a.tif", &bytes), DEFAULT_MAX_PIXELS)
                .unwrap()
                .pixels,
            Pixels::I32(i32s)
        );
        let floats = vec![0.5f32; w * h];
        let bytes =
            tiff_bytes::<colortype::Gray32Float>(37, 19, &[&floats], Compression::Uncompressed);
        assert!(matches!(
            read_file(&file("f.tif", &bytes), DEFAULT_MAX_PIXELS),
            Err(Problem::Unsupported(_))
        ));
        let truncated = &tiff_bytes::<colortype::Gray16>(37, 19, &[&v16], Compression::Lzw)[..300];
        assert!(matches!(
            read_file(&file("t.tif", truncated), DEFAULT_MAX_PIXELS),
            Err(Problem::Corrupt { .. })
        ));
    }

    #[test]
    fn stacks_widen_and_check_shapes() {
        use png::{BitDepth as B, ColorType as C};
        let small: Vec<u8> = (0..12).collect();
        let v16: Vec<u16> = (0..12).map(|i| i * 300).collect();
        let be: Vec<u8> = v16.iter().flat_map(|v| v.to_be_bytes()).collect();
        let p8 = file("a.png", &png_bytes(4, 3, C::Grayscale, B::Eight, &small));
        let p16 = file("b.png", &png_bytes(4, 3, C::Grayscale, B::Sixteen, &be));
        let items = vec![
            Item::file(&p8, "a (frame 0)"),
            Item::file(&p16, "b (frame 1)"),
        ];
        for threads in [1, 2] {
            let s = read_stack(&items, threads, DEFAULT_MAX_PIXELS).unwrap();
            let want: Vec<u16> = small
                .iter()
                .map(|&v| v as u16)
                .chain(v16.iter().copied())
                .collect();
            assert_eq!((s.frames, s.height, s.width), (2, 3, 4));
            assert_eq!(s.pixels, Pixels::U16(want));
        }
        let wide = file("c.png", &png_bytes(3, 4, C::Grayscale, B::Eight, &small));
        let items = vec![
            Item::file(&p8, "a (frame 0)"),
            Item::file(&p8, "a (frame 1)"),
            Item::file(&wide, "c (frame 2)"),
        ];
        let err = read_stack(&items, 2, DEFAULT_MAX_PIXELS).unwrap_err();
        assert_eq!(
            err.message,
            "c (frame 2) has shape (4, 3) but a (frame 0) has shape (3, 4); all frames of one \
             source must have one shape"
        );
        let missing = vec![
            Item::file(&p8, "a (frame 0)"),
            Item::file("/nonexistent/x.png", "x (frame 1)"),
        ];
        let err = read_stack(&missing, 2, DEFAULT_MAX_PIXELS).unwrap_err();
        assert!(
            err.message
                .starts_with("x (frame 1): cannot read the PNG file ("),
            "{}",
            err.message
        );
    }

    #[test]
    fn decoded_and_counted_equals_counted() {
        use png::{BitDepth as B, ColorType as C};
        let (w, h) = (64usize, 48usize);
        let mut a_items = Vec::new();
        let mut b_items = Vec::new();
        let mut want = Vec::new();
        let mut want_edge: Vec<Vec<bool>> = Vec::new();
        let mask: Vec<bool> = (0..w * h).map(|i| i % 11 != 0).collect();
        // the first row and the top of the last column
        let edge: Vec<usize> = (0..w).chain((1..4).map(|r| r * w + w - 1)).collect();
        for k in 0..6usize {
            let a: Vec<u16> = (0..w * h)
                .map(|i| ((i / 9 + k) % 40) as u16 * 300)
                .collect();
            let b: Vec<u8> = (0..w * h).map(|i| ((i / 13 + 2 * k) % 30) as u8).collect();
            let be: Vec<u8> = a.iter().flat_map(|v| v.to_be_bytes()).collect();
            a_items.push(Item::file(
                file("a.png", &png_bytes(64, 48, C::Grayscale, B::Sixteen, &be)),
                format!("a{k}"),
            ));
            b_items.push(Item::file(
                file("b.png", &png_bytes(64, 48, C::Indexed, B::Eight, &b)),
                format!("b{k}"),
            ));
            let b16: Vec<u16> = b.iter().map(|&v| v as u16).collect();
            let t = widen(contingency(&a, &b16, Some(&mask), &[0, 300], &[5]));
            let at_edge: Vec<i64> = edge.iter().map(|&i| a[i] as i64).collect();
            want_edge.push(t.labels_a.iter().map(|l| at_edge.contains(l)).collect());
            want.push(t);
        }
        for threads in [1, 2, 3] {
            let options = CountOptions {
                ignore_a: &[0, 300, -4, 1 << 40],
                ignore_b: &[5],
                mask: Some(&mask),
                threads,
                ..Default::default()
            };
            let got = count_files(&a_items, &b_items, &options).unwrap();
            assert_eq!(got.tables, want, "threads={threads}");
            assert_eq!((got.kind_a, got.kind_b), (Kind::U16, Kind::U8));
            assert!(got.touching.is_empty());
            let options = CountOptions {
                edge: Some(&edge),
                shape: Some((h, w)),
                ..options
            };
            let got = count_files(&a_items, &b_items, &options).unwrap();
            assert_eq!(got.tables, want, "threads={threads}");
            assert_eq!(got.touching, want_edge, "threads={threads}");
            assert!(got.touching.iter().flatten().any(|&t| t));
            assert!(got.touching.iter().flatten().any(|&t| !t));
        }
        // Another expected shape, or an edge pixel outside the frame, is an error.
        let err = count_files(
            &a_items,
            &b_items,
            &CountOptions {
                shape: Some((w, h)),
                ..Default::default()
            },
        )
        .unwrap_err();
        assert_eq!(err.message, "a0 has shape (48, 64); expected (64, 48)");
        let err = count_files(
            &a_items,
            &b_items,
            &CountOptions {
                edge: Some(&[w * h]),
                ..Default::default()
            },
        )
        .unwrap_err();
        assert_eq!(
            err.message,
            "a0: an edge pixel lies outside the frame (48, 64)"
        );
        // A frame of A of another size is named, with the first frame of A.
        let odd = file(
            "odd.png",
            &png_bytes(48, 64, C::Grayscale, B::Eight, &vec![1u8; w * h]),
        );
        let mut bad_a = a_items.clone();
        bad_a[4] = Item::file(odd, "odd (frame 4)");
        let err = count_files(
            &bad_a,
            &b_items,
            &CountOptions {
                threads: 2,
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(
            err.message
                .starts_with("odd (frame 4) has shape (64, 48) but a0 has shape (48, 64)"),
            "{}",
            err.message
        );
        let err = count_files(
            &a_items,
            &bad_a,
            &CountOptions {
                threads: 2,
                ..Default::default()
            },
        )
        .unwrap_err();
        assert_eq!(
            err.message,
            "frames of different shapes: a4 is (48, 64), odd (frame 4) is (64, 48)"
        );
    }

    #[test]
    fn kinds_promote_as_numpy() {
        let k = |s: bool, b: u8| Kind::new(s, b);
        assert_eq!(k(false, 8).promote(k(true, 8)), k(true, 16));
        assert_eq!(k(false, 16).promote(k(true, 8)), k(true, 32));
        assert_eq!(k(true, 32).promote(k(false, 16)), k(true, 32));
        assert_eq!(k(false, 32).promote(k(true, 16)), k(true, 64));
        assert_eq!(k(false, 8).promote(k(false, 16)), k(false, 16));
        assert_eq!(k(true, 16).code(), "i16");
    }
}
