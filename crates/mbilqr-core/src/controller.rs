//! The memory-based controllers of the paper (sections II-C and II-D).
//!
//! For a state `x`, let `i_1, ..., i_k` be its `k` nearest exemplars under the memory's
//! metric, at weighted distances `d_1 <= ... <= d_k`. Each exemplar proposes
//!
//! - **A** (MBiLQR-A): `y_j = u_j`;
//! - **C-TD** (MBiLQR-C): `y_j = u_j + K_j (x - x_j)` with the time-dependent gain;
//! - **C-TI**: `y_j = u_j + K^TI_j (x - x_j)` with the time-independent gain;
//! - **C-TI-FF** (not in the paper): `y_j = u_j + k^TI_j + K^TI_j (x - x_j)`, the TI pass's
//!   whole law (stored as the TI control `u_j + k^TI_j`);
//!
//! and the control is `u = clip(Σ_j c_j y_j / Σ_j c_j, lower, upper)` with
//! [`Averaging::Mean`] `c_j = 1` (the paper's k-NN average) or [`Averaging::Gaussian`]
//! `c_j = exp(-(d_j² - d_1²) / (2 h²))`, the LWL kernel `C(d) = exp(-d² / 2h²)` restricted to
//! the `k` nearest (the shift by `d_1²` cancels in the ratio and keeps `c_1 = 1`).
//!
//! With [`Selection::Value`] the `k` nearest are candidates, not an average: the control is
//! the proposal of the one exemplar of lowest predicted cost-to-go (see [`crate::value`]),
//!
//! ```text
//! j* = argmin_j c_{i_j}(x),   c_i(x) = V_i + V_x,i'(x - x_i) + 1/2 (x - x_i)' V_xx,i (x - x_i),
//! u  = clip(y_{j*}, lower, upper),
//! ```
//!
//! ties broken by the lower exemplar index. [`Selection::Nearest`] is the average above.
//!
//! **The exact law for m >= 2.** The TI proposals are the unconstrained minimizers of the TI
//! pass's local model `1/2 du' Q_uu du + du' (Q_u + Q_ux dx)` (C-TI-FF; C-TI drops the
//! gradient `Q_u`, as the paper does), since the TI gains are that pass's unclamped ones;
//! clipping them to the box is the model's box minimizer only when `m = 1`. When the memory
//! stores the TI pass's control Hessians `Q^TI_uu,i` ([`Controller::is_exact`]), C-TI and
//! C-TI-FF for `m >= 2` replace the clip by the box-QP minimizer, the `Q_uu`-metric projection
//! of [`crate::projection`]:
//!
//! ```text
//! u = argmin_{lower <= u <= upper} 1/2 (u - ȳ)' Q̄ (u - ȳ),
//! ȳ = Σ_j c_j y_j / Σ_j c_j,   Q̄ = Σ_j c_j Q_uu,i_j / Σ_j c_j,
//! ```
//!
//! the averaged local model solved once (with one neighbour, its own model; `u = ȳ` when `ȳ`
//! lies in the box). C-TD keeps the clip: its gains are the TD box-QP pass's, with the rows of
//! the controls clamped at the nominal zeroed, so `u_i + K_i dx` minimizes the model with those
//! controls held at their bound, not the unconstrained model, and projecting it in `Q_uu`
//! would move the held controls off their bound; its exact law would need the TD pass's
//! unclamped law, which is not stored. Variant A proposes stored controls, which lie in the
//! box, and clips; so do `m = 1` (where the projection is the clip) and memories without the
//! Hessians (files of format version 3 and older).
//!
//! With `single_use`, the controller keeps the paper's remedy for switching ("each reference
//! point is chosen only a single time during a single control run"): the neighbours are the
//! `k` nearest *unused* exemplars, which are then marked used until [`Controller::reset`]
//! (with [`Selection::Value`], only the chosen one is marked);
//! once every exemplar is spent, the marks clear by themselves and a new pass begins.

use std::fmt;
use std::str::FromStr;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use rayon::prelude::*;

use crate::error::{Error, Result, ensure_finite, ensure_len, parse_name};
use crate::kdtree::{Neighbor, Scratch, UsedMask};
use crate::memory::Memory;
use crate::projection::{inside, project};
use crate::value::ValueTerms;

/// Which output the exemplars propose (see the module docs).
///
/// ```
/// use mbilqr_core::Variant;
/// assert_eq!("C-TI".parse::<Variant>().unwrap(), Variant::CTi);
/// assert_eq!(Variant::CTiFf.to_string(), "C-TI-FF");
/// assert!("B".parse::<Variant>().is_err());
/// assert_eq!(Variant::NAMES.len(), Variant::ALL.len());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// `y_j = u_j`.
    A,
    /// `y_j = u_j + K_j (x - x_j)`.
    CTd,
    /// `y_j = u_j + K^TI_j (x - x_j)`.
    CTi,
    /// `y_j = u_j + k^TI_j + K^TI_j (x - x_j)`: the TI backward pass's whole affine law, with
    /// its unclamped feed-forward; clipped, it is that pass's box-QP minimizer at `x` when
    /// m = 1 (not in the paper; see docs/reproduction.md).
    CTiFf,
}

impl Variant {
    /// Every variant, in the order of [`Variant::NAMES`].
    pub const ALL: [Variant; 4] = [Variant::A, Variant::CTd, Variant::CTi, Variant::CTiFf];

    /// The paper's names of the variants, as [`FromStr`] reads and [`fmt::Display`] writes them.
    pub const NAMES: [&'static str; 4] = ["A", "C-TD", "C-TI", "C-TI-FF"];

    /// The paper's name of the variant.
    pub const fn name(self) -> &'static str {
        match self {
            Variant::A => Self::NAMES[0],
            Variant::CTd => Self::NAMES[1],
            Variant::CTi => Self::NAMES[2],
            Variant::CTiFf => Self::NAMES[3],
        }
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Variant {
    type Err = Error;

    /// Parses one of [`Variant::NAMES`] ([`Error::InvalidArgument`] otherwise).
    fn from_str(name: &str) -> Result<Self> {
        parse_name("variant", name, &Self::ALL, Self::name)
    }
}

/// The kernel of an [`Averaging`], without its bandwidth: `c_j = 1` or the Gaussian.
///
/// ```
/// use mbilqr_core::{Averaging, Kernel};
/// let kernel: Kernel = "gaussian".parse().unwrap();
/// let averaging = Averaging::new(kernel, Some(0.5)).unwrap();
/// assert_eq!((averaging.kernel().to_string(), averaging.bandwidth()), ("gaussian".into(), Some(0.5)));
/// assert!(Averaging::new(Kernel::Mean, Some(0.5)).is_err(), "the mean takes no bandwidth");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// `c_j = 1`.
    Mean,
    /// `c_j = exp(-(d_j² - d_1²) / (2 h²))`.
    Gaussian,
}

impl Kernel {
    /// Every kernel, in the order of [`Kernel::NAMES`].
    pub const ALL: [Kernel; 2] = [Kernel::Mean, Kernel::Gaussian];

