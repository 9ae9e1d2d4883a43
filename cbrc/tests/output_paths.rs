//! The commands' output files: an output is refused before the work when it is one of the
//! command's inputs (the same file by any name: symlink, hard link, `./`) or another of its
//! outputs, with one line and exit code 2, the input left as it was; `cbrc log recover` refuses
//! an existing output the same way; `cbrc plan`, `cbrc design` and `cbrc replay` print their
//! results when a file cannot be written; a write that fails leaves no partial file the command
//! created, and a file it rewrote holds what it held before.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `cbrc` in `dir`.
fn cbrc_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cbrc")).current_dir(dir).args(args).output().expect("run cbrc")
}

/// Runs `cbrc` in `dir` with files limited to `blocks` × 512 bytes (SIGXFSZ ignored, so a write
/// past the limit fails with EFBIG as a full disk fails with ENOSPC).
fn cbrc_in_small_fs(dir: &Path, blocks: u32, args: &[&str]) -> Output {
    let script = format!("trap '' XFSZ; ulimit -f {blocks}; exec \"$0\" \"$@\"");
    Command::new("sh")
        .current_dir(dir)
        .args(["-c", &script, env!("CARGO_BIN_EXE_cbrc")])
        .args(args)
        .output()
        .expect("run cbrc under sh")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Asserts that `out` is a refusal of bad input: exit code 2, one line on stderr containing
/// every one of `words`, nothing on stdout.
fn assert_refused(args: &[&str], out: &Output, words: &[&str]) {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(2), "cbrc {args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "cbrc {args:?}: one line: {err}");
    for w in words {
        assert!(err.contains(w), "cbrc {args:?}: {w:?} missing from {err}");
    }
    assert!(out.stdout.is_empty(), "cbrc {args:?}: {}", String::from_utf8_lossy(&out.stdout));
}

/// A simulated log (`cbrc bench replay --keep`) in `dir`.
fn make_log(dir: &Path, name: &str) -> PathBuf {
    let out = cbrc_in(dir, &["bench", "replay", "--minutes", "0.1", "--runs", "1", "--keep", name, "--json"]);
    assert!(out.status.success(), "bench replay: {}", stderr(&out));
    dir.join(name)
}

/// A trajectory CSV written by `cbrc plan --trajectory-out` in `dir`.
fn make_trajectory(dir: &Path, name: &str) -> PathBuf {
    let out = cbrc_in(dir, &["plan", "--from", "0,0", "--to", "0.1,0.1", "--trajectory-out", name]);
    assert!(out.status.success(), "plan: {}", stderr(&out));
    dir.join(name)
}

/// A file of the repository's `config/` directory copied into `dir` as `name`.
fn copy_config(dir: &Path, file: &str, name: &str) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config").join(file);
    let dst = dir.join(name);
    std::fs::copy(&src, &dst).unwrap_or_else(|e| panic!("copy {}: {e}", src.display()));
    dst
}

/// F1: `log export -o` the input log used to truncate the log before reading it.
#[test]
fn log_export_refuses_its_input_log_by_any_name() {
    let dir = tempfile::tempdir().unwrap();
    let log = make_log(dir.path(), "b.mcap");
    let before = std::fs::read(&log).unwrap();
    std::os::unix::fs::symlink("b.mcap", dir.path().join("link.mcap")).unwrap();
    std::fs::hard_link(&log, dir.path().join("hard.mcap")).unwrap();
    for out in ["b.mcap", "./b.mcap", "link.mcap", "hard.mcap"] {
        let args = ["log", "export", "b.mcap", "--topic", "hal/steps", "-o", out];
        assert_refused(&args, &cbrc_in(dir.path(), &args), &["-o ", out, "is the input log", "choose another"]);
        assert!(std::fs::read(&log).unwrap() == before, "-o {out}: the log was changed");
    }
}

