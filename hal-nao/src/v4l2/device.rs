//! The real V4L2 device: `open`, eleven ioctls and `mmap` through `nix`.
//!
//! The structs mirror `linux/videodev2.h` field by field (`#[repr(C)]`, kernel ABI); their sizes
//! are checked in the tests for both x86_64 (NAO V6) and i686 (NAO V4/V5), and the ioctl numbers
//! are derived from those sizes by `nix`'s macros exactly as the kernel's `_IOWR` does.
//! This is the only module of the crate with `unsafe`: the ioctls and the buffer mappings.
#![allow(unsafe_code)]

use std::ffi::c_void;
use std::io;
use std::num::NonZeroUsize;
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::path::Path;
use std::ptr::NonNull;

use nix::fcntl::{open, OFlag};
use nix::sys::mman::{mmap, munmap, MapFlags, ProtFlags};
use nix::sys::stat::Mode;

use super::{CaptureDevice, Control, Dequeued, Format};

const BUF_TYPE_VIDEO_CAPTURE: u32 = 1;
const MEMORY_MMAP: u32 = 1;
const FIELD_NONE: u32 = 1;
const BUF_FLAG_ERROR: u32 = 0x0040;

const CID_EXPOSURE_AUTO: u32 = 0x009a_0901;
const CID_EXPOSURE_ABSOLUTE: u32 = 0x009a_0902;
const CID_AUTOGAIN: u32 = 0x0098_0912;
const CID_GAIN: u32 = 0x0098_0913;
/// `V4L2_EXPOSURE_MANUAL` / `V4L2_EXPOSURE_AUTO` values of `CID_EXPOSURE_AUTO`.
const EXPOSURE_MANUAL: i32 = 1;
const EXPOSURE_AUTO: i32 = 0;

/// `struct v4l2_pix_format`.
#[repr(C)]
#[derive(Clone, Copy, Default)]
#[allow(dead_code)] // every field is part of the kernel ABI, read or not
struct PixFormat {
    width: u32,
    height: u32,
    pixelformat: u32,
    field: u32,
    bytesperline: u32,
    sizeimage: u32,
    colorspace: u32,
    priv_: u32,
    flags: u32,
    ycbcr_enc: u32,
    quantization: u32,
    xfer_func: u32,
}

/// The 200-byte union of `struct v4l2_format` (pointer-aligned: `v4l2_window` holds pointers).
#[repr(C)]
#[derive(Clone, Copy)]
#[allow(dead_code)] // every field is part of the kernel ABI, read or not
union FormatUnion {
    pix: PixFormat,
    raw: [u8; 200],
    _align: [usize; 0],
}

/// `struct v4l2_format`.
#[repr(C)]
#[derive(Clone, Copy)]
#[allow(dead_code)] // every field is part of the kernel ABI, read or not
struct V4l2Format {
    type_: u32,
    fmt: FormatUnion,
}

/// `struct v4l2_requestbuffers`.
#[repr(C)]
#[derive(Clone, Copy, Default)]
#[allow(dead_code)] // every field is part of the kernel ABI, read or not
struct RequestBuffers {
    count: u32,
    type_: u32,
    memory: u32,
    capabilities: u32,
    flags: u8,
    reserved: [u8; 3],
}

/// `struct v4l2_timecode`.
#[repr(C)]
#[derive(Clone, Copy, Default)]
#[allow(dead_code)] // every field is part of the kernel ABI, read or not
struct Timecode {
    type_: u32,
    flags: u32,
    frames: u8,
    seconds: u8,
    minutes: u8,
    hours: u8,
    userbits: [u8; 4],
}

/// The `m` union of `struct v4l2_buffer`.
#[repr(C)]
#[derive(Clone, Copy)]
#[allow(dead_code)] // every field is part of the kernel ABI, read or not
union BufferM {
    offset: u32,
    userptr: libc_ulong,
    planes: *mut c_void,
    fd: i32,
}

#[allow(non_camel_case_types)]
type libc_ulong = nix::libc::c_ulong;

/// `struct v4l2_buffer`.
#[repr(C)]
#[derive(Clone, Copy)]
#[allow(dead_code)] // every field is part of the kernel ABI, read or not
struct Buffer {
    index: u32,
    type_: u32,
    bytesused: u32,
    flags: u32,
    field: u32,
    timestamp: nix::libc::timeval,
    timecode: Timecode,
    sequence: u32,
    memory: u32,
    m: BufferM,
    length: u32,
    reserved2: u32,
    request_fd: i32,
}

