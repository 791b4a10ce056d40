//! The checkerboard's geometry.

use nalgebra::Point3;

use crate::CalibrateError;

/// A planar checkerboard, counted as OpenCV's `patternSize` counts it: **inner** corners (where
/// four squares meet), not squares. A board of 10 × 7 squares has 9 × 6 inner corners.
///
/// The board frame (the object points of calibration): origin at the first inner corner, x
/// along a row of `cols` corners, y along a column of `rows` corners, z out of the board,
/// in mm (so the stereo `T` comes out in mm, as Table 7.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Board {
    /// Inner corners along a row.
    pub cols: u32,
    /// Inner corners along a column.
    pub rows: u32,
    /// Side of one square, mm.
    pub square_mm: f64,
}

impl Board {
    /// A board, checked: at least 3 × 3 inner corners and a positive, finite square size.
    ///
    /// # Errors
    ///
    /// [`CalibrateError::Board`].
    pub fn new(cols: u32, rows: u32, square_mm: f64) -> Result<Self, CalibrateError> {
        if cols < 3 || rows < 3 || cols > 100 || rows > 100 {
            return Err(CalibrateError::Board(format!(
                "{cols}x{rows} inner corners: need 3..=100 each way"
            )));
        }
        if !(square_mm.is_finite() && square_mm > 0.0) {
            return Err(CalibrateError::Board(format!(
                "square size {square_mm} mm: must be positive"
            )));
        }
        Ok(Self {
            cols,
            rows,
            square_mm,
        })
    }

    /// Parses `COLSxROWS` (inner corners, e.g. `9x6`) with the square size in mm.
    ///
    /// # Errors
    ///
    /// [`CalibrateError::Board`] naming what is wrong.
    pub fn parse(text: &str, square_mm: f64) -> Result<Self, CalibrateError> {
        let bad = || {
            CalibrateError::Board(format!(
                "`{text}`: expected COLSxROWS inner corners, e.g. 9x6"
            ))
        };
        let (c, r) = text.trim().split_once(['x', 'X']).ok_or_else(bad)?;
        let cols = c.trim().parse().map_err(|_| bad())?;
        let rows = r.trim().parse().map_err(|_| bad())?;
        Self::new(cols, rows, square_mm)
    }

    /// Number of inner corners.
    pub fn corner_count(&self) -> usize {
        (self.cols * self.rows) as usize
    }

    /// The inner corners in the board frame, mm, in OpenCV's order (row by row).
    pub fn object_points(&self) -> Vec<Point3<f64>> {
        (0..self.rows)
            .flat_map(|j| {
                (0..self.cols).map(move |i| {
                    Point3::new(i as f64 * self.square_mm, j as f64 * self.square_mm, 0.0)
                })
            })
            .collect()
    }

    /// Whether the board looks different when turned by 180° (`cols + rows` odd, e.g. 9×6): only
    /// then can the corners of each image be put in the same order for both cameras from the
    /// colours alone. A symmetric board still calibrates as long as the detector orders both
    /// images of a pair alike, which it does for moderate tilts.
    pub fn is_asymmetric(&self) -> bool {
        (self.cols + self.rows) % 2 == 1
    }

    /// Whether the square `(i, j)` (between inner corners `i..i+1` along x, `j..j+1` along y;
    /// `-1` and `cols`/`rows` are the outer squares) is dark. The first inner square `(0, 0)`
    /// is dark: the convention the detector's corner order is normalised to.
    pub fn is_dark(i: i64, j: i64) -> bool {
        (i + j).rem_euclid(2) == 0
    }
}

impl std::fmt::Display for Board {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}x{} inner corners, {} mm squares",
            self.cols, self.rows, self.square_mm
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_checks() {
        let b = Board::parse("9x6", 30.0).unwrap();
        assert_eq!((b.cols, b.rows, b.corner_count()), (9, 6, 54));
        assert!(b.is_asymmetric());
        assert!(!Board::parse("8X6", 25.0).unwrap().is_asymmetric());
        for bad in ["9", "9x", "x6", "9x6x2", "ax6", "2x6", "9x-6"] {
            let err = Board::parse(bad, 30.0).unwrap_err();
            assert!(matches!(err, CalibrateError::Board(_)), "{bad}: {err}");
        }
        assert!(Board::parse("9x6", 0.0).is_err());
        assert!(Board::parse("9x6", f64::NAN).is_err());
    }

    #[test]
    fn object_points_are_row_major_in_mm() {
        let b = Board::new(3, 4, 25.0).unwrap();
        let p = b.object_points();
        assert_eq!(p.len(), 12);
        assert_eq!(p[1], Point3::new(25.0, 0.0, 0.0));
        assert_eq!(p[3], Point3::new(0.0, 25.0, 0.0));
        assert_eq!(p[11], Point3::new(50.0, 75.0, 0.0));
        assert!(Board::is_dark(0, 0) && !Board::is_dark(1, 0) && Board::is_dark(-1, -1));
    }
}
