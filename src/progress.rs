//! Progress of long CLI work on stderr: an `indicatif` bar when stderr is a terminal, else a
//! plain line every tenth of the work (at most one a second, at least one every 10 s);
//! nothing when quiet. Never part of the results, which go to stdout or files.

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// A progress report over `total` steps (or an open-ended spinner when `total` is 0).
pub struct Progress {
    kind: Kind,
}

enum Kind {
    Quiet,
    Bar(ProgressBar),
    Plain(Mutex<Plain>),
}

struct Plain {
    label: String,
    total: u64,
    done: u64,
    start: Instant,
    last: Instant,
    last_tenth: u64,
}

impl Progress {
    /// A report of `label` over `total` steps; silent when `quiet`.
    pub fn new(label: &str, total: u64, quiet: bool) -> Self {
        let kind = if quiet {
            Kind::Quiet
        } else if std::io::stderr().is_terminal() {
            let bar = if total == 0 {
                let b = ProgressBar::new_spinner();
                b.set_style(
                    ProgressStyle::with_template("{spinner} {msg} {elapsed}")
                        .unwrap_or(ProgressStyle::default_spinner()),
                );
                b.enable_steady_tick(Duration::from_millis(250));
                b
            } else {
                let b = ProgressBar::new(total);
                let t = "{msg} [{bar:30}] {pos}/{len} {elapsed} (eta {eta})";
                b.set_style(
                    ProgressStyle::with_template(t).unwrap_or(ProgressStyle::default_bar()).progress_chars("=> "),
                );
                b
            };
            bar.set_message(label.to_string());
            Kind::Bar(bar)
        } else {
            let now = Instant::now();
            let p = Plain { label: label.to_string(), total, done: 0, start: now, last: now, last_tenth: 0 };
            line(&format!("{label}: started{}", if total > 0 { format!(", {total} steps") } else { String::new() }));
            Kind::Plain(Mutex::new(p))
        };
        Progress { kind }
    }

    /// Silent.
    pub fn quiet() -> Self {
        Progress { kind: Kind::Quiet }
    }

    /// One more step done.
    pub fn inc(&self) {
        match &self.kind {
            Kind::Quiet => {}
            Kind::Bar(b) => b.inc(1),
            Kind::Plain(p) => {
                let Ok(mut p) = p.lock() else { return };
                p.done += 1;
                let tenth = (p.done * 10).checked_div(p.total).unwrap_or(0);
                let now = Instant::now();
                let since = now.duration_since(p.last);
                if (tenth > p.last_tenth && p.done < p.total && since >= Duration::from_secs(1))
                    || since >= Duration::from_secs(10)
                {
                    p.last_tenth = tenth;
                    p.last = now;
                    let of = if p.total > 0 { format!("/{}", p.total) } else { String::new() };
                    line(&format!("{}: {}{of} ({:.0} s)", p.label, p.done, p.start.elapsed().as_secs_f64()));
                }
            }
        }
    }

    /// Runs `f` (which writes to the terminal) with the bar hidden, so lines and bar don't mix.
    pub fn suspend<R>(&self, f: impl FnOnce() -> R) -> R {
        match &self.kind {
            Kind::Bar(b) => b.suspend(f),
            _ => f(),
        }
    }

    /// The work is over: clears the bar, or prints the closing line.
    pub fn finish(&self) {
        match &self.kind {
            Kind::Quiet => {}
            Kind::Bar(b) => b.finish_and_clear(),
            Kind::Plain(p) => {
                let Ok(p) = p.lock() else { return };
                let of = if p.total > 0 { format!(" {}/{}", p.done, p.total) } else { String::new() };
                line(&format!("{}: done{of} in {:.1} s", p.label, p.start.elapsed().as_secs_f64()));
            }
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if let Kind::Bar(b) = &self.kind {
            b.finish_and_clear();
        }
    }
}

/// One line on stderr; a closed stderr is ignored (progress is not worth failing for).
fn line(s: &str) {
    let _ = writeln!(std::io::stderr().lock(), "{s}");
}
