//! Stereo capture over V4L2: two cameras, YUYV 640×480 at 30 fps, three mmap buffers each.
//!
//! **Why raw ioctls through `nix` rather than the `v4l` crate:** teams take the *newest* frame by
//! dequeuing until `EAGAIN` and re-queuing the older buffers, and read the driver's buffer time
//! stamp. `v4l`'s streams hide the queue (each `next()` re-queues the previous buffer and blocks for
//! the next one), so neither is possible through them, and its bindings are generated at build
//! time, which complicates the i686 cross build. Eleven ioctls with their structs written out in
//! [`device`] (layouts from `linux/videodev2.h`, sizes checked by tests on each target) are less
//! code than working around that.
//!
//! The logic — format negotiation, newest-frame draining, YUYV → Y into buffers allocated once,
//! left/right pairing by time stamp, the reset after a second without frames, exposure and gain —
//! lives here over the small [`CaptureDevice`] trait, so it is tested with a fake device
//! ([`fake::FakeDevice`]); [`device::V4l2Device`] is the real one.
//!
//! [`V4l2Stereo::read_pair`] never blocks: between 30 Hz frames (the joint bus runs at 83 Hz) it
//! says [`ErrorKind::NoNewFrame`].

pub mod device;
pub mod fake;

use std::io;

use grab_core::image::{CameraImage, GrayImage, StereoPair};
use grab_core::time::Instant;
use grab_hal::camera::{self, check_skew, ErrorKind, StereoCamera, StereoConfig};

/// `V4L2_PIX_FMT_YUYV`: Y0 U Y1 V, 2 bytes per pixel.
pub const PIX_FMT_YUYV: u32 = u32::from_le_bytes(*b"YUYV");

/// A pixel format as the driver reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Format {
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// FourCC.
    pub pixel_format: u32,
    /// Bytes from one row to the next.
    pub bytes_per_line: u32,
    /// Bytes of one frame.
    pub size_image: u32,
}

impl Format {
    /// YUYV at the given size, packed rows.
    pub fn yuyv(width: u32, height: u32) -> Self {
        Format {
            width,
            height,
            pixel_format: PIX_FMT_YUYV,
            bytes_per_line: width * 2,
            size_image: width * height * 2,
        }
    }
}

/// A dequeued buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dequeued {
    /// Buffer index.
    pub index: u32,
    /// Bytes of image data in it.
    pub bytes_used: u32,
    /// Capture time stamp, µs of `CLOCK_MONOTONIC`.
    pub timestamp_us: u64,
    /// The driver's frame counter.
    pub sequence: u32,
    /// The driver flagged the buffer as broken (`V4L2_BUF_FLAG_ERROR`).
    pub error: bool,
}

/// A camera control.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    /// Automatic exposure on (1) or off (0).
    AutoExposure,
    /// Exposure time in units of 100 µs.
    ExposureAbsolute,
    /// Automatic gain on/off.
    AutoGain,
    /// Gain (driver units).
    Gain,
}

/// The device operations the capture logic needs: the V4L2 calls, nothing more.
pub trait CaptureDevice {
    /// `VIDIOC_S_FMT`: ask for a format, get what the driver chose.
    fn set_format(&mut self, want: Format) -> io::Result<Format>;
    /// `VIDIOC_S_PARM`: ask for a frame rate, get what the driver chose.
    fn set_frame_rate(&mut self, fps: u32) -> io::Result<u32>;
    /// Request and map `buffers` buffers, queue them all and start streaming; returns how many the
    /// driver granted.
    fn start(&mut self, buffers: u32) -> io::Result<u32>;
    /// Stop streaming and release the buffers.
    fn stop(&mut self) -> io::Result<()>;
    /// Dequeue one filled buffer without blocking (`None`: nothing ready, `EAGAIN`).
    fn dequeue(&mut self) -> io::Result<Option<Dequeued>>;
    /// The mapped bytes of buffer `index`.
    fn data(&self, index: u32) -> &[u8];
    /// Give buffer `index` back to the driver.
    fn queue(&mut self, index: u32) -> io::Result<()>;
    /// `VIDIOC_S_CTRL`.
    fn set_control(&mut self, control: Control, value: i32) -> io::Result<()>;
    /// Now, µs of `CLOCK_MONOTONIC` (the buffer time stamps' clock).
    fn now_us(&mut self) -> u64;
}

