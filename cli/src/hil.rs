//! Hardware in the loop without hardware: the simulated NAO as the *other side* of the robot's
//! real interfaces, for `grab robot --sim`.
//!
//! * The joint bus: hal-mock's LoLA server ([`LolaSim`]) serves a [`HilWorld`] — a [`SimNao`]
//!   with the cup world installed (the URDF-judged grasp, the cup on its pedestal) — over the
//!   Unix socket at the robot's 12 ms period. The controller's side is the real [`LolaBus`]
//!   (MessagePack framing, its I/O thread, the late-answer rule).
//! * The cameras: every frame period the world renders the simulated head's view; each image
//!   goes into a [`CameraFeed`] as a YUYV buffer stamped with the `CLOCK_MONOTONIC` time it was
//!   captured, exactly what a V4L2 driver hands out. [`FeedDevice`] is that driver to the real
//!   [`Camera`](grab_hal_nao::v4l2::Camera) and
//!   [`V4l2Stereo`](grab_hal_nao::v4l2::V4l2Stereo) code: newest frame, re-queue, pairing, skew.
//!
//! Nothing on the controller's side knows it is simulated. The world's verdict (held, lifted, no
//! collision, no limit violation) is judged by the mock's own URDF body, not by the controller.
//!
//! [`LolaBus`]: grab_hal_nao::bus::LolaBus

use std::collections::VecDeque;
use std::io;
use std::sync::{Arc, Mutex, MutexGuard};

use grab_core::geometry::Pose;
use grab_core::robot::{JointCommand, JointState};
use grab_hal::bus::JointBus;
use grab_hal::camera::StereoCamera;
use grab_hal_mock::lola_sim::{LolaRobot, LolaSim, LolaSimConfig};
use grab_hal_mock::rng::Rng;
use grab_hal_mock::sim::{SimBus, SimCamera, SimConfig, SimNao};
use grab_hal_mock::world::Body;
use grab_hal_nao::clock::raw_monotonic_us;
use grab_hal_nao::v4l2::{CaptureDevice, Control, Dequeued, Format};

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

struct FeedInner {
    width: u32,
    height: u32,
    /// Buffers queued to the "driver" (empty, waiting for a frame), by index.
    queued: VecDeque<(u32, Vec<u8>)>,
    /// Filled buffers, oldest first.
    filled: VecDeque<(Dequeued, Vec<u8>)>,
    streaming: bool,
    sequence: u32,
    /// Frames that found no queued buffer (the driver drops them).
    lost: u64,
}

/// One simulated camera's driver queue, shared by the world (which fills buffers) and the
/// [`FeedDevice`] (which dequeues and re-queues them). Cheap to clone.
#[derive(Clone)]
pub struct CameraFeed {
    inner: Arc<Mutex<FeedInner>>,
}

/// YUYV chroma of a grey world seen by a colour camera: a faint, seeded tint per column pair
/// (the converter must take only the Y bytes).
fn chroma(x: usize, y: usize) -> (u8, u8) {
    let u = 128u8.wrapping_add(((x / 2 + y) % 7) as u8);
    let v = 128u8.wrapping_sub(((x / 2 + 3 * y) % 5) as u8);
    (u, v)
}

impl CameraFeed {
    /// A feed of `width × height` YUYV frames, not streaming.
    pub fn new(width: u32, height: u32) -> Self {
        CameraFeed {
            inner: Arc::new(Mutex::new(FeedInner {
                width,
                height,
                queued: VecDeque::new(),
                filled: VecDeque::new(),
                streaming: false,
                sequence: 0,
                lost: 0,
            })),
        }
    }

