//! The lean hot-spot program: the sequence of dot products, square roots and reciprocals one
//! EKF step runs on the coprocessor, written once and run by every [`Arith`] (f64, the bit-exact
//! Q-format model; the RTL sequencer runs the same sequence).
//!
//! Every matrix element the program produces is ONE dot product: an optional addend plus a sum
//! of exact products of two operands, rounded once when written to its buffer. Integer
//! accumulation is exact and associative, so the order of the terms inside a dot product does
//! not change a bit; the hardware may schedule terms across MAC lanes freely. The order of the
//! dot products does matter (later ones read earlier results) and is the order of this file.
//! [`dot_by_dot`] is that definition; an arithmetic may run a phase whole instead
//! ([`Arith::predict_phase`]: the fixed-point datapath's kernels, [`crate::kernels`], on the
//! M3), with the same words, counts and results.
//!
//! All quantities are in scaled units (see [`super::plan`]): P~ = D^-1 P D^-1, A~ = D^-1 A D,
//! H~ = W C D, nu~ = W (z - h), R~ = W R W. In real arithmetic the program computes exactly the
//! Kalman step:
//! 1. T = A~ P~ (full), P~ <- T A~^T + Q~ (lower triangle): using A~'s static sparsity.
//! 2. M = P~ H~^T (25 x m), S = H~ M + R~ (lower triangle): using H~'s static sparsity.
//! 3. Cholesky S = L L^T; `inv_d[j] = 1 / L[j][j]`.
//! 4. G = M L^-T (forward substitution per row of M), y = L^-1 nu~.
//! 5. Update, by name ([`UpdateForm`]): `symmetric`: P~ <- P~ - G G^T, dx~ = G y (no K is formed);
//!    `published`: K = G L^-1 (back substitution), P~ <- P~ - K M^T (the lower triangle of the
//!    published (I - K H) P), dx~ = K nu~.
//!
//! P~ is stored and computed as one triangle, so it is exactly symmetric.

/// Number of filter states.
pub const N_STATE: usize = 25;
/// Number of measurement rows with the camera.
pub const N_MEAS: usize = 14;

/// The buffers of the coprocessor's matrix memory; each has its own number format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Buf {
    /// A~ (non-zeros only)
    A,
    /// diag Q~
    Q,
    /// H~'s IMU rows (0..6, non-zeros only; the camera's rows are [`Buf::HCam`])
    H,
    /// diag R~
    R,
    /// nu~ = W (z - h)
    Nu,
    /// P~ (lower triangle)
    P,
    /// T = A~ P~
    T,
    /// M = P~ H~^T
    M,
    /// S = H~ M + R~ (lower triangle)
    S,
    /// Cholesky factor L (lower triangle incl. diagonal)
    L,
    /// 1 / `L[j][j]` (in the fixed model: a normalised mantissa with a per-pivot exponent)
    InvD,
    /// the Cholesky numerator `S[i][j]` - sum L L, before the multiply by inv_d
    TmpL,
    /// G = M L^-T
    G,
    /// the numerator of a G element
    TmpG,
    /// y = L^-1 nu~
    Y,
    /// the numerator of a y element
    TmpY,
    /// K = G L^-1 (published form only)
    K,
    /// the numerator of a K element
    TmpK,
    /// dx~
    Dx,
    /// H~'s camera rows (6..14, non-zeros only): the same buffer of the matrix memory as
    /// [`Buf::H`] with a format of its own, because the IMU's rows, scaled up by the
    /// measurement exponents, are ~2^6 larger ([`h_buf`]).
    HCam,
}

/// The measurement rows of the IMU (gyro, accelerometer); the camera's follow.
pub const IMU_MEAS_ROWS: usize = 6;

/// The format buffer of row `r` of H~: [`Buf::H`] for the IMU's rows, [`Buf::HCam`] for the
/// camera's. A dot over a row of H~ (M's column r, S's row r) has one product format, so the
/// hardware needs only one more shift per kind of dot.
pub const fn h_buf(r: usize) -> Buf {
    if r < IMU_MEAS_ROWS {
        Buf::H
    } else {
        Buf::HCam
    }
}

