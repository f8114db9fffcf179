//! The collision classifier of docs/papers.md §3 (thesis §4.2, §5.1), static and dynamic:
//! flies the data, trains the Nature CNN with a 2-way head, and prints the test confusion
//! matrix and metrics beside the thesis's, writing `classifier-{static,dynamic}.json` into
//! the output directory.
//!
//! ```text
//! cargo run --release --example collision_classifier -- [--quick] [--by-image] [--seed S] [--epochs N] [--positive-weight W] [--threads T] [--out DIR] [static|dynamic]...
//! ```
//!
//! Without a corridor argument both run. `--quick` is [`ClassifierConfig::quick`] (48 × 48
//! frames, 160 episodes, 8 epochs) instead of the thesis's 150 × 150, 500 episodes, 30 epochs.

use std::path::PathBuf;

use kestrel::classifier::{ClassifierConfig, run};

/// The thesis's test-set figures (§5.1): accuracy, precision, recall, F1.
const PAPER_STATIC: [f64; 4] = [0.993, 0.966, 0.986, 0.976];
const PAPER_DYNAMIC: [f64; 4] = [0.994, 0.979, 0.972, 0.975];

fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let mut quick = false;
    let mut by_image = false;
    let mut seed = None;
    let mut epochs = None;
    let mut weight = None;
    let mut out = PathBuf::from("runs/classifier");
    let mut which = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--quick" => quick = true,
            "--by-image" => by_image = true,
            "--seed" => seed = Some(args.next().ok_or("--seed needs a value")?.parse::<u64>()?),
            "--epochs" => {
                epochs = Some(
                    args.next()
                        .ok_or("--epochs needs a value")?
                        .parse::<usize>()?,
                );
            }
            "--positive-weight" => {
                weight = Some(
                    args.next()
                        .ok_or("--positive-weight needs a value")?
                        .parse::<f32>()?,
                );
            }
            "--threads" => {
                let t = args
                    .next()
                    .ok_or("--threads needs a value")?
                    .parse::<usize>()?;
                if t > 1 {
                    kestrel::nn::set_parallelism(kestrel::nn::Parallelism::Rayon(t));
                }
            }
            "--out" => out = PathBuf::from(args.next().ok_or("--out needs a directory")?),
            "static" => which.push(false),
            "dynamic" => which.push(true),
            other => return Err(format!("unknown argument `{other}`").into()),
        }
    }
    if which.is_empty() {
        which = vec![false, true];
    }
    std::fs::create_dir_all(&out)?;
    for dynamic in which {
        let mut cfg = if quick {
            ClassifierConfig::quick(dynamic)
        } else {
            ClassifierConfig::paper(dynamic)
        };
        if let Some(s) = seed {
            cfg.seed = s;
        }
        if let Some(e) = epochs {
            cfg.epochs = e;
        }
        cfg.by_image = by_image;
        if let Some(w) = weight {
            cfg.positive_weight = w;
        }
        let mut name = match (dynamic, by_image) {
            (false, false) => "static",
            (true, false) => "dynamic",
            (false, true) => "static-by-image",
            (true, true) => "dynamic-by-image",
        }
        .to_string();
        if cfg.positive_weight != 1.0 {
            name = format!("{name}-w{}", cfg.positive_weight);
        }
        let r = run(&cfg)?;
        let c = r.test;
        let [acc, prec, rec] = c.intervals();
        let paper = if dynamic { PAPER_DYNAMIC } else { PAPER_STATIC };
        println!(
            "## {name} corridor ({0}x{0}, seed {1})",
            cfg.resolution, cfg.seed
        );
        for (split, s) in ["train", "validation", "test"].iter().zip(&r.splits) {
            println!(
                "{split}: {} episodes ({} collisions), {} samples, {} positive",
                s.episodes, s.collisions, s.samples, s.positives
            );
        }
        println!(
            "best validation accuracy {:.4} at epoch {} of {}; data {:.0} s, training {:.0} s",
            r.val_accuracy[r.best_epoch - 1],
            r.best_epoch,
            cfg.epochs,
            r.data_seconds,
            r.train_seconds
        );
        println!(
            "confusion (test): TP {} FP {} TN {} FN {}",
            c.tp, c.fp, c.tn, c.fn_
        );
        println!("| metric | ours [95% CI] | thesis |\n|---|---|---|");
        println!(
            "| accuracy | {:.3} [{:.3}, {:.3}] (always \"safe\": {:.3}) | {:.3} |",
            c.accuracy(),
            acc.0,
            acc.1,
            r.test_majority_accuracy,
            paper[0]
        );
        println!(
            "| precision | {:.3} [{:.3}, {:.3}] | {:.3} |",
            c.precision(),
            prec.0,
            prec.1,
            paper[1]
        );
        println!(
            "| recall | {:.3} [{:.3}, {:.3}] | {:.3} |",
            c.recall(),
            rec.0,
            rec.1,
            paper[2]
        );
        println!("| F1 | {:.3} | {:.3} |", c.f1(), paper[3]);
        let path = out.join(format!("classifier-{name}.json"));
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, serde_json::to_string_pretty(&r)?)?;
        std::fs::rename(&tmp, &path)?;
        println!("wrote {}\n", path.display());
    }
    Ok(())
}
