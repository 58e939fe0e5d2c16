//! The hot-spot program's phases on [`FixedArith`] as whole kernels over 32-bit words: what
//! the Cortex-M3 runs when there is no coprocessor.
//!
//! Each kernel issues exactly the dot products, square roots, reciprocals and scales of its
//! phase in [`crate::program::dot_by_dot`] (the same words, the same saturation counts, the same
//! multiply-accumulate counts and the same error on a Cholesky failure, with the same memory
//! left behind), but with everything that does not depend on the words hoisted out of the
//! loops: the dense operands are copied once into `i32` arrays (P~ as a full symmetric matrix,
//! M transposed, L, G, K as rows), a sparse row of A~ or H~ is walked by the shape of its
//! static structure (its columns constants where they do not depend on the row, checked
//! against the structure at compile time), every dot is a loop of `i32 x i32 -> i64`
//! multiply-accumulates over fixed-size arrays (`ldr, ldr, smlal` on the M3; the sparse rows
//! unrolled, their dense operand read at constant offsets), and every kind of dot
//! has its write-back prepared once ([`ShortDot`]), every column of scales its multiply by the
//! pivot's reciprocal ([`ShortScale`]). The order of independent dot products differs from
//! the program's in places (predict's P~ and the innovation's M column by column rather than
//! row by row): each is one exact accumulation and one rounding, so no word depends on it
//! (`program`'s module doc).
//!
//! A kernel runs only where every dot it issues provably takes the `i64` path with the short
//! write-back at the phase's largest term count ([`DotPlan::short_for`]) and every buffer it
//! touches has at most 32-bit words (checked once per set of formats and rounding); otherwise
//! the phase runs dot by dot on [`FixedArith`]'s [`crate::program::Arith::dot_iter`], which covers every plan.
//! `tests/datapath_fast.rs` checks the kernels against the dot-by-dot program on the same
//! arithmetic and against a reference built from the wide model functions alone.

use crate::datapath::{recip_raw, scale_raw, sqrt_raw, DotPlan, FixedArith, Recip, ShortDot, ShortScale};
use crate::program::{h_buf, Buf, MacCounts, Memory, ProgramError, UpdateForm, A_STRUCTURE, H_STRUCTURE, N_MEAS, N_STATE};
use crate::qformat::{QFormat, Rounding};

/// A row of 32-bit words indexed by a column below 32 (`k & 31`: no bounds check).
type Row32 = [i32; 32];

/// The prepared dots of [`crate::program::predict`]: T = A~ P~, P~ = T A~^T (+ Q~ on the diagonal).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct PredictDots {
    t: ShortDot,
    p: ShortDot,
    p_diag: ShortDot,
}

/// The prepared dots of [`crate::program::innovation`]: M = P~ H~^T, S = H~ M (+ R~ on the
/// diagonal), each for the IMU's rows of H~ (`[0]`) and the camera's (`[1]`, [`crate::program::h_buf`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct InnovationDots {
    m: [ShortDot; 2],
    s: [ShortDot; 2],
    s_diag: [ShortDot; 2],
}

/// Which of [`InnovationDots`]' two dots a row of H~ takes.
#[inline(always)]
fn h_class(r: usize) -> usize {
    usize::from(h_buf(r) == Buf::HCam)
}

/// The prepared dots of [`crate::program::finish`] in one update form: the Cholesky numerators, G's,
/// then y's and dx = G y, P~ - G G^T (symmetric) or K's, dx = K nu~, P~ - K M^T (published).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FinishDots {
    l_num: ShortDot,
    g_num: ShortDot,
    /// y's numerators (symmetric) or K's (published).
    yk_num: ShortDot,
    dx: ShortDot,
    p: ShortDot,
}

/// The kernels a set of formats admits with one rounding (`None`: that phase runs dot by dot).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Kernels {
    pub(crate) rounding: Rounding,
    predict: Option<PredictDots>,
    innovation: Option<InnovationDots>,
    symmetric: Option<FinishDots>,
    published: Option<FinishDots>,
}

/// The most non-zeros of a row of a static structure.
fn widest(rows: &[&[usize]]) -> usize {
    rows.iter().map(|r| r.len()).max().unwrap_or(0)
}

