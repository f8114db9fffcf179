//! The collision-classifier dataset of docs/papers.md §3 (thesis §4.2): fly episodes, keep every
//! depth frame, and label the last `k` frames before a collision `1` (the rest `0`; thesis
//! `k = 3`).
//!
//! ## File format (`.kcds`, little-endian)
//!
//! ```text
//! magic  b"KCDS"   version u32 = 1
//! width u32   height u32   channels u32   count u64
//! count records: label u8, then width·height·channels u8 depth levels (0 = 0 m, 255 = range)
//! ```
//!
//! A file shorter or longer than its header says is an error, so a truncated download or an
//! interrupted write is caught. [`CollisionDataset::manifest`] gives a small TOML text describing
//! a file (written next to it by [`CollisionDataset::write_files`]).

use std::io::{Read, Write};
use std::path::Path;

use kestrel_core::{Env, KRng, SeedStream};
use rand::Rng;

use crate::corridor::{CorridorStatic, DISCRETE_ACTIONS};
use crate::error::CorridorError;
use crate::scripted::corridor_gap_action;

const MAGIC: &[u8; 4] = b"KCDS";
const VERSION: u32 = 1;
const HEADER: usize = 4 + 4 + 4 + 4 + 4 + 8;

/// Labelled depth frames, quantized to 8 bits.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CollisionDataset {
    /// Frame width.
    pub width: usize,
    /// Frame height.
    pub height: usize,
    /// Frames per sample (1 static, 3 stacked).
    pub channels: usize,
    /// `len × width·height·channels` depth levels.
    pub frames: Vec<u8>,
    /// One label per sample: 1 = within the last `k` frames before a collision.
    pub labels: Vec<u8>,
}

/// How [`generate_static`] flew.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GenerationReport {
    /// Episodes flown.
    pub episodes: usize,
    /// Episodes that ended in a collision.
    pub collisions: usize,
    /// Frames labelled 1.
    pub positives: usize,
}

impl CollisionDataset {
    /// An empty dataset of the given frame size.
    pub fn new(width: usize, height: usize, channels: usize) -> Self {
        Self {
            width,
            height,
            channels,
            frames: vec![],
            labels: vec![],
        }
    }

