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
        v.to_bits()
    }
}

/// The value of a `Bits<N>` (N <= 128).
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
    if N <= 128 {
        (b.to_u128() >> (j * W)) & (u128::MAX >> (128 - W))
    } else {
        b.get_bits::<W>(j * W).to_u128()
    }
}

/// `Bits<N>` (any width) packing `fields` of `w` bits each, field j at `[jw + w - 1 : jw]`
/// (each field's value must fit w bits).
pub fn pack<const N: usize>(fields: impl IntoIterator<Item = u128>, w: usize) -> Bits<N> {
    if N <= 128 {
        to_bits(fields.into_iter().enumerate().fold(0u128, |v, (j, f)| v | f << (j * w)))
    } else {
        let v = fields
            .into_iter()
            .enumerate()
            .fold(num_bigint::BigUint::default(), |v, (j, f)| v | num_bigint::BigUint::from(f) << (j * w));
        Bits::from(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        for (j, &w) in words.iter().enumerate() {
            assert_eq!(field::<208, 26>(&wide, j), w);
            if j < 4 {
                assert_eq!(field::<104, 26>(&narrow, j), w);
            }
        }
    }
}
