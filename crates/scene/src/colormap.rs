//! The diverging colour map of the deflection: Moreland's smooth "cool to warm" map
//! (K. Moreland, Diverging Color Maps for Scientific Visualization, ISVC 2009), built by
//! interpolating in his Msh space (polar CIELAB), so the lightness rises evenly from blue to a
//! near-white centre and falls evenly to red, without the bands of an RGB ramp. It reads in
//! greyscale and for red-green colour-blind viewers, and survives a washed-out projector.

use std::f64::consts::PI;

/// Moreland's end points, sRGB 0-255.
const COOL: [f64; 3] = [59.0, 76.0, 192.0];
const WARM: [f64; 3] = [180.0, 4.0, 38.0];
/// The white point (D65) of the CIELAB conversion.
const WHITE: [f64; 3] = [0.95047, 1.0, 1.08883];

/// Entries of the lookup table the renderer uses (the map is smooth: linear interpolation
/// between 257 entries is within 1e-4 of it).
pub const LUT_SIZE: usize = 257;

/// The sRGB transfer function, inverted: an encoded value in [0, 1] to linear light.
pub fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear light in [0, 1] (clamped) to the sRGB-encoded value.
pub fn linear_to_srgb(c: f64) -> f64 {
    let c = c.clamp(0.0, 1.0);
    if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

fn lab_f(t: f64) -> f64 {
    if t > 0.008_856 {
        t.cbrt()
    } else {
        7.787 * t + 16.0 / 116.0
    }
}

fn lab_f_inv(t: f64) -> f64 {
    if t > 0.206_893 {
        t * t * t
    } else {
        (t - 16.0 / 116.0) / 7.787
    }
}

/// sRGB in [0, 1] to (M, s, h).
fn srgb_to_msh(rgb: [f64; 3]) -> [f64; 3] {
    let [r, g, b] = rgb.map(srgb_to_linear);
    let x = 0.412_456_4 * r + 0.357_576_1 * g + 0.180_437_5 * b;
    let y = 0.212_672_9 * r + 0.715_152_2 * g + 0.072_175_0 * b;
    let z = 0.019_333_9 * r + 0.119_192_0 * g + 0.950_304_1 * b;
    let (fx, fy, fz) = (
        lab_f(x / WHITE[0]),
        lab_f(y / WHITE[1]),
        lab_f(z / WHITE[2]),
    );
    let (l, a, bb) = (116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz));
    let m = (l * l + a * a + bb * bb).sqrt();
    let s = if m > 0.0 { (l / m).acos() } else { 0.0 };
    [m, s, bb.atan2(a)]
}

/// (M, s, h) to sRGB in [0, 1] (clamped to the gamut).
fn msh_to_srgb(msh: [f64; 3]) -> [f64; 3] {
    let [m, s, h] = msh;
    let (l, a, b) = (m * s.cos(), m * s.sin() * h.cos(), m * s.sin() * h.sin());
    let fy = (l + 16.0) / 116.0;
    let (fx, fz) = (fy + a / 500.0, fy - b / 200.0);
    let (x, y, z) = (
        WHITE[0] * lab_f_inv(fx),
        WHITE[1] * lab_f_inv(fy),
        WHITE[2] * lab_f_inv(fz),
    );
    let r = 3.240_454_2 * x - 1.537_138_5 * y - 0.498_531_4 * z;
    let g = -0.969_266_0 * x + 1.876_010_8 * y + 0.041_556_0 * z;
    let bl = 0.055_643_4 * x - 0.204_025_9 * y + 1.057_225_2 * z;
    [r, g, bl].map(linear_to_srgb)
}

/// The hue to give an unsaturated end so the interpolation does not spin through other hues.
fn adjusted_hue(saturated: [f64; 3], m_unsaturated: f64) -> f64 {
    let [m, s, h] = saturated;
    if m >= m_unsaturated {
        return h;
    }
    let spin = s * (m_unsaturated * m_unsaturated - m * m).sqrt() / (m * s.sin());
    if h > -PI / 3.0 {
        h + spin
    } else {
        h - spin
    }
}

/// Moreland's interpolation between two colours in Msh, with a white centre when both are
/// saturated and far apart in hue.
fn interpolate(c1: [f64; 3], c2: [f64; 3], t: f64) -> [f64; 3] {
    let (mut a, mut b) = (srgb_to_msh(c1), srgb_to_msh(c2));
    let mut t = t;
    if a[1] > 0.05 && b[1] > 0.05 && (a[2] - b[2]).abs() > PI / 3.0 {
        let mid = a[0].max(b[0]).max(88.0);
        if t < 0.5 {
            b = [mid, 0.0, 0.0];
            t *= 2.0;
        } else {
            a = [mid, 0.0, 0.0];
            t = 2.0 * t - 1.0;
        }
    }
    if a[1] < 0.05 && b[1] > 0.05 {
        a[2] = adjusted_hue(b, a[0]);
    } else if b[1] < 0.05 && a[1] > 0.05 {
        b[2] = adjusted_hue(a, b[0]);
    }
    msh_to_srgb([
        (1.0 - t) * a[0] + t * b[0],
        (1.0 - t) * a[1] + t * b[1],
        (1.0 - t) * a[2] + t * b[2],
    ])
}

