//! The coprocessor's matrix memory: where every buffer of the hot-spot program lives. The
//! microcode compiler, the sequencer (model and RTL) and the M3 driver all address words
//! through this one map.

use core::fmt;

use crate::plan::PlanWords;
use crate::program::{Buf, ExcludedWord, Memory, A_STRUCTURE, H_STRUCTURE, IMU_MEAS_ROWS, N_MEAS, N_STATE};
use crate::qformat::Rounding;

/// A word address in the matrix memory.
pub type Addr = u16;
/// The datapath's scratch register (not in memory): the numerator of a division.
pub const TMP: Addr = u16::MAX;
/// Marks memory slots outside a buffer's structure (never read by the program).
pub const NONE: Addr = u16::MAX - 1;

/// Where each buffer lives in the matrix memory. Triangular buffers (P, S, L) are packed
/// row by row (`i (i + 1) / 2 + j`), A~ and H~ hold only their structural non-zeros.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MemMap {
    pub base: [Addr; Buf::COUNT],
    pub len: [usize; Buf::COUNT],
    /// The numerator scratch words (`Memory::num`, no buffer of their own: each holds the
    /// numerator format of the division it feeds), after the buffers.
    pub num_base: Addr,
    pub words: usize,
}

fn tri(i: usize, j: usize) -> usize {
    i * (i + 1) / 2 + j
}

impl MemMap {
    pub fn new() -> MemMap {
        let nnz_a: usize = A_STRUCTURE.iter().map(|r| r.len()).sum();
        let nnz_h: usize = H_STRUCTURE.iter().map(|r| r.len()).sum();
        let sizes: [(Buf, usize); 15] = [
            // Host-written inputs first, then P (resident), then the program's work buffers.
            (Buf::A, nnz_a),
            (Buf::Q, N_STATE),
            (Buf::H, nnz_h),
            (Buf::R, N_MEAS),
            (Buf::Nu, N_MEAS),
            (Buf::P, tri(N_STATE, 0)),
            (Buf::Dx, N_STATE),
            (Buf::T, N_STATE * N_STATE),
            (Buf::M, N_STATE * N_MEAS),
            (Buf::S, tri(N_MEAS, 0)),
            (Buf::L, tri(N_MEAS, 0)),
            (Buf::InvD, N_MEAS),
            (Buf::G, N_STATE * N_MEAS),
            (Buf::Y, N_MEAS),
            (Buf::K, N_STATE * N_MEAS),
        ];
        let mut base = [NONE; Buf::COUNT];
        let mut len = [0; Buf::COUNT];
        let mut at = 0usize;
        for (b, n) in sizes {
            base[b as usize] = at as Addr;
            len[b as usize] = n;
            at += n;
        }
        MemMap { base, len, num_base: at as Addr, words: at + N_STATE }
    }

    fn at(&self, b: Buf, offset: usize) -> Addr {
        debug_assert!(offset < self.len[b as usize]);
        self.base[b as usize] + offset as Addr
    }

    pub fn p(&self, i: usize, j: usize) -> Addr {
        let (i, j) = if j <= i { (i, j) } else { (j, i) };
        self.at(Buf::P, tri(i, j))
    }

    /// Address of `A~[i][j]`, if (i, j) is in A's structure.
    pub fn a(&self, i: usize, j: usize) -> Option<Addr> {
        let before: usize = A_STRUCTURE[..i].iter().map(|r| r.len()).sum();
        A_STRUCTURE[i].iter().position(|&c| c == j).map(|k| self.at(Buf::A, before + k))
    }

    /// Address of `H~[r][j]`, if (r, j) is in H's structure.
    pub fn h(&self, r: usize, j: usize) -> Option<Addr> {
        let before: usize = H_STRUCTURE[..r].iter().map(|r| r.len()).sum();
        H_STRUCTURE[r].iter().position(|&c| c == j).map(|k| self.at(Buf::H, before + k))
    }

    pub fn vec(&self, b: Buf, i: usize) -> Addr {
        self.at(b, i)
    }

    /// `M[i][r]` (25 x 14, row by row).
    pub fn m(&self, i: usize, r: usize) -> Addr {
        self.at(Buf::M, i * N_MEAS + r)
    }

    /// `S[i][j]` of the lower triangle (either order of the indices).
    pub fn s(&self, i: usize, j: usize) -> Addr {
        let (i, j) = if j <= i { (i, j) } else { (j, i) };
        self.at(Buf::S, tri(i, j))
    }