    /// The names of the kernels, as [`FromStr`] reads and [`fmt::Display`] writes them.
    pub const NAMES: [&'static str; 2] = ["mean", "gaussian"];

    /// The name of the kernel.
    pub const fn name(self) -> &'static str {
        match self {
            Kernel::Mean => Self::NAMES[0],
            Kernel::Gaussian => Self::NAMES[1],
        }
    }
}

impl fmt::Display for Kernel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Kernel {
    type Err = Error;

    /// Parses one of [`Kernel::NAMES`] ([`Error::InvalidArgument`] otherwise).
    fn from_str(name: &str) -> Result<Self> {
        parse_name("kernel", name, &Self::ALL, Self::name)
    }
}

/// How the control is made of the `k` nearest exemplars (see the module docs): their
/// average, or the one proposal of lowest predicted cost-to-go `c_i(x)`.
///
/// ```
/// use mbilqr_core::Selection;
/// assert_eq!("value".parse::<Selection>().unwrap(), Selection::Value);
/// assert_eq!(Selection::default().to_string(), "nearest");
/// assert!("best".parse::<Selection>().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Selection {
    /// `u = clip(Σ_j c_j y_j / Σ_j c_j)` over the `k` nearest, with the [`Averaging`] weights.
    #[default]
    Nearest,
    /// `u = clip(y_{j*})`, `j* = argmin_j c_{i_j}(x)` over the `k` nearest (lower index on ties).
    Value,
}

impl Selection {
    /// Every selection, in the order of [`Selection::NAMES`].
    pub const ALL: [Selection; 2] = [Selection::Nearest, Selection::Value];

    /// The names of the selections, as [`FromStr`] reads and [`fmt::Display`] writes them.
    pub const NAMES: [&'static str; 2] = ["nearest", "value"];

    /// The name of the selection: `"nearest"` or `"value"`.
    pub const fn name(self) -> &'static str {
        match self {
            Selection::Nearest => Self::NAMES[0],
            Selection::Value => Self::NAMES[1],
        }
    }
}

impl fmt::Display for Selection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Selection {
    type Err = Error;

    /// Parses one of [`Selection::NAMES`] ([`Error::InvalidArgument`] otherwise).
    fn from_str(name: &str) -> Result<Self> {
        parse_name("selection", name, &Self::ALL, Self::name)
    }
}

/// How the `k` proposals are averaged (see the module docs): `u = Σ c_j y_j / Σ c_j`.
///
/// ```
/// use mbilqr_core::{Averaging, Kernel};
/// assert_eq!(Averaging::new(Kernel::Mean, None).unwrap(), Averaging::Mean);
/// assert_eq!(Averaging::Gaussian { bandwidth: 2.0 }.bandwidth(), Some(2.0));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Averaging {
    /// `c_j = 1`.
    Mean,
    /// `c_j = exp(-(d_j² - d_1²) / (2 h²))` with bandwidth `h > 0`.
    Gaussian {
        /// The bandwidth `h`.
        bandwidth: f64,
    },
}

impl Averaging {
    /// The averaging of `kernel` with `bandwidth`: [`Averaging::Mean`] takes none,
    /// [`Averaging::Gaussian`] needs one (finite and `> 0`, checked by [`Controller::new`]).
    ///
    /// Errors: a bandwidth given to the mean or missing for the Gaussian
    /// ([`Error::InvalidArgument`]).
    pub fn new(kernel: Kernel, bandwidth: Option<f64>) -> Result<Self> {
        match (kernel, bandwidth) {
            (Kernel::Mean, None) => Ok(Averaging::Mean),
            (Kernel::Gaussian, Some(bandwidth)) => Ok(Averaging::Gaussian { bandwidth }),
            (Kernel::Mean, Some(_)) => Err(Error::InvalidArgument(
                "kernel=\"mean\" takes no bandwidth".into(),
            )),
            (Kernel::Gaussian, None) => Err(Error::InvalidArgument(
                "kernel=\"gaussian\" needs a bandwidth".into(),
            )),
        }
    }

    /// The kernel.
    pub fn kernel(self) -> Kernel {
        match self {
            Averaging::Mean => Kernel::Mean,
            Averaging::Gaussian { .. } => Kernel::Gaussian,
        }
    }

    /// The bandwidth `h` of the Gaussian; `None` for the mean.
    pub fn bandwidth(self) -> Option<f64> {
        match self {
            Averaging::Mean => None,
            Averaging::Gaussian { bandwidth } => Some(bandwidth),
        }
    }
}

/// The configuration of a [`Controller`].
///
/// ```
/// use mbilqr_core::{Averaging, ControllerOptions, Selection, Variant};
/// let o = ControllerOptions::default();
/// assert_eq!((o.variant, o.k, o.averaging, o.single_use), (Variant::CTi, 1, Averaging::Mean, false));
/// assert_eq!(o.selection, Selection::Nearest);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerOptions {
    /// The proposal of each exemplar.
    pub variant: Variant,
    /// The number of neighbours `k >= 1`.
    pub k: usize,
    /// The average over the neighbours ([`Averaging::Mean`] with [`Selection::Value`]).
    pub averaging: Averaging,
    /// The average of the neighbours, or the choice of one by its predicted cost-to-go.
    pub selection: Selection,
    /// Whether each exemplar may be used only once until [`Controller::reset`].
    pub single_use: bool,
}

impl Default for ControllerOptions {
    /// The paper's best variant: C-TI, `k = 1`, the nearest, reusable exemplars.
    fn default() -> Self {
        ControllerOptions {
            variant: Variant::CTi,
            k: 1,
            averaging: Averaging::Mean,
            selection: Selection::Nearest,
            single_use: false,
        }
    }
}

