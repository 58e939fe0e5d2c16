//! Compact microcode (GitHub issue #14, part 2): the op and term streams of every command
//! described as **op loops** with **address generators** instead of one header per op and one
//! term word per lane command ([`CompactImage`]). The model of what a generator in front of the
//! prefetch queues would emit: [`CompactImage::expand`] gives back, at every lane count, the very
//! ops [`UcodeImage::decode`] reads from today's ROMs (so the same term words, the same issue
//! schedule and the same cycle counts), and [`CompactImage::size`] what the loop ROM costs.
//!
//! # The encoding
//!
//! A [`Loop`] stands for `reps` consecutive ops of one kind with the same header fields but
//! `dst`, the same number of terms (`terms`) and operands that advance by rules:
//!
//! - `dst` and a `Load`'s addend: [`Lin1`], `d0 + r ds + dd C(r, 2)` for rep r (the second
//!   difference walks a packed triangle's column: `S[i][j]`, `L[i][k]` by row i);
//! - the `n` field (a sqrt's pivot, a recip's or a scale's slot): `n0 + r rn`;
//! - the term pairs `(a(r, t), b(r, t))`, t < `terms`, each operand by an [`AddrGen`]:
//!   - [`AddrGen::Lin`]: `base + r rs + rr C(r, 2) + t ts + tt C(t, 2)` (dense rows and columns,
//!     a packed triangle's rows and columns, TMP, a scale's inverse);
//!   - [`AddrGen::Sym`]: P's packed triangle read as the full symmetric matrix,
//!     `P[x][c]` with `x = x0 + r rx` and the column `c(r, t)` a [`Col`] (the base-address
//!     generator of `P`: `tri(max) + min`, a 25-entry `tri` table);
//!   - [`AddrGen::Idx`]: `base + r rs + stride c(r, t)` with `stride` one of `N_MEAS`,
//!     `N_STATE` (M's and T's rows at the columns of a sparsity pattern);
//! - a [`Col`] is linear (`y0 + r ry + t ty`: A's rows are arithmetic progressions) or read
//!   from the **index table** ([`CompactImage::table`]: H's structure, row after row, 5-bit
//!   column indices) at `tp + r rtp + t`.
//!
//! A sqrt or a recip is a loop of one term `(x, 0)`, a scale one of `(num, inv)`; a dot's first
//! command and its lane commands follow from `first` and `terms` at L lanes exactly as the
//! encoder makes them (`ceil(terms / L)` term words of L pairs), so one compact image serves
//! every L. The compiler ([`CompactImage::new`]) is greedy: from each op the longest run of
//! ops one loop can describe, trying the generators in the order Lin, Sym, Idx. Commands share
//! loops as today's ROMs share words: the published update jumps from the symmetric one's
//! loops to its own tail.
//!
//! The loop word ([`LOOP_BITS`]) has fixed fields; their widths ([`LOOP_FIELDS`]) are the
//! widest value any loop of the shipped programs needs, checked by the encoder.

use qekf_core::program::{Buf, H_STRUCTURE, N_MEAS, N_STATE};

use super::encode::UcodeImage;
use super::format::{fold_bit, folds, Command, First, RomOp, FOLD_FIELD, KIND_DOT, KIND_RECIP, KIND_SCALE, KIND_SQRT, N_COMMANDS, TMP_FIELD};
use super::size::dp16kd_blocks;
use crate::hw::HwError;
use crate::qmodel::microcode::MemMap;

/// `r (r - 1) / 2`.
fn c2(r: i64) -> i64 {
    r * (r - 1) / 2
}

/// `tri(i) = i (i + 1) / 2`, the first word of row i of a packed triangle.
fn tri(i: i64) -> i64 {
    i * (i + 1) / 2
}

/// A value over the reps of a loop: `d0 + r ds + dd C(r, 2)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Lin1 {
    pub d0: i32,
    pub ds: i32,
    pub dd: i32,
}

impl Lin1 {
    pub fn at(&self, r: i64) -> i64 {
        self.d0 as i64 + r * self.ds as i64 + c2(r) * self.dd as i64
    }

    fn fit(v: &[i64]) -> Option<Lin1> {
        let d0 = v[0];
        let ds = if v.len() > 1 { v[1] - v[0] } else { 0 };
        let dd = if v.len() > 2 { v[2] - 2 * v[1] + v[0] } else { 0 };
        let l = Lin1 { d0: d0 as i32, ds: ds as i32, dd: dd as i32 };
        v.iter().enumerate().all(|(r, &x)| l.at(r as i64) == x).then_some(l)
    }
}

/// A column index over a loop's reps and terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Col {
    /// `y0 + r ry + t ty`.
    Lin { y0: i32, ry: i32, ty: i32 },
    /// `table[tp + r rtp + t]`.
    Tab { tp: i32, rtp: i32 },
}

impl Col {
    fn at(&self, table: &[u32], r: i64, t: i64) -> Option<i64> {
        match *self {
            Col::Lin { y0, ry, ty } => Some(y0 as i64 + r * ry as i64 + t * ty as i64),
            Col::Tab { tp, rtp } => table.get(usize::try_from(tp as i64 + r * rtp as i64 + t).ok()?).map(|&c| c as i64),
        }
    }

