//! Tester's findings of 2026-12-24 on the logs (session 29): `cbrc calibrate swing` exited 1 for
//! a missing log.

mod common;
use common::cbrc;

fn stderr_of(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Finding C: every command that reads a file the user names says a missing one is bad input
/// (exit 2), `calibrate swing` too (it said exit 1: "log ... not found").
#[test]
fn a_missing_input_file_is_exit_2_for_every_command_that_reads_one() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.mcap");
    let missing = missing.to_str().unwrap();
    let toml = dir.path().join("missing.toml");
    let toml = toml.to_str().unwrap();
    let d = dir.path().to_str().unwrap();
    let svg = dir.path().join("p.svg");
    let svg = svg.to_str().unwrap();
    let log = dir.path().join("tiny.mcap");
    {
        use cbrc_recorder::topics::TopicSpec;
        let specs = [TopicSpec::of::<cbrc_shm_schema::HalSteps>("hal/steps")];
        let w = cbrc_recorder::LogWriter::create(&log, false, "t", &specs, Default::default()).unwrap();
        w.finish(Default::default()).unwrap();
    }
    let log = log.to_str().unwrap();
    let cases: Vec<Vec<&str>> = vec![
        vec!["calibrate", "swing", missing],
        vec!["calibrate", "swing", missing, "--json"],
        vec!["calibrate", "swing", d],
        vec!["calibrate", "swing", log, "--config", toml],
        vec!["log", "plot", missing, "--topic", "hal/steps", "--field", "steps", "-o", svg],
        vec!["log", "info", missing],
        vec!["log", "export", missing, "--topic", "hal/steps", "-o", "/dev/null"],
        vec!["replay", missing],
        vec!["replay", log, "--estimator-config", toml],
        vec!["tune", "--moves", toml],
        vec!["tune", "--config", toml],
        vec!["eval", "estimator", "--config", toml],
        vec!["design", "taut", "--config", toml],
    ];
    for args in cases {
        let out = cbrc(&args);
        let err = stderr_of(&out);
        assert_eq!(out.status.code(), Some(2), "cbrc {args:?}: {err}");
        assert!(err.contains(dir.path().to_str().unwrap()), "cbrc {args:?} names the path: {err}");
    }
}