impl Kernels {
    pub(crate) fn new(formats: &[QFormat; Buf::COUNT], rounding: Rounding) -> Kernels {
        let f = |b: Buf| formats[b as usize];
        let narrow = |bufs: &[Buf]| bufs.iter().all(|&b| f(b).word_bits <= 32).then_some(());
        // The prepared dot of a kind with up to n terms.
        let dot = |out: Buf, a: Buf, b: Buf, add: Option<Buf>, n: usize| DotPlan::new(f(a), f(b), add.map(f), f(out)).short_for(n, rounding);
        let (na, nh, nm) = (widest(&A_STRUCTURE), widest(&H_STRUCTURE), N_MEAS);
        let predict = (|| {
            narrow(&[Buf::A, Buf::P, Buf::T, Buf::Q])?;
            Some(PredictDots {
                t: dot(Buf::T, Buf::A, Buf::P, None, na)?,
                p: dot(Buf::P, Buf::T, Buf::A, None, na)?,
                p_diag: dot(Buf::P, Buf::T, Buf::A, Some(Buf::Q), na)?,
            })
        })();
        let innovation = (|| {
            narrow(&[Buf::P, Buf::H, Buf::HCam, Buf::M, Buf::S, Buf::R])?;
            let [hi, hc] = [Buf::H, Buf::HCam];
            Some(InnovationDots {
                m: [dot(Buf::M, Buf::P, hi, None, nh)?, dot(Buf::M, Buf::P, hc, None, nh)?],
                s: [dot(Buf::S, hi, Buf::M, None, nh)?, dot(Buf::S, hc, Buf::M, None, nh)?],
                s_diag: [dot(Buf::S, hi, Buf::M, Some(Buf::R), nh)?, dot(Buf::S, hc, Buf::M, Some(Buf::R), nh)?],
            })
        })();
        let common = [Buf::S, Buf::L, Buf::InvD, Buf::TmpL, Buf::M, Buf::G, Buf::TmpG, Buf::P, Buf::Dx, Buf::Nu];
        let symmetric = (|| {
            narrow(&common)?;
            narrow(&[Buf::Y, Buf::TmpY])?;
            Some(FinishDots {
                l_num: dot(Buf::TmpL, Buf::L, Buf::L, Some(Buf::S), nm)?,
                g_num: dot(Buf::TmpG, Buf::G, Buf::L, Some(Buf::M), nm)?,
                yk_num: dot(Buf::TmpY, Buf::L, Buf::Y, Some(Buf::Nu), nm)?,
                dx: dot(Buf::Dx, Buf::G, Buf::Y, None, nm)?,
                p: dot(Buf::P, Buf::G, Buf::G, Some(Buf::P), nm)?,
            })
        })();
        let published = (|| {
            narrow(&common)?;
            narrow(&[Buf::K, Buf::TmpK])?;
            Some(FinishDots {
                l_num: dot(Buf::TmpL, Buf::L, Buf::L, Some(Buf::S), nm)?,
                g_num: dot(Buf::TmpG, Buf::G, Buf::L, Some(Buf::M), nm)?,
                yk_num: dot(Buf::TmpK, Buf::K, Buf::L, Some(Buf::G), nm)?,
                dx: dot(Buf::Dx, Buf::K, Buf::Nu, None, nm)?,
                p: dot(Buf::P, Buf::K, Buf::M, Some(Buf::P), nm)?,
            })
        })();
        Kernels { rounding, predict, innovation, symmetric, published }
    }

    /// Which phases run as kernels: predict, innovation, finish (symmetric), finish (published).
    pub(crate) fn available(&self) -> [bool; 4] {
        [self.predict.is_some(), self.innovation.is_some(), self.symmetric.is_some(), self.published.is_some()]
    }
}

/// A row of a sparse operand on its static structure: the row of words and the `N` columns of
/// its non-zeros (below 25). Built where the row's shape is known ([`a_row!`], [`h_row!`]), so
/// the columns that do not depend on the row are constants: the dot reads those words at
/// constant offsets, from the row itself (its low 32 bits, the word), in the loop that uses
/// them (so each product stays one `smlal` of two 32-bit words on the M3: a copy held across
/// the loop would be widened once, outside it, and multiplied 64 x 64 bits).
#[derive(Clone, Copy)]
struct Sparse<'a, const N: usize> {
    row: &'a [i64; N_STATE],
    k: [usize; N],
}

