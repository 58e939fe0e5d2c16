//! Conversions between `i128` and RustHDL's `Bits`/`Signed`, and the two's-complement helpers
//! the hand-written block models use to mimic fixed-width Verilog arithmetic.
//!
//! RustHDL's own `Signed` arithmetic goes through `BigInt` for comparisons (slow), and
//! `Signed::from(i64::MIN)` overflows; the blocks therefore do their arithmetic on `i128`
//! with explicit widths and only convert at the ports.

use rust_hdl::prelude::*;

/// The low `bits` bits of `v`, sign-extended (1 <= bits <= 128): Verilog's truncation of a
/// signed value to `bits` bits.
pub const fn sext(v: i128, bits: u32) -> i128 {
    let unused = 128 - bits;
    (v << unused) >> unused
}

/// The low `bits` bits of `v`, zero-extended (0 <= bits <= 128).
pub const fn zext(v: i128, bits: u32) -> u128 {
    if bits == 0 {
        0
    } else {
        (v as u128) & (u128::MAX >> (128 - bits))
    }
}

/// Whether `v` is representable as a `bits`-bit two's-complement number.
pub const fn fits(v: i128, bits: u32) -> bool {
    sext(v, bits) == v
}

/// An unsigned `Bits<N>` (N <= 128) holding the low N bits of `v`.
pub fn to_bits<const N: usize>(v: u128) -> Bits<N> {
    assert!(N <= 128);
    let v = zext(v as i128, N as u32);
    if N <= 64 {
        Bits::from(v as u64)
    } else {
        // What `v.to_bits()` makes (RustHDL goes through a `BigUint` there), bit by bit.
        long_bits(|i| (v >> i) & 1 == 1)
    }
}

/// A `Bits<N>` wider than RustHDL's short representation (N > 32: an array of N bits) whose
/// bit i is `bit(i)`.
fn long_bits<const N: usize>(bit: impl Fn(usize) -> bool) -> Bits<N> {
    debug_assert!(N > 32);
    Bits::Long(rust_hdl::core::bitvec::BitVec::from(std::array::from_fn::<bool, N, _>(bit)))
}

/// The value of a `Bits<N>` (N <= 128).
/// Bits (least significant first) as hex digits, most significant digit first, at any width
/// (the top digit padded with zeros): a `$readmemh` word.
pub fn hex_lsb_first(bits: &[bool]) -> String {
    (0..bits.len().div_ceil(4))
        .rev()
        .map(|d| {
            let n = (0..4).filter(|&k| bits.get(4 * d + k).copied().unwrap_or(false)).map(|k| 1u32 << k).sum::<u32>();
            char::from_digit(n, 16).expect("a hex digit")
        })
        .collect()
}

pub fn from_bits<const N: usize>(b: Bits<N>) -> u128 {
    b.to_u128()
}

/// A `Signed<N>` (N <= 128) holding the low N bits of `v`.
pub fn to_signed<const N: usize>(v: i128) -> Signed<N> {
    signed_cast(to_bits::<N>(v as u128))
}

/// The value of a `Signed<N>` (N <= 128).
pub fn from_signed<const N: usize>(s: Signed<N>) -> i128 {
    sext(s.inner().to_u128() as i128, N as u32)
}

/// Field `j` (W bits at `[jW + W - 1 : jW]`) of a packed `Bits<N>` of any width.
pub fn field<const N: usize, const W: usize>(b: &Bits<N>, j: usize) -> u128 {
    match b {
        Bits::Short(_) => (b.to_u128() >> (j * W)) & (u128::MAX >> (128 - W)),
        // Only the field's W bits (a shift of the whole array, or `to_u128`, visits all N).
        // (Bits past N read 0, as they do through the shift.)
        Bits::Long(_) => (0..W.min(128)).filter(|i| j * W + i < N).fold(0u128, |v, i| v | (b.get_bit(j * W + i) as u128) << i),
    }
}

