//! `tanh` on `f32` as fdlibm computes it (`s_tanhf.c` over `s_expm1f.c`, the code that glibc up
//! to 2.40 ships as `tanhf` and `expm1f`): the same `f32` operations in the same order, so the
//! same bits as that `tanhf` for every input, checked over all 2³² inputs by
//! `examples/tanh_exhaustive.rs` and on a sample in the tests.
//!
//! Why: the hidden layers' `tanh` was about 40 % of a training step, nearly all of it the call
//! through the dynamic linker's table into libm and the branches of its entry; this one is
//! inlined into the layer's loop. And training (acting, the actor-critic update and the ICM's,
//! all on plain numbers) no longer depends on the platform's libm: newer glibc releases have a
//! correctly rounded `tanhf`, which rounds some inputs differently, and other platforms have
//! their own. Only the tensor versions the tests compare with call libm's (candle's `tanh`),
//! which is why those tests expect glibc up to 2.40.
//!
//! Rust never contracts `a * b + c` into a fused multiply-add, so each operation below rounds
//! exactly as the C code's does when compiled without contraction (as glibc's generic `f32`
//! code is; its `expm1f` and `tanhf` have no FMA variant on x86-64).

/// `f32::from_bits`, for the constants: their exact values, as fdlibm's hex comments give them.
const fn f(bits: u32) -> f32 {
    f32::from_bits(bits)
}

const ONE: f32 = 1.0;
const TWO: f32 = 2.0;
const TINY: f32 = 1.0e-30;
const HUGE: f32 = 1.0e30;
/// 8.8721679688e+01
const O_THRESHOLD: f32 = f(0x42b1_7180);
/// ln 2's high part, 6.9313812256e-01
const LN2_HI: f32 = f(0x3f31_7180);
/// ln 2's low part, 9.0580006145e-06
const LN2_LO: f32 = f(0x3717_f7d1);
/// 1 / ln 2, 1.4426950216e+00
const INV_LN2: f32 = f(0x3fb8_aa3b);
// The scaled coefficients of the rational approximation of expm1.
const Q1: f32 = f(0xbd08_8889);
const Q2: f32 = f(0x3ad0_0d01);
const Q3: f32 = f(0xb8a6_70cd);
const Q4: f32 = f(0x3686_7e54);
const Q5: f32 = f(0xb457_edbb);

/// fdlibm's `expm1f`: `e^x − 1`.
#[inline]
fn expm1(x: f32) -> f32 {
    let mut x = x;
    let hx_signed = x.to_bits();
    let negative = hx_signed & 0x8000_0000 != 0;
    let hx = hx_signed & 0x7fff_ffff;

    // Huge and non-finite arguments.
    if hx >= 0x4195_b844 {
        // |x| ≥ 27·ln 2
        if hx >= 0x42b1_7218 {
            // |x| ≥ 88.721…
            if hx > 0x7f80_0000 {
                return x + x; // NaN
            }
            if hx == 0x7f80_0000 {
                return if negative { -1.0 } else { x };
            }
            if x > O_THRESHOLD {
                return HUGE * HUGE; // overflow
            }
        }
        if negative {
            // x < −27·ln 2: −1 (inexact)
            return TINY - ONE;
        }
    }

    // Argument reduction.
    let k: i32;
    let mut c = 0.0f32;
    if hx > 0x3eb1_7218 {
        // |x| > ln 2 / 2
        let (hi, lo);
        if hx < 0x3f85_1592 {
            // and |x| < 1.5·ln 2
            if !negative {
                hi = x - LN2_HI;
                lo = LN2_LO;
                k = 1;
            } else {
                hi = x + LN2_HI;
                lo = -LN2_LO;
                k = -1;
            }
        } else {
            // C's float-to-int conversion truncates, as `as` does in range.
            k = (INV_LN2 * x + if negative { -0.5 } else { 0.5 }) as i32;
            let t = k as f32;
            hi = x - t * LN2_HI; // exact here
            lo = t * LN2_LO;
        }
        x = hi - lo;
        c = (hi - x) - lo;
    } else if hx < 0x3300_0000 {
        // |x| < 2⁻²⁵: x itself (inexact unless 0)
        let t = HUGE + x;
        return x - (t - HUGE);
    } else {
        k = 0;
    }

    // x is now in the primary range.
    let hfx = 0.5 * x;
    let hxs = x * hfx;
    let r1 = ONE + hxs * (Q1 + hxs * (Q2 + hxs * (Q3 + hxs * (Q4 + hxs * Q5))));
    let t = 3.0 - r1 * hfx;
    let mut e = hxs * ((r1 - t) / (6.0 - x * t));
    if k == 0 {
        return x - (x * e - hxs); // c is 0
    }
    e = x * (e - c) - c;
    e -= hxs;
    if k == -1 {
        return 0.5 * (x - e) - 0.5;
    }
    if k == 1 {
        return if x < -0.25 { -2.0 * (e - (x + 0.5)) } else { ONE + 2.0 * (x - e) };
    }
    if k <= -2 || k > 56 {
        // exp(x) − 1 is exp(x) here
        let y = ONE - (e - x);
        let y = f32::from_bits(y.to_bits().wrapping_add((k << 23) as u32));
        return y - ONE;
    }
    if k < 23 {
        let t = f32::from_bits((0x3f80_0000 - (0x0100_0000 >> k)) as u32); // 1 − 2⁻ᵏ
        let y = t - (e - x);
        f32::from_bits(y.to_bits().wrapping_add((k << 23) as u32))
    } else {
        let t = f32::from_bits(((0x7f - k) << 23) as u32); // 2⁻ᵏ
        let mut y = x - (e + t);
        y += ONE;
        f32::from_bits(y.to_bits().wrapping_add((k << 23) as u32))
    }
}

