//! One EKF step (`ALGORITHM.md`) around a [`CovarianceEngine`], and the input policy for lost
//! samples.

use nalgebra::Vector2;

use super::engine::{CovarianceEngine, Decision, EngineError, Measurement, Thresholds};
use super::model::{self, idx, MeasVec, StateMat, StateVec, Variant};
use crate::setup::Setup;
use crate::trace::{Imu, Sample, Trace};
use crate::N_STATE;
use qekf_core::gate::GateCounts;

/// What the filter does when input is lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, Default)]
pub enum LossPolicy {
    /// The paper's: a missing IMU sample reuses the previous one; if any marker is lost the
    /// previous complete marker set is reused; before any complete set, IMU rows only.
    #[default]
    ReuseLast,
    /// A missing IMU sample reuses the previous one; whenever any marker is lost, the update uses
    /// the 6 IMU rows only.
    ImuOnly,
}

/// Where an input of a step came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    Fresh,
    Reused,
    Absent,
}

/// What happened in one step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    pub imu: Source,
    pub camera: Source,
    /// Measurement rows used by the update (0 when no update ran).
    pub rows: usize,
    /// A failed hot spot: the step kept the predicted state.
    pub failure: Option<EngineError>,
    /// The innovation gate's decision (no groups evaluated when no update ran or the gate is off).
    pub gate: Decision,
}

/// Counters over a run.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RunStats {
    pub steps: usize,
    pub imu_reused: usize,
    pub imu_absent: usize,
    pub camera_reused: usize,
    pub camera_absent: usize,
    /// Updates skipped by a non-positive Cholesky pivot (recoverable: the step keeps the
    /// predicted state).
    pub failures: usize,
    /// Bus or simulator errors of a coprocessor engine, counted apart from the pivot failures.
    pub backend_errors: usize,
    /// Measurement groups the innovation gate rejected, by kind.
    pub gate: GateCounts,
    /// Steps that left the engine's operating envelope
    /// ([`CovarianceEngine::out_of_envelope`]: a saturation, an accumulator overflow, a P_ii
    /// past its calibrated maximum).
    pub out_of_envelope: usize,
}

/// The filter: state on the host, covariance in the engine.
pub struct Filter<E: CovarianceEngine> {
    pub setup: Setup,
    pub variant: Variant,
    pub policy: LossPolicy,
    pub x: StateVec,
    pub engine: E,
    /// The innovation gate (`None`: off, the published filter). Default: the setup's thresholds.
    pub gate: Option<Thresholds>,
    last_imu: Option<Imu>,
    last_markers: Option<[Vector2<f64>; 4]>,
    /// The previous step left the engine's envelope: this step's update runs without the gate.
    left_envelope: bool,
    /// `imu-only` past the envelope: the camera rows reuse the last complete marker set (as
    /// `reuse-last` does) until a complete set arrives.
    degraded: bool,
    pub stats: RunStats,
}

impl<E: CovarianceEngine> Filter<E> {
    /// A filter at x0 with P0 = 0.
    pub fn new(setup: Setup, variant: Variant, policy: LossPolicy, mut engine: E) -> Self {
        engine.reset(&StateMat::zeros());
        let x = setup.filter.x0;
        let gate = Some(setup.gate);
        Filter {
            setup,
            variant,
            policy,
            x,
            engine,
            gate,
            last_imu: None,
            last_markers: None,
            left_envelope: false,
            degraded: false,
            stats: RunStats::default(),
        }
    }

    /// The same filter with the gate on (`Some`) or off (`None`).
    pub fn with_gate(mut self, gate: Option<Thresholds>) -> Self {
        self.gate = gate;
        self
    }

    fn count_failure(&mut self, e: &EngineError) {
        match e {
            EngineError::Backend(_) => self.stats.backend_errors += 1,
            _ => self.stats.failures += 1,
        }
    }

    /// Sample k = 0 only initialises: it provides the inputs that later lost samples reuse.
    pub fn initialise(&mut self, sample: &Sample) {
        if let Some(imu) = sample.imu {
            self.last_imu = Some(imu);
        }
        if let Some(m) = sample.markers_complete() {
            self.last_markers = Some(m);
        }
    }

    /// One prediction + update with the sample's measurements.
    pub fn step(&mut self, sample: &Sample) -> StepReport {
        let report = self.step_inner(sample);
        self.left_envelope = self.engine.out_of_envelope();
        if self.left_envelope {
            self.stats.out_of_envelope += 1;
            // An imu-only marker loss longer than the envelope's: hold the last marker set.
            self.degraded |= self.policy == LossPolicy::ImuOnly && report.camera == Source::Absent;
        }
        report
    }

