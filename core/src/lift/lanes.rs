//! Arithmetic written once for a single `f64` and for four points side by side.
//!
//! The two-view kernel ([`super::pair`]) is a long chain of dependent divisions and square roots
//! per point; one point at a time, the processor mostly waits on that chain. Four independent
//! points in lanes keep it busy, and `[f64; 4]` element-wise loops compile to packed SSE2/AVX
//! instructions. Only the IEEE operations `+ − × ÷ √` are used (never a fused multiply-add), in
//! the same order in both forms, so a point gets bit-identical results alone or in a batch.

use std::ops::{Add, BitAnd, Div, Mul, Neg, Sub};

/// A number type the kernel runs on: `f64` (one point) or [`F4`] (four).
pub(super) trait Lane:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    type Mask: Copy + BitAnd<Output = Self::Mask>;
    fn splat(v: f64) -> Self;
    fn sqrt(self) -> Self;
    fn max(self, other: Self) -> Self;
    fn lt(self, other: Self) -> Self::Mask;
    fn le(self, other: Self) -> Self::Mask;
    fn abs(self) -> Self {
        self.max(-self)
    }
    fn gt(self, other: Self) -> Self::Mask {
        other.lt(self)
    }
    fn ge(self, other: Self) -> Self::Mask {
        other.le(self)
    }
    /// True where the value is neither infinite nor NaN.
    fn finite(self) -> Self::Mask {
        self.abs().lt(Self::splat(f64::INFINITY))
    }
}

impl Lane for f64 {
    type Mask = bool;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        // Not `f64::max`: NaN must propagate, as it does in the packed form.
        if self > other { self } else { other }
    }
    #[inline(always)]
    fn lt(self, other: Self) -> bool {
        self < other
    }
    #[inline(always)]
    fn le(self, other: Self) -> bool {
        self <= other
    }
}

/// Four `f64` lanes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct F4(pub [f64; 4]);

/// Four booleans, one per lane of an [`F4`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct M4(pub [bool; 4]);

impl BitAnd for M4 {
    type Output = M4;
    #[inline(always)]
    fn bitand(self, o: M4) -> M4 {
        M4(std::array::from_fn(|i| self.0[i] & o.0[i]))
    }
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $op:tt) => {
        impl $trait for F4 {
            type Output = F4;
            #[inline(always)]
            fn $method(self, o: F4) -> F4 {
                F4(std::array::from_fn(|i| self.0[i] $op o.0[i]))
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl Neg for F4 {
    type Output = F4;
    #[inline(always)]
    fn neg(self) -> F4 {
        F4(self.0.map(|v| -v))
    }
}

impl Lane for F4 {
    type Mask = M4;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        F4([v; 4])
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        F4(self.0.map(f64::sqrt))
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        F4(std::array::from_fn(|i| {
            if self.0[i] > o.0[i] {
                self.0[i]
            } else {
                o.0[i]
            }
        }))
    }
    #[inline(always)]
    fn lt(self, o: Self) -> M4 {
        M4(std::array::from_fn(|i| self.0[i] < o.0[i]))
    }
    #[inline(always)]
    fn le(self, o: Self) -> M4 {
        M4(std::array::from_fn(|i| self.0[i] <= o.0[i]))
    }
}

/// A 3-vector of lanes.
#[derive(Clone, Copy)]
pub(super) struct V3<L> {
    pub x: L,
    pub y: L,
    pub z: L,
}

impl<L: Lane> V3<L> {
    #[inline(always)]
    pub fn splat(v: &nalgebra::Vector3<f64>) -> Self {
        V3 {
            x: L::splat(v.x),
            y: L::splat(v.y),
            z: L::splat(v.z),
        }
    }
    #[inline(always)]
    pub fn dot(self, o: Self) -> L {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    #[inline(always)]
    pub fn scale(self, s: L) -> Self {
        V3 {
            x: self.x * s,
            y: self.y * s,
            z: self.z * s,
        }
    }
    #[inline(always)]
    pub fn plus(self, o: Self) -> Self {
        V3 {
            x: self.x + o.x,
            y: self.y + o.y,
            z: self.z + o.z,
        }
    }
    #[inline(always)]
    pub fn minus(self, o: Self) -> Self {
        V3 {
            x: self.x - o.x,
            y: self.y - o.y,
            z: self.z - o.z,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_lanes_agree_with_scalars_bit_for_bit() {
        let a = [1.5, -0.0, f64::NAN, 3.0e-300];
        let b = [0.25, 2.0, 1.0, -7.0];
        let (fa, fb) = (F4(a), F4(b));
        for i in 0..4 {
            let same = |x: f64, y: f64| x.to_bits() == y.to_bits();
            assert!(same((fa + fb).0[i], a[i] + b[i]));
            assert!(same((fa * fb).0[i], a[i] * b[i]));
            assert!(same((fa / fb).0[i], a[i] / b[i]));
            assert!(same(fa.sqrt().0[i], a[i].sqrt()));
            assert!(same(fa.max(fb).0[i], Lane::max(a[i], b[i])));
            assert_eq!(fa.lt(fb).0[i], a[i] < b[i]);
            assert_eq!(fa.finite().0[i], a[i].is_finite());
        }
        // |NaN| is NaN in both forms, so a NaN never passes a check by accident.
        assert!(Lane::abs(f64::NAN).is_nan());
        assert!(F4::splat(f64::NAN).abs().0.iter().all(|v| v.is_nan()));
    }
}
