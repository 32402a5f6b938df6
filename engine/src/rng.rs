//! Random streams: every draw comes from a ChaCha stream derived from the run seed and a name.
//!
//! `stream(seed, name)` seeds ChaCha8 from the seed and selects the stream `fnv1a64(name)`, so
//! adding a new consumer of randomness never shifts the draws of another. The samplers use
//! `libm`, a pure-Rust libm, so the same seed gives the same numbers on every platform.

use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

/// 64-bit FNV-1a: a stable hash of a stream name.
pub fn fnv1a64(name: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// The stream `name` of the run seeded with `seed`.
pub fn stream(seed: u64, name: &str) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(fnv1a64(name));
    rng
}

/// A uniform draw in `[0, 1)` with 53 random bits.
/// Draws of one stream taken [`Draws::LEN`] at a time into one cache line.
///
/// The samplers consume a stream only through `next_u64`, so serving those from a buffer
/// filled in order from the stream gives exactly the numbers the stream itself would. In a
/// cell of thousands of machines, a sample then reads this line instead of the generator's
/// state and buffer, which lie on several.
#[derive(Clone, Copy, Debug)]
#[repr(align(64))]
pub(crate) struct Draws {
    buf: [u64; Draws::LEN],
    /// The next unread entry of `buf` (`LEN` when empty).
    pos: usize,
}

impl Default for Draws {
    fn default() -> Self {
        Draws { buf: [0; Draws::LEN], pos: Draws::LEN }
    }
}

impl Draws {
    pub(crate) const LEN: usize = 7;

    /// The draws as a generator that refills from `rng`.
    #[inline]
    pub(crate) fn with<'a>(&'a mut self, rng: &'a mut ChaCha8Rng) -> Buffered<'a> {
        Buffered { draws: self, rng }
    }
}

/// [`Draws`] and the stream that fills them; only `next_u64` may be used (debug-checked).
#[derive(Debug)]
pub(crate) struct Buffered<'a> {
    draws: &'a mut Draws,
    rng: &'a mut ChaCha8Rng,
}

impl RngCore for Buffered<'_> {
    #[inline]
    fn next_u64(&mut self) -> u64 {
        let d = &mut *self.draws;
        if d.pos == Draws::LEN {
            for x in &mut d.buf {
                *x = self.rng.next_u64();
            }
            d.pos = 0;
        }
        d.pos += 1;
        d.buf[d.pos - 1]
    }

    fn next_u32(&mut self) -> u32 {
        debug_assert!(false, "the samplers draw u64s only");
        self.next_u64() as u32
    }

    fn fill_bytes(&mut self, dst: &mut [u8]) {
        debug_assert!(false, "the samplers draw u64s only");
        for chunk in dst.chunks_mut(8) {
            let x = self.next_u64().to_le_bytes();
            chunk.copy_from_slice(&x[..chunk.len()]);
        }
    }
}

#[inline]
pub fn unit_f64(rng: &mut impl RngCore) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A uniform index in `0..n` (`n > 0`), by rejection so it has no modulo bias.
pub fn below(rng: &mut impl RngCore, n: u64) -> u64 {
    debug_assert!(n > 0);
    let zone = u64::MAX - (u64::MAX % n);
    loop {
        let x = rng.next_u64();
        if x < zone {
            return x % n;
        }
    }
}

/// A processing-time distribution; parameters in ticks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Dist {
    Fixed(u64),
    Uniform(f64, f64),
    Triangular(f64, f64, f64),
    /// Normal, truncated at zero by rejection (the mean is never negative, so at least half of
    /// the draws are accepted).
    Normal(f64, f64),
    Exponential(f64),
}

impl Dist {
    /// Whether sampling needs random numbers.
    pub fn is_random(&self) -> bool {
        !matches!(self, Dist::Fixed(_))
    }

    /// Draws a duration in ticks, rounded to the nearest tick.
    pub fn sample(&self, rng: &mut impl RngCore) -> u64 {
        let x = match *self {
            Dist::Fixed(t) => return t,
            Dist::Uniform(a, b) => a + (b - a) * unit_f64(rng),
            Dist::Triangular(a, m, b) => {
                let u = unit_f64(rng);
                if b <= a {
                    a
                } else if u < (m - a) / (b - a) {
                    a + libm::sqrt(u * (b - a) * (m - a))
                } else {
                    b - libm::sqrt((1.0 - u) * (b - a) * (b - m))
                }
            }
            Dist::Normal(mean, sd) => loop {
                let u1 = 1.0 - unit_f64(rng); // (0, 1]
                let u2 = unit_f64(rng);
                let z = libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(std::f64::consts::TAU * u2);
                let x = mean + sd * z;
                if x >= 0.0 {
                    break x;
                }
            },
            Dist::Exponential(mean) => -mean * libm::log(1.0 - unit_f64(rng)),
        };
        x.round().max(0.0) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_independent_and_reproducible() {
        let a: Vec<u64> = (0..4).map(|_| stream(7, "a").next_u64()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(stream(7, "a").next_u64(), stream(7, "b").next_u64());
        assert_ne!(stream(7, "a").next_u64(), stream(8, "a").next_u64());
    }

    #[test]
    fn buffered_draws_are_the_stream_itself() {
        let mut plain = stream(3, "process/M1");
        let (mut rng, mut draws) = (stream(3, "process/M1"), Draws::default());
        for d in [Dist::Uniform(1.0, 9.0), Dist::Normal(5.0, 4.0), Dist::Exponential(2.0)] {
            for _ in 0..50 {
                assert_eq!(d.sample(&mut draws.with(&mut rng)), d.sample(&mut plain));
            }
        }
        assert_eq!(draws.with(&mut rng).next_u64(), plain.next_u64());
    }

    #[test]
    fn samples_stay_in_support() {
        let mut rng = stream(1, "test");
        for _ in 0..10_000 {
            let u = Dist::Uniform(100.0, 200.0).sample(&mut rng);
            assert!((100..=200).contains(&u));
            let t = Dist::Triangular(100.0, 120.0, 200.0).sample(&mut rng);
            assert!((100..=200).contains(&t));
            let _ = Dist::Normal(10.0, 50.0).sample(&mut rng);
            let _ = Dist::Exponential(30.0).sample(&mut rng);
        }
    }

    #[test]
    fn sample_means_match_parameters() {
        let mut rng = stream(2, "mean");
        let n = 20_000;
        let mean =
            |d: Dist, rng: &mut ChaCha8Rng| (0..n).map(|_| d.sample(rng) as f64).sum::<f64>() / n as f64;
        // Expected means: (a+b)/2, (a+m+b)/3, mean, mean; tolerance about 4 standard errors.
        assert!((mean(Dist::Uniform(1000.0, 3000.0), &mut rng) - 2000.0).abs() < 25.0);
        assert!((mean(Dist::Triangular(1000.0, 1500.0, 3500.0), &mut rng) - 2000.0).abs() < 20.0);
        assert!((mean(Dist::Normal(5000.0, 500.0), &mut rng) - 5000.0).abs() < 15.0);
        assert!((mean(Dist::Exponential(2000.0), &mut rng) - 2000.0).abs() < 60.0);
    }
}