    fn step_inner(&mut self, sample: &Sample) -> StepReport {
        self.stats.steps += 1;
        let ts = self.setup.filter.ts;

        // Prediction (steps 1-6).
        let a = model::transition_jacobian(&self.x, ts);
        let x_pred = model::predict_state(&self.x, ts);
        if let Err(e) = self.engine.predict(&a, &self.setup.filter.qx_diag) {
            self.count_failure(&e);
            return StepReport { imu: Source::Absent, camera: Source::Absent, rows: 0, failure: Some(e), gate: Decision::default() };
        }
        self.x = x_pred;
        model::normalise_quaternion(&mut self.x);

        // Inputs under the loss policy.
        let (imu, imu_src) = match (sample.imu, self.last_imu) {
            (Some(s), _) => (Some(s), Source::Fresh),
            (None, Some(prev)) => (Some(prev), Source::Reused),
            (None, None) => (None, Source::Absent),
        };
        if let Some(s) = sample.imu {
            self.last_imu = Some(s);
        }
        let fresh_markers = sample.markers_complete();
        if let Some(m) = fresh_markers {
            self.last_markers = Some(m);
            self.degraded = false;
        }
        let policy = if self.degraded { LossPolicy::ReuseLast } else { self.policy };
        let (markers, cam_src) = match (fresh_markers, policy) {
            (Some(m), _) => (Some(m), Source::Fresh),
            (None, LossPolicy::ReuseLast) => match self.last_markers {
                Some(m) => (Some(m), Source::Reused),
                None => (None, Source::Absent),
            },
            (None, LossPolicy::ImuOnly) => (None, Source::Absent),
        };
        match imu_src {
            Source::Reused => self.stats.imu_reused += 1,
            Source::Absent => self.stats.imu_absent += 1,
            Source::Fresh => {}
        }
        match cam_src {
            Source::Reused => self.stats.camera_reused += 1,
            Source::Absent => self.stats.camera_absent += 1,
            Source::Fresh => {}
        }
        let Some(imu) = imu else {
            // No IMU sample has ever been seen: nothing to update with.
            let failure = self.engine.end_step().err();
            if let Some(e) = &failure {
                self.count_failure(e);
            }
            return StepReport { imu: imu_src, camera: cam_src, rows: 0, failure, gate: Decision::default() };
        };

        // Update (steps 7-13).
        let lin = model::linearise(&self.x, &self.setup, self.variant, markers.as_ref());
        let mut z = MeasVec::zeros();
        z.fixed_rows_mut::<3>(0).copy_from(&imu.gyro);
        z.fixed_rows_mut::<3>(3).copy_from(&imu.acc);
        let mut innovation = z - lin.h;
        innovation.rows_mut(lin.rows, crate::N_MEAS - lin.rows).fill(0.0);
        // Past the envelope the engine's P is clamped (too small: [`CovarianceEngine::out_of_envelope`]),
        // so a gate on it would reject the data that brings the filter back: the step after one
        // that left the envelope runs ungated.
        let gate = if self.left_envelope { None } else { self.gate };
        let m = Measurement { rows: lin.rows, c: lin.c, innovation, r_diag: self.setup.filter.qz_diag, gate };
        // An update that failed before it started leaves a deferred prediction to end_step.
        let updated = self.engine.update(&m);
        match (updated, self.engine.end_step()) {
            (Ok(corr), Ok(())) => {
                self.x += corr.dx;
                model::normalise_quaternion(&mut self.x);
                self.stats.gate.add(&corr.gate);
                StepReport { imu: imu_src, camera: cam_src, rows: lin.rows, failure: None, gate: corr.gate }
            }
            (Err(e), _) | (Ok(_), Err(e)) => {
                self.count_failure(&e);
                StepReport { imu: imu_src, camera: cam_src, rows: lin.rows, failure: Some(e), gate: Decision::default() }
            }
        }
    }

    /// The current P diagonal.
    pub fn p_diag(&self) -> StateVec {
        self.engine.covariance().diagonal()
    }
}

/// One row of a replay: the state and P's diagonal after step k (k = 0: x0).
#[derive(Debug, Clone, PartialEq)]
pub struct StateRow {
    pub k: i64,
    pub x: StateVec,
    pub p_diag: StateVec,
}

/// A whole replay.
#[derive(Debug, Clone)]
pub struct Replay {
    pub rows: Vec<StateRow>,
    pub reports: Vec<StepReport>,
    pub stats: RunStats,
    /// Wall time spent in `step`, in seconds.
    pub step_seconds: f64,
}