    /// The driver captured a frame with luminance plane `y` (packed rows of the feed's width) at
    /// `timestamp_us` of `CLOCK_MONOTONIC`. `false` if it was lost: not streaming, or no buffer
    /// queued (as a real driver loses it).
    pub fn deliver(&self, timestamp_us: u64, y: &[u8]) -> bool {
        let mut g = lock(&self.inner);
        if !g.streaming {
            return false;
        }
        g.sequence = g.sequence.wrapping_add(1);
        let (w, h) = (g.width as usize, g.height as usize);
        if y.len() < w * h {
            return false;
        }
        let Some((index, mut buf)) = g.queued.pop_front() else {
            g.lost += 1;
            return false;
        };
        buf.resize(w * h * 2, 0);
        for row in 0..h {
            let src = &y[row * w..(row + 1) * w];
            let dst = &mut buf[row * w * 2..(row + 1) * w * 2];
            for (x, (px, out)) in src.iter().zip(dst.chunks_exact_mut(2)).enumerate() {
                let (u, v) = chroma(x, row);
                out[0] = *px;
                out[1] = if x % 2 == 0 { u } else { v };
            }
        }
        let d = Dequeued {
            index,
            bytes_used: (w * h * 2) as u32,
            timestamp_us,
            sequence: g.sequence,
            error: false,
        };
        g.filled.push_back((d, buf));
        true
    }

    /// Frames lost for want of a queued buffer.
    pub fn lost(&self) -> u64 {
        lock(&self.inner).lost
    }
}

/// The V4L2 device of a [`CameraFeed`]: what the real capture code talks to.
pub struct FeedDevice {
    feed: CameraFeed,
    /// Dequeued buffers (held by the capture code until it queues them again), by index.
    held: Vec<Option<Vec<u8>>>,
}

impl FeedDevice {
    /// The device of `feed`.
    pub fn new(feed: CameraFeed) -> Self {
        FeedDevice {
            feed,
            held: Vec::new(),
        }
    }
}

impl CaptureDevice for FeedDevice {
    fn set_format(&mut self, want: Format) -> io::Result<Format> {
        // The simulated sensor has one mode: the feed's size in YUYV.
        let g = lock(&self.feed.inner);
        let _ = want;
        Ok(Format::yuyv(g.width, g.height))
    }

    fn set_frame_rate(&mut self, fps: u32) -> io::Result<u32> {
        // The world renders at 30 Hz whatever is asked.
        let _ = fps;
        Ok(30)
    }

    fn start(&mut self, buffers: u32) -> io::Result<u32> {
        let mut g = lock(&self.feed.inner);
        let n = buffers.clamp(1, 8);
        let size = (g.width * g.height * 2) as usize;
        g.queued = (0..n).map(|i| (i, vec![0u8; size])).collect();
        g.filled.clear();
        g.streaming = true;
        self.held = (0..n).map(|_| None).collect();
        Ok(n)
    }

    fn stop(&mut self) -> io::Result<()> {
        let mut g = lock(&self.feed.inner);
        g.streaming = false;
        g.queued.clear();
        g.filled.clear();
        self.held.clear();
        Ok(())
    }

    fn dequeue(&mut self) -> io::Result<Option<Dequeued>> {
        let mut g = lock(&self.feed.inner);
        if !g.streaming {
            return Err(io::Error::other("not streaming"));
        }
        let Some((d, buf)) = g.filled.pop_front() else {
            return Ok(None);
        };
        if let Some(slot) = self.held.get_mut(d.index as usize) {
            *slot = Some(buf);
        }
        Ok(Some(d))
    }

    fn data(&self, index: u32) -> &[u8] {
        self.held
            .get(index as usize)
            .and_then(|b| b.as_deref())
            .unwrap_or(&[])
    }

    fn queue(&mut self, index: u32) -> io::Result<()> {
        let buf = self
            .held
            .get_mut(index as usize)
            .and_then(Option::take)
            .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "buffer not dequeued"))?;
        lock(&self.feed.inner).queued.push_back((index, buf));
        Ok(())
    }

    fn set_control(&mut self, _control: Control, _value: i32) -> io::Result<()> {
        Ok(())
    }

    fn now_us(&mut self) -> u64 {
        raw_monotonic_us()
    }
}

