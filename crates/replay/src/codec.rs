//! A compact little-endian binary dump format with a checksum.
//!
//! Layout: magic `KRPL`, format version (u32), kind tag (u8), the payload, then an
//! FNV-1a 64-bit hash of everything before it. Decoders check the hash first, then
//! every length and invariant, so a truncated or bit-flipped dump is an error, never a
//! panic or an inconsistent buffer.

use crate::error::ReplayError;
use crate::nstep::NStep;
use crate::storage::{Meta, ReplayConfig, Storage};

const MAGIC: &[u8; 4] = b"KRPL";
const VERSION: u32 = 1;

pub(crate) const KIND_UNIFORM: u8 = 1;
pub(crate) const KIND_PRIORITIZED: u8 = 2;
pub(crate) const KIND_DUAL: u8 = 3;
pub(crate) const KIND_FRAMES: u8 = 4;

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn corrupt(msg: impl Into<String>) -> ReplayError {
    ReplayError::Corrupt(msg.into())
}

pub(crate) struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    pub(crate) fn new(kind: u8) -> Self {
        let mut w = Self { buf: Vec::new() };
        w.buf.extend_from_slice(MAGIC);
        w.u32(VERSION);
        w.u8(kind);
        w
    }
    /// [`new`](Self::new), reserving `bytes` up front (a large dump then grows once).
    pub(crate) fn with_capacity(kind: u8, bytes: usize) -> Self {
        let mut w = Self {
            buf: Vec::with_capacity(bytes.saturating_add(32)),
        };
        w.buf.extend_from_slice(MAGIC);
        w.u32(VERSION);
        w.u8(kind);
        w
    }
    pub(crate) fn raw(&mut self, v: &[u8]) {
        self.buf.extend_from_slice(v);
    }
    pub(crate) fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub(crate) fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn f32(&mut self, v: f32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn f64(&mut self, v: f64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn usize(&mut self, v: usize) {
        self.u64(v as u64);
    }
    pub(crate) fn bool(&mut self, v: bool) {
        self.u8(u8::from(v));
    }
    pub(crate) fn f32s(&mut self, v: &[f32]) {
        self.buf.reserve(v.len() * 4);
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }
    pub(crate) fn finish(mut self) -> Vec<u8> {
        let h = fnv1a(&self.buf);
        self.u64(h);
        self.buf
    }
}

pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// Checks magic, version, kind and checksum.
    pub(crate) fn new(bytes: &'a [u8], kind: u8) -> Result<Self, ReplayError> {
        if bytes.len() < 4 + 4 + 1 + 8 {
            return Err(corrupt(format!("{} bytes is too short", bytes.len())));
        }
        let (body, tail) = bytes.split_at(bytes.len() - 8);
        let stored = u64::from_le_bytes(tail.try_into().map_err(|_| corrupt("checksum"))?);
        if &body[..4] != MAGIC {
            return Err(corrupt("bad magic (not a kestrel-replay dump)"));
        }
        if fnv1a(body) != stored {
            return Err(corrupt("checksum mismatch"));
        }
        let mut r = Self { buf: body, pos: 4 };
        let v = r.u32()?;
        if v != VERSION {
            return Err(corrupt(format!("format version {v}, expected {VERSION}")));
        }
        let k = r.u8()?;
        if k != kind {
            return Err(corrupt(format!(
                "dump holds buffer kind {k}, expected {kind}"
            )));
        }
        Ok(r)
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], ReplayError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.buf.len());
        let end =
            end.ok_or_else(|| corrupt(format!("unexpected end of dump at byte {}", self.pos)))?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    pub(crate) fn u8(&mut self) -> Result<u8, ReplayError> {
        Ok(self.take(1)?[0])
    }
    pub(crate) fn raw(&mut self, n: usize) -> Result<&'a [u8], ReplayError> {
        self.take(n)
    }
    pub(crate) fn u32(&mut self) -> Result<u32, ReplayError> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().map_err(|_| corrupt("u32"))?,
        ))
    }
    pub(crate) fn u64(&mut self) -> Result<u64, ReplayError> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().map_err(|_| corrupt("u64"))?,
        ))
    }
    pub(crate) fn f32(&mut self) -> Result<f32, ReplayError> {
        Ok(f32::from_le_bytes(
            self.take(4)?.try_into().map_err(|_| corrupt("f32"))?,
        ))
    }
    pub(crate) fn f64(&mut self) -> Result<f64, ReplayError> {
        Ok(f64::from_le_bytes(
            self.take(8)?.try_into().map_err(|_| corrupt("f64"))?,
        ))
    }
    pub(crate) fn usize(&mut self) -> Result<usize, ReplayError> {
        usize::try_from(self.u64()?).map_err(|_| corrupt("size does not fit in usize"))
    }
    pub(crate) fn bool(&mut self) -> Result<bool, ReplayError> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(corrupt(format!("bad bool byte {b}"))),
        }
    }
    /// Reads `n` finite floats into `out`.
    pub(crate) fn f32s_into(&mut self, out: &mut [f32], what: &str) -> Result<(), ReplayError> {
        let bytes = self.take(
            out.len()
                .checked_mul(4)
                .ok_or_else(|| corrupt("length overflow"))?,
        )?;
        for (o, c) in out.iter_mut().zip(bytes.chunks_exact(4)) {
            let v = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            if !v.is_finite() {
                return Err(corrupt(format!("non-finite value in {what}")));
            }
            *o = v;
        }
        Ok(())
    }
    /// Remaining bytes must be checked before allocating `n * size` bytes.
    pub(crate) fn ensure(&self, n: usize, size: usize) -> Result<(), ReplayError> {
        match n.checked_mul(size) {
            Some(b) if b <= self.buf.len() - self.pos => Ok(()),
            _ => Err(corrupt(format!(
                "declared {n} items but the dump is too short"
            ))),
        }
    }
    pub(crate) fn done(&self) -> Result<(), ReplayError> {
        if self.pos == self.buf.len() {
            Ok(())
        } else {
            Err(corrupt(format!(
                "{} trailing bytes",
                self.buf.len() - self.pos
            )))
        }
    }
}

