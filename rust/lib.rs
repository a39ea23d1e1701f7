//! segconsist's core: single-pass contingency tables of label images.
//!
//! The kernels (`table`, `finish`, `parallel`, `decode`, `boundary`) hold no Python types
//! and are tested with `cargo test --no-default-features`; `py/` holds the thin binding
//! layers, built only with the `python` feature (which maturin enables), and this file the
//! one Python module, `segconsist._core`, that registers them.

pub mod boundary;
pub mod codec;
pub mod decode;
pub mod finish;
pub mod parallel;
pub mod radix;
pub mod starts;
pub mod strategy;
pub mod table;

#[cfg(test)]
mod proptests;

#[cfg(feature = "python")]
mod py;

#[cfg(feature = "python")]
#[pyo3::pymodule]
fn _core(m: &pyo3::Bound<'_, pyo3::types::PyModule>) -> pyo3::PyResult<()> {
    use pyo3::types::PyModuleMethods;
    py::kernel::register(m)?;
    py::decode::register(m)?;
    py::boundary::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("MAX_THREADS", parallel::MAX_THREADS)?;
    Ok(())
}
