// controller: drive the whole grasp controller through libgrab_ffi.a on recorded inputs, one
// call per joint-bus cycle, as a robot's own 83 Hz loop would; print each cycle's phase and
// command (the float bits, for a bit-for-bit comparison with the Rust API).
//
//   controller --model M.model --left-map left_20mm.reach --right-map right_20mm.reach
//              --inputs RECORDING [--cycles N] [--quiet]
//
// Build (see ffi/README.md):
//   c++ -std=c++17 -O2 -I ffi/include ffi/examples/controller.cpp
//       target/release/libgrab_ffi.a -lpthread -ldl -lm -o controller
//
// RECORDING (written by the grab-ffi tests from the simulated NAO, little-endian):
//   "GRABREC1", u32 cycles, u32 width, u32 height, f32 fx, fy, cx, cy; then per cycle:
//   u64 now_us; the joint state (u64 time_us, f32 position[25], stiffness[25], temperature[25],
//   current[25]); the command sent the cycle before (f32 position[25], stiffness[25]);
//   u32 has_pair, and with a pair: u64 left_time_us, u64 right_time_us, u32 left_exposure_us,
//   u32 right_exposure_us, width*height bytes left, width*height bytes right (packed).
//
// Output: one line per cycle, "<cycle> <phase> <arm> <25 positions> <25 stiffnesses>", the
// floats as 8 hex digits of their bits; a summary on stderr.
#include <chrono>
#include <cinttypes>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <memory>
#include <new>
#include <stdexcept>
#include <string>
#include <vector>

#include "grab.h"

