//! A seeded, deterministic measurement simulator: from a truth trajectory (pose over time) it
//! derives the full kinematic state and produces the sensor trace the filter reads, through
//! exactly the filter's own measurement model (`ALGORITHM.md`, steps 7-10):
//!
//! - gyro `R_imu w + b_g`, accelerometer `R_imu R(q)^T (a + g + (S(w)S(w) + S(wa)) o_imu) + b_a`
//!   (computed by [`crate::ekf::model::linearise`] on the truth state, so the two cannot drift
//!   apart);
//! - marker pixels `m_i ~ K_int R_cam R(q)^T (xi_i - p)` (projective), which makes the filter's
//!   camera constraint `S(m_i) K_int R_cam R(q)^T (xi_i - p)` vanish at the truth;
//! - white Gaussian noise and the setup's biases.
//!
//! The paper's sensor data was not published: traces made here are simulated sensors on (real
//! or generated) truth trajectories, not the paper's measurements.
//!
//! Kinematics. The truth gives p and roll/pitch/yaw at each sample. v and a are the first and
//! second time derivatives of p (world frame, as the state transition p' = v, v' = a treats
//! them). The state transition integrates q with `q' = 0.5 q * [0, w]` (eq. 18, `predict_state`),
//! which makes w the body-frame angular rate of the attitude R(q) (body to world); the default
//! [`RateFrame::Body`] derives `w = 2 vec(q^* q')` and `wa = w' = 2 vec(q^* q'')` accordingly.
//! [`RateFrame::World`] gives `R(q) w` and `R(q) wa` instead. Derivatives come from local
//! least-squares polynomial fits (Savitzky-Golay, [`Smoothing`]) of p and of the quaternion
//! components; the pose in the state stays the unsmoothed truth.
//!
//! Noise. IMU rows: N(0, diag(var)) with the setup's Qz (default) or Tables 6/8 of the paper.
//! Camera: by default the pixel noise is drawn so that the filter's constraint rows get exactly
//! the covariance Qz[6..14] it assumes: constraint row 0 of marker i is `w_z (v - v_true)` and
//! row 1 is `-w_z (u - u_true)` (w = K_int R_cam R(q)^T (xi - p), w_z the marker's depth), so
//! `sigma_v = sqrt(Qz[6+2i]) / w_z` and `sigma_u = sqrt(Qz[7+2i]) / w_z` (~0.06 px on this
//! setup); a fixed pixel sigma can be asked for instead, and pixels can be rounded to integers
//! like the real centroids. Every standard deviation is multiplied by `scale` (0 = noise off).
//! The random stream is StdRng seeded with the seed (reproducible for a given Cargo.lock), and
//! each sample draws its 6 IMU and 8 pixel variates whether or not they are lost, so two
//! scenarios with the same seed share their noise on the samples both keep.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, SVector, Vector2, Vector3, Vector4};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

use crate::ekf::model::{self, idx, StateVec, Variant};
use crate::error::{DataError, DataErrorKind};
use crate::platform::{quat_conj, quat_from_rpy, quat_mul, KinematicsError, Platform, Pose};
use crate::setup::Setup;
use crate::trace::{Imu, Sample, Trace, TRACE_COLUMNS};

/// Columns of a truth file (`expNN_truth.csv`): position (m), roll/pitch/yaw (rad).
pub const TRUTH_COLUMNS: [&str; 7] = ["k", "p_x", "p_y", "p_z", "roll", "pitch", "yaw"];

/// Image size of the camera (Logitech C270 at 640x480): markers outside are lost.
pub const IMAGE_SIZE: (f64, f64) = (640.0, 480.0);

/// The vendored truth of experiment `n` (1, 2, 3).
pub fn vendored_truth(n: u32) -> PathBuf {
    PathBuf::from(format!("{}/data/stewart/experiments/exp{n:02}_truth.csv", env!("CARGO_MANIFEST_DIR")))
}

/// One truth sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    pub k: i64,
    /// Position (m, world).
    pub p: Vector3<f64>,
    /// Roll, pitch, yaw (rad, ZYX as `euler_rpy`).
    pub rpy: Vector3<f64>,
}

