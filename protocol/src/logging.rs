//! Tracing set-up shared by the `actor` and `learner` binaries.

use std::io::IsTerminal;

/// The filter without `RUST_LOG`: our `info`, and only zenoh's errors (its info lines are its
/// session ids; it warns that gossip is off, which remote actors turn off on purpose).
pub const DEFAULT_FILTER: &str = "info,zenoh=error,zenoh_transport=error,zenoh_link_tcp=error";

/// Log to stderr, human-readable (coloured only on a terminal) or as JSON lines; `RUST_LOG`
/// sets the filter, [`DEFAULT_FILTER`] by default.
pub fn init(json: bool) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_FILTER));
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