namespace {

std::vector<uint8_t> read_file(const std::string &path) {
    std::ifstream f(path, std::ios::binary);
    if (!f) throw std::runtime_error("cannot read " + path);
    return std::vector<uint8_t>(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

// Reads the recording's little-endian fields in order.
struct Reader {
    const std::vector<uint8_t> &b;
    size_t at = 0;
    void take(void *out, size_t n) {
        if (b.size() - at < n) throw std::runtime_error("recording truncated");
        std::memcpy(out, b.data() + at, n);
        at += n;
    }
    template <typename T> T get() { T v; take(&v, sizeof v); return v; }
    void floats(float *out, size_t n) { take(out, n * sizeof(float)); }
    const uint8_t *bytes(size_t n) {
        if (b.size() - at < n) throw std::runtime_error("recording truncated");
        const uint8_t *p = b.data() + at;
        at += n;
        return p;
    }
};

uint32_t bits(float x) { uint32_t u; std::memcpy(&u, &x, 4); return u; }

void check(GrabStatus s, const char *what) {
    if (s != GRAB_OK) throw std::runtime_error(std::string(what) + ": " + grab_status_name(s));
}

// Storage with the library's alignment, freed by the deleter (the controller needs no release).
struct AlignedDelete {
    std::size_t align;
    void operator()(void *p) const { ::operator delete(p, std::align_val_t(align)); }
};

// A camera image copied into a padded buffer (stride > width), as a V4L2 driver's might be.
struct PaddedImage {
    std::vector<uint8_t> data;
    uint32_t stride = 0;
    void fill(const uint8_t *packed, uint32_t w, uint32_t h) {
        stride = w + 32;
        data.assign(size_t(stride) * h, 0xAB);
        for (uint32_t y = 0; y < h; y++) std::memcpy(&data[size_t(y) * stride], packed + size_t(y) * w, w);
    }
    GrabImage view(uint32_t w, uint32_t h, uint64_t time_us, uint32_t exposure_us) const {
        GrabImage im{};
        im.data = data.data();
        im.len = size_t(stride) * (h - 1) + w;  // exactly what the last row needs
        im.width = w;
        im.height = h;
        im.stride = stride;
        im.exposure_us = exposure_us;
        im.time_us = time_us;
        return im;
    }
};

int run(int argc, char **argv) {
    std::string model_path, left_path, right_path, inputs_path;
    bool quiet = false;
    uint32_t max_cycles = UINT32_MAX;
    for (int i = 1; i < argc; i++) {
        std::string a = argv[i];
        if (a == "--quiet") { quiet = true; continue; }
        if (i + 1 >= argc) throw std::runtime_error("missing value after " + a);
        std::string v = argv[++i];
        if (a == "--model") model_path = v;
        else if (a == "--left-map") left_path = v;
        else if (a == "--right-map") right_path = v;
        else if (a == "--inputs") inputs_path = v;
        else if (a == "--cycles") max_cycles = uint32_t(std::stoul(v));
        else throw std::runtime_error("unknown argument " + a);
    }
    if (model_path.empty() || inputs_path.empty() || (left_path.empty() && right_path.empty()))
        throw std::runtime_error(
            "usage: controller --model M.model --left-map L.reach --right-map R.reach --inputs REC");
    if (grab_abi_version() != GRAB_ABI_VERSION) throw std::runtime_error("library does not match grab.h");

    // The blobs: borrowed by the controller, so they live until the end of this function.
    const std::vector<uint8_t> model = read_file(model_path);
    const std::vector<uint8_t> left_map = left_path.empty() ? std::vector<uint8_t>() : read_file(left_path);
    const std::vector<uint8_t> right_map = right_path.empty() ? std::vector<uint8_t>() : read_file(right_path);
    const std::vector<uint8_t> rec = read_file(inputs_path);

    Reader in{rec};
    char magic[8];
    in.take(magic, 8);
    if (std::memcmp(magic, "GRABREC1", 8) != 0) throw std::runtime_error("not a GRABREC1 recording");
    const uint32_t recorded = in.get<uint32_t>(), w = in.get<uint32_t>(), h = in.get<uint32_t>();
    const uint32_t cycles = recorded < max_cycles ? recorded : max_cycles;
    GrabIntrinsics k{};
    k.width = w;
    k.height = h;
    k.fx = in.get<float>();
    k.fy = in.get<float>();
    k.cx = in.get<float>();
    k.cy = in.get<float>();

    GrabControllerSetup setup{};
    setup.model = GrabBlob{model.data(), model.size()};
    setup.left_map = GrabBlob{left_map.empty() ? nullptr : left_map.data(), left_map.size()};
    setup.right_map = GrabBlob{right_map.empty() ? nullptr : right_map.data(), right_map.size()};
    setup.cameras.left = k;
    setup.cameras.right = k;
    check(grab_eye_mount_default(&setup.cameras.mount), "grab_eye_mount_default");
    setup.rules = nullptr;      // the mug's grasp rules
    setup.obstacles = nullptr;  // only the object, its support and the legs
    setup.config = nullptr;     // the default settings

    size_t size = 0;
    check(grab_controller_storage_size(w, h, &size), "grab_controller_storage_size");
    const size_t align = grab_controller_storage_align();
    std::unique_ptr<void, AlignedDelete> storage(::operator new(size, std::align_val_t(align)),
                                                 AlignedDelete{align});
    GrabController *ctl = nullptr;
    auto t_init = std::chrono::steady_clock::now();
    check(grab_controller_init(storage.get(), size, &setup, &ctl), "grab_controller_init");
    const double init_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_init).count();

    PaddedImage left, right;
    double total_ms = 0, max_ms = 0;
    uint32_t frames = 0, last_kind = UINT32_MAX;
    std::string phases;
    for (uint32_t c = 0; c < cycles; c++) {
        const uint64_t now = in.get<uint64_t>();
        GrabJointState state{};
        state.time_us = in.get<uint64_t>();
        in.floats(state.position, GRAB_JOINT_COUNT);
        in.floats(state.stiffness, GRAB_JOINT_COUNT);
        in.floats(state.temperature, GRAB_JOINT_COUNT);
        in.floats(state.current, GRAB_JOINT_COUNT);
        GrabJointCommand previous{};
        in.floats(previous.position, GRAB_JOINT_COUNT);
        in.floats(previous.stiffness, GRAB_JOINT_COUNT);
        GrabStereoPair pair{};
        const bool has_pair = in.get<uint32_t>() != 0;
        if (has_pair) {
            const uint64_t tl = in.get<uint64_t>(), tr = in.get<uint64_t>();
            const uint32_t el = in.get<uint32_t>(), er = in.get<uint32_t>();
            left.fill(in.bytes(size_t(w) * h), w, h);
            right.fill(in.bytes(size_t(w) * h), w, h);
            pair.left = left.view(w, h, tl, el);
            pair.right = right.view(w, h, tr, er);
            frames++;
        }

        GrabJointCommand cmd;
        GrabPhase phase;
        auto t0 = std::chrono::steady_clock::now();
        check(grab_controller_step(ctl, now, &state, has_pair ? &pair : nullptr, &previous, &cmd, &phase),
              "grab_controller_step");
        const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        total_ms += ms;
        if (ms > max_ms) max_ms = ms;
        if (phase.kind != last_kind) {
            if (!phases.empty()) phases += " -> ";
            phases += grab_phase_name(phase.kind);
            phases += "@" + std::to_string(c);
            last_kind = phase.kind;
        }
        if (!quiet) {
            std::printf("%" PRIu32 " %s %" PRId32, c, grab_phase_name(phase.kind), phase.arm);
            for (int j = 0; j < GRAB_JOINT_COUNT; j++) std::printf(" %08" PRIx32, bits(cmd.position[j]));
            for (int j = 0; j < GRAB_JOINT_COUNT; j++) std::printf(" %08" PRIx32, bits(cmd.stiffness[j]));
            std::printf("\n");
        }
    }
    if (cycles == recorded && in.at != rec.size()) throw std::runtime_error("recording has trailing bytes");

    GrabControllerStats stats;
    check(grab_controller_stats(ctl, &stats), "grab_controller_stats");
    GrabObjectEstimate object;
    const bool seen = grab_controller_object(ctl, &object) == GRAB_OK;
    std::fprintf(stderr,
                 "controller: %" PRIu32 " cycles, %" PRIu32 " pairs, storage %zu bytes (align %zu), init %.1f ms, "
                 "step mean %.3f ms max %.3f ms; detections %" PRIu32 ", replans %" PRIu32 "; phases %s\n",
                 cycles, frames, size, align, init_ms, cycles ? total_ms / cycles : 0.0, max_ms,
                 stats.detections, stats.replans, phases.c_str());
    if (seen)
        std::fprintf(stderr, "controller: object at (%.4f, %.4f, %.4f) in the torso frame, response %.3f\n",
                     object.in_torso.translation[0], object.in_torso.translation[1],
                     object.in_torso.translation[2], object.response);
    return 0;
}

}  // namespace

int main(int argc, char **argv) {
    try {
        return run(argc, argv);
    } catch (const std::exception &e) {
        std::fprintf(stderr, "controller: %s\n", e.what());
        return 1;
    }
}
