//! A tiny seeded PRNG (xoshiro256** seeded by splitmix64) and Gaussian draws, so the
//! realism noise and the fault bursts are bit-reproducible across runs and platforms
//! (docs/faults.md).
//!
//! The integer generator and the uniform draw use only integer and IEEE-754 arithmetic
//! (+, ×, ÷ and u64 → f64 conversion are correctly rounded everywhere). The normal draw
//! needs ln, sqrt, sin and cos: std's `f64::ln` and `sin_cos` call the platform's C libm,
//! whose last bits differ between platforms and libm versions, so they come from the
//! `libm` crate, a pure-Rust port of musl's libm that gives the same bits everywhere.
//! `tests/rng_reference.rs` pins the streams bit for bit.
//!
//! Also the one seed mixer ([`mix`]: independent streams per index) and the one linear
//! feedback shift register ([`Lfsr`]: maximum-length sequences for the identification
//! excitations).

/// xoshiro256** (Blackman & Vigna), seeded through splitmix64.
#[derive(Debug, Clone)]
pub struct Rng {
    s: [u64; 4],
    spare: Option<f64>,
}

/// The golden-ratio increment of splitmix64.
const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// splitmix64's output function.
fn finalize(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn splitmix64(x: &mut u64) -> u64 {
    *x = x.wrapping_add(GOLDEN);
    finalize(*x)
}

/// A seed for stream `i` of `seed`: splitmix64 of seed and index, so neighbouring indices
/// get unrelated streams (the Monte Carlo samples, one generator each).
pub fn mix(seed: u64, i: u64) -> u64 {
    finalize(seed ^ i.wrapping_mul(GOLDEN))
}

/// Primitive feedback taps (1-based bit positions, 1 = the newest bit) of a Fibonacci LFSR,
/// for orders 2…20 and 31.
fn lfsr_taps(order: u32) -> &'static [u32] {
    const TAPS: [&[u32]; 19] = [
        &[2, 1],
        &[3, 2],
        &[4, 3],
        &[5, 3],
        &[6, 5],
        &[7, 6],
        &[8, 6, 5, 4],
        &[9, 5],
        &[10, 7],
        &[11, 9],
        &[12, 11, 10, 4],
        &[13, 12, 11, 8],
        &[14, 13, 12, 2],
        &[15, 14],
        &[16, 15, 13, 4],
        &[17, 14],
        &[18, 11],
        &[19, 18, 17, 14],
        &[20, 17],
    ];
    match order {
        31 => &[31, 28],
        o => TAPS[(o.clamp(2, 20) - 2) as usize],
    }
}

/// A maximum-length Fibonacci LFSR of `order` bits (2…20, or 31: x³¹ + x²⁸ + 1), shifting
/// right: each step the feedback bit enters at the top and the bottom bit leaves. Its
/// period is 2^order − 1 from any non-zero state.
#[derive(Debug, Clone)]
pub struct Lfsr {
    reg: u32,
    order: u32,
    taps: &'static [u32],
}

impl Lfsr {
    /// The register of `order` bits holding `state` (its low `order` bits; 0 becomes 1).
    pub fn new(order: u32, state: u32) -> Self {
        let order = if order == 31 { 31 } else { order.clamp(2, 20) };
        let reg = state & ((1u32 << order) - 1);
        Self {
            reg: if reg == 0 { 1 } else { reg },
            order,
            taps: lfsr_taps(order),
        }
    }

    /// The sequence's period, 2^order − 1.
    pub fn period(&self) -> usize {
        (1usize << self.order) - 1
    }

    /// One shift: (the bit that leaves, the feedback bit that enters).
    pub fn shift(&mut self) -> (bool, bool) {
        // tap t (1 = newest bit) is bit order − t of the right-shifting register
        let bit = self
            .taps
            .iter()
            .fold(0, |acc, &t| acc ^ ((self.reg >> (self.order - t)) & 1));
        let out = self.reg & 1;
        self.reg = (self.reg >> 1) | (bit << (self.order - 1));
        (out == 1, bit == 1)
    }
}

impl Rng {
    pub fn new(seed: u64) -> Self {
        let mut x = seed;
        Self {
            s: std::array::from_fn(|_| splitmix64(&mut x)),
            spare: None,
        }
    }

    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller, both values used).
    pub fn normal(&mut self) -> f64 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        let (u1, u2) = (self.uniform(), self.uniform());
        let r = libm::sqrt(-2.0 * libm::log(u1));
        let a = 2.0 * std::f64::consts::PI * u2;
        let (s, c) = (libm::sin(a), libm::cos(a));
        self.spare = Some(r * s);
        r * c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_lfsr_has_its_full_period() {
        for order in 2..=20 {
            let mut l = Lfsr::new(order, 1);
            let start = l.reg;
            let period = (1..=(1u64 << order)).find(|_| {
                l.shift();
                l.reg == start
            });
            assert_eq!(period, Some((1u64 << order) - 1), "order {order}");
        }
    }

    #[test]
    fn the_31_bit_lfsr_is_the_left_shifting_x31_x28_register_mirrored() {
        // the left-shifting form: new bit = bit 30 ^ bit 27, entering at bit 0
        let mut left: u32 = 0x1234_5679 & 0x7fff_ffff;
        let mut right = Lfsr::new(31, left.reverse_bits() >> 1);
        for _ in 0..10_000 {
            let bit = ((left >> 30) ^ (left >> 27)) & 1;
            left = ((left << 1) | bit) & 0x7fff_ffff;
            assert_eq!(right.shift().1, bit == 1);
        }
    }

    #[test]
    fn mix_gives_unrelated_neighbouring_seeds() {
        assert_ne!(mix(7, 0), mix(7, 1));
        assert_eq!(mix(7, 3), mix(7, 3));
        // the same finalizer as the generator's seeding
        let mut x = 7u64.wrapping_sub(GOLDEN);
        assert_eq!(splitmix64(&mut x), mix(7, 0));
    }

    #[test]
    fn seeded_and_standard_normal() {
        let (mut a, mut b) = (Rng::new(7), Rng::new(7));
        assert!((0..100).all(|_| a.next_u64() == b.next_u64()));
        let mut r = Rng::new(1);
        let n = 200_000;
        let v: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let mean = v.iter().sum::<f64>() / n as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(
            mean.abs() < 0.01 && (var - 1.0).abs() < 0.01,
            "{mean} {var}"
        );
    }
}