impl Buf {
    pub const COUNT: usize = 20;
    /// Every buffer, in index order (`Buf::ALL[i] as usize == i`).
    pub const ALL: [Buf; Buf::COUNT] = [
        Buf::A,
        Buf::Q,
        Buf::H,
        Buf::R,
        Buf::Nu,
        Buf::P,
        Buf::T,
        Buf::M,
        Buf::S,
        Buf::L,
        Buf::InvD,
        Buf::TmpL,
        Buf::G,
        Buf::TmpG,
        Buf::Y,
        Buf::TmpY,
        Buf::K,
        Buf::TmpK,
        Buf::Dx,
        Buf::HCam,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Buf::A => "A",
            Buf::Q => "Q",
            Buf::H => "H",
            Buf::R => "R",
            Buf::Nu => "nu",
            Buf::P => "P",
            Buf::T => "T",
            Buf::M => "M",
            Buf::S => "S",
            Buf::L => "L",
            Buf::InvD => "inv_d",
            Buf::TmpL => "L_num",
            Buf::G => "G",
            Buf::TmpG => "G_num",
            Buf::Y => "y",
            Buf::TmpY => "y_num",
            Buf::K => "K",
            Buf::TmpK => "K_num",
            Buf::Dx => "dx",
            Buf::HCam => "H_cam",
        }
    }
}

/// The covariance update, chosen by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum UpdateForm {
    /// P <- P - G G^T with G = M L^-T: symmetric by construction, no gain matrix formed.
    #[default]
    Symmetric,
    /// P <- P - K M^T with K = M S^-1 (the published (I - K H) P, one triangle).
    Published,
}

/// A failure inside the program (the step's update is skipped; P is left as it was).
#[derive(Debug, Clone, PartialEq)]
pub enum ProgramError {
    /// Cholesky pivot `pivot` (0-based row of S) was not positive in the working precision.
    NotPositiveDefinite { pivot: usize, value: f64 },
}

/// The arithmetic a program runs on. `V` is one stored word.
pub trait Arith {
    type V: Copy + Default + core::fmt::Debug + PartialEq;
    /// Quantises a host value into buffer `buf`'s format.
    fn input(&mut self, buf: Buf, v: f64) -> Self::V;
    /// The real value of a stored word.
    fn value(&self, buf: Buf, v: Self::V) -> f64;
    /// `round_out(addend +/- sum a_i b_i)` with a_i from `a`'s buffer and b_i from `b`'s: one
    /// exact accumulation, one rounding. `subtract` negates the sum of products.
    /// `dst` is the word the result replaces (the destination slot's current content; a
    /// recorder of the program uses it to learn the destination's address).
    fn dot(
        &mut self,
        out: Buf,
        dst: Self::V,
        addend: Option<(Buf, Self::V)>,
        a: Buf,
        b: Buf,
        terms: &[(Self::V, Self::V)],
        subtract: bool,
    ) -> Self::V;
    /// [`Arith::dot`] with the terms handed over as an iterator (what the program calls: no
    /// term list needs to be built). It must return exactly what `dot` returns for the same
    /// terms; the default collects them (at most [`N_STATE`]) and calls `dot`.
    fn dot_iter<I>(&mut self, out: Buf, dst: Self::V, addend: Option<(Buf, Self::V)>, a: Buf, b: Buf, terms: I, subtract: bool) -> Self::V
    where
        I: ExactSizeIterator<Item = (Self::V, Self::V)>,
        Self: Sized,
    {
        let mut list = Terms::new();
        list.extend(terms);
        self.dot(out, dst, addend, a, b, list.as_slice(), subtract)
    }
    /// sqrt(x) into `out`, or None if x is not positive (or the root is zero).
    fn sqrt(&mut self, out: Buf, dst: Self::V, x_buf: Buf, x: Self::V) -> Option<Self::V>;
    /// A reciprocal word: 1 / x for a Cholesky pivot, stored apart from the matrix buffers.
    type R: Copy + Default + core::fmt::Debug + PartialEq;
    /// 1 / x, or None if x is not positive.
    fn recip(&mut self, dst: Self::R, x_buf: Buf, x: Self::V) -> Option<Self::R>;
    /// `round_out(num * inv)`: the multiply by a reciprocal that ends every division.
    fn scale(&mut self, out: Buf, dst: Self::V, num_buf: Buf, num: Self::V, inv: Self::R) -> Self::V;
    /// Runs [`predict`] whole, for an arithmetic with a faster schedule of the same operations
    /// (the datapath's kernels, [`crate::kernels`]): it must leave exactly the memory, counts
    /// and statistics [`dot_by_dot::predict`] leaves. Returns whether it did; the default does
    /// not, and the program then issues the phase's dot products one by one.
    fn predict_phase(&mut self, mem: &mut Memory<Self::V, Self::R>, macs: &mut MacCounts) -> bool {
        let _ = (mem, macs);
        false
    }
    /// [`innovation`] whole, as [`Arith::predict_phase`] ([`dot_by_dot::innovation`]).
    fn innovation_phase(&mut self, mem: &mut Memory<Self::V, Self::R>, rows: usize, macs: &mut MacCounts) -> bool {
        let _ = (mem, rows, macs);
        false
    }
    /// The gate's decision on the S words `s(r, c)` (`c <= r`) and the nu words over `rows`
    /// rows, for an arithmetic whose words are integers (the fixed-point datapath:
    /// [`crate::gate::decide_words`], all integer arithmetic): it must be exactly what
    /// [`crate::gate::decide`] returns on the words' [`Arith::value`]s. `None` (the default):
    /// [`gate_decision`] decides on the values.
    fn gate_decision<S: Fn(usize, usize) -> Self::V>(
        &self,
        s: S,
        nu: &[Self::V; N_MEAS],
        rows: usize,
        th: &crate::gate::Thresholds,
    ) -> Option<crate::gate::Decision>
    where
        Self: Sized,
    {
        let _ = (s, nu, rows, th);
        None
    }
    /// [`finish`] whole, as [`Arith::predict_phase`] ([`dot_by_dot::finish`], the same result
    /// too); `None` (the default): not run.
    fn finish_phase(
        &mut self,
        mem: &mut Memory<Self::V, Self::R>,
        rows: usize,
        form: UpdateForm,
        macs: &mut MacCounts,
    ) -> Option<Result<(), ProgramError>> {
        let _ = (mem, rows, form, macs);
        None
    }
}