/// Settings of one camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CameraConfig {
    /// Width (NAO: 640).
    pub width: u32,
    /// Height (NAO: 480).
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
    /// Streaming buffers.
    pub buffers: u32,
    /// No frame for this long resets the device (µs).
    pub reset_after_us: u64,
    /// Fixed exposure (µs; `None` leaves the driver's automatic exposure on).
    pub exposure_us: Option<u32>,
    /// Fixed gain (`None` leaves automatic gain on).
    pub gain: Option<i32>,
}

impl Default for CameraConfig {
    /// 640×480 YUYV at 30 fps, 3 buffers, reset after 1 s, automatic exposure and gain.
    fn default() -> Self {
        CameraConfig {
            width: 640,
            height: 480,
            fps: 30,
            buffers: 3,
            reset_after_us: 1_000_000,
            exposure_us: None,
            gain: None,
        }
    }
}

/// Why a camera could not be set up or read.
#[derive(Debug)]
pub enum CaptureError {
    /// The driver does not offer YUYV at the requested size.
    FormatRejected {
        /// What was asked for.
        wanted: Format,
        /// What the driver chose.
        got: Format,
    },
    /// Fewer than two buffers: the newest frame cannot be taken while another is being filled.
    TooFewBuffers(u32),
    /// A device call failed.
    Io(io::Error),
}

impl core::fmt::Display for CaptureError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CaptureError::FormatRejected { wanted, got } => write!(
                f,
                "camera offers {}x{} fourcc {:08x} (stride {}), wanted YUYV {}x{}",
                got.width,
                got.height,
                got.pixel_format,
                got.bytes_per_line,
                wanted.width,
                wanted.height
            ),
            CaptureError::TooFewBuffers(n) => {
                write!(f, "driver granted {n} buffers, at least 2 needed")
            }
            CaptureError::Io(e) => write!(f, "camera device: {e}"),
        }
    }
}

impl std::error::Error for CaptureError {}

impl From<io::Error> for CaptureError {
    fn from(e: io::Error) -> Self {
        CaptureError::Io(e)
    }
}

/// Check what the driver chose against what was asked for.
pub fn negotiate(wanted: Format, got: Format) -> Result<Format, CaptureError> {
    let ok = got.pixel_format == PIX_FMT_YUYV
        && got.width == wanted.width
        && got.height == wanted.height
        && got.bytes_per_line >= got.width * 2
        && u64::from(got.size_image) >= u64::from(got.bytes_per_line) * u64::from(got.height);
    if ok {
        Ok(got)
    } else {
        Err(CaptureError::FormatRejected { wanted, got })
    }
}

/// Copy the Y plane of a YUYV frame (`Y0 U Y1 V`) into `out` (`width·height` bytes, packed).
///
/// ```
/// use grab_hal_nao::v4l2::yuyv_to_y;
/// let frame = [10, 128, 20, 129, 30, 128, 40, 129];
/// let mut y = [0u8; 4];
/// yuyv_to_y(&frame, 2, 2, 4, &mut y).unwrap();
/// assert_eq!(y, [10, 20, 30, 40]);
/// ```
pub fn yuyv_to_y(
    frame: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    out: &mut [u8],
) -> Result<(), ErrorKind> {
    let (Some(row), Some(plane)) = (width.checked_mul(2), width.checked_mul(height)) else {
        return Err(ErrorKind::Device);
    };
    if width == 0 || height == 0 || stride < row || out.len() < plane {
        return Err(ErrorKind::Device);
    }
    match stride
        .checked_mul(height - 1)
        .and_then(|n| n.checked_add(row))
    {
        Some(needed) if frame.len() >= needed => {}
        _ => return Err(ErrorKind::Device),
    }
    for (y, dst) in out.chunks_exact_mut(width).take(height).enumerate() {
        let src = &frame[y * stride..y * stride + width * 2];
        for (d, s) in dst.iter_mut().zip(src.chunks_exact(2)) {
            *d = s[0];
        }
    }
    Ok(())
}