/// A memory-based controller `x -> u` (see the module docs). Cheap to share between
/// threads: the memory is behind an [`Arc`], the single-use state behind a [`Mutex`].
///
/// Two exemplars on a line, `x_1 = 0` with `u_1 = 0.1`, `K_1 = 1` and `x_2 = 1` with
/// `u_2 = 0.3`, `K_2 = 2`: C-TD at `x = 0.8` takes the nearest, `u = 0.3 + 2 (0.8 - 1) = -0.1`;
/// the mean of both is `(0.1 + 0.8 + (-0.1)) / 2 = 0.4`.
///
/// ```
/// use std::sync::Arc;
/// use mbilqr_core::{Controller, ControllerOptions, Exemplars, Memory, Metadata, Scratch, Variant};
/// let data = Exemplars::new(1, 1, vec![0.0, 1.0], vec![0.1, 0.3], vec![1.0, 2.0]);
/// let memory = Arc::new(Memory::new(data, Metadata::unbounded(1, 1).unwrap()).unwrap());
/// let options = ControllerOptions { variant: Variant::CTd, ..Default::default() };
/// let c = Controller::new(memory.clone(), options).unwrap();
/// let mut u = [0.0];
/// c.control(&[0.8], &mut u, &mut Scratch::default()).unwrap();
/// assert!((u[0] - -0.1).abs() < 1e-15);
/// let both = Controller::new(memory, ControllerOptions { k: 2, ..options }).unwrap();
/// both.control(&[0.8], &mut u, &mut Scratch::default()).unwrap();
/// assert!((u[0] - 0.4).abs() < 1e-15);
/// ```
#[derive(Debug)]
pub struct Controller {
    memory: Arc<Memory>,
    options: ControllerOptions,
    used: Option<Mutex<UsedMask>>,
}

/// Rows of a batch processed by one rayon task.
const BATCH_CHUNK: usize = 512;

impl Controller {
    /// A controller over `memory`.
    ///
    /// Errors: an empty memory ([`Error::EmptyMemory`]); `k == 0` or `k` larger than the
    /// memory's `N` exemplars, a bandwidth `h` for which `2 h²` is not a normal positive
    /// number (zero, subnormal, infinite or NaN, so that the weights `exp(-Δ / 2h²)` would be
    /// NaN), C-TI on a memory without TI gains, or [`Selection::Value`] with a Gaussian
    /// averaging or on a memory without value terms ([`Error::InvalidArgument`]).
    pub fn new(memory: Arc<Memory>, options: ControllerOptions) -> Result<Self> {
        if memory.is_empty() {
            return Err(Error::EmptyMemory);
        }
        memory.tree().check_k(options.k)?;
        if let Averaging::Gaussian { bandwidth } = options.averaging {
            check_bandwidth(bandwidth)?;
        }
        if options.variant == Variant::CTi && memory.exemplars().ti_gains.is_none() {
            return Err(Error::InvalidArgument(
                "variant C-TI needs a memory with time-independent gains".into(),
            ));
        }
        if options.variant == Variant::CTiFf && memory.exemplars().ti_controls.is_none() {
            return Err(Error::InvalidArgument(
                "variant C-TI-FF needs a memory with TI controls (u_i + k^TI_i)".into(),
            ));
        }
        check_selection(&memory, &options)?;
        let used = options
            .single_use
            .then(|| Mutex::new(UsedMask::new(memory.tree())));
        Ok(Controller {
            memory,
            options,
            used,
        })
    }

    /// The memory.
    pub fn memory(&self) -> &Arc<Memory> {
        &self.memory
    }

    /// The configuration.
    pub fn options(&self) -> &ControllerOptions {
        &self.options
    }

    /// Writes the control for state `x` (`n`) into `u` (`m`).
    ///
    /// Errors: a wrong length ([`Error::Shape`]), a non-finite state, a state whose distance
    /// to its nearest exemplar overflows, or a control that comes out non-finite (gains so
    /// large that `inf - inf` appears) ([`Error::NonFinite`]): a NaN is never clipped into a
    /// bound and returned as a control.
    pub fn control(&self, x: &[f64], u: &mut [f64], scratch: &mut Scratch) -> Result<()> {
        ensure_len("u", u, self.memory.control_dim())?;
        ensure_len("query", x, self.memory.state_dim())?;
        ensure_finite("query", x)?;
        self.serve(x, u, scratch)
    }

    /// [`Controller::control`] for a checked `x` (`n` finite values) and `u` (`m`): the
    /// default controller (`k = 1`, reusable exemplars, `n <= 8`) takes the neighbour
    /// straight from the tree, every other one goes through [`Controller::serve_general`].
    #[inline]
    fn serve(&self, x: &[f64], u: &mut [f64], scratch: &mut Scratch) -> Result<()> {
        if self.used.is_none()
            && self.options.k == 1
            && let Some(nb) = self.memory.tree().nearest_checked(x)
        {
            check_distance(nb.dist2)?;
            self.propose(x, nb.index as usize, 1.0, u, true);
            return self.finish(u, &[nb]);
        }
        self.serve_general(x, u, scratch)
    }

