//! The `tlqg` command line end to end, and malformed scenario files.

use std::process::Command;

const PAPER: &str = include_str!("../scenarios/paper_car.toml");

fn tlqg(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_tlqg"))
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("tlqg-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `check` on the file parsed as XML, after asserting that its root is an
/// `<svg>`.
fn with_svg(path: &std::path::Path, check: impl FnOnce(&roxmltree::Document)) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let doc =
        roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        doc.root_element().tag_name().name(),
        "svg",
        "{}",
        path.display()
    );
    check(&doc);
}

/// The file parses as XML, its root is an `<svg>`, and it draws something.
fn well_formed_svg(path: &std::path::Path) {
    with_svg(path, |doc| {
        let drawn = doc
            .descendants()
            .filter(|n| {
                matches!(
                    n.tag_name().name(),
                    "polyline" | "path" | "polygon" | "circle"
                )
            })
            .count();
        assert!(drawn > 20, "{}: only {drawn} shapes", path.display());
    });
}

#[test]
fn plan_the_embedded_and_the_shipped_paper_car() {
    let dir = tmpdir("plan");
    let out = dir.to_str().unwrap();
    let (code, stdout, stderr) = tlqg(&["plan", "--out", out]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(stdout.contains("converged (objective 2.18151"), "{stdout}");
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("plan.json")).unwrap()).unwrap();
    assert_eq!(plan["status"], "converged");
    assert!((plan["objective"].as_f64().unwrap() - 2.1815121).abs() < 1e-6);
    assert_eq!(plan["states"].as_array().unwrap().len(), 41);
    assert_eq!(plan["states"][0].as_array().unwrap().len(), 3);
    assert_eq!(plan["controls"].as_array().unwrap().len(), 40);
    assert_eq!(plan["covariances"].as_array().unwrap().len(), 41);
    assert_eq!(plan["covariances"][5].as_array().unwrap().len(), 3);
    assert_eq!(plan["gains"].as_array().unwrap().len(), 40);
    assert_eq!(plan["gains"][0].as_array().unwrap().len(), 2);
    assert!(plan["residuals"]["primal_inf"].as_f64().unwrap() <= 1e-6);
    for svg in ["plan.svg", "convergence.svg"] {
        well_formed_svg(&dir.join(svg));
    }
    // The shipped file is the embedded one.
    let (code, stdout2, _) = tlqg(&["plan", "scenarios/paper_car.toml", "--out", out]);
    assert_eq!(code, 0);
    assert_eq!(stdout.lines().nth(1), stdout2.lines().nth(1));
}

