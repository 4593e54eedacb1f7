//! A scripted [`CaptureDevice`] for tests: frames appear when the test says so, time is set by
//! the test, and every call is recorded.

use std::collections::VecDeque;
use std::io;

use super::{CaptureDevice, Control, Dequeued, Format};

/// What the fake driver answers and what it was asked.
#[derive(Debug)]
pub struct FakeDevice {
    /// The format the driver picks whatever is asked (`None`: it grants the request).
    pub offers: Option<Format>,
    /// Buffers the driver grants (capped by the request).
    pub max_buffers: u32,
    /// Current time, µs.
    pub now_us: u64,
    /// Controls set, in order.
    pub controls: Vec<(Control, i32)>,
    /// Number of `start` calls.
    pub starts: u32,
    /// Number of `stop` calls.
    pub stops: u32,
    format: Format,
    buffers: Vec<Vec<u8>>,
    queued: VecDeque<u32>,
    filled: VecDeque<Dequeued>,
    streaming: bool,
    sequence: u32,
}

impl FakeDevice {
    /// A driver that grants what is asked, with up to 4 buffers, at time 0.
    pub fn new() -> Self {
        FakeDevice {
            offers: None,
            max_buffers: 4,
            now_us: 0,
            controls: Vec::new(),
            starts: 0,
            stops: 0,
            format: Format::yuyv(0, 0),
            buffers: Vec::new(),
            queued: VecDeque::new(),
            filled: VecDeque::new(),
            streaming: false,
            sequence: 0,
        }
    }

    /// The driver captures a frame at `timestamp_us` whose pixel `(x, y)` has luminance
    /// `luma(x, y)` (chroma bytes are 128). Returns `false` if no buffer was queued (frame lost,
    /// as a real driver loses it).
    pub fn capture(&mut self, timestamp_us: u64, luma: impl Fn(usize, usize) -> u8) -> bool {
        self.sequence = self.sequence.wrapping_add(1);
        let Some(index) = self.queued.pop_front() else {
            return false;
        };
        let f = self.format;
        let buf = &mut self.buffers[index as usize];
        for y in 0..f.height as usize {
            for x in 0..f.width as usize {
                let o = y * f.bytes_per_line as usize + 2 * x;
                buf[o] = luma(x, y);
                buf[o + 1] = 128;
            }
        }
        self.filled.push_back(Dequeued {
            index,
            bytes_used: f.size_image,
            timestamp_us,
            sequence: self.sequence,
            error: false,
        });
        true
    }

    /// Like [`capture`](Self::capture) but the driver flags the buffer as broken, or fills only
    /// `bytes_used` bytes.
    pub fn capture_broken(&mut self, timestamp_us: u64, error: bool, bytes_used: u32) -> bool {
        if !self.capture(timestamp_us, |_, _| 0) {
            return false;
        }
        if let Some(d) = self.filled.back_mut() {
            d.error = error;
            d.bytes_used = bytes_used;
        }
        true
    }

    /// Buffers queued to the driver now.
    pub fn queued(&self) -> usize {
        self.queued.len()
    }

    /// Whether it is streaming.
    pub fn streaming(&self) -> bool {
        self.streaming
    }
}

impl Default for FakeDevice {
    fn default() -> Self {
        Self::new()
    }
}

impl CaptureDevice for FakeDevice {
    fn set_format(&mut self, want: Format) -> io::Result<Format> {
        self.format = self.offers.unwrap_or(want);
        Ok(self.format)
    }

    fn set_frame_rate(&mut self, fps: u32) -> io::Result<u32> {
        Ok(fps)
    }

    fn start(&mut self, buffers: u32) -> io::Result<u32> {
        let n = buffers.min(self.max_buffers);
        self.buffers = (0..n)
            .map(|_| vec![0; self.format.size_image as usize])
            .collect();
        self.queued = (0..n).collect();
        self.filled.clear();
        self.streaming = true;
        self.starts += 1;
        Ok(n)
    }

    fn stop(&mut self) -> io::Result<()> {
        self.streaming = false;
        self.queued.clear();
        self.filled.clear();
        self.stops += 1;
        Ok(())
    }

    fn dequeue(&mut self) -> io::Result<Option<Dequeued>> {
        if !self.streaming {
            return Err(io::Error::other("not streaming"));
        }
        Ok(self.filled.pop_front())
    }

    fn data(&self, index: u32) -> &[u8] {
        &self.buffers[index as usize]
    }

    fn queue(&mut self, index: u32) -> io::Result<()> {
        if index as usize >= self.buffers.len() || self.queued.contains(&index) {
            return Err(io::Error::new(io::ErrorKind::InvalidInput, "bad buffer"));
        }
        self.queued.push_back(index);
        Ok(())
    }

    fn set_control(&mut self, control: Control, value: i32) -> io::Result<()> {
        self.controls.push((control, value));
        Ok(())
    }

    fn now_us(&mut self) -> u64 {
        self.now_us
    }
}
