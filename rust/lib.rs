//! segconsist's core: single-pass contingency tables of label images.
//!
//! The kernels (`table`, `finish`, `parallel`, `decode`, `boundary`) hold no Python types
//! and are tested with `cargo test --no-default-features`; `py`, `py_decode` and
//! `py_boundary` are the thin binding layers, built only with the `python` feature (which
//! maturin enables).

pub mod boundary;
pub mod decode;
pub mod finish;
pub mod parallel;
pub mod strategy;
pub mod table;

#[cfg(test)]
mod proptests;

#[cfg(feature = "python")]
mod py;
#[cfg(feature = "python")]
mod py_boundary;
#[cfg(feature = "python")]
mod py_decode;