/// fdlibm's `tanhf`: the same bits as glibc 2.36's `tanhf` (and so as `f32::tanh` there) for
/// every input.
#[inline]
pub fn tanh(x: f32) -> f32 {
    let jx = x.to_bits();
    let ix = jx & 0x7fff_ffff;
    let negative = jx & 0x8000_0000 != 0;

    // ±inf and NaN.
    if ix >= 0x7f80_0000 {
        return if negative { ONE / x - ONE } else { ONE / x + ONE };
    }

    let z = if ix < 0x41b0_0000 {
        // |x| < 22
        if ix == 0 {
            return x; // ±0
        }
        if ix < 0x2400_0000 {
            // |x| < 2⁻⁵⁵: tanh(x) = x (inexact)
            return x * (ONE + x);
        }
        if ix >= 0x3f80_0000 {
            // |x| ≥ 1
            let t = expm1(TWO * x.abs());
            ONE - TWO / (t + TWO)
        } else {
            let t = expm1(-TWO * x.abs());
            -t / (t + TWO)
        }
    } else {
        // |x| ≥ 22: ±1 (inexact)
        ONE - TINY
    };
    if negative {
        -z
    } else {
        z
    }
}

/// `y` rounded toward zero, as C's conversion to `int` does, for `|y| < 2²²`, with float and
/// integer operations that run on vector lanes (`as i32` saturates, which the compiler does one
/// lane at a time): adding `1.5·2²³` rounds `y` to the nearest integer, exactly, which is put
/// back one toward zero where it went away from it; that integer is then the low bits of the
/// sum's representation.
#[inline(always)]
fn truncate(y: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5·2²³
    let nearest = (y + MAGIC) - MAGIC;
    let toward_zero = if nearest.abs() > y.abs() {
        if y < 0.0 {
            nearest + 1.0
        } else {
            nearest - 1.0
        }
    } else {
        nearest
    };
    (toward_zero + MAGIC).to_bits().wrapping_sub(MAGIC.to_bits()) as i32
}

