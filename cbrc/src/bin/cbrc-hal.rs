//! The `cbrc-hal` process binary: see `cbrc_hal::process`.
fn main() -> std::process::ExitCode {
    cbrc_hal::process::main()
}
