//! File formats read and written by `grab`: images (PGM, PNG), the stereo calibration JSON of the
//! contracts, and NPY arrays.

pub mod calib;
pub mod image;
pub mod npy;
pub mod obj;
