//! The opaque `kpbev_detector`: the core's `Detector` plus what the C API keeps beside it,
//! placed at the aligned front of the caller's arena; the rest of the arena is the core's.
//!
//! ```text
//! caller's arena (any address)
//! | pad < align | kpbev_detector (magic, clock, names, Detector) | core arena ... |
//! ```
//!
//! [`init`] and the methods of a checked [`Handle`] are safe functions for the exports: each
//! states in one SAFETY comment what the C contract (docs/c-api.md) guarantees about the
//! caller's arena and handle pointer.
//!
//! Every field is reached through raw-pointer projections (`addr_of!((*h).f.field)`), never
//! through a `&mut kpbev_detector` of the whole handle: the `Detector` holds a shared
//! reference to the `clock` field beside it, and a unique reference to the whole struct would
//! claim that field too.

use core::cell::Cell;
use core::ffi::{c_char, c_void};
use core::mem::{align_of, offset_of, size_of};
use core::ptr::{self, addr_of, addr_of_mut};

use kpbev_core::internal::model::config::MAX_CLASSES;
use kpbev_core::{Capacities, Clock, Config, Detector};

use crate::status::kpbev_status::{self, *};
use crate::types::{copy_name, KPBEV_NAME_CAPACITY};

/// Marks a live handle ("kpbev-c1" in ASCII). Written last by a successful `kpbev_init`,
/// cleared by a `kpbev_init` into the same arena (before anything else it writes), by
/// `kpbev_release` and by a call that panics.
pub const MAGIC: u64 = u64::from_le_bytes(*b"kpbev-c1");

/// The integrator's clock: `now_ns(ctx)` (spelled out in `kpbev_set_clock`'s signature, where
/// cbindgen needs the function type itself).
pub type NowNs = unsafe extern "C" fn(ctx: *mut c_void) -> u64;

/// The C function pointer and context behind the core's [`Clock`]. Without a function it
/// reads 0, which the core reports as all-zero stage times.
pub struct FfiClock {
    now_ns: Cell<Option<NowNs>>,
    ctx: Cell<*mut c_void>,
}

// SAFETY: `Clock` requires `Sync` because the core stores it as `&dyn Clock`. An `FfiClock`
// lives inside one detector's handle and is only touched through that detector: read by the
// thread running `kpbev_detect`, written by `kpbev_set_clock`. The C contract (docs/c-api.md)
// is that a detector is used by one thread at a time, so the `Cell`s are never accessed
// concurrently. Calling `now_ns` from whichever thread uses the detector is the integrator's
// promise in that same contract (the function must be callable from it, must not unwind).
unsafe impl Sync for FfiClock {}

impl FfiClock {
    /// A clock that reads 0.
    pub fn none() -> FfiClock {
        FfiClock { now_ns: Cell::new(None), ctx: Cell::new(ptr::null_mut()) }
    }

    /// Replaces the function and context.
    pub fn set(&self, now_ns: NowNs, ctx: *mut c_void) {
        self.now_ns.set(Some(now_ns));
        self.ctx.set(ctx);
    }
}

impl Clock for FfiClock {
    fn now_ns(&self) -> u64 {
        match self.now_ns.get() {
            // SAFETY: the integrator handed in this function and context with
            // `kpbev_set_clock` and promised that the call is valid from this thread.
            Some(f) => unsafe { f(self.ctx.get()) },
            None => 0,
        }
    }
}

/// A detector, living inside the caller's arena (opaque: use it only through pointers).
// Not `repr(C)`, so cbindgen declares it opaque; the fields are in `Fields`, which is.
#[allow(non_camel_case_types)]
pub struct kpbev_detector {
    f: Fields,
}

/// The handle's contents. `repr(C)` keeps `magic` first, so that `kpbev_init` can clear it in
/// any arena long enough to hold a word, however short for a whole handle.
#[repr(C)]
struct Fields {
    magic: u64,
    clock: FfiClock,
    /// NUL-terminated copies of the class names (`kpbev_class_name` returns pointers here).
    names: [[c_char; KPBEV_NAME_CAPACITY]; MAX_CLASSES],
    det: Detector<'static>,
}

