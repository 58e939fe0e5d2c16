//! Every bad input gives an error that names the file, the line and the column; lost values are
//! data, not errors.

use std::io::{Read, Write};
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

// ------------------------------------------------------------------ limits and ranges

#[test]
fn values_beyond_the_physical_limits_name_file_line_and_column() {
    for (from, to, col) in [("0.05", "1e300", "gyro_x"), ("0.05", "-40.5", "gyro_x"), ("9.8", "250", "acc_z")] {
        let text = format!("{HEADER}\n{ROW0}\n{}\n", ROW1.replacen(from, to, 1));
        let e = trace_err(&text);
        assert!(matches!(e.kind, DataErrorKind::OutOfRange(_)), "{to}: {e}");
        assert_at(&e, Some(3), Some(col));
    }
    let text = format!("{HEADER}\n{}\n", ROW0.replace("474", "100000"));
    let e = trace_err(&text);
    assert!(matches!(e.kind, DataErrorKind::OutOfRange(_)), "{e}");
    assert_at(&e, Some(2), Some("m3_u"));
    // At the limits: accepted.
    let text = format!("{HEADER}\n{}\n", ROW0.replacen("0.05", "40", 1).replace("474", "99999.5").replace("9.8", "-200"));
    Trace::parse(Path::new("ok.csv"), text.as_bytes()).unwrap();
}

#[test]
fn sample_index_cannot_overflow() {
    let max = qekf::trace::MAX_K;
    for bad in ["9223372036854775807", "-1", &(max + 1).to_string()] {
        let text = format!("{HEADER}\n{}\n", ROW0.replacen("0,", &format!("{bad},"), 1));
        let e = trace_err(&text);
        assert!(matches!(e.kind, DataErrorKind::OutOfRange(_)), "{bad}: {e}");
        assert_at(&e, Some(2), Some("k"));
    }
    let e = trace_err(&format!("{HEADER}\n{}\n", ROW0.replacen("0,", "99999999999999999999,", 1)));
    assert!(matches!(e.kind, DataErrorKind::NotANumber(_)), "{e}");
    // The last index allowed; nothing follows it.
    let text = format!("{HEADER}\n{}\n", ROW0.replacen("0,", &format!("{max},"), 1));
    assert_eq!(Trace::parse(Path::new("ok.csv"), text.as_bytes()).unwrap().samples[0].k, max);
    let text = format!("{HEADER}\n{}\n{}\n", ROW0.replacen("0,", &format!("{max},"), 1), ROW1.replacen("1,", &format!("{},", max - 5), 1));
    assert_at(&trace_err(&text), Some(3), Some("k"));
}

#[test]
fn a_file_over_the_byte_limit_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.csv");
    std::fs::File::create(&path).unwrap().set_len(qekf::trace::MAX_INPUT_BYTES + 1).unwrap();
    let e = Trace::load(&path).unwrap_err();
    assert!(matches!(e.kind, DataErrorKind::TooLarge(_)), "{e}");
    assert!(e.to_string().contains("big.csv"), "{e}");
    assert!(matches!(qekf::simulate::Truth::load(&path).unwrap_err().kind, DataErrorKind::TooLarge(_)));
    assert!(matches!(qekf::output::read_states(&path).unwrap_err().kind, DataErrorKind::TooLarge(_)));
    assert!(matches!(Setup::load(&path).unwrap_err().kind, DataErrorKind::TooLarge(_)));
    // The same bytes streamed (no length known up front).
    let e = Trace::parse(Path::new("bad.csv"), std::io::repeat(b'0').take(qekf::trace::MAX_INPUT_BYTES + 10)).unwrap_err();
    assert!(matches!(e.kind, DataErrorKind::TooLarge(_)), "{e}");
}

#[test]
fn a_trace_over_the_sample_limit_is_refused() {
    let n = qekf::trace::MAX_SAMPLES;
    let mut text = String::with_capacity(20 * (n + 2));
    text.push_str(HEADER);
    text.push('\n');
    for k in 0..=n {
        // Everything lost: the shortest valid row.
        text.push_str(&format!("{k},,,,,,,,,,,,,,\n"));
    }
    assert!((text.len() as u64) < qekf::trace::MAX_INPUT_BYTES, "under the byte limit, so the sample limit is what trips");
    let e = trace_err(&text);
    assert!(matches!(e.kind, DataErrorKind::TooLarge(_)), "{e}");
    assert_eq!(e.location.line, Some(n + 2), "{e}");
    // One sample fewer is accepted.
    let cut = text.rfind(&format!("\n{n},")).unwrap() + 1;
    assert_eq!(Trace::parse(Path::new("ok.csv"), text[..cut].as_bytes()).unwrap().len(), n);
}

#[test]
fn setup_o_imu_must_agree_with_t_cam() {
    // t_cam is used: o_imu is derived from it ([px, py, 0] - R_cam^T t_cam).
    let text = vendored_setup_text().replace("t_cam = [-0.0007733034, -0.005421696, 0.5557882]", "t_cam = [-0.0007733034, -0.005421696, 0.5567882]");
    let e = setup_err(&text);
    assert!(matches!(e.kind, DataErrorKind::Invalid(ref m) if m.contains("t_cam")), "{e}");
    assert_at(&e, Some(line_of(&text, "o_imu =")), Some("imu.o_imu"));
    let text = vendored_setup_text().replace("0.55580900920934884]", "0.5568090092093488]");
    assert_eq!(setup_err(&text).location.column.as_deref(), Some("imu.o_imu"));
}

#[test]
fn setup_keys_without_effect_are_refused() {
    let text = vendored_setup_text().replace("# distortion = [", "distortion = [");
    let e = setup_err(&text);
    assert!(matches!(e.kind, DataErrorKind::Invalid(ref m) if m.contains("no effect")), "{e}");
    assert_at(&e, Some(line_of(&text, "distortion = [")), Some("camera.distortion"));
    let text = vendored_setup_text().replace("gyro_lsb_dps = 0.00875", "gyro_lsb_dps = 0.0175");
    let e = setup_err(&text);
    assert!(matches!(e.kind, DataErrorKind::Invalid(ref m) if m.contains("firmware")), "{e}");
    assert_eq!(e.location.column.as_deref(), Some("imu.gyro_lsb_dps"));
}
