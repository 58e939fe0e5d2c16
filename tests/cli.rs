//! The `qekf` binary: the summary's `health:` and `gate:` lines, outputs that are inputs,
//! oversized inputs, range errors naming the input, the one default word length, the `--lanes`
//! help; and the replay stopping on a backend error or a non-finite state.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use qekf::ekf::engine::{Correction, EngineError, Measurement};
use qekf::ekf::model::{StateMat, StateVec};
use qekf::ekf::{try_replay, CovarianceEngine, Filter, LossPolicy, ReplayError, Variant};
use qekf::setup::Setup;
use qekf::trace::{Trace, VENDORED_TRACE};

fn qekf(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_qekf")).args(args).output().expect("run qekf")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn ok(args: &[&str]) -> (String, String) {
    let o = qekf(args);
    assert!(o.status.success(), "qekf {args:?} failed: {}", text(&o.stderr));
    (text(&o.stdout), text(&o.stderr))
}

/// Runs a command that must fail; returns its stderr.
fn fails(args: &[&str]) -> String {
    let o = qekf(args);
    assert!(!o.status.success(), "qekf {args:?} should fail; stdout: {}", text(&o.stdout));
    let e = text(&o.stderr);
    assert!(e.contains("error:"), "{e}");
    assert!(!e.contains("panicked"), "a panic, not an error: {e}");
    e
}

fn gate_lines(s: &str) -> Vec<&str> {
    s.lines().filter(|l| l.starts_with("gate:")).collect()
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

#[test]
fn gate_and_health_lines_with_gate_on_and_off() {
    let (out, _) = ok(&["replay"]);
    assert_eq!(gate_lines(&out), ["gate: rejected gyro 0, acc 0, marker 0 (groups)"], "{out}");
    let health: Vec<&str> = out.lines().filter(|l| l.starts_with("health:")).collect();
    assert_eq!(
        health,
        ["health: saturations 0, gate rejections 0 (groups), Cholesky failures 0, bus/simulator errors 0, out-of-envelope steps 0"],
        "{out}"
    );
    assert!(out.contains("reference_states.csv: matches"), "{out}");
    let (out, _) = ok(&["replay", "--gate", "off"]);
    assert_eq!(gate_lines(&out), ["gate: off"], "{out}");
    assert!(out.contains("reference_states.csv: matches"), "{out}");
    let (out, _) = ok(&["replay", "--engine", "fixed"]);
    assert_eq!(gate_lines(&out).len(), 1, "{out}");
    assert!(out.lines().any(|l| l.starts_with("health: saturations ")), "{out}");
    assert!(fails(&["replay", "--gate", "maybe"]).contains("maybe"));
}

#[test]
fn with_out_the_summary_goes_to_stderr() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("states.csv");
    for gate in ["on", "off"] {
        let (out, err) = ok(&["replay", "--gate", gate, "--out", p(&csv)]);
        assert!(gate_lines(&out).is_empty(), "stdout: {out}");
        assert_eq!(gate_lines(&err).len(), 1, "stderr: {err}");
        assert!(err.lines().any(|l| l.starts_with("health:")), "{err}");
        assert!(err.contains("reference_states.csv: matches"), "{err}");
        let rows = qekf::output::read_states(&csv).unwrap();
        assert_eq!(rows.len(), 255);
    }
    // Written through a temporary file that is renamed: nothing else is left in the directory.
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, ["states.csv"]);
}

fn copy_of_trace(dir: &Path) -> PathBuf {
    let t = dir.join("trace.csv");
    std::fs::copy(VENDORED_TRACE, &t).unwrap();
    t
}

