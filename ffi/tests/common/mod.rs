//! Shared helpers of grab-ffi's tests: where the built libraries are, compiling the C and C++
//! examples against them, and inputs from the simulated NAO.
#![allow(dead_code)]

pub mod abi;
pub mod inputs;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The profile directory this test binary was built into (`target/debug`, or
/// `target/<triple>/debug`): the test binary lives in its `deps/`.
pub fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<test>")
        .to_path_buf()
}

/// The target directory (the parent of the profile directory, or of `<triple>/`).
pub fn target_dir() -> PathBuf {
    let p = profile_dir();
    let up = p.parent().expect("target/<profile>").to_path_buf();
    if up
        .file_name()
        .is_some_and(|n| n.to_string_lossy().contains("-linux-"))
    {
        up.parent().expect("target/<triple>").to_path_buf()
    } else {
        up
    }
}

/// A scratch directory of this test run: `target/ffi-test/<name>`.
pub fn work_dir(name: &str) -> PathBuf {
    let d = target_dir().join("ffi-test").join(name);
    std::fs::create_dir_all(&d).expect("create the test's work directory");
    d
}

/// A static library to link the examples against, and how.
#[derive(Clone, Debug)]
pub struct Lib {
    /// What to call it in messages.
    pub label: String,
    /// `libgrab_ffi.a` (or `.so`).
    pub path: PathBuf,
    /// Compile and link with `-m32` (i686).
    pub m32: bool,
}

/// What the static library needs from the system when it carries libstd (the default build);
/// harmless for the `panic-handler` build, which needs only libc.
pub const NATIVE_LIBS: &[&str] = &[
    "-lgcc_s",
    "-lutil",
    "-lrt",
    "-lpthread",
    "-lm",
    "-ldl",
    "-lc",
];

/// Whether `program` runs (`program --version`).
pub fn have(program: &str) -> bool {
    Command::new(program)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// The libraries to test: the x86_64 one this test run built (or `GRAB_FFI_LIB`), and an i686
/// one (`GRAB_FFI_LIB_I686`, or built here when the i686 Rust target and a multilib C compiler
/// are installed; otherwise a notice and none).
pub fn libs() -> Vec<Lib> {
    let mut v = Vec::new();
    // Cargo leaves the static library of a test build in `deps/` (`cargo build` copies it up).
    let built = profile_dir().join("deps").join("libgrab_ffi.a");
    let x86 = match std::env::var_os("GRAB_FFI_LIB") {
        Some(p) => workspace().join(p),
        None if built.exists() => built,
        None => profile_dir().join("libgrab_ffi.a"),
    };
    assert!(
        x86.exists(),
        "{} does not exist (cargo builds it with the tests; or set GRAB_FFI_LIB)",
        x86.display()
    );
    v.push(Lib {
        label: format!("x86_64 ({})", x86.display()),
        path: x86,
        m32: false,
    });
    if let Some(lib) = i686_lib() {
        v.push(Lib {
            label: format!("i686 ({})", lib.display()),
            path: lib.clone(),
            m32: true,
        });
    }
    v
}

/// The i686 static library, built once per test binary.
pub fn i686_lib() -> Option<PathBuf> {
    static LIB: OnceLock<Option<PathBuf>> = OnceLock::new();
    LIB.get_or_init(|| {
        if let Some(p) = std::env::var_os("GRAB_FFI_LIB_I686") {
            // (Relative paths are relative to the workspace root.)
            let p = workspace().join(p);
            assert!(
                p.exists(),
                "GRAB_FFI_LIB_I686={} does not exist",
                p.display()
            );
            return Some(p);
        }
        if std::env::var_os("GRAB_FFI_SKIP_I686").is_some() {
            eprintln!("NOTICE: GRAB_FFI_SKIP_I686 is set: the i686 (-m32) checks are skipped");
            return None;
        }
        let triple = "i686-unknown-linux-gnu";
        let target_installed = Command::new("rustc")
            .args(["--print", "target-libdir", "--target", triple])
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()))
            .is_some_and(|d| d.join("libcore.rlib").exists() || has_rlib(&d, "libcore-"));
        if !target_installed {
            eprintln!(
                "NOTICE: the Rust target {triple} is not installed (rustup target add {triple}): \
                 the i686 (-m32) checks are skipped; CI (.ci/ffi-check) runs them"
            );
            return None;
        }
        if !cc_m32_works() {
            eprintln!(
                "NOTICE: `cc -m32` cannot link (apt-get install gcc-multilib g++-multilib): the \
                 i686 checks are skipped; CI (.ci/ffi-check) runs them"
            );
            return None;
        }
        // Build grab-ffi for i686 into a target directory of its own (the outer cargo holds the
        // main one). The first build takes about a minute, later ones seconds.
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let dir = target_dir().join("ffi-i686");
        let status = Command::new(cargo)
            .current_dir(workspace())
            .args([
                "build",
                "-p",
                "grab-ffi",
                "--target",
                triple,
                "--target-dir",
            ])
            .arg(&dir)
            .env_remove("CARGO_TARGET_DIR")
            .env_remove("CARGO_BUILD_TARGET")
            .env_remove("RUSTFLAGS")
            .env_remove("CARGO_ENCODED_RUSTFLAGS")
            .env_remove("CARGO_MAKEFLAGS")
            .env_remove("MAKEFLAGS")
            .env_remove("MFLAGS")
            .status()
            .expect("run cargo for the i686 library");
        assert!(
            status.success(),
            "cargo build -p grab-ffi --target {triple} failed"
        );
        let lib = dir.join(triple).join("debug").join("libgrab_ffi.a");
        assert!(lib.exists(), "{} was not built", lib.display());
        Some(lib)
    })
    .clone()
}

