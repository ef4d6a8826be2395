//! g = C x, the product that is 90 % of the nonlinear modal force's arithmetic (C symmetric,
//! pair_count x pair_count, x and g over the pairs of modes). Two layouts, picked by size:
//! slabs (each entry read once, the whole matrix streamed in the order it is read) while C fits
//! the core's cache, upper tiles (each stored entry read once and used twice: half the memory
//! traffic) beyond. `panel-flutter`'s benchmarks (`force by basis size`) measure both sides of
//! the switch.

/// From this many pairs (17 modes) up the tiles are faster on the machine the benchmarks ran
/// on (docs/benchmarks.md): below it the slabs' simpler loop wins and C fits the cache anyway.
pub const TILES_FROM_PAIRS: usize = 150;

/// C laid out for the product.
#[derive(Debug, Clone)]
pub(crate) enum PairProduct {
    /// `lanes`: entries of g per slab, `slab_lanes(pair_count)`.
    Slabs {
        data: Vec<f64>,
        lanes: usize,
    },
    Tiles {
        data: Vec<f64>,
        blocks: usize,
    },
}

impl PairProduct {
    /// C (np x np, row-major, symmetric) in the layout for its size.
    pub fn new(c: &[f64], np: usize) -> PairProduct {
        if np >= TILES_FROM_PAIRS {
            let blocks = np.div_ceil(TILE);
            PairProduct::Tiles {
                data: upper_tiles(c, np, blocks),
                blocks,
            }
        } else {
            let lanes = slab_lanes(np);
            PairProduct::Slabs {
                data: slabs(c, np, lanes),
                lanes,
            }
        }
    }

    /// Length x and g must have: the pairs, rounded up to the layout's block (x zero beyond).
    pub fn padded_len(np: usize) -> usize {
        if np >= TILES_FROM_PAIRS {
            np.div_ceil(TILE) * TILE
        } else {
            let lanes = slab_lanes(np);
            np.div_ceil(lanes) * lanes
        }
    }

    /// The slabs and their width, when C is laid out as slabs.
    pub fn slabs(&self) -> Option<(&[f64], usize)> {
        match self {
            PairProduct::Slabs { data, lanes } => Some((data, *lanes)),
            PairProduct::Tiles { .. } => None,
        }
    }

    /// g = C x; `x` holds `np` pairs (the slabs read exactly those), zero beyond for the tiles.
    pub fn apply(&self, x: &[f64], np: usize, g: &mut [f64]) {
        match self {
            PairProduct::Slabs { data, lanes } => slab_product(data, *lanes, &x[..np], g),
            PairProduct::Tiles { data, blocks } => tile_product(data, *blocks, x, g),
        }
    }
}

/// For each block of `lanes` entries of g, the matching columns of every row of C one
/// after the other (pair_count x lanes), the columns past pair_count zero.
fn slabs(c: &[f64], np: usize, lanes: usize) -> Vec<f64> {
    let padded = np.div_ceil(lanes) * lanes;
    let mut out = vec![0.0; np * padded];
    for (block, slab) in out.chunks_exact_mut(np * lanes).enumerate() {
        for (q, row) in slab.chunks_exact_mut(lanes).enumerate() {
            for (l, v) in row.iter_mut().enumerate() {
                let p = block * lanes + l;
                if p < np {
                    *v = c[q * np + p];
                }
            }
        }
    }
    out
}

/// Entries of g per slab. Each slab keeps two sets of accumulators (even and odd rows of C),
/// so a slab of L entries runs L/2 independent chains of 4-wide fused multiply-adds, each as
/// long as half the pairs. Up to 24 pairs (6 modes), where the CPU runs `one_slab_of_24_avx2`,
/// one slab holds the whole of g: its twelve chains hide each other's latency, which slabs
/// run one after the other do not (the 6-mode force took 66 ns in slabs of eight, 56 ns in
/// one of 24; `cargo bench`). Elsewhere up to 24 pairs eight entries (21 pairs padded to 24,
/// not 32), and from 25 pairs on sixteen. Each entry of g gets the same sums in the same order
/// at every width (`slab_widths_give_the_same_bits`), so the choice changes no answer.
fn slab_lanes(np: usize) -> usize {
    if np > 24 {
        16
    } else if one_slab_of_24_runs() {
        24
    } else {
        8
    }
}