    /// The rule for the columns `c[r][t]` (every row of the same length).
    fn fit(c: &[Vec<i64>], table: &[u32]) -> Option<Col> {
        let n = c[0].len();
        let y0 = c[0][0];
        let ty = if n > 1 { c[0][1] - y0 } else { 0 };
        let ry = if c.len() > 1 { c[1][0] - y0 } else { 0 };
        let lin = Col::Lin { y0: y0 as i32, ry: ry as i32, ty: ty as i32 };
        if all_at(c, |r, t| lin.at(table, r, t)) {
            return Some(lin);
        }
        if table.is_empty() {
            return None;
        }
        let starts = |row: &[i64]| -> Vec<i64> {
            (0..=table.len().saturating_sub(n))
                .filter(|&p| row.iter().enumerate().all(|(t, &x)| table[p + t] as i64 == x))
                .map(|p| p as i64)
                .collect()
        };
        let s0 = starts(&c[0]);
        let s1 = if c.len() > 1 { starts(&c[1]) } else { vec![] };
        for &tp in &s0 {
            let rtps: Vec<i64> = if c.len() > 1 { s1.iter().map(|&p| p - tp).collect() } else { vec![0] };
            for rtp in rtps {
                let tab = Col::Tab { tp: tp as i32, rtp: rtp as i32 };
                if all_at(c, |r, t| tab.at(table, r, t)) {
                    return Some(tab);
                }
            }
        }
        None
    }
}

/// `f(r, t) == m[r][t]` everywhere.
fn all_at(m: &[Vec<i64>], f: impl Fn(i64, i64) -> Option<i64>) -> bool {
    m.iter().enumerate().all(|(r, row)| row.iter().enumerate().all(|(t, &x)| f(r as i64, t as i64) == Some(x)))
}

/// The addresses of one operand over a loop: entry `(r, t)` for rep r and term t.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AddrGen {
    /// `base + r rs + rr C(r, 2) + t ts + tt C(t, 2)`.
    Lin { base: i32, rs: i32, rr: i32, ts: i32, tt: i32 },
    /// `P[x][c]` of P's packed triangle read symmetric (`tri(max) + min`), `x = x0 + r rx`.
    Sym { x0: i32, rx: i32, col: Col },
    /// `base + r rs + stride c(r, t)`.
    Idx { base: i32, rs: i32, stride: i32, col: Col },
}

/// What the generators need besides their fields: P's base word and the index table.
struct GenCtx<'a> {
    p_base: i64,
    table: &'a [u32],
    /// The generators the compiler may use: bit 0 Sym, bit 1 Idx, bit 2 a tabled Col
    /// (every one in the shipped encoding; fewer for measuring simpler encodings).
    modes: u8,
    /// [`CompactImage::fold_shapes`].
    fold_shapes: u64,
}

/// Every generator ([`GenCtx::modes`]).
const ALL_MODES: u8 = 7;

impl AddrGen {
    fn at(&self, cx: &GenCtx, r: i64, t: i64) -> Option<i64> {
        match *self {
            AddrGen::Lin { base, rs, rr, ts, tt } => Some(base as i64 + r * rs as i64 + c2(r) * rr as i64 + t * ts as i64 + c2(t) * tt as i64),
            AddrGen::Sym { x0, rx, col } => {
                let x = x0 as i64 + r * rx as i64;
                let c = col.at(cx.table, r, t)?;
                let (i, j) = if x >= c { (x, c) } else { (c, x) };
                Some(cx.p_base + tri(i) + j)
            }
            AddrGen::Idx { base, rs, stride, col } => Some(base as i64 + r * rs as i64 + stride as i64 * col.at(cx.table, r, t)?),
        }
    }

    /// A rule for the addresses `m[r][t]` (every row of the same, non-zero length).
    fn fit(m: &[Vec<i64>], cx: &GenCtx) -> Option<AddrGen> {
        let n = m[0].len();
        let base = m[0][0];
        let ts = if n > 1 { m[0][1] - base } else { 0 };
        let tt = if n > 2 { m[0][2] - 2 * m[0][1] + base } else { 0 };
        let rs = if m.len() > 1 { m[1][0] - base } else { 0 };
        let rr = if m.len() > 2 { m[2][0] - 2 * m[1][0] + base } else { 0 };
        let lin = AddrGen::Lin { base: base as i32, rs: rs as i32, rr: rr as i32, ts: ts as i32, tt: tt as i32 };
        if lin.fits() && all_at(m, |r, t| lin.at(cx, r, t)) {
            return Some(lin);
        }
        let sym = || (cx.modes & 1 != 0).then(|| Self::fit_sym(m, cx)).flatten().filter(AddrGen::fits);
        let idx = || (cx.modes & 2 != 0).then(|| Self::fit_idx(m, cx)).flatten().filter(AddrGen::fits);
        sym().or_else(idx)
    }

    fn fit_sym(m: &[Vec<i64>], cx: &GenCtx) -> Option<AddrGen> {
        let p_words = tri(N_STATE as i64);
        // Every word in P: its (i, j), j <= i.
        let ij = |a: i64| -> Option<(i64, i64)> {
            let o = a - cx.p_base;
            if !(0..p_words).contains(&o) {
                return None;
            }
            let i = (0..N_STATE as i64).rev().find(|&i| tri(i) <= o)?;
            Some((i, o - tri(i)))
        };
        let pairs: Vec<Vec<(i64, i64)>> = m.iter().map(|row| row.iter().map(|&a| ij(a)).collect::<Option<_>>()).collect::<Option<_>>()?;
        // The indices every term of a rep shares: x is one of them.
        let cands = |row: &[(i64, i64)]| -> Vec<i64> {
            let (i, j) = row[0];
            let mut v = vec![i];
            if j != i {
                v.push(j);
            }
            v.retain(|&x| row.iter().all(|&(a, b)| a == x || b == x));
            v
        };
        let c0 = cands(&pairs[0]);
        let c1 = if m.len() > 1 { cands(&pairs[1]) } else { vec![] };
        for &x0 in &c0 {
            let rxs: Vec<i64> = if m.len() > 1 { c1.iter().map(|&x| x - x0).collect() } else { vec![0] };
            for rx in rxs {
                let cols: Option<Vec<Vec<i64>>> = pairs
                    .iter()
                    .enumerate()
                    .map(|(r, row)| {
                        let x = x0 + r as i64 * rx;
                        row.iter()
                            .map(|&(a, b)| {
                                if a == x {
                                    Some(b)
                                } else if b == x {
                                    Some(a)
                                } else {
                                    None
                                }
                            })
                            .collect()
                    })
                    .collect();
                let Some(cols) = cols else { continue };
                let table = if cx.modes & 4 != 0 { cx.table } else { &[] };
                if let Some(col) = Col::fit(&cols, table) {
                    return Some(AddrGen::Sym { x0: x0 as i32, rx: rx as i32, col });
                }
            }
        }
        None
    }