impl TruthSample {
    pub fn pose(&self) -> Pose {
        Pose::from_rpy(self.p, self.rpy)
    }
}

/// A truth trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    pub source: PathBuf,
    pub samples: Vec<TruthSample>,
}

impl Truth {
    /// Loads a truth file; errors name the file, the line and the column.
    pub fn load(path: impl AsRef<Path>) -> Result<Truth, DataError> {
        let path = path.as_ref();
        let bytes = crate::trace::read_capped(path, crate::trace::MAX_INPUT_BYTES)?;
        Truth::parse(path, bytes.as_slice())
    }

    /// Parses truth CSV; `path` names it in errors. Every field must be a finite number (a
    /// truth has no lost values) and k must count up by one.
    pub fn parse(path: &Path, input: impl Read) -> Result<Truth, DataError> {
        let err = |line: Option<usize>, col: Option<&str>, kind| DataError::new(path, line, col, kind);
        let mut rdr = csv::ReaderBuilder::new().has_headers(true).flexible(true).trim(csv::Trim::All).from_reader(input);
        let header = rdr.headers().map_err(|e| err(Some(1), None, DataErrorKind::Syntax(e.to_string())))?.clone();
        let names: Vec<&str> = header.iter().collect();
        for want in TRUTH_COLUMNS {
            if !names.contains(&want) {
                return Err(err(Some(1), Some(want), DataErrorKind::MissingColumn(want.to_string())));
            }
        }
        for (i, name) in names.iter().enumerate() {
            if i >= TRUTH_COLUMNS.len() || TRUTH_COLUMNS[i] != *name {
                let kind = if TRUTH_COLUMNS.contains(name) {
                    DataErrorKind::Invalid(format!("column `{name}` is out of order; expected: {}", TRUTH_COLUMNS.join(",")))
                } else {
                    DataErrorKind::ExtraColumn(name.to_string())
                };
                return Err(err(Some(1), Some(name), kind));
            }
        }
        let mut samples: Vec<TruthSample> = Vec::new();
        for rec in rdr.records() {
            let rec = rec.map_err(|e| err(e.position().map(|p| p.line() as usize), None, DataErrorKind::Syntax(e.to_string())))?;
            let line = rec.position().map(|p| p.line() as usize);
            if samples.len() == crate::trace::MAX_SAMPLES {
                return Err(crate::trace::too_many_samples(path, line.unwrap_or(0)));
            }
            if rec.len() != TRUTH_COLUMNS.len() {
                let col = TRUTH_COLUMNS.get(rec.len()).copied();
                return Err(err(line, col, DataErrorKind::FieldCount { expected: TRUTH_COLUMNS.len(), found: rec.len() }));
            }
            let k = crate::trace::parse_index(path, line.unwrap_or(0), &rec[0], samples.last().map(|p| p.k))?;
            let mut v = [0.0; 6];
            for (j, slot) in v.iter_mut().enumerate() {
                let col = TRUTH_COLUMNS[1 + j];
                let text = &rec[1 + j];
                if text.is_empty() {
                    return Err(err(line, Some(col), DataErrorKind::Invalid("empty field (a truth has no lost values)".into())));
                }
                let x: f64 = text.parse().map_err(|_| err(line, Some(col), DataErrorKind::NotANumber(text.to_string())))?;
                if !x.is_finite() {
                    return Err(err(line, Some(col), DataErrorKind::NotFinite(x)));
                }
                *slot = x;
            }
            if v[4].abs() >= std::f64::consts::FRAC_PI_2 {
                return Err(err(
                    line,
                    Some("pitch"),
                    DataErrorKind::Invalid(format!("pitch {} rad is at or beyond +-pi/2 (roll/pitch/yaw are singular there)", v[4])),
                ));
            }
            samples.push(TruthSample { k, p: Vector3::new(v[0], v[1], v[2]), rpy: Vector3::new(v[3], v[4], v[5]) });
        }
        if samples.is_empty() {
            return Err(err(None, None, DataErrorKind::Invalid("the truth has no samples".into())));
        }
        Ok(Truth { source: path.to_path_buf(), samples })
    }

