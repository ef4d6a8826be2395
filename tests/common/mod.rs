//! Helpers shared by the integration tests (a module, not a test binary of its own).

/// Mean absolute channel difference (0..255) and the fraction of pixels off by more than 48.
pub fn image_difference(a: &image::RgbaImage, b: &image::RgbaImage) -> (f64, f64) {
    assert_eq!(a.dimensions(), b.dimensions());
    let mut sum = 0u64;
    let mut bad = 0usize;
    for (p, q) in a.pixels().zip(b.pixels()) {
        let d: Vec<u32> = (0..3)
            .map(|c| (p[c] as i32 - q[c] as i32).unsigned_abs())
            .collect();
        sum += d.iter().map(|&x| x as u64).sum::<u64>();
        if d.iter().any(|&x| x > 48) {
            bad += 1;
        }
    }
    let n = (a.width() * a.height()) as f64;
    (sum as f64 / (3.0 * n), bad as f64 / n)
}
