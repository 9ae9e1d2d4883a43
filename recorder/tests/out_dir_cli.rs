//! `cbrc-recorder --out-dir`: the command line's checks (a new file per start, never an
//! overwrite), through the real binary. The file names themselves are checked by the binary's
//! unit tests.

use std::process::Command;

fn run(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_cbrc-recorder")).args(args).output().expect("run cbrc-recorder");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn out_dir_is_checked_and_never_combined_with_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().display().to_string();
    let instance = format!("recout{}", std::process::id());
    let (code, err) = run(&["--instance", &instance, "--out-dir", &d, "--overwrite"]);
    assert_ne!(code, 0);
    assert!(err.contains("--overwrite") && err.contains("--out-dir"), "{err}");
    let (code, err) = run(&["--instance", &instance, "--out-dir", &d, "--out", "/tmp/x.mcap"]);
    assert_ne!(code, 0);
    assert!(err.contains("--out") && err.contains("cannot be used with"), "{err}");
    let missing = dir.path().join("missing").display().to_string();
    let (code, err) = run(&["--instance", &instance, "--out-dir", &missing]);
    assert_ne!(code, 0);
    assert!(err.contains(&format!("--out-dir {missing}: not an existing directory")), "{err}");
    let (code, err) = run(&["--instance", &instance, "--out-dir", &d, "--prefix", "a/b"]);
    assert_ne!(code, 0);
    assert!(err.contains("--prefix \"a/b\" is not allowed"), "{err}");
    let (code, err) = run(&["--instance", &instance]);
    assert_ne!(code, 0);
    assert!(err.contains("--out"), "{err}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "nothing recorded");
}

/// A recorder child stopped (SIGTERM) and reaped on drop.
struct Recorder(std::process::Child);

impl Drop for Recorder {
    fn drop(&mut self) {
        // SAFETY: signalling our own child, not yet reaped.
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM) };
        let _ = self.0.wait();
    }
}

#[test]
fn every_start_records_to_a_new_file_and_keeps_the_ones_before() {
    let dir = tempfile::tempdir().unwrap();
    let instance = format!("recnew{}", std::process::id());
    let ready = dir.path().join("ready");
    let logs = dir.path().join("logs");
    std::fs::create_dir(&logs).unwrap();
    let mut before: Vec<(std::path::PathBuf, Vec<u8>)> = Vec::new();
    for start in 0..3 {
        let _ = std::fs::remove_file(&ready);
        let rec = Recorder(
            Command::new(env!("CARGO_BIN_EXE_cbrc-recorder"))
                .args(["--instance", &instance, "--prefix", "crane", "--out-dir"])
                .arg(&logs)
                .arg("--ready-file")
                .arg(&ready)
                .stderr(std::process::Stdio::null())
                .spawn()
                .expect("start cbrc-recorder"),
        );
        let t0 = std::time::Instant::now();
        while !ready.exists() {
            assert!(t0.elapsed() < std::time::Duration::from_secs(20), "start {start}: the recorder never got ready");
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        drop(rec);
        let mut files: Vec<_> = std::fs::read_dir(&logs).unwrap().map(|e| e.unwrap().path()).collect();
        files.sort();
        assert_eq!(files.len(), start + 1, "start {start}: one new file per start: {files:?}");
        for f in &files {
            let name = f.file_name().unwrap().to_string_lossy().into_owned();
            assert!(name.starts_with("crane-") && name.ends_with(".mcap"), "{name}");
        }
        for (f, bytes) in &before {
            assert_eq!(&std::fs::read(f).unwrap(), bytes, "start {start} changed {}", f.display());
        }
        before = files.iter().map(|f| (f.clone(), std::fs::read(f).unwrap())).collect();
    }
}
