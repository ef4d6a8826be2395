//! The live plots' curves drawn into an image on the CPU, for a software rasteriser: there,
//! egui's triangles cost several times their pixels (lavapipe shades 4 x 4 blocks, and a band
//! of two-pixel-wide slivers fills half of each), while a plot's image is a few textured
//! squares.
//! Each curve is drawn as its coverage of each pixel (anti-aliased edges), then composited
//! over the curves before it in its colour, as egui blends (premultiplied, in gamma space).

use eframe::egui;

/// Columns and rows, each `[first, last]`.
#[derive(Debug, Clone, Copy)]
struct Touched {
    columns: (usize, usize),
    rows: (usize, usize),
}

impl Touched {
    fn with(self, column: usize, row: usize) -> Touched {
        Touched {
            columns: (self.columns.0.min(column), self.columns.1.max(column)),
            rows: (self.rows.0.min(row), self.rows.1.max(row)),
        }
    }
}

/// A plot area's pixels, with the coverage of the curve being drawn.
#[derive(Debug, Clone, Default)]
pub struct Canvas {
    width: usize,
    height: usize,
    /// Premultiplied RGBA in gamma space, 0 to 1, row by row from the top.
    rgba: Vec<[f32; 4]>,
    /// The current curve's coverage of each pixel, 0 to 1.
    coverage: Vec<f32>,
    /// The pixels the current curve touched, columns and rows `[first, last]`, for the
    /// composite.
    touched: Option<Touched>,
}

impl Canvas {
    /// A transparent canvas of `width` x `height` pixels.
    pub fn new(width: usize, height: usize) -> Canvas {
        let mut canvas = Canvas::default();
        canvas.reset(width, height);
        canvas
    }

    /// Transparent again at `width` x `height` pixels, reusing the memory: a plot is drawn
    /// anew each frame, and fresh buffers of its size cost a page fault every 4 KiB.
    pub fn reset(&mut self, width: usize, height: usize) {
        self.width = width;
        self.height = height;
        self.rgba.clear();
        self.rgba.resize(width * height, [0.0; 4]);
        self.coverage.clear();
        self.coverage.resize(width * height, 0.0);
        self.touched = None;
    }

    pub fn size(&self) -> [usize; 2] {
        [self.width, self.height]
    }

    fn touch(&mut self, column: usize, row: usize) {
        self.touched = Some(match self.touched {
            Some(touched) => touched.with(column, row),
            None => Touched {
                columns: (column, column),
                rows: (row, row),
            },
        });
    }

