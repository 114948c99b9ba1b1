// Writes a recorded stream of generated MT frames (PNG, in order) and its truth, for the
// end-to-end test of `billetmark detect` and for people who want frames to look at.
// Usage: make_mt_frames OUT_DIR [SEED]   (truth as JSON on stdout)
#include <opencv2/imgcodecs.hpp>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "mt_generator.hpp"

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: make_mt_frames OUT_DIR [SEED]\n");
    return 1;
  }
  namespace bt = billetmark::testing;
  bt::MtStreamConfig s;
  s.seed = argc > 2 ? std::strtoull(argv[2], nullptr, 10) : 5;
  s.billet_length_mm = 700.0;
  s.step_mm = 100.0;
  s.counts_per_mm = 1000.0;  // the detect command's convention: positions from k * step_mm
  s.x_origin_px = 0.0;       // and x_2d = column * mm_per_px
  s.width = 1936;
  s.mm_per_px = 0.1;
  s.face_width_mm = 140.0;   // the face fills columns 0..1400; beyond it the background
  bt::MtFlaw a;
  a.x2d_mm = 35.0; a.start_mm = 80.0; a.length_mm = 260.0; a.width_mm = 1.0; a.contrast_sigma = 5;
  bt::MtFlaw b;
  b.x2d_mm = 97.5; b.start_mm = 310.0; b.length_mm = 120.0; b.width_mm = 1.4; b.contrast_sigma = 4;
  b.dash_period_mm = 12.0; b.dash_duty = 0.7;
  s.flaws = {a, b};
  s.clutter.scratches = 12;
  s.clutter.clumps = 8;
  s.clutter.specks = 8;
  std::filesystem::create_directories(argv[1]);
  const int n = bt::mtFrameCount(s);
  for (int k = 0; k < n; ++k) {
    const auto f = bt::generateMtFrame(s, k);
    char name[64];
    std::snprintf(name, sizeof name, "/frame_%03d.png", k);
    if (!cv::imwrite(std::string(argv[1]) + name, f.image)) return 2;
  }
  std::printf("{\"frames\": %d, \"flaws\": [", n);
  for (size_t i = 0; i < s.flaws.size(); ++i) {
    const auto& f = s.flaws[i];
    std::printf("%s{\"x2d_mm\": %.3f, \"start_mm\": %.3f, \"length_mm\": %.3f}", i ? ", " : "",
                f.x2d_mm, f.start_mm, f.length_mm);
  }
  std::printf("]}\n");
  return 0;
}
