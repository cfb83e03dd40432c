// A minimal 8-bit grayscale image, so that images can cross layer boundaries without OpenCV in any
// public header (the frontend keeps OpenCV private and wraps these pixels without copying).
#pragma once

#include <cstdint>
#include <vector>

namespace sulvio {

struct GrayImage {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> pixels;  ///< row-major, stride = width

  bool empty() const { return pixels.empty(); }
  std::uint8_t at(int x, int y) const { return pixels[static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x)]; }
};

}  // namespace sulvio