    fn fit_idx(m: &[Vec<i64>], cx: &GenCtx) -> Option<AddrGen> {
        let n = m[0].len();
        if n < 2 {
            return None;
        }
        for stride in [N_MEAS as i64, N_STATE as i64] {
            // Row r: m[r][t] = base_r + stride c[r][t], c from the table; try each table start
            // of row 0 as the origin of the column offsets.
            let offs: Option<Vec<Vec<i64>>> =
                m.iter().map(|row| row.iter().map(|&a| ((a - row[0]) % stride == 0).then(|| (a - row[0]) / stride)).collect()).collect();
            let Some(offs) = offs else { continue };
            for p0 in 0..=cx.table.len() - n {
                let c00 = cx.table[p0] as i64;
                if !(0..n).all(|t| cx.table[p0 + t] as i64 - c00 == offs[0][t]) {
                    continue;
                }
                // Rows after the first: any table start with the same offsets.
                let rows: Option<Vec<(i64, i64)>> = offs
                    .iter()
                    .enumerate()
                    .map(|(r, o)| {
                        (0..=cx.table.len() - n)
                            .filter(|&p| (0..n).all(|t| cx.table[p + t] as i64 - cx.table[p] as i64 == o[t]))
                            .map(|p| (p as i64, m[r][0] - stride * cx.table[p] as i64))
                            .find(|&(p, _)| r == 0 && p == p0 as i64 || r > 0)
                    })
                    .collect();
                let Some(rows) = rows else { continue };
                let (tp, base) = rows[0];
                let (rtp, rs) = if rows.len() > 1 { (rows[1].0 - tp, rows[1].1 - base) } else { (0, 0) };
                let g = AddrGen::Idx { base: base as i32, rs: rs as i32, stride: stride as i32, col: Col::Tab { tp: tp as i32, rtp: rtp as i32 } };
                if all_at(m, |r, t| g.at(cx, r, t)) {
                    return Some(g);
                }
            }
        }
        None
    }
}

/// `reps` ops described by rules (the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Loop {
    /// Header fields shared by the reps: the kind, a dot's first command, `Msub`, the shape.
    pub kind: u32,
    pub first: First,
    pub subtract: bool,
    pub shape: u32,
    pub reps: u32,
    /// Term pairs per rep (a dot's terms; 1 for a sqrt, a recip or a scale).
    pub terms: u32,
    /// The `n` field of a sqrt, a recip or a scale: `n0 + r rn`.
    pub n0: u32,
    pub rn: i32,
    pub dst: Lin1,
    /// A `Load`'s addend (a `Load` of dst's: dst, for a folded addend's pair).
    pub addend: Lin1,
    pub a: AddrGen,
    pub b: AddrGen,
    /// The addend may fold (issue #14 part 3): a `Load` or a `Load` of dst whose shape and
    /// `sub` allow it ([`UcodeImage::fold_const`]); at L lanes it folds when `terms % L != 0`
    /// ([`folds`]). A bit of the term loop word; the full loop word's op generator would take
    /// it from its shape and `sub` (a 64-entry table, [`CompactImage::fold_shapes`]).
    pub fold: bool,
}

const ZERO_GEN: AddrGen = AddrGen::Lin { base: 0, rs: 0, rr: 0, ts: 0, tt: 0 };

/// One op as the loop compiler sees it: its fixed fields, and the values that may advance.
struct OpView {
    kind: u32,
    first: First,
    subtract: bool,
    shape: u32,
    n: u32,
    dst: u32,
    addend: u32,
    pairs: Vec<(u32, u32)>,
}

impl OpView {
    fn new(op: &RomOp) -> OpView {
        let v = |kind, shape, n, dst, pairs| OpView { kind, first: First::Mul, subtract: false, shape, n, dst, addend: 0, pairs };
        match op {
            RomOp::Dot { first, subtract, shape, dst, reads, .. } => {
                let load = matches!(first, First::Load | First::LoadDst);
                let mut pairs: Vec<(u32, u32)> = reads[load as usize..].iter().flatten().copied().collect();
                // A folded addend (the last pair, b = FOLD_FIELD): the loop holds the dot as
                // unfolded (a `Load`, or a `Load` of dst when the addend is dst), the same at
                // every L; the expansion folds it at the L where it fits.
                let (first, addend) = match pairs.last() {
                    Some(&(ad, FOLD_FIELD)) => {
                        pairs.pop();
                        (if ad == *dst { First::LoadDst } else { First::Load }, ad)
                    }
                    _ if *first == First::Load => (First::Load, reads[0][0].0),
                    _ if *first == First::LoadDst => (First::LoadDst, *dst),
                    _ => (*first, 0),
                };
                OpView { kind: KIND_DOT, first, subtract: *subtract, shape: *shape, n: 0, dst: *dst, addend, pairs }
            }
            RomOp::Sqrt { pivot, shape, dst, x } => v(KIND_SQRT, *shape, *pivot, *dst, vec![(*x, 0)]),
            RomOp::Recip { slot, dst, x } => v(KIND_RECIP, 0, *slot, *dst, vec![(*x, 0)]),
            RomOp::Scale { slot, shape, dst, num, inv } => v(KIND_SCALE, *shape, *slot, *dst, vec![(*num, *inv)]),
        }
    }

