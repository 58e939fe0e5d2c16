//! The ROM executor ([`RomExecutor`]): the decoded ops run with the lane's integer semantics,
//! what the sequencer computes op by op (no timing), saturations and overflows counted as the
//! RTL counts them.

use qekf_core::qformat::{self, Overflow, QFormat, Rounding};

use super::encode::UcodeImage;
use super::format::{Command, First, RomOp, EXP_SLOTS, FOLD_FIELD, TMP_FIELD};

/// Why the ROM executor stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExecError {
    NotPositiveDefinite {
        pivot: u32,
    },
    BadAddress(u32),
    /// The ROM does not decode.
    BadRom,
}

/// The ROM executed with the lane's integer semantics: what the sequencer computes, op by op
/// (no timing). Saturation and overflow counts as the RTL counts them.
#[derive(Debug, Clone)]
pub struct RomExecutor {
    pub mem: Vec<i64>,
    pub tmp: i64,
    /// Bit length of each slot's pivot (the exponent file).
    pub exp: [u32; EXP_SLOTS],
    pub saturations: u64,
    pub acc_overflows: u64,
}

impl RomExecutor {
    pub fn new(words: usize) -> RomExecutor {
        RomExecutor { mem: vec![0; words], tmp: 0, exp: [0; EXP_SLOTS], saturations: 0, acc_overflows: 0 }
    }

    fn read(&self, a: u32) -> Result<i64, ExecError> {
        if a == TMP_FIELD {
            return Ok(self.tmp);
        }
        self.mem.get(a as usize).copied().ok_or(ExecError::BadAddress(a))
    }

    fn write(&mut self, a: u32, v: i64) -> Result<(), ExecError> {
        if a == TMP_FIELD {
            self.tmp = v;
            return Ok(());
        }
        *self.mem.get_mut(a as usize).ok_or(ExecError::BadAddress(a))? = v;
        Ok(())
    }

    /// The exact sum of the pairs' products (a folded addend's pair, `b` = [`FOLD_FIELD`]:
    /// the addend times the dot's constant `fold`).
    fn products(&self, pairs: &[(u32, u32)], fold: Option<i64>) -> Result<i128, ExecError> {
        pairs.iter().try_fold(0i128, |s, &(a, b)| {
            let bv = match (b, fold) {
                (FOLD_FIELD, Some(k)) => k,
                (FOLD_FIELD, None) => return Err(ExecError::BadRom),
                _ => self.read(b)?,
            };
            Ok(s + qformat::mul_exact(self.read(a)?, bv))
        })
    }

    /// Runs `cmd` to completion or to its first failing pivot.
    pub fn run(&mut self, image: &UcodeImage, cmd: Command) -> Result<(), ExecError> {
        let w = image.word_bits;
        let word = QFormat { word_bits: w, frac_bits: 0 };
        let a_bits = image.acc_bits;
        let ops = image.decode(cmd).map_err(|_| ExecError::BadRom)?;
        for op in &ops {
            match op {
                RomOp::Dot { first, subtract, shape, dst, reads, .. } => {
                    // One accumulator operation per lane command: the exact sum of its
                    // pairs' products.
                    let (psh, ash, rsh) = image.dot_shifts(*shape);
                    let fold = image.fold_const(*shape, *subtract);
                    let mut acc = qformat::Accumulator::new(a_bits, 0);
                    let mut it = reads.iter();
                    match first {
                        First::Clear => acc.clear(),
                        First::Load | First::LoadDst => {
                            let &[(a, _)] = it.next().ok_or(ExecError::BadRom)?.as_slice() else {
                                return Err(ExecError::BadRom);
                            };
                            acc.load((self.read(a)? as i128) << ash);
                        }
                        First::Mul => {
                            // A subtracted dot's first `Mul` is the negated one (a folded addend).
                            let p = self.products(it.next().ok_or(ExecError::BadRom)?, fold)? << psh;
                            acc.load(if *subtract { -p } else { p });
                        }
                    }
                    for pairs in it {
                        let p = self.products(pairs, fold)? << psh;
                        acc.add(if *subtract { -p } else { p });
                    }
                    self.write_back(&acc, rsh, word, image.rounding, *dst)?;
                }
                RomOp::Scale { slot, shape, dst, num, inv } => {
                    let (psh, rsh) = image.scale_shifts(*shape, self.exp[*slot as usize]);
                    let mut acc = qformat::Accumulator::new(a_bits, 0);
                    acc.load(qformat::mul_exact(self.read(*num)?, self.read(*inv)?) << psh);
                    self.write_back(&acc, rsh, word, image.rounding, *dst)?;
                }
                RomOp::Sqrt { pivot, shape, dst, x } => {
                    let e = image.sqrt_e(*shape);
                    let xv = self.read(*x)?;
                    // e = 2 F_out - F_x with F_out = 0.
                    let x_fmt = QFormat { word_bits: w, frac_bits: -e };
                    let out = QFormat { word_bits: w, frac_bits: 0 };
                    match qformat::sqrt_nonrestoring(xv, x_fmt, out) {
                        Ok(r) if r > 0 && xv > 0 => self.write(*dst, r)?,
                        Err(qformat::FormatError::Overflow) => {
                            self.saturations += 1;
                            self.write(*dst, out.max_raw())?;
                        }
                        _ => return Err(ExecError::NotPositiveDefinite { pivot: *pivot }),
                    }
                }
                RomOp::Recip { slot, dst, x } => {
                    let xv = self.read(*x)?;
                    if xv <= 0 {
                        return Err(ExecError::NotPositiveDefinite { pivot: *slot });
                    }
                    let b = 64 - xv.leading_zeros();
                    // e = F_x + F_out = 2W - 3 - lzc = W - 3 + b, with F_x = 0.
                    let e = w as i32 - 3 + b as i32;
                    let q = qformat::recip_restoring(xv, word, QFormat { word_bits: w, frac_bits: e })
                        .map_err(|_| ExecError::NotPositiveDefinite { pivot: *slot })?;
                    self.exp[*slot as usize] = b;
                    self.write(*dst, q)?;
                }
            }
        }
        Ok(())
    }

