//! [`Plane`]: a single-channel, row-major, tightly packed image.

use crate::error::CoreError;

/// The largest side fringecast accepts for any image (camera, projector or encoded frame).
pub const MAX_SIDE: usize = 16_384;

/// A single-channel image of `T`, row-major and tightly packed: element `(x, y)` is at
/// `data[y * width + x]`. Pixel `(0, 0)` is the top-left pixel, whose centre has coordinates
/// `(0.0, 0.0)` (see the crate docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Plane<T> {
    width: usize,
    height: usize,
    data: Vec<T>,
}

/// Check an image size against [`MAX_SIDE`].
pub fn check_size(width: usize, height: usize) -> Result<(), CoreError> {
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        return Err(CoreError::ImageSize {
            width,
            height,
            max: MAX_SIDE,
        });
    }
    Ok(())
}

impl<T: Clone> Plane<T> {
    /// A `width × height` plane filled with `value`.
    ///
    /// # Panics
    /// If either side is zero or above [`MAX_SIDE`]; use [`Plane::try_new`] for sizes from input.
    pub fn new(width: usize, height: usize, value: T) -> Self {
        match Self::try_new(width, height, value) {
            Ok(p) => p,
            Err(e) => panic!("{e}"),
        }
    }

    /// A `width × height` plane filled with `value`, or an error for an invalid size.
    pub fn try_new(width: usize, height: usize, value: T) -> Result<Self, CoreError> {
        check_size(width, height)?;
        Ok(Self {
            width,
            height,
            data: vec![value; width * height],
        })
    }
}

impl<T> Plane<T> {
    /// Wrap an existing buffer of exactly `width · height` elements.
    pub fn from_vec(width: usize, height: usize, data: Vec<T>) -> Result<Self, CoreError> {
        check_size(width, height)?;
        if data.len() != width * height {
            return Err(CoreError::BufferSize {
                width,
                height,
                expected: width * height,
                actual: data.len(),
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Width in pixels (columns).
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels (rows).
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }

    /// Number of pixels.
    #[inline]
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Always false: planes have at least one pixel.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// `(width, height)`.
    #[inline]
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// All pixels, row-major.
    #[inline]
    pub fn as_slice(&self) -> &[T] {
        &self.data
    }

    /// All pixels, row-major, mutable.
    #[inline]
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// The buffer.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// Row `y`.
    #[inline]
    pub fn row(&self, y: usize) -> &[T] {
        &self.data[y * self.width..(y + 1) * self.width]
    }

    /// Row `y`, mutable.
    #[inline]
    pub fn row_mut(&mut self, y: usize) -> &mut [T] {
        let w = self.width;
        &mut self.data[y * w..(y + 1) * w]
    }

    /// The pixel at `(x, y)`, or `None` outside the image.
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> Option<&T> {
        if x < self.width && y < self.height {
            self.data.get(y * self.width + x)
        } else {
            None
        }
    }
}

impl<T: Copy> Plane<T> {
    /// The pixel at `(x, y)`.
    ///
    /// # Panics
    /// If `(x, y)` is outside the image.
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> T {
        assert!(x < self.width && y < self.height, "pixel out of range");
        self.data[y * self.width + x]
    }

    /// Set the pixel at `(x, y)`.
    ///
    /// # Panics
    /// If `(x, y)` is outside the image.
    #[inline]
    pub fn set(&mut self, x: usize, y: usize, value: T) {
        assert!(x < self.width && y < self.height, "pixel out of range");
        self.data[y * self.width + x] = value;
    }

    /// A new plane with `f` applied to every pixel.
    pub fn map<U>(&self, f: impl FnMut(T) -> U) -> Plane<U> {
        Plane {
            width: self.width,
            height: self.height,
            data: self.data.iter().copied().map(f).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_row_major() {
        let p = Plane::from_vec(3, 2, vec![0, 1, 2, 3, 4, 5]).unwrap();
        assert_eq!(p.at(2, 0), 2);
        assert_eq!(p.at(0, 1), 3);
        assert_eq!(p.row(1), &[3, 4, 5]);
        assert_eq!(p.get(3, 0), None);
    }

    #[test]
    fn wrong_buffer_size_is_an_error() {
        let e = Plane::from_vec(3, 2, vec![0u8; 5]).unwrap_err();
        assert!(e.to_string().contains("expected 3×2 = 6"), "{e}");
        assert!(Plane::<u8>::try_new(0, 2, 0).is_err());
        assert!(Plane::<u8>::try_new(MAX_SIDE + 1, 2, 0).is_err());
    }
}
