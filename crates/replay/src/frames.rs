//! Image replay that fits in memory: depth frames stored once, as 8-bit levels.
//!
//! A transition of `corridor-dynamic` (docs/papers.md §3) carries three 150 × 150 depth
//! frames in `obs` and three in `next_obs`. Stored as `f32` in a [`Uniform`] buffer, 50 000
//! of them take about 27 GB. [`FrameReplay`] keeps the same transitions in about 2.3 GB:
//!
//! * **One byte per pixel.** A frame of normalized depth in [0, 1] is stored as
//!   `q = round(255·x)` and read back as `q · (1/255)`, so every pixel comes back within
//!   [`QUANT_ERROR_BOUND`] = 1/510 + 2⁻²³ (half a level, plus the `f32` rounding of the two
//!   products). A level itself ([`dequantize`]`(q)`) comes back exactly. A pixel outside [0, 1] (or NaN) is an
//!   error at push, [`ReplayError::PixelOutOfRange`], never a silent clamp.
//! * **Each frame once.** Frames live in a reference-counted slab. At push, each of the
//!   transition's frames is compared, byte for byte after quantization, with the frames of
//!   the previous transition's `next_obs` and with the frames of this transition already
//!   stored; an equal frame is shared, not copied. The end frame of one action is the start
//!   frame of the next, and `next_obs` is the next transition's `obs`, so a static corridor
//!   adds one frame per step and the dynamic one two. Sharing is decided by equality of the
//!   stored bytes alone, so it never depends on what the env promises, and a sampled row is
//!   always the quantization of what was pushed. A frame is freed when the last slot that
//!   refers to it is overwritten.
//! * **The vector part stays `f32`**, with the action, reward and flags, in an inner
//!   [`Uniform`] buffer, which also gives the n-step targets ([`NStep`]) and the episode
//!   bookkeeping.
//!
//! An observation is laid out as the learners' `ObsLayout::ImageVector` declares it:
//! `frames × height × width` image values (C order), then `vector_dim` values
//! ([`FrameLayout`]).
//!
//! ```
//! use kestrel_replay::{Batch, FrameLayout, FrameReplay, Transition};
//! use rand::SeedableRng;
//!
//! // One 4 x 4 frame and a 2-vector per observation.
//! let layout = FrameLayout::new(1, 4, 4, 2);
//! let mut buf = FrameReplay::new(100, layout, 1)?;
//! let frame = |t: usize| vec![t as f32 / 10.0; 16];
//! for t in 0..5 {
//!     let obs = [frame(t), vec![t as f32, 0.0]].concat();
//!     let next = [frame(t + 1), vec![t as f32 + 1.0, 0.0]].concat();
//!     buf.push(&Transition::new(&obs, &[1.0], 0.5, &next, false, false))?;
//! }
//! // Six distinct frames for five transitions: obs of step t+1 is next_obs of step t.
//! assert_eq!(buf.frames_stored(), 6);
//! let mut batch = Batch::new(8, layout.obs_dim(), 1);
//! buf.sample_into(&mut batch, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0))?;
//! let row = batch.obs_row(0);
//! let t = row[16] as usize; // the vector part is stored exactly
//! assert!((row[0] - t as f32 / 10.0).abs() <= kestrel_replay::QUANT_ERROR_BOUND);
//! # Ok::<(), kestrel_replay::ReplayError>(())
//! ```
//!
//! ## Cost
//!
//! * Memory: [`FrameReplay::memory_bytes`] counts the frame bytes held, the inner buffer
//!   and the per-slot frame ids. `benches/replay.rs` (`frames/...`) times a sample of 64
//!   rows against the `f32` layout of [`Uniform`] at the same sizes.
//! * Checkpoints: [`FrameReplay::to_bytes`] writes every live frame once (about 1.1 GB for
//!   50 000 transitions of `corridor-static` at 150 × 150, 2.3 GB for `corridor-dynamic`).
//!   It does not append: each checkpoint writes the whole buffer again, and its checksum
//!   reads it once more (about a second per GB here). A run that checkpoints three times
//!   writes the buffer three times.

use rand::Rng;

