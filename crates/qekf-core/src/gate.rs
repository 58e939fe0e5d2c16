//! The innovation gate: a chi-square test per measurement group, decided between the innovation
//! (M = P H^T, S = H M + R) and the rest of the update, written once and used by every engine
//! (f64, the fixed-point model, the coprocessor's host, the M3 filter).
//!
//! A group is the gyro (rows 0..3), the accelerometer (rows 3..6) or one marker (two rows). Its
//! normalised innovation squared is `NIS = nu_g^T S_gg^-1 nu_g` with `S_gg` the group's own
//! diagonal block of S. Row scaling (the whitening W) leaves it unchanged, so the f64 engine
//! and the scaled engines compute the same quantity. A group whose NIS exceeds its kind's
//! threshold (or whose block is not positive definite in f64) is **rejected** and excluded
//! exactly, as if it had not been measured: [`crate::program::exclude`] writes what the
//! innovation phase computes for a row of H and nu that is zero (a zero column of M, a zero
//! row and column of S but for `S_rr = R_rr`, `nu_r = 0`), so its gain column is exactly zero.
//!
//! The decision is computed in f64 from the values of the stored words (exact for words up to
//! 53 bits) by an LDL^T of the block, with IEEE-754 operations only (+, -, *, /, no square
//! root), so it is bit-for-bit the same on the host and on the Cortex-M3's soft float: the
//! fixed model, the rtl and verilator engines and the firmware decide alike.

/// The kind of a measurement group.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Kind {
    Gyro,
    Acc,
    Marker,
}

impl Kind {
    pub const ALL: [Kind; 3] = [Kind::Gyro, Kind::Acc, Kind::Marker];
    pub fn name(self) -> &'static str {
        match self {
            Kind::Gyro => "gyro",
            Kind::Acc => "acc",
            Kind::Marker => "marker",
        }
    }
}

/// One measurement group: `len` rows from `first`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Group {
    pub kind: Kind,
    pub first: usize,
    pub len: usize,
}

impl Group {
    pub fn rows(&self) -> core::ops::Range<usize> {
        self.first..self.first + self.len
    }
}

/// Every group of a 14-row update, in row order (a 6-row update has the first two).
pub const GROUPS: [Group; 6] = [
    Group { kind: Kind::Gyro, first: 0, len: 3 },
    Group { kind: Kind::Acc, first: 3, len: 3 },
    Group { kind: Kind::Marker, first: 6, len: 2 },
    Group { kind: Kind::Marker, first: 8, len: 2 },
    Group { kind: Kind::Marker, first: 10, len: 2 },
    Group { kind: Kind::Marker, first: 12, len: 2 },
];

/// The groups of an update over `rows` measurement rows (6 or 14; others have none).
pub fn groups(rows: usize) -> &'static [Group] {
    match rows {
        6 => &GROUPS[..2],
        14 => &GROUPS[..],
        _ => &[],
    }
}

/// NIS thresholds per kind. A group is accepted when `NIS <= threshold`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    pub gyro: f64,
    pub acc: f64,
    pub marker: f64,
}

impl Thresholds {
    pub fn for_kind(&self, k: Kind) -> f64 {
        match k {
            Kind::Gyro => self.gyro,
            Kind::Acc => self.acc,
            Kind::Marker => self.marker,
        }
    }
    /// Every threshold infinite: nothing is ever rejected (but the NIS is still computed).
    pub const OPEN: Thresholds = Thresholds { gyro: f64::INFINITY, acc: f64::INFINITY, marker: f64::INFINITY };
}

/// The default thresholds (an optional `[gate]` section of `setup.toml` overrides them): the
/// scaled chi-square rule `qekf::ekf::gate` fits to the vendored real trace, a false alarm of
/// 1e-6 under the fitted model (`tests/gate.rs` recomputes them). On that trace the largest
/// leave-one-out NIS are 61 (gyro), 424 (acc) and 912 (marker), so nothing is rejected there;
/// a gyro spike of 1.5 rad/s scores ~36,000 and a marker 100 px off ~1.7e6.
pub const DEFAULT_THRESHOLDS: Thresholds = Thresholds { gyro: 247.0, acc: 1240.0, marker: 1720.0 };

/// The outcome of the gate on one update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// Bit g set: group `GROUPS[g]` was rejected.
    pub rejected: u8,
    /// Number of groups evaluated (the first `evaluated` of [`GROUPS`]).
    pub evaluated: u8,
    /// Each evaluated group's NIS (`INFINITY` for a block that is not positive definite).
    pub nis: [f64; GROUPS.len()],
}