    /// The word an excluded row's patch writes ([`crate::program::exclude`]).
    pub fn excluded(&self, w: ExcludedWord) -> Addr {
        match w {
            ExcludedWord::M(i, r) => self.m(i, r),
            ExcludedWord::S(i, j) => self.s(i, j),
            ExcludedWord::Nu(r) => self.vec(Buf::Nu, r),
        }
    }

    /// Numerator scratch word `i`.
    pub fn num(&self, i: usize) -> Addr {
        debug_assert!(i < N_STATE);
        self.num_base + i as Addr
    }

    /// Which buffer an address belongs to (`None` for the numerator scratch words).
    pub fn buffer_of(&self, addr: Addr) -> Option<Buf> {
        Buf::ALL.into_iter().find(|&b| {
            let (base, len) = (self.base[b as usize], self.len[b as usize]);
            base != NONE && (addr as usize) >= base as usize && (addr as usize) < base as usize + len
        })
    }

    /// A program memory whose every slot holds its own address.
    pub fn addresses(&self) -> Memory<Addr, Addr> {
        let mut m = Memory::<Addr, Addr>::default();
        for i in 0..N_STATE {
            for j in 0..N_STATE {
                m.p[i][j] = if j <= i { self.p(i, j) } else { NONE };
                m.a[i][j] = self.a(i, j).unwrap_or(NONE);
                m.t[i][j] = self.at(Buf::T, i * N_STATE + j);
            }
            m.q[i] = self.vec(Buf::Q, i);
            m.dx[i] = self.vec(Buf::Dx, i);
            for c in 0..N_MEAS {
                m.m[i][c] = self.m(i, c);
                m.g[i][c] = self.at(Buf::G, i * N_MEAS + c);
                m.k[i][c] = self.at(Buf::K, i * N_MEAS + c);
            }
        }
        for r in 0..N_MEAS {
            for j in 0..N_STATE {
                m.h[r][j] = self.h(r, j).unwrap_or(NONE);
            }
            for c in 0..N_MEAS {
                m.s[r][c] = if c <= r { self.s(r, c) } else { NONE };
                m.l[r][c] = if c <= r { self.at(Buf::L, tri(r, c)) } else { NONE };
            }
            m.r[r] = self.vec(Buf::R, r);
            m.nu[r] = self.vec(Buf::Nu, r);
            m.inv_d[r] = self.vec(Buf::InvD, r);
            m.y[r] = self.vec(Buf::Y, r);
        }
        m.tmp = TMP;
        for (i, n) in m.num.iter_mut().enumerate() {
            *n = self.num(i);
        }
        m
    }
}

impl Default for MemMap {
    fn default() -> Self {
        MemMap::new()
    }
}

// ---------------------------------------------------------------------------------------------
// The host's view, for the C header and the register table
// ---------------------------------------------------------------------------------------------

/// How a host buffer's elements are laid out from its base word.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Order {
    /// The structural non-zeros of A~ in [`A_STRUCTURE`] order (row by row, the listed columns).
    AStructure,
    /// The structural non-zeros of H~ in [`H_STRUCTURE`] order.
    HStructure,
    /// A vector (or a diagonal): element i at base + i.
    Vector,
    /// A packed lower triangle, row by row: (i, j), j <= i, at base + i (i + 1) / 2 + j.
    Lower,
    /// 25 x 14 row by row: (i, r) at base + 14 i + r.
    StateByMeas,
}

impl Order {
    /// One line for the header and the table.
    pub const fn doc(self) -> &'static str {
        match self {
            Order::AStructure => "A~'s structural non-zeros in qekf_core::program::A_STRUCTURE order (row by row; see the _ROW_INIT/_COL_INIT lists)",
            Order::HStructure => "H~'s structural non-zeros in qekf_core::program::H_STRUCTURE order (row by row; see the _ROW_INIT/_COL_INIT lists)",
            Order::Vector => "element i at base + i",
            Order::Lower => "packed lower triangle, row by row: (i, j), j <= i, at base + i (i + 1) / 2 + j",
            Order::StateByMeas => "25 x 14, row by row: (i, r) at base + 14 i + r",
        }
    }
}

/// Who writes or reads a host buffer, and when.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HostBuf {
    pub buf: Buf,
    /// The C macro part: `QEKF_MEM_<NAME>_...`.
    pub name: &'static str,
    pub order: Order,
    pub doc: &'static str,
}