impl<'a, const N: usize> Sparse<'a, N> {
    #[inline(always)]
    fn new(row: &'a [i64; N_STATE], k: [usize; N]) -> Sparse<'a, N> {
        Sparse { row, k }
    }

    /// `sum row[k_t] dense[k_t']` for the dense row's columns `k_t` (below 32).
    #[inline(always)]
    fn dot(&self, dense: &Row32) -> i64 {
        let mut s = 0i64;
        for t in 0..N {
            let k = self.k[t];
            s += i64::from(self.row[k % N_STATE] as i32) * i64::from(dense[k & 31]);
        }
        s
    }
}

/// The number of non-zeros of row `i` of [`A_STRUCTURE`], which names its shape: 7, the
/// quaternion rows' 0..7 (Fw and Gq); 2, `[i, i + 3]` (the rows with Ts of the identity
/// blocks); 1, `[i]` (the diagonal alone). [`SHAPES_ARE_THE_STRUCTURES`] checks them against
/// the structure at compile time.
const fn a_shape(i: usize) -> usize {
    match i {
        0..=3 => 7,
        4..=6 | 10..=15 => 2,
        _ => 1,
    }
}

/// The number of non-zeros of row `r` of [`H_STRUCTURE`], which names its shape: 4, a gyro
/// row's omega and its bias (`[4, 5, 6, 19 + r]`); 14, an accelerometer row's q, omega, alpha,
/// a and its bias (`[0..10, 16, 17, 18, 19 + r]`); 7, a camera row's q and p (`[0, 1, 2, 3, 10,
/// 11, 12]`).
const fn h_shape(r: usize) -> usize {
    match r {
        0..=2 => 4,
        3..=5 => 14,
        _ => 7,
    }
}

/// Whether `cols` is `expect` (const).
const fn same(cols: &[usize], expect: &[usize]) -> bool {
    if cols.len() != expect.len() {
        return false;
    }
    let mut t = 0;
    while t < cols.len() {
        if cols[t] != expect[t] {
            return false;
        }
        t += 1;
    }
    true
}

/// [`a_shape`] and [`h_shape`] are the static structures, row by row: a compile-time check
/// (the kernels walk the shapes, so a change of a structure must change them too).
const SHAPES_ARE_THE_STRUCTURES: () = {
    let mut i = 0;
    while i < N_STATE {
        let ok = match a_shape(i) {
            7 => same(A_STRUCTURE[i], &[0, 1, 2, 3, 4, 5, 6]),
            2 => same(A_STRUCTURE[i], &[i, i + 3]),
            _ => same(A_STRUCTURE[i], &[i]),
        };
        assert!(ok, "a row of A_STRUCTURE is not the shape a_shape names");
        i += 1;
    }
    let mut r = 0;
    while r < N_MEAS {
        let ok = match h_shape(r) {
            4 => same(H_STRUCTURE[r], &[4, 5, 6, 19 + r]),
            14 => same(H_STRUCTURE[r], &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 17, 18, 19 + r]),
            _ => same(H_STRUCTURE[r], &[0, 1, 2, 3, 10, 11, 12]),
        };
        assert!(ok, "a row of H_STRUCTURE is not the shape h_shape names");
        r += 1;
    }
};

/// Runs `$body` with `$a` row `$i` of A~ (`$row`, on [`A_STRUCTURE`]) as the [`Sparse`] of
/// its shape ([`a_shape`]).
macro_rules! a_row {
    ($row:expr, $i:expr, |$a:ident| $body:block) => {{
        let (row, i) = (&$row, $i);
        #[allow(clippy::let_unit_value)]
        let () = SHAPES_ARE_THE_STRUCTURES;
        match a_shape(i) {
            7 => {
                let $a = Sparse::new(row, [0, 1, 2, 3, 4, 5, 6]);
                $body
            }
            2 => {
                let $a = Sparse::new(row, [i, i + 3]);
                $body
            }
            _ => {
                let $a = Sparse::new(row, [i]);
                $body
            }
        }
    }};
}