/// Static sparsity of A~ = D^-1 (I + Ts Ac) D: for each row, the columns that may be non-zero
/// (eqs. 18-21: Fw and Gq in the quaternion rows, the identity blocks, the diagonal always).
pub const A_STRUCTURE: [&[usize]; N_STATE] = [
    &[0, 1, 2, 3, 4, 5, 6],
    &[0, 1, 2, 3, 4, 5, 6],
    &[0, 1, 2, 3, 4, 5, 6],
    &[0, 1, 2, 3, 4, 5, 6],
    &[4, 7],
    &[5, 8],
    &[6, 9],
    &[7],
    &[8],
    &[9],
    &[10, 13],
    &[11, 14],
    &[12, 15],
    &[13, 16],
    &[14, 17],
    &[15, 18],
    &[16],
    &[17],
    &[18],
    &[19],
    &[20],
    &[21],
    &[22],
    &[23],
    &[24],
];

/// Static sparsity of H~ (C of `ALGORITHM.md` steps 9-10): for each of the 14 rows, the columns
/// that may be non-zero. Gyro rows: omega and b_gyro; accelerometer rows: q, omega, alpha, a and
/// b_acc; camera rows: q and p.
pub const H_STRUCTURE: [&[usize]; N_MEAS] = [
    &[4, 5, 6, 19],
    &[4, 5, 6, 20],
    &[4, 5, 6, 21],
    &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 17, 18, 22],
    &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 17, 18, 23],
    &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 17, 18, 24],
    &[0, 1, 2, 3, 10, 11, 12],
    &[0, 1, 2, 3, 10, 11, 12],
    &[0, 1, 2, 3, 10, 11, 12],
    &[0, 1, 2, 3, 10, 11, 12],
    &[0, 1, 2, 3, 10, 11, 12],
    &[0, 1, 2, 3, 10, 11, 12],
    &[0, 1, 2, 3, 10, 11, 12],
    &[0, 1, 2, 3, 10, 11, 12],
];

/// Operand pairs of one dot product, on the stack (at most 25 terms): [`Arith::dot_iter`]'s
/// default collects its terms here.
struct Terms<V> {
    buf: [(V, V); N_STATE],
    len: usize,
}

impl<V: Copy + Default> Terms<V> {
    fn new() -> Self {
        Terms { buf: [(V::default(), V::default()); N_STATE], len: 0 }
    }
    fn extend(&mut self, it: impl Iterator<Item = (V, V)>) {
        for t in it {
            self.buf[self.len] = t;
            self.len += 1;
        }
    }
    fn as_slice(&self) -> &[(V, V)] {
        &self.buf[..self.len]
    }
}

/// Number of multiply-accumulates of each phase, for the cycle report and the tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MacCounts {
    pub predict: usize,
    pub innovation: usize,
    pub cholesky: usize,
    pub solve: usize,
    pub update: usize,
    pub sqrt: usize,
    pub recip: usize,
}

