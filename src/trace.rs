//! Sensor traces: `trace.csv` (IMU + four markers per sample) and `rest.csv` (IMU only).
//!
//! Format: `k,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z,m1_u,m1_v,m2_u,m2_v,m3_u,m3_v,m4_u,m4_v`.
//! A lost value is data, not an error: an empty IMU field means the IMU sample is missing
//! (`imu: None`); a marker coordinate of `-1` or an empty one means that marker was not seen
//! (`markers[i]: None`). Everything else that is not a finite number is an error naming the
//! file, the line and the column.
//!
//! Limits (an input beyond them is refused with an error naming the file, line and column):
//! a file of at most [`MAX_INPUT_BYTES`] (64 MiB) and [`MAX_SAMPLES`] (1,000,000) samples; the
//! sample index k in `0..=`[`MAX_K`] (2^53), each k the previous plus one; |gyro| <=
//! [`MAX_GYRO_RAD_S`] (40 rad/s), |acc| <= [`MAX_ACC_M_S2`] (200 m/s^2) per axis; a pixel
//! coordinate is -1 (lost) or in `[0, `[`MAX_PIXEL`]`)` (1e5). These are physical bounds far
//! beyond the platform's (the vendored trace stays within 1 rad/s, 12 m/s^2 and 640x480 px), so
//! that a range error names the input instead of a buffer of the fixed-point plan.

use std::io::Read;
use std::path::{Path, PathBuf};

use nalgebra::{Vector2, Vector3};

use crate::error::{DataError, DataErrorKind};

/// The vendored real trace.
pub const VENDORED_TRACE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/stewart/trace.csv");
/// The vendored rest (calibration) IMU samples.
pub const VENDORED_REST: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/stewart/rest.csv");

/// Columns of a trace, in order.
pub const TRACE_COLUMNS: [&str; 15] =
    ["k", "gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z", "m1_u", "m1_v", "m2_u", "m2_v", "m3_u", "m3_v", "m4_u", "m4_v"];
/// Columns of a rest (IMU-only) file.
pub const REST_COLUMNS: [&str; 7] = ["k", "gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z"];

/// The marker value that means "not seen".
pub const MARKER_LOST: f64 = -1.0;

/// The largest input file (traces, truths, states CSVs) the loaders read: 64 MiB.
pub const MAX_INPUT_BYTES: u64 = 64 << 20;
/// The most samples a trace (or truth) may hold.
pub const MAX_SAMPLES: usize = 1_000_000;
/// The largest sample index k (2^53: exact in f64, and k + 1 cannot overflow).
pub const MAX_K: i64 = 1 << 53;
/// |gyro| bound per axis, rad/s.
pub const MAX_GYRO_RAD_S: f64 = 40.0;
/// |acc| bound per axis, m/s^2.
pub const MAX_ACC_M_S2: f64 = 200.0;
/// Pixel coordinates lie in [0, MAX_PIXEL) (or are -1: lost).
pub const MAX_PIXEL: f64 = 1e5;

/// Reads a whole input file, refusing one over `cap` bytes (also a device or pipe that never
/// ends, such as `/dev/zero`: at most `cap + 1` bytes are read).
pub fn read_capped(path: &Path, cap: u64) -> Result<Vec<u8>, DataError> {
    let io = |e: std::io::Error| DataError::new(path, None, None, DataErrorKind::Io(e.to_string()));
    let file = std::fs::File::open(path).map_err(io)?;
    if let Ok(m) = file.metadata() {
        if m.is_file() && m.len() > cap {
            return Err(too_large(path, m.len(), cap));
        }
    }
    let mut bytes = Vec::new();
    file.take(cap + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > cap {
        return Err(too_large(path, bytes.len() as u64, cap));
    }
    Ok(bytes)
}

fn too_large(path: &Path, len: u64, cap: u64) -> DataError {
    let what = if len > cap + 1 { format!("{len} bytes, ") } else { String::new() };
    DataError::new(path, None, None, DataErrorKind::TooLarge(format!("{what}over the limit of {cap} bytes ({} MiB)", cap >> 20)))
}

/// Parses a sample index and checks it against the previous one (no overflow: k <= MAX_K).
pub(crate) fn parse_index(file: &Path, line: usize, text: &str, previous: Option<i64>) -> Result<i64, DataError> {
    let err = |kind| DataError::new(file, Some(line), Some("k"), kind);
    let k: i64 = text.parse().map_err(|_| err(DataErrorKind::NotANumber(text.to_string())))?;
    if !(0..=MAX_K).contains(&k) {
        return Err(err(DataErrorKind::OutOfRange(format!("sample index {k} is outside 0..={MAX_K}"))));
    }
    if let Some(prev) = previous {
        if prev.checked_add(1) != Some(k) {
            return Err(err(DataErrorKind::Invalid(format!("sample index {k} does not follow {prev}"))));
        }
    }
    Ok(k)
}

/// The error for a record beyond [`MAX_SAMPLES`].
pub(crate) fn too_many_samples(file: &Path, line: usize) -> DataError {
    DataError::new(file, Some(line), None, DataErrorKind::TooLarge(format!("more than {MAX_SAMPLES} samples (the limit)")))
}

/// One IMU sample: gyro (rad/s) and accelerometer (m/s^2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Imu {
    pub gyro: Vector3<f64>,
    pub acc: Vector3<f64>,
}

