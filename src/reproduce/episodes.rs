//! Per-episode training metrics: a run's `progress.csv` read back, and the rolling-window
//! curves over training episodes that papers plot (success rate over the last 50
//! episodes, distance flown, steps of the successful episodes).

use std::path::Path;

use kestrel_core::harness::EpisodeRecord;
use serde::{Deserialize, Serialize};

use crate::error::{Error, read_text};

/// What a curve over training episodes shows, each point over the last `window` episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeQuantity {
    /// The fraction of successful episodes.
    Success,
    /// The mean `progress` the env reported at the episode's end.
    Progress,
    /// The mean length of the successful episodes (missing where none succeeded).
    SuccessLength,
    /// The mean undiscounted episode return.
    Return,
}

/// A learning curve over training episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeCurve {
    /// File stem (`success-rolling50`).
    pub key: &'static str,
    /// The y-axis label.
    pub label: &'static str,
    /// What each point is.
    pub quantity: EpisodeQuantity,
    /// The window, in episodes.
    pub window: usize,
}

/// The training episodes a run logged in `progress.csv` (empty if it logged none).
pub fn training_log(dir: &Path) -> Result<Vec<EpisodeRecord>, Error> {
    let path = dir.join("progress.csv");
    if !path.is_file() {
        return Ok(Vec::new());
    }
    let rows = read_text(&path)?.lines().skip(1).count() as u64;
    kestrel_core::checkpoint::read_episode_log(&path, rows).map_err(|e| Error::Run {
        dir: dir.to_path_buf(),
        source: e.into(),
    })
}

/// The value of `q` over `eps` (`None` where it is undefined: no success for
/// [`EpisodeQuantity::SuccessLength`], no reported progress for
/// [`EpisodeQuantity::Progress`]).
pub fn window_value(eps: &[EpisodeRecord], q: EpisodeQuantity) -> Option<f64> {
    if eps.is_empty() {
        return None;
    }
    let n = eps.len() as f64;
    match q {
        EpisodeQuantity::Success => {
            Some(eps.iter().filter(|e| e.success == Some(true)).count() as f64 / n)
        }
        EpisodeQuantity::Progress => {
            let v: Vec<f64> = eps.iter().filter_map(|e| e.progress).collect();
            (!v.is_empty()).then(|| kestrel_core::stats::mean(&v))
        }
        EpisodeQuantity::SuccessLength => {
            let v: Vec<f64> = eps
                .iter()
                .filter(|e| e.success == Some(true))
                .map(|e| e.length as f64)
                .collect();
            (!v.is_empty()).then(|| kestrel_core::stats::mean(&v))
        }
        EpisodeQuantity::Return => {
            let v: Vec<f64> = eps.iter().map(|e| e.ret).collect();
            Some(kestrel_core::stats::mean(&v))
        }
    }
}

/// The curve of `q`: point `i` is [`window_value`] over episodes `max(0, i + 1 − window)
/// ..= i` (a trailing window, shorter at the start).
pub fn rolling(eps: &[EpisodeRecord], q: EpisodeQuantity, window: usize) -> Vec<Option<f64>> {
    let w = window.max(1);
    (0..eps.len())
        .map(|i| window_value(&eps[(i + 1).saturating_sub(w)..=i], q))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(i: u64, success: bool, length: u64, progress: f64) -> EpisodeRecord {
        EpisodeRecord::new(i * 10, i, 0.0, length, Some(success), 0.0).with_progress(Some(progress))
    }

    /// The rolling values equal a brute-force recomputation over each window.
    #[test]
    fn rolling_windows_match_brute_force() {
        let eps: Vec<EpisodeRecord> = (0..9)
            .map(|i| ep(i, i % 3 == 0, 10 + i, i as f64))
            .collect();
        let s = rolling(&eps, EpisodeQuantity::Success, 4);
        // Episodes 0, 3, 6 succeed. Window ending at 5: episodes 2..=5 hold one success.
        assert_eq!(s[5], Some(0.25));
        assert_eq!(s[0], Some(1.0));
        let len = rolling(&eps, EpisodeQuantity::SuccessLength, 2);
        assert_eq!(len[1], Some(10.0));
        assert_eq!(len[2], None, "episodes 1 and 2 failed");
        let p = rolling(&eps, EpisodeQuantity::Progress, 3);
        assert_eq!(p[8], Some((6.0 + 7.0 + 8.0) / 3.0));
        let returns: Vec<EpisodeRecord> = (0..4)
            .map(|i| EpisodeRecord::new(i, i, i as f64 * 2.0, 5, None, 0.0))
            .collect();
        let r = rolling(&returns, EpisodeQuantity::Return, 2);
        assert_eq!(r, vec![Some(0.0), Some(1.0), Some(3.0), Some(5.0)]);
    }
}
