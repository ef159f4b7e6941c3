//! Helpers for the end-to-end tests in `tests/tests/`: they run the project's
//! binaries as separate processes, as a user would.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::SystemTime;

/// Path to binary `bin` of workspace package `package`, in the same profile and
/// target directory as the running test. `cargo test --workspace` (and nextest) build
/// every binary of the workspace before the tests run; when the binary is missing or
/// older than a source file (`src/`, `Cargo.toml`) of its package or of `rf-model` (e.g. after
/// `cargo test -p swarm-e2e` alone), it is built first, so a test never runs a stale
/// binary.
pub fn workspace_bin(package: &str, bin: &str) -> PathBuf {
    // The test executable is target/<profile>/deps/<name>; binaries sit one up.
    let exe = std::env::current_exe().expect("test executable path");
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("test executable inside target/<profile>/deps");
    let path = profile_dir.join(bin);
    let root = workspace_root();
    let built = std::fs::metadata(&path).and_then(|m| m.modified()).ok();
    // Only what the binary is built from: a new test file does not rebuild it.
    let newest_source = [package, "rf-model"]
        .iter()
        .flat_map(|p| [root.join(p).join("src"), root.join(p).join("Cargo.toml")])
        .filter_map(|path| newest_mtime(&path))
        .max();
    let fresh = matches!((built, newest_source), (Some(b), Some(s)) if b >= s);
    if !fresh {
        let status = Command::new(env!("CARGO"))
            .args(["build", "--quiet", "-p", package, "--bin", bin])
            .current_dir(&root)
            .status()
            .unwrap_or_else(|e| panic!("cannot run cargo to build {bin}: {e}"));
        assert!(status.success(), "building {package}/{bin} failed");
    }
    assert!(path.exists(), "{} was not built", path.display());
    path
}

/// Latest modification time of `path`, or of the Rust sources and manifests under it.
fn newest_mtime(path: &Path) -> Option<SystemTime> {
    if path.is_file() {
        return std::fs::metadata(path).and_then(|m| m.modified()).ok();
    }
    let mut newest = None;
    let mut stack = vec![path.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs" || x == "toml") {
                let t = e.metadata().and_then(|m| m.modified()).ok();
                newest = newest.max(t);
            }
        }
    }
    newest
}

/// The workspace's root folder.
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the workspace root")
        .to_path_buf()
}

/// A fresh, empty scratch folder for one test.
pub fn scratch_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("swarm-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create scratch dir");
    d
}