/// Whether `slab_product` runs one slab of 24 with its own AVX2 kernel here.
fn one_slab_of_24_runs() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// g = C x for symmetric C stored as `blocked`: for each block of `slab_lanes` entries of g,
/// the matching columns of every row of C one after the other (a slab of pair_count x
/// lanes), so the product streams through memory once in the order it reads it. g is
/// built from C's rows (= its columns) scaled by x_q, a slab's entries at a time in registers,
/// two rows at a time into separate accumulators, so each multiply-add needs one load and
/// consecutive ones do not wait for each other. With AVX2 and FMA (checked at run time) the same loop runs with 256-bit fused
/// multiply-adds.
fn slab_product(blocked: &[f64], lanes: usize, x: &[f64], g: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has the features the functions are compiled for (checked above).
            unsafe {
                match lanes {
                    24 => slab_product_avx2::<24>(blocked, x, g),
                    8 => slab_product_avx2::<8>(blocked, x, g),
                    // 16: the only other width `slab_lanes` gives.
                    _ => slab_product_avx2::<16>(blocked, x, g),
                }
            };
            return;
        }
    }
    match lanes {
        24 => slab_product_blocked::<false, 24>(blocked, x, g),
        8 => slab_product_blocked::<false, 8>(blocked, x, g),
        // 16: the only other width `slab_lanes` gives.
        _ => slab_product_blocked::<false, 16>(blocked, x, g),
    }
}

/// `FUSED`: use fused multiply-adds (only where the CPU has them; in software they are slow).
/// Inlined into callers that know the sizes (`crate::modal`'s small-basis force), its loops
/// have constant trip counts.
#[inline(always)]
pub(crate) fn slab_product_blocked<const FUSED: bool, const LANES: usize>(
    blocked: &[f64],
    x: &[f64],
    g: &mut [f64],
) {
    let madd = |a: f64, b: f64, acc: f64| {
        if FUSED {
            a.mul_add(b, acc)
        } else {
            acc + a * b
        }
    };
    let slab_len = x.len() * LANES;
    for (slab, out) in blocked
        .chunks_exact(slab_len)
        .zip(g.chunks_exact_mut(LANES))
    {
        let mut even = [0.0f64; LANES];
        let mut odd = [0.0f64; LANES];
        let rows = slab.chunks_exact(2 * LANES);
        let tail = rows.remainder();
        for (two_rows, xs) in rows.zip(x.chunks_exact(2)) {
            let (row0, row1) = two_rows.split_at(LANES);
            for l in 0..LANES {
                even[l] = madd(row0[l], xs[0], even[l]);
                odd[l] = madd(row1[l], xs[1], odd[l]);
            }
        }
        // An odd pair count leaves one row.
        if let (Some(&x_last), [_, ..]) = (x.last(), tail) {
            for l in 0..LANES {
                even[l] = madd(tail[l], x_last, even[l]);
            }
        }
        for l in 0..LANES {
            out[l] = even[l] + odd[l];
        }
    }
}

/// `slab_product_blocked` with fused multiply-adds, for a CPU with AVX2 and FMA; one slab of
/// 24 written out in 4-wide registers, where the compiler's own vectors of the plain loop
/// spill (the 6-mode force took 152 ns with them, 56 ns with this kernel; `cargo bench`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(crate) unsafe fn slab_product_avx2<const LANES: usize>(
    blocked: &[f64],
    x: &[f64],
    g: &mut [f64],
) {
    if LANES == 24 {
        one_slab_of_24_avx2(blocked, x, g)
    } else {
        slab_product_blocked::<true, LANES>(blocked, x, g)
    }
}

/// g[..24] = C x for C stored as one slab 24 wide (pair_count <= 24): the same sums as
/// `slab_product_blocked::<true, 24>`, even rows into one set of six registers and odd rows
/// into another, the last row of an odd count into the even set, then even + odd.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn one_slab_of_24_avx2(slab: &[f64], x: &[f64], g: &mut [f64]) {
    use std::arch::x86_64::*;
    let np = x.len();
    if np > 24 || slab.len() < np * 24 || g.len() < 24 {
        return slab_product_blocked::<true, 24>(slab, x, g);
    }
    // Every read below is of rows 0..np of the slab, 24 entries each, and every write of
    // g[..24]: within the lengths checked above.
    let (rows, out) = (slab.as_ptr(), g.as_mut_ptr());
    let mut even = [_mm256_setzero_pd(); 6];
    let mut odd = [_mm256_setzero_pd(); 6];
    for r in 0..np / 2 {
        let (x0, x1) = (_mm256_set1_pd(x[2 * r]), _mm256_set1_pd(x[2 * r + 1]));
        let row0 = rows.add(2 * r * 24);
        let row1 = row0.add(24);
        for m in 0..6 {
            even[m] = _mm256_fmadd_pd(_mm256_loadu_pd(row0.add(4 * m)), x0, even[m]);
            odd[m] = _mm256_fmadd_pd(_mm256_loadu_pd(row1.add(4 * m)), x1, odd[m]);
        }
    }
    if np % 2 == 1 {
        let x_last = _mm256_set1_pd(x[np - 1]);
        let row = rows.add((np - 1) * 24);
        for (m, e) in even.iter_mut().enumerate() {
            *e = _mm256_fmadd_pd(_mm256_loadu_pd(row.add(4 * m)), x_last, *e);
        }
    }
    for m in 0..6 {
        _mm256_storeu_pd(out.add(4 * m), _mm256_add_pd(even[m], odd[m]));
    }
}