/// Runs `$body` with `$h` row `$r` of H~ (`$row`, on [`H_STRUCTURE`]) as the [`Sparse`] of
/// its shape ([`h_shape`]).
macro_rules! h_row {
    ($row:expr, $r:expr, |$h:ident| $body:block) => {{
        let (row, r) = (&$row, $r);
        #[allow(clippy::let_unit_value)]
        let () = SHAPES_ARE_THE_STRUCTURES;
        match h_shape(r) {
            4 => {
                let $h = Sparse::new(row, [4, 5, 6, 19 + r]);
                $body
            }
            14 => {
                let $h = Sparse::new(row, [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 17, 18, 19 + r]);
                $body
            }
            _ => {
                let $h = Sparse::new(row, [0, 1, 2, 3, 10, 11, 12]);
                $body
            }
        }
    }};
}

/// `sum x_t y_t`.
#[inline(always)]
fn dot32(x: &[i32], y: &[i32]) -> i64 {
    let mut s = 0i64;
    for (&a, &b) in x.iter().zip(y) {
        s += i64::from(a) * i64::from(b);
    }
    s
}

/// P~ as a full symmetric matrix of 32-bit words from its lower triangle.
fn full32(p: &[[i64; N_STATE]; N_STATE], f: &mut [Row32; N_STATE]) {
    for i in 0..N_STATE {
        for j in 0..=i {
            f[i][j] = p[i][j] as i32;
            f[j][i] = p[i][j] as i32;
        }
    }
}

/// Saturation counts of a loop of write-backs.
#[inline(always)]
fn tally(n: &mut u32, saturated: bool) {
    *n += saturated as u32;
}

/// predict: T = A~ P~ (full), T[i][j] = sum_{k in row i of A~} A[i][k] P[j][k], into `t` and
/// `mem.t`; its saturations.
#[inline(never)]
fn predict_t(d: &ShortDot, mem: &mut Memory<i64, Recip>, p: &[Row32; N_STATE], t: &mut [Row32; N_STATE], macs: &mut usize) -> u32 {
    let mut sat = 0u32;
    for i in 0..N_STATE {
        a_row!(mem.a[i], i, |a| {
            for ((t, mt), p) in t[i].iter_mut().zip(mem.t[i].iter_mut()).zip(p) {
                let (r, s) = d.write_back(a.dot(p), None, false);
                (*t, *mt) = (r, r.into());
                tally(&mut sat, s);
            }
        });
        *macs += A_STRUCTURE[i].len() * N_STATE;
    }
    sat
}

/// predict: P~[i][j] = sum_{l in row j of A~} T[i][l] A[j][l] (+ Q~[i] for i = j), lower
/// triangle, column by column; its saturations.
#[inline(never)]
fn predict_p(d: &PredictDots, mem: &mut Memory<i64, Recip>, t: &[Row32; N_STATE], macs: &mut usize) -> u32 {
    let mut sat = 0u32;
    for j in 0..N_STATE {
        a_row!(mem.a[j], j, |a| {
            let (r, s) = d.p_diag.write_back(a.dot(&t[j]), Some(mem.q[j]), false);
            mem.p[j][j] = r.into();
            tally(&mut sat, s);
            for (pi, ti) in mem.p[j + 1..].iter_mut().zip(&t[j + 1..]) {
                let (r, s) = d.p.write_back(a.dot(ti), None, false);
                pi[j] = r.into();
                tally(&mut sat, s);
            }
        });
        *macs += A_STRUCTURE[j].len() * (N_STATE - j);
    }
    sat
}

/// innovation: M[i][r] = sum_{j in row r of H~} P[i][j] H[r][j] into `mem.m` and, transposed,
/// `mt`; its saturations.
#[inline(never)]
fn innovation_m(
    dots: &[ShortDot; 2],
    mem: &mut Memory<i64, Recip>,
    rows: usize,
    p: &[Row32; N_STATE],
    mt: &mut [Row32; N_MEAS],
    macs: &mut usize,
) -> u32 {
    let mut sat = 0u32;
    for r in 0..rows.min(N_MEAS) {
        let d = &dots[h_class(r)];
        h_row!(mem.h[r], r, |h| {
            for ((mt, m), p) in mt[r].iter_mut().zip(mem.m.iter_mut()).zip(p) {
                let (x, s) = d.write_back(h.dot(p), None, false);
                (*mt, m[r]) = (x, x.into());
                tally(&mut sat, s);
            }
        });
        *macs += H_STRUCTURE[r].len() * N_STATE;
    }
    sat
}