/// `struct v4l2_fract`.
#[repr(C)]
#[derive(Clone, Copy, Default)]
#[allow(dead_code)] // every field is part of the kernel ABI, read or not
struct Fract {
    numerator: u32,
    denominator: u32,
}

/// `struct v4l2_captureparm`.
#[repr(C)]
#[derive(Clone, Copy, Default)]
#[allow(dead_code)] // every field is part of the kernel ABI, read or not
struct CaptureParm {
    capability: u32,
    capturemode: u32,
    timeperframe: Fract,
    extendedmode: u32,
    readbuffers: u32,
    reserved: [u32; 4],
}

/// The 200-byte union of `struct v4l2_streamparm`.
#[repr(C)]
#[derive(Clone, Copy)]
#[allow(dead_code)] // every field is part of the kernel ABI, read or not
union ParmUnion {
    capture: CaptureParm,
    raw: [u8; 200],
}

/// `struct v4l2_streamparm`.
#[repr(C)]
#[derive(Clone, Copy)]
#[allow(dead_code)] // every field is part of the kernel ABI, read or not
struct StreamParm {
    type_: u32,
    parm: ParmUnion,
}

/// `struct v4l2_control`.
#[repr(C)]
#[derive(Clone, Copy, Default)]
#[allow(dead_code)] // every field is part of the kernel ABI, read or not
struct V4l2Control {
    id: u32,
    value: i32,
}

mod ioctls {
    use super::*;
    nix::ioctl_readwrite!(vidioc_s_fmt, b'V', 5, V4l2Format);
    nix::ioctl_readwrite!(vidioc_reqbufs, b'V', 8, RequestBuffers);
    nix::ioctl_readwrite!(vidioc_querybuf, b'V', 9, Buffer);
    nix::ioctl_readwrite!(vidioc_qbuf, b'V', 15, Buffer);
    nix::ioctl_readwrite!(vidioc_dqbuf, b'V', 17, Buffer);
    nix::ioctl_write_ptr!(vidioc_streamon, b'V', 18, i32);
    nix::ioctl_write_ptr!(vidioc_streamoff, b'V', 19, i32);
    nix::ioctl_readwrite!(vidioc_s_parm, b'V', 22, StreamParm);
    nix::ioctl_readwrite!(vidioc_s_ctrl, b'V', 28, V4l2Control);
}
use ioctls::*;

fn zeroed_buffer() -> Buffer {
    // SAFETY: `Buffer` is plain old data (integers, a timeval, a union of integers and a raw
    // pointer); all-zero bytes are a valid value of each field, as the kernel ABI intends.
    unsafe { std::mem::zeroed() }
}

struct Mapping {
    ptr: NonNull<c_void>,
    len: usize,
}

/// One V4L2 capture device (`/dev/video0`, `/dev/video-top`, ...), mmap streaming.
pub struct V4l2Device {
    fd: OwnedFd,
    maps: Vec<Mapping>,
}

// SAFETY: the mappings are owned by this struct only and used through `&self`/`&mut self`.
unsafe impl Send for V4l2Device {}

impl V4l2Device {
    /// Open the device non-blocking (dequeuing must say `EAGAIN` when nothing is ready).
    pub fn open(path: &Path) -> io::Result<Self> {
        let fd: OwnedFd = open(
            path,
            OFlag::O_RDWR | OFlag::O_NONBLOCK | OFlag::O_CLOEXEC,
            Mode::empty(),
        )?;
        Ok(V4l2Device {
            fd,
            maps: Vec::new(),
        })
    }

    fn raw(&self) -> i32 {
        self.fd.as_raw_fd()
    }

    fn unmap_all(&mut self) {
        for m in self.maps.drain(..) {
            // SAFETY: `ptr`/`len` are exactly what `mmap` returned; no slice into it outlives
            // this call (slices borrow `self`).
            let _ = unsafe { munmap(m.ptr, m.len) };
        }
    }
}

