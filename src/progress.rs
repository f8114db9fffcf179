//! Progress of a batch of runs: indicatif bars on a terminal, one line per parallel run
//! (steps/s, ETA, last evaluation), and plain log lines when stdout is not a terminal.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use kestrel_core::{Callback, Control, EvalRecord};

/// The progress display of a batch of `total` runs.
#[derive(Debug)]
pub struct Progress {
    multi: Option<MultiProgress>,
    total: AtomicUsize,
    done: AtomicUsize,
    quiet: bool,
    lock: Mutex<()>,
}

impl Progress {
    /// Bars if stdout is a terminal, else plain lines.
    pub fn new(total: usize) -> Self {
        if std::io::stdout().is_terminal() {
            Self::with(
                Some(MultiProgress::with_draw_target(ProgressDrawTarget::stdout())),
                total,
                false,
            )
        } else {
            Self::plain(total)
        }
    }

    /// Plain log lines only.
    pub fn plain(total: usize) -> Self {
        Self::with(None, total, false)
    }

    /// Nothing at all (library use, tests).
    pub fn quiet(total: usize) -> Self {
        Self::with(None, total, true)
    }

    fn with(multi: Option<MultiProgress>, total: usize, quiet: bool) -> Self {
        Self {
            multi,
            total: AtomicUsize::new(total),
            done: AtomicUsize::new(0),
            quiet,
            lock: Mutex::new(()),
        }
    }

    /// Sets the number of runs (when it is known only after the display was made).
    pub fn set_total(&self, total: usize) {
        self.total.store(total, Ordering::Relaxed);
    }

    /// Prints a line above the bars (or on its own without them).
    pub fn println(&self, line: &str) {
        if self.quiet {
            return;
        }
        if let Some(m) = &self.multi {
            let _ = m.println(line);
        } else {
            let _guard = self.lock.lock();
            println!("{line}");
        }
    }

    /// The progress of one run of `steps` env steps (0 for an untrained baseline).
    pub fn job(&self, label: String, steps: u64) -> JobProgress<'_> {
        let bar = self.multi.as_ref().map(|m| {
            let bar = m.add(ProgressBar::new(steps.max(1)));
            bar.set_style(
                ProgressStyle::with_template(
                    "{prefix:<28} [{bar:24}] {pos:>8}/{len:8} ETA {eta:>4} {msg}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            bar.set_prefix(label.clone());
            bar.enable_steady_tick(Duration::from_millis(500));
            bar
        });
        JobProgress {
            parent: self,
            bar,
            label,
            steps,
            start: Instant::now(),
            first: None,
            next_log: 0,
            last_eval: String::new(),
        }
    }
}

/// The progress of one run; a training [`Callback`].
#[derive(Debug)]
pub struct JobProgress<'a> {
    parent: &'a Progress,
    bar: Option<ProgressBar>,
    label: String,
    steps: u64,
    start: Instant,
    first: Option<u64>,
    next_log: u64,
    last_eval: String,
}

impl JobProgress<'_> {
    /// A status line for this run (`resuming at step 3000`, `benchmark`).
    pub fn status(&mut self, what: &str) {
        match &self.bar {
            Some(b) => b.set_message(what.to_string()),
            None => self.parent.println(&format!("{}: {what}", self.label)),
        }
    }

    fn rate(&self, step: u64) -> (f64, f64) {
        let done = step.saturating_sub(self.first.unwrap_or(step));
        let secs = self.start.elapsed().as_secs_f64().max(1e-9);
        let rate = done as f64 / secs;
        let eta = if rate > 0.0 {
            self.steps.saturating_sub(step) as f64 / rate
        } else {
            f64::NAN
        };
        (rate, eta)
    }

    /// Ends the run's display with `outcome` (`finished in 12 s`, `failed: ...`).
    pub fn finish(self, outcome: &str) {
        let n = self.parent.done.fetch_add(1, Ordering::Relaxed) + 1;
        let line = format!(
            "[{n}/{}] {}: {outcome} ({:.1} s)",
            self.parent.total.load(Ordering::Relaxed),
            self.label,
            self.start.elapsed().as_secs_f64()
        );
        if let Some(b) = &self.bar {
            b.finish_and_clear();
            if let Some(m) = &self.parent.multi {
                m.remove(b);
            }
        }
        self.parent.println(&line);
    }
}

impl Callback for JobProgress<'_> {
    fn on_step(&mut self, step: u64) -> Control {
        if !step.is_multiple_of(500) {
            return Control::Continue;
        }
        if self.first.is_none() {
            self.first = Some(step.saturating_sub(500));
            self.next_log = step + self.steps / 4;
        }
        if let Some(b) = &self.bar {
            b.set_position(step);
            let (rate, _) = self.rate(step);
            b.set_message(format!("{rate:>7.0} steps/s  {}", self.last_eval));
        } else if step >= self.next_log && step < self.steps {
            self.next_log = step + (self.steps / 4).max(1);
            let (rate, eta) = self.rate(step);
            self.parent.println(&format!(
                "{}: {step}/{} steps, {rate:.0} steps/s, ETA {eta:.0} s{}",
                self.label,
                self.steps,
                if self.last_eval.is_empty() {
                    String::new()
                } else {
                    format!(", {}", self.last_eval)
                }
            ));
        }
        Control::Continue
    }

    fn on_eval(&mut self, r: &EvalRecord) -> Control {
        self.last_eval = match r.success_rate {
            Some(s) => format!(
                "eval return {:.1}, success {:.0}%",
                r.mean_return,
                100.0 * s
            ),
            None => format!("eval return {:.1}", r.mean_return),
        };
        Control::Continue
    }
}