/// F2: the other outputs that silently replaced an input file or another output.
#[test]
fn outputs_never_replace_an_input_or_each_other() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    make_log(d, "b.mcap");
    make_trajectory(d, "p.csv");
    copy_config(d, "moves-default.toml", "mv.toml");
    copy_config(d, "prototype.toml", "my.toml");
    let inputs = ["b.mcap", "p.csv", "mv.toml", "my.toml"];
    let before: Vec<Vec<u8>> = inputs.iter().map(|f| std::fs::read(d.join(f)).unwrap()).collect();
    const INPUT: &str = "choose another output file";
    const OUTPUT: &str = "give each output its own file";
    let cases: [(&[&str], &str, &str); 10] = [
        (&["sim", "p.csv", "--config", "my.toml", "--trace", "my.toml"], "--trace my.toml is the --config file", INPUT),
        (
            &["log", "plot", "b.mcap", "--topic", "estimator/state", "--field", "load_pos_m", "-o", "b.mcap"],
            "-o b.mcap is the input log",
            INPUT,
        ),
        (&["calibrate", "swing", "b.mcap", "--out", "b.mcap"], "--out b.mcap is the input log", INPUT),
        (&["sim", "p.csv", "--trace", "p.csv"], "--trace p.csv is the trajectory file", INPUT),
        (&["sim", "p.csv", "--plot", "./p.csv"], "--plot ./p.csv is the trajectory file p.csv", INPUT),
        (&["sim", "p.csv", "--trace", "x.csv", "--plot", "x.csv"], "--plot x.csv is the same file as --trace", OUTPUT),
        (&["tune", "--moves", "mv.toml", "--out", "mv.toml"], "--out mv.toml is the --moves file", INPUT),
        (&["tune", "--plot", "t.svg", "--out", "t.svg"], "--out t.svg is the same file as --plot", OUTPUT),
        (
            &["plan", "--from", "0,0", "--to", "0.1,0.1", "--trajectory-out", "s.csv", "--plot", "s.csv"],
            "--plot s.csv is the same file as --trajectory-out",
            OUTPUT,
        ),
        (
            &["plan", "--from", "0,0", "--to", "0.1,0.1", "--config", "my.toml", "--plot", "my.toml"],
            "--plot my.toml is the --config file",
            INPUT,
        ),
    ];
    for (args, what, tail) in cases {
        assert_refused(args, &cbrc_in(d, args), &[what, tail]);
    }
    for (f, b) in inputs.iter().zip(&before) {
        assert!(std::fs::read(d.join(f)).unwrap() == *b, "{f} was changed");
    }
    for f in ["x.csv", "t.svg", "s.csv"] {
        assert!(!d.join(f).exists(), "{f} was written");
    }
    // A device is no one's input: two outputs may both discard into /dev/null.
    let args = ["sim", "p.csv", "--trace", "/dev/null", "--plot", "/dev/null"];
    let out = cbrc_in(d, &args);
    assert!(out.status.success(), "cbrc {args:?}: {}", stderr(&out));
}

/// `tune --out` is the input configuration with keys edited: it may update `--config` in place.
#[test]
fn tune_may_update_its_configuration_in_place() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = copy_config(d, "prototype.toml", "my.toml");
    let original = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(d.join("one.toml"), "[[move]]\nname = \"short\"\nfrom = [0.0, 0.0]\nto = [0.1, 0.1]\n").unwrap();
    let args = [
        "tune",
        "--config",
        "my.toml",
        "--moves",
        "one.toml",
        "--search",
        "random",
        "--budget",
        "1",
        "--jobs",
        "1",
        "--param",
        "swing_max_rad=0.05:0.1",
        "--out",
        "my.toml",
        "--json",
    ];
    let out = cbrc_in(d, &args);
    assert!(out.status.success(), "cbrc {args:?}: {}", stderr(&out));
    let _: Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert!(std::fs::read_to_string(&cfg).unwrap().starts_with(&original), "the input is kept, keys appended");
}

/// F8: `log recover -o` an existing file (the input, another file, /dev/null, a directory) was a
/// failure of the machine (exit 1, "File exists (os error 17)"); it is bad input.
#[test]
fn log_recover_refuses_an_existing_output_as_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let log = make_log(d, "a.mcap");
    let before = std::fs::read(&log).unwrap();
    std::fs::write(d.join("other.mcap"), b"keep me").unwrap();
    std::fs::create_dir(d.join("dir")).unwrap();
    let cases: [(&str, &[&str]); 4] = [
        ("a.mcap", &["-o a.mcap is the input log", "choose another output file"]),
        ("other.mcap", &["-o other.mcap exists", "choose another output file"]),
        ("/dev/null", &["-o /dev/null exists", "choose another output file"]),
        ("dir", &["-o dir", "is a directory"]),
    ];
    for (out, words) in cases {
        let args = ["log", "recover", "a.mcap", "-o", out];
        assert_refused(&args, &cbrc_in(d, &args), words);
    }
    assert!(std::fs::read(&log).unwrap() == before);
    assert_eq!(std::fs::read(d.join("other.mcap")).unwrap(), b"keep me");
}

