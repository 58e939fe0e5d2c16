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
//! The decision is computed in **integer arithmetic**, so it is bit-for-bit the same on every
//! machine: the f64 engine, the fixed model, the rtl and verilator engines' host and the
//! Cortex-M3 firmware all run this code. [`decide`] takes the values of S and nu (the f64
//! engine's, or a word's value, exact for words up to 53 bits); [`decide_words`] takes the
//! integer words and their Q formats (the fixed-point datapath's, through
//! `program::Arith::gate_decision`) and loads the same fixed-point system from them without any
//! `f64`, so both give the same decision and the same NIS. The method:
//! - each row and column is scaled by a power of two (exact) that puts the diagonal in
//!   [1/4, 1), and the innovation by one more power of two that puts it below 1; S becomes
//!   64-bit fixed-point words with 59 fractional bits (at least as fine as the f64 values
//!   relative to the diagonal), the innovation a block-floating vector (a shared exponent);
//! - an LDL^T, right-looking with the auxiliary vector, each pivot `d` also scaled by a power
//!   of two `4^sig` into [1/4, 1) with `2^sig ~ 1/sqrt(d)`, so that every word stays bounded:
//!   for a positive definite S the scaled column `c = w 2^sig` and `m = c / (d 4^sig)` stay
//!   within 1 and 2, every Schur complement entry within 1 (checked: a word past 1.25, 3 or 2
//!   means S is not positive definite). Each update `a -= c m` is one 64x64-bit product from
//!   three 32x32 multiplies (error under 3 units of 2^-59); the reciprocal of a pivot is
//!   computed once (Newton steps from the M3's 32-bit divide);
//! - a group's leave-one-out NIS is the contribution of its rows to `nu^T S^-1 nu` when they
//!   come last in the factorisation (the sum of `y_j^2 / d_j` over them): computed by
//!   bisection over the groups ([`loo_nis`]), and in the usual case of [`decide`] on one
//!   factorisation of all the rows, the IMU first, shared by both stages.
//!
//! On the matrices of the tests this is more accurate than the f64 LDL^T it replaces (six more
//! bits throughout; on S that the markers' common pose uncertainty makes ill-conditioned, the
//! error of the f64 version was up to 50 %, of this one 1 %). The block-floating innovation
//! costs the small entries some low bits next to a large one (an outlier of NIS 1e6 costs the
//! others about 10 of 59 bits). On the M3 the usual 14-row decision (nothing rejected) cost
//! about 86,000 instructions in `qekf cosim` when it read the words as f64 values (18,000 of
//! them the conversions) and 67,400 on the words ([`decide_words`]; 430,000 for the f64
//! version, whose soft-float operations cost 60-100 instructions each). Loops shaped for the
//! M3 (the products as signed 32x32 multiplies, `Split`; the update column by column in a
//! function of its own, `update`; scratch systems made once; the ratio test and the NIS's
//! conversion on the bits, `passes`, `scaled_f64`) bring it to about 53,700 with the same
//! integers (the mean over the vendored trace's 14-row steps, `qekf cosim --engine verilator
//! --lanes 8 --steps-csv`, column `gate`). Of those, measured on one step in a thumbv7m harness:
//! ~17,000 the 594 updates `a -= c m` (21 instructions each, the rest the loop over 146
//! columns), ~14,000 the 146 entries of the pivots' columns and the innovation's update,
//! ~8,000 the 36 pivots (the reciprocal, the NIS terms), ~6,500 the loading, ~2,500 clearing
//! the three systems, the rest the copies, the bisection and the decision.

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