/// innovation: S[r][c] = sum_{j in row r of H~} H[r][j] M[j][c] (+ R~[r] for c = r), lower
/// triangle; its saturations.
#[inline(never)]
fn innovation_s(d: &InnovationDots, mem: &mut Memory<i64, Recip>, rows: usize, mt: &[Row32; N_MEAS], macs: &mut usize) -> u32 {
    let mut sat = 0u32;
    for r in 0..rows.min(N_MEAS) {
        let (ds, dd) = (&d.s[h_class(r)], &d.s_diag[h_class(r)]);
        h_row!(mem.h[r], r, |h| {
            for (s_rc, mt_c) in mem.s[r][..r].iter_mut().zip(mt) {
                let (x, s) = ds.write_back(h.dot(mt_c), None, false);
                *s_rc = x.into();
                tally(&mut sat, s);
            }
            let (x, s) = dd.write_back(h.dot(&mt[r]), Some(mem.r[r]), false);
            mem.s[r][r] = x.into();
            tally(&mut sat, s);
        });
        *macs += H_STRUCTURE[r].len() * (r + 1);
    }
    sat
}

/// The scales of a column by one reciprocal: the prepared multiply, or [`scale_raw`] where the
/// formats do not admit one.
enum ColumnScale {
    Short(ShortScale),
    Wide { num: QFormat, inv: Recip, out: QFormat, rounding: Rounding },
}

impl ColumnScale {
    fn new(num: QFormat, inv: Recip, out: QFormat, rounding: Rounding) -> ColumnScale {
        match ShortScale::new(num, inv, out, rounding) {
            Some(s) => ColumnScale::Short(s),
            None => ColumnScale::Wide { num, inv, out, rounding },
        }
    }

    #[inline(always)]
    fn apply(&self, num: i64) -> (i32, bool) {
        match self {
            ColumnScale::Short(s) => s.apply(num as i32),
            // The output has at most 32-bit words (Kernels::new).
            ColumnScale::Wide { num: f, inv, out, rounding } => {
                let (r, s) = scale_raw(num, *f, *inv, *out, *rounding);
                (r as i32, s)
            }
        }
    }
}

/// One column `c` of a triangular solve (G or K): the 25 numerators
/// `addend[i][c] - sum_{k in terms} x[i][k] l_c[k]` into `num` (their saturations: `.0`), then
/// their scales (`.1`) into column c of `dst` and of `x`.
#[inline(never)]
fn solve_column(
    d: &ShortDot,
    scale: &ColumnScale,
    x: &mut [[i32; N_MEAS]; N_STATE],
    l_c: &[i32],
    c: usize,
    terms: core::ops::Range<usize>,
    addend: &[[i64; N_MEAS]; N_STATE],
    num: &mut [i64; N_STATE],
) -> (u32, [i32; N_STATE], u32) {
    // The numerators with the term count a constant (their dots unrolled).
    let sat = match terms.len() {
        0 => numerators::<0>(d, x, l_c, c, terms.start, addend, num),
        1 => numerators::<1>(d, x, l_c, c, terms.start, addend, num),
        2 => numerators::<2>(d, x, l_c, c, terms.start, addend, num),
        3 => numerators::<3>(d, x, l_c, c, terms.start, addend, num),
        4 => numerators::<4>(d, x, l_c, c, terms.start, addend, num),
        5 => numerators::<5>(d, x, l_c, c, terms.start, addend, num),
        6 => numerators::<6>(d, x, l_c, c, terms.start, addend, num),
        7 => numerators::<7>(d, x, l_c, c, terms.start, addend, num),
        8 => numerators::<8>(d, x, l_c, c, terms.start, addend, num),
        9 => numerators::<9>(d, x, l_c, c, terms.start, addend, num),
        10 => numerators::<10>(d, x, l_c, c, terms.start, addend, num),
        11 => numerators::<11>(d, x, l_c, c, terms.start, addend, num),
        12 => numerators::<12>(d, x, l_c, c, terms.start, addend, num),
        _ => {
            let mut sat = 0u32;
            for ((n, xi), ai) in num.iter_mut().zip(x.iter()).zip(addend) {
                let (v, s) = d.write_back(dot32(&xi[terms.clone()], l_c), Some(ai[c]), true);
                *n = v.into();
                tally(&mut sat, s);
            }
            sat
        }
    };
    let mut out = [0i32; N_STATE];
    let mut sat_out = 0u32;
    for ((o, &n), xi) in out.iter_mut().zip(num.iter()).zip(x.iter_mut()) {
        let (v, s) = scale.apply(n);
        (*o, xi[c]) = (v, v);
        tally(&mut sat_out, s);
    }
    (sat, out, sat_out)
}