impl Default for Decision {
    fn default() -> Self {
        Decision { rejected: 0, evaluated: 0, nis: [0.0; GROUPS.len()] }
    }
}

impl Decision {
    pub fn is_rejected(&self, group: usize) -> bool {
        self.rejected & (1 << group) != 0
    }
    /// Rejected groups of a kind.
    pub fn count(&self, kind: Kind) -> usize {
        (0..self.evaluated as usize).filter(|&g| GROUPS[g].kind == kind && self.is_rejected(g)).count()
    }
    /// The rejected groups.
    pub fn rejected_groups(&self) -> impl Iterator<Item = &'static Group> + '_ {
        (0..self.evaluated as usize).filter(|&g| self.is_rejected(g)).map(|g| &GROUPS[g])
    }
    /// Whether measurement row `r` was rejected.
    pub fn row_rejected(&self, r: usize) -> bool {
        self.rejected_groups().any(|g| g.rows().contains(&r))
    }
}

/// `nu^T S^-1 nu` of a block of `len <= 3` rows by LDL^T, `s(i, j)` read for `j <= i` (local
/// indices). `None` if a pivot is not positive or the result is not finite.
pub fn nis(len: usize, s: impl Fn(usize, usize) -> f64, nu: impl Fn(usize) -> f64) -> Option<f64> {
    debug_assert!(len <= 3);
    let mut l = [[0.0f64; 3]; 3];
    let mut d = [0.0f64; 3];
    for i in 0..len {
        for j in 0..i {
            // l[i][j] = (s_ij - sum_k<j l_ik d_k l_jk) / d_j
            let mut v = s(i, j);
            for k in 0..j {
                v -= l[i][k] * d[k] * l[j][k];
            }
            l[i][j] = v / d[j];
        }
        let mut v = s(i, i);
        for k in 0..i {
            v -= l[i][k] * l[i][k] * d[k];
        }
        if !(v > 0.0) || !v.is_finite() {
            return None;
        }
        d[i] = v;
    }
    // Forward substitution L y = nu, then sum y_i^2 / d_i.
    let mut y = [0.0f64; 3];
    let mut out = 0.0;
    for i in 0..len {
        let mut v = nu(i);
        for k in 0..i {
            v -= l[i][k] * y[k];
        }
        y[i] = v;
        out += v * v / d[i];
    }
    out.is_finite().then_some(out)
}

/// The gate on an update over `rows` rows: `s(r, c)` (global rows, `c <= r`) and `nu(r)` are
/// the values of S and of the innovation, in any row scaling.
///
/// Each group is tested on its **leave-one-out** NIS ([`loo_nis`]): its innovation given every
/// other group still accepted. A group's own-block NIS cannot see a marker that disagrees with
/// the other three (the pose's uncertainty, shared by all four, swamps it: a marker 100 px off
/// scores 37 against its own block, less than honest samples), while its LOO NIS is 10^6. The
/// worst group (largest NIS over its threshold) is rejected and the others tested again without
/// it, until every remaining group passes (at most one round per group). If S over the
/// remaining rows is not positive definite in f64 the gate rejects nothing more (the Cholesky
/// that follows reports the pivot).
pub fn decide(th: &Thresholds, rows: usize, s: impl Fn(usize, usize) -> f64, nu: impl Fn(usize) -> f64) -> Decision {
    let gs = groups(rows);
    let mut d = Decision { evaluated: gs.len() as u8, ..Decision::default() };
    let mut active: u16 = gs.iter().fold(0, |m, g| m | (((1u16 << g.len) - 1) << g.first));
    for _ in 0..gs.len() {
        let Some(loo) = loo_nis(rows, active, &s, &nu) else { break };
        let mut worst: Option<(usize, f64)> = None;
        for (g, grp) in gs.iter().enumerate() {
            if d.is_rejected(g) {
                continue;
            }
            d.nis[g] = loo[g];
            let ratio = loo[g] / th.for_kind(grp.kind);
            if !(ratio <= 1.0) && worst.map_or(true, |(_, r)| ratio > r || r.is_nan()) {
                worst = Some((g, ratio));
            }
        }
        let Some((g, _)) = worst else { break };
        d.rejected |= 1 << g;
        active &= !(((1u16 << gs[g].len) - 1) << gs[g].first);
        if active == 0 {
            break;
        }
    }
    d
}

