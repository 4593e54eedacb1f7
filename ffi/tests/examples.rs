//! The C and C++ examples, compiled with the system's compilers against the static library (for
//! x86_64, and with `-m32` for i686 when that toolchain is installed), run on inputs from the
//! simulated NAO; their output must equal the Rust API's byte for byte.
//!
//! * `detect.c` prints `grab detect`'s JSON (only the wall-clock timings may differ).
//! * `controller.cpp` drives the grasp controller on a recorded closed-loop run of the Rust
//!   controller; every cycle's phase and command (float bits) must be the recorded ones.

mod common;

use std::process::Command;

use common::inputs::{detect_inputs, mask_timings, recording, RECORDED_CYCLES};
use common::{compile, libs, run, work_dir, workspace, Lib};

fn detect_matches(lib: &Lib, exe_name: &str) {
    let exe = work_dir("detect").join(exe_name);
    compile(lib, &workspace().join("ffi/examples/detect.c"), &exe);
    let inputs = detect_inputs();
    let mut found = 0;
    for case in &inputs.cases {
        // The loader must take the library next to the tests (the rpath), not a stale copy that
        // cargo's LD_LIBRARY_PATH (target/debug first) may point to.
        let (out, _) = run(Command::new(&exe)
            .env_remove("LD_LIBRARY_PATH")
            .arg("--model")
            .arg(&inputs.model)
            .arg("--calib")
            .arg(&case.calib)
            .arg("--left")
            .arg(&case.left)
            .arg("--right")
            .arg(&case.right));
        let got = out.trim_end();
        assert_eq!(
            mask_timings(got),
            mask_timings(&case.expected),
            "scene {} through {}: detect.c and grab detect differ",
            case.seed,
            lib.label
        );
        // The timings are there, with grab detect's keys.
        let v: serde_json::Value = serde_json::from_str(got).expect("detect.c prints JSON");
        let keys: Vec<&String> = v["timings_us"]
            .as_object()
            .expect("timings")
            .keys()
            .collect();
        assert_eq!(keys, ["cns_both", "model", "search_and_refine"]);
        found += v["found"].as_bool().unwrap() as u32;
    }
    // The comparison covers both outcomes.
    assert!(
        found >= 1 && (found as usize) < inputs.cases.len(),
        "{found} found"
    );
    eprintln!(
        "detect.c through {}: {} scenes equal to grab detect ({found} found)",
        lib.label,
        inputs.cases.len()
    );
}

#[test]
fn detect_c_prints_what_grab_detect_prints() {
    for lib in libs() {
        let name = if lib.m32 { "detect-i686" } else { "detect" };
        detect_matches(&lib, name);
    }
}

#[test]
fn detect_c_links_the_shared_library_too() {
    let inputs = detect_inputs();
    let case = &inputs.cases[0];
    for lib in libs() {
        let dir = lib.path.parent().unwrap();
        let so = dir.join("libgrab_ffi.so");
        assert!(so.exists(), "{} was not built", so.display());
        let exe = work_dir("detect").join(if lib.m32 {
            "detect-shared-i686"
        } else {
            "detect-shared"
        });
        let mut cc = Command::new("cc");
        cc.args(["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror"]);
        if lib.m32 {
            cc.arg("-m32");
        }
        let o = cc
            .arg("-I")
            .arg(workspace().join("ffi/include"))
            .arg(workspace().join("ffi/examples/detect.c"))
            .arg(format!("-L{}", dir.display()))
            .arg(format!("-Wl,-rpath,{}", dir.display()))
            .args(["-lgrab_ffi", "-lm", "-o"])
            .arg(&exe)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let (out, _) = run(Command::new(&exe)
            .arg("--model")
            .arg(&inputs.model)
            .arg("--calib")
            .arg(&case.calib)
            .arg("--left")
            .arg(&case.left)
            .arg("--right")
            .arg(&case.right));
        assert_eq!(
            mask_timings(out.trim_end()),
            mask_timings(&case.expected),
            "{}",
            so.display()
        );
    }
}

#[test]
fn detect_c_reports_bad_inputs_as_errors() {
    let lib = &libs()[0];
    let exe = work_dir("detect").join("detect-errors");
    compile(lib, &workspace().join("ffi/examples/detect.c"), &exe);
    let inputs = detect_inputs();
    let case = &inputs.cases[0];
    let dir = work_dir("detect");
    // A corrupted model blob: the library refuses it (its CRC), the program says so.
    let mut blob = std::fs::read(&inputs.model).unwrap();
    let n = blob.len();
    blob[n / 2] ^= 0x40;
    let bad = dir.join("corrupt.model");
    std::fs::write(&bad, &blob).unwrap();
    let o = Command::new(&exe)
        .arg("--model")
        .arg(&bad)
        .arg("--calib")
        .arg(&case.calib)
        .arg("--left")
        .arg(&case.left)
        .arg("--right")
        .arg(&case.right)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad model blob"), "{err}");
}

#[test]
fn controller_cpp_commands_equal_the_rust_controller() {
    let rec = recording();
    eprintln!(
        "recorded {} cycles, {} pairs: {}",
        rec.expected.len(),
        rec.pairs,
        rec.phases
    );
    assert_eq!(rec.expected.len(), RECORDED_CYCLES);
    assert!(
        rec.phases.contains("approach"),
        "the recorded run should reach the approach: {}",
        rec.phases
    );
    for lib in libs() {
        if lib.m32 && !common::cxx_m32_works() {
            eprintln!(
                "NOTICE: `c++ -m32` cannot build C++ programs (apt-get install g++-multilib): \
                 controller.cpp is not checked on i686 here; CI (.ci/ffi-check) checks it"
            );
            continue;
        }
        let exe = work_dir("controller").join(if lib.m32 {
            "controller-i686"
        } else {
            "controller"
        });
        compile(&lib, &workspace().join("ffi/examples/controller.cpp"), &exe);
        let t = std::time::Instant::now();
        let (out, err) = run(Command::new(&exe)
            .arg("--model")
            .arg(&rec.model)
            .arg("--left-map")
            .arg(&rec.maps[0])
            .arg("--right-map")
            .arg(&rec.maps[1])
            .arg("--inputs")
            .arg(&rec.path));
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines.len(), rec.expected.len(), "{}: {err}", lib.label);
        for (got, want) in lines.iter().zip(&rec.expected) {
            assert_eq!(
                *got, want,
                "controller.cpp through {} differs from the Rust controller",
                lib.label
            );
        }
        assert!(
            err.contains(&rec.phases),
            "{err}\nwanted the phases {}",
            rec.phases
        );
        eprintln!(
            "controller.cpp through {}: {} cycles equal ({:.1} s)\n{}",
            lib.label,
            lines.len(),
            t.elapsed().as_secs_f64(),
            err.trim_end()
        );
    }
}
