//! The platform setup (`setup.toml`): every constant the filter needs, typed and validated.
//!
//! Loading checks what the filter relies on: finite numbers, matrices of the right shape,
//! orthonormal rotations, a positive sample period, non-negative covariances. Each error names
//! the file, the line and the key.
//!
//! Every key has an effect (a key without one is an error, so that editing it cannot mislead):
//! `camera.t_cam` is used to check `imu.o_imu`, which the published setup derives from it
//! (`o_imu = [px, py, 0] - R_cam^T t_cam`, [px, py] the markers' centroid; to [`O_IMU_TOL`]);
//! `imu.gyro_lsb_dps` and `imu.acc_lsb_mg` must be the scale the firmware decodes raw samples
//! with ([`qekf_core::protocol::ImuScale::LSM6DS3H`]); `camera.distortion` is refused: the
//! filter, as published, is a pinhole model on raw pixel centroids and never undistorts. The
//! file is at most [`MAX_SETUP_BYTES`].

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, SVector, Vector3};
use serde::Deserialize;
use toml::Spanned;

use crate::error::{DataError, DataErrorKind};
use crate::{N_MEAS, N_STATE};

/// The vendored setup of the published experiments.
pub const VENDORED_SETUP: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/stewart/setup.toml");

/// Tolerance on |R R^T - I| (max abs entry) for a matrix to count as a rotation.
pub const ORTHONORMAL_TOL: f64 = 1e-6;

/// Tolerance (m, per axis) of `imu.o_imu` against its derivation from `camera.t_cam`.
pub const O_IMU_TOL: f64 = 1e-6;

/// The largest setup file read: 1 MiB.
pub const MAX_SETUP_BYTES: u64 = 1 << 20;

/// Filter constants (section `[filter]`).
#[derive(Debug, Clone, PartialEq)]
pub struct FilterSetup {
    /// Sample period Ts in seconds.
    pub ts: f64,
    /// Gravity vector g (m/s^2) in world coordinates.
    pub gravity: Vector3<f64>,
    /// Diagonal of the model covariance Qx.
    pub qx_diag: SVector<f64, N_STATE>,
    /// Diagonal of the sensor covariance Qz (gyro 3, acc 3, camera 8).
    pub qz_diag: SVector<f64, N_MEAS>,
    /// Initial state x0 (P0 = 0).
    pub x0: SVector<f64, N_STATE>,
}

/// IMU mounting (section `[imu]`).
#[derive(Debug, Clone, PartialEq)]
pub struct ImuSetup {
    pub r_imu: Matrix3<f64>,
    pub o_imu: Vector3<f64>,
    pub gyro_lsb_dps: f64,
    pub acc_lsb_mg: f64,
}

impl ImuSetup {
    /// The IMU scale factors (equal to the firmware's, checked at load).
    pub fn scale(&self) -> qekf_core::protocol::ImuScale {
        qekf_core::protocol::ImuScale { gyro_lsb_dps: self.gyro_lsb_dps, acc_lsb_mg: self.acc_lsb_mg }
    }
}

/// Camera intrinsics and extrinsics (section `[camera]`).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraSetup {
    pub k_int: Matrix3<f64>,
    pub r_cam: Matrix3<f64>,
    /// Camera translation; `imu.o_imu` is checked against it (see the module doc).
    pub t_cam: Vector3<f64>,
}

/// Stewart-platform geometry (section `[platform]`, Table 5 of the paper).
#[derive(Debug, Clone, PartialEq)]
pub struct PlatformSetup {
    pub r_bottom: f64,
    pub r_top: f64,
    pub phi_bottom: f64,
    /// Not published (Table 5 omits it); `None` when the setup does not give it.
    pub phi_top: Option<f64>,
}

/// Every constant of one setup.
#[derive(Debug, Clone, PartialEq)]
pub struct Setup {
    pub source: PathBuf,
    pub filter: FilterSetup,
    pub imu: ImuSetup,
    pub camera: CameraSetup,
    /// World positions xi_i of the four markers.
    pub markers: [Vector3<f64>; 4],
    pub platform: PlatformSetup,
    /// The innovation gate's NIS thresholds (`[gate]`, optional: default
    /// [`qekf_core::gate::DEFAULT_THRESHOLDS`]).
    pub gate: qekf_core::gate::Thresholds,
}