pub(crate) fn write_nstep(w: &mut Writer, n: &NStep) {
    w.usize(n.n_max);
    w.f32(n.gamma);
}

pub(crate) fn read_nstep(r: &mut Reader<'_>) -> Result<NStep, ReplayError> {
    let n = NStep {
        n_max: r.usize()?,
        gamma: r.f32()?,
    };
    n.validate().map_err(|e| corrupt(format!("n-step: {e}")))?;
    Ok(n)
}

/// Per-slot bytes for the `ensure` check: obs + next_obs + action + reward + 2 flags +
/// episode + step + stamp.
fn row_bytes(cfg: &ReplayConfig) -> usize {
    (2 * cfg.obs_dim + cfg.act_dim + 1) * 4 + 2 + 8 + 4 + 8
}

pub(crate) fn write_storage(w: &mut Writer, s: &Storage) {
    let cfg = s.config();
    w.usize(cfg.capacity);
    w.usize(cfg.obs_dim);
    w.usize(cfg.act_dim);
    w.usize(s.len);
    w.usize(s.head);
    w.u64(s.next_stamp);
    w.u64(s.cur_episode);
    w.u32(s.cur_step);
    // The format keeps whole columns (all obs, all next_obs, all actions), whatever the
    // in-memory layout, so dumps from the column-store versions still load.
    let n = s.len;
    for i in 0..n {
        w.f32s(s.obs_of(i));
    }
    for i in 0..n {
        w.f32s(s.next_obs_of(i));
    }
    for i in 0..n {
        w.f32s(s.action_of(i));
    }
    for m in &s.meta[..n] {
        w.f32(m.reward);
    }
    for m in &s.meta[..n] {
        w.bool(m.terminated);
        w.bool(m.truncated);
        w.u64(m.episode);
        w.u32(m.step);
        w.u64(m.stamp);
    }
}

pub(crate) fn read_storage(r: &mut Reader<'_>) -> Result<Storage, ReplayError> {
    let cfg = ReplayConfig::new(r.usize()?, r.usize()?, r.usize()?);
    cfg.validate()
        .map_err(|e| corrupt(format!("config: {e}")))?;
    let len = r.usize()?;
    let head = r.usize()?;
    if len > cfg.capacity {
        return Err(corrupt(format!("len {len} > capacity {}", cfg.capacity)));
    }
    if (len < cfg.capacity && head != len) || head >= cfg.capacity {
        return Err(corrupt(format!("head {head} inconsistent with len {len}")));
    }
    let next_stamp = r.u64()?;
    let cur_episode = r.u64()?;
    let cur_step = r.u32()?;
    r.ensure(len, row_bytes(&cfg))?;
    // Capacity is only reserved (not touched) by `Storage::new`, and a reservation
    // that cannot be satisfied is an error, so a forged header cannot abort the process.
    let mut s = Storage::new(cfg)?;
    let (od, ad) = (cfg.obs_dim, cfg.act_dim);
    s.meta.resize(len, Meta::default());
    s.grow_to(len);
    for i in 0..len {
        r.f32s_into(&mut s.record_mut(i)[..od], "obs")?;
    }
    for i in 0..len {
        r.f32s_into(&mut s.record_mut(i)[od + ad..], "next_obs")?;
    }
    for i in 0..len {
        r.f32s_into(&mut s.record_mut(i)[od..od + ad], "actions")?;
    }
    let mut rewards = vec![0.0f32; len];
    r.f32s_into(&mut rewards, "rewards")?;
    for (i, &reward) in rewards.iter().enumerate() {
        let m = Meta {
            reward,
            terminated: r.bool()?,
            truncated: r.bool()?,
            episode: r.u64()?,
            step: r.u32()?,
            stamp: r.u64()?,
        };
        s.put_meta(i, m);
        if m.stamp >= next_stamp {
            return Err(corrupt(format!(
                "slot {i}: stamp {} from the future",
                m.stamp
            )));
        }
    }
    if next_stamp < len as u64 {
        return Err(corrupt("fewer pushes than stored rows"));
    }
    s.len = len;
    s.head = head;
    s.next_stamp = next_stamp;
    s.cur_episode = cur_episode;
    s.cur_step = cur_step;
    Ok(s)
}