    /// Writes the truth in the `expNN_truth.csv` format (shortest round-trip floats).
    pub fn write(&self, mut w: impl Write) -> std::io::Result<()> {
        writeln!(w, "{}", TRUTH_COLUMNS.join(","))?;
        for s in &self.samples {
            writeln!(w, "{},{},{},{},{},{},{}", s.k, s.p.x, s.p.y, s.p.z, s.rpy.x, s.rpy.y, s.rpy.z)?;
        }
        Ok(())
    }

    /// The sample with index k.
    pub fn get(&self, k: i64) -> Option<&TruthSample> {
        let first = self.samples.first()?.k;
        let i = usize::try_from(k.checked_sub(first)?).ok()?;
        self.samples.get(i)
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

/// Writes a trace in the vendored format (header exactly as `trace.csv`; an empty IMU field is a
/// lost IMU sample, `-1` a lost marker).
pub fn write_trace(trace: &Trace, mut w: impl Write) -> std::io::Result<()> {
    writeln!(w, "{}", TRACE_COLUMNS.join(","))?;
    for s in &trace.samples {
        write!(w, "{}", s.k)?;
        match s.imu {
            Some(imu) => {
                for v in imu.gyro.iter().chain(imu.acc.iter()) {
                    write!(w, ",{v}")?;
                }
            }
            None => write!(w, ",,,,,,")?,
        }
        for m in &s.markers {
            match m {
                Some(uv) => write!(w, ",{},{}", uv.x, uv.y)?,
                None => write!(w, ",-1,-1")?,
            }
        }
        writeln!(w)?;
    }
    Ok(())
}

/// Local polynomial fits used for the derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Smoothing {
    /// The window is 2 half_width + 1 samples (shifted inward at the ends of the record).
    pub half_width: usize,
    /// Degree of the fitted polynomial (at least 2 for a second derivative).
    pub degree: usize,
}

impl Default for Smoothing {
    /// 7-sample cubic fits (8.4 s at Ts = 1.2 s).
    fn default() -> Self {
        Smoothing { half_width: 3, degree: 3 }
    }
}

/// Value, first and second derivative (per second) of N series at every sample, from local
/// least-squares polynomial fits (Savitzky-Golay). Exact for polynomials up to the degree.
pub fn local_poly_fit<const N: usize>(x: &[[f64; N]], ts: f64, sm: &Smoothing) -> Vec<[[f64; N]; 3]> {
    let n = x.len();
    let w = (2 * sm.half_width + 1).min(n);
    let deg = sm.degree.min(w.saturating_sub(1));
    let mut out = Vec::with_capacity(n);
    for j in 0..n {
        let mut r = [[0.0; N]; 3];
        if w <= 1 || deg == 0 {
            r[0] = x[j];
            out.push(r);
            continue;
        }
        let start = j.saturating_sub(sm.half_width).min(n - w);
        let v = DMatrix::<f64>::from_fn(w, deg + 1, |i, c| ((start + i) as f64 - j as f64).powi(c as i32));
        let vt = v.transpose();
        // (V^T V)^-1 V^T: the rows give the polynomial coefficients at tau = 0.
        let pinv = match (&vt * &v).try_inverse() {
            Some(inv) => inv * vt,
            None => {
                r[0] = x[j];
                out.push(r);
                continue;
            }
        };
        for d in 0..3.min(deg + 1) {
            let scale = match d {
                0 => 1.0,
                1 => 1.0 / ts,
                _ => 2.0 / (ts * ts),
            };
            for s in 0..N {
                let mut acc = 0.0;
                for i in 0..w {
                    acc += pinv[(d, i)] * x[start + i][s];
                }
                r[d][s] = acc * scale;
            }
        }
        out.push(r);
    }
    out
}

/// In which frame the state's omega and alpha are given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, Default)]
pub enum RateFrame {
    /// Body frame: what the filter's state transition q' = 0.5 q * [0, w] implies.
    #[default]
    Body,
    /// World frame: R(q) times the body rates.
    World,
}

/// The full 25-state truth at every sample: q and p from the truth, omega/alpha/v/a from the
/// fits, the biases as given.
pub fn truth_states(truth: &Truth, ts: f64, sm: &Smoothing, frame: RateFrame, bias_gyro: &Vector3<f64>, bias_acc: &Vector3<f64>) -> Vec<StateVec> {
    let mut qs: Vec<Vector4<f64>> = Vec::with_capacity(truth.len());
    for s in &truth.samples {
        let mut q = quat_from_rpy(&s.rpy);
        if let Some(prev) = qs.last() {
            if q.dot(prev) < 0.0 {
                q = -q;
            }
        }
        qs.push(q);
    }
    let series: Vec<[f64; 7]> = truth.samples.iter().zip(&qs).map(|(s, q)| [s.p.x, s.p.y, s.p.z, q[0], q[1], q[2], q[3]]).collect();
    let fits = local_poly_fit(&series, ts, sm);
    truth
        .samples
        .iter()
        .zip(&qs)
        .zip(&fits)
        .map(|((s, q), f)| {
            let v = Vector3::new(f[1][0], f[1][1], f[1][2]);
            let a = Vector3::new(f[2][0], f[2][1], f[2][2]);
            let qsm = Vector4::new(f[0][3], f[0][4], f[0][5], f[0][6]);
            let qsm = if qsm.norm() > 0.0 { qsm.normalize() } else { *q };
            let qd = Vector4::new(f[1][3], f[1][4], f[1][5], f[1][6]);
            let qdd = Vector4::new(f[2][3], f[2][4], f[2][5], f[2][6]);
            let wq = quat_mul(&quat_conj(&qsm), &qd) * 2.0;
            let aq = quat_mul(&quat_conj(&qsm), &qdd) * 2.0;
            let mut w = Vector3::new(wq[1], wq[2], wq[3]);
            let mut wa = Vector3::new(aq[1], aq[2], aq[3]);
            if frame == RateFrame::World {
                let r = model::rot(q);
                w = r * w;
                wa = r * wa;
            }
            let mut x = StateVec::zeros();
            x.fixed_rows_mut::<4>(idx::Q).copy_from(q);
            x.fixed_rows_mut::<3>(idx::OMEGA).copy_from(&w);
            x.fixed_rows_mut::<3>(idx::ALPHA).copy_from(&wa);
            x.fixed_rows_mut::<3>(idx::P).copy_from(&s.p);
            x.fixed_rows_mut::<3>(idx::V).copy_from(&v);
            x.fixed_rows_mut::<3>(idx::A).copy_from(&a);
            x.fixed_rows_mut::<3>(idx::BG).copy_from(bias_gyro);
            x.fixed_rows_mut::<3>(idx::BA).copy_from(bias_acc);
            x
        })
        .collect()
}

/// Noise-free IMU sample of a state: rows 0..6 of the filter's h(x).
pub fn imu_of_state(setup: &Setup, x: &StateVec) -> Imu {
    let h = model::linearise(x, setup, Variant::Published, None).h;
    Imu { gyro: h.fixed_rows::<3>(0).into_owned(), acc: h.fixed_rows::<3>(3).into_owned() }
}

/// Homogeneous image points `w_i = K_int R_cam R(q)^T (xi_i - p)` of the four markers; the pixel
/// is `(w_x / w_z, w_y / w_z)` and w_z is the depth in front of the camera.
pub fn project_markers(setup: &Setup, x: &StateVec) -> [Vector3<f64>; 4] {
    let q = x.fixed_rows::<4>(idx::Q).into_owned();
    let p = x.fixed_rows::<3>(idx::P).into_owned();
    let rt = model::rot(&q).transpose();
    let b = setup.camera.k_int * setup.camera.r_cam;
    std::array::from_fn(|i| b * rt * (setup.markers[i] - p))
}

/// Where the sensor noise covariances come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, Default)]
pub enum NoiseSource {
    /// The setup's Qz (gyro and accelerometer rows measured from `rest.csv`; camera 1e-3).
    #[default]
    Setup,
    /// Table 6 of the paper (Exp. 1): accelerometer diag{0.02793, 0.01708, 0.0465}, gyroscope
    /// 1e-3 diag{0.7401, 0.697, 1.136}, camera 1e-3 I8.
    Table6,
    /// Table 8 of the paper (Exp. 4): accelerometer diag{0.01158, 0.00806, 0.01276}, gyroscope
    /// 1e-3 diag{0.9007, 1.2848, 0.3798}, camera 1e-3 I8.
    Table8,
}

/// Camera noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CameraNoise {
    /// Variances of the 8 constraint rows (Qz[6..14] order: marker 1 row 0 (v), row 1 (u), ...);
    /// the pixel noise is drawn to give the constraint rows exactly this covariance.
    Constraint(SVector<f64, 8>),
    /// A fixed pixel standard deviation (px) on u and v.
    Pixel(f64),
}