/// `expm1` with every branch of the reduction and of the reconstruction turned into a choice
/// of values, so that a loop of it runs on vector lanes: the same operations as [`expm1`], and
/// the same bits, for the arguments that [`tanh_argument`] gives for `2⁻²⁶ ≤ |x| < 22`:
/// `−2 < x ≤ −2⁻²⁵` and `2 ≤ x < 44` (so never `k = 1`, nor the tiny path).
///
/// Where `expm1` reduces only beyond `ln 2 / 2`, this reduces everywhere with `k = 0` inside:
/// `x − 0·ln2_hi` is `x` and the correction `c` is 0, so the `k = 0` reconstruction sees the
/// numbers it would have seen. For `k = −1`, `x − (−1)·ln2_hi` is `x + ln2_hi` exactly, as the
/// scalar code writes it. `1 − 2⁻ᵏ`, which the scalar code builds from bits, is exact in `f32`
/// for the `k < 23` that use it. The three reconstructions that add `k` to the exponent share
/// that addition.
#[inline(always)]
fn expm1_branchless(x: f32) -> f32 {
    let bits = x.to_bits();
    let hx = bits & 0x7fff_ffff;
    let negative = bits >> 31 != 0;
    let k_far = truncate(INV_LN2 * x + if negative { -0.5 } else { 0.5 });
    let k = if hx <= 0x3eb1_7218 {
        0
    } else if hx < 0x3f85_1592 {
        -1
    } else {
        k_far
    };
    let t = k as f32;
    let hi = x - t * LN2_HI;
    let lo = t * LN2_LO;
    let x = hi - lo;
    let c = (hi - x) - lo;

    let hfx = 0.5 * x;
    let hxs = x * hfx;
    let r1 = ONE + hxs * (Q1 + hxs * (Q2 + hxs * (Q3 + hxs * (Q4 + hxs * Q5))));
    let t = 3.0 - r1 * hfx;
    let e = hxs * ((r1 - t) / (6.0 - x * t));
    let k0 = x - (x * e - hxs);
    let e = x * (e - c) - c;
    let e = e - hxs;
    let k_minus_1 = 0.5 * (x - e) - 0.5;
    // k ≤ −2 or k > 56: `1 − (e − x)`, scaled, minus 1; k < 23: `(1 − 2⁻ᵏ) − (e − x)`, scaled;
    // else `(x − (e + 2⁻ᵏ)) + 1`, scaled.
    let far = k <= -2 || k > 56;
    let two_to_minus_k = f32::from_bits(((0x7f - k) << 23) as u32);
    let unscaled = if far || k < 23 {
        (if far { ONE } else { ONE - two_to_minus_k }) - (e - x)
    } else {
        (x - (e + two_to_minus_k)) + ONE
    };
    let scaled = f32::from_bits(unscaled.to_bits().wrapping_add((k << 23) as u32));
    if k == 0 {
        k0
    } else if k == -1 {
        k_minus_1
    } else if far {
        scaled - ONE
    } else {
        scaled
    }
}

/// The argument `tanh(x)` passes to `expm1`: `2|x|` from 1 on, `−2|x|` below.
#[inline(always)]
fn tanh_argument(x: f32) -> f32 {
    let ax = x.abs();
    if ax >= ONE {
        TWO * ax
    } else {
        -TWO * ax
    }
}

/// [`tanh`] of `x` from `t`, `expm1` of [`tanh_argument`]`(x)`, as straight-line code: the
/// result for `2⁻²⁶ ≤ |x| < 22`; other inputs give garbage, which [`tanh_slice`] replaces.
/// Both quotients are computed and one is chosen: a choice of numerator would turn into a
/// branch per lane.
#[inline(always)]
fn tanh_from(x: f32, t: f32) -> f32 {
    let big = ONE - TWO / (t + TWO);
    let small = -t / (t + TWO);
    let z = if x.abs() >= ONE { big } else { small };
    if x.is_sign_negative() {
        -z
    } else {
        z
    }
}

/// [`tanh`] of every number in `xs`, in place, with the same bits, several at a time: the
/// common inputs (`2⁻²⁶ ≤ |x| < 22`) through the branch-free version, which the compiler puts
/// on vector lanes, the others (zeros, the tiny and the saturated, infinities, NaN) through
/// the scalar one. On an x86-64 processor with AVX2 the lanes are its eight-wide registers
/// (chosen when the program runs); elsewhere the baseline's four-wide ones. The operations are
/// the same either way (each rounds as IEEE 754 says, none is fused), and so are the bits.
pub fn tanh_slice(xs: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the processor has AVX2, checked just above.
        #[allow(unsafe_code)]
        unsafe {
            tanh_slice_avx2(xs)
        };
        return;
    }
    tanh_slice_lanes(xs);
}

/// [`tanh_slice_lanes`] compiled for AVX2.
///
/// # Safety
///
/// The processor must have AVX2.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
#[target_feature(enable = "avx2")]
unsafe fn tanh_slice_avx2(xs: &mut [f32]) {
    tanh_slice_lanes(xs);
}