/// Counters of one camera.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CameraStats {
    /// Frames converted.
    pub frames: u64,
    /// Older frames re-queued unread because a newer one was there.
    pub skipped: u64,
    /// Frames the driver lost (gaps in the sequence numbers) or flagged as broken.
    pub dropped: u64,
    /// Resets after the timeout.
    pub resets: u64,
    /// Buffers shorter than a frame.
    pub short_buffers: u64,
}

/// One streaming camera: the newest frame's Y plane in a buffer allocated once.
pub struct Camera<D: CaptureDevice> {
    device: D,
    config: CameraConfig,
    format: Format,
    y: Vec<u8>,
    time_us: u64,
    fresh: bool,
    last_frame_or_start_us: u64,
    last_sequence: Option<u32>,
    stats: CameraStats,
}

impl<D: CaptureDevice> Camera<D> {
    /// Negotiate the format and frame rate, set the controls and start streaming.
    pub fn open(mut device: D, config: CameraConfig) -> Result<Self, CaptureError> {
        // A frame of no rows (or one whose size does not fit V4L2's u32) is not a camera.
        let bytes = u64::from(config.width) * u64::from(config.height) * 2;
        if bytes == 0 || bytes > u64::from(u32::MAX) {
            return Err(CaptureError::Io(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "camera size {}x{} is not a frame size",
                    config.width, config.height
                ),
            )));
        }
        let wanted = Format::yuyv(config.width, config.height);
        let got = device.set_format(wanted)?;
        let format = negotiate(wanted, got)?;
        device.set_frame_rate(config.fps)?;
        apply_controls(&mut device, &config)?;
        let granted = device.start(config.buffers)?;
        if granted < 2 {
            let _ = device.stop();
            return Err(CaptureError::TooFewBuffers(granted));
        }
        let now = device.now_us();
        Ok(Camera {
            device,
            config,
            format,
            y: vec![0; (config.width * config.height) as usize],
            time_us: 0,
            fresh: false,
            last_frame_or_start_us: now,
            last_sequence: None,
            stats: CameraStats::default(),
        })
    }

    /// The negotiated format.
    pub fn format(&self) -> Format {
        self.format
    }

    /// Counters.
    pub fn stats(&self) -> CameraStats {
        self.stats
    }

    /// The device.
    pub fn device_mut(&mut self) -> &mut D {
        &mut self.device
    }

    /// Fix the exposure (µs) and switch automatic exposure off.
    pub fn set_exposure_us(&mut self, us: u32) -> io::Result<()> {
        self.config.exposure_us = Some(us);
        apply_controls(&mut self.device, &self.config)
    }

    /// Fix the gain and switch automatic gain off.
    pub fn set_gain(&mut self, gain: i32) -> io::Result<()> {
        self.config.gain = Some(gain);
        apply_controls(&mut self.device, &self.config)
    }

    /// Take every filled buffer, keep the newest frame's Y plane, re-queue them all.
    ///
    /// `Ok(true)` if a new frame came in. After `reset_after_us` without a frame the stream is
    /// restarted and [`ErrorKind::Timeout`] returned.
    pub fn poll(&mut self) -> Result<bool, ErrorKind> {
        let mut newest: Option<Dequeued> = None;
        let mut result = Ok(());
        loop {
            match self.device.dequeue() {
                Ok(Some(d)) => {
                    if let Some(old) = newest.replace(d) {
                        self.stats.skipped += 1;
                        if self.device.queue(old.index).is_err() {
                            result = Err(ErrorKind::Device);
                        }
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    result = Err(ErrorKind::Device);
                    break;
                }
            }
        }
        let now = self.device.now_us();
        let Some(d) = newest else {
            // A device that keeps failing is reset too, not only one that falls silent.
            if now.saturating_sub(self.last_frame_or_start_us) > self.config.reset_after_us {
                self.reset();
                return Err(ErrorKind::Timeout);
            }
            result?;
            return Ok(false);
        };
        self.last_frame_or_start_us = now;
        if let Some(last) = self.last_sequence {
            self.stats.dropped += u64::from(d.sequence.wrapping_sub(last).saturating_sub(1));
        }
        self.last_sequence = Some(d.sequence);
        let converted = if d.error {
            self.stats.dropped += 1;
            Err(ErrorKind::Dropped)
        } else if (d.bytes_used as usize)
            < self.format.bytes_per_line as usize * (self.format.height as usize - 1)
                + self.format.width as usize * 2
        {
            self.stats.short_buffers += 1;
            Err(ErrorKind::Device)
        } else {
            let data = self.device.data(d.index);
            let used = &data[..(d.bytes_used as usize).min(data.len())];
            yuyv_to_y(
                used,
                self.format.width as usize,
                self.format.height as usize,
                self.format.bytes_per_line as usize,
                &mut self.y,
            )
        };
        let requeued = self.device.queue(d.index);
        converted?;
        requeued.map_err(|_| ErrorKind::Device)?;
        result?;
        self.stats.frames += 1;
        self.time_us = d.timestamp_us;
        self.fresh = true;
        Ok(true)
    }

    fn reset(&mut self) {
        self.stats.resets += 1;
        let _ = self.device.stop();
        let _ = self.device.start(self.config.buffers);
        self.last_frame_or_start_us = self.device.now_us();
        self.last_sequence = None;
        self.fresh = false;
    }

    /// Time stamp (µs of `CLOCK_MONOTONIC`) of the newest frame, and whether it was not handed out.
    pub fn newest(&self) -> (u64, bool) {
        (self.time_us, self.fresh)
    }

    /// The newest Y plane.
    pub fn y_plane(&self) -> &[u8] {
        &self.y
    }

    fn mark_used(&mut self) {
        self.fresh = false;
    }
}

