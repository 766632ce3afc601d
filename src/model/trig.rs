//! Fast, accurate sine/cosine of one angle computed together.
//!
//! Forward kinematics, the Jacobian and both dynamics algorithms need the sine and cosine of all
//! six joint angles on every call; with the standard library that is twelve separate libm calls,
//! which alone costs more than the rest of forward kinematics. Joint angles are small (|q| of a
//! few π), so a Cody–Waite reduction by π/2 in three parts followed by the classic minimax kernel
//! polynomials on [−π/4, π/4] (coefficients as published with fdlibm's `__kernel_sin/__kernel_cos`)
//! gives both results in one pass, within 1–2 ulp. Arguments too large for the three-part
//! reduction to stay exact, and non-finite ones, go to the standard library.

// The coefficients are written with all the digits they were published with.
#![allow(clippy::excessive_precision)]

use std::f64::consts::FRAC_2_PI;

// π/2 split so that k·P1 and k·P2 are exact for |k| < 2^20.
const P1: f64 = 1.570_796_326_734_125_614_17e0;
const P2: f64 = 6.077_100_506_303_965_976_60e-11;
const P3: f64 = 2.022_266_248_795_950_631_54e-21;

const S1: f64 = -1.666_666_666_666_663_243_48e-1;
const S2: f64 = 8.333_333_333_322_489_461_24e-3;
const S3: f64 = -1.984_126_982_985_794_931_34e-4;
const S4: f64 = 2.755_731_370_707_006_767_89e-6;
const S5: f64 = -2.505_076_025_340_686_341_95e-8;
const S6: f64 = 1.589_690_995_211_550_102_21e-10;

const C1: f64 = 4.166_666_666_666_660_190_37e-2;
const C2: f64 = -1.388_888_888_887_410_957_49e-3;
const C3: f64 = 2.480_158_728_947_672_941_78e-5;
const C4: f64 = -2.755_731_435_139_066_330_35e-7;
const C5: f64 = 2.087_572_321_298_174_827_90e-9;
const C6: f64 = -1.135_964_755_778_819_482_65e-11;

/// Largest |x| handled by the fast path.
const FAST_LIMIT: f64 = 1.0e5;

/// 1.5·2⁵²: adding it rounds a double of magnitude < 2⁵¹ to an integer (ties to even) in
/// its low mantissa bits, without a call to `round` (a libm call on baseline x86-64).
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// `a` if `c` else `b`, by bit masks, so that the compiler emits no branch (a mispredicted
/// quadrant or octant branch costs more than the whole polynomial).
#[inline(always)]
pub(crate) fn select(c: bool, a: f64, b: f64) -> f64 {
    let m = (c as u64).wrapping_neg();
    f64::from_bits((a.to_bits() & m) | (b.to_bits() & !m))
}

/// x rounded to the nearest integer (ties to even), for |x| < 2⁵¹; branch- and call-free.
#[inline(always)]
pub(crate) fn round_fast(x: f64) -> f64 {
    (x + ROUND_MAGIC) - ROUND_MAGIC
}

/// The fast path of [`sin_cos`] for |x| < [`FAST_LIMIT`]: reduction, both kernels, and the
/// quadrant applied by a swap and two sign flips, all without branches.
#[inline(always)]
fn sin_cos_kernel(x: f64) -> (f64, f64) {
    let y = x * FRAC_2_PI + ROUND_MAGIC;
    let quadrant = y.to_bits();
    let k = y - ROUND_MAGIC;
    let r = ((x - k * P1) - k * P2) - k * P3;
    let z = r * r;
    let s = r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))));
    // cos r = 1 − z/2 + z²·C(z); computed as w + ((1 − w) − hz + z²C) to keep the rounding of
    // 1 − z/2 from dominating near |r| = π/4.
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let c =
        w + (((1.0 - w) - hz) + z * z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6))))));
    // Quadrant k: (s, c), (c, −s), (−s, −c), (−c, s).
    let swap = quadrant & 1 != 0;
    let (s0, c0) = (select(swap, c, s), select(swap, s, c));
    let sin_sign = (quadrant & 2) << 62;
    let cos_sign = (quadrant.wrapping_add(1) & 2) << 62;
    (
        f64::from_bits(s0.to_bits() ^ sin_sign),
        f64::from_bits(c0.to_bits() ^ cos_sign),
    )
}

/// Returns `(sin x, cos x)`.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.is_nan() || x.abs() >= FAST_LIMIT {
        return x.sin_cos();
    }
    sin_cos_kernel(x)
}

