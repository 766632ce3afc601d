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

/// Returns `(sin x, cos x)`.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() >= FAST_LIMIT || x.is_nan() {
        return x.sin_cos();
    }
    let k = (x * FRAC_2_PI).round();
    let r = ((x - k * P1) - k * P2) - k * P3;
    let z = r * r;
    let s = r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))));
    // cos r = 1 − z/2 + z²·C(z); computed as w + ((1 − w) − hz + z²C) to keep the rounding of
    // 1 − z/2 from dominating near |r| = π/4.
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let c =
        w + (((1.0 - w) - hz) + z * z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6))))));
    match (k as i64) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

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
