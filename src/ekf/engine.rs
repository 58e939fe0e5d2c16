//! The hot-spot interface: everything a covariance engine (f64, the Q-format model, the
//! simulated coprocessor) must do for one step. P lives inside the engine, as it does in the
//! coprocessor's memory; the host hands over A, C, R and the innovation, and gets back the state
//! correction dx = K (z - h).

use nalgebra::{SMatrix, SVector};

use super::model::{MeasJac, MeasVec, StateMat, StateVec};
use crate::{N_MEAS, N_STATE};
pub use qekf_core::gate::{Decision, Thresholds};

/// What one update hands to the engine. Only the first `rows` rows are used (6 or 14).
#[derive(Debug, Clone)]
pub struct Measurement {
    pub rows: usize,
    /// Jacobian C (rows beyond `rows` are ignored).
    pub c: MeasJac,
    /// Innovation z - h.
    pub innovation: MeasVec,
    /// Diagonal of the measurement covariance R (= Qz).
    pub r_diag: MeasVec,
    /// The innovation gate's thresholds (`None`: no gate, the published filter).
    pub gate: Option<Thresholds>,
}

/// What an update returns: the state correction and the gate's decision (which groups were
/// excluded, and every group's NIS).
#[derive(Debug, Clone, PartialEq)]
pub struct Correction {
    pub dx: StateVec,
    pub gate: Decision,
}

/// A failure of the hot spots: the step's update is skipped and the state stays the predicted
/// one, so the filter can go on (recoverable), and the failure is counted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    #[error("innovation covariance is singular at pivot {pivot}")]
    Singular { pivot: usize },
    #[error("Cholesky of S: pivot {pivot} is {value:e}, not positive in the working precision")]
    NotPositiveDefinite { pivot: usize, value: f64 },
    #[error("non-finite value in {0}")]
    NonFinite(&'static str),
    #[error("measurement has {0} rows; engines take 1..={N_MEAS}")]
    BadRows(usize),
    #[error("{0}")]
    Backend(String),
}

/// The hot spots of one EKF step.
pub trait CovarianceEngine {
    /// Short name for reports (`f64`, `fixed`, `rtl`, ...).
    fn name(&self) -> String;
    /// Sets P (P0 = 0 on the published setup).
    fn reset(&mut self, p0: &StateMat);
    /// P <- A P A^T + Q, Q = diag(q_diag).
    fn predict(&mut self, a: &StateMat, q_diag: &StateVec) -> Result<(), EngineError>;
    /// Computes the innovation covariance S from P, C and R, gates the measurement groups
    /// (`m.gate`, [`qekf_core::gate`]) and excludes the rejected ones exactly, computes the gain,
    /// updates P and returns dx = K (z - h) with the gate's decision.
    fn update(&mut self, m: &Measurement) -> Result<Correction, EngineError>;
    /// The current P as f64 (for reports and the CSV).
    fn covariance(&self) -> StateMat;
    /// The end of a step, with or without an update: an engine that defers work (the
    /// coprocessor engine starts the prediction together with the update) finishes it here.
    fn end_step(&mut self) -> Result<(), EngineError> {
        Ok(())
    }
    /// Whether the last step left the operating envelope its plan was calibrated for (a
    /// saturated word, an accumulator overflow, a P_ii past its calibrated maximum). Engines
    /// without a plan (f64) never do. [`super::Filter`] counts such steps
    /// (`RunStats::out_of_envelope`).
    fn out_of_envelope(&self) -> bool {
        false
    }
}

/// How the covariance update is formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, clap::ValueEnum)]
pub enum CovForm {
    /// P <- (I - K C) P, as published: no symmetrisation, so P drifts from symmetric by
    /// rounding (measured ~1e-12 relative over the real trace).
    #[default]
    Published,
    /// P <- P - K M^T (M = P C^T), one triangle computed and mirrored: P exactly symmetric.
    Symmetric,
    /// P <- (I - K C) P (I - K C)^T + K R K^T (Joseph), mirrored: symmetric and robust to a
    /// suboptimal gain.
    Joseph,
}