    /// Values per sample.
    pub fn sample_len(&self) -> usize {
        self.width * self.height * self.channels
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// True if there are no samples.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// Appends a sample of normalized depth values in `[0, 1]`.
    pub fn push(&mut self, depth: &[f32], label: bool) -> Result<(), CorridorError> {
        if depth.len() != self.sample_len() {
            return Err(CorridorError::Dataset(format!(
                "sample has {} values, expected {}",
                depth.len(),
                self.sample_len()
            )));
        }
        self.frames.extend(depth.iter().map(|&v| {
            if v.is_nan() {
                255
            } else {
                (v.clamp(0.0, 1.0) * 255.0).round() as u8
            }
        }));
        self.labels.push(u8::from(label));
        Ok(())
    }

    /// Sample `i` as depth levels, with its label.
    pub fn sample(&self, i: usize) -> Option<(&[u8], u8)> {
        let n = self.sample_len();
        Some((self.frames.get(i * n..(i + 1) * n)?, *self.labels.get(i)?))
    }

    /// Writes the binary file.
    pub fn write<W: Write>(&self, mut w: W) -> Result<(), CorridorError> {
        w.write_all(MAGIC)?;
        w.write_all(&VERSION.to_le_bytes())?;
        for v in [self.width, self.height, self.channels] {
            w.write_all(&(v as u32).to_le_bytes())?;
        }
        w.write_all(&(self.len() as u64).to_le_bytes())?;
        let n = self.sample_len();
        for (i, &label) in self.labels.iter().enumerate() {
            w.write_all(&[label])?;
            w.write_all(&self.frames[i * n..(i + 1) * n])?;
        }
        Ok(())
    }

    /// Reads a binary file, checking its magic, version and exact length.
    pub fn read<R: Read>(mut r: R) -> Result<Self, CorridorError> {
        let mut bytes = vec![];
        r.read_to_end(&mut bytes)?;
        Self::from_bytes(&bytes)
    }

    /// Parses the bytes of a binary file.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, CorridorError> {
        if bytes.len() < HEADER {
            return Err(CorridorError::Dataset(format!(
                "file has {} bytes, shorter than the {HEADER}-byte header",
                bytes.len()
            )));
        }
        if &bytes[..4] != MAGIC {
            return Err(CorridorError::Dataset("bad magic: not a KCDS file".into()));
        }
        let u32_at =
            |o: usize| u32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let version = u32_at(4);
        if version != VERSION {
            return Err(CorridorError::Dataset(format!(
                "unsupported version {version} (expected {VERSION})"
            )));
        }
        let (width, height, channels) =
            (u32_at(8) as usize, u32_at(12) as usize, u32_at(16) as usize);
        let mut c = [0u8; 8];
        c.copy_from_slice(&bytes[20..28]);
        let count = u64::from_le_bytes(c);
        let n = (width as u64)
            .checked_mul(height as u64)
            .and_then(|v| v.checked_mul(channels as u64))
            .ok_or_else(|| CorridorError::Dataset("frame size overflows".into()))?;
        let expected = count
            .checked_mul(n + 1)
            .and_then(|v| v.checked_add(HEADER as u64))
            .ok_or_else(|| CorridorError::Dataset("sample count overflows".into()))?;
        if bytes.len() as u64 != expected {
            return Err(CorridorError::Dataset(format!(
                "file has {} bytes but its header ({count} samples of {width}x{height}x{channels}) needs {expected}: truncated or corrupt",
                bytes.len()
            )));
        }
        let n = n as usize;
        let count = count as usize;
        let mut out = Self::new(width, height, channels);
        out.frames.reserve(count * n);
        out.labels.reserve(count);
        for rec in bytes[HEADER..].chunks_exact(n + 1) {
            if rec[0] > 1 {
                return Err(CorridorError::Dataset(format!(
                    "label {} is not 0 or 1",
                    rec[0]
                )));
            }
            out.labels.push(rec[0]);
            out.frames.extend_from_slice(&rec[1..]);
        }
        Ok(out)
    }

    /// A TOML manifest describing the dataset.
    pub fn manifest(&self, file: &str, k: usize, report: &GenerationReport, seed: u64) -> String {
        format!(
            "# kestrel-corridor collision dataset (docs/papers.md §3)\nformat = \"KCDS\"\nversion = {VERSION}\nfile = \"{file}\"\nwidth = {}\nheight = {}\nchannels = {}\nsamples = {}\npositives = {}\nk = {k}\nepisodes = {}\ncollisions = {}\nseed = {seed}\nencoding = \"u8 depth level, 0 = 0 m, 255 = camera range\"\n",
            self.width,
            self.height,
            self.channels,
            self.len(),
            report.positives,
            report.episodes,
            report.collisions,
        )
    }

    /// Writes `<stem>.kcds` and `<stem>.manifest.toml` into `dir`.
    pub fn write_files(
        &self,
        dir: &Path,
        stem: &str,
        k: usize,
        report: &GenerationReport,
        seed: u64,
    ) -> Result<(), CorridorError> {
        let file = format!("{stem}.kcds");
        let mut buf = vec![];
        self.write(&mut buf)?;
        std::fs::write(dir.join(&file), buf)?;
        std::fs::write(
            dir.join(format!("{stem}.manifest.toml")),
            self.manifest(&file, k, report, seed),
        )?;
        Ok(())
    }
}