    /// Makes the averaged proposal `u` of the neighbours `found` (non-empty) a control within
    /// the bounds after checking that it is finite ([`Error::NonFinite`] otherwise, leaving
    /// `u` as it is: `clip(NaN)` would be a bound): the `Q̄`-metric projection of the exact
    /// law when the controller has one ([`Controller::is_exact`]) and `u` leaves the box, the
    /// clip otherwise.
    #[inline(always)]
    fn finish(&self, u: &mut [f64], found: &[Neighbor]) -> Result<()> {
        if !u.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite(
                "the control (the exemplars' gains or controls overflow at this state)".into(),
            ));
        }
        let meta = self.memory.metadata();
        match self.hessians() {
            Some(q) if !inside(u, &meta.lower, &meta.upper) => {
                let mm = u.len() * u.len();
                let d1 = found[0].dist2;
                let total = found.iter().map(|nb| self.weight(nb.dist2, d1)).sum();
                let blocks = found.iter().map(|nb| {
                    let i = nb.index as usize;
                    (self.weight(nb.dist2, d1), &q[i * mm..i * mm + mm])
                });
                project(blocks, total, &meta.lower, &meta.upper, u)
            }
            _ => {
                self.clip(u);
                Ok(())
            }
        }
    }

    /// The stored control Hessians of the exact law (`N x m x m`): `Q^TI_uu,i` for C-TI and
    /// C-TI-FF when the memory has them and `m >= 2`; `None` (the clip) for variants A and
    /// C-TD, `m = 1` or a memory without them.
    #[inline(always)]
    fn hessians(&self) -> Option<&[f64]> {
        let data = self.memory.exemplars();
        if data.control_dim < 2 {
            return None;
        }
        match self.options.variant {
            Variant::A | Variant::CTd => None,
            Variant::CTi | Variant::CTiFf => data.ti_quu.as_deref(),
        }
    }

    /// Whether the controller applies the exact box-QP law of the module docs (`m >= 2`,
    /// C-TI or C-TI-FF, and a memory with the TI pass's `Q_uu`), rather than the clip of the
    /// averaged proposal.
    pub fn is_exact(&self) -> bool {
        self.hessians().is_some()
    }

    /// The averaging weight `c_j` of a neighbour at squared distance `dist2` when the nearest
    /// is at `d1`: 1 for the mean, `exp(-(d_j² - d_1²) / 2h²)` for the Gaussian.
    #[inline(always)]
    fn weight(&self, dist2: f64, d1: f64) -> f64 {
        match self.options.averaging {
            Averaging::Mean => 1.0,
            Averaging::Gaussian { bandwidth } => {
                (-(dist2 - d1) / (2.0 * bandwidth * bandwidth)).exp()
            }
        }
    }

    /// The k-NN (or single-use) path of [`Controller::serve`].
    fn serve_general(&self, x: &[f64], u: &mut [f64], scratch: &mut Scratch) -> Result<()> {
        let tree = self.memory.tree();
        match &self.used {
            None => {
                let found = tree.knn(x, self.options.k, scratch)?;
                self.combine(x, self.chosen(x, found)?, u)?;
            }
            Some(mask) => {
                let mut mask = lock(mask);
                if tree
                    .knn_unused(x, self.options.k, &mask, scratch)?
                    .is_empty()
                {
                    // A run longer than the memory has spent every exemplar: a new pass over
                    // the memory begins, rather than leaving the system without a control.
                    mask.reset(tree);
                }
                let found = tree.knn_unused(x, self.options.k, &mask, scratch)?;
                let found = self.chosen(x, found)?;
                self.combine(x, found, u)?;
                for nb in found {
                    mask.mark(tree, nb.index)?;
                }
            }
        }
        Ok(())
    }

    /// Writes the controls for the states `xs` (`B x n`) into `us` (`B x m`), in parallel
    /// on the current rayon pool, row `b` exactly as [`Controller::control`] serves it (with
    /// `k = 1` the rows are searched in the tree's leaf order, see [`crate::kdtree`]); in
    /// single-use mode the rows are served in order, as `B` consecutive calls of
    /// [`Controller::control`].
    ///
    /// Every row is checked before any is served, so an error leaves `us` unspecified and
    /// the single-use marks untouched.
    pub fn batch(&self, xs: &[f64], us: &mut [f64]) -> Result<()> {
        let (n, m) = (self.memory.state_dim(), self.memory.control_dim());
        if !xs.len().is_multiple_of(n) || us.len() != xs.len() / n * m {
            return Err(Error::Shape(format!(
                "a batch of {} state values and {} control values does not fit n = {n}, m = {m}",
                xs.len(),
                us.len()
            )));
        }
        ensure_finite("states", xs)?;
        if self.used.is_some() {
            let mut scratch = Scratch::default();
            return xs
                .chunks_exact(n)
                .zip(us.chunks_exact_mut(m))
                .try_for_each(|(x, u)| self.control(x, u, &mut scratch));
        }
        if self.options.k == 1
            && !self.is_exact()
            && self.memory.tree().nearest_each(xs, m, us, |x, nb, u| {
                self.propose(x, nb.index as usize, 1.0, u, true);
                if check_distance(nb.dist2).is_err() || self.finish(u, &[nb]).is_err() {
                    u.fill(f64::NAN);
                }
            })
        {
            // A row that failed holds NaN: report it as `control` would.
            return match us.chunks_exact(m).position(|u| u[0].is_nan()) {
                Some(row) => self.control(
                    &xs[row * n..row * n + n],
                    &mut vec![0.0; m],
                    &mut Scratch::default(),
                ),
                None => Ok(()),
            };
        }
        xs.par_chunks(BATCH_CHUNK * n)
            .zip(us.par_chunks_mut(BATCH_CHUNK * m))
            .try_for_each_init(Scratch::default, |scratch, (xc, uc)| {
                xc.chunks_exact(n)
                    .zip(uc.chunks_exact_mut(m))
                    .try_for_each(|(x, u)| self.serve(x, u, scratch))
            })
    }

    /// A controller over the same memory with the same options and no spent exemplars: the
    /// fresh copy for a new control run.
    pub fn fresh(&self) -> Self {
        Controller {
            memory: self.memory.clone(),
            options: self.options,
            used: self
                .used
                .as_ref()
                .map(|_| Mutex::new(UsedMask::new(self.memory.tree()))),
        }
    }

    /// Whether the controls depend on the calls before (`single_use`), so that each control
    /// run needs a [`Controller::fresh`] copy or a [`Controller::reset`].
    pub fn is_stateful(&self) -> bool {
        self.used.is_some()
    }

    /// Forgets every single-use mark (a no-op without `single_use`).
    pub fn reset(&self) {
        if let Some(mask) = &self.used {
            lock(mask).reset(self.memory.tree());
        }
    }

    /// The original indices of the exemplars spent since the last reset, ascending.
    pub fn used(&self) -> Vec<u32> {
        let Some(mask) = &self.used else {
            return Vec::new();
        };
        let mask = lock(mask);
        let tree = self.memory.tree();
        (0..self.memory.len() as u32)
            .filter(|&i| mask.is_used(tree, i).unwrap_or(false))
            .collect()
    }

    /// Marks the exemplars `indices` as spent (restores a saved single-use state).
    ///
    /// Errors: an index `>= N`, or a controller without `single_use`
    /// ([`Error::InvalidArgument`]).
    pub fn mark_used(&self, indices: &[u32]) -> Result<()> {
        let Some(mask) = &self.used else {
            return Err(Error::InvalidArgument(
                "the controller is not single-use".into(),
            ));
        };
        let len = self.memory.len();
        if let Some(bad) = indices.iter().find(|&&i| i as usize >= len) {
            return Err(Error::InvalidArgument(format!(
                "index {bad} out of range for {len} exemplars"
            )));
        }
        let mut mask = lock(mask);
        indices
            .iter()
            .try_for_each(|&i| mask.mark(self.memory.tree(), i))
    }

    /// The neighbours among `found` (non-empty) whose proposals make the control: all of them
    /// ([`Selection::Nearest`]), or the one of lowest `c_i(x)` ([`Selection::Value`]).
    fn chosen<'f>(&self, x: &[f64], found: &'f [Neighbor]) -> Result<&'f [Neighbor]> {
        let data = self.memory.exemplars();
        match (self.options.selection, &data.values) {
            (Selection::Value, Some(terms)) => {
                let j = cheapest(&self.memory, terms, x, found)?;
                Ok(&found[j..=j])
            }
            // Selection::Nearest; a Selection::Value controller always has its terms
            // (checked by `check_selection` in `Controller::new`).
            _ => Ok(found),
        }
    }

    /// `u = clip(Σ c_j y_j / Σ c_j)` over the neighbours `found` (non-empty), after checking
    /// that it is finite ([`Controller::finish`]).
    fn combine(&self, x: &[f64], found: &[Neighbor], u: &mut [f64]) -> Result<()> {
        if let [only] = found {
            self.propose(x, only.index as usize, 1.0, u, true);
        } else {
            u.fill(0.0);
            let d1 = found[0].dist2;
            let mut total = 0.0;
            for nb in found {
                let c = self.weight(nb.dist2, d1);
                total += c;
                self.propose(x, nb.index as usize, c, u, false);
            }
            u.iter_mut().for_each(|v| *v /= total);
        }
        self.finish(u, found)
    }

    /// `u <- min(max(u, lower), upper)`.
    #[inline(always)]
    fn clip(&self, u: &mut [f64]) {
        let meta = self.memory.metadata();
        for ((v, lo), hi) in u.iter_mut().zip(&meta.lower).zip(&meta.upper) {
            *v = v.max(*lo).min(*hi);
        }
    }

    /// `u <- c y_i` (`overwrite`) or `u <- u + c y_i` for exemplar `i`.
    #[inline(always)]
    fn propose(&self, x: &[f64], i: usize, c: f64, u: &mut [f64], overwrite: bool) {
        let data = self.memory.exemplars();
        let (n, m) = (data.state_dim, data.control_dim);
        let (controls, gains) = match self.options.variant {
            Variant::A => (&data.controls, None),
            Variant::CTd => (&data.controls, Some(&data.gains)),
            Variant::CTi => (&data.controls, data.ti_gains.as_ref()),
            Variant::CTiFf => (
                data.ti_controls.as_ref().unwrap_or(&data.controls),
                data.ti_gains.as_ref(),
            ),
        };
        let ui = &controls[i * m..i * m + m];
        let Some(g) = gains else {
            for (v, y) in u.iter_mut().zip(ui) {
                *v = if overwrite { c * y } else { *v + c * y };
            }
            return;
        };
        self.memory.with_state(i, |xi| {
            for (r, v) in u.iter_mut().enumerate() {
                let row = &g[(i * m + r) * n..(i * m + r) * n + n];
                let y = ui[r]
                    + row
                        .iter()
                        .zip(x.iter().zip(xi))
                        .map(|(k, (a, b))| k * (a - b))
                        .sum::<f64>();
                *v = if overwrite { c * y } else { *v + c * y };
            }
        });
    }
}