/// Sines and cosines of N angles at once: the same results as [`sin_cos`] of each, in a
/// straight-line loop the compiler can vectorise (FK, the Jacobian and the dynamics take all
/// six joints' at the start).
#[inline]
pub fn sin_cos_n<const N: usize>(x: &[f64; N]) -> ([f64; N], [f64; N]) {
    let mut s = [0.0; N];
    let mut c = [0.0; N];
    if x.iter().all(|v| v.abs() < FAST_LIMIT) {
        for i in 0..N {
            (s[i], c[i]) = sin_cos_kernel(x[i]);
        }
    } else {
        for i in 0..N {
            (s[i], c[i]) = x[i].sin_cos();
        }
    }
    (s, c)
}

const AT: [f64; 11] = [
    3.333_333_333_333_293_180_27e-1,
    -1.999_999_999_987_648_324_76e-1,
    1.428_571_427_250_346_637_11e-1,
    -1.111_111_040_546_235_578_80e-1,
    9.090_887_133_436_506_561_96e-2,
    -7.691_876_205_044_829_994_95e-2,
    6.661_073_137_387_531_206_69e-2,
    -5.833_570_133_790_573_486_45e-2,
    4.976_877_994_615_932_360_17e-2,
    -3.653_157_274_421_691_552_70e-2,
    1.628_582_011_536_578_236_23e-2,
];
/// Octant constants of [`atan2`], indexed by (|y| > |x|)·4 + (x < 0)·2 + (reduced by π/4):
/// the angle the reduced argument's arctangent is added to (or subtracted from), in a high part
/// and the low part of its rounding error.
const OCT_HI: [f64; 8] = [
    0.0,
    std::f64::consts::FRAC_PI_4,
    std::f64::consts::PI,
    2.356_194_490_192_345,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
    std::f64::consts::FRAC_PI_2,
    2.356_194_490_192_345,
];
const OCT_LO: [f64; 8] = [
    0.0,
    3.061_616_997_868_383e-17,
    1.224_646_799_147_353_2e-16,
    9.184_850_993_605_148e-17,
    6.123_233_995_736_766e-17,
    3.061_616_997_868_383e-17,
    6.123_233_995_736_766e-17,
    9.184_850_993_605_148e-17,
];
const TAN_PI_8: f64 = 0.414_213_562_373_095_03;

/// atan2(y, x) in (−π, π], within about 1 ulp of the standard library's; the closed-form IK
/// calls it some twenty times per pose. Branch-free on the fast path: min(|x|,|y|)/max is
/// reduced to |t| ≤ tan(π/8) by t = (mn − mx)/(mx + mn) above tan(π/8) (one division either
/// way), fdlibm's odd minimax polynomial gives atan t, and the octant adds one constant of a
/// table, so the result is rounded once. Zeros, non-finite and huge inputs go to the standard
/// library, which owns their sign conventions.
#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    if !atan2_fast_ok(y, x) {
        return y.atan2(x);
    }
    atan2_kernel(y, x)
}

/// Whether (y, x) is in the domain of [`atan2_kernel`].
#[inline(always)]
fn atan2_fast_ok(y: f64, x: f64) -> bool {
    let (ax, ay) = (x.abs(), y.abs());
    ax < 1e300 && ay < 1e300 && ax != 0.0
}

/// N arctangents at once, each equal to [`atan2`] of its lane, in a loop the compiler can
/// vectorise (the closed-form IK takes its sixteen per-branch angles this way).
#[inline]
pub fn atan2_n<const N: usize>(y: &[f64; N], x: &[f64; N]) -> [f64; N] {
    let mut out = [0.0; N];
    if (0..N).all(|i| atan2_fast_ok(y[i], x[i])) {
        for i in 0..N {
            out[i] = atan2_kernel(y[i], x[i]);
        }
    } else {
        for i in 0..N {
            out[i] = atan2(y[i], x[i]);
        }
    }
    out
}

#[inline(always)]
fn atan2_kernel(y: f64, x: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    let swap = ay > ax;
    let (mx, mn) = (select(swap, ay, ax), select(swap, ax, ay));
    let big = mn > TAN_PI_8 * mx;
    let b = select(big, 1.0, 0.0);
    let t = (mn - b * mx) / (mx + b * mn);
    let z = t * t;
    let w = z * z;
    let s1 = z * (AT[0] + w * (AT[2] + w * (AT[4] + w * (AT[6] + w * (AT[8] + w * AT[10])))));
    let s2 = w * (AT[1] + w * (AT[3] + w * (AT[5] + w * (AT[7] + w * AT[9]))));
    let neg = x < 0.0;
    let idx = (swap as usize) << 2 | (neg as usize) << 1 | big as usize;
    // Subtracted when exactly one of swap (π/2 − a) and x < 0 (π − θ) reflects the angle.
    let sg = select(swap != neg, -1.0, 1.0);
    let st = sg * t;
    let a = OCT_HI[idx] + ((OCT_LO[idx] - st * (s1 + s2)) + st);
    a.copysign(y)
}