impl MacCounts {
    pub fn total(&self) -> usize {
        self.predict + self.innovation + self.cholesky + self.solve + self.update
    }
}

/// The coprocessor's memory: every buffer, dense-indexed for simplicity (only the non-zeros
/// and triangles the program touches are meaningful).
#[derive(Debug, Clone)]
pub struct Memory<V, R> {
    /// P~, lower triangle used: `p[i][j]` for j <= i.
    pub p: [[V; N_STATE]; N_STATE],
    pub a: [[V; N_STATE]; N_STATE],
    pub q: [V; N_STATE],
    pub t: [[V; N_STATE]; N_STATE],
    pub h: [[V; N_STATE]; N_MEAS],
    pub r: [V; N_MEAS],
    pub nu: [V; N_MEAS],
    pub m: [[V; N_MEAS]; N_STATE],
    pub s: [[V; N_MEAS]; N_MEAS],
    pub l: [[V; N_MEAS]; N_MEAS],
    pub inv_d: [R; N_MEAS],
    pub g: [[V; N_MEAS]; N_STATE],
    pub y: [V; N_MEAS],
    pub k: [[V; N_MEAS]; N_STATE],
    pub dx: [V; N_STATE],
    /// The datapath's scratch register: the Cholesky's diagonal radicand, consumed by the
    /// pivot's `sqrt`.
    pub tmp: V,
    /// Numerator scratch words: a batch of independent division numerators (a column of G
    /// or K), all computed before their scales, so that no scale waits for the write-back of
    /// its own numerator. (A Cholesky numerator and a y numerator sit in the word their scale
    /// then overwrites.)
    pub num: [V; N_STATE],
}

impl<V: Copy + Default, R: Copy + Default> Default for Memory<V, R> {
    fn default() -> Self {
        let z = V::default();
        Memory {
            p: [[z; N_STATE]; N_STATE],
            a: [[z; N_STATE]; N_STATE],
            q: [z; N_STATE],
            t: [[z; N_STATE]; N_STATE],
            h: [[z; N_STATE]; N_MEAS],
            r: [z; N_MEAS],
            nu: [z; N_MEAS],
            m: [[z; N_MEAS]; N_STATE],
            s: [[z; N_MEAS]; N_MEAS],
            l: [[z; N_MEAS]; N_MEAS],
            inv_d: [R::default(); N_MEAS],
            g: [[z; N_MEAS]; N_STATE],
            y: [z; N_MEAS],
            k: [[z; N_MEAS]; N_STATE],
            dx: [z; N_STATE],
            tmp: z,
            num: [z; N_STATE],
        }
    }
}

impl<V: Copy, R> Memory<V, R> {
    /// `P~[i][j]` read from the lower triangle.
    pub fn p_at(&self, i: usize, j: usize) -> V {
        if j <= i {
            self.p[i][j]
        } else {
            self.p[j][i]
        }
    }

    /// The envelope's clamp on P~ (the fixed engine's and the M3 filter's): every state i in
    /// `past` (one bit each) gets `P~[i][i]` <- `diag(i)` and the rest of row and column i <-
    /// `zero`, in the lower triangle.
    pub fn clamp_p(&mut self, past: u32, diag: impl Fn(usize) -> V, zero: V) {
        for i in (0..N_STATE).filter(|&i| past & (1 << i) != 0) {
            let d = diag(i);
            for j in 0..N_STATE {
                let w = if i == j { d } else { zero };
                if j <= i {
                    self.p[i][j] = w;
                } else {
                    self.p[j][i] = w;
                }
            }
        }
    }
}

/// P~ as a full matrix: `p_at(i, j)` for every i, j.
fn full<V: Copy + Default, R>(mem: &Memory<V, R>) -> [[V; N_STATE]; N_STATE] {
    let mut p = [[V::default(); N_STATE]; N_STATE];
    for i in 0..N_STATE {
        for j in 0..=i {
            p[i][j] = mem.p[i][j];
            p[j][i] = mem.p[i][j];
        }
    }
    p
}

/// Phase 1: P~ <- A~ P~ A~^T + Q~ (A~ and Q~ already in memory): [`dot_by_dot::predict`],
/// or the arithmetic's own schedule of it ([`Arith::predict_phase`]).
pub fn predict<X: Arith>(x: &mut X, mem: &mut Memory<X::V, X::R>, macs: &mut MacCounts) {
    if !x.predict_phase(mem, macs) {
        dot_by_dot::predict(x, mem, macs);
    }
}