/// [`solve_column`]'s numerators for `N` terms from column `start`: their saturations.
#[inline(always)]
fn numerators<const N: usize>(
    d: &ShortDot,
    x: &[[i32; N_MEAS]; N_STATE],
    l_c: &[i32],
    c: usize,
    start: usize,
    addend: &[[i64; N_MEAS]; N_STATE],
    num: &mut [i64; N_STATE],
) -> u32 {
    let l_c: &[i32; N] = l_c.try_into().expect("N terms");
    let mut sat = 0u32;
    for ((n, xi), ai) in num.iter_mut().zip(x.iter()).zip(addend) {
        let xi: &[i32; N] = xi[start..start + N].try_into().expect("N terms");
        let (v, s) = d.write_back(dot32(xi, l_c), Some(ai[c]), true);
        *n = v.into();
        tally(&mut sat, s);
    }
    sat
}

/// dx~ = X v and P~ <- P~ - X Z^T (lower triangle) over the first `rows` columns: X = Z = G
/// and v = y (symmetric), or X = K, Z = M and v = nu~ (published); their saturation counts.
#[inline(always)]
fn update_rows(
    mem: &mut Memory<i64, Recip>,
    x: &[[i32; N_MEAS]; N_STATE],
    v: &[i32; N_MEAS],
    z: &[[i32; N_MEAS]; N_STATE],
    d: &FinishDots,
    rows: usize,
) -> (u32, u32) {
    let v = &v[..rows];
    let mut sat_dx = 0u32;
    for (dx, xi) in mem.dx.iter_mut().zip(x) {
        let (r, s) = d.dx.write_back(dot32(&xi[..rows], v), None, false);
        *dx = r.into();
        tally(&mut sat_dx, s);
    }
    let mut sat_p = 0u32;
    for (i, (pi, xi)) in mem.p.iter_mut().zip(x).enumerate() {
        let xi = &xi[..rows];
        for (p, zj) in pi[..=i].iter_mut().zip(z) {
            let (r, s) = d.p.write_back(dot32(xi, &zj[..rows]), Some(*p), true);
            *p = r.into();
            tally(&mut sat_p, s);
        }
    }
    (sat_dx, sat_p)
}

/// [`update_rows`], with the row length a constant for the whole update (the firmware's case).
#[inline(never)]
fn update(
    mem: &mut Memory<i64, Recip>,
    x: &[[i32; N_MEAS]; N_STATE],
    v: &[i32; N_MEAS],
    z: &[[i32; N_MEAS]; N_STATE],
    d: &FinishDots,
    rows: usize,
) -> (u32, u32) {
    if rows == N_MEAS {
        update_rows(mem, x, v, z, d, N_MEAS)
    } else {
        update_rows(mem, x, v, z, d, rows)
    }
}

impl FixedArith {
    fn count(&mut self, buf: Buf, saturations: u32) {
        self.stats.saturations[buf as usize] += u64::from(saturations);
    }

    /// The kernels for the current rounding (the field is public: re-prepared if it changed).
    fn kernels(&mut self) -> &Kernels {
        if self.kernels.rounding != self.rounding {
            self.kernels = Kernels::new(self.formats(), self.rounding);
        }
        &self.kernels
    }

