//! The coprocessor's matrix memory: where every buffer of the hot-spot program lives. The
//! microcode compiler, the sequencer (model and RTL) and the M3 driver all address words
//! through this one map.

use crate::program::{Buf, ExcludedWord, Memory, A_STRUCTURE, H_STRUCTURE, N_MEAS, N_STATE};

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

    /// Address of A~[i][j], if (i, j) is in A's structure.
    pub fn a(&self, i: usize, j: usize) -> Option<Addr> {
        let before: usize = A_STRUCTURE[..i].iter().map(|r| r.len()).sum();
        A_STRUCTURE[i].iter().position(|&c| c == j).map(|k| self.at(Buf::A, before + k))
    }

    /// Address of H~[r][j], if (r, j) is in H's structure.
    pub fn h(&self, r: usize, j: usize) -> Option<Addr> {
        let before: usize = H_STRUCTURE[..r].iter().map(|r| r.len()).sum();
        H_STRUCTURE[r].iter().position(|&c| c == j).map(|k| self.at(Buf::H, before + k))
    }

    pub fn vec(&self, b: Buf, i: usize) -> Addr {
        self.at(b, i)
    }

    /// M[i][r] (25 x 14, row by row).
    pub fn m(&self, i: usize, r: usize) -> Addr {
        self.at(Buf::M, i * N_MEAS + r)
    }

    /// S[i][j] of the lower triangle (either order of the indices).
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