/// Phase 2: M = P~ H~^T and S = H~ M + R~ over the first `rows` rows. Nothing else is written.
/// [`dot_by_dot::innovation`], or the arithmetic's own schedule of it
/// ([`Arith::innovation_phase`]).
pub fn innovation<X: Arith>(x: &mut X, mem: &mut Memory<X::V, X::R>, rows: usize, macs: &mut MacCounts) {
    if !x.innovation_phase(mem, rows, macs) {
        dot_by_dot::innovation(x, mem, rows, macs);
    }
}

/// Phases 3-5 after [`innovation`] (and the gate): Cholesky, solves, update. On a Cholesky
/// failure P~ is left unchanged. [`dot_by_dot::finish`], or the arithmetic's own schedule of
/// it ([`Arith::finish_phase`]).
pub fn finish<X: Arith>(x: &mut X, mem: &mut Memory<X::V, X::R>, rows: usize, form: UpdateForm, macs: &mut MacCounts) -> Result<(), ProgramError> {
    match x.finish_phase(mem, rows, form, macs) {
        Some(done) => done,
        None => dot_by_dot::finish(x, mem, rows, form, macs),
    }
}

/// The program's phases dot by dot: the definition of the sequence (the RTL sequencer's, and
/// what every [`Arith`] runs unless it runs a phase whole, bit for bit the same).
pub mod dot_by_dot {
    use super::*;

    /// Phase 1: P~ <- A~ P~ A~^T + Q~ (A~ and Q~ already in memory).
    pub fn predict<X: Arith>(x: &mut X, mem: &mut Memory<X::V, X::R>, macs: &mut MacCounts) {
        let a_s = &A_STRUCTURE;
        // T = A~ P~ (full 25 x 25), with P~ read from a full symmetric copy of its lower triangle
        // (the same words; P~[k][j] = P~[j][k] is read along row j).
        let p = full(mem);
        for i in 0..N_STATE {
            for j in 0..N_STATE {
                let terms = a_s[i].iter().map(|&k| (mem.a[i][k], p[j][k]));
                macs.predict += terms.len();
                mem.t[i][j] = x.dot_iter(Buf::T, mem.t[i][j], None, Buf::A, Buf::P, terms, false);
            }
        }
        // P~ = T A~^T + Q~, lower triangle.
        for i in 0..N_STATE {
            for j in 0..=i {
                let terms = a_s[j].iter().map(|&l| (mem.t[i][l], mem.a[j][l]));
                macs.predict += terms.len();
                let addend = (i == j).then(|| (Buf::Q, mem.q[i]));
                mem.p[i][j] = x.dot_iter(Buf::P, mem.p[i][j], addend, Buf::T, Buf::A, terms, false);
            }
        }
    }

    /// Phase 2: M = P~ H~^T and S = H~ M + R~ over the first `rows` rows. Nothing else is written.
    pub fn innovation<X: Arith>(x: &mut X, mem: &mut Memory<X::V, X::R>, rows: usize, macs: &mut MacCounts) {
        let h_s = &H_STRUCTURE;
        // M = P~ H~^T (P~ from a full symmetric copy, as in predict).
        let p = full(mem);
        for i in 0..N_STATE {
            for (r, cols) in h_s.iter().enumerate().take(rows) {
                let terms = cols.iter().map(|&j| (p[i][j], mem.h[r][j]));
                macs.innovation += terms.len();
                mem.m[i][r] = x.dot_iter(Buf::M, mem.m[i][r], None, Buf::P, h_buf(r), terms, false);
            }
        }
        // S = H~ M + R~, lower triangle.
        for r in 0..rows {
            for c in 0..=r {
                let terms = h_s[r].iter().map(|&j| (mem.h[r][j], mem.m[j][c]));
                macs.innovation += terms.len();
                let addend = (r == c).then(|| (Buf::R, mem.r[r]));
                mem.s[r][c] = x.dot_iter(Buf::S, mem.s[r][c], addend, h_buf(r), Buf::M, terms, false);
            }
        }
    }

