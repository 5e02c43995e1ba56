//! Tracing set-up shared by the `actor` and `learner` binaries.

use std::io::IsTerminal;

/// Log to stderr, human-readable (coloured only on a terminal) or as JSON lines; `RUST_LOG`
/// sets the filter, `info` by default.
pub fn init(json: bool) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal());
    if json {
        builder.json().init();
    } else {
        builder.init();
    }
}
