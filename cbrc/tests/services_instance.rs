//! `cbrc services install` takes its instance as every other command does: `--instance`, else
//! `$CBRC_INSTANCE`, else `crane0` (tester's finding, 2026-12-28: it defaulted to `crane0`
//! whatever `CBRC_INSTANCE` said).

use std::path::{Path, PathBuf};
use std::process::Command;

/// A `cbrc` of its own in `dir/bin` (a hard link, else a copy) with empty stand-ins for the
/// process binaries beside it: `services install` only checks that they exist.
fn cbrc_in(dir: &Path) -> PathBuf {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let cbrc = bin.join("cbrc");
    if std::fs::hard_link(env!("CARGO_BIN_EXE_cbrc"), &cbrc).is_err() {
        std::fs::copy(env!("CARGO_BIN_EXE_cbrc"), &cbrc).unwrap();
    }
    for n in ["cbrc-hal", "cbrc-estimator", "cbrc-planner", "cbrc-recorder"] {
        std::fs::write(bin.join(n), b"").unwrap();
    }
    cbrc
}

fn install(cbrc: &Path, units: &Path, env: Option<&str>, extra: &[&str]) -> std::process::Output {
    let mut cmd = Command::new(cbrc);
    cmd.args(["services", "install", "--dir", units.to_str().unwrap()]).args(extra);
    match env {
        Some(i) => cmd.env("CBRC_INSTANCE", i),
        None => cmd.env_remove("CBRC_INSTANCE"),
    };
    cmd.output().unwrap()
}

#[test]
fn services_install_follows_cbrc_instance_like_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let cbrc = cbrc_in(dir.path());
    let units = dir.path().join("units");
    let ok = |o: &std::process::Output| assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = install(&cbrc, &units, Some("crane9"), &[]);
    ok(&out);
    assert!(units.join("cbrc-crane9.target").exists(), "{}", String::from_utf8_lossy(&out.stdout));
    assert!(!units.join("cbrc-crane0.target").exists());
    let hal = std::fs::read_to_string(units.join("cbrc-hal-crane9.service")).unwrap();
    assert!(hal.contains(" --instance crane9"), "{hal}");
    // --instance wins over the environment; without either, crane0.
    ok(&install(&cbrc, &units, Some("crane9"), &["--instance", "crane5"]));
    assert!(units.join("cbrc-crane5.target").exists());
    ok(&install(&cbrc, &units, None, &[]));
    assert!(units.join("cbrc-crane0.target").exists());
    // A bad name from the environment is refused as one from --instance is (bad input, 2).
    let out = install(&cbrc, &units, Some("no/slash"), &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("\"no/slash\" is not allowed"), "{out:?}");
}