fn has_rlib(dir: &Path, prefix: &str) -> bool {
    std::fs::read_dir(dir).is_ok_and(|rd| {
        rd.flatten()
            .any(|e| e.file_name().to_string_lossy().starts_with(prefix))
    })
}

fn cc_m32_works() -> bool {
    m32_works(
        "cc",
        "probe.c",
        "#include <stdio.h>\nint main(void) { puts(\"ok\"); return 0; }\n",
    )
}

/// Whether `c++ -m32` can build a program with the C++ library (g++-multilib).
pub fn cxx_m32_works() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        m32_works(
            "c++",
            "probe.cpp",
            "#include <string>\n#include <cstdio>\nint main() { std::printf(\"%zu\\n\", std::string(\"ok\").size()); }\n",
        )
    })
}

fn m32_works(compiler: &str, name: &str, source: &str) -> bool {
    let dir = target_dir().join("ffi-test").join("m32-probe");
    if std::fs::create_dir_all(&dir).is_err() {
        return false;
    }
    let src = dir.join(name);
    if std::fs::write(&src, source).is_err() {
        return false;
    }
    Command::new(compiler)
        .arg("-m32")
        .arg(&src)
        .arg("-o")
        .arg(dir.join(format!("{name}.out")))
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Compile and link `source` (C: `.c`, C++: `.cpp`) against `lib` into `out`, with every
/// warning an error.
pub fn compile(lib: &Lib, source: &Path, out: &Path) {
    let cpp = source.extension().is_some_and(|e| e == "cpp");
    let mut cmd = Command::new(if cpp { "c++" } else { "cc" });
    cmd.arg(if cpp { "-std=c++17" } else { "-std=c11" })
        .args(["-O2", "-g", "-Wall", "-Wextra", "-Werror"]);
    if lib.m32 {
        cmd.arg("-m32");
    }
    cmd.arg("-I")
        .arg(workspace().join("ffi/include"))
        .arg(source)
        .arg(&lib.path)
        .args(NATIVE_LIBS)
        .arg("-o")
        .arg(out);
    let o = cmd.output().expect("run the C/C++ compiler");
    assert!(
        o.status.success(),
        "compiling {} against {} failed:\n{:?}\n{}",
        source.display(),
        lib.label,
        cmd,
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Run a program, expecting success; its stdout and stderr.
pub fn run(cmd: &mut Command) -> (String, String) {
    let o = cmd.output().unwrap_or_else(|e| panic!("run {cmd:?}: {e}"));
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    );
    assert!(o.status.success(), "{cmd:?} failed ({}):\n{err}", o.status);
    (out, err)
}
