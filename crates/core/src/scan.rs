//! Where a property holds along a line: every interval of lambda in which a yes/no test passes,
//! found by a uniform scan and refined by bisection at each boundary. Used for the suppressible
//! intervals of a controller (a nonlinear simulation per test) and for the stability intervals
//! of a linearised loop (an eigenvalue problem per test). Parallel over the scan natively.

#[cfg(not(target_arch = "wasm32"))]
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{PanelError, Result};

/// One interval in which the test passes. `lower` and `upper` bracket each end: the first
/// entry passes, the second fails (equal entries: the end of the scanned range).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
    /// [first lambda known to fail below lo (or lo itself at the range start), lo]
    pub lower_bracket: [f64; 2],
    /// [hi, first lambda known to fail above hi (or hi itself at the range end)]
    pub upper_bracket: [f64; 2],
}

/// The scanned range and its settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScanRange {
    pub from: f64,
    pub to: f64,
    /// Grid step of the scan (absolute, in lambda).
    pub resolution: f64,
    /// Each boundary is bisected until its bracket is narrower than this fraction of it.
    pub tolerance: f64,
}

impl ScanRange {
    pub fn validate(&self) -> Result<()> {
        if !(self.from.is_finite() && self.to.is_finite() && self.from >= 0.0) {
            return Err(PanelError::field(
                "scan range",
                format!("{}..{}", self.from, self.to),
                "finite numbers >= 0",
            ));
        }
        if self.to < self.from {
            return Err(PanelError::field(
                "--lambda-to",
                self.to,
                format!("a value >= the scan start {:.2} (lambda_cr)", self.from),
            ));
        }
        if !(self.resolution.is_finite() && self.resolution > 0.0) {
            return Err(PanelError::field(
                "--resolution",
                self.resolution,
                "a finite number > 0",
            ));
        }
        if (self.to - self.from) / self.resolution > MAX_SCAN_POINTS as f64 {
            return Err(PanelError::field(
                "--resolution",
                self.resolution,
                format!(
                    "a step giving at most {MAX_SCAN_POINTS} points over {:.2}..{:.2}",
                    self.from, self.to
                ),
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0 && self.tolerance < 0.5) {
            return Err(PanelError::field(
                "--tolerance",
                self.tolerance,
                "a number between 0 and 0.5",
            ));
        }
        Ok(())
    }

    /// The scan grid: from, from + resolution, ..., and `to` itself.
    pub fn grid(&self) -> Vec<f64> {
        let count = ((self.to - self.from) / self.resolution + 1e-9).floor() as usize;
        let mut grid: Vec<f64> = (0..=count)
            .map(|i| self.from + i as f64 * self.resolution)
            .collect();
        if grid
            .last()
            .is_some_and(|&l| self.to - l > 1e-9 * self.to.max(1.0))
        {
            grid.push(self.to);
        }
        grid
    }
}

/// Most grid points a scan may have.
pub const MAX_SCAN_POINTS: usize = 20_000;

/// One evaluated point of a scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanPoint<T> {
    pub lambda: f64,
    pub passes: bool,
    pub detail: T,
}

/// The intervals where `test` passes, with every point evaluated (sorted by lambda).
#[derive(Debug, Clone, Serialize)]
pub struct ScanResult<T> {
    pub range: ScanRange,
    pub intervals: Vec<Interval>,
    pub points: Vec<ScanPoint<T>>,
}

/// One boundary of the grid (neighbours that disagree) bisected to the tolerance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefinedBoundary<T> {
    /// The grid point left of the boundary and its outcome; the right one has the opposite.
    pub left: f64,
    pub left_passes: bool,
    pub right: f64,
    /// The bisection's trials, in the order it ran them.
    pub trials: Vec<ScanPoint<T>>,
    /// The final [left, right], narrower than the tolerance.
    pub bracket: [f64; 2],
}

/// A contiguous block of a scan's grid, evaluated on its own: what one shard of a sharded
/// scan runs. Blocks that together cover the grid once assemble (`assemble_scan`) into exactly
/// the scan `scan` runs in one piece, whatever the split: each boundary is bisected by the
/// block that holds its left point, which also evaluates the grid point after its last one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanBlock<T> {
    /// Grid indices `first..first + points.len()`.
    pub first: usize,
    pub points: Vec<ScanPoint<T>>,
    /// The outcome at the grid point after the block (None at the end of the grid), which the
    /// next block's first point must repeat: blocks computed differently do not assemble.
    #[serde(default)]
    pub next_passes: Option<bool>,
    pub boundaries: Vec<RefinedBoundary<T>>,
}

