//! segconsist's core: single-pass contingency tables of label images.
//!
//! The kernels (`table`, `finish`, `parallel`) hold no Python types and are tested with
//! `cargo test --no-default-features`; `py` is the one thin binding layer, built
//! only with the `python` feature (which maturin enables).

pub mod finish;
pub mod parallel;
pub mod table;

#[cfg(test)]
mod proptests;

#[cfg(feature = "python")]
mod py;