/// The map at s in [-1, 1] (-1 cool blue, 0 near white, +1 warm red), sRGB in [0, 1].
pub fn cool_warm(s: f64) -> [f64; 3] {
    let t = 0.5 * (s.clamp(-1.0, 1.0) + 1.0);
    interpolate(COOL.map(|c| c / 255.0), WARM.map(|c| c / 255.0), t)
}

/// The map tabulated in linear RGB (the render target is sRGB), for the per-vertex colours.
pub struct Lut {
    linear: Vec<[f32; 3]>,
    srgb: Vec<[f32; 3]>,
}

fn lookup(table: &[[f32; 3]], s: f32) -> [f32; 3] {
    let x = (s.clamp(-1.0, 1.0) + 1.0) * 0.5 * (LUT_SIZE - 1) as f32;
    if !x.is_finite() {
        return table[LUT_SIZE / 2];
    }
    let i = (x.floor() as usize).min(LUT_SIZE - 2);
    let f = x - i as f32;
    let (a, b) = (table[i], table[i + 1]);
    [
        a[0] + f * (b[0] - a[0]),
        a[1] + f * (b[1] - a[1]),
        a[2] + f * (b[2] - a[2]),
    ]
}

impl Lut {
    pub fn new() -> Lut {
        let srgb: Vec<[f64; 3]> = (0..LUT_SIZE)
            .map(|k| cool_warm(-1.0 + 2.0 * k as f64 / (LUT_SIZE - 1) as f64))
            .collect();
        Lut {
            linear: srgb
                .iter()
                .map(|c| c.map(|v| srgb_to_linear(v) as f32))
                .collect(),
            srgb: srgb.iter().map(|c| c.map(|v| v as f32)).collect(),
        }
    }

    /// The table built once.
    pub fn shared() -> &'static Lut {
        static LUT: std::sync::OnceLock<Lut> = std::sync::OnceLock::new();
        LUT.get_or_init(Lut::new)
    }

    /// The colour at s in [-1, 1] (clamped), linear RGB.
    pub fn linear(&self, s: f32) -> [f32; 3] {
        lookup(&self.linear, s)
    }

    /// The colour at s in [-1, 1] (clamped), sRGB.
    pub fn srgb(&self, s: f32) -> [f32; 3] {
        lookup(&self.srgb, s)
    }
}

impl Default for Lut {
    fn default() -> Self {
        Lut::new()
    }
}

/// CIELAB lightness of an sRGB colour.
pub fn lightness(rgb: [f64; 3]) -> f64 {
    let m = srgb_to_msh(rgb);
    m[0] * m[1].cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn as_255(rgb: [f64; 3]) -> [f64; 3] {
        rgb.map(|c| c * 255.0)
    }

    /// Against Moreland's published table (cool-warm, 33 entries): the ends, the centre
    /// (221, 221, 221) and the quarter point (141, 176, 254), each within 1.5 of 255.
    #[test]
    fn matches_morelands_table() {
        for (s, expected) in [
            (-1.0, [59.0, 76.0, 192.0]),
            (-0.5, [141.0, 176.0, 254.0]),
            (0.0, [221.0, 221.0, 221.0]),
            (1.0, [180.0, 4.0, 38.0]),
        ] {
            let got = as_255(cool_warm(s));
            for c in 0..3 {
                assert!(
                    (got[c] - expected[c]).abs() < 1.5,
                    "s = {s}: {got:?} against {expected:?}"
                );
            }
        }
    }

    /// The table interpolates the map within 1e-3 everywhere.
    #[test]
    fn the_table_follows_the_map() {
        let lut = Lut::new();
        for k in 0..=1000 {
            let s = -1.0 + 2.0 * k as f64 / 1000.0;
            let (exact, table) = (cool_warm(s), lut.srgb(s as f32));
            for c in 0..3 {
                assert!((exact[c] - f64::from(table[c])).abs() < 1e-3, "s = {s}");
            }
        }
    }

    /// The lightness rises monotonically from either end to the centre and is nearly the same
    /// at s and -s: the two halves read as equal steps.
    #[test]
    fn lightness_is_monotone_and_symmetric() {
        let l: Vec<f64> = (0..=40)
            .map(|k| lightness(cool_warm(-1.0 + k as f64 / 20.0)))
            .collect();
        for k in 0..20 {
            assert!(l[k + 1] > l[k], "rising at {k}: {l:?}");
            assert!(l[40 - k - 1] > l[40 - k], "falling at {k}");
        }
        for k in 0..=20 {
            assert!((l[k] - l[40 - k]).abs() < 6.0, "{} vs {}", l[k], l[40 - k]);
        }
    }
}
