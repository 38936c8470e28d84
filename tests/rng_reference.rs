//! Reference vectors of the seeded generator (crates/base/src/rng.rs): the realism noise and the fault
//! bursts must be the same bits on every platform and every build (docs/faults.md: same
//! seed → bit-identical lockstep runs).
//!
//! The vectors below were generated once by running this code (x86-64 Linux, libm 0.2.16).
//! Hard-coding results is the point here: this test does not check that the generator is a
//! good one (the unit test in crates/base/src/rng.rs checks mean and variance), it detects any change of
//! the streams across platforms, compilers and versions. Every value is compared bit for bit
//! through `to_bits()`.
//!
//! The integer words and the uniforms only use integer and correctly rounded IEEE-754
//! arithmetic. The normals go through ln, sqrt, sin and cos, taken from the `libm` crate.
//! With std's `f64::ln` and `sin_cos` (glibc on the same machine) 5.8 % of the normals
//! differ in their last bit: the first eight of these seeds happen to agree, the digest of
//! the first 100 000 does not.
use levsim::rng::Rng;

/// The default realism seed, and the fault injector's stream at that seed
/// (crates/faults/src/injector.rs: `seed ^ 0xFA17_5EED`).
const SEEDS: [u64; 2] = [1, 1 ^ 0xFA17_5EED];

const WORDS: [[u64; 8]; 2] = [
    [
        0xb3f2af6d0fc710c5,
        0x853b559647364cea,
        0x92f89756082a4514,
        0x642e1c7bc266a3a7,
        0xb27a48e29a233673,
        0x24c123126ffda722,
        0x123004ef8df510e6,
        0x61954dcc47b1e89d,
    ],
    [
        0xc7a82abaf8532aea,
        0x7e3e5466d8ae7270,
        0x650a6960b18f803e,
        0x3962f438a2e9d327,
        0x6d4c8df69de0eaa6,
        0x97d13c62b2b76cc5,
        0x7c2f4910d8846355,
        0x23a852e853b5e8c6,
    ],
];

const UNIFORM_BITS: [[u64; 8]; 2] = [
    [
        0x3fe67e55eda1f8e2,
        0x3fe0a76ab2c8e6ca,
        0x3fe25f12eac10548,
        0x3fd90b871ef099a9,
        0x3fe64f491c534466,
        0x3fc260918937fed2,
        0x3fb23004ef8df514,
        0x3fd865537311ec7b,
    ],
    [
        0x3fe8f505575f0a66,
        0x3fdf8f9519b62b9d,
        0x3fd9429a582c63e1,
        0x3fccb17a1c5174ea,
        0x3fdb53237da7783b,
        0x3fe2fa278c5656ee,
        0x3fdf0bd244362119,
        0x3fc1d4297429daf6,
    ],
];

/// Eight normals: four Box–Muller pairs, so the cached second value is covered too.
const NORMAL_BITS: [[u64; 8]; 2] = [
    [
        0xbfeaa5d15d61bbdd,
        0xbfbb868742fbcb5e,
        0xbfea277e54872b53,
        0x3fe5457e1365c059,
        0x3fe0d9c8553273dd,
        0x3fe5537099254697,
        0xbffb02898a315cac,
        0x3ff8fd041ec8135c,
    ],
    [
        0xbfe68abe33667e58,
        0x3f9f1e1639798a58,
        0x3fcc34ce12bfd517,
        0x3ff587bec5744678,
        0xbff16899e0986844,
        0xbfe709fae82a3ee2,
        0x3fe8aae26c9cd2f7,
        0x3fed8c25d64fe9b1,
    ],
];

/// Digest of the bits of the first 100 000 normals of each seed.
const NORMAL_DIGEST: [u64; 2] = [0x7e306adf52e4aa28, 0x8b37ae8bd7a3dac0];

fn digest(seed: u64, n: usize) -> u64 {
    let mut r = Rng::new(seed);
    (0..n).fold(0u64, |h, _| {
        (h ^ r.normal().to_bits())
            .rotate_left(5)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
    })
}

#[test]
fn reference_words() {
    for (seed, want) in SEEDS.iter().zip(&WORDS) {
        let mut r = Rng::new(*seed);
        let got: Vec<u64> = (0..8).map(|_| r.next_u64()).collect();
        assert_eq!(got, want, "seed {seed:#x}");
    }
}

#[test]
fn reference_uniforms() {
    for (seed, want) in SEEDS.iter().zip(&UNIFORM_BITS) {
        let mut r = Rng::new(*seed);
        let got: Vec<u64> = (0..8).map(|_| r.uniform().to_bits()).collect();
        assert_eq!(got, want, "seed {seed:#x}");
        // the uniforms are the words' top 53 bits, centred in their cell of (0, 1)
        let mut w = Rng::new(*seed);
        for &bits in want {
            let expect = ((w.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
            assert_eq!(f64::from_bits(bits).to_bits(), expect.to_bits());
        }
    }
}

#[test]
fn reference_normals() {
    for (seed, want) in SEEDS.iter().zip(&NORMAL_BITS) {
        let mut r = Rng::new(*seed);
        let got: Vec<u64> = (0..8).map(|_| r.normal().to_bits()).collect();
        assert_eq!(
            got,
            want,
            "seed {seed:#x}: {:?}",
            got.iter().map(|b| f64::from_bits(*b)).collect::<Vec<_>>()
        );
    }
}

#[test]
fn reference_normal_digest() {
    for (seed, want) in SEEDS.iter().zip(&NORMAL_DIGEST) {
        let got = digest(*seed, 100_000);
        assert_eq!(got, *want, "seed {seed:#x}: digest {got:#018x}");
    }
}