/// Scans `range` with `test` (lambda -> (passes, detail)), then bisects every boundary.
/// `stop_after_first_failure` ends the scan at the first failing grid point (in chunks of the
/// worker count), for callers that only need the interval that starts at `range.from`.
pub fn scan<T, F>(
    range: ScanRange,
    stop_after_first_failure: bool,
    test: F,
) -> Result<ScanResult<T>>
where
    T: Send,
    F: Fn(f64) -> Result<(bool, T)> + Sync,
{
    range.validate()?;
    let grid = range.grid();
    let evaluate = evaluator(&test);
    let mut points: Vec<ScanPoint<T>> = Vec::with_capacity(grid.len());
    let chunk = if stop_after_first_failure {
        2 * worker_count()
    } else {
        grid.len().max(1)
    };
    for part in grid.chunks(chunk) {
        let evaluated: Result<Vec<ScanPoint<T>>> = par_map(part, &|l: &f64| evaluate(*l));
        points.extend(evaluated?);
        if stop_after_first_failure && points.iter().any(|p| !p.passes) {
            break;
        }
    }
    let boundaries = refine_boundaries(&range, &points, &evaluate)?;
    Ok(assemble(range, points, boundaries))
}

/// Grid points `block` of `range` (indices into `range.grid()`) with the boundaries that start
/// in it bisected: one shard's part of the full scan (`scan` without stopping early).
pub fn scan_block<T, F>(
    range: ScanRange,
    block: std::ops::Range<usize>,
    test: F,
) -> Result<ScanBlock<T>>
where
    T: Send,
    F: Fn(f64) -> Result<(bool, T)> + Sync,
{
    range.validate()?;
    let grid = range.grid();
    if block.start > block.end || block.end > grid.len() {
        return Err(PanelError::field(
            "scan block",
            format!("{}..{}", block.start, block.end),
            format!("grid indices within 0..{}", grid.len()),
        ));
    }
    let evaluate = evaluator(&test);
    // The point after the block decides whether the block's last point ends a boundary.
    let with_next = if block.is_empty() {
        block.clone()
    } else {
        block.start..(block.end + 1).min(grid.len())
    };
    let mut points: Vec<ScanPoint<T>> = par_map(&grid[with_next.clone()], &|l: &f64| evaluate(*l))?;
    let boundaries = refine_boundaries(&range, &points, &evaluate)?;
    let next_passes = if with_next.end > block.end {
        points.pop().map(|p| p.passes)
    } else {
        None
    };
    Ok(ScanBlock {
        first: block.start,
        points,
        next_passes,
        boundaries,
    })
}

/// The scan from its blocks (any order): the same result `scan` gives in one piece. The
/// blocks must cover the grid exactly once.
pub fn assemble_scan<T>(range: ScanRange, mut blocks: Vec<ScanBlock<T>>) -> Result<ScanResult<T>> {
    let grid = range.grid();
    let grid_len = grid.len();
    // An empty block (a shard that owns no grid point) holds nothing to place.
    blocks.retain(|b| !b.points.is_empty());
    blocks.sort_by_key(|b| b.first);
    let mut next = 0;
    for (k, b) in blocks.iter().enumerate() {
        if b.first != next {
            return Err(PanelError::field(
                "scan blocks",
                format!("a block starting at grid point {}", b.first),
                format!("blocks that cover grid points 0..{grid_len} once, in turn (expected one starting at {next})"),
            ));
        }
        for (i, p) in b.points.iter().enumerate() {
            if grid.get(b.first + i) != Some(&p.lambda) {
                return Err(PanelError::field(
                    "scan blocks",
                    format!("lambda {} at grid point {}", p.lambda, b.first + i),
                    "the grid of this scan (the blocks come from another scan or another build)",
                ));
            }
        }
        next += b.points.len();
        // The block's look-ahead must be what the next block found there.
        let after = blocks
            .get(k + 1)
            .and_then(|n| n.points.first())
            .map(|p| p.passes);
        if after.is_some() && b.next_passes != after {
            return Err(PanelError::field(
                "scan blocks",
                format!("grid point {next} seen as {:?} and as {:?}", b.next_passes, after),
                "the same outcome in both blocks (the blocks come from different builds or machines)",
            ));
        }
    }
    if next != grid_len {
        return Err(PanelError::field(
            "scan blocks",
            format!("blocks covering grid points 0..{next}"),
            format!("blocks that cover all {grid_len} grid points"),
        ));
    }
    let mut points = Vec::with_capacity(grid_len);
    let mut boundaries = Vec::new();
    for b in blocks {
        points.extend(b.points);
        boundaries.extend(b.boundaries);
    }
    Ok(assemble(range, points, boundaries))
}

fn evaluator<'a, T, F>(test: &'a F) -> impl Fn(f64) -> Result<ScanPoint<T>> + Sync + 'a
where
    F: Fn(f64) -> Result<(bool, T)> + Sync,
{
    move |lambda: f64| {
        let (passes, detail) = test(lambda)?;
        Ok(ScanPoint {
            lambda,
            passes,
            detail,
        })
    }
}