#[test]
fn simulate_writes_statistics() {
    let dir = tmpdir("sim");
    let (code, stdout, stderr) = tlqg(&[
        "simulate",
        "--runs",
        "200",
        "--seed",
        "9",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let st: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("stats.json")).unwrap()).unwrap();
    assert_eq!(st["runs"], 200);
    assert_eq!(st["seed"], 9);
    assert!(st["cost_mean"].as_f64().unwrap() > st["nominal_cost"].as_f64().unwrap());
    for svg in ["execution.svg", "estimate.svg"] {
        well_formed_svg(&dir.join(svg));
    }
    let (code, _, stderr) = tlqg(&["simulate", "--seed", "abc"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("invalid value 'abc'"), "{stderr}");
    let (code, _, stderr) = tlqg(&["simulate", "--runs", "0"]);
    assert_eq!(code, 2, "{stderr}");
}

/// Each malformed file: exit code 2 and a message naming the problem.
#[test]
fn malformed_scenarios_are_rejected_with_the_field_and_line() {
    let cases: &[(&str, &str, &str, &[&str])] = &[
        (
            "syntax",
            "horizon = 40",
            "horizon = ",
            &[":23: task.horizon:"],
        ),
        (
            "unknown field",
            "horizon = 40",
            "horizon = 40\nspeed = 3",
            &[":24: task.speed:", "unknown field `speed`"],
        ),
        (
            "wrong size",
            "start = [2.0, -1.0, 0.0]",
            "start = [2.0, -1.0]",
            &["task.start", "has 2 entries", "unicycle state has 3"],
        ),
        (
            "goal margin beyond the radius",
            "goal_radius = 0.1",
            "goal_radius = 0.1\ngoal_margin = 0.1",
            &["task.goal_margin", "must be below goal_radius"],
        ),
        (
            "negative zone margin",
            "radius = 0.4",
            "radius = 0.4\nmargin = -0.1",
            &["keep_out[0].margin", "must not be negative"],
        ),
        (
            "huge horizon",
            "horizon = 40",
            "horizon = 1000000000",
            &["task.horizon", "at most 100000"],
        ),
        (
            "nan",
            "dt = 0.1",
            "dt = nan",
            &[":6: model.dt", "not a finite number"],
        ),
        (
            "negative variance",
            "base_var = 0.01 ",
            "base_var = -0.01 ",
            &["sensors[0].base_var", "must be positive"],
        ),
        (
            "horizon 0",
            "horizon = 40",
            "horizon = 0",
            &["task.horizon", "at least 1"],
        ),
        (
            "too far",
            "goal = [3.0, 1.0, 0.0]",
            "goal = [30.0, 1.0, 0.0]",
            &["task.goal", "out of reach", "short by"],
        ),
        (
            "start in zone",
            "start = [2.0, -1.0, 0.0]",
            "start = [2.4, 0.1, 0.0]",
            &["inside keep-out zone 0"],
        ),
        (
            "no landmarks",
            "landmarks = [[1.2, 0.4], [4.0, 0.6]]",
            "landmarks = []",
            &["sensors[0].landmarks", "no landmarks"],
        ),
        (
            "bad kind",
            "kind = \"unicycle\"",
            "kind = \"tank\"",
            &["model.kind", "unknown model kind \"tank\""],
        ),
        (
            "wrong type",
            "horizon = 40",
            "horizon = \"forty\"",
            &[":23: task.horizon:", "invalid type"],
        ),
        (
            "fractional horizon",
            "horizon = 40",
            "horizon = 40.5",
            &[":23: task.horizon:", "invalid type: floating point `40.5`"],
        ),
        (
            "a landmark with three coordinates",
            "landmarks = [[1.2, 0.4], [4.0, 0.6]]",
            "landmarks = [[1.2, 0.4], [4.0, 0.6, 1.0]]",
            &[":15: sensors[0].landmarks:", "invalid length 3", "[x, y]"],
        ),
        (
            "a zone centre with three coordinates",
            "center = [2.4, 0.1]",
            "center = [2.4, 0.1, 0.0]",
            &[":28: keep_out[0].center:", "invalid length 3"],
        ),
        (
            "a missing field",
            "horizon = 40\n",
            "",
            &["task.horizon:", "missing field `horizon`"],
        ),
        (
            "a misspelt table",
            "[policy]",
            "[polcy]",
            &[":31: polcy:", "unknown field `polcy`"],
        ),
        (
            "multistart not a boolean",
            "state_weight = [1.0, 1.0, 1.0]",
            "state_weight = [1.0, 1.0, 1.0]\n[solver]\nmultistart = 1",
            &[":34:", "multistart", "invalid type", "expected a boolean"],
        ),
    ];
    let dir = tmpdir("bad");
    for (name, from, to, expect) in cases {
        assert!(
            PAPER.contains(from),
            "{name}: fixture text {from:?} not found"
        );
        let path = dir.join(format!("{}.toml", name.replace(' ', "_")));
        std::fs::write(&path, PAPER.replacen(from, to, 1)).unwrap();
        let (code, stdout, stderr) = tlqg(&[
            "plan",
            path.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert_eq!(code, 2, "{name}: exit code {code}\n{stdout}{stderr}");
        for e in *expect {
            assert!(stderr.contains(e), "{name}: {e:?} not in {stderr:?}");
        }
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
    }
    let (code, _, stderr) = tlqg(&["plan", "does/not/exist.toml"]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("cannot read does/not/exist.toml"),
        "{stderr}"
    );
}

#[test]
fn check_and_the_separation_experiment() {
    let (code, stdout, stderr) = tlqg(&["check"]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(
        stdout.contains("covariance step: second derivatives"),
        "{stdout}"
    );
    assert!(stdout.contains("all derivatives agree"), "{stdout}");
    let dir = tmpdir("sep");
    let (code, stdout, stderr) = tlqg(&[
        "experiment",
        "separation",
        "--runs",
        "200",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("separation.json")).unwrap())
            .unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    assert!(rows[3]["ratio"].as_f64().unwrap() < rows[0]["ratio"].as_f64().unwrap());
    // At eps = 0.125 no run of 200 leaves the tube: the table and the JSON
    // give the bound P < 1/N instead of NaN.
    assert!(!stdout.contains("NaN"), "{stdout}");
    assert_eq!(rows[3]["tube_exit"].as_f64(), Some(0.0), "{stdout}");
    assert!(rows[3]["scaled_log_exit"].is_null());
    let bound = -0.125f64 * 0.125 * 200f64.ln();
    assert!((rows[3]["scaled_log_exit_upper_bound"].as_f64().unwrap() - bound).abs() < 1e-12);
    assert!(stdout.contains("(no exits)"), "{stdout}");
    well_formed_svg(&dir.join("separation.svg"));
    let (code, _, _) = tlqg(&["experiment", "separation", "--delta", "-1"]);
    assert_eq!(code, 2);
}

/// A reader that closes the pipe early (`tlqg plan | head -1`) neither
/// stops the work nor panics: the files are written and the exit code is
/// the solve's.
#[test]
fn a_closed_standard_output_is_not_a_panic() {
    let dir = tmpdir("closed-stdout");
    let mut child = Command::new(env!("CARGO_BIN_EXE_tlqg"))
        .args(["plan", "--out", dir.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("runs");
    // Close the read end before the solve (tens of milliseconds) prints.
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("waits");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    for f in ["plan.json", "plan.svg", "convergence.svg"] {
        assert!(dir.join(f).is_file(), "{f} not written");
    }
}

/// Values that overflow the evaluations (a noise growth of `1e308` per
/// squared distance, a keep-out zone centred at `1e308`) end in the
/// non-finite-evaluation status with its exit code, and the figures are
/// still drawn: their axes leave out what no figure can show (plotters'
/// tick placement never ended on such ranges).
#[test]
fn overflowing_values_end_with_a_status_and_the_figures() {
    let cases = [
        ("var_per_dist2 = 0.1", "var_per_dist2 = 1e308"),
        ("center = [2.4, 0.1]", "center = [1e308, 0.1]"),
    ];
    for (i, (from, to)) in cases.iter().enumerate() {
        assert!(PAPER.contains(from), "{from}");
        let dir = tmpdir(&format!("overflow{i}"));
        let file = dir.join("s.toml");
        std::fs::write(&file, PAPER.replacen(from, to, 1)).unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_tlqg"))
            .args([
                "plan",
                file.to_str().unwrap(),
                "--out",
                dir.to_str().unwrap(),
            ])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("runs");
        let start = std::time::Instant::now();
        while child.try_wait().expect("waits").is_none() {
            if start.elapsed() > std::time::Duration::from_secs(120) {
                child.kill().ok();
                panic!("{to}: still running after 120 s");
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let out = child.wait_with_output().expect("waits");
        let (stdout, stderr) = (
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr),
        );
        assert_eq!(out.status.code(), Some(1), "{to}: {stdout}{stderr}");
        assert!(stdout.contains("non-finite evaluation"), "{to}: {stdout}");
        assert!(!stderr.contains("panicked"), "{to}: {stderr}");
        for svg in ["plan.svg", "convergence.svg"] {
            let path = dir.join(svg);
            // No coordinate is a NaN or an infinity.
            with_svg(&path, |doc| {
                for n in doc.descendants() {
                    for a in n.attributes() {
                        let v = a.value();
                        assert!(
                            !v.contains("NaN") && !v.contains("inf"),
                            "{}: {}={v}",
                            path.display(),
                            a.name()
                        );
                    }
                }
            });
        }
    }
}

/// The separation figure refuses inputs it cannot draw with an error that
/// says why, not a panic.
#[test]
fn the_separation_figure_refuses_empty_or_mismatched_inputs() {
    let path = tmpdir("separation-bad").join("s.svg");
    for (eps, ratio, exit) in [
        (&[][..], &[][..], &[][..]),
        (&[0.1, 0.2][..], &[1.0][..], &[0.0, 0.0][..]),
    ] {
        let e = tlqg::plot::separation_svg(&path, "t", eps, ratio, exit).expect_err("refused");
        assert!(
            e.message.contains("one ratio and one exit value per eps"),
            "{e}"
        );
    }
    tlqg::plot::separation_svg(&path, "t", &[0.1, 0.3], &[0.5, 1.2], &[-1.0, -0.8]).expect("draws");
}