/// The GPU backend type a handle can own.
#[cfg(feature = "wgpu")]
pub type Gpu = kpbev_gpu::WgpuBackbone;
/// No GPU backend in this build (feature `wgpu` off).
#[cfg(not(feature = "wgpu"))]
pub type Gpu = core::convert::Infallible;

/// The GPU backends of live `kpbev_init_wgpu` handles, by handle address (both as `usize`).
/// Kept outside the arena so that `init` never reads the arena (it may be fresh `malloc`
/// memory) to find out whether a GPU handle lived there before. The CPU path only ever
/// locks it (no allocation: an empty `Vec` is searched).
#[cfg(feature = "wgpu")]
static GPUS: std::sync::Mutex<Vec<(usize, usize)>> = std::sync::Mutex::new(Vec::new());

/// Takes the GPU backend registered for the handle at `h` out of the registry.
#[cfg(feature = "wgpu")]
fn take_gpu(h: *const kpbev_detector) -> Option<*mut Gpu> {
    let mut g = GPUS.lock().unwrap_or_else(|e| e.into_inner());
    let i = g.iter().position(|&(a, _)| a == h as usize)?;
    Some(g.swap_remove(i).1 as *mut Gpu)
}

#[cfg(not(feature = "wgpu"))]
fn take_gpu(_: *const kpbev_detector) -> Option<*mut Gpu> {
    None
}

/// Offset of the magic word in a handle.
const MAGIC_AT: usize = offset_of!(kpbev_detector, f) + offset_of!(Fields, magic);
// docs/c-api.md: the magic word is a handle's first 8 bytes, and an arena from `malloc` (at
// least 8-byte aligned) needs no padding, so an `arena_len` under 8 reaches no magic word.
const _: () = assert!(MAGIC_AT == 0 && align_of::<kpbev_detector>() <= 8);

/// Bytes at the front of an arena that the handle may need: its size plus the worst padding.
pub const HANDLE_BYTES: usize = size_of::<kpbev_detector>() + align_of::<kpbev_detector>() - 1;

/// Padding from `base` to the next address aligned for a handle.
fn pad(base: *const u8) -> usize {
    let a = align_of::<kpbev_detector>();
    (a - (base as usize) % a) % a
}

/// Bytes a caller's arena needs for a core plan of `core_bytes`.
pub fn arena_size(core_bytes: usize) -> Result<usize, kpbev_status> {
    core_bytes.checked_add(HANDLE_BYTES).ok_or(KPBEV_CAPACITY_EXCEEDED)
}