    /// The lane's write-back: one requantize of the accumulator (saturating), the flags, the
    /// word.
    fn write_back(&mut self, acc: &qformat::Accumulator, rshift: u32, word: QFormat, rounding: Rounding, dst: u32) -> Result<(), ExecError> {
        let (y, sat) = qformat::requantize(acc.value(), rshift as i32, word, rounding, Overflow::Saturate);
        self.flags(sat, acc.overflowed());
        self.write(dst, y)
    }

    fn flags(&mut self, sat: bool, acc_ovf: bool) {
        if acc_ovf {
            self.acc_overflows += 1;
        } else if sat {
            self.saturations += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use qekf_core::program::{Buf, N_MEAS, N_STATE};
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    use super::*;
    use crate::hw::ucode::test_plan::plan;
    use crate::qmodel::microcode::MemMap;
    use crate::qmodel::ScalingPlan;

    /// Random words; for an update a positive-definite P and S, so that it runs to the end.
    fn random_memory(rng: &mut StdRng, plan: &ScalingPlan, for_update: bool) -> Vec<i64> {
        let map = MemMap::new();
        let w = plan.word_bits;
        let mut mem: Vec<i64> = (0..map.words).map(|_| rng.gen_range(-(1i64 << (w - 6))..(1 << (w - 6)))).collect();
        if for_update {
            let put = |mem: &mut Vec<i64>, b: Buf, a: u16, v: f64| {
                mem[a as usize] = plan.formats[b as usize].from_f64(v, Rounding::Nearest).unwrap().0;
            };
            for i in 0..N_STATE {
                for j in 0..=i {
                    let v = if i == j { rng.gen_range(0.2..1.0) } else { rng.gen_range(-0.01..0.01) };
                    put(&mut mem, Buf::P, map.p(i, j), v);
                }
            }
            for r in 0..N_MEAS {
                for j in 0..N_STATE {
                    if let Some(a) = map.h(r, j) {
                        put(&mut mem, qekf_core::program::h_buf(r), a, rng.gen_range(-0.5..0.5));
                    }
                }
                put(&mut mem, Buf::R, map.vec(Buf::R, r), rng.gen_range(0.5..1.5));
                put(&mut mem, Buf::Nu, map.vec(Buf::Nu, r), rng.gen_range(-1.0..1.0));
            }
        }
        mem
    }

    #[test]
    fn the_executor_at_l_lanes_equals_the_one_lane_executor_word_for_word() {
        let mut rng = StdRng::seed_from_u64(24);
        for w in [16, 26] {
            let plan = plan(w);
            let one = UcodeImage::for_plan(&plan, 1).unwrap();
            let more: Vec<UcodeImage> = [2, 4].map(|l| UcodeImage::for_plan(&plan, l).unwrap()).into();
            for round in 0..2 {
                for c in Command::ALL {
                    // Round 1 is noise throughout (an update fails at some pivot).
                    let mem = random_memory(&mut rng, &plan, c != Command::Predict && round == 0);
                    let mut ex1 = RomExecutor::new(mem.len());
                    ex1.mem = mem.clone();
                    let r1 = ex1.run(&one, c);
                    if round == 0 && w == 26 {
                        assert_eq!(r1, Ok(()), "{c:?}");
                    }
                    for img in &more {
                        let mut ex = RomExecutor::new(mem.len());
                        ex.mem = mem.clone();
                        let r = ex.run(img, c);
                        let what = format!("W = {w}, L = {}, {c:?}, round {round}", img.lanes);
                        assert_eq!(r, r1, "{what}");
                        assert!(ex.mem == ex1.mem && ex.tmp == ex1.tmp && ex.exp == ex1.exp, "{what}: memories differ");
                        assert_eq!((ex.saturations, ex.acc_overflows), (ex1.saturations, ex1.acc_overflows), "{what}");
                    }
                }
            }
        }
    }
}