/// One sample of a trace. `None` means lost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub k: i64,
    pub imu: Option<Imu>,
    /// Pixel centroid (u, v) of markers 1..4.
    pub markers: [Option<Vector2<f64>>; 4],
}

impl Sample {
    /// All four markers seen.
    pub fn markers_complete(&self) -> Option<[Vector2<f64>; 4]> {
        let [a, b, c, d] = self.markers;
        Some([a?, b?, c?, d?])
    }
}

/// A whole trace.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    pub source: PathBuf,
    pub samples: Vec<Sample>,
}

enum Field {
    Value(f64),
    Empty,
}

struct Reader<'a> {
    file: &'a Path,
}

impl Reader<'_> {
    fn err(&self, line: Option<usize>, col: Option<&str>, kind: DataErrorKind) -> DataError {
        DataError::new(self.file, line, col, kind)
    }

    /// Reads the header and all records, checking the columns against `expected`.
    fn records(&self, input: impl Read, expected: &[&str]) -> Result<Vec<(usize, csv::StringRecord)>, DataError> {
        let mut rdr = csv::ReaderBuilder::new().has_headers(true).flexible(true).trim(csv::Trim::All).from_reader(input);
        let header = rdr.headers().map_err(|e| self.err(Some(1), None, DataErrorKind::Syntax(e.to_string())))?.clone();
        let names: Vec<&str> = header.iter().collect();
        for want in expected {
            if !names.contains(want) {
                return Err(self.err(Some(1), Some(want), DataErrorKind::MissingColumn(want.to_string())));
            }
        }
        for (i, name) in names.iter().enumerate() {
            if i >= expected.len() || expected[i] != *name {
                let kind = if expected.contains(name) {
                    DataErrorKind::Invalid(format!("column `{name}` is out of order; expected: {}", expected.join(",")))
                } else {
                    DataErrorKind::ExtraColumn(name.to_string())
                };
                return Err(self.err(Some(1), Some(name), kind));
            }
        }
        let mut out = Vec::new();
        for rec in rdr.records() {
            let rec = rec.map_err(|e| {
                let line = e.position().map(|p| p.line() as usize);
                self.err(line, None, DataErrorKind::Syntax(e.to_string()))
            })?;
            let line = rec.position().map(|p| p.line() as usize).unwrap_or(0);
            if out.len() == MAX_SAMPLES {
                return Err(too_many_samples(self.file, line));
            }
            if rec.len() != expected.len() {
                let col = if rec.len() > expected.len() { None } else { Some(expected[rec.len()]) };
                return Err(self.err(Some(line), col, DataErrorKind::FieldCount { expected: expected.len(), found: rec.len() }));
            }
            out.push((line, rec));
        }
        Ok(out)
    }

    fn field(&self, line: usize, col: &str, text: &str) -> Result<Field, DataError> {
        if text.is_empty() {
            return Ok(Field::Empty);
        }
        let v: f64 = text.parse().map_err(|_| self.err(Some(line), Some(col), DataErrorKind::NotANumber(text.to_string())))?;
        if !v.is_finite() {
            return Err(self.err(Some(line), Some(col), DataErrorKind::NotFinite(v)));
        }
        Ok(Field::Value(v))
    }

    fn index(&self, line: usize, text: &str, previous: Option<i64>) -> Result<i64, DataError> {
        parse_index(self.file, line, text, previous)
    }

    /// A value within `-bound..=bound`.
    fn bounded(&self, line: usize, col: &str, v: f64, bound: f64, unit: &str) -> Result<f64, DataError> {
        if v.abs() > bound {
            return Err(self.err(Some(line), Some(col), DataErrorKind::OutOfRange(format!("{v:?} is beyond the limit of +-{bound} {unit}"))));
        }
        Ok(v)
    }

    /// IMU fields at columns 1..7: any empty field means the whole sample is missing.
    fn imu(&self, line: usize, rec: &csv::StringRecord, required: bool) -> Result<Option<Imu>, DataError> {
        let mut v = [0.0; 6];
        let mut missing = false;
        for (j, slot) in v.iter_mut().enumerate() {
            let col = TRACE_COLUMNS[1 + j];
            match self.field(line, col, &rec[1 + j])? {
                Field::Value(x) if j < 3 => *slot = self.bounded(line, col, x, MAX_GYRO_RAD_S, "rad/s")?,
                Field::Value(x) => *slot = self.bounded(line, col, x, MAX_ACC_M_S2, "m/s^2")?,
                Field::Empty if required => {
                    return Err(self.err(Some(line), Some(col), DataErrorKind::Invalid("empty IMU field in a file without lost samples".into())))
                }
                Field::Empty => missing = true,
            }
        }
        Ok((!missing).then(|| Imu { gyro: Vector3::new(v[0], v[1], v[2]), acc: Vector3::new(v[3], v[4], v[5]) }))
    }
}