    fn same_fields(&self, o: &OpView) -> bool {
        (self.kind, self.first, self.subtract, self.shape, self.pairs.len()) == (o.kind, o.first, o.subtract, o.shape, o.pairs.len())
    }
}

/// The loop of `ops` (all with the same fields), if one describes them.
fn fit_loop(ops: &[OpView], cx: &GenCtx) -> Option<Loop> {
    let fold = matches!(ops[0].first, First::Load | First::LoadDst) && cx.fold_shapes >> fold_bit(ops[0].shape, ops[0].subtract) & 1 == 1;
    let o = &ops[0];
    let col = |f: &dyn Fn(&OpView) -> u32| ops.iter().map(|x| f(x) as i64).collect::<Vec<_>>();
    let ns = col(&|x| x.n);
    let rn = if ns.len() > 1 { ns[1] - ns[0] } else { 0 };
    if !ns.iter().enumerate().all(|(r, &n)| n == ns[0] + r as i64 * rn) {
        return None;
    }
    let dst = Lin1::fit(&col(&|x| x.dst))?;
    let addend = Lin1::fit(&col(&|x| x.addend))?;
    let (a, b) = if o.pairs.is_empty() {
        (ZERO_GEN, ZERO_GEN)
    } else {
        let m = |f: fn(&(u32, u32)) -> u32| ops.iter().map(|x| x.pairs.iter().map(|p| f(p) as i64).collect()).collect::<Vec<Vec<i64>>>();
        (AddrGen::fit(&m(|p| p.0), cx)?, AddrGen::fit(&m(|p| p.1), cx)?)
    };
    Some(Loop {
        kind: o.kind,
        first: o.first,
        subtract: o.subtract,
        shape: o.shape,
        reps: ops.len() as u32,
        terms: o.pairs.len() as u32,
        n0: o.n,
        rn: rn as i32,
        dst,
        addend,
        a,
        b,
        fold,
    })
    .filter(Loop::fits)
}

/// The longest loops from the start of `ops` on, greedily (at most `max_reps` reps each).
fn compile_loops(ops: &[RomOp], cx: &GenCtx, max_reps: usize) -> Result<Vec<Loop>, HwError> {
    let (loops, explicit) = compile_loops_with_fallback(ops, cx, max_reps);
    match explicit.first() {
        Some(&i) => Err(HwError::Encode(format!("op {i} fits no address generator: {:?}", ops[i]))),
        None => Ok(loops),
    }
}

/// [`compile_loops`], and the ops no generator describes (left out of the loops: for
/// measuring an encoding with explicit term words as its fallback).
fn compile_loops_with_fallback(ops: &[RomOp], cx: &GenCtx, max_reps: usize) -> (Vec<Loop>, Vec<usize>) {
    let views: Vec<OpView> = ops.iter().map(OpView::new).collect();
    let mut loops = Vec::new();
    let mut explicit = Vec::new();
    let mut i = 0;
    while i < views.len() {
        let Some(mut best) = fit_loop(&views[i..i + 1], cx) else {
            explicit.push(i);
            i += 1;
            continue;
        };
        let mut j = i + 1;
        while j < views.len() && j - i < max_reps && views[j].same_fields(&views[i]) {
            match fit_loop(&views[i..=j], cx) {
                Some(l) => best = l,
                None => break,
            }
            j += 1;
        }
        i += best.reps as usize;
        loops.push(best);
    }
    (loops, explicit)
}

/// Where a command lives in the loop ROM: its first loop, its loops, one optional jump (as
/// [`CommandEntry`](super::CommandEntry)'s: after loop `jump_at - 1` comes `jump_to`; 0: none), and its ops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CompactEntry {
    pub start: u32,
    pub count: u32,
    pub jump_at: u32,
    pub jump_to: u32,
    pub ops: u32,
}

/// The compact microcode of a [`UcodeImage`] (the module doc).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CompactImage {
    pub loops: Vec<Loop>,
    /// The index table: H's structure, row after row (column indices).
    pub table: Vec<u32>,
    pub commands: [CompactEntry; N_COMMANDS],
    /// P's first word (the Sym generator's base).
    pub p_base: u32,
    /// The shapes whose addend may fold ([`UcodeImage::fold_shapes`], bit `shape << 1 | sub`).
    pub fold_shapes: u64,
}

/// Reps a loop may have (the reps field).
pub const MAX_REPS: usize = 32;

/// The loop word's fields, LSB first: `(name, bits, signed)`. The header part (kind 2, first 2,
/// sub 1, shape 5), reps (5: 1..=32 as reps - 1), terms (4), n0 (4), rn (2), dst (`d0` 12,
/// `ds` 6, `dd` 2), addend (the same), and per operand a mode (2: 0 Lin, 1 Sym, 2 Idx) and its
/// fields overlaid in 29 bits, LSB first: Lin `base 12, rs 7, rr 2, ts 6, tt 2`; Sym `x0 5,
/// rx 2, col 13`; Idx `base 12, rs 2, stride 1 (0: N_MEAS, 1: N_STATE), col 13`; a col is a
/// flag (0 Lin, 1 Tab) and Lin `y0 5, ry 2, ty 3` or Tab `tp 7, rtp 5`. Signed fields are
/// two's complement.
pub const LOOP_FIELDS: [(&str, usize, bool); 14] = [
    ("kind", 2, false),
    ("first", 2, false),
    ("sub", 1, false),
    ("shape", 5, false),
    ("reps-1", 5, false),
    ("terms", 4, false),
    ("n0", 4, false),
    ("rn", 2, true),
    ("dst", 20, false),
    ("addend", 20, false),
    ("a mode", 2, false),
    ("a fields", GEN_BITS, false),
    ("b mode", 2, false),
    ("b fields", GEN_BITS, false),
];

