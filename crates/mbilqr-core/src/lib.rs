//! # mbilqr-core
//!
//! The pure-Rust core of *mbilqr*, after Nikovski, Zhong & Yerazunis, "Memory-Based Global
//! Iterative Linear Quadratic Control" (CoDIT 2024):
//!
//! - [`dare`]: the discrete algebraic Riccati equation, by the structure-preserving doubling
//!   algorithm, with input checks and a verified stabilizing solution;
//! - [`boxqp`]: the projected-Newton box-constrained QP of Tassa, Mansard & Todorov (2014);
//! - [`backward`]: the control-limited backward pass over a whole trajectory;
//! - [`ilqr`]: control-limited iLQR (Li & Todorov 2004) over a batched [`ilqr::Dynamics`]
//!   trait, with the time-independent gains of the paper's section II-D;
//! - [`pendulum`]: the paper's torque-limited pendulum as analytic dynamics.
//!
//! All matrices that cross the public API as slices are dense and **row-major**, the layout of
//! a C-contiguous NumPy array: a trajectory of `H` matrices of shape `r x c` is one slice of
//! `H * r * c` values.

// `!(x > 0.0)` is deliberate throughout: unlike `x <= 0.0`, it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod backward;
pub mod boxqp;
pub mod cost;
pub mod dare;
pub mod dynamics;
pub mod error;
pub mod ilqr;
pub mod pendulum;

pub use error::{Error, Result};