/// Runs the filter over a trace: sample 0 initialises, each later sample is one step.
pub fn replay<E: CovarianceEngine>(filter: &mut Filter<E>, trace: &Trace, mut progress: impl FnMut(usize)) -> Replay {
    let mut rows = Vec::with_capacity(trace.len());
    let mut reports = Vec::with_capacity(trace.len());
    let mut step_seconds = 0.0;
    let first = &trace.samples[0];
    filter.initialise(first);
    rows.push(StateRow { k: first.k, x: filter.x, p_diag: filter.p_diag() });
    for (i, s) in trace.samples.iter().enumerate().skip(1) {
        let t = std::time::Instant::now();
        reports.push(filter.step(s));
        step_seconds += t.elapsed().as_secs_f64();
        rows.push(StateRow { k: s.k, x: filter.x, p_diag: filter.p_diag() });
        progress(i);
    }
    Replay { rows, reports, stats: filter.stats.clone(), step_seconds }
}

/// Why [`try_replay`] stopped a run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// A bus or simulator error, or an engine error that leaves no usable state.
    #[error("step k = {k}: {error} (the {engine} engine cannot go on; the run stops here)")]
    Engine { k: i64, engine: String, error: EngineError },
    /// A state or covariance entry that is NaN or infinite.
    #[error("step k = {k}: {what} is {value} (not finite); the run stops here")]
    NonFinite { k: i64, what: String, value: f64 },
}

/// An engine error that ends a run: the pivot failures (`Singular`, `NotPositiveDefinite`) are
/// recoverable (the step keeps the predicted state), a bus or simulator error or a non-finite
/// value inside the engine is not.
pub fn is_fatal(e: &EngineError) -> bool {
    matches!(e, EngineError::Backend(_) | EngineError::NonFinite(_) | EngineError::BadRows(_))
}

/// [`replay`], checked after every step: a fatal engine error ([`is_fatal`]) or a non-finite
/// state or covariance entry ends the run with an error naming the step.
pub fn try_replay<E: CovarianceEngine>(filter: &mut Filter<E>, trace: &Trace, mut progress: impl FnMut(usize)) -> Result<Replay, ReplayError> {
    let mut rows = Vec::with_capacity(trace.len());
    let mut reports = Vec::with_capacity(trace.len());
    let mut step_seconds = 0.0;
    let first = &trace.samples[0];
    filter.initialise(first);
    rows.push(StateRow { k: first.k, x: filter.x, p_diag: filter.p_diag() });
    for (i, s) in trace.samples.iter().enumerate().skip(1) {
        let t = std::time::Instant::now();
        let report = filter.step(s);
        step_seconds += t.elapsed().as_secs_f64();
        if let Some(e) = report.failure.as_ref().filter(|e| is_fatal(e)) {
            return Err(ReplayError::Engine { k: s.k, engine: filter.engine.name(), error: e.clone() });
        }
        if let Some(j) = filter.x.iter().position(|v| !v.is_finite()) {
            return Err(ReplayError::NonFinite { k: s.k, what: format!("state x{j}"), value: filter.x[j] });
        }
        let p = filter.engine.covariance();
        if let Some(j) = p.iter().position(|v| !v.is_finite()) {
            let (r, c) = (j % N_STATE, j / N_STATE);
            return Err(ReplayError::NonFinite { k: s.k, what: format!("covariance P{r}_{c}"), value: p[(r, c)] });
        }
        reports.push(report);
        rows.push(StateRow { k: s.k, x: filter.x, p_diag: p.diagonal() });
        progress(i);
    }
    Ok(Replay { rows, reports, stats: filter.stats.clone(), step_seconds })
}

/// Position (mm) and roll/pitch/yaw (deg) of a state.
pub fn pose_mm_deg(x: &StateVec) -> ([f64; 3], [f64; 3]) {
    let p = x.fixed_rows::<3>(idx::P) * 1000.0;
    let rpy = model::euler_rpy(&x.fixed_rows::<4>(idx::Q).into_owned()).map(f64::to_degrees);
    ([p.x, p.y, p.z], [rpy.x, rpy.y, rpy.z])
}

/// Largest position (mm) and attitude (deg, rotation angle between the quaternions) deviation
/// between two states.
pub fn pose_deviation(a: &StateVec, b: &StateVec) -> (f64, f64) {
    let dp = (a.fixed_rows::<3>(idx::P) - b.fixed_rows::<3>(idx::P)).norm() * 1000.0;
    let qa = a.fixed_rows::<4>(idx::Q).normalize();
    let qb = b.fixed_rows::<4>(idx::Q).normalize();
    // Relative rotation conj(qa) * qb; atan2 keeps precision for tiny angles.
    let (va, vb) = (qa.fixed_rows::<3>(1), qb.fixed_rows::<3>(1));
    let vec = vb * qa[0] - va * qb[0] - va.cross(&vb);
    let angle = 2.0 * vec.norm().atan2(qa.dot(&qb).abs());
    (dp, angle.to_degrees())
}

const _: () = assert!(N_STATE == 25);