/// Every boundary between neighbours of `points` (grid points in order) that disagree,
/// each bisected on its own.
fn refine_boundaries<T: Send>(
    range: &ScanRange,
    points: &[ScanPoint<T>],
    evaluate: &(dyn Fn(f64) -> Result<ScanPoint<T>> + Sync),
) -> Result<Vec<RefinedBoundary<T>>> {
    let boundaries: Vec<(f64, bool, f64)> = points
        .windows(2)
        .filter(|w| w[0].passes != w[1].passes)
        .map(|w| (w[0].lambda, w[0].passes, w[1].lambda))
        .collect();
    par_map(&boundaries, &|&(a, a_passes, b)| {
        let mut trials = Vec::new();
        // [left, right] with the left end's outcome a_passes and the right end's the opposite.
        let (mut left, mut right) = (a, b);
        while right - left > range.tolerance * left.max(1e-12) {
            let mid = 0.5 * (left + right);
            let p = evaluate(mid)?;
            if p.passes == a_passes {
                left = mid;
            } else {
                right = mid;
            }
            trials.push(p);
        }
        Ok(RefinedBoundary {
            left: a,
            left_passes: a_passes,
            right: b,
            trials,
            bracket: [left, right],
        })
    })
}

/// The result from the grid points (in order) and the refined boundaries (in grid order).
fn assemble<T>(
    range: ScanRange,
    mut points: Vec<ScanPoint<T>>,
    boundaries: Vec<RefinedBoundary<T>>,
) -> ScanResult<T> {
    let first = points
        .first()
        .map_or((0.0, false), |p| (p.lambda, p.passes));
    let last = points.last().map_or((0.0, false), |p| (p.lambda, p.passes));
    let ends: Vec<(f64, bool, f64)> = boundaries
        .iter()
        .map(|b| (b.left, b.left_passes, b.right))
        .collect();
    let brackets: Vec<[f64; 2]> = boundaries.iter().map(|b| b.bracket).collect();
    for b in boundaries {
        points.extend(b.trials);
    }
    points.sort_by(|a, b| a.lambda.total_cmp(&b.lambda));
    let intervals = intervals_from((first.0, first.1, last.0, last.1), &ends, &brackets);
    ScanResult {
        range,
        intervals,
        points,
    }
}

/// Assembles the intervals from the outcome at the two ends and the refined boundaries.
fn intervals_from(
    ends: (f64, bool, f64, bool),
    boundaries: &[(f64, bool, f64)],
    brackets: &[[f64; 2]],
) -> Vec<Interval> {
    let (first, first_passes, last, last_passes) = ends;
    let mut intervals = Vec::new();
    let mut open: Option<[f64; 2]> = first_passes.then_some([first, first]);
    for (&(_, left_passes, _), bracket) in boundaries.iter().zip(brackets) {
        if left_passes {
            // pass -> fail: the interval ends at bracket[0].
            if let Some(lower) = open.take() {
                intervals.push(Interval {
                    lo: lower[1],
                    hi: bracket[0],
                    lower_bracket: lower,
                    upper_bracket: *bracket,
                });
            }
        } else {
            // fail -> pass: an interval starts at bracket[1].
            open = Some(*bracket);
        }
    }
    if let (Some(lower), true) = (open, last_passes) {
        intervals.push(Interval {
            lo: lower[1],
            hi: last,
            lower_bracket: lower,
            upper_bracket: [last, last],
        });
    }
    intervals
}

/// Threads a scan evaluates its points on (1 on the web).
#[cfg(not(target_arch = "wasm32"))]
pub fn worker_count() -> usize {
    rayon::current_num_threads().max(1)
}

#[cfg(target_arch = "wasm32")]
pub fn worker_count() -> usize {
    1
}

/// `f` over `items`, in parallel natively and in order on the web; the first error wins.
#[cfg(not(target_arch = "wasm32"))]
pub fn par_map<I: Sync, O: Send>(
    items: &[I],
    f: &(dyn Fn(&I) -> Result<O> + Sync),
) -> Result<Vec<O>> {
    items.par_iter().map(f).collect()
}