/// The previous atan2 (breakpoints by branches), kept as the reference of the branch-free one.
#[cfg(test)]
fn atan2_branchy(y: f64, x: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    if !(ax.is_finite() && ay.is_finite()) || ax == 0.0 {
        return y.atan2(x);
    }
    let a = atan_nonneg(ay / ax);
    let a = if x < 0.0 {
        std::f64::consts::PI - (a - PI_LO)
    } else {
        a
    };
    a.copysign(y)
}

/// atan(0.5), atan(1), atan(1.5), atan(∞), each split into a high and a low part.
#[cfg(test)]
const ATAN_HI: [f64; 4] = [
    4.636_476_090_008_060_935_15e-1,
    std::f64::consts::FRAC_PI_4,
    9.827_937_232_473_290_540_82e-1,
    std::f64::consts::FRAC_PI_2,
];
#[cfg(test)]
const ATAN_LO: [f64; 4] = [
    2.269_877_745_296_168_709_24e-17,
    3.061_616_997_868_383_017_93e-17,
    1.390_331_103_123_099_845_16e-17,
    6.123_233_995_736_766_035_87e-17,
];
#[cfg(test)]
const PI_LO: f64 = 1.224_646_799_147_353_207_2e-16;

/// atan of a non-negative argument (including +∞): reduction to |t| ≤ 7/16 around one of four
/// breakpoints, then an odd minimax polynomial.
#[cfg(test)]
fn atan_nonneg(x: f64) -> f64 {
    let (id, t) = if x < 0.4375 {
        (usize::MAX, x)
    } else if x < 0.6875 {
        (0, (2.0 * x - 1.0) / (2.0 + x))
    } else if x < 1.1875 {
        (1, (x - 1.0) / (x + 1.0))
    } else if x < 2.4375 {
        (2, (x - 1.5) / (1.0 + 1.5 * x))
    } else {
        (3, -1.0 / x)
    };
    let z = t * t;
    let w = z * z;
    let s1 = z * (AT[0] + w * (AT[2] + w * (AT[4] + w * (AT[6] + w * (AT[8] + w * AT[10])))));
    let s2 = w * (AT[1] + w * (AT[3] + w * (AT[5] + w * (AT[7] + w * AT[9]))));
    if id == usize::MAX {
        t - t * (s1 + s2)
    } else {
        ATAN_HI[id] - ((t * (s1 + s2) - ATAN_LO[id]) - t)
    }
}

/// acos(x) for x in [−1, 1] (NaN outside), through atan2 so that it stays accurate near ±1.
#[inline]
pub fn acos(x: f64) -> f64 {
    if !(-1.0..=1.0).contains(&x) {
        return f64::NAN;
    }
    atan2(((1.0 - x) * (1.0 + x)).sqrt(), x)
}

