//! External controllers: a controller build loaded as a C-ABI shared library.
//!
//! Soak-testing a controller build must exercise the C code that will be flashed, not a Rust
//! re-implementation of it. This crate loads such a build, a shared library implementing
//! the documented header `include/hil_controller.h`, and steps it like the built-in laws of
//! the [`controller`] crate: one state per axis, one step per axis per sample period, with
//! the same [`controller::LawInput`] in and [`controller::LawOutput`] out.
//!
//! * [`ExternalLibrary::load`] opens the library (resolving every symbol at load time),
//!   resolves the five functions of the ABI and checks its ABI version.
//! * [`ExternalLibrary::new_axis`] creates the state of one axis from the scenario's
//!   parameters (a flat list of numbers whose meaning the library documents).
//! * [`ExternalAxis::step`] runs one sample: allocation-free and without locks, for the
//!   controller's real-time thread. A nonzero return code or a non-finite command is an
//!   error. [`ExternalAxis::reset`] goes back to the initial state; dropping the axis frees
//!   its state, and the library is unloaded when its last axis is gone.
//!
//! # Building a controller library
//!
//! Any C compiler producing a shared library will do, e.g. for the example PID of the
//! repository (which reproduces the built-in PID bit for bit):
//!
//! ```text
//! cc -shared -fPIC -O2 -I include -o libpid.so examples/c-pid/pid.c
//! ```
//!
//! Add `-ffp-contract=off` (and never `-ffast-math`) when the results must match a Rust law
//! bit for bit: Rust never fuses a multiply and an add, GCC may.
//!
//! # Trust
//!
//! Loading a library runs its initialisers and calling it runs its code: the library is
//! trusted like any executable the operator runs. This crate checks what it can (symbols,
//! ABI version, return codes, finiteness of the command) and relies on the header's
//! contract for the rest (the functions have the declared signatures, `step` writes only to
//! its output and its own state, a state is valid until freed).
//!
//! # Threads
//!
//! The header promises the library that calls into it come from one thread at a time. An
//! [`ExternalAxis`] is [`Send`] (it is moved into the controller's thread), so this crate
//! enforces the promise itself: each library has a flag that every call into it holds for
//! the call's duration (an uncontended atomic swap, no lock). A call that would overlap
//! another one fails with [`FfiError::Concurrent`] instead of running.

// The workspace denies `unsafe_code`. This crate exists to call foreign code through a
// dynamically loaded C ABI (dlopen, raw function pointers, raw state pointers), which
// cannot be done without `unsafe`; every `unsafe` block below states why it is sound.
#![allow(unsafe_code)]
#![warn(missing_docs)]

use std::ffi::c_void;
use std::fmt;
use std::path::{Path, PathBuf};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use controller::{LawInput, LawOutput, LawTerms};

/// The ABI version this crate implements, `HIL_CONTROLLER_ABI_VERSION` of the header.
pub const HIL_CONTROLLER_ABI_VERSION: u32 = 1;

/// The names of the five functions of the ABI, in the header's order.
pub const SYMBOLS: [&str; 5] = [
    "hil_controller_abi_version",
    "hil_controller_init",
    "hil_controller_step",
    "hil_controller_reset",
    "hil_controller_free",
];

/// The Rust mirror of the header's `hil_axis_input`: what the controller sees at sample k.
///
/// `#[repr(C)]`, 64 bytes, 8-byte aligned, no padding (checked by a unit test against the
/// header's layout).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HilAxisInput {
    /// 0 azimuth, 1 roll, 2 pitch.
    pub axis: u32,
    /// Always 0.
    pub reserved: u32,
    /// Sample index k.
    pub k: u64,
    /// Sample time t_k, s.
    pub t_s: f64,
    /// Measured angle theta, rad.
    pub angle_rad: f64,
    /// Measured rate theta', rad/s.
    pub rate_rad_s: f64,
    /// Reference theta_d, rad.
    pub ref_rad: f64,
    /// Reference rate theta_d', rad/s.
    pub ref_rate_rad_s: f64,
    /// Reference acceleration theta_d'', rad/s^2.
    pub ref_acc_rad_s2: f64,
}

/// The Rust mirror of the header's `hil_axis_output`: what the controller returns.
///
/// `#[repr(C)]`, 40 bytes, 8-byte aligned, no padding (checked by a unit test against the
/// header's layout).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HilAxisOutput {
    /// The command u_k, drive units (before the plant's saturation).
    pub u: f64,
    /// Tracking error e1 = theta - theta_d, rad (optional, 0 if not reported).
    pub e1_rad: f64,
    /// e2 = theta' - theta_d', rad/s (optional).
    pub e2_rad_s: f64,
    /// Sliding variable s, or 0.
    pub s: f64,
    /// Integral state, or 0.
    pub integral: f64,
}