#[cfg(target_arch = "wasm32")]
pub fn par_map<I: Sync, O: Send>(
    items: &[I],
    f: &(dyn Fn(&I) -> Result<O> + Sync),
) -> Result<Vec<O>> {
    items.iter().map(f).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn range(from: f64, to: f64, resolution: f64) -> ScanRange {
        ScanRange {
            from,
            to,
            resolution,
            tolerance: 0.001,
        }
    }

    #[test]
    fn finds_every_interval_to_the_tolerance() {
        // Passes on [1, 3.3] and [5.55, 7.2]: the ends are known in closed form.
        let test = |x: f64| Ok(((1.0..=3.3).contains(&x) || (5.55..=7.2).contains(&x), ()));
        let r = scan(range(1.0, 10.0, 0.5), false, test).unwrap();
        assert_eq!(r.intervals.len(), 2, "{:?}", r.intervals);
        let (a, b) = (&r.intervals[0], &r.intervals[1]);
        assert_eq!(a.lo, 1.0);
        assert!((a.hi - 3.3).abs() <= 0.001 * 3.3 && a.hi <= 3.3);
        assert!(a.upper_bracket[0] <= 3.3 && a.upper_bracket[1] > 3.3);
        assert!(b.lower_bracket[0] < 5.55 && b.lower_bracket[1] >= 5.55);
        assert!((b.lo - 5.55).abs() <= 0.001 * 5.55);
        assert!((b.hi - 7.2).abs() <= 0.001 * 7.2);
        assert!(r.points.windows(2).all(|w| w[0].lambda <= w[1].lambda));
    }

    #[test]
    fn an_interval_reaching_the_end_and_none_at_the_start() {
        let r = scan(range(0.0, 4.0, 1.0), false, |x: f64| Ok((x > 2.5, ()))).unwrap();
        assert_eq!(r.intervals.len(), 1);
        assert_eq!(r.intervals[0].hi, 4.0);
        assert_eq!(r.intervals[0].upper_bracket, [4.0, 4.0]);
        assert!((r.intervals[0].lo - 2.5).abs() < 0.01);
        let none = scan(range(0.0, 4.0, 1.0), false, |_| Ok((false, ()))).unwrap();
        assert!(none.intervals.is_empty());
    }

    #[test]
    fn stopping_at_the_first_failure_keeps_the_first_interval() {
        let calls = std::sync::atomic::AtomicUsize::new(0);
        let r = scan(range(0.0, 1000.0, 1.0), true, |x: f64| {
            calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            Ok((x < 10.2, ()))
        })
        .unwrap();
        assert!((r.intervals[0].hi - 10.2).abs() < 0.02);
        assert!(calls.into_inner() < 100);
    }

    /// Any split of the grid into blocks assembles into the one-piece scan, point for point,
    /// including splits that cut a boundary and empty blocks; gaps and overlaps are errors.
    #[test]
    fn blocks_in_any_split_assemble_into_the_one_piece_scan() {
        let test = |x: f64| Ok(((1.0..=3.3).contains(&x) || (5.55..=7.2).contains(&x), x * x));
        let r = range(0.0, 10.0, 0.5);
        let whole = scan(r, false, test).unwrap();
        let n = r.grid().len();
        for cuts in [
            vec![],
            vec![7],
            vec![3, 11, 14],
            vec![1, 2, 15, 20],
            vec![0, 0, 21],
        ] {
            let mut edges = vec![0];
            edges.extend(cuts.iter().copied());
            edges.push(n);
            let blocks: Vec<ScanBlock<f64>> = edges
                .windows(2)
                .rev()
                .map(|w| scan_block(r, w[0]..w[1], test).unwrap())
                .collect();
            let assembled = assemble_scan(r, blocks).unwrap();
            assert_eq!(assembled.intervals, whole.intervals, "cuts {cuts:?}");
            assert_eq!(assembled.points, whole.points, "cuts {cuts:?}");
        }
        let gap = vec![
            scan_block(r, 0..5, test).unwrap(),
            scan_block(r, 6..n, test).unwrap(),
        ];
        let e = assemble_scan(r, gap).unwrap_err();
        assert!(e.to_string().contains("expected one starting at 5"), "{e}");
        let short = vec![scan_block(r, 0..5, test).unwrap()];
        assert!(assemble_scan(r, short).is_err());
        // A block whose look-ahead disagrees with the next block (another build) is refused.
        let mut odd = vec![
            scan_block(r, 0..3, test).unwrap(),
            scan_block(r, 3..n, test).unwrap(),
        ];
        odd[0].next_passes = odd[0].next_passes.map(|p| !p);
        let e = assemble_scan(r, odd).unwrap_err();
        assert!(e.to_string().contains("grid point 3"), "{e}");
        assert!(scan_block(r, 3..n + 1, test).is_err());
    }

    #[test]
    fn bad_ranges_are_errors_naming_the_value() {
        let e = scan(range(5.0, 1.0, 1.0), false, |_| Ok((true, ()))).unwrap_err();
        assert!(e.to_string().contains("--lambda-to"), "{e}");
        let e = scan(range(0.0, 1.0, 0.0), false, |_| Ok((true, ()))).unwrap_err();
        assert!(e.to_string().contains("--resolution"), "{e}");
    }
}
