//! One vocabulary for configs: a [`ConfigError`] that names the field, the value and the
//! rule, the range checks every learner applies ([`positive`], [`unit()`], [`finite`],
//! [`at_least`], [`in_range`]), and [`from_toml`], which reads a config and rejects unknown
//! keys and wrong types with the key's full path and, for text, its line.
//!
//! The learner crates (kestrel-value, kestrel-ac, kestrel-pg) check their configs with these
//! functions only, so that one rule ("a learning rate is finite and > 0") reads and fails
//! the same way in every family.
//!
//! ```
//! use kestrel_core::config::{self, ConfigError};
//!
//! #[derive(Debug, serde::Deserialize)]
//! #[serde(deny_unknown_fields)]
//! struct Net { hidden: Vec<usize> }
//! #[derive(Debug, serde::Deserialize)]
//! #[serde(deny_unknown_fields)]
//! struct Cfg { lr: f32, batch_size: usize, net: Net }
//!
//! let ok: Cfg = config::from_toml("lr = 1e-3\nbatch_size = 64\n[net]\nhidden = [64]\n")?;
//! config::positive("lr", ok.lr)?;
//! assert_eq!(ok.net.hidden, [64]);
//!
//! // A typo deep inside is an error naming the key with its path.
//! let err = config::from_toml::<Cfg>("lr = 1e-3\nbatch_size = 64\n[net]\nhiden = [64]\n").unwrap_err();
//! assert!(err.to_string().contains("net.hiden"), "{err}");
//! // A wrong type names the key and the line.
//! let err = config::from_toml::<Cfg>("lr = 1e-3\nbatch_size = \"big\"\n[net]\nhidden = []\n").unwrap_err();
//! assert!(err.to_string().contains("batch_size") && err.to_string().contains("line 2"), "{err}");
//! // A value out of range names the field, the value and the rule.
//! let err = config::positive("lr", -1.0f32).unwrap_err();
//! assert_eq!(err.to_string(), "invalid config: lr = -1.0 (must be finite and > 0)");
//! # Ok::<(), ConfigError>(())
//! ```

use std::fmt::Debug;

use serde::de::DeserializeOwned;
use thiserror::Error;

/// A config that cannot be used: a value out of range, or TOML that does not describe the
/// config (an unknown key, a wrong type, a syntax error).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// A value out of range.
    #[error("invalid config: {field} = {value} ({reason})")]
    Range {
        /// The field, as it is spelled in the config (a dotted path where it is nested).
        field: &'static str,
        /// The value found, formatted with `Debug`.
        value: String,
        /// What the field requires.
        reason: &'static str,
    },
    /// The TOML does not describe the config.
    #[error("config key `{path}`{}: {message}", line.map_or_else(String::new, |l| format!(" (line {l})")))]
    Parse {
        /// The dotted path of the offending key (`off.batch_size`, `exploration.sigma`);
        /// `.` for the document itself.
        path: String,
        /// The line of the key, when the config was read from text.
        line: Option<usize>,
        /// What is wrong, as serde or the TOML parser says it.
        message: String,
    },
}

impl ConfigError {
    /// A value out of range.
    pub fn range(field: &'static str, value: impl Debug, reason: &'static str) -> Self {
        Self::Range {
            field,
            value: format!("{value:?}"),
            reason,
        }
    }

    /// The field of a [`ConfigError::Range`], or the path of a [`ConfigError::Parse`].
    pub fn field(&self) -> &str {
        match self {
            Self::Range { field, .. } => field,
            Self::Parse { path, .. } => path,
        }
    }
}

/// A float field that must be finite and > 0 (learning rates, standard deviations).
pub fn positive<T>(field: &'static str, v: T) -> Result<(), ConfigError>
where
    T: Into<f64> + Copy + Debug,
{
    let x: f64 = v.into();
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::range(field, v, "must be finite and > 0"))
    }
}