/// The body of [`tanh_slice`], inlined into each of its instruction-set versions.
#[inline(always)]
fn tanh_slice_lanes(xs: &mut [f32]) {
    const LANES: usize = 8;
    let common = |x: f32| (0x3280_0000..0x41b0_0000).contains(&(x.to_bits() & 0x7fff_ffff));
    let mut chunks = xs.chunks_exact_mut(LANES);
    for chunk in &mut chunks {
        let mut lanes = [0.0f32; LANES];
        lanes.copy_from_slice(chunk);
        // Three loops, so that the compiler runs each on vector lanes as it stands (in one, it
        // would evaluate `expm1` once for each arm of the choice of its argument).
        let mut args = [0.0f32; LANES];
        for (a, &x) in args.iter_mut().zip(&lanes) {
            *a = tanh_argument(x);
        }
        let mut t = [0.0f32; LANES];
        for (t, &a) in t.iter_mut().zip(&args) {
            *t = expm1_branchless(a);
        }
        let mut out = [0.0f32; LANES];
        for ((o, &x), &t) in out.iter_mut().zip(&lanes).zip(&t) {
            *o = tanh_from(x, t);
        }
        for (o, &x) in out.iter_mut().zip(&lanes) {
            if !common(x) {
                *o = tanh(x);
            }
        }
        chunk.copy_from_slice(&out);
    }
    for x in chunks.into_remainder() {
        *x = tanh(*x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sample of the 2³² inputs (`examples/tanh_exhaustive.rs` checks all of them): every
    /// 65,521st bit pattern, the edges of every range the code tells apart, and the same
    /// numbers shuffled so that a chunk of lanes mixes ranges.
    fn sample() -> Vec<f32> {
        let mut xs: Vec<f32> = (0..=u32::MAX / 65_521).map(|i| f32::from_bits(i * 65_521)).collect();
        let edges = [
            0x0000_0000u32,
            0x0000_0001,
            0x007f_ffff,
            0x0080_0000,
            0x2400_0000,
            0x3280_0000,
            0x3300_0000,
            0x3e31_7218,
            0x3eb1_7218,
            0x3f05_1592,
            0x3f80_0000,
            0x3fb1_7218,
            0x4195_b844,
            0x41b0_0000,
            0x7f7f_ffff,
            0x7f80_0000,
            0x7f80_0001,
            0x7fc0_0000,
        ];
        for e in edges {
            for d in 0..3u32 {
                for b in [e.wrapping_sub(d), e + d] {
                    xs.push(f32::from_bits(b));
                    xs.push(f32::from_bits(b | 0x8000_0000));
                }
            }
        }
        let mut rng = rmc_engine::rng::stream(5, "test/tanh");
        let mut shuffled = xs.clone();
        for i in (1..shuffled.len()).rev() {
            let j = (rmc_engine::rng::unit_f64(&mut rng) * (i + 1) as f64) as usize;
            shuffled.swap(i, j.min(i));
        }
        xs.extend(shuffled);
        xs
    }

    #[test]
    fn the_port_gives_the_bits_of_the_platform_tanhf() {
        // On the glibc these curves are made with (fdlibm's `tanhf`, up to 2.40), both the scalar
        // and the sliced tanh give libm's bits: the networks' numbers are what candle's tensor
        // tanh (libm's) gives, as the tests in `nn` check end to end.
        let xs = sample();
        let mut sliced = xs.clone();
        tanh_slice(&mut sliced);
        // The baseline build of the lanes too, which `tanh_slice` does not run on a processor
        // with AVX2.
        let mut baseline = xs.clone();
        tanh_slice_lanes(&mut baseline);
        for ((&x, &s), &b) in xs.iter().zip(&sliced).zip(&baseline) {
            let want = x.tanh().to_bits();
            assert_eq!(tanh(x).to_bits(), want, "tanh({x:e}) ({:#010x})", x.to_bits());
            assert_eq!(s.to_bits(), want, "tanh_slice at {x:e} ({:#010x})", x.to_bits());
            assert_eq!(b.to_bits(), want, "the baseline lanes at {x:e} ({:#010x})", x.to_bits());
        }
    }

    #[test]
    fn known_values() {
        // tanh is odd, 0 at 0, ±1 from 22 on (and at the infinities), the identity below 2⁻⁵⁵.
        assert_eq!(tanh(0.0).to_bits(), 0);
        assert_eq!(tanh(-0.0).to_bits(), 0x8000_0000);
        assert_eq!(tanh(22.0), 1.0);
        assert_eq!(tanh(f32::NEG_INFINITY), -1.0);
        assert!(tanh(f32::NAN).is_nan());
        assert_eq!(tanh(1.0e-20), 1.0e-20);
        // tanh(0.5) = 0.46211715726…, tanh(1) = 0.76159415595…: the nearest f32 of each.
        assert_eq!(tanh(0.5), 0.462_117_16);
        assert_eq!(tanh(-1.0), -0.761_594_2);
    }
}