/// F10: a plan whose file cannot be written printed nothing; it prints its results (the JSON
/// object, or the text) and then reports the file. A directory as the file is refused before
/// planning.
#[test]
fn plan_prints_its_results_when_a_file_cannot_be_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let plan = ["plan", "--from", "0,0", "--to", "0.1,0.1"];
    for (opt, json) in [("--trajectory-out", true), ("--plot", false)] {
        let mut args = plan.to_vec();
        args.extend([opt, "/dev/full"]);
        if json {
            args.push("--json");
        }
        let out = cbrc_in(d, &args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "cbrc {args:?}: {err}");
        assert!(err.contains(&format!("{opt} not written (the results are printed on stdout)")), "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        let stdout = String::from_utf8_lossy(&out.stdout);
        if json {
            let v: Value = serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("not JSON: {e}: {stdout}"));
            assert_eq!(v["feasible"], true, "{v}");
        } else {
            assert!(stdout.starts_with("swing-free: "), "{stdout}");
        }
    }
    std::fs::create_dir(d.join("p")).unwrap();
    let mut args = plan.to_vec();
    args.extend(["--json", "--plot", "p"]);
    assert_refused(&args, &cbrc_in(d, &args), &["--plot p", "is a directory"]);
}

/// Tester's finding (2026-12-25): a `cbrc design` command whose file could not be written (on a
/// full disk: a symlink to /dev/full) printed only the error; it prints its results (the JSON
/// object, or the text), then reports the file, exit 1, as `cbrc plan` does.
#[test]
fn design_prints_its_results_when_a_file_cannot_be_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for name in ["full.svg", "full.csv"] {
        std::os::unix::fs::symlink("/dev/full", d.join(name)).unwrap();
    }
    let plot = ["--plot", "full.svg"];
    let cases: [(&[&str], &[&str]); 6] = [
        (&["design", "tension"], &plot),
        (&["design", "tension-sweep", "--steps", "4"], &plot),
        (&["design", "errors", "--points", "3"], &plot),
        (&["design", "taut", "--points", "2"], &plot),
        (&["design", "resonance", "--max-rate", "4", "--rate-step", "2"], &plot),
        (&["design", "vrd", "--points", "200"], &["--out", "full.csv"]),
    ];
    for (command, output) in cases {
        for json in [true, false] {
            let mut args = command.to_vec();
            args.extend(output);
            if json {
                args.push("--json");
            }
            let out = cbrc_in(d, &args);
            let err = stderr(&out);
            assert_eq!(out.status.code(), Some(1), "cbrc {args:?}: {err}");
            let opt = output[0];
            assert!(err.contains(&format!("{opt} not written (the results are printed on stdout)")), "{err}");
            assert!(err.contains("No space left on device"), "{err}");
            assert_eq!(err.trim_end().lines().count(), 1, "{err}");
            let stdout = String::from_utf8_lossy(&out.stdout);
            if json {
                let v: Value =
                    serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{args:?}: not JSON: {e}: {stdout}"));
                assert!(v.is_object(), "{v}");
            } else {
                assert!(!stdout.trim().is_empty() && !stdout.trim_start().starts_with('{'), "{args:?}: {stdout}");
            }
        }
    }
}