/// Side of the square tiles C is stored in for `tile_product`: sixteen entries of g are
/// four 4-wide registers.
const TILE: usize = 16;

/// g = C x for symmetric C stored as its upper tiles (`upper_tiles`): each stored entry is
/// read once and used twice, for g_J += C_IJ x_J's transpose and g_I += C_IJ x_J, so the
/// product needs half the memory traffic of a full matrix and fits the core's cache for twice
/// the pair count. With AVX2 and FMA
/// (checked at run time) it runs with 256-bit fused multiply-adds. `x` and `g` have
/// `tiles * TILE` entries, x zero past the pairs.
fn tile_product(upper_tiles: &[f64], blocks: usize, x: &[f64], g: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has the features the function is compiled for (checked above);
            // the slices have the lengths the layout needs (checked inside).
            unsafe { tile_product_avx2(upper_tiles, blocks, x, g) };
            return;
        }
    }
    tile_product_portable(upper_tiles, blocks, x, g);
}

/// The tiles (I, J), I <= J, in the order I, then J: tile (I, J) holds C[I TILE + r][J TILE +
/// l] at r TILE + l.
fn upper_tiles(c: &[f64], np: usize, blocks: usize) -> Vec<f64> {
    let mut tiles = Vec::with_capacity(blocks * (blocks + 1) / 2 * TILE * TILE);
    for bi in 0..blocks {
        for bj in bi..blocks {
            for r in 0..TILE {
                for l in 0..TILE {
                    let (q, p) = (bi * TILE + r, bj * TILE + l);
                    tiles.push(if q < np && p < np { c[q * np + p] } else { 0.0 });
                }
            }
        }
    }
    tiles
}

