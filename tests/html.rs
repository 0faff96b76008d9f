//! The HTML report of a suite run through the real stack, opened in headless Chromium
//! (Debian's `chromium`; `.ci/run` installs it): the page must load without a script error,
//! every frame image must decode, the summary tables must be there and the planner's candidates
//! must be listed under the frames.

use std::path::Path;
use std::process::Command;

fn chromium() -> String {
    for c in ["chromium", "chromium-browser", "google-chrome"] {
        if Command::new(c)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
        {
            return c.to_string();
        }
    }
    panic!("headless Chromium is needed for this test: `apt-get install chromium` (.ci/run does)");
}

#[test]
fn html_report_loads_in_a_browser_and_shows_the_tables() {
    let dir = std::env::temp_dir().join(format!("vigil_html_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
    let out = Command::new(env!("CARGO_BIN_EXE_vigil"))
        .current_dir(root)
        .args([
            "sim",
            "--suite",
            "val",
            "--limit",
            "2",
            "--set",
            "log.level=warn",
            "--html",
        ])
        .arg(&dir)
        .env("VIGIL_IPC_PREFIX", format!("t_html{}", std::process::id()))
        .output()
        .expect("running vigil sim");
    assert!(
        out.status.success(),
        "vigil sim failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let index = dir.join("index.html");
    assert!(index.exists());
    let dom = Command::new(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--virtual-time-budget=10000",
            "--dump-dom",
        ])
        .arg(format!(
            "file://{}",
            index.canonicalize().unwrap().display()
        ))
        .output()
        .expect("running chromium");
    assert!(
        dom.status.success(),
        "chromium failed: {}",
        String::from_utf8_lossy(&dom.stderr)
    );
    let dom = String::from_utf8_lossy(&dom.stdout);
    assert!(!dom.contains("data-error=\""), "a script error: {dom}");
    assert!(
        dom.contains("data-loaded=\"ok\""),
        "the page did not finish loading every image"
    );
    // 2 scenarios × 6 frames.
    assert!(dom.contains("data-images=\"12\""), "expected 12 frames");
    assert!(dom.contains("<table id=\"per-type\">") && dom.contains("<td>overall</td>"));
    assert!(
        dom.contains("<table id=\"scenarios\">")
            && dom.contains("val/following_lane_with_lead/000")
    );
    assert!(dom.contains("composite: "));
    // The planner's candidates under the frames: which passed, which was chosen, and the
    // gates that rejected the others, by name.
    assert!(
        dom.contains("<ul class=\"cand\">") && dom.contains("passed — chosen"),
        "no candidate list under the frames"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