use crate::codec::{KIND_FRAMES, Reader, Writer};
use crate::error::{ReplayError, config_err};
use crate::nstep::NStep;
use crate::storage::{Batch, BufferId, ReplayConfig, SampledFrom, Transition};
use crate::uniform::Uniform;

/// Largest difference between a pixel pushed and the pixel sampled back: half of one of
/// 255 levels, plus the rounding of `255·x + 0.5` and of `q · (1/255)` in `f32` (at most
/// 2⁻²⁴ each on [0, 1], relative to the level spacing).
pub const QUANT_ERROR_BOUND: f32 = 1.0 / 510.0 + 1.0 / 8_388_608.0;

/// The 8-bit level of a normalized depth `x ∈ [0, 1]`: `round(255·x)`, halves up. The
/// caller checks the range ([`quantize_into`] does).
#[inline]
pub fn quantize(x: f32) -> u8 {
    // Through i32: the conversion the CPU vectorizes; `x ∈ [0, 1]` gives 0..=255.
    (x * 255.0 + 0.5) as i32 as u8
}

/// `1/255` in `f32`.
const INV_LEVELS: f32 = 1.0 / 255.0;

/// The normalized depth of level `q`: `q · (1/255)` in `f32` (within 2⁻²⁴ of `q / 255`).
#[inline]
pub fn dequantize(q: u8) -> f32 {
    f32::from(q) * INV_LEVELS
}

/// Quantizes `src` into `dst` (same length). Errors with the index and value of the first
/// pixel that is NaN or outside [0, 1]; `dst` is then partly written.
pub fn quantize_into(src: &[f32], dst: &mut [u8]) -> Result<(), (usize, f32)> {
    debug_assert_eq!(src.len(), dst.len());
    // No early exit, so that the loop vectorizes; NaN is outside the range.
    let mut ok = true;
    for (d, &x) in dst.iter_mut().zip(src) {
        ok &= (0.0..=1.0).contains(&x);
        *d = quantize(x);
    }
    if !ok
        && let Some((i, &x)) = src
            .iter()
            .enumerate()
            .find(|(_, x)| !(0.0..=1.0).contains(*x))
    {
        return Err((i, x));
    }
    Ok(())
}

/// Reads levels back into normalized depth (`dst[i] = dequantize(src[i])`).
pub fn dequantize_into(src: &[u8], dst: &mut [f32]) {
    debug_assert_eq!(src.len(), dst.len());
    for (d, &q) in dst.iter_mut().zip(src) {
        *d = f32::from(q) * INV_LEVELS;
    }
}

/// How an observation splits into depth frames and a vector: `frames` frames of
/// `height × width` in C order (`[frames, height, width]`), then `vector_dim` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameLayout {
    /// Frames per observation (1 for `corridor-static`, 3 stacked for `corridor-dynamic`).
    pub frames: usize,
    /// Frame height in pixels.
    pub height: usize,
    /// Frame width in pixels.
    pub width: usize,
    /// Values after the frames, stored as `f32` (may be 0).
    pub vector_dim: usize,
}

impl FrameLayout {
    /// A layout of `frames` frames of `height × width`, then `vector_dim` values.
    pub const fn new(frames: usize, height: usize, width: usize, vector_dim: usize) -> Self {
        Self {
            frames,
            height,
            width,
            vector_dim,
        }
    }

    /// Pixels per frame.
    pub const fn frame_len(&self) -> usize {
        self.height * self.width
    }

    /// Image values per observation (`frames · height · width`).
    pub const fn image_len(&self) -> usize {
        self.frames * self.frame_len()
    }

    /// The observation length (`image_len + vector_dim`).
    pub const fn obs_dim(&self) -> usize {
        self.image_len() + self.vector_dim
    }

