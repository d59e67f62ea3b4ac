// detect.cpp (C++17): the C API from C++, with RAII around the arena. Loads a model file,
// runs it over real Astyx HiRes2019 frames and prints the boxes.
//
//   detect_cpp MODEL.safetensors ASTYX_RADAR_DIR [FIRST [COUNT]]
//
// When ASTYX_RADAR_DIR is absent the program prints why and exits 0. Exit status 1 on error.

#include <cinttypes>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <memory>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "kpbev.h"

namespace {

// A failed call, with the status text.
struct kpbev_error : std::runtime_error {
    kpbev_error(const char *what, kpbev_status s)
        : std::runtime_error(std::string(what) + ": " + kpbev_status_str(static_cast<uint32_t>(s))) {}
};

void check(const char *what, kpbev_status s) {
    if (s != KPBEV_OK) {
        throw kpbev_error(what, s);
    }
}

// Owns the arena; the detector lives inside it, so the arena must not move: it is a fixed
// heap block, and the class is neither copyable nor movable.
class Detector {
  public:
    Detector(const std::vector<uint8_t> &model, const kpbev_capacities &caps) : caps_(caps) {
        std::size_t n = 0;
        check("kpbev_arena_size", kpbev_arena_size(model.data(), model.size(), &caps_, &n));
        arena_ = std::make_unique<unsigned char[]>(n);
        check("kpbev_init", kpbev_init(model.data(), model.size(), &caps_, arena_.get(), n, &det_));
        boxes_.resize(caps_.max_detections);
    }
    ~Detector() {
        if (det_ != nullptr) {
            kpbev_release(det_);
        }
    }
    Detector(const Detector &) = delete;
    Detector &operator=(const Detector &) = delete;

    struct kpbev_model_info info() const {
        struct kpbev_model_info out{};
        check("kpbev_model_info", kpbev_model_info(det_, &out));
        return out;
    }

    std::string class_name(uint32_t id) const {
        const char *name = nullptr;
        return kpbev_class_name(det_, id, &name) == KPBEV_OK ? name : "?";
    }

    // One independent frame: reset, one sweep, detect.
    std::vector<kpbev_detection> frame(uint64_t t, const std::vector<kpbev_radar_point> &pts) {
        const kpbev_pose identity{{0.0, 0.0, 0.0}, {1.0, 0.0, 0.0, 0.0}};
        check("kpbev_reset", kpbev_reset(det_));
        check("kpbev_push_sweep", kpbev_push_sweep(det_, 0, t, &identity, &identity, pts.data(), pts.size()));
        std::size_t n = 0;
        check("kpbev_detect", kpbev_detect(det_, t, &identity, boxes_.data(), boxes_.size(), &n));
        return {boxes_.begin(), boxes_.begin() + static_cast<std::ptrdiff_t>(n)};
    }

  private:
    kpbev_capacities caps_;
    std::unique_ptr<unsigned char[]> arena_;
    kpbev_detector *det_ = nullptr;
    std::vector<kpbev_detection> boxes_;
};

std::vector<uint8_t> read_file(const std::filesystem::path &path) {
    std::ifstream f(path, std::ios::binary);
    if (!f) {
        throw std::runtime_error(path.string() + ": cannot open");
    }
    return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

// Astyx radar_6455/NNNNNN.txt: optional blank line, header `X Y Z V_r Mag`, then points.
std::vector<kpbev_radar_point> read_astyx(const std::filesystem::path &path) {
    std::ifstream f(path);
    if (!f) {
        throw std::runtime_error(path.string() + ": cannot open");
    }
    std::vector<kpbev_radar_point> pts;
    std::string line;
    bool header = false;
    int lineno = 0;
    while (std::getline(f, line)) {
        ++lineno;
        if (line.find_first_not_of(" \t\r") == std::string::npos) {
            continue;
        }
        if (!header) {
            if (line.rfind("X Y Z V_r Mag", 0) != 0) {
                throw std::runtime_error(path.string() + ":" + std::to_string(lineno) + ": expected the header");
            }
            header = true;
            continue;
        }
        std::istringstream in(line);
        double x, y, z, v_r, mag;
        if (!(in >> x >> y >> z >> v_r >> mag)) {
            throw std::runtime_error(path.string() + ":" + std::to_string(lineno) + ": expected 5 numbers");
        }
        pts.push_back(kpbev_radar_point{static_cast<float>(x), static_cast<float>(y), static_cast<float>(v_r),
                                        static_cast<float>(mag)});
    }
    return pts;
}

} // namespace

int main(int argc, char **argv) {
    if (argc < 3) {
        std::fprintf(stderr, "usage: %s MODEL.safetensors ASTYX_RADAR_DIR [FIRST [COUNT]]\n", argv[0]);
        return 2;
    }
    const std::filesystem::path dir = argv[2];
    const unsigned first = argc > 3 ? static_cast<unsigned>(std::stoul(argv[3])) : 0;
    const unsigned count = argc > 4 ? static_cast<unsigned>(std::stoul(argv[4])) : 5;
    if (!std::filesystem::is_directory(dir)) {
        std::printf("detect_cpp: skipping: %s is absent (no Astyx frames to run on)\n", dir.string().c_str());
        return 0;
    }
    try {
        std::optional<Detector> det;
        {
            const auto model = read_file(argv[1]);
            det.emplace(model, kpbev_capacities{1, 1, 10000, 100});
        } // the model bytes are gone; the detector does not need them
        const auto info = det->info();
        std::printf("model %s (%s renderer, %u scales, %u classes)\n", info.preset, info.renderer, info.scales,
                    info.num_classes);
        for (unsigned i = first; i < first + count; ++i) {
            char name[16];
            std::snprintf(name, sizeof name, "%06u.txt", i);
            const auto pts = read_astyx(dir / name);
            const auto boxes = det->frame(static_cast<uint64_t>(i) * 100000u, pts);
            std::printf("frame %06u: %zu points, %zu boxes\n", i, pts.size(), boxes.size());
            for (std::size_t b = 0; b < boxes.size() && b < 10; ++b) {
                const auto &d = boxes[b];
                std::printf("  %-4s score %.3f  x %7.2f  y %7.2f  yaw %6.3f  length %5.2f  width %5.2f\n",
                            det->class_name(d.class_id).c_str(), static_cast<double>(d.score),
                            static_cast<double>(d.x), static_cast<double>(d.y), static_cast<double>(d.yaw),
                            static_cast<double>(d.length), static_cast<double>(d.width));
            }
            if (boxes.size() > 10) {
                std::printf("  ... and %zu more\n", boxes.size() - 10);
            }
        }
    } catch (const std::exception &e) {
        std::fprintf(stderr, "detect_cpp: %s\n", e.what());
        return 1;
    }
    return 0;
}