/// The covariance algebra in f64 as the published C code does it: dense A P A^T + Q,
/// M = P C^T, S = C M + R, S^-1 by Gauss-Jordan, K = M S^-1, then the update in the chosen
/// [`CovForm`] (published: (I - K C) P). With a symmetric form, P is mirrored from its lower
/// triangle after the prediction and the update, so it stays exactly symmetric.
#[derive(Debug, Clone)]
pub struct F64Published {
    p: StateMat,
    pub form: CovForm,
}

impl F64Published {
    pub fn new(p0: &StateMat) -> Self {
        F64Published { p: *p0, form: CovForm::Published }
    }

    pub fn with_form(p0: &StateMat, form: CovForm) -> Self {
        F64Published { p: *p0, form }
    }
}

/// A P A^T for A = I + E with sparse E (the transition Jacobian has ~33 off-diagonal
/// non-zeros): T = P + E P, then T + T E^T. Exact in real arithmetic; ~1.6k multiplies instead
/// of the dense 31k.
pub fn sparse_apat(a: &StateMat, p: &StateMat) -> StateMat {
    let mut nz: Vec<(usize, usize, f64)> = Vec::with_capacity(64);
    for j in 0..N_STATE {
        for i in 0..N_STATE {
            let e = a[(i, j)] - if i == j { 1.0 } else { 0.0 };
            if e != 0.0 {
                nz.push((i, j, e));
            }
        }
    }
    let mut t = *p;
    for &(i, k, e) in &nz {
        for c in 0..N_STATE {
            t[(i, c)] += e * p[(k, c)];
        }
    }
    let mut out = t;
    for &(j, l, e) in &nz {
        for r in 0..N_STATE {
            out[(r, j)] += e * t[(r, l)];
        }
    }
    out
}

/// Copies the lower triangle onto the upper one.
pub fn mirror_lower<const N: usize>(m: &mut SMatrix<f64, N, N>) {
    for i in 0..N {
        for j in 0..i {
            m[(j, i)] = m[(i, j)];
        }
    }
}

impl CovarianceEngine for F64Published {
    fn name(&self) -> String {
        "f64".into()
    }

    fn reset(&mut self, p0: &StateMat) {
        self.p = *p0;
    }

    fn predict(&mut self, a: &StateMat, q_diag: &StateVec) -> Result<(), EngineError> {
        let mut p = sparse_apat(a, &self.p);
        for i in 0..N_STATE {
            p[(i, i)] += q_diag[i];
        }
        if self.form != CovForm::Published {
            mirror_lower(&mut p);
        }
        if !p.iter().all(|v| v.is_finite()) {
            return Err(EngineError::NonFinite("P after prediction"));
        }
        self.p = p;
        Ok(())
    }

    fn update(&mut self, m: &Measurement) -> Result<Correction, EngineError> {
        let (dx, p, gate) = match m.rows {
            6 => dense_update::<6>(&self.p, m, self.form)?,
            14 => dense_update::<14>(&self.p, m, self.form)?,
            r => return Err(EngineError::BadRows(r)),
        };
        self.p = p;
        Ok(Correction { dx, gate })
    }

    fn covariance(&self) -> StateMat {
        self.p
    }
}

