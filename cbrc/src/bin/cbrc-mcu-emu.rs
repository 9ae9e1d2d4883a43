//! The `cbrc-mcu-emu` process binary: see `cbrc_mcu_emu::cli`.
fn main() -> std::process::ExitCode {
    cbrc_mcu_emu::cli::main()
}