/// Width of an operand generator's fields in the loop word.
pub const GEN_BITS: usize = 29;

/// Width of a loop word.
pub const LOOP_BITS: usize = {
    let mut s = 0;
    let mut i = 0;
    while i < LOOP_FIELDS.len() {
        s += LOOP_FIELDS[i].1;
        i += 1;
    }
    s
};

/// Width of an index-table entry (a column index < 25).
pub const TABLE_BITS: usize = 5;

/// Does signed `v` fit `bits` bits (two's complement)?
fn fits_s(v: i32, bits: usize) -> bool {
    let h = 1i64 << (bits - 1);
    (-h..h).contains(&(v as i64))
}

fn fits_u(v: i32, bits: usize) -> bool {
    v >= 0 && (v as i64) < 1 << bits
}

impl Col {
    /// Bits of the col sub-fields: a flag and (Lin) y0 5, ry 2, ty 3 or (Tab) tp 7, rtp 5.
    fn fits(&self) -> bool {
        match *self {
            Col::Lin { y0, ry, ty } => fits_u(y0, 5) && fits_s(ry, 2) && fits_s(ty, 3),
            Col::Tab { tp, rtp } => fits_u(tp, 7) && fits_s(rtp, 5),
        }
    }
}

impl AddrGen {
    /// The generator's fields fit the loop word's [`GEN_BITS`] (see [`LOOP_FIELDS`]).
    fn fits(&self) -> bool {
        match *self {
            AddrGen::Lin { base, rs, rr, ts, tt } => fits_u(base, 12) && fits_s(rs, 7) && fits_s(rr, 2) && fits_s(ts, 6) && fits_s(tt, 2),
            AddrGen::Sym { x0, rx, col } => fits_u(x0, 5) && fits_s(rx, 2) && col.fits(),
            AddrGen::Idx { base, rs, stride, col } => {
                fits_u(base, 12) && fits_s(rs, 2) && (stride == N_MEAS as i32 || stride == N_STATE as i32) && col.fits()
            }
        }
    }
}

impl Lin1 {
    /// `d0 12, ds 6, dd 2`.
    fn fits(&self) -> bool {
        fits_u(self.d0, 12) && fits_s(self.ds, 6) && fits_s(self.dd, 2)
    }
}

impl Loop {
    /// The loop's fields fit the loop word ([`LOOP_FIELDS`]).
    pub fn fits(&self) -> bool {
        self.reps >= 1
            && self.reps as usize <= MAX_REPS
            && fits_u(self.terms as i32, 4)
            && fits_u(self.n0 as i32, 4)
            && fits_s(self.rn, 2)
            && self.dst.fits()
            && self.addend.fits()
            && self.a.fits()
            && self.b.fits()
    }
}

/// The size of a compact image ([`CompactImage::size`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CompactSize {
    pub loops: usize,
    /// Index-table entries ([`TABLE_BITS`] each) and shape-table entries (as today's).
    pub table: usize,
    pub shapes: usize,
    /// Ops and term words the loops stand for (as laid out, shared prefixes once).
    pub ops: usize,
    pub bits: usize,
    /// DP16KD blocks of the loop ROM (the tables are logic).
    pub dp16kd: usize,
}

impl std::fmt::Display for CompactSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "with the op headers from the loops too (modelled, not built): {} loops of {LOOP_BITS} bits for {} ops, index table {} x {TABLE_BITS}, {} shapes; {} bits ({:.3} Mbit), at most {} DP16KD (any L)",
            self.loops,
            self.ops,
            self.table,
            self.shapes,
            self.bits,
            self.bits as f64 / 1e6,
            self.dp16kd
        )
    }
}

impl CompactImage {
    /// The loops of every command of `image` (its lane count does not matter: the loops are
    /// the same at every L).
    pub fn new(image: &UcodeImage) -> Result<CompactImage, HwError> {
        let map = MemMap::new();
        let table: Vec<u32> = H_STRUCTURE.iter().flat_map(|r| r.iter().map(|&c| c as u32)).collect();
        let p_base = map.base[Buf::P as usize] as u32;
        let fold_shapes = image.fold_shapes();
        let cx = GenCtx { p_base: p_base as i64, table: &table, modes: ALL_MODES, fold_shapes };
        let mut loops: Vec<Loop> = Vec::new();
        let mut commands = [CompactEntry::default(); N_COMMANDS];
        // Loop lists laid out contiguously so far: (list, start).
        let mut laid: Vec<(Vec<Loop>, u32)> = Vec::new();
        for cmd in Command::ALL {
            let ops = image.decode(cmd)?;
            let list = compile_loops(&ops, &cx, MAX_REPS)?;
            if let Some(l) = list.iter().find(|l| !l.fits()) {
                return Err(HwError::Encode(format!("a loop does not fit the loop word: {l:?}")));
            }
            // The generator enters a loop on a read: each must emit a term word per rep.
            if let Some(l) = list.iter().find(|l| l.kind == KIND_DOT && l.first != First::Load && l.terms == 0) {
                return Err(HwError::Encode(format!("a loop with no term word: {l:?}")));
            }
            let e = &mut commands[cmd.index()];
            e.count = list.len() as u32;
            e.ops = ops.len() as u32;
            let best = laid
                .iter()
                .map(|(l, s)| (list.iter().zip(l).take_while(|(x, y)| x == y).count(), *s))
                .max_by_key(|&(n, _)| n)
                .filter(|&(n, _)| n >= 16 && n < list.len());
            let start = loops.len() as u32;
            match best {
                Some((n, s)) => {
                    e.start = s;
                    e.jump_at = s + n as u32;
                    e.jump_to = start;
                    loops.extend_from_slice(&list[n..]);
                }
                None => {
                    e.start = start;
                    loops.extend_from_slice(&list);
                    laid.push((list, start));
                }
            }
        }
        Ok(CompactImage { loops, table, commands, p_base, fold_shapes })
    }