type Num = Spanned<f64>;
type Vec1 = Spanned<Vec<f64>>;
type Mat = Spanned<Vec<Vec<f64>>>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSetup {
    filter: RawFilter,
    imu: RawImu,
    camera: RawCamera,
    markers: RawMarkers,
    platform: RawPlatform,
    #[serde(default)]
    gate: Option<RawGate>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGate {
    gyro: Option<Num>,
    acc: Option<Num>,
    marker: Option<Num>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFilter {
    ts: Num,
    gravity: Vec1,
    qx_diag_value: Num,
    qx_diag_count: Spanned<i64>,
    qz_diag: Vec1,
    x0: Vec1,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawImu {
    r_imu: Mat,
    o_imu: Vec1,
    gyro_lsb_dps: Num,
    acc_lsb_mg: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    k_int: Mat,
    r_cam: Mat,
    t_cam: Vec1,
    #[serde(default)]
    distortion: Option<Vec1>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMarkers {
    positions: Mat,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlatform {
    r_bottom: Num,
    r_top: Num,
    phi_bottom: Num,
    #[serde(default)]
    phi_top: Option<Num>,
}

/// Converts byte offsets of the TOML text into 1-based line numbers.
struct Ctx<'a> {
    file: &'a Path,
    text: &'a str,
}

impl Ctx<'_> {
    fn line_of(&self, offset: usize) -> usize {
        self.text[..offset.min(self.text.len())].bytes().filter(|&b| b == b'\n').count() + 1
    }
    fn err(&self, offset: usize, key: &str, kind: DataErrorKind) -> DataError {
        DataError::new(self.file, Some(self.line_of(offset)), Some(key), kind)
    }
    fn finite(&self, offset: usize, key: &str, v: f64) -> Result<f64, DataError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(offset, key, DataErrorKind::NotFinite(v)))
        }
    }
    fn num(&self, n: &Num, key: &str) -> Result<f64, DataError> {
        self.finite(n.span().start, key, *n.get_ref())
    }
    fn positive(&self, n: &Num, key: &str) -> Result<f64, DataError> {
        let v = self.num(n, key)?;
        if v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(n.span().start, key, DataErrorKind::Invalid(format!("`{key}` must be positive, got {v}"))))
        }
    }
    fn vector<const N: usize>(&self, v: &Vec1, key: &str) -> Result<SVector<f64, N>, DataError> {
        let at = v.span().start;
        let data = v.get_ref();
        if data.len() != N {
            return Err(self.err(at, key, DataErrorKind::Shape { expected: format!("{N}-vector"), found: format!("{}-vector", data.len()) }));
        }
        for &x in data {
            self.finite(at, key, x)?;
        }
        Ok(SVector::from_column_slice(data))
    }
    fn matrix3(&self, m: &Mat, key: &str) -> Result<Matrix3<f64>, DataError> {
        let at = m.span().start;
        let rows = m.get_ref();
        let shape_ok = rows.len() == 3 && rows.iter().all(|r| r.len() == 3);
        if !shape_ok {
            let found = format!("{}x[{}]", rows.len(), rows.iter().map(|r| r.len().to_string()).collect::<Vec<_>>().join(","));
            return Err(self.err(at, key, DataErrorKind::Shape { expected: "3x3".into(), found }));
        }
        let mut out = Matrix3::zeros();
        for (i, row) in rows.iter().enumerate() {
            for (j, &x) in row.iter().enumerate() {
                out[(i, j)] = self.finite(at, key, x)?;
            }
        }
        Ok(out)
    }
    fn rotation(&self, m: &Mat, key: &str) -> Result<Matrix3<f64>, DataError> {
        let r = self.matrix3(m, key)?;
        let deviation = (r * r.transpose() - Matrix3::identity()).abs().max();
        let det = r.determinant();
        if deviation > ORTHONORMAL_TOL || (det - 1.0).abs() > ORTHONORMAL_TOL * 3.0 {
            return Err(self.err(m.span().start, key, DataErrorKind::NotOrthonormal { deviation, det }));
        }
        Ok(r)
    }
}