/// F11: a write that fails part way (here a file-size limit, as a full disk) removes the partial
/// file the command created, so "not written" is true; the results are still printed.
#[test]
fn a_failed_write_leaves_no_partial_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    make_log(d, "b.mcap");
    make_trajectory(d, "p.csv");
    let cases: [(&[&str], &str); 4] = [
        (&["sim", "p.csv", "--trace", "tr.csv"], "tr.csv"),
        (&["replay", "b.mcap", "-o", "r.mcap"], "r.mcap"),
        (&["log", "export", "b.mcap", "--topic", "hal/steps", "-o", "e.csv"], "e.csv"),
        (&["plan", "--from", "0,0", "--to", "0.1,0.1", "--trajectory-out", "t.csv"], "t.csv"),
    ];
    for (args, file) in cases {
        let out = cbrc_in_small_fs(d, 8, args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "cbrc {args:?}: {err}");
        assert!(err.contains("File too large"), "cbrc {args:?}: {err}");
        assert!(!d.join(file).exists(), "cbrc {args:?}: a partial {file} was left");
    }
    // Tester's finding (2026-12-25): `replay -o` printed only the error; it prints its results
    // (the text, or the JSON object), then reports the file. (`-o` must be a new file, so a
    // full disk is the file-size limit here, not /dev/full.)
    for json in [false, true] {
        let mut args = vec!["replay", "b.mcap", "-o", "r.mcap"];
        if json {
            args.push("--json");
        }
        let out = cbrc_in_small_fs(d, 8, &args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "cbrc {args:?}: {err}");
        assert!(err.contains("-o not written (the results are printed on stdout)"), "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        let stdout = String::from_utf8_lossy(&out.stdout);
        if json {
            let v: Value = serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("not JSON: {e}: {stdout}"));
            assert!(v["estimates"].as_u64().is_some_and(|n| n > 0), "{v}");
            assert_eq!(v["vs_recorded"]["identical"], v["vs_recorded"]["compared"], "{v}");
        } else {
            assert!(stdout.starts_with("replayed ") && stdout.contains("bit-identical"), "{stdout}");
            assert!(!stdout.contains("replayed estimates ->"), "not written: {stdout}");
        }
        assert!(!d.join("r.mcap").exists(), "cbrc {args:?}: a partial r.mcap was left");
    }
    // A file that existed keeps what it held.
    std::fs::write(d.join("keep.csv"), "old\n").unwrap();
    let args = ["sim", "p.csv", "--trace", "keep.csv"];
    let out = cbrc_in_small_fs(d, 8, &args);
    assert_eq!(out.status.code(), Some(1), "cbrc {args:?}: {}", stderr(&out));
    assert!(String::from_utf8_lossy(&out.stdout).contains("steps lost"), "the results are printed");
    assert_eq!(std::fs::read_to_string(d.join("keep.csv")).unwrap(), "old\n", "the old content is kept");
}

/// Tester's finding (2026-12-24): every `cbrc design` command wrote its output over its own
/// `--config` (`design vrd --config my.csv --out my.csv`, `design tension --plot` the config), and
/// plots took any name (`plot.png` got SVG). Now refused before the work, the config kept.
#[test]
fn design_outputs_are_checked_and_plots_are_named_svg() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = copy_config(d, "prototype.toml", "my.csv");
    let original = std::fs::read_to_string(&cfg).unwrap();
    let svg_cfg = copy_config(d, "prototype.toml", "my.svg");
    for args in [
        vec!["design", "vrd", "--config", "my.csv", "--out", "my.csv"],
        vec!["design", "vrd", "--config", "my.csv", "--out", "./my.csv"],
        vec!["design", "tension", "--config", "my.svg", "--plot", "my.svg"],
        vec!["design", "errors", "--config", "my.svg", "--plot", "my.svg"],
        vec!["design", "taut", "--config", "my.svg", "--plot", "my.svg"],
        vec!["design", "tension-sweep", "--config", "my.svg", "--plot", "my.svg"],
        vec!["design", "resonance", "--config", "my.svg", "--plot", "my.svg"],
    ] {
        assert_refused(&args, &cbrc_in(d, &args), &["is the --config file"]);
    }
    assert_eq!(std::fs::read_to_string(&cfg).unwrap(), original);
    assert_eq!(std::fs::read_to_string(&svg_cfg).unwrap(), original);
    for args in [
        vec!["design", "tension", "--plot", "t.png"],
        vec!["plan", "--from", "0,0", "--to", "0.1,0.1", "--plot", "p.png"],
        vec!["demo", "--plot", "d.png"],
    ] {
        assert_refused(&args, &cbrc_in(d, &args), &["the plot is SVG: give a file name ending in .svg"]);
    }
    // A name in any case, and a device, are taken.
    for plot in ["T.SVG", "/dev/null"] {
        let out = cbrc_in(d, &["design", "tension", "--plot", plot]);
        assert!(out.status.success(), "--plot {plot}: {}", stderr(&out));
    }
    assert!(d.join("T.SVG").exists());
}
