//! Every bad input gives an error that names the file, the line and the column; lost values are
//! data, not errors.

use std::io::Write;
use std::path::{Path, PathBuf};

use qekf::error::{DataError, DataErrorKind};
use qekf::setup::{Setup, VENDORED_SETUP};
use qekf::trace::{Trace, VENDORED_TRACE};

const HEADER: &str = "k,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z,m1_u,m1_v,m2_u,m2_v,m3_u,m3_v,m4_u,m4_v";
const ROW0: &str = "0,0.05,-0.09,-0.02,0.03,0.2,9.8,183,237,328,91,474,237,327,415";
const ROW1: &str = "1,0.05,-0.08,-0.01,0.06,0.2,9.8,183,237,328,91,474,237,327,415";

fn trace_err(text: &str) -> DataError {
    Trace::parse(Path::new("bad.csv"), text.as_bytes()).expect_err("should be rejected")
}

fn assert_at(e: &DataError, line: Option<usize>, column: Option<&str>) {
    assert_eq!(e.location.file, PathBuf::from(if e.location.file.ends_with("bad.toml") { "bad.toml" } else { "bad.csv" }));
    assert_eq!(e.location.line, line, "{e}");
    assert_eq!(e.location.column.as_deref(), column, "{e}");
    let msg = e.to_string();
    assert!(msg.contains("bad."), "message names the file: {msg}");
}

#[test]
fn missing_column() {
    let text = format!("{}\n{}\n", HEADER.replace(",m3_v", ""), ROW0);
    let e = trace_err(&text);
    assert_eq!(e.kind, DataErrorKind::MissingColumn("m3_v".into()));
    assert_at(&e, Some(1), Some("m3_v"));
}

#[test]
fn extra_column() {
    let text = format!("{HEADER},temperature\n{ROW0},21\n");
    let e = trace_err(&text);
    assert_eq!(e.kind, DataErrorKind::ExtraColumn("temperature".into()));
    assert_at(&e, Some(1), Some("temperature"));
}

#[test]
fn short_row() {
    let text = format!("{HEADER}\n{ROW0}\n1,0.05,-0.08\n");
    let e = trace_err(&text);
    assert_eq!(e.kind, DataErrorKind::FieldCount { expected: 15, found: 3 });
    assert_at(&e, Some(3), Some("gyro_z"));
}

#[test]
fn long_row() {
    let text = format!("{HEADER}\n{ROW0},7\n");
    let e = trace_err(&text);
    assert_eq!(e.kind, DataErrorKind::FieldCount { expected: 15, found: 16 });
    assert_at(&e, Some(2), None);
}

#[test]
fn non_numeric_text() {
    let text = format!("{HEADER}\n{ROW0}\n{}\n", ROW1.replace("9.8", "nine"));
    let e = trace_err(&text);
    assert_eq!(e.kind, DataErrorKind::NotANumber("nine".into()));
    assert_at(&e, Some(3), Some("acc_z"));
}

#[test]
fn nan_and_infinity() {
    for bad in ["NaN", "inf", "-inf", "nan"] {
        let text = format!("{HEADER}\n{}\n", ROW0.replacen("0.05", bad, 1));
        let e = trace_err(&text);
        assert!(matches!(e.kind, DataErrorKind::NotFinite(_)), "{bad}: {e}");
        assert_at(&e, Some(2), Some("gyro_x"));
    }
    let text = format!("{HEADER}\n{}\n", ROW0.replace("474", "NaN"));
    assert_at(&trace_err(&text), Some(2), Some("m3_u"));
}

#[test]
fn negative_pixel_other_than_minus_one() {
    let text = format!("{HEADER}\n{}\n", ROW0.replace("415", "-3"));
    let e = trace_err(&text);
    assert!(matches!(e.kind, DataErrorKind::Invalid(_)));
    assert_at(&e, Some(2), Some("m4_v"));
}

#[test]
fn broken_sample_index() {
    let text = format!("{HEADER}\n{ROW0}\n{}\n", ROW1.replacen("1,", "5,", 1));
    let e = trace_err(&text);
    assert_at(&e, Some(3), Some("k"));
}

#[test]
fn empty_trace() {
    let e = trace_err(&format!("{HEADER}\n"));
    assert!(matches!(e.kind, DataErrorKind::Invalid(_)));
}

#[test]
fn lost_values_are_options_not_errors() {
    let lost_imu = "1,,,,,,,183,237,328,91,474,237,327,415";
    let lost_marker = "2,0.05,-0.08,-0.01,0.06,0.2,9.8,183,237,-1,-1,474,237,,415";
    let t = Trace::parse(Path::new("ok.csv"), format!("{HEADER}\n{ROW0}\n{lost_imu}\n{lost_marker}\n").as_bytes()).unwrap();
    assert!(t.samples[0].imu.is_some() && t.samples[0].markers_complete().is_some());
    assert!(t.samples[1].imu.is_none());
    assert!(t.samples[1].markers_complete().is_some());
    let m = t.samples[2].markers;
    assert!(m[0].is_some() && m[1].is_none() && m[2].is_some() && m[3].is_none());
    assert!(t.samples[2].markers_complete().is_none());
    // a partially empty IMU sample is a missing IMU sample
    let partial = "1,0.05,,-0.01,0.06,0.2,9.8,183,237,328,91,474,237,327,415";
    let t = Trace::parse(Path::new("ok.csv"), format!("{HEADER}\n{ROW0}\n{partial}\n").as_bytes()).unwrap();
    assert!(t.samples[1].imu.is_none());
}

