//! V4L2 capture: the YUYV → Y conversion (`yuyv_to_y`) with odd strides, short frames and short
//! outputs, and the capture logic (`Camera::open`/`poll`, `V4l2Stereo::read_pair`) over a driver
//! that answers whatever the input says (formats with other sizes and strides, fewer buffers,
//! buffers shorter than a frame, bogus `bytes_used`, broken and repeated buffers, failing calls).
//! A conversion succeeds exactly when the sizes allow it and then copies every Y sample; a frame
//! the camera accepts is the newest buffer's Y plane at the negotiated stride.
#![no_main]

use std::io;

use grab_hal::camera::{StereoCamera, StereoConfig};
use grab_hal_nao::v4l2::{
    yuyv_to_y, Camera, CameraConfig, CaptureDevice, Control, Dequeued, Format, V4l2Stereo,
    PIX_FMT_YUYV,
};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    convert(data);
    let half = data.len() / 2;
    capture(&data[..half], &data[half..]);
});

fn convert(data: &[u8]) {
    let [w, h, pad, out_delta, ..] = *data else {
        return;
    };
    let frame = &data[4..];
    let (w, h) = (w as usize % 40, h as usize % 30);
    // Mostly a sane stride with padding; sometimes one shorter than a row.
    let stride = if pad & 0x80 != 0 {
        (pad & 0x7f) as usize
    } else {
        2 * w + pad as usize
    };
    let out_len = (w * h + (out_delta & 0x0f) as usize).saturating_sub((out_delta >> 4) as usize);
    let mut out = vec![0xAAu8; out_len];
    let r = yuyv_to_y(frame, w, h, stride, &mut out);
    let fits = w >= 1
        && h >= 1
        && stride >= 2 * w
        && out_len >= w * h
        && frame.len() >= stride * (h - 1) + 2 * w;
    assert_eq!(
        r.is_ok(),
        fits,
        "w {w} h {h} stride {stride} out {out_len} frame {}",
        frame.len()
    );
    if r.is_ok() {
        for y in 0..h {
            for x in 0..w {
                assert_eq!(out[y * w + x], frame[y * stride + 2 * x]);
            }
        }
        assert!(
            out[w * h..].iter().all(|&b| b == 0xAA),
            "wrote past the plane"
        );
    }
}

/// A driver scripted by the input.
struct Driver {
    script: Vec<u8>,
    at: usize,
    format: Format,
    buffers: Vec<Vec<u8>>,
    now: u64,
    last: Option<Dequeued>,
}

impl Driver {
    fn byte(&mut self) -> u8 {
        let b = self.script.get(self.at).copied().unwrap_or(0);
        self.at += 1;
        b
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.byte(), self.byte(), self.byte(), self.byte()])
    }
    fn done(&self) -> bool {
        self.at >= self.script.len()
    }
}