/// A float field that must be finite (NaN and ±inf are rejected).
pub fn finite<T>(field: &'static str, v: T) -> Result<(), ConfigError>
where
    T: Into<f64> + Copy + Debug,
{
    if v.into().is_finite() {
        Ok(())
    } else {
        Err(ConfigError::range(field, v, "must be finite"))
    }
}

/// A float field in `[0, 1]` (discounts, probabilities, GAE λ).
pub fn unit<T>(field: &'static str, v: T) -> Result<(), ConfigError>
where
    T: Into<f64> + Copy + Debug,
{
    if (0.0..=1.0).contains(&v.into()) {
        Ok(())
    } else {
        Err(ConfigError::range(field, v, "must be in [0, 1]"))
    }
}

/// A float field in `(0, 1]` (Polyak rates τ, fractions that may not be zero).
pub fn unit_open<T>(field: &'static str, v: T) -> Result<(), ConfigError>
where
    T: Into<f64> + Copy + Debug,
{
    let x: f64 = v.into();
    if x > 0.0 && x <= 1.0 {
        Ok(())
    } else {
        Err(ConfigError::range(field, v, "must be in (0, 1]"))
    }
}

/// A float field in `[low, high]`; `reason` says the rule in words.
pub fn in_range<T>(
    field: &'static str,
    v: T,
    low: f64,
    high: f64,
    reason: &'static str,
) -> Result<(), ConfigError>
where
    T: Into<f64> + Copy + Debug,
{
    if (low..=high).contains(&v.into()) {
        Ok(())
    } else {
        Err(ConfigError::range(field, v, reason))
    }
}

/// An integer field that must be at least `min` (sizes, counts, intervals).
pub fn at_least<T>(field: &'static str, v: T, min: T) -> Result<(), ConfigError>
where
    T: PartialOrd + Copy + Debug,
{
    if v >= min {
        Ok(())
    } else {
        Err(ConfigError::Range {
            field,
            value: format!("{v:?}"),
            reason: at_least_reason(&format!("{min:?}")),
        })
    }
}

fn at_least_reason(min: &str) -> &'static str {
    match min {
        "0" => "must be >= 0",
        "1" => "must be >= 1",
        "2" => "must be >= 2",
        _ => "is below its minimum",
    }
}

/// Layer sizes: every entry at least 1.
pub fn layer_sizes(field: &'static str, sizes: &[usize]) -> Result<(), ConfigError> {
    if sizes.contains(&0) {
        Err(ConfigError::range(field, sizes, "layer sizes must be >= 1"))
    } else {
        Ok(())
    }
}

/// Reads a config from TOML text. Unknown keys (with `#[serde(deny_unknown_fields)]` on the
/// config's structs, as every Kestrel config has), wrong types and syntax errors are a
/// [`ConfigError::Parse`] naming the key's dotted path and its line.
pub fn from_toml<T: DeserializeOwned>(text: &str) -> Result<T, ConfigError> {
    let de = toml::Deserializer::parse(text).map_err(|e| parse_error(".", &e, text))?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        parse_error(&path, e.inner(), text)
    })
}

/// Reads a config from a TOML value built in memory (for example a preset with a few keys
/// overridden). Errors name the key's dotted path (there is no line to name).
pub fn from_value<T: DeserializeOwned>(value: toml::Value) -> Result<T, ConfigError> {
    serde_path_to_error::deserialize(value).map_err(|e| ConfigError::Parse {
        path: e.path().to_string(),
        line: None,
        message: e.inner().message().trim().to_string(),
    })
}

fn parse_error(path: &str, e: &toml::de::Error, text: &str) -> ConfigError {
    let line = e
        .span()
        .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
    ConfigError::Parse {
        path: path.to_string(),
        line,
        message: e.message().trim().to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    enum Noise {
        Gaussian { sigma: f32 },
        None,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Off {
        gamma: f32,
        batch_size: usize,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Cfg {
        off: Off,
        actor_lr: f32,
        exploration: Noise,
    }

    const GOOD: &str = "actor_lr = 0.001\n\n[off]\ngamma = 0.99\nbatch_size = 64\n\n\
                        [exploration.Gaussian]\nsigma = 0.1\n";

    #[test]
    fn a_good_config_reads() {
        let c: Cfg = from_toml(GOOD).unwrap();
        assert_eq!(c.off.batch_size, 64);
        assert_eq!(c.exploration, Noise::Gaussian { sigma: 0.1 });
    }

    #[test]
    fn unknown_keys_anywhere_are_named_with_their_path() {
        for (text, path) in [
            (format!("actor_lrr = 0.1\n{GOOD}"), "actor_lrr"),
            (GOOD.replace("gamma", "gama"), "off.gama"),
            (GOOD.replace("sigma", "sgima"), "exploration.Gaussian.sgima"),
        ] {
            let err = from_toml::<Cfg>(&text).unwrap_err();
            let ConfigError::Parse { line, .. } = &err else {
                panic!("{err}")
            };
            // Serde names an unknown struct field by its full path; toml names an unknown
            // key of an enum variant's table in the message, with the table's path.
            let (parent, key) = path.rsplit_once('.').unwrap_or(("", path));
            let msg = err.to_string();
            assert!(msg.contains(key) && msg.contains(parent), "{path}: {msg}");
            assert!(line.is_some(), "{err}");
        }
    }

    #[test]
    fn a_wrong_type_names_the_key_and_the_line() {
        let text = GOOD.replace("batch_size = 64", "batch_size = \"big\"");
        let err = from_toml::<Cfg>(&text).unwrap_err();
        assert_eq!(
            err,
            ConfigError::Parse {
                path: "off.batch_size".into(),
                line: Some(5),
                message: "invalid type: string \"big\", expected usize".into()
            },
            "{err}"
        );
        let msg = err.to_string();
        assert!(msg.contains("`off.batch_size` (line 5)"), "{msg}");
    }

    #[test]
    fn from_value_names_the_path() {
        let mut v: toml::Value = toml::from_str(GOOD).unwrap();
        v["off"]
            .as_table_mut()
            .unwrap()
            .insert("bogus".into(), toml::Value::Integer(3));
        let err = from_value::<Cfg>(v).unwrap_err();
        assert!(err.to_string().contains("off.bogus"), "{err}");
    }

    #[test]
    fn range_checks_accept_and_reject_at_their_bounds() {
        assert!(positive("lr", 1e-30f32).is_ok());
        for bad in [0.0f32, -1.0, f32::NAN, f32::INFINITY] {
            assert!(positive("lr", bad).is_err(), "{bad}");
        }
        assert!(unit("gamma", 0.0f32).is_ok() && unit("gamma", 1.0f32).is_ok());
        assert!(unit("gamma", 1.0001f32).is_err() && unit("gamma", f32::NAN).is_err());
        assert!(unit_open("tau", 1.0f32).is_ok() && unit_open("tau", 0.0f32).is_err());
        assert!(finite("x", -3.0f64).is_ok() && finite("x", f64::NEG_INFINITY).is_err());
        assert!(at_least("batch_size", 1usize, 1).is_ok());
        let e = at_least("batch_size", 0usize, 1).unwrap_err();
        assert_eq!(
            e.to_string(),
            "invalid config: batch_size = 0 (must be >= 1)"
        );
        assert_eq!(e.field(), "batch_size");
        assert!(layer_sizes("hidden", &[64, 0]).is_err() && layer_sizes("hidden", &[]).is_ok());
    }
}
