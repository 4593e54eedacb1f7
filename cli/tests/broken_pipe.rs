//! `grab … | head`: a closed stdout ends `grab` quietly (killed by SIGPIPE, as any Unix tool),
//! never with a panic about a broken pipe.
#![cfg(unix)]

use std::os::fd::OwnedFd;
use std::os::unix::net::UnixStream;
use std::os::unix::process::ExitStatusExt;
use std::process::{Command, Stdio};

/// Run `grab args` with a stdout whose other end is already closed (a socket pair: `println!`
/// writes it with plain `write`, which raises SIGPIPE / fails with EPIPE as on a pipe).
fn run_into_closed_pipe(args: &[&str]) -> (std::process::ExitStatus, String) {
    let (reader, writer) = UnixStream::pair().expect("socket pair");
    drop(reader);
    let writer = Stdio::from(OwnedFd::from(writer));
    let out = Command::new(env!("CARGO_BIN_EXE_grab"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdin(Stdio::null())
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .expect("grab runs");
    (
        out.status,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_closed_stdout_ends_grab_quietly() {
    for args in [
        &[
            "reach",
            "query",
            "--map",
            "assets/reach/left_20mm.reach",
            "--palm",
            "0.15,0.1,0.05",
        ][..],
        &["fk", "--arm", "right", "--joints", "0.1,-0.2,0.3,0.4,0"][..],
    ] {
        let (status, stderr) = run_into_closed_pipe(args);
        assert_eq!(
            status.signal(),
            Some(libc::SIGPIPE),
            "{args:?}: {status:?}, stderr: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

#[test]
fn an_open_stdout_still_gets_the_answer() {
    let out = Command::new(env!("CARGO_BIN_EXE_grab"))
        .args(["fk", "--arm", "left", "--joints", "0,0,0,-0.5,0"])
        .output()
        .expect("grab runs");
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("\"palm\""));
}