/// asin(x) for x in [−1, 1] (NaN outside).
#[inline]
pub fn asin(x: f64) -> f64 {
    if !(-1.0..=1.0).contains(&x) {
        return f64::NAN;
    }
    atan2(x, ((1.0 - x) * (1.0 + x)).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn atan2_special_cases() {
        for (y, x) in [
            (0.0, 1.0),
            (0.0, -1.0),
            (-0.0, -1.0),
            (1.0, 0.0),
            (-1.0, 0.0),
            (0.0, 0.0),
            (1.0, f64::INFINITY),
            (f64::INFINITY, -1.0),
            (1e-300, 1e300),
            (1e300, 1e-300),
        ] {
            let (a, b) = (atan2(y, x), y.atan2(x));
            assert!(
                (a - b).abs() <= 1e-15 && a.is_sign_negative() == b.is_sign_negative(),
                "atan2({y}, {x}) = {a}, std {b}"
            );
        }
        assert!(atan2(f64::NAN, 1.0).is_nan());
        assert!(acos(1.0 + 1e-12).is_nan());
        assert_eq!(acos(1.0), 0.0);
        assert!((acos(-1.0) - std::f64::consts::PI).abs() < 1e-16);
        assert!((asin(1.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-16);
    }

    #[test]
    fn atan2_octants_and_edges() {
        // Every octant boundary and both sides of tan(π/8), against the standard library and
        // the branching version.
        let t8 = TAN_PI_8;
        for &(y, x) in &[
            (1.0, 1.0),
            (-1.0, 1.0),
            (1.0, -1.0),
            (-1.0, -1.0),
            (t8, 1.0),
            (t8 * (1.0 + 1e-15), 1.0),
            (1.0, t8),
            (-1.0, -t8 * (1.0 - 1e-15)),
            (3.0, -1e-12),
            (1e-200, -1.0),
            (-0.0, 5.0),
            (0.0, -5.0),
        ] {
            let (a, b) = (atan2(y, x), y.atan2(x));
            assert!((a - b).abs() <= 4.5e-16, "atan2({y}, {x}) = {a}, std {b}");
            assert!((a - atan2_branchy(y, x)).abs() <= 4.5e-16);
            assert_eq!(a.is_sign_negative(), b.is_sign_negative(), "{y} {x}");
        }
    }

    #[test]
    fn atan2_n_equals_scalar() {
        let y = [0.3, -2.0, 0.0, 1e-300, 5.0, f64::NAN];
        let x = [1.0, -0.5, 0.0, -3.0, 0.0, 1.0];
        let a = atan2_n(&y, &x);
        for i in 0..6 {
            let b = atan2(y[i], x[i]);
            assert!(a[i] == b || (a[i].is_nan() && b.is_nan()), "{i}");
        }
        let a = atan2_n(&[y[0], y[1]], &[x[0], x[1]]);
        assert_eq!(a, [atan2(y[0], x[0]), atan2(y[1], x[1])]);
    }

    #[test]
    fn sin_cos_n_equals_scalar() {
        let x = [0.1, -2.9, 3.3, 1e6, -0.0, 7.0];
        let (s, c) = sin_cos_n(&x);
        for i in 0..6 {
            // One lane out of the fast range: every lane takes the standard library's.
            assert_eq!((s[i], c[i]), x[i].sin_cos());
        }
        let y = [0.1, -2.9, 3.3, 11.0, -0.0, 7.0];
        let (s, c) = sin_cos_n(&y);
        for i in 0..6 {
            assert_eq!((s[i], c[i]), sin_cos(y[i]));
        }
    }

    proptest! {
        #[test]
        fn atan2_matches_branching_version(y in -1e3f64..1e3, x in -1e3f64..1e3) {
            prop_assert!((atan2(y, x) - atan2_branchy(y, x)).abs() <= 4.5e-16);
        }
        #[test]
        fn atan2_matches_std(y in -1e3f64..1e3, x in -1e3f64..1e3) {
            let (a, b) = (atan2(y, x), y.atan2(x));
            prop_assert!((a - b).abs() <= 4.5e-16, "atan2({}, {}) = {}, std {}", y, x, a, b);
        }
        #[test]
        fn acos_asin_match_std(x in -1.0f64..=1.0) {
            prop_assert!((acos(x) - x.acos()).abs() <= 4.5e-16);
            prop_assert!((asin(x) - x.asin()).abs() <= 4.5e-16);
        }
    }

    fn check(x: f64) {
        let (s, c) = sin_cos(x);
        let (s0, c0) = x.sin_cos();
        assert!(
            (s - s0).abs() <= 4e-16 * (1.0 + x.abs() * 1e-3),
            "sin({x}) = {s}, std {s0}"
        );
        assert!(
            (c - c0).abs() <= 4e-16 * (1.0 + x.abs() * 1e-3),
            "cos({x}) = {c}, std {c0}"
        );
    }

    #[test]
    fn special_points() {
        for x in [
            0.0,
            -0.0,
            1e-300,
            std::f64::consts::FRAC_PI_4,
            std::f64::consts::FRAC_PI_2,
            std::f64::consts::PI,
            -std::f64::consts::PI,
            2.0 * std::f64::consts::PI,
            99_999.0,
            1e6,
        ] {
            check(x);
        }
        assert!(sin_cos(f64::NAN).0.is_nan());
        assert!(sin_cos(f64::INFINITY).1.is_nan());
    }

    proptest! {
        #[test]
        fn matches_std_on_joint_range(x in -50.0f64..50.0) {
            check(x);
        }
        #[test]
        fn matches_std_wide(x in -1.0e5f64..1.0e5) {
            check(x);
        }
    }
}
