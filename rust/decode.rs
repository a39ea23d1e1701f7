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

use crate::parallel::{contingency_frames, map_jobs, FramePair};
use crate::table::{Contingency, Label};

/// Largest decoded image accepted, in bytes (a forged header cannot ask for more).
const MAX_BYTES: usize = 1 << 32;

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
    fn buffer(p: &mut Pixels, n: usize) -> &mut Vec<Self>;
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
            fn buffer(p: &mut Pixels, n: usize) -> &mut Vec<Self> {
                if !matches!(p, Pixels::$variant(_)) {
                    *p = Pixels::$variant(Vec::new());
                }
                let Pixels::$variant(v) = p else { unreachable!("made above") };
                v.resize(n, 0);
                v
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

    /// `len` zeros of `kind` (a kind no decoder makes, such as u64, is refused).
    pub fn zeros(kind: Kind, len: usize) -> Option<Pixels> {
        Some(match (kind.signed, kind.bits) {
            (false, 8) => Pixels::U8(vec![0; len]),
            (true, 8) => Pixels::I8(vec![0; len]),
            (false, 16) => Pixels::U16(vec![0; len]),
            (true, 16) => Pixels::I16(vec![0; len]),
            (false, 32) => Pixels::U32(vec![0; len]),
            (true, 32) => Pixels::I32(vec![0; len]),
            (true, 64) => Pixels::I64(vec![0; len]),
            _ => return None,
        })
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
            Problem::Labels(m) => (false, format!("{at}: {m}")),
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

/// Decode a PNG held in memory.
pub fn decode_png(data: &[u8]) -> Result<Frame, Problem> {
    let mut pixels = Pixels::U8(Vec::new());
    let (height, width) = decode_png_into(data, &mut Vec::new(), &mut pixels)?;
    Ok(Frame {
        height,
        width,
        pixels,
    })
}

/// Decode a PNG into `out`, reusing its memory (and `scratch`'s) when it can; returns the
/// (height, width). 8-bit grey and palette images and 16-bit grey are inflated straight into
/// `out`, without a copy.
pub fn decode_png_into(
    data: &[u8],
    scratch: &mut Vec<u8>,
    out: &mut Pixels,
) -> Result<(usize, usize), Problem> {
    guarded("PNG", || png_into(data, scratch, out))
}

fn png_into(
    data: &[u8],
    scratch: &mut Vec<u8>,
    out: &mut Pixels,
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
    let mut reader = decoder.read_info().map_err(png_problem)?;
    let (colour, depth) = reader.output_color_type();
    let (width, height) = reader.info().size();
    let (width, height) = (width as usize, height as usize);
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
    let n = width * height;
    match (colour, depth) {
        (ColorType::Grayscale | ColorType::Indexed, BitDepth::Eight) => {
            let v = u8::buffer(out, n);
            reader.next_frame(v).map_err(png_problem)?;
        }
        (ColorType::Grayscale, BitDepth::Sixteen) => {
            let v = u16::buffer(out, n);
            // SAFETY: the bytes of the u16 buffer, which has no padding and takes any bits.
            let bytes = unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr() as *mut u8, 2 * n) };
            reader.next_frame(bytes).map_err(png_problem)?;
            for x in v.iter_mut() {
                *x = u16::from_be(*x);
            }
        }
        _ => {
            // Zeroed, not only sized: the interlaced passes of 1-, 2- and 4-bit images are
            // merged into the buffer bit by bit, so a reused buffer's old bits would stay.
            scratch.clear();
            scratch.resize(size, 0);
            let line = reader.next_frame(scratch).map_err(png_problem)?.line_size;
            let raw = &scratch[..];
            let v = u8::buffer(out, n);
            match colour {
                ColorType::GrayscaleAlpha => {
                    for (o, px) in v.iter_mut().zip(raw.chunks_exact(2)) {
                        *o = px[0];
                    }
                }
                ColorType::Rgb | ColorType::Rgba => {
                    let channels = if colour == ColorType::Rgb { 3 } else { 4 };
                    grey_from_colour(&raw[..channels * n], channels, v)?;
                }
                _ => unpack(raw, line, width, depth as u8, v),
            }
        }
    }
    Ok((height, width))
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
    decoder: tiff::decoder::Decoder<R>,
}

impl Tiff<BufReader<File>> {
    pub fn open(path: &Path) -> Result<Self, Problem> {
        let file = File::open(path).map_err(|e| Problem::Corrupt {
            format: "TIFF",
            detail: e.to_string(),
        })?;
        Tiff::new(BufReader::new(file))
    }
}

impl<R: Read + Seek> Tiff<R> {
    pub fn new(reader: R) -> Result<Self, Problem> {
        let mut limits = tiff::decoder::Limits::default();
        limits.decoding_buffer_size = MAX_BYTES;
        let decoder = guarded("TIFF", || {
            tiff::decoder::Decoder::new(reader)
                .map(|d| d.with_limits(limits))
                .map_err(tiff_problem)
        })?;
        Ok(Tiff { decoder })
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
        let d = &mut self.decoder;
        guarded("TIFF", || {
            d.seek_to_image(page).map_err(tiff_problem)?;
            tiff_frame(d)
        })
    }
}