#[test]
fn missing_file_names_the_file() {
    let e = Trace::load("/nonexistent/trace.csv").unwrap_err();
    assert!(matches!(e.kind, DataErrorKind::Io(_)));
    assert!(e.to_string().contains("/nonexistent/trace.csv"));
    assert!(Setup::load("/nonexistent/setup.toml").is_err());
}

fn vendored_setup_text() -> String {
    std::fs::read_to_string(VENDORED_SETUP).unwrap()
}

fn setup_err(text: &str) -> DataError {
    Setup::parse(Path::new("bad.toml"), text).expect_err("should be rejected")
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).expect("needle in setup") + 1
}

#[test]
fn setup_wrong_matrix_shape() {
    let text = vendored_setup_text().replace("[0.0, 0.0, 1.0]]\nr_cam", "[0.0, 0.0]]\nr_cam");
    let e = setup_err(&text);
    assert!(matches!(e.kind, DataErrorKind::Shape { .. }), "{e}");
    assert_at(&e, Some(line_of(&text, "k_int =")), Some("camera.k_int"));
}

#[test]
fn setup_wrong_vector_length() {
    let text = vendored_setup_text().replace("t_cam = [-0.0007733034, -0.005421696, 0.5557882]", "t_cam = [-0.0007733034, -0.005421696]");
    let e = setup_err(&text);
    assert!(matches!(e.kind, DataErrorKind::Shape { .. }), "{e}");
    assert_at(&e, Some(line_of(&text, "t_cam =")), Some("camera.t_cam"));
}

#[test]
fn setup_non_orthonormal_rotation() {
    let text = vendored_setup_text().replace("[0.0, 0.0, 1.0]]\n# IMU offset", "[0.0, 0.0, 1.2]]\n# IMU offset");
    let e = setup_err(&text);
    assert!(matches!(e.kind, DataErrorKind::NotOrthonormal { .. }), "{e}");
    assert_at(&e, Some(line_of(&text, "r_imu =")), Some("imu.r_imu"));
}

#[test]
fn setup_reflection_is_not_a_rotation() {
    let text = vendored_setup_text().replace("[0.0, 0.0, 1.0]]\n# IMU offset", "[0.0, 0.0, -1.0]]\n# IMU offset");
    assert!(matches!(setup_err(&text).kind, DataErrorKind::NotOrthonormal { .. }));
}

#[test]
fn setup_nan_and_infinity() {
    let text = vendored_setup_text().replace("ts = 1.2", "ts = nan");
    let e = setup_err(&text);
    assert!(matches!(e.kind, DataErrorKind::NotFinite(_)), "{e}");
    assert_at(&e, Some(line_of(&text, "ts = nan")), Some("filter.ts"));
    let text = vendored_setup_text().replace("r_top = 0.25", "r_top = inf");
    assert!(matches!(setup_err(&text).kind, DataErrorKind::NotFinite(_)));
}

#[test]
fn setup_missing_and_unknown_keys() {
    let text = vendored_setup_text().replace("ts = 1.2", "");
    let e = setup_err(&text);
    assert!(matches!(e.kind, DataErrorKind::Syntax(ref m) if m.contains("ts")), "{e}");
    let text = vendored_setup_text().replace("ts = 1.2", "ts = 1.2\ntss = 3");
    let e = setup_err(&text);
    assert!(matches!(e.kind, DataErrorKind::Syntax(ref m) if m.contains("tss")), "{e}");
    assert_eq!(e.location.line, Some(line_of(&text, "tss")));
}

#[test]
fn setup_invalid_values() {
    for (from, to, key) in [
        ("ts = 1.2", "ts = -1.2", "filter.ts"),
        ("0.001, 0.001]", "0.001, -0.001]", "filter.qz_diag"),
        ("qx_diag_count = 19", "qx_diag_count = 26", "filter.qx_diag_count"),
    ] {
        let text = vendored_setup_text().replace(from, to);
        let e = setup_err(&text);
        assert!(matches!(e.kind, DataErrorKind::Invalid(_)), "{key}: {e}");
        assert_eq!(e.location.column.as_deref(), Some(key));
    }
}

#[test]
fn vendored_files_load() {
    Setup::load(VENDORED_SETUP).unwrap();
    assert_eq!(Trace::load(VENDORED_TRACE).unwrap().len(), 255);
    assert_eq!(qekf::trace::load_rest(qekf::trace::VENDORED_REST).unwrap().len(), 100);
}

#[test]
fn states_csv_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("states.csv");
    let mut f = std::fs::File::create(&path).unwrap();
    writeln!(f, "k,x0,x1").unwrap();
    let e = qekf::output::read_states(&path).unwrap_err();
    assert!(matches!(e.kind, DataErrorKind::MissingColumn(_)));
    assert_eq!(e.location.line, Some(1));
}