fn apply_controls<D: CaptureDevice>(device: &mut D, config: &CameraConfig) -> io::Result<()> {
    if let Some(us) = config.exposure_us {
        device.set_control(Control::AutoExposure, 0)?;
        device.set_control(Control::ExposureAbsolute, (us / 100).max(1) as i32)?;
    }
    if let Some(g) = config.gain {
        device.set_control(Control::AutoGain, 0)?;
        device.set_control(Control::Gain, g)?;
    }
    Ok(())
}

/// Two cameras as one [`StereoCamera`], pairs matched by buffer time stamp.
pub struct V4l2Stereo<D: CaptureDevice> {
    left: Camera<D>,
    right: Camera<D>,
    stereo: StereoConfig,
    origin_raw_us: u64,
    exposure_us: u32,
}

/// Counters of a stereo camera.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StereoStats {
    /// Left camera.
    pub left: CameraStats,
    /// Right camera.
    pub right: CameraStats,
}

impl<D: CaptureDevice> V4l2Stereo<D> {
    /// Two opened cameras. Buffer time stamps (raw `CLOCK_MONOTONIC` µs) are handed out relative
    /// to `origin_raw_us`, the robot clock's origin
    /// ([`crate::clock::MonotonicClock::origin_raw_us`]).
    pub fn new(
        left: Camera<D>,
        right: Camera<D>,
        stereo: StereoConfig,
        origin_raw_us: u64,
    ) -> Self {
        let exposure_us = left.config.exposure_us.unwrap_or(0);
        V4l2Stereo {
            left,
            right,
            stereo,
            origin_raw_us,
            exposure_us,
        }
    }

    /// Counters of both cameras.
    pub fn stats(&self) -> StereoStats {
        StereoStats {
            left: self.left.stats(),
            right: self.right.stats(),
        }
    }

    /// Both cameras.
    pub fn cameras_mut(&mut self) -> (&mut Camera<D>, &mut Camera<D>) {
        (&mut self.left, &mut self.right)
    }

    /// Fix the exposure of both cameras.
    pub fn set_exposure_us(&mut self, us: u32) -> io::Result<()> {
        self.left.set_exposure_us(us)?;
        self.right.set_exposure_us(us)?;
        self.exposure_us = us;
        Ok(())
    }

