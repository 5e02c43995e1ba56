//! End-to-end tests: the real `learner` and `actor` binaries, real shared memory, real physics.
//! Each test has its own run id and directory and a hard timeout, and checks that nothing of
//! its run is left behind.

mod bad_input;
mod evaluation;
mod relay;
mod remote;
mod resilience;
mod rogue;
mod study;
mod train;
mod trajectory;