impl CaptureDevice for Driver {
    fn set_format(&mut self, want: Format) -> io::Result<Format> {
        let f = match self.byte() % 4 {
            0 => want,
            1 => Format {
                bytes_per_line: want.bytes_per_line + self.byte() as u32,
                size_image: want.size_image.saturating_add(self.u32() % 4096),
                ..want
            },
            2 => Format {
                width: self.byte() as u32 % 20,
                height: self.byte() as u32 % 20,
                pixel_format: if self.byte() & 1 == 0 {
                    PIX_FMT_YUYV
                } else {
                    self.u32()
                },
                bytes_per_line: self.u32() % 256,
                size_image: self.u32() % 8192,
            },
            _ => return Err(io::Error::other("S_FMT failed")),
        };
        self.format = f;
        Ok(f)
    }
    fn set_frame_rate(&mut self, fps: u32) -> io::Result<u32> {
        Ok(fps)
    }
    fn start(&mut self, buffers: u32) -> io::Result<u32> {
        let n = (self.byte() as u32 % 5).min(buffers);
        let size = self.format.size_image as usize;
        self.buffers = (0..n)
            .map(|i| {
                let len = if self.byte() % 4 == 0 {
                    self.byte() as usize * 4
                } else {
                    size
                };
                (0..len)
                    .map(|k| (k as u8).wrapping_mul(31).wrapping_add(i as u8))
                    .collect()
            })
            .collect();
        Ok(n)
    }
    fn stop(&mut self) -> io::Result<()> {
        Ok(())
    }
    fn dequeue(&mut self) -> io::Result<Option<Dequeued>> {
        if self.done() {
            return Ok(None);
        }
        match self.byte() % 8 {
            0 | 1 => Ok(None),
            2 => Err(io::Error::other("DQBUF failed")),
            k => {
                let index = self.byte() as u32 % 6;
                let bytes_used = if k == 3 {
                    self.u32() % 8192
                } else {
                    self.format.size_image
                };
                let d = Dequeued {
                    index,
                    bytes_used,
                    timestamp_us: self.now + self.byte() as u64 * 100,
                    sequence: self.byte() as u32,
                    error: k == 4,
                };
                self.last = Some(d);
                Ok(Some(d))
            }
        }
    }
    fn data(&self, index: u32) -> &[u8] {
        self.buffers.get(index as usize).map_or(&[], |b| b)
    }
    fn queue(&mut self, _index: u32) -> io::Result<()> {
        if self.byte() % 16 == 0 {
            Err(io::Error::other("QBUF failed"))
        } else {
            Ok(())
        }
    }
    fn set_control(&mut self, _control: Control, _value: i32) -> io::Result<()> {
        Ok(())
    }
    fn now_us(&mut self) -> u64 {
        self.now += 1000 * (1 + self.byte() as u64);
        self.now
    }
}

fn driver(script: &[u8]) -> Driver {
    Driver {
        script: script.to_vec(),
        at: 0,
        format: Format::yuyv(0, 0),
        buffers: Vec::new(),
        now: 0,
        last: None,
    }
}

fn config(d: &mut Driver) -> CameraConfig {
    CameraConfig {
        width: d.byte() as u32 % 17,
        height: d.byte() as u32 % 13,
        reset_after_us: 50_000,
        ..CameraConfig::default()
    }
}

fn capture(a: &[u8], b: &[u8]) {
    // One camera, polled until its script ends.
    let mut d = driver(a);
    let cfg = config(&mut d);
    if let Ok(mut cam) = Camera::open(d, cfg) {
        let f = cam.format();
        assert_eq!(
            (f.width, f.height, f.pixel_format),
            (cfg.width, cfg.height, PIX_FMT_YUYV)
        );
        for _ in 0..64 {
            let before = cam.stats().frames;
            let r = cam.poll();
            if r == Ok(true) {
                assert_eq!(cam.stats().frames, before + 1);
                let d = cam
                    .device_mut()
                    .last
                    .expect("a frame came from a dequeued buffer");
                let buf = cam.device_mut().data(d.index).to_vec();
                let (w, h, bpl) = (
                    f.width as usize,
                    f.height as usize,
                    f.bytes_per_line as usize,
                );
                let y = cam.y_plane();
                assert_eq!(y.len(), w * h);
                for row in 0..h {
                    for x in 0..w {
                        assert_eq!(y[row * w + x], buf[row * bpl + 2 * x]);
                    }
                }
            }
            if cam.device_mut().done() {
                break;
            }
        }
    }
    // Two cameras as a stereo head.
    let (mut l, mut r) = (driver(a), driver(b));
    let cfg = config(&mut l);
    let _ = config(&mut r);
    let (Ok(left), Ok(right)) = (Camera::open(l, cfg), Camera::open(r, cfg)) else {
        return;
    };
    let stereo = StereoConfig::default();
    let mut head = V4l2Stereo::new(left, right, stereo, 0);
    for _ in 0..64 {
        if let Ok(p) = head.read_pair() {
            assert_eq!(p.left.image.width(), cfg.width as usize);
            assert_eq!(p.right.image.height(), cfg.height as usize);
            assert!(p.skew_us() <= stereo.max_skew_us);
        }
        let (cl, cr) = head.cameras_mut();
        if cl.device_mut().done() && cr.device_mut().done() {
            break;
        }
    }
}