impl Setup {
    /// Loads and validates a setup file.
    pub fn load(path: impl AsRef<Path>) -> Result<Setup, DataError> {
        let path = path.as_ref();
        let bytes = crate::trace::read_capped(path, MAX_SETUP_BYTES)?;
        let text = String::from_utf8(bytes).map_err(|e| DataError::new(path, None, None, DataErrorKind::Io(format!("not UTF-8 text: {e}"))))?;
        Setup::parse(path, &text)
    }

    /// Loads the vendored setup of the published experiments.
    pub fn vendored() -> Result<Setup, DataError> {
        Setup::load(VENDORED_SETUP)
    }

    /// Parses setup text; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Setup, DataError> {
        let ctx = Ctx { file: path, text };
        let raw: RawSetup = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| ctx.line_of(s.start));
            DataError::new(path, line, None, DataErrorKind::Syntax(e.message().to_string()))
        })?;

        let f = &raw.filter;
        let ts = ctx.positive(&f.ts, "filter.ts")?;
        let qx_value = ctx.num(&f.qx_diag_value, "filter.qx_diag_value")?;
        if qx_value < 0.0 {
            return Err(ctx.err(
                f.qx_diag_value.span().start,
                "filter.qx_diag_value",
                DataErrorKind::Invalid("a covariance must be non-negative".into()),
            ));
        }
        let count = *f.qx_diag_count.get_ref();
        if !(0..=N_STATE as i64).contains(&count) {
            return Err(ctx.err(
                f.qx_diag_count.span().start,
                "filter.qx_diag_count",
                DataErrorKind::Invalid(format!("must be in 0..={N_STATE}, got {count}")),
            ));
        }
        let qx_diag = SVector::<f64, N_STATE>::from_fn(|i, _| if (i as i64) < count { qx_value } else { 0.0 });
        let qz_diag: SVector<f64, N_MEAS> = ctx.vector(&f.qz_diag, "filter.qz_diag")?;
        if let Some(i) = qz_diag.iter().position(|&v| v <= 0.0) {
            return Err(ctx.err(
                f.qz_diag.span().start,
                "filter.qz_diag",
                DataErrorKind::Invalid(format!("entry {i} is {}; sensor covariances must be positive", qz_diag[i])),
            ));
        }
        let x0: SVector<f64, N_STATE> = ctx.vector(&f.x0, "filter.x0")?;
        let qn = x0.fixed_rows::<4>(0).norm();
        if (qn - 1.0).abs() > 1e-6 {
            return Err(ctx.err(
                f.x0.span().start,
                "filter.x0",
                DataErrorKind::Invalid(format!("the quaternion x0[0..4] must have unit norm, got {qn}")),
            ));
        }
        let filter = FilterSetup { ts, gravity: ctx.vector(&f.gravity, "filter.gravity")?, qx_diag, qz_diag, x0 };

        let i = &raw.imu;
        let imu = ImuSetup {
            r_imu: ctx.rotation(&i.r_imu, "imu.r_imu")?,
            o_imu: ctx.vector(&i.o_imu, "imu.o_imu")?,
            gyro_lsb_dps: ctx.positive(&i.gyro_lsb_dps, "imu.gyro_lsb_dps")?,
            acc_lsb_mg: ctx.positive(&i.acc_lsb_mg, "imu.acc_lsb_mg")?,
        };
        let fw = qekf_core::protocol::ImuScale::LSM6DS3H;
        for (n, key, v, want) in [
            (&i.gyro_lsb_dps, "imu.gyro_lsb_dps", imu.gyro_lsb_dps, fw.gyro_lsb_dps),
            (&i.acc_lsb_mg, "imu.acc_lsb_mg", imu.acc_lsb_mg, fw.acc_lsb_mg),
        ] {
            if v != want {
                let msg = format!("{v} differs from {want}, the LSM6DS3H scale the firmware decodes raw samples with (qekf_core::protocol::ImuScale::LSM6DS3H); another IMU needs the firmware's scale changed too");
                return Err(ctx.err(n.span().start, key, DataErrorKind::Invalid(msg)));
            }
        }

        let c = &raw.camera;
        if let Some(d) = &c.distortion {
            let msg = "has no effect: the filter (as published) is a pinhole model on raw pixel centroids and never undistorts; remove the key (keep the coefficients in a comment)";
            return Err(ctx.err(d.span().start, "camera.distortion", DataErrorKind::Invalid(msg.into())));
        }
        let camera = CameraSetup {
            k_int: ctx.matrix3(&c.k_int, "camera.k_int")?,
            r_cam: ctx.rotation(&c.r_cam, "camera.r_cam")?,
            t_cam: ctx.vector(&c.t_cam, "camera.t_cam")?,
        };
        if camera.k_int[(2, 2)] != 1.0 || camera.k_int[(0, 0)] <= 0.0 || camera.k_int[(1, 1)] <= 0.0 {
            return Err(ctx.err(
                c.k_int.span().start,
                "camera.k_int",
                DataErrorKind::Invalid("intrinsics need positive focal lengths and K[2][2] = 1".into()),
            ));
        }

        let m = &raw.markers.positions;
        let rows = m.get_ref();
        if rows.len() != 4 || rows.iter().any(|r| r.len() != 3) {
            let found = format!("{}x[{}]", rows.len(), rows.iter().map(|r| r.len().to_string()).collect::<Vec<_>>().join(","));
            return Err(ctx.err(m.span().start, "markers.positions", DataErrorKind::Shape { expected: "4x3".into(), found }));
        }
        let mut markers = [Vector3::zeros(); 4];
        for (k, row) in rows.iter().enumerate() {
            for (j, &x) in row.iter().enumerate() {
                markers[k][j] = ctx.finite(m.span().start, "markers.positions", x)?;
            }
        }

        // o_imu = [px, py, 0] - R_cam^T t_cam ([px, py]: the markers' centroid), as setup.toml
        // documents its derivation: this is where t_cam takes effect.
        let centroid = markers.iter().sum::<Vector3<f64>>() / 4.0;
        let derived = Vector3::new(centroid.x, centroid.y, 0.0) - camera.r_cam.transpose() * camera.t_cam;
        let off = (imu.o_imu - derived).abs().max();
        if off > O_IMU_TOL {
            let msg = format!(
                "o_imu is {:?} but [px, py, 0] - R_cam^T t_cam (px, py: the markers' centroid) is [{}, {}, {}] ({off:.3e} m apart, tolerance {O_IMU_TOL} m): o_imu, camera.t_cam, camera.r_cam or markers.positions disagree",
                imu.o_imu.as_slice(), derived.x, derived.y, derived.z
            );
            return Err(ctx.err(i.o_imu.span().start, "imu.o_imu", DataErrorKind::Invalid(msg)));
        }

        let p = &raw.platform;
        let platform = PlatformSetup {
            r_bottom: ctx.positive(&p.r_bottom, "platform.r_bottom")?,
            r_top: ctx.positive(&p.r_top, "platform.r_top")?,
            phi_bottom: ctx.num(&p.phi_bottom, "platform.phi_bottom")?,
            phi_top: p.phi_top.as_ref().map(|n| ctx.num(n, "platform.phi_top")).transpose()?,
        };

        let mut gate = qekf_core::gate::DEFAULT_THRESHOLDS;
        if let Some(g) = &raw.gate {
            for (v, slot, key) in
                [(&g.gyro, &mut gate.gyro, "gate.gyro"), (&g.acc, &mut gate.acc, "gate.acc"), (&g.marker, &mut gate.marker, "gate.marker")]
            {
                if let Some(v) = v {
                    *slot = ctx.positive(v, key)?;
                }
            }
        }

        Ok(Setup { source: path.to_path_buf(), filter, imu, camera, markers, platform, gate })
    }
}