/// What the world says about the grasp (updated every period).
#[derive(Clone, Debug, Default)]
pub struct WorldReport {
    /// Held and lifted, no collision: the mock's own judgement.
    pub success: bool,
    /// Finger contact episodes.
    pub collisions: u32,
    /// Commands outside the joint or speed limits, counted by the simulated robot.
    pub limit_violations: u64,
    /// The mock's account of the cup.
    pub account: String,
    /// Pairs rendered.
    pub frames: u64,
    /// Simulated time, s.
    pub simulated_s: f64,
}

/// The simulated NAO with the cup world, as a [`LolaRobot`]: stepped by the LoLA server, its
/// head's view rendered into the camera feeds.
pub struct HilWorld {
    sim: SimNao,
    world: crate::cup_world::World,
    bus: SimBus,
    camera: SimCamera,
    feeds: [CameraFeed; 2],
    time_scale: f64,
    /// (simulated µs, raw monotonic µs) at the first period: maps capture times to the wall.
    origin: Option<(u64, u64)>,
    report: Arc<Mutex<WorldReport>>,
    last: JointState,
}

impl HilWorld {
    fn new(setup: &HilSetup, feeds: [CameraFeed; 2], report: Arc<Mutex<WorldReport>>) -> Self {
        let sim = SimNao::new(SimConfig {
            seed: setup.sim_seed,
            width: setup.size.0,
            height: setup.size.1,
            ..SimConfig::default()
        });
        let world = crate::cup_world::install(&sim, setup.cup_in_torso, setup.sim_seed)
            .expect("installing the cup world cannot fail");
        let bus = sim.bus();
        let camera = sim.camera();
        HilWorld {
            sim,
            world,
            bus,
            camera,
            feeds,
            time_scale: setup.time_scale,
            origin: None,
            report,
            last: JointState::zeroed(),
        }
    }
}

impl LolaRobot for HilWorld {
    fn tick(&mut self, _period_us: u64, _rng: &mut Rng) -> JointState {
        // The simulated bus steps the world one LoLA period (its own seeded encoder noise).
        if let Ok(s) = self.bus.read_state() {
            self.last = s;
        }
        let now_sim = self.sim.time().as_micros();
        self.origin.get_or_insert((now_sim, raw_monotonic_us()));
        let v = self.world.verdict(&self.sim);
        let mut rep = lock(&self.report);
        rep.success = v.success;
        rep.collisions = v.collisions;
        rep.limit_violations = v.limit_violations;
        rep.account = v.account;
        rep.frames = self.sim.counters().frames;
        rep.simulated_s = now_sim as f64 * 1e-6;
        self.last
    }

    /// The cameras' frame of this period, if one is due: rendered after the state went out, so
    /// the render never delays LoLA's 12 ms rhythm (a camera's image also reaches the driver a
    /// few ms after its exposure).
    fn after_state(&mut self) {
        let Some((sim0, wall0)) = self.origin else {
            return;
        };
        if let Ok(pair) = self.camera.read_pair() {
            // The capture instant on the wall clock the driver stamps with.
            let at = |t: u64| wall0 + (t.saturating_sub(sim0) as f64 / self.time_scale) as u64;
            let (tl, tr) = (
                at(pair.left.time.as_micros()),
                at(pair.right.time.as_micros()),
            );
            let packed = |img: &grab_core::image::GrayImage<'_>| {
                let mut v = Vec::with_capacity(img.width() * img.height());
                for y in 0..img.height() {
                    v.extend_from_slice(img.row(y));
                }
                v
            };
            let (l, r) = (packed(&pair.left.image), packed(&pair.right.image));
            self.feeds[0].deliver(tl, &l);
            self.feeds[1].deliver(tr, &r);
        }
        lock(&self.report).frames = self.sim.counters().frames;
    }

    fn command(&mut self, command: &JointCommand) {
        let _ = self.bus.write_command(command);
    }

    fn body(&self) -> Body {
        self.sim.body()
    }
}

