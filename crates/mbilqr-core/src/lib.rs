//! # mbilqr-core
//!
//! The pure-Rust core of *mbilqr*, after Nikovski, Zhong & Yerazunis, "Memory-Based Global
//! Iterative Linear Quadratic Control" (CoDIT 2024):
//!
//! - [`dare`]: the discrete algebraic Riccati equation, by the structure-preserving doubling
//!   algorithm, with input checks and a verified stabilizing solution;
//! - [`boxqp`]: the projected-Newton box-constrained QP of Tassa, Mansard & Todorov (2014);
//! - [`backward`]: the control-limited backward pass over a whole trajectory;
//! - [`ilqr`]: control-limited iLQR (Li & Todorov 2004) over a batched [`dynamics::Dynamics`]
//!   trait, with the time-independent gains of the paper's section II-D;
//! - [`pendulum`]: the paper's torque-limited pendulum as analytic dynamics;
//! - [`double_pendulum`]: the RealAIGym acrobot and pendubot as analytic dynamics;
//! - [`kdtree`]: an exact static k-d tree (weighted Euclidean k-NN, ties to the lower index,
//!   optional single-use exclusion of spent points);
//! - [`memory`]: the memory of exemplars (state, control, TD and TI gains, provenance) with
//!   its metadata, of the paper's section II-C;
//! - [`controller`]: the A / C-TD / C-TI memory-based controllers, k-NN or kernel (LWL)
//!   averaging or the value-based choice among the k nearest, clipping and the single-use
//!   remedy;
//! - [`projection`]: the exact box law for `m >= 2`, the `Q_uu`-metric projection of a
//!   proposal onto the control box by the box-QP;
//! - [`value`]: the exemplars' value terms `V_i`, `V_x,i`, `V_xx,i` and the cost-to-go they
//!   predict;
//! - [`products`]: the choice between the hand-written dense kernels and `faer`'s, by
//!   dimension ([`Kernels`]);
//! - [`format`](mod@format): the versioned, checksummed memory file format and atomic saving.
//!
//! All matrices that cross the public API as slices are dense and **row-major**, the layout of
//! a C-contiguous NumPy array: a trajectory of `H` matrices of shape `r x c` is one slice of
//! `H * r * c` values.

// `!(x > 0.0)` is deliberate throughout: unlike `x <= 0.0`, it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod backward;
pub mod boxqp;
pub mod controller;
pub mod cost;
pub mod dare;
mod dense;
pub mod double_pendulum;
pub mod dynamics;
pub mod error;
pub mod format;
pub mod ilqr;
pub mod kdtree;
pub mod memory;
mod pages;
pub mod pendulum;
pub mod products;
pub mod projection;
pub mod value;

pub use backward::{BackwardPass, Gains, PassInputs, PassOptions, ValueDerivatives};
pub use boxqp::{BoxQp, BoxQpOptions, BoxQpStatus};
pub use controller::{Averaging, Controller, ControllerOptions, Kernel, Selection, Variant};
pub use cost::{QuadraticCost, StageDerivatives, TerminalValue};
pub use dare::{Dare, DareOptions, solve_dare, solve_dare_with};
pub use double_pendulum::{DoublePendulum, DoublePendulumParameters};
pub use dynamics::{AffinePolicy, Dynamics};
pub use error::{Error, Result};
pub use ilqr::{ForwardPass, Ilqr, IlqrOptions, Solution, SolveOptions};
pub use kdtree::{KdTree, Neighbor, Scratch, UsedMask};
pub use memory::{Exemplars, Memory, Metadata};
pub use pages::huge_copy_of;
pub use pendulum::Pendulum;
pub use products::{FAER_FROM_N, FAER_PASS_FROM_NM, Kernels};
pub use value::ValueTerms;