/// Every buffer the host writes or reads, in memory order.
pub const HOST_BUFFERS: [HostBuf; 9] = [
    HostBuf { buf: Buf::A, name: "A", order: Order::AStructure, doc: "host writes before a predict or step: A~ = D^-1 (I + Ts Ac) D" },
    HostBuf { buf: Buf::Q, name: "Q", order: Order::Vector, doc: "host writes before a predict or step: diag Q~" },
    HostBuf { buf: Buf::H, name: "H", order: Order::HStructure, doc: "host writes before an update or step: H~ (rows whitened and scaled as the plan says; the camera's rows in the format of H_cam)" },
    HostBuf { buf: Buf::R, name: "R", order: Order::Vector, doc: "host writes before an update or step: diag R~" },
    HostBuf { buf: Buf::Nu, name: "NU", order: Order::Vector, doc: "host writes before an update or step: nu~ = W (z - h); at the gate pause the host zeroes an excluded row's word" },
    HostBuf { buf: Buf::P, name: "P", order: Order::Lower, doc: "resident covariance P~ = D^-1 P D^-1; host writes P0 once, may read it after a command" },
    HostBuf { buf: Buf::Dx, name: "DX", order: Order::Vector, doc: "host reads after the update: dx~ = D^-1 dx" },
    HostBuf { buf: Buf::M, name: "M", order: Order::StateByMeas, doc: "M = P~ H~^T; at the gate pause the host zeroes an excluded row's column" },
    HostBuf { buf: Buf::S, name: "S", order: Order::Lower, doc: "S = H~ M + R~; host reads it at the gate pause (STATUS.PAUSED); excluding row r writes row and column r (zero, S_rr = R~_r: qekf_core::program::exclude)" },
];

