//! Borrowed 8-bit luminance images and stereo pairs, validated once at the boundary.

use crate::time::Instant;

/// Why an image buffer was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageError {
    /// Width or height is zero.
    ZeroSize,
    /// The image is smaller than the operation needs (for example 3×3 for a Sobel filter).
    TooSmall {
        /// Smallest width accepted.
        min_width: usize,
        /// Smallest height accepted.
        min_height: usize,
    },
    /// The stride (bytes from one row to the next) is shorter than the width.
    StrideTooShort,
    /// The buffer holds fewer bytes than `stride·(height−1) + width`.
    BufferTooShort {
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        got: usize,
    },
    /// Two images that must agree in size do not.
    SizeMismatch,
}

impl core::fmt::Display for ImageError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ImageError::ZeroSize => write!(f, "image has zero width or height"),
            ImageError::TooSmall {
                min_width,
                min_height,
            } => write!(f, "image is smaller than {min_width}x{min_height}"),
            ImageError::StrideTooShort => write!(f, "stride is shorter than the width"),
            ImageError::BufferTooShort { needed, got } => {
                write!(f, "image buffer holds {got} bytes, {needed} needed")
            }
            ImageError::SizeMismatch => write!(f, "image sizes differ"),
        }
    }
}

/// The bytes a buffer of `got` bytes must hold for `height` rows of `row_bytes` bytes, `stride`
/// bytes apart: `stride·(height − 1) + row_bytes`. The one size check behind every image view of
/// the crate (gray images, CNS images, CNS outputs): zero sizes, strides shorter than a row and
/// short (or unaddressable) buffers are typed errors.
///
/// ```
/// use grab_core::image::{buffer_len, ImageError};
/// assert_eq!(buffer_len(4, 3, 5, 14), Ok(14));
/// assert_eq!(buffer_len(4, 0, 5, 14), Err(ImageError::ZeroSize));
/// assert_eq!(buffer_len(4, 3, 3, 14), Err(ImageError::StrideTooShort));
/// assert_eq!(buffer_len(4, 3, 5, 13), Err(ImageError::BufferTooShort { needed: 14, got: 13 }));
/// assert!(buffer_len(4, usize::MAX, 5, 14).is_err());
/// ```
pub fn buffer_len(
    row_bytes: usize,
    height: usize,
    stride: usize,
    got: usize,
) -> Result<usize, ImageError> {
    if row_bytes == 0 || height == 0 {
        return Err(ImageError::ZeroSize);
    }
    if stride < row_bytes {
        return Err(ImageError::StrideTooShort);
    }
    let needed = stride
        .checked_mul(height - 1)
        .and_then(|n| n.checked_add(row_bytes))
        .ok_or(ImageError::BufferTooShort {
            needed: usize::MAX,
            got,
        })?;
    if got < needed {
        return Err(ImageError::BufferTooShort { needed, got });
    }
    Ok(needed)
}

/// A borrowed 8-bit luminance image: `height` rows of `width` bytes, `stride` bytes apart.
///
/// Construct it with [`GrayImage::new_checked`]; afterwards every pixel access is in bounds.
///
/// ```
/// use grab_core::image::{GrayImage, ImageError};
/// let buf = [0u8; 12];
/// let img = GrayImage::new_checked(&buf, 3, 3, 4).unwrap();
/// assert_eq!(img.row(2).len(), 3);
/// assert_eq!(GrayImage::new_checked(&buf, 3, 3, 2), Err(ImageError::StrideTooShort));
/// assert!(matches!(GrayImage::new_checked(&buf[..10], 4, 3, 4), Err(ImageError::BufferTooShort { .. })));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GrayImage<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> GrayImage<'a> {
    /// Validate sizes against the buffer.
    pub fn new_checked(
        data: &'a [u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, ImageError> {
        buffer_len(width, height, stride, data.len())?;
        Ok(GrayImage {
            data,
            width,
            height,
            stride,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Bytes from one row to the next.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// The underlying bytes (at least `stride·(height−1) + width`).
    pub fn data(&self) -> &'a [u8] {
        self.data
    }

    /// Row `y` (`width` bytes). Panics if `y >= height` (a caller bug, not input).
    pub fn row(&self, y: usize) -> &'a [u8] {
        let start = y * self.stride;
        &self.data[start..start + self.width]
    }

    /// Pixel at `(x, y)`, `None` outside.
    pub fn get(&self, x: usize, y: usize) -> Option<u8> {
        if x < self.width && y < self.height {
            Some(self.data[y * self.stride + x])
        } else {
            None
        }
    }

    /// Reject images smaller than `min_width × min_height`.
    pub fn require_at_least(&self, min_width: usize, min_height: usize) -> Result<(), ImageError> {
        if self.width < min_width || self.height < min_height {
            Err(ImageError::TooSmall {
                min_width,
                min_height,
            })
        } else {
            Ok(())
        }
    }
}

/// One image of a stereo pair with its capture metadata.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraImage<'a> {
    /// The luminance plane.
    pub image: GrayImage<'a>,
    /// When the exposure happened (driver time stamp).
    pub time: Instant,
    /// Exposure time in microseconds.
    pub exposure_us: u32,
}

/// The newest left/right pair, borrowed from the camera's buffers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoPair<'a> {
    /// Left camera.
    pub left: CameraImage<'a>,
    /// Right camera.
    pub right: CameraImage<'a>,
}

impl StereoPair<'_> {
    /// Difference of the two capture time stamps in microseconds.
    pub fn skew_us(&self) -> u64 {
        self.left.time.abs_diff_micros(self.right.time)
    }

    /// The mean of both time stamps (the pair's time).
    pub fn time(&self) -> Instant {
        let (a, b) = (self.left.time.0, self.right.time.0);
        Instant(a.min(b) + a.abs_diff(b) / 2)
    }
}
