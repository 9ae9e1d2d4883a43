//! `cbrc-recorder`'s errors through the real binary, with `RUST_BACKTRACE=1` as in the test
//! environment: one line `error: ...` on stderr (no `Caused by:`, no backtrace), exit code 2 for
//! bad arguments or input — every one checked before anything is subscribed or created, the
//! `--config` file too — and 1 for a failure of the machine; no file is created.

use std::path::Path;
use std::process::Command;

/// Runs the recorder in `dir` with `args`; returns the exit code and stderr.
fn run(dir: &Path, args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_cbrc-recorder"))
        .args(args)
        .current_dir(dir)
        .env("RUST_BACKTRACE", "1")
        .env_remove("CBRC_INSTANCE")
        .stdin(std::process::Stdio::null())
        .output()
        .expect("run cbrc-recorder");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

/// Asserts one line `error: ...` containing every one of `want`, and exit code `code`.
fn assert_one_line(args: &[&str], (got, err): (i32, String), code: i32, want: &[&str]) {
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "cbrc-recorder {args:?}: one line on stderr, got {err:?}");
    let line = lines[0];
    assert!(line.starts_with("error: "), "cbrc-recorder {args:?}: {line:?}");
    assert!(!err.contains("Caused by") && !err.contains("backtrace"), "cbrc-recorder {args:?}: {err:?}");
    for w in want {
        assert!(line.contains(w), "cbrc-recorder {args:?}: {line:?} does not say {w:?}");
    }
    assert_eq!(got, code, "cbrc-recorder {args:?}: exit code ({line})");
}

#[test]
fn bad_arguments_are_one_line_exit_2_and_create_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let instance = format!("reccli{}", std::process::id());
    let existing = d.join("existing.mcap");
    std::fs::write(&existing, b"keep me").unwrap();
    std::fs::create_dir(d.join("logs")).unwrap();
    std::fs::write(d.join("binary.toml"), [0xffu8, 0xfe, 0x00]).unwrap();
    let big = std::fs::File::create(d.join("big.toml")).unwrap();
    big.set_len(16 * 1024 * 1024 + 1).unwrap();
    drop(big);
    let before = names(d);
    let missing_dir = d.join("missing").display().to_string();
    let missing_out = d.join("no/such/dir/x.mcap").display().to_string();
    let missing_config = d.join("missing.toml").display().to_string();
    let i = instance.as_str();
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (vec!["--instance", i, "--out", "existing.mcap"], vec!["--out existing.mcap exists", "--overwrite"]),
        (vec!["--instance", i, "--out-dir", &missing_dir], vec!["--out-dir", "not an existing directory"]),
        (vec!["--instance", i, "--out-dir", "logs", "--prefix", "../x"], vec!["--prefix \"../x\" is not allowed"]),
        (
            vec!["--instance", i, "--out", "new.mcap", "--config", &missing_config],
            vec!["--config", "missing.toml", "No such file"],
        ),
        (vec!["--instance", i, "--out", "new.mcap", "--config", "logs"], vec!["--config logs is a directory"]),
        (vec!["--instance", i, "--out", "new.mcap", "--config", "/dev/zero"], vec!["not a regular file"]),
        (vec!["--instance", i, "--out", "new.mcap", "--config", "big.toml"], vec!["big.toml", "16 MiB"]),
        (vec!["--instance", i, "--out", "new.mcap", "--config", "binary.toml"], vec!["not UTF-8"]),
        (vec!["--instance", i, "--out", &missing_out], vec!["--out", "No such file"]),
        (vec!["--instance", i, "--out", "logs"], vec!["--out logs is a directory"]),
        (vec!["--instance", i, "--out", "new.mcap", "--ready-file", "nope/ready"], vec!["--ready-file", "nope"]),
        (vec!["--instance", "a/b", "--out", "new.mcap"], vec!["\"a/b\" is not allowed", "A-Z a-z 0-9 _ -"]),
        (vec!["--instance", i, "--out", "new.mcap", "--flush-ms", "0"], vec!["--flush-ms must be 1 to 60000"]),
        (vec!["--instance", i, "--out", "new.mcap", "--poll-us", "1"], vec!["--poll-us must be 50 to 100000"]),
        (vec!["--instance", i, "--out", "new.mcap", "--bogus"], vec!["--bogus"]),
        (vec!["--instance", i], vec!["--out"]),
        (vec!["--instance", i, "--out-dir", "logs", "--overwrite"], vec!["--overwrite", "--out-dir"]),
    ];
    for (args, want) in &cases {
        let out = run(d, args);
        let err = out.1.clone();
        assert_one_line(args, out, 2, want);
        // The problem is named, not a recording that never started.
        assert!(!err.contains("recording"), "cbrc-recorder {args:?}: {err}");
        assert_eq!(names(d), before, "cbrc-recorder {args:?} created a file");
        assert!(names(&d.join("logs")).is_empty(), "cbrc-recorder {args:?} created a log");
    }
    assert_eq!(std::fs::read(&existing).unwrap(), b"keep me");
}

#[test]
fn a_failure_of_the_machine_is_one_line_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    // /proc exists but no file can be created in it: the writer's I/O fails after the checks.
    let args = ["--instance", &format!("recsys{}", std::process::id()), "--out", "/proc/cbrc-recorder-test.mcap"];
    let out = run(dir.path(), &args);
    assert_one_line(&args, out, 1, &["cannot record instance", "/proc/cbrc-recorder-test.mcap"]);
    assert!(names(dir.path()).is_empty());
}