    /// A band between an upper and a lower edge, each a polyline through the same pixel x
    /// positions (`xs`, increasing; `tops[i] <= bottoms[i]`, pixels, y down), filled column by
    /// column with the edges interpolated at each column's centre: the envelope of a history.
    pub fn band(&mut self, xs: &[f32], tops: &[f32], bottoms: &[f32]) {
        let n = xs.len().min(tops.len()).min(bottoms.len());
        if n == 0 {
            return;
        }
        let first = xs[0].floor().max(0.0) as usize;
        let last = (xs[n - 1].ceil().max(0.0) as usize).min(self.width);
        let mut k = 0;
        for column in first..last {
            let x = column as f32 + 0.5;
            while k + 1 < n - 1 && xs[k + 1] < x {
                k += 1;
            }
            let (top, bottom) = if n == 1 {
                (tops[0], bottoms[0])
            } else {
                let span = xs[k + 1] - xs[k];
                let t = if span > 0.0 {
                    ((x - xs[k]) / span).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (
                    tops[k] + t * (tops[k + 1] - tops[k]),
                    bottoms[k] + t * (bottoms[k + 1] - bottoms[k]),
                )
            };
            self.cover_column(column, top, bottom);
        }
    }

    /// Covers the rows of one column between `top` and `bottom` (pixels), the end rows by
    /// the share of them inside.
    fn cover_column(&mut self, column: usize, top: f32, bottom: f32) {
        if !(top.is_finite() && bottom.is_finite()) || bottom <= 0.0 || top >= self.height as f32 {
            return;
        }
        let top = top.max(0.0);
        let bottom = bottom.min(self.height as f32);
        let first = top.floor() as usize;
        let last = (bottom.ceil() as usize).min(self.height);
        if first >= last {
            return;
        }
        for row in first..last {
            let inside = (bottom.min(row as f32 + 1.0) - top.max(row as f32)).clamp(0.0, 1.0);
            let c = &mut self.coverage[row * self.width + column];
            *c = c.max(inside);
        }
        self.touch(column, first);
        self.touch(column, last - 1);
    }

    /// A segment from `a` to `b` (pixels) `2 half_width` wide, with round ends: each pixel
    /// covered by how far inside the stroke its centre lies (a one-pixel ramp at the edge).
    /// Walks the segment's longer axis and tests, in each column (or row), only the pixels
    /// the stroke can reach there.
    pub fn segment(&mut self, a: egui::Pos2, b: egui::Pos2, half_width: f32) {
        if !(a.x.is_finite() && a.y.is_finite() && b.x.is_finite() && b.y.is_finite()) {
            return;
        }
        let reach = half_width + 0.5;
        let along = b - a;
        let length2 = along.length_sq();
        // Along x when the segment is wider than tall, else along y (the axes swapped).
        let x_major = along.x.abs() >= along.y.abs();
        let (major, minor) = if x_major {
            (self.width, self.height)
        } else {
            (self.height, self.width)
        };
        let pick = |p: egui::Pos2| if x_major { (p.x, p.y) } else { (p.y, p.x) };
        let ((a_major, a_minor), (b_major, b_minor)) = (pick(a), pick(b));
        let run = b_major - a_major;
        // Half the stroke's extent across a column, its caps included.
        let extent = if length2 > 0.0 && run != 0.0 {
            reach * length2.sqrt() / run.abs() + 1.0
        } else {
            reach + 1.0
        };
        let first = (a_major.min(b_major) - reach).floor().max(0.0) as usize;
        let last = ((a_major.max(b_major) + reach).ceil().max(0.0) as usize).min(major);
        for m in first..last {
            let centre = m as f32 + 0.5;
            let t = if run != 0.0 {
                ((centre - a_major) / run).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let across = a_minor + t * (b_minor - a_minor);
            let lo = (across - extent).floor().max(0.0) as usize;
            let hi = ((across + extent).ceil().max(0.0) as usize).min(minor);
            // The first and last pixels covered in this column (or row), touched once each
            // after it rather than at every pixel.
            let mut covered: Option<((usize, usize), (usize, usize))> = None;
            for n in lo..hi {
                let (column, row) = if x_major { (m, n) } else { (n, m) };
                let p = egui::pos2(column as f32 + 0.5, row as f32 + 0.5);
                let s = if length2 > 0.0 {
                    ((p - a).dot(along) / length2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                // sqrt of the square, not length(): that is hypot, several times slower.
                let distance = (p - (a + s * along)).length_sq().sqrt();
                let inside = (reach - distance).clamp(0.0, 1.0);
                if inside > 0.0 {
                    let c = &mut self.coverage[row * self.width + column];
                    *c = c.max(inside);
                    covered = Some((
                        covered.map_or((column, row), |(first, _)| first),
                        (column, row),
                    ));
                }
            }
            if let Some((first, last)) = covered {
                self.touch(first.0, first.1);
                self.touch(last.0, last.1);
            }
        }
    }

    /// Puts the current curve, its coverage in `colour`, over what is drawn, and clears the
    /// coverage for the next curve.
    pub fn composite(&mut self, colour: egui::Color32) {
        let Some(Touched {
            columns: (first, last),
            rows,
        }) = self.touched.take()
        else {
            return;
        };
        let [r, g, b, a] = colour.to_array().map(|v| f32::from(v) / 255.0);
        for row in rows.0..=rows.1 {
            let start = row * self.width;
            for i in start + first..=start + last {
                let cover = std::mem::take(&mut self.coverage[i]);
                if cover > 0.0 {
                    let keep = 1.0 - a * cover;
                    let px = &mut self.rgba[i];
                    *px = [
                        r * cover + px[0] * keep,
                        g * cover + px[1] * keep,
                        b * cover + px[2] * keep,
                        a * cover + px[3] * keep,
                    ];
                }
            }
        }
    }

    /// The `tile` x `tile` squares (the last ones of a row or column cut to the canvas) with
    /// something drawn in them, as `[column, row, width, height]` in pixels: all a picture
    /// needs to show, for a rasteriser that pays for every pixel, transparent or not.
    pub fn drawn_tiles(&self, tile: usize) -> Vec<[usize; 4]> {
        let tile = tile.max(1);
        let mut tiles = Vec::new();
        for row in (0..self.height).step_by(tile) {
            let height = tile.min(self.height - row);
            for column in (0..self.width).step_by(tile) {
                let width = tile.min(self.width - column);
                let drawn = (row..row + height).any(|y| {
                    self.rgba[y * self.width + column..y * self.width + column + width]
                        .iter()
                        .any(|px| px[3] * 255.0 >= 0.5)
                });
                if drawn {
                    tiles.push([column, row, width, height]);
                }
            }
        }
        tiles
    }

    /// The picture as an egui image (premultiplied).
    pub fn image(&self) -> egui::ColorImage {
        let pixels = self
            .rgba
            .iter()
            .map(|&[r, g, b, a]| {
                let byte = |v: f32| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
                egui::Color32::from_rgba_premultiplied(byte(r), byte(g), byte(b), byte(a))
            })
            .collect();
        egui::ColorImage::new([self.width, self.height], pixels)
    }
}

#[cfg(test)]
mod tests {
    use super::Canvas;
    use eframe::egui;

    fn alpha_column(image: &egui::ColorImage, column: usize) -> Vec<u8> {
        (0..image.size[1])
            .map(|row| image.pixels[row * image.size[0] + column].a())
            .collect()
    }

    #[test]
    fn a_band_covers_its_rows_with_the_end_rows_by_their_share() {
        let mut canvas = Canvas::new(10, 10);
        // Rows 2.5 to 6.25 in every column from 1 to 8.
        canvas.band(&[1.0, 9.0], &[2.5, 2.5], &[6.25, 6.25]);
        canvas.composite(egui::Color32::WHITE);
        let image = canvas.image();
        assert_eq!(
            alpha_column(&image, 4),
            [0, 0, 128, 255, 255, 255, 64, 0, 0, 0]
        );
        assert_eq!(alpha_column(&image, 0), [0; 10], "left of the first x");
        assert_eq!(alpha_column(&image, 9), [0; 10], "right of the last x");
    }

    #[test]
    fn a_band_follows_its_edges_between_the_given_x() {
        let mut canvas = Canvas::new(20, 20);
        // The upper edge falls from row 0 at x = 0 to row 10 at x = 20; the band is 2 tall.
        canvas.band(&[0.0, 20.0], &[0.0, 10.0], &[2.0, 12.0]);
        canvas.composite(egui::Color32::WHITE);
        let image = canvas.image();
        for column in 0..20 {
            let covered: f32 = alpha_column(&image, column)
                .iter()
                .map(|&a| f32::from(a) / 255.0)
                .sum();
            assert!((covered - 2.0).abs() < 0.02, "column {column}: {covered}");
            let top = 0.5 * (column as f32 + 0.5);
            let first = alpha_column(&image, column).iter().position(|&a| a > 0);
            assert_eq!(first, Some(top.floor() as usize), "column {column}");
        }
    }

    #[test]
    fn a_segment_is_as_wide_as_asked_and_the_later_curve_is_on_top() {
        let mut canvas = Canvas::new(30, 10);
        // A horizontal segment 2 pixels wide along y = 5 (rows 4 and 5), then a red one over
        // its middle.
        canvas.segment(egui::pos2(5.0, 5.0), egui::pos2(25.0, 5.0), 1.0);
        canvas.composite(egui::Color32::from_rgb(0, 0, 255));
        canvas.segment(egui::pos2(15.0, 0.0), egui::pos2(15.0, 10.0), 1.0);
        canvas.composite(egui::Color32::from_rgb(255, 0, 0));
        let image = canvas.image();
        let column: Vec<u8> = alpha_column(&image, 10);
        let covered: u32 = column.iter().map(|&a| u32::from(a)).sum();
        assert!((covered as f32 / 255.0 - 2.0).abs() < 0.05, "{column:?}");
        assert_eq!(
            image.pixels[4 * 30 + 10],
            egui::Color32::from_rgb(0, 0, 255)
        );
        let crossing = image.pixels[5 * 30 + 14];
        assert_eq!(crossing, egui::Color32::from_rgb(255, 0, 0), "red on top");
        assert_eq!(image.pixels[5 * 30 + 2].a(), 0, "nothing before the start");
    }

    #[test]
    fn a_steep_segment_crosses_each_row_by_its_width_over_the_cosine() {
        let mut canvas = Canvas::new(20, 40);
        let (a, b) = (egui::pos2(4.0, 2.0), egui::pos2(12.0, 38.0));
        canvas.segment(a, b, 1.5);
        canvas.composite(egui::Color32::WHITE);
        let image = canvas.image();
        // A stroke 3 wide crosses a row over 3 / cos(angle to the vertical) pixels.
        let across = 3.0 * (b - a).length() / (b.y - a.y);
        for row in 6..34 {
            let covered: f32 = (0..20)
                .map(|column| f32::from(image.pixels[row * 20 + column].a()) / 255.0)
                .sum();
            assert!(
                (covered - across).abs() < 0.1,
                "row {row}: {covered} against {across}"
            );
        }
    }

    #[test]
    fn only_the_tiles_with_something_drawn_are_kept() {
        let mut canvas = Canvas::new(70, 40);
        assert!(canvas.drawn_tiles(32).is_empty(), "a blank canvas");
        // A short segment inside the tile at column 32, row 0 (32 x 32), and one in the
        // cut-off tile at column 64, row 32 (6 x 8).
        canvas.segment(egui::pos2(40.0, 10.0), egui::pos2(50.0, 12.0), 1.0);
        canvas.segment(egui::pos2(66.0, 36.0), egui::pos2(68.0, 37.0), 1.0);
        canvas.composite(egui::Color32::WHITE);
        assert_eq!(
            canvas.drawn_tiles(32),
            [[32, 0, 32, 32], [64, 32, 6, 8]],
            "the tiles drawn in, in row order"
        );
    }

    #[test]
    fn curves_off_the_canvas_or_not_finite_draw_nothing_and_do_not_panic() {
        let mut canvas = Canvas::new(8, 8);
        canvas.band(&[-20.0, -10.0], &[1.0, 1.0], &[3.0, 3.0]);
        canvas.band(&[1.0, 6.0], &[f32::NAN, 1.0], &[f32::INFINITY, 3.0]);
        canvas.band(&[1.0, 6.0], &[-50.0, -50.0], &[-40.0, -40.0]);
        canvas.segment(egui::pos2(100.0, 100.0), egui::pos2(200.0, 100.0), 1.0);
        canvas.segment(egui::pos2(f32::NAN, 0.0), egui::pos2(4.0, 4.0), 1.0);
        canvas.band(&[], &[], &[]);
        canvas.composite(egui::Color32::WHITE);
        let image = canvas.image();
        // The second band's one non-finite end spoils its interpolated edges everywhere.
        assert!(image.pixels.iter().all(|p| p.a() == 0));
    }
}
