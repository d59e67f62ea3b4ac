//! The `kpbev` subcommands, one module each holding its arguments and its `run` (the layout
//! of tract's `cli`). Results go to stdout through [`Ctx::out`] with `writeln!`, so that a
//! closed pipe is an error that `main` ends quietly on; progress and chatter go to stderr
//! and `--quiet` silences them.

pub mod bench;
pub mod demo;
pub mod detect;
pub mod eval;
pub mod model;
pub mod render;
pub mod sim;

use std::fmt::Display;
use std::io::{self, Write};
use std::ops::Range;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use kpbev::progress::Progress;

#[derive(Parser)]
#[command(name = "kpbev", version, about = "Radar object detection with the KPPillarsBEV family")]
#[command(after_help = "Example:\n  kpbev demo --out-dir demo-out")]
pub struct Cli {
    /// No progress and no chatter on stderr (results are still printed and written).
    #[arg(long, short, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub cmd: Cmd,
}

#[derive(Subcommand)]
pub enum Cmd {
    Model(model::Args),
    Demo(demo::Args),
    Detect(detect::Args),
    Render(render::Args),
    Eval(eval::Args),
    Bench(bench::Args),
    Sim(sim::Args),
}

/// What every subcommand gets: where results and chatter go.
pub struct Ctx {
    pub quiet: bool,
}

impl Ctx {
    /// Stdout, locked, for results.
    pub fn out(&self) -> io::StdoutLock<'static> {
        io::stdout().lock()
    }

    /// One line of chatter on stderr (nothing when quiet; a closed stderr is ignored).
    pub fn note(&self, msg: impl Display) {
        if !self.quiet {
            let _ = writeln!(io::stderr().lock(), "{msg}");
        }
    }

    /// Progress over `total` steps (a spinner for 0).
    pub fn progress(&self, label: &str, total: u64) -> Progress {
        Progress::new(label, total, self.quiet)
    }
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    let ctx = Ctx { quiet: cli.quiet };
    match cli.cmd {
        Cmd::Model(a) => model::run(a, &ctx),
        Cmd::Demo(a) => demo::run(a, &ctx),
        Cmd::Detect(a) => detect::run(a, &ctx),
        Cmd::Render(a) => render::run(a, &ctx),
        Cmd::Eval(a) => eval::run(a, &ctx),
        Cmd::Bench(a) => bench::run(a, &ctx),
        Cmd::Sim(a) => sim::run(a, &ctx),
    }
}

/// Whether `e` is a write into a closed pipe (`kpbev ... | head`): not worth a message.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.downcast_ref::<io::Error>().is_some_and(|e| e.kind() == io::ErrorKind::BrokenPipe))
}

/// A result whose error is a message (the library's `String`s) as an `anyhow` result, to add
/// context to. The core's `kpbev_core::Error` is an `Error` type itself and needs no
/// conversion: `?` and `.context(..)` take it as it is.
pub trait Msg<T> {
    fn msg(self) -> Result<T>;
}

impl<T> Msg<T> for std::result::Result<T, String> {
    fn msg(self) -> Result<T> {
        self.map_err(anyhow::Error::msg)
    }
}

/// A frame range `A..B` (B exclusive, not empty).
pub fn parse_range(s: &str) -> Result<Range<u32>> {
    let (a, b) = s.split_once("..").with_context(|| format!("frame range {s:?} is not A..B"))?;
    let a: u32 = a.parse().with_context(|| format!("bad frame {a:?} in {s:?}"))?;
    let b: u32 = b.parse().with_context(|| format!("bad frame {b:?} in {s:?}"))?;
    if b <= a {
        bail!("empty frame range {s:?}");
    }
    Ok(a..b)
}

/// Reads a file, naming it on failure.
pub fn read(path: &std::path::Path) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("reading {}", path.display()))
}

/// Writes a file, naming it on failure.
pub fn write(path: &std::path::Path, bytes: impl AsRef<[u8]>) -> Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}