    /// Checks that there is at least one frame of at least one pixel, and that the sizes
    /// fit the frame ids (`u32`) and memory indices.
    pub fn validate(&self) -> Result<(), ReplayError> {
        if self.frames == 0 {
            return Err(config_err("frames", &0, "must be at least 1"));
        }
        if self.height == 0 || self.width == 0 {
            return Err(config_err(
                "frame size",
                &format!("{}x{}", self.height, self.width),
                "height and width must be at least 1",
            ));
        }
        let ok = self
            .height
            .checked_mul(self.width)
            .and_then(|f| f.checked_mul(self.frames))
            .and_then(|i| i.checked_add(self.vector_dim))
            .is_some_and(|n| n <= isize::MAX as usize / 8);
        if !ok {
            return Err(config_err(
                "frame size",
                &format!("{}x{}x{}", self.frames, self.height, self.width),
                "the observation length overflows",
            ));
        }
        Ok(())
    }
}

/// Frames per slab chunk: chunks are allocated as the slab grows, so a growing buffer never
/// copies the frames it holds (a 150 × 150 chunk is 1.4 MB).
const CHUNK_FRAMES: usize = 64;

/// Reference-counted frames of `frame_len` bytes, with a free list.
#[derive(Clone)]
struct Slab {
    frame_len: usize,
    chunks: Vec<Vec<u8>>,
    /// References from live slots, per allocated frame id (0 = free).
    refs: Vec<u32>,
    /// Free ids, reused last-freed first.
    free: Vec<u32>,
}

impl Slab {
    fn new(frame_len: usize) -> Self {
        Self {
            frame_len,
            chunks: Vec::new(),
            refs: Vec::new(),
            free: Vec::new(),
        }
    }

    #[inline]
    fn frame(&self, id: u32) -> &[u8] {
        let (c, k) = (id as usize / CHUNK_FRAMES, id as usize % CHUNK_FRAMES);
        &self.chunks[c][k * self.frame_len..(k + 1) * self.frame_len]
    }

    fn frame_mut(&mut self, id: u32) -> &mut [u8] {
        let (c, k) = (id as usize / CHUNK_FRAMES, id as usize % CHUNK_FRAMES);
        &mut self.chunks[c][k * self.frame_len..(k + 1) * self.frame_len]
    }

    /// A new frame holding `bytes`, with one reference.
    fn alloc(&mut self, bytes: &[u8]) -> Result<u32, ReplayError> {
        let id = if let Some(id) = self.free.pop() {
            id
        } else {
            let id = self.refs.len();
            if id >= u32::MAX as usize {
                return Err(config_err("frames", &id, "more than u32::MAX frames"));
            }
            if id.is_multiple_of(CHUNK_FRAMES) {
                let mut chunk = Vec::new();
                chunk
                    .try_reserve_exact(CHUNK_FRAMES * self.frame_len)
                    .map_err(|_| {
                        config_err("capacity", &id, "cannot allocate more frame memory")
                    })?;
                chunk.resize(CHUNK_FRAMES * self.frame_len, 0);
                self.chunks.push(chunk);
            }
            self.refs.push(0);
            id as u32
        };
        self.frame_mut(id).copy_from_slice(bytes);
        self.refs[id as usize] = 1;
        Ok(id)
    }

    fn retain(&mut self, id: u32) {
        self.refs[id as usize] += 1;
    }

    fn release(&mut self, id: u32) {
        let r = &mut self.refs[id as usize];
        *r -= 1;
        if *r == 0 {
            self.free.push(id);
        }
    }

    fn live(&self) -> usize {
        self.refs.len() - self.free.len()
    }
}

/// A uniform replay buffer for image + vector observations, with each depth frame stored
/// once as 8-bit levels. See the [module docs](self) for the layout, the error bound and
/// the cost.
///
/// Two buffers are equal when their transitions, frame ids, reference counts, free lists
/// and live frames are (scratch space and the bytes of freed frames are not compared).
#[derive(Clone)]
pub struct FrameReplay {
    layout: FrameLayout,
    act_dim: usize,
    /// The vector part, action, reward and flags (one `f32` placeholder when
    /// `vector_dim = 0`).
    inner: Uniform,
    slab: Slab,
    /// Per slot: the frame ids of `obs`, then those of `next_obs` (`2·frames` each).
    ids: Vec<u32>,
    /// Scratch: the vector-part batch of the inner buffer.
    vbatch: Batch,
    /// Scratch: the quantized frames of the transition being pushed.
    qbuf: Vec<u8>,
    id: BufferId,
}