impl Trace {
    /// Loads a trace file (at most [`MAX_INPUT_BYTES`] and [`MAX_SAMPLES`] samples).
    pub fn load(path: impl AsRef<Path>) -> Result<Trace, DataError> {
        let path = path.as_ref();
        let bytes = read_capped(path, MAX_INPUT_BYTES)?;
        Trace::parse(path, bytes.as_slice())
    }

    /// Loads the vendored real trace.
    pub fn vendored() -> Result<Trace, DataError> {
        Trace::load(VENDORED_TRACE)
    }

    /// Parses trace text; `path` names it in errors. Input beyond [`MAX_INPUT_BYTES`] is refused.
    pub fn parse(path: &Path, input: impl Read) -> Result<Trace, DataError> {
        let r = Reader { file: path };
        let mut bytes = Vec::new();
        input.take(MAX_INPUT_BYTES + 1).read_to_end(&mut bytes).map_err(|e| DataError::new(path, None, None, DataErrorKind::Io(e.to_string())))?;
        if bytes.len() as u64 > MAX_INPUT_BYTES {
            return Err(too_large(path, bytes.len() as u64, MAX_INPUT_BYTES));
        }
        let input = bytes.as_slice();
        let mut samples = Vec::new();
        let mut prev = None;
        for (line, rec) in r.records(input, &TRACE_COLUMNS)? {
            let k = r.index(line, &rec[0], prev)?;
            prev = Some(k);
            let imu = r.imu(line, &rec, false)?;
            let mut markers = [None; 4];
            for (m, slot) in markers.iter_mut().enumerate() {
                let mut uv = [0.0; 2];
                let mut lost = false;
                for (j, c) in uv.iter_mut().enumerate() {
                    let idx = 7 + 2 * m + j;
                    let col = TRACE_COLUMNS[idx];
                    match r.field(line, col, &rec[idx])? {
                        Field::Empty => lost = true,
                        Field::Value(x) if x == MARKER_LOST => lost = true,
                        Field::Value(x) if x < 0.0 => {
                            return Err(r.err(
                                Some(line),
                                Some(col),
                                DataErrorKind::Invalid(format!("negative pixel coordinate {x} (only -1 means lost)")),
                            ))
                        }
                        Field::Value(x) if x >= MAX_PIXEL => {
                            return Err(r.err(
                                Some(line),
                                Some(col),
                                DataErrorKind::OutOfRange(format!("pixel coordinate {x:?} is not below the limit of {MAX_PIXEL:?}")),
                            ))
                        }
                        Field::Value(x) => *c = x,
                    }
                }
                *slot = (!lost).then(|| Vector2::new(uv[0], uv[1]));
            }
            samples.push(Sample { k, imu, markers });
        }
        if samples.is_empty() {
            return Err(DataError::new(path, None, None, DataErrorKind::Invalid("the trace has no samples".into())));
        }
        Ok(Trace { source: path.to_path_buf(), samples })
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

/// Loads an IMU-only file (`rest.csv`): no lost samples allowed.
pub fn load_rest(path: impl AsRef<Path>) -> Result<Vec<Imu>, DataError> {
    let path = path.as_ref();
    let bytes = read_capped(path, MAX_INPUT_BYTES)?;
    let r = Reader { file: path };
    let mut out = Vec::new();
    let mut prev = None;
    for (line, rec) in r.records(bytes.as_slice(), &REST_COLUMNS)? {
        prev = Some(r.index(line, &rec[0], prev)?);
        out.push(r.imu(line, &rec, true)?.expect("required IMU fields are present"));
    }
    Ok(out)
}