/// The position in `found` (non-empty) of the neighbour of lowest predicted cost-to-go
/// `c_i(x) = V_i + V_x,i'(x - x_i) + 1/2 (x - x_i)' V_xx,i (x - x_i)`, the lower exemplar
/// index on ties.
///
/// Errors: a `c_i(x)` that is NaN (the terms overflow at this state) ([`Error::NonFinite`]).
#[inline]
fn cheapest(memory: &Memory, terms: &ValueTerms, x: &[f64], found: &[Neighbor]) -> Result<usize> {
    let mut best = (f64::INFINITY, u32::MAX, 0);
    for (j, nb) in found.iter().enumerate() {
        let i = nb.index as usize;
        let c = memory.with_state(i, |xi| terms.predicted(i, x, xi));
        if c.is_nan() {
            return Err(Error::NonFinite(
                "the predicted cost-to-go (the value terms overflow at this state)".into(),
            ));
        }
        if c < best.0 || (c == best.0 && nb.index < best.1) {
            best = (c, nb.index, j);
        }
    }
    Ok(best.2)
}

/// Checks that [`Selection::Value`] comes with the mean (it averages nothing) and a memory
/// with value terms ([`Error::InvalidArgument`] otherwise).
fn check_selection(memory: &Memory, options: &ControllerOptions) -> Result<()> {
    if options.selection != Selection::Value {
        return Ok(());
    }
    if options.averaging != Averaging::Mean {
        return Err(Error::InvalidArgument(
            "selection \"value\" picks one exemplar and takes no kernel average".into(),
        ));
    }
    if memory.exemplars().values.is_none() {
        return Err(Error::InvalidArgument(
            "selection \"value\" needs a memory with value terms (V, V_x, V_xx)".into(),
        ));
    }
    Ok(())
}

/// Checks a Gaussian bandwidth `h`: `h > 0` with `2 h²` a normal floating-point number, so
/// that `c_j = exp(-(d_j² - d_1²) / 2h²)` is never `0 / 0` ([`Error::InvalidArgument`]).
fn check_bandwidth(h: f64) -> Result<()> {
    if h > 0.0 && (2.0 * h * h).is_normal() {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!(
            "bandwidth {h:e} must be > 0 with 2 h^2 a finite, normal number (not 0, subnormal or inf)"
        )))
    }
}

/// Checks the squared distance `d²` of a query to its nearest exemplar: an overflow to `inf`
/// would make every exemplar tie and the lowest index win ([`Error::NonFinite`]).
#[inline(always)]
fn check_distance(dist2: f64) -> Result<()> {
    if dist2.is_finite() {
        Ok(())
    } else {
        Err(Error::NonFinite(
            "the distance from the state to its nearest exemplar (it overflows)".into(),
        ))
    }
}