/// `nu^T S^-1 nu` of a block of `len <= 3` rows, `s(i, j)` read for `j <= i` (local
/// indices), by the fixed-point LDL^T of [`loo_nis`]. `None` if the block is not positive
/// definite or the result is not finite.
pub fn nis(len: usize, s: impl Fn(usize, usize) -> f64, nu: impl Fn(usize) -> f64) -> Option<f64> {
    debug_assert!(len <= 3);
    let order = [0, 1, 2];
    let mut sys = Sys::new();
    Values(s, nu).load(&mut sys, &order[..len.min(3)])?;
    let v = sys.leaf(0, len.min(3), len.min(3))?;
    v.is_finite().then_some(v)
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
/// (every group passes) costs one LDL^T of all the rows, shared by the two stages (the IMU
/// rows first: their elimination is stage 1's and the start of stage 2's), and the bisection
/// over the markers' Schur complement.
pub fn decide(th: &Thresholds, rows: usize, s: impl Fn(usize, usize) -> f64, nu: impl Fn(usize) -> f64) -> Decision {
    decide_from(th, rows, &Values(s, nu))
}

/// [`decide`] on the words themselves: S's are `s(r, c)` (global rows, `c <= r`) with the value
/// `s(r, c) 2^-s_frac`, the innovation's `nu(r)` with the value `nu(r) 2^-nu_frac`. All
/// integer arithmetic from the words on (no conversion to `f64`: on the M3 that was a fifth of
/// the decision); for words below 2^53 in magnitude, whose values `f64` holds exactly, the
/// decision is bit for bit [`decide`]'s on those values, NIS included (each is loaded into
/// the same fixed-point system: the two loaders round the same real numbers the same way).
/// Larger words are taken exactly (`decide` would see them rounded).
pub fn decide_words(th: &Thresholds, rows: usize, s: impl Fn(usize, usize) -> i64, s_frac: i32, nu: impl Fn(usize) -> i64, nu_frac: i32) -> Decision {
    decide_from(th, rows, &Words { s, s_frac, nu, nu_frac })
}

/// What the gate reads S and the innovation from: their values ([`Values`]) or their words and
/// formats ([`Words`]), loaded into the fixed-point system over a set of global rows.
trait Source {
    /// The system over the global rows `order` (in that order); `None` as [`Sys::load`].
    fn load(&self, sys: &mut Sys, order: &[usize]) -> Option<()>;
}

/// S and the innovation as values: `s(r, c)` for `c <= r`, `nu(r)`.
struct Values<S, U>(S, U);

impl<S: Fn(usize, usize) -> f64, U: Fn(usize) -> f64> Source for Values<S, U> {
    fn load(&self, sys: &mut Sys, order: &[usize]) -> Option<()> {
        Sys::load(sys, order, &self.0, &self.1)
    }
}

/// S and the innovation as words and their fractional bits ([`decide_words`]).
struct Words<S, U> {
    s: S,
    s_frac: i32,
    nu: U,
    nu_frac: i32,
}

impl<S: Fn(usize, usize) -> i64, U: Fn(usize) -> i64> Source for Words<S, U> {
    fn load(&self, sys: &mut Sys, order: &[usize]) -> Option<()> {
        Sys::load_words(sys, order, &self.s, self.s_frac, &self.nu, self.nu_frac)
    }
}

fn decide_from(th: &Thresholds, rows: usize, src: &impl Source) -> Decision {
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
    // `ratio(g, v) <= 1.0` without the division (soft-float on the M3, ~120 instructions).
    let passes = |g: usize, v: f64| passes(v, th.for_kind(gs[g].kind));

    // Stage 1: the IMU groups.
    let imu: [usize; 2] = [0, 1];
    let mut imu_rows: u16 = imu.iter().filter(|&&g| g < gs.len()).fold(0, |m, &g| m | mask(&gs[g]));
    // A group's own block: the fallback where S over the rows in question is not positive
    // definite in f64.
    let own = |g: usize| {
        let (f, len) = (gs[g].first, gs[g].len.min(3));
        let order = [f, f + 1, f + 2];
        let mut sys = Sys::new();
        src.load(&mut sys, &order[..len]).and_then(|()| sys.leaf(0, len, len)).filter(|v| v.is_finite()).unwrap_or(f64::INFINITY)
    };
    // The usual case: one LDL^T of all the rows, shared by both stages.
    // (With two scratch systems for the copies of `imu_shared` and of stage 2's bisection, made
    // once: each `Sys::new` clears some 2 KB, a few hundred M3 instructions.)
    let mut shared = Sys::new();
    let mut pool = [Sys::EMPTY; 2];
    let fast = if imu_rows == 0b11_1111 { imu_shared(&mut shared, &mut pool[0], rows, src) } else { None };
    if imu_rows != 0 {
        let loo = match fast {
            Some([g, a]) => Some([g, a, f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY]),
            None => loo_wanted(rows, imu_rows, 0b11, src),
        };
        if loo.is_none() {
            for g in imu {
                d.nis[g] = own(g);
                if !passes(g, d.nis[g]) {
                    d.rejected |= 1 << g;
                    imu_rows &= !mask(&gs[g]);
                }
            }
        }
        if let Some(loo) = loo {
            let fails: [bool; 2] = [0, 1].map(|g| !passes(g, loo[g]));
            d.nis[0] = loo[0];
            d.nis[1] = loo[1];
            match fails {
                [false, false] => {}
                [true, true] => {
                    // The worse one goes; the other is tested alone (its own block).
                    let (bad, other) = if ratio(0, loo[0]) >= ratio(1, loo[1]) || loo[1].is_nan() { (0, 1) } else { (1, 0) };
                    d.rejected |= 1 << bad;
                    imu_rows &= !mask(&gs[bad]);
                    if let Some(l2) = loo_wanted(rows, imu_rows, 1 << other, src) {
                        d.nis[other] = l2[other];
                        if !passes(other, l2[other]) {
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
        // The best set so far, with its worst ratio once computed (only when another set of
        // its size passes too: for the usual four markers, never).
        let mut best: Option<(u8, Option<f64>, [f64; GROUPS.len()])> = None;
        let worst_of = |set: u8, loo: &[f64; GROUPS.len()]| {
            (0..n).filter(|&m| set & (1 << m) != 0).map(|m| ratio(m + 2, loo[m + 2])).fold(0.0f64, |a, r| if r > a || r.is_nan() { r } else { a })
        };
        for set in 1..=full {
            if set.count_ones() != size {
                continue;
            }
            let rows_of = (0..n).filter(|&m| set & (1 << m) != 0).fold(imu_rows, |acc, m| acc | mask(&markers[m]));
            let loo = if set == full && fast.is_some() && imu_rows == 0b11_1111 && n == 4 {
                // Every group: the markers' Schur complement is in `shared` already.
                let mut out = [f64::INFINITY; GROUPS.len()];
                let p = |g: usize| Part { g: g as u8, first: GROUPS[g].first as u8, len: 2 };
                loo_rec(&mut shared, &mut pool, 6, 14, &[p(2), p(3), p(4), p(5)], 0b11_1100, &mut out).map(|_| out)
            } else {
                loo_wanted(rows, rows_of, set << 2, src)
            };
            let Some(loo) = loo else { continue };
            any_evaluated = true;
            if set == full {
                first_loo = Some(loo);
            }
            // (The worst ratio is at most 1 exactly when every marker of the set passes.)
            if (0..n).all(|m| set & (1 << m) == 0 || passes(m + 2, loo[m + 2])) {
                best = match best {
                    None => Some((set, None, loo)),
                    Some((b, w, bl)) => {
                        let (w, worst) = (w.unwrap_or_else(|| worst_of(b, &bl)), worst_of(set, &loo));
                        if worst < w {
                            Some((set, Some(worst), loo))
                        } else {
                            Some((b, Some(w), bl))
                        }
                    }
                };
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
            if !passes(g, d.nis[g]) {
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

/// Whether a NIS `v` passes the threshold `t`, `v / t <= 1.0` (in f64) if `t > 0`, on the bits:
/// for a finite `t > 0` the rounded quotient is at most 1 exactly when `v <= t` (if `v > t`,
/// `v - t` is at least `t`'s unit in the last place, more than `t 2^-53`, so the quotient
/// exceeds the midpoint `1 + 2^-53` and rounds up); for `t = INFINITY`, when `v` is finite; NaN
/// passes nothing.
fn passes(v: f64, t: f64) -> bool {
    const INF: u64 = 0x7ff0_0000_0000_0000;
    let (vb, tb) = (v.to_bits(), t.to_bits());
    if tb.wrapping_sub(1) >= INF {
        // t is not in (0, INFINITY].
        return false;
    }
    let va = vb & !(1 << 63);
    if va > INF {
        return false;
    }
    if tb == INF {
        return va < INF;
    }
    // Both finite but for v = +-INFINITY; t > 0. v <= t: any v with the sign bit (below 0),
    // else the bits in order.
    vb >> 63 != 0 || vb <= tb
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
        if d.rejected == 0 {
            // The usual case: nothing to count.
            return;
        }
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

/// Stage 1 of the usual case (both IMU groups in play), on one LDL^T of all `rows` rows in
/// row order, the IMU first: the gyro given the accelerometer (a copy of the IMU block, the
/// accelerometer eliminated) and the accelerometer given the gyro (the gyro eliminated from all
/// the rows, then the accelerometer's pivots: their terms of `nu^T S^-1 nu`). On return `sys`
/// holds the Schur complement of the IMU rows in the markers' (rows 6..), the start of stage 2.
/// `None` if some pivot fails, which may be the markers' rows: then the caller computes stage 1
/// on the IMU rows alone.
fn imu_shared(sys: &mut Sys, b: &mut Sys, rows: usize, src: &impl Source) -> Option<[f64; 2]> {
    let order = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13];
    src.load(sys, &order[..rows])?;
    b.copy_from(sys, &[3, 4, 5, 0, 1, 2]);
    b.eliminate(0, 3, 6, false)?;
    let gyro = b.leaf(3, 6, 6)?;
    sys.eliminate(0, 3, rows, false)?;
    Some([gyro, sys.leaf(3, 6, rows)?])
}

/// Leave-one-out NIS of each group whose rows are all in `active` (bit r: row r): the group's
/// innovation conditioned on every other active row, `nu_g|rest^T S_g|rest^-1 nu_g|rest`,
/// i.e. the part of `nu^T S^-1 nu` that the group's rows add when they come last in the
/// LDL^T. Groups not wholly active get `INFINITY` (active rows outside them still condition
/// the others). `None` if S over the active rows is not positive definite (see the module
/// doc for how that is decided).
pub fn loo_nis(rows: usize, active: u16, s: impl Fn(usize, usize) -> f64, nu: impl Fn(usize) -> f64) -> Option<[f64; GROUPS.len()]> {
    loo_wanted(rows, active, u8::MAX, &Values(s, nu))
}

/// [`loo_nis`], computing only the groups of `want` (bit g: group g; the others get
/// `INFINITY`). The positive-definiteness check covers every active row all the same.
fn loo_wanted(rows: usize, active: u16, want: u8, src: &impl Source) -> Option<[f64; GROUPS.len()]> {
    let gs = groups(rows);
    let rows = rows.min(N);
    let whole = |g: &Group| {
        let m = ((1u16 << g.len) - 1) << g.first;
        active & m == m
    };
    // The local order: the active rows of no wholly active group first (a context part,
    // never wanted), then the wholly active groups in order.
    let mut order = [0usize; N];
    let mut n = 0;
    let mut parts = [Part { g: CONTEXT, first: 0, len: 0 }; GROUPS.len() + 1];
    let mut np = 0;
    let covered = gs.iter().filter(|g| whole(g)).fold(0u16, |m, g| m | ((1u16 << g.len) - 1) << g.first);
    for r in 0..rows {
        if active & (1 << r) != 0 && covered & (1 << r) == 0 {
            order[n] = r;
            n += 1;
        }
    }
    if n > 0 {
        parts[0].len = n as u8;
        np = 1;
    }
    let mut wanted = 0u8;
    for (g, grp) in gs.iter().enumerate() {
        if whole(grp) {
            parts[np] = Part { g: g as u8, first: n as u8, len: grp.len as u8 };
            np += 1;
            wanted |= want & (1 << g);
            for r in grp.rows() {
                order[n] = r;
                n += 1;
            }
        }
    }
    let mut out = [f64::INFINITY; GROUPS.len()];
    if n == 0 {
        return Some(out);
    }
    let mut sys = Sys::new();
    src.load(&mut sys, &order[..n])?;
    if wanted == 0 {
        // Nothing to compute: the positive-definiteness check alone.
        sys.eliminate(0, n, n, false)?;
    } else {
        loo_rec(&mut sys, &mut [], 0, n, &parts[..np], wanted, &mut out)?;
    }
    Some(out)
}

/// A part of a [`Sys`]: group `g` (or [`CONTEXT`]) on local rows `first..first + len`.
#[derive(Clone, Copy)]
struct Part {
    g: u8,
    first: u8,
    len: u8,
}

/// The part of the active rows that belongs to no wholly active group.
const CONTEXT: u8 = u8::MAX;

/// Leave-one-out NIS of the wanted parts of `sys` over local rows `base..n` (the Schur
/// complement of everything eliminated before `base`), `parts` covering those rows in order,
/// by bisection: split the parts in two halves of about equal rows; for each half that holds a
/// wanted part, eliminate the other half (a copy of the system in the order other half, this
/// half) and recurse on what is left. A part alone is a leaf: its NIS given all the rest is the
/// contribution of its rows to `nu^T S^-1 nu` ([`Sys::leaf`]). Every leaf's path is a complete
/// LDL^T of the rows, so each pivot check sees the whole matrix.
fn loo_rec(sys: &mut Sys, pool: &mut [Sys], base: usize, n: usize, parts: &[Part], want: u8, out: &mut [f64; GROUPS.len()]) -> Option<()> {
    let wanted = |p: &Part| p.g != CONTEXT && want & (1 << p.g) != 0;
    if parts.len() == 1 {
        if wanted(&parts[0]) {
            out[parts[0].g as usize] = sys.leaf(base, n, n)?;
        }
        return Some(());
    }
    let total = n - base;
    let (mut k, mut cum) = (1, parts[0].len as usize);
    let mut best = (2 * cum).abs_diff(total);
    for i in 1..parts.len() - 1 {
        cum += parts[i].len as usize;
        if (2 * cum).abs_diff(total) < best {
            best = (2 * cum).abs_diff(total);
            k = i + 1;
        }
    }
    let (lo, hi) = parts.split_at(k);
    let lo_rows: usize = lo.iter().map(|p| p.len as usize).sum();
    let hi_wanted = hi.iter().any(wanted);
    // The first half given the second: a reordered copy (the second half's rows first).
    if lo.iter().any(wanted) {
        let mut map = [0usize; N];
        let mut m = 0;
        for r in (base + lo_rows..n).chain(base..base + lo_rows) {
            map[m] = r;
            m += 1;
        }
        // A scratch system of `pool` if there is one left (its old words are never read:
        // `copy_from` writes every word of rows `..m`), else a new one.
        let mut own = None;
        let (b, rest) = match pool.split_first_mut() {
            Some((b, rest)) => (b, rest),
            None => (own.insert(Sys::new()), &mut [][..]),
        };
        b.copy_from(sys, &map[..m]);
        let pe = m - lo_rows;
        b.eliminate(0, pe, m, false)?;
        let mut sub = [Part { g: CONTEXT, first: 0, len: 0 }; GROUPS.len() + 1];
        for (i, p) in lo.iter().enumerate() {
            sub[i] = Part { g: p.g, first: p.first - base as u8 + pe as u8, len: p.len };
        }
        loo_rec(b, rest, pe, m, &sub[..lo.len()], want, out)?;
    }
    // The second half given the first: in place (the rows are in that order already, and
    // `sys` is not needed any more).
    if hi_wanted {
        sys.eliminate(base, base + lo_rows, n, false)?;
        loo_rec(sys, pool, base + lo_rows, n, hi, want, out)?;
    }
    Some(())
}

/// Most rows of a system.
const N: usize = 14;
/// Fractional bits of the fixed-point words: a value `v` is the `i64` `v * 2^FB`.
const FB: u32 = 59;
const ONE: i64 = 1 << FB;

/// Entries of the square array that holds a lower triangle of `N` rows; row `i` starts at
/// [`tri`]`(i)` (the entries above the diagonal are not used). Square, not packed, so that a
/// column's entries are a constant stride apart for [`update`]'s loop.
const TRI: usize = N * N;

#[inline(always)]
fn tri(i: usize) -> usize {
    i * N
}

/// A symmetric system in fixed point: `a` is the packed lower triangle of `E S E` with `E` the
/// diagonal of powers of two that puts each diagonal entry in [1/4, 1); `v` the innovation
/// `2^-g E nu` as the block-floating vector `V * 2^(x - FB)`.
#[derive(Clone, Copy)]
struct Sys {
    a: [i64; TRI],
    v: [i64; N],
    /// The block exponent of `v`.
    x: i32,
    /// The scale of the innovation: NIS = (NIS of the scaled system) * 4^g.
    g: i32,
    /// An innovation value was not finite: every NIS is `INFINITY`.
    nu_bad: bool,
    /// Scratch of [`Sys::eliminate`]: the pivot's column, scaled (`c` with 62 fractional bits,
    /// `m` with 61), as their high and low words, which the update multiplies.
    c: [Split; N],
    m: [Split; N],
}

/// A 64-bit word `x = h 2^32 + l` (`l` unsigned) prepared for [`prod_words`]'s product of two
/// of them, `c m 2^-64` with the low words' product dropped, as three signed 32x32 -> 64
/// multiplies (the M3's SMULL and SMLAL) and no sign corrections: with `l_s = l - b 2^32` the
/// low word as signed (`b = 1` if its top bit is set) and `h' = h + b` (so `x = h' 2^32 + l_s`),
/// the floors split exactly, `floor(ch ml / 2^32) = floor(ch ml_s / 2^32) + ch b_m` and
/// `floor(mh cl / 2^32) = floor(mh cl_s / 2^32) + mh b_c`, and `ch mh + ch b_m + mh b_c =
/// ch' mh' - b_c b_m`, so `prod_words(c, m) = ch' mh' + floor(ch ml_s / 2^32) + floor(mh cl_s /
/// 2^32) - b_c b_m` ([`Split::prod`]): the same integer. (The last three terms sum within an
/// `i32` for the words of [`Sys::eliminate`], at most 62 fractional bits and `|c| < 1.25` or
/// 61 and `|m| < 3`: their high words are under 1.25 2^30 and 1.5 2^30, the terms under 1.25
/// 2^29 + 1.5 2^29 + 3.)
#[derive(Clone, Copy)]
struct Split {
    /// `h`.
    h: i32,
    /// `l_s` (its sign bit is `b`).
    l: i32,
    /// `h' = h + b`.
    hb: i32,
}

impl Split {
    const ZERO: Split = Split { h: 0, l: 0, hb: 0 };

    #[inline(always)]
    fn of(x: i64) -> Split {
        let (h, l) = ((x >> 32) as i32, x as u32);
        Split { h, l: l as i32, hb: h.wrapping_add((l >> 31) as i32) }
    }

    /// `prod_words(c, m) - c.hb m.hb`, the small terms of [`Split`]'s product.
    #[inline(always)]
    fn low(c: Split, m: Split) -> i32 {
        let f = ((c.h as i64 * m.l as i64) >> 32) as i32;
        let g = ((m.h as i64 * c.l as i64) >> 32) as i32;
        f.wrapping_add(g).wrapping_sub(((c.l & m.l) as u32 >> 31) as i32)
    }

    /// [`prod_words`] of `c` and `m`.
    #[inline(always)]
    fn prod(c: Split, m: Split) -> i64 {
        c.hb as i64 * m.hb as i64 + Split::low(c, m) as i64
    }
}

impl Sys {
    /// The empty system (every word zero).
    const EMPTY: Sys = Sys { a: [0; TRI], v: [0; N], x: 0, g: 0, nu_bad: false, c: [Split::ZERO; N], m: [Split::ZERO; N] };

    fn new() -> Sys {
        Sys::EMPTY
    }

    /// The rows `map` of `src`, in that order.
    fn copy_from(&mut self, src: &Sys, map: &[usize]) {
        (self.x, self.g, self.nu_bad) = (src.x, src.g, src.nu_bad);
        for (i, &ri) in map.iter().enumerate() {
            self.v[i] = src.v[ri];
            for (j, &rj) in map[..=i].iter().enumerate() {
                self.a[tri(i) + j] = if ri >= rj { src.a[tri(ri) + rj] } else { src.a[tri(rj) + ri] };
            }
        }
    }

    /// The system over the global rows `order` (in that order). `None` if a diagonal entry is
    /// not positive or a value not finite, or if an off-diagonal entry exceeds 1 after the
    /// scaling (then `s_ij^2 > s_ii s_jj`: S is not positive definite).
    fn load(sys: &mut Sys, order: &[usize], s: &impl Fn(usize, usize) -> f64, nu: &impl Fn(usize) -> f64) -> Option<()> {
        let n = order.len();
        let mut e = [0i32; N];
        let mut diag = [0.0f64; N];
        for i in 0..n {
            let d = s(order[i], order[i]);
            // Positive and finite (the bits of a positive f64 below infinity).
            if !(1..0x7ff0_0000_0000_0000).contains(&d.to_bits()) {
                return None;
            }
            diag[i] = d;
            e[i] = log2_floor(d).div_euclid(2) + 1;
        }
        (sys.x, sys.nu_bad) = (0, false);
        for i in 0..n {
            for j in 0..i {
                let (r, c) = if order[i] >= order[j] { (order[i], order[j]) } else { (order[j], order[i]) };
                sys.a[tri(i) + j] = to_fixed(s(r, c), -(e[i] + e[j]))?;
            }
            sys.a[tri(i) + i] = to_fixed(diag[i], -2 * e[i])?;
        }
        // 2^g: the smallest power of two above every |nu_i| 2^-e_i.
        let mut g = i32::MIN;
        let mut nus = [0.0f64; N];
        for i in 0..n {
            let x = nu(order[i]);
            nus[i] = x;
            if !x.is_finite() {
                sys.nu_bad = true;
            } else if x != 0.0 {
                g = g.max(log2_floor(x.abs()) - e[i] + 1);
            }
        }
        sys.g = if g == i32::MIN { 0 } else { g };
        if !sys.nu_bad {
            for i in 0..n {
                // Below 1 in magnitude by the choice of g: the conversion cannot fail.
                sys.v[i] = to_fixed(nus[i], -e[i] - sys.g).unwrap_or(0);
            }
        }
        Some(())
    }

    /// [`Sys::load`] from words ([`decide_words`]): `s(r, c)` has the value `s(r, c) 2^-fs`,
    /// `nu(r)` the value `nu(r) 2^-fnu`. The exponents come from the words' leading bits and
    /// every entry is the same real number rounded the same way as in `load` ([`word_fixed`]
    /// and [`to_fixed`]), so the system is `load`'s on the words' values wherever `f64` holds
    /// them exactly.
    fn load_words(sys: &mut Sys, order: &[usize], s: &impl Fn(usize, usize) -> i64, fs: i32, nu: &impl Fn(usize) -> i64, fnu: i32) -> Option<()> {
        let n = order.len();
        let mut e = [0i32; N];
        let mut diag = [0i64; N];
        for i in 0..n {
            let d = s(order[i], order[i]);
            if d <= 0 {
                return None;
            }
            diag[i] = d;
            e[i] = (log2_word(d as u64) - fs).div_euclid(2) + 1;
        }
        // A value `w 2^-f` times 2^k is `w` shifted by `k - f + FB` units of 2^-FB.
        let fb = FB as i32;
        (sys.x, sys.nu_bad) = (0, false);
        // (The rows in order, the usual case, without the look-ups of `order`.)
        let ident = order.iter().enumerate().all(|(i, &r)| r == i);
        for i in 0..n.min(N) {
            let ui = fb - fs - e[i];
            for j in 0..i {
                let (r, c) = if ident {
                    (i, j)
                } else if order[i] >= order[j] {
                    (order[i], order[j])
                } else {
                    (order[j], order[i])
                };
                sys.a[tri(i) + j] = word_fixed(s(r, c), ui - e[j])?;
            }
            sys.a[tri(i) + i] = word_fixed(diag[i], ui - e[i])?;
        }
        // 2^g: the smallest power of two above every |nu_i| 2^-e_i.
        let mut g = i32::MIN;
        let mut nus = [0i64; N];
        for i in 0..n {
            let x = nu(order[i]);
            nus[i] = x;
            if x != 0 {
                g = g.max(log2_word(x.unsigned_abs()) - fnu - e[i] + 1);
            }
        }
        sys.g = if g == i32::MIN { 0 } else { g };
        for i in 0..n {
            // Below 1 in magnitude by the choice of g: the conversion cannot fail.
            sys.v[i] = word_fixed(nus[i], fb - fnu - e[i] - sys.g).unwrap_or(0);
        }
        Some(())
    }

    /// Eliminates pivots `p0..p1` from local rows `p0..n` (a right-looking LDL^T step with the
    /// auxiliary vector). If `nis`, returns the sum of the pivots' terms `y_j^2 / d_j` of
    /// `nu^T S^-1 nu` with `FB - 1` fractional bits in the scale of the current `x` (at most 3
    /// pivots: each term is at most 4). `None` if a pivot is not positive or a bound that
    /// positive definiteness implies fails (the pivot's scaled column `c` at or over 1.25, `m`
    /// at or over 3, an updated entry at or over 2): the scaled matrix's Schur complements of a
    /// positive definite S stay within 1 in magnitude, so these checks catch only matrices that
    /// are not, and they keep every word within its range.
    fn eliminate(&mut self, p0: usize, p1: usize, n: usize, nis: bool) -> Option<i64> {
        let mut acc = 0i64;
        // (At most N rows: lets the compiler drop the bounds checks of the loops below.)
        let n = n.min(N);
        for j in p0..p1.min(n) {
            let d = self.a[tri(j) + j];
            if d <= 0 {
                return None;
            }
            // d 4^sig in [1/4, 1) (d < 1: the diagonal only decreases).
            let sig = FB.saturating_sub(64 - d.leading_zeros()) / 2;
            // 1 / (d 4^sig) in (1, 4], with 60 fractional bits for `prod`.
            let r = recip(d << (2 * sig)) << 1;
            // The innovation first: z = v_j 2^sig (|z| <= 1, renormalising v if needed) and the
            // pivot's term y_j^2 / d_j = z^2 / (d 4^sig); the other rows' v_i -= w_i v_j / d =
            // m_i z below.
            let bits = 64 - self.v[j].unsigned_abs().leading_zeros();
            if bits + sig > FB {
                let k = bits + sig - FB;
                for v in &mut self.v[j..n] {
                    *v >>= k;
                }
                self.x += k as i32;
                acc >>= (2 * k).min(63);
            }
            let z62 = (self.v[j] << sig) << 3;
            if nis {
                // z^2 r with FB - 1 fractional bits (each term at most 4).
                acc += prod(z62, prod(z62, r) << 2);
            }
            // The column scaled by 2^sig ~ 1/sqrt(d): c = w 2^sig, |c| <= sqrt(d 4^sig a_ii) < 1
            // for a positive definite S; m = c / (d 4^sig), |m| < 1 / sqrt(d 4^sig) <= 2. The
            // checks (|c| < 1.25, |m| < 3) hold for such an S and keep the words in range.
            column(&self.a, &mut self.c, &mut self.m, j, n, sig, r)?;
            let big = innovate(&mut self.v[j + 1..n], &self.m[j + 1..n], z62);
            if big >= 1u64 << (FB + 1) {
                for v in &mut self.v[j + 1..n] {
                    *v >>= 2;
                }
                self.x += 2;
                acc >>= 4;
            }
            // a_ik -= w_i w_k / d = c_i m_k, none at or over 2.
            if !update(&mut self.a, &self.c, &self.m, j, n) {
                return None;
            }
        }
        Some(acc)
    }

    /// The NIS of local rows `base..n` (the last part, so: given everything eliminated before
    /// it), by eliminating them; `INFINITY` if an innovation value was not finite.
    /// The NIS of local rows `base..end` (at most 3), given everything eliminated before
    /// `base`, by eliminating them from rows `base..n`: the sum of their pivots' terms
    /// `y_j^2 / d_j`. `INFINITY` if an innovation value was not finite.
    fn leaf(&mut self, base: usize, end: usize, n: usize) -> Option<f64> {
        debug_assert!(end - base <= 3);
        // Normalise v up: its largest entry at 1/2 or more, for the terms' fixed-point sum.
        let big = self.v[base..n].iter().fold(0u64, |m, v| m | v.unsigned_abs());
        if big != 0 && big.leading_zeros() > 64 - FB {
            let k = big.leading_zeros() - (64 - FB);
            for v in &mut self.v[base..n] {
                *v <<= k;
            }
            self.x -= k as i32;
        }
        let acc = self.eliminate(base, end, n, true)?;
        let v = scaled_f64(acc, 2 * (self.x + self.g) - (FB as i32 - 1));
        Some(if self.nu_bad || !v.is_finite() { f64::INFINITY } else { v })
    }
}

/// The column of pivot `j` (rows `j + 1..n`) scaled, `c = w 2^sig` and `m = c r`, into the
/// scratch words; `None` if a bound fails (see [`Sys::eliminate`]). Its own function, so that
/// the M3's registers hold the loop.
#[inline(never)]
fn column(a: &[i64; TRI], cs: &mut [Split; N], ms: &mut [Split; N], j: usize, n: usize, sig: u32, r: i64) -> Option<()> {
    // |c| < 1.25 (with 62 fractional bits) is |w| < lim; |m| < 3 (with 58) is |m| < mlim; as
    // unsigned windows: |x| < l exactly when x + l - 1 is in [0, 2 l - 2].
    let lim = 5u64 << (FB - 2 - sig);
    const MLIM: u64 = 3 << (FB - 1);
    let r = Split::of(r);
    let n = n.min(N);
    let mut at = tri(j + 1) + j;
    for i in j + 1..n {
        let w = a[at];
        at += N;
        if (w as u64).wrapping_add(lim - 1) > 2 * lim - 2 {
            return None;
        }
        // c with 62 fractional bits, m = c r with 58, then 61.
        let c = Split::of(w << (sig + 3));
        let mi = Split::prod(c, r);
        if (mi as u64).wrapping_add(MLIM - 1) > 2 * MLIM - 2 {
            return None;
        }
        (cs[i], ms[i]) = (c, Split::of(mi << 3));
    }
    Some(())
}

/// The innovation's update by pivot `j`'s column: `v_i -= m_i z` (`z` with 62 fractional bits)
/// over `v` and `ms` (the rows after the pivot, as many of each). Returns the OR of the updated
/// `|v_i|`. (Slices, indexed: the bounds check keeps the compiler from unrolling the loop.)
#[inline(never)]
fn innovate(v: &mut [i64], ms: &[Split], z62: i64) -> u64 {
    let z = Split::of(z62);
    let mut big = 0u64;
    for i in 0..v.len() {
        let t = v[i] - Split::prod(z, ms[i]);
        big |= t.unsigned_abs();
        v[i] = t;
    }
    big
}

/// The trailing update of pivot `j` over rows `j + 1..n` of the triangle `a`: `a_ik -= c_i m_k`
/// for `j < k <= i < n`. `false` as soon as an updated entry is at or over 2 in magnitude (then
/// S is not positive definite, see [`Sys::eliminate`]; the rest is left undone, as the system
/// is not used any more). Column by column (`m_k` stays in registers, the entries are `N` words
/// apart), in its own function so that the M3's registers hold the loop; the check as an exit
/// of the loop, not an OR collected for after it, frees a register too.
#[inline(never)]
fn update(a: &mut [i64; TRI], cs: &[Split; N], ms: &[Split; N], j: usize, n: usize) -> bool {
    let n = n.min(N);
    for k in j + 1..n {
        let m = ms[k];
        // (-mh': a + c' (-m') is one SMLAL.)
        let nm = m.hb.wrapping_neg();
        // (Indexed, not iterated: the bounds check keeps the compiler from unrolling the loop,
        // which on the M3 spills the registers it needs.)
        let mut at = tri(k) + k;
        for c in &cs[k..n] {
            let t = a[at] + c.hb as i64 * nm as i64 - Split::low(*c, m) as i64;
            // |t| >= 2 is t + 2 outside [0, 4), a bit at or above FB + 2: of the high word, at
            // or above FB + 2 - 32 (2 being 2^(FB + 1 - 32) there and nothing in the low word).
            if ((t >> 32) as u32).wrapping_add(1 << (FB + 1 - 32)) >> (FB + 2 - 32) != 0 {
                return false;
            }
            a[at] = t;
            at += N;
        }
    }
    true
}

/// `a * b` in fixed point (`FB` fractional bits, rounded down; error under 2 units in the last
/// place) for `|a|, |b| < 2^62` and a product under 16 in magnitude: 31-bit halves, four
/// 32x32 -> 64 multiplies (one SMULL or UMULL each on the M3).
#[inline(always)]
fn mul(a: i64, b: i64) -> i64 {
    let (ah, al) = ((a >> 31) as i32, (a as u32 & 0x7FFF_FFFF) as i32);
    let (bh, bl) = ((b >> 31) as i32, (b as u32 & 0x7FFF_FFFF) as i32);
    let hh = ah as i64 * bh as i64;
    let cross = ah as i64 * bl as i64 + al as i64 * bh as i64;
    let ll = (al as u32 as u64 * bl as u32 as u64) >> FB;
    (hh << (62 - FB)) + (cross >> (FB - 31)) + ll as i64
}

/// `c * m` in fixed point (`FB` fractional bits) for `c` with 62 and `m` with 61 fractional bits
/// (`|c|, |m| < 4`), rounded down but for the dropped product of the low halves (error under 3
/// units in the last place): the update's product, three 32x32 -> 64 multiplies. (The loops
/// of [`Sys::eliminate`] compute the same integer as [`Split::prod`].)
#[inline(always)]
fn prod(c: i64, m: i64) -> i64 {
    prod_words((c >> 32) as i32, c as u32, (m >> 32) as i32, m as u32)
}

/// [`prod`] of words: `c = ch 2^32 + cl`, `m = mh 2^32 + ml`.
#[inline(always)]
fn prod_words(ch: i32, cl: u32, mh: i32, ml: u32) -> i64 {
    ch as i64 * mh as i64 + ((ch as i64 * ml as i64) >> 32) + ((mh as i64 * cl as i64) >> 32)
}

/// `1 / d` in fixed point for `d` in [1/4, 1): a 16-bit estimate by the M3's 32-bit divide,
/// then two Newton steps `x (2 - d x)` (about 28, then 56 bits).
fn recip(d: i64) -> i64 {
    let h = (d >> 43) as u32;
    let mut x = ((u32::MAX / h) as i64) << 43;
    for _ in 0..2 {
        x = mul(x, 2 * ONE - mul(d, x));
    }
    x
}

/// `floor(log2 x)` of a positive finite (possibly subnormal) `x`.
fn log2_floor(x: f64) -> i32 {
    let b = x.to_bits();
    let be = ((b >> 52) & 0x7ff) as i32;
    if be != 0 {
        be - 1023
    } else {
        63 - (b & ((1 << 52) - 1)).leading_zeros() as i32 - 1074
    }
}

/// `floor(log2 m)` of `m > 0`.
#[inline(always)]
fn log2_word(m: u64) -> i32 {
    63 - m.leading_zeros() as i32
}

/// The word `w` times `2^sh` (`sh` may be negative) in fixed point, rounded to nearest (ties
/// away from zero): [`to_fixed`] of the same real number, which it rounds the same way.
/// `None` if the result exceeds 1 in magnitude.
#[inline(always)]
fn word_fixed(w: i64, sh: i32) -> Option<i64> {
    let m = w.unsigned_abs();
    let mag = if m == 0 {
        0
    } else if sh >= 0 {
        if 64 - m.leading_zeros() as i32 + sh > FB as i32 + 1 {
            return None;
        }
        if sh >= 32 {
            // Then `m` has at most FB + 1 - 32 bits: a shift of its low word into the high one
            // (on the M3 one instruction, not a 64-bit shift's nine).
            (((m as u32) << (sh - 32)) as u64) << 32
        } else {
            m << sh
        }
    } else if sh < -63 {
        // Below 2^63 2^-64 = 1/2: rounds to 0.
        0
    } else {
        ((m >> (-sh - 1) as u32) + 1) >> 1
    };
    if mag > ONE as u64 {
        return None;
    }
    Some(if w < 0 { -(mag as i64) } else { mag as i64 })
}

/// `x * 2^e` in fixed point, rounded to nearest (ties away from zero). `None` if `x` is not
/// finite or the result exceeds 1 in magnitude.
fn to_fixed(x: f64, e: i32) -> Option<i64> {
    let b = x.to_bits();
    let be = ((b >> 52) & 0x7ff) as i32;
    if be == 0x7ff {
        return None;
    }
    let f = b & ((1 << 52) - 1);
    let (m, ex) = if be == 0 { (f, -1074) } else { (f | (1 << 52), be - 1075) };
    // |x 2^e| = m 2^sh units of 2^-FB.
    let sh = ex + e + FB as i32;
    let mag = if m == 0 {
        0
    } else if sh >= 0 {
        if 64 - m.leading_zeros() as i32 + sh > FB as i32 + 1 {
            return None;
        }
        m << sh
    } else if sh < -63 {
        0
    } else {
        ((m >> (-sh - 1) as u32) + 1) >> 1
    };
    if mag > ONE as u64 {
        return None;
    }
    Some(if b >> 63 != 0 { -(mag as i64) } else { mag as i64 })
}

/// `scale2(w as f64, e)`, built from the bits where the result is a normal number (the usual
/// case): `w as f64` rounds to nearest, ties to even, and the scaling by `2^e` is then exact.
/// (On the M3 the soft-float conversion and product cost ~120 instructions.)
fn scaled_f64(w: i64, e: i32) -> f64 {
    if w > 0 && (-1000..=1000).contains(&e) {
        let m = w as u64;
        let bits = 64 - m.leading_zeros();
        let (mut mant, mut exp) = if bits <= 53 {
            (m << (53 - bits), bits as i32 - 1)
        } else {
            let sh = bits - 53;
            let (q, rem, half) = (m >> sh, m & ((1 << sh) - 1), 1u64 << (sh - 1));
            (q + u64::from(rem > half || (rem == half && q & 1 != 0)), bits as i32 - 1)
        };
        if mant >> 53 != 0 {
            // Rounded up to the next power of two.
            mant >>= 1;
            exp += 1;
        }
        let be = exp + e + 1023;
        if (1..=2046).contains(&be) {
            return f64::from_bits((be as u64) << 52 | (mant & ((1 << 52) - 1)));
        }
    }
    scale2(w as f64, e)
}

/// `x * 2^e` (IEEE: exact unless the result overflows or is subnormal).
fn scale2(mut x: f64, mut e: i32) -> f64 {
    let p = |e: i32| f64::from_bits(((e + 1023) as u64) << 52);
    while e > 1000 {
        x *= p(1000);
        e -= 1000;
    }
    while e < -1000 {
        x *= p(-1000);
        e += 1000;
    }
    x * p(e)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    /// A deterministic generator (xorshift) in [-1, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    /// S = B B^T + diag(r) over `n` rows, with a common component of weight `common` in the
    /// marker rows (the pose's uncertainty, shared by all markers) and row scales `scale`.
    fn spd(rng: &mut Rng, n: usize, common: f64, scale: &[f64]) -> [[f64; 14]; 14] {
        let mut b = [[0.0; 16]; 14];
        for row in b.iter_mut().take(n) {
            for x in row.iter_mut() {
                *x = rng.next();
            }
        }
        let mut s = [[0.0; 14]; 14];
        for i in 0..n {
            for j in 0..n {
                let mut v: f64 = (0..16).map(|k| b[i][k] * b[j][k]).sum();
                if i >= 6 && j >= 6 && i % 2 == j % 2 {
                    v += common;
                }
                if i == j {
                    v += 0.5;
                }
                s[i][j] = v;
            }
        }
        for i in 0..n {
            for j in 0..n {
                s[i][j] *= scale[i] * scale[j];
            }
        }
        s
    }

    /// The reference: `nu_g|rest^T S_g|rest^-1 nu_g|rest` by f64 Gaussian elimination of the
    /// other active rows (well-conditioned test matrices only).
    fn reference(s: &[[f64; 14]; 14], nu: &[f64; 14], active: &[usize], g: &Group) -> f64 {
        // Order: the rest, then the group; eliminate the rest.
        let mut order: [usize; 14] = [0; 14];
        let mut n = 0;
        for &r in active.iter().filter(|r| !g.rows().contains(r)).chain(g.rows().collect::<std::vec::Vec<_>>().iter()) {
            order[n] = r;
            n += 1;
        }
        let mut a = [[0.0f64; 15]; 14];
        for i in 0..n {
            for j in 0..n {
                a[i][j] = s[order[i]][order[j]];
            }
            a[i][14] = nu[order[i]];
        }
        let p = n - g.len;
        for j in 0..p {
            for i in j + 1..n {
                let f = a[i][j] / a[j][j];
                for k in j..15 {
                    a[i][k] -= f * a[j][k];
                }
            }
        }
        // The group's Schur complement block and conditioned innovation: its NIS by Gauss.
        let mut blk = [[0.0f64; 4]; 3];
        for i in 0..g.len {
            for j in 0..g.len {
                blk[i][j] = a[p + i][p + j];
            }
            blk[i][3] = a[p + i][14];
        }
        let mut out = 0.0;
        for j in 0..g.len {
            for i in j + 1..g.len {
                let f = blk[i][j] / blk[j][j];
                for k in j..4 {
                    blk[i][k] -= f * blk[j][k];
                }
            }
            out += blk[j][3] * blk[j][3] / blk[j][j];
        }
        out
    }

    #[test]
    fn loo_nis_is_the_leave_one_out_nis() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        for case in 0..200 {
            let scale: [f64; 14] = core::array::from_fn(|i| [1.0, 3e-3, 7e2, 0.37, 1e-6, 1.9e5][(i + case) % 6]);
            let s = spd(&mut rng, 14, if case % 2 == 0 { 0.0 } else { 50.0 }, &scale);
            let nu: [f64; 14] = core::array::from_fn(|i| rng.next() * scale[i] * if case % 7 == 0 && i == 9 { 1e4 } else { 3.0 });
            let active: u16 = [0x3fff, 0x3f, 0x3fc0, 0x0fff, 0x3cff, 0x3f3f][case % 6];
            let rows: std::vec::Vec<usize> = (0..14).filter(|r| active & (1 << r) != 0).collect();
            let loo = loo_nis(14, active, |r, c| s[r][c], |r| nu[r]).expect("positive definite");
            for (g, grp) in GROUPS.iter().enumerate() {
                let whole = grp.rows().all(|r| active & (1 << r) != 0);
                if !whole {
                    assert_eq!(loo[g], f64::INFINITY, "case {case} group {g}: not wholly active");
                    continue;
                }
                let want = reference(&s, &nu, &rows, grp);
                assert!((loo[g] - want).abs() <= 1e-9 * want.max(1e-3), "case {case} group {g}: {} vs {want}", loo[g]);
            }
            // decide's fast path (one shared factorisation) and the general one agree (to the
            // block-floating innovation's precision: case 0 mod 7 has a large innovation in
            // row 9, which costs the others some of their low bits).
            if active == 0x3fff {
                let d = decide(&Thresholds::OPEN, 14, |r, c| s[r][c], |r| nu[r]);
                let imu = loo_nis(14, 0x3f, |r, c| s[r][c], |r| nu[r]).unwrap();
                for g in 0..2 {
                    assert!((d.nis[g] - imu[g]).abs() <= 1e-10 * imu[g].max(1e-3), "case {case} group {g}: {} vs {}", d.nis[g], imu[g]);
                }
                for g in 2..6 {
                    assert!((d.nis[g] - loo[g]).abs() <= 1e-10 * loo[g].max(1e-3), "case {case} group {g}: {} vs {}", d.nis[g], loo[g]);
                }
            }
        }
    }

    /// `decide_words` on words of random formats (up to 53 bits) is `decide` on their values,
    /// bit for bit: accepted and rejected groups, every NIS, the fallbacks of matrices that are
    /// not positive definite.
    #[test]
    fn decide_words_is_decide_on_the_values() {
        let mut rng = Rng(0x243f_6a88_85a3_08d3);
        let mut u = Rng(0x1319_8a2e_0370_7344);
        let mut bits = move || {
            u.next();
            u.0
        };
        let (mut rejected, mut fallbacks, mut cases) = (0, 0, 0);
        for case in 0..400 {
            let rows = if case % 5 == 0 { 6 } else { 14 };
            let scale: [f64; 14] = core::array::from_fn(|i| [1.0, 3e-3, 7e2, 0.37, 1e-6, 1.9e5][(i + case) % 6]);
            let mut s = spd(&mut rng, rows, if case % 2 == 0 { 0.0 } else { 50.0 }, &scale);
            // Some matrices that are not positive definite: a zero or negative pivot, an
            // indefinite minor.
            match case % 11 {
                3 => s[4][4] = 0.0,
                5 => s[9][9] = -s[9][9],
                7 => s[12][11] = 3.0 * (s[12][12] * s[11][11]).sqrt(),
                _ => {}
            }
            let nu: [f64; 14] = core::array::from_fn(|i| match (case % 9, i) {
                (2, _) => 0.0,
                (4, 1) => 0.0,
                (6, 10) => 4e3 * scale[i],
                (8, 2) => 1e3 * scale[i],
                _ => rng.next() * scale[i] * 3.0,
            });
            // Words: 20 to 53 bits, the fraction bits chosen so that the largest magnitude
            // fills the word (S) or leaves some headroom (nu), now and then any.
            let word_bits = 20 + (bits() % 34) as i32;
            let frac = |max: f64, spare: i32| -> i32 {
                let f = word_bits - 2 - spare - max.log2().ceil() as i32;
                f.clamp(crate::qformat::MIN_FRAC_BITS, crate::qformat::MAX_FRAC_BITS)
            };
            let s_max = (0..rows).flat_map(|i| (0..=i).map(move |j| (i, j))).fold(1e-300f64, |m, (i, j)| m.max(s[i][j].abs()));
            let nu_max = nu.iter().fold(1e-300f64, |m, v| m.max(v.abs()));
            let (fs, fnu) = (frac(s_max, (bits() % 4) as i32), frac(nu_max, (bits() % 9) as i32));
            let q = |v: f64, f: i32| -> i64 {
                let w = (v * 2f64.powi(f)).round();
                w.clamp(-(2f64.powi(word_bits - 1)), 2f64.powi(word_bits - 1) - 1.0) as i64
            };
            let sw: [[i64; 14]; 14] = core::array::from_fn(|i| core::array::from_fn(|j| q(s[i][j], fs)));
            let nw: [i64; 14] = core::array::from_fn(|i| q(nu[i], fnu));
            let val = |w: i64, f: i32| w as f64 * 2f64.powi(-f);
            let th = [Thresholds::OPEN, DEFAULT_THRESHOLDS, Thresholds { gyro: 5.0, acc: 5.0, marker: 5.0 }][case % 3];
            let want = decide(&th, rows, |r, c| val(sw[r][c], fs), |r| val(nw[r], fnu));
            let got = decide_words(&th, rows, |r, c| sw[r][c], fs, |r| nw[r], fnu);
            assert_eq!(got.rejected, want.rejected, "case {case}");
            assert_eq!(got.evaluated, want.evaluated, "case {case}");
            for g in 0..GROUPS.len() {
                assert_eq!(got.nis[g].to_bits(), want.nis[g].to_bits(), "case {case} group {g}: {} vs {}", got.nis[g], want.nis[g]);
            }
            cases += 1;
            rejected += usize::from(want.rejected != 0);
            fallbacks += usize::from(want.nis.iter().take(want.evaluated.into()).any(|v| v.is_infinite()));
        }
        assert!(cases == 400 && rejected > 50 && fallbacks > 20, "rejections in {rejected}, infinite NIS in {fallbacks} cases");
    }

    /// The words' conversion into the system rounds like the values': every shift, sign and
    /// magnitude.
    #[test]
    fn word_fixed_is_to_fixed_of_the_value() {
        let mut x = Rng(17);
        for _ in 0..200_000 {
            x.next();
            let r = x.0;
            let w = ((r as i64) >> (r % 64)) >> 11; // below 2^53
            let f = (r >> 7) as i32 % 80 - 20;
            let e = (r >> 17) as i32 % 140 - 70;
            let v = w as f64 * 2f64.powi(-f);
            assert_eq!(word_fixed(w, FB as i32 - f + e), to_fixed(v, e), "w {w} f {f} e {e}");
            if w != 0 {
                assert_eq!(log2_word(w.unsigned_abs()) - f, log2_floor(v.abs()), "w {w} f {f}");
            }
        }
    }

    #[test]
    fn not_positive_definite_has_no_nis() {
        let mut rng = Rng(7);
        let s = spd(&mut rng, 14, 0.0, &[1.0; 14]);
        let nu = |_: usize| 0.5;
        assert!(loo_nis(14, 0x3fff, |r, c| s[r][c], nu).is_some());
        // An indefinite 2x2 minor, a zero and a negative diagonal, a NaN entry.
        let edits: [(usize, usize, f64); 4] = [(9, 8, 100.0), (4, 4, 0.0), (11, 11, -1.0), (7, 2, f64::NAN)];
        for (r, c, v) in edits {
            let mut t = s;
            t[r][c] = v;
            assert!(loo_nis(14, 0x3fff, |i, j| t[i][j], nu).is_none(), "edit ({r}, {c}) = {v}");
            // decide falls back to own blocks: the group with the bad block is rejected.
            let d = decide(&Thresholds::OPEN, 14, |i, j| t[i][j], nu);
            let g = GROUPS.iter().position(|g| g.rows().contains(&r) && g.rows().contains(&c));
            if let Some(g) = g {
                assert!(d.is_rejected(g), "edit ({r}, {c}) = {v}: group {g} kept: {d:?}");
            }
        }
        assert!(nis(3, |i, j| [[4.0, 0.0, 0.0], [3.0, 1.0, 0.0], [0.0, 0.0, 1.0]][i][j], |_| 1.0).is_none());
        assert!(nis(3, |i, j| [[4.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]][i][j], |_| 1.0).is_some());
    }

    #[test]
    fn non_finite_innovation_scores_infinity() {
        let mut rng = Rng(11);
        let s = spd(&mut rng, 14, 0.0, &[1.0; 14]);
        let loo = loo_nis(14, 0x3fff, |r, c| s[r][c], |r| if r == 3 { f64::NAN } else { 1.0 }).unwrap();
        assert!(loo.iter().all(|v| *v == f64::INFINITY));
        assert_eq!(nis(2, |i, j| s[i][j], |_| f64::INFINITY), None);
    }

    #[test]
    fn nis_is_invariant_under_row_scaling() {
        let mut rng = Rng(5);
        let s = spd(&mut rng, 14, 20.0, &[1.0; 14]);
        let nu: [f64; 14] = core::array::from_fn(|_| rng.next());
        let base = loo_nis(14, 0x3fff, |r, c| s[r][c], |r| nu[r]).unwrap();
        // Powers of two: the scaling is exact, so is the result.
        let w: [f64; 14] = core::array::from_fn(|i| [0.25, 8.0, 1.0, 2f64.powi(-40), 2f64.powi(30)][i % 5]);
        let scaled = loo_nis(14, 0x3fff, |r, c| w[r] * s[r][c] * w[c], |r| w[r] * nu[r]).unwrap();
        assert_eq!(base, scaled);
        // Any other scaling changes the words' rounding only.
        let w: [f64; 14] = core::array::from_fn(|i| 1.0 + 0.37 * i as f64);
        let scaled = loo_nis(14, 0x3fff, |r, c| w[r] * s[r][c] * w[c], |r| w[r] * nu[r]).unwrap();
        for g in 0..6 {
            assert!((base[g] - scaled[g]).abs() <= 1e-12 * base[g].max(1e-6), "group {g}: {} vs {}", base[g], scaled[g]);
        }
    }

    #[test]
    fn fixed_point_products_and_reciprocal() {
        let mut x = Rng(3);
        let mut bits = || {
            x.next();
            x.0
        };
        for _ in 0..100_000 {
            // mul: |a|, |b| < 2^62, product under 16.
            let (a, b) = ((bits() as i64) >> 3, (bits() as i64) >> 4);
            let exact = ((a as i128 * b as i128) >> FB) as i64;
            assert!((mul(a, b) - exact).abs() <= 2, "mul({a}, {b})");
            let (c, m) = ((bits() as i64) >> 1, (bits() as i64) >> 2);
            let exact = ((c as i128 * m as i128) >> 64) as i64;
            assert!((prod(c, m) - exact).abs() <= 3, "prod({c}, {m})");
            // Split::prod is prod for the words of eliminate: c with 62 fractional bits and
            // |c| < 1.25 (the column, z), m with 61 and |m| < 3 (its m) or 60 and 0 < r <= 4.
            let c = c >> 1;
            let lim = 5i64 << 60;
            let c = [c % lim, lim - 1, -(lim - 1), (bits() as i64) % lim][(bits() % 4) as usize];
            let m = [m % (3i64 << 61), (3i64 << 61) - 1, -(3i64 << 61) + 1, (m.unsigned_abs() % (1 << 62)) as i64 + 1][(bits() % 4) as usize];
            assert_eq!(Split::prod(Split::of(c), Split::of(m)), prod(c, m), "Split::prod({c}, {m})");
            let d = (1i64 << 57) + (bits() % (3u64 << 57)) as i64;
            let exact = ((1i128 << (2 * FB)) / d as i128) as i64;
            // Relative error under 2^-55 (two Newton steps from 14 bits: 2^-56, and rounding).
            assert!((recip(d) - exact).abs() <= exact >> 55, "recip({d}): {} vs {exact}", recip(d));
        }
    }

    /// Steps 100 and 200 of the vendored trace as the cosimulation's gate reads them (W = 26: S's packed lower
    /// triangle with 7 fraction bits, nu with 9), recorded from `replay --engine fixed --host m3 --word-bits 26`.
    const TRACE_S: [[i32; 105]; 2] = [
        [
            2323576, -51538, 2492991, -80026, 81093, 2295898, 14584, -968219, -122317, 3520894, 596103, -16403, -56574, 7446, 1340784, 433234,
            312478, -6858, -412906, 331154, 2837467, -18369, 902529, -231217, -2511116, -16819, 345012, 7532425, 975696, -29511, 276669, -13588,
            1590720, 560307, -103026, 7209108, 35488, 959481, -349620, -2622293, 41898, 263810, 7629861, -208272, 7963749, 1023577, 11527, 390309,
            -92511, 1627528, 462261, -91984, 7162911, -56440, 7363290, -24952, 908512, -463527, -2507313, -22971, 349392, 7594341, -195710, 7786364,
            -290637, 7857418, 1108132, 37762, 269604, -100387, 1751921, 385236, -66783, 7133969, 203786, 7475223, -172680, 7827605, -90086, 770328,
            -351512, -2133212, -93024, 422850, 7319038, -73076, 7222153, -362384, 7491080, -524907, 7497813, 905300, 2182, 165891, -20059, 1373401,
            384993, -75787, 6774031, 54066, 6875178, -74475, 7069635, -233049, 6635280,
        ],
        [
            2320178, -51919, 2495601, -79757, 82407, 2295695, 11259, -969385, -96986, 3527419, 590174, -19313, -63682, 10239, 1336067, 348211,
            333422, -25268, -362292, 234448, 2778914, -13516, 893849, -191901, -2495176, -15647, 317809, 7490128, 972735, -35827, 293646, 6766,
            1587815, 436689, -85452, 7227125, 33724, 951372, -310944, -2616880, 25977, 228354, 7568035, -222741, 7884978, 1010637, 9115, 406856,
            -79004, 1602590, 330471, -49114, 7162031, -44843, 7342067, -18512, 895241, -424248, -2490325, -20539, 323398, 7504141, -195563, 7678417,
            -262759, 7718683, 1086199, 36829, 285805, -101318, 1705646, 242358, -39537, 7097649, 200099, 7416594, -158154, 7729036, -74808, 755727,
            -309835, -2103071, -67310, 410650, 7248338, -31955, 7129934, -294277, 7369126, -471283, 7397875, 893646, -786, 183088, -17386, 1348886,
            274553, -72357, 6754337, 31424, 6841786, -86767, 7004733, -213223, 6588953,
        ],
    ];
    const TRACE_NU: [[i32; 14]; 2] = [
        [242045, 154017, 145951, -222384, 88728, 390863, -740923, -1186384, -722987, -1141038, -761254, -1111926, -802877, -1173786],
        [86067, 222120, -181950, -144353, -122, 176119, -976643, -643788, -952448, -629777, -957304, -608053, -998797, -608553],
    ];

    /// A case of [`decide_words_keeps_its_recorded_results`]: S's words (full, `s[r][c]` for
    /// `c <= r`) and format, nu's, the thresholds.
    struct Golden {
        rows: usize,
        s: [[i64; 14]; 14],
        fs: i32,
        nu: [i64; 14],
        fnu: i32,
        th: Thresholds,
    }

    /// The named cases: the two trace steps, each with a marker 400 px off (in nu's words) and
    /// a gyro spike; an ill-conditioned S (the markers' common component 1e6 times their own
    /// noise) in 53-bit words; one that is not positive definite (the fallbacks); a 6-row
    /// update; an innovation of NIS ~1e9 next to small ones.
    fn golden_named() -> std::vec::Vec<Golden> {
        let mut out = std::vec::Vec::new();
        for t in 0..2 {
            let word = |r: usize, c: usize| if c <= r { i64::from(TRACE_S[t][r * (r + 1) / 2 + c]) } else { 0 };
            let s: [[i64; 14]; 14] = core::array::from_fn(|r| core::array::from_fn(|c| word(r, c)));
            let nu: [i64; 14] = core::array::from_fn(|r| i64::from(TRACE_NU[t][r]));
            out.push(Golden { rows: 14, s, fs: 7, nu, fnu: 9, th: DEFAULT_THRESHOLDS });
            let mut off = nu;
            off[8] += 400 << 9;
            out.push(Golden { rows: 14, s, fs: 7, nu: off, fnu: 9, th: DEFAULT_THRESHOLDS });
            let mut spike = nu;
            spike[1] += 100_000 << 9;
            out.push(Golden { rows: 14, s, fs: 7, nu: spike, fnu: 9, th: DEFAULT_THRESHOLDS });
            out.push(Golden { rows: 6, s, fs: 7, nu, fnu: 9, th: Thresholds::OPEN });
        }
        let words = |s: &[[f64; 14]; 14], nu: &[f64; 14], bits: i32| {
            let max = s.iter().flatten().chain(nu.iter()).fold(1e-300f64, |m, v| m.max(v.abs()));
            let f = bits - 2 - max.log2().ceil() as i32;
            let q = |v: f64| (v * 2f64.powi(f)).round() as i64;
            (s.map(|row| row.map(q)), f, nu.map(q), f)
        };
        let mut rng = Rng(0x5be0_cd19_137e_2179);
        let scale: [f64; 14] = core::array::from_fn(|i| [1.0, 3e-3, 7e2, 0.37, 1e-6, 1.9e5][i % 6]);
        for (common, bits) in [(1e6, 53), (1e6, 30), (50.0, 53)] {
            let s = spd(&mut rng, 14, common, &[1.0; 14]);
            let nu: [f64; 14] = core::array::from_fn(|_| rng.next() * 3.0);
            let (sw, fs, nw, fnu) = words(&s, &nu, bits);
            out.push(Golden { rows: 14, s: sw, fs, nu: nw, fnu, th: DEFAULT_THRESHOLDS });
        }
        let mut s = spd(&mut rng, 14, 50.0, &scale);
        s[12][11] = 3.0 * (s[12][12] * s[11][11]).sqrt();
        let nu: [f64; 14] = core::array::from_fn(|i| rng.next() * scale[i]);
        let (sw, fs, nw, fnu) = words(&s, &nu, 40);
        out.push(Golden { rows: 14, s: sw, fs, nu: nw, fnu, th: DEFAULT_THRESHOLDS });
        let s = spd(&mut rng, 14, 0.0, &[1.0; 14]);
        let nu: [f64; 14] = core::array::from_fn(|i| rng.next() * if i == 4 { 3e4 } else { 1.0 });
        let (sw, fs, nw, fnu) = words(&s, &nu, 53);
        out.push(Golden { rows: 14, s: sw, fs, nu: nw, fnu, th: DEFAULT_THRESHOLDS });
        out
    }

    /// The generated cases behind the hash: random formats (20 to 53 bits), scales, common
    /// components, outliers, matrices that are not positive definite, 6 and 14 rows, three sets
    /// of thresholds.
    fn golden_generated(cases: usize) -> impl Iterator<Item = Golden> {
        let mut rng = Rng(0x6a09_e667_f3bc_c908);
        (0..cases).map(move |case| {
            let rows = if case % 5 == 0 { 6 } else { 14 };
            let sc: [f64; 14] = core::array::from_fn(|_| 2f64.powf(rng.next() * 4.0));
            let mut s = spd(&mut rng, rows, [0.0, 50.0, 1e3, 1e5][case % 4], &sc);
            match case % 13 {
                3 => s[4][4] = 0.0,
                5 => s[9][9] = -s[9][9],
                7 => s[12][11] = 3.0 * (s[12][12] * s[11][11]).sqrt(),
                _ => {}
            }
            let nu: [f64; 14] = core::array::from_fn(|i| rng.next() * sc[i] * if (case / 3) % 7 == i % 7 { 1e3 } else { 3.0 });
            let bits = 20 + (case * 7 % 34) as i32;
            let sf = |m: &[f64]| bits - 2 - m.iter().fold(1e-300f64, |a, v| a.max(v.abs())).log2().ceil() as i32;
            let fs = sf(s.as_flattened()).clamp(crate::qformat::MIN_FRAC_BITS, crate::qformat::MAX_FRAC_BITS);
            let fnu = (sf(&nu) - (case % 5) as i32).clamp(crate::qformat::MIN_FRAC_BITS, crate::qformat::MAX_FRAC_BITS);
            let lim = 2f64.powi(bits - 1);
            let q = |v: f64, f: i32| (v * 2f64.powi(f)).round().clamp(-lim, lim - 1.0) as i64;
            let th = [Thresholds::OPEN, DEFAULT_THRESHOLDS, Thresholds { gyro: 5.0, acc: 5.0, marker: 5.0 }][case % 3];
            Golden { rows, s: s.map(|row| row.map(|v| q(v, fs))), fs, nu: nu.map(|v| q(v, fnu)), fnu, th }
        })
    }

    fn golden_decide(g: &Golden) -> Decision {
        decide_words(&g.th, g.rows, |r, c| g.s[r][c], g.fs, |r| g.nu[r], g.fnu)
    }

    /// `decide_words`'s decisions and NIS, bit for bit, as the implementation before the M3
    /// speed-up (commit 022bf62) computed them: the named cases one by one, 20,000 generated
    /// ones by a hash of every result. Any re-implementation must keep them exactly (every
    /// engine runs this code, and the tests compare the engines byte for byte).
    #[test]
    fn decide_words_keeps_its_recorded_results() {
        // (rejected, each NIS's bits)
        const NAMED: [(u8, [u64; 6]); 13] = [
            (0x00, [0x4028df714bd3c631, 0x403557822587a8d8, 0x407326e14a6f4540, 0x40690c5137aca3be, 0x4061cbb4ff1eaa43, 0x405cefda1cf74ca7]), // 0
            (0x08, [0x4028df714bd3c631, 0x403557822587a8d8, 0x40669387559e1dfb, 0x40f1560276868718, 0x4065ec7e04be36ab, 0x4065e3fba4129a90]), // 1
            (0x01, [0x4121bc53ba9a6154, 0x403ef0d58d4e9fdd, 0x4072ae0e790a616f, 0x4069022ca2b85911, 0x406296debde0b5f4, 0x405ae55a0fe0dd32]), // 2
            (0x00, [0x4028df714bd3c630, 0x403557822587a8d8, 0x0000000000000000, 0x0000000000000000, 0x0000000000000000, 0x0000000000000000]), // 3
            (0x00, [0x402e46759136b728, 0x400f8ea8acbf0810, 0x406436c129c8ffed, 0x40586bf512b69895, 0x403cef71ac5fc7c2, 0x4045f5da6bf8adbf]), // 4
            (0x08, [0x402e46759136b728, 0x400f8ea8acbf0810, 0x4050c7eebcfbc986, 0x40f21331dc2bc569, 0x4050a9139c7eada4, 0x40509cfaeca598d2]), // 5
            (0x01, [0x4121d66570a81453, 0x401e57ea39aec465, 0x40635564bef855b1, 0x405827f87d83c924, 0x403e0e14a00b6783, 0x4044406d3939cacc]), // 6
            (0x00, [0x402e46759136b728, 0x400f8ea8acbf0810, 0x0000000000000000, 0x0000000000000000, 0x0000000000000000, 0x0000000000000000]), // 7
            (0x00, [0x3fa9fd9994ff3ebd, 0x3ff2d490894ba93c, 0x400807352d314bd9, 0x40061c2de42b86fa, 0x3ffa195b57d8b103, 0x3ffe130dbebdbf8d]), // 8
            (0x00, [0x40072bc2274c6184, 0x3ff562c952e8253a, 0x3fd28d5daf3bbe6a, 0x3f90f916e36dd64f, 0x3fdeb44b4f246459, 0x4000178c63399ce1]), // 9
            (0x00, [0x4009932f5f4f5d1c, 0x3ffc4b4639dd038a, 0x4006ca6ea168e1e3, 0x4025e2be048dfea9, 0x4016e0983a4034a5, 0x4026a34351634c2b]), // 10
            (0x37, [0x7ff0000000000000, 0x7ff0000000000000, 0x7ff0000000000000, 0x3f91a16103e703bb, 0x7ff0000000000000, 0x7ff0000000000000]), // 11
            (0x02, [0x3fdf6e648fa6c818, 0x4181b32a24e79090, 0x3fba3036675bc620, 0x3fd1a9bd6777d384, 0x3fb47448bace73ae, 0x3fcc661f35d8be2a]), // 12
        ];
        let named = golden_named();
        assert_eq!(named.len(), NAMED.len());
        for (i, (g, (rejected, nis))) in named.iter().zip(NAMED).enumerate() {
            let d = golden_decide(g);
            assert_eq!(d.rejected, rejected, "case {i}: {d:?}");
            assert_eq!(d.nis.map(f64::to_bits), nis, "case {i}: {d:?}");
        }
        let (mut h, mut rejected, mut infinite) = (0xcbf2_9ce4_8422_2325u64, 0, 0);
        for g in golden_generated(20_000) {
            let d = golden_decide(&g);
            for x in d.nis.iter().map(|v| v.to_bits()).chain([u64::from(d.rejected) | u64::from(d.evaluated) << 8]) {
                h = (h ^ x).wrapping_mul(0x0000_0100_0000_01b3);
            }
            rejected += usize::from(d.rejected != 0);
            infinite += usize::from(d.nis.iter().any(|v| v.is_infinite()));
        }
        assert_eq!((rejected, infinite), (14549, 5048), "the generated cases changed");
        assert_eq!(h, 0xfaddd0120c38bf07, "a decision or a NIS changed");
    }

    /// `passes` is the ratio rule it replaces, `v / t <= 1.0` for `t > 0` (else nothing passes),
    /// on special values, neighbours of each other and random bits.
    #[test]
    fn passes_is_the_ratio_rule() {
        let rule = |v: f64, t: f64| (if t > 0.0 { v / t } else { f64::INFINITY }) <= 1.0;
        let mut x = Rng(23);
        let mut vals: std::vec::Vec<f64> = std::vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
            f64::MIN_POSITIVE,
            5e-324,
            -5e-324,
            f64::MAX,
            f64::MIN,
            2110.0,
            3090.0,
            4200.0,
            1.0 + f64::EPSILON,
            1.0 - f64::EPSILON / 2.0,
            2.0,
            0.5
        ];
        for _ in 0..300 {
            x.next();
            vals.push(f64::from_bits(x.0));
            vals.push(x.next() * 1e4);
        }
        let n = vals.len();
        for i in 0..n {
            let v = vals[i];
            vals.push(f64::from_bits(v.to_bits().wrapping_add(1)));
            vals.push(f64::from_bits(v.to_bits().wrapping_sub(1)));
        }
        for &v in &vals {
            for &t in &vals {
                assert_eq!(passes(v, t), rule(v, t), "v {v:e} ({:#x}) t {t:e} ({:#x})", v.to_bits(), t.to_bits());
            }
        }
    }

    /// `scaled_f64` is `scale2` of the word's value: random words of every length, exponents
    /// into and past the subnormal and overflow ranges, the ties of the rounding.
    #[test]
    fn scaled_f64_is_scale2_of_the_value() {
        let mut x = Rng(29);
        for k in 0..300_000 {
            x.next();
            let r = x.0;
            let w = match k % 4 {
                0 => (r >> (r % 64)) as i64,
                1 => ((r >> 11) | 1) as i64 >> (r % 40),
                // Ties and their neighbours: a 53-bit mantissa, a half, shifted up.
                2 => ((((r >> 11) | (1 << 52)) << 1 | 1) << (r % 9)) as i64 + (r % 3) as i64 - 1,
                _ => -((r >> 2) as i64),
            };
            let e = (x.next() * 1300.0) as i32 - [0, 600, 900][k % 3] * if k % 2 == 0 { 1 } else { -1 };
            assert_eq!(scaled_f64(w, e).to_bits(), scale2(w as f64, e).to_bits(), "w {w} e {e}");
        }
    }

    #[test]
    fn a_marker_off_is_rejected_given_the_others() {
        // Four markers sharing a large common component (the pose), each with a small own
        // noise: a marker 30 sigma off its own noise but within the common spread.
        let mut s = [[0.0f64; 14]; 14];
        for i in 0..14 {
            s[i][i] = 1.0;
        }
        for i in 6..14 {
            for j in 6..14 {
                if (i % 2) == (j % 2) {
                    s[i][j] += 1e4;
                }
            }
        }
        let nu = |r: usize| {
            if r < 6 {
                0.5
            } else if r == 10 {
                30.0 + 50.0
            } else {
                50.0
            }
        };
        let th = Thresholds { gyro: 100.0, acc: 100.0, marker: 100.0 };
        let d = decide(&th, 14, |r, c| s[r][c], nu);
        assert_eq!(d.rejected, 1 << 4, "{d:?}");
        // Against its own block the marker is unremarkable.
        let own = nis(2, |i, j| s[10 + i][10 + j], |i| nu(10 + i)).unwrap();
        assert!(own < 1.0, "own block NIS {own}");
        assert!(d.nis[4] > 300.0, "{d:?}");
    }
}