/// Builds a detector in the caller's arena `base .. base + len` (a non-NULL pointer from the
/// C caller of `kpbev_init`) and returns its handle.
///
/// Refuses a model that lies inside the arena (`KPBEV_INVALID_INPUT`, nothing touched). Then
/// clears the magic word of any handle already at the arena's front (re-initialising an arena
/// ends the detector that was in it; an arena too short for the word is not touched), then
/// validates the model and the size, zeroes the whole arena and writes the handle. Its unsafe
/// blocks rely on the C contract of `kpbev_init`: `base .. base + len` is writable memory that
/// the caller does not touch otherwise and that outlives the detector without moving.
pub fn init(model: &[u8], caps: &Capacities, base: *mut u8, len: usize) -> Result<*mut kpbev_detector, kpbev_status> {
    // The model must not lie in the arena, which is cleared and zeroed below while the model
    // is still read: refused before anything is touched.
    let (m, a) = (model.as_ptr() as usize, base as usize);
    if !model.is_empty() && m < a.saturating_add(len) && a < m.saturating_add(model.len()) {
        return Err(KPBEV_INVALID_INPUT);
    }
    let pad = pad(base);
    // Init writes only inside `base .. base + len`: an arena too short to hold the magic word
    // cannot hold a handle either, so nothing is touched there and a detector that lived at
    // that address lives on (the size check below refuses the init).
    if pad.saturating_add(MAGIC_AT).saturating_add(size_of::<u64>()) <= len {
        // SAFETY: in bounds of the caller's arena (checked) and aligned (the handle's alignment
        // at `pad` is at least a u64's, and the field's offset keeps it).
        unsafe { base.add(pad + MAGIC_AT).cast::<u64>().write(0) };
        // A GPU handle that lived here has ended (its magic is cleared, and the arena is zeroed
        // below or left dead): free its backend.
        if let Some(old) = take_gpu(base.wrapping_add(pad).cast::<kpbev_detector>()) {
            // SAFETY: registered by `attach_gpu` from `Box::into_raw`, removed from the
            // registry just now, so freed exactly once; its detector is never used again.
            drop(unsafe { Box::from_raw(old) });
        }
    }
    let core_bytes = kpbev_core::arena_bytes(model, caps)?;
    let head = pad + size_of::<kpbev_detector>();
    let needed = core_bytes.checked_add(head).ok_or(KPBEV_CAPACITY_EXCEEDED)?;
    if len < needed {
        return Err(KPBEV_ARENA_TOO_SMALL);
    }
    // SAFETY: the caller's memory, `len` bytes (contract). Zeroing first makes every byte
    // initialised, so the slice below is a valid `[u8]` whatever the arena held (C may hand in
    // fresh `malloc` memory), and the detector's output does not depend on old contents.
    unsafe { ptr::write_bytes(base, 0, len) };
    // SAFETY (the `'static` borrow): `rest` covers `base + head .. base + len`, disjoint from
    // the handle at `base + pad .. base + head`. The core's `Detector` borrows it mutably for
    // its whole life, which in Rust terms must be named; the true lifetime is the C contract:
    // the arena outlives the detector and does not move, and nothing but this detector reads
    // or writes it. The handle that owns the `Detector` lives in the same arena, so the borrow
    // cannot outlive what it points to while the contract holds; no other Rust code keeps it.
    let rest: &'static mut [u8] = unsafe { core::slice::from_raw_parts_mut(base.add(head), len - head) };
    let det = Detector::new(model, caps, rest)?;
    let names = class_names(det.config());
    // SAFETY: `base + pad` is aligned for a handle and `size_of::<kpbev_detector>()` bytes fit
    // before `base + head <= base + len`. Each field is written in place (no big temporary),
    // the magic last, so a handle is never live while partly written.
    unsafe {
        let h = base.add(pad).cast::<kpbev_detector>();
        addr_of_mut!((*h).f.clock).write(FfiClock::none());
        addr_of_mut!((*h).f.names).write(names);
        addr_of_mut!((*h).f.det).write(det);
        // The detector reads its clock through this reference; `kpbev_set_clock` updates the
        // `Cell`s behind it. Both live in the handle and die with it.
        let clock: &'static FfiClock = &*addr_of!((*h).f.clock);
        (*addr_of_mut!((*h).f.det)).set_clock(clock);
        addr_of_mut!((*h).f.magic).write(MAGIC);
        Ok(h)
    }
}

fn class_names(cfg: &Config) -> [[c_char; KPBEV_NAME_CAPACITY]; MAX_CLASSES] {
    let mut names = [[0; KPBEV_NAME_CAPACITY]; MAX_CLASSES];
    for (id, slot) in names.iter_mut().enumerate() {
        if let Some(name) = cfg.class_name(id as u32) {
            copy_name(slot, name);
        }
    }
    names
}

/// A checked handle: not NULL, aligned, and carrying the magic word of a live detector. Made
/// only by [`Handle::check`], from a handle pointer of a C caller.
#[derive(Clone, Copy)]
pub struct Handle(*mut kpbev_detector);