/// Sensor noise: white, Gaussian, zero mean, independent between channels and samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseModel {
    /// Gyro variances per axis ((rad/s)^2).
    pub gyro_var: Vector3<f64>,
    /// Accelerometer variances per axis ((m/s^2)^2).
    pub acc_var: Vector3<f64>,
    pub camera: CameraNoise,
    /// Multiplies every standard deviation (variances by scale^2); 0 turns the noise off.
    pub scale: f64,
}

impl NoiseModel {
    /// Noise with the covariances the filter assumes (the setup's Qz).
    pub fn from_setup(setup: &Setup) -> NoiseModel {
        let qz = &setup.filter.qz_diag;
        NoiseModel {
            gyro_var: qz.fixed_rows::<3>(0).into_owned(),
            acc_var: qz.fixed_rows::<3>(3).into_owned(),
            camera: CameraNoise::Constraint(qz.fixed_rows::<8>(6).into_owned()),
            scale: 1.0,
        }
    }

    /// Noise of a [`NoiseSource`].
    pub fn from_source(setup: &Setup, source: NoiseSource) -> NoiseModel {
        let mut n = NoiseModel::from_setup(setup);
        let cam = CameraNoise::Constraint(SVector::<f64, 8>::repeat(1e-3));
        match source {
            NoiseSource::Setup => {}
            NoiseSource::Table6 => {
                n.acc_var = Vector3::new(0.02793, 0.01708, 0.0465);
                n.gyro_var = Vector3::new(0.7401, 0.697, 1.136) * 1e-3;
                n.camera = cam;
            }
            NoiseSource::Table8 => {
                n.acc_var = Vector3::new(0.01158, 0.00806, 0.01276);
                n.gyro_var = Vector3::new(0.9007, 1.2848, 0.3798) * 1e-3;
                n.camera = cam;
            }
        }
        n
    }