/// (row, column) of each structural non-zero, in memory order.
fn structure_pairs<'a>(s: &'a [&'a [usize]]) -> impl Iterator<Item = (usize, usize)> + 'a {
    s.iter().enumerate().flat_map(|(i, cols)| cols.iter().map(move |&j| (i, j)))
}

fn c_list<T: fmt::Display>(out: &mut impl fmt::Write, name: fmt::Arguments<'_>, items: impl Iterator<Item = T>) -> fmt::Result {
    write!(out, "#define {name} {{")?;
    for (k, v) in items.enumerate() {
        out.write_str(if k == 0 { " " } else { ", " })?;
        write!(out, "{v}")?;
    }
    writeln!(out, " }}")
}

/// The matrix-memory section of the C header (inside the register header's include guard,
/// [`crate::regmap::write_c_header_with`]; ends with a blank line):
/// the dimensions, per host buffer `QEKF_MEM_<B>_BASE` (word index), `_LEN` (words),
/// `_WORD_BITS` and `_FRAC_BITS` (its Q format in `plan`), the structures of A~ and H~ as
/// brace lists, index macros for the packed layouts, and the plan's state scaling.
pub fn write_c_memmap(out: &mut impl fmt::Write, map: &MemMap, plan: &PlanWords) -> fmt::Result {
    writeln!(out, "/* Matrix memory map (qekf_core::memmap) and number formats (the scaling plan hdl/ is")?;
    writeln!(out, " * built for). Word index k is at byte offset QEKF_MEM_WORD_OFFSET(k). A value v of a")?;
    writeln!(out, " * buffer with F fraction bits is the integer round(v * 2^F) in W = QEKF_MEM_<B>_WORD_BITS")?;
    writeln!(out, " * bits (write the low W bits; reads are sign-extended to 32). */")?;
    writeln!(out, "#define QEKF_N_STATE {N_STATE}u")?;
    writeln!(out, "#define QEKF_N_MEAS {N_MEAS}u")?;
    writeln!(out, "#define QEKF_MEM_USED_WORDS {}u", map.words)?;
    writeln!(out, "#define QEKF_MEM_TRI(i, j) ((unsigned)(i) * ((unsigned)(i) + 1u) / 2u + (unsigned)(j))")?;
    writeln!(out, "#define QEKF_MEM_M_INDEX(i, r) ((unsigned)(i) * {N_MEAS}u + (unsigned)(r))")?;
    for h in HOST_BUFFERS {
        let f = plan.format(h.buf);
        writeln!(out)?;
        writeln!(
            out,
            "/* {} ({}): {}. Order: {}. Q format: {} bits, {} fraction bits. */",
            h.name,
            h.buf.name(),
            h.doc,
            h.order.doc(),
            f.word_bits,
            f.frac_bits
        )?;
        writeln!(out, "#define QEKF_MEM_{}_BASE {}u", h.name, map.base[h.buf as usize])?;
        writeln!(out, "#define QEKF_MEM_{}_LEN {}u", h.name, map.len[h.buf as usize])?;
        writeln!(out, "#define QEKF_MEM_{}_WORD_BITS {}u", h.name, f.word_bits)?;
        writeln!(out, "#define QEKF_MEM_{}_FRAC_BITS {}", h.name, f.frac_bits)?;
        if h.buf == Buf::H {
            let c = plan.format(Buf::HCam);
            writeln!(out, "/* H~'s rows r >= QEKF_MEM_H_IMU_ROWS (the camera's) have a format of their own, H_cam. */")?;
            writeln!(out, "#define QEKF_MEM_H_IMU_ROWS {IMU_MEAS_ROWS}u")?;
            writeln!(out, "#define QEKF_MEM_H_CAM_WORD_BITS {}u", c.word_bits)?;
            writeln!(out, "#define QEKF_MEM_H_CAM_FRAC_BITS {}", c.frac_bits)?;
        }
        let s: Option<&[&[usize]]> = match h.order {
            Order::AStructure => Some(&A_STRUCTURE),
            Order::HStructure => Some(&H_STRUCTURE),
            _ => None,
        };
        if let Some(s) = s {
            c_list(out, format_args!("QEKF_MEM_{}_ROW_INIT", h.name), structure_pairs(s).map(|p| p.0))?;
            c_list(out, format_args!("QEKF_MEM_{}_COL_INIT", h.name), structure_pairs(s).map(|p| p.1))?;
        }
    }
    writeln!(out)?;
    writeln!(out, "/* The plan's state scaling D = diag(2^e): x~ = D^-1 x, P~ = D^-1 P D^-1, A~ = D^-1 A D. */")?;
    c_list(out, format_args!("QEKF_PLAN_STATE_EXP_INIT"), plan.state_exp.iter().copied())?;
    writeln!(out, "/* 1: measurement rows whitened by R^-1/2; 0: unscaled. */")?;
    writeln!(out, "#define QEKF_PLAN_WHITEN {}u", plan.whiten as u32)?;
    writeln!(out, "/* Then row r is scaled by 2^-k[r] (R~_rr = 4^-k[r] when whitened): H~ = W C D, nu~ = W (z - h). */")?;
    c_list(out, format_args!("QEKF_PLAN_MEAS_EXP_INIT"), plan.meas_exp.iter().copied())?;
    writeln!(out, "/* 1: round half away from zero; 0: truncate (floor). */")?;
    writeln!(out, "#define QEKF_PLAN_ROUND_NEAREST {}u", matches!(plan.rounding, Rounding::Nearest) as u32)?;
    writeln!(out)
}

/// The matrix-memory section of the register table (Markdown).
pub fn write_markdown_memmap(out: &mut impl fmt::Write, map: &MemMap, plan: &PlanWords) -> fmt::Result {
    writeln!(out, "## Matrix memory (host buffers)")?;
    writeln!(out)?;
    writeln!(out, "Word k is at byte offset `0x1000 + 4 k`. {} words are used ({} states, {} rows). A value v of a buffer with F fraction bits is the integer round(v 2^F) in W bits.", map.words, N_STATE, N_MEAS)?;
    writeln!(out)?;
    writeln!(out, "| buffer | words | length | order | Q format (W, F) | use |")?;
    writeln!(out, "| --- | --- | --- | --- | --- | --- |")?;
    for h in HOST_BUFFERS {
        let (b, n) = (map.base[h.buf as usize] as usize, map.len[h.buf as usize]);
        let f = plan.format(h.buf);
        write!(out, "| {} | {}..{} | {} | {} | ({}, {})", h.name, b, b + n, n, h.order.doc(), f.word_bits, f.frac_bits)?;
        if h.buf == Buf::H {
            let c = plan.format(Buf::HCam);
            write!(out, " rows 0..{IMU_MEAS_ROWS}; ({}, {}) rows {IMU_MEAS_ROWS}..{N_MEAS} (H_cam)", c.word_bits, c.frac_bits)?;
        }
        writeln!(out, " | {} |", h.doc)?;
    }
    writeln!(out)?;
    write!(out, "State scaling exponents e (D = diag(2^e)):")?;
    for e in plan.state_exp {
        write!(out, " {e}")?;
    }
    write!(out, ". Rows whitened: {}, then scaled by 2^-k with k:", if plan.whiten { "yes" } else { "no" })?;
    for k in plan.meas_exp {
        write!(out, " {k}")?;
    }
    writeln!(out, ". Rounding: {:?}.", plan.rounding)
}