/// Locks the single-use mask; a panic elsewhere cannot leave it inconsistent, so a poisoned
/// lock is taken over.
fn lock(mask: &Mutex<UsedMask>) -> MutexGuard<'_, UsedMask> {
    mask.lock().unwrap_or_else(PoisonError::into_inner)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::memory::{Exemplars, Metadata};

    /// Three exemplars on a line, n = 2, m = 1.
    fn memory() -> Arc<Memory> {
        let data = Exemplars {
            state_dim: 2,
            control_dim: 1,
            states: vec![0.0, 0.0, 1.0, 0.0, 3.0, 0.0],
            controls: vec![0.1, 0.2, 0.3],
            gains: vec![1.0, 0.0, 2.0, 0.0, 3.0, 0.0],
            ti_gains: Some(vec![-1.0, 1.0, -2.0, 1.0, -3.0, 1.0]),
            ti_controls: Some(vec![0.15, 0.25, 0.35]),
            values: None,
            ti_quu: None,
            solution_ids: vec![0, 0, 1],
            steps: vec![0, 1, 0],
        };
        let mut meta = Metadata::unbounded(2, 1).unwrap();
        meta.lower = vec![-0.4];
        meta.upper = vec![0.4];
        Arc::new(Memory::new(data, meta).unwrap())
    }

    fn run(opts: ControllerOptions, x: &[f64]) -> f64 {
        let c = Controller::new(memory(), opts).unwrap();
        let mut u = [0.0];
        c.control(x, &mut u, &mut Scratch::default()).unwrap();
        u[0]
    }

    #[test]
    fn variants_follow_their_formulas() {
        let o = ControllerOptions::default();
        let a = ControllerOptions {
            variant: Variant::A,
            ..o
        };
        let td = ControllerOptions {
            variant: Variant::CTd,
            ..o
        };
        assert_eq!(run(a, &[0.9, 0.1]), 0.2);
        assert!((run(td, &[0.9, 0.1]) - (0.2 + 2.0 * -0.1)).abs() < 1e-15);
        assert!((run(o, &[0.95, 0.05]) - (0.2 + -2.0 * -0.05 + 0.05)).abs() < 1e-14);
        let ff = ControllerOptions {
            variant: Variant::CTiFf,
            ..o
        };
        assert!((run(ff, &[0.95, 0.05]) - (0.25 + -2.0 * -0.05 + 0.05)).abs() < 1e-14);
        assert_eq!(run(td, &[1.5, 0.0]), 0.4, "clipped to the upper bound");
        let mean = ControllerOptions { k: 2, ..a };
        assert!((run(mean, &[0.4, 0.0]) - 0.15).abs() < 1e-15);
        let lwl = ControllerOptions {
            averaging: Averaging::Gaussian { bandwidth: 1.0 },
            ..mean
        };
        let c = (-(0.36 - 0.16) / 2.0f64).exp();
        assert!((run(lwl, &[0.4, 0.0]) - (0.1 + 0.2 * c) / (1.0 + c)).abs() < 1e-15);
    }

    #[test]
    fn single_use_walks_the_memory_then_resets() {
        let opts = ControllerOptions {
            variant: Variant::A,
            single_use: true,
            ..Default::default()
        };
        let c = Controller::new(memory(), opts).unwrap();
        let (mut u, mut s) = ([0.0], Scratch::default());
        let mut seen = Vec::new();
        for _ in 0..3 {
            c.control(&[0.0, 0.0], &mut u, &mut s).unwrap();
            seen.push(u[0]);
        }
        assert_eq!(seen, vec![0.1, 0.2, 0.3]);
        assert_eq!(c.used(), vec![0, 1, 2]);
        c.control(&[0.0, 0.0], &mut u, &mut s).unwrap();
        assert_eq!(
            (u[0], c.used()),
            (0.1, vec![0]),
            "a spent memory starts a new pass"
        );
        c.reset();
        c.control(&[3.0, 0.0], &mut u, &mut s).unwrap();
        assert_eq!(c.used(), vec![2]);
    }

    /// Every variant's batch over a deep tree (n = 3, m = 2, 6,000 exemplars on smooth curves,
    /// weighted metric, the exact law) equals one `control` call per row, bit for bit.
    #[test]
    fn deep_batches_equal_single_calls() {
        let (n, m, len) = (3, 2, 6000);
        let wave = |i: usize, k: usize| ((i * 7 + k * 13) as f64 * 0.011).sin() * 2.0;
        let mut data = Exemplars {
            state_dim: n,
            control_dim: m,
            states: (0..len * n)
                .map(|i| wave(i / n, i % n) + (i / n / 200) as f64 * 0.1)
                .collect(),
            controls: (0..len * m).map(|i| wave(i, 5) * 0.3).collect(),
            gains: (0..len * m * n).map(|i| wave(i, 3)).collect(),
            ti_gains: Some((0..len * m * n).map(|i| wave(i, 4)).collect()),
            ti_controls: Some((0..len * m).map(|i| wave(i, 6) * 0.3).collect()),
            values: Some(ValueTerms {
                values: (0..len).map(|i| wave(i, 7) + 3.0).collect(),
                gradients: (0..len * n).map(|i| wave(i, 8)).collect(),
                hessians: (0..len * n * n).map(|i| wave(i, 9).abs()).collect(),
            }),
            ti_quu: None,
            solution_ids: (0..len as u32).map(|i| i / 200).collect(),
            steps: (0..len as u32).map(|i| i % 200).collect(),
        };
        // SPD control Hessians [[a, b], [b, c]] with a, c >= 1 > |b|: the exact law.
        let hessians = |s: usize| -> Vec<f64> {
            (0..len)
                .flat_map(|i| {
                    let (a, b, c) = (
                        1.0 + wave(i, s).abs(),
                        0.45 * wave(i, s + 1),
                        1.0 + wave(i, s + 2).abs(),
                    );
                    [a, b, b, c]
                })
                .collect()
        };
        data.ti_quu = Some(hessians(13));
        let mut meta = Metadata::unbounded(n, m).unwrap();
        (meta.lower, meta.upper) = (vec![-0.4, -1.0], vec![0.4, 1.0]);
        meta.weights = vec![1.0, 4.0, 0.25];
        let memory = Arc::new(Memory::new(data, meta).unwrap());
        // More rows than two blocks of the batch search (65,536 rows each).
        let rows = 140_000;
        let xs: Vec<f64> = (0..rows * n)
            .map(|i| ((i * 31) as f64 * 0.37).sin() * 2.5)
            .collect();
        let value = |variant| ControllerOptions {
            variant,
            k: 4,
            selection: Selection::Value,
            ..Default::default()
        };
        let options = Variant::ALL.into_iter().flat_map(|variant| {
            [
                ControllerOptions {
                    variant,
                    ..Default::default()
                },
                value(variant),
            ]
        });
        for opts in options {
            let variant = opts.variant;
            let c = Controller::new(memory.clone(), opts).unwrap();
            assert_eq!(
                c.is_exact(),
                matches!(variant, Variant::CTi | Variant::CTiFf)
            );
            let mut us = vec![0.0; rows * m];
            c.batch(&xs, &mut us).unwrap();
            let mut s = Scratch::default();
            for (x, u) in xs.chunks(n).zip(us.chunks(m)) {
                let mut one = [0.0; 2];
                c.control(x, &mut one, &mut s).unwrap();
                assert_eq!(one, u, "{variant:?} at {x:?}");
            }
        }
    }

    /// A memory of `len` exemplars with `n = 2`, `m` controls in `[-0.5, 0.5]` (so that the
    /// proposals leave the box), random gains, TI controls and SPD TI `Q_uu`.
    fn hessian_memory(m: usize, len: usize, seed: u64) -> Arc<Memory> {
        use crate::projection::{spd, stream};
        let (n, mut next) = (2, stream(seed));
        let mut data = Exemplars::new(
            n,
            m,
            (0..len * n).map(|_| 2.0 * next()).collect(),
            (0..len * m).map(|_| 0.5 * next()).collect(),
            (0..len * m * n).map(|_| 2.0 * next()).collect(),
        );
        data.ti_gains = Some((0..len * m * n).map(|_| 2.0 * next()).collect());
        data.ti_controls = Some((0..len * m).map(|_| next()).collect());
        data.ti_quu = Some((0..len).flat_map(|_| spd(m, &mut next)).collect());
        let mut meta = Metadata::unbounded(n, m).unwrap();
        (meta.lower, meta.upper) = (vec![-0.5; m], vec![0.5; m]);
        Arc::new(Memory::new(data, meta).unwrap())
    }

    /// The proposal `y_i` of exemplar `i` at `x`, and the Hessian of its law, from the arrays.
    fn proposal(memory: &Memory, variant: Variant, i: usize, x: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (d, states) = (memory.exemplars(), memory.states());
        let (n, m) = (d.state_dim, d.control_dim);
        let u = match variant {
            Variant::CTi => &d.controls,
            _ => d.ti_controls.as_ref().unwrap(),
        };
        let (k, q) = (d.ti_gains.as_ref().unwrap(), d.ti_quu.as_ref().unwrap());
        let y = (0..m)
            .map(|r| {
                u[i * m + r]
                    + (0..n)
                        .map(|j| k[(i * m + r) * n + j] * (x[j] - states[i * n + j]))
                        .sum::<f64>()
            })
            .collect();
        (y, q[i * m * m..(i + 1) * m * m].to_vec())
    }

    /// The exact law against the exhaustive active-set enumeration of the box-QP for m = 2, 3:
    /// with one neighbour, the projection of its proposal in its own `Q_uu`; with the mean
    /// and the Gaussian of 3, that of the averaged proposal in the averaged `Q_uu`. Controls
    /// lie in the box exactly; a bound is met exactly.
    #[test]
    fn exact_law_is_the_box_qp_of_the_local_model() {
        use crate::projection::{enumerate, stream};
        let mut next = stream(5);
        for m in [2, 3] {
            let memory = hessian_memory(m, 40, m as u64);
            for variant in [Variant::CTi, Variant::CTiFf] {
                for (k, averaging) in [
                    (1, Averaging::Mean),
                    (3, Averaging::Mean),
                    (3, Averaging::Gaussian { bandwidth: 0.7 }),
                ] {
                    let opts = ControllerOptions {
                        variant,
                        k,
                        averaging,
                        ..Default::default()
                    };
                    let c = Controller::new(memory.clone(), opts).unwrap();
                    assert!(c.is_exact());
                    let mut s = Scratch::default();
                    let (lower, upper) = (vec![-0.5; m], vec![0.5; m]);
                    let mut moved = 0;
                    for _ in 0..200 {
                        let x = [2.0 * next(), 2.0 * next()];
                        let found = memory.tree().knn(&x, k, &mut s).unwrap().to_vec();
                        let (mut y, mut q, mut total) = (vec![0.0; m], vec![0.0; m * m], 0.0);
                        for nb in &found {
                            let w = c.weight(nb.dist2, found[0].dist2);
                            let (yi, qi) = proposal(&memory, variant, nb.index as usize, &x);
                            y.iter_mut().zip(&yi).for_each(|(a, b)| *a += w * b);
                            q.iter_mut().zip(&qi).for_each(|(a, b)| *a += w * b);
                            total += w;
                        }
                        y.iter_mut().for_each(|v| *v /= total);
                        q.iter_mut().for_each(|v| *v /= total);
                        let want = enumerate(&q, &y, &lower, &upper);
                        let mut u = vec![0.0; m];
                        c.control(&x, &mut u, &mut s).unwrap();
                        let clipped: Vec<f64> = y.iter().map(|v| v.clamp(-0.5, 0.5)).collect();
                        moved +=
                            usize::from(clipped.iter().zip(&u).any(|(a, b)| (a - b).abs() > 1e-6));
                        for r in 0..m {
                            assert!((-0.5..=0.5).contains(&u[r]), "{variant:?} k={k}: {u:?}");
                            assert!(
                                (u[r] - want[r]).abs() < 1e-8,
                                "{variant:?} k={k}: {u:?} != {want:?}"
                            );
                            if want[r].abs() == 0.5 {
                                assert_eq!(u[r], want[r]);
                            }
                        }
                    }
                    assert!(
                        moved > 10,
                        "{variant:?} k={k}: the exact law differs from the clip ({moved})"
                    );
                }
            }
        }
    }

    /// Where the law has no Hessians to use (variants A and C-TD, m = 1, a memory without
    /// `Q_uu`), the controller clips, as before; for m = 1 with `Q_uu` the control is the clip
    /// bit for bit.
    #[test]
    fn the_clip_remains_where_the_box_qp_is_the_clip_or_unknown() {
        let memory = hessian_memory(2, 30, 11);
        for variant in [Variant::A, Variant::CTd] {
            let opts = ControllerOptions {
                variant,
                ..Default::default()
            };
            assert!(!Controller::new(memory.clone(), opts).unwrap().is_exact());
        }
        let (mut data, meta) = (*memory).clone().into_parts();
        data.ti_quu = None;
        let old = Arc::new(Memory::new(data, meta).unwrap());
        assert!(
            !Controller::new(old, ControllerOptions::default())
                .unwrap()
                .is_exact()
        );
        let one = hessian_memory(1, 30, 12);
        let (mut data, meta) = (*one).clone().into_parts();
        data.ti_quu = None;
        let plain = Arc::new(Memory::new(data, meta).unwrap());
        for variant in [Variant::CTd, Variant::CTi, Variant::CTiFf] {
            let opts = ControllerOptions {
                variant,
                k: 2,
                ..Default::default()
            };
            let (with, without) = (
                Controller::new(one.clone(), opts).unwrap(),
                Controller::new(plain.clone(), opts).unwrap(),
            );
            assert!(!with.is_exact());
            let xs: Vec<f64> = (0..400).map(|i| (i as f64 * 0.73).sin() * 2.0).collect();
            let (mut a, mut b) = (vec![0.0; 200], vec![0.0; 200]);
            with.batch(&xs, &mut a).unwrap();
            without.batch(&xs, &mut b).unwrap();
            assert_eq!(a, b);
        }
    }

    #[test]
    fn batch_equals_single_calls() {
        let c = Controller::new(memory(), ControllerOptions::default()).unwrap();
        let xs: Vec<f64> = (0..4000).map(|i| (i as f64 * 0.37).sin() * 3.0).collect();
        let mut us = vec![0.0; 2000];
        c.batch(&xs, &mut us).unwrap();
        let mut s = Scratch::default();
        for (x, u) in xs.chunks(2).zip(&us) {
            let mut one = [0.0];
            c.control(x, &mut one, &mut s).unwrap();
            assert_eq!(one[0], *u);
        }
        assert!(matches!(
            c.batch(&xs[..3], &mut us[..1]),
            Err(Error::Shape(_))
        ));
    }

    /// A memory of `len` exemplars in the plane (weighted metric) with value terms, distinct
    /// controls `u_i = i` and zero gains, so that variant A's control names the exemplar used.
    fn valued(len: usize, seed: u64) -> Arc<Memory> {
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 4.0 - 2.0
        };
        let (n, m) = (2, 1);
        let mut data = Exemplars::new(
            n,
            m,
            (0..len * n).map(|_| next()).collect(),
            (0..len).map(|i| i as f64).collect(),
            vec![0.0; len * n],
        );
        data.values = Some(ValueTerms {
            values: (0..len).map(|_| next() + 2.0).collect(),
            gradients: (0..len * n).map(|_| next()).collect(),
            hessians: (0..len)
                .flat_map(|_| {
                    let (a, b) = (next().abs() + 0.1, next() * 0.1);
                    [a, b, b, a]
                })
                .collect(),
        });
        let mut meta = Metadata::unbounded(n, m).unwrap();
        meta.weights = vec![1.0, 0.25];
        Arc::new(Memory::new(data, meta).unwrap())
    }

    /// The exemplar the value choice must take at `x`: the `k` nearest by brute force (ties
    /// to the lower index), among `allowed`, then the lowest `c_i(x)` (ties to the lower index).
    fn oracle(memory: &Memory, x: &[f64], k: usize, allowed: &[bool]) -> usize {
        let (data, states) = (memory.exemplars(), memory.states());
        let w = &memory.metadata().weights;
        let d2 = |i: usize| -> f64 {
            (0..2)
                .map(|j| w[j] * (x[j] - states[2 * i + j]).powi(2))
                .sum()
        };
        let mut pool: Vec<usize> = (0..memory.len()).filter(|&i| allowed[i]).collect();
        pool.sort_by(|&a, &b| d2(a).total_cmp(&d2(b)).then(a.cmp(&b)));
        let terms = data.values.as_ref().unwrap();
        let c = |i: usize| -> f64 {
            let (g, h) = (&terms.gradients[2 * i..], &terms.hessians[4 * i..]);
            let dx = [x[0] - states[2 * i], x[1] - states[2 * i + 1]];
            let quad =
                dx[0] * (h[0] * dx[0] + h[1] * dx[1]) + dx[1] * (h[2] * dx[0] + h[3] * dx[1]);
            terms.values[i] + g[0] * dx[0] + g[1] * dx[1] + quad / 2.0
        };
        let near = &pool[..k.min(pool.len())];
        *near
            .iter()
            .min_by(|&&a, &&b| c(a).total_cmp(&c(b)).then(a.cmp(&b)))
            .unwrap()
    }

    #[test]
    fn value_selection_takes_the_cheapest_of_the_k_nearest() {
        for (seed, k) in [(1, 1), (2, 3), (3, 8), (4, 20)] {
            let memory = valued(60, seed);
            let opts = ControllerOptions {
                variant: Variant::A,
                k,
                selection: Selection::Value,
                ..Default::default()
            };
            let c = Controller::new(memory.clone(), opts).unwrap();
            let xs: Vec<f64> = (0..600)
                .map(|i| ((i * 37) as f64 * 0.113).sin() * 2.5)
                .collect();
            let mut us = vec![0.0; 300];
            c.batch(&xs, &mut us).unwrap();
            let all = vec![true; memory.len()];
            for (x, u) in xs.chunks(2).zip(&us) {
                assert_eq!(*u, oracle(&memory, x, k, &all) as f64, "k = {k} at {x:?}");
            }
        }
    }

    #[test]
    fn single_use_value_selection_marks_only_the_chosen() {
        let memory = valued(12, 9);
        let opts = ControllerOptions {
            variant: Variant::A,
            k: 4,
            selection: Selection::Value,
            single_use: true,
            ..Default::default()
        };
        let c = Controller::new(memory.clone(), opts).unwrap();
        let (mut u, mut s) = ([0.0], Scratch::default());
        let mut allowed = vec![true; memory.len()];
        for step in 0..30 {
            if !allowed.contains(&true) {
                allowed.fill(true);
            }
            let x = [(step as f64 * 0.7).sin() * 2.0, (step as f64 * 0.3).cos()];
            c.control(&x, &mut u, &mut s).unwrap();
            let i = oracle(&memory, &x, 4, &allowed);
            assert_eq!(u[0], i as f64, "step {step}");
            allowed[i] = false;
            let spent: Vec<u32> = (0..memory.len() as u32)
                .filter(|&j| !allowed[j as usize])
                .collect();
            assert_eq!(c.used(), spent);
        }
    }

    #[test]
    fn value_selection_needs_value_terms_and_the_mean() {
        let value = ControllerOptions {
            k: 2,
            selection: Selection::Value,
            ..Default::default()
        };
        assert!(matches!(
            Controller::new(memory(), value),
            Err(Error::InvalidArgument(why)) if why.contains("value terms")
        ));
        let lwl = ControllerOptions {
            variant: Variant::A,
            averaging: Averaging::Gaussian { bandwidth: 1.0 },
            ..value
        };
        assert!(matches!(
            Controller::new(valued(5, 1), lwl),
            Err(Error::InvalidArgument(_))
        ));
        for (sel, name) in Selection::ALL.iter().zip(Selection::NAMES) {
            assert_eq!(
                (name.parse::<Selection>().unwrap(), sel.to_string()),
                (*sel, name.into())
            );
        }
    }

    #[test]
    fn bad_options_are_typed() {
        let bad_k = ControllerOptions {
            k: 0,
            ..Default::default()
        };
        assert!(matches!(
            Controller::new(memory(), bad_k),
            Err(Error::InvalidArgument(_))
        ));
        let bad_h = ControllerOptions {
            averaging: Averaging::Gaussian { bandwidth: 0.0 },
            ..Default::default()
        };
        assert!(matches!(
            Controller::new(memory(), bad_h),
            Err(Error::InvalidArgument(_))
        ));
        assert!(matches!(
            "B".parse::<Variant>(),
            Err(Error::InvalidArgument(_))
        ));
        for (v, name) in Variant::ALL.iter().zip(Variant::NAMES) {
            assert_eq!(
                (name.parse::<Variant>().unwrap(), v.to_string()),
                (*v, name.into())
            );
        }
        for (k, name) in Kernel::ALL.iter().zip(Kernel::NAMES) {
            assert_eq!(
                (name.parse::<Kernel>().unwrap(), k.to_string()),
                (*k, name.into())
            );
        }
    }
}
