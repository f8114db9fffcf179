//! Checkpoints in safetensors, with PyTorch `state_dict` names and layouts.
//!
//! A [`Checkpoint`] is a set of named f32 tensors plus string metadata. Networks go in with
//! [`Checkpoint::add_params`] under a prefix (`""` for a file that loads straight into a
//! `torch.nn.Sequential` via `model.load_state_dict(safetensors.torch.load_file(path))`), Adam
//! state with [`Checkpoint::add_adam`] (first and second moments as tensors, step count and
//! hyper-parameters as metadata), so that training resumes bit-exactly.

use std::collections::{BTreeMap, HashMap};
use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::error::{NnError, Result};
use crate::optim::{Adam, AdamConfig};
use crate::params::Parameters;
use crate::tensor::Tensor;

/// Named tensors and metadata, read from or written to one safetensors file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Checkpoint {
    tensors: BTreeMap<String, Tensor>,
    metadata: BTreeMap<String, String>,
}

fn io_err(path: &Path, source: std::io::Error) -> NnError {
    NnError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl Checkpoint {
    /// An empty checkpoint.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds (or replaces) a tensor.
    pub fn insert(&mut self, name: impl Into<String>, tensor: Tensor) {
        self.tensors.insert(name.into(), tensor);
    }

    /// The tensor called `name`.
    pub fn tensor(&self, name: &str) -> Option<&Tensor> {
        self.tensors.get(name)
    }

    /// All tensor names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// Sets a metadata entry (stored in the safetensors header's `__metadata__`).
    pub fn set_metadata(&mut self, key: impl Into<String>, value: impl Into<String>) {
        self.metadata.insert(key.into(), value.into());
    }

    /// A metadata entry.
    pub fn metadata(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }

    /// Adds every parameter of `net` as `{prefix}{name}` (e.g. `actor.0.weight`).
    /// Errors if a name is already present.
    pub fn add_params(&mut self, prefix: &str, net: &(impl Parameters + ?Sized)) -> Result<()> {
        for (name, p) in net.param_names().into_iter().zip(net.params()) {
            let key = format!("{prefix}{name}");
            if self.tensors.contains_key(&key) {
                return Err(NnError::InvalidArgument(format!(
                    "checkpoint already has a tensor named `{key}`"
                )));
            }
            self.tensors.insert(key, p.value.clone());
        }
        Ok(())
    }

    /// Copies `{prefix}{name}` into each parameter of `net`. Every tensor must be present with
    /// the parameter's exact shape; on any error `net` is left unchanged.
    pub fn restore_params(&self, prefix: &str, net: &mut (impl Parameters + ?Sized)) -> Result<()> {
        let names = net.param_names();
        let mut found = Vec::with_capacity(names.len());
        for (name, p) in names.iter().zip(net.params()) {
            let key = format!("{prefix}{name}");
            let t = self.get_shaped(&key, p.value.shape())?;
            found.push(t);
        }
        for (p, t) in net.params_mut().into_iter().zip(found) {
            p.value.data_mut().copy_from_slice(t.data());
        }
        Ok(())
    }

    fn get_shaped(&self, key: &str, shape: &[usize]) -> Result<&Tensor> {
        let t = self
            .tensors
            .get(key)
            .ok_or_else(|| NnError::MissingTensor {
                name: key.to_string(),
            })?;
        if t.shape() != shape {
            return Err(NnError::TensorShape {
                name: key.to_string(),
                expected: shape.to_vec(),
                found: t.shape().to_vec(),
            });
        }
        Ok(t)
    }

    /// Adds Adam's state: `{prefix}exp_avg.{param}` and `{prefix}exp_avg_sq.{param}` tensors, and
    /// metadata `{prefix}step` and `{prefix}config` (JSON).
    pub fn add_adam(&mut self, prefix: &str, adam: &Adam) -> Result<()> {
        for (i, name) in adam.names.iter().enumerate() {
            for (kind, data) in [("exp_avg", &adam.m[i]), ("exp_avg_sq", &adam.v[i])] {
                let key = format!("{prefix}{kind}.{name}");
                if self.tensors.contains_key(&key) {
                    return Err(NnError::InvalidArgument(format!(
                        "checkpoint already has a tensor named `{key}`"
                    )));
                }
                self.tensors
                    .insert(key, Tensor::from_slice(&adam.shapes[i], data)?);
            }
        }
        self.set_metadata(format!("{prefix}step"), adam.step.to_string());
        let cfg = serde_json::to_string(adam.config()).map_err(|e| NnError::Metadata {
            key: format!("{prefix}config"),
            problem: e.to_string(),
        })?;
        self.set_metadata(format!("{prefix}config"), cfg);
        Ok(())
    }

    /// Restores Adam's moments, step count and hyper-parameters written by
    /// [`Checkpoint::add_adam`]. On any error `adam` is left unchanged.
    pub fn restore_adam(&self, prefix: &str, adam: &mut Adam) -> Result<()> {
        let step_key = format!("{prefix}step");
        let step = self
            .metadata(&step_key)
            .ok_or_else(|| NnError::Metadata {
                key: step_key.clone(),
                problem: "missing".into(),
            })?
            .parse::<u64>()
            .map_err(|e| NnError::Metadata {
                key: step_key.clone(),
                problem: e.to_string(),
            })?;
        let cfg_key = format!("{prefix}config");
        let cfg: AdamConfig =
            serde_json::from_str(self.metadata(&cfg_key).ok_or_else(|| NnError::Metadata {
                key: cfg_key.clone(),
                problem: "missing".into(),
            })?)
            .map_err(|e| NnError::Metadata {
                key: cfg_key.clone(),
                problem: e.to_string(),
            })?;
        let mut m = Vec::with_capacity(adam.names.len());
        let mut v = Vec::with_capacity(adam.names.len());
        for (name, shape) in adam.names.iter().zip(&adam.shapes) {
            m.push(
                self.get_shaped(&format!("{prefix}exp_avg.{name}"), shape)?
                    .data()
                    .to_vec(),
            );
            v.push(
                self.get_shaped(&format!("{prefix}exp_avg_sq.{name}"), shape)?
                    .data()
                    .to_vec(),
            );
        }
        let mut fresh = Adam::new(cfg, &NoParams)?;
        fresh.names = std::mem::take(&mut adam.names);
        fresh.shapes = std::mem::take(&mut adam.shapes);
        fresh.m = m;
        fresh.v = v;
        fresh.step = step;
        *adam = fresh;
        Ok(())
    }

    /// Serializes to safetensors bytes (tensors little-endian F32, sorted by name).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = self
            .tensors
            .iter()
            .map(|(k, t)| {
                let mut b = Vec::with_capacity(t.len() * 4);
                for v in t.data() {
                    b.extend_from_slice(&v.to_le_bytes());
                }
                (k.clone(), b, t.shape().to_vec())
            })
            .collect();
        let mut views = Vec::with_capacity(bytes.len());
        for (k, b, s) in &bytes {
            let view = TensorView::new(Dtype::F32, s.clone(), b)
                .map_err(|e| NnError::CorruptCheckpoint(format!("tensor `{k}`: {e}")))?;
            views.push((k.as_str(), view));
        }
        let meta: HashMap<String, String> = self
            .metadata
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        let meta = if meta.is_empty() { None } else { Some(meta) };
        safetensors::serialize(views, meta).map_err(|e| NnError::CorruptCheckpoint(e.to_string()))
    }

    /// Parses safetensors bytes. Every tensor must be F32. Never panics on bad bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| NnError::CorruptCheckpoint(e.to_string()))?;
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|e| NnError::CorruptCheckpoint(e.to_string()))?;
        let mut ck = Checkpoint::new();
        if let Some(m) = header.metadata() {
            for (k, v) in m {
                ck.metadata.insert(k.clone(), v.clone());
            }
        }
        for (name, view) in st.tensors() {
            if view.dtype() != Dtype::F32 {
                return Err(NnError::TensorDtype {
                    name,
                    found: format!("{:?}", view.dtype()),
                });
            }
            let shape = view.shape().to_vec();
            let data: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            let t = Tensor::from_vec(&shape, data).map_err(|_| {
                NnError::CorruptCheckpoint(format!(
                    "tensor `{name}`: data length does not match shape {shape:?}"
                ))
            })?;
            ck.tensors.insert(name, t);
        }
        Ok(ck)
    }

    /// Writes the checkpoint atomically: to a temporary file in the same directory, fsync,
    /// then rename over `path` (so a crash never leaves a half-written checkpoint).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let bytes = self.to_bytes()?;
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let file_name = path.file_name().ok_or_else(|| {
            NnError::InvalidArgument(format!("{}: not a file path", path.display()))
        })?;
        let tmp = dir.join(format!(
            ".{}.tmp-{}",
            file_name.to_string_lossy(),
            std::process::id()
        ));
        let write = || -> std::io::Result<()> {
            let mut f = File::create(&tmp)?;
            f.write_all(&bytes)?;
            f.sync_all()?;
            drop(f);
            fs::rename(&tmp, path)?;
            // Best effort: make the rename itself durable.
            if let Ok(d) = File::open(&dir) {
                let _ = d.sync_all();
            }
            Ok(())
        };
        write().map_err(|e| {
            let _ = fs::remove_file(&tmp);
            io_err(path, e)
        })
    }

    /// Reads a checkpoint written by [`Checkpoint::save`] (or any safetensors file of F32
    /// tensors).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let bytes = fs::read(path).map_err(|e| io_err(path, e))?;
        Self::from_bytes(&bytes)
    }
}

/// An empty parameter set (for building an optimizer shell).
struct NoParams;

impl Parameters for NoParams {
    fn params(&self) -> Vec<&crate::params::Param> {
        Vec::new()
    }
    fn params_mut(&mut self) -> Vec<&mut crate::params::Param> {
        Vec::new()
    }
    fn param_names(&self) -> Vec<String> {
        Vec::new()
    }
}