type AbiVersionFn = unsafe extern "C" fn() -> u32;
type InitFn = unsafe extern "C" fn(u32, f64, *const f64, usize) -> *mut c_void;
type StepFn = unsafe extern "C" fn(*mut c_void, *const HilAxisInput, *mut HilAxisOutput) -> i32;
type ResetFn = unsafe extern "C" fn(*mut c_void);
type FreeFn = unsafe extern "C" fn(*mut c_void);

/// An error of loading or running an external controller. Every variant names the library
/// by its path and says what was expected.
#[derive(Debug, thiserror::Error)]
pub enum FfiError {
    /// The library could not be opened (missing file, not a shared library, wrong
    /// architecture, unresolved dependency).
    #[error("cannot load controller library {}: expected a loadable shared library implementing hil_controller.h: {source}", path.display())]
    Load {
        /// The library's path.
        path: Arc<Path>,
        /// The loader's error (the `dlerror` text).
        #[source]
        source: libloading::Error,
    },

    /// One of the five functions of the ABI is not exported.
    #[error("controller library {} does not export `{symbol}`: expected the five functions of hil_controller.h ({}): {source}", path.display(), SYMBOLS.join(", "))]
    MissingSymbol {
        /// The library's path.
        path: Arc<Path>,
        /// The missing symbol.
        symbol: &'static str,
        /// The loader's error.
        #[source]
        source: libloading::Error,
    },

    /// `hil_controller_abi_version()` returned another version.
    #[error("controller library {} implements ABI version {found}, expected version {expected} (HIL_CONTROLLER_ABI_VERSION)", path.display())]
    AbiVersion {
        /// The library's path.
        path: Arc<Path>,
        /// The version the library returned.
        found: u32,
        /// [`HIL_CONTROLLER_ABI_VERSION`].
        expected: u32,
    },

    /// `hil_controller_init` returned NULL: the library refused the parameters.
    #[error("controller library {} refused axis {axis} with period {period_s} s and params {params:?} (hil_controller_init returned NULL): expected parameters the library accepts (see its documentation)", path.display())]
    InitRefused {
        /// The library's path.
        path: Arc<Path>,
        /// The axis (0 azimuth, 1 roll, 2 pitch).
        axis: u32,
        /// The sample period, s.
        period_s: f64,
        /// The parameters passed.
        params: Vec<f64>,
    },

    /// `hil_controller_step` returned a nonzero error code.
    #[error("controller library {}: hil_controller_step failed with code {code} at sample k = {k} on axis {axis}, expected 0", path.display())]
    Step {
        /// The library's path.
        path: Arc<Path>,
        /// The returned code (nonzero).
        code: i32,
        /// The sample index.
        k: u64,
        /// The axis.
        axis: u32,
    },

    /// `hil_controller_step` returned 0 but a non-finite command u.
    #[error("controller library {}: hil_controller_step returned u = {u} at sample k = {k} on axis {axis}, expected a finite command", path.display())]
    NonFiniteOutput {
        /// The library's path.
        path: Arc<Path>,
        /// The returned command (NaN or infinite).
        u: f64,
        /// The sample index.
        k: u64,
        /// The axis.
        axis: u32,
    },

    /// A call into the library would have overlapped another call from a different thread.
    #[error("controller library {}: `{call}` called while another thread was inside the library, expected calls from one thread at a time", path.display())]
    Concurrent {
        /// The library's path.
        path: Arc<Path>,
        /// The function that was not called.
        call: &'static str,
    },
}

/// The loaded library and its five functions; shared by the [`ExternalLibrary`] handle and
/// every [`ExternalAxis`] created from it, and unloaded when the last one is dropped.
struct LibInner {
    path: Arc<Path>,
    init: InitFn,
    step: StepFn,
    reset: ResetFn,
    free: FreeFn,
    /// Set while a call into the library is in progress (see the crate doc, "Threads").
    in_call: AtomicBool,
    /// Keeps the code the function pointers point to mapped. Declared last, so it is
    /// dropped (dlclose) after everything else.
    _library: libloading::Library,
}

/// Holds [`LibInner::in_call`] for the duration of one call into the library.
struct CallGuard<'a>(&'a AtomicBool);

impl Drop for CallGuard<'_> {
    fn drop(&mut self) {
        self.0.store(false, Ordering::Release);
    }
}