fn tiff_frame<R: Read + Seek>(d: &mut tiff::decoder::Decoder<R>) -> Result<Frame, Problem> {
    use tiff::decoder::DecodingResult as D;
    use tiff::tags::Tag;
    let (width, height) = d.dimensions().map_err(tiff_problem)?;
    let colour = d.colortype().map_err(tiff_problem)?;
    // Only one grey sample per pixel, black is zero: tifffile gives the samples as they are
    // stored then, and so does this decoder. Everything else goes to tifffile.
    let photometric: Option<u16> = d
        .find_tag_unsigned(Tag::PhotometricInterpretation)
        .map_err(tiff_problem)?;
    if !matches!(colour, tiff::ColorType::Gray(8 | 16 | 32)) || photometric != Some(1) {
        return Err(Problem::Unsupported(format!(
            "TIFF of colour type {colour:?} (photometric {photometric:?})"
        )));
    }
    let pixels = match d.read_image().map_err(tiff_problem)? {
        D::U8(v) => Pixels::U8(v),
        D::I8(v) => Pixels::I8(v),
        D::U16(v) => Pixels::U16(v),
        D::I16(v) => Pixels::I16(v),
        D::U32(v) => Pixels::U32(v),
        D::I32(v) => Pixels::I32(v),
        _ => {
            return Err(Problem::Unsupported(
                "TIFF of float or 64-bit samples".into(),
            ))
        }
    };
    let (width, height) = (width as usize, height as usize);
    if pixels.len() != width * height {
        return Err(Problem::Corrupt {
            format: "TIFF",
            detail: format!(
                "{} samples for an image of {width} x {height} pixels",
                pixels.len()
            ),
        });
    }
    Ok(Frame {
        height,
        width,
        pixels,
    })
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

/// Decode one frame file: a PNG, or a TIFF that must hold exactly one page.
pub fn read_file(path: &Path) -> Result<Frame, Problem> {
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
        return decode_png(&data);
    }
    let mut tiff = Tiff::new(Cursor::new(&data[..]))?;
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
#[derive(Default)]
struct Reader {
    open: Option<(PathBuf, Tiff<BufReader<File>>)>,
    file: Vec<u8>,
    scratch: Vec<u8>,
}

impl Reader {
    /// Decode `item` into `out`; returns its (height, width).
    fn read(&mut self, item: &Item, out: &mut Pixels) -> Result<(usize, usize), DecodeError> {
        let named = |p: Problem| p.at(&item.at, item.page.is_some());
        let Some(page) = item.page else {
            if suffix(&item.path) != "png" {
                let frame = read_file(&item.path).map_err(named)?;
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
            return decode_png_into(&self.file, &mut self.scratch, out).map_err(named);
        };
        if self
            .open
            .as_ref()
            .map(|(p, _)| p != &item.path)
            .unwrap_or(true)
        {
            let tiff = Tiff::open(&item.path).map_err(named)?;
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

/// Decode `items` into one stack on `threads` threads. Every frame must have the first's
/// shape; the first error in item order is returned.
pub fn read_stack(items: &[Item], threads: usize) -> Result<Stack, DecodeError> {
    let Some(first_item) = items.first() else {
        return Ok(Stack {
            frames: 0,
            height: 0,
            width: 0,
            pixels: Pixels::U8(Vec::new()),
        });
    };
    let first = Reader::default().frame(first_item)?;
    let len = first.height * first.width;
    // Decode into the first frame's kind; a wider frame later on means one more pass.
    let mut kind = first.pixels.kind();
    loop {
        let mut out = Pixels::zeros(kind, items.len() * len).ok_or_else(|| DecodeError {
            unsupported: true,
            message: format!("{}: frames of more than one dtype", first_item.at),
        })?;
        let wider: Vec<Option<Kind>> =
            with_pixels!(&mut out, v => fill(v, items, &first, threads)?);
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
) -> Result<Vec<Option<Kind>>, DecodeError> {
    let len = first.height * first.width;
    let slots: Vec<std::sync::Mutex<&mut [T]>> = out
        .chunks_mut(len.max(1))
        .map(std::sync::Mutex::new)
        .collect();
    let init = || (Reader::default(), Pixels::U8(Vec::new()));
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
    // A reader per side, so that pages of two TIFF stacks do not reopen each other's file.
    let new_state = || {
        (
            (Reader::default(), Reader::default()),
            Pixels::U8(Vec::new()),
            Pixels::U8(Vec::new()),
        )
    };
    let pair = |((reader_a, reader_b), pa, pb): &mut ((Reader, Reader), Pixels, Pixels),
                k: usize,
                first: Option<(usize, usize)>| {
        let da = reader_a.read(&a[k], pa)?;
        if let Some(want) = options.shape {
            if da != want {
                return Err(DecodeError {
                    unsupported: false,
                    message: format!(
                        "{} has shape {}; expected {}",
                        a[k].at,
                        shape(da),
                        shape(want)
                    ),
                });
            }
        } else if let Some(f) = first {
            check_shape(da, &a[k], f, &a[0])?;
        }
        let db = reader_b.read(&b[k], pb)?;
        if da != db {
            return Err(DecodeError {
                unsupported: false,
                message: format!(
                    "frames of different shapes: {} is {}, {} is {}",
                    a[k].at,
                    shape(da),
                    b[k].at,
                    shape(db)
                ),
            });
        }
        if let Some(m) = options.mask {
            if m.len() != da.0 * da.1 {
                return Err(DecodeError {
                    unsupported: false,
                    message: format!(
                        "{}: the mask has {} pixels, the frame {} x {} = {}",
                        a[k].at,
                        m.len(),
                        da.0,
                        da.1,
                        da.0 * da.1
                    ),
                });
            }
        }
        let kinds = (pa.kind(), pb.kind());
        let table = count_pair(pa, pb, options);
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
        Ok(((table, touching), kinds, da))
    };
    let mut out = Vec::with_capacity(a.len());
    let mut touching = Vec::new();
    let (mut kind_a, mut kind_b) = (None::<Kind>, None::<Kind>);
    let mut first = None;
    if !a.is_empty() {
        // Pair 0 first: its A frame is the shape every other frame is checked against.
        let ((table, on_edge), kinds, dims) = pair(&mut new_state(), 0, None)?;
        out.push(table);
        touching.push(on_edge);
        (kind_a, kind_b) = (Some(kinds.0), Some(kinds.1));
        first = Some(dims);
    }
    let rest_n = a.len().saturating_sub(1);
    let pixels = first.map_or(0, |(h, w)| rest_n * h * w);
    let rest = run_parallel(rest_n, pixels, threads, new_state, |r, k| {
        pair(r, k + 1, first).map(|(t, kinds, _)| (t, kinds))
    })?;
    for ((table, on_edge), (ka, kb)) in first_error(rest)? {
        out.push(table);
        touching.push(on_edge);
        kind_a = kind_a.map(|k| k.promote(ka));
        kind_b = kind_b.map(|k| k.promote(kb));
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
fn count_pair(a: &Pixels, b: &Pixels, options: &CountOptions<'_>) -> Contingency<i64> {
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
) -> Contingency<i64> {
    // Frames already of the counting type are counted where they are; others are cast.
    let cast = |p: &Pixels| {
        T::slice(p).is_none().then(|| {
            let mut v = vec![T::default(); p.len()];
            T::cast_into(p, &mut v);
            v
        })
    };
    let (ca, cb) = (cast(a), cast(b));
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
    widen(table)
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
            let mut t = Tiff::new(Cursor::new(&bytes[..])).unwrap();
            assert_eq!(t.pages().unwrap(), 3);
            for k in [2, 0, 1] {
                assert_eq!(
                    t.page(k).unwrap().pixels,
                    Pixels::U16(pages[k].clone()),
                    "{name}"
                );
            }
            let path = file("stack.tif", &bytes);
            match read_file(&path) {
                Err(Problem::Labels(m)) => assert!(m.starts_with("has 3 pages;"), "{m}"),
                other => panic!("{other:?}"),
            }
        }
        let i32s: Vec<i32> = (0..(w * h) as i32)
            .map(|i| i * 1_000_003 - 7_000_000)
            .collect();
        let bytes = tiff_bytes::<colortype::GrayI32>(37, 19, &[&i32s], Compression::Lzw);
        assert_eq!(
            read_file(&file("a.tif", &bytes)).unwrap().pixels,
            Pixels::I32(i32s)
        );
        let floats = vec![0.5f32; w * h];
        let bytes =
            tiff_bytes::<colortype::Gray32Float>(37, 19, &[&floats], Compression::Uncompressed);
        assert!(matches!(
            read_file(&file("f.tif", &bytes)),
            Err(Problem::Unsupported(_))
        ));
        let truncated = &tiff_bytes::<colortype::Gray16>(37, 19, &[&v16], Compression::Lzw)[..300];
        assert!(matches!(
            read_file(&file("t.tif", truncated)),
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
            let s = read_stack(&items, threads).unwrap();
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
        let err = read_stack(&items, 2).unwrap_err();
        assert_eq!(
            err.message,
            "c (frame 2) has shape (4, 3) but a (frame 0) has shape (3, 4); all frames of one \
             source must have one shape"
        );
        let missing = vec![
            Item::file(&p8, "a (frame 0)"),
            Item::file("/nonexistent/x.png", "x (frame 1)"),
        ];
        let err = read_stack(&missing, 2).unwrap_err();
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