    /// The loops of `cmd`, in order (the jump followed).
    pub fn command_loops(&self, cmd: Command) -> Vec<Loop> {
        let e = &self.commands[cmd.index()];
        let mut p = e.start;
        let mut out = Vec::with_capacity(e.count as usize);
        for _ in 0..e.count {
            out.push(self.loops[p as usize]);
            p = if e.jump_at != 0 && p + 1 == e.jump_at { e.jump_to } else { p + 1 };
        }
        out
    }

    /// The ops of `cmd` at `lanes` MAC lanes, as the generator emits them: the same as
    /// [`UcodeImage::decode`] of the image at that L.
    pub fn expand(&self, cmd: Command, lanes: u32) -> Result<Vec<RomOp>, HwError> {
        let cx = GenCtx { p_base: self.p_base as i64, table: &self.table, modes: ALL_MODES, fold_shapes: self.fold_shapes };
        let bad = || HwError::Encode("a loop generates an address outside the ROM fields".into());
        let addr = |v: Option<i64>| -> Result<u32, HwError> { v.filter(|&a| (0..=TMP_FIELD as i64).contains(&a)).map(|a| a as u32).ok_or_else(bad) };
        let mut out = Vec::new();
        for l in self.command_loops(cmd) {
            for r in 0..l.reps as i64 {
                let dst = addr(Some(l.dst.at(r)))?;
                let n = (l.n0 as i64 + r * l.rn as i64) as u32;
                let pairs =
                    (0..l.terms as i64).map(|t| Ok((addr(l.a.at(&cx, r, t))?, addr(l.b.at(&cx, r, t))?))).collect::<Result<Vec<_>, HwError>>()?;
                out.push(match l.kind {
                    KIND_DOT => {
                        let mut reads = Vec::new();
                        let fold = folds(l.first, l.fold, l.terms, lanes);
                        match l.first {
                            _ if fold => {}
                            First::Load => reads.push(vec![(addr(Some(l.addend.at(r)))?, 0)]),
                            First::LoadDst => reads.push(vec![(dst, 0)]),
                            _ => {}
                        }
                        reads.extend(pairs.chunks(lanes as usize).map(<[_]>::to_vec));
                        if fold {
                            reads.last_mut().ok_or_else(bad)?.push((addr(Some(l.addend.at(r)))?, FOLD_FIELD));
                        }
                        RomOp::Dot {
                            first: if fold { First::Mul } else { l.first },
                            subtract: l.subtract,
                            commands: (reads.len() + (l.first == First::Clear) as usize) as u32,
                            shape: l.shape,
                            dst,
                            reads,
                        }
                    }
                    KIND_SQRT => RomOp::Sqrt { pivot: n, shape: l.shape, dst, x: pairs[0].0 },
                    KIND_RECIP => RomOp::Recip { slot: n, dst, x: pairs[0].0 },
                    _ => RomOp::Scale { slot: n, shape: l.shape, dst, num: pairs[0].0, inv: pairs[0].1 },
                });
            }
        }
        Ok(out)
    }

    /// The loop ROM's size (`shapes`: the shape table, as today's).
    pub fn size(&self, shapes: usize) -> CompactSize {
        let ops = self.loops.iter().map(|l| l.reps as usize).sum();
        CompactSize {
            loops: self.loops.len(),
            table: self.table.len(),
            shapes,
            ops,
            bits: self.loops.len() * LOOP_BITS + self.table.len() * TABLE_BITS + shapes * super::format::SHAPE_BITS,
            dp16kd: dp16kd_blocks(self.loops.len(), LOOP_BITS),
        }
    }
}

/// Packs fields LSB first into a loop word.
#[derive(Default)]
struct Packer {
    word: u128,
    at: usize,
}

impl Packer {
    fn put(&mut self, v: i64, bits: usize) {
        self.word |= ((v as u128) & ((1u128 << bits) - 1)) << self.at;
        self.at += bits;
    }

    /// Pads to `bits` from `from` (an overlaid field group).
    fn pad_to(&mut self, from: usize, bits: usize) {
        debug_assert!(self.at <= from + bits);
        self.at = from + bits;
    }
}

/// Reads fields LSB first from a loop word.
struct Unpacker {
    word: u128,
    at: usize,
}

impl Unpacker {
    fn u(&mut self, bits: usize) -> i64 {
        let v = (self.word >> self.at) & ((1u128 << bits) - 1);
        self.at += bits;
        v as i64
    }

    fn s(&mut self, bits: usize) -> i64 {
        let v = self.u(bits);
        if v >> (bits - 1) & 1 == 1 {
            v - (1 << bits)
        } else {
            v
        }
    }
}

fn first_code(f: First) -> i64 {
    match f {
        First::Mul => 0,
        First::Load => 1,
        First::Clear => 2,
        First::LoadDst => 3,
    }
}

impl Col {
    fn pack(&self, p: &mut Packer) {
        match *self {
            Col::Lin { y0, ry, ty } => {
                p.put(0, 1);
                p.put(y0 as i64, 5);
                p.put(ry as i64, 2);
                p.put(ty as i64, 3);
            }
            Col::Tab { tp, rtp } => {
                p.put(1, 1);
                p.put(tp as i64, 7);
                p.put(rtp as i64, 5);
            }
        }
    }

    fn unpack(u: &mut Unpacker) -> Col {
        if u.u(1) == 0 {
            Col::Lin { y0: u.u(5) as i32, ry: u.s(2) as i32, ty: u.s(3) as i32 }
        } else {
            Col::Tab { tp: u.u(7) as i32, rtp: u.s(5) as i32 }
        }
    }
}