    /// No noise at all.
    pub fn off() -> NoiseModel {
        NoiseModel { gyro_var: Vector3::zeros(), acc_var: Vector3::zeros(), camera: CameraNoise::Pixel(0.0), scale: 0.0 }
    }

    fn check(&self) -> Result<(), SimError> {
        let cam: Vec<f64> = match self.camera {
            CameraNoise::Constraint(v) => v.iter().copied().collect(),
            CameraNoise::Pixel(s) => vec![s],
        };
        let all = self.gyro_var.iter().chain(self.acc_var.iter()).chain(cam.iter()).chain(std::iter::once(&self.scale));
        for &v in all {
            if !v.is_finite() || v < 0.0 {
                return Err(SimError::Invalid(format!("noise variances, sigmas and scale must be finite and non-negative (got {v})")));
            }
        }
        Ok(())
    }
}

/// What is lost in a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LossKind {
    /// All four markers lost, IMU present.
    Markers,
    /// IMU lost, markers present.
    Imu,
    /// Everything lost.
    All,
}

/// Samples `start..end` (end exclusive) lose `kind`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LossWindow {
    pub start: i64,
    pub end: i64,
    pub kind: LossKind,
}

impl LossWindow {
    pub fn contains(&self, k: i64) -> bool {
        (self.start..self.end).contains(&k)
    }
}

/// Exp. 2 of the paper (Fig. 11): all input lost at n = 73..77, markers lost at n = 85..115
/// and 185..215 (the data is back at n = 77, 115 and 215).
pub const MARKER_LOSS_WINDOWS: [LossWindow; 3] = [
    LossWindow { start: 73, end: 77, kind: LossKind::All },
    LossWindow { start: 85, end: 115, kind: LossKind::Markers },
    LossWindow { start: 185, end: 215, kind: LossKind::Markers },
];