fn tile_product_portable(tiles: &[f64], blocks: usize, x: &[f64], g: &mut [f64]) {
    g.iter_mut().for_each(|v| *v = 0.0);
    let mut tile_iter = tiles.chunks_exact(TILE * TILE);
    for bi in 0..blocks {
        for bj in bi..blocks {
            let Some(tile) = tile_iter.next() else {
                return;
            };
            let mut acc = [0.0f64; TILE];
            for (r, row) in tile.chunks_exact(TILE).enumerate() {
                let q = bi * TILE + r;
                let xq = x[q];
                let mut dot = 0.0;
                for l in 0..TILE {
                    acc[l] += row[l] * xq;
                    dot += row[l] * x[bj * TILE + l];
                }
                if bi != bj {
                    g[q] += dot;
                }
            }
            for (o, a) in g[bj * TILE..(bj + 1) * TILE].iter_mut().zip(acc) {
                *o += a;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn tile_product_avx2(tiles: &[f64], blocks: usize, x: &[f64], g: &mut [f64]) {
    use std::arch::x86_64::*;
    let len = blocks * TILE;
    if tiles.len() < blocks * (blocks + 1) / 2 * TILE * TILE || x.len() < len || g.len() < len {
        return tile_product_portable(tiles, blocks, x, g);
    }
    g[..len].iter_mut().for_each(|v| *v = 0.0);
    let (tp, xp, gp) = (tiles.as_ptr(), x.as_ptr(), g.as_mut_ptr());
    let mut k = 0;
    for bi in 0..blocks {
        for bj in bi..blocks {
            let tile = tp.add(k * TILE * TILE);
            k += 1;
            let xj = xp.add(bj * TILE);
            let xj = [
                _mm256_loadu_pd(xj),
                _mm256_loadu_pd(xj.add(4)),
                _mm256_loadu_pd(xj.add(8)),
                _mm256_loadu_pd(xj.add(12)),
            ];
            let mut acc = [_mm256_setzero_pd(); 4];
            for group in 0..TILE / 4 {
                let mut dots = [_mm256_setzero_pd(); 4];
                for (rr, dot) in dots.iter_mut().enumerate() {
                    let r = group * 4 + rr;
                    let row = tile.add(r * TILE);
                    let xq = _mm256_set1_pd(*xp.add(bi * TILE + r));
                    let lanes = [
                        _mm256_loadu_pd(row),
                        _mm256_loadu_pd(row.add(4)),
                        _mm256_loadu_pd(row.add(8)),
                        _mm256_loadu_pd(row.add(12)),
                    ];
                    for m in 0..4 {
                        acc[m] = _mm256_fmadd_pd(lanes[m], xq, acc[m]);
                    }
                    if bi != bj {
                        let mut d = _mm256_mul_pd(lanes[0], xj[0]);
                        d = _mm256_fmadd_pd(lanes[1], xj[1], d);
                        d = _mm256_fmadd_pd(lanes[2], xj[2], d);
                        *dot = _mm256_fmadd_pd(lanes[3], xj[3], d);
                    }
                }
                if bi != bj {
                    // The four row sums side by side: [sum d0, sum d1, sum d2, sum d3].
                    let h01 = _mm256_hadd_pd(dots[0], dots[1]);
                    let h23 = _mm256_hadd_pd(dots[2], dots[3]);
                    let sums = _mm256_add_pd(
                        _mm256_permute2f128_pd::<0x20>(h01, h23),
                        _mm256_permute2f128_pd::<0x31>(h01, h23),
                    );
                    let out = gp.add(bi * TILE + group * 4);
                    _mm256_storeu_pd(out, _mm256_add_pd(_mm256_loadu_pd(out), sums));
                }
            }
            let out = gp.add(bj * TILE);
            for (m, a) in acc.iter().enumerate() {
                let o = out.add(4 * m);
                _mm256_storeu_pd(o, _mm256_add_pd(_mm256_loadu_pd(o), *a));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both layouts, with and without FMA, agree with the plain product on sizes around the
    /// switch and the block edges.
    #[test]
    fn both_layouts_give_the_plain_product() {
        for np in [1, 15, 16, 17, 21, 149, 150, 151, 300] {
            let c: Vec<f64> = (0..np * np)
                .map(|k| {
                    let (i, j) = (k / np, k % np);
                    1.0 / (1.0 + i.min(j) as f64 + 0.5 * i.max(j) as f64)
                })
                .collect();
            let x: Vec<f64> = (0..np).map(|i| (i as f64 * 0.37).sin()).collect();
            let plain: Vec<f64> = (0..np)
                .map(|p| (0..np).map(|q| c[p * np + q] * x[q]).sum())
                .collect();
            let layouts = [
                PairProduct::Slabs {
                    data: slabs(&c, np, 8),
                    lanes: 8,
                },
                PairProduct::Slabs {
                    data: slabs(&c, np, 16),
                    lanes: 16,
                },
                PairProduct::Slabs {
                    data: slabs(&c, np, 24),
                    lanes: 24,
                },
                PairProduct::Tiles {
                    data: upper_tiles(&c, np, np.div_ceil(TILE)),
                    blocks: np.div_ceil(TILE),
                },
            ];
            for layout in layouts {
                let width = match &layout {
                    PairProduct::Slabs { lanes, .. } => np.div_ceil(*lanes) * lanes,
                    PairProduct::Tiles { blocks, .. } => blocks * TILE,
                };
                let mut xs = x.clone();
                xs.resize(width, 0.0);
                let mut g = vec![f64::NAN; width];
                layout.apply(&xs, np, &mut g);
                for p in 0..np {
                    let scale = plain[p].abs().max(1.0);
                    assert!(
                        (g[p] - plain[p]).abs() < 1e-12 * scale * np as f64,
                        "np {np}, {layout:?}: g[{p}] = {} against {}",
                        g[p],
                        plain[p]
                    );
                }
                if let PairProduct::Tiles { data, blocks } = &layout {
                    let mut portable = vec![f64::NAN; width];
                    tile_product_portable(data, *blocks, &xs, &mut portable);
                    for p in 0..np {
                        assert!(
                            (portable[p] - plain[p]).abs()
                                < 1e-12 * plain[p].abs().max(1.0) * np as f64
                        );
                    }
                }
            }
        }
    }

    /// A slab's width changes which entries of g share registers, not the sums each entry
    /// gets: eight, sixteen and 24 lanes give the same bits, so the switch between them
    /// (`slab_lanes`) leaves every answer as it was.
    #[test]
    fn slab_widths_give_the_same_bits() {
        for np in [1, 7, 12, 13, 21, 24, 25, 36, 37, 63, 64, 78] {
            let c: Vec<f64> = (0..np * np)
                .map(|k| {
                    let (i, j) = (k / np, k % np);
                    (0.3 + (i * j) as f64).sin() / (1.0 + (i + j) as f64)
                })
                .collect();
            let x: Vec<f64> = (0..np).map(|i| (i as f64 * 0.71).cos()).collect();
            let products: Vec<Vec<f64>> = [8, 16, 24]
                .into_iter()
                .map(|lanes| {
                    let layout = PairProduct::Slabs {
                        data: slabs(&c, np, lanes),
                        lanes,
                    };
                    let mut g = vec![f64::NAN; np.div_ceil(lanes) * lanes];
                    layout.apply(&x, np, &mut g);
                    g.truncate(np);
                    g
                })
                .collect();
            for p in 0..np {
                for other in &products[1..] {
                    assert_eq!(
                        products[0][p].to_bits(),
                        other[p].to_bits(),
                        "np {np}: g[{p}]"
                    );
                }
            }
        }
    }
}