fn dense_update<const M: usize>(p: &StateMat, m: &Measurement, form: CovForm) -> Result<(StateVec, StateMat, Decision), EngineError> {
    let mut c: SMatrix<f64, M, N_STATE> = m.c.fixed_rows::<M>(0).into_owned();
    let mut innov: SVector<f64, M> = m.innovation.fixed_rows::<M>(0).into_owned();
    let r: SVector<f64, M> = m.r_diag.fixed_rows::<M>(0).into_owned();
    let (mut nz, mut mm, mut s) = innovation::<M>(p, &c, &r);
    let mut gate = Decision::default();
    if let Some(th) = &m.gate {
        gate = qekf_core::gate::decide(th, M, |i, j| s[(i, j)], |i| innov[i]);
        if gate.rejected != 0 {
            // Excluded exactly: the rejected rows of C and of the innovation are zero, as if not
            // measured (S's row is then R's, M's column zero, the gain's column zero).
            for r in (0..M).filter(|&r| gate.row_rejected(r)) {
                c.row_mut(r).fill(0.0);
                innov[r] = 0.0;
            }
            (nz, mm, s) = innovation::<M>(p, &c, &r);
        }
    }
    let s_inv = gauss_jordan_inverse(&s)?;
    let k = mm * s_inv;
    let dx = k * innov;
    let p_new = match form {
        // (I - K C) P, evaluated as P - K (C P): the same product, 17.5k instead of 24k MACs.
        CovForm::Published => {
            // (C P)^T = P^T C^T, by columns of P^T (contiguous), then P - K (C P) in place.
            let pt = p.transpose();
            let mut cpt = SMatrix::<f64, N_STATE, M>::zeros();
            for &(i, j, v) in &nz {
                cpt.column_mut(i).axpy(v, &pt.column(j), 1.0);
            }
            let mut p_new = *p;
            p_new.gemm(-1.0, &k, &cpt.transpose(), 1.0);
            p_new
        }
        CovForm::Symmetric => {
            let mut p_new = p - k * mm.transpose();
            mirror_lower(&mut p_new);
            p_new
        }
        CovForm::Joseph => {
            let ikc = StateMat::identity() - k * c;
            let mut p_new = ikc * p * ikc.transpose() + k * SMatrix::<f64, M, M>::from_diagonal(&r) * k.transpose();
            mirror_lower(&mut p_new);
            p_new
        }
    };
    if !dx.iter().chain(p_new.iter()).all(|v| v.is_finite()) {
        return Err(EngineError::NonFinite("update"));
    }
    Ok((dx, p_new, gate))
}

type Innovation<const M: usize> = (Vec<(usize, usize, f64)>, SMatrix<f64, N_STATE, M>, SMatrix<f64, M, M>);

/// C's non-zeros, M = P C^T and S = C M + R (C is sparse: ~110 of 350 entries).
fn innovation<const M: usize>(p: &StateMat, c: &SMatrix<f64, M, N_STATE>, r: &SVector<f64, M>) -> Innovation<M> {
    let nz: Vec<(usize, usize, f64)> =
        (0..N_STATE).flat_map(|j| (0..M).map(move |i| (i, j))).filter_map(|(i, j)| (c[(i, j)] != 0.0).then(|| (i, j, c[(i, j)]))).collect();
    let mut mm = SMatrix::<f64, N_STATE, M>::zeros();
    for &(i, j, v) in &nz {
        mm.column_mut(i).axpy(v, &p.column(j), 1.0);
    }
    let mut s = SMatrix::<f64, M, M>::from_diagonal(r);
    for &(i, j, v) in &nz {
        for col in 0..M {
            s[(i, col)] += v * mm[(j, col)];
        }
    }
    (nz, mm, s)
}

/// Gauss-Jordan inverse as the published code does it: no pivoting but for a row swap when a
/// pivot is exactly zero.
pub fn gauss_jordan_inverse<const M: usize>(s: &SMatrix<f64, M, M>) -> Result<SMatrix<f64, M, M>, EngineError> {
    let mut a = *s;
    let mut inv = SMatrix::<f64, M, M>::identity();
    for col in 0..M {
        if a[(col, col)] == 0.0 {
            let Some(r) = (col + 1..M).find(|&r| a[(r, col)] != 0.0) else {
                return Err(EngineError::Singular { pivot: col });
            };
            a.swap_rows(col, r);
            inv.swap_rows(col, r);
        }
        let piv = a[(col, col)];
        for j in 0..M {
            a[(col, j)] /= piv;
            inv[(col, j)] /= piv;
        }
        for r in 0..M {
            if r == col {
                continue;
            }
            let f = a[(r, col)];
            if f == 0.0 {
                continue;
            }
            for j in 0..M {
                a[(r, j)] -= f * a[(col, j)];
                inv[(r, j)] -= f * inv[(col, j)];
            }
        }
    }
    Ok(inv)
}
