//! The states CSV (`k,x0..x24,P0_0..P24_24`), written by every engine and read back for the
//! published reference, and the comparison against that reference.

use std::io::Write;
use std::path::Path;

use crate::ekf::StateRow;
use crate::ekf::model::StateVec;
use crate::error::{DataError, DataErrorKind};
use crate::N_STATE;

/// The vendored output of the published C filter on the vendored trace.
pub const VENDORED_REFERENCE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/stewart/reference_states.csv");

/// The header of a states CSV.
pub fn header() -> Vec<String> {
    let mut h = vec!["k".to_string()];
    h.extend((0..N_STATE).map(|i| format!("x{i}")));
    h.extend((0..N_STATE).map(|i| format!("P{i}_{i}")));
    h
}

/// Writes rows as CSV. Floats use Rust's shortest round-trip form (`{:?}`: exponent for tiny
/// and huge values), so equal states give equal
/// bytes whatever engine produced them.
pub fn write_states(mut w: impl Write, rows: &[StateRow]) -> std::io::Result<()> {
    writeln!(w, "{}", header().join(","))?;
    for r in rows {
        write!(w, "{}", r.k)?;
        for v in r.x.iter().chain(r.p_diag.iter()) {
            write!(w, ",{v:?}")?;
        }
        writeln!(w)?;
    }
    Ok(())
}

/// Reads a states CSV (e.g. `reference_states.csv`).
pub fn read_states(path: impl AsRef<Path>) -> Result<Vec<StateRow>, DataError> {
    let path = path.as_ref();
    let err = |line, col: Option<&str>, kind| DataError::new(path, line, col, kind);
    let mut rdr = csv::ReaderBuilder::new()
        .flexible(true)
        .from_path(path)
        .map_err(|e| err(None, None, DataErrorKind::Io(e.to_string())))?;
    let want = header();
    let got: Vec<String> = rdr.headers().map_err(|e| err(Some(1), None, DataErrorKind::Syntax(e.to_string())))?.iter().map(str::to_owned).collect();
    if let Some(missing) = want.iter().find(|c| !got.contains(c)) {
        return Err(err(Some(1), Some(missing), DataErrorKind::MissingColumn(missing.clone())));
    }
    if let Some(extra) = got.iter().find(|c| !want.contains(c)) {
        return Err(err(Some(1), Some(extra), DataErrorKind::ExtraColumn(extra.clone())));
    }
    if got != want {
        return Err(err(Some(1), None, DataErrorKind::Invalid("columns out of order".into())));
    }
    let mut rows = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(|e| err(e.position().map(|p| p.line() as usize), None, DataErrorKind::Syntax(e.to_string())))?;
        let line = rec.position().map(|p| p.line() as usize);
        if rec.len() != want.len() {
            return Err(err(line, None, DataErrorKind::FieldCount { expected: want.len(), found: rec.len() }));
        }
        let k: i64 = rec[0].parse().map_err(|_| err(line, Some("k"), DataErrorKind::NotANumber(rec[0].to_string())))?;
        let mut vals = [0.0f64; 2 * N_STATE];
        for (j, v) in vals.iter_mut().enumerate() {
            let text = &rec[j + 1];
            *v = text.parse().map_err(|_| err(line, Some(&want[j + 1]), DataErrorKind::NotANumber(text.to_string())))?;
            if !v.is_finite() {
                return Err(err(line, Some(&want[j + 1]), DataErrorKind::NotFinite(*v)));
            }
        }
        rows.push(StateRow {
            k,
            x: StateVec::from_column_slice(&vals[..N_STATE]),
            p_diag: StateVec::from_column_slice(&vals[N_STATE..]),
        });
    }
    Ok(rows)
}

/// The comparison rule against the published reference: |a - b| <= max(rel |b|, abs).
#[derive(Debug, Clone, Copy)]
pub struct Tolerance {
    pub rel: f64,
    pub abs: f64,
}

/// The tolerance of issue #2: 1e-7 relative or 1e-10 absolute, whichever is larger.
pub const REFERENCE_TOLERANCE: Tolerance = Tolerance { rel: 1e-7, abs: 1e-10 };

/// The worst entry of a comparison.
#[derive(Debug, Clone, PartialEq)]
pub struct Deviation {
    pub k: i64,
    /// Column name (`x3`, `P10_10`).
    pub column: String,
    pub ours: f64,
    pub reference: f64,
    /// |ours - reference| / max(rel |reference|, abs): <= 1 passes.
    pub ratio: f64,
}

/// Compares every state and P diagonal entry; returns the worst one (by tolerance ratio).
pub fn compare(ours: &[StateRow], reference: &[StateRow], tol: Tolerance) -> Result<Deviation, String> {
    if ours.len() != reference.len() {
        return Err(format!("{} rows against {} reference rows", ours.len(), reference.len()));
    }
    let names = header();
    let mut worst: Option<Deviation> = None;
    for (a, b) in ours.iter().zip(reference) {
        if a.k != b.k {
            return Err(format!("row k = {} against reference k = {}", a.k, b.k));
        }
        for (j, (x, y)) in a.x.iter().chain(a.p_diag.iter()).zip(b.x.iter().chain(b.p_diag.iter())).enumerate() {
            let ratio = (x - y).abs() / (tol.rel * y.abs()).max(tol.abs);
            if worst.as_ref().is_none_or(|w| ratio > w.ratio) {
                worst = Some(Deviation { k: a.k, column: names[j + 1].clone(), ours: *x, reference: *y, ratio });
            }
        }
    }
    worst.ok_or_else(|| "no rows".to_string())
}