/// `Bits<N>` (any width) packing `fields` of `w` bits each, field j at `[jw + w - 1 : jw]`
/// (each field's value must fit w bits).
pub fn pack<const N: usize>(fields: impl IntoIterator<Item = u128>, w: usize) -> Bits<N> {
    if N <= 128 {
        to_bits(fields.into_iter().enumerate().fold(0u128, |v, (j, f)| v | f << (j * w)))
    } else {
        // The OR of the fields shifted into place, as a `BigUint` would make it (a bit past N
        // panics, as converting that `BigUint` does), without the `BigUint`.
        let mut a = [false; N];
        for (j, f) in fields.into_iter().enumerate() {
            let (mut f, mut k) = (f, j * w);
            while f != 0 {
                if f & 1 == 1 {
                    assert!(k < N, "pack: field {j} does not fit Bits<{N}>");
                    a[k] = true;
                }
                f >>= 1;
                k += 1;
            }
        }
        Bits::Long(rust_hdl::core::bitvec::BitVec::from(a))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// RustHDL's short `Bits` (N <= 32) shift natively in the patched rust-hdl-core
    /// (`vendor/rust-hdl-core`, where 0.46.0 went through a `BigUint`): the same values.
    #[test]
    fn short_shifts() {
        fn check<const N: usize>() {
            let mask = (1u128 << N) - 1;
            for x in [0u128, 1, 0x5A5A_5A5A & mask, mask, mask >> 1, 1 << (N - 1)] {
                let b: Bits<N> = (x as u64).into();
                for r in [0u64, 1, 2, 5, N as u64 - 1, N as u64, 31, 32, 33, 64, 127, 128, 200] {
                    let (shr, shl) = if r >= 128 { (0, 0) } else { (x >> r, (x << r) & mask) };
                    assert_eq!(((b >> r).to_u64() as u128, (b << r).to_u64() as u128), (shr, shl), "N = {N}, x = {x:#x}, r = {r}");
                }
                assert_eq!(b.get_bits::<3>(1).to_u64() as u128, (x >> 1) & 7);
            }
        }
        check::<1>();
        check::<2>();
        check::<7>();
        check::<15>();
        check::<31>();
        check::<32>();
    }

    #[test]
    fn round_trips() {
        for v in [0i128, 1, -1, 5, -5, i64::MIN as i128, i64::MAX as i128] {
            assert_eq!(from_signed::<64>(to_signed::<64>(v)), v);
            assert_eq!(from_signed::<100>(to_signed::<100>(v)), v);
        }
        assert_eq!(from_signed::<24>(to_signed::<24>(-(1 << 23))), -(1 << 23));
        assert_eq!(from_signed::<24>(to_signed::<24>(1 << 23)), -(1 << 23));
        assert_eq!(from_bits::<7>(to_bits::<7>(200)), 200 - 128);
        assert!(fits(-128, 8) && !fits(128, 8) && fits(127, 8));
        // Packing, narrow and wide.
        let words = [5u128, 0x3FF_FFFF, 0, 1, 0x2AA_AAAA, 7, 9, 0x155_5555];
        let narrow: Bits<104> = pack(words[..4].iter().copied(), 26);
        let wide: Bits<208> = pack(words.iter().copied(), 26);
        // The same bits as RustHDL's own conversions (through a `BigUint`).
        let big = words.iter().enumerate().fold(num_bigint::BigUint::default(), |v, (j, &f)| v | num_bigint::BigUint::from(f) << (j * 26));
        assert_eq!(wide, Bits::<208>::from(big));
        for v in [0u128, 1, 0xDEAD_BEEF_CAFE_BABE_1234_5678_9ABC_DEF0, u128::MAX] {
            assert_eq!(to_bits::<100>(v), (v & ((1u128 << 100) - 1)).to_bits::<100>());
            assert_eq!(to_bits::<128>(v), v.to_bits::<128>());
            assert_eq!(to_bits::<108>(v), (v & ((1u128 << 108) - 1)).to_bits::<108>());
            assert_eq!(from_bits(to_bits::<128>(v)), v);
        }
        for (j, &w) in words.iter().enumerate() {
            assert_eq!(field::<208, 26>(&wide, j), w);
            assert_eq!(field::<208, 26>(&wide, j), wide.get_bits::<26>(j * 26).to_u128());
            if j < 4 {
                assert_eq!(field::<104, 26>(&narrow, j), w);
            }
        }
    }
}