impl LibInner {
    /// Enters the library, or `None` if another thread is inside it. Acquire/Release order
    /// successive calls, so the library's own data is handed over between threads.
    #[inline]
    fn enter(&self) -> Option<CallGuard<'_>> {
        if self.in_call.swap(true, Ordering::Acquire) {
            None
        } else {
            Some(CallGuard(&self.in_call))
        }
    }

    /// [`LibInner::enter`] or [`FfiError::Concurrent`].
    #[inline]
    fn try_enter(&self, call: &'static str) -> Result<CallGuard<'_>, FfiError> {
        self.enter().ok_or_else(|| FfiError::Concurrent {
            path: Arc::clone(&self.path),
            call,
        })
    }
}

/// A loaded controller library (see the crate documentation). Cheap to clone (shared).
#[derive(Clone)]
pub struct ExternalLibrary {
    inner: Arc<LibInner>,
}

impl fmt::Debug for ExternalLibrary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ExternalLibrary")
            .field("path", &self.inner.path)
            .finish_non_exhaustive()
    }
}

/// Opens `path` with every symbol resolved now (so that no lazy binding happens later in
/// the real-time thread) and the library's symbols kept local to it.
fn open(path: &Path) -> Result<libloading::Library, libloading::Error> {
    #[cfg(unix)]
    {
        use libloading::os::unix::{Library, RTLD_LOCAL, RTLD_NOW};
        // SAFETY: dlopen runs the library's initialisers; the library is trusted code
        // (crate doc, "Trust"). No other precondition.
        unsafe { Library::open(Some(path), RTLD_NOW | RTLD_LOCAL) }.map(Into::into)
    }
    #[cfg(not(unix))]
    {
        // SAFETY: as above, loading runs the library's initialisers, which are trusted.
        unsafe { libloading::Library::new(path) }
    }
}

/// Resolves the function `name` of the ABI with the type `T` the header declares.
///
/// # Safety
///
/// `T` must be the function-pointer type of `name` in the header.
unsafe fn symbol<T: Copy>(
    library: &libloading::Library,
    path: &Arc<Path>,
    name: &'static str,
) -> Result<T, FfiError> {
    // SAFETY: the caller guarantees `T` is the symbol's type. The copied function pointer
    // outlives the `Symbol` borrow; it stays valid because `LibInner` keeps the library
    // loaded as long as any copy exists.
    match unsafe { library.get::<T>(name.as_bytes()) } {
        Ok(sym) => Ok(*sym),
        Err(source) => Err(FfiError::MissingSymbol {
            path: Arc::clone(path),
            symbol: name,
            source,
        }),
    }
}

impl ExternalLibrary {
    /// Loads the controller library at `path`, resolves the five functions of the ABI and
    /// checks that `hil_controller_abi_version()` returns [`HIL_CONTROLLER_ABI_VERSION`].
    ///
    /// A bare file name (`libpid.so`) means the file in the current directory, not a search
    /// of the loader's library path.
    ///
    /// Errors: [`FfiError::Load`], [`FfiError::MissingSymbol`] (the first missing function,
    /// in the header's order), [`FfiError::AbiVersion`].
    pub fn load(path: &Path) -> Result<ExternalLibrary, FfiError> {
        let path_arc: Arc<Path> = Arc::from(path);
        // dlopen searches the library path for a name without a slash.
        let open_path: PathBuf = if path.is_relative() && path.components().count() == 1 {
            Path::new(".").join(path)
        } else {
            path.to_path_buf()
        };
        let library = open(&open_path).map_err(|source| FfiError::Load {
            path: Arc::clone(&path_arc),
            source,
        })?;
        // SAFETY (all five): the types are the header's declarations of these names.
        let abi_version: AbiVersionFn = unsafe { symbol(&library, &path_arc, SYMBOLS[0]) }?;
        let init: InitFn = unsafe { symbol(&library, &path_arc, SYMBOLS[1]) }?;
        let step: StepFn = unsafe { symbol(&library, &path_arc, SYMBOLS[2]) }?;
        let reset: ResetFn = unsafe { symbol(&library, &path_arc, SYMBOLS[3]) }?;
        let free: FreeFn = unsafe { symbol(&library, &path_arc, SYMBOLS[4]) }?;

        // SAFETY: `abi_version` takes no argument and has the header's signature; the
        // library is loaded (`library` is alive) and no other call into it is possible yet.
        let found = unsafe { abi_version() };
        if found != HIL_CONTROLLER_ABI_VERSION {
            return Err(FfiError::AbiVersion {
                path: path_arc,
                found,
                expected: HIL_CONTROLLER_ABI_VERSION,
            });
        }
        Ok(ExternalLibrary {
            inner: Arc::new(LibInner {
                path: path_arc,
                init,
                step,
                reset,
                free,
                in_call: AtomicBool::new(false),
                _library: library,
            }),
        })
    }

