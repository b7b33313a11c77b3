//! Finds the shared SwarmTouch flight logs for the calibration tests, once, at build time, so a
//! missing data set shows in the test summary as *ignored* with its reason (`cfg(swarmtouch_data)`,
//! `SWARMTOUCH_DATA`) rather than as a test that passed without running. Looked for in
//! `$SWARMGEAR_SHARED/data/swarmtouch`, else `../shared/data/swarmtouch` beside the workspace (or
//! one level further up, for git worktrees kept inside a folder). Wherever it exists — CI's
//! checkout beside `../shared` included — the tests run.

use std::path::PathBuf;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(swarmtouch_data)");
    println!("cargo::rerun-if-env-changed=SWARMGEAR_SHARED");
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("set by cargo"));
    let workspace = manifest.join("..");
    let mut roots: Vec<PathBuf> =
        std::env::var_os("SWARMGEAR_SHARED").map(PathBuf::from).into_iter().collect();
    roots.extend([workspace.join("../shared"), workspace.join("../../shared")]);
    let candidates: Vec<PathBuf> = roots.iter().map(|r| r.join("data/swarmtouch")).collect();
    match candidates.iter().find(|p| p.is_dir()) {
        Some(found) => {
            let found = found.canonicalize().unwrap_or_else(|_| found.clone());
            println!("cargo::rerun-if-changed={}", found.display());
            println!("cargo::rustc-cfg=swarmtouch_data");
            println!("cargo::rustc-env=SWARMTOUCH_DATA={}", found.display());
        }
        None => {
            // Watch where it would appear, so adding it later re-runs this script.
            for c in &candidates {
                if let Some(parent) = c.parent().filter(|p| p.is_dir()) {
                    println!("cargo::rerun-if-changed={}", parent.display());
                }
            }
            println!(
                "cargo::warning=SwarmTouch data set not found (looked in {candidates:?}): its tests are ignored"
            );
        }
    }
}