    /// Phases 3-5 after [`innovation`] (and the gate): Cholesky, solves, update. On a Cholesky
    /// failure P~ is left unchanged.
    pub fn finish<X: Arith>(
        x: &mut X,
        mem: &mut Memory<X::V, X::R>,
        rows: usize,
        form: UpdateForm,
        macs: &mut MacCounts,
    ) -> Result<(), ProgramError> {
        // Cholesky S = L L^T column by column, with G = M L^-T one column behind it: G's
        // column c needs only L's columns up to c and inv_d[c], so its work fills the waits of
        // column c + 1: a few numerators the wait for the radicand, the rest the square root's
        // (a serial op, which the sequencer issues beside), some scales the reciprocal's and the
        // rest the wait for the next radicand (which reads the column's first scale). Every
        // numerator has a word of its own (L's in place, G's in `num`), so no two live
        // numerators share a word. Both update forms share this part (and its microcode).
        for j in 0..=rows {
            let col = j < rows;
            // The radicand (in TMP, the datapath's scratch register; `mem.tmp` names it).
            let mut d2 = mem.tmp;
            if col {
                let terms = (0..j).map(|k| (mem.l[j][k], mem.l[j][k]));
                macs.cholesky += terms.len();
                d2 = x.dot_iter(Buf::TmpL, mem.tmp, Some((Buf::S, mem.s[j][j])), Buf::L, Buf::L, terms, true);
                // The column's numerators (independent of each other and of the pivot).
                for i in j + 1..rows {
                    let terms = (0..j).map(|k| (mem.l[i][k], mem.l[j][k]));
                    macs.cholesky += terms.len() + 1;
                    mem.l[i][j] = x.dot_iter(Buf::TmpL, mem.l[i][j], Some((Buf::S, mem.s[i][j])), Buf::L, Buf::L, terms, true);
                }
            }
            let fail = |x: &X| ProgramError::NotPositiveDefinite { pivot: j, value: x.value(Buf::TmpL, d2) };
            // A few of G's numerators of the previous column, so that the radicand is written
            // when its square root issues also where the column has few numerators.
            if j > 0 {
                for i in 0..G_NUMS_BEFORE_ROOT {
                    g_numerator(x, mem, i, j - 1, macs);
                }
            }
            // The pivot's square root (a serial op: later ops issue beside it).
            let mut root = None;
            if col {
                let Some(d) = x.sqrt(Buf::L, mem.l[j][j], Buf::TmpL, d2) else { return Err(fail(x)) };
                macs.sqrt += 1;
                mem.l[j][j] = d;
                root = Some(d);
            }
            // G[i][c] = (M[i][c] - sum_{k<c} G[i][k] L[c][k]) / L[c][c] for the previous column
            // c: its 25 numerators, beside the square root.
            if j > 0 {
                for i in G_NUMS_BEFORE_ROOT..N_STATE {
                    g_numerator(x, mem, i, j - 1, macs);
                }
            }
            // The reciprocal, and beside it G's scales of the previous column.
            if let Some(d) = root {
                let Some(inv) = x.recip(mem.inv_d[j], Buf::L, d) else { return Err(fail(x)) };
                macs.recip += 1;
                mem.inv_d[j] = inv;
            }
            if j > 0 {
                for i in 0..G_SCALES_BEFORE_COLUMN {
                    mem.g[i][j - 1] = x.scale(Buf::G, mem.g[i][j - 1], Buf::TmpG, mem.num[i], mem.inv_d[j - 1]);
                }
            }
            // The column's scales (the first is the next radicand's last term), then the rest of
            // G's, so that the next radicand finds it written.
            if col {
                for i in j + 1..rows {
                    mem.l[i][j] = x.scale(Buf::L, mem.l[i][j], Buf::TmpL, mem.l[i][j], mem.inv_d[j]);
                }
            }
            if j > 0 {
                for i in G_SCALES_BEFORE_COLUMN..N_STATE {
                    mem.g[i][j - 1] = x.scale(Buf::G, mem.g[i][j - 1], Buf::TmpG, mem.num[i], mem.inv_d[j - 1]);
                }
            }
        }
        match form {
            UpdateForm::Symmetric => {
                // y = L^-1 nu~, P~ <- P~ - G G^T, dx~ = G y. y is a chain (each element reads the
                // ones before it, through a numerator and a scale); P~'s elements do not need it,
                // so they go between its links: the triangle's rows from the longest, cut into one
                // run a link. dx~ reads all of y, so it is last.
                let links = 2 * rows;
                let n = N_STATE * (N_STATE + 1) / 2;
                let mut p_elems = (0..N_STATE).rev().flat_map(|i| (0..=i).map(move |j| (i, j)));
                let mut run = |x: &mut X, mem: &mut Memory<X::V, X::R>, k: usize, macs: &mut MacCounts| {
                    let len = (k + 1) * n / links - k * n / links;
                    for (i, j) in p_elems.by_ref().take(len) {
                        p_update_symmetric(x, mem, rows, i, j, macs);
                    }
                };
                for c in 0..rows {
                    let terms = (0..c).map(|k| (mem.l[c][k], mem.y[k]));
                    macs.solve += terms.len() + 1;
                    mem.y[c] = x.dot_iter(Buf::TmpY, mem.y[c], Some((Buf::Nu, mem.nu[c])), Buf::L, Buf::Y, terms, true);
                    run(x, mem, 2 * c, macs);
                    mem.y[c] = x.scale(Buf::Y, mem.y[c], Buf::TmpY, mem.y[c], mem.inv_d[c]);
                    run(x, mem, 2 * c + 1, macs);
                }
                // What the runs left (all of the triangle without a measurement row).
                for (i, j) in p_elems {
                    p_update_symmetric(x, mem, rows, i, j, macs);
                }
                for i in 0..N_STATE {
                    let terms = (0..rows).map(|c| (mem.g[i][c], mem.y[c]));
                    macs.update += terms.len();
                    mem.dx[i] = x.dot_iter(Buf::Dx, mem.dx[i], None, Buf::G, Buf::Y, terms, false);
                }
            }
            UpdateForm::Published => {
                // K = G L^-1: K[i][c] = (G[i][c] - sum_{k>c} K[i][k] L[k][c]) / L[c][c], c descending,
                // column by column like G.
                for c in (0..rows).rev() {
                    for i in 0..N_STATE {
                        let terms = (c + 1..rows).map(|k| (mem.k[i][k], mem.l[k][c]));
                        macs.solve += terms.len() + 1;
                        mem.num[i] = x.dot_iter(Buf::TmpK, mem.num[i], Some((Buf::G, mem.g[i][c])), Buf::K, Buf::L, terms, true);
                    }
                    for i in 0..N_STATE {
                        mem.k[i][c] = x.scale(Buf::K, mem.k[i][c], Buf::TmpK, mem.num[i], mem.inv_d[c]);
                    }
                }
                for i in 0..N_STATE {
                    let terms = (0..rows).map(|c| (mem.k[i][c], mem.nu[c]));
                    macs.update += terms.len();
                    mem.dx[i] = x.dot_iter(Buf::Dx, mem.dx[i], None, Buf::K, Buf::Nu, terms, false);
                }
                for i in 0..N_STATE {
                    for j in 0..=i {
                        let terms = (0..rows).map(|c| (mem.k[i][c], mem.m[j][c]));
                        macs.update += terms.len();
                        mem.p[i][j] = x.dot_iter(Buf::P, mem.p[i][j], Some((Buf::P, mem.p[i][j])), Buf::K, Buf::M, terms, true);
                    }
                }
            }
        }
        Ok(())
    }
}