/// The simulated experiments.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, Default)]
pub enum Scenario {
    /// Exp. 1: all data present (markers only lost if they leave the image).
    #[default]
    Normal,
    /// Exp. 2: markers lost at n = 85..115 and 185..215, all data lost at n = 73..77.
    MarkerLoss,
    /// Exp. 3: a long run of sinusoidal leg motions (generated truth, [`long_truth`]).
    Long,
}

impl Scenario {
    pub fn loss_windows(&self) -> Vec<LossWindow> {
        match self {
            Scenario::MarkerLoss => MARKER_LOSS_WINDOWS.to_vec(),
            Scenario::Normal | Scenario::Long => Vec::new(),
        }
    }
}

/// Parameters of the generated long run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LongParams {
    /// Total samples.
    pub samples: usize,
    /// Samples at rest at the start (calibration).
    pub rest_samples: usize,
    /// Samples over which the amplitude ramps up (raised cosine) after the rest.
    pub ramp_samples: usize,
    /// Leg-length amplitude (m).
    pub amplitude: f64,
    /// Base period (samples); leg i uses `period * PERIOD_FACTORS[i]`.
    pub period: f64,
}

impl Default for LongParams {
    /// 600 samples (twice the vendored experiments), 25 at rest, +-6 mm leg strokes (the markers
    /// stay in the image).
    fn default() -> Self {
        LongParams { samples: 600, rest_samples: 25, ramp_samples: 15, amplitude: 0.006, period: 60.0 }
    }
}

/// Period factors of the six legs in [`long_truth`] (distinct, so the motion mixes all axes).
pub const PERIOD_FACTORS: [f64; 6] = [1.0, 1.17, 1.37, 0.83, 0.71, 1.23];

/// A long truth from sinusoidal leg lengths through the forward kinematics (as the real truths
/// came from the leg encoders): `L_i(n) = L_i(rest) + A ramp(n) sin(2 pi (n - n0) / T_i + i pi/3)`.
pub fn long_truth(platform: &Platform, rest: &Pose, params: &LongParams) -> Result<Truth, SimError> {
    long_truth_with_progress(platform, rest, params, |_| {})
}

/// [`long_truth`] reporting each solved sample.
pub fn long_truth_with_progress(platform: &Platform, rest: &Pose, params: &LongParams, mut progress: impl FnMut(usize)) -> Result<Truth, SimError> {
    if params.samples == 0 || !params.amplitude.is_finite() || !params.period.is_finite() || params.period <= 0.0 {
        return Err(SimError::Invalid("long run: samples must be positive and amplitude/period finite (period > 0)".into()));
    }
    let l0 = platform.inverse(rest).map_err(|e| SimError::Kinematics { k: 0, source: e })?;
    let mut warm = *rest;
    let mut samples = Vec::with_capacity(params.samples);
    for n in 0..params.samples {
        let pose = if n < params.rest_samples {
            *rest
        } else {
            let t = (n - params.rest_samples) as f64;
            let ramp = if params.ramp_samples == 0 || t >= params.ramp_samples as f64 {
                1.0
            } else {
                0.5 - 0.5 * (std::f64::consts::PI * t / params.ramp_samples as f64).cos()
            };
            let legs: [f64; 6] = std::array::from_fn(|i| {
                let phase = 2.0 * std::f64::consts::PI * t / (params.period * PERIOD_FACTORS[i]) + i as f64 * std::f64::consts::PI / 3.0;
                l0[i] + params.amplitude * ramp * phase.sin()
            });
            platform.forward(&legs, &warm).map_err(|e| SimError::Kinematics { k: n as i64, source: e })?
        };
        warm = pose;
        samples.push(TruthSample { k: n as i64, p: pose.p, rpy: pose.rpy() });
        progress(n);
    }
    Ok(Truth { source: PathBuf::from("generated:long"), samples })
}

/// Errors of the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("kinematics at sample {k}: {source}")]
    Kinematics { k: i64, source: KinematicsError },
    #[error("{0}")]
    Invalid(String),
}

/// Everything the simulator needs besides the setup and the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub seed: u64,
    pub noise: NoiseModel,
    pub bias_gyro: Vector3<f64>,
    pub bias_acc: Vector3<f64>,
    pub smoothing: Smoothing,
    pub rate_frame: RateFrame,
    /// Image width and height (px).
    pub image_size: (f64, f64),
    /// Round pixel centroids to integers (as the real centroid data is).
    pub round_pixels: bool,
    pub losses: Vec<LossWindow>,
}