impl AddrGen {
    fn pack(&self, p: &mut Packer) {
        let from = p.at + 2;
        match *self {
            AddrGen::Lin { base, rs, rr, ts, tt } => {
                p.put(0, 2);
                for (v, b) in [(base, 12), (rs, 7), (rr, 2), (ts, 6), (tt, 2)] {
                    p.put(v as i64, b);
                }
            }
            AddrGen::Sym { x0, rx, col } => {
                p.put(1, 2);
                p.put(x0 as i64, 5);
                p.put(rx as i64, 2);
                col.pack(p);
            }
            AddrGen::Idx { base, rs, stride, col } => {
                p.put(2, 2);
                p.put(base as i64, 12);
                p.put(rs as i64, 2);
                p.put((stride == N_STATE as i32) as i64, 1);
                col.pack(p);
            }
        }
        p.pad_to(from, GEN_BITS);
    }

    fn unpack(u: &mut Unpacker) -> AddrGen {
        let mode = u.u(2);
        let from = u.at;
        let g = match mode {
            0 => AddrGen::Lin { base: u.u(12) as i32, rs: u.s(7) as i32, rr: u.s(2) as i32, ts: u.s(6) as i32, tt: u.s(2) as i32 },
            1 => AddrGen::Sym { x0: u.u(5) as i32, rx: u.s(2) as i32, col: Col::unpack(u) },
            _ => {
                let (base, rs) = (u.u(12) as i32, u.s(2) as i32);
                let stride = if u.u(1) == 1 { N_STATE } else { N_MEAS } as i32;
                AddrGen::Idx { base, rs, stride, col: Col::unpack(u) }
            }
        };
        u.at = from + GEN_BITS;
        g
    }
}

impl Lin1 {
    fn pack(&self, p: &mut Packer) {
        p.put(self.d0 as i64, 12);
        p.put(self.ds as i64, 6);
        p.put(self.dd as i64, 2);
    }

    fn unpack(u: &mut Unpacker) -> Lin1 {
        Lin1 { d0: u.u(12) as i32, ds: u.s(6) as i32, dd: u.s(2) as i32 }
    }
}

impl Loop {
    /// The loop word ([`LOOP_FIELDS`]; the loop must [`fit`](Loop::fits)).
    pub fn word(&self) -> u128 {
        let mut p = Packer::default();
        p.put(self.kind as i64, 2);
        p.put(first_code(self.first), 2);
        p.put(self.subtract as i64, 1);
        p.put(self.shape as i64, 5);
        p.put(self.reps as i64 - 1, 5);
        p.put(self.terms as i64, 4);
        p.put(self.n0 as i64, 4);
        p.put(self.rn as i64, 2);
        self.dst.pack(&mut p);
        self.addend.pack(&mut p);
        self.a.pack(&mut p);
        self.b.pack(&mut p);
        debug_assert_eq!(p.at, LOOP_BITS);
        p.word
    }

    /// The loop of a loop word (its fold bit from the shape, `fold_shapes`).
    pub fn from_word(word: u128, fold_shapes: u64) -> Loop {
        let mut u = Unpacker { word, at: 0 };
        let kind = u.u(2) as u32;
        let first = [First::Mul, First::Load, First::Clear, First::LoadDst][u.u(2) as usize];
        let l = Loop {
            kind,
            first,
            subtract: u.u(1) == 1,
            shape: u.u(5) as u32,
            reps: u.u(5) as u32 + 1,
            terms: u.u(4) as u32,
            n0: u.u(4) as u32,
            rn: u.s(2) as i32,
            dst: Lin1::unpack(&mut u),
            addend: Lin1::unpack(&mut u),
            a: AddrGen::unpack(&mut u),
            b: AddrGen::unpack(&mut u),
            fold: false,
        };
        Loop { fold: matches!(l.first, First::Load | First::LoadDst) && fold_shapes >> fold_bit(l.shape, l.subtract) & 1 == 1, ..l }
    }
}

/// The term loop word: the fields the term stream needs, LSB first: kind 2, first 2, reps - 1
/// (5), terms (4), addend (`d0` 12, `ds` 6, `dd` 2), a mode 2 and fields [`GEN_BITS`], b mode 2 and
/// fields (the same layout as in [`LOOP_FIELDS`]), and the fold bit ([`Loop::fold`]). The term generator's ROM
/// ([`crate::hw::fetch::TermFetch`]) holds one per loop.
pub const TERM_LOOP_BITS: usize = 2 + 2 + 5 + 4 + 20 + 2 * (2 + GEN_BITS) + 1;

/// Bit offsets of the term loop word's fields.
pub mod term_loop {
    use super::GEN_BITS;
    pub const KIND: usize = 0;
    pub const FIRST: usize = 2;
    pub const REPS1: usize = 4;
    pub const TERMS: usize = 9;
    pub const ADD_D0: usize = 13;
    pub const ADD_DS: usize = 25;
    pub const ADD_DD: usize = 31;
    pub const A_MODE: usize = 33;
    pub const A_FIELDS: usize = 35;
    pub const B_MODE: usize = A_FIELDS + GEN_BITS;
    pub const B_FIELDS: usize = B_MODE + 2;
    /// [`super::Loop::fold`].
    pub const FOLD: usize = B_FIELDS + GEN_BITS;
}

impl Loop {
    /// The term loop word ([`TERM_LOOP_BITS`]).
    pub fn term_word(&self) -> u128 {
        let mut p = Packer::default();
        p.put(self.kind as i64, 2);
        p.put(first_code(self.first), 2);
        p.put(self.reps as i64 - 1, 5);
        p.put(self.terms as i64, 4);
        self.addend.pack(&mut p);
        self.a.pack(&mut p);
        self.b.pack(&mut p);
        p.put(self.fold as i64, 1);
        debug_assert_eq!(p.at, TERM_LOOP_BITS);
        p.word
    }