    /// [`crate::program::predict`] as a kernel, if the formats admit it.
    #[inline(never)]
    pub(crate) fn predict_kernel(&mut self, mem: &mut Memory<i64, Recip>, macs: &mut MacCounts) -> bool {
        let Some(d) = self.kernels().predict else { return false };
        let mut p = [[0i32; 32]; N_STATE];
        full32(&mem.p, &mut p);
        let mut t = [[0i32; 32]; N_STATE];
        let sat = predict_t(&d.t, mem, &p, &mut t, &mut macs.predict);
        self.count(Buf::T, sat);
        let sat = predict_p(&d, mem, &t, &mut macs.predict);
        self.count(Buf::P, sat);
        true
    }

    /// [`crate::program::innovation`] as a kernel, if the formats admit it.
    #[inline(never)]
    pub(crate) fn innovation_kernel(&mut self, mem: &mut Memory<i64, Recip>, rows: usize, macs: &mut MacCounts) -> bool {
        let Some(d) = self.kernels().innovation else { return false };
        assert!(rows <= N_MEAS, "{rows} measurement rows");
        let mut p = [[0i32; 32]; N_STATE];
        full32(&mem.p, &mut p);
        let mut mt = [[0i32; 32]; N_MEAS];
        let sat = innovation_m(&d.m, mem, rows, &p, &mut mt, &mut macs.innovation);
        self.count(Buf::M, sat);
        let sat = innovation_s(&d, mem, rows, &mt, &mut macs.innovation);
        self.count(Buf::S, sat);
        true
    }