    /// Fix the gain of both cameras.
    pub fn set_gain(&mut self, gain: i32) -> io::Result<()> {
        self.left.set_gain(gain)?;
        self.right.set_gain(gain)
    }
}

impl<D: CaptureDevice> StereoCamera for V4l2Stereo<D> {
    type Error = camera::ErrorKind;

    fn read_pair(&mut self) -> Result<StereoPair<'_>, ErrorKind> {
        let l = self.left.poll();
        let r = self.right.poll();
        l?;
        r?;
        let (tl, fl) = self.left.newest();
        let (tr, fr) = self.right.newest();
        if !(fl && fr) {
            return Err(ErrorKind::NoNewFrame);
        }
        if tl.abs_diff(tr) > self.stereo.max_skew_us {
            // The older frame can never get a partner now: drop it, keep waiting for the other.
            if tl < tr {
                self.left.mark_used();
            } else {
                self.right.mark_used();
            }
            return Err(ErrorKind::Skew);
        }
        self.left.mark_used();
        self.right.mark_used();
        let (w, h) = (
            self.left.format.width as usize,
            self.left.format.height as usize,
        );
        let li =
            GrayImage::new_checked(self.left.y_plane(), w, h, w).map_err(|_| ErrorKind::Device)?;
        let ri =
            GrayImage::new_checked(self.right.y_plane(), w, h, w).map_err(|_| ErrorKind::Device)?;
        let pair = StereoPair {
            left: CameraImage {
                image: li,
                time: Instant::from_micros(tl.saturating_sub(self.origin_raw_us)),
                exposure_us: self.exposure_us,
            },
            right: CameraImage {
                image: ri,
                time: Instant::from_micros(tr.saturating_sub(self.origin_raw_us)),
                exposure_us: self.exposure_us,
            },
        };
        check_skew(&pair, &self.stereo)?;
        Ok(pair)
    }
}

#[cfg(test)]
mod tests {
    use super::fake::FakeDevice;
    use super::*;

    fn small() -> CameraConfig {
        CameraConfig {
            width: 8,
            height: 4,
            ..CameraConfig::default()
        }
    }

    #[test]
    fn negotiation_accepts_yuyv_at_the_size_and_rejects_the_rest() {
        let want = Format::yuyv(640, 480);
        assert!(negotiate(want, want).is_ok());
        let padded = Format {
            bytes_per_line: 1344,
            size_image: 1344 * 480,
            ..want
        };
        assert!(negotiate(want, padded).is_ok());
        let mjpeg = Format {
            pixel_format: u32::from_le_bytes(*b"MJPG"),
            ..want
        };
        assert!(matches!(
            negotiate(want, mjpeg),
            Err(CaptureError::FormatRejected { .. })
        ));
        assert!(negotiate(want, Format::yuyv(320, 240)).is_err());
        let short = Format {
            size_image: 100,
            ..want
        };
        assert!(negotiate(want, short).is_err());

        let mut dev = FakeDevice::new();
        dev.offers = Some(Format::yuyv(320, 240));
        let e = Camera::open(dev, CameraConfig::default()).err().unwrap();
        assert!(e.to_string().contains("320x240"), "{e}");
        let mut dev = FakeDevice::new();
        dev.max_buffers = 1;
        assert!(matches!(
            Camera::open(dev, small()),
            Err(CaptureError::TooFewBuffers(1))
        ));
    }

    #[test]
    fn three_buffers_controls_and_the_y_plane() {
        let mut dev = FakeDevice::new();
        dev.max_buffers = 8;
        let config = CameraConfig {
            exposure_us: Some(10_000),
            gain: Some(32),
            ..small()
        };
        let mut cam = Camera::open(dev, config).unwrap();
        assert_eq!(cam.device_mut().queued(), 3);
        assert_eq!(
            cam.device_mut().controls,
            vec![
                (Control::AutoExposure, 0),
                (Control::ExposureAbsolute, 100),
                (Control::AutoGain, 0),
                (Control::Gain, 32)
            ]
        );
        assert_eq!(cam.poll(), Ok(false));
        cam.device_mut().capture(1_000, |x, y| (10 * y + x) as u8);
        assert_eq!(cam.poll(), Ok(true));
        assert_eq!(cam.y_plane()[3 * 8 + 5], 35);
        assert_eq!(cam.newest(), (1_000, true));
        assert_eq!(
            cam.device_mut().queued(),
            3,
            "the buffer went back to the driver"
        );
    }