    /// The term fields of a term loop word (the rest default: `First::Mul`, shape 0, dst 0).
    pub fn from_term_word(word: u128) -> Loop {
        let mut u = Unpacker { word, at: 0 };
        let kind = u.u(2) as u32;
        let first = [First::Mul, First::Load, First::Clear, First::LoadDst][u.u(2) as usize];
        let reps = u.u(5) as u32 + 1;
        let terms = u.u(4) as u32;
        Loop {
            kind,
            first,
            subtract: false,
            shape: 0,
            reps,
            terms,
            n0: 0,
            rn: 0,
            dst: Lin1::default(),
            addend: Lin1::unpack(&mut u),
            a: AddrGen::unpack(&mut u),
            b: AddrGen::unpack(&mut u),
            fold: u.u(1) == 1,
        }
    }
}

impl CompactImage {
    /// The loop ROM: one [`LOOP_BITS`]-bit word per loop.
    pub fn words(&self) -> Vec<u128> {
        self.loops.iter().map(Loop::word).collect()
    }

    /// The term generator's ROM: one [`TERM_LOOP_BITS`]-bit word per loop.
    pub fn term_words(&self) -> Vec<u128> {
        self.loops.iter().map(Loop::term_word).collect()
    }

    /// The term loop ROM as a `$readmemh` file.
    pub fn term_hex(&self) -> String {
        let d = TERM_LOOP_BITS.div_ceil(4);
        self.term_words().iter().map(|w| format!("{w:0d$x}\n")).collect()
    }
}

impl UcodeImage {
    /// The size of this image's microcode as loops ([`CompactImage`]; the same at every L).
    pub fn compact_size(&self) -> Result<CompactSize, HwError> {
        Ok(CompactImage::new(self)?.size(self.shapes.len()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::ucode::test_plan::plan;
    use crate::hw::ucode::SUPPORTED_LANES;

    /// The simpler encodings (fewer generators, explicit term words where none fits): loops,
    /// explicit ops and their terms, per command.
    #[test]
    fn simpler_encodings() {
        let plan = plan(26);
        let img = UcodeImage::for_plan(&plan, 1).unwrap();
        let map = MemMap::new();
        let table: Vec<u32> = H_STRUCTURE.iter().flat_map(|r| r.iter().map(|&c| c as u32)).collect();
        for (modes, what) in [(0, "Lin"), (1, "Lin+Sym(lin col)"), (5, "Lin+Sym"), (2 | 4, "Lin+Idx"), (7, "all")] {
            let cx = GenCtx { p_base: map.base[Buf::P as usize] as i64, table: &table, modes, fold_shapes: img.fold_shapes() };
            let (mut nl, mut ne, mut nt) = (0, 0, 0);
            for c in Command::ALL {
                let ops = img.decode(c).unwrap();
                let (l, e) = compile_loops_with_fallback(&ops, &cx, MAX_REPS);
                nl += l.len();
                ne += e.len();
                nt += e.iter().map(|&i| OpView::new(&ops[i]).pairs.len()).sum::<usize>();
            }
            // Explicit ops: a loop word each and their terms as 24-bit words (no sharing counted).
            println!("{what}: {nl} loops + {ne} explicit ops with {nt} terms: ~{} bits before sharing", (nl + ne) * LOOP_BITS + nt * 24);
        }
    }

    #[test]
    fn the_loops_expand_to_the_rom_ops_at_every_lane_count() {
        for w in [16, 26, 32] {
            let plan = plan(w);
            let one = UcodeImage::for_plan(&plan, 1).unwrap();
            let compact = CompactImage::new(&one).unwrap();
            for lanes in SUPPORTED_LANES {
                let img = UcodeImage::for_plan(&plan, lanes).unwrap();
                assert_eq!(CompactImage::new(&img).unwrap(), compact, "W = {w}: the loops do not depend on L");
                for c in Command::ALL {
                    assert_eq!(compact.expand(c, lanes).unwrap(), img.decode(c).unwrap(), "W = {w}, L = {lanes}, {c:?}");
                }
            }
            // The loop words hold the loops.
            let words = compact.words();
            assert!(words.iter().all(|&w| w >> LOOP_BITS == 0));
            assert_eq!(words.iter().map(|&w| Loop::from_word(w, compact.fold_shapes)).collect::<Vec<_>>(), compact.loops, "W = {w}");
            for l in &compact.loops {
                let t = Loop::from_term_word(l.term_word());
                assert!(l.term_word() >> TERM_LOOP_BITS == 0);
                assert_eq!(
                    (t.kind, t.first, t.reps, t.terms, t.addend, t.a, t.b, t.fold),
                    (l.kind, l.first, l.reps, l.terms, l.addend, l.a, l.b, l.fold)
                );
            }
            if w == 26 {
                let s = compact.size(one.shapes.len());
                println!("{s}");
                for c in Command::ALL {
                    let e = compact.commands[c.index()];
                    println!("{c:?}: {} loops for {} ops", e.count, e.ops);
                }
                // The figures the README quotes; the target: at most a quarter of the
                // one-lane ROM's bits.
                assert_eq!((s.loops, s.ops, s.bits, s.dp16kd), (683, 5288, 87_633, 8), "{s}");
                let built = one.rom_size().unwrap();
                assert!(4 * s.bits <= built.term_rom_bits, "{s} against {built}");
                // The circuit (op ROM, term loops): within a quarter of the term-word ROM too.
                assert_eq!((built.bits, built.dp16kd, built.term_rom_bits, built.term_rom_dp16kd), (203_974, 15, 855_072, 54), "{built}");
                assert!(4 * built.bits <= built.term_rom_bits, "{built}");
            }
        }
    }
}
