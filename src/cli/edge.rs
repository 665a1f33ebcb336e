//! The binary's edge: how lams ends. A user error is one plain line on stderr
//! (`lams: error: …`, its causes after it), a closed stdout ends lams quietly; color-eyre's full
//! report is kept for panics and for `LAMS_LOG=debug`.

use color_eyre::eyre::Report;
use std::io::{IsTerminal, Write};
use std::process::ExitCode;

/// The exit code of a user error (`lams` keeps 1 for every error it reports; clap's own usage
/// errors exit with 2).
pub const ERROR_EXIT: u8 = 1;

/// Ends the program with `result`: 0, or the error on stderr and [`ERROR_EXIT`].
pub fn exit(result: color_eyre::eyre::Result<()>) -> ExitCode {
    let Err(report) = result else {
        return ExitCode::SUCCESS;
    };
    let stderr = std::io::stderr();
    let mut err = stderr.lock();
    if full_report() {
        let _ = writeln!(err, "{report:?}");
    } else {
        let colour = stderr_colour();
        let _ = err.write_all(error_lines(&report, colour).as_bytes());
    }
    ExitCode::from(ERROR_EXIT)
}

/// `LAMS_LOG=debug` (or trace, or any filter naming them) asks for color-eyre's full report.
fn full_report() -> bool {
    std::env::var("LAMS_LOG").is_ok_and(|v| {
        let v = v.to_ascii_lowercase();
        v.contains("debug") || v.contains("trace")
    })
}

/// Colour only on a terminal, and never with `NO_COLOR` set (https://no-color.org).
fn stderr_colour() -> bool {
    std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}

/// `lams: error: …` and a `  caused by: …` line for each cause.
pub fn error_lines(report: &Report, colour: bool) -> String {
    let (on, off) = if colour {
        ("\x1b[1;31m", "\x1b[0m")
    } else {
        ("", "")
    };
    let mut s = format!("lams: {on}error:{off} {report}\n");
    for cause in report.chain().skip(1) {
        s.push_str(&format!("  caused by: {cause}\n"));
    }
    s
}

/// The sub-commands' stdout: a closed pipe (the reader is gone, as with `lams bench | head -1`)
/// ends lams quietly with status 0, as standard tools do; any other failure to write is a
/// user's error line and status [`ERROR_EXIT`], never a panic.
pub struct Stdout;

impl Stdout {
    fn ended(e: &std::io::Error) -> ! {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        let _ = writeln!(
            std::io::stderr(),
            "lams: error: cannot write to stdout: {e}"
        );
        std::process::exit(ERROR_EXIT.into());
    }
}

impl Write for Stdout {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        std::io::stdout().write(buf).or_else(|e| Stdout::ended(&e))
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stdout().flush().or_else(|e| Stdout::ended(&e))
    }
}

/// What `print!` does, through [`Stdout`], flushed so that a closed pipe is seen here and not
/// at exit.
pub fn print(args: std::fmt::Arguments) {
    let mut out = Stdout;
    // Stdout's errors end the program, so these cannot fail.
    let _ = out.write_fmt(args);
    let _ = out.flush();
}