    /// [`crate::program::finish`] as a kernel, if the formats admit it (`None`: run it dot by dot).
    #[inline(never)]
    pub(crate) fn finish_kernel(
        &mut self,
        mem: &mut Memory<i64, Recip>,
        rows: usize,
        form: UpdateForm,
        macs: &mut MacCounts,
    ) -> Option<Result<(), ProgramError>> {
        let d = match form {
            UpdateForm::Symmetric => self.kernels().symmetric?,
            UpdateForm::Published => self.kernels().published?,
        };
        assert!(rows <= N_MEAS, "{rows} measurement rows");
        // A failed pivot: the definition interleaves G's and y's columns with the Cholesky's
        // (`program::dot_by_dot::finish`), so by then it has run part of them, which this
        // kernel has not. Forget what the kernel counted and let the definition run the phase
        // (S, M and nu~ are unchanged; it rewrites every word the kernel wrote): the same
        // words, saturations and counts on the rare failing step.
        let (stats, counts) = (self.stats.clone(), *macs);
        let fallback = |x: &mut FixedArith, macs: &mut MacCounts| {
            x.stats = stats.clone();
            *macs = counts;
            None
        };
        let rounding = self.rounding;
        let f = |x: &FixedArith, b: Buf| x.fmt(b);
        let mut l = [[0i32; N_MEAS]; N_MEAS];
        let mut num = [0i64; N_MEAS];
        // Cholesky S = L L^T, column by column.
        for j in 0..rows {
            let (lj, l_rest) = l[..rows].split_at_mut(j + 1);
            let lj = &mut lj[j];
            let (d2, s) = d.l_num.write_back(dot32(&lj[..j], &lj[..j]), Some(mem.s[j][j]), true);
            let d2 = i64::from(d2);
            macs.cholesky += j;
            self.count(Buf::TmpL, s as u32);
            let Some((root, root_sat)) = sqrt_raw(d2, f(self, Buf::TmpL), f(self, Buf::L)) else { return fallback(self, macs) };
            self.count(Buf::L, root_sat as u32);
            macs.sqrt += 1;
            let Some(inv) = recip_raw(root, f(self, Buf::L)) else { return fallback(self, macs) };
            macs.recip += 1;
            (mem.l[j][j], lj[j]) = (root, root as i32);
            mem.inv_d[j] = inv;
            // The column's numerators, then their scales (the numerators in a local array: the
            // definition keeps them in L's own words and never touches `num` here).
            let mut sat = 0u32;
            for (i, li) in (j + 1..rows).zip(l_rest.iter()) {
                let (x, s) = d.l_num.write_back(dot32(&li[..j], &lj[..j]), Some(mem.s[i][j]), true);
                num[i] = x.into();
                tally(&mut sat, s);
                macs.cholesky += j + 1;
            }
            self.count(Buf::TmpL, sat);
            let scale = ColumnScale::new(f(self, Buf::TmpL), inv, f(self, Buf::L), rounding);
            let mut sat = 0u32;
            for (i, li) in (j + 1..rows).zip(l_rest.iter_mut()) {
                let (x, s) = scale.apply(num[i]);
                (mem.l[i][j], li[j]) = (x.into(), x);
                tally(&mut sat, s);
            }
            self.count(Buf::L, sat);
        }
        // G = M L^-T, column by column: G[i][c] = (M[i][c] - sum_{k<c} G[i][k] L[c][k]) / L[c][c],
        // the 25 numerators of a column, then their scales.
        let mut g = [[0i32; N_MEAS]; N_STATE];
        for c in 0..rows {
            let scale = ColumnScale::new(f(self, Buf::TmpG), mem.inv_d[c], f(self, Buf::G), rounding);
            let (sat_num, col, sat) = solve_column(&d.g_num, &scale, &mut g, &l[c][..c], c, 0..c, &mem.m, &mut mem.num);
            macs.solve += N_STATE * (c + 1);
            for (gi, &v) in mem.g.iter_mut().zip(&col) {
                gi[c] = v.into();
            }
            self.count(Buf::TmpG, sat_num);
            self.count(Buf::G, sat);
        }
        match form {
            UpdateForm::Symmetric => {
                // y = L^-1 nu~, dx~ = G y, P~ <- P~ - G G^T.
                let mut y = [0i32; N_MEAS];
                let (mut sat_num, mut sat) = (0u32, 0u32);
                for c in 0..rows {
                    let (num, s) = d.yk_num.write_back(dot32(&l[c][..c], &y[..c]), Some(mem.nu[c]), true);
                    tally(&mut sat_num, s);
                    macs.solve += c + 1;
                    let scale = ColumnScale::new(f(self, Buf::TmpY), mem.inv_d[c], f(self, Buf::Y), rounding);
                    let (x, s) = scale.apply(num.into());
                    (mem.y[c], y[c]) = (x.into(), x);
                    tally(&mut sat, s);
                }
                self.count(Buf::TmpY, sat_num);
                self.count(Buf::Y, sat);
                let (sat_dx, sat_p) = update(mem, &g, &y, &g, &d, rows);
                self.count(Buf::Dx, sat_dx);
                self.count(Buf::P, sat_p);
            }
            UpdateForm::Published => {
                // K = G L^-1, c descending: K[i][c] = (G[i][c] - sum_{k>c} K[i][k] L[k][c]) / L[c][c],
                // with L transposed (lt[c][k] = L[k][c]).
                let mut lt = [[0i32; N_MEAS]; N_MEAS];
                for (c, ltc) in lt.iter_mut().enumerate().take(rows) {
                    for (k, x) in ltc.iter_mut().enumerate().take(rows).skip(c + 1) {
                        *x = l[k][c];
                    }
                }
                let mut k = [[0i32; N_MEAS]; N_STATE];
                for c in (0..rows).rev() {
                    let scale = ColumnScale::new(f(self, Buf::TmpK), mem.inv_d[c], f(self, Buf::K), rounding);
                    let (sat_num, col, sat) = solve_column(&d.yk_num, &scale, &mut k, &lt[c][c + 1..rows], c, c + 1..rows, &mem.g, &mut mem.num);
                    macs.solve += N_STATE * (rows - c);
                    for (ki, &v) in mem.k.iter_mut().zip(&col) {
                        ki[c] = v.into();
                    }
                    self.count(Buf::TmpK, sat_num);
                    self.count(Buf::K, sat);
                }
                let mut nu = [0i32; N_MEAS];
                for (n, &v) in nu.iter_mut().zip(&mem.nu) {
                    *n = v as i32;
                }
                let mut m = [[0i32; N_MEAS]; N_STATE];
                for (m, mm) in m.iter_mut().zip(&mem.m) {
                    for (m, &v) in m.iter_mut().zip(mm) {
                        *m = v as i32;
                    }
                }
                let (sat_dx, sat_p) = update(mem, &k, &nu, &m, &d, rows);
                self.count(Buf::Dx, sat_dx);
                self.count(Buf::P, sat_p);
            }
        }
        macs.update += (N_STATE + N_STATE * (N_STATE + 1) / 2) * rows;
        Some(Ok(()))
    }
}