impl Drop for V4l2Device {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

fn errno(e: nix::errno::Errno) -> io::Error {
    io::Error::from_raw_os_error(e as i32)
}

impl CaptureDevice for V4l2Device {
    fn set_format(&mut self, want: Format) -> io::Result<Format> {
        let mut f = V4l2Format {
            type_: BUF_TYPE_VIDEO_CAPTURE,
            fmt: FormatUnion { raw: [0; 200] },
        };
        f.fmt.pix = PixFormat {
            width: want.width,
            height: want.height,
            pixelformat: want.pixel_format,
            field: FIELD_NONE,
            bytesperline: want.bytes_per_line,
            sizeimage: want.size_image,
            ..PixFormat::default()
        };
        // SAFETY: `f` is a valid, initialised `v4l2_format` the kernel reads and writes.
        unsafe { vidioc_s_fmt(self.raw(), &mut f) }.map_err(errno)?;
        // SAFETY: for a capture type the kernel fills the `pix` member.
        let p = unsafe { f.fmt.pix };
        Ok(Format {
            width: p.width,
            height: p.height,
            pixel_format: p.pixelformat,
            bytes_per_line: p.bytesperline,
            size_image: p.sizeimage,
        })
    }

    fn set_frame_rate(&mut self, fps: u32) -> io::Result<u32> {
        let mut p = StreamParm {
            type_: BUF_TYPE_VIDEO_CAPTURE,
            parm: ParmUnion { raw: [0; 200] },
        };
        p.parm.capture = CaptureParm {
            timeperframe: Fract {
                numerator: 1,
                denominator: fps.max(1),
            },
            ..CaptureParm::default()
        };
        // SAFETY: `p` is a valid, initialised `v4l2_streamparm`.
        unsafe { vidioc_s_parm(self.raw(), &mut p) }.map_err(errno)?;
        // SAFETY: for a capture type the kernel fills the `capture` member.
        let t = unsafe { p.parm.capture.timeperframe };
        Ok(t.denominator.checked_div(t.numerator).unwrap_or(fps))
    }