impl Handle {
    /// Checks the caller's handle pointer `p`: `KPBEV_NULL_ARGUMENT` for NULL,
    /// `KPBEV_INVALID_INPUT` for a misaligned pointer or one whose magic word is not that of a
    /// live detector. The magic check catches handles that were released, re-initialised or
    /// never initialised, not arbitrary pointers.
    pub fn check(p: *const kpbev_detector) -> Result<Handle, kpbev_status> {
        if p.is_null() {
            return Err(KPBEV_NULL_ARGUMENT);
        }
        if !(p as usize).is_multiple_of(align_of::<kpbev_detector>()) {
            return Err(KPBEV_INVALID_INPUT);
        }
        // SAFETY: not NULL and aligned (checked); the C contract: a handle pointer is what
        // `kpbev_init` returned into an arena that still exists, so a handle's bytes are
        // readable there (zeroed or a handle's, never uninitialised: init zeroes the arena).
        if unsafe { addr_of!((*p).f.magic).read() } != MAGIC {
            return Err(KPBEV_INVALID_INPUT);
        }
        Ok(Handle(p.cast_mut()))
    }

    /// The detector, for mutation (once per export).
    pub fn det_mut<'h>(self) -> &'h mut Detector<'static> {
        // SAFETY: a live handle (checked); the C contract: one thread at a time uses a
        // detector, and each export takes this reference once and drops it before returning,
        // so no other reference to the detector exists meanwhile. A field projection: the
        // `clock` beside it, which the detector reads, is not claimed.
        unsafe { &mut *addr_of_mut!((*self.0).f.det) }
    }

    /// The detector, for reading.
    pub fn det<'h>(self) -> &'h Detector<'static> {
        // SAFETY: a live handle (checked); one thread at a time (C contract), and the exports
        // that read do not mutate it meanwhile.
        unsafe { &*addr_of!((*self.0).f.det) }
    }

    /// The clock.
    pub fn clock<'h>(self) -> &'h FfiClock {
        // SAFETY: a live handle (checked); the clock is only ever shared (its `Cell`s mutate).
        unsafe { &*addr_of!((*self.0).f.clock) }
    }

    /// The NUL-terminated name of class `id` (within `MAX_CLASSES`), if any.
    pub fn name(self, id: usize) -> Option<*const c_char> {
        // SAFETY: a live handle (checked); the names are written once at init, then only read.
        unsafe { (*addr_of!((*self.0).f.names)).get(id).map(|n| n.as_ptr()) }
    }

    /// Hands the detector's CNN to `gpu`, which the handle owns from now on. Called once, by
    /// `kpbev_init_wgpu` on the handle `init` just made (whose address `init` removed from the
    /// registry), so the handle owns no GPU backend yet.
    #[cfg(feature = "wgpu")]
    pub fn attach_gpu(self, gpu: Box<Gpu>) {
        let raw = Box::into_raw(gpu);
        let mut gpus = GPUS.lock().unwrap_or_else(|e| e.into_inner());
        debug_assert!(gpus.iter().all(|&(a, _)| a != self.0 as usize), "attach_gpu: the handle has a GPU");
        gpus.push((self.0 as usize, raw as usize));
        drop(gpus);
        // SAFETY: `raw` is a fresh, unique heap object; the detector's `'static` borrow of it
        // ends (clear_backbone in `kill`, or the handle's death on re-init) before the box is
        // freed, and nothing else uses it.
        self.det_mut().set_backbone(unsafe { &mut *raw });
    }

    /// Ends the handle's life: later calls with it return `KPBEV_INVALID_INPUT`. Frees the
    /// GPU backend it owns, if any.
    pub fn kill(self) {
        // SAFETY: a live handle (checked): its magic word is writable, aligned memory.
        unsafe { addr_of_mut!((*self.0).f.magic).write(0) };
        if let Some(gpu) = take_gpu(self.0) {
            self.det_mut().clear_backbone();
            // SAFETY: made by `Box::into_raw` in `attach_gpu` and just taken out of the
            // registry (so freed once), after the detector stopped borrowing it.
            drop(unsafe { Box::from_raw(gpu) });
        }
    }
}
