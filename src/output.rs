//! The states CSV (`k,x0..x24,P0_0..P24_24`), written by every engine and read back for the
//! published reference, and the comparison against that reference.

use std::io::Write;
use std::path::Path;

use crate::ekf::model::StateVec;
use crate::ekf::StateRow;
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
    let bytes = crate::trace::read_capped(path, crate::trace::MAX_INPUT_BYTES)?;
    let mut rdr = csv::ReaderBuilder::new().flexible(true).from_reader(bytes.as_slice());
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
        if rows.len() > crate::trace::MAX_SAMPLES {
            return Err(crate::trace::too_many_samples(path, line.unwrap_or(0)));
        }
        let k = crate::trace::parse_index(path, line.unwrap_or(0), &rec[0], None)?;
        let mut vals = [0.0f64; 2 * N_STATE];
        for (j, v) in vals.iter_mut().enumerate() {
            let text = &rec[j + 1];
            *v = text.parse().map_err(|_| err(line, Some(&want[j + 1]), DataErrorKind::NotANumber(text.to_string())))?;
            if !v.is_finite() {
                return Err(err(line, Some(&want[j + 1]), DataErrorKind::NotFinite(*v)));
            }
        }
        rows.push(StateRow { k, x: StateVec::from_column_slice(&vals[..N_STATE]), p_diag: StateVec::from_column_slice(&vals[N_STATE..]) });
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

/// The temporary file beside `target` that [`write_via_temp`] writes first (same directory, so
/// the rename is atomic; the name keeps the target's extension).
pub fn temp_path(target: &Path) -> std::path::PathBuf {
    let name = target.file_name().map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    target.with_file_name(format!(".{name}.qekf-tmp-{}", std::process::id()))
}

/// Writes `target` through a temporary file beside it: `write` gets the temporary path, and
/// only when it succeeds is the file renamed onto `target` (a failed or interrupted write
/// leaves `target` as it was). Every writer of the command line goes through here.
pub fn write_via_temp<T>(target: &Path, write: impl FnOnce(&Path) -> anyhow::Result<T>) -> anyhow::Result<T> {
    use anyhow::Context;
    if target.is_dir() {
        anyhow::bail!("cannot write {}: it is a directory", target.display());
    }
    let tmp = temp_path(target);
    let result = write(&tmp).and_then(|v| {
        std::fs::rename(&tmp, target).with_context(|| format!("cannot rename {} to {}", tmp.display(), target.display()))?;
        Ok(v)
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// [`write_via_temp`] for a writer: buffered, flushed and synced before the rename.
pub fn write_file(target: &Path, write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> anyhow::Result<()> {
    use anyhow::Context;
    write_via_temp(target, |tmp| {
        let file = std::fs::File::create(tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
        let mut w = std::io::BufWriter::new(file);
        write(&mut w).and_then(|()| w.flush()).with_context(|| format!("cannot write {}", target.display()))?;
        w.get_ref().sync_all().with_context(|| format!("cannot write {}", target.display()))?;
        Ok(())
    })
}

/// What a path names, for comparing inputs with outputs: the canonical path, or for a file that
/// does not exist yet, its canonical parent directory and its name.
pub fn path_identity(p: &Path) -> std::path::PathBuf {
    if let Ok(c) = p.canonicalize() {
        return c;
    }
    let parent = match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let dir = parent.canonicalize().unwrap_or(parent);
    match p.file_name() {
        Some(n) => dir.join(n),
        None => dir,
    }
}

/// Refuses an output that is also an input, or two outputs that are the same file. Each path
/// comes with the option that named it (`--trace`, `--out`).
pub fn check_outputs(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> anyhow::Result<()> {
    let ins: Vec<_> = inputs.iter().map(|(o, p)| (*o, *p, path_identity(p))).collect();
    let outs: Vec<_> = outputs.iter().map(|(o, p)| (*o, *p, path_identity(p))).collect();
    for (i, (oo, op, oid)) in outs.iter().enumerate() {
        if let Some((io, ip, _)) = ins.iter().find(|(_, _, id)| id == oid) {
            anyhow::bail!(
                "{oo} {} is also the input {io} {}: refusing to overwrite an input (choose another output path)",
                op.display(),
                ip.display()
            );
        }
        if let Some((o2, p2, _)) = outs[..i].iter().find(|(_, _, id)| id == oid) {
            anyhow::bail!("{oo} {} and {o2} {} are the same file: choose two different output paths", op.display(), p2.display());
        }
    }
    Ok(())
}