    fn start(&mut self, buffers: u32) -> io::Result<u32> {
        let mut req = RequestBuffers {
            count: buffers,
            type_: BUF_TYPE_VIDEO_CAPTURE,
            memory: MEMORY_MMAP,
            ..RequestBuffers::default()
        };
        // SAFETY: `req` is a valid `v4l2_requestbuffers`.
        unsafe { vidioc_reqbufs(self.raw(), &mut req) }.map_err(errno)?;
        for index in 0..req.count {
            let mut b = zeroed_buffer();
            b.index = index;
            b.type_ = BUF_TYPE_VIDEO_CAPTURE;
            b.memory = MEMORY_MMAP;
            // SAFETY: `b` is a valid `v4l2_buffer` for an index the driver granted.
            unsafe { vidioc_querybuf(self.raw(), &mut b) }.map_err(errno)?;
            // SAFETY: for MMAP buffers the kernel sets the `offset` member.
            let offset = unsafe { b.m.offset };
            let len = NonZeroUsize::new(b.length as usize)
                .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidData, "empty buffer"))?;
            // SAFETY: a shared read-write mapping of the driver's buffer at the offset and
            // length it reported; unmapped in `stop`/`drop`, never aliased mutably by us.
            let ptr = unsafe {
                mmap(
                    None,
                    len,
                    ProtFlags::PROT_READ | ProtFlags::PROT_WRITE,
                    MapFlags::MAP_SHARED,
                    self.fd.as_fd(),
                    offset as nix::libc::off_t,
                )
            }
            .map_err(errno)?;
            self.maps.push(Mapping {
                ptr,
                len: len.get(),
            });
            self.queue(index)?;
        }
        let t = BUF_TYPE_VIDEO_CAPTURE as i32;
        // SAFETY: STREAMON reads one int, the buffer type.
        unsafe { vidioc_streamon(self.raw(), &t) }.map_err(errno)?;
        Ok(req.count)
    }

    fn stop(&mut self) -> io::Result<()> {
        let t = BUF_TYPE_VIDEO_CAPTURE as i32;
        // SAFETY: STREAMOFF reads one int, the buffer type.
        let r = unsafe { vidioc_streamoff(self.raw(), &t) };
        self.unmap_all();
        let mut req = RequestBuffers {
            count: 0,
            type_: BUF_TYPE_VIDEO_CAPTURE,
            memory: MEMORY_MMAP,
            ..RequestBuffers::default()
        };
        // SAFETY: count 0 releases the buffers; `req` is valid.
        let _ = unsafe { vidioc_reqbufs(self.raw(), &mut req) };
        r.map(|_| ()).map_err(errno)
    }

    fn dequeue(&mut self) -> io::Result<Option<Dequeued>> {
        let mut b = zeroed_buffer();
        b.type_ = BUF_TYPE_VIDEO_CAPTURE;
        b.memory = MEMORY_MMAP;
        // SAFETY: `b` is a valid `v4l2_buffer` the kernel fills.
        match unsafe { vidioc_dqbuf(self.raw(), &mut b) } {
            Ok(_) => Ok(Some(Dequeued {
                index: b.index,
                bytes_used: b.bytesused,
                timestamp_us: (b.timestamp.tv_sec as u64)
                    .saturating_mul(1_000_000)
                    .saturating_add(b.timestamp.tv_usec as u64),
                sequence: b.sequence,
                error: b.flags & BUF_FLAG_ERROR != 0,
            })),
            Err(nix::errno::Errno::EAGAIN) => Ok(None),
            Err(e) => Err(errno(e)),
        }
    }

    fn data(&self, index: u32) -> &[u8] {
        match self.maps.get(index as usize) {
            // SAFETY: the mapping is live for as long as `self` is borrowed (unmapping needs
            // `&mut self`), `len` bytes long and readable.
            Some(m) => unsafe { std::slice::from_raw_parts(m.ptr.as_ptr() as *const u8, m.len) },
            None => &[],
        }
    }

    fn queue(&mut self, index: u32) -> io::Result<()> {
        let mut b = zeroed_buffer();
        b.index = index;
        b.type_ = BUF_TYPE_VIDEO_CAPTURE;
        b.memory = MEMORY_MMAP;
        // SAFETY: `b` is a valid `v4l2_buffer` naming a granted buffer.
        unsafe { vidioc_qbuf(self.raw(), &mut b) }.map_err(errno)?;
        Ok(())
    }

    fn set_control(&mut self, control: Control, value: i32) -> io::Result<()> {
        let (id, value) = match control {
            Control::AutoExposure => (
                CID_EXPOSURE_AUTO,
                if value != 0 {
                    EXPOSURE_AUTO
                } else {
                    EXPOSURE_MANUAL
                },
            ),
            Control::ExposureAbsolute => (CID_EXPOSURE_ABSOLUTE, value),
            Control::AutoGain => (CID_AUTOGAIN, value),
            Control::Gain => (CID_GAIN, value),
        };
        let mut c = V4l2Control { id, value };
        // SAFETY: `c` is a valid `v4l2_control`.
        unsafe { vidioc_s_ctrl(self.raw(), &mut c) }.map_err(errno)?;
        Ok(())
    }

    fn now_us(&mut self) -> u64 {
        crate::clock::raw_monotonic_us()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn struct_sizes_match_the_kernel_abi() {
        let ptr = std::mem::size_of::<usize>();
        assert_eq!(std::mem::size_of::<PixFormat>(), 48);
        assert_eq!(std::mem::size_of::<RequestBuffers>(), 20);
        assert_eq!(std::mem::size_of::<V4l2Control>(), 8);
        assert_eq!(std::mem::size_of::<StreamParm>(), 204);
        if ptr == 8 {
            assert_eq!(std::mem::size_of::<V4l2Format>(), 208);
            assert_eq!(std::mem::size_of::<Buffer>(), 88);
        } else {
            assert_eq!(std::mem::size_of::<V4l2Format>(), 204);
            assert_eq!(std::mem::size_of::<Buffer>(), 68);
        }
    }

    #[test]
    fn ioctl_numbers_match_videodev2() {
        // The well-known x86_64 values of the kernel headers.
        if std::mem::size_of::<usize>() == 8 {
            assert_eq!(
                nix::request_code_readwrite!(b'V', 5, std::mem::size_of::<V4l2Format>()),
                0xc0d0_5605
            );
            assert_eq!(
                nix::request_code_readwrite!(b'V', 15, std::mem::size_of::<Buffer>()),
                0xc058_560f
            );
            assert_eq!(
                nix::request_code_readwrite!(b'V', 17, std::mem::size_of::<Buffer>()),
                0xc058_5611
            );
        }
        assert_eq!(
            nix::request_code_write!(b'V', 18, std::mem::size_of::<i32>()),
            0x4004_5612
        );
    }

    #[test]
    fn opening_a_missing_device_is_an_error() {
        assert!(V4l2Device::open(Path::new("/nonexistent/video9")).is_err());
    }
}