    #[test]
    fn the_newest_frame_wins_and_older_ones_are_requeued() {
        let mut cam = Camera::open(FakeDevice::new(), small()).unwrap();
        for (k, t) in [10u64, 20, 30].iter().enumerate() {
            assert!(cam.device_mut().capture(*t, |_, _| k as u8));
        }
        // All three buffers are full: a fourth frame is lost by the driver.
        assert!(!cam.device_mut().capture(40, |_, _| 9));
        assert_eq!(cam.poll(), Ok(true));
        assert_eq!(cam.newest().0, 30);
        assert_eq!(cam.y_plane()[0], 2);
        let s = cam.stats();
        assert_eq!((s.skipped, s.frames), (2, 1));
        assert_eq!(cam.device_mut().queued(), 3);
        // The lost frame shows as a sequence gap at the next one.
        cam.device_mut().capture(50, |_, _| 5);
        cam.poll().unwrap();
        assert_eq!(cam.stats().dropped, 1);
    }

    #[test]
    fn broken_and_short_buffers_are_errors_and_go_back() {
        let mut cam = Camera::open(FakeDevice::new(), small()).unwrap();
        cam.device_mut().capture_broken(10, true, 64);
        assert_eq!(cam.poll(), Err(ErrorKind::Dropped));
        cam.device_mut().capture_broken(20, false, 10);
        assert_eq!(cam.poll(), Err(ErrorKind::Device));
        assert_eq!(cam.stats().short_buffers, 1);
        assert_eq!(cam.device_mut().queued(), 3);
    }

    #[test]
    fn a_second_without_frames_resets_the_camera() {
        let mut cam = Camera::open(FakeDevice::new(), small()).unwrap();
        cam.device_mut().now_us = 900_000;
        assert_eq!(cam.poll(), Ok(false));
        cam.device_mut().now_us = 1_000_001;
        assert_eq!(cam.poll(), Err(ErrorKind::Timeout));
        assert_eq!(cam.stats().resets, 1);
        assert_eq!((cam.device_mut().starts, cam.device_mut().stops), (2, 1));
        // The clock restarts at the reset: no second reset right away.
        assert_eq!(cam.poll(), Ok(false));
        // A device that fails (not streaming: dequeue errors) is reset after a second as well.
        cam.device_mut().stop().unwrap();
        assert_eq!(cam.poll(), Err(ErrorKind::Device));
        cam.device_mut().now_us = 2_000_002;
        assert_eq!(cam.poll(), Err(ErrorKind::Timeout));
        assert!(cam.device_mut().streaming());
        assert_eq!(cam.stats().resets, 2);
        cam.device_mut().capture(1_000_100, |_, _| 1);
        assert_eq!(cam.poll(), Ok(true));
    }

    fn stereo(max_skew_us: u64) -> V4l2Stereo<FakeDevice> {
        let l = Camera::open(FakeDevice::new(), small()).unwrap();
        let r = Camera::open(FakeDevice::new(), small()).unwrap();
        V4l2Stereo::new(l, r, StereoConfig { max_skew_us }, 1_000)
    }

    #[test]
    fn pairs_are_matched_by_time_stamp() {
        let mut s = stereo(5_000);
        assert_eq!(s.read_pair().err(), Some(ErrorKind::NoNewFrame));
        s.cameras_mut().0.device_mut().capture(34_333, |_, _| 1);
        // Only the left one so far: wait for its partner.
        assert_eq!(s.read_pair().err(), Some(ErrorKind::NoNewFrame));
        s.cameras_mut().1.device_mut().capture(35_333, |_, _| 2);
        let p = s.read_pair().unwrap();
        assert_eq!(
            p.left.time.as_micros(),
            33_333,
            "relative to the clock origin"
        );
        assert_eq!(p.skew_us(), 1_000);
        assert_eq!(
            (p.left.image.get(0, 0), p.right.image.get(7, 3)),
            (Some(1), Some(2))
        );
        // Handed out once.
        assert_eq!(s.read_pair().err(), Some(ErrorKind::NoNewFrame));
    }

