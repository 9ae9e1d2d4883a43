//! End-to-end tests of cbrc: they start the real binaries (`cbrc`, and from the
//! [stack] issue on the `cbrc-*` processes) under a unique iceoryx2 instance name.
//!
//! The design commands' end-to-end tests live with the binary (`cbrc/tests/`),
//! where Cargo builds it for them. This crate takes the multi-process tests when
//! the processes exist; until then it holds no tests and claims none.