    /// The path the library was loaded from.
    pub fn path(&self) -> &Path {
        &self.inner.path
    }

    /// Creates the state of axis `axis` (0 azimuth, 1 roll, 2 pitch) with the sample period
    /// `period_s` (s) and the scenario's parameters `params` (`hil_controller_init`).
    ///
    /// Errors: [`FfiError::InitRefused`] (init returned NULL) with the axis and the
    /// parameters; [`FfiError::Concurrent`].
    pub fn new_axis(
        &self,
        axis: u32,
        period_s: f64,
        params: &[f64],
    ) -> Result<ExternalAxis, FfiError> {
        let inner = &self.inner;
        let params_ptr = if params.is_empty() {
            std::ptr::null()
        } else {
            params.as_ptr()
        };
        let raw = {
            let _guard = inner.try_enter(SYMBOLS[1])?;
            // SAFETY: `init` has the header's signature and the library is loaded;
            // `params_ptr` points to `params.len()` initialised doubles valid for the call
            // (or is NULL with a count of 0, as the header allows); no other thread is in
            // the library (guard).
            unsafe { (inner.init)(axis, period_s, params_ptr, params.len()) }
        };
        match NonNull::new(raw) {
            Some(state) => Ok(ExternalAxis {
                lib: Arc::clone(inner),
                state,
                axis,
                period_s,
            }),
            None => Err(FfiError::InitRefused {
                path: Arc::clone(&inner.path),
                axis,
                period_s,
                params: params.to_vec(),
            }),
        }
    }
}

/// The state of one axis in an external controller library, created by
/// [`ExternalLibrary::new_axis`]. Keeps the library loaded; frees the state on drop.
pub struct ExternalAxis {
    lib: Arc<LibInner>,
    /// The non-NULL pointer `hil_controller_init` returned; owned by this value alone.
    state: NonNull<c_void>,
    axis: u32,
    period_s: f64,
}

// SAFETY: an `ExternalAxis` exclusively owns its state (the pointer is never copied out, and
// `step`/`reset` take `&mut self`), and the header allows a state to be created on one
// thread and used on another as long as calls are not concurrent. Calls on different states
// of the same library from different threads are serialised by the library's `in_call` flag
// (a call that would overlap fails instead). The shared `LibInner` holds only immutable
// function pointers, an atomic and a `libloading::Library`, all `Send + Sync`. It is not
// `Sync`: `&ExternalAxis` gives no access to the state anyway.
unsafe impl Send for ExternalAxis {}

impl fmt::Debug for ExternalAxis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ExternalAxis")
            .field("path", &self.lib.path)
            .field("axis", &self.axis)
            .field("period_s", &self.period_s)
            .finish_non_exhaustive()
    }
}

impl ExternalAxis {
    /// The axis (0 azimuth, 1 roll, 2 pitch).
    pub fn axis(&self) -> u32 {
        self.axis
    }

    /// The sample period given to init, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// The path of the library.
    pub fn path(&self) -> &Path {
        &self.lib.path
    }

    /// One sample `k` at time `t_s` (s): calls `hil_controller_step` with the measurement
    /// and the reference of `input` and returns the command with the terms the library
    /// reports (`e1_rad`, `e2_rad_s`, `s`, `integral`; the other [`LawTerms`] are 0).
    ///
    /// Allocation-free and lock-free (also on error). Errors: [`FfiError::Step`] (nonzero
    /// code), [`FfiError::NonFiniteOutput`] (NaN or infinite u), [`FfiError::Concurrent`].
    #[inline]
    pub fn step(&mut self, k: u64, t_s: f64, input: &LawInput) -> Result<LawOutput, FfiError> {
        let c_in = HilAxisInput {
            axis: self.axis,
            reserved: 0,
            k,
            t_s,
            angle_rad: input.angle_rad,
            rate_rad_s: input.rate_rad_s,
            ref_rad: input.reference.pos_rad,
            ref_rate_rad_s: input.reference.vel_rad_s,
            ref_acc_rad_s2: input.reference.acc_rad_s2,
        };
        let mut c_out = HilAxisOutput::default();
        let code = {
            let _guard = self.lib.try_enter(SYMBOLS[2])?;
            // SAFETY: `step` has the header's signature and the library is loaded (`lib`);
            // `state` is the live pointer init returned (freed only in Drop); `c_in` and
            // `c_out` are valid `#[repr(C)]` mirrors of the header's structs for the call;
            // `&mut self` and the guard exclude any concurrent call.
            unsafe { (self.lib.step)(self.state.as_ptr(), &c_in, &mut c_out) }
        };
        if code != 0 {
            return Err(FfiError::Step {
                path: Arc::clone(&self.lib.path),
                code,
                k,
                axis: self.axis,
            });
        }
        if !c_out.u.is_finite() {
            return Err(FfiError::NonFiniteOutput {
                path: Arc::clone(&self.lib.path),
                u: c_out.u,
                k,
                axis: self.axis,
            });
        }
        Ok(LawOutput {
            u: c_out.u,
            terms: LawTerms {
                e1_rad: c_out.e1_rad,
                e2_rad_s: c_out.e2_rad_s,
                s: c_out.s,
                integral: c_out.integral,
                ..LawTerms::default()
            },
        })
    }

