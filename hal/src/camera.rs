//! The stereo camera: the newest left/right pair, borrowed from the driver's buffers.

use core::fmt::Debug;
use grab_core::image::StereoPair;

/// What kind of camera failure happened.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// No pair newer than the last one handed out yet (not a fault: try next cycle).
    NoNewFrame,
    /// A frame was lost (driver dropped it, or one camera delivered and the other did not).
    Dropped,
    /// The two images' capture time stamps differ by more than the configured skew.
    Skew,
    /// The device did not deliver within its timeout (the driver resets it).
    Timeout,
    /// The device reported a failure or delivered an unusable buffer.
    Device,
    /// Something else.
    Other,
}

/// A camera error that says what kind it is.
pub trait Error: Debug {
    /// The kind of this error.
    fn kind(&self) -> ErrorKind;
}

impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}

impl Error for core::convert::Infallible {
    fn kind(&self) -> ErrorKind {
        match *self {}
    }
}

/// Settings every stereo camera honours.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StereoConfig {
    /// Largest accepted difference of the two capture time stamps, µs. A pair beyond it is an
    /// [`ErrorKind::Skew`] error, never silently accepted.
    pub max_skew_us: u64,
}

impl Default for StereoConfig {
    /// 5 ms: a sixth of a 30 Hz frame period.
    fn default() -> Self {
        StereoConfig { max_skew_us: 5_000 }
    }
}

/// Check a pair against the configured skew.
///
/// ```
/// use grab_hal::camera::{check_skew, ErrorKind, StereoConfig};
/// use grab_core::image::{CameraImage, GrayImage, StereoPair};
/// use grab_core::time::Instant;
/// let px = [0u8; 9];
/// let img = GrayImage::new_checked(&px, 3, 3, 3).unwrap();
/// let cam = |t| CameraImage { image: img, time: Instant::from_micros(t), exposure_us: 10_000 };
/// let cfg = StereoConfig { max_skew_us: 1_000 };
/// assert_eq!(check_skew(&StereoPair { left: cam(0), right: cam(900) }, &cfg), Ok(()));
/// assert_eq!(check_skew(&StereoPair { left: cam(0), right: cam(1_001) }, &cfg), Err(ErrorKind::Skew));
/// ```
pub fn check_skew(pair: &StereoPair<'_>, config: &StereoConfig) -> Result<(), ErrorKind> {
    if pair.skew_us() > config.max_skew_us {
        Err(ErrorKind::Skew)
    } else {
        Ok(())
    }
}

/// A stereo camera.
///
/// [`read_pair`](StereoCamera::read_pair) hands out the newest pair without allocating: the
/// images borrow the driver's buffers until the next call. It returns [`ErrorKind::NoNewFrame`]
/// when nothing newer than the previous pair exists, and [`ErrorKind::Skew`] (see [`check_skew`])
/// when the two time stamps are too far apart.
///
/// ```
/// use grab_hal::camera::{ErrorKind, StereoCamera};
/// use grab_core::image::{CameraImage, GrayImage, StereoPair};
/// use grab_core::time::Instant;
///
/// /// Always the same grey pair, a new one every call.
/// struct Grey { px: [u8; 16], t: u64 }
/// impl StereoCamera for Grey {
///     type Error = ErrorKind;
///     fn read_pair(&mut self) -> Result<StereoPair<'_>, ErrorKind> {
///         self.t += 33_333;
///         let image = GrayImage::new_checked(&self.px, 4, 4, 4).map_err(|_| ErrorKind::Device)?;
///         let cam = CameraImage { image, time: Instant::from_micros(self.t), exposure_us: 5_000 };
///         Ok(StereoPair { left: cam, right: cam })
///     }
/// }
/// let mut c = Grey { px: [128; 16], t: 0 };
/// assert_eq!(c.read_pair().unwrap().left.image.width(), 4);
/// ```
pub trait StereoCamera {
    /// The error type.
    type Error: Error;

    /// The newest stereo pair.
    fn read_pair(&mut self) -> Result<StereoPair<'_>, Self::Error>;
}

impl<T: StereoCamera + ?Sized> StereoCamera for &mut T {
    type Error = T::Error;
    fn read_pair(&mut self) -> Result<StereoPair<'_>, Self::Error> {
        T::read_pair(self)
    }
}
