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
/// scaled chi-square rule of `qekf::ekf::gate`, fitted to the vendored real trace and to the
/// experiments simulated with the paper's Table 6 and 8 sensor noise, a false alarm of 1e-12
/// under the fitted model (`tests/gate.rs` recomputes them). On the vendored trace the largest
/// NIS are 35 (gyro), 23 (acc) and 912 (marker), so nothing is rejected there; a gyro spike of
/// 1.5 rad/s scores ~30,000 and a marker 100 px off ~6e6.
pub const DEFAULT_THRESHOLDS: Thresholds = Thresholds { gyro: 2110.0, acc: 3090.0, marker: 4200.0 };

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
/// Each group is tested on its **leave-one-out** NIS ([`loo_nis`]): its innovation given the
/// other groups taken with it. Two stages, trusting the IMU first:
/// 1. the gyro and the accelerometer, each given the other (nearly their own blocks: a gyro
///    spike of 1.5 rad/s scores ~30,000). If both fail, the worse is rejected and the other
///    tested alone.
/// 2. the markers, given the accepted IMU groups: the largest set of markers in which every
///    marker passes given the others of the set (4, then each 3 of them, ... ; among sets of the
///    same size, the one whose worst NIS-to-threshold ratio is smallest, the first in
///    lexicographic order on a tie) is kept, the others rejected. A marker's own block cannot
///    see that it disagrees with the other three (the pose's uncertainty, shared by all four,
///    swamps it: a marker 100 px off scores 37 against its own block, less than honest
///    samples); given the others it scores ~10^6. Testing whole sets, not removing the worst
///    one at a time, keeps two swapped markers from outvoting the two good ones.
///
/// If S over the rows of a candidate set is not positive definite in f64 the set does not pass;
/// if no set of a stage can be evaluated, each of its groups is tested on its own diagonal
/// block (and one whose block is not positive definite either is rejected). The usual case
/// (every group passes) costs one [`loo_nis`] per stage.
pub fn decide(th: &Thresholds, rows: usize, s: impl Fn(usize, usize) -> f64, nu: impl Fn(usize) -> f64) -> Decision {
    let gs = groups(rows);
    let mut d = Decision { evaluated: gs.len() as u8, ..Decision::default() };
    let mask = |g: &Group| ((1u16 << g.len) - 1) << g.first;
    // How far over its threshold a NIS is (<= 1: passes); a threshold that is not positive
    // passes nothing.
    let ratio = |g: usize, v: f64| {
        let t = th.for_kind(gs[g].kind);
        if t > 0.0 {
            v / t
        } else {
            f64::INFINITY
        }
    };

    // Stage 1: the IMU groups.
    let imu: [usize; 2] = [0, 1];
    let mut imu_rows: u16 = imu.iter().filter(|&&g| g < gs.len()).fold(0, |m, &g| m | mask(&gs[g]));
    // A group's own block: the fallback where S over the rows in question is not positive
    // definite in f64.
    let own = |g: usize| {
        let f = gs[g].first;
        nis(gs[g].len, |i, j| s(f + i, f + j), |i| nu(f + i)).unwrap_or(f64::INFINITY)
    };
    if imu_rows != 0 {
        let loo = loo_nis(rows, imu_rows, &s, &nu);
        if loo.is_none() {
            for g in imu {
                d.nis[g] = own(g);
                if !(ratio(g, d.nis[g]) <= 1.0) {
                    d.rejected |= 1 << g;
                    imu_rows &= !mask(&gs[g]);
                }
            }
        }
        if let Some(loo) = loo {
            let fails: [bool; 2] = [0, 1].map(|g| !(ratio(g, loo[g]) <= 1.0));
            d.nis[0] = loo[0];
            d.nis[1] = loo[1];
            match fails {
                [false, false] => {}
                [true, true] => {
                    // The worse one goes; the other is tested alone (its own block).
                    let (bad, other) = if ratio(0, loo[0]) >= ratio(1, loo[1]) || loo[1].is_nan() { (0, 1) } else { (1, 0) };
                    d.rejected |= 1 << bad;
                    imu_rows &= !mask(&gs[bad]);
                    if let Some(l2) = loo_nis(rows, imu_rows, &s, &nu) {
                        d.nis[other] = l2[other];
                        if !(ratio(other, l2[other]) <= 1.0) {
                            d.rejected |= 1 << other;
                            imu_rows = 0;
                        }
                    }
                }
                [a, _] => {
                    let bad = if a { 0 } else { 1 };
                    d.rejected |= 1 << bad;
                    imu_rows &= !mask(&gs[bad]);
                }
            }
        }
    }

    // Stage 2: the largest consistent set of markers, given the accepted IMU groups.
    let markers: &[Group] = if gs.len() > 2 { &gs[2..] } else { &[] };
    let n = markers.len();
    if n == 0 {
        return d;
    }
    let full: u8 = (1u8 << n) - 1;
    let mut first_loo: Option<[f64; GROUPS.len()]> = None;
    let mut chosen: Option<(u8, [f64; GROUPS.len()])> = None;
    let mut any_evaluated = false;
    for size in (1..=n as u32).rev() {
        let mut best: Option<(u8, f64, [f64; GROUPS.len()])> = None;
        for set in 1..=full {
            if set.count_ones() != size {
                continue;
            }
            let rows_of = (0..n).filter(|&m| set & (1 << m) != 0).fold(imu_rows, |acc, m| acc | mask(&markers[m]));
            let Some(loo) = loo_nis(rows, rows_of, &s, &nu) else { continue };
            any_evaluated = true;
            if set == full {
                first_loo = Some(loo);
            }
            let worst = (0..n).filter(|&m| set & (1 << m) != 0).map(|m| ratio(m + 2, loo[m + 2])).fold(0.0f64, |a, r| if r > a || r.is_nan() { r } else { a });
            if worst <= 1.0 && best.map_or(true, |(_, w, _)| worst < w) {
                best = Some((set, worst, loo));
            }
        }
        if let Some((set, _, loo)) = best {
            chosen = Some((set, loo));
            break;
        }
    }
    if !any_evaluated {
        for m in 0..n {
            let g = m + 2;
            d.nis[g] = own(g);
            if !(ratio(g, d.nis[g]) <= 1.0) {
                d.rejected |= 1 << g;
            }
        }
        return d;
    }
    let kept = chosen.map_or(0, |(set, _)| set);
    for m in 0..n {
        let g = m + 2;
        if kept & (1 << m) != 0 {
            d.nis[g] = chosen.map_or(f64::INFINITY, |(_, loo)| loo[g]);
        } else {
            d.rejected |= 1 << g;
            d.nis[g] = first_loo.map_or(f64::INFINITY, |loo| loo[g]);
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
    // u = S^-1 nu = L^-T D^-1 L^-1 nu.
    let mut u = [0.0f64; 14];
    for i in 0..n {
        let mut v = nu(idx.r[i]);
        for k in 0..i {
            v -= a[i][k] * u[k];
        }
        u[i] = v;
    }
    for i in 0..n {
        u[i] /= a[i][i];
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            u[i] -= a[k][i] * u[k];
        }
    }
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
        // (S^-1)_gg = X^T D^-1 X with X's columns x_c = L^-1 e_pos[c] (zero above pos[c]).
        let mut x = [[0.0f64; 14]; 3];
        for c in 0..m {
            let j = pos[c];
            x[c][j] = 1.0;
            for i in j + 1..n {
                let mut v = 0.0;
                for k in j..i {
                    v -= a[i][k] * x[c][k];
                }
                x[c][i] = v;
            }
        }
        let mut blk = [[0.0f64; 3]; 3];
        for r in 0..m {
            for c in 0..=r {
                let mut v = 0.0;
                for k in pos[r].max(pos[c])..n {
                    v += x[r][k] * x[c][k] / a[k][k];
                }
                blk[r][c] = v;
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