/// How many of G's numerators of a column go before the next pivot's square root, and how
/// many of its scales before the next Cholesky column's scales (the rest after them): the
/// schedule of [`dot_by_dot::finish`], chosen on the cycle model (`qekf cycles`).
const G_NUMS_BEFORE_ROOT: usize = 8;
const G_SCALES_BEFORE_COLUMN: usize = 15;

/// G's numerator `M[i][c] - sum_{k<c} G[i][k] L[c][k]`, into `num[i]`.
fn g_numerator<X: Arith>(x: &mut X, mem: &mut Memory<X::V, X::R>, i: usize, c: usize, macs: &mut MacCounts) {
    let terms = (0..c).map(|k| (mem.g[i][k], mem.l[c][k]));
    macs.solve += terms.len() + 1;
    mem.num[i] = x.dot_iter(Buf::TmpG, mem.num[i], Some((Buf::M, mem.m[i][c])), Buf::G, Buf::L, terms, true);
}

/// `P~[i][j] -= sum_c G[i][c] G[j][c]` (j <= i), the symmetric form's update of P~.
fn p_update_symmetric<X: Arith>(x: &mut X, mem: &mut Memory<X::V, X::R>, rows: usize, i: usize, j: usize, macs: &mut MacCounts) {
    let terms = (0..rows).map(|c| (mem.g[i][c], mem.g[j][c]));
    macs.update += terms.len();
    mem.p[i][j] = x.dot_iter(Buf::P, mem.p[i][j], Some((Buf::P, mem.p[i][j])), Buf::G, Buf::G, terms, true);
}

