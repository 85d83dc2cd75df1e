//! `systemd/halo.service` is what users install: check the directives the
//! lifecycle relies on, and let systemd itself verify and score it.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::process::Command;

fn unit() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../systemd/halo.service"))
        .unwrap()
}

#[test]
fn unit_has_the_lifecycle_directives() {
    let u = unit();
    for line in [
        "Type=notify",
        "WatchdogSec=5s",
        "Restart=on-failure",
        "RestartPreventExitStatus=78",
        "ExecStartPre=/usr/bin/halo check-config ${HALO_AIRFRAME}",
        "ExecReload=/usr/bin/halo check-config ${HALO_AIRFRAME}",
        "ExecReload=/bin/kill -HUP $MAINPID",
        "User=halo",
        "SupplementaryGroups=video dialout",
        "DevicePolicy=closed",
        "DeviceAllow=char-video4linux rw",
        "DeviceAllow=/dev/ttyTHS1 rw",
        "NoNewPrivileges=yes",
        "ProtectSystem=strict",
    ] {
        assert!(u.lines().any(|l| l.trim() == line), "missing `{line}`");
    }
}

/// The unit with ExecStart pointing at the binary under test.
fn unit_for_this_build(dir: &Path) -> std::path::PathBuf {
    let text = unit().replace("/usr/bin/halo", env!("CARGO_BIN_EXE_halo"));
    let p = dir.join("halo.service");
    std::fs::write(&p, text).unwrap();
    p
}

fn analyze() -> Command {
    let exe = ["/usr/bin/systemd-analyze", "/bin/systemd-analyze"]
        .into_iter()
        .find(|p| Path::new(p).exists())
        .expect("systemd-analyze missing: run scripts/setup (installs the systemd package)");
    Command::new(exe)
}

#[test]
fn systemd_verifies_the_unit() {
    let dir = tempfile::tempdir().unwrap();
    let p = unit_for_this_build(dir.path());
    let out = analyze().arg("verify").arg(&p).output().unwrap();
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn sandbox_exposure_is_low() {
    let dir = tempfile::tempdir().unwrap();
    let p = unit_for_this_build(dir.path());
    let out = analyze()
        .args(["security", "--offline=yes", "--no-pager"])
        .arg(&p)
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    let line = text
        .lines()
        .find(|l| l.contains("Overall exposure level"))
        .unwrap_or_else(|| panic!("no exposure line in:\n{text}"));
    let score: f64 = line
        .split(':')
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("cannot read score from {line}"));
    assert!(score <= 2.0, "{line}");
}