/// Counters of gate rejections, by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GateCounts {
    pub gyro: u32,
    pub acc: u32,
    pub marker: u32,
}

impl GateCounts {
    pub fn add(&mut self, d: &Decision) {
        self.gyro += d.count(Kind::Gyro) as u32;
        self.acc += d.count(Kind::Acc) as u32;
        self.marker += d.count(Kind::Marker) as u32;
    }
    pub fn total(&self) -> u32 {
        self.gyro + self.acc + self.marker
    }
}

impl core::fmt::Display for GateCounts {
    /// The `gate:` summary line's body: `gyro G, acc A, marker M rejected`.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "rejected gyro {}, acc {}, marker {} (groups)", self.gyro, self.acc, self.marker)
    }
}

/// In-place LDL^T of a symmetric `n x n` matrix (lower triangle of `a` read; `a` overwritten
/// with L below the diagonal and D on it). `false` if a pivot is not positive.
fn ldl<const N: usize>(a: &mut [[f64; N]; N], n: usize) -> bool {
    for j in 0..n {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k] * a[k][k];
        }
        if !(d > 0.0) || !d.is_finite() {
            return false;
        }
        a[j][j] = d;
        for i in j + 1..n {
            let mut v = a[i][j];
            for k in 0..j {
                v -= a[i][k] * a[j][k] * a[k][k];
            }
            a[i][j] = v / d;
        }
    }
    true
}

/// Leave-one-out NIS of each group whose rows are all in `active` (bit r: row r): the group's
/// innovation conditioned on every other active row, `nu_g|rest^T S_g|rest^-1 nu_g|rest`,
/// computed through the inverse of S over the active rows: with `u = S^-1 nu` it equals
/// `u_g^T ((S^-1)_gg)^-1 u_g`. Groups not wholly active get `INFINITY`. `None` if S over the
/// active rows is not positive definite in f64.
pub fn loo_nis(rows: usize, active: u16, s: impl Fn(usize, usize) -> f64, nu: impl Fn(usize) -> f64) -> Option<[f64; GROUPS.len()]> {
    let idx: heapless_rows::Rows = heapless_rows::Rows::from_mask(rows, active);
    let n = idx.len;
    let mut a = [[0.0f64; 14]; 14];
    for i in 0..n {
        for j in 0..=i {
            a[i][j] = s(idx.r[i], idx.r[j]);
        }
    }
    let mut out = [f64::INFINITY; GROUPS.len()];
    if !ldl(&mut a, n) {
        return None;
    }
    // Columns of S^-1 by solving L D L^T x = e_k; u = S^-1 nu.
    let solve = |b: &mut [f64; 14]| {
        for i in 0..n {
            for k in 0..i {
                b[i] -= a[i][k] * b[k];
            }
        }
        for i in 0..n {
            b[i] /= a[i][i];
        }
        for i in (0..n).rev() {
            for k in i + 1..n {
                b[i] -= a[k][i] * b[k];
            }
        }
    };
    let mut u = [0.0f64; 14];
    for i in 0..n {
        u[i] = nu(idx.r[i]);
    }
    solve(&mut u);
    for (g, grp) in groups(rows).iter().enumerate() {
        // Local positions of the group's rows among the active ones.
        let mut pos = [0usize; 3];
        let mut m = 0;
        for i in 0..n {
            if grp.rows().contains(&idx.r[i]) {
                pos[m] = i;
                m += 1;
            }
        }
        if m != grp.len {
            continue;
        }
        let mut blk = [[0.0f64; 3]; 3];
        for (c, &pc) in pos[..m].iter().enumerate() {
            let mut e = [0.0f64; 14];
            e[pc] = 1.0;
            solve(&mut e);
            for (r, &pr) in pos[..m].iter().enumerate() {
                blk[r][c] = e[pr];
            }
        }
        if let Some(v) = nis(m, |i, j| blk[i][j], |i| u[pos[i]]) {
            out[g] = v;
        }
    }
    Some(out)
}

mod heapless_rows {
    pub struct Rows {
        pub r: [usize; 14],
        pub len: usize,
    }
    impl Rows {
        pub fn from_mask(rows: usize, active: u16) -> Rows {
            let mut r = [0usize; 14];
            let mut len = 0;
            for i in 0..rows.min(14) {
                if active & (1 << i) != 0 {
                    r[len] = i;
                    len += 1;
                }
            }
            Rows { r, len }
        }
    }
}