#[test]
fn an_output_that_is_an_input_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let trace = copy_of_trace(dir.path());
    let before = std::fs::read(&trace).unwrap();
    // The same file under another spelling.
    let other = dir.path().join(".").join("trace.csv");
    for out in [&trace, &other] {
        let e = fails(&["replay", "--trace", p(&trace), "--out", p(out)]);
        assert!(e.contains("is also the input --trace"), "{e}");
    }
    let e = fails(&["replay", "--calibration", p(&trace), "--vcd", p(&trace), "--engine", "verilator"]);
    assert!(e.contains("--calibration"), "{e}");
    let e = fails(&["plan", "--setup", qekf::setup::VENDORED_SETUP, "--emit-rust", qekf::setup::VENDORED_SETUP]);
    assert!(e.contains("is also the input --setup"), "{e}");
    let e = fails(&["sweep", "--trace", p(&trace), "--plot", p(&trace)]);
    assert!(e.contains("--plot"), "{e}");
    let e = fails(&["cycles", "--trace", p(&trace), "--out", p(&trace)]);
    assert!(e.contains("--out"), "{e}");
    let e = fails(&["evaluate", "--trace", p(&trace), "--truth", p(&trace), "--errors-out", p(&trace)]);
    assert!(e.contains("--errors-out"), "{e}");
    assert_eq!(std::fs::read(&trace).unwrap(), before, "the input is untouched");
    // Two outputs onto one file that does not exist yet (compared by directory and name).
    let truth = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/stewart/experiments/exp01_truth.csv");
    let f = dir.path().join("new.csv");
    let g = dir.path().join("sub").join("..").join("new.csv");
    std::fs::create_dir(dir.path().join("sub")).unwrap();
    let e = fails(&["simulate", "--truth", p(&truth), "--out", p(&f), "--truth-out", p(&g)]);
    assert!(e.contains("are the same file"), "{e}");
    let e = fails(&["simulate", "--truth", p(&truth), "--out", p(&truth)]);
    assert!(e.contains("is also the input --truth"), "{e}");
    assert!(!f.exists());
}

#[test]
fn oversized_inputs_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let big = dir.path().join("big.csv");
    let f = std::fs::File::create(&big).unwrap();
    f.set_len(qekf::trace::MAX_INPUT_BYTES + 1).unwrap(); // sparse: no disk used
    let e = fails(&["replay", "--trace", p(&big)]);
    assert!(e.contains("over the limit of 67108864 bytes (64 MiB)") && e.contains("big.csv"), "{e}");
    let e = fails(&["replay", "--calibration", p(&big), "--engine", "fixed"]);
    assert!(e.contains("over the limit"), "{e}");
    // A device that never ends is read up to the limit only.
    let e = fails(&["replay", "--trace", "/dev/zero"]);
    assert!(e.contains("/dev/zero") && e.contains("over the limit"), "{e}");
    let e = fails(&["replay", "--setup", p(&big)]);
    assert!(e.contains("over the limit of 1048576 bytes"), "{e}");
    let e = fails(&["simulate", "--scenario", "long", "--long-samples", "1000001", "--out", p(&dir.path().join("l.csv"))]);
    assert!(e.contains("1000001"), "{e}");
}

#[test]
fn a_value_out_of_range_names_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("t.csv");
    let vendored = std::fs::read_to_string(VENDORED_TRACE).unwrap();
    let mut lines: Vec<String> = vendored.lines().map(str::to_owned).collect();
    let mut f: Vec<&str> = lines[2].split(',').collect();
    f[2] = "1e300";
    lines[2] = f.join(",");
    std::fs::write(&trace, lines.join("\n") + "\n").unwrap();
    // The fixed engine used to fail in its plan ("buffer H: frac_bits -532"), naming no input.
    let e = fails(&["replay", "--engine", "fixed", "--trace", p(&trace)]);
    assert!(e.contains(&format!("{}:3 (column `gyro_y`)", trace.display())) && e.contains("out of range") && e.contains("1e300"), "{e}");
}

#[test]
fn one_default_word_length_for_every_command() {
    for cmd in ["replay", "plan", "codegen", "synth", "cycles", "evaluate"] {
        let (help, _) = ok(&[cmd, "--help"]);
        let at = help.find("--word-bits").unwrap_or_else(|| panic!("{cmd}: no --word-bits"));
        let rest = &help[at..];
        let default = &rest[rest.find("[default: ").unwrap_or_else(|| panic!("{cmd}: no default"))..];
        assert!(default.starts_with(&format!("[default: {}]", qekf::cli::DEFAULT_WORD_BITS)), "{cmd}: {}", &default[..20]);
    }
    assert_eq!(qekf::cli::DEFAULT_WORD_BITS, qekf::hw::coproc::DEFAULT_WORD_BITS);
}

#[test]
fn lanes_help_lists_the_builds() {
    let built = qekf::cli::lanes_built_text();
    for &(w, l) in qekf::hw::coproc::COPROC_BUILDS.iter() {
        let group = built.split("; ").find(|g| g.split(" at W = ").next().unwrap().split(", ").any(|x| x == l.to_string())).unwrap();
        assert!(group.split(" at W = ").nth(1).unwrap().split(", ").any(|x| x == w.to_string()), "{w}, {l} missing from {built}");
    }
    for cmd in ["replay", "codegen", "synth", "cycles"] {
        let (help, _) = ok(&[cmd, "--help"]);
        let flat = help.split_whitespace().collect::<Vec<_>>().join(" ");
        assert!(flat.contains(&built), "{cmd}: {help}");
    }
}