/// Phases 2-5 on the first `rows` measurement rows (H~, R~, nu~ already in memory). Returns dx~
/// in `mem.dx`. On a Cholesky failure P~ is left unchanged. The same as [`innovation`] and then
/// [`finish`] (the innovation gate runs between the two: [`crate::gate`], [`exclude`]).
pub fn update<X: Arith>(x: &mut X, mem: &mut Memory<X::V, X::R>, rows: usize, form: UpdateForm, macs: &mut MacCounts) -> Result<(), ProgramError> {
    innovation(x, mem, rows, macs);
    finish(x, mem, rows, form, macs)
}

/// Excludes measurement row `r` (of an update over `rows` rows) after [`innovation`], exactly as
/// if its row of H~ and its nu~ had been zero: M's column r and S's row and column r become the
/// words the innovation computes from a zero row (zero, and `S_rr = round(R~_r)`, the same dot
/// with no terms), and nu~_r becomes zero. The gain's column r is then exactly zero, so the row
/// adds no information. The words written are returned in order (for a host that patches the
/// coprocessor's memory with them: [`ExcludedWord`]).
pub fn exclude<X: Arith>(x: &mut X, mem: &mut Memory<X::V, X::R>, rows: usize, r: usize, mut written: impl FnMut(ExcludedWord, X::V)) {
    let zero_m = x.input(Buf::M, 0.0);
    for i in 0..N_STATE {
        mem.m[i][r] = zero_m;
        written(ExcludedWord::M(i, r), zero_m);
    }
    let zero_s = x.input(Buf::S, 0.0);
    for c in 0..rows {
        if c == r {
            let d = x.dot(Buf::S, mem.s[r][r], Some((Buf::R, mem.r[r])), h_buf(r), Buf::M, &[], false);
            mem.s[r][r] = d;
            written(ExcludedWord::S(r, r), d);
        } else {
            let (i, j) = if c < r { (r, c) } else { (c, r) };
            mem.s[i][j] = zero_s;
            written(ExcludedWord::S(i, j), zero_s);
        }
    }
    let zero_nu = x.input(Buf::Nu, 0.0);
    mem.nu[r] = zero_nu;
    written(ExcludedWord::Nu(r), zero_nu);
}

/// The gate between [`innovation`] and [`finish`]: each group's NIS from the
/// values of the S and nu words ([`crate::gate::decide`], or the arithmetic's decision on the
/// words themselves, the same: [`Arith::gate_decision`]), then [`exclude`] on every
/// row of a rejected group (`written` sees each word it writes, for a host that patches a
/// coprocessor's memory with them).
pub fn gate<X: Arith>(
    x: &mut X,
    mem: &mut Memory<X::V, X::R>,
    rows: usize,
    th: &crate::gate::Thresholds,
    written: impl FnMut(ExcludedWord, X::V),
) -> crate::gate::Decision {
    let d = gate_decision(x, |r, c| mem.s[r][c], &mem.nu, rows, th);
    exclude_rejected(x, mem, rows, &d, written);
    d
}

/// [`gate`]'s decision: on the words where the arithmetic decides on them
/// ([`Arith::gate_decision`]), else [`crate::gate::decide`] on their values. `s(r, c)` (for
/// `c <= r`) gives the S words (a host that reads them from a coprocessor may keep them
/// anywhere), `nu` the nu words.
pub fn gate_decision<X: Arith>(
    x: &X,
    s: impl Fn(usize, usize) -> X::V,
    nu: &[X::V; N_MEAS],
    rows: usize,
    th: &crate::gate::Thresholds,
) -> crate::gate::Decision {
    match x.gate_decision(&s, nu, rows, th) {
        Some(d) => d,
        None => crate::gate::decide(th, rows, |r, c| x.value(Buf::S, s(r, c)), |r| x.value(Buf::Nu, nu[r])),
    }
}

/// [`gate`]'s exclusions: [`exclude`] on every row of a group `d` rejected.
pub fn exclude_rejected<X: Arith>(
    x: &mut X,
    mem: &mut Memory<X::V, X::R>,
    rows: usize,
    d: &crate::gate::Decision,
    mut written: impl FnMut(ExcludedWord, X::V),
) {
    for g in d.rejected_groups() {
        for r in g.rows() {
            exclude(x, mem, rows, r, &mut written);
        }
    }
}

/// A word [`exclude`] writes: `M[i][r]`, `S[i][j]` (lower triangle, j <= i) or `nu[r]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExcludedWord {
    M(usize, usize),
    S(usize, usize),
    Nu(usize),
}