    /// Back to the state right after init (`hil_controller_reset`).
    ///
    /// Errors: [`FfiError::Concurrent`] only.
    pub fn reset(&mut self) -> Result<(), FfiError> {
        let _guard = self.lib.try_enter(SYMBOLS[3])?;
        // SAFETY: as in `step`: the signature is the header's, the library is loaded, the
        // state is live and exclusively ours, no concurrent call.
        unsafe { (self.lib.reset)(self.state.as_ptr()) };
        Ok(())
    }
}

impl Drop for ExternalAxis {
    /// Frees the state (`hil_controller_free`). If another thread is inside the library,
    /// waits for it to leave (a step is short), then frees.
    fn drop(&mut self) {
        let _guard = loop {
            match self.lib.enter() {
                Some(guard) => break guard,
                None => std::thread::yield_now(),
            }
        };
        // SAFETY: the state is live, owned by this value alone and never used again; the
        // library is still loaded (`self.lib` is dropped after this); no concurrent call.
        unsafe { (self.lib.free)(self.state.as_ptr()) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, offset_of, size_of};

    /// The C layout of the header's structs on the LP64 System V ABIs (x86_64, aarch64),
    /// computed by hand: two `uint32_t` at 0 and 4, then `uint64_t` and doubles at 8-byte
    /// steps; no padding anywhere.
    #[test]
    fn input_layout_matches_header() {
        assert_eq!(size_of::<HilAxisInput>(), 64);
        assert_eq!(align_of::<HilAxisInput>(), 8);
        assert_eq!(offset_of!(HilAxisInput, axis), 0);
        assert_eq!(offset_of!(HilAxisInput, reserved), 4);
        assert_eq!(offset_of!(HilAxisInput, k), 8);
        assert_eq!(offset_of!(HilAxisInput, t_s), 16);
        assert_eq!(offset_of!(HilAxisInput, angle_rad), 24);
        assert_eq!(offset_of!(HilAxisInput, rate_rad_s), 32);
        assert_eq!(offset_of!(HilAxisInput, ref_rad), 40);
        assert_eq!(offset_of!(HilAxisInput, ref_rate_rad_s), 48);
        assert_eq!(offset_of!(HilAxisInput, ref_acc_rad_s2), 56);
    }

    #[test]
    fn output_layout_matches_header() {
        assert_eq!(size_of::<HilAxisOutput>(), 40);
        assert_eq!(align_of::<HilAxisOutput>(), 8);
        assert_eq!(offset_of!(HilAxisOutput, u), 0);
        assert_eq!(offset_of!(HilAxisOutput, e1_rad), 8);
        assert_eq!(offset_of!(HilAxisOutput, e2_rad_s), 16);
        assert_eq!(offset_of!(HilAxisOutput, s), 24);
        assert_eq!(offset_of!(HilAxisOutput, integral), 32);
    }

    #[test]
    fn external_axis_is_send() {
        fn assert_send<T: Send>() {}
        fn assert_send_sync<T: Send + Sync>() {}
        assert_send::<ExternalAxis>();
        assert_send_sync::<ExternalLibrary>();
        assert_send_sync::<FfiError>();
    }

    #[test]
    fn missing_file_is_a_load_error_naming_the_path() {
        let path = Path::new("/nonexistent/dir/libnothing.so");
        let err = ExternalLibrary::load(path).unwrap_err();
        assert!(matches!(err, FfiError::Load { .. }), "{err:?}");
        let msg = err.to_string();
        assert!(msg.contains("/nonexistent/dir/libnothing.so"), "{msg}");
    }
}