// ------------------------------------------------------------------ the replay stops

/// An f64 engine that fails (or produces NaN) at a chosen update.
struct Faulty {
    inner: qekf::ekf::F64Published,
    updates: usize,
    at: usize,
    fault: Fault,
}

#[derive(Clone, Copy)]
enum Fault {
    Bus,
    Nan,
    Pivot,
}

impl CovarianceEngine for Faulty {
    fn name(&self) -> String {
        "faulty".into()
    }
    fn reset(&mut self, p0: &StateMat) {
        self.inner.reset(p0)
    }
    fn predict(&mut self, a: &StateMat, q: &StateVec) -> Result<(), EngineError> {
        self.inner.predict(a, q)
    }
    fn update(&mut self, m: &Measurement) -> Result<Correction, EngineError> {
        self.updates += 1;
        let mut c = self.inner.update(m)?;
        if self.updates == self.at {
            match self.fault {
                Fault::Bus => return Err(EngineError::Backend("bus error: HRESP ERROR at 0x40".into())),
                Fault::Pivot => return Err(EngineError::NotPositiveDefinite { pivot: 3, value: -1.0 }),
                Fault::Nan => c.dx[11] = f64::NAN,
            }
        }
        Ok(c)
    }
    fn covariance(&self) -> StateMat {
        self.inner.covariance()
    }
}

fn faulty_replay(fault: Fault) -> (Result<qekf::ekf::Replay, ReplayError>, usize) {
    let engine = Faulty { inner: qekf::ekf::F64Published::new(&StateMat::zeros()), updates: 0, at: 5, fault };
    let mut f = Filter::new(Setup::vendored().unwrap(), Variant::Published, LossPolicy::ReuseLast, engine);
    let trace = Trace::vendored().unwrap();
    let r = try_replay(&mut f, &trace, |_| {});
    (r, f.stats.steps)
}

#[test]
fn a_bus_error_ends_the_run() {
    let (r, steps) = faulty_replay(Fault::Bus);
    let e = r.unwrap_err();
    assert!(matches!(e, ReplayError::Engine { k: 5, error: EngineError::Backend(_), .. }), "{e}");
    assert!(e.to_string().contains("step k = 5") && e.to_string().contains("HRESP"), "{e}");
    assert_eq!(steps, 5, "no step after the error");
}

#[test]
fn a_non_finite_state_ends_the_run() {
    let (r, _) = faulty_replay(Fault::Nan);
    let e = r.unwrap_err();
    assert!(matches!(&e, ReplayError::NonFinite { k: 5, what, .. } if what == "state x11"), "{e}");
}

#[test]
fn a_failed_pivot_is_counted_and_the_run_goes_on() {
    let (r, _) = faulty_replay(Fault::Pivot);
    let r = r.unwrap();
    assert_eq!(r.stats.failures, 1);
    assert_eq!(r.stats.backend_errors, 0);
    assert_eq!(r.rows.len(), 255);
}

#[test]
fn a_failed_write_leaves_the_target_as_it_was() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("out.csv");
    std::fs::write(&target, "old").unwrap();
    let e = qekf::output::write_file(&target, |w| {
        w.write_all(b"half")?;
        Err(std::io::Error::other("disk full"))
    });
    assert!(e.is_err());
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "old");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "the temporary file is removed");
    qekf::output::write_file(&target, |w| w.write_all(b"new")).unwrap();
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "new");
}

/// `qekf codegen` names the files in its output directory it did not write (left from an older
/// generation), and leaves them there.
#[test]
fn codegen_names_stale_files_and_keeps_them() {
    let dir = tempfile::tempdir().unwrap();
    let stale = dir.path().join("qekf_coproc_w26_core_op_p.v");
    let other = dir.path().join("notes.txt");
    std::fs::write(&stale, "// old\n").unwrap();
    std::fs::write(&other, "mine\n").unwrap();
    let out = dir.path().to_str().unwrap();
    let (stdout, stderr) = ok(&["codegen", "--out", out]);
    assert!(stdout.contains("qekf_regs.h"), "{stdout}");
    assert!(stderr.contains("qekf_coproc_w26_core_op_p.v was not written"), "{stderr}");
    assert!(!stderr.contains("notes.txt"), "only the generator's names: {stderr}");
    assert!(!stderr.contains("qekf_regs.h"), "{stderr}");
    assert!(stale.exists() && other.exists(), "nothing is removed");
}