/// How `grab robot --sim` sets up its world.
#[derive(Clone, Copy, Debug)]
pub struct HilSetup {
    /// Where the cup stands (standing torso frame).
    pub cup_in_torso: Pose,
    /// Seed of the simulation (noise, clutter).
    pub sim_seed: u64,
    /// Image size.
    pub size: (usize, usize),
    /// Wall-clock speed-up (1 = the robot's 12 ms period).
    pub time_scale: f64,
}

/// A running hardware-in-the-loop world: the LoLA server on its socket and two camera feeds.
pub struct Hil {
    /// The LoLA server (stop it to end the world).
    pub lola: LolaSim,
    /// Left and right camera feeds (give each to a [`FeedDevice`]).
    pub feeds: [CameraFeed; 2],
    report: Arc<Mutex<WorldReport>>,
}

impl Hil {
    /// Start the world behind `lola` (socket, period, faults) as `setup` says.
    pub fn spawn(lola: LolaSimConfig, setup: HilSetup) -> io::Result<Self> {
        let (w, h) = (setup.size.0 as u32, setup.size.1 as u32);
        let feeds = [CameraFeed::new(w, h), CameraFeed::new(w, h)];
        let report = Arc::new(Mutex::new(WorldReport::default()));
        let make = {
            let feeds = feeds.clone();
            let report = report.clone();
            move || Box::new(HilWorld::new(&setup, feeds, report)) as Box<dyn LolaRobot>
        };
        let lola = LolaSim::spawn_with(lola, make)?;
        Ok(Hil {
            lola,
            feeds,
            report,
        })
    }

    /// The world's verdict so far.
    pub fn report(&self) -> WorldReport {
        lock(&self.report).clone()
    }
}

/// YUYV of a grey `y` plane with the feed's chroma (for tests of the converter path).
pub fn yuyv_of(y: &[u8], width: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(y.len() * 2);
    for (i, px) in y.iter().enumerate() {
        let (x, row) = (i % width, i / width);
        let (u, v) = chroma(x, row);
        out.push(*px);
        out.push(if x % 2 == 0 { u } else { v });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use grab_hal_nao::v4l2::{yuyv_to_y, Camera, CameraConfig};

    #[test]
    fn the_real_capture_code_reads_the_feed_newest_first() {
        let feed = CameraFeed::new(8, 4);
        let config = CameraConfig {
            width: 8,
            height: 4,
            ..CameraConfig::default()
        };
        let mut cam = Camera::open(FeedDevice::new(feed.clone()), config).unwrap();
        assert!(!cam.poll().unwrap(), "nothing captured yet");
        let frame = |v: u8| vec![v; 32];
        assert!(feed.deliver(1_000, &frame(10)));
        assert!(feed.deliver(2_000, &frame(20)));
        assert!(cam.poll().unwrap());
        assert_eq!(cam.newest().0, 2_000, "the newest of two frames");
        assert!(cam.y_plane().iter().all(|p| *p == 20));
        assert_eq!(cam.stats().skipped, 1);
        // Three buffers: a fourth frame without a poll between is lost, as on a driver.
        for k in 0..4 {
            feed.deliver(3_000 + k, &frame(30));
        }
        assert_eq!(feed.lost(), 1);
        assert!(cam.poll().unwrap());
    }

    #[test]
    fn the_chroma_does_not_leak_into_the_luminance() {
        let y: Vec<u8> = (0..48).map(|i| (i * 5) as u8).collect();
        let yuyv = yuyv_of(&y, 8);
        let mut back = vec![0u8; 48];
        yuyv_to_y(&yuyv, 8, 6, 16, &mut back).unwrap();
        assert_eq!(back, y);
    }
}