impl PartialEq for FrameReplay {
    fn eq(&self, other: &Self) -> bool {
        self.layout == other.layout
            && self.act_dim == other.act_dim
            && self.inner == other.inner
            && self.ids == other.ids
            && self.slab.refs == other.slab.refs
            && self.slab.free == other.slab.free
            && self
                .slab
                .refs
                .iter()
                .enumerate()
                .all(|(id, &r)| r == 0 || self.slab.frame(id as u32) == other.slab.frame(id as u32))
    }
}

/// A summary: the layout and the counts, not the frames.
impl std::fmt::Debug for FrameReplay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameReplay")
            .field("layout", &self.layout)
            .field("act_dim", &self.act_dim)
            .field("len", &self.len())
            .field("capacity", &self.capacity())
            .field("frames_stored", &self.frames_stored())
            .field("n_step", self.n_step())
            .finish_non_exhaustive()
    }
}

impl FrameReplay {
    /// An empty buffer of `capacity` transitions of this layout and action length. Frame
    /// memory is allocated as frames arrive.
    pub fn new(capacity: usize, layout: FrameLayout, act_dim: usize) -> Result<Self, ReplayError> {
        layout.validate()?;
        let vd = layout.vector_dim.max(1);
        let cfg = ReplayConfig::new(capacity, vd, act_dim);
        let inner = Uniform::new(cfg)?;
        let per_slot = 2 * layout.frames;
        capacity
            .checked_mul(per_slot)
            .filter(|&n| n <= isize::MAX as usize / 4)
            .ok_or_else(|| config_err("capacity", &capacity, "capacity * frames overflows"))?;
        Ok(Self {
            layout,
            act_dim,
            inner,
            slab: Slab::new(layout.frame_len()),
            ids: Vec::new(),
            vbatch: Batch::new(0, vd, act_dim),
            qbuf: vec![0; per_slot * layout.frame_len()],
            id: BufferId::fresh(),
        })
    }

    /// Applies `nstep` to future samples (one-step by default).
    pub fn with_n_step(mut self, nstep: NStep) -> Self {
        self.inner = self.inner.with_n_step(nstep);
        self
    }

    /// The n-step rule.
    pub fn n_step(&self) -> &NStep {
        self.inner.n_step()
    }

    /// The observation layout.
    pub fn layout(&self) -> &FrameLayout {
        &self.layout
    }

    /// Number of stored transitions.
    pub fn len(&self) -> usize {
        self.inner.len()
    }

