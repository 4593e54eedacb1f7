//! A monotonic clock.

use core::fmt::Debug;
use grab_core::time::Instant;

/// What kind of clock failure happened.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The clock source is not available.
    Unavailable,
    /// Something else.
    Other,
}

/// A clock error that says what kind it is.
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

/// A monotonic clock in microseconds. Readings never decrease.
pub trait Clock {
    /// The error type.
    type Error: Error;

    /// The current time.
    fn now(&mut self) -> Result<Instant, Self::Error>;
}

impl<T: Clock + ?Sized> Clock for &mut T {
    type Error = T::Error;
    fn now(&mut self) -> Result<Instant, Self::Error> {
        T::now(self)
    }
}