    #[test]
    fn skewed_frames_are_dropped_not_paired() {
        let mut s = stereo(5_000);
        s.cameras_mut().0.device_mut().capture(10_000, |_, _| 1);
        s.cameras_mut().1.device_mut().capture(30_000, |_, _| 2);
        assert_eq!(s.read_pair().err(), Some(ErrorKind::Skew));
        // The stale left frame is gone; the right one pairs with the next left one.
        assert_eq!(s.read_pair().err(), Some(ErrorKind::NoNewFrame));
        s.cameras_mut().0.device_mut().capture(31_000, |_, _| 3);
        let p = s.read_pair().unwrap();
        assert_eq!(p.left.image.get(0, 0), Some(3));
        assert_eq!(p.skew_us(), 1_000);
    }

    #[test]
    fn yuyv_conversion_checks_sizes() {
        let mut y = [0u8; 4];
        assert_eq!(yuyv_to_y(&[0; 7], 2, 2, 4, &mut y), Err(ErrorKind::Device));
        assert_eq!(yuyv_to_y(&[0; 8], 2, 2, 3, &mut y), Err(ErrorKind::Device));
        assert_eq!(
            yuyv_to_y(&[0; 8], 2, 2, 4, &mut y[..3]),
            Err(ErrorKind::Device)
        );
        // A padded stride skips the padding.
        let frame = [1, 0, 2, 0, 99, 99, 3, 0, 4, 0];
        yuyv_to_y(&frame, 2, 2, 6, &mut y).unwrap();
        assert_eq!(y, [1, 2, 3, 4]);
    }

    /// Fuzz finding (`fuzz/FINDINGS.md`): a camera configured with zero rows opened and then
    /// panicked at its first frame (`height - 1` in the short-buffer check); now `open` refuses
    /// zero sizes and sizes whose frame does not fit a u32.
    #[test]
    fn a_camera_of_zero_size_does_not_open() {
        for (width, height) in [(8, 0), (0, 4), (0, 0), (65_536, 65_536)] {
            let cfg = CameraConfig {
                width,
                height,
                ..small()
            };
            assert!(
                matches!(
                    Camera::open(FakeDevice::new(), cfg),
                    Err(CaptureError::Io(_))
                ),
                "{width}x{height}"
            );
        }
        assert!(Camera::open(FakeDevice::new(), small()).is_ok());
    }

    /// Fuzz finding (`fuzz/FINDINGS.md`): a zero width panicked (`chunks_exact_mut(0)`) instead
    /// of being an error; sizes whose products overflow are errors too (on i686 they are not far).
    #[test]
    fn zero_and_overflowing_sizes_are_errors_not_panics() {
        let mut y = [0u8; 4];
        // The input the fuzzer found: width 0, height 39, stride 42.
        assert_eq!(
            yuyv_to_y(&[0; 4], 0, 39, 42, &mut y),
            Err(ErrorKind::Device)
        );
        assert_eq!(yuyv_to_y(&[0; 4], 0, 1, 0, &mut []), Err(ErrorKind::Device));
        assert_eq!(yuyv_to_y(&[0; 4], 2, 0, 4, &mut y), Err(ErrorKind::Device));
        let big = usize::MAX / 2 + 1;
        assert_eq!(
            yuyv_to_y(&[0; 4], big, 1, 4, &mut y),
            Err(ErrorKind::Device)
        );
        assert_eq!(
            yuyv_to_y(&[0; 4], 1, 3, big, &mut y),
            Err(ErrorKind::Device)
        );
        let quarter = usize::MAX / 4;
        assert_eq!(
            yuyv_to_y(&[0; 4], quarter, quarter, usize::MAX, &mut y),
            Err(ErrorKind::Device)
        );
    }
}