    /// True when nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.inner.is_empty()
    }

    /// Maximum number of transitions.
    pub fn capacity(&self) -> usize {
        self.inner.capacity()
    }

    /// Distinct frames held by the stored transitions.
    pub fn frames_stored(&self) -> usize {
        self.slab.live()
    }

    /// Bytes held: the frame slab (allocated chunks), the inner buffer's records and meta
    /// as filled so far, and the frame ids.
    pub fn memory_bytes(&self) -> usize {
        let frames: usize = self.slab.chunks.iter().map(Vec::len).sum();
        let cfg = self.inner.storage().config();
        let record = (2 * cfg.obs_dim + cfg.act_dim + 4) * 4 + 32;
        frames + self.len() * record + self.ids.len() * 4 + self.slab.refs.len() * 4
    }

    /// Appends a transition (overwriting the oldest when full) and returns its slot.
    /// Errors, storing nothing, on a wrong length, a non-finite value, or a pixel outside
    /// [0, 1].
    pub fn push(&mut self, t: &Transition<'_>) -> Result<usize, ReplayError> {
        let (od, il, fl, nf) = (
            self.layout.obs_dim(),
            self.layout.image_len(),
            self.layout.frame_len(),
            self.layout.frames,
        );
        t.validate(&ReplayConfig::new(1, od, self.act_dim))?;
        for (field, obs, at) in [("obs", t.obs, 0), ("next_obs", t.next_obs, il)] {
            quantize_into(&obs[..il], &mut self.qbuf[at..at + il]).map_err(|(index, value)| {
                ReplayError::PixelOutOfRange {
                    field,
                    index,
                    value,
                }
            })?;
        }
        // Frame ids of this transition: shared with an equal frame of the previous
        // transition's next_obs or of this one, else new.
        let prev: Vec<u32> = if self.is_empty() {
            Vec::new()
        } else {
            let s = self.slot_before(self.inner.storage().head());
            self.ids[(2 * s + 1) * nf..(2 * s + 2) * nf].to_vec()
        };
        let mut new_ids: Vec<u32> = Vec::with_capacity(2 * nf);
        for k in 0..2 * nf {
            let bytes = &self.qbuf[k * fl..(k + 1) * fl];
            let same = prev
                .iter()
                .chain(&new_ids)
                .copied()
                .find(|&id| self.slab.frame(id) == bytes);
            let id = match same {
                Some(id) => {
                    self.slab.retain(id);
                    id
                }
                None => match self.slab.alloc(bytes) {
                    Ok(id) => id,
                    Err(e) => {
                        for &i in &new_ids {
                            self.slab.release(i);
                        }
                        return Err(e);
                    }
                },
            };
            new_ids.push(id);
        }
        let vd = self.layout.vector_dim;
        let zero = [0.0f32];
        let (vo, vn) = if vd == 0 {
            (&zero[..], &zero[..])
        } else {
            (&t.obs[il..], &t.next_obs[il..])
        };
        let full = self.len() == self.capacity();
        let slot = match self.inner.push(&Transition::new(
            vo,
            t.action,
            t.reward,
            vn,
            t.terminated,
            t.truncated,
        )) {
            Ok(s) => s,
            Err(e) => {
                for &i in &new_ids {
                    self.slab.release(i);
                }
                return Err(e);
            }
        };
        let range = 2 * nf * slot..2 * nf * (slot + 1);
        if full {
            let old: Vec<u32> = self.ids[range.clone()].to_vec();
            self.ids[range].copy_from_slice(&new_ids);
            for &i in &old {
                self.slab.release(i);
            }
        } else {
            debug_assert_eq!(self.ids.len(), range.start);
            self.ids.extend_from_slice(&new_ids);
        }
        Ok(slot)
    }

    /// Marks the end of an episode that ended without a terminated/truncated flag.
    pub fn end_episode(&mut self) {
        self.inner.end_episode();
    }

    fn slot_before(&self, slot: usize) -> usize {
        if slot == 0 {
            self.capacity() - 1
        } else {
            slot - 1
        }
    }

    /// Fills every row of `batch` (shaped for [`FrameLayout::obs_dim`] and the action
    /// length) with a uniform draw, frames read back from their levels. Errors as
    /// [`Uniform::sample_into`] does.
    pub fn sample_into<R: Rng + ?Sized>(
        &mut self,
        batch: &mut Batch,
        rng: &mut R,
    ) -> Result<(), ReplayError> {
        batch.source = SampledFrom(0);
        let (od, ad) = (self.layout.obs_dim(), self.act_dim);
        if batch.obs_dim() != od || batch.act_dim() != ad {
            return Err(ReplayError::BatchShape {
                batch_obs: batch.obs_dim(),
                batch_act: batch.act_dim(),
                obs: od,
                act: ad,
            });
        }
        let m = batch.len();
        if self.vbatch.len() != m {
            self.vbatch = Batch::try_new(m, self.layout.vector_dim.max(1), ad)?;
        }
        self.inner.sample_into(&mut self.vbatch, rng)?;
        let v = &self.vbatch;
        batch.actions.copy_from_slice(&v.actions);
        batch.rewards.copy_from_slice(&v.rewards);
        batch.terminated.copy_from_slice(&v.terminated);
        batch.discounts.copy_from_slice(&v.discounts);
        batch.weights.copy_from_slice(&v.weights);
        batch.n_steps.copy_from_slice(&v.n_steps);
        batch.indices.copy_from_slice(&v.indices);
        batch.lasts.copy_from_slice(&v.lasts);
        batch.stamps.copy_from_slice(&v.stamps);
        batch.parts.copy_from_slice(&v.parts);
        let (il, fl, nf, vd) = (
            self.layout.image_len(),
            self.layout.frame_len(),
            self.layout.frames,
            self.layout.vector_dim,
        );
        for row in 0..m {
            let (slot, last) = (v.indices[row], v.lasts[row]);
            let o = &mut batch.obs[row * od..(row + 1) * od];
            for k in 0..nf {
                let id = self.ids[2 * nf * slot + k];
                dequantize_into(self.slab.frame(id), &mut o[k * fl..(k + 1) * fl]);
            }
            o[il..].copy_from_slice(&v.obs_row(row)[..vd]);
            let n = &mut batch.next_obs[row * od..(row + 1) * od];
            for k in 0..nf {
                let id = self.ids[2 * nf * last + nf + k];
                dequantize_into(self.slab.frame(id), &mut n[k * fl..(k + 1) * fl]);
            }
            n[il..].copy_from_slice(&v.next_obs_row(row)[..vd]);
        }
        self.id.stamp(batch);
        Ok(())
    }

    /// A binary dump (with checksum) for exact resume: the inner buffer, the frame ids,
    /// and each live frame once (see the module docs for the cost).
    pub fn to_bytes(&self) -> Vec<u8> {
        let inner = self.inner.to_bytes();
        let fl = self.layout.frame_len();
        let size = 128
            + inner.len()
            + 4 * (self.ids.len() + 2 * self.slab.refs.len())
            + fl * self.slab.live();
        let mut w = Writer::with_capacity(KIND_FRAMES, size);
        for x in [
            self.layout.frames,
            self.layout.height,
            self.layout.width,
            self.layout.vector_dim,
            self.act_dim,
        ] {
            w.usize(x);
        }
        w.usize(inner.len());
        w.raw(&inner);
        w.usize(self.ids.len());
        self.ids.iter().for_each(|&i| w.u32(i));
        w.usize(self.slab.refs.len());
        self.slab.refs.iter().for_each(|&r| w.u32(r));
        w.usize(self.slab.free.len());
        self.slab.free.iter().for_each(|&i| w.u32(i));
        for (id, &r) in self.slab.refs.iter().enumerate() {
            if r > 0 {
                w.raw(self.slab.frame(id as u32));
            }
        }
        w.finish()
    }

    /// Restores a buffer from [`to_bytes`](Self::to_bytes). A corrupt dump is an error: the
    /// checksum, every length, and the reference counts (recounted from the frame ids) are
    /// checked.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ReplayError> {
        let bad = |m: String| ReplayError::Corrupt(m);
        let mut r = Reader::new(bytes, KIND_FRAMES)?;
        let mut dims = [0usize; 5];
        for d in &mut dims {
            *d = r.usize()?;
        }
        let layout = FrameLayout::new(dims[0], dims[1], dims[2], dims[3]);
        layout
            .validate()
            .map_err(|e| bad(format!("frame layout: {e}")))?;
        let n = r.usize()?;
        let inner = Uniform::from_bytes(r.raw(n)?)?;
        let cfg = *inner.storage().config();
        if cfg.obs_dim != layout.vector_dim.max(1) || cfg.act_dim != dims[4] {
            return Err(bad(format!(
                "inner buffer has obs_dim {} and act_dim {}, the layout needs {} and {}",
                cfg.obs_dim,
                cfg.act_dim,
                layout.vector_dim.max(1),
                dims[4]
            )));
        }
        let mut buf = Self::new(cfg.capacity, layout, dims[4])?;
        let per = 2 * layout.frames;
        let n_ids = r.usize()?;
        if n_ids != inner.len() * per {
            return Err(bad(format!(
                "{n_ids} frame ids for {} transitions of {per}",
                inner.len()
            )));
        }
        r.ensure(n_ids, 4)?;
        let ids = (0..n_ids).map(|_| r.u32()).collect::<Result<Vec<_>, _>>()?;
        let n_frames = r.usize()?;
        r.ensure(n_frames, 4)?;
        let refs = (0..n_frames)
            .map(|_| r.u32())
            .collect::<Result<Vec<_>, _>>()?;
        let mut counted = vec![0u32; n_frames];
        for &i in &ids {
            let c = counted
                .get_mut(i as usize)
                .ok_or_else(|| bad(format!("frame id {i} of {n_frames}")))?;
            *c += 1;
        }
        if counted != refs {
            return Err(bad("frame reference counts disagree with the ids".into()));
        }
        let n_free = r.usize()?;
        r.ensure(n_free, 4)?;
        let free = (0..n_free)
            .map(|_| r.u32())
            .collect::<Result<Vec<_>, _>>()?;
        let mut is_free = vec![false; n_frames];
        for &i in &free {
            match is_free.get_mut(i as usize) {
                Some(f) if !*f && refs[i as usize] == 0 => *f = true,
                _ => return Err(bad(format!("free list entry {i}"))),
            }
        }
        if free.len() != refs.iter().filter(|&&c| c == 0).count() {
            return Err(bad("free list misses a free frame".into()));
        }
        let fl = layout.frame_len();
        // Allocate every id in order, then fill the live ones.
        let zeros = vec![0u8; fl];
        for _ in 0..n_frames {
            buf.slab.alloc(&zeros)?;
        }
        for (id, &c) in refs.iter().enumerate() {
            if c > 0 {
                let bytes = r.raw(fl)?;
                buf.slab.frame_mut(id as u32).copy_from_slice(bytes);
            }
        }
        r.done()?;
        buf.slab.refs = refs;
        buf.slab.free = free;
        buf.ids = ids;
        buf.inner = inner;
        Ok(buf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn levels_round_trip_exactly() {
        for q in 0..=255u8 {
            assert_eq!(quantize(dequantize(q)), q);
        }
    }

    /// Every 61st `f32` in [0, 1] (about 17 million values), against the bound.
    #[test]
    fn quantization_error_is_within_the_bound() {
        let mut worst = 0.0f32;
        let top = 1.0f32.to_bits();
        let mut b = 0u32;
        while b <= top {
            let x = f32::from_bits(b);
            let e = (dequantize(quantize(x)) - x).abs();
            worst = worst.max(e);
            b += 61;
        }
        for x in [0.0f32, 1.0, 0.5 / 255.0, 254.5 / 255.0] {
            worst = worst.max((dequantize(quantize(x)) - x).abs());
        }
        assert!(worst <= QUANT_ERROR_BOUND, "{worst}");
        // The bound is tight to within the f32 terms: half a level is reached.
        assert!(worst > 1.0 / 510.0 - 1e-6, "{worst}");
    }

    #[test]
    fn bad_pixels_are_named() {
        let mut d = [0u8; 3];
        assert_eq!(quantize_into(&[0.1, 1.5, -1.0], &mut d), Err((1, 1.5)));
        let r = quantize_into(&[0.1, 0.2, f32::NAN], &mut d).unwrap_err();
        assert_eq!(r.0, 2);
        assert!(r.1.is_nan());
        assert_eq!(quantize_into(&[0.0, 1.0, 0.5], &mut d), Ok(()));
    }

    #[test]
    fn slab_frees_and_reuses() {
        let mut s = Slab::new(2);
        let a = s.alloc(&[1, 2]).unwrap();
        let b = s.alloc(&[3, 4]).unwrap();
        s.retain(a);
        s.release(a);
        assert_eq!(s.live(), 2);
        s.release(a);
        assert_eq!(s.live(), 1);
        let c = s.alloc(&[5, 6]).unwrap();
        assert_eq!(c, a);
        assert_eq!(s.frame(c), &[5, 6]);
        assert_eq!(s.frame(b), &[3, 4]);
    }

    #[test]
    fn wrong_batch_shape_is_an_error() {
        let layout = FrameLayout::new(1, 2, 2, 1);
        let mut buf = FrameReplay::new(4, layout, 1).unwrap();
        let o = [0.0f32; 5];
        buf.push(&Transition::new(&o, &[0.0], 1.0, &o, false, false))
            .unwrap();
        let mut b = Batch::new(2, 4, 1);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        assert!(matches!(
            buf.sample_into(&mut b, &mut rng),
            Err(ReplayError::BatchShape { .. })
        ));
    }
}