impl SimConfig {
    /// The setup's noise and biases (x0's bias states, which the filter keeps fixed), no losses.
    pub fn new(setup: &Setup, seed: u64) -> SimConfig {
        let x0 = &setup.filter.x0;
        SimConfig {
            seed,
            noise: NoiseModel::from_setup(setup),
            bias_gyro: x0.fixed_rows::<3>(idx::BG).into_owned(),
            bias_acc: x0.fixed_rows::<3>(idx::BA).into_owned(),
            smoothing: Smoothing::default(),
            rate_frame: RateFrame::Body,
            image_size: IMAGE_SIZE,
            round_pixels: false,
            losses: Vec::new(),
        }
    }

    /// As [`SimConfig::new`] without noise.
    pub fn noiseless(setup: &Setup) -> SimConfig {
        SimConfig { noise: NoiseModel::off(), ..SimConfig::new(setup, 0) }
    }
}

/// A simulated run.
#[derive(Debug, Clone)]
pub struct Simulation {
    pub trace: Trace,
    pub truth: Truth,
    /// The 25-state truth at every sample (what the measurements are h of).
    pub states: Vec<StateVec>,
}

/// Simulates the trace of a truth trajectory.
pub fn simulate(setup: &Setup, truth: &Truth, cfg: &SimConfig) -> Result<Simulation, SimError> {
    cfg.noise.check()?;
    if cfg.smoothing.degree < 2 {
        return Err(SimError::Invalid("smoothing degree must be at least 2 (accelerations need a second derivative)".into()));
    }
    let states = truth_states(truth, setup.filter.ts, &cfg.smoothing, cfg.rate_frame, &cfg.bias_gyro, &cfg.bias_acc);
    let mut rng = StdRng::seed_from_u64(cfg.seed);
    let s = cfg.noise.scale;
    let gyro_sd = cfg.noise.gyro_var.map(f64::sqrt) * s;
    let acc_sd = cfg.noise.acc_var.map(f64::sqrt) * s;
    let (width, height) = cfg.image_size;
    let mut samples = Vec::with_capacity(states.len());
    for (ts, x) in truth.samples.iter().zip(&states) {
        let mut n = || -> f64 { rng.sample(StandardNormal) };
        let clean = imu_of_state(setup, x);
        let mut imu = clean;
        for i in 0..3 {
            imu.gyro[i] += gyro_sd[i] * n();
        }
        for i in 0..3 {
            imu.acc[i] += acc_sd[i] * n();
        }
        let w = project_markers(setup, x);
        let mut markers = [None; 4];
        for (i, wi) in w.iter().enumerate() {
            let (nv, nu) = (n(), n());
            if wi.z.is_nan() || wi.z <= 0.0 {
                continue;
            }
            let (sd_v, sd_u) = match cfg.noise.camera {
                CameraNoise::Constraint(var) => (var[2 * i].sqrt() / wi.z, var[2 * i + 1].sqrt() / wi.z),
                CameraNoise::Pixel(sd) => (sd, sd),
            };
            let mut u = wi.x / wi.z + s * sd_u * nu;
            let mut v = wi.y / wi.z + s * sd_v * nv;
            if cfg.round_pixels {
                u = u.round();
                v = v.round();
            }
            if u.is_finite() && v.is_finite() && (0.0..width).contains(&u) && (0.0..height).contains(&v) {
                markers[i] = Some(Vector2::new(u, v));
            }
        }
        let mut sample = Sample { k: ts.k, imu: Some(imu), markers };
        for win in cfg.losses.iter().filter(|w| w.contains(ts.k)) {
            match win.kind {
                LossKind::Markers => sample.markers = [None; 4],
                LossKind::Imu => sample.imu = None,
                LossKind::All => {
                    sample.markers = [None; 4];
                    sample.imu = None;
                }
            }
        }
        samples.push(sample);
    }
    let trace = Trace { source: PathBuf::from(format!("simulated from {}", truth.source.display())), samples };
    Ok(Simulation { trace, truth: truth.clone(), states })
}