/// Flies `episodes` episodes of `env` with a noisy gap pilot (the pilot's action with
/// probability `1 − noise`, else a reckless one: forward half the time, otherwise a uniformly
/// random action), and labels the last `k` frames of
/// every episode that ends in a collision. Every frame is kept: the reset frame and each step's.
pub fn generate_static(
    env: &mut CorridorStatic,
    episodes: usize,
    k: usize,
    noise: f64,
    seed: u64,
) -> Result<(CollisionDataset, GenerationReport), CorridorError> {
    let cam = env.config().camera;
    let pilot = |env: &CorridorStatic, rng: &mut KRng| {
        if rng.random::<f64>() < noise {
            // Reckless: forward half the time, otherwise any action.
            if rng.random::<bool>() {
                0
            } else {
                rng.random_range(0..DISCRETE_ACTIONS)
            }
        } else {
            corridor_gap_action(env)
        }
    };
    generate(
        env,
        (cam.width, cam.height, 1),
        episodes,
        k,
        noise,
        seed,
        pilot,
    )
}

/// The dynamic corridor's dataset (three stacked frames per sample, thesis §4.2): flies
/// `episodes` episodes of `env` forward, as the thesis's data collection did, with a
/// uniformly random action instead with probability `noise`, and labels the last `k`
/// samples of every episode that ends in a collision. Every observation is kept: the reset
/// stack and each step's.
pub fn generate_dynamic(
    env: &mut crate::dynamic::CorridorDynamic,
    episodes: usize,
    k: usize,
    noise: f64,
    seed: u64,
) -> Result<(CollisionDataset, GenerationReport), CorridorError> {
    let cam = env.config().base.camera;
    let pilot = |_: &crate::dynamic::CorridorDynamic, rng: &mut KRng| {
        if rng.random::<f64>() < noise {
            rng.random_range(0..DISCRETE_ACTIONS)
        } else {
            0
        }
    };
    generate(
        env,
        (cam.width, cam.height, 3),
        episodes,
        k,
        noise,
        seed,
        pilot,
    )
}

/// The shared flight loop of [`generate_static`] and [`generate_dynamic`]: `pilot` picks
/// each action (from the stream `"dataset-policy"` of `seed`); each sample is the first
/// `channels` frames of the observation.
fn generate<E: Env<Obs = Vec<f32>, Action = usize>>(
    env: &mut E,
    (width, height, channels): (usize, usize, usize),
    episodes: usize,
    k: usize,
    noise: f64,
    seed: u64,
    mut pilot: impl FnMut(&E, &mut KRng) -> usize,
) -> Result<(CollisionDataset, GenerationReport), CorridorError> {
    if !(0.0..=1.0).contains(&noise) {
        return Err(CorridorError::Config {
            what: "noise",
            requirement: "in [0, 1]",
            value: noise,
        });
    }
    let n_img = channels * width * height;
    let mut data = CollisionDataset::new(width, height, channels);
    let streams = SeedStream::new(seed);
    let mut rng: KRng = streams.rng("dataset-policy");
    let mut report = GenerationReport {
        episodes,
        collisions: 0,
        positives: 0,
    };
    let env_err = |e: kestrel_core::EnvError| CorridorError::Dataset(e.to_string());
    for ep in 0..episodes {
        let (obs, _) = env
            .reset(Some(streams.index(ep as u64).root()))
            .map_err(env_err)?;
        let mut frames: Vec<Vec<f32>> = vec![obs[..n_img].to_vec()];
        let collided = loop {
            let a = pilot(env, &mut rng);
            let s = env.step(&a).map_err(env_err)?;
            frames.push(s.obs[..n_img].to_vec());
            if s.done() {
                break s.info.flag("collision") == Some(true);
            }
        };
        label_episode(&frames, collided, k, &mut data, &mut report)?;
    }
    Ok((data, report))
}

/// Pushes one episode's samples, the last `k` labelled 1 if it ended in a collision.
fn label_episode(
    frames: &[Vec<f32>],
    collided: bool,
    k: usize,
    data: &mut CollisionDataset,
    report: &mut GenerationReport,
) -> Result<(), CorridorError> {
    let n = frames.len();
    let first_pos = if collided { n.saturating_sub(k) } else { n };
    for (i, f) in frames.iter().enumerate() {
        data.push(f, i >= first_pos)?;
    }
    if collided {
        report.collisions += 1;
        report.positives += n - first_pos;
    }
    Ok(())
}
